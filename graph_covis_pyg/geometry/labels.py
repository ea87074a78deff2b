r"""Dense column-wise labels of panorama pairs (the CoVisPose representation, paper §3.4).

For each of the ``W`` feature columns ``u`` of pano ``i`` (column centres), the horizontal
ray of the column is cast from camera ``i`` against the space's walls and occluders; its first
hit ``P`` is the floor-wall boundary point. Then

* ``boundary_i(u) = atan2(-h_i, r)``: elevation (radians, < 0) of ``P``, ``r = |P - c_i|``
  (:func:`~.frames.boundary_from_floor_range`);
* ``covis_ij(u)``: ``P`` is visible from camera ``j`` (:func:`~.raycast.segment_visible`);
* ``corr_ij(u)``: local azimuth of ``P`` in pano ``j`` (radians in ``(-pi, pi]``), NaN where
  not co-visible.

Labels are a pure function of (layout, poses, ``W``), so they are recomputed after every pose
augmentation. Columns whose ray escapes the layout (a camera outside its room, kept with the
reader's ``keep_outside`` flag) get ``boundary = NaN``, ``covis = False``, ``corr = NaN``:
losses must mask NaN boundaries.

Functions take duck-typed spaces and panoramas (:class:`SpaceLike`, :class:`PanoLike`), which
:class:`graph_covis_pyg.data.zind.Space` / ``Pano`` satisfy; this module does not import
``graph_covis_pyg.data``.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from .frames import (
    azimuth_to_direction,
    boundary_from_floor_range,
    column_azimuths,
    direction_to_azimuth,
    rot2,
    se2_apply,
    se2_inverse,
    wrap_angle,
)
from .raycast import VISIBILITY_EPS, cast_rays, polygon_segments, segment_visible

#: A pair is *connected* when its co-visibility score exceeds this (paper §4.3).
CONNECTED_THRESHOLD = 0.1


@runtime_checkable
class SpaceLike(Protocol):
    """A room: ``walls [M, 2]`` polygon and ``occluders`` (list of ``[K, 2]``), metres, world."""

    walls: np.ndarray
    occluders: list[np.ndarray]


@runtime_checkable
class PanoLike(Protocol):
    """A camera: ``xy [2]`` (metres, world), ``yaw`` (radians), ``camera_height`` (metres)."""

    xy: np.ndarray
    yaw: float
    camera_height: float


@dataclass
class PairLabels:
    """Labels of pano ``i``'s ``W`` columns toward pano ``j``.

    Attributes:
        boundary: ``[W]`` float64, floor-wall boundary elevation in pano ``i`` (radians, < 0).
        covis: ``[W]`` bool, the boundary point is visible from camera ``j``.
        corr: ``[W]`` float64, azimuth of that point in pano ``j`` (radians, ``(-pi, pi]``),
            NaN where ``covis`` is False.
    """

    boundary: np.ndarray
    covis: np.ndarray
    corr: np.ndarray


def _pose(pano: PanoLike) -> np.ndarray:
    """``world_T_pano [3]`` of a duck-typed pano."""
    xy = np.asarray(pano.xy, dtype=np.float64).reshape(-1)
    if xy.shape != (2,):
        raise ValueError(f"pano.xy must have shape [2], got {np.shape(pano.xy)}")
    return np.array([xy[0], xy[1], float(pano.yaw)])


def _segments(space: SpaceLike) -> np.ndarray:
    return polygon_segments(space.walls, list(space.occluders))


def _check_width(width: int) -> int:
    if int(width) != width or width < 1:
        raise ValueError(f"width must be a positive integer, got {width!r}")
    return int(width)


def _hits(segments: np.ndarray, pose: np.ndarray, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Boundary points ``P [W, 2]`` (world, NaN where the ray escapes) and ranges ``r [W]``."""
    # Column direction in the pano frame, rotated into the world by the pano's yaw.
    dirs = azimuth_to_direction(column_azimuths(width)) @ rot2(pose[2]).T
    r, _ = cast_rays(np.broadcast_to(pose[:2], dirs.shape), dirs, segments)
    r = np.where(np.isfinite(r), r, np.nan)
    return pose[:2] + r[:, None] * dirs, r


def _covis_corr(
    segments: np.ndarray, points: np.ndarray, pose_j: np.ndarray, eps: float
) -> tuple[np.ndarray, np.ndarray]:
    """Visibility from camera ``j`` and azimuth in pano ``j`` of points ``[..., 2]``."""
    flat = points.reshape(-1, 2)
    finite = np.all(np.isfinite(flat), axis=-1)
    origin = np.broadcast_to(pose_j[..., None, :2], points.shape).reshape(-1, 2)
    covis = np.zeros(len(flat), dtype=bool)
    covis[finite] = segment_visible(origin[finite], flat[finite], segments, eps)
    covis = covis.reshape(points.shape[:-1])
    # P expressed in j's frame: j_T_world = inverse(world_T_j).
    local = se2_apply(se2_inverse(pose_j), points)
    corr = np.where(covis, wrap_angle(direction_to_azimuth(local)), np.nan)
    return covis, corr


def boundary_points(space: SpaceLike, pano: PanoLike, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Floor-wall boundary points of each column of ``pano``.

    Returns:
        ``P [W, 2]`` (metres, world; NaN where the column's ray escapes the layout) and the
        horizontal range ``r [W]`` (metres, NaN likewise).
    """
    return _hits(_segments(space), _pose(pano), _check_width(width))


def boundary_angles(space: SpaceLike, pano: PanoLike, width: int) -> np.ndarray:
    """Floor-wall boundary elevation ``[W]`` (radians, in ``(-pi/2, 0)``) of each column."""
    _, r = boundary_points(space, pano, width)
    return boundary_from_floor_range(r, pano.camera_height)


def pair_labels(
    space: SpaceLike, pano_i: PanoLike, pano_j: PanoLike, width: int, eps: float = VISIBILITY_EPS
) -> PairLabels:
    """Dense labels of pano ``i``'s ``width`` columns toward pano ``j`` (paper §3.4).

    Args:
        space: walls and occluders (metres, world frame).
        pano_i, pano_j: cameras in ``space``.
        width: number of feature columns ``W``.
        eps: visibility tolerance in metres (:func:`~.raycast.segment_visible`).
    """
    segments = _segments(space)
    points, r = _hits(segments, _pose(pano_i), _check_width(width))
    covis, corr = _covis_corr(segments, points, _pose(pano_j), eps)
    return PairLabels(boundary_from_floor_range(r, pano_i.camera_height), covis, corr)


def covis_score(space: SpaceLike, pano_i: PanoLike, pano_j: PanoLike, width: int) -> float:
    """Pair co-visibility score: mean of ``covis_ij`` and ``covis_ji`` over columns, in [0, 1]."""
    ij = pair_labels(space, pano_i, pano_j, width).covis
    ji = pair_labels(space, pano_j, pano_i, width).covis
    return 0.5 * (float(ij.mean()) + float(ji.mean()))


def pair_score_matrix(space: SpaceLike, panos: Sequence[PanoLike], width: int) -> np.ndarray:
    """Co-visibility scores ``[N, N]`` of all pairs of ``panos`` (symmetric, diagonal 1)."""
    width = _check_width(width)
    n = len(panos)
    if n < 2:
        return np.eye(n)
    segments = _segments(space)
    poses = np.stack([_pose(p) for p in panos])  # [N, 3]
    points = np.stack([_hits(segments, pose, width)[0] for pose in poses])  # [N, W, 2]
    # All ordered pairs at once: points of i [N, 1, W, 2] seen from j [1, N].
    pts = np.broadcast_to(points[:, None], (n, n, width, 2))
    pose_j = np.broadcast_to(poses[None, :], (n, n, 3))
    covis, _ = _covis_corr(segments, pts, pose_j, VISIBILITY_EPS)
    frac = covis.mean(axis=-1)  # [N, N]: share of i's columns seen by j
    scores = 0.5 * (frac + frac.T)
    np.fill_diagonal(scores, 1.0)
    return scores


def _pair_values(scores: np.ndarray) -> np.ndarray:
    """Scores of the unordered pairs ``i < j`` of ``[N, N]``, symmetrised by averaging."""
    scores = np.asarray(scores, dtype=np.float64)
    if scores.ndim != 2 or scores.shape[0] != scores.shape[1]:
        raise ValueError(f"scores must have shape [N, N], got {scores.shape}")
    if scores.shape[0] < 2:
        raise ValueError(f"connectivity needs at least 2 panoramas, got {scores.shape[0]}")
    iu = np.triu_indices(scores.shape[0], k=1)
    # Predicted scores may be asymmetric; ground truth is symmetric and unchanged by this.
    return 0.5 * (scores[iu] + scores.T[iu])


def is_fully_connected(scores: np.ndarray) -> bool:
    """Whether every pair of a group is connected (score > 0.1), from ``scores [N, N]``."""
    return bool(np.all(_pair_values(scores) > CONNECTED_THRESHOLD))


def connectivity_percent(scores: np.ndarray) -> float:
    """Share (%) of the unordered pairs of ``scores [N, N]`` that are connected (> 0.1)."""
    return float(100.0 * np.mean(_pair_values(scores) > CONNECTED_THRESHOLD))
