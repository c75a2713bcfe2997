"""Solutions to the exercises of ``07_pose_mixing_and_statistics.ipynb``."""
from __future__ import annotations

import numpy as np

from pandas_nb import interpolate
from pandas_nb.mesh import bounding_box_diagonal
from pandas_nb.metrics import rms_over_diag


def normalized_mix(model, hand, T_A, T_B, regions, exact) -> dict:
    """Exercise 1: the mix with the paper's 1/k normalisation (k = 2) against the exact mix.

    The masks do not overlap, so each face gets ``z_i / 2``: every region moves half-way towards its
    target (at the code's scale, which is not exactly half the motion), and the error grows a lot.
    The normalisation is meant for masks that overlap: with two full masks it gives the mean code.
    Returns the RMS (% of the diagonal, vertex means matched) without and with the normalisation.
    """
    diag = bounding_box_diagonal(hand.V)
    out = {}
    for norm in (False, True):
        X = interpolate.mix_poses(model, (hand.V, hand.F), [(T_A, hand.F), (T_B, hand.F)], regions, normalize=norm)
        out["normalized" if norm else "sum"] = 100 * rms_over_diag(X, exact, align="centroid", diag=diag)
    return out


def probe_r2(coords, poses, new_coords, new, hand, n: int = 3, name: str = "wrist_flex") -> float:
    """Exercise 2: fit the affine probe ``q ~ W c + b`` on the first ``n`` principal coordinates
    only, apply it to the held-out poses and return ``R^2 = 1 - mean((predicted - true)^2) /
    var(true)`` of one joint angle. The wrist dominates the first directions (d_1 follows
    wrist_flex), so three of them already hold most of it."""
    j = hand.dof_names.index(name)
    W = np.linalg.lstsq(np.column_stack([coords[:, :n], np.ones(len(coords))]), poses, rcond=None)[0]
    predicted = np.column_stack([new_coords[:, :n], np.ones(len(new_coords))]) @ W
    return float(1 - np.mean((predicted[:, j] - new[:, j]) ** 2) / new[:, j].var())


def thumb_direction(coords, poses, hand, name: str = "thumb_cmc_abd", n: int = 8) -> int:
    """Exercise 3: the principal direction (index from 0, among the first ``n``) whose coordinate has
    the largest absolute correlation with the joint angle ``name``. The thumb moves few faces, so
    no single direction need follow it: with the shipped model the correlations are weak and the
    largest ones close, so the answer is only meaningful for the ``coords`` it is computed from."""
    j = hand.dof_names.index(name)
    corr = [abs(np.corrcoef(coords[:, i], poses[:, j])[0, 1]) for i in range(min(n, coords.shape[1]))]
    return int(np.argmax(corr))


def code_space_interpolation(model, hand, q_A, q_B, ts=(0.0, 0.25, 0.5, 0.75, 1.0)) -> dict:
    """Exercise 4: decode ``(1 - t) z_A + t z_B`` on the rest pose and compare with the generator's
    ``pose((1 - t) q_A + t q_B)``: RMS in % of the diagonal, centroids aligned, per t.

    At the ends the difference is the reconstruction error of A and B. Codes are not linear in the
    joint angles, so the two paths differ in between too; with the shipped model that difference is
    no larger than the error at the ends (on the notebook's pair it is largest at t = 1).
    """
    V, F = hand.V, hand.F
    decoder = interpolate.Interpolator(model, (V, F), code=np.zeros(model.config.code_dim))
    z_A, z_B = interpolate.encode(model, (V, F), np.stack([hand.pose(q_A), hand.pose(q_B)]))
    diag = bounding_box_diagonal(V)
    return {float(t): 100 * rms_over_diag(decoder.decode((1 - t) * z_A + t * z_B), hand.pose((1 - t) * q_A + t * q_B),
                                          align="centroid", diag=diag) for t in ts}


def mix_by_hand(model, hand, T_A, T_B, regions, mixed) -> float:
    """Exercise 5: the per-face code ``Z = M^T [z_A; z_B]`` built with numpy and decoded on the source;
    returns the largest vertex distance to ``mix_poses``'s result (round-off: it is the same decode)."""
    V, F = hand.V, hand.F
    codes = interpolate.encode(model, (V, F), np.stack([T_A, T_B]))           # (2, r): z(T_i) - z(S)
    Z = np.asarray(regions, dtype=np.float64).T @ np.asarray(codes, dtype=np.float64)   # (m, r)
    X = interpolate.Interpolator(model, (V, F), code=Z).frame(1.0)
    return float(np.linalg.norm(X - mixed, axis=1).max())
