"""Export: 16-bit weights only, metadata whose validation metrics the shipped file reproduces."""
from __future__ import annotations

import json

import pytest

from graph_covis_pyg.synthetic import GENERATOR_VERSION, data_record
from graph_covis_pyg.training import evaluate, load_checkpoint, load_model, train, training_lineage
from graph_covis_pyg.training.config import TrainConfig
from graph_covis_pyg.training.export import export_checkpoint
from graph_covis_pyg.training.loop import validation_dataset


def test_export_reproduces_its_metadata(tiny_root, tiny_config, tmp_path):
    best = train(tiny_config("covispose", epochs=1), tiny_root, tmp_path / "run", progress=False)
    meta = export_checkpoint(best, tmp_path / "ship" / "covispose_cpu.pt", data_root=tiny_root)
    shipped = tmp_path / "ship" / "covispose_cpu.pt"
    on_disk = json.loads(shipped.with_suffix(".json").read_text())
    assert on_disk["sha256"] == meta["sha256"] and on_disk["steps"] == load_checkpoint(best)["step"]
    assert on_disk["runs"] and on_disk["runs"][0]["argv"]
    # What it was trained on travels from the training checkpoint (the data root's manifest)
    # to the exported file and its metadata, without --synthetic.
    syn = {"seed": 0, "homes": 10, "width": 64, "generator_version": GENERATOR_VERSION}
    assert load_checkpoint(best)["data"] == {"root": str(tiny_root.resolve()), "synthetic": syn}
    assert on_disk["data"]["synthetic"] == syn
    ckpt = load_checkpoint(shipped, kind="covispose")
    assert ckpt["data"] == on_disk["data"]
    assert "optimizer" not in ckpt
    assert all(v.dtype.itemsize == 2 for v in ckpt["model"].values() if v.is_floating_point())
    assert shipped.stat().st_size < 0.6 * best.stat().st_size
    # what a user (and tests/test_shipped_checkpoints.py) does: load, evaluate the val groups
    model = load_model(shipped)
    cfg = TrainConfig.from_dict(ckpt["train_config"])
    val = evaluate(model, validation_dataset(cfg, tiny_root), batch_size=cfg.batch_size)
    for k, v in on_disk["val_metrics"].items():
        assert val[k] == pytest.approx(v, abs=1e-4), k


def test_data_record_reads_the_synthetic_manifest(tiny_root, tmp_path):
    rec = data_record(tiny_root)
    assert rec["synthetic"] == {"seed": 0, "homes": 10, "width": 64, "generator_version": GENERATOR_VERSION}
    assert data_record(tmp_path) == {"root": str(tmp_path.resolve())}  # not synthetic: the root only
    (tmp_path / "synthetic_manifest.json").write_text("{broken")
    assert data_record(tmp_path) == {"root": str(tmp_path.resolve())}


def test_evaluate_command_reproduces_training_val_and_takes_more_groups(tiny_root, tiny_config, tmp_path, capsys):
    from graph_covis_pyg.cli import main

    best = train(tiny_config("covispose", epochs=1), tiny_root, tmp_path / "run", progress=False)
    cfg = TrainConfig.from_dict(load_checkpoint(best)["train_config"])
    expected = evaluate(load_model(best), validation_dataset(cfg, tiny_root), batch_size=cfg.batch_size)
    capsys.readouterr()  # training's own printing
    out = tmp_path / "val.json"
    assert main(["evaluate", str(best), "--data", str(tiny_root), "--json", str(out)]) == 0
    rec = json.loads(out.read_text())
    assert rec["val_groups_per_size"] == cfg.val_groups_per_size and rec["seed"] == cfg.seed
    assert rec["val_metrics"] == pytest.approx(expected)
    assert json.loads(capsys.readouterr().out) == rec
    # more groups of another draw: what the record says it evaluated
    assert main(["evaluate", str(best), "--data", str(tiny_root), "--val-groups", "9", "--seed", "3",
                 "--json", str(out)]) == 0
    more = json.loads(out.read_text())
    assert (more["val_groups_per_size"], more["seed"]) == (9, 3)
    bigger = TrainConfig.from_dict({**cfg.to_dict(), "val_groups_per_size": 9, "seed": 3})
    assert len(validation_dataset(bigger, tiny_root)) > len(validation_dataset(cfg, tiny_root))
    try:  # a bad value is an argparse error: exit code 2, from main's return or SystemExit
        code = main(["evaluate", str(best), "--data", str(tiny_root), "--val-groups", "0"])
    except SystemExit as exc:
        code = exc.code
    assert code == 2
    assert "--val-groups" in capsys.readouterr().err


def test_revalidate_records_new_val_metrics_and_keeps_the_weights(tiny_root, tiny_config, tmp_path, capsys):
    """After a generator change: the recorded metrics become those of the new val split, the
    earlier ones are kept with what they were measured on, the shipped file is untouched."""
    from graph_covis_pyg.cli import main
    from graph_covis_pyg.synthetic import generate_dataset

    best = train(tiny_config("covispose", epochs=1), tiny_root, tmp_path / "run", progress=False)
    shipped = tmp_path / "ship" / "covispose_cpu.pt"
    first = export_checkpoint(best, shipped, data_root=tiny_root)
    weights = shipped.read_bytes()
    other = generate_dataset(tmp_path / "other", homes=10, seed=1, width=64, progress=False, splits=("val",))
    capsys.readouterr()
    assert main(["revalidate", str(shipped), "--data", str(other)]) == 0
    assert "covispose_cpu.json: val rot" in capsys.readouterr().out
    meta = json.loads(shipped.with_suffix(".json").read_text())
    assert shipped.read_bytes() == weights and meta["sha256"] == first["sha256"]
    cfg = TrainConfig.from_dict(load_checkpoint(shipped)["train_config"])
    expected = evaluate(load_model(shipped), validation_dataset(cfg, other), batch_size=cfg.batch_size)
    assert meta["val_metrics"] == pytest.approx(expected)
    assert meta["val_metrics"] != pytest.approx(first["val_metrics"])  # another val split
    assert meta["val_data"]["synthetic"]["seed"] == 1 and meta["data"] == first["data"]  # trained on: unchanged
    assert meta["val_metrics_before"] == [{"val_data": first["data"], "val_metrics": first["val_metrics"],
                                           "commit": first["export_commit"]}]
    assert meta["revalidated"]["argv"]
    # a .pt that is not the one its .json describes: refused, the .json untouched
    shipped.write_bytes(weights + b"x")
    before = shipped.with_suffix(".json").read_text()
    assert main(["revalidate", str(shipped), "--data", str(other)]) == 2
    assert "sha256" in capsys.readouterr().err and shipped.with_suffix(".json").read_text() == before


def test_export_synthetic_flag_keeps_the_data_s_own_generator_version(tiny_root, tiny_config, tmp_path, capsys):
    """``--synthetic`` on data an earlier generator wrote records that generator, not the current
    one, and refuses values that its manifest contradicts."""
    import shutil

    from graph_covis_pyg.cli import main
    from graph_covis_pyg.synthetic import MANIFEST_FILE

    best = train(tiny_config("covispose", epochs=1), tiny_root, tmp_path / "run", progress=False)
    old = tmp_path / "old"
    shutil.copytree(tiny_root, old)
    manifest = json.loads((old / MANIFEST_FILE).read_text())
    (old / MANIFEST_FILE).write_text(json.dumps({**manifest, "generator_version": "synthetic-zind-0"}))
    shipped = tmp_path / "ship" / "covispose_cpu.pt"

    def recorded(*flag: str) -> dict:
        assert main(["export", str(best), "--out", str(shipped), "--data", str(old), *flag]) == 0
        return json.loads(shipped.with_suffix(".json").read_text())["data"]["synthetic"]

    # the values the flag names, the version the data was written by (a PARTITION_HOMES equal to
    # HOMES is what the generator records as none)
    expected = {"seed": 0, "homes": 10, "width": 64, "generator_version": "synthetic-zind-0"}
    assert recorded("--synthetic", "0,10,64") == expected
    assert recorded("--synthetic", "0,10,64,10") == expected
    capsys.readouterr()
    assert main(["export", str(best), "--out", str(shipped), "--data", str(old), "--synthetic", "0,11,64,5"]) == 2
    err = capsys.readouterr().err
    assert MANIFEST_FILE in err and "homes 10" in err and "partition_homes not recorded" in err and "seed" not in err
    # data without a manifest: the flag is the only record, with the current generator
    (old / MANIFEST_FILE).unlink()
    assert recorded("--synthetic", "0,10,64") == {**expected, "generator_version": GENERATOR_VERSION}


def test_export_synthetic_flag_records_the_render_style(tiny_root, tiny_config, tmp_path, capsys):
    """``--synthetic`` on real-style data records its style and generator version (from the
    manifest, or ``--style`` without one); a ``--style`` the manifest contradicts is refused."""
    import shutil

    from graph_covis_pyg.cli import main
    from graph_covis_pyg.synthetic import MANIFEST_FILE
    from graph_covis_pyg.synthetic.generate import GENERATOR_VERSION_REAL

    best = train(tiny_config("covispose", epochs=1), tiny_root, tmp_path / "run", progress=False)
    real = tmp_path / "real"
    shutil.copytree(tiny_root, real)
    manifest = json.loads((real / MANIFEST_FILE).read_text())
    (real / MANIFEST_FILE).write_text(json.dumps({**manifest, "generator_version": GENERATOR_VERSION_REAL,
                                                  "style": "real"}))
    shipped = tmp_path / "ship" / "covispose_cpu.pt"

    def export(*flags: str) -> int:
        return main(["export", str(best), "--out", str(shipped), "--data", str(real), *flags])

    def recorded() -> dict:
        return json.loads(shipped.with_suffix(".json").read_text())["data"]["synthetic"]

    expected = {"seed": 0, "homes": 10, "width": 64, "generator_version": GENERATOR_VERSION_REAL, "style": "real"}
    for flags in (("--synthetic", "0,10,64"), ("--synthetic", "0,10,64", "--style", "real")):
        assert export(*flags) == 0 and recorded() == expected
    capsys.readouterr()
    assert export("--synthetic", "0,10,64", "--style", "basic") == 2
    assert "style real" in capsys.readouterr().err
    assert export("--style", "real") == 2  # says what --synthetic data is: needs it
    assert "--synthetic" in capsys.readouterr().err
    # without a manifest, --style is the record; the basic style records no style, as the generator
    (real / MANIFEST_FILE).unlink()
    assert export("--synthetic", "0,10,64", "--style", "real") == 0 and recorded() == expected
    assert export("--synthetic", "0,10,64") == 0
    assert recorded() == {"seed": 0, "homes": 10, "width": 64, "generator_version": GENERATOR_VERSION}


def test_export_keeps_the_lineage_so_a_run_from_the_shipped_file_knows_every_stage(tiny_root, tiny_config, tmp_path):
    cp = train(tiny_config("covispose", epochs=1), tiny_root, tmp_path / "cp", progress=False)
    g1 = train(tiny_config("graphcovis", init_from=str(cp), epochs=1), tiny_root, tmp_path / "g1", progress=False)
    shipped = tmp_path / "ship" / "graphcovis_cpu.pt"
    meta = export_checkpoint(g1, shipped, data_root=tiny_root)
    assert [st["name"] for st in meta["lineage"]] == ["cp"]
    assert meta["lineage"][0]["history"] == load_checkpoint(cp)["history"]
    ckpt = load_checkpoint(shipped)
    assert ckpt["lineage"] == meta["lineage"] and ckpt["history"] == load_checkpoint(g1)["history"]
    # the run folders go; a new stage from the shipped file still knows the whole chain
    for f in (cp, g1):
        f.unlink()
    shipped.with_suffix(".json").unlink()
    g2 = train(tiny_config("graphcovis", init_from=str(shipped), epochs=1), tiny_root, tmp_path / "g2", progress=False)
    stages = training_lineage(g2)
    assert [st["name"] for st in stages] == ["cp", "ship/graphcovis_cpu", "g2"]
    assert [len(st["history"]) for st in stages] == [1, 1, 1]
