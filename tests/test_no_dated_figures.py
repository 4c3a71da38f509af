"""Issue 25 item 7: dated measurements and microsecond figures live in ``CHANGELOG.md`` and
``benchmarks/``, not in the package's docstrings and comments, where they go stale without
a test to tell. Read from the source (docstrings with :mod:`ast`, comments with
:mod:`tokenize`); strings the code prints (a bench's targets) are not docstrings."""

from __future__ import annotations

import ast
import io
import re
import tokenize
from pathlib import Path

import qpucm

PACKAGE_DIR = Path(qpucm.__file__).resolve().parent
#: A time figure below the millisecond (``12 us``, ``~1.5 µs``, ``20 ns``, ``40-44 us``), or
#: a date (``2026-12-22``).
FIGURE = re.compile(
    r"\d(?:[\d.,]*\d)?(?:\s?-\s?\d[\d.,]*)?\s?(?:us|µs|ns)\b"  # 12 us, 40-44 us
    r"|\b20\d\d-(?:0[1-9]|1[0-2])-[0-3]\d\b"  # a date
)


def _docstrings(tree: ast.AST) -> list[tuple[int, str]]:
    kinds = (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)
    out = []
    for node in ast.walk(tree):
        if isinstance(node, kinds) and node.body and isinstance(node.body[0], ast.Expr):
            value = node.body[0].value
            if isinstance(value, ast.Constant) and isinstance(value.value, str):
                out.append((value.lineno, value.value))
    return out


def _comments(source: str) -> list[tuple[int, str]]:
    tokens = tokenize.generate_tokens(io.StringIO(source).readline)
    return [(t.start[0], t.string) for t in tokens if t.type == tokenize.COMMENT]


def figures_in(source: str) -> list[tuple[int, str]]:
    """``(line, figure)`` of each dated or sub-millisecond figure in ``source``'s docstrings
    and comments."""
    texts = _docstrings(ast.parse(source)) + _comments(source)
    return [(line, m.group(0)) for line, text in texts for m in FIGURE.finditer(text)]


def test_the_reader_finds_figures_in_docstrings_and_comments_only():
    source = (
        '"""Module: 12 us a step (2026-12-22)."""\n'
        "def f():\n"
        '    """Costs ~1.5 µs."""\n'
        '    print(f"target p99 <= 100 us")  # 40-44 us here\n'
        "    return 3  # 20 ns, and 5 ms is not flagged, nor 2001-13-45\n"
    )
    assert [f for _, f in figures_in(source)] == [
        "12 us",
        "2026-12-22",
        "1.5 µs",
        "40-44 us",
        "20 ns",
    ]


def test_no_docstring_or_comment_of_the_package_quotes_a_dated_or_microsecond_figure():
    found = [
        f"{path.relative_to(PACKAGE_DIR.parent)}:{line}: {figure}"
        for path in sorted(PACKAGE_DIR.rglob("*.py"))
        for line, figure in figures_in(path.read_text("utf-8"))
    ]
    assert not found, "figures to move to CHANGELOG.md or benchmarks/:\n" + "\n".join(found)
