r"""Training losses of Graph-CoVis and CoVisPose (paper §3.6).

Node terms (Graph-CoVis), per group then averaged over the groups of the batch:

* ``L_ng = Σ_{i ≠ origin} ‖r_i − r̂_i‖² + ‖t_i − t̂_i‖²`` on ``origin_T_i`` (raw predicted
  rotation vector, so the loss also pulls it to unit norm);
* ``L_nr = Σ_i Σ_{j≠i} ‖r_ij − r̂_ij‖² + ‖t_ij − t̂_ij‖²`` on ``i_T_j`` computed from the
  predicted globals (rotations normalised first, so every ``i_T_j`` is a proper pose) and
  from the true globals, with :func:`graph_covis_pyg.nn.pose.se2_relative`;
* ``L_n = L_ng + β_r L_nr``. ``β_nt`` (ours, 1 as in the paper unless set) multiplies the
  translation half ``‖t − t̂‖²`` of both terms, to balance metres² against the unit circle.

The origin is the node with ``node_rank == 0``. Sums over nodes follow the paper, so a group of
five weighs more than a group of three.

Edge terms, each a mean over the valid tokens of each group's edges, averaged over the groups
of the batch (the paper sums over ordered pairs; a per-token mean keeps them on the scale of the
node terms whatever ``W``, ``N`` and the co-visible share, and a per-group mean makes the loss of
a batch the mean of its groups' losses, so that a batch split over DDP processes gives the same
gradient as the whole batch in one process): for edge ``(s, t)`` the first ``W`` tokens use labels ``covis[e]``,
``corr[e]`` and ``boundary[s]``, the last ``W`` the reverse edge's ``covis``, ``corr`` (masked
where the reverse edge is absent, see :func:`~graph_covis_pyg.data.groups.reverse_edge_perm`) and
``boundary[t]``.

* ``L_ac``: L1 of the *wrapped* angle difference ``wrap(atan2(ŝ, ĉ) − α)`` (radians), on
  co-visible columns with a finite label only: 179° vs −179° costs 2°, not 358°. Same L1 as the
  paper's on ``α`` away from the ±π seam, and unaffected by the predicted vector's scale.
* ``L_b``: L1 of the boundary elevation (radians).
* ``L_cv``: binary cross-entropy on the co-visibility logits.
* ``L_m`` (ours, off unless ``β_match > 0``; not in the papers): column matching. For each
  co-visible column ``u`` of one image, a softmax over the other image's ``W`` columns of the
  scaled dot products of the layer-normalised final tokens, cross-entropy against the column that
  holds ``u``'s boundary point (``frames.azimuth_to_column`` of the correspondence label). It
  gives the encoder a direct gradient toward matchable tokens, which regressing an angle gives
  only weakly from scratch.
* ``L_e = β_ac L_ac + β_b L_b + β_cv L_cv (+ β_match L_m)``; total ``L = L_n + L_e``.

CoVisPose: ``β_t L_t + β_rot L_rot + L_e`` with ``L_t = ‖t − t̂‖²`` and ``L_rot = ‖r − r̂‖²`` on
``0_T_1`` (mean over pairs) and ``L_e`` on each pair's edge ``0 → 1``.
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor
from torch_geometric.utils import to_dense_batch

from .data.groups import reverse_edge_perm
from .geometry.frames import angle_error_torch, azimuth_to_column_index_torch
from .models.config import CoVisPoseConfig, GraphCoVisConfig, LossConfig
from .nn.checks import check_shape
from .nn.pose import normalize_rotation, pairwise_relative

__all__ = [
    "graph_covis_loss",
    "covispose_loss",
    "dense_loss",
    "dense_targets",
    "pair_edges",
    "wrapped_angle_error",
]

AnyConfig = GraphCoVisConfig | CoVisPoseConfig | LossConfig


def _weights(cfg: AnyConfig) -> LossConfig:
    return cfg if isinstance(cfg, LossConfig) else cfg.loss


def _group_masked_mean(x: Tensor, mask: Tensor, group: Tensor, num_groups: int) -> Tensor:
    """Mean of ``x [K, T]`` over the valid tokens of each group, then over ``num_groups`` groups
    (``group [K]``: group of each row; a group without valid tokens contributes 0)."""
    num = x.new_zeros(num_groups).index_add(0, group, (x * mask).sum(1))
    den = x.new_zeros(num_groups).index_add(0, group, mask.sum(1).to(x.dtype))
    return (num / den.clamp(min=1)).sum() / num_groups


def wrapped_angle_error(pred_cs: Tensor, target: Tensor) -> Tensor:
    """``|wrap(atan2(sin, cos) − target)|`` (radians, in ``[0, π]``) for ``pred_cs [..., 2]``
    = (cos, sin) and ``target [...]`` (radians); the wrap is :func:`~.geometry.frames.angle_error_torch`."""
    return angle_error_torch(torch.atan2(pred_cs[..., 1], pred_cs[..., 0]), target)


def _batch_vector(data) -> Tensor:
    batch = getattr(data, "batch", None)
    if batch is None:
        return torch.zeros(data.num_nodes, dtype=torch.long, device=data.pose.device)
    return batch


def dense_targets(data, edge_ids: Tensor) -> dict[str, Tensor]:
    """Labels of the ``2W`` dense tokens of edges ``edge_ids [K]`` of ``data``.

    Returns ``boundary [K, 2W]``, ``boundary_valid``, ``covis [K, 2W]`` (0/1),
    ``covis_valid``, ``corr [K, 2W]`` (radians, 0 where invalid) and ``corr_valid`` (bool masks).
    """
    rev, found = reverse_edge_perm(data.edge_index)
    s, t = data.edge_index[:, edge_ids]
    r, has_r = rev[edge_ids], found[edge_ids]
    w = data.covis.shape[1]
    half = has_r[:, None].expand(-1, w)
    ones = torch.ones_like(half)
    boundary = torch.cat([data.boundary[s], data.boundary[t]], dim=1).float()
    covis = torch.cat([data.covis[edge_ids], data.covis[r]], dim=1).float()
    corr = torch.cat([data.corr[edge_ids], data.corr[r]], dim=1).float()
    covis_valid = torch.cat([ones, half], dim=1) & torch.isfinite(covis)
    corr_valid = covis_valid & (covis > 0.5) & torch.isfinite(corr)
    boundary_valid = torch.isfinite(boundary)
    return {
        "boundary": torch.where(boundary_valid, boundary, torch.zeros_like(boundary)),
        "boundary_valid": boundary_valid,
        "covis": torch.where(covis_valid, covis, torch.zeros_like(covis)),
        "covis_valid": covis_valid,
        # Zeros, not NaN, under the mask: a NaN would poison the gradient through 0 · NaN.
        "corr": torch.where(corr_valid, corr, torch.zeros_like(corr)),
        "corr_valid": corr_valid,
    }


def dense_loss(pred: dict[str, Tensor], data, edge_ids: Tensor, cfg: AnyConfig) -> dict[str, Tensor]:
    """``L_ac``, ``L_b``, ``L_cv`` and ``L_e`` for predictions whose rows are edges ``edge_ids [K]``.

    ``pred``: ``boundary [K, 2W]``, ``corr [K, 2W, 2]``, ``covis_logit [K, 2W]``.
    """
    wts = _weights(cfg)
    y = dense_targets(data, edge_ids)
    k, t = y["covis"].shape
    check_shape(pred["covis_logit"], ("K", "T"), "pred['covis_logit']", K=k, T=t)
    check_shape(pred["boundary"], ("K", "T"), "pred['boundary']", K=k, T=t)
    check_shape(pred["corr"], ("K", "T", "2"), "pred['corr']", K=k, T=t, **{"2": 2})
    batch = _batch_vector(data)
    group = batch[data.edge_index[0, edge_ids]]
    g = int(batch.max()) + 1 if batch.numel() else 1
    ac = _group_masked_mean(wrapped_angle_error(pred["corr"].float(), y["corr"]), y["corr_valid"], group, g)
    b = _group_masked_mean((pred["boundary"].float() - y["boundary"]).abs(), y["boundary_valid"], group, g)
    bce = F.binary_cross_entropy_with_logits(pred["covis_logit"].float(), y["covis"], reduction="none")
    cv = _group_masked_mean(bce, y["covis_valid"], group, g)
    edge = wts.beta_ac * ac + wts.beta_b * b + wts.beta_cv * cv
    out = {"ac": ac, "b": b, "cv": cv}
    if wts.beta_match > 0:
        out["match"] = _group_masked_mean(match_nll(pred["tokens"], y["corr"]), y["corr_valid"], group, g)
        edge = edge + wts.beta_match * out["match"]
    out["edge"] = edge
    return out


def match_nll(tokens: Tensor, corr: Tensor) -> Tensor:
    """Per-token matching loss ``[K, 2W]`` (see ``L_m`` above) of ``tokens [K, 2W, D]`` against
    correspondence labels ``corr [K, 2W]`` (radians; first ``W``: image a's columns seen in b,
    last ``W``: b's seen in a). Mask the result with the labels' validity."""
    k, t, d = tokens.shape
    w = t // 2
    h = F.layer_norm(tokens.float(), (d,))
    a, b = h[:, :w], h[:, w:]
    logits_ab = a @ b.transpose(1, 2) / math.sqrt(d)  # [K, W(a), W(b)]
    logits = torch.cat([logits_ab, logits_ab.transpose(1, 2)], dim=1)  # rows: querying columns
    target = azimuth_to_column_index_torch(corr, w)
    return F.cross_entropy(logits.reshape(-1, w), target.reshape(-1), reduction="none").view(k, t)


def _pose_sq_error(pred: Tensor, true: Tensor, mask: Tensor, num_groups: int) -> tuple[Tensor, Tensor]:
    """``(Σ ‖t − t̂‖², Σ ‖r − r̂‖²) / num_groups`` over the poses ``[..., 4]`` where ``mask [...]``."""
    sq = (pred - true).pow(2) * mask[..., None]
    return sq[..., :2].sum() / num_groups, sq[..., 2:].sum() / num_groups


def graph_covis_loss(pred: dict[str, Tensor], data, cfg: AnyConfig) -> tuple[Tensor, dict[str, Tensor]]:
    """Graph-CoVis loss ``L_n + L_e`` of ``pred`` (:class:`GraphCoVis` outputs) on batch ``data``.

    Returns ``(total, parts)`` with ``parts`` = detached ``ng, nr, node, ac, b, cv, edge, total``
    and the unweighted translation (metres²) and rotation (unit-circle) halves of the node
    terms, ``β_nt ng_t + ng_rot = ng`` and ``β_nt nr_t + nr_rot = nr``, to watch their balance.
    """
    wts = _weights(cfg)
    batch = _batch_vector(data)
    num_groups = int(batch.max()) + 1 if batch.numel() else 1
    pose_hat = pred["pose"].float()
    pose = data.pose.float()
    non_origin = data.node_rank != 0
    ng_t, ng_rot = _pose_sq_error(pose_hat, pose, non_origin, num_groups)
    ng = wts.beta_nt * ng_t + ng_rot

    dense_hat, mask = to_dense_batch(normalize_rotation(pose_hat), batch)  # [G, Nmax, 4]
    dense_true, _ = to_dense_batch(pose, batch)
    eye = torch.eye(mask.shape[1], dtype=torch.bool, device=mask.device)
    pair_mask = mask[:, :, None] & mask[:, None, :] & ~eye
    nr_t, nr_rot = _pose_sq_error(pairwise_relative(dense_hat), pairwise_relative(dense_true), pair_mask, num_groups)
    nr = wts.beta_nt * nr_t + nr_rot
    node = ng + wts.beta_r * nr

    edge_ids = torch.arange(data.edge_index.shape[1], device=data.edge_index.device)
    parts = dense_loss(pred, data, edge_ids, wts)
    total = node + parts["edge"]
    parts.update(ng=ng, nr=nr, node=node, total=total, ng_t=ng_t, ng_rot=ng_rot, nr_t=nr_t, nr_rot=nr_rot)
    return total, {k: v.detach() for k, v in parts.items()}


def pair_edges(data) -> tuple[Tensor, Tensor]:
    """Global ids ``(e01 [B], e10 [B])`` of edges ``0 → 1`` and ``1 → 0`` of each pair in ``data``."""
    batch = _batch_vector(data)
    counts = torch.bincount(batch)
    ptr = torch.cat([counts.new_zeros(1), counts.cumsum(0)])
    s, t = data.edge_index
    first = ptr[batch[s]]
    e01 = torch.nonzero((s == first) & (t == first + 1)).view(-1)
    e10 = torch.nonzero((t == first) & (s == first + 1)).view(-1)
    groups = ptr.numel() - 1
    if e01.numel() != groups or e10.numel() != groups:
        raise ValueError(f"data: expected edges 0→1 and 1→0 in each of the {groups} pairs")
    return e01, e10


def covispose_loss(pred: dict[str, Tensor], data, cfg: AnyConfig) -> tuple[Tensor, dict[str, Tensor]]:
    """CoVisPose loss of ``pred`` (:meth:`CoVisPose.forward_batch` outputs) on a batch of pairs.

    Returns ``(total, parts)`` with detached ``t, rot, pose, ac, b, cv, edge, total``.
    """
    wts = _weights(cfg)
    e01, _ = pair_edges(data)
    true = data.pose[data.edge_index[1, e01]].float()  # 0_T_1 of each pair
    pose_hat = pred["pose"].float()
    t = (pose_hat[:, :2] - true[:, :2]).pow(2).sum(-1).mean()
    rot = (pose_hat[:, 2:] - true[:, 2:]).pow(2).sum(-1).mean()
    parts = dense_loss(pred, data, e01, wts)
    pose_term = wts.beta_t * t + wts.beta_rot * rot
    total = pose_term + parts["edge"]
    parts.update(t=t, rot=rot, pose=pose_term, total=total)
    return total, {k: v.detach() for k, v in parts.items()}
