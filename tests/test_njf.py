"""The NJF-style baseline: J = I + h(f, z_T), its interface conventions, training and checkpoints."""
import numpy as np
import pytest
import torch

from pandas_nb.checkpoint import build_model, config_kind, load_checkpoint, model_kind, save_checkpoint
from pandas_nb.config import NJFConfig, PaNDaSConfig, TrainConfig
from pandas_nb.interpolate import Interpolator
from pandas_nb.nn.njf import NJF

from conftest import bent_family, deform, finger


def _random_njf(seed=0, std=0.3):
    torch.manual_seed(seed)
    model = NJF(NJFConfig.preset("tiny"))
    with torch.no_grad():
        model.h.out.weight.normal_(0.0, std)
    return model.eval()


def test_codes_are_the_targets_own_and_the_interface_offsets_them():
    model = _random_njf()
    V, F = finger(2)
    T = deform(V)
    S, Tc = model.prepare(V, F), model.prepare(T, F)
    zS, zT = model.shape_code(S), model.shape_code(Tc)
    u = model.local_features(S)
    with torch.no_grad():
        torch.testing.assert_close(model.code(S, Tc), zT - zS)
        X_rec, J_rec = model.reconstruct(S, [Tc])
        X_dec, J_dec = model.decode(S, model.code(S, Tc))
        torch.testing.assert_close(J_dec, J_rec[0])
        torch.testing.assert_close(J_rec[0], torch.eye(3) + model.h.out(model.h.hidden(
            torch.cat([u, zT.expand(len(F), -1)], 1))).reshape(-1, 3, 3))
        # no exact identity at the source: the zero offset decodes h(f, z_S), not I
        J0 = model.decode(S, torch.zeros(model.config.code_dim))[1]
        assert (J0 - torch.eye(3)).abs().max() > 1e-3
        torch.testing.assert_close(J0, model.reconstruct(S, [S])[1][0])


def test_masked_interpolation_blends_the_codes_per_face():
    """Through the Interpolator, face j at time t gets h(f_j, (1 - t M_j) z_S + t M_j z_T)."""
    model = _random_njf(1)
    V, F = finger(2)
    T = deform(V, 1)
    ip = Interpolator(model, (V, F), (T, F))
    assert not ip.fast                                      # the generic decode path
    M = (V[F].mean(1)[:, 0] > 0.3).astype(float)
    S, Tc = model.prepare(V, F), model.prepare(T, F)
    with torch.no_grad():
        zS, zT = model.shape_code(S), model.shape_code(Tc)
        t = 0.7
        X, J = ip.frame(t, mask=M, return_jacobians=True)
        Mt = torch.as_tensor(t * M, dtype=zS.dtype)[:, None]
        expected = model.jacobians(model.local_features(S), Mt * zT + (1 - Mt) * zS)
    np.testing.assert_allclose(J, expected.numpy(), atol=1e-5)
    full = ip.frames([0.0, 1.0])
    with torch.no_grad():
        np.testing.assert_allclose(full[1], model.forward(S, Tc).numpy(), atol=1e-5)


def test_pointnet_code_ignores_face_order_and_takes_any_connectivity():
    model = _random_njf(2)
    V, F = finger(2)
    perm = np.random.default_rng(0).permutation(len(F))
    with torch.no_grad():
        z = model.shape_code(model.prepare(V, F))
        torch.testing.assert_close(model.shape_code(model.prepare(V, F[perm])), z)
        V3, F3 = finger(3)
        S = model.prepare(V, F)
        X = model.forward(S, model.prepare(V3, F3))        # a target with 4x the faces
    assert X.shape == (len(V), 3)


@pytest.mark.slow
def test_trains_with_the_pandas_loop_and_round_trips_through_a_checkpoint(tmp_path):
    from pandas_nb.train import train

    ds = bent_family(16, seed=3, level=1)
    cfg = NJFConfig.preset("tiny")
    assert config_kind(cfg) == "njf" and config_kind(PaNDaSConfig.preset("tiny")) == "pandas"
    tc = TrainConfig(steps=100, batch_size=4, lr=1e-2, warmup=10, val_every=100, seed=0)
    res = train(ds, tmp_path / "njf.pt", cfg, tc, progress=False, cache_dir=False)
    assert isinstance(res.model, NJF) and model_kind(res.model) == "njf"
    curve = res.curves["loss"]
    assert np.mean(curve[-5:]) < 0.5 * np.mean(curve[:5])
    loaded = load_checkpoint(tmp_path / "njf.pt")
    assert isinstance(loaded, NJF) and loaded.config.coord_scale == pytest.approx(res.model.config.coord_scale)
    S = loaded.prepare(ds.V[0], ds.F)
    T = loaded.prepare(ds.V[int(ds.split("test")[0])], ds.F)
    with torch.no_grad():
        torch.testing.assert_close(loaded.forward(S, T), res.model.forward(res.model.prepare(ds.V[0], ds.F),
                                                                           res.model.prepare(T.V, ds.F)))
    assert type(build_model(cfg.to_dict(), "njf")) is NJF
    path = save_checkpoint(tmp_path / "again.pt", loaded)
    assert model_kind(load_checkpoint(path)) == "njf"
