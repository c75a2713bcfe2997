"""The checkpoint recipes of tools/make_checkpoints.py: resolving bases, one recipe end to end, the
ICT face's coarse recipe, a recipe under torchrun, and where the files go."""

import json
from pathlib import Path

import pytest

from conftest import bent_identities
from pandas_nb.checkpoint import CHECKPOINT_DIR, load_checkpoint, read_checkpoint
from pandas_nb.coarse import COARSE_FACES
from pandas_nb.config import NJFConfig, TrainConfig
from pandas_nb.evaluate import COMPANION_DIR, METRICS_TABLE
from pandas_nb.train import train
from tools import make_checkpoints as mc

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_make_checkpoints_end_to_end(tmp_path, monkeypatch):
    """The checkpoint recipe runs the data_synth command, trains, ships the file and records metrics (tiny sizes)."""
    rec = {"family": "hand", "data": {"n": 8, "seed": 0, "faces": 900, "scans": 0, "frames": 2},
           "preset": "tiny", "model": {"lambda_j": 1.0}, "train": {"steps": 3, "batch_size": 2, "val_every": 3, "seed": 0}}
    monkeypatch.setitem(mc.RECIPES, "hand", rec)
    monkeypatch.setitem(mc.RECIPES, "hand_meanpool", {"base": "hand", "model": {"aggregator": "mean"}})
    assert mc.main(["--names", "hand", "hand_meanpool", "--out", str(tmp_path / "ck"), "--work", str(tmp_path / "work"),
                    "--quiet", "--cache-dir", str(tmp_path / "cache")]) == 0
    table = json.loads((tmp_path / "ck" / "metrics.json").read_text())
    entry = table["hand"]
    command = "python -m data_synth make --family hand --n 8 --seed 0 --faces 900 --scans 0 --frames 2 --out DIR"
    assert entry["dataset_command"] == command
    model = load_checkpoint(tmp_path / "ck" / "hand.pt", expected_fingerprint=entry["data_fingerprint"])
    assert model.checkpoint_info["metrics"]["test"] == entry["test"]
    assert entry["file_bytes"] < 5_000_000 and entry["steps"] == 3 and entry["steps_per_second"] > 0
    assert 0 < entry["test_identity_baseline_rms_over_diag"] < 1
    # the shipped form: no optimiser state, the dataset command instead of a machine path
    ck = read_checkpoint(tmp_path / "ck" / "hand.pt")
    assert ck["optimizer"] == {} and ck["data"]["path"] == command
    # its learning curve beside it, and the window means of the training curves in the file
    curve = json.loads((tmp_path / "ck" / "hand.json").read_text())
    assert (tmp_path / "ck" / "hand.png").stat().st_size > 1000
    assert curve["window"] == mc.CURVE_WINDOW and curve["step"] == [2] and len(curve["val_step"]) == 2
    assert ck["curves"]["step"] == [2] and len(curve["train_rms_over_diag"]) == 1
    assert ck["curves"]["window"] == mc.SHIPPED_CURVE_WINDOW and ck["curves"]["mse"] == curve["mse"]
    assert "train_rms_over_diag" not in ck["curves"]   # derived from mse, left out of the file
    # the ablation: the same data and training, the aggregator changed
    ab = read_checkpoint(tmp_path / "ck" / "hand_meanpool.pt")
    assert ab["model_config"].aggregator == "mean" and ab["model_config"].lambda_j == 1.0
    assert ab["data"]["fingerprint"] == entry["data_fingerprint"] and table["hand_meanpool"]["steps"] == 3
    # resuming from a shipped file continues with a fresh optimizer, and says so
    ds_dir = next((tmp_path / "work").iterdir())
    r = train(ds_dir, None, None, TrainConfig(steps=5, batch_size=2, val_every=5, seed=0), resume=ck["path"],
              progress=False, cache_dir=False)
    assert r.metrics["steps"] == 5 and r.metrics["resumed_fresh_optimizer"] is True


def test_recipes_resolve_their_bases():
    hand = mc.recipe("hand")
    assert hand["model_kind"] == "pandas" and hand["data"]["identities"] > 1 and hand["train"]["steps"] > 0
    mean = mc.recipe("hand_meanpool")
    assert mean["model"] == {**hand["model"], "aggregator": "mean"} and mean["data"] == hand["data"]
    assert mc.model_config(mean).aggregator == "mean" and mc.model_config(hand).aggregator == "spectral"
    book = {"a": {"family": "hand", "data": {"n": 5, "seed": 1}, "preset": "tiny", "model": {"width": 4},
                  "train": {"steps": 2, "lr": 1e-3}},
            "b": {"base": "a", "train": {"steps": 7}, "data": {"identities": 2}},
            "c": {"base": "b", "model_kind": "other", "model": {"depth": 2}},
            "x": {"base": "y"}, "y": {"base": "x"}}
    b = mc.recipe("b", book)
    assert b["train"] == {"steps": 7, "lr": 1e-3} and b["data"] == {"n": 5, "seed": 1, "identities": 2}
    assert b["model"] == {"width": 4} and b["preset"] == "tiny"
    c = mc.recipe("c", book)  # another model kind does not inherit the architecture
    assert c["model"] == {"depth": 2} and "preset" not in c and c["train"]["steps"] == 7
    assert mc.dataset_command(b) == ["-m", "data_synth", "make", "--family", "hand", "--n", "5", "--seed", "1",
                                     "--identities", "2"]
    with pytest.raises(ValueError, match="cycle"):
        mc.recipe("x", book)
    with pytest.raises(ValueError, match="no recipe 'z'"):
        mc.recipe("z", book)


@pytest.mark.slow
def test_the_ict_face_recipe_end_to_end(tmp_path, monkeypatch):
    """The ict_face recipe (tiny sizes): coarse training, the file without optimiser
    state, and the metrics entry with the full-resolution and partial-pose scores."""
    recipe = mc.RECIPES["ict_face"]
    assert recipe["model"]["encode_faces"] == COARSE_FACES
    # every recipe stops on a plateau, with a step cap and a time cap for a loaded machine
    assert recipe["train"]["schedule"] == "plateau" and recipe["train"]["steps"] > 0 and recipe["train"]["seed"] == 0
    tiny = {**recipe, "data": {**recipe["data"], "n": 4}, "preset": "tiny", "nproc": 1,
            "train": {**recipe["train"], "steps": 2, "batch_size": 2, "val_every": 2, "compile": False}}
    monkeypatch.setitem(mc.RECIPES, "ict_face", tiny)
    assert mc.main(["--families", "ict_face", "--out", str(tmp_path / "ck"), "--work", str(tmp_path / "work"),
                    "--quiet", "--cache-dir", str(tmp_path / "cache")]) == 0
    entry = json.loads((tmp_path / "ck" / "metrics.json").read_text())["ict_face"]
    assert entry["dataset_command"] == "python -m data_synth make --family ict_face --n 4 --seed 0 --out DIR"
    ck = read_checkpoint(tmp_path / "ck" / "ict_face.pt")
    assert ck["optimizer"] == {} and ck["model_config"].encode_faces == COARSE_FACES
    assert ck["model_config"].coord_scale == 1.0
    n_test = 21 + 1  # the symmetric targets and one random pose
    assert entry["test"]["n"] == entry["test_coarse"]["n"] == n_test
    full = entry["full_resolution"]
    assert full["fine_faces"] == 18460 and full["coarse_faces"] <= COARSE_FACES
    assert full["symmetric_targets"]["n"] == 21 and full["random_poses"]["n"] == 1
    assert full["coarse_features"]["local_features_at"] == "coarse"
    p = entry["partials"]
    assert p["n"] == 42 and set(p["by_side"]) == {"L", "R"}
    assert p["max"]["vertex_blend_rms_over_diag"] < 0.05 * p["mean"]["partial_motion_rms_over_diag"]
    assert "linear" in entry["interpolation"]
    # trained in raw coordinates: its vertex term is not in diagonal units, so no training RMS/diag
    curve = json.loads((tmp_path / "ck" / "ict_face.json").read_text())
    assert "train_rms_over_diag" not in curve and "train_rms_over_diag" not in ck["curves"]
    assert curve["val_step"] == ck["curves"]["val_step"] and len(curve["loss"]) == len(curve["step"])


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_make_checkpoints_trains_a_recipe_under_torchrun(tmp_path, monkeypatch):
    """The recipe path for nproc > 1: every process runs the worker with the resolved recipe."""
    monkeypatch.setenv("PYTHONPATH", str(ROOT))

    bent_identities(n_per=6, identities=2, held_out=0, out=tmp_path / "data")
    rec = mc.recipe("r", {"r": {"family": "finger", "data": {"n": 12, "seed": 0}, "preset": "tiny",
                                "model": {"aggregator": "max"}, "nproc": 2,
                                "train": {"steps": 4, "batch_size": 2, "val_every": 2, "seed": 1}}})
    mc._train_torchrun(2, rec, tmp_path / "data", tmp_path / "r.pt", False, tmp_path / "cache")
    ck = read_checkpoint(tmp_path / "r.pt")
    assert ck["metrics"]["world_size"] == 2 and ck["metrics"]["replica_max_abs_diff"] == 0.0
    assert ck["model_config"].aggregator == "max" and ck["train_config"].steps == 4 and ck["step"] == 4
    assert ck["data"]["n_sources"] == 2


def test_another_model_kind_has_a_recipe_of_its_family():
    rec = mc.recipe("njf_hand")
    cfg = mc.model_config(rec)
    assert isinstance(cfg, NJFConfig) and cfg == NJFConfig.preset("cpu-fast", **mc.LOSS)
    assert rec["data"] == mc.recipe("hand")["data"] and rec["train"] == mc.recipe("hand")["train"]
    assert rec["nproc"] == mc.recipe("hand")["nproc"]


def test_files_go_to_the_package_the_experiments_folder_or_one_folder(tmp_path):
    assert mc.destination("hand") == CHECKPOINT_DIR / "hand.pt"
    assert mc.destination("njf_hand") == COMPANION_DIR / "njf_hand.pt"
    assert mc.destination("hand_meanpool", tmp_path) == tmp_path / "hand_meanpool.pt"
    assert mc.table_path() == METRICS_TABLE and mc.table_path(tmp_path) == tmp_path / "metrics.json"
    assert COMPANION_DIR == ROOT / "experiments" / "checkpoints" and METRICS_TABLE == ROOT / "docs" / "metrics.json"
    # every companion the evaluation compares with is in the repository, none in the package
    for name in ("njf_hand", "njf_body", "njf_face", "hand_meanpool", "hand_no_normal"):
        assert (COMPANION_DIR / f"{name}.pt").is_file() and not (CHECKPOINT_DIR / f"{name}.pt").exists()
    table = json.loads(METRICS_TABLE.read_text())
    assert {"hand", "body", "face", "ict_face", "njf_hand", "hand_no_normal"} <= set(table)


def test_trial_settings_merge_into_the_recipe_and_bad_ones_are_named(tmp_path, capsys):
    import tools.make_checkpoints as mc

    rec = mc.with_overrides(mc.recipe("hand"), ["n_spectral=32", "code_dim=128"], ["steps=24000"])
    assert rec["model"] == {**mc.recipe("hand")["model"], "n_spectral": 32, "code_dim": 128}
    assert rec["train"]["steps"] == 24000 and rec["train"]["lr"] == mc.recipe("hand")["train"]["lr"]
    assert mc.recipe("hand")["train"]["steps"] != 24000          # the recipe itself is unchanged
    with pytest.raises(ValueError, match="KEY=VALUE"):
        mc.with_overrides(rec, ["code_dim"])
    with pytest.raises(ValueError, match="not JSON"):
        mc.with_overrides(rec, ["aggregator=mean"])
    with pytest.raises(SystemExit):
        mc.main(["--names", "hand", "--set", "code_dim=128"])       # a trial needs --out
    assert "give it --out" in capsys.readouterr().err
