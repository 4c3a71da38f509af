"""The shape of the package (issue 11, items 4 and 5; issue 25, item 6): no import cycle,
one-way layers, small modules.

The import graph is read from the source with :mod:`ast`, not by importing anything, so a test
sees every import, including the ones inside functions (they run sooner or later, and a cycle
hidden in a function is still a cycle). Imports under ``if TYPE_CHECKING:`` are seen too,
marked type-only: they never run, but a module that names another's types depends on it, and a
circle of such names is a knot of the design all the same. ``from pkg import name`` counts as
an import of ``pkg.name`` when that is a module of the package, of ``pkg`` otherwise.
Importing ``qpucm.a.b`` first runs ``qpucm/a/__init__.py``, so it is also an (implicit) import
of the package ``qpucm.a``, unless the importer is inside ``qpucm.a`` (then the package is
already being imported). The root ``qpucm`` is left out.
"""

from __future__ import annotations

import ast
from collections import deque
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import pytest

import qpucm

PACKAGE_DIR = Path(qpucm.__file__).resolve().parent
ROOT = PACKAGE_DIR.parent
MAX_LINES = 600

#: The layers, lowest first. A module may import modules of its own layer or of a lower one.
#: A module belongs to the layer of the longest prefix of its dotted name listed here.
#:
#: * base: importable from anywhere (the exceptions, ``qpucm.version``, the kernels).
#: * The root package ``qpucm`` is the public facade: its names load on first use, and its
#:   type-only imports name every layer, so it is a front end; nothing below imports it
#:   (``__version__`` is read from ``qpucm.version``). The root is the layer of itself only:
#:   a module that no longer prefix of the list covers is "in no layer", never a front end.
#: * robots sit with geometry: they need only SE(3) and the exceptions, and everything from
#:   tasks up (the controllers, the drive of the simulation, the link) reads their Jacobians
#:   and limits.
#: * solvers (the QP problem and its backends) are the qp layer: the controllers build a
#:   ``QPProblem``; the solvers need nothing above geometry.
#: * sensing is a :data:`qpucm.simulation.simulator.Sensor`: the simulation layer. Its
#:   ``from_spec`` reads its scenario section, which belongs to configuration (today it
#:   imports ``scenarios.schema``: a violation, on the list of what remains).
#: * ``qpucm.scenes`` holds fixtures for the tests, benchmarks and notebooks: a front end,
#:   so that nothing in the package depends on it.
LAYERS: tuple[tuple[str, tuple[str, ...]], ...] = (
    (
        "base",
        (
            "qpucm.exceptions",
            "qpucm.version",
            "qpucm.inputs",
            "qpucm.io",
            "qpucm.units",
            "qpucm.fields",
            "qpucm.kernels",
            "qpucm.gcs.options",
        ),
    ),
    ("geometry", ("qpucm.geometry", "qpucm.robots", "qpucm.anatomy")),
    ("tasks", ("qpucm.tasks",)),
    ("constraints", ("qpucm.constraints",)),
    ("qp", ("qpucm.qp", "qpucm.solvers")),
    ("controllers", ("qpucm.controllers",)),
    ("simulation", ("qpucm.simulation", "qpucm.sensing")),
    ("configuration", ("qpucm.scenarios",)),
    ("instruments", ("qpucm.instruments",)),  # several instruments: a run of runs
    (
        "front ends",
        (
            "qpucm",  # the root alone: the facade
            "qpucm.report",
            "qpucm.viz",
            "qpucm.link",
            "qpucm.gcs",
            "qpucm.cli",
            "qpucm.scenes",
            "qpucm.sweep",
        ),
    ),
)

#: The front ends that meet only at the run record: none imports another (``qpucm.cli``
#: ties them together).
SIBLING_FRONT_ENDS = ("qpucm.report", "qpucm.viz", "qpucm.link")


@dataclass(frozen=True)
class Import:
    """One runtime import of a ``qpucm`` module by another."""

    source: str  # dotted name of the importing module
    target: str  # dotted name of the imported module
    file: str  # the importing file, relative to the repository
    line: int
    in_function: bool
    implicit: bool = False  # the package's __init__, run by the import of one of its modules
    type_only: bool = False  # under ``if TYPE_CHECKING:``: never runs

    def where(self) -> str:
        return f"{self.file}:{self.line}"


def module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE_DIR.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


@cache
def modules() -> dict[str, Path]:
    """``{dotted name: file}`` of every module of the package."""
    return {module_name(p): p for p in sorted(PACKAGE_DIR.rglob("*.py"))}


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


class _ImportCollector(ast.NodeVisitor):
    """The imports of one module: module level, inside functions, and under ``if
    TYPE_CHECKING:`` (marked type-only)."""

    def __init__(self, name: str, is_package: bool, file: str) -> None:
        self.name = name
        self.package = name if is_package else name.rpartition(".")[0]
        self.file = file
        self.depth = 0  # function nesting
        self.typing = 0  # ``if TYPE_CHECKING:`` nesting
        self.found: list[Import] = []
        self._seen: set[tuple[str, int]] = set()

    def _add(self, target: str, node: ast.stmt) -> None:
        known = modules()
        while target and target not in known:  # `import qpucm.a.b` of a name, not a module
            target = target.rpartition(".")[0]
        if not target.startswith("qpucm") or target == self.name:
            return
        key = (target, node.lineno)
        if key in self._seen:  # `from m import a, b`: one import
            return
        self._seen.add(key)
        inside, typing = self.depth > 0, self.typing > 0
        self.found.append(Import(self.name, target, self.file, node.lineno, inside, False, typing))
        parts = target.split(".")
        for k in range(2, len(parts)):
            package = ".".join(parts[:k])
            if not (self.name == package or self.name.startswith(package + ".")):
                found = Import(self.name, package, self.file, node.lineno, inside, True, typing)
                self.found.append(found)

    def visit_If(self, node: ast.If) -> None:
        if _is_type_checking(node.test):
            self.typing += 1
            for stmt in node.body:
                self.visit(stmt)
            self.typing -= 1
            for stmt in node.orelse:
                self.visit(stmt)
        else:
            self.generic_visit(node)

    def _function(self, node: ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda) -> None:
        self.depth += 1
        self.generic_visit(node)
        self.depth -= 1

    visit_FunctionDef = visit_AsyncFunctionDef = visit_Lambda = _function

    def visit_Import(self, node: ast.Import) -> None:
        for alias in node.names:
            self._add(alias.name, node)

    def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
        if node.level:
            base = self.package.split(".")
            base = base[: len(base) - (node.level - 1)]
            parent = ".".join(base + ([node.module] if node.module else []))
        else:
            parent = node.module or ""
        for alias in node.names:
            child = f"{parent}.{alias.name}"
            self._add(child if child in modules() else parent, node)


@cache
def imports() -> tuple[Import, ...]:
    """Every import between modules of the package (type-only ones marked), in file
    order."""
    out: list[Import] = []
    for name, path in modules().items():
        rel = path.relative_to(ROOT).as_posix()
        collector = _ImportCollector(name, path.name == "__init__.py", rel)
        collector.visit(ast.parse(path.read_text("utf-8"), filename=rel))
        out.extend(collector.found)
    return tuple(out)


def graph() -> dict[str, dict[str, Import]]:
    """``{module: {imported module: its first import}}``."""
    g: dict[str, dict[str, Import]] = {name: {} for name in modules()}
    for imp in imports():
        g[imp.source].setdefault(imp.target, imp)
    return g


def _strongly_connected(g: dict[str, dict[str, Import]]) -> list[list[str]]:
    """Tarjan's components with more than one module (iterative: no recursion limit)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []
    for start in g:
        if start in index:
            continue
        work = [(start, iter(sorted(g[start])))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            v, children = work[-1]
            for w in children:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(g[w]))))
                    break
                if w in on_stack:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on_stack.discard(w)
                        comp.append(w)
                        if w == v:
                            break
                    if len(comp) > 1:
                        out.append(sorted(comp))
    return sorted(out)


def _shortest_path(g: dict[str, dict[str, Import]], src: str, dst: str, inside: set[str]) -> list:
    prev: dict[str, str] = {src: src}
    queue = deque([src])
    while queue:
        v = queue.popleft()
        if v == dst:
            break
        for w in sorted(g[v]):
            if w in inside and w not in prev:
                prev[w] = v
                queue.append(w)
    path = [dst]
    while path[-1] != src:
        path.append(prev[path[-1]])
    return path[::-1]


def import_cycles(g: dict[str, dict[str, Import]] | None = None) -> list[list[Import]]:
    """Cycles of ``g`` (default: the package's :func:`graph`) that together use every import
    edge inside every strongly connected component; each is the list of its imports
    ``a -> b -> ... -> a``."""
    g = graph() if g is None else g
    cycles: list[list[Import]] = []
    for comp in _strongly_connected(g):
        inside = set(comp)
        covered: set[tuple[str, str]] = set()
        for a in comp:
            for b in sorted(g[a]):
                if b not in inside or (a, b) in covered:
                    continue
                chain = [a, *_shortest_path(g, b, a, inside)]
                edges = list(zip(chain, chain[1:], strict=False))
                covered.update(edges)
                cycles.append([g[x][y] for x, y in edges])
    return cycles


def format_cycle(cycle: list[Import]) -> str:
    steps = [
        f"{imp.source} [{imp.where()}"
        + (" in a function" if imp.in_function else "")
        + (f", runs {imp.target}.__init__" if imp.implicit else "")
        + (", type-only" if imp.type_only else "")
        + "]"
        for imp in cycle
    ]
    return " -> ".join([*steps, cycle[0].source])


def layer_of(module: str) -> int:
    best, rank = -1, -1
    for k, (_, prefixes) in enumerate(LAYERS):
        for prefix in prefixes:
            below = prefix != "qpucm" and module.startswith(prefix + ".")
            if (module == prefix or below) and len(prefix) > best:
                best, rank = len(prefix), k
    if rank < 0:
        raise AssertionError(f"{module} is in no layer: add it to LAYERS")
    return rank


def layer_violations() -> list[Import]:
    """The imports of a module of a higher layer by a module of a lower one."""
    return [
        imp for imp in imports() if not imp.implicit and layer_of(imp.target) > layer_of(imp.source)
    ]


def _front_end(module: str) -> str | None:
    for prefix in SIBLING_FRONT_ENDS:
        if module == prefix or module.startswith(prefix + "."):
            return prefix
    return None


def sibling_imports() -> list[Import]:
    """Imports between two different front ends of :data:`SIBLING_FRONT_ENDS`."""
    out = []
    for imp in imports():
        if imp.implicit:
            continue
        a, b = _front_end(imp.source), _front_end(imp.target)
        if a is not None and b is not None and a != b:
            out.append(imp)
    return out


def oversized_modules() -> list[tuple[str, int]]:
    """``(file, lines)`` of the modules over :data:`MAX_LINES` lines."""
    out = []
    for path in modules().values():
        n = len(path.read_text("utf-8").splitlines())
        if n > MAX_LINES:
            out.append((path.relative_to(ROOT).as_posix(), n))
    return out


def _layer_line(imp: Import) -> str:
    src, dst = LAYERS[layer_of(imp.source)][0], LAYERS[layer_of(imp.target)][0]
    return f"{imp.where()}: {imp.source} ({src}) imports {imp.target} ({dst})"


# --------------------------------------------------------------------------------------------
# The checks of the checker: it must be able to fail.


def test_the_import_reader_sees_function_level_and_type_checking_imports():
    source = (
        "from typing import TYPE_CHECKING\n"
        "from qpucm.geometry import se3\n"
        "from . import tools\n"
        "if TYPE_CHECKING:\n"
        "    from qpucm.robots.base import Robot\n"
        "else:\n"
        "    import qpucm.io\n"
        "def f():\n"
        "    from qpucm.scenarios.schema import Fields\n"
    )
    collector = _ImportCollector("qpucm.geometry.paths", False, "x.py")
    collector.visit(ast.parse(source))
    found = {(imp.target, imp.in_function, imp.implicit, imp.type_only) for imp in collector.found}
    assert found == {
        ("qpucm.geometry.se3", False, False, False),
        ("qpucm.geometry.tools", False, False, False),
        ("qpucm.robots.base", False, False, True),
        ("qpucm.robots", False, True, True),  # names robots/__init__.py's module, type-only
        ("qpucm.io", False, False, False),
        ("qpucm.scenarios.schema", True, False, False),
        ("qpucm.scenarios", True, True, False),  # runs scenarios/__init__.py first
    }


def test_the_cycle_finder_reports_every_cycle_of_a_component():
    def imp(a: str, b: str) -> Import:
        return Import(a, b, "f.py", 1, False)

    g = {
        "a": {"b": imp("a", "b")},
        "b": {"a": imp("b", "a"), "c": imp("b", "c")},
        "c": {"a": imp("c", "a")},
        "d": {"a": imp("d", "a")},
    }
    assert _strongly_connected(g) == [["a", "b", "c"]]
    assert _shortest_path(g, "c", "b", {"a", "b", "c"}) == ["c", "a", "b"]
    chains = [format_cycle(c) for c in import_cycles(g)]
    assert chains == [
        "a [f.py:1] -> b [f.py:1] -> a",
        "b [f.py:1] -> c [f.py:1] -> a [f.py:1] -> b",
    ]


def test_every_module_is_in_a_layer():
    for name in modules():
        layer_of(name)  # raises for a module outside every layer
    assert layer_of("qpucm.robots.spacefab") == layer_of("qpucm.geometry.se3")
    assert layer_of("qpucm.exceptions") < layer_of("qpucm.geometry") < layer_of("qpucm.tasks")
    assert layer_of("qpucm.controllers.qp") < layer_of("qpucm.scenarios.schema")
    with pytest.raises(AssertionError, match="in no layer"):
        layer_of("numpy")
    assert layer_of("qpucm") == len(LAYERS) - 1  # the facade
    with pytest.raises(AssertionError, match="in no layer"):
        layer_of("qpucm.unlisted")  # the root's prefix covers the root only


# --------------------------------------------------------------------------------------------
# The rules.


def test_no_import_cycle():
    cycles = import_cycles()
    assert not cycles, f"{len(cycles)} import cycles:\n" + "\n".join(map(format_cycle, cycles))


def test_layers_are_one_way():
    bad = layer_violations()
    order = " -> ".join(name for name, _ in LAYERS)
    assert not bad, f"{len(bad)} imports go up the layers ({order}):\n" + "\n".join(
        map(_layer_line, bad)
    )


def test_report_viz_and_link_meet_only_at_the_run_record():
    bad = sibling_imports()
    assert not bad, "front ends import each other:\n" + "\n".join(
        f"{imp.where()}: {imp.source} imports {imp.target}" for imp in bad
    )


def test_no_module_is_over_600_lines():
    big = oversized_modules()
    assert not big, f"modules over {MAX_LINES} lines:\n" + "\n".join(
        f"{file}: {n} lines" for file, n in big
    )
