"""Ray-cast renderer: the image agrees with the dense labels and with itself across views."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from graph_covis_pyg.geometry.frames import azimuth_to_column, elevation_to_row
from graph_covis_pyg.geometry.labels import boundary_angles, boundary_points, pair_labels
from graph_covis_pyg.synthetic.generate import synthesize_home
from graph_covis_pyg.synthetic.layouts import SpaceLayout
from graph_covis_pyg.synthetic.render import (
    CEILING,
    FLOOR,
    WALL,
    build_scene,
    render_classes,
    render_linear,
    render_panorama,
    sample_home_style,
)

WIDTH = 256


def _space_with(predicate) -> tuple[SpaceLayout, object]:
    """First space (over home indices of seed 0) that satisfies ``predicate``, with its scene."""
    for index in range(60):
        home = synthesize_home(0, index)
        for space, scene in zip(home.layout.spaces(), home.scenes):
            if predicate(space):
                return space, scene
    raise AssertionError("no such space in 60 homes")


def _pano(space: SpaceLayout, k: int) -> SimpleNamespace:
    return SimpleNamespace(
        xy=space.poses[k, :2], yaw=space.poses[k, 2], camera_height=space.camera_heights[k]
    )


def _first_row_of(classes: np.ndarray, label: int, from_top: bool) -> np.ndarray:
    """Per column, the first row (from the top or bottom) whose class is ``label``."""
    mask = classes == label
    if from_top:
        return np.argmax(mask, axis=0)
    return classes.shape[0] - 1 - np.argmax(mask[::-1], axis=0)


@pytest.mark.parametrize(
    "predicate",
    [
        lambda s: bool(s.occluders) and s.num_panos >= 3,
        lambda s: s.shape.startswith("U") and s.num_panos >= 3,
        lambda s: "+chamfer" in s.shape,
    ],
    ids=["occluder", "U-shape", "chamfer"],
)
def test_floor_wall_boundary_in_image_matches_labels(predicate):
    space, scene = _space_with(predicate)
    height = WIDTH // 2
    for k in range(min(3, space.num_panos)):
        classes = render_classes(scene, space.poses[k], space.camera_heights[k], WIDTH)
        assert classes.shape == (height, WIDTH)
        # Top to bottom every column is ceiling, then wall, then floor.
        order = np.where(classes == CEILING, 0, np.where(classes == WALL, 1, 2))
        assert np.all(np.diff(order, axis=0) >= 0)
        # The floor starts below the boundary elevation: the pixel edge between the last wall
        # row and the first floor row is where the labels put the floor-wall boundary.
        first_floor = _first_row_of(classes, FLOOR, from_top=True)
        expected = elevation_to_row(boundary_angles(space, _pano(space, k), WIDTH), height)
        assert np.all(np.abs(first_floor - expected) <= 1.0), np.abs(first_floor - expected).max()
        # And the ceiling ends at the wall-ceiling edge, from the same hit range.
        r = space.camera_heights[k] / np.tan(-boundary_angles(space, _pano(space, k), WIDTH))
        top = elevation_to_row(np.arctan2(space.ceiling_height - space.camera_heights[k], r), height)
        last_ceiling = _first_row_of(classes, CEILING, from_top=False) + 1
        assert np.all(np.abs(last_ceiling - top) <= 1.0)


def test_occluder_is_drawn_where_it_blocks_the_walls():
    space, scene = _space_with(lambda s: bool(s.occluders))
    pano = _pano(space, 0)
    no_occ = SimpleNamespace(walls=space.walls, occluders=[])
    # Columns whose boundary is nearer with the occluder than without it look at the occluder.
    nearer = boundary_angles(space, pano, WIDTH) < boundary_angles(no_occ, pano, WIDTH) - 1e-9
    assert nearer.any()
    img = render_linear(scene, space.poses[0], space.camera_heights[0], WIDTH)
    height = WIDTH // 2
    row = int(height * 0.5) - 1  # just above the horizon: always a wall or occluder pixel
    occ_colour = img[row, nearer].mean(0)
    wall_colour = img[row, ~nearer].mean(0)
    assert np.abs(occ_colour - wall_colour).sum() > 0.02


def test_same_wall_point_has_the_same_colour_in_every_view():
    """World-anchored textures: a wall point rendered from two cameras gets the same
    noise-free colour (up to nearest sampling), far more alike than unrelated points."""
    space, scene = _space_with(lambda s: not s.occluders and s.shape == "rect" and s.num_panos >= 2)
    width = 512
    height = width // 2
    imgs = [render_linear(scene, space.poses[k], space.camera_heights[k], width) for k in (0, 1)]
    # Wall points 1.0 m above the floor-wall boundary of every column of camera 0.
    labels = pair_labels(space, _pano(space, 0), _pano(space, 1), width)
    cols = np.flatnonzero(labels.covis)
    assert len(cols) > width // 2
    p, r0 = boundary_points(space, _pano(space, 0), width)
    p, r0 = p[cols], r0[cols]
    rows0 = elevation_to_row(np.arctan2(1.0 - space.camera_heights[0], r0), height).astype(int)
    r1 = np.linalg.norm(p - space.poses[1, :2], axis=1)
    cols1 = azimuth_to_column(labels.corr[cols], width).astype(int) % width
    rows1 = elevation_to_row(np.arctan2(1.0 - space.camera_heights[1], r1), height).astype(int)
    a = imgs[0][rows0, cols]
    same = np.abs(a - imgs[1][rows1, cols1]).sum(-1)
    other = np.abs(a - imgs[1][rows1, (cols1 + width // 3) % width]).sum(-1)
    assert np.median(same) < 0.05
    assert np.median(same) < 0.25 * np.median(other)


def test_textures_differ_between_walls_and_homes():
    rng = np.random.default_rng(0)
    a = synthesize_home(0, 0).scenes[0]
    b = synthesize_home(0, 1).scenes[0]
    assert len(np.unique(np.round(a.wall_base, 4), axis=0)) == len(a.wall_base)
    assert not np.allclose(a.wall_base[0], b.wall_base[0])
    # Photometric jitter: the same view differs between two panorama draws, not geometry.
    space, scene = _space_with(lambda s: s.num_panos >= 1)
    one = render_panorama(scene, space.poses[0], space.camera_heights[0], 64, np.random.default_rng(1))
    two = render_panorama(scene, space.poses[0], space.camera_heights[0], 64, np.random.default_rng(2))
    assert one.shape == (32, 64, 3) and one.dtype == np.uint8
    assert np.abs(one.astype(int) - two.astype(int)).mean() > 1.0
    style = sample_home_style(rng)
    assert 0.08 <= style.baseboard_height <= 0.12
    with pytest.raises(ValueError, match="even"):
        render_linear(build_scene(space, style, rng), space.poses[0], space.camera_heights[0], 63)


_RENDER_DIGEST = """
import hashlib, numpy as np
from graph_covis_pyg.synthetic.generate import synthesize_home
from graph_covis_pyg.synthetic.render import render_panorama
h = hashlib.sha256()
for index in range(2):
    home = synthesize_home(0, index)
    for space, scene in zip(home.layout.spaces(), home.scenes):
        for k in range(space.num_panos):
            img = render_panorama(scene, space.poses[k], space.camera_heights[k], 128, np.random.default_rng(k))
            h.update(img.tobytes())
print(h.hexdigest())
"""


def test_panoramas_are_the_same_bytes_with_numpys_simd_kernels_disabled():
    """A seed renders the same bytes on every CPU: here, with numpy's dispatched SIMD kernels
    (AVX2, AVX-512, ...) switched off against on. synthetic-zind-1's float32 ``sin`` and gamma
    failed this on AVX-512 machines (their kernels differ from the baseline in the last bit)."""
    import os
    import subprocess
    import sys

    from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__

    found = [f for f in __cpu_dispatch__ if __cpu_features__.get(f)]
    if not found:
        pytest.skip("numpy dispatches no SIMD kernels beyond its baseline on this CPU")
    run = lambda env: subprocess.run([sys.executable, "-c", _RENDER_DIGEST], env=env, check=True,  # noqa: E731
                                     capture_output=True, text=True).stdout.strip()
    base = {k: v for k, v in os.environ.items() if k != "NPY_DISABLE_CPU_FEATURES"}
    assert run(base) == run({**base, "NPY_DISABLE_CPU_FEATURES": " ".join(found)})


def test_renderer_takes_no_float32_transcendentals(monkeypatch):
    """Every ``sin`` / ``cos`` / ``tan`` / ``exp`` / ``log`` of the renderer runs in float64
    (numpy's float32 kernels differ in the last bit between CPUs, see the test above)."""
    def strict(fn):
        def wrapped(x, *args, **kwargs):
            assert np.asarray(x).dtype != np.float32, f"np.{fn.__name__} on float32"
            return fn(x, *args, **kwargs)
        return wrapped

    for name in ("sin", "cos", "tan", "exp", "log"):
        monkeypatch.setattr(np, name, strict(getattr(np, name)))
    home = synthesize_home(0, 1)
    space, scene = next(zip(home.layout.spaces(), home.scenes))
    img = render_panorama(scene, space.poses[0], space.camera_heights[0], 128, np.random.default_rng(0))
    assert img.shape == (64, 128, 3) and img.dtype == np.uint8
