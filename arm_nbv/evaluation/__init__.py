"""The paper's experiments: ``arm-nbv eval calibration | planners``.

Each experiment is a module of this package providing ``add_arguments(parser)`` and
``main(args) -> int`` (like every CLI stage); this package only dispatches to them.
Experiments print a readable table, then as their very last line one JSON object.
"""

from __future__ import annotations

import argparse
import importlib

# eval NAME -> (module, one-line help)
EVALUATIONS = {
    "calibration": ("arm_nbv.evaluation.calibration", "uncertainty calibration: SRCC and AUSE per method (Table I)"),
    "planners": ("arm_nbv.evaluation.planner_comparison", "NBV planners compared by PSNR/SSIM of rendered test views (Fig. 5/6)"),
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="evaluation", metavar="NAME", required=True)
    for name, (module, help_text) in EVALUATIONS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.set_defaults(_evaluation_module=module)
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name != module:
                raise
            p.set_defaults(_evaluation_missing=True)
            continue
        mod.add_arguments(p)


def main(args: argparse.Namespace) -> int:
    if getattr(args, "_evaluation_missing", False):
        raise SystemExit(f"arm-nbv: error: 'eval {args.evaluation}' is not available in this build")
    return int(importlib.import_module(args._evaluation_module).main(args) or 0)
