"""tddob.model.load.load_robot: the one name-or-path loader with package folders and locks."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tddob.errors import ConfigError, UnknownNameError
from tddob.model.load import load_robot, looks_like_path
from tddob.model.robot import Robot


def test_name_and_path_give_the_same_arm() -> None:
    by_name = load_robot("two_link")
    by_path = load_robot(str(by_name.source.path))
    assert by_name.nv == by_path.nv == 2
    assert by_name.joint_names == by_path.joint_names
    assert looks_like_path("robots/x.urdf") and not looks_like_path("two_link")


def test_unknown_name_lists_the_closest() -> None:
    with pytest.raises(UnknownNameError, match="closest first\\): two_link"):
        load_robot("two_lnk")


def test_cache_returns_the_same_object_only_when_asked() -> None:
    a = load_robot("two_link", cache=True)
    assert load_robot("two_link", cache=True) is a
    assert load_robot("two_link") is not a


@pytest.mark.slow
def test_locks_add_to_a_catalog_arms_own_and_unknown_ones_are_named() -> None:
    panda = Robot.from_name("panda")
    assert panda.nv == 7
    fewer = load_robot("panda", locked_joints=["panda_joint7"])
    assert fewer.nv == 6  # the fingers stay locked
    assert set(panda.locked_joints) < set(fewer.locked_joints)
    with pytest.raises(UnknownNameError) as e:
        load_robot("panda", locked_joints=["nojoint"])
    msg = str(e.value)
    assert "'nojoint'" in msg and "mimic" not in msg and "\n" not in msg


# ------------------------------------------------- any arm in one line (issue 22 item 4)
def _erd(rel: str) -> str:
    from tddob.model import catalog

    return str(catalog.erd_robots_dir() / rel)


PANDA = "panda_description/urdf/panda.urdf"
BAXTER = "baxter_description/urdf/baxter.urdf"
GO1 = "go1_description/urdf/go1.urdf"


def _projected(robot: Robot, q_full, v_full, G):
    """The oracle: the same URDF without mimic (followers as free joints), M and h
    projected onto the primaries by v_full = G v (the mimic constraint, independently)."""
    import pinocchio as pin

    full = pin.buildModelFromXML(robot.source.xml)
    data = full.createData()
    M = pin.crba(full, data, q_full)
    M = np.triu(M) + np.triu(M, 1).T
    h = pin.nonLinearEffects(full, data, q_full, v_full)
    return G.T @ M @ G, G.T @ h


def test_panda_by_path_loads_with_its_mimic_fingers_and_their_dynamics_are_the_projection():
    robot = load_robot(_erd(PANDA))
    assert robot.nv == 8 and robot.mimic_joints == {"panda_finger_joint2": "panda_finger_joint1"}
    assert robot.joint_names[-1] == "panda_finger_joint1"  # the follower is no control input
    assert "panda_finger_joint2" not in robot.joint_names
    rng = np.random.default_rng(3)
    q, v = robot.random_configuration(rng), rng.normal(size=8)
    # the full model's joints: 7 arm, finger1, finger2 = finger1 (multiplier 1, offset 0)
    G = np.zeros((9, 8))
    G[:8, :8] = np.eye(8)
    G[8, 7] = 1.0
    M_ref, h_ref = _projected(robot, G @ q, G @ v, G)
    assert np.allclose(robot.mass_matrix(q), M_ref, atol=1e-12)
    assert np.allclose(robot.nonlinear_effects(q, v), h_ref, atol=1e-10)
    tau = rng.normal(size=8)
    a = robot.forward_dynamics(q, v, tau)  # no ABA with mimic joints: CRBA and a solve
    assert np.allclose(robot.inverse_dynamics(q, v, a), tau, atol=1e-9)


@pytest.mark.slow
def test_an_arm_with_mimic_joints_runs_on_every_loop_strategy():
    from tddob import _kernel
    from tddob.scenario import Scenario

    finals = []
    loops = ("reference", "fused") + (("kernel",) if _kernel.load()[0] is not None else ())
    for loop in loops:
        s = Scenario(_erd(PANDA), controller="pd", duration=0.02, loop=loop)
        r = s.run()
        assert r.success, r.message
        assert r.metadata["loop"] == loop
        finals.append(r.theta[-1])
    for final in finals[1:]:
        assert np.allclose(finals[0], final, atol=1e-9)


def test_locking_a_mimicked_joint_locks_its_follower_where_the_mimic_puts_it():
    import pinocchio as pin

    robot = load_robot(_erd(PANDA), locked_joints=["panda_finger_joint1=0.03"])
    assert robot.nv == 7 and robot.lock_positions == {"panda_finger_joint1": 0.03}
    assert robot.locked_joints == ("panda_finger_joint1", "panda_finger_joint2")
    full = pin.buildModelFromXML(robot.source.xml)  # both fingers as free joints: oracle
    qf = pin.neutral(full)
    qf[7:9] = 0.03
    df, d = full.createData(), robot.model.createData()
    pin.framesForwardKinematics(full, df, qf)
    pin.framesForwardKinematics(robot.model, d, robot.neutral())
    for link in ("panda_leftfinger", "panda_rightfinger"):
        a = df.oMf[full.getFrameId(link)].translation
        b = d.oMf[robot.model.getFrameId(link)].translation
        assert np.allclose(a, b, atol=1e-12), link
    with pytest.raises(ConfigError, match="'panda_joint1' at 9.0 is outside its limits"):
        load_robot(_erd(PANDA), locked_joints=["panda_joint1=9"])
    with pytest.raises(ConfigError, match="JOINT=POSITION"):
        load_robot(_erd(PANDA), locked_joints=["panda_joint1=abc"])


def test_baxters_right_arm_by_its_tip_locks_the_twelve_other_joints():
    robot = load_robot(_erd(BAXTER), tip="right_hand_link")
    assert robot.joint_names == ["right_s0", "right_s1", "right_e0", "right_e1", "right_w0",
                                 "right_w1", "right_w2"]
    assert len(robot.locked_joints) == 12 and "head_pan" in robot.locked_joints
    at = load_robot(_erd(BAXTER), tip="right_hand_link", locked_joints=["left_s0=0.5"])
    assert at.lock_positions == {"left_s0": 0.5} and at.nv == 7
    with pytest.raises(UnknownNameError, match="tip: .*baxter.urdf has no link 'right_hand'; "
                       "links \\(closest first\\): right_hand_link"):
        load_robot(_erd(BAXTER), tip="right_hand")


def test_go1s_leg_loads_and_its_fixed_roots_dummy_inertia_is_only_warned_of():
    from tddob.model.urdf_check import UnphysicalInertiaWarning

    with pytest.warns(UnphysicalInertiaWarning, match="link 'base' <inertial> <inertia>: "
                      "principal moments violate the triangle inequality.*never moves"):
        robot = load_robot(_erd(GO1), tip="FR_foot")
    assert robot.joint_names == ["FR_hip_joint", "FR_thigh_joint", "FR_calf_joint"]


def test_a_moving_links_unphysical_inertia_is_still_refused(tmp_path):
    from tddob.errors import InertialError

    text = Path(_erd(GO1)).read_text()
    bad = text.replace('<link name="FR_hip">', '<link name="FR_hip_x">', 1)
    assert bad != text
    # move the dummy tensor onto a link that moves: FR_calf
    i = text.index('<link name="FR_calf">')
    j = text.index("<inertia ", i)
    k = text.index("/>", j)
    moved = text[:j] + ('<inertia ixx="1e-6" ixy="1e-6" ixz="1e-6" iyy="1e-6" iyz="1e-6" '
                        'izz="1e-6"') + text[k:]
    (tmp_path / "go1.urdf").write_text(moved)
    with pytest.raises(InertialError, match="link 'FR_calf' <inertial> <inertia>: principal "
                       "moments violate the triangle inequality"):
        load_robot(str(tmp_path / "go1.urdf"), tip="FR_foot")


def test_from_name_adds_locks_to_the_catalogs_as_the_loader_and_the_cli_do():
    a = Robot.from_name("panda", locked_joints=["panda_joint7"])
    b = load_robot("panda", locked_joints=["panda_joint7"])
    assert a.nv == b.nv == 6 and a.locked_joints == b.locked_joints
    assert {"panda_finger_joint1", "panda_finger_joint2"} <= set(a.locked_joints)


_PKG_ARM = """<robot name="pkgarm">
  <link name="base"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <link name="l1"><inertial><origin xyz="0 0 0.1"/><mass value="1"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <visual><geometry><mesh filename="package://mypkg/meshes/l1.stl"/></geometry></visual>
  </link>
</robot>
"""


def _package(root: Path) -> Path:
    pkg = root / "mypkg"
    (pkg / "meshes").mkdir(parents=True)
    (pkg / "meshes" / "l1.stl").write_text("solid x\nendsolid x\n")
    (pkg / "package.xml").write_text("<package><name>mypkg</name></package>\n")
    return pkg


def test_package_urls_resolve_through_the_urdfs_ancestors_and_ros_package_path(
        tmp_path, monkeypatch):
    from tddob.model.urdf_check import resolve_mesh_path

    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    pkg = _package(tmp_path / "ws" / "src")
    inside = pkg / "urdf" / "arm.urdf"  # the URDF inside its package
    inside.parent.mkdir()
    inside.write_text(_PKG_ARM)
    beside = tmp_path / "ws" / "src" / "other" / "arm.urdf"  # a sibling package's URDF
    beside.parent.mkdir()
    beside.write_text(_PKG_ARM)
    mesh = str((pkg / "meshes" / "l1.stl").resolve())
    for path in (inside, beside):
        robot = load_robot(str(path))
        assert str(resolve_mesh_path("package://mypkg/meshes/l1.stl", path.parent,
                                     robot.package_dirs)) == mesh
    elsewhere = tmp_path / "elsewhere" / "arm.urdf"
    elsewhere.parent.mkdir()
    elsewhere.write_text(_PKG_ARM)
    robot = load_robot(str(elsewhere))
    assert str(pkg.resolve()) not in robot.package_dirs
    monkeypatch.setenv("ROS_PACKAGE_PATH", str(tmp_path / "ws" / "src"))
    robot = load_robot(str(elsewhere))
    assert str(resolve_mesh_path("package://mypkg/meshes/l1.stl", elsewhere.parent,
                                 robot.package_dirs)) == mesh


def test_a_mesh_not_found_names_its_whole_path_and_the_flag_to_pass(tmp_path, monkeypatch,
                                                                     capsys):
    from tddob.cli import main

    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    deep = tmp_path / ("a_long_folder_name_" * 6) / "urdf" / "arm.urdf"
    deep.parent.mkdir(parents=True)
    deep.write_text(_PKG_ARM.replace("package://mypkg/meshes/l1.stl", "meshes/l1.stl"))
    assert main(["viz", str(deep), "--out", str(tmp_path / "p.html")]) == 2
    err = capsys.readouterr().err.strip()
    assert str(deep.parent / "meshes" / "l1.stl") in err and "..." not in err, err
    (tmp_path / "pkg.urdf").write_text(_PKG_ARM)
    assert main(["viz", str(tmp_path / "pkg.urdf"), "--out", str(tmp_path / "q.html")]) == 2
    err = capsys.readouterr().err.strip()
    assert "package 'mypkg' is neither an ancestor of the URDF nor in ROS_PACKAGE_PATH: add " \
        "the folder that holds it to --package-dir" in err, err
    assert "package_dirs" not in err and "\n" not in err


def test_cli_loader_messages_name_the_flags(tmp_path, capsys):
    from tddob.cli import main

    assert main(["inspect", "two_link", "--lock", "nojoint"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("tddob: error: --lock: ") and "locked_joints" not in err, err
    assert main(["inspect", "two_link", "--tip", "nolink"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("tddob: error: --tip: ") and "has no link 'nolink'" in err, err
    assert main(["inspect", _erd(BAXTER), "--tip", "right_hand_link", "--json",
                 "--samples", "4"]) == 0
    out = capsys.readouterr().out
    assert '"nv": 7' in out and "right_w2" in out


def test_locks_on_a_urdf_whose_joints_cannot_be_read_are_one_line(tmp_path, capsys):
    from tddob.cli import main
    from tddob.errors import closest_first

    assert closest_first("j", []) == []  # difflib refuses n = 0
    f = tmp_path / "nameless.urdf"
    f.write_text('<robot name="x"><link name="a"/><link name="b"/>'
                 '<joint type="fixed"><parent link="a"/><child link="b"/></joint></robot>')
    assert main(["inspect", str(f), "--lock", "J"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert "--lock: " in err and "has no joint 'J'" in err, err


def test_viz_of_a_file_that_is_no_result_and_no_urdf_says_so(tmp_path, capsys):
    from tddob.cli import main

    page = tmp_path / "page.html"
    page.write_text("<!DOCTYPE html><html><body>a page</body></html>\n")
    assert main(["viz", str(page), "--out", str(tmp_path / "x.html")]) == 2
    err = capsys.readouterr().err
    assert "is neither a Result (.npz) nor a URDF" in err and "DOCTYPE" not in err, err


def test_the_panda_by_path_ending_at_its_hand_is_the_catalog_arm():
    by_tip = load_robot(_erd(PANDA), tip="panda_hand")
    catalog_arm = load_robot("panda")
    assert by_tip.joint_names == catalog_arm.joint_names
    assert set(by_tip.locked_joints) == {"panda_finger_joint1", "panda_finger_joint2"}
    q = catalog_arm.random_configuration(np.random.default_rng(0))
    assert np.array_equal(by_tip.mass_matrix(q), catalog_arm.mass_matrix(q))
