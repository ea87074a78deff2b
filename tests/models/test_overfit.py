"""The ``cpu`` preset can fit two synthetic groups: the pose loss falls at least tenfold."""
from __future__ import annotations

import torch
from torch_geometric.data import Batch

from graph_covis_pyg.data.cache import ImageCache
from graph_covis_pyg.data.groups import build_group
from graph_covis_pyg.data.splits import load_tour_spaces
from graph_covis_pyg.losses import graph_covis_loss
from graph_covis_pyg.models import GraphCoVis, GraphCoVisConfig
from graph_covis_pyg.synthetic import generate_dataset
from graph_covis_pyg.training import bf16_autocast_supported


def test_cpu_preset_overfits_two_groups(tmp_path):
    cfg = GraphCoVisConfig.preset("cpu")
    generate_dataset(tmp_path / "d", homes=2, seed=1, width=2 * cfg.feature.image_height, progress=False)
    spaces = [s for s in load_tour_spaces(tmp_path / "d") if len(s.panos) >= 3][:2]
    assert len(spaces) == 2
    cache = ImageCache(cfg.feature.image_height)
    groups = [build_group(s, s.panos[:3], cfg.feature.num_columns, [cache(p) for p in s.panos[:3]]) for s in spaces]
    batch = Batch.from_data_list(groups)
    torch.manual_seed(0)
    model = GraphCoVis(cfg).train()
    opt = torch.optim.AdamW(model.parameters(), lr=5e-4, weight_decay=0.0)
    losses = []
    bf16 = bf16_autocast_supported(torch.device("cpu"))  # as training: bf16 where it is fast
    for _ in range(150):
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            pred = model(batch)
        loss, parts = graph_covis_loss({k: v.float() for k, v in pred.items()}, batch, cfg)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(parts["node"]))
    first, last = sum(losses[:5]) / 5, sum(losses[-5:]) / 5
    assert last < first / 10, f"pose loss {first:.3f} -> {last:.3f}"
