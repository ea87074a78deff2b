import os

import numpy as np
import pytest
import torch
from PIL import Image

from graph_covis_pyg.data.feature_cache import (
    PhotometricConfig,
    TrunkFeatureCache,
    photometric_variant,
    stack_taps,
)
from graph_covis_pyg.models.config import FeatureConfig
from graph_covis_pyg.nn.features import FeatureExtractor, roll_trunk_features

pytest.importorskip("timm")
torch.set_num_threads(1)
H = 64


def _psi(seed: int = 0, **kw) -> FeatureExtractor:
    torch.manual_seed(seed)
    args = dict(FeatureConfig().to_dict(), backbone="efficientnet_lite0", first_stage="layer2",
                last_stage="layer3", image_height=H, num_columns=32, num_layers=1, freeze_trunk=True)
    args.update(kw)
    return FeatureExtractor(**args).eval()


@pytest.fixture(scope="module")
def psi():
    return _psi()


def _write_pano(path, seed: int) -> None:
    # Random pixels, stored losslessly (PNG).
    rng = np.random.default_rng(seed)
    img = rng.integers(0, 256, (H, 2 * H, 3), dtype=np.uint8)
    Image.fromarray(img).save(path)


@pytest.fixture()
def panos(tmp_path):
    paths = []
    for i in range(3):
        p = tmp_path / f"pano_{i}.png"
        _write_pano(p, i)
        paths.append(p)
    return paths


def _close16(a, b):
    # float16 storage: relative error ~1e-3 of the values' scale.
    torch.testing.assert_close(a.float(), b.float(), atol=2e-3 * float(b.abs().max()) + 1e-3, rtol=0)


def test_photometric_variant_deterministic_and_in_range():
    img = torch.randint(0, 256, (3, 8, 16), dtype=torch.uint8)
    a = photometric_variant(img, [0, 7, 1])
    torch.testing.assert_close(a, photometric_variant(img, [0, 7, 1]), rtol=0, atol=0)
    assert a.dtype == torch.float32 and a.min() >= 0 and a.max() <= 1
    assert (a - photometric_variant(img, [0, 7, 2])).abs().max() > 0.01
    # With every range collapsed to the identity the image comes back unchanged.
    ident = PhotometricConfig(gain=(1, 1), exposure=(1, 1), gamma=(1, 1), noise=(0, 0))
    torch.testing.assert_close(photometric_variant(img, 3, ident), img.float() / 255)
    # A pure gain of 0.5 on a mid-grey image halves it.
    half = PhotometricConfig(gain=(0.5, 0.5), exposure=(1, 1), gamma=(1, 1), noise=(0, 0))
    torch.testing.assert_close(photometric_variant(torch.full((3, 2, 4), 0.5), 0, half), torch.full((3, 2, 4), 0.25))


def test_cache_matches_trunk_on_each_variant(psi, panos, tmp_path):
    cache = TrunkFeatureCache(psi, tmp_path / "cache", num_variants=3, seed=5)
    taps = cache.get(panos[0])
    assert [tuple(t.shape) for t in taps] == [(3, 40, 8, 16), (3, 112, 4, 8)]
    assert all(t.dtype == torch.float16 for t in taps)
    assert cache.bytes_per_pano == 2 * 3 * (40 * 8 * 16 + 112 * 4 * 8)
    imgs = cache.variant_images(panos[0])
    assert imgs.shape == (3, 3, H, 2 * H)
    # Variant 0 is the image itself, as ψ would read it from disk.
    from graph_covis_pyg.data.images import load_pano

    torch.testing.assert_close(imgs[0], torch.from_numpy(load_pano(panos[0], H)).float() / 255)
    assert (imgs[1] - imgs[0]).abs().mean() > 0.01 and (imgs[2] - imgs[1]).abs().mean() > 0.01
    with torch.no_grad():
        ref = psi.trunk_features(imgs)
    for t, r in zip(taps, ref):
        _close16(t, r)
    # The per-variant taps feed the rest of ψ.
    with torch.no_grad():
        out = psi.forward_from_trunk(stack_taps([cache.sample(panos[0], v) for v in range(3)]))
        torch.testing.assert_close(out, psi.forward_from_trunk(ref), atol=0.05, rtol=0.05)


def test_cache_reads_disk_without_recomputing(psi, panos, tmp_path, monkeypatch):
    a = TrunkFeatureCache(psi, tmp_path / "cache", num_variants=2, seed=1)
    assert a.build(panos) == 3
    assert a.build(panos) == 0
    assert len(list((tmp_path / "cache").glob("*.pt"))) == 3
    b = TrunkFeatureCache(psi, tmp_path / "cache", num_variants=2, seed=1)  # fresh memory

    def boom(*args, **kw):
        raise AssertionError("recomputed")

    monkeypatch.setattr(psi, "trunk_features", boom)
    for p in panos:
        for x, y in zip(a.get(p), b.get(p)):
            torch.testing.assert_close(x, y, rtol=0, atol=0)
    monkeypatch.undo()
    # build() batches several panoramas per forward; get() computes one: same features.
    c = TrunkFeatureCache(psi, None, num_variants=2, seed=1)
    for x, y in zip(a.get(panos[2]), c.get(panos[2])):
        _close16(x, y)


def test_cache_key_tracks_image_trunk_and_recipe(psi, panos, tmp_path):
    cache = TrunkFeatureCache(psi, tmp_path / "cache", num_variants=2)
    k0 = cache.key(panos[0])
    first = cache.get(panos[0])[0].clone()
    assert TrunkFeatureCache(psi, tmp_path / "cache", num_variants=2).key(panos[0]) == k0
    assert TrunkFeatureCache(psi, tmp_path / "cache", num_variants=3).key(panos[0]) != k0
    assert TrunkFeatureCache(psi, tmp_path / "cache", num_variants=2, seed=1).key(panos[0]) != k0
    assert TrunkFeatureCache(_psi(seed=1), tmp_path / "cache", num_variants=2).key(panos[0]) != k0
    # Same content at another path: same key (content-addressed).
    other = tmp_path / "copy.png"
    other.write_bytes(panos[0].read_bytes())
    assert cache.key(other) == k0
    # New content at the same path: new key, new features.
    _write_pano(panos[0], 99)
    st = panos[0].stat()
    os.utime(panos[0], ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))  # a later mtime, whatever the clock
    assert cache.key(panos[0]) != k0
    assert (cache.get(panos[0])[0].float() - first.float()).abs().max() > 0.01


def test_seed_makes_variants_reproducible(psi, panos, tmp_path):
    a = TrunkFeatureCache(psi, tmp_path / "a", num_variants=3, seed=4).get(panos[1])
    b = TrunkFeatureCache(psi, tmp_path / "b", num_variants=3, seed=4).get(panos[1])
    c = TrunkFeatureCache(psi, tmp_path / "c", num_variants=3, seed=5).get(panos[1])
    torch.testing.assert_close(a[0], b[0], rtol=0, atol=0)
    torch.testing.assert_close(a[0][0], c[0][0], rtol=0, atol=0)  # variant 0: the original
    assert (a[0][1].float() - c[0][1].float()).abs().max() > 0.01


def test_damaged_file_is_recomputed(psi, panos, tmp_path):
    cache = TrunkFeatureCache(psi, tmp_path / "cache", num_variants=2)
    good = cache.get(panos[0])
    file = cache.file(panos[0])
    file.write_bytes(b"not a torch file")
    again = TrunkFeatureCache(psi, tmp_path / "cache", num_variants=2).get(panos[0])
    for x, y in zip(good, again):
        torch.testing.assert_close(x, y, rtol=0, atol=0)
    assert TrunkFeatureCache(psi, tmp_path / "cache", num_variants=2)._read(file) is not None


@pytest.mark.parametrize("shift", [16, 48, -32])
def test_roll_of_cached_taps_equals_recomputing_on_rolled_image(psi, panos, tmp_path, shift):
    cache = TrunkFeatureCache(psi, tmp_path / "cache", num_variants=2, seed=2)
    assert cache.roll_step == 16
    imgs = cache.variant_images(panos[1])
    for v in range(2):
        with torch.no_grad():
            ref = psi.trunk_features(torch.roll(imgs[v:v + 1], shift, dims=-1))
        for t, r in zip(cache.sample(panos[1], v, shift=shift), ref):
            _close16(t, r[0])
    # In float32 the roll is exact (circular trunk).
    with torch.no_grad():
        plain = psi.trunk_features(imgs[:1])
        rolled = psi.trunk_features(torch.roll(imgs[:1], shift, dims=-1))
    for a, b in zip(roll_trunk_features(plain, shift, psi.tap_strides), rolled):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=0)
    with pytest.raises(ValueError, match="multiple"):
        cache.sample(panos[1], 0, shift=8)
    with pytest.raises(ValueError, match="variant"):
        cache.sample(panos[1], 2)


def test_memory_limit_and_frozen_requirement(psi, panos):
    cache = TrunkFeatureCache(psi, None, num_variants=1, max_items=2)
    for p in panos:
        cache.get(p)
    assert len(cache) == 2
    with pytest.raises(ValueError, match="freeze_trunk"):
        TrunkFeatureCache(_psi(freeze_trunk=False))
