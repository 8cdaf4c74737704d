//! `cargo bench -p mulligan-runner --bench console`: what the operator console adds to the two
//! waits an operator feels, measured over a larger round of the console's end-to-end scenario
//! (6 demonstrations, 6 evaluation states × 2 arms, 6 collection episodes per arm, every one set
//! up, labelled and confirmed by clicks in headless Chromium against the simulated Franka node):
//!
//! - **Ready → first command**: the console's part (the click to the reset confirmation on the
//!   operator-event topic) beside the robot's (the confirmation to the first command);
//! - **outcome click → next card on screen**: the console's part (the click to the label on the
//!   topic, plus the next card's way from the runner to the screen) beside the runner's (the
//!   label to the next card posted: the episode's MCAP and store rows, the next reset request);
//!
//! p50 / p99 printed against the robot's control period, with the goal (the console adds under
//! 50 ms at p99). Needs what `tests/console.rs` needs (`cargo xtask setup`, the components, the
//! simulated Franka node: `MULLIGAN_SIM_FRANKA` or `target/debug/mulligan-sim-franka`).

#[path = "../../../plugins/robots/franka-ros2/tests/common/mod.rs"]
mod common;
#[path = "../tests/support/console_round.rs"]
mod console_round;

fn main() {
    if common::in_netns("console") {
        return;
    }
    let screens = std::env::temp_dir().join("mulligan-console-bench");
    let round = console_round::run(6, 6, &screens, 600);
    let (ready, outcome) = console_round::timings(&round);
    println!(
        "console bench: {} episodes; the console adds p99 {:.1} ms to Ready → first command and {:.1} ms to outcome → next card (goal < 50 ms)",
        round.episodes.len(),
        console_round::percentile(&ready, 0.99),
        console_round::percentile(&outcome, 0.99)
    );
}
