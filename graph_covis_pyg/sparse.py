r"""Large groups: Graph-CoVis on a sparse edge set, so that cost grows with ``N·k``, not ``N²``.

The paper's graph is complete (``N (N - 1)`` directed edges), fine for its groups of 3 to 5 but
quadratic beyond. :func:`predict_group_sparse` runs in two passes:

1. **Scores.** A pair co-visibility score for the edges of a *first-pass* edge set:

   * ``first_pass="edges"`` (exact): the model's own edge stack and dense head on *all* pairs.
     Edge features never read node features (:meth:`GraphCoVis.edge_stack`), so this is the very
     co-visibility the complete model would predict, but it costs ``N (N - 1)`` EFM passes.
   * ``first_pass="descriptor"`` (cheap): candidates from a retrieval-style descriptor, the
     cosine similarity of the column-mean of ψ (rolling an image permutes ψ's columns, so the
     mean is invariant to the panorama's yaw), ``candidates`` per node (default ``2k``); the edge
     stack and dense head then run on the candidate set only (``O(N · candidates)``). Pairs
     outside the candidate set get no predicted score (0 in ``covis``, ``False`` in ``scored``).
     The descriptor is not trained for retrieval: with trained weights, check that the
     candidates contain the truly co-visible partners before relying on it.

2. **Graph-CoVis on the k-NN edge set** (:func:`knn_edge_index` of the predicted scores): every
   node receives messages from its ``k`` most co-visible partners, reverse edges added. The
   origin is chosen from the predicted scores by the rule of
   :func:`~graph_covis_pyg.inference.predict_group`, and the node passes run for that origin only.
   The k-NN edges are a subset of the first-pass edges and an edge's features depend on its two
   panoramas only, so the first pass's per-layer edge features are indexed, not recomputed.

With ``k >= N - 1`` and ``first_pass="edges"`` the result equals ``predict_group`` on the
complete graph (tested).

**Node identity above the trained group size.** The node embedding has ``max_nodes`` rows
(:class:`~graph_covis_pyg.models.config.GraphCoVisConfig`); a rank at or above it raises a
clear error, never a silent cap. The shipped ``cpu`` weights have ``max_nodes = 5``; ``N`` up to
32 needs a model built with ``max_nodes = 32``, whose rows ``5..31`` are untrained when it was
trained on groups of 3 to 5. ``ranks="shared"`` maps every non-origin node to rank 1 (a trained
row): training draws a random node order, so ranks ``1..N-1`` only say "not the origin", and
this keeps every embedding row in use a trained one whatever ``N`` (an extrapolation all the
same: the model never saw more than its training sizes).

**Memory.** The first pass keeps its ``L`` per-layer edge features, ``L · E₁ · 2W · D`` floats
for ``E₁`` first-pass edges: at ``N = 32``, ``first_pass="edges"`` with the ``cpu`` preset
(``W = 64``, ``D = 128``, ``L = 3``) that is ~200 MB, with the ``paper`` preset (``W = 256``,
``D = 256``, ``L = 6``) ~3 GB; ``"descriptor"`` keeps ``E₁ ≈ N · 2 · candidates``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor
from torch_geometric.utils import to_undirected

from .data.groups import complete_edge_index
from .geometry.frames import vec4_to_pose
from .inference import (
    GroupPrediction, as_images, check_group, node_boundary, origin_ranks, pair_covis_matrix, select_origin,
)
from .models.graphcovis import GraphCoVis

__all__ = [
    "SparseGroupPrediction",
    "knn_edge_index",
    "descriptor_scores",
    "sparse_node_ranks",
    "predict_group_sparse",
]

FIRST_PASSES = ("edges", "descriptor")
RANK_MODES = ("exact", "shared")


@dataclass
class SparseGroupPrediction(GroupPrediction):
    """:class:`~graph_covis_pyg.inference.GroupPrediction` of :func:`predict_group_sparse`, plus:

    Attributes:
        edge_index: ``[2, E]`` the k-NN edge set the node passes ran on.
        scored: ``[N, N]`` bool, pairs with a predicted co-visibility (the first-pass edges);
            ``covis`` is 0 elsewhere (diagonal: 1 and ``True``).
    """

    edge_index: np.ndarray | None = None
    scored: np.ndarray | None = None


def knn_edge_index(scores: Tensor | np.ndarray, k: int) -> Tensor:
    """Directed k-nearest-neighbour edge set of ``N`` nodes from pair scores.

    Node ``i`` receives an edge from each of its ``k`` highest-scoring partners ``j``
    (``scores[i, j]``, ``j != i``; ties: the lowest index), then every edge's reverse is added,
    so that each edge's last ``W`` dense tokens (the target's columns toward the source) have
    labels and the graph is symmetric. Hence: no self loops, no duplicates, every node has at
    least ``min(k, N - 1)`` in-edges (more where it is among others' top ``k``), and
    ``k >= N - 1`` gives the complete graph in the order of
    :func:`~graph_covis_pyg.data.groups.complete_edge_index` (sorted by source, then target;
    every output is sorted so).

    Partners scored ``-inf`` are never chosen (a node with fewer than ``k`` finite partners gets
    those it has): this restricts the choice to a candidate set.

    Args:
        scores: ``[N, N]`` pair scores (e.g. predicted co-visibility in [0, 1]); the diagonal is
            ignored.
        k: neighbours per node, ``>= 1``.

    Returns:
        ``edge_index [2, E]`` long, ``E <= 2 N k``.
    """
    s = torch.as_tensor(scores).detach().to("cpu", torch.float64)
    if s.dim() != 2 or s.shape[0] != s.shape[1] or s.shape[0] < 2:
        raise ValueError(f"scores: expected a square [N, N] matrix with N >= 2, got {list(s.shape)}")
    if bool(torch.isnan(s).any()):
        raise ValueError("scores: contains NaN")
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
        raise ValueError(f"k: expected an integer >= 1, got {k!r}")
    n = s.shape[0]
    kk = min(int(k), n - 1)
    s = s.clone()
    s.fill_diagonal_(-torch.inf)
    top = torch.sort(s, dim=1, descending=True, stable=True)
    src = top.indices[:, :kk].reshape(-1)
    dst = torch.arange(n).repeat_interleave(kk)
    keep = torch.isfinite(top.values[:, :kk].reshape(-1))
    return to_undirected(torch.stack([src[keep], dst[keep]]), num_nodes=n)


def descriptor_scores(psi: Tensor) -> Tensor:
    """Cheap pair scores ``[N, N]`` in [-1, 1]: cosine similarity of the column-mean of
    ``ψ [N, W, D]`` (invariant to rolling a panorama; ``O(N² D)``)."""
    if psi.dim() != 3:
        raise ValueError(f"psi: expected shape [N, W, D], got {list(psi.shape)}")
    g = F.normalize(psi.float().mean(dim=1), dim=-1)
    return g @ g.t()


def sparse_node_ranks(n: int, origin: int, mode: str = "exact") -> Tensor:
    """``node_rank [N]`` with ``origin`` at rank 0.

    ``"exact"``: the others at ``1..N-1`` in input order (as ``predict_group``); ``"shared"``:
    every other node at rank 1 (see the module docstring).
    """
    if mode not in RANK_MODES:
        raise ValueError(f"ranks: expected one of {RANK_MODES}, got {mode!r}")
    if mode == "exact":
        return origin_ranks(n, origin)
    rank = torch.ones(n, dtype=torch.long)
    rank[origin] = 0
    return rank


def _positions(sub: Tensor, full: Tensor, n: int) -> Tensor:
    """Column of each edge of ``sub [2, E']`` in ``full [2, E]`` (sorted by ``s * n + t``)."""
    key = full[0] * n + full[1]
    skey = sub[0] * n + sub[1]
    pos = torch.searchsorted(key, skey)
    if bool((pos >= key.numel()).any()) or not bool((key[pos.clamp(max=key.numel() - 1)] == skey).all()):
        raise RuntimeError("k-NN edge set is not a subset of the first-pass edges")  # a bug, not user input
    return pos


@torch.inference_mode()
def predict_group_sparse(
    model: GraphCoVis,
    images: Tensor | Sequence[np.ndarray],
    k: int = 4,
    *,
    first_pass: str = "edges",
    candidates: int | None = None,
    ranks: str = "exact",
) -> SparseGroupPrediction:
    """Graph-CoVis poses of a (large) group on a k-NN edge set, in two passes (module docstring).

    Args:
        model: a :class:`GraphCoVis` (put in eval mode here).
        images: ``[N, 3, H, 2H]`` uint8 (or float in [0, 1]) panoramas, or a list of arrays.
        k: partners per node of the message-passing edge set (:func:`knn_edge_index`).
        first_pass: ``"edges"`` (all pairs, exact scores) or ``"descriptor"`` (candidates by
            ψ similarity, then the edge stack on them).
        candidates: ``"descriptor"`` only: candidates per node (default ``2 k``, at least ``k``).
        ranks: ``"exact"`` (ranks ``0..N-1``, needs ``N <= max_nodes``) or ``"shared"``
            (non-origin nodes share rank 1; any ``N``).

    Returns:
        :class:`SparseGroupPrediction` (``hypotheses`` is ``None``: only the chosen origin runs).
    """
    if first_pass not in FIRST_PASSES:
        raise ValueError(f"first_pass: expected one of {FIRST_PASSES}, got {first_pass!r}")
    if ranks not in RANK_MODES:
        raise ValueError(f"ranks: expected one of {RANK_MODES}, got {ranks!r}")
    model.eval()
    images = as_images(images)
    n = check_group(images)
    if ranks == "exact" and n > model.cfg.max_nodes:
        raise ValueError(
            f"images: {n} panoramas but the model's node embedding has max_nodes="
            f"{model.cfg.max_nodes} rows (GraphCoVisConfig.max_nodes); use a model built with "
            f"max_nodes >= {n} or ranks='shared'"
        )
    device = next(model.parameters()).device
    psi = model.features(images.to(device))
    if first_pass == "edges":
        ei1 = complete_edge_index(n)
    else:
        c = max(int(k), 2 * int(k) if candidates is None else int(candidates))
        ei1 = knn_edge_index(descriptor_scores(psi), c)
    ei1 = ei1.to(device)
    edges = model.edge_stack(psi, ei1)
    dense = model.dense_head(edges[-1])
    covis = pair_covis_matrix(dense["covis_logit"], ei1, n)
    scored = np.eye(n, dtype=bool)
    scored[ei1[0].cpu().numpy(), ei1[1].cpu().numpy()] = True
    scored |= scored.T
    ei = knn_edge_index(np.where(scored, covis, -np.inf), k).to(device)
    pos = _positions(ei, ei1, n)
    origin = select_origin(covis)
    rank = sparse_node_ranks(n, origin, ranks).to(device)
    pose = model.forward_nodes(psi, ei, rank, [e[pos] for e in edges])
    poses = vec4_to_pose(pose.double().cpu().numpy())
    poses[origin] = 0.0  # the origin's own pose is the identity by definition
    return SparseGroupPrediction(
        poses, origin, covis, node_boundary(dense["boundary"], ei1, n), hypotheses=None,
        method="graphcovis", edge_index=ei.cpu().numpy(), scored=scored,
    )
