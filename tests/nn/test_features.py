import copy
import math

import pytest
import torch
import torchvision

from graph_covis_pyg.models.config import FeatureConfig
from graph_covis_pyg.nn.features import FeatureExtractor, circular_resize_width, sinusoidal_encoding

torch.set_num_threads(1)


def _images(b: int, h: int, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.randint(0, 256, (b, 3, h, 2 * h), dtype=torch.uint8, generator=g)


def _small(**kw) -> FeatureExtractor:
    torch.manual_seed(0)
    args = dict(FeatureConfig.preset("cpu").to_dict(), image_height=64, num_columns=32)
    args.update(kw)
    return FeatureExtractor(**args).eval()


def test_cpu_preset_shape_and_uint8_equals_float():
    cfg = FeatureConfig.preset("cpu")
    m = FeatureExtractor.from_config(cfg).eval()
    img = _images(2, cfg.image_height)
    with torch.no_grad():
        out = m(img)
        out_f = m(img.float() / 255)
    assert out.shape == (2, cfg.num_columns, cfg.d_model)
    torch.testing.assert_close(out, out_f)
    assert "resnet18 to layer3" in str(m)


def test_paper_preset_shape():
    cfg = FeatureConfig.preset("paper")
    m = FeatureExtractor.from_config(cfg).eval()
    with torch.no_grad():
        out = m(_images(1, cfg.image_height))
    assert out.shape == (1, 256, 256)
    assert m.compressed_channels == cfg.compress_channels * (8 + 4 + 2 + 1)


@pytest.mark.parametrize("last_stage,stride", [("layer2", 8), ("layer3", 16)])
def test_roll_equivariance_of_compressed_columns(last_stage, stride):
    m = _small(last_stage=last_stage)
    img = _images(1, 64)
    cols_per_px = m.num_columns / img.shape[-1]
    with torch.no_grad():
        ref = m.compress(img)
        for k in (1, 3):
            shift = k * stride
            rolled = m.compress(torch.roll(img, shift, dims=-1))
            torch.testing.assert_close(rolled, torch.roll(ref, int(shift * cols_per_px), dims=-1), atol=1e-5, rtol=1e-4)


def test_roll_equivariance_fails_without_circular_trunk():
    # Negative control: zero padding in the trunk breaks equivariance near the image seam.
    m = _small(circular_backbone=False)
    img = _images(1, 64)
    with torch.no_grad():
        ref = m.compress(img)
        rolled = m.compress(torch.roll(img, 16, dims=-1))
    assert (rolled - torch.roll(ref, 4, dims=-1)).abs().max() > 1e-3


def test_circular_resize_width():
    x = torch.randn(2, 3, 8)
    y = circular_resize_width(x, 32)
    torch.testing.assert_close(circular_resize_width(torch.roll(x, 1, -1), 32), torch.roll(y, 4, -1))
    # Output column j's centre sits at input coordinate (j + 0.5) / 4 - 0.5 (column centres):
    # j = 2 -> 0.125 (between input 0 and 1), j = 0 -> -0.375 (wraps to between input 7 and 0).
    torch.testing.assert_close(y[..., 2], 0.875 * x[..., 0] + 0.125 * x[..., 1])
    torch.testing.assert_close(y[..., 0], 0.375 * x[..., 7] + 0.625 * x[..., 0])
    torch.testing.assert_close(circular_resize_width(torch.ones(1, 5), 20), torch.ones(1, 20))
    torch.testing.assert_close(circular_resize_width(x, 4), 0.5 * (x[..., 0::2] + x[..., 1::2]))


def test_sinusoidal_encoding_values():
    pe = sinusoidal_encoding(10, 6)
    assert pe.shape == (10, 6)
    assert pe[3, 0] == pytest.approx(math.sin(3.0))
    assert pe[3, 3] == pytest.approx(math.cos(3.0 / 10000 ** (2 / 6)), rel=1e-5)


def test_channels_last_by_default_and_equal_to_nchw():
    m = _small().eval()
    convs = [mod.weight for mod in m.modules() if isinstance(mod, torch.nn.Conv2d)]
    assert convs and all(w.is_contiguous(memory_format=torch.channels_last) for w in convs)
    img = _images(2, 64)
    with torch.no_grad():
        out = m(img)
        nchw = copy.deepcopy(m).to(memory_format=torch.contiguous_format)
        assert not nchw.trunk.conv1.weight.is_contiguous(memory_format=torch.channels_last)
        ref = nchw(img)
    torch.testing.assert_close(out, ref, rtol=1e-4, atol=1e-5)


def test_channels_last_and_bf16_autocast():
    m = _small()
    img = _images(2, 64)
    with torch.no_grad():
        ref = m(img)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            out = m(img)
    assert out.shape == ref.shape and torch.isfinite(out).all()
    err = (out.float() - ref).norm() / ref.norm()
    assert err < 0.05, f"bf16 relative error {err:.3f}"


def test_wrong_image_shape_raises():
    m = _small()
    with pytest.raises(ValueError, match=r"img: expected shape \[B, 3=3, H=64, W_img=128\]"):
        m(_images(1, 32))
    with pytest.raises(ValueError, match="img"):
        m(torch.zeros(3, 64, 128))


def test_load_backbone_weights(tmp_path):
    torch.manual_seed(1)
    resnet = torchvision.models.resnet18(weights=None)
    path = tmp_path / "r18.pt"
    torch.save(resnet.state_dict(), path)
    m = _small()
    assert not torch.equal(m.trunk.layer2[0].conv1.weight, resnet.layer2[0].conv1.weight)
    m.load_backbone_weights(path)
    torch.testing.assert_close(m.trunk.layer2[0].conv1.weight, resnet.layer2[0].conv1.weight, rtol=0, atol=0)
    torch.testing.assert_close(m.trunk.bn1.running_var, resnet.bn1.running_var, rtol=0, atol=0)
    m2 = _small(backbone_weights=path)
    torch.testing.assert_close(m2.trunk.layer2[0].conv1.weight, resnet.layer2[0].conv1.weight, rtol=0, atol=0)
    torch.save({"conv1.weight": resnet.conv1.weight}, path)
    with pytest.raises(ValueError, match="missing"):
        m.load_backbone_weights(path)


def test_bad_arguments_raise():
    with pytest.raises(ValueError, match="backbone"):
        _small(backbone="vgg16")
    with pytest.raises(ValueError, match="last_stage"):
        _small(last_stage="layer5")


def test_wrap_pad_width_equals_circular_pad_and_keeps_channels_last():
    import torch.nn.functional as F

    from graph_covis_pyg.nn.features import wrap_pad_width

    x = torch.randn(2, 3, 4, 6).contiguous(memory_format=torch.channels_last)
    y = wrap_pad_width(x, 2)
    torch.testing.assert_close(y, F.pad(x, (2, 2, 0, 0), mode="circular"), rtol=0, atol=0)
    assert y.is_contiguous(memory_format=torch.channels_last)


def _lite0(**kw) -> FeatureExtractor:
    pytest.importorskip("timm")
    torch.manual_seed(0)
    args = dict(FeatureConfig.preset("cpu").to_dict(), backbone="efficientnet_lite0", first_stage="layer2",
                last_stage="layer3", image_height=64, num_columns=32, freeze_trunk=True)
    args.update(kw)
    return FeatureExtractor(**args)


@pytest.mark.parametrize("backbone", ["resnet18", "efficientnet_lite0"])
def test_forward_equals_forward_from_trunk_features(backbone):
    m = _lite0() if backbone != "resnet18" else _small(first_stage="layer2", freeze_trunk=True)
    m.eval()
    img = _images(2, 64)
    with torch.no_grad():
        taps = m.trunk_features(img)
        out = m(img)
        torch.testing.assert_close(m.forward_from_trunk(taps), out, rtol=0, atol=0)
        # A float16 cache of the taps is accepted (cast to the weights' dtype).
        half = m.forward_from_trunk([t.half() for t in taps])
    assert [tuple(t.shape[1:]) for t in taps] == m.tap_shapes()
    assert half.dtype == torch.float32 and (half - out).abs().max() < 0.05 * out.abs().max()
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        for dtype in (torch.float16, torch.bfloat16, torch.float32):
            ac = m.forward_from_trunk([t.to(dtype) for t in taps]).float()
            assert (ac - out).norm() < 0.05 * out.norm()
    with pytest.raises(ValueError, match="feats"):
        m.forward_from_trunk(taps[:1])
    with pytest.raises(ValueError, match=r"feats\[1\]"):
        m.forward_from_trunk([taps[0], taps[0]])


def test_frozen_trunk_stays_eval_and_gets_no_gradient():
    m = _lite0().train()
    assert m.training and not m.trunk.training and m.height_compression.training
    assert not any(p.requires_grad for p in m.trunk.parameters())
    bn_before = m.trunk.blocks[2][0].bn1.running_mean.clone()
    m(_images(2, 64)).square().mean().backward()
    torch.testing.assert_close(m.trunk.blocks[2][0].bn1.running_mean, bn_before, rtol=0, atol=0)
    assert all(p.grad is None for p in m.trunk.parameters())
    assert m.height_compression[0][0].weight.grad is not None and m.input_proj.weight.grad is not None
    # An unfrozen trunk trains: gradients and BatchNorm statistics move.
    u = _lite0(freeze_trunk=False).train()
    u(_images(2, 64)).square().mean().backward()
    assert u.trunk.conv_stem.weight.grad is not None
    assert not torch.equal(u.trunk.blocks[2][0].bn1.running_mean, bn_before)


@pytest.mark.parametrize("shift", [16, 48])
def test_lite0_compressed_columns_roll_equivariance(shift):
    m = _lite0().eval()
    img = _images(1, 64)
    with torch.no_grad():
        ref = m.compress(img)
        rolled = m.compress(torch.roll(img, shift, dims=-1))
    cols = shift * m.num_columns // img.shape[-1]
    torch.testing.assert_close(rolled, torch.roll(ref, cols, -1), atol=1e-5, rtol=1e-4)
    assert m.roll_step == 16


def test_first_stage_selects_taps_and_keeps_state_dict_keys():
    m = _small(first_stage="layer2")
    assert m.tap_strides == (8, 16) and len(m.height_compression) == 2
    assert "layer2..layer3" in str(m)
    # The default (all stages from layer1) keeps the key layout of existing checkpoints.
    keys = set(_small().state_dict())
    assert {"trunk.conv1.weight", "trunk.layer1.0.conv1.weight", "height_compression.2.0.weight"} <= keys
    with pytest.raises(ValueError, match="first_stage"):
        _small(first_stage="layer4", last_stage="layer3")


def test_from_config_is_the_one_source_of_defaults():
    with pytest.raises(TypeError):
        FeatureExtractor()  # no defaults of its own: they live in FeatureConfig
    cfg = FeatureConfig.preset("cpu")
    torch.manual_seed(0)
    m = FeatureExtractor.from_config(cfg)
    torch.manual_seed(0)
    same = FeatureExtractor(**cfg.to_dict())
    for (k, a), (k2, b) in zip(m.state_dict().items(), same.state_dict().items()):
        assert k == k2
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert (m.backbone_name, m.first_stage) == (cfg.backbone, cfg.first_stage)
    from graph_covis_pyg.models.config import CoVisPoseConfig
    from graph_covis_pyg.models.covispose import CoVisPose

    model_cfg = CoVisPoseConfig.from_dict({"feature": {"image_height": 64, "num_columns": 16, "num_layers": 1}})
    feats = CoVisPose(model_cfg).features
    ref = FeatureExtractor.from_config(model_cfg.feature)
    assert {k: v.shape for k, v in feats.state_dict().items()} == {k: v.shape for k, v in ref.state_dict().items()}
