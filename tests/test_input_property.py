"""Bad input as a property: whatever the scenario file or the ``--set`` expressions hold,
``qpucm run ... --check`` either accepts them (exit 0, every number finite) or prints ONE
line of at most 300 characters and exits 2, with no traceback.

The examples are arbitrary YAML trees, numbers (huge, tiny, NaN, inf, 400-digit integers),
number-like strings (``-e5``, ``1e-``, ``0x10``, ``.inf``), deep nesting and alias bombs,
placed at any field of a built-in scenario, in a file or through ``--set``. Only the loader
path runs (``--check`` builds the robot, the start pose and the controller, never a run).

A second property (issue 24) gives bad *files*: a FIFO, a zero or urandom device (made with
``mknod`` in a temporary folder, as root only), a symbolic link to one of them or to itself,
a folder, a sparse file of a huge declared size, a document with a key given twice, or huge
declared sizes in the text (steps of a run, runs of a sweep), as the scenario, as its CSV
path or as a sweep spec (``sweep --list``): each is refused in one line, at once.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import signal
import stat
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml
from hypothesis import event, given, settings
from hypothesis import strategies as st

from qpucm.cli import main
from qpucm.scenarios import load_scenario, load_spec

BASES = ("ucm-word-6.3", "outside-6.1", "rcm-helix-6.2")
MAX_LINE = 300


def _leaves(spec: object, prefix: str = "") -> list[str]:
    """Dotted names of every leaf (and section) of a scenario mapping."""
    out: list[str] = []
    if isinstance(spec, dict):
        for key, value in spec.items():
            name = f"{prefix}.{key}" if prefix else str(key)
            out.append(name)
            out.extend(_leaves(value, name))
    return out


FIELDS = sorted({name for base in BASES for name in _leaves(load_spec(base))} | {
    "qp.margin_mm", "qp.eps_twist", "qp.facets", "qp.corrections", "qp.slack_weight",
    "sensing.rate_hz", "sensing.latency_ms", "sensing.noise_position_mm",
    "incision.hole_radius_mm", "tool.points_mm", "tool.samples", "path.points_mm",
    "path.segments", "path.file", "start.tilt_deg", "paper.spring_steepness", "seed",
})  # fmt: skip

NUMBER_LIKE = [
    "-e5", "1e-", "0x10", ".inf", "-.inf", ".nan", ".NaN", "0b_", "0b2", "._", "1_000", "0o17",
    "1:30", "190:20:30", "2001-13-45", "2001-12-14", "+", "-", ".", "e5", "1e999", "-1e999",
    "1e308", "-1e308", "1e-320", "4.9e-324", "0x", "1e+", "0xFFFFFFFFFFFFFFFFFFFF", "~",
    "null", "yes", "off", "1e-4", "5E3", "-0", "0.0", "1,5", "١٢٣", "1e5e5", "--1", "+-1",
]  # fmt: skip


def _number_text(x: float | int) -> str:
    if isinstance(x, float) and math.isnan(x):
        return ".nan"
    if isinstance(x, float) and math.isinf(x):
        return ".inf" if x > 0 else "-.inf"
    return repr(x)


numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-1e-300, max_value=1e-300),
    st.integers(),
    st.integers(min_value=300, max_value=420).map(lambda n: int("9" * n)),
    st.integers(min_value=-(10**400), max_value=10**400),
).map(_number_text)

number_like = st.one_of(
    st.sampled_from(NUMBER_LIKE),
    st.from_regex(r"[-+.0-9eExXobB_:]{1,10}", fullmatch=True),
)

scalars = st.one_of(st.none(), st.booleans(), st.floats(), st.integers(), st.text(max_size=12))
trees = st.recursive(
    scalars,
    lambda kids: (
        st.lists(kids, max_size=4) | st.dictionaries(st.text(max_size=6), kids, max_size=4)
    ),
    max_leaves=16,
)


def _flow(tree: object) -> str:
    return yaml.safe_dump(tree, default_flow_style=True, width=10**6).strip().replace("\n", " ")


def _deep(n: int) -> str:
    return "[" * n + "]" * n


def _bomb(levels: int) -> str:
    items = ['&a0 ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    items += [f"&a{i} [" + ",".join([f"*a{i - 1}"] * 9) + "]" for i in range(1, levels + 1)]
    return "[" + ", ".join(items) + "]"


values = st.one_of(
    numbers,
    number_like,
    st.sampled_from(NUMBER_LIKE),  # twice: each of these broke the loader once
    trees.map(_flow),
    st.integers(0, 120).map(_deep),
    st.integers(1, 12).map(_bomb),
    st.lists(numbers, min_size=0, max_size=5).map(lambda xs: "[" + ", ".join(xs) + "]"),
    st.text(max_size=30),
)
keys = st.one_of(st.sampled_from(FIELDS), st.text(max_size=12))

_TMP = Path(tempfile.mkdtemp(prefix="qpucm-input-property-"))


def _file_with(base: str, field: str, value: str) -> str:
    """The built-in ``base`` as a YAML file whose ``field`` holds the raw text ``value``."""
    spec = load_spec(base)
    node = spec
    *parents, leaf = field.split(".")
    for part in parents:
        child = node.get(part) if isinstance(node, dict) else None
        node = child if isinstance(child, dict) else {}
    node[leaf] = "__VALUE__"
    text = yaml.safe_dump(spec, allow_unicode=True, width=10**6)
    path = _TMP / "case.yaml"
    path.write_text(text.replace("__VALUE__", value.replace("\n", " ")), encoding="utf-8")
    return str(path)


def _whole_document(tree: object) -> str:
    path = _TMP / "tree.yaml"
    path.write_text(yaml.safe_dump(tree, allow_unicode=True), encoding="utf-8")
    return str(path)


cases = st.one_of(
    st.tuples(
        st.sampled_from(BASES), st.lists(st.tuples(keys, values), min_size=1, max_size=3)
    ).map(lambda c: (c[0], [f"--set={k}={v}" for k, v in c[1]])),
    st.tuples(st.sampled_from(BASES), st.sampled_from(FIELDS), values).map(
        lambda c: (_file_with(*c), [])
    ),
    trees.map(lambda t: (_whole_document(t), [])),
)


def _run(argv: list[str]) -> tuple[int, str]:
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse
            code = int(exc.code or 0)
    return code, err.getvalue()


@settings(
    max_examples=int(os.environ.get("QPUCM_INPUT_EXAMPLES", "2000")),  # >= 2000 in CI
    deadline=None,
    derandomize=True,
    database=None,
)
@given(case=cases)
def test_every_input_is_accepted_or_refused_in_one_line(case):
    target, sets = case
    argv = ["run", target, *sets, "--check"]
    code, err = _run(argv)
    event(f"exit {code}")
    if code == 0:
        assert err == "", err
        sc = load_scenario(target, [s.removeprefix("--set=") for s in sets])
        numbers = [sc.dt, sc.max_time, sc.gains.lam, sc.gains.v_tis, sc.gains.beta,
                   sc.tool.length, sc.incision.d_max, *sc.incision.centre]  # fmt: skip
        assert all(math.isfinite(x) for x in numbers), numbers
        assert sc.path is None or np.isfinite(sc.path.length)
        return
    assert code == 2, (code, err)
    assert err.count("\n") == 1 and err.endswith("\n"), err[:500]
    assert len(err.rstrip("\n")) <= MAX_LINE, err[:500]
    assert err.startswith("qpucm: error:") and "Traceback" not in err, err[:500]


# -- files (issue 24): devices, FIFOs, symlinks, folders, huge sizes, duplicate keys ------------

ROOT = hasattr(os, "geteuid") and os.geteuid() == 0
SPECIAL = ("fifo", "folder", "sparse", "link-fifo", "link-loop") + (
    ("zero", "urandom", "link-zero") if ROOT else ()
)
EXPECT = {
    "fifo": "is a FIFO",
    "folder": "is a folder",
    "sparse": "is larger than",
    "link-fifo": "is a FIFO",
    "link-loop": "cannot read",
    "zero": "is a character device",
    "urandom": "is a character device",
    "link-zero": "is a character device",
}
SPEC_TEXT = "name: p\nscenario: outside-6.1\naxes:\n  gains.lambda: [0.5, 1.0]\n"
SCENARIO_TEXT = yaml.safe_dump(load_spec("outside-6.1"), width=10**6)


def _special(folder: Path, kind: str, name: str, size: int) -> Path:
    """Make a file of ``kind`` named ``name`` in ``folder`` (never anything in /dev)."""
    p = folder / name
    if kind == "fifo":
        os.mkfifo(p)
    elif kind == "folder":
        p.mkdir()
    elif kind == "sparse":
        with open(p, "wb") as f:
            f.truncate(size)
    elif kind in ("zero", "urandom"):
        os.mknod(p, stat.S_IFCHR | 0o666, os.makedev(1, 5 if kind == "zero" else 9))
    elif kind == "link-loop":
        p.symlink_to(p)
    else:  # link-fifo, link-zero: a symbolic link to the target kind
        target = _special(folder, kind.removeprefix("link-"), name + ".target", size)
        p.symlink_to(target)
    return p


class _Hang(Exception):
    pass


@contextlib.contextmanager
def _alarm(seconds: int):
    """Raise :class:`_Hang` in the main thread after ``seconds`` (POSIX; no guard elsewhere)."""
    if not hasattr(signal, "SIGALRM"):
        yield
        return

    def hang(signum, frame):
        raise _Hang(f"still running after {seconds} s")

    old = signal.signal(signal.SIGALRM, hang)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def _duplicated(text: str, key: str) -> str:
    """``text`` (block YAML) with the top-level ``key`` given once more at the end."""
    value = yaml.safe_load(text)[key]
    return text + yaml.safe_dump({key: value}, width=10**6)


huge = st.integers(min_value=257 * 1024, max_value=2**42)
file_cases = st.one_of(
    st.tuples(
        st.just("special"), st.sampled_from(SPECIAL), st.sampled_from(("run", "csv", "sweep")), huge
    ),
    st.tuples(
        st.just("duplicate"),
        st.sampled_from(sorted(load_spec("outside-6.1"))),
        st.sampled_from(("run", "sweep")),
        st.just(0),
    ),
    st.tuples(
        st.just("steps"), st.floats(1e-320, 1e-4), st.just("run"), st.floats(1e4 + 1, 86_400)
    ),
    st.tuples(st.just("samples"), st.integers(100_001, 10**30), st.just("sweep"), st.just(0)),
)


@settings(max_examples=40, deadline=None, derandomize=True, database=None)
@given(case=file_cases)
def test_every_bad_file_is_refused_in_one_line_at_once(case):
    what, detail, role, size = case
    folder = Path(tempfile.mkdtemp(dir=_TMP))
    expect = ""
    if what == "special":
        target = _special(folder, detail, "input", size)
        expect = EXPECT[detail]
        if role == "csv":
            text = SCENARIO_TEXT.replace("path: null", "path: {type: csv, file: input}")
            target = folder / "s.yaml"
            target.write_text(text, encoding="utf-8")
            expect = "path.file: " if detail != "sparse" else "is larger than 512 KiB"
    elif what == "duplicate":
        base = SCENARIO_TEXT if role == "run" else SPEC_TEXT
        key = detail if role == "run" else "axes"
        target = folder / "d.yaml"
        target.write_text(_duplicated(base, key), encoding="utf-8")
        expect = f"key '{key}' is given twice (lines "
    elif what == "steps":  # at least 1e8 steps: refused by the step bound before anything
        spec = yaml.safe_load(SCENARIO_TEXT)
        spec.update(Te_s=detail, max_time_s=size)
        target = folder / "s.yaml"
        target.write_text(yaml.safe_dump(spec, width=10**6), encoding="utf-8")
        expect = "max_time_s: "
    else:
        target = folder / "w.yaml"
        spec = SPEC_TEXT.replace("[0.5, 1.0]", "{uniform: [0.1, 1]}")
        target.write_text(spec + f"combine: random\nsamples: {detail}\n", encoding="utf-8")
        expect = "samples: must be <= 100000"
    argv = ["run", str(target), "--check"] if role != "sweep" else ["sweep", str(target), "--list"]
    t0 = time.monotonic()
    with _alarm(30):  # a blocking open of a FIFO would otherwise hang the suite
        code, err = _run(argv)
    event(f"{what} {detail if what == 'special' else ''} {role}: exit {code}")
    assert time.monotonic() - t0 < 20, argv
    assert code == 2, (code, err)
    assert err.count("\n") == 1 and err.startswith("qpucm: error:"), err[:500]
    assert "Traceback" not in err and len(err.rstrip("\n")) <= MAX_LINE, err[:500]
    assert expect in err, (expect, err)
