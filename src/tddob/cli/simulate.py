"""``tddob simulate``: one closed-loop run, written as result.npz, metrics and PNG plots.

Example (the paper's STD DOB scenario, Fig. 10)::

    tddob simulate two_link --controller stddob --param K=1 --friction 5 3 \\
        --reference step --q-start 0.7854 -0.7854 --q-goal 1.355 0.7854 \\
        --T 0.001 --duration 3 --out out/stddob
"""

from __future__ import annotations

import argparse
from typing import Any

from tddob._input import json_value
from tddob.errors import ConfigError, TddobError

REFERENCES = ("step", "quintic", "trapezoidal", "sinusoid")


def register(sub: Any) -> None:
    from tddob.cli import HelpFormatter

    p = sub.add_parser(
        "simulate", help="run one closed-loop simulation (result.npz, metrics, plots)",
        description=(__doc__ or "").splitlines()[0], formatter_class=HelpFormatter)
    add_scenario_arguments(p)
    g = p.add_argument_group("output")
    g.add_argument("--out", required=True, help="output folder (required)")
    g.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    g.add_argument("--check-convergence", action="store_true",
                   help="run again with the plant step halved and say whether the run (its "
                        "verdict, its error) is converged")
    g.add_argument("--json", action="store_true", help="print a JSON summary")
    p.set_defaults(func=run)


def add_scenario_arguments(p: Any, *, robot_optional: bool = False) -> list[str]:
    """The flags that describe one run (robot, controller, reference, plant, simulation),
    shared by ``simulate`` and ``export``; returns their ``dest`` names. ``robot_optional``:
    the robot positional may be left out (``export --scenario FILE``)."""
    from tddob.cli import add_robot_arguments
    from tddob.scenario import DEFAULTS as D
    from tddob.scenario import REFERENCE_KINDS as R

    before = {a.dest for a in p._actions}
    if robot_optional:
        p.add_argument("robot", nargs="?", default=None,
                       help="a catalog name (tddob robots) or a URDF file path")
    add_robot_arguments(p, positional=not robot_optional)
    g = p.add_argument_group("controller")
    g.add_argument("--controller", default=D["controller"],
                   help="registry name (tddob controllers), or name:key=value,... "
                        "(stddob:K=2,D=10)")
    g.add_argument("--param", action="append", default=[], metavar="K=V",
                   help="a controller parameter (repeatable), e.g. --param K=2")
    g.add_argument("--Kp", type=float, nargs="+", default=[D["Kp"]], help="scalar or per joint")
    g.add_argument("--Kd", type=float, nargs="+", default=[D["Kd"]], help="scalar or per joint")
    g.add_argument("--mhat", default=D["mhat"],
                   help="inertia extractor for M̂ (constant_part, neutral, workspace_mean, "
                        "diagonal)")
    g.add_argument("--mhat-scale", default=str(D["mhat_scale"]),
                   help="alpha in alpha M̂: a number > 0, tde_safe (inertia.tde_safe: the TDE "
                        "condition with margin 0.1) or tde_safe_upper (its upper side only)")
    g.add_argument("--controller-tau-limit", type=float, nargs="+", default=None,
                   help="the controller's own |tau| bound [N m] (default: none)")
    g = p.add_argument_group("reference")
    g.add_argument("--reference", choices=REFERENCES, default=D["reference"]["kind"],
                   help="the desired motion")
    g.add_argument("--q-start", type=float, nargs="+", default=None,
                   help="initial joint coordinates (default: the neutral configuration, or "
                        "the middle of a joint's range where neutral is outside it)")
    g.add_argument("--q-goal", type=float, nargs="+", default=None,
                   help="goal (step, quintic, trapezoidal); default: q-start + 0.5 rad "
                        "(- 0.5 rad where that leaves the range, else the range's middle)")
    g.add_argument("--move-time", type=float, default=R["quintic"]["move_time"],
                   help="quintic move time [s]")
    g.add_argument("--t0", type=float, default=R["step"]["t0"], help="reference start time [s]")
    g.add_argument("--v-max", type=float, nargs="+", default=[R["trapezoidal"]["v_max"]],
                   help="trapezoidal [rad/s]")
    g.add_argument("--a-max", type=float, nargs="+", default=[R["trapezoidal"]["a_max"]],
                   help="trapezoidal [rad/s^2]")
    g.add_argument("--amplitude", type=float, nargs="+", default=[R["sinusoid"]["amplitude"]],
                   help="sinusoid [rad]")
    g.add_argument("--freq", type=float, nargs="+", default=[R["sinusoid"]["freq"]],
                   help="sinusoid [Hz]")
    g = p.add_argument_group("plant")
    g.add_argument("--friction", type=float, nargs=2, default=None, metavar=("FC", "FV"),
                   help="Coulomb + viscous friction (the paper: 5 3; default: none)")
    g.add_argument("--smooth-velocity", type=float, default=None,
                   help="tanh smoothing of sgn(v) [rad/s] (default: sgn itself)")
    g.add_argument("--tau-limit", default="urdf",
                   help="plant torque limit: 'urdf' (the URDF's effort limits), a number "
                        "[N m], or 'none' to turn the limits off")
    g.add_argument("--tau-rate-limit", type=float, nargs="+", default=None,
                   help="the drive's torque-rate limit [N m/s] (scalar or per joint; a "
                        "Panda's libfranka: 1000; default: none)")
    g.add_argument("--drive-gravity", action="store_true",
                   help="the drive adds g(q) itself (as Franka's does): the law commands "
                        "torque without gravity; the limits apply to the commanded part")
    g.add_argument("--jitter", type=float, default=D["jitter"],
                   help="commands arrive late by U(0, JITTER) [s] (later than T: a missed "
                        "cycle; default: 0)")
    g.add_argument("--missed-cycles", type=float, default=D["missed_cycles"],
                   help="probability that a command is lost and the previous torque held "
                        "(default: 0)")
    g.add_argument("--disturbance-step", type=float, nargs="+", default=None,
                   help="a step torque disturbance [N m] (scalar or per joint; default: none)")
    g.add_argument("--disturbance-t0", type=float, default=0.0, help="its start [s]")
    g.add_argument("--position-noise", type=float, default=0.0, help="std [rad]")
    g.add_argument("--velocity-noise", type=float, default=0.0, help="std [rad/s]")
    g.add_argument("--counts-per-rev", type=int, default=None,
                   help="encoder resolution (default: exact positions)")
    g.add_argument("--velocity-from-position", action="store_true",
                   help="differentiate measured positions for the velocity")
    g = p.add_argument_group("simulation")
    g.add_argument("--T", type=float, default=D["T"], help="sampling time [s]")
    g.add_argument("--duration", type=float, default=D["duration"], help="[s]")
    g.add_argument("--substeps", type=_substeps, default=D["substeps"],
                   help="plant steps per period, or auto (the default: chosen for accuracy "
                        "from the closed loop's modes; the Result says which)")
    g.add_argument("--integrator", choices=("euler", "rk4"), default=D["integrator"],
                   help="the plant's integrator over each substep (semi-implicit Euler or "
                        "classical RK4)")
    g.add_argument("--loop", choices=("auto", "reference", "fused", "kernel"),
                   default=D["loop"],
                   help="the loop strategy: kernel (compiled, a controller's LinearLaw), "
                        "fused (the Python loop of a LinearLaw), reference (the readable "
                        "protocol loop, the oracle) or auto (the kernel, else fused, else "
                        "reference)")
    g.add_argument("--log-every", type=int, default=D["log_every"],
                   help="log every n-th sampling instant (the run itself is unchanged)")
    g.add_argument("--seed", type=int, default=D["seed"],
                   help="seed of the sensor noise (the same seed gives the same run)")
    g.add_argument("--check-reference", choices=("error", "warn", "ignore"),
                   default=D["check_reference"],
                   help="a reference outside the joint position / velocity limits: refuse it "
                        "(error), or run it anyway (warn, ignore)")
    g.add_argument("--progress", choices=("auto", "on", "off"), default="auto",
                   help="tqdm bar (auto: on for runs of more than 200000 steps)")
    return [a.dest for a in p._actions if a.dest not in before]


def _substeps(text: str) -> Any:
    if text == "auto":
        return text
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1 or 'auto', got {text!r}") \
            from None


def _parse_params(items: list[str], defaults: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(f"--param: expected K=V, got {item!r}")
        key, text = item.split("=", 1)
        key = key.strip()
        default = defaults.get(key)
        if isinstance(default, bool):
            if text.lower() not in ("true", "false", "1", "0", "yes", "no"):
                raise ConfigError(f"--param {key}: expected true or false, got {text!r}")
            out[key] = text.lower() in ("true", "1", "yes")
        elif isinstance(default, str):
            out[key] = text
        else:
            out[key] = json_value(text, f"--param {key}")
    return out


def _tau_limit(text: str | None) -> Any:
    if text is None or text in ("urdf", "none"):
        return text
    try:
        return float(text)
    except ValueError:
        raise ConfigError(f"--tau-limit: expected 'urdf', 'none' or a number, "
                          f"got {text!r}") from None


def _reference(args: argparse.Namespace) -> dict[str, Any]:
    ref: dict[str, Any] = {"kind": args.reference, "q_start": args.q_start}
    if args.reference != "sinusoid":
        ref.update(q_goal=args.q_goal, t0=args.t0)
    if args.reference == "quintic":
        ref["move_time"] = args.move_time
    elif args.reference == "trapezoidal":
        ref.update(v_max=_one(args.v_max), a_max=_one(args.a_max))
    elif args.reference == "sinusoid":
        ref.update(amplitude=_one(args.amplitude), freq=_one(args.freq))
    return ref


def _one(values: list[float] | None) -> Any:
    """A flag's values: one number as a scalar, several as a per-joint list."""
    if values is None:
        return None
    return float(values[0]) if len(values) == 1 else [float(v) for v in values]


def scenario_of(args: argparse.Namespace) -> Any:
    """The :class:`~tddob.scenario.Scenario` the flags describe."""
    from tddob.cli import locks_from_args
    from tddob.controllers import CONTROLLERS
    from tddob.scenario import Scenario

    info = CONTROLLERS.get(args.controller)
    noise = None
    if (args.position_noise or args.velocity_noise or args.counts_per_rev is not None
            or args.velocity_from_position):
        noise = {"position": args.position_noise, "velocity": args.velocity_noise,
                 "counts_per_rev": args.counts_per_rev,
                 "velocity_from_position": args.velocity_from_position}
    friction = None
    if args.friction is not None:
        friction = {"Fc": args.friction[0], "Fv": args.friction[1],
                    "smooth_velocity": args.smooth_velocity}
    dist = None
    if args.disturbance_step is not None:
        dist = {"kind": "step", "value": _one(args.disturbance_step), "t0": args.disturbance_t0}
    return Scenario.from_dict({
        "robot": args.robot, "package_dirs": args.package_dir or [],
        "locked_joints": locks_from_args(args), "controller": args.controller,
        "params": _parse_params(args.param, dict(info.params) if info else {}),
        "Kp": _one(args.Kp), "Kd": _one(args.Kd), "mhat": args.mhat,
        "mhat_scale": mhat_scale(args.mhat_scale),
        "controller_tau_limit": _one(args.controller_tau_limit),
        "reference": _reference(args), "friction": friction, "noise": noise,
        "disturbance": dist, "tau_limit": _tau_limit(args.tau_limit), "T": args.T,
        "duration": args.duration, "substeps": args.substeps, "integrator": args.integrator,
        "log_every": args.log_every, "seed": args.seed, "check_reference": args.check_reference,
        "loop": args.loop, "tau_rate_limit": _one(args.tau_rate_limit),
        "drive_gravity": args.drive_gravity, "jitter": args.jitter,
        "missed_cycles": args.missed_cycles})


def mhat_scale(text: str) -> Any:
    """``--mhat-scale``: a number, ``tde_safe`` or ``tde_safe_upper`` (simulate, analyze)."""
    if text in ("tde_safe", "tde_safe_upper"):
        return text
    try:
        return float(text)
    except ValueError:
        raise ConfigError(f"--mhat-scale: expected a number > 0, 'tde_safe' or "
                          f"'tde_safe_upper', got {text!r}") from None


#: a scenario key in an error message -> the flag that set it
_FLAGS = {"reference.q_start": "--q-start", "reference.q_goal": "--q-goal",
          "reference.v_max": "--v-max", "reference.a_max": "--a-max",
          "reference.amplitude": "--amplitude", "reference.freq": "--freq",
          "controller_tau_limit": "--controller-tau-limit",
          "disturbance.value": "--disturbance-step", "locked_joints": "--lock",
          "package_dirs": "--package-dir", "mhat_scale": "--mhat-scale", "Kp": "--Kp",
          "Kd": "--Kd", "tau_rate_limit": "--tau-rate-limit", "jitter": "--jitter",
          "missed_cycles": "--missed-cycles", "scaled(Mhat)": "--mhat-scale (alpha M̂)"}


def flag_names(e: Exception) -> Exception:
    """The same error with a scenario key at its start spelled as the CLI flag (and the
    loader's words as its flags: :func:`tddob.cli.loader_flags`)."""
    from tddob.cli import loader_flags

    text = str(e)
    for key, flag in _FLAGS.items():
        if text.startswith(key + ":") or text.startswith(key + " "):
            e = type(e)(flag + text[len(key):])
            break
    return loader_flags(e) if isinstance(e, TddobError) else e


def _check_numbers(args: argparse.Namespace) -> None:
    """The flags' own names in the errors, before anything is built or run."""
    from tddob import _validate as val
    from tddob.references import move_time

    val.positive_scalar("--T", args.T)
    val.positive_scalar("--duration", args.duration)
    move_time("--move-time", args.move_time)
    val.nonnegative_scalar("--t0", args.t0)
    val.nonnegative_scalar("--disturbance-t0", args.disturbance_t0)
    if args.smooth_velocity is not None:
        val.positive_scalar("--smooth-velocity", args.smooth_velocity)
    val.nonnegative_scalar("--jitter", args.jitter)
    val.nonnegative_scalar("--missed-cycles", args.missed_cycles)


def run(args: argparse.Namespace) -> int:
    from tddob import metrics
    from tddob.cli import emit_json
    from tddob.scenario import save_run

    _check_numbers(args)
    scenario = scenario_of(args)
    n_steps = args.duration / args.T  # a float: 1e308 / 1e-7 is inf, not an OverflowError
    progress = args.progress == "on" or (args.progress == "auto" and n_steps > 200_000
                                         and not args.json)
    try:
        result = scenario.run(progress=progress)
    except TddobError as e:
        raise flag_names(e) from e
    files, rows = save_run(result, args.out, plots=not args.no_plots)
    conv = None
    if args.check_convergence:
        from tddob.loop import check_convergence

        conv = check_convergence(result, progress=progress)
    robot = result.metadata.get("robot")
    summary = {"success": result.success, "message": result.message,
               "diverged_at": result.diverged_at, "robot": robot,
               "controller": result.metadata.get("controller"), "label": scenario.label,
               "T": args.T,
               "duration": args.duration, "rows": len(result),
               "wall_time_s": result.metadata.get("wall_time_s"), "files": files,
               "metrics": rows, "verdict": result.verdict.to_dict(),
               "interface": result.metadata.get("interface"),
               "step": result.metadata.get("step"),
               "convergence": None if conv is None else conv.to_dict(),
               "scenario": scenario.to_dict()}
    if args.json:
        emit_json(summary)
    else:
        print(f"{robot}: {result.message} ({len(result)} rows, "
              f"{result.metadata['wall_time_s']:.2f} s wall)")
        print(f"verdict: {result.verdict.text()}")
        step = result.metadata.get("step") or {}
        if step.get("note"):
            print(f"plant step: {step['note']}")
        if conv is not None:
            print(f"convergence: {conv.text}")
        if result.metadata["plant"].get("tau_limit_source") == "off":
            print("torque limits: OFF (--tau-limit none): the applied torque is not bounded")
        print(metrics.to_markdown(rows), end="")
        for key, path in files.items():
            print(f"  {key}: {path}")
    return 0 if result.success else 1
