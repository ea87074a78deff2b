"""Ray casting and line-of-sight tests with hand-computed answers."""
from __future__ import annotations

import numpy as np
import pytest

from graph_covis_pyg.geometry.raycast import cast_rays, polygon_segments, segment_visible

SQUARE = np.array([[-2.0, -2.0], [2.0, -2.0], [2.0, 2.0], [-2.0, 2.0]])
PILLAR = np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]])


def test_polygon_segments_closes_polygons_and_drops_repeated_vertex() -> None:
    seg = polygon_segments(SQUARE, [PILLAR])
    assert seg.shape == (8, 2, 2)
    np.testing.assert_array_equal(seg[3], [SQUARE[3], SQUARE[0]])  # closing edge
    np.testing.assert_array_equal(seg[7], [PILLAR[3], PILLAR[0]])
    closed = np.concatenate([SQUARE, SQUARE[:1]])
    np.testing.assert_array_equal(polygon_segments(closed), polygon_segments(SQUARE))
    with pytest.raises(ValueError, match="walls"):
        polygon_segments(np.zeros((4, 3)))


def test_cast_rays_square_and_pillar() -> None:
    seg = polygon_segments(SQUARE, [PILLAR])
    origins = np.array([[-1.0, 0.0], [-1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, 0.0]])
    dirs = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [1.0, 1.0] / np.sqrt(2), [0.0, 1.0]])
    t, sid = cast_rays(origins, dirs, seg)
    # Pillar face x = -0.5, left wall x = -2, top wall y = 2; from (0, 1) at 45 degrees the top
    # wall at (1, 2), distance sqrt(2); from inside the pillar (0, 0) upward its face y = 0.5.
    np.testing.assert_allclose(t, [0.5, 1.0, 2.0, np.sqrt(2), 0.5])
    np.testing.assert_array_equal(sid, [7, 3, 2, 2, 6])


def test_cast_rays_through_vertex_and_misses() -> None:
    seg = polygon_segments(SQUARE)
    # Exactly through corners (2, 2) and (-2, -2): shared vertex must not let the ray escape.
    d = np.array([[1.0, 1.0], [-1.0, -1.0]]) / np.sqrt(2)
    t, sid = cast_rays(np.zeros((2, 2)), d, seg)
    np.testing.assert_allclose(t, 2 * np.sqrt(2))
    assert np.all(sid >= 0)
    # From outside pointing away: no hit.
    t, sid = cast_rays(np.array([[5.0, 0.0]]), np.array([[1.0, 0.0]]), seg)
    assert np.isinf(t[0]) and sid[0] == -1
    # Vectorised over many rays: every ray from the centre hits the square at
    # 2 / max(|cos|, |sin|) of its angle.
    phi = np.linspace(-np.pi, np.pi, 1001)
    dirs = np.stack([np.cos(phi), np.sin(phi)], -1)
    t, _ = cast_rays(np.zeros_like(dirs), dirs, seg)
    np.testing.assert_allclose(t, 2 / np.maximum(np.abs(np.cos(phi)), np.abs(np.sin(phi))), rtol=1e-12)


def test_segment_visible() -> None:
    seg = polygon_segments(SQUARE, [PILLAR])
    p_from = np.array([[-1.5, 0.0]] * 5)
    p_to = np.array(
        [
            [2.0, 0.0],  # behind the pillar, on the right wall: hidden
            [2.0, 1.5],  # grazes into the pillar's top: hidden (see below)
            [-2.0, 1.0],  # on the left wall, clear
            [-0.5, 0.0],  # on the pillar's near face: visible (own segment not an occluder)
            [0.5, 0.0],  # pillar's far face: hidden by the near face
        ]
    )
    vis = segment_visible(p_from, p_to, seg)
    # The line from (-1.5, 0) to (2, 1.5) reaches y = 0.5 at x = -1/3, inside the pillar's
    # top edge x in [-0.5, 0.5]: hidden.
    np.testing.assert_array_equal(vis, [False, False, True, True, False])
    # Line to (2, 2): y(x) = (x + 1.5) * 2 / 3.5 reaches 0.5 at x = -0.625 < -0.5: passes above.
    assert segment_visible(p_from[:1], np.array([[2.0, 2.0]]), seg)[0]


def test_segment_visible_corner_targets_and_grazing() -> None:
    seg = polygon_segments(SQUARE, [PILLAR])
    # A target exactly at a room corner is not hidden by the two walls that meet there.
    assert segment_visible(np.array([[1.0, -1.0]]), np.array([[2.0, 2.0]]), seg)[0]
    # A sight line through a pillar corner (-0.5, 0.5) counts as blocked (documented choice),
    # also when rounding puts it a hair off the vertex.
    p_from = np.array([[-1.5, -0.5], [-1.5, -0.5 + 1e-12]])
    p_to = np.array([[0.5, 1.5], [0.5, 1.5]])
    np.testing.assert_array_equal(segment_visible(p_from, p_to, seg), [False, False])
    # Clearly off the vertex (1 mm): visible.
    assert segment_visible(np.array([[-1.5, -0.499]]), np.array([[0.499, 1.5]]), seg)[0]


def test_first_hits_report_where_on_the_segment() -> None:
    from graph_covis_pyg.geometry.raycast import first_hits

    square = polygon_segments(np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0]]))
    origins = np.array([[2.0, 2.0], [1.0, 2.0], [2.0, 2.0], [9.0, 9.0]])
    dirs = np.array([[0.0, -1.0], [1.0, 0.0], [-1.0, 0.0], [1.0, 0.0]])
    t, seg, along = first_hits(origins, dirs, square)
    np.testing.assert_allclose(t[:3], [2.0, 3.0, 2.0])
    np.testing.assert_array_equal(seg, [0, 1, 3, -1])  # bottom, right, left; the last one escapes
    # Bottom edge (0,0)->(4,0) hit at x=2; right edge (4,0)->(4,4) at y=2; left edge (0,4)->(0,0) at y=2.
    np.testing.assert_allclose(along[:3], [0.5, 0.5, 0.5])
    assert np.isinf(t[3]) and np.isnan(along[3])
    t2, seg2 = cast_rays(origins, dirs, square)
    np.testing.assert_array_equal(t2, t)
    np.testing.assert_array_equal(seg2, seg)
    hit = origins[:3] + t[:3, None] * dirs[:3]
    np.testing.assert_allclose(hit, square[seg[:3], 0] + along[:3, None] * (square[seg[:3], 1] - square[seg[:3], 0]))
