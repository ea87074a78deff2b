"""``python -m benchmarks.manhattan``: the pair errors modulo 90°, the space split, a small run."""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from benchmarks.manhattan import is_axis_aligned, main, pair_errors, parse_args  # noqa: E402
from graph_covis_pyg.geometry.manhattan import ManhattanYaw  # noqa: E402


def _answer(yaw: float, ok: bool = True) -> ManhattanYaw:
    return ManhattanYaw(yaw, 0.9, 0.0, math.nan, 300.0, 50, ok)


def test_pair_errors_are_modulo_90_and_count_a_missing_yaw_as_wrong():
    rng = np.random.default_rng(0)
    truth = rng.uniform(-math.pi, math.pi, 4)
    theta = 0.3  # the walls' angle in the true frame
    # a perfect detector answers yaw - theta modulo 90°, wrapped to [-45°, 45°)
    perfect = [_answer((t - theta + math.pi / 4) % (math.pi / 2) - math.pi / 4) for t in truth]
    err, flag = pair_errors(perfect, truth)
    assert err.shape == flag.shape == (6,)
    np.testing.assert_allclose(err, 0.0, atol=1e-9)
    assert flag.all()
    # 2° off on panorama 1: its three pairs are 2° off; one unflagged and one missing yaw
    off = list(perfect)
    off[1] = _answer(perfect[1].yaw + math.radians(2.0))
    off[2] = _answer(perfect[2].yaw, ok=False)
    off[3] = _answer(math.nan, ok=False)
    err, flag = pair_errors(off, truth)
    pairs = list(zip(*np.triu_indices(4, k=1)))
    for (i, j), e, f in zip(pairs, err, flag):
        want = math.inf if 3 in (i, j) else (2.0 if 1 in (i, j) else 0.0)
        assert e == want or abs(e - want) < 1e-9, (i, j, e)
        assert f == (2 not in (i, j) and 3 not in (i, j))


def test_axis_aligned_spaces_and_chamfered_ones():
    ell = np.array([[0, 0], [4, 0], [4, 2], [2, 2], [2, 5], [0, 5]], dtype=float)
    rot = np.array([[math.cos(0.4), -math.sin(0.4)], [math.sin(0.4), math.cos(0.4)]])
    assert is_axis_aligned(ell) and is_axis_aligned(ell @ rot.T)  # any frame
    chamfer = np.array([[0, 0], [4, 0], [4, 3], [3, 4], [0, 4]], dtype=float)  # one 45° wall
    assert not is_axis_aligned(chamfer)
    # a wall shorter than 0.2 m does not count
    assert is_axis_aligned(np.array([[0, 0], [4, 0], [4, 3], [3.9, 3.1], [0, 3.1]], dtype=float))


def test_a_small_synthetic_run_writes_its_table(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("GRAPH_COVIS_ZIND_SAMPLE", str(tmp_path / "none"))  # synthetic homes only
    out = tmp_path / "m.json"
    assert main(["--synthetic-widths", "256", "--styles", "basic",
                 "--homes", "20", "--max-panos", "12", "--data-dir", str(tmp_path / "data"), "--out", str(out),
                 "--no-progress"]) == 0
    printed = capsys.readouterr()
    res = json.loads(out.read_text())
    assert res["params"]["min_confidence"] > 0 and res["results"]
    assert res["split"] == "test"
    for r in res["results"]:
        assert r["data"] == "synthetic basic test" and r["width"] == 256 and r["view_size"] == 128  # native, clipped
        assert r["width"] == 256 and r["spaces"] in ("axis-aligned", "off-axis")
        assert 0 < r["panos"] <= 12 and r["pairs"] >= 1 and 0.0 <= r["within_1"] <= r["within_5"] <= 1.0
        assert r["seconds_per_pano"] > 0
    assert "synthetic basic" in printed.out and "no real ZInD" in printed.err


def test_view_size_option():
    """``--view-size`` takes pixels or ``native`` and refuses anything else (exit 2)."""
    from graph_covis_pyg.geometry.manhattan import RENDER_PARAMS

    assert parse_args([]).view_size is None                       # each source its own setting
    assert parse_args(["--view-size", "native"]).view_size == RENDER_PARAMS
    assert parse_args(["--view-size", "384"]).view_size.size_for(2048) == 384
    for bad in ("big", "8"):
        with pytest.raises(SystemExit) as e:
            parse_args(["--view-size", bad])
        assert e.value.code == 2
    assert parse_args(["--split", "val"]).split == "val"
