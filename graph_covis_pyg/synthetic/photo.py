r"""Camera effects of the ``"real"`` render style: linear radiance -> an 8-bit panorama.

Per panorama (all drawn from its own random stream): the blurred shadow of the tripod on the
floor around the nadir, white balance (mostly warm, as under indoor light), auto-exposure on the
median luminance with a random bias, a filmic tone curve that saturates windows and lamps, the
sRGB-like gamma, an S-shaped contrast curve, the tripod itself (a dark, slightly ragged disc
over the nadir with three legs, as in every ZInD capture), a slight optical blur and sensor
noise. The writer's JPEG encoding follows.
"""
from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter

from ..geometry.frames import column_azimuths, floor_range_from_boundary, row_to_elevation

_LUMA = np.float32([0.2126, 0.7152, 0.0722])


def develop(
    radiance: np.ndarray, camera_height: float, rng: np.random.Generator | None
) -> np.ndarray:
    """Develop linear ``radiance [H, W, 3]`` (float32) into RGB ``[H, W, 3]`` uint8.

    Args:
        radiance: from :func:`.shading.render_real_linear`.
        camera_height: metres (the tripod's shadow on the floor scales with it).
        rng: this panorama's camera draws; ``None`` develops with fixed middle settings, no
            tripod, blur or noise.
    """
    hgt, wid, _ = radiance.shape
    elev = row_to_elevation(np.arange(hgt) + 0.5, hgt)  # [H] radians, + up
    img = radiance.astype(np.float32, copy=True)
    if rng is None:
        wb, bias, white, contrast = np.float32([1.05, 1.0, 0.92]), 0.6, 2.5, 0.3
        blur, noise = 0.0, 0.0
        tripod = None
    else:
        if rng.random() < 0.75:
            wb = np.float32([rng.uniform(1.0, 1.15), 1.0, rng.uniform(0.78, 0.98)])
        else:
            wb = rng.uniform(0.92, 1.08, 3).astype(np.float32)
        bias, white = rng.uniform(0.3, 0.7), rng.uniform(1.5, 3.5)
        contrast = rng.uniform(0.1, 0.6)
        blur = rng.uniform(0.3, 0.9) * wid / 256
        noise = rng.uniform(0.002, 0.012)
        tripod = (rng.uniform(0.25, 0.6), rng.uniform(0.25, 0.6), rng.uniform(0.13, 0.17),
                  rng.uniform(0, 2 * np.pi), rng.uniform(0.02, 0.1), rng.integers(0, 2**31))
        # The tripod's soft shadow on the floor, a function of the floor distance to the camera.
        dist = np.where(elev < 0, floor_range_from_boundary(np.minimum(elev, -1e-3), camera_height), np.inf)
        shadow = 1 - tripod[0] * np.exp(-((dist / tripod[1]) ** 2))
        img *= shadow.astype(np.float32)[:, None, None]
    img *= wb
    lum = img[..., 0] * _LUMA[0] + img[..., 1] * _LUMA[1] + img[..., 2] * _LUMA[2]  # no BLAS
    img *= np.float32(bias / max(float(np.median(lum)), 1e-3))
    # Extended Reinhard: a soft shoulder that reaches 1 at ``white``; then gamma 1 / 2.2.
    img = img * (1 + img / np.float32(white**2)) / (1 + img)
    img = (np.clip(img, 0, 1).astype(np.float64) ** (1 / 2.2)).astype(np.float32)
    img += np.float32(contrast) * (img * img * (3 - 2 * img) - img)  # an S-curve: camera contrast
    if tripod is not None:
        _tripod(img, elev, tripod)
    if blur > 0:
        img = gaussian_filter(img, (blur, blur, 0), mode=("nearest", "wrap", "nearest"), truncate=3.0)
    if noise > 0:
        img += rng.standard_normal(img.shape, dtype=np.float32) * np.float32(noise)
    return (np.clip(img, 0, 1) * 255 + 0.5).astype(np.uint8)


def _tripod(img: np.ndarray, elev: np.ndarray, params: tuple) -> None:
    """Paint the tripod over the nadir of ``img [H, W, 3]`` in place."""
    _, _, radius, leg0, shade, key = params
    hgt, wid, _ = img.shape
    az = column_azimuths(wid)
    # Angular radius (from the nadir) of the dark body in each column: a disc with a ragged rim
    # and three legs reaching further out.
    legs = sum(np.exp(-((np.angle(np.exp(1j * (az - leg0 - j * 2 * np.pi / 3))) / 0.05) ** 2))
               for j in range(3))
    ragged = 0.006 * np.sin(az * 7 + key % 13) + 0.004 * np.sin(az * 17 + key % 7)
    rim = np.float32(radius + 0.07 * legs + ragged)  # [W] radians
    off_nadir = (elev + np.pi / 2).astype(np.float32)  # [H]
    edge = np.clip((rim[None] - off_nadir[:, None]) / np.float32(0.012) + 0.5, 0, 1)  # [H, W]
    dark = np.float32(shade) * (0.6 + 0.4 * off_nadir / max(radius, 1e-3))[:, None]
    img *= (1 - edge)[..., None]
    img += (edge * np.minimum(dark, 0.25).astype(np.float32))[..., None]
