"""Train coarse, decode fine (pandas_nb.coarse, the coarse step of pandas_nb.train.train, the
coarse-mesh scores of pandas_nb.evaluate) and the shipped ICT face checkpoint."""

from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import bend, bent_family, finger

import data_synth
from data_synth.ict import side_masks
from pandas_nb.checkpoint import load_checkpoint, pretrained, read_checkpoint
from pandas_nb.coarse import (COARSE_ABOVE, COARSE_FACES, at_encoder_resolution, coarse_dataset,
                              default_encode_faces, encoder_resolution)
from pandas_nb.config import PaNDaSConfig, TrainConfig
from pandas_nb.data import load_ict_face
from pandas_nb.dataset import load_dataset
from pandas_nb.evaluate import EvalSettings, evaluate, evaluate_full_resolution, partial_pose_scores, recorded_metrics
from pandas_nb.interpolate import Interpolator, encode
from pandas_nb.masks import vertex_to_face_mask
from pandas_nb.mesh import bounding_box_diagonal
from pandas_nb.nn.model import PaNDaS
from pandas_nb.poisson import untouched_vertices
from pandas_nb.resolution import coarse_map
from pandas_nb.train import train

TINY = PaNDaSConfig.preset("tiny")
COARSE = 320  # the finger at level 3 has 1280 faces
TINY_COARSE = PaNDaSConfig.preset("tiny", encode_faces=COARSE)


@pytest.fixture(scope="module")
def family():
    return bent_family(n=16, seed=0, level=3)


@pytest.fixture(scope="module")
def trained(family, tmp_path_factory):
    out = tmp_path_factory.mktemp("coarse") / "coarse.pt"
    tc = TrainConfig(steps=80, batch_size=4, lr=1e-2, warmup=2, val_every=80, seed=0)
    return train(family, out, TINY_COARSE, tc, progress=False, cache_dir=False)


def test_default_rule():
    assert default_encode_faces(COARSE_ABOVE) == 0
    assert default_encode_faces(COARSE_ABOVE + 1) == COARSE_FACES
    assert default_encode_faces(18460) == COARSE_FACES


def test_coarse_dataset_carries_every_pose(family):
    R = coarse_map(family.source, family.F, COARSE)
    cds = coarse_dataset(family, R)
    assert cds.V.shape == (len(family), R.n_vertices_coarse, 3)
    np.testing.assert_allclose(cds.V[3], R.to_coarse(family.V[3]), atol=1e-5)  # float32 storage
    np.testing.assert_array_equal(cds.F, R.F_c)
    assert cds.meta["splits"] == family.meta["splits"] and cds.fingerprint == family.fingerprint
    np.testing.assert_array_equal(cds.params, family.params)
    other = coarse_map(*finger(2), 100)
    with pytest.raises(ValueError, match="not the dataset's connectivity"):
        coarse_dataset(family, other)


@pytest.mark.slow
def test_train_coarse_decode_fine(family, trained):
    model = trained.model
    assert model.config.encode_faces == COARSE and trained.checkpoint is not None
    ck = read_checkpoint(trained.checkpoint)
    assert ck["model_config"].encode_faces == COARSE
    full = ck["metrics"]["full_resolution"]
    test = family.split("test")
    assert full["test"]["n"] == len(test) and full["coarse_faces"] <= COARSE
    scores = full["test"]
    assert scores["full"]["rms_over_diag_mean"] < 0.8 * scores["identity_rms_over_diag_mean"]
    assert scores["coarse"]["rms_over_diag_mean"] < 0.8 * scores["identity_coarse_rms_over_diag_mean"]
    assert scores["ratio_full_over_coarse"] < 1.2  # the features learned coarse hold on the fine mesh
    assert full == trained.metrics["full_resolution"]

    # the model on the full mesh, as any caller uses it: codes from the coarse mesh, output fine
    S, T = family.source, family.V[int(test[0])]
    ip = Interpolator(model, (S, family.F), (T, family.F))
    frames = ip.frames(np.linspace(0, 1, 3))
    assert frames.shape == (3, len(S), 3)
    np.testing.assert_allclose(frames[0], S, atol=1e-9)
    R = model.coarse_map(ip.ctx_S)
    assert R is not None and R.n_faces_coarse <= COARSE
    with torch.no_grad():
        z = model.shape_code(model.prepare(R.to_coarse(T), R.F_c)) - model.shape_code(model.prepare(R.V_c, R.F_c))
    torch.testing.assert_close(ip.z, z)
    assert np.abs(frames[-1] - T).max() < np.abs(S - S.mean(0) + T.mean(0) - T).max()

    # the loaded checkpoint behaves the same
    loaded = load_checkpoint(trained.checkpoint)
    again = Interpolator(loaded, (S, family.F), (T, family.F)).frames(np.linspace(0, 1, 3))
    np.testing.assert_allclose(again, frames, atol=1e-5)

    # a target of another connectivity is decimated on its own to the same resolution
    V4, F4 = finger(4)
    scan = bend(V4, 0.6, 0.2)
    z_scan = encode(model, (S, family.F), [(scan, F4)])
    assert z_scan.shape == (1, model.config.code_dim) and np.isfinite(z_scan).all()
    assert model.coarse_map(model.prepare(scan, F4)).n_faces_coarse <= COARSE


@pytest.mark.slow
def test_local_features_on_the_coarse_mesh(family, trained):
    model = load_checkpoint(trained.checkpoint)
    ctx = model.prepare(family.source, family.F)
    with torch.no_grad():
        u_fine = model.local_features(ctx)
        model.config.local_features_at = "coarse"
        u = model.local_features(ctx)
        u_c = model.local_features(model.encoding_context(ctx))
    R = model.coarse_map(ctx)
    assert u.shape == u_fine.shape == (len(family.F), model.config.local_dim)
    torch.testing.assert_close(u, u_c[torch.as_tensor(R.face_up)])
    scores = evaluate_full_resolution(model, family, family.split("test")[:2])
    assert scores["local_features_at"] == "coarse" and scores["n"] == 2
    assert scores["full"]["rms_over_diag_mean"] > 0 and scores["coarse"]["rms_over_diag_mean"] > 0


@pytest.mark.slow
def test_the_full_resolution_experiment_records_the_sheet(family, trained):
    """The registry's full_resolution: the sheet of evaluate_full_resolution per method, its means as
    records, and the other local features from a second model (the first one is left as it is)."""
    model = trained.model
    test = [int(i) for i in family.split("test")]
    ev = evaluate({"pandas": model}, family, experiments=["full_resolution"], methods=["pandas", "identity"])
    sheet = ev.summaries["full_resolution"]["pandas"]
    direct = evaluate_full_resolution(model, family, test)
    assert sheet["test"]["n"] == sheet["random_poses"]["n"] == len(test) and "symmetric_targets" not in sheet
    for key in ("coarse", "full"):
        for stat, v in direct[key].items():
            assert sheet["test"][key][stat] == pytest.approx(v, rel=1e-9)
    assert ev.value("pandas", "full_resolution", "rms_over_diag") == pytest.approx(direct["full"]["rms_over_diag_mean"])
    assert ev.value("pandas", "full_resolution", "rms_over_diag_coarse") == pytest.approx(
        direct["coarse"]["rms_over_diag_mean"])
    assert ev.value("identity", "full_resolution", "rms_over_diag") == pytest.approx(direct["identity_rms_over_diag_mean"])
    assert trained.metrics["full_resolution"]["test"]["full"]["rms_over_diag_mean"] == pytest.approx(
        direct["full"]["rms_over_diag_mean"], rel=1e-6)
    twin = sheet["coarse_features"]
    assert twin["local_features_at"] == "coarse" and model.config.local_features_at == "fine"
    assert ev.value("pandas_coarse_features", "full_resolution", "rms_over_diag") == pytest.approx(
        twin["full"]["rms_over_diag_mean"])
    assert twin["coarse"]["rms_over_diag_mean"] == pytest.approx(direct["coarse"]["rms_over_diag_mean"], rel=1e-9)


@pytest.mark.slow
def test_coarse_training_is_deterministic_and_resumes_exactly(family, tmp_path):
    tc = TrainConfig(steps=6, batch_size=2, lr=3e-3, warmup=2, val_every=3, seed=1)
    a = train(family, tmp_path / "a.pt", TINY_COARSE, tc, progress=False, cache_dir=False)
    train(family, tmp_path / "b.pt", TINY_COARSE, tc, progress=False, cache_dir=False, stop_after=3)
    b = train(family, tmp_path / "b.pt", None, tc, resume=tmp_path / "b.pt", progress=False, cache_dir=False)
    assert b.model.config == a.model.config and b.metrics["steps"] == 6
    for k, v in a.model.state_dict().items():
        torch.testing.assert_close(b.model.state_dict()[k], v, rtol=0, atol=0)


@pytest.mark.slow
def test_small_sources_train_at_full_resolution(family):
    tc = TrainConfig(steps=2, batch_size=2, val_every=2)
    rule = encoder_resolution(TINY, len(family.F))  # 1280 faces: below the rule
    res = train(family, None, rule, tc, progress=False, cache_dir=False)
    assert res.model.config.encode_faces == 0 and "full_resolution" not in res.metrics
    res = train(family, None, encoder_resolution(TINY_COARSE, len(family.F), 0), tc, progress=False, cache_dir=False)
    assert res.model.config.encode_faces == 0
    with pytest.raises(ValueError, match="nothing is coarse"):
        evaluate_full_resolution(res.model, family, [1])
    # an encoder resolution above the source's faces: full resolution, saved as such
    above = PaNDaSConfig.preset("tiny", encode_faces=2000)
    ds, cfg, coarse = at_encoder_resolution(family, above)
    assert ds is family and cfg.encode_faces == 0 and coarse is None
    assert train(family, None, above, tc, progress=False, cache_dir=False).model.config.encode_faces == 0
    assert encoder_resolution(TINY, 18460).encode_faces == COARSE_FACES
    with pytest.raises(ValueError, match="faces must be an integer"):
        encoder_resolution(TINY, 1280, 2)


@pytest.mark.slow
def test_the_train_command_trains_coarse(family, tmp_path, capsys):
    from pandas_nb.dataset import save_dataset
    from pandas_nb.train import cli_main

    data = save_dataset(tmp_path / "data", family.V, family.F, family.meta["splits"], family=family.family)
    out = tmp_path / "cli.pt"
    assert cli_main(["--data", str(data), "--out", str(out), "--steps", "2", "--preset", "tiny", "--val-every", "2",
                     "--quiet", "--cache-dir", str(tmp_path / "cache"), "--encode-faces", str(COARSE),
                     "--coord-scale", "0.5"]) == 0
    assert "decoded on the full mesh (1280 faces; trained on 320)" in capsys.readouterr().out
    cfg = read_checkpoint(out)["model_config"]
    assert cfg.encode_faces == COARSE and cfg.coord_scale == 0.5
    assert cli_main(["--data", str(data), "--out", str(out), "--steps", "2", "--preset", "tiny", "--quiet",
                     "--cache-dir", str(tmp_path / "cache")]) == 0  # 1280 faces: full resolution by default
    assert read_checkpoint(out)["model_config"].encode_faces == 0
    capsys.readouterr()
    assert cli_main(["--data", str(data), "--out", str(out), "--steps", "2", "--preset", "tiny", "--quiet",
                     "--encode-faces", "2"]) == 2
    assert "faces must be an integer" in capsys.readouterr().err


@pytest.fixture(scope="module")
def ict_dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("ict")
    data_synth.make_dataset("ict_face", 4, 0, str(out), progress=False)
    return load_dataset(out)


@pytest.mark.slow
def test_partial_pose_scores_of_a_model_that_does_nothing(ict_dataset):
    torch.manual_seed(0)
    model = PaNDaS(TINY).eval()  # zero last layer: every Jacobian is the identity
    s = partial_pose_scores(model, ict_dataset, items=[0, 1])
    assert s["n"] == 2 and [r["side"] for r in s["items"]] == ["L", "R"]
    for r in s["items"]:
        assert r["rms_over_diag"] == pytest.approx(r["partial_motion_rms_over_diag"], rel=1e-6)
        assert r["outside_displacement_max"] < 1e-12 and r["n_outside"] > 0
        assert r["vertex_blend_rms_over_diag"] < 0.01 * r["partial_motion_rms_over_diag"]
        # doing nothing decodes the source: with the vertex means matched its error is the target's motion
        assert r["full_rms_over_diag_centered"] == pytest.approx(r["target_motion_rms_over_diag_centered"], rel=1e-6)
        assert r["target_motion_rms_over_diag_centered"] <= r["target_motion_rms_over_diag"] + 1e-15
    with pytest.raises(ValueError, match="no partial poses"):
        partial_pose_scores(model, bent_family(n=6))
    # the registry's partial_poses: the same sheet, its means as records, the references
    ev = evaluate({"pandas": model}, ict_dataset, experiments=["partial_poses"], settings=EvalSettings(max_items=2))
    sheet = ev.summaries["partial_poses"]["pandas"]
    assert [r["item"] for r in sheet["items"]] == [r["item"] for r in s["items"]] and set(sheet["by_side"]) == {"L", "R"}
    for a, b in zip(sheet["items"], s["items"]):
        assert a["rms_over_diag"] == pytest.approx(b["rms_over_diag"], rel=1e-9)
    mean = lambda key: np.mean([r[key] for r in s["items"]])  # noqa: E731
    assert ev.value("pandas", "partial_poses", "partial_rms_over_diag") == pytest.approx(mean("rms_over_diag"))
    assert ev.value("identity", "partial_poses", "partial_rms_over_diag") == pytest.approx(
        mean("partial_motion_rms_over_diag"))
    assert ev.value("vertex_blend", "partial_poses", "partial_rms_over_diag") == pytest.approx(
        mean("vertex_blend_rms_over_diag"))


@pytest.mark.slow
def test_shipped_ict_face_checkpoint_is_local():
    """A left-only smile from the code of the full smile: the mask confines the motion (the right half
    moves at most half as much as without the mask, and half the true motion inside) and the
    result comes closer to the true left-only pose than the neutral face does; the checkpoint's own
    table (metrics.json) agrees. Properties with margins, not numbers of one set of weights."""
    entry = recorded_metrics("ict_face")
    model = load_checkpoint("ict_face")
    assert pretrained("ict_face").stat().st_size < 5_000_000
    assert model.config.encode_faces == COARSE_FACES
    face = load_ict_face()
    names = list(face.names)
    dL, dR = (face.deltas[names.index(f"mouthSmile_{s}")] for s in "LR")
    S, F = face.neutral, face.faces
    wL, _ = side_masks(dL, dR)
    mask = vertex_to_face_mask(F, wL)
    ip = Interpolator(model, (S, F), (S + dL + dR, F))
    X, X_both = ip.frame(1.0, mask=mask), ip.frame(1.0)
    diag = bounding_box_diagonal(S)
    out = untouched_vertices(F, mask > 0, len(S))
    moved = np.linalg.norm(X - S, axis=1) / diag
    X_both = X_both - (X_both[out] - S[out]).mean(0)   # placed as the masked decode is: outside mean kept
    moved_both = np.linalg.norm(X_both - S, axis=1) / diag
    assert out.mean() > 0.2  # the right side of the face and the forehead
    assert moved[out].mean() < 0.5 * moved_both[out].mean()  # the mask confines the motion
    inside = np.sqrt((dL ** 2).sum(1))[~out] / diag
    assert moved[out].mean() < 0.5 * inside.mean()  # outside, at most half the true motion inside
    err = np.sqrt(((X - (S + dL)) ** 2).sum(1).mean()) / diag
    nothing = np.sqrt((dL ** 2).sum(1).mean()) / diag
    assert err < 0.8 * nothing
    item = next(r for r in entry["partials"]["items"] if r["item"] == "mouthSmile_L")
    assert err == pytest.approx(item["rms_over_diag"], rel=0.05)
    assert moved[out].mean() == pytest.approx(item["outside_displacement_mean"], rel=0.05)


@pytest.mark.slow
def test_shipped_ict_face_mixes_the_mouth_of_one_expression_with_the_brows_of_another():
    """The smile's code on the demo gallery's mouth region and the surprise's on its brows region
    (:func:`pandas_nb.evaluate.sheets.ict_mouth_brows_mix`; ``benchmarks/bench_ict_mix.py`` prints the
    brows' ratio for docs/large_meshes.md): closer to the exact mix than the neutral face, by at least
    10% over the face and 15% in the mouth region. The exact mix and the neutral face's errors are
    checked against the blendshapes directly."""
    from pandas_nb.evaluate.sheets import ict_mouth_brows_mix

    face = load_ict_face()
    out = ict_mouth_brows_mix(load_checkpoint("ict_face"), face)
    names = [str(n) for n in face.names]
    exact = face.neutral + sum(face.deltas[names.index(n)] for n in
                               ("mouthSmile_L", "mouthSmile_R", "browInnerUp_L", "browInnerUp_R", "browOuterUp_L",
                                "browOuterUp_R"))
    np.testing.assert_allclose(out["exact"], exact, atol=1e-5)
    diag = np.linalg.norm(face.neutral.max(0) - face.neutral.min(0))
    nothing = np.sqrt(((face.neutral - exact) ** 2).sum(1).mean()) / diag
    rep = out["errors"]
    assert rep["all"][1] == pytest.approx(nothing, rel=1e-6)
    assert set(rep) == {"all", "mouth", "brows"}
    assert rep["all"][0] < 0.9 * rep["all"][1]
    assert rep["mouth"][0] < 0.85 * rep["mouth"][1]
