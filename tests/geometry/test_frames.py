"""Conventions of graph_covis_pyg.geometry.frames."""
from __future__ import annotations

import numpy as np
import pytest

from graph_covis_pyg.geometry import frames as F

RNG = np.random.default_rng(0)


def random_poses(n: int) -> np.ndarray:
    return np.concatenate([RNG.uniform(-5, 5, (n, 2)), RNG.uniform(-np.pi, np.pi, (n, 1))], -1)


def test_wrap_angle_edges() -> None:
    x = np.array([np.pi, -np.pi, 3 * np.pi, -3 * np.pi, 0.0, 2 * np.pi, np.pi / 2 + 4 * np.pi])
    out = F.wrap_angle(x)
    np.testing.assert_allclose(out, [np.pi, np.pi, np.pi, np.pi, 0.0, 0.0, np.pi / 2], atol=1e-12)
    assert np.all(out > -np.pi) and np.all(out <= np.pi)
    y = RNG.uniform(-20, 20, 1000)
    w = F.wrap_angle(y)
    assert np.all(w > -np.pi) and np.all(w <= np.pi)
    np.testing.assert_allclose(np.cos(w), np.cos(y), atol=1e-12)
    np.testing.assert_allclose(np.sin(w), np.sin(y), atol=1e-12)


def test_azimuth_direction_conventions() -> None:
    # Centre column along local +y, azimuth +pi/2 along -x (az = atan2(-x, y)).
    np.testing.assert_allclose(F.azimuth_to_direction(0.0), [0.0, 1.0], atol=1e-15)
    np.testing.assert_allclose(F.azimuth_to_direction(np.pi / 2), [-1.0, 0.0], atol=1e-15)
    assert F.direction_to_azimuth(np.array([1.0, 0.0])) == pytest.approx(-np.pi / 2)
    W = 64
    np.testing.assert_allclose(F.azimuth_to_column(0.0, W), W / 2)
    # u = W/4 looks along +x.
    np.testing.assert_allclose(F.azimuth_to_direction(F.column_to_azimuth(W / 4, W)), [1, 0], atol=1e-15)
    az = RNG.uniform(-np.pi, np.pi, 200)
    np.testing.assert_allclose(F.direction_to_azimuth(F.azimuth_to_direction(az)), az, atol=1e-12)
    np.testing.assert_allclose(F.column_to_azimuth(F.azimuth_to_column(az, W), W), az, atol=1e-12)
    u = RNG.uniform(0, W, 200)
    np.testing.assert_allclose(F.azimuth_to_column(F.column_to_azimuth(u, W), W), u, atol=1e-9)


def test_column_centre_azimuths() -> None:
    W = 8
    az = F.column_azimuths(W)
    np.testing.assert_allclose(az, -np.pi + (np.arange(W) + 0.5) * np.pi / 4)
    np.testing.assert_allclose(F.azimuth_to_column(az, W), np.arange(W) + 0.5)


def test_rows_and_elevation() -> None:
    H = 256
    assert F.row_to_elevation(H / 2, H) == pytest.approx(0.0)
    assert F.row_to_elevation(0, H) == pytest.approx(np.pi / 2)
    v = RNG.uniform(0, H, 50)
    np.testing.assert_allclose(F.elevation_to_row(F.row_to_elevation(v, H), H), v)


def test_se2_identities() -> None:
    a, b, c = random_poses(50), random_poses(50), random_poses(50)
    p = RNG.uniform(-3, 3, (50, 2))
    ident = np.zeros(3)

    def same_pose(x: np.ndarray, y: np.ndarray) -> None:
        np.testing.assert_allclose(x[..., :2], y[..., :2], atol=1e-12)
        np.testing.assert_allclose(F.wrap_angle(x[..., 2] - y[..., 2]), 0.0, atol=1e-12)

    same_pose(F.se2_compose(a, F.se2_inverse(a)), np.broadcast_to(ident, a.shape))
    same_pose(F.se2_compose(F.se2_compose(a, b), c), F.se2_compose(a, F.se2_compose(b, c)))
    same_pose(F.se2_compose(a, F.se2_relative(a, b)), b)
    same_pose(F.se2_inverse(F.se2_relative(a, b)), F.se2_relative(b, a))
    for k in range(5):
        # Composition acts on points as successive application.
        np.testing.assert_allclose(
            F.se2_apply(F.se2_compose(a[k], b[k]), p), F.se2_apply(a[k], F.se2_apply(b[k], p)), atol=1e-12
        )
        np.testing.assert_allclose(F.se2_apply(F.se2_inverse(a[k]), F.se2_apply(a[k], p)), p, atol=1e-12)
    same_pose(F.vec4_to_pose(F.pose_to_vec4(a)), a)


def test_roll_yaw_keeps_world_headings() -> None:
    W, yaw, shift = 64, 0.7, 5
    # Synthetic image whose column content is the world heading it looks along.
    content = F.wrap_angle(F.column_azimuths(W) + yaw)[None, :].repeat(3, 0)  # [H, W]
    rolled = np.roll(content, shift, axis=-1)
    new_yaw = F.roll_yaw(yaw, shift, W)
    np.testing.assert_allclose(F.wrap_angle(rolled[0] - (F.column_azimuths(W) + new_yaw)), 0.0, atol=1e-12)
    # And the content at azimuth a moved to a + 2 pi k / W.
    a = F.column_azimuths(W)[10]
    k_new = int(F.azimuth_to_column(a + 2 * np.pi * shift / W, W))
    assert rolled[0, k_new] == pytest.approx(content[0, 10])
    # A wrong sign would fail the heading check above.
    wrong = F.wrap_angle(yaw + 2 * np.pi * shift / W)
    assert not np.allclose(F.wrap_angle(rolled[0] - (F.column_azimuths(W) + wrong)), 0.0, atol=1e-6)


def test_zind_local_to_global_is_scaled_ccw_rotation() -> None:
    local = RNG.uniform(-3, 3, (20, 2))
    t, rot_deg, scale = np.array([1.5, -2.0]), 517.0, 0.8  # rotation outside (-180, 180]
    out = F.zind_local_to_global(local, t, rot_deg, scale)
    expected = scale * local @ F.rot2(np.radians(rot_deg)).T + t
    np.testing.assert_allclose(out, expected, atol=1e-12)
    # Same as the metric pose map with yaw = radians(rotation).
    pose = np.array([t[0], t[1], F.wrap_angle(np.radians(rot_deg))])
    np.testing.assert_allclose(out, F.se2_apply(pose, scale * local), atol=1e-12)


def test_bearings_follow_the_column_and_row_conventions() -> None:
    w, h = 400, 200
    uv = np.array([[w / 2, h / 2], [w / 4, h / 2], [0.0, h / 2], [w / 2, 0.0], [w / 2, h]])
    b = F.bearings_from_pixels(uv, w, h)
    np.testing.assert_allclose(b, [[0, 1, 0], [1, 0, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], atol=1e-12)
    rng = np.random.default_rng(0)
    uv = np.column_stack([rng.uniform(0, w, 50), rng.uniform(1, h - 1, 50)])
    b = F.bearings_from_pixels(uv, w, h)
    np.testing.assert_allclose(np.linalg.norm(b, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(F.pixels_from_bearings(b, w, h), uv, atol=1e-9)
    np.testing.assert_allclose(F.pixels_from_bearings(3.0 * b, w, h), uv, atol=1e-9)  # any norm
    az, el = F.bearing_angles(b)
    np.testing.assert_allclose(az, F.column_to_azimuth(uv[:, 0], w), atol=1e-12)
    np.testing.assert_allclose(el, F.row_to_elevation(uv[:, 1], h), atol=1e-12)
    # The horizontal part of a bearing is the 2-D direction of its azimuth.
    horiz = b[:, :2] / np.linalg.norm(b[:, :2], axis=1, keepdims=True)
    np.testing.assert_allclose(horiz, F.azimuth_to_direction(az), atol=1e-12)
    # Detector keypoints with integer pixel centres are half a pixel off.
    np.testing.assert_allclose(F.bearings_from_pixels(uv - 0.5, w, h, pixel_center=0.0), b, atol=1e-12)
    with pytest.raises(ValueError, match=r"uv \[M, 2\]"):
        F.bearings_from_pixels(np.zeros(4), w, h)


def test_boundary_and_floor_range_are_inverse() -> None:
    h = 1.6
    r = np.array([0.5, 1.6, 4.0, 30.0, np.nan])
    b = F.boundary_from_floor_range(r, h)
    np.testing.assert_allclose(b[:4], -np.arctan(h / r[:4]), atol=1e-15)
    assert b[1] == pytest.approx(-np.pi / 4) and np.isnan(b[4])
    np.testing.assert_allclose(F.floor_range_from_boundary(b, h)[:4], r[:4], rtol=1e-12)
    # Beyond max_range, at or above the horizon, at the nadir or NaN: no floor point.
    np.testing.assert_allclose(F.floor_range_from_boundary(b, h, max_range=10.0)[:3], r[:3], rtol=1e-12)
    assert np.isnan(F.floor_range_from_boundary(b, h, max_range=10.0)[3])
    assert np.isnan(F.floor_range_from_boundary(np.array([0.0, 0.1, -np.pi / 2, np.nan]), h)).all()


def test_angle_error_wraps_and_matches_its_torch_twin() -> None:
    torch = pytest.importorskip("torch")
    a = np.radians([179.0, -179.0, 10.0, 180.0, -90.0])
    b = np.radians([-179.0, 179.0, -350.0, -180.0, 90.0])
    np.testing.assert_allclose(np.degrees(F.angle_error(a, b)), [2.0, 2.0, 0.0, 0.0, 180.0], atol=1e-9)
    twin = F.angle_error_torch(torch.tensor(a), torch.tensor(b)).numpy()
    np.testing.assert_allclose(twin, F.angle_error(a, b), atol=1e-12)
    # The column that holds an azimuth, on tensors, agrees with azimuth_to_column.
    az = np.random.default_rng(1).uniform(-np.pi, np.pi, 200)
    idx = F.azimuth_to_column_index_torch(torch.tensor(az), 64).numpy()
    np.testing.assert_array_equal(idx, np.floor(F.azimuth_to_column(az, 64)).astype(np.int64))
    edge = F.azimuth_to_column_index_torch(torch.tensor([-np.pi, np.pi, np.pi - 1e-9], dtype=torch.float64), 64).numpy()
    np.testing.assert_array_equal(edge, [0, 0, 63])
