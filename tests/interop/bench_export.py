"""Export throughput: `mulligan export lerobot` against LeRobot's own writer on the same episodes,
in the same run (`cargo xtask bench-interop`, in the interop venv with the real `lerobot`).

usage: bench_export.py MULLIGAN CAMPAIGN_DIR WORK_DIR [--repeats N]

Ours: the wall time of `mulligan export lerobot --dir CAMPAIGN_DIR` (reading the store and every
episode's MCAP, checking their sha256, writing the dataset). LeRobot's: `LeRobotDataset.create`,
`add_frame` per frame and `save_episode` per episode, then `finalize`, given the same frames
already in memory (read from our export first, not timed), with the same numeric features
(`mulligan.purpose`, a string, left out), no video. Prints each run, the medians and the ratio
(frames per second, ours over LeRobot's).
"""

import json
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq


def main():
    mulligan, campaign, work = sys.argv[1], Path(sys.argv[2]), Path(sys.argv[3])
    repeats = int(sys.argv[sys.argv.index("--repeats") + 1]) if "--repeats" in sys.argv else 3
    work.mkdir(parents=True, exist_ok=True)
    ours = []
    for i in range(repeats):
        out = work / f"ours-{i}"
        shutil.rmtree(out, ignore_errors=True)
        t = time.perf_counter()
        subprocess.run([mulligan, "export", "lerobot", "--dir", str(campaign), "--out", str(out)], check=True, capture_output=True)
        ours.append(time.perf_counter() - t)
    reference = work / "ours-0"
    info = json.loads((reference / "meta/info.json").read_text())
    data = pq.ParquetDataset(sorted(str(p) for p in (reference / "data").glob("*/*.parquet"))).read().to_pydict()
    task = pq.read_table(reference / "meta/tasks.parquet").to_pandas().index[0]
    defaults = {"timestamp", "frame_index", "episode_index", "index", "task_index"}
    features = {
        k: {**v, "shape": tuple(v["shape"])}
        for k, v in info["features"].items()
        if k not in defaults and v["dtype"] != "string"
    }
    frames = len(data["index"])
    episodes = []
    for k in range(frames):
        if data["frame_index"][k] == 0:
            episodes.append([])
        row = {}
        for name, f in features.items():
            value = np.asarray(data[name][k], dtype=f["dtype"] if f["dtype"] != "bool" else bool)
            row[name] = value.reshape(f["shape"])
        episodes[-1].append(row)
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    theirs = []
    for i in range(repeats):
        out = work / f"lerobot-{i}"
        shutil.rmtree(out, ignore_errors=True)
        t = time.perf_counter()
        ds = LeRobotDataset.create("mulligan/bench", fps=info["fps"], root=out, robot_type="mujoco-sim", features=features, use_videos=False)
        for ep in episodes:
            for row in ep:
                ds.add_frame({**row, "task": task})
            ds.save_episode()
        ds.finalize()
        theirs.append(time.perf_counter() - t)
    a, b = statistics.median(ours), statistics.median(theirs)
    print(json.dumps({
        "frames": frames,
        "episodes": len(episodes),
        "ours_s": ours,
        "lerobot_s": theirs,
        "ours_frames_per_s": frames / a,
        "lerobot_frames_per_s": frames / b,
        "ratio": b / a,
    }))
    print(f"export of {frames} frames ({len(episodes)} episodes): mulligan {frames / a:,.0f} frames/s (median of {repeats}), "
          f"LeRobot's writer {frames / b:,.0f} frames/s; ratio {b / a:.2f}x (higher: ours faster)")


if __name__ == "__main__":
    main()
