"""tddob.analysis.workspace: the alpha x configuration map over sampled poses.

Oracle: the TDE condition rho(I - M(q)^-1 alpha M̂) < 1 (tddob.model.inertia's pencil
eigenvalues, no loop at all), which at T = 0.1 ms, without friction and with gravity
compensated, decides the TD DOB's stability pose by pose on the paper's arm; and
``linearize`` at a single pose.
"""

from __future__ import annotations

import numpy as np
import pytest

from tddob.analysis import LinearPlant, LoopSpec, linearize
from tddob.analysis.workspace import sample_poses, workspace_map
from tddob.errors import ConfigError
from tddob.model import inertia
from tddob.model.inertia import pencil_eigenvalues


def test_tddob_workspace_share_is_the_tde_condition(two_link):
    Mh = inertia.constant_part(two_link)
    alphas = [0.4, 0.8, 1.2]
    w = workspace_map(two_link, LoopSpec("tddob", Mh, 1e-4), alpha=alphas, n_poses=24,
                      gravity="compensated")
    for i, a in enumerate(alphas):
        tde = [np.max(np.abs(1 - pencil_eigenvalues(
            two_link.mass_matrix(two_link.configuration(q)), a * Mh))) < 1 for q in w.poses]
        assert np.array_equal(w.stable[i], tde), a
    assert w.share_stable[0] == 1.0 and 0 < w.share_stable[2] < 1
    s = w.summary()
    assert s["alpha_stable_everywhere"] == [0.4, 0.4]
    assert all(p["rho"] >= 1 for p in s["unstable_poses"])


def test_one_pose_is_linearize_there(two_link):
    spec = LoopSpec("stddob", inertia.constant_part(two_link), 1e-3, K=2.0, D=10.0)
    w = workspace_map(two_link, spec, n_poses=3, viscous=3.0, seed=2)
    q = w.poses[1]
    lin = linearize(spec, LinearPlant.from_robot(two_link, q, viscous=3.0,
                                                 gravity="linearised"))
    assert w.rho[0, 1] == pytest.approx(lin.rho, rel=1e-12)


def test_poses_are_seeded_and_inside_the_limits(two_link):
    P = sample_poses(two_link, 16, seed=4, margin=0.1)
    assert np.array_equal(P, sample_poses(two_link, 16, seed=4, margin=0.1))
    lo, hi = two_link.position_limits
    lo, hi = np.where(np.isfinite(lo), lo, -np.pi), np.where(np.isfinite(hi), hi, np.pi)
    assert np.all(P >= lo + 0.1 * (hi - lo) - 1e-12) and np.all(P <= hi - 0.1 * (hi - lo) + 1e-12)
    with pytest.raises(ConfigError, match=r"margin: expected a fraction in \[0, 0.5\), got 0.5"):
        sample_poses(two_link, 4, margin=0.5)
