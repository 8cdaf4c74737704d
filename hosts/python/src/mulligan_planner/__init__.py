"""Mulligan's planner in Python: the ``mulligan:planner@0.1.0`` WebAssembly component hosted
through wasmtime-py.

The planner decides where a supervised-deployment round starts its episodes (Alg. 2: promote
evaluation failures, fill the least-covered part of the reset space, counterfactual
replacement) and computes the evaluation statistics and critic targets. Everything runs inside
the component, so results are bit-identical to the Rust host and the ``mulligan`` CLI.

Usage::

    from mulligan_planner import Planner

    planner = Planner()                      # loads target/components/planner.wasm
    low, high = planner.wilson(8, 10, 1.96)

See :class:`Planner` for every function and the input/output conventions.
"""

from __future__ import annotations

from .errors import PlannerError, PlannerTrap
from .planner import ENV_VAR, Planner, find_component
from .results import Chunked, Estimate, Interval

__version__ = "0.1.0"

__all__ = [
    "ENV_VAR",
    "Chunked",
    "Estimate",
    "Interval",
    "Planner",
    "PlannerError",
    "PlannerTrap",
    "__version__",
    "find_component",
]
