"""A fixed-base robot arm: a Pinocchio model behind a small, checked API.

The Robot is the *plant's* truth: M(q) by CRBA, h(q, v) by RNEA, forward dynamics by
ABA. Controllers never receive it (see ``tddob.controllers.base``).

Configurations ``q`` are Pinocchio configurations, shape (nq,); velocities,
accelerations and torques are (nv,). For a continuous joint nq = 2 (cos, sin) while
nv = 1; :meth:`Robot.coordinates` / :meth:`Robot.configuration` convert to and from the
(nv,) joint coordinates that encoders, controllers and references use.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from tddob import _validate as val
from tddob.errors import (
    ConfigError,
    MimicJointError,
    NoMovableJointError,
    SingularMassMatrixError,
    UnknownNameError,
    URDFParseError,
    URDFStructureError,
    closest_first,
)
from tddob.model.urdf_check import (
    ParserFailure,
    UrdfSource,
    check_model,
    check_urdf,
    package_search_dirs,
    pinocchio_call,
    read_urdf,
    tip_locks,
)

__all__ = ["Robot", "Payload", "forward_dynamics_function", "lock_spec"]

#: locked joints: names (locked at neutral), or name -> position (joint coordinate; also
#: written "name=position" in a list)
Locks = Sequence[str] | Mapping[str, float]


@dataclass(frozen=True)
class Payload:
    """A rigid payload attached to a frame (model mismatch for the plant).

    Attributes:
        mass: [kg], > 0.
        frame: the frame it is fixed to.
        com: (3,) its centre of mass in that frame [m].
        inertia: (3, 3) its rotational inertia about its COM [kg m^2] (PSD).
    """

    mass: float
    frame: str
    com: tuple[float, float, float] = (0.0, 0.0, 0.0)
    inertia: tuple[tuple[float, ...], ...] = ((0.0, 0.0, 0.0),) * 3

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "mass", val.positive_scalar("mass", self.mass))
        if not isinstance(self.frame, str) or not self.frame:
            raise ConfigError(f"frame: expected a frame name, got {self.frame!r}")
        s(self, "com", tuple(float(x) for x in val.finite_array("com", self.com, (3,))))
        I = val.psd_inertia("inertia", self.inertia)
        s(self, "inertia", tuple(tuple(float(x) for x in row) for row in I))


class Robot:
    """A fixed-base arm loaded from a URDF (use :meth:`from_urdf` or :meth:`from_name`).

    Attributes:
        name: the catalog name, or the URDF's robot name.
        model: the Pinocchio model (after locking joints).
        data: a Pinocchio data for it (the methods below use it; not thread-safe).
        nq, nv: configuration and velocity dimensions.
        joint_names: (nv-ordered) names of the movable joints.
        source: the URDF text and its origin; package_dirs: where meshes resolve.
        locked_joints: joints locked (at neutral, or at ``lock_positions``), including
            the ones a ``tip`` locked and the followers of a locked mimicked joint.
        lock_positions: the locked joints held elsewhere than neutral (name -> position).
        mimic_joints: follower -> primary of the mimic joints (a follower has nv = 0: its
            q is multiplier * q_primary + offset; it is no control input).
        variant: a short description of applied model variants ('' for the nominal arm).
    """

    def __init__(self, model: pin.Model, *, name: str, source: UrdfSource,
                 package_dirs: Sequence[str] = (), locked_joints: Sequence[str] = (),
                 variant: str = "", lock_positions: Mapping[str, float] | None = None) -> None:
        self.model = model
        self.data = model.createData()
        self.name = name
        self.source = source
        self.package_dirs = tuple(str(p) for p in package_dirs)
        self.locked_joints = tuple(locked_joints)
        self.lock_positions = dict(lock_positions or {})
        self.variant = variant
        self._fd = forward_dynamics_function(model)
        self._check_mass_matrix()

    # ------------------------------------------------------------------ loading
    @classmethod
    def from_urdf(cls, path_or_xml: str | Path, *, package_dirs: Sequence[str | Path] | None = None,
                  locked_joints: Locks | None = None, tip: str | None = None,
                  name: str | None = None) -> Robot:
        """Load and validate a fixed-base arm.

        Args:
            path_or_xml: a URDF file path, or the URDF text itself.
            package_dirs: folders that ``package://`` mesh paths resolve against (only
                needed for drawing). Searched first; then, for each package the URDF
                names, a folder of that name among the URDF's ancestors (or one holding
                it with a ``package.xml``) and in ``ROS_PACKAGE_PATH``; without
                package_dirs the URDF's folder is searched too.
            locked_joints: joints to lock: names (at neutral), a mapping name ->
                position, or "name=position" strings (positions are joint coordinates,
                inside the joint's limits). Locking a mimicked joint locks its followers.
            tip: a link; every movable joint not on the chain from the root to it is
                locked (at neutral, or at its position in ``locked_joints``).
            name: the robot's name (defaults to the URDF's ``<robot name>``).

        Raises:
            URDFError: a subclass naming the file and the offending element.
            UnknownNameError: a locked joint or a tip that does not exist.
        """
        source = read_urdf(path_or_xml)
        names, positions = lock_spec(locked_joints)
        if tip is not None:
            names += tuple(j for j in tip_locks(source, tip) if j not in names)
        search = package_search_dirs(source)
        if package_dirs is None:
            dirs = [str(source.path.parent)] if source.path is not None else []
        else:
            dirs = [str(p) for p in package_dirs]
        dirs += [d for d in search if d not in dirs]
        summary = check_urdf(source, names, package_dirs=dirs)
        locked = names + tuple(j for j in summary.locked if j not in names)
        mimic = bool(summary.mimics) or any(j not in names for j in summary.locked)
        try:
            full, console = pinocchio_call(pin.buildModelFromXML, source.xml, mimic=mimic)
        except ParserFailure as e:
            if not isinstance(e.error, (ValueError, RuntimeError)):
                raise e.error from None
            err = MimicJointError if mimic else URDFParseError
            why = (" (Pinocchio needs a mimicked joint before its followers in the tree)"
                   if mimic else "")
            raise err(f"{source.label}: Pinocchio's parser refused it ({e.reason()}){why}"
                      ) from e.error
        check_model(full, source, summary, console=console)
        _set_armature(full, source.xml, source.label)
        model = _lock(full, locked, source.label, positions, summary.mimics)
        return cls(model, name=name or full.name or "robot", source=source,
                   package_dirs=dirs, locked_joints=locked, lock_positions=positions)

    @classmethod
    def from_name(cls, name: str, *, locked_joints: Locks | None = None,
                  tip: str | None = None) -> Robot:
        """Load a robot by catalog name (``tddob robots`` lists them).

        ``locked_joints`` are added to the catalog arm's own locks (the Panda's fingers
        stay locked when you lock one more joint), as :func:`tddob.model.load.load_robot`
        and the CLI's ``--lock`` do; ``tip`` locks every joint off the chain to that link.
        """
        from tddob.model import catalog

        if not isinstance(name, str):
            raise ConfigError(f"name: expected a robot name (str), got {type(name).__name__}")
        e = catalog.entry(name)
        names, positions = lock_spec(locked_joints)
        own = tuple(j for j in e.locked_joints if j not in names)
        locks: dict[str, float | None] = {j: None for j in own}
        locks.update({j: positions.get(j) for j in names})
        spec = [j if p is None else f"{j}={p!r}" for j, p in locks.items()]
        return cls.from_urdf(e.path(), package_dirs=e.package_dirs(), locked_joints=spec,
                             tip=tip, name=e.name)

    # --------------------------------------------------------------- structure
    @property
    def nq(self) -> int:
        return int(self.model.nq)

    @property
    def nv(self) -> int:
        return int(self.model.nv)

    @property
    def joint_names(self) -> list[str]:
        """The movable joints, nv order (a mimic joint's follower, nv = 0, is not one).
        Listed once per model object (8 us on the Panda through Pinocchio's joint list;
        read twice a run), as :func:`tddob.loop.outcome.robot_facts` keeps a Robot's facts."""
        m = self.model
        hit = self.__dict__.get("_joint_names")
        if hit is None or hit[0] is not m or hit[1] != m.njoints:
            hit = self._joint_names = (m, m.njoints, tuple(
                m.names[j] for j in range(1, m.njoints) if m.joints[j].nv > 0))
        return list(hit[2])

    @property
    def mimic_joints(self) -> dict[str, str]:
        """Follower -> primary of each mimic joint of the model."""
        m = self.model
        return {m.names[f]: m.names[p] for f, p in zip(m.mimicking_joints, m.mimicked_joints,
                                                       strict=True)}

    @property
    def frame_names(self) -> list[str]:
        return [f.name for f in self.model.frames]

    @property
    def continuous_mask(self) -> np.ndarray:
        """(nv,) True where the joint is continuous (nq = 2, nv = 1)."""
        mask = np.zeros(self.nv, dtype=bool)
        for j in range(1, self.model.njoints):
            jm = self.model.joints[j]
            if jm.nq != jm.nv:
                mask[jm.idx_v: jm.idx_v + jm.nv] = True
        return mask

    @property
    def position_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper), each (nv,) in joint coordinates; ±inf for continuous joints."""
        lo = np.full(self.nv, -np.inf)
        hi = np.full(self.nv, np.inf)
        for j in range(1, self.model.njoints):
            jm = self.model.joints[j]
            if jm.nq == jm.nv:
                sq, sv = slice(jm.idx_q, jm.idx_q + jm.nq), slice(jm.idx_v, jm.idx_v + jm.nv)
                lo[sv] = self.model.lowerPositionLimit[sq]
                hi[sv] = self.model.upperPositionLimit[sq]
        # URDFs without a usable <limit> give Pinocchio's huge defaults, or lower == upper
        # (a range that would pin the joint): report both as unlimited
        none = (lo < -1e10) | (hi > 1e10) | (lo >= hi)
        lo[none] = -np.inf
        hi[none] = np.inf
        return lo, hi

    @property
    def velocity_limits(self) -> np.ndarray:
        """(nv,) [rad/s or m/s]; inf where the URDF gives none (0 or missing)."""
        v = np.array(self.model.velocityLimit, dtype=float)
        v[(v <= 0) | (v > 1e10)] = np.inf
        return v

    @property
    def effort_limits(self) -> np.ndarray:
        """(nv,) [N m or N]; inf where the URDF gives none (0 or missing)."""
        e = np.array(self.model.effortLimit, dtype=float)
        e[(e <= 0) | (e > 1e10)] = np.inf
        return e

    # ------------------------------------------------------------- configurations
    def neutral(self) -> np.ndarray:
        """The neutral configuration, (nq,)."""
        return pin.neutral(self.model)

    def coordinates(self, q: np.ndarray) -> np.ndarray:
        """Joint coordinates (nv,) of a configuration (nq,) (angles for continuous joints)."""
        return pin.difference(self.model, pin.neutral(self.model), self._q(q))

    def configuration(self, theta: Any) -> np.ndarray:
        """The configuration (nq,) of joint coordinates theta (nv,)."""
        theta = val.finite_array("theta", theta, (self.nv,))
        return pin.integrate(self.model, pin.neutral(self.model), theta)

    def random_coordinates(self, rng: np.random.Generator) -> np.ndarray:
        """Uniform joint coordinates (nv,) inside the limits ([-pi, pi] where unlimited)."""
        if not isinstance(rng, np.random.Generator):
            raise ConfigError(f"rng: expected a numpy.random.Generator "
                              f"(np.random.default_rng(seed)), got {type(rng).__name__}")
        lo, hi = self.position_limits
        lo = np.where(np.isfinite(lo), lo, -np.pi)
        hi = np.where(np.isfinite(hi), hi, np.pi)
        return rng.uniform(lo, hi)

    def random_configuration(self, rng: np.random.Generator) -> np.ndarray:
        """A configuration (nq,) uniform inside the joint limits, drawn from ``rng``."""
        return self.configuration(self.random_coordinates(rng))

    # ------------------------------------------------------------------ dynamics
    def mass_matrix(self, q: Any) -> np.ndarray:
        """M(q), (nv, nv), by CRBA, symmetrised (Pinocchio fills the upper triangle)."""
        M = pin.crba(self.model, self.data, self._q(q))
        return np.triu(M) + np.triu(M, 1).T

    def nonlinear_effects(self, q: Any, v: Any) -> np.ndarray:
        """h(q, v) = C(q, v) v + G(q), (nv,), by RNEA with zero acceleration."""
        return pin.nonLinearEffects(self.model, self.data, self._q(q), self._v(v, "v")).copy()

    def gravity(self, q: Any) -> np.ndarray:
        """G(q), (nv,) [N m]."""
        return pin.computeGeneralizedGravity(self.model, self.data, self._q(q)).copy()

    def forward_dynamics(self, q: Any, v: Any, tau: Any) -> np.ndarray:
        """q̈ = M(q)^-1 (tau - h(q, v)), (nv,), by ABA (CRBA and a linear solve for a
        model with mimic joints: Pinocchio's ABA has none)."""
        return np.array(self._fd(self.model, self.data, self._q(q), self._v(v, "v"),
                                 self._v(tau, "tau")))

    def inverse_dynamics(self, q: Any, v: Any, a: Any) -> np.ndarray:
        """tau = M(q) a + h(q, v), (nv,), by RNEA."""
        return pin.rnea(self.model, self.data, self._q(q), self._v(v, "v"),
                        self._v(a, "a")).copy()

    # ------------------------------------------------------------------ variants
    def with_payload(self, mass: float, frame: str | None = None, *,
                     com: Sequence[float] = (0.0, 0.0, 0.0),
                     inertia: Any = None) -> Robot:
        """A new Robot carrying a rigid payload at ``frame`` (default: the last frame).

        The payload's spatial inertia is expressed in the frame's parent joint and added
        to that joint's body in the Pinocchio model (the URDF text is left as it was).
        """
        mass = val.positive_scalar("mass", mass)
        com_arr = val.finite_array("com", com, (3,))
        I = val.psd_inertia("inertia", np.zeros((3, 3)) if inertia is None else inertia)
        frame = frame if frame is not None else self.model.frames[len(self.model.frames) - 1].name
        if not isinstance(frame, str):
            raise ConfigError(f"frame: expected a frame name (str), got {type(frame).__name__}")
        if not self.model.existFrame(frame):
            names = closest_first(frame, self.frame_names)
            raise UnknownNameError(
                f"frame: unknown frame {frame!r}; frames (closest first): {', '.join(names[:12])}")
        f = self.model.frames[self.model.getFrameId(frame)]
        model = pin.Model(self.model)
        body = pin.Inertia(mass, com_arr, 0.5 * (I + I.T))
        model.inertias[f.parentJoint] = model.inertias[f.parentJoint] + f.placement.act(body)
        tag = f"payload {mass:g} kg at {frame}"
        return Robot(model, name=self.name, source=self.source, package_dirs=self.package_dirs,
                     locked_joints=self.locked_joints, variant=_join(self.variant, tag),
                     lock_positions=self.lock_positions)

    def with_scaled_inertia(self, scale: Any) -> Robot:
        """A new Robot whose link masses and inertias are scaled (scalar or per joint).

        Body i (the one moved by joint i of :attr:`joint_names`) gets mass and rotational
        inertia times ``scale[i]``, its COM unchanged (a mimic follower's body takes its
        primary's); edited in the Pinocchio model.
        """
        s = val.joint_vector("scale", scale, self.nv, minimum=0.0, strict=True)
        model = pin.Model(self.model)
        of_joint = dict(zip(self.joint_names, s, strict=True))
        primary = self.mimic_joints
        for j in range(1, model.njoints):  # a follower's body takes its primary's scale
            k = of_joint[primary.get(model.names[j], model.names[j])]
            Y = model.inertias[j]
            model.inertias[j] = pin.Inertia(Y.mass * k, Y.lever, Y.inertia * k)
        tag = f"inertia x{s[0]:g}" if np.all(s == s[0]) else f"inertia x{np.round(s, 3).tolist()}"
        return Robot(model, name=self.name, source=self.source, package_dirs=self.package_dirs,
                     locked_joints=self.locked_joints, variant=_join(self.variant, tag),
                     lock_positions=self.lock_positions)

    # ------------------------------------------------------------------ helpers
    def describe(self) -> dict[str, Any]:
        """A JSON-ready summary (DOF, joints, limits)."""
        lo, hi = self.position_limits

        def fin(x: np.ndarray) -> list[float | None]:
            return [float(v) if np.isfinite(v) else None for v in x]

        return {
            "name": self.name, "variant": self.variant, "nq": self.nq, "nv": self.nv,
            "joints": self.joint_names, "locked_joints": list(self.locked_joints),
            "lock_positions": dict(self.lock_positions), "mimic_joints": self.mimic_joints,
            "position_lower": fin(lo), "position_upper": fin(hi),
            "velocity_limit": fin(self.velocity_limits), "effort_limit": fin(self.effort_limits),
            "continuous": self.continuous_mask.tolist(),
            "total_mass": float(sum(Y.mass for Y in self.model.inertias)),
        }

    def __repr__(self) -> str:
        v = f", {self.variant}" if self.variant else ""
        return f"Robot({self.name!r}, nq={self.nq}, nv={self.nv}{v})"

    def _q(self, q: Any) -> np.ndarray:
        return val.finite_array("q", q, (self.nq,))

    def _v(self, v: Any, name: str) -> np.ndarray:
        return val.finite_array(name, v, (self.nv,))

    def _check_mass_matrix(self) -> None:
        rng = np.random.default_rng(0)
        for k in range(4):
            q = self.neutral() if k == 0 else self.random_configuration(rng)
            where = f"{self.source.label}: M(q) at q = {np.round(q, 4).tolist()}"
            with np.errstate(all="ignore"):
                M = self.mass_matrix(q)
            if not np.all(np.isfinite(M)):
                raise SingularMassMatrixError(f"{where} is not finite (the masses or inertias "
                                              "overflow double precision)")
            d = np.diag(M)
            scale = max(float(np.max(d)), 1e-300)
            try:
                L = np.linalg.cholesky(M)
                ok = float(np.min(np.diag(L)) ** 2) > 1e-12 * scale
            except np.linalg.LinAlgError:
                ok = False
            if not ok:
                bad = [self.joint_names[i] for i in range(self.nv) if d[i] <= 1e-12 * scale]
                if bad and all(d[i] <= 1e-300 for i in range(self.nv)
                               if self.joint_names[i] in bad):
                    raise SingularMassMatrixError(
                        f"{where} is singular (no mass moved by {bad}): some movable subtree "
                        "carries no mass")
                raise SingularMassMatrixError(
                    f"{where} is numerically singular (diagonal from {float(np.min(d)):.3g} to "
                    f"{float(np.max(d)):.3g}{f', smallest at {bad}' if bad else ''}): the "
                    "masses/inertias span too many orders of magnitude")


def _join(a: str, b: str) -> str:
    return f"{a}; {b}" if a else b


DRAKE_NS = "http://drake.mit.edu"


def reflected_inertias(xml: str) -> dict[str, float]:
    """Joint name -> rotor inertia x gear ratio^2 [kg m^2] from ``<transmission>`` elements.

    Read from Drake's URDF extension (``drake:rotor_inertia`` and ``drake:gear_ratio``
    inside ``<transmission><actuator>``; the ratio defaults to 1), the one URDF convention
    for a geared actuator's reflected rotor inertia. Joints without one are absent.
    """
    import xml.etree.ElementTree as ET

    try:
        root = ET.fromstring(xml)
    except ET.ParseError:
        return {}

    def value(act: ET.Element, tag: str, default: float | None) -> float | None:
        el = act.find(f"{{{DRAKE_NS}}}{tag}")
        if el is None:
            el = act.find(f"drake:{tag}")  # a file that forgot xmlns:drake
        return default if el is None else float(el.get("value", "nan"))

    out: dict[str, float] = {}
    for tr in root.iter("transmission"):
        joint, act = tr.find("joint"), tr.find("actuator")
        if joint is None or act is None:
            continue
        try:
            jm, n = value(act, "rotor_inertia", None), value(act, "gear_ratio", 1.0)
        except ValueError:
            jm, n = float("nan"), 1.0
        if jm is not None and n is not None:
            out[str(joint.get("name"))] = jm * n * n
    return out


def _set_armature(model: pin.Model, xml: str, label: str) -> None:
    """Put the URDF's reflected rotor inertias into ``model.armature`` (M(q) += diag)."""
    refl = reflected_inertias(xml)
    if not refl:
        return
    arm = np.array(model.armature, dtype=float)
    for name, value in refl.items():
        if not model.existJointName(name):
            raise URDFParseError(f"{label}: a transmission names joint {name!r}, which the "
                                 "model does not have")
        if not (np.isfinite(value) and value >= 0.0):
            raise URDFParseError(f"{label}: transmission of {name!r}: expected a rotor "
                                 f"inertia >= 0 and a finite gear ratio, got {value!r}")
        j = model.joints[model.getJointId(name)]
        arm[j.idx_v:j.idx_v + j.nv] = value
    model.armature = arm


def lock_spec(locked_joints: Locks | None) -> tuple[tuple[str, ...], dict[str, float]]:
    """(names, name -> position) of ``locked_joints``: names, a mapping name -> position,
    or "name=position" strings."""
    if isinstance(locked_joints, Mapping):
        items = list(locked_joints.items())
        names = val.names("locked_joints", [k for k, _ in items], "joint names")
        return names, {k: _position(k, v) for k, v in items}
    names = val.names("locked_joints", locked_joints, "joint names")
    out: list[str] = []
    positions: dict[str, float] = {}
    for item in names:
        joint, eq, value = item.partition("=")
        if eq:
            joint = joint.strip()
            positions[joint] = _position(joint, value.strip(), item)
        if joint not in out:
            out.append(joint)
    return tuple(out), positions


def _position(joint: str, value: Any, item: str | None = None) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        x = float("nan")
    if not np.isfinite(x) or isinstance(value, bool):
        got = repr(item) if item is not None else repr(value)
        raise ConfigError(f"locked_joints: expected JOINT or JOINT=POSITION (a finite "
                          f"number) for {joint!r}, got {got}"[:300])
    return x


def forward_dynamics_function(model: pin.Model) -> Callable[..., np.ndarray]:
    """``fd(model, data, q, v, tau) -> q̈``: ``pin.aba``, or CRBA + RNEA and a linear
    solve for a model with mimic joints (Pinocchio's ABA refuses them)."""
    if len(model.mimicking_joints) == 0:
        return pin.aba  # type: ignore[no-any-return]

    def fd(model: pin.Model, data: pin.Data, q: np.ndarray, v: np.ndarray,
           tau: np.ndarray) -> np.ndarray:
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        return np.linalg.solve(M, tau - pin.nonLinearEffects(model, data, q, v))

    return fd


def _lock(model: pin.Model, locked: Sequence[str], label: str,
          positions: Mapping[str, float] | None = None,
          mimics: Mapping[str, str] | None = None) -> pin.Model:
    if not locked:
        return model
    ids = []
    for name in locked:
        if not model.existJointName(name):
            names = closest_first(name, [model.names[j] for j in range(1, model.njoints)])
            raise UnknownNameError(
                f"locked_joints: {label} has no joint {name!r}; joints (closest first): "
                f"{', '.join(names)}")
        ids.append(model.getJointId(name))
    free = [model.names[j] for j in range(1, model.njoints)
            if j not in ids and model.joints[j].nv > 0]
    if not free:
        names = [model.names[j] for j in range(1, model.njoints)]
        raise NoMovableJointError(
            f"locked_joints: {label}: locking {list(locked)} leaves no movable joint "
            f"(the model has {len(names)}: {names[:8]})")
    q_ref = pin.neutral(model)
    lo, hi = model.lowerPositionLimit, model.upperPositionLimit
    for name, p in (positions or {}).items():
        if name not in locked:
            continue
        jm = model.joints[model.getJointId(name)]
        if jm.nq == 0:
            raise ConfigError(f"locked_joints: {name!r} mimics another joint: it has no "
                              "position of its own (give its primary's)")
        if jm.nq == 2:  # continuous: (cos, sin)
            q_ref[jm.idx_q:jm.idx_q + 2] = np.cos(p), np.sin(p)
            continue
        a, b = float(lo[jm.idx_q]), float(hi[jm.idx_q])
        if a < b and not (a <= p <= b):
            raise ConfigError(f"locked_joints: {name!r} at {p!r} is outside its limits "
                              f"[{a:g}, {b:g}]")
        q_ref[jm.idx_q] = p
    try:
        return pin.buildReducedModel(model, ids, q_ref)
    except (ValueError, RuntimeError) as e:
        joints = {model.names[j] for j in range(1, model.njoints)}
        clash = sorted({f.name for f in model.frames
                        if f.name in joints and f.type != pin.FrameType.JOINT})
        why = (f"joint {clash[0]!r} has the name of a link, which Pinocchio's "
               "buildReducedModel cannot tell apart (rename the joint)") if clash else \
            " ".join(str(e).split())[:160]
        raise URDFStructureError(f"locked_joints: {label}: cannot lock {list(locked)}: "
                                 f"{why}") from e
