"""Loading the component, error mapping, traps and Python-side argument checks."""

from __future__ import annotations

import math
import pickle
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import wasmtime
import wasmtime.component

import mulligan_planner
from mulligan_planner import ENV_VAR, Planner, PlannerError, PlannerTrap, find_component


def test_default_location_is_the_repository(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(ENV_VAR, raising=False)
    path = find_component()
    assert path == Path(__file__).resolve().parents[3] / "target" / "components" / "planner.wasm"


def test_env_var_wins(monkeypatch: pytest.MonkeyPatch, tmp_path: Path, planner: Planner) -> None:
    copy = tmp_path / "copy.wasm"
    copy.write_bytes(planner.path.read_bytes())
    monkeypatch.setenv(ENV_VAR, str(copy))
    assert find_component() == copy
    assert Planner().path == copy
    monkeypatch.setenv(ENV_VAR, str(tmp_path / "missing.wasm"))
    with pytest.raises(FileNotFoundError, match=ENV_VAR):
        Planner()


def test_missing_component_says_how_to_build(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.delenv(ENV_VAR, raising=False)
    # pretend the package lives outside any checkout
    fake = tmp_path / "site-packages" / "mulligan_planner" / "planner.py"
    fake.parent.mkdir(parents=True)
    monkeypatch.setattr(mulligan_planner.planner, "__file__", str(fake))
    with pytest.raises(FileNotFoundError, match="cargo xtask build-components"):
        find_component()


def test_not_a_component(tmp_path: Path) -> None:
    junk = tmp_path / "junk.wasm"
    junk.write_bytes(b"\0asm\x01\0\0\0")  # a core module, not a component
    with pytest.raises(wasmtime.WasmtimeError, match="component"):
        Planner(junk)


def test_error_variant_becomes_planner_error(planner: Planner) -> None:
    space = [{"name": "x", "low": 0.0, "high": 1.0}, {"name": "y", "low": 0.0, "high": 1.0}]
    evaluation = [{"state": [0.5, 0.5], "success": False, "failed_stage": 0}] * 3
    evaluation.append({"state": [0.5, math.nan], "success": False, "failed_stage": 0})
    config = {"budget": 4, "promotion_cap": 2, "candidates": 64, "seed": 1}
    with pytest.raises(PlannerError) as raised:
        planner.select_initial_states(space, [], evaluation, [], config)
    error = raised.value
    assert (error.kind, error.field) == ("invalid-input", "evaluation[3].state[1]")
    assert str(error) == f"invalid input: evaluation[3].state[1]: {error.reason}"
    assert error.reason == "must be finite, got NaN"
    assert isinstance(error, ValueError)
    again = pickle.loads(pickle.dumps(error))
    assert (again.kind, again.field, again.reason, str(again)) == (error.kind, error.field, error.reason, str(error))


def test_instance_keeps_working_after_an_error(planner: Planner) -> None:
    space = [{"name": "x", "low": 0.0, "high": 1.0}]
    before = planner.sobol(space, 3, 0, 8)
    with pytest.raises(PlannerError) as raised:
        planner.select_initial_states(space, [[math.nan]], [], [], {"budget": 2, "promotion_cap": 0, "candidates": 8, "seed": 3})
    assert raised.value.field == "collected[0][0]"
    with pytest.raises(PlannerError) as raised:
        planner.sobol([{"name": "x", "low": 1.0, "high": 0.0}], 3, 0, 8)
    assert raised.value.kind == "invalid-space"
    assert np.array_equal(planner.sobol(space, 3, 0, 8), before)
    assert planner.wilson(8, 10, 1.0) == planner.wilson(8, 10, 1.0)


def test_trap_then_reinstantiate(planner: Planner) -> None:
    limited = Planner(planner.path, fuel=2_000_000)
    space = [{"name": "x", "low": 0.0, "high": 1.0}, {"name": "y", "low": 0.0, "high": 1.0}]
    small = limited.sobol(space, 1, 0, 10)
    with pytest.raises(PlannerTrap) as raised:
        limited.sobol(space, 1, 0, 1_000_000)
    trap = raised.value
    assert trap.function == "sampling.sobol"
    assert "fuel" in trap.cause
    assert "trapped in sampling.sobol" in str(trap)
    # the trapped instance is gone; the next call gets a fresh one
    assert np.array_equal(limited.sobol(space, 1, 0, 10), small)
    assert limited.wilson(8, 10, 1.0) == planner.wilson(8, 10, 1.0)


def test_memory_limit_traps(planner: Planner) -> None:
    limited = Planner(planner.path, memory_limit=4 << 20)
    space = [{"name": "x", "low": 0.0, "high": 1.0}, {"name": "y", "low": 0.0, "high": 1.0}]
    with pytest.raises(PlannerTrap):
        limited.sobol(space, 1, 0, 2_000_000)  # 32 MB of points, within the cap of 2^22 values
    assert limited.sobol(space, 1, 0, 4).shape == (4, 2)


def test_timeout_traps(planner: Planner) -> None:
    """A call with fuel to spare is stopped by the clock, and the planner carries on."""
    limited = Planner(planner.path, fuel=None, timeout=0.01)
    space = [{"name": "x", "low": 0.0, "high": 1.0}, {"name": "y", "low": 0.0, "high": 1.0}]
    with pytest.raises(PlannerTrap) as raised:
        limited.sobol(space, 1, 0, 2_000_000)  # seconds of work; the limit is one tick
    assert raised.value.cause == "took longer than its limit of 0.01 s per call"
    assert limited.sobol(space, 1, 0, 4).shape == (4, 2)


def test_limits_are_checked() -> None:
    with pytest.raises(TypeError, match="fuel"):
        Planner(fuel=0)
    with pytest.raises(TypeError, match="memory_limit"):
        Planner(memory_limit=1.5)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="timeout"):
        Planner(timeout=float("nan"))


def test_integers_out_of_range_are_not_truncated(planner: Planner) -> None:
    space = [{"name": "x", "low": 0.0, "high": 1.0}]
    # ctypes would silently store 2**32 + 5 as 5; the host refuses instead
    with pytest.raises(PlannerError) as raised:
        planner.sobol(space, 2**32 + 5, 0, 4)
    assert (raised.value.kind, raised.value.field) == ("invalid-input", "seed")
    with pytest.raises(PlannerError) as raised:
        planner.sobol(space, 1, -1, 4)
    assert raised.value.field == "skip"
    with pytest.raises(PlannerError) as raised:
        planner.mcnemar_exact(2**64, 1)
    assert raised.value.field == "a_only"
    assert planner.derive_seed(2**64 - 1, "uniform", 0) >= 0


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda p, s, c: p.sobol(s, 1.0, 0, 4), "seed: expected an int, got float"),
        (lambda p, s, c: p.sobol(s, True, 0, 4), "seed: expected an int, got bool"),
        (lambda p, s, c: p.sobol("x", 1, 0, 4), "dimensions: expected a sequence"),
        (lambda p, s, c: p.sobol([{"name": "x", "low": 0, "hi": 1}], 1, 0, 4), "missing key(s) 'high'"),
        (lambda p, s, c: p.sobol([{"name": "x", "low": 0, "high": 1, "preiodic": True}], 1, 0, 4), "unknown key(s) 'preiodic'"),
        (lambda p, s, c: p.sobol([{"name": 3, "low": 0, "high": 1}], 1, 0, 4), "dimensions[0].name: expected a str"),
        (lambda p, s, c: p.sobol([{"name": "x", "low": "0", "high": 1}], 1, 0, 4), "dimensions[0].low: expected a number"),
        (lambda p, s, c: p.sobol([{"name": "x", "low": 0, "high": 1, "periodic": 1}], 1, 0, 4), "periodic: expected a bool"),
        (lambda p, s, c: p.select_initial_states(s, [[0.0, "a", 0.0]], [], [], c), "collected[0][1]: expected a number, got str"),
        (lambda p, s, c: p.select_initial_states(s, np.zeros(3), [], [], c), "collected: expected a 2-D array"),
        (lambda p, s, c: p.select_initial_states(s, [], [{"state": [0, 0, 0]}], [], c), "evaluation[0]: missing key(s) 'success'"),
        (lambda p, s, c: p.select_initial_states(s, [], [{"state": [0, 0, 0], "success": 0}], [], c), "evaluation[0].success: expected a bool"),
        (lambda p, s, c: p.select_initial_states(s, [], [], [], {"budget": 3}), "config: missing key(s) 'promotion_cap'"),
        (lambda p, s, c: p.select_initial_states(s, [], [], [], dict(c, bias=1.0)), "config: unknown key(s) 'bias'"),
        (lambda p, s, c: p.select_initial_states(s, [], [], [], dict(c, budget=8.0)), "config.budget: expected an int"),
        (lambda p, s, c: p.lambda_returns(np.array(["a"]), [1.0], [1.0], 0.5), "rewards: expected an array of numbers"),
        (lambda p, s, c: p.lambda_returns([[1.0]], [1.0], [1.0], 0.5), "rewards[0]: expected a number, got list"),
        (lambda p, s, c: p.chunk_rewards([1.0], 0.9, 1, "yes"), "terminated: expected a bool"),
        (lambda p, s, c: p.replace_with_counterfactual([{"state": [0.0]}], 0), "plan[0]: missing key(s) 'reason'"),
    ],
)
def test_type_errors_name_the_field(
    planner: Planner, space: list[dict[str, Any]], config: dict[str, Any], call: Any, message: str
) -> None:
    with pytest.raises(TypeError) as raised:
        call(planner, space, config)
    assert message in str(raised.value)
    # and nothing reached the component: it still answers
    assert planner.best_of_n([0.0, 1.0]) == 1


def test_results_are_plain_values(planner: Planner, space: list[dict[str, Any]], config: dict[str, Any]) -> None:
    plan = planner.select_initial_states(space, [], [], [], config)
    for pick in plan:
        assert type(pick) is dict and type(pick["state"]) is list and type(pick["reason"]) is str
        assert pick["candidate_index"] is None or type(pick["candidate_index"]) is int
    assert type(planner.derive_seed(1, "evaluation", 2)) is int
    assert type(planner.sign_test(3, 10)) is float
    assert type(planner.best_of_n([1.0])) is int
    assert type(planner.wilson(1, 2, 1.0).low) is float


def test_component_imports_nothing(planner: Planner) -> None:
    # why an empty wasmtime.component.Linker is enough
    engine = wasmtime.Engine()
    component = wasmtime.component.Component.from_file(engine, planner.path)
    assert component.type.imports(engine) == {}
    assert sorted(component.type.exports(engine)) == sorted(
        f"mulligan:planner/{name}@0.1.0" for name in ("types", "sampling", "selection", "statistics", "targets")
    )


def test_shared_between_threads(planner: Planner) -> None:
    from concurrent.futures import ThreadPoolExecutor

    space = [{"name": "x", "low": 0.0, "high": 1.0}, {"name": "y", "low": -1.0, "high": 1.0}]
    expected = [planner.sobol(space, seed, 0, 64).tolist() for seed in range(16)]
    with ThreadPoolExecutor(max_workers=4) as pool:
        got = list(pool.map(lambda seed: planner.sobol(space, seed, 0, 64).tolist(), range(16)))
    assert got == expected


def test_default_limits_are_the_rust_hosts(planner: Planner) -> None:
    """A planner made with no arguments is limited as the Rust host is (fuel and memory), so a
    runaway request stops in both; ``None`` lifts a limit."""
    import re
    from pathlib import Path

    from mulligan_planner import planner as p

    runtime = (Path(__file__).resolve().parents[2] / "host" / "src" / "runtime.rs").read_text()
    found = re.search(
        r"fuel_per_call: ([0-9_]+), memory_bytes: (\d+) << (\d+), wall_time_per_call: Duration::from_secs\((\d+)\)",
        runtime,
    )
    assert found, "Limits::default() moved"
    fuel, memory, shift, seconds = found.groups()
    assert p.DEFAULT_FUEL == int(fuel.replace("_", ""))
    assert p.DEFAULT_MEMORY_LIMIT == int(memory) << int(shift)
    assert p.DEFAULT_TIMEOUT == int(seconds)
    tick = re.search(r"pub const TICK: Duration = Duration::from_millis\((\d+)\);", runtime)
    assert tick and p.TICK_SECONDS == int(tick.group(1)) / 1000
    default = Planner(planner.path)
    limits = (default._fuel, default._memory_limit, default._timeout)
    assert limits == (p.DEFAULT_FUEL, p.DEFAULT_MEMORY_LIMIT, p.DEFAULT_TIMEOUT)
    unlimited = Planner(planner.path, fuel=None, memory_limit=None, timeout=None)
    assert (unlimited._fuel, unlimited._memory_limit, unlimited._timeout) == (None, None, None)
    assert unlimited.wilson(3, 4, 1.0) == default.wilson(3, 4, 1.0)
