"""Where a hand training step's time goes, stage by stage, and what each speed-up changes.

A step (:func:`pandas_nb.train.train_step`) draws one source and ``batch`` targets of it, then:

1. ``encode``: the global code of the source and the targets, ``z(T_b) - z(S)`` (DiffusionNet on
   every mesh, then the spectral aggregator and the linear map to ``z``), one batched pass;
2. ``local``: the local features ``u = g(S)`` of the source (a DiffusionNet on S);
3. ``generator``: the Jacobians ``I + h(u, z_b) - h(u, 0)`` of every face and target;
4. ``poisson``: the Poisson solve of the Jacobians (one factorisation, several right-hand sides);
5. ``loss``: the vertex and normal terms;
6. ``backward``: the gradients of all of it (a second solve with the same factor for the Poisson step);
7. ``optimizer``: gradient clipping and the AdamW step.

The operators of every mesh are computed once before training (cached on disk), so a step never
computes an eigenbasis. The benchmark times each stage of many steps on a hand dataset
(``data_synth``, 1538 faces, the ``cpu-fast`` preset, batch 4) and prints medians; with
``--variants`` it runs the named variants of the step side by side, interleaved in one process,
and with ``--against REF`` the step of the code at the git revision ``REF`` (a temporary
worktree) in alternating rounds; it prints each one's speed-up against that baseline, measured in
the same run::

    python benchmarks/bench_train_step.py --threads 1 --against main
    python benchmarks/bench_train_step.py --threads 2 --against main
    python benchmarks/bench_train_step.py --threads 1 --processes 2 --against main   # two processes at once
    python benchmarks/bench_train_step.py --threads 1 --variants baseline compiled
    python benchmarks/bench_train_step.py --denormals          # the denormal guard of DiffusionNet

Variants (:data:`VARIANTS`): ``baseline`` is the step as :func:`pandas_nb.train.train_step` runs
it; ``fast`` the step with the speed-ups that :class:`pandas_nb.config.TrainConfig` turns on by
default; the others switch one speed-up each so that its own gain can be read.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

STAGES = ("encode", "local", "generator", "poisson", "loss", "backward", "optimizer")


def _dataset(n: int, seed: int, out: str | None):
    import data_synth
    from pandas_nb.dataset import load_dataset

    folder = out or os.path.join(tempfile.gettempdir(), f"pandas_nb_bench_step_hand_{n}_{seed}")
    if not os.path.exists(os.path.join(folder, "dataset.json")):
        data_synth.make_dataset("hand", n, seed, folder, n_scans=0, n_partial_targets=0, progress=False)
    return load_dataset(folder)


class Timer:
    """Stage durations of one step (wall seconds, ``time.perf_counter``)."""

    def __init__(self):
        self.t = time.perf_counter()
        self.times: dict = {}

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.times[name] = self.times.get(name, 0.0) + now - self.t
        self.t = now


def staged_step(model, opt, bank, batch: int, g: torch.Generator, grad_clip: float = 1.0) -> dict:
    """One training step of ``model`` on targets drawn from ``bank``, stage by stage (the same
    computation as :func:`pandas_nb.train.train_step` without scan-like encodings)."""
    from pandas_nb.losses import pandas_loss

    grp, pick, _ = bank.draw(g, batch)
    ctxs, targets, centroids, normals, J_target = bank.batch(grp.source, pick,
                                                             with_jacobians=model.config.loss.lambda_j > 0)
    S = grp.source
    tm = Timer()
    codes = model.shape_codes([S, *ctxs])
    Z = codes[1:] - codes[:1]
    tm.lap("encode")
    u = model.local_features(S)
    tm.lap("local")
    J = model.code_jacobians(S, u, Z, batched=True)
    tm.lap("generator")
    X = S.solver.solve_torch(J.to(torch.float64), centroids)
    tm.lap("poisson")
    cfg = model.config
    loss, _ = pandas_loss(X, targets, J, S.edges, normals, cfg.loss.lambda_n, cfg.arch.coord_scale,
                          cfg.loss.lambda_j, J_target, S.face_normals)
    tm.lap("loss")
    opt.zero_grad(set_to_none=True)
    loss.backward()
    tm.lap("backward")
    if grad_clip > 0:
        torch.nn.utils.clip_grad_norm_(model.parameters(), grad_clip)
    opt.step()
    tm.lap("optimizer")
    tm.times["total"] = sum(tm.times.values())
    return tm.times


def build(variant: str, ds, seed: int = 0):
    """Model, optimiser and context bank of one variant (see :data:`VARIANTS`)."""
    import dataclasses

    from pandas_nb.checkpoint import build_model, config_kind
    from pandas_nb.config import PaNDaSConfig, TrainConfig
    from pandas_nb.mesh import bounding_box_diagonal
    from pandas_nb.sampler import ContextBank

    settings = VARIANTS[variant]
    cfg = PaNDaSConfig.preset("cpu-fast")
    cfg = dataclasses.replace(cfg, coord_scale=float(bounding_box_diagonal(ds.V[ds.source_index])))
    torch.manual_seed(seed)
    model = build_model(cfg, config_kind(cfg)).train()
    tc = TrainConfig(**settings.get("train", {}))
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3)
    train_idx = [int(i) for i in ds.split("train")]
    bank = ContextBank(model, ds, train_idx, False, None, tc)
    if getattr(tc, "compile", False):  # an older revision (--against) has no such setting
        model.compile_for_training()
    return model, opt, bank


#: name -> settings of a step variant (``train``: TrainConfig fields): the step as it runs by
#: default, and with the generator compiled (``TrainConfig.compile``)
VARIANTS: dict = {"baseline": {}, "compiled": {"train": {"compile": True}}}


def run(variants, steps: int, warmup: int, batch: int, threads: int, n: int, seed: int) -> dict:
    """Median seconds per stage of ``steps`` steps (after ``warmup``) of each variant, interleaved."""
    torch.set_num_threads(threads)
    ds = _dataset(n, seed, None)
    built = {v: build(v, ds) for v in variants}
    times = {v: {s: [] for s in (*STAGES, "total")} for v in variants}
    for k in range(warmup + steps):
        for v in variants:  # interleaved: the variants share the machine's state
            model, opt, bank = built[v]
            g = torch.Generator().manual_seed(1000 + k)
            t = staged_step(model, opt, bank, batch, g)
            if k >= warmup:
                for s, x in t.items():
                    times[v][s].append(x)
    return {v: {s: statistics.median(x) for s, x in times[v].items()} for v in variants}


def denormal_study(n: int, seed: int, repeats: int = 3) -> dict:
    """Median seconds of the encoder's forward and backward pass over a batch of five hand meshes,
    with the denormal guard (:data:`pandas_nb.nn.diffusion_net.DENORMAL_FLOOR`), without it, and
    without it but with torch's flush-to-zero (``torch.set_flush_denormal``). The diffusion times
    are spread over [0, 0.3] (the range of trained models) so that some coefficients
    ``exp(-lambda t)`` fall below float32's smallest normal number."""
    from pandas_nb.nn.diffusion_net import DENORMAL_FLOOR

    torch.set_num_threads(1)
    ds = _dataset(n, seed, None)
    model, _, bank = build("baseline", ds)
    blocks = list(model.g.blocks) + list(model.f.features.blocks)
    with torch.no_grad():
        for blk in blocks:
            blk.diffusion.diffusion_time.copy_(torch.linspace(0.0, 0.3, blk.diffusion.channels))
    grp, pick, _ = bank.draw(torch.Generator().manual_seed(0), 4)
    ctxs = [bank.ctx[int(i)] for i in pick]
    evals = torch.stack([c.ops.evals for c in [grp.source, *ctxs]])
    raw = torch.exp(-evals[..., None] * blocks[0].diffusion.diffusion_time)
    tiny = torch.finfo(torch.float32).tiny
    out = {"denormal_coefficients": int(((raw > 0) & (raw < tiny)).sum()), "coefficients": int(raw.numel())}

    def once():
        t0 = time.perf_counter()
        model.shape_codes([grp.source, *ctxs]).square().sum().backward()
        return time.perf_counter() - t0

    cases = {"guard": (DENORMAL_FLOOR, False), "no_guard": (0.0, False), "no_guard_flush_to_zero": (0.0, True)}
    times: dict = {k: [] for k in cases}
    for _ in range(repeats):
        for name, (floor, flush) in cases.items():
            for blk in blocks:
                blk.diffusion.floor = floor
            torch.set_flush_denormal(flush)
            for _ in range(3):
                once()
            times[name].append(statistics.median(once() for _ in range(15)))
    torch.set_flush_denormal(False)
    out.update({k: statistics.median(v) for k, v in times.items()})
    return out


def _worker_cmd(tree: Path, args, variants, out: str) -> list[str]:
    return [sys.executable, str(Path(__file__).resolve()), "--worker", "--threads", str(args.threads),
            "--steps", str(args.steps), "--warmup", str(args.warmup), "--batch", str(args.batch), "--n", str(args.n),
            "--variants", *variants, "--json", out]


def _checkout(ref: str) -> Path:
    """A temporary git worktree of ``ref`` (its code is what "before" means)."""
    repo = Path(__file__).resolve().parents[1]
    where = Path(tempfile.mkdtemp(prefix="pandas_nb_bench_")) / "tree"
    subprocess.run(["git", "-C", str(repo), "worktree", "add", "--detach", "-q", str(where), ref], check=True)
    return where


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads per process")
    p.add_argument("--processes", type=int, default=1, help="benchmark processes running at once (each times its own steps)")
    p.add_argument("--steps", type=int, default=20, help="timed steps per round")
    p.add_argument("--warmup", type=int, default=5)
    p.add_argument("--rounds", type=int, default=3, help="rounds; each times every variant (and --against) once")
    p.add_argument("--batch", type=int, default=4)
    p.add_argument("--n", type=int, default=64, help="poses of the hand dataset")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--variants", nargs="+", default=["baseline"], choices=sorted(VARIANTS))
    p.add_argument("--against", default=None, metavar="REF",
                   help="also time the step of the code at this git revision (a temporary worktree), alternating")
    p.add_argument("--json", default=None, help="write the medians here")
    p.add_argument("--denormals", action="store_true",
                   help="time the encoder with and without the denormal guard instead (one thread)")
    p.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.denormals:
        r = denormal_study(args.n, args.seed, args.rounds)
        print(f"{r['denormal_coefficients']} of {r['coefficients']} coefficients exp(-lambda t) would be float32 "
              f"denormals (load average {os.getloadavg()[0]:.1f})")
        for k in ("guard", "no_guard", "no_guard_flush_to_zero"):
            print(f"{k:>24}: encoder forward and backward {r[k] * 1e3:6.1f} ms ({r[k] / r['guard']:.2f}x the guard's)")
        if args.json:
            Path(args.json).write_text(json.dumps(r, indent=1))
        return 0
    if args.worker:
        result = run(args.variants, args.steps, args.warmup, args.batch, args.threads, args.n, args.seed)
        Path(args.json).write_text(json.dumps(result))
        return 0
    here = Path(__file__).resolve().parents[1]
    trees = {"": here}
    if args.against:
        trees[f"{args.against}:"] = _checkout(args.against)
    samples: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            for tag, tree in trees.items():
                variants = ["baseline"] if tag else args.variants
                procs = []
                for k in range(args.processes):
                    out = os.path.join(tmp, f"{r}_{k}_{len(tag)}.json")
                    env = {**os.environ, "OMP_NUM_THREADS": str(args.threads), "PYTHONPATH": str(tree)}
                    procs.append((subprocess.Popen(_worker_cmd(tree, args, variants, out), env=env, cwd=tree), out))
                for proc, out in procs:
                    if proc.wait() != 0:
                        raise SystemExit(f"bench_train_step: the worker for {tag or 'this tree'} failed")
                    for v, stages in json.loads(Path(out).read_text()).items():
                        samples.setdefault(tag + v, []).append(stages)
    result = {name: {s: statistics.median(x[s] for x in runs) for s in runs[0]} for name, runs in samples.items()}
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1))
    layout = f"{args.processes} process(es) x {args.threads} thread(s), batch {args.batch}"
    print(f"median seconds per step and stage ({layout}, {args.rounds} rounds of {args.steps} steps; "
          f"load average {os.getloadavg()[0]:.1f})")
    print(f"{'variant':>22} " + " ".join(f"{s:>9}" for s in (*STAGES, "total")) + "   speed-up")
    ref = f"{args.against}:baseline" if args.against else args.variants[0]
    for name, r in result.items():
        print(f"{name:>22} " + " ".join(f"{r[s] * 1e3:8.1f}m" for s in (*STAGES, "total"))
              + f"   {result[ref]['total'] / r['total']:.2f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
