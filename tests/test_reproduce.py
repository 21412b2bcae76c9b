"""The reproduction at a coarse T: verdicts recomputed from runs, checked against the analysis."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tddob import paper
from tddob.paper import noise_study, report
from tddob.paper.loops import paper_loops
from tddob.paper.reproduce import claims_at, reproduce, thesis_claims

T_COARSE = 5e-3


@pytest.fixture(scope="module")
def coarse() -> dict:
    # h = 1 ms plant steps: coarse, fast, and still well inside every loop's time scale
    return paper.run_paper(T_COARSE, paper.LONG_HORIZON, substeps=5)


def test_verdicts_follow_the_analysis(coarse: dict) -> None:
    claims, m5, m20 = claims_at(coarse)
    v = {c["id"]: c["verdict"] for c in claims}
    assert set(v.values()) <= set(report.VERDICTS)
    rows = paper_loops(T_COARSE, n_q2=9)
    growth = {r["figure"]: max(x["growth"] for x in rows if x["figure"] == r["figure"])
              for r in rows}
    # the analysis (an independent, linear derivation) decides what the runs may show:
    # PD is stable but has no integral action -> C1 holds
    assert growth["Fig. 7"] < 0 and v["C1"] == report.REPRODUCED
    # causal TD DOB with eq. (24)'s M̂ unstable, ideal stable -> only under the idealisation
    assert growth["Fig. 8"] > 0 and growth["Fig. 8 (idealisation)"] < 0
    assert v["C2"] == report.IDEAL_ONLY
    # the STD DOB loops grow (b kd < m kp): over 20 s they cannot hold
    for fig, cid in (("Fig. 9", "C3"), ("Fig. 11", "C5")):
        assert growth[fig] > 0
        assert v[cid] != report.REPRODUCED
    assert v["C6"] == report.REPRODUCED


def test_tddob_sensor_diverges_and_safe_mhat_holds(coarse: dict) -> None:
    assert coarse["tddob_sensor"].diverged_at is not None
    assert coarse["tddob_safe"].success
    m = report.run_metrics(coarse["tddob_safe"], paper.HORIZON)
    assert all(r["e_at_end"] < 0.02 * s for r, s in zip(m, paper.steps(), strict=True))


def test_reproduce_writes_every_output(tmp_path: Path) -> None:
    res = reproduce(tmp_path, T=T_COARSE, other_T=(), recommend_controller=False, substeps=5)
    for name in ("fig6.png", "fig7.png", "fig8.png", "fig9.png", "fig10.png", "fig11.png",
                 "long_horizon.png", "errors.png", "metrics.csv", "metrics.md", "claims.json",
                 "REPORT.md"):
        assert (tmp_path / name).stat().st_size > 0, name
    doc = json.loads((tmp_path / "claims.json").read_text())
    assert [c["id"] for c in doc["claims"]] == ["C1", "C2", "C3", "C4", "C5", "C6", "C7", "C8"]
    for name in ("fig_noise.png", "fig12.png", "fig13.png", "fig_large_amplitude.png"):
        assert (tmp_path / name).stat().st_size > 0, name
    for c in doc["claims"][6:]:  # the new claims carry criterion, numbers and mechanism
        assert c["criterion"] and c["numbers"] and c["mechanism"], c["id"]
    text = (tmp_path / "REPORT.md").read_text()
    # one source: REPORT.md is claims.json rendered (every number in it comes from there)
    assert report.render_report(doc) == text
    assert doc["headline"]["c2_divergence_range_s"] == doc["claims"][1]["numbers"][
        "sensor_eq24_diverged_range_s"]
    # every claim checked at half the plant step: C1-C6 per run, C7 its runs, C8 refined
    assert set(doc["convergence"]) == set(paper.run_keys())
    assert all("verdict_at_half_step" in c["numbers"] for c in doc["claims"][:7])
    assert doc["claims"][7]["numbers"]["plant_step_check"]
    for c in res.claims:
        assert c["verdict"] in text
    # the robustness section (tddob.paper.robustness): computed rows, its figure and JSON
    assert "## Robustness: the arm that is not quite the paper's arm" in text
    rob = json.loads((tmp_path / "robustness.json").read_text())
    assert [m["stable"] for m in rob["margins"]] == [True, True, False, True]
    assert rob["margins"][3]["fragile"] and "p_unstable_interval" in rob["monte_carlo"][0]
    assert not list(tmp_path.glob(".*"))  # no temporary files left behind
    # the CLI's "Figures:" line names every figure written (errors.png, long_horizon.png too)
    from tddob.cli.reproduce import figure_files

    assert sorted(Path(p).name for p in figure_files(res.files)) == sorted(
        p.name for p in tmp_path.glob("*.png"))


def test_cli_reproduce_json(tmp_path: Path) -> None:
    out = subprocess.run(
        [sys.executable, "-m", "tddob", "reproduce", "--T", "0.005", "--substeps", "5",
         "--other-T", "--no-recommend", "--json", "--out", str(tmp_path)],
        capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    doc = json.loads(out.stdout)
    assert len(doc["claims"]) == 8 and doc["files"]["REPORT.md"].endswith("REPORT.md")


def test_readme_findings_match_the_computed_verdicts(coarse: dict) -> None:
    # the README states the verdicts; they must be what the code computes (checked here at
    # the coarse T, where the reproduction gives the same verdicts as at 1 ms)
    import re

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    short = {"reproduced": report.REPRODUCED, "not reproduced": report.NOT_REPRODUCED,
             "only under the idealisation": report.IDEAL_ONLY,
             "only within the paper's window": report.WINDOW_ONLY,
             "only at unrealistic noise": noise_study.ONLY_UNREALISTIC,
             "only with the damped STD DOB (not in the paper)": noise_study.DAMPED_ONLY}
    stated = {m.group(1): short[m.group(2).strip()]
              for m in re.finditer(r"^\| (C\d) [^|]*\| ([^|]+)\|", readme, re.M)}
    claims, _, _ = claims_at(coarse)
    # C7 and C8 turn on the plant step (Coulomb friction at rest): at the reproduction's
    # h <= 0.1 ms, C7 on the sweep's ends and the MEMS density (what its verdict reads)
    claims += thesis_claims(T_COARSE, tde={}, figures=False, half_step=False,
                            densities=(0.0, noise_study.REALISTIC_DENSITY, 1.0),
                            counts=(noise_study.BASE_COUNTS,))["claims"]
    assert stated == {c["id"]: c["verdict"] for c in claims}


def test_paper_runs_are_scenarios_that_replay_bitwise() -> None:
    """Section V's runs are built as one Scenario each (issue 13: one description of a run
    on every surface): the Result carries it, and running it again gives the same arrays."""
    from tddob.paper import RUNS, run_paper
    from tddob.scenario import Scenario

    out = run_paper(5e-3, 0.3, keys=["pd", "tddob_safe", "stddob_exact"])
    for key, res in out.items():
        s = Scenario.from_dict(res.metadata["scenario"])
        assert s.robot == "two_link" and s.tau_limit == "none" and s.seed == 0
        run = next(r for r in RUNS if r.key == key)
        assert s.controller == run.controller
        again = s.run()
        np.testing.assert_array_equal(again.q, res.q)
        np.testing.assert_array_equal(again.tau_applied, res.tau_applied)
    assert out["tddob_safe"].metadata["scenario"]["mhat_scale"] < 1.0  # alpha of tde_safe
