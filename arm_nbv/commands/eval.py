"""``arm-nbv eval calibration | planners``: the paper's experiments.

``eval calibration`` runs :mod:`arm_nbv.evaluation.calibration` (and, with ``--methods``,
:mod:`arm_nbv.evaluation.calibration_methods`); ``eval planners`` runs
:mod:`arm_nbv.evaluation.planner_comparison` through :mod:`arm_nbv.sweep`. Each prints a
readable table, then as its very last line one JSON object.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import time
from pathlib import Path

from ..data import list_objects
from ..errors import ArmNbvError
from ..evaluation import planner_comparison as pc
from ..evaluation.calibration import calibrate_objects, calibration_table, write_calibration
from ..evaluation.calibration_methods import (compare_methods, methods_markdown, methods_table, parse_method_models,
                                              write_methods)
from ..evaluation.planner_comparison import Protocol
from ..sweep import Outcome, make_executor, run_sweep
from ._common import emit

EVALUATIONS = {
    "calibration": "uncertainty calibration: SRCC and AUSE per method (Table I)",
    "planners": "NBV planners compared by PSNR/SSIM of rendered test views (Fig. 5/6)",
}
"""eval NAME -> one-line help."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="evaluation", metavar="NAME", required=True)
    adders = {"calibration": add_calibration_arguments, "planners": add_planner_arguments}
    for name, help_text in EVALUATIONS.items():
        adders[name](sub.add_parser(name, help=help_text, description=help_text))


def main(args: argparse.Namespace) -> int:
    return {"calibration": calibration, "planners": planners}[args.evaluation](args)


# ------------------------------------------------------------------------ eval calibration
def add_calibration_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of ``eval calibration``."""
    parser.add_argument("--data", required=True, help="folder made by `arm-nbv data --objects test` (its test split)")
    parser.add_argument("--model", default=None, help="checkpoint (default: the shipped arm_nbv/models/default.pt)")
    parser.add_argument("--objects", type=int, default=20, help="number of held-out objects (default: 20)")
    parser.add_argument("--sets", type=int, default=100, help="test sets per object (default: 100)")
    parser.add_argument("--references", type=int, default=3, help="references per test set (default: 3)")
    parser.add_argument("--resolution", type=int, default=64, help="rendered size [px], square (default: 64)")
    parser.add_argument("--steps", type=int, default=None, help="LSTM steps (default: the model's)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the test sets and the samples (default: 0)")
    parser.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's)")
    parser.add_argument("--out", default=None, help="write calibration.csv / .md / .json here")
    parser.add_argument("--allow-train", action="store_true", help="also accept train-split objects (debugging)")
    # Table I side by side
    parser.add_argument("--methods", default=None,
                        help="compare uncertainty methods side by side, e.g. ours,entropy,confidence (Table I)")
    parser.add_argument("--method-model", action="append", default=[], metavar="METHOD=PATH",
                        help="checkpoint of one method (from `arm-nbv train --method METHOD`); repeatable. "
                             "ours defaults to --model, then the shipped model")


def calibration(args: argparse.Namespace) -> int:
    """``eval calibration``: SRCC, AUSE, PSNR and SSIM per held-out object, then their means."""
    from ..nn import Renderer, load_model  # torch
    from ..nn.runtime import set_threads

    set_threads(args.threads)
    folders = list_objects(args.data, None if args.allow_train else "test")
    if not folders:
        raise ArmNbvError(f"{args.data}: no held-out objects; render them with "
                          f"`arm-nbv data --out {args.data} --objects test`")
    folders = folders[: args.objects]
    if args.methods:
        return calibration_methods(args, folders)
    renderer = Renderer(load_model(args.model))
    results = calibrate_objects(renderer, folders, args.sets, args.references, args.resolution, args.seed,
                                steps=args.steps, allow_train=args.allow_train, progress=True)
    table_rows, figures = calibration_table(results, args.sets, args.resolution)
    if args.out:
        write_calibration(args.out, table_rows, figures)
    emit(table_rows, figures, title=f"uncertainty calibration: {len(results)} held-out objects × {args.sets} sets, "
                                    f"{args.references} references, {args.resolution}×{args.resolution} px")
    return 0 if all(math.isfinite(r.srcc) for r in results) else 1


def calibration_methods(args: argparse.Namespace, folders: list[Path]) -> int:
    """``eval calibration --methods``: the methods of Table I side by side on the same test sets."""
    models = parse_method_models(args.methods, args.method_model, args.model)
    comparison = compare_methods(models, folders, args.sets, args.references, args.resolution, args.seed, args.steps,
                                 progress=True)
    rows, figures = methods_table(comparison)
    figures.update({"sets": args.sets, "resolution": args.resolution})
    if args.out:
        write_methods(args.out, rows, figures, models)
    print(methods_markdown(rows, list(models)))
    emit(rows, figures, title=f"uncertainty calibration by method: {len(folders)} held-out objects × {args.sets} sets, "
                              f"{args.references} references, {args.resolution}×{args.resolution} px")
    return 0


# --------------------------------------------------------------------------- eval planners
def _words(text: str) -> list[str]:
    return [w.strip() for w in text.split(",") if w.strip()]


def add_planner_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of ``eval planners``."""
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.description = ("Compare NBV planners as the paper does (Sec. IV-C): per object and seed, fixed reachable "
                          "test views; each planner runs its mission; every 2 views the test views are rendered from "
                          "the 5 nearest collected images and scored by PSNR/SSIM, beside the surface coverage of the "
                          "images; every planner is paired against a reference planner.")
    parser.epilog = "protocols (--protocol; options given here override theirs):\n" + "\n".join(
        f"  {p.name:<9} {p.description}" for p in pc.PROTOCOLS.values())
    parser.add_argument("--protocol", default=None, help=f"a named protocol ({', '.join(pc.PROTOCOLS)}) that sets the "
                        "objects, seeds, budget, test views, resolution, evaluation points and planners")
    parser.add_argument("--objects", default=None,
                        help=f"comma-separated objects ('{pc.HELD_OUT}' = the 100 held-out objects of the data split, "
                             "'random:950..985' = random:950 to random:985) "
                             f"(default: the protocol's, else {pc.HELD_OUT},{','.join(pc.DEFAULT_EXTRA_OBJECTS)})")
    parser.add_argument("--object", action="append", default=[], metavar="PATH",
                        help="a .obj/.stl/.urdf (or object name) to use instead of --objects; repeatable")
    parser.add_argument("--robots", default="ur5", help="comma-separated robot presets or YAML paths (default: ur5)")
    parser.add_argument("--planners", default=None, help="comma-separated planner presets or YAML paths (default: the "
                        f"protocol's, else {','.join(pc.DEFAULT_PLANNERS)})")
    parser.add_argument("--reference", default=None, help="the planner every other one is paired against; it must be "
                        f"one of --planners (default: {pc.DEFAULT_REFERENCE} when it is, else the first)")
    parser.add_argument("--seeds", type=int, default=None, help="seeds 0..N-1 per object and planner (default: 10)")
    parser.add_argument("--budget", type=int, default=None, help="images per mission, the 2 initial ones included "
                        "(default: 20)")
    parser.add_argument("--test-views", type=int, default=None, help="fixed test views per object and seed (default: 100)")
    parser.add_argument("--resolution", type=int, nargs=2, default=None, metavar=("H", "W"),
                        help="resolution [px] at which test views are rendered and scored (default: 32 32)")
    parser.add_argument("--eval-every", type=int, default=None, help="render the test views after every N measurements "
                        "(default: 2)")
    parser.add_argument("--eval-from", type=int, default=None, help="first number of views evaluated (default: 2, the "
                        "initial views)")
    parser.add_argument("--max-references", type=int, default=5, help="nearest collected images per test view "
                        "(default: 5)")
    parser.add_argument("--references-without-arm", action="store_true",
                        help="render the test views without the arm's pixels of the images they are rendered from "
                             "(the simulator's segmentation); default: every pixel, the arm's too")
    parser.add_argument("--candidates", type=int, default=None, help="reachable candidates per planning step "
                        "(default: the planner presets', 50)")
    parser.add_argument("--model", default=None, help="renderer checkpoint for planning and evaluation "
                        "(default: the shipped model)")
    parser.add_argument("--camera", default=None, metavar="YAML",
                        help="wrist camera of every mission and test view: a YAML of sim/camera.yaml's keys "
                             "(width, height, fov_deg, near, far, noise_std; the rest keep the shipped camera's) "
                             "(default: the shipped camera)")
    parser.add_argument("--out", default="runs/eval_planners", help="output folder (results/, CSV, table, plots) "
                        "(default: runs/eval_planners)")
    parser.add_argument("--processes", type=int, default=1, help="local worker processes (default: 1)")
    parser.add_argument("--ray", metavar="ADDRESS", default=None,
                        help="run the missions on a Ray cluster ('auto', 'ray://host:10001', or 'local')")
    parser.add_argument("--no-retry-failed", action="store_true", help="keep failed missions as failed on a rerun")
    parser.add_argument("--keep-runs", action="store_true",
                        help="keep each mission's run directory (images, steps.jsonl...) under OUT/runs "
                             "(about 2 MB per 20-view mission; local executors only)")
    parser.add_argument("--backend", default=None, metavar="NAME",
                        help="runtime of the renderer's march in every mission (eager, torch, torch-compile, "
                             "onnxruntime, openvino; default: $ARM_NBV_BACKEND, else the fastest installed one that "
                             "agrees with eager); handed to the local processes as $ARM_NBV_BACKEND")
    parser.add_argument("--offline-field", action="store_true",
                        help="also fit a voxel radiance field to each mission's images (2 seeds, about 3 min each on "
                             "one core) and report each planner against the first by its held-out PSNR")
    parser.add_argument("--field-seeds", type=int, default=None, metavar="N",
                        help="fields fitted to each mission's images with --offline-field, seeds 0..N-1 (default: 2)")
    parser.add_argument("--field-iterations", type=int, default=None, metavar="N",
                        help="optimisation steps of each --offline-field fit (default: `arm-nbv fit`'s); fewer make "
                             "a quick smoke test, not a measurement")


def protocol_from_args(args: argparse.Namespace) -> Protocol:
    """The protocol named (or the defaults) with the options given on the command line over it."""
    base = pc.load_protocol(args.protocol) if args.protocol else pc.DEFAULT_PROTOCOL
    given = {"objects": tuple(_words(args.objects)) if args.objects else None,
             "seeds": args.seeds, "budget": args.budget, "test_views": args.test_views,
             "resolution": tuple(args.resolution) if args.resolution else None, "eval_every": args.eval_every,
             "eval_from": args.eval_from, "planners": tuple(_words(args.planners)) if args.planners else None}
    return dataclasses.replace(base, **{k: v for k, v in given.items() if v is not None})


def planners(args: argparse.Namespace) -> int:
    """``eval planners``: every mission of the comparison, then its table, plots and figures."""
    protocol = protocol_from_args(args)
    for name in ("seeds", "budget", "test_views", "eval_every", "eval_from"):
        if getattr(protocol, name) < 1:
            raise ArmNbvError(f"--{name.replace('_', '-')} must be at least 1, got {getattr(protocol, name)}")
    for name in ("max_references", "processes"):
        if getattr(args, name) < 1:
            raise ArmNbvError(f"--{name.replace('_', '-')} must be at least 1, got {getattr(args, name)}")
    if protocol.budget < 2:
        raise ArmNbvError(f"--budget must be at least 2 (the two initial views), got {protocol.budget}")
    if args.backend is not None:
        from ..nn.backends import resolve_backend

        os.environ["ARM_NBV_BACKEND"] = resolve_backend(args.backend)  # the missions' processes inherit it
    if args.references_without_arm:
        from ..nn.backends import require_masks, resolve_backend

        require_masks(resolve_backend(args.backend), "--references-without-arm")
    objects = list(args.object) if args.object else pc.expand_objects(protocol.objects)
    robots, planner_names = _words(args.robots), list(protocol.planners)
    pc.validate_names(objects, robots, planner_names)
    reference = pc.reference_planner(args.reference, planner_names)
    specs = pc.mission_specs(objects, robots, planner_names, range(protocol.seeds), protocol.budget,
                             protocol.test_views, tuple(protocol.resolution), protocol.eval_every, args.max_references,
                             args.model, args.candidates, offline_field=args.offline_field,
                             field_iterations=args.field_iterations, field_seeds=args.field_seeds,
                             eval_from=protocol.eval_from, references_without_arm=args.references_without_arm,
                             camera=args.camera)
    out = Path(args.out)
    task = pc.PlannerMission(str(out / "runs") if args.keep_runs and args.ray is None else None)
    executor = make_executor(args.ray, args.processes)
    done = [0]

    def progress(o: Outcome) -> None:
        done[0] += 1
        state = "ok" if o.ok else f"FAILED ({o.error})"
        t = (o.result or {}).get("timings_s", {}).get("total", float("nan"))
        print(f"[{done[0]}/{len(specs)}] {o.spec.id}: {state} {t:.0f} s", flush=True)

    t0 = time.perf_counter()
    try:
        report = run_sweep(specs, task, out / "results", executor, retry_failed=not args.no_retry_failed,
                           on_outcome=progress)
    finally:
        executor.close()
    comp = pc.aggregate(specs, out / "results")
    settings = {"protocol": args.protocol or "none", "objects": len(objects), "robots": ",".join(robots),
                "seeds": protocol.seeds, "budget": protocol.budget, "test views": protocol.test_views,
                "render resolution": f"{protocol.resolution[0]}x{protocol.resolution[1]} px",
                "references": f"<= {args.max_references} nearest"
                              + (", the arm's pixels left out" if args.references_without_arm else ""),
                "evaluated": f"every {protocol.eval_every} views from {protocol.eval_from}",
                "reference planner": reference, "model": args.model or "shipped default",
                "camera": args.camera or "shipped default"}
    paths = pc.write_outputs(comp, out, settings, reference)
    print(paths["table"].read_text())
    print(f"{report.summary()}\nwrote {paths['csv']}, {paths['missions']}, {paths['table']} and {out / 'plots'}/ "
          f"in {time.perf_counter() - t0:.0f} s")
    rows, figures = pc.final_rows(comp, reference)
    if args.offline_field:
        from ..field.comparison import report as field_report  # torch

        figures.update(field_report(specs, out / "results", out, reference, show=print))
    figures.update({"reference": pc.planner_key(reference), "missions": len(specs), "failed": len(comp.failures)})
    emit(rows, figures, title=f"planner comparison, all objects, final budget, paired against {reference}")
    return 0 if not comp.failures else 1
