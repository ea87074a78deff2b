r"""Per-column scene geometry shared by both render styles (:mod:`.render`, :mod:`.shading`).

A scene packs each space's wall polygon and occluder polygons as segments ``seg_p [S, 2]`` →
``seg_q [S, 2]`` (metres, world) with an *arc coordinate* along their polygon (``seg_arc0``:
that of each segment's start; occluder ``k`` starts at ``OCCLUDER_ARC_OFFSET * k``, so its
texture never repeats a wall's) and its doors and windows as arc spans (:func:`opening_arrays`).

The horizontal ray of each image column is cast by :func:`graph_covis_pyg.geometry.raycast.first_hits`,
the ray caster of the dense labels, so the floor-wall boundary in a rendered image is the label's.
A row of elevation ``e`` then meets the wall of its column at height ``z = h + r tan e``
(:func:`wall_heights`).
"""
from __future__ import annotations

from typing import Any

import numpy as np

from ..geometry.frames import azimuth_to_direction, column_azimuths, row_to_elevation
from ..geometry.raycast import first_hits
from .layouts import SpaceLayout

__all__ = ["DOOR", "WINDOW", "OCCLUDER_ARC_OFFSET", "opening_arrays", "cast_columns", "row_tangents",
           "wall_heights", "column_openings"]

#: ``op_kind`` of a door and of a window.
DOOR, WINDOW = 0, 1
#: Arc coordinate offset (metres) of the k-th occluder, so that its faces never share texture
#: coordinates with the walls (whose arc length is < 100 m).
OCCLUDER_ARC_OFFSET = 1000.0


def opening_arrays(
    space: SpaceLayout, seg_arc0: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``op_seg [D]``, ``op_a [D, 2]`` (arc span, metres), ``op_z [D, 2]`` (metres) and
    ``op_kind [D]`` (:data:`DOOR` / :data:`WINDOW`) of the doors and windows of ``space``."""
    op_seg, op_a, op_z, op_kind = [], [], [], []
    for o in space.openings:
        a0 = seg_arc0[o.segment]
        op_seg.append(o.segment)
        op_a.append([a0 + o.s0, a0 + o.s1])
        op_z.append([o.z0, o.z1])
        op_kind.append(DOOR if o.kind == "door" else WINDOW)
    return (np.array(op_seg, dtype=np.int64), np.array(op_a, dtype=np.float64).reshape(-1, 2),
            np.array(op_z, dtype=np.float64).reshape(-1, 2), np.array(op_kind, dtype=np.int64))


def cast_columns(scene: Any, pose: np.ndarray, width: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Cast the horizontal ray of each image column against all segments of ``scene``.

    Args:
        scene: a :class:`~.render.RenderScene` or :class:`~.materials.RealScene` (its
            ``seg_p``, ``seg_q`` and ``seg_arc0``).
        pose: ``world_T_pano [3]`` (metres, radians).
        width: image width ``W`` (pixels).

    Returns:
        ``r [W]`` range to the first hit (metres), ``seg [W]`` segment index, ``arc [W]`` arc
        coordinate of the hit (metres) and ``dirs [W, 2]`` world ray directions.

    Raises:
        ValueError: a column's ray escapes (the camera is not enclosed by the walls).
    """
    # World heading of column u is az(u) + yaw (frames); its direction follows the same rule.
    dirs = azimuth_to_direction(column_azimuths(width) + pose[2])  # [W, 2]
    segments = np.stack([scene.seg_p, scene.seg_q], axis=1)  # [S, 2, 2]
    r, seg, along = first_hits(np.broadcast_to(pose[:2], dirs.shape), dirs, segments)
    if not np.all(np.isfinite(r)):
        raise ValueError(f"camera at {pose[:2]} is not enclosed by the space's walls")
    arc = scene.seg_arc0[seg] + np.clip(along, 0, 1) * np.linalg.norm(scene.seg_q[seg] - scene.seg_p[seg], axis=1)
    return r, seg, arc, dirs


def row_tangents(height: int) -> np.ndarray:
    """``tan`` of the elevation of each row centre, ``[H]`` (:func:`~graph_covis_pyg.geometry.frames.row_to_elevation`)."""
    return np.tan(row_to_elevation(np.arange(height) + 0.5, height))


def wall_heights(r: np.ndarray, camera_height: float, height: int) -> np.ndarray:
    """Height ``z [H, W]`` (metres, float32) at which each pixel's ray meets the wall of its
    column, for column ranges ``r [W]`` (metres) and a camera ``camera_height`` metres up."""
    return (camera_height + r[None, :] * row_tangents(height)[:, None]).astype(np.float32)


def column_openings(scene: Any, seg: np.ndarray, arc: np.ndarray) -> np.ndarray:
    """Index of the door / window spanning each column's wall hit, ``[W]`` (-1: none).

    Openings on one wall never overlap along it, so a column meets at most one."""
    if len(scene.op_seg) == 0:
        return np.full(len(seg), -1, dtype=np.int64)
    spans = (seg[:, None] == scene.op_seg[None]) & (arc[:, None] >= scene.op_a[None, :, 0])
    spans &= arc[:, None] <= scene.op_a[None, :, 1]  # [W, D]
    return np.where(spans.any(1), spans.argmax(1), -1)
