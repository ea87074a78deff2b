"""``python -m benchmarks.zind --retrain``: the recipe matches the shipped metadata; the pipeline runs."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
if str(REPO) not in sys.path:  # benchmarks/ is a repo-root folder, not an installed package
    sys.path.insert(0, str(REPO))

from benchmarks import retrain as rt  # noqa: E402
from benchmarks import zind  # noqa: E402
from graph_covis_pyg.cli import parse_train_config  # noqa: E402
from graph_covis_pyg.models.config import CoVisPoseConfig  # noqa: E402
from graph_covis_pyg.training import TrainConfig  # noqa: E402
from graph_covis_pyg.training.checkpoint import file_sha256  # noqa: E402
from graph_covis_pyg.training.soup import soup_finished  # noqa: E402

SHIPPED = REPO / "graph_covis_pyg" / "weights"
#: fields that name this machine's folders, not the recipe
LOCAL_FIELDS = ("image_cache", "init_from")
#: the recipe's training and soup steps
STEPS = [s for s in rt.RECIPE if not isinstance(s, rt.Export)]


def _recipe_config(stage) -> dict:
    cfg = parse_train_config(stage.argv(Path("/data"), Path("/runs"))).to_dict()
    for k in LOCAL_FIELDS:
        cfg.pop(k)
    return cfg


def _recorded_config(train_config: dict) -> dict:
    cfg = TrainConfig.from_dict(train_config).to_dict()  # fields added since: their defaults
    for k in LOCAL_FIELDS:
        cfg.pop(k)
    return cfg


def _shipped_meta(stem: str) -> dict:
    path = SHIPPED / f"{stem}.json"
    if not path.is_file():
        pytest.skip(f"{path} is not shipped")
    return json.loads(path.read_text())


@pytest.mark.parametrize("stem", rt.exported(rt.RECIPE))
def test_recipe_is_the_shipped_training_config(stem):
    stage = rt.exported(rt.RECIPE)[stem]
    meta = _shipped_meta(stem)
    assert meta["kind"] == stage.kind
    if isinstance(stage, rt.Soup):  # averaged weights: the config and metadata of its ingredients
        assert len(meta["soup"]["ingredients"]) == len(stage.of)
    assert _recipe_config(rt.trained_stage(rt.RECIPE, stage)) == _recorded_config(meta["train_config"])
    syn = meta["data"]["synthetic"]
    recorded = tuple(syn[k] for k in ("seed", "homes", "width")) + (
        (syn["partition_homes"],) if "partition_homes" in syn else ())
    assert recorded == rt.stage_data(stage)


def test_recipe_stages_before_the_shipped_one_are_its_recorded_lineage():
    """The shipped Graph-CoVis records the training configs of the stages it descends from
    (oldest first) and, for each soup ingredient, the command line that trained it."""
    meta = _shipped_meta("graphcovis_cpu")
    soup = rt.exported(rt.RECIPE)["graphcovis_cpu"]
    i = STEPS.index(rt.trained_stage(rt.RECIPE, soup))
    lineage = meta["lineage"]
    assert len(lineage) >= 3
    for k, entry in enumerate(reversed(lineage), 1):
        assert _recipe_config(STEPS[i - k]) == _recorded_config(entry["train_config"]), STEPS[i - k].run_name
    # the recorded command lines (the --set form of their time) give the recipe's configs
    for name, ingredient in zip(soup.of, meta["soup"]["ingredients"]):
        argv = ingredient["runs"][0]["argv"][1:]
        recorded = {k: v for k, v in parse_train_config(argv).to_dict().items() if k not in LOCAL_FIELDS}
        assert _recipe_config(next(s for s in STEPS if s.run_name == name)) == recorded


def test_covispose_recipe_is_its_recorded_command_line():
    meta = _shipped_meta("covispose_cpu")
    argv = meta["runs"][0]["argv"][1:]
    assert "feature.image_height=64" in argv  # the unsectioned --set form, read as model.*
    recorded = {k: v for k, v in parse_train_config(argv).to_dict().items() if k not in LOCAL_FIELDS}
    assert _recipe_config(rt.exported(rt.RECIPE)["covispose_cpu"]) == recorded


def test_recipe_chains_the_stages():
    assert STEPS[0].kind == "covispose" and STEPS[-1].kind == "graphcovis"
    assert isinstance(rt.RECIPE[-1], rt.Export)
    assert set(rt.shipped_stages(rt.RECIPE)) == {"covispose", "graphcovis"}
    assert sum(isinstance(s, rt.Stage) for s in rt.RECIPE) == 13
    names = [s.run_name for s in STEPS]
    assert len(set(names)) == len(names), "every stage needs its own run folder"
    for i, (prev, stage) in enumerate(zip(STEPS, STEPS[1:])):
        if isinstance(stage, rt.Soup):  # averages earlier stages of its kind, the last of them just before it
            assert stage.of[-1] == prev.run_name and len(set(stage.of)) == len(stage.of) >= 2
            assert all(s.kind == stage.kind for s in STEPS[:i + 1] if s.run_name in stage.of)
            assert set(stage.of) <= {s.run_name for s in STEPS[:i + 1]}
            assert rt.stage_data(stage) == rt.stage_data(prev)
            continue
        cfg = parse_train_config(stage.argv(Path("/data"), Path("/runs")))  # each stage starts from the one before
        assert cfg.init_from == str(Path("/runs") / prev.run_name / "best.pt")


def test_recipe_files_are_train_config_files(tmp_path, capsys):
    """Every stage file works as `graph-covis train --config` on its own (its [recipe] table
    ignored), and --print-config of it reads back to the same configs."""
    from graph_covis_pyg.cli import main

    for stage in (s for s in STEPS if isinstance(s, rt.Stage)):
        base = ["train", stage.kind, "--config", str(stage.config)]
        cfg = parse_train_config(base + ["--data", "d", "--out", "o"])
        assert main(base + ["--print-config"]) == 0
        printed = tmp_path / f"{stage.run_name}.toml"
        printed.write_text(capsys.readouterr().out)
        again = parse_train_config(["train", stage.kind, "--config", str(printed), "--data", "d", "--out", "o"])
        assert again.model_config() == cfg.model_config()
        assert {**again.to_dict(), "model_overrides": {}} == {**cfg.to_dict(), "model_overrides": {}}


def test_a_recipe_of_three_stage_files_needs_nothing_else(tmp_path):
    folder = tmp_path / "recipe"
    folder.mkdir()
    (folder / "10-covispose.toml").write_text('[train]\nkind = "covispose"\nepochs = 2\n')
    (folder / "20-graphcovis.toml").write_text(
        '[recipe]\ninit_from = "covispose"\n[train]\nkind = "graphcovis"\ninit_lr_scale = 0.1\n')
    (folder / "30-graphcovis-more.toml").write_text(
        '[recipe]\ninit_from = "graphcovis"\nhomes_factor = 2\n[train]\nkind = "graphcovis"\nlr = 5e-5\n'
        '[loss]\nbeta_r = 2.0\n')
    recipe = rt.load_recipe(folder)
    assert recipe.data is None
    assert [s.run_name for s in recipe.steps] == ["covispose", "graphcovis", "graphcovis-more"]
    assert {k: s.run_name for k, s in rt.exported(recipe.steps).items()} == {
        "covispose_cpu": "covispose", "graphcovis_cpu": "graphcovis-more"}
    last = parse_train_config(recipe.steps[2].argv(Path("/d"), Path("/r")))
    assert (last.init_from, last.lr, last.model_config().loss.beta_r) == (str(Path("/r/graphcovis/best.pt")), 5e-5, 2.0)
    assert rt.stage_data(recipe.steps[2], (1, 10, 64)) == (1, 20, 64, 10)


@pytest.mark.parametrize("files, match", [
    ({"10-a.toml": '[train]\nkind = "graphcovis"\n[recipe]\ninit_from = "nope"\n'}, "uses run 'nope'"),
    ({"10-a.toml": '[train]\nepochs = 2\n'}, "train.kind must be"),
    ({"10-a.toml": '[recipe]\nhomes = 2\n[train]\nkind = "covispose"\n'}, "recipe.homes: unknown key"),
    ({"10-a.toml": '[train]\nkind = "covispose"\n', "20-s.toml": '[soup]\nof = ["a"]\n'}, "two or more"),
    ({"10-a.toml": '[train]\nkind = "covispose"\n', "20-x.toml": '[export]\nc = "b"\n'}, "exports 'b'"),
    ({"10-a.toml": '[train]\nkind = "covispose"\n', "11-a.toml": '[train]\nkind = "covispose"\n'},
     "run folder 'a'"),
    ({"00-d.toml": '[data]\nseed = 1\nhomes = 10\n'}, "data.width is missing"),
    ({"10-a.toml": '[trian]\nkind = "covispose"\n'}, "one of"),
])
def test_bad_recipe_files_name_the_file_and_the_problem(tmp_path, files, match):
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    with pytest.raises(ValueError, match=match):
        rt.load_recipe(tmp_path)


def test_a_later_stage_of_a_kind_is_the_shipped_one_and_has_its_own_run_folder():
    cp = rt.Stage("covispose")
    g1 = rt.Stage("graphcovis", ("--init-from", "{runs}/covispose/best.pt"))
    g2 = rt.Stage("graphcovis", ("--init-from", "{runs}/graphcovis/best.pt"), name="graphcovis-more")
    assert rt.shipped_stages([cp, g1, g2]) == {"covispose": cp, "graphcovis": g2}
    assert rt.shipped_stages([cp, g1])["graphcovis"] is g1
    argv = g2.argv(Path("/data"), Path("/runs"))
    assert argv[argv.index("--out") + 1] == str(Path("/runs/graphcovis-more"))
    assert argv[argv.index("--init-from") + 1] == str(Path("/runs/graphcovis/best.pt"))


def test_smoke_retrain_trains_exports_and_evaluates_its_own_checkpoints(tmp_path):
    d = tmp_path / "rt"
    args = ["--smoke", "--retrain", "--retrain-dir", str(d), "--out", str(tmp_path / "out"),
            "--data-dir", str(tmp_path / "bench"), "--threads", "1", "--no-progress"]
    assert zind.main(args) == 0
    results = json.loads((tmp_path / "out" / "results.json").read_text())
    for kind in zind.KINDS:
        pt, meta = d / "checkpoints" / f"{kind}_cpu.pt", d / "checkpoints" / f"{kind}_cpu.json"
        assert json.loads(meta.read_text())["sha256"] == file_sha256(pt)
        assert results["config"]["checkpoints"][kind]["sha256"] == file_sha256(pt)
    runs = d / "runs"
    assert all(soup_finished(runs / s.run_name, s.sources(runs)) if isinstance(s, rt.Soup)
               else rt.finished(runs / s.run_name, 1) for s in STEPS)
    gmeta = json.loads((d / "checkpoints" / "graphcovis_cpu.json").read_text())
    shipped = rt.exported(rt.RECIPE)["graphcovis_cpu"]
    trained = rt.trained_stage(rt.RECIPE, shipped)
    before_trained = STEPS[STEPS.index(trained) - 1]
    assert gmeta["train_config"]["init_from"] == str(runs / before_trained.run_name / "best.pt")
    assert gmeta["train_config"]["init_lr_scale"] == 0.1
    assert gmeta["train_config"]["model_overrides"]["loss"] == {"beta_nt": 0.1, "beta_r": 2.0}  # the stage file's
    if isinstance(shipped, rt.Soup):
        assert [i["source"] for i in gmeta["soup"]["ingredients"]] == [
            str(p.resolve()) for p in shipped.sources(runs)]

    # a rerun keeps finished stages; a stage asked for more epochs than its last.pt has is not finished
    assert not rt.finished(runs / trained.run_name, 2)
    lasts = [runs / s.run_name / ("best.pt" if isinstance(s, rt.Soup) else "last.pt") for s in STEPS]
    before = [p.stat().st_mtime_ns for p in lasts]
    assert zind.main(args) == 0
    assert before == [p.stat().st_mtime_ns for p in lasts]


def test_training_data_ready_checks_the_manifest(tmp_path):
    from graph_covis_pyg.synthetic import generate_dataset

    root = generate_dataset(tmp_path / "d", homes=3, seed=5, width=64, progress=False)
    assert rt.training_data_ready(root, (5, 3, 64))
    assert not rt.training_data_ready(root, (6, 3, 64))
    assert not rt.training_data_ready(root, (5, 3, 128))
    assert not rt.training_data_ready(tmp_path / "missing", (5, 3, 64))
    more = generate_dataset(tmp_path / "m", homes=4, seed=5, width=64, progress=False, partition_homes=3)
    assert rt.training_data_ready(more, (5, 4, 64, 3))
    assert not rt.training_data_ready(more, (5, 4, 64))  # another partition
    assert not rt.training_data_ready(root, (5, 3, 64, 2))
    assert not rt.training_data_ready(root, (5, 3, 64), "real")  # the same homes, other pixels
    real = generate_dataset(tmp_path / "r", homes=3, seed=5, width=64, progress=False, style="real")
    assert rt.training_data_ready(real, (5, 3, 64), "real")
    assert not rt.training_data_ready(real, (5, 3, 64), "basic")


def test_a_stage_with_more_homes_keeps_the_val_and_test_homes_in_its_own_folder():
    base = (1, 2400, 256)
    assert rt.stage_data(rt.Stage("graphcovis"), base) == base
    more = rt.stage_data(rt.Stage("graphcovis", homes_factor=2), base)
    assert more == (1, 4800, 256, 2400)
    assert rt.data_folder(Path("/d/data"), base, base) == Path("/d/data")
    assert rt.data_folder(Path("/d/data"), more, base) == Path("/d/data-h4800-p2400")


def test_default_benchmark_homes_are_held_out_from_the_recipes_training_data():
    from graph_covis_pyg.synthetic import GENERATOR_VERSION

    seed, homes, width = rt.TRAIN_DATA
    trained_on = {"synthetic": {"seed": seed, "homes": homes, "width": width, "generator_version": GENERATOR_VERSION}}
    assert zind.leakage_warning(trained_on, zind.DEFAULT_SEED, zind.DEFAULT_HOMES, GENERATOR_VERSION) is None
    assert width == zind.DEFAULT_WIDTH, "test homes must be rendered at the training width"


def test_a_stage_with_more_homes_trains_and_exports_on_its_own_data(tmp_path):
    extra = zind.smoke_train_flags(tmp_path) + ["--no-progress"]
    recipe = (rt.Stage("covispose"),
              rt.Stage("graphcovis", ("--init-from", "{runs}/covispose/best.pt"), homes_factor=2))
    base = (3, 10, 64)
    out = rt.retrain(tmp_path / "data", tmp_path / "runs", tmp_path / "ck", recipe=recipe, train_data=base,
                     extra=extra, log=lambda _: None)
    more = tmp_path / "data-h20-p10"
    assert rt.training_data_ready(tmp_path / "data", base) and rt.training_data_ready(more, (3, 20, 64, 10))
    parts = [json.loads((d / "zind_partition.json").read_text()) for d in (tmp_path / "data", more)]
    assert parts[1]["val"] == parts[0]["val"] and len(parts[1]["train"]) == len(parts[0]["train"]) + 10
    syn = json.loads(out["graphcovis"].with_suffix(".json").read_text())["data"]["synthetic"]
    assert (syn["homes"], syn["partition_homes"]) == (20, 10)
    cp = json.loads(out["covispose"].with_suffix(".json").read_text())["data"]["synthetic"]
    assert cp["homes"] == 10 and "partition_homes" not in cp


def test_a_soup_stage_averages_its_ingredients_and_is_remade_when_one_changes(tmp_path):
    extra = zind.smoke_train_flags(tmp_path) + ["--no-progress"]
    recipe = (rt.Stage("covispose"), rt.Stage("covispose", ("--seed", "1"), name="cp1"),
              rt.Soup("covispose", ("covispose", "cp1"), name="cp-soup"))
    base = (3, 10, 64)
    logs: list[str] = []
    out = rt.retrain(tmp_path / "data", tmp_path / "runs", tmp_path / "ck", recipe=recipe, train_data=base,
                     extra=extra, log=logs.append)
    runs = tmp_path / "runs"
    meta = json.loads(out["covispose"].with_suffix(".json").read_text())
    assert [i["sha256"] for i in meta["soup"]["ingredients"]] == [file_sha256(p) for p in recipe[2].sources(runs)]
    assert meta["train_config"]["seed"] == 1  # the last ingredient's config
    assert any("averaging covispose, cp1" in line for line in logs)
    soup = runs / "cp-soup" / "best.pt"
    made = soup.stat().st_mtime_ns
    rt.retrain(tmp_path / "data", runs, tmp_path / "ck", recipe=recipe, train_data=base, extra=extra,
               log=logs.append)
    assert soup.stat().st_mtime_ns == made  # kept: still the soup of these two
    # an ingredient retrained: the soup is made again from the new weights
    import shutil

    shutil.rmtree(runs / "cp1")
    rt.retrain(tmp_path / "data", runs, tmp_path / "ck", recipe=recipe, train_data=base,
               extra=[*extra, "--epochs", "2"], log=logs.append)
    assert soup_finished(runs / "cp-soup", recipe[2].sources(runs)) and soup.stat().st_mtime_ns != made


def test_the_data_file_gives_the_style_and_a_bad_style_is_refused(tmp_path):
    assert rt.TRAIN_STYLE == "basic" == zind.DEFAULT_STYLE  # recipes/cpu/00-data.toml names none
    (tmp_path / "00-data.toml").write_text('[data]\nseed = 1\nhomes = 10\nwidth = 64\nstyle = "real"\n')
    (tmp_path / "10-a.toml").write_text('[train]\nkind = "covispose"\n')
    assert rt.load_recipe(tmp_path).style == "real"
    (tmp_path / "00-data.toml").write_text('[data]\nseed = 1\nhomes = 10\nwidth = 64\nstyle = "fancy"\n')
    with pytest.raises(ValueError, match="data.style"):
        rt.load_recipe(tmp_path)


def test_lite0_recipe_trains_the_frozen_trunk_from_cached_features_on_real_style_homes():
    recipe = rt.load_recipe(REPO / "recipes" / "lite0")
    assert (recipe.data, recipe.style) == ((1, 800, 512), "real")
    stages = [s for s in recipe.steps if isinstance(s, rt.Stage)]
    assert [s.kind for s in stages] == ["covispose", "graphcovis", "graphcovis"]
    assert [s.init_from for s in stages] == ["", "covispose", "graphcovis"]
    assert set(rt.exported(recipe.steps)) == {"covispose_lite0", "graphcovis_lite0"}
    for stage in stages:
        argv = rt.stage_argv(stage, Path("/data"), Path("/runs"), feature_cache=Path("/retrain/feature-cache"))
        cfg = parse_train_config(argv)
        assert cfg.feature_cache == "/retrain/feature-cache" and cfg.feature_variants == 1
        assert cfg.model_config().feature == CoVisPoseConfig.preset("lite0").feature  # frozen ImageNet trunk
    assert [parse_train_config(s.argv(Path("/d"), Path("/r"))).epochs for s in stages] == [120, 36, 24]
    assert rt.exported(recipe.steps)["graphcovis_lite0"] is stages[2]


def test_stages_with_a_frozen_trunk_get_the_feature_cache(tmp_path):
    """retrain trains a stage whose model has a frozen trunk from cached trunk features in the
    folder beside its runs (the stage files name no folder); a trained trunk gets none, and a
    feature cache that the flags already set is kept."""
    from graph_covis_pyg.testing import TINY_LITE0_MODEL, TINY_MODEL

    def config(model: dict) -> str:
        path = tmp_path / f"{len(list(tmp_path.glob('*.json')))}.json"
        path.write_text(json.dumps({"model_overrides": model, "bf16": False, "channels_last": False}))
        return str(path)

    schedule = ["--epochs", "1", "--epoch-size", "8", "--batch-size", "4", "--max-steps-per-epoch", "2",
                "--val-groups", "2", "--warmup-steps", "1", "--no-progress"]
    cp = rt.Stage("covispose")
    assert "--set" not in rt.stage_argv(cp, Path("/d"), Path("/r"), ["--config", config(TINY_MODEL)], tmp_path / "fc")
    mine = ["--config", config(TINY_LITE0_MODEL), "--set", "train.feature_cache=/mine"]
    assert parse_train_config(rt.stage_argv(cp, Path("/d"), Path("/r"), mine, tmp_path / "fc")).feature_cache == "/mine"
    out = rt.retrain(tmp_path / "data", tmp_path / "rt" / "runs", tmp_path / "ck", recipe=(cp,), train_data=(3, 10, 64),
                     style="basic", extra=["--config", config(TINY_LITE0_MODEL), *schedule], log=lambda _: None)
    cache = tmp_path / "rt" / "feature-cache"
    assert json.loads(out["covispose"].with_suffix(".json").read_text())["train_config"]["feature_cache"] == str(cache)
    assert any(p.is_file() for p in cache.rglob("*"))
