"""The README's code must run as printed (keep the README true)."""

import re
import warnings
from pathlib import Path

import numpy as np

README = Path(__file__).resolve().parents[1] / "README.md"


def test_library_example_runs_and_does_what_it_says():
    text = README.read_text(encoding="utf-8")
    section = text[text.index("## The library in a few lines"):]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    scope: dict = {}
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the example must not warn either
        exec(compile(code, "README.md", "exec"), scope)
    V, V_T, X, frames, mask, F = (scope[k] for k in ("V", "V_T", "X", "frames", "mask", "F"))
    np.testing.assert_allclose(X, V_T - V_T.mean(0) + V.mean(0), atol=1e-9)
    assert frames.shape == (9, len(V), 3)
    np.testing.assert_allclose(frames[0], V, atol=1e-9)
    # the index finger moves, the vertices outside the mask stay (their mean exactly)
    untouched = np.ones(len(V), bool)
    untouched[F[mask > 0].ravel()] = False
    moved = np.linalg.norm(frames[-1] - V, axis=1)
    assert moved[~untouched].max() > 0.05 * np.linalg.norm(V.max(0) - V.min(0))
    np.testing.assert_allclose((frames[-1] - V)[untouched].mean(0), 0, atol=1e-10)
