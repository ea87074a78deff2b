"""The Manhattan snap of a method's poses (posegraph.snap) and its registry entries (methods)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from graph_covis_pyg.geometry.frames import se2_relative, wrap_angle
from graph_covis_pyg.geometry.manhattan import ManhattanYaw
from graph_covis_pyg.posegraph.snap import snap_poses, snap_prediction


def _m(yaw: float, ok: bool = True) -> ManhattanYaw:
    return ManhattanYaw(float(wrap_angle(yaw + math.pi / 4) % (math.pi / 2) - math.pi / 4), 0.9, 0.0, math.nan,
                        1000.0, 100, ok)


def _truth(n: int = 4, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    poses = np.column_stack([rng.uniform(-3, 3, (n, 2)), rng.uniform(-np.pi, np.pi, n)])
    return np.stack([se2_relative(poses[0], p) for p in poses])      # in panorama 0's frame


def test_snap_fixes_yaw_errors_below_45_degrees_and_keeps_the_origin_frame() -> None:
    true = _truth()
    walls = 0.3                                                        # walls' angle in pano 0's frame
    manhattan = [_m(t - walls) for t in true[:, 2]]
    pred = true.copy()
    pred[1:, 2] += np.radians([8.0, -12.0, 20.0])
    snapped, mask = snap_poses(pred, manhattan, origin=0)
    assert mask.all()
    assert np.allclose(snapped[0], 0.0)
    rel = wrap_angle((snapped[:, None, 2] - snapped[None, :, 2]) - (true[:, None, 2] - true[None, :, 2]))
    assert np.abs(rel).max() < 1e-9


def test_snap_leaves_groups_it_cannot_fix() -> None:
    true = _truth(3, seed=1)
    pred = true + np.array([0.0, 0.0, 0.1])
    same, mask = snap_poses(pred, [_m(0.0), _m(0.0, ok=False), None], origin=0)
    assert not mask.any() and np.array_equal(same, pred)                # one Manhattan panorama only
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


def test_every_method_has_a_snapped_entry() -> None:
    from graph_covis_pyg.methods import MANHATTAN_SUFFIX, METHODS, SNAPPED, method

    assert set(SNAPPED) == {name + MANHATTAN_SUFFIX for name in METHODS}
    snapped = method("graphcovis+manhattan")
    assert snapped.base == "graphcovis" and snapped.needs_manhattan and snapped.checkpoint == "graphcovis"
    assert not method("graphcovis").needs_manhattan
    with pytest.raises(ValueError, match="graphcovis\\+manhattan"):
        method("nope")
