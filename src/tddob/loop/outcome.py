"""What a finished run's Result says beyond its arrays: the stability verdict, the
velocity and position limits, the likely cause of a failure, the joint units (part of the
loop's finish, :func:`tddob.loop.contract.finish`; kept apart so the verdict can grow
without the loop)."""

from __future__ import annotations

import weakref
from typing import Any

import numpy as np

from tddob.references import new_sample

__all__ = ["assess", "batch_given", "GIVEN_ARMS", "velocity_violations", "position_violations",
           "joint_units",
           "misbehaves", "robot_facts"]

#: the verdict kinds a completed run's message names in capitals, and that make it
#: unsuccessful (the loop is not holding; see tddob.judgment.verdict)
_FAILING = ("growing", "saturated", "chattering")


def assess(arrays: dict[str, np.ndarray], robot: Any, plant: Any, reference: Any,
           metadata: dict[str, Any], diverged_at: float | None, message: str, *,
           controller: Any = None, given: dict[str, Any] | None = None) -> str:
    """Add ``verdict``, ``velocity_limit`` and ``position_limit`` to ``metadata``; return
    the run's message with what the verdict and the limits add, then the likely cause.
    ``controller``: the controller object when there is one (a registered law is
    linearised from its law). A completed run is never a plain "completed" when its loop
    misbehaves (:func:`misbehaves`). ``given``: what a batch computed for all its arms at
    once (:func:`batch_given`: the errors, the verdict's evidence, the limits' extremes)."""
    given = given or {}
    metadata["verdict"] = verdict = _verdict(arrays, robot, plant, reference, metadata,
                                             diverged_at, controller, given)
    kind = verdict["kind"]
    if diverged_at is None and kind in _FAILING:
        message = f"{message or 'completed'}; but the loop is {kind.upper()}: " \
                  f"{verdict['text']}"
    elif diverged_at is None and kind == "oscillating":
        message = f"{message or 'completed'}; the loop holds a LIMIT CYCLE: {verdict['text']}"
    elif diverged_at is None and kind == "undetermined" and verdict.get("needs") is not None:
        message = f"{message or 'completed'}; UNDETERMINED: {verdict['text']}"
    elif diverged_at is not None and verdict.get("cause") == "integrator":
        message = f"{message}; {verdict['trust']}"
    facts = robot_facts(robot)
    names = facts["joint_names"]
    metadata["velocity_limit"] = velocity_violations(arrays["t"], arrays["v"],
                                                     facts["velocity_limits"], names,
                                                     given.get("v_top"))
    lo, hi = facts["position_limits"]
    metadata["position_limit"] = position_violations(arrays["t"], _theta(arrays), lo, hi,
                                                     names, given.get("theta_range"))
    for key in ("velocity_limit", "position_limit"):
        if diverged_at is None and metadata[key]["exceeded"]:
            message = f"{message or 'completed'}; {metadata[key]['text']}"
    if (diverged_at is not None or kind in _FAILING) and verdict.get("cause") != "integrator":
        message = _explain(message, arrays, robot, metadata, controller)
    return message


def _theta(arrays: dict[str, np.ndarray]) -> np.ndarray:
    """The logged theta, as finish's contiguous copy q where that is theta itself (nq = nv:
    the same numbers; a row-major log's own column is a strided view, 4x slower to read)."""
    theta, q = arrays["theta"], arrays.get("q")
    return q if q is not None and q.shape == theta.shape else theta


def misbehaves(metadata: dict[str, Any]) -> bool:
    """A completed run whose loop does not hold: its verdict grows, is pinned at its
    limits or chatters, or the arm left the URDF's position or velocity range (what makes
    ``Result.success`` False beside a divergence)."""
    v = metadata.get("verdict") or {}
    return (v.get("kind") in _FAILING
            or bool((metadata.get("velocity_limit") or {}).get("exceeded"))
            or bool((metadata.get("position_limit") or {}).get("exceeded")))


_FIRST = np.zeros(1, dtype=np.intp)


def _column_max(x: np.ndarray) -> np.ndarray:
    """x.max(axis=0) of x (N, nv), N >= 1 (reduceat walks the rows about 4x faster than a
    reduction over the first axis of a narrow array; a max is exact either way)."""
    return np.maximum.reduceat(x, _FIRST, axis=0)[0]


def _column_min(x: np.ndarray) -> np.ndarray:
    """x.min(axis=0) of x (N, nv), N >= 1 (as :func:`_column_max`)."""
    return np.minimum.reduceat(x, _FIRST, axis=0)[0]


def _top(high: np.ndarray, low: np.ndarray) -> np.ndarray:
    """max |v| from max v and min v (per joint, or per arm and joint)."""
    return np.abs(np.maximum(high, -low))


#: arms whose rows batch_given reduces at once (their arrays stay in cache: at 64 arms of
#: 3001 x 7 rows each stacked field is 11 MB, and numpy's passes over it cost more than
#: the calls they save)
GIVEN_ARMS = 8


def _rows_fold(op: np.ufunc, x: np.ndarray, k: int = 64) -> np.ndarray:
    """op.reduce of x (B, N, nv) over its rows, op np.maximum or np.minimum (exact in any
    order): each arm's rows contiguous (a field of a log block), k rows at a time as one
    row of k nv entries (numpy's reduction over rows steps nv entries at a time: 2x
    slower on 7 columns)."""
    B, n, nv = x.shape
    m = n // k
    out = op.reduce(op.reduce(x[:, :m * k].reshape(B, m, k * nv), axis=1)
                    .reshape(B, k, nv), axis=1) if m else op.reduce(x, axis=1)
    if m and m * k < n:
        op(out, op.reduce(x[:, m * k:], axis=1), out=out)
    return out


def batch_given(arrays: dict[str, np.ndarray], arms: list[int],
                starts: np.ndarray | None = None) -> dict[int, dict[str, Any]]:
    """What :func:`assess` reads of the rows of the completed runs ``arms`` of a batch,
    computed for ``GIVEN_ARMS`` of them at a time from the batch's stacked arrays (``t``
    (N,), shared by those arms; every other field (B, N, nv), views of its log block): per
    arm the verdict's ``evidence`` (:func:`tddob.judgment.verdict.batch_evidence` of
    e = q_ref - theta and ė = v_ref - v, arms grouped by their fit window's start),
    ``v_top`` max |v| and ``theta_range`` theta's (min, max) per joint: the same numbers
    as each run's own. ``starts``: the arms' fit windows' starts when known (arms whose
    references logged the same rows share theirs), else :func:`fit_starts` of their
    rows."""
    from tddob.judgment.verdict import batch_evidence, fit_starts

    t, theta, v = arrays["t"], arrays["theta"], arrays["v"]
    _, N, nv = theta.shape
    out: dict[int, dict[str, Any]] = {}
    if not N or not arms:
        return out
    chosen = np.asarray(arms)
    if starts is None:
        starts = fit_starts(arrays["v_ref"][chosen], arrays["a_ref"][chosen]) \
            if len(arms) < theta.shape[0] else fit_starts(arrays["v_ref"], arrays["a_ref"])
    e, de = np.empty((GIVEN_ARMS, N, nv)), np.empty((GIVEN_ARMS, N, nv))
    for start in np.unique(starts).tolist():
        group = chosen[starts == start]
        for i in range(0, group.size, GIVEN_ARMS):
            part = group[i:i + GIVEN_ARMS]
            k = part.size
            # (consecutive arms as a slice: views of the batch's block, no copy)
            sel: Any = slice(int(part[0]), int(part[-1]) + 1) \
                if part[-1] - part[0] == k - 1 else part
            th, vv = theta[sel], v[sel]
            np.subtract(arrays["q_ref"][sel], th, out=e[:k])
            np.subtract(arrays["v_ref"][sel], vv, out=de[:k])
            got = batch_evidence(t, e[:k], de[:k], arrays["tau_applied"][sel],
                                 arrays["tau_cmd"][sel], int(start))
            top = _top(_rows_fold(np.maximum, vv), _rows_fold(np.minimum, vv))
            low, high = _rows_fold(np.minimum, th), _rows_fold(np.maximum, th)
            for c, b in enumerate(part.tolist()):
                out[b] = {"evidence": got[c], "v_top": top[c], "theta_range": (low[c], high[c])}
    return out


def position_violations(t: np.ndarray, theta: np.ndarray, lower: np.ndarray,
                        upper: np.ndarray, names: list[str],
                        extremes: tuple[np.ndarray, np.ndarray] | None = None
                        ) -> dict[str, Any]:
    """Where the logged joint coordinates theta (N, nv) leave the URDF's range [lower,
    upper] (nv,) (inf = none): ``exceeded``, the ``joints`` concerned, ``samples`` (rows
    with any joint out), ``first_t`` [s], ``worst`` (per joint concerned: the coordinate
    farthest out and the range), and a one-line ``text``. ``extremes``: theta's (min, max)
    per joint when already known (a batch's, :func:`batch_given`)."""
    lo, hi = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    out = {"exceeded": False, "joints": [], "samples": 0, "first_t": None, "worst": {},
           "text": ""}
    if theta.shape[0] == 0 or not (np.isfinite(lo).any() or np.isfinite(hi).any()):
        return out
    low, high = (_column_min(theta), _column_max(theta)) if extremes is None else extremes
    if np.all(low >= lo) and np.all(high <= hi):
        return out  # inside the range on every row (a NaN takes the search below)
    with np.errstate(invalid="ignore"):
        below, above = theta < lo, theta > hi
    bad = below | above
    rows = np.flatnonzero(bad.any(axis=1))
    if not rows.size:
        return out
    worst: dict[str, Any] = {}
    parts = []
    for j in np.flatnonzero(bad.any(axis=0)):
        x = theta[:, j]
        far = float(x.min()) if below[:, j].any() and (not above[:, j].any() or
                                                       lo[j] - x.min() > x.max() - hi[j]) \
            else float(x.max())
        worst[names[j]] = {"value": far, "range": [float(lo[j]), float(hi[j])]}
        parts.append(f"{names[j]} reaches {far:.3g} against [{lo[j]:.3g}, {hi[j]:.3g}]")
    first = float(t[rows[0]])
    out.update(exceeded=True, joints=list(worst), samples=int(rows.size), first_t=first,
               worst=worst, text=(f"position range exceeded: {'; '.join(parts)} (from t = "
                                  f"{first:.4g} s, {rows.size} samples)"))
    return out


def velocity_violations(t: np.ndarray, v: np.ndarray, limits: np.ndarray,
                        names: list[str], top: np.ndarray | None = None) -> dict[str, Any]:
    """Where the logged velocities v (N, nv) exceed the URDF's velocity limits (nv,)
    (inf = none): ``exceeded``, the ``joints`` concerned, ``samples`` (rows with any joint
    over), ``first_t`` [s], ``max_ratio`` max |v| / limit, and a one-line ``text``.
    ``top``: max |v| per joint when already known (a batch's, :func:`batch_given`)."""
    lim = np.asarray(limits, dtype=float)
    finite = np.isfinite(lim)
    if v.shape[0] == 0 or not finite.any():
        return {"exceeded": False, "joints": [], "samples": 0, "first_t": None,
                "max_ratio": None, "text": ""}
    # max |v| / limit per joint is max over rows of |v| / limit (a division by a positive
    # limit keeps the order): the per-row search below only runs when a joint exceeds it
    # (max |v| per joint as |max(max v, -min v)|: the same number, without |v|'s copy)
    if top is None:
        top = _top(_column_max(v), _column_min(v))
    peak = float((top[finite] / lim[finite]).max())
    if not peak > 1.0 and not np.isnan(peak):
        return {"exceeded": False, "joints": [], "samples": 0, "first_t": None,
                "max_ratio": peak, "text": ""}
    ratio = np.abs(v[:, finite]) / lim[finite]
    over = ratio > 1.0
    rows = np.flatnonzero(over.any(axis=1))
    joints = [n for n, o in zip(np.asarray(names)[finite], over.any(axis=0), strict=True) if o]
    if not rows.size:
        return {"exceeded": False, "joints": [], "samples": 0, "first_t": None,
                "max_ratio": peak, "text": ""}
    first = float(t[rows[0]])
    return {"exceeded": True, "joints": joints, "samples": int(rows.size), "first_t": first,
            "max_ratio": peak,
            "text": (f"velocity limit exceeded on {', '.join(joints)} (peak {peak:.3g} x the "
                     f"URDF's limit, from t = {first:.4g} s, {rows.size} samples)")}


def _verdict(arrays: dict[str, np.ndarray], robot: Any, plant: Any, reference: Any,
             metadata: dict[str, Any], diverged_at: float | None,
             controller: Any = None, given: dict[str, Any] | None = None) -> dict[str, Any]:
    """tddob.judgment.verdict's run_verdict as a metadata dict (with its one-line text), the
    prediction at the reference's final configuration."""
    from tddob.judgment.verdict import run_verdict

    ref = new_sample(robot.nv)
    reference.sample(metadata["n_steps"] * metadata["T"], ref)
    given = given or {}
    known = given.get("evidence")  # (then the errors themselves are not read)
    e = None if known is not None else arrays["q_ref"] - _theta(arrays)
    de = None if known is not None else arrays["v_ref"] - arrays["v"]
    v = run_verdict(arrays["t"], e, de, arrays["v_ref"],
                    arrays["a_ref"], diverged=diverged_at is not None,
                    plant=metadata["plant"], robot=robot, controller=metadata["controller"],
                    q=ref.q.copy(), controller_object=controller,
                    tau=arrays["tau_applied"], tau_cmd=arrays["tau_cmd"],
                    integrator=metadata.get("integrator"), substeps=metadata.get("substeps"),
                    given=known)
    return {**v.to_dict(), "text": v.text()}


#: per Robot: (its model, its source, the rest of the key, the facts); see robot_facts
_FACTS: weakref.WeakKeyDictionary[Any, tuple[Any, Any, Any, dict[str, Any]]] = \
    weakref.WeakKeyDictionary()


def robot_facts(robot: Any) -> dict[str, Any]:
    """What a Result reads of its Robot, computed once per Robot (about 0.3 ms, through
    Pinocchio's joint list): ``robot_source`` (:func:`tddob.model.load.robot_source`),
    ``joint_names``, ``joint_units``, ``position_limits`` (lower, upper), ``velocity_limits``.
    Computed again when the Robot holds another model or source object, or its name,
    variant, package dirs, locked joints or the model's limits changed. Shared: read only."""
    from tddob.model.load import robot_source

    m = robot.model
    rest = (robot.name, robot.variant, robot.package_dirs, robot.locked_joints,
            repr(robot.lock_positions), m.lowerPositionLimit.tobytes(),
            m.upperPositionLimit.tobytes(), m.velocityLimit.tobytes())
    hit = _FACTS.get(robot)
    if hit is not None and hit[0] is m and hit[1] is robot.source and hit[2] == rest:
        return hit[3]
    facts = {"robot_source": robot_source(robot), "joint_names": robot.joint_names,
             "joint_units": _joint_units(robot), "position_limits": robot.position_limits,
             "velocity_limits": robot.velocity_limits}
    for arr in (*facts["position_limits"], facts["velocity_limits"]):
        arr.flags.writeable = False
    _FACTS[robot] = (m, robot.source, rest, facts)
    return facts


def _joint_units(robot: Any) -> list[str]:
    """Per movable joint (nv order), "m" for a prismatic joint, else "rad"."""
    units: list[str] = []
    for j in robot.model.joints[1:]:
        units += ["m" if j.shortname().replace("JointModel", "").startswith("P") else "rad"] * j.nv
    return units if len(units) == robot.nv else ["rad"] * robot.nv


def _explain(message: str, arrays: dict[str, np.ndarray], robot: Any,
             metadata: dict[str, Any], controller: Any = None) -> str:
    """A divergence message with the likely cause the analysis sees
    (tddob.judgment.verdict.diagnose) at the configurations the run passed (at most 50 of
    its rows, and the final reference)."""
    from tddob.judgment.verdict import diagnose

    theta = arrays["theta"]
    rows = theta[:: max(1, len(theta) // 50)]
    q_end = metadata["verdict"].get("predicted") or {}
    qs = np.vstack([rows, [q_end["q"]]]) if q_end.get("q") is not None else rows
    try:
        cause = diagnose(robot, metadata["controller"], metadata["plant"], qs,
                         metadata["verdict"].get("predicted"), controller)
    except Exception as e:  # a diagnosis must never lose a finished run
        cause = f"(no diagnosis: {type(e).__name__}: {e})"
    return f"{message}; likely cause: {cause}" if cause else message


joint_units = _joint_units
