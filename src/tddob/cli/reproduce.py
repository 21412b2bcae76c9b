"""``tddob reproduce``: the paper's Section V, figures 6-11, metrics and a claim-by-claim report."""

from __future__ import annotations

import argparse
from typing import Any


def register(sub: Any) -> None:
    p = sub.add_parser(
        "reproduce", help="reproduce the paper's simulations and judge its claims",
        description="Run the paper's scenario (two_link, friction eq. 22, M̂ eq. 24, Kp = 80, "
        "Kd = 40) for PD, TD DOB (ideal / sensor / TDE-safe) and STD DOB (exact M, k = 1, 2, 3), "
        "the noise claim (C7), Section VI on desktop_two_link (C8), the large-amplitude runs "
        "and a limit-respecting recommendation; write fig6..fig13, fig_noise, "
        "fig_large_amplitude, metrics, claims.json and REPORT.md.")
    p.add_argument("--out", default="out/paper", help="output folder (default out/paper)")
    p.add_argument("--T", type=float, default=1e-3,
                   help="sampling time [s] (the paper never states it; default 0.001)")
    p.add_argument("--other-T", type=float, nargs="*", default=[1e-4, 5e-3], metavar="T",
                   help="other sampling times whose verdicts the report shows "
                   "(default 0.0001 0.005)")
    p.add_argument("--substeps", type=int, default=None,
                   help="plant steps per period at T (default ceil(T / 0.1 ms))")
    p.add_argument("--no-recommend", action="store_true",
                   help="skip the analysis-backed recommendation runs")
    p.add_argument("--json", action="store_true", help="print the claims table as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tddob.cli import emit_json
    from tddob.paper.reproduce import reproduce

    res = reproduce(args.out, T=args.T, other_T=tuple(args.other_T), progress=not args.json,
                    recommend_controller=not args.no_recommend, substeps=args.substeps)
    if args.json:
        emit_json({"T": res.T, "claims": res.table(), "files": res.files,
                   "recommendation": None if not res.recommendation else
                   {k: v for k, v in res.recommendation.items() if k not in ("metrics20", "row")},
                   "wall_time": res.wall_time})
        return 0
    print(f"Paper reproduction at T = {res.T * 1e3:g} ms ({res.wall_time:.0f} s):")
    for row in res.table():
        print(f"  {row['id']}  {row['verdict']:<48} {row['claim']}")
    if res.recommendation and res.recommendation.get("label"):
        print(f"Recommended: {res.recommendation['label']}")
    print(f"Report:  {res.files['REPORT.md']}")
    print(f"Figures: {', '.join(figure_files(res.files))}")
    return 0


def figure_files(files: dict[str, str]) -> list[str]:
    """Every figure the reproduction wrote (each .png, errors.png and long_horizon.png too)."""
    return [p for p in files.values() if str(p).endswith(".png")]
