//! Camera frames as LeRobot video. Each camera becomes the feature `observation.images.NAME`:
//! one video frame per dataset frame (the camera's latest frame at or before that frame's
//! observation, its first frame before one has arrived), encoded by FFmpeg from raw RGB on its
//! standard input: AV1 with `libsvtav1` (LeRobot's default) or H.264 with `libx264`, `yuv420p`,
//! a key frame every 2 frames as LeRobot writes them, one MP4 per camera and data file with that
//! file's episodes one after another. Per-channel image statistics (in [0, 1], shape `[3, 1, 1]`
//! as LeRobot keeps them) come from every frame written, exactly (8-bit histograms).

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};

use mulligan_payload::pixels::Rgb8;
use serde_json::{Value, json};

use crate::{LeRobotError, invalid, io};

/// The video codec of an export.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Codec {
    /// AV1 through SVT-AV1 (frames at least 64×64).
    Av1,
    /// H.264 through x264 (even sizes).
    H264,
}

impl Codec {
    /// `av1` or `h264`.
    pub fn parse(text: &str) -> Option<Self> {
        match text {
            "av1" => Some(Self::Av1),
            "h264" => Some(Self::H264),
            _ => None,
        }
    }

    /// Its name in `info.json` (`video.codec`).
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Av1 => "av1",
            Self::H264 => "h264",
        }
    }

    /// FFmpeg's encoder and its settings (LeRobot's: CRF 30; SVT-AV1's fastest preset).
    fn ffmpeg_args(self) -> [&'static str; 6] {
        match self {
            Self::Av1 => ["-c:v", "libsvtav1", "-crf", "30", "-preset", "12"],
            Self::H264 => ["-c:v", "libx264", "-crf", "23", "-preset", "veryfast"],
        }
    }
}

/// How camera frames are written.
#[derive(Clone, Debug)]
pub struct Video {
    /// The codec.
    pub codec: Codec,
    /// The `ffmpeg` program.
    pub ffmpeg: PathBuf,
}

/// The dataset feature of camera `name`.
pub fn feature_key(name: &str) -> String {
    format!("observation.images.{name}")
}

/// `videos/KEY/chunk-CCC/file-FFF.mp4` of the `i`-th data file.
pub fn video_path(key: &str, i: usize) -> String {
    format!("videos/{key}/chunk-{:03}/file-{:03}.mp4", i / crate::CHUNKS_SIZE, i % crate::CHUNKS_SIZE)
}

/// One FFmpeg process encoding one video file.
struct Encoder {
    child: Child,
    stdin: Option<ChildStdin>,
    path: PathBuf,
}

impl Encoder {
    fn start(video: &Video, path: &Path, width: u32, height: u32, fps: u32) -> Result<Self, LeRobotError> {
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(io(dir))?;
        }
        let mut child = Command::new(&video.ffmpeg)
            .args(["-hide_banner", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24"])
            .args(["-video_size", &format!("{width}x{height}"), "-framerate", &fps.to_string(), "-i", "pipe:0"])
            .args(video.codec.ffmpeg_args())
            .args(["-pix_fmt", "yuv420p", "-g", "2"])
            .arg(path)
            // SVT-AV1 prints its configuration unless told to print errors only.
            .env("SVT_LOG", "1")
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| {
                invalid(
                    "--video",
                    format!(
                        "cannot run {} ({e}): install FFmpeg (`apt-get install ffmpeg`), name it with MULLIGAN_FFMPEG, or export without the camera frames (`--video none`)",
                        video.ffmpeg.display()
                    ),
                )
            })?;
        let stdin = child.stdin.take();
        Ok(Self { child, stdin, path: path.to_path_buf() })
    }

    /// Hands FFmpeg one frame; a closed pipe means FFmpeg stopped, and its message says why.
    fn push(&mut self, frame: &Rgb8) -> Result<(), LeRobotError> {
        let written = self.stdin.as_mut().map(|s| s.write_all(&frame.data));
        match written {
            Some(Ok(())) => Ok(()),
            _ => Err(self.wait().err().unwrap_or_else(|| self.failed("FFmpeg stopped reading frames".into()))),
        }
    }

    fn failed(&self, message: String) -> LeRobotError {
        LeRobotError::Video { path: self.path.clone(), message }
    }

    /// Closes the input and waits for the file.
    fn wait(&mut self) -> Result<(), LeRobotError> {
        drop(self.stdin.take());
        let mut stderr = String::new();
        if let Some(mut s) = self.child.stderr.take() {
            let _ = std::io::Read::read_to_string(&mut s, &mut stderr);
        }
        let status = self.child.wait().map_err(|e| self.failed(format!("waiting for FFmpeg: {e}")))?;
        if status.success() { Ok(()) } else { Err(self.failed(format!("FFmpeg failed ({status}): {}", stderr.trim()))) }
    }
}

impl Drop for Encoder {
    fn drop(&mut self) {
        // An export that stopped part way leaves no FFmpeg behind.
        if self.stdin.is_some() {
            drop(self.stdin.take());
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// One camera across the export: its size, and its pixel histograms for the statistics.
pub(crate) struct CameraTrack {
    pub name: String,
    pub size: Option<(u32, u32)>,
    frames: u64,
    histogram: [[u64; 256]; 3],
}

impl CameraTrack {
    pub fn new(name: &str) -> Self {
        Self { name: name.to_owned(), size: None, frames: 0, histogram: [[0; 256]; 3] }
    }

    fn count(&mut self, frame: &Rgb8) {
        for px in frame.data.chunks_exact(3) {
            for (c, &v) in px.iter().enumerate() {
                self.histogram[c][usize::from(v)] += 1;
            }
        }
        self.frames += 1;
    }

    /// `info.json`'s entry of the feature.
    pub fn feature(&self, codec: Codec, fps: u32) -> Value {
        let (w, h) = self.size.unwrap_or((0, 0));
        json!({
            "dtype": "video",
            "shape": [h, w, 3],
            "names": ["height", "width", "channels"],
            "info": {
                "video.height": h, "video.width": w, "video.codec": codec.as_str(), "video.pix_fmt": "yuv420p",
                "video.is_depth_map": false, "video.fps": fps, "video.channels": 3, "has_audio": false,
            },
        })
    }

    /// `stats.json`'s entry: per channel, in [0, 1], each `[[v]]`; quantiles as numpy's linear
    /// interpolation over every pixel value written.
    pub fn stats(&self) -> Value {
        let per = |f: &dyn Fn(&[u64; 256], u64) -> f64| -> Value {
            self.histogram.iter().map(|h| json!([[f(h, h.iter().sum())]])).collect()
        };
        // The k-th smallest value (0-based) of a histogram.
        let nth = |h: &[u64; 256], k: u64| -> f64 {
            let mut seen = 0;
            for (v, &n) in h.iter().enumerate() {
                seen += n;
                if seen > k {
                    return v as f64;
                }
            }
            255.0
        };
        let quantile = move |q: f64| {
            move |h: &[u64; 256], n: u64| {
                if n == 0 {
                    return 0.0;
                }
                let p = q * (n - 1) as f64;
                let (lo, hi) = (nth(h, p.floor() as u64), nth(h, p.ceil() as u64));
                (lo + (p - p.floor()) * (hi - lo)) / 255.0
            }
        };
        let mean = |h: &[u64; 256], n: u64| {
            h.iter().enumerate().map(|(v, &c)| v as f64 * c as f64).sum::<f64>() / n.max(1) as f64
        };
        let mut out = serde_json::Map::new();
        out.insert("min".into(), per(&|h, _| h.iter().position(|&c| c > 0).unwrap_or(0) as f64 / 255.0));
        out.insert("max".into(), per(&|h, _| h.iter().rposition(|&c| c > 0).unwrap_or(0) as f64 / 255.0));
        out.insert("mean".into(), per(&|h, n| mean(h, n) / 255.0));
        out.insert(
            "std".into(),
            per(&|h, n| {
                let m = mean(h, n);
                let var = h.iter().enumerate().map(|(v, &c)| (v as f64 - m).powi(2) * c as f64).sum::<f64>();
                (var / n.max(1) as f64).sqrt() / 255.0
            }),
        );
        for (key, q) in [("q01", 0.01), ("q10", 0.10), ("q50", 0.50), ("q90", 0.90), ("q99", 0.99)] {
            out.insert(key.into(), per(&quantile(q)));
        }
        out.insert("count".into(), json!([self.frames]));
        Value::Object(out)
    }
}

fn decode(episode: i64, camera: &str, compressed: bool, data: &[u8]) -> Result<Rgb8, LeRobotError> {
    Rgb8::from_cdr(compressed, data).map_err(|e| invalid(format!("episode {episode} camera {camera}"), e.to_string()))
}

/// The video files of one data file: an encoder per camera, started at its first frame.
pub(crate) struct FileVideos<'v> {
    video: &'v Video,
    fps: u32,
    file: usize,
    root: PathBuf,
    encoders: BTreeMap<String, Encoder>,
}

impl<'v> FileVideos<'v> {
    pub fn new(video: &'v Video, fps: u32, root: &Path, file: usize) -> Self {
        Self { video, fps, file, root: root.to_path_buf(), encoders: BTreeMap::new() }
    }

    /// Writes an episode's frames for every camera in `tracks`: `recording` is its recording,
    /// `frames` its frames in order.
    pub fn episode(
        &mut self,
        tracks: &mut [CameraTrack],
        episode: i64,
        recording: &mulligan_store::dataset::Recording,
        frames: &[mulligan_store::dataset::Frame],
    ) -> Result<(), LeRobotError> {
        let mut cameras = recording.camera_frames(frames)?;
        for track in tracks.iter_mut() {
            let Some(seen) = cameras.remove(track.name.as_str()) else {
                return Err(invalid(
                    format!("episode {episode}"),
                    format!(
                        "has no frames of camera {:?}, which other episodes have (select episodes that all have it, or --video none)",
                        track.name
                    ),
                ));
            };
            let mut current: Option<(usize, Rgb8)> = None;
            for &next in &seen.seen {
                if current.as_ref().is_none_or(|(i, _)| *i != next) {
                    let (compressed, data) = seen.frames[next];
                    current = Some((next, decode(episode, &track.name, compressed, data)?));
                }
                let Some((_, frame)) = &current else { continue };
                let size = (frame.width, frame.height);
                match track.size {
                    None => track.size = Some(size),
                    Some(s) if s != size => {
                        return Err(invalid(
                            format!("episode {episode} camera {}", track.name),
                            format!("a {}×{} frame, the camera's first was {}×{}", size.0, size.1, s.0, s.1),
                        ));
                    }
                    Some(_) => {}
                }
                if self.video.codec == Codec::Av1 && (size.0 < 64 || size.1 < 64) {
                    return Err(invalid(
                        "--video",
                        format!(
                            "camera {}'s {}×{} frames are too small for AV1 (SVT-AV1 needs 64×64): use --video h264",
                            track.name, size.0, size.1
                        ),
                    ));
                }
                if !self.encoders.contains_key(&track.name) {
                    let key = feature_key(&track.name);
                    let path = self.root.join(video_path(&key, self.file));
                    self.encoders
                        .insert(track.name.clone(), Encoder::start(self.video, &path, size.0, size.1, self.fps)?);
                }
                if let Some(e) = self.encoders.get_mut(&track.name) {
                    e.push(frame)?;
                }
                track.count(frame);
            }
        }
        Ok(())
    }

    /// Waits for every file.
    pub fn finish(mut self) -> Result<(), LeRobotError> {
        for e in self.encoders.values_mut() {
            e.wait()?;
        }
        Ok(())
    }
}
