"""A lab's own robot code running a whole Mulligan campaign through ``mulligan_planner.campaign``.

The campaign (``robot = "external"``) plans the initial states, blinds the evaluations, records
the outcomes and trains; this script is the lab's side. Its "robot" is a toy in plain Python, so
the example runs anywhere: a point gripper that carries the nut of the square-broad task onto
its peg, an operator who demonstrates and takes over, and a policy that misses the nut when it
lies far to the left (x < -0.04 m), as a real policy fails where its data is thin. Replace
``ToyRobot`` with your robot: reset it to ``ep.placement``, run your policy (``ep.actor()`` is the
ONNX actor the campaign trained, ``ep.policy`` says how the runner would sample it), let your
operator take over when ``ep.supervised``, and record the frames.

Each episode is recorded in Mulligan's episode format (MCAP, JSON messages on
``/mulligan/observation``, ``/mulligan/action``, ``/mulligan/stage``, ``/mulligan/intervention``;
written here with the PyPI ``mcap`` package) and uploaded with the report.

usage: python toy_robot.py URL [--token TOKEN]
   (URL: the episode API `mulligan campaign run` printed, e.g. http://127.0.0.1:7878)
"""

from __future__ import annotations

import argparse
import io
import json
import random

from mcap.writer import Writer

from mulligan_planner.campaign import Campaign

STEP = 0.02  # metres per control step (an action's delta_pos)
PERIOD_NS = 50_000_000  # 20 Hz
TAKE_OVER_AT = 12  # the operator takes over a failing collection episode at this step


class ToyRobot:
    """A point gripper over the table, the nut and the peg (their x, y from the placement)."""

    def __init__(self, placement: dict, seed: int):
        objects = {o["kind"]: o["pose"] for o in placement["objects"]}
        self.nut = [objects["square-nut"]["x"], objects["square-nut"]["y"]]
        self.peg = [objects["square-peg"]["x"], objects["square-peg"]["y"]]
        self.gripper = [0.0, 0.0]
        self.holding = False
        self.rng = random.Random(seed)

    def observation(self) -> list[float]:
        return [*self.gripper, *self.nut, *self.peg, 1.0 if self.holding else 0.0]

    def act(self, human: bool) -> list[float]:
        """One action toward the nut, then toward the peg: the operator's, or the policy's (which
        aims beside a nut far to the left)."""
        target = self.peg if self.holding else self.nut
        if not human and not self.holding and self.nut[0] < -0.04:
            target = [self.nut[0] + 0.05, self.nut[1]]
        dx, dy = target[0] - self.gripper[0], target[1] - self.gripper[1]
        dist = max((dx * dx + dy * dy) ** 0.5, 1e-9)
        scale = min(STEP, dist) / dist
        noise = 0.0 if human else self.rng.gauss(0.0, 0.002)
        return [dx * scale + noise, dy * scale + noise, 0.0, 0.0, 0.0, 0.0, 1.0 if self.holding else 0.0]

    def step(self, action: list[float]) -> list[str]:
        """Moves; returns the stages completed ("grasp", "insert")."""
        self.gripper = [self.gripper[0] + action[0], self.gripper[1] + action[1]]
        near = lambda p: abs(self.gripper[0] - p[0]) < 0.01 and abs(self.gripper[1] - p[1]) < 0.01
        if not self.holding and near(self.nut):
            self.holding = True
            return ["grasp"]
        if self.holding:
            self.nut = list(self.gripper)
            if near(self.peg):
                return ["insert"]
        return []


class Recording:
    """An episode's MCAP file in Mulligan's episode format, in memory."""

    def __init__(self):
        self.buffer = io.BytesIO()
        self.writer = Writer(self.buffer)
        self.writer.start(profile="", library="mulligan toy_robot example")
        schema = self.writer.register_schema(name="mulligan.Json", encoding="jsonschema", data=b'{"type":"object"}')
        self.channels = {
            topic: self.writer.register_channel(topic=f"/mulligan/{topic}", message_encoding="json", schema_id=schema)
            for topic in ("observation", "action", "stage", "intervention")
        }

    def add(self, topic: str, step: int, body: dict) -> None:
        t = step * PERIOD_NS
        data = json.dumps({"step": step, **body}).encode()
        self.writer.add_message(self.channels[topic], log_time=t, data=data, publish_time=t)

    def finish(self) -> bytes:
        self.writer.finish()
        return self.buffer.getvalue()


def run(ep) -> tuple[bool, int | None, float, bytes]:
    """Runs one episode: its outcome (success, failed stage), its length and its recording."""
    robot = ToyRobot(ep.placement, seed=(ep.policy or {}).get("seed", ep.id))
    rec = Recording()
    # Demonstrations are the operator's; evaluations (and the autonomous arms' collection) are
    # hands off; in a supervised collection the operator takes over when the policy is failing.
    human = ep.purpose in ("demo", "counterfactual")
    reached = []
    steps = min(ep.horizon_steps, 60)
    for step in range(steps):
        if ep.supervised and not human and step == TAKE_OVER_AT and not reached:
            human = True
            rec.add("intervention", step, {"event": "start"})
        rec.add("observation", step, {"values": robot.observation()})
        action = robot.act(human)
        rec.add("action", step, {"source": "human" if human else "policy", "values": action})
        for stage in robot.step(action):
            reached.append(stage)
            rec.add("stage", step, {"stage": stage, "event": "complete"})
        if "insert" in reached:
            steps = step + 1
            break
    success = "insert" in reached
    failed_stage = None if success else len(reached)
    return success, failed_stage, steps * PERIOD_NS / 1e9, rec.finish()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("url")
    parser.add_argument("--token")
    args = parser.parse_args()
    campaign = Campaign(args.url, token=args.token)
    done = {}
    for ep in campaign.episodes(give_up_s=900):
        success, failed_stage, duration_s, recording = run(ep)
        ep.report(success=success, failed_stage=failed_stage, duration_s=duration_s, recording=recording)
        key = f"round {ep.round} {ep.purpose}"
        ok, n = done.get(key, (0, 0))
        done[key] = (ok + success, n + 1)
    print(json.dumps({k: {"successes": ok, "episodes": n} for k, (ok, n) in sorted(done.items())}))


if __name__ == "__main__":
    main()
