"""Solutions to the exercises of ``06_masked_interpolation.ipynb``."""
from __future__ import annotations

import numpy as np

from pandas_nb import interpolate, masks, metrics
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


def error_without_wrist(model, ds, hand, k: int = 1) -> dict:
    """Exercise 2: the masked decode of partial pose ``k`` against the partial pose, with the target
    as it is and with its wrist at rest (% of the diagonal, centroids aligned).

    With the wrist at rest the target's region has exactly the partial pose's joint angles, so what
    remains is the model's own error (reconstruction of the region, and the seam).
    """
    item = ds.partials[k]
    i = item["pose_index"]
    M = masks.vertex_to_face_mask(ds.F, item["mask"])
    calm = hand.pose(np.where(hand.dof_mask("palm"), 0.0, ds.params[i]))
    out = {}
    for name, T in (("as is", ds.V[i]), ("wrist at rest", calm)):
        X = interpolate.Interpolator(model, (ds.source, ds.F), (T, ds.F), mask=M).frame(1.0)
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
