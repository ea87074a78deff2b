"""Tests of benchmarks/figures.py: the pair-evidence figure."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from benchmarks.figures import plot_pair_evidence, unique_pair_evidence


def record(method: str, pano_ids: list[str], rows: list[list[float]]) -> dict:
    return {"method": method, "space_id": "s", "pano_ids": pano_ids, "pair_evidence": rows}


def test_pair_evidence_figure_is_written_once_per_pair_and_only_with_evidence(tmp_path: Path) -> None:
    records = [
        record("geometric", ["a", "b", "c"], [[0, 1, 40, 30, 1, 2.0], [1, 2, 0, 0, 0, 6.0]]),
        record("geometric", ["b", "a"], [[0, 1, 40, 30, 1, 2.0]]),          # the same pair, seen again
        record("graphcovis", ["a", "b"], [[0, 1, 3, 1, 0, 2.0]]),           # not the geometric solver's
    ]
    np.testing.assert_array_equal(unique_pair_evidence(records), [[40, 30, 1, 2.0], [0, 0, 0, 6.0]])
    path = plot_pair_evidence(records, tmp_path / "pairs.png")
    assert path is not None and path.stat().st_size > 1000
    assert plot_pair_evidence([record("graphcovis", ["a", "b"], [[0, 1, 3, 1, 0, 2.0]])], tmp_path / "none.png") is None
    assert not (tmp_path / "none.png").exists()
