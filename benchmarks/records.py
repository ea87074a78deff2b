r"""Per-group records of the benchmark and the rows and tables built from them (pure logic, no models).

A *record* is one method's result on one group (:func:`make_record`): the group's identity
(size, space, panoramas), its ground-truth connectivity (a pair is connected when its
co-visibility score is > 0.1) and the per-panorama errors ``ate_m`` (metres) and ``are_deg``
(degrees) of :func:`graph_covis_pyg.metrics.pose_errors`. :func:`check_same_groups` guarantees
that every method was evaluated on the same groups.
"""
from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from graph_covis_pyg.methods import METHODS as _REGISTRY
from graph_covis_pyg.methods import MANHATTAN_SUFFIX as _SUFFIX
from graph_covis_pyg.methods import SNAPPED as _SNAPPED
from graph_covis_pyg.metrics import summarize

__all__ = ["pair_evidence_rows", "METHODS", "ALL_METHODS", "SNAPPED_METHODS", "METRIC_NAMES", "PAPER_METHODS", "METHOD_LABELS", "MATCHING_METHODS", "REFERENCES", "REFERENCE_LABELS",
           "METRICS", "STATS", "OURS", "make_record", "group_key", "check_same_groups", "connectivity_bucket",
           "Row", "Table", "stats_of", "size_name", "label_of"]

#: Methods in the registry's row order (:data:`graph_covis_pyg.methods.METHODS`: the paper's, then
#: those that use feature matches, the optional ``[matching]`` extra, rows present only when the
#: benchmark ran them), and their table labels.
METHODS = tuple(_REGISTRY)
#: Every method and, right after it, its Manhattan-snapped variant
#: (:data:`graph_covis_pyg.methods.SNAPPED`, rows present only when the benchmark ran them).
ALL_METHODS = tuple(name for base in _REGISTRY for name in (base, base + _SUFFIX) if name in _REGISTRY or name in _SNAPPED)
#: The Manhattan-snapped methods.
SNAPPED_METHODS = tuple(_SNAPPED)
#: The methods of the paper (the rows with published numbers, :data:`benchmarks.paper_numbers.PAPER`).
PAPER_METHODS = tuple(m.name for m in _REGISTRY.values() if m.in_paper)
METHOD_LABELS = {m.name: m.label for m in (*_REGISTRY.values(), *_SNAPPED.values())}
#: The methods that need feature matches.
MATCHING_METHODS = tuple(m.name for m in _REGISTRY.values() if m.needs_matches)
#: Reference rows (no skill), tabulated apart from :data:`METHODS`, and their labels.
REFERENCES = ("chance", "zero_motion")
REFERENCE_LABELS = {"chance": "Chance", "zero_motion": "Zero motion"}
#: Error kinds (record keys) and the statistics of each, in column order: ARE and ATE per
#: panorama after alignment (the paper's), RRE per pair (no alignment,
#: :func:`graph_covis_pyg.metrics.relative_rotation_errors`).
METRICS = ("are_deg", "ate_m", "rre_deg")
#: Column heads of each metric, and its unit.
METRIC_NAMES = {"are_deg": ("ARE", "°"), "ate_m": ("ATE", "m"), "rre_deg": ("RRE", "°")}
STATS = ("mean", "median", "std")
OURS = "ours"

_SIZE_NAMES = {3: "Three", 4: "Four", 5: "Five"}


# ----------------------------------------------------------------------------
# Records
# ----------------------------------------------------------------------------
def make_record(
    method: str,
    group: int,
    space_id: str,
    pano_ids: Sequence[str],
    fully_connected: bool,
    connectivity_percent: float,
    ate_m: Sequence[float],
    are_deg: Sequence[float],
    rre_deg: Sequence[float] | None = None,
    **extra: Any,
) -> dict[str, Any]:
    """One method's result on one group, as a JSON-serialisable dict.

    Args:
        method: one of :data:`METHODS`.
        group: index of the group in the evaluated list (the same for every method).
        space_id: the group's space.
        pano_ids: the ``N`` panoramas in input order.
        fully_connected: every pair's ground-truth score is > 0.1.
        connectivity_percent: share (%) of connected pairs.
        ate_m: ``[N]`` position errors (metres).
        are_deg: ``[N]`` rotation errors (degrees).
        rre_deg: ``[N (N - 1) / 2]`` relative rotation errors of the pairs (degrees), or ``None``.
        **extra: further JSON-serialisable fields (e.g. ``origin``).
    """
    if method not in ALL_METHODS:
        raise ValueError(f"method: expected one of {ALL_METHODS}, got {method!r}")
    n = len(pano_ids)
    if len(ate_m) != n or len(are_deg) != n:
        raise ValueError(f"{method} on group {group}: {len(ate_m)} ATE and {len(are_deg)} ARE values for {n} panoramas")
    if rre_deg is not None and len(rre_deg) != n * (n - 1) // 2:
        raise ValueError(f"{method} on group {group}: {len(rre_deg)} RRE values for {n * (n - 1) // 2} pairs")
    rre = {} if rre_deg is None else {"rre_deg": [float(v) for v in rre_deg]}
    return {
        "method": method,
        "group": int(group),
        "size": n,
        "space_id": str(space_id),
        "pano_ids": [str(p) for p in pano_ids],
        "fully_connected": bool(fully_connected),
        "connectivity_percent": float(connectivity_percent),
        "ate_m": [float(v) for v in ate_m],
        "are_deg": [float(v) for v in are_deg],
        **rre,
        **extra,
    }


def pair_evidence_rows(evidence: Sequence[Any], truth: "np.ndarray", tolerance_deg: float = 2.0) -> list[list[float]]:
    """What each matched pair's matches said, for a record: ``[i, j, inliers, margin, right,
    baseline_m]`` per :class:`~graph_covis_pyg.posegraph.geometric.PairEvidence`: the votes of
    its best hypothesis and their margin over the runner-up, whether that hypothesis lies within
    ``tolerance_deg`` of the true relative yaw (1 or 0) and the true baseline (metres).

    Args:
        evidence: the group's pair evidence (indices in group order).
        truth: ``[N, 3]`` true poses (x m, y m, yaw rad) in one frame.
        tolerance_deg: a hypothesis this close to the true relative yaw is right (degrees).
    """
    import numpy as np

    from graph_covis_pyg.geometry.frames import angle_error, se2_relative

    rows = []
    for e in evidence:
        k = e.best
        rel = se2_relative(truth[e.i], truth[e.j])
        right = float(angle_error(rel[2], e.yaw(k))) <= np.radians(tolerance_deg)
        rows.append([int(e.i), int(e.j), int(e.votes[k]), int(e.margin(k)), int(right),
                     float(np.hypot(rel[0], rel[1]))])
    return rows


def group_key(r: Mapping[str, Any]) -> tuple:
    return (r["group"], r["size"], r["space_id"], tuple(r["pano_ids"]))


def check_same_groups(records: Sequence[Mapping[str, Any]]) -> list[str]:
    """Check that every method present was evaluated exactly once on every group.

    Returns:
        The methods present, in :data:`METHODS` order.

    Raises:
        ValueError: a method misses a group, has one twice, or the group's connectivity differs
            between methods (the message names the group).
    """
    by_method: dict[str, dict[tuple, Mapping[str, Any]]] = defaultdict(dict)
    for r in records:
        key = group_key(r)
        if key in by_method[r["method"]]:
            raise ValueError(f"{r['method']}: group {key[0]} ({key[2]}) appears twice")
        by_method[r["method"]][key] = r
    methods = [m for m in ALL_METHODS if m in by_method]
    if not methods:
        return []
    ref = by_method[methods[0]]
    for m in methods[1:]:
        other = by_method[m]
        if other.keys() != ref.keys():
            diff = sorted(set(ref) ^ set(other))[0]
            raise ValueError(f"{methods[0]} and {m} were evaluated on different groups, e.g. group {diff[0]} ({diff[2]})")
        for key, r in other.items():
            if (r["fully_connected"], r["connectivity_percent"]) != (
                ref[key]["fully_connected"], ref[key]["connectivity_percent"]
            ):
                raise ValueError(f"group {key[0]} ({key[2]}): connectivity differs between {methods[0]} and {m}")
    return methods


def connectivity_bucket(size: int, connectivity_percent: float) -> tuple[int, str]:
    """``(connected pairs k, label)`` of a group of ``size`` panoramas.

    The label is ``floor(100 k / P)`` % with ``P = size (size - 1) / 2``, as in the paper
    (``"66%"`` for 2 of 3 pairs, ``"83%"`` for 5 of 6).
    """
    pairs = size * (size - 1) // 2
    k = int(round(connectivity_percent * pairs / 100.0))
    if not 0 <= k <= pairs or abs(100.0 * k / pairs - connectivity_percent) > 1e-6:
        raise ValueError(f"connectivity {connectivity_percent}% is not k/{pairs} pairs of a group of {size}")
    return k, f"{math.floor(100 * k / pairs + 1e-9)}%"


# ----------------------------------------------------------------------------
# Rows and tables
# ----------------------------------------------------------------------------
@dataclass
class Row:
    """One table row: a method's statistics on one cell of groups.

    Attributes:
        keys: the cell, e.g. ``("Three",)`` or ``("Four", "Partially")``.
        method: one of :data:`METHODS`.
        source: ``"ours"`` or :data:`PAPER_SOURCE`.
        groups: number of groups in the cell (the paper's ``#Test``), or ``None``.
        stats: ``{"are_deg": {"mean", "median", "std"}, "ate_m": {...}}``; ``None`` leaves the
            row blank (a number the paper does not give).
        best: ``"metric.stat"`` columns in which this row is the best of its cell and source.
    """

    keys: tuple[str, ...]
    method: str
    source: str
    groups: int | None
    stats: dict[str, dict[str, float]] | None
    best: set[str] = field(default_factory=set)

    def to_dict(self) -> dict[str, Any]:
        return {
            "keys": list(self.keys),
            "method": self.method,
            "label": label_of(self.method),
            "source": self.source,
            "groups": self.groups,
            "stats": self.stats,
            "best": sorted(self.best),
        }


@dataclass
class Table:
    """A titled table: key column names and rows grouped by their keys."""

    name: str
    title: str
    key_names: tuple[str, ...]
    rows: list[Row]

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "title": self.title, "key_names": list(self.key_names),
                "rows": [r.to_dict() for r in self.rows]}


def stats_of(records: Iterable[Mapping[str, Any]]) -> dict[str, dict[str, float]]:
    """``{metric: summarize(pooled errors)}`` of ``records``, for each of :data:`METRICS` that every
    record holds (records written before RRE existed have none)."""
    recs = list(records)
    return {m: summarize(np.concatenate([np.asarray(r[m], dtype=np.float64) for r in recs])) for m in METRICS
            if all(m in r for r in recs)}


def size_name(n: int) -> str:
    """A group size's name in the tables (``"Three"``, ...)."""
    return _SIZE_NAMES.get(n, str(n))


def label_of(method: str) -> str:
    """The table label of a method or a reference row."""
    return METHOD_LABELS.get(method) or REFERENCE_LABELS[method]
