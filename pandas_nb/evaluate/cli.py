"""``python -m pandas_nb evaluate --ckpt CKPT --data DIR --json OUT [--experiments ...]``."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from .context import BASELINE_METHODS, LEARNED, REFERENCES, REGISTRY, EvalSettings
from .evaluation import evaluate
from .repository import COMPANION_DIR, companion_checkpoints

__all__ = ["add_parser", "run_cli"]


def add_parser(sub) -> argparse.ArgumentParser:
    """Add the ``evaluate`` subcommand to an argparse ``sub``-parsers object."""
    p = sub.add_parser(
        "evaluate", help="score a checkpoint, its companions and the baselines on a dataset with ground truth",
        description="Score PaNDaS, its ablations, the NJF-style model and the baselines (linear, Jacobian "
                    "interpolation, ARAP) against the dataset's ground truth; write a flat JSON list of "
                    "method/experiment/metric/value records.")
    p.add_argument("--ckpt", required=True,
                   help="the PaNDaS checkpoint (file or shipped name; a shipped name also brings the family's "
                        "companions, the NJF-style model and ablations, from experiments/checkpoints/ of a checkout)")
    p.add_argument("--data", required=True, help="dataset folder (e.g. from `python -m data_synth make`)")
    p.add_argument("--json", required=True, type=Path, help="where to write the results")
    defaults = [e.name for e in REGISTRY.values() if e.default]
    p.add_argument("--experiments", nargs="+", choices=list(REGISTRY), default=None,
                   help=f"default: {' '.join(defaults)}")
    p.add_argument("--methods", nargs="+", default=None,
                   help=f"only these methods (from {', '.join(LEARNED + BASELINE_METHODS + REFERENCES)})")
    p.add_argument("--with", dest="extra", action="append", default=[], metavar="METHOD=CKPT",
                   help="another learned model to score, e.g. --with njf=runs/njf.pt (repeatable)")
    p.add_argument("--no-companions", action="store_true", help="do not add the companions of a shipped name")
    p.add_argument("--samples", type=int, default=None, help="surface samples per mesh for CD and HD (default 10000)")
    p.add_argument("--arap-iters", type=int, default=None, help="ARAP iterations per frame (default 50)")
    p.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: torch's default)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=run_cli)
    return p


def run_cli(args: argparse.Namespace) -> int:
    """The ``evaluate`` command. Returns the exit status."""
    from ..checkpoint import resolve_checkpoint

    if args.threads > 0:
        import torch

        torch.set_num_threads(args.threads)
    models = {"pandas": resolve_checkpoint(args.ckpt)}
    missing = {}
    if not args.no_companions:
        found, missing = companion_checkpoints(args.ckpt)
        models.update(found)
    for spec in args.extra:
        method, sep, ck = spec.partition("=")
        if not sep or method not in LEARNED:
            raise ValueError(f"--with takes METHOD=CKPT with METHOD one of {list(LEARNED)}, got {spec!r}")
        models[method] = resolve_checkpoint(ck)
        missing.pop(method, None)
    s = EvalSettings.for_environment()
    if args.samples is not None:
        s.n_samples = int(args.samples)
    if args.arap_iters is not None:
        s.arap_iters = int(args.arap_iters)
    t0 = time.perf_counter()
    ev = evaluate(models, args.data, args.experiments, args.methods, s, progress=not args.quiet)
    doc = ev.to_json()
    doc["settings"]["missing_companions"] = missing
    doc["settings"]["command"] = {"ckpt": str(args.ckpt), "data": str(args.data), "experiments": args.experiments,
                                  "methods": args.methods, "with": args.extra}
    doc["timing"]["total_seconds"] = round(time.perf_counter() - t0, 2)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(doc, indent=1) + "\n")
    if not args.quiet:
        print(f"wrote {len(doc['results'])} records to {args.json} in {doc['timing']['total_seconds']:.0f} s"
              + (f" (companions missing: {', '.join(missing.values())}; they are looked for in {COMPANION_DIR}, "
                 "which a checkout of the repository has)" if missing else ""))
    return 0
