"""``python -m benchmarks.compare BEFORE AFTER``: two benchmark runs on the same groups, method by method.

Each of ``BEFORE`` and ``AFTER`` is the ``--out`` folder of a ``python -m benchmarks.zind`` run (or
its ``results.json``), for example the shipped checkpoints and a candidate pair given with
``--checkpoint-dir``, both on ``--split val``. It prints every method's ``AFTER`` minus ``BEFORE``
per group size, ARE/ATE mean and median, with a bootstrap interval over homes
(:func:`benchmarks.differences.compare_runs`): the figures to decide whether a new pair of weights is
better than the one it would replace, and by more than the groups' noise. The baselines' rows
matter as well: a new CoVisPose lifts Greedy and PGO too.

The two runs must have evaluated the same data (``config.data_description`` and
``config.groups_by_size``) and the same groups; otherwise it stops with a message naming the field
or the group.

Example::

    python -m benchmarks.zind --seed 1 --homes 2400 --split val --groups-per-size 300 --out runs/val-shipped
    python -m benchmarks.zind --seed 1 --homes 2400 --split val --groups-per-size 300 \\
        --checkpoint-dir my-pair --out runs/val-my-pair
    python -m benchmarks.compare runs/val-shipped runs/val-my-pair
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any, Sequence

from benchmarks.differences import BOOTSTRAP_LEVEL, BOOTSTRAP_RESAMPLES, compare_runs, format_differences

#: ``results.json["config"]`` fields that must agree between the compared runs.
SAME_DATA_FIELDS = ("data_description", "groups_by_size")


def load_results(path: str | Path) -> tuple[Path, dict[str, Any]]:
    """``(results.json path, its contents)`` of a benchmark run folder or results file.

    Raises:
        FileNotFoundError: no ``results.json`` there.
        ValueError: the file has no ``records`` or ``config`` (the message names the file).
    """
    p = Path(path)
    if p.is_dir():
        p = p / "results.json"
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no benchmark results (the --out folder of python -m benchmarks.zind holds results.json)")
    d = json.loads(p.read_text())
    for key in ("records", "config"):
        if key not in d:
            raise ValueError(f"{p}: field '{key}' missing; is this a python -m benchmarks.zind results.json?")
    return p, d


def check_same_data(before: tuple[Path, dict[str, Any]], after: tuple[Path, dict[str, Any]]) -> None:
    """Raise ``ValueError`` naming the field where the two runs' data differ
    (:data:`SAME_DATA_FIELDS`)."""
    for f in SAME_DATA_FIELDS:
        a, b = before[1]["config"].get(f), after[1]["config"].get(f)
        if a != b:
            raise ValueError(f"the runs evaluated different data: config.{f} is {a!r} in {before[0]} "
                             f"and {b!r} in {after[0]}")


def _checkpoints(d: dict[str, Any]) -> str:
    ck = d["config"].get("checkpoints") or {}
    return ", ".join(f"{kind} {v.get('path', '?')} (sha256 {str(v.get('sha256', '?'))[:12]})" for kind, v in ck.items())


def _level(text: str) -> float:
    """``type=`` of ``--level``: a probability strictly between 0 and 1."""
    try:
        level = float(text)
    except ValueError:
        level = float("nan")
    if not 0 < level < 1:
        raise argparse.ArgumentTypeError(f"expected a number between 0 and 1 such as 0.95, got {text!r}")
    return level


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point; returns the exit code (bad arguments or runs: ``SystemExit(2)``)."""
    from graph_covis_pyg.cli_types import positive_int

    ap = argparse.ArgumentParser(prog="python -m benchmarks.compare", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("before", help="run folder (or results.json) of the reference run, e.g. the shipped weights")
    ap.add_argument("after", help="run folder (or results.json) of the run compared with it")
    ap.add_argument("--names", nargs=2, metavar=("BEFORE", "AFTER"), default=("before", "after"),
                    help="names of the two runs in the table (default: before after)")
    ap.add_argument("--resamples", type=positive_int, default=BOOTSTRAP_RESAMPLES, help="bootstrap resamples (default %(default)s)")
    ap.add_argument("--level", type=_level, default=BOOTSTRAP_LEVEL, help="interval level (default %(default)s)")
    ap.add_argument("--seed", type=int, default=0, help="seeds the resampling (default %(default)s)")
    ap.add_argument("--markdown", action="store_true", help="print a markdown table")
    args = ap.parse_args(argv)
    try:
        before, after = load_results(args.before), load_results(args.after)
        check_same_data(before, after)
        rows = compare_runs(before[1]["records"], after[1]["records"], args.resamples, args.level, args.seed)
    except (OSError, ValueError) as e:
        ap.exit(2, f"{ap.prog}: error: {e}\n")
    print(f"data: {before[1]['config'].get('data_description', '?')}")
    for name, (path, d) in zip(args.names, (before, after)):
        print(f"{name}: {path}: {_checkpoints(d)}")
    print(format_differences(rows, markdown=args.markdown, runs=tuple(args.names)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
