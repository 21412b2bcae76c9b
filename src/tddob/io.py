"""Atomic file output: every file tddob writes goes to a temporary name, then is renamed.

An interrupted run therefore leaves either the old file or the new one, never a partial
one (``os.replace`` is atomic on POSIX and Windows within one folder).

Permissions: ``tempfile.mkstemp`` creates its file with mode 0600; before the rename the
file gets the mode an ordinary ``open(path, "w")`` would have given it, 0666 minus the
process umask (so results are as readable to the group as any other file the user writes).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

__all__ = ["atomic_path", "write_text", "write_bytes", "write_json", "current_umask",
           "toml_module", "progress_bar"]

_UMASK_LOCK = threading.Lock()


def current_umask() -> int:
    """The process umask, read without changing it where the OS allows (Linux /proc)."""
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    with _UMASK_LOCK:  # elsewhere: set and restore (a brief window, serialised here)
        mask = os.umask(0o077)
        os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path: str | Path, *, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success rename it onto ``path``.

    The temporary keeps ``path``'s suffix (or ``suffix``) so that writers that look at
    the extension (matplotlib, numpy) do the right thing. On an exception the temporary
    is removed and ``path`` is left as it was.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix or path.suffix or ".tmp",
                               dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        os.chmod(tmp_path, 0o666 & ~current_umask())
        os.replace(tmp_path, path)
    except BaseException as e:
        with contextlib.suppress(FileNotFoundError):
            tmp_path.unlink()
        if isinstance(e, OSError) and e.errno is not None and \
                (e.filename is None or str(e.filename) == str(tmp_path)):
            # "File too large", "No space left on device": name the file meant, not the
            # hidden temporary (or nothing)
            raise OSError(e.errno, e.strerror or str(e), str(path)) from e
        raise


def write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (fsync'd before the rename)."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
    return Path(path)


def write_text(path: str | Path, text: str) -> Path:
    """Write UTF-8 ``text`` to ``path`` atomically."""
    return write_bytes(path, text.encode("utf-8"))


def write_json(path: str | Path, obj: Any, *, indent: int = 2) -> Path:
    """Write ``obj`` as JSON to ``path`` atomically (NaN/inf refused: they are not JSON)."""
    return write_text(path, json.dumps(obj, indent=indent, allow_nan=False, sort_keys=False) + "\n")


def json_ready(obj: Any) -> Any:
    """``obj`` with JSON's types only: dict keys as str, tuples / arrays as lists, numpy
    scalars as Python numbers, and NaN / inf as None (JSON has no non-finite numbers)."""
    tp = type(obj)  # the common leaves first, by their exact type
    if tp is float:
        return obj if math.isfinite(obj) else None
    if tp is str or tp is int or tp is bool or obj is None:
        return obj
    import numpy as np

    if isinstance(obj, dict):
        return {str(k): json_ready(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_ready(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_ready(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    return obj


def tqdm_class() -> Any:
    """tqdm's progress bar class: the notebook widget (``tqdm.auto``) where ipywidgets is
    installed, else the plain text bar (``tqdm.auto`` without ipywidgets warns in every
    notebook, even for a disabled bar)."""
    import importlib.util

    if importlib.util.find_spec("ipywidgets") is not None:
        from tqdm.auto import tqdm
    else:
        from tqdm.std import tqdm
    return tqdm


class _NoBar:
    def update(self, n: int) -> None:
        pass

    def close(self) -> None:
        pass


def progress_bar(total: int, enabled: bool, desc: str) -> Any:
    """A tqdm bar over ``total`` runs, or one that shows nothing when ``enabled`` is False."""
    if not enabled:
        return _NoBar()
    return tqdm_class()(total=total, desc=desc, unit="run", leave=False)


def toml_module(what: str) -> Any:
    """tomllib (or tomli on Python 3.10); ``what`` names the file in the error. Parsing
    goes through :func:`tddob._input.toml_loads` (bounded depth and integers)."""
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        try:
            import tomli as tomllib
        except ModuleNotFoundError as e:
            from tddob.errors import DependencyMissingError

            raise DependencyMissingError(f"reading a {what} on Python 3.10 needs tomli "
                                         "(pip install 'tddob[dask]' or pip install tomli)"
                                         ) from e
    return tomllib
