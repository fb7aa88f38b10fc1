"""Inspect the car with a UR5 or a Panda: a full next-best-view mission through the library API.

The same as ``arm-nbv run --robot ur5 --object car``: two random reachable views, then
each next view is the reachable candidate the network is least sure about, reached along
an OMPL path timed by Ruckig and executed in PyBullet. The run directory holds the
images, poses, trajectories, ``steps.jsonl``, ``transforms.json``, ``summary.png`` and
``mission.gif``.

``--robot panda`` flies the same mission with a Franka Panda, with no code change: only
the robot preset differs (``robots/panda.yaml``: its model, camera mount, limits and
home); reachability, paths and timing follow from it. The Panda reaches other views than
the UR5 (shorter arm, seven joints): compare the reasons in the two ``steps.jsonl``.

    python examples/02_inspect_car.py [--robot ur5|panda] [--budget 20] [--candidates 50] [--out DIR]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", default="ur5", help="robot preset (robots/<name>.yaml): ur5, panda, ...")
    parser.add_argument("--budget", type=int, default=20, help="images in all")
    parser.add_argument("--candidates", type=int, default=50, help="reachable candidates per step")
    parser.add_argument("--seed", type=int, default=0, help="mission seed")
    parser.add_argument("--model", default=None, help="checkpoint (default: the shipped model)")
    parser.add_argument("--out", default=None, help="run directory (default: a new temporary one)")
    args = parser.parse_args(argv)

    from arm_nbv.mission import Mission, MissionConfig
    from arm_nbv.planners import load_planner_config

    planner = load_planner_config("uncertainty", budget=args.budget, candidates=args.candidates)
    config = MissionConfig(robot=args.robot, object="car", planner=planner, seed=args.seed, model=args.model)
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix=f"arm-nbv-{args.robot}-car-"))

    def report(step):
        u = "-" if step.utility != step.utility else f"{step.utility:.4f}"
        print(f"view {step.step:2d} ({step.kind:7s}): utility {u}, {step.n_reachable} reachable candidates, "
              f"planning {step.timings['plan_step_s']:.2f} s, reached: {step.reached}")

    with Mission(config, out) as mission:
        summary = mission.run(on_step=report)
    print(f"{summary.views} views in {summary.wall_s:.1f} s; {summary.reached_fraction:.0%} reached; "
          f"median planning step {summary.stage_medians()['plan_step']:.2f} s")
    print(f"results: {summary.run_dir} (summary.png, mission.gif, transforms.json)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
