r"""The measurements pose graphs are built from: CoVisPose's pairwise predictions of a group
(:class:`PairPredictions`) and feature-match relative poses of a pair (:class:`MatchEdge`).

numpy only (no networkx, no GTSAM), so that :mod:`graph_covis_pyg.matching`, which builds
:class:`MatchEdge`\ s, imports it without the solvers.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np

from ..geometry.frames import se2_inverse

__all__ = ["PairPredictions", "MatchEdge"]


@dataclass
class PairPredictions:
    """Pairwise predictions of one group of ``N`` panoramas.

    Attributes:
        rel_pose: ``[N, N, 3]`` with ``rel_pose[i, j]`` the predicted ``i_T_j``
            = pose of pano ``j`` in pano ``i``'s frame (x, y metres, yaw radians).
            The diagonal is ignored.
        score: ``[N, N]`` predicted co-visibility of the ordered pair ``(i, j)``
            (in ``[0, 1]`` for CoVisPose; any finite value is accepted). Need not be
            symmetric: :meth:`pair_score` takes the mean of both directions.
            The diagonal is ignored.
    """

    rel_pose: np.ndarray
    score: np.ndarray

    def __post_init__(self) -> None:
        self.rel_pose = np.asarray(self.rel_pose, dtype=np.float64)
        self.score = np.asarray(self.score, dtype=np.float64)
        shape = self.rel_pose.shape
        if len(shape) != 3 or shape[0] != shape[1] or shape[2] != 3:
            raise ValueError(f"rel_pose must be [N, N, 3], got {self.rel_pose.shape}")
        n = self.rel_pose.shape[0]
        if n < 1:
            raise ValueError("a group needs at least one panorama")
        if self.score.shape != (n, n):
            raise ValueError(f"score must be [N, N] = [{n}, {n}], got {self.score.shape}")
        off = ~np.eye(n, dtype=bool)
        if not (np.isfinite(self.rel_pose[off]).all() and np.isfinite(self.score[off]).all()):
            raise ValueError("rel_pose and score must be finite off the diagonal (every pair predicted)")

    @property
    def n(self) -> int:
        """Number of panoramas ``N``."""
        return self.rel_pose.shape[0]

    def pair_score(self) -> np.ndarray:
        """Symmetric pair score ``[N, N]``: mean of ``score[i, j]`` and ``score[j, i]``; 0 on the diagonal."""
        sym = 0.5 * (self.score + self.score.T)
        np.fill_diagonal(sym, 0.0)
        return sym

    @classmethod
    def from_pairs(
        cls, n: int, pairs: Mapping[tuple[int, int], tuple[np.ndarray, float]]
    ) -> "PairPredictions":
        """Build from ``{(i, j): (i_T_j [3], score)}``.

        A pair given in one direction only gets the other by SE(2) inversion
        with the same score. Every unordered pair must be given at least once.

        Args:
            n: number of panoramas ``N``.
            pairs: ordered pair -> (predicted ``i_T_j`` (x m, y m, yaw rad), co-visibility score).
        """
        rel_pose = np.full((n, n, 3), np.nan)
        score = np.full((n, n), np.nan)
        for (i, j), (pose, s) in pairs.items():
            if not (0 <= i < n and 0 <= j < n) or i == j:
                raise ValueError(f"pair {(i, j)} is not a pair of distinct nodes in [0, {n})")
            rel_pose[i, j] = np.asarray(pose, dtype=np.float64).reshape(3)
            score[i, j] = float(s)
        for i in range(n):
            for j in range(n):
                if i != j and np.isnan(score[i, j]):
                    if np.isnan(score[j, i]):
                        raise ValueError(f"pair {(i, j)} is predicted in neither direction")
                    rel_pose[i, j] = se2_inverse(rel_pose[j, i])
                    score[i, j] = score[j, i]
        np.fill_diagonal(score, 0.0)
        rel_pose[np.arange(n), np.arange(n)] = 0.0
        return cls(rel_pose=rel_pose, score=score)


@dataclass
class MatchEdge:
    """Relative pose of one pair from feature matches (up to the baseline length).

    Attributes:
        i, j: panoramas of the pair (the pose is of ``j`` in ``i``'s frame).
        yaw: yaw of ``i_T_j`` (radians).
        direction: ``[2]`` unit vector, the position of ``j`` in ``i``'s frame.
        num_inliers: matches consistent with the pose.
        yaw_std, direction_std: 1-sigma uncertainties (radians) of ``yaw`` and of the angle of
            ``direction``.
        length: baseline length ``|i_T_j[:2]|`` (metres) from floor points at the camera
            height, or ``None`` when too few floor points were matched.
    """

    i: int
    j: int
    yaw: float
    direction: np.ndarray
    num_inliers: int
    yaw_std: float
    direction_std: float
    length: float | None = None

    def __post_init__(self) -> None:
        d = np.asarray(self.direction, dtype=np.float64).reshape(2)
        self.direction = d / np.linalg.norm(d)

    def pose(self, length: float) -> np.ndarray:
        """``i_T_j [3]`` with baseline ``length`` (metres)."""
        return np.array([length * self.direction[0], length * self.direction[1], self.yaw])

    def reversed(self) -> "MatchEdge":
        """The same measurement as a pose of ``i`` in ``j``'s frame."""
        back = se2_inverse(self.pose(1.0))
        return MatchEdge(self.j, self.i, float(back[2]), back[:2], self.num_inliers, self.yaw_std,
                         self.direction_std, self.length)
