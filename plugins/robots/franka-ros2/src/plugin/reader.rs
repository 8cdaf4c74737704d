//! The plugin's reader thread and the state it shares with the control loop: it owns the
//! subscriptions, validates every message ([`crate::msg`]) and keeps the latest robot state,
//! object poses, SpaceMouse input and operator events, queues robot-state and camera records for
//! the recorder, and between messages takes the one safety decision
//! ([`Inner::trip_if_unsafe`], the watchdog) that [`super::FrankaRos2::step`] also consults.

use super::*;

#[derive(Default)]
pub(super) struct Shared {
    pub(super) ee: Option<PoseStamped>,
    pub(super) joints: Option<JointState>,
    pub(super) gripper_width: Option<f64>,
    pub(super) objects: Vec<Option<PoseStamped>>,
    /// When the last valid end-effector pose arrived.
    pub(super) last_ee: Option<Instant>,
    /// When the last valid arm joint state arrived.
    pub(super) last_joints: Option<Instant>,
    /// When the last valid robot state arrived (only watched when the topic is configured).
    pub(super) last_robot_state: Option<Instant>,
    /// Why the last robot state says the robot cannot run, if it does.
    pub(super) robot_state_stop: Option<String>,
    pub(super) twist: Twist,
    pub(super) twist_active: Option<Instant>,
    pub(super) buttons: Vec<i32>,
    pub(super) joy_active: Option<Instant>,
    pub(super) texts: VecDeque<OperatorText>,
    pub(super) records: VecDeque<(Instant, Record)>,
    pub(super) dropped_records: u64,
    pub(super) rejections: Rejections,
    pub(super) watchdog: bool,
    pub(super) safety_stop: Option<String>,
}

impl Shared {
    /// The first robot-state stream with nothing valid for longer than `timeout`, and when it
    /// last had something (`end-effector pose: last 140 ms ago`); `None` when all are fresh.
    /// The robot-state topic counts only when `robot_state` (it is configured).
    pub(super) fn stale(&self, timeout: Duration, robot_state: bool) -> Option<String> {
        let streams = [
            ("end-effector pose", self.last_ee, true),
            ("joint states", self.last_joints, true),
            ("robot state", self.last_robot_state, robot_state),
        ];
        streams.into_iter().filter(|s| s.2).find_map(|(name, at, _)| match at {
            None => Some(format!("{name}: none yet")),
            Some(t) if t.elapsed() > timeout => {
                Some(format!("{name}: last {:.0} ms ago", t.elapsed().as_secs_f64() * 1e3))
            }
            Some(_) => None,
        })
    }
}

impl Shared {
    /// Why the robot must stop now: a stale stream, or a robot state that says it cannot run.
    pub(super) fn why_stop(&self, timeout: Duration, robot_state: bool) -> Option<String> {
        self.stale(timeout, robot_state)
            .map(|stream| format!("no robot state for longer than {} ms ({stream})", timeout.as_millis()))
            .or_else(|| self.robot_state_stop.clone())
    }
}

pub(super) struct Commands {
    pub(super) target: Publisher<PoseStamped>,
    pub(super) gripper: Publisher<JointState>,
    pub(super) reset: Publisher<StringMsg>,
    pub(super) status: Publisher<StringMsg>,
}

pub(super) struct Inner {
    pub(super) shared: Mutex<Shared>,
    pub(super) changed: Condvar,
    pub(super) commands: Mutex<Commands>,
    pub(super) config: FrankaConfig,
}

impl Inner {
    pub(super) fn lock(&self) -> MutexGuard<'_, Shared> {
        self.shared.lock().unwrap_or_else(PoisonError::into_inner)
    }

    pub(super) fn reject(&self, r: Rejected) {
        log::warn!("rejected: {r}");
        let mut s = self.lock();
        s.rejections.count += 1;
        if s.rejections.recent.len() == RECENT_REJECTIONS {
            s.rejections.recent.remove(0);
        }
        s.rejections.recent.push(r);
    }

    pub(super) fn record(&self, s: &mut Shared, at: Instant, r: Record) {
        if s.records.len() >= self.config.record_queue.max(1) {
            s.records.pop_front();
            s.dropped_records += 1;
        }
        s.records.push_back((at, r));
    }

    /// The one safety decision, taken by the read loop between messages and by every step: while
    /// an episode runs (the watchdog armed) and a robot-state stream has gone stale or the robot
    /// state says it cannot run, record the reason once, disarm, and command the stop (the last
    /// measured pose as the target, `stop REASON` on the status topic). Returns the reason the
    /// robot is stopped for, if it is.
    pub(super) fn trip_if_unsafe(&self) -> Option<String> {
        let c = &self.config;
        let (hold, reason) = {
            let mut s = self.lock();
            if let Some(reason) = &s.safety_stop {
                return Some(reason.clone());
            }
            if !s.watchdog {
                return None;
            }
            let reason = s.why_stop(c.state_timeout, c.topics.robot_state.is_some())?;
            s.safety_stop = Some(reason.clone());
            s.watchdog = false;
            self.changed.notify_all();
            (s.ee.clone(), reason)
        };
        log::error!("safety stop: {reason}");
        self.command_stop(hold, &reason);
        Some(reason)
    }

    pub(super) fn command_stop(&self, hold: Option<PoseStamped>, reason: &str) {
        let cmd = self.commands.lock().unwrap_or_else(PoisonError::into_inner);
        if let Some(mut p) = hold {
            p.header.stamp = msg::now_stamp();
            if let Err(e) = cmd.target.publish(p) {
                log::error!("could not publish the stop target: {e:?}");
            }
        }
        if let Err(e) = cmd.status.publish(StringMsg { data: format!("stop {reason}") }) {
            log::error!("could not publish the stop status: {e:?}");
        }
    }
}

pub(super) struct Subs {
    pub(super) joints: Subscription<JointState>,
    pub(super) robot_state: Option<Subscription<FrankaRobotState>>,
    pub(super) ee: Subscription<PoseStamped>,
    pub(super) gripper: Subscription<JointState>,
    pub(super) twist: Subscription<Twist>,
    pub(super) joy: Subscription<Joy>,
    pub(super) events: Subscription<StringMsg>,
    pub(super) objects: Vec<Subscription<PoseStamped>>,
    pub(super) raw: Vec<(usize, Subscription<Image>)>,
    pub(super) compressed: Vec<(usize, Subscription<CompressedImage>)>,
}

/// Drains one subscription, handing valid messages to `f` and rejecting the rest.
pub(super) fn drain<M: DeserializeOwned + 'static>(
    sub: &Subscription<M>,
    topic: &str,
    inner: &Inner,
    mut f: impl FnMut(M) -> Result<(), Rejected>,
) {
    // Bounded, so a flood on one topic cannot starve the watchdog.
    for _ in 0..4096 {
        match sub.take() {
            Ok(Some((m, _info))) => {
                if let Err(r) = f(m) {
                    inner.reject(r);
                }
            }
            Ok(None) => return,
            Err(e) => inner.reject(Rejected::Decode { topic: topic.to_owned(), reason: format!("{e:?}") }),
        }
    }
}

pub(super) fn active_twist(t: &Twist, deadband: f64) -> bool {
    t.linear.to_array().iter().chain(&t.angular.to_array()).any(|v| v.abs() > deadband)
}

pub(super) fn read_loop(inner: Arc<Inner>, mut subs: Subs, running: Arc<AtomicBool>) {
    let c = inner.config.clone();
    let t = &c.topics;
    let mut poll = match Poll::new() {
        Ok(p) => p,
        Err(e) => {
            log::error!("mio poll: {e}");
            return;
        }
    };
    let reg = poll.registry();
    let mut n = 0;
    let mut register = |s: &mut dyn ros2_client::dds::rustdds::mio1::event::Source| {
        if let Err(e) = reg.register(s, Token(n), Interest::READABLE) {
            log::error!("mio register: {e}");
        }
        n += 1;
    };
    register(&mut subs.joints);
    if let Some(s) = &mut subs.robot_state {
        register(s);
    }
    register(&mut subs.ee);
    register(&mut subs.gripper);
    register(&mut subs.twist);
    register(&mut subs.joy);
    register(&mut subs.events);
    for s in &mut subs.objects {
        register(s);
    }
    for (_, s) in &mut subs.raw {
        register(s);
    }
    for (_, s) in &mut subs.compressed {
        register(s);
    }
    let mut events = Events::with_capacity(64);
    let tick = (c.state_timeout / 4).clamp(Duration::from_millis(1), Duration::from_millis(10));
    let limits = c.limits;
    let base = Some(c.base_frame.as_str());
    // The last accepted stamp per stream: the EE pose, the joints, the robot state, then each
    // object and each camera.
    let mut order = vec![0u64; 3 + t.objects.len() + t.cameras.len()];
    let (objects_at, cameras_at) = (3, 3 + t.objects.len());
    while running.load(Ordering::Relaxed) {
        if let Err(e) = poll.poll(&mut events, Some(tick))
            && e.kind() != std::io::ErrorKind::Interrupted
        {
            log::error!("mio poll: {e}");
            std::thread::sleep(tick);
        }
        // Every subscription is drained on every wake-up (cheap when empty), so a readiness
        // edge missed between two polls costs at most one tick.
        drain(&subs.ee, &t.ee_pose, &inner, |m| {
            msg::validate_pose(&t.ee_pose, &m, &limits)?;
            msg::check_frame(&t.ee_pose, &m.header, base)?;
            msg::check_order(&t.ee_pose, &m.header, &mut order[0])?;
            let now = Instant::now();
            let mut s = inner.lock();
            s.last_ee = Some(now);
            s.ee = Some(m.clone());
            inner.record(&mut s, now, Record::Pose(m));
            inner.changed.notify_all();
            Ok(())
        });
        drain(&subs.joints, &t.joint_states, &inner, |m| {
            msg::validate_joint_state(&t.joint_states, &m, &limits)?;
            msg::check_order(&t.joint_states, &m.header, &mut order[1])?;
            let now = Instant::now();
            let mut s = inner.lock();
            s.last_joints = Some(now);
            s.joints = Some(m.clone());
            inner.record(&mut s, now, Record::JointState(m));
            inner.changed.notify_all();
            Ok(())
        });
        if let (Some(sub), Some(topic)) = (&subs.robot_state, &t.robot_state) {
            drain(sub, topic, &inner, |m| {
                let mode = msg::validate_robot_state(topic, &m)?;
                msg::check_order(topic, &m.header, &mut order[2])?;
                if let Some(want) = &c.end_effector_frame {
                    msg::check_frame(topic, &m.ee_t_k.header, Some(want)).map_err(|_| {
                        Rejected::field(
                            topic,
                            "ee_t_k.header.frame_id",
                            format!("{:?}, expected {want:?} (ros2.end_effector_frame)", m.ee_t_k.header.frame_id),
                        )
                    })?;
                }
                let mut s = inner.lock();
                s.last_robot_state = Some(Instant::now());
                s.robot_state_stop = msg::robot_state_stop(mode, &m);
                inner.changed.notify_all();
                Ok(())
            });
        }
        drain(&subs.gripper, &t.gripper_state, &inner, |m| {
            msg::validate_joint_state(&t.gripper_state, &m, &limits)?;
            // Finger encoders read a little below zero when the fingers touch (a simulated
            // gripper's contacts too): within a millimetre that is a closed gripper.
            const SLACK: f64 = 0.001;
            let width: f64 = m.position.iter().sum();
            if !(-SLACK..=0.2 + SLACK).contains(&width) {
                return Err(Rejected::field(&t.gripper_state, "position", format!("width {width} m outside [0, 0.2]")));
            }
            inner.lock().gripper_width = Some(width.clamp(0.0, 0.2));
            Ok(())
        });
        drain(&subs.twist, &t.spacemouse_twist, &inner, |m| {
            msg::validate_twist(&t.spacemouse_twist, &m, &limits)?;
            let mut s = inner.lock();
            s.twist_active = active_twist(&m, c.deadband).then(Instant::now);
            s.twist = m;
            Ok(())
        });
        drain(&subs.joy, &t.spacemouse_joy, &inner, |m| {
            msg::validate_joy(&t.spacemouse_joy, &m)?;
            let mut s = inner.lock();
            s.joy_active = m.buttons.contains(&1).then(Instant::now);
            s.buttons = m.buttons;
            Ok(())
        });
        drain(&subs.events, &t.operator_events, &inner, |m| {
            let e = OperatorText::parse(&m.data).map_err(|r| Rejected::field(&t.operator_events, "data", r))?;
            let mut s = inner.lock();
            let dropped = push_bounded(&mut s.texts, e);
            inner.changed.notify_all();
            match dropped {
                None => Ok(()),
                Some(old) => Err(Rejected::field(
                    &t.operator_events,
                    "data",
                    format!("more than {MAX_OPERATOR_TEXTS} operator events queued: {:?} dropped", old.to_text()),
                )),
            }
        });
        for (i, sub) in subs.objects.iter().enumerate() {
            let topic = &t.objects[i].topic;
            let last = &mut order[objects_at + i];
            drain(sub, topic, &inner, |m| {
                msg::validate_pose(topic, &m, &limits)?;
                msg::check_frame(topic, &m.header, base)?;
                msg::check_order(topic, &m.header, last)?;
                let mut s = inner.lock();
                if let Some(slot) = s.objects.get_mut(i) {
                    *slot = Some(m);
                }
                inner.changed.notify_all();
                Ok(())
            });
        }
        for (camera, sub) in &subs.raw {
            let (topic, frame) = (&t.cameras[*camera].topic, t.cameras[*camera].frame.as_deref());
            let last = &mut order[cameras_at + *camera];
            drain(sub, topic, &inner, |m| {
                msg::validate_image(topic, &m)?;
                msg::check_frame(topic, &m.header, frame)?;
                msg::check_order(topic, &m.header, last)?;
                let mut s = inner.lock();
                inner.record(&mut s, Instant::now(), Record::Image { camera: *camera, image: m });
                Ok(())
            });
        }
        for (camera, sub) in &subs.compressed {
            let (topic, frame) = (&t.cameras[*camera].topic, t.cameras[*camera].frame.as_deref());
            let last = &mut order[cameras_at + *camera];
            drain(sub, topic, &inner, |m| {
                msg::validate_compressed_image(topic, &m)?;
                msg::check_frame(topic, &m.header, frame)?;
                msg::check_order(topic, &m.header, last)?;
                let mut s = inner.lock();
                inner.record(&mut s, Instant::now(), Record::CompressedImage { camera: *camera, image: m });
                Ok(())
            });
        }
        // The watchdog.
        inner.trip_if_unsafe();
    }
}
