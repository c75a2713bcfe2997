"""Experiment tooling of the repository (not in the wheel): the recipes that rebuild the shipped and
companion checkpoints (:mod:`tools.make_checkpoints`), the results page (:mod:`tools.results`) and
the demo's target galleries (:mod:`tools.make_galleries`). Run from the repository root as
``python -m tools.<name>``; the tools use ``pandas_nb`` and ``data_synth`` as libraries."""
