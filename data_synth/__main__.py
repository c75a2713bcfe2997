"""Command line: ``python -m data_synth make --family F --n N --seed S --out DIR [--faces K]``."""

from __future__ import annotations

import argparse
import sys


def main(argv=None):
    """Parse ``argv`` and run; returns the exit status."""
    from .api import FAMILIES

    ap = argparse.ArgumentParser(prog="python -m data_synth", description="Generate synthetic registered shape datasets.")
    sub = ap.add_subparsers(dest="cmd", required=True)
    mk = sub.add_parser("make", help="write a dataset folder (dataset.json, shapes.npz, sequences/, partials/, scans/)")
    mk.add_argument("--family", required=True, choices=FAMILIES)
    mk.add_argument("--n", type=int, required=True, help="number of shapes (>= 3), shape 0 is the rest pose")
    mk.add_argument("--seed", type=int, default=0)
    mk.add_argument("--out", required=True)
    mk.add_argument("--faces", type=int, default=None, help="template face count (default: the family's)")
    mk.add_argument("--frames", type=int, default=9, help="frames per named motion")
    mk.add_argument("--scans", type=int, default=4, help="number of scans of test poses")
    mk.add_argument("--identities", type=int, default=1, help="number of distinct identities (shared connectivity)")
    mk.add_argument("--quiet", action="store_true", help="no progress bars")
    args = ap.parse_args(argv)
    from .dataset import make_dataset

    try:
        out = make_dataset(args.family, args.n, args.seed, args.out, faces=args.faces, frames=args.frames,
                           n_scans=args.scans, identities=args.identities, progress=not args.quiet)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
