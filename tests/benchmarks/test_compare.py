"""``python -m benchmarks.compare``: two benchmark runs' results.json compared method by method."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
if str(REPO) not in sys.path:  # benchmarks/ is a repo-root folder, not an installed package
    sys.path.insert(0, str(REPO))

from benchmarks import compare  # noqa: E402
from benchmarks.tables import PAPER_METHODS as METHODS, make_record  # noqa: E402


def _write_run(folder: Path, gcv_are: float, description: str = "synthetic homes, val split of seed 1") -> Path:
    """A results.json of three methods on 8 groups in 4 homes; Graph-CoVis's ARE is ``gcv_are``
    on every panorama, the baselines' are fixed random values."""
    rng = np.random.default_rng(0)
    recs = []
    for k in range(8):
        are = rng.uniform(1, 9, 3).tolist()
        for m in METHODS:
            recs.append(make_record(m, k, f"{k // 2:04d}/floor_01/room_{k}", ["a", "b", "c"], True, 100.0,
                                    [0.1, 0.2, 0.3], [gcv_are] * 3 if m == "graphcovis" else are))
    folder.mkdir(parents=True)
    cfg = {"data_description": description, "groups_by_size": {"3": 8},
           "checkpoints": {"graphcovis": {"path": f"{folder}/graphcovis_cpu.pt", "sha256": "ab" * 32}}}
    (folder / "results.json").write_text(json.dumps({"config": cfg, "records": recs}))
    return folder


def test_prints_each_methods_change_with_an_interval(tmp_path, capsys):
    a, b = _write_run(tmp_path / "shipped", 5.0), _write_run(tmp_path / "candidate", 4.0)
    assert compare.main([str(a), str(b / "results.json"), "--names", "shipped", "candidate", "--resamples", "50"]) == 0
    out = capsys.readouterr().out
    assert "candidate minus shipped" in out and "val split of seed 1" in out and "sha256 abababababab" in out
    (gcv,) = [line for line in out.splitlines() if "Graph-CoVis" in line]
    assert "-1.00 [-1.00, -1.00]<" in gcv  # every ARE one degree lower: mean and median
    (greedy,) = [line for line in out.splitlines() if "Greedy" in line]
    assert greedy.count("+0.00 [+0.00, +0.00]") == 2 and "<" not in greedy


def test_refuses_runs_on_different_data_naming_the_field(tmp_path, capsys):
    a = _write_run(tmp_path / "a", 5.0)
    b = _write_run(tmp_path / "b", 4.0, description="synthetic homes, test split of seed 0")
    with pytest.raises(SystemExit) as e:
        compare.main([str(a), str(b)])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "config.data_description" in err and "test split of seed 0" in err


def test_refuses_a_folder_without_results(tmp_path, capsys):
    a = _write_run(tmp_path / "a", 5.0)
    (tmp_path / "empty").mkdir()
    with pytest.raises(SystemExit):
        compare.main([str(a), str(tmp_path / "empty")])
    assert "no benchmark results" in capsys.readouterr().err
    (tmp_path / "bad.json").write_text("{}")
    with pytest.raises(SystemExit):
        compare.main([str(a), str(tmp_path / "bad.json")])
    assert "bad.json: field 'records' missing" in capsys.readouterr().err
