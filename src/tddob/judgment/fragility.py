"""Fragile margins: a stable loop that a small actuator phase error or delay would undo.

A verdict that says "stable" on a loop with 0.5 deg of phase margin is true and
misleading. :func:`fragile_flags` reads the loop-at-a-time margins of
:func:`tddob.analysis.frequency.stability_margins` (the loop broken at each joint's torque
input, the others closed) and names each margin below its threshold:

* ``phase margin < PHASE_MARGIN_DEG`` (10 deg) on a joint;
* ``delay margin < T``: a continuous actuator delay shorter than one sampling period
  destabilises the loop.

:func:`assess` computes the margins of a (spec, plant) pair and returns the flags for a
prediction dict (``tddob.judgment.verdict.predict`` adds them; ``compare`` shows them).
Only a stable loop is judged: an unstable one has no margin to be fragile about.
"""

from __future__ import annotations

from typing import Any

__all__ = ["PHASE_MARGIN_DEG", "fragile_flags", "assess"]

#: a phase margin below this [deg] is fragile
PHASE_MARGIN_DEG = 10.0
#: frequencies of the margins' crossing search (the fast path; crossings are refined)
_N_GRID = 600


def fragile_flags(margins: list[dict[str, Any]], T: float,
                  joint_names: list[str] | None = None) -> list[str]:
    """One phrase per fragile margin (none: []): 'joint 0 phase margin 0.48 deg < 10',
    'joint 0 delay margin 0.026 ms < T'.

    ``margins`` as :func:`tddob.analysis.frequency.stability_margins` returns them.
    """
    out = []
    for m in margins:
        j = int(m["joint"])
        who = joint_names[j] if joint_names and j < len(joint_names) else f"joint {j}"
        pm, dm = m.get("phase_margin_deg"), m.get("delay_margin_s")
        if pm is not None and pm < PHASE_MARGIN_DEG:
            out.append(f"{who} phase margin {pm:.3g} deg < {PHASE_MARGIN_DEG:g}")
        if dm is not None and dm < T:
            out.append(f"{who} delay margin {1e3 * dm:.3g} ms < T")
    return out


def assess(spec: Any, plant: Any, *, stable: bool | None = None,
           joint_names: list[str] | None = None) -> dict[str, Any]:
    """``{"fragile": bool or None, "fragile_why": [flags]}`` of a loop (None: unstable,
    or no margins computable, with the reason as the one flag); ``joint_names`` name the
    joints in the flags (else "joint j")."""
    import numpy as np

    from tddob.analysis import frequency
    from tddob.errors import TddobError

    try:
        io = frequency.loop_io(spec, plant)
        if stable is None:
            stable = bool(np.max(np.abs(np.linalg.eigvals(io.A))) < 1.0)
        if not stable:
            return {"fragile": None, "fragile_why": []}
        margins = frequency.stability_margins(io, plant, n_grid=_N_GRID)
    except (TddobError, ValueError, TypeError, np.linalg.LinAlgError) as e:
        return {"fragile": None, "fragile_why": [f"no margins: {type(e).__name__}: {e}"]}
    flags = fragile_flags(margins, io.T, joint_names)
    return {"fragile": bool(flags), "fragile_why": flags}
