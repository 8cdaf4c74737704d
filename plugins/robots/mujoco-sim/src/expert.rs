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
//!
//! On the Panda a nut tilted more than [`PANDA_MAX_TILT`] (a policy's fumble leaves it askew on
//! the peg's top, or in the hand) is grasped where its tilted handle is, put down on the table
//! away from the peg ([`PANDA_SET_DOWN_AWAY`]), and grasped again flat; one standing on its side
//! ([`PANDA_ON_SIDE`]) is pushed over first. Upside down is not askew.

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
/// How much larger the expert's turns are on the Panda (less than its steps: a fast turn
/// saturates the wrist's 12 N·m motors, and the hand then drifts off its position).
pub const PANDA_YAW_GAIN: f64 = 1.5;
/// How strongly the expert keeps the Panda's fingers pointing down (fraction of the tilt
/// corrected per step; the floating hand's weld keeps it level by itself).
pub const PANDA_LEVEL: f64 = 0.8;

/// The largest turn of the hand the expert plans (rad): short of a half turn.
pub const PANDA_MAX_TURN: f64 = 2.8;
/// The range the expert keeps the Panda's last wrist joint in (rad; the joint's is ±2.8973).
pub const PANDA_WRIST_LIMIT: f64 = 2.7;
/// How far from the base (horizontally, m) the expert plans the Panda's hand over the peg at
/// most before it pays for it (the hand reaches about 0.78 m with the fingers down at the
/// carry height).
pub const PANDA_REACH: f64 = 0.74;

/// How far above the peg's top the expert flies the Panda's hand to the handle (m).
pub const PANDA_PEG_CLEARANCE: f64 = 0.05;

/// How far the nut may tilt in the Panda's hand before the expert puts it down to grasp it again
/// (rad): held askew it cannot go over the peg (a policy's fumble leaves it so, or the hand
/// picks it up askew off the peg's top).
pub const PANDA_MAX_TILT: f64 = 0.25;
/// How far from the peg's axis the expert puts an askew nut down (m).
pub const PANDA_SET_DOWN_AWAY: f64 = 0.18;
/// How far from flat a nut lying on the table counts as standing on its side (rad): it cannot be
/// grasped flat, so the expert pushes it over first.
pub const PANDA_ON_SIDE: f64 = 1.2;

/// The rotation (about the world's `x` and `y`, rad) that turns the Panda's fingers, pointing
/// along `down`, [`PANDA_LEVEL`] of the way towards straight down: `down × (0, 0, −1)` scaled.
pub fn level(down: [f64; 3]) -> [f64; 2] {
    let [dx, dy, _] = down;
    [-PANDA_LEVEL * dy, PANDA_LEVEL * dx]
}

/// The nut is tilted more than [`PANDA_MAX_TILT`] from flat, either way up (upside down is not
/// askew: the nut is the same both ways up and fits the peg either way).
fn tilted(w: &WorldState) -> bool {
    w.nut_up[2].abs() < PANDA_MAX_TILT.cos()
}

/// The nut lies on the table standing on its side (tilted more than [`PANDA_ON_SIDE`], not on
/// the peg).
fn on_side(w: &WorldState) -> bool {
    w.nut_up[2].abs() < PANDA_ON_SIDE.cos() && !w.on_peg() && w.nut_pos[2] < w.nut.handle_start + 0.01
}

/// The unit vector from `p` towards the Panda's base, seen from above.
fn toward_base(p: [f64; 2]) -> [f64; 2] {
    let d = [crate::panda::BASE[0] - p[0], crate::panda::BASE[1] - p[1]];
    let n = d[0].hypot(d[1]);
    [d[0] / n, d[1] / n]
}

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
    /// Descending onto the handle (the Panda's hysteresis).
    descending: bool,
    /// The Panda's planned hand yaw at the grasp and nut yaw for the carry.
    plan_yaws: Option<(f64, f64)>,
    /// Steps spent putting an askew nut down (the Panda; 0 when not).
    setting_down: u32,
    /// Pushing a nut that stands on its side over (the Panda).
    toppling: bool,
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
        Expert {
            style,
            arm: Arm::Floating,
            grasp_shift: 0.0,
            peg_shift: [0.0, 0.0],
            closing: 0,
            descending: false,
            plan_yaws: None,
            setting_down: 0,
            toppling: false,
        }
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
            let [rx, ry] = level(w.ee_down);
            a.delta_rot = [a.delta_rot[0] + rx, a.delta_rot[1] + ry, a.delta_rot[2] * PANDA_YAW_GAIN];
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
    /// aligned yaw; on the Panda, to the yaw its grasp was planned for ([`Expert::panda_plan`]).
    fn carry_yaw_error(&mut self, w: &WorldState) -> f64 {
        let near = wrap(-w.nut_yaw, w.nut.yaw_period);
        match self.plan_yaws {
            Some((_, carry)) if self.arm == Arm::Panda && w.nut.yaw_period > 0.0 => wrap(carry - w.nut_yaw, 2.0 * PI),
            _ => near,
        }
    }

    /// The Panda's grasp, planned before the approach like an operator who thinks ahead: which
    /// side of the handle to grasp from (the hand's yaw, the nut's or the opposite) and which
    /// aligned yaw to carry the nut at, so that the wrist's last joint stays inside its range
    /// through the grasp and the carry, and the hand over the peg stays inside the arm's reach
    /// (preferring the handle towards the base when the peg is far, then the smaller turns).
    /// The wrist is predicted from the hand's yaw and the base joint's bearing to the hand:
    /// `q7 ≈ q7_now + Δbearing − Δyaw` with the fingers down. `None` for a round nut.
    fn panda_plan(&self, w: &WorldState, grasp: [f64; 2]) -> Option<(f64, f64)> {
        let period = w.nut.yaw_period;
        if period <= 0.0 {
            return None;
        }
        let bearing = |p: [f64; 2]| (p[1] - crate::panda::BASE[1]).atan2(p[0] - crate::panda::BASE[0]);
        let radius = |p: [f64; 2]| (p[0] - crate::panda::BASE[0]).hypot(p[1] - crate::panda::BASE[1]);
        let shape = w.nut;
        let along = shape.handle_start + self.style.grasp_along * (shape.handle_end - shape.handle_start);
        let near = wrap(-w.nut_yaw, period);
        let mut best: Option<(f64, (f64, f64))> = None;
        for side in [0.0, PI] {
            let turn = wrap(w.nut_yaw + side - w.ee_yaw, 2.0 * PI);
            // A half turn either way is ambiguous (the hand would turn the shorter way, whichever
            // that is by then): not planned.
            if turn.abs() > PANDA_MAX_TURN {
                continue;
            }
            let q7_grasp = w.wrist + bearing(grasp) - bearing([w.ee_pos[0], w.ee_pos[1]]) - turn;
            for k in -3..=3 {
                let e = wrap(near + f64::from(k) * period, 2.0 * PI);
                if e.abs() > PANDA_MAX_TURN {
                    continue;
                }
                let carry = w.nut_yaw + e;
                let hand = [w.peg_xy[0] + along * carry.cos(), w.peg_xy[1] + along * carry.sin()];
                let q7_insert = q7_grasp + bearing(hand) - bearing(grasp) - e;
                if q7_grasp.abs() > PANDA_WRIST_LIMIT || q7_insert.abs() > PANDA_WRIST_LIMIT {
                    continue;
                }
                let cost = 10.0 * (radius(hand) - PANDA_REACH).max(0.0) + 0.1 * e.abs() + 0.05 * turn.abs();
                if best.is_none_or(|(c, _)| cost < c) {
                    best = Some((cost, (w.nut_yaw + side, carry)));
                }
            }
        }
        best.map(|(_, plan)| plan)
    }

    /// Puts a nut held askew down on the table: carried above the peg's top to
    /// [`PANDA_SET_DOWN_AWAY`] from the peg towards the arm's base (in reach, and far enough
    /// that the hand's 20 cm palm clears the peg when it grasps the nut again), lowered until it
    /// rests, let go; it falls flat and is grasped again.
    fn set_down(&mut self, w: &WorldState) -> Action {
        self.setting_down += 1;
        let (ee, nut) = (w.ee_pos, w.nut_pos);
        let to_base = toward_base(w.peg_xy);
        let spot = [0, 1].map(|i| (w.peg_xy[i] + to_base[i] * PANDA_SET_DOWN_AWAY).clamp(-0.3, 0.3));
        let off = (nut[0] - spot[0]).hypot(nut[1] - spot[1]);
        let hand_low = (w.nut.thickness / 2.0).max(PAD_BELOW_SITE + 0.003);
        if off < 0.01 || self.setting_down > 150 {
            // There (or as near as it gets): lower it; let go just above the table, so that it
            // drops flat rather than being pressed onto its side.
            let c = w.nut_up[2].abs();
            let lowest = nut[2] - w.nut.handle_end * (1.0 - c * c).sqrt() - w.nut.thickness / 2.0 * c;
            let done = lowest < 0.015 || ee[2] < hand_low + 0.006;
            let d = self.toward(ee, [ee[0], ee[1], hand_low]);
            return Action { delta_pos: d, delta_rot: [0.0; 3], gripper: if done { -1.0 } else { 1.0 } };
        }
        // Clear of the peg's top before moving sideways.
        let high = w.peg_height + PANDA_PEG_CLEARANCE + (ee[2] - nut[2]).max(0.0);
        let near_peg = (nut[0] - w.peg_xy[0]).hypot(nut[1] - w.peg_xy[1]) < 0.1;
        let goal = if ee[2] < high - 0.02 && near_peg {
            [ee[0], ee[1], high]
        } else {
            [ee[0] + spot[0] - nut[0], ee[1] + spot[1] - nut[1], high]
        };
        let d = self.toward(ee, goal);
        Action { delta_pos: d, delta_rot: [0.0; 3], gripper: 1.0 }
    }

    /// Pushes a nut standing on its side over, towards the arm's base: the closed fingers go down
    /// beside it, on the side away from the base along its axis, and push through its upper
    /// half; it falls flat (either way up) and is grasped.
    fn topple(&mut self, w: &WorldState) -> Action {
        let (ee, nut) = (w.ee_pos, w.nut_pos);
        let n = w.nut_up[0].hypot(w.nut_up[1]).max(1e-9);
        let mut u = [w.nut_up[0] / n, w.nut_up[1] / n];
        let to_base = toward_base([nut[0], nut[1]]);
        if u[0] * to_base[0] + u[1] * to_base[1] < 0.0 {
            u = [-u[0], -u[1]];
        }
        let half = w.nut.handle_start;
        let start = [nut[0] - u[0] * (half + 0.04), nut[1] - u[1] * (half + 0.04)];
        let push_z = nut[2] + 0.3 * half;
        let hover = nut[2] + half + 0.06;
        let at_start = (ee[0] - start[0]).hypot(ee[1] - start[1]) < 0.01;
        if at_start && ee[2] < push_z + 0.01 {
            self.toppling = true;
        }
        let goal = if self.toppling {
            [nut[0] + u[0] * half, nut[1] + u[1] * half, push_z]
        } else if at_start {
            [start[0], start[1], push_z]
        } else if ee[2] < hover - 0.02 && (ee[0] - start[0]).hypot(ee[1] - start[1]) > 0.02 {
            [ee[0], ee[1], hover]
        } else {
            [start[0], start[1], hover]
        };
        let d = self.toward(ee, goal);
        Action { delta_pos: d, delta_rot: [0.0; 3], gripper: 1.0 }
    }

    /// The plan's action for the state `w`, in the floating hand's terms.
    fn plan(&mut self, w: &WorldState) -> Action {
        let shape = w.nut;
        let ee = w.ee_pos;
        let nut = w.nut_pos;
        let peg_top = w.peg_height;
        let rest_z = shape.thickness / 2.0;
        let yaw_step = |e: f64| (0.7 * e).clamp(-0.15, 0.15);
        // 3. Around the peg and released: open and back off (on the Panda, not while it sits
        // askew on the peg's top: that is grasped again, phase 1).
        let askew = self.arm == Arm::Panda && tilted(w);
        if w.on_peg() && (!w.pinched || w.gripper < 0.0) && !askew {
            self.closing = 0;
            let up = if nut[2] < rest_z + 0.01 { 0.01 } else { 0.0 };
            return Action { delta_pos: [0.0, 0.0, up], delta_rot: [0.0; 3], gripper: -1.0 };
        }
        // 2. Holding the nut (on the Panda, put down first if it is held askew).
        if w.pinched && w.gripper > 0.0 && self.arm == Arm::Panda && (self.setting_down > 0 || askew) {
            self.closing = 0;
            return self.set_down(w);
        }
        self.setting_down = 0;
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
        // 1. Go for the handle (on the Panda, a nut standing on its side is pushed over first).
        if self.arm == Arm::Panda && on_side(w) {
            return self.topple(w);
        }
        self.toppling = false;
        let along = shape.handle_start + self.style.grasp_along * (shape.handle_end - shape.handle_start);
        let r = along + self.grasp_shift;
        let (c, s) = (w.nut_yaw.cos(), w.nut_yaw.sin());
        let mut g = [nut[0] + c * r, nut[1] + s * r];
        // The handle's mid-height, but the pads' tips no lower than 3 mm above the table.
        let mut grasp_z = nut[2].max(PAD_BELOW_SITE + 0.003);
        if askew {
            // Askew (left on the peg's top, say): the grasp point where the tilted handle is.
            let h = w.nut_handle;
            g = [nut[0] + h[0] * r, nut[1] + h[1] * r];
            grasp_z = (nut[2] + h[2] * r).max(PAD_BELOW_SITE + 0.003);
        }
        let exy = (ee[0] - g[0]).hypot(ee[1] - g[1]);
        if self.arm == Arm::Panda && self.closing == 0 && !self.descending {
            // Re-planned while approaching (the nut may have moved), fixed once descending.
            self.plan_yaws = self.panda_plan(w, g);
        }
        let yaw_err = match self.plan_yaws {
            Some((grasp_yaw, _)) if self.arm == Arm::Panda => {
                // The planned side, with the hand's symmetry once the offset is small.
                let e = wrap(grasp_yaw - w.ee_yaw, 2.0 * PI);
                if e.abs() < PI / 2.0 { wrap(w.nut_yaw - w.ee_yaw, PI) } else { e }
            }
            _ => wrap(w.nut_yaw - w.ee_yaw, PI),
        };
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
        // The Panda's forearm trails behind its hand, low: it flies above the peg's top.
        let clear = if self.arm == Arm::Panda { peg_top + PANDA_PEG_CLEARANCE } else { 0.0 };
        let hover = self.style.hover_z.max(nut[2] + 0.04).max(clear);
        // Over the grasp point: descend. The Panda's hand drifts a few millimetres while it moves
        // fast, so once it descends it keeps on within a looser band (or it would go back up
        // and down for ever).
        let (band, yaw_band) = if self.arm == Arm::Panda && self.descending { (0.012, 0.08) } else { (0.004, 0.04) };
        let over = exy <= band && yaw_err.abs() <= yaw_band;
        self.descending = over;
        let goal = if !over {
            if ee[2] < hover - 0.02 && exy > 0.015 { [ee[0], ee[1], hover] } else { [g[0], g[1], hover] }
        } else {
            [g[0], g[1], grasp_z]
        };
        let close = if self.arm == Arm::Panda { 0.008 } else { 0.004 };
        // An askew nut may stop the hand above the handle's middle: close once the pads touch it.
        let blocked = askew && w.pinched;
        if exy <= close && yaw_err.abs() <= yaw_band && (ee[2] < grasp_z + 0.004 || blocked) {
            self.descending = false;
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
