"""Meshing an implicit surface into a watertight, manifold mesh of good triangle quality.

Pipeline (:func:`mesh_implicit`): sample the field on a grid, ``igl.marching_cubes``, keep the
largest component, decimate by shortest-edge collapse (``igl.decimate``) to the requested face
count, then alternate Delaunay edge flips, tangential (uniform Laplacian) relaxation and Newton
projection back onto the implicit surface (:func:`improve_quality`). Flips and relaxation keep the
face count and the topology; they remove the slivers that marching cubes and decimation leave.
"""

from __future__ import annotations

import igl
import numpy as np

from pandas_nb.mesh import face_normals

from .implicit import project_to_surface


def triangle_angles(V, F):
    """(m, 3) interior angles in degrees of triangles ``F (m,3)`` of ``V (n,3)``; column k is at corner k."""
    A = V[F]
    out = np.empty(F.shape, float)
    for k in range(3):
        u = A[:, (k + 1) % 3] - A[:, k]
        w = A[:, (k + 2) % 3] - A[:, k]
        c = (u * w).sum(1) / np.maximum(np.linalg.norm(u, axis=1) * np.linalg.norm(w, axis=1), 1e-300)
        out[:, k] = np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))
    return out


def min_angle_stats(V, F):
    """Quality summary: dict with the min, 1st percentile, median of the per-triangle minimum angle (degrees) and the fraction of triangles whose minimum angle is below 20 degrees."""
    a = triangle_angles(V, F).min(1)
    return {
        "min": float(a.min()),
        "p1": float(np.percentile(a, 1)),
        "median": float(np.median(a)),
        "frac_below_20": float((a < 20).mean()),
    }


def topology_report(V, F):
    """Dict with ``edge_manifold``, ``n_boundary_edges``, ``n_components``, ``euler`` of ``(V, F)``."""
    F = np.asarray(F, np.int64)
    manifold = bool(igl.is_edge_manifold(F)[0])
    boundary = igl.boundary_facets(F)[0]
    n_comp = int(igl.vertex_components(F).max() + 1) if len(F) else 0
    return {
        "edge_manifold": manifold,
        "n_boundary_edges": int(len(boundary)),
        "n_components": n_comp,
        "euler": int(igl.euler_characteristic(F)),
        "unreferenced_vertices": int(len(V) - len(np.unique(F))),
    }


def _largest_component(V, F):
    C = igl.facet_components(F)[1]
    keep = np.bincount(C).argmax()
    F = F[C == keep]
    used = np.unique(F)
    remap = -np.ones(len(V), np.int64)
    remap[used] = np.arange(len(used))
    return V[used], remap[F]


def flip_edges(V, F, max_passes=20):
    """Delaunay edge flips on a closed manifold mesh.

    An interior edge (a, b) with opposite vertices c, d is flipped to (c, d) when the two angles
    opposite it sum to more than 180 degrees, the new edge does not exist yet, both endpoints keep
    valence >= 4, and the two new triangles stay within 60 degrees of the old normals (no fold).
    Each pass flips an independent set (no two flips share a triangle).

    Args:
        V: (n, 3) float64 positions.
        F: (m, 3) int64 triangles.

    Returns:
        (m, 3) int64 triangles, same vertices, same count, orientation preserved.
    """
    F = np.array(F, np.int64)
    n = len(V)
    for _ in range(max_passes):
        uE, EMAP, EF, EI = igl.edge_flaps(F)
        m = len(F)
        ang = np.radians(triangle_angles(V, F))
        f0, f1 = EF[:, 0], EF[:, 1]
        ok = (f0 >= 0) & (f1 >= 0)
        opp = np.zeros(len(uE))
        opp[ok] = ang[f0[ok], EI[ok, 0]] + ang[f1[ok], EI[ok, 1]]
        cand = np.where(ok & (opp > np.pi + 1e-6))[0]
        if len(cand) == 0:
            break
        c = F[f0[cand], EI[cand, 0]]
        d = F[f1[cand], EI[cand, 1]]
        a, b = uE[cand, 0], uE[cand, 1]
        keys = np.minimum(c, d) * n + np.maximum(c, d)
        exist = np.minimum(uE[:, 0], uE[:, 1]) * n + np.maximum(uE[:, 0], uE[:, 1])
        valence = np.bincount(uE.ravel(), minlength=n)
        good = ~np.isin(keys, exist) & (valence[a] > 4) & (valence[b] > 4)
        cand, a, b, c, d, keys = (x[good] for x in (cand, a, b, c, d, keys))
        order = np.argsort(-opp[cand], kind="stable")
        used = np.zeros(m, bool)
        vused = np.zeros(n, bool)
        seen = set()
        new_faces = []
        touched = []
        N = face_normals(V, F)
        for i in order:
            e = cand[i]
            fa, fb = f0[e], f1[e]
            if used[fa] or used[fb] or keys[i] in seen or vused[[a[i], b[i], c[i], d[i]]].any():
                continue
            # orientation: face fa contains a->b or b->a; rebuild both triangles consistently
            tri = F[fa]
            k = int(np.where(tri == c[i])[0][0])
            p, q = tri[(k + 1) % 3], tri[(k + 2) % 3]  # fa = (c, p, q) in order
            t1 = np.array([c[i], p, d[i]])
            t2 = np.array([c[i], d[i], q])
            n1 = face_normals(V, t1[None])[0]
            n2 = face_normals(V, t2[None])[0]
            nref = N[fa] + N[fb]
            nref /= max(np.linalg.norm(nref), 1e-300)
            if n1 @ nref < 0.5 or n2 @ nref < 0.5:
                continue
            used[fa] = used[fb] = True
            vused[[a[i], b[i], c[i], d[i]]] = True
            seen.add(keys[i])
            touched.append((fa, fb))
            new_faces.append((t1, t2))
        if not touched:
            break
        for (fa, fb), (t1, t2) in zip(touched, new_faces):
            F[fa] = t1
            F[fb] = t2
    return F


def tangential_relax(V, F, step=0.5):
    """One step of uniform Laplacian smoothing restricted to the tangent plane.

    Args:
        V: (n, 3) positions. F: (m, 3) triangles.
        step: fraction of the tangential part of ``mean(neighbours) - v`` to move.

    Returns:
        (n, 3) new positions (off the surface by O(h^2); project afterwards).
    """
    n = len(V)
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    S = np.zeros((n, 3))
    np.add.at(S, E[:, 0], V[E[:, 1]])
    cnt = np.bincount(E[:, 0], minlength=n).astype(float)
    Cn = S / cnt[:, None]
    Nv = igl.per_vertex_normals(V, F)
    D = Cn - V
    D -= (D * Nv).sum(1, keepdims=True) * Nv
    return V + step * D


def improve_quality(V, F, sdf, iterations=8):
    """Alternate :func:`flip_edges`, :func:`tangential_relax` and projection onto ``{sdf = 0}``.

    Args:
        V: (n, 3) float64. F: (m, 3) int64. sdf: callable (k, 3) -> (k,).

    Returns:
        (V, F) with the same vertex and face counts and the same topology.
    """
    for _ in range(iterations):
        F = flip_edges(V, F)
        V = project_to_surface(sdf, tangential_relax(V, F), iterations=2)
    F = flip_edges(V, F)
    return V, F


def mesh_implicit(sdf, lo, hi, n_faces, feature_size, quality_iterations=8):
    """Triangulate ``{sdf = 0}`` inside the box ``[lo, hi]`` with about ``n_faces`` triangles.

    Args:
        sdf: callable (k, 3) float64 -> (k,) float64, negative inside; the zero set must be one
            closed surface strictly inside the box.
        lo, hi: (3,) box corners.
        n_faces: target face count (the result has exactly ``n_faces`` or ``n_faces - 1`` faces
            when marching cubes produced more; even counts on a closed surface).
        feature_size: the smallest radius to resolve; the grid step is at most a third of it.

    Returns:
        V (n, 3) float64, F (m, 3) int64: closed, edge-manifold, one component, outward oriented.

    Raises:
        ValueError: if the requested face count is too small to represent the surface (fewer faces
            than for edges of twice the thinnest radius) or meshing fails.
    """
    lo = np.asarray(lo, float)
    hi = np.asarray(hi, float)
    ext = hi - lo
    # coarse pass to estimate the area
    h0 = feature_size / 2.0
    V0, F0 = _marching(sdf, lo, hi, h0)
    area = igl.doublearea(V0, F0).sum() / 2
    # equilateral triangle of edge e: area sqrt(3)/4 e^2
    e_target = np.sqrt(area / (n_faces * np.sqrt(3) / 4))
    min_faces = int(area / (np.sqrt(3) / 4 * (2.0 * feature_size) ** 2))
    if n_faces < min_faces:
        raise ValueError(
            f"faces={n_faces} is too small for this shape: at least {min_faces} triangles are needed "
            f"to resolve its thinnest part (radius {feature_size:.3g})"
        )
    h = min(feature_size / 3.0, e_target / 2.5)
    if np.prod(np.ceil(ext / h) + 1) > 3e7:
        raise ValueError(f"faces={n_faces} needs a grid that is too fine; ask for fewer faces")
    V, F = _marching(sdf, lo, hi, h)
    if len(F) > n_faces:
        U, G, _, _ = igl.decimate(V, F.astype(np.int32), int(n_faces))
        V, F = _largest_component(np.asarray(U, float), np.asarray(G, np.int64))
    V, F = improve_quality(V, F, sdf, iterations=quality_iterations)
    rep = topology_report(V, F)
    if not (rep["edge_manifold"] and rep["n_boundary_edges"] == 0 and rep["n_components"] == 1 and rep["euler"] == 2):
        raise ValueError(f"meshing produced an invalid surface: {rep}")
    return V, F


def _marching(sdf, lo, hi, h, band_step=4):
    """Marching cubes of ``sdf`` on a grid of step ``h``.

    The field is evaluated exactly only in a narrow band: first on every ``band_step``-th grid
    node, then at the nodes whose nearest coarse value is below ``1.5 * band_step * h`` in
    magnitude (the fields here are close to 1-Lipschitz, so farther nodes cannot be next to a sign
    change and keep the coarse value, which has the right sign).
    """
    n = np.ceil((hi - lo) / h).astype(int) + 1
    xs = [np.linspace(lo[i], lo[i] + (n[i] - 1) * h, n[i]) for i in range(3)]
    ci = [np.unique(np.r_[np.arange(0, n[i], band_step), n[i] - 1]) for i in range(3)]
    Zc, Yc, Xc = np.meshgrid(xs[2][ci[2]], xs[1][ci[1]], xs[0][ci[0]], indexing="ij")
    Sc = sdf(np.stack([Xc.ravel(), Yc.ravel(), Zc.ravel()], 1)).reshape(Zc.shape)
    if min(Sc[[0, -1]].min(), Sc[:, [0, -1]].min(), Sc[:, :, [0, -1]].min()) <= 0:
        raise ValueError("the implicit surface reaches the boundary of the meshing box; enlarge the box")
    # nearest coarse node of every fine index, per axis
    near = [np.abs(np.arange(n[i])[:, None] - ci[i][None]).argmin(1) for i in range(3)]
    S = Sc[np.ix_(near[2], near[1], near[0])]  # (nz, ny, nx)
    band = np.abs(S) < 1.5 * band_step * h
    Z, Y, X = np.meshgrid(xs[2], xs[1], xs[0], indexing="ij")
    GV = np.stack([X.ravel(), Y.ravel(), Z.ravel()], 1)
    S = S.ravel()
    idx = np.flatnonzero(band.ravel())
    S[idx] = sdf(GV[idx])
    # a node exactly on the surface would give coincident vertices (non-manifold after merging)
    S[np.abs(S) < 1e-9 * h] = 1e-9 * h
    # igl.marching_cubes expects x fastest
    V, F, _ = igl.marching_cubes(S, GV, int(n[0]), int(n[1]), int(n[2]), 0.0)
    V, _, _, F = igl.remove_duplicate_vertices(V, F, 1e-12 * h)
    V, F = _largest_component(np.asarray(V, float), np.asarray(F, np.int64))
    # outward orientation: signed volume positive
    vol = np.einsum("ij,ij->i", V[F[:, 0]], np.cross(V[F[:, 1]], V[F[:, 2]])).sum()
    if vol < 0:
        F = F[:, ::-1].copy()
    return V, F
