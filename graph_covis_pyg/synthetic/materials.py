r"""Materials of the ``"real"`` render style: homes painted and floored like real ones.

Real capture tours (ZInD) show mostly plain, light, warm-tinted painted walls (one paint per
home, sometimes an accent wall), white textured ceilings, carpet, wood / vinyl planks or tile
floors, wooden or white baseboards and door frames, overexposed windows, open doorways that
show the next room, and kitchen cabinets whose base the layout polygon follows. This module
samples those materials per home and per space (:class:`RealScene`) and evaluates their albedo
at world points; :mod:`.shading` ray-casts and lights them, :mod:`.photo` develops the image.

Geometry is the layout's: a space's walls and occluders are exactly the segments of the
``"basic"`` style, so the floor-wall boundary in the image is the label of :mod:`graph_covis_pyg.geometry.labels`. Where a wall
segment is a kitchen counter run, the segment is the cabinets' front (as ZInD annotators trace
the floor-wall boundary along the cabinet base); counter top, backsplash and upper cabinets lie
behind it. Open doorways show a simple room beyond the door line; the floor seen through them
continues past the label, as in real tours.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .columns import DOOR, OCCLUDER_ARC_OFFSET, opening_arrays
from .layouts import SpaceLayout, points_in_polygon
from .texture import frac, hash01, hsv, stable_sin

# Floors.
CARPET, PLANKS, TILES = range(3)
#: Height (metres) of kitchen counter tops.
COUNTER_HEIGHT = 0.9
#: Depth (metres) of base cabinets behind the layout polygon.
COUNTER_DEPTH = 0.6
#: Depth (metres) of upper cabinets; their bottom and top heights.
UPPER_DEPTH, UPPER_BOTTOM, UPPER_TOP = 0.33, 1.4, 2.15


@dataclass
class RealHomeStyle:
    """Paints and woodwork shared by the spaces of one home (RGB albedo in ``[0, 1]``)."""

    paint: np.ndarray  # [3] wall paint
    ceiling: np.ndarray  # [3]
    trim: np.ndarray  # [3] baseboards, door and window frames
    door: np.ndarray  # [3] door leaves
    cabinet: np.ndarray  # [3]
    counter: np.ndarray  # [3]
    baseboard_height: float  # metres
    frame_width: float  # metres
    carpet: np.ndarray  # [3] the home's carpet (bedrooms)
    wood: np.ndarray  # [3] the home's plank floor


@dataclass
class RealScene:
    """Geometry, materials and lights of one space for the ``"real"`` style (metres, world).

    Segment arrays have one row per wall segment followed by the occluders' faces.
    """

    seg_p: np.ndarray  # [S, 2]
    seg_q: np.ndarray  # [S, 2]
    seg_arc0: np.ndarray  # [S] arc coordinate of the start
    seg_len: np.ndarray  # [S] metres
    seg_normal: np.ndarray  # [S, 2] unit normal facing the room
    corner_ao: np.ndarray  # [S, 2] bool: the start / end corner is an inside corner (darkened)
    paint: np.ndarray  # [S, 3] float32
    wall_key: np.ndarray  # [S] uint32
    cabinet: np.ndarray  # [S] bool: the segment is a counter run's front
    upper: np.ndarray  # [S] bool: the counter run has upper cabinets
    op_seg: np.ndarray  # [D]
    op_a: np.ndarray  # [D, 2] arc coordinates
    op_z: np.ndarray  # [D, 2] metres
    op_kind: np.ndarray  # [D] DOOR or WINDOW
    op_open: np.ndarray  # [D] bool: an open doorway (shows the room beyond)
    op_depth: np.ndarray  # [D] metres from the door line to the far wall of the room beyond
    op_gain: np.ndarray  # [D] brightness of the room beyond
    op_paint: np.ndarray  # [D, 3] wall paint of the room beyond
    win_centre: np.ndarray  # [K, 3] window centres
    win_normal: np.ndarray  # [K, 2] facing the room
    win_area: np.ndarray  # [K] m^2
    win_radiance: np.ndarray  # [K, 3] linear radiance of the glass
    home: RealHomeStyle
    floor_kind: int
    floor_base: np.ndarray  # [3]
    floor_alt: np.ndarray  # [3] seams / grout
    floor_angle: float
    floor_period: float
    floor_key: int
    lights: np.ndarray  # [L, 2] ceiling fixtures
    light_radius: float
    light_dir: np.ndarray  # [2] dominant horizontal light direction (unit)
    ambient: float
    orient_amp: float  # brightness difference between walls facing towards / away from the light
    window_gain: float
    lamp_gain: float
    sun_window: int  # index into the windows, -1: no sun
    sun_dir: np.ndarray  # [3] unit vector towards the sun
    sun_gain: float
    ceiling_height: float


def sample_real_home_style(rng: np.random.Generator) -> RealHomeStyle:
    """Paint, ceiling, woodwork, cabinets and the home's floors (mostly light warm paints)."""
    if rng.random() < 0.75:  # warm off-whites and beiges
        paint = hsv(rng.uniform(0.07, 0.15), rng.uniform(0.03, 0.16), rng.uniform(0.78, 0.93))
    else:  # light greys, cool tints
        paint = hsv(rng.uniform(0, 1), rng.uniform(0.0, 0.08), rng.uniform(0.7, 0.92))
    ceiling = hsv(rng.uniform(0.06, 0.15), rng.uniform(0.0, 0.05), rng.uniform(0.85, 0.95))
    wood_trim = hsv(rng.uniform(0.055, 0.095), rng.uniform(0.5, 0.8), rng.uniform(0.45, 0.78))
    white_trim = hsv(rng.uniform(0.08, 0.14), rng.uniform(0.0, 0.06), rng.uniform(0.86, 0.96))
    trim = wood_trim if rng.random() < 0.5 else white_trim
    door = wood_trim * np.float32(rng.uniform(0.9, 1.05)) if rng.random() < 0.6 else white_trim
    if rng.random() < 0.6:
        cabinet = hsv(rng.uniform(0.05, 0.1), rng.uniform(0.45, 0.8), rng.uniform(0.35, 0.75))
    else:
        cabinet = hsv(rng.uniform(0, 1), rng.uniform(0.0, 0.1), rng.uniform(0.3, 0.95))
    counter = hsv(rng.uniform(0.05, 0.15), rng.uniform(0.0, 0.2), rng.uniform(0.35, 0.9))
    carpet = hsv(rng.uniform(0.05, 0.14), rng.uniform(0.03, 0.25), rng.uniform(0.3, 0.62))
    if rng.random() < 0.6:  # brown wood / laminate
        wood = hsv(rng.uniform(0.05, 0.1), rng.uniform(0.3, 0.7), rng.uniform(0.25, 0.62))
    else:  # grey vinyl planks
        wood = hsv(rng.uniform(0.05, 0.12), rng.uniform(0.03, 0.15), rng.uniform(0.3, 0.6))
    return RealHomeStyle(
        paint=paint, ceiling=ceiling, trim=trim, door=np.clip(door, 0, 1).astype(np.float32),
        cabinet=cabinet, counter=counter, baseboard_height=float(rng.uniform(0.07, 0.14)),
        frame_width=float(rng.uniform(0.05, 0.09)), carpet=carpet, wood=wood,
    )


def _segments(space: SpaceLayout) -> tuple[np.ndarray, ...]:
    """Segment ends, arc starts, lengths, room-facing normals and inside-corner flags."""
    parts_p, parts_q, arcs, normals, corners = [], [], [], [], []
    for k, poly in enumerate([space.walls] + list(space.occluders)):
        p = np.asarray(poly, dtype=np.float64)
        q = np.roll(p, -1, axis=0)
        e = q - p
        lengths = np.linalg.norm(e, axis=1)
        offset = 0.0 if k == 0 else OCCLUDER_ARC_OFFSET * k
        left = np.stack([-e[:, 1], e[:, 0]], 1) / lengths[:, None]
        # Walls are counter-clockwise seen from inside (left normal); occluders from outside.
        normals.append(left if k == 0 else -left)
        if k == 0:  # corner i (segments i-1, i) is an inside corner when the walls turn left
            prev = np.roll(e, 1, axis=0)
            turn = prev[:, 0] * e[:, 1] - prev[:, 1] * e[:, 0] > 0
            corners.append(np.stack([turn, np.roll(turn, -1)], 1))
        else:
            corners.append(np.zeros((len(p), 2), dtype=bool))
        parts_p.append(p)
        parts_q.append(q)
        arcs.append(offset + np.concatenate([[0.0], np.cumsum(lengths)[:-1]]))
    return (np.concatenate(parts_p), np.concatenate(parts_q), np.concatenate(arcs),
            np.linalg.norm(np.concatenate(parts_q) - np.concatenate(parts_p), axis=1),
            np.concatenate(normals), np.concatenate(corners))


def build_real_scene(space: SpaceLayout, home: RealHomeStyle, rng: np.random.Generator) -> RealScene:
    """Sample the materials and lights of ``space`` for :func:`.shading.render_real_linear`."""
    seg_p, seg_q, seg_arc0, seg_len, normal, corner = _segments(space)
    num, num_walls = len(seg_p), len(space.walls)

    paint = np.repeat(home.paint[None], num, 0)
    accent = rng.random(num) < 0.08
    accent[num_walls:] = False
    if accent.any():
        paint[accent] = hsv(rng.uniform(0, 1), rng.uniform(0.1, 0.35), rng.uniform(0.5, 0.85))
    paint = paint * rng.uniform(0.97, 1.03, (num, 1)).astype(np.float32)

    # Kitchen counter runs: walls without doors, windows only above the counter.
    cabinet = np.zeros(num, dtype=bool)
    if space.label == "kitchen" or rng.random() < 0.12:
        blocked = {o.segment for o in space.openings if o.kind == "door" or o.z0 < 1.0}
        cand = [k for k in range(num_walls) if k not in blocked and seg_len[k] >= 1.2]
        rng.shuffle(cand)
        for k in cand[: int(rng.integers(1, 4))]:
            cabinet[k] = True
    upper = cabinet & (rng.random(num) < 0.7) & (space.ceiling_height >= 2.4)
    for o in space.openings:  # no upper cabinets in front of a window
        if o.kind == "window":
            upper[o.segment] = False

    op_seg, op_a, op_z, op_kind_a = opening_arrays(space, seg_arc0)
    win_c, win_n, win_area = [], [], []
    for o in space.openings:
        if o.kind == "window":
            ends = o.endpoints(space.walls)
            win_c.append([*ends.mean(0), 0.5 * (o.z0 + o.z1)])
            win_n.append(normal[o.segment])
            win_area.append((o.s1 - o.s0) * (o.z1 - o.z0))
    d = len(op_seg)
    k_win = len(win_c)
    sky = np.float32([0.85, 0.92, 1.0]) * rng.uniform(0.9, 1.1, (k_win, 3)).astype(np.float32)
    win_radiance = sky * rng.uniform(3.0, 9.0, (k_win, 1)).astype(np.float32)

    roll = rng.random()
    if space.label == "bedroom" and roll < 0.8 or roll < 0.35:
        floor_kind, floor_base = CARPET, home.carpet
    elif roll < 0.85:
        floor_kind, floor_base = PLANKS, home.wood
    else:
        floor_kind = TILES
        floor_base = hsv(rng.uniform(0.05, 0.15), rng.uniform(0.0, 0.2), rng.uniform(0.5, 0.9))
    floor_base = np.asarray(floor_base, dtype=np.float32)
    floor_alt = np.clip(floor_base * rng.uniform(0.5, 0.8), 0, 1).astype(np.float32)
    floor_period = {CARPET: 1.0, PLANKS: rng.uniform(0.12, 0.22), TILES: rng.uniform(0.3, 0.6)}[floor_kind]

    lo, hi = space.walls.min(0), space.walls.max(0)
    cand = rng.uniform(lo, hi, size=(64, 2))
    cand = cand[points_in_polygon(cand, space.walls)]
    lights = cand[: int(rng.integers(0, 3))]

    theta = rng.uniform(0, 2 * np.pi)
    sun_window, sun_dir = -1, np.array([0.0, 0.0, 1.0])
    if k_win and rng.random() < 0.4:
        sun_window = int(rng.integers(0, k_win))
        n = np.asarray(win_n[sun_window])
        ang = np.arctan2(n[1], n[0]) + np.pi + rng.uniform(-0.8, 0.8)  # from outside, inwards
        el = rng.uniform(0.3, 0.9)
        sun_dir = np.array([np.cos(el) * np.cos(ang), np.cos(el) * np.sin(ang), np.sin(el)])

    return RealScene(
        seg_p=seg_p, seg_q=seg_q, seg_arc0=seg_arc0, seg_len=seg_len, seg_normal=normal,
        corner_ao=corner, paint=paint.astype(np.float32),
        wall_key=rng.integers(0, 2**32, num, dtype=np.uint64).astype(np.uint32),
        cabinet=cabinet, upper=upper,
        op_seg=op_seg,
        op_a=op_a,
        op_z=op_z,
        op_kind=op_kind_a,
        op_open=(op_kind_a == DOOR) & (rng.random(d) < 0.7),
        op_depth=rng.uniform(1.0, 5.0, d),
        op_gain=rng.uniform(0.35, 1.4, d).astype(np.float32),
        op_paint=(home.paint[None] * rng.uniform(0.85, 1.1, (d, 1))).astype(np.float32),
        win_centre=np.array(win_c, dtype=np.float64).reshape(-1, 3),
        win_normal=np.array(win_n, dtype=np.float64).reshape(-1, 2),
        win_area=np.array(win_area, dtype=np.float64),
        win_radiance=win_radiance.reshape(-1, 3),
        home=home, floor_kind=floor_kind, floor_base=floor_base, floor_alt=floor_alt,
        floor_angle=float(rng.uniform(0, np.pi)), floor_period=float(floor_period),
        floor_key=int(rng.integers(0, 2**31)), lights=lights,
        light_radius=float(rng.uniform(0.1, 0.2)),
        light_dir=np.array([np.cos(theta), np.sin(theta)]),
        ambient=float(rng.uniform(0.7, 1.0)), orient_amp=float(rng.uniform(0.15, 0.45)),
        window_gain=float(rng.uniform(0.3, 1.0)), lamp_gain=float(rng.uniform(0.0, 0.4)),
        sun_window=sun_window, sun_dir=sun_dir, sun_gain=float(rng.uniform(1.5, 4.0)),
        ceiling_height=float(space.ceiling_height),
    )


# ----------------------------------------------------------------------------
# Albedo of surfaces at world points (float32)
# ----------------------------------------------------------------------------
def wall_albedo(scene: RealScene, seg: np.ndarray, a: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Painted-wall albedo ``[N, 3]`` on segments ``seg [N]`` at arc ``a`` and height ``z``
    (metres): the segment's paint with faint low-frequency unevenness and orange-peel grain."""
    key = scene.wall_key[seg]
    low = np.float32(0.015) * stable_sin(a * np.float32(0.9) + z * np.float32(0.5) + (key % 97).astype(np.float32))
    fine = hash01(np.floor(a * 60), np.floor(z * 60), key) - np.float32(0.5)
    return scene.paint[seg] * (1 + low + np.float32(0.025) * fine)[:, None]


def floor_albedo(scene: RealScene, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Floor albedo ``[N, 3]`` at world points ``(x, y) [N]`` (metres)."""
    c, s = np.float32(np.cos(scene.floor_angle)), np.float32(np.sin(scene.floor_angle))
    u, v = x * c + y * s, -x * s + y * c
    p, key = np.float32(scene.floor_period), scene.floor_key
    base = scene.floor_base
    if scene.floor_kind == PLANKS:
        row = np.floor(v / p)
        shifted = u / np.float32(1.2) + hash01(row, row, key)
        board = np.floor(shifted)
        seam = (frac(v / p) < 0.04) | (frac(shifted) < 0.008)
        grain = stable_sin(np.float32(2 * np.pi) * (v * 11 + stable_sin(u * 2.3 + board) * 0.7))
        gain = 0.85 + 0.3 * hash01(row, board, key + 1) + 0.06 * grain
        colour = base[None] * gain[:, None]
        colour[seam] = scene.floor_alt
    elif scene.floor_kind == TILES:
        iu, iv = np.floor(u / p), np.floor(v / p)
        grout = (frac(u / p) < 0.02) | (frac(v / p) < 0.02)
        gain = 0.93 + 0.14 * hash01(iu, iv, key)
        colour = base[None] * gain[:, None]
        colour[grout] = scene.floor_alt
    else:  # carpet: fine pile noise at two scales
        n1 = hash01(np.floor(u * 70), np.floor(v * 70), key) - np.float32(0.5)
        n2 = hash01(np.floor(u * 12), np.floor(v * 12), key + 7) - np.float32(0.5)
        colour = base[None] * (1 + np.float32(0.12) * n1 + np.float32(0.05) * n2)[:, None]
    low = 0.04 * stable_sin(u * 0.8 + 1.3) * stable_sin(v * 0.6 + 0.4)
    return colour * (1 + low.astype(np.float32))[:, None]


def ceiling_albedo(scene: RealScene, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Textured white ceiling albedo ``[N, 3]`` at world points ``(x, y) [N]`` (metres)."""
    fine = hash01(np.floor(x * 40), np.floor(y * 40), scene.floor_key + 3) - np.float32(0.5)
    return scene.home.ceiling[None] * (1 + np.float32(0.04) * fine)[:, None]


def cabinet_albedo(scene: RealScene, a: np.ndarray, z: np.ndarray, bottom: float) -> np.ndarray:
    """Cabinet front albedo ``[N, 3]`` (doors of 0.5 m with dark gaps, a toe kick and knobs) at arc
    ``a`` and height ``z`` (metres) of a cabinet box starting at ``bottom``."""
    zl = z - np.float32(bottom)
    col = np.repeat(scene.home.cabinet[None], len(a), 0)
    gap = (frac(a / np.float32(0.5)) < 0.03) | (np.abs(zl - 0.62) < 0.012)
    col[gap] *= np.float32(0.45)
    if bottom == 0.0:
        col[zl < 0.1] *= np.float32(0.25)  # toe kick in shadow
    grain = stable_sin(z * np.float32(40) + stable_sin(a * np.float32(3)) * 2)
    return col * (1 + np.float32(0.04) * grain)[:, None]
