r"""``python -m benchmarks.speed``: speed and memory of Graph-CoVis inference, message passing and
training, on the machine it runs on.

    python -m benchmarks.speed --threads 1                # cpu preset, CPU, one thread
    python -m benchmarks.speed --preset paper --device cuda
    python -m benchmarks.speed --smoke                    # tiny model, a few sizes (CI, < 1 min)

Sections (every model is built with ``max_nodes = 32``, random weights and random images: speed
does not depend on the weights):

1. **origin_selection**: :func:`~graph_covis_pyg.inference.predict_group` with
   ``hypotheses="all"`` (one batched graph of ``N`` copies), ``"shared"`` (edge stack once, node
   passes batched) and ``"selected"`` (edge stack once, node passes of the chosen origin only),
   against the naive way (the full model ``N`` times, ψ recomputed each time), for
   ``N = 3, 4, 5, 8``, each as a ratio to one single-origin forward (ψ included). The run checks
   that all give the same poses (to ``1e-5``).
2. **message_passing**: one :class:`~graph_covis_pyg.nn.GraphCoVisConv` on a PyG batch of 8
   groups of 3 to 5 nodes against a plain Python loop over groups and edges with the same
   weights (outputs checked equal).
3. **training**: groups per second of a training step (forward + backward + AdamW step, bf16
   autocast and channels-last as the trainer) with mixed group sizes, batch sizes 1, 4, 8. On a
   device without fast bf16 kernels (an AVX2-only CPU) training is measured in float32, as the
   trainer runs there, and the bf16 rows of sections 4 and 5 are skipped.
4. **flops**: achieved FLOP/s of inference and of a training step (FLOPs counted with
   :class:`torch.utils.flop_counter.FlopCounterMode`, 2 per multiply-add) against the dense
   matmul peak measured in the same run (best of several ``2048³`` products), fp32 work against
   the fp32 peak, bf16 work against the bf16 peak.
5. **speedups**: inference options measured side by side (inference mode, the fused attention
   fast path, the trunk's channels-last default against NCHW, bf16 autocast).
6. **scaling**: time and peak memory of one group's inference against ``N = 2..32``, for the
   complete graph (``predict_group(hypotheses="selected")``) and for k-NN edge sets
   (:func:`~graph_covis_pyg.sparse.predict_group_sparse`, ``k = 4``, both first passes). Each
   configuration runs in a fresh process (forked from a server that has only imported the
   libraries); CPU peak memory is that process's peak resident set size (``ru_maxrss``, which
   sees torch's allocations, unlike ``tracemalloc``), CUDA peak memory is
   ``torch.cuda.max_memory_allocated``.

Output in ``--out`` (default ``benchmarks/results/speed``): ``speed.json`` (every figure and the
run's settings) and ``speed.png`` (time and peak memory against ``N``). Timings are the best of a
few repetitions after a warm-up; the contenders of each comparison (sections 1, 2 and 5) are
timed round-robin, so that a slow spell of a shared machine hits all of them. Compare the ratios
inside one run, not absolute times across runs. Exits with 1 when an equality check fails (after writing).
"""
from __future__ import annotations

import argparse
import dataclasses
import multiprocessing as mp
import os
import platform
import resource
import statistics
import sys
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np
import torch
from torch_geometric.data import Batch, Data

from graph_covis_pyg.data.groups import complete_edge_index
from graph_covis_pyg.inference import predict_group
from graph_covis_pyg.io import atomic_open, atomic_write_json
from graph_covis_pyg.losses import graph_covis_loss
from graph_covis_pyg.models.config import GraphCoVisConfig
from graph_covis_pyg.models.graphcovis import GraphCoVis
from graph_covis_pyg.nn.graph_covis_conv import GraphCoVisConv
from graph_covis_pyg.sparse import predict_group_sparse
from graph_covis_pyg.testing import tiny_model_config
from graph_covis_pyg.training.loop import bf16_autocast_supported, training_attention

HERE = Path(__file__).resolve().parent
DEFAULT_OUT = HERE / "results" / "speed"
MAX_NODES = 32
#: The tiny model of ``--smoke`` (and of the tests).
SMOKE_MODEL = tiny_model_config(max_nodes=MAX_NODES)
SCALING_MODES = ("complete", "knn-edges", "knn-descriptor")
JSON_KEYS = ("settings", "peak", "origin_selection", "message_passing", "training", "flops", "speedups", "scaling")


@dataclasses.dataclass
class Plan:
    """What one run measures (full or smoke)."""

    origin_sizes: tuple[int, ...] = (3, 4, 5, 8)
    mp_sizes: tuple[int, ...] = (3, 4, 5, 3, 4, 5, 4, 3)  # 8 groups, 3 to 5 nodes
    train_batches: tuple[int, ...] = (1, 4, 8)
    scaling_sizes: tuple[int, ...] = (2, 3, 4, 5, 8, 12, 16, 24, 32)
    k: int = 4
    reps: int = 3  # timed repetitions after one warm-up (fewer for slow items)
    compare_reps: int = 9  # round-robin repetitions of the side-by-side comparisons
    matmul_size: int = 2048

    @classmethod
    def smoke(cls) -> "Plan":
        return cls(origin_sizes=(3, 5), mp_sizes=(3, 4, 5), train_batches=(1, 2),
                   scaling_sizes=(3, 8), reps=1, compare_reps=2, matmul_size=256)


# ----------------------------------------------------------------------------------------------
# Helpers
# ----------------------------------------------------------------------------------------------
def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _time(f: Callable[[], Any], device: torch.device, reps: int, warmup: int = 1) -> dict[str, float]:
    """Best and median wall time (s) of ``reps`` calls of ``f`` after ``warmup`` calls."""
    for _ in range(warmup):
        f()
    _sync(device)
    ts = []
    for _ in range(max(1, reps)):
        t0 = time.perf_counter()
        f()
        _sync(device)
        ts.append(time.perf_counter() - t0)
    return {"best_s": min(ts), "median_s": statistics.median(ts)}


def _time_side_by_side(fns: dict[str, Callable[[], Any]], device: torch.device, reps: int) -> dict[str, float]:
    """Best wall time (s) of each of ``fns``, timed round-robin (one call of each per round,
    ``reps`` rounds after one warm-up round), so that a slow spell of a shared machine hits
    every contender alike instead of one of them."""
    for f in fns.values():
        f()
    _sync(device)
    ts: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(max(1, reps)):
        for k, f in fns.items():
            t0 = time.perf_counter()
            f()
            _sync(device)
            ts[k].append(time.perf_counter() - t0)
    return {k: min(v) for k, v in ts.items()}


def _images(n: int, height: int, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.randint(0, 256, (n, 3, height, 2 * height), dtype=torch.uint8, generator=g)


def model_config(preset: str, smoke: bool) -> GraphCoVisConfig:
    """The benchmarked model config: ``preset`` (or the tiny smoke model), ``max_nodes = 32``."""
    if smoke:
        return GraphCoVisConfig.from_dict(SMOKE_MODEL)
    return dataclasses.replace(GraphCoVisConfig.preset(preset), max_nodes=MAX_NODES)


def _build(cfg: GraphCoVisConfig, device: torch.device, seed: int = 0) -> GraphCoVis:
    torch.manual_seed(seed)
    return GraphCoVis(cfg).to(device).eval()


def _maxrss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux


@contextmanager
def _mha_fastpath(enabled: bool) -> Iterator[None]:
    old = torch.backends.mha.get_fastpath_enabled()
    torch.backends.mha.set_fastpath_enabled(enabled)
    try:
        yield
    finally:
        torch.backends.mha.set_fastpath_enabled(old)


def _count_flops(f: Callable[[], Any]) -> float:
    """FLOPs of one call of ``f`` (2 per multiply-add). The fused attention fast path is off
    while counting: the counter does not see inside its fused kernels (it would undercount)."""
    from torch.utils.flop_counter import FlopCounterMode

    with _mha_fastpath(False), FlopCounterMode(display=False) as fc:
        f()
    return float(fc.get_total_flops())


def _naive_origin_run(model: GraphCoVis, imgs: torch.Tensor) -> np.ndarray:
    """The full model once per origin, ψ recomputed each time; ``[N, N, 3]`` in input order."""
    from graph_covis_pyg.geometry.frames import vec4_to_pose

    n = imgs.shape[0]
    hyp = np.zeros((n, n, 3))
    for o in range(n):
        order = [o] + [i for i in range(n) if i != o]
        data = Data(img=imgs[order], edge_index=complete_edge_index(n).to(imgs.device),
                    node_rank=torch.arange(n, device=imgs.device), num_nodes=n)
        with torch.inference_mode():
            out = model(data)
        poses = vec4_to_pose(out["pose"].double().cpu().numpy())
        poses[0] = 0.0
        hyp[o, order] = poses
    return hyp


def _single_forward(model: GraphCoVis, imgs: torch.Tensor) -> None:
    n = imgs.shape[0]
    data = Data(img=imgs, edge_index=complete_edge_index(n).to(imgs.device),
                node_rank=torch.arange(n, device=imgs.device), num_nodes=n)
    with torch.inference_mode():
        model(data)


# ----------------------------------------------------------------------------------------------
# Sections
# ----------------------------------------------------------------------------------------------
def bench_peak(device: torch.device, size: int, reps: int, bf16: bool = True) -> dict[str, Any]:
    """Dense ``size³`` matmul GFLOP/s, fp32 and (``bf16``) bf16, best of ``reps`` (at least 5)."""
    out: dict[str, Any] = {"size": size, "bf16_gflops": None}
    for name, dtype in (("fp32", torch.float32), ("bf16", torch.bfloat16))[:2 if bf16 else 1]:
        a = torch.randn(size, size, device=device).to(dtype)
        b = torch.randn(size, size, device=device).to(dtype)
        t = _time(lambda: torch.mm(a, b), device, reps=max(5, reps), warmup=2)
        out[f"{name}_gflops"] = 2 * size**3 / t["best_s"] / 1e9
    return out


def bench_origin_selection(model: GraphCoVis, device: torch.device, plan: Plan) -> dict[str, Any]:
    h = model.cfg.feature.image_height
    rows, ok = [], True
    for n in plan.origin_sizes:
        imgs = _images(n, h).to(device)
        ref = predict_group(model, imgs, hypotheses="all")
        row: dict[str, Any] = {"n": n}
        fns = {"single": lambda: _single_forward(model, imgs), "naive": lambda: _naive_origin_run(model, imgs)}
        for mode in ("all", "shared", "selected"):
            fns[mode] = lambda mode=mode: predict_group(model, imgs, hypotheses=mode)
        for key, s in _time_side_by_side(fns, device, plan.compare_reps).items():
            row[f"{key}_s"] = s
        for key in ("naive", "all", "shared", "selected"):
            row[f"{key}_ratio"] = row[f"{key}_s"] / row["single_s"]
        shared = predict_group(model, imgs, hypotheses="shared")
        sel = predict_group(model, imgs, hypotheses="selected")
        naive = _naive_origin_run(model, imgs)
        row["max_diff_shared_vs_all"] = float(np.abs(shared.hypotheses - ref.hypotheses).max())
        row["max_diff_selected_vs_all"] = float(np.abs(sel.poses - ref.poses).max())
        row["max_diff_naive_vs_all"] = float(np.abs(naive - ref.hypotheses).max())
        row["same_origin"] = sel.origin == ref.origin == shared.origin
        # fp32 tolerance as torch.allclose's (atol + rtol * |reference|): the paths batch the
        # same arithmetic in differently shaped matmuls, whose blocking differs with threads
        close = (np.allclose(shared.hypotheses, ref.hypotheses, rtol=1e-5, atol=1e-5)
                 and np.allclose(sel.poses, ref.poses, rtol=1e-5, atol=1e-5)
                 and np.allclose(naive, ref.hypotheses, rtol=1e-5, atol=1e-5))
        row["max_abs_pose"] = float(np.abs(ref.hypotheses).max())
        row["identical"] = bool(row["same_origin"] and close)
        ok &= row["identical"]
        rows.append(row)
    n5 = [r for r in rows if r["n"] == 5]
    return {
        "rows": rows, "identical": ok,
        "target": "N = 5: at most 1.5x a single-origin forward",
        "target_met": bool(n5 and n5[0]["selected_ratio"] <= 1.5) if n5 else None,
    }


def _loop_conv(conv: GraphCoVisConv, x: torch.Tensor, e: torch.Tensor, sizes: tuple[int, ...]):
    """The reference: a Python loop over groups, edges and nodes, the full decoder layer per
    message (no hoisted self-attention), a plain mean."""
    xs, es = [], []
    off_n = off_e = 0
    for n in sizes:
        ei = complete_edge_index(n).t().tolist()
        e_new = [conv.efm(e[off_e + k][None])[0] for k in range(len(ei))]
        for i in range(n):
            msgs = [conv.mcm(x[off_n + i][None], torch.cat([x[off_n + s], e_new[k]], 0)[None])[0]
                    for k, (s, t) in enumerate(ei) if t == i]
            xs.append(torch.stack(msgs).mean(0))
        es.extend(e_new)
        off_n += n
        off_e += len(ei)
    return torch.stack(xs), torch.stack(es)


def bench_message_passing(cfg: GraphCoVisConfig, device: torch.device, plan: Plan) -> dict[str, Any]:
    torch.manual_seed(0)
    d, w = cfg.d_model, cfg.feature.num_columns
    conv = GraphCoVisConv(d, cfg.nhead, cfg.dim_feedforward, 0.0, cfg.norm_first).to(device).eval()
    batch = Batch.from_data_list([Data(edge_index=complete_edge_index(n), num_nodes=n) for n in plan.mp_sizes]).to(device)
    x = torch.randn(batch.num_nodes, w, d, device=device)
    e = torch.randn(batch.edge_index.shape[1], 2 * w, d, device=device)
    with torch.inference_mode():
        xb, eb = conv(x, batch.edge_index, e)
        xl, el = _loop_conv(conv, x, e, plan.mp_sizes)
        t = _time_side_by_side({"batched": lambda: conv(x, batch.edge_index, e),
                                "loop": lambda: _loop_conv(conv, x, e, plan.mp_sizes)}, device, plan.compare_reps)
        tb, tl = t["batched"], t["loop"]
    diff = max(float((xb - xl).abs().max()), float((eb - el).abs().max()))
    with torch.inference_mode():
        fb = _count_flops(lambda: conv(x, batch.edge_index, e))
        fl = _count_flops(lambda: _loop_conv(conv, x, e, plan.mp_sizes))
    return {
        "group_sizes": list(plan.mp_sizes), "nodes": int(batch.num_nodes), "edges": int(batch.edge_index.shape[1]),
        "batched_s": tb, "loop_s": tl, "speedup": tl / tb, "max_abs_diff": diff,
        "batched_gflops": fb / tb / 1e9, "loop_gflops": fl / tl / 1e9, "batched_gflop": fb / 1e9, "loop_gflop": fl / 1e9,
        "equal": bool(torch.allclose(xb, xl, atol=1e-5, rtol=1e-4) and torch.allclose(eb, el, atol=1e-5, rtol=1e-4)),
        "target": ">= 3x faster than the loop", "target_met": tl / tb >= 3.0,
    }


def _train_batch(cfg: GraphCoVisConfig, sizes: list[int], device: torch.device, seed: int = 0) -> Batch:
    """A batch of random groups with every label the loss reads (shapes as ``data/groups.py``)."""
    g = torch.Generator().manual_seed(seed)
    w, h = cfg.feature.num_columns, cfg.feature.image_height
    data = []
    for n in sizes:
        e = n * (n - 1)
        pose = torch.randn(n, 4, generator=g)
        pose[0] = torch.tensor([0.0, 0.0, 1.0, 0.0])
        data.append(Data(
            img=torch.randint(0, 256, (n, 3, h, 2 * h), dtype=torch.uint8, generator=g),
            edge_index=complete_edge_index(n), node_rank=torch.arange(n), pose=pose,
            boundary=-torch.rand(n, w, generator=g), covis=(torch.rand(e, w, generator=g) > 0.5).float(),
            corr=(torch.rand(e, w, generator=g) * 2 - 1) * np.pi, score=torch.rand(e, generator=g), num_nodes=n,
        ))
    return Batch.from_data_list(data).to(device)


def _train_step_fn(model: GraphCoVis, opt: torch.optim.Optimizer, batch: Batch, device: torch.device,
                   bf16: bool = True):
    def step() -> None:
        with torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16), training_attention(device):
            pred = model(batch)
        loss, _ = graph_covis_loss({k: v.float() for k, v in pred.items()}, batch, model.cfg.loss)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
    return step


def _train_setup(cfg: GraphCoVisConfig, device: torch.device, batch_size: int):
    model = _build(cfg, device).train()
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4)
    sizes = [(3, 4, 5)[i % 3] for i in range(batch_size)]
    batch = _train_batch(cfg, sizes, device)
    batch.img = batch.img.contiguous(memory_format=torch.channels_last)
    return model, opt, batch, sizes


def bench_training(cfg: GraphCoVisConfig, device: torch.device, plan: Plan, bf16: bool = True) -> dict[str, Any]:
    """Training steps as the trainer runs them: bf16 autocast where ``bf16`` (the device has fast
    bf16 kernels, :func:`~graph_covis_pyg.training.bf16_autocast_supported`), float32 elsewhere."""
    rows = []
    for b in plan.train_batches:
        model, opt, batch, sizes = _train_setup(cfg, device, b)
        t = _time(_train_step_fn(model, opt, batch, device, bf16), device, max(1, plan.reps - 1))
        rows.append({"batch_size": b, "group_sizes": sizes, "step_s": t["best_s"], "groups_per_s": b / t["best_s"],
                     "panos_per_s": sum(sizes) / t["best_s"]})
    return {"rows": rows, "bf16": bf16,
            "precision": f"{'bf16 autocast' if bf16 else 'float32'}, channels-last, AdamW, grad clip 1.0"}


def bench_flops(model: GraphCoVis, cfg: GraphCoVisConfig, device: torch.device, plan: Plan,
                peak: dict[str, Any], speedups: dict[str, Any], training: dict[str, Any]) -> dict[str, Any]:
    """FLOPs of one N = 5 inference and of one training step, over times measured elsewhere
    in this run (inference: the speedups section; training: the training section)."""
    h = cfg.feature.image_height
    imgs = _images(5, h).to(device)
    inf_flops = _count_flops(lambda: predict_group(model, imgs, hypotheses="selected"))
    out: dict[str, Any] = {"inference_n": 5, "inference_gflop": inf_flops / 1e9}
    times = {v["name"]: v["s"] for v in speedups["rows"]}
    for name, key, prec in (("inference_fp32", "baseline", "fp32"), ("inference_fp32_nchw_trunk", "nchw_trunk", "fp32"),
                            ("inference_bf16", "bf16", "bf16"), ("inference_bf16_nchw_trunk", "nchw_trunk+bf16", "bf16")):
        if key not in times or peak[f"{prec}_gflops"] is None:  # bf16 not measured (no fast kernels)
            continue
        s = times[key]
        out[name] = {"s": s, "gflops": inf_flops / s / 1e9, "peak_used": prec,
                     "utilisation": inf_flops / s / 1e9 / peak[f"{prec}_gflops"]}
    b = max(r["batch_size"] for r in training["rows"] if r["batch_size"] <= 4)
    model_t, opt, batch, _ = _train_setup(cfg, device, b)
    prec = "bf16" if training["bf16"] else "fp32"
    step_fn = _train_step_fn(model_t, opt, batch, device, prec == "bf16")
    step_fn()  # optimiser state exists before counting
    tr_flops = _count_flops(step_fn)
    s = [r for r in training["rows"] if r["batch_size"] == b][0]["step_s"]
    out["train_step"] = {"batch_size": b, "gflop": tr_flops / 1e9, "s": s, "gflops": tr_flops / s / 1e9,
                         "peak_used": prec, "utilisation": tr_flops / s / 1e9 / peak[f"{prec}_gflops"]}
    out["target"] = "inference >= 30% of the peak of its dtype (CPU)"
    out["target_met"] = {k: bool(out[k]["utilisation"] >= 0.30) for k in out if k.startswith("inference_") and isinstance(out[k], dict)}
    return out


def bench_speedups(model: GraphCoVis, cfg: GraphCoVisConfig, device: torch.device, plan: Plan,
                   with_bf16: bool = True) -> dict[str, Any]:
    """Inference options on one N = 5 group, side by side; ``predict_group(hypotheses="selected")``
    unless said otherwise (the bf16 rows only ``with_bf16``)."""
    import copy

    h = cfg.feature.image_height
    imgs = _images(5, h).to(device)
    ref = predict_group(model, imgs, hypotheses="selected").poses
    nchw = copy.deepcopy(model).to(memory_format=torch.contiguous_format)
    bf16 = lambda: torch.autocast(device.type, dtype=torch.bfloat16)  # noqa: E731
    variants: list[tuple[str, Callable[[], Any], str]] = [
        ("baseline", lambda: predict_group(model, imgs, hypotheses="selected"),
         "fp32, inference_mode, fast path on, channels-last trunk (the default)"),
        ("mha_fastpath_off", None, "nn.MultiheadAttention/TransformerEncoderLayer fused fast path disabled"),
        ("no_grad_forward", None, "model(data) under no_grad instead of inference_mode (single forward)"),
        ("inference_mode_forward", None, "model(data) under inference_mode (single forward)"),
        ("nchw_trunk", lambda: predict_group(nchw, imgs, hypotheses="selected"), "model.to(memory_format=contiguous_format)"),
        ("bf16", None, "torch.autocast bf16"),
        ("nchw_trunk+bf16", None, "both"),
    ]
    if not with_bf16:
        variants = [v for v in variants if "bf16" not in v[0]]
    n = imgs.shape[0]
    data = Data(img=imgs, edge_index=complete_edge_index(n).to(device), node_rank=torch.arange(n, device=device), num_nodes=n)

    def fastpath_off() -> Any:
        with _mha_fastpath(False):
            return predict_group(model, imgs, hypotheses="selected")

    def fwd(ctx) -> Callable[[], Any]:
        def f() -> Any:
            with ctx():
                return model(data)
        return f

    def with_bf16(m: GraphCoVis) -> Callable[[], Any]:
        def f() -> Any:
            with bf16():
                return predict_group(m, imgs, hypotheses="selected")
        return f

    fns = {"mha_fastpath_off": fastpath_off, "no_grad_forward": fwd(torch.no_grad),
           "inference_mode_forward": fwd(torch.inference_mode), "bf16": with_bf16(model), "nchw_trunk+bf16": with_bf16(nchw)}
    calls = {name: f or fns[name] for name, f, _ in variants}
    times = _time_side_by_side(calls, device, plan.compare_reps)
    rows = []
    for name, _, note in variants:
        s = times[name]
        out = calls[name]()
        diff = float(np.abs(out.poses - ref).max()) if hasattr(out, "poses") else None
        rows.append({"name": name, "s": s, "note": note, "max_pose_diff_vs_baseline": diff})
    # Each option against what it replaces: inference_mode against no_grad (both single
    # forwards), every other row against the fp32 predict_group baseline.
    by_name = {r["name"]: r for r in rows}
    for r in rows:
        r["compared_to"] = "no_grad_forward" if r["name"].endswith("_forward") else "baseline"
        r["speedup"] = by_name[r["compared_to"]]["s"] / r["s"]
    return {"n": 5, "rows": rows}


# ----------------------------------------------------------------------------------------------
# Scaling: one fresh process per configuration
# ----------------------------------------------------------------------------------------------
def _scaling_worker(spec: dict[str, Any]) -> dict[str, Any]:
    """Runs in a fresh process: time and peak memory of one (mode, N) configuration."""
    torch.set_num_threads(spec["threads"])
    device = torch.device(spec["device"])
    cfg = GraphCoVisConfig.from_dict(spec["model"])
    model = _build(cfg, device)
    n, mode, k = spec["n"], spec["mode"], spec["k"]
    imgs = _images(n, cfg.feature.image_height).to(device)
    if mode == "complete":
        run = lambda: predict_group(model, imgs, hypotheses="selected")  # noqa: E731
    else:
        fp = mode.split("-", 1)[1]
        run = lambda: predict_group_sparse(model, imgs, k, first_pass=fp)  # noqa: E731
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)
        base = torch.cuda.memory_allocated(device) / 2**20
    else:
        base = _maxrss_mb()
    t = _time(run, device, spec["reps"])
    res = run()
    edges = res.edge_index.shape[1] if getattr(res, "edge_index", None) is not None else n * (n - 1)
    first = int(res.scored.sum() - n) if getattr(res, "scored", None) is not None else n * (n - 1)
    peak = torch.cuda.max_memory_allocated(device) / 2**20 if device.type == "cuda" else _maxrss_mb()
    return {"mode": mode, "n": n, "s": t["best_s"], "s_per_pano": t["best_s"] / n, "peak_mb": peak,
            "base_mb": base, "delta_mb": peak - base, "mp_edges": int(edges), "first_pass_edges": first,
            "memory": "cuda max_memory_allocated" if device.type == "cuda" else "process max RSS"}


def bench_scaling(cfg: GraphCoVisConfig, device: torch.device, threads: int, plan: Plan) -> dict[str, Any]:
    ctx = mp.get_context("forkserver")
    # The server imports the libraries once and never runs torch work, so every child starts
    # clean (no OpenMP state, no CUDA context) and pays no import time. `benchmarks` first: it
    # silences the upstream warnings before torch_geometric's import. Not this module itself:
    # each child runs it as `__mp_main__` (as under `python -m`), which runpy warns about when
    # the module is already imported.
    ctx.set_forkserver_preload(["benchmarks", "torch", "torch_geometric",
                                *sorted(m for m in sys.modules if m.startswith("graph_covis_pyg."))])
    specs = [{"mode": m, "n": n, "k": plan.k, "threads": threads, "device": str(device),
              "model": cfg.to_dict(), "reps": (plan.reps + 2 if n <= 8 else 2) if plan.reps > 1 else 1}
             for m in SCALING_MODES for n in plan.scaling_sizes]
    # Under ``python -m`` this file is ``__main__``: hand the pool the importable module's worker.
    import importlib

    worker = importlib.import_module("benchmarks.speed")._scaling_worker
    rows = []
    with ctx.Pool(processes=1, maxtasksperchild=1) as pool:
        for spec in specs:
            rows.append(pool.apply(worker, (spec,)))
            r = rows[-1]
            print(f"  scaling {r['mode']:>14} N={r['n']:>2}: {r['s']:.3f} s, {r['s_per_pano'] * 1e3:.1f} ms/pano, "
                  f"peak {r['peak_mb']:.0f} MB", flush=True)
    out: dict[str, Any] = {"k": plan.k, "rows": rows}
    nmax = max(plan.scaling_sizes)
    ref = [r for r in rows if r["mode"] == "complete" and r["n"] == 5]
    for m in ("knn-edges", "knn-descriptor"):
        big = [r for r in rows if r["mode"] == m and r["n"] == nmax]
        if big and ref:
            out[f"{m}_n{nmax}_per_pano_vs_complete_n5"] = big[0]["s_per_pano"] / ref[0]["s_per_pano"]
            out[f"{m}_n{nmax}_peak_mb"] = big[0]["peak_mb"]
            out[f"{m}_n{nmax}_target_met"] = bool(big[0]["peak_mb"] < 4096 and
                                                  big[0]["s_per_pano"] <= 2 * ref[0]["s_per_pano"])
    out["target"] = f"k = {plan.k}, N = 32: peak < 4 GB and time per panorama within 2x of N = 5's (complete)"
    return out


# ----------------------------------------------------------------------------------------------
# Output
# ----------------------------------------------------------------------------------------------
def plot_scaling(scaling: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    for mode in SCALING_MODES:
        rows = sorted((r for r in scaling["rows"] if r["mode"] == mode), key=lambda r: r["n"])
        if not rows:
            continue
        ns = [r["n"] for r in rows]
        label = mode if mode == "complete" else f"{mode} (k={scaling['k']})"
        axes[0].plot(ns, [r["s"] for r in rows], "o-", label=label)
        axes[1].plot(ns, [r["s_per_pano"] * 1e3 for r in rows], "o-", label=label)
        axes[2].plot(ns, [r["peak_mb"] for r in rows], "o-", label=label)
    for ax, title in zip(axes, ("time per group (s)", "time per panorama (ms)", "peak memory (MB)")):
        ax.set_xlabel("N (panoramas)")
        ax.set_title(title)
        ax.grid(alpha=0.3)
    axes[0].set_yscale("log")
    axes[0].legend()
    fig.tight_layout()
    with atomic_open(path, "wb") as f:
        fig.savefig(f, format=Path(path).suffix.lstrip(".") or "png", dpi=120)
    plt.close(fig)


def _print_summary(res: dict[str, Any]) -> None:
    p = res["peak"]
    bf16 = "not measured" if p["bf16_gflops"] is None else f"{p['bf16_gflops']:.0f} GFLOP/s"
    print(f"peak matmul {p['size']}^3: fp32 {p['fp32_gflops']:.0f} GFLOP/s, bf16 {bf16}")
    if not res["settings"]["bf16_fast"]:
        print(f"no fast bf16 kernels on this {res['settings']['device']} ({res['settings']['cpu_capability']}): "
              f"training measured in float32, as the trainer runs here")
    print("origin selection (x single-origin forward):")
    for r in res["origin_selection"]["rows"]:
        print(f"  N={r['n']}: single {r['single_s']:.3f} s | naive {r['naive_ratio']:.2f}x | all {r['all_ratio']:.2f}x"
              f" | shared {r['shared_ratio']:.2f}x | selected {r['selected_ratio']:.2f}x | identical {r['identical']}")
    m = res["message_passing"]
    print(f"message passing ({m['edges']} edges): batched {m['batched_s']:.3f} s, loop {m['loop_s']:.3f} s, "
          f"{m['speedup']:.1f}x, equal {m['equal']} (max diff {m['max_abs_diff']:.1e}); "
          f"{m['batched_gflops']:.0f} vs {m['loop_gflops']:.0f} GFLOP/s")
    for r in res["training"]["rows"]:
        print(f"training batch {r['batch_size']}: {r['step_s']:.3f} s/step, {r['groups_per_s']:.2f} groups/s")
    f = res["flops"]
    for key in ("inference_fp32", "inference_fp32_nchw_trunk", "inference_bf16", "inference_bf16_nchw_trunk", "train_step"):
        if key not in f:
            continue
        v = f[key]
        print(f"{key}: {v['gflops']:.0f} GFLOP/s = {100 * v['utilisation']:.0f}% of the {v['peak_used']} peak")
    for r in res["speedups"]["rows"]:
        print(f"  {r['name']:>24}: {r['s']:.3f} s ({r['speedup']:.2f}x vs {r['compared_to']})")
    for k, v in res["scaling"].items():
        if k.endswith("_vs_complete_n5") or k.endswith("_peak_mb"):
            print(f"scaling {k}: {v:.2f}")


def run(preset: str = "cpu", device: str = "cpu", threads: int | None = None, out: str | Path = DEFAULT_OUT,
        smoke: bool = False) -> dict[str, Any]:
    """Runs every section, writes ``speed.json`` and ``speed.png`` in ``out``, returns the results."""
    dev = torch.device(device)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ValueError("--device cuda: CUDA is not available on this machine")
    if threads is not None:
        torch.set_num_threads(threads)
    threads = torch.get_num_threads()
    plan = Plan.smoke() if smoke else Plan()
    cfg = model_config(preset, smoke)
    model = _build(cfg, dev)
    t0 = time.time()
    res: dict[str, Any] = {"settings": {
        "preset": "smoke" if smoke else preset, "device": str(dev), "threads": threads, "torch": torch.__version__,
        "cpu": platform.processor() or platform.machine(), "cpu_count": os.cpu_count(),
        "cuda": torch.cuda.get_device_name(dev) if dev.type == "cuda" else None,
        "model_config": cfg.to_dict(), "load_average_start": list(os.getloadavg()),
        "date": time.strftime("%Y-%m-%d %H:%M:%S"), "command": " ".join(sys.argv),
        "cpu_capability": torch.backends.cpu.get_cpu_capability(), "bf16_fast": bf16_autocast_supported(dev),
    }}
    # Without fast bf16 kernels (an AVX2-only CPU) bf16 runs reference code (a 2048-cube matmul
    # takes minutes), which no one trains or infers with: the bf16 rows are skipped there.
    bf16 = res["settings"]["bf16_fast"]
    print("peak...", flush=True)
    res["peak"] = bench_peak(dev, plan.matmul_size, plan.reps, bf16=bf16)
    print("origin selection...", flush=True)
    res["origin_selection"] = bench_origin_selection(model, dev, plan)
    print("message passing...", flush=True)
    res["message_passing"] = bench_message_passing(cfg, dev, plan)
    print("training...", flush=True)
    res["training"] = bench_training(cfg, dev, plan, bf16=bf16)
    print("speedups...", flush=True)
    res["speedups"] = bench_speedups(model, cfg, dev, plan, with_bf16=bf16)
    print("flops...", flush=True)
    res["flops"] = bench_flops(model, cfg, dev, plan, res["peak"], res["speedups"], res["training"])
    print("scaling...", flush=True)
    res["scaling"] = bench_scaling(cfg, dev, threads, plan)
    res["settings"]["load_average_end"] = list(os.getloadavg())
    res["settings"]["wall_s"] = time.time() - t0
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    plot_scaling(res["scaling"], out / "speed.png")
    atomic_write_json(out / "speed.json", res, indent=2)
    _print_summary(res)
    print(f"wrote {out / 'speed.json'} and {out / 'speed.png'}")
    return res


PROG = "python -m benchmarks.speed"


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; returns the exit code (bad arguments: ``SystemExit(2)``)."""
    from graph_covis_pyg import __version__
    from graph_covis_pyg.cli_types import positive_int

    ap = argparse.ArgumentParser(prog=PROG, description="Speed and memory of Graph-CoVis inference, message "
                                                        "passing and training, on the machine it runs on.")
    ap.add_argument("--version", action="version", version=f"%(prog)s (graph-covis-pyg {__version__})")
    ap.add_argument("--preset", choices=("cpu", "paper"), default="cpu", help="model preset (default: cpu)")
    ap.add_argument("--device", choices=("cpu", "cuda"), default="cpu", help="(default: cpu)")
    ap.add_argument("--threads", type=positive_int, default=None, help="torch CPU threads (default: torch's)")
    ap.add_argument("--out", default=str(DEFAULT_OUT), help=f"output folder (default: {DEFAULT_OUT})")
    ap.add_argument("--smoke", action="store_true", help="tiny model and sizes, a few seconds (CI)")
    args = ap.parse_args(argv)
    try:
        res = run(args.preset, args.device, args.threads, args.out, args.smoke)
    except ValueError as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return 2
    ok = res["origin_selection"]["identical"] and res["message_passing"]["equal"]
    if not ok:
        print("FAIL: an equality check failed (see speed.json)", file=sys.stderr)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
