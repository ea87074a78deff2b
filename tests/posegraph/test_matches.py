"""Tests of Matches + PGO and the Hybrid (graph_covis_pyg/posegraph/matches.py)."""
from __future__ import annotations

import numpy as np
import pytest

from graph_covis_pyg.geometry.frames import se2_compose, se2_relative
from graph_covis_pyg.posegraph import MatchEdge, MatchGraphParams, hybrid_pose_graph, match_covariance, match_pose_graph
from posegraph_helpers import errors, in_frame, match_edge, random_world

MATCH_MIN_INLIERS = MatchGraphParams().min_inliers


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
    assert info.connected == [True] * 4 and len(info.factors) == 6
    truth = in_frame(world, info.origin)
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
    assert info.origin == 1  # 70 inliers against 56 and 66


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
    assert info.factors == [(0, 1), (1, 2)]
    assert info.connected == [True, True, True, False]
    np.testing.assert_array_equal(poses[3], 0.0)
    ate, _ = errors(poses[:3], in_frame(world, 0)[:3])
    assert ate < 1e-3
    # no factor at all: every panorama at the origin
    poses, info = match_pose_graph(4, edges[2:], origin=2)
    assert info.connected == [False, False, True, False]
    np.testing.assert_array_equal(poses, 0.0)


def test_hybrid_without_enough_inliers_is_graphcovis_unchanged() -> None:
    world = random_world(3, np.random.default_rng(5))
    gc = in_frame(world, 0) + np.array([0.2, -0.1, 0.05])
    gc[0] = 0.0
    weak = [match_edge(world, 0, 1, MATCH_MIN_INLIERS - 1)]
    poses, info = hybrid_pose_graph(gc, np.full((3, 3), 0.8), 0, weak)
    np.testing.assert_array_equal(poses, gc)
    assert info.contributed is False and info.factors == []


def test_hybrid_matches_correct_a_wrong_prediction() -> None:
    world = random_world(4, np.random.default_rng(6))
    truth = in_frame(world, 0)
    gc = truth.copy()
    gc[2] = se2_compose(gc[2], np.array([1.0, -0.8, np.radians(40)]))  # one badly placed panorama
    edges = [match_edge(world, i, j, length=False) for i in range(4) for j in range(i + 1, 4)]
    covis = np.full((4, 4), 0.8)
    covis[2, :] = covis[:, 2] = 0.2  # a wrong prediction tends to come with low co-visibility
    poses, info = hybrid_pose_graph(gc, covis, 0, edges)
    assert info.contributed is True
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
    assert pred.matching.contributed and pred.matching.connected == [True, True, False]
    gc = GroupPrediction(in_frame(world, 0), 0, np.full((3, 3), 0.5), np.zeros((3, 16)))
    hyb = predict_hybrid(gc, edges[1:])  # below the threshold: Graph-CoVis unchanged
    assert hyb.method == "hybrid" and not hyb.matching.contributed
    np.testing.assert_array_equal(hyb.poses, gc.poses)
    assert hyb.origin == gc.origin and hyb.covis is gc.covis


def test_params_are_frozen_validated_and_override_the_threshold() -> None:
    import dataclasses

    params = MatchGraphParams()
    with pytest.raises(dataclasses.FrozenInstanceError):
        params.min_inliers = 3  # type: ignore[misc]
    with pytest.raises(ValueError, match="hybrid_kernel_type"):
        MatchGraphParams(hybrid_kernel_type="l2")
    world = random_world(3, np.random.default_rng(9))
    edges = [match_edge(world, 0, 1, 30), match_edge(world, 1, 2, 30)]
    assert match_pose_graph(3, edges)[1].factors == [(0, 1), (1, 2)]
    strict = params.replace(min_inliers=31)
    _, info = match_pose_graph(3, edges, params=strict)
    assert info.factors == [] and not info.contributed
    _, info = hybrid_pose_graph(in_frame(world, 0), np.full((3, 3), 0.8), 0, edges, params=strict)
    assert not info.contributed
    # the sigma floors come from the params too
    tight = MatchEdge(0, 1, 0.0, np.array([1.0, 0.0]), 50, 1e-6, 1e-6)
    loose = params.replace(min_yaw_sigma=0.5)
    assert match_covariance(tight, 3.0, 0.4, loose)[2, 2] == pytest.approx(0.25)


def test_info_records_have_the_benchmark_fields() -> None:
    from graph_covis_pyg.posegraph import HybridInfo, MatchGraphInfo

    m = MatchGraphInfo(0, [True, False], [(0, 1)])
    assert m.contributed and m.to_dict() == {"connected": [True, False], "match_factors": [[0, 1]]}
    h = HybridInfo(False, [], "graphcovis")
    assert h.connected is None
    assert h.to_dict() == {"matching_contributed": False, "match_factors": [], "hybrid_start": "graphcovis"}
