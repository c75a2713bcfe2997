"""Solutions to the exercises of ``10_real_faces.ipynb``."""
from __future__ import annotations

import numpy as np

from pandas_nb.interpolate import Interpolator
from pandas_nb.masks import vertex_to_face_mask
from pandas_nb.mesh import bounding_box_diagonal


def side_mask(dL, dR, tol: float = 1e-3) -> np.ndarray:
    """Exercise 1: ``a / (a + b)`` where ``a + b > tol max(a + b)``, else 0."""
    a, b = np.linalg.norm(dL, axis=1), np.linalg.norm(dR, axis=1)
    t = a + b
    inside = t > tol * t.max()
    return np.where(inside, a / np.where(inside, t, 1.0), 0.0)


def outside_displacement(X, S, F, mask) -> float:
    """Exercise 2: mean ``|X_i - S_i| / diag`` over the vertices that no face with ``mask > 0`` contains."""
    touched = np.zeros(len(S), dtype=bool)
    touched[np.asarray(F)[np.asarray(mask) > 0].ravel()] = True
    return float((np.linalg.norm(X - S, axis=1) / bounding_box_diagonal(S))[~touched].mean())


def _rms(P, Q, diag) -> float:
    return float(np.sqrt(((P - Q) ** 2).sum(1).mean()) / diag)


def midline_cut(model, ctx, S, F, dL, dR) -> dict:
    """Exercise 3: the smile's vertex blend and masked decode under a hard cut ``x > 0`` (not made from
    the blendshapes), against the true left-only smile (RMS / diagonal); and, for comparison, the
    vertex blend with the side mask.

    The cut puts weight 1 on the part of the right half's motion that crosses the midline and 0 on
    the part of the left half's that does, so the vertex blend is no longer exact; the masked
    decode pays for the same cut, plus its own reconstruction error.
    """
    from data_synth.ict import side_masks

    diag = bounding_box_diagonal(S)
    truth, T = S + dL, S + dL + dR
    cut = (S[:, 0] > 0).astype(float)
    if _rms(S + cut[:, None] * (T - S), truth, diag) > _rms(S + (1 - cut)[:, None] * (T - S), truth, diag):
        cut = 1 - cut                                  # the face's left is at negative x
    ip = Interpolator(model, ctx, (T, F))
    return {"vertex blend, cut": _rms(S + cut[:, None] * (T - S), truth, diag),
            "masked decode, cut": _rms(ip.frame(1.0, mask=vertex_to_face_mask(F, cut)), truth, diag),
            "vertex blend, side mask": _rms(S + side_masks(dL, dR)[0][:, None] * (T - S), truth, diag)}


def error_over_motion(model, ctx, face, targets=None) -> dict:
    """Exercise 4: ``RMS(decode - target) / RMS(target - neutral)`` for symmetric targets decoded
    without a mask (1: no better than the neutral face)."""
    targets = targets or {"browInnerUp": {"browInnerUp_L": 1.0, "browInnerUp_R": 1.0}, "jawOpen": {"jawOpen": 1.0},
                          "mouthSmile": {"mouthSmile_L": 1.0, "mouthSmile_R": 1.0}}
    S, F = face.neutral, face.faces
    diag = bounding_box_diagonal(S)
    out = {}
    for name, w in targets.items():
        T = face.expression(w)
        X = Interpolator(model, ctx, (T, F)).frame(1.0)
        X = X - X.mean(0) + T.mean(0)                  # each pose's vertex mean given, as in the score sheet
        out[name] = _rms(X, T, diag) / _rms(S, T, diag)
    return out
