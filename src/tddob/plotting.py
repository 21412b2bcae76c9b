"""Figure helpers: every figure tddob writes (the report, the studies, compare) uses these.

Matplotlib is imported lazily (``import tddob`` stays light), figures are built without
pyplot (no global state, safe in threads and headless), and written atomically.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["subplots", "save", "bin_max"]


def subplots(nrows: int = 1, ncols: int = 2, size: tuple[float, float] = (10, 3.6)) -> Any:
    """(Figure, axes (nrows, ncols)) with a constrained layout, without pyplot."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, layout="constrained")
    return fig, fig.subplots(nrows, ncols, squeeze=False)


def save(fig: Any, path: Path | None) -> Any:
    """Write ``fig`` to ``path`` atomically and return the path; without a path, the Figure."""
    from tddob.io import atomic_path

    if path is None:
        return fig
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    return path


def bin_max(t: np.ndarray, x: np.ndarray, bin_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(bin centres [s], max of x per bin of ``bin_s`` seconds), empty bins left out.

    Bins are [k bin_s, (k + 1) bin_s). A last bin that the samples cover for less than half
    its width (e.g. the single sample at t = 5.0 s of a 5 s run) is merged into the bin
    before it when that one holds samples, as numpy.histogram closes its last bin: a max
    over a few samples would read as a sudden drop at the end of an envelope. A last bin
    covered for half its width or more stays, centred on the part the samples cover.
    """
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    if t.size == 0:
        return np.zeros(0), np.zeros(0)
    idx = np.floor(t / bin_s).astype(int)
    first, last = int(idx[0]), int(idx[-1])
    covered = float(t[-1]) - last * bin_s
    if last > first and covered < 0.5 * bin_s and np.any(idx == last - 1):
        idx[idx == last] = last - 1
        last -= 1
        covered = bin_s
    n = last + 1
    env = np.full(n, np.nan)
    np.fmax.at(env, idx, x)
    centres = (np.arange(n) + 0.5) * bin_s
    if covered < bin_s:
        centres[last] = last * bin_s + 0.5 * covered
    keep = np.isfinite(env)
    return centres[keep], env[keep]
