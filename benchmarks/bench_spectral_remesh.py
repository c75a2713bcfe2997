"""How far the code moves under remeshing, per aggregator and spectral descriptor (issue 13).

Run from the repository root::

    python benchmarks/bench_spectral_remesh.py [--seeds 3] [--train-data DIR --train-steps 300]

The measure is the one of ``tests/test_spectral.py``: the norm of the code change caused by
remeshing one pose, divided by the code change between two poses. Two settings:

* *random models* (``cpu-fast`` preset, seeds 0..S-1, float64): the bent finger of
  ``tests/conftest.py`` at icosphere level 2 against level 3 and a midpoint subdivision, and at
  level 3 against level 4 and its subdivision;
* *briefly trained models* (with ``--train-data``, a data_synth hand folder): every configuration
  trained for ``--train-steps`` steps (batch 4, seed 0, one thread), then the first eight test poses
  at the dataset's resolution against the same poses meshed with 3000 and 820 faces
  (``make_template("hand", faces=K).pose(params)``; 820 is the fewest the hand can be meshed with),
  divided by the mean code distance between the eight poses; also the reconstruction error of the
  remeshed poses as targets (RMS over the diagonal, translation removed).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import igl
import numpy as np
import torch

from pandas_nb.config import PaNDaSConfig, TrainConfig
from pandas_nb.mesh import bounding_box_diagonal
from pandas_nb.metrics import rms_over_diag
from pandas_nb.nn.model import PaNDaS
from pandas_nb.operators import icosphere


def finger(level):
    """The finger of ``tests/conftest.py``: an icosphere stretched to semi-axes (1.5, 0.4, 0.3)."""
    V, F = icosphere(level)
    return V * np.array([1.5, 0.4, 0.3]), F


def bend(V, angle_z, angle_y):
    """``tests/conftest.py``'s bend: x > 0 turned about z then y, the angle growing smoothly to the tip."""
    w = np.clip(V[:, 0] / 1.5, 0.0, 1.0)
    w = w * w * (3 - 2 * w)
    out = V.copy()
    c, s = np.cos(angle_z * w), np.sin(angle_z * w)
    out[:, 0], out[:, 1] = V[:, 0] * c - V[:, 1] * s, V[:, 0] * s + V[:, 1] * c
    c, s = np.cos(angle_y * w), np.sin(angle_y * w)
    out[:, 0], out[:, 2] = out[:, 0] * c + out[:, 2] * s, -out[:, 0] * s + out[:, 2] * c
    return out


CONFIGS = {
    "mean": dict(aggregator="mean"),
    "max": dict(aggregator="max"),
    "signed": dict(spectral_descriptor="signed"),
    "magnitude": dict(spectral_descriptor="magnitude"),
    "gram": dict(spectral_descriptor="gram"),
    "gram_rms": dict(spectral_descriptor="gram", spectral_scaling="rms"),
    "bands": dict(spectral_descriptor="bands", n_spectral=32),
    "bands_rms": dict(spectral_descriptor="bands", n_spectral=32, spectral_scaling="rms"),
    "bands16_rms": dict(spectral_descriptor="bands", spectral_scaling="rms"),
    "bands_rms_16b": dict(spectral_descriptor="bands", n_spectral=32, spectral_bands=16, spectral_scaling="rms"),
    "bands_rms_32b": dict(spectral_descriptor="bands", n_spectral=32, spectral_bands=32, spectral_scaling="rms"),
}


def finger_ratios(config, seed):
    """(level 2 -> 3, level 2 subdivided, level 3 -> 4, level 3 subdivided) ratios of a random model."""
    torch.manual_seed(seed)
    model = PaNDaS(PaNDaSConfig.preset("cpu-fast", **config)).double()
    meshes = {}
    for level in (2, 3, 4):
        V, F = finger(level)
        meshes["A", level] = (bend(V, 0.6, 0.0), F)
        meshes["B", level] = (bend(V, -0.6, 0.3), F)
    for level in (2, 3):
        meshes["sub", level] = igl.upsample(*meshes["A", level])
    with torch.no_grad():
        z = {k: model.shape_code(model.prepare(*m)) for k, m in meshes.items()}

    def r(a, base):
        return float((z[a] - z["A", base]).norm() / (z["B", base] - z["A", base]).norm())

    return [r(("A", 3), 2), r(("sub", 2), 2), r(("A", 4), 3), r(("sub", 3), 3)]


def trained_ratios(config, data, steps):
    import data_synth
    from pandas_nb.dataset import load_dataset
    from pandas_nb.train import train

    ds = load_dataset(data)
    test = ds.split("test")[:8]
    meshes = {len(ds.F): [(ds.V[i], ds.F) for i in test]}
    truths = ds.V[test]
    for faces in (3000, 820):
        T = data_synth.make_template(ds.family, faces=faces)
        meshes[faces] = [(T.pose(p), np.array(T.F)) for p in ds.params[test]]
    cfg = PaNDaSConfig.preset("cpu-fast", **config)

    def measure(model):
        model.eval()
        with torch.no_grad():
            ctx_S = model.prepare(ds.source, ds.F)
            zS, u = model.shape_code(ctx_S), model.local_features(ctx_S)
            Z = {k: torch.stack([model.shape_code(model.prepare(V, F)) for V, F in ms]) for k, ms in meshes.items()}
            D = torch.cdist(Z[len(ds.F)], Z[len(ds.F)])
            pose = float(D[~torch.eye(len(test), dtype=torch.bool)].mean())
            out = {}
            for k in meshes:
                if k != len(ds.F):
                    out[f"ratio_{k}"] = float((Z[k] - Z[len(ds.F)]).norm(dim=1).mean()) / pose
                X = model.decode_batch(ctx_S, Z[k] - zS, u=u)[0].numpy()
                out[f"rms_{k}"] = float(np.mean([rms_over_diag(x, t, align="centroid") for x, t in zip(X, truths)]))
        return out

    torch.manual_seed(0)
    init = measure(PaNDaS(dataclasses.replace(cfg, coord_scale=float(bounding_box_diagonal(ds.source)))))
    t0 = time.perf_counter()
    res = train(ds, None, cfg, TrainConfig(steps=steps, batch_size=4, lr=3e-3, val_every=10**8, seed=0),
                progress=False)
    return {"init": init, "trained": measure(res.model), "steps": steps, "seconds": time.perf_counter() - t0}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--configs", nargs="*", default=list(CONFIGS), choices=list(CONFIGS))
    ap.add_argument("--train-data", default=None, help="data_synth hand folder for the trained models")
    ap.add_argument("--train-steps", type=int, default=300)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    torch.set_num_threads(1)
    out = {}
    print("random cpu-fast models, finger: ratio per seed (L2->3 | L2 subdivided | L3->4 | L3 subdivided)")
    for name in args.configs:
        rows = np.array([finger_ratios(CONFIGS[name], s) for s in range(args.seeds)])
        out[name] = {"random_finger": rows.tolist()}
        cols = " | ".join(f"{rows[:, c].min():.3f}-{rows[:, c].max():.3f}" for c in range(4))
        print(f"  {name:12s} {cols}", flush=True)
    if args.train_data:
        print(f"trained {args.train_steps} steps on {args.train_data}: ratio 3000 / 820 faces (init -> trained), "
              "reconstruction RMS/diag at the dataset's resolution, 3000, 820")
        for name in args.configs:
            r = trained_ratios(CONFIGS[name], args.train_data, args.train_steps)
            out[name]["trained_hand"] = r
            i, t = r["init"], r["trained"]
            rms = " ".join(f"{100 * v:.2f}%" for k, v in t.items() if k.startswith("rms"))
            print(f"  {name:12s} {i['ratio_3000']:.3f} / {i['ratio_820']:.3f} -> {t['ratio_3000']:.3f} / "
                  f"{t['ratio_820']:.3f}   {rms}   ({r['seconds']:.0f} s)", flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
