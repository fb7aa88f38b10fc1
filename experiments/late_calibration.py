"""View-level calibration of the network along a mission: does its utility still tell the
hard test views from the easy ones once many views are taken?

For each object: a mission of ``--planner`` (budget 20), then ``--test-views`` reachable
test views; at each number of collected views n, every test view is rendered from its 5
nearest collected images. Per (object, n) it reports the Spearman rank correlation over
the test views between the actual error (MSE over the pixels the arm leaves free) and
  - the network's predicted utility (mean uncertainty over the same pixels),
  - the angle from the test view to its nearest collected view (geometry alone),
  - the utility with the angle partialled out (the rank residual of utility on angle
    against that of MSE on angle), which is what the network knows beyond distance.
"""
import argparse
import json
import shutil
import numpy as np
import torch
from scipy import stats

from arm_nbv.evaluation.planner_comparison import capture_test_views
from arm_nbv.mission import Mission, MissionConfig
from arm_nbv.nn import Renderer, load_model
from arm_nbv.nn.render import nearest_references
from arm_nbv.planners import load_planner_config
from arm_nbv.robot import Robot
from arm_nbv.scene import load_camera_config, load_scene
from arm_nbv.views import view_direction, angular_distance


def partial_rank(a, b, z):
    ra, rb, rz = (stats.rankdata(x) for x in (a, b, z))
    res = []
    for r in (ra, rb):
        coef = np.polyfit(rz, r, 1)
        res.append(r - np.polyval(coef, rz))
    return float(stats.pearsonr(res[0], res[1])[0])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--objects", nargs="+", required=True)
    ap.add_argument("--planner", default="max-view-distance")
    ap.add_argument("--test-views", type=int, default=40)
    ap.add_argument("--points", type=int, nargs="+", default=[2, 4, 8, 12, 16, 20])
    ap.add_argument("--out", required=True)
    ap.add_argument("--runs", default="runs/late_calibration", help="where the missions' run directories go")
    a = ap.parse_args()
    torch.set_num_threads(1)
    robot = Robot("ur5")
    camera = load_camera_config()
    renderer = Renderer(load_model(None), device="cpu")
    rows = []
    for obj in a.objects:
        scene = load_scene(obj)
        hemi = scene.hemisphere
        test = capture_test_views(robot, scene, camera, 0, a.test_views, (24, 24))
        planner = load_planner_config(a.planner, budget=max(a.points), save_uncertainty=False)
        cfg = MissionConfig(robot="ur5", object=obj, planner=planner, seed=0, model=None,
                            third_person=False, gif=False, summary=False)
        rd = f"{a.runs}/{obj.replace(':', '-')}_{a.planner}"
        shutil.rmtree(rd, ignore_errors=True)
        with Mission(cfg, rd) as m:
            m.run()
            images, poses, K = m.collection.image_array, m.collection.pose_array, m.intrinsics
        enc = renderer.encode(images, poses, K, scene_center=hemi.center, scene_radius=hemi.radius)
        center = np.asarray(hemi.center, float)
        tdir = view_direction(test.camera_to_world, hemi)
        keep = ~test.arm_mask  # (T, h, w)
        for n in a.points:
            idx = nearest_references(poses[:n], test.camera_to_world, center, 5)
            with torch.inference_mode():
                res = renderer.render(enc, test.camera_to_world, (24, 24), reference_indices=[list(r) for r in idx], seed=0)
            err = ((res.rgb - test.rgb) ** 2).mean(-1)
            mse = np.array([e[k].mean() for e, k in zip(err, keep)])
            u = np.array([x[k].mean() for x, k in zip(res.uncertainty, keep)])
            cdir = view_direction(poses[:n], hemi)
            ang = np.asarray(angular_distance(tdir[:, None, :], cdir[None, :, :])).reshape(len(tdir), n).min(1)
            row = {"object": obj, "n": n,
                   "srcc_utility": float(stats.spearmanr(u, mse)[0]),
                   "srcc_angle": float(stats.spearmanr(ang, mse)[0]),
                   "partial_utility_given_angle": partial_rank(u, mse, ang),
                   "utility_spread": float(np.percentile(u, 90) / max(np.percentile(u, 10), 1e-9)),
                   "mse_spread": float(np.percentile(mse, 90) / max(np.percentile(mse, 10), 1e-9)),
                   "psnr": float(np.mean(-10 * np.log10(np.maximum(mse, 1e-10))))}
            rows.append(row)
            print(json.dumps(row), flush=True)
    with open(a.out, "w") as f:
        json.dump(rows, f)
    print("per number of views n, the mean over objects ± its standard error:")
    for n in a.points:
        r = [x for x in rows if x["n"] == n]
        def ms(k):
            v = np.array([x[k] for x in r]); return f"{v.mean():+.2f} ± {v.std(ddof=1)/np.sqrt(len(v)) if len(v)>1 else 0:.2f}"
        print(f"n={n:2d}: SRCC(utility, error) {ms('srcc_utility')}  SRCC(angle, error) {ms('srcc_angle')}  "
              f"partial(utility | angle) {ms('partial_utility_given_angle')}  utility p90/p10 {ms('utility_spread')}  "
              f"error p90/p10 {ms('mse_spread')}")


if __name__ == "__main__":
    main()
