r"""Camera positions of a group whose yaws are known (numpy / scipy only).

With every panorama's yaw fixed, the relative translations ``t_ij`` (pano ``j``'s position in
pano ``i``'s frame, :mod:`.frames`) are linear in the positions:
``p_j - p_i = R(yaw_i) t_ij``. :func:`positions_from_relative` solves that system in robust
least squares (scipy's ``least_squares`` with a Huber loss), with one panorama pinned at its
given position. :func:`resolve_positions` applies it to a method's own poses after their yaws
changed (the Manhattan snap): every pair keeps what the method said about it in the first
panorama's frame, turned by that panorama's new yaw. From baseline directions alone
(:func:`positions_from_directions`) the group's shape follows up to scale; with a length
measurement of each pair as well (:func:`positions_from_directions_and_lengths`) its positions
follow in metres, also where the directions leave parts of it free (a panorama reached by one
direction, two triangles that share one panorama).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np
from scipy.optimize import least_squares

from .frames import rot2, se2_relative

__all__ = ["positions_from_relative", "resolve_positions", "positions_from_directions",
           "positions_from_directions_and_lengths"]


def positions_from_relative(
    yaws: np.ndarray,
    rel: Mapping[tuple[int, int], np.ndarray],
    weights: Mapping[tuple[int, int], float] | None = None,
    *,
    anchor: int = 0,
    anchor_xy: np.ndarray | None = None,
    init: np.ndarray | None = None,
    huber_m: float = 0.3,
) -> np.ndarray:
    """Positions ``[N, 2]`` (metres) that best explain relative translations under known yaws.

    Args:
        yaws: ``[N]`` yaws in the group's frame, radians.
        rel: ``{(i, j): t_ij [2]}``, pano ``j``'s position in pano ``i``'s frame, metres.
        weights: ``{(i, j): w > 0}`` (default: 1 each); residuals are scaled by ``sqrt(w)``.
        anchor: the panorama pinned at ``anchor_xy`` (default: 0, at the origin).
        init: ``[N, 2]`` starting positions (default: the anchor's position everywhere).
        huber_m: Huber scale of a residual in metres (default: 0.3): larger misfits count
            linearly, so one bad pair does not drag the group.

    Returns:
        ``[N, 2]``; a panorama that no pair reaches keeps its ``init`` position.

    Raises:
        ValueError: an index outside ``[0, N)``, a pair ``(i, i)``, a non-finite translation or a
            weight that is not positive.
    """
    yaws = np.asarray(yaws, dtype=np.float64).reshape(-1)
    n = len(yaws)
    anchor_xy = np.zeros(2) if anchor_xy is None else np.asarray(anchor_xy, dtype=np.float64).reshape(2)
    x0 = np.tile(anchor_xy, (n, 1)) if init is None else np.asarray(init, dtype=np.float64).reshape(n, 2).copy()
    x0[anchor] = anchor_xy
    pairs = sorted(rel)
    for i, j in pairs:
        if not (0 <= i < n and 0 <= j < n) or i == j:
            raise ValueError(f"positions_from_relative: bad pair ({i}, {j}) for {n} panoramas")
    if not pairs or n < 2:
        return x0
    ii = np.array([p[0] for p in pairs])
    jj = np.array([p[1] for p in pairs])
    t = np.stack([np.asarray(rel[p], dtype=np.float64).reshape(2) for p in pairs])
    w = np.ones(len(pairs)) if weights is None else np.array([float(weights.get(p, 1.0)) for p in pairs])
    if not np.isfinite(t).all() or not (np.isfinite(w) & (w > 0)).all():
        raise ValueError("positions_from_relative: translations must be finite and weights positive")
    d = np.einsum("kab,kb->ka", rot2(yaws[ii]), t)               # [P, 2] world displacements
    sw = np.sqrt(w)[:, None]
    free = np.array([k for k in range(n) if k != anchor])

    def full(x: np.ndarray) -> np.ndarray:
        p = x0.copy()
        p[free] = x.reshape(-1, 2)
        return p

    def residuals(x: np.ndarray) -> np.ndarray:
        p = full(x)
        return ((p[jj] - p[ii] - d) * sw).reshape(-1)

    sol = least_squares(residuals, x0[free].reshape(-1), loss="huber", f_scale=huber_m, method="trf")
    return full(sol.x)


def resolve_positions(poses: np.ndarray, new_yaws: np.ndarray, origin: int = 0,
                      huber_m: float = 0.3) -> np.ndarray:
    """A method's poses ``[N, 3]`` with their yaws replaced by ``new_yaws [N]`` and positions solved
    again from the method's own relative translations (every ordered pair, read in the first
    panorama's frame of the old poses, turned by its new yaw); panorama ``origin`` keeps its
    position. Returns ``[N, 3]`` (metres, radians)."""
    poses = np.asarray(poses, dtype=np.float64)
    n = len(poses)
    rel = {(i, j): se2_relative(poses[i], poses[j])[:2] for i in range(n) for j in range(n) if i != j}
    xy = positions_from_relative(new_yaws, rel, anchor=origin, anchor_xy=poses[origin, :2], init=poses[:, :2],
                                 huber_m=huber_m)
    return np.concatenate([xy, np.asarray(new_yaws, dtype=np.float64).reshape(n, 1)], axis=1)


def positions_from_directions(
    n: int,
    directions: Mapping[tuple[int, int], tuple[np.ndarray, float]],
    *,
    anchor: int = 0,
    kernel: float = 2.0,
    iterations: int = 10,
) -> tuple[np.ndarray, np.ndarray]:
    r"""The shape ``[N, 2]`` of a group whose yaws are known, from baseline directions in the
    group's frame (translation averaging), up to scale.

    In the manner of least unsquared deviations, every direction pair ``(i, j)`` (a unit ``d_ij``
    from ``i`` towards ``j``, angular sigma ``s_ij``) gets a length ``lambda_ij >= 1`` and the
    rows ``(p_j - p_i - lambda_ij d_ij) / s_ij = 0``, solved by bounded linear least squares
    (``scipy.optimize.lsq_linear``): the bound fixes the free scale (the shortest baselines about
    1) and keeps every camera on the side of its direction, collinear groups included, so the
    group cannot shrink to a point. Robust by iteratively reweighted least squares (Cauchy
    weights of width ``kernel`` on each pair's whitened misfit, at most ``iterations`` rounds).

    Args:
        n: ``N``.
        directions: ``{(i, j): (d [2] unit, sigma rad)}``.
        anchor: the panorama at the origin; only the panoramas that directions connect to it are
            solved, the others stay at the origin.
        kernel: Cauchy width.
        iterations: reweighting rounds.

    Returns:
        ``(positions [N, 2], reached [N] bool)``: arbitrary scale, the anchor at the origin;
        ``reached`` marks the panoramas that directions connect to the anchor.
    """
    system = _direction_system(n, directions, anchor)
    if system is None:
        return np.zeros((n, 2)), np.zeros(n, dtype=bool)
    m = len(system.pairs)
    whiten = np.repeat(1.0 / system.sigma, 2)
    bounds = (np.concatenate([np.full(system.num_xy, -np.inf), np.ones(m)]), np.full(system.num_xy + m, np.inf))
    x = _reweighted_lsq(system.rows, np.zeros(2 * m), whiten, np.repeat(np.arange(m), 2), bounds, kernel, iterations)
    return system.positions(x)


def positions_from_directions_and_lengths(
    n: int,
    directions: Mapping[tuple[int, int], tuple[np.ndarray, float]],
    lengths: Mapping[tuple[int, int], tuple[float, float]],
    *,
    anchor: int = 0,
    kernel: float = 2.0,
    iterations: int = 10,
    min_length: float = 0.05,
    min_ratio: float = 0.5,
) -> tuple[np.ndarray, np.ndarray]:
    r"""Positions ``[N, 2]`` in metres of a group whose yaws are known, from baseline directions
    and a length measurement of each direction pair.

    Every direction pair ``(i, j)`` gets a length ``lambda_ij >= max(min_length, min_ratio L_ij)``
    (metres) and the
    rows ``(p_j - p_i - lambda_ij d_ij) / (s_ij L_ij) = 0``, whitened by the angular sigma
    ``s_ij`` at the pair's measured length ``L_ij`` (a lateral misfit in metres over the one the
    sigma allows there), and ``(lambda_ij - L_ij) / (r_ij L_ij) = 0`` with the length's relative
    sigma ``r_ij``; bounded linear least squares (``scipy.optimize.lsq_linear``), iteratively
    reweighted (Cauchy weights of width ``kernel`` on each direction's and each length's whitened
    misfit, at most ``iterations`` rounds). Unlike
    :func:`positions_from_directions` nothing is left free: where the directions do not fix a
    part of the group's shape (a panorama that one direction reaches, two rigid parts that share
    one panorama), the lengths do, and a loose length (a large ``r_ij``) decides only there.

    Args:
        n: ``N``.
        directions: ``{(i, j): (d [2] unit, sigma rad)}``.
        lengths: ``{(i, j): (L metres > 0, relative sigma > 0)}``, one for every pair of
            ``directions`` that the anchor's component holds (others are ignored).
        anchor: the panorama at the origin; only the panoramas that directions connect to it are
            solved, the others stay at the origin.
        kernel: Cauchy width.
        iterations: reweighting rounds.
        min_length, min_ratio: the shortest baseline (metres) and the shortest share of its
            measured length a pair may take: they keep every camera on the side of its direction
            and keep directions that do not quite close (a nearly collinear triplet) from
            shrinking a pair to a point.

    Returns:
        ``(positions [N, 2], reached [N] bool)``: metres, the anchor at the origin; ``reached``
        marks the panoramas that directions connect to the anchor.
    """
    system = _direction_system(n, directions, anchor)
    if system is None:
        return np.zeros((n, 2)), np.zeros(n, dtype=bool)
    pairs, nx_, m = system.pairs, system.num_xy, len(system.pairs)
    missing = [p for p in pairs if p not in lengths]
    if missing:
        raise ValueError(f"lengths: no length for the direction pairs {missing}")
    big_l = np.array([float(lengths[p][0]) for p in pairs])
    rel = np.array([float(lengths[p][1]) for p in pairs])
    if not (np.all(np.isfinite(big_l)) and np.all(big_l > 0) and np.all(np.isfinite(rel)) and np.all(rel > 0)):
        raise ValueError("lengths: every length and relative sigma must be positive and finite")
    # Rows: 2 per direction, then 1 per length.
    a_len = np.zeros((m, nx_ + m))
    a_len[np.arange(m), nx_ + np.arange(m)] = 1.0 / (rel * big_l)
    a_mat = np.vstack([system.rows, a_len])
    b_vec = np.concatenate([np.zeros(2 * m), 1.0 / rel])
    lower = np.maximum(float(min_length), float(min_ratio) * big_l)
    bounds = (np.concatenate([np.full(nx_, -np.inf), lower]), np.full(nx_ + m, np.inf))
    owner = np.concatenate([np.repeat(np.arange(m), 2), m + np.arange(m)])   # direction k, length m + k
    # Each direction's rows whitened at its measured length: fixed, so that the system stays
    # linear (whitening at the solved length would let the group shrink onto min_length).
    whiten = np.concatenate([np.repeat(1.0 / (system.sigma * np.maximum(big_l, min_length)), 2), np.ones(m)])
    return system.positions(_reweighted_lsq(a_mat, b_vec, whiten, owner, bounds, kernel, iterations))


@dataclass
class _DirectionSystem:
    """The direction rows of the anchor's component: unknowns are the free panoramas' positions
    (2 each, :attr:`num_xy` in all), then one length per pair; rows ``p_j - p_i - lambda d``."""

    n: int
    comp: list[int]
    free: list[int]
    pairs: list[tuple[int, int]]
    sigma: np.ndarray       # [P] angular sigmas (rad)
    rows: np.ndarray        # [2P, num_xy + P], unwhitened

    @property
    def num_xy(self) -> int:
        return 2 * len(self.free)

    def positions(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        out, reached = np.zeros((self.n, 2)), np.zeros(self.n, dtype=bool)
        out[self.free] = x[: self.num_xy].reshape(-1, 2)
        reached[self.comp] = True
        return out, reached


def _direction_system(n: int, directions: Mapping[tuple[int, int], tuple[np.ndarray, float]],
                      anchor: int) -> "_DirectionSystem | None":
    import networkx as nx

    graph = nx.Graph(list(directions))
    if anchor not in graph:
        return None
    comp = sorted(nx.node_connected_component(graph, anchor))
    pairs = [p for p in directions if p[0] in comp and p[1] in comp]
    free = [k for k in comp if k != anchor]
    col = {k: 2 * c for c, k in enumerate(free)}
    nx_ = 2 * len(free)
    dd = np.array([np.asarray(directions[p][0], dtype=np.float64) / np.linalg.norm(directions[p][0]) for p in pairs])
    ds = np.array([max(float(directions[p][1]), 1e-4) for p in pairs])
    rows = np.zeros((2 * len(pairs), nx_ + len(pairs)))
    for k, (i, j) in enumerate(pairs):
        for axis in range(2):
            r = rows[2 * k + axis]
            if j != anchor:
                r[col[j] + axis] = 1.0
            if i != anchor:
                r[col[i] + axis] = -1.0
            r[nx_ + k] = -dd[k, axis]
    return _DirectionSystem(n, comp, free, pairs, ds, rows)


def _reweighted_lsq(a_mat: np.ndarray, b_vec: np.ndarray, whiten: np.ndarray, owner: np.ndarray,
                    bounds: tuple[np.ndarray, np.ndarray], kernel: float, iterations: int) -> np.ndarray:
    """Bounded linear least squares of the rows ``whiten * (a_mat x - b_vec)``, iteratively
    reweighted: Cauchy weights of width ``kernel`` on each owner's (a direction's, a length's)
    whitened misfit, at most ``iterations`` rounds."""
    from scipy.optimize import lsq_linear

    weights = np.ones(int(owner.max()) + 1)
    for _ in range(iterations):
        row_scale = whiten * weights[owner]
        x = lsq_linear(a_mat * row_scale[:, None], b_vec * row_scale, bounds=bounds, method="bvls").x   # exact, small
        misfit = np.sqrt(np.bincount(owner, ((a_mat @ x - b_vec) * whiten) ** 2, minlength=len(weights)))
        new = 1.0 / np.sqrt(1.0 + (misfit / kernel) ** 2)
        if np.allclose(new, weights, atol=1e-4):
            break
        weights = new
    return x
