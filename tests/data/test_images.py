"""Tests of graph_covis_pyg.data.images: decoding, resizing and validating panoramas."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from graph_covis_pyg.data import ZindFormatError, check_pano_image, load_pano
from graph_covis_pyg.testing import zind_sample_root

SAMPLE = zind_sample_root()


def _two_colour_image(width: int, height: int) -> Image.Image:
    """Left half red, right half blue: catches transposed axes and swapped channels."""
    arr = np.zeros((height, width, 3), dtype=np.uint8)
    arr[:, : width // 2, 0] = 255
    arr[:, width // 2 :, 2] = 255
    return Image.fromarray(arr)


@pytest.mark.parametrize("suffix", [".png", ".jpg"])
def test_load_pano_shape_dtype_and_layout(tmp_path: Path, suffix: str) -> None:
    path = tmp_path / f"pano{suffix}"
    _two_colour_image(64, 32).save(path)
    img = load_pano(path, 8)
    assert img.shape == (3, 8, 16) and img.dtype == np.uint8
    # Channels first, columns along the last axis: red on the left, blue on the right.
    assert img[0, :, :6].min() > 200 and img[2, :, :6].max() < 60
    assert img[2, :, -6:].min() > 200 and img[0, :, -6:].max() < 60


def test_load_pano_converts_grayscale_to_rgb_and_upsamples(tmp_path: Path) -> None:
    path = tmp_path / "gray.png"
    Image.fromarray(np.full((10, 20), 77, dtype=np.uint8), mode="L").save(path)
    img = load_pano(path, 16)
    assert img.shape == (3, 16, 32)
    assert np.all(img == 77)


def test_one_pixel_off_aspect_is_accepted(tmp_path: Path) -> None:
    path = tmp_path / "odd.png"
    _two_colour_image(65, 32).save(path)
    assert check_pano_image(path) == (65, 32)
    assert load_pano(path, 4).shape == (3, 4, 8)


def test_check_pano_image_returns_size(tmp_path: Path) -> None:
    path = tmp_path / "p.jpg"
    _two_colour_image(40, 20).save(path)
    assert check_pano_image(path) == (40, 20)


def test_not_two_to_one_raises_naming_file(tmp_path: Path) -> None:
    path = tmp_path / "square.png"
    _two_colour_image(48, 32).save(path)
    for fn in (check_pano_image, lambda p: load_pano(p, 8)):
        with pytest.raises(ZindFormatError, match="2:1") as exc:
            fn(path)
        assert str(path) in str(exc.value) and "48x32" in str(exc.value)


def test_corrupt_bytes_raise_naming_file(tmp_path: Path) -> None:
    path = tmp_path / "garbage.jpg"
    path.write_bytes(b"this is not an image" * 10)
    for fn in (check_pano_image, lambda p: load_pano(p, 8)):
        with pytest.raises(ZindFormatError, match="unreadable or corrupt") as exc:
            fn(path)
        assert str(path) in str(exc.value)


def test_truncated_jpeg_passes_header_check_but_fails_to_load(tmp_path: Path) -> None:
    full = tmp_path / "full.jpg"
    rng = np.random.default_rng(0)
    Image.fromarray(rng.integers(0, 255, (64, 128, 3), dtype=np.uint8)).save(full, quality=95)
    data = full.read_bytes()
    path = tmp_path / "truncated.jpg"
    path.write_bytes(data[: len(data) // 2])
    assert check_pano_image(path) == (128, 64)  # the header is intact
    with pytest.raises(ZindFormatError, match="unreadable or corrupt") as exc:
        load_pano(path, 16)
    assert str(path) in str(exc.value)


def test_missing_file_raises_naming_file(tmp_path: Path) -> None:
    path = tmp_path / "nope.jpg"
    for fn in (check_pano_image, lambda p: load_pano(p, 8)):
        with pytest.raises(ZindFormatError, match="not found") as exc:
            fn(path)
        assert str(path) in str(exc.value)


@pytest.mark.parametrize("height", [0, -4, 2.5, True])
def test_bad_height_raises(tmp_path: Path, height: object) -> None:
    path = tmp_path / "p.png"
    _two_colour_image(8, 4).save(path)
    with pytest.raises(ValueError, match="positive integer"):
        load_pano(path, height)  # type: ignore[arg-type]


def test_sample_pano_loads_downscaled() -> None:
    path = SAMPLE / "000" / "panos" / "floor_01_partial_room_06_pano_12.jpg"
    if not path.is_file():
        zind_sample_root(skip=True)
    assert check_pano_image(path) == (2048, 1024)
    img = load_pano(path, 64)
    assert img.shape == (3, 64, 128) and img.dtype == np.uint8
    # A real photo: not constant, and not clipped to black.
    assert img.std() > 10 and img.mean() > 30


# ---------------------------------------------------------------------------
# Images that cannot be right: not a file, too small, too large, modes
# ---------------------------------------------------------------------------
def test_a_folder_or_fifo_is_not_a_file_not_missing(tmp_path: Path) -> None:
    import os

    (tmp_path / "dir.jpg").mkdir()
    os.mkfifo(tmp_path / "fifo.jpg")  # opening it would block: refused from its stat
    for name, what in (("dir.jpg", "a folder"), ("fifo.jpg", "a FIFO")):
        for call in (check_pano_image, lambda p: load_pano(p, 8)):
            with pytest.raises(ZindFormatError, match=f"{name}: not a file \\({what}\\)"):
                call(tmp_path / name)


@pytest.mark.parametrize("size", [(1, 1), (2, 1), (3, 1), (6, 3)])
def test_images_below_the_minimum_height_are_refused(tmp_path: Path, size: tuple[int, int]) -> None:
    from graph_covis_pyg.data.images import MIN_PANO_HEIGHT

    path = tmp_path / "tiny.png"
    Image.new("RGB", size).save(path)  # 1x1 and 2x1 are 2:1 within the 1 px tolerance
    with pytest.raises(ZindFormatError, match="too small"):
        check_pano_image(path)
    assert size[1] < MIN_PANO_HEIGHT
    Image.new("RGB", (8, 4)).save(path)
    assert check_pano_image(path) == (8, 4)
    with pytest.raises(ZindFormatError, match="8x4 px is too small; at least 64x32") as info:
        check_pano_image(path, min_height=32)
    assert str(info.value) == f"{path}: panorama of 8x4 px is too small; at least 64x32 is needed"


def test_sixteen_bit_grayscale_is_scaled_not_clipped_to_white(tmp_path: Path) -> None:
    ramp = np.tile(np.linspace(0, 65535, 64).astype(np.uint16), (32, 1))  # 0 .. 65535 left to right
    path = tmp_path / "g16.png"
    Image.fromarray(ramp).save(path)
    assert Image.open(path).mode.startswith("I")
    img = load_pano(path, 32)  # no resize: the values themselves
    expect = np.round(ramp / 257).astype(np.int64)
    assert img.shape == (3, 32, 64) and (img[0] == img[2]).all()
    assert np.abs(img[0].astype(np.int64) - expect).max() <= 1
    assert img[0, 0, 0] == 0 and img[0, 0, -1] == 255 and 120 < img[0, 0, 32] < 136


def test_32_bit_integer_pixels_within_16_bits_are_scaled_else_refused(tmp_path: Path) -> None:
    path = tmp_path / "i32.tif"
    Image.fromarray(np.full((16, 32), 65535, dtype=np.int32), mode="I").save(path)
    assert (load_pano(path, 16) == 255).all()
    Image.fromarray(np.full((16, 32), 70000, dtype=np.int32), mode="I").save(path)
    with pytest.raises(ZindFormatError, match="outside 0..65535"):
        load_pano(path, 16)


def test_float_pixels_are_refused_from_the_header(tmp_path: Path) -> None:
    path = tmp_path / "f.tif"
    Image.fromarray(np.full((16, 32), 0.5, dtype=np.float32)).save(path)
    with pytest.raises(ZindFormatError, match="pixel mode 'F'"):
        check_pano_image(path)


@pytest.mark.parametrize("mode,fmt,colour", [
    ("P", "png", (200, 40, 10)), ("1", "png", (255, 255, 255)), ("LA", "png", (90, 90, 90)),
    ("RGBA", "png", (10, 120, 250)), ("CMYK", "jpeg", None), ("L", "png", (77, 77, 77)),
])
def test_every_other_mode_converts_to_its_rgb_colour(tmp_path: Path, mode: str, fmt: str, colour) -> None:
    rgb = Image.new("RGB", (32, 16), colour or (255, 0, 0))
    if mode == "P":
        img = rgb.convert("P", palette=Image.Palette.ADAPTIVE)
    elif mode == "1":
        img = Image.new("1", (32, 16), 1)
    elif mode in ("LA", "L"):
        img = Image.new(mode, (32, 16), (colour[0], 255) if mode == "LA" else colour[0])
    elif mode == "RGBA":
        img = Image.new("RGBA", (32, 16), (*colour, 128))  # alpha dropped, colour kept
    else:
        img = Image.new("CMYK", (32, 16), (0, 255, 255, 0))  # pure red in CMYK
        colour = (255, 0, 0)
    path = tmp_path / f"img.{fmt}"
    img.save(path)
    assert Image.open(path).mode == mode
    out = load_pano(path, 16)
    assert np.abs(out.reshape(3, -1).T.astype(int) - np.array(colour)).max() <= 3, (mode, out[:, 0, 0])


def test_huge_images_are_refused_in_one_line_without_pillow_warnings(tmp_path: Path) -> None:
    import warnings

    from graph_covis_pyg.data.images import MAX_PANO_PIXELS

    path = tmp_path / "huge.png"
    Image.new("1", (16000, 8000)).save(path)  # 128 megapixels, above Pillow's bomb warning threshold
    assert 16000 * 8000 > MAX_PANO_PIXELS
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a DecompressionBombWarning would raise here
        for call in (check_pano_image, lambda p: load_pano(p, 8)):
            with pytest.raises(ZindFormatError, match="image too large \\(16000x8000 px") as info:
                call(path)
            assert "\n" not in str(info.value)
    Image.new("1", (30000, 15000)).save(path)  # above Pillow's DecompressionBombError threshold
    with pytest.raises(ZindFormatError, match="image too large"):
        check_pano_image(path)
