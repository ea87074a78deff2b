"""The training configuration, saved in every checkpoint beside the model's.

A training run's full config has three sections: ``train`` (the :class:`TrainConfig` fields),
``model`` (the model config, :class:`~graph_covis_pyg.models.config.CoVisPoseConfig` or
:class:`~graph_covis_pyg.models.config.GraphCoVisConfig`, with ``model.feature`` its feature
extractor) and ``loss`` (the model config's loss weights,
:class:`~graph_covis_pyg.models.config.LossConfig`). ``model`` and ``loss`` are stored in the
checkpoint's ``train_config`` as :attr:`TrainConfig.model_overrides` (changes to the preset) and
in full as its ``model_config``. A config file holds the same sections as tables::

    [train]
    kind = "graphcovis"
    lr = 5e-5

    [model]
    num_layers = 3

    [model.feature]
    num_columns = 32

    [loss]
    beta_r = 2.0

and :meth:`TrainConfig.set_keys` takes them as dotted keys (``{"train.lr": 5e-5, "loss.beta_r": 2.0}``).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Mapping

from ..config import AT_LEAST_0, AT_LEAST_1, POSITIVE, UNIT, Config, Range, merge_nested, nest_dotted, to_toml
from ..models.config import CoVisPoseConfig, GraphCoVisConfig, LossConfig

__all__ = ["TrainConfig", "SECTIONS", "merge_nested"]

#: The sections of a full training config (config-file tables, ``--set`` key prefixes).
SECTIONS = ("train", "model", "loss")


@dataclass
class TrainConfig(Config):
    """How to train one model (both stages share it; the defaults suit the ``cpu`` preset).

    Attributes:
        kind: ``"covispose"`` (pairs) or ``"graphcovis"`` (groups of ``group_sizes``).
        preset: model preset, ``"cpu"``, ``"paper"`` or ``"lite0"`` (a frozen ImageNet trunk,
            for ``feature_cache``).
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
            elsewhere (with a one-line note beside the progress bars; each (re)start's
            ``run_info.jsonl`` line says which).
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
        feature_cache: folder of cached trunk features (empty: off). With a frozen trunk
            (``model.feature.freeze_trunk``, e.g. the ``lite0`` preset) the trunk runs once per
            panorama and photometric variant
            (:class:`~graph_covis_pyg.data.feature_cache.TrunkFeatureCache`, shared across runs
            with the same trunk and input size) and training and validation read its taps: a
            random variant per training draw, variant 0 for validation, and roll augmentation on
            the taps, by multiples of the trunk's stride. Any other trunk is refused.
        feature_variants: photometric variants per panorama in the feature cache (variant 0 is
            the image itself).
        model_overrides: changes to the preset's model config, as a nested dict (the ``model``
            and ``loss`` sections, the latter under ``"loss"``).

    Presets: ``TrainConfig.from_preset("cpu" | "paper")`` (the defaults, with that model preset);
    ``preset`` here is the field naming the model preset.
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
    feature_cache: str = ""
    feature_variants: int = 4
    model_overrides: dict[str, Any] = field(default_factory=dict)

    ranges = {"epochs": AT_LEAST_1, "epoch_size": AT_LEAST_1, "batch_size": AT_LEAST_1, "lr": POSITIVE,
              "weight_decay": AT_LEAST_0, "adam_eps": POSITIVE, "warmup_steps": AT_LEAST_0, "min_lr_ratio": UNIT,
              "grad_clip": AT_LEAST_0, "group_sizes": Range(2), "val_group_sizes": Range(2), "min_pair_score": UNIT,
              "val_groups_per_size": AT_LEAST_1, "num_workers": AT_LEAST_0, "seed": AT_LEAST_0,
              "val_seed": AT_LEAST_0, "init_lr_scale": Range(0, 1, low_open=True), "grown_lr_scale": POSITIVE,
              "feature_variants": AT_LEAST_1}

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.kind not in ("covispose", "graphcovis"):
            raise ValueError(f"TrainConfig.kind: expected 'covispose' or 'graphcovis', got {self.kind!r}")
        if self.init_from and self.kind == "covispose":
            raise ValueError("TrainConfig.init_from: Graph-CoVis only (a CoVisPose run starts from random "
                             "weights; to continue one, resume it with --resume)")
        for name, sizes in self._size_fields():
            if not sizes or any(int(n) < 2 for n in sizes) or len(set(sizes)) != len(sizes):
                raise ValueError(f"TrainConfig.{name}: expected distinct sizes >= 2, got {sizes}")
        if self.val_group_sizes is not None and self.kind == "covispose":
            raise ValueError("TrainConfig.val_group_sizes: Graph-CoVis only (CoVisPose validates on pairs)")
        if self.feature_cache and not self.model_config().feature.freeze_trunk:
            raise ValueError(
                f"TrainConfig.feature_cache: cached trunk features need a frozen trunk, but preset "
                f"{self.preset!r} with these model_overrides trains it; use --preset lite0 or "
                f"--set model.feature.freeze_trunk=true, or leave feature_cache empty")

    @classmethod
    def _preset(cls, name: str) -> "TrainConfig":
        return cls(preset=name)

    def model_class(self) -> type[CoVisPoseConfig] | type[GraphCoVisConfig]:
        """The model config class of :attr:`kind`."""
        return CoVisPoseConfig if self.kind == "covispose" else GraphCoVisConfig

    def update_sections(self, sections: Mapping[str, Any], *, where: str = "") -> "TrainConfig":
        """A copy with the tables ``{"train": {...}, "model": {...}, "loss": {...}}`` applied
        (any of them; the form of a config file). ``train`` keys replace fields (``kind`` first,
        so that ``model`` is checked against that kind's config); ``model`` and ``loss`` keys are
        merged into :attr:`model_overrides`.

        Args:
            where: prefix of error messages (e.g. the file name).

        Raises:
            ValueError: on an unknown section or key or a value of the wrong type (naming the
                dotted key, e.g. ``loss.beta_x``), or an invalid training config. The model
                config as a whole is checked by :meth:`model_config`.
        """
        pre = f"{where}: " if where else ""
        unknown = [k for k in sections if k not in SECTIONS]
        if unknown:
            raise ValueError(f"{pre}{unknown[0]}: unknown section; the sections are {', '.join(SECTIONS)}")
        cfg = self
        try:
            train = self.checked_overrides(sections.get("train") or {}, where="train")
            if "model_overrides" in train:
                raise ValueError("train.model_overrides: give the model and loss sections instead")
            if train:
                cfg = TrainConfig.from_dict({**self.to_dict(), **train})
            model = cfg.model_class().checked_overrides(sections.get("model") or {}, where="model")
            loss = LossConfig.checked_overrides(sections.get("loss") or {}, where="loss")
        except ValueError as exc:
            raise ValueError(f"{pre}{exc}") from None
        over = merge_nested(merge_nested(cfg.model_overrides, model), {"loss": loss} if loss else {})
        return dataclasses.replace(cfg, model_overrides=over) if over != cfg.model_overrides else cfg

    def set_keys(self, assignments: Mapping[str, Any], *, where: str = "") -> "TrainConfig":
        """A copy with dotted keys of the three sections set: ``{"train.lr": 3e-4,
        "model.num_layers": 4, "model.feature.num_columns": 64, "loss.beta_r": 2.0}``.

        Raises:
            ValueError: as :meth:`update_sections`, naming the dotted key.
        """
        pre = f"{where}: " if where else ""
        for key in assignments:
            section, dot, rest = key.partition(".")
            if section in SECTIONS and not rest:
                raise ValueError(f"{pre}{key}: expected {section}.KEY")
            if section not in SECTIONS:
                hint = f"; did you mean train.{key}?" if section in self.field_names() else ""
                raise ValueError(f"{pre}{key}: unknown section {section!r}; keys start with "
                                 f"{', '.join(s + '.' for s in SECTIONS)}{hint}")
        return self.update_sections(nest_dotted(assignments), where=where)

    def to_sections(self) -> dict[str, dict[str, Any]]:
        """The resolved full config as ``{"train": ..., "model": ..., "loss": ...}`` (every
        field; ``model`` is the preset with :attr:`model_overrides` applied). Its
        :meth:`update_sections` onto ``TrainConfig(kind=...)`` gives the same training and model
        configs."""
        train = self.to_dict()
        del train["model_overrides"]
        model = self.model_config().to_dict()
        loss = model.pop("loss")
        return {"train": train, "model": model, "loss": loss}

    def to_toml(self) -> str:
        """:meth:`to_sections` as a config file (``graph-covis train --config FILE`` reads it back)."""
        return to_toml(self.to_sections(), header=(
            f"graph-covis train {self.kind}: the resolved config (flags and --set override a --config file)"))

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
        """The preset's model config with :attr:`model_overrides` applied.

        Raises:
            ValueError: on an unknown key or wrong type in the overrides (naming ``model.<key>``),
                an invalid model config, or group sizes above the model's ``max_nodes``.
        """
        cls = self.model_class()
        cfg = cls.from_dict(merge_nested(cls.preset(self.preset).to_dict(), self.model_overrides), where="model")
        for name, sizes in self._size_fields():
            if self.kind == "graphcovis" and max(sizes) > cfg.max_nodes:
                raise ValueError(f"TrainConfig.{name}: {sizes} has groups larger than the model's "
                                 f"max_nodes={cfg.max_nodes} (its node-identity embedding); use sizes up to "
                                 f"{cfg.max_nodes} or a model with --set model.max_nodes=N")
        return cfg


