"""The registry of methods (graph_covis_pyg/methods.py)."""
from __future__ import annotations

import numpy as np
import pytest

from graph_covis_pyg.methods import MANHATTAN_SUFFIX, METHODS, SNAPPED, GroupRun, Method, method, run_method
from graph_covis_pyg.weights import SHIPPED_CHECKPOINTS


def test_every_method_names_what_it_needs():
    assert list(METHODS) == ["greedy", "pgo", "graphcovis", "matches", "hybrid", "geometric"]
    for name, m in METHODS.items():
        assert isinstance(m, Method) and m.name == name and m.label
        assert m.checkpoint is None or m.checkpoint in SHIPPED_CHECKPOINTS
    assert [m.name for m in METHODS.values() if m.needs_matches] == ["matches", "hybrid", "geometric"]
    # the geometric solver reads the lines itself: it has no snapped variant
    assert METHODS["geometric"].needs_manhattan and "geometric" + MANHATTAN_SUFFIX not in SNAPPED
    assert [m.name for m in METHODS.values() if m.in_paper] == ["greedy", "pgo", "graphcovis"]
    assert METHODS["matches"].checkpoint is None


def test_the_command_line_and_the_tables_read_the_registry():
    from graph_covis_pyg import predict_cli

    assert predict_cli.METHODS is METHODS
    pytest.importorskip("matplotlib")
    from benchmarks import tables

    assert tables.METHODS == tuple(METHODS)
    assert tables.METHOD_LABELS == {n: m.label for n, m in (*METHODS.items(), *SNAPPED.items())}
    # every method, then its Manhattan-snapped variant
    assert tables.ALL_METHODS == tuple(n for b in METHODS for n in (b, b + MANHATTAN_SUFFIX)
                                       if n in METHODS or n in SNAPPED)


def test_unknown_names_and_missing_inputs_are_refused():
    with pytest.raises(ValueError, match="expected one of greedy, pgo"):
        method("ransac")
    with pytest.raises(ValueError, match="needs a covispose model"):
        run_method("pgo", np.zeros((2, 3, 8, 16), np.uint8), {})
    with pytest.raises(ValueError, match="matcher"):
        run_method("matches", None, paths=["a.jpg", "b.jpg"])
    with pytest.raises(ValueError, match="origins"):
        GroupRun(None, paths=["a.jpg"], origins="mean")


def test_methods_of_one_group_share_their_steps(monkeypatch):
    """Greedy and PGO read one set of CoVisPose pairs; the Hybrid refines Graph-CoVis's prediction."""
    from graph_covis_pyg import inference
    from graph_covis_pyg.posegraph import MatchEdge, PairPredictions

    calls = {"pairs": 0, "group": 0}
    rng = np.random.default_rng(0)
    rel = rng.normal(0, 1, (3, 3, 3))

    def fake_pairs(model, images):
        calls["pairs"] += 1
        return PairPredictions(rel, np.full((3, 3), 0.5)), np.zeros((3, 8))

    def fake_group(model, images, origins="select"):
        calls["group"] += 1
        return inference.GroupPrediction(np.zeros((3, 3)), 0, np.full((3, 3), 0.5), np.zeros((3, 8)))

    monkeypatch.setattr(inference, "covispose_pairs", fake_pairs)
    monkeypatch.setattr(inference, "predict_group", fake_group)
    run = GroupRun(np.zeros((3, 3, 8, 16), np.uint8), {"covispose": object(), "graphcovis": object()})
    run.match_edges = [MatchEdge(0, 1, 0.0, np.array([0.0, 1.0]), 5, 0.01, 0.01)]  # below the threshold
    greedy, pgo = run.run("greedy"), run.run("pgo")
    gc, hybrid = run.run("graphcovis"), run.run("hybrid")
    assert calls == {"pairs": 1, "group": 1}
    assert greedy.method == "greedy" and pgo.method == "pgo" and greedy.origin == pgo.origin
    assert hybrid.method == "hybrid" and not hybrid.matching.contributed
    np.testing.assert_array_equal(hybrid.poses, gc.poses)
