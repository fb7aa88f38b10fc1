"""Colours of the candidates (by reach verdict, and by utility for the reachable ones) and of the views.

An unreachable candidate gets its verdict's colour (:data:`REASON_COLORS`). A reachable one
the planner scored by utility is coloured on :data:`UTILITY_COLORMAP` from 0 to the
run's largest candidate utility, so that colours compare across steps; reachable ones
without a utility (random initial views, other planners' scores, candidates beyond those
scored) get :data:`REACHABLE_UNSCORED`.
"""

from __future__ import annotations

import numpy as np

__all__ = ["REASON_COLORS", "REACHABLE_UNSCORED", "UNKNOWN_REASON", "UTILITY_COLORMAP", "VIEW_COLOR",
           "CURRENT_VIEW_COLOR", "PATH_COLOR", "candidate_colors", "utility_range", "utility_colors"]

REASON_COLORS: dict[str, tuple[int, int, int]] = {
    "NO_IK": (175, 175, 175),                  # grey: out of reach
    "JOINT_LIMITS": (255, 127, 14),            # orange
    "SELF_COLLISION": (148, 103, 189),         # purple
    "ENVIRONMENT_COLLISION": (214, 39, 40),    # red
}
"""RGB of each unreachable verdict (``reach.Reason`` names, as ``steps.jsonl`` writes them)."""
REACHABLE_UNSCORED = (31, 119, 180)
"""RGB of a reachable candidate without a utility (blue)."""
UNKNOWN_REASON = (0, 0, 0)
"""RGB of a verdict this table does not know."""
UTILITY_COLORMAP = "viridis"
"""matplotlib colormap of the reachable candidates' utility (dark: low, yellow: high)."""


def utility_colors(utility: np.ndarray, vmax: float) -> np.ndarray:
    """``(N, 3)`` uint8 colours of utilities ``(N,)`` on :data:`UTILITY_COLORMAP` over ``[0, vmax]``."""
    from matplotlib import colormaps

    u = np.clip(np.asarray(utility, float) / max(float(vmax), 1e-12), 0.0, 1.0)
    return np.rint(colormaps[UTILITY_COLORMAP](u)[..., :3] * 255.0).astype(np.uint8)


def utility_range(steps) -> float:
    """The largest utility of any scored reachable candidate of ``steps`` (1e-3 when none)."""
    best = 1e-3
    for s in steps:
        if s.score_name != "utility":
            continue
        ok = np.array([r == "REACHABLE" for r in s.candidate_reasons], bool)
        vals = s.candidate_scores[ok]
        vals = vals[np.isfinite(vals)]
        if len(vals):
            best = max(best, float(vals.max()))
    return best


def candidate_colors(step, vmax: float) -> np.ndarray:
    """``(N, 3)`` uint8 RGB of each candidate of ``step`` (a :class:`~.run_data.StepView`)."""
    reasons = step.candidate_reasons
    out = np.array([REASON_COLORS.get(r, UNKNOWN_REASON) for r in reasons], np.uint8).reshape(-1, 3)
    ok = np.array([r == "REACHABLE" for r in reasons], bool)
    out[ok] = REACHABLE_UNSCORED
    if step.score_name == "utility":
        scored = ok & np.isfinite(step.candidate_scores)
        if scored.any():
            out[scored] = utility_colors(step.candidate_scores[scored], vmax)
    return out

VIEW_COLOR = (90, 90, 90)
"""RGB of the views taken before the current one (frustums)."""
CURRENT_VIEW_COLOR = (230, 30, 30)
"""RGB of the current view's frustum."""
PATH_COLOR = (40, 160, 60)
"""RGB of the camera's path along the motions."""
