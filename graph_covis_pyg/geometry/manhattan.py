r"""Manhattan yaw of an upright panorama from its line segments (numpy + OpenCV's LSD, no learning).

Most indoor walls meet at right angles, so the horizontal edges of a room (floor-wall and
ceiling-wall boundaries, door and window frames, cabinets, tiles) point along two perpendicular
world directions. Their directions in a panorama's own frame give its yaw **modulo 90°**: the
Manhattan alignment step that layout estimators (PanoContext, LayoutNet, HorizonNet) run before
their models, used here for pose.

Per panorama (:func:`manhattan_yaw`):

1. Perspective views: 8 at pitch 0 and 4 at each of pitch ±40°, 90° field of view, 512 pixels
   wide by default (the pixel density of a 2048-wide panorama).
2. OpenCV's line segment detector (LSD) on each view; every segment becomes the unit normal
   ``n [3]`` of its great circle in the panorama's frame (:mod:`.frames`: x, y on the floor,
   z up) and an angular length.
3. Segments whose great circle stays away from the zenith (``|n_z| > sin 10°``) are taken as
   images of horizontal lines, with direction ``d = n × z``; vertical edges are dropped.
4. The peak of ``4 · angle(d)`` weighted by length squared (a circular histogram, then a
   circular mean around the peak), divided by 4: the dominant line direction ``alpha`` modulo
   90°. Long segments (room edges) outweigh the many short ones of textures and furniture.

The answer, :class:`ManhattanYaw`, is ``yaw = -alpha`` wrapped to ``[-45°, 45°)``: the
panorama's yaw in a frame whose axes run along the walls, modulo 90°. For two panoramas of one
Manhattan space, ``yaw_i - yaw_j`` equals their true relative yaw modulo 90°, whatever the world
frame (:func:`snap_yaws` uses that). Chamfered (45°) walls give a second peak 45° away; a room
with few lines or no dominant pair of directions is answered "not Manhattan" (``is_manhattan``
false), never with an error.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from .floor_lines import select_floor_lines
from .frames import pixels_from_bearings, wrap_angle

__all__ = ["RENDER_PARAMS", "ManhattanParams", "ManhattanYaw", "LineSegments", "line_segments", "manhattan_yaw", "snap_yaws",
           "mean_mod90", "wrap_mod90",
           "require_cv2"]

QUARTER = 0.5 * math.pi
#: A second line direction this close (degrees) to 45° from the first is a chamfered wall's
#: (:func:`snap_yaws`).
CHAMFER_TOLERANCE_DEG = 5.0


def require_cv2():
    """Import and return OpenCV (``cv2``), with the install command when it is absent."""
    try:
        import cv2
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("Manhattan yaw needs OpenCV's line segment detector: pip install opencv-python") from exc
    return cv2


@dataclass(frozen=True)
class ManhattanParams:
    """Settings of :func:`manhattan_yaw` (angles in degrees).

    Args:
        view_size: side of each perspective view in pixels; ``None``: ``W / 4`` of the panorama
            (its own pixel density), clipped to ``[128, 512]`` (default: 512, the density of a
            2048-wide panorama, for photographs of any size; :data:`RENDER_PARAMS` for renders).
        fov_deg: field of view of each view (default: 90).
        views: ``(pitch_deg, count)`` rings of views, evenly spaced in azimuth
            (default: 8 at 0°, 4 at +40° and 4 at -40°).
        vertical_deg: a segment whose great circle passes within this angle of the zenith is
            taken as a vertical edge and dropped (default: 10).
        min_length_deg: shortest segment kept, as an angle seen from the camera (default: 3).
        bins: bins of the circular histogram of ``4 · angle(d)`` (default: 360, i.e. 0.25° of
            line direction each).
        smooth_deg: Gaussian smoothing of that histogram, in line-direction degrees
            (default: 1).
        window_deg: half-width around the peak of the circular mean and of the confidence,
            in line-direction degrees (default: 5).
        min_confidence: smallest share of the horizontal lines' weight within ``window_deg``
            of the peak for a Manhattan answer (default: 0.5).
        max_second_ratio: largest height of the second peak over the first for a Manhattan
            answer (default: 0.5; chamfered rooms with many 45° walls exceed it).
        min_support_deg: smallest total angular length of horizontal segments for a Manhattan
            answer (default: 150).
        length_power: each segment weighs its angular length to this power (default: 2).

    The thresholds were set on synthetic homes of both render styles (docs/manhattan.md).
    """

    view_size: int | None = 512
    fov_deg: float = 90.0
    views: tuple[tuple[float, int], ...] = ((0.0, 8), (40.0, 4), (-40.0, 4))
    vertical_deg: float = 10.0
    min_length_deg: float = 3.0
    bins: int = 360
    smooth_deg: float = 1.0
    window_deg: float = 5.0
    min_confidence: float = 0.5
    max_second_ratio: float = 0.5
    min_support_deg: float = 150.0
    length_power: float = 2.0

    def __post_init__(self) -> None:
        checks = {
            "view_size": self.view_size is None or (isinstance(self.view_size, int) and 32 <= self.view_size <= 4096),
            "fov_deg": 10.0 <= self.fov_deg <= 150.0,
            "views": len(self.views) > 0 and all(-90 < p < 90 and int(c) >= 1 for p, c in self.views),
            "vertical_deg": 0.0 <= self.vertical_deg < 90.0,
            "min_length_deg": self.min_length_deg >= 0.0,
            "bins": isinstance(self.bins, int) and self.bins >= 8,
            "smooth_deg": self.smooth_deg >= 0.0,
            "window_deg": 0.0 < self.window_deg < 22.5,
            "min_confidence": 0.0 <= self.min_confidence <= 1.0,
            "max_second_ratio": 0.0 <= self.max_second_ratio <= 1.0,
            "min_support_deg": self.min_support_deg >= 0.0,
            "length_power": 0.0 <= self.length_power <= 4.0,
        }
        bad = [name for name, ok in checks.items() if not ok]
        if bad:
            raise ValueError(f"ManhattanParams: out-of-range field(s) {', '.join(bad)} in {self}")

    def size_for(self, width: int) -> int:
        """View side in pixels for a panorama ``width`` pixels wide."""
        if self.view_size is not None:
            return int(self.view_size)
        return int(min(512, max(128, width // 4)))


#: Settings for rendered panoramas (the synthetic homes): views at the panorama's own pixel
#: density. A render's edges are sharp, so upsampled views add nothing but cost; a photograph's
#: edges are blurred, and the upsampled views of the default suit them better (docs/manhattan.md,
#: "Resolution").
RENDER_PARAMS = ManhattanParams(view_size=None)


@dataclass(frozen=True)
class LineSegments:
    """Line segments of one panorama, in its frame (:mod:`.frames`).

    Attributes:
        start, end: ``[M, 3]`` unit bearings of the segment end points.
        normal: ``[M, 3]`` unit normals of their great circles (``start × end``).
        length: ``[M]`` angular lengths in radians.
    """

    start: np.ndarray
    end: np.ndarray
    normal: np.ndarray
    length: np.ndarray

    def __len__(self) -> int:
        return len(self.length)

    def horizontal(self, vertical_deg: float = 10.0) -> np.ndarray:
        """``[M]`` mask of the segments taken as images of horizontal lines."""
        return np.abs(self.normal[:, 2]) > math.sin(math.radians(vertical_deg))

    def directions(self) -> np.ndarray:
        """``[M, 2]`` horizontal directions ``d = n × z`` (not normalised: their norm is the sine
        of the angle between the great circle's normal and the vertical)."""
        n = self.normal
        return np.stack([n[:, 1], -n[:, 0]], axis=-1)


@dataclass(frozen=True)
class ManhattanYaw:
    """A panorama's yaw modulo 90° from its horizontal lines.

    Attributes:
        yaw: radians in ``[-pi/4, pi/4)``: the panorama's yaw, modulo ``pi/2``, in a frame whose
            axes run along the dominant pair of line directions (``nan`` when no horizontal
            line was found).
        confidence: share of the horizontal line length within ``window_deg`` of the peak
            (0 to 1; a clean Manhattan room is well above 0.5).
        second_ratio: height of the strongest other peak of the smoothed histogram, at least
            ``2 window_deg`` from the main one, over the main peak's (0 to 1; near 1 for rooms
            with as many 45° walls as axis-aligned ones).
        second_yaw: that other peak, as a yaw like ``yaw`` (``nan`` when there is none).
        support_deg: total angular length of the horizontal segments, degrees.
        num_segments: horizontal segments used.
        is_manhattan: ``confidence`` and ``support_deg`` pass :class:`ManhattanParams`'
            thresholds.
        floor_lines: ``[K, 4]`` the segments that can be floor lines along the walls (great-circle
            normal, angular length; :func:`~graph_covis_pyg.geometry.floor_lines.select_floor_lines`),
            for baseline lengths (``None`` where not kept).
    """

    yaw: float
    confidence: float
    second_ratio: float
    second_yaw: float
    support_deg: float
    num_segments: int
    is_manhattan: bool
    floor_lines: np.ndarray | None = field(default=None, compare=False, repr=False)

    def hypotheses(self) -> np.ndarray:
        """``[4]`` yaw candidates ``yaw + k pi/2`` (radians, wrapped to ``(-pi, pi]``)."""
        return wrap_angle(self.yaw + QUARTER * np.arange(4))

    def to_dict(self) -> dict:
        """A JSON-ready record (degrees; ``None`` for undefined angles)."""
        deg = lambda a: None if not math.isfinite(a) else round(math.degrees(a), 4)  # noqa: E731
        return {"yaw_mod90_deg": deg(self.yaw), "confidence": round(self.confidence, 4),
                "second_ratio": round(self.second_ratio, 4), "second_yaw_mod90_deg": deg(self.second_yaw),
                "support_deg": round(self.support_deg, 2), "num_segments": self.num_segments,
                "is_manhattan": self.is_manhattan}


# ----------------------------------------------------------------------------
# Perspective views
# ----------------------------------------------------------------------------
def _view_axes(params: ManhattanParams) -> np.ndarray:
    """``[V, 3, 3]`` rows (forward, right, up) of every view, in the panorama's frame."""
    axes = []
    for pitch_deg, count in params.views:
        el = math.radians(pitch_deg)
        for k in range(int(count)):
            az = 2.0 * math.pi * k / int(count) - math.pi
            # The bearing of (az, el) and its derivatives along az (image right) and el (up).
            fwd = np.array([-math.sin(az) * math.cos(el), math.cos(az) * math.cos(el), math.sin(el)])
            right = np.array([-math.cos(az), -math.sin(az), 0.0])
            up = np.cross(right, fwd)
            axes.append(np.stack([fwd, right, up]))
    return np.stack(axes)


def _view_rays(size: int, fov_deg: float, axes: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Unit bearings ``[..., 3]`` of view pixel coordinates ``xy [..., 2]`` (pixel centres at
    integers, x right, y down) of one view with ``axes [3, 3]``."""
    f = 0.5 * size / math.tan(math.radians(fov_deg) / 2.0)
    c = 0.5 * (size - 1)
    rays = f * axes[0] + (xy[..., :1] - c) * axes[1] - (xy[..., 1:2] - c) * axes[2]
    return rays / np.linalg.norm(rays, axis=-1, keepdims=True)


@functools.lru_cache(maxsize=8)
def _view_maps(width: int, height: int, params: ManhattanParams) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
    """``cv2.remap`` maps (float32 ``[S, S]`` x and y) of every view of a ``width x height``
    panorama, pixel centres at integers as OpenCV expects."""
    size = params.size_for(width)
    grid = np.stack(np.meshgrid(np.arange(size), np.arange(size), indexing="xy"), axis=-1).astype(np.float64)
    maps = []
    for axes in _view_axes(params):
        uv = pixels_from_bearings(_view_rays(size, params.fov_deg, axes, grid).reshape(-1, 3), width, height)
        u = (uv[:, 0] - 0.5).reshape(size, size) % width
        v = np.clip(uv[:, 1] - 0.5, 0.0, height - 1.0).reshape(size, size)
        maps.append((u.astype(np.float32), v.astype(np.float32)))
    return tuple(maps)


def _gray(image: np.ndarray) -> np.ndarray:
    """``[H, W]`` uint8 grey levels of an ``[H, W]``, ``[H, W, 3]`` or ``[3, H, W]`` image."""
    img = np.asarray(image)
    if img.ndim == 3 and img.shape[0] in (1, 3) and img.shape[-1] not in (1, 3):
        img = np.moveaxis(img, 0, -1)
    if img.ndim == 3:
        img = img[..., :3].astype(np.float32) @ np.array([0.299, 0.587, 0.114], dtype=np.float32) \
            if img.shape[-1] >= 3 else img[..., 0]
    if img.ndim != 2:
        raise ValueError(f"manhattan: expected an [H, W], [H, W, 3] or [3, H, W] image, got shape {list(image.shape)}")
    if img.dtype != np.uint8:
        img = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    return img


def line_segments(image: np.ndarray, params: ManhattanParams = ManhattanParams()) -> LineSegments:
    """LSD line segments of an equirectangular panorama, as great circles in its frame.

    Args:
        image: ``[H, W, 3]`` or ``[3, H, W]`` RGB (or ``[H, W]`` grey) uint8, ``W == 2 H``.
        params: view layout and the shortest segment kept.

    Returns:
        :class:`LineSegments` (possibly empty); a segment seen in two overlapping views counts
        in both, which weights every part of the sphere about evenly.
    """
    cv2 = require_cv2()
    gray = _gray(image)
    height, width = gray.shape
    if width != 2 * height or height < 8:
        raise ValueError(f"manhattan: expected a 2:1 panorama of at least 16x8 pixels, got {width}x{height}")
    size = params.size_for(width)
    lsd = cv2.createLineSegmentDetector()
    starts, ends = [], []
    for axes, (mx, my) in zip(_view_axes(params), _view_maps(width, height, params)):
        view = cv2.remap(gray, mx, my, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
        found = lsd.detect(view)[0]
        if found is None or len(found) == 0:
            continue
        seg = found.reshape(-1, 4).astype(np.float64)
        starts.append(_view_rays(size, params.fov_deg, axes, seg[:, :2]))
        ends.append(_view_rays(size, params.fov_deg, axes, seg[:, 2:]))
    if not starts:
        empty = np.zeros((0, 3))
        return LineSegments(empty, empty, empty, np.zeros(0))
    start, end = np.concatenate(starts), np.concatenate(ends)
    cross = np.cross(start, end)
    sine = np.linalg.norm(cross, axis=-1)
    length = np.arctan2(sine, np.sum(start * end, axis=-1))
    keep = (length >= math.radians(params.min_length_deg)) & (sine > 1e-9)
    return LineSegments(start[keep], end[keep], cross[keep] / sine[keep, None], length[keep])


# ----------------------------------------------------------------------------
# The yaw
# ----------------------------------------------------------------------------
def _circular_smooth(hist: np.ndarray, sigma_bins: float) -> np.ndarray:
    if sigma_bins <= 0:
        return hist
    half = int(math.ceil(4 * sigma_bins))
    k = np.exp(-0.5 * (np.arange(-half, half + 1) / sigma_bins) ** 2)
    padded = np.concatenate([hist[-half:], hist, hist[:half]]) if half else hist
    return np.convolve(padded, k / k.sum(), mode="valid")


def _yaw_of_angle4(angle4: float) -> float:
    """Line-direction peak at ``4 alpha = angle4`` -> the yaw ``-alpha`` in ``[-pi/4, pi/4)``."""
    return float((-angle4 / 4.0 + math.pi / 4.0) % QUARTER - math.pi / 4.0)


def yaw_from_segments(segments: LineSegments, params: ManhattanParams = ManhattanParams()) -> ManhattanYaw:
    """:class:`ManhattanYaw` of a panorama's :class:`LineSegments` (see the module docstring)."""
    d = segments.directions()
    dnorm = np.linalg.norm(d, axis=-1)
    keep = segments.horizontal(params.vertical_deg) & (dnorm > math.sin(math.radians(5.0)))
    weight = segments.length[keep] ** params.length_power * dnorm[keep]
    support = float(np.degrees(segments.length[keep].sum()))
    if weight.size == 0 or not np.isfinite(weight).all() or weight.sum() <= 0:
        return ManhattanYaw(math.nan, 0.0, 0.0, math.nan, support, 0, False)
    angle4 = wrap_angle(4.0 * np.arctan2(d[keep, 1], d[keep, 0]))
    bins = params.bins
    idx = np.floor((angle4 + math.pi) / (2 * math.pi) * bins).astype(int) % bins
    hist = np.bincount(idx, weights=weight, minlength=bins)
    bin_deg4 = 360.0 / bins                              # bin width in 4·alpha degrees
    smooth = _circular_smooth(hist, 4.0 * params.smooth_deg / bin_deg4)
    peak = int(np.argmax(smooth))
    centre = -math.pi + (peak + 0.5) * 2 * math.pi / bins
    window = math.radians(4.0 * params.window_deg)
    near = np.abs(wrap_angle(angle4 - centre)) <= window
    mean4 = math.atan2(float(np.sum(weight[near] * np.sin(angle4[near]))),
                       float(np.sum(weight[near] * np.cos(angle4[near]))))
    confidence = float(weight[near].sum() / weight.sum())
    centres = -math.pi + (np.arange(bins) + 0.5) * 2 * math.pi / bins
    far = np.abs(wrap_angle(centres - mean4)) > 2 * window
    second_ratio, second_yaw = 0.0, math.nan
    if far.any() and smooth[peak] > 0:
        j = int(np.flatnonzero(far)[np.argmax(smooth[far])])
        if smooth[j] > 0:
            second_ratio, second_yaw = float(smooth[j] / smooth[peak]), _yaw_of_angle4(centres[j])
    is_manhattan = (confidence >= params.min_confidence and second_ratio <= params.max_second_ratio
                    and support >= params.min_support_deg)
    yaw = _yaw_of_angle4(mean4)
    floor = select_floor_lines(segments.normal, segments.start, segments.end, segments.length, yaw)
    return ManhattanYaw(yaw, confidence, second_ratio, second_yaw, support, int(keep.sum()), bool(is_manhattan),
                        floor)


def manhattan_yaw(image: np.ndarray, params: ManhattanParams = ManhattanParams()) -> ManhattanYaw:
    """A panorama's yaw modulo 90° from its horizontal line segments.

    Args:
        image: ``[H, W, 3]`` or ``[3, H, W]`` RGB (or ``[H, W]`` grey) uint8 equirectangular
            panorama, upright, ``W == 2 H``.
        params: views, thresholds (:class:`ManhattanParams`).

    Returns:
        :class:`ManhattanYaw`; ``is_manhattan`` is false (and ``yaw`` may be ``nan``) for an
        image with too few or too scattered horizontal lines.
    """
    return yaw_from_segments(line_segments(image, params), params)


# ----------------------------------------------------------------------------
# Snapping a group's yaws
# ----------------------------------------------------------------------------
def mean_mod90(angles: np.ndarray) -> float:
    """Circular mean modulo 90° of ``angles [K]`` (radians), in ``(-pi/4, pi/4]``."""
    a4 = 4.0 * np.asarray(angles, dtype=np.float64)
    return math.atan2(float(np.sin(a4).sum()), float(np.cos(a4).sum())) / 4.0


def wrap_mod90(angles: np.ndarray | float) -> np.ndarray | float:
    """Angles (radians) modulo 90°, in ``[-pi/4, pi/4)``."""
    return (angles + QUARTER / 2.0) % QUARTER - QUARTER / 2.0


def snap_yaws(yaws: np.ndarray, manhattan: Sequence[ManhattanYaw | None], *, max_change_deg: float | None = None,
              second_peak: bool = False, flagged_only: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Snap predicted yaws of one group to their Manhattan hypotheses.

    The group's frame (any: the origin's, the world's) has its walls at some angle ``theta``
    modulo 90°; every Manhattan panorama ``i`` then has yaw ``manhattan[i].yaw + theta + k pi/2``,
    and each snapped panorama takes its hypothesis nearest to its prediction.

    With ``max_change_deg=None`` (the default) every candidate panorama is snapped and ``theta``
    is the circular mean (modulo 90°) of ``yaws[i] - manhattan[i].yaw``. With a ``max_change_deg``
    the lines and the prediction must agree: ``theta`` is the wall angle that the most panoramas
    agree with (a yaw within ``max_change_deg`` of one of their hypotheses; ties: the smaller
    total change), refined as the circular mean over them, and only those are snapped. A
    panorama whose lines point elsewhere (a wrong peak, a room of its own) keeps its yaw.

    Args:
        yaws: ``[N]`` predicted yaws in the group's frame, radians.
        manhattan: one :class:`ManhattanYaw` (or ``None``) per panorama.
        max_change_deg: largest change of a snapped yaw (degrees), or ``None``.
        second_peak: a panorama's second line direction (``second_yaw``) is a candidate too,
            where it agrees better, when it lies 45° from the first (within
            :data:`CHAMFER_TOLERANCE_DEG`): chamfered walls, whose lines can outweigh the room's
            axes in a panorama that faces them. Other second peaks (clutter, an odd wall) are not.
        flagged_only: only panoramas with ``is_manhattan`` are candidates; ``False``: every
            panorama with a yaw.

    Returns:
        ``(snapped [N], mask [N] bool)``: the yaws (unchanged where not snapped) and which were
        snapped. With no candidate nothing changes.
    """
    yaws = np.asarray(yaws, dtype=np.float64)
    if yaws.ndim != 1 or len(yaws) != len(manhattan):
        raise ValueError(f"snap_yaws: expected {len(manhattan)} yaws [N], got shape {list(yaws.shape)}")
    n = len(yaws)
    chamfer = math.radians(CHAMFER_TOLERANCE_DEG)
    cands: list[list[float]] = []
    for m in manhattan:
        ok = m is not None and math.isfinite(m.yaw) and (m.is_manhattan or not flagged_only)
        second = (second_peak and ok and math.isfinite(m.second_yaw)
                  and abs(abs(wrap_mod90(m.second_yaw - m.yaw)) - QUARTER / 2.0) <= chamfer)
        cands.append(([m.yaw] + ([m.second_yaw] if second else [])) if ok else [])
    out, mask = yaws.copy(), np.zeros(n, dtype=bool)
    if not any(cands):
        return out, mask

    def choose(theta: float, tol: float) -> dict[int, float]:
        """Each candidate panorama's best-agreeing line direction, where within ``tol``."""
        out_: dict[int, float] = {}
        for j, cs in enumerate(cands):
            if cs:
                r, c = min((abs(wrap_mod90(yaws[j] - c - theta)), c) for c in cs)
                if r <= tol:
                    out_[j] = c
        return out_

    if max_change_deg is None:
        chosen = {j: cs[0] for j, cs in enumerate(cands) if cs}
    else:
        tol = math.radians(max_change_deg)
        best: tuple[tuple[int, float], float] | None = None
        for i, cs in enumerate(cands):
            for c in cs:
                theta = wrap_mod90(yaws[i] - c)
                agree = choose(theta, tol)
                score = (len(agree), -sum(abs(wrap_mod90(yaws[j] - agree[j] - theta)) for j in agree))
                if best is None or score > best[0]:
                    best = (score, theta)
        chosen = choose(best[1], tol) if best is not None else {}
    if not chosen:
        return out, mask
    idx = np.array(sorted(chosen))
    base_yaw = np.array([chosen[j] for j in idx])
    theta = mean_mod90(yaws[idx] - base_yaw)
    base = base_yaw + theta
    k = np.rint((yaws[idx] - base) / QUARTER)
    out[idx] = wrap_angle(base + k * QUARTER)
    mask[idx] = True
    return out, mask
