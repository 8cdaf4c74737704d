//! The ROS 2 side: one RustDDS participant (domain and interfaces from [`DdsConfig`]), one
//! ros2-client node whose Spinner runs on its own thread (without it discovery never matches),
//! and typed publishers and subscriptions by topic name.

use std::thread::JoinHandle;

use ros2_client::dds::rustdds::DomainParticipantBuilder;
use ros2_client::{Context, MessageTypeName, Name, Node, NodeName, NodeOptions, Publisher, QosProfile, Subscription};
use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::config::DdsConfig;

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

/// A ROS 2 node and its spinner thread.
pub struct Transport {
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
        let context = Context::from_domain_participant(participant).map_err(|e| dds("context")(format!("{e:?}")))?;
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
        Ok(Transport { node, spinner: Some(spinner) })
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
}
