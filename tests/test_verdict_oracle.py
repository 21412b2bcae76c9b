"""The verdict's fast evidence (pieces reduced with reduceat, closed-form slopes) against
its slow readable oracle (tests/verdict_oracle.py: a loop over the pieces, np.polyfit):
the same kind and text, every number equal to rounding, on synthetic runs of every kind."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

import verdict_oracle as oracle  # tests/verdict_oracle.py
from tddob.judgment.torque import line_slope, piece_centres, torque_evidence
from tddob.judgment.verdict import envelope_verdict, fit_window

T = 1e-3


def _close(a, b, path=""):
    """Equal to rounding: numbers to 1e-9 relative (1e-12 absolute; a fitted rate 1e-9 1/s,
    polyfit's residue on a flat log envelope over a short window), the rest exactly."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), path
        for k in a:
            _close(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _close(x, y, f"{path}[{i}]")
    elif isinstance(a, float) and not isinstance(a, bool):
        tol = 1e-9 if path.endswith("rate") or ".rates." in path else 1e-12
        assert (math.isnan(a) and math.isnan(b)) or a == pytest.approx(b, rel=1e-9, abs=tol), \
            (path, a, b)
    else:
        assert a == b, (path, a, b)


_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:e[-+]?\d+)?")


def _same_text(a: str, b: str) -> None:
    """The same words, and numbers that print the same or differ at their last printed
    digit (a value on a rounding boundary) or are both rounding residues (< 1e-9)."""
    assert _NUMBER.split(a) == _NUMBER.split(b), (a, b)
    for x, y in zip(_NUMBER.findall(a), _NUMBER.findall(b), strict=True):
        assert x == y or float(x) == pytest.approx(float(y), rel=1e-2, abs=1e-9), (a, b)


def _case(kind: str, rng: np.random.Generator, n: int, nv: int):
    t = np.arange(n) * T
    r = rng.uniform(-3.0, 3.0)
    f = rng.uniform(0.5, 40.0)
    amp = 10.0 ** rng.uniform(-8, -1)
    phase = rng.uniform(0, 2 * np.pi, nv)
    e = amp * np.exp(r * t)[:, None] * np.sin(2 * np.pi * f * t[:, None] + phase)
    if kind == "noise":
        e = amp * rng.standard_normal((n, nv)) * (1 + rng.uniform(0, 0.5) * t / t[-1])[:, None]
    elif kind == "offset":
        e = amp * (1 - np.exp(-rng.uniform(0.5, 4.0) * t))[:, None] * np.ones(nv)
    de = np.gradient(e, T, axis=0)
    lim = rng.uniform(5.0, 100.0, nv)
    tau = lim * 0.5 * np.sin(2 * np.pi * f * t[:, None]) * np.exp(rng.uniform(-1, 1) * t)[:, None]
    if kind == "chatter":
        tau = tau + 0.3 * lim * (-1.0) ** np.arange(n)[:, None]
    tau_cmd = tau.copy()
    if kind in ("saturated", "chatter"):
        tau_cmd = tau_cmd * rng.uniform(1.0, 3.0)
        tau = np.clip(tau_cmd, -lim, lim)
    return t, e, de, tau, tau_cmd, lim


@pytest.mark.parametrize("kind", ["sinusoid", "noise", "offset", "saturated", "chatter"])
def test_the_fast_envelope_verdict_equals_the_readable_one(kind):
    rng = np.random.default_rng(["sinusoid", "noise", "offset", "saturated",
                                 "chatter"].index(kind))
    for _ in range(40):
        n, nv = int(rng.integers(15, 3000)), int(rng.integers(1, 8))
        t, e, de, tau, tau_cmd, lim = _case(kind, rng, n, nv)
        start = int(rng.integers(0, n // 2 + 1))
        floor = float(10.0 ** rng.uniform(-10, -3))
        for kw in ({}, {"tau": tau, "tau_cmd": tau_cmd, "tau_limit": lim.tolist()},
                   {"tau": tau, "tau_cmd": None, "tau_limit": None},
                   {"tau": tau, "tau_cmd": tau_cmd, "tau_limit": [math.inf, *lim[1:]]},
                   {"clipped": np.any(tau != tau_cmd, axis=1)}):
            for d in (de, None):
                fast = envelope_verdict(t, e, d, start=start, floor=floor, **kw)
                slow = oracle.envelope_verdict(t, e, d, start=start, floor=floor, **kw)
                assert fast.kind == slow.kind
                _same_text(fast.text(), slow.text())
                fd, sd = fast.to_dict(), slow.to_dict()
                if fd["rates"].get("worst") != sd["rates"].get("worst"):
                    # a tie between flat envelopes (slope 0), broken by polyfit's residue
                    assert abs(fast.rate) <= 1e-9 and abs(slow.rate) <= 1e-9, (fd, sd)
                    fd["rates"]["worst"] = sd["rates"]["worst"]
                _close(fd, sd)


def test_torque_evidence_with_few_rows_equals_the_readable_one():
    """One row per piece, and fewer rows than pieces (where the per-piece loop's polyfit
    raised on the empty pieces' NaN centres; the fast form answers: every piece of at most
    one row varies by 0, a flat log variation, slope 0)."""
    rng = np.random.default_rng(7)
    for n in (2, 3, 5, 9, 10, 11, 13, 40):
        t = np.arange(n) * T
        tau = rng.standard_normal((n, 3))
        edges = np.linspace(0, n, 11).astype(int)
        with np.errstate(invalid="ignore", divide="ignore"):
            fast = torque_evidence(t, tau, tau * 1.1, [1.0, 2.0, 3.0], edges, 0)
            if n < 10:
                assert fast["rate"] == 0.0 and fast["variation"] == (0.0, 0.0)
                continue
            _close(fast, oracle.torque_evidence(t, tau, tau * 1.1, [1.0, 2.0, 3.0], edges, 0))


def test_line_slope_is_polyfit_s_slope_and_the_centres_the_pieces_means():
    rng = np.random.default_rng(3)
    for _ in range(200):
        m = int(rng.integers(2, 12))
        x = np.sort(rng.uniform(0, 10, m)) + rng.uniform(-1e3, 1e3)
        y = rng.normal(0, 10.0 ** rng.uniform(-6, 3), m)
        assert line_slope(x, y) == pytest.approx(np.polyfit(x, y, 1)[0], rel=1e-9,
                                                 abs=1e-12 * np.abs(y).max())
        t = np.arange(int(rng.integers(10, 500))) * T
        edges = np.linspace(0, t.size, 11).astype(int)
        want = [t[a:b].mean() for a, b in zip(edges[:-1], edges[1:], strict=True)]
        assert piece_centres(t, edges) == pytest.approx(want, rel=1e-12)


def test_the_fit_window_equals_a_per_row_search():
    rng = np.random.default_rng(5)
    for _ in range(100):
        n, nv = int(rng.integers(1, 400)), int(rng.integers(1, 8))
        v = np.where(rng.random((n, nv)) < rng.uniform(0, 0.2), rng.standard_normal((n, nv)),
                     0.0)
        a = np.where(rng.random((n, nv)) < 0.05, np.nan, 0.0)
        t = np.arange(n) * T
        moving = np.flatnonzero(np.any(v != 0.0, axis=1) | np.any(a != 0.0, axis=1))
        rest = 0 if moving.size == 0 else int(moving[-1]) + 1
        if n - rest < n // 5:
            rest = 0
        assert fit_window(t, v, a) == (rest + (n - rest) // 2, n)
