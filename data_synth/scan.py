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
"""

from __future__ import annotations

import igl
import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components, dijkstra
from scipy.spatial.transform import Rotation

from pandas_nb.dataset import Scan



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
    from .api import make_template

    if faces is None:
        faces = 2 * len(template.F)
    if faces == len(template.F):
        raise ValueError("a scan needs another density than the template: choose faces != len(template.F)")
    rng = np.random.default_rng(seed)
    S = make_template(template.family, faces=int(faces), identity=template.identity)
    X = template.pose(params)
    V = S.pose(params)
    F = np.array(S.F)
    diag = float(np.linalg.norm(X.max(0) - X.min(0)))
    if noise > 0:
        V = V + rng.normal(scale=noise * diag, size=V.shape)
    centres = []
    if holes > 0:
        V, F, centres = _cut_holes(V, F, rng, int(holes), hole_radius * diag)
    angle = np.radians(max_angle) * rng.uniform()
    axis = rng.normal(size=3)
    R = Rotation.from_rotvec(angle * axis / np.linalg.norm(axis)).as_matrix()
    shift = rng.normal(size=3)
    t = max_shift * diag * rng.uniform() * shift / np.linalg.norm(shift)
    V = V @ R.T + t
    info = {"noise": float(noise), "holes": int(holes), "hole_radius": float(hole_radius), "diag": diag,
            "faces_requested": int(faces)}
    return Scan(V=V, F=F, pose_index=-1, rotation=R, translation=t, info=info)
