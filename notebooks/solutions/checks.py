"""Self-checks for the exercise cells of the course notebooks.

Each check is called as ``checks.<name>(answer, *context)`` and prints one line: ``exercise N:
not done yet`` when the answer is ``None``, else ``correct`` or ``not yet`` with what was compared.
The comparison itself is ``checks.<name>.grade(answer, *context) -> (ok, detail)``, which the test
suite runs on the shipped solutions.
"""
from __future__ import annotations

import functools

import numpy as np
import scipy.sparse as sp

from pandas_nb.mesh import face_areas
from pandas_nb.operators import cotan_laplacian as _cotan_laplacian
from pandas_nb.operators import eigenbasis, mass_matrix


def exercise(number: int, what: str):
    """Turn ``grade(answer, *context) -> (ok, detail)`` into a printing check for exercise ``number``."""

    def wrap(grade):
        @functools.wraps(grade)
        def check(answer, *context):
            if answer is None:
                print(f"exercise {number}: not done yet ({what})")
                return
            ok, detail = grade(answer, *context)
            print(f"exercise {number}: {'correct' if ok else 'not yet'}: {detail}")

        check.grade = grade
        return check

    return wrap


def _dense(A):
    return A.toarray() if sp.issparse(A) else np.asarray(A, dtype=np.float64)


def _round_off(answer, tol: float, right: str, hint: str):
    """The grade of an answer that is a distance and should be round-off: below ``tol`` it is right
    (``right`` says why), above it the ``hint`` follows "is too large"."""
    got = float(answer)
    if not np.isfinite(got) or got < 0:
        return False, f"{got} is not a distance"
    if got < tol:
        return True, f"{got:.1e}: {right}"
    return False, f"{got:.2e} is too large{hint}"


# ------------------------------------------------------------------ 01 meshes and operators


@exercise(1, "put your cotangent Laplacian in my_L")
def cotan_laplacian(my_L, V, F):
    ref = _cotan_laplacian(V, F).toarray()
    got = _dense(my_L)
    if got.shape != ref.shape:
        return False, f"shape {got.shape}, expected {ref.shape}"
    err = np.abs(got - ref).max()
    if err < 1e-9 * np.abs(ref).max():
        return True, f"max |my_L - L| = {err:.1e}"
    if np.abs(got + ref).max() < 1e-9 * np.abs(ref).max():
        return False, "you have -L: this package's L is positive semi-definite (positive diagonal)"
    return False, f"max |my_L - L| = {err:.2e}; check the factor 1/2 and which angle belongs to which edge"


@exercise(2, "put your barycentric vertex areas in my_mass")
def barycentric_mass(my_mass, V, F):
    ref = mass_matrix(V, F, kind="barycentric").diagonal()
    got = np.asarray(my_mass, dtype=np.float64).ravel()
    if got.shape != ref.shape:
        return False, f"shape {got.shape}, expected {ref.shape} (one area per vertex)"
    err = np.abs(got - ref).max() / ref.max()
    if err < 1e-9:
        return True, f"relative error {err:.1e}; total {got.sum():.6f} = surface area {face_areas(V, F).sum():.6f}"
    return False, f"relative error {err:.2e}; each face gives a third of its area to each of its corners"


@exercise(3, "put the ratio of eigenvalues of 2 V and V in my_factor")
def eigenvalue_factor(my_factor):
    from pandas_nb.operators import icosphere

    V, F = icosphere(2)
    ref = eigenbasis(2 * V, F, 2, cache_dir=False).evals[1] / eigenbasis(V, F, 2, cache_dir=False).evals[1]
    got = float(my_factor)
    if abs(got - ref) < 1e-6:
        return True, f"{got:.6f}: lengths times s divide eigenvalues by s^2 (cotangents do not change, areas grow by s^2)"
    return False, f"{got:.6f} is not it; think about what scaling does to cotangents (angles) and to areas"


# ------------------------------------------------------------------ 02 Jacobian-Poisson


@exercise(1, "define my_poisson_solve(V, F, J) -> (n, 3)")
def poisson_solve(my_poisson_solve, V, F):
    from pandas_nb.poisson import PoissonSolver

    solver = PoissonSolver(V, F)
    rng = np.random.default_rng(7)
    J = np.eye(3) + 0.2 * rng.normal(size=(len(F), 3, 3))      # a field that is no map's gradient
    ref = solver.solve(J)
    got = np.asarray(my_poisson_solve(V, F, J), dtype=np.float64)
    if got.shape != ref.shape:
        return False, f"returned shape {got.shape}, expected {ref.shape}"
    err = np.abs((got - got.mean(0)) - (ref - ref.mean(0))).max() / np.abs(ref).max()
    if err < 1e-8:
        return True, f"same vertices as PoissonSolver up to translation (relative error {err:.1e})"
    return False, (f"relative error {err:.2e} after centring; check the stacking Jst[d * m + j, i] = J[j, i, d] "
                   "and that the areas weight the three gradient blocks")


@exercise(2, "put the (m,) area ratios in my_area_ratio")
def area_ratio(my_area_ratio, V, F, X):
    ref = face_areas(X, F) / face_areas(V, F)
    got = np.asarray(my_area_ratio, dtype=np.float64).ravel()
    if got.shape != ref.shape:
        return False, f"shape {got.shape}, expected {ref.shape} (one ratio per face)"
    err = np.abs(got - ref).max()
    if err < 1e-9:
        return True, f"max error {err:.1e}: the Jacobian carries each face's area change"
    return False, f"max error {err:.2e}; use two edges of the *source* face and map both by J"


@exercise(3, "put the ratio of RMS distances to the axis in my_shrink")
def blend_shrink(my_shrink):
    got = float(my_shrink)
    ref = np.cos(np.radians(60.0))
    if abs(got - ref) < 1e-9:
        return True, f"{got:.6f} = cos(120 deg / 2): every point's distance to the axis shrinks by cos(theta / 2)"
    return False, f"{got:.6f}; measure the distance to the z axis (x and y only), not to the centroid"


# ------------------------------------------------------------------ 03 spectral aggregation


@exercise(1, "put your (s, C) coefficients in my_p")
def spectral_coefficients(my_p, X, F, b, s):
    import torch

    from pandas_nb.operators import vertex_to_face
    from pandas_nb.spectral import spectral_coefficients as coefficients

    e = vertex_to_face(F, eigenbasis(X, F, s).evecs)
    ref = coefficients(torch.as_tensor(b), torch.as_tensor(face_areas(X, F)), torch.as_tensor(e)).numpy()
    got = np.asarray(my_p, dtype=np.float64)
    if got.shape != ref.shape:
        return False, f"shape {got.shape}, expected {ref.shape} (modes x channels)"
    err = np.abs(got - ref).max() / np.abs(ref).max()
    if err < 1e-9:
        return True, f"relative error {err:.1e}"
    ratio = np.abs(got).max() / np.abs(ref).max()
    hint = " (off by a constant factor: the sqrt(A(T)) normalisation?)" if np.allclose(got / ratio, ref, atol=1e-9 * np.abs(ref).max()) else ""
    return False, f"relative error {err:.2e}{hint}"


@exercise(2, 'put {"raw": ..., "magnitude": ..., "gram": ...} in my_changes')
def sign_invariance(my_changes):
    missing = {"raw", "magnitude", "gram"} - set(my_changes)
    if missing:
        return False, f"missing keys {sorted(missing)}"
    raw, mag, gram = (float(my_changes[k]) for k in ("raw", "magnitude", "gram"))
    if raw < 1e-6:
        return False, f"the raw coefficients changed by {raw:.1e}: did you flip any sign (or compare with the flipped basis)?"
    if mag > 1e-12 or gram > 1e-12:
        return False, f"magnitude {mag:.1e}, Gram {gram:.1e}: both should be exactly 0 (same eigenvalue groups for both?)"
    return True, f"raw coefficients move by {raw:.3f}, both descriptors by exactly 0"


# ------------------------------------------------------------------ 04 DiffusionNet features


@exercise(1, "put your (n,) backward-Euler heat in my_u")
def backward_euler(my_u, V, F, spike, t):
    import scipy.sparse.linalg as sla

    M = mass_matrix(V, F)
    f = np.zeros(len(V))
    f[spike] = 1.0 / M.diagonal()[spike]
    ref = sla.spsolve((M + t * _cotan_laplacian(V, F)).tocsc(), M @ f)
    got = np.asarray(my_u, dtype=np.float64).ravel()
    if got.shape != ref.shape:
        return False, f"shape {got.shape}, expected {ref.shape}"
    err = np.abs(got - ref).max() / np.abs(ref).max()
    if err < 1e-8:
        return True, f"relative error {err:.1e}; total heat {M.diagonal() @ got:.4f}"
    return False, f"relative error {err:.2e}; the spike is f_i = 1 / M_ii at one vertex, the system (M + t L) u = M f"


@exercise(2, "put the (n,) diffused channel in my_diffused")
def diffused_channel(my_diffused, model, ctx, c):
    import torch

    block = model.g.blocks[0]
    with torch.no_grad():
        h = model.g.first(ctx.x_in)
        ref = block.diffusion(h, ctx.ops.mass, ctx.ops.evals, ctx.ops.evecs)[:, c].double().numpy()
    got = np.asarray(my_diffused, dtype=np.float64).ravel()
    if got.shape != ref.shape:
        return False, f"shape {got.shape}, expected {ref.shape}"
    err = np.abs(got - ref).max() / np.abs(ref).max()
    if err < 1e-4:                       # the model computes in float32
        return True, f"relative error {err:.1e} (float32 round-off)"
    return False, f"relative error {err:.2e}; use t = max(learned time, 1e-8) and the mass-weighted projection"


# ------------------------------------------------------------------ A1 widgets tour


@exercise(1, "put the (m,) per-face mask of the thumb parts in my_thumb_mask")
def thumb_mask(my_thumb_mask, hand):
    from pandas_nb.masks import mask_from_parts

    ref = mask_from_parts(hand.F, hand.labels, hand.part_groups["thumb"], hand.part_names)
    got = np.asarray(my_thumb_mask, dtype=np.float64).ravel()
    if got.shape != ref.shape:
        return False, f"shape {got.shape}, expected {ref.shape} (one value per face, not per vertex)"
    err = np.abs(got - ref).max()
    if err < 1e-9:
        return True, f"{int((ref > 0).sum())} faces touched, mean value {ref.mean():.3f}"
    return False, f"max difference {err:.3f}; the thumb is the parts {hand.part_groups['thumb']}"


@exercise(2, "put the RMS gap (% of the diagonal, centroids aligned) in my_fist_gap")
def fist_gap(my_fist_gap, mix, learned, hand):
    from .appendix_a1 import fist_gap as solution

    ref = solution(mix, learned, hand)
    got = float(my_fist_gap)
    if abs(got - ref["gap"]) < 1e-3 * ref["gap"]:
        return True, f"{got:.2f}% of the diagonal: the fingers' masks do not cover the palm"
    if abs(got - ref["unaligned"]) < 1e-3 * ref["unaligned"]:
        return False, (f"{got:.2f}% includes the translation: the whole-shape decode keeps the mean of all vertices, "
                       "the mix the mean of the untouched ones; use align='centroid'")
    if abs(got - ref["gap"] / 100) < 1e-3 * ref["gap"] / 100:
        return False, f"{got:.4f} looks like a fraction; give it in % of the diagonal"
    return False, "not it: RMS between the two decodes with align='centroid', in % of the source's diagonal"


@exercise(3, "put the (r,) code at +1.5 sigma along direction 1 in my_code")
def code_along(my_code, stats):
    ref = stats.mean + 1.5 * stats.stddevs[0] * stats.directions[0]
    got = np.asarray(my_code, dtype=np.float64).ravel()
    if got.shape != ref.shape:
        return False, f"shape {got.shape}, expected {ref.shape}"
    err = np.abs(got - ref).max() / np.abs(ref).max()
    if err < 1e-9:
        return True, f"relative error {err:.1e}: stats.along(0, [1.5])[0] gives the same"
    if np.abs(got - (stats.mean + 1.5 * stats.directions[0])).max() < 1e-9 * np.abs(ref).max():
        return False, "the slider counts standard deviations: multiply the direction by 1.5 sigma_1"
    return False, f"relative error {err:.2e}; the code is mean + s sigma_1 d_1"


# ------------------------------------------------------------------ 00 overview


@exercise(1, "put the number of faces with J exactly the identity in my_identity_faces")
def identity_faces(my_identity_faces, local):
    _, J = local.frame(1.0, return_jacobians=True)
    ref = int(np.all(J == np.eye(3), axis=(1, 2)).sum())
    zero = int((local.mask == 0).sum())
    got = int(my_identity_faces)
    if got == ref:
        return True, f"{ref} faces: exactly those with M_j = 0 ({zero} of them), whose code is zero"
    if got == len(local.mask) - ref:
        return False, f"{got} is the number of faces that are *not* the identity"
    return False, f"{got} is not it; compare J with np.eye(3) exactly (==), face by face, and count the faces where all 9 entries agree"


@exercise(2, "put the name of the part farthest from the exact partial pose in my_worst_part")
def worst_part(my_worst_part, X, exact, hand):
    d = np.linalg.norm(np.asarray(X) - np.asarray(exact), axis=1)
    means = {name: d[hand.labels == k].mean() for k, name in enumerate(hand.part_names) if (hand.labels == k).any()}
    ref = max(means, key=means.get)
    if my_worst_part == ref:
        return True, f"{ref}: mean distance {100 * means[ref] / np.linalg.norm(np.ptp(hand.V, axis=0)):.2f}% of the diagonal"
    if my_worst_part not in means:
        return False, f"{my_worst_part!r} is not a part name; they are {list(means)}"
    return False, f"{my_worst_part} has a mean of {means[my_worst_part]:.4f}; another part has a larger one"


@exercise(3, "put the RMS (% of the diagonal) of the other mix against its exact pose in my_mix_error")
def other_mix(my_mix_error, model, hand):
    from .lesson00 import other_mix as solution

    ref = solution(model, hand)["pandas"]
    got = float(my_mix_error)
    if abs(got - ref) < 1e-3 * ref:
        return True, f"{got:.2f}% of the diagonal"
    if abs(got - ref / 100) < 1e-3 * ref / 100:
        return False, f"{got:.4f} looks like a fraction; give it in % of the diagonal"
    return False, "not it: thumb from the fist, fingers from the pinch, the rest at rest; RMS over all vertices, in % of the source's diagonal"


# ------------------------------------------------------------------ 06 masked interpolation


@exercise(1, "put the largest |J difference| of your soft face in my_clock_gap")
def clock_gap(my_clock_gap, learned, soft_mask):
    return _round_off(my_clock_gap, 1e-4, "the face's Jacobian at t = 1 under the mask is the whole shape's at t = M_j "
                      "(float32 round-off)", "; compare the same face j in both frames, the whole-shape frame at "
                      "t = M_j with the full mask (np.ones), not the soft one")


@exercise(2, "put the error (% of the diagonal) of Jacobian interpolation on the thumb's partial pose, wrist at rest, in my_error")
def jacobian_without_wrist(my_error, ds, hand):
    from .lesson06 import jacobian_without_wrist as solution

    got = float(my_error)
    ref = solution(ds, hand, 1)
    if abs(got - ref["wrist at rest"]) < 1e-3 * ref["wrist at rest"] + 1e-6:
        return True, f"{got:.2f}% of the diagonal, against {ref['as is']:.2f}% with the target as is"
    if abs(got - ref["wrist at rest"] / 100) < 1e-3 * ref["wrist at rest"] / 100:
        return False, f"{got:.4f} looks like a fraction; give it in % of the diagonal"
    if abs(got - ref["as is"]) < 1e-3 * ref["as is"]:
        return False, f"{got:.3f}% is the error with the target as is; set wrist_flex and wrist_abd to 0 and pose again"
    return False, (f"{got:.3f}% is not it: pose the target's parameters with the palm's degrees of freedom at 0, "
                   "run BaselineInterpolator('jacobian_interp', ...) under the partial's face mask at t = 1, and "
                   "score it against the partial pose with align='centroid'")


@exercise(3, "put the number of faces with an edge creased above half of the largest crease in my_crease_faces")
def crease_faces(my_crease_faces, change, edge_faces, band):
    top = change[band].max()
    strong = band & (change > 0.5 * top)
    ref = len(np.unique(edge_faces[strong]))
    got = int(my_crease_faces)
    if got == ref:
        return True, f"{ref} faces share the {int(strong.sum())} most creased edges of the band"
    every = len(np.unique(edge_faces[change > 0.5 * change.max()]))
    if got == every and every != ref:
        return False, f"{got} counts edges outside the seam band too (the knuckles fold by themselves); use band"
    if got == int(strong.sum()):
        return False, f"{got} counts edges; count the distinct faces that those edges belong to (np.unique of edge_faces)"
    return False, (f"{got} is not it: keep the band's edges whose change exceeds half of the band's largest, "
                   "then count the distinct faces on them")


@exercise(5, "put your function (learned, mask, t) -> vertices in my_masked_decode")
def masked_decode(my_masked_decode, learned, mask):
    from pandas_nb.mesh import bounding_box_diagonal
    from pandas_nb.metrics import locality
    from pandas_nb.poisson import untouched_vertices

    t = 0.7
    ref = learned.frame(t, mask=mask)
    got = np.asarray(my_masked_decode(learned, mask, t), dtype=np.float64)
    if got.shape != ref.shape:
        return False, f"shape {got.shape}: return the (n, 3) vertices of the frame"
    diag = bounding_box_diagonal(ref)
    gap = np.abs(got - ref).max() / diag
    if gap < 1e-5:
        return True, f"largest distance to Interpolator.frame at t = {t}: {gap:.1e} of the diagonal"
    shift = np.abs((got - got.mean(0)) - (ref - ref.mean(0))).max() / diag
    if shift < 1e-5:
        return False, ("the shape is right but it sits elsewhere: the vertices that no face with a non-zero code "
                       "touches keep their source mean (untouched_vertices, the solver's anchor=)")
    S = learned.ctx_S.V
    inside = ~untouched_vertices(learned.ctx_S.F, np.asarray(mask) > 0, len(S))
    if np.any(~inside) and locality(got, S, inside) > 2 * locality(ref, S, inside) + 1e-3:
        return False, ("the shape moves outside the mask: there the Jacobian must be exactly I, so subtract "
                       "h(u, 0) and set J_j = I where the code is zero")
    return False, (f"largest distance {gap:.1e} of the diagonal: face j's code is t * M_j * z, and "
                   "J_j = I + h(u_j, t M_j z) - h(u_j, 0) before the Poisson solve")


# ------------------------------------------------------------------ 07 pose mixing and statistics


@exercise(1, "put the RMS (% of the diagonal) of the normalised mix in my_normalized_error")
def normalized_mix(my_normalized_error, model, hand, T_A, T_B, regions, exact):
    from pandas_nb import interpolate
    from pandas_nb.mesh import bounding_box_diagonal
    from pandas_nb.metrics import rms_over_diag

    diag = bounding_box_diagonal(hand.V)
    mixes = {norm: interpolate.mix_poses(model, (hand.V, hand.F), [(T_A, hand.F), (T_B, hand.F)], regions, normalize=norm)
             for norm in (False, True)}
    ref = 100 * rms_over_diag(mixes[True], exact, align="centroid", diag=diag)
    got = float(my_normalized_error)
    if abs(got - ref) < 1e-3 * ref:
        return True, f"{got:.2f}% of the diagonal: each region got half of its target's code"
    if abs(got - ref / 100) < 1e-3 * ref / 100:
        return False, f"{got:.4f} looks like a fraction; give it in % of the diagonal"
    if abs(got - 100 * rms_over_diag(mixes[False], exact, align="centroid", diag=diag)) < 1e-3 * ref:
        return False, "that is the plain sum of section 1; pass normalize=True to mix_poses"
    if abs(got - 100 * rms_over_diag(mixes[True], exact, diag=diag)) < 1e-3 * ref:
        return False, "match the vertex means first (align='centroid'), the notebook's convention"
    return False, "not it: mix_poses(..., normalize=True), then rms_over_diag against the exact mix, align='centroid', in %"


@exercise(2, "put the R^2 of wrist_flex on the new poses, probe on the first three directions, in my_r2")
def probe_r2(my_r2, coords, poses, new_coords, new, hand, n: int = 3):
    j = hand.dof_names.index("wrist_flex")
    A = np.column_stack([coords[:, :n], np.ones(len(coords))])
    W = np.linalg.lstsq(A, poses, rcond=None)[0]
    predicted = np.column_stack([new_coords[:, :n], np.ones(len(new_coords))]) @ W
    ref = 1 - np.mean((predicted[:, j] - new[:, j]) ** 2) / new[:, j].var()
    got = float(my_r2)
    if abs(got - ref) < 1e-6:
        return True, f"R^2 = {got:.3f} from {n} directions"
    corr2 = np.corrcoef(predicted[:, j], new[:, j])[0, 1] ** 2
    if abs(got - corr2) < 1e-6:
        return False, "that is the squared correlation; R^2 = 1 - mean squared error / variance of the truth"
    return False, (f"not it: fit the affine probe on coords[:, :{n}] and a column of ones, apply it to the new poses' "
                   "first coordinates, then 1 - mean((predicted - true)^2) / var(true) for wrist_flex only")


def correlation_tie(r: float, n: int) -> float:
    """About the standard error of the difference of two correlations near ``r`` over ``n``
    samples, ``sqrt(2) (1 - r^2) / sqrt(n - 1)`` (each correlation's large-sample error, the two
    taken as independent; an approximation): exercise 3 calls two correlations closer than this a
    tie (either answer is right)."""
    return np.sqrt(2.0) * (1.0 - r * r) / np.sqrt(max(n - 1, 1))


@exercise(3, "put the index (from 0) of the direction that follows thumb_cmc_abd in my_direction")
def thumb_direction(my_direction, coords, poses, hand):
    j = hand.dof_names.index("thumb_cmc_abd")
    corr = [abs(np.corrcoef(coords[:, i], poses[:, j])[0, 1]) for i in range(min(8, coords.shape[1]))]
    ref = int(np.argmax(corr))
    if isinstance(my_direction, bool) or not float(my_direction).is_integer():
        return False, f"{my_direction!r} is not an index: give a whole number from 0 to {len(corr) - 1}"
    got = int(my_direction)
    if not 0 <= got < len(corr):
        return False, f"{got} is not among the first {len(corr)} directions: give an index from 0 to {len(corr) - 1}"
    if got == ref:
        return True, f"direction {ref} (d_{ref + 1} in the text), |correlation| {corr[ref]:.2f}"
    tie = correlation_tie(corr[ref], len(poses))
    if corr[got] >= corr[ref] - tie:
        return True, (f"direction {got}, |correlation| {corr[got]:.3f}: a tie with direction {ref} "
                      f"({corr[ref]:.3f}), closer than about the sampling error of their difference over {len(poses)} poses "
                      f"({tie:.3f}); these poses do not single out one direction")
    if got == ref + 1:
        return False, f"{got}: count from 0 (d_1 is index 0)"
    return False, f"direction {got} has |correlation| {corr[got]:.2f}, another has more"


@exercise(5, "put the largest distance between your decode and mixed in my_mix_gap")
def mix_by_hand(my_mix_gap):
    return _round_off(my_mix_gap, 1e-6, "your per-face code is the one mix_poses decodes (z_j = sum_i M_ij z_i)",
                      ": Z must be (m, r), the masks transposed times the stacked codes, and the codes are "
                      "z(T_i) - z(S) as encode returns them (no normalisation)")


# ------------------------------------------------------------------ 05 training


@exercise(1, "put the validation split's identity baseline (a fraction, not %) in my_val_baseline")
def val_baseline(my_val_baseline, ds):
    from pandas_nb.metrics import rms_over_diag

    ref = float(np.mean([rms_over_diag(ds.source, ds.V[i], align="centroid") for i in ds.split("val")]))
    got = float(my_val_baseline)
    if abs(got - ref) < 1e-6 * max(ref, 1e-12) + 1e-12:
        return True, f"{100 * ref:.2f}% of the diagonal over {len(ds.split('val'))} poses"
    if abs(got - 100 * ref) < 1e-4 * 100 * ref:
        return False, f"{got:.3f} is in %: give the fraction, not the percentage"
    if abs(got - float(np.mean([rms_over_diag(ds.source, ds.V[i]) for i in ds.split("val")]))) < 1e-6 * max(ref, 1e-12):
        return False, "move the source to each target's centroid first (align='centroid')"
    return False, "not it: the source against each val pose (ds.split('val')), rms_over_diag with align='centroid', then the mean"


@exercise(2, "put the normal term of identity Jacobians in my_normal_term")
def identity_normal_term(my_normal_term, V_S, T, F):
    from pandas_nb.mesh import face_normals

    ref = float(np.mean(1.0 - (face_normals(V_S, F) * face_normals(T, F)).sum(1)))
    got = float(my_normal_term)
    if abs(got - ref) < 1e-9 + 1e-6 * ref:
        return True, f"{ref:.4f}: with J = I every face keeps its source normal, n_j(I) = n_j(S)"
    if abs(got - float(np.mean((face_normals(V_S, F) * face_normals(T, F)).sum(1)))) < 1e-6:
        return False, "that is the mean cosine; the term is the mean of 1 - cosine"
    return False, "not it: with J = I each face keeps its source normal n_j(S); average 1 - n_j(T) . n_j(S) over the faces"


@exercise(3, "put the normal-term weight on raw coordinates in my_lambda_raw")
def lambda_raw(my_lambda_raw, lambda_n, diag):
    ref = lambda_n * diag ** 2
    got = float(my_lambda_raw)
    if abs(got - ref) < 1e-9 * ref:
        return True, f"{ref:.3e} = lambda_n s^2: multiplying the loss by s^2 puts the vertex term on raw coordinates"
    if abs(got - lambda_n / diag ** 2) < 1e-9 * ref:
        return False, "that is lambda_n / s^2: the vertex term is divided by s^2, so the whole loss is multiplied by s^2"
    if abs(got - lambda_n * diag) < 1e-9 * ref:
        return False, "s, not s^2: the vertex term is a squared length"
    return False, "not it: write our loss times s^2 and read off the weight in front of the normal term"


# ------------------------------------------------------------------ 08 scans and remeshed targets


@exercise(1, "put the symmetric Chamfer distance between Y and X in my_cd")
def chamfer_by_hand(my_cd, Va, Fa, Vb, Fb):
    from pandas_nb.metrics import chamfer

    ref = chamfer(Va, Fa, Vb, Fb, n_samples=20000, seed=0)
    got = float(my_cd)
    rel = abs(got - ref) / ref
    if rel < 0.03:                       # other samples give another Monte Carlo estimate, within about 1%
        return True, f"{got:.6f} against chamfer(...) = {ref:.6f} (relative difference {rel:.1e})"
    if abs(2 * got - ref) / ref < 0.03:
        return False, f"{got:.6f} is half of it: the mean of the two directions, not their sum divided by 4"
    if abs(0.5 * got - ref) / ref < 0.03:
        return False, f"{got:.6f} is twice it: average the two directions instead of adding them"
    return False, f"{got:.6f} against {ref:.6f}: mean distance of a's samples to b, of b's samples to a, then their mean"


@exercise(2, "put the (3, 3) rotation recovered from P and Q in my_R")
def procrustes_rotation(my_R, R_true):
    R = np.asarray(my_R, dtype=np.float64)
    if R.shape != (3, 3):
        return False, f"shape {R.shape}, expected (3, 3)"
    err = np.abs(R - R_true).max()
    if err < 1e-8:
        return True, f"max |my_R - R| = {err:.1e}: the rotation of the scan's rigid map"
    if np.abs(R - np.asarray(R_true).T).max() < 1e-8:
        return False, "you have R^T: the cross-covariance is sum (q - q_mean)(p - p_mean)^T, Q on the left"
    if np.linalg.det(R) < 0:
        return False, f"det = {np.linalg.det(R):.3f}: a reflection; put det(U V^T) in the last diagonal entry"
    return False, f"max |my_R - R| = {err:.2e}; centre both point sets before the SVD"


# ------------------------------------------------------------------ 10 real faces


@exercise(1, "put the (n,) left mask of the smile in my_wL")
def side_mask(my_wL, dL, dR):
    from data_synth.ict import side_masks

    ref = side_masks(dL, dR, tol=1e-3)[0]
    got = np.asarray(my_wL, dtype=np.float64).ravel()
    if got.shape != ref.shape:
        return False, f"shape {got.shape}, expected {ref.shape} (one weight per vertex)"
    err = np.abs(got - ref).max()
    if err < 1e-9:
        return True, f"max difference {err:.1e}; {np.mean(ref > 0):.0%} of the vertices are in the smile's region"
    if np.abs(got - (1 - ref) * (ref > 0)).max() < 1e-9:
        return False, "that is the right mask: a = |delta_L| goes in the numerator"
    return False, f"max difference {err:.2e}; a / (a + b) inside the region a + b > 1e-3 max(a + b), 0 outside"


@exercise(2, "put the mean outside displacement over the diagonal in my_outside")
def outside_displacement(my_outside, X, S, F, mask):
    from pandas_nb.mesh import bounding_box_diagonal
    from pandas_nb.poisson import untouched_vertices

    out = untouched_vertices(F, np.asarray(mask) > 0, len(S))
    ref = float((np.linalg.norm(X - S, axis=1) / bounding_box_diagonal(S))[out].mean())
    got = float(my_outside)
    if abs(got - ref) < 1e-9 + 1e-6 * ref:
        return True, f"{got:.4%} of the diagonal, over {out.sum()} vertices"
    every = float((np.linalg.norm(X - S, axis=1) / bounding_box_diagonal(S)).mean())
    if abs(got - every) < 1e-6 * every:
        return False, "that is the mean over all vertices; keep those that no face with mask > 0 touches"
    return False, f"{got:.4%} is not it; divide by the diagonal of S's bounding box"


# ------------------------------------------------------------------ 09 evaluation


@exercise(1, "put RMS / diag with matched centroids in my_rms")
def centred_rms(my_rms, X, T):
    from pandas_nb.metrics import rms_over_diag

    ref = rms_over_diag(X - X.mean(0) + T.mean(0), T)
    got = float(my_rms)
    if abs(got - ref) < 1e-9 + 1e-7 * ref:
        return True, f"{got:.4%} of the diagonal"
    if abs(got - rms_over_diag(X, T)) < 1e-9:
        return False, f"{got:.4%} is the error as solved: subtract each shape's vertex mean first"
    return False, f"{got:.4%} against the expected value: sqrt of the mean over vertices of the squared distance, over diag(T)"


@exercise(2, "put the largest distance between the t = 0.5 interpolation and the 60-degree rotation in my_gap")
def half_rotation(my_gap):
    got = float(my_gap)
    if 0 <= got < 1e-6:
        return True, f"{got:.1e}: R^(1/2) is the 60-degree rotation, and every face is rigid"
    if got > 0.05:
        return False, f"{got:.3f}: far off; compare with the sphere rotated by 60 degrees, centroids removed"
    return False, f"{got:.2e}: close but not round-off; check the angle (120 degrees at t = 1)"
