"""Command line: ``python -m pandas_nb <command> ...`` (also installed as ``pandas-nb``).

Commands:

* ``train``: fit a PaNDaS model (:func:`pandas_nb.train.cli_main`; run ``train --help``).
* ``evaluate``: score a checkpoint (with a shipped name: also the family's shipped NJF-style
  model and ablations) and the baselines against a dataset's ground truth, and write a JSON list
  of method/experiment/metric/value records (:mod:`pandas_nb.evaluate`)::

      python -m pandas_nb evaluate --ckpt hand --data DIR --json OUT.json [--experiments ...]

* ``interpolate``: write the frames ``gamma(t)``, ``t = 0 .. 1`` inclusive, from a source mesh
  towards a target mesh, optionally under a per-face (or per-vertex) mask::

      python -m pandas_nb interpolate --ckpt hand --source S.obj --target T.obj \\
          [--start A.obj] [--no-align] [--mask MASK.npy] --frames K --out DIR

  ``--ckpt`` is a checkpoint file or a shipped name (:func:`pandas_nb.pretrained`). The target
  may have another connectivity than the source (a scan): it is encoded on its own mesh, and it
  may be a non-manifold mesh or a point cloud (a ``.ply`` without faces), encoded through the
  robust Laplacian. Such a target is first moved rigidly into the model's frame
  (:func:`pandas_nb.interpolate.align_target`; ``--no-align`` encodes it as given). With
  ``--start A`` the frames go from the pose A to the target, decoded on the source's mesh with the
  code ``(1 - t) z_A + t z_T``; a mask then acts relative to A (``z_A + t M (z_T - z_A)``: outside
  the mask the shape stays at A's decoded pose). The frames are ``DIR/frame_000.obj ...``
  (zero-padded so that they sort by t) plus ``DIR/frames.json`` listing the files and their times
  (the frame folder, :mod:`pandas_nb.frames`).
* ``demo``: the classroom demo, a local web page (Voilà) with the widgets and no code
  (:mod:`pandas_nb.demo`; run ``demo --help``)::

      python -m pandas_nb demo [--models hand body face] [--out DIR] [--port P] [--network]
          [--class-size N] [--kernels fork|plain] [--reclaim-after S]

Errors in the inputs (missing files, a mask of the wrong length, ...) end the command with exit
status 2 and a one-line message.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path

from . import demo

__all__ = ["main", "build_parser", "run_interpolate"]

#: commands whose arguments are parsed by another module's ``cli_main(argv)``
_DELEGATED = {"train": ("pandas_nb.train", "fit a PaNDaS model on a dataset (see `train --help`)")}


def build_parser() -> argparse.ArgumentParser:
    """The argparse parser of ``python -m pandas_nb``."""
    parser = argparse.ArgumentParser(
        prog="python -m pandas_nb",
        description="PaNDaS: learned shape interpolation with localized control.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, (_, help_text) in _DELEGATED.items():
        p = sub.add_parser(name, help=help_text, add_help=False)
        p.add_argument("args", nargs=argparse.REMAINDER)

    p = sub.add_parser(
        "interpolate",
        help="write K frames from a source towards a target, optionally under a mask",
        description="Write K meshes gamma(t) = decode(u, t * M * z) for t = 0 .. 1 inclusive "
                    "(with --start A: decode(u, z_A + t * M * (z - z_A))).",
    )
    p.add_argument("--ckpt", required=True, help="checkpoint file, or a shipped name (hand, body, face)")
    p.add_argument("--source", required=True, type=Path, help="source mesh S (.obj, .ply, .off)")
    p.add_argument("--target", required=True, type=Path,
                   help="target mesh T; any connectivity (a scan is encoded on its own mesh), non-manifold, "
                        "or a point cloud (.ply without faces)")
    p.add_argument("--start", type=Path, default=None,
                   help="start pose A (any connectivity): frames from A to T with the code (1 - t) z_A + t z_T")
    p.add_argument("--no-align", dest="align", action="store_false",
                   help="encode targets of another connectivity as given (default: align them rigidly first)")
    p.add_argument("--mask", type=Path, default=None,
                   help="per-face (length m) or per-vertex (length n) mask of S in [0, 1], saved with numpy.save")
    p.add_argument("--frames", required=True, type=int, help="number of frames K >= 2 (t = 0 .. 1 inclusive)")
    p.add_argument("--out", required=True, type=Path, help="output folder (created)")
    p.add_argument("--format", choices=("obj", "ply", "off"), default="obj", help="mesh format of the frames")
    p.add_argument("--device", default="cpu", help="torch device, e.g. cpu or cuda (default cpu)")
    p.add_argument("--batch-size", type=int, default=8, help="frames decoded per solve (default 8)")
    p.set_defaults(func=run_interpolate)

    p = sub.add_parser(
        "demo",
        help="start the classroom demo: a local web page with the widgets and no code",
        description="Serve the demo page (Voila) on 127.0.0.1; --network serves the local network with a token.",
    )
    demo.add_arguments(p)
    p.set_defaults(func=demo.run_demo)

    from .evaluate import add_parser as add_evaluate_parser

    add_evaluate_parser(sub)
    return parser


def run_interpolate(args: argparse.Namespace) -> int:
    """The ``interpolate`` command (see the module docstring). Returns the exit status."""
    import numpy as np

    from .checkpoint import resolve_checkpoint
    from .frames import write_frames
    from .interpolate import Interpolator
    from .masks import load_mask
    from .mesh import load_mesh, load_target, same_connectivity

    if args.frames < 2:
        raise ValueError(f"--frames must be >= 2 (the frames include t = 0 and t = 1), got {args.frames}")
    if args.batch_size < 1:
        raise ValueError(f"--batch-size must be >= 1, got {args.batch_size}")
    ckpt = resolve_checkpoint(args.ckpt)
    V_S, F_S = load_mesh(args.source)
    V_T, F_T = load_target(args.target)
    start = None if args.start is None else load_target(args.start)
    mask = None if args.mask is None else load_mask(args.mask, F_S, len(V_S))

    from .checkpoint import load_checkpoint  # torch and the model only once the inputs are known good

    model = load_checkpoint(ckpt)
    model = model.to(args.device).eval()

    def connectivity(F):
        if F is None:
            return "point cloud (encoded through the robust Laplacian)"
        if same_connectivity(F_S, F):
            return "same as source"
        return "different (encoded on its own mesh)"

    interp = Interpolator(model, (V_S, F_S), (V_T, F_T), mask=mask, start=start, align=args.align)
    ts = np.linspace(0.0, 1.0, args.frames)
    frames = interp.frames(ts, batch_size=args.batch_size, progress=True)

    meta = {
        "ckpt": str(ckpt),
        "source": str(args.source),
        "target": str(args.target),
        "target_connectivity": connectivity(F_T),
        "start": None if args.start is None else str(args.start),
        "start_connectivity": None if start is None else connectivity(start[1]),
        "alignment": _alignment_info(interp.alignment),
        "start_alignment": _alignment_info(interp.start_alignment),
        "mask": None if args.mask is None else str(args.mask),
        "t": ts.tolist(),
    }
    names = write_frames(args.out, frames, F_S, meta, suffix="." + args.format)
    print(f"wrote {len(names)} frames to {args.out} ({names[0]} .. {names[-1]})")
    return 0


def _alignment_info(fit) -> dict | None:
    """The rigid map applied to a target, for ``frames.json`` (``None`` when none was)."""
    if fit is None:
        return None
    return {"rotation": fit.rotation.tolist(), "translation": fit.translation.tolist(),
            "angle_degrees": fit.angle_degrees, "residual": fit.residual}


def main(argv: list[str] | None = None) -> int:
    """Entry point. ``argv`` defaults to ``sys.argv[1:]``; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in _DELEGATED:
        module = importlib.import_module(_DELEGATED[argv[0]][0])
        return int(module.cli_main(argv[1:]) or 0)
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError) as err:
        print(f"{parser.prog} {args.command}: error: {err}", file=sys.stderr)
        return 2
