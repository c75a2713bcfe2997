"""Training loop, checkpoints written by training, resume, determinism, NaN handling, metric, CLI,
several sources, remeshed sources and scan-like encodings."""

import dataclasses
import json
import re

import numpy as np
import pytest
import torch

from conftest import bent_family, bent_identities
from pandas_nb.dataset import save_dataset
from pandas_nb.checkpoint import load_checkpoint, read_checkpoint
from pandas_nb.config import PaNDaSConfig, TrainConfig
from pandas_nb.evaluate import evaluate_reconstruction
from pandas_nb.train import cli_main, train

TINY = PaNDaSConfig.preset("tiny")


def _tc(**kw):
    base = dict(steps=12, batch_size=4, lr=3e-3, warmup=2, val_every=6, max_val_shapes=4)
    return TrainConfig(**{**base, **kw})


@pytest.fixture(scope="module")
def family():
    return bent_family(16, seed=0, level=1)


def _equal_weights(a, b):
    sa, sb = a.state_dict(), b.state_dict()
    return sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)


@pytest.mark.slow
@pytest.mark.parametrize("lambda_j", [0.0, 1.0])
def test_training_reduces_loss_and_writes_a_checkpoint(family, tmp_path, lambda_j):
    out = tmp_path / "m.pt"
    cfg = PaNDaSConfig.preset("tiny", lambda_j=lambda_j)
    res = train(family, out, cfg, _tc(steps=40, lr=2e-2, val_every=20), progress=False, cache_dir=False)
    loss = np.array(res.curves["loss"])
    assert len(loss) == 40 and np.isfinite(loss).all()
    assert (np.array(res.curves["jacobian"]) > 0).all() == (lambda_j > 0)
    assert loss[-10:].mean() < 0.6 * loss[:5].mean()
    m = res.metrics
    assert m["test"]["n"] == len(family.split("test")) and m["val"]["n"] == min(4, len(family.split("val")))
    assert res.curves["val_step"] == [0, 20, 40]  # step 0: the untrained model
    # the untrained model's error (identity Jacobians: the source, moved to each target's mean)
    src = family.source
    base = []
    for i in family.split("test"):
        T = family.V[i]
        X = src - src.mean(0) + T.mean(0)
        base.append(np.sqrt(((X - T) ** 2).sum(1).mean()) / np.linalg.norm(T.max(0) - T.min(0)))
    assert m["test"]["rms_over_diag_mean"] < 0.8 * np.mean(base)
    # the checkpoint: safe load, config, fingerprint, metrics, curves
    raw = torch.load(out, weights_only=True)
    assert raw["format"] == "pandas-nb-checkpoint" and raw["step"] == 40
    ck = read_checkpoint(out)
    assert ck["data"]["fingerprint"] == family.fingerprint
    assert ck["model_config"].coord_scale == pytest.approx(np.linalg.norm(src.max(0) - src.min(0)))
    assert ck["metrics"]["test"] == m["test"] and ck["curves"]["loss"] == res.curves["loss"]
    model = load_checkpoint(out, expected_fingerprint=family.fingerprint)
    assert not model.training and _equal_weights(model, res.model)
    assert model.checkpoint_info["metrics"]["test"] == m["test"]
    again = evaluate_reconstruction(model, family, family.split("test"), cache_dir=False)
    assert again["rms_over_diag_mean"] == pytest.approx(m["test"]["rms_over_diag_mean"], rel=1e-6)
    with pytest.raises(ValueError, match="fingerprint"):
        load_checkpoint(out, expected_fingerprint="0" * 64)


def test_untrained_metric_matches_numpy_reference(family):
    torch.manual_seed(0)
    from pandas_nb.nn import PaNDaS

    model = PaNDaS(TINY)  # zero-initialised generator: every code decodes to the source
    idx = family.split("val")
    m = evaluate_reconstruction(model, family, idx, batch_size=3, cache_dir=False)
    src = family.source
    ref = []
    for i in idx:
        T = family.V[i]
        X = src - src.mean(0) + T.mean(0)
        ref.append(np.sqrt(((X - T) ** 2).sum(1).mean()) / np.linalg.norm(T.max(0) - T.min(0)))
    assert m["n"] == len(idx)
    assert m["rms_over_diag_mean"] == pytest.approx(np.mean(ref), rel=1e-6)
    assert m["rms_over_diag_max"] == pytest.approx(np.max(ref), rel=1e-6)
    assert evaluate_reconstruction(model, family, []) == {"n": 0}


@pytest.mark.slow
def test_same_seed_same_weights_and_exact_resume(family, tmp_path):
    a = train(family, None, TINY, _tc(seed=3), progress=False, cache_dir=False).model
    b = train(family, None, TINY, _tc(seed=3), progress=False, cache_dir=False).model
    c = train(family, None, TINY, _tc(seed=4), progress=False, cache_dir=False).model
    assert _equal_weights(a, b)
    assert not _equal_weights(a, c)
    # 6 steps, stop, resume to 12: the same weights as 12 straight steps
    half = tmp_path / "half.pt"
    train(family, half, TINY, _tc(seed=3), progress=False, cache_dir=False, stop_after=6)
    assert read_checkpoint(half)["step"] == 6
    r = train(family, tmp_path / "full.pt", None, _tc(seed=3), resume=half, progress=False, cache_dir=False)
    assert _equal_weights(r.model, a)
    # passing the same architecture again is fine (the stored one has the data's scale filled in)
    r2 = train(family, None, TINY, _tc(seed=3), resume=half, progress=False, cache_dir=False)
    assert _equal_weights(r2.model, a)
    assert r.curves["step"] == list(range(12))
    # resuming on other data or with another architecture is refused
    other = bent_family(16, seed=1, level=1)
    with pytest.raises(ValueError, match="trained on data"):
        train(other, None, None, _tc(), resume=half, progress=False, cache_dir=False)
    with pytest.raises(ValueError, match="model config differs"):
        train(family, None, PaNDaSConfig.preset("tiny", code_dim=4), _tc(), resume=half, progress=False, cache_dir=False)


def test_nan_loss_stops_with_the_step(family):
    with pytest.raises(FloatingPointError, match=r"not finite .* at step [1-9]"):
        train(family, None, TINY, _tc(lr=1e30, warmup=0, grad_clip=0.0), progress=False, cache_dir=False)


def test_train_config_schedule_and_validation():
    tc = TrainConfig(steps=100, lr=1e-3, warmup=10, lr_min_ratio=0.1)
    assert tc.lr_at(0) == pytest.approx(1e-4) and tc.lr_at(9) == pytest.approx(1e-3)
    assert tc.lr_at(10) == pytest.approx(1e-3) and tc.lr_at(100) == pytest.approx(1e-4)
    assert TrainConfig.from_dict(tc.to_dict()) == tc
    with pytest.raises(ValueError, match="device"):
        TrainConfig(device="tpu")
    with pytest.raises(ValueError, match="unknown settings"):
        TrainConfig.from_dict({"epochs": 3})


def test_cli_trains_from_a_dataset_folder(family, tmp_path, capsys):
    data = save_dataset(tmp_path / "data", family.V, family.F, family.meta["splits"], family=family.family,
                        params=family.params)
    out = tmp_path / "cli.pt"
    rc = cli_main(["--data", str(data), "--out", str(out), "--steps", "6", "--preset", "tiny", "--seed", "1",
                   "--val-every", "3", "--quiet", "--cache-dir", str(tmp_path / "cache"),
                   "--metrics-json", str(tmp_path / "m.json")])
    assert rc == 0
    assert "trained 6 steps" in capsys.readouterr().out
    ck = read_checkpoint(out)
    assert ck["step"] == 6 and ck["train_config"].seed == 1 and ck["model_config"].width == TINY.width
    assert json.loads((tmp_path / "m.json").read_text())["test"]["n"] == len(family.split("test"))
    with pytest.raises(SystemExit):
        cli_main(["--data", str(data)])  # --out missing


@pytest.mark.slow
def test_time_budget_stops_and_schedules_by_time(family):
    tc = TrainConfig(steps=10**6, batch_size=2, lr=1e-3, warmup=2, val_every=10**6, time_budget=2.0,
                     max_val_shapes=2)
    res = train(family, None, TINY, tc, progress=False, cache_dir=False)
    n = res.metrics["steps"]
    assert 3 <= n < 10**6 and len(res.curves["loss"]) == n
    lr = np.array(res.curves["lr"])
    assert lr[1] == pytest.approx(1e-3)  # the end of the warm-up (counted in steps)
    assert (np.diff(lr[2:]) <= 0).all() and lr[-1] < 0.5e-3  # then cosine over the budget's elapsed fraction
    assert res.metrics["train_seconds"] < 2.0 + 5.0
    with pytest.raises(ValueError, match="time_budget"):
        TrainConfig(time_budget=-1)


def _reference_single_source_loop(ds, cfg, tc):
    """The single-source training loop written out plainly: the weights seeded by ``seed``, the
    targets of step t a ``randperm`` of the train split from the generator of ``(seed, 0, t)``."""
    from pandas_nb.losses import pandas_loss
    from pandas_nb.mesh import bounding_box_diagonal
    from pandas_nb.nn import PaNDaS
    from pandas_nb.sampler import step_generator

    cfg = dataclasses.replace(cfg, coord_scale=float(bounding_box_diagonal(ds.source)))
    torch.manual_seed(tc.seed)
    model = PaNDaS(cfg).train()
    opt = torch.optim.AdamW(model.parameters(), lr=tc.lr, weight_decay=tc.weight_decay)
    S = model.prepare(ds.source, ds.F, cache_dir=False)
    idx = ds.split("train")
    for step in range(tc.steps):
        for group in opt.param_groups:
            group["lr"] = tc.lr_at(step)
        pick = idx[torch.randperm(len(idx), generator=step_generator(tc.seed, 0, step))[: tc.batch_size].numpy()]
        ctxs = [model.prepare(ds.V[i], ds.F, cache_dir=False) for i in pick]
        T = torch.stack([c.verts for c in ctxs])
        X, J = model.reconstruct(S, ctxs, S.component_centroids(T))
        loss, _ = pandas_loss(X, T, J, S.edges, torch.stack([c.face_normals for c in ctxs]), cfg.lambda_n,
                              cfg.coord_scale)
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), tc.grad_clip)
        opt.step()
    return model


def test_single_source_training_equals_the_plain_loop(family):
    tc = _tc(seed=2, steps=8)
    ref = _reference_single_source_loop(family, TINY, tc)
    res = train(family, None, TINY, tc, progress=False, cache_dir=False)
    assert _equal_weights(res.model, ref)


class _Recorder:
    """Wraps the training loss module's forward and records, per step, the dataset rows of the
    source and of the targets (by vertex bytes) and the faces of the meshes encoded."""

    def __init__(self, monkeypatch, ds):
        from pandas_nb import train as train_mod

        self.rows = {ds.V[i].tobytes(): i for i in range(len(ds.V))}
        self.calls = []
        forward = train_mod._ReconstructionLoss.forward

        def record(module, ctx_S, ctx_Ts, targets, centroids, normals, J_target=None, ctx_codes=None,
                   vertex_weights=None):
            self.calls.append({"source": self.rows.get(ctx_S.V.tobytes(), ctx_S.n_faces),
                               "targets": [self.rows.get(c.V.tobytes(), -1) for c in ctx_Ts],
                               "source_faces": ctx_S.n_faces, "ctx_S": ctx_S, "ctx_Ts": list(ctx_Ts),
                               "codes": None if ctx_codes is None else list(ctx_codes), "targets_V": targets})
            return forward(module, ctx_S, ctx_Ts, targets, centroids, normals, J_target, ctx_codes, vertex_weights)

        monkeypatch.setattr(train_mod._ReconstructionLoss, "forward", record)


@pytest.mark.slow
def test_several_sources_batch_by_source_and_report_per_identity(monkeypatch, tmp_path):
    ds = bent_identities(n_per=8, identities=2, held_out=1)
    rec = _Recorder(monkeypatch, ds)
    tc = _tc(steps=12, batch_size=3, seed=1)
    res = train(ds, tmp_path / "m.pt", TINY, tc, progress=False, cache_dir=False)
    sources = set(ds.sources[:2].tolist())
    train_rows = set(ds.split("train").tolist())
    assert len(rec.calls) == 12
    for c in rec.calls:  # one source per step, its own targets only, from the train split
        assert c["source"] in sources
        assert all(ds.source_of[t] == c["source"] and t in train_rows for t in c["targets"])
    assert {c["source"] for c in rec.calls} == sources
    m = res.metrics
    # validation and test per identity; held-out identity decoded from its own rest pose
    assert set(m["val"]["per_identity"]) == {"0", "1"} and set(m["test"]["per_identity"]) == {"0", "1"}
    unseen = [i for i in ds.split("test_identities") if i not in ds.sources]
    assert m["test_identities"]["n"] == len(unseen) and "per_identity" not in m["test_identities"]  # one identity
    assert m["test_identities_over_test"] == pytest.approx(
        m["test_identities"]["rms_over_diag_mean"] / m["test"]["rms_over_diag_mean"])
    # the per-identity numbers are the scores of each identity's poses alone, from its own source
    for k in ("0", "1"):
        rows = [i for i in ds.split("test") if ds.identity_index[i] == int(k)]
        alone = evaluate_reconstruction(res.model, ds, rows, cache_dir=False)
        assert m["test"]["per_identity"][k]["rms_over_diag_mean"] == pytest.approx(alone["rms_over_diag_mean"], rel=1e-9)
    src = ds.sources[2]
    ref = []
    model = res.model
    S = model.prepare(ds.V[src], ds.F, cache_dir=False)
    with torch.no_grad():
        for i in unseen:
            T = model.prepare(ds.V[i], ds.F, cache_dir=False)
            X = model(S, T, centroids=torch.as_tensor(ds.V[i].mean(0, keepdims=True))).numpy()
            ref.append(np.sqrt(((X - ds.V[i]) ** 2).sum(1).mean()) / np.linalg.norm(ds.V[i].max(0) - ds.V[i].min(0)))
    assert m["test_identities"]["rms_over_diag_mean"] == pytest.approx(np.mean(ref), rel=1e-6)
    ck = read_checkpoint(tmp_path / "m.pt")
    assert ck["data"]["n_sources"] == 2 and ck["data"]["training_groups"] == ["identity 0", "identity 1"]


@pytest.mark.slow
def test_several_sources_resume_exactly(tmp_path):
    ds = bent_identities(n_per=8, identities=2, held_out=0)
    tc = _tc(steps=10, batch_size=3, seed=4)
    full = train(ds, None, TINY, tc, progress=False, cache_dir=False).model
    train(ds, tmp_path / "half.pt", TINY, tc, progress=False, cache_dir=False, stop_after=4)
    again = train(ds, None, None, tc, resume=tmp_path / "half.pt", progress=False, cache_dir=False).model
    assert _equal_weights(full, again)


def test_validation_spreads_over_identities():
    from pandas_nb.sampler import spread

    ident = {i: i // 10 for i in range(30)}
    assert spread(range(30), ident, 6) == [0, 1, 10, 11, 20, 21]
    assert spread(range(30), ident, 4) == [0, 1, 10, 20]
    assert spread(range(5), ident, 3) == [0, 1, 2]  # one identity: the first ones
    assert spread(range(3), ident, 8) == [0, 1, 2]


@pytest.mark.slow
def test_remeshed_sources_and_scan_like_encodings(monkeypatch, tmp_path):
    from pandas_nb.augment import Triangulation

    ds = bent_identities(n_per=8, identities=2, held_out=0, out=tmp_path / "data", remeshed_level=2)
    (faces,) = ds.remeshed
    rec = _Recorder(monkeypatch, ds)
    tc = _tc(steps=16, batch_size=3, seed=0, remeshed_sources=(faces,), remeshed_poses=2, augment_faces=(faces,),
             augment_poses=3, augment_fraction=1.0, augment_holes=1, augment_hole_radius=0.2)
    res = train(ds, None, TINY, tc, progress=False, cache_dir=False)
    assert np.isfinite(res.curves["loss"]).all()
    remeshed = [c for c in rec.calls if c["source_faces"] == faces]
    registered = [c for c in rec.calls if c["source_faces"] == len(ds.F)]
    assert remeshed and registered and len(remeshed) + len(registered) == 16
    # a remeshed source is identity k's rest pose carried onto the other mesh; its targets are training
    # poses of k carried over the same way, and the loss compares with them
    R = ds.remeshed[faces]
    for c in remeshed:
        S = c["ctx_S"]
        k = [k for k, s in enumerate(ds.sources) if np.allclose(
            Triangulation.from_mesh(ds.V[s], ds.F, R.V[R.source_row[R.pose_index == s][0]], R.F).pose(ds.V[s], ds.F)[0],
            S.V)]
        assert len(k) == 1
        s = ds.sources[k[0]]
        T = Triangulation.from_mesh(ds.V[s], ds.F, R.V[R.source_row[R.pose_index == s][0]], R.F)
        carried = {i: T.pose(ds.V[i], ds.F)[0] for i in ds.split("train")}
        for ctx in c["ctx_Ts"]:
            hits = [i for i, X in carried.items() if np.allclose(X, ctx.V) and ds.source_of[i] == s]
            assert len(hits) == 1 and hits[0] != s
        assert c["codes"] is None
    # scan-like encodings: another mesh (with a hole of its own) encoded, the loss on the registered pose
    encoded = [(t, e) for c in registered if c["codes"] for t, e in zip(c["targets"], c["codes"])]
    assert encoded and all(t >= 0 for t, _ in encoded)
    for t, e in encoded:
        assert e.n_faces < faces and len(e.V) < len(R.V[0])  # the hole took faces and vertices
        assert np.abs(e.V.mean(0) - ds.V[t].mean(0)).max() < 0.1 * np.linalg.norm(np.ptp(ds.V[t], 0))
    assert len({e.F.tobytes() for _, e in encoded}) > 1  # holes differ from pose to pose
    # deterministic: the same run again draws and encodes the same
    again = train(ds, None, TINY, tc, progress=False, cache_dir=False)
    assert _equal_weights(res.model, again.model)
    # another model kind with a global code trains on the scan-like encodings too
    from pandas_nb.config import NJFConfig

    njf = train(ds, None, NJFConfig.preset("tiny"), dataclasses.replace(tc, steps=4, remeshed_sources=()),
                progress=False, cache_dir=False)
    assert np.isfinite(njf.curves["loss"]).all()
    with pytest.raises(ValueError, match="no remeshed variant with 999 faces"):
        train(ds, None, TINY, _tc(steps=1, remeshed_sources=(999,)), progress=False, cache_dir=False)
    with pytest.raises(ValueError, match="face counts"):
        TrainConfig(augment_faces=1000)


def _write_folder(path, ds, rows, names):
    from pandas_nb.mesh import save_mesh

    path.mkdir(parents=True, exist_ok=True)
    for i, name in zip(rows, names):
        save_mesh(path / name, ds.V[i], ds.F)


def test_cli_trains_on_a_mesh_folder_and_prints_its_held_out_error(family, tmp_path, capsys):
    _write_folder(tmp_path / "walk", family, range(12), [f"frame_{i:02d}.obj" for i in range(11)] + ["rest.obj"])
    out = tmp_path / "f.pt"
    rc = cli_main(["--data", str(tmp_path / "walk"), "--out", str(out), "--steps", "4", "--preset", "tiny",
                   "--val-every", "2", "--quiet", "--cache-dir", str(tmp_path / "cache"), "--source-name", "rest.obj",
                   "--val-fraction", "0.2", "--test-fraction", "0.2", "--split-seed", "3"])
    assert rc == 0
    log = capsys.readouterr().out
    assert "trained 4 steps" in log and "held-out error, test: RMS/diag mean" in log and "(n=2)" in log
    ck = read_checkpoint(out)
    assert ck["data"]["n_val"] == 2 and ck["data"]["n_test"] == 2 and ck["data"]["n_train"] == 8
    assert np.isfinite(ck["curves"]["val_rms_over_diag"]).all() and ck["curves"]["val_step"] == [0, 2, 4]
    # several sources named by a manifest; the held-out one is scored on its own rest pose
    ids = bent_identities(n_per=6, identities=2, held_out=1)
    names = [f"{'abc'[ids.identity_index[i]]}_{i:02d}.obj" for i in range(len(ids.V))]
    _write_folder(tmp_path / "ids", ids, range(len(ids.V)), names)
    (tmp_path / "ids" / "sources.json").write_text(json.dumps(
        {"sources": {names[s]: [f"{'abc'[k]}_*"] for k, s in enumerate(ids.sources)}, "held_out": [names[12]]}))
    rc = cli_main(["--data", str(tmp_path / "ids"), "--out", str(tmp_path / "i.pt"), "--steps", "3", "--preset", "tiny",
                   "--quiet", "--cache-dir", str(tmp_path / "cache"), "--test-fraction", "0.2"])
    assert rc == 0
    log = capsys.readouterr().out
    assert "held-out identities: RMS/diag mean" in log and "(n=5)" in log and "per identity" in log


@pytest.mark.parametrize("case, match", [
    ("empty", "empty folder"),
    ("one", "a folder of one mesh"),
    ("connectivity", "b.obj: connectivity differs from a.obj"),
    ("degenerate", "b.obj: 2 faces have zero area.*pass --clean"),
    ("source", "no mesh file named 'rest.obj'"),
])
def test_cli_mesh_folder_errors_exit_2_naming_the_file(family, tmp_path, capsys, case, match):
    from pandas_nb.mesh import save_mesh

    d = tmp_path / case
    d.mkdir()
    V, F = family.V, family.F
    if case != "empty":
        save_mesh(d / "a.obj", V[0], F)
    if case in ("connectivity", "degenerate", "source"):
        X = V[1].copy()
        if case == "degenerate":  # a vertex moved onto its neighbour: the two faces of their edge are flat
            X[F[0, 1]] = X[F[0, 0]]
        save_mesh(d / "b.obj", X, F[:, [0, 2, 1]] if case == "connectivity" else F)
    args = ["--data", str(d), "--out", str(tmp_path / "x.pt"), "--steps", "1", "--preset", "tiny", "--quiet"]
    assert cli_main(args + (["--source-name", "rest.obj"] if case == "source" else [])) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and re.search(match, err), err
    assert not (tmp_path / "x.pt").exists()


def test_report_names_the_held_out_split_it_prints():
    from pandas_nb.train import report

    s = {"n": 3, "rms_over_diag_mean": 0.0123}
    per = {**s, "per_identity": {"0": {**s, "rms_over_diag_mean": 0.01}, "1": {**s, "rms_over_diag_mean": 0.02}}}
    text = report({"steps": 10, "train_seconds": 5.0, "val": s}, "m.pt")
    assert text.splitlines() == ["trained 10 steps in 5.0 s (2.00 steps/s); checkpoint m.pt",
                                 "held-out error, validation (no test split): RMS/diag mean 1.2300% (n=3)"]
    text = report({"steps": 10, "train_seconds": 5.0, "val": s, "test": per, "test_identities": s})
    assert "validation" not in text and "test: RMS/diag mean 1.2300% (n=3), per identity 1.0000% .. 2.0000% over 2" in text
    assert "held-out identities: RMS/diag mean 1.2300%" in text
    assert "no held-out shapes" in report({"steps": 0, "train_seconds": 0.0})


def test_another_model_kind_trains_through_the_same_loop(tmp_path):
    from pandas_nb.config import NJFConfig

    ds = bent_identities(n_per=6, identities=2, held_out=1)
    res = train(ds, tmp_path / "njf.pt", NJFConfig.preset("tiny"), _tc(steps=6, batch_size=2), progress=False,
                cache_dir=False)
    ck = read_checkpoint(tmp_path / "njf.pt")
    assert ck["model_kind"] == "njf" and ck["step"] == 6 and np.isfinite(res.curves["loss"]).all()
    assert set(res.metrics["test"]["per_identity"]) == {"0", "1"} and res.metrics["test_identities"]["n"] == 5


def test_the_parts_of_a_run_one_by_one(family):
    """start_run, train_step, log_step and validate, called by hand, do what train does with them."""
    from pandas_nb.sampler import ContextBank
    from pandas_nb.train import _ReconstructionLoss, log_step, start_run, train_step, validate

    tc = _tc(seed=2, steps=3)
    run = start_run(family, TINY, tc)
    assert run.start == 0 and run.curves["step"] == [] and not run.fresh_optimizer and run.model.training
    bank = ContextBank(run.model, family, family.split("train"), cache_dir=False, tc=tc)
    loss = _ReconstructionLoss(run.model)
    for step in range(3):
        log = train_step(run, bank, loss, tc, step)
        log_step(run, step, log)
        assert np.isfinite(log.loss) and log.lr == pytest.approx(tc.lr_at(step)) and log.budget_used == 0.0
    assert run.curves["step"] == [0, 1, 2] and len(run.curves["jacobian"]) == 3
    pick = [int(i) for i in family.split("val")[:2]]
    m = validate(run, family, pick, 3, cache_dir=False)
    assert m["n"] == 2 and run.val_rms == m["rms_over_diag_mean"] and run.curves["val_step"] == [3]
    validate(run, family, pick, 3, cache_dir=False)
    assert run.curves["val_step"] == [3]  # one point per step
    # the same three steps inside train give the same weights
    ref = train(family, None, TINY, tc, progress=False, cache_dir=False).model
    assert _equal_weights(run.model, ref)


def test_plateau_schedule_drops_the_rate_stops_and_keeps_the_best_weights(family, tmp_path):
    """A plateau run stops well before its cap, its learning rate fell by lr_decay at each drop,
    the weights it keeps are those of its best validation, and resuming a finished run does nothing."""
    from pandas_nb.evaluate import evaluate_reconstruction

    out = tmp_path / "p.pt"
    tc = _tc(steps=2000, lr=2e-2, val_every=4, schedule="plateau", patience=2, max_decays=1, lr_decay=0.25,
             min_improvement=0.0)
    res = train(family, out, TINY, tc, progress=False, cache_dir=False)
    m, c = res.metrics, res.curves
    sched = m["schedule"]
    assert sched["stopped"] and sched["decays"] == 1 and m["steps"] < 2000
    assert m["steps"] == c["val_step"][-2] or m["steps"] == c["val_step"][-1]
    assert sorted(set(np.round(np.array(c["lr"][tc.warmup:]) / tc.lr, 12))) == [0.25, 1.0]
    best = int(np.argmin(c["val_rms_over_diag"][:-1]))  # the last point is the final validation of the best weights
    assert m["best_step"] == c["val_step"][best] == sched["best_step"]
    again = evaluate_reconstruction(res.model, family, [int(i) for i in family.split("val")][:tc.max_val_shapes], 4)
    assert again["rms_over_diag_mean"] == pytest.approx(c["val_rms_over_diag"][best], rel=1e-6)
    assert len(c["val_seconds"]) == len(c["val_step"]) and c["val_seconds"] == sorted(c["val_seconds"])
    resumed = train(family, None, TINY, tc, resume=out, progress=False, cache_dir=False)
    assert resumed.metrics["steps"] == m["steps"] and len(resumed.curves["step"]) == len(c["step"])
    with pytest.raises(ValueError, match="plateau schedule needs validation"):
        train(family.__class__.from_arrays(family.V, family.F, {"train": list(range(len(family.V))), "val": [], "test": []}),
              None, TINY, tc, progress=False, cache_dir=False)


def test_motion_weights_balance_small_and_large_motions():
    """Weighted by the inverse of each vertex's motion, a uniform relative error weighs the same on
    a region that moves a little and on one that moves a lot; the plain vertex term does not."""
    from pandas_nb.losses import motion_weights, vertex_mse

    S = torch.zeros(4, 3, dtype=torch.float64)
    T = torch.tensor([[[1.0, 0, 0], [-1.0, 0, 0], [0, 0.01, 0], [0, -0.01, 0]]], dtype=torch.float64)
    w = motion_weights(S, T, floor=1e-3)
    err = 0.1 * T  # 10% of each vertex's own motion
    big = torch.tensor([1.0, 1.0, 0.0, 0.0], dtype=torch.float64)
    per_vertex_w = w * (err[0] ** 2).sum(-1)
    assert float(per_vertex_w[:2].sum()) == pytest.approx(float(per_vertex_w[2:].sum()) * 100, rel=1e-9)
    assert float(w[2]) == pytest.approx(100 * float(w[0]), rel=1e-9) and float(w.mean()) == pytest.approx(1.0)
    assert float(vertex_mse(S[None] + err, S[None], weights=torch.ones(4, dtype=torch.float64))) == pytest.approx(
        float(vertex_mse(S[None] + err, S[None])))
    assert float(vertex_mse(S[None] + err * big[:, None], S[None], weights=w)) < float(vertex_mse(S[None] + err * big[:, None], S[None]))
    with pytest.raises(ValueError, match="weights must be"):
        vertex_mse(S[None], S[None], weights=torch.ones(3))


def test_motion_weighting_trains(family):
    cfg = PaNDaSConfig.preset("tiny", vertex_weighting="motion")
    res = train(family, None, cfg, _tc(steps=30, lr=2e-2, val_every=15), progress=False, cache_dir=False)
    assert res.curves["val_rms_over_diag"][-1] < res.curves["val_rms_over_diag"][0]
    with pytest.raises(ValueError, match="vertex_weighting"):
        PaNDaSConfig.preset("tiny", vertex_weighting="jaw")


@pytest.mark.slow
def test_compiled_generator_gives_the_eager_steps(family):
    """TrainConfig.compile runs the generator through torch.compile during training: the same
    losses as eager steps up to float round-off."""
    a = train(family, None, TINY, _tc(steps=6), progress=False, cache_dir=False)
    b = train(family, None, TINY, _tc(steps=6, compile=True), progress=False, cache_dir=False)
    np.testing.assert_allclose(b.curves["loss"], a.curves["loss"], rtol=1e-4)
