"""Validation metrics of a model on a fixed list of groups (``GroupDataset`` in eval mode)."""
from __future__ import annotations

import math

import numpy as np
import torch
from torch import Tensor, nn
from torch_geometric.loader import DataLoader

from ..data.groups import GroupDataset
from ..geometry.frames import vec4_to_pose, wrap_angle
from ..losses import wrapped_angle_error
from ..metrics import pose_errors
from ..models.covispose import CoVisPose


class BatchModel(nn.Module):
    """``forward(batch)`` for either model, so that DDP (which hooks ``forward``) wraps both:
    CoVisPose reads a batch of pairs with ``forward_batch``, Graph-CoVis takes the batch itself."""

    def __init__(self, model: nn.Module) -> None:
        super().__init__()
        self.model = model

    def forward(self, data) -> dict[str, Tensor]:
        return batch_forward(self.model, data)


def batch_forward(model: nn.Module, data) -> dict[str, Tensor]:
    """One forward of ``model`` on a PyG batch: pairs for CoVisPose, groups for Graph-CoVis."""
    if isinstance(model, CoVisPose):
        return model.forward_batch(data)
    return model(data)


def _dense_metrics(pred: dict[str, Tensor], covis: Tensor, corr: Tensor, boundary: Tensor) -> dict[str, float]:
    """Co-visibility accuracy, correspondence and boundary errors (degrees) of first-``W`` tokens."""
    w = covis.shape[-1]
    logit = pred["covis_logit"][:, :w].float()
    acc = ((logit > 0).float() == covis).float().mean().item()
    mask = covis > 0.5
    err = wrapped_angle_error(pred["corr"][:, :w].float(), corr)
    corr_deg = torch.rad2deg(err[mask]).mean().item() if bool(mask.any()) else float("nan")
    b = pred["boundary"][:, :w].float()
    ok = torch.isfinite(boundary)
    bnd_deg = torch.rad2deg((b - boundary).abs()[ok]).mean().item()
    return {"covis_acc": acc, "corr_deg": corr_deg, "boundary_deg": bnd_deg}


@torch.inference_mode()
def evaluate(model: nn.Module, dataset: GroupDataset, *, batch_size: int = 8, progress: bool = False) -> dict[str, float]:
    """Validation metrics (fp32, model in eval mode, origin = node 0 of each group).

    CoVisPose: relative pose of each pair, ``t_err_m`` and ``rot_err_deg`` (no alignment: the
    frame is pano 0's). Graph-CoVis: the paper's ATE (m) and ARE (degrees) after the least-squares
    SE(2) alignment of each group (:func:`graph_covis_pyg.metrics.pose_errors`), mean and median.
    Both: ``score`` = mean position error (m) + mean rotation error (radians), the number the
    best checkpoint is chosen by, and the dense-head metrics.
    """
    was_training = model.training
    model.eval()
    pos, rot, dense = [], [], []
    from tqdm.auto import tqdm

    loader = DataLoader(dataset, batch_size=batch_size, shuffle=False)
    for data in tqdm(loader, desc="validate", leave=False, disable=not progress):
        pred = batch_forward(model, data)
        if dataset.group_sizes == (2,):
            first = data.ptr[:-1]
            gt = vec4_to_pose(data.pose[first + 1].double().numpy())
            p = vec4_to_pose(pred["pose"].double().numpy())
            pos.append(np.linalg.norm(p[:, :2] - gt[:, :2], axis=1))
            rot.append(np.degrees(np.abs(wrap_angle(p[:, 2] - gt[:, 2]))))
            e0 = first_edges(data)
            dense.append(_dense_metrics(pred, data.covis[e0], data.corr[e0], data.boundary[first]))
        else:
            p_all = vec4_to_pose(pred["pose"].double().numpy())
            g_all = vec4_to_pose(data.pose.double().numpy())
            for g in range(data.num_graphs):
                sl = slice(int(data.ptr[g]), int(data.ptr[g + 1]))
                if np.isfinite(p_all[sl]).all():
                    ate, are = pose_errors(p_all[sl], g_all[sl])
                else:  # a diverged model: NaN metrics (never the best), as the pair branch gives
                    ate = are = np.full(sl.stop - sl.start, np.nan)
                pos.append(ate)
                rot.append(are)
            src = data.edge_index[0]
            dense.append(_dense_metrics(pred, data.covis, data.corr, data.boundary[src]))
    model.train(was_training)
    pos_a, rot_a = np.concatenate(pos), np.concatenate(rot)
    out = {
        "pos_err_mean_m": float(pos_a.mean()),
        "pos_err_median_m": float(np.median(pos_a)),
        "rot_err_mean_deg": float(rot_a.mean()),
        "rot_err_median_deg": float(np.median(rot_a)),
    }
    out["score"] = out["pos_err_mean_m"] + math.radians(out["rot_err_mean_deg"])
    for k in dense[0]:
        measured = [d[k] for d in dense if d[k] == d[k]]  # NaN: not measurable in that batch
        out[k] = float(np.mean(measured)) if measured else math.nan  # (np.nanmean warns when all are NaN)
    return out


def first_edges(data) -> Tensor:
    """Position of edge ``0 -> 1`` of each pair graph in a batch (edges come in graph order)."""
    counts = torch.bincount(data.batch[data.edge_index[0]], minlength=data.num_graphs)
    starts = torch.cumsum(counts, 0) - counts
    return starts
