"""Layout consistency of poses from floor-wall boundaries (graph_covis_pyg.posegraph.layout)."""
from types import SimpleNamespace

import numpy as np
import pytest

from graph_covis_pyg.geometry.labels import boundary_angles
from graph_covis_pyg.posegraph.layout import free_space_violations, layout_violation

WIDTH = 256
# An L-shaped room (metres): no rotation or reflection maps it onto itself.
ROOM = SimpleNamespace(walls=np.array([[0, 0], [6, 0], [6, 3], [3, 3], [3, 5], [0, 5]], float), occluders=[])
POSES = np.array([[1.0, 1.0, 0.3], [4.5, 1.5, 1.9], [1.5, 4.0, -2.2]])


def _boundaries(poses: np.ndarray, height: float = 1.5) -> np.ndarray:
    return np.stack([boundary_angles(ROOM, SimpleNamespace(xy=p[:2], yaw=p[2], camera_height=height), WIDTH)
                     for p in poses])


def test_right_poses_do_not_cut_into_free_floor():
    share, counted = free_space_violations(POSES, _boundaries(POSES), 1.5)
    off = ~np.eye(3, dtype=bool)
    assert np.all(counted[off] > 100)
    assert np.nanmax(share[off]) < 0.02
    assert np.isnan(np.diag(share)).all()


@pytest.mark.parametrize("change", [np.array([0.0, 0.0, np.pi / 2]), np.array([0.0, 0.0, np.pi]),
                                    np.array([1.2, -0.6, 0.0])])
def test_a_wrong_rotation_or_position_cuts_into_free_floor(change):
    boundary = _boundaries(POSES)
    wrong = POSES.copy()
    wrong[1] += change
    right = layout_violation(POSES, boundary, 1.5)
    assert layout_violation(wrong, boundary, 1.5) > right + 0.05


def test_poses_in_any_frame_score_the_same():
    boundary = _boundaries(POSES)
    c, s = np.cos(0.7), np.sin(0.7)
    moved = POSES.copy()
    moved[:, :2] = POSES[:, :2] @ np.array([[c, s], [-s, c]]) + [3.0, -2.0]
    moved[:, 2] += 0.7
    wrong = POSES.copy()
    wrong[2, 2] += np.pi / 2
    assert layout_violation(moved, boundary, 1.5) == pytest.approx(layout_violation(POSES, boundary, 1.5), abs=1e-9)
    assert layout_violation(wrong, boundary, 1.5) > 0.05


def test_boundaries_above_the_horizon_say_nothing():
    boundary = np.full((3, WIDTH), 0.1)
    share, counted = free_space_violations(POSES, boundary, 1.5)
    assert np.isnan(share).all() and (counted == 0).all()
    assert np.isnan(layout_violation(POSES, boundary, 1.5))


def test_shapes_are_checked():
    with pytest.raises(ValueError, match="boundary"):
        free_space_violations(POSES, np.zeros((2, WIDTH)), 1.5)
    with pytest.raises(ValueError, match="poses"):
        free_space_violations(POSES[:, :2], np.zeros((3, WIDTH)), 1.5)
