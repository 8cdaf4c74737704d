//! The hand-written encoder of each record's message bytes: Mulligan's records as compact JSON
//! (the same bytes serde_json would write, without going through serde on the hot path), the
//! robot's messages as CDR.

use super::*;

/// JSON bodies of Mulligan's records (borrowed: no copies on the writer thread).
#[cfg(test)]
#[derive(Serialize)]
pub(super) struct StepValues<'a> {
    pub(super) step: u64,
    pub(super) values: &'a [f64],
}

#[cfg(test)]
#[derive(Serialize)]
pub(super) struct ActionJson<'a> {
    pub(super) step: u64,
    pub(super) source: &'a str,
    pub(super) values: &'a [f64],
}

#[derive(Serialize)]
pub(super) struct ChunkJson<'a> {
    pub(super) step: u64,
    pub(super) chunk: &'a [Vec<f64>],
    pub(super) bon_scores: &'a [f64],
    pub(super) chosen: u32,
}

#[derive(Serialize)]
pub(super) struct StageJson<'a> {
    pub(super) step: u64,
    pub(super) stage: &'a str,
    pub(super) event: StageEventKind,
}

#[derive(Serialize)]
pub(super) struct EventJson<'a> {
    pub(super) step: u64,
    pub(super) event: &'a str,
}

#[derive(Serialize)]
pub(super) struct NoteJson<'a> {
    pub(super) step: u64,
    pub(super) note: &'a str,
}

/// Appends `{"step":N,` (the start of every per-step record).
pub(super) fn push_step(buf: &mut Vec<u8>, step: u64) {
    buf.extend_from_slice(b"{\"step\":");
    buf.extend_from_slice(itoa::Buffer::new().format(step).as_bytes());
    buf.push(b',');
}

/// Appends `values` as a JSON array exactly as serde_json writes it: shortest round-trip floats
/// (zmij, as serde_json uses), `null` for non-finite values.
pub(super) fn push_f64s(buf: &mut Vec<u8>, values: &[f64]) {
    let mut f = zmij::Buffer::new();
    buf.push(b'[');
    for (i, &x) in values.iter().enumerate() {
        if i > 0 {
            buf.push(b',');
        }
        if x.is_finite() {
            buf.extend_from_slice(f.format_finite(x).as_bytes());
        } else {
            buf.extend_from_slice(b"null");
        }
    }
    buf.push(b']');
}

/// Encodes `record` into `buf` (cleared first; returned for reuse).
///
/// Observations and actions, the bulk of the records, are written directly (no serde, no
/// allocation); their bytes equal serde_json's for the structs `StepValues` / `ActionJson`
/// (tested).
pub(super) fn encode(record: &Record, mut buf: Vec<u8>) -> Vec<u8> {
    buf.clear();
    // Serializing these structs into a Vec cannot fail (no maps, no I/O).
    let _ = match record {
        Record::Observation { step, values } => {
            push_step(&mut buf, *step);
            buf.extend_from_slice(b"\"values\":");
            push_f64s(&mut buf, values);
            buf.push(b'}');
            return buf;
        }
        Record::Action { step, source, values } => {
            push_step(&mut buf, *step);
            // The source names need no escaping.
            buf.extend_from_slice(b"\"source\":\"");
            buf.extend_from_slice(source.as_str().as_bytes());
            buf.extend_from_slice(b"\",\"values\":");
            push_f64s(&mut buf, values);
            buf.push(b'}');
            return buf;
        }
        Record::ActionChunk { step, chunk, bon_scores, chosen } => {
            serde_json::to_writer(&mut buf, &ChunkJson { step: *step, chunk, bon_scores, chosen: *chosen })
        }
        Record::Stage { step, stage, event } => {
            serde_json::to_writer(&mut buf, &StageJson { step: *step, stage, event: *event })
        }
        Record::Intervention { step, start } => {
            serde_json::to_writer(&mut buf, &EventJson { step: *step, event: if *start { "start" } else { "stop" } })
        }
        Record::Counterfactual { step, note } => serde_json::to_writer(&mut buf, &NoteJson { step: *step, note }),
        Record::JointState(m) | Record::GripperCommand(m) => return m.encode(buf),
        Record::Pose(m) | Record::PoseCommand(m) => return m.encode(buf),
        Record::Image { image, .. } => return image.encode(buf),
        Record::CompressedImage { image, .. } => return image.encode(buf),
    };
    buf
}
