"""Compare the three NBV planners on one object: PSNR of rendered test views against the
number of views taken (the paper's Fig. 5 protocol, on a small scale).

Every planner flies the same mission (same robot, object and seed, hence the same two
initial views); after every two images, fixed reachable test views are rendered by the
network from the (at most 5) nearest images collected so far and compared with what the
simulator's camera sees there. Writes ``psnr_vs_views.png`` and prints the table.
``arm-nbv eval planners`` is the full experiment (many objects and seeds, SSIM, CSV).

    python examples/03_compare_planners.py [--object car] [--budget 20] [--out DIR]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

PLANNERS = ("uncertainty", "max-view-distance", "random")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", default="ur5", help="robot preset")
    parser.add_argument("--object", default="car", help="object preset")
    parser.add_argument("--budget", type=int, default=20, help="images per mission")
    parser.add_argument("--candidates", type=int, default=50, help="reachable candidates per step")
    parser.add_argument("--test-views", type=int, default=30, help="fixed reachable test views")
    parser.add_argument("--resolution", type=int, default=32, help="test rendering size [px]")
    parser.add_argument("--seed", type=int, default=0, help="seed of the missions and the test views")
    parser.add_argument("--model", default=None, help="checkpoint (default: the shipped model)")
    parser.add_argument("--out", default=None, help="output folder (default: a new temporary one)")
    args = parser.parse_args(argv)

    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    from arm_nbv.evaluation.planner_comparison import capture_test_views, evaluate_collection, evaluation_points
    from arm_nbv.mission import Mission, MissionConfig, import_pybullet_quietly
    from arm_nbv.nn import Renderer, load_model
    from arm_nbv.planners import load_planner_config
    from arm_nbv.robot import Robot
    from arm_nbv.scene import load_camera_config, load_scene

    import_pybullet_quietly()
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="arm-nbv-compare-"))
    out.mkdir(parents=True, exist_ok=True)
    robot, scene = Robot(args.robot), load_scene(args.object)
    test = capture_test_views(robot, scene, load_camera_config(), args.seed, args.test_views,
                              (args.resolution, args.resolution))
    renderer = Renderer(load_model(args.model))
    points = evaluation_points(args.budget, 2)
    curves = {}
    for name in PLANNERS:
        planner = load_planner_config(name, budget=args.budget, candidates=args.candidates, save_uncertainty=False)
        config = MissionConfig(robot=args.robot, object=args.object, planner=planner, seed=args.seed,
                               model=args.model, third_person=False, gif=False)
        with Mission(config, out / name) as mission:
            mission.run()
            images, poses = mission.collection.image_array, mission.collection.pose_array
            metrics = evaluate_collection(renderer, images, poses, mission.intrinsics, scene.hemisphere, test, points,
                                          max_references=5, seed=args.seed)
        curves[name] = np.array([np.mean(p) for p in metrics["psnr"]])
        print(f"{name:>18}: " + "  ".join(f"{n}:{v:5.2f}" for n, v in zip(points, curves[name])))

    fig = Figure(figsize=(6, 4))
    ax = fig.subplots()
    for name, psnr in curves.items():
        ax.plot(points, psnr, marker="o", label=name)
    ax.set_xlabel("views taken")
    ax.set_ylabel(f"PSNR of {len(test.camera_to_world)} test views [dB]")
    ax.set_title(f"{args.robot} / {args.object}, seed {args.seed}")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "psnr_vs_views.png")
    print(f"PSNR after {args.budget} views: " + ", ".join(f"{k} {v[-1]:.2f} dB" for k, v in curves.items()))
    print(f"wrote {out / 'psnr_vs_views.png'} and the three run directories in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
