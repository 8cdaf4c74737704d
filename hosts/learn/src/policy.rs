//! Deployment: the actor and critic as ONNX Runtime sessions, checked against the contract on
//! load, and best-of-N sampling (eq. 1 of the paper).
//!
//! [`Policy::act`] draws N chunks from seeded Gaussian noise and denoises them with DDIM, **one
//! batched actor call (batch N) per denoising step**; the critic scores the first h actions of all
//! N chunks in **one** call; `mulligan_core::targets::best_of_n` picks the argmax, and the first h
//! actions of that chunk are the ones to execute. Without a critic (actor-only deployment, early
//! rounds and HG-DAgger) N must be 1. The same observation and seed give the same actions.
//!
//! A contract-2 model also sees cameras: [`Policy::act_seeing`] takes the latest frame of each
//! camera, made the size each model takes by its crop/resize rule once per decision (not once per
//! denoising step), and hands it over repeated N times or, for `image_batch = "shared"`, once.

use std::borrow::Cow;
use std::path::Path;

use mulligan_payload::pixels::Rgb8;
use ort::session::{Session, SessionInputValue};
use ort::value::TensorRef;

use crate::contract::{self, ActorSpec, CameraInput, ContractError, CriticSpec, ImageBatch, Sensors, names};
use crate::ddim::{DdimSchedule, SchedulerError};
use crate::rng::Gaussian;
use crate::runtime::{Runtime, RuntimeError, SessionOptions, session_signature};

/// Errors of loading or running a policy.
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    /// ONNX Runtime failed.
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    /// A model does not match the contract.
    #[error(transparent)]
    Contract(#[from] ContractError),
    /// The scheduler parameters are invalid.
    #[error(transparent)]
    Scheduler(#[from] SchedulerError),
    /// A model file could not be read.
    #[error("reading {path}: {source}")]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A bad argument (named by `field`).
    #[error("policy input `{field}`: {problem}")]
    Input {
        /// The argument.
        field: &'static str,
        /// What is wrong.
        problem: String,
    },
    /// A camera's frame is missing or cannot be made the size the model takes.
    #[error("camera `{camera}`: {problem}")]
    Camera {
        /// The camera.
        camera: String,
        /// What is wrong.
        problem: String,
    },
    /// A model returned something the contract does not allow (wrong size, NaN).
    #[error("{model} output `{field}`: {problem}")]
    Output {
        /// `actor` or `critic`.
        model: &'static str,
        /// The output.
        field: &'static str,
        /// What is wrong.
        problem: String,
    },
}

fn ort_err(what: &str) -> impl Fn(ort::Error) -> PolicyError + '_ {
    move |e| PolicyError::Runtime(RuntimeError::Ort { what: what.to_string(), message: e.to_string() })
}

fn read(path: &Path) -> Result<Vec<u8>, PolicyError> {
    std::fs::read(path).map_err(|source| PolicyError::Io { path: path.to_path_buf(), source })
}

/// A frame given to a policy: the camera's name and its pixels.
pub type Frame<'a> = (&'a str, &'a Rgb8);

/// A model's image inputs for one decision, channel first, each `batch` times.
#[derive(Debug, Default)]
struct Images {
    /// Per camera of the model, `[batch, 3, H, W]`.
    buffers: Vec<Vec<u8>>,
    /// The batch they were made for.
    batch: usize,
}

impl Images {
    /// Makes the inputs of `cameras` from `frames` for `samples` samples (one copy if shared).
    fn prepare(&mut self, sensors: &Sensors, frames: &[Frame], samples: usize) -> Result<(), PolicyError> {
        let batch = match sensors.image_batch {
            ImageBatch::PerSample => samples,
            ImageBatch::Shared => 1,
        };
        self.buffers.resize_with(sensors.cameras.len(), Vec::new);
        self.batch = batch;
        for (c, buf) in sensors.cameras.iter().zip(&mut self.buffers) {
            let Some((_, frame)) = frames.iter().find(|(name, _)| *name == c.name) else {
                let have: Vec<&str> = frames.iter().map(|(n, _)| *n).collect();
                return Err(PolicyError::Camera {
                    camera: c.name.clone(),
                    problem: format!("the model takes it but no frame of it was given (frames of {have:?})"),
                });
            };
            let fitted = frame
                .fit(c.fit, c.width, c.height)
                .map_err(|e| PolicyError::Camera { camera: c.name.clone(), problem: e.problem })?;
            let chw = fitted.to_chw();
            buf.clear();
            for _ in 0..batch {
                buf.extend_from_slice(&chw);
            }
        }
        Ok(())
    }

    /// The ONNX Runtime inputs, named `image.<camera>`, for a call of batch `b` (per-sample
    /// images must have been made for that batch).
    fn inputs<'v>(
        &'v self,
        sensors: &Sensors,
        b: usize,
        run: &impl Fn(ort::Error) -> PolicyError,
    ) -> Result<Vec<(Cow<'static, str>, SessionInputValue<'v>)>, PolicyError> {
        let cameras = &sensors.cameras;
        if self.buffers.len() != cameras.len() {
            return Err(PolicyError::Input { field: "images", problem: "no frames were given to the model".into() });
        }
        if self.batch != b && sensors.image_batch == ImageBatch::PerSample && !cameras.is_empty() {
            return Err(PolicyError::Input {
                field: "images",
                problem: format!("made for batches of {}, called with {b}", self.batch),
            });
        }
        let mut out = Vec::with_capacity(cameras.len());
        for (c, buf) in cameras.iter().zip(&self.buffers) {
            let shape = [self.batch, 3, c.height as usize, c.width as usize];
            let t = TensorRef::from_array_view((shape, buf.as_slice())).map_err(run)?;
            out.push((Cow::Owned(c.input_name()), t.into()));
        }
        Ok(out)
    }
}

/// The actor: a noise predictor in the contract.
#[derive(Debug)]
pub struct Actor {
    session: Session,
    spec: ActorSpec,
    images: Images,
}

impl Actor {
    /// Loads and checks the actor in `path`.
    pub fn load(rt: &Runtime, path: &Path, options: &SessionOptions) -> Result<Self, PolicyError> {
        Self::from_bytes(rt, &read(path)?, options, &path.display().to_string())
    }

    /// Loads and checks an actor from ONNX bytes (`what` names it in errors).
    pub fn from_bytes(rt: &Runtime, model: &[u8], options: &SessionOptions, what: &str) -> Result<Self, PolicyError> {
        let session = rt.session(model, options, what)?;
        let spec = contract::check_actor(&session_signature(&session)?)?;
        Ok(Self { session, spec, images: Images::default() })
    }

    /// The contract values.
    pub fn spec(&self) -> &ActorSpec {
        &self.spec
    }

    /// Makes the image inputs of the following calls from `frames` for batches of `samples`.
    pub fn set_frames(&mut self, frames: &[Frame], samples: usize) -> Result<(), PolicyError> {
        self.images.prepare(&self.spec.sensors, frames, samples)
    }

    /// One batched call: predicted noise `[B, H, A]` for `obs` `[B, O]`, `x` `[B, H, A]` and
    /// `timestep` `[B]` (row-major slices; B = `timestep.len()`), with the images of the last
    /// [`Actor::set_frames`] if the model takes cameras.
    pub fn predict_noise(&mut self, obs: &[f32], x: &[f32], timestep: &[i64]) -> Result<Vec<f32>, PolicyError> {
        let mut out = vec![0.0; x.len()];
        self.predict_noise_into(obs, x, timestep, &mut out)?;
        Ok(out)
    }

    fn predict_noise_into(&mut self, obs: &[f32], x: &[f32], t: &[i64], out: &mut [f32]) -> Result<(), PolicyError> {
        let d = self.spec.dims;
        let b = t.len();
        check_len("obs", obs.len(), b * d.obs_dim)?;
        check_len("noisy_action", x.len(), b * d.horizon * d.act_dim)?;
        let run = ort_err("running the actor");
        let mut inputs = self.images.inputs(&self.spec.sensors, b, &run)?;
        if d.obs_dim > 0 {
            let obs = TensorRef::from_array_view(([b, d.obs_dim], obs)).map_err(&run)?;
            inputs.push((Cow::Borrowed(names::OBS), obs.into()));
        }
        let xs = TensorRef::from_array_view(([b, d.horizon, d.act_dim], x)).map_err(&run)?;
        let ts = TensorRef::from_array_view(([b], t)).map_err(&run)?;
        inputs.push((Cow::Borrowed(names::NOISY_ACTION), xs.into()));
        inputs.push((Cow::Borrowed(names::TIMESTEP), ts.into()));
        let outputs = self.session.run(inputs).map_err(&run)?;
        let (_, eps) = outputs[names::NOISE].try_extract_tensor::<f32>().map_err(&run)?;
        let bad = |problem: String| PolicyError::Output { model: "actor", field: names::NOISE, problem };
        if eps.len() != out.len() {
            return Err(bad(format!("{} values, expected {}", eps.len(), out.len())));
        }
        if let Some(i) = eps.iter().position(|v| !v.is_finite()) {
            return Err(bad(format!("value {i} is {}", eps[i])));
        }
        out.copy_from_slice(eps);
        Ok(())
    }
}

/// The critic: Q(s, first h actions) in the contract.
#[derive(Debug)]
pub struct Critic {
    session: Session,
    spec: CriticSpec,
    images: Images,
}

impl Critic {
    /// Loads and checks the critic in `path`.
    pub fn load(rt: &Runtime, path: &Path, options: &SessionOptions) -> Result<Self, PolicyError> {
        Self::from_bytes(rt, &read(path)?, options, &path.display().to_string())
    }

    /// Loads and checks a critic from ONNX bytes.
    pub fn from_bytes(rt: &Runtime, model: &[u8], options: &SessionOptions, what: &str) -> Result<Self, PolicyError> {
        let session = rt.session(model, options, what)?;
        let spec = contract::check_critic(&session_signature(&session)?)?;
        Ok(Self { session, spec, images: Images::default() })
    }

    /// The contract values.
    pub fn spec(&self) -> &CriticSpec {
        &self.spec
    }

    /// Makes the image inputs of the following calls from `frames` for batches of `samples`.
    pub fn set_frames(&mut self, frames: &[Frame], samples: usize) -> Result<(), PolicyError> {
        self.images.prepare(&self.spec.sensors, frames, samples)
    }

    /// Q of a batch: `obs` `[B, O]`, `action` `[B, h, A]` (action units) → `[B]`, with the images
    /// of the last [`Critic::set_frames`] if the model takes cameras.
    pub fn q(&mut self, obs: &[f32], action: &[f32]) -> Result<Vec<f32>, PolicyError> {
        let d = self.spec.dims;
        let per = d.exec_horizon * d.act_dim;
        if !action.len().is_multiple_of(per) || action.is_empty() {
            return Err(PolicyError::Input {
                field: "action",
                problem: format!("{} values is not a positive multiple of h × act_dim = {per}", action.len()),
            });
        }
        let b = action.len() / per;
        check_len("obs", obs.len(), b * d.obs_dim)?;
        let run = ort_err("running the critic");
        let mut inputs = self.images.inputs(&self.spec.sensors, b, &run)?;
        if d.obs_dim > 0 {
            let o = TensorRef::from_array_view(([b, d.obs_dim], obs)).map_err(&run)?;
            inputs.push((Cow::Borrowed(names::OBS), o.into()));
        }
        let a = TensorRef::from_array_view(([b, d.exec_horizon, d.act_dim], action)).map_err(&run)?;
        inputs.push((Cow::Borrowed(names::ACTION), a.into()));
        let outputs = self.session.run(inputs).map_err(&run)?;
        let (_, q) = outputs[names::Q].try_extract_tensor::<f32>().map_err(&run)?;
        if q.len() != b {
            return Err(PolicyError::Output {
                model: "critic",
                field: names::Q,
                problem: format!("{} values, expected {b}", q.len()),
            });
        }
        Ok(q.to_vec())
    }
}

fn check_len(field: &'static str, got: usize, want: usize) -> Result<(), PolicyError> {
    if got == want {
        Ok(())
    } else {
        Err(PolicyError::Input { field, problem: format!("has {got} values, expected {want}") })
    }
}

/// How a policy samples.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PolicyConfig {
    /// N: chunks drawn per decision (1 without a critic).
    pub samples: usize,
    /// DDIM inference steps (1..=T).
    pub inference_steps: usize,
}

impl Default for PolicyConfig {
    fn default() -> Self {
        Self { samples: 32, inference_steps: 16 }
    }
}

/// One decision.
#[derive(Clone, Debug, PartialEq)]
pub struct Decision {
    /// The chosen chunk, `[H, A]` row-major, in action units.
    pub chunk: Vec<f32>,
    /// Its first h actions, `[h, A]`: the ones to execute.
    pub executed: Vec<f32>,
    /// Index of the chosen sample among the N.
    pub index: usize,
    /// The critic's Q of every sample (empty without a critic).
    pub q: Vec<f32>,
    /// All N chunks, `[N, H, A]`, in action units.
    pub samples: Vec<f32>,
}

/// An actor, optionally a critic, and the sampling buffers.
#[derive(Debug)]
pub struct Policy {
    actor: Actor,
    critic: Option<Critic>,
    schedule: DdimSchedule,
    samples: usize,
    obs: Vec<f32>,
    x: Vec<f32>,
    eps: Vec<f32>,
    t: Vec<i64>,
    first: Vec<f32>,
    /// The robot it is bound to ([`Policy::on_robot`]): its observation's length and where each
    /// of the model's values is in it.
    robot: Option<(usize, Vec<usize>)>,
    /// The model's values picked from the robot's observation.
    picked: Vec<f32>,
}

impl Policy {
    /// Best-of-N with a critic (`critic = Some`, N ≥ 1) or actor-only (`None`, N = 1).
    pub fn new(actor: Actor, critic: Option<Critic>, config: &PolicyConfig) -> Result<Self, PolicyError> {
        if let Some(c) = &critic {
            contract::check_pair(actor.spec(), c.spec())?;
        }
        if config.samples == 0 || config.samples > 4096 {
            return Err(PolicyError::Input {
                field: "samples",
                problem: format!("must be in 1..=4096, got {}", config.samples),
            });
        }
        if critic.is_none() && config.samples != 1 {
            return Err(PolicyError::Input {
                field: "samples",
                problem: format!(
                    "is {} but there is no critic to choose among them (actor-only needs 1)",
                    config.samples
                ),
            });
        }
        let schedule = DdimSchedule::new(&actor.spec().scheduler, config.inference_steps)?;
        let d = actor.spec().dims;
        let n = config.samples;
        Ok(Self {
            schedule,
            samples: n,
            obs: vec![0.0; n * d.obs_dim],
            x: vec![0.0; n * d.horizon * d.act_dim],
            eps: vec![0.0; n * d.horizon * d.act_dim],
            t: vec![0; n],
            first: vec![0.0; n * d.exec_horizon * d.act_dim],
            robot: None,
            picked: Vec::with_capacity(d.obs_dim),
            actor,
            critic,
        })
    }

    /// The actor.
    pub fn actor(&self) -> &Actor {
        &self.actor
    }

    /// The critic, if any.
    pub fn critic_mut(&mut self) -> Option<&mut Critic> {
        self.critic.as_mut()
    }

    /// The cameras the actor or the critic takes (each once, actor's first).
    pub fn cameras(&self) -> Vec<&CameraInput> {
        let mut out: Vec<&CameraInput> = Vec::new();
        let critic = self.critic.iter().flat_map(|c| &c.spec.sensors.cameras);
        for c in self.actor.spec.sensors.cameras.iter().chain(critic) {
            if !out.iter().any(|x| x.name == c.name) {
                out.push(c);
            }
        }
        out
    }

    /// Where each of the model's observation values is in a robot observation of `layout`
    /// (`mulligan.obs_layout` by name; without one, the whole observation in order, which must
    /// have `obs_dim` values).
    pub fn observation_indices(&self, layout: &[String]) -> Result<Vec<usize>, PolicyError> {
        let d = self.actor.spec.dims;
        match &self.actor.spec.sensors.obs_layout {
            None if layout.len() == d.obs_dim => Ok((0..d.obs_dim).collect()),
            None => Err(PolicyError::Input {
                field: "obs",
                problem: format!(
                    "the model takes {} observation values, the robot gives {} ({}); a model taking part of them names them in mulligan.obs_layout",
                    d.obs_dim,
                    layout.len(),
                    layout.join(", ")
                ),
            }),
            Some(names) => names
                .iter()
                .map(|n| {
                    layout.iter().position(|l| l == n).ok_or_else(|| PolicyError::Input {
                        field: "obs",
                        problem: format!(
                            "the model takes `{n}` (mulligan.obs_layout), which the robot's observation lacks ({})",
                            layout.join(", ")
                        ),
                    })
                })
                .collect(),
        }
    }

    /// Binds the policy to a robot whose observation's values are named `layout` (in order), so
    /// that [`Self::act_on_robot`] takes the values its models name from the robot's whole
    /// observation; an error naming a value the robot lacks ([`Self::observation_indices`]).
    pub fn on_robot(&mut self, layout: &[String]) -> Result<(), PolicyError> {
        self.robot = Some((layout.len(), self.observation_indices(layout)?));
        Ok(())
    }

    /// One decision from the robot's whole observation `robot_obs` and camera `frames`: the
    /// values the models take picked as [`Self::on_robot`] bound them (unbound: all of them, in
    /// order), then [`Self::act_seeing`].
    pub fn act_on_robot(&mut self, robot_obs: &[f64], frames: &[Frame], seed: u64) -> Result<Decision, PolicyError> {
        let mut picked = std::mem::take(&mut self.picked);
        picked.clear();
        match &self.robot {
            Some((len, _)) if robot_obs.len() != *len => {
                self.picked = picked;
                return Err(PolicyError::Input {
                    field: "obs",
                    problem: format!("the robot's observation has {} values, its layout {len}", robot_obs.len()),
                });
            }
            Some((_, index)) => picked.extend(index.iter().map(|&i| robot_obs[i] as f32)),
            None => picked.extend(robot_obs.iter().map(|&v| v as f32)),
        }
        let decision = self.act_seeing(&picked, frames, seed);
        self.picked = picked;
        decision
    }

    /// One decision for observation `obs` (`obs_dim` finite values) from noise seeded by `seed`,
    /// for models that take no camera.
    pub fn act(&mut self, obs: &[f32], seed: u64) -> Result<Decision, PolicyError> {
        self.act_seeing(obs, &[], seed)
    }

    /// One decision for observation `obs` and the latest `frames` of the cameras (each model
    /// takes those it names) from noise seeded by `seed`.
    pub fn act_seeing(&mut self, obs: &[f32], frames: &[Frame], seed: u64) -> Result<Decision, PolicyError> {
        let d = self.actor.spec.dims;
        check_len("obs", obs.len(), d.obs_dim)?;
        if let Some(i) = obs.iter().position(|v| !v.is_finite()) {
            return Err(PolicyError::Input { field: "obs", problem: format!("value {i} is {}", obs[i]) });
        }
        if d.obs_dim > 0 {
            for row in self.obs.chunks_exact_mut(d.obs_dim) {
                row.copy_from_slice(obs);
            }
        }
        // Images are made once per decision, for every denoising step and the critic.
        self.actor.set_frames(frames, self.samples)?;
        if let Some(c) = &mut self.critic {
            c.set_frames(frames, self.samples)?;
        }
        let mut g = Gaussian::new(seed);
        g.fill(&mut self.x);
        for j in 0..self.schedule.steps().len() {
            self.t.fill(self.schedule.steps()[j].timestep);
            self.actor.predict_noise_into(&self.obs, &self.x, &self.t, &mut self.eps)?;
            self.schedule.step(j, &self.eps, &mut self.x);
        }
        // Normalized [-1, 1] → action units.
        let mut samples = self.x.clone();
        let spec = &self.actor.spec;
        for step in samples.chunks_exact_mut(d.act_dim) {
            for ((v, &lo), &hi) in step.iter_mut().zip(&spec.action_low).zip(&spec.action_high) {
                *v = lo + (*v + 1.0) * 0.5 * (hi - lo);
            }
        }
        let chunk_len = d.horizon * d.act_dim;
        let first_len = d.exec_horizon * d.act_dim;
        let (index, q) = match &mut self.critic {
            None => (0, Vec::new()),
            Some(critic) => {
                for (dst, src) in self.first.chunks_exact_mut(first_len).zip(samples.chunks_exact(chunk_len)) {
                    dst.copy_from_slice(&src[..first_len]);
                }
                let q = critic.q(&self.obs, &self.first)?;
                let q64: Vec<f64> = q.iter().map(|&v| f64::from(v)).collect();
                let best = mulligan_core::targets::best_of_n(&q64).map_err(|e| PolicyError::Output {
                    model: "critic",
                    field: names::Q,
                    problem: e.to_string(),
                })?;
                (best as usize, q)
            }
        };
        let chunk = samples[index * chunk_len..(index + 1) * chunk_len].to_vec();
        Ok(Decision { executed: chunk[..first_len].to_vec(), chunk, index, q, samples })
    }

    /// The number of samples N.
    pub fn samples(&self) -> usize {
        self.samples
    }
}
