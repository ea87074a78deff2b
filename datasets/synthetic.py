r"""Command line: write synthetic homes in ZInD's on-disk format.

    python -m datasets.synthetic --out DIR --homes N --seed S [--width 512] [--workers K]
                                 [--partition-homes M] [--overwrite] [--stats]

Writes ``DIR/0000 ... DIR/<N-1>`` (``zind_data.json`` + ``panos/*.jpg``) and
``DIR/zind_partition.json``; deterministic for a given seed, whatever ``--workers``.
``--partition-homes M`` keeps the val and test homes of the ``M``-home dataset of the same seed
and puts every home after the first ``M`` in train (more training homes, same evaluation).

The implementation is :mod:`graph_covis_pyg.synthetic` (the benchmark and the tests import
it). This repo-root ``datasets/`` folder holds command-line entry points only: installed as a
top-level ``datasets`` package it would shadow HuggingFace ``datasets``.
"""
from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import NoReturn


class _OneLineParser(argparse.ArgumentParser):
    """Argparse that reports a bad argument in one line on stderr (exit code 2)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")


def _parser() -> argparse.ArgumentParser:
    p = _OneLineParser(
        prog="python -m datasets.synthetic",
        description="Write procedurally generated homes as ZInD tours with ray-cast panoramas.",
    )
    p.add_argument("--out", required=True, help="dataset folder (must be empty unless --overwrite)")
    p.add_argument("--homes", type=int, required=True, help="number of homes (tours)")
    p.add_argument("--seed", type=int, required=True, help="dataset seed (integer >= 0)")
    p.add_argument(
        "--width", type=int, default=512, help="panorama width in pixels, even (default: 512)"
    )
    p.add_argument("--workers", type=int, default=1, help="worker processes (default: 1)")
    p.add_argument(
        "--partition-homes", type=int, default=None, metavar="M",
        help="draw val/test from the first M homes, as an M-home dataset does; later homes go to "
             "train (default: all homes)",
    )
    p.add_argument(
        "--splits", nargs="+", choices=("train", "val", "test"), default=None,
        help="write only these splits' homes, e.g. --splits val (default: all)",
    )
    p.add_argument(
        "--overwrite", action="store_true", help="replace the generator's earlier output in --out"
    )
    p.add_argument(
        "--stats", action="store_true", help="print group-size and co-visibility statistics"
    )
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit code (2 on bad arguments)."""
    parser = _parser()
    args = parser.parse_args(argv)
    from graph_covis_pyg.synthetic import dataset_stats, format_stats, generate_dataset

    try:
        out = generate_dataset(
            args.out,
            args.homes,
            args.seed,
            width=args.width,
            workers=args.workers,
            overwrite=args.overwrite,
            partition_homes=args.partition_homes,
            splits=args.splits,
        )
    except (ValueError, FileExistsError) as exc:
        parser.error(str(exc))
    print(f"wrote {args.homes} homes{' (' + ', '.join(args.splits) + ' only)' if args.splits else ''} to {out}", file=sys.stderr)
    if args.stats:
        print(format_stats(dataset_stats(out)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
