"""Upright 2-DOF relative pose on synthetic bearings with known poses (frames.py conventions)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from graph_covis_pyg.geometry.frames import (
    azimuth_to_column,
    bearings_from_pixels,
    direction_to_azimuth,
    elevation_to_row,
    se2_apply,
    se2_inverse,
    se2_relative,
)
from graph_covis_pyg.geometry.upright import (
    UprightPose,
    refine_upright,
    solve_upright_minimal,
    solve_upright_pose,
    upright_cheirality,
    upright_residuals,
    upright_scale_from_floor,
)
from graph_covis_pyg.geometry.upright import _residuals_jac, solve_direction_known_yaw

WORLD_T_I = np.array([1.0, 2.0, 0.4])
WORLD_T_J = np.array([2.6, 1.1, -1.9])


def bearings_in(world_T_pano: np.ndarray, points: np.ndarray, camera_height: float) -> np.ndarray:
    """Unit bearings ``[M, 3]`` of world points ``[M, 3]`` (z above the floor) from a camera at
    ``camera_height`` above the floor point of ``world_T_pano``, through frames.py only."""
    local = se2_apply(se2_inverse(world_T_pano), points[:, :2])
    v = np.column_stack([local, points[:, 2] - camera_height])
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def room_points(rng: np.random.Generator, n: int, height: float = 2.6) -> np.ndarray:
    """Points ``[n, 3]`` spread through a 7 m x 6 m room (metres, floor at z = 0)."""
    return np.column_stack([rng.uniform(-2.0, 5.0, n), rng.uniform(-1.5, 4.5, n), rng.uniform(0.0, height, n)])


def perturb(f: np.ndarray, sigma_deg: float, rng: np.random.Generator) -> np.ndarray:
    f = f + rng.normal(0.0, math.radians(sigma_deg), f.shape)
    return f / np.linalg.norm(f, axis=1, keepdims=True)


def truth() -> tuple[float, float, np.ndarray]:
    i_T_j = se2_relative(WORLD_T_I, WORLD_T_J)
    return float(i_T_j[2]), math.atan2(i_T_j[1], i_T_j[0]), i_T_j


def matches(n: int = 500, outlier_ratio: float = 0.5, noise_deg: float = 0.2, seed: int = 0):
    rng = np.random.default_rng(seed)
    pts = room_points(rng, n)
    f_i = perturb(bearings_in(WORLD_T_I, pts, 1.5), noise_deg, rng)
    f_j = perturb(bearings_in(WORLD_T_J, pts, 1.5), noise_deg, rng)
    out = np.zeros(n, dtype=bool)
    out[rng.choice(n, int(round(outlier_ratio * n)), replace=False)] = True
    f_j[out] = bearings_in(WORLD_T_J, room_points(rng, int(out.sum())), 1.5)  # wrong 3-D points
    return f_i, f_j, out


def angle_deg(a: float, b: float) -> float:
    return abs(math.degrees(math.remainder(a - b, 2 * math.pi)))


def test_jacobian_matches_finite_differences() -> None:
    f_i, f_j, _ = matches(40, 0.0, 0.5)
    _, jac = _residuals_jac(0.3, -1.2, f_i, f_j, jacobian=True)
    h = 1e-6
    num = np.column_stack([
        (_residuals_jac(0.3 + h, -1.2, f_i, f_j, False)[0] - _residuals_jac(0.3 - h, -1.2, f_i, f_j, False)[0]) / (2 * h),
        (_residuals_jac(0.3, -1.2 + h, f_i, f_j, False)[0] - _residuals_jac(0.3, -1.2 - h, f_i, f_j, False)[0]) / (2 * h),
    ])
    np.testing.assert_allclose(jac, num, atol=1e-7)


def test_minimal_solver_recovers_truth_with_the_right_sign() -> None:
    yaw, phi, _ = truth()
    f_i, f_j, _ = matches(60, 0.0, 0.0, seed=1)
    for k in range(0, 60, 2):
        sols = solve_upright_minimal(f_i[k : k + 2], f_j[k : k + 2])
        assert 1 <= len(sols) <= 4
        # The true pose is among the solutions, with t's sign (not phi + pi) fixed by cheirality.
        err = [max(angle_deg(y, yaw), angle_deg(p, phi)) for y, p in sols]
        assert min(err) < 1e-6, (k, sols)
        assert all(angle_deg(p, phi + math.pi) > 1e-3 for y, p in sols if angle_deg(y, yaw) < 1e-6)
        # Every returned solution satisfies both constraints and cheirality.
        for y, p in sols:
            assert upright_residuals(y, p, f_i[k : k + 2], f_j[k : k + 2]).max() < 1e-8
            assert upright_cheirality(y, p, f_i[k : k + 2], f_j[k : k + 2]).all()
        assert not upright_cheirality(yaw, phi + math.pi, f_i[k : k + 2], f_j[k : k + 2]).any()


def test_minimal_solver_degenerate_samples() -> None:
    f_i, f_j, _ = matches(2, 0.0, 0.0)
    assert solve_upright_minimal(np.repeat(f_i[:1], 2, 0), np.repeat(f_j[:1], 2, 0)) == []
    bad = f_j.copy()
    bad[1] = np.nan
    assert solve_upright_minimal(f_i, bad) == []
    with pytest.raises(ValueError):
        solve_upright_minimal(f_i[:1], f_j[:1])


def test_ransac_with_half_outliers_and_noise() -> None:
    yaw, phi, i_T_j = truth()
    f_i, f_j, out = matches(500, 0.5, 0.2)
    pose = solve_upright_pose(f_i, f_j, rng=0)
    assert isinstance(pose, UprightPose)
    assert angle_deg(pose.yaw, yaw) < 0.3
    assert angle_deg(pose.phi, phi) < 1.0
    np.testing.assert_allclose(pose.direction, i_T_j[:2] / np.linalg.norm(i_T_j[:2]), atol=math.radians(1.0))
    # Nearly all true matches are inliers; few wrong ones pass the 1 degree epipolar test.
    assert (pose.inliers & ~out).sum() >= 0.95 * (~out).sum()
    assert (pose.inliers & out).sum() <= 0.1 * out.sum()
    assert pose.num_inliers == int(pose.inliers.sum())
    # Residuals near the 0.2 deg per-bearing noise, sigmas a fraction of it.
    assert math.radians(0.1) < pose.residual_rms < math.radians(0.4)
    assert 0 < pose.yaw_std < math.radians(0.1) and 0 < pose.direction_std < math.radians(0.3)
    # Deterministic given the seed.
    again = solve_upright_pose(f_i, f_j, rng=0)
    assert again.yaw == pose.yaw and np.array_equal(again.inliers, pose.inliers)
    assert solve_upright_pose(f_i, f_j).yaw == solve_upright_pose(f_i, f_j).yaw
    other = solve_upright_pose(f_i, f_j, rng=np.random.default_rng(3))
    assert angle_deg(other.yaw, yaw) < 0.3


def test_refinement_beats_the_minimal_sample() -> None:
    yaw, phi, _ = truth()
    f_i, f_j, _ = matches(200, 0.0, 0.3, seed=4)
    worse = 0
    for k in range(0, 40, 2):
        for y0, p0 in solve_upright_minimal(f_i[k : k + 2], f_j[k : k + 2]):
            if angle_deg(y0, yaw) > 5:
                continue
            y1, p1, cov, rms = refine_upright(f_i, f_j, y0, p0)
            e0 = math.hypot(angle_deg(y0, yaw), angle_deg(p0, phi))
            e1 = math.hypot(angle_deg(y1, yaw), angle_deg(p1, phi))
            assert e1 < 0.2 and cov is not None
            assert rms <= np.sqrt(np.mean(upright_residuals(y0, p0, f_i, f_j) ** 2)) + 1e-12
            worse += e1 > e0
    assert worse <= 1


def test_std_shrinks_with_more_inliers() -> None:
    few = solve_upright_pose(*matches(40, 0.0, 0.2, seed=2)[:2], rng=0)
    many = solve_upright_pose(*matches(640, 0.0, 0.2, seed=2)[:2], rng=0)
    # 16 x the matches: about 4 x smaller sigmas.
    assert many.yaw_std < 0.5 * few.yaw_std
    assert many.direction_std < 0.5 * few.direction_std


def test_pure_rotation_and_too_few_points_give_none() -> None:
    rng = np.random.default_rng(5)
    pts = room_points(rng, 300)
    moved = WORLD_T_J.copy()
    moved[:2] = WORLD_T_I[:2]  # same position, other heading
    f_i = perturb(bearings_in(WORLD_T_I, pts, 1.5), 0.2, rng)
    f_j = perturb(bearings_in(moved, pts, 1.5), 0.2, rng)
    assert solve_upright_pose(f_i, f_j, rng=0) is None
    f_i, f_j, _ = matches(7, 0.0, 0.0)
    assert solve_upright_pose(f_i, f_j) is None  # fewer than min_inliers
    assert solve_upright_pose(f_i[:1], f_j[:1]) is None
    assert solve_upright_pose(np.zeros((0, 3)), np.zeros((0, 3))) is None
    f_i, f_j, _ = matches(100, 0.0, 0.2)
    f_i[:50] = np.nan
    pose = solve_upright_pose(f_i, f_j, rng=0)  # unusable rows are ignored, never inliers
    assert pose is not None and not pose.inliers[:50].any()
    with pytest.raises(ValueError):
        solve_upright_pose(f_i, f_j[:10])


def test_consistent_with_frames_through_pixels() -> None:
    """A pose made with frames.py's i_T_j, rendered to equirectangular pixels, solves back to it."""
    width, height = 1024, 512
    rng = np.random.default_rng(7)
    for world_T_j in (WORLD_T_J, np.array([0.2, 3.1, 2.8]), np.array([1.5, 0.5, -0.3])):
        pts = room_points(rng, 300)
        i_T_j = se2_relative(WORLD_T_I, world_T_j)
        uv = []
        for pose in (WORLD_T_I, world_T_j):
            local = se2_apply(se2_inverse(pose), pts[:, :2])
            az = direction_to_azimuth(local)
            el = np.arctan2(pts[:, 2] - 1.5, np.linalg.norm(local, axis=1))
            uv.append(np.column_stack([azimuth_to_column(az, width), elevation_to_row(el, height)]))
        f_i = bearings_from_pixels(uv[0], width, height)
        f_j = bearings_from_pixels(uv[1], width, height)
        est = solve_upright_pose(f_i, f_j, rng=0)
        assert est is not None
        np.testing.assert_allclose(est.yaw, i_T_j[2], atol=1e-6)
        np.testing.assert_allclose(est.direction, i_T_j[:2] / np.linalg.norm(i_T_j[:2]), atol=1e-6)
        np.testing.assert_allclose(est.i_T_j(np.linalg.norm(i_T_j[:2])), i_T_j, atol=1e-6)


def test_bearings_from_pixels_conventions() -> None:
    w, h = 512, 256
    # Centre column looks along +y, u = W/4 along +x, the top row up, the middle row level.
    f = bearings_from_pixels(np.array([[w / 2, h / 2], [w / 4, h / 2], [0.0, h / 2], [w / 2, 0.0]]), w, h)
    np.testing.assert_allclose(f, [[0, 1, 0], [1, 0, 0], [0, -1, 0], [0, 0, 1]], atol=1e-12)
    # Integer pixel centres are shifted by half a pixel.
    np.testing.assert_allclose(
        bearings_from_pixels(np.array([[9.5, 20.5]]), w, h),
        bearings_from_pixels(np.array([[9.0, 20.0]]), w, h, pixel_center=0.0),
    )


def floor_and_wall_scene(rng: np.random.Generator, h_i: float, h_j: float, noise_deg: float):
    """150 floor points, then 300 wall points (room x in [-2, 5], y in [-1.5, 4.5], up to 2.6 m),
    then 40 points of a table top at 0.75 m."""
    floor = np.column_stack([rng.uniform(-2.0, 5.0, 150), rng.uniform(-1.5, 4.5, 150), np.zeros(150)])
    wall = rng.integers(0, 4, 300)
    x, y = rng.uniform(-2.0, 5.0, 300), rng.uniform(-1.5, 4.5, 300)
    x = np.where(wall == 2, -2.0, np.where(wall == 3, 5.0, x))
    y = np.where(wall == 0, -1.5, np.where(wall == 1, 4.5, y))
    walls = np.column_stack([x, y, rng.uniform(0.0, 2.6, 300)])
    table = np.column_stack([rng.uniform(2.0, 3.0, 40), rng.uniform(2.5, 3.5, 40), np.full(40, 0.75)])
    pts = np.concatenate([floor, walls, table])
    f_i = perturb(bearings_in(WORLD_T_I, pts, h_i), noise_deg, rng)
    f_j = perturb(bearings_in(WORLD_T_J, pts, h_j), noise_deg, rng)
    return f_i, f_j, pts


def test_floor_scale_recovers_the_baseline() -> None:
    rng = np.random.default_rng(8)
    baseline = float(np.linalg.norm(se2_relative(WORLD_T_I, WORLD_T_J)[:2]))
    f_i, f_j, pts = floor_and_wall_scene(rng, 1.5, 1.5, 0.2)
    pose = solve_upright_pose(f_i, f_j, rng=0)
    s = upright_scale_from_floor(f_i, f_j, pose, 1.5)
    assert s is not None and abs(s / baseline - 1) < 0.02
    # A wrong camera height scales the answer.
    assert abs(upright_scale_from_floor(f_i, f_j, pose, 3.0) / s - 2) < 1e-9
    # Points above the cameras and 4 floor points are too few floor points: no answer.
    high = UprightPose(pose.yaw, pose.direction, pose.inliers & (pts[:, 2] > 1.6), 0.0, 0.0, 0.0)
    high.inliers[:4] = True
    assert upright_scale_from_floor(f_i, f_j, high, 1.5) is None


def test_floor_scale_with_different_camera_heights() -> None:
    rng = np.random.default_rng(9)
    yaw, phi, i_T_j = truth()
    f_i, f_j, _ = floor_and_wall_scene(rng, 1.45, 1.6, 0.2)
    pose = UprightPose(yaw, np.array([math.cos(phi), math.sin(phi)]), np.ones(len(f_i), bool), 0.0, 0.0, 0.0)
    s = upright_scale_from_floor(f_i, f_j, pose, 1.45, 1.6)
    assert s is not None and abs(s / np.linalg.norm(i_T_j[:2]) - 1) < 0.02


def test_direction_known_yaw_recovers_the_baseline_from_half_outliers() -> None:
    yaw, phi, _ = truth()
    f_i, f_j, _ = matches(400, outlier_ratio=0.5, noise_deg=0.2, seed=4)
    pose = solve_direction_known_yaw(f_i, f_j, yaw)
    assert pose is not None and pose.yaw == pytest.approx(yaw) and pose.yaw_std == 0.0
    assert angle_deg(pose.phi, phi) < 0.3
    assert 150 < pose.num_inliers <= 230 and 0 < pose.direction_std < math.radians(0.1)
    # The floor-point length works on its inliers as on the free solver's.
    rng = np.random.default_rng(8)
    g_i, g_j, _ = floor_and_wall_scene(rng, 1.5, 1.5, 0.2)
    found = solve_direction_known_yaw(g_i, g_j, yaw)
    s = upright_scale_from_floor(g_i, g_j, found, 1.5)
    assert s is not None and abs(s / float(np.linalg.norm(truth()[2][:2])) - 1) < 0.02


def test_direction_known_yaw_counts_fewer_inliers_under_a_wrong_hypothesis() -> None:
    yaw, _, _ = truth()
    f_i, f_j, _ = matches(400, outlier_ratio=0.3, noise_deg=0.2, seed=5)
    counts = []
    for k in range(4):
        pose = solve_direction_known_yaw(f_i, f_j, yaw + k * math.pi / 2)
        counts.append(0 if pose is None else pose.num_inliers)
    assert counts[0] > 250 and max(counts[1:]) < 0.25 * counts[0]


def test_direction_known_yaw_degenerate_inputs() -> None:
    yaw, _, _ = truth()
    f_i, f_j, _ = matches(4, outlier_ratio=0.0, seed=6)
    assert solve_direction_known_yaw(f_i, f_j, yaw) is None            # fewer than min_inliers
    f = matches(100, outlier_ratio=0.0, seed=7)[0]
    assert solve_direction_known_yaw(f, f, 0.0) is None                 # a pure rotation: no baseline
    with pytest.raises(ValueError, match="threshold_deg"):
        solve_direction_known_yaw(f, f, 0.0, threshold_deg=0.0)


def test_direction_known_yaw_without_a_fixed_point_reports_the_last_fits_inliers() -> None:
    """Matches of a synthetic test-home pair (ALIKED + LightGlue on 1024 px renders, one wrong
    hypothesis) whose inlier set still changes after the last re-fit: the inliers reported are
    those of the final direction, so their residuals and ``residual_rms`` are finite (once an
    infinite ``residual_rms`` reached ``floor_scale_candidates`` and stopped the benchmark)."""
    from pathlib import Path

    from graph_covis_pyg.geometry.upright import floor_scale_candidates

    d = np.load(Path(__file__).parent / "fixtures" / "known_yaw_no_fixed_point.npz")
    pose = solve_direction_known_yaw(d["f_i"], d["f_j"], float(d["yaw"]), threshold_deg=1.0, min_inliers=10)
    assert pose is not None and pose.num_inliers >= 10
    assert math.isfinite(pose.residual_rms) and pose.residual_rms < math.radians(1.0)
    assert math.isfinite(pose.direction_std)
    floor_scale_candidates(d["f_i"], d["f_j"], pose, 1.5, 1.5)       # raised before
