"""The :class:`Planner`: the ``mulligan:planner@0.1.0`` component hosted through wasmtime-py.

The component (``target/components/planner.wasm``, built by ``cargo xtask build-components``)
imports nothing, so it is instantiated with an empty ``wasmtime.component.Linker``. One
``Planner`` compiles the component once and keeps one instance in its own ``Store``; every
method converts its Python arguments (:mod:`mulligan_planner._convert`), calls the exported
function, and turns the ``result<_, error>`` into a plain value or a :class:`PlannerError`.

Conventions of every method:

* Inputs: lists, tuples or numpy arrays for ``list<f64>`` and states (a 2-D array is one state
  per row); dicts for spaces, outcomes, configs and picks; ``int`` / numpy integers for
  ``u32``/``u64``; any real number for ``f64``.
* Outputs: numpy ``float64`` arrays for sampled points and per-step/per-bin vectors;
  :class:`~mulligan_planner.results.Interval`, :class:`~mulligan_planner.results.Estimate` and
  :class:`~mulligan_planner.results.Chunked` (NamedTuples) for records; ``float`` / ``int`` for
  scalars; plans as lists of dicts that feed straight back into
  :meth:`Planner.replace_with_counterfactual`.
* Errors: a wrong Python type raises ``TypeError``; a value the component rejects raises
  :class:`PlannerError` with the component's ``kind``, ``field`` and ``reason``; a trap raises
  :class:`PlannerTrap` and the instance is re-created on the next call.

A ``Planner`` is safe to share between threads (calls are serialised by a lock).
"""

from __future__ import annotations

import math
import os
import threading
import weakref
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal, Union, cast

import numpy as np
import numpy.typing as npt
import wasmtime
from wasmtime.component import Component, Func, Instance, Linker, Variant

from . import _convert as cv
from .errors import ErrorKind, PlannerError, PlannerTrap
from .results import Chunked, Estimate, Interval

ENV_VAR = "MULLIGAN_PLANNER_WASM"
"""Environment variable naming the planner component to load when no path is given."""

PACKAGE = "mulligan:planner"
VERSION = "0.1.0"

StrPath = Union[str, "os.PathLike[str]"]
FloatArray = npt.NDArray[np.float64]
Space = Union[Mapping[str, Any], Sequence[Mapping[str, Any]]]
Pick = dict[str, Any]

# Every function of the `planner` world, by interface (WIT names), looked up once per instance.
_FUNCTIONS: dict[str, tuple[str, ...]] = {
    "sampling": ("sobol", "derive-seed"),
    "selection": ("select-initial-states", "replace-with-counterfactual"),
    "statistics": (
        "wilson",
        "clopper-pearson",
        "student-t-mean",
        "welch-difference",
        "mcnemar-exact",
        "sign-test",
        "fisher-exact",
        "bootstrap-se",
        "failure-concentration",
    ),
    "targets": (
        "chunk-rewards",
        "lambda-returns",
        "n-step-returns",
        "lambda-schedule",
        "expectile-weights",
        "expectile-loss",
        "bin-centers",
        "categorical-projection",
        "categorical-expectation",
        "best-of-n",
    ),
}


def find_component() -> Path:
    """The planner component to load by default.

    ``$MULLIGAN_PLANNER_WASM`` if set; otherwise ``target/components/planner.wasm`` in the first
    directory above this package that has one (the repository root for an editable install).

    Raises:
        FileNotFoundError: neither exists; the message says how to build the component.
    """
    env = os.environ.get(ENV_VAR)
    if env:
        path = Path(env)
        if not path.is_file():
            raise FileNotFoundError(f"${ENV_VAR} is {env!r}, which is not a file")
        return path
    here = Path(__file__).resolve().parent
    for parent in here.parents:
        candidate = parent / "target" / "components" / "planner.wasm"
        if candidate.is_file():
            return candidate
    roots = [p for p in here.parents if (p / "Cargo.toml").is_file() and (p / "wit").is_dir()]
    where = roots[0] / "target" / "components" / "planner.wasm" if roots else None
    raise FileNotFoundError(
        "planner.wasm not found"
        + (f" (looked for {where})" if where else "")
        + ": build it with `cargo xtask build-components` in the Mulligan repository, "
        f"or set ${ENV_VAR} / pass Planner(path=...)"
    )


#: Fuel per call by default: the Rust host's (``Limits::default()``), far above any legitimate call.
DEFAULT_FUEL = 200_000_000_000
#: Linear memory by default: the Rust host's, 2 GiB.
DEFAULT_MEMORY_LIMIT = 2 << 30
#: Seconds one call may take by the clock by default: the Rust host's, 30 minutes.
DEFAULT_TIMEOUT = 1800.0
#: How often the engine's epoch advances (the Rust host's ``runtime::TICK``): the resolution of
#: the timeout.
TICK_SECONDS = 0.05


def _run_clock(engine: wasmtime.Engine, stop: threading.Event) -> None:
    """Advance ``engine``'s epoch every :data:`TICK_SECONDS` until ``stop`` is set."""
    while not stop.wait(TICK_SECONDS):
        engine.increment_epoch()


class Planner:
    """The Mulligan planner component, loaded once and called with Python values.

    Args:
        path: the component file; by default :func:`find_component`.
        fuel: each call may execute at most this much wasmtime fuel (roughly one unit per wasm
            instruction); running out raises :class:`PlannerTrap`. The default is the Rust
            host's, :data:`DEFAULT_FUEL`; ``None`` takes the limit away.
        memory_limit: the most bytes of linear memory the instance may use; exceeding it inside a
            call raises :class:`PlannerTrap`. Default :data:`DEFAULT_MEMORY_LIMIT`; ``None``:
            no limit.
        timeout: the most seconds one call may take by the clock (a backstop behind the fuel),
            to :data:`TICK_SECONDS`; exceeding it raises :class:`PlannerTrap`. Default
            :data:`DEFAULT_TIMEOUT`, the Rust host's; ``None``: no limit.
    """

    def __init__(
        self,
        path: StrPath | None = None,
        *,
        fuel: int | None = DEFAULT_FUEL,
        memory_limit: int | None = DEFAULT_MEMORY_LIMIT,
        timeout: float | None = DEFAULT_TIMEOUT,
    ) -> None:
        self._path = Path(path) if path is not None else find_component()
        if fuel is not None and (isinstance(fuel, bool) or not isinstance(fuel, int) or fuel <= 0):
            raise TypeError(f"fuel: expected a positive int or None, got {fuel!r}")
        if memory_limit is not None and (
            isinstance(memory_limit, bool) or not isinstance(memory_limit, int) or memory_limit <= 0
        ):
            raise TypeError(f"memory_limit: expected a positive int or None, got {memory_limit!r}")
        if timeout is not None and (
            isinstance(timeout, bool)
            or not isinstance(timeout, (int, float))
            or not math.isfinite(timeout)
            or timeout <= 0
        ):
            raise TypeError(f"timeout: expected a positive number of seconds or None, got {timeout!r}")
        self._fuel = fuel
        self._memory_limit = memory_limit
        self._timeout = timeout
        config = wasmtime.Config()
        if fuel is not None:
            config.consume_fuel = True
        if timeout is not None:
            config.epoch_interruption = True
        self._engine = wasmtime.Engine(config)
        if timeout is not None:
            # The clock holds the engine, not the planner: it stops when the planner is collected.
            stop = threading.Event()
            threading.Thread(
                target=_run_clock, args=(self._engine, stop), name="mulligan planner clock", daemon=True
            ).start()
            weakref.finalize(self, stop.set)
        self._component = Component.from_file(self._engine, self._path)
        self._linker = Linker(self._engine)
        self._lock = threading.RLock()
        self._store: wasmtime.Store | None = None
        self._funcs: dict[str, Func] = {}
        self._instantiate()

    def __repr__(self) -> str:
        return f"Planner({str(self._path)!r})"

    @property
    def path(self) -> Path:
        """The component file this planner loaded."""
        return self._path

    # -- instance management ------------------------------------------------------------------

    def _instantiate(self) -> None:
        store = wasmtime.Store(self._engine)
        if self._memory_limit is not None:
            store.set_limits(memory_size=self._memory_limit)
        self._set_deadline(store)
        instance: Instance = self._linker.instantiate(store, self._component)
        funcs: dict[str, Func] = {}
        for interface, names in _FUNCTIONS.items():
            export = f"{PACKAGE}/{interface}@{VERSION}"
            index = instance.get_export_index(store, export)
            if index is None:
                raise RuntimeError(f"{self._path} does not export {export}: is it the planner component?")
            for name in names:
                func_index = instance.get_export_index(store, name, index)
                func = instance.get_func(store, func_index) if func_index is not None else None
                if func is None:
                    raise RuntimeError(
                        f"{self._path} does not export {interface}.{name}: rebuild it with "
                        "`cargo xtask build-components`"
                    )
                funcs[f"{interface}.{name}"] = func
        self._store = store
        self._funcs = funcs

    def _set_deadline(self, store: wasmtime.Store) -> None:
        """Give ``store`` the whole timeout, in ticks of the engine's epoch (at least one)."""
        if self._timeout is not None:
            store.set_epoch_deadline(max(1, math.floor(self._timeout / TICK_SECONDS)))

    def _call(self, function: str, *args: Any) -> Any:
        """Call ``interface.function``; unwrap its ``result`` or raise."""
        with self._lock:
            if self._store is None:
                self._instantiate()
            store = self._store
            assert store is not None
            func = self._funcs.get(function)
            if func is None:
                raise RuntimeError(f"{self._path} does not export {function}")
            try:
                if self._fuel is not None:
                    store.set_fuel(self._fuel)
                self._set_deadline(store)
                result = func(store, *args)
            except (wasmtime.Trap, wasmtime.WasmtimeError) as trap:
                # A trapped instance refuses every later call ("cannot enter component
                # instance"): drop it and start afresh next time.
                self._store = None
                self._funcs = {}
                detail = str(trap)
                # wasmtime-py raises the component's traps as WasmtimeError: known by the message.
                if detail.rstrip().endswith("wasm trap: interrupt"):
                    detail += f"\ntook longer than its limit of {self._timeout} s per call"
                raise PlannerTrap(function, detail) from trap
        if isinstance(result, Variant):
            problem = result.payload
            kind = cast(ErrorKind, result.tag)
            raise PlannerError(kind, getattr(problem, "field"), getattr(problem, "reason"))
        return result

    # -- sampling -----------------------------------------------------------------------------

    def sobol(self, space: Space, seed: int, skip: int, count: int) -> FloatArray:
        """Points ``skip .. skip + count`` of the Owen-scrambled Sobol sequence for ``seed``,
        in physical units: a ``count × d`` float64 array."""
        wspace, d = cv.to_space(space)
        points = self._call(
            "sampling.sobol",
            wspace,
            cv.to_uint(seed, "seed", 32),
            cv.to_uint(skip, "skip", 32),
            cv.to_uint(count, "count", 32),
        )
        return np.asarray(points, dtype=np.float64).reshape(len(points), d)

    def derive_seed(self, campaign_seed: int, purpose: str, round: int) -> int:
        """The Sobol seed for ``purpose`` (``"base-demos"``, ``"evaluation"``, ``"candidates"``
        or ``"uniform"``; ``snake_case`` accepted) in ``round`` of a campaign."""
        return int(
            self._call(
                "sampling.derive-seed",
                cv.to_uint(campaign_seed, "campaign_seed", 64),
                cv.to_enum(purpose, "purpose", cv.PURPOSES),
                cv.to_uint(round, "round", 32),
            )
        )

    # -- selection ----------------------------------------------------------------------------

    def select_initial_states(
        self,
        space: Space,
        collected: Any,
        evaluation: Sequence[Mapping[str, Any]],
        history: Sequence[Mapping[str, Any]],
        config: Mapping[str, Any],
    ) -> list[Pick]:
        """Alg. 2: the next round's ``config["budget"]`` initial states.

        Args:
            space: the reset space.
            collected: the states demonstrations already start from (2-D array or list of states).
            evaluation: the last evaluation block, dicts ``{"state", "success", "failed_stage"}``.
            history: earlier outcomes (used by ``hardness_bias > 0``), same dicts.
            config: ``{"budget", "promotion_cap", "candidates", "seed"}`` and optionally
                ``"hardness_bias"`` (0.0) and ``"hardness_bandwidth"`` (0.2).

        Returns:
            One dict per pick: ``{"state": [...], "reason": "promoted-failure" | "coverage-fill"
            | "counterfactual", "evaluation_index": int | None, "candidate_index": int | None}``.
        """
        wspace, _ = cv.to_space(space)
        picks = self._call(
            "selection.select-initial-states",
            wspace,
            cv.to_states(collected, "collected"),
            cv.to_outcomes(evaluation, "evaluation"),
            cv.to_outcomes(history, "history"),
            cv.to_config(config),
        )
        return [cv.pick_to_dict(p) for p in picks]

    def replace_with_counterfactual(self, plan: Sequence[Mapping[str, Any]], at: int) -> list[Pick]:
        """Insert a counterfactual demonstration right after pick ``at`` and drop the last
        coverage-fill pick after it, so the plan keeps its length."""
        picks = self._call(
            "selection.replace-with-counterfactual",
            cv.to_plan(plan, "plan"),
            cv.to_uint(at, "at", 32),
        )
        return [cv.pick_to_dict(p) for p in picks]

    # -- statistics ---------------------------------------------------------------------------

    def wilson(self, successes: int, trials: int, z: float) -> Interval:
        """Wilson score interval for ``successes`` of ``trials`` at normal quantile ``z > 0``."""
        r = self._call(
            "statistics.wilson",
            cv.to_uint(successes, "successes", 64),
            cv.to_uint(trials, "trials", 64),
            cv.to_float(z, "z"),
        )
        return Interval(r.low, r.high)

    def clopper_pearson(self, successes: int, trials: int, confidence: float) -> Interval:
        """Exact (Clopper–Pearson) binomial interval at ``confidence`` in (0, 1)."""
        r = self._call(
            "statistics.clopper-pearson",
            cv.to_uint(successes, "successes", 64),
            cv.to_uint(trials, "trials", 64),
            cv.to_float(confidence, "confidence"),
        )
        return Interval(r.low, r.high)

    def student_t_mean(self, samples: Any, confidence: float) -> Estimate:
        """Mean of ``samples`` (n ≥ 2) with its Student-t interval."""
        r = self._call(
            "statistics.student-t-mean",
            cv.to_float_list(samples, "samples"),
            cv.to_float(confidence, "confidence"),
        )
        return Estimate(r.value, r.low, r.high)

    def welch_difference(self, a: Any, b: Any, confidence: float) -> Estimate:
        """``mean(a) − mean(b)`` with its Welch interval (each n ≥ 2)."""
        r = self._call(
            "statistics.welch-difference",
            cv.to_float_list(a, "a"),
            cv.to_float_list(b, "b"),
            cv.to_float(confidence, "confidence"),
        )
        return Estimate(r.value, r.low, r.high)

    def mcnemar_exact(self, a_only: int, b_only: int) -> float:
        """Exact McNemar test on the discordant counts: the two-sided p-value."""
        return float(
            self._call(
                "statistics.mcnemar-exact",
                cv.to_uint(a_only, "a_only", 64),
                cv.to_uint(b_only, "b_only", 64),
            )
        )

    def sign_test(self, successes: int, trials: int) -> float:
        """Exact two-sided sign test (binomial at 1/2): the p-value."""
        return float(
            self._call(
                "statistics.sign-test",
                cv.to_uint(successes, "successes", 64),
                cv.to_uint(trials, "trials", 64),
            )
        )

    def fisher_exact(self, a: int, b: int, c: int, d: int) -> float:
        """Fisher's exact test on ``[[a, b], [c, d]]``: the two-sided p-value."""
        return float(
            self._call(
                "statistics.fisher-exact",
                cv.to_uint(a, "a", 64),
                cv.to_uint(b, "b", 64),
                cv.to_uint(c, "c", 64),
                cv.to_uint(d, "d", 64),
            )
        )

    def bootstrap_se(self, samples: Any, resamples: int, seed: int) -> float:
        """Bootstrap standard error of the mean of ``samples``, seeded."""
        return float(
            self._call(
                "statistics.bootstrap-se",
                cv.to_float_list(samples, "samples"),
                cv.to_uint(resamples, "resamples", 32),
                cv.to_uint(seed, "seed", 64),
            )
        )

    def failure_concentration(self, hardness: Any, failures: Any, share: float) -> float:
        """The share of all failures in the hardest ``share`` of states (ranked by ``hardness``)."""
        return float(
            self._call(
                "statistics.failure-concentration",
                cv.to_float_list(hardness, "hardness"),
                cv.to_float_list(failures, "failures"),
                cv.to_float(share, "share"),
            )
        )

    # -- targets ------------------------------------------------------------------------------

    def chunk_rewards(self, rewards: Any, gamma: float, h: int, terminated: bool) -> Chunked:
        """Eq. 2: per-chunk discounted reward sums of chunks of ``h`` steps and the chunk
        discounts γ^len (0 for the last chunk of a terminated episode)."""
        r = self._call(
            "targets.chunk-rewards",
            cv.to_float_list(rewards, "rewards"),
            cv.to_float(gamma, "gamma"),
            cv.to_uint(h, "h", 32),
            cv.to_bool(terminated, "terminated"),
        )
        return Chunked(cv.to_array(r.sums), cv.to_array(r.discounts))

    def lambda_returns(self, rewards: Any, discounts: Any, values: Any, lambda_: float) -> FloatArray:
        """Per step ``G_t = r_t + d_t((1 − λ) v_t + λ G_{t+1})`` (as ``rlax.lambda_returns``)."""
        return cv.to_array(
            self._call(
                "targets.lambda-returns",
                cv.to_float_list(rewards, "rewards"),
                cv.to_float_list(discounts, "discounts"),
                cv.to_float_list(values, "values"),
                cv.to_float(lambda_, "lambda"),
            )
        )

    def n_step_returns(self, rewards: Any, discounts: Any, values: Any, n: int) -> FloatArray:
        """n-step bootstrapped returns (as ``rlax.n_step_bootstrapped_returns``)."""
        return cv.to_array(
            self._call(
                "targets.n-step-returns",
                cv.to_float_list(rewards, "rewards"),
                cv.to_float_list(discounts, "discounts"),
                cv.to_float_list(values, "values"),
                cv.to_uint(n, "n", 32),
            )
        )

    def lambda_schedule(
        self, step: int, shape: Literal["linear", "cosine"], start: float, anneal_steps: int
    ) -> float:
        """λ at training ``step``, annealed from ``start`` to 0 over ``anneal_steps`` steps
        along ``shape`` (``"linear"`` or ``"cosine"``)."""
        kind = cv.to_enum(shape, "schedule", cv.SHAPES)
        params = cv.record(
            start=cv.to_float(start, "schedule.start"),
            anneal_steps=cv.to_uint(anneal_steps, "schedule.anneal_steps", 64),
        )
        return float(
            self._call("targets.lambda-schedule", cv.to_uint(step, "step", 64), Variant(kind, params))
        )

    def expectile_weights(self, diffs: Any, tau: float) -> FloatArray:
        """IQL expectile weights ``|τ − 1[u < 0]|``."""
        return cv.to_array(
            self._call(
                "targets.expectile-weights", cv.to_float_list(diffs, "diffs"), cv.to_float(tau, "tau")
            )
        )

    def expectile_loss(self, diffs: Any, tau: float) -> float:
        """Mean expectile loss ``|τ − 1[u < 0]| u²``."""
        return float(
            self._call(
                "targets.expectile-loss", cv.to_float_list(diffs, "diffs"), cv.to_float(tau, "tau")
            )
        )

    def bin_centers(self, v_min: float, v_max: float, bins: int) -> FloatArray:
        """The centres of ``bins`` equal bins over ``[v_min, v_max]``."""
        return cv.to_array(
            self._call(
                "targets.bin-centers",
                cv.to_float(v_min, "v_min"),
                cv.to_float(v_max, "v_max"),
                cv.to_uint(bins, "bins", 32),
            )
        )

    def categorical_projection(
        self, targets: Any, v_min: float, v_max: float, bins: int, sigma: float
    ) -> FloatArray:
        """HL-Gauss (``sigma > 0``) or two-hot (``sigma == 0``) projection of each target onto
        the bins: a ``len(targets) × bins`` array whose rows sum to 1."""
        wtargets = cv.to_float_list(targets, "targets")
        wbins = cv.to_uint(bins, "bins", 32)
        flat = self._call(
            "targets.categorical-projection",
            wtargets,
            cv.to_float(v_min, "v_min"),
            cv.to_float(v_max, "v_max"),
            wbins,
            cv.to_float(sigma, "sigma"),
        )
        return cv.to_array(flat).reshape(len(wtargets), wbins)

    def categorical_expectation(self, probs: Any, v_min: float, v_max: float, bins: int) -> FloatArray:
        """The expectation of each row of ``probs`` (a ``rows × bins`` array, or the same
        flattened row-major) over the bin centres."""
        return cv.to_array(
            self._call(
                "targets.categorical-expectation",
                cv.to_probs(probs, "probs"),
                cv.to_float(v_min, "v_min"),
                cv.to_float(v_max, "v_max"),
                cv.to_uint(bins, "bins", 32),
            )
        )

    def best_of_n(self, q: Any) -> int:
        """Best-of-N: the index of the largest score, ties to the lowest; NaN is an error."""
        return int(self._call("targets.best-of-n", cv.to_float_list(q, "q")))
