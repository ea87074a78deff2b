"""``python -m benchmarks.zind --retrain``: the shipped ``cpu`` checkpoints, reproduced from scratch.

The recipe is a folder of config files, one per step, run in file-name order
(``recipes/cpu/``, :data:`RECIPE_DIR`; :func:`load_recipe`):

``00-data.toml``
    ``[data]`` ``seed``, ``homes``, ``width`` and optionally ``style`` (``"basic"``, the default,
    or ``"real"``): the training data (``python -m datasets.synthetic``).
``10-covispose.toml``, ``20-graphcovis.toml``, ...
    a ``graph-covis train`` stage: ``[train]`` (with ``kind``), ``[model]``, ``[model.feature]``,
    ``[loss]`` as for ``graph-covis train --config`` (the files double as examples of it), and a
    ``[recipe]`` table that ``graph-covis train`` ignores: ``init_from`` (the run whose
    ``best.pt`` the stage starts from) and ``homes_factor`` (train on that many times the data's
    homes, with its val and test homes: ``python -m datasets.synthetic --partition-homes``).
``40-graphcovis-soup.toml`` (a recipe may have soups)
    ``[soup]`` ``of``: ``graph-covis soup`` of those runs' ``best.pt`` (the mean of their weights).
``50-export.toml``
    ``[export]`` ``file = "run"``: ``graph-covis export`` of each run's ``best.pt`` as
    ``<file>.pt`` and its metadata ``<file>.json``.

A step's run folder is ``runs/<name>``, the file name without its number (``21-graphcovis-more.toml``:
``runs/graphcovis-more``). Without a data file the data is :func:`retrain`'s ``train_data``
and ``style``; without an export file the last step of each kind is exported as ``<kind>_cpu``.
So a recipe of three stages is three files: ``10-covispose.toml``, ``20-graphcovis.toml``,
``30-graphcovis-more.toml``; ``python -m benchmarks.retrain FOLDER`` runs one (without the
benchmark that ``python -m benchmarks.zind --retrain`` runs after the shipped recipe).

A stage file holds no folder of this machine. A stage whose model has a frozen trunk
(``model.feature.freeze_trunk``, e.g. the ``lite0`` preset) trains from cached trunk features
(``train.feature_cache``): :func:`retrain` adds ``--set train.feature_cache=DIR``, by default
``feature-cache`` beside the runs folder (:func:`stage_argv`), shared by every such stage (its
files are keyed by image content and trunk weights, so they are never stale).

The shipped ``cpu`` recipe: the training data, ``graph-covis train covispose``, then
``graph-covis train graphcovis --init-from`` its ``best.pt``, then eleven more Graph-CoVis
schedules at a low learning rate, each from the previous stage's ``best.pt`` (the last ten with
the node loss's translation halves at a tenth, the last eight with the relative node loss raised
as well, the last two on groups of 4 and 5 only), then the soup of the last two, then the export
of the CoVisPose stage and the soup. Every stage trains on twice the homes of the training data
with its val and test homes. ``tests/benchmarks/test_retrain.py`` checks that the recipe's
training configs equal the ones recorded in the shipped metadata. On the 2-core development
machine the first ten stages took 2.6, 4.2, 3.3, 3.0, 2.6, 2.7, 1.2, 2.6, 1.2 and 3.0 CPU-hours
(26.3 in all, 14.2 wall-hours at 2 threads, bf16 on AMX) and the eleventh to thirteenth 5.6, 1.5
and 4.0 (3.1, 0.8 and 2.1 wall-hours, float32 on an AVX2-only CPU), 37.3 CPU-hours in all (the
soup: 20 seconds).

``recipes/lite0/`` (``python -m benchmarks.retrain recipes/lite0``): the ``lite0`` preset (a
frozen ImageNet EfficientNet-Lite0 trunk) on ``python -m datasets.synthetic --seed 1 --homes 800
--width 512 --style real``; ``graph-covis train covispose`` (120 epochs from cached trunk
features, one feature variant), ``graph-covis train graphcovis --init-from`` its ``best.pt`` (36
epochs of 512 groups, the copied pairwise parts at a tenth of the learning rate), 24 more
Graph-CoVis epochs from its ``best.pt`` (``30-graphcovis-more.toml``) and the export of the
first and last as ``covispose_lite0`` / ``graphcovis_lite0``. With one training thread, bf16, the other
core busy and the trunk features cached (their one pass: about 7 minutes), the CoVisPose stage
took 0.64 CPU-hours (42 wall-minutes) and the two Graph-CoVis stages about 45 and 30 seconds
per epoch (26 and 16 wall-minutes).

Every stage resumes: a run folder whose ``last.pt`` has all the stage's epochs is kept, one
with an earlier ``last.pt`` continues with ``--resume``, so an interrupted ``--retrain`` picks up where it
stopped; a soup is made again when an ingredient's ``best.pt`` changed.
The same seeds give the same data and draws, but a different thread count or CPU gives
slightly different floating-point results, so retrained metrics match the shipped ones
closely, not bit for bit.
"""
from __future__ import annotations

import json
import os
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence, Union

#: The shipped ``cpu`` checkpoints' recipe folder.
RECIPE_DIR = Path(__file__).resolve().parents[1] / "recipes" / "cpu"
#: Render styles of the synthetic training data (``python -m datasets.synthetic --style``).
STYLES = ("basic", "real")
#: Folder name of the trunk feature cache beside the runs folder (:func:`retrain`).
FEATURE_CACHE_DIR = "feature-cache"


@dataclass(frozen=True)
class Stage:
    """One ``graph-covis train`` run: ``kind``, its stage ``config`` file and further flags.

    ``{runs}`` in a flag is replaced by the runs folder (e.g. the previous stage's ``best.pt``).
    The run folder is ``runs/<name>`` (``name`` defaults to ``kind``; a second stage of the same
    kind needs its own).
    """

    kind: str
    flags: tuple[str, ...] = field(default_factory=tuple)
    name: str = ""
    #: train on this many times the homes of the training data, with its val and test homes
    #: (``python -m datasets.synthetic --partition-homes``; :func:`stage_data`)
    homes_factor: int = 1
    #: the stage's config file (``graph-covis train --config``), if any
    config: Path | None = None
    #: the run whose ``best.pt`` the stage starts from (``--init-from``), if any
    init_from: str = ""

    @property
    def run_name(self) -> str:
        """The stage's run folder name under the runs folder."""
        return self.name or self.kind

    def argv(self, data: Path, runs: Path, extra: Sequence[str] = ()) -> list[str]:
        """``graph-covis`` arguments of this stage (without the program name)."""
        out = ["train", self.kind, "--data", str(data), "--out", str(runs / self.run_name)]
        if self.config is not None:
            out += ["--config", str(self.config)]
        if self.init_from:
            out += ["--init-from", str(runs / self.init_from / "best.pt")]
        return out + [f.replace("{runs}", str(runs)) for f in self.flags] + list(extra)


@dataclass(frozen=True)
class Soup:
    """``graph-covis soup`` of earlier stages' ``best.pt`` (run names ``of``) into ``runs/<name>/best.pt``.

    The soup carries its last ingredient's training config and data (:mod:`graph_covis_pyg.training.soup`),
    so it is validated and exported on that stage's data (``homes_factor``).
    """

    kind: str
    of: tuple[str, ...]
    name: str
    homes_factor: int = 1

    @property
    def run_name(self) -> str:
        """The soup's run folder name under the runs folder."""
        return self.name

    def sources(self, runs: Path) -> list[Path]:
        """The ingredients' ``best.pt`` files."""
        return [runs / name / "best.pt" for name in self.of]

    def argv(self, data: Path, runs: Path) -> list[str]:
        """``graph-covis`` arguments of this soup (without the program name)."""
        return ["soup", *map(str, self.sources(runs)), "--out", str(runs / self.run_name), "--data", str(data)]


@dataclass(frozen=True)
class Export:
    """``graph-covis export`` of runs' ``best.pt``: ``files`` is ``((file stem, run name), ...)``,
    written as ``<stem>.pt`` and ``<stem>.json`` in the checkpoint folder."""

    files: tuple[tuple[str, str], ...]


Step = Union[Stage, Soup, Export]


@dataclass(frozen=True)
class Data:
    """A recipe's data file: ``python -m datasets.synthetic --seed SEED --homes HOMES --width WIDTH
    --style STYLE``."""

    seed: int
    homes: int
    #: panorama width (pixels)
    width: int
    #: render style, one of :data:`STYLES`
    style: str = "basic"

    @property
    def train_data(self) -> tuple[int, int, int]:
        """``(seed, homes, width)``, as :func:`retrain`'s ``train_data``."""
        return (self.seed, self.homes, self.width)


@dataclass(frozen=True)
class Recipe:
    """A recipe folder as loaded by :func:`load_recipe`."""

    #: ``(seed, homes, width)`` of the data file, ``None`` without one
    data: tuple[int, int, int] | None
    steps: tuple[Step, ...]
    #: the data file's render style (one of :data:`STYLES`), ``None`` without a data file
    style: str | None = None


def _table(path: Path, d: dict[str, Any], name: str, keys: dict[str, type]) -> dict[str, Any]:
    t = d.get(name) or {}
    if not isinstance(t, dict):
        raise ValueError(f"{path}: [{name}] must be a table")
    for k, v in t.items():
        if k not in keys:
            raise ValueError(f"{path}: {name}.{k}: unknown key; [{name}] has {', '.join(keys)}")
        want = keys[k]
        if not isinstance(v, want) or (want is int and isinstance(v, bool)):
            raise ValueError(f"{path}: {name}.{k}: expected {want.__name__}, got {v!r}")
    return t


def step_name(path: Path) -> str:
    """A step file's run name: its name without the leading number and the suffix
    (``21-graphcovis-more.toml`` -> ``graphcovis-more``)."""
    return re.sub(r"^\d+[-_]", "", path.stem)


def load_step(path: str | os.PathLike) -> Step | Data:
    """One recipe file: a :class:`Stage` (``[train]``), :class:`Soup` (``[soup]``),
    :class:`Export` (``[export]``) or the :class:`Data` (``[data]``).

    A soup's ``kind`` and ``homes_factor`` are its ingredients' (:func:`load_recipe` fills them in).

    Raises:
        ValueError: naming the file, on a file that is none of these or has unknown keys.
    """
    from graph_covis_pyg.config import load_config_file

    path = Path(path).resolve()
    d = load_config_file(path)
    kinds = [k for k in ("data", "soup", "export", "train") if k in d]
    if len(kinds) != 1:
        raise ValueError(f"{path}: a recipe file has one of [data], [soup], [export] or [train] "
                         f"(a training stage), found {kinds or list(d)}")
    if kinds == ["data"]:
        if set(d) != {"data"}:
            raise ValueError(f"{path}: a data file has only [data]")
        t = _table(path, d, "data", {"seed": int, "homes": int, "width": int, "style": str})
        missing = [k for k in ("seed", "homes", "width") if k not in t]
        if missing:
            raise ValueError(f"{path}: data.{missing[0]} is missing")
        style = t.get("style", "basic")
        if style not in STYLES:
            raise ValueError(f"{path}: data.style: expected one of {', '.join(map(repr, STYLES))}, got {style!r}")
        return Data(t["seed"], t["homes"], t["width"], style)
    if kinds == ["soup"]:
        t = _table(path, d, "soup", {"of": list})
        if set(d) != {"soup"} or len(t.get("of", [])) < 2 or not all(isinstance(x, str) for x in t["of"]):
            raise ValueError(f"{path}: a soup file has only [soup] with of = [two or more run names]")
        return Soup("", tuple(t["of"]), name=step_name(path))
    if kinds == ["export"]:
        t = d["export"]
        if set(d) != {"export"} or not t or not all(isinstance(v, str) for v in t.values()):
            raise ValueError(f"{path}: an export file has only [export] with file = \"run name\" entries")
        return Export(tuple(t.items()))
    rec = _table(path, d, "recipe", {"init_from": str, "homes_factor": int})
    kind = d["train"].get("kind") if isinstance(d["train"], dict) else None
    if kind not in ("covispose", "graphcovis"):
        raise ValueError(f"{path}: train.kind must be \"covispose\" or \"graphcovis\" in a recipe stage, got {kind!r}")
    return Stage(kind, name=step_name(path), homes_factor=rec.get("homes_factor", 1), config=path,
                 init_from=rec.get("init_from", ""))


def load_recipe(folder: str | os.PathLike) -> Recipe:
    """The recipe in ``folder``: its ``*.toml`` (and ``*.json``) files in name order (:func:`load_step`).

    Raises:
        ValueError: naming the file, on a bad file, two steps with one run folder, a stage or
            soup that uses a run no earlier step makes, a soup of several kinds, two data or
            export files, or an export of an unknown run.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise ValueError(f"{folder}: not a recipe folder")
    files = sorted(p for p in folder.iterdir() if p.suffix in (".toml", ".json") and p.is_file())
    if not files:
        raise ValueError(f"{folder}: no recipe files (*.toml)")
    data: Data | None = None
    steps: list[Step] = []
    made: dict[str, Stage | Soup] = {}
    for path in files:
        step = load_step(path)
        if isinstance(step, Data):
            if data is not None:
                raise ValueError(f"{path}: a second data file")
            data = step
            continue
        if isinstance(step, Export):
            unknown = [run for _, run in step.files if run not in made]
            if unknown or any(isinstance(s, Export) for s in steps):
                raise ValueError(f"{path}: exports {unknown[0]!r}, which no earlier step makes" if unknown
                                 else f"{path}: a second export file")
            steps.append(step)
            continue
        used = step.of if isinstance(step, Soup) else (step.init_from,) if step.init_from else ()
        unknown = [run for run in used if run not in made]
        if unknown:
            raise ValueError(f"{path}: uses run {unknown[0]!r}, which no earlier step makes")
        if isinstance(step, Soup):
            kinds = {made[run].kind for run in step.of}
            if len(kinds) != 1:
                raise ValueError(f"{path}: a soup of one kind of model, got {sorted(kinds)}")
            step = Soup(kinds.pop(), step.of, step.name, homes_factor=made[step.of[-1]].homes_factor)
        if step.run_name in made:
            raise ValueError(f"{path}: run folder {step.run_name!r} is an earlier step's too")
        made[step.run_name] = step
        steps.append(step)
    if data is None:
        return Recipe(None, tuple(steps))
    return Recipe(data.train_data, tuple(steps), data.style)


_SHIPPED = load_recipe(RECIPE_DIR)
#: The shipped ``cpu`` checkpoints' recipe steps (``recipes/cpu/``, without its data file).
RECIPE: tuple[Step, ...] = _SHIPPED.steps
#: ``(seed, homes, width)`` of the training data (``recipes/cpu/00-data.toml``): ``python -m
#: datasets.synthetic --seed 1 --homes 800 --width 512 --style real``. ``python -m benchmarks.zind``
#: evaluates the test split of seed 0 (600 homes), another seed and so other homes, none of
#: which the models saw.
TRAIN_DATA: tuple[int, int, int] = _SHIPPED.data  # type: ignore[assignment]
#: Render style of the training data (``recipes/cpu/00-data.toml``: ``"basic"``).
TRAIN_STYLE: str = _SHIPPED.style or "basic"


def trained_stage(recipe: Sequence[Step], stage: Stage | Soup) -> Stage:
    """The training stage whose config ``stage``'s checkpoint records: itself, or a soup's last ingredient."""
    while isinstance(stage, Soup):
        stage = next(s for s in recipe if not isinstance(s, Export) and s.run_name == stage.of[-1])
    return stage


def stage_data(stage: Stage | Soup, train_data: tuple[int, int, int] = TRAIN_DATA) -> tuple[int, ...]:
    """``(seed, homes, width)`` of the data ``stage`` trains on, plus ``partition_homes`` when it
    has more homes than ``train_data`` (the extra homes are all training homes)."""
    seed, homes, width = train_data
    if stage.homes_factor == 1:
        return train_data
    return (seed, homes * stage.homes_factor, width, homes)


def data_folder(data_dir: Path, data: tuple[int, ...], train_data: tuple[int, int, int] = TRAIN_DATA) -> Path:
    """Where :func:`retrain` writes ``data``: ``data_dir`` for ``train_data`` itself, else a
    sibling folder named after its homes."""
    return data_dir if tuple(data) == tuple(train_data) else data_dir.with_name(f"{data_dir.name}-h{data[1]}-p{data[3]}")


def exported(recipe: Sequence[Step]) -> dict[str, Stage | Soup]:
    """``{file stem: step}``: the steps whose ``best.pt`` is exported as ``<stem>.pt`` (the
    :class:`Export` step's; without one, the last step of each kind as ``<kind>_cpu``)."""
    runs = {s.run_name: s for s in recipe if not isinstance(s, Export)}
    exports = [s for s in recipe if isinstance(s, Export)]
    if exports:
        return {stem: runs[run] for stem, run in exports[-1].files}
    return {f"{s.kind}_cpu": s for s in runs.values()}


def shipped_stages(recipe: Sequence[Step]) -> dict[str, Stage | Soup]:
    """``{kind: step}`` of the exported steps (:func:`exported`)."""
    return {step.kind: step for step in exported(recipe).values()}


def training_data_ready(data: Path, train_data: tuple[int, ...] = TRAIN_DATA, style: str = TRAIN_STYLE) -> bool:
    """Whether ``data`` holds the complete synthetic dataset ``(seed, homes, width[, partition_homes])``
    in render ``style`` (one of :data:`STYLES`) of this generator (its manifest records the
    style's generator version, :data:`~graph_covis_pyg.synthetic.generate.STYLE_VERSIONS`)."""
    from graph_covis_pyg.synthetic import MANIFEST_FILE, PARTITION_FILE, data_record
    from graph_covis_pyg.synthetic.generate import STYLE_VERSIONS

    syn = data_record(data).get("synthetic")
    seed, homes, width, *partition = train_data
    want = {"generator_version": STYLE_VERSIONS[style], "seed": seed, "homes": homes, "width": width,
            "partition_homes": partition[0] if partition else None}
    if not (data / PARTITION_FILE).is_file() or syn is None or "splits" in syn or any(
            syn.get(k) != v for k, v in want.items()):
        return False
    manifest = json.loads((data / MANIFEST_FILE).read_text())  # data_record read it
    return manifest.get("style", "basic") == style


def _ensure_data(folder: Path, data: tuple[int, ...], log: Callable[[str], None], style: str = TRAIN_STYLE) -> None:
    from graph_covis_pyg.synthetic import generate_dataset

    seed, homes, width, *partition = data
    if training_data_ready(folder, data, style):
        log(f"training data: reusing {folder}")
        return
    more = f", val/test of the first {partition[0]}" if partition else ""
    log(f"training data: {homes} synthetic homes, seed {seed}, width {width}, style {style}{more} -> {folder}")
    # the homes do not depend on the worker count, so use every core
    generate_dataset(folder, homes=homes, seed=seed, width=width, workers=os.cpu_count() or 1, overwrite=True,
                     partition_homes=partition[0] if partition else None, style=style)


def stage_argv(stage: Stage, data: Path, runs: Path, extra: Sequence[str] = (),
               feature_cache: str | os.PathLike | None = None) -> list[str]:
    """The ``graph-covis`` arguments :func:`retrain` runs ``stage`` with: :meth:`Stage.argv` and,
    when the resolved model has a frozen trunk (``model.feature.freeze_trunk``) and the stage
    and ``extra`` set no ``train.feature_cache``, ``--set train.feature_cache=<feature_cache>``
    (none without ``feature_cache``)."""
    from graph_covis_pyg.cli import parse_train_config

    argv = stage.argv(data, runs, extra)
    if feature_cache is not None:
        cfg = parse_train_config(argv)
        if cfg.model_config().feature.freeze_trunk and not cfg.feature_cache:
            argv += ["--set", f"train.feature_cache={Path(feature_cache)}"]
    return argv


def finished(run: Path, epochs: int) -> bool:
    """Whether ``run/last.pt`` has completed ``epochs`` epochs."""
    last = run / "last.pt"
    if not last.is_file():
        return False
    from graph_covis_pyg.training import load_checkpoint

    return int(load_checkpoint(last)["epoch"]) >= epochs


def retrain(
    data_dir: str | os.PathLike,
    runs_dir: str | os.PathLike,
    checkpoint_dir: str | os.PathLike,
    *,
    recipe: Sequence[Step] | Recipe | str | os.PathLike = RECIPE,
    train_data: tuple[int, int, int] | None = None,
    style: str | None = None,
    extra: Sequence[str] = (),
    feature_cache: str | os.PathLike | None = None,
    log: Callable[[str], None] = print,
) -> dict[str, Path]:
    """Generate the training data, run every step of ``recipe`` and export its checkpoints.

    Args:
        data_dir: where the training data is written (kept and reused when complete); a stage
            with more homes (:attr:`Stage.homes_factor`) gets its own folder beside it
            (:func:`data_folder`).
        runs_dir: one run folder per stage, ``runs_dir/<name>`` (:attr:`Stage.run_name`).
        checkpoint_dir: receives ``<file>.pt`` and ``<file>.json`` of each exported step
            (:func:`exported`).
        recipe: the steps, a :class:`Recipe` or a recipe folder (default: :data:`RECIPE`).
        train_data: ``(seed, homes, width)`` of the synthetic training data (default: the
            recipe's data file, else :data:`TRAIN_DATA`).
        style: its render style, one of :data:`STYLES` (default: the recipe's data file's, else
            :data:`TRAIN_STYLE`).
        extra: flags appended to every ``graph-covis train`` call (tests: tiny runs).
        feature_cache: trunk feature cache of the stages with a frozen trunk
            (:func:`stage_argv`; default: ``feature-cache`` beside ``runs_dir``).

    Returns:
        ``{kind: exported checkpoint path}``.

    Raises:
        RuntimeError: naming the step whose command failed.
        ValueError: a bad recipe folder (:func:`load_recipe`).
    """
    from graph_covis_pyg.cli import main as graph_covis

    if isinstance(recipe, (str, os.PathLike)):
        recipe = load_recipe(recipe)
    if isinstance(recipe, Recipe):
        train_data = train_data or recipe.data
        style = style or recipe.style
        recipe = recipe.steps
    train_data = train_data or TRAIN_DATA
    style = style or TRAIN_STYLE
    if style not in STYLES:
        raise ValueError(f"style: expected one of {', '.join(map(repr, STYLES))}, got {style!r}")
    data_dir, runs, out = Path(data_dir), Path(runs_dir), Path(checkpoint_dir)
    feature_cache = Path(feature_cache) if feature_cache is not None else runs.parent / FEATURE_CACHE_DIR
    runs.mkdir(parents=True, exist_ok=True)
    out.mkdir(parents=True, exist_ok=True)
    done: dict[str, Path] = {}
    for step in recipe:
        if isinstance(step, Export):
            continue
        stage_train_data = stage_data(step, train_data)
        data = data_folder(data_dir, stage_train_data, train_data)
        _ensure_data(data, stage_train_data, log, style)
        if isinstance(step, Soup):
            _make_soup(step, data, runs, log)
        else:
            _train_stage(step, data, runs, extra, feature_cache, log)
    for stem, step in exported(recipe).items():
        stage_train_data = stage_data(step, train_data)
        best, target = runs / step.run_name / "best.pt", out / f"{stem}.pt"
        argv = ["export", str(best), "--out", str(target), "--data",
                str(data_folder(data_dir, stage_train_data, train_data)),
                "--synthetic", ",".join(map(str, stage_train_data)), "--style", style]
        rc = graph_covis(argv)
        if rc != 0:
            raise RuntimeError(f"retrain: exporting {best} exited with {rc}")
        done[step.kind] = target
    return done


def _train_stage(stage: Stage, data: Path, runs: Path, extra: Sequence[str], feature_cache: Path,
                 log: Callable[[str], None]) -> None:
    """Train ``stage`` unless its run is finished; an interrupted run resumes."""
    from graph_covis_pyg.cli import main as graph_covis
    from graph_covis_pyg.cli import parse_train_config

    run, argv = runs / stage.run_name, stage_argv(stage, data, runs, extra, feature_cache)
    if finished(run, parse_train_config(argv).epochs):
        log(f"{stage.kind}: {run} is finished, kept")
        return
    resume = (run / "last.pt").is_file()
    log(f"{stage.kind}: {'resuming' if resume else 'training'} in {run}")
    rc = graph_covis(argv + (["--resume"] if resume else []))
    if rc != 0:
        raise RuntimeError(f"retrain: `graph-covis {' '.join(argv)}` exited with {rc}")


def _make_soup(stage: Soup, data: Path, runs: Path, log: Callable[[str], None]) -> None:
    """Average ``stage``'s ingredients unless its ``best.pt`` is already their soup."""
    from graph_covis_pyg.cli import main as graph_covis
    from graph_covis_pyg.training.soup import SOUP_FILE, soup_finished

    run = runs / stage.run_name
    if soup_finished(run, stage.sources(runs)):
        log(f"{stage.kind}: {run} is the soup of {', '.join(stage.of)} as they are, kept")
        return
    (run / SOUP_FILE).unlink(missing_ok=True)  # made of other weights (an ingredient was retrained)
    log(f"{stage.kind}: averaging {', '.join(stage.of)} into {run}")
    argv = stage.argv(data, runs)
    rc = graph_covis(argv)
    if rc != 0:
        raise RuntimeError(f"retrain: `graph-covis {' '.join(argv)}` exited with {rc}")


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m benchmarks.retrain [RECIPE_DIR] [--dir DIR]``: run a recipe folder (default:
    :data:`RECIPE_DIR`) without the benchmark; ``DIR`` gets ``data/``, ``runs/``, ``feature-cache/``
    and ``checkpoints/``."""
    import argparse

    p = argparse.ArgumentParser(prog="python -m benchmarks.retrain", description="Run a recipe folder's steps (training data, "
                                "`graph-covis train` stages, soups, export) without the benchmark; each step resumes.")
    p.add_argument("recipe", nargs="?", type=Path, default=RECIPE_DIR, help="recipe folder (default: recipes/cpu)")
    p.add_argument("--dir", type=Path, default=Path(__file__).resolve().parent / "retrain",
                   help="training data, run folders, the trunk feature cache and the exported checkpoints/ "
                        "(default: benchmarks/retrain)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    args = p.parse_args(argv)
    try:
        recipe = load_recipe(args.recipe)
        out = retrain(args.dir / "data", args.dir / "runs", args.dir / "checkpoints", recipe=recipe,
                      extra=["--no-progress"] if args.no_progress else [])
    except (ValueError, RuntimeError) as exc:
        print(f"python -m benchmarks.retrain: error: {exc}", file=sys.stderr)
        return 2
    for kind, path in out.items():
        print(f"{kind}: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
