"""The result table of a sweep: a Parquet dataset, one immutable file per write.

``DIR/runs/part-*.parquet`` holds the rows (one per run, see :mod:`qpucm.sweep.execute`).
Each file is written to a hidden temporary name, fsynced, then renamed, so a crash leaves
either the whole file or none (a stale hidden ``.tmp`` is never read). Files are never
modified: new runs add files, :meth:`ResultStore.compact` merges them into one new file
before deleting the old ones, and a reader keeps the first row of a hash, so even a crash
in the middle of a compaction loses nothing and duplicates nothing.

A file that cannot be read (cut short by a copy, damaged, not Parquet) is moved aside
to ``DIR/runs/corrupt/``, never deleted, with one warning line: its rows count as not stored,
so the next sweep runs them again, and every reader works on the files left.

One sweep at a time writes a folder: :meth:`ResultStore.lock` holds ``DIR/.sweep.lock``
(``flock``, released by the system when the process ends, even killed) for the sweep's
lifetime, and a second sweep is refused (:class:`FolderBusy`).

Any Parquet reader can query the folder (``duckdb``: ``SELECT * FROM
read_parquet('DIR/runs/*.parquet', union_by_name=true)``; pandas: :func:`read_results`).
"""

from __future__ import annotations

import io
import itertools
import os
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

from qpucm.exceptions import FolderBusy
from qpucm.io import atomic_write_bytes
from qpucm.sweep.execute import HASH

if TYPE_CHECKING:
    import pandas as pd
    import pyarrow as pa

_counter = itertools.count()

#: The lock file of a result folder, held by the sweep writing it.
LOCK_NAME = ".sweep.lock"
#: Where unreadable part files are moved (under ``DIR/runs``).
CORRUPT = "corrupt"
#: Listings of the files a reader takes while a compaction removes files under it.
READ_TRIES = 3


def warn_stderr(message: str) -> None:
    """The default warning sink: one line on stderr."""
    print(f"qpucm: warning: {message}", file=sys.stderr, flush=True)


class ResultStore:
    """The Parquet dataset of one result folder.

    Args:
        folder: the result folder (created on the first write).
        warn: called with one line for each unreadable file moved aside (default: stderr).
    """

    def __init__(self, folder: str | Path, warn: Callable[[str], None] | None = None) -> None:
        self.folder = Path(folder)
        self.runs = self.folder / "runs"
        self.warn = warn or warn_stderr
        #: The unreadable files moved aside by this object (their new paths).
        self.moved_aside: list[Path] = []

    def parts(self) -> list[Path]:
        return sorted(self.runs.glob("part-*.parquet")) if self.runs.is_dir() else []

    def hashes(self) -> set[str]:
        """The configuration hashes already stored (in the readable files)."""
        out: set[str] = set()
        for _, table in self._tables():
            out.update(table.column(HASH).to_pylist())
        return out

    def _tables(self) -> list[tuple[Path, pa.Table]]:
        """(path, table) of every readable file; the others are moved aside."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        for _ in range(READ_TRIES):
            out, vanished = [], False
            for part in self.parts():
                try:
                    table = pq.read_table(part)
                    if HASH not in table.column_names:
                        raise ValueError(f"no {HASH} column")
                except FileNotFoundError:  # compacted by a sweep meanwhile: list them again
                    vanished = True
                    continue
                except PermissionError:
                    raise
                except (OSError, ValueError, pa.ArrowException) as err:
                    self._move_aside(part, err)
                    continue
                out.append((part, table))
            if not vanished:
                break
        return out

    def _move_aside(self, part: Path, err: BaseException) -> None:
        """Move an unreadable file to ``runs/corrupt/`` (never delete it), with one line."""
        reason = " ".join(str(err).split()) or type(err).__name__
        reason = reason.replace(f"Could not open Parquet input source '{part}': ", "")
        reason = reason.replace(str(part), "the file")
        reason = reason if len(reason) <= 100 else reason[:97] + "..."
        folder = self.runs / CORRUPT
        dest = folder / part.name
        for i in itertools.count(1):
            if not dest.exists():
                break
            dest = folder / f"{part.stem}.{i}{part.suffix}"
        try:
            folder.mkdir(parents=True, exist_ok=True)
            os.replace(part, dest)
        except FileNotFoundError:  # another reader moved it first
            return
        except OSError as move_err:
            self.warn(
                f"{part} is unreadable (truncated? pyarrow: {reason}): skipped, could not move it "
                f"aside ({move_err.strerror or move_err}); its runs will be run again"
            )
            return
        self.moved_aside.append(dest)
        self.warn(
            f"{part} is unreadable (truncated? pyarrow: {reason}): moved to {dest}; "
            "its runs will be run again"
        )

    @contextmanager
    def lock(self) -> Iterator[Path]:
        """Hold the folder's lock (created with the folder) while writing it; raise
        :class:`FolderBusy` at once if another process holds it. The lock is an ``flock``
        on ``DIR/.sweep.lock`` (which keeps the holder's pid): the system releases it when
        its process ends, however it ends, so a crashed sweep never blocks the folder."""
        import fcntl

        self.folder.mkdir(parents=True, exist_ok=True)
        path = self.folder / LOCK_NAME
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                raise FolderBusy(
                    f"{self.folder} is being written by another sweep ({_holder(fd)}); "
                    "wait for it to end, or sweep into another folder"
                ) from None
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
            yield path
        finally:
            os.close(fd)  # releases the flock

    def append(self, rows: list[dict[str, Any]]) -> Path | None:
        """Write ``rows`` as one new file, atomically; returns its path (None if no rows)."""
        import pyarrow as pa

        if not rows:
            return None
        return self._write(pa.Table.from_pylist(rows), compression="none")

    def _write(self, table: pa.Table, compression: str = "zstd") -> Path:
        """One new file; small ones uncompressed (zstd costs more than it saves there)."""
        import pyarrow.parquet as pq

        buf = io.BytesIO()
        pq.write_table(table, buf, compression=compression)
        name = f"part-{time.time_ns():020d}-{os.getpid()}-{next(_counter):06d}.parquet"
        path = self.runs / name
        atomic_write_bytes(path, buf.getvalue())
        return path

    def read(self, hashes: Iterable[str] | None = None) -> pa.Table:
        """Every stored row (the first of each hash), columns unified across files;
        only the rows of ``hashes`` when given."""
        import pyarrow as pa
        import pyarrow.compute as pc

        table = _merge([table for _, table in self._tables()])
        if hashes is not None:
            table = table.filter(pc.is_in(table.column(HASH), pa.array(list(hashes), pa.string())))
        return table

    def compact(self) -> Path | None:
        """Merge every readable file into one (no-op for fewer than 2); returns the new
        file. Only the files merged are deleted (an unreadable one is moved aside)."""
        read = self._tables()
        if len(read) < 2:
            return None
        new = self._write(_merge([table for _, table in read]))
        for p, _ in read:
            p.unlink(missing_ok=True)
        return new

    def log_session(self, info: dict[str, Any]) -> Path:
        """Keep what a sweep session did (``DIR/sessions/*.json``), atomically."""
        from qpucm.io import atomic_write_json

        path = self.folder / "sessions" / f"{time.time_ns():020d}-{os.getpid()}.json"
        atomic_write_json(path, info)
        return path

    def sessions(self) -> list[dict[str, Any]]:
        import json

        folder = self.folder / "sessions"
        files = sorted(folder.glob("*.json")) if folder.is_dir() else []
        out = []
        for p in files:
            try:
                info = json.loads(p.read_text("utf-8"))
            except (OSError, ValueError):  # a damaged log costs its session's line only
                continue
            if isinstance(info, dict):
                out.append(info)
        return out

    def size_bytes(self) -> int:
        return sum(p.stat().st_size for p in self.parts())


def _holder(fd: int) -> str:
    """ "pid N" of the lock's holder, read from the lock file (which the holder writes just
    after taking the lock: a short wait covers that moment)."""
    deadline = time.monotonic() + 0.5
    while True:
        text = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
        if text.isdigit() and (_alive(int(text)) or time.monotonic() > deadline):
            return f"pid {text}"
        if time.monotonic() > deadline:
            return "pid unknown"
        time.sleep(0.02)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _merge(tables: list[pa.Table]) -> pa.Table:
    """One table of ``tables`` (columns unified), the first row of each hash only."""
    import pyarrow as pa

    if not tables:
        return pa.table({HASH: pa.array([], pa.string())})
    table = pa.concat_tables(tables, promote_options="permissive")
    return table.take(pa.array(_first_of_each(table.column(HASH).to_pylist()), pa.int64()))


def _first_of_each(hashes: list[str]) -> list[int]:
    seen: set[str] = set()
    keep = []
    for i, h in enumerate(hashes):
        if h not in seen:
            seen.add(h)
            keep.append(i)
    return keep


def read_results(*folders: str | Path) -> pd.DataFrame:
    """The rows of one or more result folders as one pandas DataFrame (a column
    ``run.folder`` says where each came from): a query across studies."""
    import pandas as pd

    frames = []
    for folder in folders:
        df = ResultStore(folder).read().to_pandas()
        df["run.folder"] = str(folder)
        frames.append(df)
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()
