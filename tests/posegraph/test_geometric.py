"""Tests of the geometric group solver (graph_covis_pyg/posegraph/geometric.py): rotations from
Manhattan yaws and matches, translations from matches under them, the model where they say nothing."""
from __future__ import annotations

import math

import numpy as np
import pytest

from graph_covis_pyg.geometry.floor_lines import select_floor_lines
from graph_covis_pyg.geometry.frames import se2_apply, se2_inverse, wrap_angle
from graph_covis_pyg.geometry.manhattan import ManhattanYaw, wrap_mod90
from graph_covis_pyg.matching.match import PairMatches
from graph_covis_pyg.metrics import pose_errors, relative_rotation_errors
from graph_covis_pyg.posegraph.geometric import (GeometricParams, PairEvidence, choose_rotations,
                                                 geometric_pose_graph, model_agreement, pair_evidence,
                                                 trusted_panoramas)
from graph_covis_pyg.posegraph.snap import snap_poses
from graph_covis_pyg.testing import floor_line_segments
from posegraph_helpers import in_frame

HEIGHT = 1.5
# Four panoramas of a 7 m x 6 m room whose walls run along the world axes.
ROOM = np.array([[-1.5, -1.0], [5.5, -1.0], [5.5, 5.0], [-1.5, 5.0]])
WORLD = np.array([[0.0, 0.0, 0.3], [2.5, 0.8, -1.2], [1.0, 2.6, 2.4], [3.6, 2.9, 0.9]])


def scene_points(rng: np.random.Generator, floor: bool = True) -> np.ndarray:
    """Wall points, then floor points (metres, floor at z = 0); without ``floor``, only wall points
    above the camera (none that could be read as floor points)."""
    wall = rng.integers(0, 4, 600)
    x, y = rng.uniform(-1.5, 5.5, 600), rng.uniform(-1.0, 5.0, 600)
    x = np.where(wall == 2, -1.5, np.where(wall == 3, 5.5, x))
    y = np.where(wall == 0, -1.0, np.where(wall == 1, 5.0, y))
    walls = np.column_stack([x, y, rng.uniform(0.0 if floor else HEIGHT + 0.1, 2.6, 600)])
    if not floor:
        return walls
    floor_pts = np.column_stack([rng.uniform(-1.5, 5.5, 200), rng.uniform(-1.0, 5.0, 200), np.zeros(200)])
    return np.concatenate([walls, floor_pts])


def bearings(pose: np.ndarray, pts: np.ndarray, rng: np.random.Generator, noise_deg: float = 0.1) -> np.ndarray:
    local = se2_apply(se2_inverse(pose), pts[:, :2])
    v = np.column_stack([local, pts[:, 2] - HEIGHT]) + rng.normal(0, math.radians(noise_deg), (len(pts), 3)) \
        * np.linalg.norm(np.column_stack([local, pts[:, 2] - HEIGHT]), axis=1, keepdims=True)
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def group_matches(world: np.ndarray, rng: np.random.Generator, outliers: float = 0.3,
                  pairs: list[tuple[int, int]] | None = None, floor: bool = True) -> dict[tuple[int, int], PairMatches]:
    n = len(world)
    pts = scene_points(rng, floor)
    out = {}
    for i, j in pairs or [(i, j) for i in range(n) for j in range(i + 1, n)]:
        f_i, f_j = bearings(world[i], pts, rng), bearings(world[j], pts, rng)
        bad = rng.random(len(pts)) < outliers
        f_j[bad] = f_j[rng.permutation(np.flatnonzero(bad))]
        m = len(pts)
        out[(i, j)] = PairMatches(i, j, f_i, f_j, np.ones(m), np.zeros((m, 2)), np.zeros((m, 2)))
    return out


def manhattan_of(world: np.ndarray, rng: np.random.Generator, noise_deg: float = 0.2,
                 floor_lines: bool = False) -> list[ManhattanYaw]:
    """Each panorama's yaw modulo 90°, the walls along the world axes; with ``floor_lines``, the
    room's floor-wall edges as its floor lines."""
    yaws = wrap_mod90(world[:, 2] + np.radians(rng.normal(0, noise_deg, len(world))))
    lines = [select_floor_lines(*floor_line_segments(w, ROOM, HEIGHT), float(y)) if floor_lines else None
             for w, y in zip(world, yaws)]
    return [ManhattanYaw(float(y), 0.8, 0.1, float("nan"), 300.0, 80, True, fl) for y, fl in zip(yaws, lines)]


def model_poses(world: np.ndarray, rng: np.random.Generator, yaw_deg: float, xy_m: float) -> np.ndarray:
    noisy = world + np.column_stack([rng.normal(0, xy_m, (len(world), 2)), np.radians(rng.normal(0, yaw_deg, len(world)))])
    return in_frame(noisy, 0)


def test_pair_evidence_prefers_the_true_hypothesis() -> None:
    rng = np.random.default_rng(0)
    mh = manhattan_of(WORLD, rng)
    m = group_matches(WORLD[:2], rng)[(0, 1)]
    ev = pair_evidence(m, mh[0].yaw, mh[1].yaw, HEIGHT, HEIGHT)
    true_rel = wrap_angle(WORLD[1, 2] - WORLD[0, 2])
    k = int(np.argmax(ev.inliers))
    assert abs(wrap_angle(ev.yaw(k) - true_rel)) < math.radians(1.0)
    assert ev.margin(k) > 100
    assert abs(ev.lengths[k] / np.linalg.norm(WORLD[1, :2] - WORLD[0, :2]) - 1) < 0.05


def test_floor_matches_near_the_cameras_fit_the_direction_but_do_not_vote() -> None:
    """Repeated floor texture near both cameras matched as if panorama 1 were turned by 90°: those
    inliers outnumber the true wall matches, but only matches near the horizon vote."""
    rng = np.random.default_rng(3)
    mh = manhattan_of(WORLD, rng)
    walls = scene_points(rng, floor=False)[:15]                      # above the cameras, |el| < 40°
    mid = 0.5 * (WORLD[0, :2] + WORLD[1, :2])
    floor = np.column_stack([mid + rng.uniform(-0.3, 0.3, (40, 2)), np.zeros(40)])   # |el| > 40° in both
    ghost = WORLD[1] + np.array([0.0, 0.0, math.pi / 2])
    f_i = np.concatenate([bearings(WORLD[0], walls, rng), bearings(WORLD[0], floor, rng)])
    f_j = np.concatenate([bearings(WORLD[1], walls, rng), bearings(ghost, floor, rng)])
    elevation = np.degrees(np.arcsin(np.abs(np.concatenate([f_i[:, 2], f_j[:, 2]]))))
    assert elevation.reshape(2, -1)[:, :15].max() < 40 < elevation.reshape(2, -1)[:, 15:].min()
    m = PairMatches(0, 1, f_i, f_j, np.ones(55), np.zeros((55, 2)), np.zeros((55, 2)))
    true_rel = wrap_angle(WORLD[1, 2] - WORLD[0, 2])
    ev = pair_evidence(m, mh[0].yaw, mh[1].yaw, HEIGHT, HEIGHT)
    wrong = int(np.argmax(ev.inliers))
    assert abs(wrap_angle(ev.yaw(wrong) - true_rel - math.pi / 2)) < math.radians(1.0) and ev.inliers[wrong] >= 38
    assert abs(wrap_angle(ev.yaw(ev.best) - true_rel)) < math.radians(1.0)
    assert ev.votes[ev.best] >= 14 and ev.votes[wrong] <= 3 and ev.margin(ev.best) >= 10
    every = pair_evidence(m, mh[0].yaw, mh[1].yaw, HEIGHT, HEIGHT, GeometricParams(vote_max_elevation_deg=90.0))
    assert every.best == wrong and np.array_equal(every.votes, every.inliers)


def test_geometric_recovers_the_group_when_the_model_is_far_off() -> None:
    rng = np.random.default_rng(1)
    model = model_poses(WORLD, rng, yaw_deg=35.0, xy_m=1.0)
    poses, info = geometric_pose_graph(model, np.full((4, 4), 0.8), 0, manhattan_of(WORLD, rng),
                                       group_matches(WORLD, rng), HEIGHT)
    ate, are = pose_errors(poses, WORLD)
    assert np.median(relative_rotation_errors(poses, WORLD)) < 0.5
    assert ate.max() < 0.15 and are.max() < 1.0
    assert info.rotation == ["lines+matches"] * 4 and info.position == ["matches"] * 4
    assert len(info.directions) == 6 and len(info.floor_lengths) >= 4
    # And the model's poses alone (same rotations family) are far worse.
    assert np.median(relative_rotation_errors(model, WORLD)) > 5


def test_floor_lines_give_the_lengths_where_no_floor_point_is_matched() -> None:
    rng = np.random.default_rng(11)
    model = model_poses(WORLD, rng, yaw_deg=35.0, xy_m=1.0) * np.array([0.5, 0.5, 1.0])   # half the true size
    matches = group_matches(WORLD, rng, floor=False)
    mh = manhattan_of(WORLD, rng, floor_lines=True)
    poses, info = geometric_pose_graph(model, np.full((4, 4), 0.8), 0, mh, matches, HEIGHT)
    assert info.floor_lengths == [] and len(info.line_lengths) >= 4 and info.scale == "floor"
    ate, _ = pose_errors(poses, WORLD)
    assert ate.max() < 0.15
    # Without them the model's lengths set the scale (here half the room's), and in "all" mode the
    # lines replace floor-point lengths too.
    off, info_off = geometric_pose_graph(model, np.full((4, 4), 0.8), 0, mh, matches, HEIGHT,
                                         GeometricParams(line_lengths="off"))
    assert info_off.line_lengths == [] and info_off.scale == "model"
    assert pose_errors(off, WORLD)[0].max() > 2 * ate.max()
    _, info_all = geometric_pose_graph(model, np.full((4, 4), 0.8), 0, mh, group_matches(WORLD, rng), HEIGHT,
                                       GeometricParams(line_lengths="all"))
    assert info_all.floor_lengths == [] and len(info_all.line_lengths) >= 4
    with pytest.raises(ValueError, match="line_lengths"):
        GeometricParams(line_lengths="sometimes")


def test_without_matches_the_model_chooses_the_hypotheses_and_the_positions() -> None:
    rng = np.random.default_rng(2)
    model = model_poses(WORLD, rng, yaw_deg=8.0, xy_m=0.05)
    poses, info = geometric_pose_graph(model, np.full((4, 4), 0.8), 0, manhattan_of(WORLD, rng), {}, HEIGHT)
    assert np.max(relative_rotation_errors(poses, WORLD)) < 1.0   # the lines' precision, the model's choice
    assert info.rotation == ["lines+model"] * 4 and info.position == ["model"] * 4 and not info.contributed
    np.testing.assert_allclose(poses[:, :2], model[:, :2], atol=0.25)


def test_a_panorama_without_lines_takes_its_pose_from_free_matches_else_the_model() -> None:
    rng = np.random.default_rng(3)
    mh = manhattan_of(WORLD, rng)
    mh[2] = ManhattanYaw(float("nan"), 0.0, 0.0, float("nan"), 0.0, 0, False)
    model = model_poses(WORLD, rng, yaw_deg=3.0, xy_m=0.5)
    poses, info = geometric_pose_graph(model, np.full((4, 4), 0.8), 0, mh, group_matches(WORLD, rng), HEIGHT)
    assert info.rotation[2] == "matches" and info.rotation.count("lines+matches") == 3
    ate, are = pose_errors(poses, WORLD)
    assert ate.max() < 0.3 and are.max() < 1.0
    # Without its matches it keeps the model's yaw and position.
    only = {p: m for p, m in group_matches(WORLD, rng).items() if 2 not in p}
    poses, info = geometric_pose_graph(model, np.full((4, 4), 0.8), 0, mh, only, HEIGHT)
    assert info.rotation[2] == "model" and info.position[2] == "model"
    assert abs(wrap_angle((poses[2, 2] - poses[0, 2]) - (model[2, 2] - model[0, 2]))) < math.radians(3.0)


def test_choose_rotations_local_search_agrees_with_the_exhaustive_search() -> None:
    rng = np.random.default_rng(4)
    n = 7
    yaws = rng.uniform(-np.pi / 4, np.pi / 4, n)
    c_true = np.concatenate([[0], rng.integers(0, 4, n - 1)])
    evidence = []
    for i in range(n):
        for j in range(i + 1, n):
            if rng.random() < 0.6:
                inl = rng.integers(0, 15, 4)
                inl[(c_true[j] - c_true[i]) % 4] = 40
                evidence.append(PairEvidence(i, j, float(yaws[j] - yaws[i]), inl, np.full((4, 2), np.nan),
                                             np.full(4, np.nan), np.full(4, np.nan)))
    prior = (yaws + c_true * np.pi / 2)[None, :] - (yaws + c_true * np.pi / 2)[:, None]
    exhaustive = choose_rotations(n, yaws, evidence, prior, params=GeometricParams(exhaustive_max=7))
    local = choose_rotations(n, yaws, evidence, prior, params=GeometricParams(exhaustive_max=3))
    np.testing.assert_array_equal(exhaustive, c_true)
    np.testing.assert_array_equal(local, c_true)


def test_choose_rotations_ignores_panoramas_without_a_yaw() -> None:
    assert choose_rotations(3, np.array([0.1, np.nan, 0.2]), []).tolist() == [0, 0, 0]
    with pytest.raises(ValueError):
        geometric_pose_graph(np.zeros((3, 3)), np.eye(3), 5, [None] * 3, {}, HEIGHT)


def evidence_of(matches: dict[tuple[int, int], PairMatches], mh: list[ManhattanYaw]) -> list[PairEvidence]:
    return [pair_evidence(m, mh[i].yaw, mh[j].yaw, HEIGHT, HEIGHT) for (i, j), m in sorted(matches.items())]


def test_the_model_is_trusted_only_where_confident_matches_confirm_it() -> None:
    """Matches of every pair: a model close to the truth agrees with all of them and is trusted
    everywhere; one panorama turned by 90° (still on its lines modulo 90°) disagrees with three
    of six pairs, half the inliers, and nothing is trusted; without matches nothing either."""
    rng = np.random.default_rng(5)
    mh = manhattan_of(WORLD, rng, noise_deg=0.1)
    ev = evidence_of(group_matches(WORLD, rng), mh)
    model = model_poses(WORLD, rng, yaw_deg=1.0, xy_m=0.1)       # in panorama 0's frame
    agreement = model_agreement(model, ev)
    assert agreement.pairs == agreement.confident == 6 and agreement.inliers == agreement.confident_inliers
    assert trusted_panoramas(model, mh, ev).tolist() == [True] * 4
    turned = model.copy()
    turned[3, 2] += math.pi / 2
    agreement = model_agreement(turned, ev)
    assert (agreement.pairs, agreement.confident) == (3, 6)
    assert not trusted_panoramas(turned, mh, ev).any()
    assert not trusted_panoramas(model, mh, []).any()
    assert not trusted_panoramas(model, mh, ev, GeometricParams(trust_min=0)).any()   # trust off


def test_a_confirmed_model_is_trusted_on_the_panoramas_that_agree_with_their_lines() -> None:
    """The matches' test passed (a lower share), only the panoramas whose model yaw lies within
    ``trust_deg`` of a line hypothesis are trusted."""
    rng = np.random.default_rng(7)
    mh = manhattan_of(WORLD, rng, noise_deg=0.1)
    ev = evidence_of(group_matches(WORLD, rng), mh)
    model = model_poses(WORLD, rng, yaw_deg=1.0, xy_m=0.1)
    model[3, 2] += math.radians(30.0)
    lenient = GeometricParams(trust_share=0.4)
    assert trusted_panoramas(model, mh, ev, lenient).tolist() == [True, True, True, False]
    assert not trusted_panoramas(model, mh, ev).any()           # 3 of 6 pairs: below the default share


def test_a_trusted_model_outvotes_matches_of_a_wrong_hypothesis() -> None:
    """Pair (0, 1)'s matches made under panorama 1 turned by 90° (a repeated texture, say): the
    only link of panorama 1, so without trust its wrong hypothesis wins; the model, confirmed by
    the other pairs' matches (most of the confident inliers), keeps the true rotation, and its
    positions are the Manhattan snap's."""
    rng = np.random.default_rng(6)
    mh = manhattan_of(WORLD, rng, noise_deg=0.1)
    model = model_poses(WORLD, rng, yaw_deg=1.0, xy_m=0.05)
    fake = WORLD.copy()
    fake[1, 2] += math.pi / 2
    wrong = group_matches(fake[:2], rng)[(0, 1)]
    keep = rng.random(len(wrong)) < 0.3
    wrong = PairMatches(0, 1, wrong.bearings_i[keep], wrong.bearings_j[keep], wrong.scores[keep], wrong.uv_i[keep],
                        wrong.uv_j[keep])
    matches = {(0, 1): wrong, **group_matches(WORLD, rng, pairs=[(0, 2), (0, 3), (2, 3)])}
    poses, info = geometric_pose_graph(model, np.full((4, 4), 0.8), 0, mh, matches, HEIGHT)
    assert np.max(relative_rotation_errors(poses, WORLD)) < 1.0
    assert info.trusted == [True] * 4 and info.position == ["model"] * 4 and info.scale == "model"
    assert info.to_dict()["model_trusted"] == [True] * 4
    snapped, mask = snap_poses(model, mh, 0, "on")
    assert mask.all()
    np.testing.assert_allclose(poses[:, :2], snapped[:, :2], atol=0.02)
    poses, info = geometric_pose_graph(model, np.full((4, 4), 0.8), 0, mh, matches, HEIGHT,
                                       GeometricParams(trust_min=0))
    assert not any(info.trusted)
    rel = wrap_angle((poses[1, 2] - poses[0, 2]) - (WORLD[1, 2] - WORLD[0, 2]))
    assert abs(abs(rel) - math.pi / 2) < math.radians(1.0)       # the matches' wrong hypothesis


def test_a_panorama_that_one_direction_reaches_is_placed_by_that_pairs_floor_length() -> None:
    """Directions alone leave panorama 3's distance from 2 free; its pair's floor points fix it."""
    rng = np.random.default_rng(7)
    model = model_poses(WORLD, rng, yaw_deg=30.0, xy_m=1.5)
    matches = group_matches(WORLD, rng, pairs=[(0, 1), (0, 2), (1, 2), (2, 3)])
    poses, info = geometric_pose_graph(model, np.full((4, 4), 0.8), 0, manhattan_of(WORLD, rng), matches, HEIGHT)
    assert info.position == ["matches"] * 4 and (2, 3) in info.floor_lengths
    ate, _ = pose_errors(poses, WORLD)
    assert ate.max() < 0.15, ate
    d23 = np.linalg.norm(poses[3, :2] - poses[2, :2]) / np.linalg.norm(WORLD[3, :2] - WORLD[2, :2])
    assert abs(d23 - 1) < 0.05, d23


def room_boundaries(world: np.ndarray, width: int = 256) -> np.ndarray:
    """``[N, W]`` exact floor-wall boundaries of the test room's panoramas at ``world``."""
    from types import SimpleNamespace

    from graph_covis_pyg.geometry.labels import boundary_angles

    room = SimpleNamespace(walls=np.array([[-1.5, -1.0], [5.5, -1.0], [5.5, 5.0], [-1.5, 5.0]]), occluders=[])
    return np.stack([boundary_angles(room, SimpleNamespace(xy=p[:2], yaw=p[2], camera_height=HEIGHT), width)
                     for p in world])


def test_the_layout_check_keeps_the_model_where_wrong_matches_break_the_room() -> None:
    """Pair (0, 1)'s matches of a wrong hypothesis, the model not trusted: the geometric answer turns
    panorama 1 by 90°, its walls cut into the others' free floor, and the model's snapped poses
    replace it; without boundaries the geometric answer stands."""
    rng = np.random.default_rng(6)
    mh = manhattan_of(WORLD, rng, noise_deg=0.1)
    model = model_poses(WORLD, rng, yaw_deg=1.0, xy_m=0.05)
    fake = WORLD.copy()
    fake[1, 2] += math.pi / 2
    matches = {(0, 1): group_matches(fake[:2], rng)[(0, 1)], **group_matches(WORLD, rng, pairs=[(0, 2), (2, 3)])}
    params = GeometricParams(trust_min=0)
    boundary = room_boundaries(in_frame(WORLD, 0))
    poses, info = geometric_pose_graph(model, np.full((4, 4), 0.8), 0, mh, matches, HEIGHT, params)
    assert info.layout == "none"
    assert np.max(relative_rotation_errors(poses, WORLD)) > 80       # the wrong hypothesis
    poses, info = geometric_pose_graph(model, np.full((4, 4), 0.8), 0, mh, matches, HEIGHT, params, boundary=boundary)
    assert info.layout == "model" and info.position == ["model"] * 4
    v_geo, v_model = info.layout_violation
    assert v_model + params.layout_delta < v_geo
    assert np.max(relative_rotation_errors(poses, WORLD)) < 1.0
    np.testing.assert_allclose(poses, snap_poses(model, mh, 0, "auto")[0])
    assert info.to_dict()["layout"] == "model"


def test_the_layout_check_keeps_the_geometric_answer_where_the_model_is_far_off() -> None:
    rng = np.random.default_rng(1)
    model = model_poses(WORLD, rng, yaw_deg=35.0, xy_m=1.0)
    poses, info = geometric_pose_graph(model, np.full((4, 4), 0.8), 0, manhattan_of(WORLD, rng),
                                       group_matches(WORLD, rng), HEIGHT, boundary=room_boundaries(in_frame(WORLD, 0)))
    assert info.layout == "geometric" and info.position == ["matches"] * 4
    v_geo, v_model = info.layout_violation
    assert v_geo < 0.02 < v_model
    assert pose_errors(poses, WORLD)[0].max() < 0.15
