"""Paired differences: one planner against a reference, over the same object × seed pairs.

Two planners run on the same object with the same seed share their initial views and
their test views, so most of what makes one pair's images render better than another's
(the object, the views it is judged from) cancels in the difference. For the pairs
``i = 1..k`` with difference ``d_i`` (planner minus reference):

- mean ``d̄ = Σ d_i / k``; standard error ``s / √k`` with ``s`` the sample standard
  deviation (``ddof = 1``);
- the 95 % interval ``d̄ ± t_{0.975, k−1} · s / √k`` (Student's t, :mod:`scipy.stats`);
- wins: the pairs with ``d_i > 0``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["PairedDifference", "paired_difference"]


@dataclass(frozen=True)
class PairedDifference:
    """The paired difference of one metric (planner minus reference) over ``pairs`` pairs."""

    mean: float
    se: float
    """Standard error of the mean (NaN with fewer than 2 pairs)."""
    lo: float
    """Lower end of the 95 % t interval."""
    hi: float
    """Upper end of the 95 % t interval."""
    wins: int
    """Pairs where the planner is ahead (difference > 0)."""
    pairs: int

    def to_dict(self) -> dict:
        return {"mean": self.mean, "se": self.se, "lo": self.lo, "hi": self.hi, "wins": self.wins, "pairs": self.pairs}


def paired_difference(values: Sequence[float], reference: Sequence[float], confidence: float = 0.95) -> PairedDifference:
    """Statistics of ``values[i] - reference[i]`` over the pairs where both are finite."""
    from scipy import stats

    a = np.asarray(values, float)
    b = np.asarray(reference, float)
    if a.shape != b.shape:
        raise ValueError(f"{a.shape} values against {b.shape} reference values: pairs must match")
    d = (a - b)[np.isfinite(a) & np.isfinite(b)]
    k = len(d)
    if k == 0:
        nan = float("nan")
        return PairedDifference(nan, nan, nan, nan, 0, 0)
    mean = float(d.mean())
    if k < 2:
        return PairedDifference(mean, float("nan"), float("nan"), float("nan"), int((d > 0).sum()), 1)
    se = float(d.std(ddof=1) / math.sqrt(k))
    half = float(stats.t.ppf(0.5 + confidence / 2, k - 1)) * se
    return PairedDifference(mean, se, mean - half, mean + half, int((d > 0).sum()), k)
