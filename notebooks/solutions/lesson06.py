"""Solutions to the exercises of ``06_masked_interpolation.ipynb``."""
from __future__ import annotations

import numpy as np

import torch

from pandas_nb import interpolate, masks, metrics
from pandas_nb.baselines import BaselineInterpolator
from pandas_nb.poisson import untouched_vertices


def clock_gap(learned, soft_mask) -> float:
    """Exercise 1: for the face whose mask value is closest to 0.5, the largest difference between
    its Jacobian at t = 1 under the soft mask and its Jacobian in the unmasked interpolation at
    t = M_j.

    Face j's code is ``1 * M_j * z`` in the first case and ``M_j * 1 * z`` in the second: the same
    input to the generator, so the same Jacobian up to float32 round-off (the interpolator runs the
    generator on different batches of faces). The vertices differ: the Poisson solve couples faces.
    """
    j = int(np.argmin(np.abs(soft_mask - 0.5)))
    _, J_soft = learned.frame(1.0, mask=soft_mask, return_jacobians=True)
    _, J_t = learned.frame(float(soft_mask[j]), mask=np.ones(len(soft_mask)), return_jacobians=True)
    return float(np.abs(J_soft[j] - J_t[j]).max())


def _as_is_and_wrist_at_rest(ds, hand, k: int):
    """Partial pose ``k``, its face mask, and its target as it is and with the wrist at rest."""
    item = ds.partials[k]
    i = item["pose_index"]
    calm = hand.pose(np.where(hand.dof_mask("palm"), 0.0, ds.params[i]))
    return item, masks.vertex_to_face_mask(ds.F, item["mask"]), (("as is", ds.V[i]), ("wrist at rest", calm))


def error_without_wrist(model, ds, hand, k: int = 1) -> dict:
    """PaNDaS's masked decode of partial pose ``k`` against the partial pose, with the target as it
    is and with its wrist at rest (% of the diagonal, centroids aligned): section 3's table, which
    exercise 2 repeats for the Jacobian-interpolation oracle.

    With the wrist at rest the target's region has exactly the partial pose's joint angles, so what
    remains is the model's own error (reconstruction of the region, and the seam).
    """
    item, M, targets = _as_is_and_wrist_at_rest(ds, hand, k)
    out = {}
    for name, T in targets:
        X = interpolate.Interpolator(model, (ds.source, ds.F), (T, ds.F), mask=M).frame(1.0)
        out[name] = 100 * metrics.rms_over_diag(X, item["V"], align="centroid")
    return out


def jacobian_without_wrist(ds, hand, k: int = 1) -> dict:
    """Exercise 2: the oracle baseline, Jacobian interpolation under partial pose ``k``'s mask, against
    the partial pose, with the target as it is and with its wrist at rest (% of the diagonal,
    centroids aligned).

    The baseline takes each masked face's Jacobian from the target itself; with the wrist flexed
    those Jacobians carry the wrist's turn, so it pays for the same difference between the full
    target and the partial pose as PaNDaS does (the table of section 3).
    """
    item, M, targets = _as_is_and_wrist_at_rest(ds, hand, k)
    out = {}
    for name, T in targets:
        X = BaselineInterpolator("jacobian_interp", ds.source, T, ds.F, mask=M).frame(1.0)
        out[name] = 100 * metrics.rms_over_diag(X, item["V"], align="centroid")
    return out


def crease_faces(change, edge_faces, band) -> int:
    """Exercise 3: faces that share an edge of the seam band whose crease exceeds half of the band's
    largest one.

    For the binary ball they form one or two rings across the phalanx: the whole turn is taken
    there. For a soft ball the same count is larger and the largest value smaller: the turn is
    spread over the band.
    """
    strong = band & (change > 0.5 * change[band].max())
    return int(len(np.unique(edge_faces[strong])))


def locality_by_radius(learned, d, F, n_vertices: int, radii=(0.1, 0.15, 0.2, 0.25, 0.3)) -> dict:
    """Exercise 4: locality of the t = 1 frame under binary balls of the given radii (in diagonals,
    ``d`` the geodesic distance from the tip in diagonals).

    It does not go to zero for small balls: the vertices just outside the ball belong to faces
    with a zero code, but the Poisson solve moves them so that the surface stays connected, and
    for a small ball these few vertices are a larger share of what moves; translation also counts.
    """
    out = {}
    for r in radii:
        M = masks.vertex_to_face_mask(F, masks.falloff_weights(d, r, 0.0), rule="max")
        X = learned.frame(1.0, mask=M)
        inside = ~untouched_vertices(F, M > 0, n_vertices)
        out[float(r)] = metrics.locality(X, learned.ctx_S.V, inside)
    return out


def masked_decode(learned, mask, t: float) -> np.ndarray:
    """Exercise 5: the masked frame at time ``t``, built from the interpolator's parts.

    Face j gets the code ``t M_j z``; the generator gives ``J_j = I + h(u_j, t M_j z) - h(u_j, 0)``
    (``h.raw`` is ``h`` without the identity and the subtraction), which is exactly ``I`` where the
    code is zero; the Poisson solve of the source turns the Jacobians into vertices, with the
    vertices that no face with a non-zero code touches keeping their source mean (``anchor``).
    """
    h = learned.model.h
    M = torch.as_tensor(np.asarray(mask, dtype=np.float64), dtype=learned.z.dtype)
    with torch.no_grad():
        Z = float(t) * M[:, None] * learned.z[None, :]                  # (m, r) per-face codes
        A = (h.raw(learned.u, Z) - h.reference(learned.u)).numpy().astype(np.float64)   # (m, 9)
    J = np.eye(3) + A.reshape(-1, 3, 3)
    zero = (Z == 0).all(dim=1).numpy()
    J[zero] = np.eye(3)                                                  # exactly I off the mask
    anchor = untouched_vertices(learned.ctx_S.F, ~zero, learned.n_vertices)
    return learned.ctx_S.solver.solve(J, anchor=anchor)
