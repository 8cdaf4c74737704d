"""One seed of `mulligan campaign sweep --ray ADDRESS` as a Ray task (the runner embeds this file
and runs it with `python -c`, so the only Python requirement is `ray` itself).

    python sweep_ray.py --address HOST:PORT --log LOG [--num-cpus N] -- mulligan campaign run ...

Connects to the existing Ray cluster at ADDRESS, runs the command as one task on a worker (no
retries: a campaign resumes itself when the sweep is run again), the command's standard error
appended to LOG, a path on the filesystem the cluster shares with the sweep (the sweep reads its
progress there, and the campaign folders must be there too), and exits with the command's exit
code. The MULLIGAN_* variables of this process are passed to the worker.
"""

import argparse
import os
import socket
import subprocess
import sys


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--address", required=True)
    parser.add_argument("--log", required=True)
    parser.add_argument("--num-cpus", type=float, default=1.0)
    parser.add_argument("command", nargs=argparse.REMAINDER)
    args = parser.parse_args()
    command = args.command[1:] if args.command[:1] == ["--"] else args.command
    if not command:
        parser.error("no command to run")
    try:
        import ray
    except ImportError as e:
        print(f"mulligan campaign sweep --ray: this Python ({sys.executable}) has no ray: {e} "
              "(pip install ray, or name another Python with --ray-python)", file=sys.stderr)
        return 2
    # ray.init retries an address where nothing listens for minutes: fail at once instead.
    host, _, port = args.address.rpartition(":")
    try:
        socket.create_connection((host, int(port)), timeout=10).close()
    except (OSError, ValueError) as e:
        print(f"mulligan campaign sweep --ray: cannot connect to the Ray cluster at {args.address}: {e}",
              file=sys.stderr)
        return 2
    env = {k: v for k, v in os.environ.items() if k.startswith("MULLIGAN_")}
    try:
        ray.init(address=args.address, log_to_driver=False, logging_level="ERROR",
                 runtime_env={"env_vars": env})
    except Exception as e:  # ray raises ConnectionError, RuntimeError, ValueError here
        print(f"mulligan campaign sweep --ray: cannot connect to the Ray cluster at {args.address}: {e}",
              file=sys.stderr)
        return 2

    @ray.remote(num_cpus=args.num_cpus, max_retries=0)
    def run(command, log):
        with open(log, "ab") as f:
            try:
                return subprocess.run(command, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                      stderr=f).returncode
            except OSError as e:
                f.write(f"cannot start {command[0]} on the Ray worker: {e}\n".encode())
                return 127

    return ray.get(run.remote(command, args.log))


if __name__ == "__main__":
    sys.exit(main())
