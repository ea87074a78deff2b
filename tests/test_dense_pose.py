"""Relative poses from dense column labels of real room geometry (hand-made rooms and the ZInD
sample tour's ground truth): exact on exact labels, robust to corrupted columns, graceful with noise."""
from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest
import torch

from graph_covis_pyg.dense_pose import DensePose, dense_pose, dense_pose_from_outputs
from graph_covis_pyg.geometry import frames as F
from graph_covis_pyg.geometry.labels import pair_labels, pair_score_matrix
from graph_covis_pyg.testing import StubPano as Cam
from graph_covis_pyg.testing import StubRoom as Room

SAMPLE = Path(__file__).resolve().parents[1] / "../shared/zind_sample/000"


L_ROOM = Room(np.array([[0.0, 0.0], [6.0, 0.0], [6.0, 3.0], [3.0, 3.0], [3.0, 6.0], [0.0, 6.0]]))
PILLAR_ROOM = Room(
    np.array([[-4.0, -3.0], [4.0, -3.0], [4.0, 3.0], [-4.0, 3.0]]),
    [np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]])],
)
PAIRS = [
    (L_ROOM, Cam(np.array([1.5, 1.5]), 0.3), Cam(np.array([4.5, 1.2]), -2.0, 1.4)),
    (L_ROOM, Cam(np.array([1.2, 4.5]), 2.9, 1.6), Cam(np.array([2.0, 1.0]), -0.7)),
    (PILLAR_ROOM, Cam(np.array([-2.5, 1.0]), 1.0), Cam(np.array([2.5, -1.5]), -3.0, 1.3)),
]


def labels(room, a, b, width):
    ab, ba = pair_labels(room, a, b, width), pair_labels(room, b, a, width)
    return dict(boundary_i=ab.boundary, boundary_j=ba.boundary, corr_ij=ab.corr, corr_ji=ba.corr,
                covis_ij=ab.covis.astype(float), covis_ji=ba.covis.astype(float),
                camera_height_i=a.camera_height, camera_height_j=b.camera_height)


def errors(est: np.ndarray, a, b) -> tuple[float, float]:
    gt = F.se2_relative(a.pose, b.pose)
    return float(np.linalg.norm(est[:2] - gt[:2])), float(np.degrees(abs(F.wrap_angle(est[2] - gt[2]))))


@pytest.mark.parametrize("width", [32, 256])
@pytest.mark.parametrize("k", range(len(PAIRS)))
def test_exact_labels_give_exact_pose(k, width) -> None:
    room, a, b = PAIRS[k]
    res = dense_pose(**labels(room, a, b, width))
    assert isinstance(res, DensePose)
    t_err, r_err = errors(res.i_T_j, a, b)
    assert t_err < 1e-6 and r_err < 1e-6
    # Every co-visible column is consistent with the exact pose.
    lab = labels(room, a, b, width)
    np.testing.assert_array_equal(res.inliers_i, lab["covis_ij"] > 0.5)
    np.testing.assert_array_equal(res.inliers_j, lab["covis_ji"] > 0.5)
    assert res.num_inliers == res.num_candidates
    assert res.covariance.shape == (3, 3) and np.all(np.linalg.eigvalsh(res.covariance) > 0)


def test_translation_scales_with_camera_height() -> None:
    room, a, b = PAIRS[0]
    lab = labels(room, a, b, 128)
    base = dense_pose(**lab).i_T_j
    lab.update(camera_height_i=2 * a.camera_height, camera_height_j=2 * b.camera_height)
    doubled = dense_pose(**lab).i_T_j
    np.testing.assert_allclose(doubled[:2], 2 * base[:2], atol=1e-9)
    assert doubled[2] == pytest.approx(base[2])


def test_model_output_dict_matches_arrays() -> None:
    room, a, b = PAIRS[2]
    w = 64
    lab = labels(room, a, b, w)
    corr = np.concatenate([lab["corr_ij"], lab["corr_ji"]])
    corr = np.nan_to_num(corr, nan=0.3)  # a model predicts an angle everywhere
    covis = np.concatenate([lab["covis_ij"], lab["covis_ji"]])
    outputs = {
        "boundary": torch.tensor(np.concatenate([lab["boundary_i"], lab["boundary_j"]]))[None].repeat(2, 1),
        "corr": torch.tensor(3.0 * np.stack([np.cos(corr), np.sin(corr)], -1))[None].repeat(2, 1, 1),  # any scale
        "covis_logit": torch.tensor(np.where(covis > 0.5, 6.0, -6.0))[None].repeat(2, 1),
    }
    res = dense_pose_from_outputs(outputs, 1, camera_height_i=a.camera_height, camera_height_j=b.camera_height)
    t_err, r_err = errors(res.i_T_j, a, b)
    assert t_err < 1e-5 and r_err < 1e-4  # float32 tensors
    with pytest.raises(ValueError, match="missing 'corr'"):
        dense_pose_from_outputs({"boundary": outputs["boundary"]})


def test_robust_to_40_percent_corrupted_columns() -> None:
    room, a, b = PAIRS[0]
    lab = labels(room, a, b, 256)
    rng = np.random.default_rng(0)
    bad = {}
    for key in ("corr_ij", "corr_ji"):
        cand = np.flatnonzero(np.isfinite(lab[key]))
        bad[key] = rng.choice(cand, int(0.4 * len(cand)), replace=False)
        lab[key] = lab[key].copy()
        lab[key][bad[key]] = rng.uniform(-np.pi, np.pi, len(bad[key]))
    # Noiseless: a tight threshold keeps out random angles that land near the right one.
    res = dense_pose(**lab, inlier_threshold=np.radians(0.01))
    t_err, r_err = errors(res.i_T_j, a, b)
    assert t_err < 1e-6 and r_err < 1e-6
    # With the default threshold, the few lucky ones barely move it.
    t_err, r_err = errors(dense_pose(**lab).i_T_j, a, b)
    assert t_err < 0.01 and r_err < 0.1
    # The corrupted columns are rejected (unless the random angle happened to be right).
    assert res.inliers_i[bad["corr_ij"]].mean() < 0.1 and res.inliers_j[bad["corr_ji"]].mean() < 0.1


def test_noise_degrades_gracefully() -> None:
    room, a, b = PAIRS[1]
    clean = labels(room, a, b, 256)
    mean_errs = []
    for sigma_deg in (0.25, 1.0):
        errs = []
        for seed in range(4):
            rng = np.random.default_rng(seed)
            lab = dict(clean)
            s = np.radians(sigma_deg)
            for key in ("boundary_i", "boundary_j"):
                lab[key] = clean[key] + rng.normal(0, s / 2, 256)
            for key in ("corr_ij", "corr_ji"):
                lab[key] = clean[key] + rng.normal(0, s, 256)
            res = dense_pose(**lab)
            errs.append(errors(res.i_T_j, a, b))
            # The estimated bearing sigma follows the noise (corr noise plus the boundary's share).
            assert 0.7 * s < res.bearing_sigma < 2.0 * s
            assert errs[-1][0] < 0.05 * sigma_deg and errs[-1][1] < 0.3 * sigma_deg
        mean_errs.append(np.mean(errs, axis=0))
    assert np.all(mean_errs[0] < mean_errs[1])


def test_prior_as_hypothesis_and_as_factor() -> None:
    room, a, b = PAIRS[2]
    lab = labels(room, a, b, 128)
    gt = F.se2_relative(a.pose, b.pose)
    wrong = gt + np.array([0.4, -0.3, 0.2])
    # As a hypothesis only, a wrong prior loses against the geometry.
    res = dense_pose(**lab, prior=wrong)
    assert max(errors(res.i_T_j, a, b)) < 1e-6
    # As a tight Gaussian prior, it pulls the estimate to itself.
    res = dense_pose(**lab, prior=wrong, prior_sigma=[1e-4, 1e-4, 1e-4], bearing_sigma=np.radians(1.0),
                     min_inliers=0)
    np.testing.assert_allclose(res.i_T_j, wrong, atol=1e-3)
    # A loose one leaves the geometric answer.
    res = dense_pose(**lab, prior=wrong, prior_sigma=[10.0, 10.0, 10.0])
    assert max(errors(res.i_T_j, a, b)) < 1e-4


def test_deterministic_by_seed_and_no_covisibility_gives_none() -> None:
    room, a, b = PAIRS[0]
    lab = labels(room, a, b, 128)
    rng = np.random.default_rng(3)
    lab["corr_ij"] = lab["corr_ij"] + rng.normal(0, 0.02, 128)
    r1, r2 = dense_pose(**lab, seed=5), dense_pose(**lab, seed=5)
    np.testing.assert_array_equal(r1.i_T_j, r2.i_T_j)
    np.testing.assert_array_equal(r1.inliers_i, r2.inliers_i)
    lab.update(covis_ij=np.zeros(128), covis_ji=np.zeros(128))
    assert dense_pose(**lab) is None


def test_bad_input_raises() -> None:
    room, a, b = PAIRS[0]
    lab = labels(room, a, b, 32)
    with pytest.raises(ValueError, match=r"boundary_j: expected \[32\]"):
        dense_pose(**{**lab, "boundary_j": lab["boundary_j"][:31]})
    with pytest.raises(ValueError, match="camera heights"):
        dense_pose(**{**lab, "camera_height_i": 0.0})
    with pytest.raises(ValueError, match="prior_sigma needs a prior"):
        dense_pose(**lab, prior_sigma=[1, 1, 1])
    with pytest.raises(ValueError, match="prior"):
        dense_pose(**lab, prior=[0.0, np.nan, 0.0])
    with pytest.raises(ValueError, match="inlier_threshold"):
        dense_pose(**lab, inlier_threshold=0.0)


@pytest.mark.skipif(not (SAMPLE / "zind_data.json").is_file(), reason=f"ZInD sample tour not found at {SAMPLE}")
def test_zind_sample_ground_truth_labels_give_true_relative_poses() -> None:
    from graph_covis_pyg.data import read_zind_tour

    tour = read_zind_tour(SAMPLE)
    w, checked = 64, 0
    for space in tour.spaces:
        if len(space.panos) < 2:
            continue
        scores = pair_score_matrix(space, space.panos, w)
        for i, j in itertools.combinations(range(len(space.panos)), 2):
            if scores[i, j] <= 0.1:
                continue
            a, b = space.panos[i], space.panos[j]
            res = dense_pose(**labels(space, a, b, w))
            t_err, r_err = errors(res.i_T_j, a, b)
            assert t_err < 1e-6 and r_err < 1e-6, (space.space_id, a.pano_id, b.pano_id)
            checked += 1
    assert checked >= 50  # the sample's connected pairs
