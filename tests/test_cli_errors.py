"""Every subcommand prints a bad input as one line, without a traceback, and exits 2.

Run in subprocesses (``python -m tddob``), as a user would: unknown flags for every
subcommand the CLI discovers, unknown robots (closest names first), bad ``--param``,
bad numbers (``--T -1``, ``--T nan``, ``--duration inf``, negative gains, zero counts),
broken files (a hostile URDF, a corrupt .npz, a missing sweep file) and an output
folder that cannot be made. Each case names what the message must mention. The
subprocesses run two at a time, once per session.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tddob.cli import build_parser
from tddob.result import ARRAY_FIELDS, Result

HOSTILE = Path(__file__).parent / "data" / "hostile_urdf"
ROOT = Path(__file__).resolve().parents[1]


def subcommands() -> list[str]:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sorted(sub.choices)


#: the required arguments of each subcommand, so that the unknown flag is what is wrong
REQUIRED = {"simulate": ["two_link", "--out", "{tmp}/o"], "viz": ["two_link", "--out",
                                                                 "{tmp}/o.html"],
            "inspect": ["two_link"], "export": ["two_link", "--out", "{tmp}/x"],
            "robust": ["two_link"],
            "edit-urdf": ["two_link", "--scale", "2", "--out", "{tmp}/e.urdf"]}


@dataclass(frozen=True)
class Case:
    id: str
    argv: tuple[str, ...]
    needle: str  # what the one-line message must contain
    xfail: str = ""


def c(id: str, needle: str, *argv: str, xfail: str = "") -> Case:
    return Case(id, tuple(argv), needle, xfail)


SIM = ("simulate", "two_link", "--out", "{tmp}/sim", "--duration", "0.01", "--no-plots")
CASES: list[Case] = [
    c(f"{cmd}-unknown-flag", "--bad-flag", cmd, *REQUIRED.get(cmd, []), "--bad-flag")
    for cmd in subcommands()
] + [
    c("no-such-command", "nonsense", "nonsense"),
    # simulate
    c("sim-unknown-robot", "closest first): two_link", *SIM[:1], "two_lnk", *SIM[2:]),
    c("sim-missing-urdf", "no such URDF", "simulate", "{tmp}/none.urdf", "--out", "{tmp}/s"),
    c("sim-hostile-urdf", "axis", "simulate", str(HOSTILE / "axis_nan.urdf"), "--out",
      "{tmp}/s"),
    c("sim-T-negative", "--T", *SIM, "--T", "-1"),
    c("sim-T-nan", "--T", *SIM, "--T", "nan"),
    c("sim-T-inf", "--T", *SIM, "--T", "inf"),
    c("sim-T-text", "--T", *SIM, "--T", "1ms"),
    c("sim-duration-negative", "--duration", *SIM, "--duration", "-1"),
    c("sim-duration-inf", "--duration", *SIM, "--duration", "inf"),
    c("sim-duration-below-T", "duration", *SIM, "--duration", "1e-5"),
    c("sim-substeps-zero", "substeps", *SIM, "--substeps", "0"),
    c("sim-substeps-float", "--substeps", *SIM, "--substeps", "1.5"),
    c("sim-log-every-zero", "log_every", *SIM, "--log-every", "0"),
    c("sim-seed-negative", "seed", *SIM, "--seed", "-1"),
    c("sim-Kp-negative", "Kp", *SIM, "--Kp", "-80"),
    c("sim-Kd-nan", "Kd", *SIM, "--Kd", "nan"),
    c("sim-Kp-shape", "--Kp", *SIM, "--Kp", "1", "2", "3"),
    c("sim-param-unknown", "bogus", *SIM, "--param", "bogus=1"),
    c("sim-param-no-value", "--param", *SIM, "--param", "K"),
    c("sim-param-K-negative", "K", *SIM, "--controller", "stddob", "--param", "K=-1"),
    c("sim-param-K-text", "K", *SIM, "--controller", "stddob", "--param", "K=abc"),
    c("sim-param-K-side", "K_side", *SIM, "--controller", "stddob", "--param", "K_side=mid"),
    c("sim-param-accel", "accel", *SIM, "--controller", "tddob", "--param", "accel=magic"),
    c("sim-param-g-zero", "g", *SIM, "--controller", "dob", "--param", "g=0"),
    c("sim-unknown-controller", "closest first): pd", *SIM, "--controller", "pdd"),
    c("sim-unknown-mhat", "closest first): constant_part", *SIM, "--mhat", "constant"),
    c("sim-tau-limit-negative", "tau_limit", *SIM, "--tau-limit", "-5"),
    c("sim-tau-limit-text", "--tau-limit", *SIM, "--tau-limit", "big"),
    c("sim-controller-tau-limit", "tau_limit", *SIM, "--controller-tau-limit", "0"),
    c("sim-q-start-shape", "--q-start", *SIM, "--q-start", "1", "2", "3"),
    c("sim-q-goal-nan", "nan", *SIM, "--q-goal", "nan", "0"),
    c("sim-q-goal-outside", "joint1", *SIM, "--q-goal", "9", "0"),
    c("sim-q-start-outside", "--q-start: joint 'joint2'", *SIM, "--q-start", "0", "-4",
      "--q-goal", "0", "0"),
    c("sim-too-fast", "velocity limit", *SIM, "--reference", "quintic", "--move-time",
      "0.01", "--q-goal", "2", "0"),
    c("sim-friction-negative", "Fc", *SIM, "--friction", "-1", "3"),
    c("sim-smooth-zero", "--smooth-velocity", *SIM, "--friction", "5", "3",
      "--smooth-velocity", "0"),
    c("sim-counts-zero", "counts_per_rev", *SIM, "--counts-per-rev", "0"),
    c("sim-noise-negative", "position_noise", *SIM, "--position-noise", "-0.1"),
    c("sim-move-time-zero", "--move-time", *SIM, "--reference", "quintic", "--move-time", "0"),
    c("sim-v-max-zero", "v_max", *SIM, "--reference", "trapezoidal", "--v-max", "0"),
    c("sim-freq-negative", "freq", *SIM, "--reference", "sinusoid", "--freq", "-1"),
    c("sim-t0-negative", "--t0", *SIM, "--t0", "-1"),
    c("sim-lock-unknown", "'nojoint'", *SIM, "--lock", "nojoint"),
    c("sim-mhat-scale-text", "--mhat-scale", *SIM, "--mhat-scale", "big"),
    c("sim-out-is-a-file", "{tmp}/afile", "simulate", "two_link", "--out", "{tmp}/afile/sub",
      "--duration", "0.01", "--no-plots"),
    # export
    c("export-oracle", "'ct' is an oracle that needs M(q)", "export", "two_link",
      "--controller", "ct", "--out", "{tmp}/x"),
    c("export-bad-name", "--name: expected a lower-case C identifier", "export", "two_link",
      "--name",
      "9lives", "--out", "{tmp}/x"),
    c("export-golden-steps-zero", "--golden-steps", "export", "two_link", "--golden-steps",
      "0", "--out", "{tmp}/x"),
    c("export-scenario-and-robot", "--scenario: the scenario file describes the whole run",
      "export", "two_link", "--scenario", "{tmp}/run.json", "--out", "{tmp}/x"),
    # inspect, viz
    c("inspect-unknown-robot", "closest first): two_link", "inspect", "two_lnk"),
    c("inspect-samples-zero", "--samples", "inspect", "two_link", "--samples", "0"),
    c("inspect-seed-negative", "--seed", "inspect", "two_link", "--seed", "-1"),
    c("inspect-lock-unknown", "nope", "inspect", "two_link", "--lock", "nope"),
    c("inspect-hostile-urdf", "ENTITY", "inspect", str(HOSTILE / "dtd_billion_laughs.urdf")),
    # edit-urdf
    c("edit-unknown-robot", "closest first): two_link", "edit-urdf", "two_lnk", "--scale", "2",
      "--out", "{tmp}/e.urdf"),
    c("edit-payload-no-link", "--link", "edit-urdf", "two_link", "--payload", "1", "--out",
      "{tmp}/e.urdf"),
    c("edit-unknown-link", "closest first): tool", "edit-urdf", "two_link", "--payload", "1",
      "--link", "tol", "--out", "{tmp}/e.urdf"),
    c("edit-scale-negative", "scale", "edit-urdf", "two_link", "--scale", "-1", "--out",
      "{tmp}/e.urdf"),
    c("edit-payload-nan", "mass", "edit-urdf", "two_link", "--payload", "nan", "--link", "tool",
      "--out", "{tmp}/e.urdf"),
    c("viz-unknown-robot", "closest first): two_link", "viz", "two_lnk", "--out", "{tmp}/v.html"),
    c("viz-missing-result", "no such", "viz", "{tmp}/missing.npz", "--out", "{tmp}/v.html"),
    c("viz-corrupt-result", "corrupt.npz", "viz", "{tmp}/corrupt.npz", "--out", "{tmp}/v.html"),
    c("viz-truncated-result", "truncated.npz", "viz", "{tmp}/truncated.npz", "--out",
      "{tmp}/v.html"),
    c("viz-result-from-a-path", "pass --robot", "viz", "{tmp}/from_path.npz", "--out",
      "{tmp}/v.html"),
    c("viz-fps-nan", "fps", "viz", "{tmp}/good.npz", "--out", "{tmp}/v.html", "--fps", "nan"),
    c("viz-fps-zero", "fps", "viz", "{tmp}/good.npz", "--out", "{tmp}/v.html", "--fps", "0"),
    c("viz-result-robot", "closest first): two_link", "viz", "{tmp}/good.npz", "--out",
      "{tmp}/v.html", "--robot", "two_lnk"),
    # analyze (engineer A)
    c("analyze-unknown-robot", "closest first): two_link", "analyze", "two_lnk"),
    c("analyze-T-negative", "T", "analyze", "two_link", "--T", "-1"),
    c("analyze-T-nan", "T", "analyze", "two_link", "--T", "nan"),
    c("analyze-unknown-controller", "closest first): pd", "analyze", "two_link",
      "--controller", "pdd"),
    c("analyze-Kp-negative", "Kp", "analyze", "two_link", "--controller", "pd", "--Kp", "-1"),
    c("analyze-param-unknown", "bogus", "analyze", "two_link", "--controller", "pd",
      "--param", "bogus=1"),
    c("analyze-paper-ignores-Kp", "Kp", "analyze", "two_link", "--Kp", "-1"),
    c("analyze-freq-T-zero", "T", "analyze", "two_link", "--controller", "pd", "--freq",
      "--T", "0"),
    # compare (engineer L)
    c("compare-unknown-robot", "closest first): two_link", "compare", "two_lnk", "--out",
      "{tmp}/c"),
    c("compare-T-negative", "T", "compare", "two_link", "--T", "-1", "--out", "{tmp}/c"),
    c("compare-duration-nan", "duration", "compare", "two_link", "--duration", "nan",
      "--out", "{tmp}/c"),
    c("compare-seed-negative", "seed", "compare", "two_link", "--seed", "-1", "--out",
      "{tmp}/c"),
    # sweep (engineer W)
    c("sweep-missing-file", "missing.toml", "sweep", "{tmp}/missing.toml", "--store",
      "{tmp}/st"),
    c("sweep-workers-zero", "--workers", "sweep", "{tmp}/ok.toml", "--store", "{tmp}/st",
      "--workers", "0"),
    c("sweep-batch-zero", "--batch-size", "sweep", "{tmp}/ok.toml", "--store", "{tmp}/st",
      "--batch-size", "0"),
    c("sweep-bad-toml", "not valid TOML", "sweep", "{tmp}/bad.toml", "--store", "{tmp}/st"),
    c("sweep-summary-missing", "missing_store", "sweep", "--summary", "{tmp}/missing_store"),
    # reproduce (must refuse before running anything)
    c("reproduce-T-negative", "T", "reproduce", "--T", "-1", "--out", "{tmp}/r"),
    c("reproduce-T-nan", "T", "reproduce", "--T", "nan", "--out", "{tmp}/r"),
    c("reproduce-other-T", "other_T", "reproduce", "--other-T", "-1", "--out", "{tmp}/r"),
    # issue 14: bounds before allocation, grids, locks, outputs, hostile Result files
    c("sim-duration-1e15", "step limit", *SIM[:4], "--duration", "1e15", "--no-plots"),
    c("sim-duration-1e300", "step limit", *SIM[:4], "--duration", "1e300", "--no-plots"),
    c("sim-T-1e-300", "1e-300", *SIM, "--T", "1e-300"),
    c("sim-duration-over-T-overflows", "step limit", *SIM[:4], "--duration", "1e308", "--T",
      "1e-7", "--no-plots"),
    c("inspect-lock-every-joint", "no movable joint", "inspect", "two_link", "--lock", "joint1",
      "--lock", "joint2"),
    c("inspect-lock-joint-named-like-a-link", "rename the joint", "inspect",
      "{tmp}/joint_named_link1.urdf", "--lock", "link1"),
    c("analyze-map-log-from-zero", "LO > 0", "analyze", "two_link", "--controller", "stddob",
      "--map", "T,K", "--range", "T=0:1:log", "--out", "{tmp}/map"),
    c("analyze-n-negative", "--n", "analyze", "two_link", "--controller", "stddob", "--n", "-1"),
    c("analyze-viscous-huge", "viscous", "analyze", "two_link", "--controller", "stddob",
      "--viscous", "1e308"),
    c("analyze-paper-viscous-huge", "viscous", "analyze", "two_link", "--viscous", "1e308"),
    c("analyze-stddob-T-tiny", "1e-300", "analyze", "two_link", "--controller", "stddob",
      "--T", "1e-300"),
    c("viz-out-exists", "--force", "viz", "two_link", "--out", "{tmp}/exists.html"),
    c("viz-nested-metadata", "nested.npz", "viz", "{tmp}/nested.npz", "--out", "{tmp}/n.html"),
    # robust
    c("robust-n-zero", "n: expected an integer >= 1, got 0", "robust", "two_link", "--n", "0"),
    c("robust-vary-text", "--vary Fv: expected numbers LO:HI or VALUE, got 'a:b'", "robust",
      "two_link", "--vary", "Fv=a:b"),
    c("robust-vary-unknown", "vary: unknown parameter 'paylod'", "robust", "two_link",
      "--vary", "paylod=0:1"),
    c("robust-T-nan", "T: expected a finite number > 0, got nan", "robust", "two_link",
      "--T", "nan", "--n", "2"),
    c("robust-tau-limit", "--tau-limit: expected 'none' or 'urdf', got 'x'", "robust",
      "two_link", "--tau-limit", "x"),
    c("robust-payload-link", "payload_link: unknown frame 'nope'", "robust", "two_link",
      "--payload-link", "nope"),
]


def _files(tmp: Path) -> None:
    rng = np.random.default_rng(0)
    arrays: dict[str, Any] = {"t": np.arange(5) * 1e-3,
              **{f: rng.standard_normal((5, 2)) for f in ARRAY_FIELDS[1:]}}
    good = Result(**arrays, metadata={"robot": "two_link"}).save(tmp / "good.npz")
    Result(**arrays, metadata={"robot": "my_arm"}).save(tmp / "from_path.npz")
    data = good.read_bytes()
    (tmp / "truncated.npz").write_bytes(data[: len(data) // 3])
    (tmp / "corrupt.npz").write_bytes(b"PK\x03\x04" + b"\x00" * 200)
    (tmp / "afile").write_text("a file where a folder is wanted")
    (tmp / "exists.html").write_text("<p>keep me</p>")
    deep = "[" * 200_000 + "]" * 200_000
    np.savez(tmp / "nested.npz", t=arrays["t"], q=arrays["q"],
             __metadata_json__=np.array('{"metadata": ' + deep + ', "success": true, '
                                        '"message": "", "diverged_at": null}'))
    (tmp / "joint_named_link1.urdf").write_text(
        (ROOT / "robots" / "two_link.urdf").read_text().replace('name="joint2"', 'name="link1"'))
    (tmp / "ok.toml").write_text('[base]\nrobot = "two_link"\nduration = 0.01\n')
    (tmp / "bad.toml").write_text("[base\nrobot = ")


def _run(argv: tuple[str, ...], tmp: Path) -> subprocess.CompletedProcess[str]:
    args = [a.replace("{tmp}", str(tmp)) for a in argv]
    try:
        return subprocess.run([sys.executable, "-m", "tddob", *args], capture_output=True,
                              text=True, timeout=120, cwd=tmp)
    except subprocess.TimeoutExpired as e:
        return subprocess.CompletedProcess(args, -999, "", f"TIMEOUT after {e.timeout} s")


@pytest.fixture(scope="module")
def outcomes(tmp_path_factory: pytest.TempPathFactory
             ) -> dict[str, tuple[subprocess.CompletedProcess[str], Path]]:
    tmp = tmp_path_factory.mktemp("cli")
    _files(tmp)
    with ThreadPoolExecutor(max_workers=2) as pool:
        futures = {case.id: pool.submit(_run, case.argv, tmp) for case in CASES}
        return {k: (f.result(), tmp) for k, f in futures.items()}


def _params() -> list[object]:
    return [pytest.param(case, id=case.id, marks=pytest.mark.xfail(reason=case.xfail,
                                                                   strict=False))
            if case.xfail else pytest.param(case, id=case.id) for case in CASES]


@pytest.mark.timeout(900)
@pytest.mark.parametrize("case", _params())
def test_cli_error_is_one_line_exit_2(case: Case, outcomes: dict[str, tuple[
        subprocess.CompletedProcess[str], Path]]) -> None:
    p, tmp = outcomes[case.id]
    err = p.stderr.strip()
    assert "Traceback" not in p.stderr, p.stderr[-2000:]
    assert p.returncode == 2, f"exit {p.returncode}; stderr: {err[-500:]}"
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, f"not one line: {err!r}"
    assert lines[0].startswith("tddob: error: "), lines[0]
    assert case.needle.replace("{tmp}", str(tmp)) in lines[0], lines[0]


def test_every_subcommand_is_covered() -> None:
    """New subcommands get the unknown-flag case automatically; the table has cases with
    bad values for each of these (a new one without any fails here)."""
    with_values = {case.argv[0] for case in CASES if not case.id.endswith("-unknown-flag")}
    missing = sorted(set(subcommands()) - with_values - {"robots", "controllers", "bench"})
    assert not missing, f"subcommands without bad-value cases: {missing}"
