"""What ``python -m benchmarks.zind`` evaluates: the checkpoints, the synthetic test (or val)
homes, cached on disk, and the spaces of a ZInD-format folder."""
from __future__ import annotations

import json
import os
import re
import shutil
import warnings
from pathlib import Path
from typing import Any, Callable

from graph_covis_pyg.io import atomic_write_json
from graph_covis_pyg.weights import shipped_checkpoint

__all__ = ["BenchmarkError", "log", "checkpoint_paths", "load_models", "trained_render", "leakage_warning",
           "image_height", "num_columns", "synthetic_folder", "synthetic_homes_ready", "write_synthetic_homes",
           "prepare_synthetic", "load_eval_spaces", "MANHATTAN_RENDER_WIDTH", "MANHATTAN_WORKERS", "manhattan_files", "manhattan_params",
           "manhattan_cache_dir"]

HERE = Path(__file__).resolve().parent
#: The shipped weights, installed with the package (:mod:`graph_covis_pyg.weights`).
DEFAULT_CHECKPOINT_DIR = shipped_checkpoint("graphcovis").parent
DEFAULT_DATA_DIR = HERE / "data"
#: Defaults of the synthetic benchmark: the test split of ``python -m datasets.synthetic --seed 0
#: --homes 600 --width 256``. The shipped ``cpu`` checkpoints train on seed 1
#: (``benchmarks.retrain.TRAIN_DATA``): another seed draws other homes, so every test home is
#: held out (:func:`leakage_warning` says when a seed's partition is not).
DEFAULT_SEED = 0
DEFAULT_HOMES = 600
#: Panorama width the training data is rendered at; the models' image cache resizes it to their
#: input size, so the test homes must be rendered at the same width to look like training data.
#: Without ``--width`` / ``--style`` the test homes are rendered as the Graph-CoVis checkpoint's
#: recorded training data was (:func:`trained_render`); these are the values for a checkpoint
#: that records none (the shipped ``cpu`` weights' own: 256 px, the basic style).
DEFAULT_WIDTH = 256
#: Render style of the synthetic homes (``datasets.synthetic --style``), see :data:`DEFAULT_WIDTH`.
DEFAULT_STYLE = "basic"
STYLES = ("basic", "real")
#: Groups per size. cpu preset, one thread: Graph-CoVis with origin selection takes 0.2 / 0.4 /
#: 0.7 CPU-s on a group of 3 / 4 / 5, CoVisPose on all pairs 0.13 / 0.17 / 0.21 s, so
#: 3 x 100 groups take about 3 to 4 minutes of one core, about 6 on 2 cores shared with a training run.
DEFAULT_GROUPS_PER_SIZE = 100
#: One torch thread: evaluation is many small forward passes, and on 2 cores shared with another
#: job (a training run) two threads measured about twice as slow in wall time as one.
DEFAULT_THREADS = 1
#: Processes that render the synthetic homes (the images do not depend on it).
RENDER_WORKERS = min(2, os.cpu_count() or 1)
SMOKE_GROUPS_PER_SIZE = 3
SMOKE_HOMES = 20
GROUP_SIZES = (3, 4, 5)
BENCHMARK_MANIFEST = "benchmark_manifest.json"
KINDS = ("covispose", "graphcovis")
#: Columns of the ground-truth co-visibility scores that decide connectivity: the paper's W,
#: whatever the evaluated models' W, so that groups are classified the same for every preset.
SCORE_COLUMNS = 256


class BenchmarkError(Exception):
    """A user error: printed as one line on stderr, exit code 2."""


def log(msg: str) -> None:
    """A progress line on stdout (flushed, so that it interleaves with tqdm on stderr)."""
    print(msg, flush=True)


# ----------------------------------------------------------------------------
# Checkpoints
# ----------------------------------------------------------------------------
def checkpoint_paths(checkpoint_dir: str | os.PathLike, preset: str) -> dict[str, Path]:
    """``{"covispose": DIR/covispose_<preset>.pt, "graphcovis": DIR/graphcovis_<preset>.pt}``.

    Raises:
        BenchmarkError: naming the first missing file.
    """
    d = Path(checkpoint_dir)
    paths = {k: d / f"{k}_{preset}.pt" for k in KINDS}
    for k, p in paths.items():
        if not p.is_file():
            raise BenchmarkError(
                f"checkpoint not found: {p} (train it with `graph-covis train {k} --preset {preset} ...` "
                f"and copy best.pt there, or pass --checkpoint-dir)"
            )
    return paths


def _top_level_diff(a: dict, b: dict) -> list[str]:
    return sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))


def load_models(paths: dict[str, Path], preset: str, device: str) -> tuple[dict[str, Any], dict[str, Any]]:
    """Load both checkpoints, check their preset and that they see the same images.

    A checkpoint written by ``graph-covis train`` records its preset in ``train_config``: a
    mismatch with ``preset`` is an error. Without ``train_config`` (hand-made checkpoints) the
    model config is compared with the preset's and a difference is only reported.

    Returns:
        ``(models by kind, info by kind)``; info has ``path``, ``sha256``, ``preset`` (or
        ``None``), ``model_config``.

    Raises:
        BenchmarkError: unreadable checkpoint, wrong kind or preset, or different image heights.
    """
    from graph_covis_pyg.models.config import CoVisPoseConfig, GraphCoVisConfig
    from graph_covis_pyg.training.checkpoint import CheckpointError, file_sha256, load_checkpoint
    from graph_covis_pyg.training.loop import build_model

    configs = {"covispose": CoVisPoseConfig, "graphcovis": GraphCoVisConfig}
    models, info = {}, {}
    for kind, path in paths.items():
        try:
            ckpt = load_checkpoint(path, kind=kind)
        except (CheckpointError, FileNotFoundError) as exc:
            raise BenchmarkError(str(exc)) from exc
        trained = (ckpt.get("train_config") or {}).get("preset")
        if trained is not None and trained != preset and not (  # another name for the same preset: lite0, cpu
                trained in configs[kind].presets and configs[kind].preset(trained) == configs[kind].preset(preset)):
            raise BenchmarkError(f"{path}: trained with --preset {trained}, but this run asks for --preset {preset}")
        if trained is None:
            diff = _top_level_diff(ckpt["model_config"], configs[kind].preset(preset).to_dict())
            if diff:
                log(f"note: {path.name} records no training preset and differs from the {preset!r} "
                    f"preset in {', '.join(diff)}; evaluating it as saved")
        try:
            model = build_model(kind, ckpt["model_config"])
            model.load_state_dict(ckpt["model"])
        except (ValueError, RuntimeError, KeyError) as exc:
            raise BenchmarkError(f"{path}: cannot build the model it describes ({exc})") from exc
        models[kind] = model.to(device).eval()
        info[kind] = {"path": str(path), "sha256": file_sha256(path), "preset": trained,
                      "model_config": ckpt["model_config"], "trained_on": _trained_on(path, ckpt)}
    heights = {k: info[k]["model_config"]["feature"]["image_height"] for k in models}
    if len(set(heights.values())) != 1:
        raise BenchmarkError(f"the checkpoints see different image heights {heights}; both must see the same images")
    return models, info


def trained_render(info: dict[str, Any]) -> tuple[str, int]:
    """``(style, width)`` the Graph-CoVis checkpoint's synthetic training data was rendered at
    (:data:`DEFAULT_STYLE`, :data:`DEFAULT_WIDTH` where it records none)."""
    from graph_covis_pyg.synthetic.generate import GENERATOR_VERSION_REAL

    syn = ((info.get("graphcovis") or {}).get("trained_on") or {}).get("synthetic") or {}
    style = syn.get("style") or ("real" if syn.get("generator_version") == GENERATOR_VERSION_REAL else DEFAULT_STYLE)
    width = syn.get("width")
    return (style if style in STYLES else DEFAULT_STYLE), (int(width) if isinstance(width, int) else DEFAULT_WIDTH)


def _trained_on(path: Path, ckpt: dict[str, Any]) -> dict[str, Any] | None:
    """What a checkpoint was trained on: the ``data`` record of the metadata JSON beside an
    exported checkpoint, else the checkpoint's own (every ``graph-covis train`` checkpoint has
    one), else ``None``."""
    try:
        meta = json.loads(path.with_suffix(".json").read_text())
        if isinstance(meta, dict) and isinstance(meta.get("data"), dict):
            return meta["data"]
    except (OSError, ValueError):
        pass
    data = ckpt.get("data")
    return data if isinstance(data, dict) else None


def leakage_warning(
    trained_on: dict[str, Any] | None, seed: int, homes: int, version: str, split: str = "test"
) -> str | None:
    """Why the synthetic ``split`` (test or val) of ``(seed, homes)`` may not be held out from a
    checkpoint's training data.

    Home ``i`` of a seed is the same home whatever the number of homes, but the train / val /
    test partition depends on that number: the same seed with another ``homes`` can put this
    split's homes in the training split, unless that data was generated with
    ``partition_homes == homes`` (its extra homes are all train). Another seed (or a generator
    version with other homes, :func:`~graph_covis_pyg.synthetic.same_homes`) gives other homes.
    Returns ``None`` when the split is held out or the checkpoint does not say what it was
    trained on.
    """
    from graph_covis_pyg.synthetic import same_homes

    syn = (trained_on or {}).get("synthetic")
    if not syn or not same_homes(syn.get("generator_version"), version) or syn.get("seed") != seed:
        return None
    partitioned = syn.get("partition_homes") or syn.get("homes")  # val/test drawn from these
    if partitioned != homes:
        return (f"it was trained on seed {seed} with {syn.get('homes')} homes partitioned as {partitioned}; "
                f"the {split} split of {homes} homes is partitioned differently and may contain its training homes")
    return None


def image_height(info: dict[str, Any]) -> int:
    """The image height both models see (pixels)."""
    return int(info["graphcovis"]["model_config"]["feature"]["image_height"])


def num_columns(info: dict[str, Any]) -> int:
    """``W``, Graph-CoVis's feature columns (the ground-truth co-visibility scores use it)."""
    return int(info["graphcovis"]["model_config"]["feature"]["num_columns"])


# ----------------------------------------------------------------------------
# Synthetic test (or val) homes
# ----------------------------------------------------------------------------
#: Splits the benchmark evaluates: ``test`` for the tables, ``val`` to choose between models
#: with the paper's protocol (origin selection, both baselines) without looking at the test homes.
SPLITS = ("test", "val")


def synthetic_folder(data_dir: str | os.PathLike, seed: int, homes: int, width: int, split: str = "test",
                     style: str = DEFAULT_STYLE) -> Path:
    """Cache folder of the synthetic ``split`` homes of ``(seed, homes, width, style)``."""
    from graph_covis_pyg.synthetic.generate import STYLE_VERSIONS

    return Path(data_dir) / f"{STYLE_VERSIONS[style]}-s{seed}-h{homes}-w{width}-{split}"


def _manifest_key(seed: int, homes: int, width: int, split: str, style: str = DEFAULT_STYLE) -> dict[str, Any]:
    from graph_covis_pyg.synthetic.generate import STYLE_VERSIONS

    return {"generator_version": STYLE_VERSIONS[style], "seed": seed, "homes": homes, "width": width,
            "split": split, "style": style}


_OURS = re.compile(r"[0-9]+|\.tmp-.*|zind_partition\.json|synthetic_manifest\.json|" + re.escape(BENCHMARK_MANIFEST))


def synthetic_homes_ready(folder: Path, seed: int, homes: int, width: int, split: str = "test",
                          style: str = DEFAULT_STYLE) -> bool:
    """Whether ``folder`` holds the complete ``split`` homes of ``(seed, homes, width, style)``."""
    try:
        manifest = json.loads((folder / BENCHMARK_MANIFEST).read_text())
    except (OSError, ValueError):
        return False
    key = _manifest_key(seed, homes, width, split, style)
    if {k: manifest.get(k) for k in key} != key:
        return False
    return all((folder / t / "zind_data.json").is_file() for t in manifest.get("tours", []))


def write_synthetic_homes(
    folder: str | os.PathLike, seed: int, homes: int, width: int, progress: bool = True, split: str = "test",
    style: str = DEFAULT_STYLE,
) -> list[str]:
    """Render the ``split`` (``test`` or ``val``) of the synthetic dataset ``(seed, homes, width)``
    in render ``style`` into ``folder``.

    The tours are byte-identical to those ``generate_dataset(out, homes, seed, width)`` writes
    (each home is a pure function of ``(seed, index)``, the partition of ``(seed, homes)``); only
    the tours of ``split`` are rendered. ``zind_partition.json`` lists them under ``split`` and
    ``benchmark_manifest.json``, written last, marks the folder complete.

    Raises:
        BenchmarkError: ``folder`` holds files this function did not write.

    Returns:
        The tour ids of ``split``.
    """
    from graph_covis_pyg.synthetic import generate_dataset, make_partition, tour_name

    if split not in SPLITS:
        raise BenchmarkError(f"split must be one of {', '.join(SPLITS)}, got {split!r}")
    folder = Path(folder)
    if folder.is_dir():
        foreign = sorted(e.name for e in folder.iterdir() if not _OURS.fullmatch(e.name))
        if foreign:
            raise BenchmarkError(f"{folder} holds files the benchmark did not write ({', '.join(foreign[:3])}); "
                                 "remove them or pick another --data-dir")
        for e in folder.iterdir():  # an incomplete or outdated earlier attempt
            shutil.rmtree(e) if e.is_dir() else e.unlink()
    folder.mkdir(parents=True, exist_ok=True)
    tours = make_partition([tour_name(i) for i in range(homes)], seed)[split]
    generate_dataset(folder, homes, seed, width, workers=RENDER_WORKERS, overwrite=True, progress=progress,
                     splits=(split,), style=style)
    atomic_write_json(folder / BENCHMARK_MANIFEST, {**_manifest_key(seed, homes, width, split, style), "tours": tours})
    return tours


def prepare_synthetic(data_dir: Path, seed: int, homes: int, width: int, progress: bool, split: str = "test",
                      style: str = DEFAULT_STYLE) -> Path:
    """The cached synthetic ``split`` homes, generated when missing or outdated."""
    folder = synthetic_folder(data_dir, seed, homes, width, split, style)
    if synthetic_homes_ready(folder, seed, homes, width, split, style):
        log(f"reusing synthetic {split} homes in {folder}")
    else:
        log(f"generating the synthetic {split} homes of (seed {seed}, {homes} homes, width {width}, style {style}) "
            f"into {folder}")
        write_synthetic_homes(folder, seed, homes, width, progress, split, style)
    return folder


#: Width of the render the synthetic benchmark reads Manhattan yaws from: line segments need more
#: pixels than the models (at 256 px most panoramas abstain, at 512 px 69% of flagged pairs are
#: within 1°, at 1024 px all of them; docs/manhattan.md).
MANHATTAN_RENDER_WIDTH = 1024
#: Processes that detect the Manhattan yaws (line segments are per panorama and CPU-bound).
MANHATTAN_WORKERS = 2


def manhattan_files(root: Path, data_config: dict[str, Any], args: Any, progress: bool) -> Callable[[str], Path]:
    """Where each panorama's Manhattan yaw is read from: the image itself for real ZInD (and for
    synthetic homes at least :data:`MANHATTAN_RENDER_WIDTH` wide), else the same panorama in a
    :data:`MANHATTAN_RENDER_WIDTH`-wide render of the same homes (generated when missing; each home
    is a pure function of its seed and index, so the two renders show the same scene)."""
    if args.zind_root is not None or data_config["width"] >= MANHATTAN_RENDER_WIDTH:
        return Path
    fine = prepare_synthetic(args.data_dir, args.seed, args.homes, MANHATTAN_RENDER_WIDTH, progress, args.split,
                             data_config["style"])
    base = Path(root).resolve()
    return lambda p: fine / Path(p).resolve().relative_to(base)


def manhattan_params(args: Any) -> Any:
    """The line detector's settings: the defaults (for photographs) on real ZInD, views at the
    render's own pixel density on the synthetic homes
    (:data:`graph_covis_pyg.geometry.manhattan.RENDER_PARAMS`)."""
    from graph_covis_pyg.geometry.manhattan import RENDER_PARAMS, ManhattanParams

    return ManhattanParams() if args.zind_root is not None else RENDER_PARAMS


def manhattan_cache_dir() -> Path:
    """Folder of the Manhattan yaws already detected (:func:`graph_covis_pyg.posegraph.snap.default_cache_dir`)."""
    from graph_covis_pyg.posegraph.snap import default_cache_dir

    return default_cache_dir()


# ----------------------------------------------------------------------------
# Spaces
# ----------------------------------------------------------------------------
def load_eval_spaces(root: Path, min_panos: int, split: str = "test") -> tuple[list[Any], str]:
    """Spaces to evaluate under a ZInD-format ``root``, and which set they are.

    The official ``split`` (test or val) when ``zind_partition.json`` lists tours of it present
    under ``root``; else every space of every tour folder found (``"tours"``).

    Returns:
        ``(spaces, split | "tours")``.
    """
    from graph_covis_pyg.data.splits import PARTITION_FILE, load_split_spaces, load_tour_spaces
    from graph_covis_pyg.data.zind import ZindFormatError

    if not root.is_dir():
        raise BenchmarkError(f"{root}: no such folder")
    try:
        if (root / PARTITION_FILE).is_file():
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                spaces = load_split_spaces(root, split, min_panos=min_panos)
            if spaces:
                for w in caught:
                    log(f"note: {w.message}")
                return spaces, split
        spaces = load_tour_spaces(root, min_panos=min_panos)
    except (ZindFormatError, FileNotFoundError, ValueError) as exc:
        raise BenchmarkError(str(exc)) from exc
    return spaces, "tours"

