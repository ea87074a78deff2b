"""Positions of a group from relative translations under known yaws."""
from __future__ import annotations

import numpy as np
import pytest

from graph_covis_pyg.geometry.frames import se2_relative
from graph_covis_pyg.geometry.known_rotation import (positions_from_directions, positions_from_directions_and_lengths,
                                                      positions_from_relative, resolve_positions)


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


def _directions(xy: np.ndarray, pairs: list[tuple[int, int]], sigma: float = 0.01) -> dict:
    out = {}
    for i, j in pairs:
        d = xy[j] - xy[i]
        out[(i, j)] = (d / np.linalg.norm(d), sigma)
    return out


def test_directions_and_lengths_place_parts_that_directions_leave_free() -> None:
    """Two triangles that share panorama 2, and panorama 5 reached by one direction: directions
    alone fix neither the triangles' relative scale nor 5's distance; a length in each part does."""
    xy = np.array([[0.0, 0.0], [3.0, 0.5], [1.5, 2.5], [4.0, 3.5], [2.0, 5.0], [-1.0, 4.0]])
    pairs = [(0, 1), (0, 2), (1, 2), (2, 3), (2, 4), (3, 4), (4, 5)]
    dirs = _directions(xy, pairs)
    true_len = {p: float(np.linalg.norm(xy[p[1]] - xy[p[0]])) for p in pairs}
    # one exact length per free part, the others loose and wrong by a factor of 2 either way
    exact = {(0, 1), (3, 4), (4, 5)}
    lengths = {p: (true_len[p], 0.1) if p in exact else (true_len[p] * (2.0 if k % 2 else 0.5), 1.0)
               for k, p in enumerate(pairs)}
    got, reached = positions_from_directions_and_lengths(6, dirs, lengths, anchor=0)
    assert reached.all()
    # the loose lengths pull each part's scale by a few per cent at most (weights 1 against 100)
    assert np.abs(got - (xy - xy[0])).max() < 0.1
    # the scale-free shape cannot: however it is scaled, 5's distance from 4 is not the others'
    shape, _ = positions_from_directions(6, dirs, anchor=0)
    ratio = [np.linalg.norm(shape[j] - shape[i]) / true_len[(i, j)] for i, j in [(0, 1), (4, 5)]]
    assert abs(ratio[0] / ratio[1] - 1) > 0.1


def test_a_wrong_length_among_consistent_ones_is_down_weighted() -> None:
    xy = np.array([[0.0, 0.0], [3.0, 0.5], [1.5, 2.5], [4.0, 3.5]])
    pairs = [(0, 1), (0, 2), (1, 2), (1, 3), (2, 3), (0, 3)]
    lengths = {p: (float(np.linalg.norm(xy[p[1]] - xy[p[0]])), 0.1) for p in pairs}
    lengths[(0, 3)] = (lengths[(0, 3)][0] * 2.5, 0.1)     # furniture taken for the floor
    got, _ = positions_from_directions_and_lengths(4, _directions(xy, pairs), lengths, anchor=0)
    assert np.abs(got - xy).max() < 0.1 * np.abs(xy).max()


def test_directions_and_lengths_refuse_a_pair_without_a_length() -> None:
    xy = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    dirs = _directions(xy, [(0, 1), (0, 2)])
    with pytest.raises(ValueError, match=r"\(0, 2\)"):
        positions_from_directions_and_lengths(3, dirs, {(0, 1): (1.0, 0.1)})
    with pytest.raises(ValueError, match="positive"):
        positions_from_directions_and_lengths(3, dirs, {(0, 1): (1.0, 0.1), (0, 2): (-1.0, 0.1)})


def test_directions_that_do_not_close_do_not_shrink_a_pair_to_a_point() -> None:
    """A nearly collinear triplet (2 between 0 and 1) whose directions disagree by several
    degrees, as real matches do: no pair may collapse below half its measured length."""
    xy = np.array([[0.0, 0.0], [4.4, 0.0], [2.5, 0.0]])
    turn = lambda d, deg: np.array([[np.cos(np.radians(deg)), -np.sin(np.radians(deg))],  # noqa: E731
                                    [np.sin(np.radians(deg)), np.cos(np.radians(deg))]]) @ d
    true_dir = {p: d for p, (d, _) in _directions(xy, [(0, 1), (0, 2), (1, 2)]).items()}
    dirs = {(0, 1): (turn(true_dir[(0, 1)], -4.0), 0.018), (0, 2): (turn(true_dir[(0, 2)], 5.0), 0.017),
            (1, 2): (true_dir[(1, 2)], 0.017)}
    lengths = {(0, 1): (3.8, 1.0), (0, 2): (1.9, 1.0), (1, 2): (1.9, 0.1)}
    got, _ = positions_from_directions_and_lengths(3, dirs, lengths, anchor=0)
    for (i, j), (length, _) in lengths.items():
        assert np.linalg.norm(got[j] - got[i]) > 0.45 * length
    assert abs(np.linalg.norm(got[2] - got[1]) - 1.9) < 0.2      # the measured length holds
    # without the bound the stiff directions would rather shrink (0, 2) to nothing
    free, _ = positions_from_directions_and_lengths(3, dirs, lengths, anchor=0, min_ratio=0.0)
    assert np.linalg.norm(free[2] - free[0]) < 0.2
