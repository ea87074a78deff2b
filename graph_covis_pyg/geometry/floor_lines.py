r"""Baseline lengths from the floor lines of two panoramas whose rotations are known.

A horizontal line on the floor along a wall direction ``u`` (the floor-wall boundary, a
skirting board, the edge of a rug) images as a great circle whose unit normal ``n`` fixes the
line's offset from the camera: with ``w = z × u`` the horizontal normal to the line and the
floor ``h`` below the camera, the line is ``{a w - h z + s u}`` and ``n ∝ u × (a w - h z) =
a z + h w``, so ``a = h (n · z) / (n · w)`` metres (:func:`wall_offsets`). Every panorama thus
measures, in metres, where the floor lines along each wall direction lie relative to itself;
for two panoramas turned into one frame along the walls, the lines they share sit at offsets
that differ by the baseline's component across them. With the baseline's direction known (from
matches), one length ``λ`` shifts one set of offsets onto the other along both wall directions
at once: :func:`length_from_floor_lines` takes the ``λ`` at which the two sets agree best (a
1-D search of their kernel correlation).

Lines above the floor (a table's edge, a window sill) read as if on the floor, too far by
``h / (h - height)``, and shift between the panoramas by a scaled baseline instead of the
baseline, so they spread over the correlation while the floor's lines stack at one length. The
rotations must be right: a wrong 90° choice swaps the wall directions.

Frames and units as in :mod:`.frames` (x, y on the floor, z up; metres, radians).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .frames import wrap_angle

__all__ = ["FloorLineParams", "FloorLineLength", "WallProfiles", "select_floor_lines", "wall_offsets", "wall_profiles",
           "length_from_floor_lines"]


@dataclass(frozen=True)
class FloorLineParams:
    """Settings of the floor-line lengths (angles in degrees, lengths in metres).

    Attributes:
        axis_deg: a line is along a wall direction when its direction lies within this of it.
        below_deg: both ends of a floor line lie at least this far below the horizon.
        sigma_m, sigma_rel: the correlation kernel's width, ``sigma_m`` plus ``sigma_rel`` of the
            offsets' mean distance (an offset's error grows with its distance).
        min_length, max_length, steps: the searched lengths, ``steps`` log-spaced.
        min_ratio: the best length's score over the best score outside ``±exclude_rel`` of it, at
            least this for an answer (a single strong peak).
        exclude_rel: the relative neighbourhood of the best length left out of the runner-up.
        direction_window, direction_steps, min_direction_std_deg: the searched directions,
            ``direction_steps`` within ``direction_window`` sigmas of the given one (its sigma at
            least ``min_direction_std_deg``).
        profile_step: the grid step of the offsets' profiles (metres).
    """

    axis_deg: float = 3.0
    below_deg: float = 5.0
    sigma_m: float = 0.05
    sigma_rel: float = 0.03
    min_length: float = 0.2
    max_length: float = 15.0
    steps: int = 600
    min_ratio: float = 1.2
    exclude_rel: float = 0.15
    direction_window: float = 2.5
    direction_steps: int = 11
    min_direction_std_deg: float = 1.0
    profile_step: float = 0.01


DEFAULT_FLOOR_LINES = FloorLineParams()


@dataclass(frozen=True)
class FloorLineLength:
    """A pair's floor-line length.

    Attributes:
        length: the baseline length (metres; NaN where the lines say nothing).
        angle: the baseline's direction in the walls frame (radians; NaN likewise).
        score: the correlation at it (sum of products of the two panoramas' line weights).
        ratio: ``score`` over the best score outside ``±exclude_rel`` of it (``inf`` when none).
    """

    length: float
    angle: float
    score: float
    ratio: float


def select_floor_lines(normal: np.ndarray, start: np.ndarray, end: np.ndarray, length: np.ndarray,
                       manhattan_yaw: float, params: FloorLineParams = DEFAULT_FLOOR_LINES) -> np.ndarray:
    """The segments that can be floor lines along a wall direction.

    Args:
        normal, start, end: ``[M, 3]`` great-circle unit normals and end bearings of a panorama's
            segments (:class:`~graph_covis_pyg.geometry.manhattan.LineSegments`), pano frame.
        length: ``[M]`` their angular lengths (radians).
        manhattan_yaw: the panorama's yaw modulo 90° (radians,
            :attr:`~graph_covis_pyg.geometry.manhattan.ManhattanYaw.yaw`): its lines run along
            ``-manhattan_yaw + k 90°`` in its own frame.

    Returns:
        ``[K, 4]`` float32: each kept segment's normal and angular length.
    """
    if not math.isfinite(manhattan_yaw) or len(length) == 0:
        return np.zeros((0, 4), dtype=np.float32)
    lim = -math.sin(math.radians(params.below_deg))
    below = (start[:, 2] < lim) & (end[:, 2] < lim)
    d = np.stack([normal[:, 1], -normal[:, 0]], axis=-1)        # direction n × z, not normalised
    horizontal = np.linalg.norm(d, axis=-1) > 1e-6
    angle = np.arctan2(d[:, 1], d[:, 0]) + manhattan_yaw       # along the walls: a multiple of 90°
    dev = np.abs((angle + 0.25 * math.pi) % (0.5 * math.pi) - 0.25 * math.pi)
    keep = below & horizontal & (dev < math.radians(params.axis_deg))
    return np.concatenate([normal[keep], length[keep, None]], axis=1).astype(np.float32)


def wall_offsets(floor_lines: np.ndarray, yaw: float, camera_height: float,
                 params: FloorLineParams = DEFAULT_FLOOR_LINES) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
    """Where a panorama's floor lines lie relative to it, in a frame along the walls.

    Args:
        floor_lines: ``[K, 4]`` (:func:`select_floor_lines`, which kept only lines along the walls).
        yaw: the panorama's yaw in a frame whose axes run along the walls (radians; the
            Manhattan yaw the lines were selected with plus its chosen multiple of 90°).
        camera_height: the camera's height above the floor (metres).

    Returns:
        ``((y, wy), (x, wx))``: the lines along the frame's x axis as their y offsets from the
        camera (metres) and weights (angular lengths), and those along its y axis as x offsets.
    """
    fl = np.asarray(floor_lines, dtype=np.float64).reshape(-1, 4)
    c, s = math.cos(yaw), math.sin(yaw)
    nx = c * fl[:, 0] - s * fl[:, 1]
    ny = s * fl[:, 0] + c * fl[:, 1]
    nz = fl[:, 2]
    along_x = np.abs(nx) < np.abs(ny)                # direction n × z = (ny, -nx): mostly along x
    out = []
    for mask, nw, sign in ((along_x, ny, 1.0), (~along_x, nx, -1.0)):
        # along x: w = z × x = y, offset along +y; along y: w = z × y = -x, offset along -x
        mask = mask & (np.abs(nw) > 1e-9)
        a = camera_height * nz[mask] / (sign * nw[mask])
        out.append((sign * a, fl[mask, 3]))
    return tuple(out)


def _profile(a: np.ndarray, w: np.ndarray, params: FloorLineParams) -> np.ndarray:
    """``[2 R / step + 1]`` the offsets ``a`` (metres) as a sum of Gaussians of weights ``w`` and
    widths ``sigma_m + sigma_rel |a|``, on the grid ``-R .. R`` (``R = 2 max_length``)."""
    step, half = params.profile_step, 2.0 * params.max_length
    x = np.arange(-half, half + 0.5 * step, step)
    out = np.zeros(len(x))
    keep = np.abs(a) < half
    for ak, wk in zip(a[keep], w[keep]):
        sk = (params.sigma_m + params.sigma_rel * abs(ak)) / math.sqrt(2.0)   # the correlation: sigma
        lo, hi = np.searchsorted(x, [ak - 4 * sk, ak + 4 * sk])
        z = (x[lo:hi] - ak) / sk
        out[lo:hi] += wk * np.exp(-0.5 * z * z)
    return out


@dataclass(frozen=True)
class WallProfiles:
    """A panorama's :func:`wall_offsets` as the two profiles :func:`length_from_floor_lines`
    correlates (``[2 R / step + 1]`` each, lines along x then along y), built once per panorama
    (:func:`wall_profiles`) when it takes part in several pairs."""

    along_x: np.ndarray
    along_y: np.ndarray
    params: FloorLineParams


def wall_profiles(offsets: tuple[tuple[np.ndarray, np.ndarray], ...],
                  params: FloorLineParams = DEFAULT_FLOOR_LINES) -> WallProfiles:
    """The :class:`WallProfiles` of a panorama's :func:`wall_offsets` (empty profile: all zeros)."""
    return WallProfiles(_profile(*offsets[0], params), _profile(*offsets[1], params), params)


def _correlation(p_i: np.ndarray, p_j: np.ndarray) -> np.ndarray:
    """``c[m] = sum_x p_i(x) p_j(x - s_m)`` for the shifts ``s_m = (m - (L - 1)) step`` (FFT)."""
    n = len(p_i) + len(p_j) - 1
    size = 1 << (n - 1).bit_length()
    c = np.fft.irfft(np.fft.rfft(p_i, size) * np.conj(np.fft.rfft(p_j, size)), size)
    return np.concatenate([c[size - (len(p_j) - 1):], c[:len(p_i)]])


def length_from_floor_lines(offsets_i: "tuple[tuple[np.ndarray, np.ndarray], ...] | WallProfiles",
                            offsets_j: "tuple[tuple[np.ndarray, np.ndarray], ...] | WallProfiles",
                            direction: np.ndarray,
                            direction_std: float = 0.0,
                            params: FloorLineParams = DEFAULT_FLOOR_LINES) -> FloorLineLength:
    """The baseline at which two panoramas' floor lines agree best, near a known direction.

    Each panorama's offsets along each wall direction become a profile (a sum of Gaussians,
    ``params.sigma_m`` plus ``params.sigma_rel`` of the distance wide); the two profiles'
    correlation at a shift ``s`` says how well the lines agree when one set moves by ``s``. The
    baseline ``λ (cos θ, sin θ)`` moves the lines along x by its y component and those along y by
    its x component: the score is the sum of the two correlations there, searched over
    ``params``' lengths and the angles within ``params.direction_window`` sigmas of ``direction``
    (``direction_std``, at least ``params.min_direction_std_deg``), since a direction a degree
    off would split the two wall directions' peaks on a long baseline.

    Args:
        offsets_i, offsets_j: :func:`wall_offsets` of the two panoramas, in one frame along the
            walls, or their :func:`wall_profiles` (built with the same ``params``).
        direction: ``[2]`` unit direction from ``i`` to ``j`` in that frame (from matches).
        direction_std: its 1-sigma (radians).

    Returns:
        :class:`FloorLineLength` (``length`` NaN where no pair of lines overlaps at any searched
        baseline, or the peak's ratio is below ``params.min_ratio``).
    """
    t = np.asarray(direction, dtype=np.float64)
    theta0 = math.atan2(t[1], t[0])
    sig = max(float(direction_std), math.radians(params.min_direction_std_deg))
    thetas = theta0 + np.linspace(-1.0, 1.0, params.direction_steps) * params.direction_window * sig
    grid = np.geomspace(params.min_length, params.max_length, params.steps)
    pi, pj = (o if isinstance(o, WallProfiles) else wall_profiles(o, params) for o in (offsets_i, offsets_j))
    if pi.params != params or pj.params != params:
        raise ValueError("length_from_floor_lines: the profiles were built with other FloorLineParams")
    score = np.zeros((len(thetas), len(grid)))
    for axis, (prof_i, prof_j) in enumerate(((pi.along_x, pj.along_x), (pi.along_y, pj.along_y))):
        if not (prof_i.any() and prof_j.any()):                # x-lines measure y, y-lines measure x
            continue
        corr = _correlation(prof_i, prof_j)
        shifts = (np.arange(len(corr)) - (len(corr) - 1) / 2) * params.profile_step
        comp = np.sin(thetas) if axis == 0 else np.cos(thetas)   # [A] the baseline's component
        score += np.interp(grid[None, :] * comp[:, None], shifts, corr)
    if not np.any(score > 1e-12):
        return FloorLineLength(math.nan, math.nan, 0.0, 0.0)
    a, k = np.unravel_index(int(np.argmax(score)), score.shape)
    best = score.max(axis=0)                                      # [G] over the angles
    far = np.abs(np.log(grid / grid[k])) > math.log1p(params.exclude_rel)
    runner = float(best[far].max()) if far.any() else 0.0
    ratio = float(score[a, k] / runner) if runner > 0 else math.inf
    ok = ratio >= params.min_ratio
    return FloorLineLength(float(grid[k]) if ok else math.nan, float(wrap_angle(thetas[a])) if ok else math.nan,
                           float(score[a, k]), ratio)
