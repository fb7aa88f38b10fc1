"""Where does a view lower the PSNR of the test views it becomes a reference of?

Reads a comparison's result files (``arm-nbv eval planners --out OUT``) and, for every
mission of ``--planner``, compares each test view's PSNR at two numbers of views
(``--views 16 20``). A test view is rendered from its nearest collected images (the
comparison's ``max_references``, 5), so its PSNR can change only where that set changes;
the script redraws the test views' poses (the comparison's own seed stream, no image is
captured) to tell which sets changed and which views entered them. It prints how the changed test views moved, and the new views
whose entry cost the most summed over the test views they entered.

    python experiments/reference_harm.py outputs/standard --planner max-view-distance
"""
from __future__ import annotations

import argparse
import glob
import json
from collections import defaultdict

import numpy as np

from arm_nbv.evaluation.planner_comparison import draw_test_views
from arm_nbv.nn.render import nearest_references
from arm_nbv.robot import Robot
from arm_nbv.scene import load_scene
from arm_nbv.views import view_direction


def changes(result_file: str, views: tuple[int, int]) -> list[dict]:
    """One row per test view of the mission in ``result_file``: its PSNR change from
    ``views[0]`` to ``views[1]`` collected images, whether its reference set (the
    comparison's ``max_references`` nearest images) changed, the
    views that entered it and their elevation above the ones they displaced [deg] (NaN where
    none was displaced)."""
    record = json.load(open(result_file))
    spec, res = record["spec"], record["result"]
    scene = load_scene(spec["object"])
    h = scene.hemisphere
    max_references = int(spec["settings"]["max_references"])
    chosen, _ = draw_test_views(Robot(spec["robot"]), scene, int(spec["seed"]), int(res["test_views"]))
    test = np.stack([np.asarray(v.camera_to_world, float) for v in chosen])
    taken = np.asarray(res["collected_camera_to_world"], float)
    a, b = (res["n_views"].index(v) for v in views)
    before, after = np.array(res["psnr"][a], float), np.array(res["psnr"][b], float)
    center = np.asarray(h.center, float)
    ref_a = nearest_references(taken[: views[0]], test, center, max_references)
    ref_b = nearest_references(taken[: views[1]], test, center, max_references)
    height = np.degrees(np.arcsin(view_direction(taken, h)[:, 2]))
    rows = []
    for j in range(len(test)):
        new, gone = sorted(set(ref_b[j]) - set(ref_a[j])), sorted(set(ref_a[j]) - set(ref_b[j]))
        rows.append({"object": spec["object"], "delta": after[j] - before[j], "changed": bool(new),
                     "entered": tuple(int(k) for k in new),
                     "higher_deg": float(np.mean(height[new]) - np.mean(height[gone])) if new and gone else float("nan")})
    return rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", help="the comparison's output folder (holds results/)")
    ap.add_argument("--planner", default="max-view-distance")
    ap.add_argument("--views", type=int, nargs=2, default=[16, 20])
    ap.add_argument("--worst", type=int, default=8, help="entering views listed")
    args = ap.parse_args()
    rows = [r for f in sorted(glob.glob(f"{args.out}/results/*__{args.planner}__*.json"))
            for r in changes(f, tuple(args.views)) if np.isfinite(r["delta"])]
    delta = np.array([r["delta"] for r in rows])
    changed = np.array([r["changed"] for r in rows])
    higher = np.array([r["higher_deg"] for r in rows])
    print(f"{args.planner}: {len(rows)} test views, from {args.views[0]} to {args.views[1]} views")
    print(f"  reference set unchanged: {(~changed).sum()}, PSNR change at most {np.abs(delta[~changed]).max():.4f} dB")
    d = delta[changed]
    print(f"  changed: {changed.sum()}, mean {d.mean():+.3f} dB, lower in {np.mean(d < 0):.0%}; percentiles 1/5/50/95/99: "
          + " / ".join(f"{v:+.2f}" for v in np.percentile(d, [1, 5, 50, 95, 99])))
    for lo, hi, what in ((10, 90, "the entering views >= 10 deg higher than those they displace"),
                         (-10, 10, "within 10 deg"), (-90, -10, ">= 10 deg lower")):
        m = (higher[changed] >= lo) & (higher[changed] < hi) if lo != -10 else np.abs(higher[changed]) < 10
        print(f"    {what}: {m.sum()}, mean {d[m].mean():+.3f} dB")
    cost = defaultdict(list)
    for r in rows:
        if r["changed"]:
            cost[(r["object"], r["entered"])].append(r["delta"])
    print("  costliest entries (object, views entering, test views, summed and worst change [dB]):")
    worst = sorted(cost.items(), key=lambda kv: sum(kv[1]))[: args.worst]
    for (obj, entered), v in worst:
        print(f"    {obj} {list(entered)}: {len(v)}, {sum(v):+.2f}, {min(v):+.2f}")
    print(json.dumps({"planner": args.planner, "views": args.views, "test_views": len(rows),
                      "unchanged": int((~changed).sum()), "changed": int(changed.sum()),
                      "changed_mean_db": round(float(d.mean()), 4), "changed_lower_share": round(float(np.mean(d < 0)), 4),
                      "costliest": [{"object": o, "entered": list(e), "test_views": len(v), "sum_db": round(sum(v), 3)}
                                    for (o, e), v in worst]}))


if __name__ == "__main__":
    main()
