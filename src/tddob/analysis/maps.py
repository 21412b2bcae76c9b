"""Stability maps: rho and the growth rate over a grid of two loop parameters."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from tddob import _validate as val
from tddob.analysis.loops import LinearPlant, LoopSpec, closed_loop, eigen_summary
from tddob.errors import ConfigError

__all__ = ["MAP_PARAMETERS", "StabilityMap", "stability_map", "with_parameter"]

#: parameters a map can sweep, with their units (alpha scales M̂; b sets the viscous friction)
MAP_PARAMETERS: dict[str, str] = {
    "T": "s", "K": "-", "Kp": "1/s^2", "Kd": "1/s", "alpha": "-", "b": "N m s/rad",
    "D": "N m s/rad", "g": "rad/s", "accel_cutoff": "rad/s",
}


def with_parameter(spec: LoopSpec, plant: LinearPlant, name: str, value: float,
                   Mhat0: np.ndarray | None = None) -> tuple[LoopSpec, LinearPlant]:
    """(spec, plant) with one map parameter set (``alpha``: M̂ = alpha * Mhat0)."""
    if name == "alpha":
        if Mhat0 is None:
            raise ConfigError(f"alpha: {spec.controller!r} has no M̂ to scale")
        return replace(spec, Mhat=val.positive_scalar("alpha", value) * Mhat0), plant
    if name == "b":
        return spec, plant.with_viscous(value)
    if name in ("T", "K", "Kp", "Kd", "D", "g", "accel_cutoff"):
        kw: dict[str, Any] = {name: value}
        return replace(spec, **kw), plant
    raise ConfigError(f"parameter: expected one of {', '.join(MAP_PARAMETERS)}; got {name!r}")


@dataclass(frozen=True)
class StabilityMap:
    """rho and growth on a grid: arrays (len(y), len(x)) (rows follow y).

    Attributes:
        x_name, y_name: parameter names (keys of ``MAP_PARAMETERS``).
        x, y: (nx,), (ny,) grid values.
        rho: (ny, nx) spectral radius.  growth: (ny, nx) ln(rho)/T [1/s].
        freq: (ny, nx) dominant frequency [Hz].  stable: (ny, nx) rho < 1.
        label: the loop (controller label and plant).
    """

    x_name: str
    y_name: str
    x: np.ndarray
    y: np.ndarray
    rho: np.ndarray
    growth: np.ndarray
    freq: np.ndarray
    stable: np.ndarray
    label: str

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (growth of -inf becomes None)."""
        def lst(a: np.ndarray) -> Any:
            return [[None if not np.isfinite(v) else float(v) for v in row] for row in a]
        return {"x_name": self.x_name, "y_name": self.y_name, "x": self.x.tolist(),
                "y": self.y.tolist(), "rho": lst(self.rho), "growth": lst(self.growth),
                "freq": lst(self.freq), "stable": self.stable.tolist(), "label": self.label,
                "stable_fraction": float(np.mean(self.stable))}

    def plot(self, path: str | Path | None = None, *, clip: float | None = None) -> Any:
        """Heat map of the growth rate with the stability boundary rho = 1 drawn.

        Colour: growth [1/s], a diverging map centred on 0 (symmetric-log scaled), clipped
        at ``clip`` (default: the 98th percentile of |growth|). Written atomically when
        ``path`` is given; returns the matplotlib Figure.
        """
        from matplotlib.colors import SymLogNorm

        from tddob.result import subplots

        g = np.where(np.isfinite(self.growth), self.growth, np.nan)
        lim = clip if clip is not None else float(np.nanpercentile(np.abs(g), 98)) or 1.0
        fig, ax = subplots(figsize=(6.4, 4.8), constrained_layout=True)
        norm = SymLogNorm(linthresh=max(lim * 1e-3, 1e-3), vmin=-lim, vmax=lim, base=10)
        X, Y = np.meshgrid(self.x, self.y)
        pc = ax.pcolormesh(X, Y, np.clip(g, -lim, lim), cmap="RdBu_r", norm=norm,
                           shading="nearest")
        fig.colorbar(pc, ax=ax, label="dominant growth rate ln(rho)/T [1/s]")
        if np.any(self.rho >= 1) and np.any(self.rho < 1) and min(self.rho.shape) >= 2:
            cs = ax.contour(X, Y, self.rho, levels=[1.0], colors="k", linewidths=1.5)
            ax.clabel(cs, fmt={1.0: "rho = 1"}, fontsize=8)
        for name, axis in (("x", ax.xaxis), ("y", ax.yaxis)):
            vals = getattr(self, name)
            if np.all(vals > 0) and vals.max() / vals.min() > 20:
                (ax.set_xscale if name == "x" else ax.set_yscale)("log")
            del axis
        ax.set_xlabel(f"{self.x_name} [{MAP_PARAMETERS[self.x_name]}]")
        ax.set_ylabel(f"{self.y_name} [{MAP_PARAMETERS[self.y_name]}]")
        ax.set_title(f"{self.label}\nred: grows, blue: decays; black: rho = 1", fontsize=9)
        if path is not None:
            from tddob.io import atomic_path

            with atomic_path(path) as tmp:
                fig.savefig(tmp, dpi=120)
        return fig


def stability_map(spec: Any, plant: LinearPlant, x: tuple[str, Sequence[float] | np.ndarray],
                  y: tuple[str, Sequence[float] | np.ndarray]) -> StabilityMap:
    """Linearise on every grid point of two parameters.

    Args:
        spec: a LoopSpec or a controller from ``tddob.controllers``.
        plant: the linear plant (``b`` sets its viscous friction on every joint).
        x, y: (name, values) with name in ``MAP_PARAMETERS``; values finite, >= 1 each.

    Returns:
        A :class:`StabilityMap`.
    """
    if not isinstance(spec, LoopSpec):
        from tddob.analysis.spec import spec_from

        spec = spec_from(spec)
    names = []
    grids = []
    for axis, (name, values) in (("x", x), ("y", y)):
        if name not in MAP_PARAMETERS:
            raise ConfigError(f"{axis}: expected a parameter among "
                              f"{', '.join(MAP_PARAMETERS)}; got {name!r}")
        arr = val.finite_array(f"{axis} values", values)
        if arr.ndim != 1 or arr.size < 1:
            raise ConfigError(f"{axis} values: expected a 1-D list of numbers, got shape "
                              f"{arr.shape}")
        names.append(name)
        grids.append(arr)
    if names[0] == names[1]:
        raise ConfigError(f"y: expected a parameter other than x ({names[0]!r})")
    Mhat0 = spec.Mhat
    shape = (grids[1].size, grids[0].size)
    rho, growth, freq = np.empty(shape), np.empty(shape), np.empty(shape)
    for i, yv in enumerate(grids[1]):
        s1, p1 = with_parameter(spec, plant, names[1], float(yv), Mhat0)
        for j, xv in enumerate(grids[0]):
            s2, p2 = with_parameter(s1, p1, names[0], float(xv), Mhat0)
            A, _ = closed_loop(s2, p2)
            _, rho[i, j], growth[i, j], freq[i, j] = eigen_summary(A, s2.T)
    return StabilityMap(names[0], names[1], grids[0], grids[1], rho, growth, freq,
                        rho < 1.0, f"{spec.label} on {plant.label or 'plant'}")
