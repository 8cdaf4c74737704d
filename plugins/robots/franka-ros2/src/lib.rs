//! Mulligan's Franka robot plugin over ROS 2, with no ROS installation: ros2-client on RustDDS.
//!
//! - [`FrankaRos2`] ([`plugin`]) implements the runner's [`mulligan_robot::Robot`] trait: it
//!   subscribes to the robot state (`sensor_msgs/JointState`, the end-effector
//!   `geometry_msgs/PoseStamped`, the gripper's joint states), tracked object poses, cameras
//!   (recorded, see [`FrankaRos2::take_records`]), the operator's SpaceMouse as spacenav
//!   publishes it (`geometry_msgs/Twist`, `sensor_msgs/Joy`) and operator events; it publishes
//!   end-effector targets to a Cartesian controller, gripper commands and reset requests.
//! - [`config`]: domain id, interfaces, topic names (franka_ros2's defaults), QoS, frames,
//!   limits; [`settings`]: the `[ros2]` TOML table a lab writes, checked key by key, that
//!   becomes a [`FrankaConfig`].
//! - [`msg`]: the messages (the recorder's own definitions where it records them) and their
//!   validation; [`events`]: the operator-event and reset-request texts.
//! - [`operator_ui`]: the operator console's side of the topic contract (reset requests in,
//!   confirmations and outcome texts out).
//! - [`transport`]: the participant, the node and its spinner, and what discovery knows of the
//!   other participants' endpoints (types, QoS).
//! - [`check`]: `mulligan robot check`, the readiness table of every topic.
//! - `sim_node` (feature `sim`, default): the simulated Franka, the MuJoCo scene of
//!   `mulligan-mujoco-sim` and its simulated operator behind the same topics; the
//!   `mulligan-sim-franka` binary runs it as its own process.
//!
//! **Gripper.** franka_ros2 drives the gripper through the `franka_msgs/action/Move` and
//! `Grasp` actions of `franka_gripper`; the plugin publishes a `sensor_msgs/JointState` command
//! on a configurable topic instead (position = opening width in m, effort = force in N, the
//! recorder's convention), which a small action bridge on the robot PC (or the simulator)
//! turns into goals: a topic keeps the control loop free of action round-trips.

pub mod check;
pub mod config;
pub mod events;
pub mod geom;
pub mod msg;
pub mod operator_ui;
pub mod plugin;
pub mod settings;
#[cfg(feature = "sim")]
pub mod sim_node;
pub mod transport;

pub use config::{DdsConfig, FrankaConfig};
pub use plugin::{FrankaError, FrankaRos2};
