#!/usr/bin/env python3
"""A campaign's `train.command` that trains LeRobot's Diffusion Policy on the round's data and
deploys it as a contract-2 actor (hosts/learn/MODELS.md, "LeRobot's Diffusion Policy"):

    [train]
    command = "python /path/to/train_lerobot_diffusion.py --obs-layout ee.x,ee.y,ee.z,ee.qw,ee.qx,ee.qy,ee.qz,gripper.width,gripper.command -- --steps=20000 --batch_size=64"

Run by the campaign in `models/train/<round>-<arm>/` with `MULLIGAN_TRAIN_MANIFEST` naming
`train.json`, it
1. exports the episodes of the round's training data (the data manifest's episode ids) with their
   camera frames as a LeRobotDataset: `mulligan export lerobot --dir CAMPAIGN --episodes IDS`;
2. trains `lerobot-train --policy.type=diffusion` on it (CPU unless told otherwise), with
   `n_obs_steps = 1`, the campaign's chunk length H and executed actions h, the manifest's seed,
   and whatever follows `--` (e.g. `--steps`, `--batch_size`, `--policy.crop_shape=[84,84]`);
3. exports the trained policy with `lerobot_diffusion.py` to the actor path the manifest names.

The policy's state is the `--obs-layout` values: the export's `observation.state` is the robot's
whole observation, named in `meta/info.json` by the recordings' headers, so before training the
recipe keeps the values of those names (`--state-index` gives positions instead, for recordings
made before the headers named them; default there: the first as many as `--obs-layout` names) in
the data, `meta/info.json` (with their names) and `meta/stats.json`.

It writes no critic: use it for arms without one (hg-dagger, hg-dagger+mulligan; a critic arm
needs `train.command` to write a critic too). `--mulligan` is the runner binary (default
`$MULLIGAN_BIN`, else `mulligan` on PATH), `--campaign` the campaign folder (default: three
folders up, where the campaign runs the command). Needs `lerobot` and `onnx` in the Python that
runs it; FFmpeg for the video.
"""

import argparse
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent


def fail(message):
    sys.exit(f"train_lerobot_diffusion.py: {message}")


def run(cmd, **kw):
    print("+", " ".join(str(c) for c in cmd), flush=True)
    r = subprocess.run([str(c) for c in cmd], **kw)
    if r.returncode != 0:
        fail(f"{cmd[0]} exited {r.returncode}")


def state_index(text, count):
    """`--state-index`: comma-separated positions in the robot's observation, or `A-B`."""
    if text is None:
        return list(range(count))
    try:
        if "-" in text:
            lo, hi = (int(x) for x in text.split("-"))
            index = list(range(lo, hi + 1))
        else:
            index = [int(x) for x in text.split(",")]
    except ValueError:
        fail(f"--state-index {text!r}: not positions (e.g. 0-8 or 0,1,2)")
    if len(index) != count or min(index) < 0:
        fail(f"--state-index {text!r}: {len(index)} positions for the {count} --obs-layout names")
    return index


def named_index(dataset, names):
    """Where the `names` are in the export's `observation.state`, by the names `info.json` gives
    it; None if it gives none."""
    have = json.load(open(dataset / "meta/info.json"))["features"]["observation.state"].get("names")
    if not have:
        return None
    missing = [n for n in names if n not in have]
    if missing:
        fail(f"--obs-layout names {missing}, which the robot's observation lacks (it has {have})")
    return [have.index(n) for n in names]


def keep_state(dataset, index, names):
    """Keeps `observation.state`'s values at `index` (named `names`) in the dataset's data files,
    `meta/info.json` and `meta/stats.json`."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    info_path, stats_path = dataset / "meta/info.json", dataset / "meta/stats.json"
    info, stats = json.load(open(info_path)), json.load(open(stats_path))
    width = info["features"]["observation.state"]["shape"][0]
    if max(index) >= width:
        fail(f"--state-index: position {max(index)}, but the robot's observation has {width} values")
    for path in sorted(dataset.glob("data/*/*.parquet")):
        table = pq.read_table(path)
        column = table.column("observation.state").to_pylist()
        kept = pa.array([[row[i] for i in index] for row in column], type=pa.list_(pa.float32()))
        at = table.schema.get_field_index("observation.state")
        pq.write_table(table.set_column(at, "observation.state", kept), path)
    info["features"]["observation.state"].update(shape=[len(index)], names=list(names))
    for key, values in stats["observation.state"].items():
        if key != "count":
            stats["observation.state"][key] = [values[i] for i in index]
    json.dump(info, open(info_path, "w"), indent=2)
    json.dump(stats, open(stats_path, "w"), indent=2)


def main():
    args, passthrough = sys.argv[1:], []
    if "--" in args:
        i = args.index("--")
        args, passthrough = args[:i], args[i + 1:]
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--obs-layout", required=True, help="comma-separated names of the robot's observation values")
    p.add_argument("--state-index", help="positions of the --obs-layout values in the robot's observation "
                   "(comma-separated or A-B; default: the first ones)")
    p.add_argument("--mulligan", default=os.environ.get("MULLIGAN_BIN", "mulligan"))
    p.add_argument("--campaign", default="../../..")
    p.add_argument("--device", default="cpu")
    a = p.parse_args(args)
    manifest_path = os.environ.get("MULLIGAN_TRAIN_MANIFEST")
    if not manifest_path:
        fail("MULLIGAN_TRAIN_MANIFEST is not set (a campaign runs this as its train.command)")
    job = json.load(open(manifest_path))
    if job.get("format") != "mulligan-train":
        fail(f"{manifest_path}: not a mulligan-train manifest")
    if job["outputs"].get("critic"):
        fail("this arm needs a critic, which a LeRobot Diffusion Policy does not give (use an arm without one)")
    data = json.load(open(job["data_manifest"]))
    ids = [str(e["id"]) for e in data["episodes"]]
    work = Path(manifest_path).resolve().parent
    dataset, trained = work / "lerobot-dataset", work / "lerobot-train"
    for d in (dataset, trained):
        if d.exists():
            shutil.rmtree(d)
    mulligan = shutil.which(a.mulligan) or a.mulligan
    run([mulligan, "export", "lerobot", "--dir", Path(a.campaign).resolve(), "--out", dataset,
         "--episodes", ",".join(ids)])
    names = a.obs_layout.split(",")
    by_name = None if a.state_index is not None else named_index(dataset, names)
    keep_state(dataset, by_name if by_name is not None else state_index(a.state_index, len(names)), names)
    h, hh = int(job["horizon"]), int(job["exec_horizon"])
    env = dict(os.environ, HF_HUB_OFFLINE="1")
    run([sys.executable, "-m", "lerobot.scripts.lerobot_train",
         "--dataset.repo_id=mulligan/train", f"--dataset.root={dataset}", "--dataset.video_backend=pyav",
         "--policy.type=diffusion", f"--policy.device={a.device}", "--policy.push_to_hub=false",
         "--policy.n_obs_steps=1", f"--policy.horizon={h}", f"--policy.n_action_steps={hh}",
         f"--policy.drop_n_last_frames={h - hh}", f"--seed={int(job['seed']) % 2**31}",
         f"--output_dir={trained}", "--wandb.enable=false", "--num_workers=0", *passthrough], env=env)
    info = json.load(open(dataset / "meta/info.json"))
    cameras = [k for k, f in info["features"].items() if f.get("dtype") == "video"]
    cmd = [sys.executable, HERE / "lerobot_diffusion.py", "--policy", trained / "checkpoints/last/pretrained_model",
           "--stats", dataset / "meta/stats.json", "--obs-layout", a.obs_layout, "--out", job["outputs"]["actor"]]
    for key in cameras:
        cmd += ["--camera", f"{key}={key.removeprefix('observation.images.')}"]
    run(cmd, env=env)


if __name__ == "__main__":
    main()
