"""Result: exact save/load round trip, DataFrame, plots."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from tddob.errors import ConfigError, ShapeError
from tddob.loop import simulate
from tddob.plant import Friction, Plant, Sensors
from tddob.references import Step
from tddob.result import Result


class EstimatingPD:
    acceleration = None
    ideal_gain = None

    def __init__(self):
        self.nv = 2
        self.disturbance_estimate = None

    def reset(self, q0, v0):
        self.disturbance_estimate = None

    def step(self, meas, ref):
        return 30.0 * (ref.q - meas.q) - 5.0 * meas.v

    def commit(self, tau):
        self.disturbance_estimate = np.sin(tau)


@pytest.fixture(scope="module")
def result(two_link):
    plant = Plant(two_link, friction=Friction.paper(), sensors=Sensors(position_noise=1e-4))
    return simulate(plant, EstimatingPD(), Step([1.355, 0.7854]), T=1e-3, duration=0.2,
                    q0=[0.7854, -0.7854], v0=[0, 0], seed=11)


def test_save_load_round_trip_is_exact(result, tmp_path):
    path = result.save(tmp_path / "run" / "result.npz")
    back = Result.load(path)
    assert back.equals(result)
    for name in ("t", "q", "theta", "v", "a", "tau_cmd", "tau_applied", "d_hat"):
        assert getattr(back, name).tobytes() == getattr(result, name).tobytes()
    assert back.metadata == result.metadata
    assert (back.success, back.message, back.diverged_at) == (result.success, result.message,
                                                               result.diverged_at)
    side = json.loads((tmp_path / "run" / "result.json").read_text())
    assert side["metadata"]["seed"] == 11
    assert not list((tmp_path / "run").glob(".*"))  # no temporaries left behind


def test_round_trip_without_d_hat_and_diverged(two_link, tmp_path):
    class Zero:
        acceleration = ideal_gain = disturbance_estimate = None
        nv = 2

        def reset(self, q0, v0):
            pass

        def step(self, m, r):
            return np.zeros(2)

        def commit(self, tau):
            pass

    res = simulate(Plant(two_link), Zero(), Step([0.0, 0.0]), T=1e-3, duration=1.0, v_bound=0.5)
    assert not res.success and res.d_hat is None
    back = Result.load(res.save(tmp_path / "r.npz"))
    assert back.equals(res) and back.d_hat is None and back.diverged_at == res.diverged_at


def test_equals_detects_a_change(result, tmp_path):
    back = Result.load(result.save(tmp_path / "x.npz"))
    back.tau_applied[3, 1] += 1e-15 * max(1.0, abs(back.tau_applied[3, 1]))
    assert not back.equals(result)


def test_load_refuses_other_files(tmp_path):
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(ConfigError, match="not a tddob Result"):
        Result.load(tmp_path / "other.npz")
    with pytest.raises(ConfigError, match="no such file"):
        Result.load(tmp_path / "missing.npz")


def test_shapes_checked():
    z = np.zeros((3, 2))
    with pytest.raises(ShapeError, match="tau_cmd"):
        Result(t=np.zeros(3), q=z, theta=z, v=z, a=z, tau_cmd=np.zeros((4, 2)), tau_applied=z,
               q_ref=z, v_ref=z, a_ref=z, friction=z, disturbance=z)


def test_to_dataframe(result):
    df = result.to_dataframe()
    assert len(df) == len(result)
    # one naming rule, signal[joint] [unit], for every array (was q[q0] beside v[j1])
    assert "theta[joint1] [rad]" in df.columns and "d_hat[joint2] [N m]" in df.columns
    assert "v[joint1] [rad/s]" in df.columns and "a_ref[joint2] [rad/s^2]" in df.columns
    assert df.index.name == "t [s]" and df.attrs["units"]["v[joint2] [rad/s]"] == "rad/s"
    assert not any(c.startswith("q[") for c in df.columns)  # nq == nv: q is theta
    np.testing.assert_array_equal(df["tau_applied[joint2] [N m]"].to_numpy(),
                                  result.tau_applied[:, 1])


def test_plots_written(result, tmp_path):
    fig = result.plot(tmp_path / "tracking.png")
    assert len(fig.axes) == 3 * result.nv
    result.plot_friction(tmp_path / "friction.png")
    for name in ("tracking.png", "friction.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plot_draws_into_given_axes(result):
    from matplotlib.figure import Figure

    fig = Figure()
    ax = fig.subplots()
    assert result.plot(ax=ax, label="run A") is fig
    assert [ln.get_label() for ln in ax.lines][:1] == ["run A joint1"]
    assert ax.get_ylabel() == "error [rad]"
    fig2 = Figure()
    grid = fig2.subplots(1, 3)
    assert result.plot(ax=grid, joints=[1]) is fig2 and grid[0].get_ylabel().endswith("[rad]")
    with pytest.raises(ShapeError, match="ax"):
        result.plot(ax=grid)  # 2 joints need (2, 3)


def test_load_refuses_archives_that_unpack_past_the_bound(tmp_path, monkeypatch) -> None:
    """The bound is read from the zip directory before anything is decompressed."""
    import tddob.result as R

    rng = np.random.default_rng(0)
    arrays = {"t": np.arange(50) * 1e-3, **{f: rng.standard_normal((50, 2))
                                            for f in R.ARRAY_FIELDS[1:]}}
    path = R.Result(**arrays, metadata={"robot": "two_link"}).save(tmp_path / "r.npz")
    assert R.Result.load(path).metadata["robot"] == "two_link"
    monkeypatch.setattr(R, "MAX_RESULT_BYTES", 2000)
    with pytest.raises(ConfigError, match="unpacks to"):
        R.Result.load(path)


def test_load_refuses_deeply_nested_metadata_in_one_line(tmp_path) -> None:
    import tddob.result as R

    for depth in (40, 200_000):  # past MAX_METADATA_DEPTH, and past Python's recursion
        deep = "[" * depth + "]" * depth
        p = tmp_path / f"n{depth}.npz"
        np.savez(p, t=np.zeros(3), __metadata_json__=np.array(
            '{"metadata": {"a": ' + deep + '}, "success": true, "message": "", '
            '"diverged_at": null}'))
        with pytest.raises(ConfigError, match="nested|Recursion") as info:
            R.Result.load(p)
        assert "\n" not in str(info.value)


def test_a_diverged_runs_plot_title_is_its_headline_not_the_whole_message():
    from tddob.scenario import Scenario

    # eq. (24)'s M̂ with the sensor acceleration and no torque limits: diverges at 22 ms
    r = Scenario("two_link", controller="tddob", params={"accel": "sensor"}, duration=0.1,
                 tau_limit=None).run()
    assert not r.success and r.diverged_at is not None and len(r.message) > 200
    title = r.plot()._suptitle.get_text()
    assert title.endswith(f"[DIVERGED at t = {r.diverged_at:.4g} s]") and len(title) < 90, title


# ----------------------------------------------- the metadata's JSON image, without the text
def _same_image(a, b, path="") -> None:
    """Equal with the same types everywhere (NaN equal to NaN)."""
    assert type(a) is type(b), (path, type(a), type(b))
    if isinstance(a, dict):
        assert list(a) == list(b), path
        for k in a:
            _same_image(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _same_image(x, y, f"{path}[{i}]")
    elif isinstance(a, float) and math.isnan(a):
        assert math.isnan(b), path
    else:
        assert a == b, path


def _leaves():
    from hypothesis import strategies as st

    return st.one_of(
        st.none(), st.booleans(), st.integers(-2**70, 2**70), st.floats(allow_nan=True),
        st.text(max_size=5), st.floats(allow_nan=True).map(np.float64),
        st.integers(-2**62, 2**62).map(np.int64), st.booleans().map(np.bool_),
        st.text(max_size=3).map(np.str_), st.integers(0, 3).map(lambda k: IntKind(k)),
        st.lists(st.floats(-1e3, 1e3), max_size=4).map(np.array))


class IntKind(int):
    pass


def test_json_image_is_what_the_json_round_trip_gives():
    """tddob.result.json_image against json.loads(json.dumps(x, default=...)), the form a
    Result's metadata had: the same values and types on nested dicts (str, int, float, bool
    and None keys, colliding ones too), lists, tuples, numpy scalars and arrays, NaN."""
    from hypothesis import given, settings
    from hypothesis import strategies as st

    from tddob.result import _np_default, json_image

    keys = st.one_of(st.text(max_size=3), st.integers(-3, 3), st.floats(allow_nan=True),
                     st.booleans(), st.none(), st.integers(0, 3).map(IntKind))
    tree = st.recursive(_leaves(), lambda kids: st.one_of(
        st.lists(kids, max_size=4), st.lists(kids, max_size=3).map(tuple),
        st.dictionaries(keys, kids, max_size=4)), max_leaves=30)

    @settings(max_examples=400, deadline=None)
    @given(tree)
    def check(x):
        _same_image(json_image(x), json.loads(json.dumps(x, default=_np_default)))

    check()
    for bad in ({(1, 2): 0}, {np.int64(1): 0}, {"a": [object()]}, 1j):
        with pytest.raises(TypeError):
            json.dumps(bad, default=_np_default)
        with pytest.raises(TypeError):
            json_image(bad)
