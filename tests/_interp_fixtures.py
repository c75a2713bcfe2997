"""Fixtures shared by the inference tests: a tiny random PaNDaS whose outputs are not trivial."""

import numpy as np
import torch

from pandas_nb.nn.model import PaNDaS, PaNDaSConfig
from pandas_nb.operators import icosphere


def random_model(seed: int = 0, std: float = 1.0) -> PaNDaS:
    """A tiny PaNDaS in eval mode; the generator's zero-initialised last layer is re-drawn so that
    non-zero codes give Jacobians away from the identity."""
    torch.manual_seed(seed)
    model = PaNDaS(PaNDaSConfig.preset("tiny"))
    with torch.no_grad():
        model.h.out.weight.normal_(0.0, std)
    return model.eval()


def sphere(level: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Unit icosphere: level 2 has 162 vertices and 320 faces."""
    return icosphere(level)


def deform(V: np.ndarray, kind: int = 0) -> np.ndarray:
    """A smooth, clearly non-rigid deformation of ``V (n, 3)``."""
    if kind == 0:
        return V * np.array([1.3, 1.0, 0.7]) + 0.2 * V[:, [1]] ** 2 * np.array([1.0, 0.0, 0.0])
    return V + 0.3 * np.sin(2.0 * V[:, [2]]) * np.array([0.0, 1.0, 0.0])
