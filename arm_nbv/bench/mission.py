"""``arm-nbv bench mission``: a whole 20-view UR5 ``car`` mission on the shipped model.

Figures (last line, JSON): ``plan_step_s`` — median over the planned views of sampling +
reach filter + scoring + motion planning (OMPL, simplification, Ruckig timing and the
pre-execution check); ``<stage>_s`` — the median of every stage; ``mission_s`` — wall time
of the whole mission with kinematic execution, set-up and the closing pictures included;
``mission_cpu_s`` — the same span in processor time of this process (all its threads), the
figure to compare on a shared machine; ``reached_fraction`` — chosen views whose captured camera pose is within tolerance.
Targets: ``plan_step_s`` ≤ 1.5 s, ``mission_s`` ≤ 90 s, ``reached_fraction`` = 1.
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..recorder import read_image
from ._report import Report

TARGETS = {"plan_step_s": 1.5, "mission_s": 90.0, "reached_fraction": 1.0}


@dataclass(frozen=True)
class Settings:
    """What ``arm-nbv bench mission`` runs (one flag per field)."""

    robot: str = "ur5"
    """Robot preset."""
    object: str = "car"
    """Object preset."""
    planner: str = "uncertainty"
    """NBV planner preset."""
    budget: int = 20
    """Views in the mission."""
    candidates: int | None = None
    """Candidates per step; none: the preset's (50)."""
    seed: int = 0
    """Mission seed."""
    model: str | None = None
    """Checkpoint; none: the shipped model."""
    device: str = "cpu"
    """Torch device."""
    threads: int | None = None
    """Torch CPU threads; none: torch's, one per core."""
    out: str | None = None
    """Keep the run directory here; none: a temporary one."""
    fidelity: int = 0
    """Also re-score this many planned steps with every pixel of the planner's resolution and
    report how often the fast ranking picks the same view (slow: ~25x a scoring step each)."""


def run(args: Settings) -> Report:
    """Run the mission and time its stages (see the module docstring)."""
    import torch

    # Only when it runs, so that `bench mission --help` stays light: pybullet (mission),
    # torch (nn) and scipy (planners, scorer).
    from ..mission import STAGES, Mission, MissionConfig
    from ..nn.runtime import set_threads
    from ..planners import load_planner_config

    set_threads(args.threads)

    planner = load_planner_config(args.planner, budget=args.budget, candidates=args.candidates)
    cfg = MissionConfig(robot=args.robot, object=args.object, planner=planner, seed=args.seed, model=args.model)
    with tempfile.TemporaryDirectory(prefix="arm-nbv-bench-") as tmp:
        out = Path(args.out) if args.out else Path(tmp) / "run"
        t0, c0 = time.perf_counter(), time.process_time()
        with Mission(cfg, out, device=args.device) as mission:
            summary = mission.run()
        mission_s, mission_cpu_s = time.perf_counter() - t0, time.process_time() - c0
        fidelity = _fidelity(mission, summary.steps, args.fidelity) if args.fidelity > 0 else {}
    med, tot = summary.stage_medians(), summary.stage_totals()
    rows = [{"stage": st, "median_s": med[st], "total_s": tot[st]} for st in STAGES]
    rows.append({"stage": "plan_step", "median_s": med["plan_step"], "total_s": float("nan")})
    rows.append({"stage": "mission", "median_s": float("nan"), "total_s": mission_s})
    planned = [s for s in summary.steps if s.kind == "planned"]
    figures = {
        "plan_step_s": med["plan_step"],
        **{f"{st}_s": med[st] for st in STAGES},
        "mission_s": mission_s,
        "mission_cpu_s": mission_cpu_s,
        "reached_fraction": summary.reached_fraction,
        "views": summary.views,
        "planned_views": len(planned),
        "candidates": planner.candidates,
        "rays_per_view": planner.rays_per_view,
        "torch_threads": torch.get_num_threads(),
        "mean_reachable": sum(s.n_reachable for s in summary.steps) / max(1, summary.views),
        "motion_fallbacks": sum(len(s.motion.attempts) - 1 for s in summary.steps),
        "plan_step_target_s": TARGETS["plan_step_s"],
        "mission_target_s": TARGETS["mission_s"],
        "meets_targets": bool(med["plan_step"] <= TARGETS["plan_step_s"] and mission_s <= TARGETS["mission_s"]
                              and summary.reached_fraction >= TARGETS["reached_fraction"]),
    }
    figures.update(fidelity)
    return Report([(f"mission: {args.robot} {args.object} {args.planner}, {summary.views} views, seed {args.seed} "
                    "(medians over planned views)", rows)], figures)


def _fidelity(mission, steps: list, k: int) -> dict:
    """Rank agreement of the planner's fast utilities with full-resolution ones on ``k``
    planned steps: the same inputs (the images before the step, read back from the run
    directory, and its reachable candidates), every pixel of ``resolution`` rendered."""
    from scipy.stats import spearmanr  # only with --fidelity, as the scorer below

    from ..scorer import rank_by_utility

    cfg = mission.planner_config
    planned = [i for i, s in enumerate(steps) if s.kind == "planned" and s.score_name == "utility"]
    if not planned or mission.renderer is None:
        return {}
    picks = [planned[int(j)] for j in np.linspace(0, len(planned) - 1, min(k, len(planned)))]
    same, rhos = 0, []
    for i in picks:
        s = steps[i]
        cands = [c for c in s.candidates if c.reachable and c.score is not None]
        poses = np.array([c.camera_to_world for c in cands])
        fast = np.array([c.score for c in cands])
        images = np.stack([read_image(mission.run_dir / steps[j].image) for j in range(i)])
        refs = np.array([steps[j].camera_to_world for j in range(i)])
        h = mission.hemisphere
        full = rank_by_utility(mission.renderer, images, refs, mission.intrinsics, poses,
                               scene_center=np.asarray(h.center), scene_radius=h.radius,
                               max_references=cfg.max_references, resolution=cfg.resolution, rays_per_view=None,
                               steps=cfg.steps)
        first = s.ranking[0]  # the planner's winner (candidate index)
        same += int(cands[int(np.argmax(full.scores))].index == first)
        rhos.append(float(spearmanr(full.scores, fast)[0]))
    return {"fidelity_steps": len(picks), "fidelity_same_choice": same / len(picks),
            "fidelity_spearman_median": float(np.median(rhos))}
