"""Dense pair labels on hand-made rooms with hand-computed answers."""
from __future__ import annotations

import numpy as np
import pytest

from graph_covis_pyg.geometry import frames as F
from graph_covis_pyg.geometry.labels import (
    PanoLike,
    SpaceLike,
    boundary_angles,
    boundary_points,
    connectivity_percent,
    covis_score,
    is_fully_connected,
    pair_labels,
    pair_score_matrix,
)
from graph_covis_pyg.geometry.raycast import cast_rays, polygon_segments
from graph_covis_pyg.testing import StubPano as Cam
from graph_covis_pyg.testing import StubRoom as Room


def cam(x: float, y: float, yaw: float, h: float = 1.5) -> Cam:
    return Cam(np.array([x, y]), yaw, h)


SQUARE = Room(np.array([[-2.0, -2.0], [2.0, -2.0], [2.0, 2.0], [-2.0, 2.0]]))
L_ROOM = Room(np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 2.0], [2.0, 2.0], [2.0, 4.0], [0.0, 4.0]]))
PILLAR_ROOM = Room(
    np.array([[-3.0, -3.0], [3.0, -3.0], [3.0, 3.0], [-3.0, 3.0]]),
    [np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]])],
)


def world_angle(pano: Cam, width: int) -> np.ndarray:
    """Standard math angle (from +x, CCW) of each column's world direction, independent of
    azimuth_to_direction: heading h looks along (-sin h, cos h) = angle h + pi/2."""
    return F.wrap_angle(F.column_azimuths(width) + pano.yaw + np.pi / 2)


def check_nan_mask(lab) -> None:
    assert lab.covis.dtype == bool
    np.testing.assert_array_equal(np.isnan(lab.corr), ~lab.covis)


def test_protocols_are_satisfied_by_plain_dataclasses() -> None:
    assert isinstance(SQUARE, SpaceLike) and isinstance(cam(0, 0, 0), PanoLike)


def test_square_room_boundary_corr_and_full_covis() -> None:
    W, h = 8, 1.5
    # Column 5 of 8 has azimuth 3 pi / 8; yaw -3 pi / 8 points it along world +y, at (0, 2).
    pi_, pj = cam(0.0, 0.0, -3 * np.pi / 8, h), cam(1.0, -1.0, np.pi / 2, 1.2)
    lab = pair_labels(SQUARE, pi_, pj, W)
    assert lab.boundary[5] == pytest.approx(np.arctan2(-h, 2.0))
    # Every column: range from the centre of a 4 m square is 2 / max(|cos|, |sin|).
    phi = world_angle(pi_, W)
    r = 2.0 / np.maximum(np.abs(np.cos(phi)), np.abs(np.sin(phi)))
    np.testing.assert_allclose(lab.boundary, np.arctan2(-h, r), atol=1e-12)
    # (0, 2) seen from (1, -1): offset (-1, 3); in j's frame (yaw pi/2) that is (3, 1), whose
    # azimuth atan2(-3, 1) = -atan(3).
    assert lab.corr[5] == pytest.approx(-np.arctan(3.0))
    assert lab.covis.all()  # convex room
    check_nan_mask(lab)
    np.testing.assert_allclose(boundary_angles(SQUARE, pi_, W), lab.boundary)
    assert covis_score(SQUARE, pi_, pj, W) == 1.0


def test_l_room_hidden_fraction() -> None:
    # i in the corner square sees the whole L; j in the lower arm cannot see the top wall
    # (y = 4, x in (0, 2]) nor the inner wall (x = 2, y in (2, 4]). From i = (1, 1) those walls
    # span world directions between (1, 1) (the reflex corner) and (-1, 3) (corner (0, 4)).
    W = 360  # column centres at half degrees: none on the limits
    pi_, pj = cam(1.0, 1.0, 0.0), cam(3.0, 1.0, 0.3)
    lab_ij = pair_labels(L_ROOM, pi_, pj, W)
    phi = world_angle(pi_, W)
    hidden = (phi > np.arctan2(1, 1)) & (phi < np.arctan2(3, -1))
    np.testing.assert_array_equal(lab_ij.covis, ~hidden)
    assert lab_ij.covis.mean() == pytest.approx(1 - (np.arctan2(3, -1) - np.pi / 4) / (2 * np.pi), abs=1 / W)
    check_nan_mask(lab_ij)
    lab_ji = pair_labels(L_ROOM, pj, pi_, W)
    assert lab_ji.covis.all()  # everything j sees lies in i's view
    expected = 0.5 * (1 - hidden.mean() + 1.0)
    assert covis_score(L_ROOM, pi_, pj, W) == pytest.approx(expected)
    assert covis_score(L_ROOM, pj, pi_, W) == covis_score(L_ROOM, pi_, pj, W)


def test_pillar_occludes_known_columns() -> None:
    W, h = 256, 1.4
    pi_, pj = cam(-2.0, 0.0, 0.1, h), cam(2.0, 0.0, -2.0)
    lab = pair_labels(PILLAR_ROOM, pi_, pj, W)
    phi = world_angle(pi_, W)
    # The pillar's near face x = -0.5 spans |phi| < atan(0.5 / 1.5) from i, at range
    # 1.5 / cos(phi); j, behind the pillar, sees none of it.
    on_pillar = np.abs(phi) < np.arctan(1 / 3)
    np.testing.assert_allclose(lab.boundary[on_pillar], np.arctan2(-h, 1.5 / np.cos(phi[on_pillar])))
    # The pillar's shadow from j = (2, 0) covers the wall x = -3 for |y| < 5 * (0.5 / 1.5);
    # from i (1 m from that wall) that is |phi - pi| < atan(5 / 3).
    in_shadow = np.abs(F.wrap_angle(phi - np.pi)) < np.arctan(5 / 3)
    np.testing.assert_array_equal(lab.covis, ~(on_pillar | in_shadow))
    check_nan_mask(lab)


@pytest.mark.parametrize("room", [L_ROOM, PILLAR_ROOM], ids=["L", "pillar"])
def test_corr_reprojects_onto_the_same_point(room: Room) -> None:
    # Casting j's ray at the labelled azimuth must hit the very boundary point of i's column.
    rng = np.random.default_rng(1)
    W = 64
    seg = polygon_segments(room.walls, room.occluders)
    spots = [(1.0, 1.0), (3.0, 1.5), (1.2, 3.0), (0.5, 0.5)] if room is L_ROOM else [(-2, 1), (2, -1), (0, 2)]
    for a, b in [(0, 1), (1, 2), (2, 0)]:
        pi_ = cam(*spots[a], rng.uniform(-np.pi, np.pi))
        pj = cam(*spots[b], rng.uniform(-np.pi, np.pi))
        lab = pair_labels(room, pi_, pj, W)
        assert lab.covis.any()
        pts, _ = boundary_points(room, pi_, W)
        dirs = F.azimuth_to_direction(lab.corr[lab.covis] + pj.yaw)
        t, _ = cast_rays(np.broadcast_to(pj.xy, dirs.shape), dirs, seg)
        np.testing.assert_allclose(pj.xy + t[:, None] * dirs, pts[lab.covis], atol=1e-9)


def test_pair_score_matrix_matches_pairwise_scores() -> None:
    W = 64
    panos = [cam(1.0, 1.0, 0.2), cam(3.0, 1.0, -1.0), cam(1.0, 3.0, 2.5), cam(3.5, 1.5, 0.0)]
    s = pair_score_matrix(L_ROOM, panos, W)
    np.testing.assert_allclose(s, s.T)
    np.testing.assert_allclose(np.diag(s), 1.0)
    for i in range(4):
        for j in range(4):
            if i != j:
                assert s[i, j] == pytest.approx(covis_score(L_ROOM, panos[i], panos[j], W))
    assert np.all((s >= 0) & (s <= 1))
    # Upper arm (1, 3) and lower arm tip (3.5, 1.5) barely see each other's walls.
    assert s[2, 3] < s[0, 1]


def test_connectivity_helpers() -> None:
    s = np.array([[1.0, 0.5, 0.05], [0.5, 1.0, 0.2], [0.05, 0.2, 1.0]])
    assert not is_fully_connected(s)
    assert connectivity_percent(s) == pytest.approx(200 / 3)
    s[0, 2] = s[2, 0] = 0.1  # the threshold itself is not connected (score > 0.1)
    assert connectivity_percent(s) == pytest.approx(200 / 3)
    s[0, 2] = s[2, 0] = 0.11
    assert is_fully_connected(s) and connectivity_percent(s) == 100.0
    with pytest.raises(ValueError, match="N, N"):
        connectivity_percent(np.ones((2, 3)))


def test_camera_outside_gives_nan_boundary() -> None:
    lab = pair_labels(SQUARE, cam(5.0, 0.0, 0.0), cam(0.0, 0.0, 0.0), 16)
    escaped = np.isnan(lab.boundary)
    assert escaped.any() and not escaped.all()
    assert not lab.covis[escaped].any()
    check_nan_mask(lab)


def test_width_is_validated() -> None:
    with pytest.raises(ValueError, match="width"):
        pair_labels(SQUARE, cam(0, 0, 0), cam(1, 0, 0), 0)
