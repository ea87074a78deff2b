r"""Layout consistency of a group's poses: does one panorama's floor-wall boundary, placed by the
poses, cut into the floor another panorama sees as free?

Each panorama's boundary (``[W]`` elevations, from a model) gives the floor points of its walls
at the camera height (:func:`~graph_covis_pyg.geometry.frames.floor_range_from_boundary`), and
with them the free floor it sees: along local azimuth ``a``, the floor is empty out to range
``r_i(a)``. Under right poses a wall that panorama ``j`` sees lies on or beyond ``i``'s walls
from ``i``'s point of view, whether or not ``i`` sees it (it may be behind ``i``'s walls, in
another room); a wall of ``j`` well inside ``i``'s free floor contradicts ``i``'s image. So the
share of ``j``'s wall points that the poses put inside ``i``'s free floor (:func:`free_space_violations`)
is small for right poses and large for a wrong rotation or a wrong position, with no matches and
no co-visibility needed. The geometric solver uses it to choose between its own answer and the
learned model's (:func:`layout_violation`).
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from ..geometry.frames import (azimuth_to_column, azimuth_to_direction, column_azimuths, direction_to_azimuth,
                               floor_range_from_boundary, se2_apply, se2_relative)

__all__ = ["free_space_violations", "layout_violation"]


def free_space_violations(poses: np.ndarray, boundary: np.ndarray, camera_heights: Sequence[float] | float, *,
                          margin_m: float = 0.3, margin_rel: float = 0.2, max_range_m: float = 10.0,
                          min_points: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """The share of panorama ``j``'s wall points that ``poses`` put inside ``i``'s free floor.

    A wall point of ``j`` at range ``rho`` from camera ``i`` and azimuth ``a`` in ``i``'s frame
    violates ``i``'s free floor when ``rho < r_i(a) - max(margin_m, margin_rel * r_i(a))``, where
    ``r_i(a)`` is ``i``'s boundary range in the column of ``a``. Only points with a range in both
    panoramas count (boundaries at or above the horizon, or farther than ``max_range_m``, say
    nothing).

    Args:
        poses: ``[N, 3]`` poses in one frame (x m, y m, yaw rad).
        boundary: ``[N, W]`` floor-wall boundary elevation of each column (radians, negative
            below the horizon), e.g. a :class:`~graph_covis_pyg.inference.GroupPrediction`'s.
        camera_heights: ``[N]`` or one camera height above the floor (metres).
        margin_m, margin_rel: how far inside the free floor a point must lie to count (metres,
            and relative to ``r_i``), for the boundary's own error.
        max_range_m: boundary points farther than this are not used (metres).
        min_points: pairs with fewer usable points get NaN.

    Returns:
        ``(share [N, N], counted [N, N])``: the violating share of ``j``'s usable points in
        ``i``'s free floor (NaN on the diagonal and where fewer than ``min_points`` count) and
        the number of usable points.
    """
    poses = np.asarray(poses, dtype=np.float64)
    boundary = np.asarray(boundary, dtype=np.float64)
    if poses.ndim != 2 or poses.shape[1] != 3:
        raise ValueError(f"poses: expected [N, 3], got shape {list(poses.shape)}")
    if boundary.ndim != 2 or len(boundary) != len(poses):
        raise ValueError(f"boundary: expected [N, W] with N = {len(poses)}, got shape {list(boundary.shape)}")
    n, width = boundary.shape
    heights = np.broadcast_to(np.asarray(camera_heights, dtype=np.float64), (n,))
    ranges = np.stack([floor_range_from_boundary(boundary[k], heights[k], max_range_m) for k in range(n)])  # [N, W]
    local = ranges[..., None] * azimuth_to_direction(column_azimuths(width))                              # [N, W, 2]
    share = np.full((n, n), np.nan)
    counted = np.zeros((n, n), dtype=int)
    for i in range(n):
        for j in range(n):
            if i == j:
                continue
            p = se2_apply(se2_relative(poses[i], poses[j]), local[j])     # j's wall points in i's frame, [W, 2]
            rho = np.hypot(p[:, 0], p[:, 1])
            seen = np.isfinite(rho)
            col = np.floor(azimuth_to_column(direction_to_azimuth(p[seen]), width)).astype(int) % width
            r_i = np.full(width, np.nan)
            r_i[seen] = ranges[i][col]
            ok = seen & np.isfinite(r_i)
            counted[i, j] = int(ok.sum())
            if counted[i, j] < min_points:
                continue
            inside = rho[ok] < r_i[ok] - np.maximum(margin_m, margin_rel * r_i[ok])
            share[i, j] = float(inside.mean())
    return share, counted


def layout_violation(poses: np.ndarray, boundary: np.ndarray, camera_heights: Sequence[float] | float,
                     **kwargs: float) -> float:
    """The group's layout violation: the share of wall points inside another panorama's free
    floor, pooled over every ordered pair with enough usable points (:func:`free_space_violations`,
    whose keyword arguments ``kwargs`` are); NaN where no pair has enough."""
    share, counted = free_space_violations(poses, boundary, camera_heights, **kwargs)
    ok = np.isfinite(share)
    if not ok.any():
        return math.nan
    return float((share[ok] * counted[ok]).sum() / counted[ok].sum())
