"""Export throughput: `mulligan export lerobot` against LeRobot's own writer on the same episodes,
in the same run (`cargo xtask bench-interop`, in the interop venv with the real `lerobot`).

usage: bench_export.py MULLIGAN CAMPAIGN_DIR WORK_DIR [--repeats N] [--cameras CAMERA_DATASET]

Ours: the wall time of `mulligan export lerobot --dir CAMPAIGN_DIR` (reading the store and every
episode's MCAP, checking their sha256, writing the dataset). LeRobot's: `LeRobotDataset.create`,
`add_frame` per frame and `save_episode` per episode, then `finalize`, given the same frames
already in memory (read from our export first, not timed), with the same numeric features
(`mulligan.purpose`, a string, left out), no video. Prints each run, the medians and the ratio
(frames per second, ours over LeRobot's).

With `--cameras CAMERA_DATASET` (the built `hosts/lerobot/examples/camera_dataset`), the same
with video: a recorded store of two cameras (96x64 and 64x64, 10 episodes of 100 frames)
exported with AV1 video by ours (`--export-only`, the export's own time: reading the store and
the recordings, decoding the frames, FFmpeg's SVT-AV1) and by LeRobot's writer (the same
frames, decoded from our videos beforehand, not timed; `use_videos=True`, its own SVT-AV1
encoding through PyAV). Prints frames per second, the raw video megabytes (RGB) encoded per
second, and the ratio.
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


def frames_of(reference):
    """A dataset's info, task, features and frames (numbers, and camera frames as HWC uint8
    arrays decoded with PyAV), by episode."""
    info = json.loads((reference / "meta/info.json").read_text())
    data = pq.ParquetDataset(sorted(str(p) for p in (reference / "data").glob("*/*.parquet"))).read().to_pydict()
    task = pq.read_table(reference / "meta/tasks.parquet").to_pandas().index[0]
    defaults = {"timestamp", "frame_index", "episode_index", "index", "task_index"}
    features = {
        k: {**v, "shape": tuple(v["shape"])}
        for k, v in info["features"].items()
        if k not in defaults and v["dtype"] != "string"
    }
    videos = {}
    for key, f in features.items():
        if f["dtype"] == "video":
            import av

            path = reference / f"videos/{key}/chunk-000/file-000.mp4"
            with av.open(str(path)) as container:
                videos[key] = [fr.to_ndarray(format="rgb24") for fr in container.decode(video=0)]
    frames = len(data["index"])
    episodes = []
    for k in range(frames):
        if data["frame_index"][k] == 0:
            episodes.append([])
        row = {}
        for name, f in features.items():
            if f["dtype"] == "video":
                row[name] = videos[name][k]
                continue
            value = np.asarray(data[name][k], dtype=f["dtype"] if f["dtype"] != "bool" else bool)
            row[name] = value.reshape(f["shape"])
        episodes[-1].append(row)
    for f in features.values():
        f.pop("info", None)
    return info, task, features, frames, episodes


def lerobot_writes(work, name, info, task, features, episodes, repeats):
    """LeRobot's writer on the same frames: seconds of each run."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    use_videos = any(f["dtype"] == "video" for f in features.values())
    theirs = []
    for i in range(repeats):
        out = work / f"{name}-{i}"
        shutil.rmtree(out, ignore_errors=True)
        t = time.perf_counter()
        ds = LeRobotDataset.create("mulligan/bench", fps=info["fps"], root=out, robot_type="mujoco-sim", features=features, use_videos=use_videos)
        for ep in episodes:
            for row in ep:
                ds.add_frame({**row, "task": task})
            ds.save_episode()
        ds.finalize()
        theirs.append(time.perf_counter() - t)
    return theirs


def cameras(example, work, repeats):
    """The export with video, ours against LeRobot's writer."""
    cam = work / "cameras"
    shutil.rmtree(cam, ignore_errors=True)
    subprocess.run([example, str(cam), "--episodes", "10", "--steps", "100"], check=True, capture_output=True)
    ours = []
    for i in range(repeats):
        out = work / f"cameras-ours-{i}"
        shutil.rmtree(out, ignore_errors=True)
        run = subprocess.run([example, str(cam), "--export-only", str(out)], check=True, capture_output=True, text=True)
        ours.append(json.loads(run.stdout)["seconds"])
    info, task, features, frames, episodes = frames_of(work / "cameras-ours-0")
    theirs = lerobot_writes(work, "cameras-lerobot", info, task, features, episodes, repeats)
    mb = sum(int(np.prod(f["shape"])) for f in features.values() if f["dtype"] == "video") * frames / 1e6
    a, b = statistics.median(ours), statistics.median(theirs)
    print(json.dumps({"frames": frames, "video_mb": mb, "ours_s": ours, "lerobot_s": theirs, "ratio": b / a}))
    print(f"export with 2 cameras (AV1) of {frames} frames: mulligan {frames / a:,.0f} frames/s, {mb / a:.1f} MB/s of raw "
          f"video (median of {repeats}); LeRobot's writer {frames / b:,.0f} frames/s, {mb / b:.1f} MB/s; ratio {b / a:.2f}x "
          f"(higher: ours faster)")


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
    info, task, features, frames, episodes = frames_of(work / "ours-0")
    theirs = lerobot_writes(work, "lerobot", info, task, features, episodes, repeats)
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
    if "--cameras" in sys.argv:
        cameras(sys.argv[sys.argv.index("--cameras") + 1], work, repeats)


if __name__ == "__main__":
    main()
