"""Training under torchrun: 2 CPU processes (gloo) keep equal replicas, with several sources."""

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from conftest import bent_identities
from pandas_nb.config import PaNDaSConfig
from pandas_nb.train import TrainConfig, load_checkpoint, read_checkpoint, train

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}


@pytest.mark.timeout(240)
def test_torchrun_two_cpu_processes_several_sources(tmp_path):
    ds = bent_identities(n_per=8, identities=2, held_out=1, out=tmp_path / "data")
    out = tmp_path / "ddp.pt"
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
           "-m", "pandas_nb.train", "--data", str(tmp_path / "data"), "--out", str(out), "--steps", "6",
           "--preset", "tiny", "--batch-size", "3", "--seed", "5", "--val-every", "3", "--threads", "1", "--quiet",
           "--cache-dir", str(tmp_path / "cache")]
    run = subprocess.run(cmd, cwd=tmp_path, env=ENV, capture_output=True, text=True, timeout=220)
    assert run.returncode == 0, run.stderr[-3000:]
    assert "trained 6 steps" in run.stdout and "held-out identities" in run.stdout
    ck = read_checkpoint(out)
    m = ck["metrics"]
    assert m["world_size"] == 2
    assert m["replica_max_abs_diff"] == 0.0  # all ranks end with bit-identical weights
    assert set(m["test"]["per_identity"]) == {"0", "1"} and m["test_identities"]["n"] == 7
    # the two processes drew different targets: averaged gradients differ from one process's
    single = train(ds, None, PaNDaSConfig.preset("tiny"), TrainConfig(steps=6, batch_size=3, seed=5, val_every=3),
                   progress=False, cache_dir=False).model
    ddp = load_checkpoint(out)
    diffs = [float((a - b).abs().max()) for a, b in zip(single.state_dict().values(), ddp.state_dict().values())]
    assert max(diffs) > 1e-6
    # and training moved the weights away from the initialisation
    torch.manual_seed(5)
    from pandas_nb.nn import PaNDaS

    init = PaNDaS(ck["model_config"])
    assert float((init.h.out.weight - ddp.h.out.weight).detach().abs().max()) > 0


@pytest.mark.timeout(240)
def test_make_checkpoints_trains_a_recipe_under_torchrun(tmp_path, monkeypatch):
    """The recipe path for nproc > 1: every process runs the worker with the resolved recipe."""
    from pandas_nb import make_checkpoints as mc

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
