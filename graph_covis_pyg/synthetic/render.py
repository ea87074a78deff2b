r"""Ray-cast equirectangular panoramas of unfurnished :class:`~.layouts.SpaceLayout` spaces.

Rendering is vectorised numpy: one horizontal ray per pixel column is cast against every wall
and occluder segment at once (``[W, S]``); the column hits a wall at range ``r``. A row of
elevation ``e`` then sees the wall at height ``z = h + r tan e`` when ``0 <= z <= C`` (camera
height ``h``, ceiling height ``C``), else the floor (``z < 0``: the elevation ray meets the plane
``z = 0`` at horizontal distance ``h / tan(-e)``) or the ceiling (``(C - h) / tan e``). Pixel
centres are sampled once (nearest, no anti-aliasing). Column azimuths and row elevations come
from :mod:`graph_covis_pyg.geometry.frames` and the column rays are cast by the dense labels' own
ray caster (:func:`.columns.cast_columns`, :mod:`graph_covis_pyg.geometry.raycast`), so the image
follows ZInD's conventions and the floor-wall boundary of column ``u`` is at elevation
``atan2(-h, r)`` exactly as in the labels (the tests compare the two).

Textures are anchored in the world so that a wall looks the same from every camera: walls (and
occluder faces) use ``(arc length along their polygon, height z)``, floor and ceiling the world
``(x, y)``. Each wall segment draws its own base colour and pattern (plain, stripes, brick,
wood panelling, wainscot) plus non-periodic low-frequency variation (sums of sinusoids) and
hashed fine noise, so correspondences are unambiguous; baseboards (0.08–0.12 m), door and window
trim have one colour per home. Each panorama gets its own exposure, white balance, gamma and
sensor noise, so colour constancy across views is approximate, as in real captures.

This is the default ``"basic"`` style (:data:`RENDER_STYLES`); the opt-in ``"real"`` style
(:func:`.shading.render_real_panorama`: :mod:`.materials`, :mod:`.shading`, :mod:`.photo`) casts
the same rays and looks closer to real captures.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .columns import (
    DOOR,
    OCCLUDER_ARC_OFFSET,
    cast_columns,
    column_openings,
    opening_arrays,
    row_tangents,
    wall_heights,
)
from .layouts import SpaceLayout, points_in_polygon
from .texture import frac, hash01, hsv, stable_sin

#: Pixel classes of :func:`render_classes`.
FLOOR, WALL, CEILING = 0, 1, 2

# Patterns of wall segments.
_PLAIN, _STRIPES, _BRICK, _PANELS, _WAINSCOT = range(5)
# Floors.
_PLANKS, _TILES, _CARPET = range(3)


# ----------------------------------------------------------------------------
# Scene description
# ----------------------------------------------------------------------------
@dataclass
class HomeStyle:
    """Colours shared by all spaces of a home (RGB in ``[0, 1]``)."""

    trim: np.ndarray  # [3] baseboards, door and window frames
    door: np.ndarray  # [3]
    baseboard_height: float  # metres


@dataclass
class RenderScene:
    """Geometry and textures of one space, ready for rendering (metres, world frame).

    Segment arrays have one row per wall segment followed by the occluders' faces.
    """

    seg_p: np.ndarray  # [S, 2] segment start
    seg_q: np.ndarray  # [S, 2] segment end
    seg_arc0: np.ndarray  # [S] arc coordinate (metres) of the segment start
    wall_base: np.ndarray  # [S, 3] float32
    wall_alt: np.ndarray  # [S, 3] float32, pattern colour
    wall_pattern: np.ndarray  # [S] int
    wall_period: np.ndarray  # [S] metres
    wall_blotch: np.ndarray  # [S, 3, 3]: (cycles/m along a, cycles/m along z, phase) x 3
    wall_blotch_amp: np.ndarray  # [S]
    wall_key: np.ndarray  # [S] uint32 hash key
    op_seg: np.ndarray  # [D] segment of each door / window
    op_a: np.ndarray  # [D, 2] arc coordinates (start, end)
    op_z: np.ndarray  # [D, 2] metres (bottom, top)
    op_kind: np.ndarray  # [D] DOOR or WINDOW
    style: HomeStyle
    floor_kind: int
    floor_base: np.ndarray  # [3]
    floor_alt: np.ndarray  # [3]
    floor_angle: float  # radians: plank / tile direction
    floor_period: float  # metres: plank width or tile size
    floor_key: int
    ceiling_colour: np.ndarray  # [3]
    lights: np.ndarray  # [L, 2] ceiling light centres
    light_radius: float
    ceiling_height: float


def sample_home_style(rng: np.random.Generator) -> HomeStyle:
    """Trim, door colour and baseboard height of one home."""
    if rng.random() < 0.7:  # painted trim, nearly white
        trim = hsv(rng.uniform(0, 1), rng.uniform(0.0, 0.08), rng.uniform(0.88, 0.97))
    else:  # stained wood
        trim = hsv(rng.uniform(0.05, 0.1), rng.uniform(0.4, 0.7), rng.uniform(0.25, 0.45))
    door = hsv(rng.uniform(0.04, 0.12), rng.uniform(0.3, 0.7), rng.uniform(0.3, 0.75))
    if rng.random() < 0.4:
        door = hsv(rng.uniform(0, 1), rng.uniform(0.0, 0.15), rng.uniform(0.75, 0.95))
    return HomeStyle(trim=trim, door=door, baseboard_height=float(rng.uniform(0.08, 0.12)))


def build_scene(space: SpaceLayout, style: HomeStyle, rng: np.random.Generator) -> RenderScene:
    """Sample the textures of ``space`` and pack its geometry for :func:`render_panorama`."""
    parts_p, parts_q, arcs = [], [], []
    for k, poly in enumerate([space.walls] + list(space.occluders)):
        p = np.asarray(poly, dtype=np.float64)
        q = np.roll(p, -1, axis=0)
        lengths = np.linalg.norm(q - p, axis=1)
        offset = 0.0 if k == 0 else OCCLUDER_ARC_OFFSET * k
        parts_p.append(p)
        parts_q.append(q)
        arcs.append(offset + np.concatenate([[0.0], np.cumsum(lengths)[:-1]]))
    seg_p, seg_q, seg_arc0 = np.concatenate(parts_p), np.concatenate(parts_q), np.concatenate(arcs)
    num = len(seg_p)
    num_walls = len(space.walls)

    hue = rng.uniform(0, 1, num)
    # Mostly muted paints, some saturated accent walls.
    accent = rng.random(num) < 0.25
    sat = np.where(accent, rng.uniform(0.35, 0.7, num), rng.uniform(0.05, 0.35, num))
    base = hsv(hue, sat, rng.uniform(0.45, 0.92, num))
    alt_v = np.clip(rng.uniform(0.25, 0.6, num) * np.where(rng.random(num) < 0.5, 1.0, 1.6), 0, 1)
    alt = hsv((hue + rng.uniform(-0.15, 0.15, num)) % 1.0, np.clip(sat * 1.3, 0, 1), alt_v)
    pattern = rng.choice(5, size=num, p=[0.3, 0.2, 0.15, 0.15, 0.2])
    pattern[num_walls:] = rng.choice([_PLAIN, _BRICK, _PANELS], size=num - num_walls)
    blotch = np.stack(
        [
            rng.uniform(0.15, 1.2, (num, 3)),
            rng.uniform(0.0, 0.8, (num, 3)),
            rng.uniform(0, 2 * np.pi, (num, 3)),
        ],
        axis=-1,
    )

    op_seg, op_a, op_z, op_kind = opening_arrays(space, seg_arc0)

    floor_kind = int(rng.choice(3, p=[0.5, 0.3, 0.2]))
    if floor_kind == _PLANKS:
        floor_base = hsv(rng.uniform(0.04, 0.12), rng.uniform(0.35, 0.75), rng.uniform(0.3, 0.75))
        floor_period = rng.uniform(0.12, 0.25)
    elif floor_kind == _TILES:
        floor_base = hsv(rng.uniform(0, 1), rng.uniform(0.0, 0.25), rng.uniform(0.45, 0.9))
        floor_period = rng.uniform(0.3, 0.6)
    else:
        floor_base = hsv(rng.uniform(0, 1), rng.uniform(0.1, 0.45), rng.uniform(0.3, 0.7))
        floor_period = 1.0
    floor_alt = np.clip(floor_base * rng.uniform(0.45, 0.75), 0, 1).astype(np.float32)

    lo, hi = space.walls.min(0), space.walls.max(0)
    cand = rng.uniform(lo, hi, size=(64, 2))
    cand = cand[points_in_polygon(cand, space.walls)]
    lights = cand[: int(rng.integers(1, 4))]

    return RenderScene(
        seg_p=seg_p,
        seg_q=seg_q,
        seg_arc0=seg_arc0,
        wall_base=base,
        wall_alt=alt,
        wall_pattern=pattern.astype(np.int64),
        wall_period=rng.uniform(0.25, 0.8, num),
        wall_blotch=blotch,
        wall_blotch_amp=rng.uniform(0.06, 0.16, num),
        wall_key=rng.integers(0, 2**32, num, dtype=np.uint64).astype(np.uint32),
        op_seg=op_seg,
        op_a=op_a,
        op_z=op_z,
        op_kind=op_kind,
        style=style,
        floor_kind=floor_kind,
        floor_base=floor_base,
        floor_alt=floor_alt,
        floor_angle=float(rng.uniform(0, np.pi)),
        floor_period=float(floor_period),
        floor_key=int(rng.integers(0, 2**31)),
        ceiling_colour=hsv(rng.uniform(0, 1), rng.uniform(0.0, 0.06), rng.uniform(0.8, 0.93)),
        lights=lights,
        light_radius=float(rng.uniform(0.12, 0.25)),
        ceiling_height=float(space.ceiling_height),
    )


# ----------------------------------------------------------------------------
# Pixel classes
# ----------------------------------------------------------------------------
def render_classes(
    scene: RenderScene, pose: np.ndarray, camera_height: float, width: int
) -> np.ndarray:
    """Flat class image ``[W // 2, W]`` uint8: :data:`FLOOR`, :data:`WALL` (walls, occluders,
    doors, windows) or :data:`CEILING`; a debug view of the geometry the renderer uses."""
    r, _, _, _ = cast_columns(scene, np.asarray(pose, dtype=np.float64), width)
    z = wall_heights(r, camera_height, width // 2)
    out = np.full(z.shape, WALL, dtype=np.uint8)
    out[z < 0] = FLOOR
    out[z > scene.ceiling_height] = CEILING
    return out


# ----------------------------------------------------------------------------
# Textures
# ----------------------------------------------------------------------------
def _wall_colour(scene: RenderScene, seg: np.ndarray, a: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Colour ``[N, 3]`` of wall points on segments ``seg [N]`` at ``(a, z) [N]`` (metres)."""
    pattern = scene.wall_pattern[seg]
    period = scene.wall_period[seg].astype(np.float32)
    key = scene.wall_key[seg]
    mix = np.zeros(len(seg), dtype=np.float32)  # 0 = base colour, 1 = pattern colour
    jitter = np.zeros(len(seg), dtype=np.float32)  # per-brick / per-plank brightness

    sel = np.flatnonzero(pattern == _STRIPES)
    if len(sel):
        mix[sel] = frac(a[sel] / period[sel]) < 0.35
    sel = np.flatnonzero(pattern == _BRICK)
    if len(sel):
        bw, bh = period[sel], period[sel] * np.float32(0.35)
        row = np.floor(z[sel] / bh)
        shifted = a[sel] / bw + np.float32(0.5) * (row % 2)
        mortar = (frac(z[sel] / bh) < 0.1) | (frac(shifted) < 0.05)
        mix[sel] = mortar
        jitter[sel] = 0.16 * (hash01(np.floor(shifted), row, key[sel]) - 0.5)
    sel = np.flatnonzero(pattern == _PANELS)
    if len(sel):
        pw = period[sel] * np.float32(0.5)
        plank = np.floor(a[sel] / pw)
        mix[sel] = frac(a[sel] / pw) < 0.06
        grain = stable_sin(np.float32(2 * np.pi) * (z[sel] * 2.5 + 0.4 * stable_sin(a[sel] * 9.0)))
        jitter[sel] = 0.2 * (hash01(plank, plank, key[sel]) - 0.5) + 0.05 * grain
    sel = np.flatnonzero(pattern == _WAINSCOT)
    if len(sel):
        top = np.float32(0.8) + period[sel] * 0.4
        zs, ps = z[sel], frac(a[sel] / (period[sel] * 1.5))
        below = zs < top
        rail = np.abs(zs - top) < 0.03
        groove = below & ((ps < 0.04) | (np.abs(zs - top + 0.12) < 0.015))
        mix[sel] = (below & ~groove) * np.float32(0.6) + rail + groove * np.float32(0.3)
        mix[sel] = np.minimum(mix[sel], 1)

    base = scene.wall_base[seg]
    colour = base + mix[:, None] * (scene.wall_alt[seg] - base)
    # Non-periodic low-frequency variation makes every stretch of wall unique.
    f = scene.wall_blotch[seg]  # [N, 3, 3]
    phase = np.float32(2 * np.pi) * (a[:, None] * f[..., 0] + z[:, None] * f[..., 1]) + f[..., 2]
    amp = (scene.wall_blotch_amp[seg] / 3).astype(np.float32)
    blotch = stable_sin(phase.astype(np.float32)).sum(-1) * amp
    fine = hash01(np.floor(a * 25), np.floor(z * 25), key) - np.float32(0.5)
    gain = 1 + blotch + jitter + np.float32(0.06) * fine
    return colour * gain[:, None]


def _openings(
    scene: RenderScene, colour: np.ndarray, op: np.ndarray, a: np.ndarray, z: np.ndarray
) -> np.ndarray:
    """Paint doors and windows over wall colours ``[N, 3]`` in place.

    Args:
        op: ``[N]`` opening index of each point's column (-1: none), from :func:`_column_openings`.
        a, z: ``[N]`` arc coordinate and height (metres).

    Returns:
        ``[N]`` bool, the point is on a door (no baseboard there).
    """
    is_door = np.zeros(len(op), dtype=bool)
    cand = np.flatnonzero(op >= 0)
    k = op[cand]
    hit = cand[(z[cand] >= scene.op_z[k, 0]) & (z[cand] <= scene.op_z[k, 1])]
    if len(hit) == 0:
        return is_door
    k = op[hit]
    a_loc = (a[hit] - scene.op_a[k, 0]).astype(np.float32)
    w = (scene.op_a[k, 1] - scene.op_a[k, 0]).astype(np.float32)
    z_loc = (z[hit] - scene.op_z[k, 0]).astype(np.float32)
    hgt = (scene.op_z[k, 1] - scene.op_z[k, 0]).astype(np.float32)
    door = scene.op_kind[k] == DOOR
    frame = (a_loc < 0.06) | (w - a_loc < 0.06) | (hgt - z_loc < 0.06) | (~door & (z_loc < 0.06))
    trim = scene.style.trim
    # Doors: two recessed panels and a knob.
    panel_edge = (
        (np.abs(a_loc - 0.17) < 0.015)
        | (np.abs(w - a_loc - 0.17) < 0.015)
        | (np.abs(z_loc - hgt * 0.5) < 0.015)
        | (np.abs(hgt - z_loc - 0.2) < 0.015)
        | (np.abs(z_loc - 0.2) < 0.015)
    )
    knob = (a_loc - (w - 0.12)) ** 2 + (z_loc - 1.0) ** 2 < 0.035**2
    door_col = scene.style.door * np.where(panel_edge, 0.75, 1.0)[:, None].astype(np.float32)
    door_col[knob] = (0.8, 0.75, 0.55)
    # Windows: bright sky with a muntin cross.
    muntin = (np.abs(a_loc - w / 2) < 0.02) | (np.abs(z_loc - hgt / 2) < 0.02)
    t = (z_loc / hgt)[:, None]
    sky = np.float32([0.78, 0.86, 0.97]) * (0.9 + 0.1 * t) + np.float32([0.1, 0.08, 0.0]) * (1 - t)
    sky = sky.astype(np.float32)
    win_col = np.where(muntin[:, None], trim[None], sky)
    painted = np.where(door[:, None], door_col, win_col)
    colour[hit] = np.where(frame[:, None], trim[None], painted)
    is_door[hit] = door
    return is_door


def _floor_colour(scene: RenderScene, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Floor colour ``[N, 3]`` at world points ``(x, y) [N]`` (metres)."""
    c, s = np.float32(np.cos(scene.floor_angle)), np.float32(np.sin(scene.floor_angle))
    u, v = x * c + y * s, -x * s + y * c
    p, key = np.float32(scene.floor_period), scene.floor_key
    base, alt = scene.floor_base, scene.floor_alt
    if scene.floor_kind == _PLANKS:
        row = np.floor(v / p)
        length = np.float32(1.3)
        shifted = u / length + hash01(row, row, key)
        board = np.floor(shifted)
        seam = (frac(v / p) < 0.05) | (frac(shifted) < 0.01)
        grain = stable_sin(np.float32(2 * np.pi) * (v * 14 + stable_sin(u * 3.1 + board) * 0.8))
        gain = 0.82 + 0.36 * hash01(row, board, key + 1) + 0.05 * grain
        colour = base[None] * gain[:, None]
        colour[seam] = alt
    elif scene.floor_kind == _TILES:
        iu, iv = np.floor(u / p), np.floor(v / p)
        grout = (frac(u / p) < 0.03) | (frac(v / p) < 0.03)
        gain = 0.9 + 0.2 * hash01(iu, iv, key)
        colour = base[None] * gain[:, None]
        colour[grout] = alt
    else:
        gain = 1.0 + 0.1 * (hash01(np.floor(u * 40), np.floor(v * 40), key) - 0.5)
        colour = base[None] * gain[:, None]
    low = 0.06 * stable_sin(u * 0.9 + 1.3) * stable_sin(v * 0.7 + 0.4) + 0.04 * stable_sin(u * 0.31 - v * 0.53)
    return colour * (1 + low.astype(np.float32))[:, None]


def _ceiling_colour(scene: RenderScene, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Ceiling colour ``[N, 3]`` at world points ``(x, y) [N]`` (metres)."""
    low = 1 + 0.03 * stable_sin(x * 0.8 + 0.3) * stable_sin(y * 0.6 + 1.1)
    colour = scene.ceiling_colour[None] * low.astype(np.float32)[:, None]
    for centre in scene.lights:
        d2 = (x - centre[0]) ** 2 + (y - centre[1]) ** 2
        colour[d2 < scene.light_radius**2] = (1.0, 0.98, 0.92)
        ring = (d2 >= scene.light_radius**2) & (d2 < (scene.light_radius + 0.03) ** 2)
        colour[ring] = (0.55, 0.55, 0.55)
    return colour


# ----------------------------------------------------------------------------
# Rendering
# ----------------------------------------------------------------------------
def render_linear(
    scene: RenderScene, pose: np.ndarray, camera_height: float, width: int
) -> np.ndarray:
    """Noise-free float image ``[W // 2, W, 3]`` (RGB, about ``[0, 1]``) of ``scene`` seen from
    ``pose = world_T_pano (x, y, yaw)`` (metres, radians) at ``camera_height`` (metres)."""
    if width < 4 or width % 2:
        raise ValueError(f"width must be an even number >= 4, got {width}")
    pose = np.asarray(pose, dtype=np.float64)
    height = width // 2
    r, seg, arc, dirs = cast_columns(scene, pose, width)
    z = wall_heights(r, camera_height, height)
    img = np.empty((height, width, 3), dtype=np.float32)
    tan_e = row_tangents(height)

    floor = z < 0
    ceiling = z > scene.ceiling_height
    rows, cols = np.nonzero(~(floor | ceiling))
    seg_w, a_w, z_w = seg[cols], arc[cols].astype(np.float32), z[rows, cols]
    colour = _wall_colour(scene, seg_w, a_w, z_w)
    is_door = _openings(scene, colour, column_openings(scene, seg, arc)[cols], a_w, z_w)
    baseboard = (z_w < scene.style.baseboard_height) & ~is_door
    colour[baseboard] = scene.style.trim * np.float32(0.92)
    img[rows, cols] = colour

    for mask, plane in ((floor, 0.0), (ceiling, scene.ceiling_height)):
        rows, cols = np.nonzero(mask)
        dist = ((plane - camera_height) / tan_e[rows]).astype(np.float32)  # > 0 on both planes
        x = (pose[0] + dist * dirs[cols, 0]).astype(np.float32)
        y = (pose[1] + dist * dirs[cols, 1]).astype(np.float32)
        shade = _floor_colour if plane == 0.0 else _ceiling_colour
        img[rows, cols] = shade(scene, x, y)
    return img


def render_panorama(
    scene: RenderScene,
    pose: np.ndarray,
    camera_height: float,
    width: int,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """An equirectangular RGB panorama ``[W // 2, W, 3]`` uint8 of ``scene``.

    Args:
        scene: from :func:`build_scene`.
        pose: ``world_T_pano [3]`` = (x, y, yaw), metres / radians; the camera must be inside
            the walls.
        camera_height: metres above the floor.
        width: image width ``W`` in pixels (even); the height is ``W // 2``.
        rng: draws this panorama's exposure, white balance, gamma and noise; ``None`` renders
            without them (the noise-free image of :func:`render_linear`, quantised).
    """
    img = render_linear(scene, pose, camera_height, width)
    if rng is not None:
        # Auto-exposure and white-balance drift of a real capture: a few percent per view.
        gain = rng.uniform(0.88, 1.12) * rng.uniform(0.96, 1.04, size=3).astype(np.float32)
        # the gamma in float64, as _sin: numpy's float32 power differs in the last bit between CPUs
        img = (np.clip(img * gain, 0, 1).astype(np.float64) ** rng.uniform(0.92, 1.08)).astype(np.float32)
        sigma = np.float32(rng.uniform(0.004, 0.015))
        img += rng.standard_normal(img.shape, dtype=np.float32) * sigma
    return (np.clip(img, 0, 1) * 255 + 0.5).astype(np.uint8)


# ----------------------------------------------------------------------------
# Render styles
# ----------------------------------------------------------------------------
#: Render styles: ``"basic"`` (this module: varied wallpapers, the default, whose output is
#: frozen by the shipped weights) and ``"real"`` (:func:`.shading.render_real_panorama`; :mod:`.materials`, :mod:`.shading`,
#: :mod:`.photo`: plain painted walls, real floors, shading, tripod, camera effects; closer to
#: real captures).
RENDER_STYLES = ("basic", "real")


def check_style(style: str) -> str:
    """``style`` if it is one of :data:`RENDER_STYLES`, else :class:`ValueError`."""
    if style not in RENDER_STYLES:
        raise ValueError(f"style must be one of {RENDER_STYLES}, got {style!r}")
    return style
