"""Learning-curve plot from run folders' metrics.csv."""
from __future__ import annotations

import sys
from pathlib import Path

from PIL import Image

REPO = Path(__file__).resolve().parents[2]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from benchmarks import plot_curves  # noqa: E402

HEADER = "epoch,cpu_hours,val_rot_err_mean_deg,val_rot_err_median_deg,val_pos_err_mean_m,val_pos_err_median_m,val_corr_deg\n"


def test_plot_two_runs_and_refuse_missing(tmp_path):
    for name, rot in (("a", 80.0), ("b", 20.0)):
        run = tmp_path / name
        run.mkdir()
        (run / "metrics.csv").write_text(HEADER + "".join(
            f"{e},{0.1 * e},{rot / e},{rot / e / 2},{2.0 / e},{1.0 / e},{30.0 / e}\n" for e in (1, 2, 3)))
    rows = plot_curves.read_metrics(tmp_path / "b")
    assert [r["val_rot_err_mean_deg"] for r in rows] == [20.0, 10.0, 20.0 / 3]
    out = tmp_path / "curves.png"
    assert plot_curves.main([str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(out)]) == 0
    assert Image.open(out).size[0] > 1000
    assert plot_curves.main([str(tmp_path / "nope"), "--out", str(out)]) == 2


def test_chain_offsets_each_run_by_the_previous_total(tmp_path, monkeypatch):
    for name in ("a", "b"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "metrics.csv").write_text(HEADER + "".join(
            f"{e},{0.1 * e},{9.0 / e},{4.0 / e},{2.0 / e},{1.0 / e},{30.0 / e}\n" for e in (1, 2, 3)))
    drawn = []
    import matplotlib.axes

    real_plot = matplotlib.axes.Axes.plot
    monkeypatch.setattr(matplotlib.axes.Axes, "plot",
                        lambda self, x, y, **kw: drawn.append(list(x)) or real_plot(self, x, y, **kw))
    plot_curves.plot_runs([tmp_path / "a", tmp_path / "b"], tmp_path / "c.png", chain=True)
    starts = sorted({round(xs[0], 9) for xs in drawn})
    assert starts == [0.1, 0.4]  # run b starts after run a's 0.3 CPU-hours


def test_checkpoint_metadata_history_reads_like_metrics_csv(tmp_path):
    import json

    rows = [{"epoch": e, "cpu_hours": 0.1 * e, "val_rot_err_mean_deg": 9.0 / e, "val_rot_err_median_deg": 4.0 / e,
             "val_pos_err_mean_m": 2.0 / e, "val_pos_err_median_m": 1.0 / e, "val_corr_deg": 30.0 / e}
            for e in (1, 2)]
    meta = tmp_path / "graphcovis_cpu.json"
    meta.write_text(json.dumps({"kind": "graphcovis", "history": rows}))
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "metrics.csv").write_text(HEADER + "".join(
        f"{r['epoch']},{r['cpu_hours']},{r['val_rot_err_mean_deg']},{r['val_rot_err_median_deg']},"
        f"{r['val_pos_err_mean_m']},{r['val_pos_err_median_m']},{r['val_corr_deg']}\n" for r in rows))
    assert plot_curves.read_metrics(meta) == plot_curves.read_metrics(tmp_path / "run")
    out = tmp_path / "c.png"
    assert plot_curves.main([str(meta), str(tmp_path / "run"), "--chain", "--out", str(out)]) == 0
    assert out.is_file()
    (tmp_path / "other.json").write_text(json.dumps({"kind": "graphcovis"}))
    assert plot_curves.main([str(tmp_path / "other.json"), "--out", str(out)]) == 2


def _row(e: int, hours: float) -> dict:
    return {"epoch": e, "cpu_hours": hours, "val_rot_err_mean_deg": 9.0 / e, "val_rot_err_median_deg": 4.0 / e,
            "val_pos_err_mean_m": 2.0 / e, "val_pos_err_median_m": 1.0 / e, "val_corr_deg": 30.0 / e}


def _record_x(monkeypatch) -> list[list[float]]:
    import matplotlib.axes

    drawn: list[list[float]] = []
    real_plot = matplotlib.axes.Axes.plot
    monkeypatch.setattr(matplotlib.axes.Axes, "plot",
                        lambda self, x, y, **kw: drawn.append(list(x)) or real_plot(self, x, y, **kw))
    return drawn


def test_lineage_draws_the_recorded_earlier_stages_chained(tmp_path, monkeypatch, capsys):
    import json

    stages = [{"name": "cp", "source": "/r/cp/best.pt", "train_config": {"init_from": ""},
               "history": [_row(1, 0.1), _row(2, 0.2), _row(3, 0.3)]},
              {"name": "g1", "source": "/r/g1/best.pt", "train_config": {"init_from": "/r/cp/best.pt"},
               "history": [_row(1, 0.5), _row(2, 1.0)]}]
    meta = tmp_path / "graphcovis_cpu.json"
    meta.write_text(json.dumps({"kind": "graphcovis", "train_config": {"init_from": "/r/g1/best.pt"},
                                "history": [_row(1, 0.1), _row(2, 0.2)], "lineage": stages}))
    drawn = _record_x(monkeypatch)
    plot_curves.plot_runs([meta], tmp_path / "c.png", lineage=True)
    starts = sorted({round(xs[0], 9) for xs in drawn})
    assert starts == [0.1, 0.8, 1.4]  # g1 after cp's 0.3 CPU-hours, the shipped stage after g1's 1.0 more
    assert "not recorded" not in capsys.readouterr().err
    # a chain whose oldest recorded stage started from a file that was gone: said, not hidden
    stages[0]["train_config"]["init_from"] = "/gone/best.pt"
    meta.write_text(json.dumps({"kind": "graphcovis", "history": [_row(1, 0.1)], "lineage": stages}))
    assert plot_curves.main([str(meta), "--lineage", "--out", str(tmp_path / "d.png")]) == 0
    assert "/gone/best.pt" in capsys.readouterr().err


def test_lineage_of_a_run_folder_reads_its_checkpoint(tmp_path, monkeypatch):
    from graph_covis_pyg.training import save_checkpoint

    for name, init, hours in (("a", "", 1.0), ("b", str(tmp_path / "a" / "best.pt"), 2.0)):
        rows = [_row(1, hours)]
        save_checkpoint(tmp_path / name / "best.pt", {"kind": "graphcovis", "epoch": 1, "history": rows,
                                                      "train_config": {"init_from": init}})
        (tmp_path / name / "metrics.csv").write_text(HEADER + "".join(
            f"{r['epoch']},{r['cpu_hours']},{r['val_rot_err_mean_deg']},{r['val_rot_err_median_deg']},"
            f"{r['val_pos_err_mean_m']},{r['val_pos_err_median_m']},{r['val_corr_deg']}\n" for r in rows))
    drawn = _record_x(monkeypatch)
    # a given twice (itself and as b's earlier stage) is drawn once
    plot_curves.plot_runs([tmp_path / "a", tmp_path / "b"], tmp_path / "c.png", lineage=True)
    assert sorted({round(xs[0], 9) for xs in drawn}) == [1.0, 3.0]


def test_lineage_of_a_run_folder_without_checkpoints_draws_its_own_curve(tmp_path, monkeypatch, capsys):
    run = tmp_path / "a"
    run.mkdir()
    (run / "metrics.csv").write_text(HEADER + "1,0.5,10,5,1,0.5,20\n2,1.5,8,4,0.8,0.4,15\n")
    drawn = _record_x(monkeypatch)
    assert plot_curves.main([str(run), "--lineage", "--out", str(tmp_path / "c.png")]) == 0
    assert {tuple(round(x, 9) for x in xs) for xs in drawn} == {(0.5, 1.5)}
    assert "no best.pt or last.pt" in capsys.readouterr().err


def test_the_legend_says_what_each_stage_validates_on(tmp_path, monkeypatch):
    import json

    stages = [{"name": "cp", "source": "/r/cp/best.pt", "train_config": {"kind": "covispose", "init_from": ""},
               "history": [_row(1, 0.1)]},
              {"name": "g1", "source": "/r/g1/best.pt",
               "train_config": {"kind": "graphcovis", "group_sizes": [3, 4, 5], "init_from": "/r/cp/best.pt"},
               "history": [_row(1, 0.5)]}]
    meta = tmp_path / "graphcovis_cpu.json"
    meta.write_text(json.dumps({"kind": "graphcovis", "history": [_row(1, 0.1)], "lineage": stages,
                                "train_config": {"kind": "graphcovis", "group_sizes": [4, 5],
                                                 "init_from": "/r/g1/best.pt"}}))
    saved = []
    monkeypatch.setattr(plot_curves, "save_figure", lambda fig, out: saved.append(fig) or out)
    plot_curves.plot_runs([meta], tmp_path / "c.png", lineage=True)
    labels = [t.get_text() for t in saved[0].axes[0].get_legend().get_texts()]
    assert labels == ["cp, pairs (mean)", "cp, pairs (median)", "g1, groups of 3-5 (mean)",
                      "g1, groups of 3-5 (median)", f"{tmp_path.name}/graphcovis_cpu, groups of 4, 5 (mean)",
                      f"{tmp_path.name}/graphcovis_cpu, groups of 4, 5 (median)"]
    # a stage validated on other sizes than it trained on is labelled by its validation groups
    assert plot_curves._groups({"kind": "graphcovis", "group_sizes": [4, 5], "val_group_sizes": [3, 4, 5]}) \
        == "groups of 3-5"


def test_a_soup_is_its_last_ingredients_curve_with_the_soups_own_val_as_a_star(tmp_path, monkeypatch):
    import json

    import matplotlib.axes

    meta = tmp_path / "graphcovis_cpu.json"
    soup = {"ingredients": [{"name": "g45"}, {"name": "g45b"}]}
    val = {"rot_err_mean_deg": 1.25, "rot_err_median_deg": 0.75, "pos_err_mean_m": 0.5, "pos_err_median_m": 0.25,
           "corr_deg": 7.0}
    meta.write_text(json.dumps({"kind": "graphcovis", "history": [_row(1, 0.1), _row(2, 0.2)], "soup": soup,
                                "val_metrics": val}))
    names, soup_val = plot_curves.read_soup(meta)
    assert names == ["g45", "g45b"] and soup_val["val_rot_err_mean_deg"] == 1.25
    stars, labels = [], []
    real_scatter, real_plot = matplotlib.axes.Axes.scatter, matplotlib.axes.Axes.plot
    monkeypatch.setattr(matplotlib.axes.Axes, "scatter",
                        lambda self, x, y, **kw: stars.append((list(x), list(y))) or real_scatter(self, x, y, **kw))
    monkeypatch.setattr(matplotlib.axes.Axes, "plot",
                        lambda self, x, y, **kw: labels.append(kw.get("label")) or real_plot(self, x, y, **kw))
    plot_curves.plot_runs([meta], tmp_path / "c.png")
    assert sorted(y for _, (y,) in stars) == [0.25, 0.5, 0.75, 1.25, 7.0]  # every panel's soup values
    assert all(x == [0.2] for x, _ in stars)  # at the end of the last ingredient's curve
    assert any("g45b" in label and "soup with g45" in label for label in labels if label)
    # not a soup: no star
    meta.write_text(json.dumps({"kind": "graphcovis", "history": [_row(1, 0.1)], "val_metrics": val}))
    assert plot_curves.read_soup(meta) is None
    stars.clear()
    plot_curves.plot_runs([meta], tmp_path / "d.png")
    assert stars == []
