"""The evaluation: its records against direct computations, the experiments' protocol, the command."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from pandas_nb import metrics as M
from pandas_nb.baselines import BaselineInterpolator
from pandas_nb.checkpoint import save_checkpoint
from pandas_nb.config import NJFConfig
from pandas_nb.dataset import load_dataset
from pandas_nb.evaluate import (
    COMPANIONS,
    DEFAULT_EXPERIMENTS,
    EXPERIMENTS,
    METRICS,
    EvalSettings,
    companion_checkpoints,
    evaluate,
    keyframe_segments,
    motion_segments,
    remeshes,
)
from pandas_nb.nn.njf import NJF

from conftest import SMALL_FACES, random_model

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def hand_data(tmp_path_factory):
    """A small data_synth hand: 16 poses (2 test), 5 frames per motion, partial poses, one scan, a
    remeshed variant (the correspondence-free track's targets)."""
    from data_synth.dataset import make_dataset

    out = tmp_path_factory.mktemp("hand") / "data"
    make_dataset("hand", 16, 0, str(out), faces=SMALL_FACES["hand"], frames=5, n_scans=1, n_partial_targets=1,
                 remeshed_faces=[1200], progress=False)
    return load_dataset(out)


@pytest.fixture(scope="module")
def result(hand_data):
    torch.manual_seed(0)
    njf = NJF(NJFConfig.preset("tiny")).eval()
    settings = EvalSettings(n_samples=500, arap_iters=5, arap_steps=2)
    models = {"pandas": random_model(0, std=0.05), "njf": njf, "pandas_no_normal": random_model(1, std=0.05)}
    return evaluate(models, hand_data, settings=settings, keep_examples=True)


def _records(ev, experiment, metric):
    return {r["method"]: r for r in ev.results if r["experiment"] == experiment and r["metric"] == metric}


@pytest.mark.slow
def test_every_experiment_reports_its_methods_with_units_and_translation(result):
    assert result.settings["skipped"] == {}
    keys = {(r["method"], r["experiment"], r["metric"]) for r in result.results}
    assert len(keys) == len(result.results)                      # one record per method/experiment/metric
    for r in result.results:
        assert (r["units"], r["translation"]) == METRICS[r["metric"]] and np.isfinite(r["value"]) and r["n"] >= 1
    by_exp = {e: {r["method"] for r in result.results if r["experiment"] == e} for e in EXPERIMENTS}
    assert by_exp["reconstruction"] == {"pandas", "njf", "pandas_no_normal", "arap", "identity"}
    assert by_exp["interpolation"] == {"pandas", "njf", "pandas_no_normal", "linear", "jacobian_interp", "arap",
                                       "ground_truth"}
    assert by_exp["local"] == {"pandas", "njf", "pandas_no_normal", "linear", "jacobian_interp", "arap", "identity"}
    assert by_exp["scan"] == {"pandas", "njf", "pandas_no_normal", "arap", "identity", "input"}
    assert by_exp["remesh_code"] == {"pandas", "njf", "pandas_no_normal"}
    assert by_exp["normal_ablation"] == {"pandas", "pandas_no_normal"}
    assert by_exp["local_binary"] == by_exp["local"]
    assert by_exp["scan_reconstruction"] == {"pandas", "njf", "pandas_no_normal", "registration", "arap", "identity",
                                             "input"}
    assert by_exp["scan_interpolation"] == {"pandas", "njf", "pandas_no_normal", "linear", "jacobian_interp", "arap"}
    assert by_exp["scan_local"] == by_exp["local"]
    tracks = {r["experiment"]: r["track"] for r in result.results}
    assert {e for e, t in tracks.items() if t == "free"} == {"scan_reconstruction", "scan_interpolation", "scan_local"}
    items = result.items["scan_local"]["pandas"]
    assert len(items["subset"]) == len(items["rms_over_diag_as_solved"]) == _records(
        result, "scan_local", "rms_over_diag_as_solved")["pandas"]["n"]
    json.dumps(result.to_json(), allow_nan=False)                 # JSON-able (no NaN)


@pytest.mark.slow
def test_reconstruction_and_scan_records_equal_a_direct_computation(hand_data, result):
    S, F = hand_data.source, hand_data.F
    test = [int(i) for i in hand_data.split("test")]
    ident = [M.rms_over_diag(S - S.mean(0) + hand_data.V[i].mean(0), hand_data.V[i]) for i in test]
    assert _records(result, "reconstruction", "rms_over_diag")["identity"]["value"] == pytest.approx(np.mean(ident))
    raw = [M.mse(S, hand_data.V[i]) for i in test]
    assert _records(result, "reconstruction", "mse_as_solved")["identity"]["value"] == pytest.approx(np.mean(raw))
    sc = hand_data.scans[0]
    GT = hand_data.V[sc.pose_index]
    s = M.SurfaceSampling(GT, F, 500, 0)
    cd = M.chamfer(S - S.mean(0) + GT.mean(0), F, GT, F, samples_a=s, samples_b=s) / M.bounding_box_diagonal(GT)
    assert _records(result, "scan", "chamfer")["identity"]["value"] == pytest.approx(cd)
    # the scan itself is close to the posed surface: noise and holes only
    assert _records(result, "scan", "chamfer_as_solved")["input"]["value"] < 0.01


@pytest.mark.slow
def test_interpolation_scores_the_inner_frames_of_each_keyframe_run(hand_data, result):
    """The default (staggered) motions bend between keyframes: the dataset lists the keyframes and
    every run from one to the next is scored (not the linear runs of the parameters)."""
    F, S = hand_data.F, hand_data.source
    keys = hand_data.sequence_keyframes_of(0)
    assert set(keys) == set(hand_data.sequences) and keys["fist"] == [0, 4]
    assert motion_segments(hand_data.sequence_params["fist"]) != [(0, 4)]   # the path bends
    rows, dist = [], []
    for motion, frames in sorted(hand_data.sequences.items()):
        for a, b in keyframe_segments(keys[motion]):
            ts = (np.arange(a + 1, b) - a) / (b - a)
            X = BaselineInterpolator("linear", frames[a], frames[b], F).frames(ts)
            rows += [M.rms_over_diag(x - x.mean(0) + g.mean(0), g) for x, g in zip(X, frames[a + 1:b])]
            dist += [M.edge_length_distortion(g, S, F) for g in frames[a + 1:b]]
    assert _records(result, "interpolation", "rms_over_diag")["linear"]["value"] == pytest.approx(np.mean(rows))
    gt = _records(result, "interpolation", "edge_distortion")["ground_truth"]
    assert gt["value"] == pytest.approx(np.mean(dist)) and gt["n"] == len(dist)
    # per-motion details add up to the aggregate
    det = [d for d in result.details if d["experiment"] == "interpolation" and d["method"] == "linear"
           and d["metric"] == "rms_over_diag"]
    assert sum(d["value"] * d["n"] for d in det) / sum(d["n"] for d in det) == pytest.approx(np.mean(rows))


@pytest.mark.slow
def test_local_baselines_leave_the_outside_exactly_in_place(hand_data, result):
    loc = _records(result, "local", "locality")
    assert loc["linear"]["value"] == 0.0 and loc["arap"]["value"] == 0.0
    assert loc["njf"]["value"] > loc["jacobian_interp"]["value"]   # no identity at zero: it moves outside
    ex = result.examples["local"]
    assert ex["mask"].shape == (len(hand_data.F),) and 0 < ex["mask"].mean() < 1
    np.testing.assert_array_equal(ex["methods"]["identity"], hand_data.source)


def test_motion_segments_cut_at_bends_and_drop_two_frame_runs():
    t = np.linspace(0, 1, 9)[:, None]
    P = np.where(t < 1 / 3, t, 2 / 3 - t)       # a bend between frames 2 and 3 (t = 1/3)
    assert motion_segments(P) == [(0, 2), (3, 8)]
    assert motion_segments(np.linspace(0, 1, 5)[:, None] * [1.0, -2.0]) == [(0, 4)]
    with pytest.raises(ValueError, match="K >= 2"):
        motion_segments(np.zeros((1, 3)))


def test_remeshes_are_other_triangulations_of_the_same_surface(sphere):
    V, F = sphere(3)
    out = remeshes(V, F)
    Vs, Fs = out["subdivided"]
    assert len(Fs) == 4 * len(F) and np.allclose(np.linalg.norm(Vs, axis=1).max(), 1.0)
    Vr, Fr = out["remeshed"]
    assert len(Fr) == len(F) and not np.array_equal(np.sort(Vr, 0), np.sort(V, 0))
    assert M.chamfer(V, F, Vr, Fr, n_samples=2000) < 0.01


def test_companions_of_a_shipped_name(tmp_path):
    for name in ("hand", "njf_hand", "hand_maxpool"):
        (tmp_path / f"{name}.pt").write_bytes(b"")
    found, missing = companion_checkpoints("hand", tmp_path)
    assert set(found) == {"njf", "pandas_maxpool"} and found["njf"] == tmp_path / "njf_hand.pt"
    assert missing["pandas_meanpool"] == "hand_meanpool"
    assert companion_checkpoints(str(tmp_path / "hand.pt"), tmp_path) == ({}, {})
    # by default the companions of the repository's experiments/checkpoints/
    found, missing = companion_checkpoints("hand")
    assert {"njf", "pandas_meanpool", "pandas_no_normal"} <= set(found) and set(found) | set(missing) == set(COMPANIONS)
    found, missing = companion_checkpoints("body")
    assert set(found) == {"njf"} and missing["pandas_signed"] == "body_signed"


@pytest.mark.slow
def test_evaluate_command_writes_the_flat_records(hand_data, tmp_path):
    torch.manual_seed(0)
    model = random_model(2, std=0.05)
    ck = save_checkpoint(tmp_path / "tiny.pt", model)
    njf = save_checkpoint(tmp_path / "njf.pt", NJF(NJFConfig.preset("tiny")))
    out = tmp_path / "eval.json"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "PANDAS_NB_FAST": "1", "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "pandas_nb", "evaluate", "--ckpt", str(ck), "--data", hand_data.path,
           "--json", str(out), "--experiments", "reconstruction", "local", "--with", f"njf={njf}", "--quiet"]
    subprocess.run(cmd, check=True, env=env, cwd=tmp_path)
    doc = json.loads(out.read_text())
    assert {"results", "details", "settings", "timing"} <= set(doc)
    methods = {r["method"] for r in doc["results"]}
    assert {"pandas", "njf", "arap", "linear", "identity"} <= methods
    assert {r["experiment"] for r in doc["results"]} == {"reconstruction", "local"}
    assert all(set(r) >= {"method", "experiment", "metric", "value"} for r in doc["results"])
    assert doc["settings"]["evaluation"]["max_items"] == 2                 # the short-run switch
    bad = subprocess.run(cmd[:-3] + ["--with", "vcmc=x.pt"], env=env, cwd=tmp_path, capture_output=True, text=True)
    assert bad.returncode == 2 and "METHOD=CKPT" in bad.stderr


@pytest.mark.slow
def test_bad_arguments_are_refused(hand_data):
    with pytest.raises(ValueError, match="unknown experiments"):
        evaluate({}, hand_data, experiments=["timing"])
    with pytest.raises(ValueError, match="unknown learned methods"):
        evaluate({"vcmc": random_model()}, hand_data)
    ev = evaluate({}, hand_data, experiments=["remesh_code", "interpolation"], methods=["linear"],
                  settings=EvalSettings(max_items=1))
    assert ev.settings["skipped"] == {"remesh_code": "no learned model to encode with"}
    assert {r["method"] for r in ev.results} == {"linear"}
    # the coarse-mesh experiments run when named, and need a model that encodes coarse
    assert set(EXPERIMENTS) - set(DEFAULT_EXPERIMENTS) == {"full_resolution", "partial_poses"}
    ev = evaluate({"pandas": random_model(0)}, hand_data, experiments=["full_resolution"])
    assert "config.encode_faces" in ev.settings["skipped"]["full_resolution"] and ev.results == []


@pytest.mark.slow
def test_normal_ablation_alone_decodes_the_same_in_between_frames(hand_data, result):
    """normal_ablation asked for alone decodes the frames that interpolation decodes when both run."""
    models = {"pandas": random_model(0, std=0.05), "pandas_no_normal": random_model(1, std=0.05)}
    alone = evaluate(models, hand_data, experiments=["normal_ablation"],
                     settings=EvalSettings(n_samples=500, arap_iters=5, arap_steps=2))
    assert alone.settings["skipped"] == {}
    for r in alone.results:
        assert r["value"] == pytest.approx(result.value(r["method"], "normal_ablation", r["metric"]), rel=1e-12)


def test_each_identity_is_scored_on_its_own_source(tmp_path):
    """Two identities: their partial poses and test poses are scored against their own rest pose."""
    from data_synth.dataset import make_dataset

    make_dataset("hand", 8, 1, str(tmp_path / "d"), faces=SMALL_FACES["hand"], frames=3, n_scans=0,
                 n_partial_targets=1, identities=2, progress=False)
    ds = load_dataset(tmp_path / "d")
    assert ds.n_identities == 2
    ev = evaluate({}, ds, experiments=["local", "reconstruction"], methods=["identity", "linear"],
                  settings=EvalSettings(n_samples=200))
    for k, src in enumerate(ds.sources):
        items = ds.partials_of(k)
        expected = np.mean([M.rms_over_diag(ds.V[src] - ds.V[src].mean(0) + it["V"].mean(0), it["V"]) for it in items])
        got = [d["value"] for d in ev.details if d["experiment"] == "local" and d["method"] == "identity"
               and d["metric"] == "rms_over_diag" and d["subset"].endswith(f"@id{k}")]
        assert np.mean(got) == pytest.approx(expected, rel=1e-12) and len(got) == len(items) == 3
    subsets = {d["subset"] for d in ev.details if d["experiment"] == "reconstruction"}
    assert subsets == {f"test@id{ds.identity_of(i)}" for i in ds.split("test")}


@pytest.mark.slow
def test_correspondence_free_targets_differ_from_training_and_the_baselines_see_only_them(hand_data, result):
    """The scan-like target is in its own frame, of another density, corrupted otherwise than in
    training; ``registration`` is the source registered onto the ICP-aligned target, no ground truth."""
    from pandas_nb.config import TrainConfig
    from pandas_nb.evaluate import SCAN_CORRUPTION, TRAINING_CORRUPTION, register
    from pandas_nb.evaluate.free import FreeTarget, item_seed

    tc = TrainConfig()
    assert (tc.augment_noise, tc.augment_holes, tc.augment_hole_radius) == tuple(
        TRAINING_CORRUPTION[k] for k in ("noise", "holes", "hole_radius"))
    assert all(SCAN_CORRUPTION[k] != TRAINING_CORRUPTION[k] for k in SCAN_CORRUPTION)
    from pandas_nb.augment import Triangulation

    ds, F, S = hand_data, hand_data.F, hand_data.source
    rem = ds.remeshed[1200]
    c = SCAN_CORRUPTION
    tri = Triangulation.from_mesh(S, F, rem.V[int(np.flatnonzero(rem.pose_index == ds.sources[0])[0])], rem.F,
                                  holes=c["holes"], hole_radius=c["hole_radius"], noise=c["noise"])
    i = int(ds.split("test")[0])
    tg = FreeTarget(tri, ds.V[i], F, S, item_seed(0, 0, i), c)
    assert len(tg.V) != len(S) and tg.alignment.angle_degrees > 1.0
    # ICP brings it onto the source (the input every method gets), closer than its own frame
    assert M.chamfer(tg.aligned, tg.F, S, F) < M.chamfer(tg.V, tg.F, S, F)
    R = register(S, F, tg.aligned, tg.F)
    want = M.rms_over_diag(R, ds.V[i])
    got = [v for v, sub in zip(result.items["scan_reconstruction"]["registration"]["rms_over_diag_as_solved"],
                               result.items["scan_reconstruction"]["registration"]["subset"])]
    assert got[0] == pytest.approx(want, rel=1e-9)


def test_binary_local_masks_are_the_painted_parts(hand_data, result):
    ex = result.examples["local_binary"]
    assert set(np.unique(ex["mask"])) == {0.0, 1.0}
    loc = _records(result, "local_binary", "locality")
    assert loc["linear"]["value"] == 0.0 and loc["arap"]["value"] == 0.0
    ex = result.examples["scan_local"]
    assert set(np.unique(ex["mask"])) == {0.0, 1.0}


def test_recorded_results_of_the_checkout_and_a_clear_error_without(tmp_path):
    from pandas_nb.evaluate import recorded_results

    records = recorded_results("hand")
    assert records and {"method", "experiment", "metric", "value", "n"} <= set(records[0])
    assert {r["experiment"] for r in records} >= {"reconstruction", "local", "remesh_code"}
    with pytest.raises(FileNotFoundError, match="python -m tools.results"):
        recorded_results("hand", folder=tmp_path)
