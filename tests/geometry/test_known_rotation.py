"""Positions of a group from relative translations under known yaws."""
from __future__ import annotations

import numpy as np
import pytest

from graph_covis_pyg.geometry.frames import se2_relative
from graph_covis_pyg.geometry.known_rotation import positions_from_relative, resolve_positions


def _group(n: int = 5, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(-4, 4, (n, 2)), rng.uniform(-np.pi, np.pi, n)])


def test_exact_relative_translations_give_the_true_positions() -> None:
    poses = _group()
    rel = {(i, j): se2_relative(poses[i], poses[j])[:2] for i in range(5) for j in range(5) if i != j}
    xy = positions_from_relative(poses[:, 2], rel, anchor=2, anchor_xy=poses[2, :2])
    assert np.allclose(xy, poses[:, :2], atol=1e-6)


def test_one_gross_outlier_pair_is_down_weighted() -> None:
    poses = _group(seed=1)
    rel = {(i, j): se2_relative(poses[i], poses[j])[:2] for i in range(5) for j in range(i + 1, 5)}
    rel[(0, 3)] = rel[(0, 3)] + np.array([3.0, -2.0])          # a wrong pair, 3.6 m off
    robust = positions_from_relative(poses[:, 2], rel, anchor_xy=poses[0, :2])
    plain = positions_from_relative(poses[:, 2], rel, anchor_xy=poses[0, :2], huber_m=1e3)
    err = lambda xy: np.linalg.norm(xy - poses[:, :2], axis=1).max()  # noqa: E731
    assert err(robust) < 0.5 * err(plain)


def test_resolve_is_a_fixed_point_and_turns_pairs_with_their_first_panorama() -> None:
    poses = _group(4, seed=2)
    same = resolve_positions(poses, poses[:, 2], origin=1)
    assert np.allclose(same, poses, atol=1e-6)
    # Every yaw turned by the same angle about the origin's camera: the whole group turns with it.
    turned = resolve_positions(poses, poses[:, 2] + 0.5, origin=1)
    centred = poses[:, :2] - poses[1, :2]
    c, s = np.cos(0.5), np.sin(0.5)
    expected = centred @ np.array([[c, s], [-s, c]]) + poses[1, :2]
    assert np.allclose(turned[:, :2], expected, atol=1e-6)
    assert np.allclose(turned[1, :2], poses[1, :2])


def test_bad_pairs_are_refused() -> None:
    with pytest.raises(ValueError, match="bad pair"):
        positions_from_relative(np.zeros(2), {(0, 0): np.zeros(2)})
    with pytest.raises(ValueError, match="finite"):
        positions_from_relative(np.zeros(2), {(0, 1): np.array([np.nan, 0.0])})
