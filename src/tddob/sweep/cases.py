"""Sweep cases: the parameters of one closed loop, normalised, hashed, expanded from a grid.

A *case* is a plain dict of JSON values: a :class:`tddob.scenario.Scenario`'s dict (see
docs/sweeps.md for every key; the defaults are the Scenario's). It is normalised
(:func:`tddob.scenario.normalise`) before anything else happens: defaults are filled
in (the controller's own defaults from ``tddob.controllers.CONTROLLERS`` too),
shortcuts are expanded (``friction = "paper"``, ``payload = 0.5``, ``K`` / ``D`` into
the controller's ``params``), numbers become floats (integers where an integer is
meant: seed, substeps, counts_per_rev, log_every), ``-0.0`` becomes ``0.0`` and dict
keys are sorted. The case id is the first 16 hex digits of the SHA-256 of that
canonical JSON, so it does not depend on key order, on ``1`` vs ``1.0``, or on
whether a default was written out.

Values are *not* validated here: each case meets the Scenario's schema
(:data:`tddob.scenario.SCHEMA`) when its task builds it, so a negative T is a case that
fails, recorded as a row with its reason, never a sweep that stops. Only the structure
is (unknown keys, a grid axis that is not a list, a key both in ``[grid]`` and in a
case), since a typo there would silently sweep the wrong thing, and the number of cases,
counted before anything is expanded (at most :data:`MAX_CASES`).
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tddob import _input as inp
from tddob.errors import ConfigError
from tddob.scenario import (
    _PARAM_SHORTCUTS,
    DEFAULTS,
    REFERENCE_KINDS,
    _unknown,
    canonical_json,
    normalise,
)

__all__ = ["CASE_KEYS", "REFERENCE_KINDS", "normalise_case", "case_id", "canonical_json",
           "expand", "Sweep", "load_sweep", "flatten_case", "ALIASES", "MAX_CASES", "count_cases"]

#: the most cases one sweep may have; counted before anything is expanded (a grid of
#: 1e9 points is refused at once, with its count, instead of filling the memory)
MAX_CASES = 100_000

#: a case's keys and defaults: a sweep case is a :class:`~tddob.scenario.Scenario`'s dict
CASE_KEYS = DEFAULTS
#: user-facing names of nested columns (``K`` is ``params.K`` in the store)
ALIASES: dict[str, str] = {"K": "params.K", "D": "params.D"}
normalise_case = normalise


def case_id(case: Mapping[str, Any]) -> str:
    """16 hex digits of SHA-256 of the normalised case's canonical JSON."""
    return hashlib.sha256(canonical_json(normalise_case(case)).encode()).hexdigest()[:16]


def flatten_case(case: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Dotted columns of a normalised case (``params.K``, ``friction.Fc``); lists as JSON."""
    out: dict[str, Any] = {}
    for k, v in case.items():
        name = f"{prefix}{k}"
        if isinstance(v, Mapping):
            if not v:
                continue
            out.update(flatten_case(v, name + "."))
        elif isinstance(v, list):
            out[name] = json.dumps(v, separators=(",", ":"))
        else:
            out[name] = v
    return out


# --------------------------------------------------------------------------- grids
def count_cases(grid: Mapping[str, Sequence[Any]], explicit: Sequence[Any]) -> int:
    """How many raw cases ``expand`` would make (computed, never expanded)."""
    n = max(len(explicit), 1)
    for values in grid.values():
        n *= len(values) if isinstance(values, (list, tuple)) else 1
    return n


def _set_path(d: dict[str, Any], path: str, value: Any) -> None:
    """d["a"]["b"] = value for path "a.b" (creating tables; a string value is replaced)."""
    keys = path.split(".")
    for k in keys[:-1]:
        if not isinstance(d.get(k), dict):
            d[k] = {}
        d = d[k]
    d[keys[-1]] = value


def _has_path(d: Mapping[str, Any], path: str) -> bool:
    keys = path.split(".")
    for k in keys[:-1]:
        if not isinstance(d.get(k), Mapping):
            return False
        d = d[k]
    return keys[-1] in d


def expand(base: Mapping[str, Any] | None = None, grid: Mapping[str, Sequence[Any]] | None = None,
           cases: Sequence[Mapping[str, Any]] | None = None) -> list[dict[str, Any]]:
    """The raw cases: every explicit case (or one empty one) over ``base``, crossed with
    every point of ``grid`` (a cartesian product, the first axis slowest).

    Grid keys may be dotted (``"friction.Fc"``, ``"params.g"``) to set one field of a
    table. A key may not be both a grid axis and set by an explicit case.
    """
    base = dict(base or {})
    grid = dict(grid or {})
    explicit = list(cases) if cases else [{}]
    for axis, values in grid.items():
        if not isinstance(values, (list, tuple)) or not values:
            raise ConfigError(f"grid.{axis}: expected a non-empty list of values, got "
                              f"{inp.short(values)}")
        root = axis.split(".")[0]
        if root not in CASE_KEYS and root not in _PARAM_SHORTCUTS:
            _unknown("grid.", [root], [*CASE_KEYS, *_PARAM_SHORTCUTS])
    n = count_cases(grid, explicit)
    if n > MAX_CASES:
        sizes = " x ".join(str(len(v)) for v in grid.values())
        raise ConfigError(f"grid: {n} cases ({len(explicit)} case(s) x {sizes or '1'}), over "
                          f"the {MAX_CASES}-case limit of one sweep; split it into sweeps "
                          "(one store takes many)")
    for i, c in enumerate(explicit):
        if not isinstance(c, Mapping):
            raise ConfigError(f"cases[{i}]: expected a table, got {c!r}")
        for axis in grid:
            if _has_path(c, axis):
                raise ConfigError(f"cases[{i}].{axis}: also a [grid] axis; set it in one place")
    out = []
    axes = list(grid)
    for c in explicit:
        merged = copy.deepcopy(base)
        for k, v in c.items():
            merged[k] = copy.deepcopy(v)
        for point in itertools.product(*(grid[a] for a in axes)):
            case = copy.deepcopy(merged)
            for a, v in zip(axes, point, strict=True):
                _set_path(case, a, copy.deepcopy(v))
            out.append(case)
    return out


# --------------------------------------------------------------------------- sweep
_SWEEP_KEYS = {"name": "sweep", "description": "", "batch_size": 8, "analysis": True,
               "batched": True}


@dataclass(frozen=True)
class Sweep:
    """A list of normalised cases with their ids (duplicates removed, order kept).

    Attributes:
        name: a label stored with every row.
        cases: the normalised cases (dicts of JSON values).
        ids: their case ids (same order).
        axes: the grid axes (canonical column names such as ``T``, ``params.K``).
        batch_size: cases per task, and rows per part file of the store (>= 1).
        analysis: predict each case's stability with ``tddob.analysis`` (stored per row).
        batched: step the compatible cases of a batch together with
            ``tddob.loop.batched.simulate_batch`` (equal to one-by-one runs to ~1e-15; False runs
            each case with ``tddob.simulate``, bitwise reproducible whatever the batching).
        description: free text.
        duplicates: how many expanded cases were dropped as duplicates of earlier ones.
    """

    name: str
    cases: tuple[dict[str, Any], ...]
    ids: tuple[str, ...] = field(init=False)
    axes: tuple[str, ...] = ()
    batch_size: int = 8
    analysis: bool = True
    batched: bool = True
    description: str = ""
    duplicates: int = field(init=False, default=0)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ConfigError(f"name: expected a non-empty string, got {self.name!r}")
        if isinstance(self.batch_size, bool) or not isinstance(self.batch_size, int) \
                or self.batch_size < 1:
            raise ConfigError(f"batch_size: expected an integer >= 1, got {self.batch_size!r}")
        for flag in ("analysis", "batched"):
            if not isinstance(getattr(self, flag), bool):
                raise ConfigError(f"{flag}: expected true or false, got {getattr(self, flag)!r}")
        seen: dict[str, dict[str, Any]] = {}
        for c in self.cases:
            norm = normalise_case(c)
            cid = hashlib.sha256(canonical_json(norm).encode()).hexdigest()[:16]
            seen.setdefault(cid, norm)
        object.__setattr__(self, "duplicates", len(self.cases) - len(seen))
        object.__setattr__(self, "cases", tuple(seen.values()))
        object.__setattr__(self, "ids", tuple(seen))
        object.__setattr__(self, "axes", tuple(ALIASES.get(a, a) for a in self.axes))
        if not self.cases:
            raise ConfigError("cases: the sweep has no case")

    def __len__(self) -> int:
        return len(self.cases)

    @classmethod
    def from_dict(cls, config: Mapping[str, Any]) -> Sweep:
        """From the TOML structure: ``[sweep]``, ``[base]``, ``[grid]``, ``[[cases]]``."""
        if not isinstance(config, Mapping):
            raise ConfigError(f"config: expected a table, got {type(config).__name__}")
        _unknown("", config, ["sweep", "base", "grid", "cases"])
        head = config.get("sweep", {})
        if not isinstance(head, Mapping):
            raise ConfigError(f"sweep: expected a table, got {head!r}")
        _unknown("sweep.", head, _SWEEP_KEYS)
        opts = {**_SWEEP_KEYS, **head}
        for key in ("base", "grid"):
            if key in config and not isinstance(config[key], Mapping):
                raise ConfigError(f"{key}: expected a table, got {config[key]!r}")
        cases = config.get("cases")
        if cases is not None and not isinstance(cases, (list, tuple)):
            raise ConfigError(f"cases: expected an array of tables ([[cases]]), got {cases!r}")
        grid = dict(config.get("grid", {}))
        raw = expand(config.get("base"), grid, cases)
        return cls(name=opts["name"], cases=tuple(raw), axes=tuple(grid),
                   batch_size=opts["batch_size"], analysis=opts["analysis"],
                   batched=opts["batched"], description=opts["description"])

    def table(self) -> list[dict[str, Any]]:
        """One row per case: its id, its controller in the one spelling (``label``, e.g.
        ``stddob:K=2``) and the columns that vary between cases (``tddob sweep --dry-run``)."""
        from tddob.controllers import CONTROLLERS
        from tddob.scenario import controller_label

        flat = [flatten_case(c) for c in self.cases]
        cols = sorted({k for f in flat for k in f if len({str(g.get(k)) for g in flat}) > 1})
        seen: dict[str, dict[str, set[str]]] = {}  # controller -> param -> values
        for c in self.cases:
            for k, v in c["params"].items():
                seen.setdefault(c["controller"], {}).setdefault(k, set()).add(canonical_json(v))

        def label(c: Mapping[str, Any]) -> str:  # non-defaults, and what the sweep varies
            info = CONTROLLERS.get(c["controller"])
            defaults = dict(info.params) if info is not None else {}
            keep = {k: v for k, v in c["params"].items()
                    if len(seen[c["controller"]][k]) > 1 or k not in defaults
                    or defaults[k] != v}
            return controller_label(c["controller"], keep)

        return [{"case_id": cid, "label": label(c), **{k: f.get(k) for k in cols}}
                for cid, c, f in zip(self.ids, self.cases, flat, strict=True)]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (not the cases)."""
        return {"name": self.name, "description": self.description, "n_cases": len(self),
                "axes": list(self.axes), "batch_size": self.batch_size,
                "analysis": self.analysis, "batched": self.batched,
                "duplicates": self.duplicates}


def load_sweep(path: str | Path) -> Sweep:
    """Read a sweep TOML file (see docs/sweeps.md); its name defaults to the file stem."""
    if not isinstance(path, (str, Path)):
        raise ConfigError(f"path: expected a sweep file path, got {type(path).__name__}")
    p = Path(path)
    label = inp.label_of(p)
    config = inp.toml_loads(inp.read_text(p, what="sweep"), label)
    config.setdefault("sweep", {})
    if isinstance(config["sweep"], dict):
        config["sweep"].setdefault("name", p.stem)
    from tddob.scenario import _named

    return _named(label, Sweep.from_dict, config)  # type: ignore[no-any-return]
