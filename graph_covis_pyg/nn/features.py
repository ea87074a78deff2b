r"""The panorama feature extractor ψ shared by CoVisPose and Graph-CoVis.

``ψ(I) [B, W, D]``: a torchvision ResNet trunk, HorizonNet-style height compression of every
used stage, a linear map to ``d_model``, fixed sinusoidal column position encodings and a
transformer encoder over the ``W`` column tokens (Hutchcroft et al., CoVisPose, ECCV 2022;
Sun et al., HorizonNet, CVPR 2019).

Panoramas wrap around in azimuth, so every convolution pads the *width* circularly (and the
height with zeros): the compression convolutions always, the ResNet trunk when
``circular_backbone=True`` (default; the price is one padded copy per convolution). With both,
the compressed columns are exactly equivariant to rolling the image by a multiple of the trunk's
total stride (``4 * 2**k`` pixels for stage ``layer{k+1}``): see :meth:`FeatureExtractor.compress`.
"""
from __future__ import annotations

import math
from pathlib import Path

import torch
import torch.nn.functional as F
import torchvision
from torch import Tensor, nn

from .checks import check_shape

__all__ = [
    "FeatureExtractor",
    "CircularWidthConv2d",
    "circular_resize_width",
    "sinusoidal_encoding",
    "wrap_pad_width",
]

BACKBONES = ("resnet18", "resnet34", "resnet50")
STAGES = ("layer1", "layer2", "layer3", "layer4")
_STAGE_CHANNELS = {
    "resnet18": (64, 128, 256, 512),
    "resnet34": (64, 128, 256, 512),
    "resnet50": (256, 512, 1024, 2048),
}
# ImageNet statistics of torchvision's ResNet weights.
_MEAN = (0.485, 0.456, 0.406)
_STD = (0.229, 0.224, 0.225)
_NUM_COMPRESS = 4  # stride-(2, 1) convolutions per stage, as HorizonNet


def wrap_pad_width(x: Tensor, pad: int) -> Tensor:
    """Circular padding of the last (width) axis of ``x [..., w]`` by ``pad`` columns each side.

    Same values as ``F.pad(x, (pad, pad, 0, 0), mode="circular")``, but ``torch.cat`` keeps a
    channels-last input channels-last (``F.pad`` returns a contiguous tensor).
    """
    return torch.cat([x[..., -pad:], x, x[..., :pad]], dim=-1)


class CircularWidthConv2d(nn.Conv2d):
    """``nn.Conv2d`` whose padding wraps around in width and is zero in height.

    ``padding`` must be a pair ``(p_h, p_w)`` (or an int); ``padding_mode`` is ignored.
    """

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        ph, pw = self.padding if isinstance(self.padding, tuple) else (self.padding, self.padding)
        self._pad_w = int(pw)
        self.padding = (int(ph), 0)

    @classmethod
    def from_conv(cls, conv: nn.Conv2d) -> "CircularWidthConv2d":
        """Same weights as ``conv``, with circular width padding."""
        new = cls(
            conv.in_channels, conv.out_channels, conv.kernel_size, stride=conv.stride,
            padding=conv.padding, dilation=conv.dilation, groups=conv.groups, bias=conv.bias is not None,
        )
        new.load_state_dict(conv.state_dict())
        return new

    def forward(self, x: Tensor) -> Tensor:
        if self._pad_w:
            x = wrap_pad_width(x, self._pad_w)
        return super().forward(x)


class _CircularMaxPool(nn.Module):
    """ResNet's ``MaxPool2d(3, 2, 1)`` with circular width padding."""

    def forward(self, x: Tensor) -> Tensor:
        return F.max_pool2d(wrap_pad_width(x, 1), kernel_size=3, stride=2, padding=(1, 0))


def _circularize(module: nn.Module) -> None:
    """Replace, in place, every padded ``nn.Conv2d`` below ``module`` (state-dict keys unchanged)."""
    for name, child in module.named_children():
        if type(child) is nn.Conv2d and child.padding != (0, 0):
            setattr(module, name, CircularWidthConv2d.from_conv(child))
        elif isinstance(child, nn.MaxPool2d):
            setattr(module, name, _CircularMaxPool())
        else:
            _circularize(child)


def circular_resize_width(x: Tensor, width: int) -> Tensor:
    """Resample the last axis of ``x [..., w]`` (a full circle of columns) to ``width`` columns.

    Upsampling is linear interpolation between column centres with wrap-around (as HorizonNet's
    padded bilinear resize), so rolling the input by one column rolls the output by
    ``width / w`` columns exactly when ``w`` divides ``width``; downsampling averages bins.
    """
    w = x.shape[-1]
    if w == width:
        return x
    if w > width:
        return F.adaptive_avg_pool1d(x.flatten(0, -2).unsqueeze(1), width).view(*x.shape[:-1], width)
    pos = (torch.arange(width, device=x.device, dtype=torch.float32) + 0.5) * (w / width) - 0.5
    left = torch.floor(pos)
    frac = (pos - left).to(x.dtype)
    i0 = left.long() % w
    i1 = (i0 + 1) % w
    return x[..., i0] * (1 - frac) + x[..., i1] * frac


def sinusoidal_encoding(length: int, dim: int) -> Tensor:
    """Fixed sinusoidal position encoding ``[length, dim]`` (Vaswani et al.; ``dim`` even)."""
    pos = torch.arange(length, dtype=torch.float32)[:, None]
    freq = torch.exp(torch.arange(0, dim, 2, dtype=torch.float32) * (-math.log(10000.0) / dim))
    pe = torch.zeros(length, dim)
    pe[:, 0::2] = torch.sin(pos * freq)
    pe[:, 1::2] = torch.cos(pos * freq)
    return pe


def _halve(size: int, times: int) -> int:
    # Every stride-2 layer here (k3 p1, k7 p3, k1 p0 and the max-pool) maps h to ceil(h / 2).
    for _ in range(times):
        size = (size + 1) // 2
    return size


NORMS = ("batch", "group")


def _group_norm(channels: int) -> nn.GroupNorm:
    """GroupNorm with up to 32 groups of at least 4 channels: statistics per image, so results
    do not depend on how a batch is split (DistributedDataParallel without SyncBatchNorm)."""
    groups = max(1, min(32, channels // 4))
    while channels % groups:
        groups -= 1
    return nn.GroupNorm(groups, channels)


class _HeightCompression(nn.Sequential):
    """HorizonNet's ``GlobalHeightConv``: 4 × (conv 3×3 stride (2, 1), BN, ReLU), ``c -> out``."""

    def __init__(self, in_channels: int, out_channels: int, norm_layer=nn.BatchNorm2d) -> None:
        chans = [in_channels, in_channels // 2, in_channels // 2, in_channels // 4, out_channels]
        layers: list[nn.Module] = []
        for a, b in zip(chans[:-1], chans[1:]):
            layers += [
                CircularWidthConv2d(a, b, kernel_size=3, stride=(2, 1), padding=1, bias=False),
                norm_layer(b),
                nn.ReLU(inplace=True),
            ]
        super().__init__(*layers)


class FeatureExtractor(nn.Module):
    r"""Panorama features ψ: ``img [B, 3, H, 2H] -> [B, W, D]`` column tokens.

    .. math::
        \psi(\mathbf{I}) = \mathrm{Enc}\big(\mathbf{W}_{in}\,
        [\mathrm{HC}_1(\mathbf{F}_1) \Vert \dots \Vert \mathrm{HC}_K(\mathbf{F}_K)] + \mathbf{P}\big)

    with :math:`\mathbf{F}_k` the ResNet stage outputs (``layer1`` up to :obj:`last_stage`),
    :math:`\mathrm{HC}_k` the height compression (4 stride-(2, 1) convolutions, flatten
    channels × height, circular linear resize of the width to ``W`` columns), :math:`\mathbf{P}`
    fixed sinusoidal column encodings and :math:`\mathrm{Enc}` a transformer encoder.

    Args:
        backbone (str): ``"resnet18"``, ``"resnet34"`` or ``"resnet50"`` (torchvision, built
            with ``weights=None``; load ImageNet weights with :meth:`load_backbone_weights`).
            (default: :obj:`"resnet18"`)
        last_stage (str): last ResNet stage used, ``"layer1"`` to ``"layer4"``.
            (default: :obj:`"layer3"`)
        image_height (int): input height ``H`` in pixels; the input must be ``[B, 3, H, 2H]``.
            (default: :obj:`128`)
        num_columns (int): number of output column tokens ``W``. (default: :obj:`64`)
        compress_channels (int): channels per stage after height compression.
            (default: :obj:`64`)
        d_model (int): token size ``D``. (default: :obj:`128`)
        nhead (int): attention heads. (default: :obj:`4`)
        num_layers (int): transformer encoder layers (0 allowed). (default: :obj:`2`)
        dim_feedforward (int): encoder feed-forward size. (default: :obj:`256`)
        dropout (float): encoder dropout. (default: :obj:`0.0`)
        norm_first (bool): pre-norm encoder layers, followed by a final ``LayerNorm``.
            (default: :obj:`True`)
        circular_backbone (bool): circular width padding in the ResNet trunk too.
            (default: :obj:`True`)
        norm (str): ``"batch"`` (BatchNorm, as torchvision; needed for ImageNet weights) or
            ``"group"`` (GroupNorm: per-image statistics, so a batch split across processes
            gives the same result as the whole batch in one). (default: :obj:`"batch"`)
        backbone_weights (str or Path, optional): a torchvision ResNet ``state_dict`` file
            (e.g. ImageNet weights) to load into the trunk, see :meth:`load_backbone_weights`.
            Nothing is ever downloaded. (default: :obj:`None`)

    Images may be ``uint8`` (0..255) or float (0..1); ImageNet normalisation happens inside.
    The convolution weights are channels-last from construction (faster on CPU; the input is
    converted to match); ``model.to(memory_format=torch.contiguous_format)`` turns that off,
    with the same results up to fp32 rounding. Works under
    ``torch.autocast("cpu", dtype=torch.bfloat16)``.
    """

    def __init__(
        self,
        backbone: str = "resnet18",
        last_stage: str = "layer3",
        image_height: int = 128,
        num_columns: int = 64,
        compress_channels: int = 64,
        d_model: int = 128,
        nhead: int = 4,
        num_layers: int = 2,
        dim_feedforward: int = 256,
        dropout: float = 0.0,
        norm_first: bool = True,
        circular_backbone: bool = True,
        norm: str = "batch",
        backbone_weights: str | Path | None = None,
    ) -> None:
        super().__init__()
        if backbone not in BACKBONES:
            raise ValueError(f"backbone: expected one of {BACKBONES}, got {backbone!r}")
        if last_stage not in STAGES:
            raise ValueError(f"last_stage: expected one of {STAGES}, got {last_stage!r}")
        if d_model % 2 or d_model % nhead:
            raise ValueError(f"d_model={d_model} must be even and divisible by nhead={nhead}")
        self.backbone_name = backbone
        self.last_stage = last_stage
        self.image_height = image_height
        self.num_columns = num_columns
        self.d_model = d_model
        self.num_stages = STAGES.index(last_stage) + 1

        if norm not in NORMS:
            raise ValueError(f"norm: expected one of {NORMS}, got {norm!r}")
        self.norm = norm
        norm_layer = nn.BatchNorm2d if norm == "batch" else _group_norm
        resnet = getattr(torchvision.models, backbone)(weights=None, norm_layer=norm_layer)
        # Keep torchvision's attribute names so ImageNet state dicts load unchanged.
        self.trunk = nn.Module()
        for name in ("conv1", "bn1", "relu", "maxpool") + STAGES[: self.num_stages]:
            setattr(self.trunk, name, getattr(resnet, name))
        if circular_backbone:
            _circularize(self.trunk)
        self.circular_backbone = circular_backbone
        if backbone_weights is not None:
            self.load_backbone_weights(backbone_weights)

        chans = _STAGE_CHANNELS[backbone][: self.num_stages]
        self.height_compression = nn.ModuleList(_HeightCompression(c, compress_channels, norm_layer) for c in chans)
        # Stage k (0-based) has k + 2 halvings in the trunk, then 4 in the compression.
        heights = [_halve(image_height, k + 2 + _NUM_COMPRESS) for k in range(self.num_stages)]
        self.compressed_channels = compress_channels * sum(heights)
        self.input_proj = nn.Linear(self.compressed_channels, d_model)
        self.register_buffer("pos_encoding", sinusoidal_encoding(num_columns, d_model), persistent=False)
        if num_layers > 0:
            layer = nn.TransformerEncoderLayer(
                d_model, nhead, dim_feedforward, dropout, batch_first=True, norm_first=norm_first
            )
            self.encoder: nn.Module = nn.TransformerEncoder(
                layer, num_layers, norm=nn.LayerNorm(d_model) if norm_first else None,
                enable_nested_tensor=False,
            )
        else:
            self.encoder = nn.Identity()
        self.register_buffer("mean", torch.tensor(_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(_STD).view(1, 3, 1, 1), persistent=False)
        # Channels-last convolutions from the start: oneDNN runs them without a layout reorder
        # per call, and ResNet's max-pool is ~15x faster on channels-last input than on NCHW.
        # `python -m benchmarks.speed` row "nchw_trunk" measures the difference.
        self.to(memory_format=torch.channels_last)

    def load_backbone_weights(self, path: str | Path) -> None:
        """Load a torchvision ResNet ``state_dict`` file (e.g. ImageNet weights) into the trunk.

        Keys of unused stages and ``fc`` are ignored; a missing trunk key raises. Never downloads.
        """
        state = torch.load(Path(path), map_location="cpu", weights_only=True)
        own = self.trunk.state_dict()
        sub = {k: v for k, v in state.items() if k in own}
        missing = sorted(set(own) - set(sub))
        if missing:
            raise ValueError(f"{path}: not a {self.backbone_name} state dict, missing {missing[:5]}...")
        self.trunk.load_state_dict(sub)

    def _normalise(self, img: Tensor) -> Tensor:
        check_shape(img, ("B", "3", "H", "W_img"), "img", **{"3": 3, "H": self.image_height,
                                                          "W_img": 2 * self.image_height})
        x = img.float() / 255.0 if img.dtype == torch.uint8 else img.float()
        x = (x - self.mean) / self.std
        if self.trunk.conv1.weight.is_contiguous(memory_format=torch.channels_last):
            x = x.contiguous(memory_format=torch.channels_last)
        return x

    def compress(self, img: Tensor) -> Tensor:
        """Trunk + height compression: ``img [B, 3, H, 2H] -> [B, C, W]`` (before ``input_proj``).

        Rolling ``img`` by ``s`` pixels in width, with ``s`` a multiple of the trunk's stride
        ``4 * 2**(K-1)`` (``K`` stages), rolls the output by ``s * W / (2H)`` columns exactly.
        """
        x = self._normalise(img)
        t = self.trunk
        x = t.maxpool(t.relu(t.bn1(t.conv1(x))))
        cols = []
        for k in range(self.num_stages):
            x = getattr(t, STAGES[k])(x)
            h = self.height_compression[k](x)  # [B, C, h, w]
            cols.append(circular_resize_width(h.flatten(1, 2), self.num_columns))
        return torch.cat(cols, dim=1)

    def forward(self, img: Tensor) -> Tensor:
        """Column tokens ``ψ [B, W, D]`` of panoramas ``img [B, 3, H, 2H]`` (uint8 or float in [0, 1])."""
        x = self.input_proj(self.compress(img).transpose(1, 2))
        return self.encoder(x + self.pos_encoding.to(x.dtype))

    def __repr__(self) -> str:
        return (
            f"{self.__class__.__name__}({self.backbone_name} to {self.last_stage}, "
            f"image_height={self.image_height}, W={self.num_columns}, d_model={self.d_model})"
        )
