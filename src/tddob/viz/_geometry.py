"""A robot's visual model as plain triangle meshes (one per colour), ready for meshcat.

meshcat 0.3.2 hands ``.dae`` files to three.js's ColladaLoader, which merges the
geometries of a multi-material file and drops parts of the UR meshes. Here every mesh
file is read by trimesh instead, split by material, and sent as a
``TriangularMeshGeometry`` per colour, so nothing depends on the browser's loaders.
Primitive shapes (box, cylinder, sphere, capsule, cone, ellipsoid) become trimesh
primitives too. Mesh scale is baked into the vertices, so the transforms that the
animation carries stay rigid (a meshcat animation track has no scale).
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from tddob.errors import DependencyMissingError, MeshPathError, URDFError

if TYPE_CHECKING:
    import pinocchio as pin

    from tddob.model.robot import Robot

__all__ = ["MeshPart", "VisualObject", "visual_model", "load_visuals"]


@dataclass(frozen=True)
class MeshPart:
    """One colour of one visual: triangles in the visual's own frame.

    Attributes:
        vertices: (V, 3) float32 [m], mesh scale applied.
        faces: (F, 3) uint32 indices into ``vertices``.
        rgba: (4,) colour in [0, 1].
    """

    vertices: np.ndarray
    faces: np.ndarray
    rgba: tuple[float, float, float, float]


@dataclass(frozen=True)
class VisualObject:
    """One Pinocchio visual GeometryObject, as coloured triangle meshes.

    Attributes:
        name: the GeometryObject's name (unique in the model; used as the scene path).
        index: its index in the GeometryModel (for ``GeometryData.oMg``).
        source: the mesh file, or the primitive's kind (``"box"``, ...).
        parts: the triangle meshes, one per colour.
    """

    name: str
    index: int
    source: str
    parts: tuple[MeshPart, ...]

    @property
    def n_faces(self) -> int:
        return int(sum(len(p.faces) for p in self.parts))

    def local_bounds(self) -> np.ndarray:
        """(2, 3) axis-aligned bounds [m] in the visual's frame."""
        V = np.vstack([p.vertices for p in self.parts])
        return np.stack([V.min(axis=0), V.max(axis=0)]).astype(float)


def visual_model(robot: Robot) -> pin.GeometryModel:
    """The robot's visual GeometryModel, built against ``robot.model``.

    ``robot.model`` is already reduced (locked joints removed); the URDF parser
    attaches each link's visuals to that link's frame of the reduced model, so a
    finger of a locked gripper rides on the joint it is now welded to, at the locked
    (neutral) value. ``tests/test_viz.py`` checks this against
    ``pin.buildReducedModel`` applied to the full model and its geometry.
    """
    import pinocchio as pin

    from tddob.model.urdf_check import ParserFailure, pinocchio_call, resolve_meshes

    # every mesh path is resolved (and refused if it leaves the robot's folders) before
    # Pinocchio/coal/assimp open anything: they get absolute, symlink-free paths only
    xml, _ = resolve_meshes(robot.source, robot.package_dirs)
    try:
        gm, _console = pinocchio_call(pin.buildGeomFromUrdfString, robot.model, xml,
                                      pin.GeometryType.VISUAL,
                                      package_dirs=list(robot.package_dirs))
    except ParserFailure as e:
        if not isinstance(e.error, (ValueError, RuntimeError)):
            raise e.error from None
        raise URDFError(f"{robot.source.label}: cannot build the visual model "
                        f"({e.reason()})") from e.error
    return gm


def load_visuals(robot: Robot, geom_model: pin.GeometryModel | None = None) -> list[VisualObject]:
    """Every visual of ``robot`` as triangle meshes (mesh files read once each)."""
    from tddob.model.urdf_check import mesh_roots

    gm = visual_model(robot) if geom_model is None else geom_model
    src = robot.source
    roots = mesh_roots(src.path.parent if src.path is not None else None, robot.package_dirs)
    cache: dict[str, list[tuple[np.ndarray, np.ndarray, tuple[float, ...]]]] = {}
    out = []
    for i, g in enumerate(gm.geometryObjects):
        scale = np.asarray(g.meshScale, dtype=float).reshape(3)
        override = tuple(float(c) for c in np.asarray(g.meshColor).reshape(4))
        if g.meshPath and not _is_primitive(g):
            path = _allowed_mesh(str(g.meshPath), roots, src.label)
            if path not in cache:
                cache[path] = _read_mesh(path, roots)
            raw = cache[path]
            source = path
        else:
            prim = _primitive(g)
            if prim is None:
                warnings.warn(f"viz: visual {g.name!r} has a geometry type playback cannot "
                              f"draw ({type(g.geometry).__name__}); it is left out", stacklevel=2)
                continue
            source, raw = prim
            scale = np.ones(3)
        parts = _group_by_colour(raw, scale, override if g.overrideMaterial or not g.meshPath
                                 else None)
        if parts:
            out.append(VisualObject(name=str(g.name), index=i, source=source, parts=tuple(parts)))
    return out


# ------------------------------------------------------------------------ helpers
def _is_primitive(g: Any) -> bool:
    import coal

    return isinstance(g.geometry, coal.ShapeBase) and not isinstance(g.geometry, coal.ConvexBase)


def _trimesh() -> Any:
    try:
        import trimesh
    except ImportError:
        raise DependencyMissingError(
            "viz: trimesh is not installed (pip install 'tddob[viz]')") from None
    return trimesh


def _inside_any(real: str, roots: tuple[str, ...]) -> bool:
    return any(real == r or real.startswith(r.rstrip(os.sep) + os.sep) for r in roots)


def _allowed_mesh(path: str, roots: tuple[str, ...], label: str) -> str:
    """``path`` with symlinks resolved, refused unless it lies inside one of ``roots``."""
    real = os.path.realpath(path)
    if not _inside_any(real, roots):
        from tddob.model.urdf_check import PATH_CHARS, _short

        raise MeshPathError(f"{label}: mesh {_short(path, PATH_CHARS)} lies outside the URDF's "
                            "folder and the package dirs (symlinks followed)")
    return real


def _rooted_resolver(path: str, roots: tuple[str, ...]) -> Any:
    """A trimesh resolver for a mesh's textures/materials that opens files inside ``roots`` only."""
    from trimesh.resolvers import FilePathResolver

    class _Rooted(FilePathResolver):  # type: ignore[misc]
        def absolute(self, name: str) -> Any:  # every get() goes through this
            real = os.path.realpath(os.path.join(self.parent, str(name).strip()))
            if not _inside_any(real, roots):
                raise ValueError(f"{str(name)[:4096]!r} lies outside the robot's folders")
            return Path(real)

        def namespaced(self, namespace: str) -> Any:
            return _Rooted(os.path.join(self.parent, namespace))

    return _Rooted(path)


def _read_mesh(path: str, roots: tuple[str, ...],
               ) -> list[tuple[np.ndarray, np.ndarray, tuple[float, ...]]]:
    """(vertices, faces, rgba) of every sub-mesh of a mesh file, scene transforms applied.

    ``path`` is already resolved and checked; the files the mesh itself refers to
    (textures, ``.mtl``) are read through a resolver confined to ``roots``.
    """
    trimesh = _trimesh()
    try:
        scene = trimesh.load(path, force="scene", resolver=_rooted_resolver(path, roots))
    except Exception as e:  # trimesh raises many kinds (ValueError, KeyError, collada errors)
        raise URDFError(f"viz: cannot read mesh {path} ({type(e).__name__}: {e})") from e
    out = []
    for m in scene.dump():
        if not isinstance(m, trimesh.Trimesh) or len(m.faces) == 0:
            continue
        # Collada keeps a vertex per face corner (normals, uv); the viewer recomputes
        # normals anyway, so merging positions shrinks the page (panda: 372k -> ~70k)
        m.merge_vertices(merge_tex=True, merge_norm=True)
        out.append((np.asarray(m.vertices, dtype=float), np.asarray(m.faces, dtype=np.int64),
                    _colour_of(m)))
    return out


def _colour_of(m: Any) -> tuple[float, ...]:
    """A sub-mesh's main colour as rgba in [0, 1] (its material's, else its vertex colours')."""
    grey = (0.75, 0.75, 0.75, 1.0)
    v = m.visual
    c = None
    try:
        if getattr(v, "kind", None) == "texture" or hasattr(v, "material"):
            mat = v.material
            c = getattr(mat, "main_color", None)
            if c is None and hasattr(mat, "diffuse"):
                c = mat.diffuse
        else:
            c = v.main_color
    except (AttributeError, ValueError, IndexError):
        c = None
    if c is None:
        return grey
    c = np.asarray(c, dtype=float).reshape(-1)
    if c.size < 3:
        return grey
    if c.max() > 1.0:
        c = c / 255.0
    alpha = float(c[3]) if c.size >= 4 else 1.0
    return (float(c[0]), float(c[1]), float(c[2]), alpha)


def _group_by_colour(raw: list[tuple[np.ndarray, np.ndarray, tuple[float, ...]]], scale: np.ndarray,
                     override: tuple[float, ...] | None) -> list[MeshPart]:
    groups: dict[tuple[float, ...], list[tuple[np.ndarray, np.ndarray]]] = {}
    for V, F, rgba in raw:
        key = override if override is not None else tuple(round(x, 4) for x in rgba)
        groups.setdefault(key, []).append((V, F))
    parts = []
    for rgba, items in groups.items():
        offset = 0
        Vs, Fs = [], []
        for V, F in items:
            Vs.append(V * scale)
            Fs.append(F + offset)
            offset += len(V)
        parts.append(MeshPart(vertices=np.vstack(Vs).astype(np.float32),
                              faces=np.vstack(Fs).astype(np.uint32),
                              rgba=(rgba[0], rgba[1], rgba[2], rgba[3])))
    return parts


def _primitive(g: Any) -> tuple[str, list[tuple[np.ndarray, np.ndarray, tuple[float, ...]]]] | None:
    import coal

    trimesh = _trimesh()
    c = trimesh.creation
    geom = g.geometry
    if isinstance(geom, coal.Box):
        kind, m = "box", c.box(extents=2.0 * np.asarray(geom.halfSide, dtype=float))
    elif isinstance(geom, coal.Capsule):
        kind, m = "capsule", c.capsule(height=2.0 * geom.halfLength, radius=geom.radius,
                                       count=[32, 16])
    elif isinstance(geom, coal.Cylinder):
        kind, m = "cylinder", c.cylinder(radius=geom.radius, height=2.0 * geom.halfLength,
                                         sections=40)
    elif isinstance(geom, coal.Cone):
        m = c.cone(radius=geom.radius, height=2.0 * geom.halfLength, sections=40)
        m.apply_translation([0.0, 0.0, -geom.halfLength])  # coal's cone is centred on its axis
        kind = "cone"
    elif isinstance(geom, coal.Sphere):
        kind, m = "sphere", c.icosphere(subdivisions=3, radius=geom.radius)
    elif isinstance(geom, coal.Ellipsoid):
        m = c.icosphere(subdivisions=3, radius=1.0)
        m.apply_scale(np.asarray(geom.radii, dtype=float))
        kind = "ellipsoid"
    else:
        return None
    rgba = tuple(float(x) for x in np.asarray(g.meshColor).reshape(4))
    return kind, [(np.asarray(m.vertices, dtype=float), np.asarray(m.faces, dtype=np.int64), rgba)]
