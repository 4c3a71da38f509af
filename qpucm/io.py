"""Atomic file output: nothing half-written is left behind."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

from qpucm.exceptions import ConfigError, quote


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename."""
    path = Path(path)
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


def check_output_file(path: str | Path, what: str) -> None:
    """Raise ConfigError naming ``what`` (e.g. ``"--json"``) unless a file can be written at
    ``path`` now: its folder exists (it is not created) and is writable, and ``path`` is not
    a folder. Called before a long run, so that the run's results are never lost."""
    p = Path(path)
    if p.is_dir():
        raise ConfigError(what, f"{quote(str(p))} is a folder, not a file")
    _check_folder_writable(p.parent, what, f"the folder of {quote(str(p))}")


def check_output_folder(path: str | Path, what: str) -> None:
    """Raise ConfigError naming ``what`` unless ``path`` is a writable folder or can be
    created as one (its parent exists and is writable; only ``path`` itself is created)."""
    p = Path(path)
    if p.exists():
        if not p.is_dir():
            raise ConfigError(what, f"{quote(str(p))} exists and is not a folder")
        _check_folder_writable(p, what, quote(str(p)))
        return
    _check_folder_writable(p.parent, what, f"the parent of {quote(str(p))}")


def _check_folder_writable(folder: Path, what: str, name: str) -> None:
    folder = folder if str(folder) else Path(".")
    if not folder.exists():
        raise ConfigError(what, f"{name} does not exist (it is not created): {quote(str(folder))}")
    if not folder.is_dir():
        raise ConfigError(what, f"{name} is not a folder: {quote(str(folder))}")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise ConfigError(what, f"{name} is not writable: {quote(str(folder))}")
