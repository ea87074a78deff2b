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
