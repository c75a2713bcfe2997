"""DiffusionNet layers, the Jacobian generator, the PaNDaS model and the loss."""

import numpy as np
import pytest
import scipy.linalg
import torch

from pandas_nb.losses import (jacobian_normals, normal_cosine_loss, pandas_loss, rms_over_diag,
                              tangent_jacobian_mse, vertex_mse)
from pandas_nb.mesh import face_normals
from pandas_nb.config import PaNDaSConfig
from pandas_nb.nn import DiffusionNet, JacobianGenerator, PaNDaS, diffusion_tensors
from pandas_nb.nn.generator import GroupNorm
from pandas_nb.nn.diffusion_net import (DENORMAL_FLOOR, LearnedTimeDiffusion, SpatialGradientFeatures,
                                        stack_diffusion_tensors)
from pandas_nb.operators import compute_diffusion_operators, cotan_laplacian, icosphere, mass_matrix
from pandas_nb.poisson import PoissonSolver

from conftest import bend, finger


@pytest.fixture(scope="module")
def sphere1():
    V, F = icosphere(1)  # 42 vertices: the full eigenbasis is cheap
    return V, F, compute_diffusion_operators(V, F, len(V))


def test_spectral_diffusion_matches_matrix_exponential(sphere1):
    """With the full eigenbasis, spectral diffusion is exp(-t M^-1 L) x (dense reference)."""
    V, F, ops = sphere1
    dt = diffusion_tensors(ops, F, dtype=torch.float64)
    layer = LearnedTimeDiffusion(3).double()
    times = torch.tensor([0.0, 0.05, 0.4], dtype=torch.float64)
    with torch.no_grad():
        layer.diffusion_time.copy_(times)
    x = torch.as_tensor(np.random.default_rng(0).normal(size=(len(V), 3)))
    out = layer(x, dt.mass, dt.evals, dt.evecs).detach().numpy()
    A = np.linalg.solve(mass_matrix(V, F).toarray(), cotan_laplacian(V, F).toarray())
    for c, t in enumerate(times.tolist()):
        ref = scipy.linalg.expm(-max(t, 1e-8) * A) @ x[:, c].numpy()
        np.testing.assert_allclose(out[:, c], ref, atol=1e-8)


def test_denormal_guard_gives_exact_zeros():
    layer = LearnedTimeDiffusion(2)
    with torch.no_grad():
        layer.diffusion_time.copy_(torch.tensor([1.0, 50.0]))
    evals = torch.linspace(0, 100, 64)
    c = layer.coefficients(evals).detach()
    assert c.dtype == torch.float32
    # exp(-5000) underflows: no denormals, no tiny values, exact zeros instead
    assert not ((c > 0) & (c < DENORMAL_FLOOR)).any()
    assert (c[:, 1][evals * 50 > 70] == 0).all()
    ref = np.exp(-evals.numpy().astype(np.float64))
    ref[ref < DENORMAL_FLOOR] = 0.0
    np.testing.assert_allclose(c[:, 0].numpy(), ref, rtol=1e-5, atol=0)
    assert (c[:, 0] > 0).sum() > 40  # moderate times keep most coefficients


def test_gradient_features_invariant_to_tangent_frame_rotation():
    torch.manual_seed(0)
    layer = SpatialGradientFeatures(5).double()
    gx, gy = torch.randn(30, 5, dtype=torch.float64), torch.randn(30, 5, dtype=torch.float64)
    theta = torch.rand(30, 1, dtype=torch.float64) * 6.28  # one frame rotation per vertex
    rx = torch.cos(theta) * gx - torch.sin(theta) * gy
    ry = torch.sin(theta) * gx + torch.cos(theta) * gy
    torch.testing.assert_close(layer(gx, gy), layer(rx, ry))
    # and it is not trivially constant
    assert layer(gx, gy).std() > 0.1


def test_diffusion_net_faces_batch_and_eigenbasis_invariance(sphere1):
    V, F, ops = sphere1
    torch.manual_seed(1)
    net = DiffusionNet(3, 4, width=8, n_blocks=2, outputs_at="faces").double()
    with torch.no_grad():
        for b in net.blocks:
            b.diffusion.diffusion_time.uniform_(0.0, 0.3)
    dt = diffusion_tensors(ops, F, 16, dtype=torch.float64)
    x = torch.as_tensor(V)
    out = net(x, dt)
    assert out.shape == (len(F), 4)
    net_v = DiffusionNet(3, 4, width=8, n_blocks=2, outputs_at="vertices").double()
    net_v.load_state_dict(net.state_dict())
    xv = net_v(x, dt)
    torch.testing.assert_close(out, (xv[F[:, 0]] + xv[F[:, 1]] + xv[F[:, 2]]) / 3)
    # icosphere(1): eigenvalue groups of size 1, 3, 5, 3, 4 -> the first 16 eigenvectors are whole
    # eigenspaces; flipping signs and rotating inside them changes nothing
    evecs = dt.evecs.clone()
    rng = np.random.default_rng(0)
    for lo, hi in ((1, 4), (4, 9), (12, 16)):
        Q = torch.as_tensor(np.linalg.qr(rng.normal(size=(hi - lo, hi - lo)))[0])
        evecs[:, lo:hi] = evecs[:, lo:hi] @ Q
    evecs[:, 9:12] *= torch.as_tensor(rng.choice([-1.0, 1.0], size=3))
    torch.testing.assert_close(net(x, dt._replace(evecs=evecs)), out, atol=1e-10, rtol=1e-8)
    # a batch of two meshes gives what two single calls give
    V2 = V * [1.0, 1.4, 0.7]
    dt2 = diffusion_tensors(compute_diffusion_operators(V2, F, 16), F, dtype=torch.float64)
    both = net(torch.stack([x, torch.as_tensor(V2)]), stack_diffusion_tensors([dt, dt2]))
    torch.testing.assert_close(both[0], out)
    torch.testing.assert_close(both[1], net(torch.as_tensor(V2), dt2))
    with pytest.raises(ValueError, match="expected input of shape"):
        net(x[:, :2], dt)


def _randomise(module, seed=0):
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in module.parameters():
            p.copy_(torch.randn(p.shape, generator=g, dtype=p.dtype) * 0.5)


def test_generator_identity_at_zero_code_is_exact():
    gen = JacobianGenerator(6, 5, width=16, n_layers=3, groups=4).double()
    _randomise(gen)  # not just the zero-initialised last layer: any weights
    u = torch.randn(50, 6, dtype=torch.float64)
    eye = torch.eye(3, dtype=torch.float64).expand(50, 3, 3)
    assert torch.equal(gen(u, torch.zeros(5, dtype=torch.float64)), eye)
    z = torch.randn(5, dtype=torch.float64)
    mask = (torch.arange(50) % 3 == 0).to(torch.float64)
    J = gen(u, mask[:, None] * z)
    assert torch.equal(J[mask == 0], eye[mask == 0])  # unmasked faces: exactly identity
    assert (J[mask == 1] - eye[mask == 1]).abs().amax(dim=(1, 2)).min() > 1e-6
    # one code per shape (split first layer) equals the code repeated on every face
    torch.testing.assert_close(gen(u, z), gen(u, z.expand(50, 5)))
    torch.testing.assert_close(gen.raw_shared(u, z), gen.raw(u, z.expand(50, 5)))
    # batched form, same values
    Jb = gen(u, torch.stack([torch.zeros(5, dtype=torch.float64), z]), batched=True)
    assert torch.equal(Jb[0], eye)
    torch.testing.assert_close(Jb[1], gen(u, z))
    # the identity at z=0 also holds at initialisation for a float32 generator
    g32 = JacobianGenerator(6, 5, width=16, n_layers=3, groups=4)
    assert torch.equal(g32(u.float(), torch.randn(5)), torch.eye(3).expand(50, 3, 3))
    with pytest.raises(ValueError, match="code must be"):
        gen(u, torch.zeros(49, 5, dtype=torch.float64))
    # the active-faces path: h runs on the masked faces only, with a cached h(u, 0)
    Z = torch.stack([mask[:, None] * z, 0.5 * mask[:, None] * z])  # (2, 50, 5)
    h0 = gen.reference(u)
    torch.testing.assert_close(h0, gen.raw(u, torch.zeros(50, 5, dtype=torch.float64)))
    Ja = gen.jacobians_at(u, Z, h0=h0)
    torch.testing.assert_close(Ja, gen(u, Z, batched=True))
    assert torch.equal(Ja[:, mask == 0], eye[None, mask == 0].expand(2, -1, 3, 3))
    calls = []
    gen.hidden.register_forward_hook(lambda mod, inp, out: calls.append(inp[0].shape[0]))
    gen.jacobians_at(u, Z, h0=h0)
    assert calls == [2 * int(mask.sum())]  # one pass over the active faces of both codes
    with pytest.raises(ValueError, match="per-face codes"):
        gen.jacobians_at(u, z)


def test_group_norm_matches_torch():
    torch.manual_seed(0)
    ours, ref = GroupNorm(4, 16).double(), torch.nn.GroupNorm(4, 16).double()
    with torch.no_grad():
        ours.weight.uniform_(0.5, 2.0)
        ours.bias.normal_()
    ref.load_state_dict(ours.state_dict())
    x = torch.randn(40, 16, dtype=torch.float64, requires_grad=True)
    torch.testing.assert_close(ours(x), ref(x))
    g1 = torch.autograd.grad(ours(x).sin().sum(), x)[0]
    g2 = torch.autograd.grad(ref(x).sin().sum(), x)[0]
    torch.testing.assert_close(g1, g2)


@pytest.fixture(scope="module")
def finger_model():
    torch.manual_seed(0)
    model = PaNDaS(PaNDaSConfig.preset("tiny"))
    _randomise(model.h, 3)
    V, F = finger(2)
    S = model.prepare(V, F, cache_dir=False)
    T = model.prepare(bend(V, 0.7, 0.2), F, cache_dir=False)
    return model, S, T


def test_model_zero_code_returns_source(finger_model):
    model, S, T = finger_model
    X, J = model.decode(S, torch.zeros(model.config.code_dim))
    assert torch.equal(J, torch.eye(3).expand(S.n_faces, 3, 3))
    assert X.dtype == torch.float64 and float((X - S.verts).detach().abs().max()) < 1e-10
    assert torch.equal(model.code(S, S), torch.zeros(model.config.code_dim))
    torch.testing.assert_close(model(S, S), S.verts, atol=1e-10, rtol=0)


def test_model_code_decode_and_masks(finger_model):
    model, S, T = finger_model
    z = model.code(S, T)
    assert z.shape == (model.config.code_dim,) and float(z.detach().abs().max()) > 0
    torch.testing.assert_close(z, model.shape_code(T) - model.shape_code(S))
    u = model.local_features(S)
    assert u.shape == (S.n_faces, model.config.local_dim)
    X, J = model.decode(S, z, u)
    assert X.shape == (S.n_vertices, 3) and J.shape == (S.n_faces, 3, 3)
    torch.testing.assert_close(model(S, T), X)
    # the default translation is the source's vertex mean
    torch.testing.assert_close(X.mean(0), S.verts.mean(0))
    # a per-face mask: masked-out faces keep the identity exactly
    mask = torch.as_tensor(S.V[S.F].mean(1)[:, 0] > 0.5, dtype=torch.float32)
    _, Jm = model.decode(S, mask[:, None] * z, u)
    assert torch.equal(Jm[mask == 0], torch.eye(3).expand(int((mask == 0).sum()), 3, 3))
    torch.testing.assert_close(Jm[mask == 1], J[mask == 1])
    # batched reconstruction agrees with single calls
    Xb, _ = model.reconstruct(S, [T, S])
    torch.testing.assert_close(Xb[0], X, atol=1e-5, rtol=1e-5)
    with pytest.raises(ValueError, match="per-face code"):
        model.decode(S, torch.zeros(3, model.config.code_dim))
    assert model.prepare(S.V, S.F, cache_dir=False) is S  # content cache


def test_model_gradients_reach_every_part(finger_model):
    model, S, T = finger_model
    model.zero_grad()
    X, J = model.reconstruct(S, [T], S.component_centroids(T.verts)[None])
    loss, _ = pandas_loss(X, T.verts[None], J, S.edges, T.face_normals[None], 0.1)
    loss.backward()
    for name in ("g.first.weight", "f.features.first.weight", "f.linear.weight", "h.out.weight",
                 "g.blocks.0.diffusion.diffusion_time"):
        p = dict(model.named_parameters())[name]
        assert p.grad is not None and float(p.grad.abs().max()) > 0, name


def test_config_validation_and_roundtrip():
    cfg = PaNDaSConfig.preset("cpu-fast", aggregator="max")
    assert PaNDaSConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError, match="unknown settings"):
        PaNDaSConfig.from_dict({**cfg.to_dict(), "colour": 1})
    with pytest.raises(ValueError, match="aggregator"):
        PaNDaSConfig(aggregator="sum")
    with pytest.raises(ValueError, match="width"):
        PaNDaSConfig(width=0)
    with pytest.raises(ValueError, match="unknown preset"):
        PaNDaSConfig.preset("huge")


def test_config_parts_settings_by_name_and_their_round_trip():
    import dataclasses

    from pandas_nb.config import LossConfig, NJFConfig, PaNDaSArchitecture, ResolutionConfig

    cfg = PaNDaSConfig.preset("tiny", lambda_n=0.5, encode_faces=100)
    assert isinstance(cfg.arch, PaNDaSArchitecture) and isinstance(cfg.resolution, ResolutionConfig)
    assert (cfg.arch.code_dim, cfg.loss.lambda_n, cfg.resolution.encode_faces) == (8, 0.5, 100)
    assert (cfg.code_dim, cfg.lambda_n, cfg.encode_faces) == (8, 0.5, 100)  # settings by name
    assert set(cfg.to_dict()) == {"arch", "loss", "resolution"} and cfg.to_dict()["loss"] == {"lambda_n": 0.5, "lambda_j": 0.0, "vertex_weighting": "uniform", "motion_floor": 0.1}
    # dataclasses.replace takes settings by name and never shares a part with the original
    other = dataclasses.replace(cfg, coord_scale=2.0, lambda_j=1.0)
    assert (other.arch.coord_scale, other.loss.lambda_j, cfg.arch.coord_scale, cfg.loss.lambda_j) == (2.0, 1.0, 1.0, 0.0)
    assert other.arch is not cfg.arch and other.resolution == cfg.resolution and other != cfg
    cfg.local_features_at = "coarse"  # assigning a setting by name sets its part's field
    assert cfg.resolution.local_features_at == "coarse"
    # parts and named settings combine; a named setting wins
    mixed = PaNDaSConfig(loss=LossConfig(lambda_n=0.1, lambda_j=0.2), lambda_j=0.3)
    assert (mixed.loss.lambda_n, mixed.loss.lambda_j) == (0.1, 0.3)
    for c in (cfg, mixed, NJFConfig.preset("tiny", lambda_j=1.0)):
        assert type(c).from_dict(c.to_dict()) == c
    with pytest.raises(ValueError, match="unknown settings"):
        PaNDaSConfig(wings=2)
    with pytest.raises(ValueError, match="unknown settings"):
        PaNDaSConfig.from_dict({"arch": {"wings": 2}})
    with pytest.raises(ValueError, match="must be a LossConfig"):
        PaNDaSConfig(loss={"lambda_n": 1.0})
    with pytest.raises(AttributeError, match="no setting"):
        cfg.colour = 1
    with pytest.raises(ValueError, match="lambda_n"):
        NJFConfig(lambda_n=-1.0)
    assert not hasattr(NJFConfig(), "encode_faces")  # the NJF-style model has no resolution part


def test_capabilities_are_declared():
    from pandas_nb.config import NJFConfig
    from pandas_nb.nn import NJF, JacobianModel

    pandas, njf = PaNDaS(PaNDaSConfig.preset("tiny")), NJF(NJFConfig.preset("tiny"))
    assert isinstance(pandas, JacobianModel) and isinstance(njf, JacobianModel)
    assert (pandas.has_global_code, pandas.supports_raw_targets, pandas.supports_alignment,
            pandas.identity_at_zero_code) == (True, True, True, True)
    assert (njf.has_global_code, njf.supports_raw_targets, njf.supports_alignment,
            njf.identity_at_zero_code) == (True, False, False, False)
    V, F = finger(1)
    with pytest.raises(ValueError, match="supports_raw_targets"):
        njf.prepare_target(V, None)
    assert njf.prepare_target(V, F) is njf.prepare(V, F)


def test_decode_raises_on_nonfinite_jacobians_and_reconstruct_gives_nan(finger_model):
    """decode and decode_batch refuse NaN/inf Jacobians as the Interpolator does; reconstruct (the
    training loss's path) returns NaN vertices so that the loop stops at the non-finite loss."""
    model, S, T = finger_model
    z = model.code(S, T).detach()
    with torch.no_grad():
        bad = 1e30 * z  # far outside the training range: the generator overflows
        J = model.code_jacobians(S, model.local_features(S), bad[None], batched=True)
        assert not torch.isfinite(J).all()
        with pytest.raises(ValueError, match="NaN/inf Jacobians"):
            model.decode_batch(S, bad[None])
        with pytest.raises(ValueError, match="NaN/inf Jacobians"):
            model.decode(S, bad)
        X, _ = model.decode_batch(S, bad[None], nonfinite="nan")
        assert X.shape == (1, S.n_vertices, 3) and torch.isnan(X).all()
        with pytest.raises(ValueError, match="nonfinite"):
            model.decode_batch(S, z[None], nonfinite="ignore")
        saved = model.h.out.weight.clone()
        model.h.out.weight.fill_(float("nan"))
        try:
            X, _ = model.reconstruct(S, [T])
        finally:
            model.h.out.weight.copy_(saved)
        assert torch.isnan(X).all()
        torch.testing.assert_close(model.decode_batch(S, z[None])[0][0], model.decode(S, z)[0], atol=1e-5, rtol=1e-5)


def test_loss_terms_against_references():
    V, F = finger(1)
    T = bend(V, 0.8, -0.3)
    solver = PoissonSolver(V, F)
    J = torch.as_tensor(solver.jacobians(T))  # exact Jacobians of the map V -> T
    edges = torch.as_tensor(np.stack([V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]], axis=1))
    nT = torch.as_tensor(face_normals(T, F))
    torch.testing.assert_close(jacobian_normals(J, edges), nT, atol=1e-10, rtol=0)
    assert float(normal_cosine_loss(J, edges, nT)) < 1e-12
    # identity Jacobians against the target: 1 - cos of the angle between source and target normals
    eye = torch.eye(3, dtype=torch.float64).expand(len(F), 3, 3)
    ref = np.mean(1 - (face_normals(V, F) * face_normals(T, F)).sum(1))
    assert float(normal_cosine_loss(eye, edges, nT)) == pytest.approx(ref, rel=1e-12)
    X = torch.as_tensor(V)[None]
    Tt = torch.as_tensor(T)[None]
    assert float(vertex_mse(X, Tt, 2.0)) == pytest.approx(np.mean(((V - T) / 2) ** 2), rel=1e-12)
    total, parts = pandas_loss(X, Tt, eye[None], edges, nT[None], 0.5, 2.0)
    assert float(total) == pytest.approx(np.mean(((V - T) / 2) ** 2) + 0.5 * ref, rel=1e-12)
    diag = np.linalg.norm(T.max(0) - T.min(0))
    assert float(rms_over_diag(X[0], Tt[0], diag)) == pytest.approx(
        np.sqrt(((V - T) ** 2).sum(1).mean()) / diag, rel=1e-12)
    with pytest.raises(ValueError, match="same shape"):
        vertex_mse(X, Tt[:, :5])
    # tangent Jacobian term: zero for the exact Jacobians and, at T = S, for the identity
    nS = torch.as_tensor(face_normals(V, F))
    assert float(tangent_jacobian_mse(J, J, nS)) == 0.0
    J_S = torch.as_tensor(solver.jacobians(V))  # the tangent projector, not the identity
    assert float(tangent_jacobian_mse(eye, J_S, nS)) < 1e-20
    assert float((eye - J_S).abs().max()) > 0.1
    # normal components of J are ignored: J + a n^T has the same value
    a = torch.randn(len(F), 3, 1, dtype=torch.float64)
    ref_val = float(tangent_jacobian_mse(eye, J, nS))
    assert float(tangent_jacobian_mse(eye + a * nS[:, None, :], J, nS)) == pytest.approx(ref_val, rel=1e-10)
    P = torch.eye(3, dtype=torch.float64) - nS[:, :, None] * nS[:, None, :]
    assert ref_val == pytest.approx(float((((eye - J) @ P) ** 2).mean()), rel=1e-12)
    with pytest.raises(ValueError, match="needs J_target"):
        pandas_loss(X, Tt, eye[None], edges, nT[None], 0.5, lambda_j=1.0)


def test_prepare_target_raw_paths_give_the_mesh_code():
    """A non-manifold copy and the bare vertices of a clean target give its code up to discretisation,
    compared with the code change between two poses; a raw context cannot be a source."""
    from pandas_nb.mesh import validate_mesh
    from pandas_nb.nn.context import SourceContext

    from data_synth import non_manifold

    torch.manual_seed(0)
    model = PaNDaS(PaNDaSConfig.preset("cpu-fast", spectral_descriptor="bands", n_spectral=32)).double()
    V, F = finger(3)
    A, B = bend(V, 0.6, 0.0), bend(V, -0.6, 0.3)
    ctx_A = model.prepare_target(A, F)
    assert isinstance(ctx_A, SourceContext) and ctx_A is model.prepare(A, F)  # a clean mesh takes the source path
    Vn, Fn = non_manifold(A, F)
    with pytest.raises(ValueError, match="non-manifold"):
        validate_mesh(Vn, Fn)
    with torch.no_grad():
        zA, zB = model.shape_code(ctx_A), model.shape_code(model.prepare(B, F))
        pose = float((zB - zA).norm())
        raw = {"robust mesh": model.prepare_target(A, F, robust=True), "non-manifold": model.prepare_target(Vn, Fn),
               "point cloud": model.prepare_target(A, None)}
        # the seam is welded: the non-manifold copy keeps the surface's vertices plus one tip per fin
        n_fins = max(1, int(round(0.01 * len(F))))
        assert [ctx.n_vertices for ctx in raw.values()] == [len(V), len(V) + n_fins, len(V)]
        for name, ctx in raw.items():
            assert not isinstance(ctx, SourceContext)  # a raw target: an encoding context only
            ratio = float((model.shape_code(ctx) - zA).norm()) / pose
            assert ratio < 0.06, (name, ratio)  # 0.025, 0.026, 0.027 measured (remeshing 3 -> 4: 0.017)
    with pytest.raises(ValueError, match="raw target"):
        model.decode(raw["point cloud"], torch.zeros(model.config.code_dim))
    with pytest.raises(ValueError, match="point cloud has no faces"):
        model.prepare_target(A, None, robust=False)


def test_heat_diffusion_helper_is_the_learned_time_layer(sphere1):
    from pandas_nb.operators import heat_diffusion

    V, F, ops = sphere1
    dt = diffusion_tensors(ops, F, k=20, dtype=torch.float64)
    layer = LearnedTimeDiffusion(2).double()
    with torch.no_grad():
        layer.diffusion_time.copy_(torch.tensor([0.02, 0.2], dtype=torch.float64))
    x = np.random.default_rng(1).normal(size=(len(V), 2))
    out = layer(torch.as_tensor(x), dt.mass, dt.evals, dt.evecs).detach().numpy()
    for c, t in enumerate((0.02, 0.2)):
        ref = heat_diffusion(ops.evals[:20], ops.evecs[:, :20], ops.mass, x[:, c], t)
        np.testing.assert_allclose(out[:, c], ref, atol=1e-12)


def test_block_parts_are_what_forward_uses(sphere1):
    from pandas_nb.nn.diffusion_net import DiffusionNetBlock

    V, F, ops = sphere1
    dt = diffusion_tensors(ops, F, k=16, dtype=torch.float64)
    torch.manual_seed(0)
    block = DiffusionNetBlock(6).double()
    with torch.no_grad():
        block.diffusion.diffusion_time.uniform_(0.0, 0.5)
    x = torch.randn(len(V), 6, dtype=torch.float64)
    d, gx, gy, g = block.parts(x, dt)
    torch.testing.assert_close(d, block.diffusion(x, dt.mass, dt.evals, dt.evecs))
    torch.testing.assert_close(gx, torch.as_tensor(ops.grad_x.toarray()) @ d)
    torch.testing.assert_close(gy, torch.as_tensor(ops.grad_y.toarray()) @ d)
    torch.testing.assert_close(g, block.gradient_features(gx, gy))
    torch.testing.assert_close(block(x, dt), x + block.mlp(torch.cat([x, d, g], dim=-1)))


def test_context_cache_evicts_the_least_recently_used():
    from pandas_nb.nn.context import ContextCache

    cache = ContextCache()
    a, b, c = object(), object(), object()
    cache.put("a", a, 2)
    cache.put("b", b, 2)
    assert cache.get("a") is a  # "a" becomes the most recent, so "b" goes first
    cache.put("c", c, 2)
    assert len(cache) == 2 and cache.get("b") is None and cache.get("a") is a and cache.get("c") is c
    cache.clear()
    assert len(cache) == 0 and cache.get("a") is None


def test_sparse_operator_products_and_gradients_are_the_dense_ones():
    """op @ x and its gradient A^T g equal the dense products; a block diagonal of operators acts
    on stacked inputs like scipy's block_diag."""
    import scipy.sparse as sp

    from pandas_nb.nn.diffusion_net import SparseOperator

    rng = np.random.default_rng(0)
    A = sp.random(30, 20, density=0.2, random_state=1, format="csr")
    B = sp.random(30, 20, density=0.1, random_state=2, format="csr")
    op = SparseOperator.from_scipy(A, torch.float64)
    x = torch.tensor(rng.standard_normal((20, 4)), requires_grad=True)
    y = op @ x
    torch.testing.assert_close(y, torch.as_tensor(A.toarray()) @ x.detach())
    w = torch.tensor(rng.standard_normal((30, 4)))
    (y * w).sum().backward()
    torch.testing.assert_close(x.grad, torch.as_tensor(A.toarray().T) @ w)
    both = SparseOperator.block_diagonal([op, SparseOperator.from_scipy(B, torch.float64)])
    assert tuple(both.shape) == (60, 40)
    np.testing.assert_allclose(both.to_dense().numpy(), sp.block_diag([A, B]).toarray())
    with pytest.raises(ValueError, match=r"\(20, C\) input"):
        op @ torch.zeros(21, 4, dtype=torch.float64)


def test_gradient_features_are_the_complex_product():
    """The fused product equals tanh(Re(conj(w) (A w))) written with the four real products."""
    from pandas_nb.nn.diffusion_net import SpatialGradientFeatures

    torch.manual_seed(3)
    f = SpatialGradientFeatures(5).double()
    gx, gy = torch.randn(7, 5, dtype=torch.float64), torch.randn(7, 5, dtype=torch.float64)
    b_re = gx @ f.A_re.weight.T - gy @ f.A_im.weight.T
    b_im = gy @ f.A_re.weight.T + gx @ f.A_im.weight.T
    torch.testing.assert_close(f(gx, gy), torch.tanh(gx * b_re + gy * b_im))
