"""Origin selection: the batched hypotheses equal N separate runs; the rule picks the origin."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from torch_geometric.data import Data

from graph_covis_pyg.data.groups import complete_edge_index
from graph_covis_pyg.geometry.frames import se2_compose, se2_inverse, se2_relative, vec4_to_pose, wrap_angle
from graph_covis_pyg.inference import (average_hypotheses, covispose_pairs, pair_covis_matrix, predict_baseline,
                                      predict_group)
from graph_covis_pyg.metrics import pose_errors
from graph_covis_pyg.testing import tiny_model_config
from graph_covis_pyg.models import CoVisPose, CoVisPoseConfig, GraphCoVis, GraphCoVisConfig

TINY = tiny_model_config(num_layers=2)


@pytest.fixture(scope="module")
def models():
    torch.manual_seed(0)
    g = GraphCoVis(GraphCoVisConfig.from_dict(TINY)).eval()
    c = CoVisPose(CoVisPoseConfig.from_dict(TINY)).eval()
    return g, c


def images(n, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.randint(0, 255, (n, 3, 32, 64), dtype=torch.uint8, generator=g)


@pytest.mark.parametrize("n", [2, 3, 5])
def test_batched_hypotheses_equal_separate_runs(models, n):
    model, _ = models
    imgs = images(n)
    pred = predict_group(model, imgs, hypotheses="all")
    for o in range(n):
        order = [o] + [i for i in range(n) if i != o]
        data = Data(img=imgs[order], edge_index=complete_edge_index(n), node_rank=torch.arange(n), num_nodes=n)
        with torch.inference_mode():
            out = model(data)
        poses = vec4_to_pose(out["pose"].double().numpy())
        poses[0] = 0.0
        back = np.empty_like(poses)
        back[order] = poses  # back to input order
        assert np.allclose(pred.hypotheses[o], back, atol=1e-5), o
    assert np.allclose(pred.poses, pred.hypotheses[pred.origin])
    assert np.array_equal(pred.poses[pred.origin], np.zeros(3))


def test_origin_rule_picks_highest_mean_covis(models, monkeypatch):
    model, _ = models
    n = 4
    # Hand-made dense logits: node 2 sees everything, node 0 nothing.
    vis = torch.tensor([0.05, 0.5, 0.95, 0.5])
    orig = model.forward_features

    def fake(psi, edge_index, node_rank):
        out = orig(psi, edge_index, node_rank)
        s, t = edge_index % n
        p = (vis[s] * vis[t]).clamp(1e-4, 1 - 1e-4)
        out["covis_logit"] = torch.logit(p)[:, None].expand_as(out["covis_logit"]).clone()
        return out

    monkeypatch.setattr(model, "forward_features", fake)
    pred = predict_group(model, images(n), hypotheses="all")
    assert pred.origin == 2
    assert np.allclose(pred.covis, pred.covis.T) and np.allclose(np.diag(pred.covis), 1)
    assert pred.covis[2, 3] == pytest.approx(0.95 * 0.5, rel=1e-4)


def _hypotheses_of(world: np.ndarray, noise: float = 0.0, seed: int = 0) -> np.ndarray:
    """``[N, N, 3]``: row ``o`` = ``world [N, 3]`` in panorama ``o``'s frame, plus noise."""
    rng = np.random.default_rng(seed)
    hyp = se2_compose(se2_inverse(world)[:, None], world[None])
    hyp[..., :2] += noise * rng.standard_normal(hyp[..., :2].shape)
    hyp[..., 2] = wrap_angle(hyp[..., 2] + noise * rng.standard_normal(hyp.shape[:2]))
    return hyp


def test_average_of_consistent_hypotheses_is_each_of_them():
    world = np.array([[0.0, 0.0, 3.1], [2.0, 1.0, -3.1], [-1.0, 3.0, 1.0], [0.5, -2.0, -2.0]])
    hyp = _hypotheses_of(world)
    for origin in range(4):
        avg = average_hypotheses(hyp, origin)
        # Yaws near +-pi must average on the circle, not to 0.
        assert np.allclose(avg, hyp[origin], atol=1e-9), origin
        assert np.array_equal(avg[origin], np.zeros(3))


def test_average_of_noisy_hypotheses_beats_the_typical_single_one():
    rng = np.random.default_rng(1)
    single, averaged = [], []
    for trial in range(30):
        world = np.column_stack([rng.uniform(-4, 4, (5, 2)), rng.uniform(-np.pi, np.pi, 5)])
        hyp = _hypotheses_of(world, noise=0.1, seed=trial)
        single.append(np.mean([np.concatenate(pose_errors(h, world)) for h in hyp]))
        averaged.append(np.concatenate(pose_errors(average_hypotheses(hyp, 0), world)).mean())
    assert np.mean(averaged) < 0.7 * np.mean(single)


def test_predict_group_average_origins(models):
    model, _ = models
    imgs = images(4, seed=2)
    sel = predict_group(model, imgs, hypotheses="shared")
    avg = predict_group(model, imgs, origins="average")
    assert avg.origin == sel.origin and np.allclose(avg.hypotheses, sel.hypotheses, atol=1e-6)
    assert np.allclose(avg.poses, average_hypotheses(sel.hypotheses, sel.origin), atol=1e-6)
    assert np.array_equal(avg.poses[avg.origin], np.zeros(3))
    assert not np.allclose(avg.poses, sel.poses, atol=1e-4)  # an untrained model's hypotheses disagree
    with pytest.raises(ValueError, match="origins"):
        predict_group(model, imgs, origins="mean")
    with pytest.raises(ValueError, match="origin"):
        average_hypotheses(sel.hypotheses, 4)


def test_pair_covis_matrix_averages_both_directions():
    ei = complete_edge_index(3)
    logits = torch.zeros(6, 4)
    logits[0] = 10.0  # edge (0, 1) fully visible, (1, 0) at 0.5
    m = pair_covis_matrix(logits, ei, 3)
    assert m[0, 1] == pytest.approx((1.0 + 0.5) / 2, abs=1e-4) and m[0, 1] == m[1, 0]
    assert m[0, 2] == pytest.approx(0.5)


def test_baselines_from_covispose(models):
    _, cp = models
    imgs = images(4, seed=1)
    pairs = covispose_pairs(cp, imgs)
    for method in ("greedy", "pgo"):
        p = predict_baseline(cp, imgs, method, pairs=pairs)
        assert p.poses.shape == (4, 3) and np.array_equal(p.poses[p.origin], np.zeros(3))
    # greedy chains the predicted relative poses: every tree edge is reproduced exactly
    from graph_covis_pyg.posegraph import greedy_spanning_tree

    g = predict_baseline(cp, imgs, "greedy", pairs=pairs)
    _, tree = greedy_spanning_tree(pairs[0], origin=g.origin)
    for a, b in tree:
        assert np.allclose(se2_relative(g.poses[a], g.poses[b]), pairs[0].rel_pose[a, b], atol=1e-9)


def test_bad_groups(models):
    model, _ = models
    with pytest.raises(ValueError, match="at least 2"):
        predict_group(model, images(1))
    with pytest.raises(ValueError, match=r"\[N, 3, H, 2H\]"):
        predict_group(model, torch.zeros(3, 3, 32, 32, dtype=torch.uint8))
