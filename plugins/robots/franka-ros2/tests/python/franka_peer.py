"""A third-party DDS peer (PyPI cyclonedds) for the franka-ros2 plugin's interop tests.

It plays the robot (end-effector pose, arm and gripper joint states at --rate Hz), the operator
(confirms reset requests, SpaceMouse twist + joy, operator events) and a camera, and prints
every command it reads from the runner as one JSON line on stdout:
{"topic": "target"|"gripper"|"status"|"reset", ...}. What it does when is keyed to the number of
targets received, so the run does not depend on timing. Scenarios:

- `interop`: targets 6-11 with the SpaceMouse pushed (+x, left button = close), released at 12,
  then at 16 `stage 0 reached`, `counterfactual`, `failure 1`.
- `malformed`: from target 3 on, a burst of bad messages (NaN pose, zero quaternion, joint
  names/positions mismatch, a huge twist, a truncated PoseStamped, an unknown event), each
  once, then `success` at target 12. Valid state keeps flowing.
- `silent`: stops publishing robot state at target 8 and keeps reading commands.
- `silent-pose`: stops publishing the end-effector pose at target 8; the joint states go on.
- `reflex`: also publishes franka_ros2's `robot_state` (`franka_msgs/FrankaRobotState`, mode
  move); at target 8 the robot goes into a reflex (mode 4, `joint_reflex` set).
- `ready`: the topics franka_ros2 publishes, with its publishers' QoS (reliable, volatile:
  `SystemDefaultsQoS`), `robot_state` in mode move, the tracked objects (`--objects`) on
  `/mocap/NAME/pose`, and readers of the targets and gripper commands: what `mulligan robot
  check` should find ready.
- `wrong-type`: as `ready`, but `/joint_states` carries `std_msgs/String`.
- `silent-check`: as `ready`, but the end-effector pose's writer never writes.

The caller sets CYCLONEDDS_URI (loopback only). Exits after --seconds.
"""

import argparse
import json
import math
import sys
import threading
import time

from cyclonedds.core import Qos, Policy
from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration

import ros_msgs as m

JOINTS = [f"fr3_joint{i}" for i in range(1, 8)]


def take(reader, ty, n):
    """Valid samples only (a writer going away shows up as an InvalidSample)."""
    return [s for s in reader.take(N=n) if isinstance(s, ty)]


def out(obj):
    sys.stdout.write(json.dumps(obj) + "\n")
    sys.stdout.flush()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--domain", type=int, required=True)
    ap.add_argument(
        "--scenario",
        required=True,
        choices=["interop", "malformed", "silent", "silent-pose", "reflex", "ready", "wrong-type", "silent-check"],
    )
    ap.add_argument("--objects", default="")
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--rate", type=float, default=200.0)
    a = ap.parse_args()

    dp = DomainParticipant(a.domain)
    reliable = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepLast(64))

    def topic(name, ty):
        return Topic(dp, "rt" + name, ty)

    franka = a.scenario in ("reflex", "ready", "wrong-type", "silent-check")
    # franka_ros2's broadcasters publish with SystemDefaultsQoS: reliable, volatile.
    system_default = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepLast(10))
    state_qos = system_default if franka else None
    w_pose = DataWriter(dp, topic("/franka_robot_state_broadcaster/current_pose", m.PoseStamped), qos=state_qos)
    wrong = a.scenario == "wrong-type"
    w_joints = DataWriter(dp, topic("/joint_states", m.String if wrong else m.JointState), qos=state_qos)
    w_grip = DataWriter(dp, topic("/franka_gripper/joint_states", m.JointState), qos=state_qos)
    w_robot = (
        DataWriter(dp, topic("/franka_robot_state_broadcaster/robot_state", m.FrankaRobotState), qos=state_qos)
        if franka
        else None
    )
    objects = [o for o in a.objects.split(",") if o]
    w_objects = [DataWriter(dp, topic(f"/mocap/{o}/pose", m.PoseStamped), qos=state_qos) for o in objects]
    w_twist = DataWriter(dp, topic("/spacenav/twist", m.Twist))
    w_joy = DataWriter(dp, topic("/spacenav/joy", m.Joy))
    w_events = DataWriter(dp, topic("/mulligan/operator/events", m.String), qos=reliable)
    w_cam = DataWriter(dp, topic("/camera/wrist/image_raw", m.Image))
    # The truncated PoseStamped goes out on its own participant: one type per topic per
    # participant.
    dp_bad = DomainParticipant(a.domain)
    w_broken = DataWriter(dp_bad, Topic(dp_bad, "rt/franka_robot_state_broadcaster/current_pose", m.BrokenPoseStamped))

    r_target = DataReader(dp, topic("/cartesian_impedance_controller/equilibrium_pose", m.PoseStamped), qos=reliable)
    r_grip = DataReader(dp, topic("/mulligan/gripper/command", m.JointState), qos=reliable)
    r_reset = DataReader(dp, topic("/mulligan/reset_request", m.String), qos=reliable)
    r_status = DataReader(dp, topic("/mulligan/runner/status", m.String), qos=reliable)

    lock = threading.Lock()
    state = {"pos": [0.45, 0.0, 0.30], "quat": [1.0, 0.0, 0.0, 0.0], "publish": True, "width": 0.08, "mode": 2, "errors": []}
    if a.scenario == "silent-check":
        state["pose"] = False
    stop = threading.Event()

    def publisher():
        period = 1.0 / a.rate
        nxt = time.monotonic()
        k = 0
        while not stop.is_set():
            with lock:
                go, pos, quat, width = state["publish"], list(state["pos"]), list(state["quat"]), state["width"]
                pose_go = state.get("pose", True)
                mode, errors = state["mode"], list(state["errors"])
            if go:
                if pose_go:
                    w_pose.write(m.pose_stamped(pos, quat))
                if wrong:
                    w_joints.write(m.String(data="not a joint state"))
                else:
                    w_joints.write(m.JointState(header=m.header(), name=JOINTS, position=[0.0, -0.78, 0.0, -2.36, 0.0, 1.57, 0.78], velocity=[0.0] * 7, effort=[]))
                if w_robot is not None:
                    w_robot.write(m.franka_robot_state(mode, errors, pos=pos))
                for i, w in enumerate(w_objects):
                    w.write(m.pose_stamped([0.5, -0.1 + 0.2 * i, 0.02], [0.0, 0.0, 0.0, 1.0]))
                w_grip.write(m.JointState(header=m.header(), name=["fr3_finger_joint1", "fr3_finger_joint2"], position=[width / 2, width / 2], velocity=[], effort=[]))
                if k % 20 == 0:
                    w_cam.write(m.Image(header=m.header("wrist"), height=4, width=4, encoding="mono8", is_bigendian=0, step=4, data=[k % 256] * 16))
            k += 1
            nxt += period
            time.sleep(max(0.0, nxt - time.monotonic()))

    threading.Thread(target=publisher, daemon=True).start()
    out({"topic": "ready"})

    def event(text):
        w_events.write(m.String(data=text))
        out({"topic": "sent_event", "data": text})

    def spacemouse(active):
        lin = m.Vector3(x=0.5 if active else 0.0, y=0.0, z=0.0)
        w_twist.write(m.Twist(linear=lin, angular=m.Vector3(x=0.0, y=0.0, z=0.0)))
        w_joy.write(m.Joy(header=m.header(), axes=[0.5 if active else 0.0, 0, 0, 0, 0, 0], buttons=[1 if active else 0, 0]))

    def malformed_burst():
        bad_pose = m.pose_stamped([math.nan, 0.0, 0.3], [0.0, 0.0, 0.0, 1.0])
        w_pose.write(bad_pose)
        w_pose.write(m.pose_stamped([0.4, 0.0, 0.3], [0.0, 0.0, 0.0, 0.0]))
        w_joints.write(m.JointState(header=m.header(), name=JOINTS[:3], position=[0.0] * 7, velocity=[], effort=[]))
        w_twist.write(m.Twist(linear=m.Vector3(x=1e6, y=0.0, z=0.0), angular=m.Vector3(x=0.0, y=0.0, z=0.0)))
        w_broken.write(m.BrokenPoseStamped(header=m.header()))
        event("launch the rocket")
        out({"topic": "sent_malformed"})

    targets = 0
    deadline = time.monotonic() + a.seconds
    while time.monotonic() < deadline:
        for s in take(r_reset, m.String, 16):
            req = json.loads(s.data)
            out({"topic": "reset", "episode": req["episode"], "purpose": req["purpose"]})
            event(f"reset_confirmed {req['episode']}")
        for s in take(r_grip, m.JointState, 64):
            out({"topic": "gripper", "name": list(s.name), "position": list(s.position), "effort": list(s.effort)})
        for s in take(r_status, m.String, 16):
            out({"topic": "status", "data": s.data})
        for s in take(r_target, m.PoseStamped, 64):
            p, q = s.pose.position, s.pose.orientation
            targets += 1
            out({"topic": "target", "n": targets, "frame": s.header.frame_id, "pos": [p.x, p.y, p.z], "quat_xyzw": [q.x, q.y, q.z, q.w]})
            if a.scenario == "interop":
                if 6 <= targets <= 11:
                    spacemouse(True)
                elif targets == 12:
                    spacemouse(False)
                elif targets == 16:
                    event("stage 0 reached")
                    event("counterfactual")
                    event("failure 1")
            elif a.scenario == "malformed":
                if targets == 3:
                    malformed_burst()
                elif targets == 12:
                    event("success")
            elif a.scenario == "silent" and targets == 8:
                with lock:
                    state["publish"] = False
                out({"topic": "silenced"})
            elif a.scenario == "reflex" and targets == 8:
                with lock:
                    state["mode"], state["errors"] = 4, ["joint_reflex"]
                out({"topic": "reflex"})
            elif a.scenario == "silent-pose" and targets == 8:
                # The end-effector pose stream dies; the joint states go on.
                with lock:
                    state["pose"] = False
                out({"topic": "silenced"})
        time.sleep(0.001)
    stop.set()
    out({"topic": "done"})


if __name__ == "__main__":
    main()
