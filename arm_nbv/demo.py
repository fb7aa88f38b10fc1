"""``arm-nbv demo N [ARGS...]``: run the numbered example script N of ``examples/``.

The examples are short, self-contained scripts (the same ones the tests run at tiny
settings); ``ARGS`` are passed on to the script, e.g. ``arm-nbv demo 2 --budget 6``.
They are looked up in the source checkout's ``examples/`` folder, or in the copy installed
with the package.
"""

from __future__ import annotations

import argparse
import runpy
import sys
from pathlib import Path

from .errors import ArmNbvError, UnknownNameError

_PACKAGE_DIR = Path(__file__).resolve().parent


def examples_dir() -> Path:
    """The folder of the numbered examples."""
    for candidate in (_PACKAGE_DIR.parent / "examples", _PACKAGE_DIR / "examples"):
        if candidate.is_dir() and any(candidate.glob("[0-9][0-9]_*.py")):
            return candidate
    raise ArmNbvError(f"the examples are missing: looked in {_PACKAGE_DIR.parent / 'examples'} and "
                      f"{_PACKAGE_DIR / 'examples'}; run from a source checkout or reinstall the package")


def known_examples() -> dict[int, Path]:
    """Example number → script."""
    return {int(p.name[:2]): p for p in sorted(examples_dir().glob("[0-9][0-9]_*.py"))}


def _first_line(path: Path) -> str:
    text = path.read_text()
    start = text.find('"""')
    return text[start + 3:].splitlines()[0].strip() if start >= 0 else ""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    try:
        listing = "\n".join(f"  {n}  {p.name}: {_first_line(p)}" for n, p in known_examples().items())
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
