r"""Pairwise-to-global baselines: greedy spanning tree and pose-graph optimisation.

Both take CoVisPose's pairwise predictions for one group of ``N`` panoramas
(:class:`PairPredictions`) and return global poses ``origin_T_k [N, 3]``
(x, y in metres, yaw in radians) in the **origin's frame**, the frame
Graph-CoVis predicts in (:mod:`graph_covis_pyg.geometry.frames`): the origin
node's pose is exactly ``(0, 0, 0)``.

SPEC §5 and the Graph-CoVis paper (§4.2):

* **Greedy spanning tree** (:func:`greedy_spanning_tree`): pairs sorted by
  predicted co-visibility, highest first, each added when it joins two
  components (Kruskal's maximum spanning tree), then relative poses chained
  from the origin along the tree.
* **PGO** (:func:`pose_graph_optimization`): GTSAM ``Pose2`` factor graph with
  a prior on the origin and a between factor per pair, solved by
  Levenberg–Marquardt from the greedy solution.
* **Matches + PGO** (:func:`match_pose_graph`) and **Hybrid** (:func:`hybrid_pose_graph`): pose
  graphs of feature-match relative poses (:class:`MatchEdge`, from
  :mod:`graph_covis_pyg.matching`), alone or added to Graph-CoVis's poses, with robust kernels.

Conventions shared by both:

* Pair score: the prediction gives a co-visibility score per ordered pair;
  the pair's score is the mean of both directions (:meth:`PairPredictions.pair_score`).
* Measurement direction: of the two predictions ``i_T_j`` and ``j_T_i`` of a
  pair, a baseline uses the one *from the node the greedy breadth-first
  traversal reaches first to the node it reaches later* (the origin is first).
  On a tree edge that is ``rel_pose[parent, child]``; the other direction is
  never used (not inverted, not averaged), so both baselines read exactly the
  same numbers.

This module is numpy + networkx + GTSAM only (no torch); GTSAM is imported on the first call
of :func:`pose_graph_optimization`, so that importing the greedy baseline (and inference) does
not load it.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Mapping

import networkx as nx
import numpy as np

from graph_covis_pyg.geometry.frames import rot2, se2_compose, se2_inverse, wrap_angle

if TYPE_CHECKING:
    import gtsam

__all__ = [
    "PairPredictions",
    "greedy_spanning_tree",
    "pose_graph_optimization",
    "measurement_edges",
    "PRIOR_SIGMAS",
    "BETWEEN_SIGMAS",
    "MatchEdge",
    "match_covariance",
    "match_pose_graph",
    "hybrid_pose_graph",
    "MATCH_MIN_INLIERS",
]

#: Prior sigmas on a component's anchor, Pose2 order (x m, y m, theta rad) (SPEC §5).
PRIOR_SIGMAS = (0.2, 0.2, 0.1)
#: Between-factor sigmas, Pose2 order (x m, y m, theta rad) (SPEC §5).
BETWEEN_SIGMAS = (0.3, 0.3, 0.3)
#: Levenberg–Marquardt settings (SPEC §5).
LM_MAX_ITERATIONS = 1000
LM_RELATIVE_ERROR_TOL = 1e-5


@dataclass
class PairPredictions:
    """Pairwise predictions of one group of ``N`` panoramas.

    Attributes:
        rel_pose: ``[N, N, 3]`` with ``rel_pose[i, j]`` the predicted ``i_T_j``
            = pose of pano ``j`` in pano ``i``'s frame (x, y metres, yaw radians).
            The diagonal is ignored.
        score: ``[N, N]`` predicted co-visibility of the ordered pair ``(i, j)``
            (in ``[0, 1]`` for CoVisPose; any finite value is accepted). Need not be
            symmetric: :meth:`pair_score` takes the mean of both directions.
            The diagonal is ignored.
    """

    rel_pose: np.ndarray
    score: np.ndarray

    def __post_init__(self) -> None:
        self.rel_pose = np.asarray(self.rel_pose, dtype=np.float64)
        self.score = np.asarray(self.score, dtype=np.float64)
        shape = self.rel_pose.shape
        if len(shape) != 3 or shape[0] != shape[1] or shape[2] != 3:
            raise ValueError(f"rel_pose must be [N, N, 3], got {self.rel_pose.shape}")
        n = self.rel_pose.shape[0]
        if n < 1:
            raise ValueError("a group needs at least one panorama")
        if self.score.shape != (n, n):
            raise ValueError(f"score must be [N, N] = [{n}, {n}], got {self.score.shape}")
        off = ~np.eye(n, dtype=bool)
        if not (np.isfinite(self.rel_pose[off]).all() and np.isfinite(self.score[off]).all()):
            raise ValueError("rel_pose and score must be finite off the diagonal (every pair predicted)")

    @property
    def n(self) -> int:
        """Number of panoramas ``N``."""
        return self.rel_pose.shape[0]

    def pair_score(self) -> np.ndarray:
        """Symmetric pair score ``[N, N]``: mean of ``score[i, j]`` and ``score[j, i]``; 0 on the diagonal."""
        sym = 0.5 * (self.score + self.score.T)
        np.fill_diagonal(sym, 0.0)
        return sym

    @classmethod
    def from_pairs(
        cls, n: int, pairs: Mapping[tuple[int, int], tuple[np.ndarray, float]]
    ) -> "PairPredictions":
        """Build from ``{(i, j): (i_T_j [3], score)}``.

        A pair given in one direction only gets the other by SE(2) inversion
        with the same score. Every unordered pair must be given at least once.

        Args:
            n: number of panoramas ``N``.
            pairs: ordered pair -> (predicted ``i_T_j`` (x m, y m, yaw rad), co-visibility score).
        """
        rel_pose = np.full((n, n, 3), np.nan)
        score = np.full((n, n), np.nan)
        for (i, j), (pose, s) in pairs.items():
            if not (0 <= i < n and 0 <= j < n) or i == j:
                raise ValueError(f"pair {(i, j)} is not a pair of distinct nodes in [0, {n})")
            rel_pose[i, j] = np.asarray(pose, dtype=np.float64).reshape(3)
            score[i, j] = float(s)
        for i in range(n):
            for j in range(n):
                if i != j and np.isnan(score[i, j]):
                    if np.isnan(score[j, i]):
                        raise ValueError(f"pair {(i, j)} is predicted in neither direction")
                    rel_pose[i, j] = se2_inverse(rel_pose[j, i])
                    score[i, j] = score[j, i]
        np.fill_diagonal(score, 0.0)
        rel_pose[np.arange(n), np.arange(n)] = 0.0
        return cls(rel_pose=rel_pose, score=score)


def _check_origin(origin: int, n: int) -> None:
    if not 0 <= origin < n:
        raise ValueError(f"origin must be in [0, {n}), got {origin}")


def _greedy_tree(pred: PairPredictions) -> list[tuple[int, int]]:
    """Unordered tree edges ``(i < j)`` in the order Kruskal accepts them (highest score first)."""
    sym = pred.pair_score()
    graph = nx.Graph()
    graph.add_nodes_from(range(pred.n))
    # Inserted in lexicographic order; networkx's Kruskal sorts with Python's stable
    # sort, so equal scores are taken in that order: ties resolve deterministically.
    for i in range(pred.n):
        for j in range(i + 1, pred.n):
            graph.add_edge(i, j, weight=sym[i, j])
    edges = nx.maximum_spanning_edges(graph, algorithm="kruskal", weight="weight", data=False)
    return [(min(u, v), max(u, v)) for u, v in edges]


def _bfs_from_origin(n: int, tree: list[tuple[int, int]], origin: int) -> list[tuple[int, int]]:
    """Tree edges as ``(parent, child)`` in breadth-first order from ``origin``."""
    graph = nx.Graph()
    graph.add_nodes_from(range(n))
    graph.add_edges_from(tree)
    return list(nx.bfs_edges(graph, origin, sort_neighbors=sorted))


def greedy_spanning_tree(
    pred: PairPredictions, origin: int = 0
) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """Greedy spanning-tree baseline (SPEC §5).

    Pairs are taken by symmetric predicted co-visibility (:meth:`PairPredictions.pair_score`),
    highest first; a pair becomes a tree edge when it joins two components
    (Kruskal's maximum spanning tree; equal scores are taken in lexicographic pair
    order). Poses are then chained from the origin along the tree,
    ``origin_T_child = origin_T_parent ∘ rel_pose[parent, child]``.

    Args:
        pred: pairwise predictions of the group (``N`` panoramas).
        origin: index of the node whose frame the output is in (default: ``0``).

    Returns:
        ``(poses, tree_edges)``: ``poses [N, 3]`` = ``origin_T_k`` (x, y metres,
        yaw radians in ``(-pi, pi]``), ``poses[origin] == (0, 0, 0)``;
        ``tree_edges``: the ``N - 1`` tree edges as ``(parent, child)`` in
        breadth-first order from the origin.
    """
    _check_origin(origin, pred.n)
    edges = _bfs_from_origin(pred.n, _greedy_tree(pred), origin)
    poses = np.zeros((pred.n, 3))
    for parent, child in edges:  # BFS order: a parent is placed before its children
        poses[child] = se2_compose(poses[parent], pred.rel_pose[parent, child])
    return poses, edges


def measurement_edges(
    pred: PairPredictions, origin: int = 0, min_score: float | None = None
) -> list[tuple[int, int]]:
    """Ordered pairs ``(i, j)`` whose prediction ``rel_pose[i, j]`` PGO uses, ``[E]``.

    One per unordered pair: the greedy tree edges as ``(parent, child)`` first,
    then the remaining pairs, each directed from the node the greedy
    breadth-first traversal reaches first (so ``min(rank)`` -> ``max(rank)``).

    Args:
        pred: pairwise predictions (``N`` panoramas).
        origin: origin node (sets the traversal order) (default: ``0``).
        min_score: drop pairs whose symmetric score is below this, tree edges
            included (default: ``None``, keep all).
    """
    _check_origin(origin, pred.n)
    tree = _bfs_from_origin(pred.n, _greedy_tree(pred), origin)
    rank = {origin: 0}
    for k, (_, child) in enumerate(tree, start=1):
        rank[child] = k
    in_tree = {frozenset(e) for e in tree}
    rest = []
    for i in range(pred.n):
        for j in range(i + 1, pred.n):
            if frozenset((i, j)) not in in_tree:
                rest.append((i, j) if rank[i] < rank[j] else (j, i))
    edges = tree + rest
    if min_score is not None:
        sym = pred.pair_score()
        edges = [(i, j) for i, j in edges if sym[i, j] >= min_score]
    return edges


def _pose2(p: np.ndarray) -> gtsam.Pose2:
    import gtsam

    return gtsam.Pose2(float(p[0]), float(p[1]), float(p[2]))


def pose_graph_optimization(
    pred: PairPredictions,
    origin: int = 0,
    init: np.ndarray | None = None,
    min_score: float | None = None,
) -> np.ndarray:
    """Pose-graph optimisation baseline with GTSAM ``Pose2`` (SPEC §5).

    Factors: a ``BetweenFactorPose2`` with measurement ``rel_pose[i, j]`` and
    sigmas :data:`BETWEEN_SIGMAS` (0.3 m, 0.3 m, 0.3 rad) for every ordered pair
    of :func:`measurement_edges` (greedy tree edges plus all remaining pairs,
    each unordered pair once); a ``PriorFactorPose2`` with sigmas
    :data:`PRIOR_SIGMAS` (0.2 m, 0.2 m, 0.1 rad) on one anchor per connected
    component of the kept pairs, at the anchor's initial pose. The origin anchors
    its component; any other component (possible only with ``min_score``) is
    anchored at its lowest-index node, so it keeps its initial (greedy) placement
    relative to the origin, the only information left about it. Solved by
    Levenberg–Marquardt (at most 1000 iterations, relative error tolerance 1e-5,
    GTSAM's other defaults).

    The result is re-expressed in the origin's frame,
    ``origin_T_k = inverse(X_origin) ∘ X_k``, so ``poses[origin] == (0, 0, 0)``
    exactly, the frame of Graph-CoVis and of :func:`greedy_spanning_tree`.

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
    import gtsam  # here, not at module level: GTSAM's import is slow and only PGO needs it

    _check_origin(origin, pred.n)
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
        graph.add(gtsam.BetweenFactorPose2(i, j, _pose2(pred.rel_pose[i, j]), between_noise))
    components = nx.Graph()
    components.add_nodes_from(range(pred.n))
    components.add_edges_from(edges)
    for comp in nx.connected_components(components):
        anchor = origin if origin in comp else min(comp)
        graph.add(gtsam.PriorFactorPose2(anchor, _pose2(init[anchor]), prior_noise))

    world, _ = _solve(graph, init)
    return _in_origin_frame(world, origin)


# ----------------------------------------------------------------------------
# Feature matches in the pose graph: Matches + PGO and Hybrid (the [matching] extra)
# ----------------------------------------------------------------------------
# The inlier threshold, the kernels and the Graph-CoVis prior below were chosen by a grid search on
# textured synthetic homes (``python -m datasets.synthetic --homes 30 --seed 5 --width 1024 --style
# real``, 24 groups of 3-5 panoramas: median ARE / ATE of both methods), never on real tours:
# inliers 10 / 15 / 25 / 40, match kernel 1 / 2 / 5 / none, prior sigmas x0.5 / 1 / 2, prior kernel
# Huber or Cauchy of width 1.5 / 5. The sigma floors and length sigmas are set by hand.
#: Fewest solver inliers for a pair to give a factor (:func:`match_pose_graph`, :func:`hybrid_pose_graph`).
MATCH_MIN_INLIERS = 25
#: Cauchy kernel width of the match factors, in units of their (whitened) sigmas.
MATCH_KERNEL = 2.0
#: Floors on a match factor's sigmas (radians): the solver's stds come from its residuals alone
#: and are overconfident for a few dozen inliers.
MATCH_MIN_YAW_SIGMA = float(np.radians(0.5))
MATCH_MIN_DIRECTION_SIGMA = float(np.radians(1.0))
#: Sigma of a floor-point baseline length: this share of the length plus MATCH_LENGTH_SIGMA_M.
MATCH_LENGTH_REL_SIGMA = 0.1
MATCH_LENGTH_SIGMA_M = 0.05
#: Baseline length (m) and its sigma (m) for a pair whose length no floor point gives (Matches +
#: PGO only; the hybrid takes Graph-CoVis's): direction and yaw constrain, the length barely.
MATCH_UNKNOWN_LENGTH_M = 2.0
MATCH_UNKNOWN_LENGTH_SIGMA_M = 2.0
#: Hybrid: sigmas (x m, y m, theta rad) of the between factors from Graph-CoVis's own poses on a
#: pair of co-visibility 1; a pair of predicted co-visibility ``c`` gets these over
#: ``max(c, HYBRID_MIN_COVIS)``.
HYBRID_GC_SIGMAS = (0.3, 0.3, 0.15)
HYBRID_MIN_COVIS = 0.1
#: Hybrid: kernel (``"cauchy"`` or ``"huber"``) and width (whitened units) of Graph-CoVis's
#: between factors, so that consistent matches can move a wrong prediction.
HYBRID_GC_KERNEL_TYPE = "cauchy"
HYBRID_GC_KERNEL = 5.0
#: Hybrid: sigma of a match factor's length taken from Graph-CoVis's translation, as a share of
#: that length (at least HYBRID_GC_LENGTH_SIGMA_M).
HYBRID_GC_LENGTH_REL_SIGMA = 0.3
HYBRID_GC_LENGTH_SIGMA_M = 0.2


@dataclass
class MatchEdge:
    """Relative pose of one pair from feature matches (up to the baseline length).

    Attributes:
        i, j: panoramas of the pair (the pose is of ``j`` in ``i``'s frame).
        yaw: yaw of ``i_T_j`` (radians).
        direction: ``[2]`` unit vector, the position of ``j`` in ``i``'s frame.
        num_inliers: matches consistent with the pose.
        yaw_std, direction_std: 1-sigma uncertainties (radians) of ``yaw`` and of the angle of
            ``direction``.
        length: baseline length ``|i_T_j[:2]|`` (metres) from floor points at the camera
            height, or ``None`` when too few floor points were matched.
    """

    i: int
    j: int
    yaw: float
    direction: np.ndarray
    num_inliers: int
    yaw_std: float
    direction_std: float
    length: float | None = None

    def __post_init__(self) -> None:
        d = np.asarray(self.direction, dtype=np.float64).reshape(2)
        self.direction = d / np.linalg.norm(d)

    def pose(self, length: float) -> np.ndarray:
        """``i_T_j [3]`` with baseline ``length`` (metres)."""
        return np.array([length * self.direction[0], length * self.direction[1], self.yaw])

    def reversed(self) -> "MatchEdge":
        """The same measurement as a pose of ``i`` in ``j``'s frame."""
        back = se2_inverse(self.pose(1.0))
        return MatchEdge(self.j, self.i, float(back[2]), back[:2], self.num_inliers, self.yaw_std,
                         self.direction_std, self.length)


def match_covariance(edge: MatchEdge, length: float, length_sigma: float) -> np.ndarray:
    """``[3, 3]`` covariance of a match factor ``i_T_j`` in the tangent space GTSAM's
    ``BetweenFactorPose2`` error lives in (translation in the measured ``j`` frame, then theta):
    ``length_sigma`` (m) along the baseline direction, ``length * direction_std`` across it,
    ``yaw_std`` on theta, each floored (:data:`MATCH_MIN_YAW_SIGMA`, :data:`MATCH_MIN_DIRECTION_SIGMA`)."""
    d = edge.direction
    nrm = np.array([-d[1], d[0]])
    across = max(length, 0.1) * max(edge.direction_std, MATCH_MIN_DIRECTION_SIGMA)
    cov_i = length_sigma**2 * np.outer(d, d) + across**2 * np.outer(nrm, nrm)
    r = rot2(-edge.yaw)
    cov = np.zeros((3, 3))
    cov[:2, :2] = r @ cov_i @ r.T
    cov[2, 2] = max(edge.yaw_std, MATCH_MIN_YAW_SIGMA) ** 2
    return cov


def _robust(kernel: str, width: float, cov: np.ndarray):
    import gtsam

    est = (gtsam.noiseModel.mEstimator.Cauchy if kernel == "cauchy" else gtsam.noiseModel.mEstimator.Huber).Create(width)
    return gtsam.noiseModel.Robust.Create(est, gtsam.noiseModel.Gaussian.Covariance(cov))


def _kept(edges: list[MatchEdge], n: int, min_inliers: int) -> list[MatchEdge]:
    out = []
    for e in edges:
        if not (0 <= e.i < n and 0 <= e.j < n) or e.i == e.j:
            raise ValueError(f"match edge {(e.i, e.j)} is not a pair of distinct nodes in [0, {n})")
        if e.num_inliers >= min_inliers:
            out.append(e)
    return out


def _solve(graph, init: np.ndarray) -> tuple[np.ndarray, float]:
    """Levenberg–Marquardt (SPEC §5 settings) on ``graph`` from ``init [N, 3]``: the world poses
    ``[N, 3]`` and the final graph error."""
    import gtsam

    values = gtsam.Values()
    for k in range(init.shape[0]):
        values.insert(k, _pose2(init[k]))
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(LM_MAX_ITERATIONS)
    params.setRelativeErrorTol(LM_RELATIVE_ERROR_TOL)
    result = gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()
    world = np.array([[p.x(), p.y(), p.theta()] for p in (result.atPose2(k) for k in range(init.shape[0]))])
    return world, float(graph.error(result))


def _in_origin_frame(world: np.ndarray, origin: int) -> np.ndarray:
    """``origin_T_k = inverse(X_origin) ∘ X_k`` of world poses ``[N, 3]``, yaw in ``(-pi, pi]``."""
    poses = se2_compose(se2_inverse(world[origin]), world)
    poses[origin] = 0.0  # exact, not 1e-17
    poses[:, 2] = wrap_angle(poses[:, 2])
    return poses


def _chain(n: int, origin: int, rel: dict[tuple[int, int], np.ndarray], weight: dict[tuple[int, int], float],
           without: tuple[int, int] | None = None) -> tuple[np.ndarray, np.ndarray, list[tuple[int, int]]]:
    """Poses chained from ``origin`` along the maximum-``weight`` spanning tree of the pairs in
    ``weight`` (``rel[(i, j)]`` = ``i_T_j``, both directions present), leaving out the pair
    ``without``. Returns ``(poses [N, 3], reached [N] bool, tree edges)``; unreached nodes sit at
    the origin's pose."""
    graph = nx.Graph()
    graph.add_nodes_from(range(n))
    for (i, j), w in weight.items():
        if without is None or {i, j} != set(without):
            graph.add_edge(i, j, weight=w)
    tree = nx.maximum_spanning_tree(graph, algorithm="kruskal")
    poses = np.zeros((n, 3))
    reached = np.zeros(n, dtype=bool)
    reached[origin] = True
    edges = list(nx.bfs_edges(tree, origin, sort_neighbors=sorted))
    for parent, child in edges:
        poses[child] = se2_compose(poses[parent], rel[(parent, child)])
        reached[child] = True
    return poses, reached, edges


def _tree_starts(n: int, origin: int, rel: dict[tuple[int, int], np.ndarray],
                 weight: dict[tuple[int, int], float]) -> tuple[list[np.ndarray], np.ndarray]:
    """Initial estimates for a robust pose graph: the poses chained along the maximum-weight
    spanning tree, then along the best tree without each of its edges in turn (so that one
    wrong pair in the tree does not decide the local minimum). Returns ``(inits, reached)``."""
    first, reached, tree = _chain(n, origin, rel, weight)
    starts = [first]
    for e in tree:
        alt, alt_reached, _ = _chain(n, origin, rel, weight, without=e)
        if np.array_equal(alt_reached, reached):
            starts.append(alt)
    return starts, reached


def match_pose_graph(
    n: int, edges: list[MatchEdge], origin: int | None = None, min_inliers: int = MATCH_MIN_INLIERS,
) -> tuple[np.ndarray, dict]:
    """Matches + PGO: global poses from feature-match relative poses alone (no learned model).

    Every pair with at least ``min_inliers`` solver inliers gives a GTSAM ``BetweenFactorPose2``
    ``i_T_j`` = (yaw, baseline direction x length) with the anisotropic covariance of
    :func:`match_covariance` (length from floor points: sigma :data:`MATCH_LENGTH_REL_SIGMA` of
    it + :data:`MATCH_LENGTH_SIGMA_M`; no floor points: :data:`MATCH_UNKNOWN_LENGTH_M` with sigma
    :data:`MATCH_UNKNOWN_LENGTH_SIGMA_M`) and a Cauchy kernel of width :data:`MATCH_KERNEL`;
    pairs below the threshold give none. A prior (:data:`PRIOR_SIGMAS`) holds the origin; the
    initial estimate chains the factors along their maximum-inlier spanning tree, and along the
    best tree without each of its edges in turn; Levenberg–Marquardt (as
    :func:`pose_graph_optimization`) runs from each and the solution of lowest robust cost is kept.

    Panoramas that no chain of factors connects to the origin have no measured pose: they are
    put at the origin's pose (zero motion, the reference row of that name), and
    ``info["connected"]`` says which they are.

    Args:
        n: number of panoramas ``N``.
        edges: :class:`MatchEdge` per pair (any subset, either direction, each pair at most once).
        origin: output frame's node (default: the panorama with the most inliers over its kept
            pairs; ties: the lowest index).
        min_inliers: fewest inliers for a factor (default: :data:`MATCH_MIN_INLIERS`).

    Returns:
        ``(poses [N, 3], info)``: ``origin_T_k`` (x m, y m, yaw rad); ``info`` has ``origin``,
        ``connected`` ([N] bool list), ``factors`` (pairs with a factor, ``[[i, j], ...]``).
    """
    import gtsam

    kept = _kept(edges, n, min_inliers)
    if origin is None:
        support = np.zeros(n)
        for e in kept:
            support[e.i] += e.num_inliers
            support[e.j] += e.num_inliers
        origin = int(np.argmax(support))
    _check_origin(origin, n)
    known = [e.length for e in kept if e.length is not None]
    rel, weight = {}, {}
    graph = gtsam.NonlinearFactorGraph()
    for e in kept:
        if e.length is not None:
            length, sigma = e.length, MATCH_LENGTH_REL_SIGMA * e.length + MATCH_LENGTH_SIGMA_M
        else:
            length, sigma = float(np.median(known)) if known else MATCH_UNKNOWN_LENGTH_M, MATCH_UNKNOWN_LENGTH_SIGMA_M
        meas = e.pose(length)
        graph.add(gtsam.BetweenFactorPose2(e.i, e.j, _pose2(meas),
                                           _robust("cauchy", MATCH_KERNEL, match_covariance(e, length, sigma))))
        rel[(e.i, e.j)], rel[(e.j, e.i)] = meas, se2_inverse(meas)
        weight[(e.i, e.j)] = float(e.num_inliers)
    starts, reached = _tree_starts(n, origin, rel, weight)
    info = {"origin": origin, "connected": reached.tolist(), "factors": [[e.i, e.j] for e in kept]}
    if not kept:
        return starts[0], info
    prior = gtsam.noiseModel.Diagonal.Sigmas(np.array(PRIOR_SIGMAS))
    graph.add(gtsam.PriorFactorPose2(origin, _pose2(np.zeros(3)), prior))
    # Unreached nodes appear in no factor: hold them where they are so that the system is determined.
    for k in np.flatnonzero(~reached):
        graph.add(gtsam.PriorFactorPose2(int(k), _pose2(np.zeros(3)), prior))
    world, _ = min((_solve(graph, init) for init in starts), key=lambda r: r[1])
    poses = _in_origin_frame(world, origin)
    poses[~reached] = 0.0  # the documented fallback, exactly
    return poses, info


def hybrid_pose_graph(
    poses: np.ndarray, covis: np.ndarray, origin: int, edges: list[MatchEdge],
    min_inliers: int = MATCH_MIN_INLIERS,
) -> tuple[np.ndarray, dict]:
    """Hybrid: Graph-CoVis's poses and co-visibility as priors, feature-match factors added.

    Factors: a ``BetweenFactorPose2`` per pair with Graph-CoVis's relative pose
    ``inverse(poses[i]) ∘ poses[j]`` and sigmas :data:`HYBRID_GC_SIGMAS` divided by the pair's
    predicted co-visibility (at least :data:`HYBRID_MIN_COVIS`), robust kernel
    :data:`HYBRID_GC_KERNEL_TYPE` of width :data:`HYBRID_GC_KERNEL`; a match factor (as
    :func:`match_pose_graph`'s, Cauchy kernel) per pair with at least ``min_inliers`` inliers, its length from floor points when there are
    some, else Graph-CoVis's translation norm with sigma :data:`HYBRID_GC_LENGTH_REL_SIGMA` of
    it (at least :data:`HYBRID_GC_LENGTH_SIGMA_M`); a prior on the origin. Levenberg–Marquardt
    runs from Graph-CoVis's poses and from the match factors chained along their maximum-inlier
    spanning tree (and that tree without each of its edges in turn; Graph-CoVis's relative
    poses for panoramas no match reaches), and the solution of lowest robust cost is kept, so
    that consistent matches can correct a wrong prediction while a wrong match is outweighed.
    Without a kept match factor the result is Graph-CoVis's poses unchanged.

    Args:
        poses: ``[N, 3]`` Graph-CoVis's ``origin_T_k`` (x m, y m, yaw rad).
        covis: ``[N, N]`` predicted pair co-visibility in ``[0, 1]``.
        origin: the output frame's node (Graph-CoVis's selected origin).
        edges: :class:`MatchEdge` per pair.
        min_inliers: fewest inliers for a match factor (default: :data:`MATCH_MIN_INLIERS`).

    Returns:
        ``(poses [N, 3], info)``: ``origin_T_k``; ``info`` has ``contributed`` (a match factor
        was added), ``factors`` (its pairs), ``start`` (``"graphcovis"`` or ``"matches"``, the
        initial estimate whose solution was kept).
    """
    import gtsam

    poses = np.asarray(poses, dtype=np.float64)
    n = poses.shape[0]
    covis = np.asarray(covis, dtype=np.float64)
    if poses.shape != (n, 3) or covis.shape != (n, n) or not np.isfinite(poses).all():
        raise ValueError(f"poses must be finite [N, 3] and covis [N, N], got {poses.shape} and {covis.shape}")
    _check_origin(origin, n)
    kept = _kept(edges, n, min_inliers)
    info: dict = {"contributed": bool(kept), "factors": [[e.i, e.j] for e in kept], "start": "graphcovis"}
    if not kept:
        return poses.copy(), info
    graph = gtsam.NonlinearFactorGraph()
    graph.add(gtsam.PriorFactorPose2(origin, _pose2(poses[origin]), gtsam.noiseModel.Diagonal.Sigmas(np.array(PRIOR_SIGMAS))))
    gc_rel, rel, weight = {}, {}, {}
    for i in range(n):
        for j in range(i + 1, n):
            c = max(0.5 * (covis[i, j] + covis[j, i]), HYBRID_MIN_COVIS)
            r = se2_compose(se2_inverse(poses[i]), poses[j])
            gc_rel[(i, j)], gc_rel[(j, i)] = r, se2_inverse(r)
            sig = np.array(HYBRID_GC_SIGMAS) / c
            noise = _robust(HYBRID_GC_KERNEL_TYPE, HYBRID_GC_KERNEL, np.diag(sig**2))
            graph.add(gtsam.BetweenFactorPose2(i, j, _pose2(r), noise))
            weight[(i, j)] = 0.0  # below every match edge: Graph-CoVis only where no match reaches
    for e in kept:
        if e.length is not None:
            length, sigma = e.length, MATCH_LENGTH_REL_SIGMA * e.length + MATCH_LENGTH_SIGMA_M
        else:
            length = float(np.linalg.norm(gc_rel[(e.i, e.j)][:2]))
            sigma = max(HYBRID_GC_LENGTH_REL_SIGMA * length, HYBRID_GC_LENGTH_SIGMA_M)
        meas = e.pose(length)
        graph.add(gtsam.BetweenFactorPose2(e.i, e.j, _pose2(meas),
                                           _robust("cauchy", MATCH_KERNEL, match_covariance(e, length, sigma))))
        rel[(e.i, e.j)], rel[(e.j, e.i)] = meas, se2_inverse(meas)
        weight[(min(e.i, e.j), max(e.i, e.j))] = float(e.num_inliers)
    for key, r in gc_rel.items():
        rel.setdefault(key, r)
    match_starts, _ = _tree_starts(n, origin, rel, weight)
    best = None
    for start, init in (("graphcovis", poses), *(("matches", s) for s in match_starts)):
        world, cost = _solve(graph, se2_compose(poses[origin], init) if start == "matches" else init)
        if best is None or cost < best[1] - 1e-9:
            best = (world, cost, start)
    info["start"] = best[2]
    return _in_origin_frame(best[0], origin), info
