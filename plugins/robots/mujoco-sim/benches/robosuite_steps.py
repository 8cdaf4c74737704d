"""robosuite's own env.step on NutAssemblySquare with the Panda, for benches/sim_loop.rs.

The bench starts this once and writes a line per round: `go SECONDS` runs robosuite's
NutAssemblySquare (Panda, OSC_POSE, no renderer, no cameras) with a constant action for about
SECONDS, then resets once, and answers `control_steps step_seconds reset_seconds`; `quit` ends
it. Interpreter: the venv of
../fixtures/requirements.txt (robosuite with its dependencies), named by MULLIGAN_ROBOSUITE_PYTHON.
"""

import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "fixtures"))
import gen_robosuite_osc  # noqa: E402  (the environment, with MuJoCo 3.17's shims)
import numpy as np  # noqa: E402

HORIZON = 400


def main():
    env = gen_robosuite_osc.square_env(horizon=HORIZON)
    env.reset()
    action = np.zeros(7)
    action[6] = -1.0
    print("ready", flush=True)
    for line in sys.stdin:
        words = line.split()
        if not words or words[0] == "quit":
            break
        seconds = float(words[1])
        start = time.perf_counter()
        steps = 0
        while time.perf_counter() - start < seconds:
            env.step(action)
            steps += 1
        stepping = time.perf_counter() - start
        # One reset per round, timed on its own (an episode of 400 steps takes longer than a
        # round here).
        start = time.perf_counter()
        env.reset()
        print(steps, stepping, time.perf_counter() - start, flush=True)

if __name__ == "__main__":
    main()
