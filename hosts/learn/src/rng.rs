//! Seeded random numbers for sampling noise, weight initialization and minibatches: the core's
//! SplitMix64 (`mulligan_core::rng`) with Marsaglia's polar method for Gaussians, so every random choice of this
//! crate is fixed by a seed and identical on every platform.

use mulligan_core::rng::SplitMix64;

/// Standard normal `f32`s from a seed (the polar method, both outputs used).
#[derive(Clone, Debug)]
pub struct Gaussian {
    rng: SplitMix64,
    spare: Option<f64>,
}

impl Gaussian {
    /// A stream for `seed`.
    pub fn new(seed: u64) -> Self {
        Self { rng: SplitMix64::new(seed), spare: None }
    }

    /// The next standard normal value.
    pub fn next_f64(&mut self) -> f64 {
        if let Some(s) = self.spare.take() {
            return s;
        }
        // Marsaglia's polar form: a point uniform in the unit disc (1.27 draws of two uniforms
        // on average) and no trigonometry.
        loop {
            let u = 2.0 * self.rng.next_f64() - 1.0;
            let v = 2.0 * self.rng.next_f64() - 1.0;
            let s = u * u + v * v;
            if s > 0.0 && s < 1.0 {
                let k = (-2.0 * s.ln() / s).sqrt();
                self.spare = Some(v * k);
                return u * k;
            }
        }
    }

    /// Fills `out` with standard normal values.
    pub fn fill(&mut self, out: &mut [f32]) {
        for v in out {
            *v = self.next_f64() as f32;
        }
    }

    /// A uniform `f64` in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        self.rng.next_f64()
    }

    /// A uniform integer in `0..n` (`n > 0`).
    pub fn below(&mut self, n: usize) -> usize {
        self.rng.below(n.max(1) as u64) as usize
    }
}

#[cfg(test)]
mod tests {
    use super::Gaussian;

    #[test]
    fn moments_and_determinism() {
        let mut g = Gaussian::new(7);
        let xs: Vec<f64> = (0..20000).map(|_| g.next_f64()).collect();
        let mean = xs.iter().sum::<f64>() / xs.len() as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / xs.len() as f64;
        assert!(mean.abs() < 0.03, "{mean}");
        assert!((var - 1.0).abs() < 0.05, "{var}");
        let mut a = vec![0.0f32; 9];
        let mut b = vec![0.0f32; 9];
        Gaussian::new(3).fill(&mut a);
        Gaussian::new(3).fill(&mut b);
        assert_eq!(a, b);
        Gaussian::new(4).fill(&mut b);
        assert_ne!(a, b);
    }
}
