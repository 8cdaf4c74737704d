"""The critic-target interface through the Python host, against small reference computations."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest

from mulligan_planner import Chunked, Planner, PlannerError

approx = pytest.approx


def _lambda_returns(r: list[float], d: list[float], v: list[float], lam: float) -> list[float]:
    out = [0.0] * len(r)
    g = v[-1]
    for t in reversed(range(len(r))):
        g = r[t] + d[t] * ((1 - lam) * v[t] + lam * g)
        out[t] = g
    return out


def _n_step(r: list[float], d: list[float], v: list[float], n: int) -> list[float]:
    out = []
    for t in range(len(r)):
        g, disc = 0.0, 1.0
        end = min(t + n, len(r))
        for k in range(t, end):
            g += disc * r[k]
            disc *= d[k]
        out.append(g + disc * v[end - 1])
    return out


def test_chunk_rewards(planner: Planner) -> None:
    chunked = planner.chunk_rewards([1, 2, 3, 4, 5], 0.9, 2, True)
    assert isinstance(chunked, Chunked)
    assert chunked.sums.tolist() == approx([1 + 0.9 * 2, 3 + 0.9 * 4, 5])
    assert chunked.discounts.tolist() == approx([0.81, 0.81, 0.0])
    open_ended = planner.chunk_rewards(np.arange(1.0, 6.0), 0.9, 2, False)
    assert open_ended.discounts.tolist() == approx([0.81, 0.81, 0.9])


def test_lambda_returns(planner: Planner) -> None:
    rng = random.Random(1)
    for _ in range(20):
        n = rng.randint(1, 40)
        r = [rng.uniform(-1, 1) for _ in range(n)]
        d = [rng.choice([0.0, 0.99, rng.random()]) for _ in range(n)]
        v = [rng.uniform(-5, 5) for _ in range(n)]
        lam = rng.random()
        got = planner.lambda_returns(r, d, v, lam)
        assert isinstance(got, np.ndarray) and got.dtype == np.float64
        assert got.tolist() == approx(_lambda_returns(r, d, v, lam), rel=1e-12, abs=1e-12)
    assert planner.lambda_returns([1, 1, 1], [0.9, 0.9, 0], [0.5, 0.5, 0.5], 0.9).tolist() == approx(
        [2.54755, 1.855, 1.0]
    )


def test_n_step_returns(planner: Planner) -> None:
    assert planner.n_step_returns([1, 1, 1], [0.9, 0.9, 0], [0.5, 0.5, 0.5], 2).tolist() == approx([2.305, 1.9, 1.0])
    rng = random.Random(2)
    for _ in range(20):
        m = rng.randint(1, 30)
        r = [rng.uniform(-1, 1) for _ in range(m)]
        d = [rng.choice([0.0, 0.99]) for _ in range(m)]
        v = [rng.uniform(-5, 5) for _ in range(m)]
        n = rng.randint(1, 8)
        assert planner.n_step_returns(r, d, v, n).tolist() == approx(_n_step(r, d, v, n), rel=1e-12, abs=1e-12)


def test_lambda_schedule(planner: Planner) -> None:
    assert planner.lambda_schedule(0, "linear", 0.9, 100) == approx(0.9)
    assert planner.lambda_schedule(10, "linear", 0.9, 100) == approx(0.81)
    assert planner.lambda_schedule(10, "cosine", 0.95, 100) == approx(0.95 * 0.5 * (1 + math.cos(math.pi * 0.1)))
    assert planner.lambda_schedule(100, "cosine", 0.95, 100) == approx(0.0, abs=1e-15)
    assert planner.lambda_schedule(10**9, "linear", 0.9, 100) == 0.0
    with pytest.raises(PlannerError) as raised:
        planner.lambda_schedule(0, "exponential", 0.9, 100)  # type: ignore[arg-type]
    assert raised.value.field == "schedule"


def test_expectile(planner: Planner) -> None:
    diffs = [-2.0, -0.5, 0.0, 1.0, 3.0]
    assert planner.expectile_weights(diffs, 0.7).tolist() == approx([0.3, 0.3, 0.7, 0.7, 0.7])
    loss = sum((0.3 if u < 0 else 0.7) * u * u for u in diffs) / len(diffs)
    assert planner.expectile_loss(diffs, 0.7) == approx(loss, rel=1e-12)


def test_categorical(planner: Planner) -> None:
    centers = planner.bin_centers(0.0, 1.0, 4)
    assert centers.tolist() == approx([0.125, 0.375, 0.625, 0.875])

    two_hot = planner.categorical_projection([0.2, 0.875, 0.0], 0.0, 1.0, 4, 0.0)
    assert two_hot.shape == (3, 4)
    assert two_hot[0].tolist() == approx([0.7, 0.3, 0.0, 0.0])
    assert two_hot[1].tolist() == approx([0.0, 0.0, 0.0, 1.0])
    assert two_hot[:2] @ centers == approx([0.2, 0.875])

    gauss = planner.categorical_projection(np.linspace(-1.0, 1.0, 7), -2.0, 2.0, 51, 0.1)
    assert gauss.shape == (7, 51)
    assert gauss.sum(axis=1) == approx(np.ones(7), rel=1e-12)
    assert np.all(gauss >= 0)

    # the expectation takes the rows as a 2-D array, a list of rows or the flat row-major list
    expected = planner.categorical_expectation(two_hot, 0.0, 1.0, 4)
    assert expected.tolist() == approx((two_hot @ centers).tolist())
    assert planner.categorical_expectation(two_hot.tolist(), 0.0, 1.0, 4).tolist() == expected.tolist()
    assert planner.categorical_expectation(two_hot.ravel(), 0.0, 1.0, 4).tolist() == expected.tolist()


def test_best_of_n(planner: Planner) -> None:
    assert planner.best_of_n([1.0, 3.0, 3.0, -1.0]) == 1
    assert planner.best_of_n(np.array([-5.0])) == 0
    with pytest.raises(PlannerError) as raised:
        planner.best_of_n([1.0, math.nan])
    assert raised.value.field == "q[1]"
    with pytest.raises(PlannerError):
        planner.best_of_n([])


@pytest.mark.parametrize(
    ("call", "field"),
    [
        (lambda p: p.lambda_returns([], [], [], 0.5), "rewards"),
        (lambda p: p.lambda_returns([1.0, 2.0], [0.9], [0.0, 0.0], 0.5), "discounts"),
        (lambda p: p.lambda_returns([1.0], [0.9], [0.0], 1.5), "lambda"),
        (lambda p: p.chunk_rewards([1.0], 0.9, 0, True), "h"),
        (lambda p: p.bin_centers(1.0, 0.0, 4), "v_max"),
        (lambda p: p.categorical_expectation([0.5, 0.5, 0.0], 0.0, 1.0, 2), "probs"),
        (lambda p: p.expectile_weights([math.inf], 0.7), "diffs[0]"),
    ],
)
def test_rejections(planner: Planner, call: object, field: str) -> None:
    with pytest.raises(PlannerError) as raised:
        call(planner)  # type: ignore[operator]
    assert raised.value.kind == "invalid-input"
    assert raised.value.field.startswith(field), raised.value
