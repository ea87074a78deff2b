"""Checkpoints of training runs: run records and training lineage.

The file format, saving and loading live in :mod:`graph_covis_pyg.models.checkpoint` (what
inference needs, without importing training); they are re-exported here, so that
``from graph_covis_pyg.training.checkpoint import load_checkpoint`` keeps working. This module
adds what only training uses: the run folder's ``run_info.jsonl`` (:func:`append_run_info`,
:func:`read_run_info`) and the chain of training stages behind a checkpoint
(:func:`training_lineage`).
"""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from ..errors import CheckpointError
from ..models.checkpoint import (
    CHECKPOINT_FORMAT,
    KINDS,
    build_model,
    file_sha256,
    load_checkpoint,
    load_model,
    metadata_beside,
    model_from_checkpoint,
    normalized_model_config,
    save_checkpoint,
)

__all__ = ["CHECKPOINT_FORMAT", "KINDS", "CheckpointError", "save_checkpoint", "load_checkpoint",
           "normalized_model_config", "build_model", "model_from_checkpoint", "load_model", "file_sha256", "metadata_beside",
           "RUN_INFO_FILE", "append_run_info", "read_run_info", "stage_name", "training_lineage"]


RUN_INFO_FILE = "run_info.jsonl"


def append_run_info(run: str | os.PathLike, record: dict[str, Any]) -> None:
    """Add one (re)start's record (command line, commit, time, ...) to ``run/run_info.jsonl``."""
    with open(Path(run) / RUN_INFO_FILE, "a") as f:
        f.write(json.dumps(record, allow_nan=False) + "\n")


def read_run_info(run: str | os.PathLike) -> list[dict[str, Any]]:
    """Every record of ``run/run_info.jsonl``, oldest first (``[]`` when there is none)."""
    path = Path(run) / RUN_INFO_FILE
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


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
    ckpt = ckpt if ckpt is not None else load_checkpoint(path, weights=False)  # the record, not the weights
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
