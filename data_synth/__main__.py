"""Command line: ``python -m data_synth make --family F --n N --seed S --out DIR [options]``."""

from __future__ import annotations

import argparse
import sys

# options that only the procedural families take, with the keyword of make_dataset they set
_PROCEDURAL_OPTIONS = {"rigid": "rigid", "faces": "faces", "frames": "frames", "scans": "n_scans", "partial_targets": "n_partial_targets",
                       "identities": "identities",
                       "holdout_identities": "holdout_identities", "holdout_poses": "holdout_poses",
                       "remeshed_faces": "remeshed_faces"}


def main(argv=None):
    """Parse ``argv`` and run; returns the exit status."""
    from .api import FAMILIES
    from .ict import ICT_FAMILY

    ap = argparse.ArgumentParser(prog="python -m data_synth", description="Generate synthetic registered shape datasets.")
    sub = ap.add_subparsers(dest="cmd", required=True)
    mk = sub.add_parser("make", help="write a dataset folder (dataset.json, shapes.npz, sequences/, partials/, scans/)")
    mk.add_argument("--family", required=True, choices=FAMILIES + (ICT_FAMILY,),
                    help=f"a procedural family, or {ICT_FAMILY} (the shipped ICT FaceKit face and its blendshapes)")
    mk.add_argument("--n", type=int, required=True,
                    help="number of shapes (>= 3 per identity); the first are the rest poses of the identities")
    mk.add_argument("--seed", type=int, default=0)
    mk.add_argument("--out", required=True)
    mk.add_argument("--faces", type=int, default=None, help="template face count (default: the family's)")
    mk.add_argument("--frames", type=int, default=None, help="frames per named motion (default 9)")
    mk.add_argument("--scans", type=int, default=None, help="scans of test poses per identity (default 4)")
    mk.add_argument("--partial-targets", type=int, default=None,
                    help="test poses per identity whose partial poses are stored (default 2)")
    mk.add_argument("--identities", type=int, default=None,
                    help="number of training identities, each with its rest pose as a source (default 1)")
    mk.add_argument("--holdout-identities", type=int, default=None, metavar="H",
                    help="extra identities that are only in the split test_identities (default 0)")
    mk.add_argument("--holdout-poses", type=int, default=None, metavar="M",
                    help="random poses per held-out identity (default: as many as identity 0 has in test)")
    mk.add_argument("--remeshed-faces", type=int, nargs="+", default=None, metavar="C",
                    help="also write every identity meshed again with about C faces (remeshed/faces_C.npz)")
    mk.add_argument("--rigid", action="store_const", const=True, default=None,
                    help="the rigid control family: no pose-dependent soft tissue and straight motions, on which "
                         "polar Jacobian interpolation is exact (hand and body; the face is the same either way)")
    mk.add_argument("--quiet", action="store_true", help="no progress bars")
    args = ap.parse_args(argv)
    from .dataset import make_dataset

    given = {kw: getattr(args, opt) for opt, kw in _PROCEDURAL_OPTIONS.items() if getattr(args, opt) is not None}
    try:
        if args.family == ICT_FAMILY and given:
            flags = ", ".join("--" + opt.replace("_", "-") for opt, kw in _PROCEDURAL_OPTIONS.items() if kw in given)
            raise ValueError(f"options {flags} do not apply to --family {ICT_FAMILY} (a fixed mesh posed by its blendshapes)")
        out = make_dataset(args.family, args.n, args.seed, args.out, progress=not args.quiet, **given)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
