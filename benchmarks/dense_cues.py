r"""Dense cues of trained checkpoints on real (or synthetic) pairs: the measures that move first.

While pose errors on real photographs stay near chance, the per-column outputs say whether a
model reads real rooms at all. For each checkpoint (CoVisPose or Graph-CoVis) this evaluates, on
the co-visible pairs of a ZInD-format root (default: the real sample tour beside the repository):

- ``boundary_deg``: median |predicted − true| floor-wall boundary elevation, degrees, over the
  columns with a boundary;
- ``covis_acc``: per-column co-visibility accuracy (logit > 0 against the label);
- ``corr_deg``: median correspondence azimuth error, degrees, over co-visible columns;
- ``retrieval``: column retrieval of ψ itself, the share of co-visible columns of the first
  panorama whose cosine-nearest column of the second lies within ±1 column of the true one
  (chance about ``3 / W``);
- ``rot_deg`` / ``t_m``: median relative rotation (degrees) and translation (m) error of the
  pose head (CoVisPose checkpoints only; Graph-CoVis poses need groups, see ``benchmarks.zind``).

Usage::

    python -m benchmarks.dense_cues stage1=RUN1/best.pt stage2=RUN2/best.pt \
        --zind-root ../shared/zind_sample --out cues/

writes ``cues/dense_cues.json`` and ``cues/dense_cues.png`` (one panel per cue, one point per
checkpoint, in the order given). The pairs are the same for every checkpoint (``--seed``).
"""
from __future__ import annotations

import argparse
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

__all__ = ["CUES", "dense_cues", "main", "plot_cues"]

#: Cue keys, in panel order, and their labels.
CUES = {
    "boundary_deg": "boundary error (median °)",
    "covis_acc": "co-visibility accuracy",
    "corr_deg": "correspondence error (median °)",
    "retrieval": "column retrieval (±1 column)",
    "rot_deg": "relative rotation error (median °)",
}
_DEFAULT_ROOT = Path(__file__).resolve().parents[1].parent / "shared" / "zind_sample"


def _pair_dataset(root: Path, width: int, height: int, pairs: int, seed: int, split: str):
    from benchmarks.zind_inputs import load_eval_spaces
    from graph_covis_pyg.data.cache import ImageCache
    from graph_covis_pyg.data.groups import GroupDataset

    spaces, _ = load_eval_spaces(root, 2, split)
    return GroupDataset(spaces, width, ImageCache(height), group_sizes=(2,), mode="eval",
                        groups_per_size=pairs, seed=seed)


def _retrieval(psi_a: torch.Tensor, psi_b: torch.Tensor, covis: torch.Tensor, corr: torch.Tensor) -> tuple[int, int]:
    """(hits, trials) of cosine nearest-column retrieval a → b over a's co-visible columns.

    ``psi_a, psi_b [W, D]``, ``covis [W]`` (0/1), ``corr [W]`` (radians: azimuth in b of a's column).
    """
    from graph_covis_pyg.geometry.frames import azimuth_to_column

    w = psi_a.shape[0]
    a = torch.nn.functional.normalize(psi_a.float(), dim=-1)
    b = torch.nn.functional.normalize(psi_b.float(), dim=-1)
    nearest = (a @ b.T).argmax(dim=1).numpy()
    mask = covis.numpy() > 0.5
    if not mask.any():
        return 0, 0
    true = np.rint(azimuth_to_column(corr.numpy()[mask], w)).astype(int) % w
    d = np.abs(nearest[mask] - true) % w
    d = np.minimum(d, w - d)
    return int((d <= 1).sum()), int(mask.sum())


@torch.inference_mode()
def dense_cues(checkpoint: str | Path, root: Path, pairs: int = 60, seed: int = 0, split: str = "test") -> dict[str, Any]:
    """The dense cues of one checkpoint on ``pairs`` co-visible pairs under ``root`` (see module doc)."""
    from graph_covis_pyg.geometry.frames import angle_error, vec4_to_pose
    from graph_covis_pyg.losses import wrapped_angle_error
    from graph_covis_pyg.models.checkpoint import load_checkpoint, load_model
    from graph_covis_pyg.models.covispose import CoVisPose
    from graph_covis_pyg.training.evaluate import first_edges, batch_forward
    from torch_geometric.loader import DataLoader

    ckpt = load_checkpoint(checkpoint)
    model = load_model(checkpoint, ckpt=ckpt).eval()
    feat = model.cfg.feature
    ds = _pair_dataset(root, feat.num_columns, feat.image_height, pairs, seed, split)
    bnd, corr_err, acc, rot, trans = [], [], [], [], []
    hits = trials = 0
    for data in DataLoader(ds, batch_size=8, shuffle=False):
        pred = batch_forward(model, data)
        psi = model.features.forward_data(data)  # [N, W, D]
        w = data.covis.shape[-1]
        first_edge = first_edges(data)
        first = data.ptr[:-1]
        for g in range(data.num_graphs):
            e, i = int(first_edge[g]), int(first[g])
            # edge e is 0 -> 1; CoVisPose's outputs are per pair (its first W tokens: pano 0's)
            row = g if isinstance(model, CoVisPose) else e
            covis, corr = data.covis[e], data.corr[e]
            logit = pred["covis_logit"][row, :w].float()
            acc.append(((logit > 0).float() == covis).float().mean().item())
            c = pred["corr"][row, :w].float()
            err = wrapped_angle_error(c, corr)
            m = covis > 0.5
            corr_err.extend(np.degrees(err[m].numpy()).tolist())
            b_true = data.boundary[i]
            ok = torch.isfinite(b_true)
            bnd.extend(np.degrees((pred["boundary"][row, :w].float() - b_true).abs()[ok].numpy()).tolist())
            h, t = _retrieval(psi[i], psi[i + 1], covis, corr)
            hits, trials = hits + h, trials + t
            if isinstance(model, CoVisPose):
                p = vec4_to_pose(pred["pose"][g].double().numpy()[None])[0]
                gt = vec4_to_pose(data.pose[i + 1].double().numpy()[None])[0]
                rot.append(math.degrees(float(angle_error(p[2], gt[2]))))
                trans.append(float(np.linalg.norm(p[:2] - gt[:2])))
    out = {
        "checkpoint": str(checkpoint), "kind": ckpt.get("kind"), "pairs": len(ds),
        "boundary_deg": float(np.median(bnd)), "covis_acc": float(np.mean(acc)),
        "corr_deg": float(np.median(corr_err)) if corr_err else float("nan"),
        "retrieval": hits / trials if trials else float("nan"),
        "retrieval_chance": 3.0 / feat.num_columns,
        "rot_deg": float(np.median(rot)) if rot else float("nan"),
        "t_m": float(np.median(trans)) if trans else float("nan"),
    }
    return out


def plot_cues(rows: Sequence[dict[str, Any]], path: Path) -> Path:
    """One panel per cue of :data:`CUES`, one point per row (checkpoint), in order."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from graph_covis_pyg.io import atomic_open

    fig, axes = plt.subplots(1, len(CUES), figsize=(3.2 * len(CUES), 3.0))
    labels = [r["label"] for r in rows]
    for ax, (key, title) in zip(axes, CUES.items()):
        ax.plot(range(len(rows)), [r[key] for r in rows], marker="o")
        ax.set_xticks(range(len(rows)), labels, rotation=30, ha="right", fontsize=8)
        ax.set_title(title, fontsize=9)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    with atomic_open(path, "wb") as f:
        fig.savefig(f, format=path.suffix.lstrip(".") or "png", dpi=120)
    plt.close(fig)
    return path


def main(argv: Sequence[str] | None = None) -> int:
    from graph_covis_pyg import _warnings  # noqa: F401  (entry-point warning filters)
    from graph_covis_pyg.io import atomic_write_text

    p = argparse.ArgumentParser(prog="python -m benchmarks.dense_cues", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("checkpoints", nargs="+", metavar="[LABEL=]CKPT", help="checkpoints, in plot order")
    p.add_argument("--zind-root", type=Path, default=_DEFAULT_ROOT, help="ZInD-format root (default: %(default)s)")
    p.add_argument("--split", default="test", choices=("train", "val", "test"),
                   help="split when the root has zind_partition.json listing it (default: %(default)s)")
    p.add_argument("--pairs", type=int, default=60, help="co-visible pairs (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="pair draw seed (default: %(default)s)")
    p.add_argument("--out", type=Path, required=True, help="folder for dense_cues.json and dense_cues.png")
    args = p.parse_args(argv)
    if args.pairs < 1:
        p.error("--pairs: must be >= 1")
    rows = []
    for spec in args.checkpoints:
        label, _, path = spec.rpartition("=")
        path_p = Path(path)
        if not path_p.is_file():
            p.error(f"{path}: no such checkpoint")
        row = {"label": label or path_p.parent.name, **dense_cues(path_p, args.zind_root, args.pairs, args.seed, args.split)}
        rows.append(row)
        print(f"{row['label']}: boundary {row['boundary_deg']:.2f}°  covis {row['covis_acc']:.3f}  "
              f"corr {row['corr_deg']:.1f}°  retrieval {row['retrieval']:.1%} (chance {row['retrieval_chance']:.0%})  "
              f"rot {row['rot_deg']:.1f}°  t {row['t_m']:.2f} m  ({row['pairs']} pairs)", flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out / "dense_cues.json", json.dumps(rows, indent=2) + "\n")
    plot_cues(rows, args.out / "dense_cues.png")
    print(f"wrote {args.out / 'dense_cues.json'} and {args.out / 'dense_cues.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
