"""Reference rows of the benchmark: what no skill scores on the same groups (chance, zero motion)."""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from benchmarks.records import (OURS, REFERENCE_LABELS, REFERENCES, Row, Table, check_same_groups, size_name,
                                stats_of)
from benchmarks.tables import format_table
from graph_covis_pyg.metrics import pose_errors, relative_rotation_errors

__all__ = ["REFERENCES", "REFERENCE_LABELS", "REFERENCES_TITLE", "REFERENCES_NOTE", "chance_rng", "reference_poses",
           "reference_records", "build_reference_table", "references_by_size", "format_references"]


# ----------------------------------------------------------------------------
# Reference rows: chance and zero motion
# ----------------------------------------------------------------------------
REFERENCES_TITLE = "References (same groups, same alignment)"
#: Second entropy word of the chance stream, so it never coincides with another use of the seed.
_CHANCE_STREAM = 0x43484E43


def chance_rng(seed: int, group: int) -> np.random.Generator:
    """The random generator of the chance poses of group ``group`` under benchmark seed ``seed``
    (independent of the other groups and of the order they are evaluated in)."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), _CHANCE_STREAM, int(group)]))


def reference_poses(kind: str, truth: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
    """A reference row's ``[N, 3]`` poses (x, y metres, yaw radians) for a group whose true
    poses are ``truth [N, 3]``.

    * ``"chance"``: yaw uniform in ``[-pi, pi)``; x and y uniform in the axis-aligned bounding
      box of the true positions (``rng`` required). After alignment its yaw errors are uniform on
      ``[0°, 180°]`` (mean and median 90°, std ``180 / sqrt(12) ≈ 52°``).
    * ``"zero_motion"``: every pose ``(0, 0, 0)``. Coincident positions leave the alignment's
      rotation undetermined (identity), so its ATE is each panorama's distance to the centroid of
      the true positions (a bound any real method must beat) and its ARE is ``|yaw|`` of the true
      yaws in the ground-truth frame.
    """
    truth = np.asarray(truth, dtype=np.float64)
    n = len(truth)
    if kind == "zero_motion":
        return np.zeros((n, 3))
    if kind == "chance":
        if rng is None:
            raise ValueError("chance poses need a random generator")
        lo, hi = truth[:, :2].min(axis=0), truth[:, :2].max(axis=0)
        xy = lo + (hi - lo) * rng.random((n, 2))
        yaw = rng.uniform(-np.pi, np.pi, n)
        return np.column_stack([xy, yaw])
    raise ValueError(f"kind: expected one of {REFERENCES}, got {kind!r}")


def reference_records(
    records: Sequence[Mapping[str, Any]], truths: Mapping[int, np.ndarray], seed: int
) -> list[dict[str, Any]]:
    """Records of the :data:`REFERENCES` on exactly the groups of the method ``records``.

    Args:
        records: :func:`make_record` dicts of the methods (the groups, their identity and
            connectivity are read from them).
        truths: group index -> ``[N, 3]`` true poses, in the group's panorama order.
        seed: the benchmark seed (chance poses: :func:`chance_rng` ``(seed, group)``).

    Returns:
        Reference-major records with the fields of :func:`make_record` (``method`` one of
        :data:`REFERENCES`), errors from :func:`graph_covis_pyg.metrics.pose_errors`.
    """
    methods = check_same_groups(records)
    groups = [r for r in records if r["method"] == methods[0]] if methods else []
    out: list[dict[str, Any]] = []
    for kind in REFERENCES:
        for g in groups:
            truth = np.asarray(truths[g["group"]], dtype=np.float64)
            if len(truth) != g["size"]:
                raise ValueError(f"group {g['group']}: {len(truth)} true poses for {g['size']} panoramas")
            rng = chance_rng(seed, g["group"]) if kind == "chance" else None
            poses = reference_poses(kind, truth, rng)
            ate, are = pose_errors(poses, truth)
            out.append({**{k: g[k] for k in ("group", "size", "space_id", "pano_ids", "fully_connected",
                                             "connectivity_percent")},
                        "method": kind, "ate_m": [float(v) for v in ate], "are_deg": [float(v) for v in are],
                        "rre_deg": [float(v) for v in relative_rotation_errors(poses, truth)]})
    return out


def build_reference_table(ref_records: Sequence[Mapping[str, Any]]) -> Table:
    """Group size x reference (:data:`REFERENCES`) of :func:`reference_records`; no best marks."""
    rows: list[Row] = []
    for n in sorted({r["size"] for r in ref_records}):
        for kind in REFERENCES:
            mine = [r for r in ref_records if r["size"] == n and r["method"] == kind]
            if mine:
                rows.append(Row((size_name(n),), kind, OURS, len(mine), stats_of(mine)))
    return Table("references", REFERENCES_TITLE, ("Group size",), rows)


def references_by_size(ref_records: Sequence[Mapping[str, Any]]) -> dict[str, dict[str, Any]]:
    """``{"3": {"chance": {"groups", "stats"}, "zero_motion": {...}}, ...}`` (``stats`` as a
    :class:`Row`'s) for ``results.json``."""
    out: dict[str, dict[str, Any]] = {}
    for n in sorted({r["size"] for r in ref_records}):
        for kind in REFERENCES:
            mine = [r for r in ref_records if r["size"] == n and r["method"] == kind]
            if mine:
                out.setdefault(str(n), {})[kind] = {"label": REFERENCE_LABELS[kind], "groups": len(mine),
                                                    "stats": stats_of(mine)}
    return out


REFERENCES_NOTE = (
    "Chance: yaw uniform in [-180°, 180°), position uniform in the bounding box of the group's true positions "
    "(seeded by the benchmark seed and the group); its ARE after alignment is uniform on [0°, 180°] (mean 90°). "
    "Zero motion: every panorama at the origin with yaw 0; its ATE is each panorama's distance to the centroid "
    "of the true positions, its ARE the true yaw in the ground-truth frame."
)


def format_references(table: Table, markdown: bool = False) -> str:
    """The reference table (:func:`build_reference_table`) with a line saying what the rows are."""
    return f"{format_table(table, markdown)}\n\n{REFERENCES_NOTE}\n"

