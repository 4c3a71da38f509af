"""The one decorator of qpucm's kernels, and where their compiled code is cached.

``njit`` is numba's ``njit(cache=True, nogil=True)``. The cache directory is, in order:

1. ``NUMBA_CACHE_DIR`` when set (numba's own variable);
2. ``QPUCM_CACHE_DIR`` when set;
3. numba's default: ``__pycache__`` beside the source, or, when the package folder is
   read-only (a system-wide install), the user's cache directory
   (``$XDG_CACHE_HOME/numba`` or ``~/.cache/numba``).

The first process that needs a kernel compiles it and says so, once, in one line on
stderr (``qpucm: compiling kernels ...``: a numba compile event, not a cache load, prints
it); later processes load the cache. A kernel's cache is stale as soon as any file of
``qpucm/kernels`` changes (:data:`SOURCES_DIGEST`), not only its own: numba links a
kernel's callees into its compiled code, and its own stamp covers the function's file
alone, so an edited callee in another file would otherwise run in its old form. On this
project's 2-core machine the first process of a QP run compiles for tens of seconds, with a
second process compiling the solves' kernels meanwhile (:mod:`qpucm.kernels.precompile`; the
ideal robot's and the Panda's kernels are a specialisation without the hexapod's kinematics,
see :mod:`qpucm.kernels.control_step`); a later one loads from the cache. ``qpucm bench``'s
start-up rows measure both, with their machine (``benchmarks/results/bench.md``).
"""

from __future__ import annotations

import hashlib
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar, cast

import numba
import numba.core.caching
import numba.typed
from numba.core import types

F = TypeVar("F", bound=Callable[..., Any])

if not os.environ.get("NUMBA_CACHE_DIR") and os.environ.get("QPUCM_CACHE_DIR"):
    setattr(numba.config, "CACHE_DIR", os.environ["QPUCM_CACHE_DIR"])  # noqa: B010

#: The folder of the kernels, and the digest of its sources: every kernel's cache stamp.
KERNELS_DIR = Path(__file__).resolve().parent


def sources_digest(folder: Path) -> bytes:
    """SHA-256 of the names and bytes of the ``*.py`` files of ``folder``."""
    files = sorted(folder.glob("*.py"))
    return hashlib.sha256(
        b"".join(p.name.encode() + b"\0" + p.read_bytes() for p in files)
    ).digest()


SOURCES_DIGEST = sources_digest(KERNELS_DIR)


def _stamped(base: type) -> type:
    """``base`` (one of numba's source-file cache locators), for the kernels' files only,
    stamped with :data:`SOURCES_DIGEST` instead of the function's own file."""

    class Stamped(base):  # type: ignore[misc, valid-type]
        def get_source_stamp(self) -> bytes:
            return SOURCES_DIGEST

        @classmethod
        def from_function(cls, py_func: Any, py_file: str) -> Any:
            if Path(py_file).resolve().parent != KERNELS_DIR:
                return None
            return super().from_function(py_func, py_file)

    Stamped.__name__ = Stamped.__qualname__ = f"Qpucm{base.__name__}"
    return Stamped


def _stamp_kernel_caches() -> bool:
    """Put the stamped locators first in numba's list (numba's own serve other files);
    False when this numba has no such list (then each file is its own stamp)."""
    impl = getattr(getattr(numba.core, "caching", None), "CacheImpl", None)
    mixin = getattr(getattr(numba.core, "caching", None), "_SourceFileBackedLocatorMixin", None)
    classes = getattr(impl, "_locator_classes", None)
    if impl is None or mixin is None or not isinstance(classes, list):
        return False
    if any(c.__name__.startswith("Qpucm") for c in classes):
        return True
    stamped = [_stamped(c) for c in classes if issubclass(c, mixin)]
    impl._locator_classes = stamped + classes
    return True


#: Whether the kernels' caches are stamped with :data:`SOURCES_DIGEST`.
SOURCES_STAMPED = _stamp_kernel_caches()

#: True when numba compiles (False under ``NUMBA_DISABLE_JIT=1``).
JIT_ENABLED = not getattr(numba.config, "DISABLE_JIT", False)

_announced = False


class _CompileNotice(numba.core.event.Listener):  # type: ignore[misc]
    """Prints the one-line notice when numba starts compiling one of qpucm's kernels."""

    def on_start(self, event: Any) -> None:
        global _announced
        dispatcher = (event.data or {}).get("dispatcher")
        module = getattr(getattr(dispatcher, "py_func", None), "__module__", "") or ""
        if not _announced and module.startswith("qpucm."):
            _announced = True
            announce_compile()

    def on_end(self, event: Any) -> None:
        pass


numba.core.event.register("numba:compile", _CompileNotice())


def njit(func: F) -> F:
    """Compile ``func`` with numba (nopython, cached, releasing the GIL), one specialisation
    per argument *type*: a call from another kernel with a constant (``correct(..., ROUND)``,
    ``leg_ik(..., True)``) is typed as the constant's type, not as numba's literal of it, so
    it does not compile the kernel again for that constant (:func:`_typed_calls`)."""
    compiled: Any = numba.njit(cache=True, nogil=True)(func)
    _typed_calls(compiled)
    return cast(F, compiled)


def _typed_calls(dispatcher: Any) -> None:
    """Type the calls of ``dispatcher`` from compiled code by their arguments' non-literal
    types. numba otherwise compiles a specialisation for every literal argument it is called
    with (each a full compile of the kernel and its callees: seconds on a cold start), where
    LLVM already folds the constant once the callee is linked into its caller."""
    template = getattr(dispatcher, "get_call_template", None)
    if template is None:  # NUMBA_DISABLE_JIT=1: a plain function
        return

    def get_call_template(args: tuple[Any, ...], kws: dict[str, Any]) -> Any:
        return template(
            tuple(types.unliteral(a) for a in args),
            {k: types.unliteral(v) for k, v in kws.items()},
        )

    dispatcher.get_call_template = get_call_template


def entry_point(kernel: Callable[..., Any], args: tuple[Any, ...]) -> Callable[..., Any]:
    """The compiled function of ``kernel`` for the types of ``args``, called without numba's
    dispatcher, which resolves the types of every argument on every call (a visible share
    of the compiled step's 24-argument call); ``kernel`` itself when it has no such
    compiled version (not compiled yet, or ``NUMBA_DISABLE_JIT=1``).

    The caller promises to pass arguments of those same types ever after: the entry point
    unboxes them as such without checking."""
    overloads = getattr(kernel, "overloads", None)
    if not overloads:
        return kernel
    compiled = overloads.get(tuple(numba.typeof(a) for a in args))
    return kernel if compiled is None else cast(Callable[..., Any], compiled.entry_point)


class Bound:
    """``kernel`` called through numba's dispatcher the first time (which compiles or loads
    it), then through its compiled entry point for the types of that first call
    (:func:`entry_point`). The caller promises the same argument types ever after: bind one
    per set of types (one per compiled step where a robot's arrays enter the types)."""

    __slots__ = ("kernel", "fn")

    def __init__(self, kernel: Callable[..., Any]) -> None:
        self.kernel = kernel
        self.fn: Callable[..., Any] | None = None

    def __call__(self, *args: Any) -> Any:
        if self.fn is not None:
            return self.fn(*args)
        out = self.kernel(*args)
        self.fn = entry_point(self.kernel, args)
        return out


def typed_list(items: Any) -> Any:
    """``items`` as a numba typed list (one type for every item, e.g. float64 C arrays of one
    dimension: the kernels index it; the arrays are the items themselves, not copies), or a
    plain list when numba's JIT is disabled."""
    if getattr(numba.config, "DISABLE_JIT", False):
        return list(items)
    out = numba.typed.List()
    for item in items:
        out.append(item)
    return out


def inline(func: F) -> F:
    """A helper inlined into its callers at numba's IR level: no specialisation of its own
    (an accessor called with many constant offsets would otherwise compile once per
    constant)."""
    compiled: Any = numba.njit(inline="always")(func)
    return cast(F, compiled)


def cache_dir() -> str:
    """Where numba caches the kernels (see the module docstring)."""
    configured = getattr(numba.config, "CACHE_DIR", "")
    if configured:
        return str(configured)
    here = os.path.dirname(os.path.abspath(__file__))
    if os.access(here, os.W_OK):
        return os.path.join(here, "__pycache__")
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "numba")


def announce_compile(what: str = "kernels") -> None:
    """Print the one-line notice that the first run compiles (stderr)."""
    print(f"qpucm: compiling {what} (first run; cached in {cache_dir()})", file=sys.stderr)
