"""What the default (soft-tissue, staggered) families do to the oracle baselines, beside the rigid
control family on which polar Jacobian interpolation is exact by construction.

Every baseline is handed the two keyframes of each segment of every named motion in correspondence
(the oracle track of ``docs/results.md``) and scored on the inner frames, RMS/diag with the
translation removed, 9 frames per motion (10 for the body's jump, so that its 4 keyframes fall on
frames). It also prints the size of the soft tissue: its largest corrective, and how far it moves
20 random poses from the rigid family's. The columns ``tissue only`` and ``stagger only`` switch
one of the two changes off, to show which one makes the oracle inexact.

Run from the repository root: ``python benchmarks/bench_oracle_ground_truth.py [--baselines ...]``.
Prints, per family and variant, the median over all in-between frames and the median per motion.
"""

import argparse
import dataclasses

import numpy as np

import data_synth
from pandas_nb.baselines import BASELINES, BaselineInterpolator
from pandas_nb.evaluate.experiments import keyframe_segments
from pandas_nb.mesh import bounding_box_diagonal
from pandas_nb.metrics import rms_over_diag


def variants(family):
    soft = data_synth.make_template(family)
    return {"rigid": data_synth.make_template(family, rigid=True),
            "tissue only": dataclasses.replace(soft, stagger=0.0),
            "stagger only": dataclasses.replace(soft, tissue=None),
            "default": soft}


def errors(T, baseline, frames):
    """motion -> list of the in-between errors of ``baseline`` on template ``T``."""
    out = {}
    for name in sorted(T.motions):
        n = data_synth.keyframe_frames(T, name, frames)   # every keyframe on a frame
        _, S = data_synth.sequence(T, name, n)
        for a, b in keyframe_segments(data_synth.motion_keyframes(T, n)[name]):
            ts = (np.arange(a + 1, b) - a) / (b - a)
            X = BaselineInterpolator(baseline, S[a], S[b], T.F).frames(ts)
            out.setdefault(name, []).extend(rms_over_diag(x - x.mean(0) + g.mean(0), g) for x, g in zip(X, S[a + 1:b]))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--baselines", nargs="+", default=["jacobian_interp", "linear", "arap"], choices=BASELINES)
    ap.add_argument("--frames", type=int, default=9)
    args = ap.parse_args()
    for family in ("hand", "body"):
        soft, rigid = data_synth.make_template(family), data_synth.make_template(family, rigid=True)
        diag = bounding_box_diagonal(soft.V)
        P = data_synth.sample_poses(soft, 20, np.random.default_rng(0), reject_intersections=False)
        moved = np.linalg.norm(soft.pose(P) - rigid.pose(P), axis=2).max(1) / diag
        print(f"{family}: largest corrective {100 * np.linalg.norm(soft.tissue, axis=-1).max() / diag:.2f}% of the "
              f"diagonal; over 20 random poses the vertex farthest from the rigid family's moved by "
              f"{100 * np.median(moved):.2f}% (median), {100 * moved.max():.2f}% (max)")
        for label, T in variants(family).items():
            for base in args.baselines:
                e = errors(T, base, args.frames)
                every = [x for v in e.values() for x in v]
                per = " ".join(f"{k} {100 * np.median(v):.3f}" for k, v in e.items())
                print(f"{family:5} {label:13} {base:16} median {100 * np.median(every):.3f}%  ({len(every)} frames; {per})")


if __name__ == "__main__":
    main()
