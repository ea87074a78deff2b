"""Pose-graph optimisation with GTSAM ``Pose2``: the PGO baseline and the one Levenberg–Marquardt
solve every pose graph of the package runs.

GTSAM is imported on the first call, never at import, so that importing the greedy baseline (and
inference) does not load it.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import networkx as nx
import numpy as np

from .measurements import PairPredictions
from .origin import check_origin, in_origin_frame
from .tree import greedy_spanning_tree, measurement_edges

if TYPE_CHECKING:
    import gtsam

__all__ = ["PRIOR_SIGMAS", "BETWEEN_SIGMAS", "LM_MAX_ITERATIONS", "LM_RELATIVE_ERROR_TOL", "pose2", "robust_noise",
           "solve", "pose_graph_optimization"]

#: Prior sigmas on a component's anchor, Pose2 order (x m, y m, theta rad).
PRIOR_SIGMAS = (0.2, 0.2, 0.1)
#: Between-factor sigmas of PGO, Pose2 order (x m, y m, theta rad).
BETWEEN_SIGMAS = (0.3, 0.3, 0.3)
#: Levenberg–Marquardt settings of every solve (:func:`solve`).
LM_MAX_ITERATIONS = 1000
LM_RELATIVE_ERROR_TOL = 1e-5


def pose2(p: np.ndarray) -> "gtsam.Pose2":
    """``gtsam.Pose2`` of a pose ``[3]`` (x m, y m, yaw rad)."""
    import gtsam

    return gtsam.Pose2(float(p[0]), float(p[1]), float(p[2]))


def robust_noise(kernel: str, width: float, cov: np.ndarray) -> "gtsam.noiseModel.Robust":
    """A Gaussian noise model of covariance ``cov [3, 3]`` behind a ``"cauchy"`` or ``"huber"``
    M-estimator of ``width`` (in whitened units)."""
    import gtsam

    est = gtsam.noiseModel.mEstimator
    kind = {"cauchy": est.Cauchy, "huber": est.Huber}[kernel]
    return gtsam.noiseModel.Robust.Create(kind.Create(width), gtsam.noiseModel.Gaussian.Covariance(cov))


def solve(graph: "gtsam.NonlinearFactorGraph", init: np.ndarray) -> tuple[np.ndarray, float]:
    """Levenberg–Marquardt (at most :data:`LM_MAX_ITERATIONS` iterations, relative error tolerance
    :data:`LM_RELATIVE_ERROR_TOL`, GTSAM's other defaults) on ``graph`` of keys ``0..N-1`` from
    ``init [N, 3]``.

    Returns:
        ``(world [N, 3], error)``: the solved poses in ``init``'s frame and the graph's final error.
    """
    import gtsam

    values = gtsam.Values()
    for k in range(init.shape[0]):
        values.insert(k, pose2(init[k]))
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(LM_MAX_ITERATIONS)
    params.setRelativeErrorTol(LM_RELATIVE_ERROR_TOL)
    result = gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()
    world = np.array([[p.x(), p.y(), p.theta()] for p in (result.atPose2(k) for k in range(init.shape[0]))])
    return world, float(graph.error(result))


def pose_graph_optimization(
    pred: PairPredictions,
    origin: int = 0,
    init: np.ndarray | None = None,
    min_score: float | None = None,
) -> np.ndarray:
    """Pose-graph optimisation baseline with GTSAM ``Pose2`` (paper §4.1 and its supplementary §C).

    Factors: a ``BetweenFactorPose2`` with measurement ``rel_pose[i, j]`` and
    sigmas :data:`BETWEEN_SIGMAS` (0.3 m, 0.3 m, 0.3 rad) for every ordered pair
    of :func:`~graph_covis_pyg.posegraph.tree.measurement_edges` (greedy tree edges plus all
    remaining pairs, each unordered pair once); a ``PriorFactorPose2`` with sigmas
    :data:`PRIOR_SIGMAS` (0.2 m, 0.2 m, 0.1 rad) on one anchor per connected
    component of the kept pairs, at the anchor's initial pose. The origin anchors
    its component; any other component (possible only with ``min_score``) is
    anchored at its lowest-index node, so it keeps its initial (greedy) placement
    relative to the origin, the only information left about it. Solved by :func:`solve`.

    The result is re-expressed in the origin's frame
    (:func:`~graph_covis_pyg.posegraph.origin.in_origin_frame`), so ``poses[origin] == (0, 0, 0)``
    exactly, the frame of Graph-CoVis and of the greedy baseline.

    Args:
        pred: pairwise predictions (``N`` panoramas).
        origin: output frame's node (default: ``0``).
        init: initial poses ``[N, 3]`` (x, y metres, yaw radians), in any common
            frame (default: ``None``, the greedy solution).
        min_score: drop pairs whose symmetric score is below this (default:
            ``None``, keep all).

    Returns:
        ``poses [N, 3]`` = ``origin_T_k`` (x, y metres, yaw radians in ``(-pi, pi]``).
    """
    import gtsam  # here, not at module level: GTSAM's import is slow and only the pose graphs need it

    check_origin(origin, pred.n)
    if init is None:
        init, _ = greedy_spanning_tree(pred, origin)
    init = np.asarray(init, dtype=np.float64)
    if init.shape != (pred.n, 3) or not np.isfinite(init).all():
        raise ValueError(f"init must be a finite [N, 3] = [{pred.n}, 3] array, got {init.shape}")

    edges = measurement_edges(pred, origin, min_score)
    between_noise = gtsam.noiseModel.Diagonal.Sigmas(np.array(BETWEEN_SIGMAS))
    prior_noise = gtsam.noiseModel.Diagonal.Sigmas(np.array(PRIOR_SIGMAS))

    graph = gtsam.NonlinearFactorGraph()
    for i, j in edges:
        graph.add(gtsam.BetweenFactorPose2(i, j, pose2(pred.rel_pose[i, j]), between_noise))
    components = nx.Graph()
    components.add_nodes_from(range(pred.n))
    components.add_edges_from(edges)
    for comp in nx.connected_components(components):
        anchor = origin if origin in comp else min(comp)
        graph.add(gtsam.PriorFactorPose2(anchor, pose2(init[anchor]), prior_noise))

    world, _ = solve(graph, init)
    return in_origin_frame(world, origin)
