//! The simulated operator's judgement: HG-DAgger gating (when to take over from the policy, when
//! to hand back) and the counterfactual rule of Sec. 3.1. Its hands are the [`crate::expert`].
//!
//! - **Take over** (collection episodes, policy in control) when the policy went off track: no
//!   stage progress within [`GateConfig::stall_steps`] control steps, the nut dropped (the grasp
//!   stage lost), or a large deviation from the safe region (end effector outside
//!   [`GateConfig::safe_box`], or the nut pushed more than [`GateConfig::push_limit`] from where
//!   it was placed before it was ever grasped).
//! - **Hand back** once on track: a stage beyond the one held at the takeover is reached and
//!   held (or, for a deviation while holding the nut, the end effector is back in the safe region
//!   with the nut held), after at least [`GateConfig::min_operator_steps`].
//! - **Counterfactual** after a big mistake — failure at the earliest stage (a takeover before
//!   stage 0 was ever reached) or a drop: the operator keeps control and completes the task (the
//!   correction), then asks for a counterfactual demonstration from the same initial state. A
//!   small mistake (stalled or off course while holding the nut) gets a correction only.

use mulligan_robot::FrameSource;

use crate::sim::WorldState;

/// The operator's thresholds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GateConfig {
    /// Control steps without stage progress before the operator takes over (120 = 6 s at 20 Hz).
    pub stall_steps: u64,
    /// The end effector's safe region: `[x_lo, x_hi, y_lo, y_hi, z_hi]` in the table frame (m).
    pub safe_box: [f64; 5],
    /// How far the nut may be pushed from its placed position before it was grasped (m).
    pub push_limit: f64,
    /// Fewest operator steps in an intervention.
    pub min_operator_steps: u64,
}

impl Default for GateConfig {
    fn default() -> Self {
        GateConfig {
            stall_steps: 120,
            safe_box: [-0.35, 0.38, -0.38, 0.38, 0.32],
            push_limit: 0.04,
            min_operator_steps: 6,
        }
    }
}

/// Why the operator took over.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Takeover {
    /// No stage progress in time.
    Stalled,
    /// The nut was dropped.
    Dropped,
    /// The end effector or the nut left the safe region.
    Deviated,
}

/// What the gate decided before a step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Decision {
    /// Nothing changes.
    Keep,
    /// The operator takes over now.
    TakeOver(Takeover),
    /// The operator hands back to the policy now.
    HandBack,
}

/// The gate's state through one collection episode.
#[derive(Clone, Debug)]
pub struct Gate {
    config: GateConfig,
    controller: FrameSource,
    /// Steps since the last stage progress (or since the policy got control back).
    since_progress: u64,
    best_progress: u32,
    takeover_progress: u32,
    takeover: Option<Takeover>,
    operator_steps: u64,
    ever_grasped: bool,
    counterfactual: bool,
    nut_start: [f64; 2],
}

impl Gate {
    /// A gate for an episode whose nut starts at `nut_start`; the policy starts in control.
    pub fn new(config: GateConfig, nut_start: [f64; 2]) -> Self {
        Gate {
            config,
            controller: FrameSource::Policy,
            since_progress: 0,
            best_progress: 0,
            takeover_progress: 0,
            takeover: None,
            operator_steps: 0,
            ever_grasped: false,
            counterfactual: false,
            nut_start,
        }
    }

    /// Who is in control.
    pub fn controller(&self) -> FrameSource {
        self.controller
    }

    /// Whether a counterfactual demonstration is due after this episode.
    pub fn counterfactual_due(&self) -> bool {
        self.counterfactual
    }

    /// Why the current (or last) intervention began.
    pub fn takeover(&self) -> Option<Takeover> {
        self.takeover
    }

    /// Decides before a step, from the state, the stages held (`progress`: leading stages held)
    /// and whether the last step lost the grasp.
    pub fn decide(&mut self, w: &WorldState, progress: u32, dropped: bool) -> Decision {
        self.ever_grasped |= progress > 0;
        if progress > self.best_progress {
            self.best_progress = progress;
            self.since_progress = 0;
        }
        match self.controller {
            FrameSource::Policy => {
                self.since_progress += 1;
                let [x0, x1, y0, y1, z1] = self.config.safe_box;
                let [x, y, z] = w.ee_pos;
                let pushed = !self.ever_grasped
                    && (w.nut_pos[0] - self.nut_start[0]).hypot(w.nut_pos[1] - self.nut_start[1])
                        > self.config.push_limit;
                let reason = if dropped {
                    Some(Takeover::Dropped)
                } else if !(x0..=x1).contains(&x) || !(y0..=y1).contains(&y) || z > z1 || pushed {
                    Some(Takeover::Deviated)
                } else if self.since_progress > self.config.stall_steps {
                    Some(Takeover::Stalled)
                } else {
                    None
                };
                let Some(reason) = reason else { return Decision::Keep };
                self.controller = FrameSource::Human;
                self.takeover = Some(reason);
                self.takeover_progress = progress;
                self.operator_steps = 0;
                // Sec. 3.1: failure at the earliest stage, or a drop, is a big mistake.
                if reason == Takeover::Dropped || !self.ever_grasped {
                    self.counterfactual = true;
                }
                Decision::TakeOver(reason)
            }
            FrameSource::Human => {
                self.operator_steps += 1;
                if self.counterfactual || self.operator_steps < self.config.min_operator_steps {
                    return Decision::Keep;
                }
                let [x0, x1, y0, y1, z1] = self.config.safe_box;
                let [x, y, z] = w.ee_pos;
                let inside =
                    (x0 + 0.03..=x1 - 0.03).contains(&x) && (y0 + 0.03..=y1 - 0.03).contains(&y) && z < z1 - 0.03;
                let on_track = match self.takeover {
                    Some(Takeover::Deviated) => inside && progress >= self.takeover_progress,
                    _ => progress > self.takeover_progress && inside,
                };
                if on_track {
                    self.controller = FrameSource::Policy;
                    self.since_progress = 0;
                    Decision::HandBack
                } else {
                    Decision::Keep
                }
            }
        }
    }
}
