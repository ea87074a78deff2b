"""Tests of the greedy spanning-tree and PGO baselines (graph_covis_pyg/baselines.py)."""
from __future__ import annotations

import gtsam
import numpy as np
import pytest

from graph_covis_pyg.baselines import (
    BETWEEN_SIGMAS,
    PRIOR_SIGMAS,
    PairPredictions,
    greedy_spanning_tree,
    measurement_edges,
    pose_graph_optimization,
)
from graph_covis_pyg.geometry.frames import se2_compose, se2_inverse, se2_relative, wrap_angle


# ----------------------------------------------------------------------------
# Helpers
# ----------------------------------------------------------------------------
def random_world(n: int, rng: np.random.Generator) -> np.ndarray:
    """Random world_T_k [N, 3] in a 8 m x 8 m room."""
    return np.column_stack([rng.uniform(-4, 4, (n, 2)), rng.uniform(-np.pi, np.pi, n)])


def exact_rel(world: np.ndarray) -> np.ndarray:
    """True i_T_j [N, N, 3]."""
    return se2_relative(world[:, None], world[None, :])


def errors(poses: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """(max position error m, max |yaw error| rad) in the common frame (no alignment)."""
    ate = np.linalg.norm(poses[:, :2] - truth[:, :2], axis=1).max()
    are = np.abs(wrap_angle(poses[:, 2] - truth[:, 2])).max()
    return float(ate), float(are)


def noisy_predictions(
    world: np.ndarray, rng: np.random.Generator, sigma_t: float, sigma_r: float
) -> PairPredictions:
    """Both directions perturbed independently (so i_T_j != inverse(j_T_i)), scores in [0.3, 0.9]."""
    n = len(world)
    noise = np.concatenate([rng.normal(0, sigma_t, (n, n, 2)), rng.normal(0, sigma_r, (n, n, 1))], -1)
    return PairPredictions(exact_rel(world) + noise, rng.uniform(0.3, 0.9, (n, n)))


def to_array(values: gtsam.Values, n: int) -> np.ndarray:
    poses = [values.atPose2(k) for k in range(n)]
    return np.array([[p.x(), p.y(), p.theta()] for p in poses])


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


# ----------------------------------------------------------------------------
# Matches + PGO and Hybrid (match factors)
# ----------------------------------------------------------------------------
from graph_covis_pyg.baselines import (  # noqa: E402
    MATCH_MIN_INLIERS,
    MatchEdge,
    hybrid_pose_graph,
    match_covariance,
    match_pose_graph,
)


def match_edge(world: np.ndarray, i: int, j: int, inliers: int = 100, length: bool = True,
               yaw_err: float = 0.0, dir_err: float = 0.0) -> MatchEdge:
    """The true i_T_j as a MatchEdge (optionally with errors on yaw and direction angle, rad)."""
    rel = se2_relative(world[i], world[j])
    phi = np.arctan2(rel[1], rel[0]) + dir_err
    return MatchEdge(i, j, float(wrap_angle(rel[2] + yaw_err)), np.array([np.cos(phi), np.sin(phi)]), inliers,
                     np.radians(0.3), np.radians(0.5), float(np.linalg.norm(rel[:2])) if length else None)


def in_frame(world: np.ndarray, origin: int) -> np.ndarray:
    return se2_compose(se2_inverse(world[origin]), world)


def test_match_edge_reversed_is_the_inverse_pose() -> None:
    world = random_world(2, np.random.default_rng(3))
    e = match_edge(world, 0, 1)
    back = e.reversed()
    assert (back.i, back.j) == (1, 0)
    np.testing.assert_allclose(back.pose(e.length), se2_relative(world[1], world[0]), atol=1e-12)


def test_match_covariance_is_anisotropic_in_the_measured_frame() -> None:
    # j at 3 m along i's +x, j rotated by 90°: in j's frame the baseline runs along -y.
    e = MatchEdge(0, 1, np.pi / 2, np.array([1.0, 0.0]), 50, np.radians(2.0), np.radians(2.0))
    cov = match_covariance(e, 3.0, 0.4)
    along = np.array([0.0, -1.0])  # R(-yaw) @ direction
    across = np.array([1.0, 0.0])
    assert along @ cov[:2, :2] @ along == pytest.approx(0.4**2)
    assert across @ cov[:2, :2] @ across == pytest.approx((3.0 * np.radians(2.0)) ** 2)
    assert cov[2, 2] == pytest.approx(np.radians(2.0) ** 2)
    # the floors apply to overconfident solver stds
    tight = MatchEdge(0, 1, 0.0, np.array([1.0, 0.0]), 50, 1e-6, 1e-6)
    assert match_covariance(tight, 3.0, 0.4)[2, 2] > 1e-6


@pytest.mark.parametrize("with_length", [True, False])
def test_match_pose_graph_recovers_exact_poses(with_length: bool) -> None:
    world = random_world(4, np.random.default_rng(0))
    edges = [match_edge(world, i, j, 30 + 10 * i + j, length=with_length) for i in range(4) for j in range(i + 1, 4)]
    poses, info = match_pose_graph(4, edges)
    assert info["connected"] == [True] * 4 and len(info["factors"]) == 6
    truth = in_frame(world, info["origin"])
    ate, are = errors(poses, truth)
    assert are < 1e-3
    if with_length:
        assert ate < 1e-3
    else:  # directions fix the shape, the scale is the unknown-length default: compare up to scale
        s = np.linalg.norm(truth[:, :2]) / np.linalg.norm(poses[:, :2])
        assert np.abs(poses[:, :2] * s - truth[:, :2]).max() < 0.05


def test_match_pose_graph_origin_is_the_best_supported_panorama() -> None:
    world = random_world(3, np.random.default_rng(1))
    edges = [match_edge(world, 0, 1, 30), match_edge(world, 1, 2, 40), match_edge(world, 0, 2, 26)]
    _, info = match_pose_graph(3, edges)
    assert info["origin"] == 1  # 70 inliers against 56 and 66


def test_match_pose_graph_outlier_pair_is_outweighed() -> None:
    world = random_world(5, np.random.default_rng(2))
    edges = [match_edge(world, i, j) for i in range(5) for j in range(i + 1, 5)]
    edges[3] = match_edge(world, edges[3].i, edges[3].j, yaw_err=np.radians(60), dir_err=np.radians(90))
    poses, info = match_pose_graph(5, edges, origin=0)
    ate, are = errors(poses, in_frame(world, 0))
    assert ate < 0.05 and are < np.radians(1.0)


def test_match_pose_graph_weak_pairs_give_no_factor_and_unconnected_fall_back_to_origin() -> None:
    world = random_world(4, np.random.default_rng(4))
    edges = [match_edge(world, 0, 1), match_edge(world, 1, 2), match_edge(world, 2, 3, MATCH_MIN_INLIERS - 1)]
    poses, info = match_pose_graph(4, edges, origin=0)
    assert info["factors"] == [[0, 1], [1, 2]]
    assert info["connected"] == [True, True, True, False]
    np.testing.assert_array_equal(poses[3], 0.0)
    ate, _ = errors(poses[:3], in_frame(world, 0)[:3])
    assert ate < 1e-3
    # no factor at all: every panorama at the origin
    poses, info = match_pose_graph(4, edges[2:], origin=2)
    assert info["connected"] == [False, False, True, False]
    np.testing.assert_array_equal(poses, 0.0)


def test_hybrid_without_enough_inliers_is_graphcovis_unchanged() -> None:
    world = random_world(3, np.random.default_rng(5))
    gc = in_frame(world, 0) + np.array([0.2, -0.1, 0.05])
    gc[0] = 0.0
    weak = [match_edge(world, 0, 1, MATCH_MIN_INLIERS - 1)]
    poses, info = hybrid_pose_graph(gc, np.full((3, 3), 0.8), 0, weak)
    np.testing.assert_array_equal(poses, gc)
    assert info["contributed"] is False and info["factors"] == []


def test_hybrid_matches_correct_a_wrong_prediction() -> None:
    world = random_world(4, np.random.default_rng(6))
    truth = in_frame(world, 0)
    gc = truth.copy()
    gc[2] = se2_compose(gc[2], np.array([1.0, -0.8, np.radians(40)]))  # one badly placed panorama
    edges = [match_edge(world, i, j, length=False) for i in range(4) for j in range(i + 1, 4)]
    covis = np.full((4, 4), 0.8)
    covis[2, :] = covis[:, 2] = 0.2  # a wrong prediction tends to come with low co-visibility
    poses, info = hybrid_pose_graph(gc, covis, 0, edges)
    assert info["contributed"] is True
    ate, are = errors(poses, truth)
    # the yaw is the matches'; the position moves most of the way (lengths still come from Graph-CoVis)
    assert are < np.radians(2.0)
    assert ate < np.linalg.norm(gc[2, :2] - truth[2, :2]) / 3


def test_hybrid_a_wrong_match_cannot_drag_a_good_prediction() -> None:
    world = random_world(4, np.random.default_rng(7))
    truth = in_frame(world, 0)
    bad = match_edge(world, 1, 3, 200, yaw_err=np.radians(70), dir_err=np.radians(120))
    good = [match_edge(world, 0, 1, 40), match_edge(world, 2, 3, 40)]
    poses, info = hybrid_pose_graph(truth, np.full((4, 4), 0.9), 0, [bad, *good])
    ate, are = errors(poses, truth)
    assert ate < 0.1 and are < np.radians(2.0)


def test_hybrid_validates_inputs() -> None:
    with pytest.raises(ValueError, match="covis"):
        hybrid_pose_graph(np.zeros((3, 3)), np.zeros((2, 2)), 0, [])
    with pytest.raises(ValueError, match="distinct"):
        hybrid_pose_graph(np.zeros((3, 3)), np.zeros((3, 3)), 0, [MatchEdge(1, 1, 0.0, np.array([1.0, 0]), 99, 0.1, 0.1)])


def test_inference_wrappers_of_the_match_methods() -> None:
    from graph_covis_pyg.inference import GroupPrediction, match_score_matrix, predict_hybrid, predict_matches

    world = random_world(3, np.random.default_rng(8))
    edges = [match_edge(world, 0, 1, 75), match_edge(world, 1, 2, MATCH_MIN_INLIERS - 5)]
    score = match_score_matrix(3, edges)
    np.testing.assert_allclose(score, score.T)
    assert score[0, 1] == pytest.approx(75 / (75 + MATCH_MIN_INLIERS)) and score[0, 2] == 0 and score[1, 1] == 1
    pred = predict_matches(3, edges, width=16)
    assert pred.method == "matches" and pred.boundary.shape == (3, 16)
    assert pred.matching["contributed"] and pred.matching["connected"] == [True, True, False]
    gc = GroupPrediction(in_frame(world, 0), 0, np.full((3, 3), 0.5), np.zeros((3, 16)))
    hyb = predict_hybrid(gc, edges[1:])  # below the threshold: Graph-CoVis unchanged
    assert hyb.method == "hybrid" and not hyb.matching["contributed"]
    np.testing.assert_array_equal(hyb.poses, gc.poses)
    assert hyb.origin == gc.origin and hyb.covis is gc.covis
