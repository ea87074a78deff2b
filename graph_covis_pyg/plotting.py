"""Top-down figures of a group of panoramas: cameras, headings and floor-wall boundaries.

Used by ``graph-covis predict --plot`` and by the benchmark's qualitative figures (truth and each
method drawn with :func:`plot_group_topdown`, one axes each or overlaid with different
``marker_style``). Every frame and angle convention comes from
:mod:`graph_covis_pyg.geometry.frames`.

Matplotlib is used through :class:`matplotlib.figure.Figure` objects (Agg for raster output), never
through ``pyplot``'s global state, so importing this module does not change the caller's backend.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from .geometry.frames import azimuth_to_direction, column_azimuths, floor_range_from_boundary, rot2, se2_apply
from .io import atomic_open

__all__ = ["DEFAULT_CAMERA_HEIGHT", "boundary_to_floor_points", "floor_outline", "plot_group_topdown", "new_figure",
           "check_figure_path", "save_figure"]

# ZInD's median camera height is about 1.5 m; a model sees no scale of its own in the boundary
# elevation, so the drawing, and the methods that turn matched floor points into baseline lengths
# (methods.run_method), need an assumed height (CLI: --camera-height).
DEFAULT_CAMERA_HEIGHT = 1.5


def boundary_to_floor_points(
    world_T_pano: np.ndarray, boundary: np.ndarray, camera_height: float = DEFAULT_CAMERA_HEIGHT,
    max_range: float = 20.0,
) -> np.ndarray:
    """Floor points of a panorama's floor-wall boundary, in the frame its pose is given in.

    Column ``u`` of ``W`` looks along local azimuth ``column_azimuths(W)[u]``; its boundary
    elevation ``b < 0`` puts the floor-wall point at horizontal range
    ``r = camera_height / tan(-b)`` from the camera (:func:`~.geometry.frames.floor_range_from_boundary`).

    Args:
        world_T_pano: ``[3]`` pose (x m, y m, yaw rad) of the panorama.
        boundary: ``[W]`` boundary elevation of each column (radians, negative below the horizon).
        camera_height: camera height above the floor (metres, > 0).
        max_range: columns whose range exceeds this (metres), or whose boundary is at or above
            the horizon, are left out: they have no finite floor point worth drawing.

    Returns:
        ``[W, 2]`` points (metres), one per column; ``NaN`` rows for the columns left out (so
        that a line through them breaks there instead of jumping).
    """
    boundary = np.asarray(boundary, dtype=np.float64)
    if boundary.ndim != 1:
        raise ValueError(f"boundary: expected [W], got shape {list(boundary.shape)}")
    if not camera_height > 0:
        raise ValueError(f"camera_height must be > 0 metres, got {camera_height!r}")
    r = floor_range_from_boundary(boundary, camera_height, max_range)
    local = r[:, None] * azimuth_to_direction(column_azimuths(boundary.shape[0]))
    return se2_apply(np.asarray(world_T_pano, dtype=np.float64), local)


def floor_outline(points: np.ndarray, camera_xy: np.ndarray, max_step_ratio: float = 4.0) -> np.ndarray:
    """The closed outline through a panorama's floor points, broken where the boundary jumps.

    Neighbouring columns ``Δθ = 2π / W`` apart on one wall at range ``r`` land about
    ``r · Δθ / cos α`` apart (``α``: the angle of incidence); a step longer than
    ``max_step_ratio`` times ``r · Δθ`` (``α`` above ~76° for the default ``4``) is a jump
    across an occlusion, from a near wall to a far one, and is not drawn.

    Args:
        points: ``[W, 2]`` floor points in column order (:func:`boundary_to_floor_points`,
            ``NaN`` rows allowed).
        camera_xy: ``[2]`` the camera's position in the same frame.
        max_step_ratio: the longest drawn step, in units of ``r · Δθ`` (mean range of its two ends).

    Returns:
        ``[M, 2]`` vertices for ``ax.plot``: the points, back to the first (columns wrap
        around), with a ``NaN`` row after every step that is not drawn.
    """
    points = np.asarray(points, dtype=np.float64)
    w = points.shape[0]
    nxt = np.roll(points, -1, axis=0)
    step = np.linalg.norm(nxt - points, axis=1)  # column u -> u + 1 (mod W)
    r = np.linalg.norm(points - np.asarray(camera_xy, dtype=np.float64), axis=1)
    mean_r = 0.5 * (r + np.roll(r, -1))
    with np.errstate(invalid="ignore"):
        jump = step > max_step_ratio * mean_r * (2 * np.pi / w)
    verts = np.insert(points, np.flatnonzero(jump) + 1, np.nan, axis=0)
    return verts if jump[-1] else np.concatenate([verts, points[:1]])


def plot_group_topdown(
    ax: Any,
    poses: np.ndarray,
    boundary: np.ndarray | None = None,
    labels: Sequence[str] | None = None,
    camera_height: float = DEFAULT_CAMERA_HEIGHT,
    colors: Sequence[Any] | None = None,
    marker_style: Mapping[str, Any] | None = None,
    origin: int | None = None,
    arrow_length: float = 0.5,
    boundary_size: float = 4.0,
    title: str | None = None,
) -> Any:
    """Draw a group of panoramas seen from above on a Matplotlib axes.

    Each panorama gets one colour: its camera (marker), its heading (arrow along the image's
    centre column, local +y rotated by yaw) and, when given, its predicted floor-wall boundary
    projected to the floor (:func:`boundary_to_floor_points`) and joined where it is continuous
    (:func:`floor_outline`). Axes are in metres with equal aspect.

    Args:
        ax: a Matplotlib ``Axes``.
        poses: ``[N, 3]`` poses (x m, y m, yaw rad) in one frame (e.g. ``origin_T_i``).
        boundary: ``[N, W]`` boundary elevations (radians) or ``None`` (default: ``None``).
        labels: ``N`` legend entries, e.g. file names (default: ``"pano i"``).
        camera_height: assumed camera height in metres for the boundary (default: ``1.5``).
        colors: ``N`` Matplotlib colours (default: the ``tab10`` cycle).
        marker_style: extra ``ax.scatter`` keywords for the camera markers, e.g.
            ``{"marker": "x"}`` for predictions drawn over the truth (default: filled circles).
        origin: index of the panorama to mark as the origin (default: ``None``, no mark).
        arrow_length: heading arrow length in metres (default: ``0.5``).
        boundary_size: marker area of the boundary points (default: ``4.0``).
        title: axes title (default: ``None``).

    Returns:
        ``ax``.
    """
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 2 or poses.shape[1] != 3:
        raise ValueError(f"poses: expected [N, 3] (x, y, yaw), got shape {list(poses.shape)}")
    n = poses.shape[0]
    if boundary is not None:
        boundary = np.asarray(boundary, dtype=np.float64)
        if boundary.ndim != 2 or boundary.shape[0] != n:
            raise ValueError(f"boundary: expected [N={n}, W], got shape {list(boundary.shape)}")
    labels = [f"pano {i}" for i in range(n)] if labels is None else list(labels)
    if len(labels) != n:
        raise ValueError(f"labels: expected {n} entries, got {len(labels)}")
    if colors is None:
        from matplotlib import colormaps

        cmap = colormaps["tab10"]
        colors = [cmap(i % cmap.N) for i in range(n)]
    elif len(colors) != n:
        raise ValueError(f"colors: expected {n} entries, got {len(colors)}")
    style = {"marker": "o", "s": 60, "edgecolors": "black", "linewidths": 0.8, "zorder": 3,
             **(marker_style or {})}

    # Heading of the centre column (azimuth 0) in the poses' frame.
    heading = (rot2(poses[:, 2]) @ azimuth_to_direction(0.0)[:, None])[..., 0]  # [N, 2]
    for i in range(n):
        c = colors[i]
        if boundary is not None:
            pts = boundary_to_floor_points(poses[i], boundary[i], camera_height)
            loop = floor_outline(pts, poses[i, :2])
            ax.plot(loop[:, 0], loop[:, 1], color=c, linewidth=0.8, alpha=0.5, zorder=1)
            ax.scatter(pts[:, 0], pts[:, 1], s=boundary_size, color=c, alpha=0.8, linewidths=0, zorder=1)
        ax.scatter([poses[i, 0]], [poses[i, 1]], color=c, label=labels[i], **style)
        ax.quiver([poses[i, 0]], [poses[i, 1]], [arrow_length * heading[i, 0]], [arrow_length * heading[i, 1]],
                  angles="xy", scale_units="xy", scale=1.0, color=c, width=0.006, zorder=2)
    if origin is not None:
        if not 0 <= origin < n:
            raise ValueError(f"origin: expected an index in [0, {n}), got {origin}")
        ax.scatter([poses[origin, 0]], [poses[origin, 1]], marker="*", s=260, facecolors="none",
                   edgecolors="black", linewidths=1.2, zorder=4, label="origin")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(True, linewidth=0.3, alpha=0.5)
    ax.legend(loc="best", fontsize="small")
    if title:
        ax.set_title(title)
    return ax


def new_figure(ncols: int = 1, size: float = 6.0) -> tuple[Any, list[Any]]:
    """A pyplot-free Matplotlib figure with ``ncols`` square axes side by side.

    Returns:
        ``(figure, [axes, ...])``.
    """
    from matplotlib.figure import Figure

    fig = Figure(figsize=(size * ncols, size), layout="constrained")
    axes = fig.subplots(1, ncols, squeeze=False)[0]
    return fig, list(axes)


def check_figure_path(path: str | os.PathLike) -> str:
    """The figure format of ``path`` from its suffix, checked before any work is done.

    Raises:
        ValueError: when the suffix is not a format Matplotlib writes.
        FileNotFoundError: when the folder does not exist.
    """
    from matplotlib.backend_bases import FigureCanvasBase

    path = Path(path)
    fmt = path.suffix.lstrip(".").lower()
    supported = FigureCanvasBase.get_supported_filetypes()
    if fmt not in supported:
        raise ValueError(f"{path}: unsupported figure format {fmt!r}; use one of {', '.join(sorted(supported))}")
    if not path.parent.is_dir():
        raise FileNotFoundError(f"{path}: folder {path.parent} does not exist")
    return fmt


def save_figure(fig: Any, path: str | os.PathLike, dpi: int = 150) -> Path:
    """Save ``fig`` to ``path`` atomically (:func:`graph_covis_pyg.io.atomic_open`), so that a
    reader never sees a half-written image. The format follows the suffix (``.png``, ``.pdf``, ...).

    Raises:
        ValueError: when the suffix is not a format Matplotlib writes.
        FileNotFoundError: when the folder does not exist.
    """
    path = Path(path)
    fmt = check_figure_path(path)
    with atomic_open(path, "wb") as f:
        fig.savefig(f, format=fmt, dpi=dpi)
    return path
