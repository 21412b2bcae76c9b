"""The verdict on one run: does the loop settle, error *and* torque, and does the analysis agree?

``success`` alone would only say that a run did not cross the divergence bounds; a loop
that grows at +0.6 1/s looks fine for a few seconds, one pinned at its torque limits or
chattering between them holds its error with the actuator. The verdict reads the whole
run, over a *fit window*:

1. the fit window is the second half of the part of the run in which the reference is at
   rest (v_ref = a_ref = 0 from some instant to the end), or the second half of the run when
   the reference moves to the end (or rests for less than a fifth of it); it is cut into
   ``N_WINDOWS`` equal pieces;
2. **the error's evidence**: per piece the envelope max_j max_t |x_j(t)| of x = e and of
   x = ė = v_ref - v, and the least-squares slope r of ln(envelope) against the pieces'
   centres (envelope ~ exp(r t)), over all pieces and over the last half of them (a slow
   growth under a decaying transient shows late, in |e| and |ė| at once: the smaller of
   their two late rates counts). The run's ``rate`` is the
   **worst** of those (the largest growth factor r x span), not the best; only an |e|
   that creeps up while |ė| decays by more than ``GROWTH_FACTOR`` over the window (an
   error settling to a steady offset, PD under gravity) is not counted as growth;
3. **the torque's evidence** (:mod:`tddob.judgment.torque`): the fraction of samples at the
   limit, the torque's step per sample against the effort limit (chatter), its swing and
   the rate of its variation;
4. **the noise floor** (:mod:`tddob.judgment.noise`): the error and torque floor the
   sensors' noise sets through the loop, predicted by the analysis (the legacy 3 x position
   noise when there is no analysis). An envelope that ends under the floor is bounded
   noise, never growth;
5. the kind, in this order: ``"diverged"`` (stopped at the divergence bounds);
   ``"saturated"`` (the torque clipped at ``SATURATED`` or more of the window's samples:
   pinned at its limits; or still clipped at ``SATURATED_LAST`` of the last piece);
   ``"chattering"`` when the torque chatters (below) and reaches its limits (the actuator
   bounds the loop); ``"growing"`` (the worst rate grows the envelope by more than
   ``GROWTH_FACTOR`` over its span and the envelope ends above the floor; or the torque's
   variation does); ``"chattering"`` (the torque steps by ``torque.CHATTER`` or more of its
   limit per sample, RMS, without reaching it: a linear loop ringing); ``"oscillating"``
   (a limit cycle: neither growing nor decaying by that factor, swinging about its mean
   in the last piece by at least half the envelope, at least ``MIN_CROSSINGS``
   crossings, larger than the floor and ``REL_OSCILLATION`` of the run's largest |e|; its
   amplitude and frequency are given); ``"settling"`` otherwise; ``"undetermined"`` with
   fewer than ``MIN_SAMPLES`` samples in the window;
6. **the analysis decides what the run cannot** (:func:`run_verdict`, with the prediction
   of :mod:`tddob.judgment.prediction`): the loop as integrated (the exact ZOH loop, and
   the loop with the run's own integrator and step). A run that does not grow while the
   analysis predicts a growth g > 0 that its window cannot show (g x span < ln 1e4: from
   an excitation 1e4 below the transient the mode has not surfaced) is
   ``"undetermined"``, with the run length that would show it. Where the two disagree
   with the run long enough, the verdict says which evidence it trusts and why
   (``trust``); an instability that only the integrated loop has is the integrator's
   (``cause = "integrator"``), never the controller's.

The kinds keep their old names where they mean the same (settling, growing, oscillating,
saturated, diverged, undetermined); ``chattering`` is new. ``stable`` is settling or
oscillating.

Everything here is pure (arrays and dicts in, a frozen :class:`Verdict` out) except
:func:`run_verdict` with a Robot (the prediction needs M(q)).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from tddob.judgment.causes import diagnose
from tddob.judgment.prediction import predict
from tddob.judgment.torque import (
    CHATTER,
    TorqueRows,
    line_slope,
    piece_centres,
    torque_numbers,
    torque_rows,
    torque_rows_batch,
)

if TYPE_CHECKING:
    from tddob.model.robot import Robot

__all__ = ["Verdict", "KINDS", "STABLE_KINDS", "UNSTABLE_KINDS", "envelope_verdict",
           "predict", "run_verdict", "fit_window", "fit_starts",
           "Evidence", "evidence", "batch_evidence", "diagnose", "GROWTH_FACTOR", "N_WINDOWS",
           "MIN_SAMPLES", "MIN_CROSSINGS", "REL_OSCILLATION", "SHOWN_GROWTH"]

KINDS = ("settling", "growing", "oscillating", "saturated", "chattering", "diverged",
         "undetermined")
#: the kinds of a loop that holds (the run's evidence of a stable loop)
STABLE_KINDS = ("settling", "oscillating")
#: the kinds of a loop that does not (a growth, or one bounded only by the actuator)
UNSTABLE_KINDS = ("growing", "diverged", "saturated", "chattering")
#: the fraction of saturated samples in the fit window from which a run is "saturated"
SATURATED = 0.5
#: ... or in its last piece (still pinned at the end)
SATURATED_LAST = 0.2
#: growth (or decay) by more than this factor over the fit window counts as a trend
GROWTH_FACTOR = 1.2
#: ln of the growth a predicted mode needs over the window to have surfaced in the run
SHOWN_GROWTH = math.log(1e4)
#: pieces the fit window is cut into
N_WINDOWS = 10
#: fewest samples in the fit window for a verdict
MIN_SAMPLES = 20
#: fewest crossings of the mean, in the last piece, for "oscillating"
MIN_CROSSINGS = 4
#: the envelope below which a loop counts as settled whatever its trend [rad or m]
ABS_FLOOR = 1e-9
#: an oscillation smaller than this fraction of the run's largest |e| is "settling"
REL_OSCILLATION = 1e-4


@dataclass(frozen=True)
class Verdict:
    """What the run's evidence (and, where it applies, the analysis) says.

    Attributes:
        kind: one of ``KINDS``.
        rate: the worst evidence's envelope rate r [1/s] (envelope ~ exp(r t)); NaN when
            not fitted.
        window: (start, end) of the fit window [s].
        envelope: (first, last) piece's envelope max |e| [rad or m].
        freq: oscillation frequency from the crossings of the mean in the last piece
            [Hz] (NaN when fewer than two crossings).
        saturated: fraction of the window's samples at which the torque was clipped.
        predicted: the analysis' prediction at the run's configuration (``stable``,
            ``rho``, ``growth`` [1/s], ``freq`` [Hz], ``q``, ``controller``, and
            ``integrated``: the loop with the run's integrator), or None.
        note: why there is no prediction, or what it leaves out.
        amplitude: half the peak-to-peak error of the last piece on its largest joint
            [rad or m] (a limit cycle's amplitude).
        rates: the evidence's rates [1/s]: ``error``, ``error_late``, ``error_rate``,
            ``error_rate_late`` (ė), ``torque``, and ``worst`` (which one decided).
        torque: :func:`tddob.judgment.torque.torque_evidence`'s numbers, or None.
        floor: the noise floor used: ``error_floor`` [rad], ``source`` ("analysis",
            "sensors" or "none"), and the analysis' ``error_rms`` / ``torque_rms`` per joint.
        cause: ``"integrator"`` (the exact loop is stable, the integrated one is not),
            ``"actuator"`` (the torque limits hold the loop), or "".
        trust: which evidence decided where run and analysis disagree, and why.
        needs: for an ``undetermined`` run the analysis predicts to grow: the run length
            [s] that would show it (NaN otherwise).
    """

    kind: str
    rate: float = math.nan
    window: tuple[float, float] = (math.nan, math.nan)
    envelope: tuple[float, float] = (math.nan, math.nan)
    freq: float = math.nan
    saturated: float = 0.0
    predicted: dict[str, Any] | None = None
    note: str = ""
    amplitude: float = math.nan
    rates: dict[str, Any] = field(default_factory=dict)
    torque: dict[str, Any] | None = None
    floor: dict[str, Any] | None = None
    cause: str = ""
    trust: str = ""
    needs: float = math.nan

    @property
    def stable(self) -> bool:
        """True when the run settled or holds a steady oscillation (not growing, not
        diverged, not held by its actuator, not undetermined)."""
        return self.kind in STABLE_KINDS

    @property
    def settles(self) -> bool:
        """True when error and torque both settle (kind ``settling``)."""
        return self.kind == "settling"

    @property
    def agrees(self) -> bool | None:
        """Whether the prediction's stable/unstable matches the run (None: no prediction or
        an undetermined run). The prediction compared is the loop as it ran (with the run's
        integrator) when known; an unstable prediction agrees with a run held by its
        actuator (saturated, chattering)."""
        if self.predicted is None or self.kind == "undetermined":
            return None
        return _pred_stable(self.predicted) == self.run_stable

    @property
    def run_stable(self) -> bool:
        """The run's own evidence of a stable loop: settling, oscillating, or a chatter
        that never reached the torque limit (a linear loop ringing, not held by its
        actuator)."""
        linear_chatter = (self.kind == "chattering" and self.torque is not None
                          and not self.torque.get("at_limit"))
        return self.kind in STABLE_KINDS or linear_chatter

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (NaN and inf as None, so that a saved Result equals the loaded one).
        json_ready builds every container anew, so the fields are read as they are (no
        dataclasses.asdict: its deep copy was most of this method's cost)."""
        from tddob.io import json_ready

        return dict(json_ready({f.name: getattr(self, f.name) for f in fields(self)}))

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Verdict:
        names = {f.name for f in fields(cls)}
        kw = {k: v for k, v in d.items() if k in names}
        for k in ("rate", "freq", "saturated", "amplitude", "needs"):
            if k in kw:
                kw[k] = math.nan if kw[k] is None else float(kw[k])
        for k in ("window", "envelope"):
            if k in kw:
                kw[k] = tuple(math.nan if x is None else float(x) for x in kw[k])
        if kw.get("rates") is None:
            kw.pop("rates", None)
        return cls(**kw)

    def text(self) -> str:
        """One line: the kind and its numbers, the torque, the floor, the prediction, and
        which evidence decided."""
        s = self.kind
        if self.kind == "undetermined":
            if math.isfinite(self.needs) and self.predicted is not None:
                g = _pred_growth(self.predicted)
                s = (f"undetermined at this length: the analysis predicts {g:+.3g} 1/s; "
                     f"run >= {self.needs:.3g} s")
            elif not math.isfinite(self.rate):
                s = "undetermined (too few samples at rest to fit the error envelope)"
        if math.isfinite(self.rate):
            s += f" (error envelope {self.rate:+.3g} 1/s"
            if self.kind == "growing" and self.rate > 0:
                s += f", doubling every {math.log(2) / self.rate:.3g} s"
            if self.kind == "oscillating":
                s += f", a limit cycle of amplitude {self.amplitude:.3g}"
                if math.isfinite(self.freq):
                    s += f" at {self.freq:.3g} Hz"
            s += f", {self.envelope[1]:.3g} at the end"
            fl = self.floor or {}
            if fl.get("error_floor") and self.envelope[1] <= fl["error_floor"]:
                s += f", within the {fl.get('source')} noise floor {fl['error_floor']:.3g}"
            s += ")"
        tq = self.torque
        if tq and tq.get("chatter") is not None and math.isfinite(tq["chatter"]):
            bits = []
            if tq.get("at_limit", 0) > 0:
                bits.append(f"at its limit {100 * tq['at_limit']:.0f} % of the window")
            j = int(tq.get("chatter_joint", 0))
            lim = (tq.get("limit") or [None])[j]
            step = (tq.get("step_rms") or [math.nan])[j]
            if lim and tq["chatter"] >= 0.1 * CHATTER:
                bits.append(f"stepping {step:.3g} N m per sample on joint {j + 1} "
                            f"({100 * tq['chatter']:.2g} % of its {lim:.4g} N m limit)")
            if tq.get("swing") is not None and math.isfinite(tq["swing"]) and \
                    tq["swing"] >= 0.1:
                bits.append(f"swinging {100 * tq['swing']:.0f} % of limit-to-limit at the end")
            fl = self.floor or {}
            if fl.get("torque_rms"):
                bits.append(f"the sensor noise predicts {max(fl['torque_rms']):.3g} N m RMS")
            if bits:
                s += "; torque " + ", ".join(bits)
        p = self.predicted
        if p is not None:
            s += (f"; analysis at q = {_short(p.get('q'))}: "
                  f"{'stable' if p.get('stable') else 'UNSTABLE'}, rho = {p['rho']:.6g}, "
                  f"growth {p['growth']:+.3g} 1/s")
            integ = p.get("integrated")
            if integ and integ.get("stable") != p.get("stable"):
                s += (f" (with the run's {integ['integrator']} at h = {integ['h']:.3g} s: "
                      f"{'stable' if integ['stable'] else 'UNSTABLE'}, growth "
                      f"{integ['growth']:+.3g} 1/s)")
            if p.get("fragile"):
                s += f"; FRAGILE: {', '.join(p.get('fragile_why') or [])}"
        if self.trust:
            s += f"; {self.trust}"
        elif p is not None and self.agrees is False:
            s += f" (the run disagrees: the analysis is {self.note})"
        return s


def _pred_stable(p: dict[str, Any]) -> bool:
    integ = p.get("integrated")
    return bool(integ["stable"] if integ else p.get("stable"))


def _pred_growth(p: dict[str, Any]) -> float:
    integ = p.get("integrated")
    return float(integ["growth"] if integ else p["growth"])


def fit_window(t: np.ndarray, v_ref: np.ndarray, a_ref: np.ndarray) -> tuple[int, int]:
    """[start, end) rows of the fit window (see the module docstring)."""
    n = int(t.size)
    rest = max(_last_nonzero_row(v_ref), _last_nonzero_row(a_ref)) + 1
    if n - rest < n // 5:
        rest = 0
    return rest + (n - rest) // 2, n


def fit_starts(v_ref: np.ndarray, a_ref: np.ndarray) -> np.ndarray:
    """:func:`fit_window`'s start of each of B runs at once, from v_ref, a_ref (B, N, nv)."""
    n = v_ref.shape[1]
    rest = np.maximum(_last_nonzero_rows(v_ref), _last_nonzero_rows(a_ref)) + 1
    rest = np.where(n - rest < n // 5, 0, rest)
    return rest + (n - rest) // 2


def _last_nonzero_rows(x: np.ndarray) -> np.ndarray:
    """:func:`_last_nonzero_row` of each x[b] of x (B, N, nv)."""
    B, _, nv = x.shape
    nz = x.reshape(B, -1) != 0.0
    last = (nz.shape[1] - 1 - nz[:, ::-1].argmax(axis=1)) // nv
    return np.where(nz.any(axis=1), last, -1)


def _last_nonzero_row(x: np.ndarray) -> int:
    """The last row of x (N, nv) with a nonzero (or NaN) entry, -1 when none (one search
    from the end of the flat array: a per-row any() over nv columns costs ten times more)."""
    x = np.asarray(x)
    nz = x.reshape(-1) != 0.0
    if not nz.any():
        return -1
    return (nz.size - 1 - int(nz[::-1].argmax())) // x.shape[1]


def _envelope_rate(centres: np.ndarray, env: np.ndarray, floor: float) -> float:
    """The least-squares slope of ln(max(env, floor)) against the pieces' centres (NaN with
    fewer than two pieces or no time between them)."""
    if env.size < 2 or centres[-1] <= centres[0]:
        return math.nan
    return line_slope(centres, np.log(np.maximum(env, floor)))


def _envelope(x: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Per piece [edges[i], edges[i + 1]) (none empty): max over its rows and joints of |x|
    (per joint first: a max along rows of nv columns is the slow direction)."""
    return np.maximum.reduceat(np.abs(x), edges[:-1], axis=0).max(axis=1)


def _rates(centres: np.ndarray, span: float, env: np.ndarray, env_d: np.ndarray | None,
           floor: float) -> tuple[dict[str, float], float, str, float, bool]:
    """(the rates, the worst rate, which evidence it is, its growth factor r x span,
    whether that evidence's envelope ends above where its fit starts) from the envelopes
    of e and ė per piece. The late fits are over the last half of the pieces
    (``N_WINDOWS // 2`` on)."""
    h = N_WINDOWS // 2
    r_e = _envelope_rate(centres, env, floor * 1e-3)
    r_el = _envelope_rate(centres[h:], env[h:], floor * 1e-3)
    rates = {"error": r_e, "error_late": r_el}
    envs = {"error": env, "error_late": env[h:]}
    if env_d is not None:
        rates["error_rate"] = _envelope_rate(centres, env_d, ABS_FLOOR)
        rates["error_rate_late"] = _envelope_rate(centres[h:], env_d[h:], ABS_FLOOR)
        envs.update(error_rate=env_d, error_rate_late=env_d[h:])
    creep = (env_d is not None and math.isfinite(rates["error_rate"])
             and rates["error_rate"] * span < -math.log(GROWTH_FACTOR))
    # the whole window: |e| (unless it creeps to an offset) and |ė|, each on its own
    cands = {k: (r, r * span, bool(envs[k][-1] > envs[k][0])) for k, r in rates.items()
             if math.isfinite(r) and not k.endswith("late") and not (creep and k == "error")}
    # its last half: a growth that surfaces under a transient shows in |e| and |ė| at once
    # (the smaller of their two rates counts)
    lates = [k for k in ("error_late", "error_rate_late") if k in rates
             and math.isfinite(rates[k])]
    if lates:
        lo = min(lates, key=lambda k: rates[k])
        hi = max(lates, key=lambda k: rates[k])
        cands[hi] = (rates[lo], rates[lo] * span / 2,
                     all(bool(envs[k][-1] > envs[k][0]) for k in lates))
    if not cands:
        return rates, math.nan, "", 0.0, False
    worst = max(cands, key=lambda k: cands[k][1])
    r, trend, rises = cands[worst]
    return rates, r, worst, trend, rises


@dataclass
class Evidence:
    """What a run's rows say before any threshold, floor or limit: the reductions
    :func:`envelope_verdict` reads over the fit window (rows [start, N) cut into
    ``N_WINDOWS`` pieces at ``edges``), from :func:`evidence` (one run: the readable form)
    or :func:`batch_evidence` (the arms of a batch at once: the same numbers)."""

    start: int
    edges: np.ndarray
    window: tuple[float, float]
    span: float
    centres: np.ndarray
    env: np.ndarray  # max |e| per piece
    env_d: np.ndarray | None  # max |ė| per piece (None without a finite ė)
    freq: float  # from the crossings of the mean in the last piece, on its widest joint
    amplitude: float
    swing_peak: float  # that joint's largest |e - its mean| in the last piece
    crossings: int
    e_peak: float  # the largest |e| of the whole run
    torque: TorqueRows | None


def evidence(t: Any, e: Any, de: Any = None, *, start: int = 0, tau: Any = None,
             tau_cmd: Any = None) -> Evidence | None:
    """The :class:`Evidence` of one run (the arguments as :func:`envelope_verdict`'s); None
    with fewer than ``MIN_SAMPLES`` rows in the window or a non-finite error there."""
    t = np.asarray(t, dtype=float)
    n = t.size - start
    if n < MIN_SAMPLES:
        return None
    e_all = np.asarray(e, dtype=float).reshape(t.size, -1)
    e = e_all[start:]
    tw = t[start:]
    if not np.all(np.isfinite(e)):
        return None
    edges = np.linspace(0, n, N_WINDOWS + 1).astype(int)
    dw = None
    if de is not None:
        dw = np.asarray(de, dtype=float).reshape(t.size, -1)[start:]
        if not np.all(np.isfinite(dw)):
            dw = None
    span = float(tw[-1] - tw[0])
    centres = piece_centres(tw, edges)
    last = e[edges[-2]:]
    swing = last - last.mean(axis=0)
    j = int(np.argmax(np.abs(swing).max(axis=0)))
    crossings = int(np.count_nonzero(np.diff(np.signbit(swing[:, j]))))
    piece = float(tw[-1] - tw[edges[-2]])
    freq = crossings / (2 * piece) if crossings >= 2 and piece > 0 else math.nan
    amplitude = float(0.5 * (last[:, j].max() - last[:, j].min()))
    rows = None
    if tau is not None:
        tau_w = np.ascontiguousarray(np.asarray(tau, dtype=float)[start:])
        rows = torque_rows(tau_w, None if tau_cmd is None else
                           np.asarray(tau_cmd, dtype=float)[start:], edges)
    return Evidence(start, edges, (float(tw[0]), float(tw[-1])), span, centres,
                    _envelope(e, edges), None if dw is None else _envelope(dw, edges), freq,
                    amplitude, float(np.abs(swing[:, j]).max()), crossings,
                    float(np.abs(e_all).max()), rows)


def batch_evidence(t: np.ndarray, e: np.ndarray, de: np.ndarray, tau: np.ndarray,
                   tau_cmd: np.ndarray, start: int) -> list[Evidence | None]:
    """:func:`evidence` of B runs at once: t (N,) the instants they share, e, de, tau,
    tau_cmd (B, N, nv), one fit window from ``start``: the same numbers from reductions over
    the rows axis of the stacked arrays, in fewer passes over them (each piece's max |x|
    as |max(max x, -min x)|, which also says whether the piece is finite: a NaN or an inf
    reaches the piece's max or min). None for an arm whose window holds a non-finite e or
    ė (its own :func:`evidence` says what it is). A few arms at a time keep the arrays in
    cache (:func:`tddob.loop.outcome.batch_given` takes 8)."""
    B, N, _ = e.shape
    n = N - start
    if n < MIN_SAMPLES or B == 0:
        return [None] * B
    tw = t[start:]
    edges = np.linspace(0, n, N_WINDOWS + 1).astype(int)
    span = float(tw[-1] - tw[0])
    centres = piece_centres(tw, edges)
    cuts = start + edges[:-1]
    if start:  # the rows before the window as one more piece (for the run's largest |e|)
        cuts = np.concatenate(([0], cuts))
    peak_e = _piece_peaks(e, cuts)  # (B, pieces)
    env, env_d = peak_e[:, -N_WINDOWS:], _piece_peaks(de, start + edges[:-1])
    ok = np.isfinite(env).all(axis=1) & np.isfinite(env_d).all(axis=1)
    e_peak = peak_e.max(axis=1).tolist()
    last = e[:, start + edges[-2]:]
    swing = last - last.mean(axis=1)[:, None]
    j = np.abs(swing).max(axis=1).argmax(axis=1)
    arm = np.arange(B)
    sj, lj = swing[arm, :, j], last[arm, :, j]  # (B, rows of the last piece)
    crossings = np.count_nonzero(np.diff(np.signbit(sj), axis=1), axis=1).tolist()
    amplitude = (0.5 * (lj.max(axis=1) - lj.min(axis=1))).tolist()
    swing_peak = np.abs(sj).max(axis=1).tolist()
    piece = float(tw[-1] - tw[edges[-2]])
    window = (float(tw[0]), float(tw[-1]))
    rows = torque_rows_batch(tau[:, start:], tau_cmd[:, start:], edges)
    return [Evidence(start, edges, window, span, centres, env[b], env_d[b],
                     crossings[b] / (2 * piece) if crossings[b] >= 2 and piece > 0
                     else math.nan, amplitude[b], swing_peak[b], crossings[b], e_peak[b],
                     rows[b]) if ok[b] else None for b in range(B)]


def _piece_peaks(x: np.ndarray, cuts: np.ndarray) -> np.ndarray:
    """max |x| over each piece [cuts[i], cuts[i + 1]) (the last to the end) and the joints
    of x (B, N, nv): |max(max x, -min x)| (the same number as max |x|, a NaN or an inf
    included; the outer | | makes an all-zero piece +0.0 as |x|'s), without |x|'s copy."""
    hi = np.maximum.reduceat(x, cuts, axis=1)
    lo = np.minimum.reduceat(x, cuts, axis=1)
    np.negative(lo, out=lo)
    np.maximum(hi, lo, out=hi)
    return np.abs(hi.max(axis=2))


def envelope_verdict(t: Any, e: Any, de: Any = None, *, start: int = 0,
                     diverged: bool = False, floor: float = 0.0, clipped: Any = None,
                     tau: Any = None, tau_cmd: Any = None, tau_limit: Any = None,
                     torque_floor: float = 0.0, given: Evidence | None = None) -> Verdict:
    """The verdict from the run's evidence alone (no analysis): the error e (N, nv) (and
    its rate ė (N, nv), if given) at the instants t (N,) over rows [start, N);
    ``clipped`` (N,) marks the rows at which a torque limit clipped the command (used when
    ``tau`` / ``tau_cmd`` are not given); ``tau`` (N, nv) the applied torque and
    ``tau_cmd`` the commanded one, ``tau_limit`` the effort limit per joint (or None).

    Args:
        floor: envelope [rad or m] below which the loop counts as settled (the noise
            floor); ``ABS_FLOOR`` at least.
        torque_floor: the torque variation [N m] the noise alone makes.
        given: these arrays' :class:`Evidence`, when already known (a batch's,
            :func:`batch_evidence`); else :func:`evidence` computes it.
    """
    ev = given if given is not None else evidence(t, e, de, start=start, tau=tau,
                                                   tau_cmd=tau_cmd)
    if ev is None:
        return Verdict("diverged" if diverged else "undetermined")
    floor = max(float(floor), ABS_FLOOR)
    span, edges, env = ev.span, ev.edges, ev.env
    rates, rate, worst, trend, rises = _rates(ev.centres, span, env, ev.env_d, floor)
    envelope = (float(env[0]), float(env[-1]))
    tq: dict[str, Any] | None = None
    if ev.torque is not None:
        tq = torque_numbers(ev.torque, tau_limit, ev.centres,
                            len(edges) > 2 and ev.window[1] > ev.window[0])
        sat = float(tq["at_limit"])
        sat_last = float(tq["at_limit_last"])
        rates["torque"] = tq["rate"]
    else:
        c = None if clipped is None else np.asarray(clipped, bool)[ev.start:]
        sat = 0.0 if c is None else float(np.mean(c))
        sat_last = 0.0 if c is None else float(np.mean(c[edges[-2]:]))
    rates_out: dict[str, Any] = {**rates, "worst": worst}
    common: dict[str, Any] = dict(rate=rate, window=ev.window, envelope=envelope,
                                  freq=ev.freq, saturated=sat, amplitude=ev.amplitude,
                                  rates=rates_out, torque=tq)
    if diverged:
        return Verdict("diverged", **common)
    if sat >= SATURATED or sat_last >= SATURATED_LAST:
        return Verdict("saturated", cause="actuator", **common)
    limit = math.log(GROWTH_FACTOR)
    above = env[-1] > max(floor, REL_OSCILLATION * ev.e_peak)
    chatter = tq is not None and math.isfinite(tq["chatter"]) and tq["chatter"] >= CHATTER
    if chatter and sat > 0:  # chattering against its limits: the actuator bounds the loop
        return Verdict("chattering", cause="actuator", **common)
    if trend > limit and above and rises:
        return Verdict("growing", **common)
    if tq is not None and math.isfinite(tq["rate"]) and tq["rate"] * span > limit:
        lim = [x for x in (tq.get("limit") or []) if x]
        small = max(torque_floor, 1e-3 * max(lim) if lim else 1e-9)
        if tq["variation"][1] > small and tq["variation"][1] > tq["variation"][0]:
            return Verdict("growing", **{**common, "rate": tq["rate"],
                                         "rates": {**rates_out, "worst": "torque"}})
    if chatter:
        return Verdict("chattering", **common)
    if env.max() <= floor or env[-1] <= floor:
        return Verdict("settling", **common)
    if (abs(trend) <= limit and ev.swing_peak >= 0.5 * env[-1]
            and ev.crossings >= MIN_CROSSINGS and above):
        return Verdict("oscillating", **common)
    return Verdict("settling", **common)


def run_verdict(t: np.ndarray, error: np.ndarray | None, de: np.ndarray | None,
                v_ref: np.ndarray,
                a_ref: np.ndarray, *, diverged: bool, clipped: Any = None,
                plant: dict[str, Any] | None = None,
                robot: Robot | None = None, controller: dict[str, Any] | None = None,
                q: Any = None, controller_object: Any = None, tau: Any = None,
                tau_cmd: Any = None, integrator: str | None = None,
                substeps: int | None = None, given: Evidence | None = None) -> Verdict:
    """The verdict of one run from its logged arrays (``de`` = v_ref - v or None;
    ``clipped`` (N,) True where tau_applied != tau_cmd; ``tau`` / ``tau_cmd`` the applied
    and commanded torques), with the prediction at ``q`` when ``robot``, ``controller``
    (the metadata's spec dict) and ``q`` are given, and the loop as integrated when
    ``integrator`` and ``substeps`` are: what :func:`tddob.simulate` stores. ``plant`` is
    ``Plant.describe()``; ``given``: the arrays' :class:`Evidence` when already known (a
    batch's: then its fit window, from the same :func:`fit_window`; ``error`` and ``de``
    are not read and may be None)."""
    plant = plant or {}
    if given is not None:
        start = given.start
    else:
        start = fit_window(t, v_ref, a_ref)[0] if t.size else 0
    tau_limit = plant.get("tau_limit")
    if tau_limit is None and robot is not None:
        lim = np.asarray(robot.effort_limits, dtype=float)
        tau_limit = lim.tolist() if np.all(np.isfinite(lim) & (lim > 0)) else None
    predicted, note, floor = None, "", None
    if robot is not None and isinstance(controller, dict) and q is not None:
        predicted, note = predict(robot, controller, plant, q, controller_object,
                                  integrator=integrator, substeps=substeps)
        if predicted is not None and plant.get("sensors"):
            floor = _predicted_floor(robot, controller, plant, q, controller_object)
    if floor is None and plant.get("sensors"):
        floor = {"error_floor": _noise_floor(plant), "source": "sensors"}
    v = envelope_verdict(t, error, de, start=start, diverged=diverged,
                         floor=(floor or {}).get("error_floor", 0.0), clipped=clipped,
                         tau=tau, tau_cmd=tau_cmd, tau_limit=tau_limit,
                         torque_floor=(floor or {}).get("torque_floor", 0.0), given=given)
    if predicted is None:
        return replace(v, floor=floor, note=note)
    return _reconcile(replace(v, floor=floor, predicted=predicted, note=note), t, start, plant)


def _predicted_floor(robot: Robot, controller: dict[str, Any], plant: dict[str, Any],
                     q: Any, controller_object: Any) -> dict[str, Any] | None:
    """The analysis' noise floor (:func:`_noise_floor_of`), remembered as the prediction is
    (about 1.8 ms on the Panda with noisy sensors)."""
    from tddob.judgment.prediction import remembered

    return remembered("noise floor", robot, controller, plant, q, controller_object, None,
                      lambda: _noise_floor_of(robot, controller, plant, q, controller_object))


def _noise_floor_of(robot: Robot, controller: dict[str, Any], plant: dict[str, Any],
                    q: Any, controller_object: Any) -> dict[str, Any] | None:
    from tddob.judgment.noise import noise_floor
    from tddob.judgment.prediction import linear_loop

    try:
        spec, lplant = linear_loop(robot, controller, plant, q, controller_object)
        fl = noise_floor(spec, lplant, plant.get("sensors"))
    except Exception:  # noqa: BLE001 - no floor is no reason to lose a verdict
        return None
    if fl is None:
        return None
    return {**fl, "source": "analysis"}


def _reconcile(v: Verdict, t: np.ndarray, start: int, plant: dict[str, Any]) -> Verdict:
    """Run against analysis: undetermined where the run cannot show the predicted growth,
    the integrator named where only the integrated loop is unstable, and which evidence
    is trusted where they disagree."""
    p = v.predicted
    assert p is not None
    integ = p.get("integrated") or {}
    if integ.get("integrator_only") and v.kind in UNSTABLE_KINDS:
        return replace(v, cause="integrator", trust=(
            f"the instability is the integrator's, not the controller's: the loop is stable "
            f"with the exact zero-order-hold plant and unstable with {integ['integrator']} "
            f"at h = {integ['h']:.3g} s; use substeps='auto' (the default)"))
    g = _pred_growth(p)
    stable = _pred_stable(p)
    if not math.isfinite(v.window[0]):
        return v
    span = v.window[1] - v.window[0]
    rest = v.window[0] - span  # the window is the second half of the rest
    left = "; ".join(x for x in [v.note] if x)
    if not stable and v.kind in STABLE_KINDS:
        if g * span < SHOWN_GROWTH:
            needs = max(0.0, rest) + 2 * SHOWN_GROWTH / g
            return replace(v, kind="undetermined", needs=needs, trust=(
                f"the analysis is trusted over the run: its mode grows by "
                f"{math.exp(g * span):.3g} x over the {span:.3g} s window, too little to "
                f"surface (the run shows {v.kind})"))
        return replace(v, trust=(
            f"the run is trusted over the analysis: the predicted growth {g:+.3g} 1/s "
            f"would amplify {g * span:.3g} e-folds over its window and does not show; the "
            f"analysis is {left or 'linear at one configuration'}"))
    if stable and v.kind in ("growing", "diverged"):
        return replace(v, trust=(
            f"the run is trusted over the analysis: it left the linear regime the analysis "
            f"describes (the analysis is {left or 'linear at one configuration'})"))
    if stable and v.kind == "chattering" and v.run_stable:  # a linear loop ringing
        tau_c = -1 / g if g < 0 else math.inf
        return replace(v, trust=(
            f"run and analysis agree: the torque never reaches its limit; it is the ringing "
            f"of the loop's slowest mode ({g:+.3g} 1/s, {p.get('freq', math.nan):.3g} Hz, "
            f"time constant {tau_c:.3g} s); run >= {max(0.0, rest) + 2 * 3 * tau_c:.3g} s "
            "to see it settle"))
    if stable and v.kind in ("saturated", "chattering"):
        return replace(v, trust=(
            "the run is trusted: the actuator's limits decide what the linear analysis "
            f"cannot (it predicts a stable loop; it is {left or 'linear'})"))
    if not stable and v.kind in ("saturated", "chattering"):
        return replace(v, cause="actuator", trust=(
            f"run and analysis agree: the linear loop is unstable ({g:+.3g} 1/s) and the "
            "torque limits bound it"))
    if stable and v.kind == "settling" and g < 0 and -g * span < math.log(GROWTH_FACTOR):
        return replace(v, trust=(
            f"the analysis' slowest mode ({g:+.3g} 1/s, time constant {-1 / g:.3g} s) is "
            f"longer than the window shows; run >= {max(0.0, rest) + 2 * 3 / -g:.3g} s to "
            "see it settle"))
    return v


def _noise_floor(plant: dict[str, Any]) -> float:
    """Without an analysis: 3 x the largest position noise std, or the encoder step."""
    s = plant.get("sensors")
    if not s:
        return 0.0
    vals = [3.0 * x for x in np.ravel(s.get("position_noise") or 0.0) if x is not None]
    res = s.get("resolution")
    if s.get("counts_per_rev"):
        vals.append(2.0 * math.pi / float(s["counts_per_rev"]))
    elif res is not None:
        vals += [float(x) for x in np.ravel(res) if x is not None]
    return max(vals, default=0.0)


def _short(q: Any) -> str:
    if q is None:
        return "?"
    return "[" + ", ".join(f"{x:.3g}" for x in q) + "]"
