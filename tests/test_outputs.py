"""Crash-safe outputs: every file tddob writes goes through ``tddob.io`` (temp name + rename).

* an interrupted write (KeyboardInterrupt raised by the writer half-way) leaves the old,
  complete file and no temporary; a SIGKILLed writer leaves an old or a new complete
  Result, never a partial one;
* the file mode is the one ``open(path, "w")`` gives: 0666 minus the umask (mkstemp's 0600
  is not kept);
* a static audit of ``src/tddob``: no ``open(..., "w")``, ``savefig(path)``,
  ``np.savez(path)``, ``Path.write_text`` or pandas/pyarrow writer outside an
  ``atomic_path`` block (one test per source file, so a finding names its module).
"""

from __future__ import annotations

import ast
import contextlib
import io
import os
import signal
import stat
import subprocess
import sys
import textwrap
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import tddob
import tddob.io as tio
from tddob import metrics
from tddob.result import ARRAY_FIELDS, Result

SRC = Path(tddob.__file__).resolve().parent


def make_result(n: int = 200, nv: int = 2, tag: int = 0) -> Result:
    """A Result built directly (no simulation), distinguishable by ``tag``."""
    rng = np.random.default_rng(tag)
    arrays: dict[str, Any] = {"t": np.arange(n) * 1e-3}
    for name in ARRAY_FIELDS[1:]:
        arrays[name] = rng.standard_normal((n, nv))
    return Result(**arrays, metadata={"robot": "two_link", "tag": tag,
                                      "joint_names": ["joint1", "joint2"]})


def leftovers(folder: Path, keep: set[str]) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name not in keep)


@contextlib.contextmanager
def umask(mask: int) -> Iterator[None]:
    old = os.umask(mask)
    try:
        yield
    finally:
        os.umask(old)


class _HalfWriter:
    """A binary file whose write() writes half of what it is given, then is interrupted."""

    def __init__(self, f: Any) -> None:
        self.f = f

    def write(self, data: bytes) -> int:
        self.f.write(data[: len(data) // 2])
        self.f.flush()
        raise KeyboardInterrupt

    def __getattr__(self, name: str) -> Any:
        return getattr(self.f, name)

    def __enter__(self) -> _HalfWriter:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.f.close()


@pytest.fixture()
def interrupted_open(monkeypatch: pytest.MonkeyPatch) -> list[Path]:
    """Make tddob.io's open() hand out writers that die half-way; records the paths."""
    import builtins

    seen: list[Path] = []
    real_open = builtins.open

    def fake_open(path: Any, mode: str = "r", *a: Any, **k: Any) -> Any:
        f = real_open(path, mode, *a, **k)
        if "w" in mode:
            seen.append(Path(path))
            return _HalfWriter(f)
        return f

    monkeypatch.setattr(tio, "open", fake_open, raising=False)
    return seen


# ------------------------------------------------------------ interrupted writers
@pytest.mark.parametrize("writer", ["write_bytes", "write_text", "write_json", "result_save",
                                    "metrics_csv", "metrics_md"])
def test_interrupted_write_keeps_the_old_file(writer: str, tmp_path: Path,
                                              interrupted_open: list[Path]) -> None:
    target = tmp_path / ("out.npz" if writer == "result_save" else "out.txt")
    old = b"the old, complete file\n"
    target.write_bytes(old)
    rows = metrics.joint_metrics(make_result())
    calls = {
        "write_bytes": lambda: tio.write_bytes(target, b"x" * 100_000),
        "write_text": lambda: tio.write_text(target, "new text " * 1000),
        "write_json": lambda: tio.write_json(target, {"a": list(range(1000))}),
        "result_save": lambda: make_result().save(target),
        "metrics_csv": lambda: metrics.write_csv(target, rows),
        "metrics_md": lambda: metrics.write_markdown(target, rows),
    }
    with pytest.raises(KeyboardInterrupt):
        calls[writer]()
    assert interrupted_open, "the writer did not go through tddob.io"
    assert all(p.parent == tmp_path and p != target for p in interrupted_open)
    assert target.read_bytes() == old
    assert leftovers(tmp_path, {target.name}) == []


def test_interrupted_write_of_a_new_file_leaves_nothing(tmp_path: Path,
                                                        interrupted_open: list[Path]) -> None:
    with pytest.raises(KeyboardInterrupt):
        make_result().save(tmp_path / "new.npz")
    assert leftovers(tmp_path, set()) == []


def test_result_save_interrupted_between_its_two_files(tmp_path: Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    """save() writes .npz then .json: dying between them leaves each file complete."""
    path = tmp_path / "r.npz"
    make_result(tag=1).save(path)
    old_json = path.with_suffix(".json").read_bytes()

    def boom(*a: Any, **k: Any) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr("tddob.result.write_json", boom)
    with pytest.raises(KeyboardInterrupt):
        make_result(tag=2).save(path)
    assert Result.load(path).metadata["tag"] == 2
    assert path.with_suffix(".json").read_bytes() == old_json
    assert leftovers(tmp_path, {"r.npz", "r.json"}) == []


@pytest.mark.parametrize("what", ["plot", "plot_friction"])
def test_interrupted_figure_keeps_the_old_png(what: str, tmp_path: Path,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    from matplotlib.figure import Figure

    target = tmp_path / "fig.png"
    getattr(make_result(), what)(target)
    old = target.read_bytes()
    real = Figure.savefig

    def half(self: Any, fname: Any, *a: Any, **k: Any) -> None:
        buf = io.BytesIO()
        real(self, buf, *a, **k)
        with open(fname, "wb") as f:
            f.write(buf.getvalue()[: len(buf.getvalue()) // 2])
        raise KeyboardInterrupt

    monkeypatch.setattr(Figure, "savefig", half)
    with pytest.raises(KeyboardInterrupt):
        getattr(make_result(tag=3), what)(target)
    assert target.read_bytes() == old
    assert leftovers(tmp_path, {"fig.png"}) == []


def test_interrupted_html_keeps_the_old_page(tmp_path: Path,
                                             interrupted_open: list[Path]) -> None:
    from tddob.viz import Playback

    target = tmp_path / "robot.html"
    target.write_text("<html>old</html>")
    pb = Playback.__new__(Playback)
    pb.static_html = lambda: "<html>" + "x" * 10_000 + "</html>"  # type: ignore[method-assign]
    with pytest.raises(KeyboardInterrupt):
        pb.save_html(target)
    assert target.read_text() == "<html>old</html>"
    assert leftovers(tmp_path, {"robot.html"}) == []


def test_atomic_path_on_error_removes_the_temporary(tmp_path: Path) -> None:
    target = tmp_path / "a.bin"
    with pytest.raises(RuntimeError), tio.atomic_path(target) as tmp:
        tmp.write_bytes(b"partial")
        assert tmp.parent == tmp_path and tmp.name.startswith(".a.bin.")
        raise RuntimeError("writer failed")
    assert not target.exists()
    assert leftovers(tmp_path, set()) == []


# ---------------------------------------------------------------------- SIGKILL
WRITER = textwrap.dedent("""
    import sys
    import numpy as np
    from tddob.result import ARRAY_FIELDS, Result

    path, n = sys.argv[1], int(sys.argv[2])
    rng = np.random.default_rng(0)
    base = {"t": np.arange(n) * 1e-3}
    base.update({f: rng.standard_normal((n, 2)) for f in ARRAY_FIELDS[1:]})
    k = 0
    while True:
        k += 1
        base["v"][0, 0] = k  # each version differs, and says which it is
        Result(**base, metadata={"tag": k}).save(path)
        print(k, flush=True)
""")


def _temporaries(folder: Path) -> list[Path]:
    return [p for p in folder.iterdir() if p.name.startswith((".big.npz.", ".big.json."))]


def test_sigkill_during_saves_leaves_a_complete_result(tmp_path: Path) -> None:
    """SIGKILL a process that saves a ~2.6 MB Result in a loop, while a temporary exists.

    The kill is sent as soon as a temporary appears (the writer is between mkstemp and
    the rename), so it lands mid-write; the target must still load, complete, as one of
    the versions written. A killed writer leaves its temporary behind (nothing can
    remove it; the next writer does not mind), never a partial target.
    """
    path = tmp_path / "big.npz"
    mid_write = 0
    for _attempt in range(6):
        proc = subprocess.Popen([sys.executable, "-c", WRITER, str(path), "20000"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        try:
            assert proc.stdout is not None
            first = proc.stdout.readline()  # one complete save done
            assert first.strip(), proc.stderr.read() if proc.stderr else ""
            deadline = time.monotonic() + 10.0
            while not _temporaries(tmp_path) and time.monotonic() < deadline:
                time.sleep(0.0005)
        finally:
            proc.send_signal(signal.SIGKILL)
            proc.wait(timeout=30)
        left = _temporaries(tmp_path)
        mid_write += bool(left)
        r = Result.load(path)  # raises if partial
        assert r.v[0, 0] == r.metadata["tag"] >= 1
        assert len(r) == 20000
        assert leftovers(tmp_path, {"big.npz", "big.json", *(p.name for p in left)}) == []
        for p in left:
            p.unlink()
        if mid_write >= 2:
            break
    assert mid_write >= 1, "no kill landed while a temporary existed"


# ------------------------------------------------------------------------ umask
@pytest.mark.parametrize("mask", [0o022, 0o027, 0o002, 0o077])
def test_files_get_the_umask_mode_not_mkstemps_0600(mask: int, tmp_path: Path) -> None:
    want = 0o666 & ~mask
    with umask(mask):
        assert tio.current_umask() == mask
        paths = [tio.write_text(tmp_path / "a.txt", "x"),
                 tio.write_json(tmp_path / "a.json", {"x": 1}),
                 make_result().save(tmp_path / "r.npz"), tmp_path / "r.json",
                 metrics.write_csv(tmp_path / "m.csv", metrics.joint_metrics(make_result()))]
        with tio.atomic_path(tmp_path / "b.bin") as tmp:
            tmp.write_bytes(b"y")
        paths.append(tmp_path / "b.bin")
    for p in paths:
        assert stat.S_IMODE(p.stat().st_mode) == want, (p.name, oct(p.stat().st_mode))


def test_figure_mode_follows_the_umask(tmp_path: Path) -> None:
    with umask(0o027):
        make_result().plot(tmp_path / "f.png")
    assert stat.S_IMODE((tmp_path / "f.png").stat().st_mode) == 0o640


def test_overwrite_replaces_mode_and_content(tmp_path: Path) -> None:
    p = tmp_path / "x.txt"
    p.write_text("old")
    os.chmod(p, 0o600)
    with umask(0o022):
        tio.write_text(p, "new")
    assert p.read_text() == "new" and stat.S_IMODE(p.stat().st_mode) == 0o644


# ------------------------------------------------------------------ static audit
WRITE_ATTRS = {"write_text", "write_bytes"}
FRAME_WRITERS = {"to_parquet", "to_html", "to_excel", "to_feather", "to_pickle", "to_hdf",
                 "write_table", "write_dataset", "write_image", "screenshot"}
ARRAY_SAVERS = {"savez", "savez_compressed", "save", "savetxt", "tofile"}


def _mode_writes(call: ast.Call) -> bool:
    mode = call.args[1] if len(call.args) > 1 else next(
        (k.value for k in call.keywords if k.arg == "mode"), None)
    return isinstance(mode, ast.Constant) and isinstance(mode.value, str) and any(
        c in mode.value for c in "wax+")


def _first_arg_name(call: ast.Call) -> str | None:
    a = call.args[0] if call.args else next(
        (k.value for k in call.keywords if k.arg in ("fname", "file", "path")), None)
    return a.id if isinstance(a, ast.Name) else None


def audit(source: str) -> list[str]:
    """Direct writes outside atomic_path blocks (the temporaries it yields) or BytesIO."""
    tree = ast.parse(source)
    safe: set[str] = set()  # names bound to atomic temporaries or in-memory buffers
    for node in ast.walk(tree):
        if isinstance(node, ast.With):
            for item in node.items:
                c = item.context_expr
                if (isinstance(c, ast.Call) and getattr(c.func, "id", getattr(c.func, "attr", ""))
                        == "atomic_path" and isinstance(item.optional_vars, ast.Name)):
                    safe.add(item.optional_vars.id)
        if isinstance(node, ast.Assign) and isinstance(node.value, ast.Call):
            f = node.value.func
            if getattr(f, "attr", getattr(f, "id", "")) in ("BytesIO", "StringIO"):
                safe.update(t.id for t in node.targets if isinstance(t, ast.Name))
    tddob_io: set[str] = set()  # local names of the tddob.io module
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module == "tddob":
            tddob_io.update(a.asname or a.name for a in node.names if a.name == "io")
        if isinstance(node, ast.Import):
            tddob_io.update(a.asname for a in node.names if a.name == "tddob.io" and a.asname)
    found = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call):
            continue
        f = node.func
        name = f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else ""
        target = _first_arg_name(node)
        line = f"line {node.lineno}: {ast.unparse(node)[:80]}"
        if name == "open" and isinstance(f, ast.Name) and _mode_writes(node) and target not in safe:
            found.append(line)
        elif name == "savefig" and target not in safe:
            found.append(line)
        elif (isinstance(f, ast.Attribute) and name in ARRAY_SAVERS
              and getattr(f.value, "id", "") in ("np", "numpy") and target not in safe):
            found.append(line)
        elif isinstance(f, ast.Attribute) and name in WRITE_ATTRS and \
                getattr(f.value, "id", "") not in tddob_io:
            found.append(line)  # Path.write_text / write_bytes: not atomic
        elif isinstance(f, ast.Attribute) and name in FRAME_WRITERS:
            names = {a.id for a in [*node.args, *(k.value for k in node.keywords)]
                     if isinstance(a, ast.Name)}
            if not names & safe:
                found.append(line)
        elif isinstance(f, ast.Attribute) and name in ("to_csv", "to_json") and node.args and \
                getattr(f.value, "id", "") != "metrics":
            found.append(line)
        elif isinstance(f, ast.Attribute) and name == "dump" and \
                getattr(f.value, "id", "") in ("json", "pickle"):
            found.append(line)
        elif isinstance(f, ast.Attribute) and getattr(f.value, "id", "") == "shutil" and \
                name in ("copy", "copy2", "copyfile", "move"):
            found.append(line)
        elif isinstance(f, ast.Attribute) and getattr(f.value, "id", "") == "os" and \
                name == "open" and "devnull" not in ast.unparse(node) and any(
                    flag in ast.unparse(node) for flag in ("O_WRONLY", "O_TRUNC", "O_APPEND")):
            found.append(line)
    return found


def test_audit_finds_direct_writes() -> None:
    """The audit itself: it flags each kind of direct write and accepts the atomic forms."""
    bad = textwrap.dedent("""
        open(p, "w").write(s)
        fig.savefig(path)
        np.savez(path, a=a)
        Path(p).write_text(s)
        df.to_parquet(p)
        json.dump(obj, f)
        shutil.copy(a, b)
        df.to_csv(p)
    """)
    assert len(audit(bad)) == 8
    good = textwrap.dedent("""
        with atomic_path(p) as tmp:
            fig.savefig(tmp)
            with open(tmp, "wb") as f:
                f.write(b)
            pq.write_table(t, tmp)
        buf = io.BytesIO()
        np.savez(buf, a=a)
        open(p).read()
        text = metrics.to_csv(rows)
        from tddob import io
        io.write_text(p, s)
    """)
    assert audit(good) == []


#: direct writes in modules whose owners were told (module -> reason), if any remain
KNOWN: dict[str, str] = {}

SOURCES = sorted(p for p in SRC.rglob("*.py") if p.name != "io.py" or p.parent != SRC)


@pytest.mark.parametrize("path", SOURCES, ids=[str(p.relative_to(SRC)) for p in SOURCES])
def test_no_direct_writes_in(path: Path) -> None:
    rel = str(path.relative_to(SRC))
    if rel in KNOWN:
        pytest.xfail(KNOWN[rel])
    found = audit(path.read_text(encoding="utf-8"))
    assert not found, f"{rel}: write through tddob.io instead: " + "; ".join(found)
