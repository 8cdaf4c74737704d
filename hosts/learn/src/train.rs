//! The built-in trainer (HiL-IDQL, Sec. 3.2): the actor by BC on D_h, the critic by IQL on D_all,
//! decoupled (no gradient passes between them), both with AdamW on the CPU through candle.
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
//! its samples' frames; V is refreshed over every frame in blocks of 256.
//!
//! Threads: candle's CPU matmul uses `RAYON_NUM_THREADS` threads (default: every core). On a
//! busy shared 2-core machine `RAYON_NUM_THREADS=1` was between 1.5× and 5× faster for the
//! reference actor (`cargo bench -p mulligan-learn --bench bon` prints both).
//!
//! Every random choice (initialization, minibatches, timesteps, noise) comes from the seed. A
//! non-finite loss stops training with [`TrainError::NonFinite`]. Progress (step, loss) goes to a
//! callback every `report_every` steps.

use std::time::Instant;

use candle_core::{D, Device, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use mulligan_core::targets::{
    LambdaSchedule, categorical_projection, chunk_rewards, expectile_weights, lambda_returns,
};

use crate::contract::{ActorSpec, CriticSpec, Dims, ImageBatch, Sensors};
use crate::data::{Samples, TrainingSet};
use crate::ddim::DdimConfig;
use crate::nn::{ActorNet, ActorShape, CriticNet, CriticShape, Standardize};
use crate::rng::Gaussian;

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
    let mut opt =
        AdamW::new(net.vars(), ParamsAdamW { lr: cfg.lr, weight_decay: cfg.weight_decay, ..Default::default() })?;
    let ac = cfg.scheduler.alphas_cumprod();
    let tcount = cfg.scheduler.num_train_timesteps;
    let mut rng = Gaussian::new(cfg.seed ^ 0x5eed_ac70);
    let (b, chunk) = (cfg.batch, h * a);
    let (mut bo, mut bx, mut be, mut b0) =
        (vec![0f32; b * o], vec![0f32; b * chunk], vec![0f32; b * chunk], vec![0f32; b * chunk]);
    let mut bt = vec![0f32; b];
    let mut bf = vec![0usize; b];
    let mut losses = Vec::with_capacity(cfg.steps);
    let start = Instant::now();
    for step in 1..=cfg.steps {
        rng.fill(&mut be);
        for i in 0..b {
            let k = rng.below(samples.len);
            let t = rng.below(tcount);
            bt[i] = t as f32;
            bf[i] = samples.frames[k];
            bo[i * o..(i + 1) * o].copy_from_slice(&samples.obs[k * o..(k + 1) * o]);
            let (sa, s1a) = (ac[t].sqrt() as f32, (1.0 - ac[t]).sqrt() as f32);
            b0[i * chunk..(i + 1) * chunk].copy_from_slice(&normalized[k * chunk..(k + 1) * chunk]);
            for j in 0..chunk {
                bx[i * chunk + j] = sa * normalized[k * chunk + j] + s1a * be[i * chunk + j];
            }
        }
        let obs = Tensor::from_slice(&bo, (b, o), &Device::Cpu)?;
        let x = Tensor::from_slice(&bx, (b, chunk), &Device::Cpu)?;
        let x0 = Tensor::from_slice(&b0, (b, chunk), &Device::Cpu)?;
        let t = Tensor::from_slice(&bt, b, &Device::Cpu)?;
        let im = images(data, &bf)?;
        let loss = (net.predict_sample(&obs, &im, &x, &t)? - x0)?.sqr()?.mean_all()?;
        let l = f64::from(loss.to_scalar::<f32>()?);
        if !l.is_finite() {
            return Err(TrainError::NonFinite { model: "actor", step, loss: l });
        }
        opt.backward_step(&loss)?;
        losses.push(l);
        report(progress, "actor", cfg.report_every, step, cfg.steps, l);
    }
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

/// V at every critic sample's state.
fn values_of(net: &CriticNet, data: &TrainingSet, samples: &Samples) -> Result<Vec<f64>, TrainError> {
    let o = data.obs_dim();
    // Images take far more memory per row than observations.
    let rows_per = if data.cameras().is_empty() { 4096 } else { 256 };
    let mut out = Vec::with_capacity(samples.len);
    for (rows, frames) in samples.obs.chunks(rows_per * o).zip(samples.frames.chunks(rows_per)) {
        let t = Tensor::from_slice(rows, (rows.len() / o, o), &Device::Cpu)?;
        let state = net.state(&t, &images(data, frames)?)?;
        out.extend(net.v_value(&state)?.to_vec1::<f32>()?.into_iter().map(f64::from));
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
    let mut vars = net.q_vars();
    vars.extend(net.v_vars());
    let mut opt = AdamW::new(vars, ParamsAdamW { lr: cfg.lr, weight_decay: 0.0, ..Default::default() })?;
    let sigma = cfg.sigma_bins * (cfg.v_max - cfg.v_min) / f64::from(cfg.bins);
    let centers = net.centers()?;
    let mut rng = Gaussian::new(cfg.seed ^ 0xc217_1c00);
    let b = cfg.batch;
    let (mut bo, mut ba, mut by) = (vec![0f32; b * o], vec![0f32; b * ha], vec![0f32; b]);
    let mut bf = vec![0usize; b];
    let mut targets = Vec::new();
    let mut losses = Vec::with_capacity(cfg.steps);
    let start = Instant::now();
    for step in 1..=cfg.steps {
        if (step - 1) % cfg.target_interval == 0 {
            let lambda = schedule.at((step - 1) as u64)?;
            targets = lambda_targets(data, &values_of(&net, data, &samples)?, cfg.gamma, h, lambda)?;
        }
        for i in 0..b {
            let k = rng.below(samples.len);
            bo[i * o..(i + 1) * o].copy_from_slice(&samples.obs[k * o..(k + 1) * o]);
            ba[i * ha..(i + 1) * ha].copy_from_slice(&samples.actions[k * ha..(k + 1) * ha]);
            by[i] = targets[k] as f32;
            bf[i] = samples.frames[k];
        }
        let obs = Tensor::from_slice(&bo, (b, o), &Device::Cpu)?;
        let act = Tensor::from_slice(&ba, (b, ha), &Device::Cpu)?;
        let y = Tensor::from_slice(&by, b, &Device::Cpu)?;
        let state = net.state(&obs, &images(data, &bf)?)?;
        let q = net.q_forward(&state, &act)?;
        let q_loss = (&q - y)?.sqr()?.mean_all()?;
        // DIVL value loss against the detached Q.
        let logits = net.v_logits(&state)?;
        let logp = candle_nn::ops::log_softmax(&logits, D::Minus1)?;
        let v = logp.exp()?.broadcast_mul(&centers)?.sum(1)?;
        let qd: Vec<f64> = q.detach().to_vec1::<f32>()?.into_iter().map(f64::from).collect();
        let vd: Vec<f64> = v.detach().to_vec1::<f32>()?.into_iter().map(f64::from).collect();
        let diffs: Vec<f64> = qd.iter().zip(&vd).map(|(q, v)| q - v).collect();
        if let Some(bad) = diffs.iter().find(|d| !d.is_finite()) {
            return Err(TrainError::NonFinite { model: "critic", step, loss: *bad });
        }
        let w = expectile_weights(&diffs, cfg.tau)?;
        let proj = categorical_projection(&qd, cfg.v_min, cfg.v_max, cfg.bins, sigma)?;
        let w = Tensor::from_vec(w.into_iter().map(|x| x as f32).collect::<Vec<_>>(), b, &Device::Cpu)?;
        let proj = Tensor::from_vec(
            proj.into_iter().map(|x| x as f32).collect::<Vec<_>>(),
            (b, cfg.bins as usize),
            &Device::Cpu,
        )?;
        let ce = (proj * logp)?.sum(1)?.neg()?;
        let v_loss = (ce * w)?.mean_all()?;
        let loss = (q_loss + v_loss)?;
        let l = f64::from(loss.to_scalar::<f32>()?);
        if !l.is_finite() {
            return Err(TrainError::NonFinite { model: "critic", step, loss: l });
        }
        opt.backward_step(&loss)?;
        losses.push(l);
        report(progress, "critic", cfg.report_every, step, cfg.steps, l);
    }
    let secs = start.elapsed().as_secs_f64().max(1e-9);
    let spec = CriticSpec {
        dims: Dims { obs_dim: o, act_dim: a, horizon: cfg.horizon, exec_horizon: h },
        sensors: sensors_of(data),
    };
    Ok(TrainedCritic { net, spec, report: TrainReport { losses, samples_per_sec: (cfg.steps * b) as f64 / secs } })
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
    let n = bins as usize;
    let b = q.len();
    if logits.len() != b * n {
        return Err(cfg_err("logits", format!("has {} values, expected {}", logits.len(), b * n)));
    }
    let centers = mulligan_core::targets::bin_centers(v_min, v_max, bins)?;
    let lt = Tensor::from_slice(logits, (b, n), &Device::Cpu)?;
    let logp = candle_nn::ops::log_softmax(&lt, D::Minus1)?;
    let ct = Tensor::from_vec(centers.iter().map(|&c| c as f32).collect::<Vec<_>>(), (1, n), &Device::Cpu)?;
    let v: Vec<f64> = logp.exp()?.broadcast_mul(&ct)?.sum(1)?.to_vec1::<f32>()?.into_iter().map(f64::from).collect();
    let diffs: Vec<f64> = q.iter().zip(&v).map(|(q, v)| q - v).collect();
    let w = expectile_weights(&diffs, tau)?;
    let proj = categorical_projection(q, v_min, v_max, bins, sigma)?;
    let proj = Tensor::from_vec(proj.into_iter().map(|x| x as f32).collect::<Vec<_>>(), (b, n), &Device::Cpu)?;
    let ce: Vec<f32> = (proj * logp)?.sum(1)?.neg()?.to_vec1()?;
    Ok(ce.iter().zip(&w).map(|(&c, &w)| f64::from(c) * w).sum::<f64>() / b as f64)
}
