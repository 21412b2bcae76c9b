"""Workspace-wide stability: the alpha x configuration map over sampled poses.

:func:`tddob.analysis.stability_map` sweeps two loop parameters at one configuration;
the TDE condition and the STD DOB's damping condition depend on M(q), so a loop stable at
the paper's goal may not be at another pose. :func:`workspace_map` samples poses within
the joint limits (a seeded Latin hypercube; unlimited joints over [-pi, pi]) and, for
each scale alpha of M̂, linearises the loop at every pose (gravity linearised or
compensated, viscous friction): the share of poses at which it is stable, per alpha, and
where it is not (the unstable poses and the joints whose coordinate drives the growth,
by rank correlation).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from tddob import _validate as val
from tddob.analysis.loops import LinearPlant, closed_loop, eigen_summary

__all__ = ["WorkspaceMap", "workspace_map", "sample_poses"]


def sample_poses(robot: Any, n: int, *, seed: int = 0, margin: float = 0.05) -> np.ndarray:
    """(n, nv) joint coordinates, a Latin hypercube within the limits shrunk by ``margin``
    (a fraction of each range at each end); unlimited joints over [-pi, pi]."""
    from scipy.stats import qmc

    n = val.positive_int("n", n)
    if not 0 <= margin < 0.5:
        from tddob.errors import ConfigError

        raise ConfigError(f"margin: expected a fraction in [0, 0.5), got {margin!r}")
    lo, hi = robot.position_limits
    lo = np.where(np.isfinite(lo), lo, -np.pi)
    hi = np.where(np.isfinite(hi), hi, np.pi)
    span = hi - lo
    U = qmc.LatinHypercube(d=robot.nv, seed=seed).random(n)
    return np.asarray(lo + span * (margin + (1 - 2 * margin) * U))


@dataclass(frozen=True)
class WorkspaceMap:
    """rho over (alpha, pose): arrays (n_alpha, n_poses).

    Attributes:
        alpha: (A,) scales of M̂.  poses: (P, nv) joint coordinates.
        rho, growth: (A, P).  stable: (A, P) rho < 1.
        joint_names, label: the arm's joints and the loop.
    """

    alpha: np.ndarray
    poses: np.ndarray
    rho: np.ndarray
    growth: np.ndarray
    stable: np.ndarray
    joint_names: list[str]
    label: str

    @property
    def share_stable(self) -> np.ndarray:
        """(A,) the share of poses at which the loop is stable, per alpha."""
        return np.asarray(np.mean(self.stable, axis=1))

    def nominal(self) -> int:
        """The row of alpha nearest 1."""
        return int(np.argmin(np.abs(np.log(self.alpha))))

    def summary(self) -> dict[str, Any]:
        """JSON-ready: share stable per alpha, the alphas stable at every pose, and at the
        alpha nearest 1 the unstable poses (worst first, up to 10) and the joints that
        drive the growth (Spearman with the growth over the poses)."""
        from tddob.analysis.uncertain import sensitivity

        k = self.nominal()
        bad = np.flatnonzero(~self.stable[k])
        worst = bad[np.argsort(-self.growth[k, bad])][:10]
        everywhere = self.alpha[np.all(self.stable, axis=1)]
        return {
            "label": self.label, "n_poses": int(self.poses.shape[0]),
            "alpha": self.alpha.tolist(), "share_stable": self.share_stable.tolist(),
            "alpha_stable_everywhere": ([float(everywhere.min()), float(everywhere.max())]
                                        if everywhere.size else None),
            "nominal_alpha": float(self.alpha[k]),
            "nominal_share_stable": float(self.share_stable[k]),
            "unstable_poses": [{"q": self.poses[i].tolist(), "rho": float(self.rho[k, i]),
                                "growth": float(self.growth[k, i])} for i in worst],
            "drivers": sensitivity(self.poses, list(self.joint_names), self.growth[k])[:3],
        }

    def plot(self, path: str | Path | None = None) -> Any:
        """(a) the share of stable poses against alpha; (b) the poses over the two joints
        that drive the growth most, at the alpha nearest 1 (red: unstable)."""
        from tddob.plotting import save, subplots

        fig, axes = subplots(1, 2, size=(11, 4.2))
        ax = axes[0, 0]
        ax.plot(self.alpha, 100 * self.share_stable, "C0.-")
        ax.set_xlabel("alpha (M̂ scale)")
        ax.set_ylabel(f"stable poses [%] of {self.poses.shape[0]}")
        ax.set_ylim(-3, 103)
        ax.grid(alpha=0.3)
        ax.set_title(f"(a) {self.label}: share of the workspace stable", fontsize=9)
        ax = axes[0, 1]
        s = self.summary()
        names = [d["parameter"] for d in s["drivers"][:2]]
        names += [n for n in self.joint_names if n not in names][:2 - len(names)]
        k = self.nominal()
        i, j = (list(self.joint_names).index(n) for n in names[:2])
        ok = self.stable[k]
        ax.scatter(self.poses[ok, i], self.poses[ok, j], s=12, c="C0", label="stable")
        ax.scatter(self.poses[~ok, i], self.poses[~ok, j], s=16, c="C3", marker="x",
                   label="unstable")
        ax.set_xlabel(f"{names[0]} [rad]")
        ax.set_ylabel(f"{names[1]} [rad]")
        ax.legend(fontsize=7)
        ax.set_title(f"(b) where, at alpha = {self.alpha[k]:.3g} "
                     f"({100 * self.share_stable[k]:.0f} % stable)", fontsize=9)
        return save(fig, None if path is None else Path(path))


def workspace_map(robot: Any, spec: Any, *, alpha: Any = (1.0,), n_poses: int = 64,
                  seed: int = 0, poses: Any = None, viscous: Any = 0.0,
                  gravity: str = "linearised", margin: float = 0.05) -> WorkspaceMap:
    """The loop's stability over sampled poses, for each scale alpha of M̂ (see module).

    Args:
        robot: the Robot; spec: a LoopSpec (or a controller) with the nominal M̂.
        alpha: scales of M̂; n_poses, seed, margin: :func:`sample_poses` (or ``poses``
            (P, nv) given).
        viscous, gravity: as :meth:`LinearPlant.from_robot`.
    """
    from tddob.analysis.spec import LoopSpec, spec_from

    if not isinstance(spec, LoopSpec):
        spec = spec_from(spec)
    a = val.finite_array("alpha", np.atleast_1d(np.asarray(alpha, dtype=float)))
    if a.ndim != 1 or np.any(a <= 0):
        from tddob.errors import ConfigError

        raise ConfigError(f"alpha: expected scales > 0, got {a.tolist()}")
    P = (sample_poses(robot, n_poses, seed=seed, margin=margin) if poses is None
         else val.finite_array("poses", np.atleast_2d(poses)))
    if P.shape[1] != robot.nv:
        from tddob.errors import ShapeError

        raise ShapeError(f"poses: expected (P, {robot.nv}) joint coordinates, got {P.shape}")
    rho = np.empty((a.size, P.shape[0]))
    growth = np.empty_like(rho)
    Mhat0 = spec.Mhat
    for p, q in enumerate(P):
        plant = LinearPlant.from_robot(robot, q, viscous=viscous, gravity=gravity)
        for i, al in enumerate(a):
            s = spec if Mhat0 is None else replace(spec, Mhat=al * Mhat0)
            A, _ = closed_loop(s, plant)
            _, rho[i, p], growth[i, p], _ = eigen_summary(A, s.T)
    return WorkspaceMap(alpha=a, poses=P, rho=rho, growth=growth, stable=rho < 1.0,
                        joint_names=list(robot.joint_names),
                        label=f"{spec.label} on {robot.name}")
