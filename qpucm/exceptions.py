"""The one exception tree of qpucm.

Every error qpucm raises on purpose derives from :class:`QpucmError`. Errors caused by bad
input also derive from :class:`ValueError` (or :class:`LookupError`), so that a caller's
``except ValueError`` keeps working, as in python-control.
"""

from __future__ import annotations

import os
import reprlib
from typing import Any

#: How much of a bad value an error message quotes (characters of its repr).
QUOTE_CHARS = 80

_REPR = reprlib.Repr()
_REPR.maxlevel = 3
_REPR.maxstring = QUOTE_CHARS
_REPR.maxother = QUOTE_CHARS
_REPR.maxlong = 40  # a 400-digit integer is shown as its first and last digits


def quote(value: Any, limit: int = QUOTE_CHARS) -> str:
    """The repr of ``value`` for an error message: at most ``limit`` characters, cheap for
    any size (nested and huge values are summarised by :mod:`reprlib`, never expanded)."""
    try:
        text = _REPR.repr(value)
    except (ValueError, RecursionError):  # e.g. an int beyond Python's digit limit
        text = f"<{type(value).__name__}>"
    return text if len(text) <= limit else text[: limit - 3] + "..."


class QpucmError(Exception):
    """Base class of every error raised by qpucm."""


class ConfigError(QpucmError, ValueError):
    """A scenario, a parameter or an option is invalid.

    Attributes:
        field: dotted name of the offending field (e.g. ``"incision.d_max_mm"``), or ``""``.
    """

    def __init__(self, field: str, message: str) -> None:
        self.field = field
        shown = field if len(field) <= QUOTE_CHARS else field[: QUOTE_CHARS - 3] + "..."
        super().__init__(f"{shown}: {message}" if field else message)


class RowsError(ConfigError):
    """A constraint's rows cannot enter a QP: a kind outside the closed set, a wrong shape, a
    value that is not finite, or an object that is not rows at all. The QP controller stops
    the step with this message; :func:`qpucm.build_qp` and :func:`qpucm.solve` raise it.

    Attributes:
        constraint: the constraint's name (``""`` while unknown, e.g. in ``Rows(...)``).
        kind: the kind of the rows as given (any object, quoted in the message).
        fault: what is wrong, e.g. ``"v holds nan at row 2"``.
    """

    def __init__(self, constraint: str, kind: object, fault: str) -> None:
        self.constraint, self.kind, self.fault = constraint, kind, fault
        if kind is None:  # not rows at all
            what = "rows(state)"
        elif isinstance(kind, str) and kind == "bounds":
            what = "bounds"
        else:
            what = f"rows of kind {quote(kind, 40)}"
        super().__init__(f"constraint {constraint!r}" if constraint else "Rows", f"{what}: {fault}")

    def naming(self, constraint: str) -> RowsError:
        """The same error naming ``constraint`` (where the rows were read from it)."""
        return RowsError(constraint, self.kind, self.fault)


class CommandError(QpucmError, ValueError):
    """A command does not fit what receives it: e.g. a joint velocity of the wrong shape given
    to :meth:`qpucm.robots.base.Drive.command` (a programming error, raised at once rather
    than stopping the robot silently).

    Attributes:
        expected: the shape expected, e.g. ``(12,)``. got: the shape given.
    """

    def __init__(
        self, message: str, expected: tuple[int, ...] = (), got: tuple[int, ...] = ()
    ) -> None:
        self.expected = expected
        self.got = got
        super().__init__(message)


class GeometryError(QpucmError, ValueError):
    """A geometric configuration is impossible or singular (e.g. the incision point at the
    centre of curvature of the tool, notes item 7)."""


class UnknownNameError(QpucmError, LookupError):
    """A name (scenario, controller, solver, robot, frame) is unknown.

    The message lists the valid names.
    """

    def __init__(self, kind: str, name: str, valid: list[str] | tuple[str, ...]) -> None:
        self.kind = kind
        self.name = name
        self.valid = list(valid)
        super().__init__(
            f"unknown {kind} {quote(name)}; valid: {', '.join(self.valid) or '(none)'}"
        )

    def __str__(self) -> str:  # LookupError would otherwise quote the whole message
        return str(self.args[0])


class SolverNotFound(UnknownNameError):
    """A QP solver is not installed; the message says which extra installs it."""

    def __init__(self, name: str, valid: list[str] | tuple[str, ...], hint: str = "") -> None:
        super().__init__("solver", name, valid)
        if hint:
            self.args = (f"{self.args[0]} ({hint})",)


class SolverUnavailable(SolverNotFound):
    """A QP solver is installed but cannot run here (e.g. a DAQP series whose C structs
    qpucm does not know); the message says why, and what to install.

    Attributes:
        why: the reason, e.g. ``"daqp 0.12.0: its C structs are known for daqp 0.11.x only"``.
    """

    def __init__(
        self, name: str, why: str, valid: list[str] | tuple[str, ...], hint: str = ""
    ) -> None:
        super().__init__(name, valid, hint)
        self.why = why
        fix = f" ({hint})" if hint else ""
        shown = ", ".join(self.valid) or "(none)"
        self.args = (f"solver {quote(name)} cannot run here: {why}{fix}; available: {shown}",)


class SolverError(QpucmError, RuntimeError):
    """A QP solver failed or reported the problem infeasible.

    Attributes:
        status: the solver's own status string.
        problem: the problem that failed, kept for debugging (may be ``None``).
    """

    def __init__(self, message: str, status: str = "", problem: Any = None) -> None:
        self.status = status
        self.problem = problem
        super().__init__(message)


class UnreachablePose(QpucmError, ValueError):
    """A pose lies outside a robot's reach (inverse kinematics has no solution)."""


class LinkError(QpucmError, RuntimeError):
    """A controller-robot link failed (bad message, timeout, closed socket)."""


class OutputError(QpucmError, OSError):
    """An output could not be written: names the option and the path, and why.

    Attributes:
        option: the command-line option (e.g. ``"--json"``), or ``""``.
        path: the path as given.
    """

    def __init__(self, option: str, path: str | os.PathLike[str], err: OSError) -> None:
        super().__init__(err.errno, err.strerror)
        self.option, self.path = option, str(path)
        why = err.strerror or str(err)
        where = "stdout" if self.path == "-" else quote(self.path)
        self.message = f"{option + ': ' if option else ''}cannot write {where}: {why}"

    def __str__(self) -> str:
        return self.message


class FolderBusy(QpucmError, RuntimeError):
    """Another sweep is writing the result folder (it holds the folder's lock)."""
