"""``arm-nbv data``: render the multi-view training and test data (:mod:`arm_nbv.data`)."""

from __future__ import annotations

import argparse

from ..data import DataOptions, object_list, render_dataset
from ..errors import ArmNbvError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, help="output folder (one sub-folder per split and object)")
    parser.add_argument("--objects", default="train",
                        help="train (random 000-899 + extra meshes), test (900-999), all, or indices/ranges "
                             "of random_urdfs and 'extra', e.g. 0-499,extra or 900-919,950 (default: train)")
    parser.add_argument("--limit", type=int, default=None, help="render only the first N objects of the list")
    parser.add_argument("--views", type=int, default=50, help="views per object (default: 50)")
    parser.add_argument("--size", type=int, default=200,
                        help="stored image size [px]; rendered at the camera's and area-downsampled (default: 200)")
    parser.add_argument("--seed", type=int, default=0, help="seed of every random choice (default: 0)")


def main(args: argparse.Namespace) -> int:
    if args.views < 1 or args.size < 8:
        raise ArmNbvError(f"need --views ≥ 1 and --size ≥ 8, got {args.views} and {args.size}")
    entries = object_list(args.objects)
    if args.limit is not None:
        entries = entries[: args.limit]
    opts = DataOptions(views=args.views, size=args.size)
    done = render_dataset(args.out, entries, seed=args.seed, opts=opts)
    print(f"{len(done)} of {len(entries)} objects rendered in {args.out}"
          + ("" if len(done) == len(entries) else " (the others were skipped: see the warnings)"))
    return 0 if done else 1
