"""Controllers: one file each, all behind the information barrier of ``base``.

``build(name, ...)`` constructs a controller by name (the CLI and sweeps use it);
``CONTROLLERS`` describes each one (parameters and defaults) for ``tddob controllers``.
"""

from __future__ import annotations

from tddob.controllers.base import Controller, Measurement, ReferenceSample

__all__ = ["Controller", "Measurement", "ReferenceSample"]
