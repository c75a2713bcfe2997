r"""Registered poses carried onto other triangulations: remeshed sources and scan-like targets for training.

A registered dataset has one connectivity ``F``; a model trained on it sees one triangulation of
each identity. Two training options of :func:`pandas_nb.train.train` show it others, built here
from a second mesh of the same rest surface (a ``remeshed/`` variant of the dataset):

- **Barycentric correspondence.** Every vertex ``p`` of the other mesh is projected on the closest
  point of the registered rest mesh, in face ``f(p)`` with barycentric weights ``w(p)``
  (:func:`barycentric_correspondence`). A registered pose ``X`` then gives the other mesh's
  vertices ``sum_k w_k(p) X[F[f(p), k]]`` (:func:`transfer`): the same piecewise-linear posed
  surface, sampled at other points. The rest pose itself is carried over the same way, so a
  source and its targets on the other mesh are exactly consistent.
- **A triangulation variant** (:class:`Triangulation`): that correspondence for one identity and
  one other mesh, computed once; every posed mesh optionally gets Gaussian noise and holes drawn
  from its own seed, as :func:`data_synth.scan` makes scans (without the rigid misalignment,
  which alignment removes at test time).

>>> import numpy as np
>>> V = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0]]); F = np.array([[0, 1, 2]])
>>> faces, w = barycentric_correspondence(V, F, np.array([[0.25, 0.25, 0.1]]))
>>> faces.tolist(), np.round(w, 6).tolist()
([0], [[0.5, 0.25, 0.25]])
>>> np.round(transfer(2 * V, F, faces, w), 6).tolist()
[[0.5, 0.5, 0.0]]
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components, dijkstra

from .mesh import as_mesh_arrays, bounding_box_diagonal

__all__ = ["barycentric_correspondence", "transfer", "cut_holes", "Triangulation"]


def barycentric_correspondence(V, F, P) -> tuple[np.ndarray, np.ndarray]:
    """Closest point on the mesh ``(V, F)`` of every point ``P``, as a face and barycentric weights.

    Args:
        V: (n, 3) vertices, F: (m, 3) faces of the mesh projected on.
        P: (k, 3) points (e.g. the vertices of another mesh of the same surface).

    Returns:
        faces: (k,) int64 face of each closest point; weights: (k, 3) float64 barycentric weights
        in that face (non-negative, summing to 1), so that ``transfer(V, F, faces, weights)`` is
        the closest points.
    """
    import igl

    V, F = as_mesh_arrays(V, F, "barycentric_correspondence")
    P = np.ascontiguousarray(P, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3:
        raise ValueError(f"barycentric_correspondence: P must be (k, 3), got {P.shape}")
    _, faces, C = igl.point_mesh_squared_distance(P, V, F)
    faces = np.asarray(faces, np.int64)
    T = V[F[faces]]
    w = igl.barycentric_coordinates(np.ascontiguousarray(C), np.ascontiguousarray(T[:, 0]),
                                    np.ascontiguousarray(T[:, 1]), np.ascontiguousarray(T[:, 2]))
    w = np.clip(np.asarray(w, np.float64), 0.0, None)
    return faces, w / w.sum(1, keepdims=True)


def transfer(X, F, faces, weights) -> np.ndarray:
    """Carry poses of the mesh with faces ``F`` over a :func:`barycentric_correspondence`.

    Args:
        X: (n, 3) or (B, n, 3) registered poses. F: (m, 3) their faces.
        faces: (k,) and weights: (k, 3) from :func:`barycentric_correspondence`.

    Returns:
        (k, 3) or (B, k, 3) float64: ``sum_j weights[:, j] X[F[faces, j]]``.
    """
    X = np.asarray(X, np.float64)
    corners = np.asarray(F, np.int64)[np.asarray(faces, np.int64)]
    return np.einsum("...kjc,kj->...kc", X[..., corners, :], np.asarray(weights, np.float64))


def cut_holes(V, F, n_holes: int, radius: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Cut ``n_holes`` holes into a mesh and keep its largest piece.

    A hole removes every face that touches a vertex within graph-geodesic distance ``radius``
    (edge lengths summed) of a random centre vertex; faces at vertices where two boundaries meet
    are removed too (the result stays vertex-manifold), then the largest face-connected piece is
    kept.

    Returns:
        kept: (k,) int64 indices of the kept vertices in ``V`` (sorted); F2: (l, 3) int64 faces
        indexing ``V[kept]``.
    """
    import igl

    V, F = as_mesh_arrays(V, F, "cut_holes")
    if n_holes < 0 or not radius > 0:
        raise ValueError(f"cut_holes: n_holes must be >= 0 and radius > 0, got {n_holes}, {radius}")
    if n_holes:
        E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
        G = sp.csr_matrix((np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1), (E[:, 0], E[:, 1])), shape=(len(V),) * 2)
        centres = rng.choice(len(V), size=min(n_holes, len(V)), replace=False)
        near = np.isfinite(dijkstra(G, directed=False, indices=centres, limit=radius)).any(0)
        F = F[~near[F].any(1)]
        while len(F):
            used = np.zeros(len(V), bool)
            used[F.ravel()] = True
            manifold = np.asarray(igl.is_vertex_manifold(F), bool).ravel()
            bad = np.flatnonzero(~manifold & used[: len(manifold)])
            if len(bad) == 0:
                break
            F = F[~np.isin(F, bad).any(1)]
        if len(F) == 0:
            raise ValueError(f"cut_holes: {n_holes} holes of radius {radius} leave no face")
    A = sp.csr_matrix((np.ones(3 * len(F)), (np.repeat(np.arange(len(F)), 3), F.ravel())), shape=(len(F), len(V)))
    _, lab = connected_components(A @ A.T, directed=False)
    F = F[lab == np.bincount(lab).argmax()]
    kept = np.unique(F)
    remap = np.full(len(V), -1, np.int64)
    remap[kept] = np.arange(len(kept))
    return kept, remap[F]


@dataclass
class Triangulation:
    """Another triangulation of one identity's registered surface, posed with every registered pose.

    Build it with :meth:`from_mesh`; :meth:`pose` gives its mesh for a registered pose.

    Attributes:
        F: (l, 3) int64 faces of the variant. faces, weights: (k,) and (k, 3), the barycentric
        correspondence of its k vertices on the registered mesh. noise: Gaussian noise standard
        deviation as a fraction of the pose's bounding-box diagonal (0: none). holes, hole_radius:
        holes cut into every posed mesh (:func:`cut_holes`, radius as a fraction of the diagonal).
        name: a label.
    """

    F: np.ndarray
    faces: np.ndarray
    weights: np.ndarray
    noise: float = 0.0
    holes: int = 0
    hole_radius: float = 0.04
    name: str = ""

    @classmethod
    def from_mesh(cls, V_rest, F_registered, W, G, holes: int = 0, hole_radius: float = 0.04,
                  noise: float = 0.0, name: str = "") -> "Triangulation":
        """The variant of the registered rest mesh ``(V_rest, F_registered)`` meshed again as ``(W, G)``.

        Args:
            V_rest: (n, 3) registered rest pose; F_registered: (m, 3) its faces.
            W: (k, 3), G: (l, 3) another mesh of the same rest surface (e.g. a ``remeshed/`` rest row).
            holes, hole_radius, noise: what :meth:`pose` does to every posed mesh.
        """
        W, G = as_mesh_arrays(W, G, f"{name or 'triangulation'}")
        if noise < 0 or holes < 0 or not hole_radius > 0:
            raise ValueError(f"Triangulation: noise and holes must be >= 0 and hole_radius > 0, "
                             f"got {noise}, {holes}, {hole_radius}")
        faces, weights = barycentric_correspondence(V_rest, F_registered, W)
        return cls(G, faces, weights, float(noise), int(holes), float(hole_radius), name)

    def pose(self, X, F_registered, seed: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The variant's mesh for the registered pose ``X (n, 3)``: ``(Y (k', 3) float64, G (l', 3)
        int64)``, with noise and holes (if any) drawn from ``seed``. Without holes ``G`` is :attr:`F`."""
        Y = transfer(X, F_registered, self.faces, self.weights)
        rng = np.random.default_rng(seed)
        if self.noise > 0:
            Y = Y + rng.normal(0.0, self.noise * bounding_box_diagonal(Y), Y.shape)
        if self.holes == 0:
            return Y, self.F
        kept, G = cut_holes(Y, self.F, self.holes, self.hole_radius * bounding_box_diagonal(Y), rng)
        return Y[kept], G
