//! The hardness estimate behind the optional bias of the coverage fill.
//!
//! `h(x)` is the failure rate of past outcomes near `x`, smoothed with a compact quartic kernel
//! `K(x, s) = (1 − ‖x − s‖² / b²)²` for `‖x − s‖ < b` (normalized distance, bandwidth `b`) and
//! one pseudo-outcome at the overall failure rate `f̄`:
//!
//! `h(x) = (Σ_i K(x, s_i) f_i + f̄) / (Σ_i K(x, s_i) + 1)`, with `f_i = 1` for a failure.
//!
//! Far from every outcome `h = f̄`; at a cluster of failures it approaches 1. A candidate's fill
//! score is `distance × (1 + bias · h(x))`, so with `bias = 0`, or no failure in the history, the
//! fill is the plain farthest-point selection.

use alloc::format;
use alloc::vec::Vec;

use super::Outcome;
use crate::error::{Error, Result};
use crate::space::{ResetSpace, unit_sq_distance};

/// The smoothed failure map of a history and the bias applied to it.
#[derive(Clone, Debug)]
pub struct Weights {
    bias: f64,
    bandwidth_sq: f64,
    periodic: Vec<bool>,
    /// Point-major unit coordinates of the history's initial states.
    points: Vec<f64>,
    failed: Vec<bool>,
    prior: f64,
}

impl Weights {
    /// Validates the history and prepares the estimate.
    pub fn new(space: &ResetSpace, history: &[Outcome], bias: f64, bandwidth: f64) -> Result<Self> {
        if !(bias.is_finite() && bias >= 0.0) {
            return Err(Error::input("hardness_bias", format!("must be finite and ≥ 0, got {bias}")));
        }
        if !(bandwidth.is_finite() && bandwidth > 0.0) {
            return Err(Error::input("hardness_bandwidth", format!("must be finite and > 0, got {bandwidth}")));
        }
        let mut points = Vec::with_capacity(history.len() * space.len());
        for (i, o) in history.iter().enumerate() {
            space.to_unit_into(&o.state, &format!("history[{i}].state"), &mut points)?;
        }
        let failed: Vec<bool> = history.iter().map(|o| !o.success).collect();
        let failures = failed.iter().filter(|&&f| f).count();
        let prior = if history.is_empty() { 0.0 } else { failures as f64 / history.len() as f64 };
        Ok(Self {
            bias,
            bandwidth_sq: bandwidth * bandwidth,
            periodic: space.periodic_mask().into(),
            points,
            failed,
            prior,
        })
    }

    /// True when every candidate has the same weight (no bias, or no failure to bias toward).
    pub fn is_uniform(&self) -> bool {
        self.bias == 0.0 || !self.failed.iter().any(|&f| f)
    }

    /// The kernel bandwidth, squared, in normalized units.
    pub(crate) fn bandwidth_sq(&self) -> f64 {
        self.bandwidth_sq
    }

    /// History initial states in the unit cube, point-major.
    pub(crate) fn points(&self) -> &[f64] {
        &self.points
    }

    /// `h(x)` at a point of the unit cube.
    pub fn hardness(&self, unit: &[f64]) -> f64 {
        let d = self.periodic.len();
        self.hardness_over(
            unit,
            (0..self.failed.len() as u32).filter(|&i| {
                let p = &self.points[i as usize * d..(i as usize + 1) * d];
                unit_sq_distance(&self.periodic, unit, p) < self.bandwidth_sq
            }),
        )
    }

    /// `h(x)` summing over the history points `near` (ascending indices; must include every point
    /// within the bandwidth — the kernel is zero beyond it, so the sum is the same as over all).
    pub(crate) fn hardness_over(&self, unit: &[f64], near: impl Iterator<Item = u32>) -> f64 {
        let d = self.periodic.len();
        let (mut num, mut den) = (self.prior, 1.0);
        for i in near {
            let p = &self.points[i as usize * d..(i as usize + 1) * d];
            let q = unit_sq_distance(&self.periodic, unit, p);
            if q < self.bandwidth_sq {
                let t = 1.0 - q / self.bandwidth_sq;
                let k = t * t;
                den += k;
                if self.failed[i as usize] {
                    num += k;
                }
            }
        }
        num / den
    }

    /// The factor that multiplies a squared distance: `(1 + bias · h)²`.
    pub(crate) fn score_factor(&self, h: f64) -> f64 {
        let w = 1.0 + self.bias * h;
        w * w
    }
}
