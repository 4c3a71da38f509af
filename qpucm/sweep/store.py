"""The result table of a sweep: a Parquet dataset, one immutable file per write.

``DIR/runs/part-*.parquet`` holds the rows (one per run, see :mod:`qpucm.sweep.execute`).
Each file is written to a hidden temporary name, fsynced, then renamed, so a crash leaves
either the whole file or none (a stale hidden ``.tmp`` is never read). Files are never
modified: new runs add files, :meth:`ResultStore.compact` merges them into one new file
before deleting the old ones, and a reader keeps the first row of a hash, so even a crash
in the middle of a compaction loses nothing and duplicates nothing.

Any Parquet reader can query the folder (``duckdb``: ``SELECT * FROM
read_parquet('DIR/runs/*.parquet', union_by_name=true)``; pandas: :func:`read_results`).
"""

from __future__ import annotations

import io
import itertools
import os
import time
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from qpucm.io import atomic_write_bytes
from qpucm.sweep.execute import HASH

if TYPE_CHECKING:
    import pandas as pd
    import pyarrow as pa

_counter = itertools.count()


class ResultStore:
    """The Parquet dataset of one result folder.

    Args:
        folder: the result folder (created on the first write).
    """

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)
        self.runs = self.folder / "runs"

    def parts(self) -> list[Path]:
        return sorted(self.runs.glob("part-*.parquet")) if self.runs.is_dir() else []

    def hashes(self) -> set[str]:
        """The configuration hashes already stored."""
        import pyarrow.parquet as pq

        out: set[str] = set()
        for part in self.parts():
            out.update(pq.read_table(part, columns=[HASH]).column(HASH).to_pylist())
        return out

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
        import pyarrow.parquet as pq

        tables = [pq.read_table(p) for p in self.parts()]
        if not tables:
            return pa.table({HASH: pa.array([], pa.string())})
        table = pa.concat_tables(tables, promote_options="permissive")
        keep = _first_of_each(table.column(HASH).to_pylist())
        table = table.take(pa.array(keep, pa.int64()))
        if hashes is not None:
            table = table.filter(pc.is_in(table.column(HASH), pa.array(list(hashes), pa.string())))
        return table

    def compact(self) -> Path | None:
        """Merge every file into one (no-op for fewer than 2); returns the new file."""
        old = self.parts()
        if len(old) < 2:
            return None
        new = self._write(self.read())
        for p in old:
            p.unlink()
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
        return [json.loads(p.read_text("utf-8")) for p in files]

    def size_bytes(self) -> int:
        return sum(p.stat().st_size for p in self.parts())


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
