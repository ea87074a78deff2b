r"""Generate a synthetic ZInD-format dataset: homes -> tour folders, partition, statistics.

Every home ``i`` draws all its randomness from :class:`numpy.random.SeedSequence` keyed by
``(seed, i)`` (layout, textures and each panorama's photometry on separate streams), so a
dataset is a pure function of ``(seed, homes, width, style)`` (and ``partition_homes``, which
only moves homes between splits): byte-identical JSON and identical
images whatever the number of worker processes, and home ``i`` is the same home in datasets
of any size. The layout does not depend on ``width`` or on the render ``style`` (``"basic"``,
the default, or the opt-in ``"real"`` look of :mod:`.materials`).

Output folder::

    DIR/0000/zind_data.json, DIR/0000/panos/*.jpg, ...   one ZInD tour per home
    DIR/synthetic_manifest.json                          generator version and arguments
    DIR/zind_partition.json                              train / val / test (80/10/10), last
"""
from __future__ import annotations

import itertools
import json
import math
import os
import re
import shutil
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from multiprocessing import Pool
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from .layouts import HomeLayout, sample_home
from .materials import RealScene, build_real_scene, sample_real_home_style
from .render import RenderScene, build_scene, check_style, render_panorama, sample_home_style
from .shading import render_real_panorama
from .writer import TMP_PREFIX, encode_jpeg, pano_ids, write_json_atomic, write_tour

#: Version of the generator's output; bump it whenever the output of a given seed changes
#: (the benchmark keys its dataset cache on it). ``-2``: the textures' ``sin`` and gamma are
#: computed in float64, so that a seed writes the same bytes on every CPU (``-1``'s float32
#: kernels differed in a few pixels between AVX-512 and AVX2 machines); the homes are ``-1``'s.
GENERATOR_VERSION = "synthetic-zind-2"
#: Generator versions whose homes are the same for a seed (layouts, cameras, partition, labels),
#: which differ only in the panoramas' pixels and hence in the JSON's image checksums.
#: Version of the ``style="real"`` output (:mod:`.materials`, :mod:`.shading`, :mod:`.photo`);
#: its homes are the default style's, only the pixels differ.
GENERATOR_VERSION_REAL = "synthetic-zind-real-1"
#: Generator version written by each render style.
STYLE_VERSIONS = {"basic": GENERATOR_VERSION, "real": GENERATOR_VERSION_REAL}
SAME_HOMES: tuple[frozenset[str], ...] = (
    frozenset({"synthetic-zind-1", "synthetic-zind-2", GENERATOR_VERSION_REAL}),
)


def same_homes(version_a: str | None, version_b: str | None) -> bool:
    """Whether two generator versions write the same homes for a seed (:data:`SAME_HOMES`)."""
    if version_a is None or version_b is None:
        return False
    return version_a == version_b or any({version_a, version_b} <= family for family in SAME_HOMES)
#: Name of the partition file (as in ZInD).
PARTITION_FILE = "zind_partition.json"
#: Name of the file recording how a dataset was generated.
MANIFEST_FILE = "synthetic_manifest.json"
#: Share of tours in val and in test.
VAL_SHARE = TEST_SHARE = 0.1

# Random streams of one home (the spawn key of its SeedSequence is (home, stream, ...)).
_LAYOUT, _TEXTURES, _PHOTOMETRY = 0, 1, 2
# The partition's spawn key has a different length, so it never collides with a home's.
_PARTITION_KEY = (2**32 - 1,)
# Our own entries in a dataset folder (the only ones --overwrite deletes).
_OURS = re.compile(
    rf"[0-9]+|{re.escape(TMP_PREFIX)}.*|{re.escape(PARTITION_FILE)}|{re.escape(MANIFEST_FILE)}"
)


def _rng(seed: int, *key: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=key))


@dataclass
class SyntheticHome:
    """A home's metric ground truth and the textured scene of each of its spaces."""

    layout: HomeLayout
    scenes: list[RenderScene] | list[RealScene]  # aligned with layout.spaces()


def synthesize_home(seed: int, index: int, style: str = "basic") -> SyntheticHome:
    """Home ``index`` of the dataset of ``seed``: layout, cameras and textures.

    ``style`` (:data:`~.render.RENDER_STYLES`) picks the materials; the layout and cameras do
    not depend on it."""
    layout = sample_home(_rng(seed, index, _LAYOUT))
    rng = _rng(seed, index, _TEXTURES)
    if check_style(style) == "real":
        real = sample_real_home_style(rng)
        return SyntheticHome(layout, [build_real_scene(space, real, rng) for space in layout.spaces()])
    home_style = sample_home_style(rng)
    return SyntheticHome(layout, [build_scene(space, home_style, rng) for space in layout.spaces()])


def render_home(home: SyntheticHome, seed: int, index: int, width: int) -> dict[str, np.ndarray]:
    """Every panorama ``[width // 2, width, 3]`` uint8 of ``home`` by pano id."""
    images = {}
    spaces = home.layout.spaces()
    ids = [space_ids for floor in pano_ids(home.layout) for space_ids in floor]
    number = 0
    for space, scene, names in zip(spaces, home.scenes, ids):
        for k in range(space.num_panos):
            rng = _rng(seed, index, _PHOTOMETRY, number)
            render = render_real_panorama if isinstance(scene, RealScene) else render_panorama
            images[names[k]] = render(scene, space.poses[k], space.camera_heights[k], width, rng)
            number += 1
    return images


def tour_name(index: int) -> str:
    """Folder name of home ``index``: 4 digits, like ZInD's partition ids."""
    return f"{index:04d}"


def _write_home(args: tuple[str, int, int, int, str]) -> int:
    """Worker: synthesise, render and write one home; returns its number of panoramas."""
    out, seed, index, width, style = args
    home = synthesize_home(seed, index, style)
    jpegs = {k: encode_jpeg(v) for k, v in render_home(home, seed, index, width).items()}
    write_tour(out, tour_name(index), home.layout, jpegs)
    return len(jpegs)


def make_partition(tour_ids: list[str], seed: int, partition_homes: int | None = None) -> dict[str, list[str]]:
    """Seeded train / val / test split of ``tour_ids`` (about 80/10/10; with 3 or more tours
    val and test get at least one each).

    With ``partition_homes`` the split is drawn over the first ``partition_homes`` tours only,
    exactly as for a dataset of that many, and every later tour goes to train: more training
    homes with the same val and test homes.
    """
    extra: list[str] = []
    if partition_homes is not None:
        tour_ids, extra = tour_ids[:partition_homes], tour_ids[partition_homes:]
    n = len(tour_ids)
    n_val = max(1, round(VAL_SHARE * n)) if n >= 3 else 0
    n_test = max(1, round(TEST_SHARE * n)) if n >= 3 else (1 if n == 2 else 0)
    order = _rng(seed, *_PARTITION_KEY).permutation(n)
    ids = [tour_ids[k] for k in order]
    return {
        "train": sorted(ids[n_val + n_test :] + extra),
        "val": sorted(ids[:n_val]),
        "test": sorted(ids[n_val : n_val + n_test]),
    }


def _check_int(name: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _prepare_folder(out: Path, overwrite: bool) -> None:
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"output path {out} exists and is not a folder")
    if out.is_dir():
        entries = list(out.iterdir())
        if entries and not overwrite:
            raise FileExistsError(
                f"output folder {out} is not empty (pass --overwrite to replace it)"
            )
        for entry in entries:
            if not _OURS.fullmatch(entry.name):
                continue  # never delete what the generator did not write
            if entry.is_dir():
                shutil.rmtree(entry)
            else:
                entry.unlink()
    out.mkdir(parents=True, exist_ok=True)


def generate_dataset(
    out: str | Path,
    homes: int,
    seed: int,
    width: int = 512,
    workers: int = 1,
    overwrite: bool = False,
    progress: bool = True,
    splits: Sequence[str] | None = None,
    partition_homes: int | None = None,
    style: str = "basic",
) -> Path:
    """Write ``homes`` synthetic ZInD tours and their partition into ``out``.

    Args:
        out: dataset folder (created; must be empty or missing unless ``overwrite``).
        homes: number of homes (tours ``0000 ... homes - 1``).
        seed: dataset seed (integer >= 0).
        width: panorama width in pixels (even, >= 8); images are ``width // 2`` high
            (default: 512).
        workers: processes; the output does not depend on it (default: 1).
        overwrite: delete the generator's earlier output in ``out`` first (tour folders,
            ``.tmp-*``, the partition and manifest files; nothing else) (default: ``False``).
        progress: show a tqdm progress bar (default: ``True``).
        splits: render only the homes of these splits (e.g. ``("val",)``); the tours written
            are byte-identical to the full dataset's and the partition lists them under their
            split, the other splits empty (default: all).
        partition_homes: draw val and test from the first ``partition_homes`` homes, as a
            dataset of that many homes does, and put all later homes in train (default: all
            homes are partitioned). ``homes=4800, partition_homes=2400`` has twice the training
            homes of the 2400-home dataset and the same val and test homes.
        style: render style, ``"basic"`` or ``"real"`` (:data:`~.render.RENDER_STYLES`); the
            homes, cameras and labels are the same, only the panoramas differ. A ``"real"``
            dataset records :data:`GENERATOR_VERSION_REAL` and ``"style"`` in its manifest
            (default: ``"basic"``).

    Returns:
        ``out`` as a :class:`~pathlib.Path`.

    Raises:
        ValueError: on a bad count, seed, width or style, or ``partition_homes`` not in
            ``[1, homes]``.
        FileExistsError: ``out`` is a file, or a non-empty folder and ``overwrite`` is False.
    """
    homes = _check_int("homes", homes, 1)
    seed = _check_int("seed", seed, 0)
    workers = _check_int("workers", workers, 1)
    width = _check_int("width", width, 8)
    check_style(style)
    if width % 2:
        raise ValueError(f"width must be even (images are width x width/2), got {width}")
    if partition_homes is not None:
        partition_homes = _check_int("partition_homes", partition_homes, 1)
        if partition_homes > homes:
            raise ValueError(f"partition_homes must be <= homes ({homes}), got {partition_homes}")
    out = Path(out)
    _prepare_folder(out, overwrite)

    ids = [tour_name(i) for i in range(homes)]
    partition = make_partition(ids, seed, partition_homes)
    if splits is not None:
        unknown = sorted(set(splits) - set(partition))
        if unknown:
            raise ValueError(f"splits: unknown {unknown}; the partition has {sorted(partition)}")
        partition = {k: (v if k in splits else []) for k, v in partition.items()}
    chosen = sorted(int(t) for v in partition.values() for t in v)
    jobs = [(str(out), seed, i, width, style) for i in chosen]
    panos = 0
    with tqdm(total=len(jobs), desc="synthetic homes", unit="home", disable=not progress) as bar:
        if workers == 1:
            for job in jobs:
                panos += _write_home(job)
                bar.update()
        else:
            with Pool(min(workers, len(jobs))) as pool:
                for count in pool.imap_unordered(_write_home, jobs):
                    panos += count
                    bar.update()

    manifest = {"generator_version": STYLE_VERSIONS[style], "seed": seed, "homes": homes,
                "width": width, "panos": panos}
    if style != "basic":
        manifest["style"] = style
    if splits is not None:
        manifest["splits"] = sorted(splits)
    if partition_homes is not None and partition_homes < homes:
        manifest["partition_homes"] = partition_homes
    write_json_atomic(out / MANIFEST_FILE, manifest)
    write_json_atomic(out / PARTITION_FILE, partition)  # last: marks completion
    return out


def data_record(root: str | os.PathLike) -> dict[str, Any]:
    """Where a model's training data came from, for checkpoints and their metadata:
    ``{"root": absolute path}``, plus ``"synthetic": {seed, homes, width, generator_version}``
    (and ``partition_homes`` or ``splits`` where it was generated with them) when ``root`` was
    written by :func:`generate_dataset` (read from its manifest), which is enough to regenerate
    it and to tell whether a synthetic test split is held out from it."""
    root = Path(root)
    record: dict[str, Any] = {"root": str(root.resolve())}
    try:
        manifest = json.loads((root / MANIFEST_FILE).read_text())
    except (OSError, ValueError):
        return record
    if isinstance(manifest, dict):
        keys = ("seed", "homes", "width", "generator_version") + tuple(
            k for k in ("splits", "partition_homes") if k in manifest)
        record["synthetic"] = {k: manifest.get(k) for k in keys}
    return record


# ----------------------------------------------------------------------------
# Statistics
# ----------------------------------------------------------------------------
def _sample_groups(n: int, k: int, limit: int, rng: np.random.Generator) -> list[tuple[int, ...]]:
    """Up to ``limit`` distinct ``k``-subsets of ``range(n)`` (all of them when few)."""
    if n < k:
        return []
    if math.comb(n, k) <= limit:
        return list(itertools.combinations(range(n), k))
    groups: set[tuple[int, ...]] = set()
    while len(groups) < limit:
        groups.add(tuple(sorted(rng.choice(n, size=k, replace=False).tolist())))
    return sorted(groups)


def dataset_stats(
    root: str | Path, groups_per_space: int = 20, columns: int = 128, seed: int = 0
) -> dict[str, Any]:
    """Co-visibility statistics of a ZInD-format dataset, read back with the project's reader.

    Args:
        root: dataset folder (tour folders named by digits).
        groups_per_space: groups of each size sampled per space (default: 20).
        columns: label columns ``W`` for the co-visibility scores (default: 128).
        seed: group sampling seed (default: 0).

    Returns:
        ``{"spaces": int, "panos": int, "group_sizes": {n: spaces with n panos},
        "pair_scores": [P] floats, "groups": {k: {"total", "fully", "partially",
        "mean_connectivity_percent"}} for k in 3, 4, 5}``.
    """
    from ..data.zind import read_zind_tour
    from ..geometry.labels import connectivity_percent, is_fully_connected, pair_score_matrix

    rng = np.random.default_rng(seed)
    sizes: Counter[int] = Counter()
    scores: list[float] = []
    groups = {k: {"total": 0, "fully": 0, "partially": 0, "connectivity": []} for k in (3, 4, 5)}
    panos = 0
    for tour_dir in sorted(p for p in Path(root).iterdir() if p.is_dir() and p.name.isdigit()):
        for space in read_zind_tour(tour_dir).spaces:
            n = len(space.panos)
            sizes[n] += 1
            panos += n
            if n < 2:
                continue
            matrix = pair_score_matrix(space, space.panos, columns)
            scores.extend(matrix[np.triu_indices(n, 1)].tolist())
            for k, acc in groups.items():
                for group in _sample_groups(n, k, groups_per_space, rng):
                    sub = matrix[np.ix_(group, group)]
                    full = is_fully_connected(sub)
                    acc["total"] += 1
                    acc["fully" if full else "partially"] += 1
                    acc["connectivity"].append(connectivity_percent(sub))
    return {
        "spaces": sum(sizes.values()),
        "panos": panos,
        "group_sizes": dict(sorted(sizes.items())),
        "pair_scores": scores,
        "groups": {
            k: {
                "total": g["total"],
                "fully": g["fully"],
                "partially": g["partially"],
                "mean_connectivity_percent": (
                    float(np.mean(g["connectivity"])) if g["connectivity"] else float("nan")
                ),
            }
            for k, g in groups.items()
        },
    }


# Partially connected share of the test groups in the paper (Table 2: 52/1255, 108/545, 133/352).
_PAPER_PARTIAL_SHARE = {3: 52 / 1255, 4: 108 / 545, 5: 133 / 352}


def format_stats(stats: dict[str, Any]) -> str:
    """Human-readable summary of :func:`dataset_stats`."""
    lines = [f"spaces: {stats['spaces']}, panoramas: {stats['panos']}"]
    lines.append(
        "panoramas per space: " + ", ".join(f"{n}: {c}" for n, c in stats["group_sizes"].items())
    )
    s = np.asarray(stats["pair_scores"])
    if len(s):
        q = np.quantile(s, [0.1, 0.25, 0.5, 0.75, 0.9])
        hist, _ = np.histogram(s, bins=[0, 0.1, 0.25, 0.5, 0.75, 1.0 + 1e-9])
        lines.append(
            f"pair co-visibility scores ({len(s)} pairs): quantiles 10/25/50/75/90% = "
            + " / ".join(f"{v:.2f}" for v in q)
        )
        lines.append(
            "  share in [0,.1) [.1,.25) [.25,.5) [.5,.75) [.75,1]: "
            + " ".join(f"{v / len(s):.0%}" for v in hist)
        )
    lines.append(
        "groups (sampled per space): size  total  fully  partially  mean connectivity  paper partial"
    )
    for k, g in stats["groups"].items():
        share = g["partially"] / g["total"] if g["total"] else float("nan")
        lines.append(
            f"  {k}: {g['total']:6d} {g['fully']:6d} {g['partially']:6d} ({share:.0%})"
            f"  {g['mean_connectivity_percent']:6.1f}%  {_PAPER_PARTIAL_SHARE[k]:.0%}"
        )
    return "\n".join(lines)
