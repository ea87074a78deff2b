"""Typed model configurations with named presets, saved inside every checkpoint.

Each config is a dataclass with ``preset(name)``, ``to_dict()`` and ``from_dict()``
(``from_dict(cfg.to_dict()) == cfg``; unknown keys and wrong types raise ``ValueError``).

Presets
-------
``paper``
    ResNet-50 to ``layer4``, 512×1024 input, ``W = 256`` columns, ``d_model = 256``, 8 heads,
    ψ 6 encoder layers, CoVisPose 6 layers, Graph-CoVis 6 message-passing layers,
    feed-forward 1024. The papers state backbone, input size, layer and head counts (and
    HorizonNet's 256 columns at 1024 width); ``d_model``, feed-forward size, compression
    channels, pose-head width and loss weights other than ``β_r = 0.1`` are not stated in the
    Graph-CoVis paper: ours are the usual choices for this width (``4 · d_model`` feed-forward).
``cpu``
    Chosen by measured learning curves on 2 CPU cores (``benchmarks/checkpoints/README.md``):
    ResNet-18 to ``layer3``, 64×128 input, ``W = 32``, ``d_model = 128``, 4 heads, ψ 2 layers,
    CoVisPose 3 layers, Graph-CoVis 3 layers, feed-forward 256; loss weights ``β_t = 0.2`` and
    the column-matching term ``β_match = 1`` (ours, see :mod:`graph_covis_pyg.losses`), without
    which rotation and co-visibility stayed at chance for the first thousand steps. 64×128
    learned boundary and correspondence faster per CPU-hour than 128×256.

Both presets use pre-norm transformer layers (``norm_first=True``), which train more stably
from scratch at small batch sizes; the papers do not say which they used.
"""
from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass, field
from typing import Any, TypeVar

__all__ = ["FeatureConfig", "LossConfig", "CoVisPoseConfig", "GraphCoVisConfig", "PRESETS"]

PRESETS = ("paper", "cpu")
C = TypeVar("C", bound="_Config")


class _Config:
    """Shared ``to_dict``/``from_dict``/``preset`` logic for the dataclasses below."""

    def to_dict(self) -> dict[str, Any]:
        """Plain nested ``dict`` (JSON-serialisable)."""
        return dataclasses.asdict(self)  # type: ignore[call-overload]

    @classmethod
    def from_dict(cls: type[C], d: dict[str, Any]) -> C:
        """Inverse of :meth:`to_dict`; missing keys take their defaults.

        Raises:
            ValueError: on unknown keys or values of the wrong type.
        """
        if not isinstance(d, dict):
            raise ValueError(f"{cls.__name__}.from_dict: expected a dict, got {type(d).__name__}")
        hints = typing.get_type_hints(cls)
        names = [f.name for f in dataclasses.fields(cls)]  # type: ignore[arg-type]
        unknown = sorted(set(d) - set(names))
        if unknown:
            raise ValueError(f"{cls.__name__}: unknown keys {unknown}; allowed keys are {names}")
        kwargs: dict[str, Any] = {}
        for name, value in d.items():
            kwargs[name] = _coerce(cls.__name__, name, hints[name], value)
        return cls(**kwargs)

    @classmethod
    def preset(cls: type[C], name: str) -> C:
        """The named preset (``"paper"`` or ``"cpu"``)."""
        if name not in PRESETS:
            raise ValueError(f"{cls.__name__}.preset: unknown preset {name!r}; choose from {PRESETS}")
        return cls._preset(name)  # type: ignore[attr-defined]


def _coerce(owner: str, name: str, hint: Any, value: Any) -> Any:
    if isinstance(hint, type) and issubclass(hint, _Config):
        return value if isinstance(value, hint) else hint.from_dict(value)
    if hint is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    ok = isinstance(value, hint) and not (hint is int and isinstance(value, bool))
    if not ok:
        raise ValueError(f"{owner}.{name}: expected {hint.__name__}, got {value!r}")
    return value


@dataclass
class FeatureConfig(_Config):
    """The feature extractor ψ (:class:`graph_covis_pyg.nn.FeatureExtractor` arguments)."""

    backbone: str = "resnet18"
    last_stage: str = "layer3"
    image_height: int = 64  # pixels; input is [B, 3, H, 2H]
    num_columns: int = 32  # W
    compress_channels: int = 64  # per ResNet stage, after height compression
    d_model: int = 128  # D
    nhead: int = 4
    num_layers: int = 2
    dim_feedforward: int = 256
    dropout: float = 0.0
    norm_first: bool = True
    circular_backbone: bool = True
    norm: str = "batch"  # "batch" or "group" (per-image statistics; ImageNet weights need "batch")

    def __post_init__(self) -> None:
        if self.d_model % self.nhead or self.d_model % 2:
            raise ValueError(f"FeatureConfig: d_model={self.d_model} must be even and divisible by nhead={self.nhead}")
        if self.image_height % 32:
            raise ValueError(f"FeatureConfig: image_height={self.image_height} must be a multiple of 32")

    @classmethod
    def _preset(cls, name: str) -> "FeatureConfig":
        if name == "paper":
            return cls("resnet50", "layer4", 512, 256, 128, 256, 8, 6, 1024)
        return cls()


@dataclass
class LossConfig(_Config):
    """Loss weights: ``L = L_ng + β_r L_nr + β_ac L_ac + β_b L_b + β_cv L_cv`` (CoVisPose:
    ``β_t L_t + β_rot L_rot`` instead of the node terms). ``β_nt`` weighs the translation half
    of both node terms against their rotation half (1: the paper's plain sum)."""

    beta_r: float = 0.1  # relative node loss (paper: 0.1)
    beta_nt: float = 1.0  # translation half of L_ng and L_nr (ours; paper: 1)
    beta_ac: float = 1.0  # angular correspondence
    beta_b: float = 1.0  # floor-wall boundary
    beta_cv: float = 1.0  # co-visibility
    beta_t: float = 1.0  # CoVisPose translation
    beta_rot: float = 1.0  # CoVisPose rotation
    beta_match: float = 0.0  # column matching (ours, not in the papers; 0 disables), see losses


#: Loss weights of the ``cpu`` preset (the ``paper`` preset keeps the papers' terms only).
CPU_LOSS = LossConfig(beta_t=0.2, beta_match=1.0)


@dataclass
class CoVisPoseConfig(_Config):
    """CoVisPose (pairwise). ``d_model`` is ``feature.d_model``."""

    feature: FeatureConfig = field(default_factory=FeatureConfig)
    num_layers: int = 3
    nhead: int = 4
    dim_feedforward: int = 256
    dropout: float = 0.0
    norm_first: bool = True
    pose_hidden: int = 256
    pose_input: str = "flatten"  # "flatten" the 2W tokens, or "mean"-pool them
    loss: LossConfig = field(default_factory=LossConfig)

    def __post_init__(self) -> None:
        _check_common(self)

    @property
    def d_model(self) -> int:
        return self.feature.d_model

    @classmethod
    def _preset(cls, name: str) -> "CoVisPoseConfig":
        if name == "paper":
            return cls(FeatureConfig.preset("paper"), 6, 8, 1024)
        return cls(loss=dataclasses.replace(CPU_LOSS))


@dataclass
class GraphCoVisConfig(_Config):
    """Graph-CoVis (multi-view). ``d_model`` is ``feature.d_model``."""

    feature: FeatureConfig = field(default_factory=FeatureConfig)
    num_layers: int = 3  # message-passing layers
    nhead: int = 4
    dim_feedforward: int = 256
    dropout: float = 0.0
    norm_first: bool = True
    max_nodes: int = 5  # size of the node-identity embedding (paper: groups of 3 to 5)
    pose_hidden: int = 256
    pose_input: str = "flatten"  # "flatten" the W tokens, or "mean"-pool them
    loss: LossConfig = field(default_factory=LossConfig)

    def __post_init__(self) -> None:
        _check_common(self)
        if self.max_nodes < 2:
            raise ValueError(f"GraphCoVisConfig: max_nodes={self.max_nodes} must be >= 2")

    @property
    def d_model(self) -> int:
        return self.feature.d_model

    @classmethod
    def _preset(cls, name: str) -> "GraphCoVisConfig":
        if name == "paper":
            return cls(FeatureConfig.preset("paper"), 6, 8, 1024)
        return cls(loss=dataclasses.replace(CPU_LOSS))


def _check_common(cfg: CoVisPoseConfig | GraphCoVisConfig) -> None:
    name = type(cfg).__name__
    if cfg.feature.d_model % cfg.nhead:
        raise ValueError(f"{name}: d_model={cfg.feature.d_model} not divisible by nhead={cfg.nhead}")
    if cfg.pose_input not in ("flatten", "mean"):
        raise ValueError(f"{name}.pose_input: expected 'flatten' or 'mean', got {cfg.pose_input!r}")
