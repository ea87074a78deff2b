"""Group graphs: shapes, labels equal to geometry, roll augmentation, datasets and batching."""
from __future__ import annotations


import numpy as np
import pytest
import torch
from torch_geometric.loader import DataLoader

from graph_covis_pyg.data import read_zind_tour
from graph_covis_pyg.data.groups import (
    GroupDataset,
    build_group,
    complete_edge_index,
    reverse_edge_perm,
)
from graph_covis_pyg.geometry import frames
from graph_covis_pyg.geometry.labels import pair_labels
from graph_covis_pyg.testing import zind_sample_root

SAMPLE = zind_sample_root() / "000"
W = 32


def fake_images(n: int, h: int = 16) -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    return [rng.integers(0, 255, size=(3, h, 2 * h), dtype=np.uint8) for _ in range(n)]


@pytest.fixture(scope="module")
def room():
    zind_sample_root(skip=True)
    tour = read_zind_tour(SAMPLE)
    return next(s for s in tour.spaces if s.space_id == "floor_01/complete_room_06")


def test_complete_edge_index_and_reverse():
    ei = complete_edge_index(4)
    assert ei.shape == (2, 12)
    assert not bool((ei[0] == ei[1]).any())
    assert len({tuple(e) for e in ei.T.tolist()}) == 12
    perm, found = reverse_edge_perm(ei)
    assert bool(found.all())
    assert torch.equal(ei[:, perm], ei.flip(0))
    # a sparse set: the reverse of (0, 1) is missing
    sparse = torch.tensor([[0, 1, 2], [1, 2, 1]])
    perm, found = reverse_edge_perm(sparse)
    assert found.tolist() == [False, True, True]
    assert perm[1:].tolist() == [2, 1]


def test_build_group_on_sample(room):
    panos = room.panos[:4]
    data = build_group(room, panos, W, fake_images(4))
    n, e = 4, 12
    assert data.num_nodes == n and data.edge_index.shape == (2, e)
    assert data.img.shape == (n, 3, 16, 32) and data.img.dtype == torch.uint8
    assert data.pose.shape == (n, 4) and data.boundary.shape == (n, W)
    assert data.covis.shape == (e, W) and data.corr.shape == (e, W) and data.score.shape == (e,)
    assert [k for k in data.keys() if "index" in k] == ["edge_index"]
    # origin at the identity; the others are origin_T_i
    assert torch.allclose(data.pose[0], torch.tensor([0.0, 0.0, 1.0, 0.0]))
    rel = frames.se2_relative(panos[0].pose, panos[2].pose)
    assert np.allclose(data.pose[2].numpy(), frames.pose_to_vec4(rel), atol=1e-5)
    for k, (s, t) in enumerate(data.edge_index.T.tolist()):
        lab = pair_labels(room, panos[s], panos[t], W)
        assert np.array_equal(data.covis[k].numpy(), lab.covis.astype(np.float32))
        assert np.allclose(data.corr[k].numpy(), lab.corr, equal_nan=True)
        assert np.allclose(data.boundary[s].numpy(), lab.boundary)
    assert data.score.min() >= 0 and data.score.max() <= 1


def test_roll_shifts_labels_and_yaw(room):
    panos = room.panos[:3]
    imgs = fake_images(3)
    k = 5
    base = build_group(room, panos, W, imgs)
    rolled = build_group(room, panos, W, imgs, rolls=[0, k, 0])
    # node 1's image and labels shift right by k columns (k * 32 / W image pixels)
    assert torch.equal(rolled.img[1], torch.roll(base.img[1], k * 32 // W, dims=-1))
    assert torch.allclose(rolled.boundary[1], torch.roll(base.boundary[1], k))
    e10 = 2  # edge (1, 0) in complete_edge_index order: (0,1), (0,2), (1,0), ...
    assert rolled.edge_index[:, e10].tolist() == [1, 0]
    assert torch.equal(rolled.covis[e10], torch.roll(base.covis[e10], k))
    # node 0's columns seen in node 1: azimuth grows by 2πk/W
    e01 = 0
    vis = base.covis[e01].bool()
    diff = frames.wrap_angle(rolled.corr[e01][vis].double().numpy() - base.corr[e01][vis].double().numpy())
    assert np.allclose(diff, 2 * np.pi * k / W, atol=1e-5)
    # yaw of node 1 in the origin frame drops by 2πk/W, position unchanged
    yaw_b = torch.atan2(base.pose[1, 3], base.pose[1, 2]).item()
    yaw_r = torch.atan2(rolled.pose[1, 3], rolled.pose[1, 2]).item()
    assert np.isclose(frames.wrap_angle(yaw_b - yaw_r), 2 * np.pi * k / W, atol=1e-5)
    assert torch.allclose(base.pose[1, :2], rolled.pose[1, :2], atol=1e-5)


def test_group_dataset_modes_and_batching(room):
    loader = lambda p: fake_images(1)[0]  # noqa: E731
    train = GroupDataset([room], W, loader, group_sizes=(3, 4, 5), mode="train", epoch_size=6, seed=3)
    a = [train[i] for i in range(6)]
    b = [train[i] for i in range(6)]
    assert all(torch.equal(x.pose, y.pose) and x.pano_id == y.pano_id for x, y in zip(a, b))
    train.set_epoch(1)
    c = [train[i] for i in range(6)]
    assert any(x.pano_id != y.pano_id or not torch.equal(x.pose, y.pose) for x, y in zip(a, c))
    assert {x.num_nodes for x in a + c} <= {3, 4, 5}

    ev = GroupDataset([room], W, loader, group_sizes=(3, 4), mode="eval", groups_per_size=5, seed=1)
    ev2 = GroupDataset([room], W, loader, group_sizes=(3, 4), mode="eval", groups_per_size=5, seed=1)
    assert ev.groups == ev2.groups and len(ev) == 10
    assert len(set(ev.groups)) == 10
    batch = next(iter(DataLoader(ev, batch_size=4)))
    assert batch.num_graphs == 4 and batch.img.shape[0] == batch.num_nodes
    # edge_index is offset per graph, node_rank is not
    assert int(batch.edge_index.max()) == batch.num_nodes - 1
    assert batch.node_rank.max() < 4 and batch.node_rank.tolist().count(0) == 4


def test_min_pair_score_filters(room):
    loader = lambda p: fake_images(1)[0]  # noqa: E731
    ds = GroupDataset([room], W, loader, group_sizes=(2,), mode="eval", groups_per_size=500, min_pair_score=0.1)
    assert len(ds) > 0
    for g in ds.groups:
        assert ds.scores[g.space][g.panos[0], g.panos[1]] > 0.1
