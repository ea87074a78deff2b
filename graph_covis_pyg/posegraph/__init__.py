r"""Pose graphs: a group's pairwise measurements to global poses.

Every function returns poses ``origin_T_k [N, 3]`` (x, y in metres, yaw in radians) in the
**origin's frame**, the frame Graph-CoVis predicts in (:mod:`graph_covis_pyg.geometry.frames`):
the origin node's pose is exactly ``(0, 0, 0)`` (:mod:`~graph_covis_pyg.posegraph.origin`).

* :mod:`~graph_covis_pyg.posegraph.measurements`: the inputs, CoVisPose's pairwise predictions
  (:class:`PairPredictions`) and feature-match relative poses (:class:`MatchEdge`); numpy only.
* :mod:`~graph_covis_pyg.posegraph.tree`: the **greedy spanning tree** baseline
  (:func:`greedy_spanning_tree`, the Graph-CoVis paper §4.2): pairs by predicted co-visibility,
  Kruskal's maximum spanning tree, relative poses chained from the origin; the same tree code
  gives every pose graph's initial estimates.
* :mod:`~graph_covis_pyg.posegraph.pgo`: **PGO** (:func:`pose_graph_optimization`): a GTSAM
  ``Pose2`` factor graph with a prior on the origin and a between factor per pair, solved by
  Levenberg–Marquardt from the greedy solution (:func:`~graph_covis_pyg.posegraph.pgo.solve`,
  the one solve of the package).
* :mod:`~graph_covis_pyg.posegraph.matches`: **Matches + PGO** (:func:`match_pose_graph`) and the
  **Hybrid** (:func:`hybrid_pose_graph`): pose graphs of feature-match relative poses, alone or
  added to Graph-CoVis's poses, with robust kernels; settings in :class:`MatchGraphParams`.

Importing this package loads none of its modules; each name is imported on first use, so that
:mod:`graph_covis_pyg.matching` can use :class:`MatchEdge` without networkx, and GTSAM is
imported only when a pose graph is solved.
"""
from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .matches import (DEFAULT_PARAMS, HybridInfo, MatchGraphInfo, MatchGraphParams, add_match_factor,
                          hybrid_pose_graph, match_covariance, match_pose_graph)
    from .measurements import MatchEdge, PairPredictions
    from .origin import in_origin_frame, select_origin
    from .pgo import BETWEEN_SIGMAS, PRIOR_SIGMAS, pose_graph_optimization
    from .tree import greedy_spanning_tree, measurement_edges, spanning_tree

_WHERE = {
    "PairPredictions": "measurements", "MatchEdge": "measurements",
    "select_origin": "origin", "in_origin_frame": "origin",
    "spanning_tree": "tree", "greedy_spanning_tree": "tree", "measurement_edges": "tree",
    "PRIOR_SIGMAS": "pgo", "BETWEEN_SIGMAS": "pgo", "pose_graph_optimization": "pgo",
    "MatchGraphParams": "matches", "DEFAULT_PARAMS": "matches", "MatchGraphInfo": "matches",
    "HybridInfo": "matches", "match_covariance": "matches", "add_match_factor": "matches",
    "match_pose_graph": "matches", "hybrid_pose_graph": "matches",
}
__all__ = [
    "PairPredictions",
    "MatchEdge",
    "select_origin",
    "in_origin_frame",
    "spanning_tree",
    "greedy_spanning_tree",
    "measurement_edges",
    "PRIOR_SIGMAS",
    "BETWEEN_SIGMAS",
    "pose_graph_optimization",
    "MatchGraphParams",
    "DEFAULT_PARAMS",
    "MatchGraphInfo",
    "HybridInfo",
    "match_covariance",
    "add_match_factor",
    "match_pose_graph",
    "hybrid_pose_graph",
]


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(importlib.import_module(f".{_WHERE[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *__all__])
