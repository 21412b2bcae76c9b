"""The worker side of a sweep: build a case's objects, run a batch of cases, make rows.

:func:`run_batch` is what an executor runs (a plain module-level function of plain
data, so it pickles for a process pool and for Dask). It never raises for a case: a
case whose parameters are invalid, or whose loop diverges, is a row whose ``status``
says so (``"error"`` with the reason, ``"diverged"`` with the time). Robots and M̂ are
cached per process, keyed by their parameters.
"""

from __future__ import annotations

import math
import platform
import time
import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from tddob.scenario import BuiltScenario, Scenario
from tddob.sweep.cases import canonical_json, flatten_case

__all__ = ["BuiltCase", "build_case", "run_batch", "predict", "ROW_STATUS"]

#: a row's ``status``: "ok" (ran to the end and its verdict settles: error and torque),
#: "unsettled" (ran to the end with another verdict: growing, saturated, chattering,
#: oscillating, undetermined, or out of the URDF's range; ``verdict`` says which),
#: "diverged" (stopped by the divergence bounds), "error" (could not be built or run: the
#: message says why)
ROW_STATUS = ("ok", "unsettled", "diverged", "error")
_MAX_MESSAGE = 500

#: the objects of one case (a case is a scenario: :class:`tddob.scenario.BuiltScenario`)
BuiltCase = BuiltScenario


def build_case(case: Mapping[str, Any]) -> BuiltScenario:
    """The Plant, controller, reference and simulate() arguments of a normalised case:
    ``Scenario.from_dict(case).build()`` with the robot and M̂ cached per process.

    Raises:
        TddobError (ConfigError, UnknownNameError, ...) / ValueError: invalid parameters.
    """
    return Scenario.from_dict(case).build(cache=True)


def predict(built: BuiltCase) -> dict[str, Any]:
    """The linear prediction of a case: ``tddob.analysis`` about its start and its goal.

    The plant is linearised (``LinearPlant.from_robot``, gravity linearised, the
    friction's viscous part; Coulomb friction, saturation and noise have no
    linearisation) about the initial configuration and about the final reference; the
    prediction is "stable" when the discrete closed loop is stable about both.

    Returns:
        ``pred_stable`` (bool or None), ``pred_rho`` (the larger spectral radius),
        ``pred_growth`` [1/s] (the larger ln(rho)/T), ``pred_note`` ('' or why none).
    """
    from tddob.analysis import LinearPlant, linearize, spec_from

    fr = built.plant.friction
    viscous = 0.0 if fr is None else fr.Fv
    try:
        spec = spec_from(built.controller)
        rho, growth = -math.inf, -math.inf
        for q in (built.q0, built.q_goal):
            lp = LinearPlant.from_robot(built.plant.robot, q, viscous=viscous,
                                        gravity="linearised")
            lin = linearize(spec, lp)
            rho, growth = max(rho, lin.rho), max(growth, lin.growth)
    except Exception as e:  # no prediction is not a failed case
        return {"pred_stable": None, "pred_rho": math.nan, "pred_growth": math.nan,
                "pred_note": _message(e)}
    return {"pred_stable": bool(rho < 1.0), "pred_rho": float(rho), "pred_growth": float(growth),
            "pred_note": ""}


def _message(e: BaseException) -> str:
    text = f"{type(e).__name__}: {e}".replace("\n", " ")
    return text if len(text) <= _MAX_MESSAGE else text[: _MAX_MESSAGE - 3] + "..."


def _versions() -> dict[str, str]:
    from tddob.result import package_versions

    v = {f"version.{k}": str(x) for k, x in package_versions().items()}
    v["version.python"] = platform.python_version()
    return v


def _base_row(case: Mapping[str, Any], cid: str, index: int, sweep: str) -> dict[str, Any]:
    row: dict[str, Any] = {"case_id": cid, "sweep": sweep, "index": index,
                           "params_json": canonical_json(case)}
    row.update(flatten_case(case))
    return row


def _result_row(built: BuiltCase, result: Any) -> dict[str, Any]:
    from tddob.metrics import joint_metrics

    v = result.verdict
    ok = result.success and v.settles
    row: dict[str, Any] = {
        "status": "ok" if ok else ("diverged" if result.diverged_at is not None
                                   else "unsettled"),
        "success": bool(result.success),
        "diverged_at": math.nan if result.diverged_at is None else float(result.diverged_at),
        "message": "" if ok else str(result.message)[:_MAX_MESSAGE],
        "steps_done": int(result.metadata.get("steps_done", len(result))),
        "verdict": v.kind, "verdict_rate": float(v.rate),
        "verdict_stable": v.run_stable, "verdict_cause": v.cause,
    }
    for j in joint_metrics(result, **built.metric_kwargs):
        joint = j.pop("joint")
        for k, v in j.items():
            row[f"{k}[{joint}]"] = float(v)
    return row


def _simulate_group(built: Sequence[BuiltCase], *, batched: bool = True
                    ) -> list[tuple[Any, float]]:
    """(Result or the exception raised, wall seconds) of cases that share one robot.

    With ``batched``, cases that share what :func:`tddob.loop.batched.simulate_batch` needs
    shared (T, duration, the plant step each takes, integrator, bounds, the controller's
    acceleration input) are stepped together (equal to one-by-one :func:`tddob.simulate` to ~1e-15;
    each case's wall time is the batch's divided by its size). A batch that raises is
    run again case by case, so one bad case stays one error row. The others, and every
    case without ``batched``, run one by one.
    """
    from tddob.loop import simulate

    out: list[tuple[Any, float] | None] = [None] * len(built)
    simulate_batch: Any = None
    if batched and len(built) > 1:
        try:
            from tddob.loop.batched import simulate_batch
        except ImportError:  # pragma: no cover - the batched rollout is optional here
            simulate_batch = None
    if simulate_batch is not None:
        groups: dict[tuple[Any, ...], list[int]] = {}
        for i, b in enumerate(built):
            k = b.sim_kwargs
            if k.get("loop", "auto") != "auto":
                continue  # a case that asks for a strategy runs alone, on that strategy
            step = k["substeps"]
            if step == "auto":  # a batch shares one step: group by the step each case takes
                from tddob.loop.step import auto_substeps

                try:
                    step = auto_substeps(b.plant, b.controller, b.reference, T=k["T"],
                                         duration=k["duration"], integrator=k["integrator"],
                                         q0=k.get("q0"))
                except Exception:
                    continue  # one by one below: the case gets its own error row
            key = (k["T"], k["duration"], step, k["integrator"], k["q_bound"],
                   k["v_bound"], k["log_every"], k["check_reference"],
                   getattr(b.controller, "acceleration", None))
            groups.setdefault(key, []).append(i)
        for idx in groups.values():
            if len(idx) < 2:
                continue
            arms = [built[i] for i in idx]
            kw = {k: v for k, v in arms[0].sim_kwargs.items()
                  if k not in ("q0", "v0", "seed", "loop")}
            t0 = time.perf_counter()
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    br = simulate_batch([a.plant for a in arms], [a.controller for a in arms],
                                        [a.reference for a in arms],
                                        q0=np.array([a.sim_kwargs["q0"] for a in arms]),
                                        v0=np.array([a.sim_kwargs["v0"] for a in arms]),
                                        seeds=[a.sim_kwargs["seed"] for a in arms], **kw)
            except Exception:
                continue  # one by one below: the failing case gets its own reason
            per = (time.perf_counter() - t0) / len(idx)
            for i, arm in zip(idx, br.results, strict=True):
                out[i] = (arm, per)
    for i, b in enumerate(built):
        if out[i] is not None:
            continue
        t0 = time.perf_counter()
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # reference-limit warnings: per case, noise
                res: Any = simulate(b.plant, b.controller, b.reference, **b.sim_kwargs)
        except Exception as e:
            res = e
        out[i] = (res, time.perf_counter() - t0)
    return [o for o in out if o is not None]


def run_batch(cases: Sequence[Mapping[str, Any]], ids: Sequence[str], indices: Sequence[int],
              *, sweep: str = "sweep", analysis: bool = True,
              batched: bool = True) -> list[dict[str, Any]]:
    """One row per case (same order); never raises for a case (see the module docstring).

    Args:
        cases: normalised cases (:func:`tddob.sweep.normalise_case`), one robot.
        ids: their case ids.  indices: their positions in the sweep.
        sweep: the sweep's name (a column).
        analysis: add the linear prediction (:func:`predict`) to every row.
        batched: step compatible cases together (:func:`tddob.loop.batched.simulate_batch`).
    """
    versions = _versions()
    rows: list[dict[str, Any] | None] = [None] * len(cases)
    built: list[tuple[int, BuiltCase, dict[str, Any], float]] = []
    for i, case in enumerate(cases):
        t0 = time.perf_counter()
        row = _base_row(case, ids[i], indices[i], sweep)
        try:
            b = build_case(case)
        except Exception as e:
            row.update(_error_row(e))
            row.update(_nan_prediction("case not built") if analysis else {})
            row["wall_time_s"] = time.perf_counter() - t0
            rows[i] = {**row, **versions}
            continue
        built.append((i, b, row, time.perf_counter() - t0))
    results = _simulate_group([b for _, b, _, _ in built], batched=batched)
    for (i, b, row, t_build), (res, t_sim) in zip(built, results, strict=True):
        t0 = time.perf_counter()
        if not isinstance(res, BaseException):
            try:  # the metrics of a run can refuse its values too: still this case's row
                row.update(_result_row(b, res))
            except Exception as e:
                res = e
        if isinstance(res, BaseException):
            row.update(_error_row(res))
        if analysis:
            row.update(predict(b))
        # build + simulation + metrics and prediction: the only column that varies by run
        row["wall_time_s"] = t_build + t_sim + time.perf_counter() - t0
        rows[i] = {**row, **versions}
    return [r for r in rows if r is not None]


def _error_row(e: BaseException) -> dict[str, Any]:
    """The columns of a case that could not be built, run or measured."""
    return {"status": "error", "success": False, "diverged_at": math.nan,
            "message": _message(e), "steps_done": 0, "verdict": "error",
            "verdict_rate": math.nan}


def _nan_prediction(note: str) -> dict[str, Any]:
    return {"pred_stable": None, "pred_rho": math.nan, "pred_growth": math.nan,
            "pred_note": note}
