//! # mulligan-learn
//!
//! The learners of Mulligan (Sec. 3.2 of the paper): the actor is a diffusion policy over action
//! chunks trained by behaviour cloning on D_h, the critic an IQL Q-function trained on D_all, and
//! at deployment the critic reranks N actor samples (best-of-N).
//!
//! - [`contract`]: the ONNX model contract (names, shapes, dtypes, sizes and scheduler in the
//!   metadata; see `MODELS.md`), checked on load with errors naming the field.
//! - [`ddim`]: the DDIM scheduler (diffusers' configuration fields).
//! - [`runtime`]: ONNX Runtime loaded at run time from the PyPI wheel's library.
//! - [`policy`]: actor / critic sessions and best-of-N sampling.
//! - [`data`]: training sets (chunks of D_h, chunk transitions of D_all) from the campaign store.
//! - [`nn`]: the built-in MLP actor and critic (candle: inference, export, camera encoders).
//! - [`train`]: BC and IQL training with a progress callback.
//! - [`fused`]: the MLPs' forward, backward and AdamW passes over preallocated buffers, which
//!   [`train`] runs.
//! - [`onnx`]: export of the built-in models to the contract, and signatures of ONNX files.
//! - [`external`]: running a campaign's own `train.command` and validating what it returns.
//! - [`rng`]: seeded noise.
#![warn(missing_docs)]

pub mod contract;
pub mod data;
pub mod ddim;
pub mod external;
pub mod fused;
pub mod nn;
pub mod onnx;
pub mod policy;
pub mod rng;
pub mod runtime;
pub mod supervise;
pub mod train;

pub use contract::{ActorSpec, CameraInput, ContractError, CriticSpec, Dims, Sensors};
pub use policy::{Actor, Critic, Decision, Frame, Policy, PolicyConfig, PolicyError};
pub use runtime::{Runtime, RuntimeError, SessionOptions};
