"""Tests of graph_covis_pyg.models.checkpoint: what loading refuses."""
from __future__ import annotations

import pytest
import torch

from graph_covis_pyg.errors import CheckpointError
from graph_covis_pyg.models.checkpoint import load_checkpoint, save_checkpoint
from graph_covis_pyg.testing import save_tiny_checkpoints


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), float("-inf")])
def test_non_finite_weights_are_refused_naming_the_file_and_the_first_bad_tensor(tmp_path, bad):
    path = save_tiny_checkpoints(tmp_path)["graphcovis"]
    ckpt = load_checkpoint(path)
    names = [k for k, v in ckpt["model"].items() if v.is_floating_point()]
    name = names[len(names) // 2]
    ckpt["model"][name].view(-1)[-1] = bad
    save_checkpoint(tmp_path / "bad.pt", {k: v for k, v in ckpt.items() if k != "format"})
    with pytest.raises(CheckpointError) as info:
        load_checkpoint(tmp_path / "bad.pt")
    msg = str(info.value)
    assert msg.startswith(f"{tmp_path / 'bad.pt'}: the weight {name!r} holds NaN or infinite values"), msg
    assert "\n" not in msg
    # readers of the training record only still read it (its lineage, not its weights)
    assert load_checkpoint(tmp_path / "bad.pt", weights=False)["kind"] == "graphcovis"


def test_finite_weights_and_integer_buffers_load(tmp_path):
    path = save_tiny_checkpoints(tmp_path)["covispose"]
    state = load_checkpoint(path)["model"]
    assert any(not v.is_floating_point() for v in state.values())  # e.g. BatchNorm's num_batches_tracked
    assert all(torch.isfinite(v).all() for v in state.values() if v.is_floating_point())
