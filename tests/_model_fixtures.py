"""Small shape families for the model/training tests, built with libigl only (no data_synth).

``bent_family`` is an elongated ellipsoid ("finger") bent about two axes by known angles: a
two-parameter pose family with ground truth, small enough (162 vertices) for tests on busy cores.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from pandas_nb.operators import icosphere


def finger(level: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """(V, F): an icosphere stretched to an ellipsoid with semi-axes (1.5, 0.4, 0.3)."""
    V, F = icosphere(level)
    return V * np.array([1.5, 0.4, 0.3]), F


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


class ArrayDataset:
    """Duck-typed stand-in for :class:`pandas_nb.dataset.Dataset` (the attributes training uses)."""

    def __init__(self, V, F, splits, source_index=0, params=None, family="finger"):
        self.V = np.asarray(V, dtype=np.float64)
        self.F = np.asarray(F, dtype=np.int64)
        self.source_index = int(source_index)
        self._splits = {k: np.asarray(v, dtype=np.int64) for k, v in splits.items()}
        self.params = params
        self.family = family
        h = hashlib.sha256(self.V.tobytes() + self.F.tobytes() + json.dumps({k: v.tolist() for k, v in self._splits.items()}).encode())
        self.fingerprint = h.hexdigest()

    @property
    def source(self):
        return self.V[self.source_index]

    def split(self, name):
        if name not in self._splits:
            raise KeyError(name)
        return self._splits[name]


def bent_family(n: int = 24, seed: int = 0, level: int = 2) -> ArrayDataset:
    """``n`` poses: index 0 is the straight finger (the source), the others bent by random angles in
    [-0.9, 0.9] rad about z and [-0.5, 0.5] rad about y. Splits: 60% train, 20% val, 20% test."""
    rng = np.random.default_rng(seed)
    V0, F = finger(level)
    angles = np.concatenate([[[0.0, 0.0]], rng.uniform([-0.9, -0.5], [0.9, 0.5], size=(n - 1, 2))])
    V = np.stack([bend(V0, a, b) for a, b in angles])
    rest = np.arange(1, n)
    n_tr = int(round(0.6 * n))
    n_va = (len(rest) - n_tr) // 2
    splits = {"train": rest[:n_tr], "val": rest[n_tr:n_tr + n_va], "test": rest[n_tr + n_va:]}
    return ArrayDataset(V, F, splits, 0, angles)


def write_dataset_folder(ds: ArrayDataset, out) -> Path:
    """Write ``ds`` in the pandas-nb dataset folder format (dataset.json + shapes.npz)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    np.savez(out / "shapes.npz", V=ds.V.astype(np.float32), F=ds.F.astype(np.int32),
             params=np.asarray(ds.params, dtype=np.float32))
    meta = {"format": "pandas-nb-dataset", "version": 1, "family": ds.family, "source_index": ds.source_index,
            "splits": {k: v.tolist() for k, v in ds._splits.items()}, "part_names": [], "generator": {},
            "seed": 0, "sequences": {}, "partials": {}, "scans": []}
    (out / "dataset.json").write_text(json.dumps(meta))
    return out
