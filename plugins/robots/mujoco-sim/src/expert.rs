//! The scripted expert: the simulated operator's hands. A reactive controller that reads the
//! world state each step (so it completes the task from any reachable state: nut on the table,
//! in the gripper, dropped, half on the peg) and returns one action. A seeded [`Style`] varies
//! the grasp point, heights, gains and speed between episodes, so demonstrations differ.
//!
//! Its plan, re-derived every step from the state:
//! 1. not holding the nut: open, rise to a hover height if low and far, fly over the grasp point
//!    on the handle with the fingers across the handle, descend, close;
//! 2. holding it (both pads on the nut): lift to a carry height above the peg's top, bring the
//!    nut's centre over the peg with the hole aligned (square: yaw to a multiple of π/2), descend
//!    until the nut is around the peg, open;
//! 3. nut around the peg and released: wait with the gripper open, then back off upwards.

use core::f64::consts::PI;

use mulligan_core::rng::SplitMix64;
use mulligan_robot::Action;

use crate::scene::{Arm, PAD_BELOW_SITE};
use crate::sim::WorldState;

/// What varies between the expert's episodes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Style {
    /// Grasp point along the handle, as a fraction from its start (0) to its end (1).
    pub grasp_along: f64,
    /// Height of the grip site while flying to the grasp point (m).
    pub hover_z: f64,
    /// Nut centre height while carrying, above the peg's top (m).
    pub carry_margin: f64,
    /// Proportional gain: fraction of the remaining error corrected per step.
    pub gain: f64,
    /// Largest translation per step (m).
    pub vmax: f64,
    /// Nut centre height at which to let go, above the table (m).
    pub release_z: f64,
}

impl Style {
    /// The robosuite-like middle of the ranges.
    pub const NOMINAL: Style =
        Style { grasp_along: 0.35, hover_z: 0.07, carry_margin: 0.03, gain: 0.6, vmax: 0.015, release_z: 0.095 };

    /// A style drawn from `seed`.
    pub fn sample(seed: u64) -> Self {
        let mut r = SplitMix64::new(seed);
        let mut u = |lo: f64, hi: f64| lo + (hi - lo) * r.next_f64();
        Style {
            grasp_along: u(0.25, 0.55),
            hover_z: u(0.05, 0.10),
            carry_margin: u(0.02, 0.05),
            gain: u(0.45, 0.75),
            vmax: u(0.011, 0.018),
            release_z: u(0.085, 0.105),
        }
    }
}

/// How much larger the expert's steps are on the Panda: `OSC_POSE` sets its goal from the
/// achieved pose, so the hand covers about a quarter of each commanded delta per step (the
/// floating hand's mocap target covers all of it).
pub const PANDA_GAIN: f64 = 3.0;
/// How strongly the expert keeps the Panda's fingers pointing down (fraction of the tilt
/// corrected per step; the floating hand's weld keeps it level by itself).
pub const PANDA_LEVEL: f64 = 0.8;

/// The scripted expert.
#[derive(Clone, Debug)]
pub struct Expert {
    /// This episode's style.
    pub style: Style,
    /// The arm it drives.
    pub arm: Arm,
    /// Extra offset of the grasp point along the handle (m); 0 for the expert. Fixtures use it
    /// to miss the handle.
    pub grasp_shift: f64,
    /// Offset of where the expert aims the nut's centre from the peg's axis (m); 0 for the
    /// expert. Fixtures use it to show that small pose errors fail the insertion.
    pub peg_shift: [f64; 2],
    closing: u32,
}

/// Wraps an angle into (−period/2, period/2]; a period of 0 means no wrapping is wanted and
/// returns 0.
pub(crate) fn wrap(a: f64, period: f64) -> f64 {
    if period <= 0.0 {
        return 0.0;
    }
    let w = a - period * (a / period).round();
    if w <= -period / 2.0 { w + period } else { w }
}

impl Expert {
    /// An expert with a style.
    pub fn new(style: Style) -> Self {
        Expert { style, arm: Arm::Floating, grasp_shift: 0.0, peg_shift: [0.0, 0.0], closing: 0 }
    }

    /// The same expert driving `arm`.
    pub fn with_arm(mut self, arm: Arm) -> Self {
        self.arm = arm;
        self
    }

    /// The action for the state `w`: the plan's step, and on the Panda scaled by [`PANDA_GAIN`]
    /// with the tilt of the fingers corrected ([`PANDA_LEVEL`]).
    pub fn act(&mut self, w: &WorldState) -> Action {
        let mut a = self.plan(w);
        if self.arm == Arm::Panda {
            a.delta_pos = a.delta_pos.map(|v| v * PANDA_GAIN);
            let [dx, dy, _] = w.ee_down;
            // down × (0, 0, −1): the axis that turns the fingers towards straight down.
            a.delta_rot =
                [a.delta_rot[0] - PANDA_LEVEL * dy, a.delta_rot[1] + PANDA_LEVEL * dx, a.delta_rot[2] * PANDA_GAIN];
            // Within what robosuite's OSC_POSE maps a full action to.
            a.delta_pos = a.delta_pos.map(|v| v.clamp(-crate::panda::MAX_DELTA_POS, crate::panda::MAX_DELTA_POS));
            a.delta_rot = a.delta_rot.map(|v| v.clamp(-crate::panda::MAX_DELTA_ROT, crate::panda::MAX_DELTA_ROT));
        }
        a
    }

    fn toward(&self, from: [f64; 3], to: [f64; 3]) -> [f64; 3] {
        let d = [0, 1, 2].map(|i| self.style.gain * (to[i] - from[i]));
        let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        if n > self.style.vmax { d.map(|v| v * self.style.vmax / n) } else { d }
    }

    /// How far to turn the held nut so its hole lines up with the peg (rad): to the nearest
    /// aligned yaw, except that on the Panda the handle must not end up pointing away from the
    /// robot (the hand would have to reach past the peg, beyond the arm's reach at SQUARE's
    /// peg), so it turns to the nearest aligned yaw with the handle sideways or towards the base.
    fn carry_yaw_error(&self, w: &WorldState) -> f64 {
        let period = w.nut.yaw_period;
        let near = wrap(-w.nut_yaw, period);
        if self.arm != Arm::Panda || period <= 0.0 {
            return near;
        }
        (-2..=2)
            .map(|k| near + f64::from(k) * period)
            .filter(|e| (w.nut_yaw + e).cos() < 0.5)
            .min_by(|a, b| a.abs().total_cmp(&b.abs()))
            .unwrap_or(near)
    }

    /// The plan's action for the state `w`, in the floating hand's terms.
    fn plan(&mut self, w: &WorldState) -> Action {
        let shape = w.nut;
        let ee = w.ee_pos;
        let nut = w.nut_pos;
        let peg_top = w.peg_height;
        let rest_z = shape.thickness / 2.0;
        let yaw_step = |e: f64| (0.7 * e).clamp(-0.15, 0.15);
        // 3. Around the peg and released: open and back off.
        if w.on_peg() && (!w.pinched || w.gripper < 0.0) {
            self.closing = 0;
            let up = if nut[2] < rest_z + 0.01 { 0.01 } else { 0.0 };
            return Action { delta_pos: [0.0, 0.0, up], delta_rot: [0.0; 3], gripper: -1.0 };
        }
        // 2. Holding the nut.
        if w.pinched && w.gripper > 0.0 {
            self.closing = 0;
            let carry = peg_top + rest_z + self.style.carry_margin;
            let dx = w.peg_xy[0] + self.peg_shift[0] - nut[0];
            let dy = w.peg_xy[1] + self.peg_shift[1] - nut[1];
            let dxy = dx.hypot(dy);
            let yaw_err = self.carry_yaw_error(w);
            let mut gripper = 1.0;
            let descending = dxy < 0.003 && yaw_err.abs() < 0.03;
            let around = nut[2] < peg_top + 0.005 && dxy < 0.006;
            let target_nut_z = if descending || around {
                // Aligned (or already around the peg): go down; let go once low enough.
                if nut[2] < self.style.release_z + 0.004 && dxy < 0.006 {
                    gripper = -1.0;
                }
                self.style.release_z - 0.01
            } else {
                carry
            };
            let low_and_far = nut[2] < carry - 0.015 && dxy > 0.01;
            let goal = if low_and_far {
                [ee[0], ee[1], ee[2] + (target_nut_z - nut[2])]
            } else {
                [ee[0] + dx, ee[1] + dy, ee[2] + (target_nut_z - nut[2])]
            };
            let d = self.toward(ee, goal);
            return Action { delta_pos: d, delta_rot: [0.0, 0.0, yaw_step(yaw_err)], gripper };
        }
        // 1. Go for the handle.
        let along = shape.handle_start + self.style.grasp_along * (shape.handle_end - shape.handle_start);
        let r = along + self.grasp_shift;
        let (c, s) = (w.nut_yaw.cos(), w.nut_yaw.sin());
        let g = [nut[0] + c * r, nut[1] + s * r];
        // The handle's mid-height, but the pads' tips no lower than 3 mm above the table.
        let grasp_z = nut[2].max(PAD_BELOW_SITE + 0.003);
        let yaw_err = wrap(w.nut_yaw - w.ee_yaw, PI);
        let exy = (ee[0] - g[0]).hypot(ee[1] - g[1]);
        if self.closing > 0 {
            // Closing on the handle: wait for the pads, then lift (phase 2 takes over once pinched).
            self.closing += 1;
            if self.closing <= 12 && exy <= 0.01 {
                return Action { delta_pos: [0.0; 3], delta_rot: [0.0; 3], gripper: 1.0 };
            }
            // Missed: open and retry.
            self.closing = 0;
            return Action { delta_pos: [0.0, 0.0, 0.01], delta_rot: [0.0; 3], gripper: -1.0 };
        }
        if w.width < 2.0 * crate::scene::FINGER_TRAVEL - 0.01 && ee[2] < self.style.hover_z {
            // Fingers still opening after a miss: rise while they open.
            let d = self.toward(ee, [ee[0], ee[1], self.style.hover_z]);
            return Action { delta_pos: d, delta_rot: [0.0, 0.0, yaw_step(yaw_err)], gripper: -1.0 };
        }
        let hover = self.style.hover_z.max(nut[2] + 0.04);
        let goal = if exy > 0.004 || yaw_err.abs() > 0.04 {
            if ee[2] < hover - 0.02 && exy > 0.015 { [ee[0], ee[1], hover] } else { [g[0], g[1], hover] }
        } else {
            [g[0], g[1], grasp_z]
        };
        if exy <= 0.004 && yaw_err.abs() <= 0.04 && ee[2] < grasp_z + 0.004 {
            self.closing = 1;
            return Action { delta_pos: [0.0; 3], delta_rot: [0.0; 3], gripper: 1.0 };
        }
        let d = self.toward(ee, goal);
        Action { delta_pos: d, delta_rot: [0.0, 0.0, yaw_step(yaw_err)], gripper: -1.0 }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap_folds_into_the_half_period() {
        assert!((wrap(PI / 2.0 + 0.1, PI / 2.0) - 0.1).abs() < 1e-12);
        assert!((wrap(-0.1, PI) + 0.1).abs() < 1e-12);
        assert!((wrap(3.0, PI) - (3.0 - PI)).abs() < 1e-12);
        assert_eq!(wrap(1.0, 0.0), 0.0);
    }

    #[test]
    fn styles_are_seeded() {
        assert_eq!(Style::sample(5), Style::sample(5));
        assert_ne!(Style::sample(5), Style::sample(6));
    }
}
