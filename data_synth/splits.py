"""Train/val/test splits of a generated dataset, and the checks of the generator's counts.

Both dataset writers use them: the procedural families (:func:`data_synth.make_dataset`) and the
ICT face (:func:`data_synth.ict.make_ict_dataset`). This module imports nothing else of
``data_synth``, so that neither writer imports the other for them.

>>> split_indices(10, np.random.default_rng(0))
{'train': [0, 1, 2, 3, 4, 7, 8, 9], 'val': [6], 'test': [5]}
"""

from __future__ import annotations

import numpy as np

__all__ = ["check_int", "check_split_size", "split_indices"]


def check_int(name, value, low):
    """``value`` as an int, or ValueError naming ``name`` unless it is an integer >= ``low`` (bools refused)."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
    return int(value)


def check_split_size(n, identities):
    """ValueError unless ``n`` shapes leave each of ``identities`` a source, a validation and a test shape."""
    if n < 3 * identities:
        per = "" if identities == 1 else f" = 3 x {identities} identities"
        raise ValueError(f"n must be >= {3 * identities}{per} (a source, one validation and one test shape "
                         f"per identity), got {n}")


def split_indices(n, rng, identity_index=None, sources=(0,)):
    """Train/val/test split of shape indices ``0..n-1``; every source (rest pose) is in train.

    Per identity, about 10% of its shapes go to val and 10% to test (at least one each), the rest
    of its poses to train. With the defaults there is one identity whose source is shape 0.

    Args:
        n: number of shapes. rng: ``numpy.random.Generator``.
        identity_index: (n,) identity of every shape (default: all 0).
        sources: index of the rest pose of identity ``i`` at position ``i``.

    Returns:
        dict split name -> sorted list of int.
    """
    sources = [int(s) for s in sources]
    check_split_size(n, len(sources))
    identity_index = np.zeros(n, np.int64) if identity_index is None else np.asarray(identity_index)
    train, val, test = list(sources), [], []
    for i in range(len(sources)):
        idx = np.flatnonzero(identity_index == i)
        idx = idx[~np.isin(idx, sources)]
        if len(idx) < 2:
            raise ValueError(f"identity {i} has {len(idx)} poses; it needs at least 2 (one validation, one test)")
        perm = rng.permutation(idx)
        k = max(1, int(round(0.1 * (len(idx) + 1))))
        test += perm[:k].tolist()
        val += perm[k : 2 * k].tolist()
        train += perm[2 * k :].tolist()
    return {"train": sorted(train), "val": sorted(val), "test": sorted(test)}
