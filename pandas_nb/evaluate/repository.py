"""What the evaluation finds in a checkout of the repository, beside the installed package: the
companion checkpoints of the results tables and the table of recorded checkpoint scores.

- :data:`COMPANION_DIR` (``experiments/checkpoints/``): the NJF-style models and ablations that
  ``docs/results.md`` compares each shipped PaNDaS model with (:data:`COMPANIONS` names them).
  They are not in the wheel: :func:`companion_checkpoints` finds them when running from a checkout
  and names the missing ones otherwise.
- :data:`METRICS_TABLE` (``docs/metrics.json``): per checkpoint name, how it was trained and what it
  scored (written by ``python -m tools.make_checkpoints``; read with :func:`recorded_metrics`).
- :data:`RESULTS_DIR` (``docs/results/``): the evaluation records behind ``docs/results.md``, one
  ``<family>.json`` per family (written by ``python -m tools.results``; read with
  :func:`recorded_results`).
"""

from __future__ import annotations

import json
from pathlib import Path

from .context import COMPANIONS

__all__ = ["REPOSITORY", "COMPANION_DIR", "METRICS_TABLE", "RESULTS_DIR", "companion_checkpoints", "recorded_metrics",
           "recorded_results"]

#: the root of the checkout this package runs from (for an installed wheel: a folder without these files)
REPOSITORY = Path(__file__).resolve().parents[2]
#: the companion checkpoints (``<name>.pt``) of a checkout
COMPANION_DIR = REPOSITORY / "experiments" / "checkpoints"
#: the recorded scores of the shipped and companion checkpoints
METRICS_TABLE = REPOSITORY / "docs" / "metrics.json"
#: the saved records of the results page, one file per family
RESULTS_DIR = REPOSITORY / "docs" / "results"


def companion_checkpoints(spec: str, checkpoint_dir=None) -> tuple[dict, dict]:
    """The companions of a shipped checkpoint name: ``({method: path}, {method: missing name})``.

    Only a bare name (``"hand"``, not a path) has companions; for a path both are empty.

    Args:
        spec: the ``--ckpt`` value.
        checkpoint_dir: the folder of the companions (default :data:`COMPANION_DIR`, which only a
            checkout of the repository has).
    """
    if Path(str(spec)).is_file() or Path(str(spec)).name != str(spec) or Path(str(spec)).suffix:
        return {}, {}
    folder = COMPANION_DIR if checkpoint_dir is None else Path(checkpoint_dir)
    found, missing = {}, {}
    for method, pattern in COMPANIONS.items():
        name = pattern.format(family=spec)
        if (folder / f"{name}.pt").is_file():
            found[method] = folder / f"{name}.pt"
        else:
            missing[method] = name
    return found, missing


def recorded_metrics(name: str | None = None, path=None) -> dict:
    """The recorded scores of checkpoint ``name`` (the whole table when ``None``).

    Args:
        name: a checkpoint name (``"ict_face"``, ``"hand"``, ``"njf_hand"``, ...).
        path: the table (default :data:`METRICS_TABLE`).

    Raises:
        FileNotFoundError: no table there (an installed package without the repository).
        KeyError: no entry for ``name`` (the message lists the names there are).
    """
    table = Path(METRICS_TABLE if path is None else path)
    if not table.is_file():
        raise FileNotFoundError(f"no checkpoint score table at {table}: it is docs/metrics.json of a checkout of the "
                                "repository (python -m tools.make_checkpoints writes it)")
    entries = json.loads(table.read_text())
    if name is None:
        return entries
    if name not in entries:
        raise KeyError(f"{table} has no entry {name!r}; it has {sorted(entries)}")
    return entries[name]


def recorded_results(family: str, folder=None) -> list[dict]:
    """The saved evaluation records of ``family`` behind ``docs/results.md``: a list of dicts with
    ``method``, ``experiment``, ``metric``, ``value``, ``n``, ``translation``, ``track`` (the
    ``results`` of :meth:`pandas_nb.evaluate.Evaluation.to_json`).

    Args:
        family: ``"hand"``, ``"body"``, ``"face"`` or ``"ict_face"``.
        folder: where the files are (default :data:`RESULTS_DIR`).

    Raises:
        FileNotFoundError: no records for ``family`` there (an installed package without the
            repository, or a family the results were not made for).
    """
    path = Path(RESULTS_DIR if folder is None else folder) / f"{family}.json"
    if not path.is_file():
        raise FileNotFoundError(f"no saved results at {path}: docs/results/<family>.json of a checkout of the "
                                "repository (python -m tools.results writes them)")
    return json.loads(path.read_text())["results"]
