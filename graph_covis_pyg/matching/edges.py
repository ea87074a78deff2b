r"""Relative poses of matched pairs: :class:`~graph_covis_pyg.matching.match.PairMatches` to
:class:`~graph_covis_pyg.posegraph.MatchEdge`, the input of the match pose graphs
(:func:`~graph_covis_pyg.posegraph.match_pose_graph`, :func:`~graph_covis_pyg.posegraph.hybrid_pose_graph`).

Each pair's bearings go to the upright 2-DOF solver
(:func:`graph_covis_pyg.geometry.upright.solve_upright_pose`: yaw about the vertical and the
direction of the baseline, LO-RANSAC then least squares), and its metric baseline length comes
from matched floor points at the known camera heights
(:func:`~graph_covis_pyg.geometry.upright.upright_scale_from_floor`).
"""
from __future__ import annotations

import dataclasses
import os
from typing import TYPE_CHECKING, Mapping, MutableMapping, Sequence

import numpy as np

from ..posegraph.measurements import MatchEdge
from .match import PairMatches

if TYPE_CHECKING:
    from .match import Matcher

__all__ = ["SOLVER_THRESHOLD_DEG", "SOLVER_MIN_INLIERS", "pair_edge", "match_edges", "match_group_pairs", "match_group_edges"]

#: Inlier threshold of the solver on the angular epipolar error (degrees).
SOLVER_THRESHOLD_DEG = 1.0
#: Fewest inliers for the solver to return a pose at all (the pose graphs apply their own,
#: higher threshold, :attr:`~graph_covis_pyg.posegraph.MatchGraphParams.min_inliers`).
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


def _heights(camera_heights: Sequence[float] | float, n: int) -> list[float]:
    if np.isscalar(camera_heights):
        return [float(camera_heights)] * n
    heights = [float(h) for h in camera_heights]
    if len(heights) != n:
        raise ValueError(f"camera_heights: expected one height or {n}, got {len(heights)}")
    return heights


def match_group_pairs(matcher: "Matcher", images: Sequence[str | os.PathLike],
                      memo: MutableMapping[tuple[str, str], PairMatches] | None = None) -> dict[tuple[int, int], PairMatches]:
    """LightGlue matches of every pair ``i < j`` of a group of image files, indices in group order.

    Each pair is matched in one fixed order, that of the two file names, so that its matches do
    not depend on the order the files are given in; ``memo`` keeps each pair of files' matches for
    the other groups that share it (a benchmark's groups share their panoramas).

    Args:
        matcher: the :class:`~graph_covis_pyg.matching.match.Matcher` (features cached per image).
        images: ``N`` image files.
        memo: ``{(file a, file b): PairMatches}`` with ``a <= b``, read and filled (default: none).

    Returns:
        ``{(i, j): PairMatches}``, ``i < j``, bearings of ``i`` first.
    """
    memo = {} if memo is None else memo
    names = [str(p) for p in images]
    out = {}
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            a, b = names[i], names[j]
            key = (a, b) if a <= b else (b, a)
            if key not in memo:
                memo[key] = matcher.match(matcher.features(key[0]), matcher.features(key[1]), 0, 1)
            m = memo[key]
            out[(i, j)] = m.swapped(i, j) if a > b else dataclasses.replace(m, i=i, j=j)
    return out


def match_group_edges(matcher: "Matcher", images: Sequence[str | os.PathLike], camera_heights: Sequence[float] | float,
                      memo: MutableMapping[tuple[str, str], MatchEdge | None] | None = None,
                      pair_memo: MutableMapping[tuple[str, str], PairMatches] | None = None) -> list[MatchEdge]:
    """:class:`MatchEdge` of every pair ``i < j`` of a group of image files that gives a pose,
    indices in group order.

    Each pair is matched (:func:`match_group_pairs`) and solved (:func:`pair_edge`) in one fixed
    order, that of the two file names, so that a pair's edge does not depend on the order the
    files are given in; ``memo`` keeps each pair of files' edge (or ``None``) and ``pair_memo``
    its matches for the other groups that share it.

    Args:
        matcher: the :class:`~graph_covis_pyg.matching.match.Matcher`.
        images: ``N`` image files.
        camera_heights: ``[N]`` metres, or one height for all panoramas.
        memo: ``{(file a, file b): edge or None}`` with ``a <= b``, read and filled (default: none).
        pair_memo: :func:`match_group_pairs`' memo (default: none).
    """
    heights = _heights(camera_heights, len(images))
    memo = {} if memo is None else memo
    names = [str(p) for p in images]
    out = []
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            a, b = names[i], names[j]
            key = (a, b) if a <= b else (b, a)
            if key not in memo:
                ia, ib = (i, j) if a <= b else (j, i)
                m = match_group_pairs(matcher, list(key), pair_memo)[(0, 1)]
                memo[key] = pair_edge(m, heights[ia], heights[ib])
            e = memo[key]
            if e is not None:
                out.append(dataclasses.replace(e if a <= b else e.reversed(), i=i, j=j))
    return out
