"""Interop check of a Mulligan episode file with the reference Python MCAP readers.

usage: read_episode.py EPISODE.mcap EXPECTED.json
       read_episode.py EPISODE.mcap --counts

Reads every channel of EPISODE.mcap with the PyPI `mcap` reader, decoding `cdr` channels with
`mcap-ros2-support` (from the file's own `ros2msg` schemas) and `json` channels with `json`, and
compares them with EXPECTED.json: {topic: [{"log_time": ns, "value": decoded}, ...]}, in file
order per topic. Also checks the encodings, the jsonschema schemas and the summary statistics.
Exits non-zero with a message naming the first mismatch.

With `--counts` (for files whose exact content the caller does not know, e.g. a campaign's) it
makes the same checks of every message and the summary, then prints one JSON line:
{"topics": {topic: messages}, "sources": {"human"|"policy": actions}, "header": {...}}.
"""

import json
import sys

from mcap.decoder import DecoderFactory
from mcap.reader import make_reader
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


def read(path):
    """Every message of `path`, decoded and checked: ({topic: [{"log_time", "value"}]}, summary)."""
    got = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[Ros2DecoderFactory(), JsonDecoderFactory()])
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
    print(f"ok: {sum(counts.values())} messages on {len(counts)} channels in {len(summary.chunk_indexes)} zstd chunks")


if __name__ == "__main__":
    main()
