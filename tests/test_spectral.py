"""Spectral aggregator: coefficients, sign / eigenspace-rotation invariance, remeshing, pooling."""

import igl
import numpy as np
import pytest
import torch

from pandas_nb.config import PaNDaSConfig
from pandas_nb.mesh import face_areas
from pandas_nb.nn import PaNDaS
from pandas_nb.operators import compute_eigenbasis, icosphere
from pandas_nb.operators import vertex_to_face
from pandas_nb.spectral import (DESCRIPTORS, BandDescriptor, GramDescriptor, MagnitudeDescriptor, MaxPool, MeanPool,
                                SignedDescriptor, SpectralAggregator, band_sizes, band_weights, make_descriptor,
                                default_band_max, eigenvalue_groups, gram_scaling,
                                make_aggregator, spectral_band_descriptor, spectral_coefficients,
                                spectral_descriptor, spectral_gram_descriptor, sphere_degrees)

from conftest import bend, finger


@pytest.fixture(scope="module")
def sphere2():
    V, F = icosphere(2)
    eb = compute_eigenbasis(V, F, 16)
    fe = vertex_to_face(F, eb.evecs)
    return V, F, eb, torch.as_tensor(face_areas(V, F)), torch.as_tensor(fe)


def test_coefficients_match_loop_reference(sphere2):
    V, F, eb, A, fe = sphere2
    b = torch.as_tensor(np.random.default_rng(0).normal(size=(len(F), 3)))
    p = spectral_coefficients(b, A, fe)
    total = float(A.sum())
    ref = np.zeros((16, 3))
    for k in range(16):
        for j in range(len(F)):
            ref[k] += float(A[j]) * b[j].numpy() * float(fe[j, k]) * np.sqrt(total) / total
    np.testing.assert_allclose(p.numpy(), ref, rtol=1e-10, atol=1e-12)
    # constant features: only the constant eigenvector sees them, with coefficient ~1
    p1 = spectral_coefficients(torch.ones(len(F), 1, dtype=torch.float64), A, fe)
    assert abs(float(p1[0, 0])) == pytest.approx(1.0, abs=1e-2)
    assert float(p1[1:].abs().max()) < 1e-2


def test_eigenvalue_groups_on_sphere(sphere2):
    V, F, eb, A, fe = sphere2
    # the sphere's eigenspaces l = 0, 1, 2 have dimensions 1, 3, 5 (icosahedral symmetry keeps them
    # exact); l = 3 splits into 3 + 4 on the icosphere
    assert eigenvalue_groups(eb.evals, 1e-6).tolist() == [0] + [1] * 3 + [2] * 5 + [3] * 3 + [4] * 4
    assert eigenvalue_groups(eb.evals, 0.0).tolist() == list(range(16))
    with pytest.raises(ValueError, match="sorted"):
        eigenvalue_groups([2.0, 1.0], 1e-3)


def test_descriptor_invariant_to_signs_and_eigenspace_rotations(sphere2):
    V, F, eb, A, fe = sphere2
    rng = np.random.default_rng(1)
    b = torch.as_tensor(rng.normal(size=(len(F), 4)) + V[F].mean(1)[:, :1])
    evals = torch.as_tensor(eb.evals)
    agg = SpectralAggregator(4, 16, degenerate_rtol=1e-6)
    ref = agg(b, A, fe, evals)
    assert ref.shape == (64,)
    # sign flips: exactly invariant
    signs = torch.as_tensor(rng.choice([-1.0, 1.0], size=16))
    assert torch.equal(agg(b, A, fe * signs, evals), ref)
    # rotations inside the eigenspaces of dimensions 3, 5, 3, 4
    rot = fe.clone()
    for lo, hi in ((1, 4), (4, 9), (9, 12), (12, 16)):
        Q = torch.as_tensor(np.linalg.qr(rng.normal(size=(hi - lo, hi - lo)))[0])
        rot[:, lo:hi] = fe[:, lo:hi] @ Q
    torch.testing.assert_close(agg(b, A, rot, evals), ref, atol=1e-10, rtol=1e-8)
    # per-coefficient magnitudes (no grouping) are not invariant to those rotations
    single = SpectralAggregator(4, 16, degenerate_rtol=0.0)
    assert float((single(b, A, rot, evals) - single(b, A, fe, evals)).abs().max()) > 1e-3
    # gradient is finite at p = 0
    p = torch.zeros(3, 2, dtype=torch.float64, requires_grad=True)
    spectral_descriptor(p, np.array([0, 1, 1])).sum().backward()
    assert torch.isfinite(p.grad).all()


def test_gram_descriptor_invariance_and_diagonal(sphere2):
    V, F, eb, A, fe = sphere2
    rng = np.random.default_rng(3)
    b = torch.as_tensor(rng.normal(size=(len(F), 3)) + V[F].mean(1))
    evals = torch.as_tensor(eb.evals)
    agg = SpectralAggregator(3, 16, degenerate_rtol=1e-6, descriptor="gram")
    ref = agg(b, A, fe, evals)
    assert ref.shape == (16 * 6,) and agg.out_dim == 96
    assert torch.equal(agg(b, A, fe * torch.as_tensor(rng.choice([-1.0, 1.0], size=16)), evals), ref)
    rot = fe.clone()
    for lo, hi in ((1, 4), (4, 9), (9, 12), (12, 16)):
        Q = torch.as_tensor(np.linalg.qr(rng.normal(size=(hi - lo, hi - lo)))[0])
        rot[:, lo:hi] = fe[:, lo:hi] @ Q
    torch.testing.assert_close(agg(b, A, rot, evals), ref, atol=1e-8, rtol=1e-6)
    # reference for one group: mean of outer products, upper triangle, signed square root
    p = spectral_coefficients(b, A, fe)
    groups = eigenvalue_groups(evals, 1e-6)
    G = (p[1:4, :, None] * p[1:4, None, :]).mean(0)
    iu = np.triu_indices(3)
    want = np.sign(G.numpy()[iu]) * (np.sqrt(np.abs(G.numpy()[iu]) + 1e-6) - 1e-3)
    np.testing.assert_allclose(spectral_gram_descriptor(p, groups)[2].numpy(), want, rtol=1e-10)
    # its diagonal is the magnitude descriptor (up to eps) and it keeps channel signs that |p| loses
    diag = spectral_gram_descriptor(p, groups)[:, [0, 3, 5]]
    np.testing.assert_allclose(diag.numpy(), spectral_descriptor(p, groups).numpy(), atol=1e-3)
    flipped = p * torch.tensor([1.0, -1.0, 1.0], dtype=p.dtype)
    assert torch.equal(spectral_descriptor(flipped, groups), spectral_descriptor(p, groups))
    assert not torch.allclose(spectral_gram_descriptor(flipped, groups), spectral_gram_descriptor(p, groups))
    q = torch.zeros(3, 2, dtype=torch.float64, requires_grad=True)
    spectral_gram_descriptor(q, np.array([0, 1, 1])).sum().backward()
    assert torch.isfinite(q.grad).all()
    with pytest.raises(ValueError, match="descriptor"):
        SpectralAggregator(3, 16, descriptor="cubic")


def test_signed_descriptor_is_the_plain_projection(sphere2):
    V, F, eb, A, fe = sphere2
    b = torch.as_tensor(np.random.default_rng(4).normal(size=(len(F), 3)))
    agg = SpectralAggregator(3, 16, descriptor="signed")
    out = agg(b, A, fe, torch.as_tensor(eb.evals))
    assert agg.out_dim == 48
    torch.testing.assert_close(out, spectral_coefficients(b, A, fe).flatten(), rtol=0, atol=0)
    # not sign invariant (that is the point of the ablation)
    assert not torch.allclose(agg(b, A, -fe, torch.as_tensor(eb.evals)), out)


def test_band_weights_and_sizes():
    f = sphere_degrees(torch.as_tensor([0.0, 2.0, 2.0, 6.0, 12.0, 4.5 * 5.5, 30.0], dtype=torch.float64),
                       torch.tensor(4 * np.pi, dtype=torch.float64))
    np.testing.assert_allclose(f.numpy(), [0, 1, 1, 2, 3, 4.5, 5], atol=1e-12)
    W = band_weights(f, 3, 2.0)  # centres 0, 1, 2, sigma 1
    assert W.shape == (7, 3)
    np.testing.assert_allclose(W[0].numpy(), np.exp(-0.5 * np.array([0.0, 1.0, 4.0])), rtol=1e-12)
    # the taper: 1 up to one band width below the last degree, 0 at it
    np.testing.assert_allclose(W[4].numpy(), np.exp(-0.5 * (3.0 - np.array([0.0, 1.0, 2.0])) ** 2), rtol=1e-12)
    np.testing.assert_array_equal(W[-1].numpy(), 0.0)
    assert float(W[5, 2]) == pytest.approx(0.5 * np.exp(-0.5 * 2.5**2), rel=1e-12)  # half way down the taper
    # band sizes: modes of degree l count 2l + 1 times
    ls = np.arange(60.0)
    want = [((2 * ls + 1) * np.exp(-0.5 * (ls - c) ** 2)).sum() for c in (0.0, 1.0, 2.0)]
    np.testing.assert_allclose(band_sizes(3, 2.0), want, rtol=1e-12)
    assert default_band_max(16, 6) == pytest.approx(2.5)
    with pytest.raises(ValueError, match="do not fit in 16 eigenvectors"):
        SpectralAggregator(4, 16, descriptor="bands", n_bands=6, band_max=3.0)


def test_band_descriptor_matches_a_loop_reference(sphere2):
    V, F, eb, A, fe = sphere2
    rng = np.random.default_rng(5)
    b = torch.as_tensor(rng.normal(size=(len(F), 3)) + V[F].mean(1))
    evals = torch.as_tensor(eb.evals)
    agg = SpectralAggregator(3, 16, descriptor="bands", n_bands=4)
    out = agg(b, A, fe, evals)
    assert out.shape == (4 * 6,) and agg.out_dim == 24
    band_max = agg.descriptor.band_max
    p = spectral_coefficients(b, A, fe).numpy()
    f = np.sqrt(eb.evals.clip(0) * float(A.sum()) / (4 * np.pi) + 0.25) - 0.5
    centres, sigma = np.linspace(0, band_max, 4), band_max / 3
    x = np.clip((f[-1] - f) / sigma, 0, 1)
    iu = np.triu_indices(3)
    for band, c in enumerate(centres):
        G = sum(np.exp(-0.5 * ((f[k] - c) / sigma) ** 2) * x[k] ** 2 * (3 - 2 * x[k]) * np.outer(p[k], p[k])
                for k in range(16)) / band_sizes(4, band_max)[band]
        want = np.sign(G[iu]) * (np.sqrt(np.abs(G[iu]) + 1e-6) - 1e-3)
        np.testing.assert_allclose(out.numpy()[6 * band:6 * band + 6], want, rtol=1e-9, atol=1e-12)
    # constant features c give p_0 = c and (up to the face quadrature) nothing else, so every band
    # holds w_b(0) c c^T / n_b: the mean-pool information, in band 0 with weight 1
    c = np.array([0.7, -0.3, 1.2])
    p_const = spectral_coefficients(torch.as_tensor(np.tile(c, (len(F), 1))), A, fe)
    W = band_weights(sphere_degrees(evals, A.sum()), 4, band_max)
    assert float(W[0, 0]) == 1.0
    D = spectral_band_descriptor(p_const, W, band_sizes(4, band_max), "rms")
    K = np.outer(c, c) / np.sqrt(0.5 * (c[:, None] ** 2 + c[None, :] ** 2))
    for band in range(4):
        alpha = float(W[0, band]) / band_sizes(4, band_max)[band]
        np.testing.assert_allclose(D[band].numpy(), np.sqrt(alpha) * K[iu], rtol=2e-2, atol=1e-4)


def test_band_descriptor_invariances(sphere2):
    V, F, eb, A, fe = sphere2
    rng = np.random.default_rng(6)
    b = torch.as_tensor(rng.normal(size=(len(F), 4)) + V[F].mean(1)[:, :1])
    evals = torch.as_tensor(eb.evals)
    for scaling in ("sqrt", "rms"):
        agg = SpectralAggregator(4, 16, descriptor="bands", scaling=scaling)
        ref = agg(b, A, fe, evals)
        assert torch.equal(agg(b, A, fe * torch.as_tensor(rng.choice([-1.0, 1.0], size=16)), evals), ref)
        rot = fe.clone()
        for lo, hi in ((1, 4), (4, 9), (9, 12), (12, 16)):  # the sphere's exact eigenspaces
            Q = torch.as_tensor(np.linalg.qr(rng.normal(size=(hi - lo, hi - lo)))[0])
            rot[:, lo:hi] = fe[:, lo:hi] @ Q
        torch.testing.assert_close(agg(b, A, rot, evals), ref, atol=1e-9, rtol=1e-7)
        perm = torch.as_tensor(rng.permutation(len(F)))
        torch.testing.assert_close(agg(b[perm], A[perm], fe[perm], evals), ref, atol=1e-12, rtol=1e-10)
        # a batch of meshes gives the single results (here the mesh and its copy scaled by 2: the
        # sphere-equivalent degrees do not change with the scale)
        batch = agg(torch.stack([b, b]), torch.stack([A, 4 * A]), torch.stack([fe, fe / 2]), torch.stack([evals, evals / 4]))
        torch.testing.assert_close(batch[0], ref)
        torch.testing.assert_close(batch[1], agg(b, 4 * A, fe / 2, evals / 4))
        torch.testing.assert_close(batch[1], ref, atol=1e-9, rtol=1e-7)


def _ellipse_descriptor(agg, eps):
    """The descriptor of fixed smooth features on an ellipsoid with semi-axes (1 + eps, 1 - eps, 0.6):
    its x and y modes are a near-degenerate pair that swaps order when eps changes sign."""
    V, F = icosphere(3)
    V = V * [1.0 + eps, 1.0 - eps, 0.6]
    eb = compute_eigenbasis(V, F, 16)
    c = V[F].mean(1)
    b = torch.as_tensor(np.stack([c[:, 0], c[:, 1] + 0.5 * c[:, 0] ** 2, c[:, 2] * c[:, 0]], 1))
    return agg(b, torch.as_tensor(face_areas(V, F)), torch.as_tensor(vertex_to_face(F, eb.evecs)), torch.as_tensor(eb.evals))


def test_bands_are_continuous_across_an_eigenvalue_crossing():
    """At eps = +d and -d the surface (and the features) differ by O(d) and so must a continuous
    descriptor; hard eigenvalue groups and plain coefficients jump by O(1) however small d is."""
    def jump(agg, d):
        a, b = _ellipse_descriptor(agg, d), _ellipse_descriptor(agg, -d)
        return float((a - b).norm() / a.norm())

    for scaling in ("sqrt", "rms"):
        bands = SpectralAggregator(3, 16, descriptor="bands", scaling=scaling)
        j = [jump(bands, d) for d in (0.02, 0.005)]
        assert j[0] < 0.1 and j[1] < 0.35 * j[0], j  # shrinks linearly with d (0.047, 0.012 measured)
    for agg in (SpectralAggregator(3, 16, descriptor="gram"), SpectralAggregator(3, 16, degenerate_rtol=1e-3),
                SpectralAggregator(3, 16, descriptor="signed")):
        assert jump(agg, 0.005) > 1.0  # 1.37-1.40 measured


def test_rms_scaling_is_lipschitz_where_the_square_root_is_steep():
    rng = np.random.default_rng(7)
    for scale in (1e-6, 1e-3, 1.0):
        q = torch.as_tensor(rng.normal(size=(5, 3)) * scale)
        h = torch.as_tensor(rng.normal(size=(5, 3))) * 1e-3 * scale
        G = lambda x: x.T @ x  # noqa: E731
        d_rms = float((gram_scaling(G(q + h), "rms") - gram_scaling(G(q), "rms")).norm() / h.norm())
        assert d_rms < 3.0, (scale, d_rms)
    q = torch.as_tensor(rng.normal(size=(5, 3)) * 1e-6)
    h = torch.as_tensor(rng.normal(size=(5, 3))) * 1e-9
    d_sqrt = float((gram_scaling((q + h).T @ (q + h), "sqrt") - gram_scaling(q.T @ q, "sqrt")).norm() / h.norm())
    assert d_sqrt > 1e-3  # slope ~ |q| / (2 sqrt(eps)): tiny coefficients barely register, then jump
    # the diagonal of the rms scaling is the coefficients' RMS
    p = torch.as_tensor(rng.normal(size=(4, 3)))
    d = torch.diagonal(gram_scaling(p.T @ p / 4, "rms", delta=0.0))
    torch.testing.assert_close(d, (p**2).mean(0).sqrt())
    with pytest.raises(ValueError, match="scaling"):
        gram_scaling(p.T @ p, "cube")


def test_pooling_alternatives(sphere2):
    V, F, eb, A, fe = sphere2
    b = torch.as_tensor(np.random.default_rng(2).normal(size=(len(F), 5)))
    mean = MeanPool(5)(b, A)
    np.testing.assert_allclose(mean.numpy(), (A.numpy()[:, None] * b.numpy()).sum(0) / A.numpy().sum(), rtol=1e-12)
    np.testing.assert_array_equal(MaxPool(5)(b).numpy(), b.numpy().max(0))
    perm = torch.randperm(len(F))
    torch.testing.assert_close(MeanPool(5)(b[perm], A[perm]), mean)
    # batched forms agree with single calls
    bb = torch.stack([b, 2 * b])
    torch.testing.assert_close(MeanPool(5)(bb, torch.stack([A, A]))[1], 2 * mean)
    agg = SpectralAggregator(5, 16, degenerate_rtol=1e-6)
    ev = torch.as_tensor(eb.evals)
    out = agg(bb, torch.stack([A, A]), torch.stack([fe, fe]), torch.stack([ev, ev]))
    torch.testing.assert_close(out[0], agg(b, A, fe, ev))
    assert make_aggregator("max", 5, 16).out_dim == 5 and make_aggregator("spectral", 5, 16).out_dim == 80
    with pytest.raises(ValueError, match="unknown aggregator"):
        make_aggregator("sum", 5, 16)


def _finger_at(level, angle_z, angle_y):
    V, F = finger(level)
    return bend(V, angle_z, angle_y), F


def _remesh_ratios(config):
    """Code change from remeshing over code change between poses, for the finger at level 2 against a
    finer unrelated icosphere tessellation (level 3) and a midpoint subdivision, and the model."""
    torch.manual_seed(0)
    model = PaNDaS(PaNDaSConfig.preset("cpu-fast", **config)).double()
    codes = {}
    Va, Fa = _finger_at(2, 0.6, 0.0)
    meshes = {"A": (Va, Fa), "A_fine": _finger_at(3, 0.6, 0.0), "B": _finger_at(2, -0.6, 0.3),
              "A_sub": igl.upsample(Va, Fa)}
    for name, (V, F) in meshes.items():
        codes[name] = model.shape_code(model.prepare(V, F, cache_dir=False)).detach()
    pose = float((codes["B"] - codes["A"]).norm())
    return {name: float((codes[name] - codes["A"]).norm()) / pose for name in ("A_fine", "A_sub")}, model, codes


#: the recommended spectral descriptor (see pandas_nb.spectral): band Gram matrices, Lipschitz scaling
BANDS = dict(spectral_descriptor="bands", n_spectral=32, spectral_scaling="rms")


def test_band_code_is_as_robust_to_remeshing_as_mean_pooling():
    """The paper's claim for the aggregator, on one random model: the band descriptor's code moves no
    more under remeshing than mean pooling's (same seed, so the same per-face features). Measured for
    3 seeds (level 2 -> 3 / subdivision): bands 0.061-0.068 / 0.040-0.047, mean 0.086-0.103 /
    0.089-0.106, max 0.044-0.070 / 0.019-0.038, hard-group gram 0.104-0.202 / 0.095-0.185."""
    bands, model, codes = _remesh_ratios(BANDS)
    mean, _, _ = _remesh_ratios(dict(aggregator="mean"))
    for name in ("A_fine", "A_sub"):
        assert bands[name] <= 1.1 * mean[name], (name, bands, mean)
        assert mean[name] < 0.15, mean
    # vertex reordering changes nothing (beyond round-off)
    Va, Fa = _finger_at(2, 0.6, 0.0)
    perm = np.random.default_rng(0).permutation(len(Va))
    inv = np.argsort(perm)
    zp = model.shape_code(model.prepare(Va[perm], inv[Fa], cache_dir=False)).detach()
    torch.testing.assert_close(zp, codes["A"], atol=1e-8, rtol=1e-6)


def test_moment_features_centred_second_moments():
    from pandas_nb.spectral import moment_features

    V, F = icosphere(2)
    V = V * [2.0, 1.0, 0.5] + [3.0, -1.0, 0.2]
    b = moment_features(V, F)
    A = face_areas(V, F)
    assert b.shape == (len(F), 9)
    mean = (A[:, None] * b).sum(0) / A.sum()
    np.testing.assert_allclose(mean[:3], 0.0, atol=1e-15)
    assert mean[3] > mean[4] > mean[5] > 0                     # x spread > y > z for these axes
    np.testing.assert_allclose(mean[6:], 0.0, atol=1e-4)       # symmetric: no cross moments
    np.testing.assert_allclose(b[:, 3:6], b[:, :3] ** 2)
    np.testing.assert_allclose(b[:, 6], b[:, 0] * b[:, 1])
    np.testing.assert_allclose(moment_features(V + 5.0, F), b, atol=1e-12)   # translation-free


def test_global_descriptors_are_the_aggregators(tmp_path):
    from pandas_nb.operators import vertex_to_face
    from pandas_nb.spectral import DESCRIPTOR_NAMES, global_descriptors, moment_features

    V, F = icosphere(3)
    V = V * [1.0, 1.3, 1.7] + 0.1 * V[:, :1] ** 2
    b = moment_features(V, F)
    out = global_descriptors(V, F, b, n_coeffs=8, cache_dir=tmp_path)
    assert tuple(out) == DESCRIPTOR_NAMES
    assert out["spectral, magnitude"].shape == (8 * 9,) and out["spectral, Gram"].shape == (8 * 45,)
    eb = compute_eigenbasis(V, F, 8)
    args = (torch.as_tensor(b), torch.as_tensor(face_areas(V, F)), torch.as_tensor(vertex_to_face(F, eb.evecs)),
            torch.as_tensor(eb.evals))
    for name, agg in [("spectral, magnitude", SpectralAggregator(9, 8)),
                      ("spectral, Gram", SpectralAggregator(9, 8, descriptor="gram")),
                      ("mean pool", MeanPool(9)), ("max pool", MaxPool(9))]:
        np.testing.assert_allclose(out[name], agg(*args).numpy(), atol=1e-9)
    # renumbering the vertices and faces changes nothing
    perm = np.random.default_rng(0).permutation(len(V))
    inv = np.argsort(perm)
    fperm = np.random.default_rng(1).permutation(len(F))
    again = global_descriptors(V[perm], inv[F][fperm], b[fperm], n_coeffs=8, cache_dir=tmp_path)
    for name in DESCRIPTOR_NAMES:
        np.testing.assert_allclose(again[name], out[name], atol=1e-7)
    with pytest.raises(ValueError, match="per-face features"):
        global_descriptors(V, F, b[:-1], n_coeffs=8, cache_dir=tmp_path)


def test_remesh_ratio():
    from pandas_nb.spectral import remesh_ratio

    ref = np.array([1.0, 2.0, 3.0])
    others = ref + np.array([[3.0, 0, 0], [0, 0, -5.0]])        # mean distance 4
    np.testing.assert_allclose(remesh_ratio(ref, ref + [[0, 0.4, 0], [0.8, 0, 0]], others), [0.1, 0.2])
    assert remesh_ratio(ref, ref + [0, 0, 2.0], others) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="undefined"):
        remesh_ratio(ref, ref, [ref, ref])
    with pytest.raises(ValueError, match="one d"):
        remesh_ratio(ref, ref[:2], others)


def test_descriptor_registry_one_class_per_name(sphere2):
    """Each configuration name builds its class, which computes the descriptor function of the
    module on the coefficients; options go only to the classes that take them."""
    V, F, eb, A, fe = sphere2
    b = torch.as_tensor(np.random.default_rng(8).normal(size=(len(F), 3)))
    evals = torch.as_tensor(eb.evals)
    p = spectral_coefficients(b, A, fe)
    groups = eigenvalue_groups(eb.evals, 1e-3)
    assert list(DESCRIPTORS) == ["magnitude", "gram", "bands", "signed"]
    classes = {"magnitude": MagnitudeDescriptor, "gram": GramDescriptor, "bands": BandDescriptor,
               "signed": SignedDescriptor}
    want = {"magnitude": spectral_descriptor(p, groups).flatten(), "gram": spectral_gram_descriptor(p, groups).flatten(),
            "signed": p.flatten()}
    for name, cls in classes.items():
        desc = make_descriptor(name, 3, 16)
        assert type(desc) is cls and DESCRIPTORS[name] is cls
        out = SpectralAggregator(3, 16, descriptor=name)(b, A, fe, evals)
        assert out.shape == (desc.out_dim,)
        torch.testing.assert_close(desc(p, evals, A.sum()), out, rtol=0, atol=0)
        if name in want:
            torch.testing.assert_close(out, want[name], rtol=0, atol=0)
        # a descriptor module can be given instead of its name
        torch.testing.assert_close(SpectralAggregator(3, 16, descriptor=desc)(b, A, fe, evals), out, rtol=0, atol=0)
    with pytest.raises(ValueError, match="takes no option"):
        make_descriptor("magnitude", 3, 16, n_bands=4)
    with pytest.raises(ValueError, match="scaling"):
        make_descriptor("gram", 3, 16, scaling="cube")
    # one set of settings builds any aggregator: each class gets what it takes
    settings = dict(degenerate_rtol=1e-3, n_bands=4, band_max=None, scaling="rms")
    for name, desc, size in [("spectral", "magnitude", 48), ("spectral", "bands", 24), ("mean", "gram", 3),
                             ("max", "bands", 3)]:
        assert make_aggregator(name, 3, 16, desc, **settings).out_dim == size
    assert make_aggregator("spectral", 3, 16, "bands", **settings).descriptor.scaling == "rms"
