r"""Pose-estimation metrics (paper §4.2): ATE / ARE after SE(2) alignment, and group connectivity."""
from __future__ import annotations

from typing import Any

import numpy as np

from .geometry.alignment import check_finite, align_poses
from .geometry.frames import angle_error
from .geometry.labels import connectivity_percent, is_fully_connected


def _to_numpy(x: Any, name: str) -> np.ndarray:
    """float64 numpy copy of a numpy array, torch tensor (any device, with grad) or sequence."""
    if hasattr(x, "detach"):  # torch.Tensor, without importing torch here
        x = x.detach().cpu().double().numpy()
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"{name} must have shape [N, 3] (x, y, yaw), got {x.shape}")
    check_finite(x, name)
    return x


def pose_errors(pred: Any, gt: Any) -> tuple[np.ndarray, np.ndarray]:
    """Per-panorama translation and rotation errors after aligning ``pred`` onto ``gt``.

    The least-squares proper SE(2) motion of predicted onto true camera positions
    (:func:`~graph_covis_pyg.geometry.alignment.align_poses`) is applied to the predicted poses
    (positions, and its angle added to the yaws), so predictions in any frame are comparable.

    Args:
        pred: ``[N, 3]`` predicted poses (x, y metres, yaw radians), numpy or torch.
        gt: ``[N, 3]`` true poses in any common frame, numpy or torch.

    Returns:
        ``ate_m [N]``: position error (metres); ``are_deg [N]``: ``|wrapped yaw error|``
        (degrees, in ``[0, 180]``).

    Raises:
        ValueError: a shape other than ``[N, 3]``, shapes that differ, or a NaN or infinite
            value (the message names ``pred`` or ``gt``).
    """
    pred, gt = _to_numpy(pred, "pred"), _to_numpy(gt, "gt")
    if pred.shape != gt.shape:
        raise ValueError(f"pred and gt differ in shape: {pred.shape} vs {gt.shape}")
    aligned = align_poses(pred, gt)
    ate = np.linalg.norm(aligned[:, :2] - gt[:, :2], axis=-1)
    are = np.degrees(angle_error(aligned[:, 2], gt[:, 2]))
    return ate, are


def relative_rotation_errors(pred: Any, gt: Any) -> np.ndarray:
    """Relative rotation error of every pair of a group, in degrees.

    ``RRE_ij = |wrap((yaw_i - yaw_j) - (yaw*_i - yaw*_j))|``: unlike ARE it needs no alignment,
    so translation errors do not blur it (the alignment behind ARE rotates every yaw of a group
    by an angle that the position errors decide).

    Args:
        pred: ``[N, 3]`` predicted poses (x, y metres, yaw radians), numpy or torch.
        gt: ``[N, 3]`` true poses in any common frame, numpy or torch.

    Returns:
        ``rre_deg [N (N - 1) / 2]`` in ``[0, 180]``, pairs ``(i, j)``, ``i < j``, in row-major order.

    Raises:
        ValueError: as :func:`pose_errors`.
    """
    pred, gt = _to_numpy(pred, "pred"), _to_numpy(gt, "gt")
    if pred.shape != gt.shape:
        raise ValueError(f"pred and gt differ in shape: {pred.shape} vs {gt.shape}")
    i, j = np.triu_indices(len(pred), k=1)
    return np.degrees(angle_error(pred[i, 2] - pred[j, 2], gt[i, 2] - gt[j, 2]))


def summarize(errors: Any) -> dict[str, float]:
    """``{'mean', 'median', 'std'}`` of a 1-D set of errors (any shape is flattened).

    ``std`` is the population standard deviation (``ddof = 0``, numpy's default), the
    dispersion of the evaluated set itself rather than an estimate for unseen groups.
    """
    e = np.asarray(errors.detach().cpu() if hasattr(errors, "detach") else errors, dtype=np.float64)
    e = e.reshape(-1)
    if e.size == 0:
        raise ValueError("summarize needs at least one error")
    return {"mean": float(e.mean()), "median": float(np.median(e)), "std": float(e.std())}


def group_connectivity(scores: Any) -> dict[str, float | bool]:
    """``{'fully_connected': bool, 'connectivity_percent': float}`` of a group's pair
    co-visibility scores ``[N, N]`` (paper §4.3: a pair is connected when its score > 0.1)."""
    s = np.asarray(scores.detach().cpu() if hasattr(scores, "detach") else scores, dtype=np.float64)
    return {"fully_connected": is_fully_connected(s), "connectivity_percent": connectivity_percent(s)}
