"""Error metrics between shapes (numpy, float64).

Registered metrics (same connectivity, per-vertex correspondence) and connectivity-free ones
(point-to-surface distances between a mesh and a scan). Every function says how it treats
translation: registered metrics compare positions as they are unless ``align="centroid"`` asks to
remove the difference of vertex means first.

>>> V = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
>>> round(rms_over_diag(V + [0.1, 0, 0], V), 4)
0.0577
>>> rms_over_diag(V + [0.1, 0, 0], V, align="centroid") < 1e-15
True
"""

from __future__ import annotations

import igl
import numpy as np

from .mesh import as_mesh_arrays, bounding_box_diagonal, face_areas, face_normals

__all__ = [
    "mse",
    "rms",
    "rms_over_diag",
    "normal_cosine_distance",
    "sample_surface",
    "point_to_surface",
    "chamfer",
    "hausdorff",
]


def _pair(X, T) -> tuple[np.ndarray, np.ndarray]:
    X = np.asarray(X, dtype=np.float64)
    T = np.asarray(T, dtype=np.float64)
    if X.shape != T.shape or X.shape[-1] != 3:
        raise ValueError(f"registered metric needs two (..., n, 3) arrays of equal shape, got {X.shape} and {T.shape}")
    return X, T


def _align(X: np.ndarray, T: np.ndarray, align: str) -> np.ndarray:
    if align == "none":
        return X
    if align == "centroid":
        return X - X.mean(-2, keepdims=True) + T.mean(-2, keepdims=True)
    raise ValueError(f"align must be 'none' or 'centroid', got {align!r}")


def mse(X, T, align: str = "none") -> float:
    """Mean over vertices (and batch) of the squared Euclidean distance ``|X_i - T_i|^2``."""
    X, T = _pair(X, T)
    return float((((_align(X, T, align) - T) ** 2).sum(-1)).mean())


def rms(X, T, align: str = "none") -> float:
    """Root of :func:`mse`: the RMS vertex error, in the units of the coordinates."""
    return float(np.sqrt(mse(X, T, align)))


def rms_over_diag(X, T, align: str = "none", diag: float | None = None) -> float:
    """RMS vertex error divided by the bounding-box diagonal of ``T`` (or ``diag``)."""
    X, T = _pair(X, T)
    d = bounding_box_diagonal(T) if diag is None else float(diag)
    if d <= 0:
        raise ValueError("rms_over_diag: the bounding-box diagonal is zero")
    return rms(X, T, align) / d


def normal_cosine_distance(X, T, F) -> float:
    """Mean over faces of ``1 - n_j(X) . n_j(T)`` (0 for equal normals, 2 for opposite)."""
    X, T = _pair(X, T)
    F = np.asarray(F, dtype=np.int64)
    return float((1.0 - (face_normals(X, F) * face_normals(T, F)).sum(-1)).mean())


def sample_surface(V, F, n: int, seed: int = 0) -> np.ndarray:
    """(n, 3) points sampled uniformly by area on the surface (deterministic for a seed)."""
    V, F = as_mesh_arrays(V, F)
    if n < 1:
        raise ValueError(f"sample_surface: n must be >= 1, got {n}")
    rng = np.random.default_rng(seed)
    A = face_areas(V, F)
    f = rng.choice(len(F), size=n, p=A / A.sum())
    u, v = rng.random(n), rng.random(n)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    a, b, c = V[F[f, 0]], V[F[f, 1]], V[F[f, 2]]
    return a + u[:, None] * (b - a) + v[:, None] * (c - a)


def point_to_surface(P, V, F) -> np.ndarray:
    """(p,) Euclidean distance from each point of ``P`` (p, 3) to the triangle mesh ``(V, F)``
    (exact point-to-triangle distance, ``igl.point_mesh_squared_distance``)."""
    V, F = as_mesh_arrays(V, F)
    P = np.ascontiguousarray(P, dtype=np.float64).reshape(-1, 3)
    d2 = igl.point_mesh_squared_distance(P, V, F)[0]
    return np.sqrt(np.maximum(d2, 0.0))


def _two_way(Va, Fa, Vb, Fb, n_samples: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    Pa = sample_surface(Va, Fa, n_samples, seed)
    Pb = sample_surface(Vb, Fb, n_samples, seed + 1)
    return point_to_surface(Pa, Vb, Fb), point_to_surface(Pb, Va, Fa)


def chamfer(Va, Fa, Vb, Fb, n_samples: int = 20000, seed: int = 0) -> float:
    """Symmetric Chamfer distance between two surfaces of any connectivity.

    The mean point-to-surface distance of area-uniform samples of each surface to the other,
    averaged over the two directions (units of the coordinates; no alignment is done).
    """
    ab, ba = _two_way(Va, Fa, Vb, Fb, n_samples, seed)
    return float(0.5 * (ab.mean() + ba.mean()))


def hausdorff(Va, Fa, Vb, Fb, n_samples: int = 20000, seed: int = 0) -> float:
    """Symmetric Hausdorff distance estimated on area-uniform samples (and all vertices) of both
    surfaces: the largest point-to-surface distance in either direction."""
    ab, ba = _two_way(Va, Fa, Vb, Fb, n_samples, seed)
    va = point_to_surface(Va, Vb, Fb)
    vb = point_to_surface(Vb, Va, Fa)
    return float(max(ab.max(), ba.max(), va.max(), vb.max()))
