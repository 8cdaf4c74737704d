//! The ROS 2 side: one RustDDS participant (domain and interfaces from [`DdsConfig`]), one
//! ros2-client node whose Spinner runs on its own thread (without it discovery never matches),
//! and typed publishers and subscriptions by topic name; and what discovery knows of the other
//! participants' endpoints on a topic (their type and QoS), to tell a lab which ones would never
//! match.

use std::thread::JoinHandle;

use ros2_client::dds::rustdds::policy;
use ros2_client::dds::rustdds::{DomainParticipant, DomainParticipantBuilder};
use ros2_client::{Context, MessageTypeName, Name, Node, NodeName, NodeOptions, Publisher, QosProfile, Subscription};
use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::config::{DdsConfig, Durability, Qos, Reliability};

/// What can go wrong setting up ROS 2.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    /// A topic or node name ROS 2 does not accept.
    #[error("bad ROS 2 name {name:?}: {reason}")]
    Name {
        /// The name.
        name: String,
        /// Why.
        reason: String,
    },
    /// RustDDS or ros2-client refused.
    #[error("ROS 2 {what}: {reason}")]
    Dds {
        /// What was being done.
        what: String,
        /// The library's error.
        reason: String,
    },
}

/// Another participant's reader or writer on a topic, as discovery announced it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RemoteEndpoint {
    /// Its DDS type name (`sensor_msgs::msg::dds_::JointState_`).
    pub type_name: String,
    /// Its reliability (absent in the announcement: DDS's default, reliable for writers and best
    /// effort for readers).
    pub reliability: Reliability,
    /// Its durability (absent: volatile).
    pub durability: DurabilityKind,
}

/// A durability as DDS ranks them (a reader matches writers of its kind or stronger); the
/// plugin's own endpoints use the first two ([`Durability`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum DurabilityKind {
    /// Volatile.
    Volatile,
    /// Transient local.
    TransientLocal,
    /// Transient.
    Transient,
    /// Persistent.
    Persistent,
}

impl DurabilityKind {
    /// Its name (`transient_local`, ...).
    pub fn as_str(self) -> &'static str {
        match self {
            DurabilityKind::Volatile => "volatile",
            DurabilityKind::TransientLocal => "transient_local",
            DurabilityKind::Transient => "transient",
            DurabilityKind::Persistent => "persistent",
        }
    }
}

impl From<Durability> for DurabilityKind {
    fn from(d: Durability) -> Self {
        match d {
            Durability::Volatile => DurabilityKind::Volatile,
            Durability::TransientLocal => DurabilityKind::TransientLocal,
        }
    }
}

fn endpoint(type_name: &str, qos: &ros2_client::dds::rustdds::QosPolicies, writer: bool) -> RemoteEndpoint {
    RemoteEndpoint {
        type_name: type_name.to_owned(),
        reliability: match qos.reliability() {
            Some(policy::Reliability::Reliable { .. }) => Reliability::Reliable,
            Some(policy::Reliability::BestEffort) => Reliability::BestEffort,
            None if writer => Reliability::Reliable,
            None => Reliability::BestEffort,
        },
        durability: match qos.durability() {
            None | Some(policy::Durability::Volatile) => DurabilityKind::Volatile,
            Some(policy::Durability::TransientLocal) => DurabilityKind::TransientLocal,
            Some(policy::Durability::Transient) => DurabilityKind::Transient,
            Some(policy::Durability::Persistent) => DurabilityKind::Persistent,
        },
    }
}

/// Why a reader asking for `requested` never matches a writer offering `offered` (DDS's
/// request-offered rules for reliability and durability), naming the setting; `None` when they
/// match.
/// (Deadline, liveliness and ownership are not compared: the plugin sets none of them, and a
/// reader or writer that does is reported as silent rather than explained.)
pub fn qos_mismatch(
    requested: (Reliability, DurabilityKind),
    offered: (Reliability, DurabilityKind),
) -> Option<String> {
    if requested.0 == Reliability::Reliable && offered.0 == Reliability::BestEffort {
        return Some("reliability: the reader asks for reliable, the writer offers best_effort".into());
    }
    if requested.1 > offered.1 {
        return Some(format!(
            "durability: the reader asks for {}, the writer offers {}",
            requested.1.as_str(),
            offered.1.as_str()
        ));
    }
    None
}

impl Qos {
    /// Its reliability and durability, as [`qos_mismatch`] takes them.
    pub fn kinds(self) -> (Reliability, DurabilityKind) {
        (self.reliability, self.durability.into())
    }
}

/// A ROS 2 node and its spinner thread.
pub struct Transport {
    participant: DomainParticipant,
    node: Node,
    spinner: Option<JoinHandle<()>>,
}

fn dds(what: impl Into<String>) -> impl FnOnce(String) -> TransportError {
    let what = what.into();
    move |reason| TransportError::Dds { what, reason }
}

/// Splits `/a/b/c` into the namespace `/a/b` and the base name `c` ros2-client's [`Name`] takes.
pub fn topic_name(topic: &str) -> Result<Name, TransportError> {
    let bad = |reason: &str| TransportError::Name { name: topic.to_owned(), reason: reason.to_owned() };
    let (ns, base) = match topic.rfind('/') {
        Some(0) => ("/", &topic[1..]),
        Some(i) => (&topic[..i], &topic[i + 1..]),
        None => ("", topic),
    };
    Name::new(ns, base).map_err(|e| bad(&format!("{e:?}")))
}

impl Transport {
    /// Creates the participant and the node and starts the spinner.
    pub fn new(config: &DdsConfig) -> Result<Self, TransportError> {
        let mut builder = DomainParticipantBuilder::new(config.domain_id);
        if !config.only_networks.is_empty() {
            builder = builder.with_only_networks(config.only_networks.iter().copied());
        }
        let participant = builder.build().map_err(|e| dds("participant")(format!("{e:?}")))?;
        let context =
            Context::from_domain_participant(participant.clone()).map_err(|e| dds("context")(format!("{e:?}")))?;
        let name = NodeName::new(&config.namespace, &config.node_name).map_err(|e| TransportError::Name {
            name: format!("{}/{}", config.namespace, config.node_name),
            reason: format!("{e:?}"),
        })?;
        let mut node = context
            .new_node(name, NodeOptions::new().enable_rosout(false))
            .map_err(|e| dds("node")(format!("{e:?}")))?;
        let spinner = node.spinner().map_err(|e| dds("spinner")(format!("{e:?}")))?;
        let spinner = std::thread::Builder::new()
            .name("ros2-spinner".into())
            .spawn(move || {
                if let Err(e) = futures::executor::block_on(spinner.spin()) {
                    log::error!("ROS 2 spinner stopped: {e:?}");
                }
            })
            .map_err(|e| dds("spinner thread")(e.to_string()))?;
        Ok(Transport { participant, node, spinner: Some(spinner) })
    }

    /// A publisher of `ty` on `topic`.
    pub fn publisher<M: Serialize>(
        &mut self,
        topic: &str,
        ty: (&str, &str),
        qos: QosProfile,
    ) -> Result<Publisher<M>, TransportError> {
        let t = self
            .node
            .create_topic(&topic_name(topic)?, MessageTypeName::new(ty.0, ty.1), &qos)
            .map_err(|e| dds(format!("topic {topic}"))(format!("{e:?}")))?;
        self.node.create_publisher(&t, Some(qos)).map_err(|e| dds(format!("publisher {topic}"))(format!("{e:?}")))
    }

    /// A subscription to `ty` on `topic`.
    pub fn subscription<M: DeserializeOwned + 'static>(
        &mut self,
        topic: &str,
        ty: (&str, &str),
        qos: QosProfile,
    ) -> Result<Subscription<M>, TransportError> {
        let t = self
            .node
            .create_topic(&topic_name(topic)?, MessageTypeName::new(ty.0, ty.1), &qos)
            .map_err(|e| dds(format!("topic {topic}"))(format!("{e:?}")))?;
        self.node.create_subscription(&t, Some(qos)).map_err(|e| dds(format!("subscription {topic}"))(format!("{e:?}")))
    }

    /// The node (for matched-endpoint counts).
    pub fn node(&self) -> &Node {
        &self.node
    }

    /// The other participants' writers on `topic` (a ROS 2 name, `/a/b`) discovery knows of.
    pub fn remote_writers(&self, topic: &str) -> Vec<RemoteEndpoint> {
        let dds = format!("rt{topic}");
        self.participant
            .discovered_writers()
            .iter()
            .filter(|w| w.publication_topic_data.topic_name == dds)
            .map(|w| endpoint(&w.publication_topic_data.type_name, &w.publication_topic_data.qos(), true))
            .collect()
    }

    /// The other participants' readers on `topic`.
    pub fn remote_readers(&self, topic: &str) -> Vec<RemoteEndpoint> {
        let dds = format!("rt{topic}");
        self.participant
            .discovered_readers()
            .iter()
            .filter(|r| *r.subscription_topic_data.topic_name() == dds)
            .map(|r| endpoint(r.subscription_topic_data.type_name(), &r.subscription_topic_data.qos(), false))
            .collect()
    }
}

impl Drop for Transport {
    fn drop(&mut self) {
        self.node.stop_spinner();
        if let Some(h) = self.spinner.take() {
            let _ = h.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn topic_names_split_into_namespace_and_base() {
        assert!(topic_name("/joint_states").is_ok());
        assert!(topic_name("/franka_robot_state_broadcaster/current_pose").is_ok());
        assert!(topic_name("/bad//name").is_err());
    }

    #[test]
    fn qos_mismatches_follow_the_request_offered_rules() {
        use DurabilityKind::*;
        use Reliability::*;
        assert_eq!(qos_mismatch((BestEffort, Volatile), (Reliable, TransientLocal)), None);
        assert_eq!(qos_mismatch((Reliable, Volatile), (Reliable, Volatile)), None);
        assert!(qos_mismatch((Reliable, Volatile), (BestEffort, Volatile)).unwrap().starts_with("reliability:"));
        assert!(qos_mismatch((BestEffort, TransientLocal), (Reliable, Volatile)).unwrap().starts_with("durability:"));
        // A remote reader asking for transient (stronger than transient-local) is not matched
        // by the plugin's transient-local writer.
        let m = qos_mismatch((Reliable, Transient), (Reliable, TransientLocal)).unwrap();
        assert!(m.contains("transient,") && m.contains("transient_local"), "{m}");
        assert_eq!(qos_mismatch((Reliable, TransientLocal), (Reliable, Persistent)), None);
    }
}
