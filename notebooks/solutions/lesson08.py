"""Solutions to the exercises of ``08_scans_and_remeshed_targets.ipynb``."""
from __future__ import annotations

import numpy as np

import data_synth
from pandas_nb.interpolate import Interpolator
from pandas_nb.metrics import bounding_box_diagonal, chamfer, point_to_surface, sample_surface


def chamfer_by_hand(Va, Fa, Vb, Fb, n: int = 20000, seed: int = 0) -> float:
    """Exercise 1: ``1/2 (mean_p d(p, B) + mean_q d(q, A))`` over area-uniform samples of both surfaces."""
    Pa, Pb = sample_surface(Va, Fa, n, seed), sample_surface(Vb, Fb, n, seed + 1)
    return float(0.5 * (point_to_surface(Pa, Vb, Fb).mean() + point_to_surface(Pb, Va, Fa).mean()))


def procrustes_rotation(P, Q) -> np.ndarray:
    """Exercise 2: the rotation ``R`` minimising ``sum ||R (p - p_mean) - (q - q_mean)||^2`` (Kabsch).

    ICP iterates because it does not know the correspondences: each step guesses them (closest
    points), and this closed form is only right once the guesses are.
    """
    P, Q = np.asarray(P, dtype=np.float64), np.asarray(Q, dtype=np.float64)
    H = (Q - Q.mean(0)).T @ (P - P.mean(0))
    U, _, Vt = np.linalg.svd(H)
    return U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt


def _decode_cd(model, S, F, X, target) -> float:
    D = Interpolator(model, (S, F), target, align=False).frame(1.0)
    return chamfer(D - D.mean(0) + X.mean(0), F, X, F) / bounding_box_diagonal(X)


def cloud_density(model, S, F, X, P, fractions=(1, 2, 4, 8, 16), seed: int = 0) -> dict:
    """Exercise 3: decode's Chamfer distance (fraction of the diagonal) per number of cloud points,
    for random subsets of the points ``P`` holding ``1 / fraction`` of them.

    The decode degrades slowly while the cloud is dense, then fast: with 10 neighbours per point
    (the robust Laplacian's) a sparse cloud's neighbourhoods reach across from one finger to the
    next, which changes the low eigenvectors that the spectral code is taken in.
    """
    rng = np.random.default_rng(seed)
    out = {}
    for k in fractions:
        pick = np.sort(rng.choice(len(P), len(P) // k, replace=False))
        out[len(pick)] = _decode_cd(model, S, F, X, (P[pick], None))
    return out


def noise_and_holes(model, template, params, S, F, X, noises=(0.0, 0.002, 0.005, 0.01), holes=(0, 4),
                    seed: int = 0) -> dict:
    """Exercise 4: decode's Chamfer distance of scans (no misalignment) per noise level (with
    holes = 2, the dataset's) and per number of holes (noise 0.002); keys ``("noise", x)`` and
    ``("holes", k)``."""
    out = {}
    for x in noises:
        sc = data_synth.scan(template, params, seed, noise=x, max_angle=0.0, max_shift=0.0)
        out[("noise", x)] = _decode_cd(model, S, F, X, (sc.V, sc.F))
    for k in holes:
        sc = data_synth.scan(template, params, seed, holes=k, max_angle=0.0, max_shift=0.0)
        out[("holes", k)] = _decode_cd(model, S, F, X, (sc.V, sc.F))
    return out
