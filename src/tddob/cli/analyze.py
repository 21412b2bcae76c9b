"""``tddob analyze``: discrete-time stability of a sampled loop, before simulating it.

    tddob analyze two_link                      # the paper's loops (--paper is the default)
    tddob analyze two_link --controller stddob --param K=2 --q 1.355 0.7854 --map T,K
    tddob analyze --m 1 --b 3 --mhat-scalar 1 --controller tddob --map T,alpha --out out/a
    tddob analyze two_link --controller stddob --param D=10 --freq --out out/f

Prints rho (spectral radius of the closed-loop matrix), the dominant growth rate ln(rho)/T
[1/s], its frequency [Hz] and stable (rho < 1); ``--map X,Y`` writes a heat map (PNG) and
its arrays (JSON) into ``--out``; ``--freq`` adds the closed-loop frequency responses and
margins (``tddob.analysis.frequency``; Bode plots into ``--out``) and, for ``--controller``
loops, the disk margins one joint at a time and all joints at once
(``tddob.analysis.disk``; key ``disk_margins``); ``--workspace N`` the stability over N
sampled poses per alpha (``tddob.analysis.workspace``); ``--limit-cycles`` the
describing-function limit cycles (``tddob.analysis.describing``). See docs/analysis.md and
docs/robustness.md.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

import numpy as np

from tddob._input import json_value
from tddob.errors import ConfigError, UnknownNameError, closest_first
from tddob.io import json_ready

_RANGES: dict[str, tuple[float, float, bool]] = {  # lo, hi, log-spaced
    "T": (1e-4, 2e-2, True), "K": (0.25, 5.0, False), "Kp": (5.0, 400.0, False),
    "Kd": (2.0, 200.0, False), "alpha": (0.1, 3.0, False), "b": (0.0, 20.0, False),
    "D": (0.0, 20.0, False), "g": (10.0, 5000.0, True), "accel_cutoff": (10.0, 5000.0, True),
}


def register(sub: Any) -> None:
    p = sub.add_parser("analyze", help="discrete-time stability (rho, growth rate, maps)",
                       description=__doc__.splitlines()[0] if __doc__ else None)
    p.add_argument("robot", nargs="?", default=None,
                   help="catalog name or URDF path; omit for the per-joint scalar form")
    from tddob.cli import add_robot_arguments

    add_robot_arguments(p, positional=False)
    p.add_argument("--paper", action="store_true",
                   help="the paper's loops at its gains and configurations (the default "
                        "for two_link without --controller)")
    p.add_argument("--controller", default=None, help="pd, ct, tddob, stddob, stddob_exact, dob")
    p.add_argument("--param", action="append", default=[], metavar="K=V",
                   help="a controller parameter, e.g. K=2, D=1, accel=ideal (repeatable)")
    p.add_argument("--Kp", type=float, nargs="+", default=[80.0])
    p.add_argument("--Kd", type=float, nargs="+", default=[40.0])
    p.add_argument("--T", type=float, nargs="+", default=None,
                   help="sampling time(s) [s] (default 1e-3; --paper: 1e-4 1e-3 5e-3)")
    p.add_argument("--mhat", default="constant_part", help="inertia extractor for M̂")
    p.add_argument("--mhat-scale", "--alpha", dest="mhat_scale", default="1",
                   help="alpha in alpha M̂, as simulate's: a number > 0, tde_safe or "
                        "tde_safe_upper (--alpha is its old name) (default: 1)")
    p.add_argument("--q", type=float, nargs="+", default=None,
                   help="configuration (joint coordinates) to linearise about "
                        "(default: the paper's goal on two_link, else neutral)")
    p.add_argument("--viscous", type=float, nargs="+", default=[3.0],
                   help="plant viscous friction per joint [N m s/rad] (Coulomb is dropped)")
    p.add_argument("--gravity", choices=("compensated", "linearised"), default=None,
                   help="default: linearised for --paper, compensated otherwise")
    p.add_argument("--m", type=float, default=None, help="scalar form: inertia m")
    p.add_argument("--b", type=float, default=None, help="scalar form: viscous b")
    p.add_argument("--mhat-scalar", type=float, default=None, help="scalar form: m̂")
    p.add_argument("--map", action="append", default=[], metavar="X,Y",
                   help=f"a stability map over two of {', '.join(_RANGES)} (repeatable)")
    p.add_argument("--range", action="append", default=[], metavar="NAME=LO:HI[:N][:log]",
                   help="grid of a map parameter (default ranges are built in)")
    p.add_argument("--n", type=int, default=40, help="grid points per map axis")
    p.add_argument("--freq", action="store_true",
                   help="closed-loop frequency responses and stability margins (JSON keys "
                        "'frequency' / 'paper_frequency'; Bode plots into --out)")
    p.add_argument("--interface", action="store_true",
                   help="the real interface linearised: growth with a one-period delay "
                        "(jitter's worst case) and missing every m-th command (torque held)")
    p.add_argument("--limit-cycles", action="store_true",
                   help="describing-function limit cycles of the URDF's torque limits (with "
                        "gravity's static torque) and --coulomb friction (JSON key "
                        "'limit_cycles'; a plot into --out)")
    p.add_argument("--workspace", type=int, default=None, metavar="N",
                   help="stability over N sampled poses for each alpha of --range "
                        "alpha=LO:HI:n (default 0.2:1.6:8): the share stable and where not "
                        "(JSON key 'workspace'; a plot into --out)")
    p.add_argument("--coulomb", type=float, default=0.0,
                   help="Coulomb friction [N m] for --limit-cycles (default 0)")
    p.add_argument("--out", default=None, help="output folder (maps, analysis.json)")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=run)


def _param_names() -> tuple[str, ...]:
    """The LoopSpec fields ``--param`` may set (the others have their own flags)."""
    from dataclasses import fields

    from tddob.analysis import LoopSpec

    own = {"controller", "Mhat", "T", "Kp", "Kd", "njoints"}
    return tuple(f.name for f in fields(LoopSpec) if f.name not in own)


def _params(items: list[str]) -> dict[str, Any]:
    from tddob.controllers import CONTROLLERS

    own = {k for info in CONTROLLERS.values() for k in info.params} - {"feedforward"}
    names = tuple(dict.fromkeys((*_param_names(), *sorted(own))))
    out: dict[str, Any] = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(f"--param: expected K=V, got {item!r}")
        k, text = item.split("=", 1)
        k = k.strip()
        if k in ("Kp", "Kd", "T"):
            raise ConfigError(f"--param: {k} has its own flag (--{k}), got {item!r}")
        if k not in names:
            raise UnknownNameError(f"--param: unknown parameter {k!r}; valid parameters "
                                   f"(closest first): {', '.join(closest_first(k, names))}")
        out[k] = json_value(text, f"--param {k}")
    return out


def _paper_only_refusals(args: argparse.Namespace) -> None:
    """The paper's table fixes each loop's M̂, parameters and configurations: refuse the
    flags it would otherwise ignore (--Kp, --Kd, --T, --viscous, --gravity are honoured)."""
    given = [flag for flag, on in (
        ("--param", bool(args.param)), ("--map", bool(args.map)),
        ("--range", bool(args.range)), ("--q", args.q is not None),
        ("--mhat", args.mhat != "constant_part"), ("--mhat-scale", args.mhat_scale != "1"),
        ("--m", args.m is not None), ("--b", args.b is not None),
        ("--mhat-scalar", args.mhat_scalar is not None),
        ("--viscous", len(args.viscous) > 1)) if on]
    if given:
        raise ConfigError(f"{', '.join(given)}: the paper's table (no --controller) fixes "
                          "each loop's M̂, parameters and configurations (one --viscous "
                          "value); give --controller NAME to analyse your own loop")


def _grid(name: str, ranges: dict[str, str], n: int) -> np.ndarray:
    if name not in _RANGES:
        raise ConfigError(f"--map: expected parameters among {', '.join(_RANGES)}; got {name!r}")
    lo, hi, log = _RANGES[name]
    if name in ranges:
        parts = ranges[name].split(":")
        try:
            lo, hi = float(parts[0]), float(parts[1])
            n = int(parts[2]) if len(parts) > 2 and parts[2] != "log" else n
        except (ValueError, IndexError):
            raise ConfigError(f"--range {name}: expected LO:HI[:N][:log], "
                              f"got {ranges[name]!r}") from None
        log = parts[-1] == "log"
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ConfigError(f"--range {name}: expected finite LO < HI, got {ranges[name]!r}")
        if log and lo <= 0:
            raise ConfigError(f"--range {name}: a log range needs LO > 0, got {ranges[name]!r}")
    if not 2 <= n <= _MAX_N:
        raise ConfigError(f"--range {name}: expected 2 to {_MAX_N} grid points, got {n}")
    return np.geomspace(lo, hi, n) if log else np.linspace(lo, hi, n)


#: grid points per map axis at most (a map is N^2 loop analyses)
_MAX_N = 400


def _vec(x: list[float]) -> Any:
    return x[0] if len(x) == 1 else np.array(x)


def run(args: argparse.Namespace) -> int:
    from tddob.analysis import LinearPlant, LoopSpec, linearize, stability_map
    from tddob.paper.loops import paper_loops

    if not 2 <= args.n <= _MAX_N:
        raise ConfigError(f"--n: expected 2 to {_MAX_N} grid points per map axis, got {args.n}")
    ranges = {}
    for item in args.range:
        if "=" not in item:
            raise ConfigError(f"--range: expected NAME=LO:HI[:N][:log], got {item!r}")
        k, v = item.split("=", 1)
        ranges[k.strip()] = v
    for item in args.map:  # every grid checked before any work is done
        for nm in item.split(","):
            _grid(nm.strip(), ranges, args.n)
    out_dir = Path(args.out) if args.out else None
    report: dict[str, Any] = {}

    params = _params(args.param)  # before any work: an unknown name fails at once
    if args.controller and ":" in args.controller:  # stddob:K=2, the spelling of simulate
        from tddob.scenario import parse_controller

        args.controller, inline = parse_controller(args.controller)
        params = {**_params([f"{k}={v}" for k, v in inline.items()]), **params}
    from tddob.paper.loops import default_configuration, runs_paper_loops

    paper = runs_paper_loops(args.robot, args.controller, paper=args.paper)
    if paper:
        if args.controller is None:
            _paper_only_refusals(args)
        Ts = args.T or [1e-4, 1e-3, 5e-3]
        grav = args.gravity or "linearised"
        Kp, Kd = _vec(args.Kp), _vec(args.Kd)
        rows = [r for T in Ts for r in paper_loops(T, gravity=grav, Kp=Kp, Kd=Kd,
                                                   viscous=float(args.viscous[0]))]
        report["paper"] = rows
        report["paper_gains"] = {"Kp": list(args.Kp), "Kd": list(args.Kd)}
        if not args.json:
            gains = (f"Kp={' '.join(f'{x:g}' for x in args.Kp)}, "
                     f"Kd={' '.join(f'{x:g}' for x in args.Kd)}")
            print(f"The paper's loops on two_link ({gains}, M̂ = eq. 24, viscous "
                  f"{args.viscous[0]:g} N m s/rad, Coulomb dropped, gravity {grav}):")
            print(f"{'T [ms]':>7} {'figure':<34} {'controller':<17} {'where':<9} "
                  f"{'q':<17} {'rho':>9} {'growth[1/s]':>12} {'f[Hz]':>7}  verdict")
            for r in rows:
                qs = "[" + ", ".join(f"{x:.3f}" for x in r["q"]) + "]"
                verdict = ("stable" if r["stable"] else "UNSTABLE") + (
                    f", x2 in {math.log(2) / r['growth']:.3g} s" if r["growth"] > 0 else
                    f", 1/e in {1 / -r['growth']:.3g} s")
                print(f"{r['T'] * 1e3:7.2f} {r['figure']:<34} {r['controller']:<17} "
                      f"{r['where']:<9} {qs:<17} {r['rho']:9.6f} {r['growth']:12.4g} "
                      f"{r['freq']:7.1f}  {verdict}")
        if args.freq:
            from tddob.analysis.frequency import format_rows
            from tddob.paper.frequency import paper_frequency_section

            report["paper_frequency"] = paper_frequency_section(
                Ts, out_dir=out_dir, gravity=grav, Kp=Kp, Kd=Kd,
                viscous=float(args.viscous[0]))
            for sec in report["paper_frequency"] if not args.json else []:
                print(f"frequency domain at the goal, T = {sec['T'] * 1e3:g} ms:")
                print("\n".join(format_rows(sec["loops"])))
            from tddob.analysis.continuous import convergence, format_convergence

            report["paper_forms"] = convergence()
            if not args.json:
                print("\n".join(format_convergence(report["paper_forms"])))
        if args.controller is None:
            return _finish(report, out_dir, args)

    from tddob import _validate as val
    from tddob.cli.simulate import mhat_scale

    name = args.controller or "pd"
    Ts = args.T or [1e-3]
    grav = args.gravity or "compensated"
    if args.robot is None:
        if args.m is None or args.mhat_scalar is None:
            raise ConfigError("--m/--mhat-scalar: the scalar form needs --m and --mhat-scalar "
                              "(or give a ROBOT)")
        plant = LinearPlant.scalar(args.m, args.b if args.b is not None else 0.0)
        alpha = mhat_scale(args.mhat_scale)
        if isinstance(alpha, str):
            raise ConfigError(f"--mhat-scale: {alpha} needs a ROBOT (its M(q) over the "
                              "workspace); the scalar form takes a number")
        Mhat: Any = np.array([[val.positive_scalar("--mhat-scale", alpha) * args.mhat_scalar]])
        joint_names: list[str] | None = None
    else:
        from tddob.cli import robot_from_args
        from tddob.cli.simulate import flag_names
        from tddob.scenario import mhat_of
        robot = robot_from_args(args)
        q: Any = args.q if args.q is not None else default_configuration(robot)
        visc = _vec(args.viscous) if args.b is None else args.b
        plant = LinearPlant.from_robot(robot, q, viscous=visc, gravity=grav)
        alpha = mhat_scale(args.mhat_scale)
        if not isinstance(alpha, str):
            val.positive_scalar("--mhat-scale", alpha)
        try:
            Mhat = mhat_of(robot, args.mhat, alpha)
        except ConfigError as e:
            raise flag_names(e) from e
        joint_names = list(robot.joint_names)
    if name in ("ct", "stddob_exact"):
        Mhat = None
    fields_ = set(_param_names())
    extra = {k: params.pop(k) for k in list(params) if k not in fields_}
    if extra:  # a law's own parameters (stddob's anti_windup): LoopSpec.params
        params["params"] = extra
    results, specs = [], []
    for T in Ts:
        spec = LoopSpec(name, Mhat, T, Kp=_vec(args.Kp), Kd=_vec(args.Kd),
                        njoints=plant.nv, **params)
        specs.append((spec, plant))
        L = linearize(spec, plant)
        results.append({**L.summary(), "spec": spec.to_dict(),
                        "eigenvalues_abs_top": np.abs(L.eigenvalues[:6]).tolist()})
        if not args.json:
            print(f"{spec.label} on {plant.label} at T = {T:g} s: rho = {L.rho:.6f}, growth = "
                  f"{L.growth:.4g} 1/s, freq = {L.freq:.3g} Hz, "
                  f"{'stable' if L.stable else 'UNSTABLE'}")
    report["loops"] = results
    if args.interface:
        from tddob.analysis import interface_growth

        report["interface"] = [interface_growth(spec_, plant_) for spec_, plant_ in specs]
        for g in report["interface"] if not args.json else []:
            missed = ", ".join(f"every {m}: {v:+.4g}" for m, v in g["missed_every"].items())
            print(f"  T = {g['T']:g} s interface: growth {g['nominal']:+.4g} 1/s; one-period "
                  f"delay {g['one_period_delay']:+.4g} 1/s; missed commands ({missed}) 1/s")
    if args.freq:
        from tddob.analysis.disk import disk_margins, format_disk
        from tddob.analysis.frequency import format_margins, frequency_section
        from tddob.judgment.fragility import fragile_flags

        report["frequency"] = frequency_section(specs, out_dir=out_dir, stem=f"bode_{name}",
                                                joint_names=joint_names)
        for fr, (spec_, plant_) in zip(report["frequency"]["loops"], specs, strict=True):
            fr["disk_margins"] = disk_margins(spec_, plant_, joint_names=joint_names)
            if not args.json:
                print(f"  T = {fr['T']:g} s margins: {format_margins(fr['margins'])}")
                print(f"  T = {fr['T']:g} s {format_disk(fr['disk_margins'])}")
            flags = fragile_flags(fr["margins"], fr["T"], joint_names) if fr["stable"] else []
            fr["fragile"] = flags
            if flags and not args.json:
                print(f"  FRAGILE: {', '.join(flags)}")
    if args.workspace is not None:
        if args.robot is None:
            raise ConfigError("--workspace: needs a ROBOT (its poses)")
        from tddob.analysis.workspace import workspace_map

        alphas = (_grid("alpha", ranges, 8) if "alpha" in ranges
                  else np.linspace(0.2, 1.6, 8))
        wm = workspace_map(robot, specs[0][0], alpha=alphas, n_poses=args.workspace,
                           viscous=visc, gravity=grav)
        ws = wm.summary()
        if out_dir is not None:
            wm.plot(out_dir / f"workspace_{name}.png")
            ws["png"] = f"workspace_{name}.png"
        report["workspace"] = ws
        if not args.json:
            share = ", ".join(f"{a:.3g}: {100 * x:.0f} %" for a, x in
                              zip(ws["alpha"], ws["share_stable"], strict=True))
            print(f"  workspace ({ws['n_poses']} poses), stable share per alpha: {share}")
    if args.limit_cycles:
        if args.robot is None:
            raise ConfigError("--limit-cycles: needs a ROBOT (its torque limits)")
        from tddob.analysis.describing import limit_cycles, plot_cycles

        qg = plant.q0
        bias = (robot.gravity(robot.configuration(qg)) if grav == "linearised"
                else None)
        lc = limit_cycles(specs[0][0], plant, tau_limit=robot.effort_limits,
                          coulomb=args.coulomb or None, tau_bias=bias)
        if out_dir is not None:
            plot_cycles(lc, out_dir / f"limit_cycles_{name}.png")
            lc["png"] = f"limit_cycles_{name}.png"
        report["limit_cycles"] = lc
        if not args.json:
            print(f"  limit cycles (describing functions): {lc['verdict']}")
    maps = []
    for item in args.map:
        names = [s.strip() for s in item.split(",")]
        if len(names) != 2:
            raise ConfigError(f"--map: expected two names X,Y, got {item!r}")
        if out_dir is None:
            raise ConfigError("--out: --map writes files; give an output folder")
        spec = LoopSpec(name, Mhat, Ts[0], Kp=_vec(args.Kp), Kd=_vec(args.Kd),
                        njoints=plant.nv, **params)
        m = stability_map(spec, plant, (names[0], _grid(names[0], ranges, args.n)),
                          (names[1], _grid(names[1], ranges, args.n)))
        stem = f"map_{spec.controller}_{names[0]}_{names[1]}"
        m.plot(out_dir / f"{stem}.png")
        from tddob.io import write_json

        write_json(out_dir / f"{stem}.json", json_ready(m.to_dict()))
        maps.append({"x": names[0], "y": names[1], "png": f"{stem}.png",
                     "stable_fraction": float(np.mean(m.stable))})
        if not args.json:
            print(f"map {names[0]} x {names[1]}: {100 * np.mean(m.stable):.0f}% stable -> "
                  f"{out_dir / (stem + '.png')}")
    report["maps"] = maps
    return _finish(report, out_dir, args)


def _finish(report: dict[str, Any], out_dir: Path | None, args: argparse.Namespace) -> int:
    from tddob.cli import emit_json

    if out_dir is not None:
        from tddob.io import write_json

        write_json(out_dir / "analysis.json", json_ready(report))
    if args.json:
        emit_json(report)
    return 0
