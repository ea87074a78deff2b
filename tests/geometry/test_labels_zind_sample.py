"""Labels on the real ZInD sample tour: validity on every pair, and a photometric check that
corresponding boundary points look alike in both images."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from graph_covis_pyg.geometry import frames as F
from graph_covis_pyg.geometry.labels import (
    PanoLike,
    SpaceLike,
    boundary_points,
    pair_labels,
    pair_score_matrix,
)
from graph_covis_pyg.geometry.raycast import cast_rays, polygon_segments
from graph_covis_pyg.testing import zind_sample_missing, zind_sample_root

SAMPLE = zind_sample_root() / "000"
SPACE_ID = "floor_01/complete_room_06"

pytestmark = pytest.mark.skipif(
    bool(zind_sample_missing()), reason=zind_sample_missing() or "-"
)


@pytest.fixture(scope="module")
def space():
    from graph_covis_pyg.data import read_zind_tour

    tour = read_zind_tour(SAMPLE)
    (room,) = [s for s in tour.spaces if s.space_id.endswith(SPACE_ID)]
    return room


def test_labels_for_every_ordered_pair(space) -> None:
    W = 64
    panos = space.panos
    assert len(panos) == 12  # is_inside filter drops one of the room's 13 panos
    assert isinstance(space, SpaceLike) and all(isinstance(p, PanoLike) for p in panos)
    seg = polygon_segments(space.walls, space.occluders)
    for i, pi in enumerate(panos):
        points, _ = boundary_points(space, pi, W)
        for j, pj in enumerate(panos):
            if i == j:
                continue
            lab = pair_labels(space, pi, pj, W)
            assert lab.boundary.shape == lab.covis.shape == lab.corr.shape == (W,)
            assert np.all((lab.boundary > -np.pi / 2) & (lab.boundary < 0))
            np.testing.assert_array_equal(np.isnan(lab.corr), ~lab.covis)
            c = lab.corr[lab.covis]
            assert np.all((c > -np.pi) & (c <= np.pi))
            # j's ray at the labelled azimuth hits the same boundary point.
            dirs = F.azimuth_to_direction(c + pj.yaw)
            t, _ = cast_rays(np.broadcast_to(pj.xy, dirs.shape), dirs, seg)
            np.testing.assert_allclose(pj.xy + t[:, None] * dirs, points[lab.covis], atol=1e-6)
    scores = pair_score_matrix(space, panos, W)
    assert np.all((scores >= 0) & (scores <= 1))
    np.testing.assert_allclose(scores, scores.T)
    # One open space: most pairs see a good part of each other's walls.
    assert np.median(scores[~np.eye(len(panos), dtype=bool)]) > 0.3


def _load(path: Path, height: int) -> np.ndarray:
    from PIL import Image

    with Image.open(path) as im:
        im.draft("RGB", (2 * height, height))  # JPEG decodes at reduced size directly
        return np.asarray(im.convert("RGB").resize((2 * height, height), Image.BILINEAR), dtype=np.float64)


def _photometric_error(space, images: list[np.ndarray], width: int, shift: float = 0.0) -> float:
    """Mean |RGB difference| between image i at column u and image j at ``corr + shift``, both
    at the wall point ``z`` metres above the column's floor-wall boundary point."""
    height, img_w = images[0].shape[:2]
    heights_above_floor = np.array([0.05, 0.1, 0.15, 0.2])

    def sample(img: np.ndarray, az: np.ndarray, elev: np.ndarray) -> np.ndarray:
        u = np.floor(F.azimuth_to_column(az, img_w)).astype(int) % img_w
        v = np.clip(np.floor(F.elevation_to_row(elev, height)).astype(int), 0, height - 1)
        return img[v, u]

    diffs = []
    for i, pi in enumerate(space.panos):
        points, r_i = boundary_points(space, pi, width)
        for j, pj in enumerate(space.panos):
            lab = pair_labels(space, pi, pj, width) if i != j else None
            if lab is None or lab.covis.sum() < width // 8:
                continue
            m = lab.covis
            r_j = np.linalg.norm(points[m] - pj.xy, axis=-1)
            for z in heights_above_floor:
                az_i = F.column_azimuths(width)[m]
                c_i = sample(images[i], az_i, np.arctan2(z - pi.camera_height, r_i[m]))
                c_j = sample(images[j], lab.corr[m] + shift, np.arctan2(z - pj.camera_height, r_j))
                diffs.append(np.abs(c_i - c_j).mean(-1))
    return float(np.concatenate(diffs).mean())


def test_corresponding_boundary_points_look_alike(space) -> None:
    images = [_load(p.image_path, 256) for p in space.panos]
    W = 128
    true = _photometric_error(space, images, W)
    shifted = _photometric_error(space, images, W, shift=2 * np.pi / 3)
    # The mirrored column convention az = atan2(x, y) is the same as flipping every image.
    mirrored = _photometric_error(space, [im[:, ::-1] for im in images], W)
    print(f"photometric error (0-255): true {true:.1f}, shifted by W/3 {shifted:.1f}, mirrored {mirrored:.1f}")
    assert true < 0.8 * shifted
    assert true < 0.8 * mirrored
