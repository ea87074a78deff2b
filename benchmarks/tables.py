r"""The paper's three result tables, built from per-group records (pure logic, no models).

A *record* is one method's result on one group (:func:`make_record`): the group's identity
(size, space, panoramas), its ground-truth connectivity (a pair is connected when its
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

Beyond the paper, :func:`benchmarks.differences.bootstrap_differences` says how far a difference between two methods
is from noise: Graph-CoVis minus each baseline, per group size, with a bootstrap interval that
resamples *homes* (groups of one home share its layout, so they are not independent).
:func:`~benchmarks.differences.compare_runs` does the same for two runs of the benchmark on the same groups (e.g. two
checkpoint pairs), method by method; ``python -m benchmarks.compare`` prints it.

Reference rows (:data:`~benchmarks.records.REFERENCES`) say what no skill scores on the same groups, errors taken
by the same :func:`~graph_covis_pyg.metrics.pose_errors` alignment: *chance*
(:func:`benchmarks.references.reference_poses`: yaw uniform in ``[-180°, 180°)``, position uniform in the bounding box
of the group's true positions, seeded from the benchmark seed and the group index) and *zero
motion* (every panorama at the origin with yaw 0). They are tabulated apart from the methods
(:mod:`benchmarks.references`), never
in the method tables or the bootstrap comparisons.
"""
from __future__ import annotations

from collections import defaultdict
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from benchmarks.paper_numbers import PAPER, PAPER_SOURCE
from benchmarks.records import (
    ALL_METHODS,
    MATCHING_METHODS,
    METHOD_LABELS,
    METHODS,
    METRIC_NAMES,
    METRICS,
    OURS,
    PAPER_METHODS,
    STATS,
    Row,
    Table,
    check_same_groups,
    connectivity_bucket,
    group_key,
    label_of,
    make_record,
    size_name,
    stats_of,
)

__all__ = [
    "METHODS",
    "ALL_METHODS",
    "METHOD_LABELS",
    "MATCHING_METHODS",
    "PAPER_METHODS",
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
    "matching_summary",
    "format_matching_summary",
]


# ----------------------------------------------------------------------------
# Tables
# ----------------------------------------------------------------------------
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
            if not all(m in r.stats for r in cell):  # type: ignore[operator]
                continue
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
            rows.append(Row(keys, m, OURS, len(mine), stats_of(mine)))
        if paper is not None:
            for m in PAPER_METHODS:
                entry = paper.get((*keys, m))
                if entry is not None:
                    rows.append(Row(keys, m, PAPER_SOURCE, entry.get("groups"), entry.get("stats")))
    _mark_best(rows)
    return Table(name, title, key_names, rows)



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
        return ((r["size"],), (size_name(r["size"]),))

    def by_connection(r):
        full = r["fully_connected"]
        return ((r["size"], full), (size_name(r["size"]), "Fully" if full else "Partially"))

    def by_connectivity(r):
        k, label = connectivity_bucket(r["size"], r["connectivity_percent"])
        return ((r["size"], k), (size_name(r["size"]), label))

    return {
        "by_size": _build("by_size", "ARE, ATE and RRE by group size", ("Group size",),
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
def _metrics_of(table: Table) -> list[str]:
    """The metrics some row of ``table`` has (RRE is absent from the paper's rows and old results)."""
    return [m for m in METRICS if any(r.stats is not None and m in r.stats for r in table.rows)]


def _cells_of(table: Table, markdown: bool) -> tuple[list[str], list[list[str]]]:
    paper = any(r.source != OURS for r in table.rows)
    metrics = _metrics_of(table)
    heads = [f"{METRIC_NAMES[m][0]} {s} ({METRIC_NAMES[m][1]})" for m in metrics for s in STATS]
    head = [*table.key_names, "#Groups", "Method", *(["Source"] if paper else []), *heads]
    body = []
    prev: tuple[str, ...] | None = None
    for r in table.rows:
        # Repeat a key only where it changes, as the paper's merged cells read.
        keys = [k if prev is None or r.keys[: i + 1] != prev[: i + 1] else "" for i, k in enumerate(r.keys)]
        prev = r.keys
        nums = []
        for m in metrics:
            for s in STATS:
                if r.stats is None or m not in r.stats:
                    nums.append("")
                    continue
                v = f"{r.stats[m][s]:.3f}"
                if f"{m}.{s}" in r.best:
                    v = f"**{v}**" if markdown else f"{v}*"
                nums.append(v)
        src = [r.source] if paper else []
        body.append([*keys, "" if r.groups is None else str(r.groups), label_of(r.method), *src, *nums])
    return head, body


def format_table(table: Table, markdown: bool = False) -> str:
    """The table as GitHub markdown (best values in bold) or aligned text (best marked ``*``)."""
    head, body = _cells_of(table, markdown)
    first_numeric = len(head) - len(STATS) * len(_metrics_of(table))
    if markdown:
        lines = [f"### {table.title}", "", "| " + " | ".join(head) + " |",
                 "|" + "|".join(" --- " if i < first_numeric else " ---: " for i in range(len(head))) + "|"]
        lines += ["| " + " | ".join(row) + " |" for row in body]
        return "\n".join(lines)
    widths = [max(len(h), *(len(row[i]) for row in body)) if body else len(h) for i, h in enumerate(head)]
    numeric = range(first_numeric, len(head))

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
# Feature matching: how often it was used
# ----------------------------------------------------------------------------
def matching_summary(records: Sequence[Mapping[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per group size (``"3"``, ...) and ``"all"``: how often feature matching contributed.

    Reads the ``matching_contributed`` field of the ``hybrid`` records (a match factor was added to
    Graph-CoVis's poses), the ``connected`` field of the ``matches`` records (panoramas that match
    factors connect to the origin) and, for the ``geometric`` records, what fixed each pose
    (``rotation_cue``, ``position_cue``, ``scale_cue``) and the share of pairs whose relative
    rotation error is within 2°.

    Returns:
        ``{size: {"groups", "hybrid_contributed", "hybrid_contributed_share",
        "matches_fully_connected", "matches_fully_connected_share"}}``, plus with ``geometric``
        records ``"geometric_rotation"`` (cue -> share of panoramas), ``"geometric_position_matches"``
        (share of panoramas placed by matches), ``"geometric_scale_floor"`` (share of groups whose
        scale came from the floor: matched floor points or floor lines), ``"geometric_lengths"``
        (``{"floor points", "floor lines"}`` -> share of the pairs with a match direction whose
        length came from it), ``"geometric_model_trusted"`` (share of panoramas where the
        matches confirmed the learned model and it was trusted), ``"geometric_layout_model"`` (share
        of groups where the layout check kept the model's poses) and ``"geometric_rre_within_2deg"`` (share of pairs); empty
        without those records.
    """
    out: dict[str, dict[str, Any]] = {}
    hyb = [r for r in records if r["method"] == "hybrid"]
    mat = {group_key(r): r for r in records if r["method"] == "matches"}
    geo = [r for r in records if r["method"] == "geometric"]
    sizes = sorted({r["size"] for r in (*hyb, *geo)})
    if not sizes:
        return out
    for key in [*sizes, "all"]:
        sel = [r for r in hyb if key == "all" or r["size"] == key]
        contributed = sum(bool(r.get("matching_contributed")) for r in sel)
        full = sum(all(mat[group_key(r)].get("connected", [])) for r in sel if group_key(r) in mat)
        row: dict[str, Any] = {"groups": len(sel), "hybrid_contributed": contributed,
                               "hybrid_contributed_share": contributed / len(sel) if sel else 0.0,
                               "matches_fully_connected": full,
                               "matches_fully_connected_share": full / len(sel) if sel else 0.0}
        gsel = [r for r in geo if key == "all" or r["size"] == key]
        if gsel:
            rot = [c for r in gsel for c in r.get("rotation_cue", [])]
            pos = [c for r in gsel for c in r.get("position_cue", [])]
            trust = [bool(t) for r in gsel for t in r.get("model_trusted", [])]
            rre = np.concatenate([np.asarray(r.get("rre_deg", []), dtype=np.float64) for r in gsel])
            dirs = sum(len(r.get("match_directions", [])) for r in gsel)
            row.update({"groups": len(sel) or len(gsel),
                        "geometric_rotation": {c: rot.count(c) / len(rot) for c in sorted(set(rot))} if rot else {},
                        "geometric_position_matches": pos.count("matches") / len(pos) if pos else 0.0,
                        "geometric_scale_floor": sum(r.get("scale_cue") == "floor" for r in gsel) / len(gsel),
                        "geometric_lengths": {k: sum(len(r.get(f, [])) for r in gsel) / dirs if dirs else 0.0
                                              for k, f in (("floor points", "floor_lengths"),
                                                           ("floor lines", "line_lengths"))},
                        "geometric_layout_model": sum(r.get("layout") == "model" for r in gsel) / len(gsel),
                        "geometric_model_trusted": sum(trust) / len(trust) if trust else 0.0,
                        "geometric_rre_within_2deg": float(np.mean(rre < 2.0)) if len(rre) else 0.0})
        out[str(key)] = row
    return out


def format_matching_summary(summary: Mapping[str, Mapping[str, Any]], markdown: bool = False) -> str:
    """:func:`matching_summary` as a small table (empty string when there is none)."""
    if not summary:
        return ""
    head = ["Group size", "Groups", "Matching contributed (Hybrid)", "Fully connected by matches"]
    body = [[size_name(int(k)) if k != "all" else "all", str(v["groups"]),
             f"{v['hybrid_contributed']} ({100 * v['hybrid_contributed_share']:.0f}%)",
             f"{v['matches_fully_connected']} ({100 * v['matches_fully_connected_share']:.0f}%)"]
            for k, v in summary.items()]
    if any("geometric_rotation" in v for v in summary.values()):
        head += ["Geometric: yaw by lines+matches / lines+model / other", "model trusted", "placed by matches",
                 "scale from floor", "lengths by floor points / floor lines", "layout kept model", "pairs RRE < 2°"]
        for row, v in zip(body, summary.values()):
            rot = v.get("geometric_rotation", {})
            other = max(1.0 - rot.get("lines+matches", 0.0) - rot.get("lines+model", 0.0), 0.0)
            row += [f"{100 * rot.get('lines+matches', 0.0):.0f}% / {100 * rot.get('lines+model', 0.0):.0f}% / "
                    f"{100 * other:.0f}%", f"{100 * v.get('geometric_model_trusted', 0.0):.0f}%",
                    f"{100 * v.get('geometric_position_matches', 0.0):.0f}%",
                    f"{100 * v.get('geometric_scale_floor', 0.0):.0f}%",
                    " / ".join(f"{100 * x:.0f}%" for x in v.get("geometric_lengths", {}).values()) or "-",
                    f"{100 * v.get('geometric_layout_model', 0.0):.0f}%",
                    f"{100 * v.get('geometric_rre_within_2deg', 0.0):.0f}%"]
    title = "Share of groups where feature matching contributed"
    if markdown:
        return "\n".join([f"### {title}", "", "| " + " | ".join(head) + " |", "| --- |" + " ---: |" * (len(head) - 1),
                          *("| " + " | ".join(r) + " |" for r in body)])
    widths = [max(len(h), *(len(r[i]) for r in body)) for i, h in enumerate(head)]
    return "\n".join([title, *("  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(row, widths)))
                               for row in [head, ["-" * w for w in widths], *body])])
