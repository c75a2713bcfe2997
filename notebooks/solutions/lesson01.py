"""Solutions to the exercises of ``01_meshes_and_operators.ipynb``."""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from pandas_nb.mesh import face_areas
from pandas_nb.operators import eigenbasis, gradient_operator


def cotan_laplacian(V, F) -> sp.csr_matrix:
    """Exercise 1: the positive semi-definite cotangent Laplacian, assembled face by face.

    The corner ``k`` of a face is opposite the edge ``(i, j)``; ``cot`` of its angle is
    ``u . w / |u x w|`` with ``u, w`` the edges from the corner. It adds ``-cot / 2`` to ``L_ij``
    and ``L_ji`` and ``+cot / 2`` to ``L_ii`` and ``L_jj``.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    rows, cols, vals = [], [], []
    for k in range(3):
        o, i, j = F[:, k], F[:, (k + 1) % 3], F[:, (k + 2) % 3]
        u, w = V[i] - V[o], V[j] - V[o]
        half_cot = 0.5 * np.einsum("ij,ij->i", u, w) / np.linalg.norm(np.cross(u, w), axis=1)
        rows += [i, j, i, j]
        cols += [j, i, i, j]
        vals += [-half_cot, -half_cot, half_cot, half_cot]
    n = len(V)
    return sp.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)).tocsr()


def barycentric_mass(V, F) -> np.ndarray:
    """Exercise 2: (n,) a third of the area of every incident face."""
    mass = np.zeros(len(V))
    np.add.at(mass, np.asarray(F).ravel(), np.repeat(face_areas(V, F) / 3.0, 3))
    return mass


def eigenvalue_factor(V, F) -> float:
    """Exercise 3: lambda(2 V) / lambda(V) for the first nonzero eigenvalue; 1/4.

    Cotangents depend on angles only, so ``L`` does not change; areas grow by 4, so ``M`` does:
    ``L e = lambda M e`` becomes ``L e = (lambda / 4)(4 M) e``. A diffusion time must grow like
    length squared (``exp(-lambda t)`` is unchanged for ``t -> 4 t``).
    """
    return float(eigenbasis(2 * np.asarray(V), F, 2).evals[1] / eigenbasis(V, F, 2).evals[1])


def one_triangle_identity(seed: int = 0) -> float:
    """Exercise 4: max over pairs ``i != j`` of ``|A grad phi_i . grad phi_j + cot(theta_k) / 2|`` on
    a random triangle (round-off, about 1e-16).

    ``grad phi_i`` is perpendicular to the edge opposite ``i``, of length ``1 / h_i``; with
    ``A = l_i h_i / 2`` the dot product of two of them is ``cos(pi - theta_k) / (h_i h_j)``, and
    ``A / (h_i h_j) = 1 / (2 sin theta_k)`` gives ``-cot(theta_k) / 2``.
    """
    V = np.random.default_rng(seed).normal(size=(3, 3))
    F = np.array([[0, 1, 2]])
    G = gradient_operator(V, F).toarray()          # (3, 3): rows x, y, z; columns the corners
    area = face_areas(V, F)[0]
    worst = 0.0
    for i, j, k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
        u, w = V[i] - V[k], V[j] - V[k]
        cot = u @ w / np.linalg.norm(np.cross(u, w))
        worst = max(worst, abs(area * G[:, i] @ G[:, j] + 0.5 * cot))
    return worst
