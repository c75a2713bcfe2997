"""Shared test fixtures: tiny meshes, small models and datasets with known ground truth.

Plain factory functions (import them with ``from conftest import grid``) make meshes and shape
families from parameters; the pytest fixtures below wrap the ones many test files request.
Everything is built with libigl and numpy only (no ``data_synth``), except where a fixture says so.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pandas_nb.dataset import Dataset
from pandas_nb.config import PaNDaSConfig
from pandas_nb.nn.model import PaNDaS
from pandas_nb.operators import icosphere

#: small template face counts that keep the data_synth / dataset tests fast
SMALL_FACES = {"hand": 900, "body": 2000, "face": 2000}


# ------------------------------------------------------------------------------------ meshes


def tetrahedron():
    """The unit corner tetrahedron: 4 vertices, 4 outward faces."""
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
    """An icosphere scaled to an ellipsoid with semi-axes ``axes``."""
    V, F = icosphere(level)
    return V * np.asarray(axes), F


def blob(level=4):
    """A smooth closed surface with no symmetry (distinct eigenvalues, decided eigenvector signs)."""
    V, F = icosphere(level)
    x, y, z = V.T
    r = 1.0 + 0.25 * x + 0.15 * y * z + 0.1 * x * y + 0.05 * z**3
    return V * (r[:, None] * np.array([1.0, 1.3, 1.7])), F


def finger(level: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """(V, F): an icosphere stretched to an ellipsoid with semi-axes (1.5, 0.4, 0.3)."""
    V, F = icosphere(level)
    return V * np.array([1.5, 0.4, 0.3]), F


# ------------------------------------------------------------------------------- deformations


def bend(V: np.ndarray, angle_z: float, angle_y: float) -> np.ndarray:
    """Bend the part x > 0 of ``V`` about the z then the y axis through the origin, the rotation
    angle growing smoothly from 0 at x = 0 to the full angle at the tip (x = 1.5)."""
    x = V[:, 0]
    w = np.clip(x / 1.5, 0.0, 1.0)
    w = w * w * (3 - 2 * w)
    out = V.copy()
    az, ay = angle_z * w, angle_y * w
    c, s = np.cos(az), np.sin(az)
    X, Y = out[:, 0] * c - out[:, 1] * s, out[:, 0] * s + out[:, 1] * c
    out[:, 0], out[:, 1] = X, Y
    c, s = np.cos(ay), np.sin(ay)
    X, Z = out[:, 0] * c + out[:, 2] * s, -out[:, 0] * s + out[:, 2] * c
    out[:, 0], out[:, 2] = X, Z
    return out


def deform(V: np.ndarray, kind: int = 0) -> np.ndarray:
    """A smooth, clearly non-rigid deformation of ``V (n, 3)``."""
    if kind == 0:
        return V * np.array([1.3, 1.0, 0.7]) + 0.2 * V[:, [1]] ** 2 * np.array([1.0, 0.0, 0.0])
    return V + 0.3 * np.sin(2.0 * V[:, [2]]) * np.array([0.0, 1.0, 0.0])


# --------------------------------------------------------------------------- models and data


def random_model(seed: int = 0, std: float = 1.0) -> PaNDaS:
    """A tiny PaNDaS in eval mode; the generator's zero-initialised last layer is re-drawn so that
    non-zero codes give Jacobians away from the identity."""
    torch.manual_seed(seed)
    model = PaNDaS(PaNDaSConfig.preset("tiny"))
    with torch.no_grad():
        model.h.out.weight.normal_(0.0, std)
    return model.eval()


def bent_family(n: int = 24, seed: int = 0, level: int = 2) -> Dataset:
    """A two-parameter pose family with ground truth, small enough for busy cores.

    ``n`` poses of :func:`finger`: index 0 is straight (the source), the others bent by random
    angles in [-0.9, 0.9] rad about z and [-0.5, 0.5] rad about y (``params``, (n, 2)). Splits:
    60% train, 20% val, 20% test.
    """
    rng = np.random.default_rng(seed)
    V0, F = finger(level)
    angles = np.concatenate([[[0.0, 0.0]], rng.uniform([-0.9, -0.5], [0.9, 0.5], size=(n - 1, 2))])
    V = np.stack([bend(V0, a, b) for a, b in angles])
    rest = np.arange(1, n)
    n_tr = int(round(0.6 * n))
    n_va = (len(rest) - n_tr) // 2
    splits = {"train": rest[:n_tr], "val": rest[n_tr:n_tr + n_va], "test": rest[n_tr + n_va:]}
    return Dataset.from_arrays(V, F, splits, source_index=0, family="finger", params=angles)


# ----------------------------------------------------------------------------------- fixtures


def _sphere(level: int = 2, radius: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    return icosphere(level, radius)


@pytest.fixture(scope="session")
def sphere():
    """Factory of icospheres: ``sphere(level=2, radius=1.0) -> (V (n, 3) float64, F (m, 3) int64)``
    (level 1: 42 vertices, 2: 162, 3: 642, 4: 2562); each call returns new arrays."""
    return _sphere


def bent_identities(n_per: int = 8, identities: int = 2, held_out: int = 1, seed: int = 0, level: int = 1,
                    out=None, remeshed_level: int | None = None) -> Dataset:
    """Several identities of :func:`finger` (identity k stretched by ``1 + 0.15 k`` along x and
    ``1 - 0.1 k`` across), each with its rest pose and ``n_per - 1`` bent poses, in the dataset
    format with several sources; the last ``held_out`` identities are only in ``"test_identities"``.
    Per trained identity: rest + 60% of the poses in train, the others in val and test.

    With ``out`` the dataset is written there (and loaded back); ``remeshed_level`` then adds
    ``remeshed/faces_C.npz``: every identity on an icosphere of that level (C faces), posed by the
    same bends at its rest pose and its test poses.
    """
    rng = np.random.default_rng(seed)
    K = identities + held_out
    V0, F = finger(level)
    stretch = [np.array([1.0 + 0.15 * k, 1.0 - 0.1 * k, 1.0 - 0.1 * k]) for k in range(K)]
    V, angles, source_of, ident, splits = [], [], [], [], {"train": [], "val": [], "test": [], "test_identities": []}
    for k in range(K):
        a = np.concatenate([[[0.0, 0.0]], rng.uniform([-0.9, -0.5], [0.9, 0.5], size=(n_per - 1, 2))])
        base = len(V)
        V += [bend(V0 * stretch[k], *p) for p in a]
        angles.append(a)
        source_of += [base] * n_per
        ident += [k] * n_per
        rows = list(range(base, base + n_per))
        if k >= identities:
            splits["test_identities"] += rows
            continue
        n_tr = 1 + int(round(0.6 * (n_per - 1)))
        n_va = (n_per - n_tr) // 2
        splits["train"] += rows[:n_tr]
        splits["val"] += rows[n_tr:n_tr + n_va]
        splits["test"] += rows[n_tr + n_va:]
    angles = np.concatenate(angles)
    sources = sorted(set(source_of))
    meta = {"sources": sources, "holdout_identities": list(range(identities, K))}
    extra = {"source_of": np.array(source_of, np.int32), "identity_index": np.array(ident, np.int32)}
    if out is None:
        return Dataset.from_arrays(np.stack(V), F, splits, source_index=0, family="finger", params=angles,
                                   meta_extra=meta, extra_arrays=extra)
    from pandas_nb.dataset import load_dataset, save_dataset, save_npz

    if remeshed_level is not None:
        W0, G = finger(remeshed_level)
        rows = [r for r in range(len(V)) if r in sources or r in splits["test"] or r in splits["test_identities"]]
        RV = [bend(W0 * stretch[ident[r]], *angles[r]) for r in rows]
        import os

        os.makedirs(os.path.join(out, "remeshed"), exist_ok=True)
        f = f"remeshed/faces_{len(G)}.npz"
        save_npz(os.path.join(out, f), {"V": np.array(RV, np.float32), "F": G.astype(np.int32),
                                         "pose_index": np.array(rows, np.int32),
                                         "identity_index": np.array([ident[r] for r in rows], np.int32),
                                         "params": angles[rows].astype(np.float32)})
        meta["remeshed"] = [{"file": f, "faces_requested": len(G), "faces": len(G), "vertices": len(W0),
                             "rows": len(rows)}]
    save_dataset(out, np.stack(V), F, splits, source_index=0, family="finger", params=angles, meta_extra=meta,
                 extra_arrays=extra)
    return load_dataset(out)


def data_synth_cli(*args):
    """Run ``python -m data_synth ARGS`` in a fresh process; the completed process (text output)."""
    import os
    import subprocess
    import sys

    env = dict(os.environ, PYTHONPATH=os.getcwd())
    return subprocess.run([sys.executable, "-m", "data_synth", *args], capture_output=True, text=True, env=env)


def tree_bytes(root) -> dict:
    """Every file below ``root`` as ``{relative path: bytes}`` (to compare two generated folders)."""
    import os

    out = {}
    for dp, _, fs in os.walk(root):
        for f in fs:
            p = os.path.join(dp, f)
            with open(p, "rb") as fh:
                out[os.path.relpath(p, root)] = fh.read()
    return out
