"""The package's layout holds its layers: no import cycle, the toolkit never imports the paper.

The imports are read from the source (``ast``), lazy ones inside functions included (a lazy
import is still a dependency), ``if TYPE_CHECKING:`` blocks excluded. A module importing its
own package (``tddob.paper.report`` -> ``tddob.paper``) is no edge.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
PKG = SRC / "tddob"


def _module(path: Path) -> str:
    rel = path.relative_to(SRC).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _imports() -> dict[str, set[str]]:
    mods = {_module(p): p for p in PKG.rglob("*.py")}
    edges: dict[str, set[str]] = {m: set() for m in mods}
    for m, p in mods.items():
        tree = ast.parse(p.read_text(encoding="utf-8"))
        pkg = m if p.name == "__init__.py" else m.rsplit(".", 1)[0]
        skip = {id(x) for n in ast.walk(tree)
                if isinstance(n, ast.If) and "TYPE_CHECKING" in ast.unparse(n.test)
                for b in n.body for x in ast.walk(b)}
        for n in ast.walk(tree):
            if id(n) in skip:
                continue
            targets: list[str] = []
            if isinstance(n, ast.Import):
                targets = [a.name for a in n.names]
            elif isinstance(n, ast.ImportFrom):
                base = n.module or ""
                if n.level:
                    up = pkg.split(".")[: len(pkg.split(".")) - n.level + 1]
                    base = ".".join(up + ([base] if base else []))
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in mods else base
                           for a in n.names]
            for t in targets:
                while t and t not in mods:
                    t = t.rpartition(".")[0]
                if t and t != m and not (t.startswith(m + ".") or m.startswith(t + ".")):
                    edges[m].add(t)
    return edges


EDGES = _imports()


def _reach(start: str) -> set[str]:
    seen, todo = set(), [start]
    while todo:
        for n in EDGES[todo.pop()]:
            if n not in seen:
                seen.add(n)
                todo.append(n)
    return seen


def test_the_walk_sees_the_package() -> None:
    # a walk that read nothing would pass every check below
    assert len(EDGES) > 60
    assert "tddob.model.robot" in EDGES["tddob.model.load"]
    assert "tddob.paper.runs" in _reach("tddob.paper.reproduce")


def test_no_import_cycle() -> None:
    cycles = sorted({tuple(sorted((a, b))) for a in EDGES for b in _reach(a) if a in _reach(b)})
    assert not cycles, f"modules that reach each other through imports: {cycles[:10]}"


TOOLKIT = [m for m in EDGES if not m.startswith(("tddob.paper", "tddob.cli"))
           and m not in ("tddob", "tddob.__main__")]


@pytest.mark.parametrize("module", sorted(TOOLKIT))
def test_the_toolkit_never_imports_the_paper(module: str) -> None:
    bad = sorted(m for m in _reach(module) if m.startswith("tddob.paper"))
    assert not bad, f"{module} reaches the paper's reproduction: {bad}"


BASE = ("tddob.errors", "tddob.io", "tddob._validate", "tddob._input")


def test_base_modules_import_nothing_above_them() -> None:
    for base in BASE:
        above = sorted(m for m in _reach(base) if m not in BASE)
        assert not above, f"{base} imports {above}"


def test_the_model_layer_knows_no_controller_loop_or_run() -> None:
    for m in (m for m in EDGES if m.startswith("tddob.model")):
        bad = sorted(x for x in _reach(m) if x.startswith((
            "tddob.controllers", "tddob.loop", "tddob.scenario", "tddob.result",
            "tddob.judgment", "tddob.analysis", "tddob.sweep")))
        assert not bad, f"{m} reaches {bad}"


def test_the_top_level_reads_in_one_glance() -> None:
    files = sorted(p.name for p in PKG.glob("*.py"))
    folders = sorted(p.name for p in PKG.iterdir() if p.is_dir() and (p / "__init__.py").exists())
    assert len(files) <= 16, files
    for layer in ("model", "controllers", "loop", "judgment", "analysis", "paper", "cli"):
        assert layer in folders


def test_docs_architecture_lists_every_module_and_no_other() -> None:
    import re

    text = (SRC.parent / "docs" / "architecture.md").read_text(encoding="utf-8")
    listed = set(re.findall(r"`(tddob/[\w/]+\.py)`", text))
    tree = {str(p.relative_to(SRC)) for p in PKG.rglob("*.py")}
    assert tree - listed == set(), f"modules docs/architecture.md does not name: {tree - listed}"
    assert listed - tree == set(), f"docs/architecture.md names missing files: {listed - tree}"
