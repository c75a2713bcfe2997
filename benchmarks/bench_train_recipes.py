"""Short fixed-step training runs of recipe options, scored on what training never saw.

Every variant trains the ``cpu-fast`` PaNDaS for the same number of steps (one process, one
thread) on a subset of one multi-identity dataset: its first ``K`` identities with at most ``P``
training poses each (validation and test restricted to those identities), optionally with
remeshed sources or scan-like target encodings. Then, in the same run:

* ``test``: RMS/diag of the test poses of the K trained identities (decoded from their own rest
  pose, translation given); ``unseen``: the same on the held-out identities (split
  ``test_identities``, each decoded from its own rest pose); ``unseen/test`` their ratio.
* ``remeshC/reg``: identities 0-2 and the held-out ones, their rest pose and test poses on the
  ``remeshed/faces_C.npz`` meshes (C = 1000 and 3000, resolutions never trained on): decoded on the
  remeshed source, against the remeshed truth, divided by the same poses at the training resolution.
* ``scan/reg``: the same identities' data_synth scans (other density, noise, holes), aligned with
  the rigid map stored with them, encoded on their own mesh and decoded on the registered source,
  against the registered pose; divided by the registered target's error. ``scan_raw`` is the
  misaligned scan as stored.

Ratios are within one variant; compare variants at the same steps (the machine's load does not
change them, only the seconds). ``--continue-to T1 T2 ...`` then resumes each variant's checkpoint
to T1, T2, ... steps in all (a resumed run with the longer cosine schedule: a warm restart, so
longer training stays in chunks of a few minutes) and scores every chunk. Make the dataset with, e.g.::

    python -m data_synth make --family hand --n 1600 --seed 0 --identities 16 --holdout-identities 3 \\
        --holdout-poses 12 --scans 2 --remeshed-faces 1000 1250 2500 3000 --out runs/h16

Usage::

    python benchmarks/bench_train_recipes.py --data runs/h16 --out runs/recipes [--steps 600]
        [--variants k1 k4 k16 k16_remeshed k16_augment] [--continue-to 1200 1800] [--json OUT.json]

Checkpoints go to ``--out`` (a variant whose checkpoint is there is only scored again).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
import torch

from pandas_nb.checkpoint import load_checkpoint
from pandas_nb.config import PaNDaSConfig, TrainConfig
from pandas_nb.dataset import load_dataset
from pandas_nb.evaluate import evaluate_reconstruction
from pandas_nb.metrics import rms_over_diag
from pandas_nb.train import train

#: name -> (identities K, poses per identity P, TrainConfig overrides)
VARIANTS = {
    "k1": (1, 80, {}),
    "k4": (4, 80, {}),
    "k8": (8, 80, {}),
    "k16": (16, 80, {}),
    "k16_remeshed": (16, 80, {"remeshed_sources": [1250, 2500], "remeshed_poses": 16}),
    "k16_augment": (16, 80, {"augment_faces": [1250, 2500], "augment_poses": 16, "augment_fraction": 0.5}),
    "k16_augment32": (16, 80, {"augment_faces": [1250, 2500], "augment_poses": 32, "augment_fraction": 0.5}),
    "k16_augment32_all": (16, 80, {"augment_faces": [1250, 2500], "augment_poses": 32, "augment_fraction": 1.0}),
}


def _subset(ds, K, P):
    """Restrict the splits in place to the first K identities, at most P training poses each."""
    ii, sp = ds.identity_index, ds.meta["splits"]
    keep = []
    for k in range(K):
        keep += [i for i in sp["train"] if ii[i] == k][: P + 1]  # the rest pose and P poses
    sp["train"] = sorted(keep)
    for name in ("val", "test"):
        sp[name] = [i for i in sp[name] if ii[i] < K]


@torch.no_grad()
def _decode(model, S, T, centroid):
    z = model.shape_code(T) - model.shape_code(S)
    return model.decode(S, z, centroids=torch.as_tensor(centroid[None]))[0].numpy()


def score(model, ds, K: int, per_identity: int = 4) -> dict:
    """The measures of the module docstring for ``model``, trained on the first ``K`` identities of
    ``ds`` (the full dataset)."""
    sources = set(ds.sources.tolist())
    trained = [i for i in ds.split("test") if ds.identity_index[i] < K]
    out = {"test": evaluate_reconstruction(model, ds, trained)["rms_over_diag_mean"]}
    unseen = [i for i in ds.split("test_identities") if i not in sources]
    if unseen:
        out["unseen"] = evaluate_reconstruction(model, ds, unseen)["rms_over_diag_mean"]
        out["unseen/test"] = out["unseen"] / out["test"]
    idents = [0, 1, 2] + list(ds.holdout_identities)
    for c in (1000, 3000):
        if c not in ds.remeshed:
            continue
        R = ds.remeshed[c]
        er, eg = [], []
        for k in idents:
            rows = np.flatnonzero(R.identity_index == k)
            rest = [r for r in rows if R.source_row[r] == r][0]
            S, Sg = model.prepare(R.V[rest], R.F), model.prepare(ds.V[R.pose_index[rest]], ds.F)
            for r in [r for r in rows if r != rest][:per_identity]:
                er.append(rms_over_diag(_decode(model, S, model.prepare(R.V[r], R.F), R.V[r].mean(0)), R.V[r]))
                Tg = ds.V[R.pose_index[r]]
                eg.append(rms_over_diag(_decode(model, Sg, model.prepare(Tg, ds.F), Tg.mean(0)), Tg))
        out[f"remesh{c}"], out[f"remesh{c}/reg"] = float(np.mean(er)), float(np.mean(er) / np.mean(eg))
    es, eraw, eg = [], [], []
    for k in idents:
        S = model.prepare(ds.V[ds.sources[k]], ds.F)
        for sc in ds.scans_of(k)[:per_identity]:
            T = ds.V[sc.pose_index]
            es.append(rms_over_diag(_decode(model, S, model.prepare(sc.aligned(), sc.F), T.mean(0)), T))
            eraw.append(rms_over_diag(_decode(model, S, model.prepare(sc.V, sc.F), T.mean(0)), T))
            eg.append(rms_over_diag(_decode(model, S, model.prepare(T, ds.F), T.mean(0)), T))
    if es:
        out.update(scan=float(np.mean(es)), scan_raw=float(np.mean(eraw)), scan_registered=float(np.mean(eg)),
                   **{"scan/reg": float(np.mean(es) / np.mean(eg))})
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", required=True)
    p.add_argument("--out", required=True, help="folder for the variants' checkpoints")
    p.add_argument("--steps", type=int, default=600)
    p.add_argument("--batch-size", type=int, default=4)
    p.add_argument("--lr", type=float, default=3e-3)
    p.add_argument("--variants", nargs="+", default=["k1", "k4", "k16", "k16_remeshed", "k16_augment"],
                   choices=sorted(VARIANTS))
    p.add_argument("--continue-to", type=int, nargs="*", default=[], metavar="T",
                   help="resume each variant to these total step counts, scoring each")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    Path(args.out).mkdir(parents=True, exist_ok=True)
    rows = []
    for name in args.variants:
        K, P, extra = VARIANTS[name]
        previous = None
        for total in [args.steps] + list(args.continue_to):
            ckpt = Path(args.out) / (f"{name}-{args.steps}.pt" if previous is None else f"{name}-{args.steps}-to{total}.pt")
            row = {"variant": name if previous is None else f"{name} to {total}", "K": K, "P": P, "steps": total}
            if not ckpt.exists():
                ds = load_dataset(args.data)
                _subset(ds, K, P)
                tc = TrainConfig(steps=total, batch_size=args.batch_size, lr=args.lr, val_every=10**9, seed=0, **extra)
                t0 = time.perf_counter()
                train(ds, ckpt, None if previous else PaNDaSConfig.preset("cpu-fast"), tc, progress=False,
                      resume=previous)
                row.update(wall_s=round(time.perf_counter() - t0, 1), load=round(os.getloadavg()[0], 1))
            row.update(score(load_checkpoint(ckpt), load_dataset(args.data), K))
            rows.append(row)
            previous = ckpt
            print(json.dumps({k: round(v, 4) if isinstance(v, float) else v for k, v in row.items()}), flush=True)
    keys = ["variant", "test", "unseen", "unseen/test", "remesh1000/reg", "remesh3000/reg", "scan/reg", "scan_raw"]
    print("\n" + " | ".join(keys))
    for r in rows:
        print(" | ".join(f"{r[k]:.4f}" if isinstance(r.get(k), float) else str(r.get(k, "-")) for k in keys))
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
