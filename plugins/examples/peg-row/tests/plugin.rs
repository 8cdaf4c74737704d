//! The example plugin is what the SDK's README shows, word for word, and it passes the SDK's
//! conformance checks (its campaign round in the simulator is `the_sdk_example_plugin_installs_and_runs_a_round_in_the_simulator` in
//! `hosts/runner/tests/campaign.rs`).

use mulligan_task_sdk::Task;
use peg_row::PegRow;

/// The `n`-th fenced block of `lang` in `text`, without rustdoc's hidden (`# `) lines.
fn block(text: &str, lang: &str, n: usize) -> String {
    let fence = format!("```{lang}\n");
    let start = text.match_indices(&fence).nth(n).map(|(i, _)| i + fence.len()).expect("the block");
    let body = &text[start..start + text[start..].find("```").expect("its end")];
    body.lines().filter(|l| !l.starts_with("# ") && *l != "#").map(|l| format!("{l}\n")).collect()
}

#[test]
fn the_example_is_the_readme_word_for_word() {
    let readme = include_str!("../../../sdk/README.md");
    assert_eq!(block(readme, "rust", 0), include_str!("../src/lib.rs"), "plugins/sdk/README.md's plugin");
    assert_eq!(block(readme, "toml", 0), include_str!("../Cargo.toml"), "plugins/sdk/README.md's Cargo.toml");
}

#[test]
fn conforms() {
    mulligan_task_sdk::testing::conformance(&PegRow, 512, 7).unwrap();
    let p = PegRow.place(&[0.15, -0.1, 1.0]).unwrap();
    assert_eq!((p.objects[1].pose.y, p.objects[0].pose.y), (0.15, -0.1));
}
