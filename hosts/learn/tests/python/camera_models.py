#!/usr/bin/env python3
"""Contract-2 models that see cameras, written with the `onnx` package alone, for the tests.

`actor(...)` and `critic(...)` build the graphs; run as a script,
    camera_models.py OUTDIR [--shared]
writes OUTDIR/actor.onnx and OUTDIR/critic.onnx and OUTDIR/expected.json: the frames the Rust test
makes by the same rule (byte i of camera k's frame is (((i + 1000 k) * 2654435761) >> 7) & 255),
fitted as the metadata says with Pillow (`resize`: Image.resize BILINEAR) and numpy (`center_crop`:
torchvision CenterCrop's offsets), and the noise and Q that onnxruntime computes from them, so
the test checks Mulligan's whole path from a frame to the model's output.

Each camera's image enters through a fixed weighted sum over its pixels per channel (3 features,
so a wrong channel order, crop offset or size changes them); the actor's noise is
0.5 * noisy_action + features @ W (+ obs @ V), the critic's Q is features @ u - mean((a - c)^2).
With `conv=True` each image goes through a small convolutional encoder instead (robomimic's
low-resolution scale: 3x3 convolutions of 16 and 32 channels at stride 2 with ReLU, global
average pooling, a linear map to 3 features), for the best-of-N benchmark with cameras:
    camera_models.py --bench OUTDIR [--shared]
writes such an actor and critic seeing two 96 x 96 cameras (`exact`) and 9 proprioceptive values,
with the benchmark's sizes (action 7, H = 16, h = 8).
"""

import json
import os
import sys

import numpy as np
import onnx
from onnx import TensorProto, helper

F = TensorProto.FLOAT


def _conv_features(name, rng, inits, nodes):
    """A small convolutional encoder of camera `name`'s image to 3 features."""
    def tensor(key, shape, std):
        v = (std * rng.standard_normal(shape)).astype(np.float32)
        inits.append(helper.make_tensor(f"{key}.{name}", F, v.shape, v.ravel().tolist()))
        return f"{key}.{name}"

    if "inv255" not in [i.name for i in inits]:
        inits.append(helper.make_tensor("inv255", F, [], [1.0 / 255.0]))
    w1, b1 = tensor("c1w", (16, 3, 3, 3), 0.3), tensor("c1b", (16,), 0.1)
    w2, b2 = tensor("c2w", (32, 16, 3, 3), 0.1), tensor("c2b", (32,), 0.1)
    lin = tensor("lin", (32, 3), 0.2)
    conv = {"kernel_shape": [3, 3], "strides": [2, 2], "pads": [1, 1, 1, 1]}
    nodes += [
        helper.make_node("Cast", [f"image.{name}"], [f"f.{name}"], to=F),
        helper.make_node("Mul", [f"f.{name}", "inv255"], [f"u.{name}"]),
        helper.make_node("Conv", [f"u.{name}", w1, b1], [f"k1.{name}"], **conv),
        helper.make_node("Relu", [f"k1.{name}"], [f"r1.{name}"]),
        helper.make_node("Conv", [f"r1.{name}", w2, b2], [f"k2.{name}"], **conv),
        helper.make_node("Relu", [f"k2.{name}"], [f"r2.{name}"]),
        helper.make_node("GlobalAveragePool", [f"r2.{name}"], [f"p.{name}"]),
        helper.make_node("Flatten", [f"p.{name}"], [f"g.{name}"], axis=1),
        helper.make_node("MatMul", [f"g.{name}", lin], [f"s.{name}"]),
    ]
    return f"s.{name}"


def _features(cameras, rng, inits, nodes, conv=False):
    """Nodes turning each camera's uint8 image into 3 features; returns the feature tensor names."""
    out = []
    for c in cameras:
        name, w, h = c["name"], c["width"], c["height"]
        if conv:
            out.append(_conv_features(name, rng, inits, nodes))
            continue
        weight = (rng.standard_normal((1, 3, h, w)) / (255.0 * h * w)).astype(np.float32)
        inits.append(helper.make_tensor(f"w.{name}", F, weight.shape, weight.ravel().tolist()))
        nodes += [
            helper.make_node("Cast", [f"image.{name}"], [f"f.{name}"], to=F),
            helper.make_node("Mul", [f"f.{name}", f"w.{name}"], [f"m.{name}"]),
            helper.make_node("ReduceSum", [f"m.{name}", "axes23"], [f"s.{name}"], keepdims=0),
        ]
        out.append(f"s.{name}")
    if not conv and "axes23" not in [i.name for i in inits]:
        inits.append(helper.make_tensor("axes23", TensorProto.INT64, [2], [2, 3]))
    return out


def _image_inputs(cameras, shared):
    batch = 1 if shared else "batch"
    return [helper.make_tensor_value_info(f"image.{c['name']}", TensorProto.UINT8, [batch, 3, c["height"], c["width"]])
            for c in cameras]


def _broadcast(feat, like, nodes, inits, width):
    """`feat` [1, width] expanded to the batch of `like` (shared images)."""
    if "zero_i" not in [i.name for i in inits]:
        inits.append(helper.make_tensor("zero_i", TensorProto.INT64, [1], [0]))
    nodes += [
        helper.make_node("Shape", [like], ["like_shape"]),
        helper.make_node("Gather", ["like_shape", "zero_i"], ["batch_n"], axis=0),
        helper.make_node("Concat", ["batch_n", "feat_width"], ["expand_to"], axis=0),
        helper.make_node("Expand", [feat], ["feat_b"]),
    ]
    nodes[-1].input.append("expand_to")
    inits.append(helper.make_tensor("feat_width", TensorProto.INT64, [1], [width]))
    return "feat_b"


def _model(nodes, inputs, outputs, inits, meta):
    graph = helper.make_graph(nodes, "cameras", inputs, outputs, initializer=inits)
    m = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)], ir_version=8)
    helper.set_model_props(m, meta)
    onnx.checker.check_model(m)
    return m


def common_meta(o, a, h, hh, cameras, obs_layout, shared):
    meta = {"mulligan.contract": "2", "mulligan.obs_dim": str(o), "mulligan.act_dim": str(a),
            "mulligan.horizon": str(h), "mulligan.exec_horizon": str(hh),
            "mulligan.cameras": json.dumps(cameras)}
    if obs_layout is not None:
        meta["mulligan.obs_layout"] = json.dumps(obs_layout)
    if shared:
        meta["mulligan.image_batch"] = "shared"
    return meta


def actor(o, a, h, hh, cameras, low, high, obs_layout=None, shared=False, seed=0, scale=1.0, conv=False):
    rng = np.random.default_rng(seed)
    inits, nodes = [], []
    feats = _features(cameras, rng, inits, nodes, conv)
    width = 3 * len(cameras)
    nodes.append(helper.make_node("Concat", feats, ["feat"], axis=1))
    feat = _broadcast("feat", "noisy_action", nodes, inits, width) if shared else "feat"
    wf = (scale * rng.standard_normal((width, h * a))).astype(np.float32)
    inits += [helper.make_tensor("wf", F, wf.shape, wf.ravel().tolist()),
              helper.make_tensor("half", F, [], [0.5]),
              helper.make_tensor("chunk_shape", TensorProto.INT64, [3], [-1, h, a])]
    nodes += [helper.make_node("MatMul", [feat, "wf"], ["fw"])]
    inputs = []
    if o > 0:
        wo = (0.1 * scale * rng.standard_normal((o, h * a))).astype(np.float32)
        inits.append(helper.make_tensor("wo", F, wo.shape, wo.ravel().tolist()))
        nodes += [helper.make_node("MatMul", ["obs", "wo"], ["ow"]), helper.make_node("Add", ["fw", "ow"], ["z"])]
        inputs.append(helper.make_tensor_value_info("obs", F, ["batch", o]))
    else:
        nodes.append(helper.make_node("Identity", ["fw"], ["z"]))
    nodes += [helper.make_node("Reshape", ["z", "chunk_shape"], ["zc"]),
              helper.make_node("Mul", ["noisy_action", "half"], ["hx"]),
              helper.make_node("Add", ["hx", "zc"], ["noise"])]
    inputs += _image_inputs(cameras, shared)
    inputs += [helper.make_tensor_value_info("noisy_action", F, ["batch", h, a]),
               helper.make_tensor_value_info("timestep", TensorProto.INT64, ["batch"])]
    meta = dict(common_meta(o, a, h, hh, cameras, obs_layout, shared), **{
        "mulligan.role": "actor", "mulligan.scheduler": "ddim", "mulligan.prediction_type": "epsilon",
        "mulligan.num_train_timesteps": "100", "mulligan.beta_schedule": "squaredcos_cap_v2",
        "mulligan.beta_start": "0.0001", "mulligan.beta_end": "0.02", "mulligan.clip_sample": "true",
        "mulligan.clip_sample_range": "1.0", "mulligan.set_alpha_to_one": "true", "mulligan.steps_offset": "0",
        "mulligan.action_low": json.dumps([float(x) for x in low]),
        "mulligan.action_high": json.dumps([float(x) for x in high])})
    return _model(nodes, inputs, [helper.make_tensor_value_info("noise", F, ["batch", h, a])], inits, meta)


def critic(o, a, h, hh, cameras, centre, obs_layout=None, shared=False, seed=1, conv=False):
    rng = np.random.default_rng(seed)
    inits, nodes = [], []
    feats = _features(cameras, rng, inits, nodes, conv)
    width = 3 * len(cameras)
    nodes.append(helper.make_node("Concat", feats, ["feat"], axis=1))
    feat = _broadcast("feat", "action", nodes, inits, width) if shared else "feat"
    u = rng.standard_normal((width, 1)).astype(np.float32)
    c = np.asarray(centre, dtype=np.float32).reshape(1, 1, a)
    inits += [helper.make_tensor("u", F, u.shape, u.ravel().tolist()),
              helper.make_tensor("centre", F, c.shape, c.ravel().tolist()),
              helper.make_tensor("flat", TensorProto.INT64, [1], [-1])]
    nodes += [helper.make_node("MatMul", [feat, "u"], ["fu"]),
              helper.make_node("Reshape", ["fu", "flat"], ["fq"]),
              helper.make_node("Sub", ["action", "centre"], ["d"]),
              helper.make_node("Mul", ["d", "d"], ["d2"]),
              helper.make_node("ReduceMean", ["d2"], ["m"], axes=[1, 2], keepdims=0),
              helper.make_node("Sub", ["fq", "m"], ["q"])]
    inputs = [helper.make_tensor_value_info("obs", F, ["batch", o])] if o > 0 else []
    inputs += _image_inputs(cameras, shared)
    inputs.append(helper.make_tensor_value_info("action", F, ["batch", hh, a]))
    meta = dict(common_meta(o, a, h, hh, cameras, obs_layout, shared), **{"mulligan.role": "critic"})
    return _model(nodes, inputs, [helper.make_tensor_value_info("q", F, ["batch"])], inits, meta)


def _frame(k, w, h):
    i = np.arange(w * h * 3, dtype=np.uint64) + np.uint64(1000 * k)
    return ((i * np.uint64(2654435761)) >> np.uint64(7)).astype(np.uint8).reshape(h, w, 3)


def _fit(frame, c):
    from PIL import Image

    h, w = frame.shape[:2]
    if c["resize"] == "resize":
        out = np.asarray(Image.fromarray(frame).resize((c["width"], c["height"]), Image.BILINEAR))
    elif c["resize"] == "center_crop":
        top, left = int(round((h - c["height"]) / 2.0)), int(round((w - c["width"]) / 2.0))
        out = frame[top:top + c["height"], left:left + c["width"]]
    else:
        out = frame
    return np.ascontiguousarray(out.transpose(2, 0, 1))


def bench_models(out_dir, shared):
    """The best-of-N benchmark's models (see the module's doc)."""
    o, a, h, hh = 9, 7, 16, 8
    cams = [{"name": n, "width": 96, "height": 96, "resize": "exact"} for n in ("agentview", "eye_in_hand")]
    os.makedirs(out_dir, exist_ok=True)
    onnx.save(actor(o, a, h, hh, cams, [-1.0] * a, [1.0] * a, shared=shared, scale=0.1, conv=True),
              os.path.join(out_dir, "actor.onnx"))
    onnx.save(critic(o, a, h, hh, cams, [0.0] * a, shared=shared, conv=True), os.path.join(out_dir, "critic.onnx"))


def main():
    import onnxruntime as ort

    if sys.argv[1] == "--bench":
        bench_models(sys.argv[2], "--shared" in sys.argv[3:])
        return
    out_dir = sys.argv[1]
    shared = "--shared" in sys.argv[2:]
    o, a, h, hh, n = 2, 3, 4, 2, 3
    cams = [{"name": "agentview", "width": 8, "height": 6, "resize": "resize"},
            {"name": "eye_in_hand", "width": 4, "height": 4, "resize": "center_crop"}]
    sizes = {"agentview": (20, 15), "eye_in_hand": (7, 6)}
    layout = ["ee.x", "gripper.width"]
    act = actor(o, a, h, hh, cams, [-1.0] * a, [1.0] * a, obs_layout=layout, shared=shared)
    cri = critic(o, a, h, hh, cams[1:], [0.1, -0.2, 0.3], obs_layout=layout, shared=shared)
    os.makedirs(out_dir, exist_ok=True)
    onnx.save(act, os.path.join(out_dir, "actor.onnx"))
    onnx.save(cri, os.path.join(out_dir, "critic.onnx"))
    rng = np.random.default_rng(7)
    obs = rng.standard_normal((n, o)).astype(np.float32)
    x = rng.standard_normal((n, h, a)).astype(np.float32)
    t = np.array([99, 50, 3], dtype=np.int64)
    action = rng.standard_normal((n, hh, a)).astype(np.float32)
    images = {}
    for k, c in enumerate(cams):
        w, hgt = sizes[c["name"]]
        chw = _fit(_frame(k, w, hgt), c)
        images[f"image.{c['name']}"] = np.repeat(chw[None], 1 if shared else n, axis=0)
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    sa = ort.InferenceSession(os.path.join(out_dir, "actor.onnx"), opts)
    sc = ort.InferenceSession(os.path.join(out_dir, "critic.onnx"), opts)
    noise = sa.run(["noise"], dict(images, obs=obs, noisy_action=x, timestep=t))[0]
    q = sc.run(["q"], {"obs": obs, "image.eye_in_hand": images["image.eye_in_hand"], "action": action})[0]
    expected = {"onnxruntime": ort.__version__, "sizes": sizes, "obs": obs.ravel().tolist(),
                "x": x.ravel().tolist(), "t": t.tolist(), "action": action.ravel().tolist(),
                "noise": noise.ravel().tolist(), "q": q.ravel().tolist()}
    with open(os.path.join(out_dir, "expected.json"), "w") as f:
        json.dump(expected, f)
    print(f"wrote {out_dir}: noise {noise.shape}, q {q.shape}")


if __name__ == "__main__":
    main()
