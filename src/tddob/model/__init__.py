"""The model layer: a robot from a URDF or the catalog, checked, edited, and its M̂.

* :mod:`tddob.model.load`: ``load_robot(name or path)``, the one loader;
* :mod:`tddob.model.robot`: :class:`Robot` (Pinocchio's model: CRBA, RNEA, ABA) and
  :class:`Payload`;
* :mod:`tddob.model.catalog`: the arms ``Robot.from_name`` knows;
* :mod:`tddob.model.urdf_check`: the URDF front door (every refusal is one line);
* :mod:`tddob.model.urdf_edit`: payload / scaled-inertia variants written as URDF;
* :mod:`tddob.model.inertia`: the constant-inertia extractors (M̂) and the TDE condition.

Nothing here knows a controller, a loop or the paper.
"""

from tddob.model import inertia
from tddob.model.load import load_robot
from tddob.model.robot import Payload, Robot

__all__ = ["Robot", "Payload", "load_robot", "inertia"]
