"""Solutions to the exercises of ``03_spectral_aggregation.ipynb``."""
from __future__ import annotations

import numpy as np
import torch

from pandas_nb.mesh import face_areas
from pandas_nb.operators import eigenbasis, icosphere, vertex_to_face
from pandas_nb.spectral import (DESCRIPTOR_NAMES, eigenvalue_groups, global_descriptors, moment_features, remesh_ratio,
                                spectral_coefficients, spectral_descriptor, spectral_gram_descriptor)


def coefficients(A, e_faces, b) -> np.ndarray:
    """Exercise 1: (s, C) ``p_k = (1 / A(T)) sum_j A_j b_j (sqrt(A(T)) e^k_j)``."""
    total = A.sum()
    return np.einsum("j,jk,jc->kc", A, np.sqrt(total) * e_faces, b) / total


def sign_changes(A, e_faces, b, evals, seed: int = 0) -> dict:
    """Exercise 2: largest change of the raw coefficients and of both descriptors when the signs of a
    random subset of eigenvectors flip (the descriptors: exactly 0)."""
    signs = np.random.default_rng(seed).choice([-1.0, 1.0], size=e_faces.shape[1])
    signs[0] = -1.0                                   # at least one flip
    args = torch.as_tensor(b), torch.as_tensor(A)
    p = spectral_coefficients(*args, torch.as_tensor(e_faces))
    q = spectral_coefficients(*args, torch.as_tensor(e_faces * signs))
    g = eigenvalue_groups(evals, 1e-3)
    return {"raw": float((p - q).abs().max()),
            "magnitude": float((spectral_descriptor(p, g) - spectral_descriptor(q, g)).abs().max()),
            "gram": float((spectral_gram_descriptor(p, g) - spectral_gram_descriptor(q, g)).abs().max())}


def degree_two_rotation(seed: int = 1) -> dict:
    """Exercise 3: change of the Gram descriptor when the degree-2 eigenspace of the sphere (modes
    4-8) is rotated, with the default grouping, without groups, and with a tolerance so wide
    (``rtol = 0.9``) that degrees 1 and 2 share a group.

    Grouped: invariant (round-off). No groups: it changes. One group for degrees 1 and 2: still
    invariant to the rotation (any rotation inside a group is), but the descriptor now averages
    over 8 modes of two different frequencies, so it says less about the shape.
    """
    V, F = icosphere(3)
    basis = eigenbasis(V, F, 25)                      # whole eigenspaces, degrees 0-4; use 0-2
    evals = basis.evals[:9]
    b = torch.as_tensor(moment_features(V * [1.0, 1.2, 0.8], F))
    A = torch.as_tensor(face_areas(V, F))
    e = vertex_to_face(F, basis.evecs[:, :9])
    Q = np.linalg.qr(np.random.default_rng(seed).normal(size=(5, 5)))[0]
    e_rot = e.copy()
    e_rot[:, 4:9] = e[:, 4:9] @ Q
    p, p_rot = (spectral_coefficients(b, A, torch.as_tensor(x)) for x in (e, e_rot))
    out = {}
    for name, rtol in (("grouped", 1e-3), ("no groups", 0.0), ("degrees 1 and 2 together", 0.9)):
        g = eigenvalue_groups(evals, rtol)
        out[name] = float((spectral_gram_descriptor(p_rot, g) - spectral_gram_descriptor(p, g)).abs().max())
    return out


def remesh_study(hand_faces=(1000, 1538, 3000), n_coeffs=(4, 8, 16), rtols=(1e-3, 0.15), seed: int = 0) -> dict:
    """Exercise 4: remesh ratio (mean over the 1000- and 3000-face meshings) of both spectral
    descriptors for each number of modes ``s`` and grouping tolerance.

    Fewer modes are more robust (the unstable pairs sit higher in the spectrum) but keep less of
    where features are; a wide tolerance pools close eigenvalues into one group, which removes the
    mixing between them (and the detail that told them apart).
    """
    import data_synth

    meshes = {k: data_synth.make_template("hand", faces=k) for k in hand_faces}
    ref_mesh = meshes[1538]
    poses = data_synth.sample_poses(ref_mesh, 7, np.random.default_rng(seed))
    out = {}
    for s in n_coeffs:
        for rtol in rtols:
            d = {k: global_descriptors(T.pose(poses[0]), T.F, moment_features(T.pose(poses[0]), T.F), n_coeffs=s,
                                       degenerate_rtol=rtol) for k, T in meshes.items()}
            others = [global_descriptors(ref_mesh.pose(q), ref_mesh.F, moment_features(ref_mesh.pose(q), ref_mesh.F),
                                         n_coeffs=s, degenerate_rtol=rtol) for q in poses[1:]]
            for name in DESCRIPTOR_NAMES[:2]:
                r = remesh_ratio(d[1538][name], np.stack([d[k][name] for k in hand_faces if k != 1538]),
                                 np.stack([o[name] for o in others]))
                out[(name, s, rtol)] = float(np.mean(r))
    return out
