"""Export a trained run's checkpoint as a small, shippable file with its metadata.

The shipped file keeps the model weights only (no optimiser state), stored in 16-bit floats so
that a ``cpu`` model fits in 15 MB; loading casts them back to float32. The validation metrics
in the metadata are recomputed with the exported weights, so that anyone can reproduce them
exactly (``tests/test_shipped_checkpoints.py`` does).
"""
from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import torch

from ..io import atomic_write_json
from ..synthetic import data_record
from .checkpoint import (file_sha256, load_checkpoint, model_from_checkpoint, read_run_info, save_checkpoint,
                         training_lineage)
from .evaluate import evaluate
from .loop import git_commit, evaluate_checkpoint, train_config_of, validation_dataset

STORAGE_DTYPES = {"float16": torch.float16, "bfloat16": torch.bfloat16, "float32": torch.float32}


def _write_metadata(path: Path, meta: dict[str, Any]) -> None:
    """Write a checkpoint's ``.json`` metadata atomically (:func:`graph_covis_pyg.io.atomic_write_json`)."""
    atomic_write_json(path, meta, indent=2)


def export_checkpoint(
    src: str | os.PathLike, dst: str | os.PathLike, *, data_root: str | os.PathLike,
    dtype: str = "float16", data: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Write ``dst`` (weights only, ``dtype`` storage) and ``dst`` with suffix ``.json`` (metadata).

    Args:
        src: a run's ``best.pt`` or ``last.pt``.
        dst: the shipped file, e.g. ``graph_covis_pyg/weights/covispose_cpu.pt``.
        data_root: the data the run was validated on (its val split is re-evaluated).
        dtype: storage precision of the floating-point weights.
        data: how to regenerate the training data (e.g. the synthetic generator's seed, homes,
            width, version and, where not ``"basic"``, render style), recorded in the metadata and the exported file (default: the
            checkpoint's own ``data`` record, else :func:`~graph_covis_pyg.synthetic.data_record`
            of ``data_root``).

    Returns:
        The metadata dict.
    """
    src, dst = Path(src), Path(dst)
    if dtype not in STORAGE_DTYPES:
        raise ValueError(f"dtype: expected one of {sorted(STORAGE_DTYPES)}, got {dtype!r}")
    # Before writing: dst is usually a tracked file, so afterwards the tree would always be dirty.
    commit = git_commit()
    ckpt = load_checkpoint(src, require=("train_config", "epoch", "step"))
    weights = {k: v.to(STORAGE_DTYPES[dtype]) if v.is_floating_point() else v for k, v in ckpt["model"].items()}
    # cast back to float32, exactly as loading the shipped file does
    model = model_from_checkpoint(ckpt, src, state=weights)
    cfg = train_config_of(ckpt, src)
    val = evaluate(model, validation_dataset(cfg, data_root), batch_size=cfg.batch_size)
    data = data or ckpt.get("data") or data_record(data_root)
    history = ckpt.get("history", [])
    lineage = training_lineage(src, ckpt=ckpt)[:-1]  # the stages before this run, should their run folders go
    payload = {"kind": ckpt["kind"], "model_config": ckpt["model_config"], "train_config": ckpt["train_config"],
               "model": weights, "val": val, "epoch": ckpt["epoch"], "step": ckpt["step"], "data": data,
               "history": history, "lineage": lineage}
    soup = ckpt.get("soup")  # `graph-covis soup`: the weights are the mean of these checkpoints'
    if soup is not None:
        payload["soup"] = soup
    save_checkpoint(dst, payload)

    runs = read_run_info(src.parent)
    meta = {
        "file": dst.name,
        "sha256": file_sha256(dst),
        "size_bytes": dst.stat().st_size,
        "kind": ckpt["kind"],
        "storage_dtype": dtype,
        "seed": cfg.seed,
        "train_config": ckpt["train_config"],
        "model_config": ckpt["model_config"],
        "epoch": ckpt["epoch"],
        "steps": ckpt["step"],
        "cpu_hours": history[-1]["cpu_hours"] if history else None,
        "wall_hours": sum(h.get("epoch_s", 0.0) for h in history) / 3600 if history else None,
        "runs": runs,  # every (re)start: argv, commit, time, threads
        "export_commit": commit,
        "data": data,
        "val_metrics": val,
        "val_metrics_source_fp32": ckpt.get("val"),
        "history": history,
        "lineage": lineage,  # earlier stages, oldest first (training_lineage): plot_curves --lineage
    }
    if soup is not None:
        meta["soup"] = soup  # each averaged checkpoint with its runs and val metrics
    _write_metadata(dst.with_suffix(".json"), meta)
    return meta


def revalidate_checkpoint(path: str | os.PathLike, *, data_root: str | os.PathLike) -> dict[str, Any]:
    """Recompute a shipped file's validation metrics on ``data_root``'s val split and record them
    in its ``.json``; the weights, the ``.pt`` and its sha256 stay as they are.

    For when the synthetic generator's output changes (a new
    :data:`~graph_covis_pyg.synthetic.GENERATOR_VERSION`): the recorded metrics must be those of
    the val split that the generator now writes, which ``tests/test_shipped_checkpoints.py``
    regenerates. The metadata gains ``val_data`` (:func:`~graph_covis_pyg.synthetic.data_record`
    of ``data_root``: what the metrics were measured on; ``data`` still says what the model was
    trained on), ``revalidated`` (commit, time, command line), and keeps the metrics it replaces,
    with what they were measured on, in ``val_metrics_before``.

    Raises:
        FileNotFoundError: no ``.pt`` or no ``.json`` beside it.
        ValueError: the ``.pt`` is not the file the ``.json`` describes (sha256).
    """
    path = Path(path)
    meta_path = path.with_suffix(".json")
    if not meta_path.is_file():
        raise FileNotFoundError(f"{meta_path}: no metadata beside {path.name}")
    meta = json.loads(meta_path.read_text())
    if file_sha256(path) != meta.get("sha256"):
        raise ValueError(f"{path}: its sha256 is not the one {meta_path.name} records; export the run again instead")
    val, _ = evaluate_checkpoint(path, data_root)
    earlier = meta.get("revalidated", {}).get("commit", meta.get("export_commit"))
    meta["val_metrics_before"] = meta.get("val_metrics_before", []) + [
        {"val_data": meta.get("val_data", meta.get("data")), "val_metrics": meta.get("val_metrics"), "commit": earlier}]
    meta["val_metrics"] = val
    meta["val_data"] = data_record(data_root)
    meta["revalidated"] = {"commit": git_commit(), "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "argv": sys.argv}
    _write_metadata(meta_path, meta)
    return meta
