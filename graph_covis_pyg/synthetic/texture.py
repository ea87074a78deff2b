r"""Texture primitives shared by both render styles (:mod:`.render`, :mod:`.materials`).

Colours are float32 RGB in ``[0, 1]``. Every transcendental function goes through float64
(:func:`stable_sin`), so that a seed renders the same bytes on every CPU.
"""
from __future__ import annotations

import numpy as np

__all__ = ["hsv", "hash01", "frac", "stable_sin"]


def hsv(h: np.ndarray, s: np.ndarray, v: np.ndarray) -> np.ndarray:
    """HSV (each ``[...]`` in ``[0, 1]``) to RGB ``[..., 3]`` float32."""
    h, s, v = np.broadcast_arrays(np.asarray(h, float), np.asarray(s, float), np.asarray(v, float))
    k = np.stack([(5 + h * 6) % 6, (3 + h * 6) % 6, (1 + h * 6) % 6], -1)
    rgb = v[..., None] - v[..., None] * s[..., None] * np.clip(np.minimum(k, 4 - k), 0, 1)
    return rgb.astype(np.float32)


_M1, _M2, _M3 = np.uint32(0x8DA6B343), np.uint32(0xD8163841), np.uint32(0xCB1AB31F)


def hash01(i: np.ndarray, j: np.ndarray, key: np.ndarray | int) -> np.ndarray:
    """A float32 in ``[0, 1)`` per integer cell ``(i, j)`` and key (a cheap integer hash)."""
    h = (i.astype(np.uint32) * _M1) ^ (j.astype(np.uint32) * _M2)
    h ^= np.asarray(key).astype(np.uint32) * _M3
    h ^= h >> np.uint32(15)
    h *= np.uint32(0x2C1B3C6D)
    h ^= h >> np.uint32(12)
    return (h >> np.uint32(8)).astype(np.float32) * np.float32(1.0 / (1 << 24))


def frac(x: np.ndarray) -> np.ndarray:
    """Fractional part ``x - floor(x)`` (in ``[0, 1)``, ``x``'s dtype)."""
    return x - np.floor(x)


def stable_sin(x: np.ndarray) -> np.ndarray:
    """``sin(x)`` computed in float64 and returned in ``x``'s float type (float32 stays float32).

    numpy's float32 transcendental kernels (``sin``, ``power``) are SIMD code whose last bits
    differ between CPUs (an AVX-512 machine takes other paths than an AVX2 one), so float32
    textures rendered on two machines differed in a few pixels; float64 results rounded to float32
    agree on every CPU (unless a float64 result lies within its last-bit error of a float32
    rounding boundary, which is rare), so a seed renders the same bytes everywhere. Every transcendental function of the
    renderer goes through float64 this way (``tests/synthetic/test_render.py`` checks it).
    """
    x = np.asarray(x)
    out = np.sin(x.astype(np.float64))
    return out.astype(np.float32) if x.dtype == np.float32 else out
