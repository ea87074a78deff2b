"""The origin of a group: the rule that picks it and the step that expresses poses in its frame.

Every method reports poses ``origin_T_k`` in the frame of one panorama of the group, the origin
(:mod:`graph_covis_pyg.geometry.frames`), whose own pose is exactly ``(0, 0, 0)``.
"""
from __future__ import annotations

import numpy as np

from ..geometry.frames import se2_compose, se2_inverse, wrap_angle

__all__ = ["check_origin", "select_origin", "in_origin_frame"]


def check_origin(origin: int, n: int) -> None:
    """Raise ``ValueError`` unless ``0 <= origin < n``."""
    if not 0 <= origin < n:
        raise ValueError(f"origin must be in [0, {n}), got {origin}")


def select_origin(covis: np.ndarray) -> int:
    """The origin rule (paper §3.7): the panorama of highest mean predicted
    co-visibility ``covis [N, N]`` with the others (diagonal ignored; ties: the lowest index)."""
    n = covis.shape[0]
    off = covis + np.diag(np.full(n, -np.inf))
    return int(np.argmax(np.where(np.isfinite(off), off, 0.0).sum(1) / (n - 1)))


def in_origin_frame(world: np.ndarray, origin: int) -> np.ndarray:
    """``origin_T_k = inverse(X_origin) ∘ X_k`` of poses ``world [N, 3]`` (x m, y m, yaw rad) in
    any common frame; ``poses[origin]`` is exactly 0 and yaws are in ``(-pi, pi]``."""
    poses = se2_compose(se2_inverse(world[origin]), world)
    poses[origin] = 0.0  # exact, not 1e-17
    poses[:, 2] = wrap_angle(poses[:, 2])
    return poses
