"""One config mechanism: the typed base, the three sections of a training config, config files
and ``graph-covis train --set/--config/--print-config``."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

try:
    import tomllib
except ImportError:  # Python 3.10: the package's tomli dependency
    import tomli as tomllib

from graph_covis_pyg.cli import main, parse_train_config
from graph_covis_pyg.config import load_config_file, nest_dotted, parse_value, to_toml
from graph_covis_pyg.errors import UsageError
from graph_covis_pyg.models.config import GraphCoVisConfig
from graph_covis_pyg.training import TrainConfig

SHIPPED = Path(__file__).resolve().parents[1] / "graph_covis_pyg" / "weights"
BASE = ["train", "graphcovis", "--data", "d", "--out", "o"]


def _train_error(capsys, *args: str, kind: str = "graphcovis") -> str:
    """``graph-covis train KIND ARGS`` must fail with exit code 2 and one line on stderr."""
    assert main(["train", kind, "--data", "d", "--out", "o", *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("graph-covis train: error: "), err
    return err


# --- the typed base -------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["cpu", "paper"])
def test_train_config_presets_round_trip_through_json(name):
    cfg = TrainConfig.from_preset(name)
    assert cfg.preset == name
    assert TrainConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg
    g = TrainConfig(kind="graphcovis", val_group_sizes=[3, 4], val_seed=None, group_sizes=[4, 5])
    assert TrainConfig.from_dict(json.loads(json.dumps(g.to_dict()))) == g


def test_train_config_from_dict_checks_types_and_keys():
    with pytest.raises(ValueError, match=r"^TrainConfig\.lr: expected float, got 'fast'"):
        TrainConfig.from_dict({"lr": "fast"})
    with pytest.raises(ValueError, match=r"^TrainConfig\.group_sizes\[1\]: expected int, got 4\.5"):
        TrainConfig.from_dict({"kind": "graphcovis", "group_sizes": [3, 4.5]})
    with pytest.raises(ValueError, match=r"^TrainConfig\.epochs: expected int, got True"):
        TrainConfig.from_dict({"epochs": True})
    with pytest.raises(ValueError, match=r"^TrainConfig\.learning_rate: unknown key"):
        TrainConfig.from_dict({"learning_rate": 1e-3})
    assert TrainConfig.from_dict({"lr": 1}).lr == 1.0 and isinstance(TrainConfig.from_dict({"lr": 1}).lr, float)
    assert TrainConfig.from_dict({"val_seed": None, "kind": "graphcovis", "val_group_sizes": None}).val_seed is None


def test_old_checkpoint_train_configs_still_load():
    """Shipped metadata records ``model_overrides`` and lacks fields added since (defaults)."""
    meta = json.loads((SHIPPED / "graphcovis_cpu.json").read_text())
    saved = meta["train_config"]
    assert "model_overrides" in saved and "grown_lr_scale" not in saved
    cfg = TrainConfig.from_dict(saved)
    assert cfg.grown_lr_scale == 1.0 and cfg.model_config().loss.beta_r == 2.0
    old = {k: v for k, v in saved.items() if k not in ("val_group_sizes", "val_seed")}
    assert TrainConfig.from_dict(old).val_group_sizes is None


@pytest.mark.parametrize("kind", ["covispose", "graphcovis"])
def test_shipped_checkpoints_model_config_is_their_train_configs_preset_and_overrides(kind):
    from graph_covis_pyg.training.checkpoint import load_checkpoint, normalized_model_config

    path = SHIPPED / f"{kind}_cpu.pt"
    if not path.is_file():
        pytest.skip(f"{path} is not shipped")
    ckpt = load_checkpoint(path, kind=kind)
    assert "model_overrides" in ckpt["train_config"]
    assert TrainConfig.from_dict(ckpt["train_config"]).model_config().to_dict() == normalized_model_config(ckpt)


def test_dotted_keys_and_values():
    assert nest_dotted({"a.b": 1, "a.c.d": 2, "e": 3}) == {"a": {"b": 1, "c": {"d": 2}}, "e": 3}
    with pytest.raises(ValueError, match="empty part"):
        nest_dotted({"a..b": 1})
    assert [parse_value(t) for t in ("3e-4", "4", "true", "[4, 5]", "null", "resnet34", '"4"')] == [
        3e-4, 4, True, [4, 5], None, "resnet34", "4"]


def test_sections_round_trip_through_toml(tmp_path):
    cfg = TrainConfig(kind="graphcovis", lr=5e-5, group_sizes=[4, 5], val_seed=None,
                      model_overrides={"num_layers": 4, "feature": {"num_columns": 64}, "loss": {"beta_r": 2.0}})
    sections = cfg.to_sections()
    assert set(sections) == {"train", "model", "loss"} and "model_overrides" not in sections["train"]
    assert sections["model"]["feature"]["num_columns"] == 64 and sections["loss"]["beta_r"] == 2.0
    text = cfg.to_toml()
    assert "# val_seed: unset" in text  # TOML has no null
    path = tmp_path / "c.toml"
    path.write_text(text)
    back = TrainConfig(kind="graphcovis").update_sections(load_config_file(path))
    assert back.model_config() == cfg.model_config()
    assert {**back.to_dict(), "model_overrides": {}} == {**cfg.to_dict(), "model_overrides": {}}
    assert tomllib.loads(to_toml({"t": {"s": 'a "q"\n', "f": 1e-8, "b": False, "l": [1, 2]}})) == {
        "t": {"s": 'a "q"\n', "f": 1e-8, "b": False, "l": [1, 2]}}


def test_set_keys_applies_each_section_and_names_bad_keys():
    cfg = TrainConfig(kind="graphcovis").set_keys(
        {"train.lr": 3e-4, "model.num_layers": 4, "loss.beta_r": 2, "model.feature.num_columns": 64})
    assert cfg.lr == 3e-4
    assert cfg.model_overrides == {"num_layers": 4, "feature": {"num_columns": 64}, "loss": {"beta_r": 2.0}}
    m = cfg.model_config()
    assert (m.num_layers, m.feature.num_columns, m.loss.beta_r, m.loss.beta_match) == (4, 64, 2.0, 1.0)
    with pytest.raises(ValueError, match=r"^lr: unknown section 'lr'.*did you mean train\.lr"):
        TrainConfig().set_keys({"lr": 1.0})
    with pytest.raises(ValueError, match=r"^model\.max_nodes: unknown key; CoVisPoseConfig has"):
        TrainConfig(kind="covispose").set_keys({"model.max_nodes": 6})  # a Graph-CoVis key only
    with pytest.raises(ValueError, match=r"^train\.model_overrides: give the model and loss sections"):
        TrainConfig().set_keys({"train.model_overrides": {}})


# --- graph-covis train: --set ------------------------------------------------------------------

def test_set_overrides_each_section():
    cfg = parse_train_config(BASE + ["--set", "train.lr=3e-4", "--set", "model.num_layers=4",
                                     "--set", "loss.beta_r=2.0", "--set", "model.feature.num_columns=64",
                                     "--set", "train.group_sizes=[4,5]", "--set", "model.feature.backbone=resnet34"])
    assert (cfg.lr, cfg.group_sizes) == (3e-4, [4, 5])
    m = cfg.model_config()
    assert (m.num_layers, m.loss.beta_r, m.feature.num_columns, m.feature.backbone) == (4, 2.0, 64, "resnet34")
    # untouched keys keep the preset's values
    assert (m.feature.image_height, m.loss.beta_t, m.max_nodes) == (64, 0.2, 5)


def test_unsectioned_model_keys_are_read_as_model_keys():
    for old, new in (("max_nodes=6", "model.max_nodes=6"), ("feature.num_columns=64", "model.feature.num_columns=64")):
        assert parse_train_config(BASE + ["--set", old]) == parse_train_config(BASE + ["--set", new])


def test_dedicated_flags_are_train_shorthands():
    flags = parse_train_config(BASE + ["--lr", "1e-3", "--epochs", "5", "--group-sizes", "4,5", "--no-bf16"])
    keys = parse_train_config(BASE + ["--set", "train.lr=1e-3", "--set", "train.epochs=5",
                                      "--set", "train.group_sizes=[4, 5]", "--set", "train.bf16=false"])
    assert flags == keys and (flags.lr, flags.epochs, flags.group_sizes, flags.bf16) == (1e-3, 5, [4, 5], False)


@pytest.mark.parametrize("item, named", [
    ("foo.bar=1", "foo.bar: unknown section 'foo'"),
    ("lr=1e-3", "did you mean train.lr"),
    ("train.lrr=1e-3", "train.lrr: unknown key"),
    ("model.feature.colour=1", "model.feature.colour: unknown key; FeatureConfig has"),
    ("loss.beta_x=1", "loss.beta_x: unknown key; LossConfig has"),
    ("train.lr=abc", "train.lr: expected float, got 'abc'"),
    ("model.num_layers=2.5", "model.num_layers: expected int, got 2.5"),
    ("train.group_sizes=[3,\"x\"]", r"train.group_sizes[1]: expected int"),
    ("train.lr=-1", "train.lr: must be > 0"),
    ("model.feature.d_model=30", "d_model=30"),
    ("train.epochs", "expected SECTION.KEY=VALUE"),
])
def test_bad_set_items_exit_2_with_one_line_naming_the_key(capsys, item, named):
    assert named in _train_error(capsys, "--set", item)


def test_a_graphcovis_key_is_unknown_to_covispose(capsys):
    assert "model.max_nodes: unknown key; CoVisPoseConfig" in _train_error(
        capsys, "--set", "model.max_nodes=6", kind="covispose")


def test_parse_train_config_raises_usage_error():
    with pytest.raises(UsageError, match="loss.beta_x"):
        parse_train_config(BASE + ["--set", "loss.beta_x=1"])


# --- graph-covis train: --config ---------------------------------------------------------------

STAGE = """\
[train]
kind = "graphcovis"
lr = 1e-3
epochs = 5
group_sizes = [4, 5]

[model]
num_layers = 4

[model.feature]
num_columns = 64

[loss]
beta_r = 0.5
"""


def test_config_file_sets_every_section(tmp_path):
    (tmp_path / "s.toml").write_text(STAGE)
    cfg = parse_train_config(BASE + ["--config", str(tmp_path / "s.toml")])
    m = cfg.model_config()
    assert (cfg.lr, cfg.epochs, cfg.group_sizes) == (1e-3, 5, [4, 5])
    assert (m.num_layers, m.feature.num_columns, m.loss.beta_r) == (4, 64, 0.5)
    # the same tables as JSON
    (tmp_path / "s.json").write_text(json.dumps(tomllib.loads(STAGE)))
    assert parse_train_config(BASE + ["--config", str(tmp_path / "s.json")]) == cfg


def test_flags_and_set_override_the_config_file_and_later_files_earlier_ones(tmp_path):
    (tmp_path / "s.toml").write_text(STAGE)
    (tmp_path / "more.toml").write_text("[train]\nepochs = 7\n[loss]\nbeta_nt = 0.1\n")
    cfg = parse_train_config(BASE + ["--config", str(tmp_path / "s.toml"), "--config", str(tmp_path / "more.toml"),
                                     "--lr", "2e-3", "--set", "loss.beta_r=3", "--set", "model.feature.num_columns=16"])
    m = cfg.model_config()
    assert (cfg.lr, cfg.epochs, cfg.group_sizes) == (2e-3, 7, [4, 5])  # flag, later file, first file
    assert (m.loss.beta_r, m.loss.beta_nt, m.feature.num_columns, m.num_layers) == (3.0, 0.1, 16, 4)
    # --set is applied after the dedicated flags
    assert parse_train_config(BASE + ["--lr", "2e-3", "--set", "train.lr=4e-3"]).lr == 4e-3
    # the file's preset is used unless --preset is given
    (tmp_path / "p.toml").write_text('[train]\npreset = "paper"\n')
    assert parse_train_config(BASE + ["--config", str(tmp_path / "p.toml")]).preset == "paper"
    assert parse_train_config(BASE + ["--config", str(tmp_path / "p.toml"), "--preset", "cpu"]).preset == "cpu"


def test_a_checkpoints_train_config_works_as_a_config_file(tmp_path):
    saved = json.loads((SHIPPED / "graphcovis_cpu.json").read_text())["train_config"]
    (tmp_path / "t.json").write_text(json.dumps(saved))
    cfg = parse_train_config(BASE + ["--config", str(tmp_path / "t.json")])
    assert cfg.model_overrides == saved["model_overrides"] and cfg.group_sizes == saved["group_sizes"]
    assert cfg.epoch_size == saved["epoch_size"] and cfg.lr == saved["lr"]


@pytest.mark.parametrize("text, named", [
    ("[trian]\nlr = 1e-3\n", "trian: unknown section"),
    ("[train]\nlr = 'fast'\n", "train.lr: expected float, got 'fast'"),
    ("[model.feature]\ncolumns = 64\n", "model.feature.columns: unknown key"),
    ("[loss]\nbeta_x = 1.0\n", "loss.beta_x: unknown key"),
    ('[train]\nkind = "covispose"\n', "train.kind is 'covispose', but this command trains graphcovis"),
    ("[train\n", "not valid TOML"),
])
def test_bad_config_files_exit_2_naming_the_file_and_key(tmp_path, capsys, text, named):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    err = _train_error(capsys, "--config", str(path))
    assert str(path) in err and named in err


def test_print_config_prints_the_resolved_config_as_a_config_file(tmp_path, capsys):
    (tmp_path / "s.toml").write_text(STAGE)
    args = ["train", "graphcovis", "--config", str(tmp_path / "s.toml"), "--set", "loss.beta_nt=0.1"]
    assert main(args + ["--print-config"]) == 0  # no --data or --out needed, nothing trained
    out = capsys.readouterr().out
    tables = tomllib.loads(out)
    assert tables["train"]["lr"] == 1e-3 and tables["model"]["max_nodes"] == 5
    assert tables["model"]["feature"]["num_columns"] == 64 and tables["loss"]["beta_nt"] == 0.1
    (tmp_path / "printed.toml").write_text(out)
    again = parse_train_config(BASE + ["--config", str(tmp_path / "printed.toml")])
    cfg = parse_train_config(BASE + args[2:])
    assert again.model_config() == cfg.model_config() and again.lr == cfg.lr and again.epochs == cfg.epochs
    # without --print-config, --data and --out are required
    with pytest.raises(SystemExit) as exc:
        main(["train", "graphcovis", "--config", str(tmp_path / "s.toml")])
    assert exc.value.code == 2
    assert "--data, --out" in capsys.readouterr().err


def test_the_model_config_of_the_preset_is_unchanged_without_overrides():
    assert parse_train_config(BASE).model_config() == GraphCoVisConfig.preset("cpu")
    assert parse_train_config(BASE + ["--preset", "paper"]).model_config() == GraphCoVisConfig.preset("paper")


# --- ranges: every number field, in one place, named by its dotted key ------------------------

@pytest.mark.parametrize("args,named", [
    (("--lr", "nan"), "train.lr: must be a finite number, got nan"),
    (("--lr", "inf"), "train.lr: must be a finite number, got inf"),
    (("--set", "model.num_layers=-3"), "model.num_layers: must be >= 1, got -3"),
    (("--set", "model.nhead=0"), "model.nhead: must be >= 1, got 0"),  # was a ZeroDivisionError
    (("--set", "model.feature.nhead=0"), "model.feature.nhead: must be >= 1, got 0"),
    (("--set", "model.feature.dropout=1.5"), "model.feature.dropout: must be >= 0 and < 1, got 1.5"),
    (("--set", "model.feature.image_height=0"), "model.feature.image_height: must be >= 32, got 0"),
    (("--set", "loss.beta_r=-1"), "loss.beta_r: must be >= 0, got -1.0"),
    (("--set", "train.weight_decay=1e999"), "train.weight_decay: must be a finite number, got inf"),
    (("--seed", "-1"), "train.seed: must be >= 0, got -1"),
    (("--workers", "-2"), "train.num_workers: must be >= 0, got -2"),
    (("--group-sizes", "3,1"), "train.group_sizes[1]: must be >= 2, got 1"),
    (("--set", "train.min_lr_ratio=2"), "train.min_lr_ratio: must be >= 0 and <= 1, got 2.0"),
])
def test_out_of_range_values_exit_2_naming_the_dotted_key(capsys, args, named):
    assert named in _train_error(capsys, *args)


def _number_fields():
    import dataclasses

    from graph_covis_pyg.models.config import CoVisPoseConfig, FeatureConfig, LossConfig

    for cls in (FeatureConfig, LossConfig, CoVisPoseConfig, GraphCoVisConfig, TrainConfig):
        for f in dataclasses.fields(cls):
            default = getattr(cls(), f.name)
            if isinstance(default, (int, float)) and not isinstance(default, bool):
                yield cls, f.name, default


def test_every_number_field_has_a_range_and_every_float_must_be_finite():
    for cls, name, default in _number_fields():
        assert name in cls.ranges, f"{cls.__name__}.{name} has no range"
        rng = cls.ranges[name]
        assert rng.problem(default) is None, (cls.__name__, name)
        if isinstance(default, float):
            with pytest.raises(ValueError, match=f"^x.{name}: must be a finite number, got nan"):
                cls.from_dict({name: float("nan")}, where="x")
        if rng.low is not None:
            below = rng.low if rng.low_open else rng.low - (1 if isinstance(default, int) else 1e-3)
            with pytest.raises(ValueError, match=f"^x.{name}: must be"):
                cls.from_dict({name: type(default)(below)}, where="x")
            with pytest.raises(ValueError, match=f"^{cls.__name__}.{name}: must be"):
                cls(**{name: type(default)(below)})  # direct construction is checked too


def test_an_in_range_edge_value_is_accepted():
    assert TrainConfig(min_lr_ratio=1.0, init_lr_scale=1.0, num_workers=0, seed=0).init_lr_scale == 1.0


def test_covispose_takes_no_init_from():
    with pytest.raises(ValueError, match="TrainConfig.init_from: Graph-CoVis only"):
        TrainConfig(kind="covispose", init_from="x.pt")
