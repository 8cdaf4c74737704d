"""Sampling and Alg. 2 through the Python host: invariants that need no CLI."""

from __future__ import annotations

import math
import random
from typing import Any

import numpy as np
import pytest

import cases
from mulligan_planner import Planner, PlannerError

REASONS = {"promoted-failure", "coverage-fill", "counterfactual"}


def _stage_key(outcome: dict[str, Any]) -> float:
    stage = outcome["failed_stage"]
    return math.inf if stage is None else stage


# -- sampling -----------------------------------------------------------------------------------


def test_sobol_shape_bounds_and_dtype(planner: Planner, space: list[dict[str, Any]]) -> None:
    points = planner.sobol(space, 7, 0, 100)
    assert isinstance(points, np.ndarray)
    assert points.dtype == np.float64
    assert points.shape == (100, 3)
    lows = np.array([d["low"] for d in space])
    highs = np.array([d["high"] for d in space])
    assert np.all(points >= lows) and np.all(points <= highs)
    assert len(np.unique(points, axis=0)) == 100


def test_sobol_skip_continues_the_sequence(planner: Planner, space: list[dict[str, Any]]) -> None:
    whole = planner.sobol(space, 3, 0, 20)
    assert np.array_equal(planner.sobol(space, 3, 5, 15), whole[5:])
    assert not np.array_equal(planner.sobol(space, 4, 0, 20), whole)


def test_sobol_empty_and_space_forms(planner: Planner, space: list[dict[str, Any]]) -> None:
    assert planner.sobol(space, 1, 0, 0).shape == (0, 3)
    as_dict = planner.sobol({"dimensions": space}, 1, 0, 5)
    assert np.array_equal(as_dict, planner.sobol(space, 1, 0, 5))
    # unit and periodic are optional
    minimal = [{"name": "x", "low": 0, "high": 1}]
    assert planner.sobol(minimal, 1, 0, 4).shape == (4, 1)


def test_derive_seed(planner: Planner) -> None:
    seeds = {
        planner.derive_seed(42, purpose, r)
        for purpose in ("base-demos", "evaluation", "candidates", "uniform")
        for r in range(20)
    }
    assert len(seeds) == 80
    assert all(isinstance(s, int) and 0 <= s < 2**32 for s in seeds)
    assert planner.derive_seed(42, "base_demos", 3) == planner.derive_seed(42, "base-demos", 3)
    assert planner.derive_seed(42, "evaluation", 1) != planner.derive_seed(43, "evaluation", 1)
    with pytest.raises(PlannerError) as raised:
        planner.derive_seed(42, "training", 0)
    assert raised.value.field == "purpose"
    with pytest.raises(PlannerError) as raised:
        planner.derive_seed(42, "uniform", 2**20)
    assert (raised.value.kind, raised.value.field) == ("invalid-input", "round")


# -- selection ----------------------------------------------------------------------------------


@pytest.mark.parametrize("case", range(40))
def test_plan_invariants(planner: Planner, case: int) -> None:
    request = cases.select_request(random.Random(f"invariants/{case}"))
    config = request["config"]
    plan = planner.select_initial_states(**request)

    assert len(plan) == config["budget"]
    for pick in plan:
        assert set(pick) == {"state", "reason", "evaluation_index", "candidate_index"}
        assert pick["reason"] in REASONS - {"counterfactual"}
        assert len(pick["state"]) == len(request["space"]["dimensions"])

    reasons = [p["reason"] for p in plan]
    promoted = [p for p in plan if p["reason"] == "promoted-failure"]
    assert reasons == ["promoted-failure"] * len(promoted) + ["coverage-fill"] * (len(plan) - len(promoted))
    assert len(promoted) <= config["promotion_cap"]

    evaluation = request["evaluation"]
    failures = [o for o in evaluation if not o["success"]]
    distinct_failures = {tuple(o["state"]) for o in failures}
    assert len(promoted) == min(config["promotion_cap"], len(distinct_failures))
    for pick in promoted:
        source = evaluation[pick["evaluation_index"]]
        assert not source["success"]
        assert pick["state"] == source["state"]
        assert pick["candidate_index"] is None
    assert len({tuple(p["state"]) for p in promoted}) == len(promoted)
    stages = [_stage_key(evaluation[p["evaluation_index"]]) for p in promoted]
    assert stages == sorted(stages), "earliest failed stage first"

    candidates = planner.sobol(request["space"], config["seed"], 0, config["candidates"])
    fills = [p for p in plan if p["reason"] == "coverage-fill"]
    for pick in fills:
        assert pick["evaluation_index"] is None
        assert pick["state"] == candidates[pick["candidate_index"]].tolist()
    assert len({p["candidate_index"] for p in fills}) == len(fills)


def test_plan_is_deterministic_across_instances(planner: Planner) -> None:
    other = Planner(planner.path)
    for case in range(5):
        request = cases.select_request(random.Random(f"determinism/{case}"))
        assert other.select_initial_states(**request) == planner.select_initial_states(**request)
        assert np.array_equal(other.sobol(request["space"], 9, 0, 50), planner.sobol(request["space"], 9, 0, 50))


def test_numpy_inputs_accepted(planner: Planner, space: list[dict[str, Any]], config: dict[str, Any]) -> None:
    collected = planner.sobol(space, 1, 0, 20)  # a 20 × 3 array
    failure = planner.sobol(space, 2, 0, 1)[0]
    evaluation = [{"state": failure, "success": np.bool_(False), "failed_stage": np.uint32(1)}]
    np_config = {
        "budget": np.int64(config["budget"]),
        "promotion_cap": np.uint8(config["promotion_cap"]),
        "candidates": np.int32(config["candidates"]),
        "seed": np.uint64(config["seed"]),
        "hardness_bias": np.float32(0.0),
        "hardness_bandwidth": np.float64(0.2),
    }
    numpy_space = [dict(d, low=np.float64(d["low"]), high=np.float64(d["high"])) for d in space]
    from_numpy = planner.select_initial_states(numpy_space, collected, evaluation, [], np_config)
    from_lists = planner.select_initial_states(
        space,
        collected.tolist(),
        [{"state": failure.tolist(), "success": False, "failed_stage": 1}],
        [],
        config,
    )
    assert from_numpy == from_lists
    assert from_numpy[0]["reason"] == "promoted-failure"
    assert all(type(x) is float for pick in from_numpy for x in pick["state"])
    # an empty 2-D array (or an empty 1-D one) is "nothing collected"
    assert planner.select_initial_states(space, np.empty((0, 3)), [], [], config) == planner.select_initial_states(
        space, np.array([]), [], [], config
    )


def test_hardness_bias_changes_the_fill(planner: Planner, space: list[dict[str, Any]], config: dict[str, Any]) -> None:
    # failures clustered in one corner, successes everywhere else
    corner = [[0.1 + 0.001 * i, 0.2, 1.0] for i in range(5)]
    history = [{"state": s, "success": False, "failed_stage": 0} for s in corner]
    history += [{"state": s, "success": True} for s in planner.sobol(space, 11, 0, 40)]
    collected = planner.sobol(space, 1, 0, 20)
    plain = planner.select_initial_states(space, collected, [], history, config)
    assert plain == planner.select_initial_states(space, collected, [], history, dict(config, hardness_bias=0.0))
    assert plain == planner.select_initial_states(space, collected, [], [], config), "bias 0 ignores history"
    biased = planner.select_initial_states(space, collected, [], history, dict(config, hardness_bias=10.0))
    assert len(biased) == len(plain)
    assert biased != plain


def test_replace_with_counterfactual(planner: Planner, space: list[dict[str, Any]], config: dict[str, Any]) -> None:
    evaluation = [
        {"state": [0.1, 0.2, 1.0], "success": False, "failed_stage": 1},
        {"state": [-0.1, 0.0, 2.0], "success": False, "failed_stage": 0},
    ]
    plan = planner.select_initial_states(space, [], evaluation, [], config)
    assert [p["evaluation_index"] for p in plan[:2]] == [1, 0]
    replaced = planner.replace_with_counterfactual(plan, 1)
    assert len(replaced) == len(plan)
    assert replaced[:2] == plan[:2]
    assert replaced[2] == {**plan[1], "reason": "counterfactual"}
    assert replaced[3:] == plan[2:-1], "the last coverage-fill pick is dropped"
    # numpy states and snake_case-less minimal dicts are accepted
    minimal = [{"state": np.asarray(p["state"]), "reason": p["reason"]} for p in plan]
    assert len(planner.replace_with_counterfactual(minimal, 0)) == len(plan)


def test_replace_with_counterfactual_rejections(planner: Planner, space: list[dict[str, Any]], config: dict[str, Any]) -> None:
    plan = planner.select_initial_states(space, [], [], [], config)
    with pytest.raises(PlannerError) as raised:
        planner.replace_with_counterfactual(plan, len(plan))
    assert (raised.value.kind, raised.value.field) == ("invalid-input", "at")
    bad = [dict(p) for p in plan]
    bad[2]["reason"] = "lucky-guess"
    with pytest.raises(PlannerError) as raised:
        planner.replace_with_counterfactual(bad, 0)
    assert raised.value.field == "plan[2].reason"
    assert len(planner.replace_with_counterfactual(plan, 0)) == len(plan)


# -- rejections ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("change", "kind", "field"),
    [
        (lambda r: r["collected"].__setitem__(0, [math.nan, 0.0, 0.0]), "invalid-input", "collected[0][0]"),
        (lambda r: r["collected"].__setitem__(1, [0.0, 0.0]), "invalid-input", "collected[1]"),
        (
            lambda r: r["evaluation"].__setitem__(1, {"state": [0.0, math.inf, 0.0], "success": False}),
            "invalid-input",
            "evaluation[1].state[1]",
        ),
        (lambda r: r["history"].append({"state": [0.0, -math.inf, 0.0], "success": True}), "invalid-input", "history[0].state[1]"),
        (lambda r: r["config"].update(promotion_cap=9), "invalid-input", "config.promotion_cap"),
        (lambda r: r["config"].update(candidates=4), "invalid-input", "config.candidates"),
        (lambda r: r["config"].update(hardness_bandwidth=0.0), "invalid-input", "config.hardness_bandwidth"),
        (lambda r: r["config"].update(budget=2**32), "invalid-input", "config.budget"),
        (lambda r: r["space"].__setitem__(1, dict(r["space"][0])), "invalid-space", "dimensions[1].name"),
        (lambda r: r["space"][2].update(low=7.0), "invalid-space", "dimensions[2]"),
        (lambda r: r["space"].clear(), "invalid-space", "dimensions"),
    ],
)
def test_rejections_name_the_field(
    planner: Planner, space: list[dict[str, Any]], config: dict[str, Any], change: Any, kind: str, field: str
) -> None:
    request: dict[str, Any] = {
        "space": [dict(d) for d in space],
        "collected": [[0.0, 0.0, 0.0], [0.1, 0.1, 0.1]],
        "evaluation": [{"state": [0.0, 0.1, 0.2], "success": True}, {"state": [0.0, 0.1, 0.3], "success": False}],
        "history": [],
        "config": dict(config),
    }
    change(request)
    with pytest.raises(PlannerError) as raised:
        planner.select_initial_states(**request)
    assert raised.value.kind == kind
    assert raised.value.field.startswith(field), raised.value
    assert str(raised.value) == f"{kind.replace('-', ' ')}: {raised.value.field}: {raised.value.reason}"
