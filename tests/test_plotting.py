"""tddob.plotting: the binning behind every envelope figure."""

from __future__ import annotations

import numpy as np
import pytest

from tddob.plotting import bin_max


def test_the_single_sample_at_the_end_of_a_run_joins_the_last_full_bin() -> None:
    # a 5 s run logged at 1 ms has 5001 samples, the last at t = 5.0 s: alone in its bin, it
    # drew a sudden drop at the end of errors.png (issue 23)
    t = np.arange(5001) * 1e-3
    x = np.exp(0.5 * t)  # a growing envelope: the last bin's max is the run's last value
    tb, eb = bin_max(t, x, 0.05)
    assert tb.size == 100
    assert tb[-1] == pytest.approx(4.975)
    assert eb[-1] == x[-1]
    assert np.all(np.diff(eb) > 0)  # no drop anywhere


def test_a_last_bin_covered_for_half_its_width_or_more_stays_centred_on_its_samples() -> None:
    t = np.arange(5031) * 1e-3  # to 5.03 s: the last bin [5.0, 5.05) is 60 % covered
    tb, eb = bin_max(t, np.ones_like(t), 0.05)
    assert tb.size == 101
    assert tb[-1] == pytest.approx(5.015)
    assert np.all(eb == 1.0)


def test_bins_hold_the_max_and_empty_bins_are_left_out() -> None:
    t = np.array([0.0, 0.01, 0.02, 0.32, 0.33])
    x = np.array([1.0, 3.0, 2.0, 5.0, 4.0])
    tb, eb = bin_max(t, x, 0.1)
    assert tb.tolist() == pytest.approx([0.05, 0.315])  # the last bin: 0.3 to 0.33 s
    assert eb.tolist() == [3.0, 5.0]
    assert bin_max(np.zeros(0), np.zeros(0), 0.1)[0].size == 0
