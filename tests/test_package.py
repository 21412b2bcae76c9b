"""The package surface: exports, laziness of heavy optional imports."""

from __future__ import annotations

import subprocess
import sys

import tddob


def test_every_exported_name_imports() -> None:
    for name in tddob.__all__:
        assert hasattr(tddob, name), name


def test_version_is_a_version() -> None:
    from packaging.version import Version

    assert Version(tddob.__version__) >= Version("0.1")


def test_import_tddob_stays_light() -> None:
    code = ("import sys, tddob; heavy = [m for m in ('meshcat', 'yourdfpy', 'matplotlib', "
            "'pandas', 'dask', 'trimesh', 'scipy', 'control', 'mujoco') "
            "if m in sys.modules]; print(heavy)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout


def test_every_documented_submodule_is_an_attribute_lazily() -> None:
    """tddob.gains, tddob.viz, ... after a bare `import tddob` (they raised AttributeError);
    loaded on first access only: a fresh interpreter has none of the heavy ones loaded
    after `import tddob`, and has them after touching the attribute."""
    code = ("import sys, tddob; before = 'tddob.viz' in sys.modules; "
            "mods = [getattr(tddob, n).__name__ for n in tddob.SUBMODULES]; "
            "print(before, 'tddob.viz' in sys.modules, len(mods))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "True", str(len(tddob.SUBMODULES))], out.stdout
    for name in ("gains", "viz", "analysis", "sweep", "compare", "model", "paper", "judgment",
                 "loop", "plotting"):
        assert name in tddob.SUBMODULES and name in dir(tddob)
    try:
        tddob.no_such_module  # noqa: B018
    except AttributeError as e:
        assert "no_such_module" in str(e)
    else:
        raise AssertionError("an unknown attribute must raise AttributeError")


def test_import_tddob_loads_no_submodule_until_a_name_is_used() -> None:
    """issue 23: import tddob <= 1.3x import pinocchio (benchmarks/import_time.py measures
    it); held here by what it loads: no submodule, not Pinocchio, not numpy, until a name
    is used, and then that name's module."""
    code = ("import sys, tddob; a = sorted(m for m in sys.modules if m.startswith('tddob.')); "
            "b = [m for m in ('pinocchio', 'numpy') if m in sys.modules]; tddob.Robot; "
            "print(a, b, 'pinocchio' in sys.modules, 'tddob.loop' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["[]", "[]", "True", "False"], out.stdout
