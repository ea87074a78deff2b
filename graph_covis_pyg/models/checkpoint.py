"""Checkpoint files: saving atomically, loading safely, building the model they hold.

A checkpoint is a plain ``dict`` of tensors, numbers, strings, lists and dicts, so that it loads
with ``torch.load(weights_only=True)`` (no pickled code runs). Keys:

``format`` (:data:`CHECKPOINT_FORMAT`), ``kind`` (``"covispose"`` or ``"graphcovis"``),
``model_config`` (``cfg.to_dict()``), ``train_config`` (the training config as a dict),
``model`` (state dict), and for resuming a training run: ``optimizer``, ``scheduler``, ``epoch``
(epochs done), ``step``, ``rng`` (torch CPU RNG state), ``best`` (best validation score so far),
``history`` (one dict of logged metrics per epoch), ``val`` (the validation metrics of this
checkpoint), ``data`` (the training data), ``lineage`` (the earlier training stages,
:func:`graph_covis_pyg.training.checkpoint.training_lineage`).

This module is all that inference needs to turn a file into a model; training-run bookkeeping
(run records, lineage) lives in :mod:`graph_covis_pyg.training.checkpoint`.
"""
from __future__ import annotations

import json
import os
from pathlib import Path
from collections.abc import Sequence
from typing import Any

import torch
from torch import nn

from ..errors import CheckpointError
from ..io import atomic_open, cleanup_partials, file_sha256
from .config import CoVisPoseConfig, GraphCoVisConfig
from .covispose import CoVisPose
from .graphcovis import GraphCoVis

__all__ = ["CHECKPOINT_FORMAT", "KINDS", "CheckpointError", "save_checkpoint", "load_checkpoint",
           "normalized_model_config", "build_model", "model_from_checkpoint", "load_model", "file_sha256", "metadata_beside"]

CHECKPOINT_FORMAT = "graph-covis-pyg/1"
#: Model kinds a checkpoint can hold.
KINDS = ("covispose", "graphcovis")
_CONFIGS = {"covispose": CoVisPoseConfig, "graphcovis": GraphCoVisConfig}
_MODELS = {"covispose": CoVisPose, "graphcovis": GraphCoVis}


def save_checkpoint(path: str | os.PathLike, payload: dict[str, Any]) -> None:
    """Write ``payload`` (plus ``format``) to ``path`` atomically (:func:`graph_covis_pyg.io.atomic_open`):
    a crash leaves the previous checkpoint intact, never a half-written one. Temporary files of
    earlier writers of ``path`` killed over an hour ago are removed."""
    path = Path(path)
    cleanup_partials(path.parent, path.name)
    with atomic_open(path, "wb", file_mode=0o644) as f:  # a checkpoint is meant to be shared
        torch.save({"format": CHECKPOINT_FORMAT, **payload}, f)


def load_checkpoint(
    path: str | os.PathLike, *, kind: str | None = None, model_config: dict | None = None,
    require: Sequence[str] = (), weights: bool = True,
) -> dict[str, Any]:
    """Load a checkpoint with ``weights_only=True`` (on the CPU) and check that it is one of ours.

    The one function that reads checkpoint files: every command goes through it, so that a
    corrupt, truncated or foreign file is refused in one place with one message.

    Args:
        path: the ``.pt`` file.
        kind: when given, the model kind the caller expects.
        model_config: when given, the model config (``to_dict()``) it must have been saved with
            (resuming a run whose config changed would silently train another model).
        require: further keys the caller needs (e.g. ``"train_config"`` to evaluate, the
            optimiser state to resume), refused by name when missing.
        weights: require ``model_config`` and ``model`` (default); ``False`` for readers of the
            training record only (:func:`~graph_covis_pyg.training.checkpoint.training_lineage`).

    Raises:
        FileNotFoundError: no such file.
        CheckpointError: not loadable, another format version, another kind or config, a key
            missing or of the wrong type (``kind``, ``model_config``, ``model``, ``require``), or
            a weight holding NaN or infinite values (the first one is named); the message starts
            with ``path``.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: checkpoint not found")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # unpickling errors come in many types
        why = " ".join(str(exc).split())  # torch's messages run to several hundred characters
        why = why if len(why) <= 160 else why[:157] + "..."
        raise CheckpointError(f"{path}: not a loadable checkpoint, damaged or not saved by this package "
                              f"({type(exc).__name__}: {why})") from exc
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        found = ckpt.get("format") if isinstance(ckpt, dict) else type(ckpt).__name__
        raise CheckpointError(f"{path}: checkpoint format {found!r}, this version reads {CHECKPOINT_FORMAT!r}")
    if ckpt.get("kind") not in KINDS:
        raise CheckpointError(f"{path}: model kind {ckpt.get('kind')!r}, expected one of {', '.join(KINDS)}")
    if kind is not None and ckpt.get("kind") != kind:
        raise CheckpointError(f"{path}: a {ckpt.get('kind')!r} checkpoint, expected {kind!r}")
    _check_fields(path, ckpt, (("model_config", "model") if weights else ()) + tuple(require))
    if weights:
        _check_finite_weights(path, ckpt["model"])
    if model_config is not None and normalized_model_config(ckpt) != model_config:
        diff = _dict_diff(normalized_model_config(ckpt), model_config)
        raise CheckpointError(f"{path}: saved with another model config ({diff})")
    return ckpt


#: Types of the keys a checkpoint may hold (a key of another type means a damaged or foreign file).
_FIELD_TYPES: dict[str, type | tuple[type, ...]] = {
    "model_config": dict, "model": dict, "train_config": dict, "optimizer": dict, "scheduler": dict,
    "epoch": int, "step": int, "best": (int, float), "history": list, "rng": torch.Tensor, "lineage": list,
}


def _check_finite_weights(path: Path, state: dict[str, torch.Tensor]) -> None:
    """Refuse weights holding NaN or infinite values, naming the first such tensor."""
    bad = next((k for k, v in state.items()
                if (v.is_floating_point() or v.is_complex()) and not bool(torch.isfinite(v).all())), None)
    if bad is not None:
        raise CheckpointError(f"{path}: the weight {bad!r} holds NaN or infinite values (a diverged run or a "
                              "damaged file); its predictions would be NaN")


def _check_fields(path: Path, ckpt: dict[str, Any], require: Sequence[str]) -> None:
    """Refuse a checkpoint whose ``require`` keys are missing, whose known keys have the wrong
    type, or whose model config does not parse."""
    for key in require:
        if key not in ckpt:
            raise CheckpointError(f"{path}: no {key!r} in this checkpoint (damaged, or not a training run's file)")
    for key, want in _FIELD_TYPES.items():
        if key in ckpt and not isinstance(ckpt[key], want):
            raise CheckpointError(f"{path}: {key!r} is a {type(ckpt[key]).__name__}, not a checkpoint's")
    bad = next((k for k, v in ckpt.get("model", {}).items()
                if not isinstance(k, str) or not isinstance(v, torch.Tensor)), None)
    if bad is not None:
        raise CheckpointError(f"{path}: the model weights hold {bad!r}, which is not a named tensor")
    if "model_config" in ckpt:
        try:
            _CONFIGS[ckpt["kind"]].from_dict(ckpt["model_config"])
        except (ValueError, TypeError) as exc:
            raise CheckpointError(f"{path}: its model config does not parse ({exc})") from exc


def model_from_checkpoint(
    ckpt: dict[str, Any], path: str | os.PathLike, *, state: dict[str, torch.Tensor] | None = None
) -> nn.Module:
    """The model ``ckpt`` (from :func:`load_checkpoint`) describes, with its weights (or ``state``,
    weights of the same model), on the CPU in train mode as built.

    Raises:
        CheckpointError: the weights do not fit the model config (names or shapes); the message
            starts with ``path``.
    """
    model = build_model(ckpt["kind"], ckpt["model_config"])
    try:
        model.load_state_dict(ckpt["model"] if state is None else state)
    except RuntimeError as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise CheckpointError(f"{path}: its weights do not fit its {ckpt['kind']} model config ({first})") from exc
    return model


def normalized_model_config(ckpt: dict[str, Any]) -> dict[str, Any]:
    """The checkpoint's model config with defaults filled in for fields added since it was saved
    (so that a new optional field does not make every older checkpoint look foreign)."""
    cls = _CONFIGS.get(ckpt.get("kind"))
    saved = ckpt.get("model_config") or {}
    if cls is None:
        return saved
    try:
        return cls.from_dict(saved).to_dict()
    except ValueError:
        return saved


def _dict_diff(a: dict, b: dict, prefix: str = "") -> str:
    out = []
    for k in sorted(set(a) | set(b)):
        va, vb = a.get(k), b.get(k)
        if isinstance(va, dict) and isinstance(vb, dict):
            sub = _dict_diff(va, vb, f"{prefix}{k}.")
            if sub:
                out.append(sub)
        elif va != vb:
            out.append(f"{prefix}{k}: checkpoint {va!r} vs requested {vb!r}")
    return "; ".join(out)


def build_model(kind: str, model_config: dict[str, Any]) -> nn.Module:
    """A fresh (randomly initialised) model of ``kind`` from its config dict (as saved in checkpoints).

    Raises:
        ValueError: an unknown kind or an invalid config.
    """
    if kind in _MODELS:
        return _MODELS[kind](_CONFIGS[kind].from_dict(model_config))
    raise ValueError(f"unknown model kind {kind!r}; expected 'covispose' or 'graphcovis'")


def load_model(path: str | os.PathLike, kind: str | None = None, *, ckpt: dict | None = None) -> nn.Module:
    """A trained model from a checkpoint (a run's ``best.pt``/``last.pt`` or a shipped file), on
    the CPU in eval mode, weights in float32 (16-bit shipped weights are cast back on loading).

    ``ckpt``, when given, is ``path`` already loaded with :func:`load_checkpoint`, so that it is not
    read again (``kind`` is then the caller's to have checked).

    Raises:
        FileNotFoundError, CheckpointError: as :func:`load_checkpoint`, and weights that do
            not fit the model config (:func:`model_from_checkpoint`).
    """
    ckpt = ckpt if ckpt is not None else load_checkpoint(path, kind=kind)
    return model_from_checkpoint(ckpt, path).eval()


def metadata_beside(path: str | os.PathLike) -> dict[str, Any] | None:
    """The ``.json`` metadata that ``graph-covis export`` wrote beside the file ``path``, when it
    describes this very file (same sha256); else ``None``."""
    meta_path = Path(path).with_suffix(".json")
    if not meta_path.is_file():
        return None
    try:
        meta = json.loads(meta_path.read_text())
    except ValueError:
        return None
    return meta if isinstance(meta, dict) and meta.get("sha256") == file_sha256(path) else None
