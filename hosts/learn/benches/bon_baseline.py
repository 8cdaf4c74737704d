#!/usr/bin/env python3
"""Baseline of benches/bon.rs: one best-of-N step with onnxruntime-python on the same ONNX files,
batches and DDIM coefficients (one intra-op thread, ORT_ENABLE_ALL). Prints JSON timings and, for
the Rust side's seed-0 noise, the chosen sample and chunk (the bench compares them).

With `images` in the job (`{camera: {"path": RAW, "width": W, "height": H}}`, each RAW file one
RGB frame, rows top to bottom) the models see cameras: every query makes each frame channel first
(and repeats it N times for `per_sample` models, once for `shared`), as the runner does per
decision, and feeds it to every call of the actor and the critic."""

import json
import sys
import time

import numpy as np
import onnxruntime as ort


def main():
    job = json.load(open(sys.argv[1]))
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    so.inter_op_num_threads = 1
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    actor = ort.InferenceSession(job["actor"], so, providers=["CPUExecutionProvider"])
    critic = ort.InferenceSession(job["critic"], so, providers=["CPUExecutionProvider"])
    n, h, a, hh = job["n"], job["horizon"], job["act_dim"], job["exec_horizon"]
    obs = np.tile(np.asarray(job["obs"], dtype=np.float32), (n, 1))
    steps = job["steps"]
    frames = {name: np.fromfile(f["path"], dtype=np.uint8).reshape(f["height"], f["width"], 3)
              for name, f in job.get("images", {}).items()}
    shared = job.get("image_batch") == "shared"

    def images():
        out = {}
        for name, f in frames.items():
            chw = np.ascontiguousarray(f.transpose(2, 0, 1))[None]
            out[f"image.{name}"] = chw if shared else np.repeat(chw, n, axis=0)
        return out

    actor_in = {i.name for i in actor.get_inputs()}
    critic_in = {i.name for i in critic.get_inputs()}

    def bon(seed, noise=None):
        x = np.random.default_rng(seed).standard_normal((n, h, a)).astype(np.float32) if noise is None else noise
        seen = images()
        feeds = {k: v for k, v in dict(seen, obs=obs).items() if k in actor_in}
        for t, sa, s1a, sap, s1ap in steps:
            ts = np.full(n, t, dtype=np.int64)
            eps = actor.run(["noise"], dict(feeds, noisy_action=x, timestep=ts))[0]
            x0 = np.clip((x - np.float32(s1a) * eps) / np.float32(sa), -1.0, 1.0)
            x = np.float32(sap) * x0 + np.float32(s1ap) * eps
        cfeeds = {k: v for k, v in dict(seen, obs=obs).items() if k in critic_in}
        q = critic.run(["q"], dict(cfeeds, action=np.ascontiguousarray(x[:, :hh])))[0]
        best = int(np.argmax(q))
        return best, x[best]

    for i in range(job["warmup"]):
        bon(i)
    times = []
    for i in range(job["iters"]):
        t = time.perf_counter()
        bon(i)
        times.append((time.perf_counter() - t) * 1e3)
    times.sort()
    pick = lambda p: times[round((len(times) - 1) * p)]  # noqa: E731
    # Seed 0's noise from the Rust side: the same decision is expected (action bounds are [-1, 1],
    # so the normalized chunk is the chunk).
    best, chunk = bon(0, np.asarray(job["check_noise"], dtype=np.float32).reshape(n, h, a))
    print(json.dumps({"median_ms": pick(0.5), "p99_ms": pick(0.99), "ort_version": ort.__version__,
                      "check_index": best, "check_chunk": chunk.ravel().tolist()}))


if __name__ == "__main__":
    main()
