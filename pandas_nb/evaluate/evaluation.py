"""Run the registered experiments and collect their records: :func:`evaluate` and its result,
:class:`Evaluation`."""

from __future__ import annotations

import os
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from ..baselines import handle_count
from .context import BASELINE_METHODS, LEARNED, REFERENCES, REGISTRY, Context, EvalSettings, records

__all__ = ["Evaluation", "evaluate", "load_models"]


@dataclass
class Evaluation:
    """What :func:`evaluate` returns: ``results`` and ``details`` (lists of records), ``settings``,
    ``timing`` (seconds per experiment and method), ``summaries`` (experiment -> method -> the
    score sheet of the experiments that keep one), ``items`` (experiment -> method -> ``{"subset":
    [...], metric: [value per item, nan where absent]}``, what the bootstrap intervals of
    ``tools/results.py`` resample) and, when asked, ``examples``: experiment -> dict with the
    shapes to draw (not written to JSON)."""

    results: list
    details: list
    settings: dict
    timing: dict
    examples: dict = field(default_factory=dict)
    summaries: dict = field(default_factory=dict)
    items: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        """The JSON document (without the examples; ``summaries`` when an experiment kept one)."""
        doc = {"results": self.results, "details": self.details, "settings": self.settings, "timing": self.timing,
               "items": self.items}
        if self.summaries:
            doc["summaries"] = self.summaries
        return doc

    def value(self, method: str, experiment: str, metric: str) -> float:
        """The aggregated value of one record (``KeyError`` if absent)."""
        for r in self.results:
            if (r["method"], r["experiment"], r["metric"]) == (method, experiment, metric):
                return r["value"]
        raise KeyError((method, experiment, metric))


def _finite_or_none(v):
    return float(v) if v is not None and np.isfinite(v) else None


def load_models(models: dict, wants) -> tuple[dict, dict]:
    """The learned models to score, loaded and in eval mode, and what their checkpoints say
    (``(name -> model, name -> info)``) for the names ``wants(name)`` accepts.

    Args:
        models: method name -> model or checkpoint path/name.
        wants: ``f(method) -> bool``.
    """
    from ..checkpoint import load_checkpoint

    loaded, info = {}, {}
    for name, m in models.items():
        if not wants(name):
            continue
        model = load_checkpoint(m) if isinstance(m, (str, os.PathLike)) else m
        model.eval()
        loaded[name] = model
        ck = getattr(model, "checkpoint_info", {}) or {}
        tc, met, dat = ck.get("train_config") or {}, ck.get("metrics") or {}, ck.get("data") or {}
        info[name] = {"path": ck.get("path"), "step": ck.get("step"),
                      "data_fingerprint": dat.get("fingerprint"), "data_shapes": dat.get("n_shapes"),
                      "batch_size": tc.get("batch_size"), "processes": met.get("world_size", 1),
                      "train_seconds": met.get("train_seconds"), "model_config": model.config.to_dict()}
    return loaded, info


def _check_names(models: dict, experiments, methods) -> list:
    experiments = [e.name for e in REGISTRY.values() if e.default] if experiments is None else list(experiments)
    unknown = sorted(set(experiments) - set(REGISTRY))
    if unknown:
        raise ValueError(f"unknown experiments {unknown}; choose from {list(REGISTRY)}")
    bad = sorted(set(models) - set(LEARNED))
    if bad:
        raise ValueError(f"unknown learned methods {bad}; choose from {list(LEARNED)}")
    known = set(LEARNED) | set(BASELINE_METHODS) | set(REFERENCES)
    if methods is not None and sorted(set(methods) - known):
        raise ValueError(f"unknown methods {sorted(set(methods) - known)}; choose from {sorted(known)}")
    return experiments


def evaluate(models: dict, data, experiments=None, methods=None, settings: EvalSettings | None = None,
             keep_examples: bool = False, progress: bool = False) -> Evaluation:
    """Score learned models and the baselines on a dataset with ground truth.

    Args:
        models: dict method name (one of :data:`~pandas_nb.evaluate.LEARNED`) -> model (a loaded
            checkpoint) or a checkpoint path/name. May be empty (only the baselines run).
        data: a dataset folder or :class:`pandas_nb.dataset.Dataset`.
        experiments: names from :data:`~pandas_nb.evaluate.EXPERIMENTS` (default: those that run
            by default, :data:`~pandas_nb.evaluate.DEFAULT_EXPERIMENTS`), run in the registry's
            order; an experiment whose data the dataset lacks is skipped and listed in
            ``settings["skipped"]``.
        methods: restrict to these method names (default: every model given, the baselines and
            the references).
        settings: :class:`~pandas_nb.evaluate.EvalSettings`.
        keep_examples: keep one item per experiment (all methods' shapes) in ``examples``.
        progress: print one line per experiment.

    Returns:
        :class:`Evaluation`.
    """
    import torch

    from ..dataset import load_dataset

    s = settings or EvalSettings()
    ds = load_dataset(data) if isinstance(data, (str, os.PathLike)) else data
    experiments = _check_names(models, experiments, methods)
    wanted = None if methods is None else set(methods)
    loaded, ck_info = load_models(models, lambda m: wanted is None or m in wanted)
    ctx = Context(ds, loaded, methods, s)
    results, details, skipped, examples, summaries, items = [], [], {}, {}, {}, {}
    with torch.no_grad():
        for exp in (e for e in REGISTRY.values() if e.name in experiments):
            t0 = time.perf_counter()
            out = exp.run(ctx)
            if out.skipped is not None:
                skipped[exp.name] = out.skipped
            else:
                results.extend(records(out.rows, exp.name, ds.family, exp.track))
                items[exp.name] = {}
                for method, rows in out.rows.items():
                    subsets = out.subsets[method]
                    for sub in dict.fromkeys(subsets):
                        chosen = {method: [r for r, k in zip(rows, subsets) if k == sub]}
                        details.extend({**rec, "subset": sub} for rec in records(chosen, exp.name, ds.family, exp.track))
                    items[exp.name][method] = {"subset": list(subsets), **{
                        m: [_finite_or_none(r.get(m)) for r in rows] for m in dict.fromkeys(k for r in rows for k in r)}}
                if out.example is not None:
                    examples[exp.name] = out.example
                if out.summaries:
                    summaries[exp.name] = out.summaries
            ctx.timing.setdefault(exp.name, {})["wall"] = time.perf_counter() - t0
            if progress:
                print(f"evaluate: {exp.name} done in {ctx.timing[exp.name]['wall']:.1f} s", flush=True)
    settings_out = {
        "data": {"path": str(getattr(ds, "path", "")), "fingerprint": ds.fingerprint, "family": ds.family,
                 "n_shapes": int(len(ds.V)), "n_vertices": int(ctx.n), "n_faces": int(len(ds.F)),
                 "sources": [int(x) for x in ds.sources], "seed": ds.meta.get("seed"), "n_test": len(ctx.test),
                 "motions": sorted({m for k, _ in ctx.identities for m in ds.sequences_of(k)}),
                 "n_partials": sum(len(ds.partials_of(k)) for k, _ in ctx.identities),
                 "n_scans": sum(len(ds.scans_of(k)) for k, _ in ctx.identities)},
        "evaluation": asdict(s),
        "arap_handles": handle_count(ctx.n, s.handle_fraction),
        "experiments": experiments,
        "checkpoints": ck_info,
        "baselines": ctx.baselines,
        "skipped": skipped,
    }
    settings_out["tracks"] = {e: REGISTRY[e].track for e in experiments}
    settings_out["holdout_identities"] = list(ds.holdout_identities)
    return Evaluation(results, details, settings_out, ctx.timing, examples if keep_examples else {}, summaries, items)
