//! The simulated operator's gating and counterfactual rule, driven by scripted policies: a "bad
//! policy" that misses the grasp in one part of SQUARE-NARROW's space gets interventions there
//! and only there (the per-step tags show it), a drop and a deviation are taken over, and a
//! counterfactual demonstration follows a big mistake.

mod common;

use common::{Run, run, states};
use mulligan_mujoco_sim::expert::{Expert, Style};
use mulligan_mujoco_sim::operator::GateConfig;
use mulligan_mujoco_sim::{SimConfig, SimRobot};
use mulligan_robot::{Action, EpisodePurpose, FrameSource, OperatorEvent};
use mulligan_task_square::SquareNarrow;

/// A policy that is the expert with a fixed style, optionally grasping 6 cm further out along the
/// handle than the handle reaches (so it closes on air and retries forever).
fn scripted(miss: bool) -> impl FnMut(&SimRobot) -> Action {
    let mut e = Expert::new(Style::NOMINAL);
    if miss {
        e.grasp_shift = 0.06;
    }
    move |robot| e.act(&robot.world().expect("world"))
}

fn is_start(e: &OperatorEvent) -> bool {
    matches!(e, OperatorEvent::InterventionStart { .. })
}

#[test]
fn bad_policy_gets_interventions_where_it_misses_the_grasp_and_only_there() {
    // The bad region: nut y above the middle of SQUARE-NARROW's 0.11..0.225 m.
    let mid = 0.1675;
    let mut robot = SimRobot::new(SimConfig { seed: 3, ..SimConfig::default() });
    let sample = states(&SquareNarrow, 21, 12);
    let (mut bad, mut good) = (0, 0);
    for (state, placement) in &sample {
        let in_bad_region = state[1] > mid;
        let r = run(&mut robot, placement, EpisodePurpose::Collection, scripted(in_bad_region));
        assert!(r.success(), "the episode ends in success either way (state {state:?})");
        if in_bad_region {
            bad += 1;
            assert_eq!(r.count(is_start), 1, "one intervention (state {state:?})");
            assert!(r.human_steps() > 0);
            // The policy acted until past the stall limit, then the operator to the end.
            let first_human = r.sources().iter().position(|&s| s == FrameSource::Human).expect("a human step");
            assert_eq!(first_human as u64, GateConfig::default().stall_steps + 1);
            assert!(r.sources()[first_human..].iter().all(|&s| s == FrameSource::Human));
            // Failure at the earliest stage: a counterfactual demonstration is requested, and
            // recorded from the same initial state, all by the operator.
            assert!(r.counterfactual_requested());
            let cf = run(&mut robot, placement, EpisodePurpose::Counterfactual, |_| unreachable!());
            assert!(cf.success() && cf.sources().iter().all(|&s| s == FrameSource::Human));
            assert_eq!(cf.qpos.first().map(|q| q.len()), r.qpos.first().map(|q| q.len()));
        } else {
            good += 1;
            assert!(
                r.operator.iter().all(|e| matches!(e, OperatorEvent::Outcome(_))),
                "no intervention: {:?}",
                r.operator
            );
            assert!(r.sources().iter().all(|&s| s == FrameSource::Policy));
        }
    }
    assert!(bad >= 3 && good >= 3, "the sample covers both regions ({bad} bad, {good} good)");
}

/// The expert's policy that opens the gripper once it carries the nut high, away from the peg.
fn dropper() -> impl FnMut(&SimRobot) -> Action {
    let mut e = Expert::new(Style::NOMINAL);
    move |robot| {
        let w = robot.world().expect("world");
        let mut a = e.act(&w);
        let far = (w.nut_pos[0] - w.peg_xy[0]).hypot(w.nut_pos[1] - w.peg_xy[1]) > 0.1;
        if w.pinched && w.nut_pos[2] > 0.12 && far {
            a.gripper = -1.0;
        }
        a
    }
}

#[test]
fn a_drop_is_taken_over_and_asks_for_a_counterfactual() {
    let (_, placement) = states(&SquareNarrow, 4, 1).remove(0);
    let mut robot = SimRobot::new(SimConfig::default());
    let r: Run = run(&mut robot, &placement, EpisodePurpose::Collection, dropper());
    let lost = r.steps.iter().position(|s| s.events.iter().any(|e| e.kind == mulligan_core::task::EventKind::Lost));
    let lost = lost.expect("the nut was dropped (grasp lost)");
    assert!(r.sources()[..=lost].iter().all(|&s| s == FrameSource::Policy));
    assert!(r.sources()[lost + 1..].iter().all(|&s| s == FrameSource::Human), "the operator takes over after the drop");
    assert!(r.counterfactual_requested() && r.success());
}

#[test]
fn a_deviation_while_holding_is_corrected_and_handed_back() {
    let (_, placement) = states(&SquareNarrow, 4, 1).remove(0);
    let mut robot = SimRobot::new(SimConfig::default());
    // Carries the nut straight up out of the safe region once, then behaves.
    let mut e = Expert::new(Style::NOMINAL);
    let mut deviated = false;
    let r = run(&mut robot, &placement, EpisodePurpose::Collection, move |robot| {
        let w = robot.world().expect("world");
        let a = e.act(&w);
        if w.grasped() && !deviated {
            if w.ee_pos[2] > 0.30 {
                deviated = true;
            }
            return Action { delta_pos: [0.0, 0.0, 0.02], delta_rot: [0.0; 3], gripper: 1.0 };
        }
        a
    });
    assert_eq!(r.count(is_start), 1);
    assert_eq!(r.count(|e| matches!(e, OperatorEvent::InterventionEnd { .. })), 1, "{:?}", r.operator);
    let s = r.sources();
    let first_h = s.iter().position(|&x| x == FrameSource::Human).expect("human");
    let back = s[first_h..].iter().position(|&x| x == FrameSource::Policy).expect("handed back") + first_h;
    assert!(s[back..].iter().all(|&x| x == FrameSource::Policy), "the policy finishes");
    assert!(r.success() && !r.counterfactual_requested(), "a small mistake gets a correction only");
}

#[test]
fn evaluation_episodes_are_never_taken_over() {
    let (_, placement) = states(&SquareNarrow, 4, 1).remove(0);
    let mut robot = SimRobot::new(SimConfig { horizon: 200, ..SimConfig::default() });
    let r = run(&mut robot, &placement, EpisodePurpose::Evaluation, scripted(true));
    assert_eq!(r.steps.len(), 200);
    assert!(r.sources().iter().all(|&s| s == FrameSource::Policy));
    assert!(!r.success());
    assert!(matches!(r.operator.as_slice(), [OperatorEvent::Outcome(o)] if o.failed_stage == Some(0)));
}

/// Aims the nut `shift` off the peg's axis (along x) and otherwise acts as the expert.
fn aim_off(shift: f64) -> impl FnMut(&SimRobot) -> Action {
    let mut e = Expert::new(Style::NOMINAL);
    e.peg_shift = [shift, 0.0];
    move |robot| e.act(&robot.world().expect("world"))
}

#[test]
fn tight_clearance_fails_the_insertion_on_small_pose_errors() {
    use mulligan_task_thread_nut::ThreadNut;
    // Square: 6.75 mm clearance a side; thread nut: 4 mm.
    let square = states(&SquareNarrow, 4, 1).remove(0).1;
    let round = states(&ThreadNut, 4, 1).remove(0).1;
    for (placement, ok_shift, bad_shift) in [(&square, 0.003, 0.009), (&round, 0.002, 0.006)] {
        let mut robot = SimRobot::new(SimConfig { horizon: 250, ..SimConfig::default() });
        let good = run(&mut robot, placement, EpisodePurpose::Evaluation, aim_off(ok_shift));
        assert!(good.success(), "{ok_shift} m off the axis still fits");
        let bad = run(&mut robot, placement, EpisodePurpose::Evaluation, aim_off(bad_shift));
        assert!(!bad.success(), "{bad_shift} m off the axis must catch on the peg");
        let inserted = bad.steps.iter().flat_map(|s| &s.events).any(|e| e.stage == mulligan_mujoco_sim::STAGE_INSERT);
        assert!(!inserted, "the insert stage is never reached");
    }
}

/// The Panda's operator is the paper's (Sec. 3.1): a stall before the grasp gets a correction
/// only (the floating hand's operator asks for a counterfactual there), a drop gets a
/// counterfactual; each takeover comes a seeded 3–10 steps after the trouble, and corrections
/// are imperfect, the same way for the same seed.
#[test]
fn the_panda_operator_asks_for_counterfactuals_only_after_big_mistakes_and_reacts_late() {
    use mulligan_mujoco_sim::operator::CounterfactualRule;
    use mulligan_mujoco_sim::scene::Arm;
    let config = SimConfig::for_arm(Arm::Panda);
    assert_eq!(config.gate.counterfactual, CounterfactualRule::BigMistake);
    let [lo, hi] = config.gate.reaction_steps;
    let (_, placement) = states(&SquareNarrow, 4, 1).remove(0);
    let panda = |miss: bool| {
        let mut e = Expert::new(Style::NOMINAL).with_arm(Arm::Panda);
        if miss {
            e.grasp_shift = 0.06;
        }
        move |robot: &SimRobot| e.act(&robot.world().expect("world"))
    };
    // A stall before the grasp: taken over late, completed, no counterfactual.
    let mut robot = SimRobot::new(SimConfig { horizon: 400, ..config });
    let stalled = run(&mut robot, &placement, EpisodePurpose::Collection, panda(true));
    let first_human = stalled.sources().iter().position(|&s| s == FrameSource::Human).expect("a takeover") as u64;
    let stall = config.gate.stall_steps + 1;
    assert!((stall + lo..=stall + hi).contains(&first_human), "took over at step {first_human}");
    assert!(stalled.success(), "the operator completes the episode");
    assert!(!stalled.counterfactual_requested(), "a stall is not a big mistake");
    // The same episode again (a fresh robot, same seed): the same reaction and the same path.
    let mut again = SimRobot::new(SimConfig { horizon: 400, ..config });
    let twice = run(&mut again, &placement, EpisodePurpose::Collection, panda(true));
    assert_eq!(twice.qpos, stalled.qpos);
    // The corrections are not the expert's exact actions: without the noise the path differs
    // from the takeover on, and not before.
    let exact = SimConfig { horizon: 400, gate: GateConfig { correction_noise: 0.0, ..config.gate }, ..config };
    let clean = run(&mut SimRobot::new(exact), &placement, EpisodePurpose::Collection, panda(true));
    let k = first_human as usize;
    assert_eq!(clean.qpos[..k], stalled.qpos[..k]);
    assert_ne!(clean.qpos[k + 1], stalled.qpos[k + 1]);
    // A drop: a counterfactual.
    let mut robot = SimRobot::new(SimConfig { horizon: 400, ..config });
    let mut e = Expert::new(Style::NOMINAL).with_arm(Arm::Panda);
    let dropped = run(&mut robot, &placement, EpisodePurpose::Collection, move |robot| {
        let w = robot.world().expect("world");
        let mut a = e.act(&w);
        let far = (w.nut_pos[0] - w.peg_xy[0]).hypot(w.nut_pos[1] - w.peg_xy[1]) > 0.1;
        if w.pinched && w.nut_pos[2] > 0.12 && far {
            a.gripper = -1.0;
        }
        a
    });
    let lost =
        dropped.steps.iter().position(|s| s.events.iter().any(|e| e.kind == mulligan_core::task::EventKind::Lost));
    let lost = lost.expect("the nut was dropped") as u64;
    let first_human = dropped.sources().iter().position(|&s| s == FrameSource::Human).expect("a takeover") as u64;
    assert!((lost + 1 + lo..=lost + 1 + hi).contains(&first_human), "drop at {lost}, takeover at {first_human}");
    assert!(dropped.counterfactual_requested(), "a drop is a big mistake");
}

/// The Panda's operator recovers the states a policy leaves (#18's collection completion): a
/// policy that aims the nut 12–28 mm off the peg's axis leaves it askew on the peg's top or
/// askew in the hand; the operator grasps the tilted handle, puts the nut down away from the
/// peg, grasps it again flat and inserts it. Before the operator knew how, 13 of these 24
/// collections completed.
#[test]
fn the_panda_operator_recovers_a_nut_left_askew() {
    use mulligan_mujoco_sim::expert::PANDA_MAX_TILT;
    use mulligan_mujoco_sim::scene::Arm;
    use mulligan_robot::Robot;
    let config = SimConfig { horizon: 400, ..SimConfig::for_arm(Arm::Panda) };
    let (mut completed, mut askew, mut total) = (0, 0, 0);
    for (_, placement) in states(&SquareNarrow, 4, 6) {
        for shift in [[0.012, 0.0], [0.0, 0.014], [-0.016, 0.0], [0.02, 0.02]] {
            let mut robot = SimRobot::new(config);
            let mut policy = Expert::new(Style::NOMINAL).with_arm(Arm::Panda);
            policy.peg_shift = shift;
            robot.reset(&placement, EpisodePurpose::Collection).expect("reset");
            let mut tilted_at_takeover = None;
            loop {
                let w = robot.world().expect("world");
                let human = robot.controller() == FrameSource::Human;
                if human && tilted_at_takeover.is_none() {
                    tilted_at_takeover = Some(w.nut_up[2] < PANDA_MAX_TILT.cos());
                }
                let action = (!human).then(|| policy.act(&w));
                if robot.step(action.as_ref()).expect("step").done {
                    break;
                }
            }
            total += 1;
            askew += usize::from(tilted_at_takeover == Some(true));
            completed += usize::from(robot.outcome().success);
        }
    }
    assert!(askew >= total / 3, "only {askew} of {total} takeovers found the nut askew");
    assert!(completed >= 21, "the operator completed {completed} of {total}");
}

/// A policy that keeps carrying the nut out of the safe region: the Panda's operator hands back
/// after the first deviation and finishes the task itself after the second (an operator who
/// always handed back would take over again and again, and the episode would run out).
#[test]
fn the_panda_operator_finishes_the_stage_after_a_second_deviation() {
    use mulligan_mujoco_sim::scene::Arm;
    let (_, placement) = states(&SquareNarrow, 4, 1).remove(0);
    let leaver = || {
        let mut e = Expert::new(Style::NOMINAL).with_arm(Arm::Panda);
        move |robot: &SimRobot| {
            let w = robot.world().expect("world");
            let a = e.act(&w);
            if w.grasped() { Action { delta_pos: [0.0, 0.0, 0.05], delta_rot: [0.0; 3], gripper: 1.0 } } else { a }
        }
    };
    let config = SimConfig { horizon: 400, ..SimConfig::for_arm(Arm::Panda) };
    let r = run(&mut SimRobot::new(config), &placement, EpisodePurpose::Collection, leaver());
    assert_eq!(r.count(is_start), 2, "{:?}", r.operator);
    assert_eq!(r.count(|e| matches!(e, OperatorEvent::InterventionEnd { .. })), 1, "{:?}", r.operator);
    assert!(r.success() && !r.counterfactual_requested(), "the operator completes it, no counterfactual");
    let always = SimConfig { gate: GateConfig { deviation_hand_backs: u64::MAX, ..config.gate }, ..config };
    let r = run(&mut SimRobot::new(always), &placement, EpisodePurpose::Collection, leaver());
    assert!(r.count(is_start) > 2 && !r.success(), "handing back every time: {:?}", r.operator);
}

/// A nut let go over the peg that falls around it is inserted on the Panda, as an operator would
/// label it (the policy once did so, the episode counted a failure, and the operator rose off for
/// the rest of it); the floating hand keeps the stricter rule its studies ran with.
#[test]
fn a_nut_dropped_around_the_peg_counts_as_inserted_on_the_panda() {
    use mulligan_core::task::EventKind;
    use mulligan_mujoco_sim::scene::Arm;
    let (_, placement) = states(&SquareNarrow, 4, 1).remove(0);
    let dropper = |arm: Arm| {
        // Lets go with the nut's centre 3 cm above the peg's top, aligned over it.
        let release_z = mulligan_task_square::PEG_HEIGHT + 0.03;
        let mut e = Expert::new(Style { release_z, ..Style::NOMINAL }).with_arm(arm);
        move |robot: &SimRobot| e.act(&robot.world().expect("world"))
    };
    for arm in [Arm::Panda, Arm::Floating] {
        let mut robot = SimRobot::new(SimConfig { horizon: 300, ..SimConfig::for_arm(arm) });
        let r = run(&mut robot, &placement, EpisodePurpose::Evaluation, dropper(arm));
        let kinds: Vec<(u32, EventKind)> = r.steps.iter().flat_map(|s| &s.events).map(|e| (e.stage, e.kind)).collect();
        let lost =
            kinds.iter().position(|&k| k == (0, EventKind::Lost)).expect("let go above the peg: the grasp is lost");
        assert!(!kinds[..lost].contains(&(1, EventKind::Reached)), "{arm:?}: {kinds:?}");
        assert_eq!(r.success(), arm == Arm::Panda, "{arm:?}: {kinds:?}");
    }
}
