"""Tests of the floor-line lengths (graph_covis_pyg/geometry/floor_lines.py) on a synthetic room
whose floor lines are projected exactly."""
from __future__ import annotations

import math

import numpy as np
import pytest

from graph_covis_pyg.geometry.floor_lines import (FloorLineParams, length_from_floor_lines, select_floor_lines,
                                                  wall_offsets)
from graph_covis_pyg.geometry.frames import rot2
from graph_covis_pyg.geometry.manhattan import wrap_mod90
from graph_covis_pyg.testing import floor_line_segments

HEIGHT = 1.5
# A 7 m x 6 m room along the world axes.
CORNERS = np.array([[-1.5, -1.0], [5.5, -1.0], [5.5, 5.0], [-1.5, 5.0]])


def floor_segments(pose: np.ndarray, height: float = HEIGHT, extra: list = ()) -> tuple[np.ndarray, ...]:
    return floor_line_segments(pose, CORNERS, height, extra=extra)


def offsets_of(pose: np.ndarray, yaw_error: float = 0.0, **kw) -> tuple:
    seg = floor_segments(pose, **kw)
    lines = select_floor_lines(*seg, float(wrap_mod90(pose[2])))
    return wall_offsets(lines, pose[2] + yaw_error, HEIGHT)


def test_offsets_are_the_walls_distances() -> None:
    pose = np.array([1.0, 0.5, 0.7])
    (y, wy), (x, wx) = offsets_of(pose)
    assert len(y) == 12 and len(x) == 12 and np.all(wy > 0)
    np.testing.assert_allclose(np.unique(np.round(y, 6)), [-1.5, 4.5], atol=1e-6)     # south, north walls
    np.testing.assert_allclose(np.unique(np.round(x, 6)), [-2.5, 4.5], atol=1e-6)     # west, east walls


def test_select_keeps_only_floor_lines_along_the_walls() -> None:
    pose = np.array([1.0, 0.5, 0.3])
    normal, start, end, length = floor_segments(pose)
    # The same edges lifted above the horizon (a ceiling) and one diagonal line on the floor.
    ceil = floor_segments(pose, height=HEIGHT - 2.6)
    diag = floor_segments(pose, extra=[(np.array([0.0, 0.0]), np.array([3.0, 3.0]), 0.0)])
    mh = float(wrap_mod90(pose[2]))
    assert len(select_floor_lines(normal, start, end, length, mh)) == 24
    assert len(select_floor_lines(*ceil, mh)) == 0
    assert len(select_floor_lines(*diag, mh)) == 24
    assert len(select_floor_lines(normal, start, end, length, float("nan"))) == 0


@pytest.mark.parametrize("j_pose", [np.array([3.5, 3.0, -2.0]), np.array([-0.5, 4.0, 1.1])])
def test_the_length_along_a_known_direction(j_pose: np.ndarray) -> None:
    i_pose = np.array([1.0, 0.5, 0.7])
    b = j_pose[:2] - i_pose[:2]
    true = float(np.linalg.norm(b))
    # A rug's edge and a table's edge (at 0.75 m) that only panorama i sees.
    clutter = [(np.array([0.0, 0.0]), np.array([4.0, 0.0]), 0.0), (np.array([0.5, 2.0]), np.array([2.5, 2.0]), 0.75)]
    oi = wall_offsets(select_floor_lines(*floor_segments(i_pose, extra=clutter), float(wrap_mod90(i_pose[2]))),
                      i_pose[2], HEIGHT)
    oj = offsets_of(j_pose)
    found = length_from_floor_lines(oi, oj, b / true, math.radians(1.0))
    assert abs(found.length / true - 1) < 0.02
    assert abs(math.atan2(b[1], b[0]) - found.angle) < math.radians(2.5)
    assert found.ratio >= FloorLineParams().min_ratio
    # A direction 2° off (within its sigma) still finds the length.
    off = rot2(math.radians(2.0)) @ (b / true)
    assert abs(length_from_floor_lines(oi, oj, off, math.radians(2.0)).length / true - 1) < 0.03


def test_a_wrong_quarter_turn_gives_no_right_length() -> None:
    i_pose, j_pose = np.array([1.0, 0.5, 0.7]), np.array([3.5, 3.0, -2.0])
    b = j_pose[:2] - i_pose[:2]
    true = float(np.linalg.norm(b))
    oi, oj = offsets_of(i_pose), offsets_of(j_pose, yaw_error=0.5 * math.pi)
    found = length_from_floor_lines(oi, oj, b / true, math.radians(1.0))
    assert not (abs(found.length / true - 1) < 0.05)


def test_no_shared_lines_no_length() -> None:
    empty = (np.zeros(0), np.zeros(0))
    found = length_from_floor_lines((empty, empty), offsets_of(np.array([1.0, 0.5, 0.7])), np.array([1.0, 0.0]))
    assert math.isnan(found.length) and found.score == 0.0


def test_profiles_built_once_give_the_same_length() -> None:
    from graph_covis_pyg.geometry.floor_lines import wall_profiles

    i_pose, j_pose = np.array([1.0, 0.5, 0.7]), np.array([3.5, 3.0, -2.0])
    oi, oj = offsets_of(i_pose), offsets_of(j_pose)
    b = (j_pose[:2] - i_pose[:2]) / np.linalg.norm(j_pose[:2] - i_pose[:2])
    assert length_from_floor_lines(wall_profiles(oi), wall_profiles(oj), b) == length_from_floor_lines(oi, oj, b)
    with pytest.raises(ValueError, match="FloorLineParams"):
        length_from_floor_lines(wall_profiles(oi, FloorLineParams(sigma_m=0.1)), wall_profiles(oj), b)
