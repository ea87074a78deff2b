r"""Relative pose of two upright 360° panoramas from bearing matches (numpy / scipy only).

Both cameras are upright (gravity-aligned), so camera ``j`` differs from camera ``i`` by a
rotation about the vertical by ``yaw`` and a horizontal translation
``t = s * (cos phi, sin phi, 0)`` of unknown length ``s > 0``. Everything follows
:mod:`graph_covis_pyg.geometry.frames`:

* A *bearing* is a unit vector ``[3]`` in a panorama's camera frame: the pano frame's x/y axes
  (floor plane), z up, origin at the camera centre. The pixel ``(u, v)`` of an equirectangular
  image looks along ``(-sin az cos el, cos az cos el, sin el)`` with ``az`` its column's
  azimuth and ``el`` its row's elevation (:func:`~.frames.bearings_from_pixels`).
* ``yaw`` and ``phi`` are those of the planar pose ``i_T_j = (s cos phi, s sin phi, yaw)``,
  which maps points of ``j``'s frame into ``i``'s: ``p_i = R(yaw) p_j + t``. So
  ``direction = (cos phi, sin phi)`` is the position of camera ``j`` in ``i``'s pano frame,
  normalised (its image azimuth in ``i`` is ``direction_to_azimuth(direction)``), and a bearing
  ``f_j`` reads ``Rz(yaw) f_j`` in ``i``'s axes.

The epipolar constraint of a match ``(f_i, f_j)`` is ``e = f_i · (t × Rz(yaw) f_j) = 0``: two
degrees of freedom, two matches per minimal sample (:func:`solve_upright_minimal`).
:func:`solve_upright_pose` runs LO-RANSAC (:func:`~.robust.ransac`) over that solver, then
least squares on the inliers with a covariance; :func:`upright_scale_from_floor` gives the
metric length of ``t`` from floor points and the camera height (:func:`floor_scale_candidates`,
:func:`lowest_cluster`). With the yaw known (a Manhattan hypothesis), one match fixes the
direction: :func:`solve_direction_known_yaw` is the 1-DOF version of the same solver.

The model has no vertical translation: cameras at different heights (a few centimetres between
tripod set-ups) bend the epipolar geometry slightly, by about the height difference over the
point distance (radians).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .frames import bearing_angles, rot2, wrap_angle
from .robust import ransac

__all__ = [
    "UprightPose",
    "solve_upright_minimal",
    "upright_residuals",
    "upright_cheirality",
    "refine_upright",
    "solve_upright_pose",
    "upright_scale_from_floor",
    "floor_scale_candidates",
    "lowest_cluster",
    "solve_direction_known_yaw",
]

# Below this norm a bearing (or a cross product of unit vectors) counts as zero.
_EPS = 1e-12
# A root z of the yaw polynomial is taken as real (a yaw) when ||z| - 1| is below this.
_UNIT_CIRCLE_TOL = 1e-3


# ----------------------------------------------------------------------------
# Bearings
# ----------------------------------------------------------------------------
def _bearings(name: str, f: np.ndarray, n: int | None = None) -> np.ndarray:
    f = np.asarray(f, dtype=np.float64)
    if f.ndim != 2 or f.shape[1] != 3:
        raise ValueError(f"{name}: expected bearings [M, 3], got shape {list(f.shape)}")
    if n is not None and len(f) != n:
        raise ValueError(f"{name}: expected {n} bearings, got {len(f)}")
    return f


def _normalise(f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit rows of ``f [M, 3]`` and a ``[M]`` mask of the usable (finite, non-zero) ones."""
    norm = np.linalg.norm(f, axis=1)
    ok = np.isfinite(norm) & (norm > _EPS)
    out = np.zeros_like(f)
    out[ok] = f[ok] / norm[ok, None]
    return out, ok


def _rotate_z(yaw: float, f: np.ndarray) -> np.ndarray:
    """``Rz(yaw) f`` for rows of ``f [M, 3]``."""
    r = rot2(yaw)
    return np.column_stack([f[:, :2] @ r.T, f[:, 2]])


def _t(phi: float) -> np.ndarray:
    return np.array([math.cos(phi), math.sin(phi), 0.0])


# ----------------------------------------------------------------------------
# Residuals and cheirality
# ----------------------------------------------------------------------------
def _residuals_jac(
    yaw: float, phi: float, f_i: np.ndarray, f_j: np.ndarray, jacobian: bool
) -> tuple[np.ndarray, np.ndarray | None]:
    g = _rotate_z(yaw, f_j)
    t = _t(phi)
    tg, tf = g @ t, f_i @ t
    d2 = np.maximum(2.0 - tg * tg - tf * tf, 0.0)
    d = np.sqrt(d2)
    e = np.einsum("ij,ij->i", f_i, np.cross(t, g))
    bad = d < 1e-9  # both bearings along the baseline: no constraint
    r = np.where(bad, 0.0, e / np.where(bad, 1.0, d))
    if not jacobian:
        return np.where(bad, np.nan, r), None
    t_p = np.array([-t[1], t[0], 0.0])  # dt/dphi
    g_p = np.column_stack([-g[:, 1], g[:, 0], np.zeros(len(g))])  # d(Rz f_j)/dyaw
    de_phi = np.einsum("ij,ij->i", f_i, np.cross(t_p, g))
    de_yaw = np.einsum("ij,ij->i", f_i, np.cross(t, g_p))
    dd2_phi = -2.0 * tg * (g @ t_p) - 2.0 * tf * (f_i @ t_p)
    dd2_yaw = -2.0 * tg * (g_p @ t)
    dsafe = np.where(bad, 1.0, d)
    j_yaw = de_yaw / dsafe - e * dd2_yaw / (2.0 * dsafe**3)
    j_phi = de_phi / dsafe - e * dd2_phi / (2.0 * dsafe**3)
    jac = np.column_stack([j_yaw, j_phi])
    jac[bad] = 0.0
    return r, jac


def upright_residuals(yaw: float, phi: float, f_i: np.ndarray, f_j: np.ndarray, *, signed: bool = False) -> np.ndarray:
    r"""Angular epipolar error (radians) of each match under ``(yaw, phi)``, ``[M]``.

    The error is :math:`e / \sqrt{|t \times g|^2 + |t \times f_i|^2}` with
    :math:`e = f_i \cdot (t \times g)`, :math:`g = R_z(yaw) f_j`, :math:`t = (\cos\phi, \sin\phi, 0)`:
    to first order, the smallest total rotation of the two bearings (root sum of squares) that
    puts them on a common epipolar plane. With independent angular noise of standard deviation
    ``sigma`` on each bearing it has standard deviation ``sigma`` whatever the geometry. It is
    ``nan`` where both bearings lie along the baseline (no constraint).

    Args:
        yaw, phi: the pose (radians, see the module docstring).
        f_i, f_j: ``[M, 3]`` unit bearings in cameras ``i`` and ``j``.
        signed: keep the sign (the sign flips with ``t``; default: absolute values).
    """
    f_i = _bearings("f_i", f_i)
    f_j = _bearings("f_j", f_j, len(f_i))
    r, _ = _residuals_jac(float(yaw), float(phi), f_i, f_j, jacobian=False)
    return r if signed else np.abs(r)


def _depths(yaw: float, phi: float, f_i: np.ndarray, f_j: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Midpoint-triangulation depths ``lambda_i, lambda_j [M]`` along ``f_i`` and ``Rz f_j``
    (unit baseline) and the ray angle ``[M]`` (radians) between the two bearings."""
    g = _rotate_z(yaw, f_j)
    t = _t(phi)
    c = np.einsum("ij,ij->i", f_i, g)
    ti, tj = f_i @ t, g @ t
    det = 1.0 - c * c
    # Solve lambda_i f_i - lambda_j g = t in least squares; only the signs matter for det > 0.
    with np.errstate(divide="ignore", invalid="ignore"):
        lam_i = (ti - c * tj) / det
        lam_j = (c * ti - tj) / det
    angle = np.arctan2(np.linalg.norm(np.cross(f_i, g), axis=1), c)
    return lam_i, lam_j, angle


def upright_cheirality(
    yaw: float, phi: float, f_i: np.ndarray, f_j: np.ndarray, *, infinity_angle: float = 0.0
) -> np.ndarray:
    """Whether each match triangulates in front of both cameras under ``(yaw, phi)``, ``[M]`` bool.

    Args:
        yaw, phi: the pose (radians).
        f_i, f_j: ``[M, 3]`` unit bearings.
        infinity_angle: matches whose two rays (``f_i`` and ``Rz(yaw) f_j``) are closer than
            this angle (radians) also pass, as points at infinity: noise can make the rays of a
            distant point diverge slightly.
    """
    f_i = _bearings("f_i", f_i)
    f_j = _bearings("f_j", f_j, len(f_i))
    lam_i, lam_j, angle = _depths(float(yaw), float(phi), f_i, f_j)
    front = np.isfinite(lam_i) & np.isfinite(lam_j) & (lam_i > 0) & (lam_j > 0)
    return front | (angle < infinity_angle)


# ----------------------------------------------------------------------------
# Minimal solver
# ----------------------------------------------------------------------------
def _trig_poly(l1: float, l2: float, l3: float) -> np.ndarray:
    """``z * (l1 cos y + l2 sin y + l3)`` with ``z = exp(i y)``, as polynomial coefficients in z."""
    a = 0.5 * (l1 - 1j * l2)
    return np.array([a, l3, np.conj(a)])


def solve_upright_minimal(f_i: np.ndarray, f_j: np.ndarray) -> list[tuple[float, float]]:
    r"""All poses ``(yaw, phi)`` (radians) of the 2-point problem, cheirality resolved.

    For a fixed yaw each match's constraint is linear in ``(cos phi, sin phi)``:
    ``A_k(yaw) cos phi + B_k(yaw) sin phi = 0`` with ``A_k, B_k`` linear in
    ``(cos yaw, sin yaw, 1)``. Two matches agree on ``phi`` where
    ``A_1 B_2 - A_2 B_1 = 0``, a trigonometric polynomial of degree 2 in yaw: up to four yaws,
    the unit-circle roots of a quartic in ``exp(i yaw)``. Each yaw gives ``phi`` up to ``pi``;
    the sign of ``t`` that puts both points in front of both cameras is kept, and a yaw where
    no sign does is dropped.

    Args:
        f_i, f_j: ``[2, 3]`` bearings (normalised here) of two matches in cameras ``i``, ``j``.

    Returns:
        A list of 0 to 4 ``(yaw, phi)``, both wrapped to ``(-pi, pi]``; empty for a degenerate
        sample (non-finite or zero bearings, identical matches).
    """
    f_i = np.asarray(f_i, dtype=np.float64)
    f_j = np.asarray(f_j, dtype=np.float64)
    if f_i.shape != (2, 3) or f_j.shape != (2, 3):
        raise ValueError(f"solve_upright_minimal: expected two [2, 3] bearing sets, got {f_i.shape} and {f_j.shape}")
    f_i, ok_i = _normalise(f_i)
    f_j, ok_j = _normalise(f_j)
    if not (ok_i.all() and ok_j.all()):
        return []
    px, py, pz = f_i.T
    fx, fy, fz = f_j.T
    # A = (g x f_i)_x, B = (g x f_i)_y with g = Rz(yaw) f_j, as (cos yaw, sin yaw, 1) coefficients.
    a_coef = np.stack([fy * pz, fx * pz, -fz * py], axis=1)
    b_coef = np.stack([-fx * pz, fy * pz, fz * px], axis=1)
    poly = np.polymul(_trig_poly(*a_coef[0]), _trig_poly(*b_coef[1])) - np.polymul(
        _trig_poly(*a_coef[1]), _trig_poly(*b_coef[0])
    )
    if np.max(np.abs(poly)) < 1e-12:
        return []

    def det(yaw: float) -> tuple[float, float]:
        basis = np.array([math.cos(yaw), math.sin(yaw), 1.0])
        dbasis = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
        a, b = a_coef @ basis, b_coef @ basis
        da, db = a_coef @ dbasis, b_coef @ dbasis
        return a[0] * b[1] - a[1] * b[0], da[0] * b[1] + a[0] * db[1] - da[1] * b[0] - a[1] * db[0]

    yaws: list[float] = []
    for z in np.roots(poly):
        if abs(abs(z) - 1.0) > _UNIT_CIRCLE_TOL:
            continue
        yaw = float(np.angle(z))
        for _ in range(3):  # polish on the real function (roots come in near-coincident pairs)
            v, dv = det(yaw)
            if abs(dv) < 1e-14:
                break
            yaw -= v / dv
        yaw = float(wrap_angle(yaw))
        if all(abs(float(wrap_angle(yaw - y))) > 1e-7 for y in yaws):
            yaws.append(yaw)

    out: list[tuple[float, float]] = []
    for yaw in yaws:
        basis = np.array([math.cos(yaw), math.sin(yaw), 1.0])
        m = np.column_stack([a_coef @ basis, b_coef @ basis])  # [2 matches, (cos phi, sin phi)]
        if np.max(np.abs(m)) < _EPS:
            continue
        cs = np.linalg.svd(m)[2][-1]
        phi = math.atan2(cs[1], cs[0])
        # Depths change sign with t: all positive keeps phi, all negative takes phi + pi.
        lam = np.concatenate(_depths(yaw, phi, f_i, f_j)[:2])
        if not np.all(np.isfinite(lam)):
            continue
        if np.all(lam > 0):
            out.append((yaw, float(wrap_angle(phi))))
        elif np.all(lam < 0):
            out.append((yaw, float(wrap_angle(phi + math.pi))))
    return out


# ----------------------------------------------------------------------------
# Refinement
# ----------------------------------------------------------------------------
def refine_upright(
    f_i: np.ndarray, f_j: np.ndarray, yaw: float, phi: float, *, max_iterations: int = 50
) -> tuple[float, float, np.ndarray | None, float]:
    """Least-squares ``(yaw, phi)`` on the angular epipolar errors of matches, from a start.

    Levenberg–Marquardt (``scipy.optimize.least_squares``) with the analytic Jacobian of
    :func:`upright_residuals`. The covariance is ``(J^T J)^{-1}`` at the solution scaled by the
    a-posteriori variance ``sum r^2 / (M - 2)``.

    Args:
        f_i, f_j: ``[M, 3]`` unit bearings of the matches to fit (inliers), ``M >= 3``.
        yaw, phi: the start (radians).
        max_iterations: bound on the work (at most ``100 * max_iterations`` evaluations).

    Returns:
        ``(yaw, phi, covariance [2, 2] | None, rms)``: angles wrapped to ``(-pi, pi]``, the
        covariance of ``(yaw, phi)`` (rad²; ``None`` when ``J^T J`` is singular) and the root
        mean square error (radians).
    """
    from scipy.optimize import least_squares  # imported here: scipy.optimize is slow to import

    f_i = _bearings("f_i", f_i)
    f_j = _bearings("f_j", f_j, len(f_i))
    if len(f_i) < 3:
        raise ValueError(f"refine_upright needs at least 3 matches, got {len(f_i)}")

    def fun(x: np.ndarray) -> np.ndarray:  # matches along the baseline constrain nothing: 0
        return np.nan_to_num(_residuals_jac(x[0], x[1], f_i, f_j, jacobian=False)[0])

    def jac(x: np.ndarray) -> np.ndarray:
        return _residuals_jac(x[0], x[1], f_i, f_j, jacobian=True)[1]

    sol = least_squares(fun, np.array([yaw, phi], dtype=np.float64), jac=jac, method="lm",
                        max_nfev=100 * max_iterations, xtol=1e-12, ftol=1e-12)
    x = sol.x
    r, J = _residuals_jac(x[0], x[1], f_i, f_j, jacobian=True)
    r = np.nan_to_num(r)
    H = J.T @ J
    cov = None
    if np.all(np.isfinite(H)) and np.linalg.cond(H) < 1e12:
        cov = np.linalg.inv(H) * float(r @ r) / max(len(r) - 2, 1)
    rms = float(np.sqrt(np.mean(r * r)))
    return float(wrap_angle(x[0])), float(wrap_angle(x[1])), cov, rms


# ----------------------------------------------------------------------------
# Robust estimation
# ----------------------------------------------------------------------------
@dataclass
class UprightPose:
    """Relative pose of upright panorama ``j`` in panorama ``i``'s frame, up to scale.

    Attributes:
        yaw: rotation of ``j`` relative to ``i`` (radians, ``(-pi, pi]``): the yaw of
            ``i_T_j`` in :mod:`~.frames`.
        direction: ``[2]`` unit vector, the position of camera ``j`` in ``i``'s pano frame,
            normalised (``i_T_j[:2] / |i_T_j[:2]|``).
        inliers: ``[M]`` bool, the matches of the final fit: angular epipolar error below the
            threshold and in front of both cameras (or at infinity).
        yaw_std, direction_std: 1-sigma uncertainty (radians) of ``yaw`` and of the angle of
            ``direction``, from the least-squares covariance scaled by the residual variance.
        residual_rms: root mean square angular epipolar error of the inliers (radians).
        iterations: RANSAC samples drawn.
    """

    yaw: float
    direction: np.ndarray
    inliers: np.ndarray
    yaw_std: float
    direction_std: float
    residual_rms: float
    iterations: int = 0

    @property
    def num_inliers(self) -> int:
        """Number of inlier matches."""
        return int(np.count_nonzero(self.inliers))

    @property
    def phi(self) -> float:
        """Angle of :attr:`direction` (radians, counter-clockwise from ``i``'s +x axis)."""
        return float(math.atan2(self.direction[1], self.direction[0]))

    def i_T_j(self, scale: float = 1.0) -> np.ndarray:
        """Planar pose ``i_T_j [3] = (x, y, yaw)`` with baseline length ``scale`` (metres)."""
        return np.array([scale * self.direction[0], scale * self.direction[1], self.yaw])


def _usable_matches(f_i: np.ndarray, f_j: np.ndarray, threshold_deg: float, min_inliers: int,
                    fewest: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The solvers' checks: ``[M, 3]`` bearings normalised, and the indices of the matches whose
    two bearings are usable (finite, non-zero); ``ValueError`` on bad shapes or settings."""
    f_i = _bearings("f_i", f_i)
    f_j = _bearings("f_j", f_j, len(f_i))
    if not (math.isfinite(threshold_deg) and threshold_deg > 0):
        raise ValueError(f"threshold_deg must be positive and finite, got {threshold_deg!r}")
    if min_inliers < fewest:
        raise ValueError(f"min_inliers must be >= {fewest}, got {min_inliers!r}")
    f_i, ok_i = _normalise(f_i)
    f_j, ok_j = _normalise(f_j)
    return f_i, f_j, np.flatnonzero(ok_i & ok_j)


def solve_upright_pose(
    f_i: np.ndarray,
    f_j: np.ndarray,
    threshold_deg: float = 1.0,
    confidence: float = 0.999,
    max_iterations: int = 2000,
    min_inliers: int = 8,
    rng: np.random.Generator | int | None = None,
    *,
    max_rotation_share: float = 0.8,
) -> UprightPose | None:
    """Robust relative pose ``(yaw, direction)`` of two upright panoramas from bearing matches.

    LO-RANSAC (:func:`~.robust.ransac`, MSAC score) over :func:`solve_upright_minimal`; a
    match is an inlier when its :func:`upright_residuals` error is below ``threshold_deg`` and
    it passes :func:`upright_cheirality` (points closer to infinity than the threshold pass).
    The best model is refined by :func:`refine_upright` on its inliers, the matches
    re-classified and refined once more, and the covariance taken from the last fit.

    Args:
        f_i, f_j: ``[M, 3]`` bearings (normalised here) of ``M`` matches in cameras ``i``, ``j``
            (e.g. :func:`~.frames.bearings_from_pixels`); rows with NaN/inf or zero vectors are ignored.
        threshold_deg: inlier threshold on the angular epipolar error (degrees).
        confidence: RANSAC confidence of drawing one all-inlier sample.
        max_iterations: bound on the RANSAC samples.
        min_inliers: fewer inliers than this gives ``None``.
        rng: seed or ``numpy.random.Generator`` of the sampling; ``None`` uses seed 0, so the
            result is a pure function of the inputs unless a generator is passed.
        max_rotation_share: the input counts as a pure rotation (no usable baseline) and gives
            ``None`` when at least this share of the inlier count is explained by the rotation
            alone (angle between ``f_i`` and ``Rz(yaw) f_j`` below the threshold).

    Returns:
        :class:`UprightPose`, or ``None`` with fewer than ``min_inliers`` inliers (or usable
        matches), a pure rotation or an undetermined fit.

    Raises:
        ValueError: bearings not ``[M, 3]`` or of different lengths, bad settings.
    """
    f_i, f_j, valid = _usable_matches(f_i, f_j, threshold_deg, min_inliers, 3)
    m = len(f_i)
    if len(valid) < min_inliers:
        return None
    a, b = f_i[valid], f_j[valid]
    th = math.radians(threshold_deg)

    def residuals(model: tuple[float, float]) -> np.ndarray:
        r = np.abs(_residuals_jac(model[0], model[1], a, b, jacobian=False)[0])
        lam_i, lam_j, angle = _depths(model[0], model[1], a, b)
        front = ((lam_i > 0) & (lam_j > 0)) | (angle < th)
        return np.where(front, r, np.inf)

    def solve(idx: np.ndarray) -> list[tuple[float, float]]:
        return solve_upright_minimal(a[idx], b[idx])

    def refine(model: tuple[float, float], inl: np.ndarray) -> tuple[float, float] | None:
        if inl.sum() < 3:
            return None
        yaw, phi, _, _ = refine_upright(a[inl], b[inl], model[0], model[1])
        return (yaw, phi)

    seed = 0 if rng is None else rng
    result = ransac(len(valid), 2, solve, residuals, th, refine=refine, multi=True, confidence=confidence,
                    max_iterations=max_iterations, seed=seed)
    if result is None or result.num_inliers < min_inliers:
        return None
    yaw, phi = result.model
    inl = result.inliers
    for _ in range(3):  # refine on the inliers, re-classify
        yaw, phi, cov, rms = refine_upright(a[inl], b[inl], yaw, phi)
        new = residuals((yaw, phi)) < th
        if new.sum() < min_inliers:
            return None
        if np.array_equal(new, inl):
            break
        inl = new
    else:  # the reported inliers are those of the last fit, and so is its covariance
        yaw, phi, cov, rms = refine_upright(a[inl], b[inl], yaw, phi)
    if cov is None or not np.all(np.isfinite(cov)):
        return None
    rot_only = _depths(yaw, phi, a, b)[2] < th
    if rot_only.sum() >= max_rotation_share * inl.sum():
        return None
    inliers = np.zeros(m, dtype=bool)
    inliers[valid[inl]] = True
    return UprightPose(
        yaw=float(yaw),
        direction=np.array([math.cos(phi), math.sin(phi)]),
        inliers=inliers,
        yaw_std=float(math.sqrt(max(cov[0, 0], 0.0))),
        direction_std=float(math.sqrt(max(cov[1, 1], 0.0))),
        residual_rms=rms,
        iterations=result.iterations,
    )


# ----------------------------------------------------------------------------
# Metric scale
# ----------------------------------------------------------------------------
def _floor_scales(
    az_i: np.ndarray, el_i: np.ndarray, az_g: np.ndarray, el_g: np.ndarray, phi: float, h_i: float, h_j: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per match: log implied scale, heights below cameras ``b_i, b_j`` (baseline units) and
    the sine of the horizontal ray angle, from azimuths/elevations (radians) in ``i``'s axes
    (``az_g``, ``el_g``: of ``Rz(yaw) f_j``) with camera ``j`` at ``(cos phi, sin phi)``."""
    # Angles of the horizontal rays, counter-clockwise from +x (atan2(-x, y) is az = angle - pi/2).
    a, b = az_i + 0.5 * np.pi, az_g + 0.5 * np.pi
    sin_par = np.sin(b - a)  # cross(ua, ug)
    den = np.where(np.abs(sin_par) > _EPS, sin_par, np.nan)
    d_i = np.sin(b - phi) / den  # cross(c, ug) / cross(ua, ug)
    d_j = np.sin(a - phi) / den  # cross(c, ua) / cross(ua, ug)
    b_i, b_j = d_i * np.tan(-el_i), d_j * np.tan(-el_g)
    with np.errstate(invalid="ignore", divide="ignore"):
        log_s = np.log((b_i * h_i + b_j * h_j) / (b_i**2 + b_j**2))
    return log_s, b_i, b_j, sin_par


def floor_scale_candidates(
    f_i: np.ndarray,
    f_j: np.ndarray,
    pose: UprightPose,
    camera_height_i: float,
    camera_height_j: float | None = None,
    *,
    tolerance: float = 0.05,
    bearing_sigma: float | None = None,
    min_parallax_deg: float = 2.0,
    min_depression_deg: float = 5.0,
) -> np.ndarray:
    """Log baseline lengths ``[K]`` (log metres) implied by the inliers of ``pose`` that may be
    floor points, each assuming its point lies on the floor (see :func:`upright_scale_from_floor`,
    whose arguments these are): below both cameras, heights that agree within ``2 * tolerance``
    in log, uncertainty below ``tolerance / 2``. Unsorted; empty when none passes."""
    f_i = _bearings("f_i", f_i)
    f_j = _bearings("f_j", f_j, len(f_i))
    if pose.inliers.shape != (len(f_i),):
        raise ValueError(f"pose.inliers has shape {pose.inliers.shape}, expected ({len(f_i)},)")
    h_i = float(camera_height_i)
    h_j = h_i if camera_height_j is None else float(camera_height_j)
    if not (h_i > 0 and h_j > 0 and math.isfinite(h_i) and math.isfinite(h_j)):
        raise ValueError(f"camera heights must be positive and finite, got {h_i!r}, {h_j!r}")
    sigma = float(pose.residual_rms if bearing_sigma is None else bearing_sigma)
    if not (math.isfinite(sigma) and sigma >= 0):
        raise ValueError(f"bearing_sigma must be non-negative and finite, got {sigma!r}")
    f_i, ok_i = _normalise(f_i)
    f_j, ok_j = _normalise(f_j)
    keep = pose.inliers & ok_i & ok_j
    p, g = f_i[keep], _rotate_z(pose.yaw, f_j[keep])
    angles = [*bearing_angles(p), *bearing_angles(g)]  # az_i, el_i, az_g, el_g
    phi = pose.phi
    log_s, b_i, b_j, sin_par = _floor_scales(*angles, phi, h_i, h_j)
    dep = math.radians(min_depression_deg)
    with np.errstate(invalid="ignore", divide="ignore"):
        ok = (-angles[1] > dep) & (-angles[3] > dep) & (np.abs(sin_par) > math.sin(math.radians(min_parallax_deg)))
        ok &= (b_i > 0) & (b_j > 0) & np.isfinite(log_s)
        ok &= np.abs(np.log(b_i / b_j) - math.log(h_i / h_j)) < 2 * tolerance
    # First-order standard deviation of log s from independent noise on the four angles.
    var = np.zeros(len(log_s))
    step = 1e-6
    for k in range(4):
        moved = list(angles)
        moved[k] = moved[k] + step
        with np.errstate(invalid="ignore", divide="ignore"):
            var += ((_floor_scales(*moved, phi, h_i, h_j)[0] - log_s) / step) ** 2
    with np.errstate(invalid="ignore"):
        ok &= sigma * np.sqrt(var) <= 0.5 * tolerance
    return log_s[ok]


def lowest_cluster(log_values: np.ndarray, tolerance: float = 0.05, min_points: int = 5) -> float | None:
    """The median of the lowest cluster of ``log_values`` (``tolerance`` wide, at least
    ``min_points`` values), moved to its own median; ``None`` when no cluster is that large.

    Points above the floor imply larger scales than floor points (:func:`floor_scale_candidates`),
    so the floor is the lowest cluster."""
    ls = np.sort(np.asarray(log_values, dtype=np.float64))
    if len(ls) < min_points:
        return None
    counts = np.searchsorted(ls, ls + tolerance, side="right") - np.arange(len(ls))
    start = np.flatnonzero(counts >= min_points)
    if len(start) == 0:
        return None
    k = int(start[0])
    centre = float(np.median(ls[k : k + counts[k]]))
    for _ in range(5):  # move the window to the cluster's median
        members = ls[np.abs(ls - centre) <= 0.5 * tolerance]
        if len(members) < min_points:
            return None
        new = float(np.median(members))
        if new == centre:
            break
        centre = new
    return centre


def upright_scale_from_floor(
    f_i: np.ndarray,
    f_j: np.ndarray,
    pose: UprightPose,
    camera_height_i: float,
    camera_height_j: float | None = None,
    *,
    min_points: int = 5,
    tolerance: float = 0.05,
    bearing_sigma: float | None = None,
    min_parallax_deg: float = 2.0,
    min_depression_deg: float = 5.0,
) -> float | None:
    """Metric baseline length ``s`` (metres) of ``pose`` from matched floor points.

    The inlier matches are triangulated in the floor plane from their azimuths with a unit
    baseline (so a height difference between the cameras does not bias it), which gives each
    point's horizontal distances ``d_i, d_j`` and, with its depression angles, its height below
    each camera in baseline units ``b_i = d_i tan(dep_i)``, ``b_j`` likewise. Points below
    both cameras whose two heights agree (``b_i / b_j`` within ``2 * tolerance`` of
    ``h_i / h_j`` in log) each imply a scale ``(b_i h_i + b_j h_j) / (b_i^2 + b_j^2)``, whose
    standard deviation is propagated from ``bearing_sigma``; points more uncertain than
    ``tolerance / 2`` (far, near the horizon or near the baseline) are dropped
    (:func:`floor_scale_candidates`). Points above the floor imply larger scales, so the floor
    is the lowest cluster of implied scales (``tolerance`` wide in log, at least ``min_points``
    points, :func:`lowest_cluster`), and ``s`` is its median.

    Args:
        f_i, f_j: ``[M, 3]`` bearings of the matches that gave ``pose``.
        pose: :class:`UprightPose` from :func:`solve_upright_pose` (its inliers are used).
        camera_height_i: height of camera ``i`` above the floor (metres).
        camera_height_j: height of camera ``j`` (metres; default: ``camera_height_i``).
        min_points: fewest floor points accepted.
        tolerance: relative width of the floor cluster (log scale).
        bearing_sigma: angular noise of a bearing (radians; default: ``pose.residual_rms``).
        min_parallax_deg: points whose horizontal rays meet at a smaller angle are skipped.
        min_depression_deg: points closer to the horizon (in either view) are skipped.

    Returns:
        ``s`` (metres; ``pose.i_T_j(s)`` is the metric pose), or ``None`` with too few floor
        points.
    """
    log_s = floor_scale_candidates(f_i, f_j, pose, camera_height_i, camera_height_j, tolerance=tolerance,
                                   bearing_sigma=bearing_sigma, min_parallax_deg=min_parallax_deg,
                                   min_depression_deg=min_depression_deg)
    centre = lowest_cluster(log_s, tolerance, min_points)
    return None if centre is None else float(math.exp(centre))


# ----------------------------------------------------------------------------
# Known rotation
# ----------------------------------------------------------------------------
def solve_direction_known_yaw(
    f_i: np.ndarray,
    f_j: np.ndarray,
    yaw: float,
    threshold_deg: float = 1.0,
    min_inliers: int = 5,
    confidence: float = 0.999,
    max_iterations: int = 200,
    rng: np.random.Generator | int | None = None,
) -> UprightPose | None:
    """Baseline direction of two upright panoramas whose relative ``yaw`` is known.

    With the rotation fixed, the epipolar constraint ``f_i · (t × Rz(yaw) f_j) = 0`` leaves one
    degree of freedom, the angle ``phi`` of ``t``, so one match is a minimal sample: ``t`` is
    horizontal and normal to ``f_i × Rz(yaw) f_j``, its sign the one that puts the point in front
    of both cameras. LO-RANSAC (:func:`~.robust.ransac`, MSAC score) over that solver, inliers as
    in :func:`solve_upright_pose` (angular epipolar error below ``threshold_deg``, in front of
    both cameras or at infinity), then least squares on ``phi`` alone.

    Args:
        f_i, f_j: ``[M, 3]`` bearings of ``M`` matches in cameras ``i`` and ``j``.
        yaw: the yaw of ``i_T_j`` (radians), e.g. one of the Manhattan hypotheses.
        threshold_deg: inlier threshold on the angular epipolar error (degrees).
        min_inliers: fewer inliers than this gives ``None``.
        confidence, max_iterations: RANSAC's confidence and bound on the samples.
        rng: seed or generator of the sampling (``None``: seed 0).

    Returns:
        :class:`UprightPose` with ``yaw`` as given and ``yaw_std = 0`` (its ``inliers`` feed
        :func:`upright_scale_from_floor`), or ``None`` with fewer than ``min_inliers`` inliers,
        a pure rotation (at least 80% of the inliers explained by the rotation alone) or an
        undetermined fit.
    """
    from scipy.optimize import least_squares

    f_i, f_j, valid = _usable_matches(f_i, f_j, threshold_deg, min_inliers, 2)
    yaw = float(yaw)
    m = len(f_i)
    if len(valid) < min_inliers:
        return None
    a, b = f_i[valid], _rotate_z(yaw, f_j[valid])
    b_own = f_j[valid]
    th = math.radians(threshold_deg)
    normals = np.cross(a, b)                                   # [M, 3]; t . n = 0

    def residuals(phi: float) -> np.ndarray:
        r = np.abs(_residuals_jac(yaw, phi, a, b_own, jacobian=False)[0])
        lam_i, lam_j, angle = _depths(yaw, phi, a, b_own)
        front = ((lam_i > 0) & (lam_j > 0)) | (angle < th)
        return np.where(front & np.isfinite(r), r, np.inf)

    def solve(idx: np.ndarray) -> list[float]:
        nx_, ny_ = normals[idx[0], 0], normals[idx[0], 1]
        if math.hypot(nx_, ny_) < 1e-9:
            return []
        phi = math.atan2(nx_, -ny_)
        lam = np.concatenate(_depths(yaw, phi, a[idx], b_own[idx])[:2])
        if not np.all(np.isfinite(lam)):
            return []
        return [phi] if np.all(lam > 0) else [float(wrap_angle(phi + math.pi))] if np.all(lam < 0) else []

    def fit(phi: float, inl: np.ndarray) -> tuple[float, float]:
        fa, fb = a[inl], b_own[inl]

        def fun(x: np.ndarray) -> np.ndarray:
            return np.nan_to_num(_residuals_jac(yaw, x[0], fa, fb, jacobian=False)[0])

        def jac(x: np.ndarray) -> np.ndarray:
            return _residuals_jac(yaw, x[0], fa, fb, jacobian=True)[1][:, 1:]

        x = least_squares(fun, np.array([phi]), jac=jac, method="lm", xtol=1e-12, ftol=1e-12).x
        r, J = _residuals_jac(yaw, x[0], fa, fb, jacobian=True)
        r, h = np.nan_to_num(r), float(J[:, 1] @ J[:, 1])
        var = float(r @ r) / max(len(r) - 1, 1) / h if h > 1e-12 else math.inf
        return float(wrap_angle(x[0])), var

    def refine(phi: float, inl: np.ndarray) -> float | None:
        return fit(phi, inl)[0] if inl.sum() >= 2 else None

    seed = 0 if rng is None else rng
    result = ransac(len(valid), 1, solve, residuals, th, refine=refine, multi=True, confidence=confidence,
                    max_iterations=max_iterations, seed=seed)
    if result is None or result.num_inliers < min_inliers:
        return None
    phi, inl = float(result.model), result.inliers
    for _ in range(3):
        phi, var = fit(phi, inl)
        new = residuals(phi) < th
        if new.sum() < min_inliers:
            return None
        if np.array_equal(new, inl):
            break
        inl = new
    else:       # no fixed point: the inliers of the last fit (all in front, residuals finite)
        phi, var = fit(phi, inl)
        inl = residuals(phi) < th
        if inl.sum() < min_inliers:
            return None
    if not math.isfinite(var):
        return None
    if (_depths(yaw, phi, a, b_own)[2] < th).sum() >= 0.8 * inl.sum():
        return None
    inliers = np.zeros(m, dtype=bool)
    inliers[valid[inl]] = True
    r = residuals(phi)[inl]
    return UprightPose(yaw=float(wrap_angle(yaw)), direction=np.array([math.cos(phi), math.sin(phi)]), inliers=inliers,
                       yaw_std=0.0, direction_std=float(math.sqrt(var)), residual_rms=float(np.sqrt(np.mean(r * r))),
                       iterations=result.iterations)
