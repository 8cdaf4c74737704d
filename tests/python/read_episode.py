"""Interop check of a Mulligan episode file with the reference Python MCAP readers.

usage: read_episode.py EPISODE.mcap EXPECTED.json
       read_episode.py EPISODE.mcap --counts

Reads every channel of EPISODE.mcap with the PyPI `mcap` reader, decoding `cdr` channels with
`mcap-ros2-support` (from the file's own `ros2msg` schemas) and `json` channels with `json`, and
compares them with EXPECTED.json: {topic: [{"log_time": ns, "value": decoded}, ...]}, in file
order per topic. Also checks the encodings, the jsonschema schemas, the summary statistics and
the file's indexes and checksums (`check_structure`): every chunk CRC, the data section CRC and
the summary CRC; every chunk's summary ChunkIndex and its MessageIndex records, each index entry
pointing at its message; and that a log-time-ordered read through the chunk indexes yields the
same messages as the file-order read. Exits non-zero with a message naming the first mismatch.

With `--counts` (for files whose exact content the caller does not know, e.g. a campaign's) it
makes the same checks of every message and the summary, then prints one JSON line:
{"topics": {topic: messages}, "sources": {"human"|"policy": actions}, "header": {...}}.
"""

import json
import struct
import sys
import zlib

import zstandard
from mcap.decoder import DecoderFactory
from mcap.reader import make_reader
from mcap.records import Chunk, ChunkIndex, DataEnd, Footer, MessageIndex
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory as Ros2DecoderFactory

ROS2_TOPICS = {
    "/robot/joint_states": "sensor_msgs/msg/JointState",
    "/robot/ee_pose": "geometry_msgs/msg/PoseStamped",
    "/robot/command/ee_pose": "geometry_msgs/msg/PoseStamped",
    "/robot/command/gripper": "sensor_msgs/msg/JointState",
}


def ros2_schema(topic):
    """The ROS 2 schema a topic must have, or None for a Mulligan JSON topic."""
    if topic.startswith("/camera/"):
        return "sensor_msgs/msg/CompressedImage" if topic.endswith("/compressed") else "sensor_msgs/msg/Image"
    return ROS2_TOPICS.get(topic)


class JsonDecoderFactory(DecoderFactory):
    def decoder_for(self, message_encoding, schema):
        if message_encoding != "json":
            return None
        return lambda data: json.loads(data)


def ros2_as_json(schema_name, m):
    h = {"sec": m.header.stamp.sec, "nanosec": m.header.stamp.nanosec, "frame_id": m.header.frame_id}
    if schema_name == "sensor_msgs/msg/Image":
        return {**h, "height": m.height, "width": m.width, "encoding": m.encoding, "is_bigendian": m.is_bigendian,
                "step": m.step, "data": list(m.data)}
    if schema_name == "sensor_msgs/msg/CompressedImage":
        return {**h, "format": m.format, "data": list(m.data)}
    if schema_name == "sensor_msgs/msg/JointState":
        return {**h, "name": list(m.name), "position": list(m.position), "velocity": list(m.velocity),
                "effort": list(m.effort)}
    p, o = m.pose.position, m.pose.orientation
    return {**h, "position": [p.x, p.y, p.z], "orientation": [o.x, o.y, o.z, o.w]}


def fail(msg):
    print(f"FAIL: {msg}")
    sys.exit(1)


def check_structure(path, summary):
    """Checks the file record by record (linear read, CRCs validated) against its summary."""
    with open(path, "rb") as f:
        raw = f.read()
    # The data section CRC (StreamReader raises on a mismatch); chunk CRCs are checked below.
    chunks, indexes_after, footer = [], [], None
    for record in StreamReader(path, validate_crcs=True, emit_chunks=True).records:
        if isinstance(record, Chunk):
            chunks.append(record)
            indexes_after.append([])
        elif isinstance(record, MessageIndex):
            if not chunks:
                fail("a MessageIndex before any chunk")
            indexes_after[-1].append(record)
        elif isinstance(record, DataEnd) and record.data_section_crc == 0:
            fail("no data section CRC")
        elif isinstance(record, ChunkIndex):
            pass
        elif isinstance(record, Footer):
            footer = record
    if footer is None:
        fail("no footer")
    # The summary CRC covers the summary section and the footer up to the CRC itself.
    footer_at = len(raw) - 8 - (1 + 8 + 20)
    if footer.summary_crc != zlib.crc32(raw[footer.summary_start:footer_at + 1 + 8 + 16]):
        fail("summary CRC mismatch")
    stats, chunk_indexes = summary.statistics, summary.chunk_indexes
    if not (len(chunks) == len(chunk_indexes) == stats.chunk_count):
        fail(f"{len(chunks)} chunks, {len(chunk_indexes)} chunk indexes, statistics say {stats.chunk_count}")
    indexed = {}
    for i, (chunk, ci, message_indexes) in enumerate(zip(chunks, chunk_indexes, indexes_after)):
        if any(getattr(chunk, k) != getattr(ci, k) for k in
               ("message_start_time", "message_end_time", "uncompressed_size", "compression")):
            fail(f"chunk {i} does not match its chunk index: {chunk} / {ci}")
        start = ci.chunk_start_offset
        if raw[start] != 0x06 or ci.chunk_length != 1 + 8 + struct.unpack_from("<Q", raw, start + 1)[0]:
            fail(f"chunk index {i}: no chunk of {ci.chunk_length} bytes at {start}")
        if ci.compressed_size != len(chunk.data):
            fail(f"chunk {i}: compressed size {ci.compressed_size} != {len(chunk.data)}")
        if sorted(ci.message_index_offsets) != sorted(m.channel_id for m in message_indexes):
            fail(f"chunk {i}: message index offsets {ci.message_index_offsets} do not name its indexes")
        after = start + ci.chunk_length
        if ci.message_index_length != sum(9 + 6 + 16 * len(m.records) for m in message_indexes):
            fail(f"chunk {i}: message_index_length {ci.message_index_length}")
        for channel, offset in ci.message_index_offsets.items():
            if not after <= offset < after + ci.message_index_length or raw[offset] != 0x07:
                fail(f"chunk {i}: channel {channel}'s message index is not at {offset}")
            if struct.unpack_from("<H", raw, offset + 9)[0] != channel:
                fail(f"chunk {i}: the message index at {offset} is not channel {channel}'s")
        data = zstandard.decompress(chunk.data, chunk.uncompressed_size)
        if chunk.uncompressed_crc == 0 or zlib.crc32(data) != chunk.uncompressed_crc:
            fail(f"chunk {i}: CRC {chunk.uncompressed_crc} of {len(data)} bytes")
        times = []
        for m in message_indexes:
            for log_time, offset in m.records:
                op, length, channel, _seq, t = struct.unpack_from("<BQHIQ", data, offset)
                if (op, channel, t) != (0x05, m.channel_id, log_time):
                    fail(f"chunk {i}: index entry ({log_time}, {offset}) of channel {m.channel_id} "
                         f"points at opcode {op} channel {channel} time {t}")
                if offset + 9 + length > len(data):
                    fail(f"chunk {i}: message at {offset} overruns the chunk")
                times.append(log_time)
            indexed[m.channel_id] = indexed.get(m.channel_id, 0) + len(m.records)
        if times and (min(times), max(times)) != (chunk.message_start_time, chunk.message_end_time):
            fail(f"chunk {i}: time bounds {chunk.message_start_time}..{chunk.message_end_time}")
    if indexed != dict(stats.channel_message_counts):
        fail(f"message indexes count {indexed}, statistics {dict(stats.channel_message_counts)}")
    return len(chunks)


def read(path):
    """Every message of `path`, decoded and checked: ({topic: [{"log_time", "value"}]}, summary)."""
    got = {}
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True, decoder_factories=[Ros2DecoderFactory(), JsonDecoderFactory()])
        summary = reader.get_summary()
        if summary is None:
            fail("no summary section")
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
            topic = channel.topic
            want_schema = ros2_schema(topic)
            if want_schema is not None:
                if (channel.message_encoding, schema.encoding, schema.name) != ("cdr", "ros2msg", want_schema):
                    fail(f"{topic}: encoding {channel.message_encoding}, schema {schema.encoding} {schema.name}")
                value = ros2_as_json(schema.name, decoded)
            else:
                if (channel.message_encoding, schema.encoding) != ("json", "jsonschema"):
                    fail(f"{topic}: encoding {channel.message_encoding}, schema {schema.encoding}")
                js = json.loads(schema.data)
                if js.get("title") != schema.name or js.get("type") != "object":
                    fail(f"{topic}: schema {schema.name} is not a titled object schema: {js}")
                missing = [k for k in js.get("required", []) if k not in decoded]
                if missing:
                    fail(f"{topic}: message lacks required fields {missing}: {decoded}")
                value = decoded
            got.setdefault(topic, []).append({"log_time": message.log_time, "value": value})
        # Through the chunk indexes, in log time order: the same messages.
        by_time = sorted((c.topic, m.log_time, m.sequence, m.data) for _, c, m in reader.iter_messages())
        by_file = sorted((c.topic, m.log_time, m.sequence, m.data)
                         for _, c, m in reader.iter_messages(log_time_order=False))
        if by_time != by_file:
            fail(f"log-time-ordered read: {len(by_time)} messages, file order {len(by_file)}, or they differ")
    check_summary(summary, {topic: len(messages) for topic, messages in got.items()})
    return got, summary


def check_summary(summary, counts):
    """The summary's statistics agree with the messages read, and every chunk is zstd."""
    stats = summary.statistics
    by_topic = {summary.channels[cid].topic: n for cid, n in stats.channel_message_counts.items()}
    if by_topic != counts:
        fail(f"summary statistics {by_topic} != messages read {counts}")
    if stats.message_count != sum(counts.values()):
        fail(f"statistics.message_count {stats.message_count} != {sum(counts.values())}")
    if not summary.chunk_indexes or any(ci.compression != "zstd" for ci in summary.chunk_indexes):
        fail(f"chunks are not zstd: {[ci.compression for ci in summary.chunk_indexes]}")


def main():
    if len(sys.argv) != 3:
        fail(__doc__)
    path = sys.argv[1]
    got, summary = read(path)
    chunks = check_structure(path, summary)
    if sys.argv[2] == "--counts":
        sources = {}
        for m in got.get("/mulligan/action", []):
            sources[m["value"]["source"]] = sources.get(m["value"]["source"], 0) + 1
        header = got.get("/mulligan/header", [{}])[0].get("value")
        print(json.dumps({"topics": {t: len(ms) for t, ms in got.items()}, "sources": sources, "header": header}))
        return
    with open(sys.argv[2]) as f:
        expected = json.load(f)

    if sorted(got) != sorted(expected):
        fail(f"topics {sorted(got)} != expected {sorted(expected)}")
    counts = {}
    for topic, want in expected.items():
        have = got[topic]
        if len(have) != len(want):
            fail(f"{topic}: {len(have)} messages, expected {len(want)}")
        for i, (h, w) in enumerate(zip(have, want)):
            if h != w:
                fail(f"{topic}[{i}]: got {h}, expected {w}")
        counts[topic] = len(have)
    print(f"ok: {sum(counts.values())} messages on {len(counts)} channels in {chunks} zstd chunks, indexes and CRCs checked")


if __name__ == "__main__":
    main()
