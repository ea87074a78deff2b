"""``graph-covis train``: CoVisPose on pairs, then Graph-CoVis on groups, resumable, DDP-ready.

Run folder (``--out``), written by rank 0 only:

* ``last.pt``: everything needed to resume, written atomically after every epoch;
* ``best.pt``: the checkpoint with the lowest validation ``score`` so far;
* ``metrics.csv``: one row per epoch (train losses, validation metrics, CPU-hours, resident
  memory after the epoch ``rss_gb`` and the process's peak so far ``peak_rss_gb``);
* ``tb/``: the same as TensorBoard scalars; ``train_config.json``: the config.

A killed run resumes with ``--resume`` from ``last.pt`` at the start of the next epoch. Because
every training draw is a pure function of ``(seed, epoch, item)`` and the optimiser, scheduler and
RNG states are restored, the resumed run ends where an uninterrupted one would (bit-exact on CPU).
"""
from __future__ import annotations

import csv
import ctypes
import ctypes.util
import dataclasses
import functools
import io
import json
import math
import os
import resource
import sys
import time
import warnings
from contextlib import nullcontext
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Sequence

import torch
import torch.distributed as dist
from torch import nn
from torch.nn.attention import SDPBackend, sdpa_kernel
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data.distributed import DistributedSampler
from torch_geometric.loader import DataLoader
from tqdm.auto import tqdm

from ..data.cache import ImageCache
from ..data.groups import GroupDataset
from ..data.splits import PARTITION_FILE, load_split_spaces
from ..io import atomic_write_text
from ..losses import covispose_loss, graph_covis_loss
from ..models.checkpoint import build_model, load_model
from ..models.config import GraphCoVisConfig
from ..models.graphcovis import GraphCoVis
from ..synthetic import data_record
from ..errors import DataRootError
from .checkpoint import (CheckpointError, append_run_info, load_checkpoint, normalized_model_config, save_checkpoint,
                         training_lineage)
from .config import TrainConfig
from .evaluate import BatchModel, evaluate

if TYPE_CHECKING:
    from ..data.feature_cache import TrunkFeatureCache

# Fields of TrainConfig that may change when resuming without changing what is trained.
RESUME_MUTABLE = ("epochs", "num_workers", "image_cache")
# Keys of last.pt that resuming needs besides the model.
RESUME_KEYS = ("train_config", "optimizer", "scheduler", "rng", "epoch", "step", "best", "history")


def init_graphcovis(path: str | os.PathLike, model_cfg: GraphCoVisConfig, *, ckpt: dict | None = None) -> GraphCoVis:
    """A Graph-CoVis to train, started from the checkpoint ``path`` (``TrainConfig.init_from``).

    A CoVisPose checkpoint gives ψ, the EFMs, the segment embeddings and the dense head
    (:meth:`GraphCoVis.from_covispose`; the node and pose modules start fresh). A Graph-CoVis
    checkpoint gives every weight, to train further (a new schedule on a trained model); its
    model config must equal ``model_cfg`` but for the loss weights (``loss.*``), which a new
    schedule may change, and ``max_nodes``, to train on larger groups (e.g. ``--group-sizes 4,5,6
    --set model.max_nodes=6`` from the shipped weights): node-identity rows the source has are copied,
    and each new row starts as the mean of the source's non-origin rows (training draws a random
    node order, so ranks ``1..N-1`` all mean "not the origin"). ``num_layers`` may grow too (e.g.
    ``--set model.num_layers=6``, the paper's depth, from the 3-layer shipped weights): the trained
    layers are copied and the appended ones start as exact identities (:meth:`GraphCoVis.make_identity_layers`), so
    the model starts as the source's function with more capacity to train. The model returned
    carries ``model_cfg``. ``ckpt``: as in :func:`load_model`.

    Raises:
        CheckpointError: as :func:`check_init_from`.
    """
    ckpt = check_init_from(path, model_cfg, ckpt=ckpt)
    src = load_model(path, ckpt=ckpt)
    if isinstance(src, GraphCoVis):
        model = GraphCoVis(model_cfg)
        state = src.state_dict()
        rows = state["node_embedding.weight"]  # [src max_nodes, d_model]
        n = model_cfg.max_nodes
        state["node_embedding.weight"] = torch.cat(
            [rows[:n], rows[1:].mean(0, keepdim=True).expand(max(0, n - len(rows)), -1)])
        state.update({k: v for k, v in model.state_dict().items() if k not in state})  # appended layers
        model.load_state_dict(state)
        model.make_identity_layers(src.cfg.num_layers)
        return model.train()
    return GraphCoVis.from_covispose(src, model_cfg)  # load_model gives only the two kinds


def check_init_from(path: str | os.PathLike, model_cfg: GraphCoVisConfig, *, ckpt: dict | None = None) -> dict:
    """Check, before any training work, that the checkpoint ``path`` can start a Graph-CoVis run
    of ``model_cfg`` (:func:`init_graphcovis`); returns it loaded (:func:`load_checkpoint`).

    Raises:
        FileNotFoundError: no such file.
        CheckpointError: not a usable checkpoint, or a Graph-CoVis checkpoint whose model config
            differs from ``model_cfg`` outside ``loss``, ``max_nodes`` and a larger ``num_layers``
            (the message names the fields).
    """
    ckpt = ckpt if ckpt is not None else load_checkpoint(path)
    if ckpt["kind"] == "graphcovis":
        src = normalized_model_config(ckpt)
        differ = [k for k in differing_keys(src, model_cfg.to_dict())
                  if not k.startswith("loss.") and k != "max_nodes"
                  and not (k == "num_layers" and model_cfg.num_layers > src["num_layers"])]
        if differ:
            raise CheckpointError(
                f"{path}: init_from: this Graph-CoVis checkpoint's model_config differs from the "
                f"training config's in {', '.join(differ)}; train with the same preset and "
                f"model_overrides (only loss.*, max_nodes and a larger num_layers may change)")
    return ckpt


def differing_keys(a: dict, b: dict, prefix: str = "") -> list[str]:
    """The dotted keys (e.g. ``"loss.beta_nt"``) whose values differ between two nested dicts."""
    out: list[str] = []
    for k in sorted(set(a) | set(b)):
        x, y = a.get(k), b.get(k)
        if isinstance(x, dict) and isinstance(y, dict):
            out += differing_keys(x, y, f"{prefix}{k}.")
        elif x != y:
            out.append(f"{prefix}{k}")
    return out


def validation_dataset(cfg: TrainConfig, data_root: str | os.PathLike, cache: ImageCache | None = None) -> GroupDataset:
    """The fixed validation groups of a training config (the same ones for training and export).

    Raises:
        DataRootError: the val split has no space with enough panoramas, or no group passes
            ``min_pair_score`` (the message says what to change).
    """
    feat = cfg.model_config().feature
    cache = cache if cache is not None else ImageCache(feat.image_height, cfg.image_cache or None)
    ds = _split_dataset(cfg, data_root, "val", cfg.val_sizes, lambda spaces: GroupDataset(
        spaces, feat.num_columns, cache,
        group_sizes=cfg.val_sizes, mode="eval", groups_per_size=cfg.val_groups_per_size,
        min_pair_score=cfg.min_pair_score if cfg.kind == "covispose" else None, seed=cfg.val_draw_seed,
    ))
    if len(ds) == 0:
        raise DataRootError(
            f"{data_root}: the val split has no {'pair' if cfg.kind == 'covispose' else 'group'} whose panoramas "
            f"are all co-visible above min_pair_score={cfg.min_pair_score} ({len(ds.spaces)} spaces); generate more "
            f"homes (`python -m datasets.synthetic --homes N`), move tours into \"val\" in its {PARTITION_FILE}, "
            "or lower --set train.min_pair_score")
    return ds


def _split_dataset(cfg: TrainConfig, data_root: str | os.PathLike, split: str, sizes: Sequence[int],
                   make: Callable[[list], GroupDataset]) -> GroupDataset:
    """``make(spaces of split)``, or :class:`DataRootError` saying what is empty and what to do
    (with the reader's warnings, e.g. floors skipped for a null scale, in the one line)."""
    with warnings.catch_warnings(record=True) as caught:
        spaces = load_split_spaces(data_root, split)
    usable = [s for s in spaces if len(s.panos) >= min(sizes)]
    if usable:
        for w in caught:  # shown as they would have been
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)
    else:
        tours = len({s.space_id.split("/")[0] for s in spaces})
        largest = max((len(s.panos) for s in spaces), default=0)
        what = ("no tour" if not spaces else
                f"{tours} tour(s), {len(spaces)} space(s) of at most {largest} panorama(s)")
        flag = "--val-group-sizes" if split == "val" and cfg.kind == "graphcovis" else None
        hint = f", or validate on smaller groups ({flag} 2,3)" if flag and min(sizes) > 2 else ""
        skipped = "; ".join(dict.fromkeys(str(w.message) for w in caught))
        raise DataRootError(
            f"{data_root}: the {split} split has no space with at least {min(sizes)} panoramas ({what}"
            f"{'; ' + skipped if skipped else ''}); generate more homes (`python -m datasets.synthetic --homes N`, "
            f"e.g. 20 or more) or move tours into \"{split}\" in its {PARTITION_FILE}{hint}")
    return make(usable)


def evaluate_checkpoint(
    path: str | os.PathLike, data_root: str | os.PathLike, *,
    val_groups_per_size: int | None = None, seed: int | None = None,
) -> tuple[dict[str, float], TrainConfig]:
    """Validation metrics of the checkpoint at ``path`` (a run's or a shipped file) on ``data_root``'s
    val split, with the groups of its training config, or ``val_groups_per_size`` groups per size
    drawn with ``seed`` where given (it replaces the config's ``val_seed``). Returns the metrics
    (:func:`evaluate`) and the config used."""
    ckpt = load_checkpoint(path, require=("train_config",))
    cfg = train_config_of(ckpt, path)
    changes = {k: v for k, v in (("val_groups_per_size", val_groups_per_size), ("val_seed", seed)) if v is not None}
    cfg = dataclasses.replace(cfg, **changes)
    model = load_model(path, ckpt=ckpt)
    return evaluate(model, validation_dataset(cfg, data_root), batch_size=cfg.batch_size), cfg


def train_config_of(ckpt: dict, path: str | os.PathLike) -> TrainConfig:
    """The :class:`TrainConfig` a checkpoint (:func:`load_checkpoint`) records.

    Raises:
        CheckpointError: none recorded, or one that does not parse (the message starts with ``path``).
    """
    try:
        return TrainConfig.from_dict(ckpt["train_config"])
    except KeyError:
        raise CheckpointError(f"{path}: no 'train_config' in this checkpoint (not a training run's file)") from None
    except (ValueError, TypeError) as exc:
        raise CheckpointError(f"{path}: its train_config does not parse ({exc})") from exc


def git_commit(where: str | os.PathLike | None = None) -> str:
    """HEAD commit of the git repository holding ``where`` (default: this package's folder), with
    ``-dirty`` when tracked files have changes, or ``""`` outside git."""
    import subprocess

    here = Path(__file__).resolve().parent if where is None else Path(where)
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True,
                              timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=here,
                               capture_output=True, text=True, timeout=10).stdout.strip()
        return head + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return ""


def _param_groups(model: nn.Module, cfg: TrainConfig, grown_from: int | None = None) -> list[dict[str, Any]]:
    """AdamW groups: one; or the fresh parameters and, when ``init_lr_scale`` slows them, those
    copied by ``init_from`` (the pairwise parts); then, when ``grown_lr_scale`` is set and
    ``init_from`` grew the model from ``grown_from`` layers, the appended layers ``convs.<l>.*``
    (``l >= grown_from``) at ``lr * grown_lr_scale``."""
    named = list(model.named_parameters())
    grown: set[str] = set()
    if cfg.kind == "graphcovis" and cfg.init_from and grown_from is not None and cfg.grown_lr_scale != 1:
        grown = {n for n, _ in named if n.startswith("convs.") and int(n.split(".")[1]) >= grown_from}
    slow = cfg.kind == "graphcovis" and cfg.init_from and cfg.init_lr_scale != 1
    copied = set(model.covispose_parameter_names()) - grown if slow else set()
    groups = [{"params": [p for n, p in named if n not in copied | grown]}]
    if slow:
        groups.append({"params": [p for n, p in named if n in copied], "lr": cfg.lr * cfg.init_lr_scale})
    if grown:
        groups.append({"params": [p for n, p in named if n in grown], "lr": cfg.lr * cfg.grown_lr_scale})
    return groups


def bf16_autocast_supported(device: torch.device) -> bool:
    """Whether bfloat16 autocast has fast kernels on ``device`` (``TrainConfig.bf16`` uses it only there).

    CUDA: a GPU with bfloat16 (``torch.cuda.is_bf16_supported``). CPU: oneDNN's bfloat16 kernels,
    which need AVX-512 (AMX runs them fastest, ~3x fp32 on the development machine). On a CPU with
    AVX2 only (e.g. AMD Zen 3) bfloat16 matmuls and convolutions fall back to reference code: a
    2048-cube bf16 matmul did not finish in 10 minutes on such a 2-core machine, where fp32 runs
    160 GFLOP/s, and the ``cpu`` preset's first training epoch had not ended after 17 minutes.
    """
    if device.type == "cuda":
        return bool(torch.cuda.is_available() and torch.cuda.is_bf16_supported())
    if device.type == "cpu":
        return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    return False


def training_attention(device: torch.device):
    """The attention kernels a training step uses on ``device``: a context manager.

    On CPU, PyTorch's flash-attention kernel is fast forward but slow backward on these short
    sequences (32-96 tokens): profiling a Graph-CoVis step (``cpu`` preset, bf16, 8 groups)
    put 37% of its time in ``_scaled_dot_product_flash_attention_for_cpu_backward``. The plain
    math kernel (``softmax(Q Kᵀ / √d) V`` as matmuls) made the whole step 1.47x faster at 2
    threads (0.835 -> 0.568 s). Elsewhere (CUDA) PyTorch's own choice stands.
    """
    return sdpa_kernel([SDPBackend.MATH]) if device.type == "cpu" else nullcontext()


# Steps between two hand-backs of freed heap memory (see release_freed_memory).
TRIM_EVERY_STEPS = 32


@functools.cache
def _malloc_trim() -> Callable[[int], int] | None:
    """glibc's ``malloc_trim``, or ``None`` off Linux or where the C library has none."""
    name = ctypes.util.find_library("c") if sys.platform.startswith("linux") else None
    try:
        return getattr(ctypes.CDLL(name), "malloc_trim", None) if name else None
    except OSError:
        return None


def release_freed_memory() -> bool:
    """Hand the heap memory that training has freed back to the OS; ``False`` where unsupported.

    On Linux, glibc keeps freed tensor buffers in its heap for reuse, and with this loop's mix of
    buffer sizes the heap fragments instead of being reused: a CoVisPose run on 4,800 homes grew
    by ~600 MB per epoch (0.8 GB to 6.8 GB resident in 8 minutes, all of it ``[heap]``) while its
    live memory stayed near 1.3 GB. ``malloc_trim(0)`` returns the free pages of the heap without
    moving anything. Other platforms and C libraries: a no-op.
    """
    trim = _malloc_trim()
    if trim is None:
        return False
    trim(0)
    return True


def resident_memory_gb() -> float:
    """This process's resident memory now, GiB (NaN where ``/proc/self/statm`` is absent)."""
    try:
        pages = int(Path("/proc/self/statm").read_text().split()[1])
    except (OSError, ValueError, IndexError):
        return math.nan
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**30


def peak_memory_gb() -> float:
    """The most resident memory this process has held so far, GiB (``getrusage``'s ``ru_maxrss``:
    KiB on Linux, bytes on macOS)."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / (2**30 if sys.platform == "darwin" else 2**20)


def _lr_lambda(cfg: TrainConfig, total_steps: int):
    def f(step: int) -> float:
        if step < cfg.warmup_steps:
            return (step + 1) / cfg.warmup_steps
        prog = min(1.0, (step - cfg.warmup_steps) / max(1, total_steps - cfg.warmup_steps))
        return cfg.min_lr_ratio + (1 - cfg.min_lr_ratio) * 0.5 * (1 + math.cos(math.pi * prog))

    return f


def _cpu_seconds() -> float:
    """CPU time (user + system) of this process and its finished children, seconds."""
    a, b = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime


#: Memory (GiB) that :func:`attach_feature_cache` lets a trunk feature cache hold per process.
FEATURE_CACHE_MEMORY_GB = 4.0


def attach_feature_cache(cfg: TrainConfig, model: nn.Module, datasets: Sequence[GroupDataset], *,
                         progress: bool = False, build: bool = True) -> "TrunkFeatureCache":
    """Make ``datasets`` yield cached trunk taps (``TrainConfig.feature_cache``) for ``model``'s
    frozen trunk; returns the cache. ``build``: compute every panorama of the datasets that is
    not cached yet, batched, now (otherwise each is computed on first use).

    The cache keeps up to :data:`FEATURE_CACHE_MEMORY_GB` in memory (per data-loading worker),
    the rest on disk under ``cfg.feature_cache``; its files are shared by every run with the same
    trunk weights, input size and ``feature_variants``.
    """
    import copy

    from ..data.feature_cache import TrunkFeatureCache

    psi = model.features
    if next(psi.parameters()).device.type != "cpu":  # the cache runs the trunk on CPU tensors
        psi = copy.deepcopy(psi).cpu()
    cache = TrunkFeatureCache(psi, cfg.feature_cache, num_variants=cfg.feature_variants, seed=cfg.seed)
    cache.max_items = max(1, int(FEATURE_CACHE_MEMORY_GB * 2**30 // cache.bytes_per_pano))
    for ds in datasets:
        ds.set_trunk_cache(cache)
    if build:
        paths = list(dict.fromkeys(p.image_path for ds in datasets for s in ds.spaces for p in s.panos))
        t0 = time.time()
        done = cache.build(paths, progress=progress)
        if progress and done:
            tqdm.write(f"trunk features: {done} panoramas x {cache.num_variants} variants in "
                       f"{time.time() - t0:.1f} s ({(time.time() - t0) / done:.3f} s per panorama) -> {cache.cache_dir}")
    return cache


def _write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    """Write ``rows`` as CSV atomically, with the union of their keys as columns (first-seen order)."""
    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=keys)
    w.writeheader()
    w.writerows(rows)
    atomic_write_text(path, buf.getvalue())


def train(
    cfg: TrainConfig,
    data_root: str | os.PathLike,
    out_dir: str | os.PathLike,
    *,
    resume: bool = False,
    max_steps_per_epoch: int | None = None,
    progress: bool = True,
    device: str | torch.device | None = None,
    on_epoch_end: Callable[[nn.Module, int], None] | None = None,
) -> Path:
    """Train one stage; returns the path of ``best.pt``.

    Args:
        cfg: what to train (:class:`TrainConfig`).
        data_root: a ZInD root or a synthetic one (tour folders + ``zind_partition.json``).
        out_dir: the run folder (keep it outside the repository for long runs).
        resume: continue from ``out_dir/last.pt`` (refused if the config differs except in
            :data:`RESUME_MUTABLE`).
        max_steps_per_epoch: cap on optimiser steps per epoch (tests, smoke runs).
        progress: tqdm bars.
        device: default CUDA (``LOCAL_RANK``) when available, else CPU.
        on_epoch_end: called on every process as ``f(model, epoch)`` after each epoch's
            optimiser steps (before validation), e.g. for custom logging.

    Raises:
        DataRootError: the train or val split has nothing to draw from (before any model is built).
        CheckpointError: ``init_from`` or, resuming, ``last.pt`` cannot be used.

    Under ``torchrun --nproc_per_node K`` the same call trains with DistributedDataParallel
    (NCCL on GPUs, gloo on CPU); each process takes ``batch_size`` groups per step.
    """
    out = Path(out_dir)
    world = int(os.environ.get("WORLD_SIZE", "1"))
    ddp = world > 1
    if ddp and not dist.is_initialized():
        dist.init_process_group("nccl" if torch.cuda.is_available() else "gloo")
    rank = dist.get_rank() if ddp else 0
    if device is None:
        device = torch.device(f"cuda:{int(os.environ.get('LOCAL_RANK', 0))}" if torch.cuda.is_available() else "cpu")
    device = torch.device(device)
    main = rank == 0

    model_cfg = cfg.model_config()
    # The data first: a split too small to train or validate on is said before any other work.
    feat = model_cfg.feature
    cache = ImageCache(feat.image_height, cfg.image_cache or None)
    sizes = cfg.sizes
    pair_min = cfg.min_pair_score if cfg.kind == "covispose" else None
    train_ds = _split_dataset(cfg, data_root, "train", sizes, lambda spaces: GroupDataset(
        spaces, feat.num_columns, cache,
        group_sizes=sizes, mode="train", epoch_size=cfg.epoch_size, min_pair_score=pair_min, seed=cfg.seed,
    ))
    val_ds = validation_dataset(cfg, data_root, cache)

    torch.manual_seed(cfg.seed)  # identical initial weights on every rank
    lineage: list[dict] = []  # the stages before this run, recorded in its checkpoints
    grown_from = None  # the init checkpoint's num_layers when this run appends layers to it
    if cfg.kind == "graphcovis" and cfg.init_from:
        init_ckpt = load_checkpoint(cfg.init_from)  # read once for the weights and the lineage
        model: nn.Module = init_graphcovis(cfg.init_from, model_cfg, ckpt=init_ckpt)
        lineage = training_lineage(cfg.init_from, ckpt=init_ckpt)
        if init_ckpt.get("kind") == "graphcovis":
            src_layers = normalized_model_config(init_ckpt)["num_layers"]
            grown_from = src_layers if src_layers < model_cfg.num_layers else None
    else:
        model = build_model(cfg.kind, model_cfg.to_dict())
    model.to(device)
    model.to(memory_format=torch.channels_last if cfg.channels_last else torch.contiguous_format)
    if cfg.feature_cache:  # the frozen trunk runs here, once per panorama and variant, not per step
        attach_feature_cache(cfg, model, [train_ds, val_ds], progress=progress and main, build=main)
        if ddp:
            dist.barrier()  # rank 0 has written every file; the others read them

    trained_on = data_record(data_root)  # in every checkpoint: what it was trained on (held-out checks)

    net: nn.Module = BatchModel(model)
    if ddp and feat.norm == "batch":
        if device.type == "cuda":
            net = nn.SyncBatchNorm.convert_sync_batchnorm(net)
        elif main:
            warnings.warn("DDP on CPU with BatchNorm: statistics are per process (SyncBatchNorm needs "
                          "CUDA); use model_overrides feature.norm='group' for batch-split invariance")
    if ddp:
        net = DistributedDataParallel(net, device_ids=[device.index] if device.type == "cuda" else None)
    steps_per_epoch = math.ceil(cfg.epoch_size / (cfg.batch_size * world))
    if max_steps_per_epoch:
        steps_per_epoch = min(steps_per_epoch, max_steps_per_epoch)
    opt = torch.optim.AdamW(_param_groups(model, cfg, grown_from), lr=cfg.lr, weight_decay=cfg.weight_decay, eps=cfg.adam_eps)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, _lr_lambda(cfg, cfg.epochs * steps_per_epoch))
    loss_fn = covispose_loss if cfg.kind == "covispose" else graph_covis_loss

    start_epoch, step, best, history, cpu_prev = 0, 0, math.inf, [], 0.0
    last = out / "last.pt"
    if resume:
        if not last.is_file():
            raise FileNotFoundError(f"{last}: nothing to resume (no last.pt in the run folder)")
        ckpt = load_checkpoint(last, kind=cfg.kind, model_config=model_cfg.to_dict(), require=RESUME_KEYS)
        saved = {k: v for k, v in train_config_of(ckpt, last).to_dict().items() if k not in RESUME_MUTABLE}
        now = {k: v for k, v in cfg.to_dict().items() if k not in RESUME_MUTABLE}
        if saved != now:
            diff = {k: (saved.get(k), now.get(k)) for k in now if saved.get(k) != now.get(k)}
            raise CheckpointError(f"{last}: saved with another training config (saved, requested): {diff}")
        try:
            model.load_state_dict(ckpt["model"])
        except RuntimeError as exc:  # same model config, so damaged weights
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise CheckpointError(f"{last}: its weights do not fit its model config ({first})") from exc
        try:
            opt.load_state_dict(ckpt["optimizer"])
        except ValueError as exc:  # the optimiser's parameter list differs from the model's now
            raise CheckpointError(
                f"{last}: its optimiser state does not fit this version's parameters ({exc}); the "
                f"weights still load (evaluate, export, or --init-from {last} for Graph-CoVis)") from exc
        sched.load_state_dict(ckpt["scheduler"])
        torch.set_rng_state(ckpt["rng"])
        start_epoch, step, best = ckpt["epoch"], ckpt["step"], ckpt["best"]
        history = list(ckpt["history"])
        lineage = ckpt.get("lineage", lineage)  # as when the run started, should init_from have changed since
        cpu_prev = history[-1]["cpu_hours"] * 3600 if history else 0.0
    elif main and last.exists():
        raise FileExistsError(f"{out}: the run folder already holds last.pt; use --resume or another --out")

    # cfg.bf16 asks for bf16 where it is fast; the config (and so resuming) does not depend on
    # the machine, and run_info.jsonl records what each (re)start used.
    use_bf16 = cfg.bf16 and bf16_autocast_supported(device)
    if cfg.bf16 and not use_bf16 and main and progress:
        # A note beside the progress bars, not a warning: falling back is the documented behaviour.
        where = f"CPU capability {torch.backends.cpu.get_cpu_capability()}" if device.type == "cpu" else "no bf16 support"
        print(f"{device}: no fast bfloat16 kernels here ({where}): training in float32 (run_info.jsonl records it)",
              file=sys.stderr)
    writer = None
    if main:
        out.mkdir(parents=True, exist_ok=True)
        (out / "train_config.json").write_text(json.dumps(cfg.to_dict(), indent=2, allow_nan=False) + "\n")
        # Every (re)start of the run: what ran, from which commit, when, on what.
        append_run_info(out, {"argv": sys.argv, "commit": git_commit(), "start_epoch": start_epoch,
                              "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "world_size": world,
                              "threads": torch.get_num_threads(), "device": str(device), "bf16": use_bf16,
                              "data_root": str(Path(data_root).resolve())})
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(str(out / "tb"), purge_step=start_epoch)
    cpu0 = _cpu_seconds()
    autocast = torch.autocast(device.type, dtype=torch.bfloat16, enabled=use_bf16)

    for epoch in range(start_epoch, cfg.epochs):
        train_ds.set_epoch(epoch)
        sampler = DistributedSampler(train_ds, shuffle=False) if ddp else None
        loader = DataLoader(train_ds, batch_size=cfg.batch_size, sampler=sampler, shuffle=False,
                            num_workers=cfg.num_workers, persistent_workers=False)
        net.train()
        sums: dict[str, float] = {}
        n_steps = 0
        t0 = time.time()
        bar = tqdm(total=steps_per_epoch, desc=f"{cfg.kind} epoch {epoch + 1}/{cfg.epochs}",
                   disable=not (progress and main), leave=False)
        for data in loader:
            if n_steps >= steps_per_epoch:
                break
            data = data.to(device)
            if cfg.channels_last and "img" in data:
                data.img = data.img.contiguous(memory_format=torch.channels_last)
            with autocast, training_attention(device):
                pred = net(data)
            loss, parts = loss_fn({k: v.float() for k, v in pred.items()}, data, model_cfg.loss)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            if cfg.grad_clip > 0:
                torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
            opt.step()
            sched.step()
            step += 1
            n_steps += 1
            for k, v in {"loss": loss, **parts}.items():
                sums[k] = sums.get(k, 0.0) + float(v.detach())
            if step % TRIM_EVERY_STEPS == 0:
                release_freed_memory()
            bar.update(1)
            bar.set_postfix(loss=f"{float(loss.detach()):.3f}")
        bar.close()
        if on_epoch_end is not None:
            on_epoch_end(model, epoch + 1)
        if ddp:
            dist.barrier()
        if not main:
            continue
        val = evaluate(model, val_ds, batch_size=cfg.batch_size, progress=progress)
        release_freed_memory()
        cpu_hours = (cpu_prev + _cpu_seconds() - cpu0) / 3600
        row = {"epoch": epoch + 1, "step": step, "lr": sched.get_last_lr()[0], "epoch_s": time.time() - t0,
               "cpu_hours": cpu_hours, "rss_gb": resident_memory_gb(),
               "peak_rss_gb": peak_memory_gb(),
               **{f"train_{k}": v / max(1, n_steps) for k, v in sums.items()},
               **{f"val_{k}": v for k, v in val.items()}}
        history.append(row)
        is_best = val["score"] < best
        best = min(best, val["score"])
        payload = {
            "kind": cfg.kind, "model_config": model_cfg.to_dict(), "train_config": cfg.to_dict(),
            "model": model.state_dict(), "optimizer": opt.state_dict(), "scheduler": sched.state_dict(),
            "epoch": epoch + 1, "step": step, "rng": torch.get_rng_state(), "best": best,
            "history": history, "val": val, "data": trained_on, "lineage": lineage,
        }
        save_checkpoint(last, payload)
        if is_best:
            save_checkpoint(out / "best.pt", payload)
        _write_csv(out / "metrics.csv", history)
        for k, v in row.items():
            if isinstance(v, float) and math.isfinite(v):
                writer.add_scalar(k, v, epoch + 1)
        writer.flush()
        tqdm.write(
            f"[{cfg.kind}] epoch {epoch + 1}: loss {row.get('train_loss', float('nan')):.4f}  "
            f"val pos {val['pos_err_mean_m']:.3f} m  rot {val['rot_err_mean_deg']:.2f} deg  "
            f"covis acc {val['covis_acc']:.3f}  corr {val['corr_deg']:.1f} deg"
            + ("  *best*" if is_best else "")
        )
    if writer is not None:
        writer.close()
    if ddp:
        dist.barrier()
    return out / "best.pt"
