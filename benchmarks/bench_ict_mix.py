"""How well an ICT face model mixes one expression's mouth with another's brows (issue 19's goal:
on the brows, at most half the error of doing nothing).

The smile (``mouthSmile_L/R`` at 1) gives the mouth, the surprise (the four ``brow*Up`` and both
``eyeWide`` at 1) gives the brows; the exact mix is the blendshape sum of the smile and the brows.
The model's mix is :func:`pandas_nb.evaluate.sheets.ict_mouth_brows_mix` (the two codes mixed on the
demo gallery's ``mouth`` and ``brows`` regions, decoded on the neutral face at full resolution; notebook
10 shows the same mix). Printed: the RMS
distance to the exact mix over the bounding-box diagonal, over the whole face and over each
region's vertices, beside the neutral face's (doing nothing), and their ratio. The test
``tests/test_coarse.py::test_shipped_ict_face_mixes_the_mouth_of_one_expression_with_the_brows_of_another``
keeps the whole-face and mouth ratios; this script reports the brows.

Run from the repository root: ``python benchmarks/bench_ict_mix.py [--ckpt ict_face|PATH.pt]``.
"""

import argparse

from pandas_nb.checkpoint import load_checkpoint
from pandas_nb.evaluate.sheets import ict_mouth_brows_mix


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ckpt", default="ict_face", help="a shipped checkpoint name or a .pt path")
    a = ap.parse_args()
    rep = ict_mouth_brows_mix(load_checkpoint(a.ckpt))["errors"]
    print(f"{'region':8s} {'model':>9s} {'neutral':>9s} {'ratio':>6s}")
    for name, (m, n) in rep.items():
        print(f"{name:8s} {100 * m:8.3f}% {100 * n:8.3f}% {m / n:6.2f}")
    ratio = rep["brows"][0] / rep["brows"][1]
    print(f"brows: {ratio:.2f}x doing nothing (goal at most 0.5x: {'met' if ratio <= 0.5 else 'missed'})")


if __name__ == "__main__":
    main()
