"""benchmarks.dense_cues: column retrieval is scored against the true correspondences, and the CLI
measures every cue of a checkpoint on real pairs."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from benchmarks.dense_cues import CUES, _retrieval, main
from graph_covis_pyg.geometry.frames import column_to_azimuth
from graph_covis_pyg.testing import save_tiny_checkpoints, zind_sample_missing, zind_sample_root

SAMPLE = zind_sample_root()


def _tokens(w: int, d: int = 8, seed: int = 0) -> torch.Tensor:
    return torch.randn(w, d, generator=torch.Generator().manual_seed(seed))


def test_retrieval_finds_shifted_columns_and_ignores_hidden_ones() -> None:
    w, shift = 16, 5
    a = _tokens(w)
    b = torch.roll(a, shift, dims=0)  # b's column c + shift is a's column c
    corr = torch.from_numpy(column_to_azimuth(np.arange(w) + shift, w).astype(np.float32))
    covis = torch.ones(w)
    assert _retrieval(a, b, covis, corr) == (w, w)
    # the wrong ground truth (no shift) scores (nearly) nothing: retrieval is not trivially high
    wrong = torch.from_numpy(column_to_azimuth(np.arange(w) + shift + 4, w).astype(np.float32))
    assert _retrieval(a, b, covis, wrong)[0] <= 1
    # hidden columns are not trials, and their NaN correspondences do not matter
    covis[::2] = 0
    corr[::2] = math.nan
    assert _retrieval(a, b, covis, corr) == (w // 2, w // 2)


@pytest.mark.skipif(bool(zind_sample_missing()), reason=zind_sample_missing() or "-")
def test_cli_measures_every_cue_on_real_pairs(tmp_path: Path) -> None:
    ckpt = save_tiny_checkpoints(tmp_path / "ck")
    out = tmp_path / "cues"
    assert main([f"pair={ckpt['covispose']}", f"group={ckpt['graphcovis']}", "--zind-root", str(SAMPLE),
                 "--pairs", "4", "--out", str(out)]) == 0
    rows = json.loads((out / "dense_cues.json").read_text())
    assert [r["label"] for r in rows] == ["pair", "group"]
    for r in rows:
        assert r["pairs"] == 4
        assert 0.0 <= r["covis_acc"] <= 1.0 and 0.0 <= r["retrieval"] <= 1.0
        assert 0.0 < r["boundary_deg"] < 90.0 and 0.0 <= r["corr_deg"] <= 180.0
    assert math.isfinite(rows[0]["rot_deg"]) and math.isnan(rows[1]["rot_deg"])  # pose head: CoVisPose only
    assert (out / "dense_cues.png").stat().st_size > 0
    assert set(CUES) <= set(rows[0])
