//! The DDIM noise scheduler (Song, Meng & Ermon 2021, deterministic η = 0), configured with the
//! same fields and defaults as `diffusers.DDIMScheduler` so a Diffusion Policy's scheduler config
//! maps onto the contract one to one.
//!
//! - β schedules: `linear` (`linspace(β_start, β_end, T)`), `scaled_linear`
//!   (`linspace(√β_start, √β_end, T)²`) and `squaredcos_cap_v2` (the cosine ᾱ of Nichol & Dhariwal
//!   2021, `β_i = min(1 − ᾱ((i+1)/T)/ᾱ(i/T), 0.999)`, `ᾱ(t) = cos²((t + 0.008)/1.008 · π/2)`).
//! - ᾱ_t = Π_{i≤t} (1 − β_i), in f64.
//! - Inference timesteps ("leading" spacing): `k = T / n` (integer division), `t_j = (n − 1 − j)·k
//!   + steps_offset`; the previous timestep of `t` is `t − k`, whose ᾱ is 1 (`set_alpha_to_one`)
//!   or ᾱ_0 when `t − k < 0`.
//! - One step: `x̂_0 = (x_t − √(1−ᾱ_t) ε) / √ᾱ_t`, clipped to `[−r, r]` if `clip_sample`, then
//!   `x_{prev} = √ᾱ_prev x̂_0 + √(1−ᾱ_prev) ε`.
//!
//! Checked against `fixtures/ddim.json`, written by `fixtures/gen_fixtures.py` (numpy, following
//! the paper's equations and diffusers' conventions; diffusers itself needs torch).

use std::f64::consts::FRAC_PI_2;

/// How β grows over the training timesteps.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BetaSchedule {
    /// `linspace(β_start, β_end, T)`.
    Linear,
    /// `linspace(√β_start, √β_end, T)²`.
    ScaledLinear,
    /// Cosine ᾱ, β capped at 0.999 (Diffusion Policy's choice).
    SquaredcosCapV2,
}

impl BetaSchedule {
    /// The diffusers name.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Linear => "linear",
            Self::ScaledLinear => "scaled_linear",
            Self::SquaredcosCapV2 => "squaredcos_cap_v2",
        }
    }

    /// From the diffusers name.
    pub fn parse(name: &str) -> Option<Self> {
        match name {
            "linear" => Some(Self::Linear),
            "scaled_linear" => Some(Self::ScaledLinear),
            "squaredcos_cap_v2" => Some(Self::SquaredcosCapV2),
            _ => None,
        }
    }
}

/// The scheduler's parameters (diffusers' `DDIMScheduler` config names).
#[derive(Clone, Debug, PartialEq)]
pub struct DdimConfig {
    /// Number of training timesteps T.
    pub num_train_timesteps: usize,
    /// β schedule.
    pub beta_schedule: BetaSchedule,
    /// First β (linear schedules only).
    pub beta_start: f64,
    /// Last β (linear schedules only).
    pub beta_end: f64,
    /// Clip the predicted clean sample to `[-clip_sample_range, clip_sample_range]`.
    pub clip_sample: bool,
    /// See `clip_sample`.
    pub clip_sample_range: f64,
    /// ᾱ before the first timestep is 1 (else ᾱ_0).
    pub set_alpha_to_one: bool,
    /// Added to every inference timestep.
    pub steps_offset: usize,
}

impl Default for DdimConfig {
    /// Diffusion Policy's (Chi et al. 2023) DDIM configuration: T = 100, squaredcos_cap_v2,
    /// clipping to [−1, 1].
    fn default() -> Self {
        Self {
            num_train_timesteps: 100,
            beta_schedule: BetaSchedule::SquaredcosCapV2,
            beta_start: 0.0001,
            beta_end: 0.02,
            clip_sample: true,
            clip_sample_range: 1.0,
            set_alpha_to_one: true,
            steps_offset: 0,
        }
    }
}

/// A bad scheduler parameter, named by its config field.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("DDIM scheduler: `{field}`: {problem}")]
pub struct SchedulerError {
    /// The config field (`num_train_timesteps`, `beta_end`, `num_inference_steps`…).
    pub field: &'static str,
    /// What is wrong.
    pub problem: String,
}

fn err(field: &'static str, problem: impl Into<String>) -> SchedulerError {
    SchedulerError { field, problem: problem.into() }
}

impl DdimConfig {
    /// Checks the parameters.
    pub fn validate(&self) -> Result<(), SchedulerError> {
        if !(2..=100_000).contains(&self.num_train_timesteps) {
            return Err(err("num_train_timesteps", format!("must be in 2..=100000, got {}", self.num_train_timesteps)));
        }
        // Checked for every schedule (they are part of the contract even where unused).
        if !(self.beta_start > 0.0 && self.beta_start < 1.0) {
            return Err(err("beta_start", format!("must be in (0, 1), got {}", self.beta_start)));
        }
        if !(self.beta_end >= self.beta_start && self.beta_end < 1.0) {
            return Err(err("beta_end", format!("must be in [beta_start, 1), got {}", self.beta_end)));
        }
        if !(self.clip_sample_range > 0.0 && self.clip_sample_range.is_finite()) {
            return Err(err("clip_sample_range", format!("must be positive, got {}", self.clip_sample_range)));
        }
        if self.steps_offset >= self.num_train_timesteps {
            return Err(err("steps_offset", "must be below num_train_timesteps"));
        }
        Ok(())
    }

    /// β_i, i < T.
    pub fn betas(&self) -> Vec<f64> {
        let t = self.num_train_timesteps;
        let lin = |a: f64, b: f64| (0..t).map(move |i| a + (b - a) * i as f64 / (t - 1) as f64);
        match self.beta_schedule {
            BetaSchedule::Linear => lin(self.beta_start, self.beta_end).collect(),
            BetaSchedule::ScaledLinear => lin(self.beta_start.sqrt(), self.beta_end.sqrt()).map(|b| b * b).collect(),
            BetaSchedule::SquaredcosCapV2 => {
                let alpha_bar = |x: f64| ((x + 0.008) / 1.008 * FRAC_PI_2).cos().powi(2);
                (0..t)
                    .map(|i| {
                        let (t1, t2) = (i as f64 / t as f64, (i + 1) as f64 / t as f64);
                        (1.0 - alpha_bar(t2) / alpha_bar(t1)).min(0.999)
                    })
                    .collect()
            }
        }
    }

    /// ᾱ_t = Π_{i≤t} (1 − β_i), t < T.
    pub fn alphas_cumprod(&self) -> Vec<f64> {
        let mut acc = 1.0;
        self.betas()
            .into_iter()
            .map(|b| {
                acc *= 1.0 - b;
                acc
            })
            .collect()
    }
}

/// Per-step coefficients of one inference step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepCoefficients {
    /// The timestep fed to the denoiser.
    pub timestep: i64,
    /// √ᾱ_t.
    pub sqrt_alpha: f64,
    /// √(1 − ᾱ_t).
    pub sqrt_one_minus_alpha: f64,
    /// √ᾱ_prev.
    pub sqrt_alpha_prev: f64,
    /// √(1 − ᾱ_prev).
    pub sqrt_one_minus_alpha_prev: f64,
}

/// A DDIM schedule for a number of inference steps.
#[derive(Clone, Debug, PartialEq)]
pub struct DdimSchedule {
    config: DdimConfig,
    steps: Vec<StepCoefficients>,
}

impl DdimSchedule {
    /// The schedule of `num_inference_steps` (1..=T) steps.
    pub fn new(config: &DdimConfig, num_inference_steps: usize) -> Result<Self, SchedulerError> {
        config.validate()?;
        let t = config.num_train_timesteps;
        if num_inference_steps == 0 || num_inference_steps > t {
            return Err(err("num_inference_steps", format!("must be in 1..={t}, got {num_inference_steps}")));
        }
        let ac = config.alphas_cumprod();
        let ratio = t / num_inference_steps;
        let final_ac = if config.set_alpha_to_one { 1.0 } else { ac[0] };
        let mut steps = Vec::with_capacity(num_inference_steps);
        for j in 0..num_inference_steps {
            let ts = (num_inference_steps - 1 - j) * ratio + config.steps_offset;
            if ts >= t {
                return Err(err("steps_offset", format!("timestep {ts} is past num_train_timesteps {t}")));
            }
            let a = ac[ts];
            let a_prev = if ts >= ratio { ac[ts - ratio] } else { final_ac };
            steps.push(StepCoefficients {
                timestep: ts as i64,
                sqrt_alpha: a.sqrt(),
                sqrt_one_minus_alpha: (1.0 - a).sqrt(),
                sqrt_alpha_prev: a_prev.sqrt(),
                sqrt_one_minus_alpha_prev: (1.0 - a_prev).sqrt(),
            });
        }
        Ok(Self { config: config.clone(), steps })
    }

    /// The configuration.
    pub fn config(&self) -> &DdimConfig {
        &self.config
    }

    /// The steps in the order they run (timesteps descending).
    pub fn steps(&self) -> &[StepCoefficients] {
        &self.steps
    }

    /// Step `j` in place: `x` ← x_prev from `x` = x_t and the predicted noise `eps`, elementwise
    /// (any batch layout; `x` and `eps` of equal length).
    pub fn step(&self, j: usize, eps: &[f32], x: &mut [f32]) {
        let Some(c) = self.steps.get(j) else { return };
        let (sa, s1a, sap, s1ap) = (
            c.sqrt_alpha as f32,
            c.sqrt_one_minus_alpha as f32,
            c.sqrt_alpha_prev as f32,
            c.sqrt_one_minus_alpha_prev as f32,
        );
        let inv_sa = 1.0 / sa;
        let r = self.config.clip_sample_range as f32;
        let clip = self.config.clip_sample;
        for (x, &e) in x.iter_mut().zip(eps) {
            let mut x0 = (*x - s1a * e) * inv_sa;
            if clip {
                x0 = x0.clamp(-r, r);
            }
            *x = sap * x0 + s1ap * e;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timesteps_are_leading_spaced() {
        let s = DdimSchedule::new(&DdimConfig::default(), 16).unwrap();
        let ts: Vec<i64> = s.steps().iter().map(|c| c.timestep).collect();
        assert_eq!(ts.first(), Some(&90));
        assert_eq!(ts.last(), Some(&0));
        assert!(ts.windows(2).all(|w| w[0] - w[1] == 6));
        assert_eq!(s.steps()[15].sqrt_alpha_prev, 1.0);
    }

    #[test]
    fn bad_parameters_are_named() {
        let bad = DdimConfig { num_train_timesteps: 1, ..Default::default() };
        assert_eq!(bad.validate().unwrap_err().field, "num_train_timesteps");
        let bad = DdimConfig { beta_schedule: BetaSchedule::Linear, beta_end: 0.0, ..Default::default() };
        assert_eq!(bad.validate().unwrap_err().field, "beta_end");
        assert_eq!(DdimSchedule::new(&DdimConfig::default(), 101).unwrap_err().field, "num_inference_steps");
        assert_eq!(DdimSchedule::new(&DdimConfig::default(), 0).unwrap_err().field, "num_inference_steps");
    }
}
