"""Real data shipped with the package.

``ict_face/``: the neutral face and 57 expression blendshapes (ARKit-style names) of the ICT FaceKit
face model (USC Institute for Creative Technologies), MIT license, kept beside the data in
``LICENSE-ICT-FaceKit-MIT.txt``.

The blendshape offsets are stored byte-shuffled (``deltas_planes (4, 57 n 3) uint8``: the first
bytes of every float32, then the second bytes, ...; ``deltas_shape``): the same numbers, a third
smaller once compressed in the wheel, because the exponent bytes of nearby offsets repeat.
:func:`byte_planes` and :func:`from_byte_planes` convert; a file with a plain ``deltas`` array
loads too.

>>> x = np.array([[0.5, -1.25], [3.0, 1e-8]], np.float32)
>>> bool(np.array_equal(from_byte_planes(byte_planes(x), x.shape), x))
True
"""

from __future__ import annotations

from importlib import resources
from typing import NamedTuple

import numpy as np

__all__ = ["ICTFace", "load_ict_face", "byte_planes", "from_byte_planes"]


def byte_planes(values: np.ndarray) -> np.ndarray:
    """(4, N) uint8: the little-endian float32 ``values`` split into their four byte planes."""
    return np.ascontiguousarray(np.asarray(values, "<f4").reshape(-1).view(np.uint8).reshape(-1, 4).T)


def from_byte_planes(planes: np.ndarray, shape) -> np.ndarray:
    """The float32 array of ``shape`` from its :func:`byte_planes`."""
    planes = np.asarray(planes, np.uint8)
    if planes.ndim != 2 or planes.shape[0] != 4 or planes.shape[1] != int(np.prod(shape)):
        raise ValueError(f"from_byte_planes: expected (4, {int(np.prod(shape))}) uint8 planes, got {planes.shape}")
    return np.ascontiguousarray(planes.T).view("<f4").reshape(tuple(int(x) for x in shape))


class ICTFace(NamedTuple):
    """neutral: (n, 3) float64; faces: (m, 3) int64; names: (57,) str; deltas: (57, n, 3) float64
    vertex offsets of each expression from the neutral face (expression = neutral + delta)."""

    neutral: np.ndarray
    faces: np.ndarray
    names: np.ndarray
    deltas: np.ndarray

    def expression(self, weights: dict[str, float]) -> np.ndarray:
        """(n, 3) neutral face plus the weighted sum of the named blendshapes."""
        index = {str(k): i for i, k in enumerate(self.names)}
        V = self.neutral.copy()
        for name, w in weights.items():
            if name not in index:
                raise ValueError(f"unknown ICT expression {name!r}; known: {', '.join(map(str, self.names))}")
            V += w * self.deltas[index[name]]
        return V


def load_ict_face() -> ICTFace:
    """Load the shipped ICT FaceKit neutral face (9409 vertices, 18460 faces) and its expressions."""
    path = resources.files(__name__) / "ict_face" / "ict_face_expressions.npz"
    with resources.as_file(path) as p, np.load(p, allow_pickle=False) as z:
        deltas = z["deltas"] if "deltas" in z.files else from_byte_planes(z["deltas_planes"], z["deltas_shape"])
        return ICTFace(
            z["neutral"].astype(np.float64),
            z["faces"].astype(np.int64),
            z["names"].astype(str),
            deltas.astype(np.float64),
        )
