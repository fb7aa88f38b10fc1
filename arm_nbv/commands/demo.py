"""``arm-nbv demo N [ARGS...]``: run the numbered example script N of ``examples/``
(:mod:`arm_nbv.demo`); ``ARGS`` are passed on to the script, e.g. ``arm-nbv demo 2 --budget 6``.
"""

from __future__ import annotations

import argparse
import runpy

from ..demo import first_line, known_examples
from ..errors import ArmNbvError, UnknownNameError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    try:
        listing = "\n".join(f"  {n}  {p.name}: {first_line(p)}" for n, p in known_examples().items())
    except ArmNbvError:
        listing = "  (no examples found)"
    parser.epilog = "examples:\n" + listing
    parser.add_argument("number", type=int, help="example number (see below)")
    parser.add_argument("args", nargs=argparse.REMAINDER, help="arguments for the example (see its --help)")


def main(args: argparse.Namespace) -> int:
    examples = known_examples()
    if args.number not in examples:
        raise UnknownNameError("example", str(args.number), [str(n) for n in examples],
                               "run 'arm-nbv demo --help' for the list")
    path = examples[args.number]
    namespace = runpy.run_path(str(path), run_name="arm_nbv_example")
    return int(namespace["main"](list(args.args)) or 0)
