"""Inference: poses of a group of panoramas with Graph-CoVis (origin selection) or with
CoVisPose on every pair followed by a baseline (greedy spanning tree, pose graph optimisation),
and, with feature matches (:mod:`graph_covis_pyg.matching`), Matches + PGO
(:func:`predict_matches`) and the Hybrid of Graph-CoVis and matches (:func:`predict_hybrid`).

All results are :class:`GroupPrediction`: poses ``origin_T_i`` (x, y in metres, yaw in radians)
in the chosen origin's pano frame (:mod:`graph_covis_pyg.geometry.frames`).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np
import torch
from torch import Tensor
from torch_geometric.data import Batch, Data

from .data.groups import complete_edge_index
from .geometry.alignment import align_poses
from .geometry.frames import vec4_to_pose
from .models.covispose import CoVisPose
from .models.graphcovis import GraphCoVis
from .posegraph.matches import DEFAULT_PARAMS, HybridInfo, MatchGraphInfo, MatchGraphParams, hybrid_pose_graph, match_pose_graph
from .posegraph.measurements import MatchEdge, PairPredictions
from .posegraph.origin import in_origin_frame, select_origin
from .posegraph.pgo import pose_graph_optimization
from .posegraph.tree import greedy_spanning_tree

__all__ = ["GroupPrediction", "predict_group", "covispose_pairs", "predict_baseline", "pair_covis_matrix",
           "origin_ranks", "select_origin", "average_hypotheses", "predict_matches", "predict_hybrid",
           "match_score_matrix"]


@dataclass
class GroupPrediction:
    """Poses of one group.

    Attributes:
        poses: ``[N, 3]`` ``origin_T_i`` = (x m, y m, yaw rad); ``poses[origin] == 0``.
        origin: index (in input order) of the panorama whose frame the poses are in.
        covis: ``[N, N]`` predicted pair co-visibility in [0, 1] (symmetric, diagonal 1).
        boundary: ``[N, W]`` predicted floor-wall boundary elevation of each column (radians).
        hypotheses: Graph-CoVis only: ``[N, N, 3]``, row ``o`` = the poses predicted with
            panorama ``o`` as origin (before selection or averaging).
        method: ``"graphcovis"``, ``"greedy"``, ``"pgo"``, ``"matches"`` or ``"hybrid"``.
        matching: ``"matches"`` and ``"hybrid"`` only: what the matches gave
            (:class:`~graph_covis_pyg.posegraph.MatchGraphInfo` from :func:`predict_matches`,
            :class:`~graph_covis_pyg.posegraph.HybridInfo` from :func:`predict_hybrid`).
        snapped: ``+manhattan`` methods only: ``[N]`` bool, the panoramas whose yaw the Manhattan
            snap set (:mod:`graph_covis_pyg.posegraph.snap`).
        manhattan: ``+manhattan`` methods only: each panorama's
            :class:`~graph_covis_pyg.geometry.manhattan.ManhattanYaw` (or ``None``), the snap's input.
    """

    poses: np.ndarray
    origin: int
    covis: np.ndarray
    boundary: np.ndarray
    hypotheses: np.ndarray | None = None
    method: str = "graphcovis"
    matching: MatchGraphInfo | HybridInfo | None = None
    snapped: np.ndarray | None = None
    manhattan: list | None = None


def as_images(images: Tensor | Sequence[np.ndarray]) -> Tensor:
    """``[N, 3, H, 2H]`` uint8 tensor of a tensor (as is) or of a sequence of ``[3, H, 2H]`` arrays."""
    if isinstance(images, Tensor):
        return images
    return torch.from_numpy(np.stack([np.asarray(im) for im in images]))


def check_group(images: Tensor, name: str = "images") -> int:
    """Number of panoramas ``N`` of ``images [N, 3, H, 2H]``; ``ValueError`` naming ``name`` otherwise."""
    if images.dim() != 4 or images.shape[1] != 3 or images.shape[3] != 2 * images.shape[2]:
        raise ValueError(f"{name}: expected [N, 3, H, 2H] panoramas, got {list(images.shape)}")
    n = images.shape[0]
    if n < 2:
        raise ValueError(f"{name}: a group needs at least 2 panoramas, got {n}")
    return n


def pair_covis_matrix(covis_logit: Tensor, edge_index: Tensor, num_nodes: int) -> np.ndarray:
    """Predicted pair co-visibility ``[N, N]`` from per-edge dense logits ``[E, 2W]``.

    The score of pair ``{s, t}`` is the mean co-visibility probability over every column
    estimate of that pair: both halves of edge ``(s, t)`` and of ``(t, s)`` when present, the
    same definition as the ground-truth score (mean of ``covis_st`` and ``covis_ts``).
    """
    prob = torch.sigmoid(covis_logit.float()).mean(dim=1).cpu().numpy()  # [E]
    acc = np.zeros((num_nodes, num_nodes))
    cnt = np.zeros((num_nodes, num_nodes))
    for (s, t), p in zip(edge_index.t().tolist(), prob):
        acc[s, t] += p
        acc[t, s] += p
        cnt[s, t] += 1
        cnt[t, s] += 1
    out = np.divide(acc, cnt, out=np.zeros_like(acc), where=cnt > 0)
    np.fill_diagonal(out, 1.0)
    return out


def _hypothesis_batch(psi: Tensor, edge_index: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """``N`` copies of the group, copy ``o`` with panorama ``o`` at rank 0 (the origin) and the
    others at ranks ``1..N-1`` in input order. Returns ``(psi [N*N, W, D], edge_index, node_rank)``."""
    n = psi.shape[0]
    data = []
    for o in range(n):
        rank = torch.empty(n, dtype=torch.long)
        others = [i for i in range(n) if i != o]
        rank[o] = 0
        rank[others] = torch.arange(1, n)
        data.append(Data(edge_index=edge_index, node_rank=rank, num_nodes=n))
    b = Batch.from_data_list(data)
    return psi.repeat(n, 1, 1), b.edge_index.to(psi.device), b.node_rank.to(psi.device)


@torch.inference_mode()
def predict_group(
    model: GraphCoVis, images: Tensor | Sequence[np.ndarray], *, edge_index: Tensor | None = None,
    hypotheses: str = "selected", origins: str = "select",
) -> GroupPrediction:
    """Graph-CoVis poses of one group with origin selection (paper §3.7).

    ψ is computed once per panorama; the ``N`` origin hypotheses (panorama ``o`` placed first)
    run as one batched graph; the hypothesis whose origin has the highest mean predicted
    co-visibility with the other panoramas is kept (ties: the lowest index).

    Args:
        model: a :class:`GraphCoVis` (put in eval mode here).
        images: ``[N, 3, H, 2H]`` uint8 (or float in [0, 1]) panoramas at the model's size,
            or a list of ``[3, H, 2H]`` arrays.
        edge_index: optional edge set ``[2, E]`` of one group (default: complete).
        hypotheses: how the origin hypotheses run (all three give the same poses, origin,
            co-visibility and boundary, to float rounding):

            * ``"all"``: the ``N`` hypotheses as one batched graph of ``N`` relabelled copies
              (the reference: every layer, edges included, runs ``N`` times);
            * ``"shared"``: all ``N`` hypotheses, but the edge stack (EFMs) and the dense head
              run once, since edges never read node features; only the node passes are batched;
            * ``"selected"``: edge stack and dense head once, the origin chosen from their
              co-visibility, then the node passes for that origin only (about the cost of one
              forward; the default); ``GroupPrediction.hypotheses`` is then ``None``.
        origins: how the hypotheses become one answer:

            * ``"select"``: the paper's rule, the selected origin's hypothesis (the default);
            * ``"average"``: every hypothesis moved onto the selected one and averaged
              (:func:`average_hypotheses`); not in the paper. It needs all ``N`` hypotheses,
              so ``hypotheses="selected"`` runs as ``"shared"``. The poses stay in the
              selected origin's frame.

    Returns:
        :class:`GroupPrediction` (``hypotheses`` filled unless ``hypotheses="selected"``).
    """
    if hypotheses not in ("all", "shared", "selected"):
        raise ValueError(f"hypotheses: expected 'all', 'shared' or 'selected', got {hypotheses!r}")
    if origins not in ("select", "average"):
        raise ValueError(f"origins: expected 'select' or 'average', got {origins!r}")
    if origins == "average":
        pred = predict_group(model, images, edge_index=edge_index,
                             hypotheses="shared" if hypotheses == "selected" else hypotheses)
        pred.poses = average_hypotheses(pred.hypotheses, pred.origin)
        return pred
    model.eval()
    images = as_images(images)
    n = check_group(images)
    device = next(model.parameters()).device
    psi = model.features(images.to(device))
    ei = complete_edge_index(n) if edge_index is None else edge_index
    if hypotheses != "all":
        return _predict_shared_edges(model, psi, ei.to(device), hypotheses == "selected")
    psi_b, ei_b, rank_b = _hypothesis_batch(psi, ei.to(device))
    out = model.forward_features(psi_b, ei_b, rank_b)
    hyp = vec4_to_pose(out["pose"].double().cpu().numpy()).reshape(n, n, 3)
    idx = np.arange(n)
    hyp[idx, idx] = 0.0  # the origin's own pose is the identity by definition (not supervised)
    e = ei.shape[1]
    # Edge features depend on edges only, so hypothesis 0's dense outputs serve all.
    covis = pair_covis_matrix(out["covis_logit"][:e], ei, n)
    origin = select_origin(covis)
    boundary = node_boundary(out["boundary"][:e], ei, n)
    return GroupPrediction(hyp[origin], origin, covis, boundary, hypotheses=hyp, method="graphcovis")


def origin_ranks(n: int, origin: int) -> Tensor:
    """``node_rank [N]`` of the hypothesis with panorama ``origin`` first: rank 0 for the origin,
    ranks ``1..N-1`` for the others in input order (as one copy of :func:`_hypothesis_batch`)."""
    rank = torch.empty(n, dtype=torch.long)
    rank[origin] = 0
    rank[[i for i in range(n) if i != origin]] = torch.arange(1, n)
    return rank


def average_hypotheses(hypotheses: np.ndarray, origin: int) -> np.ndarray:
    """One set of poses from all ``N`` origin hypotheses (a test-time ensemble; not in the paper).

    Every hypothesis ``[N, 3]`` is moved by the least-squares SE(2) alignment of its positions
    onto the ``origin``'s hypothesis, then positions are averaged and yaws circular-averaged,
    per panorama (further rounds, aligning onto the average, changed the default benchmark's
    ARE by at most 0.02°). The result is re-expressed in ``origin``'s frame. Because the evaluation
    aligns with the same kind of motion, it scores the average, not the frame it is written in.

    Args:
        hypotheses: ``[N, N, 3]``, row ``o`` = poses (x m, y m, yaw rad) with panorama ``o``
            as origin.
        origin: index of the reference hypothesis and of the output frame.

    Returns:
        ``[N, 3]`` poses ``origin_T_i``; ``poses[origin] == 0``.
    """
    hyp = np.asarray(hypotheses, dtype=np.float64)
    n = hyp.shape[0]
    if hyp.shape != (n, n, 3) or not 0 <= origin < n:
        raise ValueError(f"expected hypotheses [N, N, 3] and 0 <= origin < N, got {hyp.shape} and origin {origin}")
    moved = np.stack([align_poses(h, hyp[origin]) for h in hyp])
    mean = np.concatenate([moved[..., :2].mean(0),
                           np.arctan2(np.sin(moved[..., 2]).mean(0), np.cos(moved[..., 2]).mean(0))[:, None]], -1)
    return in_origin_frame(mean, origin)


def _predict_shared_edges(model: GraphCoVis, psi: Tensor, ei: Tensor, selected_only: bool) -> GroupPrediction:
    """``predict_group`` with the edge stack run once (``hypotheses="shared"|"selected"``)."""
    n = psi.shape[0]
    edges = model.edge_stack(psi, ei)
    dense = model.dense_head(edges[-1])
    covis = pair_covis_matrix(dense["covis_logit"], ei, n)
    origin = select_origin(covis)
    boundary = node_boundary(dense["boundary"], ei, n)
    if selected_only:
        pose = model.forward_nodes(psi, ei, origin_ranks(n, origin).to(psi.device), edges)
        poses = vec4_to_pose(pose.double().cpu().numpy())
        poses[origin] = 0.0
        return GroupPrediction(poses, origin, covis, boundary, hypotheses=None, method="graphcovis")
    psi_b, ei_b, rank_b = _hypothesis_batch(psi, ei)
    pose = model.forward_nodes(psi_b, ei_b, rank_b, [e.repeat(n, 1, 1) for e in edges])
    hyp = vec4_to_pose(pose.double().cpu().numpy()).reshape(n, n, 3)
    idx = np.arange(n)
    hyp[idx, idx] = 0.0
    return GroupPrediction(hyp[origin], origin, covis, boundary, hypotheses=hyp, method="graphcovis")


def node_boundary(boundary: Tensor, edge_index: Tensor, n: int) -> np.ndarray:
    """Per-node boundary ``[N, W]``: mean of the first-half estimates over the node's out-edges."""
    w = boundary.shape[1] // 2
    b = boundary[:, :w].float().cpu().numpy()
    out = np.zeros((n, w))
    cnt = np.zeros(n)
    for k, s in enumerate(edge_index[0].tolist()):
        out[s] += b[k]
        cnt[s] += 1
    return out / np.maximum(cnt, 1)[:, None]


@torch.inference_mode()
def covispose_pairs(model: CoVisPose, images: Tensor | Sequence[np.ndarray]) -> tuple[PairPredictions, np.ndarray]:
    """CoVisPose on every ordered pair of a group, ψ computed once per panorama.

    Returns:
        ``(PairPredictions, boundary [N, W])``: ``rel_pose[i, j]`` = predicted ``i_T_j``,
        ``score[i, j]`` = mean predicted co-visibility over the pair's ``2W`` tokens.
    """
    model.eval()
    images = as_images(images)
    n = check_group(images)
    device = next(model.parameters()).device
    feat = model.features(images.to(device))
    ei = complete_edge_index(n)
    out = model.forward_features(feat[ei[0]], feat[ei[1]])
    rel = np.zeros((n, n, 3))
    score = np.eye(n)
    poses = vec4_to_pose(out["pose"].double().cpu().numpy())
    prob = torch.sigmoid(out["covis_logit"].float()).mean(1).cpu().numpy()
    for k, (i, j) in enumerate(ei.t().tolist()):
        rel[i, j] = poses[k]
        score[i, j] = prob[k]
    return PairPredictions(rel_pose=rel, score=score), node_boundary(out["boundary"], ei, n)


def predict_baseline(
    model: CoVisPose, images: Tensor | Sequence[np.ndarray], method: str = "pgo",
    pairs: tuple[PairPredictions, np.ndarray] | None = None,
) -> GroupPrediction:
    """CoVisPose + greedy spanning tree (``"greedy"``) or + pose graph optimisation (``"pgo"``).

    The origin is chosen by the same rule as Graph-CoVis's, on CoVisPose's predicted scores, so
    that both report poses in a comparable frame. ``pairs`` reuses :func:`covispose_pairs`'s
    output (the benchmark runs both baselines from one set of pair predictions).
    """
    if method not in ("greedy", "pgo"):
        raise ValueError(f"method: expected 'greedy' or 'pgo', got {method!r}")
    pred, boundary = pairs if pairs is not None else covispose_pairs(model, images)
    covis = pred.pair_score()
    np.fill_diagonal(covis, 1.0)
    origin = select_origin(covis)
    poses, _ = greedy_spanning_tree(pred, origin=origin)
    if method == "pgo":
        poses = pose_graph_optimization(pred, origin=origin, init=poses)
    return GroupPrediction(poses, origin, covis, boundary, method=method)


def match_score_matrix(n: int, edges: Sequence[MatchEdge], params: MatchGraphParams = DEFAULT_PARAMS) -> np.ndarray:
    """A co-visibility stand-in from feature matches, ``[N, N]`` in [0, 1]: ``k / (k + min_inliers)``
    for a pair with ``k`` solver inliers and ``params.min_inliers`` (0.5 at the factor threshold),
    0 for unmatched pairs, 1 on the diagonal."""
    out = np.eye(n)
    for e in edges:
        v = e.num_inliers / (e.num_inliers + params.min_inliers)
        out[e.i, e.j] = out[e.j, e.i] = max(out[e.i, e.j], v)
    return out


def predict_matches(n: int, edges: Sequence[MatchEdge], width: int = 256,
                    params: MatchGraphParams = DEFAULT_PARAMS) -> GroupPrediction:
    """Matches + PGO: poses of a group from feature-match relative poses alone
    (:func:`~graph_covis_pyg.posegraph.match_pose_graph`; the origin is the panorama with the most
    inliers). Panoramas no match connects to the origin are put at the origin's pose;
    ``matching.connected`` says which are connected.

    Args:
        n: number of panoramas.
        edges: :class:`~graph_covis_pyg.posegraph.MatchEdge` per matched pair
            (:func:`graph_covis_pyg.matching.match_edges`).
        width: columns of the (empty, NaN) boundary array, for plotting (default: 256).
        params: the match pose graph's settings.

    Returns:
        :class:`GroupPrediction` with ``covis`` from :func:`match_score_matrix`.
    """
    poses, info = match_pose_graph(n, list(edges), params=params)
    return GroupPrediction(poses, info.origin, match_score_matrix(n, edges, params),
                           np.full((n, width), np.nan), method="matches", matching=info)


def predict_hybrid(graphcovis: GroupPrediction, edges: Sequence[MatchEdge],
                   params: MatchGraphParams = DEFAULT_PARAMS) -> GroupPrediction:
    """Hybrid: a Graph-CoVis prediction refined with feature matches
    (:func:`~graph_covis_pyg.posegraph.hybrid_pose_graph`), in the same origin's frame; the
    Graph-CoVis poses unchanged where no pair has enough inliers (``matching.contributed``
    is then ``False``).

    Args:
        graphcovis: :func:`predict_group`'s prediction of the group.
        edges: :class:`~graph_covis_pyg.posegraph.MatchEdge` per matched pair.
        params: the match pose graph's settings.
    """
    poses, info = hybrid_pose_graph(graphcovis.poses, graphcovis.covis, graphcovis.origin, list(edges), params)
    return GroupPrediction(poses, graphcovis.origin, graphcovis.covis, graphcovis.boundary,
                           hypotheses=None, method="hybrid", matching=info)


def predict_geometric(graphcovis: GroupPrediction, manhattan: Sequence[Any], matches: Mapping[tuple[int, int], Any],
                      camera_heights: Sequence[float] | float, params: Any = None,
                      method: str = "geometric", evidence: Sequence[Any] | None = None) -> GroupPrediction:
    """The geometric solver (:func:`~graph_covis_pyg.posegraph.geometric.geometric_pose_graph`):
    rotations from the panoramas' lines and matches, translations from matches under them, the
    Graph-CoVis prediction where geometry says nothing or where its poses fit the panoramas'
    floor-wall boundaries (Graph-CoVis's) better (the layout check); in Graph-CoVis's origin frame.

    Args:
        graphcovis: :func:`predict_group`'s prediction of the group (the fallback and weak prior).
        manhattan: each panorama's :class:`~graph_covis_pyg.geometry.manhattan.ManhattanYaw` (or ``None``).
        matches: ``{(i, j): PairMatches}`` of the matched pairs
            (:func:`graph_covis_pyg.matching.edges.match_group_pairs`).
        camera_heights: ``[N]`` or one camera height above the floor (metres).
        params: :class:`~graph_covis_pyg.posegraph.geometric.GeometricParams` (default: the shipped ones).
        method: the prediction's method name.
        evidence: the pairs' precomputed evidence (default: measured here).
    """
    from .posegraph.geometric import DEFAULT_GEOMETRIC, geometric_pose_graph

    poses, info = geometric_pose_graph(graphcovis.poses, graphcovis.covis, graphcovis.origin, list(manhattan), matches,
                                       camera_heights, DEFAULT_GEOMETRIC if params is None else params,
                                       evidence=evidence, boundary=graphcovis.boundary)
    return GroupPrediction(poses, graphcovis.origin, graphcovis.covis, graphcovis.boundary, hypotheses=None,
                           method=method, matching=info, manhattan=list(manhattan))

