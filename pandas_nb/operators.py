r"""Discrete differential operators on triangle meshes, built on libigl, in float64.

Sign convention: :func:`cotan_laplacian` returns the **positive semi-definite** cotangent
Laplacian

.. math:: L_{ik} = -\tfrac12(\cot\alpha_{ik} + \cot\beta_{ik}) \;(i \ne k), \qquad L_{ii} = -\sum_{k\ne i} L_{ik},

i.e. ``L = -igl.cotmatrix(V, F)``, so that :math:`f^\top L f = \int_S |\nabla f|^2 \ge 0` and the
generalised eigenvalues of :math:`L e = \lambda M e` are non-negative. The continuous operator it
discretises is :math:`-\Delta` (on the unit sphere its eigenvalues approach :math:`l(l+1)`).

Shapes: ``V (n, 3) float64``, ``F (m, 3) int64``; sparse matrices are ``scipy.sparse`` CSR.

>>> import igl
>>> V, F = icosphere(2)
>>> L = cotan_laplacian(V, F)
>>> bool(abs(L @ np.ones(len(V))).max() < 1e-12)   # constants are in the kernel
True
"""

from __future__ import annotations

import os
from typing import NamedTuple

import igl
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as sla

from . import cache
from .mesh import as_mesh_arrays, face_areas, face_normals, vertex_normals

__all__ = [
    "cotan_laplacian",
    "mass_matrix",
    "gradient_operator",
    "face_frames",
    "vertex_frames",
    "vertex_to_face",
    "vertex_gradient_operator",
    "Eigenbasis",
    "compute_eigenbasis",
    "eigenbasis",
    "DiffusionOperators",
    "compute_diffusion_operators",
    "diffusion_operators",
    "point_cloud_normals",
    "neighbor_gradient_operator",
    "robust_laplacian_and_mass",
    "compute_robust_operators",
    "robust_operators",
    "icosphere",
    "sphere_eigenvalues",
    "heat_diffusion",
]

CACHE_VERSION = 2


# ----------------------------------------------------------------------------- basic operators


def cotan_laplacian(V, F) -> sp.csr_matrix:
    """(n, n) positive semi-definite cotangent Laplacian ``L = -igl.cotmatrix(V, F)`` (see module doc)."""
    V, F = as_mesh_arrays(V, F)
    return sp.csr_matrix(-igl.cotmatrix(V, F))


def mass_matrix(V, F, kind: str = "voronoi") -> sp.csr_matrix:
    """(n, n) diagonal lumped mass matrix.

    Args:
        kind: ``"voronoi"`` (mixed Voronoi areas, Meyer et al. 2003; libigl's
            ``MASSMATRIX_TYPE_VORONOI``) or ``"barycentric"`` (a third of each incident face's area).

    The diagonal sums to the surface area in both cases.
    """
    V, F = as_mesh_arrays(V, F)
    kinds = {"voronoi": igl.MASSMATRIX_TYPE_VORONOI, "barycentric": igl.MASSMATRIX_TYPE_BARYCENTRIC}
    if kind not in kinds:
        raise ValueError(f"mass_matrix: kind must be one of {sorted(kinds)}, got {kind!r}")
    return sp.csr_matrix(igl.massmatrix(V, F, kinds[kind]))


def gradient_operator(V, F) -> sp.csr_matrix:
    """(3m, n) per-face gradient of piecewise-linear vertex functions (``igl.grad``).

    Rows are stacked by coordinate: rows ``0..m-1`` are the x components of the gradient on each
    face, rows ``m..2m-1`` the y components, rows ``2m..3m-1`` the z components. The gradient lies
    in the face's plane. With ``A = diag(face areas)`` tiled three times,
    ``G.T @ A @ G == cotan_laplacian(V, F)``.
    """
    V, F = as_mesh_arrays(V, F)
    return sp.csr_matrix(igl.grad(V, F))


def face_frames(V, F) -> np.ndarray:
    """(m, 3, 3) orthonormal frame per face, rows ``(t1, t2, n)``: ``t1`` along the edge v0->v1,
    ``n`` the unit normal, ``t2 = n x t1``."""
    V, F = as_mesh_arrays(V, F)
    n = face_normals(V, F)
    e = V[F[:, 1]] - V[F[:, 0]]
    t1 = e / np.linalg.norm(e, axis=1, keepdims=True)
    t2 = np.cross(n, t1)
    return np.stack([t1, t2, n], axis=1)


def vertex_frames(V, F) -> np.ndarray:
    """(n, 3, 3) orthonormal tangent frame per vertex, rows ``(t1, t2, n)``.

    ``n`` is :func:`pandas_nb.mesh.vertex_normals`; ``t1`` is the tangential part of the edge to one neighbour of
    the vertex, chosen deterministically from ``F`` (falling back to a coordinate axis when that edge is
    parallel to ``n``); ``t2 = n x t1``. The frame is an arbitrary but deterministic choice:
    DiffusionNet's gradient features are equivariant to it.
    """
    V, F = as_mesh_arrays(V, F)
    n = vertex_normals(V, F)
    if not np.linalg.norm(n, axis=1).all():
        raise ValueError("vertex_frames: some vertices have no incident face of non-zero area")
    nb = np.full(len(V), -1, dtype=np.int64)
    for k in range(3):
        nb[F[:, k]] = F[:, (k + 1) % 3]
    e = V[nb] - V
    t1 = e - (e * n).sum(1, keepdims=True) * n
    small = np.linalg.norm(t1, axis=1) < 1e-12 * np.linalg.norm(e, axis=1).clip(1e-300)
    if small.any():
        ax = np.eye(3)[np.argmin(np.abs(n[small]), axis=1)]
        t1[small] = ax - (ax * n[small]).sum(1, keepdims=True) * n[small]
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(n, t1)
    return np.stack([t1, t2, n], axis=1)


def vertex_to_face(F, values):
    """(m, ...) per-face values: the mean of the face's three vertex values ``values (n, ...)``.

    ``values`` is a numpy array or a torch tensor (the result is of the same kind, and a tensor
    keeps its autograd graph); ``F`` is ``(m, 3)`` integer indices.
    """
    if not hasattr(values, "detach"):
        values = np.asarray(values)
    F = np.asarray(F, dtype=np.int64)
    return (values[F[:, 0]] + values[F[:, 1]] + values[F[:, 2]]) / 3.0


def vertex_gradient_operator(V, F, frames: np.ndarray | None = None) -> tuple[sp.csr_matrix, sp.csr_matrix]:
    r"""Per-vertex tangent gradient of a vertex function, as two (n, n) sparse matrices.

    The gradient at a vertex is the area-weighted mean of the gradients (:func:`gradient_operator`)
    on its incident faces, expressed in the vertex frame: ``grad_x @ f`` and ``grad_y @ f`` are its
    components along ``frames[:, 0]`` and ``frames[:, 1]``. Exact for linear functions on a planar
    mesh.

    Returns:
        (grad_x, grad_y): CSR float64 matrices.
    """
    V, F = as_mesh_arrays(V, F)
    if frames is None:
        frames = vertex_frames(V, F)
    n, m = len(V), len(F)
    G = gradient_operator(V, F)
    A = face_areas(V, F)
    rows = F.ravel()
    cols = np.repeat(np.arange(m), 3)
    W = sp.csr_matrix((np.repeat(A, 3), (rows, cols)), shape=(n, m))
    W = sp.diags(1.0 / np.asarray(W.sum(1)).ravel()) @ W  # rows sum to one
    Gx, Gy, Gz = (W @ G[d * m:(d + 1) * m] for d in range(3))
    out = []
    for a in range(2):
        t = frames[:, a]
        out.append(sp.csr_matrix(sp.diags(t[:, 0]) @ Gx + sp.diags(t[:, 1]) @ Gy + sp.diags(t[:, 2]) @ Gz))
    return out[0], out[1]


def icosphere(level: int, radius: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Icosahedron subdivided ``level`` times (loop-free midpoint split) and projected on a sphere.

    ``level`` 0..6 gives 12, 42, 162, 642, 2562, 10242, 40962 vertices.
    """
    if level < 0 or level > 8:
        raise ValueError(f"icosphere: level must be in [0, 8], got {level}")
    V, F = igl.icosahedron()
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    V /= np.linalg.norm(V, axis=1, keepdims=True)
    for _ in range(level):
        V, F = igl.upsample(V, F)
        V = V / np.linalg.norm(V, axis=1, keepdims=True)
    return np.ascontiguousarray(V * radius), np.ascontiguousarray(F, dtype=np.int64)


# --------------------------------------------------------------------------------- eigenbasis


class Eigenbasis(NamedTuple):
    """First ``k`` generalised eigenpairs of ``L e = lambda M e``.

    evals: (k,) float64, ascending, >= 0 (up to round-off).
    evecs: (n, k) float64, M-orthonormal (``evecs.T @ M @ evecs = I``), canonical signs.
    """

    evals: np.ndarray
    evecs: np.ndarray


def _canonical_signs(evecs: np.ndarray, mass: np.ndarray) -> np.ndarray:
    """Flip each eigenvector to its canonical sign (in place) and return it.

    Rule: the mass-weighted third moment ``sum_i M_ii e_i^3`` is made positive (it is a property
    of the function on the surface, so it survives vertex reordering and, approximately,
    remeshing). Where it is too small to decide (``|m3| < 1e-8 * sum_i M_ii |e_i|^3``, e.g. an
    odd mode of a symmetric shape), the entry of largest magnitude is made positive instead.
    Eigenvectors inside a repeated eigenvalue are still only defined up to a rotation: code that
    must be invariant to that (the spectral aggregator) handles it itself.
    """
    m3 = (mass[:, None] * evecs**3).sum(0)
    scale = (mass[:, None] * np.abs(evecs) ** 3).sum(0)
    s = np.sign(m3)
    undecided = np.abs(m3) < 1e-8 * scale
    if undecided.any():
        idx = np.argmax(np.abs(evecs[:, undecided]), axis=0)
        s[undecided] = np.sign(evecs[idx, np.flatnonzero(undecided)])
    s[s == 0] = 1.0
    evecs *= s
    return evecs


def compute_eigenbasis(V, F, k: int, max_tries: int = 4) -> Eigenbasis:
    """First ``k`` eigenpairs of ``L e = lambda M e`` (cotangent L, Voronoi M), no caching.

    Shift-invert Lanczos (``scipy.sparse.linalg.eigsh`` with ``sigma < 0``) converges in a few
    iterations because the wanted eigenvalues are the smallest. When a factorisation or the
    iteration fails, it retries with a larger (more negative) shift and more Lanczos vectors,
    then falls back to a dense solve for small meshes.
    """
    V, F = as_mesh_arrays(V, F)
    return _eigenbasis(cotan_laplacian(V, F), np.asarray(mass_matrix(V, F).diagonal()), k, max_tries)


def _eigenbasis(L: sp.csr_matrix, Mv: np.ndarray, k: int, max_tries: int = 4) -> Eigenbasis:
    """:func:`compute_eigenbasis` from the Laplacian ``L (n, n)`` and the lumped masses ``Mv (n,)``."""
    n = L.shape[0]
    if not 1 <= k <= n:
        raise ValueError(f"eigenbasis: k must be in [1, n_vertices={n}], got {k}")
    if (Mv <= 0).any():
        raise ValueError("eigenbasis: some vertices have zero mass (unreferenced vertices or zero-area faces)")
    L = sp.csc_matrix(L)
    M = sp.diags(Mv).tocsc()
    area = Mv.sum()
    evals = evecs = None
    if n <= 600:
        import scipy.linalg

        w, U = scipy.linalg.eigh(L.toarray(), np.diag(Mv))
        evals, evecs = w[:k], U[:, :k]
    else:
        evals, evecs = _shift_invert_eigenpairs(L, M, Mv, k, max_tries)
    order = np.argsort(evals)
    evals = np.asarray(evals[order], dtype=np.float64)
    evecs = np.ascontiguousarray(evecs[:, order], dtype=np.float64)
    # re-orthonormalise in the M inner product (ARPACK gives it up to round-off)
    gram = evecs.T @ (Mv[:, None] * evecs)
    Lc = np.linalg.cholesky(gram)
    evecs = np.linalg.solve(Lc, evecs.T).T
    return Eigenbasis(evals, _canonical_signs(evecs, Mv))


def _shift_invert_eigenpairs(L, M, Mv, k: int, max_tries: int) -> tuple[np.ndarray, np.ndarray]:
    """Smallest ``k`` eigenpairs of ``L e = lambda M e`` by shift-invert Lanczos, checked for
    completeness.

    A single-vector Lanczos run can miss copies of an exactly repeated eigenvalue (symmetric
    meshes: an icosphere's ``2l + 1``-fold sphere modes), returning a later eigenvalue in their
    place. After the run, a second, short Lanczos run on the M-orthogonal complement of the found
    eigenvectors (the shift-inverted operator with the found ones projected out) looks for an
    eigenvalue below the largest one found; any it finds are added and the check repeats. The
    check runs only where the first run found a repeated eigenvalue (relative gap under 1e-6):
    exact multiplicities come from symmetries, which repeat them throughout the spectrum, and a
    mesh without them pays nothing.
    """
    n = L.shape[0]
    # eigenvalues scale like 1/area; shift relative to that scale
    sigma = -1e-3 / Mv.sum()
    # a fixed start vector: ARPACK's own random start depends on earlier calls in the process,
    # which would make the result (at round-off level) depend on call order
    v0 = np.random.default_rng(0).standard_normal(n)
    last_err: Exception | None = None
    for attempt in range(max_tries):
        try:
            ncv = min(n, max(2 * k + 1, 20) + 10 * attempt)
            lu = sla.splu(sp.csc_matrix(L - sigma * M))
            inv = sla.LinearOperator((n, n), matvec=lu.solve, dtype=np.float64)
            evals, evecs = sla.eigsh(L, k=k, M=M, sigma=sigma, which="LM", ncv=ncv, tol=1e-10, v0=v0, OPinv=inv)
            break
        except (sla.ArpackNoConvergence, RuntimeError) as err:  # retry with another shift
            last_err = err
            sigma *= 10.0
    else:
        raise RuntimeError(f"eigenbasis: shift-invert failed after {max_tries} tries: {last_err}")
    for _ in range(k):  # each round adds at least one missed eigenpair
        order = np.argsort(evals)
        evals, evecs = evals[order][:k], evecs[:, order][:, :k]
        scale = np.abs(evals).max()
        if k >= n - 2 or not np.any(np.diff(evals) < 1e-6 * scale):
            break
        E, ME = evecs, Mv[:, None] * evecs
        E = np.linalg.solve(E.T @ ME, E.T).T  # dual basis: x - E (ME^T x) is M-orthogonal to the found ones

        def deflated_inverse(b, E=E, ME=ME):
            # (L - sigma M)^-1 b with the found eigenvectors projected out; with ARPACK's M inner
            # product (generalised shift-invert mode) the found eigenvalues are sent to infinity
            y = lu.solve(np.asarray(b, dtype=np.float64).reshape(-1))
            return y - E @ (ME.T @ y)

        op = sla.LinearOperator((n, n), matvec=deflated_inverse, dtype=np.float64)
        start = v0 - E @ (ME.T @ v0)
        extra = min(3, n - k - 2)
        lam, U = sla.eigsh(L, k=extra, M=M, sigma=sigma, which="LM", ncv=min(n - k, 12), tol=1e-10, v0=start,
                           OPinv=op)
        missed = lam < evals[-1] * (1 - 1e-8)
        if not missed.any():
            break
        U = U[:, missed] - E @ (ME.T @ U[:, missed])
        evals, evecs = np.concatenate([evals, lam[missed]]), np.concatenate([evecs, U], axis=1)
    return evals, evecs


def eigenbasis(V, F, k: int, cache_dir: str | os.PathLike | None | bool = None) -> Eigenbasis:
    """Cached :func:`compute_eigenbasis`.

    The cache (:mod:`pandas_nb.cache`) is keyed by a SHA-256 of the float64 vertex bytes, the
    int64 face bytes, ``k`` and the cache format version; the stored key, shapes and finiteness
    are re-checked on load (a mismatching or corrupt file is recomputed and overwritten).

    Args:
        cache_dir: folder of the cache; ``None`` means :func:`pandas_nb.cache.default_cache_dir`,
            ``False`` disables it.
    """
    V, F = as_mesh_arrays(V, F)
    key = cache.content_key("eig", V, F, k=k, version=CACHE_VERSION)
    path = cache.entry_path(cache_dir, "eig", key)
    hit = cache.load(path, key, {"evals": (k,), "evecs": (len(V), k)})
    if hit is not None:
        return Eigenbasis(hit["evals"], hit["evecs"])
    eb = compute_eigenbasis(V, F, k)
    cache.save(path, key, {"evals": eb.evals, "evecs": eb.evecs})
    return eb


# ------------------------------------------------------------------------ diffusion operators


class DiffusionOperators(NamedTuple):
    """Everything DiffusionNet needs on one mesh (all float64).

    mass: (n,) Voronoi vertex areas. L: (n, n) CSR positive semi-definite cotangent Laplacian.
    evals: (k,), evecs: (n, k) first eigenpairs of ``L e = lambda M e``.
    grad_x, grad_y: (n, n) CSR tangent-gradient components in the vertex frames.
    frames: (n, 3, 3) vertex frames, rows ``(t1, t2, n)``.
    """

    mass: np.ndarray
    L: sp.csr_matrix
    evals: np.ndarray
    evecs: np.ndarray
    grad_x: sp.csr_matrix
    grad_y: sp.csr_matrix
    frames: np.ndarray


def compute_diffusion_operators(V, F, k: int) -> DiffusionOperators:
    """Compute :class:`DiffusionOperators` (no caching)."""
    V, F = as_mesh_arrays(V, F)
    L = cotan_laplacian(V, F)
    mass = np.asarray(mass_matrix(V, F).diagonal())
    eb = _eigenbasis(L, mass, k)
    frames = vertex_frames(V, F)
    gx, gy = vertex_gradient_operator(V, F, frames)
    return DiffusionOperators(mass, L, eb.evals, eb.evecs, gx, gy, frames)


def _csr_parts(name: str, A: sp.csr_matrix) -> dict:
    A = sp.csr_matrix(A)
    return {f"{name}_data": A.data, f"{name}_indices": A.indices, f"{name}_indptr": A.indptr}


def _csr_from(z: dict, name: str, n: int) -> sp.csr_matrix:
    return sp.csr_matrix((z[f"{name}_data"], z[f"{name}_indices"], z[f"{name}_indptr"]), shape=(n, n))


def _cached_operators(path, key: str, n: int, k: int, compute) -> DiffusionOperators:
    """The :class:`DiffusionOperators` stored at ``path`` under ``key`` (``n`` vertices, ``k``
    eigenpairs), or ``compute()`` stored there when the entry is missing, stale or incomplete."""
    hit = cache.load(path, key, {"mass": (n,), "evals": (k,), "evecs": (n, k), "frames": (n, 3, 3)})
    if hit is not None:
        try:
            return DiffusionOperators(
                hit["mass"], _csr_from(hit, "L", n), hit["evals"], hit["evecs"],
                _csr_from(hit, "gx", n), _csr_from(hit, "gy", n), hit["frames"],
            )
        except (KeyError, ValueError):
            pass  # incomplete entry: recompute below
    ops = compute()
    cache.save(
        path, key,
        {"mass": ops.mass, "evals": ops.evals, "evecs": ops.evecs, "frames": ops.frames,
         **_csr_parts("L", ops.L), **_csr_parts("gx", ops.grad_x), **_csr_parts("gy", ops.grad_y)},
    )
    return ops


def diffusion_operators(V, F, k: int, cache_dir: str | os.PathLike | None | bool = None) -> DiffusionOperators:
    """Cached :func:`compute_diffusion_operators` (same cache rules as :func:`eigenbasis`)."""
    V, F = as_mesh_arrays(V, F)
    n = len(V)
    key = cache.content_key("dop", V, F, k=k, version=CACHE_VERSION)
    path = cache.entry_path(cache_dir, "dop", key)
    return _cached_operators(path, key, n, k, lambda: compute_diffusion_operators(V, F, k))



# ------------------------------------------------------------------ raw targets (robust Laplacian)


def _knn(P: np.ndarray, k: int) -> np.ndarray:
    """(n, k) indices of the ``k`` nearest other points of each point (a point is not its own neighbour)."""
    from scipy.spatial import cKDTree

    k = min(int(k), len(P) - 1)
    if k < 2:
        raise ValueError(f"a point cloud needs at least 3 points, got {len(P)}")
    _, idx = cKDTree(P).query(P, k=k + 1)
    return idx[:, 1:]


def point_cloud_normals(P, n_neighbors: int = 8, reference=None) -> np.ndarray:
    """(n, 3) unit normals of a point cloud ``P (n, 3)``, consistently oriented.

    Direction: the least-variance axis of each point's ``n_neighbors`` nearest neighbours (PCA).
    Orientation (Hoppe et al. 1992): propagated along a minimum spanning tree of the neighbour
    graph whose edge weights ``1 - |n_i . n_j|`` favour nearly parallel normals, so that each
    normal agrees with its parent's. Each connected piece of the tree is then oriented as a
    whole: with ``reference (n, 3)`` normals (e.g. area-weighted normals of a mesh, possibly
    zero where they cancel) so that most points agree with them, otherwise so that the normal of
    the point farthest from the piece's centroid points away from it (outward on a closed surface).
    """
    from scipy.sparse.csgraph import breadth_first_order, connected_components as cc, minimum_spanning_tree

    P = np.asarray(P, dtype=np.float64)
    nb = _knn(P, n_neighbors)
    Q = P[nb] - P[nb].mean(1, keepdims=True)
    _, vecs = np.linalg.eigh(np.einsum("nki,nkj->nij", Q, Q))
    N = vecs[:, :, 0]
    n = len(P)
    rows = np.repeat(np.arange(n), nb.shape[1])
    cols = nb.ravel()
    w = 1.0 - np.abs((N[rows] * N[cols]).sum(1)) + 1e-9
    G = sp.csr_matrix((w, (rows, cols)), shape=(n, n))
    T = minimum_spanning_tree(G.maximum(G.T))
    T = T + T.T
    n_pieces, labels = cc(T, directed=False)
    for c in range(n_pieces):
        members = np.flatnonzero(labels == c)
        root = members[np.argmax(np.linalg.norm(P[members] - P[members].mean(0), axis=1))]
        order, parent = breadth_first_order(T, root, directed=False)
        for v in order[1:]:
            if N[v] @ N[parent[v]] < 0:
                N[v] = -N[v]
        if reference is not None:
            flip = (np.asarray(reference)[members] * N[members]).sum() < 0
        else:
            flip = N[root] @ (P[root] - P[members].mean(0)) < 0
        if flip:
            N[members] = -N[members]
    return N


def neighbor_gradient_operator(P, normals, n_neighbors: int = 8, reg: float = 1e-5
                               ) -> tuple[sp.csr_matrix, sp.csr_matrix, np.ndarray]:
    r"""Tangent gradient of point values by local least squares (what DiffusionNet does on clouds).

    At point ``i`` with tangent frame ``(t1, t2)`` (``t1`` the tangential part of the direction
    to its nearest neighbour, ``t2 = n x t1``) and neighbours ``j``, the gradient ``g_i`` (2,)
    minimises :math:`\sum_j (a_{ij} \cdot g - (f_j - f_i))^2 + \epsilon \|g\|^2` with ``a_ij`` the
    tangent coordinates of ``p_j - p_i`` and ``epsilon = reg`` times the mean ``|a_ij|^2``.
    Exact for linear functions on a plane (up to ``reg``).

    Returns:
        grad_x, grad_y: (n, n) CSR; frames: (n, 3, 3) rows ``(t1, t2, n)``.
    """
    P = np.asarray(P, dtype=np.float64)
    N = np.asarray(normals, dtype=np.float64)
    nb = _knn(P, n_neighbors)
    n, k = nb.shape
    E = P[nb] - P[:, None, :]
    e0 = E[:, 0] - (E[:, 0] * N).sum(1, keepdims=True) * N
    bad = np.linalg.norm(e0, axis=1) < 1e-12 * np.linalg.norm(E[:, 0], axis=1).clip(1e-300)
    if bad.any():
        ax = np.eye(3)[np.argmin(np.abs(N[bad]), axis=1)]
        e0[bad] = ax - (ax * N[bad]).sum(1, keepdims=True) * N[bad]
    t1 = e0 / np.linalg.norm(e0, axis=1, keepdims=True)
    t2 = np.cross(N, t1)
    A = np.stack([(E * t1[:, None]).sum(-1), (E * t2[:, None]).sum(-1)], axis=-1)  # (n, k, 2)
    AtA = np.einsum("nki,nkj->nij", A, A)
    eps = reg * (A**2).sum((1, 2)) / k
    W = np.linalg.solve(AtA + eps[:, None, None] * np.eye(2), np.transpose(A, (0, 2, 1)))  # (n, 2, k)
    rows = np.repeat(np.arange(n), k + 1)
    out = []
    for a in range(2):
        vals = np.concatenate([W[:, a, :], -W[:, a, :].sum(1, keepdims=True)], axis=1).ravel()
        cols = np.concatenate([nb, np.arange(n)[:, None]], axis=1).ravel()
        out.append(sp.csr_matrix((vals, (rows, cols)), shape=(n, n)))
    return out[0], out[1], np.stack([t1, t2, N], axis=1)


def robust_laplacian_and_mass(V, F=None, n_neighbors: int = 10) -> tuple[sp.csr_matrix, np.ndarray]:
    """Robust Laplacian (positive semi-definite, CSR) and lumped masses (n,) of a raw target.

    ``robust_laplacian.mesh_laplacian`` (Sharp and Crane 2020: the cotangent Laplacian of the
    intrinsic Delaunay triangulation of the mesh's *tufted cover*, defined for non-manifold
    meshes, several components and zero-area faces) for a mesh, ``point_cloud_laplacian`` (the
    same on a local triangulation of each point's ``n_neighbors`` neighbours) when ``F`` is
    ``None`` or empty. On a clean Delaunay mesh it is the cotangent Laplacian with barycentric
    masses.
    """
    import robust_laplacian

    V = np.ascontiguousarray(V, dtype=np.float64)
    if F is None or len(F) == 0:
        L, M = robust_laplacian.point_cloud_laplacian(V, n_neighbors=int(n_neighbors))
    else:
        L, M = robust_laplacian.mesh_laplacian(V, np.ascontiguousarray(F, dtype=np.int64))
    return sp.csr_matrix(L), np.asarray(M.diagonal(), dtype=np.float64)


def compute_robust_operators(V, F, k: int, laplacian_neighbors: int = 10, gradient_neighbors: int = 8
                             ) -> DiffusionOperators:
    """:class:`DiffusionOperators` of a raw target: a point cloud (``F`` ``None`` or empty) or a mesh
    that need not be manifold (no caching).

    Laplacian and masses from :func:`robust_laplacian_and_mass` (``laplacian_neighbors`` for a
    cloud); eigenpairs of ``L e = lambda M e`` as for meshes; normals from
    :func:`point_cloud_normals` (oriented, for a mesh, to agree with its area-weighted face
    normals) and gradients and frames from :func:`neighbor_gradient_operator`, both on
    ``gradient_neighbors`` neighbours. Every vertex must be referenced by a face when ``F`` is
    given (drop the others first).

    Neighbourhoods are small on purpose: on the 1500-point data_synth hand scans, 30 neighbours
    (``robust_laplacian``'s default) reach across from one finger to the next, which changes the
    low eigenvectors (their overlap with the mesh's drops to 0-0.5 from 4 eigenvectors on) and
    triples the reconstruction error; 10 keep the spectrum of the meshed scan.
    """
    V = np.asarray(V, dtype=np.float64)
    if V.ndim != 2 or V.shape[1] != 3 or len(V) < 4 or not np.isfinite(V).all():
        raise ValueError(f"raw target: points must be a finite (n, 3) array with n >= 4, got shape {V.shape}")
    ref = None
    if F is not None and len(F):
        F = np.asarray(F, dtype=np.int64)
        used = np.zeros(len(V), dtype=bool)
        used[F.ravel()] = True
        if not used.all():
            raise ValueError(f"raw target: {int((~used).sum())} vertices are not referenced by any face")
        ref = vertex_normals(V, F)
    L, mass = robust_laplacian_and_mass(V, F, laplacian_neighbors)
    eb = _eigenbasis(L, mass, k)
    N = point_cloud_normals(V, gradient_neighbors, reference=ref)
    gx, gy, frames = neighbor_gradient_operator(V, N, gradient_neighbors)
    return DiffusionOperators(mass, L, eb.evals, eb.evecs, gx, gy, frames)


def robust_operators(V, F, k: int, laplacian_neighbors: int = 10, gradient_neighbors: int = 8,
                     cache_dir: str | os.PathLike | None | bool = None) -> DiffusionOperators:
    """Cached :func:`compute_robust_operators` (same cache rules as :func:`eigenbasis`)."""
    V = np.ascontiguousarray(V, dtype=np.float64)
    F = np.zeros((0, 3), dtype=np.int64) if F is None else np.ascontiguousarray(F, dtype=np.int64)
    n = len(V)
    key = cache.content_key("rop", V, F, k=k, laplacian_neighbors=int(laplacian_neighbors),
                            gradient_neighbors=int(gradient_neighbors), version=CACHE_VERSION)
    path = cache.entry_path(cache_dir, "rop", key)
    return _cached_operators(path, key, n, k,
                             lambda: compute_robust_operators(V, F, k, laplacian_neighbors, gradient_neighbors))


# ------------------------------------------------------------------------------ references


def sphere_eigenvalues(k: int, radius: float = 1.0) -> np.ndarray:
    r"""(k,) the first ``k`` eigenvalues of :math:`-\Delta` on the sphere of radius ``radius``.

    The spherical harmonics of degree ``l`` span an eigenspace of dimension ``2l + 1`` with
    eigenvalue :math:`l(l + 1) / r^2`; listed with that multiplicity, ascending. The continuous
    reference for :func:`eigenbasis` on :func:`icosphere` meshes.

    >>> sphere_eigenvalues(9).tolist()
    [0.0, 2.0, 2.0, 2.0, 6.0, 6.0, 6.0, 6.0, 6.0]
    """
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
        raise ValueError(f"sphere_eigenvalues: k must be a positive integer, got {k!r}")
    if not radius > 0:
        raise ValueError(f"sphere_eigenvalues: radius must be > 0, got {radius!r}")
    degrees = np.concatenate([np.full(2 * l + 1, l) for l in range(int(np.sqrt(k)) + 1)])[:k]
    return degrees * (degrees + 1.0) / radius**2


def heat_diffusion(evals, evecs, mass, f, t) -> np.ndarray:
    r"""Heat flow of ``f`` for times ``t`` in a truncated eigenbasis (the diffusion of DiffusionNet).

    The heat equation :math:`\partial_t u = \Delta u`, :math:`u(0) = f`, discretised as
    :math:`M \dot u = -L u`, is solved exactly in the basis of the first ``k`` eigenpairs of
    :math:`L e = \lambda M e`:

    .. math:: u(t) = \Phi \, e^{-\Lambda t} \, \Phi^\top M f,

    i.e. each coefficient :math:`\langle f, e^k \rangle_M` decays by :math:`e^{-\lambda_k t}`.
    With ``k < n`` this is also a low-pass filter: at ``t = 0`` it returns the projection of
    ``f`` on the first ``k`` eigenvectors, not ``f``. The integral :math:`\mathbf 1^\top M u(t)`
    is conserved on a connected closed mesh (the constant eigenvector has :math:`\lambda = 0`).

    Args:
        evals: (k,) eigenvalues; evecs: (n, k) M-orthonormal eigenvectors (:func:`eigenbasis`).
        mass: (n,) lumped vertex areas (the diagonal of :func:`mass_matrix`).
        f: (n,) or (n, C) initial values at the vertices.
        t: one time >= 0 or a 1-D array of them.

    Returns:
        float64 array (n,) / (n, C) for one time, (T, n) / (T, n, C) for T times.
    """
    evals = np.asarray(evals, dtype=np.float64)
    evecs = np.asarray(evecs, dtype=np.float64)
    mass = np.asarray(mass, dtype=np.float64)
    f = np.asarray(f, dtype=np.float64)
    if evecs.ndim != 2 or evals.shape != (evecs.shape[1],):
        raise ValueError(f"heat_diffusion: need evals (k,) and evecs (n, k), got {evals.shape} and {evecs.shape}")
    n = evecs.shape[0]
    if mass.shape != (n,):
        raise ValueError(f"heat_diffusion: mass must have shape ({n},), got {mass.shape}")
    if f.shape[:1] != (n,) or f.ndim not in (1, 2):
        raise ValueError(f"heat_diffusion: f must have shape ({n},) or ({n}, C), got {f.shape}")
    ts = np.asarray(t, dtype=np.float64)
    if ts.ndim > 1 or not np.isfinite(ts).all() or (ts < 0).any():
        raise ValueError(f"heat_diffusion: t must be one time >= 0 or a 1-D array of them, got {t!r}")
    coeffs = evecs.T @ (mass[:, None] * f.reshape(n, -1))             # (k, C)
    decay = np.exp(-np.outer(np.atleast_1d(ts), evals))               # (T, k)
    u = np.einsum("nk,tk,kc->tnc", evecs, decay, coeffs)
    u = u.reshape((len(decay),) + f.shape)
    return u if ts.ndim == 1 else u[0]
