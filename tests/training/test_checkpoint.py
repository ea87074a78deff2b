"""Checkpoint lineage: the earlier stages a checkpoint's weights came from, followed or recorded."""
from __future__ import annotations

import json

import pytest

from graph_covis_pyg.training import save_checkpoint, training_lineage
from graph_covis_pyg.training.checkpoint import file_sha256, metadata_beside, stage_name


def _rows(n: int, hours: float) -> list[dict]:
    return [{"epoch": e, "cpu_hours": hours * e, "val_score": 1.0 / e} for e in range(1, n + 1)]


def _stage(path, init_from: str = "", n: int = 2, hours: float = 0.5, **extra):
    save_checkpoint(path, {"kind": "graphcovis", "epoch": n, "history": _rows(n, hours),
                           "train_config": {"kind": "graphcovis", "init_from": init_from}, **extra})
    return path


def test_lineage_follows_init_from_files_oldest_first(tmp_path):
    a = _stage(tmp_path / "cp-run" / "best.pt", n=3, hours=0.1)
    b = _stage(tmp_path / "g1" / "best.pt", init_from=str(a), n=2)
    c = _stage(tmp_path / "g2" / "last.pt", init_from=str(b), n=1, hours=2.0)
    stages = training_lineage(c)
    assert [s["name"] for s in stages] == ["cp-run", "g1", "g2"]
    assert [s["epoch"] for s in stages] == [3, 2, 1]
    assert stages[0]["history"] == _rows(3, 0.1) and stages[2]["history"] == _rows(1, 2.0)
    assert stages[1]["source"] == str(b.resolve()) and stages[1]["train_config"]["init_from"] == str(a)
    # a lost link: the chain is known from the stage whose init_from is gone
    a.unlink()
    stages = training_lineage(c)
    assert [s["name"] for s in stages] == ["g1", "g2"] and stages[0]["train_config"]["init_from"] == str(a)


def test_a_recorded_lineage_wins_over_the_init_from_file(tmp_path):
    """Training records the lineage when it starts, so a later change to the init_from file (a
    rerun into the same folder) does not rewrite the history of runs already made from it."""
    a = _stage(tmp_path / "a" / "best.pt", n=3)
    recorded = training_lineage(a)
    b = _stage(tmp_path / "b" / "best.pt", init_from=str(a), lineage=recorded)
    _stage(a, n=7)  # a is overwritten by another run
    stages = training_lineage(b)
    assert [s["epoch"] for s in stages] == [3, 2]


def test_an_exported_file_without_history_takes_it_from_its_metadata(tmp_path):
    a = _stage(tmp_path / "a" / "best.pt", n=2)
    shipped = tmp_path / "ship" / "graphcovis_cpu.pt"
    save_checkpoint(shipped, {"kind": "graphcovis", "epoch": 4,
                              "train_config": {"kind": "graphcovis", "init_from": str(a)}})  # an older export
    meta = {"sha256": file_sha256(shipped), "history": _rows(4, 1.0)}
    shipped.with_suffix(".json").write_text(json.dumps(meta))
    assert metadata_beside(shipped) == meta
    stages = training_lineage(shipped)
    assert [(s["name"], s["epoch"]) for s in stages] == [("a", 2), ("ship/graphcovis_cpu", 4)]
    assert stages[1]["history"] == _rows(4, 1.0)
    # metadata of another file (another sha256) is not used
    shipped.with_suffix(".json").write_text(json.dumps({**meta, "sha256": "0" * 64}))
    assert metadata_beside(shipped) is None and training_lineage(shipped)[1]["history"] == []


def test_stage_names_and_cycles(tmp_path):
    assert stage_name(tmp_path / "run7" / "best.pt") == "run7"
    assert stage_name(tmp_path / "ship" / "covispose_cpu.pt") == "ship/covispose_cpu"
    # a checkpoint whose init_from names itself (a folder trained again from its own best.pt)
    p = tmp_path / "r" / "best.pt"
    _stage(p, init_from=str(p))
    assert [s["name"] for s in training_lineage(p)] == ["r"]
    with pytest.raises(FileNotFoundError):
        training_lineage(tmp_path / "nope.pt")
