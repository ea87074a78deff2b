"""The training configuration, saved in every checkpoint beside the model's."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from ..models.config import CoVisPoseConfig, GraphCoVisConfig


@dataclass
class TrainConfig:
    """How to train one model (both stages share it; the defaults suit the ``cpu`` preset).

    Attributes:
        kind: ``"covispose"`` (pairs) or ``"graphcovis"`` (groups of ``group_sizes``).
        preset: model preset, ``"cpu"`` or ``"paper"``.
        epochs: passes of ``epoch_size`` freshly drawn groups each.
        epoch_size: training groups (pairs) drawn per epoch.
        batch_size: groups per optimiser step (per process under ``torchrun``).
        lr, weight_decay, adam_eps: AdamW.
        warmup_steps: linear warm-up, then cosine decay to ``lr * min_lr_ratio`` at the last step.
        grad_clip: gradient norm clip (0 disables).
        group_sizes: sizes drawn for Graph-CoVis, in training and validation (distinct, 2 to the
            model's ``max_nodes``; CoVisPose always uses pairs).
        val_group_sizes: Graph-CoVis validation sizes when they differ from ``group_sizes``
            (``None``: the same), e.g. train on 4 and 5 but pick the best epoch on 3 to 5.
        min_pair_score: CoVisPose pairs must be co-visible above this ground-truth score.
        val_groups_per_size: fixed validation groups per size (pairs for CoVisPose).
        bf16: ``torch.autocast`` in bfloat16 where the device has fast bf16 kernels (AMX or AVX-512
            CPUs, bf16 GPUs; :func:`~graph_covis_pyg.training.bf16_autocast_supported`), float32
            elsewhere (with a warning; each (re)start's ``run_info.jsonl`` line says which).
        channels_last: channels-last memory format for the ResNet trunk.
        num_workers: data-loading worker processes.
        seed: seeds the model initialisation, the training draws and (unless ``val_seed`` is set)
            the validation groups.
        val_seed: draws the validation groups when set (``None``: ``seed``), so that runs with
            different seeds still pick their best epoch on the same groups and compare.
        init_from: Graph-CoVis only: checkpoint to start from. CoVisPose: ψ, EFMs, segment
            embeddings and the dense head (``GraphCoVis.from_covispose``); Graph-CoVis: every
            weight, to train a trained model further (``training.loop.init_graphcovis``).
        init_lr_scale: learning-rate multiplier for the pairwise parameters
            (``GraphCoVis.covispose_parameter_names``) when ``init_from`` is set
            (1 trains them like the fresh node and pose modules; below 1 keeps the pairwise
            features from being shaken while the fresh modules are still random).
        grown_lr_scale: learning-rate multiplier for the message-passing layers that
            ``init_from`` appends when a Graph-CoVis checkpoint is grown to a larger
            ``num_layers`` (they start as identities, at zero output, and at the trained layers'
            rate they stay near it: e.g. 6 trains them at the preset's 3e-4 beside ``lr=5e-5``).
        image_cache: folder for decoded images shared across runs (empty: memory only).
        model_overrides: changes to the preset's model config, as a nested dict.
    """

    kind: str = "covispose"
    preset: str = "cpu"
    epochs: int = 30
    epoch_size: int = 2048
    batch_size: int = 16
    lr: float = 3e-4
    weight_decay: float = 0.01
    adam_eps: float = 1e-8
    warmup_steps: int = 200
    min_lr_ratio: float = 0.05
    grad_clip: float = 1.0
    group_sizes: list[int] = field(default_factory=lambda: [3, 4, 5])
    val_group_sizes: list[int] | None = None
    min_pair_score: float = 0.1
    val_groups_per_size: int = 64
    bf16: bool = True
    channels_last: bool = True
    num_workers: int = 0
    seed: int = 0
    val_seed: int | None = None
    init_from: str = ""
    init_lr_scale: float = 1.0
    grown_lr_scale: float = 1.0
    image_cache: str = ""
    model_overrides: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.kind not in ("covispose", "graphcovis"):
            raise ValueError(f"TrainConfig.kind: expected 'covispose' or 'graphcovis', got {self.kind!r}")
        for name in ("epochs", "epoch_size", "batch_size", "val_groups_per_size"):
            if getattr(self, name) < 1:
                raise ValueError(f"TrainConfig.{name}: must be >= 1, got {getattr(self, name)}")
        if self.lr <= 0:
            raise ValueError(f"TrainConfig.lr: must be > 0, got {self.lr}")
        for name, sizes in self._size_fields():
            if not sizes or any(int(n) < 2 for n in sizes) or len(set(sizes)) != len(sizes):
                raise ValueError(f"TrainConfig.{name}: expected distinct sizes >= 2, got {sizes}")
        if self.val_group_sizes is not None and self.kind == "covispose":
            raise ValueError("TrainConfig.val_group_sizes: Graph-CoVis only (CoVisPose validates on pairs)")
        if not 0 < self.init_lr_scale <= 1:
            raise ValueError(f"TrainConfig.init_lr_scale: must be in (0, 1], got {self.init_lr_scale}")
        if self.grown_lr_scale <= 0:
            raise ValueError(f"TrainConfig.grown_lr_scale: must be > 0, got {self.grown_lr_scale}")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "TrainConfig":
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ValueError(f"TrainConfig: unknown keys {unknown}; allowed keys are {sorted(names)}")
        return cls(**d)

    @property
    def sizes(self) -> tuple[int, ...]:
        """Group sizes this stage trains on (pairs for CoVisPose)."""
        return (2,) if self.kind == "covispose" else tuple(self.group_sizes)

    def _size_fields(self) -> list[tuple[str, list[int]]]:
        """``(field name, sizes)`` of the group-size fields in use (``val_group_sizes`` when set)."""
        val = [("val_group_sizes", self.val_group_sizes)] if self.val_group_sizes is not None else []
        return [("group_sizes", self.group_sizes), *val]

    @property
    def val_sizes(self) -> tuple[int, ...]:
        """Group sizes this stage validates on: ``val_group_sizes``, else :attr:`sizes`."""
        return self.sizes if self.val_group_sizes is None else tuple(self.val_group_sizes)

    @property
    def val_draw_seed(self) -> int:
        """The seed that draws the validation groups: ``val_seed``, else ``seed``."""
        return self.seed if self.val_seed is None else self.val_seed

    def model_config(self) -> CoVisPoseConfig | GraphCoVisConfig:
        """The preset's model config with :attr:`model_overrides` applied."""
        cls = CoVisPoseConfig if self.kind == "covispose" else GraphCoVisConfig
        cfg = cls.from_dict(merge_nested(cls.preset(self.preset).to_dict(), self.model_overrides))
        for name, sizes in self._size_fields():
            if self.kind == "graphcovis" and max(sizes) > cfg.max_nodes:
                raise ValueError(f"TrainConfig.{name}: {sizes} has groups larger than the model's "
                                 f"max_nodes={cfg.max_nodes} (its node-identity embedding); use sizes up to "
                                 f"{cfg.max_nodes} or a model with --set max_nodes=N")
        return cfg


def merge_nested(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """``base`` updated by ``over``, nested dicts merged key by key (neither is modified)."""
    out = dict(base)
    for k, v in over.items():
        out[k] = merge_nested(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out
