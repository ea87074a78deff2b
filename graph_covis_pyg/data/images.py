"""Equirectangular panorama images: cheap header checks and decoding to ``[3, H, 2H]`` uint8.

What is refused, from the header alone (:func:`check_pano_image`), before any pixel is decoded:

- a path that is not a regular file (missing, a folder, a FIFO or device);
- an image that is not 2:1 (±1 px), smaller than :data:`MIN_PANO_HEIGHT` rows (the caller may
  ask for more, e.g. ``graph-covis predict`` asks for the model input's height) or larger than
  :data:`MAX_PANO_PIXELS` pixels;
- a pixel mode without a colour meaning (:data:`REFUSED_MODES`: 32-bit float, LAB, HSV, ...).

Every other mode Pillow opens is decoded to 8-bit RGB: 16-bit grayscale (``I;16``, and ``I``
within ``0..65535``) is scaled by ``255 / 65535`` (not clipped, which reads it as white); palette,
bilevel, CMYK, YCbCr and the alpha modes through Pillow's conversion (alpha dropped).

Conventions (column <-> azimuth): :mod:`graph_covis_pyg.geometry.frames`.
"""
from __future__ import annotations

import contextlib
import stat
import warnings
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from PIL import Image, UnidentifiedImageError

from ..errors import ZindFormatError

__all__ = ["MIN_PANO_HEIGHT", "MAX_PANO_PIXELS", "REFUSED_MODES", "check_pano_image", "load_pano"]

# Errors Pillow raises on unreadable files: truncated data and broken chunks surface as
# OSError, some plugins still raise SyntaxError or ValueError, huge images a bomb error.
_PIL_ERRORS = (OSError, SyntaxError, ValueError, UnidentifiedImageError, Image.DecompressionBombError)

# Stitched panoramas are sometimes one pixel off 2:1 (odd widths); accept that.
_ASPECT_TOLERANCE_PX = 1

#: Smallest panorama height (rows) accepted anywhere: 8×4, the smallest the synthetic
#: generator writes (``--width 8``). Below it a panorama has no rows for ceiling, wall and
#: floor, and 1×1 or 2×1 would pass the 2:1 check within its ±1 px tolerance.
MIN_PANO_HEIGHT = 4

#: Largest panorama accepted, in pixels: 12288×6144 (75.5 megapixels), above the 11K
#: (11968×5984) of today's highest-resolution 360° cameras and below Pillow's decompression-bomb
#: threshold (89.5 megapixels), so that Pillow never warns. A 2:1 RGB image of this size is
#: 226 MB decoded; the models read at most 512×1024.
MAX_PANO_PIXELS = 12288 * 6144

#: Pillow modes refused: no defined colour range (32-bit float) or no RGB conversion that keeps
#: the colours (LAB, HSV, premultiplied ``La``).
REFUSED_MODES = ("F", "LAB", "HSV", "La")
_SIXTEEN_BIT = ("I;16", "I;16L", "I;16B", "I;16N")


def _check_file(path: Path) -> None:
    """Refuse a path that is not a regular file, before anything opens it (a FIFO would block)."""
    try:
        st = path.stat()
    except FileNotFoundError:
        raise ZindFormatError(f"{path}: image file not found") from None
    except (OSError, ValueError) as exc:  # permission, a NUL byte in the name, a loop of links
        raise ZindFormatError(f"{path}: cannot read the image file ({getattr(exc, 'strerror', None) or exc})") from None
    if not stat.S_ISREG(st.st_mode):
        what = "a folder" if stat.S_ISDIR(st.st_mode) else "a FIFO" if stat.S_ISFIFO(st.st_mode) else "a special file"
        raise ZindFormatError(f"{path}: not a file ({what}); give an image file")


@contextlib.contextmanager
def _open(path: Path) -> Iterator[Image.Image]:
    """``Image.open`` with Pillow's decompression-bomb warning silenced and its error turned into
    the size refusal: :data:`MAX_PANO_PIXELS` is checked from the header instead."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", Image.DecompressionBombWarning)
        try:
            img = Image.open(path)
        except Image.DecompressionBombError as exc:
            raise ZindFormatError(f"{path}: image too large (over {MAX_PANO_PIXELS / 1e6:.1f} megapixels, "
                                  f"{exc}); resize it to at most 12288x6144") from None
    with img:
        yield img


def _check_header(path: Path, img: Image.Image, min_height: int) -> tuple[int, int]:
    width, height = img.size
    if height <= 0 or abs(width - 2 * height) > _ASPECT_TOLERANCE_PX:
        raise ZindFormatError(
            f"{path}: not a 2:1 equirectangular panorama (width must be 2 x height "
            f"within {_ASPECT_TOLERANCE_PX} px), got {width}x{height}"
        )
    if height < min_height:
        raise ZindFormatError(f"{path}: panorama of {width}x{height} px is too small; at least "
                              f"{2 * min_height}x{min_height} is needed")
    if width * height > MAX_PANO_PIXELS:
        raise ZindFormatError(f"{path}: image too large ({width}x{height} px, {width * height / 1e6:.1f} "
                              f"megapixels; at most {MAX_PANO_PIXELS / 1e6:.1f}); resize it to at most 12288x6144")
    if img.mode in REFUSED_MODES:
        raise ZindFormatError(f"{path}: pixel mode {img.mode!r} has no RGB meaning this reader keeps "
                              "(save it as 8- or 16-bit RGB or grayscale)")
    return width, height


def check_pano_image(path: str | Path, *, min_height: int = MIN_PANO_HEIGHT) -> tuple[int, int]:
    """Check that ``path`` is a readable 2:1 image from its header only (no full decode).

    Args:
        path: the image file.
        min_height: fewest rows accepted (default: :data:`MIN_PANO_HEIGHT`).

    Returns:
        ``(width, height)`` in pixels.

    Raises:
        ZindFormatError: naming the file, when it is missing or not a regular file, not an image
            Pillow can identify, not 2:1 (±1 px), under ``min_height`` rows, over
            :data:`MAX_PANO_PIXELS` pixels, or in a mode of :data:`REFUSED_MODES`.
    """
    path = Path(path)
    _check_file(path)
    try:
        # Image.open reads the header only; pixel data is decoded on load().
        with _open(path) as img:
            return _check_header(path, img, min_height)
    except ZindFormatError:  # a ValueError too: ours, already one line naming the file
        raise
    except _PIL_ERRORS as exc:
        raise ZindFormatError(f"{path}: unreadable or corrupt image ({exc})") from exc


def _to_rgb(img: Image.Image, path: Path) -> Image.Image:
    """``img`` as 8-bit RGB (16-bit grayscale scaled, not clipped)."""
    if img.mode == "RGB":
        return img
    if img.mode in _SIXTEEN_BIT or img.mode == "I":
        arr = np.asarray(img)
        if img.mode == "I" and arr.size and (arr.min() < 0 or arr.max() > 65535):
            raise ZindFormatError(f"{path}: 32-bit integer pixels outside 0..65535 have no defined range "
                                  "(save it as 8- or 16-bit)")
        gray = ((arr.astype(np.uint32) * 255 + 32767) // 65535).astype(np.uint8)
        return Image.fromarray(gray, mode="L").convert("RGB")
    return img.convert("RGB")


def load_pano(path: str | Path, height: int) -> np.ndarray:
    """Decode an equirectangular panorama and resize it to ``height x 2 height``.

    Args:
        path: image file (any format and mode Pillow reads but :data:`REFUSED_MODES`; converted
            to 8-bit RGB).
        height: output height ``H`` in pixels (> 0).

    Returns:
        ``[3, H, 2H]`` uint8 RGB, channels first.

    Raises:
        ZindFormatError: naming the file, as :func:`check_pano_image`, and when it is corrupt or
            truncated.
        ValueError: when ``height`` is not a positive integer.
    """
    if isinstance(height, bool) or not isinstance(height, (int, np.integer)) or height <= 0:
        raise ValueError(f"height must be a positive integer, got {height!r}")
    height = int(height)
    path = Path(path)
    _check_file(path)
    size = (2 * height, height)
    try:
        with _open(path) as img:
            _check_header(path, img, MIN_PANO_HEIGHT)
            # JPEG draft mode decodes at 1/2, 1/4 or 1/8 scale (never below `size`): an
            # area-like reduction that makes small training inputs several times cheaper.
            img.draft("RGB", size)
            if img.mode in ("RGB", "L") and img.size != size:
                # Resize first, then convert: one full-size copy in memory, not two. Pillow's
                # BILINEAR widens its kernel when shrinking, so it antialiases.
                rgb = _to_rgb(img.resize(size, Image.Resampling.BILINEAR), path)
            else:
                rgb = _to_rgb(img, path)
                if rgb.size != size:
                    rgb = rgb.resize(size, Image.Resampling.BILINEAR)
            arr = np.asarray(rgb, dtype=np.uint8)
    except ZindFormatError:
        raise
    except _PIL_ERRORS as exc:
        raise ZindFormatError(f"{path}: unreadable or corrupt image ({exc})") from exc
    return np.ascontiguousarray(arr.transpose(2, 0, 1))
