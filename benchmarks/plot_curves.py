"""Learning curves of training runs: validation rotation / position error against CPU-hours.

    python -m benchmarks.plot_curves RUN_DIR [RUN_DIR ...] --out curves.png
    python -m benchmarks.plot_curves COVISPOSE_RUN GRAPHCOVIS_RUN --chain --out stages.png

Each run is a run folder with the ``metrics.csv`` that ``graph-covis train`` writes, or the
``.json`` metadata of an exported checkpoint (its ``history``: the same rows), so the shipped
weights' curves can be drawn without their run folders; the legend uses the folder or file
names. ``--chain`` is for stages that start from the previous run (Graph-CoVis ``--init-from``
a CoVisPose or an earlier Graph-CoVis run): each run's CPU-hours start where the previous run's
last epoch ended, so the x axis is the total compute spent.
"""
from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

from graph_covis_pyg.plotting import new_figure, save_figure

PANELS = (("val_rot_err_mean_deg", "val_rot_err_median_deg", "rotation error (°)"),
          ("val_pos_err_mean_m", "val_pos_err_median_m", "position error (m)"),
          ("val_corr_deg", None, "correspondence error (°)"))


def read_metrics(run: Path) -> list[dict[str, float]]:
    """Per-epoch rows of ``run/metrics.csv``, or of the ``history`` of checkpoint metadata ``run.json``."""
    if run.suffix == ".json":
        rows = json.loads(run.read_text())["history"]
        return [{k: float(v) for k, v in row.items() if isinstance(v, (int, float))} for row in rows]
    with open(run / "metrics.csv") as f:
        return [{k: float(v) for k, v in row.items() if v not in ("", None)} for row in csv.DictReader(f)]


def _readable(run: Path) -> bool:
    if run.suffix == ".json":
        try:
            return run.is_file() and isinstance(json.loads(run.read_text()).get("history"), list)
        except (OSError, ValueError):
            return False
    return (run / "metrics.csv").is_file()


def _name(run: Path) -> str:
    return run.stem if run.suffix == ".json" else run.name


def plot_runs(runs: list[Path], out: Path, chain: bool = False) -> Path:
    """One panel per :data:`PANELS` entry, a line per run (mean solid, median dashed)."""
    fig, axes = new_figure(ncols=len(PANELS), size=4.5)
    offset = 0.0
    for run in runs:
        rows = read_metrics(run)
        x = [offset + r["cpu_hours"] for r in rows]
        if chain:
            offset = x[-1]
        for ax, (mean_key, median_key, label) in zip(axes, PANELS):
            line, = ax.plot(x, [r[mean_key] for r in rows], label=f"{_name(run)} (mean)")
            if median_key:
                ax.plot(x, [r[median_key] for r in rows], linestyle="--", color=line.get_color(),
                        label=f"{_name(run)} (median)")
            ax.set_xlabel("CPU-hours" + (" (stages chained)" if chain else ""))
            ax.set_ylabel(label)
            ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle("validation, CoVisPose pairs / Graph-CoVis groups")
    return save_figure(fig, out)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.plot_curves", description=__doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="+", type=Path, help="run folders or exported checkpoints' .json metadata")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--chain", action="store_true",
                   help="each run continues the previous one: offset its CPU-hours by the previous run's total")
    args = p.parse_args(argv)
    missing = [str(r) for r in args.runs if not _readable(r)]
    if missing:
        print(f"plot_curves: error: no metrics.csv in, or not checkpoint metadata with a history: "
              f"{', '.join(missing)}", file=sys.stderr)
        return 2
    print(plot_runs(args.runs, args.out, chain=args.chain))
    return 0


if __name__ == "__main__":
    sys.exit(main())
