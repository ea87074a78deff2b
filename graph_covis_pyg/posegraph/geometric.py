r"""A geometric group solver: rotations from the panoramas' lines and matches, translations from
matches under those rotations, the learned model where the matches confirm it or say nothing.

Each panorama's line segments give its yaw modulo 90° (:mod:`graph_covis_pyg.geometry.manhattan`),
so the group's rotations are a discrete choice: panorama ``i`` has yaw ``m_i + c_i pi/2`` in a
frame along the walls, and pair ``(i, j)`` one of four relative yaws. With the yaw fixed, one
match fixes a pair's baseline direction (:func:`~graph_covis_pyg.geometry.upright.solve_direction_known_yaw`),
so the matches of a pair say how well each of its four hypotheses explains them (its inliers).

:func:`pair_evidence` measures every matched pair under its four hypotheses (inliers, direction,
floor-point length). :func:`choose_rotations` picks the combination ``c`` of the group that
explains the most inliers, with the learned model's relative yaws as a weak prior (exhaustive for
up to :attr:`GeometricParams.exhaustive_max` panoramas with a yaw, local search beyond).
:func:`geometric_pose_graph` then averages the pair directions under the chosen rotations into
the group's shape (:func:`~graph_covis_pyg.geometry.known_rotation.positions_from_directions`),
scales it from lengths measured on the floor at the camera height (matched floor points, else
the two panoramas' floor lines along the pair's direction,
:func:`~graph_covis_pyg.geometry.floor_lines.length_from_floor_lines`; else the model's lengths),
places it in metres where pairs have measured lengths
(:func:`~graph_covis_pyg.geometry.known_rotation.positions_from_directions_and_lengths`) and places
the panoramas that no direction reaches from the model's relative translations. A panorama with
no Manhattan yaw takes its yaw from a matched pair's free solution, else from the model.

Where the confident matches confirm the learned model (:func:`model_agreement`), it is trusted
(:func:`trusted_panoramas`): its relative yaws outweigh the matches, and where every panorama is
trusted its positions are kept. What decided each panorama's pose is reported per panorama
(:class:`GeometricInfo`).
"""
from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Mapping, NamedTuple, Sequence

import numpy as np

from ..geometry.floor_lines import (DEFAULT_FLOOR_LINES, FloorLineParams, length_from_floor_lines, wall_offsets,
                                    wall_profiles)
from ..geometry.frames import angle_error, bearing_angles, direction_to_azimuth, rot2, se2_relative, wrap_angle
from ..geometry.known_rotation import positions_from_directions, positions_from_directions_and_lengths
from ..geometry.manhattan import QUARTER
from .origin import check_origin, in_origin_frame

if TYPE_CHECKING:
    from ..geometry.manhattan import ManhattanYaw
    from ..matching.match import PairMatches

__all__ = ["GeometricParams", "DEFAULT_GEOMETRIC", "PairEvidence", "GeometricInfo", "trusted_panoramas",
           "ModelAgreement", "model_agreement", "pair_evidence", "choose_rotations", "geometric_pose_graph",
           "ROTATION_CUES", "POSITION_CUES"]

#: What fixed a panorama's yaw: ``"lines+matches"`` (its lines, and a pair's inliers chose the
#: hypothesis by a margin), ``"lines+model"`` (its lines, the hypothesis the learned model's
#: relative yaws chose), ``"matches"`` (no Manhattan yaw: the yaw of a matched pair's free
#: solution) or ``"model"`` (no Manhattan yaw and no match: the model's yaw).
ROTATION_CUES = ("lines+matches", "lines+model", "matches", "model")
#: What fixed a panorama's position: ``"matches"`` (a pair direction from matches reaches it) or
#: ``"model"`` (only the learned model's relative translations do).
POSITION_CUES = ("matches", "model")
#: Which pairs take a floor-line length (:attr:`GeometricParams.line_lengths`).
LINE_LENGTHS = ("fill", "all", "off")


@dataclass(frozen=True)
class GeometricParams:
    """Settings of the geometric solver.

    Attributes:
        threshold_deg: inlier threshold of a direction under a known yaw (angular epipolar
            error, degrees).
        min_inliers: fewest inliers for a pair's direction to enter the pose graph.
        vote_max_elevation_deg: only the inliers seen within this angle of the horizon in both
            panoramas vote for a hypothesis (:attr:`PairEvidence.votes`); floor and ceiling
            matches near the cameras still fit the direction and give lengths. On photo-like
            synthetic homes two matches in three near the floor and ceiling are false (repeated
            planks, tiles and plain ceilings), and a wrong quarter turn explains them: counting
            only the band below 40° cut the pairs with a confident wrong hypothesis from 22% to
            15% of 261 (docs/geometric.md). ``90`` counts every inlier.
        min_margin: a pair's votes decide its hypothesis when the chosen one beats the
            runner-up by at least this many.
        prior_weight: votes' worth of the learned model's relative yaw: a hypothesis of pair
            ``(i, j)`` gains ``prior_weight * covis_ij * cos(hypothesis - model)``.
        exhaustive_max: groups of up to this many panoramas with a yaw are searched
            exhaustively (``4 ** (n - 1)`` combinations); larger ones by local search.
        min_direction_sigma_deg: floor on a direction's sigma across the baseline (degrees).
        length_sigma, loose_length_sigma: relative sigmas of a pair's floor-point length and of
            the scaled shape's length of a pair without one, when the floor-point lengths place
            the group in metres
            (:func:`~graph_covis_pyg.geometry.known_rotation.positions_from_directions_and_lengths`):
            the loose ones decide only what the directions and floor-point lengths leave free.
        floor_tolerance, floor_min_points: relative width and fewest points of the floor cluster
            of a pair's floor-point length, and of the group's pooled scale
            (:func:`~graph_covis_pyg.geometry.upright.lowest_cluster`).
        min_covis: a panorama no direction reaches is placed from the model's relative
            translations to the placed ones, weighted by their co-visibility, at least this.
        kernel: Cauchy kernel width (whitened units) of every factor.
        layout_delta, layout_margin_m, layout_margin_rel: the layout check
            (:mod:`~graph_covis_pyg.posegraph.layout`): given the panoramas' floor-wall boundaries,
            the learned model's poses (snapped to the lines) replace the geometric ones where
            their layout violation is lower by more than ``layout_delta``, a wall point being
            inside another panorama's free floor by more than ``layout_margin_m`` and
            ``layout_margin_rel`` of its range; ``layout_delta=inf`` turns the check off.
        trust_deg, trust_dir_deg, trust_margin, trust_min, trust_share, trusted_weight: trust in
            the learned model where the matches confirm it (:func:`trusted_panoramas`). A pair's
            matches are confident when their best hypothesis has at least ``min_inliers`` votes
            and beats the runner-up by ``trust_margin``; the model agrees with them when its
            relative yaw lies within ``trust_deg`` of that hypothesis and its baseline direction
            within ``trust_dir_deg`` of the matches' one. With at least ``trust_min`` agreeing
            pairs carrying at least ``trust_share`` of the confident pairs' inliers, the
            panoramas whose model yaw also lies within ``trust_deg`` of a line hypothesis (the
            ``auto`` snap's rule,
            :func:`~graph_covis_pyg.geometry.manhattan.snap_yaws`) are trusted: the prior of every
            pair of them weighs ``trusted_weight`` inliers instead of ``prior_weight``, and where
            every panorama of the group is trusted the model's relative translations place them
            too (the Manhattan snap's positions). ``trust_min=0`` turns trust off. A model near
            chance agrees with one confident pair's hypothesis and direction about once in 24,
            while agreement with the lines alone (modulo 90°) cannot see a wrong 90° choice
            (docs/geometric.md).
        line_lengths, floor_lines: lengths from the two panoramas' floor lines along the known
            direction (:func:`~graph_covis_pyg.geometry.floor_lines.length_from_floor_lines`, with
            the settings ``floor_lines``): ``"fill"`` for the pairs without a floor-point length,
            ``"all"`` for every pair (in place of its floor-point length), ``"off"`` none. They
            enter as floor-point lengths do (``length_sigma``).
    """

    threshold_deg: float = 1.0
    min_inliers: int = 10
    vote_max_elevation_deg: float = 40.0
    min_margin: int = 3
    prior_weight: float = 3.0
    exhaustive_max: int = 6
    min_direction_sigma_deg: float = 1.0
    length_sigma: float = 0.1
    loose_length_sigma: float = 1.0
    floor_tolerance: float = 0.1
    floor_min_points: int = 5
    min_covis: float = 0.1
    kernel: float = 2.0
    layout_delta: float = 0.05
    layout_margin_m: float = 0.3
    layout_margin_rel: float = 0.2
    trust_deg: float = 15.0
    trust_dir_deg: float = 30.0
    trust_margin: int = 5
    trust_min: int = 1
    trust_share: float = 0.7
    trusted_weight: float = 1000.0
    line_lengths: str = "fill"
    floor_lines: FloorLineParams = DEFAULT_FLOOR_LINES

    def __post_init__(self) -> None:
        if self.line_lengths not in LINE_LENGTHS:
            raise ValueError(f"GeometricParams.line_lengths: expected one of {LINE_LENGTHS}, got {self.line_lengths!r}")

    def replace(self, **changes: Any) -> "GeometricParams":
        """A copy with ``changes`` (:func:`dataclasses.replace`)."""
        return dataclasses.replace(self, **changes)


#: The geometric method's settings (the learned model a weak prior).
DEFAULT_GEOMETRIC = GeometricParams()


@dataclass
class PairEvidence:
    """What one matched pair's matches say under each of its four relative-yaw hypotheses.

    Attributes:
        i, j: the panoramas (``i_T_j``: ``j`` in ``i``'s frame).
        base_yaw: the yaw of ``i_T_j`` at hypothesis 0 (``m_j - m_i``, radians); hypothesis
            ``k`` is ``base_yaw + k pi/2``.
        inliers: ``[4]`` inlier count of each hypothesis (0 where no direction was found).
        directions: ``[4, 2]`` unit direction of ``j`` in ``i``'s frame (NaN where none).
        direction_std: ``[4]`` 1-sigma of each direction's angle (radians).
        lengths: ``[4]`` floor-point baseline length (metres; NaN where none).
        floor: per hypothesis, the log baseline lengths ``[K]`` its possible floor points imply
            (:func:`~graph_covis_pyg.geometry.upright.floor_scale_candidates`), for a scale
            pooled over the group.
        votes: ``[4]`` the inliers of each hypothesis that choose it: those seen within
            :attr:`GeometricParams.vote_max_elevation_deg` of the horizon in both panoramas
            (default: ``inliers``). :meth:`margin`, the rotation choice and the trust test count
            these.
    """

    i: int
    j: int
    base_yaw: float
    inliers: np.ndarray
    directions: np.ndarray
    direction_std: np.ndarray
    lengths: np.ndarray
    floor: list[np.ndarray] = dataclasses.field(default_factory=lambda: [np.zeros(0)] * 4)
    votes: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.votes is None:
            self.votes = np.asarray(self.inliers).copy()

    def yaw(self, k: int) -> float:
        """The yaw of ``i_T_j`` under hypothesis ``k`` (radians)."""
        return float(wrap_angle(self.base_yaw + (k % 4) * QUARTER))

    def margin(self, k: int) -> int:
        """Votes of hypothesis ``k`` minus the best of the other three."""
        others = np.delete(self.votes, k % 4)
        return int(self.votes[k % 4] - others.max())

    @property
    def best(self) -> int:
        """The hypothesis with the most votes (the first of a tie)."""
        return int(np.argmax(self.votes))


def pair_evidence(m: "PairMatches", yaw_i: float, yaw_j: float, camera_height_i: float, camera_height_j: float,
                  params: GeometricParams = DEFAULT_GEOMETRIC) -> PairEvidence:
    """A pair's :class:`PairEvidence` from its matches and the two panoramas' Manhattan yaws
    (radians, modulo 90°) and camera heights (metres)."""
    from ..geometry.upright import floor_scale_candidates, lowest_cluster, solve_direction_known_yaw

    base = float(wrap_angle(yaw_j - yaw_i))
    inl = np.zeros(4, dtype=int)
    votes = np.zeros(4, dtype=int)
    dirs = np.full((4, 2), np.nan)
    std = np.full(4, np.nan)
    lengths = np.full(4, np.nan)
    floor = [np.zeros(0)] * 4
    if len(m) >= params.min_inliers:
        band = math.radians(params.vote_max_elevation_deg)
        in_band = (np.abs(bearing_angles(m.bearings_i)[1]) < band) & (np.abs(bearing_angles(m.bearings_j)[1]) < band)
        for k in range(4):
            pose = solve_direction_known_yaw(m.bearings_i, m.bearings_j, base + k * QUARTER,
                                             threshold_deg=params.threshold_deg, min_inliers=params.min_inliers)
            if pose is None:
                continue
            inl[k], dirs[k], std[k] = pose.num_inliers, pose.direction, pose.direction_std
            votes[k] = int(np.count_nonzero(pose.inliers & in_band))
            floor[k] = floor_scale_candidates(m.bearings_i, m.bearings_j, pose, camera_height_i, camera_height_j,
                                              tolerance=params.floor_tolerance)
            centre = lowest_cluster(floor[k], params.floor_tolerance, params.floor_min_points)
            if centre is not None:
                lengths[k] = math.exp(centre)
    return PairEvidence(m.i, m.j, base, inl, dirs, std, lengths, floor, votes)


def _pair_scores(n: int, evidence: Sequence[PairEvidence], prior_yaw: np.ndarray | None, covis: np.ndarray | None,
                 base: np.ndarray, params: GeometricParams,
                 trusted: np.ndarray | None = None) -> dict[tuple[int, int], np.ndarray]:
    """``{(i, j): [4] score of hypotheses k = c_j - c_i}`` for ``i < j``; the prior of a pair of
    ``trusted`` panoramas weighs ``params.trusted_weight``."""
    scores: dict[tuple[int, int], np.ndarray] = {}
    for e in evidence:
        s = e.votes.astype(np.float64)
        scores[(e.i, e.j)] = s if e.i < e.j else s[(-np.arange(4)) % 4]
    if prior_yaw is not None:
        for i in range(n):
            for j in range(i + 1, n):
                hyp = base[j] - base[i] + QUARTER * np.arange(4)
                if trusted is not None and trusted[i] and trusted[j]:   # one frame: co-visibility aside
                    w = params.trusted_weight
                else:
                    c = 1.0 if covis is None else float(max(0.5 * (covis[i, j] + covis[j, i]), 0.0))
                    w = params.prior_weight * c
                s = w * np.cos(hyp - prior_yaw[i, j])
                scores[(i, j)] = scores.get((i, j), np.zeros(4)) + s
    return scores


def choose_rotations(n: int, manhattan_yaws: np.ndarray, evidence: Sequence[PairEvidence],
                     prior_yaw: np.ndarray | None = None, covis: np.ndarray | None = None,
                     params: GeometricParams = DEFAULT_GEOMETRIC, trusted: np.ndarray | None = None) -> np.ndarray:
    """The hypothesis ``c [N]`` (0..3) of every panorama: yaw ``manhattan_yaws + c pi/2``.

    Maximises the summed score of every pair ``(i, j)`` under its hypothesis ``c_j - c_i``: the
    votes of its matches (:attr:`PairEvidence.votes`) plus ``params.prior_weight * covis_ij *
    cos(hypothesis - prior_yaw[i, j])``. The first panorama with a yaw keeps ``c = 0`` (the
    frame's choice); panoramas without one (NaN yaw) get 0 and take no part.

    Args:
        n: ``N``.
        manhattan_yaws: ``[N]`` yaws modulo 90° (radians; NaN: none).
        evidence: :class:`PairEvidence` of the matched pairs between panoramas with a yaw.
        prior_yaw: ``[N, N]`` the learned model's yaw of ``i_T_j`` (radians), or ``None``.
        covis: ``[N, N]`` the model's co-visibility in [0, 1] (weights the prior), or ``None``.
        params: the settings.
        trusted: ``[N]`` bool, the panoramas where the model is trusted (:func:`trusted_panoramas`):
            their pairs' prior weighs ``params.trusted_weight``; ``None``: none.
    """
    base = np.asarray(manhattan_yaws, dtype=np.float64)
    free = [k for k in range(n) if math.isfinite(base[k])]
    c = np.zeros(n, dtype=int)
    if len(free) < 2:
        return c
    scores = _pair_scores(n, [e for e in evidence if e.i in free and e.j in free], prior_yaw, covis,
                          np.nan_to_num(base), params, trusted)
    scores = {p: s for p, s in scores.items() if p[0] in free and p[1] in free}

    def total(cc: np.ndarray) -> float:
        return float(sum(s[(cc[j] - cc[i]) % 4] for (i, j), s in scores.items()))

    rest = free[1:]
    if len(free) <= params.exhaustive_max:
        best = max(itertools.product(range(4), repeat=len(rest)), key=lambda combo: total(_with(c, rest, combo)))
        return _with(c, rest, best)
    # Local search: from the model's nearest hypotheses (or zeros), one panorama at a time.
    if prior_yaw is not None:
        for k in rest:
            c[k] = int(np.rint(wrap_angle(prior_yaw[free[0], k] - (base[k] - base[free[0]])) / QUARTER)) % 4
    improved = True
    while improved:
        improved = False
        for k in rest:
            old = total(c)
            trial = [total(_with(c, [k], [v])) for v in range(4)]
            v = int(np.argmax(trial))
            if trial[v] > old + 1e-9:
                c[k], improved = v, True
    return c


class ModelAgreement(NamedTuple):
    """How the learned model's relative poses agree with the confident matched pairs
    (:func:`model_agreement`): ``pairs`` of the ``confident`` ones agree, and their ``inliers``
    of the confident pairs' ``confident_inliers`` (each pair counts the votes of its best
    hypothesis)."""

    pairs: int
    confident: int
    inliers: int
    confident_inliers: int


def model_agreement(model_poses: np.ndarray, evidence: Sequence[PairEvidence],
                    params: GeometricParams = DEFAULT_GEOMETRIC) -> ModelAgreement:
    """Which matched pairs have confident matches and which of them the learned model's relative
    pose agrees with (:attr:`GeometricParams.trust_deg`, :attr:`~GeometricParams.trust_dir_deg`,
    :attr:`~GeometricParams.trust_margin`).

    Args:
        model_poses: ``[N, 3]`` the model's poses in one frame (x m, y m, yaw rad).
        evidence: the matched pairs' :class:`PairEvidence`.
        params: the settings.
    """
    model_poses = np.asarray(model_poses, dtype=np.float64)
    pairs = confident = inliers = confident_inliers = 0
    max_yaw, max_dir = math.radians(params.trust_deg), math.radians(params.trust_dir_deg)
    for e in evidence:
        k = e.best
        if e.votes[k] < params.min_inliers or e.margin(k) < params.trust_margin:
            continue
        confident += 1
        confident_inliers += int(e.votes[k])
        rel = se2_relative(model_poses[e.i], model_poses[e.j])
        norm = float(np.hypot(rel[0], rel[1]))
        if norm < 1e-9 or float(angle_error(rel[2], e.yaw(k))) > max_yaw:
            continue
        if float(angle_error(direction_to_azimuth(rel[:2]), direction_to_azimuth(e.directions[k]))) <= max_dir:
            pairs += 1
            inliers += int(e.votes[k])
    return ModelAgreement(pairs, confident, inliers, confident_inliers)


def trusted_panoramas(model_poses: np.ndarray, manhattan: Sequence["ManhattanYaw | None"],
                      evidence: Sequence[PairEvidence] = (),
                      params: GeometricParams = DEFAULT_GEOMETRIC) -> np.ndarray:
    """``[N]`` bool: the panoramas where the learned model is trusted.

    The model must first pass the matches' test (:func:`model_agreement`): at least
    ``params.trust_min`` confident pairs agree with it, carrying at least ``params.trust_share``
    of the confident pairs' inliers. Then the panoramas whose model yaw agrees with their lines to
    ``params.trust_deg``, in the group's consensus wall angle, are trusted when at least two do.
    Without confident matches nothing is trusted (the model still chooses among the lines'
    hypotheses as a weak prior); ``trust_min=0``: never.

    Args:
        model_poses: ``[N, 3]`` the model's poses in one frame (x m, y m, yaw rad).
        manhattan: each panorama's Manhattan answer (or ``None``).
        evidence: the matched pairs' :class:`PairEvidence`.
        params: the settings.
    """
    from ..geometry.manhattan import snap_yaws

    model_poses = np.asarray(model_poses, dtype=np.float64)
    n = len(manhattan)
    none = np.zeros(n, dtype=bool)
    if params.trust_min <= 0:
        return none
    agreement = model_agreement(model_poses, evidence, params)
    if agreement.pairs < params.trust_min or agreement.inliers < params.trust_share * agreement.confident_inliers:
        return none
    _, agree = snap_yaws(model_poses[:, 2], manhattan, max_change_deg=params.trust_deg, flagged_only=False)
    return agree if agree.sum() >= 2 else none


def _with(c: np.ndarray, idx: Sequence[int], values: Sequence[int]) -> np.ndarray:
    out = c.copy()
    out[list(idx)] = list(values)
    return out


@dataclass
class GeometricInfo:
    """What decided the geometric solver's poses.

    Attributes:
        rotation: ``[N]`` :data:`ROTATION_CUES`, what fixed each panorama's yaw.
        position: ``[N]`` :data:`POSITION_CUES`, what fixed each panorama's position.
        directions: the pairs ``(i, j)`` whose match direction entered the pose graph.
        floor_lengths: those of them whose length came from matched floor points.
        line_lengths: those of them whose length came from the two panoramas' floor lines.
        hypotheses: ``[N]`` the chosen hypothesis ``c`` of each panorama.
        scale: what set the metric scale of the matched panoramas: ``"floor"`` (lengths measured on
            the floor at the camera height: matched floor points or floor lines) or ``"model"``
            (the learned model's lengths).
        trusted: ``[N]`` whether the learned model was trusted on the panorama (the matches
            confirmed it and its yaw agreed with the lines, :func:`trusted_panoramas`).
        layout: which answer the layout check kept: ``"geometric"``, ``"model"`` (the learned
            model's poses snapped to the lines explain the boundaries better) or ``"none"``
            (no check: no boundaries, or the model trusted everywhere).
        layout_violation: the layout violations ``[geometric, model]`` of the two answers
            (:func:`~graph_covis_pyg.posegraph.layout.layout_violation`; NaN: not measured).
    """

    rotation: list[str]
    position: list[str]
    directions: list[tuple[int, int]]
    floor_lengths: list[tuple[int, int]]
    hypotheses: list[int]
    scale: str = "model"
    trusted: list[bool] = dataclasses.field(default_factory=list)
    layout: str = "none"
    layout_violation: tuple[float, float] = (math.nan, math.nan)
    line_lengths: list[tuple[int, int]] = dataclasses.field(default_factory=list)

    @property
    def contributed(self) -> bool:
        """Whether any pair's matches entered the pose graph."""
        return bool(self.directions)

    @property
    def factors(self) -> list[tuple[int, int]]:
        """The pairs whose match direction entered the solution (as the match graphs' factors)."""
        return list(self.directions)

    @property
    def connected(self) -> list[bool]:
        """``[N]`` whether matches fixed each panorama's position."""
        return [p == "matches" for p in self.position]

    def to_dict(self) -> dict[str, Any]:
        """JSON fields of a benchmark record and of ``predict``'s output."""
        return {"rotation_cue": list(self.rotation), "position_cue": list(self.position),
                "match_directions": [list(p) for p in self.directions],
                "floor_lengths": [list(p) for p in self.floor_lengths],
                "line_lengths": [list(p) for p in self.line_lengths], "scale_cue": self.scale,
                "model_trusted": [bool(t) for t in self.trusted], "layout": self.layout,
                "layout_violation": [None if not math.isfinite(v) else float(v) for v in self.layout_violation]}


def _line_lengths(directions: Mapping[tuple[int, int], tuple[np.ndarray, float]], lengths: dict[tuple[int, int], float],
                  yaws: np.ndarray, has: np.ndarray, manhattan: Sequence["ManhattanYaw | None"], heights: np.ndarray,
                  params: GeometricParams) -> set[tuple[int, int]]:
    """Floor-line lengths of the pairs with a direction, written into ``lengths`` as
    ``params.line_lengths`` says; returns the pairs that took one. ``yaws`` and the directions are
    in the frame along the walls (the panoramas with lines: Manhattan yaw plus chosen quarter)."""
    if params.line_lengths == "off":
        return set()
    profiles: dict[int, Any] = {}

    def of(k: int) -> Any:
        if k not in profiles:
            lines = None if manhattan[k] is None else manhattan[k].floor_lines
            profiles[k] = None if (lines is None or not has[k]) else wall_profiles(
                wall_offsets(lines, yaws[k], heights[k], params.floor_lines), params.floor_lines)
        return profiles[k]

    taken = set()
    for (i, j), (d, sigma) in sorted(directions.items()):
        if (i, j) in lengths and params.line_lengths == "fill":
            continue
        oi, oj = of(i), of(j)
        if oi is None or oj is None:
            continue
        found = length_from_floor_lines(oi, oj, d, sigma, params.floor_lines)
        if math.isfinite(found.length):
            lengths[(i, j)] = found.length
            taken.add((i, j))
    return taken


def geometric_pose_graph(
    model_poses: np.ndarray, covis: np.ndarray, origin: int, manhattan: Sequence["ManhattanYaw | None"],
    matches: Mapping[tuple[int, int], "PairMatches"], camera_heights: Sequence[float] | float,
    params: GeometricParams = DEFAULT_GEOMETRIC, evidence: Sequence[PairEvidence] | None = None,
    boundary: np.ndarray | None = None,
) -> tuple[np.ndarray, GeometricInfo]:
    """Poses of a group from its lines and matches, the learned model's poses where they say nothing.

    Steps: (1) every matched pair's :func:`pair_evidence` (or ``evidence`` when given);
    (2) :func:`choose_rotations`, with the model's relative yaws ``inverse(model_poses[i]) ∘
    model_poses[j]`` as the prior; a panorama without a Manhattan yaw takes the yaw of its
    best-matched pair's free solution (:func:`graph_covis_pyg.matching.edges.pair_edge`) to a
    panorama with one, else the model's; (3) the shape of the panoramas that the chosen
    hypotheses' directions (at least ``params.min_inliers`` inliers) connect to the origin,
    by translation averaging
    (:func:`~graph_covis_pyg.geometry.known_rotation.positions_from_directions`), with lengths
    from the two panoramas' floor lines along each direction where no floor point gives one
    (:attr:`GeometricParams.line_lengths`); (4) its scale:
    the median over pairs of their measured length over the shape's, else the lowest cluster
    of every pair's possible floor points at once, else the model's lengths; where pairs have a
    measured length, the positions again in metres from the directions, those lengths and,
    loosely, the scaled shape's other lengths
    (:func:`~graph_covis_pyg.geometry.known_rotation.positions_from_directions_and_lengths`), so
    that each length fixes the part of the shape it measures; (5) the panoramas no
    direction reaches, from the model's relative translations to the placed ones (least squares
    weighted by co-visibility); (6) with the panoramas' floor-wall ``boundary``, the layout check:
    the model's poses snapped to the lines (:func:`~graph_covis_pyg.posegraph.snap.snap_poses`)
    replace these where their walls cut less into each other's free floor
    (:func:`~graph_covis_pyg.posegraph.layout.layout_violation`, :attr:`GeometricParams.layout_delta`).

    Args:
        model_poses: ``[N, 3]`` the learned model's ``origin_T_k`` (x m, y m, yaw rad).
        covis: ``[N, N]`` the model's pair co-visibility in [0, 1].
        origin: the output frame's panorama (the model's origin).
        manhattan: each panorama's :class:`~graph_covis_pyg.geometry.manhattan.ManhattanYaw`
            (or ``None``).
        matches: ``{(i, j): PairMatches}``, ``i < j``, the matched pairs.
        camera_heights: ``[N]`` or one camera height above the floor (metres).
        params: the settings.
        evidence: precomputed :func:`pair_evidence` of the pairs (default: computed here).
        boundary: ``[N, W]`` each panorama's floor-wall boundary elevation per column (radians,
            the model's), for the layout check; ``None``: no check.

    Returns:
        ``(poses [N, 3], info)``: ``origin_T_k`` (x m, y m, yaw rad) and :class:`GeometricInfo`.
    """
    model_poses = np.asarray(model_poses, dtype=np.float64)
    n = len(model_poses)
    check_origin(origin, n)
    heights = np.broadcast_to(np.asarray(camera_heights, dtype=np.float64), (n,))
    m_yaw = np.array([np.nan if (m is None or not math.isfinite(m.yaw)) else m.yaw for m in manhattan])
    has = np.isfinite(m_yaw)
    if evidence is None:
        evidence = [pair_evidence(pm, m_yaw[i], m_yaw[j], heights[i], heights[j], params)
                    for (i, j), pm in sorted(matches.items()) if has[i] and has[j]]
    model_rel = se2_relative(model_poses[:, None], model_poses[None, :])       # [N, N, 3] i_T_j
    trusted = trusted_panoramas(model_poses, manhattan, evidence, params)
    c = choose_rotations(n, m_yaw, evidence, model_rel[..., 2], covis, params, trusted)

    # Yaws in one frame: the model's frame turned onto the Manhattan one where panoramas have lines.
    yaws = np.where(has, np.nan_to_num(m_yaw) + c * QUARTER, 0.0)
    if has.any():
        offset = float(np.angle(np.mean(np.exp(1j * (model_poses[has, 2] - yaws[has])))))
    else:
        offset = 0.0
    yaws = np.where(has, yaws, model_poses[:, 2] - offset)
    model_xy = model_poses[:, :2] @ rot2(-offset).T

    rot_cue = np.where(has, "lines+model", "model").astype(object)
    directions: dict[tuple[int, int], tuple[np.ndarray, float]] = {}
    lengths: dict[tuple[int, int], float] = {}
    min_dir = math.radians(params.min_direction_sigma_deg)
    for e in evidence:
        k = (c[e.j] - c[e.i]) % 4
        if e.margin(k) >= params.min_margin:
            rot_cue[e.i] = rot_cue[e.j] = "lines+matches"
        if e.inliers[k] < params.min_inliers:
            continue
        directions[(e.i, e.j)] = (rot2(yaws[e.i]) @ e.directions[k], max(float(e.direction_std[k]), min_dir))
        if math.isfinite(e.lengths[k]):
            lengths[(e.i, e.j)] = float(e.lengths[k])
    if has.all() and trusted.all():       # the model agrees with every panorama's lines: its positions
        from ..geometry.known_rotation import resolve_positions

        poses = resolve_positions(model_poses, wrap_angle(yaws + offset), origin=origin)
        info = GeometricInfo(list(rot_cue), ["model"] * n, [], [], [int(v) for v in c], "model", [True] * n)
        return in_origin_frame(poses, origin), info
    # A panorama without lines: the yaw and direction of its best matched pair's free solution.
    from ..matching.edges import pair_edge
    from .matches import DEFAULT_PARAMS

    free_edges = []
    for (i, j), pm in sorted(matches.items()):
        if not (has[i] and has[j]):
            edge = pair_edge(pm, heights[i], heights[j])
            if edge is not None and edge.num_inliers >= DEFAULT_PARAMS.min_inliers:
                free_edges.append(edge)
    placed = has.copy()
    for edge in sorted(free_edges, key=lambda e: -e.num_inliers):
        i, j = edge.i, edge.j
        if placed[i] != placed[j]:                    # one end's yaw known: the other follows
            if placed[i]:
                yaws[j] = wrap_angle(yaws[i] + edge.yaw)
                placed[j], rot_cue[j] = True, "matches"
            else:
                yaws[i] = wrap_angle(yaws[j] - edge.yaw)
                placed[i], rot_cue[i] = True, "matches"
    for edge in free_edges:
        if placed[edge.i] and placed[edge.j] and rot_cue[edge.i] != "model" and rot_cue[edge.j] != "model":
            sig = max(edge.direction_std, min_dir)
            directions[(edge.i, edge.j)] = (rot2(yaws[edge.i]) @ edge.direction, sig)
            if edge.length is not None:
                lengths[(edge.i, edge.j)] = float(edge.length)
    line_pairs = _line_lengths(directions, lengths, yaws, has, manhattan, heights, params)
    floor_pairs = sorted(p for p in lengths if p not in line_pairs)
    # The shape of the panoramas that directions connect to the origin, then its scale.
    from ..geometry.upright import lowest_cluster

    shape, reached = positions_from_directions(n, directions, anchor=origin, kernel=params.kernel)
    scale_cue = "model"
    if reached.sum() >= 2:
        def shape_len(i: int, j: int) -> float:
            return float(np.linalg.norm(shape[j] - shape[i]))

        # (1) the median over pairs of their floor-point length over the shape's
        measured = {p: lengths[p] for p in lengths if reached[p[0]] and reached[p[1]]}
        scale = float(np.median([length / shape_len(*p) for p, length in measured.items()])) if measured else None
        if scale is None:       # (2) every pair's possible floor points at once: the lowest cluster
            pooled = [e.floor[(c[e.j] - c[e.i]) % 4] - math.log(shape_len(e.i, e.j)) for e in evidence
                      if (e.i, e.j) in directions and reached[e.i] and len(e.floor[(c[e.j] - c[e.i]) % 4])]
            centre = lowest_cluster(np.concatenate(pooled), params.floor_tolerance,
                                    params.floor_min_points) if pooled else None
            scale = None if centre is None else math.exp(centre)
        if scale is not None:
            scale_cue = "floor"
        else:                   # (3) the model's lengths
            scale = float(np.median([np.linalg.norm(model_xy[j] - model_xy[i]) / shape_len(i, j)
                                     for (i, j) in directions if reached[i] and reached[j]]))
        shape = shape * scale
        if measured:            # in metres: each floor-point length fixes its part of the shape
            priors = {p: (measured[p], params.length_sigma) if p in measured
                      else (max(shape_len(*p), 1e-3), params.loose_length_sigma)
                      for p in directions if reached[p[0]] and reached[p[1]]}
            shape, _ = positions_from_directions_and_lengths(n, directions, priors, anchor=origin,
                                                             kernel=params.kernel)
    xy = model_xy[origin] + shape
    # Panoramas no direction reaches: the model's displacements from the placed ones.
    out_idx = [k for k in range(n) if not reached[k] and k != origin]
    if out_idx:
        fixed = reached.copy()
        fixed[origin] = True
        col = {k: 2 * c_ for c_, k in enumerate(out_idx)}
        rows, rhs = [], []
        for i in range(n):
            for j in range(n):
                if i == j or (fixed[i] and fixed[j]) or (not fixed[i] and i > j and not fixed[j]):
                    continue
                w = max(0.5 * (covis[i, j] + covis[j, i]), params.min_covis)
                t = model_xy[j] - model_xy[i]
                for axis in range(2):
                    r = np.zeros(2 * len(out_idx))
                    target = w * t[axis]
                    if fixed[j]:
                        target -= w * xy[j, axis]
                    else:
                        r[col[j] + axis] += w
                    if fixed[i]:
                        target += w * xy[i, axis]
                    else:
                        r[col[i] + axis] -= w
                    rows.append(r)
                    rhs.append(target)
        sol = np.linalg.lstsq(np.array(rows), np.array(rhs), rcond=None)[0].reshape(-1, 2)
        xy[out_idx] = sol
    info = GeometricInfo(list(rot_cue), ["matches" if r else "model" for r in reached], sorted(directions),
                         floor_pairs, [int(v) for v in c], scale_cue if reached.sum() >= 2 else "model",
                         [bool(t) for t in trusted], line_lengths=sorted(line_pairs))
    poses = in_origin_frame(np.concatenate([xy, yaws[:, None]], axis=1), origin)
    if boundary is None or not math.isfinite(params.layout_delta):
        return poses, info
    # The layout check: the model's answer, snapped to the lines, where it explains the boundaries better.
    from .layout import layout_violation
    from .snap import snap_poses

    model_snapped, snapped = snap_poses(model_poses, manhattan, origin, "auto")
    kw = dict(margin_m=params.layout_margin_m, margin_rel=params.layout_margin_rel)
    v_geo, v_model = (layout_violation(p, boundary, heights, **kw) for p in (poses, model_snapped))
    info.layout_violation = (v_geo, v_model)
    if math.isfinite(v_geo) and math.isfinite(v_model) and v_model + params.layout_delta < v_geo:
        info.layout = "model"
        info.rotation = ["lines+model" if s_ else "model" for s_ in snapped]
        info.position = ["model"] * n
        info.directions, info.floor_lengths, info.line_lengths, info.scale = [], [], [], "model"
        return model_snapped, info
    info.layout = "geometric"
    return poses, info
