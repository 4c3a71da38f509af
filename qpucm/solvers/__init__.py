"""QP solver adapters that keep their state between control steps.

Names :func:`make_solver` knows:

* ``"proxqp"``: proxsuite dense ProxQP, updated and warm-started (:mod:`.proxqp_`);
* ``"osqp"``: OSQP with a fixed dense pattern, updated and warm-started (:mod:`.osqp_`);
* ``"daqp"``: DAQP, warm-started from the previous working set (:mod:`.daqp_`);
* ``"clarabel"``: Clarabel, the one backend with second-order cones (:mod:`.clarabel_`);
* ``"qpsolvers:<backend>"``: any backend qpsolvers lists, stateless (:mod:`.qpsolvers_`).

Each adapter module imports its backend at the top; a backend that fails to import is
simply absent from :func:`available_solvers`, and :func:`make_solver` then raises
:class:`~qpucm.exceptions.SolverNotFound` with the install command. A backend that imports
but cannot run here (:meth:`~qpucm.solvers.problem.QPSolver.unavailable`: DAQP of a series
whose C structs :mod:`qpucm.kernels.daqp_c` does not know) is absent too, and making it
raises :class:`~qpucm.exceptions.SolverUnavailable`, which says why.

Example::

    solver = make_solver("daqp")
    solution = solver.solve(QPProblem(P, q, G=G, h=h, lb=lb, ub=ub))
    if solution.found:
        qdot = solution.x
"""

from __future__ import annotations

import importlib
from functools import cache
from typing import Any

from qpucm.exceptions import SolverNotFound
from qpucm.solvers.problem import QPProblem, QPSolution, QPSolver, SecondOrderCone

__all__ = [
    "QPProblem",
    "QPSolution",
    "QPSolver",
    "SecondOrderCone",
    "available_solvers",
    "install_hint",
    "known_solvers",
    "make_solver",
]

QPSOLVERS_PREFIX = "qpsolvers:"

# name -> (module, class, install hint); the order is the order of available_solvers().
NATIVE: dict[str, tuple[str, str, str]] = {
    "proxqp": ("qpucm.solvers.proxqp_", "ProxQPSolver", "pip install proxsuite"),
    "osqp": ("qpucm.solvers.osqp_", "OSQPSolver", "pip install 'osqp>=1.0'"),
    "daqp": ("qpucm.solvers.daqp_", "DAQPSolver", "pip install 'daqp>=0.11,<0.12'"),
    "clarabel": ("qpucm.solvers.clarabel_", "ClarabelSolver", "pip install clarabel"),
}


@cache
def _native_class(name: str) -> Any:
    """The adapter class of a native backend, or None if its backend does not import."""
    module, cls, _ = NATIVE[name]
    try:
        return getattr(importlib.import_module(module), cls)
    except ImportError:
        return None


@cache
def _qpsolvers() -> Any:
    """The qpsolvers module, or None if it is not installed."""
    try:
        return importlib.import_module("qpsolvers")
    except ImportError:
        return None


def _qpsolvers_backends() -> list[str]:
    """Backends qpsolvers can call here (``qpsolvers.available_solvers``)."""
    module = _qpsolvers()
    return [] if module is None else sorted(module.available_solvers)


def available_solvers() -> list[str]:
    """Names :func:`make_solver` accepts here: the native backends installed that can run here,
    then qpsolvers'."""
    classes = [(name, _native_class(name)) for name in NATIVE]
    native = [name for name, cls in classes if cls is not None and not cls.unavailable()]
    return native + [QPSOLVERS_PREFIX + b for b in _qpsolvers_backends()]


def known_solvers() -> list[str]:
    """Every name qpucm knows, installed or not (native ones, and every backend qpsolvers
    has an adapter for). Tests parametrise over it so a missing solver shows as a skip."""
    module = _qpsolvers()
    backends: set[str] = set()
    if module is not None:
        suffix = "_solve_problem"
        backends = {k[: -len(suffix)] for k in dir(module.solvers) if k.endswith(suffix)}
    return list(NATIVE) + [QPSOLVERS_PREFIX + b for b in sorted(backends)]


def install_hint(name: str) -> str:
    """The command that installs the backend behind ``name``."""
    if name in NATIVE:
        return NATIVE[name][2]
    if name.startswith(QPSOLVERS_PREFIX):
        backend = name[len(QPSOLVERS_PREFIX) :]
        if _qpsolvers() is None:
            return "pip install qpsolvers"
        return f"pip install 'qpsolvers[{backend}]'" if backend else "name a qpsolvers backend"
    if QPSOLVERS_PREFIX + name in known_solvers():
        return f"did you mean '{QPSOLVERS_PREFIX}{name}'?"
    return "see qpucm.solvers.known_solvers()"


def make_solver(name: str, **options: object) -> QPSolver:
    """A fresh solver by name, with backend settings overriding the adapter's defaults.

    Args:
        name: one of :func:`available_solvers` (e.g. ``"daqp"``, ``"qpsolvers:proxqp"``).
        **options: backend settings (e.g. ``eps_abs=1e-6``), and ``warm_start`` for the
            native proxqp, osqp and daqp adapters.

    Raises:
        SolverNotFound: if the name is unknown or its backend is not installed; the message
            lists the available names and says what to install.
        SolverUnavailable: if its backend is installed but cannot run here; the message
            says why.
        ConfigError: if a native adapter does not know an option.
    """
    if name in NATIVE and _native_class(name) is not None:
        return _native_class(name)(**options)  # type: ignore[no-any-return]
    if name.startswith(QPSOLVERS_PREFIX) and name[len(QPSOLVERS_PREFIX) :] in (
        _qpsolvers_backends()
    ):
        from qpucm.solvers.qpsolvers_ import QpsolversSolver

        return QpsolversSolver(name[len(QPSOLVERS_PREFIX) :], **options)
    raise SolverNotFound(name, available_solvers(), install_hint(name))
