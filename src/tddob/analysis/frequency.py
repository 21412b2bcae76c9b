"""Frequency responses and stability margins of the sampled closed loops (docs/analysis.md).

The closed-loop matrix is the one the eigenvalue analysis reads,
``A = tddob.analysis.loops.closed_loop(spec, plant)``; this module adds, beside it, where
the exogenous signals enter and what is measured, so that

    z_{k+1} = A z_k + B w_k,      out_k = C z_k + D w_k          (z = [x; c], x = [y; v])

with the inputs w (each (nv,), joint coordinates)

    r, rv, ra   the reference q_d, q̇_d, q̈_d sampled at t_k,
    n_q, n_v    additive noise on the measured position / velocity (encoder quantisation
                is modelled as such a noise, the standard linear model),
    n_a         additive noise on the accelerometer (laws that read none: zero columns),
    d           a torque disturbance at the plant input, held over [t_k, t_k+1) like the
                torque (the accelerometer at t_k sees it: a_k = M^-1 (u_{k-1} + d_k - B v_k
                - Kg y_k), as ``tddob.simulate`` reads d(t_k))

and the outputs y (position deviation), e = q_d - q and u (the torque applied over the
period; saturation is not modelled). The exogenous columns come from each controller's
:class:`~tddob.controllers.linear.LinearLaw` (``tddob.analysis.loops.controller_law``,
the law ``analysis.loops`` closes): its named signals q_d, v_d, a_d, q, v, a are exactly
where the reference, the sensor noises and (through the accelerometer) the disturbance
enter, so nothing here knows a controller by name and a registered law works as is. The
tests step the real controller classes against the exact plant with random inputs and
check every output to ~1e-9 of its scale.

Transfer functions are evaluated on the unit circle, z = exp(j w T), for frequencies up to
Nyquist 1/(2T). The reference channel is the sampled smooth reference q_d(t) = exp(j w t)
with its exact derivatives: G_r(z) + j w G_rv(z) + (j w)^2 G_ra(z).

Margins: the loop is broken at the plant's torque input (an actuator whose gain or
phase is off: the controller still remembers the torque it *commanded*, while the plant,
and so the accelerometer, get tau_in), one joint at a time with the others closed
(loop-at-a-time margins); L_j(z) = -(tau_cmd,j / tau_in,j), so that the closed loop is
1 + L_j = 0. The crossings are found on the exact L(e^{jwT}) (see
``_pick_margins``: python-control's ``stability_margins`` returned non-crossings on these
loops); the delay margin is PM / w_gc [s] (a continuous actuator delay, also in samples).

python-control is imported lazily (``import tddob`` does not import it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from tddob import _validate as val
from tddob.analysis.loops import LinearPlant, LoopSpec, closed_loop, discretize
from tddob.errors import ConfigError

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "INPUTS", "OUTPUTS", "CHANNELS", "LoopIO", "FrequencyResponse", "loop_io",
    "frequency_grid", "frequency_response", "stability_margins", "noise_to_torque_gain",
    "disturbance_rejection", "plot_bode", "frequency_section", "format_margins", "format_rows",
    "delayed_loop", "delay_growth",
]

#: exogenous input blocks (each nv wide), in this order
INPUTS: tuple[str, ...] = ("r", "rv", "ra", "n_q", "n_v", "n_a", "d")
#: output blocks (each nv wide)
OUTPUTS: tuple[str, ...] = ("y", "e", "u")
#: the transfer functions reported: name -> (output, input, unit)
CHANNELS: dict[str, tuple[str, str, str]] = {
    "disturbance_to_error": ("e", "d", "rad/(N m)"),
    "reference_to_position": ("y", "ref", "1"),
    "position_noise_to_torque": ("u", "n_q", "N m/rad"),
    "velocity_noise_to_torque": ("u", "n_v", "N m s/rad"),
    "acceleration_noise_to_torque": ("u", "n_a", "N m s^2/rad"),
}


# ------------------------------------------------------------------ the I/O matrices
def _exogenous_blocks(law: Any, plant: LinearPlant, nc: int) -> tuple[np.ndarray, np.ndarray]:
    """(Lw, Nw) of u = Lx x + Lc c + Lw w, c+ = Nx x + Nc c + Nw w (w laid out as INPUTS).

    From the controller's LinearLaw, as ``tddob.analysis.loops`` closes it: its signals
    are q_d = r, v_d = rv, a_d = ra, q = y + n_q, v = v + n_v and, for the accelerometer,
    a = M^-1 (u_{k-1} + d + H x) + n_a; the ``ideal`` loop closes (M + G) a = tau0 + H x + d;
    the applied torque feeds the law's memory (E). ``nc`` is the closed loop's controller
    state size (the law's, plus u_{k-1} when a law with an accelerometer keeps none).
    """
    from tddob.controllers.linear import SIGNALS

    n = plant.nv
    nw = len(INPUTS) * n

    def E(name: str) -> np.ndarray:
        out = np.zeros((n, nw))
        i = INPUTS.index(name)
        out[:, i * n:(i + 1) * n] = np.eye(n)
        return out

    Minv = np.linalg.inv(plant.M)
    acc = (Minv @ E("d") + E("n_a") if law.acceleration == "sensor" else np.zeros((n, nw)))
    sig = {"q_d": E("r"), "v_d": E("rv"), "a_d": E("ra"), "q": E("n_q"), "v": E("n_v"),
           "a": acc}

    def of_w(Dm: np.ndarray) -> np.ndarray:
        return sum((Dm[:, law.signal_columns(k)] @ sig[k] for k in SIGNALS),
                   np.zeros((Dm.shape[0], nw)))

    Lw = of_w(np.asarray(law.D[:n], dtype=float))
    if law.acceleration == "ideal":
        G = np.asarray(law.ideal_gain, dtype=float)
        S = np.linalg.inv(plant.M + G)
        Lw = (np.eye(n) - G @ S) @ Lw - G @ S @ E("d")
    Nw = of_w(np.asarray(law.B, dtype=float)) + law.E @ Lw
    if nc > law.nx:  # the closed loop's extra u_{k-1}
        Nw = np.vstack([Nw, Lw])
    return Lw, Nw


@dataclass(frozen=True)
class LoopIO:
    """The closed loop with its inputs and outputs, and the loop broken at the torque.

    Attributes:
        A: (N, N) closed-loop matrix, equal to ``closed_loop(spec, plant)[0]``.
        B: (N, 7 nv) input matrix over ``INPUTS``; C: (3 nv, N) over ``OUTPUTS``; D: (3 nv,
            7 nv).
        A_open, B_open, C_open, D_open: the loop broken at the plant's torque input:
            input tau_in (nv,), output tau_cmd (nv,), exogenous inputs zero. Closing
            tau_in = tau_cmd gives A again (the TD DOB ``sensor`` has nv more states, the
            torque the plant got last period; closed, their eigenvalues are 0).
        layout: state names (as the eigenvalue analysis').
        spec, plant: what was built.  law: the controller's LinearLaw.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    A_open: np.ndarray
    B_open: np.ndarray
    C_open: np.ndarray
    D_open: np.ndarray
    layout: list[str]
    spec: LoopSpec
    plant: LinearPlant
    law: Any = field(default=None, repr=False)

    @property
    def T(self) -> float:
        return self.spec.T

    @property
    def reads_acceleration(self) -> bool:
        """The law reads an accelerometer (its n_a channel is not zero)."""
        return bool(self.law is not None and self.law.acceleration == "sensor")

    @property
    def nv(self) -> int:
        return self.plant.nv

    def input_names(self) -> list[str]:
        return [f"{s}[{j}]" for s in INPUTS for j in range(self.nv)]

    def output_names(self) -> list[str]:
        return [f"{s}[{j}]" for s in OUTPUTS for j in range(self.nv)]

    def statespace(self) -> Any:
        """``control.StateSpace(A, B, C, D, dt=T)`` with named inputs, outputs and states."""
        import control

        return control.StateSpace(self.A, self.B, self.C, self.D, dt=self.T,
                                  inputs=self.input_names(), outputs=self.output_names(),
                                  states=list(self.layout))

    def open_statespace(self) -> Any:
        """The loop broken at the plant's torque input: tau_in -> tau_cmd (python-control)."""
        import control

        n = self.nv
        extra = [f"tau_in_prev[{j}]" for j in range(self.A_open.shape[0] - len(self.layout))]
        return control.StateSpace(self.A_open, self.B_open, self.C_open, self.D_open,
                                  dt=self.T, inputs=[f"tau_in[{j}]" for j in range(n)],
                                  outputs=[f"tau_cmd[{j}]" for j in range(n)],
                                  states=list(self.layout) + extra)

    def block(self, output: str, inp: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(C rows of ``output``, B columns and D of ``inp``): (nv, N), (N, nv), (nv, nv)."""
        n = self.nv
        o, i = OUTPUTS.index(output) * n, INPUTS.index(inp) * n
        return self.C[o:o + n], self.B[:, i:i + n], self.D[o:o + n, i:i + n]


def _as_io(spec: Any, plant: LinearPlant) -> LoopIO:
    """``spec`` if it is a :class:`LoopIO` already (built once, reused), else loop_io."""
    return spec if isinstance(spec, LoopIO) else loop_io(spec, plant)


def _feedback_blocks(A: np.ndarray, Ad: np.ndarray, Bd: np.ndarray) -> tuple[np.ndarray, ...]:
    """(Lx, Lc, Nx, Nc) read back from A = [[Ad + Bd Lx, Bd Lc], [Nx, Nc]].

    Bd (2n, n) has full column rank (its velocity rows are (1 - E)/alpha M^-1), so the
    torque row [Lx, Lc] is the exact least-squares solution of Bd [Lx, Lc] = A_top - [Ad, 0].
    """
    n2 = Ad.shape[0]
    top = np.array(A[:n2], dtype=float)
    top[:, :n2] -= Ad
    L = np.linalg.lstsq(Bd, top, rcond=None)[0]
    return L[:, :n2], L[:, n2:], A[n2:, :n2], A[n2:, n2:]


def loop_io(spec: LoopSpec, plant: LinearPlant) -> LoopIO:
    """The closed loop of ``spec`` with ``plant`` as an input/output system (see module)."""
    if not isinstance(spec, LoopSpec):
        from tddob.analysis.spec import spec_from

        spec = spec_from(spec)
    if not isinstance(plant, LinearPlant):
        raise ConfigError(f"plant: expected a LinearPlant, got {type(plant).__name__}")
    from tddob.analysis.loops import controller_law

    A, layout = closed_loop(spec, plant)
    n = plant.nv
    Ad, Bd = discretize(plant, spec.T)
    Lx, Lc, Nx, Nc = _feedback_blocks(A, Ad, Bd)
    law = controller_law(spec, plant)
    Lw, Nw = _exogenous_blocks(law, plant, Nc.shape[0])
    nw = Lw.shape[1]
    Ed = np.zeros((n, nw))
    Ed[:, INPUTS.index("d") * n:(INPUTS.index("d") + 1) * n] = np.eye(n)
    Er = np.zeros((n, nw))
    Er[:, :n] = np.eye(n)
    B = np.vstack([Bd @ (Lw + Ed), Nw])
    N = A.shape[0]
    Cy = np.zeros((n, N))
    Cy[:, :n] = np.eye(n)
    Cu = np.hstack([Lx, Lc])
    C = np.vstack([Cy, -Cy, Cu])
    D = np.vstack([np.zeros((n, nw)), Er, Lw])
    Ao, Bo, Co, Do = _broken_at_torque(law, plant, Ad, Bd, Nc.shape[0])
    for a in (A, B, C, D, Ao, Bo, Co, Do):
        a.setflags(write=False)
    return LoopIO(A=A, B=B, C=C, D=D, A_open=Ao, B_open=Bo, C_open=Co, D_open=Do,
                  layout=layout, spec=spec, plant=plant, law=law)


def _broken_at_torque(law: Any, plant: LinearPlant, Ad: np.ndarray, Bd: np.ndarray,
                      nc: int) -> tuple[np.ndarray, ...]:
    """The loop opened at the plant's torque input tau_in: (A_open, B_open, C_open, D_open).

    The controller keeps its own memory of the torque it commanded (an actuator error is
    unknown to it: the law's E is fed tau_cmd); only what it reads *through the plant*
    takes tau_in: the accelerometer a_k = M^-1 (tau_in,k-1 + H x_k) (a state p =
    tau_in,k-1 after the controller's; closed, p = u_{k-1} and the extra eigenvalues are
    0) and the ``ideal`` loop's current acceleration M^-1 (tau_in + H x) (a feed-through).
    Exogenous inputs are zero (regulation about q0).
    """
    n, nx = plant.nv, law.nx
    Minv = np.linalg.inv(plant.M)
    H = -np.hstack([plant.Kg, plant.B])
    Dt, Ct = np.asarray(law.D[:n], dtype=float), np.asarray(law.C[:n], dtype=float)
    cq, cv, ca = (law.signal_columns(k) for k in ("q", "v", "a"))
    Xq = np.hstack([Dt[:, cq], Dt[:, cv]])  # tau_cmd (or tau0) from x through q, v
    sensor = law.acceleration == "sensor"
    Cx, Cc = Xq + (Dt[:, ca] @ Minv @ H if sensor else 0.0), Ct
    Cp = Dt[:, ca] @ Minv if sensor else np.zeros((n, 0))  # the accelerometer's p
    Dtau = np.zeros((n, n))
    if law.acceleration == "ideal":  # tau = tau0 - G M^-1 (tau_in + H x)
        G = np.asarray(law.ideal_gain, dtype=float)
        Cx, Dtau = Cx - G @ Minv @ H, -G @ Minv
    Bl, Al, El = (np.asarray(m_, dtype=float) for m_ in (law.B, law.A, law.E))
    Bx = np.hstack([Bl[:, cq], Bl[:, cv]]) + (Bl[:, ca] @ Minv @ H if sensor else 0.0)
    Bp = Bl[:, ca] @ Minv if sensor else np.zeros((nx, 0))
    npx = Cp.shape[1]
    N = 2 * n + nx + npx
    A_o = np.zeros((N, N))
    A_o[:2 * n, :2 * n] = Ad
    rows = slice(2 * n, 2 * n + nx)
    A_o[rows, :2 * n] = Bx + El @ Cx
    A_o[rows, 2 * n:2 * n + nx] = Al + El @ Cc
    A_o[rows, 2 * n + nx:] = Bp + El @ Cp
    B_o = np.zeros((N, n))
    B_o[:2 * n] = Bd
    B_o[rows] = El @ Dtau
    if npx:
        B_o[2 * n + nx:] = np.eye(n)
    C_o = np.hstack([Cx, Cc, Cp])
    if nc > nx and not npx:  # cannot happen: an extra u_{k-1} only comes with a sensor
        raise ConfigError("law: an extra torque state without an accelerometer")
    return A_o, B_o, C_o, Dtau


# --------------------------------------------------------------- frequency responses
def frequency_grid(T: float, *, f_min: float = 0.01, n: int = 200) -> np.ndarray:
    """Log-spaced frequencies [Hz] from ``f_min`` to 0.999 of Nyquist 1/(2T): (n,)."""
    T = val.positive_scalar("T", T)
    f_min = val.positive_scalar("f_min", f_min)
    n = val.positive_int("n", n)
    nyq = 0.5 / T
    if f_min >= 0.999 * nyq:
        raise ConfigError(f"f_min: expected below Nyquist {nyq:g} Hz, got {f_min:g}")
    return np.geomspace(f_min, 0.999 * nyq, max(n, 2))


def _evaluate(io: LoopIO, f: np.ndarray) -> dict[str, np.ndarray]:
    """Each channel of CHANNELS at f [Hz]: complex (nv out, nv in, F) (python-control)."""
    w = 2 * math.pi * np.asarray(f, dtype=float)
    sys = io.statespace()
    wu = np.unique(w)  # python-control returns the response on sorted frequencies
    resp = sys.frequency_response(wu, squeeze=False)
    H = np.asarray(resp.complex)[:, :, np.searchsorted(np.asarray(resp.omega), w)]
    n = io.nv

    def blk(o: str, i: str) -> np.ndarray:
        a, b = OUTPUTS.index(o) * n, INPUTS.index(i) * n
        return np.asarray(H[a:a + n, b:b + n, :])

    jw = 1j * w
    out: dict[str, np.ndarray] = {}
    for name, (o, i, _) in CHANNELS.items():
        if i == "ref":
            out[name] = blk(o, "r") + jw * blk(o, "rv") + jw**2 * blk(o, "ra")
        else:
            out[name] = blk(o, i)
    return out


@dataclass(frozen=True)
class FrequencyResponse:
    """Frequency responses of one closed loop (see the module docstring).

    Attributes:
        f: (F,) frequencies [Hz], up to Nyquist.
        channels: name (``CHANNELS``) -> complex (nv, nv, F): [output joint, input joint].
        units: name -> unit of the gain.
        stable: the closed loop is asymptotically stable (rho < 1).
        poles: (N,) closed-loop poles (the eigenvalues of A), by decreasing modulus.
        margins: one dict per joint (see :func:`stability_margins`).
        reads_acceleration: the law reads an accelerometer (else its n_a channel is 0).
        label, T, q: the loop's label, sampling time [s] and configuration.
        loop: (nv, F) complex loop gains L_j(e^{jwT}) of the margins (the loop broken at
            joint j's torque input, the other joints closed).
        joint_names: the joints' names (the robot's), or None (then "joint j").
    """

    f: np.ndarray
    channels: dict[str, np.ndarray]
    units: dict[str, str]
    stable: bool
    poles: np.ndarray
    margins: list[dict[str, Any]]
    reads_acceleration: bool
    label: str
    T: float
    q: list[float] | None = field(default=None)
    loop: np.ndarray | None = field(default=None, repr=False)
    joint_names: list[str] | None = field(default=None)

    def joint(self, j: int) -> str:
        """Joint j's name (``joint_names``), or "joint j" when the loop has none."""
        names = self.joint_names
        return names[j] if names is not None and j < len(names) else f"joint {j}"

    def gain(self, name: str) -> np.ndarray:
        """|H| of the diagonal (joint j -> joint j): (nv, F)."""
        H = self.channels[name]
        return np.abs(np.einsum("iif->if", H))

    def summary(self) -> dict[str, Any]:
        """JSON-ready numbers: per channel and joint, the gain at the lowest frequency,
        the peak gain over the grid and its frequency [Hz], the gain at the highest
        (Nyquist) one; the margins; stable."""
        ch: dict[str, Any] = {}
        for name in self.channels:
            if name == "acceleration_noise_to_torque" and not self.reads_acceleration:
                continue
            g = self.gain(name)
            k = np.argmax(g, axis=1)
            ch[name] = {"unit": self.units[name], "low": g[:, 0].tolist(),
                        "peak": g[np.arange(len(k)), k].tolist(),
                        "peak_f": self.f[k].tolist(), "nyquist": g[:, -1].tolist()}
        return {"controller": self.label, "T": self.T, "q": self.q, "stable": self.stable,
                "f_range": [float(self.f[0]), float(self.f[-1])], "channels": ch,
                "margins": self.margins}

    def to_dict(self) -> dict[str, Any]:
        """:meth:`summary` plus the curves: f [Hz] and per channel gain [unit] and phase
        [deg] of the diagonal, (nv, F) lists; ``loop_gain``: |L_j| and arg L_j [deg]."""
        d = self.summary()
        d["f"] = self.f.tolist()
        curves = {}
        for name in d["channels"]:
            H = np.einsum("iif->if", self.channels[name])
            curves[name] = {"gain": np.abs(H).tolist(),
                            "phase_deg": np.degrees(np.angle(H)).tolist()}
        if self.loop is not None:
            curves["loop_gain"] = {"gain": np.abs(self.loop).tolist(),
                                   "phase_deg": np.degrees(np.angle(self.loop)).tolist()}
        d["curves"] = curves
        return d

    def to_dataframe(self) -> Any:
        """A long pandas table: one row per (channel, joint, frequency) with columns
        ``channel``, ``joint``, ``f [Hz]``, ``gain``, ``unit``, ``phase [deg]`` (the
        diagonal of each channel; ``loop_gain`` rows for the margins' loops)."""
        import pandas as pd

        frames = []
        curves = {name: np.einsum("iif->if", H) for name, H in self.channels.items()
                  if name != "acceleration_noise_to_torque" or self.reads_acceleration}
        units = dict(self.units)
        if self.loop is not None:
            curves["loop_gain"] = self.loop
            units["loop_gain"] = "1"
        for name, H in curves.items():
            for j, h in enumerate(H):
                frames.append(pd.DataFrame({
                    "channel": name, "joint": j, "f [Hz]": self.f, "gain": np.abs(h),
                    "unit": units[name], "phase [deg]": np.degrees(np.angle(h))}))
        return pd.concat(frames, ignore_index=True)

    def plot(self, path: str | Path | None = None, *, axes: Any = None) -> Figure:
        """Bode-style magnitudes of the channels (one axis each, a line per joint) and
        the margins' loop gains (see :func:`plot_bode`)."""
        return plot_bode([self], path, axes=axes)


def plot_bode(responses: list[FrequencyResponse], path: str | Path | None = None, *,
              axes: Any = None) -> Figure:
    """Magnitude [dB] against frequency [Hz] of each channel, one line per loop and joint,
    then the loop gains L_j of the margins (magnitude and phase, 0 dB / -180 deg marked).

    Writes ``path`` (PNG, atomically) when given; returns the figure. ``axes``: as many
    axes as channels (+ 2 for the loop gains) to draw into instead of a new figure.
    """
    import matplotlib.pyplot as plt

    names = [n for n in CHANNELS if any(n != "acceleration_noise_to_torque"
                                        or r.reads_acceleration for r in responses)]
    loops = all(r.loop is not None for r in responses)
    n_ax = len(names) + (2 if loops else 0)
    if axes is None:
        fig, axes = plt.subplots(n_ax, 1, figsize=(8, 2.2 * n_ax), sharex=True,
                                 squeeze=False)
        axes = axes[:, 0]
    else:
        axes = np.atleast_1d(axes)
        fig = axes[0].figure
    styles = ["-", "--", "-.", ":"]
    nv = max(r.gain(names[0]).shape[0] for r in responses) if names else 1
    cmap = plt.get_cmap("tab10" if nv <= 10 else "tab20")

    def look(i: int, j: int) -> dict[str, Any]:
        """Joint j's own colour; loop i's own line style."""
        return {"color": cmap(j % cmap.N), "ls": styles[i % len(styles)]}

    for ax, name in zip(axes, names, strict=False):
        for i, r in enumerate(responses):
            if name == "acceleration_noise_to_torque" and not r.reads_acceleration:
                continue
            g = r.gain(name)
            for j in range(g.shape[0]):
                tag = "" if r.stable else " (unstable)"
                who = f"{r.label}{tag}, " if len(responses) > 1 else ""
                ax.semilogx(r.f, 20 * np.log10(np.maximum(g[j], 1e-300)), **look(i, j),
                            label=f"{who}{r.joint(j)}")
        ax.set_ylabel(f"|{name.replace('_to_', '→').replace('_', ' ')}|\n"
                      f"dB [{CHANNELS[name][2]}]", fontsize=8)
        ax.grid(True, which="both", alpha=0.3)
    if loops and len(axes) >= len(names) + 2:
        ag, ap = axes[len(names)], axes[len(names) + 1]
        for i, r in enumerate(responses):
            assert r.loop is not None
            for j, Lj in enumerate(r.loop):
                kw = look(i, j)
                ag.semilogx(r.f, 20 * np.log10(np.maximum(np.abs(Lj), 1e-300)), **kw)
                ph = np.degrees(np.unwrap(np.angle(Lj)))
                ap.semilogx(r.f, ph - 360.0 * np.ceil(ph[0] / 360.0), **kw)  # from (-360, 0]
        ag.axhline(0.0, color="k", lw=0.6)
        ag.set_ylabel("|L_j| dB\n(loop at joint j's torque)", fontsize=8)
        ap.set_ylabel("arg L_j [deg]\n(-180: crossover)", fontsize=8)
        for ax in (ag, ap):
            ax.grid(True, which="both", alpha=0.3)
        lo, hi = ap.get_ylim()
        for k in range(int(np.ceil((lo + 180) / 360)), int(np.floor((hi + 180) / 360)) + 1):
            ap.axhline(-180.0 + 360.0 * k, color="k", lw=0.6)
        ap.set_ylim(lo, hi)
    axes[0].legend(fontsize=6, ncol=2 if nv * len(responses) <= 8 else 3)
    if len(responses) == 1:
        axes[0].set_title(f"{responses[0].label}{'' if responses[0].stable else ' (unstable)'}",
                          fontsize=9)
    axes[-1].set_xlabel("frequency [Hz] (up to Nyquist)")
    fig.tight_layout()
    if path is not None:
        from tddob.io import atomic_path

        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=110)
    return fig


def frequency_response(spec: Any, plant: LinearPlant, *, f: Any = None, n: int = 200,
                       f_min: float = 0.01, margins: bool = True,
                       joint_names: list[str] | None = None) -> FrequencyResponse:
    """The closed-loop frequency responses and margins of one law with one plant.

    Args:
        spec: a LoopSpec (or a controller / controller spec, as :func:`linearize` takes),
            or a :class:`LoopIO` built already (as every function here takes).
        plant: the linearised plant.
        f: frequencies [Hz] (below Nyquist 1/(2T)), or None for :func:`frequency_grid`.
        margins: also compute the margins (and the loop gains); False leaves them empty.
        joint_names: the joints' names (legends, tables), e.g. ``robot.joint_names``.
    """
    io = _as_io(spec, plant)
    T = io.T
    if f is None:
        f = frequency_grid(T, f_min=f_min, n=n)
    else:
        f = val.finite_array("f", np.atleast_1d(np.asarray(f, dtype=float)))
        if f.ndim != 1 or np.any(f <= 0) or np.any(f >= 0.5 / T):
            raise ConfigError(f"f: expected frequencies in (0, {0.5 / T:g}) Hz (Nyquist), "
                              f"got {f.min():g} .. {f.max():g}")
    lam = np.linalg.eigvals(io.A)
    lam = lam[np.argsort(-np.abs(lam))]
    s = io.spec
    return FrequencyResponse(
        f=f, channels=_evaluate(io, f), units={k: v[2] for k, v in CHANNELS.items()},
        stable=bool(np.max(np.abs(lam)) < 1.0), poles=lam,
        margins=_margins(io) if margins else [],
        reads_acceleration=io.reads_acceleration,
        label=s.label, T=T, q=None if io.plant.q0 is None else io.plant.q0.tolist(),
        loop=np.array([_loop_at(*_joint_loop(io, j), T, 2 * math.pi * f)
                       for j in range(io.nv)]) if margins else None,
        joint_names=None if joint_names is None else [str(x) for x in joint_names])


# --------------------------------------------------------------------------- margins
def _joint_loop(io: LoopIO, j: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C, D) of tau_in,j -> tau_cmd,j with the other joints' loops closed."""
    A, B, C, D = io.A_open, io.B_open, io.C_open, io.D_open
    n = io.nv
    o = [i for i in range(n) if i != j]
    if not o:
        return A, B[:, [j]], C[[j]], D[[j]][:, [j]]
    # tau_o = C_o z + D_oo tau_o + D_oj tau_j  ->  tau_o = W (C_o z + D_oj tau_j)
    W = np.linalg.inv(np.eye(len(o)) - D[np.ix_(o, o)])
    Co, Doj = W @ C[o], W @ D[np.ix_(o, [j])]
    Aj = A + B[:, o] @ Co
    Bj = B[:, [j]] + B[:, o] @ Doj
    Cj = C[[j]] + D[np.ix_([j], o)] @ Co
    Dj = D[np.ix_([j], [j])] + D[np.ix_([j], o)] @ Doj
    return Aj, Bj, Cj, Dj


def _loop_at(Aj: np.ndarray, Bj: np.ndarray, Cj: np.ndarray, Dj: np.ndarray, T: float,
             w: Any) -> np.ndarray:
    """L(e^{jwT}) = -(Cj (zI - Aj)^-1 Bj + Dj) at w [rad/s] (array): (F,) complex."""
    z = np.exp(1j * np.atleast_1d(np.asarray(w, dtype=float)) * T)
    X = np.linalg.solve(z[:, None, None] * np.eye(Aj.shape[0]) - Aj,
                        np.broadcast_to(Bj, (len(z),) + Bj.shape))
    return -(np.einsum("ij,fjk->fik", Cj, X)[:, 0, 0] + Dj[0, 0])


def _grid_loop(Aj: np.ndarray, b: np.ndarray, c: np.ndarray, d: complex, T: float,
               w: np.ndarray) -> np.ndarray | None:
    """L(e^{jwT}) on a grid from the eigen-decomposition of Aj (a sum of first-order
    terms: O(F N) instead of F solves), or None when its eigenvectors are too ill-conditioned
    to trust (then the solves). Only the crossings' brackets and min |1 + L| use it; each
    crossing is refined on the exact solve."""
    lam, V = np.linalg.eig(Aj)
    if not np.all(np.isfinite(V)) or np.linalg.cond(V) > 1e6:
        return None
    r = (c @ V) * np.linalg.solve(V, b)
    z = np.exp(1j * w * T)
    return np.asarray(-((r[None, :] / (z[:, None] - lam[None, :])).sum(axis=1) + d))


def _pick_margins(Aj: np.ndarray, Bj: np.ndarray, Cj: np.ndarray, Dj: np.ndarray,
                  T: float, n_grid: int = 4000
                  ) -> tuple[float, float, float, float, float, float | None]:
    """(gm, wpc, pm, wgc, sm, delay margin) of L(z) = -(Cj (zI - Aj)^-1 Bj + Dj).

    Crossings are bracketed on a dense log grid of w up to Nyquist and refined by Brent's
    method on the exact L(e^{jwT}) (python-control's polynomial crossing search was found
    to return non-crossings on these loops, whose poles sit at 0 and 1). Phase crossings
    (Im L = 0, Re L < 0) include z = 1 when L(1) is finite and z = -1 (Nyquist, where a
    ZOH loop is real). The gain margin is the crossing nearest 1 in log (python-control's
    rule), the phase margin the smallest |PM|, the delay margin the smallest
    PM_i / w_gc,i over PM_i > 0, the stability margin min |1 + L| on the grid.
    """
    from scipy.optimize import brentq

    N = Aj.shape[0]
    I = np.eye(N)

    def L(w: Any) -> np.ndarray:
        return _loop_at(Aj, Bj, Cj, Dj, T, w)

    b, c, d = Bj[:, 0].astype(complex), Cj[0], complex(Dj[0, 0])

    def L1(w: float) -> complex:  # one frequency (the root finders' many calls)
        return complex(-(c @ np.linalg.solve(np.exp(1j * w * T) * I - Aj, b) + d))

    nyq = math.pi / T
    w = np.geomspace(1e-6 * nyq, nyq, n_grid)
    w[-1] = nyq * (1 - 1e-12)
    Lw = _grid_loop(Aj, b, c, d, T, w)
    if Lw is None:
        Lw = L(w)
    gms: list[tuple[float, float]] = []
    pms: list[tuple[float, float]] = []
    im, mag = Lw.imag, np.abs(Lw) - 1.0
    for i in np.nonzero(np.sign(im[:-1]) * np.sign(im[1:]) < 0)[0]:
        x = brentq(lambda t: L1(t).imag, w[i], w[i + 1], xtol=1e-12 * w[i])
        v = L1(x)
        if v.real < 0:
            gms.append((-1.0 / v.real, x))
    for i in np.nonzero(np.sign(mag[:-1]) * np.sign(mag[1:]) < 0)[0]:
        x = brentq(lambda t: abs(L1(t)) - 1.0, w[i], w[i + 1], xtol=1e-12 * w[i])
        pms.append(((math.degrees(float(np.angle(L1(x)))) % 360.0) - 180.0, x))
    for zc, wz in ((1.0, 0.0), (-1.0, nyq)):
        try:
            v = -(Cj @ np.linalg.solve(zc * I - Aj, Bj) + Dj)[0, 0]
        except np.linalg.LinAlgError:
            continue
        if np.isfinite(v) and abs(v) < 1e8 and v.real < 0 and abs(v.imag) <= 1e-9 * abs(v):
            gms.append((-1.0 / v.real, wz))
    gm, wpc = math.inf, math.nan
    if gms:
        gm, wpc = min(gms, key=lambda g: abs(math.log(g[0])))
    pm, wgc = math.inf, math.nan
    if pms:
        pm, wgc = min(pms, key=lambda p: abs(p[0]))
    pos = [math.radians(p) / x for p, x in pms if p > 0 and x > 0]
    dm = min(pos) if pos else None
    sm = float(np.min(np.abs(1.0 + Lw)))
    return gm, wpc, pm, wgc, sm, dm


def _margins(io: LoopIO, n_grid: int = 4000) -> list[dict[str, Any]]:
    out = []
    T = io.T
    closed_stable = bool(np.max(np.abs(np.linalg.eigvals(io.A))) < 1.0)
    for j in range(io.nv):
        Aj, Bj, Cj, Dj = _joint_loop(io, j)
        open_unstable = int(np.count_nonzero(np.abs(np.linalg.eigvals(Aj)) > 1 + 1e-9))
        gm, wpc, pm, wgc, sm, dm = _pick_margins(Aj, Bj, Cj, Dj, T, n_grid=n_grid)
        fin = math.isfinite
        out.append({
            "joint": j, "closed_loop_stable": closed_stable,
            "open_loop_unstable_poles": open_unstable,
            "gain_margin": gm if fin(gm) else None,
            "gain_margin_db": 20 * math.log10(gm) if fin(gm) and gm > 0 else None,
            "phase_crossover_hz": wpc / (2 * math.pi) if fin(gm) else None,
            "phase_margin_deg": pm if fin(pm) else None,
            "gain_crossover_hz": wgc / (2 * math.pi) if fin(pm) else None,
            "delay_margin_s": dm, "delay_margin_samples": None if dm is None else dm / T,
            "stability_margin": sm if fin(sm) else None})
    return out


def stability_margins(spec: Any, plant: LinearPlant, *,
                      n_grid: int = 4000) -> list[dict[str, Any]]:
    """Loop-at-a-time margins of the loop broken at the plant's torque input, per joint.

    Keys: ``joint``; ``closed_loop_stable`` (a margin only means a distance to instability
    when True); ``open_loop_unstable_poles`` (poles of the opened loop outside the unit
    circle: when > 0 the Bode margins are not the Nyquist distance); ``gain_margin``
    (factor) and ``gain_margin_db``, ``phase_crossover_hz``; ``phase_margin_deg``,
    ``gain_crossover_hz``; ``delay_margin_s`` (the smallest PM_i / w_gc,i over the
    crossings with PM_i > 0; None without one) and ``delay_margin_samples``;
    ``stability_margin`` (min |1 + L|). None where there is no crossover (an infinite
    margin). A gain margin < 1 is a gain-*reduction* margin (e.g. a plant that gravity
    makes unstable, which the loop must overpower). ``n_grid``: frequencies of the
    crossing search (log-spaced to Nyquist; each crossing is then refined exactly).
    """
    return _margins(_as_io(spec, plant), val.positive_int("n_grid", n_grid))


def delayed_loop(spec: Any, plant: LinearPlant, samples: int) -> np.ndarray:
    """The closed-loop matrix with ``samples`` whole periods of delay on every joint's
    actuator (the plant and its accelerometer get tau_cmd from ``samples`` periods ago;
    the controller remembers what it commanded). ``samples=0`` gives A itself (up to the
    accelerometer's extra state, whose eigenvalues are 0)."""
    io = _as_io(spec, plant)
    d = int(val.finite_array("samples", samples, ()))
    if d < 0 or d != samples:
        raise ConfigError(f"samples: expected a whole number >= 0, got {samples!r}")
    A, B, C, D = io.A_open, io.B_open, io.C_open, io.D_open
    n, N = B.shape[1], A.shape[0]
    if d == 0:
        return A + B @ np.linalg.solve(np.eye(n) - D, C)
    if np.any(D):
        raise ConfigError("spec: the ideal TD DOB's algebraic loop has no delayed form")
    M = np.zeros((N + d * n, N + d * n))
    M[:N, :N] = A
    M[:N, N + (d - 1) * n:] = B  # the plant gets the oldest command
    M[N:N + n, :N] = C
    for i in range(1, d):
        M[N + i * n:N + (i + 1) * n, N + (i - 1) * n:N + i * n] = np.eye(n)
    return M


def delay_growth(spec: Any, plant: LinearPlant, samples: int = 1) -> float:
    """Dominant growth rate ln(rho) / T [1/s] of the loop with ``samples`` periods of
    actuator delay on every joint (:func:`delayed_loop`); > 0: the delay destabilises."""
    io = _as_io(spec, plant)
    lam = np.linalg.eigvals(delayed_loop(io, plant, samples))
    T = io.T
    return float(math.log(max(float(np.max(np.abs(lam))), 1e-300)) / T)


# ------------------------------------------------------------------ scalar summaries
def _h2_per_joint(io: LoopIO, inp: str) -> list[float] | None:
    """RMS of u per joint for independent unit white noise on every joint of ``inp``."""
    from scipy.linalg import solve_discrete_lyapunov

    if np.max(np.abs(np.linalg.eigvals(io.A))) >= 1.0:
        return None
    C, B, D = io.block("u", inp)
    P = solve_discrete_lyapunov(io.A, B @ B.T, method="bilinear")
    S = C @ P @ C.T + D @ D.T
    return np.sqrt(np.maximum(np.diag(S), 0.0)).tolist()


def noise_to_torque_gain(spec: Any, plant: LinearPlant) -> dict[str, Any]:
    """How much sensor noise reaches the torque, per noise source.

    Returns:
        ``{"position": {...}, "velocity": {...}, "acceleration": {...} or None}`` where
        each dict has ``rms`` (list per joint: the torque RMS [N m] for independent white
        noise of unit standard deviation per sample on every joint's sensor -- the discrete
        H2 norm; None when the loop is unstable), ``peak`` (per joint, max over frequency
        of the diagonal gain), ``peak_f`` [Hz], ``nyquist`` (the diagonal gain at 0.999 of
        Nyquist) and ``unit`` (N m per rad, rad/s or rad/s^2); ``acceleration`` is None
        for laws that read no accelerometer. Plus ``stable`` and ``controller``.
    """
    io = _as_io(spec, plant)
    fr = frequency_response(io, plant, margins=False)
    out: dict[str, Any] = {"controller": io.spec.label, "stable": fr.stable}
    for key, inp in (("position", "n_q"), ("velocity", "n_v"), ("acceleration", "n_a")):
        name = f"{key}_noise_to_torque"
        if key == "acceleration" and not fr.reads_acceleration:
            out[key] = None
            continue
        g = fr.gain(name)
        k = np.argmax(g, axis=1)
        out[key] = {"rms": _h2_per_joint(io, inp), "peak": g[np.arange(len(k)), k].tolist(),
                    "peak_f": fr.f[k].tolist(), "nyquist": g[:, -1].tolist(),
                    "unit": CHANNELS[name][2]}
    return out


def disturbance_rejection(spec: Any, plant: LinearPlant, *,
                          f_probe: tuple[float, ...] = (0.1, 1.0, 10.0)) -> dict[str, Any]:
    """|e/d| of a torque disturbance on joint j, seen on joint j [rad/(N m)].

    Returns:
        ``{"controller", "stable", "f_probe" [Hz], "at_probe": per joint a list over
        f_probe, "peak": per joint, "peak_f" [Hz] per joint, "unit": "rad/(N m)"}``.

    Raises:
        ConfigError: a probe frequency outside (0, Nyquist).
    """
    io = _as_io(spec, plant)
    probes = tuple(float(x) for x in np.atleast_1d(np.asarray(f_probe, dtype=float)))
    if not probes or not all(0 < x < 0.5 / io.T for x in probes):
        raise ConfigError(f"f_probe: expected frequencies in (0, {0.5 / io.T:g}) Hz "
                          f"(Nyquist), got {list(probes)}")
    grid = frequency_grid(io.T)
    fr = frequency_response(io, plant, f=np.concatenate([grid, probes]), margins=False)
    g = fr.gain("disturbance_to_error")
    G, P = g[:, :len(grid)], g[:, len(grid):]
    k = np.argmax(G, axis=1)
    return {"controller": io.spec.label, "stable": fr.stable, "f_probe": list(probes),
            "at_probe": P.tolist(), "peak": G[np.arange(len(k)), k].tolist(),
            "peak_f": grid[k].tolist(), "unit": "rad/(N m)"}


# ------------------------------------------------------------- for `tddob analyze --freq`
def frequency_section(pairs: list[tuple[LoopSpec, LinearPlant]], *,
                      out_dir: str | Path | None = None, stem: str = "bode",
                      joint_names: list[str] | None = None) -> dict[str, Any]:
    """Frequency responses of several loops (``tddob analyze --controller ... --freq``).

    Returns ``{"loops": [FrequencyResponse.to_dict(), ...], "png": name or None}``; with
    ``out_dir`` a Bode-style figure of all loops is written to ``out_dir/<stem>.png``
    (each joint its own colour and ``joint_names``' name, each loop its own line style).
    """
    responses = [frequency_response(spec, plant, joint_names=joint_names)
                 for spec, plant in pairs]
    png = None
    if out_dir is not None:
        import matplotlib.pyplot as plt

        png = f"{stem}.png"
        plt.close(plot_bode(responses, Path(out_dir) / png))
    return {"loops": [r.to_dict() for r in responses], "png": png}


def format_margins(margins: list[dict[str, Any]]) -> str:
    """'GM 6.5 dB, PM 82 deg, DM 208 ms | ...' per joint (inf where no crossover)."""
    def one(m: dict[str, Any]) -> str:
        gm = "inf" if m["gain_margin_db"] is None else f"{m['gain_margin_db']:.3g} dB"
        pm = "inf" if m["phase_margin_deg"] is None else f"{m['phase_margin_deg']:.3g} deg"
        dm = "-" if m["delay_margin_s"] is None else f"{1e3 * m['delay_margin_s']:.3g} ms"
        return f"GM {gm}, PM {pm}, DM {dm}"
    return " | ".join(one(m) for m in margins)


def format_rows(rows: list[dict[str, Any]]) -> list[str]:
    """Text lines for :func:`tddob.paper.frequency.paper_frequency` rows: margins, noise RMS,
    disturbance peak."""
    lines = []
    w = max((len(r["figure"]) for r in rows), default=10)
    for r in rows:
        rms = r["noise_to_torque"]["position"]["rms"]
        rms_s = "unstable" if rms is None else " ".join(f"{x:.3g}" for x in rms)
        dpk = " ".join(f"{x:.3g}" for x in r["disturbance_rejection"]["peak"])
        lines.append(f"  {r['figure']:<{w}} {'stable' if r['stable'] else 'UNSTABLE':<8} "
                     f"position noise -> torque RMS {rms_s} N m/rad; |e/d| peak {dpk} "
                     "rad/(N m)")
        g1 = r.get("one_sample_delay_growth")
        extra = "" if g1 is None else f"; 1-sample actuator delay: growth {g1:.3g} 1/s"
        lines.append(f"  {'':<{w}} {'':<8} margins: {format_margins(r['margins'])}{extra}")
    return lines
