//! One Analyze step of Alg. 1 on the SQUARE-BROAD reset space (MimicGen Square_D1 ranges):
//! round-0 demos at scrambled-Sobol states, a synthetic evaluation block in which the policy
//! fails in one corner of the space, and the plan SELECTINITIALSTATES makes for the next round.
//!
//! `cargo run -p mulligan-core --example plan_round`

use std::f64::consts::TAU;

use mulligan_core::select::{Outcome, SelectConfig, select_initial_states};
use mulligan_core::sobol::{Purpose, derive_seed, sobol};
use mulligan_core::space::{Dimension, ResetSpace};
use mulligan_core::stats::wilson;

fn main() -> Result<(), mulligan_core::Error> {
    // Offsets from the table centre, robosuite world frame (see shared/reference/square-task.md).
    let space = ResetSpace::new(vec![
        Dimension::linear("nut_x", "m", -0.115, 0.115),
        Dimension::linear("nut_y", "m", -0.255, 0.255),
        Dimension::periodic("nut_yaw", "rad", 0.0, TAU),
        Dimension::linear("peg_x", "m", -0.1, 0.3),
        Dimension::linear("peg_y", "m", -0.2, 0.2),
    ])?;
    let campaign_seed = 2026;
    let (m, k) = (100, 50);
    let demos = sobol(&space, derive_seed(campaign_seed, Purpose::BaseDemos, 0)?, 0, m)?;
    let block = sobol(&space, derive_seed(campaign_seed, Purpose::Evaluation, 1)?, 0, k)?;
    // A stand-in policy: misses the grasp when the nut is far left and turned, fails the
    // insertion when the peg is far from the nut.
    let evaluation: Vec<Outcome> = block
        .into_iter()
        .map(|s| {
            let grasp_fails = s[1] < -0.12 && s[2] > 3.0;
            let insert_fails = (s[3] - s[0]).hypot(s[4] - s[1]) > 0.42;
            let failed_stage = if grasp_fails {
                Some(0)
            } else if insert_fails {
                Some(1)
            } else {
                None
            };
            Outcome { state: s, success: failed_stage.is_none(), failed_stage }
        })
        .collect();
    let successes = evaluation.iter().filter(|o| o.success).count() as u64;
    let ci = wilson(successes, k as u64, 1.0)?;
    println!("round 1 evaluation: {successes}/{k} succeeded (Wilson z=1: {:.2}–{:.2})", ci.low, ci.high);

    let config = SelectConfig {
        budget: m,
        promotion_cap: 25,
        candidates: 1 << 16,
        seed: derive_seed(campaign_seed, Purpose::Candidates, 1)?,
        ..Default::default()
    };
    let plan = select_initial_states(&space, &demos, &evaluation, &evaluation, &config)?;
    println!("plan for round 2 ({} episodes):", plan.len());
    println!(
        "{:>3}  {:<16} {:>5}  {}",
        "#",
        "reason",
        "from",
        space.dimensions().iter().map(|d| format!("{:>9}", d.name)).collect::<String>()
    );
    for (i, p) in plan.iter().enumerate() {
        let from = p
            .evaluation_index
            .map(|e| format!("e{e}"))
            .or(p.candidate_index.map(|c| format!("c{c}")))
            .unwrap_or_default();
        let values: String = p.state.iter().map(|v| format!("{v:>9.3}")).collect();
        println!("{i:>3}  {:<16} {from:>6} {values}", p.reason.as_str());
    }
    Ok(())
}
