"""Shared helpers of the pose-graph tests: random rooms, exact and noisy measurements."""
from __future__ import annotations

import gtsam
import numpy as np

from graph_covis_pyg.geometry.frames import se2_compose, se2_inverse, se2_relative, wrap_angle
from graph_covis_pyg.posegraph import MatchEdge, PairPredictions


def random_world(n: int, rng: np.random.Generator) -> np.ndarray:
    """Random world_T_k [N, 3] in a 8 m x 8 m room."""
    return np.column_stack([rng.uniform(-4, 4, (n, 2)), rng.uniform(-np.pi, np.pi, n)])


def exact_rel(world: np.ndarray) -> np.ndarray:
    """True i_T_j [N, N, 3]."""
    return se2_relative(world[:, None], world[None, :])


def errors(poses: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """(max position error m, max |yaw error| rad) in the common frame (no alignment)."""
    ate = np.linalg.norm(poses[:, :2] - truth[:, :2], axis=1).max()
    are = np.abs(wrap_angle(poses[:, 2] - truth[:, 2])).max()
    return float(ate), float(are)


def noisy_predictions(
    world: np.ndarray, rng: np.random.Generator, sigma_t: float, sigma_r: float
) -> PairPredictions:
    """Both directions perturbed independently (so i_T_j != inverse(j_T_i)), scores in [0.3, 0.9]."""
    n = len(world)
    noise = np.concatenate([rng.normal(0, sigma_t, (n, n, 2)), rng.normal(0, sigma_r, (n, n, 1))], -1)
    return PairPredictions(exact_rel(world) + noise, rng.uniform(0.3, 0.9, (n, n)))


def to_array(values: gtsam.Values, n: int) -> np.ndarray:
    poses = [values.atPose2(k) for k in range(n)]
    return np.array([[p.x(), p.y(), p.theta()] for p in poses])


def match_edge(world: np.ndarray, i: int, j: int, inliers: int = 100, length: bool = True,
               yaw_err: float = 0.0, dir_err: float = 0.0) -> MatchEdge:
    """The true i_T_j as a MatchEdge (optionally with errors on yaw and direction angle, rad)."""
    rel = se2_relative(world[i], world[j])
    phi = np.arctan2(rel[1], rel[0]) + dir_err
    return MatchEdge(i, j, float(wrap_angle(rel[2] + yaw_err)), np.array([np.cos(phi), np.sin(phi)]), inliers,
                     np.radians(0.3), np.radians(0.5), float(np.linalg.norm(rel[:2])) if length else None)


def in_frame(world: np.ndarray, origin: int) -> np.ndarray:
    return se2_compose(se2_inverse(world[origin]), world)
