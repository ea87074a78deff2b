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

The model's pose output ``[t_x, t_y, cos, sin]`` is ``origin_T_i`` with the
rotation given by its cosine and sine.
"""
from __future__ import annotations

import numpy as np

ArrayLike = np.ndarray | float

TWO_PI = 2.0 * np.pi


def wrap_angle(angle: ArrayLike) -> np.ndarray:
    """Wrap angles (radians, any shape) to ``(-pi, pi]``."""
    a = np.asarray(angle, dtype=np.float64)
    wrapped = np.mod(a + np.pi, TWO_PI) - np.pi  # [-pi, pi)
    return np.where(wrapped <= -np.pi, wrapped + TWO_PI, wrapped)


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


def bearings_to_pixels(bearings: np.ndarray, width: int, height: int) -> np.ndarray:
    """Continuous equirectangular pixel coordinates ``[M, 2]`` of bearings ``[M, 3]`` (any
    norm > 0)."""
    b = np.asarray(bearings, dtype=np.float64).reshape(-1, 3)
    az = np.arctan2(-b[:, 0], b[:, 1])
    el = np.arctan2(b[:, 2], np.hypot(b[:, 0], b[:, 1]))
    u = np.mod((az + np.pi) / (2 * np.pi) * width, width)
    v = (0.5 - el / np.pi) * height
    return np.stack([u, v], -1)
