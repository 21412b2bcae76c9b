#!/usr/bin/env python3
"""Set-up and entry point for a fresh clone: needs only python3 (3.10+).

    python3 run.py reproduce [ARGS...]   the main job: the paper reproduction
    python3 run.py test [PYTEST ARGS...] ruff, mypy and the whole test suite
    python3 run.py tddob ARGS...         any tddob command inside the project's venv

Each creates the virtual environment ``.venv`` beside this file on first use (or when
pyproject.toml or the compiled loop's sources changed since) and installs tddob into it,
editable, with the extras the command needs; the install builds the compiled loop
(src/tddob/_kernel) where a C++ compiler is found. Nothing outside the clone is touched.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import time
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent
VENV = ROOT / ".venv"
BIN = VENV / ("Scripts" if os.name == "nt" else "bin")
PY = BIN / ("python.exe" if os.name == "nt" else "python")


def _stamp(extras: str) -> str:
    """What the install depends on: pyproject.toml, the extras and the compiled loop's
    sources (a changed kernel.cpp is rebuilt on the next command)."""
    h = hashlib.sha256((ROOT / "pyproject.toml").read_bytes())
    h.update(extras.encode())
    kernel = ROOT / "src" / "tddob" / "_kernel"
    for path in sorted(kernel.glob("*.cpp")) + sorted(kernel.glob("CMakeLists.txt")):
        h.update(path.name.encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def ensure_venv(extras: str) -> None:
    """Create .venv if needed and install tddob[extras] when pyproject.toml changed."""
    if sys.version_info < (3, 10):  # noqa: UP036 (run.py may meet an older python3)
        sys.exit(f"tddob needs Python >= 3.10, this is {sys.version.split()[0]}")
    fresh = not PY.exists()
    if fresh:
        print(f"[run.py] creating {VENV.name}/ ...", flush=True)
        venv.EnvBuilder(with_pip=True, clear=True).create(VENV)
    stamp_file = VENV / ".tddob-install-stamp"
    want = _stamp(extras)
    if stamp_file.exists() and stamp_file.read_text().strip() == want:
        return
    print(f"[run.py] installing tddob[{extras}] into {VENV.name}/ ...", flush=True)
    pip = [str(PY), "-m", "pip", "--disable-pip-version-check"]
    start = time.time()
    subprocess.run([*pip, "install", "-q", "--upgrade", "pip"], check=True)
    subprocess.run([*pip, "install", "-q", "-e", f".[{extras}]"], check=True, cwd=ROOT)
    stamp_file.write_text(want + "\n")
    # how long it took (what `tddob bench` prints as the install time of this venv)
    (VENV / ".tddob-install.json").write_text(json.dumps({
        "seconds": round(time.time() - start, 1), "extras": extras,
        "finished_utc": time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime()),
        "venv_created": fresh}) + "\n")
    # said once, at install: which closed loop runs (the compiled kernel or the Python loops)
    subprocess.run([str(PY), "-c", "from tddob._kernel import status; print('[run.py] ' + "
                    "status())"], cwd=ROOT)


def _run(cmd: list[str]) -> int:
    print("[run.py] $ " + " ".join(cmd), flush=True)
    return subprocess.run(cmd, cwd=ROOT).returncode


def main(argv: list[str]) -> int:
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__)
        return 0 if argv else 2
    cmd, rest = argv[0], argv[1:]
    if cmd == "reproduce":
        ensure_venv("dev")
        return _run([str(BIN / "tddob"), "reproduce", *rest])
    if cmd == "test":
        ensure_venv("dev")
        lint = [p for p in ("src", "tests", "benchmarks", "run.py") if (ROOT / p).exists()]
        for step in ([str(BIN / "ruff"), "check", *lint],
                     [str(BIN / "mypy")]):
            rc = _run(step)
            if rc:
                return rc
        return _run([str(PY), "-m", "pytest", *rest])
    if cmd == "tddob":
        ensure_venv("dev")
        return _run([str(BIN / "tddob"), *rest])
    print(f"run.py: unknown command {cmd!r}; expected reproduce, test or tddob", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
