"""Writes the fuzz targets' seed inputs into tests/fuzz/corpus/TARGET/seed-*: valid examples for
libFuzzer to start from (what it then finds is added beside them and minimised with
`cargo fuzz cmin`). Run from the repository root with the test venv:

    .venv/bin/python tests/fuzz/make_seeds.py [CAMPAIGN_DIR]

CDR messages come from cyclonedds (the types of plugins/robots/franka-ros2/tests/python), task
outputs from `mulligan tasks --json`, recordings from the episodes of CAMPAIGN_DIR if given.
"""

import glob
import json
import os
import subprocess
import sys

sys.path.insert(0, "plugins/robots/franka-ros2/tests/python")
import ros_msgs as m  # noqa: E402

OUT = "tests/fuzz/corpus"


def write(target, name, data):
    os.makedirs(f"{OUT}/{target}", exist_ok=True)
    with open(f"{OUT}/{target}/seed-{name}", "wb") as f:
        f.write(data if isinstance(data, bytes) else data.encode())


# ros2_message: kind byte (see the target), then the sample as DDS carries it.
h = m.header("fr3_link0")
samples = [
    m.JointState(header=h, name=["j1", "j2"], position=[0.1, -0.2], velocity=[0.0, 0.0], effort=[]),
    m.pose_stamped([0.4, 0.0, 0.3], [0.0, 0.0, 0.0, 1.0]),
    m.Twist(linear=m.Vector3(x=0.1, y=0.0, z=0.0), angular=m.Vector3(x=0.0, y=0.0, z=0.2)),
    m.Joy(header=h, axes=[0.0] * 6, buttons=[1, 0]),
    m.String(data="failure 1"),
    m.Image(header=h, height=2, width=2, encoding="rgb8", is_bigendian=0, step=6, data=[7] * 12),
    None,
    m.franka_robot_state(2),
]
for kind, s in enumerate(samples):
    if s is not None:
        write("ros2_message", f"kind{kind}", bytes([kind]) + s.serialize())

for i, text in enumerate(["success", "failure 1", "stage 0 reached", "stage 1 lost", "counterfactual",
                          "reset_confirmed 42"]):
    write("operator_text", f"event{i}", text)
placement = {"objects": [{"name": "nut", "kind": "square-nut", "pose": {"x": 0.0, "y": 0.1, "z": 0.0, "yaw": 0.3},
                          "height": 0.01, "outlines": []}]}
write("operator_text", "reset", json.dumps({"episode": 3, "purpose": "evaluation", "placement": placement}))

default = open("hosts/campaign/src/default.toml").read()
table = default[default.index("# [ros2]\n"):]
write("ros2_settings", "documented", "\n".join(l[2:] if l.startswith("# ") else l for l in table.splitlines())
      .replace("[ros2]\n", "", 1).replace("[ros2.", "["))
write("ros2_settings", "lab", 'domain_id = 12\nbase_frame = "fr3_link0"\n[topics]\nee_pose = "/fr3/pose"\n'
      '[qos.ee_pose]\nreliability = "reliable"\n[[cameras]]\nname = "wrist"\ntopic = "/w"\nframe = "w"\n')

space = {"dimensions": [{"name": "x", "unit": "m", "low": 0, "high": 1, "periodic": False},
                        {"name": "yaw", "unit": "rad", "low": 0, "high": 6.283185307179586, "periodic": True}]}
write("planner_request", "select", json.dumps({
    "space": space, "collected": [[0.5, 1.0]],
    "evaluation": [{"state": [0.2, 3.0], "success": False, "failed_stage": 0},
                   {"state": [0.7, 0.5], "success": True, "failed_stage": None}],
    "history": [], "config": {"budget": 4, "promotion_cap": 1, "candidates": 64, "seed": 7, "hardness_bias": 0.5},
    "count": 8}))

cli = os.environ.get("MULLIGAN_CLI", "target/debug/mulligan")
infos = json.loads(subprocess.run([cli, "tasks", "--json"], check=True, capture_output=True, text=True).stdout)
for info in infos:
    write("task_output", info["id"], json.dumps(info))
    write("task_output", info["id"] + "-outcome", json.dumps({
        "info": info, "events": [{"stage": 0, "kind": "reached", "time": 1.0}],
        "outcome": {"success": False, "failed_stage": 1, "score": 0.5}}))

write("campaign_config", "default", default)
write("campaign_config", "seeds", open("hosts/runner/campaigns/square-broad-seeds/campaign.toml").read())
write("campaign_config", "franka", default.replace('robot = "mujoco-sim"', 'robot = "franka-ros2"') +
      '\n[ros2]\ndomain_id = 7\n[ros2.topics]\nee_pose = "/fr3/pose"\n')

if len(sys.argv) > 1:
    summary = f"{sys.argv[1]}/report/summary.json"
    if os.path.exists(summary):
        write("campaign_summary", "campaign", open(summary).read())
    for i, path in enumerate(sorted(glob.glob(f"{sys.argv[1]}/episodes/**/*.mcap", recursive=True))[:4]):
        write("episode_recording", f"ep{i}", bytes([80]) + open(path, "rb").read())
print("seeds written under", OUT)
