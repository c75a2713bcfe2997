"""Solutions to the exercises of ``A1_widgets_tour.ipynb``."""
from __future__ import annotations

import numpy as np

from pandas_nb.masks import mask_from_parts
from pandas_nb.mesh import bounding_box_diagonal
from pandas_nb.metrics import rms_over_diag

FINGERS = ("thumb", "index", "middle", "ring", "pinky")


def thumb_mask(hand) -> np.ndarray:
    """Exercise 1: the (m,) per-face mask of the thumb's three parts (what the editor gives with
    the thumb ticked and the ball off): 1 on faces whose three vertices are labelled thumb, 1/3 or
    2/3 on the faces of the seam (the mean rule), 0 elsewhere."""
    return mask_from_parts(hand.F, hand.labels, hand.part_groups["thumb"], hand.part_names)


def fist_gap(mix, learned, hand) -> dict:
    """Exercise 2: every finger on the target ``fist`` against the model's reconstruction of the fist.

    Returns the RMS gap in % of the source's diagonal with both shapes at the same centroid
    (``gap``), without aligning them (``unaligned``), and the share of the aligned gap on the vertices
    that no finger region covers for the most part (skinning weight of the five fingers below 0.5:
    the palm and the forearm).

    The finger masks are skinning weights; on the palm they are 0, so the palm's faces get a zero
    code and keep the identity Jacobian, while the whole-shape code moves them a little (the
    knuckles' skin, and what the model does not get exactly right). Near the knuckles the weights
    fall from 1 to 0, so those faces get a fraction of the fist's code: the seam. Without alignment
    the gap is mostly translation: the whole-shape decode keeps the mean of *all* vertices where it
    was, so the hand slides back as the fingers curl, while the mix keeps the mean of the untouched
    vertices (the palm and the forearm) in place.
    """
    X = mix({f: "fist" for f in FINGERS})
    R = learned.frame(1.0, mask=np.ones(len(hand.F)))
    diag = bounding_box_diagonal(hand.V)
    d2 = np.sum(((X - X.mean(0)) - (R - R.mean(0))) ** 2, axis=1)
    covered = hand.part_mask(list(FINGERS)) >= 0.5
    return {"gap": 100 * rms_over_diag(X, R, align="centroid", diag=diag),
            "unaligned": 100 * rms_over_diag(X, R, diag=diag),
            "share_outside_fingers": float(d2[~covered].sum() / d2.sum())}


def code_along(stats, s: float = 1.5) -> np.ndarray:
    """Exercise 3: the code of the explorer with slider 1 at ``s`` and the others at 0,
    ``mean + s * sigma_1 * d_1`` (``stats.along(0, [s])[0]``)."""
    return stats.mean + s * stats.stddevs[0] * stats.directions[0]


def unfollowed_player(editor, jacobian, n_steps: int = 5) -> dict:
    """Exercise 4: a player on ``jacobian(t * mask)`` built from the editor's mask of the moment.

    The lambda reads ``editor.mask_faces`` each time a frame is decoded, but the player caches the
    frames it has decoded: after an edit, cached frames show the old mask and new ones the new mask,
    mixed along t. ``drive`` calls ``player.refresh()``, which forgets the cache and decodes again.
    Returns how far the player's cached last frame is from a fresh decode after moving the ball
    (non-zero: stale) and after ``refresh`` (zero).
    """
    from pandas_nb.viz import InterpolationPlayer

    player = InterpolationPlayer(editor.V, editor.F, decode=lambda t: jacobian(t * editor.mask_faces),
                                 n_steps=n_steps, lookahead=0)
    centre = editor.center
    far = int(np.argmax(np.linalg.norm(editor.V - editor.V[centre], axis=1)))
    editor.set_center(far)
    stale = float(np.abs(player.frame(n_steps - 1) - jacobian(editor.mask_faces)).max())
    player.refresh()
    fresh = float(np.abs(player.frame(n_steps - 1) - jacobian(editor.mask_faces)).max())
    editor.set_center(centre)
    player.close()
    return {"stale": stale, "after_refresh": fresh}
