"""Small result records returned by :class:`~mulligan_planner.Planner`.

They are :class:`typing.NamedTuple` s, so they unpack like tuples
(``low, high = planner.wilson(8, 10, 1.96)``) and read like records (``interval.low``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import numpy.typing as npt


class Interval(NamedTuple):
    """A confidence interval (WIT ``interval``)."""

    low: float
    high: float


class Estimate(NamedTuple):
    """A point estimate with its confidence interval (WIT ``estimate``)."""

    value: float
    low: float
    high: float


class Chunked(NamedTuple):
    """Per-chunk discounted reward sums and chunk discounts (WIT ``chunked``)."""

    sums: npt.NDArray[np.float64]
    discounts: npt.NDArray[np.float64]
