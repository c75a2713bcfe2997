"""data_synth: procedural articulated shape families (hand, body, face) with ground truth.

Main entry points (see :mod:`data_synth.api`):

- :func:`make_template` ``(family, faces=None, identity=None, rigid=False) -> Template`` with ``V (n,3)``,
  ``F (m,3)``, ``weights (n,J)``, ``labels (n,)``, ``part_names``, ``dof_names``, ``limits (P,2)``;
  ``Template.pose(params (P,) or (B,P)) -> (n,3) or (B,n,3)``. The hand and the body carry
  pose-dependent soft tissue and staggered motions (:mod:`data_synth.tissue`) unless ``rigid=True``.
- :func:`sample_poses` ``(template, n, rng) -> (n,P)``; :func:`sequence` ``(template, name, frames)``;
  :func:`partial_pose` ``(template, params, parts)``; :func:`scan` ``(template, params, seed)``;
  :func:`non_manifold` ``(V, F)``, a raw copy of a surface (doubled faces, fins, a seam).
- :func:`make_dataset` ``(family, n, seed, out, **options)`` writes the dataset folder read by
  :func:`pandas_nb.dataset.load_dataset` (what else it holds: :class:`DatasetOptions`, as keywords
  or one object); the CLI is ``python -m data_synth make``. The family
  ``"ict_face"`` is the shipped ICT FaceKit face posed by its blendshapes (:mod:`data_synth.ict`).
"""

from .api import (
    FAMILIES,
    default_faces,
    family_spec,
    keyframe_frames,
    make_template,
    motion_keyframes,
    motion_names,
    partial_pose,
    sample_poses,
    self_intersects,
    sequence,
    sequence_params,
    template_report,
    with_identity,
)
from .families import sample_identity
from .template import Dof, Template

__all__ = [
    "FAMILIES", "Dof", "Template", "default_faces", "family_spec", "keyframe_frames", "make_template", "motion_keyframes", "motion_names",
    "partial_pose", "sample_identity", "sample_poses", "self_intersects", "sequence", "sequence_params",
    "template_report", "with_identity",
]
from .dataset import DatasetOptions, make_dataset  # noqa: E402
from .ict import ICT_FAMILY, make_ict_dataset  # noqa: E402
from .scan import non_manifold, scan  # noqa: E402

__all__ += ["ICT_FAMILY", "DatasetOptions", "make_dataset", "make_ict_dataset", "non_manifold", "scan"]
