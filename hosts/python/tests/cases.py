"""Seeded random requests shared by the tests, and the ``mulligan`` CLI runner.

Every generator takes a ``random.Random`` and returns one request dict in the CLI's JSON shape
(snake_case keys), which is also exactly the keyword arguments of the matching
``Planner`` method. Floats are rounded to at most 6 decimals so that their JSON text is short
and every JSON parser reads back the same double.
"""

from __future__ import annotations

import json
import os
import random
import subprocess
from pathlib import Path
from typing import Any

import pytest

REPO = Path(__file__).resolve().parents[3]
CLI_ENV = "MULLIGAN_CLI"


def _f(rng: random.Random, low: float, high: float, digits: int = 6) -> float:
    return round(rng.uniform(low, high), digits)


def space(rng: random.Random, max_dims: int = 5) -> dict[str, Any]:
    dims = []
    for i in range(rng.randint(1, max_dims)):
        low = _f(rng, -10.0, 10.0)
        dims.append(
            {
                "name": f"d{i}",
                "unit": rng.choice(["m", "rad", ""]),
                "low": low,
                "high": round(low + _f(rng, 0.01, 20.0), 6),
                "periodic": rng.random() < 0.3,
            }
        )
    return {"dimensions": dims}


def state_in(rng: random.Random, sp: dict[str, Any]) -> list[float]:
    return [_f(rng, d["low"], d["high"]) for d in sp["dimensions"]]


def outcomes(rng: random.Random, sp: dict[str, Any], n: int) -> list[dict[str, Any]]:
    out: list[dict[str, Any]] = []
    for _ in range(n):
        if out and rng.random() < 0.2:
            state = list(rng.choice(out)["state"])  # a repeated initial state
        else:
            state = state_in(rng, sp)
        success = rng.random() < 0.5
        stage = None if success or rng.random() < 0.25 else rng.randint(0, 3)
        out.append({"state": state, "success": success, "failed_stage": stage})
    return out


def sobol_request(rng: random.Random) -> dict[str, Any]:
    return {
        "space": space(rng),
        "seed": rng.randrange(2**32),
        "skip": rng.choice([0, rng.randrange(2**10), rng.randrange(2**20)]),
        "count": rng.randint(0, 40),
    }


def select_request(rng: random.Random) -> dict[str, Any]:
    sp = space(rng, max_dims=4)
    budget = rng.randint(1, 12)
    config: dict[str, Any] = {
        "budget": budget,
        "promotion_cap": rng.randint(0, budget),
        "candidates": rng.randint(budget, 512),
        "seed": rng.randrange(2**32),
    }
    if rng.random() < 0.8:  # otherwise both sides use their defaults (0.0 and 0.2)
        config["hardness_bias"] = 0.0 if rng.random() < 0.4 else _f(rng, 0.0, 3.0, 3)
        config["hardness_bandwidth"] = _f(rng, 0.05, 0.5, 3)
    return {
        "space": sp,
        "collected": [state_in(rng, sp) for _ in range(rng.randint(0, 10))],
        "evaluation": outcomes(rng, sp, rng.randint(0, 10)),
        "history": outcomes(rng, sp, rng.randint(0, 10)),
        "config": config,
    }


def wilson_request(rng: random.Random) -> dict[str, Any]:
    trials = rng.randint(1, 1000)
    return {"successes": rng.randint(0, trials), "trials": trials, "z": _f(rng, 0.1, 4.0, 4)}


def samples(rng: random.Random, low: int, high: int) -> list[float]:
    centre = _f(rng, -5.0, 5.0)
    return [round(centre + rng.gauss(0.0, 1.0), 6) for _ in range(rng.randint(low, high))]


def t_request(rng: random.Random) -> dict[str, Any]:
    return {"samples": samples(rng, 2, 30), "confidence": _f(rng, 0.5, 0.999, 4)}


def welch_request(rng: random.Random) -> dict[str, Any]:
    return {"a": samples(rng, 2, 20), "b": samples(rng, 2, 20), "confidence": _f(rng, 0.5, 0.999, 4)}


def mcnemar_request(rng: random.Random) -> dict[str, Any]:
    return {"a_only": rng.randint(0, 200), "b_only": rng.randint(0, 200)}


def fisher_request(rng: random.Random) -> dict[str, Any]:
    return {k: rng.randint(0, 60) for k in "abcd"}


def lambda_returns_request(rng: random.Random) -> dict[str, Any]:
    n = rng.randint(1, 60)
    discounts = [rng.choice([0.0, 0.99, _f(rng, 0.0, 1.0)]) for _ in range(n)]
    return {
        "rewards": [_f(rng, -1.0, 1.0) for _ in range(n)],
        "discounts": discounts,
        "values": [_f(rng, -5.0, 5.0) for _ in range(n)],
        "lambda": _f(rng, 0.0, 1.0),
    }


def cli_path() -> Path:
    """The ``mulligan`` binary: ``$MULLIGAN_CLI`` or ``<repo>/target/debug/mulligan``.

    Fails the calling test (never skips it) when the binary is missing.
    """
    env = os.environ.get(CLI_ENV)
    path = Path(env) if env else REPO / "target" / "debug" / "mulligan"
    if not path.is_file():
        pytest.fail(
            f"the mulligan CLI is missing at {path}: build it with `cargo build -p mulligan-runner` "
            f"(binary target/debug/mulligan) or point ${CLI_ENV} at it",
            pytrace=False,
        )
    return path


def run_cli(
    args: list[str], request: dict[str, Any], component: Path, native: bool = False
) -> subprocess.CompletedProcess[str]:
    """Run ``mulligan [--native] --component COMPONENT ARGS`` with ``request`` on stdin."""
    command = [str(cli_path())]
    command += ["--native"] if native else ["--component", str(component)]
    return subprocess.run(
        command + args,
        input=json.dumps(request),
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
