r"""Every frame, angle and unit convention of the project, in one place.

All other modules import these helpers instead of re-deriving a convention.
Conventions follow ZInD's own code and were verified on the public sample tour
(``tests/data/test_zind.py`` re-checks them on ``../shared/zind_sample``).

Units
-----
* Positions in **metres** everywhere outside the ZInD reader. ZInD stores
  local coordinates in *camera-height units* (``camera_height == 1``) and
  global coordinates in *floor-plan units*; the reader converts both
  (:func:`zind_local_to_global`).
* Angles in **radians**, wrapped to ``(-pi, pi]`` by :func:`wrap_angle`,
  except where a name ends in ``_deg``.

Frames
------
* **World frame** (``world``): the floor's global frame, metres, x/y on the
  floor plane, z up. A 2-D pose ``world_T_pano = (x, y, yaw)`` maps a point
  ``p_pano`` in the panorama's local floor frame to
  ``p_world = R(yaw) @ p_pano + (x, y)`` with ``R`` the usual
  counter-clockwise rotation.
* **Pano (local) frame** (``pano``): origin at the camera's floor point,
  metres. ZInD's row-vector form ``g = (l @ [[c, s], [-s, c]]) * scale + t``
  is the same map with ``yaw = radians(rotation)``.
* Pose names carry their frames, as in SALVe: ``i_T_j`` maps points of frame
  ``j`` into frame ``i``. The relative pose of pano ``j`` in pano ``i``'s
  frame is ``i_T_j = inverse(world_T_i) ∘ world_T_j``
  (:func:`se2_relative`).
* In a group, poses are expressed in the **origin's frame** (the first node's
  pano frame): ``origin_T_i``; the origin itself is ``(0, 0, 0)``.

Panorama columns
----------------
* Equirectangular, upright, width ``W_img = 2 * H_img``.
* Local azimuth of a horizontal direction ``(x, y)`` in the pano frame:
  ``az = atan2(-x, y)``; its direction is ``(-sin az, cos az)``
  (:func:`azimuth_to_direction`). The centre column looks along local +y,
  column ``W/4`` along +x, the image edges along -y.
* Continuous column coordinate ``u = (az + pi) / (2 pi) * W`` (pixel units,
  left image edge at 0). Column *k* of *W* has its centre at ``u = k + 0.5``,
  so its azimuth is :func:`column_azimuths`.
* World heading of column ``u``: ``az(u) + yaw``.
* Rolling an image right by ``k`` of ``W`` columns (``np.roll(img, k,
  axis=-1)``) subtracts ``2 pi k / W`` from its yaw (:func:`roll_yaw`).
* Elevation of an image row ``v`` (pixel units, top edge 0) of an image of
  height ``H``: ``elev = (0.5 - v / H) * pi``; positive is above the horizon
  (:func:`row_to_elevation`).

Bearings
--------
* A *bearing* is a 3-D direction in a panorama's camera frame: the pano frame's
  x/y floor axes, z up, origin at the camera centre. Azimuth ``az`` and
  elevation ``el`` look along ``(-sin az cos el, cos az cos el, sin el)``
  (:func:`bearings_from_angles`, inverse :func:`bearing_angles`); pixel
  ``(u, v)`` looks along the bearing of its column's azimuth and its row's
  elevation (:func:`bearings_from_pixels`, inverse :func:`pixels_from_bearings`).

Floor-wall boundary
-------------------
* A camera ``h`` metres above the floor sees a floor point at horizontal range
  ``r`` at elevation ``boundary = atan2(-h, r)`` (radians, in ``(-pi/2, 0)``):
  :func:`boundary_from_floor_range`, inverse :func:`floor_range_from_boundary`
  (``r = h / tan(-boundary)``).

Torch twins
-----------
The losses need a few of these maps on tensors: the functions ending in
``_torch`` are the same formulas on ``torch.Tensor`` inputs, written with tensor
methods only, so this module imports no torch.

The model's pose output ``[t_x, t_y, cos, sin]`` is ``origin_T_i`` with the
rotation given by its cosine and sine.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

ArrayLike = np.ndarray | float

TWO_PI = 2.0 * np.pi


def wrap_angle(angle: ArrayLike) -> np.ndarray:
    """Wrap angles (radians, any shape) to ``(-pi, pi]``."""
    a = np.asarray(angle, dtype=np.float64)
    wrapped = np.mod(a + np.pi, TWO_PI) - np.pi  # [-pi, pi)
    return np.where(wrapped <= -np.pi, wrapped + TWO_PI, wrapped)


def angle_error(a: ArrayLike, b: ArrayLike) -> np.ndarray:
    """Absolute wrapped difference ``|wrap(a - b)|`` (radians, in ``[0, pi]``) of angles
    ``a`` and ``b`` (radians, broadcasting): 179° against -179° is 2° apart, not 358°."""
    return np.abs(wrap_angle(np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)))


# ----------------------------------------------------------------------------
# Columns and azimuths
# ----------------------------------------------------------------------------
def column_azimuths(width: int) -> np.ndarray:
    """Local azimuth (radians) of the centre of each of ``width`` columns, ``[W]``."""
    return (np.arange(width, dtype=np.float64) + 0.5) / width * TWO_PI - np.pi


def azimuth_to_column(az: ArrayLike, width: int) -> np.ndarray:
    """Continuous column coordinate ``u`` in ``[0, W)`` (pixels) of azimuths ``az``."""
    return np.mod((np.asarray(az, dtype=np.float64) + np.pi) / TWO_PI * width, width)


def column_to_azimuth(u: ArrayLike, width: int) -> np.ndarray:
    """Azimuth (radians, wrapped) of continuous column coordinate ``u`` (pixels)."""
    return wrap_angle(np.asarray(u, dtype=np.float64) / width * TWO_PI - np.pi)


def azimuth_to_direction(az: ArrayLike) -> np.ndarray:
    """Unit direction ``[..., 2]`` in the pano frame of local azimuth ``az``."""
    az = np.asarray(az, dtype=np.float64)
    return np.stack([-np.sin(az), np.cos(az)], axis=-1)


def direction_to_azimuth(d: np.ndarray) -> np.ndarray:
    """Local azimuth (radians) of directions ``d [..., 2]`` in the pano frame."""
    d = np.asarray(d, dtype=np.float64)
    return np.arctan2(-d[..., 0], d[..., 1])


def row_to_elevation(v: ArrayLike, height: int) -> np.ndarray:
    """Elevation (radians, + up) of continuous image row ``v`` (pixels, top = 0)."""
    return (0.5 - np.asarray(v, dtype=np.float64) / height) * np.pi


def elevation_to_row(elev: ArrayLike, height: int) -> np.ndarray:
    """Continuous image row (pixels, top = 0) of elevation ``elev`` (radians)."""
    return (0.5 - np.asarray(elev, dtype=np.float64) / np.pi) * height


# ----------------------------------------------------------------------------
# Bearings (3-D directions in the camera frame)
# ----------------------------------------------------------------------------
def bearings_from_angles(az: ArrayLike, el: ArrayLike) -> np.ndarray:
    """Unit bearings ``[..., 3]`` of azimuths ``az`` and elevations ``el`` (radians, broadcasting)."""
    az = np.asarray(az, dtype=np.float64)
    el = np.asarray(el, dtype=np.float64)
    c = np.cos(el)
    return np.stack([-np.sin(az) * c, np.cos(az) * c, np.sin(el)], axis=-1)


def bearing_angles(bearings: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Azimuth and elevation ``([...], [...])`` (radians) of bearings ``[..., 3]`` of any norm > 0."""
    b = np.asarray(bearings, dtype=np.float64)
    return direction_to_azimuth(b[..., :2]), np.arctan2(b[..., 2], np.hypot(b[..., 0], b[..., 1]))


def bearings_from_pixels(uv: np.ndarray, width: int, height: int, *, pixel_center: float = 0.5) -> np.ndarray:
    """Unit bearings ``[M, 3]`` of equirectangular pixel coordinates.

    Args:
        uv: ``[M, 2]`` continuous pixel coordinates ``(u, v)`` (column, row; pixels). With the
            default ``pixel_center=0.5`` they follow this module: the left/top image edge is at 0
            and the centre of pixel ``k`` at ``k + 0.5``.
        width, height: image size (pixels), ``width == 2 * height`` for a full panorama.
        pixel_center: coordinate of the first pixel's centre in ``uv``: pass ``0.0`` for
            keypoints whose pixel centres sit at integers (many feature detectors). Half a
            pixel is ``180 / height`` degrees.

    Returns:
        ``[M, 3]`` unit vectors in the camera frame (x, y floor axes of the pano frame, z up).
    """
    uv = np.asarray(uv, dtype=np.float64)
    if uv.ndim != 2 or uv.shape[1] != 2:
        raise ValueError(f"bearings_from_pixels: expected uv [M, 2], got shape {list(uv.shape)}")
    if width <= 0 or height <= 0:
        raise ValueError(f"bearings_from_pixels: width and height must be positive, got {width}x{height}")
    shift = 0.5 - float(pixel_center)
    return bearings_from_angles(column_to_azimuth(uv[:, 0] + shift, width), row_to_elevation(uv[:, 1] + shift, height))


def pixels_from_bearings(bearings: np.ndarray, width: int, height: int) -> np.ndarray:
    """Continuous equirectangular pixel coordinates ``[M, 2]`` (``u`` in ``[0, W)``, ``v``;
    pixels, pixel ``k``'s centre at ``k + 0.5``) of bearings ``[M, 3]`` (any norm > 0), the
    inverse of :func:`bearings_from_pixels`."""
    az, el = bearing_angles(np.asarray(bearings, dtype=np.float64).reshape(-1, 3))
    return np.stack([azimuth_to_column(az, width), elevation_to_row(el, height)], -1)


# ----------------------------------------------------------------------------
# Floor-wall boundary <-> floor range
# ----------------------------------------------------------------------------
def boundary_from_floor_range(floor_range: ArrayLike, camera_height: float) -> np.ndarray:
    """Elevation (radians, in ``(-pi/2, 0)``; NaN where the range is NaN) of the floor point at
    horizontal range ``floor_range`` (metres) from a camera ``camera_height`` metres above it."""
    return np.arctan2(-float(camera_height), np.asarray(floor_range, dtype=np.float64))


def floor_range_from_boundary(
    boundary: ArrayLike, camera_height: float, max_range: float = math.inf
) -> np.ndarray:
    """Horizontal range (metres) of the floor point seen at elevation ``boundary`` (radians) by a
    camera ``camera_height`` metres above the floor: ``camera_height / tan(-boundary)``.

    NaN where there is no such point worth a range: the boundary at or above the horizon (or
    NaN), at or below the nadir, or farther than ``max_range`` metres.
    """
    boundary = np.asarray(boundary, dtype=np.float64)
    depression = -boundary
    # tan is monotonic on (0, pi/2): comparing angles avoids dividing by ~0 near the horizon.
    keep = (depression > -boundary_from_floor_range(max_range, camera_height)) & (depression < np.pi / 2)
    r = np.full(boundary.shape, np.nan)
    r[keep] = camera_height / np.tan(depression[keep])
    return r


def roll_yaw(yaw: ArrayLike, shift: int, width: int) -> np.ndarray:
    """Yaw of a panorama after ``np.roll(image, shift, axis=-1)`` on ``width`` columns."""
    return wrap_angle(np.asarray(yaw, dtype=np.float64) - TWO_PI * shift / width)


# ----------------------------------------------------------------------------
# SE(2): poses are arrays ``[..., 3]`` = (x, y, yaw) that map frame b into a.
# ----------------------------------------------------------------------------
def rot2(yaw: ArrayLike) -> np.ndarray:
    """Counter-clockwise rotation matrices ``[..., 2, 2]``."""
    yaw = np.asarray(yaw, dtype=np.float64)
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


def se2_apply(a_T_b: np.ndarray, p_b: np.ndarray) -> np.ndarray:
    """Map points of frame b into frame a.

    ``a_T_b [..., 3]`` with ``p_b [..., 2]`` (one point per pose, same leading shape) or with
    ``p_b [..., M, 2]`` (a set of ``M`` points per pose).
    """
    a_T_b = np.asarray(a_T_b, dtype=np.float64)
    p_b = np.asarray(p_b, dtype=np.float64)
    R, t = rot2(a_T_b[..., 2]), a_T_b[..., :2]
    if p_b.ndim > a_T_b.ndim:  # point sets
        R, t = R[..., None, :, :], t[..., None, :]
    return (R @ p_b[..., None])[..., 0] + t


def se2_compose(a_T_b: np.ndarray, b_T_c: np.ndarray) -> np.ndarray:
    """``a_T_c = a_T_b ∘ b_T_c`` for poses ``[..., 3]`` (broadcasting)."""
    a_T_b = np.asarray(a_T_b, dtype=np.float64)
    b_T_c = np.asarray(b_T_c, dtype=np.float64)
    xy = (rot2(a_T_b[..., 2]) @ b_T_c[..., :2, None])[..., 0] + a_T_b[..., :2]
    return np.concatenate([xy, wrap_angle(a_T_b[..., 2] + b_T_c[..., 2])[..., None]], -1)


def se2_inverse(a_T_b: np.ndarray) -> np.ndarray:
    """``b_T_a`` for poses ``[..., 3]``."""
    a_T_b = np.asarray(a_T_b, dtype=np.float64)
    xy = -(rot2(a_T_b[..., 2]).swapaxes(-1, -2) @ a_T_b[..., :2, None])[..., 0]
    return np.concatenate([xy, wrap_angle(-a_T_b[..., 2])[..., None]], -1)


def se2_relative(world_T_i: np.ndarray, world_T_j: np.ndarray) -> np.ndarray:
    """Pose of j in i's frame, ``i_T_j = inverse(world_T_i) ∘ world_T_j``, ``[..., 3]``."""
    return se2_compose(se2_inverse(world_T_i), world_T_j)


def pose_to_vec4(pose: np.ndarray) -> np.ndarray:
    """``[..., 3]`` (x, y, yaw) to the model's ``[..., 4]`` (x, y, cos, sin)."""
    pose = np.asarray(pose, dtype=np.float64)
    return np.concatenate([pose[..., :2], np.cos(pose[..., 2:3]), np.sin(pose[..., 2:3])], -1)


def vec4_to_pose(vec: np.ndarray) -> np.ndarray:
    """The model's ``[..., 4]`` (x, y, cos, sin) to ``[..., 3]`` (x, y, yaw)."""
    vec = np.asarray(vec, dtype=np.float64)
    return np.concatenate([vec[..., :2], np.arctan2(vec[..., 3:4], vec[..., 2:3])], -1)


# ----------------------------------------------------------------------------
# ZInD's own local -> global map.
# ----------------------------------------------------------------------------
def zind_local_to_global(
    local: np.ndarray, translation: np.ndarray, rotation_deg: float, scale: float
) -> np.ndarray:
    """ZInD's transform of local points ``[M, 2]`` (camera-height units) to global
    floor-plan units: ``g = (l @ [[c, s], [-s, c]]) * scale + translation``."""
    c, s = np.cos(np.radians(rotation_deg)), np.sin(np.radians(rotation_deg))
    return (np.asarray(local, dtype=np.float64) @ np.array([[c, s], [-s, c]])) * scale + np.asarray(
        translation, dtype=np.float64
    )


# ----------------------------------------------------------------------------
# Torch twins (tensor methods only: this module does not import torch)
# ----------------------------------------------------------------------------
def angle_error_torch(a: Any, b: Any) -> Any:
    """:func:`angle_error` of tensors: ``|wrap(a - b)|`` (radians, in ``[0, pi]``), broadcasting."""
    return (a - b + math.pi).remainder(2 * math.pi).sub(math.pi).abs()


def azimuth_to_column_index_torch(az: Any, width: int) -> Any:
    """Index (int64 tensor, in ``[0, W)``) of the column of ``width`` that holds azimuths ``az``
    (radians, tensor): ``floor(u) mod W`` of :func:`azimuth_to_column`'s ``u``."""
    return ((az + math.pi) / (2 * math.pi) * width).floor().long().remainder(width)
