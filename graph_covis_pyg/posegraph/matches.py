r"""Feature matches in the pose graph: Matches + PGO (:func:`match_pose_graph`, matches alone) and
the Hybrid (:func:`hybrid_pose_graph`, Graph-CoVis's poses with match factors added).

Both take :class:`~graph_covis_pyg.posegraph.measurements.MatchEdge`\ s (from
:mod:`graph_covis_pyg.matching`) and add one factor per pair of enough inliers
(:func:`add_match_factor`), with robust kernels; their settings are one
:class:`MatchGraphParams`, which a caller can override.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ..geometry.frames import rot2, se2_compose, se2_inverse
from .measurements import MatchEdge
from .origin import check_origin, in_origin_frame
from .pgo import PRIOR_SIGMAS, pose2, robust_noise, solve
from .tree import tree_starts

if TYPE_CHECKING:
    import gtsam

__all__ = ["MatchGraphParams", "DEFAULT_PARAMS", "MatchGraphInfo", "HybridInfo", "match_covariance",
           "add_match_factor", "match_pose_graph", "hybrid_pose_graph", "KERNELS"]

#: Robust kernels of the factors.
KERNELS = ("cauchy", "huber")


@dataclass(frozen=True)
class MatchGraphParams:
    """Settings of the match pose graphs (:func:`match_pose_graph`, :func:`hybrid_pose_graph`).

    The inlier threshold, the kernels and the Graph-CoVis prior were chosen by a grid search on
    textured synthetic homes (``python -m datasets.synthetic --homes 30 --seed 5 --width 1024
    --style real``, 24 groups of 3-5 panoramas: median ARE / ATE of both methods), never on real
    tours: inliers 10 / 15 / 25 / 40, match kernel 1 / 2 / 5 / none, prior sigmas x0.5 / 1 / 2,
    prior kernel Huber or Cauchy of width 1.5 / 5. The sigma floors and length sigmas are set by
    hand. Override with ``dataclasses.replace(MatchGraphParams(), min_inliers=40)``.

    Attributes:
        min_inliers: fewest solver inliers for a pair to give a match factor.
        kernel: Cauchy kernel width of the match factors, in units of their (whitened) sigmas.
        min_yaw_sigma, min_direction_sigma: floors (radians) on a match factor's yaw and
            direction sigmas: the solver's stds come from its residuals alone and are
            overconfident for a few dozen inliers.
        length_rel_sigma, length_sigma_m: sigma of a floor-point baseline length: this share of
            the length plus ``length_sigma_m`` (m).
        unknown_length_m, unknown_length_sigma_m: Matches + PGO only: baseline length (m) and its
            sigma (m) of a pair whose length no floor point gives (the median of the known lengths
            when some pair has one): direction and yaw constrain, the length barely.
        hybrid_sigmas: Hybrid: sigmas (x m, y m, theta rad) of the between factors from
            Graph-CoVis's own poses on a pair of co-visibility 1; a pair of predicted
            co-visibility ``c`` gets these over ``max(c, hybrid_min_covis)``.
        hybrid_min_covis: see ``hybrid_sigmas``.
        hybrid_kernel_type, hybrid_kernel: Hybrid: kernel (``"cauchy"`` or ``"huber"``) and width
            (whitened units) of Graph-CoVis's between factors, so that consistent matches can move
            a wrong prediction.
        hybrid_length_rel_sigma, hybrid_length_sigma_m: Hybrid: sigma of a match factor's length
            taken from Graph-CoVis's translation, as a share of that length (at least
            ``hybrid_length_sigma_m``, m).
    """

    min_inliers: int = 25
    kernel: float = 2.0
    min_yaw_sigma: float = float(np.radians(0.5))
    min_direction_sigma: float = float(np.radians(1.0))
    length_rel_sigma: float = 0.1
    length_sigma_m: float = 0.05
    unknown_length_m: float = 2.0
    unknown_length_sigma_m: float = 2.0
    hybrid_sigmas: tuple[float, float, float] = (0.3, 0.3, 0.15)
    hybrid_min_covis: float = 0.1
    hybrid_kernel_type: str = "cauchy"
    hybrid_kernel: float = 5.0
    hybrid_length_rel_sigma: float = 0.3
    hybrid_length_sigma_m: float = 0.2

    def __post_init__(self) -> None:
        if self.hybrid_kernel_type not in KERNELS:
            raise ValueError(f"hybrid_kernel_type: expected one of {KERNELS}, got {self.hybrid_kernel_type!r}")
        if len(self.hybrid_sigmas) != 3:
            raise ValueError(f"hybrid_sigmas: expected (x m, y m, theta rad), got {self.hybrid_sigmas!r}")

    def replace(self, **changes: Any) -> "MatchGraphParams":
        """A copy with ``changes`` (:func:`dataclasses.replace`)."""
        return dataclasses.replace(self, **changes)


#: The shipped settings.
DEFAULT_PARAMS = MatchGraphParams()


@dataclass
class MatchGraphInfo:
    """What Matches + PGO's matches gave.

    Attributes:
        origin: the output frame's node.
        connected: ``[N]`` whether a chain of match factors connects each panorama to the origin.
        factors: the pairs ``(i, j)`` with a match factor.
    """

    origin: int
    connected: list[bool]
    factors: list[tuple[int, int]]

    @property
    def contributed(self) -> bool:
        """Whether any pair gave a match factor."""
        return bool(self.factors)

    def to_dict(self) -> dict[str, Any]:
        """JSON fields of a benchmark record: ``connected``, ``match_factors``."""
        return {"connected": list(self.connected), "match_factors": [list(f) for f in self.factors]}


@dataclass
class HybridInfo:
    """What the Hybrid's matches gave.

    Attributes:
        contributed: whether a match factor was added to Graph-CoVis's poses.
        factors: the pairs ``(i, j)`` with a match factor.
        start: ``"graphcovis"`` or ``"matches"``, the initial estimate whose solution was kept.
    """

    contributed: bool
    factors: list[tuple[int, int]]
    start: str = "graphcovis"

    @property
    def connected(self) -> None:
        """Not defined for the Hybrid (every panorama has Graph-CoVis's pose)."""
        return None

    def to_dict(self) -> dict[str, Any]:
        """JSON fields of a benchmark record: ``matching_contributed``, ``match_factors``, ``hybrid_start``."""
        return {"matching_contributed": self.contributed, "match_factors": [list(f) for f in self.factors],
                "hybrid_start": self.start}


def match_covariance(edge: MatchEdge, length: float, length_sigma: float,
                     params: MatchGraphParams = DEFAULT_PARAMS) -> np.ndarray:
    """``[3, 3]`` covariance of a match factor ``i_T_j`` in the tangent space GTSAM's
    ``BetweenFactorPose2`` error lives in (translation in the measured ``j`` frame, then theta):
    ``length_sigma`` (m) along the baseline direction, ``length * direction_std`` across it,
    ``yaw_std`` on theta, each floored (``params.min_yaw_sigma``, ``params.min_direction_sigma``)."""
    d = edge.direction
    nrm = np.array([-d[1], d[0]])
    across = max(length, 0.1) * max(edge.direction_std, params.min_direction_sigma)
    cov_i = length_sigma**2 * np.outer(d, d) + across**2 * np.outer(nrm, nrm)
    r = rot2(-edge.yaw)
    cov = np.zeros((3, 3))
    cov[:2, :2] = r @ cov_i @ r.T
    cov[2, 2] = max(edge.yaw_std, params.min_yaw_sigma) ** 2
    return cov


def add_match_factor(graph: "gtsam.NonlinearFactorGraph", edge: MatchEdge, unknown_length: tuple[float, float],
                     params: MatchGraphParams = DEFAULT_PARAMS) -> np.ndarray:
    """Add ``edge``'s ``BetweenFactorPose2`` to ``graph``: the measurement ``i_T_j`` = (yaw,
    direction x length), covariance :func:`match_covariance`, a Cauchy kernel of width
    ``params.kernel``.

    The length is the edge's floor-point length with sigma ``params.length_rel_sigma`` of it plus
    ``params.length_sigma_m``; without one, ``unknown_length = (length m, sigma m)``.

    Returns:
        The measurement ``i_T_j [3]`` (x m, y m, yaw rad).
    """
    import gtsam

    if edge.length is not None:
        length, sigma = edge.length, params.length_rel_sigma * edge.length + params.length_sigma_m
    else:
        length, sigma = unknown_length
    meas = edge.pose(length)
    graph.add(gtsam.BetweenFactorPose2(edge.i, edge.j, pose2(meas),
                                       robust_noise("cauchy", params.kernel, match_covariance(edge, length, sigma, params))))
    return meas


def _kept(edges: list[MatchEdge], n: int, min_inliers: int) -> list[MatchEdge]:
    out = []
    for e in edges:
        if not (0 <= e.i < n and 0 <= e.j < n) or e.i == e.j:
            raise ValueError(f"match edge {(e.i, e.j)} is not a pair of distinct nodes in [0, {n})")
        if e.num_inliers >= min_inliers:
            out.append(e)
    return out


def match_pose_graph(
    n: int, edges: list[MatchEdge], origin: int | None = None, params: MatchGraphParams = DEFAULT_PARAMS,
) -> tuple[np.ndarray, MatchGraphInfo]:
    """Matches + PGO: global poses from feature-match relative poses alone (no learned model).

    Every pair with at least ``params.min_inliers`` solver inliers gives a match factor
    (:func:`add_match_factor`; a pair of no floor-point length gets the median of the known
    lengths, else ``params.unknown_length_m``, with sigma ``params.unknown_length_sigma_m``);
    pairs below the threshold give none. A prior
    (:data:`~graph_covis_pyg.posegraph.pgo.PRIOR_SIGMAS`) holds the origin; the initial estimate
    chains the factors along their maximum-inlier spanning tree, and along the best tree without
    each of its edges in turn (:func:`~graph_covis_pyg.posegraph.tree.tree_starts`);
    Levenberg–Marquardt (:func:`~graph_covis_pyg.posegraph.pgo.solve`) runs from each and the
    solution of lowest robust cost is kept.

    Panoramas that no chain of factors connects to the origin have no measured pose: they are
    put at the origin's pose (zero motion, the reference row of that name), and
    ``info.connected`` says which they are.

    Args:
        n: number of panoramas ``N``.
        edges: :class:`MatchEdge` per pair (any subset, either direction, each pair at most once).
        origin: output frame's node (default: the panorama with the most inliers over its kept
            pairs; ties: the lowest index).
        params: the settings (default: :data:`DEFAULT_PARAMS`).

    Returns:
        ``(poses [N, 3], info)``: ``origin_T_k`` (x m, y m, yaw rad) and :class:`MatchGraphInfo`.
    """
    import gtsam

    kept = _kept(edges, n, params.min_inliers)
    if origin is None:
        support = np.zeros(n)
        for e in kept:
            support[e.i] += e.num_inliers
            support[e.j] += e.num_inliers
        origin = int(np.argmax(support))
    check_origin(origin, n)
    known = [e.length for e in kept if e.length is not None]
    unknown = (float(np.median(known)) if known else params.unknown_length_m, params.unknown_length_sigma_m)
    rel, weight = {}, {}
    graph = gtsam.NonlinearFactorGraph()
    for e in kept:
        meas = add_match_factor(graph, e, unknown, params)
        rel[(e.i, e.j)], rel[(e.j, e.i)] = meas, se2_inverse(meas)
        weight[(e.i, e.j)] = float(e.num_inliers)
    starts, reached = tree_starts(n, origin, rel, weight)
    info = MatchGraphInfo(origin, reached.tolist(), [(e.i, e.j) for e in kept])
    if not kept:
        return starts[0], info
    prior = gtsam.noiseModel.Diagonal.Sigmas(np.array(PRIOR_SIGMAS))
    graph.add(gtsam.PriorFactorPose2(origin, pose2(np.zeros(3)), prior))
    # Unreached nodes appear in no factor: hold them where they are so that the system is determined.
    for k in np.flatnonzero(~reached):
        graph.add(gtsam.PriorFactorPose2(int(k), pose2(np.zeros(3)), prior))
    world, _ = min((solve(graph, init) for init in starts), key=lambda r: r[1])
    poses = in_origin_frame(world, origin)
    poses[~reached] = 0.0  # the documented fallback, exactly
    return poses, info


def hybrid_pose_graph(
    poses: np.ndarray, covis: np.ndarray, origin: int, edges: list[MatchEdge],
    params: MatchGraphParams = DEFAULT_PARAMS,
) -> tuple[np.ndarray, HybridInfo]:
    """Hybrid: Graph-CoVis's poses and co-visibility as priors, feature-match factors added.

    Factors: a ``BetweenFactorPose2`` per pair with Graph-CoVis's relative pose
    ``inverse(poses[i]) ∘ poses[j]`` and sigmas ``params.hybrid_sigmas`` divided by the pair's
    predicted co-visibility (at least ``params.hybrid_min_covis``), robust kernel
    ``params.hybrid_kernel_type`` of width ``params.hybrid_kernel``; a match factor
    (:func:`add_match_factor`) per pair with at least ``params.min_inliers`` inliers, its length
    from floor points when there are some, else Graph-CoVis's translation norm with sigma
    ``params.hybrid_length_rel_sigma`` of it (at least ``params.hybrid_length_sigma_m``); a prior
    on the origin. Levenberg–Marquardt runs from Graph-CoVis's poses and from the match factors
    chained along their maximum-inlier spanning tree (and that tree without each of its edges in
    turn; Graph-CoVis's relative poses for panoramas no match reaches), and the solution of
    lowest robust cost is kept, so that consistent matches can correct a wrong prediction while a
    wrong match is outweighed. Without a kept match factor the result is Graph-CoVis's poses
    unchanged.

    Args:
        poses: ``[N, 3]`` Graph-CoVis's ``origin_T_k`` (x m, y m, yaw rad).
        covis: ``[N, N]`` predicted pair co-visibility in ``[0, 1]``.
        origin: the output frame's node (Graph-CoVis's selected origin).
        edges: :class:`MatchEdge` per pair.
        params: the settings (default: :data:`DEFAULT_PARAMS`).

    Returns:
        ``(poses [N, 3], info)``: ``origin_T_k`` and :class:`HybridInfo`.
    """
    import gtsam

    poses = np.asarray(poses, dtype=np.float64)
    n = poses.shape[0]
    covis = np.asarray(covis, dtype=np.float64)
    if poses.shape != (n, 3) or covis.shape != (n, n) or not np.isfinite(poses).all():
        raise ValueError(f"poses must be finite [N, 3] and covis [N, N], got {poses.shape} and {covis.shape}")
    check_origin(origin, n)
    kept = _kept(edges, n, params.min_inliers)
    info = HybridInfo(bool(kept), [(e.i, e.j) for e in kept])
    if not kept:
        return poses.copy(), info
    graph = gtsam.NonlinearFactorGraph()
    graph.add(gtsam.PriorFactorPose2(origin, pose2(poses[origin]), gtsam.noiseModel.Diagonal.Sigmas(np.array(PRIOR_SIGMAS))))
    gc_rel, rel, weight = {}, {}, {}
    for i in range(n):
        for j in range(i + 1, n):
            c = max(0.5 * (covis[i, j] + covis[j, i]), params.hybrid_min_covis)
            r = se2_compose(se2_inverse(poses[i]), poses[j])
            gc_rel[(i, j)], gc_rel[(j, i)] = r, se2_inverse(r)
            sig = np.array(params.hybrid_sigmas) / c
            noise = robust_noise(params.hybrid_kernel_type, params.hybrid_kernel, np.diag(sig**2))
            graph.add(gtsam.BetweenFactorPose2(i, j, pose2(r), noise))
            weight[(i, j)] = 0.0  # below every match edge: Graph-CoVis only where no match reaches
    for e in kept:
        gc_length = float(np.linalg.norm(gc_rel[(e.i, e.j)][:2]))
        unknown = (gc_length, max(params.hybrid_length_rel_sigma * gc_length, params.hybrid_length_sigma_m))
        meas = add_match_factor(graph, e, unknown, params)
        rel[(e.i, e.j)], rel[(e.j, e.i)] = meas, se2_inverse(meas)
        weight[(min(e.i, e.j), max(e.i, e.j))] = float(e.num_inliers)
    for key, r in gc_rel.items():
        rel.setdefault(key, r)
    match_starts, _ = tree_starts(n, origin, rel, weight)
    best = None
    for start, init in (("graphcovis", poses), *(("matches", s) for s in match_starts)):
        world, cost = solve(graph, se2_compose(poses[origin], init) if start == "matches" else init)
        if best is None or cost < best[1] - 1e-9:
            best = (world, cost, start)
    info.start = best[2]
    return in_origin_frame(best[0], origin), info
