"""Claims that two code paths agree state the tolerance a test checks (issue 25 item 7).

A sentence such as "the compiled step gives the reference step's commands bit for bit" is a
claim that two code paths agree. Once said, it must say how closely, and where that is
checked: within the same paragraph (README.md, docs/**/*.md) or the same docstring or
comment block (qpucm/**/*.py) it names a tolerance figure (``1e-8``, or ``exactly (==)``)
and a test file (``tests/test_*.py``) that exists and holds that figure (for ``exactly
(==)``: an ``array_equal`` or an asserted ``==``). The wording then reads, e.g., "(to 1e-8
relative, tests/test_compiled_step.py)".

The phrases below are the ones the real claims use; ordinary English ("equal to the bound",
"exactly one reply") does not match them.
"""

from __future__ import annotations

import ast
import functools
import io
import re
import tokenize
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: Phrases that claim agreement between two code paths (case-insensitive).
CLAIM = re.compile(
    r"bit[ -]for[ -]bit"
    r"|to the (?:last )?bit"
    r"|identical (?:commands|solutions|trajectories|floats)"
    r"|same (?:commands|solutions|floats|numbers|trajector(?:y|ies)|answers|values|record)\b"
    r"|same step (?:as|on)\b"
    r"|\bas exact\b"
    r"|lock[- ]step test"
    r"|reproduces (?:a|the) local"
    r"|reference step's (?:commands|qdot)"
    r"|\bagrees? (?:to|with|bit|exactly)\b"
    r"|\bequals? the reference",
    re.IGNORECASE,
)
#: A tolerance figure: a power of ten such as 1e-9 or 2.5e-13, or exact equality.
FIGURE = re.compile(r"\b\d+(?:\.\d+)?e-\d+\b|exactly \(==\)")
EXACT = "exactly (==)"
#: What a test file holds when it asserts exact equality.
EXACT_IN_TEST = re.compile(r"array_equal\(|assert [^\n]*==")
TEST_FILE = re.compile(r"tests/test_\w+\.py")


def _flat(text: str) -> str:
    """``text`` on one line: whitespace collapsed, comment marks dropped."""
    return " ".join(text.replace("#:", " ").replace("#", " ").split())


@dataclass(frozen=True)
class Unit:
    """One paragraph of a document, or one docstring or comment block of a module."""

    path: str  # relative to the repository root
    line: int  # its first line, 1-based
    text: str

    @property
    def flat(self) -> str:
        """The text on one line (whitespace collapsed, comment marks dropped)."""
        return _flat(self.text)


@dataclass(frozen=True)
class Finding:
    """A claim that fails the rule, and why."""

    unit: Unit
    phrase: str
    problem: str

    def __str__(self) -> str:
        return f"{self.unit.path}:{self.unit.line}: '{self.phrase}': {self.problem}"


# -- units --------------------------------------------------------------------------------
_ITEM = re.compile(r"^\s*(?:[*-]|\d+\.|\|)\s")


def markdown_units(path: str, text: str) -> Iterator[Unit]:
    """Paragraphs (split at blank lines), each list item and table row its own unit."""
    lines: list[str] = []
    start = 1
    for number, line in enumerate([*text.splitlines(), ""], 1):
        if lines and (not line.strip() or _ITEM.match(line)):
            yield Unit(path, start, "\n".join(lines))
            lines = []
        if line.strip():
            if not lines:
                start = number
            lines.append(line)


def _strings(body: list[ast.stmt]) -> Iterator[ast.Expr]:
    """The string statements of a body and of the bodies nested in it (classes, functions,
    branches): docstrings and attribute docstrings."""
    for node in body:
        if isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant):
            if isinstance(node.value.value, str):
                yield node
        for field in ("body", "orelse", "finalbody", "handlers"):
            yield from _strings(getattr(node, field, []))


def python_units(path: str, source: str) -> Iterator[Unit]:
    """Every string statement (docstrings, attribute docstrings) and every block of
    consecutive comment lines of a module."""
    if CLAIM.search(_flat(source)) is None:
        return  # a unit's text is a part of the module's: none of them can claim
    for node in _strings(ast.parse(source).body):
        assert isinstance(node.value, ast.Constant)
        yield Unit(path, node.lineno, str(node.value.value))
    block: list[str] = []
    first = last = 0
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type != tokenize.COMMENT:
            continue
        if block and tok.start[0] != last + 1:
            yield Unit(path, first, "\n".join(block))
            block = []
        if not block:
            first = tok.start[0]
        block.append(tok.string)
        last = tok.start[0]
    if block:
        yield Unit(path, first, "\n".join(block))


def repository_units(root: Path = ROOT) -> Iterator[Unit]:
    """The units of README.md, docs/**/*.md and qpucm/**/*.py."""
    docs = [root / "README.md", *sorted((root / "docs").rglob("*.md"))]
    for doc in docs:
        yield from markdown_units(str(doc.relative_to(root)), doc.read_text("utf-8"))
    for module in sorted((root / "qpucm").rglob("*.py")):
        yield from python_units(str(module.relative_to(root)), module.read_text("utf-8"))


# -- the rule -----------------------------------------------------------------------------
def holds(test_text: str, figure: str) -> bool:
    """Whether a test file's text holds the tolerance ``figure``."""
    if figure == EXACT:
        return EXACT_IN_TEST.search(test_text) is not None
    return figure in test_text


def problem_of(text: str, root: Path = ROOT) -> str:
    """Why a unit that makes a claim breaks the rule, or "" when it keeps it."""
    figures = sorted(set(FIGURE.findall(text)))
    tests = sorted(set(TEST_FILE.findall(text)))
    if not figures:
        return f"states no tolerance figure (a number like 1e-9, or '{EXACT}')"
    if not tests:
        return "names no test file (tests/test_*.py) that checks it"
    missing = [t for t in tests if not (root / t).is_file()]
    if missing:
        return f"names {', '.join(missing)}, which does not exist"
    texts = [(root / t).read_text("utf-8") for t in tests]
    if not any(holds(t, f) for t in texts for f in figures):
        return f"none of {', '.join(tests)} holds any of its figures {', '.join(figures)}"
    return ""


def findings(units: Iterator[Unit] | list[Unit], root: Path = ROOT) -> list[Finding]:
    """The units that make a claim and break the rule."""
    out = []
    for unit in units:
        claim = CLAIM.search(unit.flat)
        if claim is None:
            continue
        problem = problem_of(unit.flat, root)
        if problem:
            out.append(Finding(unit, claim.group(0), problem))
    return out


# -- allow-lists: a phrase of the unit -> the file it was in, and why -------------------
# Matched on the phrase alone, so that a renamed module keeps its entry.

#: Claims in files that other engineers are editing now (issue 25 item 7): each gets the
#: wording given in the report of this change; then its entry goes. EMPTY THIS LIST.
PENDING: dict[str, str] = {}

#: Units that match a phrase but claim no agreement between two code paths.
NOT_CLAIMS: dict[str, str] = {
    "A cache key matches when its six floats equal": (
        "qpucm/kernels/hexapod_state.py: defines when a cache key matches"
    ),
    "Whether the key at ``off`` holds ``q``": (
        "qpucm/kernels/hexapod_state.py: the same definition, for one function"
    ),
}


def _listed(unit: Unit, table: dict[str, str]) -> str | None:
    """The entry of ``table`` whose phrase the unit holds, or None."""
    return next((phrase for phrase in table if phrase in unit.flat), None)


@functools.cache
def _repository_findings() -> tuple[Finding, ...]:
    """The repository's findings, scanned once per session."""
    return tuple(findings(list(repository_units())))


# -- tests --------------------------------------------------------------------------------
def test_every_agreement_claim_states_the_tolerance_a_test_checks():
    bad = [
        str(f)
        for f in _repository_findings()
        if _listed(f.unit, PENDING) is None and _listed(f.unit, NOT_CLAIMS) is None
    ]
    assert not bad, (
        "claims of agreement without a tested tolerance: add '(to 1e-N relative, "
        "tests/test_x.py)' or '(exactly (==), tests/test_x.py)', or soften the claim:\n"
        + "\n".join(bad)
    )


def test_every_allow_list_entry_still_names_a_flagged_unit():
    """An entry whose claim was fixed (or whose text moved) must go, so the lists shrink."""
    flagged = _repository_findings()
    for table in (PENDING, NOT_CLAIMS):
        for phrase, where in table.items():
            assert any(phrase in f.unit.flat for f in flagged), f"stale: {phrase!r} ({where})"


FAKE_TESTS = {"tests/test_fake.py": "RELATIVE = 1e-9\n", "tests/test_exact.py": ""}


def _root(tmp_path: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(text, "utf-8")
    return tmp_path


def _check(tmp_path: Path, text: str, files: dict[str, str] | None = None) -> list[Finding]:
    root = _root(tmp_path, FAKE_TESTS if files is None else files)
    return findings(list(markdown_units("fake.md", text)), root)


def test_a_claim_without_a_tolerance_is_flagged(tmp_path):
    found = _check(tmp_path, "The compiled step gives the same commands, bit for bit.\n")
    assert len(found) == 1
    assert found[0].phrase == "same commands" and "no tolerance figure" in found[0].problem
    assert str(found[0]).startswith("fake.md:1: ")


def test_the_fault_of_the_issue_is_flagged(tmp_path):
    """README's old wording: a test named, but "bit for bit" where it asserts 1e-8."""
    text = (
        "The lock-step test (`tests/test_fake.py`) checks that it gives the\n"
        "reference step's commands, bit for bit on the built-in scenarios.\n"
    )
    (found,) = _check(tmp_path, text)
    assert found.phrase == "lock-step test" and "no tolerance figure" in found.problem


def test_a_claim_with_a_tolerance_its_named_test_holds_passes(tmp_path):
    text = "Both steps agree bit for bit\n(to 1e-9 relative, tests/test_fake.py).\n"
    assert _check(tmp_path, text) == []


def test_a_claim_without_a_test_file_is_flagged(tmp_path):
    (found,) = _check(tmp_path, "A remote run reproduces a local one to 1e-9.")
    assert "names no test file" in found.problem


def test_a_missing_test_file_is_flagged(tmp_path):
    (found,) = _check(tmp_path, "Bit-for-bit (to 1e-9, tests/test_gone.py).")
    assert "tests/test_gone.py, which does not exist" in found.problem


def test_a_test_file_without_the_figure_is_flagged(tmp_path):
    (found,) = _check(tmp_path, "Bit for bit (to 1e-12 relative, tests/test_fake.py).")
    assert "holds any of its figures 1e-12" in found.problem


def test_exactly_needs_an_equality_assertion_in_the_test(tmp_path):
    text = "The link reproduces the local run (exactly (==), tests/test_exact.py)."
    (found,) = _check(tmp_path, text)
    assert "holds any of its figures exactly (==)" in found.problem
    files = {"tests/test_exact.py": "assert np.array_equal(a, b)\n"}
    assert _check(tmp_path, text, files) == []


def test_ordinary_english_is_not_a_claim(tmp_path):
    text = (
        "Every request gets exactly one reply.\n\n"
        "The margin is equal to the bound; both halves must agree.\n\n"
        "The same run as a meshcat animation.\n"
    )
    assert _check(tmp_path, text) == []


def test_each_list_item_is_its_own_unit(tmp_path):
    """A figure in one bullet does not cover a claim in the next."""
    text = "* checked (to 1e-9, tests/test_fake.py)\n* and it is bit for bit\n"
    (found,) = _check(tmp_path, text)
    assert found.unit.line == 2


def test_docstrings_and_comment_blocks_are_units():
    source = (
        '"""Module: the kernels give the same floats."""\n'
        "X = 1\n"
        '"""Attribute: to 1e-9 relative, tests/test_compiled_open.py: bit for bit."""\n'
        "# one comment block,\n"
        "# the same trajectory to the bit\n"
        "\n"
        "# another block\n"
    )
    units = list(python_units("fake.py", source))
    assert [u.line for u in units] == [1, 3, 4, 7]
    assert [f.unit.line for f in findings(units)] == [1, 4]
