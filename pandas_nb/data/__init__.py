"""Real data shipped with the package.

``ict_face/``: the neutral face and 57 expression blendshapes (ARKit-style names) of the ICT FaceKit
face model (USC Institute for Creative Technologies), MIT license, kept beside the data in
``LICENSE-ICT-FaceKit-MIT.txt``.
"""

from __future__ import annotations

from importlib import resources
from typing import NamedTuple

import numpy as np

__all__ = ["ICTFace", "load_ict_face"]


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
        return ICTFace(
            z["neutral"].astype(np.float64),
            z["faces"].astype(np.int64),
            z["names"].astype(str),
            z["deltas"].astype(np.float64),
        )
