//! What a policy that sees is shown (model contract 2): the latest frame of each camera its
//! models name, kept from the robot's camera records as they go to the recorder, decoded at the
//! policy's query, and refused when it is older than `policy.max_frame_age_s` (default two
//! control periods) — the episode then stops with the robot held, as when its state is lost.

use mulligan_payload::pixels::Rgb8;
use mulligan_store::cdr::{CompressedImage, Image};
use mulligan_store::recorder::{Camera, Record};

use crate::Failure;

/// A camera's latest frame as recorded (decoded only when the policy asks).
enum Latest {
    Raw(Image),
    Compressed(CompressedImage),
}

/// The latest frames of the cameras a policy takes.
pub(crate) struct Vision {
    /// Per camera the policy takes: its name and the robot's camera index.
    cameras: Vec<(String, usize)>,
    /// Per camera: the log time (ns since the episode started) and the frame.
    latest: Vec<Option<(u64, Latest)>>,
    /// The oldest a frame may be at a query, ns.
    max_age_ns: u64,
}

impl Vision {
    /// Keeps the frames of `wanted` (the policy's cameras) among the robot's `cameras`; a camera
    /// the robot lacks is an error naming it. `max_age_s` is the oldest a frame may be.
    pub(crate) fn new(wanted: &[&str], cameras: &[Camera], max_age_s: f64) -> Result<Self, Failure> {
        let mut out = Vec::with_capacity(wanted.len());
        for name in wanted {
            let Some(index) = cameras.iter().position(|c| c.name == *name) else {
                let have: Vec<&str> = cameras.iter().map(|c| c.name.as_str()).collect();
                return Err(Failure::input(format!(
                    "the policy takes camera `{name}`, which the robot does not have (its cameras: [{}]; \
                     mujoco-sim: [[sim.cameras]], franka-ros2: [[ros2.cameras]])",
                    have.join(", ")
                )));
            };
            out.push((name.to_string(), index));
        }
        Ok(Self { latest: out.iter().map(|_| None).collect(), cameras: out, max_age_ns: (max_age_s * 1e9) as u64 })
    }

    /// Whether the policy takes any camera.
    pub(crate) fn is_empty(&self) -> bool {
        self.cameras.is_empty()
    }

    /// Whether a camera the policy takes has had no frame yet.
    pub(crate) fn missing(&self) -> bool {
        self.latest.iter().any(Option::is_none)
    }

    /// Keeps `record` if it is a frame of a camera the policy takes (logged at `t`): copied into
    /// the camera's slot, whose buffers are reused from frame to frame (the record itself goes on
    /// to the recorder).
    pub(crate) fn keep(&mut self, t: u64, record: &Record) {
        let camera = match record {
            Record::Image { camera, .. } | Record::CompressedImage { camera, .. } => *camera,
            _ => return,
        };
        let Some(k) = self.cameras.iter().position(|(_, index)| *index == camera) else { return };
        let slot = &mut self.latest[k];
        match (slot, record) {
            (Some((at, Latest::Raw(kept))), Record::Image { image, .. }) => {
                *at = t;
                kept.clone_from(image);
            }
            (Some((at, Latest::Compressed(kept))), Record::CompressedImage { image, .. }) => {
                *at = t;
                kept.clone_from(image);
            }
            (slot, Record::Image { image, .. }) => *slot = Some((t, Latest::Raw(image.clone()))),
            (slot, Record::CompressedImage { image, .. }) => *slot = Some((t, Latest::Compressed(image.clone()))),
            _ => {}
        }
    }

    /// The latest frame of each camera, decoded, at time `now` (ns since the episode started):
    /// an error naming the camera if it has none, its latest is too old, or it does not decode.
    pub(crate) fn frames(&self, now: u64) -> Result<Vec<(String, Rgb8)>, Failure> {
        let mut out = Vec::with_capacity(self.cameras.len());
        for ((name, _), slot) in self.cameras.iter().zip(&self.latest) {
            let Some((t, frame)) = slot else {
                return Err(Failure::other(format!(
                    "camera `{name}`: no frame since the episode started, and the policy needs one; the robot was stopped"
                )));
            };
            let age = now.saturating_sub(*t);
            if age > self.max_age_ns {
                return Err(Failure::other(format!(
                    "camera `{name}`: the latest frame is {:.3} s old, more than policy.max_frame_age_s = {:.3} s \
                     (has the camera stopped publishing?); the robot was stopped",
                    age as f64 / 1e9,
                    self.max_age_ns as f64 / 1e9
                )));
            }
            let rgb = match frame {
                Latest::Raw(im) => Rgb8::from_image(im),
                Latest::Compressed(im) => Rgb8::from_compressed(im),
            }
            .map_err(|e| {
                Failure::other(format!("camera `{name}`: its latest frame cannot be read ({e}); the robot was stopped"))
            })?;
            out.push((name.clone(), rgb));
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cameras() -> Vec<Camera> {
        ["agentview", "wrist"].iter().map(|n| Camera { name: n.to_string(), compressed: false }).collect()
    }

    fn raw(value: u8) -> Record {
        let image =
            Image { height: 1, width: 2, encoding: "rgb8".into(), step: 6, data: vec![value; 6], ..Image::default() };
        Record::Image { camera: 1, image }
    }

    #[test]
    fn a_camera_the_robot_lacks_is_named() {
        let e = Vision::new(&["front"], &cameras(), 0.1).err().unwrap().message();
        assert!(e.contains("`front`") && e.contains("agentview, wrist"), "{e}");
    }

    #[test]
    fn the_latest_frame_is_given_until_it_is_too_old() {
        let mut v = Vision::new(&["wrist"], &cameras(), 0.1).unwrap();
        assert!(v.frames(0).unwrap_err().message().contains("no frame"));
        assert!(v.missing());
        v.keep(0, &raw(3));
        assert!(!v.missing());
        v.keep(50_000_000, &raw(9));
        // The slot's buffer is reused, not replaced.
        let kept = |v: &Vision| match &v.latest[0] {
            Some((_, Latest::Raw(im))) => im.data.as_ptr(),
            _ => std::ptr::null(),
        };
        let before = kept(&v);
        v.keep(50_000_000, &raw(9));
        assert_eq!(kept(&v), before);
        // A frame of a camera the policy does not take is not kept.
        v.keep(60_000_000, &Record::Image { camera: 0, image: Image::default() });
        let f = v.frames(100_000_000).unwrap();
        assert_eq!((f[0].0.as_str(), f[0].1.data[0]), ("wrist", 9));
        let e = v.frames(160_000_000).unwrap_err().message();
        assert!(e.contains("0.110 s old") && e.contains("max_frame_age_s"), "{e}");
    }

    #[test]
    fn a_corrupt_frame_is_an_error_naming_the_camera() {
        let mut v = Vision::new(&["agentview"], &cameras(), 0.1).unwrap();
        let image =
            CompressedImage { format: "jpeg".into(), data: b"\xff\xd8\xff broken".to_vec(), ..Default::default() };
        v.keep(0, &Record::CompressedImage { camera: 0, image });
        let e = v.frames(0).unwrap_err().message();
        assert!(e.contains("camera `agentview`") && e.contains("JPEG"), "{e}");
    }
}
