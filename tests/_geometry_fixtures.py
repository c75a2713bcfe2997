"""Tiny meshes for the geometry tests (plain arrays)."""

import numpy as np

from pandas_nb.operators import icosphere


def tetrahedron():
    V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    return V, F


def grid(nx=8, ny=6, size=(1.0, 0.7), jitter=0.0, seed=0):
    """Triangulated rectangle in the z=0 plane (an open mesh with one boundary loop)."""
    xs, ys = np.linspace(0, size[0], nx), np.linspace(0, size[1], ny)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    V = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], 1)
    if jitter:
        rng = np.random.default_rng(seed)
        inner = (X.ravel() > 0) & (X.ravel() < size[0]) & (Y.ravel() > 0) & (Y.ravel() < size[1])
        V[inner, :2] += jitter * rng.uniform(-1, 1, (inner.sum(), 2)) * (size[0] / nx)
    idx = np.arange(nx * ny).reshape(nx, ny)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    F = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return V, F.astype(np.int64)


def cylinder(n_around=16, n_up=6, radius=0.5, height=1.5):
    """Open tube (two boundary loops)."""
    th = np.linspace(0, 2 * np.pi, n_around, endpoint=False)
    zs = np.linspace(0, height, n_up)
    V = np.array([[radius * np.cos(t), radius * np.sin(t), z] for z in zs for t in th])
    F = []
    for r in range(n_up - 1):
        for k in range(n_around):
            a, b = r * n_around + k, r * n_around + (k + 1) % n_around
            c, d = a + n_around, b + n_around
            F += [[a, b, d], [a, d, c]]
    return V, np.array(F, dtype=np.int64)


def two_components():
    """A sphere and a displaced, smaller sphere in one mesh."""
    V1, F1 = icosphere(2)
    V2, F2 = icosphere(1, radius=0.4)
    V2 = V2 + [3.0, 0.5, -0.2]
    return np.vstack([V1, V2]), np.vstack([F1, F2 + len(V1)])


def ellipsoid(level=3, axes=(1.0, 1.3, 1.7)):
    V, F = icosphere(level)
    return V * np.asarray(axes), F


def blob(level=4):
    """A smooth closed surface with no symmetry (distinct eigenvalues, decided eigenvector signs)."""
    V, F = icosphere(level)
    x, y, z = V.T
    r = 1.0 + 0.25 * x + 0.15 * y * z + 0.1 * x * y + 0.05 * z**3
    return V * (r[:, None] * np.array([1.0, 1.3, 1.7])), F
