"""The README's Python example runs as written."""

from __future__ import annotations

import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def python_blocks() -> list[str]:
    return re.findall(r"^```python\n(.*?)^```$", README.read_text(encoding="utf-8"), re.S | re.M)


def test_readme_example_runs(capsys: object) -> None:
    blocks = python_blocks()
    assert len(blocks) == 1, "the README has one Python example"
    exec(compile(blocks[0], str(README), "exec"), {"__name__": "__readme__"})
    out = capsys.readouterr().out  # type: ignore[attr-defined]
    assert "invalid input: collected[0][0]: must be finite, got NaN" in out
    assert out.count("promoted-failure") == 2
