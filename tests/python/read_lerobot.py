"""Checks a LeRobotDataset v3.0 written by `mulligan export lerobot` against the campaign's own
recordings, value for value.

usage: read_lerobot.py DATASET CAMPAIGN.sqlite [--lerobot]

With pyarrow and pandas (the default suite): `meta/info.json` (version, totals, a feature per
data column with its dtype and shape), `meta/tasks.parquet` read by pandas with the task string
as its index, the episodes' rows (contiguous `dataset_from_index`/`dataset_to_index`), and every
frame of every episode against its MCAP file (read with the PyPI `mcap` reader): Mulligan's
float64 observation and action exactly, LeRobot's float32 `observation.state` and `action` as
those values rounded, the human flag, `timestamp = frame_index / fps`, `index` the global row,
done and success on the last frame only.

With `--lerobot` (`cargo xtask test-interop`, in a venv with the real `lerobot`): the same
dataset through `LeRobotDataset(repo_id, root=DATASET, video_backend="pyav")`, every item's
tensors equal to the rows, and `delta_timestamps` windows equal to the neighbouring rows of the
episode with their padding flags. Prints one JSON line of counts; exits non-zero naming the first
mismatch.
"""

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


def recorded(path):
    """The observations and actions of an episode's MCAP file, by step."""
    obs, act = {}, []
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(topics=["/mulligan/observation", "/mulligan/action"]):
            body = json.loads(message.data)
            if channel.topic == "/mulligan/observation":
                obs[body["step"]] = [np.nan if v is None else v for v in body["values"]]
            else:
                act.append((body["step"], body["source"], body["values"]))
    return [(obs[step], source, values) for step, source, values in act]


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
    features = info["features"]
    if set(features) != set(data):
        fail(f"features {sorted(features)} vs columns {sorted(data)}")
    n = len(data["index"])
    if n != info["total_frames"] or data["index"] != list(range(n)):
        fail(f"index is not 0..{info['total_frames']}")
    store = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    frames = 0
    expected_from = 0
    for e in episodes:
        i, lo, hi = e["episode_index"], e["dataset_from_index"], e["dataset_to_index"]
        if lo != expected_from or hi - lo != e["length"]:
            fail(f"episode {i}: rows {lo}..{hi}, length {e['length']}")
        expected_from = hi
        (path,) = store.execute("SELECT mcap_path FROM episodes WHERE id = ?", (e["mulligan/episode_id"],)).fetchone()
        want = recorded(path)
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
    out = {"episodes": len(episodes), "frames": frames, "fps": fps}
    if use_lerobot:
        out.update(through_lerobot(root, data, episodes, fps))
    print(json.dumps(out))


def through_lerobot(root, data, episodes, fps):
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
    return {"lerobot_items": len(ds), "windows": windows}


if __name__ == "__main__":
    main()
