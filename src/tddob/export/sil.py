"""Software in the loop: the exported C, compiled at run time, as a tddob controller.

:func:`find_compiler` looks for ``$CC``, then ``gcc``, then ``cc`` on the PATH (one line
naming them where none exists). :func:`compile_law` builds ``NAME.c`` into a shared
library (``-std=c99 -O2 -fPIC -ffp-contract=off``: no fused multiply-add, so the C sums
round as the Python ones do) and loads it with ctypes; the returned
:class:`CompiledController` follows :class:`tddob.controllers.base.Controller` (``step`` =
``NAME_command``, ``commit`` = ``NAME_commit`` with the torque the loop applied) and has
no ``law`` attribute, so :func:`tddob.simulate` runs it on the reference loop: the C code
itself closes the loop. :func:`check_strict` compiles with the issue's flags
(:data:`~tddob.export.c_code.STRICT_FLAGS`), :func:`run_golden` builds and runs the
exported golden-vector check.
"""

from __future__ import annotations

import ctypes
import os
import re
import shutil
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from tddob.errors import ConfigError, DependencyMissingError, SimulationError
from tddob.export.c_code import STRICT_FLAGS

__all__ = ["find_compiler", "find_cxx_compiler", "compile_law", "CompiledController",
           "check_strict", "run_golden", "run_core_test", "header_macros", "SHARED_FLAGS"]

#: the shared library's flags (no -ffast-math, no FMA contraction)
SHARED_FLAGS = ("-std=c99", "-O2", "-fPIC", "-shared", "-ffp-contract=off")


def _which(var: str, names: tuple[str, str], what: str, why: str) -> str:
    """``$var``, else the first of ``names`` on the PATH, else one line saying so."""
    env = os.environ.get(var)
    for cand in ([env] if env else []) + list(names):
        path = shutil.which(cand)
        if path:
            return path
    raise DependencyMissingError(f"compiler: no {what} compiler found (looked for ${var}, "
                                 f"{names[0]} and {names[1]} on PATH); {why}")


def find_compiler() -> str:
    """The C compiler: ``$CC``, else ``gcc``, else ``cc`` on the PATH.

    Raises:
        DependencyMissingError: none of them exists.
    """
    return _which("CC", ("gcc", "cc"), "C", "install gcc to compile an exported law")


def _run(cmd: list[str], what: str) -> float:
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    except (OSError, subprocess.TimeoutExpired) as e:
        raise SimulationError(f"compile: {what}: {e}") from e
    if proc.returncode != 0:
        first = next((ln for ln in (proc.stderr or proc.stdout).splitlines()
                      if "error" in ln), (proc.stderr or "").strip()[:300])
        raise SimulationError(f"compile: {what} failed ({Path(cmd[0]).name}, exit "
                              f"{proc.returncode}): {' '.join(first.split())}")
    return time.perf_counter() - t0


def _files(folder: str | Path, name: str) -> tuple[Path, Path]:
    d = Path(folder)
    c, h = d / f"{name}.c", d / f"{name}.h"
    for p in (c, h):
        if not p.is_file():
            raise ConfigError(f"folder: expected the exported {p.name} in {d}, found none "
                              "(tddob export --out DIR --name NAME writes it)")
    return c, h


def header_macros(header: str | Path, name: str) -> dict[str, float]:
    """The ``#define NAME_X value`` numbers of an exported header (NV, NX, T, ...)."""
    text = Path(header).read_text(encoding="utf-8")
    N = name.upper()
    out = {}
    for m in re.finditer(rf"^#define {N}_(\w+) (\S+)", text, re.M):
        try:
            out[m.group(1)] = float(m.group(2))
        except ValueError:
            continue
    return out


def check_strict(folder: str | Path, name: str = "tddob_law", *,
                 compiler: str | None = None) -> float:
    """Compile ``NAME.c`` with ``-std=c99 -Wall -Wextra -Werror -pedantic`` (an object file
    in a scratch folder); the seconds it took.

    Raises:
        DependencyMissingError: no compiler.  SimulationError: a warning or an error.
    """
    c, _ = _files(folder, name)
    cc = compiler or find_compiler()
    with tempfile.TemporaryDirectory(prefix="tddob-cc-") as tmp:
        return _run([cc, *STRICT_FLAGS, "-c", str(c), "-o", str(Path(tmp) / "law.o")],
                    f"{c.name} with {' '.join(STRICT_FLAGS)}")


def run_golden(folder: str | Path, name: str = "tddob_law", *, tol: float = 1e-9,
               compiler: str | None = None) -> dict[str, Any]:
    """Build ``NAME_golden_test.c`` with the law (strict flags) and run it on
    ``NAME_golden.csv``: rows, the largest relative differences, passed, seconds."""
    c, _ = _files(folder, name)
    d = Path(folder)
    test, csv = d / f"{name}_golden_test.c", d / f"{name}_golden.csv"
    for p in (test, csv):
        if not p.is_file():
            raise ConfigError(f"folder: expected the exported {p.name} in {d}, found none")
    cc = compiler or find_compiler()
    with tempfile.TemporaryDirectory(prefix="tddob-cc-") as tmp:
        exe = Path(tmp) / "golden_test"
        secs = _run([cc, *STRICT_FLAGS, "-O2", str(test), str(c), "-o", str(exe), "-lm"],
                    f"{test.name}")
        proc = subprocess.run([str(exe), str(csv), repr(tol)], capture_output=True, text=True,
                              timeout=300)
    m = re.search(r"rows (\d+) max_rel_tau (\S+) max_rel_d_hat (\S+)", proc.stdout)
    if proc.returncode == 2 or m is None:
        raise SimulationError(f"golden: {test.name} could not check {csv.name}: "
                              f"{(proc.stderr or proc.stdout).strip()[:300]}")
    return {"rows": int(m.group(1)), "max_rel_tau": float(m.group(2)),
            "max_rel_d_hat": float(m.group(3)), "tol": tol, "passed": proc.returncode == 0,
            "compile_s": secs}


def find_cxx_compiler() -> str:
    """The C++ compiler for the package's core test: ``$CXX``, else ``c++``, else ``g++``.

    Raises:
        DependencyMissingError: none of them exists.
    """
    return _which("CXX", ("c++", "g++"), "C++", "install g++ to test the ros2_control core")


def run_core_test(folder: str | Path, name: str = "tddob_law", *,
                  compiler: str | None = None, cxx: str | None = None) -> dict[str, Any]:
    """Build the ros2_control package's non-ROS core test (``NAME_controller/test``) against
    its stub interfaces, ``-std=c++17 -Wall -Wextra -Werror -pedantic`` (the law with the
    C99 flags), and run it on the package's golden vectors: rows, compared, the largest
    relative difference, passed, seconds to build."""
    pkg = Path(folder) / f"{name}_controller"
    src = pkg / "test" / "test_core.cpp"
    if not src.is_file():
        raise ConfigError(f"folder: expected the exported package's {src.name} in "
                          f"{src.parent}, found none")
    cc = compiler or find_compiler()
    cpp = cxx or find_cxx_compiler()
    warn = [f for f in STRICT_FLAGS if f != "-std=c99"]
    with tempfile.TemporaryDirectory(prefix="tddob-cxx-") as tmp:
        obj, exe = Path(tmp) / "law.o", Path(tmp) / "test_core"
        secs = _run([cc, *STRICT_FLAGS, "-ffp-contract=off", "-c",
                     str(pkg / "law" / f"{name}.c"), "-o", str(obj)], f"law/{name}.c")
        secs += _run([cpp, "-std=c++17", *warn, "-I", str(pkg / "include"), "-I",
                      str(pkg / "law"), "-I", str(pkg / "test"), str(src), str(obj), "-o",
                      str(exe)], "test/test_core.cpp with -std=c++17 " + " ".join(warn))
        proc = subprocess.run([str(exe), str(pkg / "test" / f"{name}_golden.csv")],
                              capture_output=True, text=True, timeout=300)
    m = re.search(r"rows (\d+) compared (\d+) max_rel_tau (\S+)", proc.stdout)
    if m is None:
        out = (proc.stdout + proc.stderr).strip()[:300]
        raise SimulationError(f"core: test_core failed: {out}")
    return {"rows": int(m.group(1)), "compared": int(m.group(2)),
            "max_rel_tau": float(m.group(3)), "passed": proc.returncode == 0,
            "compile_s": secs, "output": proc.stdout.strip()}


_P = ctypes.POINTER(ctypes.c_double)


class CompiledController:
    """An exported law, compiled, as a controller (see the module docstring).

    Attributes:
        nv, acceleration (None or "sensor"), T (from the header), spec (the Python spec
        when given, else None: then the loop's T is not checked against it),
        compile_s (seconds to build the library).
    """

    name = "c_law"

    def __init__(self, lib: Any, name: str, macros: dict[str, float], *, spec: Any = None,
                 compile_s: float = 0.0, path: str = "") -> None:
        self._lib, self._fn = lib, name
        self.nv = int(macros["NV"])
        self.T = float(macros["T"])
        self.acceleration = "sensor" if macros.get("USES_ACCELERATION") else None
        self.has_estimate = bool(macros.get("HAS_ESTIMATE"))
        self.spec = spec
        self.compile_s = compile_s
        self.path = path
        self.name = f"c:{name}"
        for fn in ("init", "command", "commit", "estimate", "state_size"):
            getattr(lib, f"{name}_{fn}")  # AttributeError early if the library is not the law
        lib[f"{name}_state_size"].restype = ctypes.c_ulong
        lib[f"{name}_state_size"].argtypes = []
        vp = ctypes.c_void_p
        lib[f"{name}_init"].argtypes = [vp, _P, _P]
        lib[f"{name}_command"].argtypes = [vp] + [_P] * 7
        lib[f"{name}_commit"].argtypes = [vp, _P]
        lib[f"{name}_estimate"].argtypes = [vp, _P]
        for fn in ("init", "command", "commit", "estimate"):
            lib[f"{name}_{fn}"].restype = None
        self._init = lib[f"{name}_init"]
        self._command = lib[f"{name}_command"]
        self._commit = lib[f"{name}_commit"]
        self._estimate = lib[f"{name}_estimate"]
        self._state = ctypes.create_string_buffer(int(lib[f"{name}_state_size"]()))
        n = self.nv
        self._buf = np.zeros((10, n))  # q_d v_d a_d q v a tau tau_app d_hat q0/v0 scratch
        self._ptr = [self._buf[i].ctypes.data_as(_P) for i in range(10)]
        self._tau, self._dhat = self._buf[6], self._buf[8]
        self._ready = 0

    @property
    def ideal_gain(self) -> None:
        return None

    @property
    def disturbance_estimate(self) -> np.ndarray | None:
        if not self.has_estimate or not self._ready:
            return None
        self._estimate(self._state, self._ptr[8])
        return self._dhat

    def reset(self, q0: np.ndarray, v0: np.ndarray) -> None:
        q = np.ascontiguousarray(q0, dtype=np.float64).reshape(self.nv)
        v = np.ascontiguousarray(v0, dtype=np.float64).reshape(self.nv)
        self._init(self._state, q.ctypes.data_as(_P), v.ctypes.data_as(_P))
        self._ready = 1

    def step(self, measurement: Any, reference: Any) -> np.ndarray:
        if not self._ready:
            raise SimulationError(f"{self.name}: call reset(q0, v0) before step()")
        b, m, r = self._buf, measurement, reference
        b[0], b[1], b[2], b[3], b[4] = r.q, r.v, r.a, m.q, m.v
        if self.acceleration == "sensor":
            if m.a is None:
                raise SimulationError(f"{self.name}: the law reads the acceleration; "
                                      "measurement.a is None")
            b[5] = m.a
        p = self._ptr
        self._command(self._state, p[0], p[1], p[2], p[3], p[4], p[5], p[6])
        return self._tau

    def commit(self, tau_applied: np.ndarray) -> None:
        self._buf[7] = tau_applied
        self._commit(self._state, self._ptr[7])


def compile_law(folder: str | Path, name: str = "tddob_law", *, spec: Any = None,
                compiler: str | None = None) -> CompiledController:
    """Compile an exported law (``folder/NAME.c``) and load it as a controller.

    Args:
        folder: where ``tddob export`` wrote NAME.c / NAME.h.
        name: the export's ``--name``.
        spec: the Python spec, to record in a Result's metadata (optional).
        compiler: a compiler path (default :func:`find_compiler`).

    Raises:
        DependencyMissingError: no compiler.  ConfigError: no such export.
        SimulationError: the compiler failed.
    """
    c, h = _files(folder, name)
    cc = compiler or find_compiler()
    macros = header_macros(h, name)
    if "NV" not in macros or "T" not in macros:
        raise ConfigError(f"folder: {h} is not a tddob export named {name!r} "
                          f"(no {name.upper()}_NV / {name.upper()}_T)")
    tmp = tempfile.mkdtemp(prefix="tddob-sil-")
    try:
        so = Path(tmp) / f"lib{name}.so"
        secs = _run([cc, *SHARED_FLAGS, str(c), "-o", str(so), "-lm"], f"{c.name} (shared)")
        lib = ctypes.CDLL(str(so))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)  # the loaded library stays mapped
    return CompiledController(lib, name, macros, spec=spec, compile_s=secs, path=str(c))
