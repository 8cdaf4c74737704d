//! D_h / D_all iterators over a campaign: membership, rewards, done/terminated, stages, and the
//! sha256 check of the episode files.

use mulligan_core::episode::{EpisodePurpose, FrameSource};
use mulligan_store::dataset::{DatasetError, d_all, d_h};
use mulligan_store::export::{ExportError, export};
use mulligan_store::recorder::StageEventKind;
use mulligan_store::store::{ArmId, EpisodeId, NewEpisode, RoundId};
use mulligan_store::{Outcome, Record, Recorder, RecorderOptions, Store};
use serde_json::json;

mod common;

struct Campaign {
    dir: tempfile::TempDir,
    store: Store,
    arm: ArmId,
    round: RoundId,
}

fn campaign() -> Campaign {
    let dir = tempfile::tempdir().unwrap();
    let mut store = Store::open(dir.path().join("campaign.sqlite")).unwrap();
    let arm = store.add_arm("ours", "mulligan", &json!({})).unwrap();
    let round = store.add_round(0, "").unwrap();
    Campaign { dir, store, arm, round }
}

/// Records an episode whose frame `i` has source `sources[i]`; stage `reach` entered at step 0,
/// `place` at step 2. Returns its id (finished unless `success` is None: then aborted).
fn episode(
    c: &mut Campaign,
    name: &str,
    purpose: EpisodePurpose,
    sources: &[FrameSource],
    success: Option<bool>,
) -> EpisodeId {
    let e = NewEpisode {
        round: c.round,
        arm: c.arm,
        purpose,
        pick: None,
        block: None,
        initial_state: json!([0]),
        mcap_path: c.dir.path().join(format!("{name}.mcap")).to_string_lossy().into_owned(),
    };
    let mut rec = Recorder::start(&mut c.store, &e, "t", "1", &RecorderOptions::default()).unwrap();
    for (i, &source) in sources.iter().enumerate() {
        let step = i as u64;
        for (at, stage) in [(0, "reach"), (2, "place")] {
            if step == at {
                rec.record(step, Record::Stage { step, stage: stage.into(), event: StageEventKind::Enter }).unwrap();
            }
        }
        rec.record(step, Record::Observation { step, values: vec![step as f64, f64::NAN] }).unwrap();
        rec.record(step, Record::Action { step, source, values: vec![-(step as f64)] }).unwrap();
    }
    let id = rec.episode();
    match success {
        Some(success) => {
            rec.finish(&mut c.store, &Outcome { success, failed_stage: None, score: None, duration_s: 1.0 }).unwrap();
        }
        None => rec.abort(&mut c.store, "test").unwrap(),
    }
    id
}

#[test]
fn d_all_and_d_h_follow_the_membership_rules() {
    use FrameSource::{Human as H, Policy as A};
    let mut c = campaign();
    let corr = episode(&mut c, "corr", EpisodePurpose::Collection, &[A, A, H, H], Some(true));
    let _failed_demo = episode(&mut c, "fdemo", EpisodePurpose::Demo, &[H, H, H], Some(false));
    let _aborted = episode(&mut c, "ab", EpisodePurpose::Demo, &[H, H], None);
    let demo = episode(&mut c, "demo", EpisodePurpose::Demo, &[H, H, H], Some(true));
    let _auto = episode(&mut c, "auto", EpisodePurpose::Collection, &[A, A], Some(true));

    let all: Vec<_> = d_all(&c.store).unwrap().collect::<Result<_, _>>().unwrap();
    assert_eq!(all.len(), 4 + 3 + 3 + 2, "aborted episodes contribute nothing");
    let h: Vec<_> = d_h(&c.store).unwrap().collect::<Result<_, _>>().unwrap();
    assert_eq!(
        h.iter().map(|f| (f.episode, f.step)).collect::<Vec<_>>(),
        [(corr, 2), (corr, 3), (demo, 0), (demo, 1), (demo, 2)]
    );
    assert!(h.iter().all(|f| f.source == H && f.in_d_h));

    let corr_frames: Vec<_> = all.iter().filter(|f| f.episode == corr).collect();
    assert_eq!(corr_frames.iter().map(|f| f.reward).collect::<Vec<_>>(), [0.0, 0.0, 0.0, 1.0]);
    assert_eq!(
        corr_frames.iter().map(|f| (f.done, f.terminated)).collect::<Vec<_>>(),
        [(false, false), (false, false), (false, false), (true, true)]
    );
    assert_eq!(
        corr_frames.iter().map(|f| f.stage.as_deref()).collect::<Vec<_>>(),
        [Some("reach"), Some("reach"), Some("place"), Some("place")]
    );
    assert_eq!(corr_frames[3].observation[0], 3.0);
    assert!(corr_frames[3].observation[1].is_nan(), "NaN is stored as null and read back as NaN");
    assert_eq!(corr_frames[3].action, [-3.0]);
    // A failed episode ends by truncation: done, not terminated, no reward.
    let failed: Vec<_> = all.iter().filter(|f| f.episode.0 == 2).collect();
    assert_eq!(
        failed.iter().map(|f| (f.reward, f.done, f.terminated)).collect::<Vec<_>>(),
        [(0.0, false, false), (0.0, false, false), (0.0, true, false)]
    );
}

#[test]
fn a_tampered_episode_file_is_an_error() {
    let mut c = campaign();
    let id = episode(&mut c, "e", EpisodePurpose::Demo, &[FrameSource::Human], Some(true));
    let path = c.store.episode(id).unwrap().mcap_path;
    let mut bytes = std::fs::read(&path).unwrap();
    let last = bytes.len() - 20;
    bytes[last] ^= 1;
    std::fs::write(&path, bytes).unwrap();
    let mut it = d_all(&c.store).unwrap();
    match it.next() {
        Some(Err(DatasetError::HashMismatch { episode, .. })) => assert_eq!(episode, id),
        other => panic!("expected HashMismatch, got {other:?}"),
    }
    assert!(it.next().is_none(), "the iterator stops after an error");
    std::fs::remove_file(&path).unwrap();
    assert!(matches!(d_h(&c.store).unwrap().next(), Some(Err(DatasetError::File { .. }))));
}

#[test]
fn export_is_read_by_numpy() {
    use FrameSource::{Human as H, Policy as A};
    let mut c = campaign();
    episode(&mut c, "corr", EpisodePurpose::Collection, &[A, A, H, H], Some(true));
    episode(&mut c, "fdemo", EpisodePurpose::Demo, &[H, H, H], Some(false));
    episode(&mut c, "ab", EpisodePurpose::Demo, &[H, H], None);
    episode(&mut c, "demo", EpisodePurpose::Demo, &[H, H, H], Some(true));
    let frames: Vec<_> = d_all(&c.store).unwrap().collect::<Result<_, _>>().unwrap();
    let expected: Vec<_> = frames
        .iter()
        .map(|f| {
            json!({"episode": f.episode.0, "step": f.step, "source": f.source.as_str(), "observation": f.observation,
                   "action": f.action, "reward": f.reward, "done": f.done, "terminated": f.terminated,
                   "stage": f.stage, "in_d_h": f.in_d_h})
        })
        .collect();
    let out = c.dir.path().join("export");
    let summary = export(&c.store, &out).unwrap();
    assert_eq!((summary.frames, summary.d_h_frames, summary.episodes), (10, 5, 3));
    assert!(matches!(export(&c.store, &out), Err(ExportError::Exists(_))));
    let expect_path = c.dir.path().join("expected.json");
    std::fs::write(&expect_path, serde_json::to_vec(&expected).unwrap()).unwrap();
    common::run_python("read_dataset.py", &[&out, &expect_path]);
    // Nothing but the export itself is left in the parent directory.
    let partial = std::fs::read_dir(c.dir.path())
        .unwrap()
        .filter_map(Result::ok)
        .any(|e| e.file_name().to_string_lossy().contains("partial"));
    assert!(!partial);
}

#[test]
fn export_rejects_ragged_vectors() {
    let mut c = campaign();
    episode(&mut c, "a", EpisodePurpose::Demo, &[FrameSource::Human], Some(true));
    let e = NewEpisode {
        round: c.round,
        arm: c.arm,
        purpose: EpisodePurpose::Demo,
        pick: None,
        block: None,
        initial_state: json!(0),
        mcap_path: c.dir.path().join("b.mcap").to_string_lossy().into_owned(),
    };
    let mut rec = Recorder::start(&mut c.store, &e, "t", "1", &RecorderOptions::default()).unwrap();
    rec.record(0, Record::Observation { step: 0, values: vec![1.0] }).unwrap();
    rec.record(0, Record::Action { step: 0, source: FrameSource::Human, values: vec![1.0, 2.0] }).unwrap();
    let id = rec.episode();
    rec.finish(&mut c.store, &Outcome { success: true, failed_stage: None, score: None, duration_s: 1.0 }).unwrap();
    let out = c.dir.path().join("export");
    match export(&c.store, &out) {
        Err(ExportError::Ragged { episode, step: 0, column: "observation", expected: 2, found: 1 }) => {
            assert_eq!(episode, id)
        }
        other => panic!("expected Ragged, got {other:?}"),
    }
    assert!(!out.exists());
    // The rows streamed before the error went to the partial directory, which is removed.
    let left: Vec<_> = std::fs::read_dir(c.dir.path())
        .unwrap()
        .filter_map(Result::ok)
        .filter(|e| e.file_name().to_string_lossy().contains("partial"))
        .collect();
    assert!(left.is_empty(), "{left:?}");
}

#[test]
fn an_empty_campaign_exports_empty_columns() {
    let c = campaign();
    let out = c.dir.path().join("export");
    assert_eq!(
        export(&c.store, &out).unwrap(),
        mulligan_store::export::ExportSummary { frames: 0, d_h_frames: 0, episodes: 0 }
    );
    let obs = std::fs::read(out.join("observation.npy")).unwrap();
    assert_eq!(obs.len(), 128);
    assert!(String::from_utf8_lossy(&obs).contains("'shape': (0, 0)"));
    let d_h = std::fs::read(out.join("d_h_index.npy")).unwrap();
    assert!(String::from_utf8_lossy(&d_h).contains("'shape': (0,)") && d_h.len() == 64 * (d_h.len() / 64));
    assert_eq!(std::fs::read_dir(&out).unwrap().count(), 12, "11 columns and the manifest, no spool");
}

/// The export is streamed row by row; its bytes are exactly those of the earlier in-memory
/// implementation (the sha256 of every file below was produced by it, at commit ec05ed9, from
/// this same fixture).
#[test]
fn export_bytes_match_the_in_memory_implementation() {
    use FrameSource::{Human as H, Policy as A};
    let mut c = campaign();
    episode(&mut c, "corr", EpisodePurpose::Collection, &[A, A, H, H], Some(true));
    episode(&mut c, "fdemo", EpisodePurpose::Demo, &[H, H, H], Some(false));
    episode(&mut c, "ab", EpisodePurpose::Demo, &[H, H], None);
    episode(&mut c, "demo", EpisodePurpose::Demo, &[H, H, H], Some(true));
    let long: Vec<FrameSource> = (0..1234).map(|i| if i % 3 == 0 { A } else { H }).collect();
    episode(&mut c, "long", EpisodePurpose::Collection, &long, Some(true));
    let out = c.dir.path().join("export");
    let summary = export(&c.store, &out).unwrap();
    assert_eq!((summary.frames, summary.episodes), (10 + 1234, 4));
    let mut got = Vec::new();
    let mut names: Vec<_> = std::fs::read_dir(&out).unwrap().map(|e| e.unwrap().file_name()).collect();
    names.sort();
    for name in names {
        let bytes = std::fs::read(out.join(&name)).unwrap();
        got.push(format!("{} {}", name.to_string_lossy(), mulligan_store::store::sha256_hex(&bytes)));
    }
    let want = GOLDEN_EXPORT.lines().map(str::trim).filter(|l| !l.is_empty()).collect::<Vec<_>>();
    assert_eq!(got, want, "got:\n{}", got.join("\n"));
}

const GOLDEN_EXPORT: &str = "
action.npy 75d34dc3110d6b1efe90f7388a4e821fbdb543defed0cfa47fa34031732ce90a
d_h_index.npy d44f2ffc17243472ddfc2fe694d7835b3f9cd5048e72dd213068ce006196422b
done.npy b552990d0a53b36df95a939f68ef670c64cd7f9162bf7bebca559a455e85fd44
episode.npy f8cc005517a5fb47a54670d210857049595251f565d223b0816a8381c309dce1
in_d_h.npy 164a579ab444f0b1c965f57a574798225352594266cc48d63c210555b112e667
manifest.json 79096130692d412e28e9f0c00fb120c2918737489bc12db313cf73843c295c2e
observation.npy 1bd7210c7830f7e45c312f278e3728670322b29cdbf0fd3118edc98730bf1853
reward.npy 52f10ff435864f04b67981f1ba52dfabb9bce29198b25cf3c5ca596f3de74ac9
source.npy 2d736c463548746eae406b7f8cd24deda765c34890c1088bb50124b03551220a
stage.npy 4b08568a5343d0ef8a5023c97c8dc3bb73fdf7093442ceb69314f51a9479e19d
step.npy f1a7ef9d25124f68842272df26fffe7d14ec8b761dfebd9c6762380dadcc3503
terminated.npy 8fd2ea806f97dc114985a9651146019778a71c898949357ed6c059cf7034bdde
";
