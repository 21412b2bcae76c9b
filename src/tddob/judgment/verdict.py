"""A stability verdict on one run: is the loop settling, growing or oscillating?

``success`` only says that a run did not cross the divergence bounds; a loop that grows at
+0.6 1/s looks fine for a few seconds. The verdict reads the logged tracking error instead:

1. the *fit window* is the second half of the part of the run in which the reference is at
   rest (v_ref = a_ref = 0 from some instant to the end), or the second half of the run when
   the reference moves to the end (or rests for less than a fifth of it);
2. the window is cut into ``N_WINDOWS`` equal pieces; the *envelope* of each piece is
   max_j max_t |e_j(t)| [rad or m];
3. the *rate* r [1/s] is the least-squares slope of ln(envelope) against the pieces'
   centre times (envelope ~ exp(r t)), taken as the smaller of the rate of |e| and the
   rate of |ė| (ė = v_ref - v). Both grow in an unstable loop; an error that creeps up to
   a steady offset (PD under gravity) has a growing |e| but a decaying |ė|, and is not
   growing;
4. kind: ``"growing"`` when the envelope grows by more than ``GROWTH_FACTOR`` over the
   window (r * span > ln GROWTH_FACTOR) and its last piece is above the first;
   ``"oscillating"`` when it neither grows nor decays by that factor and the error swings
   about its mean in the last piece by at least half the envelope, with at least
   ``MIN_CROSSINGS`` crossings of that mean (a sustained oscillation, e.g. a friction
   limit cycle) larger than ``REL_OSCILLATION`` of the run's largest |e| (a
   nanoradian chatter after a 0.5 rad move is settled); ``"settling"`` otherwise
   (decaying, or steady). An envelope below
   ``floor`` (numerical zero, or the sensors' noise level) is ``"settling"``.
   ``"saturated"`` when the applied torque differs from the commanded one (a torque
   limit) at ``SATURATED`` or more of the window's samples, whatever the trend: the
   actuator, not the loop, decides what happens (an arm that cannot hold its weight
   falls with a decaying velocity, which no envelope rule tells from a settling loop).
   ``"diverged"`` when the run stopped at the divergence bounds; ``"undetermined"`` when
   the fit window holds fewer than ``MIN_SAMPLES`` samples.

Where the linear analysis applies (a built-in law, :mod:`tddob.analysis`), the verdict
also carries its *prediction*: the exact discrete closed loop of the run's controller with
the arm linearised at the run's final reference configuration (viscous friction from the
plant's friction model; Coulomb friction, torque limits and sensor noise have no
linearisation and are left out, so a saturated or noisy run may differ from it).

Everything here is pure (arrays and dicts in, a frozen :class:`Verdict` out) except
:func:`predict`, which needs the Robot for M(q).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from tddob.model.robot import Robot

__all__ = ["Verdict", "KINDS", "envelope_verdict", "predict", "run_verdict", "fit_window",
           "diagnose", "GROWTH_FACTOR", "N_WINDOWS", "MIN_SAMPLES", "MIN_CROSSINGS",
           "REL_OSCILLATION"]

KINDS = ("settling", "growing", "oscillating", "saturated", "diverged", "undetermined")
#: the fraction of saturated samples in the fit window from which a run is "saturated"
SATURATED = 0.5
#: growth (or decay) by more than this factor over the fit window counts as a trend
GROWTH_FACTOR = 1.2
#: pieces the fit window is cut into
N_WINDOWS = 10
#: fewest samples in the fit window for a verdict
MIN_SAMPLES = 20
#: fewest crossings of the mean, in the last piece, for "oscillating"
MIN_CROSSINGS = 4
#: the envelope below which a loop counts as settled whatever its trend [rad or m]
ABS_FLOOR = 1e-9
#: an oscillation smaller than this fraction of the run's largest |e| is "settling"
REL_OSCILLATION = 1e-4


@dataclass(frozen=True)
class Verdict:
    """What the logged error envelope (and, where it applies, the analysis) says.

    Attributes:
        kind: one of ``KINDS``.
        rate: fitted envelope rate r [1/s] (envelope ~ exp(r t)); NaN when not fitted.
        window: (start, end) of the fit window [s].
        envelope: (first, last) piece's envelope max |e| [rad or m].
        freq: oscillation frequency from the crossings of the mean in the last piece
            [Hz] (NaN when fewer than two crossings).
        saturated: fraction of the window's samples at which the torque was clipped.
        predicted: the analysis' prediction at the run's configuration (``stable``,
            ``rho``, ``growth`` [1/s], ``freq`` [Hz], ``q``, ``controller``), or None.
        note: why there is no prediction, or what it leaves out.
    """

    kind: str
    rate: float = math.nan
    window: tuple[float, float] = (math.nan, math.nan)
    envelope: tuple[float, float] = (math.nan, math.nan)
    freq: float = math.nan
    saturated: float = 0.0
    predicted: dict[str, Any] | None = None
    note: str = ""

    @property
    def stable(self) -> bool:
        """True when the run settled or holds a steady oscillation (not growing, not diverged,
        not undetermined)."""
        return self.kind in ("settling", "oscillating")

    @property
    def agrees(self) -> bool | None:
        """Whether the prediction's stable/unstable matches the run (None: no prediction or
        no run verdict)."""
        if self.predicted is None or self.kind == "undetermined":
            return None
        return bool(self.predicted.get("stable")) == (self.kind in ("settling", "oscillating"))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (NaN and inf as None, so that a saved Result equals the loaded one)."""
        from tddob.io import json_ready

        return dict(json_ready(asdict(self)))

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Verdict:
        names = {f.name for f in fields(cls)}
        kw = {k: v for k, v in d.items() if k in names}
        for k in ("rate", "freq", "saturated"):
            if k in kw:
                kw[k] = math.nan if kw[k] is None else float(kw[k])
        for k in ("window", "envelope"):
            if k in kw:
                kw[k] = tuple(math.nan if x is None else float(x) for x in kw[k])
        return cls(**kw)

    def text(self) -> str:
        """One line: kind, rate, and the prediction."""
        if self.kind == "undetermined":
            s = "undetermined (too few samples at rest to fit the error envelope)"
        else:
            s = self.kind
            if math.isfinite(self.rate):
                s += f" (error envelope {self.rate:+.3g} 1/s"
                if self.kind == "growing" and self.rate > 0:
                    s += f", doubling every {math.log(2) / self.rate:.3g} s"
                if self.kind == "oscillating" and math.isfinite(self.freq):
                    s += f", {self.freq:.3g} Hz"
                if self.saturated > 0:
                    s += f", torque clipped at {100 * self.saturated:.0f} % of the samples"
                s += f", {self.envelope[1]:.3g} at the end)"
        p = self.predicted
        if p is not None:
            s += (f"; analysis at q = {_short(p.get('q'))}: "
                  f"{'stable' if p.get('stable') else 'UNSTABLE'}, rho = {p['rho']:.6g}, "
                  f"growth {p['growth']:+.3g} 1/s")
            if p.get("fragile"):
                s += f"; FRAGILE: {', '.join(p.get('fragile_why') or [])}"
            if self.agrees is False:
                s += f" (the run disagrees: the analysis is {self.note})"
        return s


def fit_window(t: np.ndarray, v_ref: np.ndarray, a_ref: np.ndarray) -> tuple[int, int]:
    """[start, end) rows of the fit window (see the module docstring)."""
    n = int(t.size)
    moving = np.flatnonzero(np.any(v_ref != 0.0, axis=1) | np.any(a_ref != 0.0, axis=1))
    rest = 0 if moving.size == 0 else int(moving[-1]) + 1
    if n - rest < n // 5:
        rest = 0
    return rest + (n - rest) // 2, n


def _envelope_rate(t: np.ndarray, x: np.ndarray, edges: np.ndarray,
                   floor: float) -> tuple[np.ndarray, float]:
    """(per-piece max |x|, least-squares slope of its log against the pieces' centres)."""
    pieces = list(zip(edges[:-1], edges[1:], strict=True))
    env = np.array([np.abs(x[a:b]).max() for a, b in pieces])
    centres = np.array([t[a:b].mean() for a, b in pieces])
    if t[-1] <= t[0]:
        return env, math.nan
    return env, float(np.polyfit(centres, np.log(np.maximum(env, floor)), 1)[0])


def envelope_verdict(t: Any, e: Any, de: Any = None, *, start: int = 0,
                     diverged: bool = False, floor: float = 0.0,
                     clipped: Any = None) -> Verdict:
    """The verdict from the error e (N, nv) (and its rate ė (N, nv), if given) at the
    instants t (N,) over rows [start, N); ``clipped`` (N,) marks the rows at which a
    torque limit clipped the command.

    Args:
        floor: envelope [rad or m] below which the loop counts as settled (sensor noise
            level); ``ABS_FLOOR`` at least.
    """
    t = np.asarray(t, dtype=float)
    n = t.size - start
    if n < MIN_SAMPLES:
        return Verdict("diverged" if diverged else "undetermined")
    e_all = np.asarray(e, dtype=float).reshape(t.size, -1)
    e = e_all[start:]
    t = t[start:]
    if not np.all(np.isfinite(e)):
        return Verdict("diverged" if diverged else "undetermined")
    edges = np.linspace(0, n, N_WINDOWS + 1).astype(int)
    floor = max(float(floor), ABS_FLOOR)
    env, rate = _envelope_rate(t, e, edges, floor * 1e-3)
    if de is not None:
        de = np.asarray(de, dtype=float).reshape(e.shape[0] + start, -1)[start:]
        if np.all(np.isfinite(de)):
            rate = min(rate, _envelope_rate(t, de, edges, ABS_FLOOR)[1])
    span = float(t[-1] - t[0])
    window = (float(t[0]), float(t[-1]))
    envelope = (float(env[0]), float(env[-1]))
    last = e[edges[-2]:]
    swing = last - last.mean(axis=0)
    j = int(np.argmax(np.abs(swing).max(axis=0)))
    crossings = int(np.count_nonzero(np.diff(np.signbit(swing[:, j]))))
    piece = float(t[-1] - t[edges[-2]])
    freq = crossings / (2 * piece) if crossings >= 2 and piece > 0 else math.nan
    sat = 0.0 if clipped is None else float(np.mean(np.asarray(clipped, bool)[start:]))
    common: dict[str, Any] = dict(rate=rate, window=window, envelope=envelope, freq=freq,
                                  saturated=sat)
    if diverged:
        return Verdict("diverged", **common)
    if sat >= SATURATED:
        return Verdict("saturated", **common)
    trend = rate * span if math.isfinite(rate) else 0.0
    limit = math.log(GROWTH_FACTOR)
    if env.max() <= floor:
        return Verdict("settling", **common)
    if trend > limit and env[-1] > env[0]:
        return Verdict("growing", **common)
    if (abs(trend) <= limit and np.abs(swing[:, j]).max() >= 0.5 * env[-1]
            and crossings >= MIN_CROSSINGS
            and env[-1] > max(floor, REL_OSCILLATION * float(np.abs(e_all).max()))):
        return Verdict("oscillating", **common)
    return Verdict("settling", **common)


#: the last predictions: (model id, spec, plant, q, the law's fingerprint or the controller's
#: id) -> (model, controller, answer)
_PREDICTIONS: dict[Any, Any] = {}
_PREDICTIONS_MAX = 64


def predict(robot: Robot, controller: dict[str, Any], plant: dict[str, Any],
            q: Any, controller_object: Any = None) -> tuple[dict[str, Any] | None, str]:
    """The analysis' prediction for a run (controller and plant as in a Result's metadata).

    A controller outside the built-in analysis (a law added with
    :func:`tddob.controllers.register`) is linearised from its own LinearLaw when
    ``controller_object`` (the controller that ran) carries one.

    The answer is remembered for the same model object, spec, plant, q and law content (the
    linearisation is about 1.5 ms of a run's fixed cost; sweeps, repeats and the batch's
    arms ask the same question again); each call gets its own copy.

    Returns:
        (prediction or None, note). The prediction is ``Linearization.summary()`` of the
        controller with ``robot`` linearised at ``q`` (gravity linearised, viscous friction
        from the plant's friction); None with the reason when the analysis does not apply.
    """
    import copy

    law = getattr(controller_object, "law", None)
    fingerprint = getattr(law, "fingerprint", None)
    key = (id(robot.model), repr(controller), repr(plant),
           np.asarray(q, dtype=float).tobytes(),
           fingerprint() if callable(fingerprint) else id(controller_object))
    hit = _PREDICTIONS.get(key)
    if hit is not None and hit[0] is robot.model and (callable(fingerprint)
                                                      or hit[1] is controller_object):
        return copy.deepcopy(hit[2])
    answer = _predict(robot, controller, plant, q, controller_object)
    if len(_PREDICTIONS) >= _PREDICTIONS_MAX:
        _PREDICTIONS.pop(next(iter(_PREDICTIONS)))
    _PREDICTIONS[key] = (robot.model, controller_object, copy.deepcopy(answer))
    return answer


def _predict(robot: Robot, controller: dict[str, Any], plant: dict[str, Any],
             q: Any, controller_object: Any = None) -> tuple[dict[str, Any] | None, str]:
    from tddob.analysis.loops import LOOP_CONTROLLERS, LinearPlant, LoopSpec, linearize
    from tddob.errors import TddobError

    name = controller.get("name")
    from tddob.controllers.linear import LinearLaw

    law = getattr(controller_object, "law", None)
    by_law = (name not in LOOP_CONTROLLERS and isinstance(law, LinearLaw)
              and law.batch is None)
    if name not in LOOP_CONTROLLERS and not by_law:
        return None, f"no linear analysis for controller {name!r}"
    friction = plant.get("friction") or {}
    viscous = friction.get("Fv", 0.0) or 0.0
    try:
        spec: Any
        if by_law:
            spec = controller_object
        else:
            known = {f.name for f in fields(LoopSpec)} - {"controller", "njoints"}
            kw = {k: controller[k] for k in known if controller.get(k) is not None}
            if "accel" not in kw and controller.get("acceleration") in ("sensor", "ideal"):
                kw["accel"] = controller["acceleration"]
            spec = LoopSpec(str(name), kw.pop("Mhat", None), njoints=robot.nv, **kw)
        iface = plant.get("interface") or {}
        gravity = "compensated" if iface.get("drive_gravity") else "linearised"
        lplant = LinearPlant.from_robot(robot, q, viscous=viscous, gravity=gravity)
        lin = linearize(spec, lplant)
    except (TddobError, ValueError, TypeError, np.linalg.LinAlgError) as e:
        return None, f"no prediction: {type(e).__name__}: {' '.join(str(e).split())[:120]}"
    left_out = [what for what, on in (
        ("Coulomb friction", bool(np.any(friction.get("Fc") or 0.0))),
        ("torque limits", plant.get("tau_limit") is not None),
        ("sensor noise", plant.get("sensors") is not None),
        ("the torque-rate limit (saturation)", iface.get("tau_rate_limit") is not None),
        ("jitter and missed cycles (tddob.analysis.interface_growth)",
         bool(iface.get("jitter") or iface.get("missed_cycles")))) if on]
    note = ("linearised at the final reference" +
            (f"; leaves out {', '.join(left_out)}" if left_out else ""))
    from tddob.judgment.fragility import assess  # the margins' flags (fragility.py)

    return {**lin.summary(), **assess(spec, lplant, stable=lin.stable,
                                      joint_names=list(robot.joint_names))}, note


def run_verdict(t: np.ndarray, error: np.ndarray, de: np.ndarray | None, v_ref: np.ndarray,
                a_ref: np.ndarray, *, diverged: bool, clipped: Any = None,
                plant: dict[str, Any] | None = None,
                robot: Robot | None = None, controller: dict[str, Any] | None = None,
                q: Any = None, controller_object: Any = None) -> Verdict:
    """The verdict of one run from its logged arrays (``de`` = v_ref - v or None;
    ``clipped`` (N,) True where tau_applied != tau_cmd), with the prediction at ``q`` when
    ``robot``, ``controller`` (the metadata's spec dict) and ``q`` are given: what
    :func:`tddob.simulate` stores. ``plant`` is ``Plant.describe()``."""
    plant = plant or {}
    start = fit_window(t, v_ref, a_ref)[0] if t.size else 0
    v = envelope_verdict(t, error, de, start=start, diverged=diverged,
                         floor=_noise_floor(plant), clipped=clipped)
    if robot is None or not isinstance(controller, dict) or q is None:
        return v
    predicted, note = predict(robot, controller, plant, q, controller_object)
    return replace(v, predicted=predicted, note=note)


def _noise_floor(plant: dict[str, Any]) -> float:
    """3 x the largest position noise std, or the encoder step, of the plant's sensors."""
    s = plant.get("sensors")
    if not s:
        return 0.0
    vals = [3.0 * x for x in np.ravel(s.get("position_noise") or 0.0) if x is not None]
    res = s.get("resolution")
    if s.get("counts_per_rev"):
        vals.append(2.0 * math.pi / float(s["counts_per_rev"]))
    elif res is not None:
        vals += [float(x) for x in np.ravel(res) if x is not None]
    return max(vals, default=0.0)


def _short(q: Any) -> str:
    if q is None:
        return "?"
    return "[" + ", ".join(f"{x:.3g}" for x in q) + "]"


def diagnose(robot: Robot, controller: dict[str, Any], plant: dict[str, Any], qs: Any,
             predicted: dict[str, Any] | None = None) -> str:
    """The likely cause of a divergence that the analysis can see, with a remedy ('' if
    it sees none).

    Checks, for the run's controller (its metadata spec dict) at the joint coordinates
    ``qs`` (K, nv) the run passed: the TDE condition rho(I - M(q)^-1 M̂) < 1 (TD DOB and
    Ohnishi DOB; remedy: a scaled M̂, :func:`tddob.model.inertia.tde_safe`), the STD DOB's
    fast-sampling condition (every fast mode damped: :func:`_stddob_damping`; remedy:
    damping D), and the linear analysis' prediction at the final
    reference (``predicted``: :func:`predict`'s summary).
    """
    from tddob.model.inertia import pencil_eigenvalues

    name = controller.get("name")
    causes: list[str] = []
    qs = np.atleast_2d(np.asarray(qs, dtype=float))
    Mhat = controller.get("Mhat")
    if name in ("tddob", "dob") and Mhat is not None and np.ndim(Mhat) == 2:
        lam = np.array([pencil_eigenvalues(robot.mass_matrix(robot.configuration(q)),
                                           np.asarray(Mhat, float)) for q in qs])
        lo, hi = float(lam.min()), float(lam.max())
        rho = float(np.max(np.maximum(np.abs(1 - lam[:, 0]), np.abs(1 - lam[:, -1]))))
        bad = float(np.mean(np.maximum(np.abs(1 - lam[:, 0]), np.abs(1 - lam[:, -1])) >= 1))
        if rho >= 1:
            alpha = (2 - 0.1) / hi
            fix = (f"scale M̂ by alpha <= {alpha:.3g} (tddob.model.inertia.tde_safe; "
                   "mhat_scale='tde_safe')" if alpha * lo >= 0.1 else
                   "no constant M̂ meets it over these configurations (eigenvalues span "
                   f"[{lo:.3g}, {hi:.3g}]): try alpha = {2 / (lo + hi):.3g}, a slower "
                   "move, or STD DOB with damping")
            causes.append(f"the TDE condition of M̂ is violated: rho(I - M(q)^-1 M̂) up to "
                          f"{rho:.3g} (>= 1 at {100 * bad:.0f} % of the configurations the "
                          f"run passed; eigenvalues of M^-1 M̂ in [{lo:.3g}, {hi:.3g}]); "
                          f"remedy: {fix}")
    if name == "stddob" and qs.shape[0] and Mhat is not None and np.ndim(Mhat) == 2:
        causes += _stddob_damping(robot, controller, plant, qs[-1], np.asarray(Mhat, float))
    if predicted is not None and not predicted.get("stable", True):
        causes.append(f"the linearised loop at the final reference is unstable (rho = "
                      f"{predicted['rho']:.6g}, growth {predicted['growth']:+.3g} 1/s; "
                      "tddob analyze shows which parameters move it)")
    return "; ".join(causes)


def _stddob_damping(robot: Robot, controller: dict[str, Any], plant: dict[str, Any],
                    q: np.ndarray, Mhat: np.ndarray) -> list[str]:
    """The STD DOB's T -> 0 condition at q (docs/analysis.md): with M̂ x = lambda M x
    (x^T M x = 1), fast mode x grows at kp/(2 kd) - x^T (B + D) x / 2, i.e. the scalar
    b Kd > m Kp in the MIMO form (kp = max Kp, kd = min Kd: the conservative reading
    for per-joint gains). The remedy is the smallest uniform damping D that damps every
    mode, x 1.5."""
    from scipy.linalg import eigh

    nv = robot.nv
    fr = plant.get("friction") or {}
    B = np.diag(np.broadcast_to(np.asarray(fr.get("Fv") or 0.0, float), (nv,)))
    D = np.diag(np.broadcast_to(np.asarray(controller.get("D") or 0.0, float), (nv,)))
    kp = float(np.max(np.asarray(controller.get("Kp", 0.0), float)))
    kd = float(np.min(np.asarray(controller.get("Kd", 0.0), float)))
    if kd <= 0:
        return ["STD DOB with Kd = 0 has no damping at all; remedy: Kd > 0 and damping D"]
    _, X = eigh(Mhat, robot.mass_matrix(robot.configuration(q)))
    growth = np.array([kp / (2 * kd) - x @ (B + D) @ x / 2 for x in X.T])
    if growth.max() <= 0:
        return []
    need = float(max(2 * g / (x @ x) for g, x in zip(growth, X.T, strict=True)))
    return [f"STD DOB's fast modes need (b + D) Kd > m Kp (T -> 0): at the final reference "
            f"the worst grows at {growth.max():+.3g} 1/s with b = viscous friction "
            f"{np.diag(B).tolist()} and D = {np.diag(D).tolist()}; remedy: damping "
            f"D >= {need:.3g} N m s/rad on every joint (e.g. D = {1.5 * need:.3g}), or a "
            "larger Kd / smaller Kp"]
