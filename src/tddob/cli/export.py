"""``tddob export``: a law as C99, ros2_control parameters and package, and golden vectors.

Example (the damped STD DOB on the paper's arm, checked by compiling it)::

    tddob export two_link --controller stddob:K=2,D=10 --friction 5 3 \\
        --q-start 0.7854 -0.7854 --q-goal 1.355 0.7854 --out out/law --verify
"""

from __future__ import annotations

import argparse
from typing import Any

from tddob.errors import ConfigError

#: flags of the run's description that are no part of a scenario
_NOT_SCENARIO = {"progress", "help"}


def register(sub: Any) -> None:
    from tddob.cli import HelpFormatter
    from tddob.cli.simulate import add_scenario_arguments
    from tddob.export import DEFAULT_GOLDEN_STEPS, DEFAULT_NAME

    p = sub.add_parser(
        "export", help="export a law: C99 step, ros2_control YAML and package, golden vectors",
        description=(__doc__ or "").splitlines()[0], formatter_class=HelpFormatter)
    dests = add_scenario_arguments(p, robot_optional=True)
    kept = [d for d in dests if d not in _NOT_SCENARIO]
    p.set_defaults(scenario_defaults={d: p.get_default(d) for d in kept})
    g = p.add_argument_group("export")
    g.add_argument("--scenario", default=None, metavar="FILE",
                   help="the run as a scenario file (.json / .toml, as Scenario.save writes); "
                        "then give no robot and no run flags")
    g.add_argument("--out", required=True, help="output folder (required)")
    g.add_argument("--name", default=DEFAULT_NAME,
                   help="the C prefix of every file and symbol (a C identifier)")
    g.add_argument("--golden-steps", type=int, default=DEFAULT_GOLDEN_STEPS,
                   help="sampling instants of the golden run (at most the duration's)")
    g.add_argument("--force", action="store_true",
                   help="replace the files of an earlier export in --out")
    g.add_argument("--verify", action="store_true",
                   help="compile the C with -std=c99 -Wall -Wextra -Werror -pedantic, run the "
                        "golden check, the software-in-the-loop run and the ros2_control "
                        "core's test (needs a C compiler; the core, a C++ one)")
    g.add_argument("--plot", default=None, metavar="PNG",
                   help="with --verify: draw the Python and the C trajectories and their "
                        "difference")
    g.add_argument("--json", action="store_true", help="print a JSON summary")
    p.set_defaults(func=run)


def _scenario(args: argparse.Namespace) -> Any:
    from tddob.cli.simulate import _check_numbers, scenario_of
    from tddob.export import scenario_of as load

    if args.scenario is None:
        if args.robot is None:
            raise ConfigError("robot: expected a catalog name or a URDF path (or --scenario "
                              "FILE), got none")
        _check_numbers(args)
        return scenario_of(args)
    given = [d for d, v in args.scenario_defaults.items() if getattr(args, d) != v]
    if given:
        flag = "robot" if given[0] == "robot" else "--" + given[0].replace("_", "-")
        raise ConfigError(f"--scenario: the scenario file describes the whole run; got "
                          f"{flag} as well (give one or the other)")
    return load(args.scenario)


def run(args: argparse.Namespace) -> int:
    from tddob.cli import emit_json
    from tddob.cli.simulate import flag_names
    from tddob.export import export_law

    if args.plot is not None and not args.verify:
        raise ConfigError("--plot: draws the software-in-the-loop run of --verify; give "
                          "--verify too")
    try:
        scenario = _scenario(args)
        manifest = export_law(scenario, args.out, name=args.name, force=args.force,
                              golden_steps=args.golden_steps)
    except ConfigError as e:
        text = str(e)
        for key, flag in (("name:", "--name:"), ("golden_steps:", "--golden-steps:")):
            if text.startswith(key):
                raise type(e)(flag + text[len(key):]) from e
        raise flag_names(e) from e
    summary: dict[str, Any] = {k: manifest[k] for k in (
        "name", "label", "robot", "joint_names", "nv", "nx", "T", "uses_acceleration",
        "tau_limit", "golden")}
    summary["out"] = args.out
    summary["files"] = manifest["written"]
    if args.verify:
        summary["verify"] = verify(scenario, args.out, args.name, plot=args.plot)
    if args.json:
        emit_json(summary)
    else:
        g = manifest["golden"]
        print(f"{manifest['label']} on {manifest['robot']} (nv = {manifest['nv']}, nx = "
              f"{manifest['nx']}, T = {manifest['T']:g} s) -> {args.out}: "
              f"{len(manifest['written'])} files; golden run {g['rows']} instants, "
              f"{g['saturated_rows']} saturated")
        if args.verify:
            v = summary["verify"]
            passed = "passed" if v["golden"]["passed"] else "FAILED"
            print(f"verify: strict C99 compile {v['strict_compile_s']:.2f} s; golden "
                  f"{v['golden']['rows']} rows, max rel |tau - golden| "
                  f"{v['golden']['max_rel_tau']:.2e} ({passed}); "
                  f"software in the loop: max |q_C - q_py| {v['sil']['max_abs_q']:.2e} rad, "
                  f"|tau| {v['sil']['max_abs_tau']:.2e} N m over {v['sil']['rows']} instants")
            core = v["core"]
            state = "passed" if core["passed"] else "FAILED"
            print("ros2_control core: " + (f"skipped ({core['skipped']})" if "skipped" in core
                                           else f"{core['output']} ({state})"))
    ok = not args.verify or (summary["verify"]["golden"]["passed"]
                             and summary["verify"]["sil"]["max_abs_q"] <= 1e-12
                             and summary["verify"]["core"]["passed"])
    return 0 if ok else 1


def verify(scenario: Any, out: str, name: str, plot: str | None = None) -> dict[str, Any]:
    """Compile strictly, run the golden check, and run the C law in the loop against the
    Python law (both on the reference loop, over the golden run's instants)."""
    from tddob.errors import DependencyMissingError
    from tddob.export import check_strict, run_golden
    from tddob.export.compare import compare_sil
    from tddob.export.sil import run_core_test

    strict = check_strict(out, name)
    golden = run_golden(out, name)
    sil = compare_sil(scenario, out, name, steps=golden["rows"], plot=plot)
    try:
        core: dict[str, Any] = run_core_test(out, name)
    except DependencyMissingError as e:  # the C law is checked; the C++ core needs c++
        core = {"skipped": str(e), "passed": True}
    return {"strict_compile_s": strict, "golden": golden, "sil": sil, "core": core}
