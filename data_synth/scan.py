"""Synthetic scans: the same posed surface with another connectivity, noise, holes, misalignment.

:func:`scan` meshes the family's rest surface again at another density (``faces``, default 2x the
template's: an independent marching-cubes + decimation + relaxation mesh of the same implicit
surface), with weights computed from the same distance functions, and poses it with the same
parameters. Because the skinning weights are functions of the rest position and the pose map is
the same, both meshes discretise the same posed surface (up to the O(h^2) chord error), with
unrelated connectivity. Then it optionally adds Gaussian noise (standard deviation ``noise`` times
the bounding-box diagonal), cuts ``holes`` holes (all faces touching vertices within
graph-geodesic distance ``hole_radius * diag`` of random centres; the largest remaining piece is
kept), and applies a random rigid map ``x -> R x + t`` (rotation angle up to ``max_angle``
degrees, translation up to ``max_shift * diag``), which is stored so the scan can be aligned back.

:func:`non_manifold` makes a copy of a surface with the defects of raw scan exports (faces stacked
twice, fins, patches that share no vertices), for targets that only need to be encoded
(:meth:`pandas_nb.nn.model.PaNDaS.prepare_target`).
"""

from __future__ import annotations

import igl
import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components, dijkstra

from pandas_nb.dataset import Scan
from pandas_nb.mesh import bounding_box_diagonal, random_rigid

from .api import make_template


def _cut_holes(V, F, rng, n_holes, radius):
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    w = np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1)
    G = sp.csr_matrix((w, (E[:, 0], E[:, 1])), shape=(len(V), len(V)))
    centres = rng.choice(len(V), size=n_holes, replace=False)
    D = dijkstra(G, directed=False, indices=centres, limit=radius)
    cut = np.isfinite(D).any(0)
    F = F[~cut[F].any(1)]
    # drop faces at vertices where two hole boundaries meet (keep the surface vertex-manifold)
    while len(F):
        bad = ~np.asarray(igl.is_vertex_manifold(F), bool).ravel()
        used = np.zeros(len(bad), bool)
        used[F.ravel()] = True  # igl also flags unreferenced vertices
        nm = np.flatnonzero(bad & used)
        if len(nm) == 0:
            break
        F = F[~np.isin(F, nm).any(1)]
    # keep the largest face-connected piece, drop unreferenced vertices
    A = sp.csr_matrix((np.ones(3 * len(F)), (np.repeat(np.arange(len(F)), 3), F.ravel())), shape=(len(F), len(V)))
    ncomp, lab = connected_components(A @ A.T, directed=False)
    F = F[lab == np.bincount(lab).argmax()]
    used = np.unique(F)
    remap = -np.ones(len(V), np.int64)
    remap[used] = np.arange(len(used))
    return V[used], remap[F], centres


def scan(template, params, seed, faces=None, noise=0.002, holes=2, hole_radius=0.04, max_angle=20.0,
         max_shift=0.05):
    """A synthetic scan of ``template.pose(params)``.

    Args:
        template: :class:`data_synth.Template`. params: (P,) pose.
        seed: int, the scan's randomness (noise, holes, rigid map).
        faces: triangle count of the scan mesh (default ``2 * len(template.F)``).
        noise: Gaussian noise std as a fraction of the bounding-box diagonal (0: none).
        holes: number of holes; hole_radius: their geodesic radius as a fraction of the diagonal.
        max_angle: maximal rotation angle (degrees) of the rigid misalignment; max_shift: maximal
            translation as a fraction of the diagonal (both 0: none).

    Returns:
        :class:`pandas_nb.dataset.Scan` with ``V (k,3)``, ``F (l,3)``, ``rotation (3,3)``,
        ``translation (3,)``, ``pose_index = -1`` (set by the caller) and ``info`` (parameters).
    """
    if noise < 0 or holes < 0 or hole_radius <= 0 or max_angle < 0 or max_shift < 0:
        raise ValueError("noise, holes, max_angle, max_shift must be >= 0 and hole_radius > 0")
    if faces is None:
        faces = 2 * len(template.F)
    if faces == len(template.F):
        raise ValueError("a scan needs another density than the template: choose faces != len(template.F)")
    rng = np.random.default_rng(seed)
    S = make_template(template.family, faces=int(faces), identity=template.identity, rigid=template.rigid)
    X = template.pose(params)
    V = S.pose(params)
    F = np.array(S.F)
    diag = bounding_box_diagonal(X)
    if noise > 0:
        V = V + rng.normal(scale=noise * diag, size=V.shape)
    centres = []
    if holes > 0:
        V, F, centres = _cut_holes(V, F, rng, int(holes), hole_radius * diag)
    R, t = random_rigid(rng, max_angle, max_shift * diag)
    V = V @ R.T + t
    info = {"noise": float(noise), "holes": int(holes), "hole_radius": float(hole_radius), "diag": diag,
            "faces_requested": int(faces)}
    return Scan(V=V, F=F, pose_index=-1, rotation=R, translation=t, info=info)


def non_manifold(V, F, seed=0, doubled=0.02, fins=0.01, split=True):
    """A copy of the surface ``(V, F)`` with the defects of raw scan exports, and almost the same geometry.

    Three defects, each optional:

    - ``doubled``: that share of the faces is repeated with the opposite orientation (its edges
      then belong to four faces);
    - ``fins``: on that share of the faces, a thin triangle stands on the face's first edge, its
      apex half the edge's length off the surface along the face normal (the edge then belongs to
      three faces, and the apex is a new vertex);
    - ``split``: the faces whose centroid lies beyond the median ``x`` get their own copies of the
      vertices they share with the others, so the surface becomes two components that touch along
      a seam (two patches exported separately).

    The result fails :func:`pandas_nb.mesh.validate_mesh` (non-manifold edges); every original
    point of the surface is still on it.

    Args:
        V: (n, 3) vertices; F: (m, 3) faces (a manifold mesh).
        seed: which faces are doubled and carry fins.
        doubled, fins: shares of the faces, in [0, 1] (at least one face each when > 0).
        split: cut the surface into two patches along a seam.

    Returns:
        ``V' (n', 3) float64``, ``F' (m', 3) int64``: the original vertices first (``V'[:n] == V``),
        then the seam copies, then the fin apexes; the original faces first (re-indexed on the
        split side), then the doubled ones, then the fins.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    if V.ndim != 2 or V.shape[1] != 3 or F.ndim != 2 or F.shape[1] != 3 or len(F) == 0:
        raise ValueError(f"non_manifold: expected V (n, 3) and F (m, 3) with m >= 1, got {V.shape} and {F.shape}")
    if not (0 <= doubled <= 1 and 0 <= fins <= 1):
        raise ValueError(f"non_manifold: doubled and fins are shares in [0, 1], got {doubled} and {fins}")
    rng = np.random.default_rng(seed)
    faces = F.copy()
    verts = [V]
    if split:
        beyond = V[F].mean(axis=1)[:, 0] > np.median(V[:, 0])
        seam = np.intersect1d(F[beyond], F[~beyond])
        copy_of = np.arange(len(V))
        copy_of[seam] = len(V) + np.arange(len(seam))
        faces[beyond] = copy_of[F[beyond]]
        verts.append(V[seam])
    n_now = sum(len(v) for v in verts)
    extra = [faces]
    if doubled > 0:
        picked = rng.choice(len(F), max(1, int(round(doubled * len(F)))), replace=False)
        extra.append(faces[picked][:, [0, 2, 1]])
    if fins > 0:
        picked = rng.choice(len(F), max(1, int(round(fins * len(F)))), replace=False)
        W = np.concatenate(verts)
        a, b, c = (faces[picked, k] for k in range(3))
        normal = np.cross(W[b] - W[a], W[c] - W[a])
        normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-300)
        apex = 0.5 * (W[a] + W[b]) + 0.5 * np.linalg.norm(W[b] - W[a], axis=1, keepdims=True) * normal
        verts.append(apex)
        extra.append(np.stack([a, b, n_now + np.arange(len(picked))], axis=1))
    return np.concatenate(verts), np.concatenate(extra)
