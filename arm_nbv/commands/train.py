"""``arm-nbv train``: train the uncertainty renderer on the renders of ``arm-nbv data``
(:func:`arm_nbv.train.train`)."""

from __future__ import annotations

import argparse
from pathlib import Path

from .. import config as config_io
from ..errors import ArmNbvError
from ..nn.config import ModelConfig
from ..nn.methods import METHODS
from ..nn.runtime import set_threads
from ..train import TrainConfig, train


def add_arguments(parser: argparse.ArgumentParser) -> None:
    d = TrainConfig()
    parser.add_argument("--data", required=True, help="folder made by `arm-nbv data` (its train split is used)")
    parser.add_argument("--out", required=True, help="run folder: checkpoints, log.csv, train_config.json")
    parser.add_argument("--steps", type=int, default=d.steps, help=f"optimisation steps (default: {d.steps})")
    parser.add_argument("--minutes", type=float, default=None, help="stop after this wall time [min]")
    parser.add_argument("--lr", type=float, default=d.lr, help=f"peak learning rate (default: {d.lr})")
    parser.add_argument("--lr-min", type=float, default=d.lr_min, help=f"final learning rate (default: {d.lr_min})")
    parser.add_argument("--batch-objects", type=int, default=d.objects_per_batch,
                        help=f"objects per step (default: {d.objects_per_batch})")
    parser.add_argument("--rays", type=int, default=d.rays_per_object,
                        help=f"rays per object per step (default: {d.rays_per_object})")
    parser.add_argument("--depth-weight", type=float, default=d.depth_weight,
                        help=f"weight of the auxiliary depth L1 loss (default: {d.depth_weight}; 0: colour only)")
    parser.add_argument("--nll-beta", type=float, default=d.nll_beta,
                        help=f"β-NLL exponent on Eq. 2 (default: {d.nll_beta}, the paper's loss)")
    parser.add_argument("--view-weight", type=float, default=d.view_weight,
                        help="weight of a view-level calibration term: each target view's mean uncertainty against "
                             f"its mean squared error, on a log scale (default: {d.view_weight}: Eq. 2 alone)")
    parser.add_argument("--views-per-object", type=int, default=d.views_per_object,
                        help="target views drawn per object of a step, each with its own references "
                             f"(divides --batch-objects; default: {d.views_per_object})")
    parser.add_argument("--rank-weight", type=float, default=d.rank_weight,
                        help="weight of a term on how each object's views rank: the spread of their log ratios of "
                             "mean uncertainty to error (needs --views-per-object ≥ 2; default: "
                             f"{d.rank_weight}: off)")
    parser.add_argument("--rank-loss", choices=("spread", "pairs"), default=d.rank_loss,
                        help="the ranking term: 'spread' of the log ratios, or 'pairs' (only the order of each pair of "
                             f"an object's views; default: {d.rank_loss})")
    parser.add_argument("--rank-scale", type=float, default=d.rank_scale,
                        help=f"log-uncertainty margin of the 'pairs' term (default: {d.rank_scale})")
    parser.add_argument("--object-rays", type=float, default=d.object_rays,
                        help=f"fraction of the rays drawn on the object's pixels (default: {d.object_rays}: all uniform)")
    parser.add_argument("--nearest-probability", type=float, default=d.nearest_probability,
                        help=f"probability to draw the references among the target's {d.nearest_pool} nearest views, "
                             f"else anywhere (default: {d.nearest_probability})")
    parser.add_argument("--train-only", default="",
                        help="comma-separated modules of the network to train, the rest frozen "
                             "(e.g. mlp_out: a stage that keeps the march and its depth; default: all)")
    parser.add_argument("--model-config", default=None,
                        help="YAML file of ModelConfig fields overriding the default architecture")
    parser.add_argument("--max-objects", type=int, default=None, help="use only the first N training objects")
    parser.add_argument("--seed", type=int, default=d.seed, help=f"seed (default: {d.seed})")
    parser.add_argument("--method", choices=METHODS, default="ours",
                        help="uncertainty method: ours (Eq. 2), or the baselines of Table I: entropy (volume "
                             "rendering, Lee et al.), confidence (Rosu et al.'s loss) (default: ours)")
    parser.add_argument("--device", default=None, help="torch device (default: cuda if present, else cpu)")
    parser.add_argument("--threads", type=int, default=1, help="CPU threads for torch, per process (default: 1)")
    parser.add_argument("--processes", type=int, default=1,
                        help="CPU processes sharing each step's objects (data-parallel; the same run up to float "
                             "rounding; faster where the cores are free: see arm-nbv bench train; default: 1)")
    parser.add_argument("--checkpoint-minutes", type=float, default=d.checkpoint_minutes,
                        help=f"minutes between checkpoints (default: {d.checkpoint_minutes})")
    parser.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    parser.add_argument("--init", default=None,
                        help="start from the weights of this checkpoint (a second schedule after a first run)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def main(args: argparse.Namespace) -> int:
    import shlex
    import sys

    set_threads(args.threads)
    model_cfg = ModelConfig()
    if args.model_config:
        model_cfg = config_io.load(ModelConfig, args.model_config)
    try:
        cfg = TrainConfig(model=model_cfg, steps=args.steps, lr=args.lr, lr_min=args.lr_min,
                          objects_per_batch=args.batch_objects, rays_per_object=args.rays, seed=args.seed,
                          checkpoint_minutes=args.checkpoint_minutes, depth_weight=args.depth_weight,
                          nll_beta=args.nll_beta, object_rays=args.object_rays, view_weight=args.view_weight,
                          views_per_object=args.views_per_object, rank_weight=args.rank_weight,
                          rank_loss=args.rank_loss, rank_scale=args.rank_scale,
                          nearest_probability=args.nearest_probability,
                          train_only=tuple(m.strip() for m in args.train_only.split(",") if m.strip()))
    except ValueError as exc:
        raise ArmNbvError(f"invalid training settings: {exc}") from None
    command = "arm-nbv " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    summary = train(cfg, args.data, args.out, minutes=args.minutes, device=args.device, resume=args.resume,
                    progress=not args.no_progress, command=command, max_objects=args.max_objects,
                    method=args.method, init=args.init, processes=args.processes)
    print(f"trained {summary['steps']} steps in {summary['wall_s'] / 60:.1f} min on {summary['objects']} objects; "
          f"model: {Path(args.out) / 'model.pt'}")
    return 0
