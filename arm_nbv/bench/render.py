"""``arm-nbv bench render``: scoring 50 candidate views with 5 references.

A planning step of the mission on a scene rendered here with the PyBullet world (a
held-out ``random:9NN`` object on the table): the collected images are encoded, then the
candidates are ranked as the ``uncertainty`` planner preset does (a ``prescreen_rays``
pass over every candidate, ``rays_per_view`` for the ``refine_top`` best). ``score_s`` is
the median wall time of that step (encoding included), ``full_ranking_s`` the time of the
full ranking (60×60 px, every pixel, all marcher steps, same encoding) and
``ranking_spearman`` Spearman's correlation between the step's ranking and the full one:
the fast step must rank views as the full one does.

``--backends`` times every installed backend (:mod:`arm_nbv.nn.backends`) side by side in
this one run, the step repeats interleaved: a row per backend with the step, the full
ranking, rays per second, the speed-ups over ``eager`` and the largest per-pixel
difference from ``eager`` in colour and uncertainty over the full ranking. ``cpu`` columns
are the process CPU time of the same runs: on a shared machine they move less than the
wall time. The last JSON line holds the figures of the default backend (``auto``), and the
floor: ``flops_per_ray`` from the model's layers (:func:`flops_per_ray`), this CPU's
measured matrix-product rate (:func:`matmul_rate`, float32 and bfloat16) and the time the
full ranking's FLOPs take at the float32 rate (``full_ranking_floor_s``); the table's
``full_cpu_vs_floor`` is each backend's CPU time over it.
"""

from __future__ import annotations

import statistics
import time
from dataclasses import dataclass
from typing import Literal

import numpy as np

from ..views import sample_global, sample_local
from ._report import Report


@dataclass(frozen=True)
class Settings:
    """What ``arm-nbv bench render`` measures (one flag per field)."""

    model: str | None = None
    """Checkpoint; none: the shipped model."""
    object: str = "random:950"
    """Scene to render (random:950 is held out)."""
    candidates: int = 50
    """Candidate views."""
    references: int = 5
    """References per candidate."""
    collected: int = 8
    """Images collected so far."""
    rays: int = 144
    """Rays per refined candidate."""
    prescreen_rays: int = 64
    """Rays per candidate of the pre-screen, 0 for none (64: the planner preset's)."""
    refine_top: int = 10
    """Candidates refined."""
    steps: int | None = None
    """Marcher steps, fast path; none: the model's."""
    repeats: int = 5
    """Timed repeats of the step."""
    full_repeats: int = 1
    """Timed repeats of the full ranking."""
    threads: int = 2
    """Torch CPU threads (2: the CPU's cores)."""
    seed: int = 0
    """Seed of the views."""
    backend: str = "auto"
    """Runtime of the renderer (auto: the fastest installed that agrees with eager)."""
    backends: str | None = None
    """Time these backends side by side against eager (comma-separated; ``installed``: every
    installed one); none: only ``backend``."""
    vs: Literal["volume"] | None = None
    """Also time the volume-rendering variant (64 coarse + 32 fine samples, same encoder and
    inputs) in the same run: speedup_vs_volume."""


def flops_per_ray(config, references: int) -> float:
    """Floating-point operations [FLOP] the march spends on one ray, from the model's layers
    (a multiply-add counts 2), every (point, reference) pair evaluated: per pair and
    evaluation (``steps`` + 1 of them) MLP_feat's layers on the point's inputs plus the four
    bilinear taps of the sampled feature and colour; per step the LSTM cell; once MLP_out."""
    pe = 3 * (1 + 2 * config.pe_frequencies)
    h, a = config.feat_hidden, config.agg_dim
    rgb = 3 if config.use_reference_rgb else 0
    per_pair = (pe + 3 + rgb) * h + h * h * (config.feat_layers - 1) + h * (a + 1) + 4 * (h + rgb)
    pooled = 2 * a + (7 if config.photo_consistency else 0)
    per_step = (pooled + config.lstm_hidden) * 4 * config.lstm_hidden + config.lstm_hidden
    out_in = (pooled + (config.lstm_hidden if config.out_reads_marcher else 0) + (3 if config.out_reads_angles else 0)
              + (6 if config.out_reads_colours else 0) + (4 if config.out_reads_place else 0))
    heads = out_in * config.out_hidden + config.out_hidden ** 2 + config.out_hidden * 6
    if config.uncertainty_hidden:
        u = config.uncertainty_hidden
        heads += out_in * u + u * u + u * 3
    return 2.0 * (per_pair * references * (config.steps + 1) + per_step * config.steps + heads)


def matmul_rate(dtype_name: str = "float32", seconds: float = 1.0) -> float:
    """This CPU's rate [FLOP/s] on ``(16384, 64) @ (64, 64)`` products, MLP_feat's shape, on
    torch's current threads: the median over about ``seconds`` of CPU time."""
    import torch  # only when measured

    dtype = getattr(torch, dtype_name)
    a, b, c = (torch.randn(16384, 64, dtype=dtype), torch.randn(64, 64, dtype=dtype),
               torch.randn(16384, 64, dtype=dtype))
    torch.addmm(c, a, b)
    times, spent = [], 0.0
    while spent < seconds or len(times) < 3:
        t0 = time.process_time()
        torch.addmm(c, a, b)
        times.append(time.process_time() - t0)
        spent += times[-1]
    return 2.0 * 16384 * 64 * 64 / max(statistics.median(times), 1e-9)


def _timed(fn):
    w0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w0, time.process_time() - c0


def run(opts: Settings) -> Report:
    """Time the scoring step and the full ranking per backend (see the module docstring)."""
    from scipy.stats import spearmanr

    from ..nn import Renderer, load_model
    from ..nn.backends import installed_backends, resolve_backend
    from ..nn.runtime import set_threads
    from ..scene import load_camera_config, load_scene
    from ..scorer import rank_by_utility
    from ..sim.objects import render_scene_views

    set_threads(opts.threads)
    default = resolve_backend(opts.backend)
    if opts.backends is None:
        names = [default]
    else:
        asked = installed_backends() if opts.backends == "installed" else [b.strip() for b in
                                                                           opts.backends.split(",") if b.strip()]
        names = ["eager"] + [resolve_backend(b) for b in asked if resolve_backend(b) != "eager"]
        if default not in names:
            names.append(default)
    rng = np.random.default_rng(opts.seed)
    scene = load_scene(opts.object)
    camera = load_camera_config()
    intr = camera.intrinsics
    hemi = scene.hemisphere
    collected = sample_global(hemi, opts.collected, rng)
    candidates = sample_local(hemi, collected[-1], opts.candidates, rng, max_angle_deg=60.0)
    images = render_scene_views(scene, collected, intr, camera.near, camera.far)
    model = load_model(opts.model)
    center, radius = hemi.center_array, hemi.radius
    renderers = {n: Renderer(model, backend=n) for n in names}
    prescreen = opts.prescreen_rays or None

    def step(r):
        return rank_by_utility(r, images, collected, intr, candidates, scene_center=center, scene_radius=radius,
                               max_references=opts.references, resolution=(60, 60), rays_per_view=opts.rays,
                               steps=opts.steps, prescreen_rays=prescreen, refine_top=opts.refine_top)

    def full(r):
        enc = r.encode(images, collected, intr, center, radius)
        return r.render(enc, candidates, (60, 60), max_references=opts.references)

    for r in renderers.values():  # warm-up: exports and compiles happen here
        step(r)
    times = {n: [] for n in names}
    rankings = {}
    for _ in range(opts.repeats):  # interleaved, so that every backend sees the same machine
        for n, r in renderers.items():
            rankings[n], wall, cpu = _timed(lambda: step(r))
            times[n].append((wall, cpu))
    fulls, full_times = {}, {n: [] for n in names}
    for _ in range(opts.full_repeats):
        for n, r in renderers.items():
            fulls[n], wall, cpu = _timed(lambda: full(r))
            full_times[n].append((wall, cpu))

    def med(pairs, i):
        return statistics.median(p[i] for p in pairs)

    n_rays = opts.candidates * 3600
    rows, per = [], {}
    ref = "eager" if "eager" in names else default
    for n in names:
        utility = fulls[n].utility
        order = np.asarray(rankings[n].order)
        position = np.empty(len(order))
        position[order] = np.arange(len(order))
        rho = float(spearmanr(-position, utility).statistic)
        fig = {"score_s": med(times[n], 0), "score_cpu_s": med(times[n], 1),
               "full_ranking_s": med(full_times[n], 0), "full_ranking_cpu_s": med(full_times[n], 1),
               "ranking_spearman": rho}
        fig["rays_per_s"] = n_rays / fig["full_ranking_s"]
        fig["speedup_vs_eager"] = per.get(ref, fig)["score_s"] / fig["score_s"]
        fig["full_speedup_vs_eager"] = per.get(ref, fig)["full_ranking_s"] / fig["full_ranking_s"]
        fig["cpu_speedup_vs_eager"] = per.get(ref, fig)["score_cpu_s"] / fig["score_cpu_s"]
        fig["max_rgb_diff"] = float(np.abs(fulls[n].rgb - fulls[ref].rgb).max())
        fig["max_uncertainty_diff"] = float(np.abs(fulls[n].uncertainty - fulls[ref].uncertainty).max())
        fig["spearman_vs_eager"] = float(spearmanr(utility, fulls[ref].utility).statistic)
        fig["best_view"] = int(order[0])
        per[n] = fig
        rows.append({"backend": n + (" (default)" if n == default else ""), "step_s": fig["score_s"],
                     "step_cpu_s": fig["score_cpu_s"], "full_s": fig["full_ranking_s"],
                     "full_cpu_s": fig["full_ranking_cpu_s"], "rays/s": round(fig["rays_per_s"]),
                     "step_x": fig["speedup_vs_eager"], "full_x": fig["full_speedup_vs_eager"],
                     "max_rgb_diff": fig["max_rgb_diff"], "max_unc_diff": fig["max_uncertainty_diff"],
                     "spearman_vs_eager": fig["spearman_vs_eager"], "step_spearman": rho})
    flops = flops_per_ray(model.config, opts.references)
    rate = {k: matmul_rate(k) for k in ("float32", "bfloat16")}
    floor_s = n_rays * flops / rate["float32"]
    for row, n in zip(rows, names):
        row["full_cpu_vs_floor"] = per[n]["full_ranking_cpu_s"] / floor_s
        per[n]["full_cpu_vs_floor"] = row["full_cpu_vs_floor"]
    d = per[default]
    figures = {"backend": default, "score_s": d["score_s"], "score_cpu_s": d["score_cpu_s"],
               "full_ranking_s": d["full_ranking_s"], "full_ranking_cpu_s": d["full_ranking_cpu_s"],
               "ranking_spearman": d["ranking_spearman"], "speedup_vs_eager": d["speedup_vs_eager"],
               "full_speedup_vs_eager": d["full_speedup_vs_eager"], "cpu_speedup_vs_eager": d["cpu_speedup_vs_eager"],
               "max_rgb_diff": d["max_rgb_diff"], "max_uncertainty_diff": d["max_uncertainty_diff"],
               "same_best_view": bool(d["best_view"] == int(np.argmax(fulls[default].utility))),
               "candidates": opts.candidates, "references": opts.references, "threads": opts.threads,
               "flops_per_ray": flops, "matmul_gflops_fp32": rate["float32"] / 1e9,
               "matmul_gflops_bf16": rate["bfloat16"] / 1e9, "full_ranking_floor_s": floor_s,
               "backends": {n: {k: round(v, 6) if isinstance(v, float) else v for k, v in f.items()}
                            for n, f in per.items()}}
    if opts.vs == "volume":
        from ..nn.volume import compare_with_volume  # torch, only with --vs volume

        vs = compare_with_volume(model, images, collected, intr, candidates, center, radius,
                                 repeats=opts.repeats, max_references=opts.references, rays_per_view=opts.rays,
                                 steps=opts.steps)
        rows.append({"backend": "LSTM eager (vs volume)", "step_s": vs["lstm_s"]})
        rows.append({"backend": "volume 64+32", "step_s": vs["volume_s"]})
        figures.update({"volume_score_s": vs["volume_s"], "lstm_vs_volume_score_s": vs["lstm_s"],
                        "speedup_vs_volume": vs["speedup_vs_volume"]})
    step_kind = (f"{prescreen}-ray pre-screen, {opts.rays} rays for the top {opts.refine_top}" if prescreen
                 else f"{opts.rays} rays each")
    return Report([(f"scoring {opts.candidates} candidates with {opts.references} references "
                    f"({step_kind}; {opts.collected} images collected, {opts.threads} threads)", rows)], figures)
