//! The data that crosses Mulligan's layers, apart from any transport: the ROS 2 message types
//! (with their CDR encoding and `ros2msg` schema texts, [`cdr`]) and the records of an episode
//! ([`record`]). The robot plugins produce them, the store records and reads them; neither
//! depends on the other for it (copper-rs keeps its payloads in their own crates the same way).

pub mod cdr;
pub mod record;
