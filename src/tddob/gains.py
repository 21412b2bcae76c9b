"""A gain rule for an arbitrary arm: per-joint natural frequency and damping ratio.

``gain_rule(robot_or_Mhat, T)`` returns per-joint ``Kp = omega^2``, ``Kd = 2 zeta omega``
(the error dynamics e'' + Kd e' + Kp e = 0 that PD and the TD DOB aim at, eq. 15-16), with
omega chosen per joint as the smallest of (see docs/larger_arms.md for the derivations):

* ``omega`` (the user's wish, default none);
* the **sampling bound** 2 pi / (N T): N samples per closed-loop period (N = 50);
* the **effort bound** sqrt(effort_fraction tau_max_i / (M̂_ii step_i)): a position error
  of ``step`` [rad] asks M̂_ii Kp_i step_i <= effort_fraction tau_max_i of the actuator,
  so a step of that size does not saturate (skipped where the URDF gives no limit).

Two controller families need more than that, and ``law`` selects them:

``law="tddob"`` (TD DOB, eq. 14): per pencil mode (M̂ x = lambda M(q) x, gamma = lambda for
  the M̂ the controller uses) the time-delay estimate's fast mode is
  z ~ (1 - gamma)(1 + Kd T) (``tddob.analysis.closed_forms.tddob_sensor_fast_growth``),
  so it decays only if Kd T < -ln(1 - gamma_min); and P(-1) < 0 asks
  gamma_max < 4 / (2 + Kd T). The rule caps Kd at ``margin`` times both bounds (then
  omega = Kd / (2 zeta), so zeta is kept).

``law="stddob"`` (STD DOB, eq. 17): tau_k = tau_{k-1} + K M̂ (Kd e' + Kp e) is a PI
  controller on the accumulated torque, (K M̂ / T)(Kd e + Kp int e): Kd acts as the
  proportional gain and Kp as the integral gain, and there is no derivative action.
  With fast sampling the loop m s^3 + b s^2 + (K m̂ Kd / T) s + K m̂ Kp / T is stable iff
  m Kp < b Kd (Routh; ``closed_forms.stddob_conditions`` shows it is exact at every T):
  only the plant's viscous friction b damps the fast pair s ~ +-j sqrt(K gamma Kd / T).
  A damping D -q̇ D outside the accumulator (the controller's ``D``, not in the paper)
  adds to b: the rule reads ``b = viscous + D`` and needs it > 0 on every joint (an
  estimate of the plant's viscous friction, the controller's D, or both), and sets
  one Kd for every joint (uniform gains keep the pencil modes apart, so the bound below is
  exact): the PD rule's smallest Kd, capped by the fast pair, K gamma_max Kd T <=
  ``stddob_fast`` (0.25: that pair at omega T <= 0.5, 8x inside the P(-1) limit of ~4); and
  Kp = margin sigma Kd with sigma = min over sampled q of lambda_min(M(q)^-1 diag(b))
  (:func:`viscous_ratio`; M̂ instead of M(q) without a Robot): every pencil mode's
  fast pair then decays (T -> 0 growth sigma/2 - x^T B x / 2 < 0).
  The returned ``omega`` / ``zeta`` are what Kp and Kd mean as numbers (sqrt(Kp),
  Kd / (2 sqrt(Kp))), as for every law; the fast pair's frequency sqrt(K lambda_max Kd /
  T) is ``info["fast_pair_omega"]``. The rule sets Kp and Kd only: K and D are inputs
  (the gains serve every k <= K with that D; ``info["serves"]`` says so).

``law="pd"`` is the plain rule (PD, and what the paper's practice uses for every
controller: the same Kp, Kd). The rule is checked with :func:`verify`: the exact
discrete closed loop (``tddob.analysis.linearize``) at sampled configurations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from tddob import _validate as val
from tddob.errors import ConfigError

if TYPE_CHECKING:
    from tddob.model.robot import Robot

__all__ = ["Gains", "gain_rule", "paper_gains", "verify", "LAWS", "workspace_pencil",
           "viscous_ratio"]

#: the rule's controller families
LAWS = ("pd", "tddob", "stddob")


@dataclass(frozen=True)
class Gains:
    """Per-joint PD gains and how the rule got them.

    Attributes:
        Kp: (nv,) [1/s^2].  Kd: (nv,) [1/s].
        omega: (nv,) sqrt(Kp) [rad/s], the natural frequency of e'' + Kd e' + Kp e = 0.
        zeta: (nv,) damping ratio Kd / (2 sqrt(Kp)).
        law: "pd", "tddob", "stddob" or "user" / "paper".
        T: the sampling time the rule used [s].
        bound: (nv,) which limit set each joint's gains ("user", "sampling", "effort",
            "tde_lower", "tde_upper", "stddob_fast", "pd").
        info: JSON-ready details (bounds per joint, pencil range, parameters).
    """

    Kp: np.ndarray
    Kd: np.ndarray
    omega: np.ndarray
    zeta: np.ndarray
    law: str = "pd"
    T: float | None = None
    bound: tuple[str, ...] = ()
    info: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        Kp = np.atleast_1d(np.asarray(self.Kp, dtype=float))
        nv = Kp.size
        s = object.__setattr__
        s(self, "Kp", val.joint_vector("Kp", Kp, nv, minimum=0.0, strict=True))
        s(self, "Kd", val.joint_vector("Kd", self.Kd, nv, minimum=0.0))
        s(self, "omega", val.joint_vector("omega", self.omega, nv, minimum=0.0))
        s(self, "zeta", val.joint_vector("zeta", self.zeta, nv, minimum=0.0))
        s(self, "bound", tuple(self.bound) if self.bound else ("user",) * nv)
        if len(self.bound) != nv:
            raise ConfigError(f"bound: expected {nv} entries, got {len(self.bound)}")

    @property
    def nv(self) -> int:
        return int(self.Kp.size)

    @classmethod
    def from_omega(cls, omega: Any, zeta: Any = 1.0, *, law: str = "user",
                   T: float | None = None) -> Gains:
        """Kp = omega^2, Kd = 2 zeta omega (scalars or per joint)."""
        w = np.atleast_1d(np.asarray(omega, dtype=float))
        z = np.broadcast_to(np.asarray(zeta, dtype=float), w.shape)
        return cls(w ** 2, 2 * z * w, w, z, law=law, T=T)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {"law": self.law, "T": self.T, "Kp": self.Kp.tolist(), "Kd": self.Kd.tolist(),
                "omega": self.omega.tolist(), "zeta": self.zeta.tolist(),
                "bound": list(self.bound), "info": self.info}


def paper_gains(nv: int = 2) -> Gains:
    """The paper's Kp = 80, Kd = 40 on every joint (omega = sqrt(80), zeta = sqrt(5)).

    Args:
        nv: number of joints, an integer >= 1 (bools refused).

    Raises:
        ConfigError: ``nv`` is not an integer >= 1.
    """
    nv = val.positive_int("nv", nv)
    w = math.sqrt(80.0)
    return Gains(np.full(nv, 80.0), np.full(nv, 40.0), np.full(nv, w),
                 np.full(nv, 40.0 / (2 * w)), law="paper")


def workspace_pencil(robot: Robot, Mhat: Any, *, n: int = 500, seed: int = 0
                     ) -> tuple[float, float]:
    """(lambda_min, lambda_max) of M(q)^-1 M̂ over the workspace (``inertia.tde_condition``)."""
    from tddob.model import inertia

    rep = inertia.tde_condition(robot, Mhat, n=n, seed=seed)
    return float(rep.lambda_min), float(rep.lambda_max)


def viscous_ratio(robot: Robot, viscous: Any, *, n: int = 500, seed: int = 0) -> float:
    """min over configurations of the smallest eigenvalue of M(q)^-1 B [1/s], B = diag(b).

    The STD DOB's fast modes (uniform Kp / Kd = sigma, T -> 0) grow at
    sigma / 2 - x^T B x / 2 with x^T M x = 1 (``closed_forms.stddob_fast_growth_mimo``),
    so every mode decays iff sigma is below this value. Sampled like ``tde_condition``:
    the neutral configuration and ``n`` uniform ones inside the limits.
    """
    from tddob.model.inertia import pencil_eigenvalues

    B = np.diag(val.joint_vector("viscous", viscous, robot.nv, minimum=0.0))
    rng = np.random.default_rng(seed)
    qs = [robot.neutral()] + [robot.random_configuration(rng) for _ in range(n)]
    return float(min(pencil_eigenvalues(robot.mass_matrix(q), B)[0] for q in qs))


def gain_rule(source: Any, T: float, *, check: int = 0, backoff: float = 0.7,
              max_backoff: int = 20, **kwargs: Any) -> Gains:
    """Per-joint gains for an arbitrary arm (see the module docstring for the rule).

    Args:
        source: a :class:`~tddob.model.robot.Robot` (gives M̂ by ``extractor``, the effort
            limits, the workspace), or an (nv, nv) M̂ [kg m^2]. A catalog name is
            refused (build the arm with ``Robot.from_name(name)``: the rule depends on
            its payload and limits, which a name does not pin down).
        T: sampling time [s].
        omega: wanted natural frequency [rad/s], scalar or (nv,); None: as fast as the
            bounds allow.
        zeta: damping ratio, scalar or (nv,) (1: critically damped).
        N: samples per closed-loop period: omega <= 2 pi / (N T).
        step: the error step [rad] that may use ``effort_fraction`` of the effort limit.
        effort: (nv,) effort limits [N m] (default the Robot's; inf = none).
        law: "pd", "tddob" or "stddob" (which controller family the gains are for).
        Mhat: the M̂ the controller uses (default ``inertia.extract(extractor, robot)``;
            for law "tddob" pass the scaled one, e.g. ``alpha M̂`` from ``tde_safe``).
        pencil: (lambda_min, lambda_max) of M(q)^-1 M̂ over the workspace; default from
            the Robot (``workspace_pencil``), or (1, 1) (M̂ exact) without one.
        viscous: law "stddob": the plant's viscous friction estimate b [N m s/rad], scalar or
            (nv,), >= 0.
        D: law "stddob": the controller's damping D [N m s/rad] (scalar or (nv,), >= 0; it
            adds to ``viscous``: b + D > 0 is needed on every joint).
        K: law "stddob": the largest k the gains must serve (eq. 17).
        margin: fraction of the stability bounds used (laws "tddob", "stddob").
        stddob_fast: law "stddob": bound on K gamma_max Kd T.
        n, seed: configurations sampled for the pencil and the viscous ratio.
        check: with a Robot, also linearise the loop (:func:`verify`, gravity linearised,
            ``viscous`` friction) at ``check`` sampled configurations and, while it is
            unstable at one of them, multiply omega (law "stddob": Kd, and Kp twice) by
            ``backoff``, at most ``max_backoff`` times (``info["backoff"]`` says how
            many; ``info["verified"]`` whether it ended stable). 0: no check.

    Returns:
        :class:`Gains` (Kp, Kd, omega, zeta, the active bound per joint, details).

    Raises:
        ConfigError: invalid arguments, or law "stddob" with viscous + D = 0 on a joint.
    """
    from tddob.model.robot import Robot

    g = _rule(source, T, **kwargs)
    check = int(check)
    robot = source
    if check <= 0 or not isinstance(robot, Robot):
        return g
    backoff = val.positive_scalar("backoff", backoff)
    if backoff >= 1.0:
        raise ConfigError(f"backoff: expected 0 < backoff < 1, got {backoff}")
    Mh = kwargs.get("Mhat")
    if Mh is None:
        from tddob.model import inertia

        Mh = inertia.extract(kwargs.get("extractor", "constant_part"), robot)
    viscous = 0.0 if kwargs.get("viscous") is None else kwargs["viscous"]
    name, params = {"pd": ("pd", {}), "tddob": ("tddob", {"accel": "sensor"}),
                    "stddob": ("stddob", {"K": kwargs.get("K", 1.0),
                                          "D": kwargs.get("D", 0.0)})}[g.law]
    seed = int(kwargs.get("seed", 0))
    for i in range(int(max_backoff) + 1):
        v = verify(robot, name, Mh, g, T, n=check, seed=seed + 1, viscous=viscous, **params)
        if v["stable"] or i == max_backoff:
            break
        f = backoff
        Kp, Kd = (g.Kp * f * f, g.Kd * f) if g.law != "stddob" else (g.Kp * f ** 3, g.Kd * f)
        g = Gains(Kp, Kd, g.omega * f, g.zeta, law=g.law, T=g.T,
                  bound=tuple("verified" for _ in g.bound), info=g.info)
    info = dict(g.info, backoff=i, verified=v["stable"], verify_rho_max=v["rho_max"])
    return Gains(g.Kp, g.Kd, g.omega, g.zeta, law=g.law, T=g.T, bound=g.bound, info=info)


def _rule(source: Any, T: float, *, omega: Any = None, zeta: Any = 1.0, N: float = 50.0,
          step: Any = 0.2, effort_fraction: float = 0.5, effort: Any = None,
          law: str = "pd", Mhat: Any = None, extractor: str = "constant_part",
          pencil: tuple[float, float] | None = None, viscous: Any = None, K: float = 1.0,
          D: Any = 0.0,
          margin: float = 0.5, stddob_fast: float = 0.25, n: int = 500,
          seed: int = 0) -> Gains:
    """The rule itself (the arguments of :func:`gain_rule`, without the check)."""
    from tddob.model.robot import Robot

    T = val.positive_scalar("T", T)
    law = val.choice("law", law, LAWS)
    N = val.positive_scalar("N", N)
    effort_fraction = val.positive_scalar("effort_fraction", effort_fraction)
    margin = val.positive_scalar("margin", margin)
    if margin >= 1.0:
        raise ConfigError(f"margin: expected 0 < margin < 1, got {margin}")
    robot = source if isinstance(source, Robot) else None
    if robot is not None:
        nv = robot.nv
        if Mhat is None:
            from tddob.model import inertia

            Mhat = inertia.extract(extractor, robot)
        Mh = val.spd_matrix("Mhat", Mhat, nv)
        tau_max = robot.effort_limits if effort is None else effort
    else:
        if isinstance(source, str):
            raise ConfigError(f"source: expected a Robot or an (nv, nv) M̂, got the string "
                              f"{source!r} (use Robot.from_name({source!r}))")
        try:
            arr = np.asarray(source if Mhat is None else Mhat, dtype=float)
        except (TypeError, ValueError):
            raise ConfigError(f"source: expected a Robot or an (nv, nv) M̂, got "
                              f"{type(source).__name__}") from None
        if arr.ndim != 2:
            raise ConfigError(f"source: expected a Robot or an (nv, nv) M̂, got shape "
                              f"{arr.shape}")
        nv = arr.shape[0]
        Mh = val.spd_matrix("Mhat", arr, nv)
        tau_max = np.inf if effort is None else effort
    tau_max = np.array(val.finite_array("effort", np.broadcast_to(
        np.nan_to_num(np.asarray(tau_max, float), posinf=1e300), (nv,))))
    tau_max[tau_max >= 1e300] = np.inf
    if np.any(tau_max <= 0):
        raise ConfigError(f"effort: expected every entry > 0, got {tau_max.tolist()}")
    zeta_v = val.joint_vector("zeta", zeta, nv, minimum=0.0, strict=True)
    step_v = val.joint_vector("step", step, nv, minimum=0.0, strict=True)
    d = np.diag(Mh)

    # --- the plain rule: min(user, sampling, effort)
    candidates = {"sampling": np.full(nv, 2 * math.pi / (N * T)),
                  "effort": np.sqrt(effort_fraction * tau_max / (d * step_v))}
    if omega is not None:
        candidates["user"] = val.joint_vector("omega", omega, nv, minimum=0.0, strict=True)
    names = list(candidates)
    stack = np.vstack([candidates[k] for k in names])
    w = stack.min(axis=0)
    bound = [names[i] for i in stack.argmin(axis=0)]
    Kd = 2 * zeta_v * w
    info: dict[str, Any] = {"N": N, "step": step_v.tolist(), "effort_fraction": effort_fraction,
                            "effort": [x if math.isfinite(x) else None for x in tau_max],
                            "omega_bounds": {k: [x if math.isfinite(x) else None
                                                 for x in v.tolist()]
                                             for k, v in candidates.items()},
                            "Mhat_diag": d.tolist()}
    if law == "pd":
        return Gains(w ** 2, Kd, w, zeta_v, law=law, T=T, bound=tuple(bound), info=info)

    if pencil is None:
        pencil = workspace_pencil(robot, Mh, n=n, seed=seed) if robot is not None else (1.0, 1.0)
    lmin, lmax = (float(pencil[0]), float(pencil[1]))
    if not (0 < lmin <= lmax):
        raise ConfigError(f"pencil: expected 0 < lambda_min <= lambda_max, got {pencil}")
    info["pencil"] = [lmin, lmax]
    info["margin"] = margin

    if law == "tddob":
        caps = {}
        caps["tde_lower"] = (-math.log1p(-lmin) / T) if lmin < 1 else math.inf
        caps["tde_upper"] = (4.0 / lmax - 2.0) / T if lmax < 2 else 0.0
        if caps["tde_upper"] <= 0:
            raise ConfigError(f"Mhat: the TD DOB needs lambda_max(M^-1 M̂) < 2 (the TDE "
                              f"condition), got {lmax:.3g}; scale M̂ by inertia.tde_safe")
        info["Kd_caps"] = {k: (v if math.isfinite(v) else None) for k, v in caps.items()}
        for k, cap in caps.items():
            c = margin * cap
            hit = Kd > c
            Kd = np.where(hit, c, Kd)
            bound = [k if h else b for b, h in zip(bound, hit, strict=True)]
        w = Kd / (2 * zeta_v)
        return Gains(w ** 2, Kd, w, zeta_v, law=law, T=T, bound=tuple(bound), info=info)

    # law == "stddob"
    Dv = val.joint_vector("D", D, nv, minimum=0.0)
    bv = val.joint_vector("viscous", 0.0 if viscous is None else viscous, nv, minimum=0.0)
    b = bv + Dv
    if np.any(b <= 0):
        j = int(np.flatnonzero(b <= 0)[0])
        raise ConfigError(f"viscous: law 'stddob' needs damping on every joint: the plant's "
                          f"viscous friction estimate viscous=b or the controller's D (the "
                          f"STD DOB is stable only if m Kp < (b + D) Kd); joint {j} has "
                          f"b + D = {b[j]:g}")
    K = val.positive_scalar("K", K)
    stddob_fast = val.positive_scalar("stddob_fast", stddob_fast)
    sigma = (viscous_ratio(robot, b, n=n, seed=seed) if robot is not None
             else float(np.min(np.linalg.eigvals(np.linalg.solve(Mh, np.diag(b))).real)))
    fast = stddob_fast / (K * lmax * T)
    # one Kd for all joints (the smallest): with uniform Kp / Kd the fast modes are the
    # pencil modes and the sigma bound is exact (per-joint gains mix them)
    kd = float(min(np.min(Kd), fast))
    bound = ["stddob_fast" if kd == fast else "pd"] * nv
    Kd = np.full(nv, kd)
    Kp = margin * sigma * Kd
    w_fast = np.sqrt(K * lmax * Kd / T)
    info.update({"viscous": bv.tolist(), "D": Dv.tolist(), "damping": b.tolist(),
                 "viscous_ratio": sigma, "K": K, "stddob_fast": stddob_fast,
                 "fast_pair_omega": w_fast.tolist(),
                 "integrator_time_constant_s": (Kd / Kp).tolist(),
                 "serves": f"controller 'stddob' with K <= {K:g} and D = {Dv.tolist()}"})
    return Gains(Kp, Kd, np.sqrt(Kp), Kd / (2 * np.sqrt(Kp)), law=law, T=T,
                 bound=tuple(bound), info=info)


def verify(robot: Robot, controller: str, Mhat: Any, gains: Gains, T: float, *,
           configurations: Any = None, n: int = 8, seed: int = 0, viscous: Any = 0.0,
           gravity: str = "linearised", **params: Any) -> dict[str, Any]:
    """Check gains with the exact discrete closed loop at sampled configurations.

    Args:
        robot: the plant's arm (e.g. with its payload); M(q) and dG/dq come from it.
        controller: a ``tddob.controllers`` name the analysis covers.
        Mhat: the controller's M̂. gains: from :func:`gain_rule`.
        configurations: (k, nv) joint coordinates to check; default ``n`` uniform in the
            limits (seeded).
        viscous: the plant's viscous friction [N m s/rad] (scalar or (nv,)).
        gravity: "linearised" (the plant's dG/dq enters the loop) or "compensated".
        **params: the controller's own parameters (K, accel, ...).

    Returns:
        ``{"stable": all stable, "rho_max": worst spectral radius, "worst_q": list,
        "rho": [per configuration]}``.
    """
    from tddob.analysis import LinearPlant, linearize, loop_spec

    if configurations is None:
        rng = np.random.default_rng(seed)
        configurations = [robot.random_coordinates(rng) for _ in range(val.positive_int("n", n))]
    qs = [val.finite_array("configuration", q, (robot.nv,)) for q in configurations]
    spec = loop_spec(controller, Mhat=Mhat, T=T, Kp=gains.Kp, Kd=gains.Kd, nv=robot.nv,
                     **params)
    rhos = []
    for q in qs:
        lp = LinearPlant.from_robot(robot, q, viscous=viscous, gravity=gravity)
        rhos.append(linearize(spec, lp).rho)
    k = int(np.argmax(rhos))
    return {"stable": bool(max(rhos) < 1.0), "rho_max": float(rhos[k]),
            "worst_q": qs[k].tolist(), "rho": [float(r) for r in rhos]}
