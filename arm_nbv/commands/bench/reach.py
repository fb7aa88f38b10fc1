"""``arm-nbv bench reach``: the benchmark of :mod:`arm_nbv.bench.reach`, its flags made from its
``Settings``."""

from __future__ import annotations

import argparse

from ...bench import reach as bench
from .._common import print_report
from .._flags import DataclassFlags

SETTINGS = DataclassFlags(bench.Settings, config_flag=None)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    SETTINGS.add_to(parser)


def main(args: argparse.Namespace) -> int:
    return print_report(bench.run(SETTINGS.build(args)))
