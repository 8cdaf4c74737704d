//! Fused training of the built-in MLPs (#21): each layer's forward and backward pass and the
//! AdamW update run over buffers allocated once per training run, the matrix products through
//! `gemm` (the kernels candle's CPU backend calls) on one thread. Candle's autograd built a new
//! tensor for every operation of a step, and at the campaign's sizes (128-wide layers, batch 256)
//! that overhead was most of the step.
//!
//! The arithmetic follows candle's operation for operation: `z = x W + b`, SiLU as
//! `z / (1 + e^(−z))` with candle's derivative `σ(z)(1 − silu(z)) + silu(z)`, and [`AdamW`]
//! exactly as `candle_nn::AdamW` updates a parameter, so a trainer written with this module
//! computes what the candle graph did, up to the order of the sums inside the gradients.
//! Two threads share a step by splitting its minibatch ([`Halves`]): each half runs on its own
//! replica of the networks, and the gradient is the sum of the halves' in a fixed order. The
//! halves are the same with one thread (they run one after the other) and every product runs on
//! one thread in a fixed order, so the same inputs give the same bits whatever
//! `RAYON_NUM_THREADS` is. (Splitting each matrix product over two threads instead was slower
//! than one thread at these sizes, as candle's was.)
//!
//! The networks' candle form ([`crate::nn::Mlp`]) stays the one the rest of the crate uses (ONNX
//! export, V over the whole training set, the camera encoders): a [`Mlp`] is made from one and
//! writes its parameters back into it.

use std::ops::Range;

use candle_core::{Device, Tensor};
use gemm::{Parallelism, gemm};

use crate::nn;

/// `dst[m×n] (+)= lhs[m×k] · rhs[k×n]`, each operand given as a slice and its (row, column)
/// strides in elements.
#[allow(clippy::too_many_arguments)]
fn matmul(
    (m, n, k): (usize, usize, usize),
    dst: &mut [f32],
    accumulate: bool,
    lhs: &[f32],
    (lhs_rs, lhs_cs): (usize, usize),
    rhs: &[f32],
    (rhs_rs, rhs_cs): (usize, usize),
) {
    let last = |rows: usize, cols: usize, rs: usize, cs: usize| {
        if rows == 0 || cols == 0 { 0 } else { (rows - 1) * rs + (cols - 1) * cs + 1 }
    };
    // The slices hold every element the strides reach (a broken caller panics here, in safe
    // code, rather than reading out of bounds).
    assert!(dst.len() >= last(m, n, n, 1), "matmul: dst too short");
    assert!(lhs.len() >= last(m, k, lhs_rs, lhs_cs), "matmul: lhs too short");
    assert!(rhs.len() >= last(k, n, rhs_rs, rhs_cs), "matmul: rhs too short");
    if m == 0 || n == 0 {
        return;
    }
    // SAFETY: the asserts above keep every access of the (m, n, k) product with these strides
    // inside the three slices, and `dst` is borrowed mutably, so it aliases neither operand.
    unsafe {
        gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            accumulate,
            lhs.as_ptr(),
            lhs_cs as isize,
            lhs_rs as isize,
            rhs.as_ptr(),
            rhs_cs as isize,
            rhs_rs as isize,
            if accumulate { 1.0 } else { 0.0 },
            1.0,
            false,
            false,
            false,
            Parallelism::None,
        );
    }
}

/// `e^x` for f32 within 2 ulp (Cephes' `expf`: `x = n ln 2 + r`, a degree-6 polynomial in r,
/// 2ⁿ from the exponent bits), in plain arithmetic that the compiler vectorizes (the library's
/// `expf` is a call per element) and that gives the same bits on every machine. Inputs beyond
/// ±87 are clamped there (e^−87 ≈ 1.6·10⁻³⁸, e^87 ≈ 6·10³⁷).
pub fn exp(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    // Round to nearest by the 1.5·2²³ trick (no `round` call, so the loop stays vectorized).
    const MAGIC: f32 = 12_582_912.0;
    let x = x.clamp(-87.0, 87.0);
    let t = x * LOG2E + MAGIC;
    let n = t - MAGIC;
    // n as an integer, from the low bits of t (no float-to-int conversion).
    let k = (t.to_bits() as i32).wrapping_sub(MAGIC.to_bits() as i32);
    let r = (x - n * LN2_HI) - n * LN2_LO;
    let mut p = 1.987_569_1e-4_f32;
    p = p * r + 1.398_199_9e-3;
    p = p * r + 8.333_452e-3;
    p = p * r + 4.166_579_6e-2;
    p = p * r + 1.666_666_5e-1;
    p = p * r + 0.5;
    let y = p * r * r + r + 1.0;
    y * f32::from_bits((k.wrapping_add(127) as u32) << 23)
}

/// SiLU `a = z σ(z)` of every `z`, and the sigmoid `σ(z) = 1 / (1 + e^(−z))` its derivative
/// takes, from one exponential and one division each.
#[inline(always)]
fn silu_plain(z: &[f32], a: &mut [f32], sig: &mut [f32]) {
    for ((a, s), &z) in a.iter_mut().zip(sig.iter_mut()).zip(z) {
        *s = 1.0 / (1.0 + exp(-z));
        *a = z * *s;
    }
}

/// `fn $name(args)` that runs `$plain(args)` compiled for the widest vectors the CPU has
/// (AVX-512F, AVX2, else the baseline): the same operations lane by lane, so the same bits.
macro_rules! widest {
    ($(#[$doc:meta])* fn $name:ident = $plain:ident($($arg:ident: $ty:ty),*)) => {
        $(#[$doc])*
        fn $name($($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f")]
                fn avx512($($arg: $ty),*) {
                    $plain($($arg),*)
                }
                #[target_feature(enable = "avx2")]
                fn avx2($($arg: $ty),*) {
                    $plain($($arg),*)
                }
                if std::arch::is_x86_feature_detected!("avx512f") {
                    // SAFETY: the CPU has AVX-512F.
                    return unsafe { avx512($($arg),*) };
                }
                if std::arch::is_x86_feature_detected!("avx2") {
                    // SAFETY: the CPU has AVX2.
                    return unsafe { avx2($($arg),*) };
                }
            }
            $plain($($arg),*)
        }
    };
}

widest! {
    /// [`silu_plain`].
    fn silu = silu_plain(z: &[f32], a: &mut [f32], sig: &mut [f32])
}

/// `g ← g · silu′(z)`, as candle's derivative `σ(z)(1 − silu(z)) + silu(z)` from the forward
/// pass's `a = silu(z)` and `σ(z)`.
#[inline(always)]
fn silu_back_plain(g: &mut [f32], a: &[f32], sig: &[f32]) {
    for ((g, &a), &s) in g.iter_mut().zip(a).zip(sig) {
        *g *= s * (1.0 - a) + a;
    }
}

widest! {
    /// [`silu_back_plain`].
    fn silu_back = silu_back_plain(g: &mut [f32], a: &[f32], sig: &[f32])
}

/// One dense layer `y = x W + b` (`W` `[in, out]`, row-major) and its gradients.
#[derive(Clone, Debug)]
struct Layer {
    inp: usize,
    out: usize,
    w: Vec<f32>,
    b: Vec<f32>,
    gw: Vec<f32>,
    gb: Vec<f32>,
}

/// An MLP with SiLU between its layers, its activations kept for the backward pass of a batch of
/// up to `rows` rows.
#[derive(Clone, Debug)]
pub struct Mlp {
    layers: Vec<Layer>,
    rows: usize,
    /// The batch's rows.
    used: usize,
    /// `acts[i]`: the input of layer `i` (`acts[0]` the network's input).
    acts: Vec<Vec<f32>>,
    /// `pre[i]`: layer `i`'s output before its SiLU (the last one is the network's output).
    pre: Vec<Vec<f32>>,
    /// `sig[i]`: the sigmoid of `pre[i]` for the SiLU's derivative (empty for the last layer).
    sig: Vec<Vec<f32>>,
    /// The gradient flowing back, two buffers wide enough for any layer.
    delta: [Vec<f32>; 2],
}

impl Mlp {
    /// The parameters of `net`, for batches of up to `rows` rows.
    pub fn from_candle(net: &nn::Mlp, rows: usize) -> candle_core::Result<Self> {
        let mut layers = Vec::with_capacity(net.layers.len());
        for l in &net.layers {
            let (inp, out) = l.w.as_tensor().dims2()?;
            let w = l.w.as_tensor().flatten_all()?.to_vec1::<f32>()?;
            let b = l.b.as_tensor().to_vec1::<f32>()?;
            if b.len() != out || layers.last().is_some_and(|p: &Layer| p.out != inp) {
                return Err(candle_core::Error::Msg("MLP layers do not chain".into()));
            }
            layers.push(Layer { inp, out, gw: vec![0.0; w.len()], gb: vec![0.0; out], w, b });
        }
        if layers.is_empty() {
            return Err(candle_core::Error::Msg("an MLP needs a layer".into()));
        }
        let acts = layers.iter().map(|l| vec![0.0; rows * l.inp]).collect();
        let pre = layers.iter().map(|l| vec![0.0; rows * l.out]).collect();
        let hidden = layers.len() - 1;
        let sig =
            layers.iter().enumerate().map(|(i, l)| vec![0.0; if i < hidden { rows * l.out } else { 0 }]).collect();
        let widest = layers.iter().map(|l| l.inp.max(l.out)).max().unwrap_or(0);
        Ok(Self { layers, rows, used: 0, acts, pre, sig, delta: [vec![0.0; rows * widest], vec![0.0; rows * widest]] })
    }

    /// Writes the parameters back into `net` (the one this was made from).
    pub fn write_to(&self, net: &nn::Mlp) -> candle_core::Result<()> {
        for (l, c) in self.layers.iter().zip(&net.layers) {
            c.w.set(&Tensor::from_slice(&l.w, (l.inp, l.out), &Device::Cpu)?)?;
            c.b.set(&Tensor::from_slice(&l.b, l.out, &Device::Cpu)?)?;
        }
        Ok(())
    }

    /// The gradients of the last [`Self::backward`]: each layer's weight, then its bias.
    pub fn gradients(&self) -> impl Iterator<Item = &[f32]> {
        self.layers.iter().flat_map(|l| [&l.gw[..], &l.gb[..]])
    }

    /// Width of the input.
    pub fn input_dim(&self) -> usize {
        self.layers[0].inp
    }

    /// Width of the output.
    pub fn output_dim(&self) -> usize {
        self.layers[self.layers.len() - 1].out
    }

    /// The input buffer of the next [`Self::forward`]: `rows × input_dim` values to fill in.
    pub fn input_mut(&mut self, rows: usize) -> &mut [f32] {
        let rows = rows.min(self.rows);
        let n = rows * self.layers[0].inp;
        &mut self.acts[0][..n]
    }

    /// The forward pass over the first `rows` rows of the input buffer ([`Self::input_mut`]);
    /// returns the output, `rows × output_dim`. Keeps what [`Self::backward`] needs.
    pub fn forward(&mut self, rows: usize) -> &[f32] {
        let rows = rows.min(self.rows);
        self.used = rows;
        let last = self.layers.len() - 1;
        for (i, l) in self.layers.iter().enumerate() {
            let (before, after) = self.acts.split_at_mut(i + 1);
            let x = &before[i][..rows * l.inp];
            let z = &mut self.pre[i][..rows * l.out];
            // z = b, then z += x W (gemm adds the whole product to z: `x W + b` to the bit).
            for row in z.chunks_exact_mut(l.out) {
                row.copy_from_slice(&l.b);
            }
            matmul((rows, l.out, l.inp), z, true, x, (l.inp, 1), &l.w, (l.out, 1));
            if i < last {
                silu(z, &mut after[0][..rows * l.out], &mut self.sig[i][..rows * l.out]);
            }
        }
        &self.pre[last][..rows * self.layers[last].out]
    }

    /// Sets every gradient to zero (a step with no rows).
    pub fn zero_gradients(&mut self) {
        for l in &mut self.layers {
            l.gw.iter_mut().chain(l.gb.iter_mut()).for_each(|g| *g = 0.0);
        }
    }

    /// The backward pass of the last [`Self::forward`] for the loss gradient `dy` with respect
    /// to its output (`rows × output_dim`): sets every parameter's gradient, and, given `dx`
    /// (`rows × input_dim`), writes the gradient with respect to the input there.
    pub fn backward(&mut self, dy: &[f32], dx: Option<&mut [f32]>) {
        let rows = self.used;
        if rows == 0 {
            self.zero_gradients();
            return;
        }
        let n = self.layers.len();
        let [cur, next] = &mut self.delta;
        cur[..rows * self.layers[n - 1].out].copy_from_slice(&dy[..rows * self.layers[n - 1].out]);
        let mut dx = dx;
        for i in (0..n).rev() {
            let l = &mut self.layers[i];
            let d = &cur[..rows * l.out];
            let x = &self.acts[i][..rows * l.inp];
            // dW = xᵀ d, db = Σ_rows d.
            matmul((l.inp, l.out, rows), &mut l.gw, false, x, (1, l.inp), d, (l.out, 1));
            l.gb.iter_mut().for_each(|g| *g = 0.0);
            for row in d.chunks_exact(l.out) {
                l.gb.iter_mut().zip(row).for_each(|(g, v)| *g += v);
            }
            if i == 0 {
                if let Some(dx) = dx.take() {
                    matmul((rows, l.inp, l.out), &mut dx[..rows * l.inp], false, d, (l.out, 1), &l.w, (1, l.out));
                }
                break;
            }
            // d(input) = d Wᵀ, then through the SiLU of the layer before (whose output is this
            // layer's input).
            let dn = &mut next[..rows * l.inp];
            matmul((rows, l.inp, l.out), dn, false, d, (l.out, 1), &l.w, (1, l.out));
            silu_back(dn, x, &self.sig[i - 1][..rows * l.inp]);
            std::mem::swap(cur, next);
        }
    }
}

/// The networks one half of a minibatch trains through (see [`Halves`]).
pub trait Replica: Send {
    /// Its MLPs, in a fixed order.
    fn mlps(&mut self) -> Vec<&mut Mlp>;
}

/// A minibatch of `batch` rows in two fixed halves, `0..⌈batch/2⌉` and the rest, each worked by
/// its own [`Replica`] on its own rayon thread.
#[derive(Debug)]
pub struct Halves<T> {
    /// The replicas.
    pub parts: [T; 2],
    /// Their rows.
    pub rows: [Range<usize>; 2],
}

impl<T: Replica> Halves<T> {
    /// Two replicas made by `make(rows)` for `batch` rows.
    pub fn new<E>(batch: usize, make: impl Fn(usize) -> Result<T, E>) -> Result<Self, E> {
        let mid = batch.div_ceil(2);
        let rows = [0..mid, mid..batch];
        Ok(Self { parts: [make(rows[0].len())?, make(rows[1].len())?], rows })
    }

    /// `work(replica, its rows)` on both halves, in parallel when the pool has two threads.
    pub fn run<R: Send>(&mut self, work: impl Fn(&mut T, Range<usize>) -> R + Sync) -> [R; 2] {
        let [a, b] = &mut self.parts;
        let [ra, rb] = self.rows.clone();
        let (x, y) = rayon::join(|| work(a, ra), || work(b, rb));
        [x, y]
    }

    /// Adds the second half's gradients into the first's: the first then holds the step's.
    pub fn sum_gradients(&mut self) {
        let [a, b] = &mut self.parts;
        for (x, y) in a.mlps().into_iter().zip(b.mlps()) {
            for (lx, ly) in x.layers.iter_mut().zip(&y.layers) {
                lx.gw.iter_mut().zip(&ly.gw).for_each(|(g, h)| *g += h);
                lx.gb.iter_mut().zip(&ly.gb).for_each(|(g, h)| *g += h);
            }
        }
    }

    /// Copies the first half's parameters (after the optimiser stepped them) into the second.
    pub fn sync(&mut self) {
        let [a, b] = &mut self.parts;
        for (x, y) in a.mlps().into_iter().zip(b.mlps()) {
            for (lx, ly) in x.layers.iter().zip(&mut y.layers) {
                ly.w.copy_from_slice(&lx.w);
                ly.b.copy_from_slice(&lx.b);
            }
        }
    }
}

/// AdamW over the parameters of several [`Mlp`]s, as `candle_nn::AdamW` (β₁ 0.9, β₂ 0.999,
/// ε 1e-8, decoupled weight decay `θ ← θ(1 − lr·λ)`).
#[derive(Clone, Debug)]
pub struct AdamW {
    lr: f64,
    weight_decay: f64,
    step: i32,
    /// First and second moments, one pair per parameter tensor in visiting order.
    moments: Vec<(Vec<f32>, Vec<f32>)>,
}

impl AdamW {
    /// For the parameters of `nets`, in this order at every [`Self::step`].
    pub fn new(nets: &[&Mlp], lr: f64, weight_decay: f64) -> Self {
        let moments = nets
            .iter()
            .flat_map(|n| n.layers.iter())
            .flat_map(|l| [l.w.len(), l.b.len()])
            .map(|n| (vec![0.0; n], vec![0.0; n]))
            .collect();
        Self { lr, weight_decay, step: 0, moments }
    }

    /// One update of every parameter of `nets` (the ones given to [`Self::new`]) from its gradient.
    pub fn step(&mut self, nets: &mut [&mut Mlp]) {
        const BETA1: f64 = 0.9;
        const BETA2: f64 = 0.999;
        const EPS: f64 = 1e-8;
        self.step += 1;
        // candle's affine operations take their scalars as f32.
        let scale_m = (1.0 / (1.0 - BETA1.powi(self.step))) as f32;
        let scale_v = (1.0 / (1.0 - BETA2.powi(self.step))) as f32;
        let decay = (1.0 - self.lr * self.weight_decay) as f32;
        let (b1, c1, b2, c2) = (BETA1 as f32, (1.0 - BETA1) as f32, BETA2 as f32, (1.0 - BETA2) as f32);
        let (lr, eps) = (self.lr as f32, EPS as f32);
        let params =
            nets.iter_mut().flat_map(|n| n.layers.iter_mut()).flat_map(|l| [(&mut l.w, &l.gw), (&mut l.b, &l.gb)]);
        let k = [b1, c1, b2, c2, scale_m, scale_v, eps, decay, lr];
        for ((theta, grad), (m, v)) in params.zip(self.moments.iter_mut()) {
            adamw(theta, grad, m, v, &k);
        }
    }
}

/// One AdamW update of `theta` from `grad` and its moments, with `k` = [β₁, 1 − β₁, β₂, 1 − β₂,
/// 1/(1 − β₁ᵗ), 1/(1 − β₂ᵗ), ε, 1 − lr·λ, lr], in candle's order of operations.
#[inline(always)]
fn adamw_plain(theta: &mut [f32], grad: &[f32], m: &mut [f32], v: &mut [f32], k: &[f32; 9]) {
    let [b1, c1, b2, c2, scale_m, scale_v, eps, decay, lr] = *k;
    for (((t, &g), m), v) in theta.iter_mut().zip(grad).zip(m.iter_mut()).zip(v.iter_mut()) {
        *m = *m * b1 + g * c1;
        *v = *v * b2 + (g * g) * c2;
        let m_hat = *m * scale_m;
        let v_hat = *v * scale_v;
        let adjusted = m_hat / (v_hat.sqrt() + eps);
        *t = *t * decay - adjusted * lr;
    }
}

widest! {
    /// [`adamw_plain`].
    fn adamw = adamw_plain(theta: &mut [f32], grad: &[f32], m: &mut [f32], v: &mut [f32], k: &[f32; 9])
}

#[cfg(test)]
pub(crate) mod tests {
    use candle_core::{Device, Tensor, Var};

    #[test]
    fn exp_is_within_two_ulp_of_the_librarys() {
        let mut worst = 0u32;
        for i in 0..=200_000 {
            let x = -87.0 + 174.0 * i as f32 / 200_000.0;
            let (got, want) = (super::exp(x), x.exp());
            worst = worst.max(got.to_bits().abs_diff(want.to_bits()));
        }
        assert!(worst <= 2, "{worst} ulp");
        assert_eq!(super::exp(0.0), 1.0);
        assert!(super::exp(-1e4) > 0.0 && super::exp(1e4).is_finite());
    }
    use candle_nn::{AdamW as CandleAdamW, Optimizer, ParamsAdamW};

    use super::{AdamW, Mlp};
    use crate::nn;
    use crate::rng::Gaussian;

    /// `n` standard normal values from `seed`.
    pub(crate) fn randn(n: usize, seed: u64) -> Vec<f32> {
        let mut v = vec![0f32; n];
        Gaussian::new(seed).fill(&mut v);
        v
    }

    /// `got` equals candle's `want` to `tol` relative (plus `tol` absolute).
    pub(crate) fn close(got: &[f32], want: &[f32], tol: f32, what: &str) {
        assert_eq!(got.len(), want.len(), "{what}");
        for (i, (g, w)) in got.iter().zip(want).enumerate() {
            assert!((g - w).abs() <= tol * (1.0 + w.abs()), "{what}[{i}]: {g} vs candle {w}");
        }
    }

    #[test]
    fn forward_and_gradients_are_candles_autograd() {
        let net = nn::Mlp::new(&[7, 16, 12, 5], &mut Gaussian::new(3)).unwrap();
        let (rows, x, dy) = (9, randn(9 * 7, 4), randn(9 * 5, 5));
        // Candle: d/dθ of Σ y ⊙ dy is the backward pass of dy.
        let xv = Var::from_slice(&x, (rows, 7), &Device::Cpu).unwrap();
        let y = net.forward(xv.as_tensor()).unwrap();
        let loss = (&y * Tensor::from_slice(&dy, (rows, 5), &Device::Cpu).unwrap()).unwrap().sum_all().unwrap();
        let grads = loss.backward().unwrap();

        let mut ours = Mlp::from_candle(&net, 16).unwrap();
        ours.input_mut(rows).copy_from_slice(&x);
        let out = ours.forward(rows).to_vec();
        close(&out, &y.flatten_all().unwrap().to_vec1::<f32>().unwrap(), 1e-5, "output");
        let mut dx = vec![0f32; rows * 7];
        ours.backward(&dy, Some(&mut dx));
        for (k, (g, v)) in ours.gradients().zip(net.vars()).enumerate() {
            let want = grads.get(v.as_tensor()).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap();
            close(g, &want, 1e-5, &format!("parameter {k}"));
        }
        close(&dx, &grads.get(xv.as_tensor()).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap(), 1e-5, "dx");
    }

    #[test]
    fn adamw_updates_as_candles_bit_for_bit() {
        let net = nn::Mlp::new(&[3, 4, 2], &mut Gaussian::new(8)).unwrap();
        let reference = nn::Mlp::new(&[3, 4, 2], &mut Gaussian::new(8)).unwrap();
        let mut ours = Mlp::from_candle(&net, 2).unwrap();
        let (lr, wd) = (1e-3, 1e-2);
        let mut opt = AdamW::new(&[&ours], lr, wd);
        let mut theirs =
            CandleAdamW::new(reference.vars(), ParamsAdamW { lr, weight_decay: wd, ..Default::default() }).unwrap();
        for step in 0..4 {
            // The same gradients on both sides: ours from a backward pass, candle's from the
            // surrogate Σ θ ⊙ g.
            let x = randn(2 * 3, 10 + step);
            ours.input_mut(2).copy_from_slice(&x);
            ours.forward(2);
            ours.backward(&randn(2 * 2, 20 + step), None);
            let mut surrogate = Tensor::zeros((), candle_core::DType::F32, &Device::Cpu).unwrap();
            for (g, v) in ours.gradients().zip(reference.vars()) {
                let g = Tensor::from_slice(g, v.as_tensor().shape(), &Device::Cpu).unwrap();
                surrogate = (surrogate + (v.as_tensor() * g).unwrap().sum_all().unwrap()).unwrap();
            }
            theirs.backward_step(&surrogate).unwrap();
            opt.step(&mut [&mut ours]);
        }
        ours.write_to(&net).unwrap();
        for (a, b) in net.vars().iter().zip(reference.vars()) {
            let (a, b) = (
                a.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
                b.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
            );
            assert_eq!(a, b);
        }
    }
}
