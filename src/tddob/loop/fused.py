"""The fused strategy: one arm, any controller with a :class:`~tddob.controllers.linear.LinearLaw`.

The contract of :mod:`tddob.loop.contract` with the controller replaced by its law's
matrices. Every sampling instant is one row of a chunk buffer (blocks of nv, then the
law's state)::

    QD VD AD MQ MV MA | SG DD TH V A | F TC TA DH UA | X

(reference; measured q, v, a; friction's nonlinear part g(v), disturbance, true state,
acceleration; friction, tau_cmd, tau_applied, d_hat, the torque ABA sees; the law's state
for the *next* instant). The signals u = [QD..MA] are the law's :data:`SIGNALS`, so the
stretch from X of the previous row to A of this row is [x; u; ...]: the law's outputs
and friction are one product [F TC] = G1 (stage 1), the rest [DH UA X+] another from
the stretch up to TA (stage 2). Without saturation and ideal loop both are one product.
With exact sensors the law's q, v columns read TH, V (no copy). The semi-implicit Euler
update is one product [TH V]+ = P [TH V A] into the next row; sub-steps, RK4 and the
sensors, accelerometer and ideal loop call the shared contract (:class:`Arm`,
:class:`~tddob.plant.SensorState`): the same code as the reference loop.
The reference and the disturbance are evaluated per chunk; divergence is tested per
chunk (rows after the first bad one are discarded); the log is filled per chunk.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from tddob.controllers.linear import SIGNALS, LinearLaw
from tddob.loop.config import LoopConfig
from tddob.loop.contract import Arm, Log, divergence, progress_bar, warn_ideal_saturation

__all__ = ["run_fused", "law_of"]

CHUNK = 64
(QD, VD, AD, MQ, MV, MA, SG, DD, TH, V, A, F, TC, TA, DH, UA) = range(16)
NB = 16  # blocks before X
_LOGGED = {"theta": TH, "v": V, "a": A, "tau_cmd": TC, "tau_applied": TA, "q_ref": QD,
           "v_ref": VD, "a_ref": AD, "friction": F, "disturbance": DD}


def law_of(controller: Any) -> LinearLaw | None:
    """The controller's one-arm LinearLaw, or None (then only the reference loop runs it)."""
    law = getattr(controller, "law", None)
    if isinstance(law, LinearLaw) and law.batch is None:
        return law
    return None


def _gains(law: LinearLaw, arm: Arm, exact: bool, merged: bool) -> dict[str, np.ndarray]:
    """G1 ([F TC] from [X; QD..A]), G2 ([DH UA X+] from [X; QD..TA]) or the merged G
    ([F TC TA DH UA X+] from [X; QD..A]), the accelerometer's Gm (UM from [TA DH UA X;
    QD..V] of the previous and this row) and the Euler P."""
    n, nx = law.nv, law.nx
    I = np.eye(n)
    cin = nx + (TA + 1) * n  # columns of [X; QD..TA]

    def col(blk: int) -> slice:  # a block of this row in [X; QD..TA]
        return slice(nx + blk * n, nx + (blk + 1) * n)

    remap = {"q": TH, "v": V} if exact else {}
    Cy, Dy, Fy = law.C, law.D, law.F
    out = np.zeros(((UA - F + 1) * n + nx, cin))  # rows: blocks F, TC, TA, DH, UA; X+

    def row(blk: int) -> slice:
        return slice((blk - F) * n, (blk - F + 1) * n)

    fk = arm.fric
    if fk is not None:
        out[row(F), col(SG)] = np.diag(fk.level)
        out[row(F), col(V)] = np.diag(fk.Fv)
    xrows = slice((UA - F + 1) * n, (UA - F + 1) * n + nx)
    for rows, Cm, Dm, Em in ((row(TC), Cy[:n], Dy[:n], None),
                             (slice(row(DH).start, row(DH).start + Cy.shape[0] - n), Cy[n:],
                              Dy[n:], Fy[n:]),
                             (xrows, law.A, law.B, law.E)):
        out[rows, :nx] = Cm
        for i, s in enumerate(SIGNALS):
            out[rows, col(remap.get(s, QD + i))] += Dm[:, i * n:(i + 1) * n]
        if Em is not None:
            out[rows, col(TA)] = Em
    out[row(UA), col(TA)] = I
    out[row(UA), col(DD)] = I
    out[row(UA)] -= out[row(F)]
    g: dict[str, np.ndarray] = {}
    if merged:  # TA = TC: substitute the TC rows for the TA columns, then drop them
        out[row(TA)] = out[row(TC)]
        ta = out[:, col(TA)].copy()
        out[:, col(TA)] = 0.0
        out += ta @ out[row(TA)]
        g["G"] = np.ascontiguousarray(out[:, :nx + (A + 1) * n])
    else:
        g["G1"] = np.ascontiguousarray(out[:(TC - F + 1) * n, :nx + (A + 1) * n])
        g["G2"] = np.ascontiguousarray(out[(DH - F) * n:])
    # the accelerometer: UM = TA_prev - f + d over [TA DH UA X | QD .. V] (prev | this row)
    off = (UA - TA + 1) * n + nx  # where this row's QD starts in that stretch
    Gm = np.zeros((n, off + (V + 1) * n))
    Gm[:, :n] = I
    Gm[:, off + DD * n:off + (DD + 1) * n] = I
    Gm[:, off + SG * n:off + (V + 1) * n] -= out[row(F), nx + SG * n:nx + (V + 1) * n]
    g["Gm"] = Gm
    h = arm.cfg.h
    P = np.zeros((2 * n, 3 * n))
    P[:n, :n] = I
    P[:n, n:2 * n] = h * I
    P[:n, 2 * n:] = (h * h) * I
    P[n:, n:2 * n] = I
    P[n:, 2 * n:] = h * I
    g["P"] = P
    return g


class _Chunk:
    """The chunk buffer and the per-row views the loop unpacks (``fast``: only those of the
    tight loop: no sensors, accelerometer, saturation, ideal loop or sub-steps)."""

    def __init__(self, R: int, n: int, nx: int, fast: bool) -> None:
        self.W = W = NB * n + nx
        self.C = np.zeros((R + 2, W))
        flat = self.C.reshape(-1)
        self.n, self.nx, self.R = n, nx, R

        def b(i: int, blk: int, nb: int = 1) -> np.ndarray:
            return flat[i * W + blk * n:i * W + (blk + nb) * n]

        def stretch(i: int, end: int) -> np.ndarray:  # X of row i-1 .. block end of row i
            return flat[(i - 1) * W + NB * n:i * W + (end + 1) * n]

        self.d_rows = [b(i, DD) for i in range(1, R + 1)]
        self.rows: list[tuple[np.ndarray, ...]] = []
        self.fast_rows: list[tuple[np.ndarray, ...]] = []  # the tight loop's (a prefix)
        for i in range(1, R + 1):
            common = (stretch(i, A), flat[i * W + F * n:(i + 1) * W], b(i, V), b(i, SG),
                      b(i, TH), b(i, UA), b(i, A), b(i, TH, 3), b(i + 1, TH, 2))
            self.fast_rows.append(common)
            if fast:
                continue
            self.rows.append(common + (
                stretch(i, TA), b(i, F, 2), flat[i * W + DH * n:(i + 1) * W], b(i, TC),
                b(i, TA), b(i, F), b(i, DD), b(i, MQ), b(i, MV), b(i, MA),
                flat[(i - 1) * W + TA * n:i * W + (V + 1) * n], b(i + 1, TH), b(i + 1, V),
                b(i - 1, TA)))

    def block(self, blk: int, r: int, step: int = 1, first: int = 0) -> np.ndarray:
        n = self.n
        return self.C[1 + first:r + 1:step, blk * n:(blk + 1) * n]


def run_fused(arm: Arm, plant: Any, controller: Any, law: LinearLaw, reference: Any,
              cfg: LoopConfig, theta0: np.ndarray, v_init: np.ndarray, G: Any,
              rng: np.random.Generator | None, robot_name: str) -> tuple[Log, dict[str, Any]]:
    """Run the loop with the law's matrices; returns the log and the outcome (as
    :func:`~tddob.loop.reference.run_reference`). The controller is only reset (which
    validates q0, v0): after the run it is in its reset state."""
    n, nx = arm.nv, law.nx
    controller.reset(theta0.copy(), v_init.copy())
    sensors = plant.start_sensors(cfg.T, rng, law.acceleration == "sensor")
    lim_c = law.tau_limit
    clip = arm.lim is not None or lim_c is not None
    merged = not clip and G is None and not arm.drive_on
    euler1 = cfg.substeps == 1 and cfg.integrator == "euler"
    plain = sensors is None and law.acceleration is None and euler1 and not arm.iface
    fast = merged and plain
    # with torque limits but nothing else in the way, each chunk first runs the tight loop
    # as if nothing saturated, and only a chunk where a torque exceeded a limit is run
    # again through the saturating path (the limits are usually a safety net)
    optimistic = plain and not merged and G is None
    g = _gains(law, arm, sensors is None, merged)
    g_fast = _gains(law, arm, True, True) if optimistic else g
    lim_all = None if not optimistic else (
        lim_c if arm.lim is None else arm.lim if lim_c is None else np.minimum(arm.lim, lim_c))
    R = min(CHUNK, cfg.n + 1)
    ch = _Chunk(R, n, nx, fast)
    C = ch.C
    C[0, NB * n:] = law.initial_state(theta0, v_init)
    C[1, TH * n:(TH + 1) * n] = theta0
    C[1, V * n:(V + 1) * n] = v_init
    logbook = Log(cfg.n_rows, n, d_hat=law.has_estimate)
    logbook.seen[()] = law.has_estimate
    out: dict[str, Any] = {"diverged_at": None, "message": "completed", "saturated": 0,
                           "steps_done": cfg.n}
    bar = progress_bar(cfg, f"simulate {robot_name}")
    k0 = 0
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        while k0 <= cfg.n:
            r = min(R, cfg.n + 1 - k0)
            ts = np.arange(k0, k0 + r) * cfg.T
            _chunk_inputs(ch, reference, arm, ts, r)
            sat = None
            before = C[:r + 2].copy() if optimistic else None
            if fast or optimistic:
                _fast_steps(ch, r, arm, g if fast else g_fast)
            if fast or (optimistic and not (np.abs(ch.block(TC, r)) > lim_all).any()):
                pass  # (no torque reached a limit: the tight loop's chunk is exact)
            else:
                if before is not None:  # the chunk as it was before the tight pass: its
                    C[:r + 2] = before  # unsaturated values may have overflowed, and an
                    # inf times a zero coefficient of the saturating products is NaN
                sat = _steps(ch, r, k0, ts, arm, g, law, sensors, G, merged, lim_c)
            end = _chunk_end(ch, r, k0, cfg, out)
            if sat is not None and G is not None and clip:
                hits = np.flatnonzero(sat[:end])
                if hits.size and out["saturated"] == 0:
                    warn_ideal_saturation(float(ts[hits[0]]))
                out["saturated"] += int(hits.size)
            _log_chunk(logbook, ch, ts, k0, end, cfg.log_every, law.has_estimate)
            if bar is not None:
                bar.update(min(r, cfg.n - bar.n))
            if out["diverged_at"] is not None:
                break
            k0 += r
            C[0] = C[r]  # the previous instant of the next chunk
            C[1, TH * n:(V + 1) * n] = C[r + 1, TH * n:(V + 1) * n]
    if bar is not None:
        bar.close()
    return logbook, out


def _chunk_inputs(ch: _Chunk, reference: Any, arm: Arm, ts: np.ndarray, r: int) -> None:
    """The reference and the disturbance of every row of the chunk."""
    n = ch.n
    qd, vd, ad = reference.evaluate(ts)
    ch.C[1:r + 1, QD * n:(QD + 3) * n] = np.concatenate((qd, vd, ad), axis=1)
    if arm.dist is not None:
        for i in range(r):
            arm.dist(float(ts[i]), ch.d_rows[i])


def _fast_steps(ch: _Chunk, r: int, arm: Arm, g: dict[str, Any]) -> None:
    """The tight loop: g(v), one product for [F TC TA DH UA X+], ABA, the Euler product."""
    model, data, aba, put = arm.model, arm.data, arm.fd, np.positive
    rows = ch.fast_rows
    ctrl, euler = g["G"].dot, g["P"].dot
    fk = arm.fric
    if arm.vector_space and fk is not None:
        # the hard sign is one ufunc call (np.sign(v, out)): skip the kernel's method
        nonlinear = np.sign if fk.plain and fk.smooth is None else fk.nonlinear
        for x_a, y_all, v, sg, th, ua, a, tva, tv_next in rows[:r]:
            nonlinear(v, sg)
            ctrl(x_a, out=y_all)
            put(aba(model, data, th, v, ua), a)
            euler(tva, out=tv_next)
    elif arm.vector_space:
        for x_a, y_all, v, _sg, th, ua, a, tva, tv_next in rows[:r]:
            ctrl(x_a, out=y_all)
            put(aba(model, data, th, v, ua), a)
            euler(tva, out=tv_next)
    else:
        config = arm.config
        for x_a, y_all, v, sg, th, ua, a, tva, tv_next in rows[:r]:
            if fk is not None:
                fk.nonlinear(v, sg)
            ctrl(x_a, out=y_all)
            put(aba(model, data, config(th), v, ua), a)
            euler(tva, out=tv_next)


def _steps(ch: _Chunk, r: int, k0: int, ts: np.ndarray, arm: Arm, g: dict[str, Any],
           law: LinearLaw, sensors: Any, G: Any, merged: bool, lim_c: Any) -> np.ndarray:
    """The r instants of one chunk; returns where the ideal loop's torque was clipped."""
    model, data = arm.model, arm.data
    aba, put = arm.fd, np.positive
    fk = arm.fric
    # the hard sign is one ufunc call (np.sign(v, out)): skip the kernel's method
    nonlinear = (None if fk is None else np.sign if fk.plain and fk.smooth is None
                 else fk.nonlinear)
    euler = (g["P"].dot if arm.cfg.substeps == 1 and arm.cfg.integrator == "euler"
             and arm.late is None else None)
    grav, drive = arm.grav, arm.drive_on
    G_: Any = g.get("G")
    G1: Any = g.get("G1")
    G2: Any = g.get("G2")
    Gm: Any = g["Gm"]
    # saturation as two ufuncs each (np.clip's Python wrapper costs ~2 us a call)
    lim = arm.lim
    neg: Any = None if lim is None else -lim
    neg_c: Any = None if lim_c is None else -lim_c
    minimum, maximum = np.minimum, np.maximum
    accel = law.acceleration == "sensor"
    vs = arm.vector_space
    config = arm.config
    sat = np.zeros(r, dtype=bool)
    for i in range(r):
        (x_a, y_all, v, sg, th, ua, a, tva, tv_next, x_ta, y1, y2, tc, ta, f, d, mq, mv, ma,
         um_in, th_next, v_next, ta_prev) = ch.rows[i]
        k = k0 + i
        if sensors is not None:
            if k == 0:
                sensors.reset(th, v, mq, mv)
            else:
                sensors.read(th, v, mq, mv)
        if nonlinear is not None:
            nonlinear(v, sg)
        gk = arm.gravity(th)  # the drive's own g(q_k) (zeros without)
        if accel:  # the accelerometer: a_k^- under tau(t - T)
            um = Gm.dot(um_in)
            if grav:
                um += arm.g_prev
            a_minus = aba(model, data, th if vs else config(th), v, um)
            if sensors is None:
                put(a_minus, ma)
            else:
                sensors.read_acceleration(a_minus, ma)
        if merged:
            G_.dot(x_a, out=y_all)
        else:
            G1.dot(x_a, out=y1)
            if lim_c is not None:
                minimum(tc, lim_c, out=tc)
                maximum(tc, neg_c, out=tc)
            if G is not None:
                put(arm.ideal_torque(th, v, G, tc, f, d), tc)
            if lim is not None:
                minimum(tc, lim, out=ta)
                maximum(ta, neg, out=ta)
                if G is not None:
                    sat[i] = bool(np.any(ta != tc))
            else:
                put(tc, ta)
            if drive:  # the drive: a missed cycle holds, the rate limit clips
                arm.drive(k, ta, ta_prev)
            G2.dot(x_ta, out=y2)
        if grav:
            ua += gk
        put(aba(model, data, th if vs else config(th), v, ua), a)
        if euler is not None:
            euler(tva, out=tv_next)
        else:
            put(th, th_next)
            put(v, v_next)
            arm.advance(th_next, v_next, a, ta + gk if grav else ta, float(ts[i]), k,
                        ta_prev + gk if grav else ta_prev)
    return sat


def _chunk_end(ch: _Chunk, r: int, k0: int, cfg: LoopConfig, out: dict[str, Any]) -> int:
    """Rows of this chunk before the first bad state (all r when none); records it."""
    Qc, Vc = ch.block(TH, r), ch.block(V, r)
    bad = ~(np.isfinite(Qc).all(axis=1) & np.isfinite(Vc).all(axis=1))
    bad |= np.abs(Qc).max(axis=1) > cfg.q_bound
    bad |= np.abs(Vc).max(axis=1) > cfg.v_bound
    if not bad.any():
        return r
    end = int(np.argmax(bad))
    kb = k0 + end
    t = kb * cfg.T
    why = divergence(Qc[end], Vc[end], cfg.q_bound, cfg.v_bound)
    out.update(diverged_at=t, steps_done=kb,
               message=f"diverged at t = {t:.6g} s (step {kb}): {why}")
    return end


def _log_chunk(logbook: Log, ch: _Chunk, ts: np.ndarray, k0: int, end: int, every: int,
               dhat: bool) -> None:
    first = (-k0) % every
    m = len(range(first, end, every))
    row = logbook.rows
    for name, blk in _LOGGED.items():
        logbook.fields[name][row:row + m] = ch.block(blk, end, every, first)
    if dhat and logbook.d_hat is not None:
        logbook.d_hat[row:row + m] = ch.block(DH, end, every, first)
    logbook.t[row:row + m] = ts[first:end:every]
    logbook.rows = row + m
