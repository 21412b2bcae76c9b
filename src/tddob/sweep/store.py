"""The sweep store: a folder of Parquet part files, one row per case, and a manifest.

Layout::

    STORE/
      manifest.json            format, the sweeps run into it, the part files and their rows
      parts/part-000001-<token>.parquet
      parts/part-000002-<token>.parquet
      .lock                    held (flock) while a sweep writes

Every part is written to a hidden temporary name in ``parts/`` and renamed into place
(:func:`tddob.io.atomic_path`), then the manifest is rewritten the same way. So a
process killed at any instant leaves complete parts and at worst a stale manifest and a
hidden temporary: opening the store for writing removes the temporaries and adopts any
part the manifest does not list yet. The parts are the truth: which cases are done is
read from their ``case_id`` columns, so resuming never runs a finished case twice.

Parts heal: every open (for writing, and for reading: ``--summary``) checks each part
whatever the manifest says (its SHA-256 against the manifest's, a complete read, a
``case_id`` column, the row count); a damaged, truncated, zeroed or garbage part is set
aside as ``*.damaged`` with a one-line warning, so its cases count as not done and run
again on resume.

Reading concatenates the parts (pandas, since the columns of different robots differ:
a column missing from a part is NaN there); a case found in more than one part (only
possible when two sweeps raced on one store without the lock) is kept once, the last
written.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
import secrets
import time
import warnings
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from tddob import _input as inp
from tddob.errors import ConfigError, DependencyMissingError
from tddob.io import atomic_path, write_json

__all__ = ["SweepStore", "read_store", "STORE_FORMAT", "StoreWarning"]


class StoreWarning(UserWarning):
    """A store healed itself: a damaged part was set aside (its cases run again)."""

STORE_FORMAT = 1
#: the largest part file read [bytes] (a part holds one batch of rows)
MAX_PART_BYTES = 512 * 1024**2
#: the manifest's declared schema (other keys are kept, unchecked: notes a user adds)
MANIFEST_SCHEMA = inp.Table({
    "format": inp.Int(STORE_FORMAT, STORE_FORMAT),
    "sweeps": inp.ListOf(inp.Table({"name": inp.Str(), "case_ids": inp.ListOf(inp.Str()),
                                    "axes": inp.ListOf(inp.Str()),
                                    "n_cases": inp.Int(0), "batch_size": inp.Int(1)},
                                   extra=inp.Any_())),
    "parts": inp.ListOf(inp.Table({"file": inp.Str(nonempty=True), "rows": inp.Int(0),
                                   "written": inp.AnyOf(inp.Null(), inp.Str()),
                                   "sha256": inp.AnyOf(inp.Null(), inp.Str())},
                                  required=("file",), extra=inp.Any_())),
    "rows": inp.Int(0), "updated": inp.Str(),
}, extra=inp.Any_())
_PART = re.compile(r"^part-(\d{6,})-[0-9a-f]+\.parquet$")


def _pyarrow() -> tuple[Any, Any]:
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError as e:
        raise DependencyMissingError("the sweep store needs pyarrow (pip install "
                                     "'tddob[dask]' or 'tddob[tables]')") from e
    return pa, pq


def _column_values(rows: Sequence[Mapping[str, Any]], name: str) -> list[Any]:
    vals = [r.get(name) for r in rows]
    kinds = {type(v) for v in vals if v is not None}
    if len(kinds) <= 1 or kinds <= {int, float}:
        if kinds == {int, float}:
            return [None if v is None else float(v) for v in vals]
        return vals
    # mixed types in one column (a scalar here, a per-joint list there): text for all
    return [None if v is None else v if isinstance(v, str) else json.dumps(v) for v in vals]


def rows_to_table(rows: Sequence[Mapping[str, Any]]) -> Any:
    """A pyarrow Table of row dicts (columns in first-seen order; NaN kept as NaN)."""
    pa, _ = _pyarrow()
    names: dict[str, None] = {}
    for r in rows:
        for k in r:
            names.setdefault(k, None)
    arrays = {}
    for n in names:
        vals = _column_values(rows, n)
        if all(v is None for v in vals):
            arrays[n] = pa.array(vals, type=pa.null())
        else:
            arrays[n] = pa.array(vals, from_pandas=False)
    return pa.table(arrays)


class SweepStore:
    """A store folder (see the module docstring). Use :meth:`writer` to write.

    Args:
        path: the folder (created when written to).
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.parts_dir = self.path / "parts"
        self.manifest_path = self.path / "manifest.json"
        self._lock_fd: int | None = None

    # ------------------------------------------------------------------ reading
    def exists(self) -> bool:
        return self.manifest_path.is_file() or self.parts_dir.is_dir()

    def part_files(self) -> list[Path]:
        """The complete part files, in write order."""
        if not self.parts_dir.is_dir():
            return []
        found = []
        for p in self.parts_dir.iterdir():
            m = _PART.match(p.name)
            if m:
                found.append((int(m.group(1)), p.name, p))
        return [p for _, _, p in sorted(found)]

    def manifest(self) -> dict[str, Any]:
        """The manifest (an empty one for a new store), read by the one bounded reader
        (:mod:`tddob._input`) and checked against :data:`MANIFEST_SCHEMA`.

        Raises:
            ConfigError: one line naming the manifest: not a regular file, too large, not
                UTF-8 or JSON, too deep, or not the schema (a list, null, ``parts = 5``...).
        """
        if not os.path.lexists(self.manifest_path):
            return {"format": STORE_FORMAT, "sweeps": [], "parts": []}
        label = inp.label_of(self.manifest_path)
        m = inp.json_loads(inp.read_text(self.manifest_path, what="store manifest"), label)
        if not isinstance(m, dict):
            raise ConfigError(f"store: {label}: expected a table (a JSON object), got "
                              f"{inp.short(m)}")
        if m.get("format") != STORE_FORMAT:
            raise ConfigError(f"store: expected format {STORE_FORMAT}, got "
                              f"{inp.short(m.get('format'))} in {label}")
        try:
            inp.validate(MANIFEST_SCHEMA, m)
        except ConfigError as e:
            raise ConfigError(f"store: {label}: {e}") from None
        return dict(m)

    def done_ids(self) -> set[str]:
        """Case ids that have a row in some (healthy) part."""
        done: set[str] = set()
        for _, table in self.healthy_parts():
            done.update(table.column("case_id").to_pylist())
        return done

    def healthy_parts(self) -> list[tuple[Path, Any]]:
        """(path, pyarrow Table) of every part that reads completely and matches the manifest.

        A damaged part (unreadable, truncated, zeroed, garbage, no ``case_id`` column,
        another row count or checksum than the manifest records) is renamed to
        ``NAME.damaged`` (set aside, not deleted) with a one-line warning naming it.
        """
        _, pq = _pyarrow()
        try:
            listed = {e.get("file"): e for e in self.manifest().get("parts", [])}
        except ConfigError:  # an unreadable manifest: the parts alone decide
            listed = {}
        out = []
        for p in self.part_files():
            table, why = _read_part(pq, p, listed.get(p.name))
            if table is None:
                aside = p.with_name(p.name + ".damaged")
                with contextlib.suppress(FileNotFoundError):
                    p.rename(aside)
                warnings.warn(f"store: part {p} is damaged ({why}); set aside as {aside.name}, "
                              "its cases run again on resume", StoreWarning, stacklevel=2)
                continue
            out.append((p, table))
        return out

    def read(self, *, dedupe: bool = True) -> Any:
        """All rows as a pandas DataFrame (an empty one for an empty store)."""
        return read_store(self.path, dedupe=dedupe)

    # ------------------------------------------------------------------ writing
    @contextlib.contextmanager
    def writer(self) -> Iterator[SweepStore]:
        """Hold the store's lock, tidy it (temporaries, manifest), then yield it."""
        self.path.mkdir(parents=True, exist_ok=True)
        self.parts_dir.mkdir(exist_ok=True)
        self._lock()
        try:
            self._tidy()
            yield self
        finally:
            self._unlock()

    def _lock(self) -> None:
        try:
            import fcntl
        except ImportError:  # pragma: no cover - Windows: no lock
            return
        fd = os.open(self.path / ".lock", os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            raise ConfigError(f"store: {self.path} is being written by another sweep "
                              "(its lock is held); wait for it or use another --store") from None
        self._lock_fd = fd

    def _unlock(self) -> None:
        if self._lock_fd is not None:
            os.close(self._lock_fd)  # closing releases the flock
            self._lock_fd = None

    def _tidy(self) -> None:
        """Remove temporaries of killed writers; make the manifest list exactly the parts."""
        _, pq = _pyarrow()
        for p in self.parts_dir.iterdir():
            if p.name.startswith(".part-"):
                with contextlib.suppress(FileNotFoundError):
                    p.unlink()
        m = self.manifest()
        listed = {e["file"]: e for e in m.get("parts", [])}
        entries = []
        for p, table in self.healthy_parts():  # damaged parts are set aside here
            e = listed.get(p.name)
            if e is None:
                e = {"file": p.name, "rows": int(table.num_rows), "written": None,
                     "sha256": _sha256(p)}
            entries.append(e)
        if entries != m.get("parts", []) or not self.manifest_path.is_file():
            m["parts"] = entries
            self._write_manifest(m)

    def _write_manifest(self, m: dict[str, Any]) -> None:
        m["updated"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
        m["rows"] = sum(int(e.get("rows", 0)) for e in m.get("parts", []))
        write_json(self.manifest_path, m)

    def record_sweep(self, info: Mapping[str, Any]) -> None:
        """Add (or update, by name) a sweep's description in the manifest."""
        m = self.manifest()
        sweeps = [s for s in m.get("sweeps", []) if s.get("name") != info.get("name")]
        sweeps.append(dict(info))
        m["sweeps"] = sweeps
        self._write_manifest(m)

    def write_part(self, rows: Sequence[Mapping[str, Any]]) -> Path:
        """Write rows as the next part (temporary name, fsync, rename), then the manifest."""
        _, pq = _pyarrow()
        if not rows:
            raise ConfigError("rows: expected at least one row to write")
        parts = self.part_files()
        seq = 1
        if parts:
            last = _PART.match(parts[-1].name)
            seq = int(last.group(1)) + 1 if last else len(parts) + 1
        path = self.parts_dir / f"part-{seq:06d}-{secrets.token_hex(4)}.parquet"
        table = rows_to_table(rows)
        with atomic_path(path) as tmp:
            pq.write_table(table, tmp)
            fd = os.open(tmp, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        m = self.manifest()
        m.setdefault("parts", []).append({"file": path.name, "rows": len(rows),
                                          "written": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                                          "sha256": _sha256(path)})
        self._write_manifest(m)
        return path


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _read_part(pq: Any, path: Path, entry: Mapping[str, Any] | None) -> tuple[Any, str]:
    """(the part's Table, '') if it is sound, else (None, why it is not). The part is read
    once, by the bounded reader (a FIFO or a device named like a part is damaged)."""
    import pyarrow as pa

    try:
        raw = inp.read_bytes(path, what="store part", max_bytes=MAX_PART_BYTES)
    except ConfigError as e:
        return None, str(e).split(": ", 1)[-1]
    want = entry.get("sha256") if entry else None
    if want and hashlib.sha256(raw).hexdigest() != want:
        return None, "its SHA-256 differs from the manifest's"
    try:
        table = pq.read_table(pa.BufferReader(raw))
    except Exception as e:  # pyarrow raises ArrowInvalid, OSError, ... for a broken file
        return None, f"not a readable Parquet file: {type(e).__name__}"
    if "case_id" not in table.column_names:
        return None, "no case_id column"
    rows = entry.get("rows") if entry else None
    if isinstance(rows, int) and rows != table.num_rows:
        return None, f"{table.num_rows} rows, the manifest lists {rows}"
    return table, ""


def read_store(path: str | Path, *, dedupe: bool = True) -> Any:
    """The rows of a store as a pandas DataFrame (parts concatenated in write order).

    Args:
        path: the store folder.
        dedupe: keep one row per case_id (the last written).

    Raises:
        ConfigError: not a store.
    """
    _, pq = _pyarrow()
    import pandas as pd

    store = SweepStore(path)
    if not store.exists():
        raise ConfigError(f"store: {store.path} is not a sweep store (no manifest.json or "
                          "parts/)")
    frames = [table.to_pandas() for _, table in store.healthy_parts()]
    if not frames:
        return pd.DataFrame({"case_id": pd.Series([], dtype=object)})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)  # all-NA columns of some parts
        df = pd.concat(frames, ignore_index=True, sort=False)
    if dedupe:
        df = df.drop_duplicates(subset="case_id", keep="last").reset_index(drop=True)
    return df
