"""Shared fixtures: one :class:`~mulligan_planner.Planner` for the session, and reset spaces."""

from __future__ import annotations

import math
from typing import Any

import pytest

from mulligan_planner import Planner


@pytest.fixture(scope="session")
def planner() -> Planner:
    """The planner loaded from the default location (``$MULLIGAN_PLANNER_WASM`` or the repo)."""
    return Planner()


@pytest.fixture
def space() -> list[dict[str, Any]]:
    """A small 3-D reset space (two linear dimensions, one periodic)."""
    return [
        {"name": "nut_x", "unit": "m", "low": -0.115, "high": 0.115, "periodic": False},
        {"name": "nut_y", "unit": "m", "low": -0.255, "high": 0.255, "periodic": False},
        {"name": "nut_yaw", "unit": "rad", "low": 0.0, "high": math.tau, "periodic": True},
    ]


@pytest.fixture
def config() -> dict[str, Any]:
    """A selection config: 8 picks, up to 3 promoted failures, 4096 candidates."""
    return {"budget": 8, "promotion_cap": 3, "candidates": 4096, "seed": 7}
