r"""Procedural unfurnished homes: open spaces, occluders, doors, windows and camera poses.

Everything here is metric ground truth in the floor's world frame (metres, radians; frames as
in :mod:`graph_covis_pyg.geometry.frames`). :mod:`.writer` turns it into ZInD's units.

A *space* (one ZInD complete room) is a rectangle, an L, a T or a U, some of them with chamfered
corners (two 135° corners each, so not every space is Manhattan), 3–10 m across, with a
ceiling 2.4–3.0 m high. Some spaces get a full-height occluder inside (a pillar or a kitchen-wall
block): full height so that the image and the dense labels (:mod:`graph_covis_pyg.geometry.labels`), which treat ``internal`` polygons as
occluding the floor-wall boundary, agree. Most spaces hold 3–8 panoramas at random positions
(at least :data:`WALL_CLEARANCE` from every wall and occluder) with random yaw and camera heights
of 1.3–1.7 m; a few hold only 1 or 2. Cameras in different arms of an L, T or U, or on both sides
of an occluder, see only part of each other's walls: partially co-visible groups arise
naturally. Spaces of one floor are separate complete rooms placed apart.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..geometry.frames import rot2, se2_apply, wrap_angle

#: Minimum distance (metres) of a camera from every wall and occluder.
WALL_CLEARANCE = 0.4
#: Minimum distance (metres) between two cameras of one space.
CAMERA_SPACING = 0.7
#: Camera height range (metres).
CAMERA_HEIGHT_RANGE = (1.3, 1.7)
#: Ceiling height range (metres).
CEILING_HEIGHT_RANGE = (2.4, 3.0)
#: Range of ZInD's ``scale_meters_per_coordinate`` drawn per floor.
METERS_PER_COORDINATE_RANGE = (2.0, 5.0)

_LABELS = ("living room", "kitchen", "dining room", "open space", "bedroom", "office", "bonus room")
# How often a space gets a given kind of occluder.
_P_PILLAR = 0.2
_P_BLOCK = 0.3
# How often a space is small (1 or 2 panoramas).
_P_FEW_PANOS = 0.12
# How often a convex corner of a space is chamfered (135° corners).
_P_CHAMFER_SPACE = 0.35


@dataclass
class WallOpening:
    """A door or window: a rectangle on one wall segment.

    Attributes:
        kind: ``"door"`` or ``"window"``.
        segment: index ``k`` of the wall segment ``walls[k] -> walls[k + 1]``.
        s0, s1: start and end along that segment (metres from ``walls[k]``, ``s0 < s1``).
        z0, z1: bottom and top (metres above the floor).
    """

    kind: str
    segment: int
    s0: float
    s1: float
    z0: float
    z1: float

    def endpoints(self, walls: np.ndarray) -> np.ndarray:
        """``[2, 2]`` world end points (metres) of the opening on ``walls [M, 2]``."""
        p = walls[self.segment]
        q = walls[(self.segment + 1) % len(walls)]
        e = (q - p) / np.linalg.norm(q - p)
        return np.stack([p + self.s0 * e, p + self.s1 * e])


@dataclass
class SpaceLayout:
    """One space (a ZInD complete room) with its cameras.

    Attributes:
        walls: ``[M, 2]`` counter-clockwise wall polygon, metres, world frame.
        occluders: full-height internal polygons ``[K, 2]`` (counter-clockwise, metres, world).
        openings: doors and windows on the walls.
        ceiling_height: metres.
        poses: ``[N, 3]`` ``world_T_pano`` = (x, y, yaw), metres / radians in ``(-pi, pi]``.
        camera_heights: ``[N]`` metres.
        partial_rooms: the pano indices of each ZInD partial room (a partition of ``range(N)``;
            the first pano of each is its primary).
        label: a ZInD room label (``"kitchen"``).
        shape: ``"rect"``, ``"L"``, ``"T"`` or ``"U"``, ``"+chamfer"`` when not Manhattan.
    """

    walls: np.ndarray
    occluders: list[np.ndarray]
    openings: list[WallOpening]
    ceiling_height: float
    poses: np.ndarray
    camera_heights: np.ndarray
    partial_rooms: list[list[int]]
    label: str
    shape: str

    @property
    def num_panos(self) -> int:
        return len(self.poses)


@dataclass
class FloorLayout:
    """One floor: its spaces and ZInD's ``scale_meters_per_coordinate`` for it."""

    spaces: list[SpaceLayout]
    meters_per_coordinate: float


@dataclass
class HomeLayout:
    """A home: one or more floors."""

    floors: list[FloorLayout] = field(default_factory=list)

    def spaces(self) -> list[SpaceLayout]:
        """All spaces, floor by floor."""
        return [s for f in self.floors for s in f.spaces]


# ----------------------------------------------------------------------------
# Polygon helpers (metres)
# ----------------------------------------------------------------------------
def signed_area(poly: np.ndarray) -> float:
    """Signed area (m², > 0 for counter-clockwise) of polygon ``[M, 2]``."""
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def points_in_polygon(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Crossing-number test, ``[P]`` bool, for points ``[P, 2]`` and polygon ``[M, 2]``."""
    a = poly[None, :, :]
    b = np.roll(poly, -1, axis=0)[None, :, :]
    p = points[:, None, :]
    straddles = (a[..., 1] > p[..., 1]) != (b[..., 1] > p[..., 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        slope = (b[..., 0] - a[..., 0]) / (b[..., 1] - a[..., 1])
        x_cross = a[..., 0] + (p[..., 1] - a[..., 1]) * slope
    return np.count_nonzero(straddles & (p[..., 0] < x_cross), axis=1) % 2 == 1


def distance_to_polygon(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Distance ``[P]`` (metres) from points ``[P, 2]`` to the edges of polygon ``[M, 2]``."""
    a = poly[None]
    e = np.roll(poly, -1, axis=0)[None] - a
    ap = points[:, None] - a
    t = np.clip(np.sum(ap * e, -1) / np.sum(e * e, -1), 0.0, 1.0)
    return np.linalg.norm(ap - t[..., None] * e, axis=-1).min(axis=1)


def _ccw(poly: np.ndarray) -> np.ndarray:
    return poly if signed_area(poly) > 0 else poly[::-1].copy()


# ----------------------------------------------------------------------------
# Shapes (axis-aligned, metres, min corner at the origin)
# ----------------------------------------------------------------------------
def _rect(rng: np.random.Generator) -> np.ndarray:
    w, h = rng.uniform(3.0, 10.0), rng.uniform(3.0, 8.0)
    return np.array([[0, 0], [w, 0], [w, h], [0, h]], dtype=np.float64)


def _l_shape(rng: np.random.Generator) -> np.ndarray:
    # Long arms of 2-3.5 m width: seen from both arms an L is only partly co-visible.
    w, h = rng.uniform(6.0, 11.0), rng.uniform(5.0, 10.0)
    arm_x, arm_y = rng.uniform(2.0, 3.5), rng.uniform(2.0, 3.5)  # widths of bottom / left arm
    cw, ch = w - arm_y, h - arm_x  # the cut-out corner
    return np.array(
        [[0, 0], [w, 0], [w, h - ch], [w - cw, h - ch], [w - cw, h], [0, h]], dtype=np.float64
    )


def _t_shape(rng: np.random.Generator) -> np.ndarray:
    w = rng.uniform(7.0, 11.0)
    bar = rng.uniform(2.2, 3.5)
    stem_w = rng.uniform(2.2, 3.5)
    stem_h = rng.uniform(3.0, 6.0)
    x0 = rng.uniform(1.5, w - stem_w - 1.5)
    x1 = x0 + stem_w
    top = stem_h + bar
    return np.array(
        [[x0, 0], [x1, 0], [x1, stem_h], [w, stem_h], [w, top], [0, top], [0, stem_h], [x0, stem_h]],
        dtype=np.float64,
    )


def _u_shape(rng: np.random.Generator) -> np.ndarray:
    w, h = rng.uniform(7.0, 11.0), rng.uniform(5.0, 9.0)
    left, right = rng.uniform(2.2, 3.5), rng.uniform(2.2, 3.5)  # arm widths
    nx0, nx1 = left, w - right
    nd = rng.uniform(2.5, h - 2.2)
    return np.array(
        [[0, 0], [w, 0], [w, h], [nx1, h], [nx1, h - nd], [nx0, h - nd], [nx0, h], [0, h]], dtype=np.float64
    )


_SHAPES = {"rect": _rect, "L": _l_shape, "T": _t_shape, "U": _u_shape}
_SHAPE_WEIGHTS = {"rect": 0.3, "L": 0.3, "T": 0.15, "U": 0.25}


def _chamfer(poly: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, bool]:
    """Cut 1–2 convex corners of CCW ``poly`` at 45°, making two 135° corners each."""
    m = len(poly)
    prev, nxt = np.roll(poly, 1, axis=0), np.roll(poly, -1, axis=0)
    din, dout = poly - prev, nxt - poly
    convex = (din[:, 0] * dout[:, 1] - din[:, 1] * dout[:, 0]) > 0
    lin, lout = np.linalg.norm(din, axis=1), np.linalg.norm(dout, axis=1)
    # Keep the cut well inside both edges so that neighbouring chamfers never meet.
    ok = np.flatnonzero(convex & (np.minimum(lin, lout) > 2.4))
    if len(ok) == 0:
        return poly, False
    picks = set(rng.choice(ok, size=min(len(ok), int(rng.integers(1, 3))), replace=False).tolist())
    out = []
    for k in range(m):
        if k in picks:
            c = rng.uniform(0.6, min(1.5, 0.3 * min(lin[k], lout[k])))
            out.append(poly[k] - c * din[k] / lin[k])
            out.append(poly[k] + c * dout[k] / lout[k])
        else:
            out.append(poly[k])
    return np.array(out), True


# ----------------------------------------------------------------------------
# Occluders, openings, cameras
# ----------------------------------------------------------------------------
def _place_occluder(walls: np.ndarray, rng: np.random.Generator, kind: str) -> np.ndarray | None:
    """A full-height axis-aligned pillar or kitchen-wall block well inside ``walls``."""
    lo, hi = walls.min(0), walls.max(0)
    for _ in range(50):
        if kind == "pillar":
            half = np.full(2, rng.uniform(0.125, 0.25))
        else:
            half = np.array([rng.uniform(0.15, 0.3), rng.uniform(0.6, 1.5)])
            if rng.random() < 0.5:
                half = half[::-1]
        centre = rng.uniform(lo, hi)
        box = centre + half * np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]])
        # 1 m of clearance keeps a walkable gap (and room for cameras) all around it.
        if not points_in_polygon(box, walls).all() or distance_to_polygon(box, walls).min() < 1.0:
            continue
        inside = np.all((walls > box.min(0) - 1.0) & (walls < box.max(0) + 1.0), axis=1)
        if inside.any():  # a reflex wall corner pokes into the block's clearance
            continue
        return box
    return None


def _place_openings(
    walls: np.ndarray, ceiling: float, rng: np.random.Generator
) -> list[WallOpening]:
    """Doors (from the floor) and windows on walls long enough for them; at least one door."""
    openings: list[WallOpening] = []
    lengths = np.linalg.norm(np.roll(walls, -1, axis=0) - walls, axis=1)
    for k, length in enumerate(lengths):
        cursor = 0.25
        for _ in range(3):
            roll = rng.random()
            kind = "door" if roll < 0.3 else "window" if roll < 0.7 else None
            width = rng.uniform(0.8, 1.0) if kind == "door" else rng.uniform(0.7, 1.6)
            gap = rng.uniform(0.1, 1.5)
            if kind is None or cursor + gap + width > length - 0.25:
                cursor += gap
                continue
            s0 = cursor + gap
            if kind == "door":
                z0, z1 = 0.0, rng.uniform(2.0, min(2.2, ceiling - 0.2))
            else:
                z0 = rng.uniform(0.6, 1.0)
                z1 = rng.uniform(max(z0 + 0.6, 1.8), ceiling - 0.2)
            openings.append(WallOpening(kind, k, s0, s0 + width, z0, z1))
            cursor = s0 + width
    if not any(o.kind == "door" for o in openings):
        k = int(np.argmax(lengths))
        taken = [(o.s0, o.s1) for o in openings if o.segment == k]
        width = 0.9
        for s0 in np.arange(0.25, lengths[k] - width - 0.25, 0.1):
            if all(s0 + width < a - 0.05 or s0 > b + 0.05 for a, b in taken):
                openings.append(WallOpening("door", k, float(s0), float(s0) + width, 0.0, 2.0))
                break
    return openings


def _place_cameras(
    walls: np.ndarray, occluders: list[np.ndarray], count: int, rng: np.random.Generator
) -> np.ndarray:
    """Up to ``count`` camera positions ``[N, 2]`` inside the walls, outside the occluders."""
    lo, hi = walls.min(0), walls.max(0)
    placed: list[np.ndarray] = []
    for _ in range(20):
        cand = rng.uniform(lo, hi, size=(128, 2))
        ok = points_in_polygon(cand, walls) & (distance_to_polygon(cand, walls) >= WALL_CLEARANCE)
        for occ in occluders:
            ok &= ~points_in_polygon(cand, occ) & (distance_to_polygon(cand, occ) >= WALL_CLEARANCE)
        for p in cand[ok]:
            if all(np.linalg.norm(p - q) >= CAMERA_SPACING for q in placed):
                placed.append(p)
                if len(placed) == count:
                    return np.array(placed)
    if not placed:
        raise RuntimeError("could not place a single camera in a space (bug in the shape ranges)")
    return np.array(placed)


def _partial_rooms(n: int, rng: np.random.Generator) -> list[list[int]]:
    """Split panos ``0..n-1`` into ZInD partial rooms of 1–3 consecutive panos."""
    rooms, start = [], 0
    while start < n:
        size = int(rng.integers(1, 4))
        rooms.append(list(range(start, min(n, start + size))))
        start += size
    return rooms


def sample_space(rng: np.random.Generator) -> SpaceLayout:
    """One space in its own axis-aligned frame (min corner at the origin), metres."""
    names = list(_SHAPE_WEIGHTS)
    shape = str(rng.choice(names, p=np.array([_SHAPE_WEIGHTS[n] for n in names])))
    walls = _ccw(_SHAPES[shape](rng))
    if rng.random() < _P_CHAMFER_SPACE:
        walls, chamfered = _chamfer(walls, rng)
        shape += "+chamfer" if chamfered else ""
    ceiling = rng.uniform(*CEILING_HEIGHT_RANGE)

    occluders = []
    roll = rng.random()
    kind = "pillar" if roll < _P_PILLAR else "block" if roll < _P_PILLAR + _P_BLOCK else None
    if kind is not None:
        box = _place_occluder(walls, rng, kind)
        if box is not None:
            occluders.append(box)

    # Open spaces with arms hold more panoramas, as in ZInD.
    low = 3 if shape.startswith("rect") else 4
    count = int(rng.integers(1, 3)) if rng.random() < _P_FEW_PANOS else int(rng.integers(low, 9))
    xy = _place_cameras(walls, occluders, count, rng)
    yaw = rng.uniform(-np.pi, np.pi, size=len(xy))
    return SpaceLayout(
        walls=walls,
        occluders=occluders,
        openings=_place_openings(walls, ceiling, rng),
        ceiling_height=ceiling,
        poses=np.concatenate([xy, yaw[:, None]], axis=1),
        camera_heights=rng.uniform(*CAMERA_HEIGHT_RANGE, size=len(xy)),
        partial_rooms=_partial_rooms(len(xy), rng),
        label=str(rng.choice(_LABELS)),
        shape=shape,
    )


def transform_space(space: SpaceLayout, world_T_space: np.ndarray) -> SpaceLayout:
    """``space`` moved rigidly by ``world_T_space = (x, y, yaw)`` (metres, radians)."""
    def move(p: np.ndarray) -> np.ndarray:
        return se2_apply(world_T_space, p)

    yaw = wrap_angle(space.poses[:, 2] + world_T_space[2])
    return SpaceLayout(
        walls=move(space.walls),
        occluders=[move(o) for o in space.occluders],
        openings=space.openings,  # defined along wall segments: invariant
        ceiling_height=space.ceiling_height,
        poses=np.concatenate([move(space.poses[:, :2]), yaw[:, None]], axis=1),
        camera_heights=space.camera_heights,
        partial_rooms=space.partial_rooms,
        label=space.label,
        shape=space.shape,
    )


def sample_home(rng: np.random.Generator) -> HomeLayout:
    """A home of 1–4 spaces on one or two floors, each floor in its own random world frame.

    Spaces of one floor share the floor's orientation (like the rooms of a real house) and sit
    side by side, 1–3 m apart, so that no space overlaps another.
    """
    num_spaces = int(rng.choice([1, 2, 3, 4], p=[0.3, 0.35, 0.25, 0.1]))
    num_floors = 2 if num_spaces >= 2 and rng.random() < 0.2 else 1
    per_floor = np.array_split(np.arange(num_spaces), num_floors)
    floors = []
    for members in per_floor:
        floor_yaw = rng.uniform(-np.pi, np.pi)
        floor_xy = rng.uniform(-20.0, 20.0, size=2)
        x_cursor = 0.0
        spaces = []
        for _ in members:
            local = sample_space(rng)
            offset = np.array([x_cursor, rng.uniform(-2.0, 2.0)])
            x_cursor += float(np.ptp(local.walls[:, 0])) + rng.uniform(1.0, 3.0)
            xy = floor_xy + rot2(floor_yaw) @ offset
            spaces.append(transform_space(local, np.array([xy[0], xy[1], floor_yaw])))
        floors.append(FloorLayout(spaces, float(rng.uniform(*METERS_PER_COORDINATE_RANGE))))
    return HomeLayout(floors)
