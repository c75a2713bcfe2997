"""Generalisation of a checkpoint, as the goals table of issue 13 measures it.

Run from the repository root::

    python benchmarks/bench_generalization.py --ckpt hand --data DIR [--json OUT] [--poses 20]

``DIR`` is a data_synth dataset folder (the one the checkpoint was trained on, for the "training
identities" row). Every error is the RMS vertex error over the bounding-box diagonal of the
registered ground truth, after removing the difference of the vertex means (translation is not
what these rows measure), averaged over the poses of the row. Rows:

* ``identities``: test poses of the training identities against poses of identities the model
  never saw, each decoded on its own rest pose: the poses of the split ``test_identities`` (not
  their rest poses, which decode onto themselves exactly) when the dataset has one, otherwise three identities drawn with ``data_synth.sample_identity`` (seed 0) and posed
  with the first test poses' parameters (``data_synth.with_identity``, same connectivity);
* ``remesh``: the same test poses with a source meshed at about 1000 and 3000 faces (the
  dataset's ``remeshed`` variants when it has them, otherwise ``data_synth.make_template(faces=)``),
  decoded on that source, against the training resolution;
* ``scan``: the dataset's scans (other density, noise, holes) as targets: in the dataset frame
  (``Scan.aligned()``, not aligned again), as data_synth leaves them (rotated up to 20 degrees)
  with and without :func:`pandas_nb.interpolate.align_target`, against the registered target of
  the same pose;
* ``raw``: the scans in the dataset frame made non-manifold (flipped duplicate faces, fins, two
  components along a seam) and as bare point clouds, encoded through the robust Laplacian:
  Chamfer and Hausdorff distance (over the diagonal) of the result to the clean scan's result,
  and the error against the truth;
* ``pose_to_pose``: between the farthest poses of consecutive motions of the family (fist to
  pinch, pinch to point, ... and the last back to the first; the ground truth is the pose with the
  parameters interpolated linearly, data_synth's "natural interpolation"): the old command-line
  path (A as the source), the codes of A and B interpolated and decoded on the rest pose
  (``Interpolator(start=A)``), and linear blending; error averaged over the frames at t = 1/4,
  1/2, 3/4; and ``pose_to_pose_within``, the same between the poses at 2/8 and 6/8 of each motion
  (smaller changes; a motion whose two poses coincide is left out).

* ``cli_new_seed``: ``--cli-poses`` poses of a data_synth dataset with another seed (``--cli-seed``,
  the default identity), each reconstructed through the command line as a user would
  (``python -m pandas_nb interpolate --ckpt CKPT --source rest.obj --target pose.obj --frames 2``;
  the frame at t = 1 against the pose).

It prints a table and writes ``{"ckpt", "data", "results": [{"method", "experiment", "metric",
"value", ...}], "goals": {...}}`` with ``--json`` (records in the format of ``evaluate --json``).
Timings are not measured here.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch

import data_synth
from pandas_nb.checkpoint import load_checkpoint
from pandas_nb.dataset import load_dataset
from pandas_nb.interpolate import Interpolator, target_context
from pandas_nb.mesh import bounding_box_diagonal
from pandas_nb.metrics import chamfer, hausdorff, rms_over_diag


class Runner:
    """The model and the results so far."""

    def __init__(self, model):
        self.model = model
        self.records: list[dict] = []

    def record(self, experiment, method, metric, value, **extra):
        self.records.append({"method": method, "experiment": experiment, "metric": metric, "value": float(value), **extra})

    def reconstruct(self, source, target, align=False):
        """Vertices (n, 3) of ``target`` decoded on ``source`` (both (V, F)) and the alignment applied."""
        with torch.no_grad():
            ctx_S = self.model.prepare(*source)
            ctx_T, fit = target_context(self.model, ctx_S, target, align=align)
            z = self.model.shape_code(ctx_T) - self.model.shape_code(ctx_S)
            X = self.model.decode(ctx_S, z)[0].numpy()
        return X, fit

    def errors(self, source, targets, truths, align=False):
        return [rms_over_diag(self.reconstruct(source, T, align)[0], X, align="centroid") for T, X in zip(targets, truths)]


def _template(ds):
    gen = ds.meta.get("generator", {})
    return data_synth.make_template(ds.family, faces=gen.get("faces"), identity=gen.get("identity"))


def identities(run, ds, n_poses):
    test = ds.split("test")[:n_poses]
    # each test pose decoded on its own identity's rest pose
    train_err = [run.errors((ds.V[ds.source_of[i]], ds.F), [(ds.V[i], ds.F)], ds.V[[i]])[0] for i in test]
    run.record("reconstruction", "pandas", "rms_over_diag", np.mean(train_err), split="test", n=len(test))
    if "test_identities" in ds.meta["splits"]:
        # the held-out identities' poses, not their rest poses: a rest pose decodes onto itself
        # with no error, and would only pull the mean down
        rest = {int(s) for s in ds.sources}
        idx = [int(i) for i in ds.split("test_identities") if int(i) not in rest][:n_poses]
        new_err = [run.errors((ds.V[ds.source_of[i]], ds.F), [(ds.V[i], ds.F)], ds.V[[i]])[0] for i in idx]
        origin = "dataset split test_identities"
    else:
        T = _template(ds)
        rng = np.random.default_rng(0)
        new_err = []
        for k, i in enumerate(test[: max(3, n_poses // 3 * 3)]):
            if k % max(1, n_poses // 3) == 0:
                U = data_synth.with_identity(T, data_synth.sample_identity(ds.family, rng))
            X = U.pose(ds.params[i])
            new_err += run.errors((np.array(U.V), ds.F), [(X, ds.F)], [X])
        origin = "three data_synth identities (sample_identity, seed 0) posed with the test parameters"
    run.record("reconstruction", "pandas", "rms_over_diag", np.mean(new_err), split="unseen_identities",
               n=len(new_err), origin=origin)
    return np.mean(train_err), np.mean(new_err), origin


def remesh(run, ds, n_poses, base):
    test = ds.split("test")[:n_poses]
    out = {}
    available = getattr(ds, "remeshed", {}) or {}
    for faces in (1000, 3000):
        if faces in available:
            # every remeshed test pose among the first ones, decoded on its own identity's remeshed rest pose
            R = available[faces]
            wanted = {int(i) for i in test}
            rows = [r for r in range(len(R.pose_index)) if int(R.pose_index[r]) in wanted]
            F = R.F
            err = []
            for src_row in sorted({int(R.source_row[r]) for r in rows}):
                mine = [r for r in rows if int(R.source_row[r]) == src_row]
                err += run.errors((R.V[src_row], F), [(R.V[r], F) for r in mine], R.V[mine])
        else:
            T = data_synth.make_template(ds.family, faces=faces, identity=ds.meta.get("generator", {}).get("identity"))
            src, F = np.array(T.V), np.array(T.F)
            truths = T.pose(ds.params[test])
            err = run.errors((src, F), [(X, F) for X in truths], truths)
        out[faces] = (np.mean(err), len(F))
        run.record("remesh_source", "pandas", "rms_over_diag", np.mean(err), faces=int(len(F)), n=len(err))
        run.record("remesh_source", "pandas", "ratio_to_training_resolution", np.mean(err) / base, faces=int(len(F)))
    return out


def scans(run, ds):
    rows = {k: [] for k in ("registered", "scan_in_dataset_frame", "scan_misaligned_aligned", "scan_misaligned_as_is",
                            "non_manifold", "point_cloud")}
    raw = {"non_manifold": {"chamfer": [], "hausdorff": []}, "point_cloud": {"chamfer": [], "hausdorff": []}}
    angles = []
    for sc in ds.scans:
        truth = ds.V[sc.pose_index]
        src = (ds.V[ds.source_of[sc.pose_index]], ds.F)  # the pose's own identity
        diag = bounding_box_diagonal(truth)
        rows["registered"] += run.errors(src, [(truth, ds.F)], [truth])
        clean, _ = run.reconstruct(src, (sc.aligned(), sc.F))
        rows["scan_in_dataset_frame"].append(rms_over_diag(clean, truth, align="centroid"))
        X, fit = run.reconstruct(src, (sc.V, sc.F), align=True)
        rows["scan_misaligned_aligned"].append(rms_over_diag(X, truth, align="centroid"))
        angles.append(float(np.degrees(np.arccos(np.clip((np.trace(fit.rotation @ sc.rotation) - 1) / 2, -1, 1)))))
        rows["scan_misaligned_as_is"] += run.errors(src, [(sc.V, sc.F)], [truth])
        for kind, target in (("non_manifold", data_synth.non_manifold(sc.aligned(), sc.F)), ("point_cloud", (sc.aligned(), None))):
            Y, _ = run.reconstruct(src, target)
            rows[kind].append(rms_over_diag(Y, truth, align="centroid"))
            raw[kind]["chamfer"].append(chamfer(Y, ds.F, clean, ds.F) / diag)
            raw[kind]["hausdorff"].append(hausdorff(Y, ds.F, clean, ds.F) / diag)
    for k, v in rows.items():
        run.record("scan" if k.startswith(("scan", "reg")) else "raw_target", k, "rms_over_diag", np.mean(v), n=len(v))
    for kind, d in raw.items():
        for metric, v in d.items():
            run.record("raw_target", kind, f"{metric}_to_clean_over_diag", np.mean(v), n=len(v))
    run.record("scan", "scan_misaligned_aligned", "rotation_error_degrees", np.mean(angles), max=float(np.max(angles)))
    return {k: float(np.mean(v)) for k, v in rows.items()}, {k: {m: float(np.mean(x)) for m, x in d.items()}
                                                             for k, d in raw.items()}, angles


def _path_errors(run, S, pose, pA, pB, ts):
    """Mean error over ``ts`` of the three ways from pose parameters pA to pB (see the module docstring)."""
    F = S[1]
    A, B = pose(pA), pose(pB)
    truth = np.stack([pose((1 - t) * pA + t * pB) for t in ts])
    frames = {"cli_on_A": Interpolator(run.model, (A, F), (B, F)).frames(ts),
              "codes_on_rest": Interpolator(run.model, S, (B, F), start=(A, F)).frames(ts),
              "linear": np.stack([(1 - t) * A + t * B for t in ts])}
    return {m: float(np.mean([rms_over_diag(X, Y, align="centroid") for X, Y in zip(Xs, truth)])) for m, Xs in frames.items()}


def pose_to_pose(run, ds):
    T = _template(ds)
    S = (ds.source, ds.F)
    ts = np.array([0.25, 0.5, 0.75])
    pose = lambda p: T.pose(p, check_limits=False)  # noqa: E731  (stored float32 parameters can round past a limit)
    seqs, params = ds.sequences, ds.sequence_params
    pairs = {"pose_to_pose": [], "pose_to_pose_within": []}
    far = {}
    for name in sorted(params):
        X, P = seqs[name], params[name]
        far[name] = P[int(np.argmax(np.linalg.norm(X - X[0], axis=2).mean(1)))]
        if np.linalg.norm(X[6] - X[2], axis=1).mean() > 1e-3 * bounding_box_diagonal(X[0]):
            pairs["pose_to_pose_within"].append((name, f"{name} 2/8", f"{name} 6/8", P[2], P[6]))
    names = sorted(far)
    for a, b in zip(names, names[1:] + names[:1]):
        pairs["pose_to_pose"].append((f"{a}-{b}", a, b, far[a], far[b]))
    out = {}
    for experiment, items in pairs.items():
        acc = {"cli_on_A": [], "codes_on_rest": [], "linear": []}
        for label, a, b, pA, pB in items:
            for method, e in _path_errors(run, S, pose, pA, pB, ts).items():
                acc[method].append(e)
                run.record(experiment, method, "rms_over_diag", e, start=a, target=b)
        for method, v in acc.items():
            run.record(experiment, method, "rms_over_diag", np.mean(v), start="mean", target="mean", n=len(v))
        out[experiment] = {k: float(np.mean(v)) for k, v in acc.items()}
    return out


def cli_new_seed(run, ckpt, family: str, n_poses: int, seed: int) -> float:
    """Mean RMS/diag (translation removed) of ``n_poses`` poses of a fresh ``data_synth`` dataset
    (seed ``seed``) reconstructed by ``python -m pandas_nb interpolate`` from their OBJ files."""
    import subprocess
    import sys
    import tempfile
    from pathlib import Path

    from pandas_nb.mesh import load_mesh, save_mesh

    with tempfile.TemporaryDirectory() as tmp:
        data = data_synth.make_dataset(family, n_poses + 1, seed, str(Path(tmp) / "data"), n_scans=0,
                                       n_partial_targets=0, progress=False)
        ds = load_dataset(data)
        rest = Path(tmp) / "rest.obj"
        save_mesh(rest, ds.V[ds.source_index], ds.F)
        errs = []
        for i in [i for i in range(len(ds.V)) if i != ds.source_index][:n_poses]:
            target, out = Path(tmp) / f"pose{i}.obj", Path(tmp) / f"frames{i}"
            save_mesh(target, ds.V[i], ds.F)
            subprocess.run([sys.executable, "-m", "pandas_nb", "interpolate", "--ckpt", str(ckpt), "--source", str(rest),
                            "--target", str(target), "--frames", "2", "--out", str(out)], check=True,
                           capture_output=True)
            X, _ = load_mesh(sorted(out.glob("*.obj"))[-1])
            errs.append(rms_over_diag(X, ds.V[i], align="centroid"))
            run.record("cli_new_seed", "pandas", "rms_over_diag", errs[-1], pose=int(i), seed=int(seed))
    run.record("cli_new_seed", "pandas", "rms_over_diag", float(np.mean(errs)), pose="mean", n=len(errs), seed=int(seed))
    return float(np.mean(errs))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ckpt", default="hand", help="checkpoint file or shipped name")
    ap.add_argument("--data", required=True, help="data_synth dataset folder")
    ap.add_argument("--json", default=None, help="write the results here")
    ap.add_argument("--poses", type=int, default=20, help="test poses per row")
    ap.add_argument("--cli-poses", type=int, default=8, help="poses of the command-line row (0: skip it)")
    ap.add_argument("--cli-seed", type=int, default=1, help="data_synth seed of the command-line row")
    args = ap.parse_args()
    torch.set_num_threads(1)
    model = load_checkpoint(args.ckpt)
    ds = load_dataset(args.data)
    run = Runner(model)
    t0 = time.perf_counter()
    base, unseen, origin = identities(run, ds, args.poses)
    rem = remesh(run, ds, args.poses, base)
    sc, raw, angles = scans(run, ds)
    p2p = pose_to_pose(run, ds)
    cli = cli_new_seed(run, args.ckpt, ds.family, args.cli_poses, args.cli_seed) if args.cli_poses else float("nan")
    goals = {
        "cli_new_seed_rms_over_diag": cli,
        "unseen_identities_ratio": unseen / base, "unseen_identities_rms_over_diag": unseen,
        **{f"remesh_{f}_ratio": e / base for f, (e, _) in rem.items()},
        "scan_in_dataset_frame_ratio": sc["scan_in_dataset_frame"] / sc["registered"],
        "scan_misaligned_aligned_ratio": sc["scan_misaligned_aligned"] / sc["registered"],
        "scan_misaligned_as_is_ratio": sc["scan_misaligned_as_is"] / sc["registered"],
        **{f"{e}_codes_over_linear": r["codes_on_rest"] / r["linear"] for e, r in p2p.items()},
    }
    pct = lambda x: f"{100 * x:.2f}%"  # noqa: E731
    print(f"checkpoint {args.ckpt}, data {args.data} ({time.perf_counter() - t0:.0f} s)")
    print(f"{'row':60s} {'RMS/diag':>9s} {'ratio':>7s}  goal")
    print(f"{'training identities (test split)':60s} {pct(base):>9s} {1.0:7.2f}")
    print(f"{'unseen identities':60s} {pct(unseen):>9s} {unseen / base:7.2f}  <= 1.25x and <= 1.2%   ({origin})")
    for f, (e, m) in rem.items():
        print(f"{f'source remeshed at {m} faces':60s} {pct(e):>9s} {e / base:7.2f}  <= 1.25x")
    print(f"{f'new data_synth seed {args.cli_seed} through the command line':60s} {pct(cli):>9s} {cli / base:7.2f}")
    print(f"{'registered target (scan poses)':60s} {pct(sc['registered']):>9s} {1.0:7.2f}")
    for k, label in (("scan_in_dataset_frame", "scan in the dataset frame"),
                     ("scan_misaligned_aligned", "scan misaligned, aligned (align_target)"),
                     ("scan_misaligned_as_is", "scan misaligned, as is (--no-align)")):
        print(f"{label:60s} {pct(sc[k]):>9s} {sc[k] / sc['registered']:7.2f}  <= 2x")
    print(f"{'  alignment error (degrees, mean / max)':60s} {np.mean(angles):9.1f} {np.max(angles):7.1f}")
    for k in ("non_manifold", "point_cloud"):
        print(f"{k.replace('_', ' ') + ' scan (vs truth)':60s} {pct(sc[k]):>9s} {sc[k] / sc['scan_in_dataset_frame']:7.2f}  "
              f"(ratio to the clean scan; CD {pct(raw[k]['chamfer'])}, HD {pct(raw[k]['hausdorff'])} of the diagonal "
              "to the clean scan's result)")
    for experiment, title in (("pose_to_pose", "between motions"), ("pose_to_pose_within", "within a motion")):
        r = p2p[experiment]
        for k, label in (("cli_on_A", "decoded on A's mesh (old path)"), ("codes_on_rest", "codes decoded on the rest pose"),
                         ("linear", "linear")):
            print(f"{f'pose to pose {title}: {label}':60s} {pct(r[k]):>9s} {r[k] / r['linear']:7.2f}  (ratio to linear)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"ckpt": str(args.ckpt), "data": str(args.data), "fingerprint": ds.fingerprint,
                       "results": run.records, "goals": goals}, f, indent=1)
            f.write("\n")


if __name__ == "__main__":
    main()
