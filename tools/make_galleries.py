"""Build the shipped target galleries (``pandas_nb/galleries/<name>.npz``) of the classroom demo.

One command, from the repository root::

    python -m tools.make_galleries [--names hand body face] [--out pandas_nb/galleries]

For a synthetic family the builder runs the generator's command in this process, as
:mod:`tools.make_checkpoints` does, for a dataset of three poses
(``python -m data_synth make --family F --n 3 --seed 0``): its source (shape 0, the rest pose)
is the source the checkpoints are trained on, its labels are the parts, and the targets are the
named motions it stores (``sequences/``), each at its frame farthest from the rest pose (RMS over
the vertices): poses of the training data's family. For ``ict_face`` the source is the shipped
ICT FaceKit neutral face (:func:`pandas_nb.data.load_ict_face`) and the targets are blendshape
expressions of the kind its dataset holds (``data_synth.ict``: at most six blendshapes, weights
up to 1); its parts are the blendshape groups (mouth, eyes, ...) that move each vertex.

Every output is a function of the code and the shipped data (same command, same arrays). The
demo itself only reads the files (:mod:`pandas_nb.gallery`).
"""
from __future__ import annotations

import argparse
import contextlib
import io
import tempfile
from pathlib import Path

import numpy as np

from data_synth.__main__ import main as data_synth_main
from pandas_nb import metrics
from pandas_nb.data import load_ict_face
from pandas_nb.dataset import load_dataset
from pandas_nb.gallery import GALLERY_DIR, Gallery, save_gallery
from pandas_nb.masks import vertex_to_face_mask
from pandas_nb.mesh import bounding_box_diagonal
from pandas_nb.viz.static import render

__all__ = ["RECIPES", "build_gallery", "main"]

#: per gallery: targets in display order, mixing regions (name -> parts), the default ball (its
#: centre is the vertex of this part that the first target moves most; radius and falloff as
#: fractions of the bounding-box diagonal) and the camera (elevation, azimuth in degrees)
RECIPES: dict[str, dict] = {
    "hand": {"targets": ["fist", "point", "pinch", "spread", "wave"],
             "regions": {f: [f"{f}_{k}" for k in (1, 2, 3)] for f in ("thumb", "index", "middle", "ring", "pinky")},
             "ball": ("index_3", 0.25, 0.10), "view": (15.0, 30.0)},
    "body": {"targets": ["raise_arms", "wave", "walk", "squat", "bow"],
             "regions": {"left_arm": ["upperarm_l", "forearm_l", "hand_l"],
                         "right_arm": ["upperarm_r", "forearm_r", "hand_r"],
                         "left_leg": ["thigh_l", "shin_l", "foot_l"], "right_leg": ["thigh_r", "shin_r", "foot_r"],
                         "head": ["neck", "head"]},
             "ball": ("hand_r", 0.20, 0.05), "view": (10.0, 15.0)},
    "face": {"targets": ["open_mouth", "surprise", "smile", "frown", "chew"],
             "regions": {"jaw": ["jaw"], "mouth": ["mouth_left", "mouth_right"],
                         "brows": ["brow_left", "brow_right"], "cheeks": ["cheek_left", "cheek_right"],
                         "eyelids": ["eyelid_left", "eyelid_right"]},
             "ball": ("jaw", 0.12, 0.05), "view": (10.0, 25.0)},
    "ict_face": {"targets": {"jaw open": {"jawOpen": 1.0},
                             "smile": {"mouthSmile_L": 1.0, "mouthSmile_R": 1.0},
                             "surprise": {"browInnerUp_L": 1.0, "browInnerUp_R": 1.0, "browOuterUp_L": 1.0,
                                          "browOuterUp_R": 1.0, "eyeWide_L": 1.0, "eyeWide_R": 1.0},
                             "pucker": {"mouthPucker": 1.0},
                             "wink": {"eyeBlink_L": 1.0, "cheekSquint_L": 0.6}},
                 "groups": ("mouth", "eye", "brow", "nose", "cheek", "jaw"),
                 "regions": {"brows": ["brow"], "eyes": ["eye"], "cheeks": ["cheek"], "jaw": ["jaw"],
                             "mouth": ["mouth"]},
                 "ball": ("jaw", 0.15, 0.08), "view": (5.0, 20.0)},
}

THUMBNAIL_INCHES = 1.5
THUMBNAIL_DPI = 80


def _farthest_frame(rest, frames):
    """The frame of ``frames (K, n, 3)`` farthest from ``rest (n, 3)`` (RMS over the vertices)."""
    return frames[int(np.argmax([metrics.rms(X, rest) for X in frames]))]


def _face_regions(F, labels, part_names, regions):
    out = []
    for parts in regions.values():
        ids = [part_names.index(p) for p in parts]
        out.append(vertex_to_face_mask(F, np.isin(labels, ids).astype(np.float64)))
    return np.stack(out)


def _thumbnails(V, F, labels, displacements, view):
    c = "#c9b79c" if labels is None else labels
    return [render(V + D, F, c, cmap="tab20", elev=view[0], azim=view[1],
                   size=(THUMBNAIL_INCHES, THUMBNAIL_INCHES), dpi=THUMBNAIL_DPI) for D in displacements]


def _synthetic(name: str, recipe: dict) -> dict:
    args = ["--family", name, "--n", "3", "--seed", "0"]
    command = "python -m data_synth make " + " ".join(args)
    with tempfile.TemporaryDirectory() as tmp:
        with contextlib.redirect_stdout(io.StringIO()):  # the command prints the folder it wrote
            status = data_synth_main(["make", *args, "--out", tmp, "--quiet"])
        if status != 0:
            raise ValueError(f"{command} failed (exit {status})")
        ds = load_dataset(tmp)
        V, sequences = ds.source, ds.sequences
    missing = [m for m in recipe["targets"] if m not in sequences]
    if missing:
        raise ValueError(f"the {name} generator has no motions {missing}; it has {sorted(sequences)}")
    D = np.stack([_farthest_frame(V, sequences[m]) - V for m in recipe["targets"]])
    return {"V": V, "F": ds.F, "labels": ds.labels, "part_names": ds.part_names, "regions": recipe["regions"],
            "target_names": list(recipe["targets"]), "displacements": D,
            "description": f"{command}: its source; targets: its named motions at their frame farthest from "
                           "the rest pose"}


def _ict_face(recipe: dict) -> dict:
    face = load_ict_face()
    names = [str(s) for s in face.names]
    groups = list(recipe["groups"])
    # part of a vertex: the first group (in the recipe's order) that moves it by more than a
    # third of that group's largest motion; "rest" where none does
    amount = np.stack([np.linalg.norm(face.deltas[[i for i, s in enumerate(names) if s.startswith(g)]], axis=2).max(0)
                       for g in groups])
    moved = amount / amount.max(axis=1, keepdims=True) > 1 / 3
    labels = np.where(moved.any(0), 1 + moved.argmax(0), 0)
    part_names = ["rest", *groups]
    D = np.stack([face.expression(w) - face.neutral for w in recipe["targets"].values()])
    return {"V": face.neutral, "F": face.faces, "labels": labels, "part_names": part_names,
            "regions": recipe["regions"],
            "target_names": list(recipe["targets"]), "displacements": D,
            "description": "pandas_nb.data.load_ict_face(): neutral face and blendshape expressions"}


def build_gallery(name: str, recipe: dict | None = None) -> Gallery:
    """The :class:`~pandas_nb.gallery.Gallery` of ``name`` from its recipe (:data:`RECIPES`)."""
    if recipe is None:
        if name not in RECIPES:
            raise ValueError(f"no gallery recipe for {name!r}; known: {sorted(RECIPES)}")
        recipe = RECIPES[name]
    parts = _ict_face(recipe) if name == "ict_face" else _synthetic(name, recipe)
    V, F, labels = parts["V"], parts["F"], parts["labels"]
    diag = bounding_box_diagonal(V)
    view = tuple(recipe["view"])
    part, radius, falloff = recipe["ball"]
    ids = np.flatnonzero(labels == parts["part_names"].index(part))
    centre = int(ids[np.argmax(np.linalg.norm(parts["displacements"][0][ids], axis=1))])
    return Gallery(
        name=name, V=V, F=F, labels=labels, part_names=parts["part_names"],
        region_names=list(parts["regions"]), regions=_face_regions(F, labels, parts["part_names"], parts["regions"]),
        target_names=parts["target_names"], displacements=parts["displacements"],
        thumbnails=_thumbnails(V, F, labels, parts["displacements"], view), view=view,
        ball=(centre, float(radius), float(falloff)),
        description=parts["description"] + f"; bounding-box diagonal {diag:.4f}")


def main(argv: list[str] | None = None) -> int:
    """``python -m tools.make_galleries [--names ...] [--out DIR]``."""
    p = argparse.ArgumentParser(prog="python -m tools.make_galleries", description=__doc__.split("\n\n")[0])
    p.add_argument("--names", nargs="+", default=list(RECIPES), choices=sorted(RECIPES))
    p.add_argument("--out", default=str(GALLERY_DIR), help="output folder (default: the package's galleries/)")
    args = p.parse_args(argv)
    for name in args.names:
        path = save_gallery(Path(args.out) / f"{name}.npz", build_gallery(name))
        print(f"{name}: {path} ({path.stat().st_size / 1024:.0f} KiB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
