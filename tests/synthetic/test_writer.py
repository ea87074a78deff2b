"""ZInD JSON written by the generator: hand-checked fields, reader round trip, atomic writes."""
from __future__ import annotations

import hashlib
import json
import warnings
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from graph_covis_pyg.data.zind import read_zind_split, read_zind_tour
from graph_covis_pyg.synthetic import writer
from graph_covis_pyg.synthetic.generate import generate_dataset, synthesize_home
from graph_covis_pyg.synthetic.layouts import FloorLayout, HomeLayout, SpaceLayout, WallOpening
from graph_covis_pyg.synthetic.writer import pano_ids, tour_json, write_tour


def _tiny_home() -> HomeLayout:
    """A 4 m x 3 m room, one camera at (1, 1) m looking along world -x (yaw 90 deg), 1.5 m
    high, a door on the bottom wall, 2 m per floor-plan unit."""
    space = SpaceLayout(
        walls=np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 3.0], [0.0, 3.0]]),
        occluders=[np.array([[2.0, 1.0], [2.5, 1.0], [2.5, 1.5], [2.0, 1.5]])],
        openings=[
            WallOpening("door", 0, 1.0, 2.0, 0.0, 2.1),
            WallOpening("window", 2, 0.5, 1.5, 0.9, 2.1),
        ],
        ceiling_height=2.7,
        poses=np.array([[1.0, 1.0, np.pi / 2]]),
        camera_heights=np.array([1.5]),
        partial_rooms=[[0]],
        label="kitchen",
        shape="rect",
    )
    return HomeLayout([FloorLayout([space], 2.0)])


def test_tour_json_fields_by_hand():
    home = _tiny_home()
    (pano_id,) = pano_ids(home)[0][0]
    assert pano_id == "floor_01_partial_room_01_pano_1"
    data = tour_json(home, {pano_id: "abc"})
    assert data["scale_meters_per_coordinate"] == {"floor_01": 2.0}
    rec = data["merger"]["floor_01"]["complete_room_01"]["partial_room_01"]["pano_1"]
    assert rec["image_path"] == f"panos/{pano_id}.jpg" and rec["checksum"] == "abc"
    assert rec["camera_height"] == 1.0 and rec["is_primary"] and rec["is_inside"]
    assert rec["ceiling_height"] == pytest.approx(2.7 / 1.5)
    fpt = rec["floor_plan_transformation"]
    assert fpt["translation"] == pytest.approx([0.5, 0.5])  # metres / 2
    assert fpt["scale"] == pytest.approx(0.75)  # camera height 1.5 m / 2
    assert fpt["rotation"] % 360.0 == pytest.approx(90.0)
    # Local = R(yaw)^T (p - c) / h; with yaw = 90 deg, (dx, dy) -> (dy, -dx).
    # World corner (0, 0): d = (-1, -1) -> (-1, 1) / 1.5. layout_raw is CCW, complete CW.
    raw = np.array(rec["layout_raw"]["vertices"])
    np.testing.assert_allclose(raw[0], [-1 / 1.5, 1 / 1.5], atol=1e-12)
    np.testing.assert_allclose(raw[1], [-1 / 1.5, -3 / 1.5], atol=1e-12)  # (4, 0): d = (3, -1)
    np.testing.assert_allclose(np.array(rec["layout_complete"]["vertices"]), raw[::-1], atol=1e-12)
    # Door from (1, 0) to (2, 0), floor to 2.1 m: z relative to the camera in camera heights.
    door = np.array(rec["layout_complete"]["doors"])
    np.testing.assert_allclose(door, [[-1 / 1.5, 0.0], [-1 / 1.5, -1 / 1.5], [-1.0, 0.6 / 1.5]], atol=1e-12)
    window = np.array(rec["layout_complete"]["windows"])
    assert window.shape == (3, 2)
    np.testing.assert_allclose(window[2], [-0.6 / 1.5, 0.6 / 1.5])
    (internal,) = rec["layout_complete"]["internal"]
    np.testing.assert_allclose(internal[0], [0.0, -1 / 1.5], atol=1e-12)  # (2, 1): d = (1, 0)
    assert "internal" not in rec["layout_visible"]
    # ZInD's own local -> global map recovers world metres / m for every vertex.
    c, s = np.cos(np.radians(fpt["rotation"])), np.sin(np.radians(fpt["rotation"]))
    glob = (raw @ np.array([[c, s], [-s, c]])) * fpt["scale"] + np.array(fpt["translation"])
    np.testing.assert_allclose(glob * 2.0, home.floors[0].spaces[0].walls, atol=1e-12)
    redraw = data["redraw"]["floor_01"]["room_01"]["vertices"]
    np.testing.assert_allclose(redraw[0], redraw[-1])


@pytest.fixture(scope="module")
def small_dataset(tmp_path_factory) -> Path:
    return generate_dataset(tmp_path_factory.mktemp("syn") / "ds", homes=3, seed=5, width=64, progress=False)


def test_round_trip_through_the_reader(small_dataset):
    rotations = []
    for index in range(3):
        truth = synthesize_home(5, index).layout
        tour = read_zind_tour(small_dataset / f"{index:04d}")
        spaces = truth.spaces()
        assert len(tour.spaces) == len(spaces)
        ids = [names for floor in pano_ids(truth) for names in floor]
        for got, want, names in zip(tour.spaces, spaces, ids):
            # layout_complete is written clockwise, like ZInD's exports.
            np.testing.assert_allclose(got.walls, want.walls[::-1], atol=1e-6)
            assert len(got.occluders) == len(want.occluders)
            for a, b in zip(got.occluders, want.occluders):
                np.testing.assert_allclose(a, b, atol=1e-6)
            doors = [o.endpoints(want.walls) for o in want.openings if o.kind == "door"]
            np.testing.assert_allclose(got.doors, np.array(doors).reshape(-1, 2, 2), atol=1e-6)
            by_id = {p.pano_id: p for p in got.panos}
            assert sorted(by_id) == sorted(names)
            for k, name in enumerate(names):
                pano = by_id[name]
                np.testing.assert_allclose(pano.xy, want.poses[k, :2], atol=1e-6)
                assert abs(np.angle(np.exp(1j * (pano.yaw - want.poses[k, 2])))) < 1e-6
                assert pano.camera_height == pytest.approx(want.camera_heights[k], abs=1e-6)
        data = json.loads((small_dataset / f"{index:04d}" / "zind_data.json").read_text())
        for floor in data["merger"].values():
            for room in floor.values():
                for partial in room.values():
                    for rec in partial.values():
                        rotations.append(rec["floor_plan_transformation"]["rotation"])
                        path = small_dataset / f"{index:04d}" / rec["image_path"]
                        assert hashlib.md5(path.read_bytes()).hexdigest() == rec["checksum"]
                        with Image.open(path) as img:
                            assert img.size == (64, 32) and img.format == "JPEG"
    # Rotations outside (-180, 180] exercise the reader's wrapping.
    assert any(abs(r) > 180 for r in rotations)


def test_interrupted_write_leaves_only_a_tmp_folder_the_reader_ignores(tmp_path, monkeypatch):
    home = synthesize_home(1, 0).layout
    black = writer.encode_jpeg(np.zeros((4, 8, 3), np.uint8))
    jpegs = {p: black for floor in pano_ids(home) for space in floor for p in space}

    def interrupted(src, dst):  # Ctrl-C just before the complete tour goes into place
        raise KeyboardInterrupt

    monkeypatch.setattr(writer, "replace_dir", interrupted)
    with pytest.raises(KeyboardInterrupt):
        write_tour(tmp_path, "0000", home, jpegs)
    assert [p.name for p in tmp_path.iterdir()] == [".tmp-0000"]
    assert (tmp_path / ".tmp-0000" / "zind_data.json").is_file()  # complete, but not in place
    partition = {"train": ["0000"], "val": [], "test": []}
    (tmp_path / "zind_partition.json").write_text(json.dumps(partition))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert list(read_zind_split(tmp_path, tmp_path / "zind_partition.json", "train")) == []
    assert any("not in" in str(w.message) for w in caught)
    monkeypatch.undo()
    # A rerun replaces the stale temporary folder and puts the tour in place.
    write_tour(tmp_path, "0000", home, jpegs)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["0000", "zind_partition.json"]
    with pytest.raises(FileExistsError):
        write_tour(tmp_path, "0000", home, jpegs)
