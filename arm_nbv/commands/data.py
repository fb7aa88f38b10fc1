"""``arm-nbv data``: render the multi-view training and test data (:func:`arm_nbv.data.render_dataset`).

How each object is rendered is the fields of :class:`~arm_nbv.data.DataOptions`, one flag
each, from ``--config FILE.yaml`` or the defaults where no flag is given.
"""

from __future__ import annotations

import argparse

from ..data import DataOptions, object_list, render_dataset
from ..errors import ArmNbvError
from ._flags import DataclassFlags

OPTIONS = DataclassFlags(DataOptions)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, help="output folder (one sub-folder per split and object)")
    parser.add_argument("--objects", default="train",
                        help="train (random 000-899 + extra meshes), test (900-999), all, or indices/ranges "
                             "of random_urdfs and 'extra', e.g. 0-499,extra or 900-919,950 (default: train)")
    parser.add_argument("--limit", type=int, default=None, help="render only the first N objects of the list")
    parser.add_argument("--seed", type=int, default=0, help="seed of every random choice (default: 0)")
    OPTIONS.add_to(parser.add_argument_group("rendering (DataOptions)"))


def main(args: argparse.Namespace) -> int:
    opts = OPTIONS.build(args)
    if opts.views < 1 or opts.size < 8:
        raise ArmNbvError(f"need --views ≥ 1 and --size ≥ 8, got {opts.views} and {opts.size}")
    entries = object_list(args.objects)
    if args.limit is not None:
        entries = entries[: args.limit]
    done = render_dataset(args.out, entries, seed=args.seed, opts=opts)
    print(f"{len(done)} of {len(entries)} objects rendered in {args.out}"
          + ("" if len(done) == len(entries) else " (the others were skipped: see the warnings)"))
    return 0 if done else 1
