"""``arm-nbv bench render``: scoring 50 candidate views with 5 references.

A planning step of the mission: the collected images are encoded once, then every
candidate's utility (mean predicted uncertainty) is computed from its ``references``
nearest references. Measured on a scene rendered here with the PyBullet world (a held-out
``random:9NN`` object on the table): ``score_s`` is the median wall time of encode +
utility with the fast settings (a stratified subset of rays per candidate), and
``full_res_score_s`` the same at 60×60 px, every pixel, float32, all marcher steps.
``ranking_spearman`` is Spearman's correlation between the fast and the full-resolution
utilities over the candidates: the fast path must rank views as the full one does.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--model", default=None, help="checkpoint (default: the shipped model)")
    parser.add_argument("--object", default="random:950", help="scene to render (default: random:950, held out)")
    parser.add_argument("--candidates", type=int, default=50, help="candidate views (default: 50)")
    parser.add_argument("--references", type=int, default=5, help="references per candidate (default: 5)")
    parser.add_argument("--collected", type=int, default=8, help="images collected so far (default: 8)")
    parser.add_argument("--rays", type=int, default=144, help="rays per candidate, fast path (default: 144)")
    parser.add_argument("--steps", type=int, default=None, help="marcher steps, fast path (default: the model's)")
    parser.add_argument("--repeats", type=int, default=5, help="timed repeats of the fast path (default: 5)")
    parser.add_argument("--threads", type=int, default=2, help="torch CPU threads (default: 2, the CPU's cores)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the views (default: 0)")
    parser.add_argument("--vs", choices=("volume",), default=None,
                        help="also time the volume-rendering variant (64 coarse + 32 fine samples, same encoder "
                             "and inputs) in the same run: speedup_vs_volume")


def main(args: argparse.Namespace) -> int:
    import pybullet as p
    from scipy.stats import spearmanr

    from ..nn import Renderer, load_model
    from ..nn.runtime import set_threads
    from ..scene import load_camera_config, load_scene
    from ..sim.objects import load_into
    from ..sim.render import render_view
    from ..views import sample_global, sample_local
    from ._report import emit

    set_threads(args.threads)
    rng = np.random.default_rng(args.seed)
    scene = load_scene(args.object)
    camera = load_camera_config()
    intr = camera.intrinsics
    hemi = scene.hemisphere
    collected = sample_global(hemi, args.collected, rng)
    candidates = sample_local(hemi, collected[-1], args.candidates, rng, max_angle_deg=60.0)
    cid = p.connect(p.DIRECT)
    try:
        load_into(cid, scene)
        images = np.stack([render_view(cid, T, intr, camera.near, camera.far)[0] for T in collected])
    finally:
        p.disconnect(cid)
    renderer = Renderer(load_model(args.model))
    center, radius = hemi.center_array, hemi.radius

    def score(rays, steps, resolution=(60, 60)):
        enc = renderer.encode(images, collected, intr, center, radius)
        return renderer.utility(enc, candidates, max_references=args.references, rays_per_view=rays,
                                resolution=resolution, steps=steps)

    score(args.rays, args.steps)  # warm-up
    times, fast = [], None
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        fast = score(args.rays, args.steps)
        times.append(time.perf_counter() - t0)
    t0 = time.perf_counter()
    full = score(None, None)
    full_s = time.perf_counter() - t0
    rho = float(spearmanr(fast, full).statistic)
    score_s = statistics.median(times)
    steps = args.steps or renderer.config.steps
    rows = [
        {"path": "fast", "rays_per_view": args.rays, "steps": steps, "seconds": score_s,
         "best_view": int(np.argmax(fast))},
        {"path": "full 60x60", "rays_per_view": 3600, "steps": renderer.config.steps, "seconds": full_s,
         "best_view": int(np.argmax(full))},
    ]
    figures = {"score_s": score_s, "full_res_score_s": full_s, "ranking_spearman": rho,
               "speedup": full_s / score_s, "same_best_view": bool(np.argmax(fast) == np.argmax(full)),
               "candidates": args.candidates, "references": args.references, "threads": args.threads}
    if args.vs == "volume":
        from ..nn.volume import compare_with_volume

        vs = compare_with_volume(renderer.model, images, collected, intr, candidates, center, radius,
                                 repeats=args.repeats, max_references=args.references, rays_per_view=args.rays,
                                 steps=args.steps)
        rows.append({"path": "LSTM (vs volume)", "rays_per_view": args.rays, "steps": vs["lstm_steps"],
                     "seconds": vs["lstm_s"], "best_view": "-"})
        rows.append({"path": "volume 64+32", "rays_per_view": args.rays,
                     "steps": vs["volume_coarse_samples"] + vs["volume_fine_samples"], "seconds": vs["volume_s"],
                     "best_view": "-"})
        figures.update({"volume_score_s": vs["volume_s"], "lstm_vs_volume_score_s": vs["lstm_s"],
                        "speedup_vs_volume": vs["speedup_vs_volume"]})
    emit(rows, figures, title=f"scoring {args.candidates} candidates with {args.references} references "
                              f"({args.collected} images collected, {args.threads} threads)")
    return 0
