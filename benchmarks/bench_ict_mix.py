"""How well an ICT face model mixes one expression's mouth with another's brows (issue 19's goal:
on the brows, at most half the error of doing nothing).

The smile (``mouthSmile_L/R`` at 1) gives the mouth, the surprise (the four ``brow*Up`` and both
``eyeWide`` at 1) gives the brows; the exact mix is the blendshape sum of the smile and the brows.
The model's mix is :func:`pandas_nb.interpolate.mix_codes` of the two codes on the demo gallery's
``mouth`` and ``brows`` regions, decoded on the neutral face at full resolution. Printed: the RMS
distance to the exact mix over the bounding-box diagonal, over the whole face and over each
region's vertices, beside the neutral face's (doing nothing), and their ratio. The test
``tests/test_coarse.py::test_shipped_ict_face_mixes_the_mouth_of_one_expression_with_the_brows_of_another``
keeps the whole-face and mouth ratios; this script reports the brows.

Run from the repository root: ``python benchmarks/bench_ict_mix.py [--ckpt ict_face|PATH.pt]``.
"""

import argparse

import numpy as np

from pandas_nb.checkpoint import load_checkpoint
from pandas_nb.data import load_ict_face
from pandas_nb.gallery import load_gallery
from pandas_nb.interpolate import Interpolator, encode, mix_codes
from pandas_nb.mesh import bounding_box_diagonal


def mix_report(model, face) -> dict:
    """region -> (model's error, neutral face's error), RMS over the diagonal, on that region's vertices."""
    S, F = face.neutral, face.faces
    smile = {"mouthSmile_L": 1.0, "mouthSmile_R": 1.0}
    brows = {f"brow{k}Up_{s}": 1.0 for k in ("Inner", "Outer") for s in "LR"}
    A = face.expression(smile)
    B = face.expression({**brows, "eyeWide_L": 1.0, "eyeWide_R": 1.0})
    exact = face.expression({**smile, **brows})
    gallery = load_gallery("ict_face")
    regions = dict(zip(gallery.region_names, gallery.regions))
    masks = np.stack([regions["mouth"], regions["brows"]])
    ctx = model.prepare(S, F)
    codes = encode(model, ctx, [(A, F), (B, F)])
    X = Interpolator(model, ctx, code=mix_codes(codes, masks)).frame(1.0)
    diag = bounding_box_diagonal(S)

    def rms(P, Q, idx):
        return float(np.sqrt(((P[idx] - Q[idx]) ** 2).sum(1).mean()) / diag)

    out = {"face": (rms(X, exact, slice(None)), rms(S, exact, slice(None)))}
    for name in ("mouth", "brows"):
        idx = np.unique(F[regions[name] > 0.5])
        out[name] = (rms(X, exact, idx), rms(S, exact, idx))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ckpt", default="ict_face", help="a shipped checkpoint name or a .pt path")
    a = ap.parse_args()
    rep = mix_report(load_checkpoint(a.ckpt), load_ict_face())
    print(f"{'region':8s} {'model':>9s} {'neutral':>9s} {'ratio':>6s}")
    for name, (m, n) in rep.items():
        print(f"{name:8s} {100 * m:8.3f}% {100 * n:8.3f}% {m / n:6.2f}")
    ratio = rep["brows"][0] / rep["brows"][1]
    print(f"brows: {ratio:.2f}x doing nothing (goal at most 0.5x: {'met' if ratio <= 0.5 else 'missed'})")


if __name__ == "__main__":
    main()
