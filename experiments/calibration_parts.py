"""Where a model's view ranking is lost: the calibration protocol split into image parts.

Runs the test sets of ``arm-nbv eval calibration`` (same draws for the same ``--seed``) and
splits every test view's pixels into three parts: the object (its mask), the walls of the
room (points, from the simulator's depth, at least ``--wall-distance`` from the object's
vertical axis along x or y) and the rest (table and floor). Per object it prints

- ``err_<part>`` / ``unc_<part>``: the part's share of the views' summed squared error and
  of their summed uncertainty;
- ``ratio_<part>``: the part's summed squared error over its summed uncertainty (1 where
  the uncertainty is the expected squared error; the parts' ratios should agree);
- ``srcc_<part>``: Spearman over the views between the part's uncertainty and its error
  (how well the part alone is ranked);
- ``if_<part>``: the SRCC the whole view would get had that part's uncertainty followed
  its error exactly (its contribution replaced by the error's, scaled to the same total):
  the gain on offer from that part;
- ``ause``: the model's AUSE on these views, and ``ause_blurred_error``: the AUSE an
  uncertainty would get that knew each pixel's error up to a Gaussian blur of ``--blur``
  px: how much of the AUSE target asks for pixel-exact placing of the errors;

then the means as one JSON line. The objects need masks and depth: render them with a
current ``arm-nbv data`` (``--objects 900-905`` and the calibration's ``--seed``).

Pooled over the objects, ``ratio_<part>_<lo>-<hi>`` is the same ratio over the views whose
nearest reference is ``lo``–``hi`` degrees away (the angle between the optical axes; bins
of ``--angle-bins``): where the uncertainty keeps up with how the error grows with the
references' distance, these stay level.

``--nearest K`` draws each set's references among the test view's K nearest views (by
viewing direction) as training mostly draws them, instead of anywhere as the protocol
does; ``--split train`` reads training objects. Together they tell a shift between the
training's references and the test sets' from a failure to generalise to new objects.

    python experiments/calibration_parts.py --data data/test_parts --objects 6 --resolution 32
    python experiments/calibration_parts.py --data data/nbv64 --split train --nearest 10
"""

from __future__ import annotations

import argparse
import sys

import cv2
import numpy as np

PARTS = ("object", "table", "walls")


def view_parts(views, t: int, resolution: int, wall_distance: float) -> dict[str, np.ndarray]:
    """Boolean ``(resolution, resolution)`` masks of the parts of test view ``t``."""
    from arm_nbv.camera import rays

    size = (resolution, resolution)
    obj = cv2.resize(views.mask[t].astype(np.float32), size, interpolation=cv2.INTER_AREA) > 0.5
    z = cv2.resize(views.depth[t], size, interpolation=cv2.INTER_NEAREST)
    T = views.camera_to_world[t]
    origins, dirs = rays(T, views.intrinsics.scaled(resolution, resolution))
    p_world = origins + dirs * (z / (dirs @ T[:3, 2]))[..., None]  # z-depth along the optical axis
    off_axis = np.abs(p_world[..., :2] - np.asarray(views.scene_center)[:2]).max(-1)
    walls = ~obj & (off_axis >= wall_distance)
    return {"object": obj, "table": ~obj & ~walls, "walls": walls}


def blurred_error_ause(error: np.ndarray, sigma: float) -> float:
    """AUSE of ``error (h, w)`` ranked by itself blurred by a Gaussian of ``sigma`` px."""
    from arm_nbv.evaluation.calibration import ause

    return ause(cv2.GaussianBlur(error.astype(np.float32), (0, 0), sigma), error)


def nearest_references(table: np.ndarray, camera_to_world: np.ndarray, center: np.ndarray, pool: int,
                       rng: np.random.Generator) -> np.ndarray:
    """``table`` with each set's references redrawn among its test view's ``pool`` nearest
    views by direction from ``center`` (the test view itself excluded), as training draws
    them (:func:`arm_nbv.nn.render.nearest_references`)."""
    from arm_nbv.nn.render import nearest_references as nearest

    refs = table.shape[1] - 1
    if pool < refs:
        raise ValueError(f"--nearest must be at least the {refs} references, got {pool}")
    order = nearest(camera_to_world, camera_to_world[table[:, -1]], center, pool + 1)
    out = table.copy()
    for row, near in zip(out, order):
        row[:-1] = rng.choice(near[near != row[-1]][:pool], refs, replace=False)
    return out


def nearest_angle(camera_to_world: np.ndarray, refs, test: int) -> float:
    """Degrees between the optical axis of view ``test`` and that of its nearest reference."""
    from arm_nbv.views import angular_distance

    return float(np.degrees(angular_distance(camera_to_world[list(refs)], camera_to_world[test])).min())


def binned_ratios(per_view: dict[str, np.ndarray], edges) -> dict[str, float]:
    """``ratio_<part>_<lo>-<hi>``: a part's summed error over its summed uncertainty over
    the views (``per_view``: ``angle``, ``err_<part>``, ``unc_<part>``) in each angle bin."""
    out = {}
    for lo, hi in zip(edges[:-1], edges[1:]):
        k = (per_view["angle"] >= lo) & (per_view["angle"] < hi)
        for part in PARTS:
            c = per_view[f"unc_{part}"][k].sum()
            out[f"ratio_{part}_{lo:g}-{hi:g}"] = float(per_view[f"err_{part}"][k].sum() / c) if c > 0 else float("nan")
        out[f"views_{lo:g}-{hi:g}"] = int(k.sum())
    return out


def object_parts(renderer, views, sets: int, resolution: int, rng: np.random.Generator,
                 wall_distance: float, seed: int = 0, blur: float = 1.5, nearest: int = 0,
                 per_view: dict[str, list] | None = None) -> dict[str, float]:
    """The figures of one object (see the module docstring); each view's angle to its
    nearest reference and parts' error and uncertainty are appended to ``per_view``."""
    from arm_nbv.evaluation.calibration import ause, downsized, draw_test_sets, render_test_sets, spearman

    table = draw_test_sets(len(views.rgb), sets, 3, rng)
    if nearest:
        table = nearest_references(table, views.camera_to_world, views.scene_center, nearest, rng)
    table, res = render_test_sets(renderer, views, sets, 3, resolution, seed=seed, table=table)
    err_part = {p: [] for p in PARTS}
    unc_part = {p: [] for p in PARTS}
    mse, unc, ause_model, ause_blur = [], [], [], []
    for s, t in enumerate(table[:, 3]):
        gt = downsized(views, int(t), resolution)
        err = ((res.rgb[s] - gt) ** 2).mean(-1)
        u = res.uncertainty[s]
        ause_model.append(ause(u, err))
        ause_blur.append(blurred_error_ause(err, blur))
        mse.append(err.mean())
        unc.append(u.mean())
        for part, m in view_parts(views, int(t), resolution, wall_distance).items():
            err_part[part].append((err * m).sum() / err.size)  # the part's term of the view's mean
            unc_part[part].append((u * m).sum() / u.size)
    mse, unc = np.asarray(mse), np.asarray(unc)
    if per_view is not None:
        per_view.setdefault("angle", []).extend(nearest_angle(views.camera_to_world, t[:3], int(t[3])) for t in table)
        for part in PARTS:
            per_view.setdefault(f"err_{part}", []).extend(err_part[part])
            per_view.setdefault(f"unc_{part}", []).extend(unc_part[part])
    row = {"object": views.name, "srcc": spearman(unc, mse), "ause": float(np.mean(ause_model)),
           "ause_blurred_error": float(np.mean(ause_blur))}
    for part in PARTS:
        e, c = np.asarray(err_part[part]), np.asarray(unc_part[part])
        row[f"err_{part}"] = float(e.sum() / mse.sum())
        row[f"unc_{part}"] = float(c.sum() / unc.sum())
        row[f"ratio_{part}"] = float(e.sum() / c.sum()) if c.sum() > 0 else float("nan")
        row[f"srcc_{part}"] = spearman(c, e)
        scale = c.sum() / e.sum() if e.sum() > 0 else 0.0
        row[f"if_{part}"] = spearman(unc - c + e * scale, mse)
    return row


def main(argv: list[str] | None = None) -> int:
    from arm_nbv.bench._report import table
    from arm_nbv.commands._common import emit
    from arm_nbv.data import list_objects, load_object
    from arm_nbv.nn import Renderer, load_model
    from arm_nbv.nn.runtime import set_threads
    from arm_nbv.scene import WallsConfig

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", required=True, help="folder made by `arm-nbv data` with test-split objects")
    ap.add_argument("--model", default=None, help="checkpoint (default: the shipped model)")
    ap.add_argument("--objects", type=int, default=6, help="number of held-out objects (default: 6)")
    ap.add_argument("--sets", type=int, default=100, help="test sets per object (default: 100)")
    ap.add_argument("--resolution", type=int, default=32, help="rendered size [px] (default: 32)")
    ap.add_argument("--wall-distance", type=float, default=WallsConfig().half_size - 0.1,
                    help="a point this far from the object's axis along x or y is wall [m] "
                         "(default: the room's half size less 0.1)")
    ap.add_argument("--blur", type=float, default=1.5,
                    help="σ [px] of the Gaussian blur of the error map for ause_blurred_error (default: 1.5)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the test sets (default: 0, as eval calibration)")
    ap.add_argument("--nearest", type=int, default=0,
                    help="draw the references among the test view's K nearest views (default: 0, anywhere)")
    ap.add_argument("--split", choices=("test", "train"), default="test",
                    help="which split's objects to read (default: test, the held-out ones)")
    ap.add_argument("--angle-bins", default="0,15,30,45,180",
                    help="edges [deg] of the bins of the angle to the nearest reference (default: 0,15,30,45,180)")
    ap.add_argument("--threads", type=int, default=1, help="torch CPU threads (default: 1)")
    args = ap.parse_args(argv)
    try:
        edges = [float(x) for x in args.angle_bins.split(",")]
    except ValueError:
        sys.exit(f"--angle-bins: '{args.angle_bins}' is not comma-separated numbers, e.g. 0,15,30,45,180")
    if len(edges) < 2 or any(b <= a for a, b in zip(edges, edges[1:])):
        sys.exit(f"--angle-bins: need at least two increasing edges, got {args.angle_bins}")

    set_threads(args.threads)
    folders = list_objects(args.data, args.split)[: args.objects]
    if not folders:
        sys.exit(f"{args.data}: no {args.split}-split objects; render some with "
                 f"`arm-nbv data --out {args.data} --objects "
                 f"{'900-905 --views 50 --size 200 --seed 1' if args.split == 'test' else '0-5 --views 50 --size 64 --seed 0'}`")
    renderer = Renderer(load_model(args.model))
    rows, per_view = [], {}
    for k, folder in enumerate(folders):
        views = load_object(folder, depth=True, mask=True)
        if views.mask is None or views.depth is None:
            sys.exit(f"{folder}: no masks or depth on disk; render it again with the current `arm-nbv data`")
        rows.append(object_parts(renderer, views, args.sets, args.resolution, np.random.default_rng([args.seed, k]),
                                 args.wall_distance, seed=args.seed, blur=args.blur, nearest=args.nearest,
                                 per_view=per_view))
    means = {key: float(np.nanmean([r[key] for r in rows])) for key in rows[0] if key != "object"}
    binned = binned_ratios({k: np.asarray(v) for k, v in per_view.items()}, edges)
    bins = [f"{lo:g}-{hi:g}" for lo, hi in zip(edges[:-1], edges[1:])]
    print(table([{"angle to nearest reference [deg]": b, "views": binned[f"views_{b}"],
                  **{f"ratio_{p}": binned[f"ratio_{p}_{b}"] for p in PARTS}} for b in bins],
                "error over uncertainty by the angle to the nearest reference, pooled over the objects"))
    emit(rows + [{"object": "mean", **means}], {**means, **binned, "objects": len(rows)},
         title=f"calibration by image part: {len(rows)} {args.split}-split objects × {args.sets} sets, "
               f"{args.resolution}×{args.resolution} px")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
