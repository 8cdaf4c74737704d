//! The built-in trainer (HiL-IDQL, Sec. 3.2): the actor by BC on D_h, the critic by IQL on D_all,
//! decoupled (no gradient passes between them), both with AdamW on the CPU. The MLPs train
//! through [`crate::fused`] (each layer's forward and backward pass and AdamW over buffers
//! allocated once); the networks' candle form ([`crate::nn`]) holds the result, and candle's
//! autograd trains only the camera encoders.
//!
//! **Actor** — the denoising loss of DDPM/Diffusion Policy in its clean-sample form: for a D_h
//! sample (s, a_{t:t+H}) with the chunk x_0 normalized to [−1, 1] per action dimension (bounds
//! from D_h), a timestep k ~ U{0..T−1} and ε ~ N(0, I): `x_k = √ᾱ_k x_0 + √(1−ᾱ_k) ε`, loss
//! `‖x̂_θ(s, x_k, k) − x_0‖²` (mean over the chunk). The exported graph turns x̂ into the
//! contract's ε (see [`crate::nn::ActorNet`]).
//!
//! **Critic** — per step, on a minibatch of D_all samples (s, a_{t:t+h}):
//! - Q is regressed (MSE) onto λ-return targets y^λ over chunks (eq. 3): per episode and per chunk
//!   phase o ∈ 0..h, the frames o, o+h, o+2h… form a chunk sequence whose rewards and discounts
//!   are `mulligan_core::targets::chunk_rewards` (discount 0 after a terminal success, γ^len after
//!   a truncation) and whose bootstrap values are the current V at the state after each chunk (the
//!   episode's last observation when the chunk runs past the end);
//!   `mulligan_core::targets::lambda_returns` gives the targets. They are **recomputed from the
//!   current V every `target_interval` critic steps** (and at step 0), with λ from
//!   `LambdaSchedule::Linear { start: lambda_start, anneal_steps: lambda_anneal_steps }`, so λ
//!   goes from near 1 to 0 and the target becomes eq. 2.
//! - V (DIVL): the value head is categorical over `bins` bins; its loss is the expectile-weighted
//!   cross-entropy `|τ − 1[u < 0]| · CE(Π(Q), p_V)` with `u = Q − V`, the weights from
//!   `mulligan_core::targets::expectile_weights` (τ > 0.5) and Π the HL-Gauss projection
//!   `mulligan_core::targets::categorical_projection` of the current (detached) Q. For a
//!   one-bin-wide σ → 0 and a fine support this is expectile regression of V onto Q.
//!
//! **Cameras** — a training set with camera images ([`TrainingSet::with_images`]) gives both
//! networks a convolutional encoder per camera ([`crate::nn::Encoder`]), trained end to end: the
//! actor's by the BC loss, the critic's by its Q and V losses together. Each minibatch gathers
//! its samples' frames; their features go into the fused MLPs, and the gradient the MLPs send
//! back to them is pushed through candle's graph of the encoders (the surrogate loss
//! `Σ features · gradient`) into the encoders' own AdamW.
//!
//! Threads: each minibatch is worked in two fixed halves, on two of rayon's threads when it has
//! them (`RAYON_NUM_THREADS`; default every core), with the same bits on one thread or two
//! ([`crate::fused::Halves`]). `cargo bench -p mulligan-learn --bench train` times both beside
//! PyTorch.
//!
//! Every random choice (initialization, minibatches, timesteps, noise) comes from the seed. A
//! non-finite loss stops training with [`TrainError::NonFinite`]. Progress (step, loss) goes to a
//! callback every `report_every` steps.

use std::time::Instant;

use candle_core::{Device, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use mulligan_core::targets::{
    LambdaSchedule, categorical_projection, chunk_rewards, expectile_weights, lambda_returns,
};

use crate::contract::{ActorSpec, CriticSpec, Dims, ImageBatch, Sensors};
use crate::data::{Samples, TrainingSet};
use crate::ddim::DdimConfig;
use crate::fused::{self, Replica};
use crate::nn::{ActorNet, ActorShape, CriticNet, CriticShape, Encoder, LOG_SCALE_MAX, Standardize};
use crate::rng::Gaussian;

/// What the seed is mixed with for each of the trainer's random streams (the networks'
/// initialization takes the seed itself), so no two streams coincide.
pub mod salt {
    /// The actor's minibatches, timesteps and noise.
    pub const ACTOR_BATCHES: u64 = 0x5eed_ac70;
    /// The critic's minibatches.
    pub const CRITIC_BATCHES: u64 = 0xc217_1c00;
}

/// Errors of training.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// A bad configuration value.
    #[error("training config `{field}`: {problem}")]
    Config {
        /// The field.
        field: &'static str,
        /// What is wrong.
        problem: String,
    },
    /// The loss became NaN or infinite.
    #[error("{model} training diverged at step {step}: loss is {loss}")]
    NonFinite {
        /// `actor` or `critic`.
        model: &'static str,
        /// The step.
        step: usize,
        /// The loss.
        loss: f64,
    },
    /// The training set has nothing to train on.
    #[error("{model}: the training set has no {what}")]
    Empty {
        /// `actor` or `critic`.
        model: &'static str,
        /// e.g. `D_h frames`.
        what: &'static str,
    },
    /// A tensor operation failed.
    #[error("tensor: {0}")]
    Tensor(#[from] candle_core::Error),
    /// The core's target math rejected an input.
    #[error("critic targets: {0}")]
    Targets(#[from] mulligan_core::Error),
}

/// One progress report.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Progress {
    /// `actor` or `critic`.
    pub model: &'static str,
    /// Steps done.
    pub step: usize,
    /// Steps in total.
    pub steps: usize,
    /// The loss of this step.
    pub loss: f64,
}

/// Actor training settings.
#[derive(Clone, Debug, PartialEq)]
pub struct ActorConfig {
    /// Chunk length H.
    pub horizon: usize,
    /// Executed actions h (recorded in the contract).
    pub exec_horizon: usize,
    /// Hidden widths.
    pub hidden: Vec<usize>,
    /// Timestep embedding width.
    pub time_embed: usize,
    /// The noise scheduler.
    pub scheduler: DdimConfig,
    /// AdamW steps.
    pub steps: usize,
    /// Minibatch size.
    pub batch: usize,
    /// Learning rate.
    pub lr: f64,
    /// AdamW weight decay.
    pub weight_decay: f64,
    /// Seed of every random choice.
    pub seed: u64,
    /// Report every this many steps (0 = never).
    pub report_every: usize,
}

impl Default for ActorConfig {
    fn default() -> Self {
        Self {
            horizon: 16,
            exec_horizon: 8,
            hidden: vec![256, 256],
            time_embed: 32,
            scheduler: DdimConfig::default(),
            steps: 2000,
            batch: 256,
            lr: 1e-3,
            weight_decay: 1e-6,
            seed: 0,
            report_every: 100,
        }
    }
}

/// Critic training settings.
#[derive(Clone, Debug, PartialEq)]
pub struct CriticConfig {
    /// Chunk length H (recorded in the contract).
    pub horizon: usize,
    /// Executed, scored and bootstrapped actions h.
    pub exec_horizon: usize,
    /// Hidden widths.
    pub hidden: Vec<usize>,
    /// Value-head bins.
    pub bins: u32,
    /// Value support.
    pub v_min: f64,
    /// Value support.
    pub v_max: f64,
    /// HL-Gauss σ as a multiple of the bin width (0 = two-hot).
    pub sigma_bins: f64,
    /// Discount γ per step.
    pub gamma: f64,
    /// Expectile τ (> 0.5).
    pub tau: f64,
    /// λ at step 0.
    pub lambda_start: f64,
    /// Steps over which λ anneals to 0.
    pub lambda_anneal_steps: u64,
    /// Targets are recomputed from the current V every this many steps.
    pub target_interval: usize,
    /// AdamW steps.
    pub steps: usize,
    /// Minibatch size.
    pub batch: usize,
    /// Learning rate.
    pub lr: f64,
    /// Seed.
    pub seed: u64,
    /// Report every this many steps (0 = never).
    pub report_every: usize,
}

impl Default for CriticConfig {
    fn default() -> Self {
        Self {
            horizon: 16,
            exec_horizon: 8,
            hidden: vec![256, 256],
            bins: 51,
            v_min: 0.0,
            v_max: 1.0,
            sigma_bins: 0.75,
            gamma: 0.99,
            tau: 0.7,
            lambda_start: 0.95,
            lambda_anneal_steps: 1000,
            target_interval: 100,
            steps: 2000,
            batch: 256,
            lr: 3e-4,
            seed: 0,
            report_every: 100,
        }
    }
}

/// What a training run did.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainReport {
    /// Loss of every step.
    pub losses: Vec<f64>,
    /// Training samples per second (steps × batch / wall time).
    pub samples_per_sec: f64,
}

/// A trained actor and its contract values.
#[derive(Clone, Debug)]
pub struct TrainedActor {
    /// The network.
    pub net: ActorNet,
    /// The contract values (sizes, scheduler, action bounds).
    pub spec: ActorSpec,
    /// The run.
    pub report: TrainReport,
}

/// A trained critic and its contract values.
#[derive(Clone, Debug)]
pub struct TrainedCritic {
    /// The networks.
    pub net: CriticNet,
    /// The contract values.
    pub spec: CriticSpec,
    /// The run.
    pub report: TrainReport,
}

fn cfg_err(field: &'static str, problem: impl Into<String>) -> TrainError {
    TrainError::Config { field, problem: problem.into() }
}

fn check_common(
    horizon: usize,
    exec: usize,
    hidden: &[usize],
    steps: usize,
    batch: usize,
    lr: f64,
) -> Result<(), TrainError> {
    if horizon == 0 {
        return Err(cfg_err("horizon", "must be at least 1"));
    }
    if exec == 0 || exec > horizon {
        return Err(cfg_err("exec_horizon", format!("must be in 1..={horizon}, got {exec}")));
    }
    if hidden.is_empty() || hidden.contains(&0) {
        return Err(cfg_err("hidden", "needs at least one layer, all wider than 0"));
    }
    if steps == 0 {
        return Err(cfg_err("steps", "must be at least 1"));
    }
    if batch == 0 {
        return Err(cfg_err("batch", "must be at least 1"));
    }
    if !(lr > 0.0 && lr.is_finite()) {
        return Err(cfg_err("lr", format!("must be positive, got {lr}")));
    }
    Ok(())
}

/// What models trained on `data` see: its cameras (taken once per call, as the exported graphs
/// do) and its observation's names, if it was narrowed to them.
fn sensors_of(data: &TrainingSet) -> Sensors {
    let cameras = data.cameras().to_vec();
    let image_batch = if cameras.is_empty() { ImageBatch::default() } else { ImageBatch::Shared };
    Sensors { cameras, obs_layout: data.obs_layout().map(<[String]>::to_vec), image_batch }
}

/// Each camera's images of `frames`, `[frames.len(), 3, height, width]` (f32 0..=255).
fn images(data: &TrainingSet, frames: &[usize]) -> Result<Vec<Tensor>, TrainError> {
    let mut out = Vec::with_capacity(data.cameras().len());
    for (k, c) in data.cameras().iter().enumerate() {
        let shape = (frames.len(), 3, c.height as usize, c.width as usize);
        out.push(Tensor::from_vec(data.images_of(k, frames), shape, &Device::Cpu)?);
    }
    Ok(out)
}

fn report(cb: &mut dyn FnMut(&Progress), model: &'static str, every: usize, step: usize, steps: usize, loss: f64) {
    if every > 0 && (step.is_multiple_of(every) || step == steps) {
        cb(&Progress { model, step, steps, loss });
    }
}

/// Trains the actor by BC on the D_h frames of `data`.
pub fn train_actor(
    data: &TrainingSet,
    cfg: &ActorConfig,
    progress: &mut dyn FnMut(&Progress),
) -> Result<TrainedActor, TrainError> {
    check_common(cfg.horizon, cfg.exec_horizon, &cfg.hidden, cfg.steps, cfg.batch, cfg.lr)?;
    if cfg.time_embed < 2 || !cfg.time_embed.is_multiple_of(2) {
        return Err(cfg_err("time_embed", format!("must be even and at least 2, got {}", cfg.time_embed)));
    }
    cfg.scheduler.validate().map_err(|e| cfg_err("scheduler", e.to_string()))?;
    let (o, a, h) = (data.obs_dim(), data.act_dim(), cfg.horizon);
    let samples = data.bc_samples(h);
    if samples.len == 0 {
        return Err(TrainError::Empty { model: "actor", what: "D_h frames" });
    }
    // Per-dimension action bounds over D_h, widened so no dimension is degenerate.
    let mut low = vec![f32::INFINITY; a];
    let mut high = vec![f32::NEG_INFINITY; a];
    for step in samples.actions.chunks_exact(a) {
        for (j, &v) in step.iter().enumerate() {
            low[j] = low[j].min(v);
            high[j] = high[j].max(v);
        }
    }
    for (l, hi) in low.iter_mut().zip(high.iter_mut()) {
        let pad = ((*hi - *l) * 0.01).max(1e-3);
        *l -= pad;
        *hi += pad;
    }
    let normalized: Vec<f32> = samples
        .actions
        .chunks_exact(a)
        .flat_map(|s| {
            s.iter().zip(&low).zip(&high).map(|((&v, &l), &hi)| 2.0 * (v - l) / (hi - l) - 1.0).collect::<Vec<_>>()
        })
        .collect();
    let obs_norm = Standardize::fit(&samples.obs, o);
    let shape = ActorShape {
        obs_dim: o,
        act_dim: a,
        horizon: h,
        time_embed: cfg.time_embed,
        hidden: cfg.hidden.clone(),
        cameras: data.cameras().to_vec(),
    };
    let net = ActorNet::new(shape, obs_norm, &cfg.scheduler, cfg.seed)?;
    let (b, chunk) = (cfg.batch, h * a);
    let mut encoders = Encoders::new(&net.encoders, cfg.lr, cfg.weight_decay)?;
    let feats = encoders.features;
    let mut halves = fused::Halves::new(b, |rows| -> Result<_, TrainError> {
        let mlp = fused::Mlp::from_candle(&net.mlp, rows)?;
        let dx = vec![0f32; if feats > 0 { rows * mlp.input_dim() } else { 0 }];
        Ok(ActorPart { dy: vec![0f32; rows * chunk], dx, mlp })
    })?;
    let mut opt = fused::AdamW::new(&[&halves.parts[0].mlp], cfg.lr, cfg.weight_decay);
    let ac = cfg.scheduler.alphas_cumprod();
    let tcount = cfg.scheduler.num_train_timesteps;
    let mut rng = Gaussian::new(cfg.seed ^ salt::ACTOR_BATCHES);
    let (mut bo, mut bx, mut be, mut b0) =
        (vec![0f32; b * o], vec![0f32; b * chunk], vec![0f32; b * chunk], vec![0f32; b * chunk]);
    let mut bt = vec![0usize; b];
    let mut bf = vec![0usize; b];
    // [sin(k·f), cos(k·f)] of every training timestep k.
    let embedding: Vec<f32> = (0..tcount)
        .flat_map(|k| {
            let args = net.freqs.iter().map(move |&f| k as f32 * f);
            args.clone().map(f32::sin).chain(args.map(f32::cos))
        })
        .collect();
    let mut losses = Vec::with_capacity(cfg.steps);
    let start = Instant::now();
    for step in 1..=cfg.steps {
        rng.fill(&mut be);
        for i in 0..b {
            let k = rng.below(samples.len);
            let t = rng.below(tcount);
            bt[i] = t;
            bf[i] = samples.frames[k];
            bo[i * o..(i + 1) * o].copy_from_slice(&samples.obs[k * o..(k + 1) * o]);
            let (sa, s1a) = (ac[t].sqrt() as f32, (1.0 - ac[t]).sqrt() as f32);
            b0[i * chunk..(i + 1) * chunk].copy_from_slice(&normalized[k * chunk..(k + 1) * chunk]);
            for j in 0..chunk {
                bx[i * chunk + j] = sa * normalized[k * chunk + j] + s1a * be[i * chunk + j];
            }
        }
        let seen = encoders.forward(data, &bf)?;
        let batch = ActorBatch {
            norm: &net.obs_norm,
            obs: &bo,
            features: &seen.values,
            x: &bx,
            t: &bt,
            x0: &b0,
            embedding: &embedding,
            rows: b,
        };
        let [s0, s1] = halves.run(|part, rows| part.step(&batch, rows));
        let l = (s0 + s1) / (b * chunk) as f64;
        if !l.is_finite() {
            return Err(TrainError::NonFinite { model: "actor", step, loss: l });
        }
        halves.sum_gradients();
        opt.step(&mut halves.parts[0].mlps());
        halves.sync();
        let width = halves.parts[0].mlp.input_dim();
        let rows = halves.parts.iter().zip(&halves.rows).flat_map(|(p, r)| p.dx[..r.len() * width].chunks_exact(width));
        encoders.step(&seen, rows, o)?;
        losses.push(l);
        report(progress, "actor", cfg.report_every, step, cfg.steps, l);
    }
    halves.parts[0].mlp.write_to(&net.mlp)?;
    let secs = start.elapsed().as_secs_f64().max(1e-9);
    let spec = ActorSpec {
        dims: Dims { obs_dim: o, act_dim: a, horizon: h, exec_horizon: cfg.exec_horizon },
        sensors: sensors_of(data),
        scheduler: cfg.scheduler.clone(),
        action_low: low,
        action_high: high,
    };
    Ok(TrainedActor { net, spec, report: TrainReport { losses, samples_per_sec: (cfg.steps * b) as f64 / secs } })
}

/// λ-return targets (eq. 3) for every frame of `data`, in [`TrainingSet::critic_samples`] order,
/// bootstrapping from `values` (V at every frame's observation, same order).
pub fn lambda_targets(
    data: &TrainingSet,
    values: &[f64],
    gamma: f64,
    exec_horizon: usize,
    lambda: f64,
) -> Result<Vec<f64>, TrainError> {
    if values.len() != data.frames() {
        return Err(cfg_err(
            "values",
            format!("has {} values, the training set {} frames", values.len(), data.frames()),
        ));
    }
    let h = u32::try_from(exec_horizon).map_err(|_| cfg_err("exec_horizon", "too large"))?;
    let mut out = vec![0.0; values.len()];
    let mut base = 0;
    for e in data.episodes() {
        let t_len = e.rewards.len();
        let v = &values[base..base + t_len];
        for phase in 0..exec_horizon.min(t_len) {
            let c = chunk_rewards(&e.rewards[phase..], gamma, h, e.terminated)?;
            let boot: Vec<f64> =
                (0..c.sums.len()).map(|k| v[(phase + (k + 1) * exec_horizon).min(t_len - 1)]).collect();
            let g = lambda_returns(&c.sums, &c.discounts, &boot, lambda)?;
            for (k, y) in g.into_iter().enumerate() {
                out[base + phase + k * exec_horizon] = y;
            }
        }
        base += t_len;
    }
    Ok(out)
}

/// V at every critic sample's state, through `heads`' value MLP in blocks of its rows (the
/// encoders' features from candle).
fn values_of(
    heads: &mut CriticHeads,
    net: &CriticNet,
    encoders: &Encoders,
    divl: &Divl,
    data: &TrainingSet,
    samples: &Samples,
) -> Result<Vec<f64>, TrainError> {
    let (o, sd) = (data.obs_dim(), heads.state_dim);
    let (rows_per, bins) = (heads.dq.len().max(1), divl.centers.len());
    let feats = sd - o;
    let mut out = Vec::with_capacity(samples.len);
    let mut soft = vec![0f32; bins];
    for (obs, frames) in samples.obs.chunks(rows_per * o).zip(samples.frames.chunks(rows_per)) {
        let seen = encoders.forward(data, frames)?;
        let n = frames.len();
        for (i, row) in heads.v.input_mut(n).chunks_exact_mut(sd).enumerate() {
            net.obs_norm.apply_row(&obs[i * o..(i + 1) * o], &mut row[..o]);
            row[o..].copy_from_slice(&seen.values[i * feats..(i + 1) * feats]);
        }
        for logits in heads.v.forward(n).chunks_exact(bins) {
            divl.softmax(logits, &mut soft);
            out.push(f64::from(soft.iter().zip(&divl.centers).map(|(p, c)| p * c).sum::<f32>()));
        }
    }
    Ok(out)
}

/// Trains the critic (Q with eq. 4's rescaling, DIVL V) by IQL on all frames of `data`.
pub fn train_critic(
    data: &TrainingSet,
    cfg: &CriticConfig,
    progress: &mut dyn FnMut(&Progress),
) -> Result<TrainedCritic, TrainError> {
    check_common(cfg.horizon, cfg.exec_horizon, &cfg.hidden, cfg.steps, cfg.batch, cfg.lr)?;
    if !(cfg.tau > 0.5 && cfg.tau < 1.0) {
        return Err(cfg_err("tau", format!("must be in (0.5, 1), got {}", cfg.tau)));
    }
    if !(0.0..=1.0).contains(&cfg.gamma) {
        return Err(cfg_err("gamma", format!("must be in [0, 1], got {}", cfg.gamma)));
    }
    if !(cfg.sigma_bins >= 0.0 && cfg.sigma_bins.is_finite()) {
        return Err(cfg_err("sigma_bins", format!("must be >= 0, got {}", cfg.sigma_bins)));
    }
    if cfg.target_interval == 0 {
        return Err(cfg_err("target_interval", "must be at least 1"));
    }
    mulligan_core::targets::bin_centers(cfg.v_min, cfg.v_max, cfg.bins).map_err(|e| {
        let field = match e.field() {
            "v_min" => "v_min",
            "v_max" => "v_max",
            _ => "bins",
        };
        cfg_err(field, e.reason().to_string())
    })?;
    let schedule = LambdaSchedule::Linear { start: cfg.lambda_start, anneal_steps: cfg.lambda_anneal_steps };
    schedule.at(0).map_err(|e| {
        let field = if e.field() == "schedule.anneal_steps" { "lambda_anneal_steps" } else { "lambda_start" };
        cfg_err(field, e.reason().to_string())
    })?;
    let (o, a, h) = (data.obs_dim(), data.act_dim(), cfg.exec_horizon);
    let samples = data.critic_samples(h);
    if samples.len == 0 {
        return Err(TrainError::Empty { model: "critic", what: "frames" });
    }
    let ha = h * a;
    let shape = CriticShape {
        obs_dim: o,
        act_dim: a,
        exec_horizon: h,
        hidden: cfg.hidden.clone(),
        bins: cfg.bins,
        v_min: cfg.v_min,
        v_max: cfg.v_max,
        cameras: data.cameras().to_vec(),
    };
    let net =
        CriticNet::new(shape, Standardize::fit(&samples.obs, o), Standardize::fit(&samples.actions, ha), cfg.seed)?;
    let b = cfg.batch;
    let mut encoders = Encoders::new(&net.encoders, cfg.lr, 0.0)?;
    let divl = Divl::new(cfg)?;
    let mut halves = fused::Halves::new(b, |rows| CriticHeads::new(&net, rows))?;
    let heads = &halves.parts[0];
    let mut opt = fused::AdamW::new(&[&heads.rescale, &heads.q, &heads.v], cfg.lr, 0.0);
    let mut rng = Gaussian::new(cfg.seed ^ salt::CRITIC_BATCHES);
    let (mut bo, mut ba, mut by) = (vec![0f32; b * o], vec![0f32; b * ha], vec![0f32; b]);
    let mut bf = vec![0usize; b];
    let mut targets = Vec::new();
    let mut losses = Vec::with_capacity(cfg.steps);
    let start = Instant::now();
    for step in 1..=cfg.steps {
        if (step - 1) % cfg.target_interval == 0 {
            let lambda = schedule.at((step - 1) as u64)?;
            let values = values_of(&mut halves.parts[0], &net, &encoders, &divl, data, &samples)?;
            targets = lambda_targets(data, &values, cfg.gamma, h, lambda)?;
        }
        for i in 0..b {
            let k = rng.below(samples.len);
            bo[i * o..(i + 1) * o].copy_from_slice(&samples.obs[k * o..(k + 1) * o]);
            ba[i * ha..(i + 1) * ha].copy_from_slice(&samples.actions[k * ha..(k + 1) * ha]);
            by[i] = targets[k] as f32;
            bf[i] = samples.frames[k];
        }
        let seen = encoders.forward(data, &bf)?;
        let batch = CriticBatch { net: &net, divl: &divl, obs: &bo, act: &ba, y: &by, features: &seen.values, step };
        let [l0, l1] = halves.run(|heads, rows| heads.step(&batch, rows));
        let l = l0? + l1?;
        if !l.is_finite() {
            return Err(TrainError::NonFinite { model: "critic", step, loss: l });
        }
        halves.sum_gradients();
        opt.step(&mut halves.parts[0].mlps());
        halves.sync();
        let sd = halves.parts[0].state_dim;
        let rows = halves.parts.iter().zip(&halves.rows).flat_map(|(p, r)| p.d_state[..r.len() * sd].chunks_exact(sd));
        encoders.step(&seen, rows, o)?;
        losses.push(l);
        report(progress, "critic", cfg.report_every, step, cfg.steps, l);
    }
    halves.parts[0].write_to(&net)?;
    let secs = start.elapsed().as_secs_f64().max(1e-9);
    let spec = CriticSpec {
        dims: Dims { obs_dim: o, act_dim: a, horizon: cfg.horizon, exec_horizon: h },
        sensors: sensors_of(data),
    };
    Ok(TrainedCritic { net, spec, report: TrainReport { losses, samples_per_sec: (cfg.steps * b) as f64 / secs } })
}

/// One actor minibatch as the sampler drew it (row-major, `rows` rows).
struct ActorBatch<'a> {
    norm: &'a Standardize,
    obs: &'a [f32],
    /// Camera features (empty without cameras).
    features: &'a [f32],
    /// The noisy chunks x_k, the timesteps k and the clean chunks x_0.
    x: &'a [f32],
    t: &'a [usize],
    x0: &'a [f32],
    /// `[sin(k·f), cos(k·f)]` per training timestep.
    embedding: &'a [f32],
    rows: usize,
}

/// The actor's MLP for one half of each minibatch ([`fused::Halves`]) and its gradients.
struct ActorPart {
    mlp: fused::Mlp,
    dy: Vec<f32>,
    /// The gradient with respect to the input row (only with cameras).
    dx: Vec<f32>,
}

impl fused::Replica for ActorPart {
    fn mlps(&mut self) -> Vec<&mut fused::Mlp> {
        vec![&mut self.mlp]
    }
}

impl ActorPart {
    /// Forward and backward over `rows` of `batch`: the input row is
    /// `[standardized obs, camera features, x_k, sin(k·f), cos(k·f)]`, the loss the squared error
    /// of x̂_0 averaged over the whole batch. Returns the rows' sum of squared errors.
    fn step(&mut self, batch: &ActorBatch, rows: std::ops::Range<usize>) -> f64 {
        let (o, width) = (batch.norm.mean.len(), self.mlp.input_dim());
        let (chunk, feats) = (batch.x.len() / batch.rows, batch.features.len() / batch.rows);
        let e = width - o - feats - chunk;
        let n = rows.len();
        for (row, i) in self.mlp.input_mut(n).chunks_exact_mut(width).zip(rows.clone()) {
            batch.norm.apply_row(&batch.obs[i * o..(i + 1) * o], &mut row[..o]);
            row[o..o + feats].copy_from_slice(&batch.features[i * feats..(i + 1) * feats]);
            row[o + feats..o + feats + chunk].copy_from_slice(&batch.x[i * chunk..(i + 1) * chunk]);
            row[o + feats + chunk..].copy_from_slice(&batch.embedding[batch.t[i] * e..(batch.t[i] + 1) * e]);
        }
        let out = self.mlp.forward(n);
        let total = (batch.rows * chunk) as f32;
        let mut sum = 0.0f64;
        for ((g, &y), &want) in self.dy.iter_mut().zip(out).zip(&batch.x0[rows.start * chunk..rows.end * chunk]) {
            let d = y - want;
            sum += f64::from(d * d);
            *g = d / total * 2.0;
        }
        let dx = (feats > 0).then_some(&mut self.dx[..]);
        self.mlp.backward(&self.dy[..n * chunk], dx);
        sum
    }
}

/// The camera encoders of a network while its fused MLPs train: their features of a minibatch
/// come from candle's graph, and the gradient the MLPs send back to those features goes through
/// that graph (as the surrogate loss `Σ features · gradient`) into the encoders' own AdamW, with
/// the MLPs' settings.
struct Encoders<'a> {
    encoders: &'a [Encoder],
    opt: Option<AdamW>,
    /// Features of all cameras together.
    features: usize,
}

/// A minibatch's camera features: the tensor for the backward pass, and its values row by row.
struct Seen {
    tensor: Option<Tensor>,
    values: Vec<f32>,
}

impl<'a> Encoders<'a> {
    fn new(encoders: &'a [Encoder], lr: f64, weight_decay: f64) -> Result<Self, TrainError> {
        let vars: Vec<_> = encoders.iter().flat_map(Encoder::vars).collect();
        let opt = if vars.is_empty() {
            None
        } else {
            Some(AdamW::new(vars, ParamsAdamW { lr, weight_decay, ..Default::default() })?)
        };
        Ok(Self { encoders, opt, features: encoders.iter().map(Encoder::features).sum() })
    }

    /// The features of `frames`' images, `[frames.len(), features]`.
    fn forward(&self, data: &TrainingSet, frames: &[usize]) -> Result<Seen, TrainError> {
        if self.encoders.is_empty() {
            return Ok(Seen { tensor: None, values: Vec::new() });
        }
        let images = images(data, frames)?;
        let parts = self.encoders.iter().zip(&images).map(|(e, im)| e.forward(im)).collect::<Result<Vec<_>, _>>()?;
        let tensor = Tensor::cat(&parts, 1)?;
        let values = tensor.flatten_all()?.to_vec1::<f32>()?;
        Ok(Seen { tensor: Some(tensor), values })
    }

    /// One update from the gradient rows of the MLPs' input, the features at `offset`.
    fn step<'g>(
        &mut self,
        seen: &Seen,
        grad_rows: impl Iterator<Item = &'g [f32]>,
        offset: usize,
    ) -> Result<(), TrainError> {
        let (Some(tensor), Some(opt)) = (&seen.tensor, &mut self.opt) else { return Ok(()) };
        let rows = tensor.dim(0)?;
        let g: Vec<f32> = grad_rows.flat_map(|r| r[offset..offset + self.features].iter().copied()).collect();
        let g = Tensor::from_vec(g, (rows, self.features), &Device::Cpu)?;
        opt.backward_step(&(tensor * g)?.sum_all()?)?;
        Ok(())
    }
}

/// One critic minibatch as the sampler drew it (row-major, `y.len()` rows).
struct CriticBatch<'a> {
    net: &'a CriticNet,
    divl: &'a Divl,
    obs: &'a [f32],
    act: &'a [f32],
    /// The λ-return targets.
    y: &'a [f32],
    /// Camera features (empty without cameras).
    features: &'a [f32],
    step: usize,
}

/// The critic's heads in their fused form for one half of each minibatch ([`fused::Halves`]),
/// and one step's buffers: the state row
/// `[standardized obs, camera features]` that every head takes, Q's input `[state, ã]` with eq.
/// 4's ã = (a − μ(s)) ⊙ exp(−ℓ(s)), ℓ = 3·tanh(·), and the gradients flowing back.
struct CriticHeads {
    rescale: fused::Mlp,
    q: fused::Mlp,
    v: fused::Mlp,
    /// Width of the state row.
    state_dim: usize,
    state: Vec<f32>,
    /// The standardized actions, `exp(−ℓ)`, `tanh(·)` of ℓ and ã, `[B, h·A]` each.
    an: Vec<f32>,
    scale: Vec<f32>,
    tanh: Vec<f32>,
    at: Vec<f32>,
    dq: Vec<f32>,
    dq_in: Vec<f32>,
    ds: Vec<f32>,
    d_rescale: Vec<f32>,
    /// The loss's gradient with respect to the state, from all three heads (only with cameras).
    d_state: Vec<f32>,
}

impl fused::Replica for CriticHeads {
    fn mlps(&mut self) -> Vec<&mut fused::Mlp> {
        vec![&mut self.rescale, &mut self.q, &mut self.v]
    }
}

impl CriticHeads {
    fn new(net: &CriticNet, rows: usize) -> Result<Self, TrainError> {
        let (rescale, q, v) = (
            fused::Mlp::from_candle(&net.rescale, rows)?,
            fused::Mlp::from_candle(&net.q, rows)?,
            fused::Mlp::from_candle(&net.v, rows)?,
        );
        let (sd, ha) = (rescale.input_dim(), rescale.output_dim() / 2);
        let v_of = |n: usize| vec![0f32; rows * n];
        Ok(Self {
            rescale,
            q,
            v,
            state_dim: sd,
            state: v_of(sd),
            an: v_of(ha),
            scale: v_of(ha),
            tanh: v_of(ha),
            at: v_of(ha),
            dq: v_of(1),
            dq_in: v_of(sd + ha),
            ds: v_of(2 * ha),
            d_rescale: v_of(sd),
            d_state: v_of(sd),
        })
    }

    /// Forward and backward over `rows` of `batch`: returns their part of the loss (Q's MSE plus
    /// the DIVL value loss, each averaged over the whole batch) and leaves every head's gradient,
    /// and the state's in `d_state` when there are camera features.
    fn step(&mut self, batch: &CriticBatch, rows: std::ops::Range<usize>) -> Result<f64, TrainError> {
        let net = batch.net;
        let (o, total, b) = (net.obs_norm.mean.len(), batch.y.len(), rows.len());
        if b == 0 {
            self.mlps().into_iter().for_each(fused::Mlp::zero_gradients);
            return Ok(0.0);
        }
        let (sd, ha) = (self.state_dim, self.rescale.output_dim() / 2);
        let (obs, act, y) = (&batch.obs[rows.start * o..], &batch.act[rows.start * ha..], &batch.y[rows.clone()]);
        let feats = sd - o;
        for (i, row) in self.state[..b * sd].chunks_exact_mut(sd).enumerate() {
            net.obs_norm.apply_row(&obs[i * o..(i + 1) * o], &mut row[..o]);
            let f = rows.start + i;
            row[o..].copy_from_slice(&batch.features[f * feats..(f + 1) * feats]);
            net.act_norm.apply_row(&act[i * ha..(i + 1) * ha], &mut self.an[i * ha..(i + 1) * ha]);
        }
        self.rescale.input_mut(b).copy_from_slice(&self.state[..b * sd]);
        self.v.input_mut(b).copy_from_slice(&self.state[..b * sd]);
        let s = self.rescale.forward(b);
        for (i, row) in self.q.input_mut(b).chunks_exact_mut(sd + ha).enumerate() {
            row[..sd].copy_from_slice(&self.state[i * sd..(i + 1) * sd]);
            let (mu, raw) = s[i * 2 * ha..(i + 1) * 2 * ha].split_at(ha);
            for j in 0..ha {
                let r = i * ha + j;
                self.tanh[r] = raw[j].tanh();
                self.scale[r] = (-(self.tanh[r] * LOG_SCALE_MAX)).exp();
                self.at[r] = (self.an[r] - mu[j]) * self.scale[r];
                row[sd + j] = self.at[r];
            }
        }
        let q = self.q.forward(b);
        let qd: Vec<f64> = q.iter().map(|&v| f64::from(v)).collect();
        let mut q_sum = 0.0f64;
        for ((g, &q), &y) in self.dq.iter_mut().zip(q).zip(y) {
            let d = q - y;
            q_sum += f64::from(d * d);
            *g = d / total as f32 * 2.0;
        }
        let (v_loss, dlogits) = batch.divl.loss(self.v.forward(b), &qd, total, batch.step)?;
        // Backward: Q, then through ã into μ and ℓ and the rescaling MLP; V on its own loss.
        self.q.backward(&self.dq[..b], Some(&mut self.dq_in));
        for i in 0..b {
            for j in 0..ha {
                let (r, d_at) = (i * ha + j, self.dq_in[i * (sd + ha) + sd + j]);
                let th = self.tanh[r];
                self.ds[i * 2 * ha + j] = -(d_at * self.scale[r]);
                self.ds[i * 2 * ha + ha + j] = -(d_at * self.at[r]) * LOG_SCALE_MAX * (1.0 - th * th);
            }
        }
        let cameras = feats > 0;
        self.rescale.backward(&self.ds, cameras.then_some(&mut self.d_rescale[..]));
        self.v.backward(&dlogits, cameras.then_some(&mut self.d_state[..]));
        if cameras {
            for i in 0..b * sd {
                self.d_state[i] += self.d_rescale[i] + self.dq_in[(i / sd) * (sd + ha) + i % sd];
            }
        }
        Ok(q_sum / total as f64 + v_loss)
    }

    /// Writes the heads' parameters back into `net`.
    fn write_to(&self, net: &CriticNet) -> Result<(), TrainError> {
        self.rescale.write_to(&net.rescale)?;
        self.q.write_to(&net.q)?;
        self.v.write_to(&net.v)?;
        Ok(())
    }
}

/// The DIVL value loss (see the module docs) of a batch, and its gradient with respect to the
/// value head's logits.
struct Divl {
    v_min: f64,
    v_max: f64,
    bins: u32,
    sigma: f64,
    tau: f64,
    centers: Vec<f32>,
}

impl Divl {
    fn new(cfg: &CriticConfig) -> Result<Self, TrainError> {
        let sigma = cfg.sigma_bins * (cfg.v_max - cfg.v_min) / f64::from(cfg.bins);
        Self::with(cfg.v_min, cfg.v_max, cfg.bins, sigma, cfg.tau)
    }

    fn with(v_min: f64, v_max: f64, bins: u32, sigma: f64, tau: f64) -> Result<Self, TrainError> {
        let centers = mulligan_core::targets::bin_centers(v_min, v_max, bins)?.into_iter().map(|c| c as f32).collect();
        Ok(Self { v_min, v_max, bins, sigma, tau, centers })
    }

    /// The softmax of one row of logits into `p`; returns the row's max and `ln Σ e^(x − max)`,
    /// from which its log-softmax is `(x − max) − ln Σ e^(x − max)` as candle computes it.
    fn softmax(&self, logits: &[f32], p: &mut [f32]) -> (f32, f32) {
        let max = logits.iter().fold(f32::NEG_INFINITY, |m, &x| m.max(x));
        for (p, &x) in p.iter_mut().zip(logits) {
            *p = fused::exp(x - max);
        }
        let sum = p.iter().sum::<f32>();
        p.iter_mut().for_each(|p| *p /= sum);
        (max, sum.ln())
    }

    /// `logits` `[B, bins]` and the detached Q `[B]` → the sum over rows, divided by `total`
    /// (the whole minibatch's rows, `B` or more), of
    /// `|τ − 1[q − V < 0]| · (−Σ_i Π(q)_i log softmax(logits)_i)`, V = Σ softmax(logits)·centres,
    /// and its gradient `w/total · (softmax · ΣΠ(q) − Π(q))` with respect to `logits`. A non-finite
    /// `q − V` is [`TrainError::NonFinite`] at `step`.
    fn loss(&self, logits: &[f32], q: &[f64], total: usize, step: usize) -> Result<(f64, Vec<f32>), TrainError> {
        let (n, b) = (self.bins as usize, q.len());
        if logits.len() != b * n {
            return Err(cfg_err("logits", format!("has {} values, expected {}", logits.len(), b * n)));
        }
        let (mut logp, mut prob) = (vec![0f32; b * n], vec![0f32; b * n]);
        let mut diffs = Vec::with_capacity(b);
        for (((row, lp), p), &q) in
            logits.chunks_exact(n).zip(logp.chunks_exact_mut(n)).zip(prob.chunks_exact_mut(n)).zip(q)
        {
            let (max, log_sum) = self.softmax(row, p);
            for (l, &x) in lp.iter_mut().zip(row) {
                *l = (x - max) - log_sum;
            }
            diffs.push(q - f64::from(p.iter().zip(&self.centers).map(|(p, c)| p * c).sum::<f32>()));
        }
        if let Some(bad) = diffs.iter().find(|d| !d.is_finite()) {
            return Err(TrainError::NonFinite { model: "critic", step, loss: *bad });
        }
        let w = expectile_weights(&diffs, self.tau)?;
        let proj = categorical_projection(q, self.v_min, self.v_max, self.bins, self.sigma)?;
        let mut loss = 0.0;
        let mut grad = vec![0f32; b * n];
        let rows =
            grad.chunks_exact_mut(n).zip(logp.chunks_exact(n)).zip(prob.chunks_exact(n)).zip(proj.chunks_exact(n));
        for ((((g, lp), soft), pr), &w) in rows.zip(&w) {
            let ce: f64 = -pr.iter().zip(lp).map(|(&p, &l)| p * f64::from(l)).sum::<f64>();
            loss += ce * w;
            let (mass, k) = (pr.iter().sum::<f64>(), w / total as f64);
            for ((g, &s), &p) in g.iter_mut().zip(soft).zip(pr) {
                *g = (k * (f64::from(s) * mass - p)) as f32;
            }
        }
        Ok((loss / total as f64, grad))
    }
}

/// The DIVL value loss of one batch, as the trainer computes it: mean over rows of
/// `|τ − 1[q − V < 0]| · (−Σ_i Π(q)_i log softmax(logits)_i)`, V = Σ softmax(logits)·centres.
/// Exposed for the oracle test against the numpy reference.
pub fn divl_loss(
    logits: &[f32],
    bins: u32,
    q: &[f64],
    v_min: f64,
    v_max: f64,
    sigma: f64,
    tau: f64,
) -> Result<f64, TrainError> {
    Ok(Divl::with(v_min, v_max, bins, sigma, tau)?.loss(logits, q, q.len(), 0)?.0)
}

#[cfg(test)]
mod tests {
    use candle_core::{D, Device, Tensor, Var};
    use mulligan_core::targets::{categorical_projection, expectile_weights};

    use super::{CriticBatch, CriticHeads, Divl};
    use crate::fused;
    use crate::fused::tests::{close, randn};
    use crate::nn::{CriticNet, CriticShape, Standardize};

    fn norm(n: usize, seed: u64) -> Standardize {
        let r = randn(2 * n, seed);
        Standardize { mean: r[..n].to_vec(), inv_std: r[n..].iter().map(|v| 0.5 + v.abs()).collect() }
    }

    /// The fused critic step against candle's autograd of the same loss (the trainer's candle
    /// form before it was fused): the loss, every head's gradients and, with camera features,
    /// the state's gradient.
    #[test]
    fn the_critic_step_is_candles_autograd() {
        let (o, a, h, bins, b) = (3, 2, 2, 7u32, 7);
        let ha = h * a;
        for feats in [0usize, 4] {
            let shape = CriticShape {
                obs_dim: o + feats,
                act_dim: a,
                exec_horizon: h,
                hidden: vec![8, 8],
                bins,
                v_min: 0.0,
                v_max: 1.0,
                cameras: vec![],
            };
            // The camera features stand in as extra state columns (the encoders are candle's).
            let mut net = CriticNet::new(shape, norm(o + feats, 1), norm(ha, 2), 5).unwrap();
            net.obs_norm = norm(o, 1);
            let (obs, act, features) = (randn(b * o, 6), randn(b * ha, 7), randn(b * feats, 8));
            let y: Vec<f32> = randn(b, 9).iter().map(|v| 0.5 + 0.3 * v).collect();
            let (sigma, tau) = (0.1, 0.7);
            let divl = Divl::with(0.0, 1.0, bins, sigma, tau).unwrap();
            let batch =
                CriticBatch { net: &net, divl: &divl, obs: &obs, act: &act, y: &y, features: &features, step: 1 };
            // Two unequal halves, their gradients summed, as the trainer runs them.
            let mut halves = fused::Halves::new(b, |rows| CriticHeads::new(&net, rows)).unwrap();
            let [l0, l1] = halves.run(|heads, rows| heads.step(&batch, rows));
            let loss = l0.unwrap() + l1.unwrap();
            halves.sum_gradients();

            let mut state = vec![0f32; b * (o + feats)];
            for (i, row) in state.chunks_exact_mut(o + feats).enumerate() {
                net.obs_norm.apply_row(&obs[i * o..(i + 1) * o], &mut row[..o]);
                row[o..].copy_from_slice(&features[i * feats..(i + 1) * feats]);
            }
            let on = Var::from_vec(state, (b, o + feats), &Device::Cpu).unwrap();
            let act_t = Tensor::from_slice(&act, (b, ha), &Device::Cpu).unwrap();
            let q = net.q_forward(on.as_tensor(), &act_t).unwrap();
            let y_t = Tensor::from_slice(&y, b, &Device::Cpu).unwrap();
            let q_loss = (&q - y_t).unwrap().sqr().unwrap().mean_all().unwrap();
            let logp = candle_nn::ops::log_softmax(&net.v_logits(on.as_tensor()).unwrap(), D::Minus1).unwrap();
            let v = logp.exp().unwrap().broadcast_mul(&net.centers().unwrap()).unwrap().sum(1).unwrap();
            let qd: Vec<f64> = q.to_vec1::<f32>().unwrap().into_iter().map(f64::from).collect();
            let vd: Vec<f64> = v.to_vec1::<f32>().unwrap().into_iter().map(f64::from).collect();
            let diffs: Vec<f64> = qd.iter().zip(&vd).map(|(q, v)| q - v).collect();
            let w: Vec<f32> = expectile_weights(&diffs, tau).unwrap().into_iter().map(|x| x as f32).collect();
            let proj: Vec<f32> =
                categorical_projection(&qd, 0.0, 1.0, bins, sigma).unwrap().into_iter().map(|x| x as f32).collect();
            let proj = Tensor::from_vec(proj, (b, bins as usize), &Device::Cpu).unwrap();
            let ce = (proj * logp).unwrap().sum(1).unwrap().neg().unwrap();
            let v_loss = (ce * Tensor::from_vec(w, b, &Device::Cpu).unwrap()).unwrap().mean_all().unwrap();
            let total = (q_loss + v_loss).unwrap();
            let want = f64::from(total.to_scalar::<f32>().unwrap());
            assert!((loss - want).abs() < 1e-5 * (1.0 + want.abs()), "loss {loss} vs candle {want}");
            let grads = total.backward().unwrap();

            let heads = &halves.parts[0];
            let ours = heads.rescale.gradients().chain(heads.q.gradients()).chain(heads.v.gradients());
            let vars = net.rescale.vars().into_iter().chain(net.q.vars()).chain(net.v.vars());
            for (k, (g, v)) in ours.zip(vars).enumerate() {
                let want = grads.get(v.as_tensor()).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap();
                close(g, &want, 2e-5, &format!("features {feats}: parameter {k}"));
            }
            if feats > 0 {
                let want = grads.get(on.as_tensor()).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap();
                let sd = o + feats;
                let got: Vec<f32> = halves
                    .parts
                    .iter()
                    .zip(&halves.rows)
                    .flat_map(|(p, r)| p.d_state[..r.len() * sd].to_vec())
                    .collect();
                close(&got, &want, 2e-5, "the state");
            }
        }
    }
}
