"""The Manhattan snap of a method's poses (posegraph.snap) and its registry entries (methods)."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from graph_covis_pyg.geometry.frames import se2_relative, wrap_angle
from graph_covis_pyg.geometry.manhattan import ManhattanYaw
from graph_covis_pyg.posegraph.snap import SnapParams, snap_poses, snap_prediction


def _m(yaw: float, ok: bool = True) -> ManhattanYaw:
    return ManhattanYaw(float(wrap_angle(yaw + math.pi / 4) % (math.pi / 2) - math.pi / 4), 0.9, 0.0, math.nan,
                        1000.0, 100, ok)


def _truth(n: int = 4, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    poses = np.column_stack([rng.uniform(-3, 3, (n, 2)), rng.uniform(-np.pi, np.pi, n)])
    return np.stack([se2_relative(poses[0], p) for p in poses])      # in panorama 0's frame


def test_snap_on_fixes_yaw_errors_below_45_degrees_and_keeps_the_origin_frame() -> None:
    true = _truth()
    walls = 0.3                                                        # walls' angle in pano 0's frame
    manhattan = [_m(t - walls) for t in true[:, 2]]
    pred = true.copy()
    pred[1:, 2] += np.radians([8.0, -12.0, 35.0])
    snapped, mask = snap_poses(pred, manhattan, origin=0, mode="on")
    assert mask.all()
    assert np.allclose(snapped[0], 0.0)
    rel = wrap_angle((snapped[:, None, 2] - snapped[None, :, 2]) - (true[:, None, 2] - true[None, :, 2]))
    assert np.abs(rel).max() < 1e-9


def test_snap_auto_keeps_the_yaws_its_lines_disagree_with_and_uses_the_second_peak() -> None:
    true = _truth(5, seed=4)
    walls = -0.2
    manhattan = [_m(t - walls) for t in true[:, 2]]
    # panorama 3's strongest lines are 45° off (a chamfered wall), its second peak is right
    chamfered = manhattan[3]
    manhattan[3] = ManhattanYaw(float(wrap_angle(chamfered.yaw + math.pi / 4 + math.pi / 4) % (math.pi / 2)
                                      - math.pi / 4), 0.6, 0.8, chamfered.yaw, 500.0, 40, False)
    pred = true.copy()
    pred[1:, 2] += np.radians([6.0, -9.0, 4.0, 35.0])                 # panorama 4: 35° off
    snapped, mask = snap_poses(pred, manhattan, origin=0)              # auto: at most 20° of change
    assert mask.tolist() == [True, True, True, True, False]
    rel = wrap_angle((snapped[:4, None, 2] - snapped[None, :4, 2]) - (true[:4, None, 2] - true[None, :4, 2]))
    assert np.abs(rel).max() < 1e-9                                    # the four exact, the second peak used
    # panorama 4 kept its yaw (up to the origin frame's small correction), not moved to a hypothesis
    assert abs(math.degrees(wrap_angle(snapped[4, 2] - pred[4, 2]))) < 1.0
    # a second peak that is not 45° from the first (clutter, an odd wall) is no candidate
    odd = list(manhattan)
    odd[3] = dataclasses.replace(manhattan[3], yaw=float(chamfered.yaw + math.radians(35.0)))
    _, mask = snap_poses(pred, odd, origin=0)
    assert mask.tolist() == [True, True, True, False, False]
    params = SnapParams(max_change_deg=40.0, second_peak=False)        # wider, no second peak
    _, mask = snap_poses(pred, manhattan, origin=0, params=params)
    assert mask.tolist() == [True, True, True, False, True]
    with pytest.raises(ValueError, match="max_change_deg"):
        SnapParams(max_change_deg=60.0)


def test_snap_leaves_groups_it_cannot_fix() -> None:
    true = _truth(3, seed=1)
    pred = true + np.array([0.0, 0.0, 0.1])
    none = ManhattanYaw(math.nan, 0.0, 0.0, math.nan, 0.0, 0, False)  # no horizontal line
    same, mask = snap_poses(pred, [_m(0.0), none, None], origin=0)
    assert not mask.any() and np.array_equal(same, pred)                # one panorama with a yaw only
    off, mask = snap_poses(pred, [_m(0.0)] * 3, origin=0, mode="off")
    assert not mask.any() and np.array_equal(off, pred)
    on, mask = snap_poses(pred, [_m(0.0), _m(0.0, ok=False), _m(0.0, ok=False)], origin=0, mode="on")
    assert mask.all()                                                   # "on" ignores the confidence
    with pytest.raises(ValueError, match="manhattan"):
        snap_poses(pred, [None] * 3, origin=0, mode="yes")


def test_snap_prediction_names_the_method_and_flags_the_panoramas() -> None:
    from graph_covis_pyg.inference import GroupPrediction

    true = _truth(3, seed=2)
    pred = GroupPrediction(poses=true + np.array([0.0, 0.0, 0.05]), origin=0, covis=np.eye(3),
                           boundary=np.zeros((3, 8)), hypotheses=np.zeros((3, 3, 3)), method="pgo")
    out = snap_prediction(pred, [_m(t) for t in true[:, 2]])
    assert out.method == "pgo+manhattan" and out.snapped.tolist() == [True] * 3 and out.hypotheses is None
    assert pred.snapped is None and pred.method == "pgo"                # the input is not changed


def test_every_method_without_lines_has_a_snapped_entry() -> None:
    from graph_covis_pyg.methods import MANHATTAN_SUFFIX, METHODS, SNAPPED, method

    assert set(SNAPPED) == {name + MANHATTAN_SUFFIX for name, m in METHODS.items() if not m.lines}
    snapped = method("graphcovis+manhattan")
    assert snapped.base == "graphcovis" and snapped.needs_manhattan and snapped.checkpoint == "graphcovis"
    assert not method("graphcovis").needs_manhattan
    with pytest.raises(ValueError, match="graphcovis\\+manhattan"):
        method("nope")


def test_manhattan_of_files_caches_on_disk_and_workers_do_not_change_the_answers(tmp_path, monkeypatch) -> None:
    from PIL import Image

    from graph_covis_pyg.io import file_sha256
    from graph_covis_pyg.posegraph import snap
    from graph_covis_pyg.synthetic import render_home, synthesize_home

    home = synthesize_home(3, 0)
    images = list(render_home(home, 3, 0, 512).values())[:3]
    files = []
    for k, img in enumerate(images):
        files.append(tmp_path / f"p{k}.png")
        Image.fromarray(img).save(files[-1])
    cache = tmp_path / "cache"
    one = snap.manhattan_of_files(files, cache_dir=cache, workers=1)
    two = snap.manhattan_of_files(files, workers=2)  # no cache: detected again, in two processes
    assert one == two and len(list(cache.glob("*.json"))) == 3
    # a second run reads the cache (nothing is detected), a damaged entry is detected again
    monkeypatch.setattr(snap, "_one_file", lambda job: pytest.fail(f"{job[0]} detected again"))
    cached = snap.manhattan_of_files(files, cache_dir=cache)
    assert cached == one
    # the floor lines (not part of the equality) come back from the cache too
    assert any(len(m.floor_lines) for m in one)
    for a, b in zip(cached, one):
        np.testing.assert_allclose(a.floor_lines, b.floor_lines, atol=1e-6)
    (victim,) = [e for e in cache.glob("*.json") if e.name.startswith(file_sha256(files[0])[:32])]
    victim.write_text("{not json")
    monkeypatch.setattr(snap, "_one_file", lambda job: one[[str(f.resolve()) for f in files].index(job[0])])
    assert snap.manhattan_of_files(files, cache_dir=cache) == one
    # the same image under another name is the same entry (keyed by content and settings)
    copy = tmp_path / "copy.png"
    copy.write_bytes(files[1].read_bytes())
    monkeypatch.setattr(snap, "_one_file", lambda job: pytest.fail("the copy was detected again"))
    assert snap.manhattan_of_files([copy], cache_dir=cache) == [one[1]]
