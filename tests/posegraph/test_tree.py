"""Tests of the pair predictions and the greedy spanning tree (graph_covis_pyg/posegraph/tree.py)."""
from __future__ import annotations

import numpy as np
import pytest

from graph_covis_pyg.geometry.frames import se2_compose, se2_relative
from graph_covis_pyg.posegraph import PairPredictions, greedy_spanning_tree, measurement_edges, pose_graph_optimization
from graph_covis_pyg.posegraph.tree import chain_poses, spanning_tree, tree_starts
from posegraph_helpers import errors, exact_rel, random_world


# ----------------------------------------------------------------------------
# PairPredictions
# ----------------------------------------------------------------------------
def test_pair_score_is_mean_of_both_directions() -> None:
    score = np.array([[7.0, 0.9, 0.2], [0.1, 7.0, 0.4], [0.6, 0.8, 7.0]])
    pred = PairPredictions(np.zeros((3, 3, 3)), score)
    expected = np.array([[0.0, 0.5, 0.4], [0.5, 0.0, 0.6], [0.4, 0.6, 0.0]])
    np.testing.assert_allclose(pred.pair_score(), expected)


def test_from_pairs_inverts_missing_direction_and_validates() -> None:
    world = random_world(3, np.random.default_rng(0))
    rel = exact_rel(world)
    pairs = {(0, 1): (rel[0, 1], 0.7), (2, 0): (rel[2, 0], 0.6), (1, 2): (rel[1, 2], 0.5)}
    pred = PairPredictions.from_pairs(3, pairs)
    np.testing.assert_allclose(pred.rel_pose[1, 0], rel[1, 0], atol=1e-12)
    np.testing.assert_allclose(pred.rel_pose[0, 2], rel[0, 2], atol=1e-12)
    assert pred.score[1, 0] == 0.7 and pred.score[0, 2] == 0.6
    with pytest.raises(ValueError, match="neither direction"):
        PairPredictions.from_pairs(3, {(0, 1): (rel[0, 1], 0.7), (1, 2): (rel[1, 2], 0.5)})
    with pytest.raises(ValueError, match=r"\[N, N, 3\]"):
        PairPredictions(np.zeros((3, 3, 4)), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="origin"):
        greedy_spanning_tree(pred, origin=3)


# ----------------------------------------------------------------------------
# Exact predictions: both baselines recover the truth in the origin frame
# ----------------------------------------------------------------------------
@pytest.mark.parametrize("n", [3, 4, 5])
@pytest.mark.parametrize("origin", [0, 2])
def test_exact_predictions_recover_truth(n: int, origin: int) -> None:
    rng = np.random.default_rng(10 + n)
    world = random_world(n, rng)
    pred = PairPredictions(exact_rel(world), rng.uniform(0.2, 0.9, (n, n)))
    truth = se2_relative(world[origin], world)  # origin_T_k

    greedy, tree = greedy_spanning_tree(pred, origin)
    assert len(tree) == n - 1 and {c for _, c in tree} == set(range(n)) - {origin}
    pgo = pose_graph_optimization(pred, origin)
    for poses in (greedy, pgo):
        ate, are = errors(poses, truth)
        assert ate < 1e-6 and are < 1e-6
        assert np.array_equal(poses[origin], np.zeros(3))


# ----------------------------------------------------------------------------
# Greedy tree
# ----------------------------------------------------------------------------
def test_greedy_ignores_corrupted_low_covisibility_edge() -> None:
    n = 5
    rng = np.random.default_rng(3)
    world = random_world(n, rng)
    rel = exact_rel(world)
    score = rng.uniform(0.5, 0.9, (n, n))
    rel[1, 3] = (5.0, -3.0, 2.5)  # badly wrong, both directions
    rel[3, 1] = (-2.0, 4.0, -1.0)
    score[1, 3] = score[3, 1] = 0.05
    pred = PairPredictions(rel, score)
    truth = se2_relative(world[0], world)

    greedy, tree = greedy_spanning_tree(pred)
    assert {1, 3} not in [set(e) for e in tree]
    ate, are = errors(greedy, truth)
    assert ate < 1e-6 and are < 1e-6

    # The corruption is real: PGO with every pair is pulled off the truth, and
    # dropping the pair by score restores exact recovery.
    assert errors(pose_graph_optimization(pred), truth)[0] > 0.05
    ate, are = errors(pose_graph_optimization(pred, min_score=0.1), truth)
    assert ate < 1e-6 and are < 1e-6


def test_greedy_takes_highest_scores_and_breaks_ties_by_pair_order() -> None:
    # Symmetric scores: (0,2)=0.9, (1,3)=0.8, (2,3)=0.7, (0,1)=0.6 (would close a loop), rest lower.
    sym = {(0, 1): 0.6, (0, 2): 0.9, (0, 3): 0.1, (1, 2): 0.2, (1, 3): 0.8, (2, 3): 0.7}
    score = np.zeros((4, 4))
    for (i, j), s in sym.items():
        score[i, j] = s + 0.05  # asymmetric, same mean
        score[j, i] = s - 0.05
    pred = PairPredictions(np.zeros((4, 4, 3)), score)
    _, tree = greedy_spanning_tree(pred, origin=1)
    assert tree == [(1, 3), (3, 2), (2, 0)]  # (parent, child) in BFS order from 1

    # All scores equal: Kruskal takes pairs in lexicographic order -> star on node 0.
    flat = PairPredictions(np.zeros((4, 4, 3)), np.full((4, 4), 0.5))
    _, tree = greedy_spanning_tree(flat, origin=2)
    assert tree == [(2, 0), (0, 1), (0, 3)]


def test_greedy_chains_parent_to_child_prediction() -> None:
    # Inconsistent directions: the chain must use rel_pose[parent, child],
    # not inverse(rel_pose[child, parent]).
    rel = np.zeros((3, 3, 3))
    rel[0, 1], rel[1, 0] = (1.0, 0.0, np.pi / 2), (0.0, 0.0, 0.0)
    rel[1, 2], rel[2, 1] = (2.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    score = np.array([[0, 0.9, 0.1], [0.9, 0, 0.8], [0.1, 0.8, 0]])
    poses, tree = greedy_spanning_tree(PairPredictions(rel, score), origin=0)
    assert tree == [(0, 1), (1, 2)]
    # origin_T_2 = (1, 0, pi/2) ∘ (2, 0, 0) = (1, 2, pi/2), by hand.
    np.testing.assert_allclose(poses, [[0, 0, 0], [1, 0, np.pi / 2], [1, 2, np.pi / 2]], atol=1e-12)


# ----------------------------------------------------------------------------
# The one spanning tree
# ----------------------------------------------------------------------------
def test_spanning_tree_breaks_ties_by_edge_order_and_leaves_out_other_components() -> None:
    # 1-2 first; 0-1 and 0-2 tie: networkx lists node 0's pairs in the order they were given.
    assert spanning_tree(4, {(1, 2): 2.0, (0, 1): 1.0, (0, 2): 1.0}, origin=2) == [(2, 1), (1, 0)]
    assert spanning_tree(4, {(1, 2): 2.0, (0, 2): 1.0, (0, 1): 1.0}, origin=2) == [(2, 0), (2, 1)]
    # node 3 is in no pair: not reached; highest weights first
    assert spanning_tree(4, {(0, 1): 0.2, (1, 2): 0.9, (0, 2): 0.5}, origin=0) == [(0, 2), (2, 1)]


def test_chain_poses_compose_along_the_tree_and_mark_what_is_reached() -> None:
    world = random_world(4, np.random.default_rng(11))
    rel = {(i, j): se2_relative(world[i], world[j]) for i in range(4) for j in range(4) if i != j}
    poses, reached = chain_poses(4, 1, [(1, 0), (0, 2)], rel)
    assert reached.tolist() == [True, True, True, False]
    ate, are = errors(poses[:3], se2_relative(world[1], world)[:3])
    assert ate < 1e-9 and are < 1e-9
    np.testing.assert_array_equal(poses[3], 0.0)


def test_tree_starts_route_around_each_tree_edge_in_turn() -> None:
    world = random_world(3, np.random.default_rng(12))
    rel = {(i, j): se2_relative(world[i], world[j]) for i in range(3) for j in range(3) if i != j}
    wrong = dict(rel)
    wrong[(0, 1)] = se2_compose(rel[(0, 1)], np.array([2.0, 0.0, 1.0]))  # the strongest pair is wrong
    wrong[(1, 0)] = np.array([0.0, 0.0, 0.0])  # (never read: the tree goes 0 -> 1)
    starts, reached = tree_starts(3, 0, wrong, {(0, 1): 9.0, (1, 2): 5.0, (0, 2): 4.0})
    assert reached.all() and len(starts) == 3  # the first tree, then one without each of its 2 edges
    truth = se2_relative(world[0], world)
    best = min(errors(s, truth)[0] for s in starts)
    assert best < 1e-9  # the tree without the wrong pair recovers the truth
    assert errors(starts[0], truth)[0] > 1.0
    # a tree edge whose removal disconnects a node gives no alternative
    starts, _ = tree_starts(3, 0, rel, {(0, 1): 1.0, (1, 2): 1.0})
    assert len(starts) == 1


def test_greedy_and_measurement_edges_share_one_tree() -> None:
    rng = np.random.default_rng(13)
    pred = PairPredictions(exact_rel(random_world(5, rng)), rng.uniform(0.2, 0.9, (5, 5)))
    _, tree = greedy_spanning_tree(pred, origin=3)
    assert measurement_edges(pred, origin=3)[: len(tree)] == tree
