"""Training from cached frozen-trunk features (``TrainConfig.feature_cache``): the taps data path
gives the model what the images give it, rolls stay consistent with the labels, and ``train``
reuses the cache across runs."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from torch_geometric.loader import DataLoader

from graph_covis_pyg.data.cache import ImageCache
from graph_covis_pyg.data.feature_cache import TrunkFeatureCache
from graph_covis_pyg.data.groups import GroupDataset, build_group
from graph_covis_pyg.data.splits import load_split_spaces
from graph_covis_pyg.models import CoVisPose, CoVisPoseConfig, GraphCoVis, GraphCoVisConfig
from graph_covis_pyg.models.config import FeatureConfig
from graph_covis_pyg.nn.features import FeatureExtractor, flatten_taps, unflatten_taps
from graph_covis_pyg.testing import TINY_LITE0_MODEL
from graph_covis_pyg.training import TrainConfig, train
from graph_covis_pyg.training.checkpoint import load_checkpoint
from graph_covis_pyg.training.evaluate import batch_forward

LABELS = ("pose", "world_pose", "boundary", "covis", "corr", "score")


def _model(kind: str):
    torch.manual_seed(0)
    if kind == "covispose":
        return CoVisPose(CoVisPoseConfig.from_dict(TINY_LITE0_MODEL)).eval()
    return GraphCoVis(GraphCoVisConfig.from_dict(TINY_LITE0_MODEL)).eval()


def _datasets(root, model, mode, sizes, dtype=torch.float32, **kw):
    feat = model.features
    spaces = load_split_spaces(root, "train")
    images = ImageCache(feat.image_height)
    cache = TrunkFeatureCache(feat, None, num_variants=3, seed=0, dtype=dtype)
    common = dict(group_sizes=sizes, mode=mode, seed=1, groups_per_size=4, epoch_size=8, **kw)
    img_ds = GroupDataset(spaces, feat.num_columns, images, **common)
    tap_ds = GroupDataset(spaces, feat.num_columns, images, trunk_cache=cache, **common)
    return img_ds, tap_ds, cache


def _same_labels(a, b):
    for k in LABELS:
        torch.testing.assert_close(getattr(a, k), getattr(b, k), equal_nan=True, rtol=0, atol=0, msg=k)
    assert a.pano_id == b.pano_id


def test_flatten_taps_round_trip():
    shapes = [(3, 4, 8), (5, 2, 4)]
    taps = [torch.randn(2, *s) for s in shapes]
    flat = flatten_taps(taps)
    assert flat.shape == (2, 3 * 4 * 8 + 5 * 2 * 4)
    for a, b in zip(unflatten_taps(flat, shapes), taps):
        assert torch.equal(a, b)
    one = flatten_taps([t[1] for t in taps])  # one image: [C, h, w] per tap -> [F]
    assert torch.equal(one, flat[1])
    with pytest.raises(ValueError, match="flattened taps"):
        unflatten_taps(flat[:, 1:], shapes)


@pytest.mark.parametrize("kind,sizes", [("covispose", (2,)), ("graphcovis", (3,))])
def test_cached_taps_forward_equals_image_forward(tiny_root, kind, sizes):
    model = _model(kind)
    img_ds, tap_ds, _ = _datasets(tiny_root, model, "eval", sizes)
    assert len(tap_ds) == len(img_ds) > 1
    imgs = [img_ds[i] for i in range(len(img_ds))]
    taps = [tap_ds[i] for i in range(len(tap_ds))]
    for a, b in zip(imgs, taps):
        _same_labels(a, b)
        assert "img" not in b and b.taps.shape[0] == b.num_nodes and b.variant.eq(0).all()
    a, b = next(iter(DataLoader(imgs, batch_size=len(imgs)))), next(iter(DataLoader(taps, batch_size=len(taps))))
    with torch.no_grad():
        pa, pb = batch_forward(model, a), batch_forward(model, b)
    for k in ("pose", "boundary", "corr", "covis_logit"):
        torch.testing.assert_close(pb[k], pa[k], rtol=1e-5, atol=1e-5, msg=k)


def test_float16_cache_is_close_to_image_forward(tiny_root):
    model = _model("covispose")
    img_ds, tap_ds, _ = _datasets(tiny_root, model, "eval", (2,), dtype=torch.float16)
    a, b = img_ds[0], tap_ds[0]
    assert b.taps.dtype == torch.float16
    with torch.no_grad():
        pa, pb = model.forward_batch(a), model.forward_batch(b)
    scale = pa["pose"].abs().max()
    assert (pb["pose"] - pa["pose"]).abs().max() < 2e-2 * scale


def test_rolled_taps_equal_model_on_rolled_images(tiny_root):
    model = _model("graphcovis")
    _, tap_ds, cache = _datasets(tiny_root, model, "train", (3,))
    w = model.cfg.feature.num_columns
    step = tap_ds.roll_step
    # W = 16 columns on 64-pixel images: 4 px per column; the trunk's stride 16 px -> 4 columns
    assert step == 4 and cache.roll_step == 16
    seen_roll, seen_variant = False, False
    for idx in range(6):
        spec, rolls = tap_ds._draw(idx)
        assert all(k % step == 0 and 0 <= k < w for k in rolls)
        data = tap_ds[idx]
        space = tap_ds.spaces[spec.space]
        panos = [space.panos[p] for p in spec.panos]
        variants = data.variant.tolist()
        images = [cache.variant_images(p.image_path)[v].numpy() for p, v in zip(panos, variants)]
        ref = build_group(space, panos, w, images, rolls=rolls)  # rolls the images, re-derives labels
        _same_labels(ref, data)
        with torch.no_grad():
            psi_img = model.features(ref.img)
            psi_tap = model.features.forward_data(data)
            out_img, out_tap = model(ref), model(data)
        torch.testing.assert_close(psi_tap, psi_img, rtol=1e-5, atol=1e-5)
        for k in ("pose", "boundary", "corr", "covis_logit"):
            torch.testing.assert_close(out_tap[k], out_img[k], rtol=1e-5, atol=1e-5, msg=k)
        seen_roll |= any(rolls)
        seen_variant |= any(variants)
    assert seen_roll and seen_variant  # the draws exercised both augmentations


def _cfg(tmp_path, **kw):
    base = dict(kind="covispose", preset="lite0", epochs=1, epoch_size=4, batch_size=2, warmup_steps=1,
                val_groups_per_size=2, bf16=False, channels_last=True, model_overrides=TINY_LITE0_MODEL,
                feature_cache=str(tmp_path / "features"), feature_variants=2)
    base.update(kw)
    return TrainConfig(**base)


def test_train_from_feature_cache_reuses_it(tiny_root, tmp_path, monkeypatch):
    calls = []
    real = FeatureExtractor.trunk_features

    def counting(self, img):
        calls.append(img.shape[0])
        return real(self, img)

    monkeypatch.setattr(FeatureExtractor, "trunk_features", counting)
    cfg = _cfg(tmp_path)
    best = train(cfg, tiny_root, tmp_path / "run1", progress=False, max_steps_per_epoch=2)
    assert best.is_file() and (tmp_path / "run1" / "last.pt").is_file()
    ckpt = load_checkpoint(best, kind="covispose")
    assert ckpt["train_config"]["feature_cache"] == cfg.feature_cache and ckpt["step"] == 2
    assert np.isfinite(ckpt["history"][-1]["train_loss"])
    files = sorted((tmp_path / "features").glob("*.pt"))
    assert files and sum(calls) == 2 * len(files)  # every panorama once, 2 variants each
    # the frozen trunk did not train; the rest did
    torch.manual_seed(cfg.seed)
    fresh = CoVisPose(cfg.model_config())
    state = ckpt["model"]
    assert all(torch.equal(state[k], v) for k, v in fresh.state_dict().items() if k.startswith("features.trunk."))
    assert not torch.equal(state["pose_head.mlp.0.weight"], fresh.state_dict()["pose_head.mlp.0.weight"])

    calls.clear()
    train(cfg, tiny_root, tmp_path / "run2", progress=False, max_steps_per_epoch=1)
    assert calls == []  # the second run read every panorama from the cache
    assert sorted((tmp_path / "features").glob("*.pt")) == files


def test_graphcovis_trains_from_feature_cache(tiny_root, tmp_path):
    cfg = _cfg(tmp_path, kind="graphcovis", group_sizes=[3], channels_last=False)
    best = train(cfg, tiny_root, tmp_path / "g", progress=False, max_steps_per_epoch=1)
    assert load_checkpoint(best, kind="graphcovis")["step"] == 1


def test_unfrozen_trunk_is_refused(tmp_path):
    unfrozen = {**TINY_LITE0_MODEL, "feature": {**TINY_LITE0_MODEL["feature"], "freeze_trunk": False}}
    with pytest.raises(ValueError, match="TrainConfig.feature_cache"):
        _cfg(tmp_path, model_overrides=unfrozen)
    with pytest.raises(ValueError, match="TrainConfig.feature_cache"):
        TrainConfig(preset="cpu", feature_cache=str(tmp_path / "f"))  # ResNet-18, trained trunk
    with pytest.raises(ValueError, match="feature_variants"):
        _cfg(tmp_path, feature_variants=0)
    TrainConfig(preset="cpu")  # no cache: nothing to refuse


def test_lite0_preset():
    for cls in (CoVisPoseConfig, GraphCoVisConfig):
        cfg, cpu = cls.preset("lite0"), cls.preset("cpu")
        f = cfg.feature
        assert (f.backbone, f.first_stage, f.last_stage, f.image_height, f.num_columns, f.d_model) == (
            "efficientnet_lite0", "layer2", "layer3", 128, 32, 128)
        assert f.pretrained and f.freeze_trunk
        assert cfg.loss == cpu.loss and cfg.num_layers == cpu.num_layers and cfg.pose_hidden == cpu.pose_hidden
    assert FeatureConfig.preset("cpu") == FeatureConfig()  # the default stays the ResNet-18 one
    assert TrainConfig(preset="lite0").model_config() == CoVisPoseConfig.preset("lite0")
