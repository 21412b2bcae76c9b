"""tddob.export: the law as C99, its golden vectors, the ros2_control package, and the C
closing tddob's own loop (software in the loop).

The oracle of the C code is the Python controller of the same law (its step + commit), run
on the reference loop: the trajectories must agree to 1e-12 rad with saturation active.
The golden vectors are recorded from that Python run and replayed by the exported C
program; the package's non-ROS core is compiled against its own stub interfaces.
Tests that need a compiler skip, with find_compiler's one line, where there is none.
"""

from __future__ import annotations

import ctypes
import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from tddob.cli import main
from tddob.errors import ConfigError, DependencyMissingError
from tddob.export import (
    check_strict,
    compile_law,
    export_law,
    find_compiler,
    run_golden,
)
from tddob.export.c_code import c_number
from tddob.export.compare import compare_sil, loop_kwargs
from tddob.export.sil import run_core_test
from tddob.loop import simulate
from tddob.scenario import Scenario

#: the paper's arm on a quintic move (a_d != 0), friction on, the controller's own limit
#: 150 N m so that every law saturates in the first instants, M̂ halved (TDE-safe side)
BASE = {"robot": "two_link", "friction": "paper", "mhat_scale": 0.5,
        "reference": {"kind": "quintic", "q_start": [0.7854, -0.7854],
                      "q_goal": [1.355, 0.7854], "move_time": 0.3},
        "duration": 0.4, "controller_tau_limit": 150.0}

LAWS = ["pd", "pd:feedforward=true", "tddob:accel=sensor", "tddob:accel=estimated",
        "tddob:accel=estimated,estimator=position", "stddob:K=2,D=10",
        "stddob:K=3,K_side=right", "stddob:K=2,D=10,anti_windup=back_calculation,aw_gain=0.3",
        "dob"]


@pytest.fixture(scope="module")
def cc() -> str:
    try:
        return find_compiler()
    except DependencyMissingError as e:
        pytest.skip(str(e))


@pytest.fixture(scope="module")
def cxx() -> str:
    path = shutil.which("c++") or shutil.which("g++")
    if path is None:
        pytest.skip("no C++ compiler (c++ or g++) on PATH for the ros2_control core test")
    return path


def _scenario(law: str, **extra: object) -> dict:
    s = {**BASE, "controller": law, **extra}
    if law == "tddob:accel=sensor":  # the measured signals differ from the true ones
        s["noise"] = {"acceleration": 0.01, "position": 1e-5, "velocity": 1e-4}
    return s


@pytest.mark.parametrize("law", LAWS)
def test_every_builtin_law_runs_as_c_in_the_loop(law: str, tmp_path: Path, cc: str) -> None:
    scenario = _scenario(law)
    m = export_law(scenario, tmp_path, golden_steps=200)
    assert m["golden"]["rows"] == 200 and m["golden"]["saturated_rows"] > 0
    golden = run_golden(tmp_path)  # built with -std=c99 -Wall -Wextra -Werror -pedantic
    assert golden["passed"] and golden["rows"] == 200, golden
    assert golden["max_rel_tau"] <= 1e-9 and golden["max_rel_d_hat"] <= 1e-9
    c = compile_law(tmp_path)
    sil = compare_sil(scenario, tmp_path, compiled=c)
    assert sil["rows"] == sil["rows_python"] == sil["rows_c"] == 401
    assert sil["saturated_rows"] > 0  # the saturation is active
    assert sil["max_abs_q"] <= 1e-12, sil
    assert sil["max_abs_v"] <= 1e-9 and sil["max_abs_tau"] <= 1e-8, sil
    # the exported saturation (min of the controller's and the plant's limits) changes
    # nothing: the registry's controller under the plant's clip runs the same loop
    b = Scenario.from_dict(scenario).build()
    kw = loop_kwargs(b)
    plain = simulate(b.plant, b.controller, b.reference, **kw)
    res_c = simulate(b.plant, c, b.reference, **kw)  # the same library, reset
    assert res_c.metadata["loop"] == "reference"
    assert np.max(np.abs(res_c.q - plain.q)) <= 1e-12


def test_the_real_interface_rate_limit_missed_cycles_jitter_drive_gravity(
        tmp_path: Path, cc: str) -> None:
    """Where the drive applies other than the command (H6's plant.Interface), the golden
    vectors hold both and the replay commits what was applied; in the loop the compiled
    law commits the loop's applied torque, as the Python law does."""
    scenario = _scenario("stddob:K=2,D=10", tau_rate_limit=20000.0, missed_cycles=0.05,
                         jitter=2e-4, drive_gravity=True)
    m = export_law(scenario, tmp_path, golden_steps=300)
    assert m["golden"]["drive_rows"] > 0  # the missed cycles held the torque
    golden = run_golden(tmp_path)
    assert golden["passed"], golden
    sil = compare_sil(scenario, tmp_path)
    assert sil["max_abs_q"] <= 1e-12 and sil["max_abs_tau"] <= 1e-8, sil


def test_the_exported_law_limits_its_own_rate_as_the_drive_would(tmp_path: Path,
                                                                  cc: str) -> None:
    """A drive with a torque-rate limit: the exported law clips its command into
    tau_applied(t - T) +- rate T itself (libfranka's limitRate), so the drive never clips,
    NAME_step's own bookkeeping is exact, and the loop is the registry controller's under
    the drive's clip."""
    scenario = _scenario("stddob:K=2,D=10", tau_rate_limit=20000.0)
    m = export_law(scenario, tmp_path, golden_steps=300)
    assert m["golden"]["drive_rows"] == 0 and m["rate_step"] == [20.0, 20.0]
    assert "TDDOB_LAW_HAS_RATE_LIMIT 1" in (tmp_path / "tddob_law.h").read_text()
    assert run_golden(tmp_path)["passed"]
    sil = compare_sil(scenario, tmp_path)
    assert sil["drive_rate_limited"] == {"python": 0, "c": 0}
    assert sil["max_abs_q"] <= 1e-12, sil
    b = Scenario.from_dict(scenario).build()
    kw = loop_kwargs(b)
    plain = simulate(b.plant, b.controller, b.reference, **kw)
    assert plain.metadata["interface"]["rate_limited_instants"] > 10  # the drive clipped
    res_c = simulate(b.plant, compile_law(tmp_path), b.reference, **kw)
    assert res_c.metadata["interface"]["rate_limited_instants"] == 0
    assert np.max(np.abs(res_c.q - plain.q)) <= 1e-12


def test_step_is_command_then_commit_of_its_own_torque(tmp_path: Path, cc: str) -> None:
    export_law(_scenario("tddob:accel=estimated"), tmp_path, golden_steps=50)
    lib = compile_law(tmp_path)._lib
    P = ctypes.POINTER(ctypes.c_double)
    for fn in ("tddob_law_init", "tddob_law_step", "tddob_law_command", "tddob_law_commit"):
        lib[fn].restype = None
    lib.tddob_law_state_size.restype = ctypes.c_ulong
    a = ctypes.create_string_buffer(lib.tddob_law_state_size())
    b = ctypes.create_string_buffer(lib.tddob_law_state_size())
    rows = np.loadtxt(tmp_path / "tddob_law_golden.csv", delimiter=",", skiprows=1)
    n = 2

    def p(x: np.ndarray) -> object:
        return np.ascontiguousarray(x).ctypes.data_as(P)

    lib.tddob_law_init(a, p(rows[0, 2:4]), p(rows[0, 4:6]))
    lib.tddob_law_init(b, p(rows[0, 2:4]), p(rows[0, 4:6]))
    ta, tb = np.zeros(n), np.zeros(n)
    for row in rows:
        u = [np.ascontiguousarray(row[6 + i * n:6 + (i + 1) * n]) for i in range(6)]
        lib.tddob_law_step(a, *[p(x) for x in u], p(ta))
        lib.tddob_law_command(b, *[p(x) for x in u], p(tb))
        lib.tddob_law_commit(b, p(tb))
        assert np.array_equal(ta, tb)
    assert bytes(a) == bytes(b)


def test_the_printed_constants_are_the_law_bit_for_bit(tmp_path: Path) -> None:
    export_law(_scenario("dob"), tmp_path, golden_steps=5)
    text = (tmp_path / "tddob_law.c").read_text()
    b = Scenario.from_dict(_scenario("dob")).build()
    law = b.controller.law

    def array(name: str) -> np.ndarray:
        body = re.search(rf"{name}\[\d+\]\[\d+\] = \{{(.*?)\n\}};", text, re.S).group(1)
        rows = re.findall(r"\{([^{}]*)\}", body)
        return np.array([[float(v) for v in r.split(",")] for r in rows])

    assert np.array_equal(array("TDDOB_LAW_GY"), np.concatenate((law.C, law.D), axis=1))
    assert np.array_equal(array("TDDOB_LAW_GX"), law.state_gain())
    rng = np.random.default_rng(0)
    for x in np.concatenate((rng.standard_normal(200) * 10.0 ** rng.integers(-300, 300, 200),
                             [0.1, 1 / 3, 2.4 * 0.5, 5e-324, 1.7976931348623157e308])):
        assert float(c_number(x)) == x
    header = (tmp_path / "tddob_law.h").read_text()
    assert set(re.findall(r"#include\s*(\S+)", header + text)) == {'"tddob_law.h"', "<math.h>"}
    assert not re.search(r"\b(malloc|calloc|realloc|free)\s*\(", text)
    # no file-scope object that could hold state: every one is static const
    scope = [ln for ln in text.splitlines()
             if re.match(r"(static |const |double |int )", ln) and "(" not in ln]
    assert scope and all(ln.startswith("static const ") for ln in scope), scope


def test_the_oracles_and_the_idealisation_are_refused_in_one_line(tmp_path: Path) -> None:
    for law, needle in (("ct", "'ct' is an oracle that needs M(q) at run time"),
                        ("stddob_exact", "'stddob_exact' is an oracle that needs M(q)"),
                        ("tddob:accel=ideal", "accel='ideal' is an idealisation")):
        with pytest.raises(ConfigError, match=re.escape(needle)) as e:
            export_law(_scenario(law), tmp_path / "x")
        assert "\n" not in str(e.value)
    assert not (tmp_path / "x").exists()
    for bad in ("9lives", "Arm", "arm__law", "arm_", "int", "a-b"):
        with pytest.raises(ConfigError, match="name: expected a lower-case C identifier"):
            export_law(_scenario("pd"), tmp_path / "x", name=bad)


def test_existing_files_are_refused_unless_forced_and_an_error_leaves_none(
        tmp_path: Path) -> None:
    out = tmp_path / "law"
    m = export_law(_scenario("pd"), out, golden_steps=5)
    assert len(m["written"]) == 20
    before = (out / "tddob_law.c").read_text()
    with pytest.raises(ConfigError, match=r"tddob_law\.c exists .*--force"):
        export_law(_scenario("stddob:K=2"), out, golden_steps=5)
    assert (out / "tddob_law.c").read_text() == before  # untouched
    export_law(_scenario("stddob:K=2"), out, golden_steps=5, force=True)
    assert (out / "tddob_law.c").read_text() != before
    # a write that fails half-way (a folder where a file goes) removes what it created
    fresh = tmp_path / "fresh"
    (fresh / "other_law_controller" / "README.md").mkdir(parents=True)
    with pytest.raises(IsADirectoryError):
        export_law(_scenario("pd"), fresh, name="other_law", golden_steps=5, force=True)
    left = sorted(p.relative_to(fresh).as_posix() for p in fresh.rglob("*") if p.is_file())
    assert left == [], left


def test_the_yaml_follows_ros2_controls_per_joint_map(tmp_path: Path) -> None:
    yaml = pytest.importorskip("yaml")
    m = export_law(_scenario("stddob:K=2,D=10"), tmp_path, golden_steps=5)
    doc = yaml.safe_load((tmp_path / "tddob_law.yaml").read_text())
    assert doc["controller_manager"]["ros__parameters"]["update_rate"] == 1000
    assert doc["controller_manager"]["ros__parameters"]["tddob_law_controller"]["type"] == \
        "tddob_law_controller/Controller"
    p = doc["tddob_law_controller"]["ros__parameters"]
    assert p["joints"] == ["joint1", "joint2"] == m["joint_names"]  # from the URDF
    assert p["command_interface"] == "effort"
    assert p["state_interfaces"] == ["position", "velocity"]
    assert p["sampling_time"] == 0.001 and p["law"] == "stddob"
    assert set(p["gains"]) == {"joint1", "joint2"}
    g = p["gains"]["joint1"]
    assert (g["kp"], g["kd"], g["k"], g["d"]) == (80.0, 40.0, 2.0, 10.0)
    assert g["tau_limit"] == 150.0 and g["plant_tau_limit"] == 1000.0
    assert g["mhat_row"] == [1.2, 0.4] or np.allclose(g["mhat_row"], [1.2, 0.4], rtol=1e-15)
    sensor = export_law(_scenario("tddob:accel=sensor"), tmp_path / "s", golden_steps=5)
    doc = yaml.safe_load((tmp_path / "s" / "tddob_law.yaml").read_text())
    assert sensor["uses_acceleration"]
    assert doc["tddob_law_controller"]["ros__parameters"]["state_interfaces"] == [
        "position", "velocity", "acceleration"]


def test_the_ros2_package_and_its_core(tmp_path: Path, cc: str, cxx: str) -> None:
    out = tmp_path / "out"
    export_law(_scenario("stddob:K=2,D=10"), out, name="arm_law", golden_steps=300)
    pkg = out / "arm_law_controller"
    for f in ("package.xml", "CMakeLists.txt", "arm_law_controller.xml", "README.md",
              "src/controller.cpp", "include/arm_law_controller/controller.hpp",
              "include/arm_law_controller/core.hpp", "test/stub_interfaces.hpp"):
        assert (pkg / f).is_file(), f
    readme = (pkg / "README.md").read_text()
    assert "Not built by tddob" in readme and "never been compiled" in readme
    cpp = (pkg / "src" / "controller.cpp").read_text()
    assert "update(" in cpp and "new " not in cpp.split("Controller::update(")[1]
    assert '"joint1/effort"' not in cpp  # names come from the law, not hard-coded twice
    xml = (pkg / "arm_law_controller.xml").read_text()
    assert 'base_class_type="controller_interface::ControllerInterface"' in xml
    core = run_core_test(out, "arm_law", cxx=cxx)
    assert core["passed"] and core["rows"] == core["compared"] == 300, core
    assert core["max_rel_tau"] <= 1e-9, core


@pytest.mark.timeout(300)
def test_a_panda_export(tmp_path: Path, cc: str, cxx: str) -> None:
    """The accelerometer law on the 7-joint Panda (its fingers locked): strict C99, the
    golden replay, the core with acceleration interfaces, the C in the loop."""
    scenario = {"robot": "panda", "controller": "tddob:accel=sensor", "mhat_scale": 0.3,
                "duration": 0.1, "controller_tau_limit": 5.0}
    m = export_law(scenario, tmp_path, golden_steps=100)
    assert m["nv"] == 7 and m["uses_acceleration"] and m["golden"]["saturated_rows"] > 0
    assert check_strict(tmp_path) > 0
    golden = run_golden(tmp_path)
    assert golden["passed"], golden
    core = run_core_test(tmp_path, cxx=cxx)
    assert core["passed"] and core["compared"] == 100, core
    sil = compare_sil(scenario, tmp_path)
    assert sil["rows"] == 101 and sil["saturated_rows"] > 0
    assert sil["max_abs_q"] <= 1e-12, sil


def test_without_a_compiler_one_line(monkeypatch: pytest.MonkeyPatch, tmp_path: Path,
                                     capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setenv("PATH", str(tmp_path))
    with pytest.raises(DependencyMissingError, match=r"^compiler: no C compiler found "
                       r"\(looked for \$CC, gcc and cc on PATH\)"):
        find_compiler()
    code = main(["export", "two_link", "--duration", "0.01", "--out", str(tmp_path / "o"),
                 "--verify"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "no C compiler found" in err


def test_cli_json_and_scenario_file(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                    cc: str) -> None:
    s = Scenario.from_dict(_scenario("stddob:K=2,D=10", duration=0.1))
    s.save(tmp_path / "run.json")
    code = main(["export", "--scenario", str(tmp_path / "run.json"), "--out",
                 str(tmp_path / "o"), "--golden-steps", "50", "--verify", "--json",
                 "--plot", str(tmp_path / "sil.png")])
    out = json.loads(capsys.readouterr().out)
    assert code == 0
    assert out["label"] == "stddob:K=2,D=10" and out["nv"] == 2 and out["golden"]["rows"] == 50
    assert out["verify"]["golden"]["passed"] and out["verify"]["sil"]["max_abs_q"] <= 1e-12
    assert out["verify"]["core"]["passed"]
    assert (tmp_path / "sil.png").stat().st_size > 10_000
    code = main(["export", "two_link", "--out", str(tmp_path / "r"), "--plot", "x.png"])
    assert code == 2 and "--plot: draws the software-in-the-loop run of --verify" in \
        capsys.readouterr().err
    assert not (tmp_path / "r").exists()
    assert out["tau_limit"] == [150.0, 150.0]
    manifest = json.loads((tmp_path / "o" / "tddob_law_export.json").read_text())
    assert manifest["scenario"] == s.to_dict()
    code = main(["export", "two_link", "--scenario", str(tmp_path / "run.json"), "--out",
                 str(tmp_path / "p")])
    err = capsys.readouterr().err
    assert code == 2 and "--scenario: the scenario file describes the whole run; got robot" \
        in err
    code = main(["export", "two_link", "--controller", "ct", "--out", str(tmp_path / "q")])
    assert code == 2 and "is an oracle" in capsys.readouterr().err
    code = main(["export", "--out", str(tmp_path / "q")])
    assert code == 2 and "robot: expected a catalog name or a URDF path (or --scenario FILE)" \
        in capsys.readouterr().err
    code = main(["export", "--scenario", str(tmp_path / "none.json"), "--out",
                 str(tmp_path / "q")])
    assert code == 2 and "no such scenario file" in capsys.readouterr().err
    assert not (tmp_path / "q").exists()
