//! What goes from [`super::Recorder::record`] to the writer thread: batches of records, and the
//! byte budget that bounds what is queued (its back-pressure).

use super::*;

pub(super) struct Data {
    pub(super) slot: usize,
    pub(super) log_time: u64,
    pub(super) record: Record,
}

pub(super) enum Msg {
    /// Records and their payload bytes.
    Batch(Vec<Data>, u64),
    Finish,
}

/// Payload bytes queued to the writer thread, and whether it has stopped.
#[derive(Debug, Default)]
pub(super) struct Queued {
    pub(super) bytes: u64,
    pub(super) closed: bool,
}

pub(super) type Budget = Arc<(Mutex<Queued>, Condvar)>;

/// Marks the budget closed when the writer thread ends, however it ends, so no sender waits on
/// a writer that is gone.
pub(super) struct CloseOnDrop(pub(super) Budget);

impl Drop for CloseOnDrop {
    fn drop(&mut self) {
        let (m, cv) = &*self.0;
        m.lock().unwrap_or_else(PoisonError::into_inner).closed = true;
        cv.notify_all();
    }
}

/// The approximate payload of a record, for the queue's byte budget.
pub(super) fn payload_bytes(r: &Record) -> u64 {
    let n = match r {
        Record::Observation { values, .. } | Record::Action { values, .. } => 8 * values.len(),
        Record::ActionChunk { chunk, bon_scores, .. } => {
            8 * (chunk.iter().map(Vec::len).sum::<usize>() + bon_scores.len())
        }
        Record::Stage { stage, .. } => stage.len(),
        Record::Counterfactual { note, .. } => note.len(),
        Record::Intervention { .. } => 0,
        Record::JointState(m) | Record::GripperCommand(m) => {
            8 * (m.position.len() + m.velocity.len() + m.effort.len()) + 16 * m.name.len()
        }
        Record::Pose(_) | Record::PoseCommand(_) => 56,
        Record::Image { image, .. } => image.data.len(),
        Record::CompressedImage { image, .. } => image.data.len(),
    };
    n as u64 + 64
}
