"""The compiled closed loop (``_ext``, built from kernel.cpp at install) and its loader.

:func:`load` returns the extension module, or None with the reason: not built (no compiler
at install), or built against another libpinocchio / Boost than the one installed now (a
module built against one libpinocchio and loaded with another aborts the process, so the
versions are compared *before* it is loaded).
"""

from __future__ import annotations

import importlib
import importlib.metadata
from typing import Any

__all__ = ["load", "status"]

_CACHE: list[tuple[Any, str]] = []


def _try_load() -> tuple[Any, str]:
    try:
        info = importlib.import_module("tddob._kernel._build_info")
    except ImportError:
        return None, "the compiled kernel is not built (no C++ compiler at install?)"
    try:
        now = (importlib.metadata.version("libpinocchio"),
               importlib.metadata.version("cmeel-boost"))
    except importlib.metadata.PackageNotFoundError as e:
        return None, f"the compiled kernel cannot check its libraries: {e} is not installed"
    built = (info.LIBPINOCCHIO, info.CMEEL_BOOST)
    if now != built:
        return None, (f"the compiled kernel was built against libpinocchio {built[0]} / "
                      f"cmeel-boost {built[1]}, installed are {now[0]} / {now[1]}: "
                      "reinstall tddob to rebuild it")
    import pinocchio  # noqa: F401  (loads libpinocchio before the module needs it)

    try:
        ext = importlib.import_module("tddob._kernel._ext")
    except ImportError as e:
        return None, f"the compiled kernel does not load: {e}"
    return ext, ""


def load() -> tuple[Any, str]:
    """(the extension module, "") or (None, why not); computed once."""
    if not _CACHE:
        _CACHE.append(_try_load())
    return _CACHE[0]


def status() -> str:
    """One line: whether the compiled kernel runs, or why the Python loops run instead."""
    ext, why = load()
    if ext is not None:
        return "compiled kernel: built; loop='auto' runs it"
    return f"compiled kernel: not used, the Python loops run: {why}"
