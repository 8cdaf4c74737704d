//! A bounded reader of the messages in an episode's MCAP file, for the training data and for
//! `mulligan show`'s message counts: the
//! records framed and the channel and message records parsed here, every length checked
//! against the bytes that are really there before anything is allocated, each chunk
//! decompressed into at most [`MAX_CHUNK_BYTES`] (and at most 1024 times its compressed size),
//! and a chunk inside a chunk refused.
//!
//! Fuzzing found that the `mcap` crate's readers allocate the sizes a file declares (a chunk's
//! uncompressed size, a string's length) before checking them: a damaged or crafted file asked
//! for 2^61 bytes and aborted the process. So they are not used to read episode files.

use std::collections::BTreeMap;

/// The most bytes one chunk may decompress to: 256 MiB (the recorder's chunks are a few MiB).
pub const MAX_CHUNK_BYTES: u64 = 256 << 20;

const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";
const OP_FOOTER: u8 = 0x02;
const OP_CHANNEL: u8 = 0x04;
const OP_MESSAGE: u8 = 0x05;
const OP_CHUNK: u8 = 0x06;
const OP_DATA_END: u8 = 0x0F;

/// One message: its channel's topic, its sequence number, its bytes.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Message {
    /// The channel's topic.
    pub topic: String,
    /// The message's sequence number.
    pub sequence: u32,
    /// When it was logged (nanoseconds; for an episode, since it started).
    pub log_time: u64,
    /// Its data.
    pub data: Vec<u8>,
}

struct Cursor<'a> {
    b: &'a [u8],
}

impl<'a> Cursor<'a> {
    fn take(&mut self, n: u64, what: &str) -> Result<&'a [u8], String> {
        let n = usize::try_from(n)
            .ok()
            .filter(|&n| n <= self.b.len())
            .ok_or_else(|| format!("{what}: {n} bytes declared, {} left", self.b.len()))?;
        let (head, rest) = self.b.split_at(n);
        self.b = rest;
        Ok(head)
    }

    fn int<const N: usize>(&mut self, what: &str) -> Result<[u8; N], String> {
        let bytes = self.take(N as u64, what)?;
        let mut out = [0; N];
        out.copy_from_slice(bytes);
        Ok(out)
    }

    fn u16(&mut self, what: &str) -> Result<u16, String> {
        self.int::<2>(what).map(u16::from_le_bytes)
    }

    fn u32(&mut self, what: &str) -> Result<u32, String> {
        self.int::<4>(what).map(u32::from_le_bytes)
    }

    fn u64(&mut self, what: &str) -> Result<u64, String> {
        self.int::<8>(what).map(u64::from_le_bytes)
    }

    fn string(&mut self, what: &str) -> Result<&'a str, String> {
        let n = self.u32(what)?;
        let bytes = self.take(u64::from(n), what)?;
        std::str::from_utf8(bytes).map_err(|e| format!("{what}: {e}"))
    }

    /// The next record: its opcode and body.
    fn record(&mut self) -> Result<Option<(u8, &'a [u8])>, String> {
        if self.b.is_empty() {
            return Ok(None);
        }
        let op = self.int::<1>("record opcode")?[0];
        let len = self.u64("record length")?;
        Ok(Some((op, self.take(len, &format!("record of opcode {op:#04x}"))?)))
    }
}

/// What a read hands on: a channel (its topic), then each message (its topic, sequence, data).
trait Visit {
    fn channel(&mut self, topic: &str);
    fn message(&mut self, topic: &str, sequence: u32, log_time: u64, data: &[u8]);
}

/// Reads the records of `body` (the whole file's after its magic, or one chunk's), handing the
/// channel and message records to `out` and decompressing chunks when `top` (in a chunk, a
/// chunk is an error).
fn read_records(
    body: &[u8],
    top: bool,
    channels: &mut BTreeMap<u16, String>,
    out: &mut impl Visit,
) -> Result<(), String> {
    let mut c = Cursor { b: body };
    while let Some((op, rec)) = c.record()? {
        let mut r = Cursor { b: rec };
        match op {
            OP_CHANNEL => {
                let id = r.u16("channel id")?;
                let _schema = r.u16("channel schema id")?;
                let topic = r.string("channel topic")?;
                channels.insert(id, topic.to_owned());
                out.channel(topic);
            }
            OP_MESSAGE => {
                let channel = r.u16("message channel id")?;
                let sequence = r.u32("message sequence")?;
                let log_time = r.u64("message log time")?;
                let _publish_time = r.u64("message publish time")?;
                let topic = channels.get(&channel).ok_or_else(|| format!("a message on unknown channel {channel}"))?;
                out.message(topic, sequence, log_time, r.b);
            }
            OP_CHUNK if !top => return Err("a chunk inside a chunk".into()),
            OP_CHUNK => {
                let _start = r.u64("chunk start time")?;
                let _end = r.u64("chunk end time")?;
                let size = r.u64("chunk uncompressed size")?;
                let crc = r.u32("chunk crc")?;
                let compression = r.string("chunk compression")?;
                let len = r.u64("chunk records length")?;
                let data = r.take(len, "chunk records")?;
                let limit = MAX_CHUNK_BYTES.min(1024 * data.len() as u64 + (64 << 10));
                if size > limit {
                    return Err(format!(
                        "a chunk of {} bytes claims {size} uncompressed, more than the {limit} allowed",
                        data.len()
                    ));
                }
                let records = match compression {
                    "" => data.to_vec(),
                    "zstd" => zstd::bulk::decompress(data, size as usize).map_err(|e| format!("chunk: zstd: {e}"))?,
                    other => return Err(format!("chunk compression {other:?} is not the recorder's (zstd)")),
                };
                if records.len() as u64 != size {
                    return Err(format!("a chunk decompressed to {} bytes, it claims {size}", records.len()));
                }
                if crc != 0 && crc32fast::hash(&records) != crc {
                    return Err("a chunk's CRC does not match its records".into());
                }
                read_records(&records, false, channels, out)?;
            }
            OP_FOOTER | OP_DATA_END if top => return Ok(()),
            _ => {}
        }
    }
    if top { Err("no data end or footer: the file is cut short".into()) } else { Ok(()) }
}

fn read(bytes: &[u8], out: &mut impl Visit) -> Result<(), String> {
    let body = bytes.strip_prefix(MAGIC).ok_or("not an MCAP file (no magic)")?;
    read_records(body, true, &mut BTreeMap::new(), out)
}

impl Visit for Vec<Message> {
    fn channel(&mut self, _: &str) {}

    fn message(&mut self, topic: &str, sequence: u32, log_time: u64, data: &[u8]) {
        self.push(Message { topic: topic.to_owned(), sequence, log_time, data: data.to_vec() });
    }
}

impl Visit for BTreeMap<String, u64> {
    fn channel(&mut self, topic: &str) {
        self.entry(topic.to_owned()).or_insert(0);
    }

    fn message(&mut self, topic: &str, _: u32, _: u64, _: &[u8]) {
        *self.entry(topic.to_owned()).or_insert(0) += 1;
    }
}

/// The messages of the MCAP file `bytes`, in file order.
pub fn messages(bytes: &[u8]) -> Result<Vec<Message>, String> {
    let mut out = Vec::new();
    read(bytes, &mut out)?;
    Ok(out)
}

/// How many messages each topic of the MCAP file `bytes` holds (every channel's topic, zero
/// included), without keeping their data.
pub fn topic_counts(bytes: &[u8]) -> Result<BTreeMap<String, u64>, String> {
    let mut out = BTreeMap::new();
    read(bytes, &mut out)?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(op: u8, body: &[u8]) -> Vec<u8> {
        let mut r = vec![op];
        r.extend((body.len() as u64).to_le_bytes());
        r.extend(body);
        r
    }

    fn chunk(size: u64, compression: &str, records: &[u8]) -> Vec<u8> {
        let mut b = Vec::new();
        b.extend(0u64.to_le_bytes());
        b.extend(0u64.to_le_bytes());
        b.extend(size.to_le_bytes());
        b.extend(0u32.to_le_bytes());
        b.extend((compression.len() as u32).to_le_bytes());
        b.extend(compression.as_bytes());
        b.extend((records.len() as u64).to_le_bytes());
        b.extend(records);
        record(OP_CHUNK, &b)
    }

    fn file(records: &[Vec<u8>]) -> Vec<u8> {
        let mut f = MAGIC.to_vec();
        for r in records {
            f.extend(r);
        }
        f.extend(record(OP_DATA_END, &[0; 4]));
        f
    }

    fn channel_and_message() -> Vec<u8> {
        let mut ch = vec![1, 0, 0, 0];
        ch.extend(3u32.to_le_bytes());
        ch.extend(b"/tx");
        let mut m = vec![1, 0];
        m.extend(7u32.to_le_bytes());
        m.extend(42u64.to_le_bytes());
        m.extend([0; 8]);
        m.extend(b"hi");
        [record(OP_CHANNEL, &ch), record(OP_MESSAGE, &m)].concat()
    }

    #[test]
    fn messages_are_read_from_chunks_and_bad_sizes_are_refused() {
        let inner = channel_and_message();
        let ok = file(&[chunk(inner.len() as u64, "", &inner)]);
        assert_eq!(messages(&ok).unwrap(), [Message { topic: "/tx".into(), sequence: 7, log_time: 42, data: b"hi".to_vec() }]);
        let mut unused = vec![2, 0, 0, 0];
        unused.extend(5u32.to_le_bytes());
        unused.extend(b"/idle");
        let counted = file(&[record(OP_CHANNEL, &unused), chunk(inner.len() as u64, "", &inner)]);
        assert_eq!(topic_counts(&counted).unwrap(), BTreeMap::from([("/idle".into(), 0), ("/tx".into(), 1)]));
        // What fuzzing found: a chunk that claims 2^61 bytes. Refused before any allocation.
        let huge = file(&[chunk(1 << 61, "zstd", &inner)]);
        assert!(messages(&huge).unwrap_err().contains("claims"), "{:?}", messages(&huge));
        // A chunk inside a chunk, a record longer than the file, a file cut short.
        let nested = chunk(inner.len() as u64, "", &inner);
        let outer = file(&[chunk(nested.len() as u64, "", &nested)]);
        assert!(messages(&outer).unwrap_err().contains("a chunk inside a chunk"));
        let mut long = file(&[]);
        long.truncate(MAGIC.len());
        long.extend(record(OP_CHANNEL, &[0; 4])[..9].iter().map(|_| 0xff));
        assert!(messages(&long).is_err());
        let cut = &ok[..ok.len() - 13];
        assert!(messages(cut).unwrap_err().contains("cut short"), "{:?}", messages(cut));
        assert!(messages(b"not mcap").is_err());
    }
}
