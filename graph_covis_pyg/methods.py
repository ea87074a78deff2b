r"""The methods that pose a group of panoramas, by name: what each needs and how it runs.

:data:`METHODS` is the one registry that ``graph-covis predict``, ``python -m benchmarks.zind``
and the benchmark tables read: name -> :class:`Method` (its label, the checkpoint kind it needs,
whether it needs feature matches, whether the Graph-CoVis paper reports it, and the function that
runs it on a :class:`GroupRun`). :func:`run_method` runs one method on one group::

    from graph_covis_pyg.methods import run_method
    pred = run_method("pgo", images, {"covispose": model})       # a GroupPrediction

A :class:`GroupRun` computes what several methods of one group share once: Graph-CoVis's
prediction (the Hybrid refines it), CoVisPose's pair predictions (Greedy and PGO read them) and
the feature-match edges (Matches + PGO and the Hybrid). A new method is one more entry of
:data:`METHODS` whose ``run`` reads those.

Importing this module imports neither torch nor the models: the registry answers what a method
needs before anything is loaded.
"""
from __future__ import annotations

import functools
import os
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable, Mapping, MutableMapping, Sequence

from .plotting import DEFAULT_CAMERA_HEIGHT

if TYPE_CHECKING:
    import numpy as np
    from torch import Tensor

    from .inference import GroupPrediction
    from .matching.match import Matcher, PairMatches
    from .posegraph.matches import MatchGraphParams
    from .geometry.manhattan import ManhattanYaw
    from .posegraph.measurements import MatchEdge, PairPredictions

__all__ = ["Method", "METHODS", "SNAPPED", "MANHATTAN_SUFFIX", "GroupRun", "run_method", "method", "ORIGINS", "DEFAULT_CAMERA_HEIGHT"]

#: How Graph-CoVis's origin hypotheses become one answer (:func:`~graph_covis_pyg.inference.predict_group`).
ORIGINS = ("select", "average")


@dataclass(frozen=True)
class Method:
    """One method of the registry.

    Attributes:
        name: the name on the command line and in the benchmark's records.
        label: its name in tables and figures.
        checkpoint: the checkpoint kind it needs (``"graphcovis"``, ``"covispose"``), or ``None``.
        needs_matches: whether it needs feature matches (the optional ``[matching]`` extra).
        in_paper: whether the Graph-CoVis paper reports it (rows with published numbers).
        run: ``run(group_run) -> GroupPrediction``.
        base: for a ``+manhattan`` method, the method it snaps (else ``None``).
        lines: whether the method reads the panoramas' Manhattan yaws itself (the geometric
            solver; it has no snapped variant).
    """

    name: str
    label: str
    checkpoint: str | None
    needs_matches: bool
    in_paper: bool
    run: Callable[["GroupRun"], "GroupPrediction"]
    base: str | None = None
    lines: bool = False

    @property
    def needs_manhattan(self) -> bool:
        """Whether it reads the panoramas' Manhattan yaws (from the image files)."""
        return self.base is not None or self.lines


class GroupRun:
    """One group and the steps its methods share, each computed on first use.

    Args:
        images: ``[N, 3, H, 2H]`` uint8 panoramas at the models' input size (any method with a
            model), or ``None`` for methods without one.
        models: checkpoint kind -> model in eval mode (``"graphcovis"``, ``"covispose"``), those
            the methods run need.
        paths: the ``N`` image files (methods with feature matches: they match full-resolution
            files, features cached per file).
        camera_heights: ``[N]`` or one camera height above the floor (m), for baseline lengths
            from matched floor points.
        matcher: a :class:`graph_covis_pyg.matching.Matcher` (methods with feature matches).
        edge_memo: a pair memo shared by groups with common panoramas
            (:func:`graph_covis_pyg.matching.edges.match_group_edges`).
        origins: ``"select"`` (the paper's origin selection) or ``"average"`` (the ``N`` origin
            hypotheses averaged), for Graph-CoVis.
        knn: Graph-CoVis messages between each panorama's ``knn`` most co-visible partners only
            (:func:`~graph_covis_pyg.sparse.predict_group_sparse`); ``None``: the complete graph.
        params: the match pose graphs' settings (default: ``None``,
            :data:`~graph_covis_pyg.posegraph.matches.DEFAULT_PARAMS`).
        columns: columns of the (NaN) boundary of predictions without a model (default: 256).
        manhattan: ``"auto"``, ``"on"`` or ``"off"``, how ``+manhattan`` methods snap
            (:data:`~graph_covis_pyg.posegraph.snap.MANHATTAN_MODES`; default: ``"auto"``).
        manhattan_paths: the ``N`` files the Manhattan yaws are read from (default: ``paths``):
            a finer copy of the images where ``paths`` are small renders.
        manhattan_memo: a memo of Manhattan yaws by file, shared by groups with common panoramas.
        pair_memo: a memo of feature matches by pair of files, shared by groups with common
            panoramas (:func:`graph_covis_pyg.matching.edges.match_group_pairs`); the geometric
            solver keeps each pair's evidence there too.
    """

    def __init__(
        self, images: "Tensor | np.ndarray | None", models: Mapping[str, Any] | None = None, *,
        paths: Sequence[str | os.PathLike] | None = None,
        camera_heights: Sequence[float] | float = DEFAULT_CAMERA_HEIGHT, matcher: "Matcher | None" = None,
        edge_memo: MutableMapping[tuple[str, str], "MatchEdge | None"] | None = None, origins: str = "select",
        knn: int | None = None, params: "MatchGraphParams | None" = None, columns: int = 256,
        manhattan: str = "auto", manhattan_paths: Sequence[str | os.PathLike] | None = None,
        manhattan_memo: MutableMapping[str, "ManhattanYaw"] | None = None,
        pair_memo: MutableMapping[tuple[str, str], "PairMatches"] | None = None,
    ) -> None:
        if origins not in ORIGINS:
            raise ValueError(f"origins: expected one of {ORIGINS}, got {origins!r}")
        if images is None and paths is None:
            raise ValueError("a group needs its images or its image files")
        self.images = images
        self.models = dict(models or {})
        self.paths = None if paths is None else list(paths)
        self.camera_heights = camera_heights
        self.matcher = matcher
        self.edge_memo = edge_memo
        self.origins = origins
        self.knn = knn
        self._params = params
        self.columns = columns
        self.manhattan_mode = manhattan
        self.manhattan_paths = None if manhattan_paths is None else list(manhattan_paths)
        self.manhattan_memo = manhattan_memo
        self.pair_memo = {} if pair_memo is None else pair_memo
        self._runs: dict[str, "GroupPrediction"] = {}

    @property
    def n(self) -> int:
        """Number of panoramas ``N``."""
        return len(self.paths) if self.images is None else len(self.images)

    @property
    def params(self) -> "MatchGraphParams":
        """The match pose graphs' settings."""
        from .posegraph.matches import DEFAULT_PARAMS

        return DEFAULT_PARAMS if self._params is None else self._params

    def model(self, kind: str) -> Any:
        """The model of checkpoint ``kind``."""
        if kind not in self.models:
            raise ValueError(f"this method needs a {kind} model; got models for {sorted(self.models) or 'none'}")
        return self.models[kind]

    def _batch(self) -> "Tensor":
        import torch

        if self.images is None:
            raise ValueError("a method with a model needs the group's images")
        return self.images if isinstance(self.images, torch.Tensor) else torch.from_numpy(self.images)

    @functools.cached_property
    def graphcovis(self) -> "GroupPrediction":
        """Graph-CoVis's prediction (complete graph, or ``knn`` partners)."""
        model = self.model("graphcovis")
        if self.knn is not None:
            from .sparse import predict_group_sparse

            ranks = "exact" if self.n <= model.cfg.max_nodes else "shared"
            return predict_group_sparse(model, self._batch(), k=self.knn, first_pass="edges", ranks=ranks)
        from .inference import predict_group

        return predict_group(model, self._batch(), origins=self.origins)

    @functools.cached_property
    def covispose_pairs(self) -> "tuple[PairPredictions, np.ndarray]":
        """CoVisPose on every ordered pair (:func:`~graph_covis_pyg.inference.covispose_pairs`)."""
        from .inference import covispose_pairs

        return covispose_pairs(self.model("covispose"), self._batch())

    @functools.cached_property
    def match_edges(self) -> "list[MatchEdge]":
        """Feature-match relative poses of the group's pairs
        (:func:`graph_covis_pyg.matching.edges.match_group_edges`)."""
        if self.matcher is None or self.paths is None:
            raise ValueError("a method with feature matches needs a matcher and the group's image files")
        from .matching.edges import match_group_edges

        return match_group_edges(self.matcher, self.paths, self.camera_heights, self.edge_memo, self.pair_memo)

    @functools.cached_property
    def pair_matches(self) -> "dict[tuple[int, int], PairMatches]":
        """Feature matches of every pair ``i < j`` (:func:`graph_covis_pyg.matching.edges.match_group_pairs`)."""
        if self.matcher is None or self.paths is None:
            raise ValueError("a method with feature matches needs a matcher and the group's image files")
        from .matching.edges import match_group_pairs

        return match_group_pairs(self.matcher, self.paths, self.pair_memo)

    @functools.cached_property
    def manhattan(self) -> "list[ManhattanYaw]":
        """Each panorama's Manhattan yaw (:func:`graph_covis_pyg.posegraph.snap.manhattan_of_files`)."""
        files = self.manhattan_paths if self.manhattan_paths is not None else self.paths
        if files is None:
            raise ValueError("a +manhattan method needs the group's image files")
        from .posegraph.snap import manhattan_of_files

        return manhattan_of_files(files, self.manhattan_memo)

    def pair_evidence(self, params: Any) -> list:
        """The geometric solver's :class:`~graph_covis_pyg.posegraph.geometric.PairEvidence` of every
        matched pair of panoramas with a Manhattan yaw, each pair of files measured once per
        ``params`` (kept in ``pair_memo``)."""
        import dataclasses as _dc
        import math

        import numpy as np

        from .posegraph.geometric import pair_evidence

        heights = np.broadcast_to(np.asarray(self.camera_heights, dtype=np.float64), (self.n,))
        out = []
        for (i, j), m in sorted(self.pair_matches.items()):
            yi, yj = self.manhattan[i].yaw, self.manhattan[j].yaw
            if not (math.isfinite(yi) and math.isfinite(yj)):
                continue
            key = ("evidence", str(self.paths[i]), str(self.paths[j]), float(heights[i]), float(heights[j]), params)
            if key not in self.pair_memo:
                self.pair_memo[key] = pair_evidence(m, yi, yj, heights[i], heights[j], params)
            out.append(_dc.replace(self.pair_memo[key], i=i, j=j))
        return out

    def run(self, name: str) -> "GroupPrediction":
        """The prediction of method ``name`` (:data:`METHODS` or :data:`SNAPPED`), computed once
        per group (a snapped method reuses its base method's)."""
        if name not in self._runs:
            self._runs[name] = method(name).run(self)
        return self._runs[name]


def _graphcovis(g: GroupRun) -> "GroupPrediction":
    return g.graphcovis


def _baseline(kind: str) -> Callable[[GroupRun], "GroupPrediction"]:
    def run(g: GroupRun) -> "GroupPrediction":
        from .inference import predict_baseline

        return predict_baseline(g.model("covispose"), g.images, kind, pairs=g.covispose_pairs)

    return run


def _matches(g: GroupRun) -> "GroupPrediction":
    from .inference import predict_matches

    return predict_matches(g.n, g.match_edges, width=g.columns, params=g.params)


def _hybrid(g: GroupRun) -> "GroupPrediction":
    from .inference import predict_hybrid

    return predict_hybrid(g.graphcovis, g.match_edges, params=g.params)


def _geometric(params_name: str, name: str) -> Callable[[GroupRun], "GroupPrediction"]:
    def run(g: GroupRun) -> "GroupPrediction":
        from .inference import predict_geometric
        from .posegraph import geometric

        params = getattr(geometric, params_name)
        return predict_geometric(g.graphcovis, g.manhattan, g.pair_matches, g.camera_heights, params=params,
                                 method=name, evidence=g.pair_evidence(params))

    return run


#: The methods, in the tables' row order (the paper's, then those with feature matches).
METHODS: dict[str, Method] = {m.name: m for m in (
    Method("greedy", "CoVisPose + Greedy", "covispose", False, True, _baseline("greedy")),
    Method("pgo", "CoVisPose + PGO", "covispose", False, True, _baseline("pgo")),
    Method("graphcovis", "Graph-CoVis", "graphcovis", False, True, _graphcovis),
    Method("matches", "Matches + PGO", None, True, False, _matches),
    Method("hybrid", "Hybrid (Graph-CoVis + matches)", "graphcovis", True, False, _hybrid),
    Method("geometric", "Geometric (lines + matches)", "graphcovis", True, False,
           _geometric("DEFAULT_GEOMETRIC", "geometric"), lines=True),
)}


#: Suffix of the snapped variant of every method (``graphcovis+manhattan``, ...).
MANHATTAN_SUFFIX = "+manhattan"


def _snapped(base: Method) -> Method:
    def run(g: GroupRun) -> "GroupPrediction":
        from .posegraph.snap import snap_prediction

        return snap_prediction(g.run(base.name), g.manhattan, g.manhattan_mode)

    return Method(base.name + MANHATTAN_SUFFIX, base.label + " + Manhattan", base.checkpoint, base.needs_matches,
                  False, run, base=base.name)


#: Every method snapped to the panoramas' Manhattan yaws (:mod:`graph_covis_pyg.posegraph.snap`).
SNAPPED: dict[str, Method] = {m.name: m for m in map(_snapped, [m for m in METHODS.values() if not m.lines])}


def method(name: str) -> Method:
    """The :class:`Method` called ``name``.

    Raises:
        ValueError: an unknown name (the message lists the known ones).
    """
    found = METHODS.get(name) or SNAPPED.get(name)
    if found is None:
        raise ValueError(f"method: expected one of {', '.join([*METHODS, *SNAPPED])}, got {name!r}")
    return found


def run_method(name: str, images: "Tensor | np.ndarray | None", models: Mapping[str, Any] | None = None,
               **options: Any) -> "GroupPrediction":
    """Run method ``name`` on one group: ``GroupRun(images, models, **options).run(name)``.

    Args:
        name: a key of :data:`METHODS`.
        images: ``[N, 3, H, 2H]`` uint8 panoramas at the models' input size (``None`` for a
            method without a model).
        models: checkpoint kind -> model.
        **options: :class:`GroupRun`'s keyword arguments (``paths``, ``matcher``, ``origins``, ...).

    Returns:
        The :class:`~graph_covis_pyg.inference.GroupPrediction`: poses ``origin_T_i [N, 3]``
        (x m, y m, yaw rad) in input order.
    """
    spec = method(name)
    return GroupRun(images, models, **options).run(spec.name)
