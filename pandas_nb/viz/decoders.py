r"""Decoders to drive the widgets before a trained model exists.

:class:`JacobianInterpolation` is a real decode of the kind PaNDaS does (Jacobians -> Poisson
solve), without the network: the Jacobians of the map source -> target are split by a polar
decomposition and interpolated,

.. math:: J_j = R_j S_j, \qquad J_j(t) = R_j^{\,t}\,\big((1 - t) I + t S_j\big),

(:math:`R^t` through the rotation vector, so it turns along the shortest arc), then
:meth:`pandas_nb.poisson.PoissonSolver.solve` turns them into vertices, with component centroids
moved linearly from source to target. The face Jacobians of a mesh map the source normal to 0;
before the polar decomposition each one is completed with :math:`n_T n_S^\top` (source normal to
target normal), which makes it invertible without changing the solve (normal components are
annihilated by :math:`G^\top A`).

The per-step cost is what a slider step costs besides the network: building m Jacobians and
one Poisson solve.
"""
from __future__ import annotations

import numpy as np

from .viewer import check_mesh


def _unit_normals(V, F):
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def polar(J):
    """Polar decomposition of (m, 3, 3) matrices with positive determinant: J = R S.

    Returns:
        R (m, 3, 3) rotations (det +1), S (m, 3, 3) symmetric. Where det J < 0 the reflection is
        put into S (R stays a rotation).
    """
    U, s, Wt = np.linalg.svd(J)
    flip = np.linalg.det(U @ Wt) < 0
    U[flip, :, 2] *= -1
    s[flip, 2] *= -1
    R = U @ Wt
    S = np.transpose(Wt, (0, 2, 1)) @ (s[:, :, None] * Wt)
    return R, S


class JacobianInterpolation:
    """Callable ``t -> (n, 3)``: polar-decomposed Jacobian interpolation from V_S to V_T.

    Args:
        V_S: (n, 3) source vertices; V_T: (n, 3) target with the same connectivity; F: (m, 3).
        solver: optional :class:`pandas_nb.poisson.PoissonSolver` of the source (built if None).

    >>> from pandas_nb.operators import icosphere
    >>> V, F = icosphere(2)
    >>> interp = JacobianInterpolation(V, V * [1.0, 2.0, 1.0], F)
    >>> bool(np.abs(interp(0.0) - V).max() < 1e-9), bool(np.abs(interp(1.0) - V * [1, 2, 1]).max() < 1e-9)
    (True, True)
    """

    def __init__(self, V_S, V_T, F, solver=None):
        from scipy.spatial.transform import Rotation

        from ..poisson import PoissonSolver

        self.V_S, self.F = check_mesh(V_S, F)
        V_T, _ = check_mesh(V_T, F)
        if V_T.shape != self.V_S.shape:
            raise ValueError(f"V_T must have shape {self.V_S.shape}, got {V_T.shape}")
        self.V_T = V_T
        self.solver = PoissonSolver(self.V_S, self.F) if solver is None else solver
        J = self.solver.jacobians(V_T)
        J = J + np.einsum("mi,mj->mij", _unit_normals(V_T, self.F), _unit_normals(self.V_S, self.F))
        R, self._S = polar(J)
        self._rotvec = Rotation.from_matrix(R).as_rotvec()
        self._c0 = self.solver.component_centroids(self.V_S)
        self._c1 = self.solver.component_centroids(V_T)
        self._eye = np.eye(3)

    def jacobians(self, t):
        """(m, 3, 3) interpolated Jacobians at t."""
        from scipy.spatial.transform import Rotation

        Rt = Rotation.from_rotvec(t * self._rotvec).as_matrix()
        return Rt @ ((1.0 - t) * self._eye + t * self._S)

    def __call__(self, t):
        """(n, 3) float64 vertices at t (t = 0: source, t = 1: target up to the Poisson fit)."""
        t = float(t)
        return self.solver.solve(self.jacobians(t), centroids=(1 - t) * self._c0 + t * self._c1)


def linear_interpolation(V_S, V_T):
    """Callable ``t -> (1 - t) V_S + t V_T`` ((n, 3) each), the naive baseline."""
    V_S = np.asarray(V_S, dtype=np.float64)
    V_T = np.asarray(V_T, dtype=np.float64)
    if V_S.shape != V_T.shape:
        raise ValueError(f"V_S and V_T must have the same shape, got {V_S.shape} and {V_T.shape}")
    return lambda t: (1.0 - float(t)) * V_S + float(t) * V_T
