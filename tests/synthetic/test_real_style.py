"""The opt-in ``"real"`` render style: determinism, the frozen default, labels, value ranges."""
from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from graph_covis_pyg.data.zind import read_zind_tour
from graph_covis_pyg.geometry.frames import elevation_to_row
from graph_covis_pyg.geometry.labels import boundary_angles
from graph_covis_pyg.synthetic import generate_dataset, same_homes
from graph_covis_pyg.synthetic import shading
from graph_covis_pyg.synthetic.generate import (
    GENERATOR_VERSION,
    GENERATOR_VERSION_REAL,
    MANIFEST_FILE,
    render_home,
    synthesize_home,
)
from graph_covis_pyg.synthetic.materials import RealScene
from graph_covis_pyg.synthetic.photo import develop
from graph_covis_pyg.synthetic.columns import cast_columns, column_openings
from graph_covis_pyg.synthetic.shading import render_real_panorama

REPO = Path(__file__).resolve().parents[2]

#: sha256 over (pano id, pixels) of home 3 of seed 7 in the default style, recorded before the
#: "real" style was added: the default output must never change (benchmark, shipped weights).
_DEFAULT_DIGESTS = {
    64: "4e4062c57e71309f601c2641bc37eef35d15063e5beac6e6f50e2fa62124d8ed",
    256: "74e42e7237043b49ffdc02d9ae6458425e7ca47303dc901fd625cada4e5eaf91",
}


def _digest(images: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    for k in sorted(images):
        h.update(k.encode())
        h.update(images[k].tobytes())
    return h.hexdigest()


@pytest.mark.parametrize("width", [64, 256])
def test_default_style_renders_the_bytes_it_rendered_before(width):
    home = synthesize_home(7, 3)
    assert _digest(render_home(home, 7, 3, width)) == _DEFAULT_DIGESTS[width]
    assert _digest(render_home(synthesize_home(7, 3, "basic"), 7, 3, width)) == _DEFAULT_DIGESTS[width]


def test_real_style_is_deterministic_by_seed_and_differs_from_basic():
    a = render_home(synthesize_home(5, 2, "real"), 5, 2, 64)
    b = render_home(synthesize_home(5, 2, "real"), 5, 2, 64)
    assert _digest(a) == _digest(b)
    assert all(isinstance(s, RealScene) for s in synthesize_home(5, 2, "real").scenes)
    basic = render_home(synthesize_home(5, 2), 5, 2, 64)
    assert a.keys() == basic.keys()
    assert all(np.abs(a[k].astype(int) - basic[k].astype(int)).mean() > 5 for k in a)
    other = render_home(synthesize_home(6, 2, "real"), 6, 2, 64)
    assert _digest(other) != _digest(a)
    with pytest.raises(ValueError, match="style"):
        synthesize_home(5, 2, "photoreal")


def test_style_changes_neither_layout_nor_ray_geometry():
    basic, real = synthesize_home(0, 4), synthesize_home(0, 4, "real")
    for sb, sr, cb, cr in zip(basic.layout.spaces(), real.layout.spaces(), basic.scenes, real.scenes):
        np.testing.assert_array_equal(sb.walls, sr.walls)
        np.testing.assert_array_equal(sb.poses, sr.poses)
        np.testing.assert_array_equal(sb.camera_heights, sr.camera_heights)
        for k in range(sb.num_panos):
            rb = cast_columns(cb, sb.poses[k], 128)
            rr = cast_columns(cr, sr.poses[k], 128)
            for x, y in zip(rb, rr):
                np.testing.assert_array_equal(x, y)


def test_written_labels_and_manifest(tmp_path):
    a = generate_dataset(tmp_path / "a", homes=2, seed=3, width=32, progress=False)
    b = generate_dataset(tmp_path / "b", homes=2, seed=3, width=32, progress=False, style="real")
    ma, mb = (json.loads((d / MANIFEST_FILE).read_text()) for d in (a, b))
    assert ma["generator_version"] == GENERATOR_VERSION and "style" not in ma
    assert mb["generator_version"] == GENERATOR_VERSION_REAL and mb["style"] == "real"
    assert same_homes(GENERATOR_VERSION, GENERATOR_VERSION_REAL)
    for tour in ("0000", "0001"):
        ta, tb = read_zind_tour(a / tour), read_zind_tour(b / tour)
        assert len(ta.spaces) == len(tb.spaces)
        for sa, sb in zip(ta.spaces, tb.spaces):
            for pa, pb in zip(sa.panos, sb.panos):
                np.testing.assert_array_equal(boundary_angles(sa, pa, 64), boundary_angles(sb, pb, 64))
    assert (a / "0000" / "panos").is_dir() and (b / "0000" / "panos").is_dir()
    with pytest.raises(ValueError, match="style"):
        generate_dataset(tmp_path / "c", homes=1, seed=3, width=32, progress=False, style="fancy")


def test_floor_in_the_image_ends_at_the_labelled_boundary(monkeypatch):
    """Paint every floor pure red: in each column the red run that starts at the nadir ends at
    the labelled floor-wall boundary (open doorways, counters and cabinets lie above it)."""
    red = lambda scene, x, y: np.tile(np.float32([1, 0, 0]), (len(x), 1))  # noqa: E731
    monkeypatch.setattr(shading, "floor_albedo", red)
    checked = 0
    for index in range(6):
        home = synthesize_home(0, index, "real")
        for space, scene in zip(home.layout.spaces(), home.scenes):
            if space.num_panos == 0:
                continue
            pano = SimpleNamespace(xy=space.poses[0, :2], yaw=space.poses[0, 2],
                                   camera_height=space.camera_heights[0])
            width = 256
            img = shading.render_real_linear(scene, space.poses[0], space.camera_heights[0], width)
            floor = (img[..., 0] > 0) & (img[..., 1] == 0) & (img[..., 2] == 0)
            height = width // 2
            # Rows from the bottom that are all floor, per column.
            run = np.argmin(floor[::-1], axis=0)
            top_row = height - run  # first floor row of the run
            label = boundary_angles(space, pano, width)
            # Through an open doorway the floor continues past the door line, as in real tours.
            _, seg, arc, _ = cast_columns(scene, space.poses[0], width)
            op = column_openings(scene, seg, arc)
            doorway = (op >= 0) & scene.op_open[np.maximum(op, 0)]
            ok = np.isfinite(label) & ~doorway
            assert ok.sum() > width // 2
            want = elevation_to_row(label[ok], height)
            assert np.abs(top_row[ok] - want).max() <= 1.0
            checked += 1
    assert checked >= 6


def test_value_ranges_tripod_and_overexposed_windows():
    home = synthesize_home(0, 1, "real")
    space, scene = home.layout.spaces()[0], home.scenes[0]
    lin = shading.render_real_linear(scene, space.poses[0], space.camera_heights[0], 128)
    assert lin.shape == (64, 128, 3) and lin.dtype == np.float32
    assert np.isfinite(lin).all() and lin.min() >= 0
    assert len(scene.win_centre) and lin.max() > 1.5  # windows are brighter than white walls
    img = develop(lin, space.camera_heights[0], np.random.default_rng(0))
    assert img.shape == (64, 128, 3) and img.dtype == np.uint8
    assert img.max() == 255  # saturated windows
    assert img[-1].mean() < 40  # the tripod hides the nadir
    plain = develop(lin, space.camera_heights[0], None)
    assert plain[-1].mean() > 40  # no tripod without a camera draw: floor
    with pytest.raises(ValueError, match="even"):
        render_real_panorama(scene, space.poses[0], space.camera_heights[0], 63)


def test_real_style_takes_no_float32_transcendentals(monkeypatch):
    """As the default style: numpy's float32 ``sin`` / ``exp`` / ... differ between CPUs."""
    def strict(fn):
        def wrapped(x, *args, **kwargs):
            assert np.asarray(x).dtype != np.float32, f"np.{fn.__name__} on float32"
            return fn(x, *args, **kwargs)
        return wrapped

    for name in ("sin", "cos", "tan", "exp", "log", "power"):
        monkeypatch.setattr(np, name, strict(getattr(np, name)))
    for index in range(3):  # a few spaces: sun, cabinets and doorways occur
        home = synthesize_home(0, index, "real")
        for space, scene in zip(home.layout.spaces(), home.scenes):
            render_real_panorama(scene, space.poses[0], space.camera_heights[0], 64,
                                 np.random.default_rng(0))


_REAL_DIGEST = """
import hashlib
from graph_covis_pyg.synthetic.generate import render_home, synthesize_home
h = hashlib.sha256()
for index in range(2):
    for k, img in sorted(render_home(synthesize_home(0, index, "real"), 0, index, 128).items()):
        h.update(img.tobytes())
print(h.hexdigest())
"""


def test_real_style_is_the_same_bytes_with_numpys_simd_kernels_disabled():
    from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__

    found = [f for f in __cpu_dispatch__ if __cpu_features__.get(f)]
    if not found:
        pytest.skip("numpy dispatches no SIMD kernels beyond its baseline on this CPU")
    run = lambda env: subprocess.run([sys.executable, "-c", _REAL_DIGEST], env=env, check=True,  # noqa: E731
                                     capture_output=True, text=True).stdout.strip()
    base = {k: v for k, v in os.environ.items() if k != "NPY_DISABLE_CPU_FEATURES"}
    assert run(base) == run({**base, "NPY_DISABLE_CPU_FEATURES": " ".join(found)})


def test_cli_style_flag(tmp_path):
    run = lambda *a: subprocess.run([sys.executable, "-m", "datasets.synthetic", *a], cwd=REPO,  # noqa: E731
                                    capture_output=True, text=True)
    res = run("--out", str(tmp_path / "r"), "--homes", "1", "--seed", "0", "--width", "32",
              "--style", "real")
    assert res.returncode == 0, res.stderr
    manifest = json.loads((tmp_path / "r" / MANIFEST_FILE).read_text())
    assert manifest["style"] == "real" and manifest["generator_version"] == GENERATOR_VERSION_REAL
    bad = run("--out", str(tmp_path / "x"), "--homes", "1", "--seed", "0", "--style", "fancy")
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1


def test_shading_params_default_to_the_published_look_and_take_effect():
    import dataclasses

    home = synthesize_home(0, 1, "real")
    space, scene = home.layout.spaces()[0], home.scenes[0]
    args = (scene, space.poses[0], space.camera_heights[0], 128)
    base = shading.render_real_linear(*args)
    same = shading.render_real_linear(*args, shading.ShadingParams())
    assert base.tobytes() == same.tobytes()
    with pytest.raises(dataclasses.FrozenInstanceError):
        shading.DEFAULT_SHADING.floor_ao_strength = 0.0  # type: ignore[misc]
    # No floor occlusion brightens the floor near the walls and nothing above the floor-wall edge.
    flat = shading.render_real_linear(*args, shading.ShadingParams(floor_ao_strength=0.0))
    assert (flat >= base).all() and (flat > base).any()
    assert np.array_equal(flat[:32], base[:32])  # the upper half holds no floor
