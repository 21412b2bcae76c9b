"""tddob.viz pages in a real headless Chromium (Debian's ``chromium``, driven by playwright).

Each saved page is opened from file:// with every request routed: anything that is not
file:, data: or blob: is recorded and aborted, and the test fails on it. The three.js
scene is queried through the page's ``viewer`` object; the animation is seeked through
``viewer.animator``. Skipped only when no chromium executable is on PATH.
"""

from __future__ import annotations

import io
import os
import shutil
from collections.abc import Iterator
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from tddob import viz
from tddob.model.robot import Robot

pytestmark = pytest.mark.browser  # `pytest -m browser` selects these, `-m "not browser"` skips

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
if CHROMIUM is None:
    pytest.skip("no chromium executable on PATH (Debian: apt-get install chromium)",
                allow_module_level=True)
playwright_sync = pytest.importorskip("playwright.sync_api")

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]
LOCAL = ("file:", "data:", "blob:", "about:")


def _trajectory(robot: Robot, duration: float = 2.0) -> SimpleNamespace:
    t = np.linspace(0.0, duration, 401)
    theta = 0.7 * np.outer(np.sin(np.pi * t / duration), np.ones(robot.nv))
    return SimpleNamespace(t=t, q=np.array([robot.configuration(x) for x in theta]))


@pytest.fixture(scope="module")
def pages(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, viz.Playback]]:
    out = {}
    d = Path(os.environ.get("TDDOB_VIZ_SHOTS") or tmp_path_factory.mktemp("viz_browser"))
    for name in ("two_link", "panda"):
        pb = viz.animate(Robot.from_name(name), _trajectory(Robot.from_name(name)), fps=30)
        out[name] = (pb.save_html(d / f"{name}.html"), pb)
    return out


@pytest.fixture(scope="module")
def browser(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    profile = tmp_path_factory.mktemp("chromium-profile")
    with playwright_sync.sync_playwright() as p:
        ctx = p.chromium.launch_persistent_context(
            str(profile), executable_path=CHROMIUM, headless=True, args=FLAGS,
            viewport={"width": 800, "height": 600})
        try:
            yield ctx
        finally:
            ctx.close()


def _open(browser: Any, path: Path) -> tuple[Any, list[str], list[str]]:
    page = browser.new_page()
    outside: list[str] = []
    errors: list[str] = []

    def route(r: Any) -> None:
        if r.request.url.startswith(LOCAL):
            r.continue_()
        else:
            outside.append(r.request.url)
            r.abort()

    page.route("**/*", route)
    page.on("request", lambda req: None if req.url.startswith(LOCAL) else outside.append(req.url))
    page.on("websocket", lambda ws: outside.append(ws.url))
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(path.as_uri(), wait_until="load")
    page.wait_for_function("typeof viewer !== 'undefined' && viewer.animator.duration > 0")
    page.evaluate("viewer.animator.pause()")
    return page, outside, errors


_POSES_JS = """(paths) => paths.map(p => {
    const o = viewer.scene_tree.find(p.split('/').filter(s => s)).object;
    return o.position.toArray().concat(o.quaternion.toArray());
})"""


def _seek(page: Any, t: float, paths: list[str]) -> np.ndarray:
    page.evaluate(f"viewer.animator.seek({t!r}); viewer.render();")
    return np.array(page.evaluate(_POSES_JS, paths))


def _pixels(page: Any) -> np.ndarray:
    from PIL import Image

    page.evaluate("viewer.render()")
    png = page.screenshot()
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=float)


@pytest.mark.timeout(120)
@pytest.mark.parametrize("name", ["two_link", "panda"])
def test_page_offline_meshes_seek_and_screenshot(name: str, pages: dict, browser: Any) -> None:
    path, pb = pages[name]
    page, outside, errors = _open(browser, path)
    try:
        # the robot's meshes are in the scene: one three.js Mesh per material part
        n_parts = sum(1 for c in pb.recorder.commands() if b"set_object" in c[:40]
                      and f"/meshcat/{pb.robot_name}/".encode() in c)
        counted = page.evaluate("""(root) => { let n = 0;
            viewer.scene_tree.find(['meshcat', root]).object.traverse(o => { if (o.isMesh) n++; });
            return n; }""", pb.robot_name)
        assert counted == n_parts > 0
        assert len(pb.visual_paths) == page.evaluate(
            "(root) => Object.keys(viewer.scene_tree.find(['meshcat', root]).children).length",
            pb.robot_name)

        # seeking to two times gives two poses, and each is the one recorded in Python
        t1, t2 = 0.5, 1.0
        A, B = _seek(page, t1, pb.visual_paths), _seek(page, t2, pb.visual_paths)
        assert np.max(np.abs(A[:, :3] - B[:, :3])) > 0.01  # [m] some link moved
        for pose, t in ((A, t1), (B, t2)):
            k = int(round(t * pb.fps))
            expected = _recorded_positions(pb, k)
            np.testing.assert_allclose(pose[:, :3], expected, atol=1e-5)

        # the screenshot shows the robot: hiding it changes many pixels
        img = _pixels(page)
        shot = path.with_suffix(".png")
        page.screenshot(path=str(shot))
        assert img.std() > 5.0
        page.evaluate("(r) => { viewer.scene_tree.find(['meshcat', r]).object.visible = false; }",
                      pb.robot_name)
        bare = _pixels(page)
        changed = np.mean(np.any(np.abs(img - bare) > 30, axis=2))
        assert changed > 0.005, f"robot covers only {changed:.2%} of {shot}"
        assert not errors, errors
        assert not outside, f"requests left the page: {outside}"
    finally:
        page.close()


def _recorded_positions(pb: viz.Playback, k: int) -> np.ndarray:
    import umsgpack

    (cmd,) = [umsgpack.unpackb(c) for c in pb.recorder.commands() if b"set_animation" in c[:40]]
    by_path = {a["path"]: a["clip"] for a in cmd["animations"]}
    rows = []
    for p in pb.visual_paths:
        (track,) = [tr for tr in by_path[p]["tracks"] if tr["name"] == ".position"]
        rows.append(track["keys"][k]["value"])
    return np.array(rows)


@pytest.mark.timeout(120)
def test_playback_controls_readout_ghost_and_floor(browser: Any, tmp_path: Path) -> None:
    """What a person sees on opening a Result's page: the play button, time slider and time
    readout at the bottom, in view (not in meshcat's collapsed panel); dragging the slider
    moves the arm and the readout; the desired motion's ghost sits at the tip's desired
    position of the recorded frame; the grid is at the lowest point the arm sweeps."""
    from tddob.viz import _tip_positions

    robot = Robot.from_name("two_link")
    t = np.linspace(0.0, 2.0, 401)
    s = np.outer(np.sin(np.pi * t / 2.0), np.ones(robot.nv))
    traj = SimpleNamespace(t=t + 1.0,  # the readout shows the Result's own time
                           q=np.array([robot.configuration(x) for x in -0.7 * s]),
                           q_ref=-0.5 * s)
    pb = viz.animate(robot, traj, fps=30)
    lowest = _tip_positions(robot, traj.q)[:, 2].min()  # the arm swings below its base
    assert pb.ghost_path is not None and pb.floor_z <= lowest < -0.3
    page, outside, errors = _open(browser, pb.save_html(tmp_path / "play.html"))
    try:
        for el in ("#tddob-play", "#tddob-time", "#tddob-readout"):
            box = page.locator(el).bounding_box()
            assert page.locator(el).is_visible() and box is not None
            assert 0 <= box["y"] and box["y"] + box["height"] <= 600  # inside the viewport
        assert page.locator("#tddob-play").inner_text() in ("Play", "Pause")
        slider = page.locator("#tddob-time")
        slider.evaluate("(s) => { s.value = 1.0; s.dispatchEvent(new Event('input')); }")
        page.wait_for_function("document.getElementById('tddob-readout').textContent"
                               ".startsWith('t = 2.0000 s')")
        assert "/ 3.0000 s" in page.locator("#tddob-readout").inner_text()
        page.evaluate("viewer.render()")
        ghost = np.array(page.evaluate(
            "(p) => viewer.scene_tree.find(p.split('/').filter(s => s)).object"
            ".position.toArray()", pb.ghost_path))
        k = int(round(1.0 * pb.fps))
        expected = _tip_positions(robot, np.array([robot.configuration(x)
                                                   for x in traj.q_ref[pb.indices]]))[k]
        np.testing.assert_allclose(ghost, expected, atol=1e-5)
        # the floor: meshcat's 20 m grid hidden, ours drawn at the floor under the arm
        # (world coordinates through the scene's own turn: three.js y is meshcat's z)
        assert page.evaluate("viewer.scene_tree.find(['Grid']).object.visible") is False
        floor = np.array(page.evaluate(
            """(p) => { viewer.scene.updateMatrixWorld(true);
                const o = viewer.scene_tree.find(p.split('/').filter(s => s)).object;
                const seg = o.children.length ? o.children[0] : o;
                const a = seg.geometry.attributes.position;
                const V = Object.getPrototypeOf(seg.position).constructor;
                const out = [];
                for (let i = 0; i < a.count; i++) {
                  const v = new V(a.getX(i), a.getY(i), a.getZ(i)).applyMatrix4(seg.matrixWorld);
                  out.push([v.x, -v.z, v.y]); }
                return out; }""", pb.floor_path))
        np.testing.assert_allclose(floor[:, 2], pb.floor_z, atol=1e-6)
        assert floor[:, 0].min() < 0.0 < floor[:, 0].max()  # the base is at the origin
        assert floor[:, 1].min() < 0.0 < floor[:, 1].max()
        assert not errors, errors
        assert not outside, f"requests left the page: {outside}"
    finally:
        page.close()
