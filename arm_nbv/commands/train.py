"""``arm-nbv train``: train the uncertainty renderer on the renders of ``arm-nbv data``
(:func:`arm_nbv.train.train`).

The training settings are the fields of :class:`~arm_nbv.train.TrainConfig`, one flag
each, from ``--config FILE.yaml`` or the defaults where no flag is given; the architecture
is the ``model`` of that file, or the ModelConfig YAML of ``--model-config``.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from .. import config as config_io
from ..nn.config import ModelConfig
from ..nn.methods import METHODS
from ..nn.runtime import set_threads
from ..train import TrainConfig, train
from ._flags import DataclassFlags

FLAG_ALIASES = {
    "objects_per_batch": ("--batch-objects",),
    "rays_per_object": ("--rays",),
}
"""The flags' earlier spellings, which keep working beside ``--objects-per-batch`` and
``--rays-per-object``."""

SETTINGS = DataclassFlags(TrainConfig, aliases=FLAG_ALIASES)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", required=True, help="folder made by `arm-nbv data` (its train split is used)")
    parser.add_argument("--out", required=True, help="run folder: checkpoints, log.csv, train_config.json")
    parser.add_argument("--minutes", type=float, default=None, help="stop after this wall time [min]")
    parser.add_argument("--model-config", default=None,
                        help="YAML file of ModelConfig fields overriding the default architecture "
                             "(and the model of --config)")
    parser.add_argument("--max-objects", type=int, default=None, help="use only the first N training objects")
    parser.add_argument("--method", choices=METHODS, default="ours",
                        help="uncertainty method: ours (Eq. 2), or the baselines of Table I: entropy (volume "
                             "rendering, Lee et al.), confidence (Rosu et al.'s loss) (default: ours)")
    parser.add_argument("--device", default=None, help="torch device (default: cuda if present, else cpu)")
    parser.add_argument("--threads", type=int, default=1, help="CPU threads for torch, per process (default: 1)")
    parser.add_argument("--processes", type=int, default=1,
                        help="CPU processes sharing each step's objects (data-parallel; the same run up to float "
                             "rounding; faster where the cores are free: see arm-nbv bench train; default: 1)")
    parser.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    parser.add_argument("--init", default=None,
                        help="start from the weights of this checkpoint (a second schedule after a first run)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    SETTINGS.add_to(parser.add_argument_group("training settings (TrainConfig)"))


def train_config(args: argparse.Namespace) -> TrainConfig:
    """The run's settings from the parsed arguments: the flags given, over ``--config``,
    over the defaults; the architecture of ``--model-config`` over all of them."""
    if args.model_config:
        return SETTINGS.build(args, model=config_io.load(ModelConfig, args.model_config))
    return SETTINGS.build(args)


def main(args: argparse.Namespace) -> int:
    set_threads(args.threads)
    cfg = train_config(args)
    command = "arm-nbv " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    summary = train(cfg, args.data, args.out, minutes=args.minutes, device=args.device, resume=args.resume,
                    progress=not args.no_progress, command=command, max_objects=args.max_objects,
                    method=args.method, init=args.init, processes=args.processes)
    print(f"trained {summary['steps']} steps in {summary['wall_s'] / 60:.1f} min on {summary['objects']} objects; "
          f"model: {Path(args.out) / 'model.pt'}")
    return 0
