r"""Horizontal ray casting against 2-D floor plans, vectorised over rays x segments.

All functions broadcast every ray against every segment (``[R, S]`` arrays): with
``W <= 256`` columns and ``~50`` wall segments that is a few thousand products, far cheaper
than any Python loop.

Vertex and grazing convention
-----------------------------
Segments are **closed** and padded by ``eps`` (metres) at both ends, so a line that passes
through, or within ``eps`` of, a polygon vertex counts as hitting the polygon there, whether it
crosses the boundary or only grazes a corner. The choice is conservative for visibility (a line
of sight that exactly grazes a corner is blocked) and, unlike an exact test, does not flip with
the last bit of rounding when the line passes through a vertex shared by two segments. Lines
parallel to a segment (collinear included) never hit it: the crossing is then ill-defined and
a camera is never on a wall line in practice.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

#: Default tolerance (metres) of :func:`segment_visible`.
VISIBILITY_EPS = 1e-6

# Padding (metres) of segment ends in cast_rays.
_VERTEX_PAD = 1e-9

# |sin| of the angle between a ray and a segment below this means parallel: no crossing.
_PARALLEL_TOL = 1e-12


def _as_points(x: np.ndarray, name: str) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 2:
        raise ValueError(f"{name} must have shape [R, 2], got {x.shape}")
    return x


def _as_segments(segments: np.ndarray) -> np.ndarray:
    segments = np.asarray(segments, dtype=np.float64)
    if segments.ndim != 3 or segments.shape[1:] != (2, 2):
        raise ValueError(f"segments must have shape [S, 2, 2], got {segments.shape}")
    return segments


def polygon_segments(walls: np.ndarray, occluders: Sequence[np.ndarray] = ()) -> np.ndarray:
    """Edges of the wall polygon and of every occluder polygon, each polygon closed.

    Args:
        walls: ``[M, 2]`` polygon vertices (metres), open (last != first) or closed.
        occluders: polygons ``[K, 2]`` (metres); a ``K = 2`` "polygon" is a thin wall.

    Returns:
        ``[S, 2, 2]`` segments ``(start, end)``; zero-length edges (a repeated closing vertex)
        are dropped.
    """
    parts = []
    for name, poly in [("walls", walls)] + [(f"occluders[{k}]", o) for k, o in enumerate(occluders)]:
        poly = np.asarray(poly, dtype=np.float64)
        if poly.ndim != 2 or poly.shape[1] != 2:
            raise ValueError(f"{name} must have shape [K, 2], got {poly.shape}")
        if len(poly) < 2:
            raise ValueError(f"{name} needs at least 2 vertices, got {len(poly)}")
        seg = np.stack([poly, np.roll(poly, -1, axis=0)], axis=1)
        parts.append(seg[np.any(seg[:, 0] != seg[:, 1], axis=-1)])
    return np.concatenate(parts, axis=0)


def _intersect(
    origins: np.ndarray, dirs: np.ndarray, segments: np.ndarray, eps: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Line parameter ``t [R, S]`` (units of ``|dirs|``) of each ray/segment crossing, its
    position ``s [R, S]`` along the segment (0 at its start, 1 at its end) and whether the
    crossing lies on the ``eps``-padded closed segment, ``hit [R, S]``."""
    # Components as [R, 1] and [1, S] arrays: no [R, S, 2] temporaries.
    ex = segments[None, :, 1, 0] - segments[None, :, 0, 0]
    ey = segments[None, :, 1, 1] - segments[None, :, 0, 1]
    dx, dy = dirs[:, :1], dirs[:, 1:]
    aox = segments[None, :, 0, 0] - origins[:, :1]
    aoy = segments[None, :, 0, 1] - origins[:, 1:]
    denom = dx * ey - dy * ex  # [R, S]
    seg_len = np.hypot(ex, ey)  # [1, S]
    parallel = np.abs(denom) <= _PARALLEL_TOL * np.hypot(dx, dy) * seg_len
    safe = np.where(parallel, 1.0, denom)
    t = (aox * ey - aoy * ex) / safe
    s = (aox * dy - aoy * dx) / safe
    pad = eps / seg_len  # [1, S]: eps metres along each segment
    hit = ~parallel & (s >= -pad) & (s <= 1.0 + pad)
    return t, s, hit


def first_hits(
    origins: np.ndarray, dirs: np.ndarray, segments: np.ndarray, t_min: float = 1e-9
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """First hit of each ray ``origins + t * dirs`` (``t > t_min``) on the segments, and where
    on its segment the hit lies.

    Args:
        origins: ``[R, 2]`` ray origins (metres).
        dirs: ``[R, 2]`` directions; unit vectors make ``t`` a distance in metres.
        segments: ``[S, 2, 2]`` from :func:`polygon_segments` (or any ``(start, end)`` pairs of
            non-zero length; ``seg_id`` indexes them).
        t_min: smallest accepted ``t`` (so a ray leaving a wall does not hit it at 0).

    Returns:
        ``t [R]`` (``inf`` where the ray hits nothing), ``seg_id [R]`` (int64, the index of the
        first segment hit, ``-1`` where none) and ``along [R]``: the hit's position along that
        segment, 0 at its start and 1 at its end (up to the vertex padding below 0 or above 1;
        NaN where none). A ray through a shared vertex reports either segment; ``t`` is the same.
    """
    origins, dirs = _as_points(origins, "origins"), _as_points(dirs, "dirs")
    segments = _as_segments(segments)
    if len(origins) != len(dirs):
        raise ValueError(f"origins and dirs differ in length: {len(origins)} vs {len(dirs)}")
    if len(segments) == 0:
        n = len(origins)
        return np.full(n, np.inf), np.full(n, -1, dtype=np.int64), np.full(n, np.nan)
    # A nanometre of padding so that a ray through a shared vertex cannot slip between the
    # two segments by rounding (it would then escape the room).
    t, s, hit = _intersect(origins, dirs, segments, eps=_VERTEX_PAD)
    t = np.where(hit & (t > t_min), t, np.inf)
    seg_id = np.argmin(t, axis=1)
    t_first = np.take_along_axis(t, seg_id[:, None], axis=1)[:, 0]
    along = np.take_along_axis(s, seg_id[:, None], axis=1)[:, 0]
    found = np.isfinite(t_first)
    return t_first, np.where(found, seg_id, -1).astype(np.int64), np.where(found, along, np.nan)


def cast_rays(
    origins: np.ndarray, dirs: np.ndarray, segments: np.ndarray, t_min: float = 1e-9
) -> tuple[np.ndarray, np.ndarray]:
    """First hit of each ray ``origins + t * dirs`` (``t > t_min``) on the segments.

    Args:
        origins: ``[R, 2]`` ray origins (metres).
        dirs: ``[R, 2]`` directions; unit vectors make ``t`` a distance in metres.
        segments: ``[S, 2, 2]`` from :func:`polygon_segments`.
        t_min: smallest accepted ``t`` (so a ray leaving a wall does not hit it at 0).

    Returns:
        ``t [R]`` (``inf`` where the ray hits nothing) and ``seg_id [R]`` (int64, the index of
        the first segment hit, ``-1`` where none), as :func:`first_hits`.
    """
    t, seg_id, _ = first_hits(origins, dirs, segments, t_min)
    return t, seg_id


def segment_visible(
    p_from: np.ndarray, p_to: np.ndarray, segments: np.ndarray, eps: float = VISIBILITY_EPS
) -> np.ndarray:
    """Whether each point ``p_to`` is visible from ``p_from`` (line of sight in the plane).

    A sight line is blocked when it meets a segment (closed, padded by ``eps`` metres at its
    ends: see the module doc on vertices) strictly between ``eps`` metres after ``p_from``
    and ``eps`` metres before ``p_to``. Hence the wall ``p_to`` lies on (and the walls meeting
    at a corner ``p_to``) do not occlude it.

    Args:
        p_from: ``[R, 2]`` viewpoints (metres).
        p_to: ``[R, 2]`` target points (metres), typically floor-wall boundary points.
        segments: ``[S, 2, 2]`` occluding segments.
        eps: tolerance in metres.

    Returns:
        ``[R]`` bool; True also when ``p_to`` is within ``2 eps`` of ``p_from``.
    """
    p_from, p_to = _as_points(p_from, "p_from"), _as_points(p_to, "p_to")
    segments = _as_segments(segments)
    if len(p_from) != len(p_to):
        raise ValueError(f"p_from and p_to differ in length: {len(p_from)} vs {len(p_to)}")
    if len(segments) == 0:
        return np.ones(len(p_from), dtype=bool)
    d = p_to - p_from
    length = np.linalg.norm(d, axis=-1)  # [R]
    t, _, hit = _intersect(p_from, d, segments, eps)  # t in units of the sight line's length
    dist = t * length[:, None]  # metres from p_from
    blocked = hit & (dist > eps) & (dist < length[:, None] - eps)
    return ~np.any(blocked, axis=1)
