//! The operator UI's side of the topic contract ([`crate::events`]): what an operator console
//! needs to run episodes on the Franka through the same topics a foot pedal, a script or the
//! simulated node would use. It reads the reset requests the plugin publishes and publishes the
//! operator's texts: `reset_confirmed N` once the operator pressed Ready for the newest request,
//! `success`, `failure STAGE`, `counterfactual`.
//!
//! A Ready given before the request arrived is kept and answered when it arrives, and each
//! repetition of a confirmed request is confirmed again (the plugin repeats a request until it
//! hears the confirmation, so a confirmation lost on the way is sent again).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::Duration;

use ros2_client::Publisher;

use crate::config::{DdsConfig, QosConfig, Topics};
use crate::events::{OperatorText, ResetRequest};
use crate::msg::{StringMsg, types};
use crate::transport::{Transport, TransportError};

#[derive(Default)]
struct Shared {
    /// The newest reset request seen.
    request: Option<ResetRequest>,
    /// The operator pressed Ready before the request came: confirm the next new one.
    pending_ready: bool,
    /// The newest episode confirmed.
    confirmed: Option<u64>,
}

/// The operator UI's DDS node: reset requests in, operator texts out.
pub struct OperatorUi {
    shared: Arc<Mutex<Shared>>,
    events: Arc<Mutex<Publisher<StringMsg>>>,
    running: Arc<AtomicBool>,
    reader: Option<JoinHandle<()>>,
    _transport: Transport,
}

impl OperatorUi {
    /// Joins the domain of `dds` as node `mulligan_console` with the plugin's topics and QoS.
    pub fn new(dds: &DdsConfig, topics: &Topics, qos: &QosConfig) -> Result<Self, TransportError> {
        let dds = DdsConfig { node_name: "mulligan_console".into(), ..dds.clone() };
        let mut tr = Transport::new(&dds)?;
        let requests =
            tr.subscription::<StringMsg>(&topics.reset_request, types::STRING, qos.reset_request.profile())?;
        let events = Arc::new(Mutex::new(tr.publisher(
            &topics.operator_events,
            types::STRING,
            qos.operator_events.profile(),
        )?));
        let shared = Arc::new(Mutex::new(Shared::default()));
        let running = Arc::new(AtomicBool::new(true));
        let (s, e, r) = (shared.clone(), events.clone(), running.clone());
        let reader = std::thread::Builder::new()
            .name("console-dds".into())
            .spawn(move || {
                while r.load(Ordering::Relaxed) {
                    while let Ok(Some((m, _))) = requests.take() {
                        let request: ResetRequest = match serde_json::from_str(&m.data) {
                            Ok(q) => q,
                            Err(err) => {
                                log::warn!("console: a reset request that is not one: {err}");
                                continue;
                            }
                        };
                        let mut g = s.lock().unwrap_or_else(PoisonError::into_inner);
                        let episode = request.episode;
                        if g.request.as_ref().is_none_or(|q| q.episode <= episode) {
                            g.request = Some(request);
                        }
                        let new = g.confirmed.is_none_or(|c| episode > c);
                        if g.pending_ready && new {
                            g.pending_ready = false;
                            g.confirmed = Some(episode);
                        }
                        if g.confirmed == Some(episode) {
                            send(&e, &OperatorText::ResetConfirmed(episode));
                        }
                    }
                    std::thread::sleep(Duration::from_millis(2));
                }
            })
            .map_err(|err| TransportError::Dds { what: "console reader thread".into(), reason: err.to_string() })?;
        Ok(OperatorUi { shared, events, running, reader: Some(reader), _transport: tr })
    }

    /// The newest reset request seen.
    pub fn request(&self) -> Option<ResetRequest> {
        self.lock().request.clone()
    }

    /// A reset request that is not confirmed yet has arrived (the robot waits for Ready).
    pub fn waiting(&self) -> bool {
        let g = self.lock();
        g.request.as_ref().is_some_and(|q| g.confirmed.is_none_or(|c| q.episode > c))
    }

    /// The operator pressed Ready: confirms the newest request not confirmed yet, now if it has
    /// arrived, else when it does.
    pub fn ready(&self) {
        let mut g = self.lock();
        match g.request.as_ref().map(|q| q.episode) {
            Some(n) if g.confirmed.is_none_or(|c| n > c) => {
                g.confirmed = Some(n);
                drop(g);
                send(&self.events, &OperatorText::ResetConfirmed(n));
            }
            _ => g.pending_ready = true,
        }
    }

    /// Publishes one operator text (`success`, `failure STAGE`, `counterfactual`, ...).
    pub fn send(&self, text: &OperatorText) {
        send(&self.events, text);
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Shared> {
        self.shared.lock().unwrap_or_else(PoisonError::into_inner)
    }
}

fn send(events: &Mutex<Publisher<StringMsg>>, text: &OperatorText) {
    let p = events.lock().unwrap_or_else(PoisonError::into_inner);
    if let Err(e) = p.publish(StringMsg { data: text.to_text() }) {
        log::error!("console: could not publish {:?}: {e:?}", text.to_text());
    }
}

impl Drop for OperatorUi {
    fn drop(&mut self) {
        self.running.store(false, Ordering::Relaxed);
        if let Some(h) = self.reader.take() {
            let _ = h.join();
        }
    }
}
