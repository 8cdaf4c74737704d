"""Malformed and extreme inputs through the Python host: a typed rejection or a valid answer,
never a trap, and the instance stays usable throughout."""

from __future__ import annotations

import math
import random
from typing import Any, Callable

import numpy as np
import pytest

import cases
from mulligan_planner import Planner, PlannerError

EXTREMES = [math.nan, math.inf, -math.inf, 1e308, -1e308, 5e-324, -0.0]


def _poison(rng: random.Random, request: dict[str, Any]) -> None:
    """One random defect in a select request."""
    sp, config = request["space"], request["config"]
    dims = sp["dimensions"]
    choice = rng.randrange(10)
    if choice == 0 and request["collected"]:
        row = rng.choice(request["collected"])
        row[rng.randrange(len(row))] = rng.choice(EXTREMES)
    elif choice == 1 and request["evaluation"]:
        rng.choice(request["evaluation"])["state"].append(0.0)
    elif choice == 2:
        d = rng.choice(dims)
        d["low"], d["high"] = d["high"], d["low"]
    elif choice == 3:
        rng.choice(dims)["high"] = rng.choice(EXTREMES)
    elif choice == 4:
        dims.clear()
    elif choice == 5:
        config["candidates"] = rng.choice([0, 2**25, 2**32 - 1])
    elif choice == 6:
        config["promotion_cap"] = config["budget"] + rng.randint(1, 10)
    elif choice == 7:
        config["hardness_bias"] = rng.choice([math.nan, -1.0, math.inf])
    elif choice == 8:
        config["budget"] = 0
    elif request["history"]:
        rng.choice(request["history"])["state"] = []


@pytest.mark.parametrize("case", range(100))
def test_malformed_select(planner: Planner, case: int) -> None:
    rng = random.Random(f"robust/{case}")
    request = cases.select_request(rng)
    _poison(rng, request)
    try:
        plan = planner.select_initial_states(**request)
    except PlannerError as error:
        assert error.kind in ("invalid-space", "invalid-input") and error.field and error.reason
    else:
        assert len(plan) == request["config"]["budget"]


Call = Callable[[Planner, random.Random], Any]

OTHERS: list[Call] = [
    lambda p, r: p.sobol([{"name": "x", "low": 0.0, "high": r.choice(EXTREMES)}], 1, 0, 4),
    lambda p, r: p.sobol([{"name": f"d{i}", "low": 0, "high": 1} for i in range(257)], 1, 0, 1),
    lambda p, r: p.sobol([{"name": "x", "low": 0, "high": 1}] * 2, 1, 0, 2**26),
    lambda p, r: p.sobol([{"name": "", "low": 0, "high": 1}], 1, 0, 1),
    lambda p, r: p.wilson(r.randint(0, 5), r.randint(0, 5), r.choice(EXTREMES + [0.0])),
    lambda p, r: p.clopper_pearson(2**64 - 1, 2**64 - 1, r.choice(EXTREMES + [0.0, 1.0])),
    lambda p, r: p.student_t_mean([r.choice(EXTREMES)] * 3, 0.95),
    lambda p, r: p.welch_difference([], [1.0, 2.0], r.choice(EXTREMES)),
    lambda p, r: p.mcnemar_exact(2**64 - 1, 2**64 - 1),
    lambda p, r: p.fisher_exact(2**63, 2**63, 2**63, 2**63),
    lambda p, r: p.bootstrap_se([1.0, r.choice(EXTREMES)], 0, 1),
    lambda p, r: p.failure_concentration([1.0, 2.0], [1.0], r.choice(EXTREMES)),
    lambda p, r: p.chunk_rewards([r.choice(EXTREMES)], 0.9, 2**32 - 1, False),
    lambda p, r: p.lambda_returns([1.0, 2.0], [0.9, 0.9], [r.choice(EXTREMES), 0.0], 0.5),
    lambda p, r: p.n_step_returns([1.0], [0.9], [0.0], 0),
    lambda p, r: p.lambda_schedule(2**64 - 1, r.choice(["linear", "cosine"]), r.choice(EXTREMES), 0),
    lambda p, r: p.expectile_loss([], r.choice(EXTREMES)),
    lambda p, r: p.bin_centers(0.0, 1.0, r.choice([0, 2**32 - 1])),
    lambda p, r: p.categorical_projection([0.5] * 4, 0.0, 1.0, 2**26, 0.1),
    lambda p, r: p.categorical_expectation(np.full((2, 3), r.choice(EXTREMES)), 0.0, 1.0, 3),
    lambda p, r: p.best_of_n([r.choice(EXTREMES)] * 3),
    lambda p, r: p.replace_with_counterfactual([], 0),
]


@pytest.mark.parametrize("index", range(len(OTHERS)))
def test_malformed_others(planner: Planner, index: int) -> None:
    rng = random.Random(index)
    for _ in range(5):
        try:
            OTHERS[index](planner, rng)
        except PlannerError as error:
            assert error.field and error.reason
    assert planner.best_of_n([0.0, 2.0, 1.0]) == 1
