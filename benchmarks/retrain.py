"""``python -m benchmarks.zind --retrain``: the shipped ``cpu`` checkpoints, reproduced from scratch.

The recipe below is the one place that says how ``benchmarks/checkpoints/*_cpu.pt`` were made:
the training data (``python -m datasets.synthetic``), then ``graph-covis train covispose``,
then ``graph-covis train graphcovis --init-from`` the first stage's ``best.pt``, then eleven more
Graph-CoVis schedules at a low learning rate (:func:`low_rate_schedule`), each ``--init-from`` the
previous stage's ``best.pt`` (the last ten with the node loss's translation halves at a tenth,
the last eight with the relative node loss raised as well, the last two on groups of 4 and 5
only), then ``graph-covis soup`` of the last two (:class:`Soup`: the mean of their weights), then
``graph-covis export`` of the last ``best.pt`` of each kind with its metadata. Every stage trains
on twice the homes of :data:`TRAIN_DATA` with its val and test homes (``Stage.homes_factor``).
``tests/benchmarks/test_retrain.py`` checks that the recipe's training configs equal the ones
recorded in the shipped metadata.

Every stage resumes: a run folder whose ``last.pt`` has all the stage's epochs is kept, one
with an earlier ``last.pt`` continues with ``--resume``, so an interrupted ``--retrain`` picks up where it
stopped; a soup is made again when an ingredient's ``best.pt`` changed. On the 2-core development
machine the first ten stages took 2.6, 4.2, 3.3, 3.0, 2.6, 2.7, 1.2, 2.6, 1.2 and 3.0 CPU-hours
(26.3 in all, 14.2 wall-hours at 2 threads, bf16 on AMX) and the eleventh to thirteenth 5.6, 1.5
and 4.0 (3.1, 0.8 and 2.1 wall-hours, float32 on an AVX2-only CPU), 37.3 CPU-hours in all (the
soup: 20 seconds);
the same seeds give the same data and draws, but a different thread count or CPU gives
slightly different floating-point results, so retrained metrics match the shipped ones
closely, not bit for bit.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

#: ``(seed, homes, width)`` of the training data: ``python -m datasets.synthetic --seed 1
#: --homes 2400 --width 256``. ``python -m benchmarks.zind`` evaluates the test split of seed 0
#: (600 homes), another seed and so other homes, none of which the models saw.
TRAIN_DATA = (1, 2400, 256)


@dataclass(frozen=True)
class Stage:
    """One ``graph-covis train`` run: ``kind`` and the flags after ``--data/--out``.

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

    @property
    def run_name(self) -> str:
        """The stage's run folder name under the runs folder."""
        return self.name or self.kind

    def argv(self, data: Path, runs: Path, extra: Sequence[str] = ()) -> list[str]:
        """``graph-covis`` arguments of this stage (without the program name)."""
        flags = [f.replace("{runs}", str(runs)) for f in self.flags]
        return ["train", self.kind, "--data", str(data), "--out", str(runs / self.run_name), *flags, *extra]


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


def trained_stage(recipe: Sequence[Stage | Soup], stage: Stage | Soup) -> Stage:
    """The training stage whose config ``stage``'s checkpoint records: itself, or a soup's last ingredient."""
    while isinstance(stage, Soup):
        stage = next(s for s in recipe if s.run_name == stage.of[-1])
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


def shipped_stages(recipe: Sequence[Stage | Soup]) -> dict[str, Stage | Soup]:
    """``{kind: stage}``: the last stage of each kind, whose ``best.pt`` is exported as ``<kind>_cpu.pt``."""
    return {stage.kind: stage for stage in recipe}


def low_rate_schedule(prev: str, name: str, *flags: str, epochs: int = 24) -> Stage:
    """A further Graph-CoVis schedule ``--init-from`` run ``prev``'s ``best.pt``: ``epochs`` epochs at
    ``--lr 5e-5`` (the copied pairwise parts at a tenth), on twice the training homes, plus ``flags``."""
    return Stage("graphcovis", ("--init-from", f"{{runs}}/{prev}/best.pt", "--init-lr-scale", "0.1", "--lr", "5e-5",
                                "--epochs", str(epochs), *flags), name=name, homes_factor=2)


#: The shipped ``cpu`` checkpoints' recipe. The ``--set`` flags repeat today's ``cpu`` preset
#: values because the CoVisPose run was started with them (its recorded config holds them).
RECIPE: tuple[Stage | Soup, ...] = (
    Stage("covispose", ("--epochs", "90", "--batch-size", "16",
                        "--set", "feature.image_height=64", "--set", "feature.num_columns=32",
                        "--set", "loss.beta_t=0.2", "--set", "loss.beta_match=1"), homes_factor=2),
    Stage("graphcovis", ("--init-from", "{runs}/covispose/best.pt", "--init-lr-scale", "0.1", "--epochs", "30"), homes_factor=2),
    # a second Graph-CoVis schedule on the trained model, at a sixth of the peak rate
    low_rate_schedule("graphcovis", "graphcovis-more"),
    # a third schedule with the node loss's translation halves at a tenth
    low_rate_schedule("graphcovis-more", "graphcovis-nt01", "--set", "loss.beta_nt=0.1"),
    # the same schedule again from that model, still with the translation halves at a tenth
    low_rate_schedule("graphcovis-nt01", "graphcovis-nt01b", "--set", "loss.beta_nt=0.1"),
    # once more with the relative node loss L_nr at half the node loss (paper: a tenth)
    low_rate_schedule("graphcovis-nt01b", "graphcovis-br05", "--set", "loss.beta_nt=0.1", "--set", "loss.beta_r=0.5"),
    # then with L_nr at the node loss's full weight, 12 epochs and then a full schedule
    low_rate_schedule("graphcovis-br05", "graphcovis-br10", "--set", "loss.beta_nt=0.1", "--set", "loss.beta_r=1.0", epochs=12),
    low_rate_schedule("graphcovis-br10", "graphcovis-br10b", "--set", "loss.beta_nt=0.1", "--set", "loss.beta_r=1.0"),
    # and 12 epochs with L_nr at twice the node loss
    low_rate_schedule("graphcovis-br10b", "graphcovis-br20", "--set", "loss.beta_nt=0.1", "--set", "loss.beta_r=2.0", epochs=12),
    # and a full low-rate schedule at the same weights
    low_rate_schedule("graphcovis-br20", "graphcovis-br20b", "--set", "loss.beta_nt=0.1", "--set", "loss.beta_r=2.0"),
    # and one more full low-rate schedule at the same weights (shipped: started from br20b's
    # float16 export, as br20b's float32 best.pt was lost between sessions)
    low_rate_schedule("graphcovis-br20b", "graphcovis-br20c", "--set", "loss.beta_nt=0.1", "--set", "loss.beta_r=2.0"),
    # and 12 epochs of 1,536 groups of 4 and 5 only (shipped: started from br20c's float16 export)
    low_rate_schedule("graphcovis-br20c", "graphcovis-g45", "--set", "loss.beta_nt=0.1", "--set", "loss.beta_r=2.0",
                      "--group-sizes", "4,5", "--epoch-size", "1536", epochs=12),
    # and 24 more such epochs (no better than g45 alone: benchmarks/checkpoints/README.md)
    low_rate_schedule("graphcovis-g45", "graphcovis-g45b", "--set", "loss.beta_nt=0.1", "--set", "loss.beta_r=2.0",
                      "--group-sizes", "4,5", "--epoch-size", "1536"),
    # shipped: the mean of those two stages' weights
    Soup("graphcovis", ("graphcovis-g45", "graphcovis-g45b"), name="graphcovis-soup", homes_factor=2),
)


def training_data_ready(data: Path, train_data: tuple[int, ...] = TRAIN_DATA) -> bool:
    """Whether ``data`` holds the complete synthetic dataset ``(seed, homes, width[, partition_homes])``
    of this generator."""
    from graph_covis_pyg.synthetic import GENERATOR_VERSION, PARTITION_FILE, data_record

    syn = data_record(data).get("synthetic")
    seed, homes, width, *partition = train_data
    want = {"generator_version": GENERATOR_VERSION, "seed": seed, "homes": homes, "width": width,
            "partition_homes": partition[0] if partition else None}
    return (data / PARTITION_FILE).is_file() and syn is not None and "splits" not in syn and all(
        syn.get(k) == v for k, v in want.items())


def _ensure_data(folder: Path, data: tuple[int, ...], log: Callable[[str], None]) -> None:
    from graph_covis_pyg.synthetic import generate_dataset

    seed, homes, width, *partition = data
    if training_data_ready(folder, data):
        log(f"training data: reusing {folder}")
        return
    more = f", val/test of the first {partition[0]}" if partition else ""
    log(f"training data: {homes} synthetic homes, seed {seed}, width {width}{more} -> {folder}")
    # the homes do not depend on the worker count, so use every core
    generate_dataset(folder, homes=homes, seed=seed, width=width, workers=os.cpu_count() or 1, overwrite=True,
                     partition_homes=partition[0] if partition else None)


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
    recipe: Sequence[Stage | Soup] = RECIPE,
    train_data: tuple[int, int, int] = TRAIN_DATA,
    extra: Sequence[str] = (),
    log: Callable[[str], None] = print,
) -> dict[str, Path]:
    """Generate the training data, train every stage of ``recipe`` and export each ``best.pt``.

    Args:
        data_dir: where the training data is written (kept and reused when complete); a stage
            with more homes (:attr:`Stage.homes_factor`) gets its own folder beside it
            (:func:`data_folder`).
        runs_dir: one run folder per stage, ``runs_dir/<name>`` (:attr:`Stage.run_name`).
        checkpoint_dir: receives ``<kind>_cpu.pt`` and ``<kind>_cpu.json`` of the last stage of
            each kind (:func:`shipped_stages`).
        recipe: the stages (default: :data:`RECIPE`).
        train_data: ``(seed, homes, width)`` of the synthetic training data.
        extra: flags appended to every ``graph-covis train`` call (tests: tiny runs).

    Returns:
        ``{kind: exported checkpoint path}``.

    Raises:
        RuntimeError: naming the stage whose command failed.
    """
    from graph_covis_pyg.cli import main as graph_covis

    data_dir, runs, out = Path(data_dir), Path(runs_dir), Path(checkpoint_dir)
    runs.mkdir(parents=True, exist_ok=True)
    out.mkdir(parents=True, exist_ok=True)
    exported: dict[str, Path] = {}
    shipped = shipped_stages(recipe)
    for stage in recipe:
        stage_train_data = stage_data(stage, train_data)
        data = data_folder(data_dir, stage_train_data, train_data)
        _ensure_data(data, stage_train_data, log)
        run = runs / stage.run_name
        if isinstance(stage, Soup):
            _make_soup(stage, data, runs, log)
        else:
            _train_stage(stage, data, runs, extra, log)
        if shipped[stage.kind] is not stage:
            continue  # a later stage of this kind starts from it and is the one shipped
        target = out / f"{stage.kind}_cpu.pt"
        rc = graph_covis(["export", str(run / "best.pt"), "--out", str(target), "--data", str(data),
                          "--synthetic", ",".join(map(str, stage_train_data))])
        if rc != 0:
            raise RuntimeError(f"retrain: exporting {run / 'best.pt'} exited with {rc}")
        exported[stage.kind] = target
    return exported


def _train_stage(stage: Stage, data: Path, runs: Path, extra: Sequence[str], log: Callable[[str], None]) -> None:
    """Train ``stage`` unless its run is finished; an interrupted run resumes."""
    from graph_covis_pyg.cli import main as graph_covis
    from graph_covis_pyg.cli import parse_train_config

    run, argv = runs / stage.run_name, stage.argv(data, runs, extra)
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
