r"""Spanning trees of a group's pairs: the greedy baseline and the initial estimates of the pose graphs.

One maximum spanning tree and traversal (:func:`spanning_tree`, Kruskal's algorithm then a
breadth-first traversal from the origin) serves the greedy baseline
(:func:`greedy_spanning_tree`), the measurement order of PGO (:func:`measurement_edges`) and the
initial estimates of the match pose graphs (:func:`chain_poses`, :func:`tree_starts`).

Measurement direction: of the two predictions ``i_T_j`` and ``j_T_i`` of a pair, the greedy
baseline and PGO use the one *from the node the breadth-first traversal reaches first to the node
it reaches later* (the origin is first). On a tree edge that is ``rel_pose[parent, child]``; the
other direction is never used (not inverted, not averaged), so both baselines read exactly the
same numbers.
"""
from __future__ import annotations

from typing import Mapping

import networkx as nx
import numpy as np

from ..geometry.frames import se2_compose
from .measurements import PairPredictions
from .origin import check_origin

__all__ = ["spanning_tree", "chain_poses", "tree_starts", "greedy_spanning_tree", "measurement_edges"]

Pair = tuple[int, int]


def spanning_tree(n: int, weight: Mapping[Pair, float], origin: int) -> list[Pair]:
    """The maximum-``weight`` spanning tree of the pairs in ``weight``, as ``(parent, child)``
    edges in breadth-first order from ``origin`` (neighbours visited in index order).

    Kruskal's algorithm (networkx) takes the pairs by weight, highest first, with a stable sort:
    equal weights are taken in the order networkx lists the graph's edges (by their first node in
    index order, then in the order of ``weight``; lexicographic for pairs given as ``i < j`` in
    lexicographic order), so ties resolve deterministically. Only the tree of ``origin``'s
    component is returned: nodes no pair connects to it are not reached.

    Args:
        n: number of nodes ``N``.
        weight: ``{(i, j): weight}`` of each unordered pair (one direction per pair).
        origin: the traversal's root.
    """
    graph = nx.Graph()
    graph.add_nodes_from(range(n))
    for (i, j), w in weight.items():
        graph.add_edge(i, j, weight=w)
    tree = nx.Graph()
    tree.add_nodes_from(range(n))
    tree.add_edges_from(nx.maximum_spanning_edges(graph, algorithm="kruskal", weight="weight", data=False))
    return list(nx.bfs_edges(tree, origin, sort_neighbors=sorted))


def chain_poses(n: int, origin: int, tree: list[Pair], rel: Mapping[Pair, np.ndarray]
                ) -> tuple[np.ndarray, np.ndarray]:
    """Poses chained from ``origin`` along ``tree`` (:func:`spanning_tree`'s ``(parent, child)``
    edges), ``origin_T_child = origin_T_parent ∘ rel[(parent, child)]``.

    Returns:
        ``(poses [N, 3], reached [N] bool)``: ``origin_T_k`` (x m, y m, yaw rad); nodes the tree
        does not reach stay at the origin's pose.
    """
    poses = np.zeros((n, 3))
    reached = np.zeros(n, dtype=bool)
    reached[origin] = True
    for parent, child in tree:  # breadth-first: a parent is placed before its children
        poses[child] = se2_compose(poses[parent], rel[(parent, child)])
        reached[child] = True
    return poses, reached


def tree_starts(n: int, origin: int, rel: Mapping[Pair, np.ndarray], weight: Mapping[Pair, float]
                ) -> tuple[list[np.ndarray], np.ndarray]:
    """Initial estimates for a robust pose graph: the poses chained along the maximum-``weight``
    spanning tree, then along the best tree without each of its edges in turn (so that one wrong
    pair in the tree does not decide the local minimum); an alternative that reaches other nodes
    than the first tree is left out.

    Args:
        n, origin: as :func:`spanning_tree`.
        rel: ``{(i, j): i_T_j [3]}``, both directions of every pair of ``weight``.
        weight: ``{(i, j): weight}``, one direction per pair.

    Returns:
        ``(inits, reached)``: a list of ``[N, 3]`` poses ``origin_T_k``, and which nodes the
        first tree reaches (``[N]`` bool).
    """
    tree = spanning_tree(n, weight, origin)
    first, reached = chain_poses(n, origin, tree, rel)
    starts = [first]
    for e in tree:
        alt_tree = spanning_tree(n, {p: w for p, w in weight.items() if set(p) != set(e)}, origin)
        alt, alt_reached = chain_poses(n, origin, alt_tree, rel)
        if np.array_equal(alt_reached, reached):
            starts.append(alt)
    return starts, reached


def _greedy_tree(pred: PairPredictions, origin: int) -> list[Pair]:
    """The greedy tree of ``pred``: every pair, by symmetric score, inserted in lexicographic order."""
    sym = pred.pair_score()
    weight = {(i, j): sym[i, j] for i in range(pred.n) for j in range(i + 1, pred.n)}
    return spanning_tree(pred.n, weight, origin)


def greedy_spanning_tree(pred: PairPredictions, origin: int = 0) -> tuple[np.ndarray, list[Pair]]:
    """Greedy spanning-tree baseline (paper §4.1).

    Pairs are taken by symmetric predicted co-visibility (:meth:`PairPredictions.pair_score`),
    highest first; a pair becomes a tree edge when it joins two components
    (Kruskal's maximum spanning tree; equal scores are taken in lexicographic pair
    order). Poses are then chained from the origin along the tree,
    ``origin_T_child = origin_T_parent ∘ rel_pose[parent, child]``.

    Args:
        pred: pairwise predictions of the group (``N`` panoramas).
        origin: index of the node whose frame the output is in (default: ``0``).

    Returns:
        ``(poses, tree_edges)``: ``poses [N, 3]`` = ``origin_T_k`` (x, y metres,
        yaw radians in ``(-pi, pi]``), ``poses[origin] == (0, 0, 0)``;
        ``tree_edges``: the ``N - 1`` tree edges as ``(parent, child)`` in
        breadth-first order from the origin.
    """
    check_origin(origin, pred.n)
    edges = _greedy_tree(pred, origin)
    rel = {(p, c): pred.rel_pose[p, c] for p, c in edges}
    poses, _ = chain_poses(pred.n, origin, edges, rel)
    return poses, edges


def measurement_edges(pred: PairPredictions, origin: int = 0, min_score: float | None = None) -> list[Pair]:
    """Ordered pairs ``(i, j)`` whose prediction ``rel_pose[i, j]`` PGO uses, ``[E]``.

    One per unordered pair: the greedy tree edges as ``(parent, child)`` first,
    then the remaining pairs, each directed from the node the greedy
    breadth-first traversal reaches first (so ``min(rank)`` -> ``max(rank)``).

    Args:
        pred: pairwise predictions (``N`` panoramas).
        origin: origin node (sets the traversal order) (default: ``0``).
        min_score: drop pairs whose symmetric score is below this, tree edges
            included (default: ``None``, keep all).
    """
    check_origin(origin, pred.n)
    tree = _greedy_tree(pred, origin)
    rank = {origin: 0}
    for k, (_, child) in enumerate(tree, start=1):
        rank[child] = k
    in_tree = {frozenset(e) for e in tree}
    rest = []
    for i in range(pred.n):
        for j in range(i + 1, pred.n):
            if frozenset((i, j)) not in in_tree:
                rest.append((i, j) if rank[i] < rank[j] else (j, i))
    edges = tree + rest
    if min_score is not None:
        sym = pred.pair_score()
        edges = [(i, j) for i, j in edges if sym[i, j] >= min_score]
    return edges
