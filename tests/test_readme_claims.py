"""The README's claims table says what claims.json says.

Every number in the table's "why" column must be one of the reproduction's headline numbers
(``tddob.paper.reproduce.headline``: the part of claims.json the README quotes), computed
fresh here at the README's T = 1 ms, to the precision the README writes it. The headline's
divergence time and damping are checked against independent evidence too.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tddob.paper import reproduce as rp

README = Path(__file__).resolve().parents[1] / "README.md"
#: what is not a quoted number: equation references, units, q(0), claim ids
_NOT_NUMBERS = (r"eq\. \(\d+\)", r"\b1/s\b", r"q\(0\)", r"\bC\d\b")
_NUMBER = re.compile(r"[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?")


def _why_column() -> dict[str, str]:
    rows = re.findall(r"^\| (C\d) [^|]*\|[^|]*\|([^|]*)\|\s*$", README.read_text("utf-8"), re.M)
    return {cid: why for cid, why in rows}


def _numbers(text: str) -> list[str]:
    for pattern in _NOT_NUMBERS:
        text = re.sub(pattern, " ", text)
    return _NUMBER.findall(text)


def _leaves(x: Any) -> list[float]:
    if isinstance(x, dict):
        return [v for item in x.values() for v in _leaves(item)]
    if isinstance(x, (list, tuple)):
        return [v for item in x for v in _leaves(item)]
    if isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x):
        return [float(x)]
    return []


def _as_written(s: str, leaves: list[float]) -> bool:
    """Some headline number, rounded to the significant digits ``s`` is written with, is s."""
    mantissa = s.lstrip("+-").split("e")[0]
    digits = len(mantissa.replace(".", "").lstrip("0")) or 1
    return any(float(f"{v:.{digits}g}") == float(s) for v in leaves)


@pytest.fixture(scope="module")
def head() -> dict[str, Any]:
    from tddob.paper.loops import paper_loops

    # the README quotes no worst-over-q2 number, so a coarse q2 grid serves
    return rp.headline(1e-3, tde=rp.tde_numbers(), rows=paper_loops(1e-3, n_q2=3))


def test_the_number_matcher_is_strict() -> None:
    assert _numbers("eq. (22) gives 3, +0.634 1/s at q(0), C4") == ["3", "+0.634"]
    assert _as_written("0.634", [0.6343448]) and not _as_written("0.63", [0.6373])
    assert _as_written("500", [499.99999999999994]) and not _as_written("4.8", [8.194])


def test_every_number_in_the_readme_claims_table_is_a_headline_number(head: dict) -> None:
    why = _why_column()
    assert sorted(why) == [f"C{i}" for i in range(1, 9)]
    leaves = _leaves(head)
    stray = [(cid, s) for cid, text in why.items() for s in _numbers(text)
             if not _as_written(s, leaves)]
    assert not stray, f"README numbers that claims.json's headline does not hold: {stray}"


def test_the_divergence_time_is_the_range_over_the_loops(head: dict) -> None:
    div = head["c2_divergence_by_loop_s"]
    assert set(div) - {"kernel"} == {"reference", "fused", "batched"}  # kernel: where built
    assert all(t is not None and 0 < t < 3 for t in div.values())
    assert head["c2_divergence_range_s"] == [min(div.values()), max(div.values())]
    assert head["c2_predicted_growth_per_s"] > 0  # the unstable mode the runs show


def test_the_damping_the_stddob_needs_is_where_its_exact_loop_turns_stable(head: dict) -> None:
    # independent of the closed form: the exact discrete loop at the goal, fast sampling
    from tddob.analysis import LinearPlant, LoopSpec, linearize
    from tddob.model import inertia
    from tddob.paper import runs

    robot = runs.paper_robot()
    plant = LinearPlant.from_robot(robot, runs.Q_GOAL, viscous=runs.FV, gravity="linearised")
    D = head["stddob_damping_needed_Nm_s_rad"]
    assert head["stddob_b_needed_at_goal_Nm_s_rad"] == pytest.approx(D + runs.FV)

    def growth(d: float) -> float:
        spec = LoopSpec("stddob", inertia.constant_part(robot), 1e-5, Kp=runs.KP, Kd=runs.KD,
                        K=1.0, D=d)
        return float(linearize(spec, plant).growth)

    assert growth(0.97 * D) > 0 > growth(1.03 * D)
    # and it is not the 4.8 of 2 M̂11 (the estimate's inertia): that loop still grows
    assert growth(2 * float(np.asarray(inertia.constant_part(robot))[0, 0]) - runs.FV) > 0
