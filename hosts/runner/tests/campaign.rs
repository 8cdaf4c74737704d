//! `mulligan campaign` end to end on a tiny configuration: it runs to completion, `status`,
//! `verify` and `report` work on the result, and a campaign killed in the middle and resumed
//! ends with exactly the same plans and evaluation outcomes as one run straight through.
//! Needs the built components and plugins, ONNX Runtime (`cargo xtask test` passes
//! `MULLIGAN_ORT_DYLIB`) and the MuJoCo library (`cargo xtask setup`).

#[path = "support/http.rs"]
mod http;

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

fn built(var: &str, folder: &str) -> PathBuf {
    std::env::var_os(var)
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../target").join(folder))
}

fn command(args: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_mulligan"));
    c.args(args)
        .env("MULLIGAN_PLUGINS", built("MULLIGAN_PLUGINS", "plugins"))
        .env("MULLIGAN_PLANNER_WASM", built("MULLIGAN_COMPONENTS", "components").join("planner.wasm"))
        .env("XDG_CACHE_HOME", std::env::temp_dir().join("mulligan-campaign-test-cache"));
    c
}

fn ok(out: Output) -> String {
    assert!(out.status.success(), "failed ({}): {}", out.status, String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

const TINY: &str = include_str!("../../../tests/campaigns/tiny.toml");

/// The tiny configuration with other arms.
fn with_arms(arms: &str) -> String {
    let line = TINY.lines().find(|l| l.starts_with("arms = ")).unwrap();
    TINY.replace(line, &format!("arms = {arms}"))
}

fn config(dir: &Path) -> PathBuf {
    let path = dir.join("tiny.toml");
    std::fs::write(&path, TINY).unwrap();
    path
}

/// The evaluation outcomes and plans, without ids, times or file names.
fn fingerprint(dir: &Path) -> String {
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("report/summary.json")).unwrap()).unwrap();
    let verify = ok(command(&["campaign", "verify", "--dir", dir.to_str().unwrap()]).output().unwrap());
    let plans: Vec<String> =
        verify.lines().map(|l| l.split_whitespace().skip(2).collect::<Vec<_>>().join(" ")).collect();
    format!("{}\n{}", summary["results"], plans.join("\n"))
}

#[test]
fn a_tiny_campaign_runs_and_resumes_to_the_same_result() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = config(tmp.path());
    let straight = tmp.path().join("straight");
    let s = straight.to_str().unwrap();
    let t0 = std::time::Instant::now();
    ok(command(&["campaign", "run", "--dir", s, "--config", cfg.to_str().unwrap(), "--progress", "quiet"])
        .output()
        .unwrap());
    let straight_ms = t0.elapsed().as_millis() as u64;
    let status = ok(command(&["campaign", "status", "--dir", s]).output().unwrap());
    assert!(status.contains("round 0: 3/3 demonstrations"), "{status}");
    assert!(status.contains("round 2: hil-idql+mulligan") && status.contains("evaluation   4/4"), "{status}");
    // Where the time went: every activity, and training per round and arm.
    for line in
        ["time: ", "  training ", "  episodes ", "  operator ", "  planning ", "  reports ", "training by round"]
    {
        assert!(status.contains(line), "no {line:?} in {status}");
    }
    assert!(
        status.contains("round 1  shared checkpoint") && status.contains("round 2  hg-dagger+mulligan"),
        "{status}"
    );
    let verify = ok(command(&["campaign", "verify", "--dir", s]).output().unwrap());
    assert!(verify.contains("plans recomputed bit for bit") && !verify.contains("DIFFERENT"), "{verify}");
    assert!(verify.contains("select_initial_states") || verify.contains("collection"), "{verify}");
    for f in [
        "index.html",
        "summary.json",
        "success.svg",
        "success.png",
        "failure.svg",
        "failure-map-0.png",
        "coverage-map-2.svg",
    ] {
        assert!(straight.join("report").join(f).exists(), "report/{f} missing");
    }
    let html = std::fs::read_to_string(straight.join("report/index.html")).unwrap();
    assert!(html.contains("Paired per-state tests") && html.contains("hg-dagger+mulligan"));
    assert!(html.contains("Failure concentration") && html.contains("time to completion"));
    assert!(html.contains("Where the time went") && html.contains("Training by round and arm"));
    let time: serde_json::Value = serde_json::from_str::<serde_json::Value>(
        &std::fs::read_to_string(straight.join("report/summary.json")).unwrap(),
    )
    .unwrap()["time"]
        .clone();
    let seconds = |v: &serde_json::Value| v.as_f64().unwrap();
    assert!(seconds(&time["activities"]["training"]) > 0.0 && seconds(&time["activities"]["episodes"]) > 0.0, "{time}");
    let per_round: f64 = time["training"].as_array().unwrap().iter().map(|r| seconds(&r["seconds"])).sum();
    assert!((per_round - seconds(&time["activities"]["training"])).abs() < 1e-9, "{time}");
    // Every arm branches from one round-1 checkpoint; later rounds train per arm.
    let model = |name: &str| std::fs::read(straight.join("models").join(name)).unwrap();
    let r1 = model("r1-hg-dagger-actor.onnx");
    for arm in ["hg-dagger-mulligan", "hil-idql-mulligan", "self-imitation"] {
        assert!(model(&format!("r1-{arm}-actor.onnx")) == r1, "{arm}'s round-1 actor differs");
    }
    assert!(model("r2-self-imitation-actor.onnx") != model("r2-hg-dagger-actor.onnx"));
    // The autonomous baseline collects without the operator.
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(straight.join("report/summary.json")).unwrap()).unwrap();
    for row in summary["results"]["arms"]["self-imitation"].as_array().unwrap() {
        let c = &row["collection"];
        assert_eq!((c["episodes"].as_u64(), c["interventions"].as_u64()), (Some(3), Some(0)), "{row}");
        assert_eq!(c["human_frame_share"].as_f64(), Some(0.0), "{row}");
    }
    counterfactual_ablation(&straight);
    common_random_numbers_give_one_model_one_outcome_per_state(&straight, 1, 5);
    stored_state_that_is_no_state_is_left_off_the_maps(tmp.path(), &straight);
    verify_finds_a_collection_not_run_as_planned(tmp.path(), &straight);
    exports_as_a_lerobot_dataset(tmp.path(), &straight);
    a_lerobot_export_imports_back_and_the_campaign_goes_on(tmp.path(), &straight);

    // An arm's episodes do not depend on the other arms: two of them alone, in the other order,
    // end with the same results. This run has the console (a dashboard in the simulator), which
    // changes nothing in the results.
    let pair = tmp.path().join("pair");
    std::fs::write(tmp.path().join("pair.toml"), with_arms(r#"["hg-dagger+mulligan", "hg-dagger"]"#)).unwrap();
    let pair_cfg = tmp.path().join("pair.toml");
    let mut child =
        command(&["campaign", "run", "--dir", pair.to_str().unwrap(), "--config", pair_cfg.to_str().unwrap()])
            .args(["--progress", "quiet", "--console", "127.0.0.1:0"])
            .stderr(Stdio::piped())
            .stdout(Stdio::null())
            .spawn()
            .unwrap();
    let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
    let url = lines
        .by_ref()
        .map_while(Result::ok)
        .find_map(|l| l.strip_prefix("operator console: ").map(str::to_owned))
        .expect("the console's address");
    let state: serde_json::Value = serde_json::from_str(&http::get(&format!("{url}api/state"))).unwrap();
    assert_eq!((state["robot"].as_str(), state["live"].as_bool()), (Some("simulator"), Some(true)), "{state}");
    assert_eq!(state["stages"], serde_json::json!(["grasp", "insert"]), "{state}");
    let rest: Vec<String> = lines.map_while(Result::ok).collect();
    assert!(child.wait().unwrap().success(), "{}", rest.join("\n"));
    let pair_summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(pair.join("report/summary.json")).unwrap()).unwrap();
    for arm in ["hg-dagger", "hg-dagger+mulligan"] {
        let (alone, beside) = (&pair_summary["results"]["arms"][arm], &summary["results"]["arms"][arm]);
        assert!(alone.is_array() && alone == beside, "{arm}: {alone}\nALONE\n{beside}\nBESIDE the others");
    }

    // Killed after a few episodes (SIGKILL, mid-campaign), then resumed.
    let resumed = tmp.path().join("resumed");
    let r = resumed.to_str().unwrap();
    let mut child = command(&["campaign", "run", "--dir", r, "--config", cfg.to_str().unwrap(), "--progress", "json"])
        .stderr(Stdio::piped())
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let mut episodes = 0;
    let mut times = Vec::new();
    for line in BufReader::new(child.stderr.take().unwrap()).lines() {
        let v: serde_json::Value = serde_json::from_str(&line.unwrap()).unwrap_or_default();
        if v["event"] == "time" {
            times.push((v["activity"].clone(), v["what"].clone(), v["arm"].clone()));
        }
        if v["event"] == "episode" {
            assert!(v["episode"]["waited_s"].as_f64().is_some_and(|w| w >= 0.0), "{v}");
            episodes += 1;
            if episodes == 9 {
                break;
            }
        }
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert_eq!(episodes, 9, "the campaign ended before it could be killed");
    // The JSON log carries the time of the work between episodes: round 0's plan, round 1's
    // shared checkpoint (no arm) and its evaluation block.
    let json = |a: &str, w: &str| (serde_json::json!(a), serde_json::json!(w));
    for (activity, what) in
        [json("planning", "demonstrations"), json("training", "actor"), json("planning", "evaluation")]
    {
        assert!(
            times.iter().any(|(a, w, arm)| (a, w) == (&activity, &what) && arm.is_null()),
            "no {activity} {what} in {times:?}"
        );
    }
    let status = ok(command(&["campaign", "status", "--dir", r]).output().unwrap());
    assert!(!status.contains("round 2:"), "killed too late: {status}");
    ok(command(&["campaign", "run", "--dir", r, "--progress", "quiet"]).output().unwrap());
    let want = fingerprint(&straight);
    assert_eq!(fingerprint(&resumed), want, "a resumed campaign must end where a straight one does");
    resumes_a_counterfactual_asked_for_before_the_stop(tmp.path(), &straight, &want);

    // Soak: killed (SIGKILL) again and again at random moments (seeded: the same moments each
    // run of the test), half the runs with the console up, resumed each time: it ends with the
    // same plans and outcomes as the straight run.
    let soak = tmp.path().join("soak");
    let sk = soak.to_str().unwrap();
    let mut rng = mulligan_core::rng::SplitMix64::new(20261217);
    let mut kills = 0;
    loop {
        let mut args = vec!["campaign", "run", "--dir", sk, "--progress", "quiet"];
        // `--config` until the campaign exists (a kill can come while it is being created).
        if !soak.join("campaign.sqlite").exists() {
            args.extend(["--config", cfg.to_str().unwrap()]);
        }
        if rng.below(2) == 1 {
            args.extend(["--console", "127.0.0.1:0"]);
        }
        let mut child = command(&args).stdout(Stdio::null()).stderr(Stdio::piped()).spawn().unwrap();
        let stderr = child.stderr.take().unwrap();
        let log = std::thread::spawn(move || std::io::read_to_string(stderr).unwrap_or_default());
        // Between 5% and 30% of a straight run: several kills on a fast machine as on a slow one.
        let wait = straight_ms / 20 + rng.below(straight_ms / 4);
        let deadline = std::time::Instant::now() + std::time::Duration::from_millis(wait);
        let ended = loop {
            if let Some(status) = child.try_wait().unwrap() {
                break Some(status);
            }
            if std::time::Instant::now() > deadline {
                child.kill().unwrap();
                child.wait().unwrap();
                break None;
            }
            std::thread::sleep(std::time::Duration::from_millis(10));
        };
        let log = log.join().unwrap();
        match ended {
            Some(status) => {
                assert!(status.success(), "a resumed run failed after {kills} kills:\n{log}");
                break;
            }
            None => kills += 1,
        }
        assert!(kills < 60, "the soak never finished");
    }
    assert!(kills >= 3, "only {kills} kills: the soak did not interrupt the campaign");
    eprintln!("soak: finished after {kills} kills");
    assert_eq!(fingerprint(&soak), want, "a campaign killed {kills} times must end where a straight one does");
}

/// Common random numbers: in `round` every arm deploys one model (round 1's shared
/// checkpoint, the actor alone), so with the same noise at every evaluation pick the `arms`
/// arms' episodes there are the same, step for step (every recorded observation and action, the
/// outcome, the frames). Returns each pick's episode (the hash of its recorded observations and
/// actions), by pick position.
fn common_random_numbers_give_one_model_one_outcome_per_state(dir: &Path, round: u32, arms: usize) -> Vec<u64> {
    use std::hash::{Hash, Hasher};
    let store = mulligan_store::Store::open_read_only(dir.join("campaign.sqlite")).unwrap();
    let rid = store.rounds().unwrap().into_iter().find(|r| r.index == round).unwrap().id;
    // Per pick, each arm's episode: (hash of its observations and actions, success, stage, frames).
    type Run = (u64, bool, Option<String>, u64);
    let mut by_pick: std::collections::BTreeMap<i64, Vec<Run>> = Default::default();
    for e in store.episodes().unwrap() {
        if e.round == rid && e.purpose == mulligan_core::episode::EpisodePurpose::Evaluation {
            let rec = mulligan_store::dataset::recording(&store, &e).unwrap().unwrap();
            let mut h = std::collections::hash_map::DefaultHasher::new();
            for m in rec.messages().unwrap() {
                if m.topic == "/mulligan/observation" || m.topic == "/mulligan/action" {
                    (m.topic.as_str(), &m.data[..]).hash(&mut h);
                }
            }
            let o = e.finished.expect("finished").outcome;
            by_pick.entry(e.pick.unwrap().0).or_default().push((h.finish(), o.success, o.failed_stage, o.frames));
        }
    }
    assert!(!by_pick.is_empty());
    for (pick, runs) in &by_pick {
        assert_eq!(runs.len(), arms, "pick {pick}: {runs:?}");
        assert!(runs.iter().all(|r| r == &runs[0]), "pick {pick}: one model, one noise, different episodes: {runs:?}");
    }
    by_pick.values().map(|runs| runs[0].0).collect()
}

#[test]
fn a_fixed_grid_with_draws_and_a_final_evaluation() {
    let tmp = tempfile::tempdir().unwrap();
    let text = with_arms(r#"["hg-dagger", "hg-dagger+mulligan", "oracle-failures", "hg-dagger+mulligan-hard"]"#)
        .replacen("rounds = 2", "rounds = 1", 1)
        .replacen(
            "evaluation = 4",
            "evaluation = 3\nevaluation_grid = \"fixed\"\nevaluation_draws = 2\nfinal_evaluation = true\nbudget_match = { human_frames = 100 }",
            1,
        )
        + "\n[oracle]\nstates = 8\ndraws = 2\n";
    let cfg = tmp.path().join("fixed.toml");
    std::fs::write(&cfg, &text).unwrap();
    let dir = tmp.path().join("fixed");
    let d = dir.to_str().unwrap();
    ok(command(&["campaign", "run", "--dir", d, "--config", cfg.to_str().unwrap(), "--progress", "quiet"])
        .output()
        .unwrap());
    let status = ok(command(&["campaign", "status", "--dir", d]).output().unwrap());
    assert!(status.contains("rounds 2 of 2"), "{status}");
    // Round 2 is the final evaluation: 3 states × 2 draws per arm, nothing collected.
    assert!(status.contains("round 2: hg-dagger+mulligan   evaluation   6/6"), "{status}");
    assert!(status.contains("collection   0/3"), "{status}");
    let store = mulligan_store::Store::open_read_only(dir.join("campaign.sqlite")).unwrap();
    let rounds = store.rounds().unwrap();
    let states = |round: u32| -> Vec<String> {
        let rid = rounds.iter().find(|x| x.index == round).unwrap().id;
        let mut plans = store.plans(rid).unwrap();
        plans.retain(|p| p.purpose == mulligan_core::episode::EpisodePurpose::Evaluation);
        assert_eq!(plans.len(), 1, "round {round}");
        plans[0].picks.iter().map(|p| p.pick.initial_state.to_string()).collect()
    };
    let (first, last) = (states(1), states(2));
    assert_eq!(first, last, "a fixed grid evaluates the same states every round");
    assert_eq!(first.len(), 6);
    assert!(first[0] == first[1] && first[2] == first[3] && first[0] != first[2], "two draws per state: {first:?}");
    // The arms share the noise (round 1's shared model: the same episodes); the draws of one
    // state meet different noise (different episodes).
    let episodes = common_random_numbers_give_one_model_one_outcome_per_state(&dir, 1, 4);
    assert!(episodes.chunks(2).all(|d| d[0] != d[1]), "two draws, one episode: {episodes:?}");
    let verify = ok(command(&["campaign", "verify", "--dir", d]).output().unwrap());
    assert!(verify.contains("plans recomputed bit for bit") && !verify.contains("DIFFERENT"), "{verify}");
    let html = std::fs::read_to_string(dir.join("report/index.html")).unwrap();
    assert!(html.contains("the same Sobol block every round, 2 draws each"), "the report says the protocol");
    // Matched on the operator's frames: each arm's round-1 collection stops before an episode
    // once 100 human frames are spent (or at M = 3), and the report says how many it took.
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("report/summary.json")).unwrap()).unwrap();
    let r1 = rounds.iter().find(|x| x.index == 1).unwrap().id;
    let mut stopped = 0;
    for arm in store.arms().unwrap().into_iter().filter(|a| a.name != "base") {
        let mut human: Vec<u64> = store
            .episodes()
            .unwrap()
            .into_iter()
            .filter(|e| {
                e.round == r1 && e.arm == arm.id && e.purpose != mulligan_core::episode::EpisodePurpose::Evaluation
            })
            .map(|e| e.finished.unwrap().outcome.human_frames)
            .collect();
        assert!(!human.is_empty() && human.len() <= 3, "{}: {human:?}", arm.name);
        let last = human.pop().unwrap();
        let before: u64 = human.iter().sum();
        assert!(before < 100, "{}: ran on after the budget: {human:?} then {last}", arm.name);
        if human.len() + 1 < 3 {
            assert!(before + last >= 100, "{}: stopped short of the budget", arm.name);
            stopped += 1;
        }
        let c = &summary["results"]["arms"][&arm.name][0]["collection"];
        assert_eq!(c["human_frames"].as_u64(), Some(before + last), "{c}");
        assert!(c["operator_s"].as_f64().unwrap() > 0.0, "{c}");
    }
    assert!(stopped > 0, "no arm's round was cut by the budget: the test does not test it");
    the_oracle_collects_where_its_model_failed(&store);
    the_hard_arm_biases_its_coverage_fill(&store);
    diagnoses_a_rounds_model(&dir);
}

/// `hg-dagger+mulligan-hard`'s round-1 plan is Alg. 2 with `hardness_bias` 1 (the campaign's is
/// 0, which HG-DAgger+Mulligan's plan keeps), and its picks differ from Mulligan's only where the
/// bias moves the coverage fill.
fn the_hard_arm_biases_its_coverage_fill(store: &mulligan_store::Store) {
    let r1 = store.rounds().unwrap().into_iter().find(|x| x.index == 1).unwrap().id;
    let arms = store.arms().unwrap();
    let plan_of = |name: &str| {
        let arm = arms.iter().find(|a| a.name == name).unwrap().id;
        store
            .plans(r1)
            .unwrap()
            .into_iter()
            .find(|p| p.arm == Some(arm) && p.purpose == mulligan_core::episode::EpisodePurpose::Collection)
            .unwrap_or_else(|| panic!("{name}'s collection plan"))
    };
    let (hard, plain) = (plan_of("hg-dagger+mulligan-hard"), plan_of("hg-dagger+mulligan"));
    assert_eq!(hard.inputs["config"]["hardness_bias"].as_f64(), Some(1.0), "{}", hard.inputs);
    assert_eq!(plain.inputs["config"]["hardness_bias"].as_f64(), Some(0.0), "{}", plain.inputs);
    let reasons = |p: &mulligan_store::store::Plan| p.picks.iter().map(|x| x.pick.reason.clone()).collect::<Vec<_>>();
    assert_eq!(reasons(&hard), reasons(&plain), "the same promotions and fills, placed differently");
}

/// The oracle arm's round-1 plan: its diagnosis (8 states × 2 draws) stored with it, and every
/// pick one of the diagnosed states that failed (any state, if none did).
fn the_oracle_collects_where_its_model_failed(store: &mulligan_store::Store) {
    let r1 = store.rounds().unwrap().into_iter().find(|x| x.index == 1).unwrap().id;
    let oracle = store.arms().unwrap().into_iter().find(|a| a.name == "oracle-failures").unwrap().id;
    let plan = store
        .plans(r1)
        .unwrap()
        .into_iter()
        .find(|p| p.arm == Some(oracle) && p.purpose == mulligan_core::episode::EpisodePurpose::Collection)
        .expect("the oracle's collection plan");
    let inputs = &plan.inputs;
    assert_eq!(inputs["function"], "oracle", "{inputs}");
    let states = inputs["states"].as_array().unwrap();
    let failures: Vec<u64> = inputs["failures"].as_array().unwrap().iter().map(|f| f.as_u64().unwrap()).collect();
    assert_eq!((states.len(), failures.len(), inputs["draws"].as_u64()), (8, 8, Some(2)), "{inputs}");
    assert!(failures.iter().all(|&f| f <= 2));
    assert_eq!(plan.picks.len(), 3);
    let any_failed = failures.iter().any(|&f| f > 0);
    for p in &plan.picks {
        assert_eq!(p.pick.reason, "oracle");
        let i = states.iter().position(|s| *s == p.pick.initial_state).expect("a pick is a diagnosed state");
        assert!(!any_failed || failures[i] > 0, "the oracle picked state {i}, which never failed: {failures:?}");
    }
}

/// `campaign diagnose` on a finished campaign: the last model of the first arm by default, its
/// numbers the ones its outcomes give, the same diagnosis twice, bad requests named.
fn diagnoses_a_rounds_model(dir: &Path) {
    let d = dir.to_str().unwrap();
    let args = ["campaign", "diagnose", "--dir", d, "--states", "12", "--draws", "2", "--neighbours", "3"];
    let text = ok(command(&args).output().unwrap());
    assert!(text.starts_with("diagnosis of hg-dagger, round 2"), "{text}");
    assert!(text.contains("12 states × 2 draws = 24 episodes"), "{text}");
    let out = dir.join("diagnoses/r2-hg-dagger");
    let json = std::fs::read_to_string(out.join("diagnosis.json")).unwrap();
    for f in ["index.html", "map-0.svg", "map-0.png"] {
        assert!(out.join(f).exists(), "diagnoses/r2-hg-dagger/{f} missing");
    }
    let v: serde_json::Value = serde_json::from_str(&json).unwrap();
    let outcomes = v["outcomes"].as_array().unwrap();
    assert_eq!(outcomes.len(), 12);
    let stages = ["grasp", "insert"];
    let mut fails = Vec::new();
    for o in outcomes {
        let failed = o["failed"].as_array().unwrap();
        assert_eq!(failed.len(), 2, "{o}");
        for f in failed {
            assert!(f.is_null() || stages.contains(&f.as_str().unwrap()), "{f}");
            fails.push(if f.is_null() { 0.0 } else { 1.0 });
        }
    }
    // The numbers are the ones the outcomes give.
    let failures: f64 = fails.iter().sum();
    assert_eq!(v["success_rate"].as_f64().unwrap(), 1.0 - failures / 24.0);
    if failures > 0.0 {
        let h = mulligan_core::stats::held_out_concentration(&fails, 2, 0.25).unwrap();
        assert_eq!(v["held_out"]["share"].as_f64(), Some(h.share));
    } else {
        assert!(v["held_out"].is_null() && text.contains("no failures"), "{text}");
    }
    // States of their own (not the evaluation grid's), and the same diagnosis again.
    let store = mulligan_store::Store::open_read_only(dir.join("campaign.sqlite")).unwrap();
    let evaluated: Vec<serde_json::Value> = store.episodes().unwrap().into_iter().map(|e| e.initial_state).collect();
    assert!(outcomes.iter().all(|o| !evaluated.contains(&o["state"])), "a diagnosis state is a campaign state");
    let episodes = store.episodes().unwrap().len();
    ok(command(&args).output().unwrap());
    assert_eq!(std::fs::read_to_string(out.join("diagnosis.json")).unwrap(), json, "the same diagnosis twice");
    assert_eq!(store.episodes().unwrap().len(), episodes, "a diagnosis records nothing into the campaign");
    // A named arm and round.
    let text = ok(command(&[&args[..], &["--arm", "hg-dagger+mulligan", "--round", "1"]].concat()).output().unwrap());
    assert!(text.starts_with("diagnosis of hg-dagger+mulligan, round 1"), "{text}");
    assert!(dir.join("diagnoses/r1-hg-dagger-mulligan/diagnosis.json").exists());
    for (extra, field) in [
        (&["--arm", "hil-idql"][..], "--arm"),
        (&["--round", "7"][..], "--round"),
        (&["--draws", "1"][..], "--draws"),
        (&["--neighbours", "12"][..], "--neighbours"),
    ] {
        let out = command(&[&args[..], extra].concat()).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{extra:?}: {err}");
        assert!(err.contains(field), "{extra:?}: {err}");
    }
    // A model file that is not the one recorded is not diagnosed.
    std::fs::write(dir.join("models/r2-hg-dagger-actor.onnx"), b"not a model").unwrap();
    let out = command(&args).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("r2-hg-dagger-actor.onnx") && err.contains("not the ones the campaign recorded"), "{err}");
}

#[test]
fn a_sweep_runs_seeds_here_and_on_ray_resumes_and_names_a_failed_seed() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = tmp.path().join("sweep.toml");
    std::fs::write(&cfg, with_arms(r#"["hg-dagger", "hg-dagger+mulligan"]"#)).unwrap();
    let out = tmp.path().join("runs");
    // Seed 4's folder holds another configuration: its campaign cannot start.
    std::fs::create_dir_all(out.join("seed-4")).unwrap();
    std::fs::write(out.join("seed-4/campaign.toml"), "name = \"other\"\n").unwrap();
    let sweep = |seeds: &str| {
        command(&["campaign", "sweep", "--config", cfg.to_str().unwrap(), "--seeds", seeds, "--jobs", "2"])
            .args(["--out", out.to_str().unwrap()])
            .output()
            .unwrap()
    };
    let failed = sweep("1-4");
    let err = String::from_utf8_lossy(&failed.stderr);
    assert_eq!(failed.status.code(), Some(1), "{err}");
    assert!(err.contains("1 of 4 seeds failed: seed 4") && err.contains("logs/seed-4.log"), "{err}");
    assert!(err.contains("sweep: 3 of 4 seeds finished"), "{err}");
    let log = std::fs::read_to_string(out.join("logs/seed-4.log")).unwrap();
    assert!(log.contains("already has a campaign.toml"), "{log}");
    // The three finished seeds are compared, and the endpoints printed.
    let stdout = String::from_utf8_lossy(&failed.stdout);
    assert!(stdout.contains("hg-dagger+mulligan − hg-dagger, rounds 2..2, 3 seeds"), "{stdout}");
    let compare = std::fs::read(out.join("report/compare.json")).unwrap();
    let c: serde_json::Value = serde_json::from_slice(&compare).unwrap();
    assert_eq!(c["seeds"], serde_json::json!(["1", "2", "3"]), "{c}");
    // Through a local Ray head (on loopback, started and stopped here): the same report.
    let ray_out = tmp.path().join("ray-runs");
    {
        let head = RayHead::start(tmp.path());
        let through_ray = command(&["campaign", "sweep", "--config", cfg.to_str().unwrap(), "--seeds", "1-3"])
            .args(["--out", ray_out.to_str().unwrap(), "--ray", &head.address, "--progress", "quiet"])
            .env("MULLIGAN_PYTHON", python())
            .output()
            .unwrap();
        assert!(through_ray.status.success(), "{}", String::from_utf8_lossy(&through_ray.stderr));
        let bad = command(&["campaign", "sweep", "--config", cfg.to_str().unwrap(), "--seeds", "1"])
            .args(["--out", tmp.path().join("nowhere").to_str().unwrap(), "--ray", "127.0.0.1:1"])
            .args(["--progress", "quiet"])
            .env("MULLIGAN_PYTHON", python())
            .output()
            .unwrap();
        let log = std::fs::read_to_string(tmp.path().join("nowhere/logs/seed-1.log")).unwrap_or_default();
        assert!(!bad.status.success() && log.contains("cannot connect to the Ray cluster at 127.0.0.1:1"), "{log}");
    }
    let mut via_ray: serde_json::Value =
        serde_json::from_slice(&std::fs::read(ray_out.join("report/compare.json")).unwrap()).unwrap();
    let mut local = c.clone();
    for v in [&mut via_ray, &mut local] {
        v.as_object_mut().unwrap().remove("campaigns");
    }
    assert_eq!(via_ray, local, "a sweep through Ray and one here give different reports");
    // Each seed is the campaign `campaign run --seed S` makes.
    let seed2 = tmp.path().join("seed2");
    ok(command(&["campaign", "run", "--dir", seed2.to_str().unwrap(), "--config", cfg.to_str().unwrap()])
        .args(["--seed", "2", "--progress", "quiet"])
        .output()
        .unwrap());
    let results = |d: &Path| {
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(d.join("report/summary.json")).unwrap()).unwrap();
        v["results"].clone()
    };
    assert_eq!(results(&out.join("seed-2")), results(&seed2));
    // Again, seed 4 fixed: the three finished seeds resume with nothing to do, seed 4 runs, and
    // the report over four seeds has the same three first seeds' endpoints.
    std::fs::remove_dir_all(out.join("seed-4")).unwrap();
    let again = sweep("1-4");
    assert!(again.status.success(), "{}", String::from_utf8_lossy(&again.stderr));
    let c4: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("report/compare.json")).unwrap()).unwrap();
    let per_seed = |c: &serde_json::Value| c["endpoints"][0]["per_seed"].as_array().unwrap().clone();
    assert_eq!(per_seed(&c4)[..3], per_seed(&c)[..], "resumed seeds changed");
    assert_eq!(per_seed(&c4).len(), 4);
    // The configuration edited: the seeds already run are not resumed under it.
    std::fs::write(&cfg, with_arms(r#"["hg-dagger", "hil-idql"]"#)).unwrap();
    let edited = sweep("1-4");
    let err = String::from_utf8_lossy(&edited.stderr);
    assert_eq!(edited.status.code(), Some(2), "{err}");
    assert!(err.contains("seed-1: holds a campaign of another configuration"), "{err}");
}

/// A Ray head on loopback for one test (the venv's `ray`, 2 CPUs, its own temp folder), in its
/// own process group, which is killed when this is dropped: only this head stops (`ray stop`
/// would stop every Ray cluster on the machine, another test run's too).
struct RayHead {
    address: String,
    head: std::process::Child,
}

impl RayHead {
    fn start(tmp: &Path) -> RayHead {
        use std::os::unix::process::CommandExt;
        let ray = python().parent().unwrap().join("ray");
        // A free port outside Ray's default worker ports (10002-19999).
        let port = loop {
            let p = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
            if !(10_000..20_000).contains(&p) {
                break p;
            }
        };
        let head = Command::new(&ray)
            .args(["start", "--head", "--block", "--port", &port.to_string(), "--node-ip-address", "127.0.0.1"])
            .args(["--num-cpus", "2", "--include-dashboard=false", "--disable-usage-stats"])
            .arg(format!("--temp-dir={}", tmp.join("ray").display()))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .process_group(0)
            .spawn()
            .unwrap();
        let head = RayHead { address: format!("127.0.0.1:{port}"), head };
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
        while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
            assert!(std::time::Instant::now() < deadline, "the Ray head did not listen on {port} within 60 s");
            std::thread::sleep(std::time::Duration::from_millis(200));
        }
        head
    }
}

impl Drop for RayHead {
    fn drop(&mut self) {
        let group = format!("-{}", self.head.id());
        let _ = Command::new("kill").args(["-KILL", "--", &group]).status();
        let _ = self.head.wait();
    }
}

/// The trainer's process group while one runs in `dir` (any job's `train.pid` whose process is
/// still the one recorded).
fn running_trainer(dir: &Path) -> Option<i32> {
    let jobs = std::fs::read_dir(dir.join("models/train")).ok()?;
    jobs.flatten().find_map(|job| mulligan_learn::supervise::running_group(&job.path()))
}

/// Soak of a campaign with an external trainer: the trainer's whole process group, or the runner
/// while a trainer runs, killed (SIGKILL) at random moments of training (seeded), resumed each
/// time: it ends with the plans and outcomes of the run never interrupted (`want`), and every
/// trainer run killed is run again rather than its partial output used.
fn trainer_soak(tmp: &Path, cfg: &Path, want: &str) {
    let dir = tmp.join("trainer-soak");
    let d = dir.to_str().unwrap();
    let mut rng = mulligan_core::rng::SplitMix64::new(20261218);
    let (mut trainer_kills, mut runner_kills) = (0, 0);
    for attempt in 0.. {
        assert!(attempt < 40, "the trainer soak never finished");
        let mut args = vec!["campaign", "run", "--dir", d, "--progress", "quiet"];
        if !dir.join("campaign.sqlite").exists() {
            args.extend(["--config", cfg.to_str().unwrap()]);
        }
        let mut child = command(&args).stdout(Stdio::null()).stderr(Stdio::piped()).spawn().unwrap();
        let stderr = child.stderr.take().unwrap();
        let log = std::thread::spawn(move || std::io::read_to_string(stderr).unwrap_or_default());
        // Six kills at most, then the run is let finish.
        let kill_at = (trainer_kills + runner_kills < 6).then(|| std::time::Duration::from_millis(rng.below(600)));
        let mut seen: Option<std::time::Instant> = None;
        let ended = loop {
            if let Some(status) = child.try_wait().unwrap() {
                break status;
            }
            if let Some(at) = kill_at
                && let Some(pgid) = running_trainer(&dir)
            {
                let since = *seen.get_or_insert_with(std::time::Instant::now);
                if since.elapsed() >= at {
                    if rng.below(3) == 0 {
                        child.kill().unwrap();
                        runner_kills += 1;
                    } else if Command::new("kill")
                        .args(["-s", "KILL", "--", &format!("-{pgid}")])
                        .status()
                        .unwrap()
                        .success()
                    {
                        trainer_kills += 1;
                    }
                    break child.wait().unwrap();
                }
            }
            std::thread::sleep(std::time::Duration::from_millis(5));
        };
        let log = log.join().unwrap();
        if ended.success() {
            break;
        }
        // A killed trainer fails its run, naming the signal; nothing else may fail it.
        assert!(
            ended.code().is_none() || log.contains("signal: 9 (SIGKILL)"),
            "attempt {attempt} failed otherwise:\n{log}"
        );
    }
    assert!(trainer_kills >= 2 && runner_kills >= 1, "{trainer_kills} trainer and {runner_kills} runner kills");
    eprintln!("trainer soak: {trainer_kills} trainer and {runner_kills} runner kills");
    assert!(running_trainer(&dir).is_none(), "a trainer outlived the soak");
    assert_eq!(fingerprint(&dir), want, "a campaign whose training was killed must end where a straight one does");
}

/// A copy of the campaign `dir` at `copy` whose store had `sql` applied (one row changed), as a
/// damaged or hand-edited store would be.
fn edited_copy(dir: &Path, copy: &Path, sql: &str) -> PathBuf {
    let cp = Command::new("cp").arg("-r").arg(dir).arg(copy).status().unwrap();
    assert!(cp.success());
    let py = format!(
        "import sqlite3, sys; c = sqlite3.connect(sys.argv[1]); c.execute(\"{sql}\"); c.commit(); print(c.total_changes)"
    );
    let out = Command::new("python3").args(["-c", &py]).arg(copy.join("campaign.sqlite")).output().unwrap();
    assert_eq!(String::from_utf8_lossy(&out.stdout).trim(), "1", "{}", String::from_utf8_lossy(&out.stderr));
    copy.to_path_buf()
}

/// A run stopped after a collection episode in which the operator asked for a counterfactual
/// demonstration, and before the demonstration began, holds the request only in that episode's
/// recording: resumed, it records the demonstration and ends where a straight run does. Made
/// from a copy of the straight run with every episode from its first counterfactual
/// demonstration on deleted (rows and files), as a kill at that moment leaves the episodes (the
/// later rounds' models and plans, kept, are the ones the resumed run would make again).
fn resumes_a_counterfactual_asked_for_before_the_stop(tmp: &Path, straight: &Path, want: &str) {
    let copy = tmp.join("stopped-before-counterfactual");
    assert!(Command::new("cp").arg("-r").arg(straight).arg(&copy).status().unwrap().success());
    let py = r#"
import os, sqlite3, sys
c = sqlite3.connect(os.path.join(sys.argv[1], "campaign.sqlite"))
first = c.execute("SELECT MIN(id) FROM episodes WHERE purpose = 'counterfactual'").fetchone()[0]
paths = [r[0] for r in c.execute("SELECT mcap_path FROM episodes WHERE id >= ?", (first,))]
c.execute("DELETE FROM episodes WHERE id >= ?", (first,))
c.commit()
for p in paths:
    os.remove(os.path.join(sys.argv[1], "episodes", os.path.basename(p)))
print(len(paths))
"#;
    let out = Command::new("python3").args(["-c", py]).arg(&copy).output().unwrap();
    let deleted: usize = String::from_utf8_lossy(&out.stdout).trim().parse().unwrap_or(0);
    assert!(deleted > 0, "{}", String::from_utf8_lossy(&out.stderr));
    let c = copy.to_str().unwrap();
    ok(command(&["campaign", "run", "--dir", c, "--progress", "quiet"]).output().unwrap());
    assert_eq!(fingerprint(&copy), want, "resumed after a stop before a requested counterfactual demonstration");
}

/// A finished evaluation row of the last round (the failure maps' data) whose stored initial state is `[]` (a damaged or hand-edited store)
/// is left off the report's maps instead of stopping the report.
fn stored_state_that_is_no_state_is_left_off_the_maps(tmp: &Path, straight: &Path) {
    let sql = "UPDATE episodes SET initial_state_json = '[]' WHERE id = (SELECT MAX(id) FROM episodes WHERE purpose = 'evaluation')";
    let copy = edited_copy(straight, &tmp.join("damaged"), sql);
    let c = copy.to_str().unwrap();
    let out =
        command(&["campaign", "report", "--dir", c, "--out", copy.join("report2").to_str().unwrap()]).output().unwrap();
    assert!(out.status.success(), "the report stopped: {}", String::from_utf8_lossy(&out.stderr));
    assert!(copy.join("report2/index.html").exists());
}

/// `campaign verify` replays each collection plan as the run runs it (counterfactual
/// demonstrations included): a collection episode whose stored initial state is not its pick's
/// is found, naming the plan and the episode.
fn verify_finds_a_collection_not_run_as_planned(tmp: &Path, straight: &Path) {
    let verify = ok(command(&["campaign", "verify", "--dir", straight.to_str().unwrap()]).output().unwrap());
    let lines: Vec<&str> = verify.lines().filter(|l| l.contains(" collection ")).collect();
    assert!(!lines.is_empty() && lines.iter().all(|l| l.contains("component as run: 3 episodes in order")), "{verify}");
    let sql = "UPDATE episodes SET initial_state_json = '[0.0, 0.0, 0.0, 0.0, 0.0]' WHERE id = (SELECT MIN(id) FROM episodes WHERE purpose = 'collection')";
    let copy = edited_copy(straight, &tmp.join("reordered"), sql);
    let out = command(&["campaign", "verify", "--dir", copy.to_str().unwrap()]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("as run: DIFFERENT at episode 0 of the collection"), "{err}");
}

/// The ablation collects at Alg. 2's states, like full Mulligan, but never records the
/// counterfactual demonstrations the operator asks for in the same campaign: its whole budget
/// runs from the plan's picks.
fn counterfactual_ablation(dir: &Path) {
    use mulligan_core::episode::EpisodePurpose;
    use mulligan_store::store::{EpisodeStatus, Store};
    let store = Store::open_read_only(dir.join("campaign.sqlite")).unwrap();
    let arm = |name: &str| store.arms().unwrap().into_iter().find(|a| a.name == name).unwrap().id;
    let (full, ablation) = (arm("hg-dagger+mulligan"), arm("hg-dagger+mulligan-no-cf"));
    let episodes: Vec<_> =
        store.episodes().unwrap().into_iter().filter(|e| e.status == EpisodeStatus::Finished).collect();
    let count = |arm, purpose| episodes.iter().filter(|e| e.arm == arm && e.purpose == purpose).count();
    assert!(count(full, EpisodePurpose::Counterfactual) > 0, "the operator asked for no counterfactual demo");
    assert_eq!(count(ablation, EpisodePurpose::Counterfactual), 0);
    assert_eq!(count(ablation, EpisodePurpose::Collection), 2 * 3, "the budget of both rounds");
    for round in store.rounds().unwrap().into_iter().filter(|r| r.index > 0) {
        let plan = store.plans(round.id).unwrap().into_iter().find(|p| p.arm == Some(ablation)).unwrap();
        assert_eq!(plan.inputs["function"], "select_initial_states", "round {}", round.index);
        let reasons: Vec<&str> = plan.picks.iter().map(|p| p.pick.reason.as_str()).collect();
        assert!(reasons.iter().all(|r| ["promoted-failure", "coverage-fill"].contains(r)), "{reasons:?}");
    }
}

#[test]
fn bad_configurations_exit_2_naming_the_field() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("c");
    for (from, to, field) in [
        ("rounds = 2", "rounds = 0", "rounds"),
        ("\"hg-dagger\",", "\"dagger\",", "arms[0]"),
        ("best_of_n = 4", "best_of_n = -1", "best_of_n"),
        ("task = \"square-broad\"", "task = \"no-such-task\"", "task"),
    ] {
        let path = tmp.path().join("bad.toml");
        std::fs::write(&path, TINY.replace(from, to)).unwrap();
        let out = command(&["campaign", "new", "--dir", dir.to_str().unwrap(), "--config", path.to_str().unwrap()])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{field}: {err}");
        assert!(err.contains(field) && err.lines().count() == 1, "{field}: {err}");
        assert!(!dir.join("campaign.sqlite").exists());
    }
    // The user's own campaign.toml in the folder is not written over by the embedded defaults.
    let own = tmp.path().join("own");
    std::fs::create_dir_all(&own).unwrap();
    std::fs::write(own.join("campaign.toml"), TINY).unwrap();
    let out = command(&["campaign", "new", "--dir", own.to_str().unwrap()]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("already has a campaign.toml") && err.contains("--config"), "{err}");
    assert_eq!(std::fs::read_to_string(own.join("campaign.toml")).unwrap(), TINY);
    assert!(!own.join("campaign.sqlite").exists());
    // With --config naming it, the same folder makes the campaign.
    let cfg = own.join("campaign.toml");
    ok(command(&["campaign", "new", "--dir", own.to_str().unwrap(), "--config", cfg.to_str().unwrap()])
        .output()
        .unwrap());
    assert!(own.join("campaign.sqlite").exists());
}

/// A crash part way through `campaign new` leaves no campaign (the store is made under another
/// name and renamed into place); the next `campaign new` replaces the leftover and makes the
/// whole campaign.
#[test]
fn a_campaign_is_created_whole_or_not_at_all() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("c");
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = tmp.path().join("c.toml");
    std::fs::write(&cfg, TINY).unwrap();
    // What a crash between two arms leaves: a partial store under its temporary name.
    std::fs::write(dir.join("campaign.sqlite.creating"), b"a store cut short").unwrap();
    let status = command(&["campaign", "status", "--dir", dir.to_str().unwrap()]).output().unwrap();
    assert!(!status.status.success(), "no campaign yet");
    ok(command(&["campaign", "new", "--dir", dir.to_str().unwrap(), "--config", cfg.to_str().unwrap()])
        .output()
        .unwrap());
    let left: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.file_name().to_string_lossy().into_owned()))
        .filter(|n| n.contains("creating"))
        .collect();
    assert!(left.is_empty(), "{left:?}");
    let store = mulligan_store::Store::open_read_only(dir.join("campaign.sqlite")).unwrap();
    let arms = store.arms().unwrap();
    assert_eq!(arms.len(), 1 + 5, "the base demonstrations and the five arms: {arms:?}");
}

#[test]
fn an_external_trainer_trains_every_arm_and_round_on_its_own_data() {
    let tmp = tempfile::tempdir().unwrap();
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let python =
        std::env::var_os("MULLIGAN_PYTHON").map(PathBuf::from).unwrap_or_else(|| root.join(".venv/bin/python"));
    let trainer = root.join("hosts/learn/tests/python/fake_trainer.py");
    let text = with_arms(r#"["hg-dagger", "hil-idql+mulligan"]"#).replace(
        "hidden = [32, 32]",
        &format!("hidden = [32, 32]\ncommand = \"'{}' '{}'\"", python.display(), trainer.display()),
    );
    let cfg = tmp.path().join("external.toml");
    std::fs::write(&cfg, &text).unwrap();
    let dir = tmp.path().join("campaign");
    let d = dir.to_str().unwrap();
    ok(command(&["campaign", "run", "--dir", d, "--config", cfg.to_str().unwrap(), "--progress", "quiet"])
        .output()
        .unwrap());
    let job = |name: &str| -> serde_json::Value {
        let path = dir.join("models/train").join(name).join("train.json");
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display())))
            .unwrap()
    };
    // Round 1: one run on the 3 demonstrations, with a critic (one arm reranks).
    let r1 = job("r1-shared");
    assert_eq!((r1["round"].as_u64(), r1["episodes"].as_u64()), (Some(1), Some(3)), "{r1}");
    assert!(r1["outputs"]["critic"].is_string(), "{r1}");
    // Round 2: per arm, on the demonstrations and that arm's own round-1 collection only.
    for (arm, critic) in [("r2-hg-dagger", false), ("r2-hil-idql-mulligan", true)] {
        let j = job(arm);
        assert_eq!(j["episodes"].as_u64(), Some(3 + 3 + 4), "{arm}: demos, its collection, its evaluation: {j}");
        assert_eq!(j["outputs"]["critic"].is_string(), critic, "{arm}: {j}");
        // What it wrote is what deployed.
        let written = std::fs::read(dir.join("models/train").join(arm).join("actor.onnx")).unwrap();
        assert_eq!(written, std::fs::read(dir.join("models").join(format!("{arm}-actor.onnx"))).unwrap(), "{arm}");
    }
    let status = ok(command(&["campaign", "status", "--dir", d]).output().unwrap());
    assert!(status.contains("round 2: hil-idql+mulligan") && status.contains("evaluation   4/4"), "{status}");
    trainer_soak(tmp.path(), &cfg, &fingerprint(&dir));

    // A trainer that fails stops the campaign with its output, exit status 1.
    let broken = text.replace(
        &format!("'{}'\"", trainer.display()),
        &format!("'{}' --break=mulligan.obs_dim=5\"", trainer.display()),
    );
    assert_ne!(broken, text);
    let cfg = tmp.path().join("broken.toml");
    std::fs::write(&cfg, &broken).unwrap();
    let out = command(&[
        "campaign",
        "run",
        "--dir",
        tmp.path().join("broken").to_str().unwrap(),
        "--config",
        cfg.to_str().unwrap(),
        "--progress",
        "quiet",
    ])
    .output()
    .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("model contract") && err.contains("actor.onnx"), "{err}");

    // A trainer whose models cannot act (NaN weights) stops the campaign at training, keeps no
    // model, and once fixed the same campaign resumes to the end.
    let flag = tmp.path().join("diverge");
    std::fs::write(&flag, "").unwrap();
    let nan = text.replace(
        &format!("'{}'\"", trainer.display()),
        &format!("'{}' '--nan-while={}'\"", trainer.display(), flag.display()),
    );
    let cfg = tmp.path().join("nan.toml");
    std::fs::write(&cfg, &nan).unwrap();
    let dir = tmp.path().join("nan");
    let run = || {
        command(&[
            "campaign",
            "run",
            "--dir",
            dir.to_str().unwrap(),
            "--config",
            cfg.to_str().unwrap(),
            "--progress",
            "quiet",
        ])
        .output()
        .unwrap()
    };
    let out = run();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("cannot act") && err.contains("were not kept"), "{err}");
    let kept: Vec<_> = std::fs::read_dir(dir.join("models"))
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.path().extension().is_some_and(|x| x == "onnx"))
        .collect();
    assert!(kept.is_empty(), "{kept:?}");
    std::fs::remove_file(&flag).unwrap();
    ok(command(&["campaign", "run", "--dir", dir.to_str().unwrap(), "--progress", "quiet"]).output().unwrap());
}

/// The SDK's example plugin (`plugins/examples/peg-row`, its own nut and peg sizes), installed
/// with `mulligan tasks install` into a folder of its own, runs a campaign round in the
/// simulator, which builds its objects from the placement: the operator's demonstrations
/// succeed, and the round trains, evaluates and collects. A task whose stages the simulator
/// does not report is refused before anything runs.
/// One round of the tiny configuration with one arm ran in `dir`: the budget's 3 demonstrations
/// all succeeded, then the evaluation and the collection; every episode finished, a report.
fn one_tiny_round_ran(dir: &Path) {
    let store = mulligan_store::Store::open_read_only(dir.join("campaign.sqlite")).unwrap();
    let episodes = store.episodes().unwrap();
    let demos: Vec<_> =
        episodes.iter().filter(|e| e.purpose == mulligan_core::episode::EpisodePurpose::Demo).collect::<Vec<_>>();
    assert_eq!(demos.len(), 3, "the budget's demonstrations");
    assert!(demos.iter().all(|e| e.finished.as_ref().is_some_and(|f| f.outcome.success)), "{demos:?}");
    assert_eq!(episodes.len(), 3 + 4 + 3, "{episodes:?}");
    assert!(episodes.iter().all(|e| e.finished.is_some()));
    assert!(dir.join("report/summary.json").is_file());
}

#[test]
fn the_sdk_example_plugin_installs_and_runs_a_round_in_the_simulator() {
    let tmp = tempfile::tempdir().unwrap();
    let plugins = tmp.path().join("plugins");
    let wasm = built("MULLIGAN_COMPONENTS", "components").join("example-peg-row.wasm");
    let p = plugins.to_str().unwrap();
    let installed = ok(command(&["tasks", "install", wasm.to_str().unwrap(), "--plugins", p]).output().unwrap());
    assert!(installed.starts_with("installed peg-row 0.1.0 into"), "{installed}");
    let cfg = tmp.path().join("peg-row.toml");
    let text = with_arms(r#"["hg-dagger+mulligan"]"#).replace("task = \"square-broad\"", "task = \"peg-row\"");
    std::fs::write(&cfg, text.replace("rounds = 2", "rounds = 1")).unwrap();
    let dir = tmp.path().join("c");
    let run = |dir: &Path, cfg: &Path| {
        command(&["campaign", "run", "--dir", dir.to_str().unwrap(), "--config", cfg.to_str().unwrap()])
            .args(["--progress", "quiet", "--plugins", p])
            .output()
            .unwrap()
    };
    ok(run(&dir, &cfg));
    one_tiny_round_ran(&dir);

    // The legacy test plugin's one stage is not what the simulator reports: refused, exit 2.
    let legacy = built("MULLIGAN_COMPONENTS", "components").join("test-legacy-task.wasm");
    ok(command(&["tasks", "install", legacy.to_str().unwrap(), "--plugins", p]).output().unwrap());
    let bad = tmp.path().join("legacy.toml");
    std::fs::write(&bad, TINY.replace("task = \"square-broad\"", "task = \"test-legacy\"")).unwrap();
    let out = run(&tmp.path().join("legacy"), &bad);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("task: unsupported task") && err.contains("[\"grasp\", \"insert\"]"), "{err}");
}

/// `[sim] arm = "panda"` (#18): a round of SQUARE-NARROW on the Panda under `OSC_POSE`, the
/// expert's demonstrations all complete; a missing robosuite or an unknown arm is refused
/// before any episode, exit 2, naming `sim.arm`.
#[test]
fn a_short_campaign_runs_on_the_panda() {
    let tmp = tempfile::tempdir().unwrap();
    let text = with_arms(r#"["hg-dagger+mulligan"]"#)
        .replace("task = \"square-broad\"", "task = \"square-narrow\"")
        .replace("rounds = 2", "rounds = 1")
        .replace("horizon_steps = 120", "horizon_steps = 250");
    let cfg = tmp.path().join("panda.toml");
    std::fs::write(&cfg, format!("{text}\n[sim]\narm = \"panda\"\n")).unwrap();
    let dir = tmp.path().join("c");
    let run = |dir: &Path, cfg: &Path| {
        let mut c = command(&["campaign", "run", "--dir", dir.to_str().unwrap(), "--config", cfg.to_str().unwrap()]);
        c.args(["--progress", "quiet"]);
        c
    };
    ok(run(&dir, &cfg).output().unwrap());
    one_tiny_round_ran(&dir);

    let out = run(&tmp.path().join("none"), &cfg).env("MULLIGAN_ROBOSUITE_ASSETS", tmp.path()).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("sim.arm") && err.contains("robots/panda/robot.xml"), "{err}");
    // The configuration was valid, so the campaign exists (a run with the files resumes it), but
    // no episode ran.
    let none = mulligan_store::Store::open_read_only(tmp.path().join("none/campaign.sqlite")).unwrap();
    assert!(none.episodes().unwrap().is_empty());
    let bad = tmp.path().join("bad.toml");
    std::fs::write(&bad, format!("{text}\n[sim]\narm = \"ur5\"\n")).unwrap();
    let out = run(&tmp.path().join("bad"), &bad).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("sim.arm"), "{err}");
}

/// `robot = "external"` through the Python client (`mulligan_planner.campaign`): the lab's code
/// (`support/external_client.py`) answers every episode the campaign offers with the recording
/// and outcome the same campaign gave that episode on the native simulator. The plans, the
/// blinding, the models and the report come out the same; bad reports are refused naming the
/// field, and change nothing.
#[test]
fn an_external_robot_through_the_python_client_gives_the_native_campaign() {
    let tmp = tempfile::tempdir().unwrap();
    let native = tmp.path().join("native");
    ok(command(&[
        "campaign",
        "run",
        "--dir",
        native.to_str().unwrap(),
        "--config",
        config(tmp.path()).to_str().unwrap(),
    ])
    .args(["--progress", "quiet"])
    .output()
    .unwrap());
    // The answers: each finished native episode in order, its state, recording and outcome.
    let store = mulligan_store::Store::open_read_only(native.join("campaign.sqlite")).unwrap();
    let stages = ["grasp", "insert"];
    let answers: Vec<serde_json::Value> = store
        .episodes()
        .unwrap()
        .into_iter()
        .map(|e| {
            let o = e.finished.expect("finished").outcome;
            serde_json::json!({
                "state": e.initial_state,
                "mcap": e.mcap_path,
                "success": o.success,
                "failed_stage": o.failed_stage.map(|s| stages.iter().position(|n| *n == s).expect("a stage")),
                "duration_s": o.duration_s,
            })
        })
        .collect();
    let answers_path = tmp.path().join("answers.json");
    std::fs::write(&answers_path, serde_json::to_string(&answers).unwrap()).unwrap();

    let external = tmp.path().join("external");
    let client = |api: &str| {
        Command::new(python())
            .arg(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/support/external_client.py"))
            .args([api, answers_path.to_str().unwrap()])
            .output()
            .unwrap()
    };
    let client = external_campaign(tmp.path(), &external, client);
    let said: serde_json::Value = serde_json::from_slice(&client.stdout).unwrap();
    assert_eq!(said["episodes"], answers.len(), "{said}");
    assert_eq!(said["refused"], serde_json::json!(["id", "failed_stage", "duration_s", "recording"]), "{said}");
    assert!(said["models"].as_u64().unwrap() > 0 && !said["labels"].as_array().unwrap().is_empty(), "{said}");

    assert_eq!(fingerprint(&external), fingerprint(&native), "plans and results");
    let keys = |dir: &Path| {
        let s = mulligan_store::Store::open_read_only(dir.join("campaign.sqlite")).unwrap();
        let rounds = s.rounds().unwrap();
        let blocks: Vec<_> =
            rounds.iter().flat_map(|r| s.evaluation_blocks(r.id).unwrap()).map(|b| (b.index, b.keys)).collect();
        let models: Vec<_> = rounds.iter().flat_map(|r| s.model_versions(r.id).unwrap()).map(|m| m.sha256).collect();
        (blocks, models)
    };
    assert_eq!(keys(&external), keys(&native), "blinding keys and models");
}

/// `[[sim.cameras]]`: the simulator renders its cameras at every step, every episode records
/// them (`/camera/NAME/image_raw`, a frame at the reset and one per step), and `mulligan export
/// lerobot` makes them the dataset's videos, checked frame by frame against the recordings
/// (`tests/python/read_lerobot.py`); a camera the simulator lacks exits 2 naming it.
#[test]
fn the_simulators_cameras_are_recorded_and_exported_as_video() {
    let tmp = tempfile::tempdir().unwrap();
    let small =
        with_arms(r#"["hg-dagger"]"#).replace("rounds = 2", "rounds = 1").replace("evaluation = 4", "evaluation = 2");
    let cameras = "\n[[sim.cameras]]\nname = \"agentview\"\nwidth = 84\nheight = 84\n\n[[sim.cameras]]\nname = \"eye_in_hand\"\nwidth = 64\nheight = 64\n";
    let cfg = tmp.path().join("cameras.toml");
    std::fs::write(&cfg, format!("{small}{cameras}")).unwrap();
    let dir = tmp.path().join("cameras");
    let d = dir.to_str().unwrap();
    ok(command(&["campaign", "run", "--dir", d, "--config", cfg.to_str().unwrap(), "--progress", "quiet"])
        .output()
        .unwrap());
    let store = mulligan_store::Store::open_read_only(dir.join("campaign.sqlite")).unwrap();
    let episodes: Vec<_> = store.episodes().unwrap().into_iter().filter(|e| e.finished.is_some()).collect();
    assert!(episodes.len() >= 3 + 2 + 3, "{} episodes", episodes.len());
    for e in &episodes {
        let counts = mulligan_store::dataset::recording(&store, e).unwrap().unwrap().topic_counts().unwrap();
        let frames = e.finished.as_ref().unwrap().outcome.frames;
        for camera in ["agentview", "eye_in_hand"] {
            assert_eq!(
                counts.get(&format!("/camera/{camera}/image_raw")),
                Some(&(frames + 1)),
                "episode {}: {counts:?}",
                e.id.0
            );
        }
    }
    let out = tmp.path().join("dataset");
    let export = command(&["export", "lerobot", "--dir", d, "--out", out.to_str().unwrap()]).output().unwrap();
    assert!(export.status.success(), "{}", String::from_utf8_lossy(&export.stderr));
    assert!(String::from_utf8_lossy(&export.stderr).contains("cameras as av1 video: agentview, eye_in_hand"));
    let check = Command::new(python())
        .arg(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/python/read_lerobot.py"))
        .arg(&out)
        .arg(dir.join("campaign.sqlite"))
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&check.stdout);
    assert!(check.status.success(), "{said}{}", String::from_utf8_lossy(&check.stderr));
    let total: u64 = episodes.iter().map(|e| e.finished.as_ref().unwrap().outcome.frames).sum();
    assert!(said.contains(&format!("\"camera_frames\": {}", 2 * total)), "{said}");
    // A camera the simulator lacks: exit 2, naming it, before any episode.
    std::fs::write(&cfg, format!("{small}{}", cameras.replace("eye_in_hand", "birdseye"))).unwrap();
    let bad = tmp.path().join("bad");
    let o = command(&["campaign", "run", "--dir", bad.to_str().unwrap(), "--config", cfg.to_str().unwrap()])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.code() == Some(2) && err.contains("sim.cameras[1]") && err.contains("birdseye"), "{err}");
}

/// A policy that sees (model contract 2): the external trainer writes models that take the two
/// simulated cameras (one resized, one centre-cropped) and the gripper's proprioception by name,
/// no object poses; the campaign deploys them, feeds them the rendered frames and reranks in
/// round 2. A model taking a camera the simulator does not render stops the campaign naming it.
#[test]
fn a_policy_seeing_cameras_and_proprioception_alone_runs_and_reranks() {
    let tmp = tempfile::tempdir().unwrap();
    let trainer = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../hosts/learn/tests/python/fake_trainer.py");
    let seeing = "--cameras=agentview:32x32:resize,eye_in_hand:24x24:center_crop --proprio";
    let text = with_arms(r#"["hil-idql+mulligan"]"#).replace("evaluation = 4", "evaluation = 2").replace(
        "hidden = [32, 32]",
        &format!("hidden = [32, 32]\ncommand = \"'{}' '{}' {seeing}\"", python().display(), trainer.display()),
    );
    let cameras = "\n[[sim.cameras]]\nname = \"agentview\"\nwidth = 48\nheight = 48\n\n[[sim.cameras]]\nname = \"eye_in_hand\"\nwidth = 32\nheight = 32\n";
    let cfg = tmp.path().join("seeing.toml");
    std::fs::write(&cfg, format!("{text}{cameras}")).unwrap();
    let dir = tmp.path().join("seeing");
    let d = dir.to_str().unwrap();
    ok(command(&["campaign", "run", "--dir", d, "--config", cfg.to_str().unwrap(), "--progress", "quiet"])
        .output()
        .unwrap());
    let actor = std::fs::read(dir.join("models/r2-hil-idql-mulligan-actor.onnx")).unwrap();
    for needle in ["mulligan.cameras", "image.agentview", "image.eye_in_hand", "mulligan.obs_layout"] {
        assert!(actor.windows(needle.len()).any(|w| w == needle.as_bytes()), "the actor lacks {needle}");
    }
    let store = mulligan_store::Store::open_read_only(dir.join("campaign.sqlite")).unwrap();
    policy_queries_rerank_in_round_2(&store);
    // Without the wrist camera in the simulator, the first episode the policy drives stops.
    std::fs::write(&cfg, format!("{text}{}", &cameras[..cameras.rfind("[[sim.cameras]]").unwrap()])).unwrap();
    let bad = tmp.path().join("blind");
    let o = command(&["campaign", "run", "--dir", bad.to_str().unwrap(), "--config", cfg.to_str().unwrap()])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.code() == Some(2) && err.contains("camera `eye_in_hand`"), "{}: {err}", o.status);
}

/// The built-in trainer's networks see (`[[train.cameras]]`, `train.obs`): a campaign whose actor
/// and critic take the two rendered cameras through their convolutional encoders and the
/// proprioception by name, no object poses, trains, deploys and reranks them (N = 4 in round
/// 2); every recording's header names the observation's values. A camera the simulator does not
/// render, or a value its observation lacks, is refused before any episode, naming the field.
#[test]
fn the_built_in_trainer_learns_from_the_cameras_and_proprioception_alone() {
    let tmp = tempfile::tempdir().unwrap();
    let proprio = r#"["ee.x", "ee.y", "ee.z", "ee.qw", "ee.qx", "ee.qy", "ee.qz", "gripper.width", "gripper.command"]"#;
    let text = with_arms(r#"["hil-idql+mulligan"]"#)
        .replace("evaluation = 4", "evaluation = 2")
        .replace("hidden = [32, 32]", &format!("hidden = [32, 32]\nobs = {proprio}"));
    let seeing = "\n[[train.cameras]]\nname = \"agentview\"\nwidth = 24\nheight = 24\n\n[[train.cameras]]\nname = \"eye_in_hand\"\nwidth = 24\nheight = 24\nfit = \"exact\"\n";
    let cameras = "\n[sim]\n[[sim.cameras]]\nname = \"agentview\"\nwidth = 32\nheight = 32\n\n[[sim.cameras]]\nname = \"eye_in_hand\"\nwidth = 24\nheight = 24\n";
    let cfg = tmp.path().join("seeing.toml");
    std::fs::write(&cfg, format!("{text}{seeing}{cameras}")).unwrap();
    let dir = tmp.path().join("seeing");
    let d = dir.to_str().unwrap();
    ok(command(&["campaign", "run", "--dir", d, "--config", cfg.to_str().unwrap(), "--progress", "quiet"])
        .output()
        .unwrap());
    for model in ["actor", "critic"] {
        let bytes = std::fs::read(dir.join(format!("models/r2-hil-idql-mulligan-{model}.onnx"))).unwrap();
        let layout: Vec<String> = serde_json::from_str(proprio).unwrap();
        let layout = serde_json::to_string(&layout).unwrap();
        for needle in ["image.agentview", "image.eye_in_hand", "mulligan.obs_layout", &layout, "Conv"] {
            assert!(bytes.windows(needle.len()).any(|w| w == needle.as_bytes()), "the {model} lacks {needle}");
        }
    }
    let store = mulligan_store::Store::open_read_only(dir.join("campaign.sqlite")).unwrap();
    policy_queries_rerank_in_round_2(&store);
    for e in store.episodes().unwrap().into_iter().filter(|e| e.finished.is_some()) {
        let names = mulligan_store::dataset::recording(&store, &e).unwrap().unwrap().observation_layout().unwrap();
        assert!(names.len() > 9 && names[8] == "gripper.command", "episode {}: {names:?}", e.id.0);
    }
    // Refused before any episode: a camera the simulator does not render, a value it lacks.
    for (bad, field) in [
        (seeing.replace("\"eye_in_hand\"", "\"birdseye\""), "train.cameras[1].name"),
        (seeing.to_string(), "train.obs[1]"),
    ] {
        let text = if field == "train.obs[1]" { text.replace("\"ee.y\"", "\"ee.w\"") } else { text.clone() };
        std::fs::write(&cfg, format!("{text}{bad}{cameras}")).unwrap();
        let other = tmp.path().join(field);
        let o = command(&["campaign", "run", "--dir", other.to_str().unwrap(), "--config", cfg.to_str().unwrap()])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.code() == Some(2) && err.contains(field), "{}: {err}", o.status);
    }
}

/// Every policy query of the campaign in `store` is recorded with its best-of-N scores: none in
/// round 1, N = 4 in round 2, and both rounds have queries.
fn policy_queries_rerank_in_round_2(store: &mulligan_store::Store) {
    let rounds = store.rounds().unwrap();
    let mut queries = [0usize; 3];
    for e in store.episodes().unwrap().into_iter().filter(|e| e.finished.is_some()) {
        let rec = mulligan_store::dataset::recording(store, &e).unwrap().unwrap();
        let round = rounds.iter().find(|r| r.id == e.round).unwrap().index as usize;
        for m in rec.messages().unwrap() {
            if m.topic == "/mulligan/action_chunk" {
                let chunk: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
                let scores = chunk["bon_scores"].as_array().unwrap().len();
                assert_eq!(scores, if round == 2 { 4 } else { 0 }, "round {round}: {chunk}");
                queries[round] += 1;
            }
        }
    }
    assert!(queries[1] > 0 && queries[2] > 0, "policy queries per round: {queries:?}");
}

/// The venv's Python (`MULLIGAN_PYTHON`, else the project's `.venv`).
fn python() -> PathBuf {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    std::env::var_os("MULLIGAN_PYTHON").map(PathBuf::from).unwrap_or_else(|| root.join(".venv/bin/python"))
}

/// Runs the tiny campaign with `robot = "external"` in `dir`, its episodes run by `lab` (given
/// the episode API's address) until it completes; `lab`'s output, once both succeeded.
fn external_campaign(tmp: &Path, dir: &Path, lab: impl FnOnce(&str) -> Output) -> Output {
    let cfg = tmp.join(format!("{}.toml", dir.file_name().unwrap().to_string_lossy()));
    std::fs::write(&cfg, TINY.replace("robot = \"mujoco-sim\"", "robot = \"external\"")).unwrap();
    let mut run = command(&["campaign", "run", "--dir", dir.to_str().unwrap(), "--config", cfg.to_str().unwrap()])
        .args(["--progress", "json", "--console", "127.0.0.1:0"])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(run.stderr.take().unwrap()).lines();
    let api = loop {
        let line = lines.next().expect("the campaign's announcement").unwrap();
        if let Ok(v) = serde_json::from_str::<serde_json::Value>(&line)
            && v["event"] == "console"
        {
            break v["api"].as_str().expect("the episode API's address").trim_end_matches("/v1/").to_owned();
        }
    };
    let drain = std::thread::spawn(move || lines.map_while(Result::ok).collect::<Vec<_>>().join("\n"));
    let out = lab(&api);
    if !out.status.success() {
        let _ = run.kill();
    }
    let status = run.wait().unwrap();
    let log = drain.join().unwrap();
    assert!(out.status.success(), "the lab's code: {}\ncampaign: {log}", String::from_utf8_lossy(&out.stderr));
    assert!(status.success(), "campaign: {log}");
    out
}

/// The Python client's example (`hosts/python/examples/toy_robot.py`: a lab's own robot code,
/// with a toy robot in plain Python) runs the whole tiny campaign through the episode API: every
/// episode it is offered is recorded from its upload, trained on and reported.
#[test]
fn the_python_clients_example_runs_a_whole_campaign() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("toy");
    let example = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../python/examples/toy_robot.py");
    let out =
        external_campaign(tmp.path(), &dir, |api| Command::new(python()).arg(&example).arg(api).output().unwrap());
    let said: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let episodes = |key: &str| said[key]["episodes"].as_u64().unwrap_or(0);
    assert_eq!(episodes("round 0 demo"), 3, "{said}");
    // Per round: 5 arms evaluated on 4 states, and 5 collections of 3 (the autonomous arm's
    // are run hands off, so the lab is told `evaluation`; no counterfactual was asked for).
    for round in [1, 2] {
        let total = episodes(&format!("round {round} evaluation")) + episodes(&format!("round {round} collection"));
        assert_eq!(total, 5 * 4 + 5 * 3, "round {round}: {said}");
    }
    let status = ok(command(&["campaign", "status", "--dir", dir.to_str().unwrap()]).output().unwrap());
    assert!(status.contains("round 2: hil-idql+mulligan") && status.contains("evaluation   4/4"), "{status}");
    // Every episode was recorded from the toy's upload (its 7 observation values), with frames.
    let store = mulligan_store::Store::open_read_only(dir.join("campaign.sqlite")).unwrap();
    for e in store.episodes().unwrap().iter().filter(|e| e.status == mulligan_store::store::EpisodeStatus::Finished) {
        let frames = mulligan_store::dataset::episode_frames(&store, e).unwrap();
        assert!(!frames.is_empty() && frames.iter().all(|f| f.observation.len() == 7), "episode {}", e.id.0);
    }
    assert!(dir.join("report/index.html").exists());
}

/// `mulligan export lerobot` of a finished campaign: the dataset's every frame equals the
/// campaign's recordings, checked by `tests/python/read_lerobot.py` (pyarrow, pandas and the
/// `mcap` reader; `cargo xtask test-interop` runs the same check through the real `lerobot`)
/// and read back by `mulligan_lerobot::read` against the store's frames; bad options exit 2
/// naming them and write nothing.
fn exports_as_a_lerobot_dataset(tmp: &Path, campaign: &Path) {
    let out = tmp.join("lerobot");
    let export = |extra: &[&str]| {
        command(&["export", "lerobot", "--dir", campaign.to_str().unwrap(), "--out", out.to_str().unwrap()])
            .args(extra)
            .output()
            .unwrap()
    };
    for (args, field) in [
        (&["--arm", "nobody"][..], "--arm"),
        (&["--rounds", "2-1"][..], "--rounds"),
        (&["--purpose", "lunch"][..], "--purpose"),
        (&["--fps", "0"][..], "--fps"),
        (&["--episodes", "3,x"][..], "--episodes"),
        (&["--episodes", "99999"][..], "--episodes"),
        (&["--purpose", "counterfactual", "--rounds", "0"][..], "--dir: no finished episode"),
    ] {
        let o = export(args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.code() == Some(2) && err.contains(field) && err.lines().count() == 1, "{args:?}: {err}");
        assert!(!out.exists());
    }
    let said = String::from_utf8_lossy(&export(&[]).stderr).into_owned();
    assert!(said.contains("episodes") && said.contains("at 20 fps"), "{said}");
    let again = export(&[]);
    assert_eq!(again.status.code(), Some(2), "an existing dataset is not written over");
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let python =
        std::env::var_os("MULLIGAN_PYTHON").map(PathBuf::from).unwrap_or_else(|| root.join(".venv/bin/python"));
    let db = campaign.join("campaign.sqlite");
    let check = Command::new(python)
        .arg(root.join("tests/python/read_lerobot.py"))
        .args([out.as_os_str(), db.as_os_str()])
        .output()
        .unwrap();
    assert!(check.status.success(), "{}", String::from_utf8_lossy(&check.stderr));
    let counts: serde_json::Value = serde_json::from_slice(&check.stdout).unwrap();
    assert_eq!(counts["state_names"], true, "info.json names the state's values: {counts}");
    // Read back in Rust: every episode's frames, sources, observations and actions exactly.
    let store = mulligan_store::Store::open_read_only(&db).unwrap();
    let (fps, read) = mulligan_lerobot::read(&out).unwrap();
    let recorded: Vec<_> = store
        .episodes()
        .unwrap()
        .iter()
        .map(|e| mulligan_store::dataset::episode_frames(&store, e).unwrap())
        .filter(|f| !f.is_empty())
        .collect();
    assert_eq!((fps, read.len(), counts["episodes"].as_u64().unwrap() as usize), (20, recorded.len(), recorded.len()));
    for (got, want) in read.iter().zip(&recorded) {
        let want: Vec<_> = want.iter().map(|f| (f.source, f.observation.clone(), f.action.clone())).collect();
        let same = got.frames.len() == want.len()
            && got.frames.iter().zip(&want).all(|(g, w)| {
                g.0 == w.0 && g.2 == w.2 && g.1.iter().zip(&w.1).all(|(a, b)| a == b || (a.is_nan() && b.is_nan()))
            });
        assert!(same, "episode {}", got.index);
    }
    // Two episodes by id (what an external trainer's data manifest lists): just those.
    let ids: Vec<String> = store
        .episodes()
        .unwrap()
        .iter()
        .filter(|e| e.finished.is_some())
        .skip(1)
        .step_by(3)
        .take(2)
        .map(|e| e.id.0.to_string())
        .collect();
    let two = tmp.join("two-episodes");
    let o = command(&["export", "lerobot", "--dir", campaign.to_str().unwrap(), "--out", two.to_str().unwrap()])
        .args(["--episodes", &ids.join(",")])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(mulligan_lerobot::read(&two).unwrap().1.len(), 2, "--episodes {}", ids.join(","));
}

/// Round trip: the straight campaign's round-0 demonstrations exported as a LeRobot dataset and
/// imported into a new campaign of the same configuration are the same episodes (frames,
/// sources, initial states, outcomes, stage records), and the new campaign run from there ends
/// where the straight one did. A map naming a missing episode, a pick whose state is not the
/// episode's, and a pick already demonstrated are refused naming the field, and record nothing.
fn a_lerobot_export_imports_back_and_the_campaign_goes_on(tmp: &Path, straight: &Path) {
    let demos = tmp.join("demos");
    let s = straight.to_str().unwrap();
    ok(command(&["export", "lerobot", "--dir", s, "--out", demos.to_str().unwrap(), "--purpose", "demo"])
        .args(["--rounds", "0"])
        .output()
        .unwrap());
    let imported = tmp.join("imported");
    let (i, d) = (imported.to_str().unwrap(), demos.to_str().unwrap());
    ok(command(&["campaign", "new", "--dir", i, "--config", config(tmp).to_str().unwrap()]).output().unwrap());
    let import =
        |extra: &[&str]| command(&["import", "lerobot", "--dir", i, "--dataset", d]).args(extra).output().unwrap();
    for (map, field) in [
        (r#"[{"episode": 9, "pick": 0}]"#, "--map[0].episode"),
        (r#"[{"episode": 0, "pick": 7}]"#, "--map[0].pick: round 0 has 3 picks"),
        (r#"[{"episode": 0, "pick": 1}]"#, "--map[0].pick: dataset episode 0 starts at"),
        (r#"[{"episode": 0, "pick": 0}, {"episode": 1, "pick": 0}]"#, "--map[1].pick: pick 0 already has"),
        (r#"[{"episode": 0, "pick": 0, "extra": 1}]"#, "--map"),
    ] {
        let path = tmp.join("map.json");
        std::fs::write(&path, map).unwrap();
        let o = import(&["--map", path.to_str().unwrap()]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.code() == Some(2) && err.contains(field), "{map}: {err}");
    }
    let said = ok_err(import(&[]));
    assert!(said.contains("imported 3 episode(s)") && said.contains("[0, 1, 2]"), "{said}");
    let again = import(&[]);
    assert!(String::from_utf8_lossy(&again.stderr).contains("already has a demonstration"), "imported twice");
    let demo_episodes = |dir: &Path| {
        let store = mulligan_store::Store::open_read_only(dir.join("campaign.sqlite")).unwrap();
        store
            .episodes()
            .unwrap()
            .into_iter()
            .filter(|e| e.purpose == mulligan_core::episode::EpisodePurpose::Demo)
            .map(|e| {
                let frames: Vec<_> = mulligan_store::dataset::episode_frames(&store, &e)
                    .unwrap()
                    .into_iter()
                    .map(|f| (f.source, f.observation.iter().map(|v| v.to_bits()).collect::<Vec<_>>(), f.action))
                    .collect();
                let stages = mulligan_store::dataset::stage_records(&std::fs::read(&e.mcap_path).unwrap()).unwrap();
                let o = e.finished.unwrap().outcome;
                (e.initial_state, o.success, o.failed_stage, o.duration_s.to_bits(), frames, stages)
            })
            .collect::<Vec<_>>()
    };
    let want = demo_episodes(straight);
    assert_eq!(want.len(), 3);
    assert!(demo_episodes(&imported) == want, "the imported demonstrations differ from the exported ones");
    ok(command(&["campaign", "run", "--dir", i, "--progress", "quiet"]).output().unwrap());
    assert_eq!(fingerprint(&imported), fingerprint(straight), "a campaign on imported demonstrations");
}

fn ok_err(out: Output) -> String {
    assert!(out.status.success(), "failed ({}): {}", out.status, String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stderr).into_owned()
}
