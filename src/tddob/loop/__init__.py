"""The closed loop: one contract, four strategies.

* :mod:`tddob.loop.config`: the loop's settings (:class:`LoopConfig`) and the protocol checks;
* :mod:`tddob.loop.contract`: the rules every strategy obeys (timing, ZOH, sub-steps,
  saturation, delayed torque, ideal loop, Euler/RK4, logging, divergence, the Result);
* :mod:`tddob.loop.reference`: the readable protocol loop, any controller (the oracle);
* :mod:`tddob.loop.fused`: one arm, any controller with a LinearLaw, from its matrices;
* :mod:`tddob.loop.kernel`: the same in compiled code (:mod:`tddob._kernel`), where built;
* :mod:`tddob.loop.batched`: B arms on (B, nv) arrays (:func:`simulate_batch`);
* :mod:`tddob.loop.step`: the default plant step, chosen for accuracy (``substeps="auto"``);
* :mod:`tddob.loop.convergence`: :func:`check_convergence`, the same run at half the step.

``simulate(..., loop="auto" | "reference" | "fused" | "kernel")`` picks the single-arm strategy;
``metadata["loop"]`` records the one that ran; ``simulate_batch`` runs B arms at once.
"""

from tddob.loop.batched import BatchResult, simulate_batch
from tddob.loop.config import LOOPS, LoopConfig
from tddob.loop.convergence import Convergence, check_convergence
from tddob.loop.single import simulate

__all__ = ["simulate", "simulate_batch", "BatchResult", "LoopConfig", "LOOPS",
           "check_convergence", "Convergence"]
