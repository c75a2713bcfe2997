"""Error metrics between shapes (numpy, float64).

Every metric states its units and how it treats translation.

* **Registered** metrics compare two vertex arrays of one connectivity vertex by vertex:
  :func:`mse` (the paper's definition: mean over vertices of the squared distance, in squared
  units of the coordinates), :func:`rms`, :func:`rms_over_diag` (RMS over the bounding-box
  diagonal, unitless). They compare positions as they are unless ``align="centroid"`` asks to
  remove the difference of vertex means first.
* **Normals**: :func:`normal_cosine_distance` (cosd, unitless in [0, 2]) and
  :func:`normal_angle` (degrees); translation-invariant.
* **Distortion** of a deformed mesh against a reference (e.g. the rest shape):
  :func:`edge_length_distortion` and :func:`area_distortion`, mean relative changes (unitless),
  invariant to translation and rotation; per edge, :func:`edge_length_changes` and
  :func:`dihedral_angle_changes` (how much the fold between two neighbouring faces changed, in
  degrees: a crease, such as the seam of a binary mask, shows as a large value), on the edges of
  :func:`pandas_nb.mesh.edges_of` and :func:`interior_edges`.
* **Locality** of an edit: :func:`locality`, displacement outside a region over displacement
  inside it (unitless); :func:`displacement_outside`, how far the vertices outside a per-face mask
  moved, over the source's bounding-box diagonal. Translation counts in both (they are measured
  as the method placed the result).
* **Connectivity-free** distances between surfaces: :func:`chamfer`, :func:`hausdorff` (units of
  the coordinates; no alignment). Points are sampled uniformly by area (:func:`sample_surface`)
  or taken from a :class:`SurfaceSampling`, a fixed set of barycentric samples on one
  connectivity that can be evaluated on any vertex positions, so that every method whose output
  has that connectivity is scored with the same samples.

>>> V = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
>>> round(rms_over_diag(V + [0.1, 0, 0], V), 4)
0.0577
>>> rms_over_diag(V + [0.1, 0, 0], V, align="centroid") < 1e-15
True
"""

from __future__ import annotations

import igl
import numpy as np

from .mesh import as_face_array, as_mesh_arrays, bounding_box_diagonal, edges_of, face_areas, face_normals
from .poisson import untouched_vertices

__all__ = [
    "mse",
    "rms",
    "rms_over_diag",
    "normal_cosine_distance",
    "normal_angle",
    "edge_length_distortion",
    "edge_length_changes",
    "area_distortion",
    "interior_edges",
    "dihedral_angles",
    "dihedral_angle_changes",
    "locality",
    "displacement_outside",
    "sample_surface",
    "SurfaceSampling",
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
    """Mean over vertices (and batch) of the squared Euclidean distance ``|X_i - T_i|^2``.

    Units: squared units of the coordinates. Translation: as given (``align="none"``) or after
    moving X's vertex mean onto T's (``"centroid"``).
    """
    X, T = _pair(X, T)
    return float((((_align(X, T, align) - T) ** 2).sum(-1)).mean())


def rms(X, T, align: str = "none") -> float:
    """Root of :func:`mse`: the RMS vertex error, in the units of the coordinates."""
    return float(np.sqrt(mse(X, T, align)))


def rms_over_diag(X, T, align: str = "none", diag: float | None = None) -> float:
    """RMS vertex error divided by the bounding-box diagonal of ``T`` (or ``diag``); unitless."""
    X, T = _pair(X, T)
    d = bounding_box_diagonal(T) if diag is None else float(diag)
    if d <= 0:
        raise ValueError("rms_over_diag: the bounding-box diagonal is zero")
    return rms(X, T, align) / d


def normal_cosine_distance(X, T, F) -> float:
    """Mean over faces of ``1 - n_j(X) . n_j(T)`` (0 for equal normals, 2 for opposite).

    Unitless; invariant to translation and to scaling of either shape.
    """
    X, T = _pair(X, T)
    F = np.asarray(F, dtype=np.int64)
    return float((1.0 - (face_normals(X, F) * face_normals(T, F)).sum(-1)).mean())


def normal_angle(X, T, F) -> float:
    """Mean over faces of the angle between the normals of ``X`` and ``T``, in degrees."""
    X, T = _pair(X, T)
    F = np.asarray(F, dtype=np.int64)
    c = np.clip((face_normals(X, F) * face_normals(T, F)).sum(-1), -1.0, 1.0)
    return float(np.degrees(np.arccos(c)).mean())


def edge_length_changes(X, V_ref, F) -> np.ndarray:
    """Per undirected edge, ``|l_e(X) / l_e(V_ref) - 1|``: ``(e,) float64`` in the order of
    :func:`pandas_nb.mesh.edges_of` ``(F)``.

    ``X``, ``V_ref`` (n, 3) share the faces ``F``. Unitless; invariant to rigid motions of either
    shape. Edges of zero reference length are refused.
    """
    X, V_ref = _pair(X, V_ref)
    E, _ = edges_of(F)
    l_ref = np.linalg.norm(V_ref[E[:, 0]] - V_ref[E[:, 1]], axis=1)
    if not (l_ref > 0).all():
        raise ValueError("edge_length_changes: the reference has edges of zero length")
    l = np.linalg.norm(X[E[:, 0]] - X[E[:, 1]], axis=1)
    return np.abs(l / l_ref - 1.0)


def edge_length_distortion(X, V_ref, F) -> float:
    """Mean over undirected edges of ``|l_e(X) / l_e(V_ref) - 1|`` (:func:`edge_length_changes`).

    ``X``, ``V_ref`` (n, 3) share the faces ``F``. Unitless (0.01 = edges change by 1% on
    average); invariant to rigid motions of either shape. Edges of zero reference length are
    refused.
    """
    return float(edge_length_changes(X, V_ref, F).mean())


def area_distortion(X, V_ref, F) -> float:
    """Mean over faces of ``|A_j(X) / A_j(V_ref) - 1|``: unitless, rigid-motion invariant.
    Faces of zero reference area are refused."""
    X, V_ref = _pair(X, V_ref)
    F = np.asarray(F, dtype=np.int64)
    a_ref = face_areas(V_ref, F)
    if not (a_ref > 0).all():
        raise ValueError("area_distortion: the reference has faces of zero area")
    return float(np.abs(face_areas(X, F) / a_ref - 1.0).mean())


def interior_edges(F) -> tuple[np.ndarray, np.ndarray]:
    """The edges shared by exactly two faces, and those two faces.

    Args:
        F: (m, 3) faces.

    Returns:
        E: (e, 2) int64 sorted vertex pairs (in the order of :func:`pandas_nb.mesh.edges_of`, boundary
        and non-manifold edges left out); faces: (e, 2) int64 the two faces of each edge, lower index
        first.

    >>> E, faces = interior_edges(np.array([[0, 1, 2], [0, 2, 3]]))
    >>> E.tolist(), faces.tolist()
    ([[0, 2]], [[0, 1]])
    """
    F = as_face_array(F, None, "interior_edges")
    E, count = edges_of(F)
    he = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    lo, hi = he.min(1), he.max(1)
    n = int(F.max()) + 1
    edge_of = np.searchsorted(E[:, 0] * n + E[:, 1], lo * n + hi)      # E is sorted by (lo, hi)
    face_of = np.tile(np.arange(len(F)), 3)
    keep = count[edge_of] == 2
    order = np.lexsort((face_of[keep], edge_of[keep]))
    pairs = face_of[keep][order].reshape(-1, 2)
    return E[count == 2], pairs


def dihedral_angles(V, F) -> np.ndarray:
    """``(e,) float64`` angle in degrees between the normals of the two faces of every interior
    edge (:func:`interior_edges` order): 0 where the surface is flat across the edge, larger where it
    folds. Faces of zero area count as flat against their neighbour."""
    V, F = as_mesh_arrays(V, F, "dihedral_angles")
    _, faces = interior_edges(F)
    n = face_normals(V, F)
    c = np.clip((n[faces[:, 0]] * n[faces[:, 1]]).sum(-1), -1.0, 1.0)
    return np.degrees(np.arccos(c))


def dihedral_angle_changes(X, V_ref, F, per: str = "edge") -> np.ndarray:
    """How much the fold between neighbouring faces changed from ``V_ref`` to ``X``, in degrees.

    Per interior edge (:func:`interior_edges` order), ``|theta_e(X) - theta_e(V_ref)|`` with
    ``theta_e`` the angle between the normals of the edge's two faces (:func:`dihedral_angles`).
    A rigid motion changes nothing; bending a smooth surface changes every edge a little; a crease
    (the seam where a binary mask stops a deformation) concentrates the change on a few edges.
    Invariant to translation, rotation and scaling of either shape.

    Args:
        X, V_ref: (n, 3) vertices on the faces ``F`` (m, 3).
        per: ``"edge"``: ``(e,)`` one value per interior edge; ``"face"``: ``(m,)`` the largest value
            among each face's interior edges (0 for a face without one), to draw on the surface.
    """
    X, V_ref = _pair(X, V_ref)
    if per not in ("edge", "face"):
        raise ValueError(f"dihedral_angle_changes: per must be 'edge' or 'face', got {per!r}")
    change = np.abs(dihedral_angles(X, F) - dihedral_angles(V_ref, F))
    if per == "edge":
        return change
    _, faces = interior_edges(F)
    out = np.zeros(len(np.asarray(F)))
    np.maximum.at(out, faces.ravel(), np.repeat(change, 2))
    return out


def locality(X, V_S, inside) -> float:
    """Displacement outside a region relative to inside it.

    .. math:: \\frac{\\operatorname{mean}_{i \\notin R} |X_i - S_i|}{\\operatorname{mean}_{i \\in R} |X_i - S_i|}

    Args:
        X: (n, 3) the edited shape, placed where the method put it (translation counts: a method
            that shifts the whole shape is not local).
        V_S: (n, 3) the shape before the edit.
        inside: (n,) boolean region R (e.g. the vertices that a mask touches).

    Returns:
        Unitless ratio; 0 when nothing outside R moved.

    Raises:
        ValueError: an empty region or complement, or a region that did not move at all.
    """
    X, V_S = _pair(X, V_S)
    inside = np.asarray(inside)
    if inside.dtype != bool or inside.shape != (len(X),):
        raise ValueError(f"locality: inside must be a boolean (n,) vertex mask with n={len(X)}, got {inside.dtype} {inside.shape}")
    if inside.all() or not inside.any():
        raise ValueError("locality: the region and its complement must both hold vertices")
    d = np.linalg.norm(X - V_S, axis=1)
    moved = d[inside].mean()
    if moved == 0:
        raise ValueError("locality: nothing inside the region moved, the ratio is undefined")
    return float(d[~inside].mean() / moved)


def displacement_outside(X, V, F, mask_faces) -> dict:
    """How far the vertices outside a mask moved, relative to the source's bounding-box diagonal.

    A vertex is outside when none of its faces has a non-zero mask value (the vertices the model
    leaves untouched, :func:`pandas_nb.poisson.untouched_vertices`); the others are inside.

    Args:
        X: (n, 3) deformed vertices, placed where the method put them (translation counts).
        V: (n, 3) source vertices; F: (m, 3) faces.
        mask_faces: (m,) per-face mask in [0, 1].

    Returns:
        dict with ``n_outside`` (int), ``mean_outside`` and ``max_outside`` (``||X_i - V_i|| / diag``
        over the outside vertices, NaN when there is none), ``mean_inside`` (NaN when none).

    >>> V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]])
    >>> F = np.array([[0, 1, 2], [1, 3, 2]])
    >>> X = V + [[0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, np.sqrt(2)]]
    >>> d = displacement_outside(X, V, F, np.array([0.0, 1.0]))
    >>> d["n_outside"], round(d["mean_outside"], 6), round(d["mean_inside"], 6)
    (1, 0.0, 0.333333)
    """
    X, V = _pair(X, V)
    F = np.asarray(F, dtype=np.int64)
    mask_faces = np.asarray(mask_faces, dtype=np.float64)
    if mask_faces.shape != (len(F),):
        raise ValueError(f"displacement_outside: mask_faces must have shape ({len(F)},), got {mask_faces.shape}")
    d = np.linalg.norm(X - V, axis=1) / bounding_box_diagonal(V)
    outside = untouched_vertices(F, mask_faces > 0, len(V))
    return {"n_outside": int(outside.sum()),
            "mean_outside": float(d[outside].mean()) if outside.any() else float("nan"),
            "max_outside": float(d[outside].max()) if outside.any() else float("nan"),
            "mean_inside": float(d[~outside].mean()) if (~outside).any() else float("nan")}


def sample_surface(V, F, n: int, seed: int = 0) -> np.ndarray:
    """(n, 3) points sampled uniformly by area on the surface (deterministic for a seed)."""
    V, F = as_mesh_arrays(V, F)
    return SurfaceSampling(V, F, n, seed).points(V)


class SurfaceSampling:
    """Fixed area-uniform samples on a mesh, as face indices and barycentric coordinates.

    Drawn once uniformly by area on ``(V, F)``; :meth:`points` evaluates the same samples on any
    other vertex positions with the faces ``F``, so that the surfaces of several methods (all on
    ``F``) are sampled identically.

    Args:
        V: (n, 3) vertices the areas are taken from; F: (m, 3) faces.
        n: number of samples (>= 1); seed: generator seed.

    Attributes:
        faces: (n,) int64 face of each sample; bary: (n, 3) float64 barycentric coordinates.
    """

    def __init__(self, V, F, n: int, seed: int = 0):
        V, F = as_mesh_arrays(V, F, "SurfaceSampling")
        if n < 1:
            raise ValueError(f"sample_surface: n must be >= 1, got {n}")
        rng = np.random.default_rng(seed)
        A = face_areas(V, F)
        if not A.sum() > 0:
            raise ValueError("SurfaceSampling: the mesh has zero area")
        self.F = F
        self.n_vertices = len(V)
        self.faces = rng.choice(len(F), size=n, p=A / A.sum())
        u, v = rng.random(n), rng.random(n)
        flip = u + v > 1
        u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
        self.bary = np.stack([1.0 - u - v, u, v], axis=1)

    def points(self, V) -> np.ndarray:
        """(n_samples, 3) the samples on vertex positions ``V`` ((n, 3), same faces)."""
        V = np.asarray(V, dtype=np.float64)
        if V.shape != (self.n_vertices, 3):
            raise ValueError(f"SurfaceSampling.points: V must have shape ({self.n_vertices}, 3), got {V.shape}")
        return np.einsum("sk,skd->sd", self.bary, V[self.F[self.faces]])


def point_to_surface(P, V, F) -> np.ndarray:
    """(p,) Euclidean distance from each point of ``P`` (p, 3) to the triangle mesh ``(V, F)``
    (exact point-to-triangle distance, ``igl.point_mesh_squared_distance``)."""
    V, F = as_mesh_arrays(V, F)
    P = np.ascontiguousarray(P, dtype=np.float64).reshape(-1, 3)
    d2 = igl.point_mesh_squared_distance(P, V, F)[0]
    return np.sqrt(np.maximum(d2, 0.0))


def _samples(V, F, n_samples: int, seed: int, given) -> np.ndarray:
    if given is None:
        return sample_surface(V, F, n_samples, seed)
    if isinstance(given, SurfaceSampling):
        return given.points(V)
    P = np.asarray(given, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3 or len(P) == 0:
        raise ValueError(f"samples must be a SurfaceSampling or a (p, 3) point array, got shape {P.shape}")
    return P


def _two_way(Va, Fa, Vb, Fb, n_samples: int, seed: int, samples_a, samples_b) -> tuple[np.ndarray, np.ndarray]:
    Pa = _samples(Va, Fa, n_samples, seed, samples_a)
    Pb = _samples(Vb, Fb, n_samples, seed + 1, samples_b)
    return point_to_surface(Pa, Vb, Fb), point_to_surface(Pb, Va, Fa)


def chamfer(Va, Fa, Vb, Fb, n_samples: int = 20000, seed: int = 0, samples_a=None, samples_b=None) -> float:
    """Symmetric Chamfer distance between two surfaces of any connectivity.

    The mean point-to-surface distance of area-uniform samples of each surface to the other,
    averaged over the two directions. Units of the coordinates; no alignment is done.

    Args:
        Va, Fa, Vb, Fb: the two meshes.
        n_samples, seed: samples drawn on each surface when ``samples_a`` / ``samples_b`` are
            not given (``seed`` on a, ``seed + 1`` on b).
        samples_a, samples_b: the samples to use instead: a :class:`SurfaceSampling` of that
            mesh's faces (evaluated on its vertices) or a (p, 3) array of points on it.
    """
    ab, ba = _two_way(Va, Fa, Vb, Fb, n_samples, seed, samples_a, samples_b)
    return float(0.5 * (ab.mean() + ba.mean()))


def hausdorff(Va, Fa, Vb, Fb, n_samples: int = 20000, seed: int = 0, samples_a=None, samples_b=None) -> float:
    """Symmetric Hausdorff distance estimated on area-uniform samples (and all vertices) of both
    surfaces: the largest point-to-surface distance in either direction. Units of the
    coordinates; no alignment. Samples as in :func:`chamfer`."""
    ab, ba = _two_way(Va, Fa, Vb, Fb, n_samples, seed, samples_a, samples_b)
    va = point_to_surface(Va, Vb, Fb)
    vb = point_to_surface(Vb, Va, Fa)
    return float(max(ab.max(), ba.max(), va.max(), vb.max()))
