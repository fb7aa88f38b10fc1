"""``arm-nbv bench render``: the benchmark of :mod:`arm_nbv.bench.render`, its flags made from its
``Settings`` (``--backends`` by hand: bare, it names every installed backend)."""

from __future__ import annotations

import argparse

from ...bench import render as bench
from .._common import print_report
from .._flags import DataclassFlags

SETTINGS = DataclassFlags(bench.Settings, exclude=("backends",), config_flag=None)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    SETTINGS.add_to(parser)
    parser.add_argument("--backends", nargs="?", const="installed", default=None, metavar="LIST",
                        help="time these backends side by side (comma-separated; bare: every installed one) "
                             "against eager")


def main(args: argparse.Namespace) -> int:
    return print_report(bench.run(SETTINGS.build(args, backends=args.backends)))
