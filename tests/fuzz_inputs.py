"""A seeded corpus of hostile inputs for every door but the URDF one (issue 24): result
files, scenario files and dicts, sweep files, damaged stores and the CLI's numeric and
address options. :func:`corpus` writes the files under a folder and returns the tasks
for ``tests/_fuzz_worker.py`` (kind ``"input"`` or ``"cli"``), each with the folder it
may write to (``out``): the worker traces every write and reports those outside it.

Made at test time, never committed: the same seed gives the same corpus.
"""

from __future__ import annotations

import json
import os
import random
import struct
import zipfile
from pathlib import Path
from typing import Any

SCENARIO = {"robot": "two_link", "duration": 0.02, "controller": "stddob:K=2",
            "friction": "paper", "reference": {"kind": "quintic", "move_time": 0.2},
            "noise": {"position": 1e-5}, "metrics": {"t_start": 0.0, "ss_window": 0.01}}
SWEEP = """[sweep]
name = "fz"
batch_size = 2
analysis = false
[base]
robot = "two_link"
duration = 0.01
controller = "stddob"
[grid]
T = [0.001, 0.002]
K = [1.0, 2.0]
"""
HOSTILE_VALUES: list[Any] = [
    {}, [], "x", "", None, True, -1, 0, -1e-3, 1e308, -1e308, 1e-300, [1.0], [[1.0]],
    [1.0, 2.0, 3.0], {"a": 1}, "nan", "inf", 10**30, 2**63, 1.5, [None], ["x", "y"]]
HOSTILE_TOKENS = ["{}", "[]", '"x"', "nan", "inf", "-inf", "1e999", "-1", "0", "true",
                  "9" * 400, "9" * 5000, "[" * 3000 + "]" * 3000, '"' + "a" * 100000 + '"',
                  "null", "[1, [2, [3]]]"]
KINDS = ("result", "scenario_file", "scenario_dict", "sweep_file", "store", "cli_option")


def _flip(rng: random.Random, data: bytes, n: int) -> bytes:
    b = bytearray(data)
    for _ in range(n):
        i = rng.randrange(len(b))
        b[i] ^= 1 << rng.randrange(8)
    return bytes(b)


def _text_mutation(rng: random.Random, text: str, kind: str) -> bytes:
    """One hostile variant of a valid JSON / TOML text."""
    how = rng.choice(["truncate", "flip", "utf8", "bom", "deep", "token", "token", "token",
                      "empty", "garbage", "nul", "dupkey", "huge"])
    raw = text.encode()
    if how == "truncate":
        return raw[:rng.randrange(1, len(raw))]
    if how == "flip":
        return _flip(rng, raw, rng.randint(1, 5))
    if how == "utf8":
        i = rng.randrange(len(raw))
        return raw[:i] + rng.choice([b"\xff", b"\xc3", b"\xed\xa0\x80", b"\x80\x80"]) + raw[i:]
    if how == "bom":
        return b"\xef\xbb\xbf" + raw
    if how == "deep":
        d = rng.choice([100, 1000, 100000])
        return (("[" * d + "]" * d) if kind == "json" else ("x = " + "[" * d + "]" * d)).encode()
    if how == "empty":
        return b""
    if how == "garbage":
        return bytes(rng.randrange(256) for _ in range(rng.randint(1, 400)))
    if how == "nul":
        return raw.replace(b"\n", b"\n\x00", 1)
    if how == "huge":
        return raw + (b" " * (17 * 1024**2) if rng.random() < 0.3 else b"\n" * 1000)
    if how == "dupkey":
        return raw + (b'\nrobot = "two_link"\n' if kind == "toml" else b"")
    # a value replaced by a hostile token
    tok = rng.choice(HOSTILE_TOKENS)
    if kind == "json":
        spots = [i for i, ch in enumerate(text) if ch == ":"]
        i = rng.choice(spots)
        j = i + 1
        while j < len(text) and text[j] not in ",}":
            j += 1
        return (text[:i + 1] + " " + tok + text[j:]).encode()
    lines = text.splitlines()
    idx = [k for k, ln in enumerate(lines) if "=" in ln]
    k = rng.choice(idx)
    lines[k] = lines[k].split("=")[0] + "= " + tok
    return "\n".join(lines).encode()


def _special(rng: random.Random, p: Path) -> str:
    """Make ``p`` a FIFO, a device symlink, a folder, or nothing; the variant's name."""
    how = rng.choice(["fifo", "zero", "urandom", "folder", "missing", "loop"])
    if how == "fifo":
        os.mkfifo(p)
    elif how in ("zero", "urandom"):
        os.symlink(f"/dev/{how}", p)
    elif how == "folder":
        p.mkdir()
    elif how == "loop":
        os.symlink(p.name, p)  # a symlink to itself
    return how


# ------------------------------------------------------------------- results
def _zip_patch(raw: bytes, local: int, central: int, fmt: str, value: int) -> bytes:
    b = bytearray(raw)
    size = struct.calcsize(fmt)
    for sig, off in ((b"PK\x03\x04", local), (b"PK\x01\x02", central)):
        if off < 0:
            continue
        i = b.find(sig)
        while i >= 0:
            b[i + off:i + off + size] = struct.pack(fmt, value)
            i = b.find(sig, i + 4)
    return bytes(b)


def _result_files(rng: random.Random, folder: Path, good: Path, n: int) -> list[Path]:
    import numpy as np

    raw = good.read_bytes()
    with np.load(good) as z:
        arrays = {k: z[k] for k in z.files}
    out = []
    for k in range(n):
        p = folder / f"r{k}.npz"
        how = rng.choice(["truncate", "flip", "encrypted", "method", "bomb", "deflate", "lzma",
                          "header", "meta", "meta", "pickle", "plain", "npy", "special",
                          "good"])
        if how == "truncate":
            p.write_bytes(raw[:rng.randrange(1, len(raw))])
        elif how == "flip":
            p.write_bytes(_flip(rng, raw, rng.randint(1, 20)))
        elif how == "encrypted":
            p.write_bytes(_zip_patch(raw, 6, 8, "<H", 1))
        elif how == "method":
            p.write_bytes(_zip_patch(raw, 8, 10, "<H", rng.choice([99, 6, 9, 98])))
        elif how == "bomb":  # the directory claims 1 TB unpacked
            p.write_bytes(_zip_patch(raw, -1, 24, "<I", 0xFFFFFFF0))
        elif how in ("deflate", "lzma"):
            method = zipfile.ZIP_DEFLATED if how == "deflate" else zipfile.ZIP_LZMA
            with zipfile.ZipFile(good) as zin, zipfile.ZipFile(p, "w", method) as zout:
                for info in zin.infolist():
                    zout.writestr(info.filename, zin.read(info))
            b = bytearray(p.read_bytes())
            for _ in range(rng.randint(1, 30)):
                i = rng.randrange(40, len(b) - 200)
                b[i] ^= 0x55
            p.write_bytes(bytes(b))
        elif how == "header":
            with zipfile.ZipFile(good) as zin, zipfile.ZipFile(p, "w") as zout:
                for info in zin.infolist():
                    data = zin.read(info)
                    if info.filename == "q.npy":
                        data = data[:10] + rng.choice([b"{'descr': '<f8', 'shape': ((((",
                                                       b"{'descr': 'O', 'fortran_order': Fa",
                                                       b"\x00" * 30, b"{" * 40]) + data[40:]
                    zout.writestr(info.filename, data)
        elif how == "meta":
            header = {"format": 1, "success": True, "message": "", "diverged_at": None,
                      "metadata": {}}
            key = rng.choice(list(header))
            header[key] = rng.choice(HOSTILE_VALUES)
            text = json.dumps(header) if rng.random() < 0.8 else rng.choice(HOSTILE_TOKENS)
            np.savez(p, **{**arrays, "__metadata_json__": np.array(text)})
        elif how == "pickle":
            np.savez(p, **{**arrays, "q": np.array([{"a": 1}], dtype=object)})
        elif how == "plain":
            np.savez(p, x=np.zeros(3))
        elif how == "npy":
            with open(p, "wb") as f:  # a bare .npy under an .npz name
                np.save(f, np.zeros(3))
        elif how == "special":
            _special(rng, p)
        else:
            p.write_bytes(raw)
        out.append(p)
    return out


# ------------------------------------------------------------------- stores
def _store_variants(rng: random.Random, folder: Path, good: Path, n: int) -> list[Path]:
    import shutil

    out = []
    parts = sorted((good / "parts").glob("part-*.parquet"))
    manifest = (good / "manifest.json").read_text()
    for k in range(n):
        d = folder / f"st{k}"
        shutil.copytree(good, d, symlinks=True)
        how = rng.choice(["manifest", "manifest", "manifest_special", "part", "part",
                          "part_special", "no_parts", "good"])
        m = d / "manifest.json"
        if how == "manifest":
            choice = rng.random()
            if choice < 0.5:
                data = json.loads(manifest)
                key = rng.choice(["format", "parts", "sweeps", "rows"])
                data[key] = rng.choice(HOSTILE_VALUES)
                if key == "parts" and rng.random() < 0.5 and data.get("parts") == []:
                    data[key] = [rng.choice(HOSTILE_VALUES)]
                m.write_text(json.dumps(data))
            else:
                m.write_bytes(_text_mutation(rng, manifest, "json"))
        elif how == "manifest_special":
            m.unlink()
            _special(rng, m)
        elif how in ("part", "part_special") and parts:
            p = d / "parts" / rng.choice(parts).name
            if how == "part":
                raw = p.read_bytes()
                p.write_bytes(rng.choice([raw[:rng.randrange(1, len(raw))], b"\x00" * len(raw),
                                          _flip(rng, raw, 10), b"PAR1garbagePAR1"]))
            else:
                p.unlink()
                _special(rng, p)
        elif how == "no_parts":
            shutil.rmtree(d / "parts")
        out.append(d)
    return out


# ------------------------------------------------------------------- CLI options
def _option_cases(rng: random.Random, folder: Path, sweep: Path, n: int) -> list[list[str]]:
    nums = ["-3", "0", "1", "2", "18446744073709551616", "9" * 5000, "1e-300", "nan", "x",
            "", "2**64", "0x10", "\uff15", "-0"]
    addrs = ["garbage", "tcp://", "tcp://host", "tcp://host:0", "tcp://host:99999",
             "http://x:1", "tcp://[::1", "a" * 300 + ":1", "tcp://127.0.0.1:1", ":8786"]
    out = []
    for k in range(n):
        store = str(folder / f"opt{k}")
        choice = rng.choice(["workers", "dask", "scheduler", "batch", "param", "controller",
                             "move", "simnum"])
        if choice == "workers":
            argv = ["sweep", str(sweep), "--store", store, "--no-progress", "--dry-run",
                    "--workers", rng.choice(nums)]
        elif choice == "dask":
            argv = ["sweep", str(sweep), "--store", store, "--no-progress", "--dry-run",
                    "--dask-local", rng.choice(nums)]
        elif choice == "scheduler":
            argv = ["sweep", str(sweep), "--store", store, "--no-progress", "--dry-run",
                    "--scheduler", rng.choice(addrs)]
        elif choice == "batch":
            argv = ["sweep", str(sweep), "--dry-run", "--batch-size", rng.choice(nums)]
        elif choice == "param":
            argv = ["simulate", "two_link", "--controller", "stddob", "--out", store,
                    "--duration", "0.01", "--no-plots", "--param",
                    "K=" + rng.choice(nums + ["[" * 3000, "[[1,2],[3]]", "{}"])]
        elif choice == "controller":
            argv = ["simulate", "two_link", "--out", store, "--duration", "0.01", "--no-plots",
                    "--controller", rng.choice(["pd:Kp=80", "stddob:K=1,K=2", "stddob:K=" +
                                                "[" * 3000, "stddob:K=" + "9" * 5000,
                                                "stddob:T=1", "stddob:Mhat=1", "td:K=2"])]
        elif choice == "move":
            argv = ["simulate", "two_link", "--reference", "quintic", "--out", store,
                    "--duration", "0.01", "--no-plots", "--move-time", rng.choice(nums)]
        else:
            argv = ["simulate", "two_link", "--out", store, "--no-plots",
                    rng.choice(["--duration", "--T", "--Kp", "--seed", "--log-every"]),
                    rng.choice(nums)]
            if "--duration" not in argv:
                argv += ["--duration", "0.01"]
        out.append(argv)
    return out


# ------------------------------------------------------------------- the corpus
def _dict_mutation(rng: random.Random) -> dict[str, Any]:
    """A scenario dict with hostile values (JSON), or a builder the worker makes in memory
    (self-reference, non-string keys, huge integers: not representable as JSON)."""
    if rng.random() < 0.15:
        return {"make": rng.choice(["selfref", "intkey", "int400", "int5000", "deep",
                                    "tuplekey", "set", "bytes"])}
    d = json.loads(json.dumps(SCENARIO))
    for _ in range(rng.randint(1, 3)):
        path = rng.choice(["Kp", "Kd", "T", "duration", "seed", "controller_tau_limit",
                           "friction.Fc", "friction.Fv", "friction", "reference.move_time",
                           "reference.kind", "reference", "noise.position", "noise",
                           "metrics.t_start", "metrics.ss_window", "mhat", "mhat_scale",
                           "substeps", "log_every", "q_bound", "payload", "tau_limit",
                           "controller", "params", "robot", "locked_joints", "bogus",
                           "jitter", "missed_cycles", "drive_gravity", "disturbance"])
        keys = path.split(".")
        t = d
        for key in keys[:-1]:
            if not isinstance(t.get(key), dict):
                t[key] = {}
            t = t[key]
        t[keys[-1]] = rng.choice(HOSTILE_VALUES)
    return {"data": d}


def corpus(seed: int, folder: Path, *, n_result: int, n_scenario: int, n_dict: int,
           n_sweep: int, n_store: int, n_option: int, good_result: Path,
           good_store: Path) -> list[dict[str, Any]]:
    """The tasks of one seeded corpus (files written under ``folder``)."""
    rng = random.Random(seed)
    folder.mkdir(parents=True, exist_ok=True)
    out = folder / "out"
    out.mkdir(exist_ok=True)
    tasks: list[dict[str, Any]] = []
    (folder / "results").mkdir()
    for p in _result_files(rng, folder / "results", good_result, n_result):
        tasks.append({"kind": "input", "surface": "result", "path": str(p), "out": str(out)})
    sdir = folder / "scenarios"
    sdir.mkdir()
    for k in range(n_scenario):
        ext = rng.choice(["json", "toml"])
        p = sdir / f"s{k}.{ext}"
        if rng.random() < 0.12:
            _special(rng, p)
        else:
            text = (json.dumps(SCENARIO) if ext == "json" else
                    'robot = "two_link"\nduration = 0.02\ncontroller = "stddob:K=2"\n'
                    'friction = "paper"\n[reference]\nkind = "quintic"\nmove_time = 0.2\n')
            p.write_bytes(_text_mutation(rng, text, ext) if rng.random() < 0.85 else
                          text.encode())
        tasks.append({"kind": "input", "surface": "scenario_file", "path": str(p),
                      "out": str(out)})
    for _ in range(n_dict):
        tasks.append({"kind": "input", "surface": "scenario_dict", **_dict_mutation(rng),
                      "out": str(out)})
    wdir = folder / "sweeps"
    wdir.mkdir()
    good_sweep = wdir / "good.toml"
    good_sweep.write_text(SWEEP)
    for k in range(n_sweep):
        p = wdir / f"w{k}.toml"
        if rng.random() < 0.12:
            _special(rng, p)
        else:
            p.write_bytes(_text_mutation(rng, SWEEP, "toml") if rng.random() < 0.85
                          else SWEEP.encode())
        dry = rng.random() < 0.6
        argv = ["sweep", str(p), "--store", str(out / f"w{k}"), "--no-progress"]
        tasks.append({"kind": "cli", "surface": "sweep_file",
                      "argv": argv + (["--dry-run"] if dry else []), "out": str(out)})
    (folder / "stores").mkdir()
    for d in _store_variants(rng, folder / "stores", good_store, n_store):
        tasks.append({"kind": "cli", "surface": "store",
                      "argv": ["sweep", "--summary", str(d), "--out", str(out / d.name)],
                      "out": str(out), "also_out": str(d)})
    for argv in _option_cases(rng, out, good_sweep, n_option):
        tasks.append({"kind": "cli", "surface": "cli_option", "argv": argv, "out": str(out)})
    for p in [t["path"] for t in tasks if t.get("surface") == "result"][: max(1, n_result // 6)]:
        tasks.append({"kind": "cli", "surface": "result",
                      "argv": ["viz", p, "--out", str(out / (Path(p).stem + ".html"))],
                      "out": str(out)})
    return tasks
