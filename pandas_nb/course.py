"""The sizes of the course notebooks' runs, the short-run switch ``PANDAS_NB_FAST``, and
:func:`expect`, the check a lesson writes beside every number its prose relies on.

A notebook reads its dataset sizes, training steps and collection sizes from one call,
``sizes = course_sizes()``, so that a lesson has no ``if FAST:`` branch: the same cells run with
the reader's sizes (:data:`FULL`) or, when the environment variable ``PANDAS_NB_FAST`` is set to
anything but ``""`` or ``"0"`` (the test suite, CI and the browser test set it to ``1``), with
small ones (:data:`SHORT`) that only check that every cell still runs.
``scripts/make_notebooks.py`` removes the variable, so saved notebooks show the full runs.

>>> course_sizes(fast=True).train_steps < course_sizes(fast=False).train_steps
True
>>> fast_mode({"PANDAS_NB_FAST": "0"}), fast_mode({"PANDAS_NB_FAST": "1"}), fast_mode({})
(False, True, False)

A number from a solver, a BLAS reduction or a trained model differs in its last digits across CPUs,
thread counts and library releases, so a lesson does not pin its printed digits: it states what
it expects with a tolerance, and :func:`expect` says in words what was expected when it fails:

>>> expect(3.1416, near=3.14159, rel=1e-3, what="pi")
>>> expect(0.8, below=1.0, what="the masked error over the error of doing nothing")
>>> expect(2.5, below=1.0, what="the masked error over the error of doing nothing")
Traceback (most recent call last):
...
AssertionError: expected the masked error over the error of doing nothing to be below 1, got 2.5
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

__all__ = ["FAST_ENV", "fast_mode", "CourseSizes", "FULL", "SHORT", "course_sizes", "expect"]

#: the environment variable of the short-run switch
FAST_ENV = "PANDAS_NB_FAST"


def fast_mode(environ: Mapping[str, str] | None = None) -> bool:
    """Whether the short-run switch is on: ``PANDAS_NB_FAST`` set to anything but ``""`` or ``"0"``
    in ``environ`` (default ``os.environ``)."""
    env = os.environ if environ is None else environ
    return env.get(FAST_ENV, "") not in ("", "0")


@dataclass(frozen=True)
class CourseSizes:
    """Sizes of the runs in the course notebooks (each field names the notebook that uses it).

    Attributes:
        player_steps: values of t a player or a filmstrip decodes (``00``, ``06``, ``A1``).
        code_poses: random poses encoded for code statistics and the code explorer (``07``, ``A1``).
        probe_poses: further poses, encoded to test what was fitted on ``code_poses`` (``07``).
        train_poses: shapes of the one-identity dataset trained on in ``05`` (the rest pose included).
        train_steps: optimiser steps of each short training run of ``05`` (the control pair too).
        identities: sources (identities) of the several-identity dataset of ``05``.
        identity_poses: shapes of that dataset (rest poses included).
        identity_steps: optimiser steps of the several-identity run of ``05``.
        student_steps: the step cap of the plateau-schedule run of ``05`` that trains a working model.
        student_goal: the validation RMS / diagonal (a fraction) that run must reach; the short runs
            only check that the cell runs, so their goal is 1.
    """

    player_steps: int
    code_poses: int
    probe_poses: int
    train_poses: int
    train_steps: int
    identities: int
    identity_poses: int
    identity_steps: int
    student_steps: int = 1200
    student_goal: float = 0.03

    def __post_init__(self):
        if not 0 < self.student_goal <= 1:
            raise ValueError(f"CourseSizes.student_goal must be in (0, 1], got {self.student_goal!r}")
        for f in dataclasses.fields(self):
            if f.name == "student_goal":
                continue
            v = getattr(self, f.name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ValueError(f"CourseSizes.{f.name} must be a positive integer, got {v!r}")
        if self.player_steps < 2:
            raise ValueError(f"CourseSizes.player_steps must be >= 2 (t = 0 and t = 1), got {self.player_steps}")
        if self.identity_poses < 3 * self.identities:
            raise ValueError(f"CourseSizes.identity_poses must be >= 3 per identity, got {self.identity_poses} "
                             f"for {self.identities} identities")


#: the reader's sizes: each notebook runs in a few minutes on two CPU cores
FULL = CourseSizes(player_steps=21, code_poses=240, probe_poses=60, train_poses=400, train_steps=150,
                   identities=4, identity_poses=240, identity_steps=150)

#: the short-run sizes of ``PANDAS_NB_FAST=1``: every cell runs, the numbers mean little
SHORT = CourseSizes(player_steps=5, code_poses=24, probe_poses=8, train_poses=24, train_steps=6,
                    identities=2, identity_poses=12, identity_steps=6, student_steps=12, student_goal=1.0)


def course_sizes(fast: bool | None = None) -> CourseSizes:
    """The sizes of this run: :data:`SHORT` under the short-run switch, else :data:`FULL`.

    Args:
        fast: force one or the other (default: :func:`fast_mode` of the environment).
    """
    return SHORT if (fast_mode() if fast is None else bool(fast)) else FULL


def _fmt(x) -> str:
    return f"{x:.4g}" if isinstance(x, float) else str(x)


def expect(value, near=None, *, rel: float | None = None, abs: float | None = None,  # noqa: A002
           below=None, above=None, what: str = "the value") -> None:
    """Check a number (or every entry of an array) that a lesson's prose relies on.

    Args:
        value: a number or an array-like of numbers.
        near: the expected value; the tolerance is ``abs`` plus ``rel * |near|`` (at least one of
            the two must be given with ``near``).
        rel, abs: relative and absolute tolerance around ``near``.
        below, above: strict bounds (each optional, combinable with ``near``).
        what: what the value is, in words; it starts the error message.

    Returns:
        None (so that a check as the last line of a cell prints nothing).

    Raises:
        AssertionError: a plain sentence naming ``what``, what was expected and what came out;
            a NaN never passes.
        ValueError: no expectation given, or ``near`` without a tolerance.
    """
    if near is None and below is None and above is None:
        raise ValueError("expect: give near= (with rel= or abs=), below= or above=")
    if near is not None and rel is None and abs is None:
        raise ValueError("expect: near= needs a tolerance, rel= or abs=")
    x = np.asarray(value, dtype=np.float64)
    shown = _fmt(float(x)) if x.ndim == 0 else f"{np.array2string(x, precision=4, threshold=8)}"
    if not np.all(np.isfinite(x)):
        raise AssertionError(f"expected {what} to be a finite number, got {shown}")
    problems = []
    if near is not None:
        tol = (0.0 if abs is None else float(abs)) + (0.0 if rel is None else float(rel) * math.fabs(float(near)))
        if np.any(np.abs(x - float(near)) > tol):
            rel_txt = f" ({rel:.0%} relative)" if rel is not None and abs is None and rel >= 0.01 else ""
            problems.append(f"within {_fmt(tol)}{rel_txt} of {_fmt(float(near))}")
    if below is not None and not np.all(x < below):
        problems.append(f"below {_fmt(below)}")
    if above is not None and not np.all(x > above):
        problems.append(f"above {_fmt(above)}")
    if problems:
        raise AssertionError(f"expected {what} to be {' and '.join(problems)}, got {shown}")
