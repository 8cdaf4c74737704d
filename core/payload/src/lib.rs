//! The data that crosses Mulligan's layers, apart from any transport: the ROS 2 message types
//! (with their CDR encoding and `ros2msg` schema texts, [`cdr`]) and the records of an episode
//! ([`record`]); with the `pixels` feature, camera frames as RGB pixels (`pixels`) and made into
//! a policy's image inputs (`resample`). The robot plugins produce them, the store records and
//! reads them; neither depends on the other for it (copper-rs keeps its payloads in their own
//! crates the same way).

pub mod cdr;
#[cfg(feature = "pixels")]
pub mod pixels;
pub mod record;
#[cfg(feature = "pixels")]
pub mod resample;
