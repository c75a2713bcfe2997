"""The notebooks' exercise self-checks: they pass on the shipped solutions (notebooks/solutions) and
reject wrong answers."""
import numpy as np
import pytest
import torch

import data_synth
from pandas_nb.mesh import face_areas
from pandas_nb.mesh import vertex_normals
from pandas_nb.operators import eigenbasis, vertex_to_face
from pandas_nb.poisson import PoissonSolver
from pandas_nb.spectral import moment_features
from solutions import (appendix_a1, checks, lesson00, lesson01, lesson02, lesson03, lesson04, lesson05, lesson06, lesson07,
                       lesson08, lesson09, lesson10)


@pytest.fixture(scope="module")
def hand():
    return data_synth.make_template("hand")


def graded(check, answer, *context):
    ok, detail = check.grade(answer, *context)
    return ok


def test_unanswered_exercise_says_not_done(capsys):
    checks.blend_shrink(None)
    assert capsys.readouterr().out.startswith("exercise 3: not done yet")
    checks.blend_shrink(0.5)
    assert capsys.readouterr().out.startswith("exercise 3: correct")


def test_lesson01(hand):
    V, F = hand.V, hand.F
    L = lesson01.cotan_laplacian(V, F)
    assert graded(checks.cotan_laplacian, L, V, F)
    assert not graded(checks.cotan_laplacian, -L, V, F)
    assert not graded(checks.cotan_laplacian, 2 * L, V, F)
    mass = lesson01.barycentric_mass(V, F)
    assert graded(checks.barycentric_mass, mass, V, F)
    assert not graded(checks.barycentric_mass, np.full(len(V), mass.mean()), V, F)
    assert graded(checks.eigenvalue_factor, lesson01.eigenvalue_factor(V, F))
    assert not graded(checks.eigenvalue_factor, 0.5)
    assert lesson01.one_triangle_identity() < 1e-12


def test_lesson02(hand):
    V, F = hand.V, hand.F
    X = data_synth.sequence(hand, "fist", 2)[1][-1]
    assert graded(checks.poisson_solve, lesson02.poisson_solve, V, F)
    assert not graded(checks.poisson_solve, lambda V, F, J: np.asarray(V, dtype=float), V, F)
    J = PoissonSolver(V, F).jacobians(X)
    assert graded(checks.area_ratio, lesson02.area_ratio(V, F, J), V, F, X)
    assert not graded(checks.area_ratio, np.ones(len(F)), V, F, X)
    assert graded(checks.blend_shrink, lesson02.blend_shrink(V))
    assert not graded(checks.blend_shrink, 1.0)
    bend = lesson02.bend_by_editing(hand)
    assert bend["rest"] < 0.01 < bend["finger"] < 0.06


def test_lesson03(hand):
    poses = data_synth.sample_poses(hand, 7, np.random.default_rng(0))
    X, F = hand.pose(poses[0]), hand.F
    basis = eigenbasis(X, F, 16)
    A, e, b = face_areas(X, F), vertex_to_face(F, basis.evecs), moment_features(X, F)
    p = lesson03.coefficients(A, e, b)
    assert graded(checks.spectral_coefficients, p, X, F, b, 16)
    assert not graded(checks.spectral_coefficients, p / np.sqrt(A.sum()), X, F, b, 16)
    changes = lesson03.sign_changes(A, e, b, basis.evals)
    assert graded(checks.sign_invariance, changes)
    assert not graded(checks.sign_invariance, {**changes, "magnitude": 0.1})
    assert not graded(checks.sign_invariance, {**changes, "raw": 0.0})
    rot = lesson03.degree_two_rotation()
    assert rot["grouped"] < 1e-12 and rot["degrees 1 and 2 together"] < 1e-12 and rot["no groups"] > 1e-3


@pytest.mark.slow
def test_lesson03_remesh_study_runs_and_wide_groups_help():
    study = lesson03.remesh_study(n_coeffs=(8,), rtols=(1e-3, 0.15))
    assert set(study) == {(name, 8, rtol) for name in ("spectral, magnitude", "spectral, Gram") for rtol in (1e-3, 0.15)}
    assert study[("spectral, magnitude", 8, 0.15)] < study[("spectral, magnitude", 8, 1e-3)]


@pytest.mark.slow
def test_lesson04(hand):
    from pandas_nb.checkpoint import load_checkpoint

    V, F = hand.V, hand.F
    palm = np.flatnonzero(hand.labels == hand.part_names.index("palm"))
    back = palm[vertex_normals(V, F)[palm, 2] > 0.7]
    spike = int(back[np.argmin(np.linalg.norm(V[back, :2] - V[palm, :2].mean(0), axis=1))])
    u = lesson04.backward_euler(V, F, spike, 0.01)
    assert graded(checks.backward_euler, u, V, F, spike, 0.01)
    assert not graded(checks.backward_euler, lesson04.backward_euler(V, F, spike, 0.02), V, F, spike, 0.01)
    peaks = lesson04.peaks(V, F, spike, 0.01, eigenbasis(V, F, 300))
    assert peaks["backward Euler"] > peaks["spectral"]
    model = load_checkpoint("hand")
    ctx = model.prepare(V, F)
    c = int(torch.argmax(model.g.blocks[0].diffusion.diffusion_time.detach()))
    d = lesson04.diffused_channel(model, ctx, c)
    assert graded(checks.diffused_channel, d, model, ctx, c)
    assert not graded(checks.diffused_channel, lesson04.diffused_channel(model, ctx, (c + 1) % 64), model, ctx, c)
    pc2 = lesson04.remeshed_pc2(model)
    assert pc2["rms difference"] < 0.3 * pc2["spread"]
    off = lesson04.without_diffusion(n_poses=2)
    assert off["g"] > 1e-3 and off["f"] > 1e-3


@pytest.fixture(scope="module")
def shipped():
    from pandas_nb.checkpoint import load_checkpoint

    return load_checkpoint("hand")


@pytest.fixture(scope="module")
def fist(hand):
    return data_synth.sequence(hand, "fist", 2)[1][-1]


def test_lesson00(hand, shipped, fist):
    from pandas_nb import interpolate
    from pandas_nb.masks import mask_from_parts

    V, F = hand.V, hand.F
    mask = mask_from_parts(F, hand.labels, hand.part_groups["index"], hand.part_names)
    local = interpolate.Interpolator(shipped, (V, F), (fist, F), mask=mask)
    n = lesson00.identity_faces(local)
    assert n == int((mask == 0).sum())
    assert graded(checks.identity_faces, n, local) and not graded(checks.identity_faces, len(F) - n, local)
    X = local.frame(1.0)
    exact = data_synth.partial_pose(hand, data_synth.sequence_params(hand, "fist", 2)[-1], ["index"])[1]
    worst = lesson00.worst_part(X, exact, hand)
    assert worst.startswith("index")                   # the error is where the mask is
    assert graded(checks.worst_part, worst, X, exact, hand) and not graded(checks.worst_part, "palm", X, exact, hand)
    mix = lesson00.other_mix(shipped, hand)
    assert 0 < mix["pandas"] < 5 and mix["fist"] > 1 and mix["pinch"] > 0.5     # each target is wrong on a region
    assert graded(checks.other_mix, mix["pandas"], shipped, hand)
    assert not graded(checks.other_mix, mix["pandas"] / 100, shipped, hand)
    # a wrong answer gets a hint, never the expected value
    assert str(n) not in checks.identity_faces.grade(n + 7, local)[1].split(" is not it")[1]
    assert worst not in checks.worst_part.grade("palm", X, exact, hand)[1]
    assert f"{mix['pandas']:.3f}" not in checks.other_mix.grade(mix["pandas"] + 1.0, shipped, hand)[1]


def test_lesson05(hand):
    import tempfile

    from pandas_nb.dataset import load_dataset

    ds = load_dataset(data_synth.make_dataset("hand", n=24, seed=0, out=tempfile.mkdtemp(), progress=False))
    b = lesson05.val_baseline(ds)
    assert 0.01 < b < 0.3
    assert graded(checks.val_baseline, b, ds) and not graded(checks.val_baseline, 100 * b, ds)
    T = ds.V[ds.split("test")[0]]
    term = lesson05.identity_normal_term(ds.source, T, ds.F)
    J = torch.eye(3, dtype=torch.float64).expand(len(ds.F), 3, 3)
    from pandas_nb.losses import normal_cosine_loss
    from pandas_nb.mesh import face_normals

    edges = torch.as_tensor(np.stack([ds.source[ds.F[:, 1]] - ds.source[ds.F[:, 0]],
                                      ds.source[ds.F[:, 2]] - ds.source[ds.F[:, 0]]], axis=1))
    ref = float(normal_cosine_loss(J, edges, torch.as_tensor(face_normals(T, ds.F))))
    assert term == pytest.approx(ref, rel=1e-9) and term > 0.01
    assert graded(checks.identity_normal_term, term, ds.source, T, ds.F)
    assert not graded(checks.identity_normal_term, 0.0, ds.source, T, ds.F)
    lam = lesson05.lambda_raw(1e-4, 1.389)
    assert lam == pytest.approx(1.929e-4, rel=1e-3)
    assert graded(checks.lambda_raw, lam, 1e-4, 1.389) and not graded(checks.lambda_raw, 1e-4 / 1.389 ** 2, 1e-4, 1.389)
    # a wrong answer gets a hint, never the expected value
    for detail, value in [(checks.val_baseline.grade(100 * b, ds)[1], b), (checks.val_baseline.grade(0.5, ds)[1], b),
                          (checks.identity_normal_term.grade(0.0, ds.source, T, ds.F)[1], term),
                          (checks.lambda_raw.grade(1.0, 1e-4, 1.389)[1], lam)]:
        assert not any(fmt.format(value) in detail for fmt in ("{:.3f}", "{:.5f}", "{:.3e}", "{:.2%}")), detail


def test_lesson05_overfit_returns_both_errors():
    import tempfile

    from pandas_nb.config import PaNDaSConfig, TrainConfig
    from pandas_nb.dataset import load_dataset

    ds = load_dataset(data_synth.make_dataset("hand", n=12, seed=0, out=tempfile.mkdtemp(), progress=False))
    out = lesson05.overfit(ds, PaNDaSConfig.preset("tiny"), TrainConfig(steps=4, val_every=2, seed=0), n=6)
    assert set(out) == {"train", "new poses"} and all(0 < v < 1 for v in out.values())


@pytest.mark.slow
def test_lesson05_louder_normal_term_lowers_the_normal_term():
    from pandas_nb.config import PaNDaSConfig, TrainConfig

    from conftest import bent_family

    ds = bent_family()
    out = lesson05.louder_normal_term(ds, PaNDaSConfig.preset("tiny", lambda_n=1e-2),
                                      TrainConfig(steps=30, batch_size=2, lr=3e-3, val_every=30, seed=0), factor=100.0)
    assert out["louder"]["normal"] < out["off"]["normal"]


@pytest.mark.slow
def test_lesson06(hand, shipped, fist):
    import tempfile

    from pandas_nb import interpolate, masks
    from pandas_nb.dataset import load_dataset
    from pandas_nb.metrics import interior_edges, dihedral_angle_changes

    V, F = hand.V, hand.F
    learned = interpolate.Interpolator(shipped, (V, F), (fist, F))
    soft = masks.geodesic_ball_mask(V, F, 0, 0.2, falloff=0.3)
    gap = lesson06.clock_gap(learned, soft)
    assert gap < 1e-4
    assert graded(checks.clock_gap, gap, learned, soft) and not graded(checks.clock_gap, 0.1, learned, soft)
    ds = load_dataset(data_synth.make_dataset("hand", n=40, seed=1, out=tempfile.mkdtemp(), progress=False))
    err = lesson06.jacobian_without_wrist(ds, hand, 1)
    assert err["wrist at rest"] < 0.5 * err["as is"]
    assert graded(checks.jacobian_without_wrist, err["wrist at rest"], ds, hand)
    assert not graded(checks.jacobian_without_wrist, err["as is"], ds, hand)
    assert not graded(checks.jacobian_without_wrist, lesson06.error_without_wrist(shipped, ds, hand, 1)["wrist at rest"], ds, hand)
    _, hint = checks.jacobian_without_wrist.grade(0.5, ds, hand)       # a wrong try gets a hint, not the answer
    assert f"{err['wrist at rest']:.2f}" not in hint and f"{err['wrist at rest']:.3f}" not in hint
    E, edge_faces = interior_edges(F)
    binary = masks.geodesic_ball_mask(V, F, 0, 0.2, rule="max")
    change = dihedral_angle_changes(learned.frame(1.0, mask=binary), V, F)
    band = np.ones(len(E), bool)
    n = lesson06.crease_faces(change, edge_faces, band)
    assert n >= 2
    assert graded(checks.crease_faces, n, change, edge_faces, band) and not graded(checks.crease_faces, n + 5, change, edge_faces, band)
    _, hint = checks.crease_faces.grade(n + 5, change, edge_faces, band)
    assert str(n) not in hint.replace(str(n + 5), "")
    d = masks.geodesic_distance(V, F, 0) / np.linalg.norm(np.ptp(V, axis=0))
    loc = lesson06.locality_by_radius(learned, d, F, len(V), radii=(0.1, 0.3))
    assert all(0 <= v < 1 for v in loc.values())
    index = masks.mask_from_parts(F, hand.labels, hand.part_groups["index"], hand.part_names)
    for M in (index, soft):
        assert graded(checks.masked_decode, lesson06.masked_decode, learned, M)
    ok, hint = checks.masked_decode.grade(lambda ip, M, t: ip.frame(t, mask=M) + 1.0, learned, index)
    assert not ok and "anchor" in hint
    ok, hint = checks.masked_decode.grade(lambda ip, M, t: ip.frame(t), learned, index)
    assert not ok and "outside the mask" in hint
    assert not graded(checks.masked_decode, lambda ip, M, t: ip.frame(t / 2, mask=M), learned, index)


@pytest.mark.slow
def test_lesson07(hand, shipped):
    from pandas_nb import masks

    V, F = hand.V, hand.F
    fingers, thumb, wrist = hand.dof_mask("fingers"), hand.dof_mask("thumb"), hand.dof_mask("palm")
    regions = np.stack([masks.mask_from_parts(F, hand.labels, hand.part_groups[g], hand.part_names) for g in ("fingers", "thumb")])
    q_A, q_B = np.where(wrist, 0.0, data_synth.sample_poses(hand, 2, np.random.default_rng(7)))
    T_A, T_B = hand.pose(q_A), hand.pose(q_B)
    exact = hand.pose(np.where(fingers, q_A, np.where(thumb, q_B, 0.0)))
    out = lesson07.normalized_mix(shipped, hand, T_A, T_B, regions, exact)
    assert out["normalized"] > out["sum"]
    assert graded(checks.normalized_mix, out["normalized"], shipped, hand, T_A, T_B, regions, exact)
    assert not graded(checks.normalized_mix, out["sum"], shipped, hand, T_A, T_B, regions, exact)
    assert f"{out['normalized']:.3f}" not in checks.normalized_mix.grade(1.0, shipped, hand, T_A, T_B, regions, exact)[1]
    rng = np.random.default_rng(0)
    poses = data_synth.sample_poses(hand, 40, rng)
    j = hand.dof_names.index("wrist_flex")
    coords3 = np.column_stack([poses[:, j], rng.normal(size=(40, 2))])          # direction 0 is wrist_flex
    new_poses = data_synth.sample_poses(hand, 30, rng)
    new3 = np.column_stack([new_poses[:, j] + 0.05 * rng.normal(size=30), rng.normal(size=(30, 2))])
    r2 = lesson07.probe_r2(coords3, poses, new3, new_poses, hand)
    assert r2 == pytest.approx(1 - 0.05 ** 2 / new_poses[:, j].var(), abs=0.1)
    assert graded(checks.probe_r2, r2, coords3, poses, new3, new_poses, hand)
    assert not graded(checks.probe_r2, 1.0, coords3, poses, new3, new_poses, hand)
    assert f"{r2:.3f}" not in checks.probe_r2.grade(0.5, coords3, poses, new3, new_poses, hand)[1]
    k = hand.dof_names.index("thumb_cmc_abd")
    coords = rng.normal(size=(40, 8))
    coords[:, 5] = poses[:, k] + 0.01 * rng.normal(size=40)           # direction 5 follows the thumb
    assert lesson07.thumb_direction(coords, poses, hand) == 5
    assert graded(checks.thumb_direction, 5, coords, poses, hand) and not graded(checks.thumb_direction, 6, coords, poses, hand)
    assert not graded(checks.thumb_direction, 5.5, coords, poses, hand) and not graded(checks.thumb_direction, -1, coords, poses, hand)
    assert graded(checks.thumb_direction, 5.0, coords, poses, hand)
    tied = coords.copy()
    tied[:, 2] = tied[:, 5] + 1e-4 * rng.normal(size=40)               # two directions tie: either is right
    assert graded(checks.thumb_direction, 2, tied, poses, hand) and graded(checks.thumb_direction, 5, tied, poses, hand)
    near = coords.copy()                                              # a tie within the sampling error, not 0.005
    sd = poses[:, k].std()
    near[:, 5] = poses[:, k] + sd * rng.normal(size=40)               # |r| about 0.7
    near[:, 2] = near[:, 5] + 0.3 * sd * rng.normal(size=40)           # about the same
    c2, c5 = (abs(np.corrcoef(near[:, i], poses[:, k])[0, 1]) for i in (2, 5))
    assert 0.005 < abs(c5 - c2) < checks.correlation_tie(max(c2, c5), 40)
    assert graded(checks.thumb_direction, 2, near, poses, hand) and graded(checks.thumb_direction, 5, near, poses, hand)
    assert checks.correlation_tie(0.6, 240) == pytest.approx(np.sqrt(2) * 0.64 / np.sqrt(239))
    assert "tie" in checks.thumb_direction.grade(2 if lesson07.thumb_direction(tied, poses, hand) == 5 else 5,
                                                 tied, poses, hand)[1]
    from pandas_nb import interpolate

    mixed = interpolate.mix_poses(shipped, (V, F), [(T_A, F), (T_B, F)], regions)
    gap = lesson07.mix_by_hand(shipped, hand, T_A, T_B, regions, mixed)
    assert graded(checks.mix_by_hand, gap) and not graded(checks.mix_by_hand, 0.01)
    errs = lesson07.code_space_interpolation(shipped, hand, q_A, q_B, ts=(0.0, 0.5, 1.0))
    assert max(errs.values()) < 10.0


@pytest.mark.slow
def test_appendix_a1(hand, shipped, fist):
    from pandas_nb import interpolate
    from pandas_nb.baselines import JacobianInterpolation
    from pandas_nb.viz import MaskEditor

    V, F = hand.V, hand.F
    m = appendix_a1.thumb_mask(hand)
    assert graded(checks.thumb_mask, m, hand) and not graded(checks.thumb_mask, np.ones(len(V)), hand)
    fingers = ["thumb", "index", "middle", "ring", "pinky"]
    mix = interpolate.CodeMix(shipped, (V, F), {"fist": fist}, {f: hand.part_mask(f) for f in fingers})
    learned = interpolate.Interpolator(shipped, (V, F), (fist, F))
    gap = appendix_a1.fist_gap(mix, learned, hand)
    assert 0 < gap["gap"] < 5 and gap["share_outside_fingers"] > 0.1 and gap["unaligned"] > 2 * gap["gap"]
    assert graded(checks.fist_gap, gap["gap"], mix, learned, hand)
    assert not graded(checks.fist_gap, gap["gap"] / 100, mix, learned, hand)
    assert not graded(checks.fist_gap, gap["unaligned"], mix, learned, hand)
    stats = interpolate.CodeStats.fit(np.random.default_rng(0).normal(size=(20, 6)))
    code = appendix_a1.code_along(stats)
    assert graded(checks.code_along, code, stats)
    assert not graded(checks.code_along, stats.mean + 1.5 * stats.directions[0], stats)
    editor = MaskEditor(V, F, center=0, radius=0.3)
    stale = appendix_a1.unfollowed_player(editor, JacobianInterpolation(V, fist, F))
    assert stale["stale"] > 1e-3 and stale["after_refresh"] < 1e-12


@pytest.mark.slow
def test_lesson08(hand):
    from scipy.spatial.transform import Rotation

    from pandas_nb.checkpoint import load_checkpoint

    V, F = hand.V, hand.F
    params = data_synth.sample_poses(hand, 2, np.random.default_rng(0))[1]
    X = hand.pose(params)
    cd = lesson08.chamfer_by_hand(X, F, V, F)
    assert graded(checks.chamfer_by_hand, cd, X, F, V, F)
    assert not graded(checks.chamfer_by_hand, 0.5 * cd, X, F, V, F)
    assert not graded(checks.chamfer_by_hand, 2 * cd, X, F, V, F)
    R = Rotation.from_rotvec([0.3, -0.2, 0.25]).as_matrix()
    Q = X @ R.T + [0.1, -0.05, 0.2]
    R_fit = lesson08.procrustes_rotation(X, Q)
    assert graded(checks.procrustes_rotation, R_fit, R)
    assert not graded(checks.procrustes_rotation, R_fit.T, R)
    assert not graded(checks.procrustes_rotation, -R_fit, R)
    model = load_checkpoint("hand").eval()
    scan = data_synth.scan(hand, params, 0, max_angle=0.0, max_shift=0.0)
    dense = lesson08.cloud_density(model, V, F, X, scan.V, fractions=(1, 16))
    n_all, n_few = sorted(dense, reverse=True)
    assert n_few == len(scan.V) // 16 and dense[n_few] > dense[n_all]
    noisy = lesson08.noise_and_holes(model, hand, params, V, F, X, noises=(0.0, 0.01), holes=(0,))
    assert noisy[("noise", 0.01)] > noisy[("noise", 0.0)]


@pytest.mark.slow
def test_lesson10():
    from pandas_nb.checkpoint import load_checkpoint
    from pandas_nb.data import load_ict_face
    from pandas_nb.interpolate import Interpolator
    from pandas_nb.masks import vertex_to_face_mask

    face = load_ict_face()
    S, F, names = face.neutral, face.faces, list(face.names)
    dL, dR = (face.deltas[names.index(f"mouthSmile_{s}")] for s in "LR")
    wL = lesson10.side_mask(dL, dR)
    assert graded(checks.side_mask, wL, dL, dR)
    assert not graded(checks.side_mask, (1 - wL) * (wL > 0), dL, dR)
    assert not graded(checks.side_mask, (wL > 0.5).astype(float), dL, dR)
    model = load_checkpoint("ict_face").eval()
    ctx = model.prepare(S, F)
    mask = vertex_to_face_mask(F, wL)
    X = Interpolator(model, ctx, (S + dL + dR, F)).frame(1.0, mask=mask)
    out = lesson10.outside_displacement(X, S, F, mask)
    assert graded(checks.outside_displacement, out, X, S, F, mask)
    assert not graded(checks.outside_displacement, 2 * out, X, S, F, mask)
    cut = lesson10.midline_cut(model, ctx, S, F, dL, dR)
    assert cut["vertex blend, side mask"] < 1e-4 < cut["vertex blend, cut"]   # exact only with the blendshapes' mask
    ratios = lesson10.error_over_motion(model, ctx, face)
    assert ratios["browInnerUp"] > ratios["mouthSmile"]                       # the brows are learned worse


@pytest.mark.slow
def test_lesson09(hand):
    from pandas_nb.checkpoint import load_checkpoint

    _, truth = data_synth.sequence(hand, "pinch", 3)
    X = truth[1] * 1.02 + [0.3, -0.1, 0.05]
    rms = lesson09.centred_rms(X, truth[1])
    assert graded(checks.centred_rms, rms, X, truth[1])
    assert not graded(checks.centred_rms, lesson09.centred_rms(X + [0.3, 0.0, 0.0], truth[1]) + 0.01, X, truth[1])
    half = lesson09.half_rotation()
    assert graded(checks.half_rotation, half["jacobian"])
    assert not graded(checks.half_rotation, half["linear"]) and half["linear"] > 0.05
    model = load_checkpoint("hand").eval()
    fist = lesson09.fist_paths(model, frames=5)
    assert fist["jacobian_interp"][-1] < 1e-3 and max(fist["jacobian_interp"][1:-1]) > 10 * fist["jacobian_interp"][-1]
    table = lesson09.ranking_by_seed(model, seeds=(2,))[2]
    assert table[("interpolation", "jacobian_interp")] < table[("interpolation", "linear")]
