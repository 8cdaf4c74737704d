//! The writer thread: the file's preamble (channels, the header message), then every batch
//! encoded and written as it comes, flushed on a period, until `Finish`.

use super::*;

/// Registers the channels and writes the header message (flushed as its own chunk).
pub(super) fn write_preamble(
    store: &Store,
    id: EpisodeId,
    episode: &NewEpisode,
    (task, plugin_version): (&str, &str),
    options: &RecorderOptions,
    path: &Path,
    writer: &mut Writer,
) -> Result<Vec<u16>> {
    let channels = writer_header(path, writer, &options.cameras)?;
    let stored = store.episode(id)?;
    let arm_label = match stored.blinded_label {
        Some(l) => l,
        None => store.arms()?.into_iter().find(|a| a.id == episode.arm).map(|a| a.name).unwrap_or_default(),
    };
    let header = EpisodeHeader {
        task: task.to_owned(),
        plugin_version: plugin_version.to_owned(),
        initial_state: episode.initial_state.clone(),
        arm_label,
        episode_id: id.0,
        purpose: episode.purpose.as_str().to_owned(),
        observation_layout: options.observation_layout.clone(),
    };
    let bytes = serde_json::to_vec(&header).map_err(|e| RecordError::Invalid {
        field: "initial_state",
        reason: format!("cannot serialize the header: {e}"),
    })?;
    let err = |op| move |source| RecordError::Io { path: path.to_path_buf(), op, source };
    writer.write_message(channels[T_HEADER], 0, 0, 0, &bytes).map_err(err("write header"))?;
    writer.flush().map_err(err("flush header"))?;
    Ok(channels)
}

pub(super) fn open_writer(path: &Path, file: File, o: &RecorderOptions) -> Result<Writer> {
    McapWriter::new(
        BufWriter::with_capacity(1 << 16, file),
        concat!("mulligan-store ", env!("CARGO_PKG_VERSION")),
        o.chunk_size,
        o.compression_level,
        o.compression_threads,
    )
    .map_err(|source| RecordError::Io { path: path.to_path_buf(), op: "start", source })
}

/// Registers every schema and channel; returns the channel ids by slot.
pub(super) fn writer_header(path: &Path, w: &mut Writer, cameras: &[Camera]) -> Result<Vec<u16>> {
    let err = |source| RecordError::Io { path: path.to_path_buf(), op: "add channel", source };
    let mut ids = vec![0u16; TOPICS + cameras.len()];
    for (slot, topic) in TOPIC_NAMES.iter().enumerate() {
        let (schema, encoding) = match slot {
            T_JOINTS | T_GRIPPER_CMD => {
                (w.add_schema(JOINT_STATE_SCHEMA.0, "ros2msg", JOINT_STATE_SCHEMA.1.as_bytes()), "cdr")
            }
            T_POSE | T_POSE_CMD => {
                (w.add_schema(POSE_STAMPED_SCHEMA.0, "ros2msg", POSE_STAMPED_SCHEMA.1.as_bytes()), "cdr")
            }
            _ => {
                let (name, schema) = json_schema(slot);
                (w.add_schema(name, "jsonschema", schema.to_string().as_bytes()), "json")
            }
        };
        ids[slot] = w.add_channel(schema.map_err(err)?, topic, encoding).map_err(err)?;
    }
    for (i, cam) in cameras.iter().enumerate() {
        let (name, text) = if cam.compressed { COMPRESSED_IMAGE_SCHEMA } else { IMAGE_SCHEMA };
        let schema = w.add_schema(name, "ros2msg", text.as_bytes()).map_err(err)?;
        ids[TOPICS + i] = w.add_channel(schema, &cam.topic(), "cdr").map_err(err)?;
    }
    Ok(ids)
}

/// The longest the writer thread sleeps when its queue is empty.
pub(super) const POLL: Duration = Duration::from_millis(1);
/// Its first sleep on an empty queue.
pub(super) const IDLE_MIN: Duration = Duration::from_micros(20);

pub(super) fn write_loop(
    path: &Path,
    mut w: Writer,
    channels: Vec<u16>,
    rx: Receiver<Msg>,
    flush_interval: Duration,
    budget: CloseOnDrop,
) -> Result<BufWriter<File>> {
    let err = |op| move |source| RecordError::Io { path: path.to_path_buf(), op, source };
    let mut seq = vec![0u32; channels.len()];
    let mut buf = Vec::new();
    seq[T_HEADER] = 1;
    let mut last_flush = Instant::now();
    let mut dirty = false;
    let mut idle = IDLE_MIN;
    loop {
        // Poll rather than block: a sender then never has to wake this thread up, which costs
        // the control thread a syscall and, on a busy machine, often its core (the woken writer
        // preempts it). While the queue stays empty the writer sleeps IDLE_MIN, doubling up to
        // POLL, so a busy queue (or a small one a sender waits on) is drained promptly and an
        // idle one costs a wake-up per POLL.
        match rx.try_recv() {
            Ok(Msg::Batch(batch, bytes)) => {
                idle = IDLE_MIN;
                // By reference: moving each (large) record out of the batch costs a copy.
                for &Data { slot, log_time, ref record } in &batch {
                    buf = encode(record, buf);
                    w.write_message(channels[slot], seq[slot], log_time, log_time, &buf)
                        .map_err(err("write message"))?;
                    seq[slot] = seq[slot].wrapping_add(1);
                }
                drop(batch);
                dirty = true;
                let (m, cv) = &*budget.0;
                let mut q = m.lock().unwrap_or_else(PoisonError::into_inner);
                q.bytes = q.bytes.saturating_sub(bytes);
                cv.notify_all();
            }
            Ok(Msg::Finish) | Err(TryRecvError::Disconnected) => break,
            Err(TryRecvError::Empty) => {
                std::thread::sleep(idle.min(flush_interval.saturating_sub(last_flush.elapsed())));
                idle = (idle * 2).min(POLL);
            }
        }
        if last_flush.elapsed() >= flush_interval {
            if dirty {
                w.flush().map_err(err("flush chunk"))?;
                dirty = false;
            }
            last_flush = Instant::now();
        }
    }
    w.finish().map_err(err("finish"))
}
