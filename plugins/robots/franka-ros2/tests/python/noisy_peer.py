"""A DDS peer (PyPI cyclonedds) that publishes NaN poses on one topic at --rate Hz for --seconds:
messages a robot plugin must reject and count while the campaign goes on. The caller sets
CYCLONEDDS_URI (loopback only)."""

import argparse
import math
import sys
import time

from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.topic import Topic

import ros_msgs as m


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--domain", type=int, required=True)
    ap.add_argument("--topic", required=True)
    ap.add_argument("--frame", default="fr3_link0")
    ap.add_argument("--rate", type=float, default=5.0)
    ap.add_argument("--seconds", type=float, default=60.0)
    a = ap.parse_args()
    dp = DomainParticipant(a.domain)
    w = DataWriter(dp, Topic(dp, "rt" + a.topic, m.PoseStamped))
    sys.stdout.write('{"topic": "ready"}\n')
    sys.stdout.flush()
    deadline = time.monotonic() + a.seconds
    while time.monotonic() < deadline:
        w.write(m.pose_stamped([math.nan, 0.0, 0.3], [0.0, 0.0, 0.0, 1.0], a.frame))
        time.sleep(1.0 / a.rate)


if __name__ == "__main__":
    main()
