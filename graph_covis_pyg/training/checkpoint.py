"""Checkpoints: atomic writes, safe loading, refusal of foreign formats.

A checkpoint is a plain ``dict`` of tensors, numbers, strings, lists and dicts, so that it loads
with ``torch.load(weights_only=True)`` (no pickled code runs). Keys:

``format`` (:data:`CHECKPOINT_FORMAT`), ``kind`` (``"covispose"`` or ``"graphcovis"``),
``model_config`` (``cfg.to_dict()``), ``train_config`` (:class:`TrainConfig` as a dict),
``model`` (state dict), and for resuming: ``optimizer``, ``scheduler``, ``epoch`` (epochs done),
``step``, ``rng`` (torch CPU RNG state), ``best`` (best validation score so far), ``history``
(one dict of logged metrics per epoch), ``val`` (the validation metrics of this checkpoint),
``data`` (the training data, :func:`~graph_covis_pyg.synthetic.data_record`), ``lineage`` (the
earlier training stages whose weights this run started from, :func:`training_lineage`).
"""
from __future__ import annotations

import hashlib
import json
import os
import tempfile
from pathlib import Path
from typing import Any

import torch

CHECKPOINT_FORMAT = "graph-covis-pyg/1"
KINDS = ("covispose", "graphcovis")


class CheckpointError(ValueError):
    """A checkpoint file cannot be used: wrong format version, kind or config."""


def save_checkpoint(path: str | os.PathLike, payload: dict[str, Any]) -> None:
    """Write ``payload`` to ``path`` atomically (temporary file in the same folder + rename), so
    that a crash leaves the previous checkpoint intact and never a half-written one."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            torch.save({"format": CHECKPOINT_FORMAT, **payload}, f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)  # mkstemp makes it private; a checkpoint is meant to be shared
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def load_checkpoint(
    path: str | os.PathLike, *, kind: str | None = None, model_config: dict | None = None
) -> dict[str, Any]:
    """Load a checkpoint with ``weights_only=True`` and check that it is one of ours.

    Args:
        path: the ``.pt`` file.
        kind: when given, the model kind the caller expects.
        model_config: when given, the model config (``to_dict()``) it must have been saved with
            (resuming a run whose config changed would silently train another model).

    Raises:
        FileNotFoundError: no such file.
        CheckpointError: not loadable, another format version, another kind or config.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: checkpoint not found")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # unpickling errors come in many types
        raise CheckpointError(f"{path}: not a loadable checkpoint ({type(exc).__name__}: {exc})") from exc
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        found = ckpt.get("format") if isinstance(ckpt, dict) else type(ckpt).__name__
        raise CheckpointError(f"{path}: checkpoint format {found!r}, this version reads {CHECKPOINT_FORMAT!r}")
    if kind is not None and ckpt.get("kind") != kind:
        raise CheckpointError(f"{path}: a {ckpt.get('kind')!r} checkpoint, expected {kind!r}")
    if model_config is not None and normalized_model_config(ckpt) != model_config:
        diff = _dict_diff(normalized_model_config(ckpt), model_config)
        raise CheckpointError(f"{path}: saved with another model config ({diff})")
    return ckpt


def normalized_model_config(ckpt: dict[str, Any]) -> dict[str, Any]:
    """The checkpoint's model config with defaults filled in for fields added since it was saved
    (so that a new optional field does not make every older checkpoint look foreign)."""
    from ..models.config import CoVisPoseConfig, GraphCoVisConfig

    cls = {"covispose": CoVisPoseConfig, "graphcovis": GraphCoVisConfig}.get(ckpt.get("kind"))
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


RUN_INFO_FILE = "run_info.jsonl"


def append_run_info(run: str | os.PathLike, record: dict[str, Any]) -> None:
    """Add one (re)start's record (command line, commit, time, ...) to ``run/run_info.jsonl``."""
    with open(Path(run) / RUN_INFO_FILE, "a") as f:
        f.write(json.dumps(record) + "\n")


def read_run_info(run: str | os.PathLike) -> list[dict[str, Any]]:
    """Every record of ``run/run_info.jsonl``, oldest first (``[]`` when there is none)."""
    path = Path(run) / RUN_INFO_FILE
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def file_sha256(path: str | os.PathLike) -> str:
    """Hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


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


def stage_name(path: str | os.PathLike) -> str:
    """A training stage's name: its run folder for a run's ``best.pt`` / ``last.pt``, else the
    file's folder and stem (``shipped-br20b/graphcovis_cpu``: exported files share their names)."""
    path = Path(path)
    return path.parent.name if path.name in ("best.pt", "last.pt") else f"{path.parent.name}/{path.stem}"


def training_lineage(
    path: str | os.PathLike, *, ckpt: dict[str, Any] | None = None, _seen: frozenset[Path] = frozenset()
) -> list[dict[str, Any]]:
    """Every training stage that made the weights in checkpoint ``path``, oldest first, ``path``'s own last.

    A stage is ``{"name", "source", "kind", "epoch", "train_config", "history"}``: the run (see
    :func:`stage_name`), the file it was read from, the epochs it trained, its
    :class:`~graph_covis_pyg.training.TrainConfig` as a dict and its per-epoch metrics (the rows
    of ``metrics.csv``). The earlier stages come from the checkpoint's own ``lineage`` (recorded
    by training since this key existed), else from its ``train_config.init_from`` file, followed
    while it exists. An exported file without them (older exports) takes them from its ``.json``
    beside it (:func:`metadata_beside`). Where a link is lost (an ``init_from`` file that is
    gone), the oldest stage returned has a non-empty ``train_config["init_from"]``: the chain is
    known only from there.

    ``ckpt``, when given, is ``path`` already loaded (:func:`load_checkpoint`), so that it is not read twice.

    Raises:
        FileNotFoundError, CheckpointError: as :func:`load_checkpoint`, for ``path`` itself.
    """
    path = Path(path).resolve()
    ckpt = ckpt if ckpt is not None else load_checkpoint(path)
    history, earlier = ckpt.get("history"), ckpt.get("lineage")
    if history is None or earlier is None:
        meta = metadata_beside(path) or {}
        history = history if history is not None else meta.get("history")
        earlier = earlier if earlier is not None else meta.get("lineage")
    train_config = ckpt.get("train_config") or {}
    if earlier is None:
        earlier = []
        init_from = Path(train_config.get("init_from") or "")
        if str(init_from) not in ("", ".") and init_from.is_file() and init_from.resolve() not in _seen | {path}:
            earlier = training_lineage(init_from, _seen=_seen | {path})
    own = {"name": stage_name(path), "source": str(path), "kind": ckpt.get("kind"), "epoch": ckpt.get("epoch"),
           "train_config": train_config, "history": list(history or [])}
    return [*earlier, own]
