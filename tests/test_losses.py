import dataclasses
import math

import numpy as np
import pytest
import torch
from torch_geometric.data import Batch, Data

from graph_covis_pyg.data.groups import complete_edge_index
from graph_covis_pyg.geometry import frames
from graph_covis_pyg.losses import covispose_loss, dense_loss, graph_covis_loss, pair_edges, wrapped_angle_error
from graph_covis_pyg.models.config import LossConfig

DEG = math.pi / 180
WEIGHTS = LossConfig(beta_r=0.1, beta_ac=2.0, beta_b=3.0, beta_cv=5.0, beta_t=7.0, beta_rot=11.0)


def _cs(deg: list[float]) -> torch.Tensor:
    a = torch.tensor(deg, dtype=torch.float64) * DEG
    return torch.stack([torch.cos(a), torch.sin(a)], -1).float()


def _pair(edge_index=None) -> Data:
    """N = 2, W = 2. Edge 0 = (0 -> 1), edge 1 = (1 -> 0)."""
    ei = complete_edge_index(2) if edge_index is None else edge_index
    covis = torch.tensor([[1.0, 0.0], [1.0, 1.0]])[: ei.shape[1]]
    corr = (torch.tensor([[179.0, float("nan")], [10.0, -90.0]]) * DEG)[: ei.shape[1]]
    return Data(
        edge_index=ei, node_rank=torch.arange(2), num_nodes=2,
        pose=torch.tensor([[0.0, 0.0, 1.0, 0.0], [1.0, 0.0, 1.0, 0.0]]),
        boundary=torch.tensor([[-0.5, -0.6], [-0.7, -0.8]]), covis=covis, corr=corr,
    )


def _pair_pred() -> dict:
    return {
        "pose": torch.tensor([[0.0, 0.0, 1.0, 0.0], [2.0, 0.0, 1.0, 0.0]]),
        "boundary": torch.full((2, 4), -0.6),
        # edge 0: -179 vs 179 (2°), masked, 20 vs 10 (10°), 100 vs -90 (170° after wrapping)
        # edge 1: 10 vs 10 (0°), -85 vs -90 (5°), 179 vs 179 (0°), masked
        "corr": torch.stack([_cs([-179.0, 33.0, 20.0, 100.0]), _cs([10.0, -85.0, 179.0, -40.0])]),
        "covis_logit": torch.tensor([[2.0, -1.0, 0.5, 0.0], [-3.0, 1.0, 0.0, 4.0]]),
    }


def _bce(logit: float, y: float) -> float:
    p = 1 / (1 + math.exp(-logit))
    return -(y * math.log(p) + (1 - y) * math.log(1 - p))


def test_wrapped_angle_error_across_seam():
    err = wrapped_angle_error(_cs([-179.0]), torch.tensor([179.0 * DEG]))
    assert err.item() == pytest.approx(2 * DEG, abs=1e-5)
    err = wrapped_angle_error(3 * _cs([-90.0]), torch.tensor([80.0 * DEG]))  # scale-free, 170°
    assert err.item() == pytest.approx(170 * DEG, abs=1e-5)


def test_dense_terms_hand_computed():
    data, pred = _pair(), _pair_pred()
    parts = dense_loss(pred, data, torch.arange(2), WEIGHTS)
    assert parts["ac"].item() == pytest.approx((2 + 10 + 170 + 0 + 5 + 0) * DEG / 6, abs=1e-5)
    assert parts["b"].item() == pytest.approx((0.1 + 0 + 0.1 + 0.2 + 0.1 + 0.2 + 0.1 + 0) / 8, abs=1e-6)
    labels = [1, 0, 1, 1, 1, 1, 1, 0]
    logits = pred["covis_logit"].flatten().tolist()
    cv = sum(_bce(l, y) for l, y in zip(logits, labels)) / 8
    assert parts["cv"].item() == pytest.approx(cv, abs=1e-5)
    assert parts["edge"].item() == pytest.approx(2 * parts["ac"].item() + 3 * parts["b"].item() + 5 * cv, abs=1e-5)


def test_masked_columns_contribute_nothing():
    data, pred = _pair(), _pair_pred()
    base = dense_loss(pred, data, torch.arange(2), WEIGHTS)["ac"]
    pred["corr"][0, 1] = _cs([-120.0])[0]  # not co-visible (label NaN)
    pred["corr"][1, 3] = _cs([64.0])[0]  # second half of edge 1 = edge 0's column 1
    assert dense_loss(pred, data, torch.arange(2), WEIGHTS)["ac"].item() == pytest.approx(base.item(), abs=1e-7)


def test_missing_reverse_edge_masks_second_half():
    data = _pair(edge_index=torch.tensor([[0], [1]]))
    pred = {k: v[:1] for k, v in _pair_pred().items() if k != "pose"}
    parts = dense_loss(pred, data, torch.arange(1), WEIGHTS)
    assert parts["ac"].item() == pytest.approx(2 * DEG, abs=1e-5)  # only column 0 of the first half
    logits = pred["covis_logit"][0, :2].tolist()
    assert parts["cv"].item() == pytest.approx((_bce(logits[0], 1) + _bce(logits[1], 0)) / 2, abs=1e-5)
    # Boundary labels are per node, so all four tokens still count.
    assert parts["b"].item() == pytest.approx((0.1 + 0 + 0.1 + 0.2) / 4, abs=1e-6)


def test_node_terms_hand_computed():
    data, pred = _pair(), _pair_pred()
    total, parts = graph_covis_loss(pred, data, WEIGHTS)
    # Node 1: t error (1, 0) -> 1. Relative: 0_T_1 (2,0) vs (1,0) -> 1; 1_T_0 (-2,0) vs (-1,0) -> 1.
    assert parts["ng"].item() == pytest.approx(1.0)
    assert parts["nr"].item() == pytest.approx(2.0)
    assert parts["node"].item() == pytest.approx(1.2)
    assert total.item() == pytest.approx(1.2 + parts["edge"].item(), abs=1e-6)


def test_origin_excluded_from_global_term():
    data, pred = _pair(), _pair_pred()
    _, before = graph_covis_loss(pred, data, WEIGHTS)
    pred["pose"][0] = torch.tensor([0.3, -0.2, 0.0, 1.0])
    _, after = graph_covis_loss(pred, data, WEIGHTS)
    assert after["ng"].item() == pytest.approx(before["ng"].item())
    assert after["nr"].item() != pytest.approx(before["nr"].item())


def _random_group(n: int, seed: int) -> tuple[Data, dict]:
    rng = np.random.default_rng(seed)
    w = 3
    world = np.concatenate([rng.uniform(-3, 3, (n, 2)), rng.uniform(-np.pi, np.pi, (n, 1))], 1)
    ei = complete_edge_index(n)
    e = ei.shape[1]
    covis = (rng.random((e, w)) < 0.5).astype(np.float32)
    data = Data(
        edge_index=ei, node_rank=torch.arange(n), num_nodes=n,
        pose=torch.from_numpy(frames.pose_to_vec4(frames.se2_relative(world[:1], world))).float(),
        boundary=torch.from_numpy(rng.uniform(-1.2, -0.2, (n, w))).float(),
        covis=torch.from_numpy(covis),
        corr=torch.from_numpy(np.where(covis > 0, rng.uniform(-3, 3, (e, w)), np.nan).astype(np.float32)),
    )
    pred = {
        "pose": torch.from_numpy(rng.normal(size=(n, 4))).float(),
        "boundary": torch.from_numpy(rng.uniform(-1.5, 0, (e, 2 * w))).float(),
        "corr": torch.from_numpy(rng.normal(size=(e, 2 * w, 2))).float(),
        "covis_logit": torch.from_numpy(rng.normal(size=(e, 2 * w))).float(),
    }
    return data, pred


def test_relative_term_matches_numpy_reference():
    data, pred = _random_group(4, 0)
    _, parts = graph_covis_loss(pred, data, WEIGHTS)
    p = pred["pose"].double().numpy()
    hat = np.concatenate([p[:, :2], np.arctan2(p[:, 3:], p[:, 2:3])], 1)  # normalised rotation
    true = frames.vec4_to_pose(data.pose.double().numpy())
    nr = sum(
        np.sum((frames.pose_to_vec4(frames.se2_relative(hat[i], hat[j]))
                - frames.pose_to_vec4(frames.se2_relative(true[i], true[j]))) ** 2)
        for i in range(4) for j in range(4) if i != j
    )
    ng = np.sum((p[1:] - data.pose.double().numpy()[1:]) ** 2)
    assert parts["nr"].item() == pytest.approx(nr, rel=1e-5)
    assert parts["ng"].item() == pytest.approx(ng, rel=1e-5)
    ng_t = np.sum((p[1:, :2] - data.pose.double().numpy()[1:, :2]) ** 2)
    assert parts["ng_t"].item() == pytest.approx(ng_t, rel=1e-5)
    assert parts["ng_rot"].item() == pytest.approx(ng - ng_t, rel=1e-5)
    nr_t = sum(
        np.sum((frames.se2_relative(hat[i], hat[j])[:2] - frames.se2_relative(true[i], true[j])[:2]) ** 2)
        for i in range(4) for j in range(4) if i != j
    )
    assert parts["nr_t"].item() == pytest.approx(nr_t, rel=1e-5)
    assert parts["nr_rot"].item() == pytest.approx(nr - nr_t, rel=1e-5)
    # β_nt weighs only the translation halves
    _, w = graph_covis_loss(pred, data, dataclasses.replace(WEIGHTS, beta_nt=0.25))
    assert w["ng"].item() == pytest.approx(0.25 * ng_t + (ng - ng_t), rel=1e-5)
    assert w["nr"].item() == pytest.approx(0.25 * nr_t + (nr - nr_t), rel=1e-5)
    assert w["ng_t"].item() == pytest.approx(ng_t, rel=1e-5)


def test_batch_loss_is_the_mean_of_group_losses():
    # Every term, dense ones included: what makes a batch split over DDP processes give the
    # gradient of the whole batch.
    (d1, p1), (d2, p2) = _random_group(3, 1), _random_group(5, 2)
    batch = Batch.from_data_list([d1, d2])
    pred = {k: torch.cat([p1[k], p2[k]]) for k in p1}
    total, parts = graph_covis_loss(pred, batch, WEIGHTS)
    ta, a = graph_covis_loss(p1, d1, WEIGHTS)
    tb, b = graph_covis_loss(p2, d2, WEIGHTS)
    for k in ("ac", "b", "cv", "edge"):
        assert parts[k].item() == pytest.approx((a[k].item() + b[k].item()) / 2, rel=1e-5), k
    assert total.item() == pytest.approx((ta.item() + tb.item()) / 2, rel=1e-5)


def test_batch_averages_node_terms_over_groups():
    (d1, p1), (d2, p2) = _random_group(3, 1), _random_group(5, 2)
    batch = Batch.from_data_list([d1, d2])
    pred = {k: torch.cat([p1[k], p2[k]]) for k in p1}
    _, parts = graph_covis_loss(pred, batch, WEIGHTS)
    _, a = graph_covis_loss(p1, d1, WEIGHTS)
    _, b = graph_covis_loss(p2, d2, WEIGHTS)
    for k in ("ng", "nr"):
        assert parts[k].item() == pytest.approx((a[k].item() + b[k].item()) / 2, rel=1e-5)


def test_gradients_finite_despite_nan_labels():
    data, pred = _random_group(3, 3)
    for v in pred.values():
        v.requires_grad_()
    total, _ = graph_covis_loss(pred, data, WEIGHTS)
    total.backward()
    for k, v in pred.items():
        assert torch.isfinite(v.grad).all(), k


def test_covispose_loss_hand_computed():
    data, pred = _pair(), _pair_pred()
    batch = Batch.from_data_list([data, data])
    e01, e10 = pair_edges(batch)
    assert e01.tolist() == [0, 2] and e10.tolist() == [1, 3]
    cp_pred = {
        "pose": torch.tensor([[1.0, 2.0, 0.0, 1.0], [1.0, 0.0, 1.0, 0.0]]),  # truth (1, 0, 1, 0)
        **{k: torch.stack([pred[k][0], pred[k][0]]) for k in ("boundary", "corr", "covis_logit")},
    }
    total, parts = covispose_loss(cp_pred, batch, WEIGHTS)
    assert parts["t"].item() == pytest.approx(4.0 / 2)
    assert parts["rot"].item() == pytest.approx(2.0 / 2)
    dense = dense_loss({k: v[:1] for k, v in pred.items()}, data, torch.arange(1), WEIGHTS)
    assert parts["ac"].item() == pytest.approx(dense["ac"].item(), abs=1e-6)
    assert total.item() == pytest.approx(7 * 2.0 + 11 * 1.0 + dense["edge"].item(), abs=1e-5)


def test_prediction_shape_mismatch_raises():
    data, pred = _pair(), _pair_pred()
    pred["covis_logit"] = pred["covis_logit"][:1]
    with pytest.raises(ValueError, match=r"pred\['covis_logit'\]: expected shape \[K=2, T=4\]"):
        graph_covis_loss(pred, data, WEIGHTS)


def test_match_nll_prefers_the_labelled_column():
    from graph_covis_pyg.geometry.frames import column_azimuths
    from graph_covis_pyg.losses import match_nll

    w, d, shift = 8, 16, 3
    az = torch.from_numpy(column_azimuths(w)).float()
    basis = torch.eye(d)[:w] * 10.0
    a = basis  # a's column u
    b = basis[(torch.arange(w) - shift) % w]  # b's column v looks like a's column v - shift
    tokens = torch.cat([a, b])[None]  # [1, 2W, D]
    right = torch.cat([az[(torch.arange(w) + shift) % w], az[(torch.arange(w) - shift) % w]])[None]
    wrong = torch.cat([az[(torch.arange(w) + shift + 1) % w], az[(torch.arange(w) - shift - 1) % w]])[None]
    good, bad = match_nll(tokens, right), match_nll(tokens, wrong)
    assert good.shape == (1, 2 * w)
    assert good.max() < 0.1 and bad.min() > 3.0
    # the weight switches the term on in dense_loss, and only then
    data, pred = _pair(), _pair_pred()
    pred["tokens"] = torch.randn(2, 4, 6)
    off = dense_loss(pred, data, torch.arange(2), WEIGHTS)
    on = dense_loss(pred, data, torch.arange(2), LossConfig(**{**WEIGHTS.to_dict(), "beta_match": 2.0}))
    assert "match" not in off and on["edge"].item() == pytest.approx(off["edge"].item() + 2.0 * on["match"].item(), rel=1e-5)
