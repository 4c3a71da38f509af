"""File output: nothing half-written is left behind, and nothing that is not a regular file
is ever replaced.

A regular file (or a name not yet taken) is written through a temporary file in its folder
and a rename, so a reader sees the whole old file or the whole new one. A rename onto a
device, a FIFO or ``/dev/stdout`` would replace the node itself (``/dev/null`` would become
a JSON file), so those are written in place. A symlink is written through to its target,
and stays a symlink.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import re
import stat
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from qpucm.exceptions import ConfigError, OutputError, quote

#: How long a write to a FIFO waits for a reader to open it, s (a plain open would block
#: for ever when nobody reads).
FIFO_WAIT_S = 30.0

#: The folder of a process's file descriptors, as a symlink chain resolves it
#: (``/dev/stdout`` -> ``/proc/self/fd/1``).
_FD_FOLDER = re.compile(r"^/proc/(?:self|thread-self|\d+)(?:/task/\d+)?/fd$")


@contextlib.contextmanager
def output_errors(option: str, path: str | Path) -> Iterator[None]:
    """Turn an OSError raised inside into an :class:`OutputError` naming ``option`` and
    ``path``. A closed pipe on stdout stays a BrokenPipeError: the CLI exits 141 on it,
    as ``head`` expects."""
    try:
        yield
    except OutputError:
        raise
    except BrokenPipeError:
        if str(path) == "-":
            raise
        raise OutputError(option, path, OSError(errno.EPIPE, "the reader closed it")) from None
    except OSError as err:
        raise OutputError(option, path, err) from err


# -- writing --------------------------------------------------------------------------------


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path``: a regular file through a temporary file in the same
    folder and a rename; a device, a FIFO or a process's file descriptor in place. A
    symlink is followed: its target is written, the link stays."""
    path = Path(path)
    fd = _own_fd(path)
    if fd is not None:
        _write_own_fd(fd, data)
        return
    kind = _kind(path)
    if kind in ("device", "fifo", "socket"):
        _write_in_place(path, data, kind)
    else:
        _replace_file(Path(os.path.realpath(path)), data)


def _replace_file(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, 0o666 & ~_umask())  # mkstemp makes 0600; give what open() would
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _write_in_place(path: Path, data: bytes, kind: str) -> None:
    fd = _open_fifo(path) if kind == "fifo" else os.open(path, os.O_WRONLY)
    try:
        _write_all(fd, data)
    finally:
        os.close(fd)


def _open_fifo(path: Path) -> int:
    """Open a FIFO for writing once a reader has opened it, waiting at most
    :data:`FIFO_WAIT_S`."""
    wait_s = FIFO_WAIT_S
    deadline = time.monotonic() + wait_s
    while True:
        try:
            fd = os.open(path, os.O_WRONLY | os.O_NONBLOCK)
        except OSError as err:  # ENXIO: no reader yet
            if err.errno != errno.ENXIO or time.monotonic() > deadline:
                raise OSError(err.errno, _no_reader(err, wait_s), str(path)) from err
            time.sleep(0.05)
            continue
        os.set_blocking(fd, True)  # a slow reader is waited for, not an error
        return fd


def _no_reader(err: OSError, wait_s: float) -> str:
    if err.errno == errno.ENXIO:
        return f"no reader opened the FIFO within {wait_s:g} s"
    return err.strerror or str(err)


def _write_own_fd(fd: int, data: bytes) -> None:
    """Write to one of this process's descriptors (``/dev/stdout``) where it stands: its
    offset and append mode are kept, as the shell's redirection means them."""
    for stream in (sys.stdout, sys.stderr):
        if stream is not None:
            with contextlib.suppress(OSError, ValueError):
                stream.flush()  # what was printed before comes first
    _write_all(fd, data)


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view) :]


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write ``text`` (UTF-8) atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | Path, obj: Any) -> None:
    """Write ``obj`` as indented JSON atomically."""
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=False) + "\n")


def write_output(path: str | Path, data: bytes | str, option: str) -> None:
    """Write one output of a command: ``"-"`` is stdout, anything else as
    :func:`atomic_write_bytes`; an OSError becomes an :class:`OutputError` naming
    ``option`` and ``path``."""
    raw = data.encode("utf-8") if isinstance(data, str) else data
    with output_errors(option, path):
        if str(path) == "-":
            _write_stdout(raw)
        else:
            atomic_write_bytes(path, raw)


def write_each(writers: Sequence[tuple[str, str | Path, Callable[[], object]]]) -> None:
    """Call each ``(option, path, write)``; one that fails does not stop the others (a
    full disk for --json keeps --save), and the failures are raised at the end as one
    :class:`OutputError` whose message lists them all."""
    failed: list[OutputError] = []
    for option, path, write in writers:
        try:
            with output_errors(option, path):
                write()
        except OutputError as err:
            failed.append(err)
    if failed:
        failed[0].message = "; ".join(err.message for err in failed)
        raise failed[0]


def _write_stdout(data: bytes) -> None:
    if sys.stdout is None:
        raise OSError(errno.EBADF, "stdout is closed")
    sys.stdout.flush()
    buffer = getattr(sys.stdout, "buffer", None)
    if buffer is None:  # a text-only stream (e.g. a test's capture)
        sys.stdout.write(data.decode("utf-8"))
    else:
        buffer.write(data)
    sys.stdout.flush()


# -- what a path is ---------------------------------------------------------------------------


def _kind(path: Path) -> str:
    """``file``, ``missing``, ``folder``, ``device``, ``fifo`` or ``socket``: what ``path``
    is once its symlinks are followed (a dangling symlink is ``missing``)."""
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        return "missing"
    if stat.S_ISREG(mode):
        return "file"
    if stat.S_ISDIR(mode):
        return "folder"
    if stat.S_ISFIFO(mode):
        return "fifo"
    if stat.S_ISSOCK(mode):
        return "socket"
    return "device"  # character or block


def _own_fd(path: Path) -> int | None:
    """The descriptor number when ``path`` names one of this process's descriptors, as
    ``/dev/stdout``, ``/dev/fd/3`` or ``/proc/self/fd/1`` do (through any symlinks)."""
    p = os.path.abspath(path)
    for _ in range(40):  # the kernel's own bound on a symlink chain
        folder = os.path.realpath(os.path.dirname(p))
        if _FD_FOLDER.match(folder) and os.path.basename(p).isdigit():
            return int(os.path.basename(p)) if _is_own(folder) else None
        if not os.path.islink(p):
            return None
        p = os.path.join(os.path.dirname(p), os.readlink(p))
    return None


def _is_own(fd_folder: str) -> bool:
    return fd_folder.split("/")[2] in ("self", "thread-self", str(os.getpid()))


def is_regular_output(path: str | Path) -> bool:
    """True when writing ``path`` makes or replaces a regular file (not ``"-"``, not a
    device, a FIFO or a descriptor): two such outputs must not be the same file."""
    p = Path(path)
    return str(path) != "-" and _own_fd(p) is None and _kind_or_none(p) in ("file", "missing")


def _kind_or_none(path: Path) -> str | None:
    try:
        return _kind(path)
    except OSError:
        return None


# -- checks before the work -------------------------------------------------------------------


def check_output_file(
    path: str | Path, what: str, *, stdout: bool = False, parents: bool = False
) -> None:
    """Raise ConfigError naming ``what`` (e.g. ``"--json"``) unless an output can be
    written at ``path`` now. ``stdout``: ``"-"`` means stdout, which must be open for
    writing. A regular file's folder must exist (``parents``: its nearest existing
    ancestor) and take new files; a device or a FIFO is written in place; an empty name, a
    folder, a socket or a symlink loop is refused. Called before a long run, so that the
    run's results are never lost."""
    text = str(path)
    if text == "":
        raise ConfigError(what, "an empty name; give a file name" + (" or '-'" if stdout else ""))
    if stdout and text == "-":
        check_stdout(what)
        return
    p = Path(text)
    fd = _own_fd(p)
    if fd is not None:
        _check_fd(fd, what, text)
        return
    kind = _stat_kind(p, what)
    if kind == "folder":
        raise ConfigError(what, f"{quote(text)} is a folder, not a file")
    if kind == "socket":
        raise ConfigError(what, f"{quote(text)} is a socket; give a file, a device or a FIFO")
    if kind in ("device", "fifo"):
        if not os.access(p, os.W_OK):
            raise ConfigError(what, f"{quote(text)} is not writable")
        return
    target = Path(os.path.realpath(p))  # a symlink's target is what gets replaced
    name = f"the folder of {quote(text)}"
    _check_folder_writable(_nearest(target.parent) if parents else target.parent, what, name)


def _stat_kind(p: Path, what: str) -> str:
    try:
        return _kind(p)
    except OSError as err:
        if err.errno == errno.ENOTDIR:  # a file where a folder is needed: said below
            return "missing"
        if err.errno == errno.ELOOP:
            raise ConfigError(what, f"{quote(str(p))} is a symlink loop") from None
        raise ConfigError(what, f"{quote(str(p))}: {err.strerror}") from None


def check_stdout(what: str) -> None:
    """Raise ConfigError naming ``what`` unless stdout is open for writing."""
    stream = sys.stdout
    if stream is None or stream.closed:
        raise ConfigError(what, "'-' is stdout, and stdout is closed")
    try:
        fd = stream.fileno()
    except (OSError, ValueError):  # no descriptor behind it (a test's capture): usable
        return
    _check_fd(fd, what, "-")


def _check_fd(fd: int, what: str, text: str) -> None:
    name = "stdout" if fd == 1 else f"descriptor {fd}"
    where = "'-' is stdout" if text == "-" else f"{quote(text)} is {name}"
    try:
        if fd == 1 and sys.stdout is None:  # closed at start: fd 1 may name a later file
            raise OSError(errno.EBADF, "closed")
        flags = fcntl.fcntl(fd, fcntl.F_GETFL)
    except OSError:
        raise ConfigError(what, f"{where}, and {name} is closed") from None
    if flags & os.O_ACCMODE == os.O_RDONLY:
        raise ConfigError(what, f"{where}, and {name} is open for reading only")


def check_output_folder(path: str | Path, what: str, *, parents: bool = False) -> None:
    """Raise ConfigError naming ``what`` unless ``path`` is a writable folder or can be
    created as one: its parent exists and is writable (only ``path`` itself is created),
    or with ``parents``, its nearest existing ancestor is a writable folder."""
    text = str(path)
    if text == "":
        raise ConfigError(what, "an empty name; give a folder name")
    p = Path(text)
    if p.exists():
        if not p.is_dir():
            raise ConfigError(what, f"{quote(text)} exists and is not a folder")
        _check_folder_writable(p, what, quote(text))
        return
    if os.path.islink(p):
        raise ConfigError(what, f"{quote(text)} is a symlink to nothing")
    parent = _nearest(p.parent) if parents else p.parent
    _check_folder_writable(parent, what, f"the parent of {quote(text)}")


def _nearest(folder: Path) -> Path:
    """``folder`` or its nearest ancestor that exists (as anything: a file is refused by
    the writability check with its name)."""
    folder = Path(os.path.abspath(folder))
    while not os.path.lexists(folder) and folder != folder.parent:
        folder = folder.parent
    return folder


def _check_folder_writable(folder: Path, what: str, name: str) -> None:
    folder = folder if str(folder) else Path(".")
    if not folder.exists():
        raise ConfigError(what, f"{name} does not exist (it is not created): {quote(str(folder))}")
    if not folder.is_dir():
        raise ConfigError(what, f"{name} is not a folder: {quote(str(folder))}")
    why = _cannot_create_in(folder)
    if why:
        raise ConfigError(what, f"{name} is not writable ({why}): {quote(str(folder))}")


def _cannot_create_in(folder: Path) -> str:
    """Why no file can be created in ``folder``, or ``""``. A file is made and removed:
    ``os.access`` says yes to root everywhere, /proc and read-only mounts included."""
    if not os.access(folder, os.W_OK | os.X_OK):
        return "permission denied"
    try:
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".qpucm-probe.", suffix=".tmp")
    except OSError as err:
        return err.strerror or str(err)
    os.close(fd)
    os.unlink(probe)
    return ""
