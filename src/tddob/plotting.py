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
    """(bin centres [s], max of x per bin of ``bin_s`` seconds), empty bins left out."""
    idx = np.floor(np.asarray(t) / bin_s).astype(int)
    n = int(idx[-1]) + 1
    env = np.full(n, np.nan)
    np.fmax.at(env, idx, x)
    keep = np.isfinite(env)
    return ((np.arange(n) + 0.5) * bin_s)[keep], env[keep]
