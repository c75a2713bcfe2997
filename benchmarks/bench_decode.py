"""Decode one interpolation frame (generator + Poisson solve) vs. 10 iterations of libigl ARAP.

Both run on the same ~5k-face mesh in the same process, interleaved, and the medians are
compared. Precomputation is excluded from both timed loops and reported separately:

* PaNDaS: ``Interpolator(model, S, T)`` (local features u, code z, h(u, 0)) and the Poisson
  factorisation (built by a first, untimed frame). A timed frame is ``Interpolator.frame(t, mask)``:
  one generator pass and one Poisson solve, returned as numpy.
* ARAP: ``igl.arap_precomputation`` (untimed); a timed solve is ``igl.arap_solve`` with
  ``max_iter = 10`` from the rest pose, with handles taken from the target.

Rows: a frame under a mask (a soft geodesic ball, or dataset parts with ``--mask-parts``; the
generator runs on the faces where it is non-zero), a frame with the full mask (every face), and
the same full frame through ``model.decode_batch`` (``Interpolator(fast=False)``: two generator
passes and the autograd-ready torch solve).

Usage (from the repository root)::

    python benchmarks/bench_decode.py [--preset cpu-fast] [--ckpt CKPT]
        [--mesh MESH.obj | --data DIR [--mask-parts index]] [--repeats 30] [--threads 1]
        [--device cpu] [--json OUT.json]

Without ``--mesh`` or ``--data`` the source is a level-4 icosphere (2562 vertices, 5120 faces)
and the target a smooth non-rigid bend of it; ``--data DIR`` takes the source and a pose of a
dataset (e.g. ``python -m data_synth make --family body ...``). Without ``--ckpt`` the model is
a randomly initialised PaNDaS of ``--preset`` (the arithmetic per frame is that of a trained
model of the same size).
"""

from __future__ import annotations

import argparse
import json
import time

import igl
import numpy as np
import torch

from pandas_nb.interpolate import Interpolator
from pandas_nb.masks import geodesic_ball_mask
from pandas_nb.operators import icosphere


def _target(V: np.ndarray) -> np.ndarray:
    c = V - V.mean(0)
    s = np.linalg.norm(c.max(0) - c.min(0))
    y = c[:, 1] / s
    bend = np.stack([0.3 * s * y**2, np.zeros_like(y), 0.1 * s * np.sin(3 * y)], axis=1)
    return V * np.array([1.1, 1.0, 0.9]) + bend


def _source_and_target(args):
    """(V, F, V_target, description, mask or None)."""
    if args.data:
        from pandas_nb.dataset import load_dataset
        from pandas_nb.masks import mask_from_parts

        ds = load_dataset(args.data)
        others = [i for i in range(len(ds.V)) if i != ds.source_index]
        mask = None
        if args.mask_parts:
            if ds.labels is None:
                raise ValueError(f"--mask-parts: dataset {args.data} has no part labels")
            parts = [p for p in ds.part_names if any(p.startswith(q) for q in args.mask_parts.split(","))]
            mask = mask_from_parts(ds.F, ds.labels, parts, part_names=ds.part_names)
        return ds.source, ds.F, ds.V[others[0]], f"dataset {args.data} (source and pose {others[0]})", mask
    if args.mesh:
        from pandas_nb.mesh import load_mesh

        V, F = load_mesh(args.mesh)
        return V, F, _target(V), f"{args.mesh} (target: a smooth bend of it)", None
    V, F = icosphere(4)
    return V, F, _target(V), "icosphere level 4 (target: a smooth bend of it)", None


def _median_ms(samples: list[float]) -> float:
    return 1e3 * float(np.median(samples))


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="cpu-fast", help="PaNDaSConfig preset of the random model")
    p.add_argument("--ckpt", default=None, help="use this checkpoint (path or shipped name) instead")
    p.add_argument("--mesh", default=None, help="source mesh file (default: icosphere level 4)")
    p.add_argument("--data", default=None, help="dataset folder (python -m data_synth make ...): its source and first pose")
    p.add_argument("--mask-parts", default=None,
                   help="with --data: mask = the parts whose names start with these (comma-separated), "
                        "instead of a geodesic ball")
    p.add_argument("--repeats", type=int, default=30)
    p.add_argument("--threads", type=int, default=1, help="torch threads (libigl ARAP is single-threaded)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--json", default=None, help="also write the numbers to this file")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)

    V, F, VT, mesh_name, mask = _source_and_target(args)
    if args.ckpt:
        from pandas_nb.checkpoint import load_checkpoint

        model = load_checkpoint(args.ckpt)
        model_name = f"checkpoint {args.ckpt}"
    else:
        from pandas_nb.config import PaNDaSConfig
        from pandas_nb.nn.model import PaNDaS

        torch.manual_seed(0)
        model = PaNDaS(PaNDaSConfig.preset(args.preset))
        with torch.no_grad():
            model.h.out.weight.normal_(0.0, 0.1)
        model_name = f"random PaNDaS, preset {args.preset}"
    model = model.to(args.device).eval()
    diag = float(np.linalg.norm(V.max(0) - V.min(0)))
    if mask is None:
        mask = geodesic_ball_mask(V, F, 0, radius=0.3 * diag, falloff=0.1 * diag)
        mask_name = "soft geodesic ball"
    else:
        mask_name = f"parts {args.mask_parts}*"

    # ---- precomputation (untimed loops; reported)
    t0 = time.perf_counter()
    ctx_S = model.prepare(V, F, cache_dir=False)
    ctx_T = model.prepare(VT, F, cache_dir=False)
    t1 = time.perf_counter()
    interp = Interpolator(model, ctx_S, ctx_T, mask=mask)
    t2 = time.perf_counter()
    interp.frame(0.5)  # builds the Poisson factorisation
    t3 = time.perf_counter()
    reference = Interpolator(model, ctx_S, ctx_T, mask=mask, fast=False)  # model.decode_batch path

    b = np.unique(np.concatenate([np.argsort(V[:, 1])[:20], np.argsort(-V[:, 1])[:20]])).astype(np.int64)
    bc = VT[b]
    data = igl.ARAPData()
    data.max_iter = 10
    t4 = time.perf_counter()
    igl.arap_precomputation(V, F, 3, b, data)
    t5 = time.perf_counter()

    def sync():
        if args.device.startswith("cuda"):
            torch.cuda.synchronize()

    # warm-up
    for _ in range(3):
        interp.frame(0.7)
        interp.frame(0.7, mask=np.ones(len(F)))
        reference.frame(0.7, mask=np.ones(len(F)))
        igl.arap_solve(bc, data, V.copy())

    dec_mask, dec_full, dec_ref, arap = [], [], [], []
    ts = np.linspace(0.05, 1.0, args.repeats)
    for t in ts:  # interleaved so that machine noise hits all three alike
        sync()
        s = time.perf_counter()
        interp.frame(float(t))
        sync()
        dec_mask.append(time.perf_counter() - s)
        s = time.perf_counter()
        interp.frame(float(t), mask=None if interp.mask is None else np.ones(len(F)))
        sync()
        dec_full.append(time.perf_counter() - s)
        s = time.perf_counter()
        reference.frame(float(t), mask=np.ones(len(F)))
        sync()
        dec_ref.append(time.perf_counter() - s)
        U0 = V.copy()
        s = time.perf_counter()
        U = igl.arap_solve(bc, data, U0)
        arap.append(time.perf_counter() - s)
    assert np.all(np.isfinite(U))

    res = {
        "mesh": mesh_name, "n_vertices": int(len(V)), "n_faces": int(len(F)), "model": model_name,
        "device": args.device, "torch_threads": args.threads, "repeats": args.repeats,
        "decode_masked_frame_ms": _median_ms(dec_mask),
        "decode_full_mask_frame_ms": _median_ms(dec_full),
        "decode_full_mask_model_decode_ms": _median_ms(dec_ref),
        "mask": mask_name, "mask_mean": float(mask.mean()), "mask_nonzero_faces": int((mask > 0).sum()),
        "arap_10_iterations_ms": _median_ms(arap),
        "precompute_prepare_S_and_T_ms": 1e3 * (t1 - t0),
        "precompute_u_and_z_ms": 1e3 * (t2 - t1),
        "precompute_poisson_factor_first_frame_ms": 1e3 * (t3 - t2),
        "precompute_arap_ms": 1e3 * (t5 - t4),
    }
    res["ratio_masked_decode_to_arap"] = res["decode_masked_frame_ms"] / res["arap_10_iterations_ms"]
    res["ratio_full_decode_to_arap"] = res["decode_full_mask_frame_ms"] / res["arap_10_iterations_ms"]

    print(f"mesh: {mesh_name}, {len(V)} vertices, {len(F)} faces; model: {model_name}; "
          f"device {args.device}, torch threads {args.threads}; medians of {args.repeats}")
    print(f"mask: {mask_name}, non-zero on {res['mask_nonzero_faces']} of {len(F)} faces "
          f"(mean value {res['mask_mean']:.2f})")
    print(f"{'step':<48}{'median ms':>12}")
    print(f"{'PaNDaS frame, mask (generator + solve)':<48}{res['decode_masked_frame_ms']:>12.2f}")
    print(f"{'PaNDaS frame, full mask (generator + solve)':<48}{res['decode_full_mask_frame_ms']:>12.2f}")
    print(f"{'  same, through model.decode_batch (fast=False)':<48}{res['decode_full_mask_model_decode_ms']:>12.2f}")
    print(f"{'libigl ARAP, 10 iterations':<48}{res['arap_10_iterations_ms']:>12.2f}")
    print(f"{'ratio PaNDaS frame (mask) / ARAP':<48}{res['ratio_masked_decode_to_arap']:>12.3f}")
    print(f"{'ratio PaNDaS frame (full mask) / ARAP':<48}{res['ratio_full_decode_to_arap']:>12.3f}")
    print("precomputation (once, not in the loops above):")
    for k in ("precompute_prepare_S_and_T_ms", "precompute_u_and_z_ms",
              "precompute_poisson_factor_first_frame_ms", "precompute_arap_ms"):
        print(f"  {k[len('precompute_'):]:<46}{res[k]:>12.1f}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(res, fh, indent=2)
    return res


if __name__ == "__main__":
    main()
