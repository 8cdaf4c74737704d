//! `mulligan robot check`: is the robot ready for a campaign? Joins the DDS domain as the
//! campaign would (the same topics, types and QoS; nothing is ever published), listens for a
//! while, and reports per topic: whether another participant reads or writes it, the type on
//! the wire, whether the QoS would ever match (and which setting does not), the measured rate
//! and jitter, the frame ids, the stamps' age, camera resolutions and the robot's mode; then a
//! verdict.

use std::collections::BTreeSet;
use std::time::{Duration, Instant};

use ros2_client::Subscription;
use ros2_client::dds::rustdds::mio1::{Events, Interest, Poll, Token, event::Source};
use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::config::{Direction, Endpoint, FrankaConfig};
use crate::msg::{
    self, CompressedImage, FrankaRobotState, Image, JointState, Joy, PoseStamped, Rejected, StringMsg, Time, Twist,
    types,
};
use crate::plugin::FrankaError;
use crate::transport::{Transport, qos_mismatch};

/// How a topic stands.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    /// Ready.
    Ok,
    /// Works, but something is missing or odd (a campaign can still run).
    Warn,
    /// A campaign would fail or run wrong.
    Fail,
}

impl Status {
    fn mark(self) -> &'static str {
        match self {
            Status::Ok => "ok",
            Status::Warn => "warn",
            Status::Fail => "FAIL",
        }
    }
}

/// One topic's findings.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TopicReport {
    /// Its key (`ee_pose`, `objects.nut`, ...).
    pub key: String,
    /// Its name.
    pub topic: String,
    /// The type the plugin reads or writes (`sensor_msgs/msg/JointState`).
    #[serde(rename = "type")]
    pub ty: String,
    /// `read` or `write`.
    pub direction: &'static str,
    /// The verdict for this topic.
    pub status: Status,
    /// What is wrong or missing, one sentence each.
    pub problems: Vec<String>,
    /// The other participants' writers (a topic read) or readers (a topic written).
    pub peers: usize,
    /// Messages received (topics read).
    pub messages: u64,
    /// Of those, rejected (out of range, wrong frame, out of order).
    pub rejected: u64,
    /// Messages per second.
    pub rate_hz: Option<f64>,
    /// Standard deviation of the time between messages (ms).
    pub jitter_ms: Option<f64>,
    /// The `header.frame_id`s seen.
    pub frames: Vec<String>,
    /// Wall-clock time now minus the last message's stamp (ms; negative: a stamp from the future).
    pub stamp_age_ms: Option<f64>,
    /// Camera size and encoding, the robot's mode, joint count.
    pub detail: Option<String>,
}

/// The whole check.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CheckReport {
    /// Seconds listened.
    pub seconds: f64,
    /// Every topic of the configuration.
    pub topics: Vec<TopicReport>,
    /// No topic failed.
    pub ready: bool,
}

impl CheckReport {
    /// The readiness table and the verdict, for people.
    pub fn table(&self) -> String {
        let mut rows = vec![
            ["", "key", "topic", "type", "peers", "msgs", "rate Hz", "jitter ms", "age ms", "frames", "detail"]
                .map(String::from),
        ];
        let num = |v: Option<f64>, digits: usize| v.map_or("-".into(), |v| format!("{v:.digits$}"));
        for t in &self.topics {
            rows.push([
                t.status.mark().into(),
                t.key.clone(),
                t.topic.clone(),
                t.ty.clone(),
                t.peers.to_string(),
                if t.direction == "write" { "-".into() } else { t.messages.to_string() },
                num(t.rate_hz, 1),
                num(t.jitter_ms, 2),
                num(t.stamp_age_ms, 0),
                if t.frames.is_empty() { "-".into() } else { t.frames.join(",") },
                t.detail.clone().unwrap_or_else(|| "-".into()),
            ]);
        }
        let widths: Vec<usize> =
            (0..11).map(|c| rows.iter().map(|r| r[c].chars().count()).max().unwrap_or(0)).collect();
        let mut out = String::new();
        for r in &rows {
            let cells: Vec<String> = r.iter().zip(&widths).map(|(c, w)| format!("{c:<w$}")).collect();
            out.push_str(cells.join("  ").trim_end());
            out.push('\n');
        }
        let problems: Vec<&TopicReport> = self.topics.iter().filter(|t| !t.problems.is_empty()).collect();
        if !problems.is_empty() {
            out.push('\n');
        }
        for t in problems {
            for p in &t.problems {
                out.push_str(&format!("{} {} ({}): {p}\n", t.status.mark(), t.key, t.topic));
            }
        }
        let failed = self.topics.iter().filter(|t| t.status == Status::Fail).count();
        let warned = self.topics.iter().filter(|t| t.status == Status::Warn).count();
        out.push('\n');
        out.push_str(&if self.ready {
            format!("ready ({warned} warning(s)) after listening {:.0} s\n", self.seconds)
        } else {
            format!("NOT READY: {failed} topic(s) failed, {warned} warning(s), after listening {:.0} s\n", self.seconds)
        });
        out
    }
}

/// What one message says, beyond being valid.
#[derive(Default)]
struct Sample {
    stamp: Option<Time>,
    frame: Option<String>,
    detail: Option<String>,
    /// A reason the robot cannot run (the robot state's mode or errors).
    blocking: Option<String>,
}

#[derive(Default)]
struct Stats {
    arrivals: Vec<Instant>,
    rejected: u64,
    last_rejection: Option<String>,
    frames: BTreeSet<String>,
    last_stamp: Option<Time>,
    detail: Option<String>,
    blocking: Option<String>,
}

/// A subscription and how to read its messages.
trait Probe {
    fn source(&mut self) -> &mut dyn Source;
    fn drain(&mut self, stats: &mut Stats);
}

/// Validates a message and says what it shows.
type Reader<M> = Box<dyn Fn(&M) -> Result<Sample, Rejected>>;

struct Typed<M> {
    sub: Subscription<M>,
    read: Reader<M>,
    topic: String,
}

impl<M: DeserializeOwned + 'static> Probe for Typed<M> {
    fn source(&mut self) -> &mut dyn Source {
        &mut self.sub
    }

    fn drain(&mut self, stats: &mut Stats) {
        for _ in 0..4096 {
            let r = match self.sub.take() {
                Ok(Some((m, _))) => (self.read)(&m),
                Ok(None) => return,
                Err(e) => Err(Rejected::Decode { topic: self.topic.clone(), reason: format!("{e:?}") }),
            };
            stats.arrivals.push(Instant::now());
            match r {
                Ok(s) => {
                    if let Some(f) = s.frame {
                        stats.frames.insert(f);
                    }
                    stats.last_stamp = s.stamp.or(stats.last_stamp);
                    stats.detail = s.detail.or(stats.detail.take());
                    stats.blocking = s.blocking;
                }
                Err(e) => {
                    stats.rejected += 1;
                    stats.last_rejection = Some(e.to_string());
                }
            }
        }
    }
}

fn typed<M: DeserializeOwned + 'static>(
    tr: &mut Transport,
    e: &Endpoint,
    read: impl Fn(&M) -> Result<Sample, Rejected> + 'static,
) -> Result<Box<dyn Probe>, FrankaError> {
    let sub = tr.subscription::<M>(&e.topic, e.ty, e.qos.profile())?;
    Ok(Box::new(Typed { sub, read: Box::new(read), topic: e.topic.clone() }))
}

/// Width and height of a PNG or a baseline/progressive JPEG, from its header.
fn encoded_size(data: &[u8]) -> Option<(u32, u32)> {
    if data.starts_with(b"\x89PNG\r\n\x1a\n") && data.len() >= 24 {
        let be = |i: usize| u32::from_be_bytes([data[i], data[i + 1], data[i + 2], data[i + 3]]);
        return Some((be(16), be(20)));
    }
    if !data.starts_with(&[0xFF, 0xD8]) {
        return None;
    }
    let mut i = 2;
    while i + 9 < data.len() {
        if data[i] != 0xFF {
            return None;
        }
        let marker = data[i + 1];
        let len = usize::from(u16::from_be_bytes([data[i + 2], data[i + 3]]));
        if (0xC0..=0xC3).contains(&marker) {
            let h = u16::from_be_bytes([data[i + 5], data[i + 6]]);
            let w = u16::from_be_bytes([data[i + 7], data[i + 8]]);
            return Some((u32::from(w), u32::from(h)));
        }
        i += 2 + len;
    }
    None
}

/// The subscription for endpoint `e` of `config` (a topic read).
fn probe(tr: &mut Transport, config: &FrankaConfig, e: &Endpoint) -> Result<Box<dyn Probe>, FrankaError> {
    let limits = config.limits;
    let topic = e.topic.clone();
    let base = config.base_frame.clone();
    // A camera's configured frame, as the plugin checks it.
    let camera_frame =
        config.topics.cameras.iter().find(|c| format!("cameras.{}", c.name) == e.key).and_then(|c| c.frame.clone());
    let header =
        |h: &msg::Header| Sample { stamp: Some(h.stamp), frame: Some(h.frame_id.clone()), ..Sample::default() };
    match e.ty {
        types::JOINT_STATE => typed(tr, e, move |m: &JointState| {
            msg::validate_joint_state(&topic, m, &limits)?;
            Ok(Sample { detail: Some(format!("{} joints", m.position.len())), ..header(&m.header) })
        }),
        types::POSE_STAMPED => typed(tr, e, move |m: &PoseStamped| {
            msg::validate_pose(&topic, m, &limits)?;
            msg::check_frame(&topic, &m.header, Some(&base))?;
            Ok(header(&m.header))
        }),
        types::FRANKA_ROBOT_STATE => {
            let ee = config.end_effector_frame.clone();
            typed(tr, e, move |m: &FrankaRobotState| {
                let mode = msg::validate_robot_state(&topic, m)?;
                // Like the plugin: a robot state naming another end effector is rejected.
                if let Some(want) = &ee {
                    msg::check_frame(&topic, &m.ee_t_k.header, Some(want)).map_err(|_| {
                        Rejected::field(
                            &topic,
                            "ee_t_k.header.frame_id",
                            format!("{:?}, expected {want:?} (ros2.end_effector_frame)", m.ee_t_k.header.frame_id),
                        )
                    })?;
                }
                let blocking = msg::robot_state_stop(mode, m);
                let detail = format!("mode {}, ee {}", mode.as_str(), m.ee_t_k.header.frame_id);
                Ok(Sample { detail: Some(detail), blocking, ..header(&m.header) })
            })
        }
        types::TWIST => typed(tr, e, move |m: &Twist| {
            msg::validate_twist(&topic, m, &limits)?;
            Ok(Sample::default())
        }),
        types::JOY => typed(tr, e, move |m: &Joy| {
            msg::validate_joy(&topic, m)?;
            Ok(Sample { detail: Some(format!("{} buttons", m.buttons.len())), ..header(&m.header) })
        }),
        types::STRING => typed(tr, e, |_: &StringMsg| Ok(Sample::default())),
        types::COMPRESSED_IMAGE => typed(tr, e, move |m: &CompressedImage| {
            msg::validate_compressed_image(&topic, m)?;
            msg::check_frame(&topic, &m.header, camera_frame.as_deref())?;
            let size = encoded_size(&m.data).map_or(String::new(), |(w, h)| format!(" {w}x{h}"));
            Ok(Sample { detail: Some(format!("{}{size}", m.format)), ..header(&m.header) })
        }),
        _ => typed(tr, e, move |m: &Image| {
            msg::validate_image(&topic, m)?;
            msg::check_frame(&topic, &m.header, camera_frame.as_deref())?;
            Ok(Sample { detail: Some(format!("{}x{} {}", m.width, m.height, m.encoding)), ..header(&m.header) })
        }),
    }
}

/// Whether a campaign needs this topic (a failure when it is missing) or only some features do.
fn required(key: &str) -> bool {
    !matches!(
        key,
        "gripper_state" | "spacemouse_twist" | "spacemouse_joy" | "operator_events" | "reset_request" | "status"
    )
}

/// What missing peers mean for `key`.
fn missing(key: &str, direction: Direction, seconds: f64) -> String {
    match (key, direction) {
        ("ee_target", _) => "nobody subscribes: is the Cartesian controller running, and does it take its target on this topic (see docs/franka.md)?".into(),
        ("gripper_command", _) => "nobody subscribes: is the gripper bridge running on this topic (see docs/franka.md)?".into(),
        ("reset_request", _) => "no operator UI subscribes yet (the console does when the campaign runs with --console)".into(),
        ("operator_events", _) => "no operator UI publishes yet (the console does when the campaign runs with --console)".into(),
        ("gripper_state", _) => "no publisher: the gripper's width will be taken from its command".into(),
        ("spacemouse_twist" | "spacemouse_joy", _) => "no publisher: without the SpaceMouse (spacenav) the operator cannot take over or demonstrate".into(),
        (_, Direction::Read) => format!("no publisher seen in {seconds:.0} s"),
        (_, Direction::Write) => "nobody subscribes".into(),
    }
}

/// The QoS key of endpoint `key` (`objects.nut` → `objects`).
fn qos_key(key: &str) -> &str {
    key.split('.').next().unwrap_or(key)
}

/// Checks the robot `config` describes: listens for `listen`, then reports every topic.
pub fn check(config: &FrankaConfig, listen: Duration) -> Result<CheckReport, FrankaError> {
    let endpoints = config.endpoints();
    let mut tr = Transport::new(&crate::DdsConfig { node_name: "mulligan_robot_check".into(), ..config.dds.clone() })?;
    let mut probes: Vec<Option<Box<dyn Probe>>> = Vec::new();
    // Writers are created (never written) so the lab's readers see a match, as they will in a
    // campaign.
    let mut writers = Vec::new();
    for e in &endpoints {
        match e.direction {
            Direction::Read => probes.push(Some(probe(&mut tr, config, e)?)),
            Direction::Write => {
                probes.push(None);
                writers.push(tr.publisher::<StringMsg>(&e.topic, e.ty, e.qos.profile())?);
            }
        }
    }
    let mut stats: Vec<Stats> = endpoints.iter().map(|_| Stats::default()).collect();
    let mut poll = Poll::new().map_err(|e| FrankaError::Config(format!("mio poll: {e}")))?;
    for (i, p) in probes.iter_mut().enumerate() {
        if let Some(p) = p {
            poll.registry()
                .register(p.source(), Token(i), Interest::READABLE)
                .map_err(|e| FrankaError::Config(format!("mio register: {e}")))?;
        }
    }
    let mut events = Events::with_capacity(64);
    let start = Instant::now();
    while start.elapsed() < listen {
        let _ = poll.poll(&mut events, Some(Duration::from_millis(5)));
        for (p, s) in probes.iter_mut().zip(&mut stats) {
            if let Some(p) = p {
                p.drain(s);
            }
        }
    }
    let seconds = start.elapsed().as_secs_f64();
    let now = msg::stamp_nanos(msg::now_stamp()) as f64;
    let topics = endpoints.iter().zip(stats).map(|(e, s)| report(e, s, &tr, seconds, now)).collect::<Vec<_>>();
    drop(writers);
    let ready = topics.iter().all(|t| t.status != Status::Fail);
    Ok(CheckReport { seconds, topics, ready })
}

fn report(e: &Endpoint, s: Stats, tr: &Transport, seconds: f64, now_ns: f64) -> TopicReport {
    let mut problems = Vec::new();
    let mut fail = false;
    let want = types::dds_name(e.ty);
    let setting = |what: &str| format!("ros2.qos.{}.{what}", qos_key(&e.key));
    let remote = match e.direction {
        Direction::Read => tr.remote_writers(&e.topic),
        Direction::Write => tr.remote_readers(&e.topic),
    };
    for r in &remote {
        if r.type_name != want {
            fail = true;
            problems.push(format!(
                "wrong type: a {} {} ({}), this plugin {} {}",
                if e.direction == Direction::Read { "writer publishes" } else { "reader takes" },
                types::ros_name_of_dds(&r.type_name),
                "DDS would match it by name alone",
                if e.direction == Direction::Read { "reads" } else { "writes" },
                types::ros_name(e.ty)
            ));
            continue;
        }
        let mismatch = match e.direction {
            Direction::Read => qos_mismatch(e.qos.kinds(), (r.reliability, r.durability)),
            Direction::Write => qos_mismatch((r.reliability, r.durability), e.qos.kinds()),
        };
        if let Some(m) = mismatch {
            fail = true;
            let what = m.split(':').next().unwrap_or("reliability").to_owned();
            let side = if e.direction == Direction::Read { "never receives from it" } else { "never reaches it" };
            problems.push(format!("QoS incompatible, this topic {side}: {m} (set {})", setting(&what)));
        }
    }
    problems.dedup();
    let messages = s.arrivals.len() as u64;
    if remote.is_empty() && e.key == "status" {
        // Nobody has to listen to the runner's status.
    } else if remote.is_empty() {
        problems.push(missing(&e.key, e.direction, seconds));
        fail |= required(&e.key);
    } else if e.direction == Direction::Read && messages == 0 && !fail && e.ty != types::STRING {
        problems.push(format!("silent: {} publisher(s), no message in {seconds:.0} s", remote.len()));
        fail |= required(&e.key);
    }
    if messages > 0 && s.rejected == messages {
        fail |= required(&e.key);
        problems.push(format!("every message was rejected: {}", s.last_rejection.clone().unwrap_or_default()));
    } else if s.rejected > 0 {
        problems.push(format!(
            "{} of {messages} messages rejected: {}",
            s.rejected,
            s.last_rejection.clone().unwrap_or_default()
        ));
    }
    if let Some(b) = &s.blocking {
        fail = true;
        problems.push(format!("{b}: recover the robot (Desk, or franka_ros2's error recovery) before a campaign"));
    }
    let intervals: Vec<f64> = s.arrivals.windows(2).map(|w| (w[1] - w[0]).as_secs_f64() * 1e3).collect();
    let rate_hz = (s.arrivals.len() >= 2).then(|| {
        let span = (s.arrivals[s.arrivals.len() - 1] - s.arrivals[0]).as_secs_f64();
        (s.arrivals.len() - 1) as f64 / span.max(1e-9)
    });
    let jitter_ms = (intervals.len() >= 2).then(|| {
        let mean = intervals.iter().sum::<f64>() / intervals.len() as f64;
        (intervals.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (intervals.len() - 1) as f64).sqrt()
    });
    let stamp_age_ms = s.last_stamp.map(|t| (now_ns - msg::stamp_nanos(t) as f64) / 1e6);
    let mut warn = !problems.is_empty();
    if let Some(age) = stamp_age_ms
        && age.abs() > 1000.0
    {
        warn = true;
        problems.push(format!(
            "stamps are {age:.0} ms off this machine's clock: synchronise the clocks (chrony/PTP) or check the publisher"
        ));
    }
    TopicReport {
        key: e.key.clone(),
        topic: e.topic.clone(),
        ty: types::ros_name(e.ty),
        direction: if e.direction == Direction::Read { "read" } else { "write" },
        status: if fail {
            Status::Fail
        } else if warn {
            Status::Warn
        } else {
            Status::Ok
        },
        problems,
        peers: remote.len(),
        messages,
        rejected: s.rejected,
        rate_hz,
        jitter_ms,
        frames: s.frames.into_iter().collect(),
        stamp_age_ms,
        detail: s.detail,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn png_and_jpeg_sizes_come_from_their_headers() {
        let mut png = b"\x89PNG\r\n\x1a\n\0\0\0\rIHDR".to_vec();
        png.extend(640u32.to_be_bytes());
        png.extend(480u32.to_be_bytes());
        assert_eq!(encoded_size(&png), Some((640, 480)));
        // SOI, an APP0 segment of 16 bytes, then SOF0 with height 120 and width 160.
        let mut jpeg = vec![0xFF, 0xD8, 0xFF, 0xE0, 0, 16];
        jpeg.extend([0; 14]);
        jpeg.extend([0xFF, 0xC0, 0, 17, 8, 0, 120, 0, 160, 3]);
        assert_eq!(encoded_size(&jpeg), Some((160, 120)));
        assert_eq!(encoded_size(b"not an image"), None);
        assert_eq!(encoded_size(&[0xFF, 0xD8, 0x00]), None);
    }
}
