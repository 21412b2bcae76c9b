"""The judgment of a run: its verdict, drawn from the run and from the analysis' modes.

* :mod:`tddob.judgment.verdict`: :class:`Verdict` (settling, growing, oscillating,
  saturated, diverged, ...) from the error envelope beside the linear prediction.
"""

from tddob.judgment.verdict import Verdict

__all__ = ["Verdict"]
