"""Kinematic chains, forward kinematics and dual-quaternion skinning.

A skeleton has ``J`` joints; joint ``j`` has a parent (``-1`` for the root), a rest position
``p_j (3,)`` and a rest frame ``R_j (3,3)`` whose columns are its local axes (x: along the bone,
y: flexion axis, z: abduction axis). Each joint owns one part (the bone from ``p_j`` to its tip).
A pose gives every joint a local rotation ``A_j = R_j Rz(abd) Ry(flex) Rx(twist) R_j^T`` about
``p_j``; the rest-to-posed rigid map of part ``j`` is ``G_j = G_parent(j) o (x -> p_j + A_j (x - p_j))``.

Vertices are moved by dual-quaternion skinning (Kavan et al. 2007): the rigid maps ``G_j`` are
converted to unit dual quaternions, blended with the skinning weights (signs aligned with the
vertex's dominant part), normalised and applied. Unlike linear blend skinning, the blend of rigid
maps is rigid, so joints bend without the "candy-wrapper" volume collapse. A vertex whose weights
are zero on every moved part is left exactly in place (the blend of identities is the identity).
"""

from __future__ import annotations

import numpy as np


def rodrigues(axis, angle):
    """(B, J, 3, 3) rotations about unit axes ``axis (J, 3)`` by ``angle (B, J)``:
    ``I + sin(a) K + (1 - cos(a)) K^2`` with ``K`` the cross-product matrix of the axis."""
    K = np.zeros(axis.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -axis[..., 2], axis[..., 1], -axis[..., 0]
    K = K - np.swapaxes(K, -1, -2)
    s = np.sin(angle)[..., None, None]
    c = (1 - np.cos(angle))[..., None, None]
    return np.eye(3) + s * K[None] + c * (K @ K)[None]


def frame_from(direction, palmar):
    """(3, 3) right-handed frame with columns x = ``direction``, y = x cross p, z = -p.

    ``p`` is ``palmar`` made orthogonal to x: the side toward which the joint flexes, so that a
    positive rotation about y moves x toward p.
    """
    x = np.asarray(direction, float)
    x = x / np.linalg.norm(x)
    p = np.asarray(palmar, float)
    p = p - (p @ x) * x
    p = p / np.linalg.norm(p)
    y = np.cross(x, p)
    return np.stack([x, y, -p], 1)


def descendants(parents, parts):
    """Sorted indices of ``parts`` (indices) and all their descendants in the tree ``parents``
    (parents come before children).

    >>> descendants([-1, 0, 1, 0], [1])
    [1, 2]
    """
    sel = {int(j) for j in parts}
    for j in range(len(parents)):
        if int(parents[j]) in sel:
            sel.add(j)
    return sorted(sel)


def forward_kinematics(parents, positions, frames, angles):
    """Rest-to-posed rigid maps of every joint.

    Args:
        parents: (J,) int, parent index or -1; parents come before children.
        positions: (J, 3) rest joint positions.
        frames: (J, 3, 3) rest joint frames.
        angles: (B, J, 3) local angles (twist about x, flexion about y, abduction about z).

    Returns:
        R (B, J, 3, 3), t (B, J, 3): posed x = R x_rest + t for a point rigidly attached to joint j.
    """
    angles = np.asarray(angles, float)
    B, J = angles.shape[:2]
    # R_j Rz Ry Rx R_j^T = product of rotations about the world axes R_j[:, k]; built with
    # Rodrigues' formula so that zero angles give exactly the identity (rest stays exact)
    A = np.ones((B, J, 1, 1)) * np.eye(3)
    for k in (2, 1, 0):
        A = A @ rodrigues(frames[:, :, k], angles[..., k])
    R = np.zeros((B, J, 3, 3))
    t = np.zeros((B, J, 3))
    for j in range(J):
        # local map: x -> A x + (p - A p)
        tl = positions[j] - np.einsum("bik,k->bi", A[:, j], positions[j])
        pa = parents[j]
        if pa < 0:
            R[:, j] = A[:, j]
            t[:, j] = tl
        else:
            R[:, j] = R[:, pa] @ A[:, j]
            t[:, j] = np.einsum("bik,bk->bi", R[:, pa], tl) + t[:, pa]
    return R, t


def rotation_to_quaternion(R):
    """(..., 4) unit quaternions (w, x, y, z) of rotation matrices ``R (..., 3, 3)`` (Shepperd's method)."""
    R = np.asarray(R, float)
    shp = R.shape[:-2]
    R = R.reshape(-1, 3, 3)
    q = np.empty((len(R), 4))
    tr = np.trace(R, axis1=1, axis2=2)
    diag = np.stack([R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]], 1)
    case = np.where(tr > diag.max(1), 3, diag.argmax(1))
    for k in range(4):
        m = case == k
        if not m.any():
            continue
        Rm = R[m]
        if k == 3:
            s = 2 * np.sqrt(1 + tr[m])
            q[m] = np.stack([s / 4, (Rm[:, 2, 1] - Rm[:, 1, 2]) / s, (Rm[:, 0, 2] - Rm[:, 2, 0]) / s, (Rm[:, 1, 0] - Rm[:, 0, 1]) / s], 1)
        else:
            i, j, l = k, (k + 1) % 3, (k + 2) % 3
            s = 2 * np.sqrt(1 + Rm[:, i, i] - Rm[:, j, j] - Rm[:, l, l])
            qq = np.empty((m.sum(), 4))
            qq[:, 0] = (Rm[:, l, j] - Rm[:, j, l]) / s
            qq[:, 1 + i] = s / 4
            qq[:, 1 + j] = (Rm[:, j, i] + Rm[:, i, j]) / s
            qq[:, 1 + l] = (Rm[:, l, i] + Rm[:, i, l]) / s
            q[m] = qq
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    return q.reshape(shp + (4,))


def _qmul(a, b):
    w1, x1, y1, z1 = np.moveaxis(a, -1, 0)
    w2, x2, y2, z2 = np.moveaxis(b, -1, 0)
    return np.stack([
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    ], -1)


def dual_quaternion_skinning(V, W, R, t):
    """Dual-quaternion skinning of rest vertices.

    Args:
        V: (n, 3) rest positions.
        W: (n, J) non-negative skinning weights, rows summing to 1.
        R: (B, J, 3, 3) and t: (B, J, 3) rigid maps from :func:`forward_kinematics`.

    Returns:
        (B, n, 3) float64 posed positions.
    """
    q0 = rotation_to_quaternion(R)  # (B,J,4)
    tq = np.concatenate([np.zeros(t.shape[:-1] + (1,)), t], -1)
    qe = 0.5 * _qmul(tq, q0)
    dom = W.argmax(1)  # (n,)
    # align every joint's sign with the vertex's dominant joint
    sign = np.sign(np.einsum("bjk,bnk->bnj", q0, q0[:, dom]))  # (B,n,J)
    sign[sign == 0] = 1.0
    Ws = W[None] * sign
    b0 = np.einsum("bnj,bjk->bnk", Ws, q0)
    be = np.einsum("bnj,bjk->bnk", Ws, qe)
    nrm = np.linalg.norm(b0, axis=-1, keepdims=True)
    b0 = b0 / nrm
    be = be / nrm
    w, v = b0[..., :1], b0[..., 1:]
    we, ve = be[..., :1], be[..., 1:]
    X = V[None]
    # rotate: x + 2 v x (v x x + w x)
    Xr = X + 2 * np.cross(v, np.cross(v, X) + w * X)
    trans = 2 * (w * ve - we * v + np.cross(v, ve))
    return Xr + trans


def wendland(t):
    """Wendland C2 kernel ``(1 - t)^4 (4 t + 1)`` on ``[0, 1]``, 0 beyond: 1 at 0, smooth, compact."""
    t = np.clip(np.asarray(t, float), 0.0, 1.0)
    return (1 - t) ** 4 * (4 * t + 1)


def distance_weights(D, h):
    """Smooth, compactly supported skinning weights from per-part distances.

    ``w_j = phi((d_j - min_k d_k) / h) / sum_k phi(...)`` with the Wendland kernel ``phi``: the
    nearest part gets the largest weight, parts farther than ``h`` beyond it get exactly 0, and the
    weights vary continuously across joints (both sides are within ``h`` there).

    Args:
        D: (n, J) signed distances from every vertex to every part's primitive.
        h: blend width.

    Returns:
        (n, J) float64 weights, rows sum to 1.
    """
    T = (D - D.min(1, keepdims=True)) / h
    W = wendland(T)
    return W / W.sum(1, keepdims=True)
