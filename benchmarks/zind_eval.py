r"""The benchmark's evaluation: every method of :data:`graph_covis_pyg.methods.METHODS` on every
group, the per-group records, and ``results.md``."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from benchmarks.differences import format_differences
from benchmarks.records import Table, make_record, pair_evidence_rows
from benchmarks.references import format_references
from benchmarks.tables import format_matching_summary, format_tables
from benchmarks.zind_inputs import log
from graph_covis_pyg.methods import MANHATTAN_SUFFIX, METHODS, SNAPPED, GroupRun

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
    manhattan: str = "off", manhattan_file: Callable[[Path], Path] | None = None,
    manhattan_cache: Path | None = None, workers: int = 1, manhattan_params: Any = None,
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
    ``match_factors``, ``matching_contributed``, ``hybrid_start``); the geometric solver's record
    also says what each matched pair's matches said (``pair_evidence``,
    :func:`benchmarks.records.pair_evidence_rows`).

    With ``manhattan`` ``"auto"`` or ``"on"`` every method also runs snapped to the panoramas'
    Manhattan yaws (``<method>+manhattan``, :mod:`graph_covis_pyg.posegraph.snap`), read from
    ``manhattan_file(image_path)`` (default: the image itself; the synthetic benchmark passes a
    finer render of the same panorama) with ``manhattan_params`` (a
    :class:`~graph_covis_pyg.geometry.manhattan.ManhattanParams`; default: its defaults), all
    detected first with ``workers`` processes and kept in ``manhattan_cache``. Every record holds ``rre_deg``, the pairs' relative rotation errors.

    Returns:
        ``(records, results)``: :func:`benchmarks.records.make_record` dicts (method-major per
        group) and the per-group :class:`GroupResult`\ s. Connectivity comes from ground-truth
        scores at :data:`SCORE_COLUMNS` columns.
    """
    from tqdm.auto import tqdm

    from graph_covis_pyg.geometry.labels import pair_score_matrix
    from graph_covis_pyg.metrics import group_connectivity, pose_errors, relative_rotation_errors
    from graph_covis_pyg.geometry.manhattan import ManhattanParams
    from graph_covis_pyg.posegraph.snap import manhattan_of_files

    methods = [m.name for m in METHODS.values() if matcher is not None or not m.needs_matches]
    if manhattan != "off":
        methods = [name for m in methods for name in (m, m + MANHATTAN_SUFFIX) if name in METHODS or name in SNAPPED]
    to_file = manhattan_file or (lambda p: p)
    manhattan_memo: dict[str, Any] = {}
    if manhattan != "off":
        files = list(dict.fromkeys(to_file(dataset.spaces[spec.space].panos[p].image_path)
                                   for spec in dataset.groups for p in spec.panos))
        log(f"Manhattan yaws of {len(files)} panoramas ({workers} processes; cached in {manhattan_cache})")
        manhattan_of_files(files, manhattan_memo, ManhattanParams() if manhattan_params is None else manhattan_params,
                           cache_dir=manhattan_cache, workers=workers, progress=progress)
    records: list[dict] = []
    results: list[GroupResult] = []
    space_scores: dict[int, np.ndarray] = {}
    edge_memo: dict[tuple[str, str], Any] = {}
    pair_memo: dict[Any, Any] = {}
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
        paths = [space.panos[p].image_path for p in spec.panos]
        fine = [to_file(p) for p in paths]     # the finest copy of each image: lines and matches read it
        run = GroupRun(data.img, models, paths=fine, camera_heights=heights,
                       matcher=matcher, edge_memo=edge_memo, origins=origins, columns=res.boundary.shape[1],
                       manhattan=manhattan, manhattan_memo=manhattan_memo, pair_memo=pair_memo)
        conn = group_connectivity(scores)
        for m in methods:
            pred = res.predictions[m] = run.run(m)
            ate, are = res.errors[m] = pose_errors(pred.poses, truth)
            extra = pred.matching.to_dict() if pred.matching is not None else {}
            if pred.snapped is not None:
                extra["snapped"] = [bool(v) for v in pred.snapped]
            if m == "geometric":     # what each pair's matches said (the pair-evidence figure)
                from graph_covis_pyg.posegraph.geometric import DEFAULT_GEOMETRIC

                extra["pair_evidence"] = pair_evidence_rows(run.pair_evidence(DEFAULT_GEOMETRIC), truth)
            records.append(make_record(
                m, k, res.space_id, res.pano_ids, conn["fully_connected"], conn["connectivity_percent"],
                ate, are, relative_rotation_errors(pred.poses, truth), origin=int(pred.origin), **extra,
            ))
        results.append(res)
    return records, results


def results_markdown(
    tables: dict[str, Any], config: dict[str, Any], figures: Sequence[str], differences: Sequence[Any] = (),
    references: Table | None = None, matching: dict[str, Any] | None = None, snapped: Sequence[Any] = (),
    geometric: Sequence[Any] = (),
) -> str:
    """``results.md``: what was evaluated, the three tables, the reference rows
    (:func:`~benchmarks.references.build_reference_table`, when given), Graph-CoVis minus each
    baseline with its bootstrap interval, each method with the Manhattan snap minus without
    (``snapped``, :func:`~benchmarks.differences.snap_differences`), the geometric solver minus
    the learned model and Matches + PGO (``geometric``), links to the figures."""
    ck = config["checkpoints"]
    lines = [
        "# Graph-CoVis benchmark", "",
        f"Data: {config['data_description']}.  ",
        f"Groups: {config['groups']} ({', '.join(f'{n}: {c}' for n, c in config['groups_by_size'].items())}), "
        f"seed {config['seed']}.  ",
        "Checkpoints: " + ", ".join(f"`{Path(v['path']).name}` (sha256 {v['sha256'][:12]})" for v in ck.values()) + ".  ",
        "Errors per panorama after least-squares SE(2) alignment onto the ground truth: ARE in degrees, "
        f"ATE in metres; connectivity from ground-truth co-visibility at {config['score_columns']} columns "
        "(a pair is connected when its score > 0.1). RRE: per pair of a group, the error of the relative yaw, "
        "in degrees (no alignment, so position errors do not blur it).",
    ]
    if "manhattan" in config:
        mh = config["manhattan"]
        lines[-1] += "  "
        lines.append(f"Rows `+ Manhattan`: the method's yaws snapped to each panorama's Manhattan yaw from line "
                     f"segments (`--manhattan {mh['mode']}`, read from "
                     + (f"{mh['width']} px wide images" if isinstance(mh["width"], int) else "the image files")
                     + ", perspective "
                     f"views of {mh['params']['view_size'] or 'width / 4'} px), positions "
                     "solved again from the method's relative translations.")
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
    if snapped:
        lines += [format_differences(snapped, snap=True, markdown=True), "",
                  "✓: the interval lies below 0 (the snap lowers the error), ✗: above 0.", ""]
    if geometric:
        lines += [format_differences(geometric, reference="geometric", markdown=True), "",
                  "✓: the interval lies below 0 (the geometric solver lower), ✗: above 0.", ""]
    lines += [f"![{Path(f).stem}]({f})" for f in figures]
    return "\n".join(lines) + "\n"
