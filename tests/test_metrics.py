"""ATE / ARE after SE(2) alignment, summaries and group connectivity."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from graph_covis_pyg.geometry import frames as F
from graph_covis_pyg.geometry.alignment import align_poses, align_se2
from graph_covis_pyg.metrics import group_connectivity, pose_errors, summarize

RNG = np.random.default_rng(0)


def random_poses(n: int) -> np.ndarray:
    return np.concatenate([RNG.uniform(-5, 5, (n, 2)), RNG.uniform(-np.pi, np.pi, (n, 1))], -1)


@pytest.mark.parametrize("n", [2, 3, 5])
def test_rigid_transform_of_truth_has_zero_error(n: int) -> None:
    for _ in range(10):
        gt = random_poses(n)
        world_T_pred = random_poses(1)[0]
        pred = F.se2_compose(world_T_pred, gt)  # the truth seen from another frame
        ate, are = pose_errors(pred, gt)
        assert ate.shape == are.shape == (n,)
        np.testing.assert_allclose(ate, 0.0, atol=1e-9)
        np.testing.assert_allclose(are, 0.0, atol=1e-9)


def test_align_se2_recovers_rotation_and_degenerate_cases() -> None:
    src = RNG.uniform(-3, 3, (6, 2))
    R_true, t_true = F.rot2(2.5), np.array([1.0, -4.0])
    R, t = align_se2(src, src @ R_true.T + t_true)
    np.testing.assert_allclose(R, R_true, atol=1e-12)
    np.testing.assert_allclose(t, t_true, atol=1e-12)
    # N = 1: identity rotation, pure translation.
    R, t = align_se2(np.array([[1.0, 2.0]]), np.array([[4.0, 0.0]]))
    np.testing.assert_allclose(R, np.eye(2))
    np.testing.assert_allclose(t, [3.0, -2.0])
    with pytest.raises(ValueError, match="N, 2"):
        align_se2(np.zeros((3, 2)), np.zeros((2, 2)))


def test_align_poses_undoes_a_rigid_motion_with_wrapped_yaws() -> None:
    rng = np.random.default_rng(7)  # its own draws: the shared RNG feeds later tests
    truth = np.column_stack([rng.uniform(-5, 5, (5, 2)), rng.uniform(-np.pi, np.pi, 5)])
    moved = F.se2_compose(np.array([3.0, -1.0, 2.9]), truth)  # the same poses in another frame
    aligned = align_poses(moved, truth)
    np.testing.assert_allclose(aligned[:, :2], truth[:, :2], atol=1e-9)
    np.testing.assert_allclose(F.wrap_angle(aligned[:, 2] - truth[:, 2]), 0.0, atol=1e-9)
    assert np.all(np.abs(aligned[:, 2]) <= np.pi)


def test_mirrored_estimate_does_not_align() -> None:
    gt = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.5], [0.0, 1.0, -1.0], [1.0, 3.0, 2.0]])
    mirror = gt * np.array([1.0, -1.0, -1.0])  # reflection y -> -y (yaws mirrored too)
    R, _ = align_se2(mirror[:, :2], gt[:, :2])
    assert np.linalg.det(R) == pytest.approx(1.0)
    ate, are = pose_errors(mirror, gt)
    assert ate.mean() > 0.3
    assert are.max() > 10.0


def test_two_cameras_stretched_baseline() -> None:
    # Truth (0, 0), (1, 0); prediction (0, 0), (1, 0.3), same yaws. The best rotation turns the
    # predicted baseline onto the true one (by -atan 0.3), the centroids coincide, so each camera
    # is off by half the length excess and both yaws by atan 0.3.
    gt = np.array([[0.0, 0.0, 0.2], [1.0, 0.0, -1.0]])
    pred = np.array([[0.0, 0.0, 0.2], [1.0, 0.3, -1.0]])
    ate, are = pose_errors(pred, gt)
    np.testing.assert_allclose(ate, (np.sqrt(1.09) - 1) / 2)
    np.testing.assert_allclose(are, np.degrees(np.arctan(0.3)))


def test_three_cameras_one_moved_and_one_yaw_off() -> None:
    # Truth on a line (-1, 0), (0, 0), (1, 0); the middle camera
    # moved by 0.3 m along x. Collinear points keep the rotation at 0 (cross sums vanish), the
    # centroid shifts by 0.1: errors 0.1, 0.2, 0.1. A 10 degree yaw error on camera 2 is kept.
    gt = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 3.0]])
    pred = gt.copy()
    pred[1, 0] += 0.3
    pred[2, 2] += np.radians(10.0)
    ate, are = pose_errors(pred, gt)
    np.testing.assert_allclose(ate, [0.1, 0.2, 0.1], atol=1e-12)
    np.testing.assert_allclose(are, [0.0, 0.0, 10.0], atol=1e-9)  # 3 + 10 deg wraps correctly


def test_yaw_error_wraps() -> None:
    gt = np.array([[0.0, 0.0, np.pi - 0.01], [1.0, 0.0, 0.0]])
    pred = np.array([[0.0, 0.0, -np.pi + 0.01], [1.0, 0.0, 0.0]])
    _, are = pose_errors(pred, gt)
    np.testing.assert_allclose(are, [np.degrees(0.02), 0.0], atol=1e-9)


def test_torch_input() -> None:
    gt = random_poses(4)
    pred = F.se2_compose(np.array([0.3, -1.0, 1.2]), gt)
    pred[0, :2] += [0.2, 0.0]
    ate_np, are_np = pose_errors(pred, gt)
    ate_t, are_t = pose_errors(torch.tensor(pred, dtype=torch.float32, requires_grad=True), torch.tensor(gt))
    assert isinstance(ate_t, np.ndarray)
    np.testing.assert_allclose(ate_t, ate_np, atol=1e-5)
    np.testing.assert_allclose(are_t, are_np, atol=1e-3)
    assert ate_np[0] > 0.1


def test_summarize_population_std() -> None:
    out = summarize(np.array([1.0, 2.0, 3.0, 10.0]))
    assert out == pytest.approx({"mean": 4.0, "median": 2.5, "std": np.sqrt(12.5)})
    assert summarize(torch.tensor([2.0]))["std"] == 0.0
    with pytest.raises(ValueError):
        summarize(np.array([]))


def test_group_connectivity() -> None:
    s = np.array([[1.0, 0.5, 0.0], [0.5, 1.0, 0.3], [0.0, 0.3, 1.0]])
    assert group_connectivity(s) == {"fully_connected": False, "connectivity_percent": pytest.approx(200 / 3)}
    out = group_connectivity(torch.ones(3, 3))
    assert out["fully_connected"] is True and out["connectivity_percent"] == 100.0


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("where", ["pred", "gt"])
@pytest.mark.parametrize("col", [0, 2])  # a position or a yaw
def test_non_finite_input_is_refused_naming_the_argument(bad: float, where: str, col: int) -> None:
    pred, gt = random_poses(4), random_poses(4)
    (pred if where == "pred" else gt)[2, col] = bad
    with pytest.raises(ValueError, match=rf"^{where}\b.*(NaN|inf)"):
        pose_errors(pred, gt)
    with pytest.raises(ValueError, match=rf"^{where}\b"):  # torch input too
        pose_errors(torch.from_numpy(pred), torch.from_numpy(gt))


def test_alignment_refuses_non_finite_input_naming_the_argument() -> None:
    good = random_poses(3)
    bad = good.copy()
    bad[1, 0] = np.nan
    with pytest.raises(ValueError, match=r"^src\b"):
        align_se2(bad[:, :2], good[:, :2])
    with pytest.raises(ValueError, match=r"^dst\b"):
        align_se2(good[:, :2], bad[:, :2])
    yaw_bad = good.copy()
    yaw_bad[0, 2] = np.inf  # a yaw only: align_se2 never sees it
    with pytest.raises(ValueError, match=r"^poses\b"):
        align_poses(yaw_bad, good)
    with pytest.raises(ValueError, match=r"^ref\b"):
        align_poses(good, bad)


def test_relative_rotation_errors_ignore_the_frame_and_the_translations() -> None:
    from graph_covis_pyg.metrics import relative_rotation_errors

    gt = np.array([[0.0, 0.0, 0.1], [2.0, 0.0, 1.0], [0.0, 3.0, -2.0]])
    pred = gt.copy()
    pred[:, :2] += np.array([[0.5, -0.2], [3.0, 1.0], [-1.0, 0.0]])   # translations do not matter
    pred[:, 2] += 0.8                                                   # nor a common rotation
    assert np.allclose(relative_rotation_errors(pred, gt), 0.0, atol=1e-12)
    pred[2, 2] += np.radians(5.0)                                       # pano 2 off by 5°
    assert np.allclose(relative_rotation_errors(pred, gt), [0.0, 5.0, 5.0])
    pred[2, 2] += np.pi                                                 # wrapped: 185° -> 175°
    assert np.allclose(relative_rotation_errors(pred, gt), [0.0, 175.0, 175.0])
