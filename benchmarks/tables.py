r"""The paper's three result tables, built from per-group records (pure logic, no models).

A *record* is one method's result on one group (:func:`make_record`): the group's identity
(size, space, panoramas), its ground-truth connectivity (SPEC §2: a pair is connected when its
co-visibility score is > 0.1) and the per-panorama errors ``ate_m`` (metres) and ``are_deg``
(degrees) of :func:`graph_covis_pyg.metrics.pose_errors`. Every table is a function of the
list of records only, so the tests can build them from hand-made errors, and
:func:`check_same_groups` guarantees that every method was evaluated on the same groups.

Statistics pool the per-panorama errors of all groups of a cell (as the paper's "per panorama"
ATE / ARE) with :func:`graph_covis_pyg.metrics.summarize` (mean, median, population std).

Tables (the paper's layout, Tables 1 and 2 and supplementary Table 1):

* ``by_size``: group size x method;
* ``by_connection``: group size x fully / partially connected x method;
* ``by_connectivity``: group size x connectivity % x method, the bucket being the number of
  connected pairs ``k`` of ``P = N (N - 1) / 2``, labelled ``floor(100 k / P) %`` as the paper
  labels them (66 % for 2 of 3 pairs, 83 % for 5 of 6).

Beyond the paper, :func:`bootstrap_differences` says how far a difference between two methods
is from noise: Graph-CoVis minus each baseline, per group size, with a bootstrap interval that
resamples *homes* (groups of one home share its layout, so they are not independent).
:func:`compare_runs` does the same for two runs of the benchmark on the same groups (e.g. two
checkpoint pairs), method by method; ``python -m benchmarks.compare`` prints it.

Reference rows (:data:`REFERENCES`) say what no skill scores on the same groups, errors taken
by the same :func:`~graph_covis_pyg.metrics.pose_errors` alignment: *chance*
(:func:`reference_poses`: yaw uniform in ``[-180°, 180°)``, position uniform in the bounding box
of the group's true positions, seeded from the benchmark seed and the group index) and *zero
motion* (every panorama at the origin with yaw 0). They are tabulated apart from the methods
(:func:`reference_records`, :func:`build_reference_table`, :func:`format_references`), never
in the method tables or the bootstrap comparisons.
"""
from __future__ import annotations

import dataclasses
import math
from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from graph_covis_pyg.metrics import pose_errors, summarize

__all__ = [
    "METHODS",
    "METHOD_LABELS",
    "MATCHING_METHODS",
    "PAPER_METHODS",
    "matching_summary",
    "format_matching_summary",
    "METRICS",
    "PAPER",
    "PAPER_SOURCE",
    "Row",
    "Table",
    "make_record",
    "check_same_groups",
    "connectivity_bucket",
    "build_tables",
    "format_table",
    "format_tables",
    "Difference",
    "bootstrap_differences",
    "compare_runs",
    "format_differences",
    "REFERENCES",
    "REFERENCE_LABELS",
    "REFERENCES_TITLE",
    "chance_rng",
    "reference_poses",
    "reference_records",
    "build_reference_table",
    "references_by_size",
    "format_references",
]

#: Methods in the paper's row order, then the two that use feature matches (the optional
#: ``[matching]`` extra: rows present only when the benchmark ran them), and their table labels.
METHODS = ("greedy", "pgo", "graphcovis", "matches", "hybrid")
#: The methods of the paper (the rows with published numbers, :data:`PAPER`).
PAPER_METHODS = ("greedy", "pgo", "graphcovis")
METHOD_LABELS = {"greedy": "CoVisPose + Greedy", "pgo": "CoVisPose + PGO", "graphcovis": "Graph-CoVis",
                 "matches": "Matches + PGO", "hybrid": "Hybrid (Graph-CoVis + matches)"}
#: The methods that need feature matches.
MATCHING_METHODS = ("matches", "hybrid")
#: Reference rows (no skill), tabulated apart from :data:`METHODS`, and their labels.
REFERENCES = ("chance", "zero_motion")
REFERENCE_LABELS = {"chance": "Chance", "zero_motion": "Zero motion"}
#: Error kinds (record keys) and the statistics of each, in column order.
METRICS = ("are_deg", "ate_m")
STATS = ("mean", "median", "std")
#: Label of the published numbers.
PAPER_SOURCE = "paper (ZInD test)"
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
        **extra: further JSON-serialisable fields (e.g. ``origin``).
    """
    if method not in METHODS:
        raise ValueError(f"method: expected one of {METHODS}, got {method!r}")
    n = len(pano_ids)
    if len(ate_m) != n or len(are_deg) != n:
        raise ValueError(f"{method} on group {group}: {len(ate_m)} ATE and {len(are_deg)} ARE values for {n} panoramas")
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
        **extra,
    }


def _group_key(r: Mapping[str, Any]) -> tuple:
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
        key = _group_key(r)
        if key in by_method[r["method"]]:
            raise ValueError(f"{r['method']}: group {key[0]} ({key[2]}) appears twice")
        by_method[r["method"]][key] = r
    methods = [m for m in METHODS if m in by_method]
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
# Tables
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
            "label": _label(self.method),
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


def _stats(records: Iterable[Mapping[str, Any]]) -> dict[str, dict[str, float]]:
    recs = list(records)
    return {m: summarize(np.concatenate([np.asarray(r[m], dtype=np.float64) for r in recs])) for m in METRICS}


def _mark_best(rows: list[Row], decimals: int = 3) -> None:
    """Mark, per cell and source, the lowest value of every column (ties at the printed
    precision are all marked)."""
    cells: dict[tuple, list[Row]] = defaultdict(list)
    for r in rows:
        if r.stats is not None:
            cells[(r.keys, r.source)].append(r)
    for cell in cells.values():
        if len(cell) < 2:
            continue  # a lone row is not "best" of anything
        for m in METRICS:
            for s in STATS:
                vals = [round(r.stats[m][s], decimals) for r in cell]  # type: ignore[index]
                low = min(vals)
                for r, v in zip(cell, vals):
                    if v == low:
                        r.best.add(f"{m}.{s}")


def _cells(records: Sequence[Mapping[str, Any]], cell_of) -> dict[tuple, list[Mapping[str, Any]]]:
    """Records by (sort key, cell keys), in sorted order."""
    out: dict[tuple, list[Mapping[str, Any]]] = defaultdict(list)
    for r in records:
        out[cell_of(r)].append(r)
    return dict(sorted(out.items()))


def _build(
    name: str, title: str, key_names: tuple[str, ...], records: Sequence[Mapping[str, Any]],
    cell_of, paper: Mapping[tuple, Mapping[str, Any]] | None,
) -> Table:
    methods = check_same_groups(records)
    rows: list[Row] = []
    for (_, keys), recs in _cells(records, cell_of).items():
        for m in methods:
            mine = [r for r in recs if r["method"] == m]
            rows.append(Row(keys, m, OURS, len(mine), _stats(mine)))
        if paper is not None:
            for m in PAPER_METHODS:
                entry = paper.get((*keys, m))
                if entry is not None:
                    rows.append(Row(keys, m, PAPER_SOURCE, entry.get("groups"), entry.get("stats")))
    _mark_best(rows)
    return Table(name, title, key_names, rows)


def _size_name(n: int) -> str:
    return _SIZE_NAMES.get(n, str(n))


def build_tables(records: Sequence[Mapping[str, Any]], paper: bool = False) -> dict[str, Table]:
    r"""The three tables of the per-group ``records``.

    Args:
        records: :func:`make_record` dicts of every method on every group.
        paper: add the paper's published ZInD test numbers (:data:`PAPER`) beside ours, in the
            cells that we have too (default: ``False``).

    Returns:
        ``{"by_size", "by_connection", "by_connectivity"}`` :class:`Table`\ s.
    """
    def by_size(r):
        return ((r["size"],), (_size_name(r["size"]),))

    def by_connection(r):
        full = r["fully_connected"]
        return ((r["size"], full), (_size_name(r["size"]), "Fully" if full else "Partially"))

    def by_connectivity(r):
        k, label = connectivity_bucket(r["size"], r["connectivity_percent"])
        return ((r["size"], k), (_size_name(r["size"]), label))

    return {
        "by_size": _build("by_size", "ARE and ATE by group size", ("Group size",),
                          records, by_size, PAPER["by_size"] if paper else None),
        "by_connection": _build("by_connection", "Fully vs partially connected groups (ground-truth co-visibility > 0.1)",
                                ("Group size", "Connection"), records, by_connection,
                                PAPER["by_connection"] if paper else None),
        "by_connectivity": _build("by_connectivity", "By connectivity % (share of connected pairs)",
                                  ("Group size", "Connectivity"), records, by_connectivity,
                                  PAPER["by_connectivity"] if paper else None),
    }


# ----------------------------------------------------------------------------
# Formatting
# ----------------------------------------------------------------------------
_HEAD = ["ARE mean (°)", "ARE median (°)", "ARE std (°)", "ATE mean (m)", "ATE median (m)", "ATE std (m)"]


def _cells_of(table: Table, markdown: bool) -> tuple[list[str], list[list[str]]]:
    paper = any(r.source != OURS for r in table.rows)
    head = [*table.key_names, "#Groups", "Method", *(["Source"] if paper else []), *_HEAD]
    body = []
    prev: tuple[str, ...] | None = None
    for r in table.rows:
        # Repeat a key only where it changes, as the paper's merged cells read.
        keys = [k if prev is None or r.keys[: i + 1] != prev[: i + 1] else "" for i, k in enumerate(r.keys)]
        prev = r.keys
        nums = []
        for m in METRICS:
            for s in STATS:
                if r.stats is None:
                    nums.append("")
                    continue
                v = f"{r.stats[m][s]:.3f}"
                if f"{m}.{s}" in r.best:
                    v = f"**{v}**" if markdown else f"{v}*"
                nums.append(v)
        src = [r.source] if paper else []
        body.append([*keys, "" if r.groups is None else str(r.groups), _label(r.method), *src, *nums])
    return head, body


def format_table(table: Table, markdown: bool = False) -> str:
    """The table as GitHub markdown (best values in bold) or aligned text (best marked ``*``)."""
    head, body = _cells_of(table, markdown)
    if markdown:
        lines = [f"### {table.title}", "", "| " + " | ".join(head) + " |",
                 "|" + "|".join(" --- " if i < len(head) - 6 else " ---: " for i in range(len(head))) + "|"]
        lines += ["| " + " | ".join(row) + " |" for row in body]
        return "\n".join(lines)
    widths = [max(len(h), *(len(row[i]) for row in body)) if body else len(h) for i, h in enumerate(head)]
    numeric = range(len(head) - 6, len(head))

    def line(cells: Sequence[str]) -> str:
        return "  ".join(c.rjust(w) if i in numeric else c.ljust(w) for i, (c, w) in enumerate(zip(cells, widths)))

    out = [table.title, line(head), line(["-" * w for w in widths])]
    prev_first = None
    for row in body:
        if row[0] and prev_first is not None:
            out.append("")  # a blank line between group sizes
        prev_first = row[0] or prev_first
        out.append(line(row))
    return "\n".join(out)


def format_tables(tables: Mapping[str, Table], markdown: bool = False) -> str:
    """All tables, separated by blank lines; the terminal form ends with a legend for ``*``."""
    text = "\n\n".join(format_table(t, markdown) for t in tables.values())
    legend = ("Best value of each column per cell in **bold** (lower is better)." if markdown
              else "* best value of the column in its cell (lower is better)")
    return f"{text}\n\n{legend}\n"


# ----------------------------------------------------------------------------
# Reference rows: chance and zero motion
# ----------------------------------------------------------------------------
REFERENCES_TITLE = "References (same groups, same alignment)"
#: Second entropy word of the chance stream, so it never coincides with another use of the seed.
_CHANCE_STREAM = 0x43484E43


def _label(method: str) -> str:
    return METHOD_LABELS.get(method) or REFERENCE_LABELS[method]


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
            ate, are = pose_errors(reference_poses(kind, truth, rng), truth)
            out.append({**{k: g[k] for k in ("group", "size", "space_id", "pano_ids", "fully_connected",
                                             "connectivity_percent")},
                        "method": kind, "ate_m": [float(v) for v in ate], "are_deg": [float(v) for v in are]})
    return out


def build_reference_table(ref_records: Sequence[Mapping[str, Any]]) -> Table:
    """Group size x reference (:data:`REFERENCES`) of :func:`reference_records`; no best marks."""
    rows: list[Row] = []
    for n in sorted({r["size"] for r in ref_records}):
        for kind in REFERENCES:
            mine = [r for r in ref_records if r["size"] == n and r["method"] == kind]
            if mine:
                rows.append(Row((_size_name(n),), kind, OURS, len(mine), _stats(mine)))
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
                                                    "stats": _stats(mine)}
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


# ----------------------------------------------------------------------------
# How far from noise: differences between methods with a bootstrap interval over homes
# ----------------------------------------------------------------------------
#: Bootstrap resamples and interval level of :func:`bootstrap_differences`.
BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_LEVEL = 0.95
#: Fewest homes for which an interval over homes is reported (one home has no spread to resample).
MIN_BOOTSTRAP_HOMES = 2


@dataclass
class Difference:
    """``stat(reference) - stat(baseline)`` of one metric on the groups of one size.

    Attributes:
        size: group size.
        baseline: the method subtracted (one of :data:`METHODS`).
        metric: ``"are_deg"`` or ``"ate_m"``; ``stat``: ``"mean"`` or ``"median"`` of the pooled
            per-panorama errors (the tables' statistics).
        value: the difference on the evaluated groups (negative: the reference is better).
        low, high: the bootstrap percentile interval of the difference (level ``level``);
            ``None`` when the groups come from fewer than :data:`MIN_BOOTSTRAP_HOMES` homes
            (resampling one home gives the same value every time: no interval exists).
        homes, groups: the resampling units (homes: the tour of each space) and the groups.
    """

    size: int
    baseline: str
    metric: str
    stat: str
    value: float
    low: float | None
    high: float | None
    level: float
    homes: int
    groups: int

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def _home(space_id: str) -> str:
    return space_id.split("/")[0]


def _weighted_stat(values: np.ndarray, unit: np.ndarray, counts: np.ndarray, stat: str) -> np.ndarray:
    """``stat`` of ``values [P]`` repeated ``counts[r, unit[p]]`` times, for every resample ``r``.

    The median is numpy's (mean of the two middle values of an even count), computed on the
    sorted values with cumulative weights instead of materialising the repeats.
    """
    w = counts[:, unit].astype(np.float64)  # [R, P]
    if stat == "mean":
        return (w * values).sum(1) / w.sum(1)
    order = np.argsort(values, kind="stable")
    v, cw = values[order], np.cumsum(w[:, order], axis=1)
    total = cw[:, -1:]
    # The sorted repeats' element j is the first value whose cumulative weight exceeds j.
    lo = (cw <= (total - 1) // 2).sum(1)
    hi = (cw <= total // 2).sum(1)
    return 0.5 * (v[lo] + v[hi])


def _paired_bootstrap(
    pairs: Sequence[tuple[int, str, Sequence[Mapping[str, Any]], Sequence[Mapping[str, Any]]]],
    resamples: int,
    level: float,
    seed: int,
) -> list[Difference]:
    """The bootstrap behind :func:`bootstrap_differences` and :func:`compare_runs`.

    ``pairs`` holds ``(size, label, a, b)``: records ``a`` and ``b`` of the same groups of one
    size (in the same order after sorting by group). One resampling of homes per size is shared
    by all the pairs of that size, so the rows of one size are drawn from the same resamples.
    """
    rng = np.random.default_rng(seed)
    out: list[Difference] = []
    for n in dict.fromkeys(size for size, *_ in pairs):
        of_size = [(label, sorted(a, key=_group_key), sorted(b, key=_group_key)) for size, label, a, b in pairs
                   if size == n]
        first = of_size[0][1]
        homes = sorted({_home(r["space_id"]) for r in first})
        index = {h: i for i, h in enumerate(homes)}
        counts = rng.multinomial(len(homes), np.full(len(homes), 1.0 / len(homes)), size=resamples)  # [R, H]
        unit = np.concatenate([np.full(r["size"], index[_home(r["space_id"])]) for r in first])  # [P]
        for label, a_recs, b_recs in of_size:
            for metric in METRICS:
                a = np.concatenate([np.asarray(r[metric], dtype=np.float64) for r in a_recs])  # [P]
                b = np.concatenate([np.asarray(r[metric], dtype=np.float64) for r in b_recs])
                for stat in ("mean", "median"):
                    f = np.mean if stat == "mean" else np.median
                    lo = hi = None
                    if len(homes) >= MIN_BOOTSTRAP_HOMES:
                        diffs = _weighted_stat(a, unit, counts, stat) - _weighted_stat(b, unit, counts, stat)
                        lo, hi = (float(q) for q in np.quantile(diffs, [(1 - level) / 2, (1 + level) / 2]))
                    out.append(Difference(n, label, metric, stat, float(f(a) - f(b)), lo, hi, level,
                                          len(homes), len(a_recs)))
    return out


def _by_size_and_method(records: Iterable[Mapping[str, Any]]) -> dict[tuple[int, str], list[Mapping[str, Any]]]:
    by: dict[tuple[int, str], list[Mapping[str, Any]]] = defaultdict(list)
    for r in records:
        by[(r["size"], r["method"])].append(r)
    return by


def bootstrap_differences(
    records: Sequence[Mapping[str, Any]],
    reference: str = "graphcovis",
    resamples: int = BOOTSTRAP_RESAMPLES,
    level: float = BOOTSTRAP_LEVEL,
    seed: int = 0,
) -> list[Difference]:
    """``reference`` minus every other method, per group size, metric and statistic, with a
    bootstrap interval over homes.

    Each resample draws the homes of a size with replacement and pools the per-panorama errors
    of all their groups, the same groups for both methods (a paired comparison). An interval
    that contains 0 means the evaluated groups cannot tell the two methods apart on that measure.

    Args:
        records: :func:`make_record` dicts of every method on every group.
        reference: the method compared (default Graph-CoVis).
        resamples, level: bootstrap resamples and interval level.
        seed: seeds the resampling (the result is a pure function of the arguments).

    Returns:
        :class:`Difference` rows, by size, then baseline, metric and statistic.
    """
    methods = check_same_groups(records)
    if reference not in methods:
        return []
    by = _by_size_and_method(records)
    pairs = [(n, base, by[(n, reference)], by[(n, base)])
             for n in sorted({r["size"] for r in records}) for base in methods if base != reference]
    return _paired_bootstrap(pairs, resamples, level, seed)


def compare_runs(
    before: Sequence[Mapping[str, Any]],
    after: Sequence[Mapping[str, Any]],
    resamples: int = BOOTSTRAP_RESAMPLES,
    level: float = BOOTSTRAP_LEVEL,
    seed: int = 0,
) -> list[Difference]:
    """Each method's ``after`` minus its ``before`` on the same groups, with a bootstrap interval
    over homes: two benchmark runs (e.g. two checkpoint pairs) compared method by method.

    The rows are :class:`Difference` rows whose ``baseline`` names the method compared with
    itself; a negative value means the ``after`` run has the lower error. Resampling is as in
    :func:`bootstrap_differences` (paired: the same homes and groups in both runs).

    Args:
        before, after: :func:`make_record` dicts of the two runs, each evaluated exactly once on
            the same groups by every method present in both.
        resamples, level, seed: as in :func:`bootstrap_differences`.

    Raises:
        ValueError: the runs share no method, or were evaluated on different groups (the
            message names a group).
    """
    m_before, m_after = check_same_groups(before), check_same_groups(after)
    methods = [m for m in m_before if m in m_after]
    if not methods:
        raise ValueError(f"the runs share no method (before: {m_before}, after: {m_after})")
    a_keys = {_group_key(r) for r in after if r["method"] == methods[0]}
    b_keys = {_group_key(r) for r in before if r["method"] == methods[0]}
    if a_keys != b_keys:
        diff = sorted(a_keys ^ b_keys)[0]
        raise ValueError(f"the runs were evaluated on different groups, e.g. group {diff[0]} ({diff[2]}, "
                         f"{', '.join(diff[3])})")
    by_b, by_a = _by_size_and_method(before), _by_size_and_method(after)
    pairs = [(n, m, by_a[(n, m)], by_b[(n, m)]) for n in sorted({k[1] for k in a_keys}) for m in methods]
    return _paired_bootstrap(pairs, resamples, level, seed)


def format_differences(
    rows: Sequence[Difference],
    reference: str = "graphcovis",
    markdown: bool = False,
    runs: tuple[str, str] | None = None,
) -> str:
    """The differences as a table: one line per size and baseline, ``value [low, high]`` per
    measure; a ``✓`` (markdown) or ``<`` marks an interval entirely below 0, ``✗`` / ``>``
    entirely above.

    ``runs=(before, after)`` formats :func:`compare_runs` rows instead: one line per size and
    method, titled ``after minus before`` with the two runs' names.
    """
    if not rows:
        return ""
    cols = [(m, s) for m in METRICS for s in ("mean", "median")]
    level = rows[0].level
    interval = f"{100 * level:.0f}% bootstrap interval over homes"
    if runs is None:
        ref = METHOD_LABELS[reference]
        title = f"{ref} minus each baseline ({interval}; negative: {ref} lower)"
        column, lower, higher = "Baseline", "reference lower", "baseline lower"
    else:
        title = f"{runs[1]} minus {runs[0]}, each method ({interval}; negative: {runs[1]} lower)"
        column, lower, higher = "Method", f"{runs[1]} lower", f"{runs[0]} lower"
    head = ["Group size", "Homes", "Groups", column,
            *[f"{'ARE' if m == 'are_deg' else 'ATE'} {s} ({'°' if m == 'are_deg' else 'm'})" for m, s in cols]]
    cell: dict[tuple, Difference] = {(d.size, d.baseline, d.metric, d.stat): d for d in rows}
    body = []
    for n, base in dict.fromkeys((d.size, d.baseline) for d in rows):
        first = cell[(n, base, *cols[0])]
        nums = []
        for m, s in cols:
            d = cell[(n, base, m, s)]
            digits = 2 if m == "are_deg" else 3
            if d.low is None or d.high is None:
                nums.append(f"{d.value:+.{digits}f} [n/a]")
                continue
            mark = ("✓" if markdown else "<") if d.high < 0 else ("✗" if markdown else ">") if d.low > 0 else ""
            nums.append(f"{d.value:+.{digits}f} [{d.low:+.{digits}f}, {d.high:+.{digits}f}]{mark}")
        body.append([_size_name(n), str(first.homes), str(first.groups), METHOD_LABELS[base], *nums])
    if markdown:
        lines = [f"### {title}", "", "| " + " | ".join(head) + " |",
                 "|" + "|".join(" --- " if i < 4 else " ---: " for i in range(len(head))) + "|"]
        return "\n".join(lines + ["| " + " | ".join(r) + " |" for r in body])
    widths = [max(len(h), *(len(r[i]) for r in body)) for i, h in enumerate(head)]

    def line(cells: Sequence[str]) -> str:
        return "  ".join(c.rjust(w) if i >= 4 else c.ljust(w) for i, (c, w) in enumerate(zip(cells, widths)))

    legend = f"< interval below 0 ({lower}), > above 0 ({higher})"
    if any(d.low is None for d in rows):
        legend += f"; n/a: fewer than {MIN_BOOTSTRAP_HOMES} homes, no interval over homes"
    return "\n".join([title, line(head), line(["-" * w for w in widths]), *map(line, body), legend])


# ----------------------------------------------------------------------------
# The paper's published numbers (ZInD test split)
# ----------------------------------------------------------------------------
def _paper(groups: int, rows: Mapping[str, tuple[float, ...]]) -> dict[tuple, dict[str, Any]]:
    return {m: {"groups": groups, "stats": {
        "are_deg": dict(zip(STATS, v[:3])), "ate_m": dict(zip(STATS, v[3:]))}} for m, v in rows.items()}


def _cell(keys: tuple[str, ...], groups: int, greedy, pgo, gc) -> dict[tuple, dict[str, Any]]:
    return {(*keys, m): v for m, v in _paper(groups, {"greedy": greedy, "pgo": pgo, "graphcovis": gc}).items()}


# (ARE mean, median, std in degrees, ATE mean, median, std in metres), transcribed from the
# Graph-CoVis paper: Table 1 (by size), Table 2 (fully / partially; #Test), supplementary
# Table 1 (connectivity %; #Test). tests/benchmarks/test_tables.py checks them against the .tex.
_THREE_PARTIAL = ((7.849, 1.991, 18.743, 0.308, 0.095, 0.641), (15.744, 7.971, 21.691, 0.685, 0.283, 1.218),
                  (5.362, 1.364, 15.923, 0.340, 0.124, 0.993))
_THREE_FULL = ((2.423, 1.007, 10.944, 0.084, 0.051, 0.205), (2.612, 0.948, 11.386, 0.084, 0.046, 0.228),
               (1.856, 0.833, 8.706, 0.069, 0.037, 0.208))
_FOUR_PARTIAL = ((6.776, 1.671, 21.307, 0.267, 0.089, 0.638), (16.573, 6.070, 25.851, 0.585, 0.215, 1.061),
                 (9.008, 1.403, 25.240, 0.386, 0.137, 0.811))
_FOUR_FULL = ((3.199, 1.069, 15.071, 0.111, 0.064, 0.256), (3.429, 1.045, 13.949, 0.127, 0.056, 0.319),
              (1.754, 0.870, 7.397, 0.095, 0.052, 0.226))
_FIVE_PARTIAL = ((4.996, 1.575, 16.529, 0.210, 0.095, 0.459), (16.371, 6.528, 23.914, 0.518, 0.229, 0.838),
                 (4.713, 1.320, 13.568, 0.246, 0.126, 0.462))
_FIVE_FULL = ((2.584, 1.107, 11.986, 0.120, 0.070, 0.244), (3.368, 1.028, 12.599, 0.139, 0.063, 0.367),
              (2.433, 0.948, 10.915, 0.128, 0.064, 0.319))

#: The paper's ZInD test numbers by table, keyed by ``(*cell keys, method)``.
PAPER: dict[str, dict[tuple, dict[str, Any]]] = {
    "by_size": {
        **_cell(("Three",), 1255, (2.648, 1.028, 11.425, 0.093, 0.052, 0.244),
                (3.156, 0.984, 12.272, 0.109, 0.047, 0.354), (2.001, 0.845, 9.146, 0.081, 0.038, 0.292)),
        **_cell(("Four",), 545, (3.908, 1.161, 16.557, 0.142, 0.068, 0.370),
                (6.034, 1.310, 17.773, 0.218, 0.067, 0.581), (3.192, 0.941, 13.359, 0.153, 0.061, 0.430)),
        **_cell(("Five",), 352, (3.490, 1.257, 13.928, 0.154, 0.078, 0.344),
                (8.281, 1.715, 18.830, 0.282, 0.089, 0.619), (3.294, 1.073, 12.037, 0.172, 0.082, 0.384)),
    },
    "by_connection": {
        **_cell(("Three", "Partially"), 52, *_THREE_PARTIAL),
        **_cell(("Three", "Fully"), 1203, *_THREE_FULL),
        **_cell(("Four", "Partially"), 108, *_FOUR_PARTIAL),
        **_cell(("Four", "Fully"), 437, *_FOUR_FULL),
        **_cell(("Five", "Partially"), 133, *_FIVE_PARTIAL),
        **_cell(("Five", "Fully"), 219, *_FIVE_FULL),
    },
    "by_connectivity": {
        **_cell(("Three", "66%"), 52, *_THREE_PARTIAL),
        **_cell(("Three", "100%"), 1203, *_THREE_FULL),
        **_cell(("Four", "50%"), 3, (53.348, 34.067, 60.672, 1.908, 1.642, 1.856),
                (51.777, 25.058, 59.321, 1.614, 0.867, 1.936), (45.675, 27.136, 57.675, 2.638, 2.113, 2.478)),
        **_cell(("Four", "66%"), 38, (7.048, 1.920, 22.248, 0.248, 0.099, 0.598),
                (21.626, 8.032, 28.184, 0.671, 0.277, 1.156), (10.694, 2.099, 25.795, 0.391, 0.166, 0.567)),
        **_cell(("Four", "83%"), 67, (4.536, 1.413, 13.568, 0.204, 0.081, 0.418),
                (12.131, 4.962, 19.478, 0.490, 0.180, 0.910), (6.411, 1.204, 20.784, 0.282, 0.110, 0.603)),
        **_cell(("Four", "100%"), 437, *_FOUR_FULL),
        **_cell(("Five", "50%"), 3, (2.739, 2.472, 2.053, 0.140, 0.115, 0.083),
                (26.961, 5.718, 35.364, 0.830, 0.559, 0.777), (8.262, 1.046, 10.001, 0.504, 0.418, 0.412)),
        **_cell(("Five", "60%"), 14, (10.203, 2.961, 18.762, 0.539, 0.145, 0.994),
                (27.103, 12.960, 34.467, 0.810, 0.478, 0.956), (9.439, 3.542, 18.216, 0.528, 0.217, 0.924)),
        **_cell(("Five", "70%"), 26, (8.096, 2.114, 26.835, 0.196, 0.132, 0.212),
                (20.244, 11.380, 23.232, 0.721, 0.267, 1.190), (8.303, 1.889, 17.971, 0.341, 0.162, 0.627)),
        **_cell(("Five", "80%"), 44, (4.155, 1.211, 14.433, 0.169, 0.080, 0.285),
                (18.725, 8.783, 24.781, 0.471, 0.232, 0.658), (3.311, 1.236, 13.439, 0.181, 0.106, 0.218)),
        **_cell(("Five", "90%"), 46, (2.611, 1.516, 7.474, 0.160, 0.078, 0.408),
                (7.975, 3.258, 13.829, 0.339, 0.138, 0.639), (2.354, 1.022, 6.865, 0.151, 0.098, 0.181)),
        **_cell(("Five", "100%"), 219, *_FIVE_FULL),
    },
}


# ----------------------------------------------------------------------------
# Feature matching: how often it was used
# ----------------------------------------------------------------------------
def matching_summary(records: Sequence[Mapping[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per group size (``"3"``, ...) and ``"all"``: how often feature matching contributed.

    Reads the ``matching_contributed`` field of the ``hybrid`` records (a match factor was added to
    Graph-CoVis's poses) and the ``connected`` field of the ``matches`` records (panoramas that match
    factors connect to the origin).

    Returns:
        ``{size: {"groups", "hybrid_contributed", "hybrid_contributed_share",
        "matches_fully_connected", "matches_fully_connected_share"}}``; empty without those records.
    """
    out: dict[str, dict[str, Any]] = {}
    hyb = [r for r in records if r["method"] == "hybrid"]
    mat = {_group_key(r): r for r in records if r["method"] == "matches"}
    if not hyb:
        return out
    for key in [*sorted({r["size"] for r in hyb}), "all"]:
        sel = [r for r in hyb if key == "all" or r["size"] == key]
        contributed = sum(bool(r.get("matching_contributed")) for r in sel)
        full = sum(all(mat[_group_key(r)].get("connected", [])) for r in sel if _group_key(r) in mat)
        out[str(key)] = {"groups": len(sel), "hybrid_contributed": contributed,
                         "hybrid_contributed_share": contributed / len(sel) if sel else 0.0,
                         "matches_fully_connected": full,
                         "matches_fully_connected_share": full / len(sel) if sel else 0.0}
    return out


def format_matching_summary(summary: Mapping[str, Mapping[str, Any]], markdown: bool = False) -> str:
    """:func:`matching_summary` as a small table (empty string when there is none)."""
    if not summary:
        return ""
    head = ["Group size", "Groups", "Matching contributed (Hybrid)", "Fully connected by matches"]
    body = [[_size_name(int(k)) if k != "all" else "all", str(v["groups"]),
             f"{v['hybrid_contributed']} ({100 * v['hybrid_contributed_share']:.0f}%)",
             f"{v['matches_fully_connected']} ({100 * v['matches_fully_connected_share']:.0f}%)"]
            for k, v in summary.items()]
    title = "Share of groups where feature matching contributed"
    if markdown:
        return "\n".join([f"### {title}", "", "| " + " | ".join(head) + " |", "| --- | ---: | ---: | ---: |",
                          *("| " + " | ".join(r) + " |" for r in body)])
    widths = [max(len(h), *(len(r[i]) for r in body)) for i, h in enumerate(head)]
    return "\n".join([title, *("  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(row, widths)))
                               for row in [head, ["-" * w for w in widths], *body])])
