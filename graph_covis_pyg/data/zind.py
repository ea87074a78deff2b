"""Reading ZInD tours (``<tour>/zind_data.json`` + ``<tour>/panos/*.jpg``) into metric spaces.

Conventions: :mod:`graph_covis_pyg.geometry.frames`.
"""
from __future__ import annotations

import json
import re
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ZindFormatError
from ..geometry.frames import wrap_angle, zind_local_to_global
from .images import check_pano_image


@dataclass
class Pano:
    """One panorama with its metric pose in the floor's world frame.

    Attributes:
        pano_id: image file stem, e.g. ``"floor_01_partial_room_06_pano_12"``.
        image_path: absolute path of the equirectangular image.
        xy: ``[2]`` camera position, metres, world frame.
        yaw: radians in ``(-pi, pi]``: ``world_T_pano = (x, y, yaw)``.
        camera_height: metres above the floor.
        is_primary, is_inside: ZInD's flags.
    """

    pano_id: str
    image_path: Path
    xy: np.ndarray
    yaw: float
    camera_height: float
    is_primary: bool = True
    is_inside: bool = True

    @property
    def pose(self) -> np.ndarray:
        """``world_T_pano`` as ``[3]`` = (x, y, yaw)."""
        return np.array([self.xy[0], self.xy[1], self.yaw], dtype=np.float64)


@dataclass
class Space:
    """One complete room (a ZInD ``complete_room``): walls, occluders and its panoramas.

    Attributes:
        space_id: ``"floor_01/complete_room_06"``.
        walls: ``[M, 2]`` ``layout_complete`` polygon, metres, world frame.
        occluders: internal polygons (``[K_i, 2]`` each, metres, world frame).
        panos: the panoramas of this space.
        doors, windows: ``[P, 2, 2]`` wall segments (metres, world) of doors/windows, when known.
    """

    space_id: str
    walls: np.ndarray
    occluders: list[np.ndarray] = field(default_factory=list)
    panos: list[Pano] = field(default_factory=list)
    doors: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 2)))
    windows: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 2)))


@dataclass
class Tour:
    """One ZInD tour: ``tour_id`` (folder name), its folder, and its spaces over all floors."""

    tour_id: str
    tour_dir: Path
    spaces: list[Space] = field(default_factory=list)


# ----------------------------------------------------------------------------
# Typed access to JSON fields: every read of the reader goes through _Json, so that
# every error names the file and the JSON path of the offending field.
# ----------------------------------------------------------------------------
_JSON_TYPE_NAMES = {dict: "object", list: "array", str: "string", bool: "boolean",
                    int: "number", float: "number", type(None): "null"}

# Polygons whose |area| is below this fraction of their squared bounding-box diagonal are
# degenerate (collinear or repeated vertices).
_MIN_REL_AREA = 1e-9

# Largest world coordinate (metres) of a room: far beyond any building (Earth's circumference is
# 4e7 m), well below where float64 distances lose their metre digits or overflow.
_MAX_WORLD_M = 1e9

# Tolerance, relative to the room's size, for two panos' layouts to be "the same polygon".
_SAME_POLYGON_RTOL = 1e-6


def _json_type(value: Any) -> str:
    return _JSON_TYPE_NAMES.get(type(value), type(value).__name__)


def _is_number(value: Any) -> bool:
    # bool is an int subclass in Python but not a number in JSON.
    return type(value) in (int, float)


class _Json:
    """One JSON value together with the file it came from and its path inside it."""

    __slots__ = ("value", "file", "path")

    def __init__(self, value: Any, file: Path, path: str = "") -> None:
        self.value = value
        self.file = file
        self.path = path

    def error(self, problem: str) -> ZindFormatError:
        return ZindFormatError(f"{self.file}: {self.path or '<root>'}: {problem}")

    def _child(self, key: str | int, value: Any) -> _Json:
        return _Json(value, self.file, f"{self.path}/{key}" if self.path else str(key))

    def _expect(self, kind: type, name: str) -> Any:
        if type(self.value) is not kind:
            raise self.error(f"expected {name}, got {_json_type(self.value)}")
        return self.value

    def __getitem__(self, key: str) -> _Json:
        obj = self._expect(dict, "an object")
        if key not in obj:
            raise self._child(key, None).error("missing field")
        return self._child(key, obj[key])

    def get(self, key: str) -> _Json | None:
        """The field ``key`` of this object, or None when it is absent (optional fields)."""
        obj = self._expect(dict, "an object")
        return self._child(key, obj[key]) if key in obj else None

    def items(self) -> Iterator[tuple[str, _Json]]:
        """``(key, value)`` of this object, in file order."""
        for key, value in self._expect(dict, "an object").items():
            yield key, self._child(key, value)

    def elements(self) -> list[_Json]:
        """The elements of this array."""
        return [self._child(i, v) for i, v in enumerate(self._expect(list, "an array"))]

    def is_null(self) -> bool:
        return self.value is None

    def string(self) -> str:
        return self._expect(str, "a string")

    def boolean(self) -> bool:
        return self._expect(bool, "a boolean")

    def number(self, *, positive: bool = False) -> float:
        """A finite number (and > 0 when ``positive``)."""
        if not _is_number(self.value):
            raise self.error(f"expected a number, got {_json_type(self.value)}")
        x = float(self.value)
        if not np.isfinite(x):
            raise self.error(f"non-finite value {x}")
        if positive and x <= 0:
            raise self.error(f"expected a positive number, got {x}")
        return x

    def vector2(self) -> np.ndarray:
        """A finite ``[x, y]`` pair as ``[2]`` float64."""
        elems = self.elements()
        if len(elems) != 2:
            raise self.error(f"expected 2 numbers [x, y], got an array of length {len(elems)}")
        return np.array([e.number() for e in elems], dtype=np.float64)

    def points(self) -> np.ndarray:
        """An array of finite ``[x, y]`` pairs as ``[M, 2]`` float64."""
        raw = self._expect(list, "an array")
        # Fast path for the common well-formed case; the slow path finds the culprit.
        if all(type(p) is list and len(p) == 2 and _is_number(p[0]) and _is_number(p[1]) for p in raw):
            pts = np.array(raw, dtype=np.float64).reshape(-1, 2)
            bad = np.flatnonzero(~np.isfinite(pts).all(axis=1))
            if bad.size == 0:
                return pts
        return np.stack([e.vector2() for e in self.elements()]).reshape(-1, 2)

    def polygon(self) -> np.ndarray:
        """A simple-polygon vertex list ``[M, 2]``, M >= 3, with non-zero area."""
        pts = self.points()
        if len(pts) < 3:
            raise self.error(f"polygon with {len(pts)} vertices (need at least 3)")
        x, y = pts[:, 0], pts[:, 1]
        area = 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))
        diag2 = float(np.sum((pts.max(0) - pts.min(0)) ** 2))
        if not area > _MIN_REL_AREA * diag2:
            raise self.error(f"degenerate polygon with zero area ({len(pts)} vertices)")
        return pts


def _load_json(path: Path) -> _Json:
    if not path.is_file():
        raise ZindFormatError(f"{path}: file not found")
    try:
        with path.open("r", encoding="utf-8") as f:
            value = json.load(f)
    except json.JSONDecodeError as exc:
        raise ZindFormatError(
            f"{path}: malformed JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}"
        ) from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise ZindFormatError(f"{path}: cannot read file ({exc})") from exc
    return _Json(value, path)


# ----------------------------------------------------------------------------
# Tours
# ----------------------------------------------------------------------------
@dataclass
class _PanoRecord:
    """A pano with the JSON node and the ZInD transform its layouts are expressed with."""

    pano: Pano
    node: _Json
    translation: np.ndarray  # [2] floor-plan units
    rotation_deg: float
    scale: float  # floor-plan units per camera height
    meters_per_unit: float

    def to_world(self, local: np.ndarray, field: _Json) -> np.ndarray:
        """Local points ``[..., 2]`` (camera-height units, read from ``field``) to world metres
        ``[..., 2]``.

        Raises:
            ZindFormatError: naming ``field``, when a world coordinate is not finite (a scale or
                translation so large that the product overflows).
        """
        flat = np.asarray(local, dtype=np.float64).reshape(-1, 2)
        with np.errstate(over="ignore", invalid="ignore"):
            world = zind_local_to_global(flat, self.translation, self.rotation_deg, self.scale)
            world = world * self.meters_per_unit
        _check_finite(world, field, self)
        return world.reshape(np.shape(local))


def _check_finite(values: np.ndarray, field: _Json, record: _PanoRecord) -> None:
    """Refuse world values (metres) that overflowed or lie beyond :data:`_MAX_WORLD_M`, naming the
    field and the factors that scaled it."""
    with np.errstate(invalid="ignore"):
        far = float(np.abs(values).max()) if np.size(values) else 0.0
    if not far <= _MAX_WORLD_M:
        size = "not finite" if not np.isfinite(far) else f"{far:.3g} m"
        raise field.error(
            f"{size} in world metres once scaled (at most {_MAX_WORLD_M:.0e} m; floor_plan_transformation "
            f"scale {record.scale:g}, translation {record.translation.tolist()}, scale_meters_per_coordinate "
            f"{record.meters_per_unit:g}): the tour's scales are off")


def _image_path(field: _Json, tour_dir: Path) -> Path:
    """The image file that ``image_path`` names, which must lie inside the tour folder.

    Raises:
        ZindFormatError: naming the field, for an empty or absolute path, or one that leaves the
            tour folder (``..``, or a symbolic link that points outside it).
    """
    rel = field.string()
    if not rel or "\0" in rel:
        raise field.error(f"not a file path: {rel!r}")
    if Path(rel).is_absolute() or Path(rel).drive:
        raise field.error(f"{rel!r} is an absolute path; image paths are relative to the tour folder {tour_dir}")
    path = tour_dir / rel
    try:
        inside = path.resolve().is_relative_to(tour_dir.resolve())
    except (OSError, RuntimeError) as exc:  # a loop of links
        raise field.error(f"{rel!r} cannot be resolved ({exc})") from None
    if not inside:
        raise field.error(f"{rel!r} leads outside the tour folder {tour_dir} (to {path.resolve()}); "
                          "image paths must stay inside it")
    return path


def _read_pano(node: _Json, tour_dir: Path, meters_per_unit: float, is_inside: bool) -> _PanoRecord:
    image_field = node["image_path"]
    image_path = _image_path(image_field, tour_dir)
    rel = image_field.string()
    transform = node["floor_plan_transformation"]
    translation = transform["translation"].vector2()
    rotation_deg = transform["rotation"].number()
    scale = transform["scale"].number(positive=True)
    camera_height = node["camera_height"].number(positive=True)
    with np.errstate(over="ignore", invalid="ignore"):
        xy = translation * meters_per_unit
        # Local units are camera heights scaled by `scale` into floor-plan units.
        height_m = camera_height * scale * meters_per_unit
    pano = Pano(
        pano_id=Path(rel).stem,
        image_path=image_path,
        xy=xy,
        yaw=float(wrap_angle(np.radians(rotation_deg))),
        camera_height=float(height_m),
        is_primary=node["is_primary"].boolean(),
        is_inside=is_inside,
    )
    record = _PanoRecord(pano, node, translation, rotation_deg, scale, meters_per_unit)
    _check_finite(xy, transform["translation"], record)
    _check_finite(np.asarray(height_m), node["camera_height"], record)
    return record


def _read_segments(field: _Json | None, record: _PanoRecord) -> np.ndarray:
    """ZInD's flat door/window list of triplets (x1,y1),(x2,y2),(z_bottom,z_top) to
    ``[P, 2, 2]`` world-metre segments."""
    if field is None:
        return np.zeros((0, 2, 2))
    pts = field.points()
    if len(pts) % 3:
        raise field.error(
            f"expected triplets (x1, y1), (x2, y2), (z_bottom, z_top), got {len(pts)} points"
        )
    ends = pts.reshape(-1, 3, 2)[:, :2]
    return record.to_world(ends, field)


def _max_cyclic_deviation(a: np.ndarray, b: np.ndarray) -> float:
    """Smallest max-vertex distance between polygon ``a [M, 2]`` and the cyclic shifts of
    ``b [M, 2]`` (exports may start a room's vertex list at another corner)."""
    shifts = np.stack([np.roll(b, k, axis=0) for k in range(len(b))])  # [M, M, 2]
    return float(np.linalg.norm(shifts - a, axis=-1).max(axis=-1).min())


def _read_space(
    space_id: str, room: _Json, tour_dir: Path, meters_per_unit: float, keep_outside: bool
) -> Space | None:
    records: list[_PanoRecord] = []
    for _, partial in room.items():
        for _, node in partial.items():
            is_inside = node["is_inside"].boolean()
            if is_inside or keep_outside:
                records.append(_read_pano(node, tour_dir, meters_per_unit, is_inside))
    if not records:
        return None

    # Every pano stores the complete room's layout in its own frame: take the primary's.
    ref = next((r for r in records if r.pano.is_primary), records[0])
    layout = ref.node["layout_complete"]
    vertices = layout["vertices"]
    walls = ref.to_world(vertices.polygon(), vertices)
    tol = _SAME_POLYGON_RTOL * max(float(np.ptp(walls, axis=0).max()), 1e-12)
    for rec in records:
        if rec is ref:
            continue
        other_field = rec.node["layout_complete"]["vertices"]
        other = rec.to_world(other_field.polygon(), other_field)
        if other.shape != walls.shape:
            raise other_field.error(
                f"layout_complete has {len(other)} vertices but {ref.node.path} has {len(walls)}"
            )
        dev = _max_cyclic_deviation(walls, other)
        if not dev <= tol:
            raise other_field.error(
                f"maps to a different world polygon than {ref.node.path}/layout_complete/vertices "
                f"(max deviation {dev:.3g} m, tolerance {tol:.3g} m)"
            )

    internal = layout.get("internal")
    occluders = [ref.to_world(p.polygon(), p) for p in internal.elements()] if internal else []

    for rec in records:
        try:
            check_pano_image(rec.pano.image_path)
        except ZindFormatError as exc:
            raise rec.node["image_path"].error(str(exc)) from exc

    return Space(
        space_id=space_id,
        walls=walls,
        occluders=occluders,
        panos=[r.pano for r in records],
        doors=_read_segments(layout.get("doors"), ref),
        windows=_read_segments(layout.get("windows"), ref),
    )


def read_zind_tour(tour_dir: str | Path, *, keep_outside: bool = False) -> Tour:
    """Read one ZInD tour folder (``zind_data.json`` + ``panos/``) into metric spaces.

    One :class:`Space` per complete room with at least one kept pano, in file order:
    ``walls`` ``[M, 2]`` (``layout_complete``), ``occluders`` (its ``internal`` polygons),
    ``doors``/``windows`` ``[P, 2, 2]`` segments, all in world metres; panos with their
    ``world_T_pano`` (metres, radians in ``(-pi, pi]``) and camera height (metres). Every
    pano image is checked from its header (2:1, readable).

    Args:
        tour_dir: the tour folder; its name becomes ``Tour.tour_id``.
        keep_outside: keep panos with ``is_inside == false`` (camera outside the room
            layout) (default: ``False``).

    Raises:
        ZindFormatError: on a missing or malformed file or field, naming the file and the
            field's JSON path; also when the panos of one room disagree on its layout.

    Warns:
        UserWarning: for each floor whose ``scale_meters_per_coordinate`` is null (no metric
            scale); that floor is skipped.
    """
    tour_dir = Path(tour_dir).absolute()
    root = _load_json(tour_dir / "zind_data.json")
    scales = root["scale_meters_per_coordinate"]
    spaces: list[Space] = []
    for floor_id, floor in root["merger"].items():
        scale_field = scales[floor_id]
        if scale_field.is_null():
            warnings.warn(
                f"ZInD tour {tour_dir.name}: floor {floor_id} has no metric scale "
                f"(scale_meters_per_coordinate is null); skipping that floor",
                stacklevel=2,
            )
            continue
        meters_per_unit = scale_field.number(positive=True)
        for room_id, room in floor.items():
            space = _read_space(f"{floor_id}/{room_id}", room, tour_dir, meters_per_unit, keep_outside)
            if space is not None:
                spaces.append(space)
    return Tour(tour_id=tour_dir.name, tour_dir=tour_dir, spaces=spaces)


_TOUR_ID = re.compile(r"[0-9]+")


def _tour_folders(zind_root: Path) -> dict[int, list[Path]]:
    """Tour folders of ``zind_root`` by tour number (``000`` and ``0000`` are both tour 0)."""
    if not zind_root.is_dir():
        raise ZindFormatError(f"{zind_root}: ZInD root folder not found")
    folders: dict[int, list[Path]] = {}
    for path in sorted(zind_root.iterdir()):
        if path.is_dir() and _TOUR_ID.fullmatch(path.name):
            folders.setdefault(int(path.name), []).append(path)
    return folders


def read_zind_split(
    zind_root: str | Path, partition_json: str | Path, split: str, *, keep_outside: bool = False
) -> Iterator[Tour]:
    """The tours of one split of ``zind_partition.json``, read lazily one by one.

    The partition file maps split names to lists of tour ids (``"0000"``); a tour's folder
    may use any zero padding of its number (``000``, ``0000``). The partition is checked and
    the folders are found when this is called; each tour is read when it is reached.

    Args:
        zind_root: folder that holds the tour folders.
        partition_json: the partition file.
        split: a split name of that file (``"train"``, ``"val"``, ``"test"``).
        keep_outside: passed to :func:`read_zind_tour` (default: ``False``).

    Raises:
        ValueError: ``split`` is not in the partition file (the message lists the valid ones).
        ZindFormatError: malformed partition file, missing root folder, or (while iterating)
            a malformed tour.

    Warns:
        UserWarning: once, with the number of the split's tours missing under ``zind_root``.
    """
    zind_root = Path(zind_root).absolute()
    partition_json = Path(partition_json).absolute()
    splits = dict(_load_json(partition_json).items())
    if split not in splits:
        raise ValueError(
            f"{partition_json}: unknown split {split!r}; valid splits: {', '.join(sorted(splits))}"
        )
    folders = _tour_folders(zind_root)
    found: list[Path] = []
    missing: list[str] = []
    for entry in splits[split].elements():
        tour_id = entry.string()
        if not _TOUR_ID.fullmatch(tour_id):
            raise entry.error(f"expected a tour id of digits, got {tour_id!r}")
        candidates = folders.get(int(tour_id), [])
        exact = [p for p in candidates if p.name == tour_id]
        if exact or len(candidates) == 1:
            found.append((exact or candidates)[0])
        elif candidates:
            raise entry.error(
                f"tour {tour_id} matches several folders: {', '.join(p.name for p in candidates)}"
            )
        else:
            missing.append(tour_id)
    if missing:
        warnings.warn(
            f"{len(missing)} of {len(found) + len(missing)} tours of split {split!r} "
            f"({partition_json}) are not in {zind_root}, skipping them "
            f"(e.g. {', '.join(missing[:5])})",
            stacklevel=2,
        )
    return (read_zind_tour(path, keep_outside=keep_outside) for path in found)
