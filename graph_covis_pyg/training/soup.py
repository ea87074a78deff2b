"""Average the weights of several trained checkpoints of one model (a uniform "model soup").

Runs fine-tuned from the same weights usually lie in one basin of the loss, and the mean of
their weights is often better than each of them (Wortsman et al., *Model soups*, ICML 2022),
at no training cost. ``graph-covis soup A/best.pt B/best.pt --out RUN --data DIR`` writes
``RUN/best.pt``, a checkpoint that :func:`~graph_covis_pyg.training.export.export_checkpoint`,
:func:`~graph_covis_pyg.training.loop.evaluate_checkpoint` and ``--init-from`` read like any
run's (it cannot be resumed: it has no optimiser state).

The soup keeps the **last** ingredient's training config, data record, per-epoch history and
lineage (so its export reads as that stage's, and its validation groups are that stage's), and
adds ``soup``: every ingredient's file, sha256, stage name, epochs, steps, CPU-hours, the command
lines and commits of its run (``run_info.jsonl``) and its validation metrics on the same groups
as the soup's, plus the soup's own command, commit and wall time.
"""
from __future__ import annotations

import os
import sys
import time
from pathlib import Path
from typing import Any, Callable, Sequence

import torch

from .checkpoint import (
    CheckpointError, append_run_info, file_sha256, load_checkpoint, metadata_beside, model_from_checkpoint,
    normalized_model_config, read_run_info, save_checkpoint, stage_name, training_lineage,
)
from .evaluate import evaluate
from .loop import differing_keys, git_commit, build_model, train_config_of, validation_dataset

#: the file a soup's run folder holds (the name ``graph-covis export`` and ``--init-from`` expect of a run)
SOUP_FILE = "best.pt"


def average_state_dicts(states: Sequence[dict[str, torch.Tensor]], names: Sequence[str]) -> dict[str, torch.Tensor]:
    """The uniform mean of ``states``' floating-point tensors (accumulated in float64, stored in
    each tensor's own dtype); integer buffers (BatchNorm's ``num_batches_tracked``) are the last's.

    Raises:
        CheckpointError: the state dicts differ in keys or shapes (the message names the file, via
            ``names``, and the key).
    """
    first = states[0]
    for state, name in zip(states[1:], names[1:]):
        if state.keys() != first.keys():
            odd = sorted(set(state) ^ set(first))[:3]
            raise CheckpointError(f"{name}: its weights have other keys than {names[0]}'s (e.g. {odd})")
        for k, v in state.items():
            if v.shape != first[k].shape:
                raise CheckpointError(f"{name}: model.{k} has shape {tuple(v.shape)}, "
                                      f"{names[0]} has {tuple(first[k].shape)}")
    out = {}
    for k, v in states[-1].items():
        if v.is_floating_point():
            out[k] = (sum(s[k].to(torch.float64) for s in states) / len(states)).to(v.dtype)
        else:
            out[k] = v.clone()
    return out


def _current_state(ckpt: dict[str, Any], path: str | os.PathLike) -> dict[str, torch.Tensor]:
    """``ckpt``'s weights in the current parameter layout (float32), read through its model."""
    return model_from_checkpoint(ckpt, path).state_dict()


def soup_finished(run: str | os.PathLike, sources: Sequence[str | os.PathLike]) -> bool:
    """Whether ``run/best.pt`` is the soup of exactly these ``sources`` as they are now (same sha256s)."""
    path = Path(run) / SOUP_FILE
    if not path.is_file():
        return False
    try:
        record = load_checkpoint(path).get("soup") or {}
    except CheckpointError:
        return False
    made_of = [i.get("sha256") for i in record.get("ingredients", [])]
    return made_of == [file_sha256(s) if Path(s).is_file() else None for s in sources]


def make_soup(
    sources: Sequence[str | os.PathLike], out: str | os.PathLike, *, data_root: str | os.PathLike,
    log: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Write ``out/best.pt``: the uniform weight average of the checkpoints ``sources``.

    Args:
        sources: two or more checkpoints (runs' ``best.pt``/``last.pt`` or exported files) of one
            kind and one model config; the loss weights (``loss.*``) may differ, as between two
            schedules of one model. The last one's training config is the soup's.
        out: the soup's run folder (created); it receives ``best.pt`` and a line in ``run_info.jsonl``.
        data_root: the data whose val split the soup and each ingredient are evaluated on (the
            last ingredient's validation groups).
        log: where the comparison of the ingredients' and the soup's validation metrics goes.

    Returns:
        The ``soup`` record written into the checkpoint.

    Raises:
        ValueError: fewer than two sources, or one given twice.
        FileNotFoundError: a source is missing.
        FileExistsError: ``out/best.pt`` exists.
        CheckpointError: a source is not a checkpoint, or its kind, model config or weights'
            shapes differ from the first's (named).
    """
    paths = [Path(s) for s in sources]
    if len(paths) < 2:
        raise ValueError(f"a soup needs two or more checkpoints, got {len(paths)}")
    if len({p.resolve() for p in paths}) != len(paths):
        raise ValueError(f"a checkpoint is given twice: {', '.join(map(str, paths))}")
    out = Path(out)
    dst = out / SOUP_FILE
    if dst.exists():
        raise FileExistsError(f"{dst}: exists; choose another --out or remove it")
    t0 = time.time()
    ckpts = [load_checkpoint(p) for p in paths]
    kind = ckpts[0]["kind"]
    ref = normalized_model_config(ckpts[0])
    for p, c in zip(paths[1:], ckpts[1:]):
        if c["kind"] != kind:
            raise CheckpointError(f"{p}: a {c['kind']!r} checkpoint, {paths[0]} is {kind!r}")
        differ = [k for k in differing_keys(normalized_model_config(c), ref) if not k.startswith("loss.")]
        if differ:
            raise CheckpointError(f"{p}: another model config than {paths[0]} (differs in {', '.join(differ)})")
    # Through the model, so that ingredients saved before a layer's parameters were renamed
    # (their state dicts load through the layer's key map) average with current ones.
    weights = average_state_dicts([_current_state(c, p) for c, p in zip(ckpts, paths)], [str(p) for p in paths])

    last, last_path = ckpts[-1], paths[-1]
    cfg = train_config_of(last, last_path)
    val_data = validation_dataset(cfg, data_root)

    def val_of(state: dict[str, torch.Tensor]) -> dict[str, float]:
        model = build_model(kind, last["model_config"])
        model.load_state_dict(state)
        return evaluate(model.eval(), val_data, batch_size=cfg.batch_size)

    ingredients = []
    for p, c in zip(paths, ckpts):
        history = c.get("history") or []
        ingredients.append({"source": str(p.resolve()), "sha256": file_sha256(p), "name": stage_name(p),
                            "epoch": c.get("epoch"), "step": c.get("step"),
                            "cpu_hours": history[-1].get("cpu_hours") if history else None,
                            "runs": _run_info(p), "val": val_of(c["model"])})
    val = val_of(weights)
    record = {"ingredients": ingredients, "argv": sys.argv, "commit": git_commit(),
              "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "wall_s": time.time() - t0,
              "val_groups_per_size": cfg.val_groups_per_size, "val_group_sizes": list(cfg.val_sizes)}
    payload = {"kind": kind, "model_config": last["model_config"], "train_config": last["train_config"],
               "model": weights, "val": val, "epoch": last.get("epoch"), "step": last.get("step"),
               "data": last.get("data"), "history": last.get("history", []),
               "lineage": training_lineage(last_path, ckpt=last)[:-1], "soup": record}
    save_checkpoint(dst, payload)
    append_run_info(out, {"argv": sys.argv, "commit": record["commit"], "time": record["time"],
                          "soup_of": [i["source"] for i in ingredients], "data_root": str(Path(data_root).resolve())})
    log(_comparison(ingredients, val))
    return record


def _run_info(path: Path) -> list[dict[str, Any]]:
    """Every (re)start of the run that wrote ``path`` (its folder's ``run_info.jsonl``: command line,
    commit, time, threads), or, for an exported file, the ``runs`` its ``.json`` records."""
    if path.name in ("best.pt", "last.pt"):
        return read_run_info(path.parent)
    return (metadata_beside(path) or {}).get("runs", [])


def _comparison(ingredients: list[dict[str, Any]], val: dict[str, float]) -> str:
    """A small table: each ingredient's and the soup's validation metrics (same groups)."""
    cols = (("rot_err_mean_deg", "ARE mean °", ".2f"), ("rot_err_median_deg", "ARE med °", ".2f"),
            ("pos_err_mean_m", "ATE mean m", ".3f"), ("pos_err_median_m", "ATE med m", ".3f"), ("score", "score", ".4f"))
    rows = [(i["name"], i["val"]) for i in ingredients] + [("soup", val)]
    width = max(len(name) for name, _ in rows)
    lines = [f"{'':{width}}  " + "  ".join(f"{title:>10}" for _, title, _ in cols)]
    for name, v in rows:
        lines.append(f"{name:{width}}  " + "  ".join(f"{v[k]:>10{fmt}}" if k in v else f"{'-':>10}" for k, _, fmt in cols))
    return "\n".join(lines)
