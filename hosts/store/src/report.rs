//! Text reports for the command line (`mulligan episodes`, `mulligan show EPISODE`, issue #5):
//! the binary only prints these strings.
//!
//! With `blind = true` an episode in an evaluation block shows its blinded label instead of its
//! arm (so an operator-facing listing does not unblind the evaluation).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::PathBuf;

use crate::recorder::file_sha256;
use crate::store::{Episode, EpisodeId, EpisodeStatus, Result, Store};

fn arm_column(ep: &Episode, arms: &BTreeMap<i64, String>, blind: bool) -> String {
    match (&ep.blinded_label, blind) {
        (Some(label), true) => format!("[{label}]"),
        _ => arms.get(&ep.arm.0).cloned().unwrap_or_else(|| format!("arm {}", ep.arm)),
    }
}

fn outcome_column(ep: &Episode) -> String {
    match (&ep.finished, ep.status) {
        (Some(f), _) if f.outcome.success => "success".into(),
        (Some(f), _) => match &f.outcome.failed_stage {
            Some(stage) => format!("failed at {stage}"),
            None => "failed".into(),
        },
        (None, EpisodeStatus::Aborted) => "-".into(),
        (None, _) => "…".into(),
    }
}

/// One line per episode, by id, under a header line.
pub fn episodes_table(store: &Store, blind: bool) -> Result<String> {
    let arms: BTreeMap<i64, String> = store.arms()?.into_iter().map(|a| (a.id.0, a.name)).collect();
    let rounds: BTreeMap<i64, u32> = store.rounds()?.into_iter().map(|r| (r.id.0, r.index)).collect();
    let mut rows = vec![[
        "id".to_owned(),
        "round".into(),
        "arm".into(),
        "purpose".into(),
        "kind".into(),
        "status".into(),
        "outcome".into(),
        "frames".into(),
        "human".into(),
        "interv".into(),
        "duration_s".into(),
    ]];
    for ep in store.episodes()? {
        let f = ep.finished.as_ref();
        let num = |x: Option<u64>| x.map_or_else(|| "-".to_owned(), |n| n.to_string());
        rows.push([
            ep.id.to_string(),
            rounds.get(&ep.round.0).map_or_else(|| "?".into(), u32::to_string),
            arm_column(&ep, &arms, blind),
            ep.purpose.as_str().into(),
            f.map_or("-", |f| f.kind.as_str()).into(),
            ep.status.as_str().into(),
            outcome_column(&ep),
            num(f.map(|f| f.outcome.frames)),
            num(f.map(|f| f.outcome.human_frames)),
            num(f.map(|f| f.outcome.interventions)),
            f.map_or_else(|| "-".into(), |f| format!("{:.1}", f.outcome.duration_s)),
        ]);
    }
    let mut widths = [0usize; 11];
    for row in &rows {
        for (w, cell) in widths.iter_mut().zip(row) {
            *w = (*w).max(cell.chars().count());
        }
    }
    let mut out = String::new();
    for row in &rows {
        let line: Vec<String> = row.iter().zip(widths).map(|(c, w)| format!("{c:<w$}")).collect();
        let _ = writeln!(out, "{}", line.join("  ").trim_end());
    }
    Ok(out)
}

/// A multi-line summary of one episode, including the state of its MCAP file (sha256 checked
/// for finished episodes) and its messages per topic (from the file's summary section).
pub fn episode_summary(store: &Store, id: EpisodeId, blind: bool) -> Result<String> {
    let ep = store.episode(id)?;
    let arms: BTreeMap<i64, String> = store.arms()?.into_iter().map(|a| (a.id.0, a.name)).collect();
    let round =
        store.rounds()?.into_iter().find(|r| r.id == ep.round).map_or_else(|| "?".into(), |r| r.index.to_string());
    let mut s = String::new();
    let _ = writeln!(s, "episode {}  ({}, {})", ep.id, ep.purpose, ep.status.as_str());
    let _ = writeln!(s, "round          {round}");
    let _ = writeln!(s, "arm            {}", arm_column(&ep, &arms, blind));
    if let Some(label) = &ep.blinded_label {
        let _ = writeln!(s, "blinded label  {label}");
    }
    if let Some(pick) = ep.pick {
        let _ = writeln!(s, "pick           {pick}");
    }
    let _ = writeln!(s, "initial state  {}", crate::store::canonical_json(&ep.initial_state));
    match (&ep.finished, &ep.abort_reason) {
        (Some(f), _) => {
            let o = &f.outcome;
            let _ = writeln!(s, "kind           {}", f.kind);
            let _ = writeln!(s, "outcome        {}", outcome_column(&ep));
            if let Some(score) = o.score {
                let _ = writeln!(s, "score          {score}");
            }
            let _ = writeln!(
                s,
                "frames         {} ({} human, {} interventions)",
                o.frames, o.human_frames, o.interventions
            );
            let _ = writeln!(s, "duration       {:.3} s robot time, {:.3} s wall", o.duration_s, o.wall_duration_s);
        }
        (None, Some(reason)) => {
            let _ = writeln!(s, "aborted        {reason}");
        }
        (None, None) => {}
    }
    let mut path = PathBuf::from(&ep.mcap_path);
    if path.is_relative()
        && let Some(dir) = store.path().parent()
    {
        path = dir.join(path);
    }
    let file_state = match (std::fs::metadata(&path), &ep.finished) {
        (Err(e), _) => format!("unreadable: {e}"),
        (Ok(m), Some(f)) => match file_sha256(&path) {
            Ok((sha, _)) if sha == f.outcome.mcap_sha256 => format!("{} bytes, sha256 {sha} (matches)", m.len()),
            Ok((sha, _)) => format!("{} bytes, sha256 {sha} MISMATCH (store: {})", m.len(), f.outcome.mcap_sha256),
            Err(e) => format!("cannot hash: {e}"),
        },
        (Ok(m), None) => format!("{} bytes (not finished: no stored sha256)", m.len()),
    };
    let _ = writeln!(s, "mcap           {}", path.display());
    let _ = writeln!(s, "               {file_state}");
    // Counted by the store's bounded reader: a crafted file cannot make `show` allocate what it
    // declares.
    match std::fs::read(&path).map(|b| crate::mcap_reader::topic_counts(&b)) {
        Ok(Ok(counts)) => {
            for (topic, n) in counts {
                let _ = writeln!(s, "  {n:>8}  {topic}");
            }
        }
        Ok(Err(e)) if ep.finished.is_none() => {
            let _ = writeln!(s, "               (the recording did not finish: {e})");
        }
        // A finished recording is never called unfinished: its bytes were changed.
        Ok(Err(e)) => {
            let _ = writeln!(s, "               (not a readable MCAP file: damaged or altered: {e})");
        }
        Err(_) => {}
    }
    Ok(s)
}
