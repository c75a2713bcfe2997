"""Training under torchrun: 2 CPU processes (gloo) keep equal replicas, with several sources."""

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from conftest import bent_identities
from pandas_nb.config import PaNDaSConfig
from pandas_nb.checkpoint import load_checkpoint, read_checkpoint
from pandas_nb.config import TrainConfig
from pandas_nb.train import train

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}


@pytest.mark.slow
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


@pytest.mark.slow
def test_torchrun_plateau_schedule_decides_on_rank_zero_for_both(tmp_path):
    """Under DDP the plateau decisions (drops, stop) are rank 0's and reach the other process: both
    stop at the same step and end with the same weights."""
    bent_identities(n_per=8, identities=2, held_out=0, out=tmp_path / "data")
    out = tmp_path / "plateau.pt"
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
           "-m", "pandas_nb.train", "--data", str(tmp_path / "data"), "--out", str(out), "--steps", "400",
           "--preset", "tiny", "--batch-size", "2", "--lr", "0.02", "--val-every", "3", "--schedule", "plateau",
           "--patience", "1", "--max-decays", "1", "--threads", "1", "--quiet", "--cache-dir", str(tmp_path / "cache")]
    run = subprocess.run(cmd, cwd=tmp_path, env=ENV, capture_output=True, text=True, timeout=220)
    assert run.returncode == 0, run.stderr[-3000:]
    m = read_checkpoint(out)["metrics"]
    assert m["schedule"]["stopped"] and m["steps"] < 400 and m["world_size"] == 2
    assert m["replica_max_abs_diff"] == 0.0
