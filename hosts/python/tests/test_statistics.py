"""The statistics interface through the Python host, against values known in closed form or
from the reference implementations (R ``binom.test``, scipy's documented examples)."""

from __future__ import annotations

import math
import statistics as pystats

import numpy as np
import pytest

from mulligan_planner import Estimate, Interval, Planner, PlannerError

approx = pytest.approx


def _wilson(successes: int, trials: int, z: float) -> tuple[float, float]:
    p = successes / trials
    centre = (p + z * z / (2 * trials)) / (1 + z * z / trials)
    half = z / (1 + z * z / trials) * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials))
    return centre - half, centre + half


@pytest.mark.parametrize(("successes", "trials", "z"), [(8, 10, 1.0), (43, 50, 1.96), (0, 20, 1.96), (20, 20, 2.576)])
def test_wilson(planner: Planner, successes: int, trials: int, z: float) -> None:
    interval = planner.wilson(successes, trials, z)
    assert isinstance(interval, Interval)
    low, high = interval
    assert (low, high) == approx(_wilson(successes, trials, z), rel=1e-12, abs=1e-15)
    assert interval.low == low and interval.high == high


def test_clopper_pearson(planner: Planner) -> None:
    # R: binom.test(8, 10)$conf.int
    assert planner.clopper_pearson(8, 10, 0.95) == approx((0.4439045376923585, 0.9747892736731666), rel=1e-10)
    # the edges are exact: 0 successes → low 0; all successes → high 1; (α/2)^(1/n) closed form
    low, high = planner.clopper_pearson(0, 10, 0.95)
    assert low == 0.0 and high == approx(1 - 0.025 ** (1 / 10), rel=1e-10)
    assert planner.clopper_pearson(10, 10, 0.95).high == 1.0


def test_student_t_mean(planner: Planner) -> None:
    est = planner.student_t_mean([1, 2, 4], 0.95)
    assert isinstance(est, Estimate)
    t = 4.302652729749464  # t_{0.975, 2}
    se = pystats.stdev([1, 2, 4]) / math.sqrt(3)
    assert est.value == approx(7 / 3, rel=1e-15)
    assert (est.low, est.high) == approx((7 / 3 - t * se, 7 / 3 + t * se), rel=1e-10)
    assert planner.student_t_mean(np.array([1.0, 2.0, 4.0]), 0.95) == est


def test_welch_difference(planner: Planner) -> None:
    a, b = [0.9, 0.92, 0.88, 0.91], [0.8, 0.84, 0.79]
    est = planner.welch_difference(a, b, 0.95)
    assert est.value == approx(pystats.mean(a) - pystats.mean(b), rel=1e-12)
    assert est.low < est.value < est.high
    assert est.value - est.low == approx(est.high - est.value, rel=1e-9)
    wider = planner.welch_difference(a, b, 0.99)
    assert wider.low < est.low and wider.high > est.high


def test_exact_tests(planner: Planner) -> None:
    # sign test: 2 · P(X ≥ 8 | n = 10, p = 1/2) = 2 · 56 / 1024
    assert planner.sign_test(8, 10) == approx(112 / 1024, rel=1e-12)
    # McNemar on (3, 9): the sign test on 12 discordant pairs, 2 · P(X ≤ 3)
    assert planner.mcnemar_exact(3, 9) == approx(2 * (1 + 12 + 66 + 220) / 4096, rel=1e-12)
    assert planner.mcnemar_exact(0, 0) == 1.0
    # scipy.stats.fisher_exact docs example [[1, 9], [11, 3]]
    assert planner.fisher_exact(1, 9, 11, 3) == approx(0.0027594561852200836, rel=1e-10)
    assert isinstance(planner.fisher_exact(1, 1, 1, 1), float)


def test_bootstrap_se(planner: Planner) -> None:
    rng = np.random.default_rng(0)
    samples = rng.normal(size=200)
    se = planner.bootstrap_se(samples, 2000, 5)
    assert se == planner.bootstrap_se(samples.tolist(), 2000, 5), "seeded: same inputs, same bits"
    assert se != planner.bootstrap_se(samples, 2000, 6)
    assert se == approx(np.std(samples, ddof=1) / math.sqrt(200), rel=0.1)
    assert planner.bootstrap_se([2.0] * 10, 100, 1) == 0.0


def test_failure_concentration(planner: Planner) -> None:
    hardness = [0.1, 0.9, 0.5, 0.3]
    assert planner.failure_concentration(hardness, [0, 1, 1, 0], 0.5) == 1.0
    assert planner.failure_concentration(hardness, [1, 0, 0, 1], 0.5) == 0.0
    assert planner.failure_concentration(hardness, [1, 1, 1, 1], 0.5) == approx(0.5)


@pytest.mark.parametrize(
    ("call", "field"),
    [
        (lambda p: p.wilson(3, 0, 1.96), "trials"),
        (lambda p: p.wilson(11, 10, 1.96), "successes"),
        (lambda p: p.wilson(3, 10, -1.0), "z"),
        (lambda p: p.clopper_pearson(3, 10, 1.5), "confidence"),
        (lambda p: p.student_t_mean([1.0], 0.95), "samples"),
        (lambda p: p.student_t_mean([1.0, math.nan], 0.95), "samples[1]"),
        (lambda p: p.welch_difference([1.0, 2.0], [3.0], 0.95), "b"),
        (lambda p: p.sign_test(3, 0), "trials"),
        (lambda p: p.wilson(-1, 10, 1.0), "successes"),
        (lambda p: p.fisher_exact(0, 0, 0, 2**64), "d"),
    ],
)
def test_rejections(planner: Planner, call: object, field: str) -> None:
    with pytest.raises(PlannerError) as raised:
        call(planner)  # type: ignore[operator]
    assert raised.value.kind == "invalid-input"
    assert raised.value.field.startswith(field), raised.value
