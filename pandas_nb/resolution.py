r"""Two resolutions of one mesh: decimation and the barycentric maps between them.

A large source mesh (the ICT face: 18460 faces) trains slowly: a step costs about linearly in
the number of faces. :func:`coarse_map` decimates the source once and builds the maps that carry
everything between the fine mesh ``(V, F)`` (n vertices, m faces) and the coarse one
``(V_c, F_c)`` (n_c vertices, m_c faces):

- ``down`` ``(n_c, n)``: coarse vertex ``i`` sits at the closest point of the fine rest mesh to
  the decimated vertex, with barycentric coordinates ``(b_0, b_1, b_2)`` in fine face ``f``; row
  ``i`` holds them at the corners of ``f``. Every pose ``X`` of the fine connectivity is carried
  by the same coordinates, ``X_c = down @ X``, and so is any per-vertex field.
- ``up`` ``(n, n_c)``: the reverse, fine vertex -> barycentric coordinates of its closest point
  on the coarse rest mesh ``V_c``.
- ``face_up`` ``(m,)``: the coarse face holding the closest point of each fine face's centroid;
  ``face_down`` ``(m_c,)``: the fine face closest to each coarse face's centroid. Per-face values
  go coarse -> fine by ``face_up`` (piecewise constant) and fine -> coarse by the area-weighted
  mean of the fine faces each coarse face receives through ``face_up`` (``face_down`` where it
  receives none).

Rows of ``down`` and ``up`` sum to 1 and are non-negative, so constants are carried exactly and a
field linear in space is carried exactly to the closest points (``down @ (V a) = C a`` with ``C``
the closest points on the fine mesh). The coarse rest mesh is ``V_c = down @ V``: the decimated
vertices moved onto the fine surface, so the coarse source is a pose of the fine one like any
other.

Decimation is libigl's quadric-error edge collapse (``igl.qslim``, default) or shortest-edge
collapse (``igl.decimate``); both keep the boundary loops of an open mesh as loops (the ICT face
keeps its rim, mouth and eye openings). The result is checked with
:func:`pandas_nb.mesh.validate_mesh` and must keep the fine mesh's numbers of components and
boundary loops, else ``ValueError``. Decimation is deterministic, so the same source gives the
same coarse mesh in training and at inference.

>>> from pandas_nb.operators import icosphere
>>> V, F = icosphere(3)
>>> R = coarse_map(V, F, 320)
>>> R.n_faces_coarse <= 320, R.down.shape == (R.n_vertices_coarse, len(V))
(True, True)
>>> bool(np.allclose(R.down @ np.ones(len(V)), 1.0))
True
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .cache import content_key
from .mesh import as_mesh_arrays, boundary_loops, connected_components, face_areas, validate_mesh

__all__ = ["DECIMATORS", "decimate", "closest_point_weights", "ResolutionMap", "coarse_map", "CoarseMeshes"]

#: decimation rules: name -> libigl function
DECIMATORS = ("qslim", "shortest_edge")


def decimate(V, F, faces: int, method: str = "qslim") -> tuple[np.ndarray, np.ndarray]:
    """Decimate ``(V, F)`` to at most ``faces`` triangles with libigl.

    Args:
        V: (n, 3) float64 vertices. F: (m, 3) int64 faces, a valid mesh.
        faces: target face count, ``>= 4`` and below ``m``.
        method: ``"qslim"`` (quadric error, ``igl.qslim``) or ``"shortest_edge"``
            (``igl.decimate``: shortest edge first, collapsed to its midpoint).

    Returns:
        ``U (n_c, 3) float64``, ``G (m_c, 3) int64``: the decimated mesh (vertices where the
        collapses put them, not on the input surface; see :func:`coarse_map`).

    Raises:
        ValueError: bad arguments; a result above ``faces`` faces (libigl stops where a collapse
            would change the topology); a result that is not a valid mesh, or that changed the
            number of connected components or boundary loops.
    """
    import igl

    V, F = as_mesh_arrays(V, F, "decimate")
    if method not in DECIMATORS:
        raise ValueError(f"decimate: method must be one of {DECIMATORS}, got {method!r}")
    if not isinstance(faces, (int, np.integer)) or isinstance(faces, bool) or not 4 <= faces < len(F):
        raise ValueError(f"decimate: faces must be an integer in [4, {len(F) - 1}] (the mesh has {len(F)}), got {faces!r}")
    fn = igl.qslim if method == "qslim" else igl.decimate
    U, G, _, _ = fn(V, F.astype(np.int32), int(faces))
    U, G = np.asarray(U, np.float64), np.asarray(G, np.int64)
    if len(G) > faces:
        raise ValueError(f"decimate: {method} stopped at {len(G)} faces, above the {faces} asked for (collapsing "
                         "further would change the topology); ask for more faces")
    validate_mesh(U, G, f"decimated mesh ({method}, {len(G)} faces)")
    n_c, _ = connected_components(F, len(V))
    n_cc, _ = connected_components(G, len(U))
    loops, loops_c = len(boundary_loops(F)), len(boundary_loops(G))
    if (n_c, loops) != (n_cc, loops_c):
        raise ValueError(
            f"decimate: {method} to {len(G)} faces changed the topology ({n_c} components and {loops} boundary "
            f"loops became {n_cc} and {loops_c}); ask for more faces")
    return U, G


def closest_point_weights(P, V, F) -> tuple[sp.csr_matrix, np.ndarray]:
    """Barycentric coordinates of the closest points of ``P`` on the mesh ``(V, F)``.

    Args:
        P: (k, 3) query points. V: (n, 3) vertices. F: (m, 3) faces.

    Returns:
        ``W (k, n)`` CSR float64, row ``i`` the barycentric coordinates of the closest point of
        ``P[i]`` at the corners of its face (non-negative, summing to 1, so ``W @ V`` are the
        closest points), and ``faces (k,) int64`` the face of each closest point.
    """
    import igl

    P = np.ascontiguousarray(P, np.float64)
    V = np.ascontiguousarray(V, np.float64)
    F = np.ascontiguousarray(F, np.int64)
    _, fi, C = igl.point_mesh_squared_distance(P, V, F)
    fi = np.asarray(fi, np.int64)
    corners = F[fi]
    bc = igl.barycentric_coordinates(C, V[corners[:, 0]], V[corners[:, 1]], V[corners[:, 2]])
    bc = np.clip(np.nan_to_num(bc, nan=1.0 / 3.0), 0.0, None)  # round-off of points on an edge
    bc /= bc.sum(1, keepdims=True)
    rows = np.repeat(np.arange(len(P)), 3)
    W = sp.csr_matrix((bc.ravel(), (rows, corners.ravel())), shape=(len(P), len(V)))
    W.sum_duplicates()
    return W, fi


@dataclass(eq=False)
class ResolutionMap:
    """A fine mesh, its decimation and the maps between them (see the module docstring).

    Attributes:
        V, F: (n, 3) float64 fine rest vertices, (m, 3) int64 fine faces.
        V_c, F_c: (n_c, 3) float64 coarse rest vertices (``down @ V``), (m_c, 3) int64 coarse faces.
        down: (n_c, n) CSR fine -> coarse vertex map. up: (n, n_c) CSR coarse -> fine vertex map.
        face_up: (m,) int64 coarse face of each fine face. face_down: (m_c,) int64 fine face of
            each coarse face.
        method: the decimation rule. faces: the face count asked for.
        key: content hash of the fine mesh and the rule.
    """

    V: np.ndarray
    F: np.ndarray
    V_c: np.ndarray
    F_c: np.ndarray
    down: sp.csr_matrix
    up: sp.csr_matrix
    face_up: np.ndarray
    face_down: np.ndarray
    method: str
    faces: int
    key: str

    @property
    def n_vertices_coarse(self) -> int:
        return len(self.V_c)

    @property
    def n_faces_coarse(self) -> int:
        return len(self.F_c)

    def _check(self, X, n: int, what: str) -> np.ndarray:
        X = X.detach().cpu().numpy() if hasattr(X, "detach") else np.asarray(X)
        if X.ndim not in (1, 2, 3) or (X.shape[-2] if X.ndim == 3 else X.shape[0]) != n:
            raise ValueError(f"ResolutionMap.{what}: expected {n} values per row "
                             f"((n,), (n, d) or (B, n, d) with n = {n}), got shape {X.shape}")
        return np.asarray(X, np.float64)

    @staticmethod
    def _apply(M: sp.csr_matrix, X: np.ndarray) -> np.ndarray:
        if X.ndim == 3:
            return np.stack([M @ x for x in X])
        return M @ X

    def to_coarse(self, X) -> np.ndarray:
        """Fine per-vertex values (a pose ``(n, 3)``, a field ``(n,)`` / ``(n, d)``, or a stack
        ``(B, n, d)``) carried to the coarse vertices: ``down @ X``."""
        return self._apply(self.down, self._check(X, len(self.V), "to_coarse"))

    def to_fine(self, X) -> np.ndarray:
        """Coarse per-vertex values carried to the fine vertices: ``up @ X`` (shapes as
        :meth:`to_coarse`)."""
        return self._apply(self.up, self._check(X, len(self.V_c), "to_fine"))

    def faces_to_fine(self, values) -> np.ndarray:
        """Coarse per-face values ``(m_c, ...)`` on the fine faces ``(m, ...)``: each fine face
        takes the value of the coarse face it lies on (``face_up``)."""
        values = np.asarray(values.detach().cpu().numpy() if hasattr(values, "detach") else values)
        if values.ndim < 1 or values.shape[0] != len(self.F_c):
            raise ValueError(f"ResolutionMap.faces_to_fine: expected {len(self.F_c)} coarse face values, "
                             f"got shape {values.shape}")
        return values[self.face_up]

    def faces_to_coarse(self, values) -> np.ndarray:
        """Fine per-face values ``(m, ...)`` (e.g. a mask) on the coarse faces ``(m_c, ...)``: the
        area-weighted mean of the fine faces that lie on each coarse face, or the value of the fine
        face closest to its centroid when none does. Constants stay constant; values in [0, 1]
        stay in [0, 1]."""
        values = np.asarray(values.detach().cpu().numpy() if hasattr(values, "detach") else values, np.float64)
        if values.ndim < 1 or values.shape[0] != len(self.F):
            raise ValueError(f"ResolutionMap.faces_to_coarse: expected {len(self.F)} fine face values, "
                             f"got shape {values.shape}")
        A = face_areas(self.V, self.F)
        flat = values.reshape(len(self.F), -1)
        sums = np.zeros((len(self.F_c), flat.shape[1]))
        np.add.at(sums, self.face_up, A[:, None] * flat)
        weight = np.bincount(self.face_up, weights=A, minlength=len(self.F_c))
        out = flat[self.face_down].copy()
        hit = weight > 0
        out[hit] = sums[hit] / weight[hit, None]
        return out.reshape((len(self.F_c),) + values.shape[1:])

    def vertex_mask_to_coarse(self, w) -> np.ndarray:
        """A fine per-vertex mask ``(n,)`` in [0, 1] on the coarse vertices ``(n_c,)`` (``down @ w``)."""
        return np.clip(self.to_coarse(np.asarray(w, np.float64).reshape(-1)), 0.0, 1.0)


def coarse_map(V, F, faces: int, method: str = "qslim") -> ResolutionMap:
    """Decimate ``(V, F)`` to at most ``faces`` faces and build the maps between the two meshes.

    Args:
        V: (n, 3) fine rest vertices. F: (m, 3) fine faces (a valid mesh).
        faces: face count of the coarse mesh (``4 <= faces < m``).
        method: decimation rule, see :func:`decimate`.

    Returns:
        :class:`ResolutionMap`.

    Raises:
        ValueError: see :func:`decimate`; also a coarse rest mesh ``down @ V`` that is not valid
            (a face collapsed by the projection onto the fine surface).
    """
    V, F = as_mesh_arrays(V, F, "coarse_map")
    validate_mesh(V, F, "coarse_map: fine mesh")
    U, G = decimate(V, F, faces, method)
    down, _ = closest_point_weights(U, V, F)
    V_c = down @ V
    validate_mesh(V_c, G, f"coarse_map: decimated mesh projected on the fine surface ({len(G)} faces)")
    up, _ = closest_point_weights(V, V_c, G)
    _, face_up = closest_point_weights((V[F[:, 0]] + V[F[:, 1]] + V[F[:, 2]]) / 3.0, V_c, G)
    _, face_down = closest_point_weights((V_c[G[:, 0]] + V_c[G[:, 1]] + V_c[G[:, 2]]) / 3.0, V, F)
    key = content_key("resolution", V, F, faces=int(faces), method=method)
    return ResolutionMap(V=V, F=F, V_c=V_c, F_c=G, down=down, up=up, face_up=face_up, face_down=face_down,
                         method=method, faces=int(faces), key=key)


class CoarseMeshes:
    """The coarse mesh of every connectivity a model meets, made once (a small in-memory cache).

    The first mesh of a connectivity that :meth:`get` sees is decimated; every later mesh with the
    same faces is carried by that same map, so a target reaches the encoder on the coarse mesh of
    its source. :class:`~pandas_nb.nn.model.PaNDaS` asks for the source's map first (in
    ``local_features``, ``code`` and ``reconstruct``), so the coarse mesh is made from the source;
    call :meth:`get` with the source first where the order is yours to choose.

    Args:
        max_entries: connectivities kept (least recently used dropped first).
    """

    def __init__(self, max_entries: int = 16):
        self.max_entries = int(max_entries)
        self._maps: dict[str, ResolutionMap] = {}

    def get(self, V, F, faces: int, method: str = "qslim") -> ResolutionMap:
        """The :class:`ResolutionMap` of ``F``'s connectivity to ``faces`` faces by ``method``
        (:func:`coarse_map` of ``(V, F)`` the first time)."""
        key = content_key("connectivity", np.asarray(F, np.int64), faces=int(faces), method=method)
        R = self._maps.pop(key, None)
        if R is None:
            R = coarse_map(V, F, faces, method)
        self._maps[key] = R
        while len(self._maps) > self.max_entries:
            self._maps.pop(next(iter(self._maps)))
        return R

    def clear(self) -> None:
        """Forget every map."""
        self._maps.clear()
