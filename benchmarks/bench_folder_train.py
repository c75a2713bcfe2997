"""Default training on a folder of meshes, as a user runs it: wall time and held-out error.

The folder holds ``--meshes`` ``.obj`` files of one connectivity (about ``--faces`` faces): the
body template's rest pose (``000_rest.obj``, the first in name order, so the default source) and
poses drawn with ``data_synth.sample_poses`` (seed 0). Then, in a fresh process::

    python -m pandas_nb train --data FOLDER --out FOLDER.pt

with no other option: the default preset, steps, batch, validation and test fractions. The table
gives the wall time of the command, the CPU time of its process, the step count and the held-out
lines that end the training log. Run from the repository root::

    python benchmarks/bench_folder_train.py [--meshes 31] [--faces 2000] [--family body] [--threads 0]

``--threads`` sets ``OMP_NUM_THREADS`` for the training process (0: leave it as it is). The wall
time depends on the machine's load; the CPU time and the errors do not (much).
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import data_synth
from pandas_nb.mesh import save_mesh


def write_folder(out: Path, family: str, meshes: int, faces: int, seed: int = 0) -> int:
    """Write the rest pose and ``meshes - 1`` sampled poses of ``family`` as .obj files; return the face count."""
    T = data_synth.make_template(family, faces=faces)
    out.mkdir(parents=True, exist_ok=True)
    save_mesh(out / "000_rest.obj", T.V, T.F)
    for i, p in enumerate(data_synth.sample_poses(T, meshes - 1, np.random.default_rng(seed)), start=1):
        save_mesh(out / f"{i:03d}_pose.obj", T.pose(p), T.F)
    return len(T.F)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--meshes", type=int, default=31)
    ap.add_argument("--faces", type=int, default=2000)
    ap.add_argument("--family", default="body", choices=["hand", "body", "face"])
    ap.add_argument("--threads", type=int, default=0)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "meshes"
        n_faces = write_folder(folder, args.family, args.meshes, args.faces)
        env = dict(os.environ)
        if args.threads > 0:
            env["OMP_NUM_THREADS"] = str(args.threads)
        cmd = [sys.executable, "-m", "pandas_nb", "train", "--data", str(folder), "--out", str(Path(tmp) / "m.pt")]
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        run = subprocess.run(cmd, env=env, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if run.returncode != 0:
        print(run.stderr[-3000:], file=sys.stderr)
        return run.returncode
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    print(f"folder: {args.meshes} meshes of {n_faces} faces ({args.family}), `python -m pandas_nb train` defaults")
    print(f"wall {wall:.0f} s ({wall / 60:.1f} min), CPU of the process {cpu:.0f} s")
    for line in run.stdout.strip().splitlines()[-4:]:
        print("log:", line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
