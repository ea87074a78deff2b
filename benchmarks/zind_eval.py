r"""The benchmark's evaluation: every method of :data:`graph_covis_pyg.methods.METHODS` on every
group, the per-group records, and ``results.md``."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from benchmarks.differences import format_differences
from benchmarks.records import Table, make_record
from benchmarks.references import format_references
from benchmarks.tables import format_matching_summary, format_tables
from graph_covis_pyg.methods import METHODS, GroupRun

__all__ = ["SCORE_COLUMNS", "GroupResult", "evaluate", "results_markdown"]

#: Columns of the ground-truth co-visibility scores that decide connectivity: the paper's W,
#: whatever the evaluated models' W, so that groups are classified the same for every preset.
SCORE_COLUMNS = 256


@dataclass
class GroupResult:
    """One evaluated group: its identity, ground truth and each method's prediction."""

    index: int
    space_id: str
    pano_ids: list[str]
    scores: np.ndarray  # [N, N] ground-truth pair co-visibility
    world_pose: np.ndarray  # [N, 3] ground truth world_T_i (m, rad)
    boundary: np.ndarray  # [N, W] ground-truth boundary elevation (rad)
    camera_height: float  # mean true camera height (m), for drawing boundaries
    predictions: dict[str, Any] = field(default_factory=dict)  # method -> GroupPrediction
    errors: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)  # method -> (ate, are)


def evaluate(
    dataset: Any, models: dict[str, Any], progress: bool = True, origins: str = "select", matcher: Any = None,
) -> tuple[list[dict], list[GroupResult]]:
    r"""Run the methods on every group of an eval-mode ``GroupDataset``.

    Every method of :data:`graph_covis_pyg.methods.METHODS` runs on a
    :class:`~graph_covis_pyg.methods.GroupRun` of the group, which computes what methods share
    once (CoVisPose's pairs for Greedy and PGO, Graph-CoVis's prediction for the Hybrid, the
    match edges); the methods with feature matches run only with a
    :class:`graph_covis_pyg.matching.Matcher` (each pair of image files matched once per run).
    ``origins`` is :func:`~graph_covis_pyg.inference.predict_group`'s (``"select"``: the paper's
    origin selection; ``"average"``: the average of the ``N`` origin hypotheses). A prediction
    with feature matches adds its record fields (``matching.to_dict()``: ``connected``,
    ``match_factors``, ``matching_contributed``, ``hybrid_start``).

    Returns:
        ``(records, results)``: :func:`benchmarks.records.make_record` dicts (method-major per
        group) and the per-group :class:`GroupResult`\ s. Connectivity comes from ground-truth
        scores at :data:`SCORE_COLUMNS` columns.
    """
    from tqdm.auto import tqdm

    from graph_covis_pyg.geometry.labels import pair_score_matrix
    from graph_covis_pyg.metrics import group_connectivity, pose_errors

    methods = [m.name for m in METHODS.values() if matcher is not None or not m.needs_matches]
    records: list[dict] = []
    results: list[GroupResult] = []
    space_scores: dict[int, np.ndarray] = {}
    edge_memo: dict[tuple[str, str], Any] = {}
    for k in tqdm(range(len(dataset)), desc="evaluating groups", unit="group", disable=not progress):
        spec = dataset.groups[k]
        data = dataset[k]
        space = dataset.spaces[spec.space]
        if spec.space not in space_scores:
            space_scores[spec.space] = pair_score_matrix(space, space.panos, SCORE_COLUMNS)
        scores = space_scores[spec.space][np.ix_(spec.panos, spec.panos)]
        truth = data.world_pose.numpy()
        heights = [space.panos[p].camera_height for p in spec.panos]
        res = GroupResult(k, data.space_id, list(data.pano_id), scores, truth, data.boundary.numpy(),
                          float(np.mean(heights)))
        run = GroupRun(data.img, models, paths=[space.panos[p].image_path for p in spec.panos], camera_heights=heights,
                       matcher=matcher, edge_memo=edge_memo, origins=origins, columns=res.boundary.shape[1])
        conn = group_connectivity(scores)
        for m in methods:
            pred = res.predictions[m] = run.run(m)
            ate, are = res.errors[m] = pose_errors(pred.poses, truth)
            extra = pred.matching.to_dict() if pred.matching is not None else {}
            records.append(make_record(
                m, k, res.space_id, res.pano_ids, conn["fully_connected"], conn["connectivity_percent"],
                ate, are, origin=int(pred.origin), **extra,
            ))
        results.append(res)
    return records, results


def results_markdown(
    tables: dict[str, Any], config: dict[str, Any], figures: Sequence[str], differences: Sequence[Any] = (),
    references: Table | None = None, matching: dict[str, Any] | None = None,
) -> str:
    """``results.md``: what was evaluated, the three tables, the reference rows
    (:func:`~benchmarks.references.build_reference_table`, when given), Graph-CoVis minus each
    baseline with its bootstrap interval, links to the figures."""
    ck = config["checkpoints"]
    lines = [
        "# Graph-CoVis benchmark", "",
        f"Data: {config['data_description']}.  ",
        f"Groups: {config['groups']} ({', '.join(f'{n}: {c}' for n, c in config['groups_by_size'].items())}), "
        f"seed {config['seed']}.  ",
        "Checkpoints: " + ", ".join(f"`{Path(v['path']).name}` (sha256 {v['sha256'][:12]})" for v in ck.values()) + ".  ",
        "Errors per panorama after least-squares SE(2) alignment onto the ground truth: ARE in degrees, "
        f"ATE in metres; connectivity from ground-truth co-visibility at {config['score_columns']} columns "
        "(a pair is connected when its score > 0.1).",
    ]
    if config["graphcovis_origins"] != "select":
        lines[-1] += "  "
        lines.append("Graph-CoVis poses: the average of the N origin hypotheses (`--origins average`), "
                     "not the paper's origin selection.")
    lines += ["", format_tables(tables, markdown=True), ""]
    if references is not None:
        lines += [format_references(references, markdown=True), ""]
    if matching:
        lines += [format_matching_summary(matching, markdown=True), "",
                  "Matching contributed: the Hybrid added at least one match factor (a pair with enough solver "
                  "inliers) to Graph-CoVis's poses. Fully connected: Matches + PGO's factors connect every panorama "
                  "to the origin; it puts the others at the origin's pose.", ""]
    if differences:
        lines += [format_differences(differences, markdown=True), "",
                  "✓: the interval lies below 0 (Graph-CoVis lower), ✗: above 0; without a mark the groups "
                  "cannot tell the two methods apart on that measure."
                  + (" n/a: the groups of that size come from one home (e.g. the public sample tour), so there is "
                     "no interval over homes." if any(d.low is None for d in differences) else ""), ""]
    lines += [f"![{Path(f).stem}]({f})" for f in figures]
    return "\n".join(lines) + "\n"
