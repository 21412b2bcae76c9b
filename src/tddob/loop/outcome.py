"""What a finished run's Result says beyond its arrays: the stability verdict, the
velocity limits, the likely cause of a failure, the joint units (part of the loop's finish,
:func:`tddob.loop.contract.finish`; kept apart so the verdict can grow without the loop)."""

from __future__ import annotations

from typing import Any

import numpy as np

from tddob.references import new_sample

__all__ = ["assess", "velocity_violations", "joint_units"]


def assess(arrays: dict[str, np.ndarray], robot: Any, plant: Any, reference: Any,
           metadata: dict[str, Any], diverged_at: float | None, message: str, *,
           controller: Any = None) -> str:
    """Add ``verdict`` and ``velocity_limit`` to ``metadata``; return the run's message with
    what the verdict and the limits add, then the likely cause. ``controller``: the
    controller object when there is one (a registered law is linearised from its law)."""
    # the message: what happened, then what the verdict and the limits add, then the cause
    metadata["verdict"] = verdict = _verdict(arrays, robot, plant, reference, metadata,
                                             diverged_at, controller)
    if diverged_at is None and verdict["kind"] in ("growing", "saturated"):
        message = f"{message or 'completed'}; but the loop is {verdict['kind'].upper()}: " \
                  f"{verdict['text']}"
    metadata["velocity_limit"] = velocity_violations(arrays["t"], arrays["v"],
                                                     robot.velocity_limits, robot.joint_names)
    if diverged_at is None and metadata["velocity_limit"]["exceeded"]:
        message = f"{message or 'completed'}; {metadata['velocity_limit']['text']}"
    if diverged_at is not None or verdict["kind"] in ("growing", "saturated"):
        message = _explain(message, arrays, robot, metadata)
    return message


def velocity_violations(t: np.ndarray, v: np.ndarray, limits: np.ndarray,
                        names: list[str]) -> dict[str, Any]:
    """Where the logged velocities v (N, nv) exceed the URDF's velocity limits (nv,)
    (inf = none): ``exceeded``, the ``joints`` concerned, ``samples`` (rows with any joint
    over), ``first_t`` [s], ``max_ratio`` max |v| / limit, and a one-line ``text``."""
    lim = np.asarray(limits, dtype=float)
    finite = np.isfinite(lim)
    if v.shape[0] == 0 or not finite.any():
        return {"exceeded": False, "joints": [], "samples": 0, "first_t": None,
                "max_ratio": None, "text": ""}
    ratio = np.abs(v[:, finite]) / lim[finite]
    over = ratio > 1.0
    rows = np.flatnonzero(over.any(axis=1))
    joints = [n for n, o in zip(np.asarray(names)[finite], over.any(axis=0), strict=True) if o]
    peak = float(ratio.max())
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
             controller: Any = None) -> dict[str, Any]:
    """tddob.judgment.verdict's run_verdict as a metadata dict (with its one-line text), the
    prediction at the reference's final configuration."""
    from tddob.judgment.verdict import run_verdict

    ref = new_sample(robot.nv)
    reference.sample(metadata["n_steps"] * metadata["T"], ref)
    v = run_verdict(arrays["t"], arrays["q_ref"] - arrays["theta"],
                    arrays["v_ref"] - arrays["v"], arrays["v_ref"],
                    arrays["a_ref"], diverged=diverged_at is not None,
                    clipped=np.any(arrays["tau_applied"] != arrays["tau_cmd"], axis=1),
                    plant=metadata["plant"], robot=robot, controller=metadata["controller"],
                    q=ref.q.copy(), controller_object=controller)
    return {**v.to_dict(), "text": v.text()}


def _joint_units(robot: Any) -> list[str]:
    """Per movable joint (nv order), "m" for a prismatic joint, else "rad"."""
    units: list[str] = []
    for j in robot.model.joints[1:]:
        units += ["m" if j.shortname().replace("JointModel", "").startswith("P") else "rad"] * j.nv
    return units if len(units) == robot.nv else ["rad"] * robot.nv


def _explain(message: str, arrays: dict[str, np.ndarray], robot: Any,
             metadata: dict[str, Any]) -> str:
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
                         metadata["verdict"].get("predicted"))
    except Exception as e:  # a diagnosis must never lose a finished run
        cause = f"(no diagnosis: {type(e).__name__}: {e})"
    return f"{message}; likely cause: {cause}" if cause else message


joint_units = _joint_units
