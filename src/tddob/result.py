"""The outcome of one simulation: time-first arrays, metadata, success flag.

A :class:`Result` is what :func:`tddob.simulate` returns and what metrics, plots, reports
and sweeps consume. ``save`` writes one ``.npz`` (the arrays plus the metadata as a JSON
string inside it) and a human-readable ``.json`` copy of the metadata beside it, both
atomically (:mod:`tddob.io`); ``Result.load`` reads the ``.npz`` back exactly.
"""

from __future__ import annotations

import contextlib
import io as _io
import json
import os
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from tddob.errors import ConfigError, DependencyMissingError, ShapeError
from tddob.io import json_ready, write_bytes, write_json

if TYPE_CHECKING:
    from tddob.judgment.verdict import Verdict

__all__ = ["Result", "package_versions", "ARRAY_FIELDS", "json_image"]

#: the per-sample arrays of a Result, in order (d_hat may be None)
ARRAY_FIELDS = ("t", "q", "theta", "v", "a", "tau_cmd", "tau_applied", "q_ref", "v_ref",
                "a_ref", "friction", "disturbance", "d_hat")
_META_KEY = "__metadata_json__"
_FORMAT = 1


def package_versions() -> dict[str, str]:
    """Versions of tddob, pinocchio and numpy (stored in every Result)."""
    import pinocchio as pin

    from tddob import __version__

    return {"tddob": __version__, "pinocchio": str(pin.__version__), "numpy": np.__version__}


#: a saved Result may unpack to at most this many bytes (checked from the archive's
#: directory before anything is decompressed: a 1.4 MB file unpacking to 1.4 GB is refused)
MAX_RESULT_BYTES = 1024**3
#: the deepest nesting of lists/dicts a Result's metadata may have
MAX_METADATA_DEPTH = 32


def _check_archive(zf: zipfile.ZipFile) -> None:
    """Refuse an .npz whose members would decompress past MAX_RESULT_BYTES, or whose
    members are encrypted or compressed by a method zipfile cannot read."""
    infos = zf.infolist()
    total = sum(i.file_size for i in infos)
    if total > MAX_RESULT_BYTES:
        raise ValueError(f"it unpacks to {total / 1e9:.3g} GB, over the "
                         f"{MAX_RESULT_BYTES / 1e9:.3g} GB limit")
    for i in infos:
        if i.flag_bits & 0x1:
            raise ValueError(f"member {i.filename!r} is encrypted")
        if i.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED, zipfile.ZIP_BZIP2,
                                   zipfile.ZIP_LZMA):
            raise ValueError(f"member {i.filename!r} uses compression method "
                             f"{i.compress_type}, which is not read")
        if i.filename.startswith(_META_KEY) and i.file_size > 16 * 1024**2:
            raise ValueError(f"its metadata is {i.file_size} bytes, over 16 MiB")


def _header_schema() -> Any:
    from tddob import _input as inp

    return inp.Table({"format": inp.Int(1, _FORMAT), "success": inp.Bool(),
                      "message": inp.Str(max_len=1 << 20),
                      "diverged_at": inp.AnyOf(inp.Null(), inp.Num(finite=False)),
                      "metadata": inp.Table({}, extra=inp.Any_())},
                     required=("success", "message", "diverged_at", "metadata"))


#: what can go wrong inside an archive: zipfile's and numpy's own errors, an encrypted
#: member (RuntimeError), an unknown method (NotImplementedError), a corrupt deflate /
#: lzma / bzip2 stream, a garbled .npy header (tokenize / ast errors)
def archive_errors() -> tuple[type[BaseException], ...]:
    import bz2  # noqa: F401 - _bz2 raises OSError
    import lzma
    import tokenize
    import zlib

    return (OSError, EOFError, ValueError, TypeError, KeyError, zipfile.BadZipFile,
            RuntimeError, NotImplementedError, zlib.error, lzma.LZMAError, tokenize.TokenError,
            SyntaxError, OverflowError, RecursionError, MemoryError, IndexError, AttributeError,
            ConfigError)


@contextlib.contextmanager
def open_npz(path: Path, what: str = "Result (.npz)") -> Iterator[Any]:
    """``np.load`` of a regular file of bounded size (:func:`tddob._input.open_regular`),
    checked as a zip (:func:`_check_archive`) before anything is decompressed; nothing is
    unpickled. Errors inside are those of :func:`archive_errors`."""
    from tddob import _input as inp

    fd = inp.open_regular(path, what=what, max_bytes=MAX_RESULT_BYTES + (1 << 24))
    with os.fdopen(fd, "rb") as f:
        if not zipfile.is_zipfile(f):
            raise ValueError("not an .npz archive (a zip of .npy arrays)")
        f.seek(0)
        with zipfile.ZipFile(f) as zf:
            _check_archive(zf)
        f.seek(0)
        with np.load(f, allow_pickle=False) as z:
            yield z


@dataclass(eq=False)
class Result:
    """One run, sampled at the logged sampling instants (N rows).

    Attributes:
        t: (N,) sampling instants [s].
        q: (N, nq) true configurations (Pinocchio's; nq != nv for continuous joints).
        theta: (N, nv) true joint coordinates [rad or m].
        v: (N, nv) true joint velocities [rad/s].
        a: (N, nv) plant acceleration at t_k under tau_applied_k [rad/s^2].
        tau_cmd: (N, nv) the controller's torque (for ``"ideal"`` controllers, the
            closed-loop tau0 - G a) [N m].
        tau_applied: (N, nv) after saturation, held over [t_k, t_k+1) [N m].
        q_ref, v_ref, a_ref: (N, nv) the reference at t_k.
        friction: (N, nv) the plant's friction f(v_k) at t_k [N m].
        disturbance: (N, nv) the external disturbance d(t_k) [N m].
        d_hat: (N, nv) the controller's disturbance estimate, or None.
        metadata: robot, controller spec, T, substeps, integrator, seed, versions, ...
        success: False when the run diverged, or completed with a loop that does not
            hold (its verdict grows, is saturated or chattering, or the arm left the
            URDF's position or velocity range); message says what happened and when
            (never a plain "completed" for such a loop: see ``verdict``).
        diverged_at: the sampling instant at which divergence was detected [s], or None.
    """

    t: np.ndarray
    q: np.ndarray
    theta: np.ndarray
    v: np.ndarray
    a: np.ndarray
    tau_cmd: np.ndarray
    tau_applied: np.ndarray
    q_ref: np.ndarray
    v_ref: np.ndarray
    a_ref: np.ndarray
    friction: np.ndarray
    disturbance: np.ndarray
    d_hat: np.ndarray | None = None
    metadata: dict[str, Any] = field(default_factory=dict)
    success: bool = True
    message: str = ""
    diverged_at: float | None = None

    def __post_init__(self) -> None:
        # metadata is kept as its JSON image (tuples -> lists, numpy scalars -> numbers),
        # so that a saved and loaded Result equals the one in memory
        self.metadata = json_image(self.metadata)
        self.t = np.asarray(self.t, dtype=float)
        if self.t.ndim != 1:
            raise ShapeError(f"t: expected shape (N,), got {self.t.shape}")
        N = self.t.size
        for name in ARRAY_FIELDS[1:]:
            arr = getattr(self, name)
            if arr is None:
                if name != "d_hat":
                    raise ConfigError(f"{name}: required, got None")
                continue
            arr = np.asarray(arr, dtype=float)
            if arr.ndim != 2 or arr.shape[0] != N:
                raise ShapeError(f"{name}: expected shape ({N}, n), got {arr.shape}")
            setattr(self, name, arr)

    # ----------------------------------------------------------------- views
    @property
    def nv(self) -> int:
        return int(self.theta.shape[1])

    @property
    def joint_names(self) -> list[str]:
        names = self.metadata.get("joint_names")
        return list(names) if names and len(names) == self.nv else \
            [f"joint{j + 1}" for j in range(self.nv)]

    @property
    def error(self) -> np.ndarray:
        """e = q_ref - theta, (N, nv) [rad or m]."""
        return self.q_ref - self.theta

    @property
    def verdict(self) -> Verdict:
        """Settling, growing, oscillating, saturated, chattering, diverged or undetermined,
        with its evidence (error and torque) and the analysis' prediction
        (:mod:`tddob.judgment.verdict`). Stored by
        :func:`tddob.simulate`; computed from the arrays (without a prediction) for a Result
        that has none."""
        from tddob.judgment.verdict import Verdict, run_verdict

        stored = self.metadata.get("verdict")
        if isinstance(stored, dict):
            return Verdict.from_dict(stored)
        return run_verdict(self.t, self.error, self.v_ref - self.v, self.v_ref, self.a_ref,
                           diverged=self.diverged_at is not None,
                           plant=self.metadata.get("plant"), tau=self.tau_applied,
                           tau_cmd=self.tau_cmd)

    @property
    def stable(self) -> bool:
        """True when the run did not diverge and its error envelope is not growing (see
        :attr:`verdict`); ``success`` alone only says the divergence bounds held."""
        return self.success and self.verdict.stable

    def __len__(self) -> int:
        return int(self.t.size)

    def __repr__(self) -> str:
        md = self.metadata
        ctrl = md.get("controller", {}).get("name", "?") if isinstance(md.get("controller"),
                                                                      dict) else "?"
        return (f"Result({md.get('robot', '?')}, controller={ctrl}, N={len(self)}, "
                f"T={md.get('T', '?')}, success={self.success}, "
                f"verdict={self.verdict.kind}, message={self.message!r})")

    # ------------------------------------------------------------ conversion
    @property
    def joint_units(self) -> list[str]:
        """Per joint, the coordinate's unit: "rad" (revolute) or "m" (prismatic)."""
        units = self.metadata.get("joint_units")
        return list(units) if units and len(units) == self.nv else ["rad"] * self.nv

    def column_units(self) -> dict[str, str]:
        """The unit of each :meth:`to_dataframe` column (also in ``df.attrs["units"]``)."""
        return dict(self._columns()[1])

    def _columns(self) -> tuple[dict[str, np.ndarray], dict[str, str]]:
        names, units = self.joint_names, self.joint_units
        torque = ["N m" if u == "rad" else "N" for u in units]
        per_field = {"theta": units, "q_ref": units,
                     "v": [f"{u}/s" for u in units], "v_ref": [f"{u}/s" for u in units],
                     "a": [f"{u}/s^2" for u in units], "a_ref": [f"{u}/s^2" for u in units]}
        cols: dict[str, np.ndarray] = {}
        col_units: dict[str, str] = {}
        for name in ("theta", "v", "a", "q_ref", "v_ref", "a_ref", "tau_cmd", "tau_applied",
                     "friction", "disturbance", "d_hat", "q"):
            arr = getattr(self, name)
            if arr is None or (name == "q" and arr.shape[1] == self.nv):
                continue  # q is theta unless some joint has nq != nv (continuous joints)
            for j in range(arr.shape[1]):
                if name == "q":  # Pinocchio's coordinates (cos / sin of continuous joints)
                    label, unit = f"q[{j}]", "-"
                else:
                    label, unit = f"{name}[{names[j]}]", per_field.get(name, torque)[j]
                key = f"{label} [{unit}]"
                cols[key] = arr[:, j]
                col_units[key] = unit
        return cols, col_units

    def to_dataframe(self) -> Any:
        """A pandas DataFrame indexed by ``t [s]``, one column per array and joint, named
        ``signal[joint] [unit]`` (``theta[joint1] [rad]``, ``v[joint1] [rad/s]``,
        ``tau_applied[joint1] [N m]``, ...; m and N for prismatic joints). Pinocchio's q
        appears only when it differs from theta (continuous joints: ``q[i] [-]``, i its
        coordinate index). ``df.attrs["units"]`` maps each column to its unit."""
        try:
            import pandas as pd
        except ImportError as e:
            raise DependencyMissingError(
                "to_dataframe needs pandas (pip install 'tddob[tables]')") from e
        cols, units = self._columns()
        df = pd.DataFrame(cols, index=pd.Index(self.t, name="t [s]"))
        df.attrs["units"] = units
        return df

    # --------------------------------------------------------------- storage
    def save(self, path: str | Path) -> Path:
        """Write ``path`` (.npz: arrays + metadata) and ``path`` with suffix .json (metadata).

        Both are written atomically. Returns the .npz path.
        """
        path = Path(path)
        header = {"format": _FORMAT, "success": bool(self.success), "message": self.message,
                  "diverged_at": self.diverged_at, "metadata": self.metadata}
        text = json.dumps(header, allow_nan=True)
        arrays: dict[str, Any] = {name: getattr(self, name) for name in ARRAY_FIELDS
                                  if getattr(self, name) is not None}
        arrays[_META_KEY] = np.array(text)
        buf = _io.BytesIO()
        np.savez(buf, **arrays)
        write_bytes(path, buf.getvalue())
        write_json(path.with_suffix(".json"), json_ready(header))
        return path

    @classmethod
    def load(cls, path: str | Path) -> Result:
        """Read a Result written by :meth:`save`.

        Raises:
            ConfigError: ``path`` is missing, not a file, or not a complete tddob Result
                (truncated, corrupt, pickled objects, wrong metadata); the message names
                the file and what is wrong. Nothing in the file is unpickled.
        """
        from tddob import _input as inp

        if not isinstance(path, (str, Path)):
            raise ConfigError(f"path: expected a file path, got {type(path).__name__}")
        path = Path(path)
        label = inp.label_of(path)
        # missing, a folder, a FIFO, a device, too large: said as such (then read below)
        os.close(inp.open_regular(path, what="file", label=f"path: {label}",
                                  max_bytes=MAX_RESULT_BYTES + (1 << 24)))
        member = None
        try:
            with open_npz(path) as z:
                if _META_KEY not in z.files:
                    raise ValueError("no metadata")
                member = _META_KEY + ".npy"
                header = inp.json_loads(str(z[_META_KEY]), "its metadata",  # seeds: 128 bits
                                        max_depth=MAX_METADATA_DEPTH, max_int_bits=1024)
                inp.validate(_header_schema(), header, "metadata header")
                arrays: dict[str, Any] = {}
                for name in ARRAY_FIELDS:
                    member = name + ".npy"
                    arrays[name] = z[name] if name in z.files else None
                member = None
            diverged_at = header["diverged_at"]
            if diverged_at is not None:
                diverged_at = float(diverged_at)
            return cls(**arrays, metadata=header["metadata"], success=header["success"],
                       message=header["message"], diverged_at=diverged_at)
        except archive_errors() as e:
            # json.JSONDecodeError and numpy's pickle refusal are ValueErrors
            text = " ".join(str(e).split())[:160]
            where = f", member {member}" if member else ""
            raise ConfigError(f"path: {label} is not a tddob Result, or not readable{where} "
                              f"({type(e).__name__}: {text})") from None

    def equals(self, other: Result) -> bool:
        """Exact equality of every array (NaN = NaN), the metadata and the flags."""
        for f in fields(self):
            a, b = getattr(self, f.name), getattr(other, f.name)
            if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
                if a is None or b is None or a.shape != b.shape or a.dtype != b.dtype:
                    return False
                if not np.array_equal(a, b, equal_nan=True):
                    return False
            elif a != b:
                return False
        return True

    # --------------------------------------------------------------- figures
    def plot(self, path: str | Path | None = None, *, joints: Any = None, ax: Any = None,
             label: str | None = None) -> Any:
        """Per joint: desired vs actual position, tracking error, commanded/applied torque
        (with the plant's torque limits, dashed, when it has them).

        Args:
            path: if given, the figure is also written there (atomically; PNG by suffix).
            joints: indices of the joints to show (default all).
            ax: None (a new Figure, 3 columns per joint), one matplotlib Axes (the tracking
                error of the joints is drawn into it, labelled: to overlay runs), or a
                (len(joints), 3) array of Axes to draw the full layout into.
            label: the legend label of the run when drawing into one Axes (default its
                controller and robot).

        Returns:
            The matplotlib Figure (the given Axes' figure when ``ax`` is given).
        """
        idx = self._joint_indices(joints)
        names = self.joint_names
        e = self.error
        if ax is not None and hasattr(ax, "plot"):  # one Axes: the error of each joint
            base = label if label is not None else self._title()
            for j in idx:
                ax.plot(self.t, e[:, j], lw=0.9,
                        label=f"{base} {names[j]}" if len(idx) > 1 else base)
            ax.set_xlabel("t [s]")
            ax.set_ylabel(f"error [{self.joint_units[idx[0]]}]")
            ax.legend(loc="best", fontsize="small")
            fig = ax.figure
        else:
            if ax is None:
                Figure = _figure_class()
                fig = Figure(figsize=(12, 2.3 * len(idx) + 0.8), layout="constrained")
                axes = fig.subplots(len(idx), 3, squeeze=False, sharex=True)
                fig.suptitle(self._title())
            else:
                axes = np.asarray(ax, dtype=object).reshape(-1, 3) if np.size(ax) else ax
                if np.shape(axes) != (len(idx), 3):
                    raise ShapeError(f"ax: expected one Axes or a ({len(idx)}, 3) array of "
                                     f"Axes, got shape {np.shape(ax)}")
                fig = axes[0][0].figure
            self._plot_layout(axes, idx, e)
        if path is not None:
            _save_figure(fig, path)
        return fig

    def _plot_layout(self, axes: Any, idx: list[int], e: np.ndarray) -> None:
        names, units = self.joint_names, self.joint_units
        for r, j in enumerate(idx):
            ax = axes[r][0]
            ax.plot(self.t, self.q_ref[:, j], "--", color="0.4", label="desired")
            ax.plot(self.t, self.theta[:, j], color="C0", label="actual")
            ax.set_ylabel(f"{names[j]}\nposition [{units[j]}]")
            ax = axes[r][1]
            ax.plot(self.t, e[:, j], color="C3")
            ax.axhline(0.0, color="0.7", lw=0.8)
            ax.set_ylabel(f"error [{units[j]}]")
            ax = axes[r][2]
            ax.plot(self.t, self.tau_cmd[:, j], color="C1", lw=0.8, label="commanded")
            ax.step(self.t, self.tau_applied[:, j], where="post", color="C2", lw=0.8,
                    label="applied")
            lim = self._torque_limit(j)
            if lim is not None:  # the effort limit the verdict judges the torque against
                for sgn in (1, -1):
                    ax.axhline(sgn * lim, color="0.3", ls="--", lw=0.8,
                               label="limit" if sgn > 0 else None)
            ax.set_ylabel(f"torque [{'N m' if units[j] == 'rad' else 'N'}]")
        axes[0][0].legend(loc="best", fontsize="small")
        axes[0][2].legend(loc="best", fontsize="small")
        for c in range(3):
            axes[-1][c].set_xlabel("t [s]")

    def _torque_limit(self, j: int) -> float | None:
        """The plant's torque limit of joint j [N m] (None: off or unknown)."""
        plant = self.metadata.get("plant")
        lim = plant.get("tau_limit") if isinstance(plant, dict) else None
        if lim is None:
            return None
        vals = lim if isinstance(lim, list) else [lim] * self.nv
        x = vals[j] if j < len(vals) else None
        return float(x) if isinstance(x, (int, float)) else None

    def _joint_indices(self, joints: Any) -> list[int]:
        if joints is None:
            return list(range(self.nv))
        items = [joints] if isinstance(joints, (int, np.integer)) else joints
        if isinstance(items, str) or not hasattr(items, "__iter__"):
            raise ConfigError(f"joints: expected joint indices, got {joints!r}")
        items = list(items)
        if not items or any(isinstance(j, bool) or not isinstance(j, (int, np.integer))
                            or not 0 <= j < self.nv for j in items):
            raise ConfigError(f"joints: expected indices in 0..{self.nv - 1}, got {items!r}")
        return [int(j) for j in items]

    def plot_friction(self, path: str | Path | None = None) -> Any:
        """The plant's friction torque per joint at the sampling instants (the paper's Fig. 6)."""
        Figure = _figure_class()
        names = self.joint_names
        fig = Figure(figsize=(8, 2.2 * self.nv + 0.6), layout="constrained")
        axes = fig.subplots(self.nv, 1, squeeze=False, sharex=True)
        for j in range(self.nv):
            ax = axes[j][0]
            ax.plot(self.t, self.friction[:, j], color="C4", lw=0.8, label="friction f(v_k)")
            if np.any(self.disturbance[:, j]):
                ax.plot(self.t, self.disturbance[:, j], color="C5", lw=0.8,
                        label="disturbance d(t_k)")
                ax.legend(loc="best", fontsize="small")
            ax.set_ylabel(f"{names[j]}\n[N m]")
        axes[-1][0].set_xlabel("t [s]")
        fig.suptitle("friction torque: " + self._title())
        if path is not None:
            _save_figure(fig, path)
        return fig

    def _title(self) -> str:
        md = self.metadata
        ctrl = md.get("controller", {})
        name = ctrl.get("name", "?") if isinstance(ctrl, dict) else "?"
        return f"{md.get('robot', '?')}  {name}  T = {md.get('T', '?')} s{self._status()}"

    def _status(self) -> str:
        """A failed run's headline for a title: "diverged at t = X s", or the message's
        first clause with the verdict's kind ("completed; chattering"; the whole message,
        with its diagnosis, is in ``message``)."""
        if self.success:
            return ""
        if self.diverged_at is not None:
            return f"  [DIVERGED at t = {self.diverged_at:.4g} s]"
        head = str(self.message).split(";")[0].split(": ")[0].strip()
        head = head if len(head) <= 60 else head[:57] + "..."
        kind = self.verdict.kind
        return f"  [{head}{'' if kind in head.lower() else f'; {kind}'}]"


def _figure_class() -> Any:
    try:
        from matplotlib.figure import Figure
    except ImportError as e:
        raise DependencyMissingError("plotting needs matplotlib (pip install matplotlib)") from e
    return Figure


def subplots(nrows: int = 1, ncols: int = 1, *, figsize: Any = None,
             constrained_layout: bool = False, **kw: Any) -> tuple[Any, Any]:
    """``pyplot.subplots`` without pyplot: a matplotlib Figure (drawn by its own Agg
    canvas when saved) and its axes, so that library plots never switch or use the user's
    backend nor register figures with pyplot (nothing to close)."""
    Figure = _figure_class()
    fig = Figure(figsize=figsize, layout="constrained" if constrained_layout else None)
    return fig, fig.subplots(nrows, ncols, **kw)


def _save_figure(fig: Any, path: str | Path) -> Path:
    """Write a matplotlib Figure atomically (the format follows the suffix, PNG by default)."""
    from tddob.io import atomic_path

    path = Path(path)
    fmt = path.suffix.lstrip(".") or "png"
    with atomic_path(path, suffix=f".{fmt}") as tmp:
        fig.savefig(tmp, dpi=110, format=fmt)
    return path


def _np_default(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"metadata: {type(obj).__name__} is not JSON-serialisable")


def json_image(obj: Any) -> Any:
    """What ``json.loads(json.dumps(obj, default=...))`` gives (numpy scalars and arrays as
    Python numbers and lists), built without the text: dicts with str keys (int, float,
    bool and None keys as JSON writes them), tuples as lists, str / int / float
    subclasses as the base types, NaN and inf kept; a TypeError for anything else. A
    Result's metadata is kept as this image (the round trip through text cost about
    0.3 ms per run, mostly writing and parsing floats)."""
    tp = type(obj)
    if tp is float or tp is str or tp is int or obj is None or tp is bool:
        return obj
    if isinstance(obj, dict):
        return {k if type(k) is str else _json_key(k): json_image(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [v if type(v) is float else json_image(v) for v in obj]
    if isinstance(obj, str):
        return str.__str__(obj)
    if isinstance(obj, int):  # bool's subclasses cannot exist; an int subclass is its int
        return int.__int__(obj)
    if isinstance(obj, float):
        return float.__float__(obj)
    return json_image(_np_default(obj))


def _json_key(key: Any) -> str:
    """A dict key as JSON writes it (json.encoder's rules), or the TypeError it raises."""
    if isinstance(key, str):
        return str.__str__(key)
    if isinstance(key, float):
        return json.dumps(float.__float__(key))
    if key is True or key is False or key is None:
        return json.dumps(key)
    if isinstance(key, int):
        return int.__repr__(key)
    raise TypeError(f"keys must be str, int, float, bool or None, not {type(key).__name__}")


