"""The front door (tddob._input) and the file kinds behind it: each kind of failure of
issue 24 is refused in one ConfigError line naming the file (and the member or key)."""

from __future__ import annotations

import math
import os
import struct
import zipfile

import numpy as np
import pytest

from tddob import _input as inp
from tddob.errors import ConfigError
from tddob.result import Result
from tddob.scenario import Scenario
from tddob.sweep.store import StoreWarning


def _one_line(info: pytest.ExceptionInfo[BaseException], *needles: str) -> str:
    text = str(info.value)
    assert "\n" not in text, text
    for n in needles:
        assert n in text, text
    return text


# ------------------------------------------------------------------ the reader
@pytest.mark.parametrize("make", ["fifo", "zero", "urandom", "folder", "missing", "big"])
def test_only_bounded_regular_files_are_read(tmp_path, make: str) -> None:
    p = tmp_path / "x.json"
    if make == "fifo":
        os.mkfifo(p)  # opening it for reading would block: refused without blocking
    elif make in ("zero", "urandom"):
        os.symlink(f"/dev/{make}", p)  # the symlink is followed, the device refused
    elif make == "folder":
        p.mkdir()
    elif make == "big":
        p.write_bytes(b" " * 2000)
    want = {"fifo": "a FIFO", "zero": "a device", "urandom": "a device", "folder": "a folder",
            "missing": "no such scenario file", "big": "over the 1000-byte limit"}[make]
    with pytest.raises(ConfigError) as info:
        inp.read_text(p, what="scenario", max_bytes=1000)
    _one_line(info, str(p), want)


def test_text_is_utf8_or_refused_with_the_offset(tmp_path) -> None:
    p = tmp_path / "s.toml"
    p.write_bytes(b'robot = "two_link"\n# \xff\xfe\n')
    with pytest.raises(ConfigError) as info:
        inp.read_text(p, what="scenario")
    _one_line(info, "not UTF-8", "at byte 21")


@pytest.mark.parametrize("kind", ["json", "toml"])
def test_depth_and_integer_width_are_bounded_before_parsing(kind: str) -> None:
    parse = inp.json_loads if kind == "json" else inp.toml_loads
    deep = ("[" * 5000 + "]" * 5000) if kind == "json" else "a = " + "[" * 5000 + "]" * 5000
    with pytest.raises(ConfigError) as info:
        parse(deep, "f")
    _one_line(info, "nested deeper than 64")
    for digits in (400, 5000):
        text = ("9" * digits) if kind == "json" else "a = " + "9" * digits
        with pytest.raises(ConfigError) as info:
            parse(text, "f")
        _one_line(info, "f:")


def test_tree_check_is_iterative_and_names_the_key() -> None:
    loop: dict = {"a": 1}
    loop["b"] = loop
    with pytest.raises(ConfigError, match="self-referential"):
        inp.check_tree(loop, "case")
    with pytest.raises(ConfigError, match=r"^case: x\.y: expected string keys"):
        inp.check_tree({"x": {"y": {3: 1}}}, "case")
    with pytest.raises(ConfigError, match=r"^case: k\[1\]: expected an integer below 2\*\*64"):
        inp.check_tree({"k": [1, 10**400]}, "case")


def test_the_specs_say_key_expected_and_got() -> None:
    spec = inp.Table({"T": inp.Num(0.0, strict=True), "n": inp.Int(1, 9),
                      "mode": inp.Str(("a", "b")), "v": inp.Vec()}, required=("T",))
    cases = [({}, "T: required"), ({"T": -1}, "T: expected a finite number > 0, got -1.0"),
             ({"T": "x"}, "T: expected a number, got 'x'"),
             ({"T": 1, "n": True}, "n: expected an integer in [1, 9], got True"),
             ({"T": 1, "mode": "c"}, "mode: expected one of 'a', 'b', got 'c'"),
             ({"T": 1, "v": {}}, "v: expected a number or a list of numbers, got {}"),
             ({"T": 1, "tt": 1}, "tt: unknown key; known (closest first): ")]
    for value, message in cases:
        with pytest.raises(ConfigError) as info:
            inp.validate(spec, value)
        assert str(info.value).startswith(message), (value, str(info.value))


# ------------------------------------------------------------------ scenarios
@pytest.mark.parametrize("bad, needle", [
    ({"Kp": {}}, "Kp: expected a number or a list of numbers, got {}"),
    ({"friction": {"Fc": "a"}}, "friction.Fc: expected a number or a list of numbers"),
    ({"controller_tau_limit": "x"}, "controller_tau_limit: expected none or a number"),
    ({1: 2}, "expected string keys, got the key 1 (int)"),
    ({"controller": "pd:Kp=80"}, "Kp: not a parameter of controller 'pd'"),
    ({"params": {"T": 1.0}, "controller": "stddob"}, "T: not a parameter of controller"),
    ({"seed": 10**400}, "seed: expected an integer below 2**64"),
    ({"seed": 10**5000}, "seed: expected an integer below 2**64"),
    ({"Kd": 10**400}, "Kd: expected an integer below 2**64"),
    ({"T": -1e-3}, "T: expected a finite number > 0"),
    ({"log_every": 0}, "log_every: expected an integer in [1,"),
    ({"metrics": {"t_start": -1.0}}, "metrics.t_start: expected a finite number >= 0"),
    ({"reference": {"kind": "quintic", "move_time": 1e-300}}, "move_time: expected a move "
                                                               "time >= 1e-07 s"),
])
def test_from_dict_goes_through_the_schema(bad: dict, needle: str) -> None:
    with pytest.raises(ConfigError) as info:
        Scenario.from_dict({"robot": "two_link", **bad})
    _one_line(info, needle)


def test_the_schema_declares_every_scenario_key() -> None:
    from tddob.scenario import DEFAULTS, MHAT_SCALES, SCHEMA

    assert set(SCHEMA.fields) == set(DEFAULTS)
    for scale in MHAT_SCALES:  # every named scaling mhat_of knows passes the schema
        assert Scenario.from_dict({"robot": "two_link", "mhat_scale": scale}).mhat_scale == scale
    for integrator in ("euler", "rk4"):
        Scenario.from_dict({"robot": "two_link", "integrator": integrator})


def test_deep_and_self_referential_dicts_are_one_line() -> None:
    x: list = []
    for _ in range(5000):
        x = [x]
    with pytest.raises(ConfigError, match="nested deeper"):
        Scenario.from_dict({"robot": "two_link", "Kp": x})
    d: dict = {"robot": "two_link"}
    d["params"] = d
    with pytest.raises(ConfigError, match="self-referential"):
        Scenario.from_dict(d)


def test_scenario_toml_round_trip(tmp_path) -> None:
    s = Scenario.from_dict({"robot": "two_link", "friction": "paper", "controller": "stddob:K=2",
                            "mhat": [[1.0, 0.0], [0.0, 2.0]], "q_bound": math.inf,
                            "reference": {"kind": "quintic", "q_goal": [0.3, 0.2]},
                            "noise": {"position": 1e-4}, "payload": {"mass": 0.5},
                            "locked_joints": [], "disturbance": {"kind": "sinusoid",
                                                                 "amplitude": [1.0, 2.0]}})
    p = s.save(tmp_path / "run.toml")
    text = p.read_text()
    assert not text.lstrip().startswith("{") and "[friction]" in text  # TOML, not JSON
    assert Scenario.load(p) == s
    assert Scenario.load(s.save(tmp_path / "run.json")) == s
    assert Scenario.load(s.save(tmp_path / "run.TOML")) == s


@pytest.mark.parametrize("content, needle", [
    (b"\xff\xfe\x00", "not UTF-8"),
    (b"[" * 5000, "nested deeper"),
    (b'{"robot": "two_link", "seed": ' + b"9" * 5000 + b"}", "5000 digits"),
    (b'{"robot": "two_link", "seed": ' + b"9" * 400 + b"}", "400 digits"),
    (b'["robot"]', "expected a table of parameters"),
    (b'{"robot": "two_link", "Kp": {}}', "Kp: expected a number"),
])
def test_scenario_files_refused_in_one_line(tmp_path, content: bytes, needle: str) -> None:
    p = tmp_path / "s.json"
    p.write_bytes(content)
    with pytest.raises(ConfigError) as info:
        Scenario.load(p)
    _one_line(info, needle)


def test_scenario_load_never_blocks_or_reads_a_device(tmp_path) -> None:
    os.mkfifo(tmp_path / "f.toml")
    os.symlink("/dev/zero", tmp_path / "z.json")
    for name, why in (("f.toml", "a FIFO"), ("z.json", "a device")):
        with pytest.raises(ConfigError) as info:
            Scenario.load(tmp_path / name)
        _one_line(info, name, why)


# ------------------------------------------------------------------ results
def _result(tmp_path) -> os.PathLike:
    rng = np.random.default_rng(0)
    from tddob.result import ARRAY_FIELDS

    arrays = {"t": np.arange(20) * 1e-3, **{f: rng.standard_normal((20, 2))
                                            for f in ARRAY_FIELDS[1:]}}
    return Result(**arrays, metadata={"robot": "two_link"}).save(tmp_path / "r.npz")


def _rezip(src, dst, *, method=zipfile.ZIP_STORED, patch=None) -> None:
    """Copy an npz, each member with ``method`` (and a patch of t.npy's data)."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for info in zin.infolist():
            data = zin.read(info)
            if patch is not None and info.filename == "t.npy":
                data = patch(data)
            zi = zipfile.ZipInfo(info.filename)
            zi.compress_type = method
            zout.writestr(zi, data)


def _patch_headers(path, local: int, central: int, value: int) -> None:
    """Write a 2-byte field into every local and central header of a zip."""
    raw = bytearray(path.read_bytes())
    for sig, off in ((b"PK\x03\x04", local), (b"PK\x01\x02", central)):
        i = raw.find(sig)
        while i >= 0:
            raw[i + off:i + off + 2] = struct.pack("<H", value)
            i = raw.find(sig, i + 4)
    path.write_bytes(bytes(raw))


def _corrupt_member(path, name: str) -> None:
    with zipfile.ZipFile(path) as zf:
        info = zf.getinfo(name)
    raw = bytearray(path.read_bytes())
    start = info.header_offset + 30 + len(info.filename.encode()) + len(info.extra)
    for k in range(start + 4, start + min(info.compress_size, 60)):
        raw[k] ^= 0x5A
    path.write_bytes(bytes(raw))


@pytest.mark.parametrize("damage, needle", [
    ("encrypted", "is encrypted"),
    ("method", "compression method 99"),
    ("deflate", "member t.npy"),
    ("lzma", "member t.npy"),
    ("bzip2", "member t.npy"),
    ("header", "member t.npy"),
    ("meta-list", "metadata header.metadata: expected a table"),
    ("meta-null", "metadata header.metadata: expected a table"),
    ("meta-number", "metadata header: expected a table"),
    ("meta-string", "metadata header.message: expected a string"),
    ("meta-text", "metadata header.metadata: expected a table"),
])
def test_archive_and_header_errors_name_the_file_and_member(tmp_path, damage: str,
                                                            needle: str) -> None:
    import json

    src = _result(tmp_path)
    p = tmp_path / f"{damage}.npz"
    if damage == "encrypted":  # the general-purpose flag's bit 0
        _rezip(src, p)
        _patch_headers(p, 6, 8, 0x1)
    elif damage == "method":
        _rezip(src, p)
        _patch_headers(p, 8, 10, 99)
    elif damage in ("deflate", "lzma", "bzip2"):
        _rezip(src, p, method={"deflate": zipfile.ZIP_DEFLATED, "lzma": zipfile.ZIP_LZMA,
                               "bzip2": zipfile.ZIP_BZIP2}[damage])
        _corrupt_member(p, "t.npy")
    elif damage == "header":  # a garbled .npy header dict
        _rezip(src, p, patch=lambda d: d[:10] + b"{'descr': '<f8', 'shape': ((((" +
               d[40:])
    else:
        header = {"format": 1, "success": True, "message": "", "diverged_at": None,
                  "metadata": {}}
        if damage == "meta-list":
            header["metadata"] = [1, 2]
        elif damage == "meta-null":
            header["metadata"] = None
        elif damage == "meta-string":
            header["message"] = ["not", "text"]
        elif damage == "meta-text":
            header["metadata"] = "just text"
        text = json.dumps(header) if damage != "meta-number" else "5"
        with np.load(src) as z:
            arrays = {k: z[k] for k in z.files}
        arrays["__metadata_json__"] = np.array(text)
        np.savez(p, **arrays)
    with pytest.raises(ConfigError) as info:
        Result.load(p)
    _one_line(info, p.name, needle)


def test_result_load_never_blocks_on_a_fifo(tmp_path) -> None:
    os.mkfifo(tmp_path / "f.npz")
    with pytest.raises(ConfigError) as info:
        Result.load(tmp_path / "f.npz")
    _one_line(info, "f.npz", "a FIFO")


# ------------------------------------------------------------------ sweeps and stores
def test_a_huge_grid_is_refused_with_its_count_before_expansion(tmp_path,
                                                               monkeypatch) -> None:
    from tddob.sweep import cases, load_sweep

    def never(*a, **k):
        raise AssertionError("the grid was expanded")

    monkeypatch.setattr(cases.itertools, "product", never)  # counted, not expanded
    p = tmp_path / "big.toml"
    axis = "[" + ", ".join(str(i) for i in range(1000)) + "]"
    p.write_text(f'[base]\nrobot = "two_link"\n[grid]\nT = {axis}\nKp = {axis}\nKd = {axis}\n')
    with pytest.raises(ConfigError) as info:
        load_sweep(p)
    _one_line(info, "1000000000 cases (1 case(s) x 1000 x 1000 x 1000)", "100000-case limit")


def test_sweep_files_are_read_by_the_front_door(tmp_path) -> None:
    from tddob.sweep import load_sweep

    (tmp_path / "bad.toml").write_bytes(b"[base]\nrobot = '\xff'\n")
    os.mkfifo(tmp_path / "fifo.toml")
    (tmp_path / "deep.toml").write_text("a = " + "[" * 3000 + "]" * 3000)
    for name, needle in (("bad.toml", "not UTF-8"), ("fifo.toml", "a FIFO"),
                         ("deep.toml", "nested deeper")):
        with pytest.raises(ConfigError) as info:
            load_sweep(tmp_path / name)
        _one_line(info, name, needle)


@pytest.mark.parametrize("kwargs, needle", [
    ({"scheduler": "garbage"}, "--scheduler: expected a Dask scheduler address"),
    ({"scheduler": "tcp://host:99999"}, "--scheduler: expected"),
    ({"workers": 2**64}, "--workers: expected an integer in [1, 256]"),
    ({"dask_local": -3}, "--dask-local: expected an integer >= 1, got -3"),
    ({"dask_local": 0}, "--dask-local: expected an integer >= 1, got 0"),
    ({"dask_local": True}, "--dask-local: expected an integer >= 1"),
])
def test_executor_options_are_checked_before_anything_starts(kwargs, needle: str) -> None:
    from tddob.sweep import executor_for

    with pytest.raises(ConfigError) as info:
        with executor_for(**kwargs):
            raise AssertionError("started")
    _one_line(info, needle)


def test_dask_scratch_space_lives_in_the_store_and_is_removed(tmp_path, monkeypatch) -> None:
    import contextlib

    from tddob.sweep import runner

    seen = {}

    @contextlib.contextmanager
    def fake(address, *, n_workers=None, **kw):
        seen.update(kw, n_workers=n_workers)
        assert os.path.isdir(kw["local_directory"])
        yield None

    monkeypatch.setattr(runner, "dask_executor", fake)
    with runner.executor_for(dask_local=1, scratch=tmp_path / "store"):
        pass
    assert seen["n_workers"] == 1
    assert os.path.dirname(seen["local_directory"]) == str(tmp_path / "store")
    assert not os.path.exists(seen["local_directory"])


@pytest.mark.parametrize("manifest, needle", [
    ("[]", "expected a table (a JSON object), got []"),
    ("null", "expected a table (a JSON object), got None"),
    ('{"format": 1, "parts": 5}', "parts: expected a list"),
    ('{"format": 1, "sweeps": "x"}', "sweeps: expected a list"),
    ('{"format": 1, "parts": [{"rows": 3}]}', "parts[0].file: required"),
    ("{" * 5000, "nested deeper"),
    (b"\xff{}", "not UTF-8"),
])
def test_a_malformed_manifest_is_one_line(tmp_path, manifest, needle: str) -> None:
    from tddob.sweep import summarise

    (tmp_path / "parts").mkdir()
    m = tmp_path / "manifest.json"
    m.write_bytes(manifest if isinstance(manifest, bytes) else manifest.encode())
    with pytest.raises(ConfigError) as info:
        summarise(tmp_path)
    _one_line(info, "manifest.json", needle)


def test_a_fifo_manifest_or_part_never_hangs(tmp_path) -> None:
    from tddob.sweep import read_store, summarise

    (tmp_path / "parts").mkdir()
    os.mkfifo(tmp_path / "manifest.json")
    with pytest.raises(ConfigError) as info:
        summarise(tmp_path)
    _one_line(info, "a FIFO")
    os.unlink(tmp_path / "manifest.json")
    os.mkfifo(tmp_path / "parts" / "part-000001-ab.parquet")
    with pytest.warns(StoreWarning, match="a FIFO"):  # a damaged part: set aside
        assert len(read_store(tmp_path)) == 0


def test_a_bad_case_is_an_error_row_and_the_rest_of_its_task_runs(tmp_path) -> None:
    from tddob.sweep import Sweep, read_store, run_sweep

    sweep = Sweep.from_dict({"sweep": {"name": "s", "batch_size": 4, "analysis": False},
                             "base": {"robot": "two_link", "duration": 0.02},
                             "grid": {"metrics.t_start": [-1.0, 0.0], "Kp": [80.0, {}]}})
    report = run_sweep(sweep, tmp_path / "st", progress=False)
    assert (report.n_run, report.n_not_run, report.n_error) == (4, 0, 3)
    df = read_store(tmp_path / "st")
    (good,) = df.loc[df.status != "error"].itertuples()  # it ran: 20 ms is too short to
    assert good.verdict == "undetermined"                # show settling, and it says so
    msgs = set(df.loc[df.status == "error", "message"])
    assert any("metrics.t_start: expected a finite number >= 0" in m for m in msgs), msgs
    assert any("Kp: expected a number or a list of numbers" in m for m in msgs), msgs
    again = run_sweep(sweep, tmp_path / "st", progress=False)  # done: error rows are rows
    assert (again.n_skipped, again.n_run) == (4, 0)


# ------------------------------------------------------------------ quiet refusals
def test_no_warning_reaches_stderr_before_the_one_line_refusal(tmp_path, capsys) -> None:
    from tddob.cli import main

    rc = main(["simulate", "two_link", "--reference", "quintic", "--move-time", "1e-300",
               "--out", str(tmp_path / "s"), "--duration", "0.01", "--no-plots"])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert err.startswith("tddob: error: --move-time: expected a move time >= 1e-07 s"), err


def test_the_warnings_of_a_run_are_in_its_result() -> None:
    from tddob.references import ReferenceLimitWarning

    s = Scenario.from_dict({"robot": "two_link", "duration": 0.01, "check_reference": "warn",
                            "reference": {"kind": "step", "q_goal": [9.0, 0.0]}})
    with pytest.warns(ReferenceLimitWarning):  # still shown, as before
        r = s.run()
    assert any("ReferenceLimitWarning" in w and "joint1" in w for w in r.metadata["warnings"])
    assert "warnings" not in Scenario.from_dict({"robot": "two_link",
                                                 "duration": 0.01}).run().metadata


@pytest.mark.parametrize("argv, needle", [
    (["inspect", "two_link", "--samples", "1" + "0" * 30], "--samples: expected an integer "
                                                          "below 2**64"),
    (["sweep", "x.toml", "--workers", "9" * 5000], "invalid int value"),
    (["sweep", "x.toml", "--workers", "18446744073709551616"], "--workers: expected an integer"),
    (["simulate", "two_link", "--controller", "stddob:K=" + "[" * 3000], "nested deeper"),
    (["simulate", "two_link", "--controller", "stddob", "--param", "K=" + "9" * 5000],
     "--param K: an integer of 5000 digits"),
])
def test_cli_numbers_are_one_bounded_line(tmp_path, capsys, argv: list[str],
                                          needle: str) -> None:
    from tddob.cli import main

    if argv[0] == "simulate":
        argv = [*argv, "--out", str(tmp_path / "s"), "--duration", "0.01", "--no-plots"]
    try:
        rc = main(argv)
    except SystemExit as e:  # argparse's own refusals
        rc = e.code
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and len(lines[0]) < 400, err[:500]
    assert needle in lines[0], lines[0]
