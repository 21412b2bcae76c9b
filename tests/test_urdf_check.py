"""URDF input hardening: the hostile corpus, file handling, entities, mesh paths, catalog.

The corpus (tests/data/hostile_urdf/, made by tests/data/make_hostile_urdf.py and
committed) lists in expected.json the exact URDFError subclass each file must raise, a
substring of the message (the element it names), or null when the file must load.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import tddob.errors as E
from tddob.model import catalog
from tddob.model.robot import Robot
from tddob.model.urdf_check import (
    MAX_DOF,
    MAX_LINKS,
    MAX_URDF_BYTES,
    UrdfSource,
    check_model,
    check_urdf,
    read_urdf,
    resolve_mesh_path,
)

pytestmark = pytest.mark.timeout(30)

CORPUS = Path(__file__).parent / "data" / "hostile_urdf"
EXPECTED = json.loads((CORPUS / "expected.json").read_text())
BAD = sorted(f for f, e in EXPECTED.items() if e["error"])
GOOD = sorted(f for f, e in EXPECTED.items() if not e["error"])


def _load(path, **kw):
    return Robot.from_urdf(path, **kw)


def _spd(M: np.ndarray) -> bool:
    if not np.all(np.isfinite(M)) or not np.allclose(M, M.T, atol=1e-12):
        return False
    try:
        np.linalg.cholesky(M)
    except np.linalg.LinAlgError:
        return False
    return True


def _arm(n: int, *, movable: int | None = None, mass: str = "1") -> str:
    """A chain of n links; the first ``movable`` joints revolute, the rest fixed."""
    movable = n - 1 if movable is None else movable
    parts = ['<robot name="chain"><link name="l0"/>']
    for i in range(1, n):
        kind = "revolute" if i <= movable else "fixed"
        parts.append(
            f'<joint name="j{i}" type="{kind}"><parent link="l{i - 1}"/><child link="l{i}"/>'
            '<origin xyz="0 0 0.1"/><axis xyz="0 1 0"/>'
            '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint>'
            f'<link name="l{i}"><inertial><origin xyz="0 0 0.05"/><mass value="{mass}"/>'
            '<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>'
            "</inertial></link>")
    parts.append("</robot>")
    return "".join(parts)


# --------------------------------------------------------------------------- corpus
def test_corpus_is_large_and_covers_every_issue2_class():
    assert len(EXPECTED) >= 50
    classes = {e["error"] for e in EXPECTED.values()}
    for cls in ("URDFParseError", "URDFStructureError", "NoMovableJointError",
                "FloatingBaseError", "MimicJointError", "SingularMassMatrixError",
                "InertialError", "MeshPathError"):
        assert cls in classes


@pytest.mark.parametrize("fname", BAD)
def test_hostile_urdf_raises_its_own_error(fname):
    exp = EXPECTED[fname]
    cls = getattr(E, exp["error"])
    with pytest.raises(E.URDFError) as info:
        _load(CORPUS / fname, locked_joints=exp["locked"])
    err = info.value
    assert type(err) is cls, f"{fname}: {type(err).__name__}: {err}"
    msg = str(err)
    assert "\n" not in msg and len(msg) < 400
    assert fname in msg  # names the file
    assert exp["match"] in msg  # names the element
    assert "root:x:0:0" not in msg and "root:" not in msg  # /etc/passwd never expanded


@pytest.mark.parametrize("fname", GOOD)
def test_harmless_oddities_load_with_spd_mass_matrix(fname):
    robot = _load(CORPUS / fname, locked_joints=EXPECTED[fname]["locked"])
    rng = np.random.default_rng(1)
    for _ in range(3):
        assert _spd(robot.mass_matrix(robot.random_configuration(rng)))


def test_pinocchio_alone_would_silently_drop_an_unparsable_mass():
    # the reason the checks mirror urdfdom's number grammar: the corpus file
    # mass_padded.urdf has value=" 5 "; urdfdom drops that <inertial> and Pinocchio
    # builds a lighter arm without complaint (independent check of the hazard)
    import pinocchio as pin

    xml = (CORPUS / "mass_padded.urdf").read_text()
    model = pin.buildModelFromXML(xml)
    assert sum(Y.mass for Y in model.inertias) == pytest.approx(1.0)  # l1 only, not 1 + 5
    with pytest.raises(E.InertialError):
        Robot.from_urdf(xml)


# ------------------------------------------------------------------ issue 2, one by one
@pytest.mark.parametrize("fname, cls", [
    ("xml_truncated_mid_tag.urdf", E.URDFParseError),
    ("joint_no_movable_all_fixed.urdf", E.NoMovableJointError),
    ("joint_floating_root.urdf", E.FloatingBaseError),
    ("joint_planar_root.urdf", E.FloatingBaseError),
    ("joint_mimic_below.urdf", E.MimicJointError),
    ("singular_massless_tip.urdf", E.SingularMassMatrixError),
    ("singular_point_mass_on_axis.urdf", E.SingularMassMatrixError),
    ("mass_nan.urdf", E.InertialError),
    ("mass_negative.urdf", E.InertialError),
    ("inertia_negative_eigenvalue.urdf", E.InertialError),
    ("inertia_triangle_violation.urdf", E.InertialError),
])
def test_issue2_bad_urdf_classes(fname, cls):
    with pytest.raises(cls):
        _load(CORPUS / fname)


def test_missing_file_is_its_own_class(tmp_path):
    with pytest.raises(E.URDFNotFoundError, match="no such URDF file"):
        _load(tmp_path / "nope.urdf")
    with pytest.raises(FileNotFoundError):  # also the built-in it refines
        _load(tmp_path / "nope.urdf")


def test_mimic_is_accepted_when_locked():
    robot = _load(CORPUS / "joint_mimic.urdf", locked_joints=["j2"])
    assert robot.joint_names == ["j1"]


# --------------------------------------------------------------------------- files
def test_oversized_file_is_refused_without_reading(tmp_path):
    big = tmp_path / "big.urdf"
    with open(big, "wb") as f:
        f.truncate(MAX_URDF_BYTES + 1)  # sparse: refused on its size alone
    with pytest.raises(E.URDFParseError, match="limit"):
        read_urdf(big)


def test_oversized_text_is_refused():
    xml = "<robot name='x'>" + " " * MAX_URDF_BYTES + "</robot>"
    with pytest.raises(E.URDFParseError, match="limit"):
        Robot.from_urdf(xml)


def test_too_many_links_is_refused(tmp_path):
    p = tmp_path / "many.urdf"
    p.write_text(_arm(MAX_LINKS + 2, movable=3))
    with pytest.raises(E.URDFStructureError, match="over the"):
        _load(p)


def test_too_many_dof_is_refused():
    with pytest.raises(E.URDFStructureError, match="movable joints"):
        Robot.from_urdf(_arm(MAX_DOF + 2))


def test_long_chain_below_the_limits_loads():
    robot = Robot.from_urdf(_arm(1000, movable=30))
    assert robot.nv == 30


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs here")
def test_fifo_is_refused_without_blocking(tmp_path):
    fifo = tmp_path / "pipe.urdf"
    os.mkfifo(fifo)
    with pytest.raises(E.URDFNotFoundError, match="regular file"):
        read_urdf(fifo)


@pytest.mark.parametrize("bad", ["dir", "nul", "long", "device"])
def test_unreadable_paths_stay_in_the_error_tree(tmp_path, bad):
    path = {"dir": tmp_path, "nul": str(tmp_path / "a\x00b.urdf"),
            "long": str(tmp_path / ("x" * 5000)), "device": "/dev/zero"}[bad]
    if bad == "device" and not Path("/dev/zero").exists():
        pytest.skip("no /dev/zero")
    with pytest.raises(E.URDFNotFoundError):
        read_urdf(path)


def test_wrong_argument_type_is_a_config_error():
    with pytest.raises(E.ConfigError):
        Robot.from_urdf(123)  # type: ignore[arg-type]
    with pytest.raises(E.ConfigError):
        read_urdf(b"not xml")


def test_text_and_bytes_inputs():
    xml = (CORPUS / "ok_baseline.urdf").read_text()
    assert Robot.from_urdf(xml).nv == 2
    assert read_urdf(xml.encode()).label == "<string>"


# --------------------------------------------------------------------------- entities
def _xxe(target: Path) -> str:
    return textwrap.dedent(f"""\
        <?xml version="1.0"?>
        <!DOCTYPE robot [<!ENTITY x SYSTEM "file://{target}">]>
        <robot name="&x;"><link name="base"/>
        <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
        <axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
        <link name="l1"><inertial><origin xyz="0 0 0.1"/><mass value="1"/>
        <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
        </link></robot>
        """)


def test_external_entity_is_refused_and_never_expanded(tmp_path):
    secret = tmp_path / "secret.txt"
    secret.write_text("TOKEN-7d2e")
    p = tmp_path / "xxe.urdf"
    p.write_text(_xxe(secret))
    with pytest.raises(E.URDFParseError, match="DOCTYPE") as info:
        _load(p)
    assert "TOKEN-7d2e" not in str(info.value)


@pytest.mark.parametrize("where", ["attribute", "text"])
def test_parser_never_expands_entities_even_past_the_doctype_guard(tmp_path, where):
    # bypass read_urdf's refusal and hand the DOCTYPE straight to the parser stage
    import lxml.etree as etree

    from tddob.model.urdf_check import _parse_xml

    secret = tmp_path / "secret.txt"
    secret.write_text("TOKEN-7d2e")
    xml = _xxe(secret)
    if where == "text":
        xml = xml.replace('name="&x;">', 'name="r">&x;')
    src = UrdfSource(xml=xml, path=None, label="<string>")
    try:
        root = _parse_xml(src)
    except E.URDFParseError as e:  # lxml refuses an external entity in an attribute
        assert "TOKEN-7d2e" not in str(e)
    else:
        assert b"TOKEN-7d2e" not in etree.tostring(root)
        assert "TOKEN-7d2e" not in "".join(root.itertext())


def test_lxml_is_never_asked_to_load_dtds_or_resolve_entities(monkeypatch):
    import lxml.etree as etree

    seen: list[dict] = []
    real = etree.XMLParser

    def spy(*args, **kw):
        seen.append(kw)
        return real(*args, **kw)

    monkeypatch.setattr(etree, "XMLParser", spy)
    _load(CORPUS / "ok_baseline.urdf")
    assert seen, "the checks must build their own parser"
    for kw in seen:
        assert kw.get("load_dtd") is False and kw.get("resolve_entities") is False
        assert kw.get("no_network") is True and not kw.get("huge_tree")


def test_loading_the_corpus_opens_only_corpus_files():
    """Every Python-level open (os.open and open() both raise the 'open' audit event)."""
    import lxml.etree  # noqa: F401  (imports happen before the hook records)
    import pinocchio  # noqa: F401

    opened: list[str] = []
    recording = [True]

    def hook(event, args):
        if event == "open" and recording[0] and isinstance(args[0], (str, bytes, os.PathLike)):
            opened.append(os.fsdecode(args[0]))

    sys.addaudithook(hook)  # cannot be removed: it is switched off below
    try:
        for fname, exp in EXPECTED.items():
            try:
                _load(CORPUS / fname, locked_joints=exp["locked"])
            except E.URDFError:
                pass
    finally:
        recording[0] = False
    root = str(CORPUS.resolve())
    outside = [p for p in opened if not os.path.abspath(p).startswith(root)
               and not p.endswith((".py", ".pyc", ".so"))]
    assert not outside, outside[:5]


@pytest.mark.skipif(shutil.which("strace") is None, reason="strace not installed")
def test_no_file_outside_the_corpus_is_opened_at_the_os_level(tmp_path):
    """strace sees C-level opens too (libxml2, urdfdom); after a marker none may leave."""
    script = tmp_path / "run.py"
    script.write_text(textwrap.dedent(f"""
        import json, os, warnings
        from pathlib import Path
        warnings.simplefilter("ignore")  # showing a warning reads this script's source
        import lxml.etree, pinocchio, numpy, tddob.errors as E
        from tddob.model.robot import Robot
        corpus = Path({str(CORPUS)!r})
        exp = json.loads((corpus / "expected.json").read_text())
        Robot.from_urdf(corpus / "ok_baseline.urdf")  # warm every lazy import
        try:
            os.open("/nonexistent-tddob-marker", os.O_RDONLY)
        except OSError:
            pass
        for f, e in exp.items():
            try:
                Robot.from_urdf(corpus / f, locked_joints=e["locked"])
            except E.URDFError:
                pass
        """))
    log = tmp_path / "trace"
    p = subprocess.run(["strace", "-f", "-qq", "-e", "trace=open,openat,openat2", "-o", str(log),
                        sys.executable, str(script)], capture_output=True, text=True,
                       timeout=120)
    if p.returncode != 0 and "ptrace" in (p.stderr or ""):
        pytest.skip("ptrace not permitted here")
    assert p.returncode == 0, p.stderr[-2000:]
    lines = log.read_text().splitlines()
    start = next(i for i, ln in enumerate(lines) if "nonexistent-tddob-marker" in ln)
    prefixes = (str(CORPUS.resolve()), sys.prefix, sys.base_prefix, "/proc/self", "/dev/")
    bad = []
    for ln in lines[start + 1:]:
        if '"' not in ln:
            continue
        path = ln.split('"')[1]
        if not os.path.abspath(path).startswith(prefixes):
            bad.append(ln)
    assert not bad, bad[:5]
    assert not any('"/etc/passwd"' in ln or '"/etc/shadow"' in ln for ln in lines[start:])


# --------------------------------------------------------------------------- check_model
def test_check_model_catches_a_parser_disagreement():
    import dataclasses

    import pinocchio as pin

    src = read_urdf(CORPUS / "ok_baseline.urdf")
    summary = check_urdf(src)
    model = pin.buildModelFromXML(src.xml)
    check_model(model, src, summary)  # agrees
    with pytest.raises(E.URDFParseError, match="total mass"):
        check_model(model, src, dataclasses.replace(summary, total_mass=summary.total_mass + 5))
    with pytest.raises(E.URDFParseError, match="movable joints"):
        check_model(model, src, dataclasses.replace(summary, movable_joints=("j1",)))


# --------------------------------------------------------------------------- meshes
@pytest.fixture
def tree(tmp_path):
    """urdf_dir/robot.urdf with meshes/, a package dir share/pkg/, and an outside file."""
    urdf_dir = tmp_path / "robot"
    (urdf_dir / "meshes").mkdir(parents=True)
    (urdf_dir / "meshes" / "a.stl").write_text("solid a")
    share = tmp_path / "share"
    (share / "pkg" / "meshes").mkdir(parents=True)
    (share / "pkg" / "meshes" / "b.stl").write_text("solid b")
    (tmp_path / "outside.stl").write_text("secret")
    return urdf_dir, share, tmp_path


def test_resolve_mesh_path_allowed(tree):
    urdf_dir, share, _ = tree
    assert resolve_mesh_path("meshes/a.stl", urdf_dir, []) == (urdf_dir / "meshes/a.stl").resolve()
    assert resolve_mesh_path("package://pkg/meshes/b.stl", urdf_dir, [share]).name == "b.stl"
    # a package dir that is the package itself (ROS_PACKAGE_PATH style)
    assert resolve_mesh_path("package://pkg/meshes/b.stl", None, [share / "pkg"]).name == "b.stl"
    absolute = str((urdf_dir / "meshes" / "a.stl").resolve())
    assert resolve_mesh_path(absolute, urdf_dir, []).name == "a.stl"
    assert resolve_mesh_path("file://" + absolute, urdf_dir, []).name == "a.stl"
    # '..' that stays inside an allowed root is fine
    assert resolve_mesh_path("meshes/../meshes/a.stl", urdf_dir, []).name == "a.stl"


@pytest.mark.parametrize("ref", [
    "../outside.stl", "meshes/../../outside.stl", "package://pkg/../../outside.stl",
    "package://../outside.stl", "package://pkg/../../../../../../etc/passwd", "/etc/passwd",
    "file:///etc/passwd", "http://evil.example/a.stl", "ftp://x/a.stl", "", "package://pkg",
])
def test_resolve_mesh_path_refuses_escapes(tree, ref):
    urdf_dir, share, _ = tree
    with pytest.raises(E.MeshPathError) as info:
        resolve_mesh_path(ref, urdf_dir, [share])
    assert not isinstance(info.value, E.MeshNotFoundError)
    assert "\n" not in str(info.value)


def test_resolve_mesh_path_refuses_symlink_escape(tree):
    urdf_dir, share, tmp = tree
    (urdf_dir / "meshes" / "evil.stl").symlink_to(tmp / "outside.stl")
    (share / "pkg" / "link").symlink_to(tmp)
    with pytest.raises(E.MeshPathError, match="symlink"):
        resolve_mesh_path("meshes/evil.stl", urdf_dir, [])
    with pytest.raises(E.MeshPathError, match="symlink"):
        resolve_mesh_path("package://pkg/link/outside.stl", None, [share])


def test_resolve_mesh_path_missing_file(tree):
    urdf_dir, share, _ = tree
    with pytest.raises(E.MeshNotFoundError, match="not found"):
        resolve_mesh_path("meshes/none.stl", urdf_dir, [])
    with pytest.raises(E.MeshNotFoundError):
        resolve_mesh_path("package://pkg/meshes/b.stl", urdf_dir, [])  # no package dir


def test_mesh_check_at_load_honours_package_dirs(tmp_path):
    xml = (CORPUS / "ok_baseline.urdf").read_text().replace(
        "<link name=\"tool\">", "<link name=\"tool\"><visual><geometry><mesh filename="
        "\"../meshes/t.stl\"/></geometry></visual>")
    pkg = tmp_path / "pkg"
    (pkg / "urdf").mkdir(parents=True)
    p = pkg / "urdf" / "r.urdf"
    p.write_text(xml)
    with pytest.raises(E.MeshPathError):
        _load(p)  # outside the URDF's folder, no package dir
    assert _load(p, package_dirs=[pkg]).nv == 2  # inside the package: allowed
    # text input: relative paths cannot be resolved but are not escapes
    assert Robot.from_urdf(xml.replace("../meshes", "meshes")).nv == 2


# --------------------------------------------------------------------------- catalog
@pytest.mark.parametrize("name", catalog.robot_names())
def test_catalog_arms_still_load(name):
    robot = Robot.from_name(name)
    assert robot.nv >= 1
    assert _spd(robot.mass_matrix(robot.random_configuration(np.random.default_rng(0))))


@pytest.mark.parametrize("fname", ["axis_huge.urdf", "joint_origin_huge.urdf",
                                   "mass_overflow.urdf", "inertia_negative_eigenvalue.urdf",
                                   "inertia_indefinite_offdiag.urdf"])
def test_hostile_numbers_give_the_one_line_refusal_and_nothing_else_on_stderr(fname):
    """No numpy RuntimeWarning (overflow in a norm, a product) before the refusal: the
    command's whole stderr is the one line."""
    path = CORPUS / fname
    p = subprocess.run([sys.executable, "-m", "tddob", "inspect", str(path), "--samples", "4"],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2, p.stderr
    assert p.stderr.count("\n") == 1 and p.stderr.startswith("tddob: error: "), p.stderr
    assert EXPECTED[fname]["match"] in p.stderr
