"""Manhattan yaw from line segments: synthetic renders with known yaw, a rolled real panorama,
an image with no lines, the snap of a group's yaws, and the sample tour's pairs."""
from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from graph_covis_pyg.geometry.frames import wrap_angle
from graph_covis_pyg.geometry.manhattan import (
    RENDER_PARAMS,
    ManhattanParams,
    ManhattanYaw,
    line_segments,
    manhattan_yaw,
    snap_yaws,
)
from graph_covis_pyg.testing import zind_sample_root

pytest.importorskip("cv2", reason="Manhattan yaw needs OpenCV (opencv-python)")


def _mod90_deg(a: float) -> float:
    """|a| modulo 90°, in degrees, in [0, 45]."""
    return abs(math.degrees((a + math.pi / 4) % (math.pi / 2) - math.pi / 4))


def _rendered_spaces(style: str, width: int = 1024, index: int = 0):
    from graph_covis_pyg.synthetic import render_home, synthesize_home
    from graph_covis_pyg.synthetic.writer import pano_ids

    home = synthesize_home(77, index, style)
    images = render_home(home, 77, index, width)
    ids = [space_ids for floor in pano_ids(home.layout) for space_ids in floor]
    for space, names in zip(home.layout.spaces(), ids):
        yield space, [(images[names[k]], float(space.poses[k][2])) for k in range(space.num_panos)]


@pytest.mark.parametrize("params", [ManhattanParams(), RENDER_PARAMS], ids=["photo-views", "render-views"])
@pytest.mark.parametrize("style", ["basic", "real"])
def test_synthetic_relative_yaw_within_one_degree(style: str, params: ManhattanParams) -> None:
    """Renders of one synthetic home (Manhattan and chamfered spaces): every pair of panoramas
    of a space that are both answered Manhattan has the true relative yaw modulo 90° to 1°,
    with the default 512 px views and with the renders' own pixel density."""
    errors, flagged, total, chamfered = [], 0, 0, 0
    for space, panos in _rendered_spaces(style):
        chamfered += "chamfer" in space.shape
        found = [(manhattan_yaw(img, params), yaw) for img, yaw in panos]
        for m, _ in found:
            assert 0.0 <= m.confidence <= 1.0 and 0.0 <= m.second_ratio <= 1.0
            assert -math.pi / 4 <= m.yaw < math.pi / 4
        flagged += sum(m.is_manhattan for m, _ in found)
        total += len(found)
        for (m, a), (n, b) in itertools.combinations(found, 2):
            if m.is_manhattan and n.is_manhattan:
                errors.append(_mod90_deg((a - b) - (m.yaw - n.yaw)))
    assert chamfered >= 1, "home 0 of seed 77 should hold a chamfered space"
    assert flagged >= total // 2, f"only {flagged}/{total} panoramas answered Manhattan"
    assert len(errors) >= 5 and max(errors) < 1.0, f"relative yaw errors (deg): {sorted(errors)[-5:]}"


def test_render_views_follow_the_panorama_density() -> None:
    """The renders' views are W / 4 pixels (one view pixel per panorama pixel), clipped to
    [128, 512]; the default views are 512 px whatever the width."""
    assert [RENDER_PARAMS.size_for(w) for w in (256, 1024, 2048, 4096)] == [128, 256, 512, 512]
    assert {ManhattanParams().size_for(w) for w in (256, 1024, 2048)} == {512}


def test_rolling_a_panorama_moves_its_yaw() -> None:
    """Rolling an image right by k of W columns subtracts 2 pi k / W from its yaw (frames)."""
    (space, panos), *_ = _rendered_spaces("real")
    img = panos[0][0]
    width = img.shape[1]
    base = manhattan_yaw(img)
    assert base.is_manhattan
    for k in (37, 150, width // 3):
        rolled = manhattan_yaw(np.roll(img, k, axis=1))
        expected = base.yaw - 2 * math.pi * k / width
        assert _mod90_deg(rolled.yaw - expected) < 0.5, (k, math.degrees(rolled.yaw), math.degrees(expected))


def test_no_lines_is_not_manhattan() -> None:
    """A flat image has no segments: an explicit "not Manhattan", no crash; so has noise."""
    flat = np.full((256, 512, 3), 128, np.uint8)
    assert len(line_segments(flat)) == 0
    m = manhattan_yaw(flat)
    assert not m.is_manhattan and math.isnan(m.yaw) and m.num_segments == 0
    assert m.to_dict()["yaw_mod90_deg"] is None
    noise = np.random.default_rng(0).integers(0, 256, (256, 512, 3), dtype=np.uint8)
    assert not manhattan_yaw(noise).is_manhattan


def test_bad_images_and_params_are_refused() -> None:
    with pytest.raises(ValueError, match="2:1"):
        manhattan_yaw(np.zeros((100, 100, 3), np.uint8))
    with pytest.raises(ValueError, match="window_deg"):
        ManhattanParams(window_deg=30.0)


def _m(yaw_deg: float, ok: bool = True) -> ManhattanYaw:
    return ManhattanYaw(math.radians(yaw_deg), 0.9, 0.0, math.nan, 1000.0, 100, ok)


def test_snap_recovers_exact_relative_yaws_in_any_frame() -> None:
    rng = np.random.default_rng(3)
    true = rng.uniform(-math.pi, math.pi, 5)
    walls = math.radians(17.0)                      # the walls' angle in the group's frame
    manhattan = [_m(math.degrees(((t - walls + math.pi / 4) % (math.pi / 2)) - math.pi / 4)) for t in true]
    noisy = true + np.radians(rng.uniform(-20, 20, 5))
    snapped, mask = snap_yaws(noisy, manhattan)
    assert mask.all()
    rel = wrap_angle((snapped[:, None] - snapped[None]) - (true[:, None] - true[None]))
    assert np.abs(rel).max() < 1e-9
    # A frame rotated by any angle: the same relative yaws.
    snapped2, _ = snap_yaws(noisy + 0.7, manhattan)
    assert np.allclose(wrap_angle(snapped2 - snapped), 0.7)


def test_snap_leaves_non_manhattan_panoramas() -> None:
    yaws = np.radians([10.0, 50.0, -100.0, 95.0])
    snapped, mask = snap_yaws(yaws, [_m(0.0), _m(0.0, ok=False), None, _m(0.0)])
    assert mask.tolist() == [True, False, False, True]
    assert np.array_equal(snapped[1:3], yaws[1:3])
    # Both snapped panoramas share the walls' angle (the circular mean of 10° and 95°, modulo 90°).
    assert np.allclose(np.degrees(snapped[[0, 3]]), [7.5, 97.5])
    alone, _ = snap_yaws(yaws[:1], [_m(30.0)])       # one panorama: its own frame, no change
    assert np.allclose(alone, yaws[:1])
    unchanged, none = snap_yaws(yaws, [None] * 4)
    assert not none.any() and np.array_equal(unchanged, yaws)
    with pytest.raises(ValueError, match="expected 2 yaws"):
        snap_yaws(yaws, [None, None])


def test_sample_tour_pairs_within_one_degree() -> None:
    """The real sample tour's room, full-resolution images: >= 95% of pairs within 1°."""
    root = zind_sample_root(skip=True)
    from PIL import Image

    from graph_covis_pyg.data import read_zind_tour

    tour = read_zind_tour(root / "000")
    space = max(tour.spaces, key=lambda s: len(s.panos))
    found = [(manhattan_yaw(np.asarray(Image.open(p.image_path).convert("RGB"))), p.yaw) for p in space.panos]
    errors = [_mod90_deg((a - b) - (m.yaw - n.yaw)) for (m, a), (n, b) in itertools.combinations(found, 2)]
    assert all(m.is_manhattan for m, _ in found)
    assert np.mean(np.array(errors) < 1.0) >= 0.95, sorted(errors)[-5:]
