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
from graph_covis_pyg.training import TrainConfig  # noqa: E402
from graph_covis_pyg.training.checkpoint import file_sha256  # noqa: E402
from graph_covis_pyg.training.soup import soup_finished  # noqa: E402

SHIPPED = REPO / "benchmarks" / "checkpoints"
#: fields that name this machine's folders, not the recipe
LOCAL_FIELDS = ("image_cache", "init_from")


@pytest.mark.parametrize("stage", rt.shipped_stages(rt.RECIPE).values(), ids=lambda s: s.kind)
def test_recipe_is_the_shipped_training_config(stage):
    meta_path = SHIPPED / f"{stage.kind}_cpu.json"
    if not meta_path.is_file():
        pytest.skip(f"{meta_path} is not shipped yet")
    meta = json.loads(meta_path.read_text())
    if isinstance(stage, rt.Soup):  # averaged weights: the config and metadata of its ingredients
        assert len(meta["soup"]["ingredients"]) == len(stage.of)
    cfg = parse_train_config(rt.trained_stage(rt.RECIPE, stage).argv(Path("/data"), Path("/runs"))).to_dict()
    shipped = TrainConfig.from_dict(meta["train_config"]).to_dict()  # fields added since default
    for k in LOCAL_FIELDS:
        cfg.pop(k), shipped.pop(k)
    assert cfg == shipped
    syn = meta["data"]["synthetic"]
    recorded = tuple(syn[k] for k in ("seed", "homes", "width")) + (
        (syn["partition_homes"],) if "partition_homes" in syn else ())
    assert recorded == rt.stage_data(stage)


def test_recipe_chains_the_stages():
    assert rt.RECIPE[0].kind == "covispose" and rt.RECIPE[-1].kind == "graphcovis"
    assert set(rt.shipped_stages(rt.RECIPE)) == {"covispose", "graphcovis"}
    names = [s.run_name for s in rt.RECIPE]
    assert len(set(names)) == len(names), "every stage needs its own run folder"
    for i, (prev, stage) in enumerate(zip(rt.RECIPE, rt.RECIPE[1:])):
        if isinstance(stage, rt.Soup):  # averages earlier stages of its kind, the last of them just before it
            assert stage.of[-1] == prev.run_name and len(set(stage.of)) == len(stage.of) >= 2
            assert all(s.kind == stage.kind for s in rt.RECIPE[:i + 1] if s.run_name in stage.of)
            assert set(stage.of) <= {s.run_name for s in rt.RECIPE[:i + 1]}
            assert rt.stage_data(stage) == rt.stage_data(prev)
            continue
        cfg = parse_train_config(stage.argv(Path("/data"), Path("/runs")))  # each stage starts from the one before
        assert cfg.init_from == str(Path("/runs") / prev.run_name / "best.pt")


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
               else rt.finished(runs / s.run_name, 1) for s in rt.RECIPE)
    gmeta = json.loads((d / "checkpoints" / "graphcovis_cpu.json").read_text())
    trained = rt.trained_stage(rt.RECIPE, rt.RECIPE[-1])
    before_trained = rt.RECIPE[[s.run_name for s in rt.RECIPE].index(trained.run_name) - 1]
    assert gmeta["train_config"]["init_from"] == str(runs / before_trained.run_name / "best.pt")
    assert gmeta["train_config"]["init_lr_scale"] == 0.1
    if isinstance(rt.RECIPE[-1], rt.Soup):
        assert [i["source"] for i in gmeta["soup"]["ingredients"]] == [
            str(p.resolve()) for p in rt.RECIPE[-1].sources(runs)]

    # a rerun keeps finished stages; a stage asked for more epochs than its last.pt has is not finished
    assert not rt.finished(runs / trained.run_name, 2)
    lasts = [runs / s.run_name / ("best.pt" if isinstance(s, rt.Soup) else "last.pt") for s in rt.RECIPE]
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


def test_low_rate_schedule_starts_from_the_previous_run_for_the_epochs_asked():
    stage = rt.low_rate_schedule("a", "b", "--set", "loss.beta_r=1.0", epochs=12)
    cfg = parse_train_config(stage.argv(Path("/data"), Path("/runs")))
    assert (stage.run_name, stage.homes_factor) == ("b", 2)
    assert cfg.init_from == str(Path("/runs/a/best.pt"))
    assert cfg.epochs == 12 and cfg.lr == 5e-5
    assert cfg.model_overrides == {"loss": {"beta_r": 1.0}}
    assert parse_train_config(rt.low_rate_schedule("a", "b").argv(Path("/d"), Path("/r"))).epochs == 24
