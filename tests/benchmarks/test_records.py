"""Tests of benchmarks/records.py helpers not covered by the tables' tests."""
from __future__ import annotations

import math

import numpy as np

from benchmarks.records import pair_evidence_rows
from graph_covis_pyg.posegraph.geometric import PairEvidence


def evidence(i: int, j: int, base_yaw: float, inliers: list[int]) -> PairEvidence:
    return PairEvidence(i, j, base_yaw, np.array(inliers), np.full((4, 2), np.nan), np.full(4, np.nan),
                        np.full(4, np.nan))


def test_pair_evidence_rows_tell_right_from_wrong_hypotheses() -> None:
    truth = np.array([[0.0, 0.0, 0.2], [3.0, 4.0, 0.2 + math.pi / 2 + 0.01], [1.0, 0.0, -1.0]])
    rows = pair_evidence_rows([
        evidence(0, 1, 0.0, [5, 40, 7, 2]),        # best: +90°, the truth (+90.6°): right
        evidence(0, 1, 0.0, [50, 40, 7, 2]),       # best: 0°, wrong
        evidence(1, 2, 0.05, [0, 0, 0, 0]),        # nothing: hypothesis 0, judged all the same
    ], truth)
    assert rows[0] == [0, 1, 40, 33, 1, 5.0]
    assert rows[1][2:5] == [50, 10, 0] and rows[1][5] == 5.0
    assert rows[2][:4] == [1, 2, 0, 0]
    rel = truth[2, 2] - truth[1, 2]
    assert rows[2][4] == int(abs(math.remainder(rel - 0.05, 2 * math.pi)) < math.radians(2.0))
    assert math.isclose(rows[2][5], math.hypot(2.0, 4.0))
