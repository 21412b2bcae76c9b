"""The steady noise floor of a run, predicted from its sensor model through the loop.

A loop with noisy sensors never settles to zero: its error and torque settle to a floor
that the loop itself sets. :func:`noise_floor` predicts that floor from the plant's
:class:`~tddob.plant.Sensors` (``Plant.describe()["sensors"]``) and the exact discrete
closed loop with its noise inputs (:func:`tddob.analysis.frequency.loop_io`):

* the sensors' noise per sample, each independent and white: position N(0, sigma_q^2)
  plus the encoder's quantisation (a step Delta taken as uniform noise, std Delta / sqrt 12,
  the standard linear model), velocity N(0, sigma_v^2), acceleration N(0, sigma_a^2);
* a velocity by differences (``velocity = "difference"``) reads (q_k - q_{k-1}) / T of the
  *measured* positions: its position noise enters the velocity channel as
  (n_k - n_{k-1}) / T, modelled exactly with one more state (the last sample's noise);
* the steady covariance P of the loop driven by them (discrete Lyapunov,
  ``scipy.linalg.solve_discrete_lyapunov``), and from it the RMS of the error e and the
  torque u per joint, and of the torque's increment u_k - u_{k-1} (the chatter the noise
  makes).

The verdict's floor is ``FLOOR_SIGMAS`` x the largest RMS: the largest of a few thousand
Gaussian samples is about 4 sigma, so an envelope under the floor is the noise, not the
loop. An unstable loop has no floor (None).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["noise_floor", "sensor_stds", "FLOOR_SIGMAS"]

#: the envelope (max |e| over a piece) of Gaussian noise, in its RMS
FLOOR_SIGMAS = 5.0


def sensor_stds(sensors: dict[str, Any] | None, nv: int) -> dict[str, np.ndarray] | None:
    """Per-sample std per joint of each noise input (``n_q``, ``n_v``, ``n_a``) and whether
    the velocity is differenced (``difference``: 1.0 or 0.0), or None for exact sensors."""
    if not sensors:
        return None

    def vec(x: Any) -> np.ndarray:
        if x is None:
            return np.zeros(nv)
        return np.broadcast_to(np.asarray(x, dtype=float), (nv,)).astype(float)

    q = vec(sensors.get("position_noise"))
    step = None
    if sensors.get("counts_per_rev"):
        step = np.full(nv, 2 * math.pi / float(sensors["counts_per_rev"]))
    elif sensors.get("resolution") is not None:
        step = vec(sensors["resolution"])
    if step is not None:
        q = np.sqrt(q ** 2 + step ** 2 / 12.0)
    return {"n_q": q, "n_v": vec(sensors.get("velocity_noise")),
            "n_a": vec(sensors.get("acceleration_noise")),
            "difference": np.array(float(sensors.get("velocity") == "difference"))}


def noise_floor(spec: Any, plant: Any, sensors: dict[str, Any] | None) -> dict[str, Any] | None:
    """The predicted steady floor of a loop's error and torque (see the module).

    Args:
        spec: the loop's :class:`~tddob.analysis.spec.LoopSpec` (or a controller).
        plant: the :class:`~tddob.analysis.loops.LinearPlant`.
        sensors: ``Plant.describe()["sensors"]`` (None: exact sensors, no floor).

    Returns:
        None (exact sensors, or an unstable loop), else ``{"error_rms": per joint [rad],
        "torque_rms": per joint [N m], "torque_step_rms": per joint [N m per sample],
        "error_floor": FLOOR_SIGMAS x max error_rms, "torque_floor": FLOOR_SIGMAS x max
        torque_rms, "sources": the per-sample stds used}``.
    """
    from scipy.linalg import solve_discrete_lyapunov

    from tddob.analysis.frequency import loop_io

    nv = plant.nv
    stds = sensor_stds(sensors, nv)
    if stds is None or not any(np.any(stds[k] > 0) for k in ("n_q", "n_v", "n_a")):
        return None
    io = loop_io(spec, plant)
    A = np.asarray(io.A)
    if np.max(np.abs(np.linalg.eigvals(A))) >= 1.0:
        return None
    T = io.T
    N = A.shape[0]
    Bq, Bv, Ba = (io.block("e", k)[1] for k in ("n_q", "n_v", "n_a"))
    Ce = io.block("e", "n_q")[0]
    Cu = io.block("u", "n_q")[0]
    Deq, Dev, Dea = (io.block("e", k)[2] for k in ("n_q", "n_v", "n_a"))
    Duq, Duv, Dua = (io.block("u", k)[2] for k in ("n_q", "n_v", "n_a"))
    sq, sv, sa = (np.diag(stds[k]) for k in ("n_q", "n_v", "n_a"))
    diff = bool(stds["difference"])
    # the state [z; xi] with xi = the last sample's position noise (for a differenced
    # velocity), driven by w = [n_q, n_v, n_a] of unit variance, scaled by the stds;
    # an extra row block gives u_{k-1} (for the increment u_k - u_{k-1})
    if diff:
        Bq_eff, Deq_eff, Duq_eff = Bq + Bv / T, Deq + Dev / T, Duq + Duv / T
        Axi_z = -Bv / T  # xi's effect on z+
        Cxi_e, Cxi_u = -Dev / T, -Duv / T
    else:
        Bq_eff, Deq_eff, Duq_eff = Bq, Deq, Duq
        Axi_z, Cxi_e, Cxi_u = np.zeros((N, nv)), np.zeros((nv, nv)), np.zeros((nv, nv))
    # augmented state s = [z; xi; u_prev]
    n_s = N + 2 * nv
    As = np.zeros((n_s, n_s))
    As[:N, :N] = A
    As[:N, N:N + nv] = Axi_z
    As[N + nv:, :N] = Cu
    As[N + nv:, N:N + nv] = Cxi_u
    Bw = np.zeros((n_s, 3 * nv))
    Bw[:N] = np.hstack([Bq_eff @ sq, Bv @ sv, Ba @ sa])
    Bw[N:N + nv, :nv] = sq if diff else 0.0
    Bw[N + nv:] = np.hstack([Duq_eff @ sq, Duv @ sv, Dua @ sa])
    P = solve_discrete_lyapunov(As, Bw @ Bw.T, method="bilinear")
    Ce_s = np.hstack([Ce, Cxi_e, np.zeros((nv, nv))])
    De = np.hstack([Deq_eff @ sq, Dev @ sv, Dea @ sa])
    Cu_s = np.hstack([Cu, Cxi_u, np.zeros((nv, nv))])
    Du = np.hstack([Duq_eff @ sq, Duv @ sv, Dua @ sa])
    Cd_s = Cu_s - np.hstack([np.zeros((nv, N + nv)), np.eye(nv)])

    def rms(C: np.ndarray, D: np.ndarray) -> np.ndarray:
        return np.sqrt(np.maximum(np.diag(C @ P @ C.T + D @ D.T), 0.0))

    e, u, du = rms(Ce_s, De), rms(Cu_s, Du), rms(Cd_s, Du)
    return {"error_rms": e.tolist(), "torque_rms": u.tolist(), "torque_step_rms": du.tolist(),
            "error_floor": FLOOR_SIGMAS * float(e.max()),
            "torque_floor": FLOOR_SIGMAS * float(u.max()),
            "sources": {k: stds[k].tolist() for k in ("n_q", "n_v", "n_a")},
            "velocity_difference": diff}
