"""Export a tuned law to the real arm: C99, ros2_control parameters and package, golden
vectors; and run the exported C in tddob's own loop (software in the loop).

``export_law(scenario, out)`` writes into the folder ``out`` (docs/export.md):

* ``NAME.h`` / ``NAME.c``: the law (:mod:`tddob.export.c_code`);
* ``NAME.yaml``: its parameters in ros2_control's per-joint map convention
  (:mod:`tddob.export.ros2`);
* ``NAME_golden.csv`` / ``NAME_golden.json``: a tddob run's inputs and outputs
  (:mod:`tddob.export.golden`) and ``NAME_golden_test.c``, which checks the C step against them;
* ``NAME_controller/``: the ros2_control controller package;
* ``NAME_export.json``: what was exported, from what, with each file's SHA-256.

Every file is rendered in memory before the first is written; each is written atomically,
and an error while writing removes the files this call had created. Files that exist
already are refused unless ``force``. :func:`compile_law` (:mod:`tddob.export.sil`) turns
an export back into a controller.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
from pathlib import Path
from typing import Any

from tddob import _validate as val
from tddob.errors import ConfigError
from tddob.export.law import IDEAL_REFUSAL, ExportedLaw, check_name, exported_law
from tddob.export.sil import (
    CompiledController,
    check_strict,
    compile_law,
    find_compiler,
    run_golden,
)

__all__ = ["export_law", "render_export", "exported_law", "ExportedLaw", "compile_law",
           "CompiledController", "find_compiler", "check_strict", "run_golden", "scenario_of",
           "DEFAULT_NAME", "DEFAULT_GOLDEN_STEPS"]

DEFAULT_NAME = "tddob_law"
DEFAULT_GOLDEN_STEPS = 1000


def _generator() -> str:
    from tddob import __version__

    return f"tddob {__version__}"


def scenario_of(scenario: Any) -> Any:
    """A :class:`~tddob.scenario.Scenario` from a Scenario, a dict or a scenario file."""
    from tddob.scenario import Scenario

    if isinstance(scenario, Scenario):
        return scenario
    if isinstance(scenario, (str, Path)):
        return Scenario.load(scenario)
    if isinstance(scenario, dict):
        return Scenario.from_dict(scenario)
    raise ConfigError(f"scenario: expected a Scenario, a dict or a scenario file, got "
                      f"{type(scenario).__name__}")


def render_export(ex: ExportedLaw, golden: Any, name: str) -> dict[str, str]:
    """Every file of an export, relative path -> text (nothing written)."""
    from tddob.export import c_code, ros2
    from tddob.export.golden import FORMAT, golden_columns, render_csv

    gen = _generator()
    h = c_code.render_header(ex, name, generator=gen)
    c = c_code.render_source(ex, name, generator=gen)
    yaml = ros2.render_yaml(ex, name, generator=gen)
    csv = render_csv(golden, ex.joint_names)
    law = ex.law
    lim = law.tau_limit
    meta_golden = {
        "format": FORMAT, "file": f"{name}_golden.csv", "rows": len(golden),
        "columns": golden_columns(ex.joint_names), "T": law.T,
        "q0": golden.q0.tolist(), "v0": golden.v0.tolist(),
        "uses_acceleration": ex.uses_acceleration, "has_estimate": law.has_estimate,
        "saturated_rows": golden.saturated_rows(lim, ex.nv),
        "drive_rows": golden.drive_rows(ex.nv),
        "run_message": golden.message, "run_success": golden.success,
        "check": f"{name}_golden_test.c: init(q0, v0), then per row command(q_d, v_d, a_d, "
                 "q, v, a), tau and d_hat within 1e-9 of max(1, |value|), then "
                 "commit(tau_applied)",
        "note": "q, v, a are the measured signals the law read (a = 0 when it reads none); "
                "tau is the command after the law's saturation, tau_applied the torque the "
                "drive applied (drive_rows: the instants where they differ)",
    }
    files = {f"{name}.h": h, f"{name}.c": c, f"{name}.yaml": yaml,
             f"{name}_golden.csv": csv,
             f"{name}_golden.json": json.dumps(meta_golden, indent=2) + "\n",
             f"{name}_golden_test.c": c_code.render_golden_test(name, generator=gen)}
    files.update(ros2.package_files(ex, name, generator=gen, law_c=c, law_h=h, yaml=yaml,
                                    golden_csv=csv))
    manifest = {
        "generator": gen, "name": name, "controller": ex.name, "label": ex.label,
        "robot": ex.robot, "joint_names": list(ex.joint_names), "nv": ex.nv, "nx": law.nx,
        "T": law.T, "states": list(law.states), "outputs": list(law.outputs),
        "uses_acceleration": ex.uses_acceleration,
        "rate_step": None if ex.rate_step is None else [
            float(x) if x < float("inf") else None for x in ex.rate_step],
        "tau_limit": None if lim is None else [float(x) if x < float("inf") else None
                                               for x in lim],
        "params": ex.params, "scenario": ex.scenario,
        "golden": {k: meta_golden[k] for k in ("rows", "saturated_rows", "drive_rows",
                                                 "run_message")},
        "files": {p: hashlib.sha256(t.encode("utf-8")).hexdigest() for p, t in files.items()},
    }
    from tddob.io import json_ready

    files[f"{name}_export.json"] = json.dumps(json_ready(manifest), indent=2) + "\n"
    return files


def _write(out: Path, files: dict[str, str], force: bool) -> list[str]:
    from tddob.io import write_text

    if out.exists() and not out.is_dir():
        raise ConfigError(f"out: expected a folder, got the file {out}")
    if not force:
        taken = sorted(p for p in files if (out / p).exists())
        if taken:
            raise ConfigError(f"out: {out / taken[0]} exists ({len(taken)} of the export's "
                              "files do); --force (force=True) to replace them")
    created: list[Path] = []
    written = []
    try:
        for rel, text in files.items():
            path = out / rel
            new = not path.exists()
            write_text(path, text)
            if new:
                created.append(path)
            written.append(str(path))
    except BaseException:
        for p in created:
            with contextlib.suppress(OSError):
                p.unlink()
        raise
    return written


def export_law(scenario: Any, out: str | Path, *, name: str = DEFAULT_NAME,
               force: bool = False, golden_steps: int = DEFAULT_GOLDEN_STEPS) -> dict[str, Any]:
    """Export the law of ``scenario`` into the folder ``out`` (see the module docstring).

    Args:
        scenario: a :class:`~tddob.scenario.Scenario`, its dict, or a scenario file.
        out: the folder (created if needed).
        name: the C prefix of every symbol and file (a C identifier).
        force: replace files of an earlier export.
        golden_steps: sampling instants of the golden run (the scenario's duration caps it).

    Returns:
        The manifest (``NAME_export.json``'s content) with ``written``: the paths.

    Raises:
        ConfigError: an oracle or the idealised acceleration (one line), a bad name, files
            that exist (without ``force``); the scenario's own errors.
    """
    from tddob.controllers import CONTROLLERS

    name = check_name(name)
    steps = val.positive_int("golden_steps", golden_steps)
    s = scenario_of(scenario)
    info = CONTROLLERS.get(s.controller)
    if info is not None and info.needs_robot:
        raise ConfigError(f"controller: {s.controller!r} is an oracle that needs M(q) at run "
                          "time; only laws with a constant M̂ (pd, tddob, stddob, dob or a "
                          "registered LinearLaw) can be exported")
    if s.params.get("accel") == "ideal":  # before the build: its own errors come later
        raise ConfigError(IDEAL_REFUSAL.format(name=s.controller))
    b = s.build()
    ex = exported_law(b.controller, joint_names=b.robot.joint_names,
                      plant_tau_limit=b.plant.tau_limit,
                      plant_tau_rate_limit=b.plant.tau_rate_limit, robot=b.robot.name,
                      label=s.label,
                      scenario=s.to_dict())
    from tddob.export.golden import record

    golden = record(ex, b, steps)
    files = render_export(ex, golden, name)
    written = _write(Path(out), files, force)
    manifest = json.loads(files[f"{name}_export.json"])
    manifest["written"] = written
    return manifest  # type: ignore[no-any-return]

