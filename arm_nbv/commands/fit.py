"""``arm-nbv fit RUN_DIR``: fit a voxel field to a run's images and score it on held-out
views from the simulator (:func:`arm_nbv.field.runs.fit_run`).

How the field is fitted is the fields of :class:`~arm_nbv.field.config.FieldConfig`, one
flag each, from ``--config FILE.yaml`` or the defaults where no flag is given; ``--depth``
sets ``depth_weight`` to :data:`DEPTH_WEIGHT`. Writes ``RUN_DIR/field/``: ``checkpoint.pt``,
``test/NNN.png`` (render | ground truth), ``turntable.gif``, ``metrics.json``; the last line
printed is JSON with ``psnr`` and ``ssim`` (means over the held-out views).
"""

from __future__ import annotations

import argparse
from dataclasses import replace

from ..errors import AssetError, ConfigError
from ..field.config import FieldConfig
from ..field.runs import fit_run, load_run
from ._common import emit
from ._flags import DataclassFlags

DEPTH_WEIGHT = 0.1
"""``depth_weight`` that ``--depth`` sets."""

FIELD = DataclassFlags(FieldConfig)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.ArgumentDefaultsHelpFormatter
    parser.description = ("Fit a voxel-grid radiance field to a run's images on the CPU (leaving out the arm's "
                          "pixels where masks/ exists) and score it by PSNR/SSIM on held-out views captured from the "
                          "simulator; writes RUN_DIR/field/ (checkpoint, renders, turntable GIF); the last line is "
                          "JSON.")
    parser.add_argument("run_dir", metavar="RUN_DIR", help="a run directory written by `arm-nbv run`")
    parser.add_argument("--depth", action="store_true",
                        help=f"add the simulator's depth as supervision (--depth-weight {DEPTH_WEIGHT})")
    parser.add_argument("--test-views", type=int, default=20, help="held-out views from the simulator")
    parser.add_argument("--test-seed", type=int, default=0, help="seeds the held-out views (keep it to compare runs)")
    parser.add_argument("--test-resolution", type=int, nargs=2, default=(100, 100), metavar=("H", "W"),
                        help="resolution [px] at which held-out views are rendered and scored")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    parser.add_argument("--no-gif", action="store_true", help="do not write turntable.gif")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    FIELD.add_to(parser.add_argument_group("the fit (FieldConfig)"))


def main(args: argparse.Namespace) -> int:
    import torch

    given = FIELD.given(args)
    counts = {"iterations": given.get("iterations", 1), "test_views": args.test_views, "threads": args.threads}
    for name, value in counts.items():
        if value < 1:
            raise ConfigError("command line", f"--{name.replace('_', '-')}", f"must be at least 1, got {value}")
    if given.get("minutes") is not None and not given["minutes"] > 0:
        raise ConfigError("command line", "--minutes", f"must be positive, got {given['minutes']}")
    torch.set_num_threads(args.threads)
    config = FIELD.build(args)
    if args.depth and "depth_weight" not in given:
        config = replace(config, depth_weight=DEPTH_WEIGHT)
    run = load_run(args.run_dir)
    if config.depth_weight > 0 and run.depth is None:
        flag = "--depth" if args.depth else "depth_weight"
        raise AssetError(args.run_dir, f"{flag} needs depth/NNN.png for every image; this run has none")
    report = fit_run(args.run_dir, run, config, args.test_views, args.test_seed, tuple(args.test_resolution),
                     gif=not args.no_gif, progress=not args.no_progress)
    print(f"wrote {report.out}/: checkpoint.pt, test/, {'' if args.no_gif else 'turntable.gif, '}metrics.json")
    emit(report.rows, report.figures, title=f"field fitted to {len(run.images)} images of {args.run_dir}")
    return 0
