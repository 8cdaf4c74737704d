"""Conversions between Python values and the values wasmtime-py passes to the component.

Going in, wasmtime-py is strict about Python types and silent about ranges: an ``f64``
parameter must be a ``float`` (an ``int`` is a ``TypeError``), a ``list<_>`` must be a
``list``, a record must be an object whose attributes carry the WIT field names
(``failed-stage``, with the hyphen), an ``option`` is ``None`` or the payload, and a
``u32``/``u64`` is stored through ctypes, which truncates out-of-range integers without a word.
So every argument is checked and normalised here: wrong Python types raise ``TypeError``
naming the field, integers outside the WIT type raise :class:`PlannerError` (the component
could never see them), and everything else is left for the component to validate.

Coming out, records arrive as ``wasmtime.component.Record`` objects with hyphenated attribute
names; they are turned into dicts, NamedTuples and numpy arrays here.
"""

from __future__ import annotations

import numbers
from collections.abc import Iterable, Mapping
from typing import Any, cast

import numpy as np
import numpy.typing as npt
from wasmtime.component import Record

from .errors import PlannerError

U32_MAX = 2**32 - 1
U64_MAX = 2**64 - 1

REASONS: tuple[str, ...] = ("promoted-failure", "coverage-fill", "counterfactual")
PURPOSES: tuple[str, ...] = ("base-demos", "evaluation", "candidates", "uniform")
SHAPES: tuple[str, ...] = ("linear", "cosine")


def record(**fields: Any) -> Record:
    """A wasmtime-py record; ``snake_case`` keyword names become the WIT ``kebab-case`` names."""
    out = Record()
    for name, value in fields.items():
        setattr(out, name.replace("_", "-"), value)
    return out


def _type_name(value: object) -> str:
    return type(value).__name__


def _is_bool(value: object) -> bool:
    return isinstance(value, (bool, np.bool_))


def to_bool(value: object, field: str) -> bool:
    """A WIT ``bool``: ``bool`` or ``numpy.bool_``."""
    if not _is_bool(value):
        raise TypeError(f"{field}: expected a bool, got {_type_name(value)}")
    return bool(value)


def to_str(value: object, field: str) -> str:
    """A WIT ``string``."""
    if not isinstance(value, str):
        raise TypeError(f"{field}: expected a str, got {_type_name(value)}")
    return value


def to_uint(value: object, field: str, bits: int) -> int:
    """A WIT ``u32``/``u64``: any integral number but a bool, range-checked."""
    if _is_bool(value) or not isinstance(value, numbers.Integral):
        raise TypeError(f"{field}: expected an int, got {_type_name(value)}")
    number = int(value)
    top = U32_MAX if bits == 32 else U64_MAX
    if not 0 <= number <= top:
        raise PlannerError(
            "invalid-input", field, f"must be an integer in 0..={top} (u{bits}), got {number}"
        )
    return number


def to_optional_u32(value: object, field: str) -> int | None:
    """A WIT ``option<u32>``: ``None`` or an int."""
    return None if value is None else to_uint(value, field, 32)


def to_float(value: object, field: str) -> float:
    """A WIT ``f64``: any real number but a bool (NaN and infinities pass; the component judges)."""
    if _is_bool(value) or not isinstance(value, numbers.Real):
        raise TypeError(f"{field}: expected a number, got {_type_name(value)}")
    return float(value)


def _sequence(value: object, field: str, what: str) -> Iterable[Any]:
    """``value`` if it is a non-string, non-mapping iterable."""
    if isinstance(value, (str, bytes, bytearray, Mapping)) or not isinstance(value, Iterable):
        raise TypeError(f"{field}: expected {what}, got {_type_name(value)}")
    return value


def _numeric_array(value: np.ndarray, field: str) -> np.ndarray:
    if value.dtype.kind not in "fiu":
        raise TypeError(f"{field}: expected an array of numbers, got dtype {value.dtype}")
    return value.astype(np.float64, copy=False)


def to_float_list(value: object, field: str) -> list[float]:
    """A WIT ``list<f64>`` from a 1-D numpy array or any iterable of numbers."""
    if isinstance(value, np.ndarray):
        if value.ndim != 1:
            raise TypeError(f"{field}: expected a 1-D array, got shape {value.shape}")
        return cast("list[float]", _numeric_array(value, field).tolist())
    items = _sequence(value, field, "a sequence of numbers")
    if isinstance(items, list) and all(type(x) is float for x in items):
        return list(items)
    return [to_float(x, f"{field}[{i}]") for i, x in enumerate(items)]


def to_states(value: object, field: str) -> list[list[float]]:
    """A WIT ``list<state>`` from a 2-D numpy array (rows are states) or a sequence of states."""
    if isinstance(value, np.ndarray):
        if value.ndim == 1 and value.size == 0:
            return []
        if value.ndim != 2:
            raise TypeError(f"{field}: expected a 2-D array (one row per state), got shape {value.shape}")
        return cast("list[list[float]]", _numeric_array(value, field).tolist())
    rows = _sequence(value, field, "a sequence of states")
    return [to_float_list(row, f"{field}[{i}]") for i, row in enumerate(rows)]


def _check_keys(
    value: object, field: str, required: tuple[str, ...], optional: tuple[str, ...]
) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise TypeError(f"{field}: expected a dict, got {_type_name(value)}")
    missing = [k for k in required if k not in value]
    if missing:
        raise TypeError(f"{field}: missing key(s) {', '.join(map(repr, missing))}")
    unknown = [k for k in value if k not in required and k not in optional]
    if unknown:
        allowed = ", ".join(map(repr, required + optional))
        raise TypeError(f"{field}: unknown key(s) {', '.join(map(repr, unknown))} (allowed: {allowed})")
    return value


def to_space(value: object) -> tuple[Record, int]:
    """A WIT ``reset-space`` and its dimension count.

    Accepts ``{"dimensions": [...]}`` or the list of dimensions itself; each dimension is a dict
    ``{"name", "unit", "low", "high", "periodic"}`` (``unit`` defaults to ``""``, ``periodic``
    to ``False``).
    """
    if isinstance(value, Mapping):
        dims = _check_keys(value, "space", ("dimensions",), ())["dimensions"]
    else:
        dims = value
    out = []
    for i, dim in enumerate(_sequence(dims, "dimensions", "a sequence of dimension dicts")):
        f = f"dimensions[{i}]"
        d = _check_keys(dim, f, ("name", "low", "high"), ("unit", "periodic"))
        out.append(
            record(
                name=to_str(d["name"], f"{f}.name"),
                unit=to_str(d.get("unit", ""), f"{f}.unit"),
                low=to_float(d["low"], f"{f}.low"),
                high=to_float(d["high"], f"{f}.high"),
                periodic=to_bool(d.get("periodic", False), f"{f}.periodic"),
            )
        )
    return record(dimensions=out), len(out)


def to_outcomes(value: object, field: str) -> list[Record]:
    """A WIT ``list<outcome>`` from dicts ``{"state", "success", "failed_stage"}``."""
    out = []
    for i, item in enumerate(_sequence(value, field, "a sequence of outcome dicts")):
        f = f"{field}[{i}]"
        o = _check_keys(item, f, ("state", "success"), ("failed_stage",))
        out.append(
            record(
                state=to_float_list(o["state"], f"{f}.state"),
                success=to_bool(o["success"], f"{f}.success"),
                failed_stage=to_optional_u32(o.get("failed_stage"), f"{f}.failed_stage"),
            )
        )
    return out


CONFIG_DEFAULTS: dict[str, float] = {"hardness_bias": 0.0, "hardness_bandwidth": 0.2}


def to_config(value: object) -> Record:
    """A WIT ``selection.config`` from a dict (``hardness_bias`` 0.0 and
    ``hardness_bandwidth`` 0.2 by default)."""
    c = _check_keys(
        value, "config", ("budget", "promotion_cap", "candidates", "seed"), tuple(CONFIG_DEFAULTS)
    )
    return record(
        budget=to_uint(c["budget"], "config.budget", 32),
        promotion_cap=to_uint(c["promotion_cap"], "config.promotion_cap", 32),
        candidates=to_uint(c["candidates"], "config.candidates", 32),
        seed=to_uint(c["seed"], "config.seed", 32),
        hardness_bias=to_float(c.get("hardness_bias", CONFIG_DEFAULTS["hardness_bias"]), "config.hardness_bias"),
        hardness_bandwidth=to_float(
            c.get("hardness_bandwidth", CONFIG_DEFAULTS["hardness_bandwidth"]), "config.hardness_bandwidth"
        ),
    )


def to_enum(value: object, field: str, names: tuple[str, ...]) -> str:
    """A WIT enum case by name; ``snake_case`` spellings are accepted too.

    An unknown name is checked here because wasmtime-py fails it inside the call, which
    poisons the instance ("cannot enter component instance" on every later call).
    """
    name = to_str(value, field).replace("_", "-")
    if name not in names:
        raise PlannerError("invalid-input", field, f"must be one of {', '.join(names)}, got {value!r}")
    return name


def to_plan(value: object, field: str) -> list[Record]:
    """A WIT ``list<pick>`` from pick dicts as :func:`pick_to_dict` returns them."""
    out = []
    for i, item in enumerate(_sequence(value, field, "a sequence of pick dicts")):
        f = f"{field}[{i}]"
        p = _check_keys(item, f, ("state", "reason"), ("evaluation_index", "candidate_index"))
        out.append(
            record(
                state=to_float_list(p["state"], f"{f}.state"),
                reason=to_enum(p["reason"], f"{f}.reason", REASONS),
                evaluation_index=to_optional_u32(p.get("evaluation_index"), f"{f}.evaluation-index"),
                candidate_index=to_optional_u32(p.get("candidate_index"), f"{f}.candidate-index"),
            )
        )
    return out


def pick_to_dict(pick: Record) -> dict[str, Any]:
    """A WIT ``pick`` as ``{"state", "reason", "evaluation_index", "candidate_index"}``."""
    return {
        "state": list(getattr(pick, "state")),
        "reason": getattr(pick, "reason"),
        "evaluation_index": getattr(pick, "evaluation-index"),
        "candidate_index": getattr(pick, "candidate-index"),
    }


def to_array(values: list[float]) -> npt.NDArray[np.float64]:
    """A float64 numpy array from a list of floats."""
    return np.asarray(values, dtype=np.float64)


def to_probs(value: object, field: str) -> list[float]:
    """Row-major probabilities: a flat sequence, or a 2-D array / sequence of rows, flattened."""
    if isinstance(value, np.ndarray):
        if value.ndim == 2:
            return cast("list[float]", _numeric_array(value, field).ravel().tolist())
        return to_float_list(value, field)
    items = list(_sequence(value, field, "a sequence of numbers or of rows"))
    if items and all(isinstance(row, (list, tuple, np.ndarray)) for row in items):
        return [x for row in to_states(items, field) for x in row]
    return to_float_list(items, field)
