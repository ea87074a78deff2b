r"""A generic, deterministic RANSAC / LO-RANSAC loop (numpy only).

The loop knows nothing about the model: the caller supplies a *minimal solver* (indices of a
sample to zero, one or several candidate models), a *residual* function (a model to one residual
per datum) and an inlier threshold in the residual's units. It serves any estimation problem,
e.g. an SE(2) pose from 2-D point pairs or the 2-DOF pose of two upright panoramas from bearing
matches (:mod:`graph_covis_pyg.geometry.upright`).

Hypotheses are scored with MSAC (truncated quadratic cost, lower is better) by default or by
inlier count. With a ``refine`` callback the loop is LO-RANSAC: every new best hypothesis is
re-estimated from its inliers (a few rounds, re-thresholding in between) and kept when that
lowers the cost. The number of iterations adapts to the best inlier ratio so far,
``k = log(1 - confidence) / log(1 - w^s)`` for sample size ``s``. Samples come from
``numpy.random.default_rng(seed)``: the same inputs and seed give the same result.

Example::

    result = ransac(n, 2, solve=lambda idx: fit(p[idx], q[idx]),
                    residuals=lambda m: np.linalg.norm(apply(m, p) - q, axis=1), threshold=0.05)
    model, inliers = result.model, result.inliers
"""
from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

import numpy as np

__all__ = ["RansacResult", "ransac", "adaptive_iterations"]

Model = TypeVar("Model")

#: A minimal solver: sample indices ``[s]`` to ``None`` (degenerate sample), one model or a
#: sequence of candidate models (for solvers with several solutions; pass ``multi=True``).
Solver = Callable[[np.ndarray], Any]
#: Residuals of every datum under a model, ``[N]`` (non-negative; non-finite means outlier).
Residuals = Callable[[Any], np.ndarray]
#: Local optimisation: ``(model, inlier mask [N]) -> model`` or ``None`` when it fails.
Refiner = Callable[[Any, np.ndarray], Any]


@dataclass
class RansacResult(Generic[Model]):
    """Outcome of :func:`ransac`.

    Attributes:
        model: the best model (after local optimisation, when enabled).
        inliers: ``[N]`` bool, residual of ``model`` below the threshold.
        residuals: ``[N]`` float, residuals of ``model`` (``inf`` where non-finite).
        cost: the best score (MSAC cost, or minus the inlier count with ``score="inliers"``).
        iterations: number of random samples drawn.
    """

    model: Model
    inliers: np.ndarray
    residuals: np.ndarray
    cost: float
    iterations: int

    @property
    def num_inliers(self) -> int:
        """Number of inliers of :attr:`model`."""
        return int(self.inliers.sum())


def adaptive_iterations(inlier_ratio: float, sample_size: int, confidence: float) -> float:
    """Samples needed to draw one all-inlier sample with probability ``confidence``.

    ``log(1 - confidence) / log(1 - inlier_ratio ** sample_size)``; ``inf`` when the ratio is 0,
    ``0`` when it is 1.
    """
    w = float(inlier_ratio) ** sample_size
    if w <= 0.0:
        return math.inf
    if w >= 1.0:
        return 0.0
    return math.log(1.0 - confidence) / math.log1p(-w)


def _check(num_data: int, sample_size: int, threshold: float, confidence: float,
           max_iterations: int, score: str) -> None:
    if sample_size < 1 or int(sample_size) != sample_size:
        raise ValueError(f"sample_size must be a positive integer, got {sample_size!r}")
    if num_data < sample_size:
        raise ValueError(f"RANSAC needs at least sample_size={sample_size} data, got {num_data}")
    if not (math.isfinite(threshold) and threshold > 0):
        raise ValueError(f"threshold must be a positive finite number, got {threshold!r}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    if max_iterations < 1:
        raise ValueError(f"max_iterations must be >= 1, got {max_iterations!r}")
    if score not in ("msac", "inliers"):
        raise ValueError(f"score must be 'msac' or 'inliers', got {score!r}")


def ransac(
    num_data: int,
    sample_size: int,
    solve: Solver,
    residuals: Residuals,
    threshold: float,
    *,
    refine: Refiner | None = None,
    initial_models: Iterable[Any] = (),
    multi: bool = False,
    confidence: float = 0.999,
    min_iterations: int = 0,
    max_iterations: int = 1000,
    lo_rounds: int = 3,
    score: str = "msac",
    seed: int | Sequence[int] | None = 0,
) -> RansacResult | None:
    r"""Robustly estimate a model from ``num_data`` data with outliers.

    Args:
        num_data: ``N``, number of data (the callbacks index them ``0..N-1``).
        sample_size: ``s``, data per minimal sample.
        solve: minimal solver, ``idx [s] -> model | None`` (or a sequence of models when
            ``multi``); ``None`` (or an empty sequence) rejects a degenerate sample.
        residuals: ``model -> [N]`` non-negative residuals, same units as ``threshold``.
        threshold: inlier threshold: datum ``n`` is an inlier of ``m`` when
            ``residuals(m)[n] < threshold``.
        refine: optional local optimisation ``(model, inliers [N] bool) -> model | None`` run on
            every new best hypothesis (LO-RANSAC) and once more on the final inliers; a refined
            model is kept only when it does not raise the cost.
        initial_models: models scored before any sample (e.g. a prior estimate); they compete
            with the sampled hypotheses on equal terms.
        multi: ``solve`` returns a sequence of candidate models.
        confidence: probability of drawing at least one all-inlier sample, in ``(0, 1)``, which
            sets the adaptive number of iterations.
        min_iterations, max_iterations: bounds on the number of samples.
        lo_rounds: re-estimation rounds per local optimisation.
        score: ``"msac"`` (sum of ``min(r^2, threshold^2)``, lower is better; the default) or
            ``"inliers"`` (inlier count, ties broken by MSAC cost).
        seed: seed of ``numpy.random.default_rng`` (the result is a pure function of the
            inputs and the seed; ``None`` draws fresh entropy).

    Returns:
        :class:`RansacResult`, or ``None`` when no sample gave any model.

    Raises:
        ValueError: ``num_data < sample_size``, a non-positive threshold or bad settings.
    """
    num_data = int(num_data)
    _check(num_data, sample_size, threshold, confidence, max_iterations, score)
    rng = np.random.default_rng(seed)
    th2 = float(threshold) ** 2

    def evaluate(model: Any) -> tuple[float, np.ndarray, np.ndarray]:
        r = np.asarray(residuals(model), dtype=np.float64).reshape(-1)
        if r.shape != (num_data,):
            raise ValueError(f"residuals returned shape {r.shape}, expected ({num_data},)")
        r = np.where(np.isfinite(r), np.abs(r), np.inf)
        inl = r < threshold
        msac = float(np.minimum(r * r, th2).sum())
        cost = msac if score == "msac" else -float(inl.sum()) + msac / (th2 * (num_data + 1))
        return cost, inl, r

    best: list[Any] = [None, math.inf, None, None]  # model, cost, inliers, residuals

    def consider(model: Any) -> bool:
        cost, inl, r = evaluate(model)
        if cost < best[1]:
            best[:] = [model, cost, inl, r]
            return True
        return False

    def local_opt() -> None:
        if refine is None:
            return
        for _ in range(lo_rounds):
            if best[2].sum() < sample_size:
                return
            new = refine(best[0], best[2].copy())
            if new is None or not consider(new):
                return

    for model in initial_models:
        if model is not None and consider(model):
            local_opt()

    iterations = 0
    needed = float(max_iterations)
    if best[2] is not None:
        needed = min(needed, adaptive_iterations(best[2].mean(), sample_size, confidence))
    while iterations < max_iterations and (iterations < min_iterations or iterations < needed):
        idx = rng.choice(num_data, size=sample_size, replace=False)
        iterations += 1
        out = solve(idx)
        candidates = (out if out is not None else ()) if multi else (() if out is None else (out,))
        improved = False
        for model in candidates:
            improved |= consider(model)
        if improved:
            local_opt()
            needed = min(float(max_iterations), adaptive_iterations(best[2].mean(), sample_size, confidence))
    if best[0] is None:
        return None
    local_opt()
    return RansacResult(model=best[0], inliers=best[2], residuals=best[3], cost=best[1], iterations=iterations)
