"""Reads a `mulligan-dataset` export with numpy alone, as a PyTorch trainer would.

usage: read_dataset.py EXPORT_DIR EXPECTED.json

Checks every column listed in manifest.json (dtype, shape, the manifest's counts) and compares
the rows with EXPECTED.json: a list of frames {episode, step, source, observation, action,
reward, done, terminated, stage, in_d_h} (null in a vector stands for NaN).
"""

import json
import math
import os
import sys

import numpy as np


def fail(msg):
    print(f"FAIL: {msg}")
    sys.exit(1)


def same(a, b):
    if b is None:
        return math.isnan(a)
    return a == b


def main():
    if len(sys.argv) != 3:
        fail(__doc__)
    root = sys.argv[1]
    with open(os.path.join(root, "manifest.json")) as f:
        manifest = json.load(f)
    with open(sys.argv[2]) as f:
        expected = json.load(f)
    if (manifest["format"], manifest["version"]) != ("mulligan-dataset", 1):
        fail(f"format {manifest['format']} {manifest['version']}")
    cols = {}
    for file, spec in manifest["columns"].items():
        a = np.load(os.path.join(root, file), allow_pickle=False)
        if a.dtype != np.dtype(spec["dtype"]) or list(a.shape) != spec["shape"]:
            fail(f"{file}: {a.dtype} {a.shape}, manifest says {spec}")
        cols[file.removesuffix(".npy")] = a
    n = manifest["frames"]
    if n != len(expected) or cols["episode"].shape != (n,):
        fail(f"{n} frames, expected {len(expected)}")
    if cols["observation"].shape[1:] != (manifest["observation_dim"],):
        fail("observation_dim")
    stages = manifest["stages"]
    sources = manifest["source_codes"]
    for i, w in enumerate(expected):
        got = {
            "episode": int(cols["episode"][i]),
            "step": int(cols["step"][i]),
            "source": sources[int(cols["source"][i])],
            "reward": float(cols["reward"][i]),
            "done": bool(cols["done"][i]),
            "terminated": bool(cols["terminated"][i]),
            "stage": None if cols["stage"][i] < 0 else stages[int(cols["stage"][i])],
            "in_d_h": bool(cols["in_d_h"][i]),
        }
        for k, v in got.items():
            if v != w[k]:
                fail(f"row {i} {k}: {v} != {w[k]}")
        for k in ("observation", "action"):
            row = cols[k][i].tolist()
            if len(row) != len(w[k]) or not all(same(a, b) for a, b in zip(row, w[k])):
                fail(f"row {i} {k}: {row} != {w[k]}")
    d_h = cols["d_h_index"].tolist()
    if d_h != [i for i, w in enumerate(expected) if w["in_d_h"]] or manifest["d_h_frames"] != len(d_h):
        fail(f"d_h_index {d_h}")
    for ep in manifest["episodes"]:
        rows = cols["episode"][ep["first_row"]: ep["first_row"] + ep["frames"]]
        if not (rows == ep["id"]).all() or (cols["episode"] == ep["id"]).sum() != ep["frames"]:
            fail(f"episode {ep}")
    print(f"ok: {n} frames ({len(d_h)} in D_h) from {len(manifest['episodes'])} episodes")


if __name__ == "__main__":
    main()
