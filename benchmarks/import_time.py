"""``import tddob`` against ``import pinocchio``: ``python benchmarks/import_time.py [--runs N]``.

Issue 23's target: ``import tddob`` takes at most 1.3x ``import pinocchio``, both timed in
this one run. Each sample is a fresh interpreter that times its own import statement
(``time.perf_counter`` around it: interpreter start-up is left out); the two imports
alternate, so a change in the machine's load hits both, and the medians are compared.

Two settings, both printed:

* ``cached``: byte code cached (what an installed package has); the cache goes to a
  temporary ``PYTHONPYCACHEPREFIX``, so nothing is written into the source tree;
* ``source``: ``PYTHONDONTWRITEBYTECODE=1``, so tddob's modules are compiled from source
  at every import (a source checkout whose environment forbids byte-code files, as this
  project's does), while pinocchio's installed ``__pycache__`` is read.

``import tddob`` loads no submodule (each public name loads on first access), so the
script also times the first use of every public name (``first_use``: Pinocchio, numpy and
the toolkit's modules; information, no target) and lists the modules that first use loads
beyond ``import pinocchio``'s (``--modules``), the place to look for what to defer.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"
TARGET = 1.3
_TIME = ("import time; t = time.perf_counter(); {stmt}; "
         "print(time.perf_counter() - t)")
#: what is timed: the two imports, and (for information: no target) the whole toolkit's
#: first use, every public name of ``tddob`` touched after ``import tddob``
STATEMENTS = {"pinocchio": "import pinocchio", "tddob": "import tddob",
              "first_use": "import tddob; [getattr(tddob, n) for n in tddob.__all__]"}
_EXTRA = ("import sys; import pinocchio; a = set(sys.modules); import tddob; "
          "[getattr(tddob, n) for n in tddob.__all__]; "
          "import json; print(json.dumps(sorted(set(sys.modules) - a)))")


def _env(prefix: str, source: bool) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(SRC), *filter(None, [env.get("PYTHONPATH")])])
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    env.pop("PYTHONPYCACHEPREFIX", None)
    if source:  # site-packages' own __pycache__ is read; src/ has none to read
        env["PYTHONDONTWRITEBYTECODE"] = "1"
    else:
        env["PYTHONPYCACHEPREFIX"] = prefix
    return env


def _one(key: str, env: dict[str, str]) -> float:
    out = subprocess.run([sys.executable, "-c", _TIME.format(stmt=STATEMENTS[key])], env=env,
                         check=True, capture_output=True, text=True)
    return float(out.stdout.strip().splitlines()[-1])


def measure(runs: int, *, source: bool) -> dict[str, float]:
    """Median times [s] of each statement over ``runs`` alternating samples, and the
    ratios to ``import pinocchio``."""
    with tempfile.TemporaryDirectory(prefix="tddob-pycache-") as prefix:
        env = _env(prefix, source)
        for key in STATEMENTS:  # warm the OS cache (and the byte code)
            _one(key, env)
        samples: dict[str, list[float]] = {k: [] for k in STATEMENTS}
        for _ in range(runs):
            for key in STATEMENTS:
                samples[key].append(_one(key, env))
    med = {k: statistics.median(v) for k, v in samples.items()}
    return {"pinocchio_s": med["pinocchio"], "tddob_s": med["tddob"],
            "first_use_s": med["first_use"], "ratio": med["tddob"] / med["pinocchio"],
            "first_use_ratio": med["first_use"] / med["pinocchio"], "runs": runs}


def extra_modules() -> list[str]:
    with tempfile.TemporaryDirectory(prefix="tddob-pycache-") as prefix:
        out = subprocess.run([sys.executable, "-c", _EXTRA], env=_env(prefix, False),
                             check=True, capture_output=True, text=True)
    return list(json.loads(out.stdout))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=15, help="samples of each import (median)")
    p.add_argument("--modules", action="store_true",
                   help="also list the modules import tddob adds to import pinocchio's")
    p.add_argument("--json", action="store_true")
    a = p.parse_args(argv)
    rows = {"cached": measure(a.runs, source=False), "source": measure(a.runs, source=True)}
    out: dict[str, object] = {"target_ratio": TARGET, **rows}
    if a.modules:
        out["extra_modules"] = extra_modules()
    if a.json:
        print(json.dumps(out, indent=2))
    else:
        for name, r in rows.items():
            verdict = "met" if r["ratio"] <= TARGET else "NOT met"
            print(f"{name:>6}: import pinocchio {r['pinocchio_s']:.3f} s, import tddob "
                  f"{r['tddob_s']:.3f} s, ratio {r['ratio']:.2f} (target <= {TARGET}: "
                  f"{verdict}); every public name loaded {r['first_use_s']:.3f} s, "
                  f"{r['first_use_ratio']:.2f}x (medians of {r['runs']})")
        if a.modules:
            mods = out["extra_modules"]
            assert isinstance(mods, list)
            print(f"modules beyond pinocchio's ({len(mods)}): {', '.join(mods)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
