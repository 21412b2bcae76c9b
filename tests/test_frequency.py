"""tddob.analysis.frequency and .continuous: closed-loop frequency responses and margins.

Oracles: the real controller classes of ``tddob.controllers`` stepped against the exact
ZOH plant with noise, disturbance and reference inputs (a readable loop, below); the
eigenvalues of ``tddob.analysis.linearize``; for the margins, a plant whose actuator gain
is scaled by the gain margin (M/k y'' + B/k y' + Kg/k y = u, built with ``linearize``
only) must sit on the unit circle; the paper's printed eq. (12), (13), (16), (21).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from law_oracle import LawController  # tests/law_oracle.py (the slow readable oracle)
from tddob.analysis import LinearPlant, LoopSpec, discretize, linearize
from tddob.analysis.continuous import (
    convergence,
    discrete_counterparts,
    paper_forms,
    relative_errors,
)
from tddob.analysis.frequency import (
    CHANNELS,
    INPUTS,
    delay_growth,
    delayed_loop,
    disturbance_rejection,
    frequency_response,
    loop_io,
    noise_to_torque_gain,
    stability_margins,
)
from tddob.controllers import build
from tddob.controllers.base import Measurement, ReferenceSample
from tddob.errors import ConfigError
from tddob.model import inertia
from tddob.model.robot import Robot
from tddob.paper.frequency import paper_frequency
from test_loop import pid_registered  # noqa: F401  (the extra law; tests/ on sys.path)

MH24 = np.array([[2.4, 0.8], [0.8, 0.8]])  # eq. (24)
GOAL = [1.355, 0.7854]


@pytest.fixture(scope="module")
def plant2() -> LinearPlant:
    return LinearPlant.from_robot(Robot.from_name("two_link"), GOAL, viscous=3.0,
                                  gravity="linearised")


LAWS: list[tuple[str, dict]] = [
    ("pd", {}), ("ct", {}), ("tddob", {"accel": "sensor"}), ("tddob", {"accel": "ideal"}),
    ("tddob", {"accel": "estimated", "estimator": "velocity", "accel_cutoff": 300.0}),
    ("tddob", {"accel": "estimated", "estimator": "position", "accel_cutoff": None}),
    ("stddob", {"K": [2.0, 1.5], "D": [4.0, 2.0], "K_side": "right"}),
    ("stddob_exact", {"K": 1.0}), ("dob", {"g": 150.0}),
]


def _controller(name: str, params: dict, plant: LinearPlant, T: float, Mh: np.ndarray):
    """The real controller class (the oracles ct / stddob_exact: LawController, which
    takes M and Kg from the linear plant, as the linearised oracle law does)."""
    if name in ("ct", "stddob_exact"):
        return LawController(LoopSpec(name, None, T, njoints=plant.nv, **params), plant)
    return build(name, nv=plant.nv, Mhat=Mh, T=T, Kp=80.0, Kd=40.0, **params)


def _oracle_run(ctrl, plant: LinearPlant, T: float, w: np.ndarray) -> dict[str, np.ndarray]:
    """Step ``ctrl`` against the exact ZOH plant, inputs w (K, 7, nv) as INPUTS."""
    n = plant.nv
    Ad, Bd = discretize(plant, T)
    Minv = np.linalg.inv(plant.M)
    x = np.zeros(2 * n)
    u_prev = np.zeros(n)
    ctrl.reset(np.zeros(n), np.zeros(n))
    out = {k: [] for k in ("y", "e", "u")}
    for k, wk in enumerate(w):
        r, rv, ra, nq, nv_, na, d = wk
        y, v = x[:n], x[n:]
        a = None
        if ctrl.acceleration == "sensor":
            a = Minv @ (u_prev + d - plant.B @ v - plant.Kg @ y) + na
        tau = np.array(ctrl.step(Measurement(k * T, y + nq, v + nv_, a),
                                 ReferenceSample(r, rv, ra)), dtype=float)
        if ctrl.acceleration == "ideal":
            G = np.asarray(ctrl.ideal_gain)
            acc = np.linalg.solve(plant.M + G, tau - plant.B @ v - plant.Kg @ y + d)
            tau = tau - G @ acc
        ctrl.commit(tau.copy())
        out["y"].append(y.copy())
        out["e"].append(r - y)
        out["u"].append(tau)
        x = Ad @ x + Bd @ (tau + d)
        u_prev = tau
    return {k: np.array(v) for k, v in out.items()}


@pytest.mark.parametrize(("name", "params"), LAWS, ids=[f"{n}-{i}" for i, (n, _) in
                                                       enumerate(LAWS)])
def test_io_matrices_match_the_real_controllers(name: str, params: dict,
                                                plant2: LinearPlant) -> None:
    """Random reference, noise and disturbance inputs: the state-space outputs equal the
    real controller class stepped against the exact plant, to 1e-9 of each signal's scale."""
    T = 1e-3
    rng = np.random.default_rng(7)
    w = rng.standard_normal((40, len(INPUTS), 2)) * np.array(
        [1e-2, 1e-1, 1.0, 1e-4, 1e-3, 1e-1, 1.0])[None, :, None]
    io = loop_io(LoopSpec(name, None if name in ("ct", "stddob_exact") else MH24, T,
                          njoints=2, **params), plant2)
    z = np.zeros(io.A.shape[0])
    got = []
    for wk in w:
        flat = wk.reshape(-1)
        got.append(io.C @ z + io.D @ flat)
        z = io.A @ z + io.B @ flat
    got = np.array(got)
    ref = _oracle_run(_controller(name, params, plant2, T, MH24), plant2, T, w)
    for i, key in enumerate(("y", "e", "u")):
        sl = got[:, 2 * i:2 * i + 2]
        scale = np.max(np.abs(ref[key]))
        np.testing.assert_allclose(sl, ref[key], atol=1e-9 * scale, rtol=0, err_msg=key)


@pytest.mark.parametrize(("name", "params"), LAWS, ids=[f"{n}-{i}" for i, (n, _) in
                                                       enumerate(LAWS)])
def test_poles_are_the_eigenvalues_and_the_opened_loop_closes_back(
        name: str, params: dict, plant2: LinearPlant) -> None:
    spec = LoopSpec(name, None if name in ("ct", "stddob_exact") else MH24, 1e-3,
                    njoints=2, **params)
    lam = linearize(spec, plant2).eigenvalues
    io = loop_io(spec, plant2)
    poles = io.statespace().poles()
    np.testing.assert_allclose(np.sort_complex(poles), np.sort_complex(lam), atol=1e-9)
    # closing tau_in = tau_cmd around the opened loop gives the same eigenvalues
    W = np.linalg.inv(np.eye(2) - io.D_open)
    Acl = io.A_open + io.B_open @ W @ io.C_open
    mu = np.linalg.eigvals(Acl)
    extra = len(mu) - len(lam)
    assert extra == (2 if (name, params.get("accel")) == ("tddob", "sensor") else 0)
    mu = mu[np.argsort(np.abs(mu))][extra:]  # the extra ones (a delay state) are 0
    np.testing.assert_allclose(np.sort_complex(mu), np.sort_complex(lam), atol=1e-8)


@pytest.mark.parametrize(("name", "params", "mhat"), [
    ("pd", {}, 1.0), ("tddob", {"accel": "sensor"}, 0.7), ("tddob", {"accel": "ideal"}, 1.5),
    ("stddob", {"K": 1.0, "D": 8.0}, 1.0), ("dob", {"g": 80.0}, 1.2),
    ("tddob", {"accel": "estimated", "accel_cutoff": 300.0}, 0.7)])
def test_gain_margin_puts_a_scaled_actuator_on_the_unit_circle(name: str, params: dict,
                                                               mhat: float) -> None:
    """Actuator gain k: the plant m y'' + b y' = k u is the plant m/k, b/k (the sensors
    see the true acceleration either way); at k = GM the loop has rho = 1. The phase
    margin: |L| = 1 and arg L = -180 deg + PM at the gain crossover (numpy, not
    python-control)."""
    m, b, T = 1.0, 3.0, 1e-3
    spec = LoopSpec(name, [[mhat]], T, **params)
    plant = LinearPlant.scalar(m, b)
    assert linearize(spec, plant).stable
    (mg,) = stability_margins(spec, plant)
    assert mg["closed_loop_stable"] and mg["open_loop_unstable_poles"] == 0
    k = mg["gain_margin"]
    if k is None:  # no phase crossover: the ideal TD DOB is stable for every m̂ > 0
        assert name == "tddob" and params["accel"] == "ideal"
        for kk in (1e-2, 10.0, 1e3):
            assert linearize(spec, LinearPlant.scalar(m / kk, b / kk)).stable
    else:
        for f, want in ((1 - 1e-3, True), (1 + 1e-3, False)):
            if k < 1:  # a gain-reduction margin: unstable below it
                want = not want
            scaled = LinearPlant.scalar(m / (k * f), b / (k * f))
            assert linearize(spec, scaled).stable is want, (k, f)
    if mg["phase_margin_deg"] is not None:
        io = loop_io(spec, plant)
        z = np.exp(1j * 2 * math.pi * mg["gain_crossover_hz"] * T)
        N = io.A_open.shape[0]
        L = -(io.C_open @ np.linalg.solve(z * np.eye(N) - io.A_open, io.B_open)
              + io.D_open)[0, 0]
        assert abs(abs(L) - 1) < 1e-6
        pm = (math.degrees(np.angle(L)) + 180.0) % 360.0
        assert pm == pytest.approx(mg["phase_margin_deg"] % 360.0, abs=1e-4)


def test_frequency_response_matches_the_unit_circle_evaluation(plant2: LinearPlant) -> None:
    """python-control's response equals C (zI - A)^-1 B + D at z = e^{jwT} (numpy), and
    the reference channel combines q_d, q̇_d, q̈_d as j w powers."""
    spec = LoopSpec("tddob", MH24 * 0.5, 1e-3, accel="sensor")
    f = np.array([0.3, 3.0, 30.0, 300.0])
    fr = frequency_response(spec, plant2, f=f)
    io = loop_io(spec, plant2)
    N = io.A.shape[0]
    for i, fi in enumerate(f):
        w = 2 * math.pi * fi
        z = np.exp(1j * w * 1e-3)
        R = np.linalg.solve(z * np.eye(N) - io.A, io.B)
        H = io.C @ R + io.D
        def blk(o: int, name: str, H: np.ndarray = H, n: int = 2) -> np.ndarray:
            j = INPUTS.index(name) * n
            return H[o * n:(o + 1) * n, j:j + n]

        np.testing.assert_allclose(fr.channels["disturbance_to_error"][:, :, i], blk(1, "d"),
                                   rtol=1e-9)
        ref = blk(0, "r") + 1j * w * blk(0, "rv") - w * w * blk(0, "ra")
        np.testing.assert_allclose(fr.channels["reference_to_position"][:, :, i], ref,
                                   rtol=1e-9)
        np.testing.assert_allclose(fr.channels["acceleration_noise_to_torque"][:, :, i],
                                   blk(2, "n_a"), rtol=1e-9)
    assert set(fr.summary()["channels"]) == set(CHANNELS)


def test_noise_rms_is_the_simulated_torque_rms() -> None:
    """The H2 number of noise_to_torque_gain: torque RMS per unit white position noise,
    checked against a long seeded simulation of the same state-space loop (Monte Carlo,
    3 % at 200k samples)."""
    spec = LoopSpec("tddob", [[0.7]], 1e-3, accel="estimated", estimator="position",
                    accel_cutoff=200.0)
    plant = LinearPlant.scalar(1.0, 3.0)
    g = noise_to_torque_gain(spec, plant)
    assert g["acceleration"] is None and g["stable"]
    io = loop_io(spec, plant)
    rng = np.random.default_rng(3)
    Cu, Bq, Dq = io.block("u", "n_q")
    z = np.zeros(io.A.shape[0])
    acc = 0.0
    K = 200_000
    noise = rng.standard_normal(K)
    for k in range(K):
        acc += float((Cu @ z + Dq[:, 0] * noise[k])[0]) ** 2
        z = io.A @ z + Bq[:, 0] * noise[k]
    assert math.sqrt(acc / K) == pytest.approx(g["position"]["rms"][0], rel=0.03)
    # the second difference over T^2 makes position noise cost ~M̂/T^2 at Nyquist
    assert g["position"]["nyquist"][0] > 1e4


def test_disturbance_rejection_static_gain_is_the_inverse_stiffness(plant2) -> None:
    """PD at the goal: e/d at low frequency -> (M̂ Kp + Kg)^-1 (hand statics; the diagonal)."""
    spec = LoopSpec("pd", MH24, 1e-3)
    d = disturbance_rejection(spec, plant2, f_probe=(1e-3,))
    want = np.diag(np.linalg.inv(MH24 * 80.0 + plant2.Kg))
    np.testing.assert_allclose([row[0] for row in d["at_probe"]], want, rtol=1e-3)


def test_paper_frequency_rows_and_figure() -> None:
    out = paper_frequency(1e-3, figure=True)
    rows = {r["figure"]: r for r in out["loops"]}
    assert rows["Fig. 7"]["stable"] and not rows["Fig. 10"]["stable"]
    # unstable loops have no RMS (no stationary response); stable ones do
    assert rows["Fig. 10"]["noise_to_torque"]["position"]["rms"] is None
    assert all(x > 0 for x in rows["Fig. 7"]["noise_to_torque"]["position"]["rms"])
    # only the TD DOB with an accelerometer has an acceleration-noise channel
    assert rows["Fig. 8"]["noise_to_torque"]["acceleration"] is not None
    assert rows["Fig. 7"]["noise_to_torque"]["acceleration"] is None
    # PD keeps a one-sample actuator delay stable; the ideal loop has no delayed form
    assert rows["Fig. 7"]["one_sample_delay_growth"] < 0
    assert rows["Fig. 8 (idealisation)"]["one_sample_delay_growth"] is None
    assert out["figure"] is not None
    import matplotlib.pyplot as plt

    plt.close(out["figure"])


def test_bad_frequencies_are_refused(plant2: LinearPlant) -> None:
    spec = LoopSpec("pd", MH24, 1e-3)
    with pytest.raises(ConfigError, match="Nyquist"):
        frequency_response(spec, plant2, f=[1.0, 600.0])
    with pytest.raises(ConfigError, match="f_probe"):  # refused, not dropped
        disturbance_rejection(spec, plant2, f_probe=(1.0, 500.0))
    with pytest.raises(ConfigError, match="where"):
        paper_frequency(1e-3, where="middle")


# ---------------------------------------------------- the paper's continuous forms, T -> 0
def _rates(errs: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    return {k: np.log2(errs[-2][k] / errs[-1][k]) for k in errs[0]}


def test_discrete_responses_converge_to_the_paper_forms() -> None:
    """At 0.5-5 Hz (Nyquist 4-8 kHz): the relative error |discrete - paper| / |paper|
    halves (rate 1) or quarters (rate 2) with T. Measured: eq. 12 Y/R rate 1 (the ZOH's
    half-sample delay); eq. 13 Y/R, Y/D and eq. 21 rate 2. Eq. 12 Y/D and eq. 16 do not
    converge for the ``sensor`` accelerometer: see the next test (a reading question)."""
    f = np.array([0.5, 2.0, 5.0])
    p = {"m": 1.0, "mhat": 0.8, "kp": 80.0, "kd": 40.0, "b": 3.0}
    errs = [relative_errors(f, T, **p) for T in (2.5e-4, 1.25e-4, 6.25e-5)]
    r = _rates(errs)
    np.testing.assert_allclose(r["eq12 Y/R"], 1.0, atol=0.02)
    for key in ("eq13 Y/R", "eq13 Y/D", "eq21 E/tau"):
        np.testing.assert_allclose(r[key], 2.0, atol=0.02)
        assert np.all(errs[-1][key] < 1e-5)
    assert np.all(errs[-1]["eq12 Y/R"] < 1e-3)


def test_eq12_disturbance_path_is_the_delayed_accelerometer_reading() -> None:
    """Eq. (12)'s Y/D (and eq. 16's E/tau) take the acceleration one period late, ÿ(t-T)
    (eq. 9). The project's accelerometer reads d(t_k) at t_k: its disturbance response is
    (1 - m̂/m) times eq. (12)'s as T -> 0 (measured; 0 for m̂ = m: the residual of the
    delayed reading is what eq. 12 keeps). Read literally ("delayed", b = 0), the
    discrete loop converges to eq. (12) at rate 1."""
    f = np.array([0.5, 2.0, 5.0])
    for mhat in (0.5, 0.8, 1.5):
        p = {"m": 1.0, "mhat": mhat, "kp": 80.0, "kd": 40.0, "b": 3.0}
        a = paper_forms(f, T=6.25e-5, **p)
        d = discrete_counterparts(f, T=6.25e-5, **p)
        for key in ("eq12 Y/D", "eq16 E/tau"):
            np.testing.assert_allclose(d[key] / a[key], 1 - mhat, atol=2e-3)
    p = {"m": 1.0, "mhat": 0.8, "kp": 80.0, "kd": 40.0}
    errs = [relative_errors(f, T, accelerometer="delayed", **p)
            for T in (2.5e-4, 1.25e-4, 6.25e-5)]
    r = _rates(errs)
    for key in ("eq12 Y/R", "eq12 Y/D", "eq16 E/tau"):
        np.testing.assert_allclose(r[key], 1.0, atol=0.02)
        assert np.all(errs[-1][key] < 1e-3)
    c = convergence()  # what `analyze --freq` and the report print: the same numbers
    np.testing.assert_allclose(c["readings"]["sensor"]["eq21 E/tau"]["rate"], 2.0, atol=0.02)
    np.testing.assert_allclose([x[0] for x in c["sensor_over_eq12_YD"]],
                               c["one_minus_mhat_over_m"], atol=2e-3)
    with pytest.raises(ConfigError, match="b = kg = 0"):
        relative_errors(f, 1e-3, accelerometer="delayed", m=1.0, mhat=0.8, kp=80.0,
                        kd=40.0, b=3.0)


def test_cli_analyze_freq(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    import json

    from tddob.cli import main

    assert main(["analyze", "two_link", "--controller", "stddob", "--param", "D=10",
                 "--param", "K=2", "--freq", "--json", "--out", str(tmp_path)]) == 0
    d = json.loads(capsys.readouterr().out)
    fr = d["frequency"]
    assert fr["png"] == "bode_stddob.png" and (tmp_path / fr["png"]).stat().st_size > 0
    (loop,) = fr["loops"]
    assert set(loop["channels"]) == set(CHANNELS) - {"acceleration_noise_to_torque"}
    assert len(loop["curves"]["disturbance_to_error"]["gain"]) == 2
    assert len(loop["f"]) == len(loop["curves"]["disturbance_to_error"]["gain"][0])
    assert {m["joint"] for m in loop["margins"]} == {0, 1}
    assert main(["analyze", "two_link", "--freq", "--T", "1e-3", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["paper_forms"]["readings"]["delayed"]["eq12 Y/D"]["rate"][0] == pytest.approx(
        1.0, abs=0.02)
    (sec,) = d["paper_frequency"]
    assert sec["T"] == 1e-3 and sec["png"] is None
    assert [r["figure"] for r in sec["loops"]][:3] == ["Fig. 7", "Fig. 8 (idealisation)",
                                                       "Fig. 8"]


@pytest.mark.parametrize("spec", [
    LoopSpec("pd", [[1.0]], 1e-3), LoopSpec("pd", [[1.0]], 1e-3, Kp=400.0, Kd=120.0),
    LoopSpec("tddob", [[0.7]], 1e-3), LoopSpec("tddob", [[1.3]], 1e-3),
    LoopSpec("stddob", [[1.0]], 1e-3, D=8.0), LoopSpec("dob", [[1.2]], 1e-3, g=80.0),
    LoopSpec("tddob", [[0.7]], 1e-3, accel="estimated", accel_cutoff=300.0)],
    ids=lambda s: s.label)
def test_delay_margin_brackets_whole_sample_delays(spec: LoopSpec) -> None:
    """A delay of floor(DM) samples at the actuator keeps the loop stable and ceil(DM)
    destabilises it (DM = the delay margin in samples; measured 0.22 to 39)."""
    plant = LinearPlant.scalar(1.0, 3.0)
    (mg,) = stability_margins(spec, plant)
    dm = mg["delay_margin_samples"]
    assert dm is not None and abs(dm - round(dm)) > 0.05
    if math.floor(dm) >= 1:
        assert delay_growth(spec, plant, math.floor(dm)) < 0.0
    assert delay_growth(spec, plant, math.ceil(dm)) > 0.0
    # zero samples is the closed loop itself (the accelerometer's extra state aside)
    lam = np.linalg.eigvals(delayed_loop(spec, plant, 0))
    lam = lam[np.argsort(np.abs(lam))][len(lam) - len(linearize(spec, plant).eigenvalues):]
    np.testing.assert_allclose(np.sort_complex(lam),
                               np.sort_complex(linearize(spec, plant).eigenvalues), atol=1e-8)


def test_loop_gain_curves_cross_where_the_margins_say(plant2: LinearPlant) -> None:
    """The plotted/JSON loop gain L_j is the margins' loop: |L_j| = 1 at the reported gain
    crossover (evaluated there) and the figure has the two loop axes."""
    spec = LoopSpec("tddob", MH24 * 0.5, 1e-3, accel="sensor")
    fr = frequency_response(spec, plant2)
    assert fr.loop is not None and fr.loop.shape == (2, len(fr.f))
    for j, m in enumerate(fr.margins):
        if m["gain_crossover_hz"] is None:
            continue
        at = frequency_response(spec, plant2, f=[m["gain_crossover_hz"]])
        assert abs(abs(at.loop[j, 0]) - 1.0) < 1e-6  # type: ignore[index]
    fig = fr.plot()
    assert len(fig.axes) == len(CHANNELS) + 2
    import matplotlib.pyplot as plt

    plt.close(fig)
    assert "loop_gain" in fr.to_dict()["curves"]
    df = fr.to_dataframe()
    assert set(df["channel"]) == set(CHANNELS) | {"loop_gain"}
    sel = df[(df["channel"] == "disturbance_to_error") & (df["joint"] == 1)]
    np.testing.assert_allclose(sel["gain"], fr.gain("disturbance_to_error")[1])


# ------------------------------------------------ a registered law gets them as it is
@pytest.mark.usefixtures("pid_registered")
def test_a_registered_law_gets_frequency_responses(plant2: LinearPlant) -> None:
    """A PD + integral law added as one registry row (no change here): its input/output
    matrices match the controller stepped against the exact plant, and its margins are
    computed (the analysis reads the law's named signals, not its name). The law and its
    registration are test_loop's (``pid_test``)."""
    T = 1e-3

    def make() -> Any:
        return build("pid_test", nv=2, Mhat=MH24, T=T, Kp=80.0, Kd=40.0, Ki=30.0)

    io = loop_io(make(), plant2)
    rng = np.random.default_rng(5)
    w = rng.standard_normal((30, len(INPUTS), 2)) * 1e-2
    z = np.zeros(io.A.shape[0])
    got = []
    for wk in w:
        got.append(io.C @ z + io.D @ wk.reshape(-1))
        z = io.A @ z + io.B @ wk.reshape(-1)
    ref = _oracle_run(make(), plant2, T, w)
    np.testing.assert_allclose(np.array(got)[:, 4:6], ref["u"],
                               atol=1e-9 * np.abs(ref["u"]).max(), rtol=0)
    fr = frequency_response(io, plant2)
    assert fr.stable and len(fr.margins) == 2 and not fr.reads_acceleration
    # integral action: a constant disturbance leaves no error (|e/d| -> 0 at DC)
    low = fr.gain("disturbance_to_error")[:, 0]
    pd = frequency_response(LoopSpec("pd", MH24, T), plant2).gain("disturbance_to_error")
    assert np.all(low < 0.3 * pd[:, 0])  # Ki / (2 pi 0.01 Hz) ~ 6 Kp


def test_bode_gives_each_joint_its_colour_and_its_name(two_link):
    """bode_stddob.png drew every joint in one colour, labelled by number (issue 23)."""
    plant = LinearPlant.from_robot(two_link, [1.355, 0.7854], viscous=3.0)
    spec = LoopSpec("stddob", inertia.constant_part(two_link), 1e-3, K=1.0, D=10.0)
    fr = frequency_response(spec, plant, n=40, joint_names=two_link.joint_names)
    fig = fr.plot()
    lines = fig.axes[0].get_lines()
    assert [ln.get_label() for ln in lines] == list(two_link.joint_names)
    assert len({ln.get_color() for ln in lines}) == two_link.nv
