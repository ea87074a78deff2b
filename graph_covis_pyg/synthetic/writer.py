r"""Write a :class:`~.layouts.HomeLayout` and its panoramas as a ZInD tour folder.

Output: ``<tour>/zind_data.json`` and ``<tour>/panos/<pano_id>.jpg``, in ZInD's own format
(docs/data.md; conventions in :mod:`graph_covis_pyg.geometry.frames`) so that :func:`graph_covis_pyg.data.read_zind_tour` reads it unchanged:

* per pano, local coordinates in **camera-height units** of the pano's own frame:
  ``l = R(yaw)^T (p - xy) / h`` for world metres ``p``, camera ``xy`` and height ``h``;
  ``camera_height = 1``; ``ceiling_height = C / h``;
* ``floor_plan_transformation = {translation: xy / m, rotation: degrees(yaw) + 360 k,
  scale: h / m}`` with the floor's ``m = scale_meters_per_coordinate``, so that ZInD's
  ``g = (l @ [[c, s], [-s, c]]) * scale + translation`` gives ``p / m`` for every pano. The
  ``k`` in ``{-1, 0, 1}`` (cycled over panos) exercises a reader's angle wrapping;
* doors and windows as ZInD's flat triplets ``(x1, y1), (x2, y2), (z_bottom, z_top)`` with
  ``z`` relative to the camera in camera heights (the floor is ``z = -1``);
* ``layout_raw`` counter-clockwise, ``layout_complete`` / ``layout_visible`` clockwise (as in
  ZInD's exports); ``layout_complete.internal`` holds the occluders;
* ``redraw`` holds each room's polygon in floor-plan units and
  ``floorplan_to_redraw_transformation`` the identity: a minimal, consistent stand-in for
  ZInD's floor-plan drawing, which the project does not use.

A tour is written into ``.tmp-<tour_id>`` next to its final place, fsynced and renamed into
place only when complete (:func:`graph_covis_pyg.io.sync_tree`, :func:`graph_covis_pyg.io.replace_dir`):
an interrupted run or a power cut leaves no tour folder that a reader would accept (the reader
only takes folders named by digits). Single files are written with :mod:`graph_covis_pyg.io`.
"""
from __future__ import annotations

import hashlib
import io
import json
import shutil
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from ..geometry.frames import se2_apply, se2_inverse
from ..io import atomic_write_json, replace_dir, sync_tree
from .layouts import HomeLayout, SpaceLayout

#: JPEG quality of the written panoramas.
JPEG_QUALITY = 90
#: Prefix of a tour folder being written.
TMP_PREFIX = ".tmp-"


def _numbering(home: HomeLayout) -> list[list[list[tuple[int, list[tuple[int, int]]]]]]:
    """``[floor][space]`` -> list of ``(partial room number, [(pano index, pano number)])``.

    Partial rooms and panos are numbered through the whole tour from 1, as in ZInD.
    """
    out: list[list[list[tuple[int, list[tuple[int, int]]]]]] = []
    partial, pano = 0, 0
    for floor in home.floors:
        out.append([])
        for space in floor.spaces:
            rooms = []
            for members in space.partial_rooms:
                partial += 1
                numbered = []
                for k in members:
                    pano += 1
                    numbered.append((k, pano))
                rooms.append((partial, numbered))
            out[-1].append(rooms)
    return out


def _pano_id(floor: int, partial: int, pano: int) -> str:
    return f"floor_{floor + 1:02d}_partial_room_{partial:02d}_pano_{pano}"


def pano_ids(home: HomeLayout) -> list[list[list[str]]]:
    """ZInD pano ids (image file stems) of every pano, indexed ``[floor][space][pano]``,
    e.g. ``floor_01_partial_room_03_pano_7``."""
    ids: list[list[list[str]]] = []
    for f, (floor, numbering) in enumerate(zip(home.floors, _numbering(home))):
        ids.append([])
        for space, rooms in zip(floor.spaces, numbering):
            names = [""] * space.num_panos
            for partial, numbered in rooms:
                for k, number in numbered:
                    names[k] = _pano_id(f, partial, number)
            ids[-1].append(names)
    return ids


def encode_jpeg(image: np.ndarray, quality: int = JPEG_QUALITY) -> bytes:
    """JPEG bytes of an RGB image ``[H, W, 3]`` uint8 (deterministic for equal input)."""
    buf = io.BytesIO()
    Image.fromarray(image, mode="RGB").save(buf, format="JPEG", quality=quality)
    return buf.getvalue()


def _points(x: np.ndarray) -> list[list[float]]:
    return [[float(a), float(b)] for a, b in np.asarray(x, dtype=np.float64).reshape(-1, 2)]


def _pano_record(
    space: SpaceLayout, k: int, meters_per_coordinate: float, pano_number: int
) -> dict[str, Any]:
    """The layout and transform fields of pano ``k`` of ``space``."""
    x, y, yaw = space.poses[k]
    h = float(space.camera_heights[k])
    pano_T_world = se2_inverse(space.poses[k])

    def local(p: np.ndarray) -> np.ndarray:
        # Pano frame in metres, then ZInD's camera-height units.
        return se2_apply(pano_T_world, p) / h

    doors, windows = [], []
    for o in space.openings:
        triplet = _points(local(o.endpoints(space.walls))) + [[(o.z0 - h) / h, (o.z1 - h) / h]]
        (doors if o.kind == "door" else windows).extend(triplet)
    walls_ccw = _points(local(space.walls))
    walls_cw = walls_ccw[::-1]
    complete = {
        "vertices": walls_cw,
        "doors": doors,
        "windows": windows,
        "openings": [],
        "internal": [_points(local(o)) for o in space.occluders],
    }
    return {
        "camera_height": 1.0,
        "ceiling_height": float(space.ceiling_height) / h,
        "floor_plan_transformation": {
            "translation": [float(x) / meters_per_coordinate, float(y) / meters_per_coordinate],
            "rotation": float(np.degrees(yaw)) + 360.0 * (pano_number % 3 - 1),
            "scale": h / meters_per_coordinate,
        },
        "is_ceiling_flat": True,
        "is_inside": True,
        "label": space.label,
        "layout_raw": {"vertices": walls_ccw, "doors": doors, "windows": windows, "openings": []},
        "layout_complete": complete,
        "layout_visible": {k2: v for k2, v in complete.items() if k2 != "internal"},
    }


def tour_json(home: HomeLayout, checksums: Mapping[str, str]) -> dict[str, Any]:
    """ZInD's ``zind_data.json`` content for ``home``.

    Args:
        home: the metric ground truth.
        checksums: md5 hex digest of each pano's JPEG file, by pano id (:func:`pano_ids`).
    """
    merger: dict[str, Any] = {}
    redraw: dict[str, Any] = {}
    scales: dict[str, float] = {}
    room = 0
    for f, (floor, numbering) in enumerate(zip(home.floors, _numbering(home))):
        floor_key = f"floor_{f + 1:02d}"
        m = floor.meters_per_coordinate
        scales[floor_key] = m
        merger[floor_key] = {}
        redraw[floor_key] = {}
        for space, rooms in zip(floor.spaces, numbering):
            room += 1
            complete: dict[str, Any] = {}
            for partial, numbered in rooms:
                records: dict[str, Any] = {}
                for rank, (k, number) in enumerate(numbered):
                    pano_id = _pano_id(f, partial, number)
                    record = _pano_record(space, k, m, number)
                    record.update(
                        {
                            "image_path": f"panos/{pano_id}.jpg",
                            "checksum": checksums[pano_id],
                            "floor_number": f + 1,
                            "is_primary": rank == 0,
                        }
                    )
                    records[f"pano_{number}"] = record
                complete[f"partial_room_{partial:02d}"] = records
            merger[floor_key][f"complete_room_{room:02d}"] = complete
            closed = np.concatenate([space.walls, space.walls[:1]]) / m
            ends = {
                kind: [_points(o.endpoints(space.walls) / m) for o in space.openings if o.kind == kind]
                for kind in ("door", "window")
            }
            redraw[floor_key][f"room_{room:02d}"] = {
                "vertices": _points(closed),
                "doors": ends["door"],
                "windows": ends["window"],
            }
    identity = {"translation": [0.0, 0.0], "rotation": 0.0, "scale": 1.0}
    return {
        "scale_meters_per_coordinate": scales,
        "merger": merger,
        "redraw": redraw,
        "floorplan_to_redraw_transformation": {k: dict(identity) for k in scales},
    }


def write_tour(
    root: str | Path,
    tour_id: str,
    home: HomeLayout,
    jpegs: Mapping[str, bytes],
    overwrite: bool = False,
) -> Path:
    """Write one tour atomically as ``root/tour_id`` and return that folder.

    Args:
        root: dataset folder (created if missing).
        tour_id: folder name, digits (``"0007"``).
        home: the metric ground truth.
        jpegs: JPEG bytes of every pano by pano id (:func:`pano_ids`, :func:`encode_jpeg`).
        overwrite: replace an existing ``root/tour_id`` (default: ``False``).

    Raises:
        FileExistsError: ``root/tour_id`` exists and ``overwrite`` is False.
        KeyError: a pano of ``home`` has no image in ``jpegs``.
    """
    root = Path(root)
    final = root / tour_id
    if final.exists() and not overwrite:
        raise FileExistsError(f"{final} exists (pass overwrite=True to replace it)")
    tmp = root / f"{TMP_PREFIX}{tour_id}"
    if tmp.exists():
        shutil.rmtree(tmp)
    (tmp / "panos").mkdir(parents=True)
    checksums = {}
    for pano_id in (p for floor in pano_ids(home) for space in floor for p in space):
        data = jpegs[pano_id]
        (tmp / "panos" / f"{pano_id}.jpg").write_bytes(data)
        checksums[pano_id] = hashlib.md5(data).hexdigest()
    with (tmp / "zind_data.json").open("w", encoding="utf-8") as fh:
        json.dump(tour_json(home, checksums), fh, indent=1)
    sync_tree(tmp)
    return replace_dir(tmp, final)


def write_json_atomic(path: str | Path, value: Any) -> None:
    """Write ``value`` as JSON to ``path`` atomically (:func:`graph_covis_pyg.io.atomic_write_json`)."""
    atomic_write_json(path, value, indent=1)
