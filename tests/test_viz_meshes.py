"""Every mesh file opened for drawing is resolved once, symlinks followed, in the robot folders.

The load-time checks (tests/test_urdf_check.py) are lexical: a ``meshes/link.stl`` that is a
symlink to a file two folders up passes them. These tests check the drawing side: Pinocchio's
geometry builder, coal/assimp and trimesh only ever get resolved paths inside the URDF's folder
or a package dir, and a symlink out is a one-line MeshPathError naming the mesh.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from tddob import errors as E
from tddob.model.robot import Robot

pytest.importorskip("trimesh")
from tddob.viz._geometry import _rooted_resolver, load_visuals, visual_model  # noqa: E402

_STL = """solid t
facet normal 0 0 1
outer loop
vertex 0 0 0
vertex 0.1 0 0
vertex 0 0.1 0
endloop
endfacet
endsolid t
"""


def _urdf(mesh: str) -> str:
    return f"""<robot name="m">
  <link name="base"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="10" velocity="1"/></joint>
  <link name="l1">
    <inertial><mass value="1"/><inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/>
    </inertial>
    <visual><geometry><mesh filename="{mesh}"/></geometry></visual>
  </link>
</robot>
"""


@pytest.fixture
def tree(tmp_path: Path) -> Path:
    """tmp/robot/{r.urdf, meshes/ok.stl}, tmp/share/pkg/meshes/p.stl, tmp/secret/outside.stl."""
    (tmp_path / "robot" / "meshes").mkdir(parents=True)
    (tmp_path / "robot" / "meshes" / "ok.stl").write_text(_STL)
    (tmp_path / "share" / "pkg" / "meshes").mkdir(parents=True)
    (tmp_path / "share" / "pkg" / "meshes" / "p.stl").write_text(_STL)
    (tmp_path / "secret").mkdir()
    (tmp_path / "secret" / "outside.stl").write_text(_STL)
    return tmp_path


def _robot(tree: Path, mesh: str, package_dirs: list[Path] | None = None) -> Robot:
    p = tree / "robot" / "r.urdf"
    p.write_text(_urdf(mesh))
    return Robot.from_urdf(p, package_dirs=package_dirs)


def test_mesh_inside_is_read_by_its_resolved_path(tree: Path) -> None:
    robot = _robot(tree, "meshes/ok.stl")
    gm = visual_model(robot)
    paths = {str(g.meshPath) for g in gm.geometryObjects}
    assert paths == {os.path.realpath(tree / "robot" / "meshes" / "ok.stl")}
    (vis,) = load_visuals(robot, gm)
    assert vis.n_faces == 1
    pkg = _robot(tree, "package://pkg/meshes/p.stl", package_dirs=[tree / "share"])
    assert load_visuals(pkg)[0].source == os.path.realpath(tree / "share/pkg/meshes/p.stl")


def test_symlinked_mesh_file_out_of_the_folder_is_refused(tree: Path) -> None:
    (tree / "robot" / "meshes" / "link.stl").symlink_to(tree / "secret" / "outside.stl")
    robot = _robot(tree, "meshes/link.stl")  # the lexical check at load time passes
    with pytest.raises(E.MeshPathError, match="symlink") as info:
        visual_model(robot)
    msg = str(info.value)
    assert "link.stl" in msg and "r.urdf" in msg and "\n" not in msg


def test_symlinked_mesh_folder_out_of_the_folder_is_refused(tree: Path) -> None:
    (tree / "robot" / "evil").symlink_to(tree / "secret")
    with pytest.raises(E.MeshPathError, match="symlink"):
        visual_model(_robot(tree, "evil/outside.stl"))


def test_symlink_to_etc_passwd_is_refused(tree: Path) -> None:
    (tree / "robot" / "meshes" / "pw.stl").symlink_to("/etc/passwd")
    with pytest.raises(E.MeshPathError, match="pw.stl"):
        visual_model(_robot(tree, "meshes/pw.stl"))


def test_symlinked_package_escape_is_refused(tree: Path) -> None:
    (tree / "share" / "pkg" / "up").symlink_to(tree / "secret")
    robot = _robot(tree, "package://pkg/up/outside.stl", package_dirs=[tree / "share"])
    with pytest.raises(E.MeshPathError, match="symlink"):
        visual_model(robot)


@pytest.mark.parametrize("ref", ["../secret/outside.stl", "meshes/../../secret/outside.stl",
                                 "package://pkg/../../secret/outside.stl", "/etc/passwd",
                                 "file:///etc/passwd"])
def test_lexical_escapes_are_refused_at_load(tree: Path, ref: str) -> None:
    with pytest.raises(E.MeshPathError):
        _robot(tree, ref, package_dirs=[tree / "share"])


def test_a_symlink_inside_the_folder_is_fine(tree: Path) -> None:
    (tree / "robot" / "meshes" / "alias.stl").symlink_to(tree / "robot" / "meshes" / "ok.stl")
    assert load_visuals(_robot(tree, "meshes/alias.stl"))[0].n_faces == 1


def test_a_geometry_model_with_a_foreign_mesh_path_is_refused(tree: Path) -> None:
    robot = _robot(tree, "meshes/ok.stl")
    gm = visual_model(robot)
    gm.geometryObjects[0].meshPath = str(tree / "secret" / "outside.stl")
    with pytest.raises(E.MeshPathError, match="outside"):
        load_visuals(robot, gm)


def test_textures_resolve_inside_the_robot_folders_only(tree: Path) -> None:
    (tree / "robot" / "meshes" / "tex.png").write_bytes(b"png")
    (tree / "robot" / "meshes" / "leak.png").symlink_to(tree / "secret" / "outside.stl")
    mesh = str(tree / "robot" / "meshes" / "ok.stl")
    r = _rooted_resolver(mesh, (os.path.realpath(tree / "robot"),))
    assert r.get("tex.png") == b"png"
    for name in ("../../secret/outside.stl", "leak.png", "/etc/passwd"):
        with pytest.raises((ValueError, FileNotFoundError)):
            r.get(name)


def test_cli_viz_refuses_a_symlinked_mesh_in_one_line(tree: Path) -> None:
    (tree / "robot" / "meshes" / "link.stl").symlink_to(tree / "secret" / "outside.stl")
    p = tree / "robot" / "r.urdf"
    p.write_text(_urdf("meshes/link.stl"))
    out = tree / "page.html"
    r = subprocess.run([sys.executable, "-m", "tddob", "viz", str(p), "--out", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "link.stl" in r.stderr
    assert not out.exists()


def test_a_mesh_outside_the_folders_is_named_by_its_whole_path(tmp_path) -> None:
    from tddob.errors import MeshPathError
    from tddob.viz._geometry import _allowed_mesh

    far = str(tmp_path / ("a_long_folder_name_" * 8) / "meshes" / "link.stl")
    with pytest.raises(MeshPathError) as e:
        _allowed_mesh(far, (str(tmp_path / "robot"),), "arm.urdf")
    assert repr(far) in str(e.value) and "..." not in str(e.value)
