"""Learning curves of training runs: validation rotation / position error against CPU-hours.

    python -m benchmarks.plot_curves RUN_DIR [RUN_DIR ...] --out curves.png
    python -m benchmarks.plot_curves COVISPOSE_RUN GRAPHCOVIS_RUN --chain --out stages.png

Each run folder holds the ``metrics.csv`` that ``graph-covis train`` writes; the legend uses
the folder names. ``--chain`` is for stages that start from the previous run (Graph-CoVis
``--init-from`` a CoVisPose run): each run's CPU-hours start where the previous run's last
epoch ended, so the x axis is the total compute spent.
"""
from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

from graph_covis_pyg.plotting import new_figure, save_figure

PANELS = (("val_rot_err_mean_deg", "val_rot_err_median_deg", "rotation error (°)"),
          ("val_pos_err_mean_m", "val_pos_err_median_m", "position error (m)"),
          ("val_corr_deg", None, "correspondence error (°)"))


def read_metrics(run: Path) -> list[dict[str, float]]:
    """Rows of ``run/metrics.csv`` as floats."""
    with open(run / "metrics.csv") as f:
        return [{k: float(v) for k, v in row.items() if v not in ("", None)} for row in csv.DictReader(f)]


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
            line, = ax.plot(x, [r[mean_key] for r in rows], label=f"{run.name} (mean)")
            if median_key:
                ax.plot(x, [r[median_key] for r in rows], linestyle="--", color=line.get_color(),
                        label=f"{run.name} (median)")
            ax.set_xlabel("CPU-hours" + (" (stages chained)" if chain else ""))
            ax.set_ylabel(label)
            ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle("validation, CoVisPose pairs / Graph-CoVis groups")
    return save_figure(fig, out)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.plot_curves", description=__doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="+", type=Path)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--chain", action="store_true",
                   help="each run continues the previous one: offset its CPU-hours by the previous run's total")
    args = p.parse_args(argv)
    missing = [str(r) for r in args.runs if not (r / "metrics.csv").is_file()]
    if missing:
        print(f"plot_curves: error: no metrics.csv in {', '.join(missing)}", file=sys.stderr)
        return 2
    print(plot_runs(args.runs, args.out, chain=args.chain))
    return 0


if __name__ == "__main__":
    sys.exit(main())
