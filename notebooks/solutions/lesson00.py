"""Solutions to the exercises of ``00_overview.ipynb``."""
from __future__ import annotations

import numpy as np

import data_synth
from pandas_nb import interpolate
from pandas_nb.masks import mask_from_parts
from pandas_nb.mesh import bounding_box_diagonal
from pandas_nb.metrics import rms_over_diag


def identity_faces(local) -> int:
    """Exercise 1: the faces whose Jacobian is exactly ``I`` at t = 1 under the index mask.

    They are the faces with ``M_j = 0``: their code ``t M_j z`` is exactly zero and the generator is
    ``J_j = I + h(u_j, 0) - h(u_j, 0)``; the interpolator does not even evaluate ``h`` there. Every
    face with ``M_j > 0`` (the finger and the seam) gets another Jacobian.
    """
    _, J = local.frame(1.0, return_jacobians=True)
    return int(np.all(J == np.eye(3), axis=(1, 2)).sum())


def worst_part(X, exact, hand) -> str:
    """Exercise 2: the part with the largest mean distance to the exact partial pose.

    With the shipped model it is a part of the index finger, inside the mask: outside the mask the
    hand does not move, and the exact partial pose does not move there either, so all the error
    is in the finger the model curls (and a little at the knuckle's seam).
    """
    d = np.linalg.norm(np.asarray(X) - np.asarray(exact), axis=1)
    means = {name: d[hand.labels == k].mean() for k, name in enumerate(hand.part_names) if (hand.labels == k).any()}
    return max(means, key=means.get)


def other_mix(model, hand) -> dict:
    """Exercise 3: the thumb of the fist and the fingers of the pinch, against the generator's mix.

    Returns the RMS distance (in % of the source's diagonal) of the PaNDaS mix and of each target
    to the exact mix. The pinch moves only the index finger and the thumb, so this mix differs
    from the source by less than the mix of section 3: the error is smaller in absolute terms, and
    the comparison with the targets says how much of it is mixing rather than reconstruction. The pinch
    alone can be closer than the mix: it is exact on the fingers and wrong only on the thumb, a small
    region, while the mix pays the model's reconstruction error wherever it moves the hand.
    """
    V, F = hand.V, hand.F
    names = ("fist", "pinch")
    poses = {n: data_synth.sequence(hand, n, 2)[1][-1] for n in names}
    params = {n: data_synth.sequence_params(hand, n, 2)[-1] for n in names}
    regions = np.stack([mask_from_parts(F, hand.labels, hand.part_groups[g], hand.part_names) for g in ("thumb", "fingers")])
    mixed = interpolate.mix_poses(model, (V, F), [(poses["fist"], F), (poses["pinch"], F)], regions)
    q = np.where(hand.dof_mask("thumb"), params["fist"], np.where(hand.dof_mask("fingers"), params["pinch"], 0.0))
    exact = hand.pose(q)
    diag = bounding_box_diagonal(V)
    out = {"pandas": 100 * rms_over_diag(mixed, exact, diag=diag)}
    out.update({n: 100 * rms_over_diag(X, exact, diag=diag) for n, X in poses.items()})
    return out
