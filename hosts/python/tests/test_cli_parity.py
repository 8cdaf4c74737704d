"""The Python host against the ``mulligan`` CLI on seeded random requests.

Both run the same ``planner.wasm`` (the CLI gets ``--component`` with the file the Python
planner loaded), so results must be equal bit for bit: floats are compared with ``==``.
A request the component rejects must be rejected by both, with the same message. A smaller
sweep runs the CLI with ``--native`` (the Rust core, no component), which must agree too.

The CLI is found via ``$MULLIGAN_CLI`` or ``<repo>/target/debug/mulligan``; if it is missing
these tests fail (they never skip).
"""

from __future__ import annotations

import json
import random
from collections.abc import Callable
from typing import Any

import pytest

import cases
from mulligan_planner import Planner, PlannerError

CASES = 50
NATIVE_CASES = 10


def _sobol(p: Planner, r: dict[str, Any]) -> Any:
    return p.sobol(**r).tolist()


def _select(p: Planner, r: dict[str, Any]) -> Any:
    return p.select_initial_states(**r)


def _wilson(p: Planner, r: dict[str, Any]) -> Any:
    return p.wilson(**r)._asdict()


def _t(p: Planner, r: dict[str, Any]) -> Any:
    return p.student_t_mean(**r)._asdict()


def _welch(p: Planner, r: dict[str, Any]) -> Any:
    return p.welch_difference(**r)._asdict()


def _mcnemar(p: Planner, r: dict[str, Any]) -> Any:
    return {"p": p.mcnemar_exact(**r)}


def _fisher(p: Planner, r: dict[str, Any]) -> Any:
    return {"p": p.fisher_exact(**r)}


def _lambda_returns(p: Planner, r: dict[str, Any]) -> Any:
    args = dict(r)
    args["lambda_"] = args.pop("lambda")
    return p.lambda_returns(**args).tolist()


Generator = Callable[[random.Random], dict[str, Any]]
Call = Callable[[Planner, dict[str, Any]], Any]

# CLI arguments, request generator, the Python call giving the CLI's JSON result.
COMMANDS: dict[str, tuple[list[str], Generator, Call]] = {
    "sobol": (["sobol"], cases.sobol_request, _sobol),
    "select": (["select"], cases.select_request, _select),
    "wilson": (["stats", "wilson"], cases.wilson_request, _wilson),
    "t": (["stats", "t"], cases.t_request, _t),
    "welch": (["stats", "welch"], cases.welch_request, _welch),
    "mcnemar": (["stats", "mcnemar"], cases.mcnemar_request, _mcnemar),
    "fisher": (["stats", "fisher"], cases.fisher_request, _fisher),
    "lambda-returns": (["targets", "lambda-returns"], cases.lambda_returns_request, _lambda_returns),
}


def _compare(planner: Planner, command: str, case: int, native: bool) -> None:
    args, generate, call = COMMANDS[command]
    request = generate(random.Random(f"{command}/{case}"))
    try:
        expected: Any = call(planner, request)
        error: PlannerError | None = None
    except PlannerError as e:
        expected, error = None, e
    done = cases.run_cli(args, request, planner.path, native=native)
    where = f"mulligan {' '.join(args)} on {json.dumps(request)}"
    if error is not None:
        assert done.returncode == 2, f"{where}: Python raised {error}, the CLI exited {done.returncode}"
        assert str(error) in done.stderr, f"{where}: CLI said {done.stderr!r}, Python said {error}"
        return
    assert done.returncode == 0, f"{where}: exit {done.returncode}: {done.stderr.strip()}"
    got = json.loads(done.stdout)
    assert got == expected, f"{where}: CLI {got} != Python {expected}"


@pytest.mark.parametrize("case", range(CASES))
@pytest.mark.parametrize("command", list(COMMANDS))
def test_matches_cli(planner: Planner, command: str, case: int) -> None:
    _compare(planner, command, case, native=False)


@pytest.mark.parametrize("case", range(NATIVE_CASES))
@pytest.mark.parametrize("command", list(COMMANDS))
def test_matches_cli_native(planner: Planner, command: str, case: int) -> None:
    _compare(planner, command, case, native=True)


@pytest.mark.parametrize(
    ("args", "request_", "field"),
    [
        (["stats", "wilson"], {"successes": 3, "trials": 0, "z": 1.0}, "trials"),
        (["targets", "lambda-returns"], {"rewards": [], "discounts": [], "values": [], "lambda": 0.5}, "rewards"),
        (
            ["select"],
            {
                "space": {"dimensions": [{"name": "x", "unit": "m", "low": 0.0, "high": 1.0, "periodic": False}]},
                "collected": [[0.5, 0.5]],
                "evaluation": [],
                "history": [],
                "config": {"budget": 2, "promotion_cap": 0, "candidates": 16, "seed": 1},
            },
            "collected[0]",
        ),
    ],
)
def test_rejections_match_cli(planner: Planner, args: list[str], request_: dict[str, Any], field: str) -> None:
    command = {tuple(v[0]): k for k, v in COMMANDS.items()}[tuple(args)]
    with pytest.raises(PlannerError) as raised:
        COMMANDS[command][2](planner, request_)
    assert raised.value.field == field
    done = cases.run_cli(args, request_, planner.path)
    assert done.returncode == 2
    assert done.stdout == ""
    assert str(raised.value) in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1
