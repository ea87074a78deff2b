"""Tests of pose-graph optimisation (graph_covis_pyg/posegraph/pgo.py)."""
from __future__ import annotations

import gtsam
import numpy as np
import pytest

from graph_covis_pyg.geometry.frames import se2_compose, se2_inverse, se2_relative, wrap_angle
from graph_covis_pyg.posegraph import BETWEEN_SIGMAS, PRIOR_SIGMAS, PairPredictions, greedy_spanning_tree, measurement_edges, pose_graph_optimization
from posegraph_helpers import exact_rel, noisy_predictions, random_world, to_array


# ----------------------------------------------------------------------------
# PGO
# ----------------------------------------------------------------------------
def test_pgo_improves_on_greedy_with_noisy_loops() -> None:
    greedy_err, pgo_err, greedy_yaw, pgo_yaw = [], [], [], []
    for seed in range(10):
        rng = np.random.default_rng(100 + seed)
        world = random_world(5, rng)
        pred = noisy_predictions(world, rng, sigma_t=0.1, sigma_r=0.05)
        truth = se2_relative(world[0], world)
        greedy, _ = greedy_spanning_tree(pred)
        pgo = pose_graph_optimization(pred)
        greedy_err.append(np.linalg.norm(greedy[:, :2] - truth[:, :2], axis=1).mean())
        pgo_err.append(np.linalg.norm(pgo[:, :2] - truth[:, :2], axis=1).mean())
        greedy_yaw.append(np.abs(wrap_angle(greedy[:, 2] - truth[:, 2])).mean())
        pgo_yaw.append(np.abs(wrap_angle(pgo[:, 2] - truth[:, 2])).mean())
    # Measured (seeds 100-109): mean position error greedy 0.162 m, PGO 0.074 m; yaw 2.29° vs 0.89°.
    assert np.mean(pgo_err) < 0.6 * np.mean(greedy_err)
    assert np.mean(pgo_yaw) < 0.8 * np.mean(greedy_yaw)


@pytest.mark.parametrize("origin", [0, 2])
def test_pgo_equals_hand_built_factor_graph(origin: int) -> None:
    # Tree by score: (0,1)=0.9, (1,2)=0.8; the left-out pair is (0,2).
    rng = np.random.default_rng(7)
    world = random_world(3, rng)
    rel = exact_rel(world) + rng.normal(0, 0.2, (3, 3, 3))  # i_T_j != inverse(j_T_i)
    score = np.array([[0, 0.9, 0.2], [0.9, 0, 0.8], [0.2, 0.8, 0]])
    pred = PairPredictions(rel, score)

    # Direction rule by hand: from the node the BFS from the origin reaches first.
    expected_edges = {0: [(0, 1), (1, 2), (0, 2)], 2: [(2, 1), (1, 0), (2, 0)]}[origin]
    assert measurement_edges(pred, origin) == expected_edges

    greedy, _ = greedy_spanning_tree(pred, origin)
    graph = gtsam.NonlinearFactorGraph()
    between = gtsam.noiseModel.Diagonal.Sigmas(np.array([0.3, 0.3, 0.3]))
    for i, j in expected_edges:
        graph.add(gtsam.BetweenFactorPose2(i, j, gtsam.Pose2(*rel[i, j]), between))
    prior = gtsam.noiseModel.Diagonal.Sigmas(np.array([0.2, 0.2, 0.1]))
    graph.add(gtsam.PriorFactorPose2(origin, gtsam.Pose2(0.0, 0.0, 0.0), prior))
    values = gtsam.Values()
    for k in range(3):
        values.insert(k, gtsam.Pose2(*greedy[k]))
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(1000)
    params.setRelativeErrorTol(1e-5)
    ref = to_array(gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize(), 3)
    ref = se2_compose(se2_inverse(ref[origin]), ref)

    pgo = pose_graph_optimization(pred, origin)
    np.testing.assert_allclose(pgo[:, :2], ref[:, :2], atol=1e-6)
    np.testing.assert_allclose(wrap_angle(pgo[:, 2] - ref[:, 2]), 0.0, atol=1e-6)
    assert np.abs(pgo - greedy).max() > 1e-3  # the loop actually moved something
    assert BETWEEN_SIGMAS == (0.3, 0.3, 0.3) and PRIOR_SIGMAS == (0.2, 0.2, 0.1)


def test_pgo_min_score_components_anchor_on_origin_and_lowest_index() -> None:
    # Components after dropping cross pairs (score 0.05): {0, 1, 2} (origin 1) and {3, 4, 5}.
    # Both hold a noisy loop, so the choice of anchor inside each one is observable.
    n, origin = 6, 1
    rng = np.random.default_rng(11)
    world = random_world(n, rng)
    rel = exact_rel(world) + rng.normal(0, 0.2, (n, n, 3))
    score = np.full((n, n), 0.05)
    score[:3, :3] = 0.8
    score[3:, 3:] = 0.8
    pred = PairPredictions(rel, score)

    greedy, _ = greedy_spanning_tree(pred, origin)
    pgo = pose_graph_optimization(pred, origin, min_score=0.1)
    assert np.array_equal(pgo[origin], np.zeros(3))
    # The origin's component is anchored on the origin and the other on its lowest-index
    # node: node 3 keeps its greedy pose relative to the origin (were {0, 1, 2} anchored
    # on node 0, the origin would move and node 3 with it after re-anchoring).
    np.testing.assert_allclose(pgo[3], greedy[3], atol=1e-6)
    assert np.abs(pgo[[0, 2]] - greedy[[0, 2]]).max() > 1e-2
    assert np.abs(pgo[4:] - greedy[4:]).max() > 1e-2
    # Each component is solved on its own pairs only: re-solving one alone gives the same shape.
    sub = PairPredictions(rel[3:, 3:], score[3:, 3:])
    alone = pose_graph_optimization(sub, origin=0)
    np.testing.assert_allclose(se2_relative(pgo[3], pgo[3:]), alone, atol=1e-5)


def test_pgo_accepts_init_in_another_frame() -> None:
    # The output frame is the origin's whatever frame init is in.
    rng = np.random.default_rng(5)
    world = random_world(4, rng)
    pred = noisy_predictions(world, rng, sigma_t=0.05, sigma_r=0.02)
    base = pose_graph_optimization(pred, origin=3)
    shifted_init = se2_compose(np.array([10.0, -4.0, 2.0]), greedy_spanning_tree(pred, origin=3)[0])
    moved = pose_graph_optimization(pred, origin=3, init=shifted_init)
    assert np.array_equal(moved[3], np.zeros(3))
    np.testing.assert_allclose(moved, base, atol=1e-5)
    with pytest.raises(ValueError, match="init"):
        pose_graph_optimization(pred, init=np.zeros((3, 3)))
