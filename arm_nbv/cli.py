"""The ``arm-nbv`` command line: ``run | view | fit | data | train | eval | bench | demo``.

Each sub-command is a module of :mod:`arm_nbv.commands` (``bench NAME``: of
:mod:`arm_nbv.commands.bench`) that provides ``add_arguments(parser)`` and
``main(args) -> int``; this module builds the parser and dispatches to it. Errors of
arm-nbv (:class:`~arm_nbv.errors.ArmNbvError`) end the command with their message and
exit code 2, never a traceback (:func:`arm_nbv.commands._common.run_command`).
"""

from __future__ import annotations

import argparse
import atexit
import importlib
import logging
import os
import sys

from .commands._common import run_command
from .commands.bench import BENCHES

COMMANDS = {
    "run": "run a next-best-view mission: robot, object, planner, budget",
    "view": "show a run, or a planner comparison, in 3D in the browser",
    "fit": "fit a radiance field to a run's images on the CPU, score held-out views",
    "data": "render the multi-view training and test data",
    "train": "train the uncertainty renderer",
    "eval": "the paper's experiments: calibration, planners",
    "demo": "run one of the numbered examples",
}
"""command -> one-line help; the command is ``arm_nbv.commands.<command>``."""


def _silence_native_exit_noise() -> None:
    """nanobind (OMPL, Ruckig) reports 'leaked' objects on stderr at interpreter exit.

    They are module-level singletons, not real leaks; the CLI closes stderr's file
    descriptor just before exit so that its output stays clean.
    """
    def _close():
        try:
            sys.stderr.flush()
            sys.stdout.flush()
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, 2)
        except OSError:
            pass

    atexit.register(_close)


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The full parser; only the sub-command named in ``argv`` imports its module
    (so that ``arm-nbv run`` does not import the training code, and ``--help`` is quick).
    ``argv=None`` loads every sub-command's arguments."""
    words = None if argv is None else [a for a in argv if not a.startswith("-")]

    def wanted(*names: str) -> bool:
        return words is None or (len(words) >= len(names) and tuple(words[: len(names)]) == names)

    parser = argparse.ArgumentParser(prog="arm-nbv", description=__doc__.splitlines()[0])
    parser.add_argument("-v", "--verbose", action="count", default=0, help="log more (-v info, -vv debug)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, help_text in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        module = f"arm_nbv.commands.{name}"
        p.set_defaults(_module=module)
        if wanted(name):
            _add_module_arguments(p, module)
    bench = sub.add_parser("bench", help="speed benchmarks (table, then a last-line JSON object)")
    bench_sub = bench.add_subparsers(dest="bench", metavar="NAME", required=True)
    for name, help_text in BENCHES.items():
        p = bench_sub.add_parser(name, help=help_text, description=help_text)
        module = f"arm_nbv.commands.bench.{name}"
        p.set_defaults(_module=module)
        if wanted("bench", name):
            _add_module_arguments(p, module)
    return parser


def _add_module_arguments(parser: argparse.ArgumentParser, module: str) -> None:
    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as exc:
        if exc.name != module:
            raise
        parser.set_defaults(_missing=True)
        return
    mod.add_arguments(parser)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    logging.basicConfig(level=[logging.WARNING, logging.INFO, logging.DEBUG][min(args.verbose, 2)],
                        format="%(levelname)s %(name)s: %(message)s")
    if getattr(args, "_missing", False):
        parser.error(f"'{args.command}' is not available in this build")
    _silence_native_exit_noise()
    from .sim import import_pybullet_quietly  # imports pybullet: after parsing, so --help stays light

    import_pybullet_quietly()  # pybullet's import banner is not arm-nbv's output
    return run_command(importlib.import_module(args._module).main, args)


if __name__ == "__main__":
    sys.exit(main())
