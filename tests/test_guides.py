"""The guides of ``docs/guides``: every ```python block of a guide runs, in order, in one
namespace per guide (a guide is a program told in prose; a block that stops working fails
here, naming the guide and the block's first line)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

GUIDES = Path(__file__).resolve().parents[1] / "docs" / "guides"
#: a fenced block opened by ```python (alone on its line) up to the next ``` line
PYTHON_BLOCK = re.compile(r"^```python[ \t]*\n(.*?)^```[ \t]*$", re.MULTILINE | re.DOTALL)


def python_blocks(text: str) -> list[tuple[int, str]]:
    """(line number of the opening fence, code) of every ```python block, in order."""
    return [(text.count("\n", 0, m.start()) + 1, m.group(1)) for m in PYTHON_BLOCK.finditer(text)]


def test_the_extractor_finds_the_python_blocks_only() -> None:
    text = "# t\n```python\na = 1\n```\n```yaml\nb: 2\n```\ntext\n```python\nc = a + 1\n```\n"
    assert python_blocks(text) == [(2, "a = 1\n"), (9, "c = a + 1\n")]


def test_there_are_guides_with_code() -> None:
    assert any(python_blocks(p.read_text("utf-8")) for p in GUIDES.glob("*.md"))


def run_guide(guide: Path) -> dict[str, object]:
    """Exec every ```python block of ``guide`` in order in one namespace; returns it."""
    namespace: dict[str, object] = {"__name__": f"guide_{guide.stem}"}
    for line, code in python_blocks(guide.read_text("utf-8")):
        where = f"{guide.name}:{line}"
        try:
            exec(compile(code, where, "exec"), namespace)
        except Exception as exc:
            raise AssertionError(f"{where}: the block failed: {exc!r}") from exc
    return namespace


def test_a_failing_block_fails_naming_the_guide_and_line(tmp_path: Path) -> None:
    guide = tmp_path / "g.md"
    guide.write_text("# g\n```python\nx = 1\n```\n\n```python\nassert x == 2\n```\n", "utf-8")
    with pytest.raises(AssertionError, match=r"^g\.md:6: the block failed"):
        run_guide(guide)


@pytest.mark.parametrize("guide", sorted(GUIDES.glob("*.md")), ids=lambda p: p.name)
def test_guide_code_runs(guide: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)  # a guide that writes files writes them here
    run_guide(guide)
