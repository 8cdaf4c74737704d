//! Campaign store: round trips, migrations, reopening, atomicity of rejected writes, validation
//! of corrupt rows, and marking in-flight episodes aborted on open.

use mulligan_core::episode::{EpisodeKind, EpisodePurpose};
use mulligan_store::schema::SCHEMA_VERSION;
use mulligan_store::store::{
    ArmId, EpisodeOutcome, EpisodeStatus, NewEpisode, NewPick, NewPlan, RoundId, Store, StoreError, canonical_sha256,
    sha256_hex,
};
use serde_json::json;

const SHA: &str = "0123456789abcdef0123456789abcdef0123456789abcdef0123456789abcdef";

/// Every row of every table, as text: compares database states.
fn dump(store: &Store) -> Vec<String> {
    let c = store.connection();
    let mut out = Vec::new();
    let tables: Vec<String> = {
        let mut s = c.prepare("SELECT name FROM sqlite_master WHERE type = 'table' ORDER BY name").unwrap();
        s.query_map([], |r| r.get(0)).unwrap().map(Result::unwrap).collect()
    };
    for t in tables {
        let mut s = c.prepare(&format!("SELECT * FROM {t} ORDER BY rowid")).unwrap();
        let n = s.column_count();
        let rows: Vec<String> = s
            .query_map([], |r| Ok((0..n).map(|i| format!("{:?}", r.get_ref(i).unwrap())).collect::<Vec<_>>().join("|")))
            .unwrap()
            .map(Result::unwrap)
            .collect();
        for r in rows {
            out.push(format!("{t}: {r}"));
        }
    }
    out
}

struct Fixture {
    _dir: tempfile::TempDir,
    path: std::path::PathBuf,
    store: Store,
    arms: [ArmId; 2],
    round: RoundId,
}

fn fixture() -> Fixture {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("campaign.sqlite");
    let mut store = Store::open(&path).unwrap();
    store.init_campaign("c1", "square_narrow", &json!({"b": 1, "a": [1.5, 2]})).unwrap();
    let a = store.add_arm("ours", "mulligan", &json!({})).unwrap();
    let b = store.add_arm("baseline", "random", &json!({"seed": 3})).unwrap();
    let round = store.add_round(0, "base demos").unwrap();
    Fixture { _dir: dir, path, store, arms: [a, b], round }
}

fn episode(f: &Fixture, purpose: EpisodePurpose, name: &str) -> NewEpisode {
    NewEpisode {
        round: f.round,
        arm: f.arms[0],
        purpose,
        pick: None,
        block: None,
        initial_state: json!({"x": 0.25, "y": -1.0}),
        mcap_path: format!("/episodes/{name}.mcap"),
    }
}

fn outcome(success: bool, frames: u64, human: u64) -> EpisodeOutcome {
    EpisodeOutcome {
        success,
        failed_stage: (!success).then(|| "grasp".to_owned()),
        score: Some(0.5),
        duration_s: 12.5,
        wall_duration_s: 14.0,
        frames,
        human_frames: human,
        interventions: u64::from(human > 0 && human < frames),
        mcap_sha256: SHA.to_owned(),
    }
}

#[test]
fn creates_schema_from_nothing_and_from_an_empty_file() {
    let dir = tempfile::tempdir().unwrap();
    let fresh = Store::open(dir.path().join("new.sqlite")).unwrap();
    assert_eq!(fresh.schema_version().unwrap(), i64::from(SCHEMA_VERSION));
    let empty = dir.path().join("empty.sqlite");
    std::fs::write(&empty, b"").unwrap();
    let store = Store::open(&empty).unwrap();
    assert_eq!(store.schema_version().unwrap(), i64::from(SCHEMA_VERSION));
    assert!(store.campaign().unwrap().is_none());
    let mode: String = store.connection().query_row("PRAGMA journal_mode", [], |r| r.get(0)).unwrap();
    assert_eq!(mode, "wal");
    let fk: i64 = store.connection().query_row("PRAGMA foreign_keys", [], |r| r.get(0)).unwrap();
    assert_eq!(fk, 1);
}

#[test]
fn a_file_that_is_not_a_database_is_a_typed_error() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("notes.txt");
    std::fs::write(&path, vec![b'x'; 4096]).unwrap();
    match Store::open(&path) {
        Err(e @ StoreError::Sqlite { .. }) => assert!(e.to_string().contains("notes.txt"), "{e}"),
        other => panic!("expected Sqlite, got {other:?}"),
    }
    assert_eq!(std::fs::read(&path).unwrap(), vec![b'x'; 4096], "the file is left alone");
}

#[test]
fn refuses_a_newer_schema() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("c.sqlite");
    drop(Store::open(&path).unwrap());
    let conn = rusqlite::Connection::open(&path).unwrap();
    conn.pragma_update(None, "user_version", SCHEMA_VERSION + 1).unwrap();
    drop(conn);
    match Store::open(&path) {
        Err(StoreError::TooNew { found, supported, .. }) => {
            assert_eq!(found, i64::from(SCHEMA_VERSION + 1));
            assert_eq!(supported, SCHEMA_VERSION);
        }
        other => panic!("expected TooNew, got {other:?}"),
    }
}

#[test]
fn round_trips_everything_across_a_reopen() {
    let mut f = fixture();
    let [a, b] = f.arms;
    let inputs = json!({"seed": 7, "budget": 3, "space": {"lo": [0, 0], "hi": [1, 1]}});
    let plan = NewPlan {
        round: f.round,
        arm: Some(a),
        purpose: EpisodePurpose::Collection,
        inputs: inputs.clone(),
        picks: vec![
            NewPick {
                reason: "coverage".into(),
                candidate_index: Some(4),
                evaluation_index: None,
                initial_state: json!([0.1, 0.2]),
            },
            NewPick {
                reason: "failure".into(),
                candidate_index: Some(9),
                evaluation_index: None,
                initial_state: json!([0.3, 0.4]),
            },
        ],
    };
    let (plan_id, picks) = f.store.add_plan(&plan).unwrap();
    let eval_plan = NewPlan {
        round: f.round,
        arm: None,
        purpose: EpisodePurpose::Evaluation,
        inputs: json!({"n": 1}),
        picks: vec![NewPick {
            reason: "evaluation".into(),
            candidate_index: None,
            evaluation_index: Some(0),
            initial_state: json!([0.5, 0.5]),
        }],
    };
    let (eval_id, eval_picks) = f.store.add_plan(&eval_plan).unwrap();
    let block = f.store.add_evaluation_block(f.round, Some(eval_id), 0, &[(a, "A"), (b, "B")]).unwrap();
    let mv = f.store.add_model_version(f.round, a, "ours-r0", "/models/ours-r0.onnx", SHA).unwrap();

    let mut e1 = episode(&f, EpisodePurpose::Collection, "e1");
    e1.pick = Some(picks[1]);
    let id1 = f.store.begin_episode(&e1).unwrap();
    assert_eq!(f.store.finish_episode(id1, &outcome(true, 10, 4)).unwrap(), EpisodeKind::Correction);
    let mut e2 = episode(&f, EpisodePurpose::Evaluation, "e2");
    e2.arm = b;
    e2.block = Some(block);
    e2.pick = Some(eval_picks[0]);
    let id2 = f.store.begin_episode(&e2).unwrap();
    assert_eq!(f.store.finish_episode(id2, &outcome(false, 8, 0)).unwrap(), EpisodeKind::Evaluation);
    let id3 = f.store.begin_episode(&episode(&f, EpisodePurpose::Demo, "e3")).unwrap();
    f.store.abort_episode(id3, "operator stopped").unwrap();

    let before = dump(&f.store);
    drop(f.store);
    let store = Store::open(&f.path).unwrap();
    assert!(store.aborted_on_open().is_empty());
    assert_eq!(dump(&store), before, "reopening changes nothing");

    let c = store.campaign().unwrap().unwrap();
    assert_eq!((c.name.as_str(), c.task.as_str()), ("c1", "square_narrow"));
    assert_eq!(c.config, json!({"a": [1.5, 2], "b": 1}));
    let arms = store.arms().unwrap();
    assert_eq!(arms.iter().map(|x| (x.id, x.name.as_str())).collect::<Vec<_>>(), [(a, "ours"), (b, "baseline")]);
    assert_eq!(arms[1].config, json!({"seed": 3}));
    let rounds = store.rounds().unwrap();
    assert_eq!((rounds.len(), rounds[0].index, rounds[0].note.as_str()), (1, 0, "base demos"));

    let p = store.plan(plan_id).unwrap();
    assert_eq!((p.round, p.arm, p.purpose), (f.round, Some(a), EpisodePurpose::Collection));
    assert_eq!(p.inputs, inputs);
    assert_eq!(p.inputs_sha256, canonical_sha256(&inputs));
    assert_eq!(p.picks.iter().map(|x| x.pick.clone()).collect::<Vec<_>>(), plan.picks);
    assert_eq!(p.picks.iter().map(|x| x.id).collect::<Vec<_>>(), picks);
    assert_eq!(store.plans(f.round).unwrap().len(), 2);

    let blocks = store.evaluation_blocks(f.round).unwrap();
    assert_eq!(blocks.len(), 1);
    assert_eq!(blocks[0].plan, Some(eval_id));
    assert_eq!(blocks[0].keys, [(a, "A".to_owned()), (b, "B".to_owned())]);
    let mvs = store.model_versions(f.round).unwrap();
    assert_eq!((mvs[0].id, mvs[0].arm, mvs[0].sha256.as_str()), (mv, a, SHA));

    let eps = store.episodes().unwrap();
    assert_eq!(eps.len(), 3);
    assert_eq!(eps[0].status, EpisodeStatus::Finished);
    assert_eq!(eps[0].pick, Some(picks[1]));
    assert_eq!(eps[0].initial_state, json!({"x": 0.25, "y": -1.0}));
    let fin = eps[0].finished.as_ref().unwrap();
    assert_eq!(fin.kind, EpisodeKind::Correction);
    assert_eq!(fin.outcome, outcome(true, 10, 4));
    assert_eq!(eps[1].blinded_label.as_deref(), Some("B"));
    assert_eq!(eps[1].block, Some(block));
    assert_eq!(eps[1].finished.as_ref().unwrap().outcome.failed_stage.as_deref(), Some("grasp"));
    assert_eq!(eps[2].status, EpisodeStatus::Aborted);
    assert_eq!(eps[2].abort_reason.as_deref(), Some("operator stopped"));
    assert!(eps[2].finished.is_none() && eps[2].ended_at_ms.is_some());
    assert_eq!(store.episode(id2).unwrap(), eps[1]);
}

#[test]
fn canonical_hash_ignores_key_order() {
    let x: serde_json::Value = serde_json::from_str(r#"{"b": [1, 2.5], "a": {"z": 1, "y": null}}"#).unwrap();
    let y: serde_json::Value = serde_json::from_str(r#"{"a": {"y": null, "z": 1}, "b": [1, 2.5]}"#).unwrap();
    assert_eq!(canonical_sha256(&x), canonical_sha256(&y));
    assert_eq!(canonical_sha256(&x), sha256_hex(br#"{"a":{"y":null,"z":1},"b":[1,2.5]}"#));
    // Known vector: sha256("abc").
    assert_eq!(sha256_hex(b"abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
}

#[test]
fn rejected_writes_leave_the_database_unchanged() {
    let mut f = fixture();
    let [a, b] = f.arms;
    let before = dump(&f.store);

    // A plan whose second pick is rejected by a CHECK (after the plan row and first pick).
    let bad_plan = NewPlan {
        round: f.round,
        arm: Some(a),
        purpose: EpisodePurpose::Collection,
        inputs: json!({}),
        picks: vec![
            NewPick {
                reason: "coverage".into(),
                candidate_index: Some(1),
                evaluation_index: None,
                initial_state: json!(1),
            },
            NewPick {
                reason: "coverage".into(),
                candidate_index: Some(u64::MAX),
                evaluation_index: None,
                initial_state: json!(2),
            },
        ],
    };
    assert!(
        matches!(f.store.add_plan(&bad_plan), Err(StoreError::Invalid { field, .. }) if field == "picks[1].candidate_index")
    );
    // A plan for a round that does not exist: foreign key fails on the plan row.
    let mut orphan = bad_plan.clone();
    orphan.round = RoundId(999);
    orphan.picks.truncate(1);
    assert!(matches!(f.store.add_plan(&orphan), Err(StoreError::Sqlite { .. })));
    // An evaluation block whose second key is a duplicate label: block row + first key roll back.
    assert!(f.store.add_evaluation_block(f.round, None, 0, &[(a, "A"), (b, "A")]).is_err());
    // An evaluation block key for a missing arm.
    assert!(f.store.add_evaluation_block(f.round, None, 0, &[(a, "A"), (ArmId(77), "B")]).is_err());
    // An evaluation episode without a block; one in a block without a key for its arm.
    assert!(f.store.begin_episode(&episode(&f, EpisodePurpose::Evaluation, "x")).is_err());
    assert_eq!(dump(&f.store), before);

    // Outcomes that contradict the purpose are rejected and the row stays in flight.
    let id = f.store.begin_episode(&episode(&f, EpisodePurpose::Demo, "d")).unwrap();
    let in_flight = dump(&f.store);
    match f.store.finish_episode(id, &outcome(true, 10, 4)) {
        Err(StoreError::Invalid { field, .. }) => assert_eq!(field, "outcome.human_frames"),
        other => panic!("expected Invalid, got {other:?}"),
    }
    let mut bad_sha = outcome(true, 3, 3);
    bad_sha.mcap_sha256 = "XYZ".into();
    assert!(
        matches!(f.store.finish_episode(id, &bad_sha), Err(StoreError::Invalid { field, .. }) if field == "outcome.mcap_sha256")
    );
    let mut bad_dur = outcome(true, 3, 3);
    bad_dur.duration_s = f64::NAN;
    assert!(f.store.finish_episode(id, &bad_dur).is_err());
    assert_eq!(dump(&f.store), in_flight);
    // Finishing twice: the second is rejected.
    f.store.finish_episode(id, &outcome(true, 3, 3)).unwrap();
    let done = dump(&f.store);
    assert!(f.store.finish_episode(id, &outcome(true, 3, 3)).is_err());
    assert!(f.store.abort_episode(id, "late").is_err());
    // Duplicate MCAP path.
    assert!(f.store.begin_episode(&episode(&f, EpisodePurpose::Demo, "d")).is_err());
    assert!(f.store.init_campaign("again", "t", &json!({})).is_err());
    assert_eq!(dump(&f.store), done);
}

#[test]
fn in_flight_episodes_are_aborted_on_open() {
    let mut f = fixture();
    let e1 = f.store.begin_episode(&episode(&f, EpisodePurpose::Collection, "a")).unwrap();
    let e2 = f.store.begin_episode(&episode(&f, EpisodePurpose::Collection, "b")).unwrap();
    f.store.finish_episode(e2, &outcome(true, 5, 0)).unwrap();
    let e3 = f.store.begin_episode(&episode(&f, EpisodePurpose::Demo, "c")).unwrap();
    drop(f.store);
    let mut store = Store::open(&f.path).unwrap();
    assert_eq!(store.aborted_on_open(), [e1, e3]);
    let eps = store.episodes().unwrap();
    assert_eq!(
        eps.iter().map(|e| e.status).collect::<Vec<_>>(),
        [EpisodeStatus::Aborted, EpisodeStatus::Finished, EpisodeStatus::Aborted]
    );
    assert!(eps[0].abort_reason.as_deref().unwrap().contains("reopened"));
    assert!(store.mark_in_flight_aborted("again").unwrap().is_empty());
    drop(store);
    assert!(Store::open(&f.path).unwrap().aborted_on_open().is_empty());
}

/// Writes a value no CHECK would allow (bypassing them as another tool might) and expects a
/// typed error naming table, column and id.
fn corrupt(sql: &str, table: &str, column: &str, read: impl Fn(&Store) -> Result<(), StoreError>) {
    let f = fixture();
    let mut f = f;
    let id = f.store.begin_episode(&episode(&f, EpisodePurpose::Collection, "e")).unwrap();
    f.store.finish_episode(id, &outcome(true, 5, 0)).unwrap();
    let plan = NewPlan {
        round: f.round,
        arm: None,
        purpose: EpisodePurpose::Evaluation,
        inputs: json!({"k": 1}),
        picks: vec![NewPick {
            reason: "evaluation".into(),
            candidate_index: None,
            evaluation_index: Some(0),
            initial_state: json!(0),
        }],
    };
    f.store.add_plan(&plan).unwrap();
    let c = f.store.connection();
    c.pragma_update(None, "ignore_check_constraints", true).unwrap();
    c.execute_batch(sql).unwrap();
    match read(&f.store) {
        Err(StoreError::Corrupt { table: t, column: col, id: rid, reason }) => {
            assert_eq!((t, col), (table, column), "{reason}");
            assert_eq!(rid, 1, "{reason}");
        }
        other => panic!("expected Corrupt {table}.{column}, got {other:?}"),
    }
}

#[test]
fn corrupt_rows_are_typed_errors() {
    let eps = |s: &Store| s.episodes().map(drop);
    corrupt("UPDATE episodes SET initial_state_json = '{bad' WHERE id = 1", "episodes", "initial_state_json", eps);
    corrupt("UPDATE episodes SET status = 'running' WHERE id = 1", "episodes", "status", eps);
    corrupt("UPDATE episodes SET purpose = 'play' WHERE id = 1", "episodes", "purpose", eps);
    corrupt("UPDATE episodes SET kind = 'demo' WHERE id = 1", "episodes", "kind", eps);
    corrupt("UPDATE episodes SET mcap_sha256 = upper(mcap_sha256) WHERE id = 1", "episodes", "mcap_sha256", eps);
    corrupt("UPDATE episodes SET human_frames = -1 WHERE id = 1", "episodes", "human_frames", eps);
    corrupt("UPDATE episodes SET frames = NULL WHERE id = 1", "episodes", "frames", eps);
    corrupt("UPDATE episodes SET success = 2 WHERE id = 1", "episodes", "success", eps);
    corrupt("UPDATE episodes SET blinded_label = 'A' WHERE id = 1", "episodes", "blinded_label", eps);
    corrupt("UPDATE episodes SET human_frames = 9 WHERE id = 1", "episodes", "human_frames", eps);
    let plans = |s: &Store| s.plan(mulligan_store::store::PlanId(1)).map(drop);
    corrupt("UPDATE plans SET inputs_json = '{\"k\":2}' WHERE id = 1", "plans", "inputs_sha256", plans);
    corrupt("UPDATE picks SET reason = '' WHERE id = 1", "picks", "reason", plans);
    corrupt("UPDATE picks SET position = 3 WHERE id = 1", "picks", "position", plans);
    corrupt("UPDATE arms SET config_json = 'nope' WHERE id = 1", "arms", "config_json", |s| s.arms().map(drop));
    corrupt("UPDATE rounds SET idx = -4 WHERE id = 1", "rounds", "idx", |s| s.rounds().map(drop));
    let time = |s: &Store| s.time_spent().map(drop);
    let row = |activity: &str, seconds: &str| {
        format!("INSERT INTO time_spent VALUES (1, NULL, NULL, '{activity}', 'x', {seconds}, 0)")
    };
    corrupt(&row("napping", "1.0"), "time_spent", "activity", time);
    corrupt(&row("training", "-2.0"), "time_spent", "seconds", time);
}

#[test]
fn time_spent_is_kept_across_a_reopen_and_bad_durations_are_refused() {
    use mulligan_store::store::{Activity, TimeSpent};
    let mut f = fixture();
    let before = dump(&f.store);
    for bad in [f64::NAN, -1.0, f64::INFINITY] {
        let t = TimeSpent { round: None, arm: None, activity: Activity::Reports, what: "report".into(), seconds: bad };
        let e = f.store.add_time_spent(&t).unwrap_err().to_string();
        assert!(e.contains("time_spent.seconds"), "{e}");
    }
    let t = TimeSpent { round: None, arm: None, activity: Activity::Planning, what: String::new(), seconds: 1.0 };
    assert!(f.store.add_time_spent(&t).unwrap_err().to_string().contains("time_spent.what"));
    assert_eq!(dump(&f.store), before, "refused rows leave nothing");
    let rows = [
        TimeSpent { round: Some(f.round), arm: None, activity: Activity::Training, what: "actor".into(), seconds: 2.5 },
        TimeSpent {
            round: Some(f.round),
            arm: Some(f.arms[1]),
            activity: Activity::Episodes,
            what: "evaluation".into(),
            seconds: 0.0,
        },
    ];
    for r in &rows {
        f.store.add_time_spent(r).unwrap();
    }
    drop(f.store);
    let store = Store::open_read_only(&f.path).unwrap();
    assert_eq!(store.time_spent().unwrap(), rows);
    for a in Activity::ALL {
        assert_eq!(Activity::parse(a.as_str()), Some(a));
    }
}

#[test]
fn read_only_open_beside_the_writer_changes_nothing() {
    let mut f = fixture();
    let id = f.store.begin_episode(&episode(&f, EpisodePurpose::Collection, "live")).unwrap();
    let before = dump(&f.store);
    let mut reader = Store::open_read_only(&f.path).unwrap();
    assert!(reader.aborted_on_open().is_empty());
    assert_eq!(reader.episode(id).unwrap().status, EpisodeStatus::InFlight);
    assert!(matches!(reader.add_arm("x", "y", &json!({})), Err(StoreError::Sqlite { .. })));
    assert!(matches!(reader.mark_in_flight_aborted("no"), Err(StoreError::Sqlite { .. })));
    // The writer goes on; the reader sees its commits.
    f.store.finish_episode(id, &outcome(true, 5, 0)).unwrap();
    assert_eq!(reader.episode(id).unwrap().status, EpisodeStatus::Finished);
    assert_ne!(dump(&f.store), before);
    drop(reader);
    // A missing file is an error, not a new database.
    let missing = f.path.with_file_name("missing.sqlite");
    assert!(Store::open_read_only(&missing).is_err());
    assert!(!missing.exists());
    // An empty file is not a campaign store (not one "to migrate").
    let empty = f.path.with_file_name("empty.sqlite");
    std::fs::write(&empty, b"").unwrap();
    let e = Store::open_read_only(&empty).map(drop).expect_err("an empty file is refused").to_string();
    assert!(e.contains("is not a Mulligan campaign store") && !e.contains("migrate"), "{e}");
}
