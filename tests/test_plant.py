"""Plant effects: friction, torque limits, disturbances, sensors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tddob.errors import ConfigError, ShapeError
from tddob.plant import (
    Friction,
    Plant,
    Sensors,
    SinusoidDisturbance,
    StepDisturbance,
    Stribeck,
    friction_torque,
    quantise,
)


def test_paper_friction_eq22(two_link):
    plant = Plant(two_link, friction=Friction.paper())
    v = np.array([0.5, -2.0])
    # eq. (22): f = 5 sgn(v) + 3 v
    np.testing.assert_allclose(plant.friction_torque(v), [5 + 1.5, -5 - 6.0])


def test_hard_sign_is_zero_at_rest(two_link):
    plant = Plant(two_link, friction=Friction(Fc=5.0, Fv=3.0))
    np.testing.assert_array_equal(plant.friction_torque([0.0, 0.0]), [0.0, 0.0])


def test_tanh_smoothing():
    f = friction_torque(np.array([0.01, -0.02]), 5.0, 3.0, smooth_velocity=0.01)
    np.testing.assert_allclose(f, [5 * math.tanh(1.0) + 0.03, 5 * math.tanh(-2.0) - 0.06])


def test_stribeck_starts_at_static_level():
    fr = Friction(Fc=2.0, Fv=0.0, stribeck=Stribeck(Fs=3.0, vs=0.1))
    f_small = friction_torque(np.array([1e-9]), fr.Fc, fr.Fv, Fs=3.0, vs=0.1)
    f_large = friction_torque(np.array([10.0]), fr.Fc, fr.Fv, Fs=3.0, vs=0.1)
    assert f_small[0] == pytest.approx(3.0)
    assert f_large[0] == pytest.approx(2.0)


def test_friction_per_joint_and_validation(two_link):
    plant = Plant(two_link, friction=Friction(Fc=(1.0, 2.0), Fv=0.0))
    np.testing.assert_allclose(plant.friction_torque([1.0, -1.0]), [1.0, -2.0])
    with pytest.raises(ConfigError, match="Fc"):
        Friction(Fc=-1.0)
    with pytest.raises(ConfigError, match="Fs"):
        Friction(Fc=3.0, stribeck=Stribeck(Fs=2.0, vs=0.1))
    with pytest.raises(ShapeError, match="Fc"):
        Plant(two_link, friction=Friction(Fc=(1.0, 2.0, 3.0)))


def test_torque_limits(two_link):
    # on by default: the URDF's effort limits; off only when asked (None or "none")
    np.testing.assert_array_equal(Plant(two_link).tau_limit, [1000.0, 1000.0])
    assert Plant(two_link).describe()["tau_limit_source"] == "urdf"
    for off in (None, "none"):
        assert Plant(two_link, tau_limit=off).tau_limit is None
        assert Plant(two_link, tau_limit=off).describe()["tau_limit_source"] == "off"
    urdf = Plant(two_link, tau_limit="urdf")
    np.testing.assert_array_equal(urdf.tau_limit, [1000.0, 1000.0])  # robots/two_link.urdf
    user = Plant(two_link, tau_limit=[10.0, 20.0])
    np.testing.assert_array_equal(user.saturate([50.0, -50.0]), [10.0, -20.0])
    with pytest.raises(ConfigError, match="tau_limit"):
        Plant(two_link, tau_limit=0.0)
    with pytest.raises(ConfigError, match="tau_limit"):
        Plant(two_link, tau_limit="effort")


def test_disturbances(two_link):
    step = StepDisturbance([1.0, -2.0], t0=0.5)
    sine = SinusoidDisturbance(amplitude=2.0, freq=1.0, phase=0.0)
    plant = Plant(two_link, disturbance=[step, sine, lambda t: np.array([t, 0.0])])
    np.testing.assert_allclose(plant.disturbance_torque(0.25), [2.0 + 0.25, 2.0])
    np.testing.assert_allclose(plant.disturbance_torque(0.5),
                               [1.0 + 2 * math.sin(math.pi) + 0.5, -2.0 + 2 * math.sin(math.pi)],
                               atol=1e-12)
    assert len(plant.describe()["disturbances"]) == 3


def test_disturbance_validation(two_link):
    with pytest.raises(ShapeError, match="disturbance"):
        Plant(two_link, disturbance=lambda t: np.zeros(3))
    with pytest.raises(ConfigError, match="disturbance"):
        Plant(two_link, disturbance=42)


def test_quantise():
    res = 2 * math.pi / 1000
    x = np.array([0.0, 0.4 * res, 0.6 * res, -1.6 * res])
    np.testing.assert_allclose(quantise(x, res), [0.0, 0.0, res, -2 * res])


def test_sensor_noise_reproducible_and_quantised(two_link):
    plant = Plant(two_link, sensors=Sensors(position_noise=1e-3, velocity_noise=1e-2,
                                             counts_per_rev=4096))

    def readings(seed):
        s = plant.start_sensors(1e-3, np.random.default_rng(seed))
        q, v = np.empty(2), np.empty(2)
        out = []
        for k in range(5):
            s.read(np.array([0.1 * k, 0.2]), np.array([1.0, -1.0]), q, v)
            out.append(np.concatenate([q, v]))
        return np.array(out)

    a, b, c = readings(1), readings(1), readings(2)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    res = 2 * math.pi / 4096
    np.testing.assert_allclose(a[:, :2] / res, np.rint(a[:, :2] / res), atol=1e-9)


def test_velocity_by_difference(two_link):
    plant = Plant(two_link, sensors=Sensors(velocity="difference"))
    T = 0.01
    s = plant.start_sensors(T, np.random.default_rng(0))
    q, v = np.empty(2), np.empty(2)
    s.reset(np.array([0.0, 1.0]), np.array([2.0, -3.0]), q, v)
    np.testing.assert_allclose(v, [2.0, -3.0])  # the first difference is v0
    s.read(np.array([0.05, 1.0]), np.zeros(2), q, v)
    np.testing.assert_allclose(v, [5.0, 0.0])  # (0.05 - 0) / 0.01, the true v ignored


def test_sensors_validation(two_link):
    with pytest.raises(ConfigError, match="resolution"):
        Sensors(counts_per_rev=100, resolution=0.1)
    with pytest.raises(ConfigError, match="velocity"):
        Sensors(velocity="guess")  # type: ignore[arg-type]
    with pytest.raises(ShapeError):
        Plant(two_link, sensors=Sensors(position_noise=(1.0, 2.0, 3.0)))


def test_exact_sensors_need_no_generator(two_link):
    """A run with exact sensors makes no Generator (nothing is drawn): start_sensors takes
    None then; sensors that draw noise refuse it."""
    assert Plant(two_link).start_sensors(1e-3, None) is None
    noisy = Plant(two_link, sensors=Sensors(position_noise=1e-3))
    with pytest.raises(ValueError, match="rng is required"):
        noisy.start_sensors(1e-3, None)
    assert noisy.start_sensors(1e-3, np.random.default_rng(0)) is not None
