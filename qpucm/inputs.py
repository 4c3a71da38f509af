"""Bounded reads of input files (scenarios, sweep specs, CSV paths).

:func:`read_bounded` is the one way qpucm reads a file it was given as input. It

* opens the file without blocking (``O_NONBLOCK``: opening a FIFO with no writer returns at
  once instead of waiting forever) and without making a terminal the controlling one;
* checks *the opened descriptor* with :func:`os.fstat` (no race between a check of the name
  and the open): the file must be a regular file once symbolic links are followed, not a
  folder, a FIFO, a socket or a device such as ``/dev/zero``;
* refuses a file larger than the caller's bound before reading a byte of it, and reads at
  most one byte more than the bound (a file that grows while it is read is refused too).

Errors are one-line :class:`qpucm.exceptions.ConfigError` naming the field (or the file)
and what is allowed. This module is a base layer: anything may import it.
"""

from __future__ import annotations

import os
import stat
from typing import Any

from qpucm.exceptions import ConfigError

__all__ = ["file_kind", "read_bounded", "size_text"]

_OPEN_FLAGS = (
    os.O_RDONLY
    | getattr(os, "O_NONBLOCK", 0)
    | getattr(os, "O_NOCTTY", 0)
    | getattr(os, "O_CLOEXEC", 0)
    | getattr(os, "O_BINARY", 0)
)


def size_text(n: int) -> str:
    """``512 KiB``-style text of a byte count."""
    if n >= 1024 * 1024 and n % (1024 * 1024) == 0:
        return f"{n // (1024 * 1024)} MiB"
    if n >= 1024 and n % 1024 == 0:
        return f"{n // 1024} KiB"
    return f"{n} bytes"


def file_kind(mode: int) -> str:
    """What a file of ``st_mode`` ``mode`` is, for a message (``"a FIFO"``...)."""
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISCHR(mode):
        return "a character device"
    if stat.S_ISBLK(mode):
        return "a block device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def _shown(name: str, limit: int = 60) -> str:
    """The quoted file name for a message; a long one keeps its end (the file's own name)."""
    text = repr(name)
    return text if len(text) <= limit else "'..." + repr(name[-(limit - 5) :])[1:]


def read_bounded(
    file: str | os.PathLike[Any], max_bytes: int, field: str = "", hint: str = ""
) -> bytes:
    """The bytes of ``file``, a regular file (symbolic links followed) of at most
    ``max_bytes`` bytes.

    Args:
        file: the file name.
        max_bytes: the largest size accepted, bytes.
        field: the field that named the file (e.g. ``"path.file"``), for the message; the
            file name itself when empty.

    Raises:
        ConfigError: the file is missing or unreadable, is not a regular file, or is larger
            than ``max_bytes``. The message names ``field`` and the file (``hint`` is added
            to the message of a file too large).
    """
    name = os.fsdecode(os.fspath(file))
    where = field or name
    shown = _shown(name) if field else "the file"
    if "\x00" in name:
        raise ConfigError(where, f"{shown} is not a valid file name")
    try:
        fd = os.open(name, _OPEN_FLAGS)
    except OSError as exc:
        raise ConfigError(where, f"cannot read {shown}: {exc.strerror or exc}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise ConfigError(
                where, f"{shown} is {file_kind(st.st_mode)}; a regular file is required"
            )
        if st.st_size > max_bytes:
            raise ConfigError(
                where,
                f"{shown} is larger than {size_text(max_bytes)} ({st.st_size} bytes)"
                + (f"; {hint}" if hint else ""),
            )
        chunks: list[bytes] = []
        left = max_bytes + 1
        while left > 0:
            try:
                chunk = os.read(fd, min(left, 1 << 16))
            except BlockingIOError:  # pragma: no cover - a regular file never blocks
                break
            if not chunk:
                break
            chunks.append(chunk)
            left -= len(chunk)
        data = b"".join(chunks)
        if len(data) > max_bytes:
            raise ConfigError(where, f"{shown} grew past {size_text(max_bytes)} while it was read")
        return data
    except OSError as exc:
        raise ConfigError(where, f"cannot read {shown}: {exc.strerror or exc}") from None
    finally:
        os.close(fd)
