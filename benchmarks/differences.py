"""How far from noise: differences between methods, and between two runs, with a bootstrap
interval over homes (groups of one home share its layout, so they are not independent)."""
from __future__ import annotations

import dataclasses
from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from benchmarks.records import METHOD_LABELS, METRIC_NAMES, METRICS, SNAPPED_METHODS, check_same_groups, group_key, size_name
from graph_covis_pyg.methods import SNAPPED as _SNAPPED

__all__ = ["BOOTSTRAP_RESAMPLES", "BOOTSTRAP_LEVEL", "MIN_BOOTSTRAP_HOMES", "Difference", "bootstrap_differences",
           "compare_runs", "format_differences", "snap_differences"]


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
        of_size = [(label, sorted(a, key=group_key), sorted(b, key=group_key)) for size, label, a, b in pairs
                   if size == n]
        first = of_size[0][1]
        homes = sorted({_home(r["space_id"]) for r in first})
        index = {h: i for i, h in enumerate(homes)}
        counts = rng.multinomial(len(homes), np.full(len(homes), 1.0 / len(homes)), size=resamples)  # [R, H]
        for label, a_recs, b_recs in of_size:
            for metric in [m for m in METRICS if all(m in r for r in (*a_recs, *b_recs))]:
                # the home of each value: per panorama (ARE, ATE) or per pair (RRE)
                unit = np.concatenate([np.full(len(r[metric]), index[_home(r["space_id"])]) for r in a_recs])  # [P]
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
    baselines: Sequence[str] | None = None,
) -> list[Difference]:
    """``reference`` minus every other method (those without the Manhattan snap: :func:`snap_differences`
    compares each snapped method with itself), or minus each of ``baselines`` present, per group
    size, metric and statistic, with a bootstrap interval over homes.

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
    others = [b for b in methods if b != reference and b not in SNAPPED_METHODS] if baselines is None \
        else [b for b in baselines if b in methods and b != reference]
    pairs = [(n, base, by[(n, reference)], by[(n, base)])
             for n in sorted({r["size"] for r in records}) for base in others]
    return _paired_bootstrap(pairs, resamples, level, seed) if pairs else []


def snap_differences(
    records: Sequence[Mapping[str, Any]],
    resamples: int = BOOTSTRAP_RESAMPLES,
    level: float = BOOTSTRAP_LEVEL,
    seed: int = 0,
) -> list[Difference]:
    """Each Manhattan-snapped method minus the same method without the snap (``baseline`` names
    the snapped method), per group size, metric and statistic, with a bootstrap interval over
    homes as in :func:`bootstrap_differences` (negative: the snap lowers the error)."""
    methods = check_same_groups(records)
    by = _by_size_and_method(records)
    base = {m: _SNAPPED[m].base for m in methods if m in SNAPPED_METHODS}
    pairs = [(n, m, by[(n, m)], by[(n, base[m])])
             for n in sorted({r["size"] for r in records}) for m in base if base[m] in methods]
    return _paired_bootstrap(pairs, resamples, level, seed) if pairs else []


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
    a_keys = {group_key(r) for r in after if r["method"] == methods[0]}
    b_keys = {group_key(r) for r in before if r["method"] == methods[0]}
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
    snap: bool = False,
) -> str:
    """The differences as a table: one line per size and baseline, ``value [low, high]`` per
    measure; a ``✓`` (markdown) or ``<`` marks an interval entirely below 0, ``✗`` / ``>``
    entirely above.

    ``runs=(before, after)`` formats :func:`compare_runs` rows instead: one line per size and
    method, titled ``after minus before`` with the two runs' names; ``snap=True`` formats
    :func:`snap_differences` rows (each snapped method minus itself without the snap).
    """
    if not rows:
        return ""
    present = {d.metric for d in rows}
    cols = [(m, s) for m in METRICS if m in present for s in ("mean", "median")]
    level = rows[0].level
    interval = f"{100 * level:.0f}% bootstrap interval over homes"
    if snap:
        title = f"Each method with the Manhattan snap minus without ({interval}; negative: the snap lower)"
        column, lower, higher = "Method", "snap lower", "no snap lower"
    elif runs is None:
        ref = METHOD_LABELS[reference]
        title = f"{ref} minus each baseline ({interval}; negative: {ref} lower)"
        column, lower, higher = "Baseline", "reference lower", "baseline lower"
    else:
        title = f"{runs[1]} minus {runs[0]}, each method ({interval}; negative: {runs[1]} lower)"
        column, lower, higher = "Method", f"{runs[1]} lower", f"{runs[0]} lower"
    head = ["Group size", "Homes", "Groups", column,
            *[f"{METRIC_NAMES[m][0]} {s} ({METRIC_NAMES[m][1]})" for m, s in cols]]
    cell: dict[tuple, Difference] = {(d.size, d.baseline, d.metric, d.stat): d for d in rows}
    body = []
    for n, base in dict.fromkeys((d.size, d.baseline) for d in rows):
        first = cell[(n, base, *cols[0])]
        nums = []
        for m, s in cols:
            d = cell[(n, base, m, s)]
            digits = 3 if m == "ate_m" else 2
            if d.low is None or d.high is None:
                nums.append(f"{d.value:+.{digits}f} [n/a]")
                continue
            mark = ("✓" if markdown else "<") if d.high < 0 else ("✗" if markdown else ">") if d.low > 0 else ""
            nums.append(f"{d.value:+.{digits}f} [{d.low:+.{digits}f}, {d.high:+.{digits}f}]{mark}")
        body.append([size_name(n), str(first.homes), str(first.groups), METHOD_LABELS[base], *nums])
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

