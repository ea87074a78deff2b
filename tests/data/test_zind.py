"""Tests of graph_covis_pyg.data.zind: reading ZInD tours and splits.

Synthetic tours (built in tmp_path) pin down units, frames and every error path; the public
sample tour (``$GRAPH_COVIS_ZIND_SAMPLE``, default ``../shared/zind_sample``, skipped when absent) checks the conventions on real data.
"""
from __future__ import annotations

import copy
import itertools
import json
import math
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from matplotlib.path import Path as MplPath
from PIL import Image

from graph_covis_pyg.data import ZindFormatError, load_pano, read_zind_split, read_zind_tour
from graph_covis_pyg.geometry import frames
from graph_covis_pyg.testing import zind_sample_root

SAMPLE = zind_sample_root()
SAMPLE_TOUR = SAMPLE / "000"
ROOM_06 = "floor_01/complete_room_06"


# ----------------------------------------------------------------------------
# A minimal synthetic tour: one floor, one complete room, two panos.
# ----------------------------------------------------------------------------
M_PER_UNIT = 2.0  # scale_meters_per_coordinate
PANO_SCALE = 0.7  # floor_plan_transformation/scale: floor-plan units per camera height
# Global (floor-plan units) geometry of the room.
ROOM = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 2.0], [0.0, 2.0]])
ISLAND = np.array([[1.0, 0.5], [1.5, 0.5], [1.5, 1.0], [1.0, 1.0]])
DOOR = np.array([[0.0, 0.5], [0.0, 1.0]])
WINDOW = np.array([[3.0, 0.5], [3.0, 1.5]])
# (translation in floor-plan units, rotation in degrees) of pano_1 and pano_2.
POSES = {"pano_1": ((1.0, 1.5), 270.0), "pano_2": ((2.5, 0.5), -190.0)}
P1 = "merger/floor_01/complete_room_01/partial_room_01/pano_1"
P2 = "merger/floor_01/complete_room_01/partial_room_01/pano_2"


def _global_to_local(g: np.ndarray, translation: tuple[float, float], rotation_deg: float) -> np.ndarray:
    """Inverse of ZInD's ``g = scale * R(rot) l + t``, written out by hand (CCW rotation)."""
    c, s = math.cos(math.radians(rotation_deg)), math.sin(math.radians(rotation_deg))
    d = (np.asarray(g) - np.asarray(translation)) / PANO_SCALE
    # R(rot)^T d
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], axis=-1)


def _pano_json(name: str, primary: bool) -> dict[str, Any]:
    t, rot = POSES[name]

    def loc(g: np.ndarray) -> list:
        return _global_to_local(g, t, rot).tolist()

    def triplets(seg: np.ndarray, z: tuple[float, float]) -> list:
        return loc(seg) + [list(z)]

    return {
        "image_path": f"panos/floor_01_partial_room_01_{name}.jpg",
        "is_primary": primary,
        "is_inside": True,
        "camera_height": 1.0,
        "ceiling_height": 1.8,
        "floor_plan_transformation": {"translation": list(t), "rotation": rot, "scale": PANO_SCALE},
        "layout_complete": {
            "vertices": loc(ROOM),
            "internal": [loc(ISLAND)],
            "doors": triplets(DOOR, (-1.0, 0.4)),
            "windows": triplets(WINDOW, (-0.2, 0.5)),
            "openings": [],
        },
    }


def _tour_json() -> dict[str, Any]:
    return {
        "scale_meters_per_coordinate": {"floor_01": M_PER_UNIT},
        "merger": {
            "floor_01": {
                "complete_room_01": {
                    "partial_room_01": {
                        "pano_1": _pano_json("pano_1", primary=True),
                        "pano_2": _pano_json("pano_2", primary=False),
                    }
                }
            }
        },
    }


def _write_json(tour_dir: Path, data: dict[str, Any]) -> Path:
    path = tour_dir / "zind_data.json"
    path.write_text(json.dumps(data))  # allow_nan: NaN/Infinity literals stay possible
    return path


def _make_tour(tour_dir: Path, data: dict[str, Any] | None = None) -> Path:
    (tour_dir / "panos").mkdir(parents=True)
    rng = np.random.default_rng(0)
    for name in POSES:
        pixels = rng.integers(0, 255, (16, 32, 3), dtype=np.uint8)
        Image.fromarray(pixels).save(tour_dir / "panos" / f"floor_01_partial_room_01_{name}.jpg")
    _write_json(tour_dir, _tour_json() if data is None else data)
    return tour_dir


@pytest.fixture
def tour_dir(tmp_path: Path) -> Path:
    return _make_tour(tmp_path / "007")


def _pano(data: dict[str, Any], name: str = "pano_1") -> dict[str, Any]:
    return data["merger"]["floor_01"]["complete_room_01"]["partial_room_01"][name]


# ----------------------------------------------------------------------------
# Synthetic tour: values
# ----------------------------------------------------------------------------
def test_synthetic_tour_units_and_frames(tour_dir: Path) -> None:
    tour = read_zind_tour(tour_dir)
    assert tour.tour_id == "007" and tour.tour_dir == tour_dir
    (space,) = tour.spaces
    assert space.space_id == "floor_01/complete_room_01"
    # The JSON holds local coordinates only; the reader must recover the global room in metres.
    assert not np.allclose(_pano(_tour_json())["layout_complete"]["vertices"], ROOM)
    np.testing.assert_allclose(space.walls, ROOM * M_PER_UNIT, atol=1e-12)
    assert len(space.occluders) == 1
    np.testing.assert_allclose(space.occluders[0], ISLAND * M_PER_UNIT, atol=1e-12)
    np.testing.assert_allclose(space.doors, DOOR[None] * M_PER_UNIT, atol=1e-12)
    np.testing.assert_allclose(space.windows, WINDOW[None] * M_PER_UNIT, atol=1e-12)

    p1, p2 = space.panos
    assert p1.pano_id == "floor_01_partial_room_01_pano_1"
    assert p1.image_path == tour_dir / "panos" / "floor_01_partial_room_01_pano_1.jpg"
    assert p1.image_path.is_absolute()
    np.testing.assert_allclose(p1.xy, [2.0, 3.0])
    np.testing.assert_allclose(p2.xy, [5.0, 1.0])
    assert p1.yaw == pytest.approx(-math.pi / 2)  # 270 deg wrapped
    assert p2.yaw == pytest.approx(math.radians(170.0))  # -190 deg wrapped
    assert p1.camera_height == pytest.approx(PANO_SCALE * M_PER_UNIT)
    assert (p1.is_primary, p2.is_primary) == (True, False)
    assert p1.is_inside and p2.is_inside


def test_relative_tour_dir_gives_absolute_paths(tour_dir: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tour_dir.parent)
    tour = read_zind_tour("007")
    assert tour.tour_dir.is_absolute()
    assert all(p.image_path.is_absolute() and p.image_path.is_file() for p in tour.spaces[0].panos)


def test_pano_pose_maps_local_layout_onto_walls(tour_dir: Path) -> None:
    # world_T_pano applied to the pano's metric local layout must land on the walls.
    data = _tour_json()
    for pano in read_zind_tour(tour_dir).spaces[0].panos:
        name = "pano_" + pano.pano_id.rsplit("_", 1)[-1]
        local_m = np.array(_pano(data, name)["layout_complete"]["vertices"]) * pano.camera_height
        np.testing.assert_allclose(frames.se2_apply(pano.pose, local_m), ROOM * M_PER_UNIT, atol=1e-12)


def test_outside_panos_are_skipped_unless_kept(tour_dir: Path) -> None:
    data = _tour_json()
    _pano(data, "pano_2")["is_inside"] = False
    _write_json(tour_dir, data)
    assert [p.pano_id[-6:] for p in read_zind_tour(tour_dir).spaces[0].panos] == ["pano_1"]
    kept = read_zind_tour(tour_dir, keep_outside=True).spaces[0].panos
    assert [p.is_inside for p in kept] == [True, False]

    _pano(data, "pano_1")["is_inside"] = False
    _write_json(tour_dir, data)
    assert read_zind_tour(tour_dir).spaces == []  # no pano left: no space


def test_cyclically_shifted_layout_is_the_same_room(tour_dir: Path) -> None:
    data = _tour_json()
    verts = _pano(data, "pano_2")["layout_complete"]["vertices"]
    _pano(data, "pano_2")["layout_complete"]["vertices"] = verts[1:] + verts[:1]
    _write_json(tour_dir, data)
    np.testing.assert_allclose(read_zind_tour(tour_dir).spaces[0].walls, ROOM * M_PER_UNIT, atol=1e-12)


def test_optional_layout_fields_may_be_absent(tour_dir: Path) -> None:
    data = _tour_json()
    for key in ("internal", "doors", "windows"):
        del _pano(data)["layout_complete"][key]
    _write_json(tour_dir, data)
    space = read_zind_tour(tour_dir).spaces[0]
    assert space.occluders == [] and space.doors.shape == (0, 2, 2) and space.windows.shape == (0, 2, 2)


def test_null_scale_floor_is_skipped_with_warning(tour_dir: Path) -> None:
    data = _tour_json()
    data["merger"]["floor_02"] = copy.deepcopy(data["merger"]["floor_01"])
    data["scale_meters_per_coordinate"]["floor_02"] = None
    _write_json(tour_dir, data)
    with pytest.warns(UserWarning, match=r"tour 007: floor floor_02 has no metric scale"):
        tour = read_zind_tour(tour_dir)
    assert [s.space_id for s in tour.spaces] == ["floor_01/complete_room_01"]


# ----------------------------------------------------------------------------
# Synthetic tour: one test per kind of bad input
# ----------------------------------------------------------------------------
def _set(path: str, value: Any) -> Callable[[dict], None]:
    """Mutator that sets (or, for value ``...``, deletes) the field at JSON path ``path``."""

    def mutate(data: dict) -> None:
        *parents, last = path.split("/")
        node: Any = data
        for key in parents:
            node = node[int(key)] if isinstance(node, list) else node[key]
        if value is ...:
            del node[last]
        elif isinstance(node, list):
            node[int(last)] = value
        else:
            node[last] = value

    return mutate


def _shift_vertex(data: dict) -> None:
    _pano(data, "pano_2")["layout_complete"]["vertices"][2][0] += 1e-3


BAD_FIELDS = {
    "missing_field": (_set(f"{P1}/floor_plan_transformation/rotation", ...),
                      f"{P1}/floor_plan_transformation/rotation: missing field"),
    "missing_merger": (_set("merger", ...), "merger: missing field"),
    "missing_floor_scale": (_set("scale_meters_per_coordinate/floor_01", ...),
                            "scale_meters_per_coordinate/floor_01: missing field"),
    "rotation_is_string": (_set(f"{P1}/floor_plan_transformation/rotation", "90"),
                           f"{P1}/floor_plan_transformation/rotation: expected a number, got string"),
    "flag_is_number": (_set(f"{P1}/is_inside", 1), f"{P1}/is_inside: expected a boolean, got number"),
    "primary_is_missing": (_set(f"{P1}/is_primary", ...), f"{P1}/is_primary: missing field"),
    "image_path_is_null": (_set(f"{P1}/image_path", None), f"{P1}/image_path: expected a string, got null"),
    "merger_is_array": (_set("merger", []), "merger: expected an object, got array"),
    "number_is_bool": (_set(f"{P1}/floor_plan_transformation/scale", True),
                       f"{P1}/floor_plan_transformation/scale: expected a number, got boolean"),
    "negative_scale": (_set(f"{P1}/floor_plan_transformation/scale", -0.5),
                       f"{P1}/floor_plan_transformation/scale: expected a positive number"),
    "negative_floor_scale": (_set("scale_meters_per_coordinate/floor_01", 0.0),
                             "scale_meters_per_coordinate/floor_01: expected a positive number"),
    "translation_length": (_set(f"{P1}/floor_plan_transformation/translation", [1.0, 2.0, 3.0]),
                           f"{P1}/floor_plan_transformation/translation: expected 2 numbers"),
    "translation_inf": (_set(f"{P1}/floor_plan_transformation/translation/0", math.inf),
                        f"{P1}/floor_plan_transformation/translation/0: non-finite value inf"),
    "vertex_nan": (_set(f"{P1}/layout_complete/vertices/1/0", math.nan),
                   f"{P1}/layout_complete/vertices/1/0: non-finite value nan"),
    "vertex_is_string": (_set(f"{P1}/layout_complete/vertices/2/1", "1.5"),
                         f"{P1}/layout_complete/vertices/2/1: expected a number, got string"),
    "two_vertices": (_set(f"{P1}/layout_complete/vertices", [[0.0, 0.0], [1.0, 0.0]]),
                     f"{P1}/layout_complete/vertices: polygon with 2 vertices"),
    "zero_area": (_set(f"{P1}/layout_complete/vertices", [[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [3.0, 3.0]]),
                  f"{P1}/layout_complete/vertices: degenerate polygon with zero area"),
    "internal_two_vertices": (_set(f"{P1}/layout_complete/internal/0", [[0.0, 0.0], [1.0, 0.0]]),
                              f"{P1}/layout_complete/internal/0: polygon with 2 vertices"),
    "door_not_triplets": (_set(f"{P1}/layout_complete/doors", [[0.0, 0.0], [1.0, 0.0]]),
                          f"{P1}/layout_complete/doors: expected triplets"),
    "layout_mismatch": (_shift_vertex,
                        f"{P2}/layout_complete/vertices: maps to a different world polygon than {P1}"),
    "layout_vertex_count": (_set(f"{P2}/layout_complete/vertices", [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]),
                            f"{P2}/layout_complete/vertices: layout_complete has 3 vertices"),
    "layout_missing": (_set(f"{P2}/layout_complete", ...), f"{P2}/layout_complete: missing field"),
}


@pytest.mark.parametrize("case", sorted(BAD_FIELDS))
def test_bad_field_names_file_and_json_path(tour_dir: Path, case: str) -> None:
    mutate, expected = BAD_FIELDS[case]
    data = _tour_json()
    mutate(data)
    json_path = _write_json(tour_dir, data)
    with pytest.raises(ZindFormatError) as exc:
        read_zind_tour(tour_dir)
    assert str(exc.value).startswith(f"{json_path}: "), str(exc.value)
    assert expected in str(exc.value)


def test_missing_json(tmp_path: Path) -> None:
    with pytest.raises(ZindFormatError, match="file not found") as exc:
        read_zind_tour(tmp_path)
    assert str(tmp_path / "zind_data.json") in str(exc.value)


def test_malformed_json_reports_line_and_column(tour_dir: Path) -> None:
    path = tour_dir / "zind_data.json"
    path.write_text('{\n  "merger": {\n    "floor_01": ,\n  }\n}\n')
    with pytest.raises(ZindFormatError, match=r"malformed JSON at line 3, column 17") as exc:
        read_zind_tour(tour_dir)
    assert str(path) in str(exc.value)


def _image_error(tour_dir: Path) -> str:
    with pytest.raises(ZindFormatError) as exc:
        read_zind_tour(tour_dir)
    msg = str(exc.value)
    assert msg.startswith(f"{tour_dir / 'zind_data.json'}: {P2}/image_path: "), msg
    assert str(tour_dir / "panos" / "floor_01_partial_room_01_pano_2.jpg") in msg
    return msg


def test_missing_image(tour_dir: Path) -> None:
    (tour_dir / "panos" / "floor_01_partial_room_01_pano_2.jpg").unlink()
    assert "not found" in _image_error(tour_dir)


def test_unreadable_image(tour_dir: Path) -> None:
    (tour_dir / "panos" / "floor_01_partial_room_01_pano_2.jpg").write_bytes(b"\x00garbage" * 50)
    assert "unreadable or corrupt" in _image_error(tour_dir)


def test_image_not_two_to_one(tour_dir: Path) -> None:
    Image.new("RGB", (24, 16)).save(tour_dir / "panos" / "floor_01_partial_room_01_pano_2.jpg")
    assert "2:1" in _image_error(tour_dir)


# ----------------------------------------------------------------------------
# Splits
# ----------------------------------------------------------------------------
def _partition(tmp_path: Path, splits: dict[str, Any]) -> Path:
    path = tmp_path / "zind_partition.json"
    path.write_text(json.dumps(splits))
    return path


def test_split_finds_padded_folders_and_warns_once_about_missing(tmp_path: Path) -> None:
    root = tmp_path / "zind"
    _make_tour(root / "07")
    _make_tour(root / "0012")
    part = _partition(tmp_path, {"train": ["0007", "0009", "0012", "0010"], "val": ["0000"]})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        tours = read_zind_split(root, part, "train")
    (warning,) = caught  # one warning, given when the split is resolved
    assert "2 of 4 tours of split 'train'" in str(warning.message)
    assert [t.tour_id for t in tours] == ["07", "0012"]


def test_split_prefers_exact_folder_name_and_rejects_ambiguous(tmp_path: Path) -> None:
    root = tmp_path / "zind"
    _make_tour(root / "007")
    _make_tour(root / "0007")
    part = _partition(tmp_path, {"test": ["0007", "07"]})
    with pytest.raises(ZindFormatError, match=r"test/1: tour 07 matches several folders: 0007, 007"):
        read_zind_split(root, part, "test")
    part = _partition(tmp_path, {"test": ["0007"]})
    assert [t.tour_id for t in read_zind_split(root, part, "test")] == ["0007"]


def test_unknown_split_lists_valid_ones(tmp_path: Path) -> None:
    part = _partition(tmp_path, {"train": [], "val": [], "test": []})
    with pytest.raises(ValueError, match=r"unknown split 'tset'; valid splits: test, train, val"):
        read_zind_split(tmp_path, part, "tset")


def test_bad_tour_id_in_partition(tmp_path: Path) -> None:
    part = _partition(tmp_path, {"train": ["0001", 2]})
    with pytest.raises(ZindFormatError, match=r"train/1: expected a string, got number") as exc:
        read_zind_split(tmp_path, part, "train")
    assert str(part) in str(exc.value)


# ----------------------------------------------------------------------------
# The public sample tour
# ----------------------------------------------------------------------------
def _require_sample() -> None:
    if not (SAMPLE_TOUR / "zind_data.json").is_file():
        zind_sample_root(skip=True)


@pytest.fixture(scope="module")
def sample_tours() -> dict[bool, Any]:
    _require_sample()
    return {keep: read_zind_tour(SAMPLE_TOUR, keep_outside=keep) for keep in (False, True)}


def _space(tour: Any, space_id: str) -> Any:
    return next(s for s in tour.spaces if s.space_id == space_id)


def test_sample_room_06_pano_counts(sample_tours: dict[bool, Any]) -> None:
    assert len(_space(sample_tours[True], ROOM_06).panos) == 13
    assert len(_space(sample_tours[False], ROOM_06).panos) == 12
    assert all(p.is_inside for s in sample_tours[False].spaces for p in s.panos)


def test_sample_room_06_all_panos_give_one_global_polygon(sample_tours: dict[bool, Any]) -> None:
    # Recompute each pano's layout_complete in the world from the raw JSON, independently
    # of the reader's own consistency check.
    data = json.loads((SAMPLE_TOUR / "zind_data.json").read_text())
    m = data["scale_meters_per_coordinate"]["floor_01"]
    room = data["merger"]["floor_01"]["complete_room_06"]
    walls = _space(sample_tours[True], ROOM_06).walls
    panos = [p for partial in room.values() for p in partial.values()]
    assert len(panos) == 13
    for pano in panos:
        t = pano["floor_plan_transformation"]
        world = frames.zind_local_to_global(
            np.array(pano["layout_complete"]["vertices"]), t["translation"], t["rotation"], t["scale"]
        ) * m
        np.testing.assert_allclose(world, walls, atol=1e-9)
    assert np.ptp(walls, axis=0).min() > 3.0  # an open space several metres across


def test_sample_panos_metric_and_wrapped(sample_tours: dict[bool, Any]) -> None:
    panos = [p for s in sample_tours[True].spaces for p in s.panos]
    assert len(panos) == 32
    heights = np.array([p.camera_height for p in panos])
    assert np.all((heights > 1.2) & (heights < 1.7))
    yaws = np.array([p.yaw for p in panos])
    assert np.all((yaws > -math.pi) & (yaws <= math.pi))
    ids = [p.pano_id for p in panos]
    assert len(set(ids)) == len(ids)
    for p in panos:
        assert p.image_path.is_absolute() and p.image_path.is_file()
        assert p.pano_id == p.image_path.stem


def test_sample_inside_panos_stand_inside_their_walls(sample_tours: dict[bool, Any]) -> None:
    # Positions (translation * m) and walls (local * scale * m) must share units and frame.
    for space in sample_tours[False].spaces:
        inside = MplPath(space.walls).contains_points(np.stack([p.xy for p in space.panos]))
        assert inside.all(), space.space_id


def _wall_points(walls: np.ndarray, step: float) -> np.ndarray:
    """Points every ``step`` metres along the closed polygon ``walls [M, 2]``."""
    pts = []
    for a, b in zip(walls, np.roll(walls, -1, axis=0)):
        n = max(int(np.linalg.norm(b - a) / step), 1)
        pts.append(a + ((np.arange(n) + 0.5) / n)[:, None] * (b - a))
    return np.concatenate(pts)


def _visible(cam: np.ndarray, pts: np.ndarray, edges: np.ndarray, eps: float = 1e-3) -> np.ndarray:
    """``[P]`` bool: the segment cam -> pts[k] crosses none of ``edges [K, 2, 2]`` before pts[k]."""
    r = pts[:, None, :] - cam
    s = edges[None, :, 1] - edges[None, :, 0]
    q = edges[None, :, 0] - cam
    den = r[..., 0] * s[..., 1] - r[..., 1] * s[..., 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (q[..., 0] * s[..., 1] - q[..., 1] * s[..., 0]) / den
        u = (q[..., 0] * r[..., 1] - q[..., 1] * r[..., 0]) / den
    hit = (t > eps) & (t < 1 - eps) & (u >= 0) & (u <= 1)
    return ~hit.any(axis=1)


def test_sample_image_colours_agree_under_spec_convention(sample_tours: dict[bool, Any]) -> None:
    """Wall points seen by two panos have similar colours in both images with the
    azimuth convention az = atan2(-x, y), clearly more so than with the mirrored one."""
    space = _space(sample_tours[False], ROOM_06)
    height = 128
    width = 2 * height
    images = [load_pano(p.image_path, height).astype(np.float64) for p in space.panos]
    pts = _wall_points(space.walls, 0.1)
    edges = np.concatenate([np.stack([p, np.roll(p, -1, axis=0)], 1) for p in [space.walls, *space.occluders]])
    seen = [_visible(p.xy, pts, edges) for p in space.panos]

    def colours(k: int, z: float, mirror: bool) -> np.ndarray:
        pano = space.panos[k]
        local = frames.se2_apply(frames.se2_inverse(pano.pose), pts)
        az = frames.direction_to_azimuth(local)
        u = frames.azimuth_to_column(-az if mirror else az, width)
        elev = np.arctan2(z - pano.camera_height, np.linalg.norm(local, axis=1))
        v = frames.elevation_to_row(elev, height)
        return images[k][:, np.clip(v.astype(int), 0, height - 1), u.astype(int) % width].T

    diffs = {False: [], True: []}
    for i, j in itertools.combinations(range(len(space.panos)), 2):
        both = seen[i] & seen[j]
        if both.sum() < 20:
            continue
        for mirror in (False, True):
            for z in (0.3, 1.0):  # metres above the floor, on the walls
                diffs[mirror].append(np.abs(colours(i, z, mirror) - colours(j, z, mirror))[both].mean())
    assert len(diffs[False]) >= 40
    # Measured: ~0.72; a negated yaw or a mirrored azimuth gives ~1.0 or more.
    assert np.mean(diffs[False]) < 0.85 * np.mean(diffs[True])


def test_sample_split_contains_tour_0000() -> None:
    _require_sample()
    part = SAMPLE / "zind_partition.json"
    splits = json.loads(part.read_text())
    assert "0000" in splits["train"]
    with pytest.warns(UserWarning, match=r"tours of split 'train'"):  # the other tours are absent
        tours = list(read_zind_split(SAMPLE, part, "train"))
    assert [t.tour_id for t in tours] == ["000"]
    assert len(_space(tours[0], ROOM_06).panos) == 12


def test_sample_copied_tour_with_null_scale_is_skipped(tmp_path: Path) -> None:
    _require_sample()
    (tmp_path / "000").mkdir()
    data = json.loads((SAMPLE_TOUR / "zind_data.json").read_text())
    data["scale_meters_per_coordinate"]["floor_01"] = None
    (tmp_path / "000" / "zind_data.json").write_text(json.dumps(data))
    # No images copied: the floor must be skipped before any pano is read.
    with pytest.warns(UserWarning, match="floor floor_01 has no metric scale"):
        assert read_zind_tour(tmp_path / "000").spaces == []


# ---------------------------------------------------------------------------
# Paths read from a tour stay inside it; scaled coordinates stay finite
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("case", ["dotdot", "absolute", "empty", "symlink", "symlinked_folder"])
def test_image_paths_must_stay_inside_the_tour_folder(tmp_path: Path, case: str) -> None:
    import os

    tour = _make_tour(tmp_path / "data" / "007")
    outside = tmp_path / "outside.jpg"
    Image.new("RGB", (32, 16)).save(outside)  # a readable 2:1 image: only its place is wrong
    data = _tour_json()
    own = _pano(data)["image_path"]
    if case == "dotdot":
        _pano(data)["image_path"] = "../../outside.jpg"
    elif case == "absolute":
        _pano(data)["image_path"] = str(outside)
    elif case == "empty":
        _pano(data)["image_path"] = ""
    elif case == "symlink":
        (tour / own).unlink()
        os.symlink(outside, tour / own)
    else:
        (tmp_path / "elsewhere").mkdir()
        os.symlink(tmp_path / "elsewhere", tour / "linked")
        os.link(outside, tmp_path / "elsewhere" / "x.jpg")
        _pano(data)["image_path"] = "linked/x.jpg"
    _write_json(tour, data)
    with pytest.raises(ZindFormatError) as info:
        read_zind_tour(tour)
    msg = str(info.value)
    assert msg.startswith(f"{tour / 'zind_data.json'}: merger/floor_01/complete_room_01/partial_room_01/pano_1/image_path:")
    assert ("absolute path" if case == "absolute" else "not a file path" if case == "empty"
            else "leads outside the tour folder") in msg


def test_a_tour_folder_reached_through_a_symlink_still_reads(tmp_path: Path) -> None:
    import os

    real = _make_tour(tmp_path / "store" / "007")
    (tmp_path / "data").mkdir()
    os.symlink(real, tmp_path / "data" / "007")
    tour = read_zind_tour(tmp_path / "data" / "007")
    assert len(tour.spaces[0].panos) == 2


@pytest.mark.parametrize("field,value,named", [
    ("scale_meters_per_coordinate", 1e306, "pano_1/floor_plan_transformation/translation: 1.5e+306 m in world"),
    ("translation", [1e307, 0.0], "floor_plan_transformation/translation"),
    ("camera_height", 1e300, "camera_height"),
])
def test_huge_scales_say_which_field_overflows_without_numpy_warnings(tour_dir: Path, field, value, named) -> None:
    import warnings

    data = _tour_json()
    if field == "scale_meters_per_coordinate":
        data[field]["floor_01"] = value
    elif field == "translation":
        _pano(data)["floor_plan_transformation"]["translation"] = value
    else:
        _pano(data)["camera_height"] = value
        _pano(data)["floor_plan_transformation"]["scale"] = 1e10  # height 1e310 m: overflows
    _write_json(tour_dir, data)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # numpy's overflow RuntimeWarning would raise here
        with pytest.raises(ZindFormatError) as info:
            read_zind_tour(tour_dir)
    msg = str(info.value)
    assert named in msg and "nan" not in msg.split(":", 1)[1].lower(), msg
    assert "scale" in msg
