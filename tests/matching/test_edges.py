"""match_group_edges: one fixed order per pair of files, and a memo shared by groups."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from graph_covis_pyg.matching import edges as edges_mod
from graph_covis_pyg.posegraph import MatchEdge


@dataclass
class FakeMatches:
    """Stands for PairMatches: the two file names it was matched from, in order."""

    i: int
    j: int
    a: str
    b: str

    def __iter__(self):
        return iter((self.a, self.b))

    def swapped(self, i, j):
        return FakeMatches(i, j, self.b, self.a)


class CountingMatcher:
    """Features are the file names; a match is the pair of names it was asked for."""

    def __init__(self) -> None:
        self.matched: list[tuple[str, str]] = []

    def features(self, image):
        return str(image)

    def match(self, fa, fb, i, j):
        self.matched.append((fa, fb))
        return FakeMatches(i, j, fa, fb)


def _fake_pair_edge(m, hi, hj, *args, **kw):
    a, b = m
    if "none" in (a, b):
        return None
    yaw = 0.1 * (ord(a[0]) - ord(b[0]))  # a pose that depends on which file is first
    return MatchEdge(0, 1, yaw, np.array([1.0, 0.5]), 40, 0.01, 0.02, hi + hj)


def test_pairs_are_solved_in_file_order_and_memoised(monkeypatch):
    monkeypatch.setattr(edges_mod, "pair_edge", _fake_pair_edge)
    matcher, memo = CountingMatcher(), {}
    forward = edges_mod.match_group_edges(matcher, ["a.jpg", "b.jpg", "c.jpg"], [1.0, 2.0, 3.0], memo)
    assert matcher.matched == [("a.jpg", "b.jpg"), ("a.jpg", "c.jpg"), ("b.jpg", "c.jpg")]
    assert [(e.i, e.j) for e in forward] == [(0, 1), (0, 2), (1, 2)]
    assert forward[0].length == 3.0 and forward[1].length == 4.0
    # the same files in another order: nothing matched again, each edge the reverse of the first
    backward = edges_mod.match_group_edges(matcher, ["c.jpg", "a.jpg"], [3.0, 1.0], memo)
    assert len(matcher.matched) == 3
    (e,) = backward
    assert (e.i, e.j) == (0, 1)
    np.testing.assert_allclose(e.pose(1.0), forward[1].reversed().pose(1.0))
    # without a memo the result is the same (the order is the files', not the group's)
    again = edges_mod.match_group_edges(CountingMatcher(), ["c.jpg", "a.jpg"], 1.0)
    np.testing.assert_allclose(again[0].pose(1.0), e.pose(1.0))


def test_a_pair_without_a_pose_gives_no_edge_and_is_remembered(monkeypatch):
    monkeypatch.setattr(edges_mod, "pair_edge", _fake_pair_edge)
    matcher, memo = CountingMatcher(), {}
    out = edges_mod.match_group_edges(matcher, ["a.jpg", "none", "b.jpg"], 1.5, memo)
    assert [(e.i, e.j) for e in out] == [(0, 2)]
    assert memo[("a.jpg", "none")] is None
    edges_mod.match_group_edges(matcher, ["none", "a.jpg"], 1.5, memo)
    assert len(matcher.matched) == 3


def test_group_pairs_are_matched_once_in_file_order():
    matcher, memo = CountingMatcher(), {}
    out = edges_mod.match_group_pairs(matcher, ["b.jpg", "a.jpg", "c.jpg"], memo)
    assert sorted(out) == [(0, 1), (0, 2), (1, 2)]
    assert (out[(0, 1)].i, out[(0, 1)].j) == (0, 1) and tuple(out[(0, 1)]) == ("b.jpg", "a.jpg")  # seen from b
    assert matcher.matched == [("a.jpg", "b.jpg"), ("b.jpg", "c.jpg"), ("a.jpg", "c.jpg")]
    edges_mod.match_group_pairs(matcher, ["c.jpg", "a.jpg"], memo)
    assert len(matcher.matched) == 3                          # the memo answers

