//! The built-in networks (candle, CPU): small MLPs with SiLU activations, weights initialized
//! from a seed (PyTorch's default uniform ±1/√fan_in, drawn from [`crate::rng::Gaussian`]'s
//! SplitMix64 stream, so training is reproducible).
//!
//! - [`ActorNet`]: the noise predictor ε_θ(s, x_t, t) over normalized chunks: the observation
//!   (standardized with the training set's mean and std), the flattened noisy chunk and a
//!   sinusoidal embedding of t (Diffusion Policy's `SinusoidalPosEmb`) are concatenated and fed to
//!   the MLP. The MLP predicts the clean chunk x̂_0 (diffusers' prediction type `sample`), and the
//!   noise the contract asks for is derived from it: `ε = (x_t − √ᾱ_t x̂_0) / √(1 − ᾱ_t)`. On the
//!   square task's demonstrations an MLP trained to output ε directly fitted the chunks no better
//!   than their mean (its errors at small t, amplified by 1/√(1 − ᾱ_t), dominate the loss), while
//!   the same MLP predicting x̂_0 fitted them to a fifth of their spread.
//! - [`CriticNet`]: Q(s, a_{t:t+h}) with the state-conditioned action rescaling of eq. 4,
//!   `ã = (a − μ(s)) ⊙ exp(−ℓ(s))` on standardized actions, `ℓ = 3·tanh(·)` bounded for
//!   stability, followed by an MLP on `[s, ã]`; and the DIVL value head V(s): an MLP giving
//!   logits over `bins` equal bins of `[v_min, v_max]`, V = Σ softmax·centres.
//!
//! The same forward passes are written as ONNX graphs by [`crate::onnx`].

use candle_core::{D, DType, Device, Tensor, Var};

use crate::ddim::DdimConfig;
use crate::rng::Gaussian;

/// Bound of the critic's log-scales ℓ(s).
pub const LOG_SCALE_MAX: f32 = 3.0;

/// A dense layer `y = x W + b`, `W` `[in, out]`.
#[derive(Clone, Debug)]
pub struct Linear {
    /// Weight `[in, out]`.
    pub w: Var,
    /// Bias `[out]`.
    pub b: Var,
}

impl Linear {
    fn new(inp: usize, out: usize, rng: &mut Gaussian) -> candle_core::Result<Self> {
        let bound = 1.0 / (inp as f64).sqrt();
        let mut u = |n: usize| -> Vec<f32> { (0..n).map(|_| ((rng.uniform() * 2.0 - 1.0) * bound) as f32).collect() };
        let w = Var::from_vec(u(inp * out), (inp, out), &Device::Cpu)?;
        let b = Var::from_vec(u(out), out, &Device::Cpu)?;
        Ok(Self { w, b })
    }

    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        x.matmul(self.w.as_tensor())?.broadcast_add(self.b.as_tensor())
    }
}

/// Dense layers with SiLU between them (none after the last).
#[derive(Clone, Debug)]
pub struct Mlp {
    /// The layers.
    pub layers: Vec<Linear>,
}

impl Mlp {
    /// `sizes` = [input, hidden…, output].
    pub fn new(sizes: &[usize], rng: &mut Gaussian) -> candle_core::Result<Self> {
        let layers = sizes.windows(2).map(|w| Linear::new(w[0], w[1], rng)).collect::<candle_core::Result<_>>()?;
        Ok(Self { layers })
    }

    /// The forward pass.
    pub fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let mut h = x.clone();
        for (i, l) in self.layers.iter().enumerate() {
            h = l.forward(&h)?;
            if i + 1 < self.layers.len() {
                h = h.silu()?;
            }
        }
        Ok(h)
    }

    /// All parameters.
    pub fn vars(&self) -> Vec<Var> {
        self.layers.iter().flat_map(|l| [l.w.clone(), l.b.clone()]).collect()
    }
}

/// A per-feature standardization `(x − mean) · inv_std`.
#[derive(Clone, Debug, PartialEq)]
pub struct Standardize {
    /// Means.
    pub mean: Vec<f32>,
    /// 1 / std (1 where the std is ~0).
    pub inv_std: Vec<f32>,
}

impl Standardize {
    /// From rows of `dim` values.
    pub fn fit(rows: &[f32], dim: usize) -> Self {
        let n = (rows.len() / dim.max(1)).max(1) as f64;
        let mut mean = vec![0.0f64; dim];
        for r in rows.chunks_exact(dim) {
            for (m, &v) in mean.iter_mut().zip(r) {
                *m += f64::from(v);
            }
        }
        mean.iter_mut().for_each(|m| *m /= n);
        let mut var = vec![0.0f64; dim];
        for r in rows.chunks_exact(dim) {
            for ((s, &v), m) in var.iter_mut().zip(r).zip(&mean) {
                *s += (f64::from(v) - m).powi(2);
            }
        }
        let inv_std =
            var.iter().map(|s| (s / n).sqrt()).map(|sd| if sd > 1e-6 { (1.0 / sd) as f32 } else { 1.0 }).collect();
        Self { mean: mean.into_iter().map(|m| m as f32).collect(), inv_std }
    }

    fn apply(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let n = self.mean.len();
        let m = Tensor::from_slice(&self.mean, (1, n), &Device::Cpu)?;
        let s = Tensor::from_slice(&self.inv_std, (1, n), &Device::Cpu)?;
        x.broadcast_sub(&m)?.broadcast_mul(&s)
    }
}

/// Sizes of the built-in actor.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ActorShape {
    /// Observation size.
    pub obs_dim: usize,
    /// Action size.
    pub act_dim: usize,
    /// Chunk length H.
    pub horizon: usize,
    /// Width of the timestep embedding (even).
    pub time_embed: usize,
    /// Hidden layer widths.
    pub hidden: Vec<usize>,
}

/// The frequencies `exp(−ln(10⁴)·i/(half − 1))` of the sinusoidal timestep embedding.
pub fn time_frequencies(time_embed: usize) -> Vec<f32> {
    let half = (time_embed / 2).max(1);
    let denom = (half.max(2) - 1) as f64;
    (0..half).map(|i| (-(10_000f64.ln()) * i as f64 / denom).exp() as f32).collect()
}

/// The built-in actor ε_θ.
#[derive(Clone, Debug)]
pub struct ActorNet {
    /// Sizes.
    pub shape: ActorShape,
    /// Observation standardization.
    pub obs_norm: Standardize,
    /// Embedding frequencies.
    pub freqs: Vec<f32>,
    /// The MLP (it outputs x̂_0).
    pub mlp: Mlp,
    /// √ᾱ_t per training timestep t.
    pub sqrt_alpha: Vec<f32>,
    /// 1 / √(1 − ᾱ_t) per training timestep t.
    pub inv_sqrt_one_minus_alpha: Vec<f32>,
}

impl ActorNet {
    /// A freshly initialized actor for the noise schedule of `scheduler` (the one its contract
    /// metadata will name).
    pub fn new(
        shape: ActorShape,
        obs_norm: Standardize,
        scheduler: &DdimConfig,
        seed: u64,
    ) -> candle_core::Result<Self> {
        scheduler.validate().map_err(|e| candle_core::Error::Msg(e.to_string()))?;
        let alphas_cumprod = scheduler.alphas_cumprod();
        let mut rng = Gaussian::new(seed);
        let freqs = time_frequencies(shape.time_embed);
        let mut sizes = vec![shape.obs_dim + shape.horizon * shape.act_dim + 2 * freqs.len()];
        sizes.extend(&shape.hidden);
        sizes.push(shape.horizon * shape.act_dim);
        let mlp = Mlp::new(&sizes, &mut rng)?;
        let sqrt_alpha = alphas_cumprod.iter().map(|a| a.sqrt() as f32).collect();
        let inv_sqrt_one_minus_alpha = alphas_cumprod.iter().map(|a| (1.0 / (1.0 - a).sqrt()) as f32).collect();
        Ok(Self { shape, obs_norm, freqs, mlp, sqrt_alpha, inv_sqrt_one_minus_alpha })
    }

    /// The clean-chunk prediction x̂_0: `obs` `[B, O]`, `x` `[B, H·A]`, `t` `[B]` (f32) →
    /// `[B, H·A]`.
    pub fn predict_sample(&self, obs: &Tensor, x: &Tensor, t: &Tensor) -> candle_core::Result<Tensor> {
        let half = self.freqs.len();
        let f = Tensor::from_slice(&self.freqs, (1, half), &Device::Cpu)?;
        let arg = t.unsqueeze(1)?.broadcast_mul(&f)?;
        let emb = Tensor::cat(&[arg.sin()?, arg.cos()?], 1)?;
        let h = Tensor::cat(&[self.obs_norm.apply(obs)?, x.clone(), emb], 1)?;
        self.mlp.forward(&h)
    }

    /// ε prediction, the contract's output: `(x − √ᾱ_t x̂_0) / √(1 − ᾱ_t)`, shapes as
    /// [`Self::predict_sample`]; every t must be a training timestep.
    pub fn forward(&self, obs: &Tensor, x: &Tensor, t: &Tensor) -> candle_core::Result<Tensor> {
        let x0 = self.predict_sample(obs, x, t)?;
        let mut sa = Vec::new();
        let mut inv = Vec::new();
        for v in t.to_vec1::<f32>()? {
            let i = v as usize;
            match (self.sqrt_alpha.get(i), self.inv_sqrt_one_minus_alpha.get(i)) {
                (Some(&a), Some(&k)) if v >= 0.0 && v.fract() == 0.0 => {
                    sa.push(a);
                    inv.push(k);
                }
                _ => return Err(candle_core::Error::Msg(format!("timestep {v} is not a training timestep"))),
            }
        }
        let b = sa.len();
        let sa = Tensor::from_vec(sa, (b, 1), &Device::Cpu)?;
        let inv = Tensor::from_vec(inv, (b, 1), &Device::Cpu)?;
        (x - x0.broadcast_mul(&sa)?)?.broadcast_mul(&inv)
    }

    /// Parameters.
    pub fn vars(&self) -> Vec<Var> {
        self.mlp.vars()
    }
}

/// Sizes of the built-in critic.
#[derive(Clone, Debug, PartialEq)]
pub struct CriticShape {
    /// Observation size.
    pub obs_dim: usize,
    /// Action size.
    pub act_dim: usize,
    /// Scored actions h.
    pub exec_horizon: usize,
    /// Hidden widths of the Q, V and rescaling MLPs.
    pub hidden: Vec<usize>,
    /// Bins of the value head.
    pub bins: u32,
    /// Lower end of the value support.
    pub v_min: f64,
    /// Upper end of the value support.
    pub v_max: f64,
}

/// The built-in critic (Q with eq. 4's action rescaling) and its DIVL value head.
#[derive(Clone, Debug)]
pub struct CriticNet {
    /// Sizes.
    pub shape: CriticShape,
    /// Observation standardization.
    pub obs_norm: Standardize,
    /// Action standardization over the flattened h actions.
    pub act_norm: Standardize,
    /// μ(s), ℓ(s): `[O] → [2·h·A]`.
    pub rescale: Mlp,
    /// Q: `[O + h·A] → [1]`.
    pub q: Mlp,
    /// V logits: `[O] → [bins]`.
    pub v: Mlp,
}

impl CriticNet {
    /// A freshly initialized critic.
    pub fn new(
        shape: CriticShape,
        obs_norm: Standardize,
        act_norm: Standardize,
        seed: u64,
    ) -> candle_core::Result<Self> {
        let mut rng = Gaussian::new(seed);
        let ha = shape.exec_horizon * shape.act_dim;
        let sizes = |inp: usize, out: usize| {
            let mut s = vec![inp];
            s.extend(&shape.hidden);
            s.push(out);
            s
        };
        let rescale = Mlp::new(&sizes(shape.obs_dim, 2 * ha), &mut rng)?;
        let q = Mlp::new(&sizes(shape.obs_dim + ha, 1), &mut rng)?;
        let v = Mlp::new(&sizes(shape.obs_dim, shape.bins as usize), &mut rng)?;
        Ok(Self { shape, obs_norm, act_norm, rescale, q, v })
    }

    /// Q(s, a): `obs` `[B, O]`, `a` `[B, h·A]` (action units) → `[B]`.
    pub fn q_forward(&self, obs: &Tensor, a: &Tensor) -> candle_core::Result<Tensor> {
        let ha = self.shape.exec_horizon * self.shape.act_dim;
        let on = self.obs_norm.apply(obs)?;
        let an = self.act_norm.apply(a)?;
        let s = self.rescale.forward(&on)?;
        let mu = s.narrow(1, 0, ha)?;
        let l = (s.narrow(1, ha, ha)?.tanh()? * f64::from(LOG_SCALE_MAX))?;
        let at = ((an - mu)? * l.neg()?.exp()?)?;
        self.q.forward(&Tensor::cat(&[on, at], 1)?)?.squeeze(1)
    }

    /// V logits `[B, bins]`.
    pub fn v_logits(&self, obs: &Tensor) -> candle_core::Result<Tensor> {
        self.v.forward(&self.obs_norm.apply(obs)?)
    }

    /// V(s) = Σ softmax(logits)·centres, `[B]`.
    pub fn v_value(&self, obs: &Tensor) -> candle_core::Result<Tensor> {
        let p = candle_nn::ops::softmax(&self.v_logits(obs)?, D::Minus1)?;
        let c = self.centers()?;
        p.broadcast_mul(&c)?.sum(1)
    }

    /// The bin centres `[1, bins]`.
    pub fn centers(&self) -> candle_core::Result<Tensor> {
        let s = &self.shape;
        let c = mulligan_core::targets::bin_centers(s.v_min, s.v_max, s.bins)
            .map_err(|e| candle_core::Error::Msg(e.to_string()))?;
        Tensor::from_vec(c.into_iter().map(|v| v as f32).collect::<Vec<_>>(), (1, s.bins as usize), &Device::Cpu)?
            .to_dtype(DType::F32)
    }

    /// Q parameters (rescaling and Q MLPs).
    pub fn q_vars(&self) -> Vec<Var> {
        let mut v = self.rescale.vars();
        v.extend(self.q.vars());
        v
    }

    /// V parameters.
    pub fn v_vars(&self) -> Vec<Var> {
        self.v.vars()
    }
}
