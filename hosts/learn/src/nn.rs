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
//! - [`Encoder`]: a policy that sees (model contract 2) takes each camera through a small
//!   convolutional encoder of its own (robomimic's low-resolution scale: three 3×3 convolutions
//!   of 16, 32 and 32 channels, the first two at stride 2, ReLU between them) ending in a spatial
//!   softmax (robomimic's `SpatialSoftmax` without its learnable temperature: per channel, the
//!   expected image position under a softmax over its pixels), so each camera gives 64 features,
//!   image positions in [−1, 1]. The encoder's parameters come from the seed after the MLPs'. They
//!   join the standardized observation wherever the networks take the state.
//!
//! The same forward passes are written as ONNX graphs by [`crate::onnx`].

use candle_core::{D, DType, Device, Tensor, Var};

use crate::contract::CameraInput;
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

    /// One row `x` standardized into `out` (the same f32 arithmetic as the tensor form).
    pub fn apply_row(&self, x: &[f32], out: &mut [f32]) {
        for (((o, &v), &m), &s) in out.iter_mut().zip(x).zip(&self.mean).zip(&self.inv_std) {
            *o = (v - m) * s;
        }
    }

    fn apply(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let n = self.mean.len();
        let m = Tensor::from_slice(&self.mean, (1, n), &Device::Cpu)?;
        let s = Tensor::from_slice(&self.inv_std, (1, n), &Device::Cpu)?;
        x.broadcast_sub(&m)?.broadcast_mul(&s)
    }
}

/// One 3×3 convolution `[out, in, 3, 3]` with padding 1.
#[derive(Clone, Debug)]
pub struct Conv {
    /// Kernel `[out, in, 3, 3]`.
    pub w: Var,
    /// Bias `[out]`.
    pub b: Var,
    /// Stride.
    pub stride: usize,
}

impl Conv {
    fn new(inp: usize, out: usize, stride: usize, rng: &mut Gaussian) -> candle_core::Result<Self> {
        // PyTorch's default Conv2d initialization: uniform ±1/√fan_in, fan_in = in · 3 · 3.
        let bound = 1.0 / ((inp * 9) as f64).sqrt();
        let mut u = |n: usize| -> Vec<f32> { (0..n).map(|_| ((rng.uniform() * 2.0 - 1.0) * bound) as f32).collect() };
        let w = Var::from_vec(u(out * inp * 9), (out, inp, 3, 3), &Device::Cpu)?;
        let b = Var::from_vec(u(out), out, &Device::Cpu)?;
        Ok(Self { w, b, stride })
    }

    /// `[B, in, h, w]` → `[B, out, h', w']`, as im2col and one matrix product: the nine shifted
    /// (and strided) views of the zero-padded input are gathered with `index_select`, whose
    /// gradient is a scatter-add, so training needs no transposed convolution (candle's CPU
    /// conv2d backward was ~100× slower at the encoder's sizes) and no gradient for the pixels.
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let (b, c, h, w) = x.dims4()?;
        let (out, s) = (self.b.as_tensor().dim(0)?, self.stride);
        let (oh, ow) = (conv_side(h, s), conv_side(w, s));
        let padded = x.pad_with_zeros(2, 1, 1)?.pad_with_zeros(3, 1, 1)?;
        let index =
            |k: usize, n: usize| Tensor::from_vec((0..n).map(|i| (k + s * i) as u32).collect(), n, &Device::Cpu);
        let mut views = Vec::with_capacity(9);
        for ky in 0..3 {
            let rows = padded.index_select(&index(ky, oh)?, 2)?;
            for kx in 0..3 {
                views.push(rows.index_select(&index(kx, ow)?, 3)?);
            }
        }
        // [B, in, 9, h', w'] → [B, in·9, h'·w'], in the kernel's (in, ky, kx) order.
        let patches = Tensor::stack(&views, 2)?.reshape((b, c * 9, oh * ow))?;
        let kernel = self.w.as_tensor().reshape((out, c * 9))?;
        kernel
            .broadcast_matmul(&patches)?
            .reshape((b, out, oh, ow))?
            .broadcast_add(&self.b.as_tensor().reshape((1, out, 1, 1))?)
    }
}

/// Channels of the encoder's convolutions (the last is the spatial softmax's keypoints).
pub const ENCODER_CHANNELS: [usize; 3] = [16, 32, 32];
/// Strides of the encoder's convolutions.
pub const ENCODER_STRIDES: [usize; 3] = [2, 2, 1];

/// A camera's convolutional encoder with a spatial softmax (see the module docs): uint8 pixels
/// (as f32 0..=255) `[B, 3, height, width]` → `[B, 2 · 32]` (x then y of each keypoint).
#[derive(Clone, Debug)]
pub struct Encoder {
    /// The camera and the image size it takes.
    pub camera: CameraInput,
    /// The convolutions.
    pub convs: Vec<Conv>,
    /// Per pixel of the last feature map (row-major), its position `[x, y]` in [−1, 1].
    pub positions: Vec<f32>,
}

/// The side of a 3×3, padding-1 convolution's output at `stride` for input side `n`.
fn conv_side(n: usize, stride: usize) -> usize {
    (n + 2 - 3) / stride + 1
}

impl Encoder {
    /// A freshly initialized encoder for `camera`'s images.
    pub fn new(camera: &CameraInput, rng: &mut Gaussian) -> candle_core::Result<Self> {
        let mut convs = Vec::new();
        let (mut inp, mut h, mut w) = (3, camera.height as usize, camera.width as usize);
        for (&out, &stride) in ENCODER_CHANNELS.iter().zip(&ENCODER_STRIDES) {
            convs.push(Conv::new(inp, out, stride, rng)?);
            (inp, h, w) = (out, conv_side(h, stride), conv_side(w, stride));
        }
        // np.meshgrid(linspace(-1, 1, w), linspace(-1, 1, h)), as robomimic's SpatialSoftmax.
        let lin = |n: usize, i: usize| if n > 1 { -1.0 + 2.0 * i as f32 / (n - 1) as f32 } else { 0.0 };
        let positions = (0..h).flat_map(|y| (0..w).flat_map(move |x| [lin(w, x), lin(h, y)])).collect();
        Ok(Self { camera: camera.clone(), convs, positions })
    }

    /// Features of the encoder's output.
    pub fn features(&self) -> usize {
        2 * ENCODER_CHANNELS[2]
    }

    /// The side lengths `(height, width)` of the last feature map.
    pub fn map_size(&self) -> (usize, usize) {
        let (mut h, mut w) = (self.camera.height as usize, self.camera.width as usize);
        for &s in &ENCODER_STRIDES {
            (h, w) = (conv_side(h, s), conv_side(w, s));
        }
        (h, w)
    }

    /// `[B, 3, height, width]` pixels (f32 0..=255) → `[B, 64]`.
    pub fn forward(&self, pixels: &Tensor) -> candle_core::Result<Tensor> {
        let b = pixels.dim(0)?;
        let scale = Tensor::new(&[1.0f32 / 255.0], &Device::Cpu)?.reshape((1, 1, 1, 1))?;
        let mut h = pixels.broadcast_mul(&scale)?;
        for (i, c) in self.convs.iter().enumerate() {
            h = c.forward(&h)?;
            if i + 1 < self.convs.len() {
                h = h.relu()?;
            }
        }
        let (mh, mw) = self.map_size();
        let k = ENCODER_CHANNELS[2];
        let attention = candle_nn::ops::softmax(&h.reshape((b, k, mh * mw))?, D::Minus1)?;
        let pos = Tensor::from_slice(&self.positions, (mh * mw, 2), &Device::Cpu)?;
        attention.broadcast_matmul(&pos)?.reshape((b, 2 * k))
    }

    /// Parameters.
    pub fn vars(&self) -> Vec<Var> {
        self.convs.iter().flat_map(|c| [c.w.clone(), c.b.clone()]).collect()
    }
}

/// The encoders of `cameras`, from `rng` after the networks' other layers.
fn encoders(cameras: &[CameraInput], rng: &mut Gaussian) -> candle_core::Result<Vec<Encoder>> {
    cameras.iter().map(|c| Encoder::new(c, rng)).collect()
}

/// The state the networks take: the standardized observation, then each camera's features.
fn state(norm: &Standardize, encoders: &[Encoder], obs: &Tensor, images: &[Tensor]) -> candle_core::Result<Tensor> {
    if images.len() != encoders.len() {
        return Err(candle_core::Error::Msg(format!("{} images for {} cameras", images.len(), encoders.len())));
    }
    let mut parts = vec![norm.apply(obs)?];
    for (e, im) in encoders.iter().zip(images) {
        parts.push(e.forward(im)?);
    }
    if parts.len() == 1 { Ok(parts.remove(0)) } else { Tensor::cat(&parts, 1) }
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
    /// The cameras it sees, each through its own [`Encoder`] (none: the observation alone).
    pub cameras: Vec<CameraInput>,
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
    /// One encoder per camera of `shape.cameras`.
    pub encoders: Vec<Encoder>,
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
        let features = shape.cameras.len() * 2 * ENCODER_CHANNELS[2];
        let mut sizes = vec![shape.obs_dim + features + shape.horizon * shape.act_dim + 2 * freqs.len()];
        sizes.extend(&shape.hidden);
        sizes.push(shape.horizon * shape.act_dim);
        let mlp = Mlp::new(&sizes, &mut rng)?;
        let encoders = encoders(&shape.cameras, &mut rng)?;
        let sqrt_alpha = alphas_cumprod.iter().map(|a| a.sqrt() as f32).collect();
        let inv_sqrt_one_minus_alpha = alphas_cumprod.iter().map(|a| (1.0 / (1.0 - a).sqrt()) as f32).collect();
        Ok(Self { shape, obs_norm, freqs, mlp, encoders, sqrt_alpha, inv_sqrt_one_minus_alpha })
    }

    /// The clean-chunk prediction x̂_0: `obs` `[B, O]`, one image `[B, 3, height, width]` (f32
    /// 0..=255) per camera, `x` `[B, H·A]`, `t` `[B]` (f32) → `[B, H·A]`.
    pub fn predict_sample(
        &self,
        obs: &Tensor,
        images: &[Tensor],
        x: &Tensor,
        t: &Tensor,
    ) -> candle_core::Result<Tensor> {
        let half = self.freqs.len();
        let f = Tensor::from_slice(&self.freqs, (1, half), &Device::Cpu)?;
        let arg = t.unsqueeze(1)?.broadcast_mul(&f)?;
        let emb = Tensor::cat(&[arg.sin()?, arg.cos()?], 1)?;
        let h = Tensor::cat(&[state(&self.obs_norm, &self.encoders, obs, images)?, x.clone(), emb], 1)?;
        self.mlp.forward(&h)
    }

    /// ε prediction, the contract's output: `(x − √ᾱ_t x̂_0) / √(1 − ᾱ_t)`, shapes as
    /// [`Self::predict_sample`]; every t must be a training timestep.
    pub fn forward(&self, obs: &Tensor, images: &[Tensor], x: &Tensor, t: &Tensor) -> candle_core::Result<Tensor> {
        let x0 = self.predict_sample(obs, images, x, t)?;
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
        let mut v = self.mlp.vars();
        v.extend(self.encoders.iter().flat_map(Encoder::vars));
        v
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
    /// The cameras it sees, each through its own [`Encoder`] (shared by Q, its rescaling and V).
    pub cameras: Vec<CameraInput>,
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
    /// One encoder per camera of `shape.cameras`; the state is `O` plus their features.
    pub encoders: Vec<Encoder>,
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
        let s = shape.obs_dim + shape.cameras.len() * 2 * ENCODER_CHANNELS[2];
        let rescale = Mlp::new(&sizes(s, 2 * ha), &mut rng)?;
        let q = Mlp::new(&sizes(s + ha, 1), &mut rng)?;
        let v = Mlp::new(&sizes(s, shape.bins as usize), &mut rng)?;
        let encoders = encoders(&shape.cameras, &mut rng)?;
        Ok(Self { shape, obs_norm, act_norm, rescale, q, v, encoders })
    }

    /// The state the heads take: the standardized `obs` `[B, O]` and the features of `images`
    /// (one `[B, 3, height, width]`, f32 0..=255, per camera).
    pub fn state(&self, obs: &Tensor, images: &[Tensor]) -> candle_core::Result<Tensor> {
        state(&self.obs_norm, &self.encoders, obs, images)
    }

    /// Q(s, a) from the state ([`Self::state`]) and `a` `[B, h·A]` (action units) → `[B]`.
    pub fn q_forward(&self, on: &Tensor, a: &Tensor) -> candle_core::Result<Tensor> {
        let ha = self.shape.exec_horizon * self.shape.act_dim;
        let on = on.clone();
        let an = self.act_norm.apply(a)?;
        let s = self.rescale.forward(&on)?;
        let mu = s.narrow(1, 0, ha)?;
        let l = (s.narrow(1, ha, ha)?.tanh()? * f64::from(LOG_SCALE_MAX))?;
        let at = ((an - mu)? * l.neg()?.exp()?)?;
        self.q.forward(&Tensor::cat(&[on, at], 1)?)?.squeeze(1)
    }

    /// V logits `[B, bins]` from the state ([`Self::state`]).
    pub fn v_logits(&self, on: &Tensor) -> candle_core::Result<Tensor> {
        self.v.forward(on)
    }

    /// V(s) = Σ softmax(logits)·centres, `[B]`, from the state ([`Self::state`]).
    pub fn v_value(&self, on: &Tensor) -> candle_core::Result<Tensor> {
        let p = candle_nn::ops::softmax(&self.v_logits(on)?, D::Minus1)?;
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

    /// Q parameters (rescaling and Q MLPs, and the encoders).
    pub fn q_vars(&self) -> Vec<Var> {
        let mut v = self.rescale.vars();
        v.extend(self.q.vars());
        v.extend(self.encoders.iter().flat_map(Encoder::vars));
        v
    }

    /// V parameters.
    pub fn v_vars(&self) -> Vec<Var> {
        self.v.vars()
    }
}
