r"""How well line segments give each panorama's yaw modulo 90°, at the resolutions that matter.

For every pair of panoramas of one space, the error of the relative Manhattan yaw against the
truth, modulo 90°: ``wrap90((m_i - m_j) - (psi_i - psi_j))`` (:mod:`graph_covis_pyg.geometry.manhattan`).
Two views of it:

- **all pairs**: every pair, answered or not (a panorama with no horizontal line counts as wrong);
- **flagged pairs**: the pairs whose two panoramas pass the confidence thresholds
  (``is_manhattan``), those the ``auto`` snap uses, and the share of panoramas flagged.

It reads real ZInD (default: the public sample tour beside the repository, each image resized to
every ``--widths`` value no wider than itself) with the default settings (views of 512 px, for
photographs) and the benchmark's synthetic test homes (``--synthetic-widths``, both render
styles; rendered into ``benchmarks/data`` as ``python -m benchmarks.zind`` does; ``--split val``
for the val homes) with :data:`~graph_covis_pyg.geometry.manhattan.RENDER_PARAMS` (views at the
render's own pixel density); ``--view-size`` sets one view size for all. Synthetic spaces with a wall off the room's two axes
(chamfered or angled walls) are reported apart from the axis-aligned ones. The per-panorama cost is
the wall time of :func:`~graph_covis_pyg.geometry.manhattan.manhattan_yaw` on one core.

Usage::

    python -m benchmarks.manhattan                        # sample tour + synthetic test homes
    python -m benchmarks.manhattan --synthetic-widths ""  # the sample tour only
    python -m benchmarks.manhattan --split val --view-size 512 --widths ""   # val homes, 512 px views

prints one table and writes ``--out`` (default ``benchmarks/manhattan_results/manhattan.json``).
The thresholds of :class:`~graph_covis_pyg.geometry.manhattan.ManhattanParams` were set on
synthetic homes; the sample tour only checks them.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from benchmarks.zind_inputs import (DEFAULT_DATA_DIR, DEFAULT_HOMES, DEFAULT_SEED, SPLITS, STYLES, load_eval_spaces,
                                    prepare_synthetic)
from graph_covis_pyg.cli_types import positive_int
from graph_covis_pyg.geometry.manhattan import RENDER_PARAMS, ManhattanParams, mean_mod90, wrap_mod90
from graph_covis_pyg.io import atomic_write_json
from graph_covis_pyg.testing import zind_sample_root

__all__ = ["pair_errors", "is_axis_aligned", "evaluate_spaces", "main"]

#: Error bounds (degrees) of the reported shares.
WITHIN = (1.0, 2.0, 5.0)


def pair_errors(manhattan: Sequence[Any], true_yaws: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Relative-yaw errors modulo 90° of every pair of one space.

    Args:
        manhattan: one :class:`~graph_covis_pyg.geometry.manhattan.ManhattanYaw` per panorama.
        true_yaws: ``[N]`` true yaws, radians, any common frame.

    Returns:
        ``(errors [P], flagged [P])``: ``|wrap90((m_i - m_j) - (psi_i - psi_j))|`` in degrees
        (``inf`` where a panorama has no yaw) and whether both panoramas are ``is_manhattan``,
        for the ``P = N (N - 1) / 2`` pairs ``i < j``.
    """
    yaw = np.array([m.yaw for m in manhattan], dtype=np.float64)
    ok = np.array([m.is_manhattan for m in manhattan], dtype=bool)
    i, j = np.triu_indices(len(yaw), k=1)
    err = np.degrees(np.abs(wrap_mod90((yaw[i] - yaw[j]) - (true_yaws[i] - true_yaws[j]))))
    return np.where(np.isfinite(err), err, np.inf), ok[i] & ok[j]


def is_axis_aligned(walls: np.ndarray, tol_deg: float = 2.0) -> bool:
    """Whether every wall of the polygon ``walls [M, 2]`` runs along one of two perpendicular
    axes (within ``tol_deg``; walls shorter than 0.2 m are ignored)."""
    edges = np.roll(walls, -1, axis=0) - walls
    length = np.linalg.norm(edges, axis=1)
    angles = np.arctan2(edges[:, 1], edges[:, 0])[length > 0.2]
    if angles.size == 0:
        return True
    off = np.abs(wrap_mod90(angles - mean_mod90(angles)))
    return bool(np.degrees(off).max() <= tol_deg)


def evaluate_spaces(spaces: Sequence[Any], width: int, max_panos: int | None = None,
                    progress: bool = True, params: ManhattanParams = ManhattanParams()) -> dict[str, dict[str, Any]]:
    """Pair errors of ``spaces`` read at ``width`` pixels, split into ``axis-aligned`` spaces
    (every wall along one of two perpendicular axes, :func:`is_axis_aligned`) and ``off-axis``
    ones (chamfered or angled walls); each entry holds the summary of :func:`_summary` and the
    seconds per panorama."""
    from tqdm.auto import tqdm

    from graph_covis_pyg.data.images import load_pano
    from graph_covis_pyg.geometry.manhattan import manhattan_yaw

    groups: dict[str, dict[str, list]] = {k: {"err": [], "flag": [], "panos": [], "seconds": []}
                                          for k in ("axis-aligned", "off-axis")}
    budget = max_panos if max_panos is not None else sum(len(s.panos) for s in spaces)
    bar = tqdm(total=budget, desc=f"Manhattan yaw at {width} px", unit="pano", disable=not progress)
    for space in spaces:
        if budget < len(space.panos) or len(space.panos) < 2:
            continue
        answers = []
        kind = "axis-aligned" if is_axis_aligned(space.walls) else "off-axis"
        for pano in space.panos:
            img = load_pano(pano.image_path, width // 2)      # [3, H, 2H], as predict reads it
            t0 = time.perf_counter()
            answers.append(manhattan_yaw(img, params))
            groups[kind]["seconds"].append(time.perf_counter() - t0)
            bar.update()
        budget -= len(space.panos)
        err, flag = pair_errors(answers, np.array([p.yaw for p in space.panos]))
        groups[kind]["err"].append(err)
        groups[kind]["flag"].append(flag)
        groups[kind]["panos"] += [a.is_manhattan for a in answers]
    bar.close()
    return {k: _summary(g) for k, g in groups.items() if g["err"]}


def _summary(g: dict[str, list]) -> dict[str, Any]:
    err, flag = np.concatenate(g["err"]), np.concatenate(g["flag"])
    out: dict[str, Any] = {"pairs": int(err.size), "panos": len(g["panos"]),
                           "median_deg": float(np.median(err)),
                           "panos_flagged": float(np.mean(g["panos"])), "flagged_pairs": int(flag.sum()),
                           "seconds_per_pano": float(np.mean(g["seconds"]))}
    for t in WITHIN:
        out[f"within_{t:g}"] = float(np.mean(err <= t))
        out[f"flagged_within_{t:g}"] = float(np.mean(err[flag] <= t)) if flag.any() else None
    out["flagged_median_deg"] = float(np.median(err[flag])) if flag.any() else None
    return out


def _row(name: str, width: int, kind: str, s: dict[str, Any]) -> str:
    """One table line; ``s`` holds :func:`_summary`'s figures and the ``view_size``."""
    pct = lambda v: "-" if v is None else f"{100 * v:.1f}%"  # noqa: E731
    med = lambda v: "-" if v is None else f"{v:.2f}"  # noqa: E731
    return (f"{name:<22} {width:>5} {s['view_size']:>5} {kind:<12} {s['pairs']:>6} {pct(s['within_1']):>8} {pct(s['within_5']):>8} "
            f"{med(s['median_deg']):>7} {pct(s['panos_flagged']):>8} {s['flagged_pairs']:>6} "
            f"{pct(s['flagged_within_1']):>8} {med(s['flagged_median_deg']):>7} {s['seconds_per_pano']:>6.2f}")


HEADER = (f"{'data':<22} {'width':>5} {'views':>5} {'spaces':<12} {'pairs':>6} {'<=1°':>8} {'<=5°':>8} {'median':>7} "
          f"{'flagged':>8} {'fpairs':>6} {'f <=1°':>8} {'fmedian':>7} {'s/pano':>6}")


def _widths(text: str) -> list[int]:
    try:
        values = [int(v) for v in text.replace(",", " ").split()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected even widths in pixels, e.g. '2048 1024', got {text!r}") from None
    if any(v < 64 or v % 2 for v in values):
        raise argparse.ArgumentTypeError(f"expected even widths of at least 64 px, got {text!r}")
    return values


def _view_size(text: str) -> ManhattanParams:
    if text == "native":
        return RENDER_PARAMS
    try:
        return ManhattanParams(view_size=int(text))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected 'native' or a whole number of pixels in 32..4096, got {text!r}")


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m benchmarks.manhattan",
                                description="Accuracy and cost of the Manhattan yaw from line segments, "
                                            "on real ZInD and on the synthetic test homes.")
    p.add_argument("--zind-root", type=Path, default=None,
                   help="real ZInD folder (default: the public sample tour, $GRAPH_COVIS_ZIND_SAMPLE; skipped "
                        "when absent)")
    p.add_argument("--widths", type=_widths, default=[2048, 1024], metavar="'W ...'",
                   help="widths the real images are read at (default: '2048 1024')")
    p.add_argument("--synthetic-widths", type=_widths, default=[1024, 512, 256], metavar="'W ...'",
                   help="render widths of the synthetic test homes (default: '1024 512 256'; '' for none)")
    p.add_argument("--split", choices=SPLITS, default="test", help="synthetic homes read (default: test)")
    p.add_argument("--view-size", type=_view_size, default=None, metavar="N|native",
                   help="side of the perspective views for every image: pixels, or 'native' (the panorama's own "
                        "density); default: 512 for the real images, native for the renders")
    p.add_argument("--styles", nargs="+", choices=STYLES, default=list(STYLES), help="synthetic render styles")
    p.add_argument("--seed", type=int, default=DEFAULT_SEED, help=f"synthetic dataset seed (default: {DEFAULT_SEED})")
    p.add_argument("--homes", type=positive_int, default=DEFAULT_HOMES,
                   help=f"homes of the synthetic dataset whose test split is read (default: {DEFAULT_HOMES})")
    p.add_argument("--max-panos", type=positive_int, default=150,
                   help="synthetic panoramas read per style and width, whole spaces (default: 150)")
    p.add_argument("--data-dir", type=Path, default=DEFAULT_DATA_DIR, help="synthetic homes cache (default: "
                                                                          "benchmarks/data)")
    p.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "manhattan_results" / "manhattan.json",
                   help="JSON of the table (default: benchmarks/manhattan_results/manhattan.json)")
    p.add_argument("--no-progress", action="store_true")
    return p.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    import cv2

    cv2.setNumThreads(1)  # the cost per panorama on one core
    progress = not args.no_progress
    results: list[dict[str, Any]] = []
    root = args.zind_root or zind_sample_root()
    if args.zind_root is not None and not root.is_dir():
        print(f"python -m benchmarks.manhattan: error: --zind-root {root}: no such folder", file=sys.stderr)
        return 2
    if args.zind_root is not None or (root / "000").is_dir():
        from graph_covis_pyg.data.images import check_pano_image

        spaces, _ = load_eval_spaces(root, min_panos=2)
        native = min(check_pano_image(p.image_path)[0] for s in spaces for p in s.panos)
        photo = args.view_size or ManhattanParams()
        for w in [w for w in args.widths if w <= native]:
            for kind, s in evaluate_spaces(spaces, w, progress=progress, params=photo).items():
                results.append({"data": f"real {root.name}", "width": w, "spaces": kind,
                                "view_size": photo.size_for(w), **s})
    else:
        print(f"no real ZInD at {root}: synthetic homes only", file=sys.stderr)
    for style in args.styles:
        for w in args.synthetic_widths:
            folder = prepare_synthetic(args.data_dir, args.seed, args.homes, w, progress, args.split, style)
            spaces, _ = load_eval_spaces(folder, min_panos=2, split=args.split)
            render = args.view_size or RENDER_PARAMS
            for kind, s in evaluate_spaces(spaces, w, args.max_panos, progress, render).items():
                results.append({"data": f"synthetic {style} {args.split}", "width": w, "spaces": kind,
                                "view_size": render.size_for(w), **s})
    print("\nRelative yaw modulo 90° of every pair of one space (<=: share of pairs within; flagged: share of "
          "panoramas that pass the thresholds; f: flagged pairs only)\n")
    print(HEADER)
    for r in results:
        print(_row(r["data"], r["width"], r["spaces"], r))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_json(args.out, {"params": dataclasses.asdict(ManhattanParams()), "cv2": cv2.__version__,
                                 "split": args.split,
                                 "results": results}, indent=1)
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
