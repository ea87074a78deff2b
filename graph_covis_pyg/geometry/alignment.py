r"""Least-squares rigid alignment in 2-D (Arun / Umeyama without scale, paper §4.2)."""
from __future__ import annotations

import numpy as np

from .frames import rot2, wrap_angle


def check_finite(x: np.ndarray, name: str) -> None:
    """Raise ``ValueError`` naming ``name`` when ``x [N, D]`` holds NaN or inf (they would
    silently turn every aligned pose into NaN)."""
    ok = np.isfinite(x)
    if not ok.all():
        rows = np.flatnonzero(~ok.reshape(len(x), -1).all(axis=1))
        raise ValueError(f"{name} has non-finite values (NaN or inf) in row(s) {rows[:5].tolist()}"
                         f"{' ...' if len(rows) > 5 else ''} of {len(x)}")


def align_se2(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    r"""Proper rigid motion that best maps ``src`` onto ``dst`` in least squares.

    Minimises :math:`\sum_n \|R\,s_n + t - d_n\|^2` over rotations ``R`` (``det R = +1``: a
    mirrored ``src`` is *not* aligned, as evaluation requires) and translations ``t``. In 2-D
    the optimal angle is closed-form, ``atan2(sum cross(s', d'), sum dot(s', d'))`` on
    centred points, which is the SVD solution with the reflection excluded.

    Args:
        src: ``[N, 2]`` points (metres), ``N >= 1``.
        dst: ``[N, 2]`` corresponding points (metres).

    Returns:
        ``R [2, 2]`` and ``t [2]`` with ``dst ≈ src @ R.T + t``. With ``N = 1`` (or all
        ``src`` coincident) the rotation is undetermined: ``R = I`` and ``t`` matches centroids.

    Raises:
        ValueError: shapes other than two equal ``[N, 2]``, or a NaN or infinite value (the
            message names ``src`` or ``dst``).
    """
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    if src.ndim != 2 or src.shape[1] != 2 or src.shape != dst.shape or len(src) == 0:
        raise ValueError(f"src and dst must both be [N, 2] with N >= 1, got {src.shape} and {dst.shape}")
    check_finite(src, "src")
    check_finite(dst, "dst")
    mu_s, mu_d = src.mean(axis=0), dst.mean(axis=0)
    s, d = src - mu_s, dst - mu_d
    cross = np.sum(s[:, 0] * d[:, 1] - s[:, 1] * d[:, 0])
    dot = np.sum(s * d)
    # atan2(0, 0) = 0 gives the identity in the degenerate case.
    rot = rot2(np.arctan2(cross, dot))
    return rot, mu_d - rot @ mu_s


def align_poses(poses: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """``poses [N, 3]`` (x m, y m, yaw rad) moved by the :func:`align_se2` motion of their
    positions onto ``ref [N, 3]``'s: positions mapped, the motion's angle added to the (wrapped)
    yaws. The alignment the metrics use (paper §4.2).

    Raises:
        ValueError: shapes other than two equal ``[N, 3]``, or a NaN or infinite value (the
            message names ``poses`` or ``ref``).
    """
    poses, ref = np.asarray(poses, dtype=np.float64), np.asarray(ref, dtype=np.float64)
    if poses.ndim != 2 or poses.shape[1] != 3 or poses.shape != ref.shape:
        raise ValueError(f"poses and ref must both be [N, 3], got {poses.shape} and {ref.shape}")
    check_finite(poses, "poses")
    check_finite(ref, "ref")
    rot, t = align_se2(poses[:, :2], ref[:, :2])
    return np.column_stack([poses[:, :2] @ rot.T + t, wrap_angle(poses[:, 2] + np.arctan2(rot[1, 0], rot[0, 0]))])
