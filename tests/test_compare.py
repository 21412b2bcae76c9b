"""The tracking benchmark (tddob.compare) and ``tddob compare``.

The friction and move definitions are checked against the benchmark's own formulas
(docs/larger_arms.md); the controller outcomes against what the analysis predicts.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from tddob.cli import main
from tddob.compare import (
    CONTROLLER_KEYS,
    benchmark_moves,
    compare,
    effort_scale,
    scaled_friction,
)
from tddob.errors import ConfigError, ReferenceLimitError, UnknownNameError
from tddob.model import inertia
from tddob.references import ReferenceLimitWarning


@pytest.fixture(scope="module")
def two_link_compare():
    return compare("two_link", duration=1.5, move_time=1.0)


def test_moves_are_seeded_inside_the_limits_at_the_reach(two_link) -> None:
    a = benchmark_moves(two_link, seed=0)
    b = benchmark_moves(two_link, seed=0)
    np.testing.assert_array_equal(a["goal"], b["goal"])
    lo, hi = two_link.position_limits
    np.testing.assert_allclose(a["start"], 0.5 * (lo + hi))
    np.testing.assert_allclose(np.abs(a["goal"] - a["start"]), 0.25 * (hi - lo))
    assert np.all((a["goal"] > lo) & (a["goal"] < hi))
    # quintic peak speed 1.875 |dq| / t <= 80 % of the velocity limit
    assert np.all(1.875 * np.abs(a["goal"] - a["start"]) / a["move_time"]
                  <= 0.8 * two_link.velocity_limits + 1e-12)
    for ref in a["references"].values():
        assert ref.check(two_link) == []
    with pytest.raises(ConfigError, match="reach"):
        benchmark_moves(two_link, reach=0.7)


def test_friction_is_two_percent_of_the_effort_scale(two_link) -> None:
    Mh = inertia.constant_part(two_link)
    tau = effort_scale(two_link, Mh)
    fr = scaled_friction(two_link, Mh)
    np.testing.assert_allclose(fr.Fc, 0.02 * tau)
    np.testing.assert_allclose(np.asarray(fr.Fv) * two_link.velocity_limits, 0.02 * tau)


def test_two_link_table(two_link_compare, tmp_path) -> None:
    c = two_link_compare
    assert [(r["controller"], r["move"]) for r in c.rows] == [
        (k, m) for k in CONTROLLER_KEYS for m in ("quintic", "trapezoidal")]
    for r in c.rows:
        assert not r["diverged"] and r["diverged_at"] is None
        assert r["growth_lin"] < 0, r  # the rule's gains: every loop linearly stable
        assert r["saturated"] == 0.0
    rms = {(r["controller"], r["move"]): r["rms_error"] for r in c.rows}
    # PD is uncompensated (gravity, friction, payload): every DOB beats it
    for k in CONTROLLER_KEYS[1:]:
        assert rms[(k, "quintic")] < 0.2 * rms[("pd", "quintic")]
    df = c.to_dataframe()
    assert len(df) == 12 and {"rms_error", "max_error", "ss_error", "diverged"} <= set(df)
    paths = c.save(tmp_path)
    names = {p.name for p in paths}
    assert {"compare.json", "table.md", "rows.csv", "error_quintic.png",
            "error_trapezoidal.png", "rms.png"} <= names
    assert json.loads((tmp_path / "compare.json").read_text())["robot"] == "two_link"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporaries


def test_reproducible_and_paper_gains(two_link_compare) -> None:
    again = compare("two_link", duration=1.5, move_time=1.0, controllers=["stddob:K=1"])
    first = [r for r in two_link_compare.rows if r["controller"] == "stddob:K=1"]
    assert again.rows[0]["rms_error"] == first[0]["rms_error"]
    p = compare("two_link", duration=1.0, move_time=1.0, gains="paper",
                controllers=["pd"], moves=["quintic"])
    assert p.rows[0]["Kp"] == [80.0, 80.0] and p.rows[0]["Kd"] == [40.0, 40.0]


def test_divergence_is_detected_and_timed() -> None:
    from tddob.gains import Gains

    wild = Gains.from_omega(3000.0 * np.ones(2), 1.0)  # omega T = 3: far past the sampling bound
    c = compare("two_link", duration=1.0, move_time=1.0, gains=wild, controllers=["pd"],
                moves=["quintic"])
    assert c.rows[0]["growth_lin"] > 0 and c.rows[0]["saturated"] > 0.5
    # the error bound: PD's gravity sag passes 1 mrad early in the move
    c = compare("two_link", duration=1.0, move_time=1.0, controllers=["pd"],
                moves=["quintic"], error_bound=1e-3)
    r = c.rows[0]
    assert r["diverged"] and 0.0 < r["diverged_at"] < 1.0 and "|e| >" in r["why"]


def test_arguments_are_checked() -> None:
    with pytest.raises(UnknownNameError, match="stddob:K=1"):
        compare("two_link", controllers=["stddob:K=9"])
    with pytest.raises(ConfigError, match="gains"):
        compare("two_link", gains="fast")


def test_cli_json(tmp_path, capsys) -> None:
    rc = main(["compare", "two_link", "--json", "--out", str(tmp_path), "--duration", "1",
               "--move-time", "1", "--controllers", "pd", "stddob:K=1", "--moves", "quintic",
               "--no-plots"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert [r["controller"] for r in out["rows"]] == ["pd", "stddob:K=1"]
    assert (tmp_path / "compare.json").exists() and (tmp_path / "table.md").exists()
    assert main(["compare"]) == 2
    assert "ROBOT or --all" in capsys.readouterr().err


def test_panda_rule_gains_stable_pd_gains_not_for_stddob() -> None:
    # slower test: panda, 7 joints, short runs
    ks = ["pd", "tddob:accel=sensor", "stddob:K=1"]
    # a 1 s move is faster than the default's (80 % of the velocity limits): joint 1 peaks
    # just above its limit, refused unless asked (the one out-of-limit policy)
    with pytest.raises(ReferenceLimitError, match="panda_joint1.*velocity limit"):
        compare("panda", duration=1.0, move_time=1.0, controllers=["pd"], moves=["quintic"])
    with pytest.warns(ReferenceLimitWarning, match="velocity limit"):
        c = compare("panda", duration=1.0, move_time=1.0, controllers=ks, moves=["quintic"],
                    check_reference="warn")
    assert c.setup["tde"]["side"] == "upper"  # no constant scale meets both sides on panda
    for r in c.rows:
        assert not r["diverged"] and r["growth_lin"] < 0, r
    p = compare("panda", duration=1.0, move_time=1.0, controllers=["stddob:K=1"],
                moves=["quintic"], gains="pd", check_reference="ignore")
    assert p.rows[0]["growth_lin"] > 0  # linearly unstable with the PD rule's gains
    assert math.isfinite(p.rows[0]["rms_error"])


def test_old_controller_keys_still_work_with_a_deprecation() -> None:
    from tddob.compare import controller_key

    with pytest.warns(DeprecationWarning, match="stddob:K=2"):
        assert controller_key("stddob_k2") == "stddob:K=2"
    assert controller_key("stddob:K=2.0") == "stddob:K=2"  # the same controller, spelt otherwise
    assert controller_key("tddob:accel=sensor") == "tddob:accel=sensor"


def test_each_run_is_a_scenario(two_link_compare) -> None:
    from tddob.scenario import Scenario

    res = two_link_compare.results[("stddob:K=1", "quintic")]
    s = Scenario.from_dict(res.metadata["scenario"])
    assert s.label == "stddob" and s.tau_limit == "urdf" and s.payload["mass"] == 1.0
    np.testing.assert_array_equal(s.run().q, res.q)


def test_figures_name_the_arm_not_its_path_and_rms_is_a_dot_chart(two_link_compare, tmp_path,
                                                                    monkeypatch) -> None:
    """A compare of a URDF path: error_*.png and rms.png titles say "two_link (x.urdf)",
    never the folder; rms.png has no bars (a bar's length on a log axis means nothing)."""
    import dataclasses

    import tddob.result
    from tddob.compare import robot_label

    path = str(tmp_path / "some" / "deep" / "folder" / "two_link_copy.urdf")
    assert robot_label(path, "two_link") == "two_link (two_link_copy.urdf)"
    assert robot_label("two_link", "two_link") == "two_link"
    c = dataclasses.replace(two_link_compare, robot=path,
                            label=robot_label(path, "two_link"))
    figs = []
    real = tddob.result.subplots

    def spy(*a, **kw):
        fig, ax = real(*a, **kw)
        figs.append(fig)
        return fig, ax

    monkeypatch.setattr(tddob.result, "subplots", spy)
    c.plot(tmp_path)
    titles = [f._suptitle.get_text() for f in figs if f._suptitle is not None]
    titles += [ax.get_title() for f in figs for ax in f.axes]
    assert titles and not [t for t in titles if str(tmp_path) in t or "/" in t], titles
    rms_ax = figs[-1].axes[0]
    assert rms_ax.get_yscale() == "log" and not rms_ax.patches
    assert "two_link (two_link_copy.urdf)" in rms_ax.get_title()


def test_rows_carry_the_verdicts_fragile_flag(two_link_compare) -> None:
    """compare shows the verdict's fragile-margin flag (tddob.judgment.fragility)."""
    for r in two_link_compare.rows:
        res = two_link_compare.results[(r["controller"], r["move"])]
        pred = res.verdict.predicted or {}
        want = "; ".join(pred.get("fragile_why") or []) if pred.get("fragile") else ""
        assert r["fragile"] == want
    table = two_link_compare.table()
    assert "| margins |" in table.splitlines()[0]
    assert ("FRAGILE" in table) == any(r["fragile"] for r in two_link_compare.rows)
