"""The Python examples of the docs run as written: `docs/hosting.md` and this package's README."""

from __future__ import annotations

import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"
HOSTING = Path(__file__).resolve().parents[3] / "docs" / "hosting.md"


def python_blocks(readme: Path = README) -> list[str]:
    return re.findall(r"^```python\n(.*?)^```$", readme.read_text(encoding="utf-8"), re.S | re.M)


def test_hosting_page_example_runs(capsys: object) -> None:
    blocks = python_blocks(HOSTING)
    assert len(blocks) == 1, "docs/hosting.md has one Python example"
    exec(compile(blocks[0], str(HOSTING), "exec"), {"__name__": "__readme__"})
    out = capsys.readouterr().out  # type: ignore[attr-defined]
    assert out.count("promoted-failure") == 1 and out.count("coverage-fill") == 4, out


def test_readme_example_runs(capsys: object) -> None:
    blocks = python_blocks()
    assert len(blocks) == 1, "the README has one Python example"
    exec(compile(blocks[0], str(README), "exec"), {"__name__": "__readme__"})
    out = capsys.readouterr().out  # type: ignore[attr-defined]
    assert "invalid input: collected[0][0]: must be finite, got NaN" in out
    assert out.count("promoted-failure") == 2
