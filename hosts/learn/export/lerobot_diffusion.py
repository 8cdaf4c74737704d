#!/usr/bin/env python3
"""A LeRobot Diffusion Policy (`lerobot.policies.diffusion`, the paper's actor class) as a Mulligan
contract-2 actor (hosts/learn/MODELS.md): one ONNX graph taking the robot's state as `obs`, each
camera as a uint8 `image.<camera>` [1, 3, H, W] (`mulligan.image_batch = shared`: the ResNet
encoder runs once per call, its features broadcast over the N best-of-N samples), the noisy chunk
and the timestep, and giving LeRobot's U-Net's ε. LeRobot's normalization (state and action
MIN_MAX, images MEAN_STD, from the dataset's `meta/stats.json`) is folded in: the image input is
0-255 RGB, the state in the robot's units, and the action bounds are the dataset's min/max.

    python lerobot_diffusion.py --policy PRETRAINED_DIR --stats DATASET/meta/stats.json \\
        --camera observation.images.front=agentview --camera observation.images.wrist=eye_in_hand \\
        --obs-layout ee.x,ee.y,ee.z,ee.qw,ee.qx,ee.qy,ee.qz,gripper.width,gripper.command \\
        --out actor.onnx [--check expected.json]

`--policy` is a folder `DiffusionPolicy.from_pretrained` reads (`lerobot-train`'s
`checkpoints/last/pretrained_model`); `--fresh` instead builds a freshly initialised policy with two
96 x 96 cameras, a 9-value state and 7 actions (small U-Net), with made-up statistics (the interop
test). `--camera KEY=NAME` maps each of the policy's image features to the robot's camera name;
`--obs-layout` names the state's values in the robot's observation layout. `--check FILE` writes
random inputs and LeRobot's own output for them — its preprocessor (`make_diffusion_pre_post_processors`),
`_prepare_global_conditioning` and U-Net, run per sample — for
`cargo run -p mulligan-learn --example check_actor -- actor.onnx FILE`.

What the contract needs of the policy, refused otherwise with the setting named: `n_obs_steps = 1`
(the runner gives the latest observation, not a history), `prediction_type = "epsilon"`, no
`resize_shape` (a centre crop, `crop_shape`, becomes the contract's `center_crop` rule, done by
the runner exactly as torchvision's `CenterCrop`), ACTION normalized MIN_MAX, no environment-state
feature. Needs `lerobot` (torch) and `onnx`: `cargo xtask test-interop`'s venv has both.
"""

import argparse
import copy
import json
import sys

import numpy as np
import onnx
import torch

from lerobot.configs.types import FeatureType, NormalizationMode, PolicyFeature
from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig
from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy
from lerobot.policies.diffusion.processor_diffusion import make_diffusion_pre_post_processors

EPS = 1e-8  # LeRobot's NormalizerProcessorStep eps


def fail(message):
    sys.exit(f"lerobot_diffusion.py: {message}")


def fresh_policy():
    """A freshly initialised two-camera policy and made-up statistics (the interop test)."""
    cams = ["observation.images.agentview", "observation.images.eye_in_hand"]
    config = DiffusionConfig(
        input_features=dict({"observation.state": PolicyFeature(type=FeatureType.STATE, shape=(9,))},
                            **{k: PolicyFeature(type=FeatureType.VISUAL, shape=(3, 96, 96)) for k in cams}),
        output_features={"action": PolicyFeature(type=FeatureType.ACTION, shape=(7,))},
        n_obs_steps=1, horizon=16, n_action_steps=8, crop_shape=(84, 84), down_dims=(32, 64),
        diffusion_step_embed_dim=32, spatial_softmax_num_keypoints=16, device="cpu")
    torch.manual_seed(0)
    policy = DiffusionPolicy(config)
    g = np.random.default_rng(0)
    low = g.uniform(-1.0, -0.1, 9)
    stats = {"observation.state": {"min": low.tolist(), "max": (low + g.uniform(0.2, 2.0, 9)).tolist()},
             "action": {"min": [-0.05] * 6 + [-1.0], "max": [0.05] * 6 + [1.0]}}
    for k in cams:
        stats[k] = {"mean": g.uniform(0.3, 0.6, (3, 1, 1)).tolist(), "std": g.uniform(0.1, 0.3, (3, 1, 1)).tolist()}
    mapping = {cams[0]: "agentview", cams[1]: "eye_in_hand"}
    layout = ["ee.x", "ee.y", "ee.z", "ee.qw", "ee.qx", "ee.qy", "ee.qz", "gripper.width", "gripper.command"]
    return policy, stats, mapping, layout


def checked(policy, stats, mapping, layout):
    c = policy.config
    if c.n_obs_steps != 1:
        fail(f"n_obs_steps = {c.n_obs_steps}: the contract gives the latest observation only (train with n_obs_steps=1)")
    if c.prediction_type != "epsilon":
        fail(f"prediction_type = {c.prediction_type!r}: the contract's actor predicts epsilon")
    if c.resize_shape is not None:
        fail("resize_shape is set: resize the frames in the runner (the contract's `resize`) or crop (crop_shape)")
    if c.env_state_feature is not None:
        fail("an environment-state feature: the contract's obs is the robot's state only")
    if c.normalization_mapping.get("ACTION") != NormalizationMode.MIN_MAX:
        fail("ACTION normalization must be MIN_MAX (the contract's action_low/high)")
    state = c.robot_state_feature
    if state is None:
        fail("the policy takes no observation.state")
    if len(layout) != state.shape[0]:
        fail(f"--obs-layout names {len(layout)} values, observation.state has {state.shape[0]}")
    for key in c.image_features:
        if key not in mapping:
            fail(f"no --camera {key}=NAME (the policy's cameras: {', '.join(c.image_features)})")
    for key in ["observation.state", "action", *c.image_features]:
        if key not in stats:
            fail(f"--stats has no {key!r}")


def tensor(v):
    return torch.as_tensor(np.asarray(v, dtype=np.float32))


class Actor(torch.nn.Module):
    """The policy's noise model on raw inputs: state, uint8 images [1, 3, h, w] (already centre
    cropped by the runner), noisy action [B, H, A] (normalized), timestep [B]."""

    def __init__(self, policy, stats):
        super().__init__()
        self.diffusion = copy.deepcopy(policy.diffusion).eval()
        encoders = self.diffusion.rgb_encoder
        for e in encoders if isinstance(encoders, torch.nn.ModuleList) else [encoders]:
            e.do_crop = False  # the runner crops (contract rule center_crop)
        c = policy.config
        self.keys = list(c.image_features)
        s = stats["observation.state"]
        self.register_buffer("s_min", tensor(s["min"]))
        den = tensor(s["max"]) - tensor(s["min"])
        self.register_buffer("s_den", torch.where(den == 0, torch.tensor(EPS), den))
        visual = c.normalization_mapping.get("VISUAL", NormalizationMode.IDENTITY)
        if visual not in (NormalizationMode.MEAN_STD, NormalizationMode.IDENTITY):
            fail(f"VISUAL normalization {visual} is not folded in here (MEAN_STD or IDENTITY)")
        for i, k in enumerate(self.keys):
            mean, std = (tensor(stats[k]["mean"]), tensor(stats[k]["std"])) if visual == NormalizationMode.MEAN_STD \
                else (torch.zeros(3, 1, 1), torch.ones(3, 1, 1))
            self.register_buffer(f"mean{i}", mean.reshape(3, 1, 1))
            self.register_buffer(f"den{i}", std.reshape(3, 1, 1) + EPS)

    def forward(self, obs, *rest):
        images, noisy_action, timestep = rest[:-2], rest[-2], rest[-1]
        state = 2 * (obs - self.s_min) / self.s_den - 1
        seen = [(im.float() / 255.0 - getattr(self, f"mean{i}")) / getattr(self, f"den{i}") for i, im in enumerate(images)]
        batch = {"observation.state": state[:1, None], "observation.images": torch.stack(seen, dim=1)[:, None]}
        # LeRobot's own conditioning on one sample: [state, image features]; the image part is
        # broadcast over the batch (shared images), the state is each row's own.
        feats = self.diffusion._prepare_global_conditioning(batch)[:, state.shape[1]:]
        cond = torch.cat([state, feats.expand(noisy_action.shape[0], -1)], dim=-1)
        return self.diffusion.unet(noisy_action, timestep, global_cond=cond)


def metadata(policy, stats, mapping, layout):
    c = policy.config
    crop = c.crop_shape
    cams = []
    for key, ft in c.image_features.items():
        h, w = (crop if crop is not None else ft.shape[1:])
        cams.append({"name": mapping[key], "width": int(w), "height": int(h),
                     "resize": "center_crop" if crop is not None else "exact"})
    a = c.action_feature.shape[0]
    low, high = action_bounds(stats)
    return {
        "mulligan.contract": "2", "mulligan.role": "actor",
        "mulligan.obs_dim": str(len(layout)), "mulligan.act_dim": str(a),
        "mulligan.horizon": str(c.horizon), "mulligan.exec_horizon": str(c.n_action_steps),
        "mulligan.cameras": json.dumps(cams), "mulligan.obs_layout": json.dumps(layout),
        "mulligan.image_batch": "shared",
        "mulligan.scheduler": "ddim", "mulligan.prediction_type": "epsilon",
        "mulligan.num_train_timesteps": str(c.num_train_timesteps), "mulligan.beta_schedule": c.beta_schedule,
        "mulligan.beta_start": str(c.beta_start), "mulligan.beta_end": str(c.beta_end),
        "mulligan.clip_sample": str(c.clip_sample).lower(), "mulligan.clip_sample_range": str(c.clip_sample_range),
        "mulligan.set_alpha_to_one": "true", "mulligan.steps_offset": "0",
        "mulligan.action_low": json.dumps([float(v) for v in low]),
        "mulligan.action_high": json.dumps([float(v) for v in high]),
    }, cams


def action_bounds(stats):
    """The action's min and max as the contract's bounds. LeRobot unnormalizes a dimension whose
    min equals its max (constant in the data) with a width of EPS; the contract needs high above
    low, so such a dimension gets the width max(EPS, one float32 step) — the same action to
    within a float32 step."""
    low = np.asarray(stats["action"]["min"], np.float32)
    high = np.asarray(stats["action"]["max"], np.float32)
    flat = high <= low
    wider = np.maximum(low + np.float32(EPS), np.nextafter(low, np.float32(np.inf)))
    return low, np.where(flat, wider, high).astype(np.float32)


def export(policy, stats, mapping, layout, out):
    meta, cams = metadata(policy, stats, mapping, layout)
    actor = Actor(policy, stats).eval()
    c = policy.config
    b, a = 2, c.action_feature.shape[0]
    images = tuple(torch.zeros(1, 3, cam["height"], cam["width"], dtype=torch.uint8) for cam in cams)
    args = (torch.zeros(b, len(layout)), *images, torch.zeros(b, c.horizon, a), torch.zeros(b, dtype=torch.long))
    names = ["obs", *[f"image.{cam['name']}" for cam in cams], "noisy_action", "timestep"]
    dynamic = {"obs": {0: "batch"}, "noisy_action": {0: "batch"}, "timestep": {0: "batch"}, "noise": {0: "batch"}}
    with torch.no_grad():
        torch.onnx.export(actor, args, out, opset_version=17, input_names=names, output_names=["noise"],
                          dynamic_axes=dynamic, dynamo=False)
    m = onnx.load(out)
    onnx.helper.set_model_props(m, meta)
    onnx.save(m, out)
    return cams


def check(policy, stats, mapping, layout, cams, path):
    """Random inputs and LeRobot's own noise prediction for them, per sample."""
    c = policy.config
    g = np.random.default_rng(1)
    n, a = 3, c.action_feature.shape[0]
    s_min, s_max = np.asarray(stats["observation.state"]["min"]), np.asarray(stats["observation.state"]["max"])
    state = (s_min + g.uniform(0, 1, len(layout)) * (s_max - s_min)).astype(np.float32)
    frames = {key: g.integers(0, 256, (ft.shape[1], ft.shape[2], 3), dtype=np.uint8)
              for key, ft in c.image_features.items()}
    x = g.standard_normal((n, c.horizon, a)).astype(np.float32)
    t = np.array([99, 40, 2], dtype=np.int64)
    pre, _ = make_diffusion_pre_post_processors(
        c, {k: {s: torch.as_tensor(np.asarray(v, dtype=np.float32)) for s, v in d.items()} for k, d in stats.items()})
    raw = {"observation.state": torch.as_tensor(state)}
    for key, f in frames.items():
        raw[key] = torch.as_tensor(f.transpose(2, 0, 1).astype(np.float32) / 255.0)
    batch = pre(raw)
    model = policy.diffusion.eval()
    with torch.no_grad():
        images = torch.stack([batch[k] for k in c.image_features], dim=-4)
        obs = {"observation.state": batch["observation.state"][:, None].expand(n, 1, -1),
               "observation.images": images[:, None].expand(n, 1, *images.shape[1:])}
        cond = model._prepare_global_conditioning(obs)
        noise = model.unet(torch.as_tensor(x), torch.as_tensor(t), global_cond=cond).numpy()
    out = {"lerobot": __import__("lerobot").__version__, "torch": torch.__version__,
           "obs": np.tile(state, (n, 1)).ravel().tolist(), "x": x.ravel().tolist(), "t": t.tolist(),
           "noise": noise.ravel().tolist(),
           "frames": {mapping[key]: {"width": int(f.shape[1]), "height": int(f.shape[0]), "data": f.ravel().tolist()}
                      for key, f in frames.items()}}
    with open(path, "w") as fh:
        json.dump(out, fh)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--policy", help="a DiffusionPolicy.from_pretrained folder")
    src.add_argument("--fresh", action="store_true", help="a freshly initialised two-camera policy (tests)")
    p.add_argument("--stats", help="the training dataset's meta/stats.json")
    p.add_argument("--camera", action="append", default=[], help="KEY=NAME: a policy image feature's camera")
    p.add_argument("--obs-layout", help="comma-separated names of observation.state's values")
    p.add_argument("--out", required=True)
    p.add_argument("--check", help="write inputs and LeRobot's outputs here for check_actor")
    args = p.parse_args()
    if args.fresh:
        policy, stats, mapping, layout = fresh_policy()
    else:
        if not (args.stats and args.obs_layout):
            fail("--policy needs --stats and --obs-layout")
        policy = DiffusionPolicy.from_pretrained(args.policy).eval()
        with open(args.stats) as f:
            stats = json.load(f)
        mapping = {}
        for item in args.camera:
            key, sep, name = item.partition("=")
            if not sep or not name:
                fail(f"--camera {item!r} is not KEY=NAME")
            mapping[key] = name
        layout = args.obs_layout.split(",")
    checked(policy, stats, mapping, layout)
    cams = export(policy, stats, mapping, layout, args.out)
    print(f"wrote {args.out}: contract 2, cameras {', '.join(c['name'] for c in cams)}, obs {len(layout)} values")
    if args.check:
        check(policy, stats, mapping, layout, cams, args.check)
        print(f"wrote {args.check}")


if __name__ == "__main__":
    main()
