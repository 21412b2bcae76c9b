"""tddob.viz without a browser: frames, scene content, geometry, static HTML, server, CLI."""

from __future__ import annotations

import json
import os
import re
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pinocchio as pin
import pytest

from tddob import viz
from tddob.errors import ConfigError, ShapeError
from tddob.model.robot import Robot
from tddob.viz._geometry import load_visuals, visual_model

umsgpack = pytest.importorskip("umsgpack")
pytest.importorskip("meshcat")


def _trajectory(robot: Robot, duration: float = 1.0, n: int = 1001) -> SimpleNamespace:
    t = np.linspace(0.0, duration, n)
    theta = 0.6 * np.outer(np.sin(np.pi * t / duration), np.ones(robot.nv))
    return SimpleNamespace(t=t, q=np.array([robot.configuration(x) for x in theta]))


def _decoded(pb: viz.Playback) -> list[dict]:
    return [umsgpack.unpackb(c) for c in pb.recorder.commands()]


def _animation(pb: viz.Playback) -> dict[str, dict]:
    """{path: {track name: (times, values)}} of the recorded set_animation command."""
    cmds = [c for c in _decoded(pb) if c["type"] == "set_animation"]
    assert len(cmds) == 1
    out: dict[str, dict] = {}
    for a in cmds[0]["animations"]:
        out[a["path"]] = {"fps": a["clip"]["fps"], **{
            tr["name"]: (np.array([k["time"] for k in tr["keys"]]),
                         np.array([k["value"] for k in tr["keys"]])) for tr in a["clip"]["tracks"]}}
    return out


@pytest.fixture(scope="module")
def two_link() -> Robot:
    return Robot.from_name("two_link")


@pytest.fixture(scope="module")
def panda() -> Robot:
    return Robot.from_name("panda")


# ------------------------------------------------------------------------ frames
def test_frame_indices_count_and_nearest() -> None:
    t = np.arange(0.0, 1.0 + 1e-12, 0.001)  # 1 kHz log over 1 s
    times, idx = viz.frame_indices(t, 30)
    assert len(times) == 31  # floor(1.0 * 30) + 1
    np.testing.assert_allclose(times, np.arange(31) / 30)
    assert np.all(np.abs(t[idx] - times) <= 0.0005 + 1e-12)
    # a log coarser than fps repeats samples (zero-order hold), never invents one
    times, idx = viz.frame_indices(np.array([0.0, 0.5, 1.0]), 4)
    assert len(times) == 5 and idx.tolist() == [0, 0, 1, 1, 2]


@pytest.mark.parametrize("bad", [0, -1, np.nan])
def test_frame_indices_refuses_bad_fps(bad: float) -> None:
    with pytest.raises(ConfigError, match="fps"):
        viz.frame_indices(np.linspace(0, 1, 5), bad)


def test_animate_validates_result(two_link: Robot) -> None:
    with pytest.raises(ConfigError, match="result"):
        viz.animate(two_link, object())
    r = _trajectory(two_link)
    with pytest.raises(ShapeError, match="result.q"):
        viz.animate(two_link, SimpleNamespace(t=r.t, q=r.q[:, :1]))
    with pytest.raises(ConfigError, match="non-decreasing"):
        viz.animate(two_link, SimpleNamespace(t=r.t[::-1].copy(), q=r.q))


# ------------------------------------------------------------------ scene content
def test_two_link_animation_frames_paths_and_poses(two_link: Robot) -> None:
    res = _trajectory(two_link, duration=2.0, n=2001)
    pb = viz.animate(two_link, res, fps=25)
    K = int(np.floor(2.0 * 25)) + 1
    assert pb.n_frames == K and pb.fps == 25 and pb.duration == pytest.approx(2.0)
    gm = visual_model(two_link)
    expected = {f"/meshcat/two_link/{g.name}" for g in gm.geometryObjects}
    assert set(pb.visual_paths) == expected
    anim = _animation(pb)
    assert set(anim) == expected
    for tracks in anim.values():
        assert tracks["fps"] == 25
        for name in (".position", ".quaternion"):
            frames, _ = tracks[name]
            np.testing.assert_array_equal(frames, np.arange(K))
    # Independent derivation (planar geometry, not Pinocchio): the sphere of link 2 sits
    # at the tip, x = l1 cos q1 + l2 cos(q1 + q2), z = l1 sin q1 + l2 sin(q1 + q2), y = 0
    # (joint axes along -y, q1 from the horizontal, l1 = l2 = 0.4 m).
    _, pos = anim["/meshcat/two_link/link2_1"][".position"]
    q = res.q[pb.indices]
    tip = np.stack([0.4 * np.cos(q[:, 0]) + 0.4 * np.cos(q[:, 0] + q[:, 1]), np.zeros(K),
                    0.4 * np.sin(q[:, 0]) + 0.4 * np.sin(q[:, 0] + q[:, 1])], axis=1)
    np.testing.assert_allclose(pos, tip, atol=1e-6)
    # every path also has a triangle mesh object and a frame-0 transform
    objs = {c["path"] for c in _decoded(pb) if c["type"] == "set_object"}
    assert all(any(o.startswith(p + "/") for o in objs) for p in expected)


def test_pose_has_no_animation(two_link: Robot) -> None:
    pb = viz.pose(two_link)
    assert pb.n_frames == 1 and pb.fps == 0
    assert not [c for c in _decoded(pb) if c["type"] == "set_animation"]


def test_panda_paths_include_locked_fingers(panda: Robot) -> None:
    pb = viz.animate(panda, _trajectory(panda, duration=0.5, n=51), fps=30)
    assert pb.n_frames == 16
    anim = _animation(pb)
    names = {p.rsplit("/", 1)[1] for p in anim}
    assert {f"panda_link{i}_0" for i in range(8)} | {"panda_hand_0", "panda_leftfinger_0",
                                                      "panda_rightfinger_0"} <= names
    assert all(n > 0 for n in pb.n_triangles.values())


def test_visual_model_of_reduced_model_matches_build_reduced_model(panda: Robot) -> None:
    """Geometry built against robot.model (reduced) == pin.buildReducedModel of full + geometry."""
    full = pin.buildModelFromXML(panda.source.xml)
    full_geom = pin.buildGeomFromUrdfString(full, panda.source.xml, pin.GeometryType.VISUAL,
                                            package_dirs=list(panda.package_dirs))
    locked = [full.getJointId(n) for n in panda.locked_joints]
    red, red_geom = pin.buildReducedModel(full, full_geom, locked, pin.neutral(full))
    ours = visual_model(panda)
    assert red.nq == panda.nq and [g.name for g in ours.geometryObjects] == \
        [g.name for g in red_geom.geometryObjects]
    q = panda.random_configuration(np.random.default_rng(3))
    d1, d2 = panda.model.createData(), red.createData()
    g1, g2 = pin.GeometryData(ours), pin.GeometryData(red_geom)
    pin.forwardKinematics(panda.model, d1, q)
    pin.updateGeometryPlacements(panda.model, d1, ours, g1)
    pin.forwardKinematics(red, d2, q)
    pin.updateGeometryPlacements(red, d2, red_geom, g2)
    for i in range(len(ours.geometryObjects)):
        np.testing.assert_allclose(g1.oMg[i].homogeneous, g2.oMg[i].homogeneous, atol=1e-12)
    # and the fingers sit where the full model puts them with the fingers at neutral
    qf = np.concatenate([q, pin.neutral(full)[panda.nq:]])
    df, gf = full.createData(), pin.GeometryData(full_geom)
    pin.forwardKinematics(full, df, qf)
    pin.updateGeometryPlacements(full, df, full_geom, gf)
    for name in ("panda_leftfinger_0", "panda_rightfinger_0"):
        np.testing.assert_allclose(g1.oMg[ours.getGeometryId(name)].homogeneous,
                                   gf.oMg[full_geom.getGeometryId(name)].homogeneous, atol=1e-12)


def test_ur5_every_visual_mesh_contributes_its_triangles() -> None:
    """The multi-material fix: each .dae yields all its triangles, split by material.

    The reference count is the one coal/assimp (an independent Collada reader) loaded
    for Pinocchio's geometry; assimp drops a handful of degenerate triangles.
    """
    ur5 = Robot.from_name("ur5")
    gm = visual_model(ur5)
    visuals = {v.name: v for v in load_visuals(ur5, gm)}
    assert set(visuals) == {g.name for g in gm.geometryObjects}
    for g in gm.geometryObjects:
        v = visuals[g.name]
        assert all(len(p.faces) > 0 for p in v.parts)
        ref = g.geometry.num_tris
        assert ref - 10 <= v.n_faces <= ref + 10, (g.name, v.n_faces, ref)
    # multi-material files keep their materials apart (UR5's shoulder: 3 colours)
    assert len(visuals["shoulder_link_0"].parts) == 3
    assert len({p.rgba for p in visuals["shoulder_link_0"].parts}) == 3
    # and every part reaches the scene as its own triangle mesh
    pb = viz.pose(ur5)
    objs = [c for c in _decoded(pb) if c["type"] == "set_object"
            and c["path"].startswith("/meshcat/ur5/")]
    assert len(objs) == sum(len(v.parts) for v in visuals.values())
    for c in objs:
        (geom,) = c["object"]["geometries"]
        assert geom["type"] == "BufferGeometry" and len(geom["data"]["index"]["array"].data) > 0


# -------------------------------------------------------------------- static HTML
def test_static_html_is_self_contained(two_link: Robot, tmp_path: Path) -> None:
    pb = viz.animate(two_link, _trajectory(two_link), fps=30)
    path = pb.save_html(tmp_path / "a" / "anim.html")
    page = path.read_text(encoding="utf-8")
    assert "Content-Security-Policy" in page and "default-src 'none'" in page
    assert not re.search(r"<script[^>]*\bsrc=|<link\b|<iframe\b|<img\b", page, re.I)
    assert "viewer.connect(" not in page.replace("viewer.connect = function", "")
    urls = set(re.findall(r"(?:https?|wss?)://[A-Za-z0-9.$\{][^\"'\s)`]*", page))
    assert urls <= {"http://www.w3.org/1999/xhtml", "ws://${location.host}"}, urls
    assert "fetch(\"data:" not in page  # commands are decoded inline, not fetched
    assert not list(tmp_path.glob("a/.anim.html.*"))  # atomic write left no temporary
    frame = pb._repr_html_()
    assert frame.startswith("<div") and 'srcdoc="' in frame and "&quot;" in frame
    assert pb.to_ipython().data == frame


def test_camera_fits_the_swept_box(two_link: Robot) -> None:
    bounds = np.array([[-1.0, -1.0, 0.0], [1.0, 1.0, 2.0]])
    pos, target = viz.fit_camera(bounds, fov=90.0, margin=1.0)
    np.testing.assert_allclose(target, [0.0, 0.0, 1.0])
    # the bounding sphere (radius sqrt 3) fills a 90 deg field at distance r / sin 45 deg
    assert np.linalg.norm(pos - target) == pytest.approx(np.sqrt(3) / np.sin(np.pi / 4))
    pb = viz.pose(two_link)
    props = [c for c in _decoded(pb) if c["type"] == "set_property"
             and c["path"] == "/Cameras/default/rotated/<object>"]
    x, y, z = pb.camera["position"]
    assert props[-1]["property"] == "position"
    np.testing.assert_allclose(props[-1]["value"], [x, z, -y])  # three.js frame: (x, z, -y)


# -------------------------------------------------------------------- live server
def _listening_hosts(port: int) -> set[str]:
    hosts = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        if not os.path.exists(table):
            continue
        for line in Path(table).read_text().splitlines()[1:]:
            local, state = line.split()[1], line.split()[3]
            addr, p = local.rsplit(":", 1)
            if int(p, 16) == port and state == "0A":  # LISTEN
                hosts.add(addr)
    return hosts


@pytest.mark.timeout(60)
def test_live_server_binds_localhost_and_stops(two_link: Robot) -> None:
    with viz.meshcat_server() as vis:
        pid = vis.window.server_pid
        web = re.match(r"http://([\d.]+):(\d+)/", vis.url())
        assert web and web.group(1) == "127.0.0.1"
        assert _listening_hosts(int(web.group(2))) == {"0100007F"}  # 127.0.0.1, nothing else
        zmq_port = int(vis.window.zmq_url.rsplit(":", 1)[1])
        assert _listening_hosts(zmq_port) == {"0100007F"}
        pb = viz.animate(two_link, _trajectory(two_link, n=101), fps=10, viewer=vis)
        assert pb.n_frames == 11
        served = vis.static_html()  # the server's own scene has our robot
        assert "MeshCat" in served and served.count("fetch(") >= len(pb.visual_paths)
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.05)
    else:
        pytest.fail(f"meshcat server {pid} still running")


# ---------------------------------------------------------------------------- CLI
def test_cli_pose_and_result(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                             two_link: Robot) -> None:
    from tddob.cli import main

    assert main(["viz", "two_link", "--out", str(tmp_path / "robot.html"), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["kind"] == "pose" and info["n_frames"] == 1
    assert (tmp_path / "robot.html").stat().st_size == info["bytes"]
    res = _trajectory(two_link, duration=1.0, n=101)
    npz = tmp_path / "run.npz"
    np.savez(npz, t=res.t, q=res.q, metadata=json.dumps({"robot": "two_link"}))
    out = tmp_path / "anim.html"
    assert main(["viz", str(npz), "--out", str(out), "--fps", "20", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["kind"] == "animation" and info["n_frames"] == 21 and out.is_file()
    pytest.importorskip("tddob.result")
    from tddob.result import Result

    N, nv = len(res.t), two_link.nv
    z = np.zeros((N, nv))
    saved = Result(t=res.t, q=res.q, theta=res.q, v=z, a=z, tau_cmd=z, tau_applied=z, q_ref=z,
                   v_ref=z, a_ref=z, friction=z, disturbance=z,
                   metadata={"robot": "two_link"}).save(tmp_path / "result.npz")
    before = out.read_bytes()
    assert main(["viz", str(saved), "--out", str(out), "--json"]) == 2  # exists: refused
    assert out.read_bytes() == before
    capsys.readouterr()
    assert main(["viz", str(saved), "--out", str(out), "--json", "--force"]) == 0
    assert json.loads(capsys.readouterr().out)["n_frames"] == 31
    assert main(["viz", "no_such_robot", "--out", str(tmp_path / "x.html")]) == 2
    assert "unknown name" in capsys.readouterr().err


def test_a_result_of_a_few_milliseconds_plays_in_slow_motion() -> None:
    """A run that diverged at 5 ms (6 samples) gave a 1-frame animation; it now shows every
    sample, slowed down, and says so."""
    from types import SimpleNamespace

    robot = Robot.from_name("two_link")
    t = np.arange(6) * 1e-3
    q = np.array([robot.configuration([0.1 * k, -0.1 * k]) for k in range(6)])
    pb = viz.animate(robot, SimpleNamespace(t=t, q=q), fps=30)
    assert pb.n_frames >= 6 and sorted(set(pb.indices.tolist())) == list(range(6))
    assert pb.slow_motion > 10 and pb.summary()["slow_motion"] == pb.slow_motion
    assert "x slower" in pb.static_html()
    full = viz.animate(robot, SimpleNamespace(t=np.linspace(0, 2, 201),
                                             q=np.repeat(q[:1], 201, axis=0)), fps=30)
    assert full.slow_motion == 1.0 and full.n_frames == 61


def test_floor_grid_lies_under_the_box_in_short_segments() -> None:
    from tddob.viz import floor_grid

    box = np.array([[-0.2, 0.3, -0.5], [0.6, 0.9, 0.4]])
    pts, cell = floor_grid(box, -0.5)
    assert cell == pytest.approx(0.1)  # 1-2-5 step near 0.8 m / 8
    assert pts.shape[1] == 3 and len(pts) % 2 == 0
    assert np.all(pts[:, 2] == -0.5)
    seg = np.linalg.norm(pts[1::2] - pts[0::2], axis=1)
    np.testing.assert_allclose(seg, cell)  # every segment one cell long: none runs past
    # the camera, whatever the renderer does with a segment that crosses its plane
    lo, hi = pts[:, :2].min(axis=0), pts[:, :2].max(axis=0)
    assert np.all(lo <= box[0, :2]) and np.all(hi >= box[1, :2])  # the footprint and more
    centre = 0.5 * (lo + hi)
    np.testing.assert_allclose(centre, 0.5 * (box[0, :2] + box[1, :2]), atol=cell)


def test_the_page_draws_its_own_floor(two_link: Robot) -> None:
    from tddob import viz

    pb = viz.pose(two_link)  # tests/test_viz_browser.py checks where it is drawn
    assert pb.floor_path == "/meshcat/two_link_floor" and pb.floor_z <= 0.0
