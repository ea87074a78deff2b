r"""The Manhattan snap: any method's poses with their yaws moved onto the panoramas' Manhattan yaws.

Each panorama's line segments give its yaw modulo 90° (:mod:`graph_covis_pyg.geometry.manhattan`).
Given a method's poses of a group, the snap (:func:`snap_poses`) moves every Manhattan panorama's
yaw to the nearest of its four hypotheses (in the group's frame, whose walls' angle the group
itself tells), then solves the positions again with the yaws fixed, from the method's own
relative translations (robust least squares, :func:`~graph_covis_pyg.geometry.known_rotation.resolve_positions`).
A panorama that is not Manhattan keeps its yaw; a group with fewer than two Manhattan panoramas is
left as it is (one panorama alone says nothing about the others).

:func:`manhattan_of_files` reads panoramas from their files at up to :data:`MANHATTAN_WIDTH`
pixels wide (the yaw needs the image's detail: see docs/manhattan.md), with a memo shared by
groups with common panoramas.
"""
from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import TYPE_CHECKING, MutableMapping, Sequence

import numpy as np

from ..geometry.known_rotation import resolve_positions
from ..geometry.manhattan import ManhattanParams, ManhattanYaw, manhattan_yaw, snap_yaws

if TYPE_CHECKING:
    from ..inference import GroupPrediction

__all__ = ["MANHATTAN_MODES", "MANHATTAN_WIDTH", "manhattan_of_files", "snap_poses", "snap_prediction"]

#: ``--manhattan`` choices: ``auto`` snaps the panoramas answered Manhattan (confidence, second
#: peak and support past :class:`~graph_covis_pyg.geometry.manhattan.ManhattanParams`' thresholds,
#: set on synthetic homes); ``on`` every panorama with a yaw; ``off`` none.
MANHATTAN_MODES = ("auto", "on", "off")
#: Widest image the Manhattan yaw reads (pixels); wider files are downsized to it.
MANHATTAN_WIDTH = 2048


def manhattan_of_files(paths: Sequence[str | os.PathLike], memo: MutableMapping[str, ManhattanYaw] | None = None,
                       params: ManhattanParams = ManhattanParams()) -> list[ManhattanYaw]:
    """:class:`~graph_covis_pyg.geometry.manhattan.ManhattanYaw` of each image file (read at its own
    size, at most :data:`MANHATTAN_WIDTH` wide), memoised by resolved path in ``memo``."""
    from ..data.images import check_pano_image, load_pano

    out = []
    for p in paths:
        key = str(Path(p).resolve())
        if memo is not None and key in memo:
            out.append(memo[key])
            continue
        width, height = check_pano_image(p)
        img = load_pano(p, min(height, MANHATTAN_WIDTH // 2))           # [3, H, 2H] uint8
        found = manhattan_yaw(img, params)
        if memo is not None:
            memo[key] = found
        out.append(found)
    return out


def snap_poses(poses: np.ndarray, manhattan: Sequence[ManhattanYaw | None], origin: int,
               mode: str = "auto") -> tuple[np.ndarray, np.ndarray]:
    """Poses ``[N, 3]`` (x m, y m, yaw rad) snapped to the Manhattan yaws, and the ``[N]`` mask of
    the snapped panoramas.

    Args:
        poses: a method's ``origin_T_i [N, 3]``.
        manhattan: one answer (or ``None``) per panorama.
        origin: the panorama whose frame ``poses`` are in; its position stays where it is, and
            the result is put back in its frame (its pose ``(0, 0, 0)``).
        mode: ``"auto"``, ``"on"`` or ``"off"`` (:data:`MANHATTAN_MODES`).
    """
    if mode not in MANHATTAN_MODES:
        raise ValueError(f"manhattan: expected one of {MANHATTAN_MODES}, got {mode!r}")
    poses = np.asarray(poses, dtype=np.float64)
    n = len(poses)
    if mode == "off":
        return poses.copy(), np.zeros(n, dtype=bool)
    if mode == "on":
        manhattan = [None if m is None or not np.isfinite(m.yaw) else dataclasses.replace(m, is_manhattan=True)
                     for m in manhattan]
    yaws, mask = snap_yaws(poses[:, 2], manhattan)
    if mask.sum() < 2:
        return poses.copy(), np.zeros(n, dtype=bool)
    from .origin import in_origin_frame

    return in_origin_frame(resolve_positions(poses, yaws, origin=origin), origin), mask


def snap_prediction(pred: "GroupPrediction", manhattan: Sequence[ManhattanYaw | None],
                    mode: str = "auto") -> "GroupPrediction":
    """A copy of ``pred`` with :func:`snap_poses`' poses, ``method`` suffixed ``+manhattan`` and
    ``snapped`` set to the mask of snapped panoramas (Graph-CoVis's per-origin hypotheses are
    dropped: they are not snapped)."""
    poses, mask = snap_poses(pred.poses, manhattan, pred.origin, mode)
    return dataclasses.replace(pred, poses=poses, hypotheses=None, method=f"{pred.method}+manhattan",
                               snapped=mask)
