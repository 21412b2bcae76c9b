"""meshcat playback of a Result: a scrubbable recorded animation, saved as static HTML.

The saved page has its own play/pause button, time slider and time readout fixed at the
bottom (visible when it opens), the desired motion as an orange trace of the tip's
desired path with a ghost sphere moving along it, and the grid at the floor (the lowest
point the robot sweeps).

:func:`animate` turns ``result.t`` (N,) [s] and ``result.q`` (N, nq) into a meshcat
``Animation`` (three.js keyframes, played and scrubbed with the viewer's time slider
under Animations/default), sampled at ``fps`` frames per second. No server is needed:
the commands go to an in-process :class:`~tddob.viz._recorder.Recorder` (and, when a
live ``viewer`` is given, to it as well), and :meth:`Playback.save_html` writes one
self-contained page that makes no network request (see ``_recorder``).

Geometry: the robot's visual model is built by Pinocchio against ``robot.model`` (the
reduced model, locked joints welded), every mesh is read with trimesh and sent as
triangle meshes, one per material colour (meshcat 0.3.2's Collada path drops parts of
the UR meshes). Frames are placed by ``forwardKinematics`` + ``updateGeometryPlacements``.

Camera: :func:`set_camera` writes the position through the property path
``/Cameras/default/rotated/<object>`` (the one meshcat 0.3.2 understands; pinocchio's
``setCameraTarget``/``setCameraPosition`` call ``set_cam_target``/``set_cam_pos``, which
0.3.2 lacks), and :func:`fit_camera` frames the space the robot sweeps.

Everything here imports meshcat, pinocchio and trimesh lazily.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from tddob import _validate as val
from tddob.errors import ConfigError, DependencyMissingError, ShapeError
from tddob.viz._server import meshcat_server

if TYPE_CHECKING:
    from tddob.model.robot import Robot

__all__ = ["animate", "pose", "Playback", "set_camera", "fit_camera", "frame_indices",
           "meshcat_server", "DEFAULT_FOV", "DEFAULT_DIRECTION", "floor_grid"]

#: a Result shorter than MIN_FRAMES frames at the requested fps (one that diverged within
#: milliseconds gave a 1-frame page) plays in slow motion, with up to SLOW_FRAMES frames
MIN_FRAMES = 3
SLOW_FRAMES = 30
DEFAULT_FOV = 75.0  # [deg] the vertical field of view of meshcat 0.3.2's default camera
# from the target towards the camera: azimuth -60 deg, elevation 20 deg
DEFAULT_DIRECTION = (0.47, -0.81, 0.34)


@dataclass
class Playback:
    """What :func:`animate` / :func:`pose` recorded; display it, or save it as HTML.

    Attributes:
        robot_name: the robot's scene folder, ``/meshcat/<robot_name>``.
        fps: frames per second of the animation (0 for a static pose).
        times: (K,) [s] the Result times shown at frames 0..K-1 (``t[0] + k / fps``).
        indices: (K,) the Result sample shown at each frame (nearest in time).
        visual_paths: scene paths of the animated visuals, ``/meshcat/<robot>/<visual>``.
        n_triangles: {visual path: triangle count}.
        camera: {"position": [x, y, z], "target": [x, y, z]} in world coordinates [m].
        visualizer: the ``meshcat.Visualizer`` the commands went through.
        ghost_path: scene path of the desired motion's marker (a sphere at the tip's
            desired position, animated with the arm; its trace is the sibling ``trace``),
            or None when the Result has no reference.
        floor_z: [m] the height of the grid: the lowest point the robot sweeps (or 0).
        floor_path: scene path of the floor grid (:func:`floor_grid`; meshcat's own
            ``/Grid`` is hidden), None without visuals.
        slow_motion: how many times slower than real time the page plays (> 1 for a
            Result too short for ``MIN_FRAMES`` frames at ``fps``, e.g. one that diverged
            within milliseconds; the readout shows the Result's time either way).
    """

    robot_name: str
    fps: float
    times: np.ndarray
    indices: np.ndarray
    visual_paths: list[str]
    n_triangles: dict[str, int]
    camera: dict[str, list[float]]
    visualizer: Any = field(repr=False)
    recorder: Any = field(repr=False)
    ghost_path: str | None = None
    floor_z: float = 0.0
    slow_motion: float = 1.0
    floor_path: str | None = None

    @property
    def n_frames(self) -> int:
        return int(len(self.times))

    @property
    def duration(self) -> float:
        """[s] the animation's length (last frame time minus the first)."""
        return float(self.times[-1] - self.times[0]) if len(self.times) else 0.0

    def static_html(self) -> str:
        """The self-contained page (meshcat's viewer inlined, no network access)."""
        return str(self.recorder.get_scene())

    def save_html(self, path: str | Path) -> Path:
        """Write :meth:`static_html` to ``path`` atomically; returns the path."""
        from tddob import io

        return io.write_text(path, self.static_html())

    def to_ipython(self, *, height: int = 480) -> Any:
        """An ``IPython.display.HTML`` iframe (srcdoc) that outlives the kernel."""
        try:
            from IPython.display import HTML
        except ImportError:
            raise DependencyMissingError(
                "viz: IPython is not installed (pip install 'tddob[notebooks]')") from None
        return HTML(self._repr_html_(height=height))

    def _repr_html_(self, height: int = 480) -> str:
        from tddob.viz._recorder import srcdoc_iframe

        return srcdoc_iframe(self.static_html(), height=height)

    def summary(self) -> dict[str, Any]:
        """A JSON-ready description (what ``tddob viz --json`` prints)."""
        return {"robot": self.robot_name, "fps": self.fps, "n_frames": self.n_frames,
                "duration": self.duration, "slow_motion": self.slow_motion,
                "visuals": self.visual_paths,
                "n_triangles": int(sum(self.n_triangles.values())), "camera": self.camera}


# ------------------------------------------------------------------------ public API
def frame_indices(t: Any, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """Frame times ``t[0] + k / fps`` for k = 0..floor((t[-1] - t[0]) fps), and the nearest sample.

    Args:
        t: (N,) non-decreasing sample times [s].
        fps: frames per second, > 0.

    Returns:
        (times (K,) [s], indices (K,) into ``t``). Where the Result is logged more
        coarsely than ``fps``, neighbouring frames repeat a sample (zero-order hold).
    """
    fps = val.positive_scalar("fps", fps)
    t = val.finite_array("t", t)
    if t.ndim != 1 or len(t) == 0:
        raise ShapeError(f"t: expected a non-empty (N,) array of times, got shape {t.shape}")
    if np.any(np.diff(t) < 0):
        raise ConfigError("t: expected non-decreasing times, got a decrease")
    K = int(math.floor((t[-1] - t[0]) * fps + 1e-9)) + 1
    times = t[0] + np.arange(K) / fps
    if len(t) == 1:
        return times, np.zeros(K, dtype=int)
    hi = np.clip(np.searchsorted(t, times), 1, len(t) - 1)
    lo = hi - 1
    idx = np.where(np.abs(t[lo] - times) <= np.abs(t[hi] - times), lo, hi)
    return times, idx.astype(int)


def animate(robot: Robot, result: Any, *, fps: float = 30.0, viewer: Any = None,
            play: bool = True, repetitions: int = 1, camera: bool = True) -> Playback:
    """Record a Result as a meshcat Animation (keyframes, scrubbable), sampled at ``fps``.

    Args:
        robot: the Robot the Result was simulated with.
        result: anything with ``t`` (N,) [s] and ``q`` (N, robot.nq) configurations.
        fps: frames per second of the animation, > 0 (frames at ``t[0] + k / fps``,
            each showing the nearest Result sample).
        viewer: a live ``meshcat.Visualizer`` (e.g. from :func:`meshcat_server`) that
            also receives the scene; None records only (no server, no browser).
        play: start playing when the page opens (the slider works either way once played;
            meshcat only seeks actions that were started, so keep True unless you know).
        repetitions: how many times it plays.
        camera: fit the camera to the space the robot sweeps (:func:`fit_camera`).

    Returns:
        A :class:`Playback`; ``.save_html(path)`` writes the page.
    """
    _check_robot(robot)
    fps = val.positive_scalar("fps", fps)
    repetitions = val.positive_int("repetitions", repetitions)
    if not hasattr(result, "t") or not hasattr(result, "q"):
        raise ConfigError(f"result: expected an object with t (N,) and q (N, nq), "
                          f"got {type(result).__name__}")
    t = val.finite_array("result.t", result.t)
    if t.ndim != 1 or len(t) == 0:
        raise ShapeError(f"result.t: expected a non-empty (N,) array, got shape {t.shape}")
    Q = val.finite_array("result.q", result.q, (len(t), robot.nq))
    span = float(t[-1] - t[0])
    slow = 1.0
    if len(t) > 1 and span * fps + 1 < MIN_FRAMES:  # too short to see: play it slowed down
        slow = (min(SLOW_FRAMES, len(t)) - 1) / (span * fps) if span > 0 else 1.0
        slow = max(slow, 1.0)
    times, idx = frame_indices(t, fps * slow)
    q_ref = getattr(result, "q_ref", None)
    Qd = None
    if q_ref is not None and np.shape(q_ref) == (len(t), robot.nv):
        Qd = np.array([robot.configuration(x) for x in np.asarray(q_ref, float)[idx]])
    return _record(robot, Q[idx], times, idx, fps=fps if len(times) > 1 else 0.0,
                   viewer=viewer, play=play, repetitions=repetitions, camera=camera,
                   desired=Qd, slow=slow)


def pose(robot: Robot, q: Any = None, *, viewer: Any = None, camera: bool = True) -> Playback:
    """A static scene of ``robot`` at configuration ``q`` (nq,) (default: neutral)."""
    _check_robot(robot)
    q = robot.neutral() if q is None else val.finite_array("q", q, (robot.nq,))
    return _record(robot, q[None, :], np.zeros(1), np.zeros(1, dtype=int), fps=0.0,
                   viewer=viewer, play=False, repetitions=1, camera=camera)


def fit_camera(bounds: Any, *, direction: Sequence[float] = DEFAULT_DIRECTION,
               fov: float = DEFAULT_FOV, margin: float = 1.1) -> tuple[np.ndarray, np.ndarray]:
    """A camera that sees the whole box ``bounds`` (2, 3) [m]: (position (3,), target (3,)).

    The target is the box centre; the camera sits along ``direction`` at the distance
    where the box's bounding sphere fills the vertical field of view ``fov`` [deg]
    (times ``margin``).
    """
    b = val.finite_array("bounds", bounds, (2, 3))
    d = val.finite_array("direction", direction, (3,))
    if np.linalg.norm(d) == 0:
        raise ConfigError("direction: expected a non-zero (3,) vector, got zeros")
    fov = val.positive_scalar("fov", fov)
    if fov >= 180:
        raise ConfigError(f"fov: expected an angle in (0, 180) degrees, got {fov}")
    target = 0.5 * (b[0] + b[1])
    radius = max(0.5 * float(np.linalg.norm(b[1] - b[0])), 0.05)
    dist = margin * radius / math.sin(math.radians(fov) / 2.0)
    return target + dist * d / np.linalg.norm(d), target


def set_camera(viewer: Any, position: Sequence[float] | np.ndarray,
               target: Sequence[float] | np.ndarray = (0.0, 0.0, 0.0)) -> None:
    """Point meshcat's default camera from ``position`` at ``target`` (world, [m]).

    Works with meshcat 0.3.2, which lacks the ``set_cam_pos``/``set_cam_target`` that
    pinocchio's camera helpers call. meshcat's scene is three.js's world rotated by
    -90 deg about x, and the default camera hangs under ``/Cameras/default/rotated``
    (rotated by +90 deg), so camera coordinates are three.js world coordinates,
    ``(x, z, -y)`` of meshcat's ``(x, y, z)``. The position goes through the property
    path ``/Cameras/default/rotated/<object>``; 0.3.2 has no command for the orbit
    target, so the saved page sets ``viewer.controls.target`` itself, and a live 0.3.2
    server gets the position only (it keeps orbiting, and looking at, the origin).
    """
    import meshcat

    from tddob.viz._recorder import Recorder, TeeWindow

    W = val.finite_array("position", position, (3,))
    T = val.finite_array("target", target, (3,))
    window = viewer.window
    recorder = window if isinstance(window, Recorder) else getattr(window, "recorder", None)
    if isinstance(window, TeeWindow):
        live = window.live
    else:
        live = None if recorder is window else window
    cam_path = "/Cameras/default/rotated/<object>"
    if recorder is not None:
        vis = meshcat.Visualizer(window=recorder)
        vis[cam_path].set_property("position", _to_three(W))
        t = _to_three(T)
        recorder.extra_js = [f"viewer.controls.target.set({t[0]!r}, {t[1]!r}, {t[2]!r});",
                             "viewer.controls.update(); viewer.set_dirty();"]
    if live is not None:
        meshcat.Visualizer(window=live)[cam_path].set_property("position", _to_three(W))


def _check_robot(robot: Any) -> None:
    from tddob.model.robot import Robot

    if not isinstance(robot, Robot):
        raise ConfigError(f"robot: expected a tddob Robot, got {type(robot).__name__}")


def _to_three(x: np.ndarray) -> list[float]:
    """meshcat world (x, y, z) -> three.js world / default-camera coordinates (x, z, -y)."""
    return [float(x[0]), float(x[2]), float(-x[1])]


# ------------------------------------------------------------------------ internals
def _meshcat() -> Any:
    try:
        import meshcat
        import meshcat.animation
        import meshcat.geometry
    except ImportError:
        raise DependencyMissingError(
            "viz: meshcat is not installed (pip install 'tddob[viz]')") from None
    return meshcat


def _scene_name(name: str) -> str:
    return "".join(c if (c.isalnum() or c in "_-.") else "_" for c in name) or "robot"


def _record(robot: Robot, Q: np.ndarray, times: np.ndarray, idx: np.ndarray, *, fps: float,
            viewer: Any, play: bool, repetitions: int, camera: bool,
            desired: np.ndarray | None = None, slow: float = 1.0) -> Playback:
    import pinocchio as pin

    from tddob.viz._geometry import load_visuals, visual_model
    from tddob.viz._recorder import Recorder, TeeWindow

    meshcat = _meshcat()
    mg = meshcat.geometry
    gm = visual_model(robot)
    visuals = load_visuals(robot, gm)
    gd = pin.GeometryData(gm)
    data = robot.model.createData()

    recorder = Recorder()
    window = recorder if viewer is None else TeeWindow(viewer.window, recorder)
    vis = meshcat.Visualizer(window=window)
    name = _scene_name(robot.name)
    root = vis[name]
    root.delete()
    paths, tri = [], {}
    for obj in visuals:
        node = root[obj.name]
        for k, part in enumerate(obj.parts):
            r, g, b, a = (min(max(c, 0.0), 1.0) for c in part.rgba)
            colour = (int(round(r * 255)) << 16) | (int(round(g * 255)) << 8) | int(round(b * 255))
            node[f"part{k}"].set_object(mg.TriangularMeshGeometry(part.vertices, part.faces),
                                        mg.MeshPhongMaterial(color=colour, opacity=a))
        paths.append(f"/meshcat/{name}/{obj.name}")
        tri[paths[-1]] = obj.n_faces

    # placements: (K, n_visuals, 4, 4)
    T = np.empty((len(Q), len(visuals), 4, 4))
    for k, q in enumerate(Q):
        pin.forwardKinematics(robot.model, data, q)
        pin.updateGeometryPlacements(robot.model, data, gm, gd)
        for j, obj in enumerate(visuals):
            T[k, j] = gd.oMg[obj.index].homogeneous
    for j, obj in enumerate(visuals):
        root[obj.name].set_transform(T[0, j])
    tips = None if desired is None or fps <= 0 else _tip_positions(robot, desired)
    ghost = None
    if tips is not None:
        ghost = f"/meshcat/{name}_desired/ghost"
        vis[f"{name}_desired"]["trace"].set_object(
            mg.Line(mg.PointsGeometry(tips.T), mg.LineBasicMaterial(color=0xFF8C00)))
        vis[f"{name}_desired"]["ghost"].set_object(
            mg.Sphere(0.03), mg.MeshPhongMaterial(color=0xFF8C00, opacity=0.6))
        vis[f"{name}_desired"]["ghost"].set_transform(_translation(tips[0]))
    if fps > 0 and len(Q) > 1:
        anim = meshcat.animation.Animation(default_framerate=fps)
        for k in range(len(Q)):
            with anim.at_frame(vis, k) as frame:
                for j, obj in enumerate(visuals):
                    frame[name][obj.name].set_transform(T[k, j])
                if tips is not None:
                    frame[f"{name}_desired"]["ghost"].set_transform(_translation(tips[k]))
        vis.set_animation(anim, play=play, repetitions=repetitions)
    floor = 0.0
    floor_path = None
    if visuals:
        bounds = _swept_bounds(visuals, T)
        floor = min(0.0, float(bounds[0, 2]))
        # the floor: a grid of short segments under the swept box, in place of meshcat's
        # 20 m GridHelper (hidden): its lines run 20 m, past the camera, and a renderer
        # that drops a segment crossing the camera plane (headless Chromium's does) drew
        # only a band at the horizon; the old turn on "/Grid" stood it on its edge
        vis["/Grid"].set_property("visible", False)
        pts, cell = floor_grid(bounds, floor)
        floor_path = f"/meshcat/{name}_floor"
        vis[f"{name}_floor"].set_object(mg.LineSegments(
            mg.PointsGeometry(pts.T), mg.LineBasicMaterial(color=0x8A8A8A)))

    cam: dict[str, list[float]] = {}
    if camera and visuals:
        bounds = _swept_bounds(visuals, T)
        position, target = fit_camera(bounds)
        set_camera(vis, position, target)
        cam = {"position": position.tolist(), "target": target.tolist()}
    if fps > 0 and len(Q) > 1:
        recorder.extra_js.append(_controls_js(float(times[0]), fps, slow))
    return Playback(robot_name=name, fps=float(fps), times=np.asarray(times, dtype=float),
                    indices=np.asarray(idx, dtype=int), visual_paths=paths, n_triangles=tri,
                    camera=cam, visualizer=vis, recorder=recorder, ghost_path=ghost,
                    floor_z=floor, slow_motion=float(slow), floor_path=floor_path)


def floor_grid(bounds: Any, z: float, *, cells: int = 8) -> tuple[np.ndarray, float]:
    """A floor grid under the box ``bounds`` (2, 3) [m] at height ``z``: (points (2 N, 3),
    the cell size [m]). The cell is a 1-2-5 step near 1/``cells`` of the box's larger
    side; the grid covers the box's footprint and one box size around it, centred on
    it, with every line cut into cell-long segments (pairs of points)."""
    b = val.finite_array("bounds", bounds, (2, 3))
    span = max(float(np.max(b[1, :2] - b[0, :2])), 0.1)
    raw = span / cells
    mag = 10.0 ** math.floor(math.log10(raw))
    cell = mag * min((1.0, 2.0, 5.0, 10.0), key=lambda m: abs(m * mag - raw))
    half = math.ceil(1.5 * span / cell / 2.0 + 0.5) * cell  # the box and a box around
    cx, cy = (round(float(c) / cell) * cell for c in 0.5 * (b[0, :2] + b[1, :2]))
    ticks = np.arange(-half, half + 0.5 * cell, cell)
    seg: list[list[float]] = []
    for u in ticks:
        for a0, a1 in zip(ticks[:-1], ticks[1:], strict=True):
            seg += [[cx + u, cy + a0, z], [cx + u, cy + a1, z],  # along y
                    [cx + a0, cy + u, z], [cx + a1, cy + u, z]]  # along x
    return np.asarray(seg, dtype=float), float(cell)


def _translation(p: Any) -> np.ndarray:
    out = np.eye(4)
    out[:3, 3] = p
    return out


def _tip_positions(robot: Robot, Q: np.ndarray) -> np.ndarray:
    """(K, 3) world position [m] of the arm's tip (the last frame on the last joint) at
    each configuration."""
    import pinocchio as pin

    model = robot.model
    last = max(f.parentJoint for f in model.frames)
    fid = max(i for i, f in enumerate(model.frames) if f.parentJoint == last)
    data = model.createData()
    out = np.empty((len(Q), 3))
    for k, q in enumerate(Q):
        pin.framesForwardKinematics(model, data, q)
        out[k] = data.oMf[fid].translation
    return out


def _controls_js(t0: float, fps: float, slow: float = 1.0) -> str:
    """A play/pause button, a time slider and a time readout fixed at the bottom of the
    page, visible when it opens (meshcat's own slider hides in the collapsed controls),
    driving ``viewer.animator``; the readout shows the Result's time t0 + animation time."""
    return f"""(function () {{
  var a = viewer.animator, t0 = {t0!r}, step = {1.0 / fps!r}, slow = {slow!r};
  var bar = document.createElement("div");
  bar.id = "tddob-controls";
  bar.style.cssText = "position:fixed;left:0;right:0;bottom:0;z-index:1000;display:flex;" +
    "align-items:center;gap:10px;padding:6px 12px;background:rgba(255,255,255,0.88);" +
    "font:14px sans-serif;border-top:1px solid #ccc";
  var btn = document.createElement("button");
  btn.id = "tddob-play";
  btn.style.cssText = "min-width:5em;font:inherit";
  var slider = document.createElement("input");
  slider.id = "tddob-time";
  slider.type = "range"; slider.min = 0; slider.step = step; slider.value = 0;
  slider.style.cssText = "flex:1";
  var readout = document.createElement("span");
  readout.id = "tddob-readout";
  readout.style.cssText = "font-variant-numeric:tabular-nums;min-width:12em";
  bar.appendChild(btn); bar.appendChild(slider); bar.appendChild(readout);
  document.body.appendChild(bar);
  var dragging = false;
  function now() {{
    return a.actions.reduce(function (m, x) {{ return Math.max(m, x.time); }}, 0);
  }}
  function show(tt) {{
    readout.textContent = "t = " + (t0 + tt / slow).toFixed(4) + " s / " +
      (t0 + a.duration / slow).toFixed(4) + " s" +
      (slow > 1 ? " (" + slow.toPrecision(3) + "x slower)" : "");
  }}
  btn.onclick = function () {{ if (a.playing) {{ a.pause(); }} else {{ a.play(); }} }};
  slider.oninput = function () {{
    dragging = true; if (a.playing) a.pause();
    a.seek(+slider.value); a.display_progress(+slider.value); show(+slider.value);
  }};
  slider.onchange = function () {{ dragging = false; }};
  function tick() {{
    slider.max = a.duration;
    var tt = now();
    if (!dragging) slider.value = tt;
    show(tt);
    btn.textContent = a.playing ? "Pause" : "Play";
    requestAnimationFrame(tick);
  }}
  tick();
}})();"""


def _swept_bounds(visuals: list[Any], T: np.ndarray) -> np.ndarray:
    """(2, 3) world box holding every visual's local box at every frame."""
    corners = []
    for j, obj in enumerate(visuals):
        lo, hi = obj.local_bounds()
        c = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                      for z in (lo[2], hi[2])])
        world = np.einsum("kab,nb->kna", T[:, j, :3, :3], c) + T[:, j, None, :3, 3]
        corners.append(world.reshape(-1, 3))
    P = np.vstack(corners)
    return np.stack([P.min(axis=0), P.max(axis=0)])
