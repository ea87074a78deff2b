"""Table logic of the benchmark on hand-made per-group records."""
from __future__ import annotations

import re
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
if str(REPO) not in sys.path:  # benchmarks/ is a repo-root folder, not an installed package
    sys.path.insert(0, str(REPO))

from benchmarks.differences import _weighted_stat, bootstrap_differences, compare_runs, format_differences  # noqa: E402
from benchmarks.references import (  # noqa: E402
    REFERENCE_LABELS,
    REFERENCES,
    REFERENCES_TITLE,
    build_reference_table,
    format_references,
    reference_poses,
    reference_records,
    references_by_size,
)
from benchmarks.tables import (  # noqa: E402
    METHOD_LABELS,
    PAPER,
    PAPER_SOURCE,
    build_tables,
    check_same_groups,
    connectivity_bucket,
    format_table,
    make_record,
)
from benchmarks.tables import PAPER_METHODS as METHODS  # noqa: E402  (records of the paper's three methods)

PAPER_TEX = REPO / "../shared/papers/graph-covis.tex"


def _group(k, n, full, pct, errors):
    """Records of the three methods on group ``k``; ``errors[m] = (ate list, are list)``."""
    return [
        make_record(m, k, f"space{k}", [f"p{i}" for i in range(n)], full, pct, *errors[m])
        for m in METHODS
    ]


def _const(n, ate, are):
    return ([ate] * n, [are] * n)


@pytest.fixture
def records():
    """Four groups of 3 (one partially connected, 2 of 3 pairs) and two of 4 (one at 5/6).

    Graph-CoVis is best in rotation on groups of 3, Greedy best in translation; on groups of 4
    PGO is best everywhere.
    """
    recs = []
    for k in range(3):  # fully connected triplets
        recs += _group(k, 3, True, 100.0, {
            "greedy": _const(3, 0.1, 3.0), "pgo": _const(3, 0.2, 2.0), "graphcovis": _const(3, 0.3, 1.0)})
    recs += _group(3, 3, False, 100 * 2 / 3, {
        "greedy": _const(3, 1.0, 30.0), "pgo": _const(3, 2.0, 20.0), "graphcovis": _const(3, 3.0, 10.0)})
    recs += _group(4, 4, True, 100.0, {
        "greedy": _const(4, 0.5, 5.0), "pgo": _const(4, 0.1, 1.0), "graphcovis": _const(4, 0.4, 4.0)})
    recs += _group(5, 4, False, 100 * 5 / 6, {
        "greedy": _const(4, 0.5, 5.0), "pgo": _const(4, 0.1, 1.0), "graphcovis": _const(4, 0.4, 4.0)})
    return recs


def _row(table, keys, method, source="ours"):
    (row,) = [r for r in table.rows if r.keys == keys and r.method == method and r.source == source]
    return row


def test_by_size_pools_per_panorama_errors(records):
    t = build_tables(records)["by_size"]
    row = _row(t, ("Three",), "graphcovis")
    assert row.groups == 4
    # 9 panoramas at 1.0 deg and 3 at 10.0 deg, pooled per panorama.
    are = np.array([1.0] * 9 + [10.0] * 3)
    assert row.stats["are_deg"]["mean"] == pytest.approx(are.mean())
    assert row.stats["are_deg"]["median"] == pytest.approx(1.0)
    assert row.stats["are_deg"]["std"] == pytest.approx(are.std())
    assert row.stats["ate_m"]["mean"] == pytest.approx((9 * 0.3 + 3 * 3.0) / 12)
    assert _row(t, ("Four",), "pgo").groups == 2


def test_best_value_is_marked_per_cell_and_column(records):
    t = build_tables(records)["by_size"]
    three = {m: _row(t, ("Three",), m) for m in METHODS}
    assert "are_deg.mean" in three["graphcovis"].best and "are_deg.median" in three["graphcovis"].best
    assert "ate_m.mean" in three["greedy"].best and "ate_m.median" in three["greedy"].best
    assert not three["pgo"].best & {"are_deg.mean", "ate_m.mean"}
    four = {m: _row(t, ("Four",), m) for m in METHODS}
    assert {"are_deg.mean", "are_deg.median", "ate_m.mean", "ate_m.median"} <= four["pgo"].best
    assert not four["greedy"].best & {"are_deg.mean", "ate_m.mean"}

    text = format_table(t)
    md = format_table(t, markdown=True)
    gc_line = next(line for line in text.splitlines() if line.startswith("Three"))  # Greedy is first
    assert "CoVisPose + Greedy" in gc_line
    # Greedy's ATE mean (0.1 * 9 + 1.0 * 3) / 12 = 0.325 is the best: starred in text, bold in markdown.
    assert "0.325*" in gc_line
    assert "**0.325**" in md
    # PGO's ARE mean on triplets (2.0 * 9 + 20 * 3) / 12 = 6.5 is not the best.
    assert "6.500*" not in text and "**6.500**" not in md and "6.500" in text


def test_fully_partially_split_counts_the_right_groups(records):
    t = build_tables(records)["by_connection"]
    assert _row(t, ("Three", "Fully"), "greedy").groups == 3
    assert _row(t, ("Three", "Partially"), "greedy").groups == 1
    assert _row(t, ("Three", "Partially"), "graphcovis").stats["ate_m"]["mean"] == pytest.approx(3.0)
    assert _row(t, ("Four", "Fully"), "pgo").groups == 1
    assert _row(t, ("Four", "Partially"), "pgo").groups == 1
    # The paper lists partially before fully connected groups.
    keys = [r.keys for r in t.rows]
    assert keys.index(("Three", "Partially")) < keys.index(("Three", "Fully"))


def test_connectivity_buckets_as_the_paper_labels_them(records):
    assert connectivity_bucket(3, 100 * 2 / 3) == (2, "66%")
    assert connectivity_bucket(4, 100 * 5 / 6) == (5, "83%")
    assert connectivity_bucket(5, 70.0) == (7, "70%")
    assert connectivity_bucket(4, 0.0) == (0, "0%")
    with pytest.raises(ValueError):
        connectivity_bucket(3, 50.0)  # not k of 3 pairs
    t = build_tables(records)["by_connectivity"]
    assert {r.keys for r in t.rows} == {("Three", "66%"), ("Three", "100%"), ("Four", "83%"), ("Four", "100%")}
    assert _row(t, ("Three", "100%"), "pgo").groups == 3
    assert _row(t, ("Three", "66%"), "pgo").groups == 1


def test_methods_must_share_the_same_groups(records):
    assert check_same_groups(records) == list(METHODS)
    with pytest.raises(ValueError, match="different groups"):
        build_tables([r for r in records if not (r["method"] == "pgo" and r["group"] == 2)])
    dup = records + [dict(records[0])]
    with pytest.raises(ValueError, match="twice"):
        check_same_groups(dup)
    other = [dict(r) for r in records]
    next(r for r in other if r["method"] == "pgo" and r["group"] == 0)["pano_ids"] = ["p0", "p1", "pX"]
    with pytest.raises(ValueError, match="different groups"):
        check_same_groups(other)


def test_record_checks_error_counts():
    with pytest.raises(ValueError, match="3 panoramas"):
        make_record("greedy", 0, "s", ["a", "b", "c"], True, 100.0, [0.1, 0.2], [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="method"):
        make_record("ransac", 0, "s", ["a", "b", "c"], True, 100.0, [0.1] * 3, [1.0] * 3)


def test_paper_rows_sit_beside_ours_labelled(records):
    t = build_tables(records, paper=True)["by_size"]
    paper_gc = _row(t, ("Three",), "graphcovis", PAPER_SOURCE)
    assert paper_gc.groups == 1255
    assert paper_gc.stats["are_deg"]["mean"] == 2.001 and paper_gc.stats["ate_m"]["median"] == 0.038
    # Best marks are per source: our Graph-CoVis keeps its own, the paper's its own.
    assert "are_deg.mean" in _row(t, ("Three",), "graphcovis").best
    assert "are_deg.mean" in paper_gc.best
    text = format_table(t)
    assert PAPER_SOURCE in text and "ours" in text
    # No paper rows unless asked for.
    assert all(r.source == "ours" for r in build_tables(records)["by_size"].rows)


def test_paper_numbers_match_the_tex():
    """Every transcribed row is a row of the paper's tables (catches a typo in PAPER)."""
    if not PAPER_TEX.is_file():
        pytest.skip(f"paper source not found at {PAPER_TEX}")
    labels = {v: k for k, v in METHOD_LABELS.items()}
    tex_rows = set()
    for line in PAPER_TEX.read_text().splitlines():
        found = [m for m in labels if m in line]
        if not found:
            continue
        nums = re.findall(r"\d+\.\d+", line.split(found[0], 1)[1])
        if len(nums) == 6:
            tex_rows.add((labels[found[0]], tuple(float(x) for x in nums)))
    assert len(tex_rows) > 20
    for table in PAPER.values():
        for key, entry in table.items():
            s = entry["stats"]
            six = tuple(s[m][k] for m in ("are_deg", "ate_m") for k in ("mean", "median", "std"))
            assert (key[-1], six) in tex_rows, key


# ----------------------------------------------------------------------------
# Bootstrap differences
# ----------------------------------------------------------------------------
def _homes_records(rng, homes=12, groups_per_home=3, n=3, shift=None):
    """Groups of ``n`` in ``homes`` homes (``tour/space`` ids); every method's errors are random
    unless ``shift`` is given: then Graph-CoVis = Greedy + shift and PGO = Greedy."""
    recs, k = [], 0
    for h in range(homes):
        for g in range(groups_per_home):
            base = (rng.uniform(0, 1, n).tolist(), rng.uniform(0, 10, n).tolist())
            for m in METHODS:
                if shift is None:
                    ate, are = rng.uniform(0, 1, n).tolist(), rng.uniform(0, 10, n).tolist()
                elif m == "graphcovis":
                    ate, are = [v + shift for v in base[0]], [v + 10 * shift for v in base[1]]
                else:
                    ate, are = base
                recs.append(make_record(m, k, f"{h:04d}/floor_01/room_{g}", [f"p{i}" for i in range(n)], True, 100.0,
                                        ate, are))
            k += 1
    return recs


@pytest.mark.parametrize("stat", ["mean", "median"])
def test_weighted_stat_is_the_stat_of_the_repeated_values(stat):
    rng = np.random.default_rng(1)
    values = rng.normal(size=40)
    unit = rng.integers(0, 7, size=40)
    counts = rng.integers(0, 4, size=(25, 7))
    counts[:, 0] += 1  # every resample holds values
    got = _weighted_stat(values, unit, counts, stat)
    f = np.mean if stat == "mean" else np.median
    want = [f(np.repeat(values, c[unit])) for c in counts]  # odd and even totals both occur
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


def test_a_constant_shift_is_found_exactly_and_outside_noise():
    recs = _homes_records(np.random.default_rng(0), shift=-0.2)
    rows = bootstrap_differences(recs, resamples=200)
    assert {(d.size, d.baseline) for d in rows} == {(3, "greedy"), (3, "pgo")}
    assert len(rows) == 2 * 2 * 2  # baselines x metrics x stats
    for d in rows:
        want = -0.2 if d.metric == "ate_m" else -2.0
        # a shift of every error shifts the mean and the median by the same amount in every resample
        assert d.value == pytest.approx(want) and d.low == pytest.approx(want) and d.high == pytest.approx(want)
        assert d.homes == 12 and d.groups == 36
    assert "✓" in format_differences(rows, markdown=True) and "✗" not in format_differences(rows, markdown=True)
    rows_up = bootstrap_differences(_homes_records(np.random.default_rng(0), shift=+0.2), resamples=50)
    assert all(d.low > 0 for d in rows_up) and ">" in format_differences(rows_up)


def test_differences_against_named_baselines_only():
    recs = _homes_records(np.random.default_rng(0), shift=-0.2)
    rows = bootstrap_differences(recs, "pgo", resamples=50, baselines=("graphcovis", "absent"))
    assert {(d.size, d.baseline) for d in rows} == {(3, "graphcovis")}       # absent ones skipped
    assert all(d.value == pytest.approx(0.2 if d.metric == "ate_m" else 2.0) for d in rows)
    assert bootstrap_differences(recs, "pgo", baselines=("absent",)) == []


def test_unrelated_errors_give_an_interval_around_the_observed_difference():
    recs = _homes_records(np.random.default_rng(3), homes=30)
    rows = bootstrap_differences(recs, resamples=500, seed=5)
    for d in rows:
        assert d.low <= d.value <= d.high and d.high - d.low > 0
    assert any(d.low < 0 < d.high for d in rows)  # same distribution: mostly not told apart
    again = bootstrap_differences(recs, resamples=500, seed=5)
    assert [d.to_dict() for d in again] == [d.to_dict() for d in rows]  # a pure function of the seed


def test_resampling_unit_is_the_home_not_the_group():
    # Two homes: one where Graph-CoVis is far better, one far worse, each with many groups. Over
    # groups the interval would be narrow; over homes a resample can hold either home only.
    recs, k = [], 0
    for h, delta in ((0, -5.0), (1, +5.0)):
        for g in range(20):
            for m in METHODS:
                are = [10.0 + (delta if m == "graphcovis" else 0.0)] * 3
                recs.append(make_record(m, k, f"{h:04d}/floor_01/room_{g}", ["a", "b", "c"], True, 100.0, [1.0] * 3, are))
            k += 1
    (d,) = [d for d in bootstrap_differences(recs, resamples=400) if
            (d.baseline, d.metric, d.stat) == ("greedy", "are_deg", "mean")]
    assert d.value == pytest.approx(0.0) and d.homes == 2
    assert d.low == pytest.approx(-5.0) and d.high == pytest.approx(5.0)


# ----------------------------------------------------------------------------
# Two runs compared (compare_runs)
# ----------------------------------------------------------------------------
def _with(recs, method, shift):
    """``recs`` with ``method``'s errors shifted by ``shift`` (ATE) and ``10 * shift`` (ARE)."""
    return [dict(r, ate_m=[v + shift for v in r["ate_m"]], are_deg=[v + 10 * shift for v in r["are_deg"]])
            if r["method"] == method else r for r in recs]


def test_compare_runs_finds_the_changed_method_and_only_it():
    before = _homes_records(np.random.default_rng(4))
    after = _with(before, "graphcovis", -0.1)
    rows = compare_runs(before, after, resamples=100)
    assert {(d.size, d.baseline) for d in rows} == {(3, m) for m in METHODS}
    for d in rows:
        want = 0.0 if d.baseline != "graphcovis" else (-0.1 if d.metric == "ate_m" else -1.0)
        assert d.value == pytest.approx(want) and d.low == pytest.approx(want) and d.high == pytest.approx(want)
        assert d.homes == 12 and d.groups == 36
    text = format_differences(rows, runs=("shipped", "candidate"))
    assert "candidate minus shipped" in text and "Method" in text and "Baseline" not in text
    assert "(candidate lower)" in text


def test_compare_runs_is_the_same_bootstrap_as_between_methods():
    # Greedy's errors of two runs compared across runs must give exactly what comparing two
    # methods of one run gives when those are the same error lists: same homes, same resamples.
    rng = np.random.default_rng(8)
    one = [r for r in _homes_records(rng, homes=20) if r["method"] in ("greedy", "graphcovis")]
    before = [r for r in one if r["method"] == "greedy"]
    after = [dict(r, method="greedy") for r in one if r["method"] == "graphcovis"]
    across = compare_runs(before, after, resamples=300, seed=3)
    within = bootstrap_differences(one, resamples=300, seed=3)
    assert [d.to_dict() for d in across] == [d.to_dict() for d in within]
    assert any(d.high - d.low > 0.1 for d in across)  # random errors: real intervals, not zero-width


def test_compare_runs_refuses_different_groups_or_no_shared_method():
    before = _homes_records(np.random.default_rng(0))
    after = [dict(r, pano_ids=["x", "y", "z"]) if r["group"] == 5 else r for r in before]
    with pytest.raises(ValueError, match="different groups, e.g. group 5"):
        compare_runs(before, after)
    with pytest.raises(ValueError, match="share no method"):
        compare_runs([r for r in before if r["method"] == "greedy"], [r for r in before if r["method"] == "pgo"])


def test_one_home_has_no_interval_rather_than_a_zero_width_one():
    # e.g. the public ZInD sample: every group of a size is in the same home, so resampling homes
    # repeats the observed value; a zero-width interval would be marked as a clear difference.
    recs = _homes_records(np.random.default_rng(2), homes=1, groups_per_home=30)
    rows = bootstrap_differences(recs, resamples=100)
    assert rows and all(d.low is None and d.high is None and d.homes == 1 for d in rows)
    text, md = format_differences(rows), format_differences(rows, markdown=True)
    assert "[n/a]" in text and "fewer than 2 homes" in text
    body = text.splitlines()[3:-1]  # after title, header, rule; before the legend
    assert body and not any(mark in line for line in body for mark in "<>") and "✓" not in md and "✗" not in md
    two = bootstrap_differences(_homes_records(np.random.default_rng(2), homes=2, groups_per_home=15), resamples=100)
    assert all(d.low is not None and d.low <= d.value <= d.high for d in two)


def _groups_with_truth(sizes, seed=0):
    """Method records (all errors 0) on groups of ``sizes`` and their random true poses."""
    rng = np.random.default_rng(seed)
    recs, truths = [], {}
    for k, n in enumerate(sizes):
        truths[k] = np.column_stack([rng.uniform(-5, 5, (n, 2)), rng.uniform(-np.pi, np.pi, n)])
        recs += _group(k, n, True, 100.0, {m: _const(n, 0.0, 0.0) for m in METHODS})
    return recs, truths


def test_chance_rows_are_reproducible_by_seed_and_per_group():
    recs, truths = _groups_with_truth([3, 4, 5] * 4)
    a = reference_records(recs, truths, seed=7)
    assert reference_records(recs, truths, seed=7) == a
    b = reference_records(recs, truths, seed=8)
    chance = [r for r in a if r["method"] == "chance"]
    assert all(r["are_deg"] != s["are_deg"] for r, s in zip(chance, [r for r in b if r["method"] == "chance"]))
    # a group's chance poses do not depend on which other groups are evaluated
    sub = [r for r in recs if r["group"] == 5]
    alone = [r for r in reference_records(sub, truths, seed=7) if r["method"] == "chance"]
    assert alone == [r for r in chance if r["group"] == 5]
    # zero motion draws nothing
    zero = [r for r in a if r["method"] == "zero_motion"]
    assert zero == [r for r in b if r["method"] == "zero_motion"]
    assert {r["method"] for r in a} == set(REFERENCES)
    assert len(a) == len(REFERENCES) * len(truths)


def test_chance_positions_lie_in_the_bounding_box_of_the_truth():
    truth = np.array([[1.0, -2.0, 0.0], [4.0, 3.0, 1.0], [2.0, 0.0, -1.0]])
    poses = reference_poses("chance", truth, np.random.default_rng(0))
    assert poses.shape == (3, 3)
    assert (poses[:, 0] >= 1).all() and (poses[:, 0] <= 4).all()
    assert (poses[:, 1] >= -2).all() and (poses[:, 1] <= 3).all()
    assert (np.abs(poses[:, 2]) <= np.pi).all()
    with pytest.raises(ValueError):
        reference_poses("chance", truth)
    with pytest.raises(ValueError):
        reference_poses("nearest", truth, np.random.default_rng(0))


def test_chance_are_is_uniform_on_0_180_after_alignment():
    # The yaw error (random yaw + alignment angle - true yaw) is uniform on the circle, so
    # |wrapped error| is uniform on [0, 180]: mean = median = 90, std = 180 / sqrt(12) = 51.96.
    recs, truths = _groups_with_truth([3, 4, 5] * 200, seed=1)
    chance = [r for r in reference_records(recs, truths, seed=0) if r["method"] == "chance"]
    are = np.concatenate([r["are_deg"] for r in chance])  # 2400 values: standard error of the mean ~1.1
    assert 86 < are.mean() < 94
    assert 84 < np.median(are) < 96
    assert 48 < are.std() < 56
    assert are.min() >= 0 and are.max() <= 180


def test_zero_motion_ate_is_the_distance_to_the_centroid_by_hand():
    # True positions (0, 0), (6, 0), (0, 3), offset by (10, -4): centroid (12, -3). Zero motion
    # puts every panorama at one point, so the alignment's rotation is the identity and the
    # translation moves that point onto the centroid: ATE = sqrt(5), sqrt(17), sqrt(8).
    truth = np.array([[10.0, -4.0, 0.5], [16.0, -4.0, -2.0], [10.0, -1.0, 3.0]])
    recs = _group(0, 3, True, 100.0, {m: _const(3, 0.0, 0.0) for m in METHODS})
    zero = [r for r in reference_records(recs, {0: truth}, seed=0) if r["method"] == "zero_motion"]
    assert len(zero) == 1
    np.testing.assert_allclose(zero[0]["ate_m"], np.sqrt([5.0, 17.0, 8.0]), atol=1e-12)
    np.testing.assert_allclose(zero[0]["are_deg"], np.degrees([0.5, 2.0, 3.0]), atol=1e-12)
    assert zero[0]["pano_ids"] == ["p0", "p1", "p2"] and zero[0]["space_id"] == "space0"


def test_reference_table_is_apart_from_the_method_tables(records):
    truths = {r["group"]: np.column_stack([np.arange(r["size"]), np.zeros(r["size"]), np.zeros(r["size"])])
              for r in records}
    before = {k: t.to_dict() for k, t in build_tables(records).items()}
    refs = reference_records(records, truths, seed=0)
    assert {k: t.to_dict() for k, t in build_tables(records).items()} == before
    table = build_reference_table(refs)
    assert table.title == REFERENCES_TITLE
    assert [(r.keys, r.method) for r in table.rows] == [
        ((n,), m) for n in ("Three", "Four") for m in REFERENCES]
    assert all(not r.best for r in table.rows)  # references are not ranked
    by_size = references_by_size(refs)
    assert set(by_size) == {"3", "4"} and set(by_size["3"]) == set(REFERENCES)
    assert by_size["3"]["zero_motion"]["groups"] == 4
    row = next(r for r in table.rows if r.keys == ("Three",) and r.method == "zero_motion")
    assert by_size["3"]["zero_motion"]["stats"] == row.stats
    # positions 0, 1, 2 on a line: distances to the centroid 1, 0, 1
    assert row.stats["ate_m"]["mean"] == pytest.approx(2 / 3)
    text = format_references(table)
    assert REFERENCES_TITLE in text and all(REFERENCE_LABELS[m] in text for m in REFERENCES)
    md = format_references(table, markdown=True)
    assert "| Chance |" in md and "| Zero motion |" in md


# ----------------------------------------------------------------------------
# The feature-match rows
# ----------------------------------------------------------------------------
def test_matching_rows_tabulate_after_the_paper_methods_and_are_counted() -> None:
    from benchmarks.tables import METHODS as ALL, MATCHING_METHODS, format_matching_summary, matching_summary

    assert ALL[:3] == METHODS and set(ALL[3:]) == set(MATCHING_METHODS) == {"matches", "hybrid", "geometric"}
    recs = []
    for k, (n, contributed, connected) in enumerate([(3, True, [True] * 3), (3, False, [True, False, True]),
                                                     (4, True, [True, True, False, False])]):
        for m in ALL:
            extra = {"matches": {"connected": connected}, "hybrid": {"matching_contributed": contributed}}.get(m, {})
            recs.append(make_record(m, k, f"home{k}/space", [f"p{i}" for i in range(n)], True, 100.0,
                                    [0.1 * (ALL.index(m) + 1)] * n, [1.0] * n, **extra))
    assert check_same_groups(recs) == list(ALL)
    table = build_tables(recs)["by_size"]
    assert [r.method for r in table.rows if r.keys == ("Three",)] == list(ALL)
    text = format_table(table)
    assert "Matches + PGO" in text and "Hybrid (Graph-CoVis + matches)" in text
    s = matching_summary(recs)
    assert s["3"]["groups"] == 2 and s["3"]["hybrid_contributed"] == 1 and s["3"]["matches_fully_connected"] == 1
    assert s["4"]["hybrid_contributed_share"] == 1.0 and s["4"]["matches_fully_connected"] == 0
    assert s["all"]["hybrid_contributed"] == 2 and s["all"]["groups"] == 3
    assert "2 (67%)" in format_matching_summary(s) and format_matching_summary({}) == ""
    assert matching_summary([r for r in recs if r["method"] not in MATCHING_METHODS]) == {}
    # the geometric records: what fixed each pose, counted per size
    geo = [dict(r, rotation_cue=["lines+matches"] * (r["size"] - 1) + ["model"], position_cue=["matches"] * r["size"],
                scale_cue="floor" if r["group"] == 0 else "model", rre_deg=[0.5, 3.0, 1.0][: r["size"]],
                model_trusted=[r["size"] == 4] * r["size"], layout="model" if r["size"] == 4 else "geometric",
                match_directions=[[0, 1], [0, 2], [1, 2], [0, 3]][: r["size"]], floor_lengths=[[0, 1]],
                line_lengths=[[0, 2]] if r["size"] == 3 else [])
           for r in recs if r["method"] == "geometric"]
    g = matching_summary(geo)
    assert g["3"]["geometric_rotation"] == {"lines+matches": 2 / 3, "model": 1 / 3}
    assert g["3"]["geometric_scale_floor"] == 0.5 and g["4"]["geometric_scale_floor"] == 0.0
    assert g["3"]["geometric_rre_within_2deg"] == 2 / 3 and g["all"]["geometric_position_matches"] == 1.0
    assert "67% / 0% / 33%" in format_matching_summary(g)
    assert g["3"]["geometric_model_trusted"] == 0.0 and g["4"]["geometric_model_trusted"] == 1.0
    assert g["all"]["geometric_model_trusted"] == 4 / 10       # per panorama: 4 of 3 + 3 + 4
    assert g["3"]["geometric_layout_model"] == 0.0 and g["4"]["geometric_layout_model"] == 1.0
    assert g["all"]["geometric_layout_model"] == 1 / 3         # per group
    # lengths per pair with a direction: 2 triplets (3 pairs each) and a group of 4 (4 pairs)
    assert g["3"]["geometric_lengths"] == {"floor points": 2 / 6, "floor lines": 2 / 6}
    assert g["all"]["geometric_lengths"] == {"floor points": 3 / 10, "floor lines": 2 / 10}
    assert "33% / 33%" in format_matching_summary(g)
