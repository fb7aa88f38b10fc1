"""Paired differences against a hand computation."""

import math

import numpy as np
import pytest

from arm_nbv.evaluation.paired import paired_difference


def test_paired_difference_matches_the_hand_computed_t_interval():
    d = paired_difference([11.0, 12.0, 13.0, 16.0, 7.0], [10.0, 10.0, 10.0, 10.0, float("nan")])
    # d = 1, 2, 3, 6 (the pair with a NaN is left out): mean 3, s = sqrt(14 / 3), t(0.975, 3) = 3.182446
    se = math.sqrt(14 / 3) / 2
    assert (d.mean, d.pairs, d.wins) == (3.0, 4, 4)
    assert d.se == pytest.approx(se, rel=1e-12)
    assert d.lo == pytest.approx(3 - 3.182446 * se, abs=1e-5) and d.hi == pytest.approx(3 + 3.182446 * se, abs=1e-5)
    assert d.lo < 0 < d.hi  # four wins out of four, yet not significant at 95 %


def test_paired_difference_counts_wins_and_degenerates_clearly():
    d = paired_difference([1.0, 0.0, 2.0], [0.0, 1.0, 1.0])
    assert d.wins == 2 and d.mean == pytest.approx(1 / 3)
    one = paired_difference([2.0], [1.0])
    assert one.mean == 1.0 and one.pairs == 1 and math.isnan(one.se) and math.isnan(one.lo)
    none = paired_difference([], [])
    assert none.pairs == 0 and math.isnan(none.mean)
    with pytest.raises(ValueError, match="pairs must match"):
        paired_difference([1.0, 2.0], [1.0])
    assert np.isfinite(paired_difference([1.0, 1.0], [0.0, 0.0]).lo)  # zero spread: a zero-width interval
