//! Whether the Panda can put its hand where a scene's task needs it: at the handle, fingers
//! down and across it, and above the peg carrying the nut with its handle towards the base (the
//! most reachable way to hold it there). Each pose is driven to through `OSC_POSE` in the
//! scene itself (its table, nut and peg in place), first above it at the start's height, then
//! onto it; a pose the hand ends more than [`REACH_TOLERANCE`] from is out of reach. The
//! expert's sweep names the states it fails for this reason apart from its own failures.

use core::f64::consts::PI;

use mulligan_robot::{Action, RobotError};

use crate::scene::{Arm, SceneSpec};
use crate::sim::Sim;

/// How close the grip site must get to a pose (m).
pub const REACH_TOLERANCE: f64 = 0.005;
/// Control steps allowed for each leg (above the pose, then onto it).
pub const LEG_STEPS: usize = 120;
/// The nut's centre above the peg's top while carried (m): the expert's smallest carry margin.
const CARRY_ABOVE_PEG: f64 = 0.02;

/// How far from each pose the hand ended (m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reach {
    /// From the grasp pose on the handle.
    pub grasp: f64,
    /// From the pose that holds the nut over the peg.
    pub insert: f64,
}

impl Reach {
    /// Both poses within [`REACH_TOLERANCE`].
    pub fn reachable(&self) -> bool {
        self.grasp <= REACH_TOLERANCE && self.insert <= REACH_TOLERANCE
    }
}

/// Drives the hand to `target` with the fingers down at `yaw`: to above it at the start's
/// height, then onto it. Returns the final distance.
fn drive(sim: &mut Sim, target: [f64; 3], yaw: f64) -> Result<f64, RobotError> {
    let high = sim.ee_pos()[2].max(target[2]);
    for leg in [[target[0], target[1], high], target] {
        for _ in 0..LEG_STEPS {
            let ee = sim.ee_pos();
            let [rx, ry] = crate::expert::level(sim.ee_down());
            let yaw_err = crate::expert::wrap(yaw - sim.ee_yaw(), PI);
            let d = [0, 1, 2].map(|i| (1.5 * (leg[i] - ee[i])).clamp(-0.05, 0.05));
            let r = [rx, ry, (1.5 * yaw_err).clamp(-0.5, 0.5)].map(|v: f64| v.clamp(-0.5, 0.5));
            sim.apply(&Action { delta_pos: d, delta_rot: r, gripper: -1.0 })?;
        }
    }
    let ee = sim.ee_pos();
    Ok((0..3).map(|i| (ee[i] - target[i]).powi(2)).sum::<f64>().sqrt())
}

/// How far the Panda's hand gets from the grasp pose and from the pose over the peg of `spec`'s
/// scene (the floating hand's scene is built with the Panda for this).
pub fn reach(spec: &SceneSpec) -> Result<Reach, RobotError> {
    let spec = spec.clone().with_arm(Arm::Panda);
    let shape = spec.nut_shape;
    let along = shape.handle_start + crate::sim::GRASP_ALONG * (shape.handle_end - shape.handle_start);
    let (c, s) = (spec.nut.yaw.cos(), spec.nut.yaw.sin());
    let grasp_z = (shape.thickness / 2.0).max(crate::scene::PAD_BELOW_SITE + 0.003);
    let mut sim = Sim::new(&spec)?;
    let grasp = drive(&mut sim, [spec.nut.x + c * along, spec.nut.y + s * along, grasp_z], spec.nut.yaw)?;
    // Over the peg with the handle pointing at the base, the hand at the handle.
    let (bx, by) = (crate::panda::BASE[0] - spec.peg.x, crate::panda::BASE[1] - spec.peg.y);
    let n = bx.hypot(by).max(1e-9);
    let carry = spec.peg_shape.height + shape.thickness / 2.0 + CARRY_ABOVE_PEG;
    let hand = [spec.peg.x + along * bx / n, spec.peg.y + along * by / n, carry];
    sim.reset();
    let insert = drive(&mut sim, hand, by.atan2(bx))?;
    Ok(Reach { grasp, insert })
}
