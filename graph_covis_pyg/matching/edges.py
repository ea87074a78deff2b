r"""Relative poses of matched pairs: :class:`~graph_covis_pyg.matching.match.PairMatches` to
:class:`~graph_covis_pyg.baselines.MatchEdge`, the input of the match pose graphs
(:func:`~graph_covis_pyg.baselines.match_pose_graph`, :func:`~graph_covis_pyg.baselines.hybrid_pose_graph`).

Each pair's bearings go to the upright 2-DOF solver
(:func:`graph_covis_pyg.geometry.upright.solve_upright_pose`: yaw about the vertical and the
direction of the baseline, LO-RANSAC then least squares), and its metric baseline length comes
from matched floor points at the known camera heights
(:func:`~graph_covis_pyg.geometry.upright.upright_scale_from_floor`).
"""
from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from ..baselines import MatchEdge
from .match import PairMatches

__all__ = ["SOLVER_THRESHOLD_DEG", "SOLVER_MIN_INLIERS", "pair_edge", "match_edges"]

#: Inlier threshold of the solver on the angular epipolar error (degrees).
SOLVER_THRESHOLD_DEG = 1.0
#: Fewest inliers for the solver to return a pose at all (the pose graphs apply their own,
#: higher threshold, :data:`~graph_covis_pyg.baselines.MATCH_MIN_INLIERS`).
SOLVER_MIN_INLIERS = 8


def pair_edge(m: PairMatches, camera_height_i: float, camera_height_j: float | None = None,
              threshold_deg: float = SOLVER_THRESHOLD_DEG, min_inliers: int = SOLVER_MIN_INLIERS,
              seed: int = 0) -> MatchEdge | None:
    """The relative pose of one matched pair, or ``None`` when the solver finds none.

    Args:
        m: the pair's matches.
        camera_height_i, camera_height_j: camera heights above the floor (metres; ``j``
            defaults to ``i``'s), for the baseline length from floor points.
        threshold_deg, min_inliers: the solver's inlier threshold and fewest inliers.
        seed: the solver's RANSAC seed.
    """
    from ..geometry.upright import solve_upright_pose, upright_scale_from_floor

    if len(m) < min_inliers:
        return None
    pose = solve_upright_pose(m.bearings_i, m.bearings_j, threshold_deg=threshold_deg, min_inliers=min_inliers,
                              rng=seed)
    if pose is None:
        return None
    length = upright_scale_from_floor(m.bearings_i, m.bearings_j, pose, camera_height_i, camera_height_j)
    if length is not None and not (np.isfinite(length) and length > 0):
        length = None
    return MatchEdge(m.i, m.j, float(pose.yaw), np.asarray(pose.direction, dtype=np.float64), int(pose.num_inliers),
                     float(pose.yaw_std), float(pose.direction_std), None if length is None else float(length))


def match_edges(matches: Mapping[tuple[int, int], PairMatches], camera_heights: Sequence[float] | float,
                threshold_deg: float = SOLVER_THRESHOLD_DEG, min_inliers: int = SOLVER_MIN_INLIERS) -> list[MatchEdge]:
    """:func:`pair_edge` of every matched pair that gives a pose, in pair order.

    Args:
        matches: ``{(i, j): PairMatches}`` (:func:`~graph_covis_pyg.matching.match.match_group`).
        camera_heights: ``[N]`` metres, or one height for all panoramas.
    """
    out = []
    for (i, j), m in sorted(matches.items()):
        hi = float(camera_heights) if np.isscalar(camera_heights) else float(camera_heights[i])
        hj = float(camera_heights) if np.isscalar(camera_heights) else float(camera_heights[j])
        e = pair_edge(m, hi, hj, threshold_deg, min_inliers)
        if e is not None:
            out.append(e)
    return out
