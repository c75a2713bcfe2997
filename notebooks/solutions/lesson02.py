"""Solutions to the exercises of ``02_jacobian_poisson.ipynb``."""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as sla
from scipy.spatial.transform import Rotation

from pandas_nb.mesh import face_areas
from pandas_nb.operators import gradient_operator


def poisson_solve(V, F, J) -> np.ndarray:
    """Exercise 1: vertices whose Jacobians fit ``J (m, 3, 3)`` best, vertex 0 pinned at the origin.

    Normal equations ``(G^T A G) X = G^T A Jst`` with ``Jst[d * m + j, i] = J[j, i, d]``; deleting
    row and column 0 removes the translation null space of a connected mesh.
    """
    G = gradient_operator(V, F)
    m = len(F)
    A = sp.diags(np.tile(face_areas(V, F), 3))
    Jst = np.asarray(J, dtype=np.float64).transpose(2, 0, 1).reshape(3 * m, 3)
    L = (G.T @ A @ G).tocsc()
    rhs = G.T @ (A @ Jst)
    X = np.zeros((len(V), 3))
    X[1:] = sla.spsolve(L[1:, 1:], rhs[1:])
    return X


def area_ratio(V, F, J) -> np.ndarray:
    """Exercise 2: (m,) ``|J e1 x J e2| / |e1 x e2|`` with the source edges ``e1, e2`` of each face."""
    V = np.asarray(V, dtype=np.float64)
    e1, e2 = V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]
    Je1, Je2 = np.einsum("mij,mj->mi", J, e1), np.einsum("mij,mj->mi", J, e2)
    return np.linalg.norm(np.cross(Je1, Je2), axis=1) / np.linalg.norm(np.cross(e1, e2), axis=1)


def blend_shrink(V) -> float:
    """Exercise 3: RMS distance to the z axis of the half-way linear blend of ``V`` and ``V`` turned
    by 120 degrees about z, over the source's: ``cos(60 deg) = 0.5``.

    Each point moves on the chord between its two end positions; the chord's midpoint is at
    ``cos(theta / 2)`` of the radius, for every point, so the ratio of RMS radii is exactly that.
    """
    V = np.asarray(V, dtype=np.float64)
    R = Rotation.from_rotvec([0.0, 0.0, np.radians(120.0)]).as_matrix()
    half = 0.5 * V + 0.5 * V @ R.T
    radius = lambda P: np.sqrt(np.mean(P[:, 0] ** 2 + P[:, 1] ** 2))  # noqa: E731
    return float(radius(half) / radius(V))


def bend_by_editing(hand, angle_deg: float = 60.0) -> dict:
    """Exercise 4: the index finger bent by rotating the Jacobians of its faces about the knuckle's
    flexion axis, against the generator's pose with ``index_mcp_flex = angle``.

    Returns RMS distances to the generator's pose, as fractions of the bounding-box diagonal: of
    the finger's vertices, of the others, and of the finger's vertices near the knuckle and near
    the tip. The edited finger has the right orientation but is displaced as a whole (about the
    same near the knuckle as at the tip): at the seam, rotated faces meet unrotated ones, and the
    least-squares compromise there moves the finger's attachment. The generator turns the finger
    about the joint itself and blends the skin around it (skinning weights), which no per-face
    rotation field with a sharp seam reproduces.
    """
    from pandas_nb.mesh import bounding_box_diagonal
    from pandas_nb.poisson import PoissonSolver, untouched_vertices

    V, F = hand.V, hand.F
    part = hand.part_names.index("index_1")
    dof = hand.dof_names.index("index_mcp_flex")
    axis = hand.frames[part][:, hand.dofs[dof].axis]          # joint frame column of the flexion axis
    angle = np.radians(angle_deg)
    params = np.zeros(hand.n_params)
    params[dof] = angle
    target = hand.pose(params)
    weight = hand.part_mask("index")
    faces = weight[F].mean(axis=1) > 0.5
    solver = PoissonSolver(V, F)
    best = None
    for sign in (1.0, -1.0):                                   # the frame's axis orientation convention
        R = Rotation.from_rotvec(sign * angle * axis).as_matrix()
        J = np.broadcast_to(np.eye(3), (len(F), 3, 3)).copy()
        J[faces] = R
        X = solver.solve(J, anchor=untouched_vertices(F, faces, len(V)))
        err = np.sqrt(np.mean(np.sum((X - target) ** 2, axis=1)))
        if best is None or err < best[0]:
            best = (err, X)
    X = best[1]
    diag = bounding_box_diagonal(V)
    finger = weight > 0.5
    r = np.linalg.norm(V - hand.joints[part], axis=1)
    rms = lambda sel: float(np.sqrt(np.mean(np.sum((X[sel] - target[sel]) ** 2, axis=1))) / diag)  # noqa: E731
    return {"finger": rms(finger), "rest": rms(~finger), "near the knuckle": rms(finger & (r < 0.08)),
            "near the tip": rms(finger & (r > 0.25))}
