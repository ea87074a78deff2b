r"""Ray casting and lighting of the ``"real"`` render style (linear radiance, float32).

The horizontal ray of each column hits the layout's walls and occluders exactly as in
:mod:`.render` (same :func:`~.columns.cast_columns`, the labels' ray caster), so the floor-wall
boundary in the image is the label. Every pixel gets a world point, a normal and an albedo
(:mod:`.materials`), then an irradiance: an ambient term darkened by ambient occlusion near the floor-wall and
ceiling-wall edges and in concave corners, a directional term that gives walls facing different
ways different brightness, Lambertian light from each window (an area light with cosine
fall-off) and from ceiling fixtures, and, in some spaces, a sun patch cast through one window
onto the floor and walls. Windows and lamps are emissive and overexposed. Pixels seen through
an open doorway belong to a simple room beyond (a far wall, its floor and ceiling), lit by one
constant; pixels above a kitchen counter run see the counter top, the backsplash and the upper
cabinets behind the cabinet front that the layout polygon follows. The constants of all of
this are one :class:`ShadingParams` (:data:`DEFAULT_SHADING` unless a caller passes others).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .columns import DOOR, WINDOW, cast_columns, column_openings, row_tangents, wall_heights
from .materials import (
    COUNTER_DEPTH,
    COUNTER_HEIGHT,
    UPPER_BOTTOM,
    UPPER_DEPTH,
    UPPER_TOP,
    RealScene,
    cabinet_albedo,
    ceiling_albedo,
    floor_albedo,
    wall_albedo,
)
from .photo import develop
from .texture import frac


@dataclass(frozen=True)
class ShadingParams:
    """The lighting constants of the ``"real"`` style (distances in metres, colours linear RGB).

    Ambient occlusion darkens a surface by ``1 - strength * exp(-d / width)`` at distance ``d``
    from an edge. The defaults are the values the published ``"real"`` homes were rendered with.

    Attributes:
        min_incidence_cos: floor of ``|cos|`` of a column ray against its wall (keeps the
            distances behind a grazed wall finite).
        floor_ao_strength, floor_ao_width: floor darkening along the floor-wall edge.
        ceiling_ao_strength, ceiling_ao_width: ceiling darkening along the ceiling-wall edge.
        wall_floor_ao_strength, wall_floor_ao_width: wall darkening above the floor.
        wall_ceiling_ao_strength, wall_ceiling_ao_width: wall darkening below the ceiling.
        corner_ao_strength, corner_ao_width: wall darkening in inside corners.
        lamp_radiance: emitted radiance of a ceiling fixture's disc (overexposed).
        lamp_colour: colour of a fixture's light on the surfaces.
        lamp_softening: added to the squared distance (m²) of a fixture's fall-off.
        window_softening: added to the squared distance (m²) of a window's fall-off.
        sun_colour: colour of the sun patch.
        ceiling_shade: factor on the ambient light of ceilings.
        baseboard_shade: factor on the trim colour of baseboards.
        counter_edge, counter_edge_shade: height (m) of the counter top's edge band on the
            cabinet front and the factor on its colour.
        counter_grain, counter_grain_frequency: amplitude and (along the wall, in depth;
            cycles per metre) of the counter top's texture.
        back_wall_ao_under_upper, back_wall_ao: ambient factor of the backsplash below upper
            cabinets and elsewhere behind a counter.
        underside_shade: factor on the cabinet colour of an upper cabinet's underside.
        doorway_max_depth: farthest wall (m) seen through an open doorway.
        doorway_grain, doorway_grain_frequency: amplitude and frequency (cycles per metre of
            height) of the far wall's texture seen through a doorway.
        glass_foliage, glass_foliage_top: colour of the window glass at its bottom and the
            added colour at its top.
        glass_gradient: ``(bottom, added at the top)`` brightness of the glass.
        muntin_half_width: half width (m) of a window's vertical muntin.
        door_panel_inset, door_panel_groove, door_panel_shade: a door leaf's panel outline:
            its inset from the leaf's edges (m), the outline's half width (m) and the factor on
            the door colour there.
        door_knob_inset, door_knob_height, door_knob_radius, door_knob_colour: the knob's
            centre (m from the leaf's latch edge, m above the floor), radius (m) and albedo.
        upper_ceiling_gap: the upper cabinets end this far (m) below the ceiling at most.
    """

    min_incidence_cos: float = 0.05
    floor_ao_strength: float = 0.35
    floor_ao_width: float = 0.25
    ceiling_ao_strength: float = 0.3
    ceiling_ao_width: float = 0.3
    wall_floor_ao_strength: float = 0.25
    wall_floor_ao_width: float = 0.25
    wall_ceiling_ao_strength: float = 0.3
    wall_ceiling_ao_width: float = 0.3
    corner_ao_strength: float = 0.3
    corner_ao_width: float = 0.3
    lamp_radiance: tuple[float, float, float] = (3.0, 2.85, 2.5)
    lamp_colour: tuple[float, float, float] = (1.0, 0.9, 0.75)
    lamp_softening: float = 0.3
    window_softening: float = 0.5
    sun_colour: tuple[float, float, float] = (1.0, 0.93, 0.8)
    ceiling_shade: float = 0.8
    baseboard_shade: float = 0.95
    counter_edge: float = 0.04
    counter_edge_shade: float = 0.85
    counter_grain: float = 0.05
    counter_grain_frequency: tuple[float, float] = (7.3, 3.1)
    back_wall_ao_under_upper: float = 0.6
    back_wall_ao: float = 0.85
    underside_shade: float = 0.5
    doorway_max_depth: float = 8.0
    doorway_grain: float = 0.02
    doorway_grain_frequency: float = 3.0
    glass_foliage: tuple[float, float, float] = (0.55, 0.75, 0.5)
    glass_foliage_top: tuple[float, float, float] = (0.45, 0.25, 0.5)
    glass_gradient: tuple[float, float] = (0.6, 0.4)
    muntin_half_width: float = 0.015
    door_panel_inset: float = 0.15
    door_panel_groove: float = 0.01
    door_panel_shade: float = 0.8
    door_knob_inset: float = 0.1
    door_knob_height: float = 1.0
    door_knob_radius: float = 0.03
    door_knob_colour: tuple[float, float, float] = (0.75, 0.7, 0.5)
    upper_ceiling_gap: float = 0.05


#: The shading of the published ``"real"`` homes.
DEFAULT_SHADING = ShadingParams()


def _exp(x: np.ndarray) -> np.ndarray:
    """``exp`` in float64, returned as float32 (float32 SIMD kernels differ between CPUs)."""
    return np.exp(np.asarray(x, dtype=np.float64)).astype(np.float32)


def _sqrt(x: np.ndarray) -> np.ndarray:
    return np.sqrt(np.asarray(x, dtype=np.float32))


class _Canvas:
    """Per-pixel surface buffers of one panorama."""

    def __init__(self, height: int, width: int) -> None:
        self.albedo = np.zeros((height, width, 3), dtype=np.float32)
        self.point = np.zeros((height, width, 3), dtype=np.float32)
        self.normal = np.zeros((height, width, 3), dtype=np.float32)
        self.ao = np.ones((height, width), dtype=np.float32)
        self.emit = np.zeros((height, width, 3), dtype=np.float32)
        self.unlit = np.zeros((height, width), dtype=np.float32)  # > 0: constant-lit gain

    def surface(self, rows, cols, albedo, x, y, z, normal, ao=None) -> None:
        self.albedo[rows, cols] = albedo
        self.point[rows, cols, 0], self.point[rows, cols, 1], self.point[rows, cols, 2] = x, y, z
        self.normal[rows, cols] = normal
        if ao is not None:
            self.ao[rows, cols] = ao


def _openings_albedo(
    scene: RealScene, k: np.ndarray, a: np.ndarray, z: np.ndarray, sp: ShadingParams
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Doors and windows at points inside opening ``k [N]`` at arc ``a`` and height ``z``.

    Returns:
        ``albedo [N, 3]``, ``emit [N, 3]`` (window glass), ``frame [N]`` bool and
        ``through [N]`` bool (an open doorway: the pixel sees the room beyond).
    """
    home = scene.home
    a_loc = (a - scene.op_a[k, 0]).astype(np.float32)
    w = (scene.op_a[k, 1] - scene.op_a[k, 0]).astype(np.float32)
    z_loc = (z - scene.op_z[k, 0]).astype(np.float32)
    hgt = (scene.op_z[k, 1] - scene.op_z[k, 0]).astype(np.float32)
    fw = np.float32(home.frame_width)
    door = scene.op_kind[k] == DOOR
    frame = (a_loc < fw) | (w - a_loc < fw) | (hgt - z_loc < fw) | (~door & (z_loc < fw))
    albedo = np.repeat(home.door[None], len(k), 0)
    inset, groove = sp.door_panel_inset, sp.door_panel_groove
    panel = (np.abs(a_loc - inset) < groove) | (np.abs(w - a_loc - inset) < groove)
    panel |= (np.abs(z_loc - inset) < groove) | (np.abs(hgt - z_loc - inset) < groove)
    albedo[panel] *= np.float32(sp.door_panel_shade)
    knob = (a_loc - (w - sp.door_knob_inset)) ** 2 + (z_loc - sp.door_knob_height) ** 2 < sp.door_knob_radius**2
    albedo[knob] = sp.door_knob_colour
    emit = np.zeros_like(albedo)
    win = np.flatnonzero(~door & ~frame)
    if len(win):
        # The glass: overexposed sky and foliage, with a muntin or two.
        kw = np.searchsorted(np.flatnonzero(scene.op_kind == WINDOW), k[win])
        t = (z_loc[win] / hgt[win])[:, None]
        foliage = np.float32(sp.glass_foliage) + np.float32(sp.glass_foliage_top) * t
        bottom, top = sp.glass_gradient
        emit[win] = scene.win_radiance[kw] * (np.float32(bottom) + np.float32(top) * t) * foliage
        muntin = np.abs(a_loc[win] - w[win] / 2) < sp.muntin_half_width
        albedo[win] = 0
        albedo[win[muntin]] = home.trim
        emit[win[muntin]] = 0
    albedo[frame] = home.trim
    through = door & ~frame & scene.op_open[k]
    return albedo, emit, frame, through


def render_real_linear(
    scene: RealScene, pose: np.ndarray, camera_height: float, width: int,
    params: ShadingParams = DEFAULT_SHADING,
) -> np.ndarray:
    """Linear radiance ``[W // 2, W, 3]`` float32 (about ``[0, 1]`` for lit white walls; windows
    and lamps above 1) of ``scene`` seen from ``pose = world_T_pano (x, y, yaw)`` (metres,
    radians) at ``camera_height`` (metres), lit with ``params``."""
    sp = params
    if width < 4 or width % 2:
        raise ValueError(f"width must be an even number >= 4, got {width}")
    pose = np.asarray(pose, dtype=np.float64)
    h, ceil = float(camera_height), scene.ceiling_height
    height = width // 2
    r, seg, arc, dirs = cast_columns(scene, pose, width)
    z = wall_heights(r, h, height)
    tan_e = row_tangents(height).astype(np.float32)
    n_seg = scene.seg_normal[seg]  # [W, 2]
    cos_inc = np.maximum(np.abs((dirs * n_seg).sum(1)), sp.min_incidence_cos)  # [W]
    dirs32 = dirs.astype(np.float32)
    px, py = np.float32(pose[0]), np.float32(pose[1])
    cv = _Canvas(height, width)
    up, down = np.float32([0, 0, 1]), np.float32([0, 0, -1])

    def ground(rows, cols, dist):
        return px + dist * dirs32[cols, 0], py + dist * dirs32[cols, 1]

    # Floor and ceiling of this space.
    for mask, plane in ((z < 0, 0.0), (z > ceil, ceil)):
        rows, cols = np.nonzero(mask)
        dist = ((plane - h) / tan_e[rows]).astype(np.float32)
        x, y = ground(rows, cols, dist)
        perp = ((r[cols] - dist) * cos_inc[cols]).astype(np.float32)
        if plane == 0.0:
            ao = 1 - np.float32(sp.floor_ao_strength) * _exp(-perp / sp.floor_ao_width)
            cv.surface(rows, cols, floor_albedo(scene, x, y), x, y, 0.0, up, ao)
        else:
            ao = 1 - np.float32(sp.ceiling_ao_strength) * _exp(-perp / sp.ceiling_ao_width)
            cv.surface(rows, cols, ceiling_albedo(scene, x, y), x, y, ceil, down, ao)
            for centre in scene.lights:
                d2 = (x - centre[0]) ** 2 + (y - centre[1]) ** 2
                lamp = d2 < scene.light_radius**2
                cv.emit[rows[lamp], cols[lamp]] = sp.lamp_radiance
                cv.albedo[rows[lamp], cols[lamp]] = 0

    # Walls and occluders hit by the column rays.
    rows, cols = np.nonzero((z >= 0) & (z <= ceil))
    sw, aw, zw = seg[cols], arc[cols].astype(np.float32), z[rows, cols]
    s_loc = arc[cols] - scene.seg_arc0[sw]
    d_start, d_end = s_loc, scene.seg_len[sw] - s_loc
    ao = ((1 - np.float32(sp.wall_floor_ao_strength) * _exp(-zw / sp.wall_floor_ao_width))
          * (1 - np.float32(sp.wall_ceiling_ao_strength) * _exp(-(ceil - zw) / sp.wall_ceiling_ao_width)))
    for d, flag in ((d_start, scene.corner_ao[sw, 0]), (d_end, scene.corner_ao[sw, 1])):
        ao *= 1 - np.float32(sp.corner_ao_strength) * flag * _exp(-d / sp.corner_ao_width)
    albedo = wall_albedo(scene, sw, aw, zw)
    base = (zw < scene.home.baseboard_height)
    emit = np.zeros_like(albedo)
    through = np.zeros(len(rows), dtype=bool)
    op = column_openings(scene, seg, arc)[cols]
    cab = scene.cabinet[sw]
    cand = np.flatnonzero((op >= 0) & ~cab)
    k = op[cand]
    hit = cand[(zw[cand] >= scene.op_z[k, 0]) & (zw[cand] <= scene.op_z[k, 1])]
    if len(hit):
        alb_o, emit_o, _, thr = _openings_albedo(scene, op[hit], aw[hit], zw[hit], sp)
        albedo[hit], emit[hit], through[hit] = alb_o, emit_o, thr
        base[hit[scene.op_kind[op[hit]] == DOOR]] = False
        base[hit[scene.op_kind[op[hit]] == WINDOW]] = False
    albedo[base & ~cab] = scene.home.trim * np.float32(sp.baseboard_shade)
    if len(scene.op_seg):  # casings: the frame's moulding on the wall around each opening
        fw = scene.home.frame_width
        casing = (sw[:, None] == scene.op_seg[None]) & (arc[cols, None] >= scene.op_a[None, :, 0] - fw)
        casing &= arc[cols, None] <= scene.op_a[None, :, 1] + fw
        casing &= (zw[:, None] <= scene.op_z[None, :, 1] + fw) & (zw[:, None] >= scene.op_z[None, :, 0] - fw)
        casing = casing.any(1) & ~cab
        casing[hit] = False
        albedo[casing] = scene.home.trim
    front = cab & (zw < COUNTER_HEIGHT)
    albedo[front] = cabinet_albedo(scene, aw[front], zw[front], 0.0)
    albedo[front & (zw > COUNTER_HEIGHT - sp.counter_edge)] = scene.home.counter * np.float32(sp.counter_edge_shade)
    x, y = ground(rows, cols, r[cols].astype(np.float32))
    nrm = np.concatenate([n_seg[cols], np.zeros((len(cols), 1))], 1).astype(np.float32)
    cv.surface(rows, cols, albedo, x, y, zw, nrm, ao)
    cv.emit[rows, cols] = emit

    # Open doorways: the far wall, floor and ceiling of the room beyond.
    sel = np.flatnonzero(through)
    if len(sel):
        ro, co, ko = rows[sel], cols[sel], op[sel]
        r2 = (r[co] + np.minimum(scene.op_depth[ko] / cos_inc[co], sp.doorway_max_depth)).astype(np.float32)
        z2 = h + r2 * tan_e[ro]
        alb = (scene.op_paint[ko] * (1 + np.float32(sp.doorway_grain) * frac(z2 * sp.doorway_grain_frequency)[:, None])).astype(np.float32)
        alb[z2 < scene.home.baseboard_height] = scene.home.trim
        fl, ce = z2 < 0, z2 > ceil
        for m, plane, fn in ((fl, 0.0, floor_albedo), (ce, ceil, ceiling_albedo)):
            if m.any():
                dist = ((plane - h) / tan_e[ro[m]]).astype(np.float32)
                xs, ys = ground(ro[m], co[m], dist)
                alb[m] = fn(scene, xs, ys)
        cv.albedo[ro, co] = alb
        cv.unlit[ro, co] = scene.op_gain[ko] * np.float32(scene.ambient)
        cv.emit[ro, co] = 0

    # Kitchen counter runs: what lies behind the cabinet front above the counter.
    sel = np.flatnonzero(cab & (zw >= COUNTER_HEIGHT))
    if len(sel):
        _counter_run(scene, cv, rows[sel], cols[sel], r, seg, arc, dirs32, cos_inc, tan_e, h, px, py, sp)

    return _light(scene, cv, sp)


def _counter_run(scene, cv, ro, co, r, seg, arc, dirs32, cos_inc, tan_e, h, px, py, sp) -> None:
    """Counter top, backsplash, upper cabinets and the ceiling behind a cabinet front."""
    ceil = scene.ceiling_height
    te = tan_e[ro]
    sg = seg[co]
    ru = (r[co] + UPPER_DEPTH / cos_inc[co]).astype(np.float32)
    r2 = (r[co] + COUNTER_DEPTH / cos_inc[co]).astype(np.float32)
    zu, z2 = h + ru * te, h + r2 * te
    top = np.float32(min(UPPER_TOP, ceil - sp.upper_ceiling_gap))
    upper = scene.upper[sg]
    with np.errstate(divide="ignore"):
        d_counter = np.where(te < 0, (h - COUNTER_HEIGHT) / -te, np.inf).astype(np.float32)
    upper_face = upper & (zu >= UPPER_BOTTOM) & (zu <= top)
    counter = (d_counter < r2) & ~upper_face
    underside = upper & ~upper_face & ~counter & (zu < UPPER_BOTTOM) & (z2 >= UPPER_BOTTOM)
    back = ~(upper_face | counter | underside)
    a = arc[co].astype(np.float32)
    n3 = np.concatenate([scene.seg_normal[sg], np.zeros((len(sg), 1))], 1).astype(np.float32)
    ceiling = back & (z2 > ceil)
    back &= ~ceiling
    up, down = np.float32([0, 0, 1]), np.float32([0, 0, -1])

    def place(m, dist, albedo, z, normal, ao=None):
        x = px + dist[m] * dirs32[co[m], 0]
        y = py + dist[m] * dirs32[co[m], 1]
        cv.surface(ro[m], co[m], albedo(x, y) if callable(albedo) else albedo, x, y, z, normal, ao)
        cv.emit[ro[m], co[m]] = 0

    if counter.any():
        f_a, f_d = sp.counter_grain_frequency
        fine = 1 + np.float32(sp.counter_grain) * frac(a[counter] * f_a + d_counter[counter] * f_d)
        place(counter, d_counter, scene.home.counter[None] * fine[:, None], COUNTER_HEIGHT, up)
    if upper_face.any():
        place(upper_face, ru, cabinet_albedo(scene, a[upper_face], zu[upper_face], UPPER_BOTTOM),
              zu[upper_face], n3[upper_face])
    if underside.any():
        with np.errstate(divide="ignore"):
            d_under = ((UPPER_BOTTOM - h) / te).astype(np.float32)
        place(underside, d_under, scene.home.cabinet[None] * np.float32(sp.underside_shade), UPPER_BOTTOM, down)
    if ceiling.any():
        d_ceil = ((ceil - h) / te).astype(np.float32)
        place(ceiling, d_ceil, lambda x, y: ceiling_albedo(scene, x, y), ceil, down)
    if back.any():
        zb = z2[back]
        alb = wall_albedo(scene, sg[back], a[back], zb)
        ao = np.where(upper[back] & (zb < UPPER_BOTTOM), np.float32(sp.back_wall_ao_under_upper), np.float32(sp.back_wall_ao))
        place(back, r2, alb, zb, n3[back], ao.astype(np.float32))
        # Windows above the counter sit in the back wall.
        op = column_openings(scene, seg, arc)[co[back]]
        rb, cb = ro[back], co[back]
        inside = np.flatnonzero((op >= 0) & (zb >= scene.op_z[np.maximum(op, 0), 0])
                                & (zb <= scene.op_z[np.maximum(op, 0), 1]))
        if len(inside):
            alb_o, emit_o, _, _ = _openings_albedo(scene, op[inside], a[back][inside], zb[inside], sp)
            cv.albedo[rb[inside], cb[inside]] = alb_o
            cv.emit[rb[inside], cb[inside]] = emit_o


def _light(scene: RealScene, cv: _Canvas, sp: ShadingParams) -> np.ndarray:
    """Radiance ``[H, W, 3]`` of the canvas under the scene's lights."""
    hgt, wid = cv.ao.shape
    px, py, pz = (cv.point[..., i].reshape(-1) for i in range(3))
    nx, ny, nz = (cv.normal[..., i].reshape(-1) for i in range(3))
    ld = scene.light_dir.astype(np.float32)
    e = cv.ao.reshape(-1) * np.float32(scene.ambient)
    e *= 1 + np.float32(scene.orient_amp) * (nx * ld[0] + ny * ld[1])
    e[nz < -0.5] *= np.float32(sp.ceiling_shade)  # ceilings a bit darker
    irr = np.repeat(e[:, None], 3, 1)
    for k in range(len(scene.win_centre)):
        c = scene.win_centre[k].astype(np.float32)
        wn = scene.win_normal[k].astype(np.float32)
        vx, vy, vz = c[0] - px, c[1] - py, c[2] - pz
        d2 = vx * vx + vy * vy + vz * vz + np.float32(sp.window_softening)
        cos_w = np.maximum(-(vx * wn[0] + vy * wn[1]), 0)
        cos_p = np.maximum(vx * nx + vy * ny + vz * nz, 0)
        g = np.float32(scene.window_gain * scene.win_area[k] / np.pi) * cos_w * cos_p / (d2 * d2)
        irr += g[:, None] * (scene.win_radiance[k] / scene.win_radiance[k].mean())[None]
    for centre in scene.lights:
        vx = np.float32(centre[0]) - px
        vy = np.float32(centre[1]) - py
        vz = np.float32(scene.ceiling_height) - pz
        d2 = vx * vx + vy * vy + vz * vz + np.float32(sp.lamp_softening)
        cos_p = np.maximum(vx * nx + vy * ny + vz * nz, 0) / _sqrt(d2)
        irr += (np.float32(scene.lamp_gain) * cos_p / d2)[:, None] * np.float32(sp.lamp_colour)
    if scene.sun_window >= 0:
        p = cv.point.reshape(-1, 3)
        n = cv.normal.reshape(-1, 3)
        irr += _sun(scene, p, n)[:, None] * np.float32(sp.sun_colour)
    albedo = cv.albedo.reshape(-1, 3)
    rad = albedo * irr
    rad += cv.emit.reshape(-1, 3)
    unlit = cv.unlit.reshape(-1)
    const = np.flatnonzero(unlit > 0)
    rad[const] = albedo[const] * unlit[const, None]
    return rad.reshape(hgt, wid, 3)


def _sun(scene: RealScene, p: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Direct sun irradiance ``[N]`` at points ``p [N, 3]`` with normals ``n``: lit where the ray
    towards the sun leaves the room through the sun's window."""
    k = scene.sun_window
    wins = np.flatnonzero(scene.op_kind == WINDOW)
    o = wins[k]
    c = scene.win_centre[k].astype(np.float32)
    nw = scene.win_normal[k].astype(np.float32)
    s = scene.sun_dir.astype(np.float32)
    toward = -(s[0] * nw[0] + s[1] * nw[1])
    if toward <= 1e-3:
        return np.zeros(len(p), dtype=np.float32)
    # Element-wise products rather than ``@``: BLAS kernels sum in a CPU-dependent order.
    t = ((p[:, 0] - c[0]) * nw[0] + (p[:, 1] - c[1]) * nw[1]) / toward  # >= 0 in front
    hx, hy, hz = p[:, 0] + t * s[0], p[:, 1] + t * s[1], p[:, 2] + t * s[2]
    along = np.abs((hx - c[0]) * -nw[1] + (hy - c[1]) * nw[0])
    half = np.float32(0.5 * (scene.op_a[o, 1] - scene.op_a[o, 0]))
    lit = (t > 0) & (along < half) & (hz > scene.op_z[o, 0]) & (hz < scene.op_z[o, 1])
    cos = n[:, 0] * s[0] + n[:, 1] * s[1] + n[:, 2] * s[2]
    return np.float32(scene.sun_gain) * lit * np.maximum(cos, 0)


def render_real_panorama(
    scene: RealScene,
    pose: np.ndarray,
    camera_height: float,
    width: int,
    rng: np.random.Generator | None = None,
    params: ShadingParams = DEFAULT_SHADING,
) -> np.ndarray:
    """An equirectangular RGB panorama ``[W // 2, W, 3]`` uint8 of a ``"real"``-style scene
    (:class:`~.materials.RealScene` from :func:`~.materials.build_real_scene`); the arguments are
    those of :func:`.render.render_panorama` (``rng`` draws the camera effects of
    :func:`.photo.develop`; ``None`` renders without tripod, blur and noise) and ``params``
    (:class:`ShadingParams`)."""
    return develop(render_real_linear(scene, pose, camera_height, width, params), camera_height, rng)
