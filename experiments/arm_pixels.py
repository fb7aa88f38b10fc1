"""What the arm's pixels do to a mission's evaluation: metrics and calibration with and without them.

Reads a finished run directory (``arm-nbv run``), captures ``--test-views`` reachable test
views of its robot and object as ``arm-nbv eval planners`` does (same draws for the same
``--seed``; the arm in the image where the wrist camera sees it), renders each from the
run's ≤ 5 nearest images with the run's model, and prints

- ``views_with_arm``: test views with an arm pixel at ``--resolution``; ``arm_share``:
  the mean share of their pixels the arm covers;
- ``psnr_all`` / ``psnr_masked`` and ``ssim_all`` / ``ssim_masked``: the means over the
  test views, every pixel counted, and the arm's pixels left out (as ``eval planners``
  now does);
- ``srcc_all`` / ``srcc_masked``: Spearman over the test views between a view's mean
  predicted uncertainty and its mean squared error, over every pixel and over the pixels
  off the arm (the calibration protocol's view ranking, on a mission's references).

With ``--arm-free-references`` the run's images are first cleaned of the arm: each of
their arm pixels (``masks/``) is replaced by the simulator's render of the scene alone
from the same pose, so the figures tell what references without the arm would give.

The last line is JSON.

    python experiments/arm_pixels.py --run runs/ur5_car --test-views 50 --resolution 32
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", required=True, help="a finished run directory of arm-nbv run")
    ap.add_argument("--test-views", type=int, default=50)
    ap.add_argument("--resolution", type=int, default=32)
    ap.add_argument("--seed", type=int, default=0, help="seed of the test views (eval planners: the mission's)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--arm-free-references", action="store_true",
                    help="replace the references' arm pixels by the scene rendered without the arm")
    args = ap.parse_args(argv)

    import dataclasses

    from arm_nbv.evaluation.calibration import spearman
    from arm_nbv.evaluation.metrics import psnr_ssim_batch
    from arm_nbv.evaluation.planner_comparison import capture_test_views
    from arm_nbv.mission import Mission
    from arm_nbv.nn import Renderer, load_model
    from arm_nbv.nn.render import nearest_references
    from arm_nbv.nn.runtime import set_threads
    from arm_nbv.recorder import RunRecorder, read_image
    from arm_nbv.robot import Robot
    from arm_nbv.scene import load_camera_config, load_scene

    set_threads(args.threads)
    cfg = Mission.config_of_run(args.run)
    rec = RunRecorder(args.run)
    steps = rec.read_steps()
    robot = Robot(cfg.robot)
    scene = load_scene(cfg.object, up=cfg.object_up, size=cfg.object_size)
    camera = load_camera_config()
    if cfg.noise_std is not None:
        camera = dataclasses.replace(camera, noise_std=float(cfg.noise_std))
    r = args.resolution
    test = capture_test_views(robot, scene, camera, args.seed, args.test_views, (r, r))
    images = np.stack([read_image(rec.root / s.image) for s in steps])
    poses = np.stack([np.asarray(s.camera_to_world, float) for s in steps])
    cleaned = 0
    if args.arm_free_references:
        from arm_nbv.recorder import MASK_ARM, read_mask
        from arm_nbv.sim import World
        from arm_nbv.sim.render import render_view

        with World(robot, scene, camera=camera, noise_std=0.0) as world:
            for i, s in enumerate(steps):
                arm = read_mask(rec.root / s.mask) == MASK_ARM
                if arm.any():
                    alone, _, _ = render_view(world._view_client, poses[i], camera.intrinsics, camera.near, camera.far,
                                              world.lighting)
                    images[i][arm] = alone[arm]
                    cleaned += 1
    renderer = Renderer(load_model(cfg.model))
    h = scene.hemisphere
    encoded = renderer.encode(images, poses, camera.intrinsics, scene_center=h.center, scene_radius=h.radius)
    idx = nearest_references(poses, test.camera_to_world, np.asarray(h.center, float), 5)
    res = renderer.render(encoded, test.camera_to_world, (r, r), reference_indices=[list(i) for i in idx])
    keep = ~test.arm_mask
    p_all, s_all = psnr_ssim_batch(res.rgb, test.rgb)
    p_m, s_m = psnr_ssim_batch(res.rgb, test.rgb, keep)
    err = ((res.rgb - test.rgb) ** 2).mean(-1)  # (T, r, r)
    unc = res.uncertainty
    some = keep.any((1, 2))
    u_m = np.array([u[k].mean() for u, k in zip(unc[some], keep[some])])
    e_m = np.array([e[k].mean() for e, k in zip(err[some], keep[some])])
    with_arm = test.arm_mask.any((1, 2))
    out = {
        "run": str(args.run), "views": len(steps), "references_cleaned": cleaned, "test_views": len(test.rgb),
        "resolution": r,
        "views_with_arm": int(with_arm.sum()),
        "arm_share": float(test.arm_mask[with_arm].mean()) if with_arm.any() else 0.0,
        "psnr_all": float(np.mean(p_all[np.isfinite(p_all)])), "psnr_masked": float(np.nanmean(p_m[np.isfinite(p_m)])),
        "ssim_all": float(np.mean(s_all)), "ssim_masked": float(np.nanmean(s_m)),
        "srcc_all": float(spearman(unc.reshape(len(unc), -1).mean(1), err.reshape(len(err), -1).mean(1))),
        "srcc_masked": float(spearman(u_m, e_m)),
    }
    for k, v in out.items():
        print(f"{k:>16}: {v:.4f}" if isinstance(v, float) else f"{k:>16}: {v}")
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
