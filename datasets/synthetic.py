r"""Command line: write synthetic homes in ZInD's on-disk format.

    python -m datasets.synthetic --out DIR --homes N --seed S [--width 512] [--workers K]
                                 [--partition-homes M] [--style {basic,real}] [--overwrite]
                                 [--stats]

Writes ``DIR/0000 ... DIR/<N-1>`` (``zind_data.json`` + ``panos/*.jpg``) and
``DIR/zind_partition.json``; deterministic for a given seed, whatever ``--workers``.
``--partition-homes M`` keeps the val and test homes of the ``M``-home dataset of the same seed
and puts every home after the first ``M`` in train (more training homes, same evaluation).
``--style real`` renders the same homes (same labels) in a look closer to real captures: plain
painted walls, carpet / wood / tile floors, shading, open doorways, kitchen cabinets, the
camera's tripod and camera effects (:mod:`graph_covis_pyg.synthetic.materials`).

The implementation is :mod:`graph_covis_pyg.synthetic` (the benchmark and the tests import
it). This repo-root ``datasets/`` folder holds command-line entry points only: installed as a
top-level ``datasets`` package it would shadow HuggingFace ``datasets``.
"""
from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import NoReturn

from graph_covis_pyg._warnings import quiet_upstream_warnings
from graph_covis_pyg.cli_types import int_at_least, int_in_range, positive_int


#: Widest panorama the command renders: 4096 px (4096x2048), twice ZInD's 2048 and four times the
#: widest input any model preset reads (1024). Rendering holds about 130 bytes per pixel per worker
#: (measured: 1.2 GB peak at 4096, 0.37 GB at 2048); 100000 px would need some 650 GB.
MAX_WIDTH = 4096
_WIDTH_CAP_WHY = "rendering needs about 130 bytes per pixel per worker: 1.2 GB at 4096 px"


class _OneLineParser(argparse.ArgumentParser):
    """Argparse that reports a bad argument in one line on stderr (exit code 2)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")


def _parser() -> argparse.ArgumentParser:
    from graph_covis_pyg import __version__

    p = _OneLineParser(
        prog="python -m datasets.synthetic",
        description="Write procedurally generated homes as ZInD tours with ray-cast panoramas.",
    )
    p.add_argument("--version", action="version", version=f"%(prog)s (graph-covis-pyg {__version__})")
    p.add_argument("--out", required=True, help="dataset folder (must be empty unless --overwrite)")
    p.add_argument("--homes", type=positive_int, required=True, metavar="N", help="number of homes (tours)")
    p.add_argument("--seed", type=int_at_least(0), required=True, metavar="S", help="dataset seed (integer >= 0)")
    p.add_argument(
        "--width", type=int_in_range(8, MAX_WIDTH, even=True, why=_WIDTH_CAP_WHY), default=512, metavar="PX",
        help=f"panorama width in pixels, even, 8 to {MAX_WIDTH} (default: 512)",
    )
    p.add_argument("--workers", type=positive_int, default=1, metavar="K", help="worker processes (default: 1)")
    p.add_argument(
        "--partition-homes", type=positive_int, default=None, metavar="M",
        help="draw val/test from the first M homes, as an M-home dataset does; later homes go to "
             "train (default: all homes)",
    )
    p.add_argument(
        "--splits", nargs="+", choices=("train", "val", "test"), default=None,
        help="write only these splits' homes, e.g. --splits val (default: all)",
    )
    p.add_argument(
        "--style", choices=("basic", "real"), default="basic",
        help="render style: basic (varied wallpapers, the default benchmark's) or real (plain "
             "paint, real floors, shading, tripod and camera effects; same homes and labels)",
    )
    p.add_argument(
        "--overwrite", action="store_true", help="replace the generator's earlier output in --out"
    )
    p.add_argument(
        "--stats", action="store_true", help="print group-size and co-visibility statistics"
    )
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit code (2 on bad arguments, 130 after Ctrl-C with one line)."""
    try:
        return _main(argv)
    except KeyboardInterrupt:
        print("python -m datasets.synthetic: interrupted", file=sys.stderr)
        return 130


def _main(argv: Sequence[str] | None) -> int:
    quiet_upstream_warnings()
    parser = _parser()
    args = parser.parse_args(argv)
    if args.partition_homes is not None and args.partition_homes > args.homes:
        parser.error(f"--partition-homes {args.partition_homes} must be <= --homes {args.homes}")
    from graph_covis_pyg.errors import UsageError
    from graph_covis_pyg.io import check_output_path

    try:
        check_output_path(args.out, what="--out", folder=True)  # writable, before any home is rendered
    except UsageError as exc:
        parser.error(str(exc))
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
            style=args.style,
        )
    except (ValueError, FileExistsError) as exc:
        parser.error(str(exc))
    print(f"wrote {args.homes} homes{' (' + ', '.join(args.splits) + ' only)' if args.splits else ''} to {out}", file=sys.stderr)
    if args.stats:
        print(format_stats(dataset_stats(out)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
