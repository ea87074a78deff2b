"""The benchmark's figures: error against connectivity, top-down views of typical groups, what the
matches said about each pair (with the geometric solver)."""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from benchmarks.records import METHOD_LABELS, METHODS, connectivity_bucket
from benchmarks.zind_eval import GroupResult

__all__ = ["QUALITATIVE_PER_SIZE", "FIGURE_DPI", "plot_error_vs_connectivity", "plot_group", "plot_pair_evidence",
           "typical_groups", "unique_pair_evidence", "write_figures"]

#: Top-down figures: this many typical groups per size.
QUALITATIVE_PER_SIZE = 1
FIGURE_DPI = 100


def plot_error_vs_connectivity(records: Sequence[dict], path: Path) -> Path:
    """Mean ARE (top) and ATE (bottom) against connectivity %, one column per group size and
    one line per method (the paper's supplementary Figure 1)."""
    from matplotlib.figure import Figure

    from graph_covis_pyg.plotting import save_figure

    sizes = sorted({r["size"] for r in records})
    fig = Figure(figsize=(4.0 * len(sizes), 6.5), layout="constrained")
    axes = fig.subplots(2, len(sizes), squeeze=False)
    for col, n in enumerate(sizes):
        for m in METHODS:
            cells: dict[int, list[dict]] = {}
            for r in records:
                if r["size"] == n and r["method"] == m:
                    cells.setdefault(connectivity_bucket(n, r["connectivity_percent"])[0], []).append(r)
            if not cells:
                continue
            pairs = n * (n - 1) // 2
            x = [100.0 * k / pairs for k in sorted(cells)]
            for row, metric in enumerate(("are_deg", "ate_m")):
                y = [np.mean(np.concatenate([r[metric] for r in cells[k]])) for k in sorted(cells)]
                axes[row, col].plot(x, y, marker="o", label=METHOD_LABELS[m])
        for ax in axes[:, col]:
            ax.set_xlim(-5, 105)
        axes[0, col].set_title(f"groups of {n}")
        axes[0, col].set_ylabel("mean ARE (°)")
        axes[1, col].set_ylabel("mean ATE (m)")
        for row in range(2):
            axes[row, col].set_xlabel("connectivity (% of pairs co-visible)")
            axes[row, col].grid(True, linewidth=0.3, alpha=0.5)
        axes[0, col].legend(fontsize="small")
    return save_figure(fig, path, dpi=FIGURE_DPI)


def plot_group(res: GroupResult, path: Path, title: str = "") -> Path:
    """Top-down view of one group: CoVisPose + Greedy, + PGO, Graph-CoVis (each aligned onto the
    truth) and the ground truth, with their floor-wall boundaries (the paper's Figure 4)."""
    from graph_covis_pyg.geometry.alignment import align_poses
    from graph_covis_pyg.plotting import new_figure, plot_group_topdown, save_figure

    methods = [m for m in METHODS if m in res.predictions]
    fig, axes = new_figure(len(methods) + 1, size=4.5)
    for ax, m in zip(axes, methods):
        pred = res.predictions[m]
        ate, are = res.errors[m]
        plot_group_topdown(
            ax, align_poses(pred.poses, res.world_pose), pred.boundary, camera_height=res.camera_height,
            origin=pred.origin, title=f"{METHOD_LABELS[m]}\nATE {ate.mean():.3f} m, ARE {are.mean():.2f}°",
        )
    plot_group_topdown(axes[-1], res.world_pose, res.boundary, camera_height=res.camera_height,
                       origin=res.predictions["graphcovis"].origin, title="ground truth")
    if title:
        fig.suptitle(title)
    return save_figure(fig, path, dpi=FIGURE_DPI)


def unique_pair_evidence(records: Sequence[dict]) -> np.ndarray:
    """``[P, 4]`` (inliers, margin, right, baseline m) of every pair of panoramas that the
    geometric records' ``pair_evidence`` holds (:func:`benchmarks.records.pair_evidence_rows`),
    each pair of a space once however many groups share it."""
    pairs: dict[tuple, list[float]] = {}
    for r in (r for r in records if r["method"] == "geometric"):
        for i, j, inliers, margin, right, baseline in r.get("pair_evidence", []):
            key = (r["space_id"], *sorted((r["pano_ids"][int(i)], r["pano_ids"][int(j)])))
            pairs.setdefault(key, [inliers, margin, right, baseline])
    return np.array(list(pairs.values()), dtype=np.float64).reshape(-1, 4)


def plot_pair_evidence(records: Sequence[dict], path: Path) -> Path | None:
    """What the matches said about every matched pair of panoramas (each pair once): the votes
    of its best Manhattan hypothesis (its inliers near the horizon,
    :attr:`~graph_covis_pyg.posegraph.geometric.PairEvidence.votes`) against the pair's true
    baseline, right hypotheses (within 2° of the true relative yaw) and wrong ones apart, hollow
    where the margin over the runner-up is below the geometric solver's, grey below its fewest
    inliers (the dashed line). ``None`` (nothing written) without geometric records that carry ``pair_evidence``."""
    from matplotlib.figure import Figure

    from graph_covis_pyg.plotting import save_figure
    from graph_covis_pyg.posegraph.geometric import DEFAULT_GEOMETRIC

    v = unique_pair_evidence(records)
    if not len(v):
        return None
    fig = Figure(figsize=(6.5, 4.5), layout="constrained")
    ax = fig.subplots()
    p = DEFAULT_GEOMETRIC
    strong, confident = v[:, 0] >= p.min_inliers, v[:, 1] >= p.min_margin
    classes = [(strong & (v[:, 2] == 1), "tab:green", "right hypothesis"),
               (strong & (v[:, 2] == 0), "tab:red", "wrong hypothesis")]
    for sel_class, colour, name in classes:
        for conf in (True, False):
            sel = sel_class & (confident == conf)
            ax.scatter(v[sel, 3], v[sel, 0], s=28, edgecolors=colour, facecolors=colour if conf else "none",
                       linewidths=1.2, label=f"{name}, margin {'≥' if conf else '<'} {p.min_margin} ({int(sel.sum())})")
    weak = ~strong
    ax.scatter(v[weak, 3], np.maximum(v[weak, 0], 0.5), s=22, color="0.6",
               label=f"fewer than {p.min_inliers} votes ({int(weak.sum())})")
    ax.axhline(p.min_inliers, color="0.4", linestyle="--", linewidth=0.8)
    ax.set_yscale("log")
    ax.set_xlabel("true baseline (m)")
    ax.set_ylabel(f"votes of the best hypothesis: inliers within {p.vote_max_elevation_deg:g}° "
                  "of the horizon (0 at 0.5)", fontsize="small")
    ax.set_title(f"What the matches said about {len(v)} pairs")
    ax.grid(True, linewidth=0.3, alpha=0.5)
    ax.legend(fontsize="small")
    return save_figure(fig, path, dpi=FIGURE_DPI)


def typical_groups(results: Sequence[GroupResult], per_size: int = QUALITATIVE_PER_SIZE) -> list[GroupResult]:
    """Per group size, the ``per_size`` groups with the median Graph-CoVis mean ATE (typical,
    neither best nor worst, as the paper's examples)."""
    out = []
    for n in sorted({len(r.pano_ids) for r in results}):
        of_n = sorted((r for r in results if len(r.pano_ids) == n), key=lambda r: r.errors["graphcovis"][0].mean())
        mid = len(of_n) // 2
        lo = max(0, mid - per_size // 2)
        out.extend(of_n[lo : lo + per_size])
    return out


def write_figures(records: Sequence[dict], results: Sequence[GroupResult], folder: Path) -> list[str]:
    """Every figure of a run under ``folder`` (``figures/...``); returns their paths relative to it."""
    figures = ["figures/error_vs_connectivity.png"]
    (folder / "figures").mkdir()
    plot_error_vs_connectivity(records, folder / figures[0])
    if plot_pair_evidence(records, folder / "figures/pair_evidence.png") is not None:
        figures.append("figures/pair_evidence.png")
    rank: dict[int, int] = {}
    for res in typical_groups(results):
        n = len(res.pano_ids)
        rank[n] = rank.get(n, 0) + 1
        # Named by size and rank, not group index, so a rerun replaces the earlier figures.
        name = f"figures/typical_group_size{n}" + (f"_{rank[n]}" if QUALITATIVE_PER_SIZE > 1 else "") + ".png"
        plot_group(res, folder / name, f"group {res.index}, {res.space_id}: {n} panoramas")
        figures.append(name)
    return figures
