"""Regenerate ``docs/results.md`` and its figures: every table of the evaluation, from what is shipped.

One documented command, from the repository root::

    python -m tools.results

For every family with a shipped PaNDaS checkpoint (``hand``, ``body``, ``face``, and any other
name in the checkpoint folder that is not a companion, e.g. ``ict_face``), it (1) makes a fresh
evaluation dataset (data_synth families: ``python -m data_synth make --family F --n 40 --seed 1``,
a seed the shipped models never saw, run in this process; another family: the dataset command
recorded for it in the checkpoint table, ``docs/metrics.json``), (2) runs
:func:`pandas_nb.evaluate.evaluate` with the checkpoint and its companions (NJF-style model,
ablations, from ``experiments/checkpoints/``), and (3) writes the tables, the per-subset tables, a
figure per experiment (``docs/results/<family>_<experiment>.png``), the cases where a baseline is
exact by construction, where PaNDaS loses, and our numbers beside the paper's claims.
``--checkpoint-dir`` takes the models, their companions and their ``metrics.json`` from another
folder (e.g. provisional ones).
"""

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from data_synth.__main__ import main as data_synth_main
from pandas_nb.checkpoint import CHECKPOINT_DIR
from pandas_nb.dataset import load_dataset
from pandas_nb.evaluate import (COMPANION_DIR, COMPANIONS, EvalSettings, companion_checkpoints,
                                evaluate, recorded_metrics)

__all__ = ["EVAL_DATA", "EVAL_REMESH", "ORDER", "COLUMNS", "CLAIMS", "families", "dataset_command", "max_turn",
           "bootstrap_interval", "verdict", "paired_differences", "paired_verdict", "free_track_standing", "item_values", "claims_table", "cd_below_doing_nothing", "build", "merge_records", "rebuild_page", "main"]

#: the fresh evaluation dataset of a data_synth family: a seed the shipped models never saw, the
#: template's identity (a training identity) with 12 test poses, and two held-out identities of 12
#: poses each; 12 scans and the partial poses of 4 test poses per identity
EVAL_DATA = {"n": 120, "seed": 1, "holdout_identities": 2, "holdout_poses": 12, "scans": 12, "partial_targets": 4}
#: the remeshed variant the correspondence-free targets are built on (a density no training used:
#: the hand trained on its 1250- and 2500-face variants, the face on its 4000- and 8000-face ones, the
#: body on its own mesh; tools.make_checkpoints.RECIPES)
EVAL_REMESH = {"hand": 2000, "body": 6500, "face": 6500}
#: families whose ground truth makes an oracle baseline exact by construction (docs/data_synth.md):
#: linear displacement fields or vertex blends (linear). The hand and body are not: their default
#: data has soft tissue and staggered joint paths; only their rigid control family (``--rigid``, not
#: used here) makes Jacobian interpolation exact
EXACT_BY_CONSTRUCTION = {"face": ("linear",), "ict_face": ("linear",)}
#: the same on the local tables: ICT's partial poses are vertex blends of the full expression, so
#: `linear` given the stored local target is exact everywhere (on the hand, body and face it misses in
#: the blend band at the region's edge)
EXACT_LOCAL = {"ict_face": ("linear",)}
#: the label of those rows: where they are exact (the in-between frames of rigid parts turning by less
#: than 180 degrees; a fist's fingertip turns by 198, which the shortest arc takes the other way)
EXACT_WHERE = {"jacobian_interp": "exact by construction on rigid in-betweens under 180°",
               "linear": "exact by construction on linear displacement fields and vertex blends"}
#: bootstrap of the mean over items: resamples, seed, level
BOOTSTRAP = {"n": 2000, "seed": 0, "level": 0.95}
#: families that `python -m data_synth make` generates
SYNTHETIC = ("hand", "body", "face", "ict_face")

#: row order of the tables
ORDER = ("pandas", "pandas_signed", "pandas_meanpool", "pandas_maxpool", "pandas_no_normal", "njf",
         "jacobian_interp", "linear", "arap", "registration", "identity", "ground_truth", "input")

_PERCENT = {"rms_over_diag", "rms_over_diag_as_solved", "chamfer", "chamfer_as_solved", "hausdorff",
            "hausdorff_as_solved", "edge_distortion", "area_distortion"}

#: columns of each experiment's table
COLUMNS = {
    "scan_reconstruction": ("rms_over_diag_as_solved", "rms_over_diag", "chamfer_as_solved", "hausdorff_as_solved",
                            "chamfer", "hausdorff", "cosd"),
    "scan_interpolation": ("rms_over_diag_as_solved", "rms_over_diag", "cosd", "edge_distortion", "area_distortion"),
    "scan_local": ("rms_over_diag_as_solved", "rms_over_diag", "chamfer_as_solved", "hausdorff_as_solved", "cosd",
                   "locality"),
    "reconstruction": ("rms_over_diag_as_solved", "rms_over_diag", "mse_as_solved", "cosd", "chamfer_as_solved",
                       "hausdorff_as_solved", "chamfer", "hausdorff"),
    "interpolation": ("rms_over_diag_as_solved", "rms_over_diag", "mse_as_solved", "cosd", "edge_distortion",
                      "area_distortion"),
    "local_binary": ("rms_over_diag_as_solved", "rms_over_diag", "mse_as_solved", "cosd", "locality"),
    "local": ("rms_over_diag_as_solved", "rms_over_diag", "mse_as_solved", "cosd", "locality"),
    "scan": ("chamfer_as_solved", "hausdorff_as_solved", "chamfer", "hausdorff", "rms_over_diag_as_solved",
             "rms_over_diag", "cosd"),
    "remesh_code": ("code_ratio", "rms_over_diag"),
    "normal_ablation": ("cosd", "normal_angle", "rms_over_diag"),
}

#: the metric each experiment's interval and verdicts are on (the primary number: as solved)
PRIMARY = {"scan_reconstruction": "rms_over_diag_as_solved", "scan_interpolation": "rms_over_diag_as_solved",
           "scan_local": "rms_over_diag_as_solved", "reconstruction": "rms_over_diag_as_solved",
           "interpolation": "rms_over_diag_as_solved", "local_binary": "rms_over_diag_as_solved",
           "local": "rms_over_diag_as_solved", "scan": "chamfer_as_solved", "remesh_code": "code_ratio",
           "normal_ablation": "cosd"}

#: the track of each experiment as the page orders it
TRACKS = {"free": ("scan_reconstruction", "scan_interpolation", "scan_local"),
          "oracle": ("reconstruction", "interpolation", "local_binary", "local", "scan", "remesh_code",
                     "normal_ablation")}

#: what each experiment measures, printed under its heading
EXPLAIN = {
    "scan_reconstruction": "Correspondence-free. Each test pose of every identity as a scan-like target in its own "
                           "frame (see the track's description; not the identities' rest poses, which are the sources "
                           "themselves); learned models decode the code of the ICP-aligned "
                           "target on the rest pose; `registration` is the rest pose registered onto the aligned "
                           "target by trimesh's `nricp_sumner` (what `linear` and `jacobian_interp` return at t = 1); "
                           "`arap` reaches the registered target from sparse handles; `input`: the aligned target "
                           "itself.",
    "scan_interpolation": "Correspondence-free. Every segment a..b of every named motion (a linear run of the "
                          "parameters; keyframe to keyframe where the dataset lists keyframes): the source mesh is frame a, "
                          "the target a scan-like copy of frame b in its own frame; learned models decode "
                          "`(1 - t) z_A + t z_scan` on the rest pose, the baselines go from frame a toward frame a "
                          "registered onto the aligned scan (`nricp_sumner`). Inner frames against the generator's.",
    "scan_local": "Correspondence-free, the paper's scan local interpolation. Each partial pose: a masked edit of the "
                  "rest pose toward a scan-like copy of the full pose, under the binary mask of the named parts; "
                  "baselines (masked linear, masked Jacobian, local ARAP) toward the rest pose registered onto the "
                  "aligned scan. Against the partial pose (RMS/diag) and its surface (CD, HD).",
    "local_binary": "Oracle (the full target given in correspondence). The partial poses under the binary mask of "
                    "the named parts (faces whose three vertices are labelled with one of them: what a user "
                    "paints); the primary local row. The soft mask is the `local` section.",
    "reconstruction": "The test poses decoded from their codes (learned models) or reached by ARAP from "
                      "sparse handles on the target; `linear` and `jacobian_interp` would return the target.",
    "interpolation": "Every in-between frame of every named motion, against the generator's frames: each run "
                     "of frames along which the pose parameters change linearly (keyframe to keyframe where the "
                     "dataset lists keyframes: the default data's staggered paths) is one problem from its "
                     "first to its last frame. Learned models decode `(1 - t) z_A + t z_B` on the rest pose; "
                     "the baselines deform A towards B. Edge and area change are against the rest pose "
                     "(`ground_truth`: the generator's own).",
    "local": "Oracle, the second local row: the dataset's ground-truth partial poses with the soft mask (the moved "
             "parts' skinning weight carried to faces), the target the full pose given in correspondence; the result "
             "is compared with the partial pose. The "
             "partial pose keeps the parents of the moved parts at rest, while in the full target the region "
             "also carries its parents' motion (a finger, the wrist's): every method transfers the region as "
             "the target has it and pays for that difference, which is why doing nothing (`identity`) can "
             "score better on a part whose parent moves a lot.",
    "scan": "Oracle. The dataset's scans (another meshing of the posed surface with noise and holes: the corruption "
            "the training saw), aligned back with their stored rigid map (an oracle alignment), as targets, scored "
            "by CD and HD to the true posed surface (`input`: the scan itself). ARAP gets oracle landmarks: its "
            "handles go to the scan points closest to their true positions, which the learned models do not get.",
    "remesh_code": "Code change from remeshing a test pose over the mean code change between test poses "
                   "(`subdivided`: libigl's midpoint upsample; `remeshed`: upsampled and decimated back to the "
                   "same face count; `scan`: the pose's scan), and the RMS/diag of the decode of the "
                   "remeshed pose's code.",
    "normal_ablation": "Normals of the in-between frames of `interpolation`, with and without the normal term "
                       "of the loss.",
}

_HEADER = {
    "rms_over_diag": "RMS/diag", "rms_over_diag_as_solved": "RMS/diag as solved", "mse": "MSE", "cosd": "cosd",
    "chamfer": "CD/diag", "hausdorff": "HD/diag", "chamfer_as_solved": "CD/diag as solved",
    "hausdorff_as_solved": "HD/diag as solved", "edge_distortion": "edge change", "area_distortion": "area change",
    "locality": "locality", "code_ratio": "code ratio", "normal_angle": "normal angle (deg)",
    "mse_as_solved": "MSE as solved",
}


# ------------------------------------------------------------------------------ what to run


def families(checkpoint_dir=None) -> list[str]:
    """Names of the PaNDaS checkpoints in the folder (default the shipped one) that are families,
    not companions of one."""
    folder = Path(CHECKPOINT_DIR if checkpoint_dir is None else checkpoint_dir)
    names = sorted(p.stem for p in folder.glob("*.pt"))
    companion = {pattern.format(family=f) for f in names for pattern in COMPANIONS.values()}
    order = {f: i for i, f in enumerate(SYNTHETIC)}
    return sorted((n for n in names if n not in companion), key=lambda n: (order.get(n, len(order)), n))


def dataset_command(family: str, out: Path, checkpoint_dir=None, n: int = EVAL_DATA["n"],
                    seed: int = EVAL_DATA["seed"]) -> list[str]:
    """The command that writes ``family``'s evaluation dataset to ``out`` (see the module docstring);
    another family's is read from ``checkpoint_dir/metrics.json`` (default ``docs/metrics.json``).

    Raises:
        ValueError: a family that is neither a data_synth family nor recorded with a dataset command.
    """
    if family in EVAL_REMESH:
        e = EVAL_DATA
        return [sys.executable, "-m", "data_synth", "make", "--family", family, "--n", str(n), "--seed", str(seed),
                "--holdout-identities", str(e["holdout_identities"]), "--holdout-poses", str(e["holdout_poses"]),
                "--scans", str(e["scans"]), "--partial-targets", str(e["partial_targets"]),
                "--remeshed-faces", str(EVAL_REMESH[family]),
                "--out", str(out), "--quiet"]
    if family in SYNTHETIC:
        return [sys.executable, "-m", "data_synth", "make", "--family", family, "--n", "40", "--seed", str(seed),
                "--out", str(out), "--quiet"]
    table = None if checkpoint_dir is None else Path(checkpoint_dir) / "metrics.json"
    try:
        entry = recorded_metrics(family, table)
    except (FileNotFoundError, KeyError):
        entry = {}
    cmd = entry.get("dataset_command")
    if not cmd:
        raise ValueError(f"no evaluation dataset for {family!r}: not a data_synth family and no dataset_command "
                         f"for it in {table or 'docs/metrics.json'}")
    words = shlex.split(cmd)
    return [sys.executable if w == "python" else (str(out) if w == "DIR" else w) for w in words]


# ---------------------------------------------------------------------------------- tables


def _fmt(metric: str, v: float) -> str:
    if metric in _PERCENT:
        return f"{100 * v:.2f}%"
    if metric in ("mse", "mse_as_solved"):
        return f"{v:.2e}"
    if metric == "normal_angle":
        return f"{v:.2f}"
    return f"{v:.4f}"


def _by(records):
    out: dict = {}
    for r in records:
        out.setdefault(r["experiment"], {}).setdefault(r["method"], {})[r["metric"]] = r["value"]
    return out


def _table(rows: dict, columns, first="method", interval=None, exact=()) -> list[str]:
    """A markdown table of ``rows`` (method -> metric -> value); ``interval``: ``(metric, method ->
    bootstrap interval)`` adds a column with the 95% interval of that metric; methods in ``exact``
    are labelled "exact by construction"."""
    cols = [c for c in columns if any(c in v for v in rows.values())]
    extra = [] if interval is None else [f"{_HEADER[interval[0]]} 95% interval"]
    lines = ["| " + " | ".join([first] + [_HEADER.get(c, c) for c in cols] + extra) + " |",
             "| " + " | ".join(["---"] + ["---:"] * (len(cols) + len(extra))) + " |"]
    for name in [m for m in ORDER if m in rows] + sorted(set(rows) - set(ORDER)):
        v = rows[name]
        label = f"`{name}`" + (f" ({EXACT_WHERE[name]})" if name in exact else "")
        cells = [_fmt(c, v[c]) if c in v else "" for c in cols]
        if interval is not None:
            c = interval[1].get(name)
            cells.append("" if c is None else f"[{_fmt(interval[0], c[1])}, {_fmt(interval[0], c[2])}] (n = {c[3]})")
        lines.append("| " + " | ".join([label] + cells) + " |")
    return lines


def _subset_table(details, experiment, metric) -> list[str]:
    rows: dict = {}
    subsets: list = []
    for d in details:
        if d["experiment"] == experiment and d["metric"] == metric:
            rows.setdefault(d["method"], {})[d["subset"]] = d["value"]
            if d["subset"] not in subsets:
                subsets.append(d["subset"])
    if not rows:
        return []
    lines = ["| method | " + " | ".join(subsets) + " |", "| --- |" + " ---: |" * len(subsets)]
    for name in [m for m in ORDER if m in rows] + sorted(set(rows) - set(ORDER)):
        lines.append(f"| `{name}` | " + " | ".join(_fmt(metric, rows[name][s]) if s in rows[name] else ""
                                                   for s in subsets) + " |")
    return lines


# --------------------------------------------------------------------------------- figures


def _grid(panels, path: Path, ncols: int, size=2.2, title=None, vmax=None):
    """Save a PNG grid of meshes: ``panels`` is a list of ``(V, F, c, label)`` (``c`` per-vertex
    scalars drawn with one colour scale from 0 to ``vmax``, or an RGB colour, or None)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from pandas_nb.viz.static import draw

    nrows = int(np.ceil(len(panels) / ncols))
    height = size * nrows + (0.6 if title else 0.2)
    fig = Figure(figsize=(size * ncols, height), dpi=100, facecolor="white")
    axes = [fig.add_subplot(nrows, ncols, i + 1) for i in range(nrows * ncols)]
    for ax, (V, F, c, label) in zip(axes, panels):
        scalar = c is not None and np.ndim(c) == 1
        draw(ax, V, F, c, cmap="magma_r", vmin=0.0 if scalar else None, vmax=vmax if scalar else None, title=label)
    for ax in axes[len(panels):]:
        ax.set_axis_off()
    used = axes[:len(panels)]
    half = max(max(np.diff(ax.get_xlim())[0], np.diff(ax.get_ylim())[0]) for ax in used) / 2
    for ax in used:
        cx, cy = np.mean(ax.get_xlim()), np.mean(ax.get_ylim())
        ax.set_xlim(cx - half, cx + half)
        ax.set_ylim(cy - half, cy + half)
    if title:
        fig.suptitle(title, fontsize=11, y=1 - 0.12 / height)
    fig.subplots_adjust(left=0.01, right=0.99, bottom=0.01, top=1 - (0.55 if title else 0.2) / height, wspace=0.02,
                        hspace=0.25)
    FigureCanvasAgg(fig)
    fig.savefig(path, format="png", dpi=100, facecolor="white")


def _err(X, T):
    return np.linalg.norm(X - X.mean(0) - (T - T.mean(0)), axis=1)


def _methods_in(d: dict) -> list:
    return [m for m in ORDER if m in d] + sorted(set(d) - set(ORDER))


def _figures(family: str, ev, F, folder: Path) -> dict:
    """One PNG per experiment; returns experiment -> file name."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    out = {}
    ex = ev.examples
    if ex.get("reconstruction"):
        e = ex["reconstruction"]
        T = e["target"]
        errs = {m: _err(X, T) for m, X in e["methods"].items()}
        vmax = float(np.percentile(np.concatenate(list(errs.values())), 99))
        panels = [(T, F, None, "target")] + [(X - X.mean(0) + T.mean(0), F, errs[m], m) for m, X in
                                             ((m, e["methods"][m]) for m in _methods_in(e["methods"]))]
        name = f"{family}_reconstruction.png"
        _grid(panels, folder / name, min(len(panels), 5), title=f"{family}: reconstruction of a test pose, colour = vertex "
              f"error (0 to {vmax:.3g})", vmax=vmax)
        out["reconstruction"] = name
    if ex.get("interpolation"):
        e = ex["interpolation"]
        gts, ts = e["ground_truth"], e["t"]
        pick = np.unique(np.linspace(0, len(ts) - 1, min(4, len(ts))).round().astype(int))
        methods = [m for m in _methods_in(e["methods"])]
        vmax = float(np.percentile(np.concatenate([_err(e["methods"][m][k], gts[k]) for m in methods for k in pick]), 99))
        panels = []
        for m in ["ground_truth"] + methods:
            for k in pick:
                if m == "ground_truth":
                    panels.append((gts[k], F, None, f"truth t={ts[k]:.2f}"))
                else:
                    X = e["methods"][m][k]
                    panels.append((X - X.mean(0) + gts[k].mean(0), F, _err(X, gts[k]), f"{m} t={ts[k]:.2f}"))
        name = f"{family}_interpolation.png"
        _grid(panels, folder / name, len(pick), title=f"{family}: motion '{e['motion']}' frames {e['segment'][0]} to "
              f"{e['segment'][1]}, colour = vertex error (0 to {vmax:.3g})", vmax=vmax)
        out["interpolation"] = name
    if ex.get("local"):
        e = ex["local"]
        GT = e["ground_truth"]
        methods = [m for m in _methods_in(e["methods"])]
        errs = {m: np.linalg.norm(e["methods"][m] - GT, axis=1) for m in methods}
        vmax = float(np.percentile(np.concatenate(list(errs.values())), 99))
        from pandas_nb.baselines import vertex_weights

        w = vertex_weights(F, e["mask"], len(GT))[:, None]
        mask_rgb = (1 - w) * np.array([0.92, 0.9, 0.82]) + w * np.array([0.25, 0.45, 0.9])
        panels = [(e["target"], F, None, "full target"), (GT, F, mask_rgb, "truth (blue: mask)")]
        panels += [(e["methods"][m], F, errs[m], m) for m in methods]
        name = f"{family}_local.png"
        _grid(panels, folder / name, min(len(panels), 5), title=f"{family}: partial pose '{e['item']}', colour = "
              f"vertex error as solved (0 to {vmax:.3g})", vmax=vmax)
        out["local"] = name
    if ex.get("scan_local"):
        e = ex["scan_local"]
        GT = e["ground_truth"]
        Vs, Fs = e["scan"]
        methods = [m for m in _methods_in(e["methods"])]
        errs = {m: np.linalg.norm(e["methods"][m] - GT, axis=1) for m in methods}
        vmax = float(np.percentile(np.concatenate(list(errs.values())), 99))
        from pandas_nb.baselines import vertex_weights

        w = vertex_weights(F, e["mask"], len(GT))[:, None]
        mask_rgb = (1 - w) * np.array([0.92, 0.9, 0.82]) + w * np.array([0.25, 0.45, 0.9])
        panels = [(Vs, Fs, None, "scan, own frame"), (GT, F, mask_rgb, "truth (blue: mask)")]
        panels += [(e["methods"][m], F, errs[m], m) for m in methods]
        name = f"{family}_scan_local.png"
        _grid(panels, folder / name, min(len(panels), 5), title=f"{family}: masked edit '{e['item']}' toward a scan in "
              f"its own frame, colour = vertex error as solved (0 to {vmax:.3g})", vmax=vmax)
        out["scan_local"] = name
    if ex.get("scan"):
        e = ex["scan"]
        GT = e["ground_truth"]
        Vs, Fs = e["scan"]
        methods = [m for m in _methods_in(e["methods"])]
        errs = {m: _err(e["methods"][m], GT) for m in methods}
        vmax = float(np.percentile(np.concatenate(list(errs.values())), 99))
        panels = [(Vs, Fs, None, "scan (aligned)"), (GT, F, None, "truth")]
        panels += [(e["methods"][m] - e["methods"][m].mean(0) + GT.mean(0), F, errs[m], m) for m in methods]
        name = f"{family}_scan.png"
        _grid(panels, folder / name, min(len(panels), 5), title=f"{family}: a scan as the target, colour = vertex "
              f"error (0 to {vmax:.3g})", vmax=vmax)
        out["scan"] = name
    for exp, metric, label in (("remesh_code", "code_ratio", "code change from remeshing / between poses"),
                               ("normal_ablation", "normal_angle", "normal angle error of in-between frames (deg)")):
        rows: dict = {}
        for d in ev.details:
            if d["experiment"] == exp and d["metric"] == metric:
                rows.setdefault(d["subset"], {})[d["method"]] = d["value"]
        if not rows:
            continue
        fig = Figure(figsize=(7.0, 3.0), dpi=100, facecolor="white")
        ax = fig.add_subplot(1, 1, 1)
        subsets = list(rows)
        methods = [m for m in ORDER if any(m in r for r in rows.values())]
        width = 0.8 / max(1, len(methods))
        for i, m in enumerate(methods):
            ax.bar(np.arange(len(subsets)) + i * width, [rows[s].get(m, np.nan) for s in subsets], width, label=m)
        ax.set_xticks(np.arange(len(subsets)) + 0.4 - width / 2)
        ax.set_xticklabels(subsets)
        ax.set_ylabel(label, fontsize=9)
        ax.set_title(f"{family}: {exp}", fontsize=10)
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3, axis="y")
        fig.tight_layout()
        FigureCanvasAgg(fig)
        name = f"{family}_{exp}.png"
        fig.savefig(folder / name, format="png", dpi=100, facecolor="white")
        out[exp] = name
    return out


# ------------------------------------------------------------------------------ intervals


def bootstrap_interval(values, n: int = BOOTSTRAP["n"], seed: int = BOOTSTRAP["seed"],
                       level: float = BOOTSTRAP["level"]):
    """``(mean, low, high, count)`` of the finite ``values``: the mean and its percentile bootstrap
    interval (``n`` resamples of the items with replacement, ``seed``), or ``None`` without values.

    >>> m, lo, hi, k = bootstrap_interval([1.0, 2.0, 3.0, 4.0])
    >>> m, k, lo < m < hi
    (2.5, 4, True)
    """
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], dtype=np.float64)
    if v.size == 0:
        return None
    means = v[np.random.default_rng(seed).integers(0, v.size, (int(n), v.size))].mean(1)
    lo, hi = np.quantile(means, [(1 - level) / 2, 1 - (1 - level) / 2])
    return float(v.mean()), float(lo), float(hi), int(v.size)


def verdict(ours, theirs) -> str:
    """``"holds"`` when the interval ``ours`` lies below ``theirs`` (lower is better), ``"fails"``
    when it lies above, ``"tie"`` when they overlap (``(mean, low, high, ...)`` each).

    >>> verdict((1, 0.9, 1.1), (2, 1.8, 2.2)), verdict((2, 1.8, 2.2), (1, 0.9, 1.1)), verdict((1, 0.8, 1.3), (1.2, 1.1, 1.4))
    ('holds', 'fails', 'tie')
    """
    if ours[2] < theirs[1]:
        return "holds"
    if theirs[2] < ours[1]:
        return "fails"
    return "tie"


def _group_of(subset: str, holdout) -> str:
    k = int(subset.rsplit("@id", 1)[1]) if "@id" in subset else 0
    return "held-out" if k in holdout else "training"


def item_values(ev, experiment: str, method: str, metric: str, group: str | None = None, subset=None) -> list:
    """Per-item values of one method and metric in an evaluation's ``items``, optionally only of
    identity ``group`` (``"training"`` or ``"held-out"``) or of the subsets ``subset(name) -> bool``."""
    it = (ev.items if hasattr(ev, "items") else ev["items"]).get(experiment, {}).get(method)
    if not it or metric not in it:
        return []
    holdout = set((ev.settings if hasattr(ev, "settings") else ev["settings"]).get("holdout_identities", []))
    return [v for v, sub in zip(it[metric], it["subset"]) if v is not None
            and (group is None or _group_of(sub, holdout) == group) and (subset is None or subset(sub))]


def _ci(ev, exp, method, metric, group=None, subset=None):
    return bootstrap_interval(item_values(ev, exp, method, metric, group, subset))


def _fmt_ci(metric, c) -> str:
    return "" if c is None else f"{_fmt(metric, c[0])} [{_fmt(metric, c[1])}, {_fmt(metric, c[2])}]"


#: the paper's comparisons (Besnier et al., CVPR 2026): (claim, experiment, metric, other method,
#: subset rule); the subset rule ``"largest turn"`` keeps the motion with the largest turn
CLAIMS = (
    ("holistic interpolation toward a scan: PaNDaS beats NJF", "scan_interpolation", "rms_over_diag_as_solved",
     "njf", None),
    ("holistic interpolation (oracle: registered targets): PaNDaS beats NJF", "interpolation",
     "rms_over_diag_as_solved", "njf", None),
    ("large motions (the motion with the largest turn), toward a scan: PaNDaS beats NJF", "scan_interpolation",
     "rms_over_diag_as_solved", "njf", "largest turn"),
    ("large motions, toward a scan: PaNDaS beats Jacobian interpolation on the registered scan", "scan_interpolation",
     "rms_over_diag_as_solved", "jacobian_interp", "largest turn"),
    ("local interpolation toward a scan: PaNDaS beats local ARAP", "scan_local", "rms_over_diag_as_solved", "arap",
     None),
    ("local interpolation (oracle target, binary mask): PaNDaS beats local ARAP", "local_binary",
     "rms_over_diag_as_solved", "arap", None),
    ("scan local interpolation, CD: PaNDaS beats NJF", "scan_local", "chamfer_as_solved", "njf", None),
    ("scan local interpolation, CD: PaNDaS beats ARAP", "scan_local", "chamfer_as_solved", "arap", None),
    ("scan local interpolation, HD: PaNDaS beats NJF", "scan_local", "hausdorff_as_solved", "njf", None),
    ("scan local interpolation, HD: PaNDaS beats ARAP", "scan_local", "hausdorff_as_solved", "arap", None),
    ("the normal term improves the normals of in-between frames", "normal_ablation", "cosd",
     "pandas_no_normal", None),
    ("the spectral aggregator is more robust to remeshing than mean pooling", "remesh_code", "code_ratio",
     "pandas_meanpool", "by kind"),
    ("the spectral aggregator is more robust to remeshing than max pooling", "remesh_code", "code_ratio",
     "pandas_maxpool", "by kind"),
)


def paired_differences(ev, experiment: str, ours: str, other: str, metric: str, subset=None) -> list:
    """Per-item ``ours - other`` of one metric over the items both methods scored (the experiment's
    items are the same inputs for every method, in the same order; ``ValueError`` if their subset
    labels differ), optionally only of the subsets ``subset(name) -> bool``."""
    items = (ev.items if hasattr(ev, "items") else ev["items"]).get(experiment, {})
    a, b = items.get(ours), items.get(other)
    if not a or not b or metric not in a or metric not in b:
        return []
    if a["subset"] != b["subset"]:
        raise ValueError(f"{experiment}: {ours} and {other} scored different items; no paired difference")
    return [x - y for x, y, sub in zip(a[metric], b[metric], a["subset"])
            if x is not None and y is not None and (subset is None or subset(sub))]


def paired_verdict(diff) -> str:
    """``"holds"`` when the interval of the mean paired difference ``(mean, low, high, ...)`` of
    PaNDaS minus the other method lies below 0, ``"fails"`` above 0, ``"tie"`` when it holds 0.

    >>> paired_verdict((-0.6, -0.8, -0.4, 96)), paired_verdict((0.1, 0.05, 0.2, 36)), paired_verdict((0.0, -0.1, 0.1, 9))
    ('holds', 'fails', 'tie')
    """
    if diff[2] < 0:
        return "holds"
    if diff[1] > 0:
        return "fails"
    return "tie"


def free_track_standing(evals: dict) -> list[str]:
    """Issue 20's question for each family and correspondence-free interpolation experiment: is
    PaNDaS ahead of every method given the same input, item for item? A line per family and
    experiment naming the methods it is not ahead of (paired verdict *tie* or *fails* on the
    primary metric, with the paired difference); computed, so a retrain cannot leave it false."""
    lines = []
    for fam, ev in evals.items():
        for exp in ("scan_interpolation", "scan_local"):
            metric = PRIMARY[exp]
            methods = [m for m in _methods_in(ev.items.get(exp, {}))
                       if m not in ("pandas", "identity", "input", "ground_truth", "registration")]
            if "pandas" not in ev.items.get(exp, {}) or not methods:
                continue
            behind = []
            for m in methods:
                d = bootstrap_interval(paired_differences(ev, exp, "pandas", m, metric))
                v = None if d is None else paired_verdict(d)
                if v not in (None, "holds"):
                    behind.append(f"`{m}` ({v}: {_fmt_signed(metric, d[0])} "
                                  f"[{_fmt_signed(metric, d[1])}, {_fmt_signed(metric, d[2])}])")
            head = f"- {fam}, {exp} ({_HEADER[metric]}, {len(methods)} other methods): "
            lines.append(head + ("PaNDaS's mean paired difference is below 0 against every one (paired verdict "
                                 "*holds*)." if not behind else "PaNDaS's mean paired difference is not below 0 "
                                 "against " + ", ".join(behind) + "; against the others it is."))
    if not lines:
        return []
    return ["Is PaNDaS ahead of every method given the same input? The mean paired differences (PaNDaS minus "
            "the other, item by item, with 95% intervals) on each correspondence-free interpolation experiment; "
            "the claims table gives, for its rows, the share of items on which PaNDaS is lower:", ""] + lines + [""]


def _fmt_signed(metric: str, v: float) -> str:
    return ("+" if v >= 0 else "-") + _fmt(metric, abs(v))


def claims_table(evals: dict, turns: dict) -> list[str]:
    """The claims table: one row per claim, family and subset, PaNDaS and the other method with
    their 95% intervals and the verdict of :func:`verdict`, then the mean paired difference (PaNDaS
    minus the other, item by item) with its interval, the verdict of :func:`paired_verdict` and the
    share of items where PaNDaS is lower (all computed here, never written by hand)."""
    L = ["| claim | family | items | PaNDaS | other | verdict | paired difference | paired verdict | PaNDaS lower on |",
         "| --- | --- | --- | ---: | ---: | --- | ---: | --- | ---: |"]
    for text, exp, metric, other, rule in CLAIMS:
        for fam, ev in evals.items():
            subsets = [("all", None)]
            if rule == "largest turn":
                t = turns.get(fam, {})
                if not t:
                    continue
                big = max(t, key=t.get)
                subsets = [(f"{big} ({t[big]:.0f} deg)", lambda sub, big=big: sub.split("@")[0] == big)]
            elif rule == "by kind":
                kinds = list(dict.fromkeys(ev.items.get(exp, {}).get("pandas", {}).get("subset", [])))
                subsets += [(k, lambda sub, k=k: sub == k) for k in kinds]
            for label, sel in subsets:
                a, b = _ci(ev, exp, "pandas", metric, subset=sel), _ci(ev, exp, other, metric, subset=sel)
                if a is None or b is None:
                    continue
                diffs = paired_differences(ev, exp, "pandas", other, metric, subset=sel)
                d = bootstrap_interval(diffs)
                paired = ("| | |" if d is None else
                          f"| {_fmt_signed(metric, d[0])} [{_fmt_signed(metric, d[1])}, {_fmt_signed(metric, d[2])}] | "
                          f"**{paired_verdict(d)}** | {np.mean(np.asarray(diffs) < 0):.0%} of {d[3]} |")
                L.append(f"| {text} ({_HEADER[metric]}) | {fam} | {label}, n = {a[3]} | {_fmt_ci(metric, a)} | "
                         f"`{other}` {_fmt_ci(metric, b)} | **{verdict(a, b)}** " + paired)
    return L


def _group_table(ev, exp) -> list[str]:
    """The primary metric of ``exp`` per method, training and held-out identities apart, with intervals."""
    metric = PRIMARY[exp]
    methods = _methods_in(ev.items.get(exp, {}))
    groups = [g for g in ("training", "held-out") if any(item_values(ev, exp, m, metric, g) for m in methods)]
    if len(groups) < 2:
        return []
    L = [f"{_HEADER[metric]} with 95% intervals, training identity and held-out identities apart:", "",
         "| method | " + " | ".join(f"{g} identities" for g in groups) + " |", "| --- |" + " ---: |" * len(groups)]
    for m in methods:
        cells = [_ci(ev, exp, m, metric, g) for g in groups]
        if all(c is None for c in cells):
            continue
        L.append(f"| `{m}` | " + " | ".join(_fmt_ci(metric, c) + (f" (n = {c[3]})" if c else "") for c in cells) + " |")
    return L + [""]


# ------------------------------------------------------------------------------ the prose


def _get(res, exp, method, metric):
    return res.get(exp, {}).get(method, {}).get(metric)


def _losses(evals: dict) -> list[str]:
    """Where another method is ahead of PaNDaS on an experiment's primary metric: beyond the
    intervals, or a tie."""
    lines = []
    for fam, ev in evals.items():
        res = _by(ev.results)
        for exp in TRACKS["free"] + TRACKS["oracle"]:
            metric = PRIMARY[exp]
            p = _ci(ev, exp, "pandas", metric)
            if p is None:
                continue
            better = []
            for m in _methods_in(res.get(exp, {})):
                if m in ("pandas", "identity", "input", "ground_truth"):
                    continue
                c = _ci(ev, exp, m, metric)
                if c is not None and c[0] < p[0]:
                    gap = ""
                    if _fmt(metric, c[0]) == _fmt(metric, p[0]):      # equal at the table's digits: say by how much
                        by = 100 * (p[0] - c[0]) if metric in _PERCENT else p[0] - c[0]
                        gap = ", lower by " + (f"{by:.4f}" if by >= 5e-5 else "less than 0.0001") + (
                            " points" if metric in _PERCENT else "")
                    better.append(f"`{m}` {_fmt(metric, c[0])} ({'ahead beyond the intervals' if verdict(c, p) == 'holds' else 'tie'}{gap})")
            if better:
                track = "correspondence-free" if exp in TRACKS["free"] else "oracle"
                lines.append(f"- {fam}, {exp} ({track}, {_HEADER[metric]}): PaNDaS {_fmt(metric, p[0])}; lower: "
                             + ", ".join(better) + ".")
    return lines or ["- none on the primary metrics."]


def cd_below_doing_nothing(evals: dict) -> list[str]:
    """The page's note on CD: each family and experiment where doing nothing (``identity``) has a
    lower CD as solved than PaNDaS, with both methods' CD with the translation removed and RMS/diag
    as solved beside it, split by whether PaNDaS is lower once the translation is removed; empty
    when there is none."""
    placed, both = [], []
    for fam, ev in evals.items():
        res = _by(ev.results)
        for exp, per in res.items():
            i, p = per.get("identity", {}), per.get("pandas", {})
            if not ("chamfer_as_solved" in i and "chamfer_as_solved" in p and i["chamfer_as_solved"] < p["chamfer_as_solved"]):
                continue
            parts = [f"as solved {_fmt('chamfer', i['chamfer_as_solved'])} against PaNDaS's "
                     f"{_fmt('chamfer', p['chamfer_as_solved'])}"]
            if "chamfer" in i and "chamfer" in p:
                parts.append(f"translation removed {_fmt('chamfer', i['chamfer'])} against {_fmt('chamfer', p['chamfer'])}")
            if "rms_over_diag_as_solved" in i and "rms_over_diag_as_solved" in p:
                parts.append(f"RMS/diag as solved {_fmt('rms_over_diag', i['rms_over_diag_as_solved'])} against "
                             f"{_fmt('rms_over_diag', p['rms_over_diag_as_solved'])}")
            text = f"{fam} `{exp}` (doing nothing: " + "; ".join(parts) + ")"
            (placed if "chamfer" in i and "chamfer" in p and p["chamfer"] < i["chamfer"] else both).append(text)
    L = []
    if placed:
        L.append("- **CD can score doing nothing below PaNDaS.** CD depends on where a result is placed as well as "
                 "on its shape: a decode keeps the source's vertex mean as solved (under a mask, the untouched "
                 "vertices'), so where a motion moves the ground truth's mean (a jaw opening) the decode's unmoved "
                 "parts are offset by that shift, while the unchanged source leaves them in place; with the "
                 "translation removed it is the unchanged source that is moved. Where the faces' motions are small "
                 "against the diagonal, that offset can be as large as the CD differences between methods. Doing "
                 "nothing (`identity`) has a lower CD than PaNDaS as solved and a higher one with the translation "
                 "removed in: " + "; ".join(placed) + ". Read those CD columns as placement as much as shape; "
                 "RMS/diag, vertex for vertex, is the primary number.")
    if both:
        L.append("- Doing nothing (`identity`) has a lower CD than PaNDaS as solved, and no higher one with the "
                 "translation removed, in: " + "; ".join(both) + ". There PaNDaS's decode is not closer to the "
                 "ground-truth surface than the unchanged source, whatever the placement.")
    return L


def max_turn(ds) -> dict:
    """Per named motion, the largest rotation (degrees) of a face relative to the rest pose over its
    frames: the polar rotation of the face's Jacobian (180 at most, the shortest arc)."""
    from scipy.spatial.transform import Rotation

    from pandas_nb.baselines import polar
    from pandas_nb.mesh import face_normals
    from pandas_nb.poisson import PoissonSolver

    S, F = ds.source, ds.F
    solver = PoissonSolver(S, F)
    nS = face_normals(S, F)
    out = {}
    for name, frames in ds.sequences.items():
        J = solver.jacobians(frames) + np.einsum("kmi,mj->kmij", np.stack([face_normals(X, F) for X in frames]), nS)
        R = polar(J.reshape(-1, 3, 3))[0]
        out[name] = float(np.degrees(np.linalg.norm(Rotation.from_matrix(R).as_rotvec(), axis=1).max()))
    return out


def _exact(details_by_family: dict, turns: dict) -> list[str]:
    lines = [
        "- `linear` and `jacobian_interp` are given the registered target: at `t = 1` they return it "
        "(Jacobian interpolation up to the Poisson fit, exact for a field of gradients), so they are not "
        "scored on `reconstruction`.",
        "- `linear` and `arap` leave the unmasked region exactly in place (`locality` 0): the one by its "
        "per-vertex weights, the other by fixing those vertices. Their locality is true by construction; "
        "what they are scored on is the error against the partial pose.",
        "- `jacobian_interp` would be exact by construction on skinning with rigid parts wherever each part "
        "turns about a fixed axis at a constant rate and by less than 180 degrees (data_synth's rigid control "
        "family, not used here): it interpolates each face's rotation along the shortest arc, so where a face "
        "turns by 180 degrees or more it goes the wrong way round. On this page's hand and body the joints start "
        "and stop at different times and the flesh bulges with the angles, so it is not exact, except on motions "
        "whose moving joints lie at one depth. `linear` is exact along a single blendshape or displacement deformer (a motion "
        "that moves every vertex on a straight line at constant speed); the ICT face's expressions are "
        "blendshapes. Per motion of identity 0, RMS/diag of the in-between frames with the translation removed "
        "(as solved, the Poisson solve's placement adds to it) and the largest turn of a face:",
    ]
    for fam, det in details_by_family.items():
        per = {}
        for d in det:
            if (d["experiment"] == "interpolation" and d["metric"] == "rms_over_diag"
                    and d["method"] in ("jacobian_interp", "linear") and d["subset"].split("@")[-1] in (d["subset"], "id0")):
                per.setdefault(d["subset"].split("@")[0], {})[d["method"]] = d["value"]
        if per:
            cells = [f"{k} (turn {turns.get(fam, {}).get(k, float('nan')):.0f} deg): Jacobian "
                     f"{_fmt('rms_over_diag', v.get('jacobian_interp', np.nan))}, linear {_fmt('rms_over_diag', v.get('linear', np.nan))}"
                     for k, v in per.items()]
            lines.append(f"  - {fam}: " + "; ".join(cells) + ".")
    return lines


def _run_dataset_command(cmd: list[str]) -> None:
    """Write an evaluation dataset: a ``data_synth`` command in this process, another tool's command
    as a process."""
    if cmd[1:3] == ["-m", "data_synth"]:
        status = data_synth_main(cmd[3:])
        if status != 0:
            raise ValueError(f"`{' '.join(cmd)}` failed (exit {status})")
    else:
        subprocess.run(cmd, check=True)


def _family_models(fam: str, checkpoint_dir=None) -> dict:
    """method -> checkpoint path of a family: its PaNDaS model and the companions found beside it
    (the shipped folder's companions are in ``experiments/checkpoints/``)."""
    ck_dir = Path(CHECKPOINT_DIR if checkpoint_dir is None else checkpoint_dir)
    models = {"pandas": ck_dir / f"{fam}.pt"}
    models.update(companion_checkpoints(fam, COMPANION_DIR if checkpoint_dir is None else ck_dir)[0])
    return models


@dataclass
class _Family:
    """What the page shows of one family: its evaluation, the records by experiment and method,
    the figures, the dataset command, the evaluation time and the largest turn of each motion."""

    evaluation: object
    results: dict
    figures: dict
    data_command: str
    seconds: float
    turns: dict


def build(out: Path, checkpoint_dir=None, only=None, work: Path = Path("runs/results-data"), progress: bool = True,
          settings: EvalSettings | None = None, experiments=None) -> Path:
    """Regenerate the results page ``out`` (and its figures in ``out`` without suffix).

    Args:
        out: the markdown file (``docs/results.md``).
        checkpoint_dir: where the models and their companions are (default: the shipped folder, and
            the companions in ``experiments/checkpoints/``).
        only: restrict to these families.
        work: folder for the generated evaluation datasets.
        settings: :class:`pandas_nb.evaluate.EvalSettings` (default the evaluation's defaults).
        experiments: evaluate only these experiments and put them in place of the same experiments
            of each family's saved record (:func:`merge_records`: same models, data and settings,
            or an error); the page is then rewritten from the records (after a fix to one
            experiment, without running the others again).
    """
    if experiments is not None:
        return _rerun(out, checkpoint_dir, only, work, progress, settings, list(experiments))
    out = Path(out)
    folder = out.with_suffix("")
    folder.mkdir(parents=True, exist_ok=True)
    ck_dir = Path(CHECKPOINT_DIR if checkpoint_dir is None else checkpoint_dir)
    done, skipped = {}, {}
    for fam in (f for f in families(ck_dir) if only is None or f in only):
        data = Path(work) / f"{fam}-eval"
        try:
            cmd = dataset_command(fam, data, checkpoint_dir)
        except ValueError as err:
            skipped[fam] = str(err)
            continue
        if not (data / "dataset.json").exists():
            _run_dataset_command(cmd)
        models = _family_models(fam, checkpoint_dir)
        ds = load_dataset(data)
        t0 = time.perf_counter()
        ev = evaluate(models, ds, settings=settings, keep_examples=True, progress=progress)
        seconds = time.perf_counter() - t0
        shown = " ".join(["python"] + [("DIR" if w == str(data) else w) for w in cmd[1:] if w != "--quiet"])
        done[fam] = _Family(ev, _by(ev.results), _figures(fam, ev, ds.F, folder), shown, seconds, max_turn(ds))
        doc = ev.to_json()
        doc["timing"]["total_seconds"] = round(seconds, 1)
        _save_records(folder / f"{fam}.json", doc)
    out.write_text(_page(done, skipped, ck_dir, folder) + "\n")
    return out


def _rerun(out, checkpoint_dir, only, work, progress, settings, experiments) -> Path:
    out = Path(out)
    folder = out.with_suffix("")
    ck_dir = Path(CHECKPOINT_DIR if checkpoint_dir is None else checkpoint_dir)
    for fam in (f for f in families(ck_dir) if only is None or f in only):
        path = folder / f"{fam}.json"
        if not path.exists():
            raise FileNotFoundError(f"{path}: no saved record of {fam!r} to put the re-run experiments in; "
                                    "run python -m tools.results without --experiments first")
        old = json.loads(path.read_text())
        wanted = [e for e in experiments if e in old["settings"]["experiments"]]
        if not wanted:
            continue
        models = _family_models(fam, checkpoint_dir)
        ds = load_dataset(Path(work) / f"{fam}-eval")
        t0 = time.perf_counter()
        ev = evaluate(models, ds, experiments=wanted, settings=settings, keep_examples=True, progress=progress)
        doc = ev.to_json()
        doc["timing"]["total_seconds"] = round(time.perf_counter() - t0, 1)
        _save_records(path, merge_records(old, doc, wanted, time.strftime("%Y-%m-%d")))
        _figures(fam, ev, ds.F, folder)
    return rebuild_page(out, checkpoint_dir, None, work)


def merge_records(old: dict, new: dict, experiments, date: str) -> dict:
    """The saved evaluation record ``old`` with the experiments ``experiments`` taken from the
    evaluation ``new`` (results, per-subset details, items, timing, summaries); ``settings["rerun"]``
    records when and in how many seconds. Refused (``ValueError`` naming the difference) unless
    both were made with the same data (fingerprint), evaluation settings and checkpoints."""
    so, sn = old["settings"], new["settings"]
    checks = {"evaluation data": (so["data"].get("fingerprint"), sn["data"].get("fingerprint")),
              "evaluation settings": (so["evaluation"], sn["evaluation"])}
    for m, c in sn["checkpoints"].items():
        if m not in so["checkpoints"]:
            raise ValueError(f"method {m!r} is not in the saved record: evaluate every experiment again")
        checks[f"checkpoint of {m!r}"] = ({k: v for k, v in so["checkpoints"][m].items() if k != "path"},
                                          {k: v for k, v in c.items() if k != "path"})
    for what, (a, b) in checks.items():
        if a != b:
            raise ValueError(f"the {what} differ from the saved record's: evaluate every experiment again "
                             "(python -m tools.results without --experiments)")
    exps = set(experiments)
    doc = json.loads(json.dumps(old))
    for key in ("results", "details"):
        doc[key] = [r for r in old[key] if r["experiment"] not in exps] + [r for r in new[key] if r["experiment"] in exps]
    for key in ("items", "timing", "summaries"):
        part = {k: v for k, v in old.get(key, {}).items() if k not in exps}
        part.update({k: v for k, v in new.get(key, {}).items() if k in exps})
        if part or key in old:
            doc[key] = part
    doc["timing"]["total_seconds"] = old["timing"].get("total_seconds")
    doc["settings"]["skipped"] = {**{k: v for k, v in so.get("skipped", {}).items() if k not in exps},
                                  **{k: v for k, v in sn.get("skipped", {}).items() if k in exps}}
    doc["settings"]["rerun"] = {**so.get("rerun", {}),
                                **{e: {"date": date, "seconds": new["timing"].get("total_seconds")} for e in experiments}}
    return doc


#: the per-item metrics the page's intervals and claims use (the JSON keeps only these)
ITEM_METRICS = sorted(set(PRIMARY.values()) | {c[2] for c in CLAIMS})


def _save_records(path: Path, doc: dict) -> None:
    """Write an evaluation's JSON beside the page, its per-item values cut to :data:`ITEM_METRICS`
    and 6 significant digits, its per-subset ``details`` without the ``units``, ``translation`` and
    ``family`` that the ``results`` record of the same metric carries (the file stays small
    enough to keep in the repository)."""
    def short(v):
        return None if v is None else float(f"{v:.6g}")

    doc = dict(doc)
    doc["details"] = [{k: v for k, v in d.items() if k not in ("units", "translation", "family")}
                      for d in doc.get("details", [])]
    doc["items"] = {exp: {m: {"subset": it["subset"], **{k: [short(v) for v in it[k]] for k in ITEM_METRICS if k in it}}
                          for m, it in per.items()} for exp, per in doc.get("items", {}).items()}
    parts = []
    for key, value in doc.items():
        if key in ("results", "details"):           # one record a line
            body = "[\n" + ",\n".join(json.dumps(r, separators=(",", ":")) for r in value) + "\n]"
        elif key == "items":
            body = json.dumps(value, separators=(",", ":"))
        else:
            body = json.dumps(value, indent=1)
        parts.append(f"{json.dumps(key)}: {body}")
    path.write_text("{\n" + ",\n".join(parts) + "\n}\n")


def rebuild_page(out: Path, checkpoint_dir=None, only=None, work: Path = Path("runs/results-data")) -> Path:
    """Rewrite the page ``out`` from the records a previous :func:`build` saved beside it
    (``out/<family>.json``) and its figures, without evaluating again (after a change of the
    page's text or of its verdict rules). The evaluation datasets must still be in ``work``."""
    from pandas_nb.evaluate import Evaluation

    out = Path(out)
    folder = out.with_suffix("")
    ck_dir = Path(CHECKPOINT_DIR if checkpoint_dir is None else checkpoint_dir)
    done = {}
    for fam in (f for f in families(ck_dir) if only is None or f in only):
        path = folder / f"{fam}.json"
        if not path.exists():
            continue
        doc = json.loads(path.read_text())
        ev = Evaluation(doc["results"], doc["details"], doc["settings"], doc["timing"], {}, doc.get("summaries", {}),
                        doc.get("items", {}))
        data = Path(work) / f"{fam}-eval"
        cmd = dataset_command(fam, data, checkpoint_dir)
        shown = " ".join(["python"] + [("DIR" if w == str(data) else w) for w in cmd[1:] if w != "--quiet"])
        figures = {p.stem[len(fam) + 1:]: p.name for p in folder.glob(f"{fam}_*.png")}
        seconds = doc["timing"].get("total_seconds") or sum(t.get("wall", 0.0) for t in doc["timing"].values()
                                                            if isinstance(t, dict))
        done[fam] = _Family(ev, _by(ev.results), figures, shown, seconds, max_turn(load_dataset(data)))
    out.write_text(_page(done, {}, ck_dir, folder) + "\n")
    return out


def is_shipped(ck_dir) -> bool:
    """Whether ``ck_dir`` (``None``: the default) is the package's shipped checkpoint folder."""
    return ck_dir is None or Path(ck_dir).resolve() == CHECKPOINT_DIR.resolve()


#: the hand models trained with training seeds 0, 1, 2 by the same recipe (tools.make_checkpoints)
SEEDS = {"pandas": ("hand", "hand_seed1", "hand_seed2"), "njf": ("njf_hand", "njf_hand_seed1", "njf_hand_seed2")}


def seed_spread(ck_dir=None) -> str:
    """The page's sentence on training seeds: each model's test-pose error over seeds 0, 1, 2 from the
    checkpoint table (``ck_dir/metrics.json``, default ``docs/metrics.json``), its range, and whether
    PaNDaS's worst seed is below the NJF-style model's best (computed, so a retrain cannot leave it
    false)."""
    shipped = is_shipped(ck_dir)
    try:
        table = recorded_metrics(None, None if shipped else Path(ck_dir) / "metrics.json")
    except FileNotFoundError:
        table = {}
    parts, got = [], {}
    for method, names in SEEDS.items():
        v = [100 * table[n]["test"]["rms_over_diag_mean"] for n in names if n in table]
        if not v:
            continue
        got[method] = v
        missing = len(names) - len(v)
        parts.append(f"`{method}` " + " / ".join(f"{x:.2f}%" for x in v)
                     + (f" (range {max(v) - min(v):.2f} points)" if len(v) > 1 else "")
                     + (f", {missing} of its seeds not trained" if missing else ""))
    if not parts:
        return "- Only training seed 0 of each model is evaluated here (no checkpoint table records other seeds)."
    text = ("- Only training seed 0 of each model is evaluated here. Over training seeds 0, 1 and 2 of the hand "
            "recipe, test-pose RMS/diag from docs/metrics.json (details in docs/measured.md): " + "; ".join(parts) + ".")
    if len(got.get("pandas", ())) > 1 and len(got.get("njf", ())) > 1:
        if max(got["pandas"]) < min(got["njf"]):
            text += " Every PaNDaS seed is below every NJF-style seed."
        else:
            text += " The two models' seed ranges overlap: one seed does not order them."
    return text


def _page(done: dict, skipped: dict, ck_dir, folder) -> str:
    from pandas_nb.evaluate import SCAN_CORRUPTION, TRAINING_CORRUPTION

    by_family = {f: d.results for f, d in done.items()}
    details = {f: d.evaluation.details for f, d in done.items()}
    evals = {f: d.evaluation for f, d in done.items()}
    turns = {f: d.turns for f, d in done.items()}
    rel = folder.name
    shipped = is_shipped(ck_dir)
    c, tc = SCAN_CORRUPTION, TRAINING_CORRUPTION
    L = ["# Results: PaNDaS against its ablations, an NJF-style model and the baselines", "",
         "Generated by `python -m tools.results"
         + ("" if shipped else f" --checkpoint-dir {ck_dir}")
         + "`; do not edit by hand. Every number is a mean over the items of an experiment on a fresh "
           "dataset per family, with its 95% bootstrap interval where the table says so (the raw records and the "
           "per-item values are in "
         + ", ".join(f"[`{rel}/{f}.json`]({rel}/{f}.json)" for f in by_family) + "). Where two intervals "
           "overlap the verdict is *tie*. What each experiment and metric means is in `pandas_nb/evaluate/` and "
           "`pandas_nb/metrics.py`; in short:", "",
         "- **Two tracks.** *Correspondence-free* (`scan_*`, the paper's setting): every method gets the same "
         "input, the source mesh and a scan-like target in its own frame; nobody gets correspondences or "
         "landmarks. *Oracle* (the other experiments): the baselines get the target in correspondence, and on "
         "scans ARAP gets landmarks placed with the ground truth; these rows are labelled oracle.",
         "- **The correspondence-free targets.** A pose carried onto another meshing of the rest surface (the "
         "dataset's `remeshed/` variant at "
         + ", ".join(f"{f} {EVAL_REMESH[f]}" for f in evals if f in EVAL_REMESH)
         + f" faces), with Gaussian noise {c['noise']:g} of the diagonal, {c['holes']} holes of geodesic radius "
         f"{c['hole_radius']:g} of the diagonal, a rotation of up to {c['max_angle']:g} degrees about a random axis "
         f"and a shift of up to {c['max_shift']:g} of the diagonal. Training saw other corruptions: the hand's "
         f"augmentation used noise {tc['noise']:g}, {tc['holes']} holes of radius {tc['hole_radius']:g} on its "
         f"1250- and 2500-face variants, the face's on its 4000- and 8000-face variants; data_synth's scans (the oracle `scan` rows, and body and face training "
         f"data) are twice the template's faces, with the same noise and holes, up to {tc['max_angle']:g} degrees "
         f"and {tc['max_shift']:g} of the diagonal. Every method gets the target rigidly aligned onto the source by "
         "the project's trimmed ICP (`pandas_nb.align.rigid_align`). The learned models encode it with their "
         "own encoders; the baselines that need correspondences get them from the source registered non-rigidly "
         "onto it by trimesh's `registration.nricp_sumner` (default schedule, closest points on the target's "
         "vertices), then linear, Jacobian interpolation, ARAP or local ARAP toward that registered target "
         "(`registration`: the registered source itself).",
         "- **Scores.** *RMS/diag as solved* (the primary number), CD and HD as solved: against the ground truth on "
         "the source's connectivity, each method where its own output put it (learned models: the Poisson solve "
         "keeps the source's vertex mean, or under a mask the untouched vertices' mean). *RMS/diag*, *CD/diag*, "
         "*HD/diag* without 'as solved': the translation removed (moved to the ground truth's vertex mean). *cosd*: "
         "mean over faces of 1 - cos of the normal angle. *locality*: mean displacement outside the mask over "
         "inside. *code ratio*: code change from remeshing over code change between test poses.",
         "- **Identities.** Identity 0 of each data_synth dataset is the template's (a training identity); the two "
         "held-out identities were never trained on. Per-identity-group tables are under each correspondence-free "
         "experiment.",
         "- Methods: `pandas` (the family's checkpoint) and its ablations (`pandas_meanpool`, `pandas_maxpool`: "
         "another aggregator; `pandas_no_normal`: lambda_n = 0; `pandas_signed`: the paper's signed projection), "
         "`njf` (NJF-style: face centroid and normal features, a max-pooled PointNet code of the target, "
         "J = I + h(f, z_T); a mask blends codes per face), `jacobian_interp`, `linear`, `arap` (libigl, "
         "farthest-point handles on straight paths) and the references `registration`, `identity` (the source "
         "unchanged), `ground_truth`, `input` (the target itself).", ""]
    L += ["## Known limitations of this evaluation", "",
          "- **Where the ground truth is exact for an oracle baseline.** The hand and body data here is data_synth's "
          "default: pose-dependent soft tissue and joints that start and stop at different times, so no baseline's "
          "in-betweens are the ground truth (the oracle Jacobian interpolation's median in-between error, keyframe "
          "to keyframe, is 1.16% on the hand and 1.55% on the body, against 0.068% and 0.093% on the rigid control "
          "family, `data_synth make --rigid`: `python benchmarks/bench_oracle_ground_truth.py`; a test keeps the "
          "default above 0.3% and the rigid family below 0.1%). It stays exact on motions whose moving joints lie "
          "at one depth of the tree (the hand's spread and wave: the stagger does not offset them). The face's "
          "motions are linear displacement fields and ICT's partials are vertex blends, so `linear` is exact "
          "there on the in-betweens and on ICT's partial poses (on the face's in-betweens to about 0.01%, 0.03% "
          "on its worst motion, not zero: not every face motion is a single straight displacement; on the "
          "face's local edits it misses in the blend band, like everywhere); those oracle rows are "
          "labelled *exact by construction*, the label meaning the interpolation column of the headline "
          "table and the local table of ICT.",
          "- **Local ground truth.** Each partial pose has its own target, the test pose with the moved parts' "
          "ancestors at rest (stored by data_synth), so the masked region moves the same way in the target and in "
          "the partial pose. The oracles given that target in correspondence then have little left to do inside "
          "the mask: `linear` is exact there and misses only in the blend band at the region's edge.",
          "- **Intervals** resample items; in the interpolation experiments an item is one in-between frame, and the "
          "frames of one motion are correlated, so those intervals are narrower than independent items would give.",
          *cd_below_doing_nothing(evals), seed_spread(ck_dir), ""]
    L += ["## Settings", ""]
    if not shipped:
        L += [f"The models are from `{ck_dir}`, not the shipped folder; how each was trained is in the table. "
              "`python -m tools.results` regenerates this page from the shipped checkpoints.", ""]
    L += ["| family | evaluation data | models | evaluation time |", "| --- | --- | --- | ---: |"]
    for fam, ev in evals.items():
        cks = ev.settings["checkpoints"]
        desc = "; ".join(f"`{m}` {Path(c['path']).name} ({c['step']} steps of {c['batch_size']} x "
                         f"{c['processes']} targets, a dataset of {c['data_shapes']} shapes"
                         + (f", {c['train_seconds'] / 60:.0f} min" if c.get("train_seconds") else "") + ")"
                         for m, c in cks.items())
        d = ev.settings["data"]
        L.append(f"| {fam} | `{done[fam].data_command}` ({d['n_shapes']} shapes, {d['n_vertices']} vertices, "
                 f"{len(d['sources'])} identities, {d['n_test']} test poses of identity 0, {len(d['motions'])} motions, "
                 f"{d['n_partials']} partial poses, {d['n_scans']} scans) | {desc} | {done[fam].seconds:.0f} s"
                 + "".join(f"; `{e}` evaluated again on {r['date']} ({r['seconds']:.0f} s, same models and data)"
                           for e, r in ev.settings.get("rerun", {}).items()) + " |")
    if evals:
        s = next(iter(evals.values())).settings
        e = s["evaluation"]
        L += ["", f"ARAP: {100 * e['handle_fraction']:.0f}% of the vertices as handles (at least 3; "
              + ", ".join(f"{f} {ev.settings['arap_handles']}" for f, ev in evals.items())
              + f"), {e['arap_iters']} local-global iterations per frame, paths of {e['arap_steps']} frames "
              f"where only the end is scored. CD and HD: {e['n_samples']} samples per surface (seed "
              f"{e['sample_seed']}), the same barycentric samples for every method. Intervals: percentile "
              f"bootstrap of the mean over items, {BOOTSTRAP['n']} resamples (seed {BOOTSTRAP['seed']}). The "
              "evaluation times are wall clock on this project's 2-core machine (`docs/measured.md` says which "
              "were taken on quiet cores). Missing companions are simply absent from the tables."]
    for fam, why in skipped.items():
        L.append(f"- {fam}: skipped ({why})")
    for fam, ev in evals.items():
        for exp, why in ev.settings["skipped"].items():
            L.append(f"- {fam}, `{exp}`: not run ({why}).")
    L += ["", "## The paper's claims", "",
          "Each claim of the paper (Besnier et al., CVPR 2026) beside the number here: PaNDaS and the other "
          "method, the mean over the row's items with its 95% bootstrap interval, and the verdict computed from the "
          "intervals (*holds*: PaNDaS's interval lies below the other's; *fails*: above; *tie*: they overlap). "
          "Every method scores the same items, so the table also gives the *paired difference*: the mean over "
          "the items of PaNDaS's value minus the other's, with its 95% bootstrap interval (items resampled "
          "together), the *paired verdict* (*holds*: the interval lies below 0; *fails*: above; *tie*: it holds "
          "0) and the share of items on which PaNDaS is lower. The two verdicts answer different questions: the "
          "first whether the two means are apart given how much the items themselves differ (a fist's "
          "in-betweens are harder than a spread's for every method), the second whether the mean of the "
          "per-item differences is apart from 0. Where the first says *tie* and the second *holds*, the share "
          "column tells whether PaNDaS is lower on most items or a few large differences carry the mean. The "
          "paired intervals are as correlated as the items: in the "
          "interpolation experiments the frames of one motion are not independent (Known limitations). "
          "ARAPReg, SMS and VCMC are not reproduced; our data are synthetic families whose truth is known.", ""]
    L += claims_table(evals, turns) + [""]
    heads = {"free": [("scan_reconstruction", "rms_over_diag_as_solved"), ("scan_interpolation", "rms_over_diag_as_solved"),
                      ("scan_local", "rms_over_diag_as_solved"), ("scan_local", "chamfer_as_solved"),
                      ("scan_local", "locality")],
             "oracle": [("reconstruction", "rms_over_diag_as_solved"), ("interpolation", "rms_over_diag_as_solved"),
                        ("local_binary", "rms_over_diag_as_solved"), ("local_binary", "locality"),
                        ("scan", "chamfer_as_solved"), ("remesh_code", "code_ratio")]}
    titles = {"free": "## Headline: correspondence-free track (the paper's setting)",
              "oracle": "## Headline: oracle track (correspondences or landmarks given to the baselines)"}
    for track, head_cols in heads.items():
        L += [titles[track], ""]
        if track == "free":
            L += free_track_standing(evals)
        for fam, res in by_family.items():
            rows: dict = {}
            for exp, metric in head_cols:
                for m, v in res.get(exp, {}).items():
                    if metric in v:
                        rows.setdefault(m, {})[f"{exp}:{metric}"] = v[metric]
            if not rows:
                continue
            cols = [f"{e}:{m}" for e, m in head_cols]
            exact = EXACT_BY_CONSTRUCTION.get(fam, ()) if track == "oracle" else ()
            L += [f"**{fam}**", "", "| method | " + " | ".join(f"{e} {_HEADER[m]}" for e, m in head_cols) + " |",
                  "| --- |" + " ---: |" * len(cols)]
            for m in [x for x in ORDER if x in rows]:
                L.append(f"| `{m}`" + (f" ({EXACT_WHERE[m]})" if m in exact else "") + " | "
                         + " | ".join(_fmt(c.split(':')[1], rows[m][c]) if c in rows[m] else "" for c in cols) + " |")
            L.append("")
    for track in ("free", "oracle"):
        for exp in TRACKS[track]:
            if not any(exp in res for res in by_family.values()):
                continue
            L += [f"## {exp} ({'correspondence-free' if track == 'free' else 'oracle'})", "", EXPLAIN[exp], ""]
            for fam, res in by_family.items():
                if exp not in res:
                    continue
                ev = evals[fam]
                metric = PRIMARY[exp]
                ints = {m: _ci(ev, exp, m, metric) for m in res[exp]}
                # the hand's, body's and face's partial poses keep the parents at rest: no baseline is
                # exact on their local tables; ICT's are vertex blends (EXACT_LOCAL)
                exact = (EXACT_BY_CONSTRUCTION.get(fam, ()) if exp == "interpolation"
                         else EXACT_LOCAL.get(fam, ()) if exp == "local" else ())
                L += [f"**{fam}**", ""] + _table(res[exp], COLUMNS[exp], interval=(metric, ints), exact=exact) + [""]
                if track == "free":
                    L += _group_table(ev, exp)
                sub_metric = {"interpolation": metric, "scan_interpolation": metric, "local": metric,
                              "local_binary": metric, "scan_local": metric, "remesh_code": "code_ratio"}.get(exp)
                if sub_metric:
                    sub = _subset_table(details[fam], exp, sub_metric)
                    if sub:
                        what = "motion" if "interpolation" in exp else "remesh" if exp == "remesh_code" else "part mask"
                        L += [f"{_HEADER[sub_metric]} per {what}:", ""] + sub + [""]
                if exp in done[fam].figures:
                    L += [f"![{fam} {exp}]({rel}/{done[fam].figures[exp]})", ""]
    L += ["## Exact by construction (oracle track)", ""] + _exact(details, turns) + [""]
    L += ["## Where PaNDaS loses", ""] + _losses(evals) + [""]
    return "\n".join(L)


def main(argv: list[str] | None = None) -> int:
    """``python -m tools.results [--out docs/results.md] [--checkpoint-dir DIR] [--families ...]``."""
    p = argparse.ArgumentParser(prog="python -m tools.results", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default="docs/results.md", type=Path, help="the page to write (figures beside it)")
    p.add_argument("--checkpoint-dir", default=None,
                   help="folder of the models, their companions and metrics.json (default: the shipped ones, "
                        "experiments/checkpoints/ and docs/metrics.json)")
    p.add_argument("--families", nargs="+", default=None, help="only these families")
    p.add_argument("--work", default="runs/results-data", type=Path, help="folder for the evaluation datasets")
    p.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: torch's default)")
    p.add_argument("--page-only", action="store_true",
                   help="rewrite the page from the records and figures saved beside it, without evaluating")
    p.add_argument("--experiments", nargs="+", default=None,
                   help="evaluate only these experiments and put them in place of the same ones in the saved "
                        "records (same models, data and settings; e.g. after a fix to one experiment)")
    p.add_argument("--quiet", action="store_true")
    args = p.parse_args(argv)
    if args.page_only:
        print(f"wrote {rebuild_page(args.out, args.checkpoint_dir, args.families, args.work)}")
        return 0
    if args.threads > 0:
        import torch

        torch.set_num_threads(args.threads)
    path = build(args.out, args.checkpoint_dir, args.families, args.work, progress=not args.quiet,
                 experiments=args.experiments)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
