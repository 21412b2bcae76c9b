"""Constant inertia estimates M̂ and the stability condition of time-delay estimation.

The controllers get one constant, symmetric positive-definite M̂ (nv, nv); this module
makes it from a Robot and checks it.

``constant_part`` generalises the paper's "excluding terms associated with joint
variables" (eq. 24): it is the mean of M(q) over the configuration torus (revolute and
continuous joints over a full turn, prismatic joints over their limits). It is computed
*exactly* by a tensor-product quadrature: every entry of M(q) is a trigonometric
polynomial of degree at most 2 in each revolute angle (joint k's rotation enters the
inertia of the bodies beyond it twice, as R_k(.)R_k^T) and a polynomial of degree at most
2 in each prismatic displacement (a lever arm squared). A uniform 3-point rule per
revolute joint and 3-point Gauss-Legendre per prismatic joint integrates those exactly;
the first joint is skipped when it is revolute (rotating a fixed-base arm rigidly about
its first axis leaves M unchanged). The test suite checks exactness against a 5-point
rule. Past ``max_points`` grid points it falls back to Monte-Carlo sampling (and says so).

``tde_condition`` checks the condition under which the causal TD DOB's time-delay
estimate converges for fast sampling: the spectral radius of I - M(q)^-1 M̂ below 1 over
the workspace. The eigenvalues of M(q)^-1 M̂ are those of the symmetric pencil
(M̂, M(q)): real and positive, so the radius is max_i |1 - lambda_i(q)|.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from tddob import _validate as val
from tddob.errors import ConfigError, ShapeError, UnknownNameError, closest_first

if TYPE_CHECKING:
    from tddob.model.robot import Robot

__all__ = [
    "constant_part", "at_configuration", "workspace_mean", "diagonal", "scaled",
    "user_matrix", "extract", "EXTRACTORS", "EXTRACTOR_PARAMS", "TdeReport", "tde_condition",
    "tde_conditions", "sample_bound",
    "tde_safe",
    "safe_alpha",
    "pencil_eigenvalues",
    "inspect_robot",
]


# ---------------------------------------------------------------------------- validation
def _robot(robot: Any) -> Robot:
    from tddob.model.robot import Robot

    if not isinstance(robot, Robot):
        raise ConfigError(f"robot: expected a tddob Robot, got {type(robot).__name__}")
    return robot


def _seed(seed: Any) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ConfigError(f"seed: expected an integer >= 0, got {seed!r}")
    return int(seed)


def _square(Mhat: Any) -> np.ndarray:
    M = val.finite_array("Mhat", Mhat)
    if M.ndim != 2 or M.shape[0] != M.shape[1] or M.shape[0] == 0:
        raise ShapeError(f"Mhat: expected a square (nv, nv) matrix, got shape {M.shape}")
    return M


# ---------------------------------------------------------------------------- extractors
def _quadrature_axes(robot: Robot, points: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per joint coordinate: (nodes, weights) of the exact rule (weights sum to 1)."""
    import pinocchio as pin

    lo, hi = robot.position_limits
    axes: list[tuple[np.ndarray, np.ndarray]] = []
    first = True
    for j in range(1, robot.model.njoints):
        jm = robot.model.joints[j]
        kind = jm.shortname()
        for k in range(jm.nv):
            i = jm.idx_v + k
            prismatic = "Prismatic" in kind or kind.startswith("JointModelP")
            if prismatic:
                if not (np.isfinite(lo[i]) and np.isfinite(hi[i])):
                    raise ConfigError(
                        f"robot: prismatic joint {robot.joint_names[j - 1]!r} has no finite "
                        "limits, so its mean inertia is undefined; give M̂ another way")
                x, w = np.polynomial.legendre.leggauss(points)
                axes.append((lo[i] + (x + 1.0) * 0.5 * (hi[i] - lo[i]), 0.5 * w))
            elif first and jm.nv == 1 and not isinstance(jm, pin.JointModelComposite):
                axes.append((np.zeros(1), np.ones(1)))  # M does not depend on the first angle
            else:
                axes.append((2.0 * np.pi * np.arange(points) / points,
                             np.full(points, 1.0 / points)))
            first = False
    return axes


def sample_bound(nv: int, cap: int) -> int:
    """How many configurations the sampled checks use by default on an ``nv``-joint arm.

    Each sample costs O(nv^3) (a CRBA plus a Cholesky/eigen-decomposition), so the
    default keeps the total at about ``4e8 / nv^3`` samples: ``cap`` up to ~27 (20000) or
    ~58 (2000) joints, never fewer than 100 (100 at 200 joints). Reports state the count.
    """
    return max(100, min(int(cap), int(SAMPLE_WORK / max(int(nv), 1) ** 3)))


#: the sampled checks' default budget, in nv^3 units (see :func:`sample_bound`)
SAMPLE_WORK = 4e8


def constant_part(robot: Robot, *, points: int = 3, max_points: int = 500_000,
                  n_samples: int | None = None, seed: int = 0) -> np.ndarray:
    """The configuration-independent part of M(q): its mean over the configuration torus.

    Exact (see the module docstring) with the default 3 nodes per joint; on two_link it
    is the paper's eq. (24). Returns (nv, nv) SPD [kg m^2].

    Args:
        points: nodes per joint (>= 3 for exactness).
        max_points: past this many grid points, fall back to ``n_samples`` Monte-Carlo
            samples of the grid (not exact; the fallback is rare: 13+ joints).
        n_samples: the fallback's sample count; None: ``sample_bound(nv, 20000)``
            (20000 up to 27 joints, 500 at 200: a Monte-Carlo error of a few percent).
    """
    robot = _robot(robot)
    points = val.bounded_int("points", points, 64)
    if points < 3:
        raise ConfigError(f"points: expected >= 3 nodes per joint (exactness), got {points}")
    max_points = val.positive_int("max_points", max_points)
    n_samples = (max(500, sample_bound(robot.nv, 20_000)) if n_samples is None
                 else val.bounded_int("n_samples", n_samples, 10**7))
    seed = _seed(seed)
    axes = _quadrature_axes(robot, points)
    total = math.prod(len(a[0]) for a in axes)
    acc = np.zeros((robot.nv, robot.nv))
    if total <= max_points:
        node_lists = [a[0] for a in axes]
        weight_lists = [a[1] for a in axes]
        for idx in itertools.product(*(range(len(n)) for n in node_lists)):
            theta = np.array([node_lists[d][i] for d, i in enumerate(idx)])
            w = math.prod(weight_lists[d][i] for d, i in enumerate(idx))
            acc += w * robot.mass_matrix(robot.configuration(theta))
    else:
        rng = np.random.default_rng(seed)
        # one draw per joint for all samples at once (a draw per joint per sample made
        # a 200-joint arm take minutes)
        thetas = np.column_stack([n[rng.choice(len(n), size=n_samples, p=w)] if len(n) > 1
                                  else np.full(n_samples, n[0]) for n, w in axes])
        for theta in thetas:
            acc += robot.mass_matrix(robot.configuration(theta))
        acc /= n_samples
    return val.spd_matrix("constant_part", 0.5 * (acc + acc.T), robot.nv).copy()


def at_configuration(robot: Robot, q: Any = None) -> np.ndarray:
    """M(q) at one configuration (nq,) (default: the neutral one), as a constant M̂."""
    robot = _robot(robot)
    q = robot.neutral() if q is None else q
    return val.spd_matrix("at_configuration", robot.mass_matrix(q), robot.nv).copy()


def workspace_mean(robot: Robot, *, n: int = 256, seed: int = 0) -> np.ndarray:
    """The mean of M(q) over ``n`` configurations uniform inside the joint limits."""
    robot = _robot(robot)
    n = val.bounded_int("n", n, 10**7)
    rng = np.random.default_rng(_seed(seed))
    acc = np.zeros((robot.nv, robot.nv))
    for _ in range(n):
        acc += robot.mass_matrix(robot.random_configuration(rng))
    return val.spd_matrix("workspace_mean", acc / n, robot.nv).copy()


def diagonal(Mhat: Any) -> np.ndarray:
    """The diagonal part of an M̂ (decoupled joints)."""
    M = _square(Mhat)
    return val.spd_matrix("diagonal(Mhat)", np.diag(np.diag(M)), M.shape[0]).copy()


def scaled(Mhat: Any, alpha: float) -> np.ndarray:
    """alpha * M̂, alpha > 0."""
    alpha = val.positive_scalar("alpha", alpha)
    M = _square(Mhat)
    return val.spd_matrix("scaled(Mhat)", alpha * M, M.shape[0]).copy()


def user_matrix(M: Any, nv: int) -> np.ndarray:
    """A user-given M̂, checked: shape (nv, nv), finite, symmetric, positive definite."""
    return val.spd_matrix("Mhat", M, val.positive_int("nv", nv)).copy()


EXTRACTORS: dict[str, Callable[..., np.ndarray]] = {
    "constant_part": lambda robot, **kw: constant_part(robot, **kw),
    "neutral": lambda robot, **kw: at_configuration(robot, kw.get("q")),
    "workspace_mean": lambda robot, **kw: workspace_mean(robot, **kw),
    "diagonal": lambda robot, **kw: diagonal(constant_part(robot, **kw)),
}

#: the keyword arguments each extractor takes (``extract`` refuses others)
EXTRACTOR_PARAMS: dict[str, tuple[str, ...]] = {
    "constant_part": ("points", "max_points", "n_samples", "seed"),
    "neutral": ("q",),
    "workspace_mean": ("n", "seed"),
    "diagonal": ("points", "max_points", "n_samples", "seed"),
}


def extract(name: str, robot: Robot, **kwargs: Any) -> np.ndarray:
    """M̂ by extractor name (``EXTRACTORS``): constant_part, neutral, workspace_mean, diagonal."""
    fn = EXTRACTORS.get(name) if isinstance(name, str) else None
    if fn is None:
        raise UnknownNameError(
            f"extractor: unknown name {name!r}; known (closest first): "
            f"{', '.join(closest_first(str(name), EXTRACTORS))}")
    allowed = EXTRACTOR_PARAMS[name]
    unknown = sorted(set(kwargs) - set(allowed))
    if unknown:
        raise ConfigError(f"{unknown[0]}: not a parameter of extractor {name!r}; its "
                          f"parameters: {', '.join(allowed) or 'none'}")
    return fn(_robot(robot), **kwargs)


# ------------------------------------------------------------------------ TDE condition
def pencil_eigenvalues(M: np.ndarray, Mhat: np.ndarray) -> np.ndarray:
    """Eigenvalues of M^-1 M̂ (real, positive, ascending) via the Cholesky factor of M."""
    L = np.linalg.cholesky(M)
    Li = np.linalg.inv(L)
    S = Li @ Mhat @ Li.T
    return np.linalg.eigvalsh(0.5 * (S + S.T))


@dataclass(frozen=True)
class TdeReport:
    """The TDE condition over a set of configurations.

    Attributes:
        max_radius: max over q of rho(I - M(q)^-1 M̂) (must stay < 1).
        worst_q: the configuration (nq,) where it is largest.
        violation_fraction: fraction of the checked configurations with radius >= 1.
        satisfied: max_radius < 1.
        n: how many configurations were checked.
        grid_exact: True when the workspace was gridded (and the worst case refined)
            rather than sampled.
        lambda_min, lambda_max: extremes of the eigenvalues of M(q)^-1 M̂ over them.
    """

    max_radius: float
    worst_q: np.ndarray
    violation_fraction: float
    satisfied: bool
    n: int
    grid_exact: bool
    lambda_min: float
    lambda_max: float

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["worst_q"] = [float(x) for x in self.worst_q]
        return d


def _workspace_configs(robot: Robot, n: int, seed: int, grid: int | None) -> tuple[
        list[np.ndarray], bool]:
    """Configurations to check: a grid over the joints that M depends on, if small."""
    lo, hi = robot.position_limits
    lo = np.where(np.isfinite(lo), lo, -np.pi)
    hi = np.where(np.isfinite(hi), hi, np.pi)
    # M does not depend on the first joint if it is a single revolute dof
    free = list(range(1, robot.nv)) if robot.nv > 1 else [0]
    if grid is None:
        grid = {1: 2001, 2: 201}.get(len(free), 0)
    if grid and len(free) <= 2:
        mid = 0.5 * (lo + hi)
        configs = []
        for vals in itertools.product(*(np.linspace(lo[i], hi[i], grid) for i in free)):
            th = mid.copy()
            th[free] = vals
            configs.append(robot.configuration(th))
        return configs, True
    rng = np.random.default_rng(seed)
    return [robot.random_configuration(rng) for _ in range(n)], False


def tde_condition(robot: Robot, Mhat: Any, *, n: int | None = None, seed: int = 0,
                  grid: int | None = None) -> TdeReport:
    """The TDE stability condition rho(I - M(q)^-1 M̂) < 1 over the workspace.

    On arms whose M depends on at most two joints (two_link, double pendulums) the
    workspace (inside the joint limits) is gridded and the worst point refined by a
    bounded scalar search, which makes the worst case exact to the solver's tolerance;
    otherwise ``n`` configurations are sampled uniformly inside the limits (None:
    ``sample_bound(nv, 2000)``: 2000 up to 58 joints, 100 at 200; the report's ``n``
    says how many).
    """
    return tde_conditions(robot, [Mhat], n=n, seed=seed, grid=grid)[0]


def tde_conditions(robot: Robot, Mhats: Sequence[Any], *, n: int | None = None, seed: int = 0,
                   grid: int | None = None) -> list[TdeReport]:
    """:func:`tde_condition` of several M̂ over the same configurations (M(q) factored once)."""
    robot = _robot(robot)
    Mhs = [user_matrix(Mh, robot.nv) for Mh in Mhats]
    n = sample_bound(robot.nv, 2000) if n is None else val.bounded_int("n", n, 10**7)
    seed = _seed(seed)
    if grid is not None and (isinstance(grid, bool) or not isinstance(grid, (int, np.integer))
                             or grid < 0):
        raise ConfigError(f"grid: expected None or an integer >= 0 (0: sample), got {grid!r}")
    configs, gridded = _workspace_configs(robot, n, seed, grid)
    radii = np.empty((len(Mhs), len(configs)))
    lmin, lmax = np.full(len(Mhs), np.inf), np.full(len(Mhs), -np.inf)
    for k, q in enumerate(configs):
        Li = np.linalg.inv(np.linalg.cholesky(robot.mass_matrix(q)))  # once per q
        for m, Mh in enumerate(Mhs):
            S = Li @ Mh @ Li.T  # as pencil_eigenvalues, sharing the factor
            lam = np.linalg.eigvalsh(0.5 * (S + S.T))
            lmin[m], lmax[m] = min(lmin[m], lam[0]), max(lmax[m], lam[-1])
            radii[m, k] = max(abs(1.0 - lam[0]), abs(1.0 - lam[-1]))
    out = []
    for m, Mh in enumerate(Mhs):
        k = int(np.argmax(radii[m]))
        worst, worst_q, lo, hi = float(radii[m, k]), configs[k], lmin[m], lmax[m]
        if gridded and robot.nv == 2:
            worst, worst_q, lo, hi = _refine_1d(robot, Mh, worst_q, worst, lo, hi)
        out.append(TdeReport(max_radius=worst, worst_q=np.asarray(worst_q),
                             satisfied=worst < 1.0,
                             violation_fraction=float(np.mean(radii[m] >= 1.0)),
                             n=len(configs), grid_exact=gridded, lambda_min=float(lo),
                             lambda_max=float(hi)))
    return out


def _refine_1d(robot: Robot, Mh: np.ndarray, q: np.ndarray, r: float, lmin: float,
               lmax: float) -> tuple[float, np.ndarray, float, float]:
    from scipy.optimize import minimize_scalar

    lo, hi = robot.position_limits
    th = robot.coordinates(q)
    step = (min(hi[1], np.pi) - max(lo[1], -np.pi)) / 2000.0

    def radius(x: float) -> float:
        t = th.copy()
        t[1] = x
        lam = pencil_eigenvalues(robot.mass_matrix(robot.configuration(t)), Mh)
        return -max(abs(1.0 - lam[0]), abs(1.0 - lam[-1]))

    a = max(th[1] - step, lo[1] if np.isfinite(lo[1]) else -np.inf)
    b = min(th[1] + step, hi[1] if np.isfinite(hi[1]) else np.inf)
    if b > a:
        res = minimize_scalar(radius, bounds=(a, b), method="bounded",
                              options={"xatol": 1e-12})
        if -res.fun > r:
            t = th.copy()
            t[1] = res.x
            q = robot.configuration(t)
            lam = pencil_eigenvalues(robot.mass_matrix(q), Mh)
            r = float(-res.fun)
            lmin, lmax = min(lmin, lam[0]), max(lmax, lam[-1])
    return r, q, lmin, lmax


def tde_safe(source: Robot | TdeReport, Mhat: Any = None, *, margin: float = 0.1,
             side: str = "both", n: int | None = None, seed: int = 0,
             grid: int | None = None) -> float:
    """The largest alpha <= 1 such that alpha M̂ satisfies the TDE condition with ``margin``.

    The one route to alpha: from a Robot and its M̂ (the condition is checked at ``n``
    configurations, or on a ``grid``), or from a :class:`TdeReport` already computed
    (``tde_condition``; no new samples, ``Mhat`` not needed).

    With lambda the eigenvalues of M(q)^-1 M̂ over the checked configurations, alpha M̂
    has radius max(|1 - alpha lambda_max|, |1 - alpha lambda_min|). ``side="both"``
    asks radius <= 1 - margin, i.e. margin / lambda_min <= alpha <= (2 - margin) /
    lambda_max; ``side="upper"`` asks only alpha lambda_max <= 2 - margin (the side whose
    violation destabilises in the fast-sampling limit; a small alpha lambda_min slows the
    estimate's convergence, and at coarse T the one-sample delay can make that side
    unstable too: check the loop with ``tddob.analysis``). The answer is the upper end,
    capped at 1.

    Raises:
        ConfigError: no alpha exists (M(q) varies too much over the workspace for one
            constant M̂); the message gives the best achievable margin and its alpha.
    """
    if isinstance(source, TdeReport):
        return _alpha(source, margin=margin, side=side)
    if Mhat is None:
        raise ConfigError("Mhat: tde_safe(robot, Mhat) needs the M̂ to scale (or pass a "
                          "TdeReport from tde_condition)")
    return _alpha(tde_condition(source, Mhat, n=n, seed=seed, grid=grid),
                  margin=margin, side=side)


def safe_alpha(rep: TdeReport, *, margin: float = 0.1, side: str = "both") -> float:
    """Deprecated: ``tde_safe(rep)`` (the one route to alpha) gives the same number."""
    import warnings

    warnings.warn("inertia.safe_alpha(rep) is deprecated; use inertia.tde_safe(rep) (the same "
                  "alpha)", DeprecationWarning, stacklevel=2)
    return _alpha(rep, margin=margin, side=side)


def _alpha(rep: TdeReport, *, margin: float = 0.1, side: str = "both") -> float:
    if not isinstance(rep, TdeReport):
        raise ConfigError(f"rep: expected a TdeReport (tde_condition), got {type(rep).__name__}")
    margin = val.positive_scalar("margin", margin)
    if margin >= 1.0:
        raise ConfigError(f"margin: expected 0 < margin < 1, got {margin}")
    side = val.choice("side", side, ("both", "upper"))
    alpha = min(1.0, (2.0 - margin) / rep.lambda_max)
    if side == "both" and alpha * rep.lambda_min < margin - 1e-12:
        best = 2.0 * rep.lambda_min / (rep.lambda_min + rep.lambda_max)
        raise ConfigError(
            f"margin: no scale alpha <= 1 of M̂ meets the TDE condition with margin {margin} "
            f"(eigenvalues of M^-1 M̂ span [{rep.lambda_min:.3g}, {rep.lambda_max:.3g}]; best "
            f"margin {best:.3g} at alpha {2.0 / (rep.lambda_min + rep.lambda_max):.3g}; "
            "or use side='upper')")
    return float(alpha)


def inspect_robot(robot: Any, *, samples: int | None = None, seed: int = 0) -> dict[str, Any]:
    """The JSON-ready inspection of a Robot: ``robot.describe()`` plus, per extractor, M̂,
    its TDE condition and ``tde_safe``'s alpha on both sides (the keys of ``tddob inspect
    --json``, documented in the README).

    ``samples`` None: ``sample_bound(nv, 1000)`` (1000 up to 74 joints, 100 at
    200); M(q) is computed once per sampled configuration for all extractors.
    """
    out = robot.describe()
    n = sample_bound(robot.nv, 1000) if samples is None else samples
    extractors: dict[str, Any] = {}
    mats: dict[str, Any] = {}
    for name in EXTRACTORS:
        try:
            if name == "diagonal" and "constant_part" in mats:  # the same M̂, not recomputed
                mats[name] = diagonal(mats["constant_part"])
            else:
                mats[name] = extract(name, robot)
        except ConfigError as e:
            extractors[name] = {"error": str(e)}
    reps = tde_conditions(robot, list(mats.values()), n=n, seed=seed)
    for (name, M), rep in zip(mats.items(), reps, strict=True):
        entry: dict[str, Any] = {"Mhat": M.tolist(), "tde": rep.to_dict()}
        for side in ("both", "upper"):
            try:
                entry[f"tde_safe_alpha_{side}"] = tde_safe(rep, side=side)
            except ConfigError:
                entry[f"tde_safe_alpha_{side}"] = None
        extractors[name] = entry
    out["extractors"] = {name: extractors[name] for name in EXTRACTORS}
    return out
