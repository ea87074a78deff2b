"""DDP with 2 gloo processes on CPU equals one process with the same global batch."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch

WORKER = Path(__file__).with_name("ddp_worker.py")


@pytest.mark.parametrize("kind", ["covispose", "graphcovis"])
def test_two_gloo_processes_match_one(tiny_root, tiny_config, tmp_path, kind):
    if shutil.which("torchrun", path=os.path.dirname(sys.executable)) is None:
        pytest.skip("torchrun not found next to the Python interpreter")
    # GroupNorm: per-image statistics, so splitting the batch does not change the result
    # (with BatchNorm each process would normalise its half-batch on its own).
    over = json.loads(json.dumps(tiny_config().model_overrides))
    over["feature"]["norm"] = "group"
    # Adam's first steps move every weight by ±lr whatever its gradient's size, so a gradient
    # that is zero up to float rounding (summed in another order across processes) can flip an
    # update's sign; eps = 1e-6 keeps such updates proportional to the gradient instead.
    common = dict(adam_eps=1e-6, epochs=1, epoch_size=8, val_groups_per_size=2, model_overrides=over, group_sizes=[3, 4])
    one = tiny_config(kind, batch_size=4, **common)
    two = tiny_config(kind, batch_size=2, **common)
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(Path(__file__).parents[2])}
    (tmp_path / "one").mkdir()
    (tmp_path / "two").mkdir()
    subprocess.run([sys.executable, str(WORKER), str(tiny_root), str(tmp_path / "one"),
                    json.dumps(one.to_dict())], check=True, env=env, timeout=300)
    torchrun = os.path.join(os.path.dirname(sys.executable), "torchrun")
    subprocess.run([torchrun, "--nproc_per_node", "2", "--master_port", "29517", str(WORKER), str(tiny_root),
                    str(tmp_path / "two"), json.dumps(two.to_dict())], check=True, env=env, timeout=300)
    ref = torch.load(tmp_path / "one" / "rank0.pt", weights_only=True)
    r0 = torch.load(tmp_path / "two" / "rank0.pt", weights_only=True)
    r1 = torch.load(tmp_path / "two" / "rank1.pt", weights_only=True)
    # Equal across ranks exactly; equal to one process up to float rounding of the gradient sums,
    # which can still flip the sign of an isolated near-zero Adam update (seen on loaded
    # machines): allow one weight in a thousand off, no more. A real error (gradients not
    # averaged, a rank out of step) moves most weights.
    off = total = 0
    for k, v in ref.items():
        if not v.is_floating_point():
            continue
        assert torch.equal(r0[k], r1[k]), f"{k} differs across ranks"
        bad = (r0[k] - v).abs() > 1e-5
        off, total = off + int(bad.sum()), total + v.numel()
    assert off <= 1e-3 * total, f"DDP differs from one process in {off} of {total} weights"
    # and training did move the weights (else equality would be trivial)
    from graph_covis_pyg.training.loop import build_model

    torch.manual_seed(one.seed)
    init = build_model(kind, one.model_config().to_dict()).state_dict()
    moved = max((ref[k] - init[k]).abs().max().item() for k in ref if ref[k].is_floating_point())
    assert moved > 1e-4
    assert (tmp_path / "two" / "last.pt").is_file()
