"""Pose-dependent soft tissue and staggered joint timing: what keeps the ground truth from being
exact for any baseline.

**Soft tissue.** A rigidly skinned part moves as a rigid body, so its Jacobians are rotations and
polar Jacobian interpolation between two poses reproduces every in-between pose. Real flesh does
not: it bulges on the inside of a bent joint and thins on the outside. :func:`soft_tissue_fields`
builds, for every rotation dof that bends a joint (flexion or abduction), two corrective fields on
the rest shape, one for each sign of the angle, in the manner of SMPL's pose blend shapes: a rotation
``a`` adds ``(1 - cos a)`` times the field of its sign before skinning. Around the joint's pivot
``p_j`` (within twice the limb's radius ``rho_j`` there along the bone and 2.5 ``rho_j`` from its
axis, with Wendland fall-offs) a vertex moves along its rest normal ``n`` by

    ``rho_j * (inner * max(s, 0) - outer * max(-s, 0))``,  ``s = n . d``,

where ``d`` is the side toward which the angle's sign bends the bone (flexion: the palmar side,
abduction: the side the bone turns to). The field is further weighted by ``min(1, 2 w)``, with ``w``
the vertex's skinning weight on the bent part and its descendants, so it lies on the child's side of
the crease and a vertex that a partial pose leaves at rest (zero weight there) is never moved by it.
At a 90 degree bend the inner bulge is at most ``inner * rho_j`` (0.15: 7.5% of the limb's width;
``1 - cos a`` grows past 1 beyond 90 degrees, and the fields of a joint's flexion and abduction add).
Twist dofs, and the dofs of the root part, get no field.

**Staggered timing.** :func:`staggered` maps the time ``u`` in a motion segment to the progress of
each moving dof: the segment's most proximal moving joints move over ``[0, 1 - stagger]`` and the
most distal ones over ``[stagger, 1]`` (linearly in between by depth), so a fist closes its
knuckles first and its fingertips last, and the path between the keyframes is not a straight line in
joint-angle space. Keyframes stay exact.

The per-family amplitudes are :data:`SOFT_TISSUE`; the face family has none (its deformers are
displacement fields, see ``docs/data_synth.md``).
"""

from __future__ import annotations

import numpy as np

from .skinning import descendants, wendland

__all__ = ["SOFT_TISSUE", "soft_tissue_fields", "staggered"]

#: family -> (inner bulge, outer thinning, stagger); a family not listed is rigid
SOFT_TISSUE = {"hand": (0.15, 0.05, 0.4), "body": (0.15, 0.05, 0.4)}


def limb_radius(V, weights, parents, joints, j):
    """Radius of the limb at joint ``j``: the median distance to the pivot ``joints[j]`` of the
    vertices blended between part ``j`` and its parent (weight on ``j`` in (0.2, 0.8)); without
    such vertices, the median distance of the 16 nearest vertices."""
    d = np.linalg.norm(V - joints[j], axis=1)
    w = weights[:, j]
    band = (w > 0.2) & (w < 0.8)
    if parents[j] >= 0:
        band &= weights[:, parents[j]] > 0.05
    rho = float(np.median(d[band])) if band.sum() >= 8 else float(np.median(np.sort(d)[:16]))
    if not rho > 0:
        raise ValueError(f"joint {j}: the limb radius at its pivot is {rho}; is the pivot on the surface?")
    return rho


def soft_tissue_fields(V, N, weights, parents, joints, frames, dofs, inner, outer):
    """(2, P, n, 3) corrective fields (positive angle, negative angle) of every dof.

    Args:
        V, N: (n, 3) rest vertices and unit vertex normals. weights: (n, J) skinning weights.
        parents, joints, frames: the skeleton (see :mod:`data_synth.skinning`).
        dofs: the template's :class:`~data_synth.template.Dof` list.
        inner, outer: bulge on the inside of the bend and thinning on the outside, in limb radii.

    Returns:
        float64 array; rows of twist, displacement and root dofs are zero.
    """
    V = np.asarray(V, float)
    out = np.zeros((2, len(dofs)) + V.shape)
    for k, d in enumerate(dofs):
        if d.kind != "rot" or d.axis == 0 or parents[d.part] < 0:
            continue
        j = d.part
        rho = limb_radius(V, weights, parents, joints, j)
        rel = V - joints[j]
        along = rel @ frames[j][:, 0]
        radial = np.linalg.norm(rel - along[:, None] * frames[j][:, 0], axis=1)
        # within 2 rho of the pivot along the bone, and around the limb only (1 up to 1.5 rho from
        # its axis, 0 beyond 2.5 rho): not the other fingers that also descend from the bent part
        near = wendland(np.abs(along) / (2.0 * rho)) * wendland(np.maximum(radial - 1.5 * rho, 0.0) / rho)
        moved = np.minimum(1.0, 2.0 * weights[:, descendants(parents, [j])].sum(1))
        # the side a positive angle bends toward: flexion (about y) turns x toward -z, abduction
        # (about z) turns x toward +y (frames' columns: x bone, y flexion axis, z abduction axis)
        side = -frames[j][:, 2] if d.axis == 1 else frames[j][:, 1]
        for sgn, row in ((1.0, 0), (-1.0, 1)):
            s = sgn * (N @ side)
            amount = rho * near * moved * (inner * np.maximum(s, 0.0) - outer * np.maximum(-s, 0.0))
            out[row, k] = amount[:, None] * N
    return out


def staggered(u, depths, moving, stagger):
    """(P,) progress in [0, 1] of every dof at time ``u`` in [0, 1] of a motion segment.

    Args:
        u: float. depths: (P,) tree depth of each dof's part. moving: (P,) bool, the dofs that change
        in the segment. stagger: in [0, 1).

    The moving dofs of the smallest depth go from 0 to 1 over ``[0, 1 - stagger]``, those of the
    largest over ``[stagger, 1]``, the others in between by depth; with one depth, or ``stagger = 0``,
    every dof's progress is ``u``.
    """
    depths = np.asarray(depths, float)
    moving = np.asarray(moving, bool)
    if not 0.0 <= stagger < 1.0:
        raise ValueError(f"stagger must be in [0, 1), got {stagger}")
    if stagger == 0.0 or not moving.any():
        return np.full(len(depths), float(u))
    lo, hi = depths[moving].min(), depths[moving].max()
    if hi == lo:
        return np.full(len(depths), float(u))
    start = stagger * np.clip((depths - lo) / (hi - lo), 0.0, 1.0)
    return np.clip((u - start) / (1.0 - stagger), 0.0, 1.0)
