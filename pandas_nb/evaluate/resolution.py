"""The experiments of a model trained on a coarse mesh (:mod:`pandas_nb.coarse`), run when named
(``--experiments full_resolution partial_poses``): the records of the score sheets of
:mod:`pandas_nb.evaluate.sheets`, and the sheets themselves in ``summaries``.

- ``full_resolution``: every PaNDaS model that encodes the dataset's meshes on a coarse mesh; the
  test poses, each from the dataset's source, decoded on the coarse mesh (``rms_over_diag_coarse``, against the pose carried there)
  and on the full one (``rms_over_diag``), translation given; subsets ``random_poses`` and
  ``symmetric_targets`` (the generator's ``symmetric_targets``, when the dataset has them). The
  same model with ``u = g(S)`` computed at the other resolution is a second model with the same
  weights (:func:`with_local_features`), scored on the random poses as
  ``<method>_<fine|coarse>_features``. ``identity``: the source moved to each pose's vertex mean.
- ``partial_poses``: every PaNDaS model on the dataset's partial poses, the item sheet of
  :func:`~pandas_nb.evaluate.sheets.partial_pose_scores` (over the source's diagonal, as solved):
  ``partial_rms_over_diag`` (and ``_inside``, ``_outside``), ``outside_displacement_mean`` and
  ``_max``, ``locality``; the references ``identity`` (the source) and ``vertex_blend`` (the
  vertex mask applied to the true displacement). The ``local`` experiment scores the same partial
  poses for every method against the ground truth's diagonal.
"""

from __future__ import annotations

import dataclasses

import torch

from ..checkpoint import build_model, model_kind
from .context import Context, Outcome, experiment
from .sheets import full_resolution_errors, full_resolution_sheet, partial_pose_scores

__all__ = ["with_local_features", "full_resolution", "partial_poses"]


def with_local_features(model, at: str):
    """A second PaNDaS model with ``model``'s weights, dtype and device whose ``u = g(S)`` is
    computed at ``at`` (``"fine"`` or ``"coarse"``, ``config.local_features_at``); ``model`` is left
    as it is, and the global random state too."""
    p = next(model.parameters())
    with torch.random.fork_rng(devices=[]):
        twin = build_model(dataclasses.replace(model.config, local_features_at=at), "pandas")
    twin.to(device=p.device, dtype=p.dtype)
    twin.load_state_dict(model.state_dict())
    return twin.eval()


def _pandas_models(ctx: Context) -> dict:
    return {name: m for name, m in ctx.models.items() if model_kind(m) == "pandas"}


@experiment("full_resolution", default=False)
def full_resolution(ctx: Context) -> Outcome:
    """Test poses of a coarse-trained model, decoded on the coarse mesh and on the full one."""
    ds = ctx.ds
    coarse = {name: m for name, m in _pandas_models(ctx).items()
              if m.coarse_map(m.prepare(ds.V[ds.source_index], ds.F)) is not None}
    if not coarse:
        return Outcome.skip("no learned model encodes on a coarse mesh (config.encode_faces)")
    if not ctx.test:
        return Outcome.skip("the dataset has no test split")
    sym = set(int(j) for j in ds.meta.get("generator", {}).get("symmetric_targets", {}).values()) & set(ctx.test)
    subset = ["symmetric_targets" if i in sym else "random_poses" for i in ctx.test]
    rand = [k for k, s in enumerate(subset) if s == "random_poses"]
    out = Outcome()
    for name, model in coarse.items():
        e = full_resolution_errors(model, ds, ctx.test)
        for k, sub in enumerate(subset):
            out.add(name, {"rms_over_diag": e["full"][k], "rms_over_diag_coarse": e["coarse"][k]}, sub)
        sheet = {"test": full_resolution_sheet(e)}
        for sub in ("random_poses", "symmetric_targets"):
            rows = [k for k, s in enumerate(subset) if s == sub]
            if rows:
                sheet[sub] = full_resolution_sheet(e, rows)
        if rand:
            at = "coarse" if model.config.local_features_at == "fine" else "fine"
            t = full_resolution_errors(with_local_features(model, at), ds, [ctx.test[k] for k in rand])
            out.extend(f"{name}_{at}_features", ({"rms_over_diag": f, "rms_over_diag_coarse": c}
                                                 for f, c in zip(t["full"], t["coarse"])), "random_poses")
            sheet[f"{at}_features"] = full_resolution_sheet(t)
        out.summaries[name] = sheet
        if ctx.wants("identity") and "identity" not in out.rows:
            for k, sub in enumerate(subset):
                out.add("identity", {"rms_over_diag": e["identity"][k], "rms_over_diag_coarse": e["identity_coarse"][k]},
                        sub)
    return out


@experiment("partial_poses", default=False)
def partial_poses(ctx: Context) -> Outcome:
    """The item sheet of every partial pose under its mask (PaNDaS models)."""
    ds = ctx.ds
    items = ctx.take((k, j) for k, _ in ctx.identities for j in range(len(ds.partials_of(k))))
    if not items:
        return Outcome.skip("the dataset has no ground-truth partial poses")
    models = _pandas_models(ctx)
    if not models:
        return Outcome.skip("no PaNDaS model to decode with")
    out = Outcome()
    for n, (name, model) in enumerate(models.items()):
        sheets = {}
        for k, _ in ctx.identities:
            mine = [j for kk, j in items if kk == k]
            if not mine:
                continue
            sheets[k] = partial_pose_scores(model, ds, mine, identity=k)
            for r in sheets[k]["items"]:
                sub = ctx.tag(r["item"], k)
                out.add(name, {"partial_rms_over_diag": r["rms_over_diag"],
                               "partial_rms_over_diag_inside": r["rms_over_diag_inside"],
                               "partial_rms_over_diag_outside": r["rms_over_diag_outside"],
                               "outside_displacement_mean": r["outside_displacement_mean"],
                               "outside_displacement_max": r["outside_displacement_max"],
                               "locality": r["locality"]}, sub)
                for ref, key in (("identity", "partial_motion_rms_over_diag"),
                                 ("vertex_blend", "vertex_blend_rms_over_diag")):
                    if n == 0 and ctx.wants(ref):  # the references do not depend on the model
                        out.add(ref, {"partial_rms_over_diag": r[key]}, sub)
        out.summaries[name] = sheets[0] if list(sheets) == [0] else {str(k): v for k, v in sheets.items()}
    return out
