//! The recorder's MCAP writer: an indexed, zstd-chunked MCAP file whose chunks it assembles
//! itself.
//!
//! The `mcap` crate's [`mcap::Writer`] streams every record of a chunk through a zstd stream
//! encoder, several small writes per message; on the recorder's small messages that call
//! overhead was about a quarter of the writer thread (perf, issue #5). `mcap` 0.26 has no way to
//! hand it a chunk compressed elsewhere, so this module writes the file itself, following the
//! MCAP specification (<https://mcap.dev/spec>, format version 0):
//!
//! ```text
//! magic  Header
//! data:     Chunk (Schemas, Channels, Messages…)  MessageIndex per channel in the chunk
//!           Chunk …  MessageIndex …
//!           DataEnd (CRC-32 of the data section)
//! summary:  Schema…  Channel…  Statistics  ChunkIndex…  SummaryOffset per group
//! Footer (summary start, summary offset start, CRC-32 of the summary)  magic
//! ```
//!
//! This is the layout of the crate's writer: schemas and channels are written into the first
//! chunk (so a truncated file still declares them before its messages) and repeated in the
//! summary. A chunk's records are serialized into a plain buffer; when it reaches the chunk size
//! (or on [`flush`](crate::mcap_writer::McapWriter::flush)) its CRC-32 is computed and it is
//! compressed in **one** zstd call with a reused context, then the Chunk record and its
//! MessageIndex records are written and a ChunkIndex kept for the summary. Nothing of a chunk is written before it is complete,
//! so a killed process leaves complete chunks and at most a partial last record, which readers
//! skip.
//!
//! Every record but two is serialized by the `mcap` crate's own record types
//! ([`mcap::records`], through their binrw implementations), so their layouts are the crate's.
//! Message records, the hot path, are written by hand (spec: opcode 0x05, u64 record length,
//! then channel id u16, sequence u32, log time u64, publish time u64 and the data, all
//! little-endian), and so is the Footer, whose CRC covers part of the record itself.

use std::collections::BTreeMap;
use std::io::{self, Cursor, Write};

use binrw::BinWrite;
use mcap::records::{
    self, ChunkHeader, ChunkIndex, DataEnd, MessageIndex, MessageIndexEntry, SchemaHeader, Statistics, SummaryOffset,
    op,
};

/// Bytes of a Message record before its data: opcode, length, channel id, sequence, two times.
const MESSAGE_PREFIX: usize = 1 + 8 + 2 + 4 + 8 + 8;

/// Writes an MCAP file to `W` (no seeking needed). Call [`McapWriter::finish`] to write the
/// summary; a writer dropped without it leaves the file as far as its last complete chunk (no
/// summary), readable by a linear reader.
///
/// After an error the file should be abandoned (later calls may write records that no longer
/// line up with what reached the output).
pub struct McapWriter<W: Write> {
    out: Output<W>,
    chunk_size: usize,
    compressor: zstd::bulk::Compressor<'static>,
    /// The open chunk's records, uncompressed.
    chunk: Vec<u8>,
    /// Its message time bounds.
    chunk_bounds: Option<(u64, u64)>,
    /// Its message index entries, by channel id (slot 0 is unused: ids start at 1).
    indexes: Vec<Vec<MessageIndexEntry>>,
    compressed: Vec<u8>,
    /// Records serialized before they are written out.
    scratch: Vec<u8>,
    schemas: Vec<(SchemaHeader, Vec<u8>)>,
    channels: Vec<records::Channel>,
    /// Messages per channel id.
    counts: Vec<u64>,
    bounds: Option<(u64, u64)>,
    chunk_indexes: Vec<ChunkIndex>,
}

/// The output stream, its position and the CRC-32 of what was written since the last reset.
struct Output<W> {
    inner: W,
    position: u64,
    crc: crc32fast::Hasher,
}

impl<W: Write> Output<W> {
    fn put(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.inner.write_all(bytes)?;
        self.crc.update(bytes);
        self.position += bytes.len() as u64;
        Ok(())
    }
}

/// Appends record `op` to `out`: opcode, length, then `head` as the `mcap` crate serializes it.
/// `tail_len` bytes that the caller writes right after `head` are counted in the length.
fn put_record<T>(out: &mut Vec<u8>, op: u8, head: &T, tail_len: usize) -> io::Result<()>
where
    T: for<'a> BinWrite<Args<'a> = ()>,
{
    out.push(op);
    let length_at = out.len();
    out.extend_from_slice(&[0; 8]);
    let start = out.len();
    let mut cursor = Cursor::new(&mut *out);
    cursor.set_position(start as u64);
    head.write_le(&mut cursor).map_err(io::Error::other)?;
    let length = (out.len() - start + tail_len) as u64;
    out[length_at..start].copy_from_slice(&length.to_le_bytes());
    Ok(())
}

fn too_many(what: &str) -> io::Error {
    io::Error::new(io::ErrorKind::InvalidInput, format!("more than {} {what}", u16::MAX - 1))
}

fn widen(bounds: &mut Option<(u64, u64)>, t: u64) {
    *bounds = Some(bounds.map_or((t, t), |(lo, hi)| (lo.min(t), hi.max(t))));
}

impl<W: Write> McapWriter<W> {
    /// Writes the magic and the Header record (`library`, empty profile). Chunks hold about
    /// `chunk_size` bytes of records before compression; `level` is the zstd level (0: zstd's
    /// default) and `threads` its worker threads (0: compress on the calling thread).
    pub fn new(inner: W, library: &str, chunk_size: u64, level: u32, threads: u32) -> io::Result<Self> {
        let level = i32::try_from(level)
            .map_err(|_| io::Error::new(io::ErrorKind::InvalidInput, format!("zstd level {level}")))?;
        let mut compressor = zstd::bulk::Compressor::new(level)?;
        if threads > 0 {
            compressor.multithread(threads)?;
        }
        let chunk_size = usize::try_from(chunk_size).unwrap_or(usize::MAX);
        let mut w = McapWriter {
            out: Output { inner, position: 0, crc: crc32fast::Hasher::new() },
            chunk_size,
            compressor,
            chunk: Vec::with_capacity(chunk_size.min(1 << 24) + (1 << 12)),
            chunk_bounds: None,
            indexes: vec![Vec::new()],
            compressed: Vec::new(),
            scratch: Vec::new(),
            schemas: Vec::new(),
            channels: Vec::new(),
            counts: vec![0],
            bounds: None,
            chunk_indexes: Vec::new(),
        };
        w.scratch.extend_from_slice(mcap::MAGIC);
        let header = records::Header { profile: String::new(), library: library.to_owned() };
        put_record(&mut w.scratch, op::HEADER, &header, 0)?;
        w.out.put(&w.scratch)?;
        Ok(w)
    }

    /// Adds a schema (into the open chunk) and returns its id; the id of an identical schema
    /// added before is returned instead.
    pub fn add_schema(&mut self, name: &str, encoding: &str, data: &[u8]) -> io::Result<u16> {
        if let Some(i) =
            self.schemas.iter().position(|(h, d)| h.name == name && h.encoding == encoding && d.as_slice() == data)
        {
            return Ok(self.schemas[i].0.id);
        }
        let id = u16::try_from(self.schemas.len() + 1).map_err(|_| too_many("schemas"))?;
        let len = u32::try_from(data.len())
            .map_err(|_| io::Error::new(io::ErrorKind::InvalidInput, format!("schema {name} is over 4 GiB")))?;
        let header = SchemaHeader { id, name: name.to_owned(), encoding: encoding.to_owned() };
        put_record(&mut self.chunk, op::SCHEMA, &header, 4 + data.len())?;
        self.chunk.extend_from_slice(&len.to_le_bytes());
        self.chunk.extend_from_slice(data);
        self.schemas.push((header, data.to_vec()));
        Ok(id)
    }

    /// Adds a channel without metadata (into the open chunk) and returns its id.
    pub fn add_channel(&mut self, schema_id: u16, topic: &str, message_encoding: &str) -> io::Result<u16> {
        let id = u16::try_from(self.channels.len() + 1).map_err(|_| too_many("channels"))?;
        let channel = records::Channel {
            id,
            schema_id,
            topic: topic.to_owned(),
            message_encoding: message_encoding.to_owned(),
            metadata: BTreeMap::new(),
        };
        put_record(&mut self.chunk, op::CHANNEL, &channel, 0)?;
        self.channels.push(channel);
        self.indexes.push(Vec::new());
        self.counts.push(0);
        Ok(id)
    }

    /// Appends a message to the open chunk, and finishes the chunk once it holds the chunk size.
    pub fn write_message(
        &mut self,
        channel_id: u16,
        sequence: u32,
        log_time: u64,
        publish_time: u64,
        data: &[u8],
    ) -> io::Result<()> {
        let ch = usize::from(channel_id);
        if ch == 0 || ch >= self.indexes.len() {
            return Err(io::Error::new(io::ErrorKind::InvalidInput, format!("unknown channel {channel_id}")));
        }
        self.indexes[ch].push(MessageIndexEntry { log_time, offset: self.chunk.len() as u64 });
        self.counts[ch] += 1;
        widen(&mut self.chunk_bounds, log_time);
        let c = &mut self.chunk;
        c.reserve(MESSAGE_PREFIX + data.len());
        c.push(op::MESSAGE);
        c.extend_from_slice(&((MESSAGE_PREFIX - 9 + data.len()) as u64).to_le_bytes());
        c.extend_from_slice(&channel_id.to_le_bytes());
        c.extend_from_slice(&sequence.to_le_bytes());
        c.extend_from_slice(&log_time.to_le_bytes());
        c.extend_from_slice(&publish_time.to_le_bytes());
        c.extend_from_slice(data);
        if self.chunk.len() >= self.chunk_size {
            self.finish_chunk()?;
        }
        Ok(())
    }

    /// Writes the open chunk (if it holds anything) and its message indexes.
    fn finish_chunk(&mut self) -> io::Result<()> {
        if self.chunk.is_empty() {
            return Ok(());
        }
        let uncompressed_crc = crc32fast::hash(&self.chunk);
        self.compressed.clear();
        self.compressed.reserve(zstd::zstd_safe::compress_bound(self.chunk.len()));
        self.compressor.compress_to_buffer(self.chunk.as_slice(), &mut self.compressed)?;
        let bounds = self.chunk_bounds.take();
        if let Some((lo, hi)) = bounds {
            widen(&mut self.bounds, lo);
            widen(&mut self.bounds, hi);
        }
        let (message_start_time, message_end_time) = bounds.unwrap_or((0, 0));
        let header = ChunkHeader {
            message_start_time,
            message_end_time,
            uncompressed_size: self.chunk.len() as u64,
            uncompressed_crc,
            compression: "zstd".to_owned(),
            compressed_size: self.compressed.len() as u64,
        };
        let chunk_start_offset = self.out.position;
        self.scratch.clear();
        put_record(&mut self.scratch, op::CHUNK, &header, self.compressed.len())?;
        self.out.put(&self.scratch)?;
        self.out.put(&self.compressed)?;
        let chunk_length = self.out.position - chunk_start_offset;

        let indexes_start = self.out.position;
        let mut message_index_offsets = BTreeMap::new();
        self.scratch.clear();
        for (ch, entries) in self.indexes.iter_mut().enumerate() {
            if entries.is_empty() {
                continue;
            }
            // Channel ids fit u16: add_channel hands out no others.
            let channel_id = ch as u16;
            message_index_offsets.insert(channel_id, indexes_start + self.scratch.len() as u64);
            let index = MessageIndex { channel_id, records: std::mem::take(entries) };
            let written = put_record(&mut self.scratch, op::MESSAGE_INDEX, &index, 0);
            *entries = index.records;
            entries.clear();
            written?;
        }
        self.out.put(&self.scratch)?;
        self.chunk_indexes.push(ChunkIndex {
            message_start_time,
            message_end_time,
            chunk_start_offset,
            chunk_length,
            message_index_offsets,
            message_index_length: self.scratch.len() as u64,
            compression: header.compression,
            compressed_size: header.compressed_size,
            uncompressed_size: header.uncompressed_size,
        });
        self.chunk.clear();
        Ok(())
    }

    /// Finishes the open chunk and flushes the output, so that everything written so far is
    /// readable from the file.
    pub fn flush(&mut self) -> io::Result<()> {
        self.finish_chunk()?;
        self.out.inner.flush()
    }

    /// Finishes the open chunk, writes DataEnd, the summary section and the footer, flushes the
    /// output and returns it.
    pub fn finish(mut self) -> io::Result<W> {
        self.finish_chunk()?;
        let data_end = DataEnd { data_section_crc: self.out.crc.clone().finalize() };
        self.scratch.clear();
        put_record(&mut self.scratch, op::DATA_END, &data_end, 0)?;
        self.out.put(&self.scratch)?;

        let summary_start = self.out.position;
        self.out.crc = crc32fast::Hasher::new();
        let s = &mut self.scratch;
        s.clear();
        let mut groups = Vec::new();
        let mut group = |s: &Vec<u8>, opcode: u8, start: usize| {
            if s.len() > start {
                groups.push(SummaryOffset {
                    group_opcode: opcode,
                    group_start: summary_start + start as u64,
                    group_length: (s.len() - start) as u64,
                });
            }
        };
        for (header, data) in &self.schemas {
            put_record(s, op::SCHEMA, header, 4 + data.len())?;
            // add_schema checked that the length fits.
            s.extend_from_slice(&(data.len() as u32).to_le_bytes());
            s.extend_from_slice(data);
        }
        group(s, op::SCHEMA, 0);
        let start = s.len();
        for channel in &self.channels {
            put_record(s, op::CHANNEL, channel, 0)?;
        }
        group(s, op::CHANNEL, start);
        let (message_start_time, message_end_time) = self.bounds.unwrap_or((0, 0));
        let statistics = Statistics {
            message_count: self.counts.iter().sum(),
            // add_schema and add_channel hand out u16 ids.
            schema_count: self.schemas.len() as u16,
            channel_count: self.channels.len() as u32,
            attachment_count: 0,
            metadata_count: 0,
            chunk_count: u32::try_from(self.chunk_indexes.len()).unwrap_or(u32::MAX),
            message_start_time,
            message_end_time,
            channel_message_counts: (1u16..)
                .zip(&self.counts[1..])
                .filter(|(_, n)| **n > 0)
                .map(|(id, n)| (id, *n))
                .collect(),
        };
        let start = s.len();
        put_record(s, op::STATISTICS, &statistics, 0)?;
        group(s, op::STATISTICS, start);
        let start = s.len();
        for index in &self.chunk_indexes {
            put_record(s, op::CHUNK_INDEX, index, 0)?;
        }
        group(s, op::CHUNK_INDEX, start);
        let summary_offset_start = summary_start + s.len() as u64;
        for offset in &groups {
            put_record(s, op::SUMMARY_OFFSET, offset, 0)?;
        }
        // Footer: its CRC covers the summary section and the footer up to the CRC itself.
        s.push(op::FOOTER);
        s.extend_from_slice(&20u64.to_le_bytes());
        s.extend_from_slice(&summary_start.to_le_bytes());
        s.extend_from_slice(&summary_offset_start.to_le_bytes());
        self.out.put(&self.scratch)?;
        let summary_crc = self.out.crc.clone().finalize();
        self.out.put(&summary_crc.to_le_bytes())?;
        self.out.put(mcap::MAGIC)?;
        self.out.inner.flush()?;
        Ok(self.out.inner)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Channel id, sequence, log time, data.
    type Message = (u16, u32, u64, Vec<u8>);

    /// A file written here, read back by the `mcap` crate: its messages (linear read) and summary.
    fn read(bytes: &[u8]) -> (Vec<Message>, mcap::Summary) {
        let summary = mcap::Summary::read(bytes).unwrap().expect("a summary section");
        let messages = mcap::MessageStream::new(bytes)
            .unwrap()
            .map(|m| {
                let m = m.unwrap();
                (m.channel.id, m.sequence, m.log_time, m.data.into_owned())
            })
            .collect();
        (messages, summary)
    }

    #[test]
    fn writes_what_the_mcap_crate_reads() {
        let mut w = McapWriter::new(Vec::new(), "test", 100, 1, 0).unwrap();
        let a = w.add_schema("A", "jsonschema", b"{}").unwrap();
        assert_eq!(w.add_schema("A", "jsonschema", b"{}").unwrap(), a, "identical schemas are one");
        let b = w.add_schema("A", "jsonschema", b"{\"type\":\"object\"}").unwrap();
        assert_ne!(a, b);
        let x = w.add_channel(a, "/x", "json").unwrap();
        let y = w.add_channel(b, "/y", "json").unwrap();
        let _unused = w.add_channel(b, "/unused", "json").unwrap();
        assert!(w.write_message(9, 0, 0, 0, b"{}").is_err(), "an unknown channel");
        let mut want = Vec::new();
        for i in 0..50u32 {
            let (ch, t) = if i % 3 == 0 { (y, 1000 - u64::from(i)) } else { (x, u64::from(i)) };
            let data = format!("{{\"i\":{i}}}").into_bytes();
            w.write_message(ch, i, t, t + 1, &data).unwrap();
            want.push((ch, i, t, data));
            if i == 20 {
                w.flush().unwrap();
                w.flush().unwrap();
            }
        }
        let bytes = w.finish().unwrap();
        let (got, summary) = read(&bytes);
        assert_eq!(got, want);
        let stats = summary.stats.unwrap();
        assert_eq!((stats.message_count, stats.schema_count, stats.channel_count), (50, 2, 3));
        assert_eq!((stats.message_start_time, stats.message_end_time), (1, 1000));
        assert_eq!(stats.channel_message_counts, BTreeMap::from([(x, 33), (y, 17)]));
        assert_eq!(stats.chunk_count as usize, summary.chunk_indexes.len());
        assert!(summary.chunk_indexes.len() > 5, "{}", summary.chunk_indexes.len());
        assert_eq!(summary.channels.len(), 3);
        assert_eq!(summary.schemas[&b].data.as_ref(), b"{\"type\":\"object\"}");
    }

    #[test]
    fn a_file_without_messages_has_a_summary() {
        let mut w = McapWriter::new(Vec::new(), "test", 1 << 20, 0, 0).unwrap();
        let s = w.add_schema("A", "jsonschema", b"{}").unwrap();
        w.add_channel(s, "/x", "json").unwrap();
        let bytes = w.finish().unwrap();
        let (got, summary) = read(&bytes);
        assert!(got.is_empty());
        let stats = summary.stats.unwrap();
        assert_eq!((stats.message_count, stats.chunk_count, stats.message_start_time), (0, 1, 0));
        assert!(stats.channel_message_counts.is_empty());
    }

    #[test]
    fn a_file_cut_anywhere_reads_up_to_its_last_complete_chunk() {
        let mut w = McapWriter::new(Vec::new(), "test", 64, 1, 0).unwrap();
        let s = w.add_schema("A", "jsonschema", b"{}").unwrap();
        let x = w.add_channel(s, "/x", "json").unwrap();
        for i in 0..40 {
            w.write_message(x, i, u64::from(i), 0, b"{\"k\":[1,2,3]}").unwrap();
        }
        let bytes = w.finish().unwrap();
        let mut last = 0;
        for cut in 0..bytes.len() {
            let options = mcap::read::Options::IgnoreEndMagic.into();
            let n = mcap::MessageStream::new_with_options(&bytes[..cut], options)
                .map_or(0, |s| s.take_while(Result::is_ok).count());
            assert!(n >= last, "cut at {cut}: {n} < {last}");
            last = n;
        }
        assert_eq!(last, 40);
    }
}
