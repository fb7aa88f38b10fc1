"""``arm-nbv bench mission``: a whole 20-view UR5 ``car`` mission on the shipped model.

Figures (last line, JSON): ``plan_step_s`` — median over the planned views of sampling +
reach filter + scoring + motion planning (OMPL, simplification, Ruckig timing and the
pre-execution check); ``<stage>_s`` — the median of every stage; ``mission_s`` — wall time
of the whole mission with kinematic execution, set-up and the closing pictures included;
``reached_fraction`` — chosen views whose captured camera pose is within tolerance.
Targets: ``plan_step_s`` ≤ 1.5 s, ``mission_s`` ≤ 90 s, ``reached_fraction`` = 1.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from ._report import emit

TARGETS = {"plan_step_s": 1.5, "mission_s": 90.0, "reached_fraction": 1.0}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--robot", default="ur5", help="robot preset")
    parser.add_argument("--object", default="car", help="object preset")
    parser.add_argument("--planner", default="uncertainty", help="NBV planner preset")
    parser.add_argument("--budget", type=int, default=20, help="views in the mission")
    parser.add_argument("--candidates", type=int, default=None, help="candidates per step (default: the preset's, 50)")
    parser.add_argument("--seed", type=int, default=0, help="mission seed")
    parser.add_argument("--model", default=None, help="checkpoint (default: the shipped model)")
    parser.add_argument("--device", default="cpu", help="torch device")
    parser.add_argument("--out", default=None, help="keep the run directory here (default: a temporary one)")


def main(args: argparse.Namespace) -> int:
    from ..mission import STAGES, Mission, MissionConfig
    from ..planners import load_planner_config

    planner = load_planner_config(args.planner, budget=args.budget, candidates=args.candidates)
    cfg = MissionConfig(robot=args.robot, object=args.object, planner=planner, seed=args.seed, model=args.model)
    with tempfile.TemporaryDirectory(prefix="arm-nbv-bench-") as tmp:
        out = Path(args.out) if args.out else Path(tmp) / "run"
        t0 = time.perf_counter()
        with Mission(cfg, out, device=args.device) as mission:
            summary = mission.run()
        mission_s = time.perf_counter() - t0
    med, tot = summary.stage_medians(), summary.stage_totals()
    rows = [{"stage": st, "median_s": med[st], "total_s": tot[st]} for st in STAGES]
    rows.append({"stage": "plan_step", "median_s": med["plan_step"], "total_s": float("nan")})
    rows.append({"stage": "mission", "median_s": float("nan"), "total_s": mission_s})
    planned = [s for s in summary.steps if s["kind"] == "planned"]
    figures = {
        "plan_step_s": med["plan_step"],
        **{f"{st}_s": med[st] for st in STAGES},
        "mission_s": mission_s,
        "reached_fraction": summary.reached_fraction,
        "views": summary.views,
        "planned_views": len(planned),
        "candidates": planner.candidates,
        "mean_reachable": sum(s["n_reachable"] for s in summary.steps) / max(1, summary.views),
        "motion_fallbacks": sum(len(s["motion"]["attempts"]) - 1 for s in summary.steps),
        "plan_step_target_s": TARGETS["plan_step_s"],
        "mission_target_s": TARGETS["mission_s"],
        "meets_targets": bool(med["plan_step"] <= TARGETS["plan_step_s"] and mission_s <= TARGETS["mission_s"]
                              and summary.reached_fraction >= TARGETS["reached_fraction"]),
    }
    emit(rows, figures, title=f"mission: {args.robot} {args.object} {args.planner}, {summary.views} views, seed {args.seed} "
                              "(medians over planned views)")
    return 0
