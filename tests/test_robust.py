"""tddob.robust and tddob.analysis.uncertain: the Monte Carlo over the uncertain arm.

Known answer (an independent derivation, docs/analysis.md's T -> 0 condition of the
undamped STD DOB): on one joint m y'' + b y' = u, the STD DOB's fast mode grows at
(Kp/Kd - b/m)/2, so the loop is unstable iff m Kp > b Kd. A joint about the vertical axis
(no gravity torque) whose link inertia is scaled by s ~ U(1, 2) (izz = 1 kg m^2 at the axis,
so m = s exactly) with b = 30, Kp = 400, Kd = 20 is unstable iff m > 1.5: probability 0.5.
"""

from __future__ import annotations

import numpy as np
import pytest

from tddob.analysis.uncertain import best_threshold, interval
from tddob.errors import ConfigError, UnknownNameError
from tddob.robust import draw, parse_vary, robust

ONE_JOINT = """<?xml version="1.0"?>
<robot name="one_joint">
  <link name="base"/>
  <link name="arm">
    <inertial><origin xyz="0 0 0"/><mass value="1"/>
      <inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="j" type="revolute"><parent link="base"/><child link="arm"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1e6" velocity="1e3"/></joint>
</robot>
"""


def test_intervals_against_their_definitions():
    lo, hi = interval(0, 20, method="clopper-pearson")
    assert lo == 0 and hi == pytest.approx(1 - 0.025 ** (1 / 20))  # exact for k = 0
    lo, hi = interval(50, 100)  # Wilson at p = 0.5: 0.5 +- z sqrt(.25/n + z^2/4n^2)/(1+z^2/n)
    z = 1.959963984540054
    h = z * np.sqrt(0.25 / 100 + z * z / 40000) / (1 + z * z / 100)
    assert (lo, hi) == pytest.approx((0.5 - h, 0.5 + h))
    with pytest.raises(ConfigError, match="k, n: expected 0 <= k <= n, got k = 5, n = 3"):
        interval(5, 3)


def test_threshold_finds_a_clean_split():
    x = np.linspace(0, 1, 11)
    b = best_threshold(x, x > 0.55)
    assert b["fails_above"] and b["accuracy"] == 1.0 and 0.5 < b["value"] < 0.6


def test_draws_are_seeded_and_vary_is_checked():
    v = [parse_vary("payload=0:2"), parse_vary("inertia=0.8:1.2"), parse_vary("Fv=3")]
    cols, X = draw(v, 2, 16, seed=3)
    assert cols == ["payload", "inertia[0]", "inertia[1]", "Fv"]
    assert np.array_equal(X, draw(v, 2, 16, seed=3)[1])
    assert X[:, 0].min() >= 0 and X[:, 0].max() <= 2 and np.all(X[:, 3] == 3)
    # Latin hypercube: one draw in each of the n strata of every parameter
    assert sorted(np.floor(X[:, 0] / 2 * 16).astype(int)) == list(range(16))
    with pytest.raises(UnknownNameError, match="vary: unknown parameter 'paylod'"):
        parse_vary("paylod=0:1")
    with pytest.raises(ConfigError, match="vary inertia: expected a scale > 0, got 0"):
        parse_vary("inertia=0:1")


def test_known_answer_probability_is_inside_the_interval(tmp_path):
    urdf = tmp_path / "one_joint.urdf"
    urdf.write_text(ONE_JOINT)
    res = robust(str(urdf), controller="stddob:K=1", vary=["inertia=1:2", "Fv=30"], n=120,
                 Kp=400.0, Kd=20.0, duration=3.0, seed=1)
    s = res.summary
    lo, hi = s["p_unstable_interval"]
    assert lo <= 0.5 <= hi, s
    # the discrete analysis' boundary at T = 1 ms is the continuous one to within draws
    assert s["predicted"]["p_rho_ge_1"] == pytest.approx(0.5, abs=0.03)
    assert s["simulated"]["agreement"] >= 0.97
    assert s["boundary"]["parameter"] == "inertia[0]" and s["boundary"]["fails_above"]
    # the runs' boundary sits a little above 1.5: just above it the mode grows too slowly
    # (15 (1/1.5 - 1/m) 1/s) to outgrow the step's decaying transient within 3 s
    assert s["boundary"]["value"] >= 1.5 and s["boundary"]["value"] <= 1.57


@pytest.mark.timeout(600)
def test_prediction_agrees_with_simulation_on_the_panda():
    """The linear prediction's probability lies in the simulated one's interval (and the
    draws mostly agree one by one): STD DOB k = 1 undamped, viscous friction 0-4."""
    res = robust("panda", controller="stddob:K=1", vary=["Fv=0:4", "payload=0:2"], n=32,
                 duration=4.0, seed=0)
    s = res.summary
    lo, hi = s["p_unstable_interval"]
    assert 0 < s["p_unstable"] < 1
    assert lo <= s["predicted"]["p_unstable"] <= hi
    assert s["simulated"]["agreement"] >= 0.85
    assert s["sensitivity"][0]["parameter"] == "Fv" and s["sensitivity"][0]["spearman"] < 0


def test_cli_robust_json_and_bad_input(capsys, tmp_path):
    import json

    from tddob.cli import main

    rc = main(["robust", "two_link", "--controller", "pd", "--vary", "payload=0:1",
               "--n", "4", "--duration", "0.2", "--json", "--out", str(tmp_path)])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and out["p_unstable"] == 0.0 and "p_unstable_interval" in out
    assert {"robust.json", "draws.csv", "robust.png"} <= {p.name for p in tmp_path.iterdir()}
    assert main(["robust", "two_link", "--vary", "payload"]) == 2
    assert "--vary: expected NAME=LO:HI or NAME=VALUE, got 'payload'" in capsys.readouterr().err
    assert main(["robust", "two_link", "--q-start", "0.7854", "--n", "2"]) == 2
    assert "start: expected shape (2,), got (1,)" in capsys.readouterr().err


def test_chunks_on_an_executor_give_the_serial_answer():
    import concurrent.futures as cf

    kw = dict(controller="stddob:K=1", vary=["Fv=0:6", "payload=0:1"], n=6, duration=0.6,
              start=[0.7854, -0.7854], goal=[1.355, 0.7854])
    serial = robust("two_link", **kw)
    with cf.ThreadPoolExecutor(2) as ex:
        pooled = robust("two_link", executor=ex, chunk=2, **kw)
    assert pooled.verdicts == serial.verdicts
    assert np.array_equal(pooled.rates, serial.rates, equal_nan=True)
