#!/usr/bin/env python3
"""A stand-in for a lab's external trainer (`train.command`), used by tests/external.rs.

Reads the job manifest named by MULLIGAN_TRAIN_MANIFEST and the round's data export (numpy), and
writes an actor and a critic in the model contract with the `onnx` package: the actor predicts
noise = 0.5 * noisy_action, the critic scores Q = -mean((a - mean action of D_h)^2). With
`--break KEY=VALUE` it overwrites one metadata entry, so the test can check that a mismatched model
is refused (the test must be able to fail); with `--nan-while=PATH` the actor's weight is NaN while
the file PATH exists (a trainer that diverged, fixed by removing the file). With
`--cameras=NAME:WxH:RULE,...` it writes contract-2 models that see those cameras (built by
camera_models.py: a fixed weighted sum of each image added to the noise and to Q), and with
`--proprio` they take only the simulator's proprioception by name (`mulligan.obs_layout`), no
object poses.
"""

import json
import os
import sys

import numpy as np
import onnx
from onnx import TensorProto, helper

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import camera_models  # noqa: E402

PROPRIO = ["ee.x", "ee.y", "ee.z", "ee.qw", "ee.qx", "ee.qy", "ee.qz", "gripper.width", "gripper.command"]


def model(nodes, inputs, outputs, inits, meta):
    graph = helper.make_graph(nodes, "fake", inputs, outputs, initializer=inits)
    m = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)], ir_version=8)
    helper.set_model_props(m, meta)
    onnx.checker.check_model(m)
    return m


def main():
    job = json.load(open(os.environ["MULLIGAN_TRAIN_MANIFEST"]))
    data = job["data_dir"]
    act = np.load(os.path.join(data, "action.npy"))
    d_h = np.load(os.path.join(data, "d_h_index.npy"))
    o, a, h, hh = job["observation_dim"], job["action_dim"], job["horizon"], job["exec_horizon"]
    assert act.shape == (job["frames"], a), act.shape
    demo = act[d_h]
    low, high = demo.min(axis=0) - 0.1, demo.max(axis=0) + 0.1
    common = {"mulligan.contract": "1", "mulligan.obs_dim": str(o), "mulligan.act_dim": str(a),
              "mulligan.horizon": str(h), "mulligan.exec_horizon": str(hh)}
    actor_meta = dict(common, **{
        "mulligan.role": "actor", "mulligan.scheduler": "ddim", "mulligan.prediction_type": "epsilon",
        "mulligan.num_train_timesteps": "100", "mulligan.beta_schedule": "squaredcos_cap_v2",
        "mulligan.beta_start": "0.0001", "mulligan.beta_end": "0.02", "mulligan.clip_sample": "true",
        "mulligan.clip_sample_range": "1.0", "mulligan.set_alpha_to_one": "true", "mulligan.steps_offset": "0",
        "mulligan.action_low": json.dumps(low.tolist()), "mulligan.action_high": json.dumps(high.tolist())})
    critic_meta = dict(common, **{"mulligan.role": "critic"})
    half = 0.5
    cameras, layout = [], None
    for arg in sys.argv[1:]:
        if arg.startswith("--cameras="):
            for spec in arg[len("--cameras="):].split(","):
                name, size, rule = spec.split(":")
                w, hh_ = size.split("x")
                cameras.append({"name": name, "width": int(w), "height": int(hh_), "resize": rule})
        if arg == "--proprio":
            layout = PROPRIO
        if arg.startswith("--break="):
            key, value = arg[len("--break="):].split("=", 1)
            actor_meta[key] = value
        if arg.startswith("--nan-while=") and os.path.exists(arg[len("--nan-while="):]):
            half = float("nan")
    if cameras:
        oo = len(layout) if layout else o
        seed = int(job["seed"]) % (2**32)
        act_m = camera_models.actor(oo, a, h, hh, cameras, low, high, obs_layout=layout, seed=seed, scale=0.01)
        cri_m = camera_models.critic(oo, a, h, hh, cameras, demo.mean(axis=0), obs_layout=layout, seed=seed + 1)
        onnx.save(act_m, job["outputs"]["actor"])
        if job["outputs"]["critic"]:
            onnx.save(cri_m, job["outputs"]["critic"])
        print(f"round {job['round']}: {job['frames']} frames; wrote contract-2 models seeing {len(cameras)} cameras")
        return
    f = TensorProto.FLOAT
    actor = model(
        [helper.make_node("Mul", ["noisy_action", "half"], ["noise"])],
        [helper.make_tensor_value_info("obs", f, ["batch", o]),
         helper.make_tensor_value_info("noisy_action", f, ["batch", h, a]),
         helper.make_tensor_value_info("timestep", TensorProto.INT64, ["batch"])],
        [helper.make_tensor_value_info("noise", f, ["batch", h, a])],
        [helper.make_tensor("half", f, [], [half])], actor_meta)
    centre = demo.mean(axis=0).astype(np.float32).reshape(1, 1, a)
    critic = model(
        [helper.make_node("Sub", ["action", "centre"], ["d"]),
         helper.make_node("Mul", ["d", "d"], ["d2"]),
         helper.make_node("ReduceMean", ["d2"], ["m"], axes=[1, 2], keepdims=0),
         helper.make_node("Neg", ["m"], ["q"])],
        [helper.make_tensor_value_info("obs", f, ["batch", o]),
         helper.make_tensor_value_info("action", f, ["batch", hh, a])],
        [helper.make_tensor_value_info("q", f, ["batch"])],
        [helper.make_tensor("centre", f, [1, 1, a], centre.ravel().tolist())], critic_meta)
    onnx.save(actor, job["outputs"]["actor"])
    if job["outputs"]["critic"]:
        onnx.save(critic, job["outputs"]["critic"])
    print(f"round {job['round']}: {job['frames']} frames, {len(d_h)} in D_h; wrote the models")


if __name__ == "__main__":
    main()
