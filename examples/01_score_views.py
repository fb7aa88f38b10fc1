"""Score candidate views with ``ReachableViewScorer``, as an arm stack of your own would.

The script takes a few images itself (a UR5 in PyBullet, at reachable views of the car),
then asks the scorer which of 50 candidate views within 60° of the last one the arm can
reach, and which of those the network is least sure about. The scorer needs only numpy
arrays: images, their camera poses, candidate poses and the arm's joint configuration.

    python examples/01_score_views.py [--candidates 50] [--out DIR]
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path

import numpy as np


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", default="ur5", help="robot preset")
    parser.add_argument("--object", default="car", help="object preset")
    parser.add_argument("--images", type=int, default=3, help="images taken before scoring")
    parser.add_argument("--candidates", type=int, default=50, help="candidate views to score")
    parser.add_argument("--resolution", type=int, default=60, help="uncertainty rendering size [px]")
    parser.add_argument("--seed", type=int, default=0, help="seed of the views")
    parser.add_argument("--model", default=None, help="checkpoint (default: the shipped model)")
    parser.add_argument("--out", default=None, help="write best_and_worst.png here")
    args = parser.parse_args(argv)

    from arm_nbv import ReachableViewScorer, reach, views
    from arm_nbv.mission import import_pybullet_quietly
    from arm_nbv.robot import Robot
    from arm_nbv.scene import load_scene

    import_pybullet_quietly()
    from arm_nbv.sim import World

    robot = Robot(args.robot)
    scene = load_scene(args.object)
    hemisphere = scene.hemisphere
    rng = np.random.default_rng(args.seed)

    # 1. A few images at reachable views (your arm stack: the images it has taken so far).
    verdicts = reach.filter(robot, views.sample_global(hemisphere, 10 * args.images, rng), robot.home,
                            scene.obstacles, rng=rng)
    taken = [v for v in verdicts if v.reachable][: args.images]
    with World(robot, scene) as world:
        captures = []
        for v in taken:
            world.set_configuration(v.q)
            captures.append(world.capture())
    images = np.stack([c.rgb for c in captures])  # (N, H, W, 3) float in [0, 1]
    camera_to_world = np.stack([c.camera_to_world for c in captures])  # (N, 4, 4), OpenCV axes
    q_now = captures[-1].q  # where the arm is now
    intrinsics = captures[-1].intrinsics

    # 2. Candidates within 60° of the current view, and their verdicts.
    candidates = views.sample_local(hemisphere, camera_to_world[-1], args.candidates, rng)
    scorer = ReachableViewScorer.for_scene(robot, scene, model=args.model,
                                           resolution=(args.resolution, args.resolution))
    result = scorer.score(images, camera_to_world, candidates, q_now, intrinsics, return_uncertainty=bool(args.out))

    reasons = Counter(v.reason.name for v in result.views)
    print(f"{len(candidates)} candidates: {result.n_reachable} reachable; {dict(reasons)}")
    print(f"reach filter {result.reach_s:.2f} s, scoring {result.score_s:.2f} s")
    print(f"{'rank':>4} {'candidate':>9} {'utility':>8}  camera position [m]")
    for v in result.views[: min(5, result.n_reachable)]:
        print(f"{v.rank:>4} {v.index:>9} {v.utility:>8.5f}  {np.round(v.camera_to_world[:3, 3], 3)}")
    if result.n_reachable:
        best = result.best
        print(f"next best view: candidate {best.index}, joints {np.round(best.q, 3)} rad")

    if args.out and result.n_reachable:
        import matplotlib

        matplotlib.use("Agg")
        from matplotlib.figure import Figure

        reachable = [v for v in result.views if v.reachable]
        fig = Figure(figsize=(3 * (len(images) + 2), 3))
        axes = fig.subplots(1, len(images) + 2)
        for ax, img in zip(axes, images):
            ax.imshow(img)
            ax.set_title("taken")
        for ax, v, name in ((axes[-2], reachable[0], "most"), (axes[-1], reachable[-1], "least")):
            ax.imshow(v.uncertainty, cmap="inferno", vmin=0, vmax=0.25)
            ax.set_title(f"{name} uncertain: {v.utility:.4f}")
        for ax in axes:
            ax.axis("off")
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        fig.savefig(out / "best_and_worst.png")
        print(f"wrote {out / 'best_and_worst.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
