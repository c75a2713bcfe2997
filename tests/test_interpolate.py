"""Inference: interpolation, masks, pose mixing and code statistics on a random tiny PaNDaS.

The model is untrained (its generator's last layer re-drawn), so the checks are the algebraic
properties of the method: gamma(0) = S, gamma(1) = forward, identity Jacobians off the mask,
soft masks acting like local times, mixing by complementary masks.
"""

import numpy as np
import pytest
import torch

from pandas_nb import interpolate as ip
from pandas_nb.masks import geodesic_ball_mask, mask_from_vertices
from pandas_nb.poisson import untouched_vertices
from conftest import deform, random_model

EYE = np.eye(3)


@pytest.fixture(scope="module")
def setup(sphere):
    model = random_model()
    V, F = sphere(2)
    ctx_S = model.prepare(V, F, cache_dir=False)
    ctx_T = model.prepare(deform(V, 0), F, cache_dir=False)
    ctx_T2 = model.prepare(deform(V, 1), F, cache_dir=False)
    return model, V, F, ctx_S, ctx_T, ctx_T2


def test_endpoints(setup):
    model, V, F, ctx_S, ctx_T, _ = setup
    frames = ip.interpolate(model, ctx_S, ctx_T, [0.0, 1.0])
    assert frames.shape == (2, len(V), 3) and frames.dtype == np.float64
    np.testing.assert_allclose(frames[0], V, rtol=0, atol=1e-10)
    with torch.no_grad():
        X_fwd = model.forward(ctx_S, ctx_T).numpy()
    # the frame runs the float32 generator on its own batch of faces, forward() on all faces with a
    # shared-code first layer: the two agree to float32 round-off (the source itself is exact, above)
    np.testing.assert_allclose(frames[1], X_fwd, rtol=0, atol=1e-6)
    np.testing.assert_allclose(ip.reconstruct(model, ctx_S, ctx_T), X_fwd, rtol=0, atol=1e-6)
    assert np.abs(frames[1] - V).max() > 0.01  # the random model does deform
    # an all-zero mask at t = 1 is the source, and so is a target equal to the source
    zero = ip.interpolate(model, ctx_S, ctx_T, [1.0], mask=np.zeros(len(F)))
    np.testing.assert_allclose(zero[0], V, rtol=0, atol=1e-10)
    same = ip.interpolate(model, ctx_S, ctx_S, [0.5, 1.0])
    np.testing.assert_allclose(same, np.broadcast_to(V, same.shape), rtol=0, atol=1e-10)


def test_frames_match_single_frames_and_uniform_mask_is_time(setup):
    model, V, F, ctx_S, ctx_T, _ = setup
    interp = ip.Interpolator(model, ctx_S, ctx_T)
    ts = np.linspace(0, 1, 5)
    batch = interp.frames(ts, batch_size=3)
    singles = np.stack([interp.frame(t) for t in ts])
    np.testing.assert_allclose(batch, singles, rtol=0, atol=1e-6)
    # a uniform soft mask of value a at t = 1 is the frame at t = a
    for a in (0.25, 0.6):
        np.testing.assert_allclose(interp.frame(1.0, mask=np.full(len(F), a)), interp.frame(a), rtol=0, atol=1e-6)
    # the frames move away from the source steadily along t (the random map is smooth)
    dist = np.linalg.norm(batch - V, axis=2).mean(axis=1)
    assert np.all(np.diff(dist) > 0)


def test_fast_path_matches_model_decode(setup):
    model, V, F, ctx_S, ctx_T, ctx_T2 = setup
    mask = geodesic_ball_mask(V, F, 5, radius=0.6, falloff=0.5)
    fast = ip.Interpolator(model, ctx_S, ctx_T, mask=mask)
    ref = ip.Interpolator(model, ctx_S, ctx_T, mask=mask, fast=False)
    assert fast.fast and not ref.fast
    ts = [0.0, 0.4, 1.0]
    np.testing.assert_allclose(fast.frames(ts), ref.frames(ts), rtol=0, atol=1e-6)
    for m_ in (None, np.ones(len(F))):
        Xf, Jf = fast.frame(0.7, mask=m_, return_jacobians=True)
        code = fast.code_at(0.7, m_)
        with torch.no_grad():
            Xm, Jm = model.decode(ctx_S, torch.as_tensor(code), u=fast.u)
        # model.decode keeps the source's centroid; the interpolator anchors the untouched region
        anchor = untouched_vertices(F, (code != 0).any(-1).numpy(), len(V))
        Xm = ctx_S.solver.anchor_translation(Xm.double().numpy()[None].copy(), anchor)[0]
        np.testing.assert_allclose(Jf, Jm.double().numpy(), rtol=0, atol=1e-6)
        np.testing.assert_allclose(Xf, Xm, rtol=0, atol=1e-6)
    Z = ip.mix_codes(ip.encode(model, ctx_S, [ctx_T, ctx_T2]), np.stack([mask, 1 - mask]))
    np.testing.assert_allclose(ip.Interpolator(model, ctx_S, code=Z).frames([0.5, 1.0]),
                               ip.Interpolator(model, ctx_S, code=Z, fast=False).frames([0.5, 1.0]),
                               rtol=0, atol=1e-6)


def test_a_local_edit_leaves_the_untouched_region_in_place(setup):
    model, V, F, ctx_S, ctx_T, _ = setup
    mask = mask_from_vertices(F, len(V), np.flatnonzero(V[:, 2] > 0.5), rule="max")
    interp = ip.Interpolator(model, ctx_S, ctx_T, mask=mask)
    anchor = untouched_vertices(F, mask > 0, len(V))
    assert 0 < anchor.sum() < len(V)
    for t in (0.3, 1.0):
        X = interp.frame(t)
        np.testing.assert_allclose((X - V)[anchor].mean(0), 0, atol=1e-12)
        assert np.linalg.norm(X - V, axis=1)[~anchor].max() > 1e-3  # the masked region does move
    np.testing.assert_allclose(interp.frames([0.3, 1.0])[1], interp.frame(1.0), atol=1e-9)


def test_binary_mask_keeps_identity_off_the_mask(setup):
    model, V, F, ctx_S, ctx_T, _ = setup
    mask = mask_from_vertices(F, len(V), np.flatnonzero(V[:, 2] > 0.2), rule="min")
    assert 0 < mask.sum() < len(F)
    interp = ip.Interpolator(model, ctx_S, ctx_T, mask=mask)
    _, J_full = ip.Interpolator(model, ctx_S, ctx_T).frame(1.0, return_jacobians=True)
    for t in (0.3, 1.0):
        X, J = interp.frame(t, return_jacobians=True)
        off = mask == 0
        assert np.array_equal(J[off], np.broadcast_to(EYE, J[off].shape))  # exactly the identity
        assert np.abs(J[~off] - EYE).max() > 1e-3
    np.testing.assert_allclose(J[~off], J_full[~off], rtol=0, atol=1e-5)
    # the deformation concentrates on the masked region
    disp = np.linalg.norm(X - V, axis=1)
    inside = np.zeros(len(V), bool)
    inside[F[mask == 1].ravel()] = True
    assert disp[inside].mean() > 2 * disp[V[:, 2] < -0.5].mean()


def test_soft_mask_gives_each_face_its_own_time(setup):
    model, V, F, ctx_S, ctx_T, _ = setup
    mask = geodesic_ball_mask(V, F, 0, radius=0.5, falloff=0.8)
    levels = np.unique(np.round(mask, 12))
    assert len(levels) > 5  # really soft
    interp = ip.Interpolator(model, ctx_S, ctx_T)
    _, J_soft = interp.frame(1.0, mask=mask, return_jacobians=True)
    # face j with mask a has the Jacobian the whole shape has at time a
    for a in (0.0, levels[len(levels) // 3], levels[2 * len(levels) // 3], 1.0):
        faces = np.flatnonzero(np.isclose(mask, a, rtol=0, atol=1e-12))
        _, J_a = interp.frame(float(a), return_jacobians=True)
        np.testing.assert_allclose(J_soft[faces], J_a[faces], rtol=0, atol=1e-5)
    # between the two binary extremes: the deviation from identity is zero where the mask is,
    # full where it is 1, and grows with the mask (here in the generator's near-linear regime)
    dev = np.linalg.norm(J_soft - EYE, axis=(1, 2))
    _, J_full = interp.frame(1.0, return_jacobians=True)
    dev_full = np.linalg.norm(J_full - EYE, axis=(1, 2))
    ratio = dev[mask > 0.05] / dev_full[mask > 0.05]
    order = np.argsort(mask[mask > 0.05])
    bins = [ratio[order][b].mean() for b in np.array_split(np.arange(order.size), 4)]
    assert np.all(np.diff(bins) > 0)
    assert np.all(dev[mask == 0] == 0)


@pytest.mark.slow
def test_pose_mixing_with_complementary_masks(setup):
    model, V, F, ctx_S, ctx_T, ctx_T2 = setup
    M = mask_from_vertices(F, len(V), np.flatnonzero(V[:, 0] > 0), rule="min")
    masks = np.stack([M, 1 - M])
    codes = ip.encode(model, ctx_S, [ctx_T, ctx_T2])
    assert codes.shape == (2, model.config.code_dim)
    Z = ip.mix_codes(codes, masks)
    np.testing.assert_allclose(Z[M == 1], np.broadcast_to(codes[0], Z[M == 1].shape))
    np.testing.assert_allclose(Z[M == 0], np.broadcast_to(codes[1], Z[M == 0].shape))
    _, J_mix = ip.Interpolator(model, ctx_S, code=Z).frame(1.0, return_jacobians=True)
    _, J1 = ip.Interpolator(model, ctx_S, ctx_T).frame(1.0, return_jacobians=True)
    _, J2 = ip.Interpolator(model, ctx_S, ctx_T2).frame(1.0, return_jacobians=True)
    np.testing.assert_allclose(J_mix[M == 1], J1[M == 1], rtol=0, atol=1e-5)
    np.testing.assert_allclose(J_mix[M == 0], J2[M == 0], rtol=0, atol=1e-5)
    X_mix = ip.mix_poses(model, ctx_S, [ctx_T, ctx_T2], masks)
    np.testing.assert_allclose(X_mix, ip.Interpolator(model, ctx_S, code=Z).frame(1.0), atol=1e-10)
    # one target under complementary masks is the target's reconstruction
    X_same = ip.mix_poses(model, ctx_S, [ctx_T, ctx_T], masks)
    np.testing.assert_allclose(X_same, ip.reconstruct(model, ctx_S, ctx_T), rtol=0, atol=1e-5)
    # full masks on two copies: the sum is 2 z, the paper's 1/k normalisation gives back z
    full = np.ones((2, len(F)))
    X_norm = ip.mix_poses(model, ctx_S, [ctx_T, ctx_T], full, normalize=True)
    np.testing.assert_allclose(X_norm, ip.reconstruct(model, ctx_S, ctx_T), rtol=0, atol=1e-5)
    X_sum = ip.mix_poses(model, ctx_S, [ctx_T, ctx_T], full)
    X_twice = ip.Interpolator(model, ctx_S, ctx_T, allow_extrapolation=True).frame(2.0)
    np.testing.assert_allclose(X_sum, X_twice, rtol=0, atol=1e-5)
    with pytest.raises(ValueError, match="one mask per target"):
        ip.mix_poses(model, ctx_S, [ctx_T, ctx_T2], masks[:1])
    with pytest.raises(ValueError, match="same length"):
        ip.mix_codes(codes, [M, M[:-1]])
    with pytest.raises(ValueError, match=r"\(k, m\)"):
        ip.mix_codes(codes, M)


def test_code_mix_by_named_regions(setup):
    model, V, F, ctx_S, ctx_T, ctx_T2 = setup
    M = mask_from_vertices(F, len(V), np.flatnonzero(V[:, 0] > 0), rule="min")
    top = mask_from_vertices(F, len(V), np.flatnonzero(V[:, 2] > 0.5), rule="min")
    mix = ip.CodeMix(model, ctx_S, {"a": ctx_T, "b": ctx_T2.V}, {"right": M, "left": 1 - M, "top": top})
    codes = ip.encode(model, ctx_S, [ctx_T, ctx_T2])
    np.testing.assert_allclose(mix.codes["a"], codes[0], rtol=0, atol=1e-6)
    np.testing.assert_allclose(mix.codes["b"], codes[1], rtol=0, atol=1e-6)
    # each region takes its target's code: the per-face code and the decoded shape of mix_poses
    Z = mix.code({"right": "a", "left": "b", "top": None})
    np.testing.assert_allclose(Z, ip.mix_codes(codes, np.stack([M, 1 - M])), rtol=0, atol=1e-6)
    X = mix({"right": "a", "left": "b", "top": None})
    np.testing.assert_allclose(X, ip.mix_poses(model, ctx_S, [ctx_T, ctx_T2], np.stack([M, 1 - M])), rtol=0, atol=1e-5)
    # two regions on one target: their union (clipped to 1), here the whole shape -> the reconstruction
    np.testing.assert_allclose(mix({"right": "a", "left": "a"}), ip.reconstruct(model, ctx_S, ctx_T), rtol=0, atol=1e-5)
    Z2 = mix.code({"right": "a", "top": "a"})
    np.testing.assert_allclose(Z2, np.clip(M + top, 0, 1)[:, None] * codes[0], rtol=0, atol=1e-6)
    # nothing assigned: the source
    np.testing.assert_allclose(mix({"right": None}), V, rtol=0, atol=1e-10)
    with pytest.raises(ValueError, match="unknown region"):
        mix({"nose": "a"})
    with pytest.raises(ValueError, match="unknown target"):
        mix({"right": "c"})
    with pytest.raises(ValueError, match="array target"):
        ip.CodeMix(model, ctx_S, {"a": V[:-1]}, {"right": M})
    with pytest.raises(ValueError, match="region 'right'"):
        ip.CodeMix(model, ctx_S, {"a": ctx_T}, {"right": M[:-1]})


def test_scan_target_is_encoded_on_its_own_mesh(setup, sphere):
    model, V, F, ctx_S, _, _ = setup
    Vs, Fs = sphere(3)  # another connectivity (642 vertices)
    ctx_scan = model.prepare(deform(Vs, 0), Fs, cache_dir=False)
    interp = ip.Interpolator(model, ctx_S, ctx_scan)
    with torch.no_grad():
        z_ref = (model.shape_code(ctx_scan) - model.shape_code(ctx_S)).numpy()
    np.testing.assert_allclose(interp.z.numpy(), z_ref, rtol=0, atol=1e-6)
    frames = interp.frames([0.0, 0.5, 1.0])
    assert frames.shape == (3, len(V), 3)
    np.testing.assert_allclose(frames[0], V, rtol=0, atol=1e-10)
    # a (V, F) pair works as well as a context (a pair of another connectivity is aligned unless asked not to)
    frames2 = ip.interpolate(model, (V, F), (deform(Vs, 0), Fs), [0.5], align=False)
    np.testing.assert_allclose(frames2[0], frames[1], rtol=0, atol=1e-6)


def test_bad_inputs(setup):
    model, V, F, ctx_S, ctx_T, _ = setup
    interp = ip.Interpolator(model, ctx_S, ctx_T)
    with pytest.raises(ValueError, match=f"{len(F) - 1} values but the source mesh has {len(F)} faces"):
        interp.frame(0.5, mask=np.ones(len(F) - 1))
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        interp.frame(0.5, mask=np.full(len(F), 1.5))
    with pytest.raises(ValueError, match="times must lie in"):
        interp.frames([0.0, 1.2])
    with pytest.raises(ValueError, match="faces"):
        interp.mask = np.ones(3)
    interp.mask = np.zeros(len(F))
    np.testing.assert_allclose(interp.frame(1.0), V, atol=1e-10)
    with pytest.raises(ValueError, match="exactly one of"):
        ip.Interpolator(model, ctx_S)
    with pytest.raises(ValueError, match="code must have shape"):
        ip.Interpolator(model, ctx_S, code=np.zeros(model.config.code_dim + 1))
    with pytest.raises(ValueError, match="SourceContext or EncodingContext"):
        ip.as_context(model, V)


def test_code_stats_against_numpy_pca():
    rng = np.random.default_rng(1)
    r, N = 6, 4000
    A = rng.standard_normal((r, r))
    true_cov = A @ np.diag([5.0, 3.0, 1.0, 0.5, 0.1, 0.01]) @ A.T
    mean = rng.standard_normal(r)
    codes = rng.multivariate_normal(mean, true_cov, size=N)
    stats = ip.CodeStats.fit(codes)
    np.testing.assert_allclose(stats.mean, codes.mean(0), atol=1e-12)
    evals, evecs = np.linalg.eigh(np.cov(codes.T))
    evals, evecs = evals[::-1], evecs[:, ::-1]
    np.testing.assert_allclose(stats.stddevs, np.sqrt(evals), rtol=1e-8)
    np.testing.assert_allclose(np.abs(stats.directions @ evecs), np.eye(r), atol=1e-6)
    np.testing.assert_allclose(stats.directions @ stats.directions.T, np.eye(r), atol=1e-12)
    np.testing.assert_allclose(stats.explained_variance_ratio, evals / evals.sum(), rtol=1e-8)
    # along: coordinates on the chosen direction are the sigmas, zero on the others
    along = stats.along(1, [-2.0, 0.0, 3.0])
    coords = stats.project(along)
    np.testing.assert_allclose(coords[:, 1] / stats.stddevs[1], [-2.0, 0.0, 3.0], atol=1e-10)
    np.testing.assert_allclose(np.delete(coords, 1, axis=1), 0.0, atol=1e-10)
    # samples have the fitted mean and covariance; seeded and Generator rngs agree
    S = stats.sample(20000, 7)
    np.testing.assert_array_equal(S, stats.sample(20000, np.random.default_rng(7)))
    np.testing.assert_allclose(S.mean(0), stats.mean, atol=0.1)
    np.testing.assert_allclose(np.cov(S.T), np.cov(codes.T), atol=0.25)
    S2 = stats.sample(50, 0, n_components=2)
    np.testing.assert_allclose(stats.project(S2)[:, 2:], 0.0, atol=1e-10)
    with pytest.raises(ValueError, match="N >= 2"):
        ip.CodeStats.fit(codes[:1])
    with pytest.raises(ValueError, match="direction must be"):
        stats.along(r, [1.0])


def test_code_stats_decode_on_model(setup):
    model, V, F, ctx_S, ctx_T, ctx_T2 = setup
    codes = ip.encode(model, ctx_S, np.stack([deform(V, 0), deform(V, 1), 0.5 * (deform(V, 0) + V)]))
    with torch.no_grad():
        np.testing.assert_allclose(codes[0], model.code(ctx_S, ctx_T).numpy(), atol=1e-6)
    stats = ip.CodeStats.fit(codes)
    assert stats.n_components == 2
    interp = ip.Interpolator(model, ctx_S, code=stats.mean)
    X = interp.decode(stats.along(0, [1.0])[0])
    assert X.shape == (len(V), 3) and np.all(np.isfinite(X))
    np.testing.assert_allclose(interp.decode(np.zeros(model.config.code_dim)), V, atol=1e-10)


@pytest.fixture(scope="module")
def hand(tmp_path_factory):
    """A small data_synth hand dataset (3 poses, 1000 faces, one scan), through its CLI."""
    import subprocess
    import sys

    from pandas_nb.dataset import load_dataset

    out = tmp_path_factory.mktemp("hand")
    subprocess.run([sys.executable, "-m", "data_synth", "make", "--family", "hand", "--n", "3", "--seed", "0",
                    "--out", str(out), "--faces", "1000", "--scans", "1", "--frames", "2", "--quiet"], check=True)
    return load_dataset(out)


@pytest.mark.slow
def test_part_mask_and_scan_target_on_a_synthetic_hand(hand):
    from pandas_nb.masks import mask_from_parts

    model = random_model(seed=3)
    ds = hand
    ctx_S = model.prepare(ds.source, ds.F, cache_dir=False)
    index = [p for p in ds.part_names if p.startswith("index")]
    mask = mask_from_parts(ds.F, ds.labels, index, part_names=ds.part_names, rule="min")
    assert 0 < mask.sum() < 0.3 * len(mask)
    scan = ds.scans[0]
    assert len(scan.F) != len(ds.F)  # another connectivity
    ctx_scan = model.prepare(scan.V, scan.F, cache_dir=False)
    interp = ip.Interpolator(model, ctx_S, ctx_scan, mask=mask)
    X, J = interp.frame(1.0, return_jacobians=True)
    assert X.shape == ds.source.shape
    assert np.array_equal(J[mask == 0], np.broadcast_to(EYE, J[mask == 0].shape))
    # the deformation is on the index finger: vertices of other parts move less on average
    disp = np.linalg.norm(X - ds.source, axis=1)
    on_index = np.isin(ds.labels, [ds.part_names.index(p) for p in index])
    far = np.isin(ds.labels, [ds.part_names.index(p) for p in ds.part_names if p.startswith(("pinky", "forearm"))])
    assert disp[on_index].mean() > 3 * disp[far].mean()
    # mixing two dataset poses by complementary part masks, as a code
    others = [i for i in range(len(ds.V)) if i != ds.source_index]
    codes = ip.encode(model, ctx_S, ds.V[others])
    Z = ip.mix_codes(codes, np.stack([mask, 1 - mask]))
    np.testing.assert_allclose(Z[mask == 1], np.broadcast_to(codes[0], Z[mask == 1].shape))


# --------------------------------------------------------------------------- pose to pose


@pytest.mark.slow
def test_start_at_the_source_is_the_plain_interpolation(setup):
    model, V, F, ctx_S, ctx_T, _ = setup
    mask = geodesic_ball_mask(V, F, 5, radius=0.6, falloff=0.5)
    ts = np.linspace(0, 1, 4)
    for m_ in (None, mask):
        plain = ip.Interpolator(model, ctx_S, ctx_T, mask=m_)
        same = ip.Interpolator(model, ctx_S, ctx_T, mask=m_, start=ctx_S)
        np.testing.assert_array_equal(same.frames(ts), plain.frames(ts))
        np.testing.assert_array_equal(same.frame(0.3), plain.frame(0.3))
        assert torch.equal(same.code_at(0.3), plain.code_at(0.3))


def test_pose_to_pose_frames(setup):
    model, V, F, ctx_S, ctx_T, ctx_T2 = setup
    interp = ip.Interpolator(model, ctx_S, ctx_T2, start=ctx_T)
    zA = ip.Interpolator(model, ctx_S, ctx_T).z
    torch.testing.assert_close(interp.z_start, zA, rtol=0, atol=0)
    # t = 0 decodes z_A (A's reconstruction on the source's mesh), t = 1 decodes z_B
    np.testing.assert_allclose(interp.frame(0.0), interp.decode(zA.numpy()), rtol=0, atol=0)
    np.testing.assert_allclose(interp.frame(0.0), ip.Interpolator(model, ctx_S, ctx_T).frame(1.0), rtol=0, atol=1e-6)
    np.testing.assert_allclose(interp.frame(1.0), ip.Interpolator(model, ctx_S, ctx_T2).frame(1.0), rtol=0, atol=1e-6)
    # in between: the code (1 - t) z_A + t z_B, and frames() agrees with frame()
    torch.testing.assert_close(interp.code_at(0.25), 0.75 * zA + 0.25 * interp.z)
    ts = [0.0, 0.25, 0.5, 1.0]
    np.testing.assert_allclose(interp.frames(ts), np.stack([interp.frame(t) for t in ts]), rtol=0, atol=1e-6)


def test_pose_to_pose_masks_act_relative_to_the_start(setup):
    model, V, F, ctx_S, ctx_T, ctx_T2 = setup
    faces = np.flatnonzero(V[F].mean(1)[:, 2] > 0.2)
    mask = np.zeros(len(F))
    mask[faces] = 1.0
    interp = ip.Interpolator(model, ctx_S, ctx_T2, start=ctx_T, mask=mask)
    zA, zB = interp.z_start, interp.z
    code = interp.code_at(0.6)
    torch.testing.assert_close(code[faces], (zA + 0.6 * (zB - zA)).expand(len(faces), -1))
    off = np.setdiff1d(np.arange(len(F)), faces)
    torch.testing.assert_close(code[off], zA.expand(len(off), -1), rtol=0, atol=0)
    # outside the mask the Jacobians are A's: the shape stays at A's decoded pose there
    _, J = interp.frame(0.6, return_jacobians=True)
    _, J_A = ip.Interpolator(model, ctx_S, ctx_T).frame(1.0, return_jacobians=True)
    np.testing.assert_allclose(J[off], J_A[off], rtol=0, atol=1e-6)
    assert np.abs(J[faces] - J_A[faces]).max() > 1e-3
    # a zero mask keeps A's decoded pose at every t
    still = ip.Interpolator(model, ctx_S, ctx_T2, start=ctx_T, mask=np.zeros(len(F)))
    np.testing.assert_allclose(still.frame(0.8), interp.frame(0.0), rtol=0, atol=1e-6)


def test_moved_context_gives_the_code_of_the_moved_mesh(setup):
    from scipy.spatial.transform import Rotation

    model, V, F, ctx_S, ctx_T, _ = setup
    R = Rotation.from_rotvec([0.3, -0.2, 0.5]).as_matrix()
    moved = model.moved(ctx_T, R, [1.0, 2.0, 3.0])
    fresh = model.prepare(ctx_T.V @ R.T + [1.0, 2.0, 3.0], F, cache_dir=False)
    with torch.no_grad():
        torch.testing.assert_close(model.shape_code(moved), model.shape_code(fresh), rtol=1e-5, atol=1e-5)
    assert moved.key == fresh.key
    with pytest.raises(ValueError, match="rotation matrix"):
        model.moved(ctx_T, np.diag([1.0, 1.0, -1.0]))


@pytest.fixture(scope="module")
def shipped_hand():
    """The shipped hand model, its rest pose, a pose, and that pose meshed again at the scan density."""
    import data_synth
    from pandas_nb.checkpoint import load_checkpoint

    model = load_checkpoint("hand")
    T = data_synth.make_template("hand")
    T2 = data_synth.make_template("hand", faces=2 * len(T.F))
    params = data_synth.sample_poses(T, 1, np.random.default_rng(3))[0]
    return model, (np.array(T.V), np.array(T.F)), T.pose(params), (T2.pose(params), np.array(T2.F))


@pytest.mark.slow
def test_a_rotated_scan_is_aligned_before_encoding(shipped_hand):
    """A copy of a pose with another connectivity, turned by 20 degrees: aligned, it reconstructs like
    the unturned copy (both go through the alignment); unaligned, it does not."""
    from scipy.spatial.transform import Rotation

    from pandas_nb.metrics import rms_over_diag

    model, source, truth, (V2, F2) = shipped_hand
    R = Rotation.from_rotvec(np.radians(20.0) * np.array([0.0, 1.0, 1.0]) / np.sqrt(2)).as_matrix()
    turned = V2 @ R.T + [0.1, -0.05, 0.2]
    err = lambda target, **kw: rms_over_diag(ip.Interpolator(model, source, target, **kw).frame(1.0),  # noqa: E731
                                             truth, align="centroid")
    aligned = ip.Interpolator(model, source, (turned, F2))
    e_turned = rms_over_diag(aligned.frame(1.0), truth, align="centroid")
    e_copy = err((V2, F2))
    e_unaligned = err((turned, F2), align=False)
    assert e_turned <= 1.5 * e_copy, (e_turned, e_copy)  # 0.0186 vs 0.0140 measured (the alignment leaves a few degrees)
    assert e_turned < 0.5 * e_unaligned, (e_turned, e_unaligned)  # 0.072 without alignment
    assert aligned.alignment is not None and abs(aligned.alignment.angle_degrees - 20.0) < 8.0
    assert ip.Interpolator(model, source, (V2, F2), align=False).alignment is None
