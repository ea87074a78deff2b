"""The measurement types are importable without the solvers (graph_covis_pyg/posegraph/measurements.py)."""
from __future__ import annotations

import json
import subprocess
import sys


def _loaded_after(statement: str) -> list[str]:
    code = f"import json, sys\n{statement}\nprint(json.dumps(sorted(sys.modules)))"
    res = subprocess.run([sys.executable, "-W", "ignore", "-c", code], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout.splitlines()[-1])


def test_matching_uses_match_edge_without_networkx_or_gtsam():
    loaded = _loaded_after("import graph_covis_pyg.matching\nfrom graph_covis_pyg.posegraph import MatchEdge")
    assert "graph_covis_pyg.posegraph.measurements" in loaded
    assert not {"networkx", "gtsam", "graph_covis_pyg.posegraph.tree", "graph_covis_pyg.posegraph.pgo"} & set(loaded)


def test_the_package_names_resolve_to_their_modules():
    from graph_covis_pyg import posegraph
    from graph_covis_pyg.posegraph import matches, measurements, pgo, tree

    assert posegraph.MatchEdge is measurements.MatchEdge
    assert posegraph.match_pose_graph is matches.match_pose_graph
    assert posegraph.pose_graph_optimization is pgo.pose_graph_optimization
    assert posegraph.greedy_spanning_tree is tree.greedy_spanning_tree
    assert set(posegraph.__all__) <= set(dir(posegraph))
    try:
        posegraph.no_such_name
    except AttributeError as exc:
        assert "no_such_name" in str(exc)
    else:
        raise AssertionError("an unknown name must raise AttributeError")
    json.dumps(posegraph.__all__)
