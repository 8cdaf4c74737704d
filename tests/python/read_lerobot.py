"""Checks a LeRobotDataset v3.0 written by `mulligan export lerobot` against the campaign's own
recordings, value for value.

usage: read_lerobot.py DATASET CAMPAIGN.sqlite [--lerobot]

With pyarrow and pandas (the default suite): `meta/info.json` (version, totals, a feature per
data column with its dtype and shape), `meta/tasks.parquet` read by pandas with the task string
as its index, the episodes' rows (contiguous `dataset_from_index`/`dataset_to_index`), and every
frame of every episode against its MCAP file (read with the PyPI `mcap` reader): Mulligan's
float64 observation and action exactly, LeRobot's float32 `observation.state` and `action` as
those values rounded, the human flag, `timestamp = frame_index / fps`, `index` the global row,
done and success on the last frame only. Each camera feature (`observation.images.NAME`, dtype
`video`): its MP4 files decoded with PyAV, and every episode's frames (from its
`videos/KEY/from_timestamp`) compared with the camera frame the recording holds at that
frame's observation (the latest at or before it; decoded with `mcap-ros2-support`, PNG and JPEG
with Pillow), within what lossy coding changes (a mean of 12 levels of 255) and nearer to it than
to the camera's neighbouring frames.

With `--lerobot` (`cargo xtask test-interop`, in a venv with the real `lerobot`): the same
dataset through `LeRobotDataset(repo_id, root=DATASET, video_backend="pyav")`, every item's
tensors equal to the rows, and `delta_timestamps` windows equal to the neighbouring rows of the
episode with their padding flags, and each camera's frames as LeRobot decodes them against the
recording's. Prints one JSON line of counts; exits non-zero naming the first
mismatch.
"""

import io
import json
import sqlite3
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
from mcap.reader import make_reader


def fail(message):
    raise SystemExit(f"read_lerobot: {message}")


def recorded(path, with_steps=False):
    """The observations and actions of an episode's MCAP file, by step (with the step first if
    `with_steps`)."""
    obs, act = {}, []
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(topics=["/mulligan/observation", "/mulligan/action"]):
            body = json.loads(message.data)
            if channel.topic == "/mulligan/observation":
                obs[body["step"]] = [np.nan if v is None else v for v in body["values"]]
            else:
                act.append((body["step"], body["source"], body["values"]))
    if with_steps:
        return [(step, source, values) for step, source, values in act]
    return [(obs[step], source, values) for step, source, values in act]


def layout(path):
    """The names of the observation's values the episode's header gives, or None."""
    with open(path, "rb") as f:
        for _, _, message in make_reader(f).iter_messages(topics=["/mulligan/header"]):
            return json.loads(message.data).get("observation_layout")
    return None


def camera_frames(path, cameras):
    """Per camera of `cameras`: the recording's frames as (log time, RGB array), in time order;
    and each step's observation log time."""
    from mcap_ros2.decoder import DecoderFactory
    from PIL import Image

    frames = {c: [] for c in cameras}
    step_time = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, message in reader.iter_messages(topics=["/mulligan/observation"]):
            step_time.setdefault(json.loads(message.data)["step"], message.log_time)
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        topics = [f"/camera/{c}/image_raw{s}" for c in cameras for s in ("", "/compressed")]
        for _, channel, message, m in reader.iter_decoded_messages(topics=topics):
            name = channel.topic.split("/")[2]
            if channel.topic.endswith("/compressed"):
                rgb = np.asarray(Image.open(io.BytesIO(bytes(m.data))).convert("RGB"))
            else:
                channels = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1}[m.encoding]
                rows = np.frombuffer(bytes(m.data), dtype=np.uint8).reshape(m.height, m.step)
                px = rows[:, : m.width * channels].reshape(m.height, m.width, channels)
                rgb = {"rgb8": px, "rgba8": px[..., :3], "bgr8": px[..., ::-1], "bgra8": px[..., 2::-1]}.get(
                    m.encoding, np.repeat(px, 3, axis=2) if channels == 1 else px
                )
            frames[name].append((message.log_time, rgb))
    for c in cameras:
        frames[c].sort(key=lambda f: f[0])
    return frames, step_time


def at(frames, t):
    """The camera frame shown at time `t` (the latest at or before it, the first before any),
    with the frames before and after it that differ from it (for telling them apart)."""
    chosen = 0
    for j, (log_time, _) in enumerate(frames):
        if log_time > t:
            break
        chosen = j
    want = frames[chosen][1]
    before = next((rgb for _, rgb in reversed(frames[:chosen]) if not np.array_equal(rgb, want)), None)
    after = next((rgb for _, rgb in frames[chosen + 1:] if not np.array_equal(rgb, want)), None)
    return want, [n for n in (before, after) if n is not None]


def video(root, key, chunk, file, cache={}):
    """Every frame of a video file as RGB, decoded with PyAV, by frame number."""
    import av

    path = root / f"videos/{key}/chunk-{chunk:03d}/file-{file:03d}.mp4"
    if path not in cache:
        with av.open(str(path)) as container:
            cache[path] = [f.to_ndarray(format="rgb24") for f in container.decode(video=0)]
    return cache[path]


def near(got, frame, what):
    """Lossy coding keeps a frame within a few levels of its source, and nearer to it than to
    the camera's other frames around it that differ from it by more than that (so the right
    frame is at the right time)."""
    want, neighbours = frame
    if got.shape != want.shape:
        fail(f"{what}: shape {got.shape}, the recording's {want.shape}")
    distance = lambda other: np.abs(got.astype(float) - other.astype(float)).mean()
    mean = distance(want)
    if mean > 12.0:
        fail(f"{what}: a mean of {mean:.2f} levels from the recording's frame")
    for n in neighbours:
        # Only where the neighbour differs from the frame by more than the coding does.
        gap = np.abs(want.astype(float) - n.astype(float)).mean()
        if gap > 2 * mean and distance(n) <= mean:
            fail(f"{what}: as near to a neighbouring camera frame ({distance(n):.2f}) as to its own ({mean:.2f})")


def check_cameras(root, info, episodes, store, fps):
    """Every camera frame of every episode against the recording's."""
    keys = [k for k, f in info["features"].items() if f["dtype"] == "video"]
    cameras = {k: k.removeprefix("observation.images.") for k in keys}
    checked = 0
    for e in episodes:
        (path,) = store.execute("SELECT mcap_path FROM episodes WHERE id = ?", (e["mulligan/episode_id"],)).fetchone()
        steps = [s for s, _, _ in recorded(path, with_steps=True)]
        frames, step_time = camera_frames(path, list(cameras.values()))
        for key, name in cameras.items():
            h, w, _ = info["features"][key]["shape"]
            decoded = video(root, key, e[f"videos/{key}/chunk_index"], e[f"videos/{key}/file_index"])
            first = round(e[f"videos/{key}/from_timestamp"] * fps)
            if round(e[f"videos/{key}/to_timestamp"] * fps) - first != e["length"]:
                fail(f"episode {e['episode_index']}: {key} spans {e[f'videos/{key}/from_timestamp']}..{e[f'videos/{key}/to_timestamp']} s for {e['length']} frames")
            for k, step in enumerate(steps):
                want = at(frames[name], step_time[step])
                near(decoded[first + k], want, f"episode {e['episode_index']} frame {k} {key}")
                checked += 1
    return {"camera_frames": checked}


def main():
    root, db = Path(sys.argv[1]), sys.argv[2]
    use_lerobot = "--lerobot" in sys.argv[3:]
    info = json.loads((root / "meta/info.json").read_text())
    if info["codebase_version"] != "v3.0":
        fail(f"codebase_version {info['codebase_version']}")
    fps = info["fps"]
    tasks = pd.read_parquet(root / "meta/tasks.parquet")
    if list(tasks["task_index"]) != [0] or not isinstance(tasks.index[0], str) or len(tasks.index[0]) < 10:
        fail(f"tasks.parquet: {tasks!r} (the task string must be the index)")
    episodes = pq.read_table(root / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
    data = pq.ParquetDataset(sorted(str(p) for p in (root / "data").glob("*/*.parquet"))).read().to_pydict()
    features = {k: f for k, f in info["features"].items() if f["dtype"] != "video"}
    if set(features) != set(data):
        fail(f"features {sorted(features)} vs columns {sorted(data)}")
    n = len(data["index"])
    if n != info["total_frames"] or data["index"] != list(range(n)):
        fail(f"index is not 0..{info['total_frames']}")
    store = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    frames = 0
    expected_from = 0
    layouts = []
    for e in episodes:
        i, lo, hi = e["episode_index"], e["dataset_from_index"], e["dataset_to_index"]
        if lo != expected_from or hi - lo != e["length"]:
            fail(f"episode {i}: rows {lo}..{hi}, length {e['length']}")
        expected_from = hi
        (path,) = store.execute("SELECT mcap_path FROM episodes WHERE id = ?", (e["mulligan/episode_id"],)).fetchone()
        want = recorded(path)
        layouts.append(layout(path))
        if len(want) != hi - lo:
            fail(f"episode {i}: {hi - lo} rows, its MCAP has {len(want)} frames")
        for k, (o, source, a) in enumerate(want):
            r = lo + k
            checks = [
                (data["mulligan.observation"][r], o, "mulligan.observation"),
                (data["mulligan.action"][r], a, "mulligan.action"),
                (data["observation.state"][r], list(np.float32(o)), "observation.state"),
                (data["action"][r], list(np.float32(a)), "action"),
            ]
            for got, exp, name in checks:
                if not np.array_equal(np.asarray(got, dtype=float), np.asarray(exp, dtype=float), equal_nan=True):
                    fail(f"episode {i} frame {k}: {name} {got} != {exp}")
            last = k + 1 == len(want)
            row = {c: data[c][r] for c in ("episode_index", "frame_index", "intervention", "next.done", "next.success", "timestamp")}
            exp_row = {
                "episode_index": i,
                "frame_index": k,
                "intervention": source == "human",
                "next.done": last,
                "next.success": last and e["mulligan/success"],
                "timestamp": float(np.float32(k / fps)),
            }
            if row != exp_row or data["complementary_info.is_intervention"][r] != (source == "human"):
                fail(f"episode {i} frame {k}: {row} != {exp_row}")
            frames += 1
    if frames != n:
        fail(f"{frames} frames checked, {n} rows")
    # The state's names: the recordings' observation layout where they all give the same one.
    names = layouts[0] if layouts and all(l == layouts[0] for l in layouts) else None
    for key in ("observation.state", "mulligan.observation"):
        if info["features"][key]["names"] != names:
            fail(f"info.json {key} names {info['features'][key]['names']}, the recordings' {names}")
    out = {"episodes": len(episodes), "frames": frames, "fps": fps, "state_names": names is not None}
    out.update(check_cameras(root, info, episodes, store, fps))
    if use_lerobot:
        out.update(through_lerobot(root, info, data, episodes, store, fps))
    print(json.dumps(out))


def through_lerobot(root, info, data, episodes, store, fps):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("mulligan/export", root=root, video_backend="pyav")
    if len(ds) != len(data["index"]) or ds.num_episodes != len(episodes) or ds.fps != fps:
        fail(f"LeRobotDataset: {len(ds)} frames, {ds.num_episodes} episodes, {ds.fps} fps")
    for r in range(len(ds)):
        item = ds[r]
        for name in ("observation.state", "action", "mulligan.observation", "mulligan.action"):
            if not np.array_equal(item[name].numpy(), np.asarray(data[name][r], dtype=item[name].numpy().dtype)):
                fail(f"LeRobotDataset[{r}].{name}")
        if item["task"] == 0 or not isinstance(item["task"], str):
            fail(f"LeRobotDataset[{r}].task is {item['task']!r}")
    # Camera frames as LeRobot decodes them (float CHW in [0, 1]) against the recordings'.
    keys = [k for k, f in info["features"].items() if f["dtype"] == "video"]
    images = 0
    for e in episodes if keys else []:
        (path,) = store.execute("SELECT mcap_path FROM episodes WHERE id = ?", (e["mulligan/episode_id"],)).fetchone()
        steps = [s for s, _, _ in recorded(path, with_steps=True)]
        frames, step_time = camera_frames(path, [k.removeprefix("observation.images.") for k in keys])
        for k, step in enumerate(steps):
            item = ds[e["dataset_from_index"] + k]
            for key in keys:
                got = (item[key].numpy().transpose(1, 2, 0) * 255.0).round()
                want = at(frames[key.removeprefix("observation.images.")], step_time[step])
                near(got, want, f"LeRobotDataset[{e['dataset_from_index'] + k}].{key}")
                images += 1
    deltas = {"action": [-1 / fps, 0.0, 1 / fps, 2 / fps]}
    windowed = LeRobotDataset("mulligan/export", root=root, video_backend="pyav", delta_timestamps=deltas)
    windows = 0
    for e in episodes[:5]:
        lo, hi = e["dataset_from_index"], e["dataset_to_index"]
        for r in (lo, hi - 1, (lo + hi) // 2):
            item = windowed[r]
            for j, d in enumerate((-1, 0, 1, 2)):
                q = min(max(r + d, lo), hi - 1)
                pad = not (lo <= r + d < hi)
                if bool(item["action_is_pad"][j]) != pad or not np.array_equal(
                    item["action"][j].numpy(), np.asarray(data["action"][q], dtype=np.float32)
                ):
                    fail(f"window at row {r}, offset {d}")
            windows += 1
    return {"lerobot_items": len(ds), "windows": windows, "lerobot_images": images}


if __name__ == "__main__":
    main()
