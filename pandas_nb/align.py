r"""Rigid alignment of a target (a scan, a point cloud) to a source surface, without correspondences.

The encoder is not rotation invariant: a scan in its own frame gets another code than the same
surface in the frame the model was trained in. :func:`rigid_align` finds the rotation ``R`` and
translation ``t`` that bring target points ``P`` onto the source surface S,

.. math:: \min_{R \in SO(3),\, t} \; \sum_{i \in \mathcal K} \| R p_i + t - c_S(R p_i + t) \|^2,

where ``c_S(x)`` is the closest point of S to ``x`` (exact point-to-triangle,
``igl.point_mesh_squared_distance``) and ``K`` keeps the fraction ``trim`` of the points with the
smallest distances (trimmed ICP, Chetverikov et al. 2002), minimised point-to-plane (:func:`icp`). Trimming matters twice: a scan has holes
and noise, and a target is usually in another *pose* than the source, so only the part that did
not move (for a hand: the palm and the wrist) can be matched rigidly.

ICP only finds the nearest local minimum, so it is run from several starts and the lowest trimmed residual wins:

* the identity (the centroids matched): the caller's frame, right when the misalignment is small;
* the four proper rotations that map the target's principal axes onto the source's (the axes of
  the area-weighted covariance, ordered by variance; the sign of each axis is ambiguous, and the
  four sign patterns with determinant +1 are the candidates).

A non-identity start wins only if its residual is below ``prefer_identity`` times the identity
start's, so a nearly symmetric shape is not turned around for a tiny gain.

Arrays: ``V (n, 3) float64``, ``F (m, 3) int64``; a target may be a point cloud (``F = None``).

>>> import numpy as np
>>> from scipy.spatial.transform import Rotation
>>> from pandas_nb.operators import icosphere
>>> V, F = icosphere(3)
>>> V = V * [1.5, 1.0, 0.6]
>>> R = Rotation.from_rotvec([0.2, -0.25, 0.1]).as_matrix()
>>> fit = rigid_align(V @ R.T + [0.3, 0.0, -0.1], F, V, F)
>>> bool(np.abs(fit.rotation @ R - np.eye(3)).max() < 1e-3), fit.residual < 1e-3
(True, True)
"""

from __future__ import annotations

from dataclasses import dataclass

import igl
import numpy as np

from .mesh import as_mesh_arrays, face_areas, face_normals
from .metrics import sample_surface

__all__ = ["RigidAlignment", "procrustes", "principal_axes", "icp", "rigid_align", "fit_translation",
           "RotationSearch", "refine_alignment"]


@dataclass(frozen=True)
class RigidAlignment:
    """A rigid map ``x -> rotation @ x + translation`` and how well it fits.

    Attributes:
        rotation: (3, 3) float64, ``det = +1``.
        translation: (3,) float64.
        residual: RMS of the trimmed point-to-surface distances after alignment (coordinate units).
        start: which start won: ``"identity"`` or ``"axes k"`` (k = 0..3, see the module docstring).
        residuals: the final residual of every start, in the order they were tried.
    """

    rotation: np.ndarray
    translation: np.ndarray
    residual: float
    start: str
    residuals: tuple = ()

    def apply(self, X) -> np.ndarray:
        """``(..., 3)`` points ``X`` mapped by the alignment."""
        return np.asarray(X, dtype=np.float64) @ self.rotation.T + self.translation

    @property
    def angle_degrees(self) -> float:
        """Rotation angle of the alignment, in degrees."""
        c = np.clip((np.trace(self.rotation) - 1.0) / 2.0, -1.0, 1.0)
        return float(np.degrees(np.arccos(c)))


def procrustes(P, Q, weights=None) -> tuple[np.ndarray, np.ndarray]:
    r"""Weighted orthogonal Procrustes (Kabsch): ``R, t`` minimising ``sum_i w_i |R p_i + t - q_i|^2``
    over rotations (``det R = +1``, no reflection) and translations.

    Args:
        P, Q: (k, 3) corresponding points. weights: (k,) non-negative, default all ones.

    Returns:
        R (3, 3) float64, t (3,) float64.
    """
    P = np.asarray(P, dtype=np.float64)
    Q = np.asarray(Q, dtype=np.float64)
    if P.shape != Q.shape or P.ndim != 2 or P.shape[1] != 3 or len(P) < 3:
        raise ValueError(f"procrustes: P and Q must be (k, 3) with k >= 3 and equal shapes, got {P.shape}, {Q.shape}")
    w = np.ones(len(P)) if weights is None else np.asarray(weights, dtype=np.float64)
    if w.shape != (len(P),) or (w < 0).any() or not w.sum() > 0:
        raise ValueError("procrustes: weights must be (k,) non-negative with a positive sum")
    w = w / w.sum()
    cp, cq = w @ P, w @ Q
    H = (P - cp).T @ (w[:, None] * (Q - cq))
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0
    R = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    return R, cq - R @ cp


def principal_axes(X, weights=None) -> tuple[np.ndarray, np.ndarray]:
    """Centroid (3,) and principal axes (3, 3) (columns, by decreasing variance, right-handed) of
    points ``X (k, 3)`` with optional weights (k,)."""
    X = np.asarray(X, dtype=np.float64)
    w = np.ones(len(X)) if weights is None else np.asarray(weights, dtype=np.float64)
    w = w / w.sum()
    c = w @ X
    C = (X - c).T @ (w[:, None] * (X - c))
    evals, axes = np.linalg.eigh(C)
    axes = axes[:, ::-1].copy()
    if np.linalg.det(axes) < 0:
        axes[:, 2] *= -1
    return c, axes


class _Surface:
    """Closest-point queries on one mesh (an ``igl.AABB`` tree built once)."""

    def __init__(self, V, F):
        self.V, self.F = np.ascontiguousarray(V, dtype=np.float64), np.ascontiguousarray(F, dtype=np.int64)
        self.normals = face_normals(self.V, self.F)
        self.tree = igl.AABB()
        self.tree.init(self.V, self.F)

    def closest(self, X) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(k,) squared distances, (k, 3) closest points and (k, 3) normals of their faces, for ``X (k, 3)``."""
        d2, I, C = self.tree.squared_distance(self.V, self.F, np.ascontiguousarray(X, dtype=np.float64))
        return np.maximum(d2, 0.0), C, self.normals[I]


def _rotation(omega) -> np.ndarray:
    """Rodrigues: the rotation by ``|omega|`` about ``omega / |omega|``."""
    a = float(np.linalg.norm(omega))
    if a < 1e-15:
        return np.eye(3)
    k = omega / a
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(a) * K + (1.0 - np.cos(a)) * K @ K


def icp(P, V, F, R0=None, t0=None, trim: float = 0.7, max_iterations: int = 50, tol: float = 1e-6,
        surface=None) -> tuple[np.ndarray, np.ndarray, float]:
    r"""Trimmed point-to-plane ICP of points ``P (k, 3)`` onto the mesh ``(V, F)`` from ``(R0, t0)``.

    Each iteration maps P, finds the closest surface points ``c_i`` and their face normals
    ``n_i``, keeps the ``trim`` fraction of the pairs with the smallest distances and takes the
    Gauss-Newton step of :math:`\sum_i ((R p_i + t - c_i) \cdot n_i)^2` in the rotation vector and
    the translation (Chen and Medioni 1992; it converges in a few steps where point-to-point ICP
    slides along the surface). It stops when the trimmed RMS distance changes by less than ``tol``
    (relative) or after ``max_iterations``.

    Returns:
        R (3, 3), t (3,), residual (trimmed RMS point-to-surface distance at the result).
    """
    if not 0 < trim <= 1:
        raise ValueError(f"icp: trim must be in (0, 1], got {trim}")
    surf = _Surface(V, F) if surface is None else surface
    P = np.asarray(P, dtype=np.float64)
    R = np.eye(3) if R0 is None else np.asarray(R0, dtype=np.float64)
    t = np.zeros(3) if t0 is None else np.asarray(t0, dtype=np.float64)
    keep = max(6, int(round(trim * len(P))))

    def trimmed(R, t):
        X = P @ R.T + t
        d2, C, N = surf.closest(X)
        idx = np.argpartition(d2, keep - 1)[:keep]
        return float(np.sqrt(d2[idx].mean())), X[idx], C[idx], N[idx]

    res, X, C, N = trimmed(R, t)
    for _ in range(max_iterations):
        A = np.hstack([np.cross(X, N), N])
        b = -((X - C) * N).sum(1)
        step = np.linalg.lstsq(A, b, rcond=None)[0]
        dR = _rotation(step[:3])
        R_new, t_new = dR @ R, dR @ t + step[3:]
        res_new, X_n, C_n, N_n = trimmed(R_new, t_new)
        if res_new > res:  # a Gauss-Newton step that does not help: stop at the last good map
            break
        done = res - res_new <= tol * max(res, 1e-300)
        R, t, res, X, C, N = R_new, t_new, res_new, X_n, C_n, N_n
        if done:
            break
    return R, t, res


def _target_points(V_T, F_T, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Points and weights standing for the target surface: area-uniform samples of a mesh (equal
    weights), or the points of a point cloud (subsampled to ``n``)."""
    if F_T is None or len(F_T) == 0:
        P = np.asarray(V_T, dtype=np.float64)
        if len(P) > n:
            P = P[np.random.default_rng(seed).choice(len(P), n, replace=False)]
        return P, np.ones(len(P))
    A = face_areas(V_T, F_T)
    if not A.sum() > 0:
        raise ValueError("rigid_align: the target's faces have zero total area")
    return sample_surface(V_T, F_T[A > 0], n, seed), np.ones(n)


def rigid_align(V_T, F_T, V_S, F_S, n_samples: int = 3000, trim: float = 0.7, starts: str = "axes",
                prefer_identity: float = 0.9, seed: int = 0, max_iterations: int = 60) -> RigidAlignment:
    """The rigid map that brings the target ``(V_T, F_T)`` onto the source surface ``(V_S, F_S)``.

    Args:
        V_T: (k, 3) target vertices or points. F_T: (l, 3) its faces, or ``None`` for a point cloud
            (any connectivity; non-manifold faces are fine, only their areas are used).
        V_S, F_S: the source mesh.
        n_samples: target points used (area-uniform samples of a mesh, a subset of a cloud).
        trim: fraction of the closest pairs each ICP step fits (see the module docstring).
        starts: ``"identity"`` (one ICP run from the caller's frame) or ``"axes"`` (also the four
            principal-axes starts).
        prefer_identity: a principal-axes start wins only with a residual below this factor times
            the identity start's.
        seed: sampling seed (the result is deterministic for a seed).

    Returns:
        :class:`RigidAlignment` (apply it to the target with ``.apply(V_T)``).
    """
    V_S, F_S = as_mesh_arrays(V_S, F_S, "rigid_align source")
    V_T = np.asarray(V_T, dtype=np.float64)
    if V_T.ndim != 2 or V_T.shape[1] != 3 or len(V_T) < 3 or not np.isfinite(V_T).all():
        raise ValueError(f"rigid_align: target points must be a finite (k, 3) array with k >= 3, got {V_T.shape}")
    if F_T is not None and len(F_T):
        V_T, F_T = as_mesh_arrays(V_T, F_T, "rigid_align target")
    if starts not in ("identity", "axes"):
        raise ValueError(f"rigid_align: starts must be 'identity' or 'axes', got {starts!r}")
    P, w = _target_points(V_T, F_T, int(n_samples), seed)
    S_pts = sample_surface(V_S, F_S, int(n_samples), seed + 1)
    c_T, axes_T = principal_axes(P, w)
    c_S, axes_S = principal_axes(S_pts)
    candidates = [("identity", np.eye(3))]
    if starts == "axes":
        for k, signs in enumerate(([1, 1, 1], [-1, -1, 1], [-1, 1, -1], [1, -1, -1])):
            candidates.append((f"axes {k}", axes_S @ np.diag(signs) @ axes_T.T))
    fits = []
    surf = _Surface(V_S, F_S)
    for name, R0 in candidates:
        R, t, res = icp(P, V_S, F_S, R0, c_S - R0 @ c_T, trim=trim, max_iterations=max_iterations, surface=surf)
        fits.append((name, R, t, res))
    residuals = tuple(f[3] for f in fits)
    best = 0
    for i in range(1, len(fits)):
        if fits[i][3] < prefer_identity * fits[0][3] and fits[i][3] < fits[best][3]:
            best = i
    name, R, t, res = fits[best]
    return RigidAlignment(rotation=R, translation=t, residual=res, start=name, residuals=residuals)


def fit_translation(P, surface_V, surface_F, t0=None, trim: float = 0.9, iterations: int = 8,
                    surface=None) -> tuple[np.ndarray, float]:
    """Translation ``t`` that brings points ``P (k, 3)`` onto the mesh: trimmed point-to-plane
    steps in ``t`` only (start: ``t0``, default the difference of the centroids of the mesh's
    vertices and of P). Returns ``t (3,)`` and the trimmed RMS point-to-surface distance."""
    surf = _Surface(surface_V, surface_F) if surface is None else surface
    P = np.asarray(P, dtype=np.float64)
    t = surf.V.mean(0) - P.mean(0) if t0 is None else np.asarray(t0, dtype=np.float64)
    keep = max(3, int(round(trim * len(P))))
    for _ in range(iterations + 1):
        d2, C, N = surf.closest(P + t)
        idx = np.argpartition(d2, keep - 1)[:keep]
        res = float(np.sqrt(d2[idx].mean()))
        if _ == iterations:
            break
        X, C, N = P[idx] + t, C[idx], N[idx]
        t = t + np.linalg.lstsq(N, -((X - C) * N).sum(1), rcond=None)[0]
    return t, res


@dataclass(frozen=True)
class RotationSearch:
    """How :func:`refine_alignment` searches: the compass steps and the sampled energy.

    Attributes:
        step_degrees: first step about each axis.
        min_step_degrees: the search stops when the step is halved below this.
        max_evaluations: it also stops after this many reconstructions.
        trim: fraction of the closest target points the energy keeps (:func:`fit_translation`).
        n_samples: target points (area-uniform samples of a mesh, a subset of a cloud).
        seed: their sampling seed.
    """

    step_degrees: float = 8.0
    min_step_degrees: float = 1.0
    max_evaluations: int = 60
    trim: float = 0.9
    n_samples: int = 1000
    seed: int = 0


def refine_alignment(V_T, F_T, reconstruct, F_S, rotation=None, search: RotationSearch | None = None) -> RigidAlignment:
    r"""Rotation of a target chosen by analysis by synthesis: the frame in which a model explains it best.

    A target in another pose than the source cannot be aligned to the source rigidly (the parts
    that moved pull the fit away; on the data_synth hand, ICP onto the rest pose leaves errors of
    5 to 28 degrees). A model trained in one frame, however, reconstructs a target well only when
    the target is given in that frame. So, for a rotation ``R``, let ``X(R) = reconstruct(R)`` be
    the model's reconstruction (on the source's faces ``F_S``) of the target rotated by ``R``, and

    .. math:: E(R) = \min_t \; \mathrm{RMS}_{\mathrm{trim}}\; d(R\, p_i + t,\; X(R)),

    the trimmed RMS distance of the rotated target's points to that reconstruction
    (:func:`fit_translation`). :func:`refine_alignment` minimises ``E`` by a compass search over
    rotation vectors (settings: :class:`RotationSearch`): from ``rotation``, try ``step_degrees``
    about each of the three axes in both directions, move to the best improvement, halve the step
    when none improves, stop below ``min_step_degrees`` or after ``max_evaluations`` reconstructions.

    Args:
        V_T, F_T: the target (``F_T=None`` for a point cloud).
        reconstruct: callable ``rotations (B, 3, 3) -> X (B, n_S, 3)``: encode the target with
            its points rotated by each rotation (about any centre: the encoder does not see
            translation) and decode on the source (one batch per search step).
        F_S: (m, 3) the source's faces (the connectivity of ``X``).
        rotation: (3, 3) start (default the identity), e.g. from :func:`rigid_align`.
        search: :class:`RotationSearch` (``None``: its defaults).

    Returns:
        :class:`RigidAlignment` with ``residual = E(R)`` and ``start = "refined"``; its
        ``translation`` puts the target on ``X(R)``; ``residuals`` lists ``E`` at the start and
        at every rotation tried.
    """
    search = RotationSearch() if search is None else search
    F_S = np.asarray(F_S, dtype=np.int64)
    P, _ = _target_points(np.asarray(V_T, dtype=np.float64), F_T, int(search.n_samples), search.seed)
    R = np.eye(3) if rotation is None else np.asarray(rotation, dtype=np.float64)
    tried: list = []

    def energies(Rs):
        X = np.asarray(reconstruct(np.stack(Rs)), dtype=np.float64)
        if X.ndim != 3 or len(X) != len(Rs) or X.shape[2] != 3 or not np.isfinite(X).all():
            raise ValueError(f"refine_alignment: reconstruct must return finite (B, n, 3) vertices, got {X.shape}")
        out = [fit_translation(P @ Rk.T, Xk, F_S, trim=search.trim, iterations=2)[::-1] for Rk, Xk in zip(Rs, X)]
        tried.extend(e for e, _ in out)
        return out

    best, best_t = energies([R])[0]
    step = np.radians(search.step_degrees)
    while step >= np.radians(search.min_step_degrees) and len(tried) < search.max_evaluations:
        trials = [(_rotation(sgn * step * axis) @ R) for axis in np.eye(3) for sgn in (1.0, -1.0)]
        results = energies(trials)
        k = int(np.argmin([r[0] for r in results]))
        if results[k][0] < best:
            R, (best, best_t) = trials[k], results[k]
        else:
            step /= 2.0
    return RigidAlignment(rotation=R, translation=best_t, residual=best, start="refined", residuals=tuple(tried))

