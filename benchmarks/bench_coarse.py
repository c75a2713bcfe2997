"""Why large meshes train coarse: the cost of a training step and of the operators against the face
count, on the ICT face decimated to several resolutions, with the hand (the shipped ``hand``
recipe's mesh) as the reference measured in the same run; and what the decimation loses.

Run from the repository root: ``OMP_NUM_THREADS=1 python benchmarks/bench_coarse.py [--steps 6]``.

Times are CPU seconds of this process (``time.process_time``, one thread), the median over the
steps after one warm-up step, so that a busy machine inflates them less than wall time. A training
step is the ``cpu-fast`` preset, ``batch`` targets of one source, forward and backward, as
:func:`pandas_nb.train.train` runs it. ``prepare`` is :meth:`PaNDaS.prepare` of one mesh without
the disk cache (eigenbasis and DiffusionNet operators). The last columns give the ratios to the
hand, whose recipe measured 5.18 steps/s with two processes on two cores
(``docs/metrics.json``); ``expected steps/s`` scales that number by the ratio.

The second table takes ``--poses`` random poses of the ICT dataset's kind (``data_synth.ict``,
seed 1) and reports, per coarse face count, the RMS/diag error of a pose whose displacement is
carried to the coarse mesh and back (``V + up (down X - V_c)``), and of the pose rebuilt on the
fine mesh from its exact coarse Jacobians, each fine face taking its coarse face's
(:class:`pandas_nb.poisson.PoissonSolver`, vertex means given): the floors of the two ways back to
the full mesh that do not involve the network. ``neutral`` is the error of the neutral face.
"""

import argparse
import time

import numpy as np
import torch

import data_synth
from data_synth.ict import blendshape_pose, sample_blendshape_weights
from pandas_nb.config import PaNDaSConfig
from pandas_nb.data import load_ict_face
from pandas_nb.losses import pandas_loss
from pandas_nb.mesh import bounding_box_diagonal
from pandas_nb.metrics import rms_over_diag
from pandas_nb.nn.model import PaNDaS
from pandas_nb.poisson import PoissonSolver
from pandas_nb.resolution import coarse_map

HAND_STEPS_PER_SECOND = 5.18


def step_seconds(V0, F, poses, steps: int, batch: int) -> tuple[float, float]:
    """(median CPU seconds of a training step, CPU seconds of one prepare)."""
    cfg = PaNDaSConfig.preset("cpu-fast", coord_scale=float(bounding_box_diagonal(V0)))
    torch.manual_seed(0)
    model = PaNDaS(cfg)
    t = time.process_time()
    ctx_S = model.prepare(V0, F, cache_dir=False)
    t_prepare = time.process_time() - t
    ctxs = [model.prepare(X, F, cache_dir=False) for X in poses]
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3)
    times = []
    for k in range(steps + 1):
        batch_ctx = [ctxs[(k + b) % len(ctxs)] for b in range(batch)]
        targets = torch.stack([c.verts for c in batch_ctx])
        t = time.process_time()
        X, J = model.reconstruct(ctx_S, batch_ctx, ctx_S.component_centroids(targets))
        loss, _ = pandas_loss(X, targets, J, ctx_S.edges, torch.stack([c.face_normals for c in batch_ctx]),
                              cfg.loss.lambda_n, cfg.arch.coord_scale, 0.0, None, ctx_S.face_normals)
        opt.zero_grad()
        loss.backward()
        opt.step()
        times.append(time.process_time() - t)
    return float(np.median(times[1:])), t_prepare


def decimation_loss(face, faces, n_poses: int) -> None:
    W = sample_blendshape_weights(face, n_poses, np.random.default_rng(1))
    poses = [blendshape_pose(face, w) for w in W]
    V, F = face.neutral, face.faces
    fine = PoissonSolver(V, F)
    neutral = np.mean([rms_over_diag(V - V.mean(0) + X.mean(0), X) for X in poses])
    print(f"\n{n_poses} poses, neutral face {neutral:.3%} RMS/diag")
    print("| coarse faces | carried down and up | coarse Jacobians on the fine faces |")
    print("|---|---|---|")
    for m in sorted(faces):
        R = coarse_map(V, F, m)
        coarse = PoissonSolver(R.V_c, R.F_c)
        disp, jac = [], []
        for X in poses:
            Xc = R.to_coarse(X)
            disp.append(rms_over_diag(V + R.to_fine(Xc - R.V_c), X))
            J = R.faces_to_fine(coarse.jacobians(Xc))
            jac.append(rms_over_diag(fine.solve(J, centroids=fine.component_centroids(X)), X))
        print(f"| {R.n_faces_coarse} | {np.mean(disp):.3%} | {np.mean(jac):.3%} |")


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--steps", type=int, default=6)
    p.add_argument("--batch", type=int, default=4)
    p.add_argument("--faces", type=int, nargs="+", default=[2000, 4000, 6000])
    p.add_argument("--poses", type=int, default=59, help="poses of the second table")
    args = p.parse_args()
    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    hand = data_synth.make_template("hand")
    params = data_synth.sample_poses(hand, args.batch + 1, rng)
    hand_poses = [hand.pose(q) for q in params]
    ref, ref_prep = step_seconds(hand.V, hand.F, hand_poses, args.steps, args.batch)
    rows = [("hand", len(hand.F), ref, ref_prep)]
    face = load_ict_face()
    poses = [face.neutral + sum(rng.uniform(0.1, 1) * face.deltas[k] for k in rng.choice(len(face.names), 4, replace=False))
             for _ in range(args.batch + 1)]
    for m in sorted(args.faces):
        R = coarse_map(face.neutral, face.faces, m)
        s, pr = step_seconds(R.V_c, R.F_c, [R.to_coarse(X) for X in poses], args.steps, args.batch)
        rows.append((f"ict_face -> {m}", len(R.F_c), s, pr))
    s, pr = step_seconds(face.neutral, face.faces, poses, args.steps, args.batch)
    rows.append(("ict_face (full)", len(face.faces), s, pr))
    print("| mesh | faces | step (CPU s) | prepare (CPU s) | step / hand | expected steps/s (2 processes) |")
    print("|---|---|---|---|---|---|")
    for name, m, s, pr in rows:
        print(f"| {name} | {m} | {s:.3f} | {pr:.2f} | {s / ref:.2f} | {HAND_STEPS_PER_SECOND * ref / s:.2f} |")
    decimation_loss(face, sorted(set(args.faces) | {3000}), args.poses)


if __name__ == "__main__":
    main()
