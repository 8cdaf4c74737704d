"""Exceptions raised by the planner host.

The planner component reports every rejected argument as the WIT variant
``error { invalid-space(problem), invalid-input(problem) }``; wasmtime-py hands that ``Err``
payload back as a plain value, and :class:`PlannerError` is what this package turns it into.
A trap inside the component (or any other wasmtime failure during a call) becomes a
:class:`PlannerTrap`; the instance is then re-created on the next call.
"""

from __future__ import annotations

from typing import Literal

ErrorKind = Literal["invalid-space", "invalid-input"]


class PlannerError(ValueError):
    """An argument the planner rejected.

    Attributes:
        kind: ``"invalid-space"`` (the reset space is malformed) or ``"invalid-input"``
            (any other argument).
        field: the path of the offending field, as the component names it, e.g.
            ``"evaluation[3].state[1]"`` or ``"config.promotion_cap"``.
        reason: why it was rejected, e.g. ``"must be finite, got NaN"``.

    ``str(error)`` is ``"invalid input: evaluation[3].state[1]: must be finite, got NaN"``.
    It subclasses :class:`ValueError`, so ``except ValueError`` catches it too.
    """

    kind: ErrorKind
    field: str
    reason: str

    def __init__(self, kind: ErrorKind, field: str, reason: str) -> None:
        self.kind = kind
        self.field = field
        self.reason = reason
        super().__init__(f"{kind.replace('-', ' ')}: {field}: {reason}")

    def __reduce__(self) -> tuple[type[PlannerError], tuple[str, str, str]]:
        return (type(self), (self.kind, self.field, self.reason))


class PlannerTrap(RuntimeError):
    """The component trapped (or wasmtime failed) while running ``function``.

    A trap is a bug in the component or a limit set on the :class:`~mulligan_planner.Planner`
    (fuel, memory, time) being hit; it is never the answer to a bad argument. The instance that
    trapped is discarded and a fresh one is created on the next call.

    Attributes:
        function: ``"interface.function"`` in WIT names, e.g. ``"sampling.sobol"``.
        detail: wasmtime's full message (with the wasm backtrace).
        cause: its last line, e.g. ``"wasm trap: all fuel consumed by WebAssembly"``.
    """

    function: str
    detail: str
    cause: str

    def __init__(self, function: str, detail: str) -> None:
        self.function = function
        self.detail = detail
        lines = [line.strip() for line in detail.splitlines() if line.strip()]
        self.cause = lines[-1] if lines else "unknown error"
        super().__init__(
            f"the planner component trapped in {function}: {self.cause} "
            "(the instance is re-created on the next call)"
        )

    def __reduce__(self) -> tuple[type[PlannerTrap], tuple[str, str]]:
        return (type(self), (self.function, self.detail))
