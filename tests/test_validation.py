# mypy: disable-error-code="arg-type,misc,attr-defined"
# (the cases pass wrong types on purpose)
"""Bad inputs at every public entry point: a TddobError, one line, naming the parameter.

The table below calls the public API (``tddob.__all__``, ``tddob.controllers.build`` for
every registered controller, Plant / Friction / Sensors / disturbances, the references,
``simulate``'s keyword arguments, the inertia extractors, ``Result.load`` on broken
files, the metrics, the viz entry points) with NaN, inf, negative, wrong-shape,
wrong-type, unknown-name and bool-for-int arguments. Each case names the parameter the
message must mention. A second test checks that every callable of ``tddob.__all__`` is
exercised by at least one case, so a new export without validation cases fails here.
"""

from __future__ import annotations

import math
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import tddob
from tddob import metrics
from tddob.controllers import CONTROLLERS, build
from tddob.errors import ReferenceLimitError, TddobError, UnknownNameError
from tddob.loop import simulate
from tddob.model import inertia
from tddob.model.robot import Payload, Robot
from tddob.plant import (
    Friction,
    Interface,
    Plant,
    Sensors,
    SinusoidDisturbance,
    StepDisturbance,
    Stribeck,
)
from tddob.references import Quintic, Sinusoid, Step, Trapezoidal, WaypointSpline
from tddob.result import Result

NAN, INF = math.nan, math.inf
MHAT = np.array([[2.4, 0.8], [0.8, 0.8]])  # the paper's eq. (24)
Q0 = np.array([0.7854, -0.7854])
QD = np.array([1.355, 0.7854])


# --------------------------------------------------------------------------- fixtures
_ROBOT: Robot | None = None


def robot() -> Robot:
    global _ROBOT
    if _ROBOT is None:
        _ROBOT = Robot.from_name("two_link")
    return _ROBOT


def pd(**kw: Any) -> Any:
    args = {"nv": 2, "Mhat": MHAT, "T": 1e-3, "Kp": 80.0, "Kd": 40.0}
    args.update(kw)
    return build("pd", **args)


def ctl_args(name: str, **kw: Any) -> dict[str, Any]:
    """Valid build() arguments for controller ``name``, updated by ``kw``."""
    args: dict[str, Any] = {"nv": 2, "T": 1e-3, "Kp": 80.0, "Kd": 40.0}
    if CONTROLLERS[name].needs_robot:
        args["robot"] = robot()
    else:
        args["Mhat"] = MHAT
    args.update(kw)
    return args


def sim(**kw: Any) -> Result:
    args: dict[str, Any] = {"T": 1e-3, "duration": 0.005}
    args.update(kw)
    plant = args.pop("plant") if "plant" in args else Plant(robot())
    controller = args.pop("controller") if "controller" in args else pd()
    reference = args.pop("reference") if "reference" in args else Step(QD)
    return simulate(plant, controller, reference, **args)


_SAVED: dict[str, Path] = {}


def saved_result(tmp: Path) -> Path:
    """A real saved Result (tiny run) to corrupt."""
    if "path" not in _SAVED or not _SAVED["path"].exists():
        _SAVED["path"] = sim().save(tmp / "good.npz")
    return _SAVED["path"]


def write(tmp: Path, name: str, data: bytes) -> Path:
    p = tmp / name
    p.write_bytes(data)
    return p


def truncated(tmp: Path) -> Path:
    data = saved_result(tmp).read_bytes()
    return write(tmp, "truncated.npz", data[: len(data) // 2])


def bad_metadata(tmp: Path) -> Path:
    import io

    buf = io.BytesIO()
    np.savez(buf, t=np.zeros(1), __metadata_json__=np.array("{not json"))
    return write(tmp, "badmeta.npz", buf.getvalue())


def wrong_metadata(tmp: Path) -> Path:
    import io

    buf = io.BytesIO()
    np.savez(buf, t=np.zeros(1), __metadata_json__=np.array("[1, 2]"))
    return write(tmp, "wrongmeta.npz", buf.getvalue())


def missing_arrays(tmp: Path) -> Path:
    import io
    import json

    header = {"format": 1, "success": True, "message": "", "diverged_at": None, "metadata": {}}
    buf = io.BytesIO()
    np.savez(buf, t=np.zeros(3), __metadata_json__=np.array(json.dumps(header)))
    return write(tmp, "missing.npz", buf.getvalue())


def pickled(tmp: Path) -> Path:
    import io

    buf = io.BytesIO()
    np.savez(buf, t=np.array([object()], dtype=object))
    return write(tmp, "pickled.npz", buf.getvalue())


def zip_of_junk(tmp: Path) -> Path:
    p = tmp / "junk.npz"
    with zipfile.ZipFile(p, "w") as z:
        z.writestr("t.npy", b"not an npy file")
    return p


class NoStep:
    nv = 2
    acceleration = None

    def reset(self, q0: Any, v0: Any) -> None: ...

    def commit(self, tau: Any) -> None: ...


# ------------------------------------------------------------------------------- table
@dataclass(frozen=True)
class Case:
    id: str
    call: Callable[[Path], Any]
    param: str
    covers: str = ""  # the tddob.__all__ name this case exercises
    error: type[BaseException] = TddobError
    xfail: str = ""  # a reason, for a fix that belongs to another module's owner


CASES: list[Case] = []


def case(id: str, param: str, covers: str = "", error: type[BaseException] = TddobError
         ) -> Callable[[Callable[[Path], Any]], Callable[[Path], Any]]:
    def deco(fn: Callable[[Path], Any]) -> Callable[[Path], Any]:
        CASES.append(Case(id, fn, param, covers, error))
        return fn
    return deco


def add(id: str, param: str, fn: Callable[[], Any], covers: str = "",
        error: type[BaseException] = TddobError, xfail: str = "") -> None:
    CASES.append(Case(id, lambda tmp: fn(), param, covers, error, xfail))


# Robot ------------------------------------------------------------------------------
add("robot-unknown-name", "robot", lambda: Robot.from_name("two_lnk"), "Robot", UnknownNameError)
add("robot-name-wrong-type", "name", lambda: Robot.from_name(["two_link"]), "Robot")
add("robot-name-none", "name", lambda: Robot.from_name(None), "Robot")  # type: ignore[arg-type]
add("robot-urdf-missing", "urdf", lambda: Robot.from_urdf("/nonexistent/arm.urdf"), "Robot")
add("robot-urdf-wrong-type", "path_or_xml", lambda: Robot.from_urdf(3.5), "Robot")  # type: ignore
add("robot-lock-unknown", "locked_joints",
    lambda: Robot.from_name("two_link", locked_joints=["joint3"]), "Robot", UnknownNameError)
add("robot-lock-string", "locked_joints",
    lambda: Robot.from_name("two_link", locked_joints="joint1"), "Robot")
add("robot-M-nan", "q", lambda: robot().mass_matrix([NAN, 0.0]), "Robot")
add("robot-M-shape", "q", lambda: robot().mass_matrix([0.0, 0.0, 0.0]), "Robot")
add("robot-M-type", "q", lambda: robot().mass_matrix("zero"), "Robot")
add("robot-h-inf-v", "v", lambda: robot().nonlinear_effects(Q0, [INF, 0.0]), "Robot")
add("robot-g-shape", "q", lambda: robot().gravity([[0.0, 0.0]]), "Robot")
add("robot-fd-tau-type", "tau", lambda: robot().forward_dynamics(Q0, [0, 0], "x"), "Robot")
add("robot-fd-tau-none", "tau", lambda: robot().forward_dynamics(Q0, [0, 0], None), "Robot")
add("robot-id-a-shape", "a", lambda: robot().inverse_dynamics(Q0, [0, 0], [0]), "Robot")
add("robot-configuration-nan", "theta", lambda: robot().configuration([0.0, NAN]), "Robot")
add("robot-coordinates-shape", "q", lambda: robot().coordinates(np.zeros(5)), "Robot")
add("robot-random-rng-type", "rng", lambda: robot().random_configuration(3), "Robot")
add("robot-random-coordinates-rng-type", "rng", lambda: robot().random_coordinates("x"),
    "Robot")
add("robot-payload-negative", "mass", lambda: robot().with_payload(-1.0), "Robot")
add("robot-payload-nan", "mass", lambda: robot().with_payload(NAN), "Robot")
add("robot-payload-frame", "frame", lambda: robot().with_payload(1.0, "tol"), "Robot",
    UnknownNameError)
add("robot-payload-frame-type", "frame", lambda: robot().with_payload(1.0, 7), "Robot")
add("robot-payload-com-shape", "com", lambda: robot().with_payload(1.0, com=[0, 0]), "Robot")
add("robot-payload-inertia-neg", "inertia",
    lambda: robot().with_payload(1.0, inertia=-np.eye(3)), "Robot")
add("robot-scale-zero", "scale", lambda: robot().with_scaled_inertia(0.0), "Robot")
add("robot-scale-shape", "scale", lambda: robot().with_scaled_inertia([1.0, 1.0, 1.0]), "Robot")
add("robot-scale-inf", "scale", lambda: robot().with_scaled_inertia(INF), "Robot")
add("payload-mass-negative", "mass", lambda: Payload(-1.0, "tool_link"), "Payload")
add("payload-mass-nan", "mass", lambda: Payload(NAN, "tool_link"), "Payload")
add("payload-frame-type", "frame", lambda: Payload(1.0, None), "Payload")  # type: ignore
add("payload-com-shape", "com", lambda: Payload(1.0, "x", com=(0.0, 0.0)), "Payload")  # type: ignore
add("payload-inertia-neg", "inertia",
    lambda: Payload(1.0, "x", inertia=tuple(map(tuple, -np.eye(3)))), "Payload")

# inertia ----------------------------------------------------------------------------
add("inertia-robot-type", "robot", lambda: inertia.constant_part("two_link"), "inertia")  # type: ignore
add("inertia-points-2", "points", lambda: inertia.constant_part(robot(), points=2), "inertia")
add("inertia-points-bool", "points", lambda: inertia.constant_part(robot(), points=True),
    "inertia")
add("inertia-points-float", "points", lambda: inertia.constant_part(robot(), points=3.0),
    "inertia")
add("inertia-max-points", "max_points",
    lambda: inertia.constant_part(robot(), max_points=0), "inertia")
add("inertia-at-q-nan", "q", lambda: inertia.at_configuration(robot(), [NAN, 0.0]), "inertia")
add("inertia-at-q-shape", "q", lambda: inertia.at_configuration(robot(), [0.0]), "inertia")
add("inertia-ws-n-zero", "n", lambda: inertia.workspace_mean(robot(), n=0), "inertia")
add("inertia-ws-n-bool", "n", lambda: inertia.workspace_mean(robot(), n=True), "inertia")
add("inertia-ws-seed-neg", "seed", lambda: inertia.workspace_mean(robot(), n=2, seed=-1),
    "inertia")
add("inertia-ws-seed-type", "seed", lambda: inertia.workspace_mean(robot(), n=2, seed="a"),
    "inertia")
add("inertia-diagonal-ragged", "Mhat", lambda: inertia.diagonal([[1.0, 2.0], [3.0]]), "inertia")
add("inertia-diagonal-nan", "Mhat", lambda: inertia.diagonal([[NAN, 0], [0, 1]]), "inertia")
add("inertia-diagonal-nonsquare", "Mhat", lambda: inertia.diagonal(np.ones((2, 3))), "inertia")
add("inertia-diagonal-negative", "Mhat", lambda: inertia.diagonal(-MHAT), "inertia")
add("inertia-scaled-alpha-neg", "alpha", lambda: inertia.scaled(MHAT, -1.0), "inertia")
add("inertia-scaled-alpha-nan", "alpha", lambda: inertia.scaled(MHAT, NAN), "inertia")
add("inertia-scaled-mhat-type", "Mhat", lambda: inertia.scaled("abc", 1.0), "inertia")
add("inertia-scaled-mhat-nonsquare", "Mhat", lambda: inertia.scaled(np.ones((2, 3)), 1.0),
    "inertia")
add("inertia-user-shape", "Mhat", lambda: inertia.user_matrix(MHAT, 3), "inertia")
add("inertia-user-nonsym", "Mhat", lambda: inertia.user_matrix([[1, 0.5], [0, 1]], 2), "inertia")
add("inertia-user-indefinite", "Mhat", lambda: inertia.user_matrix([[1, 2], [2, 1]], 2),
    "inertia")
add("inertia-user-inf", "Mhat", lambda: inertia.user_matrix([[INF, 0], [0, 1]], 2), "inertia")
add("inertia-user-nv-bool", "nv", lambda: inertia.user_matrix([[1.0]], True), "inertia")
add("inertia-user-nv-zero", "nv", lambda: inertia.user_matrix(MHAT, 0), "inertia")
add("inertia-extract-unknown", "extractor",
    lambda: inertia.extract("constnt_part", robot()), "inertia", UnknownNameError)
add("inertia-extract-type", "extractor", lambda: inertia.extract(3, robot()), "inertia")  # type: ignore
add("inertia-extract-bad-kw", "bogus",
    lambda: inertia.extract("workspace_mean", robot(), bogus=1), "inertia")
add("inertia-extract-neutral-kw", "bogus",
    lambda: inertia.extract("neutral", robot(), bogus=1), "inertia")
add("inertia-tde-mhat", "Mhat", lambda: inertia.tde_condition(robot(), np.eye(3)), "inertia")
add("inertia-tde-n", "n", lambda: inertia.tde_condition(robot(), MHAT, n=-3), "inertia")
add("inertia-tde-grid-neg", "grid", lambda: inertia.tde_condition(robot(), MHAT, grid=-5),
    "inertia")
add("inertia-tde-grid-float", "grid", lambda: inertia.tde_condition(robot(), MHAT, grid=2.5),
    "inertia")
add("inertia-tde-seed", "seed",
    lambda: inertia.tde_condition(robot(), MHAT, n=3, grid=0, seed=-2), "inertia")
add("inertia-tde-robot", "robot", lambda: inertia.tde_condition(None, MHAT), "inertia")  # type: ignore
add("inertia-safe-margin", "margin", lambda: inertia.tde_safe(robot(), MHAT, margin=1.5),
    "inertia")
add("inertia-safe-margin-nan", "margin", lambda: inertia.tde_safe(robot(), MHAT, margin=NAN),
    "inertia")
add("inertia-safe-side", "side", lambda: inertia.tde_safe(robot(), MHAT, side="lower"),
    "inertia")
add("inertia-safe-alpha-report", "rep", lambda: inertia.safe_alpha({"lambda_max": 1.0}),  # type: ignore
    "inertia")

# controllers: every registered name ----------------------------------------------------
add("build-unknown", "controller", lambda: build("pdd", nv=2, Mhat=MHAT, T=1e-3, Kp=1, Kd=1),
    "build", UnknownNameError)
add("build-name-type", "controller", lambda: build(3, nv=2, Mhat=MHAT, T=1e-3, Kp=1, Kd=1),  # type: ignore
    "build")
for _name in CONTROLLERS:
    for _id, _param, _kw in [
        ("nv-zero", "nv", {"nv": 0}),
        ("nv-bool", "nv", {"nv": True}),
        ("nv-float", "nv", {"nv": 2.0}),
        ("T-zero", "T", {"T": 0.0}),
        ("T-negative", "T", {"T": -1e-3}),
        ("T-nan", "T", {"T": NAN}),
        ("T-inf", "T", {"T": INF}),
        ("T-string", "T", {"T": "1ms"}),
        ("Kp-negative", "Kp", {"Kp": -80.0}),
        ("Kp-zero", "Kp", {"Kp": 0.0}),
        ("Kp-nan", "Kp", {"Kp": NAN}),
        ("Kp-shape", "Kp", {"Kp": [80.0, 80.0, 80.0]}),
        ("Kp-type", "Kp", {"Kp": {"a": 1}}),
        ("Kd-negative", "Kd", {"Kd": [40.0, -1.0]}),
        ("Kd-inf", "Kd", {"Kd": INF}),
        ("tau-limit-negative", "tau_limit", {"tau_limit": -5.0}),
        ("tau-limit-nan", "tau_limit", {"tau_limit": [NAN, 1.0]}),
        ("tau-limit-shape", "tau_limit", {"tau_limit": [1.0, 2.0, 3.0]}),
        ("tau-limit-type", "tau_limit", {"tau_limit": "big"}),
        ("unknown-param", "bogus", {"bogus": 1.0}),
    ]:
        add(f"build-{_name}-{_id}", _param,
            lambda _n=_name, _k=_kw: build(_n, **ctl_args(_n, **_k)), "build")
    if CONTROLLERS[_name].needs_robot:
        add(f"build-{_name}-no-robot", "robot",
            lambda _n=_name: build(_n, **ctl_args(_n, robot=None)), "build")
        add(f"build-{_name}-robot-type", "robot",
            lambda _n=_name: build(_n, **ctl_args(_n, robot="two_link")), "build")
        add(f"build-{_name}-robot-nv", "nv",
            lambda _n=_name: build(_n, **ctl_args(_n, nv=3)), "build")
    else:
        for _id, _param, _kw in [
            ("Mhat-none", "Mhat", {"Mhat": None}),
            ("Mhat-shape", "Mhat", {"Mhat": np.eye(3)}),
            ("Mhat-nan", "Mhat", {"Mhat": [[NAN, 0.0], [0.0, 1.0]]}),
            ("Mhat-indefinite", "Mhat", {"Mhat": [[1.0, 2.0], [2.0, 1.0]]}),
            ("Mhat-nonsym", "Mhat", {"Mhat": [[1.0, 0.5], [0.0, 1.0]]}),
            ("Mhat-type", "Mhat", {"Mhat": "eye"}),
            ("robot-given", "robot", {"robot": robot}),
        ]:
            add(f"build-{_name}-{_id}", _param,
                lambda _n=_name, _k=_kw: build(_n, **ctl_args(
                    _n, **{k: (v() if callable(v) else v) for k, v in _k.items()})), "build")
for _name in ("stddob", "stddob_exact"):
    for _id, _param, _kw in [("K-zero", "K", {"K": 0.0}), ("K-negative", "K", {"K": -1.0}),
                             ("K-nan", "K", {"K": NAN}), ("K-shape", "K", {"K": [1, 2, 3]}),
                             ("D-negative", "D", {"D": -0.1}), ("D-inf", "D", {"D": INF}),
                             ("K-side", "K_side", {"K_side": "middle"})]:
        add(f"build-{_name}-{_id}", _param,
            lambda _n=_name, _k=_kw: build(_n, **ctl_args(_n, **_k)), "build")
add("build-tddob-accel", "accel", lambda: build("tddob", **ctl_args("tddob", accel="fake")),
    "build")
add("build-tddob-estimator", "estimator",
    lambda: build("tddob", **ctl_args("tddob", accel="estimated", estimator="magic")), "build")
add("build-tddob-cutoff", "accel_cutoff",
    lambda: build("tddob", **ctl_args("tddob", accel="estimated", accel_cutoff=-1.0)), "build")
add("build-dob-g-zero", "g", lambda: build("dob", **ctl_args("dob", g=0.0)), "build")
add("build-dob-g-nan", "g", lambda: build("dob", **ctl_args("dob", g=NAN)), "build")
add("build-pd-feedforward", "feedforward",
    lambda: build("pd", **ctl_args("pd", feedforward="yes")), "build")
add("controller-reset-shape", "q0", lambda: pd().reset(np.zeros(3), np.zeros(3)), "build")
add("controller-reset-v0-shape", "v0", lambda: pd().reset(np.zeros(2), np.zeros(3)), "build")

# Plant, Friction, Sensors, disturbances ----------------------------------------------
add("plant-robot-type", "robot", lambda: Plant("two_link"), "Plant")  # type: ignore
add("plant-friction-type", "friction", lambda: Plant(robot(), friction=(5, 3)), "Plant")  # type: ignore
add("plant-friction-nv", "Fc", lambda: Plant(robot(), friction=Friction(Fc=[1, 2, 3])), "Plant")
add("plant-tau-limit-neg", "tau_limit", lambda: Plant(robot(), tau_limit=-1.0), "Plant")
add("plant-tau-limit-zero", "tau_limit", lambda: Plant(robot(), tau_limit=[1.0, 0.0]), "Plant")
add("plant-tau-limit-nan", "tau_limit", lambda: Plant(robot(), tau_limit=NAN), "Plant")
add("plant-tau-limit-name", "tau_limit", lambda: Plant(robot(), tau_limit="urfd"), "Plant")
add("plant-tau-limit-shape", "tau_limit", lambda: Plant(robot(), tau_limit=[1, 2, 3]), "Plant")
add("interface-rate-zero", "tau_rate_limit", lambda: Interface(tau_rate_limit=0.0), "Interface")
add("interface-rate-nan", "tau_rate_limit", lambda: Interface(tau_rate_limit=NAN), "Interface")
add("interface-gravity-text", "drive_gravity", lambda: Interface(drive_gravity="yes"),  # type: ignore
    "Interface")
add("interface-jitter-neg", "jitter", lambda: Interface(jitter=-1e-3), "Interface")
add("interface-missed-one", "missed_cycles", lambda: Interface(missed_cycles=1.0), "Interface")
add("interface-nv", "tau_rate_limit",
    lambda: Plant(robot(), interface=Interface(tau_rate_limit=[1.0, 2.0, 3.0])), "Interface")
add("plant-disturbance-type", "disturbance", lambda: Plant(robot(), disturbance=3.0), "Plant")
add("plant-disturbance-shape", "disturbance",
    lambda: Plant(robot(), disturbance=StepDisturbance([1.0, 2.0, 3.0])), "Plant")
add("plant-disturbance-callable-nan", "disturbance",
    lambda: Plant(robot(), disturbance=lambda t: [NAN, 0.0]), "Plant")
add("plant-disturbance-callable-shape", "disturbance",
    lambda: Plant(robot(), disturbance=lambda t: [1.0, 2.0, 3.0]), "Plant")
add("plant-disturbance-callable-raises", "disturbance",
    lambda: Plant(robot(), disturbance=lambda t: 1 / 0), "Plant")
add("plant-disturbance-callable-type", "disturbance",
    lambda: Plant(robot(), disturbance=lambda t: "x"), "Plant")
add("plant-sensors-type", "sensors", lambda: Plant(robot(), sensors={"noise": 1}), "Plant")  # type: ignore
add("plant-sensors-nv", "position_noise",
    lambda: Plant(robot(), sensors=Sensors(position_noise=[0.1, 0.1, 0.1])), "Plant")
add("plant-friction-torque-nan", "v", lambda: Plant(robot()).friction_torque([NAN, 0]), "Plant")
add("plant-saturate-shape", "tau", lambda: Plant(robot()).saturate([1.0, 2.0, 3.0]), "Plant")
add("plant-disturbance-torque-t", "t", lambda: Plant(robot()).disturbance_torque("x"), "Plant")
add("plant-disturbance-torque-nan", "t", lambda: Plant(robot()).disturbance_torque(NAN),
    "Plant")
add("friction-Fc-neg", "Fc", lambda: Friction(Fc=-5.0), "Friction")
add("friction-Fc-nan", "Fc", lambda: Friction(Fc=NAN), "Friction")
add("friction-Fc-2d", "Fc", lambda: Friction(Fc=[[1.0]]), "Friction")
add("friction-Fc-type", "Fc", lambda: Friction(Fc="five"), "Friction")  # type: ignore
add("friction-Fv-neg", "Fv", lambda: Friction(Fv=[3.0, -3.0]), "Friction")
add("friction-Fv-inf", "Fv", lambda: Friction(Fv=INF), "Friction")
add("friction-smooth-zero", "smooth_velocity", lambda: Friction(smooth_velocity=0.0), "Friction")
add("friction-smooth-nan", "smooth_velocity", lambda: Friction(smooth_velocity=NAN), "Friction")
add("friction-stribeck-type", "stribeck", lambda: Friction(stribeck=(1, 2)), "Friction")  # type: ignore
add("friction-stribeck-low", "Fs",
    lambda: Friction(Fc=5.0, stribeck=Stribeck(Fs=1.0, vs=0.1)), "Friction")
add("stribeck-vs-zero", "vs", lambda: Stribeck(Fs=1.0, vs=0.0), "Stribeck")
add("stribeck-Fs-neg", "Fs", lambda: Stribeck(Fs=-1.0, vs=1.0), "Stribeck")
add("sensors-noise-neg", "position_noise", lambda: Sensors(position_noise=-0.1), "Sensors")
add("sensors-vnoise-nan", "velocity_noise", lambda: Sensors(velocity_noise=NAN), "Sensors")
add("sensors-anoise-inf", "acceleration_noise", lambda: Sensors(acceleration_noise=INF),
    "Sensors")
add("sensors-counts-zero", "counts_per_rev", lambda: Sensors(counts_per_rev=0), "Sensors")
add("sensors-counts-bool", "counts_per_rev", lambda: Sensors(counts_per_rev=True), "Sensors")
add("sensors-counts-float", "counts_per_rev", lambda: Sensors(counts_per_rev=4096.0), "Sensors")  # type: ignore
add("sensors-resolution-zero", "resolution", lambda: Sensors(resolution=0.0), "Sensors")
add("sensors-both", "resolution", lambda: Sensors(counts_per_rev=10, resolution=0.1), "Sensors")
add("sensors-velocity", "velocity", lambda: Sensors(velocity="estimated"), "Sensors")  # type: ignore
add("step-disturbance-nan", "value", lambda: StepDisturbance(NAN), "StepDisturbance")
add("step-disturbance-t0", "t0", lambda: StepDisturbance(1.0, t0=-1.0), "StepDisturbance")
add("step-disturbance-2d", "value", lambda: StepDisturbance([[1.0]]), "StepDisturbance")
add("sin-disturbance-freq", "freq", lambda: SinusoidDisturbance(1.0, -1.0), "SinusoidDisturbance")
add("sin-disturbance-amp", "amplitude", lambda: SinusoidDisturbance(INF, 1.0),
    "SinusoidDisturbance")
add("sin-disturbance-phase", "phase", lambda: SinusoidDisturbance(1.0, 1.0, phase=NAN),
    "SinusoidDisturbance")

# references -----------------------------------------------------------------------------
add("step-nan", "q_final", lambda: Step([NAN, 0.0]), "Step")
add("step-2d", "q_final", lambda: Step([[1.0, 2.0]]), "Step")
add("step-type", "q_final", lambda: Step("up"), "Step")
add("step-t0-neg", "t0", lambda: Step(QD, t0=-1.0), "Step")
add("step-t0-nan", "t0", lambda: Step(QD, t0=NAN), "Step")
add("step-q-initial-missing", "q_initial", lambda: Step(QD, t0=1.0), "Step")
add("step-q-initial-shape", "q_initial", lambda: Step(QD, q_initial=[0.0]), "Step")
add("quintic-q1-shape", "q1", lambda: Quintic(Q0, [1.0], 1.0), "Quintic")
add("quintic-duration-zero", "duration", lambda: Quintic(Q0, QD, 0.0), "Quintic")
add("quintic-duration-inf", "duration", lambda: Quintic(Q0, QD, INF), "Quintic")
add("quintic-t0-nan", "t0", lambda: Quintic(Q0, QD, 1.0, t0=NAN), "Quintic")
add("quintic-q0-inf", "q0", lambda: Quintic([INF, 0.0], QD, 1.0), "Quintic")
add("trap-vmax-zero", "v_max", lambda: Trapezoidal(Q0, QD, 0.0, 1.0), "Trapezoidal")
add("trap-amax-neg", "a_max", lambda: Trapezoidal(Q0, QD, 1.0, -1.0), "Trapezoidal")
add("trap-vmax-shape", "v_max", lambda: Trapezoidal(Q0, QD, [1.0, 1.0, 1.0], 1.0),
    "Trapezoidal")
add("trap-q1-nan", "q1", lambda: Trapezoidal(Q0, [NAN, 0.0], 1.0, 1.0), "Trapezoidal")
add("sinusoid-freq-neg", "freq", lambda: Sinusoid(Q0, 0.1, -1.0), "Sinusoid")
add("sinusoid-amp-shape", "amplitude", lambda: Sinusoid(Q0, [0.1, 0.1, 0.1], 1.0), "Sinusoid")
add("sinusoid-phase-nan", "phase", lambda: Sinusoid(Q0, 0.1, 1.0, phase=NAN), "Sinusoid")
add("sinusoid-center-inf", "center", lambda: Sinusoid([INF, 0.0], 0.1, 1.0), "Sinusoid")
add("spline-times-decreasing", "times",
    lambda: WaypointSpline([0.0, 2.0, 1.0], np.zeros((3, 2))), "WaypointSpline")
add("spline-times-negative", "times",
    lambda: WaypointSpline([-1.0, 1.0], np.zeros((2, 2))), "WaypointSpline")
add("spline-times-one", "times", lambda: WaypointSpline([0.0], np.zeros((1, 2))),
    "WaypointSpline")
add("spline-points-shape", "points", lambda: WaypointSpline([0.0, 1.0], np.zeros((3, 2))),
    "WaypointSpline")
add("spline-points-nan", "points", lambda: WaypointSpline([0.0, 1.0], [[0, 0], [NAN, 0]]),
    "WaypointSpline")
add("ref-check-outside", "reference",
    lambda: Step([4.0, 0.0]).check(robot(), on_violation="error"), "Step", ReferenceLimitError)
add("ref-check-velocity", "reference",
    lambda: Quintic(Q0, -Q0, 0.01).check(robot(), on_violation="error"), "Quintic",
    ReferenceLimitError)
add("ref-check-on-violation", "on_violation",
    lambda: Step(QD).check(robot(), on_violation="explode"), "Step")
add("ref-check-nv", "reference", lambda: Step([0.0, 0.0, 0.0]).check(robot()), "Step")
add("ref-check-t-end", "t_end", lambda: Step(QD).check(robot(), t_end=-1.0), "Step")
add("ref-check-t-end-nan", "t_end", lambda: Step(QD).check(robot(), t_end=NAN), "Step")
add("ref-check-n-type", "n", lambda: Step(QD).check(robot(), n="many"), "Step")
add("ref-check-n-zero", "n", lambda: Step(QD).check(robot(), n=0), "Step")
add("ref-check-robot", "robot", lambda: Step(QD).check("two_link"), "Step")  # type: ignore
add("ref-evaluate-nan", "t", lambda: Step(QD).evaluate([0.0, NAN]), "Step")

# simulate's arguments ------------------------------------------------------------------
add("sim-plant-type", "plant", lambda: sim(plant=robot()), "simulate")
add("sim-reference-type", "reference", lambda: sim(reference=QD), "simulate")
add("sim-controller-protocol", "controller", lambda: sim(controller=NoStep()), "simulate")
add("sim-controller-nv", "controller",
    lambda: sim(controller=build("pd", nv=3, Mhat=np.eye(3), T=1e-3, Kp=1, Kd=1)), "simulate")
for _id, _param, _kw in [
    ("T-zero", "T", {"T": 0.0}), ("T-neg", "T", {"T": -1.0}), ("T-nan", "T", {"T": NAN}),
    ("T-inf", "T", {"T": INF}), ("T-str", "T", {"T": "1ms"}),
    # T given once: None takes the controller's spec.T; one without a spec.T is refused
    ("T-none", "T", {"T": None, "controller": __import__("conftest").SimplePD(2)}),
    ("duration-zero", "duration", {"duration": 0.0}),
    ("duration-nan", "duration", {"duration": NAN}),
    ("duration-inf", "duration", {"duration": INF}),
    ("duration-short", "duration", {"duration": 1e-4}),
    ("substeps-zero", "substeps", {"substeps": 0}),
    ("substeps-neg", "substeps", {"substeps": -2}),
    ("substeps-float", "substeps", {"substeps": 2.0}),
    ("substeps-bool", "substeps", {"substeps": True}),
    ("substeps-str", "substeps", {"substeps": "2"}),
    ("integrator", "integrator", {"integrator": "rk45"}),
    ("log-every-zero", "log_every", {"log_every": 0}),
    ("log-every-bool", "log_every", {"log_every": False}),
    ("seed-neg", "seed", {"seed": -1}), ("seed-float", "seed", {"seed": 1.5}),
    ("seed-bool", "seed", {"seed": True}), ("seed-str", "seed", {"seed": "0"}),
    ("q0-shape", "q0", {"q0": [0.0]}), ("q0-nan", "q0", {"q0": [NAN, 0.0]}),
    ("q0-type", "q0", {"q0": "home"}),
    ("v0-inf", "v0", {"v0": [0.0, INF]}), ("v0-shape", "v0", {"v0": np.zeros((2, 2))}),
    ("q-bound-zero", "q_bound", {"q_bound": 0.0}), ("v-bound-nan", "v_bound", {"v_bound": NAN}),
]:
    add(f"sim-{_id}", _param, lambda _k=_kw: sim(**_k), "simulate")
add("convergence-what-type", "what", lambda: tddob.check_convergence(3), "check_convergence")
add("convergence-factor-one", "factor",
    lambda: tddob.check_convergence(tddob.Scenario(robot="two_link"), factor=1),
    "check_convergence")
add("convergence-result-without-scenario", "what",
    lambda: tddob.check_convergence(sim(duration=0.01)), "check_convergence")
add("sim-check-reference", "check_reference", lambda: sim(check_reference="explode"), "simulate")
add("sim-reference-outside-limits", "reference",
    lambda: sim(reference=Step([4.0, 0.0]), check_reference="error"), "simulate",
    ReferenceLimitError)
add("sim-reference-nv", "reference", lambda: sim(reference=Step([0.0, 0.0, 0.0])), "simulate")
add("sim-controller-T-mismatch", "T", lambda: sim(controller=pd(T=2e-3), T=1e-3), "simulate")

# Result -------------------------------------------------------------------------------
CASES.append(Case("result-load-missing", lambda tmp: Result.load(tmp / "nope.npz"), "path",
                  "Result"))
CASES.append(Case("result-load-truncated", lambda tmp: Result.load(truncated(tmp)), "path",
                  "Result"))
CASES.append(Case("result-load-empty", lambda tmp: Result.load(write(tmp, "e.npz", b"")),
                  "path", "Result"))
CASES.append(Case("result-load-garbage",
                  lambda tmp: Result.load(write(tmp, "g.npz", b"\x00garbage" * 100)), "path",
                  "Result"))
CASES.append(Case("result-load-text", lambda tmp: Result.load(write(tmp, "t.npz", b"hello")),
                  "path", "Result"))
CASES.append(Case("result-load-bad-json", lambda tmp: Result.load(bad_metadata(tmp)), "path",
                  "Result"))
CASES.append(Case("result-load-wrong-json", lambda tmp: Result.load(wrong_metadata(tmp)),
                  "path", "Result"))
CASES.append(Case("result-load-missing-arrays", lambda tmp: Result.load(missing_arrays(tmp)),
                  "path", "Result"))
CASES.append(Case("result-load-pickle", lambda tmp: Result.load(pickled(tmp)), "path",
                  "Result"))
CASES.append(Case("result-load-junk-member", lambda tmp: Result.load(zip_of_junk(tmp)), "path",
                  "Result"))
CASES.append(Case("result-load-folder", lambda tmp: Result.load(tmp), "path", "Result"))
CASES.append(Case("result-load-type", lambda tmp: Result.load(3), "path", "Result"))  # type: ignore
CASES.append(Case("result-t-2d", lambda tmp: Result(**{
    **{k: np.zeros((1, 2)) for k in ("q", "theta", "v", "a", "tau_cmd", "tau_applied", "q_ref",
                                     "v_ref", "a_ref", "friction", "disturbance")},
    "t": np.zeros((1, 1))}), "t", "Result"))
CASES.append(Case("result-rows", lambda tmp: Result(**{
    **{k: np.zeros((2, 2)) for k in ("q", "theta", "v", "a", "tau_cmd", "tau_applied", "q_ref",
                                     "v_ref", "a_ref", "friction", "disturbance")},
    "t": np.zeros(3)}), "q", "Result"))
CASES.append(Case("result-plot-joint", lambda tmp: sim().plot(joints=[5]), "joints", "Result"))
CASES.append(Case("result-plot-joint-type", lambda tmp: sim().plot(joints="first"), "joints",
                  "Result"))

# metrics ------------------------------------------------------------------------------
add("metrics-result-type", "result", lambda: metrics.joint_metrics("run"), "metrics")  # type: ignore
add("metrics-t-start", "t_start", lambda: metrics.joint_metrics(sim(), t_start=-1.0), "metrics")
add("metrics-t-start-nan", "t_start", lambda: metrics.joint_metrics(sim(), t_start=NAN),
    "metrics")
add("metrics-ss-window", "ss_window", lambda: metrics.joint_metrics(sim(), ss_window=0.0),
    "metrics")
add("metrics-band", "band", lambda: metrics.joint_metrics(sim(), band=INF), "metrics")
add("metrics-table-empty", "results", lambda: metrics.metrics_table({}), "metrics")
add("metrics-table-type", "results", lambda: metrics.metrics_table(5), "metrics")  # type: ignore
add("metrics-table-value", "result", lambda: metrics.metrics_table({"a": 1}), "metrics")  # type: ignore
add("metrics-markdown-type", "rows", lambda: metrics.to_markdown(5), "metrics")  # type: ignore
add("metrics-csv-type", "rows", lambda: metrics.to_csv([1, 2]), "metrics")  # type: ignore

# viz ----------------------------------------------------------------------------------
add("viz-frame-fps", "fps", lambda: __import__("tddob.viz").viz.frame_indices([0.0, 1.0], 0.0))
add("viz-frame-t", "t", lambda: __import__("tddob.viz").viz.frame_indices([1.0, 0.0], 30.0))
add("viz-animate-fps", "fps",
    lambda: __import__("tddob.viz").viz.animate(robot(), sim(), fps=NAN))
add("viz-animate-result", "result", lambda: __import__("tddob.viz").viz.animate(robot(), 3))
add("viz-animate-reps", "repetitions",
    lambda: __import__("tddob.viz").viz.animate(robot(), sim(), repetitions=True))
add("viz-pose-q", "q", lambda: __import__("tddob.viz").viz.pose(robot(), [0.0]))
add("viz-animate-robot", "robot", lambda: __import__("tddob.viz").viz.animate("two_link", sim()))

# paper / reproduce (refuse before running anything) ----------------------------------
def _mod(name: str) -> Any:
    import importlib

    return importlib.import_module(name)


add("paper-substeps-T", "T", lambda: _mod("tddob.paper").default_substeps(-1.0))
add("paper-mhat-which", "mhat", lambda: _mod("tddob.paper").paper_mhat(robot(), "eq25"))
add("paper-run-T", "T", lambda: _mod("tddob.paper").run_paper(T=NAN))
add("paper-run-keys", "nope", lambda: _mod("tddob.paper").run_paper(keys=["nope"]))
add("reproduce-T", "T", lambda: _mod("tddob.paper.reproduce").reproduce("unused-out", T=-1.0))
add("reproduce-other-T", "other_T",
    lambda: _mod("tddob.paper.reproduce").reproduce("unused-out", other_T=(NAN,)))

# batched loops (engineer B), gains and compare (engineer L): when present -------------
def _batch(**kw: Any) -> Any:
    batch = pytest.importorskip("tddob.loop.batched")
    args: dict[str, Any] = {"T": 1e-3, "duration": 0.005}
    args.update(kw)
    return batch.simulate_batch(args.pop("plants", Plant(robot())), args.pop("ctrls", [pd(), pd()]),
                                args.pop("refs", Step(QD)), **args)


add("batch-T-nan", "T", lambda: _batch(T=NAN), "simulate_batch")
add("batch-threads-zero", "threads", lambda: _batch(threads=0), "simulate_batch")
add("batch-seeds-negative", "seeds", lambda: _batch(seeds=[-1, 2]))
add("batch-seeds-length", "seeds", lambda: _batch(seeds=[1]))
add("batch-size-mismatch", "batch size", lambda: _batch(q0=np.zeros((3, 2))))
add("batch-substeps-bool", "substeps", lambda: _batch(substeps=True))
add("batch-plants-type", "plants", lambda: _batch(plants="two_link"))
add("batch-empty", "B", lambda: _batch(ctrls=[]))
add("batch-check-reference", "check_reference", lambda: _batch(check_reference="explode"))
add("batch-controller-T-mismatch", "T", lambda: _batch(ctrls=[pd(), pd(T=2e-3)]))
add("gains-rule-T", "T", lambda: _mod("tddob.gains").gain_rule(robot(), -1.0))
add("gains-rule-source", "source", lambda: _mod("tddob.gains").gain_rule("two_link", 1e-3))
add("gains-paper-nv-zero", "nv", lambda: _mod("tddob.gains").paper_gains(0))
add("gains-paper-nv-bool", "nv", lambda: _mod("tddob.gains").paper_gains(True))
add("compare-robot", "robot", lambda: _mod("tddob.compare").compare("two_lnk"),
    error=UnknownNameError)
add("compare-T", "T", lambda: _mod("tddob.compare").compare("two_link", T=0.0))
add("compare-moves", "moves", lambda: _mod("tddob.compare").compare("two_link", moves=["zig"]))
add("compare-payload", "payload", lambda: _mod("tddob.compare").compare("two_link",
                                                                        payload=INF))
add("compare-bench-seed", "seed",
    lambda: _mod("tddob.compare").benchmark_moves(robot(), seed=-1))

# Scenario and the one loader ----------------------------------------------------------
def _scn(**kw: Any) -> Any:
    from tddob.scenario import Scenario

    return Scenario.from_dict({"robot": "two_link", "duration": 0.01, **kw})


add("scenario-unknown-key", "dureation", lambda: _scn(dureation=1.0), "Scenario")
add("scenario-no-robot", "robot", lambda: _mod("tddob.scenario").Scenario.from_dict({}),
    "Scenario")
add("scenario-check-reference", "check_reference", lambda: _scn(check_reference="loud"),
    "Scenario")
add("scenario-T", "T", lambda: _scn(T=-1.0).build(), "Scenario")
add("scenario-Kp-shape", "Kp", lambda: _scn(Kp=[1.0, 2.0, 3.0]).build(), "Scenario")
add("scenario-mhat-scale", "mhat_scale", lambda: _scn(mhat_scale="big").build(), "Scenario")
add("scenario-q-start-outside", "reference.q_start",
    lambda: _scn(reference={"kind": "step", "q_start": [0.0, -9.0]}).build(), "Scenario")
add("scenario-controller-spelling", "controller", lambda: _scn(controller="stddob:K"),
    "Scenario")
add("scenario-json", "scenario", lambda: _mod("tddob.scenario").Scenario.from_json("{"),
    "Scenario")
add("load-unknown", "robot", lambda: _mod("tddob.model.load").load_robot("two_lnk"), "load_robot",
    UnknownNameError)
add("load-lock-unknown", "locked_joints",
    lambda: _mod("tddob.model.load").load_robot("two_link", locked_joints=["nojoint"]),
    "load_robot", UnknownNameError)
add("load-type", "robot", lambda: _mod("tddob.model.load").load_robot(3), "load_robot")
add("load-package-dirs-string", "package_dirs",
    lambda: _mod("tddob.model.load").load_robot("two_link", package_dirs="dir"), "load_robot")

# catalog ------------------------------------------------------------------------------
add("catalog-unknown", "robot",
    lambda: __import__("tddob.model.catalog").model.catalog.entry("panda2"),
    error=UnknownNameError)


# ------------------------------------------------------------------------------- tests
def _params(cases: list[Case]) -> list[Any]:
    return [pytest.param(c, marks=pytest.mark.xfail(reason=c.xfail, strict=False))
            if c.xfail else c for c in cases]


@pytest.mark.parametrize("c", _params(CASES), ids=[c.id for c in CASES])
def test_bad_input_is_a_one_line_tddob_error_naming_the_parameter(c: Case, tmp_path: Path
                                                                  ) -> None:
    with pytest.raises(TddobError) as info:
        c.call(tmp_path)
    assert isinstance(info.value, c.error), f"{type(info.value).__name__}: {info.value}"
    msg = str(info.value)
    assert msg and "\n" not in msg, f"not one line: {msg!r}"
    assert c.param in msg, f"{c.param!r} not named in: {msg}"


def test_unknown_names_list_the_closest_first() -> None:
    with pytest.raises(UnknownNameError) as r:
        Robot.from_name("two_lnk")
    assert str(r.value).split("closest first): ")[1].startswith("two_link")
    with pytest.raises(UnknownNameError) as c:
        build("stdob", nv=2, Mhat=MHAT, T=1e-3, Kp=1.0, Kd=1.0)
    assert str(c.value).split("closest first): ")[1].split(",")[0] in ("stddob", "tddob")
    with pytest.raises(UnknownNameError) as e:
        inertia.extract("workspace_men", robot())
    assert str(e.value).split("closest first): ")[1].startswith("workspace_mean")


def test_every_public_callable_has_bad_input_cases() -> None:
    covered = {c.covers for c in CASES}
    public = {n for n in tddob.__all__
              if callable(getattr(tddob, n)) or n in ("inertia", "metrics")}
    public -= {"TddobError"}  # the error class itself takes any message
    missing = sorted(public - covered)
    assert not missing, f"tddob.__all__ names without bad-input cases: {missing}"


def test_nothing_is_silently_clamped(tmp_path: Path) -> None:
    """Values that are valid pass through unchanged (no hidden clipping of gains or T)."""
    c = build("stddob", **ctl_args("stddob", K=[1.0, 3.0], D=0.0, Kp=[1e6, 80.0], Kd=0.0))
    assert c.spec.K.tolist() == [1.0, 3.0]
    assert c.spec.Kp.tolist() == [1e6, 80.0]
    assert c.spec.T == 1e-3
    r = sim(T=7e-4, duration=0.0035, substeps=3, controller=pd(T=7e-4))  # T as built
    assert r.metadata["T"] == 7e-4 and r.metadata["substeps"] == 3
    assert r.metadata["n_steps"] == 5
