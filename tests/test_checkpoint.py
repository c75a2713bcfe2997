"""Checkpoints: shipped names, the one resolver and its errors, the format, the model factory."""

import json

import pytest
import torch

from pandas_nb import checkpoint
from pandas_nb.checkpoint import (SHIPPED, available, build_model, load_checkpoint, pretrained, read_checkpoint,
                                  resolve_checkpoint, save_checkpoint)
from pandas_nb.config import PaNDaSConfig, TrainConfig

TINY = PaNDaSConfig.preset("tiny")


def test_pretrained_names(tmp_path):
    (tmp_path / "hand.pt").write_bytes(b"x")
    (tmp_path / "mine.pt").write_bytes(b"y")
    assert available(tmp_path) == sorted(set(SHIPPED) | {"mine"})
    assert pretrained("hand", tmp_path) == tmp_path / "hand.pt"
    assert pretrained("mine", tmp_path) == tmp_path / "mine.pt"
    with pytest.raises(FileNotFoundError, match="unknown checkpoint 'cat'; available: body, face, hand, ict_face, mine"):
        pretrained("cat", tmp_path)
    with pytest.raises(FileNotFoundError, match="'body' is known but .*body.pt is missing"):
        pretrained("body", tmp_path)
    with pytest.raises(ValueError, match="bare name"):
        pretrained("../hand", tmp_path)


def test_package_level_pretrained_is_the_function():
    import importlib

    import pandas_nb

    assert pandas_nb.pretrained is pretrained
    # no function shadows the module: both import forms give the module
    import pandas_nb.checkpoint as module
    assert module is checkpoint is importlib.import_module("pandas_nb.checkpoint")


def test_resolve_checkpoint(tmp_path):
    f = tmp_path / "model.pt"
    f.write_bytes(b"x")
    assert resolve_checkpoint(f) == f
    assert resolve_checkpoint(str(f)) == f
    (tmp_path / "face.pt").write_bytes(b"x")
    assert resolve_checkpoint("face", tmp_path) == tmp_path / "face.pt"
    with pytest.raises(FileNotFoundError, match="does not exist"):
        resolve_checkpoint(tmp_path / "nope.pt")
    with pytest.raises(FileNotFoundError, match="unknown checkpoint"):
        resolve_checkpoint("nope", tmp_path)


def test_bad_checkpoints_give_clear_errors(tmp_path):
    bad = tmp_path / "corrupt.pt"
    bad.write_bytes(b"this is not a checkpoint")
    with pytest.raises(ValueError, match="not a readable pandas-nb checkpoint"):
        load_checkpoint(bad)
    other = tmp_path / "other.pt"
    torch.save({"weights": torch.zeros(3)}, other)
    with pytest.raises(ValueError, match="not a pandas-nb checkpoint"):
        load_checkpoint(other)
    from pandas_nb.nn import PaNDaS

    good = tmp_path / "good.pt"
    save_checkpoint(good, PaNDaS(TINY), data_info={"fingerprint": "x"})
    raw = torch.load(good, weights_only=True)
    raw["model_config"] = json.dumps(PaNDaSConfig.preset("tiny", width=12).to_dict())
    torch.save(raw, tmp_path / "mismatch.pt")
    with pytest.raises(ValueError, match="do not match the stored model config"):
        load_checkpoint(tmp_path / "mismatch.pt")
    raw["model_config"] = json.dumps({"width": 8, "wings": 2})
    torch.save(raw, tmp_path / "unknown.pt")
    with pytest.raises(ValueError, match="do not match this version"):
        load_checkpoint(tmp_path / "unknown.pt")
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(good.read_bytes()[:200])
    with pytest.raises(ValueError, match="not a readable"):
        load_checkpoint(truncated)
    with pytest.raises(FileNotFoundError, match="shipped"):
        load_checkpoint("no-such-name")
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_checkpoint(tmp_path / "missing.pt")


def test_model_kind_is_stored_and_defaults_to_pandas(tmp_path):
    from conftest import random_model

    model = random_model()
    path = save_checkpoint(tmp_path / "m.pt", model, TrainConfig(steps=3), step=3)
    raw = torch.load(path, weights_only=True)
    assert raw["model_kind"] == "pandas"
    ck = read_checkpoint(path)
    assert ck["model_kind"] == "pandas" and ck["model_config"] == model.config and ck["train_config"].steps == 3
    del raw["model_kind"]  # a checkpoint written before model kinds existed (the shipped ones)
    torch.save(raw, tmp_path / "old.pt")
    old = load_checkpoint(tmp_path / "old.pt")
    assert type(old) is type(model)
    assert all(torch.equal(a, b) for a, b in zip(old.state_dict().values(), model.state_dict().values()))
    raw["model_kind"] = "nerf"
    torch.save(raw, tmp_path / "alien.pt")
    with pytest.raises(ValueError, match="unknown model kind 'nerf'"):
        read_checkpoint(tmp_path / "alien.pt")


def test_build_model_from_a_config_or_its_dict():
    a, b = build_model(TINY), build_model(TINY.to_dict())
    assert a.config == b.config == TINY
    assert [p.shape for p in a.parameters()] == [p.shape for p in b.parameters()]
    with pytest.raises(ValueError, match="unknown model kind"):
        build_model(TINY, kind="njf-typo")
    with pytest.raises(ValueError, match="needs a PaNDaSConfig"):
        build_model(TrainConfig())
    with pytest.raises(ValueError, match="unknown settings"):
        build_model({"width": 8, "wings": 2})


def test_shipped_checkpoints_are_found_by_name():
    for name in SHIPPED:
        path = pretrained(name)
        assert path.parent == checkpoint.CHECKPOINT_DIR and path.name == f"{name}.pt"
        assert resolve_checkpoint(name) == path
    assert checkpoint.CHECKPOINT_DIR.name == "checkpoints"


def _checkpoint_files():
    """Every checkpoint this checkout holds: the packaged ones, and the companions beside the
    tooling when they live there (``experiments/checkpoints``)."""
    from pathlib import Path

    folders = [checkpoint.CHECKPOINT_DIR, Path(__file__).resolve().parents[1] / "experiments" / "checkpoints"]
    return sorted(p for d in folders if d.is_dir() for p in d.glob("*.pt"))


def test_every_shipped_checkpoint_loads_from_its_flat_config(tmp_path):
    """The shipped files hold the flat configuration dict written before the parts existed: each
    loads, its settings land in the right parts with their values, the weights fit, and saving it
    again writes the parts, which load to the same model."""
    from pandas_nb.config import NJFConfig

    files = _checkpoint_files()
    assert {p.stem for p in files} >= set(SHIPPED)
    for path in files:
        raw = torch.load(path, weights_only=True)
        stored = json.loads(raw["model_config"])
        model = load_checkpoint(path)
        cfg = model.config
        config_cls = NJFConfig if raw.get("model_kind", "pandas") == "njf" else PaNDaSConfig
        assert type(cfg) is config_cls, path.name
        if not set(stored) & set(config_cls.PARTS):  # the flat form
            for name, value in stored.items():
                assert getattr(cfg, name) == value, (path.name, name)
                assert sum(name in part for part in cfg.to_dict().values()) == 1
        again = load_checkpoint(save_checkpoint(tmp_path / path.name, model))
        assert again.config == cfg and json.loads(torch.load(tmp_path / path.name, weights_only=True)["model_config"]) \
            == cfg.to_dict()
        assert all(torch.equal(a, b) for a, b in zip(again.state_dict().values(), model.state_dict().values()))


def test_flat_and_nested_config_dicts_read_alike(tmp_path):
    from pandas_nb.checkpoint import model_config_from_dict
    from pandas_nb.config import NJFConfig

    flat = {"width": 8, "n_blocks": 1, "k_eig": 8, "local_dim": 8, "encoder_channels": 4, "n_spectral": 6,
            "code_dim": 8, "gen_width": 16, "gen_layers": 2, "gen_groups": 4, "lambda_n": 0.25,
            "coord_scale": 1.5, "encode_faces": 40, "local_features_at": "coarse"}
    cfg = model_config_from_dict(flat)
    assert (cfg.arch.width, cfg.arch.coord_scale, cfg.loss.lambda_n, cfg.resolution.encode_faces,
            cfg.resolution.local_features_at) == (8, 1.5, 0.25, 40, "coarse")
    assert model_config_from_dict(cfg.to_dict()) == cfg
    assert model_config_from_dict({"code_dim": 4, "lambda_j": 1.0}, "njf") == NJFConfig(code_dim=4, lambda_j=1.0)
    # a file with a flat config: read, rebuilt, weights loaded
    model = build_model(cfg)
    raw = torch.load(save_checkpoint(tmp_path / "new.pt", model), weights_only=True)
    raw["model_config"] = json.dumps(flat)
    torch.save(raw, tmp_path / "flat.pt")
    old = load_checkpoint(tmp_path / "flat.pt")
    assert old.config == cfg
    assert all(torch.equal(a, b) for a, b in zip(old.state_dict().values(), model.state_dict().values()))
    with pytest.raises(ValueError, match="unknown settings"):
        model_config_from_dict({"arch": {"width": 8}, "wings": 2})
