"""The project's error tree.

Every error tddob raises on purpose derives from :class:`TddobError`, and also from
the built-in exception that fits, so ``except ValueError`` keeps working for callers
that do not know tddob. Messages are one line: the parameter, what was expected, and
what arrived (and the valid choices where there is a list).
"""

from __future__ import annotations

from collections.abc import Iterable

__all__ = [
    "TddobError",
    "ConfigError",
    "ShapeError",
    "UnknownNameError",
    "DependencyMissingError",
    "URDFError",
    "URDFNotFoundError",
    "URDFParseError",
    "URDFStructureError",
    "FloatingBaseError",
    "NoMovableJointError",
    "MimicJointError",
    "InertialError",
    "SingularMassMatrixError",
    "MeshPathError",
    "MeshNotFoundError",
    "ReferenceLimitError",
    "SimulationError",
    "closest_first",
]


class TddobError(Exception):
    """Root of every error tddob raises on purpose."""


class ConfigError(TddobError, ValueError):
    """A parameter has the wrong value (range, sign, finiteness, choice)."""


class ShapeError(ConfigError):
    """An array has the wrong shape."""


class UnknownNameError(TddobError, LookupError):
    """A name (robot, controller, frame, joint, ...) that does not exist."""

    def __str__(self) -> str:  # LookupError's KeyError-like quoting is not wanted
        return str(self.args[0]) if self.args else ""


class DependencyMissingError(TddobError, ImportError):
    """An optional dependency is not installed; the message names the extra."""


class URDFError(TddobError, ValueError):
    """A robot description that tddob cannot or will not load."""


class URDFNotFoundError(URDFError, FileNotFoundError):
    """The URDF file does not exist."""


class URDFParseError(URDFError):
    """The URDF is not well-formed XML, or is not a URDF at all."""


class URDFStructureError(URDFError):
    """The kinematic tree is broken (missing links, cycles, duplicate names, ...)."""


class FloatingBaseError(URDFStructureError):
    """The root joint is floating or planar: tddob handles fixed-base arms only."""


class NoMovableJointError(URDFStructureError):
    """The model has no revolute, continuous or prismatic joint."""


class MimicJointError(URDFStructureError):
    """A ``<mimic>`` Pinocchio cannot build: a missing or fixed primary, a chain of mimics,
    a primary below its follower, configurations of different sizes."""


class InertialError(URDFError):
    """A link's mass or inertia is non-finite, negative, or not positive semi-definite."""


class SingularMassMatrixError(URDFError):
    """M(q) is singular: some movable subtree carries no mass."""


class MeshPathError(URDFError):
    """A mesh or texture reference that leaves the URDF's folder and the package dirs."""


class MeshNotFoundError(MeshPathError, FileNotFoundError):
    """A mesh or texture reference that is allowed but names no existing file."""


class ReferenceLimitError(ConfigError):
    """A reference trajectory leaves the joint limits."""


class SimulationError(TddobError, RuntimeError):
    """A simulation could not be set up or carried out."""


def closest_first(name: str, choices: Iterable[str]) -> list[str]:
    """Return ``choices`` sorted with the closest matches to ``name`` first."""
    choices = list(choices)
    if not choices:  # difflib refuses n = 0
        return []
    import difflib  # here: the error tree is imported by everything, difflib by few

    close = difflib.get_close_matches(name, choices, n=len(choices), cutoff=0.0)
    return close + [c for c in choices if c not in close]
