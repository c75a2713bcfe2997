r"""Evaluation: PaNDaS, its ablations, the NJF-style model and the baselines, scored against the
ground truth that the dataset stores.

``python -m pandas_nb evaluate --ckpt CKPT --data DIR --json OUT [--experiments ...]`` runs
:func:`evaluate` and writes ``{"results": [{"method", "experiment", "metric", "value", ...}, ...],
"details": [...], "settings": {...}, "timing": {...}}``: ``results`` holds one record per
(method, experiment, metric), the mean over the experiment's items (with ``n``, ``units`` and
``translation``); ``details`` the same per subset (a motion, a part mask, a remesh kind);
``summaries``, when an experiment keeps one, its score sheet per method.

The evaluation is a registry of experiments (:data:`REGISTRY`, :mod:`pandas_nb.evaluate.context`):
each is one function of a shared :class:`~pandas_nb.evaluate.context.Context` (the dataset, the
loaded models, the settings, the decoders) that returns its metric rows.

Methods (:data:`LEARNED`, :data:`BASELINE_METHODS`, :data:`REFERENCES`):

* ``pandas`` (the checkpoint given), the ablations ``pandas_meanpool``, ``pandas_maxpool``,
  ``pandas_no_normal``, ``pandas_signed`` and ``njf`` (:mod:`pandas_nb.nn.njf`). With a shipped
  name (``--ckpt hand``) the companions of that family are scored too (:data:`COMPANIONS`:
  ``njf_hand``, ``hand_meanpool``, ...), whichever :func:`companion_checkpoints` finds in
  ``experiments/checkpoints/`` of a checkout of the repository (they are not in the wheel);
* the untrained baselines ``linear``, ``jacobian_interp`` and ``arap``
  (:class:`pandas_nb.baselines.BaselineInterpolator`). They are given the target in
  correspondence (ARAP on a scan: landmarks, see below), which the learned models are not;
* references: ``identity`` (the source, unchanged), ``ground_truth`` (distortion of the true
  frames), ``input`` (a scan itself), ``vertex_blend`` (``partial_poses``) and ``registration``
  (the source registered non-rigidly onto a scan-like target, correspondence-free track).

Two tracks (every record has ``track``):

* ``free``, the correspondence-free track (:mod:`pandas_nb.evaluate.free`, the paper's setting):
  ``scan_reconstruction``, ``scan_interpolation`` and ``scan_local``. Every method gets the same
  input: the source and a scan-like target in its own frame (a pose carried onto the dataset's
  ``remeshed/`` variant, with noise, holes and a rigid misalignment of parameters no training
  used, :data:`SCAN_CORRUPTION`), rigidly aligned by ICP; the baselines get their correspondences
  from trimesh's ``nricp_sumner`` registration (:func:`register`), never from the ground truth.
  Skipped, with the reason, on a dataset without a ``remeshed/`` variant
  (``data_synth make --remeshed-faces C``).
* ``oracle``, the experiments below: the baselines are given the target in correspondence, or
  landmarks placed with the ground truth.

Experiments (:data:`EXPERIMENTS`, in the order they run); every learned model decodes on the
source S of the item (the rest pose of its identity; a dataset with several identities is scored
on each one's own motions, partial poses and scans) through :class:`pandas_nb.interpolate.Interpolator`
(codes from :func:`pandas_nb.interpolate.encode`):

* ``reconstruction``: the test poses, decoded from their codes; ARAP from sparse handles (a path
  of ``arap_steps`` frames). Linear and Jacobian interpolation are exact here by construction and
  are not scored.
* ``interpolation``: every in-between frame of every named motion against the generator's frames.
  A motion is cut into runs of frames along which the pose parameters change linearly (its
  keyframe segments); each run from frame ``a`` (A) to frame ``b`` (B) is an interpolation
  problem whose inner frames ``k`` are scored at ``t = (k - a) / (b - a)``. Learned models decode
  ``(1 - t) z_A + t z_B`` on S; the baselines deform A towards B.
* ``local`` and ``local_binary``: the dataset's ground-truth partial poses. The target is the full
  pose; the mask is the partial pose's vertex weight carried to faces (mean rule; ``local``, the
  soft mask) or the binary mask of the named parts' faces (``local_binary``, what a user paints:
  the primary row of ``docs/results.md``); the result at ``t = 1`` is
  compared with the partial pose, and :func:`pandas_nb.metrics.locality` measures how much moved
  outside the mask (the vertices no masked face touches). The partial pose keeps the parents of the
  moved parts at rest, while in the full target the region also carries its parents' motion (the
  wrist's, for a finger): every method here transfers the region as the target has it and pays
  for that difference; the ``identity`` row is the error of doing nothing.
* ``scan``: the dataset's scans (another meshing of the posed surface, noise, holes), rigidly
  aligned back with their stored map, are the targets; CD and HD to the ground-truth posed
  surface. ARAP gets landmarks: its handles are driven to the closest scan points of their
  ground-truth positions.
* ``remesh_code``: ``code_ratio`` is the distance between the code of a test pose and the code of
  a remesh of it, over the mean distance between the codes of the test poses; remeshes are
  ``subdivided`` (libigl's midpoint upsample), ``remeshed`` (upsampled, then decimated back to
  the original face count: a new triangulation at the same density), the pose's ``scan`` and the
  dataset's own remeshed variants (``faces_C``) when it has them.
  ``rms_over_diag`` is the error of the decode of the remesh's code.
* ``normal_ablation``: normals of the in-between frames (the frames ``interpolation`` scores,
  decoded once for both) of ``pandas`` and ``pandas_no_normal``.
* run only when named, for a model trained on a coarse mesh (:mod:`pandas_nb.evaluate.resolution`):
  ``full_resolution`` (the test poses decoded on the coarse mesh and on the full one) and
  ``partial_poses`` (the partial poses' item sheet: error over the source's diagonal, displacement
  outside the mask).

Translation (every record says which): ``target_centroid``, the prediction is moved so that its
vertex mean is the ground truth's (how training measures); ``as_solved`` (metric names ending in
``_as_solved``), the result where the method put it: the Poisson solve's default for learned
models (the source's vertex mean; with a mask, the untouched vertices keep their source mean),
see :mod:`pandas_nb.baselines` for the baselines; ``invariant`` for metrics that do not see it.
Units: see :data:`METRICS`; distances are fractions of the ground truth's bounding-box diagonal,
``mse`` is in squared units of the data.

Score sheets (:mod:`pandas_nb.evaluate.sheets`): :func:`evaluate_reconstruction` (training's
validation and test), :func:`evaluate_full_resolution` and :func:`partial_pose_scores`, the dicts
that training's metrics and the checkpoint table (:func:`recorded_metrics`) store.

>>> EXPERIMENTS[:3], "full_resolution" in DEFAULT_EXPERIMENTS
(('reconstruction', 'interpolation', 'local'), False)
>>> [e for e in EXPERIMENTS if REGISTRY[e].track == "free"]
['scan_reconstruction', 'scan_interpolation', 'scan_local']
"""

from .cli import add_parser, run_cli
from .context import (BASELINE_METHODS, COMPANIONS, LEARNED, METRICS, REFERENCES, REGISTRY, SHORT_SETTINGS, Context,
                      EvalSettings, Experiment, Outcome, experiment)
from .evaluation import Evaluation, evaluate
from .experiments import keyframe_segments, motion_segments, remeshes  # registers the experiments on registered ground truth, then
from .free import SCAN_CORRUPTION, TRAINING_CORRUPTION, register  # the correspondence-free track, then
from .repository import (COMPANION_DIR, METRICS_TABLE, RESULTS_DIR, companion_checkpoints, recorded_metrics,
                         recorded_results)
from .resolution import with_local_features  # full_resolution and partial_poses
from .sheets import evaluate_full_resolution, evaluate_reconstruction, partial_pose_scores

#: every registered experiment, in run order
EXPERIMENTS = tuple(REGISTRY)
#: the experiments that run when none are named
DEFAULT_EXPERIMENTS = tuple(name for name, e in REGISTRY.items() if e.default)

__all__ = [
    "EXPERIMENTS", "DEFAULT_EXPERIMENTS", "REGISTRY", "LEARNED", "BASELINE_METHODS", "REFERENCES", "COMPANIONS",
    "METRICS", "EvalSettings", "SHORT_SETTINGS", "Experiment", "experiment", "Context", "Outcome", "Evaluation",
    "evaluate", "evaluate_reconstruction", "evaluate_full_resolution", "partial_pose_scores", "COMPANION_DIR",
    "METRICS_TABLE", "RESULTS_DIR", "companion_checkpoints", "recorded_metrics", "recorded_results",
    "keyframe_segments", "motion_segments", "remeshes",
    "with_local_features", "add_parser", "run_cli", "SCAN_CORRUPTION", "TRAINING_CORRUPTION", "register",
]
