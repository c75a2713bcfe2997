"""Solutions to the exercises of ``05_training.ipynb``."""
from __future__ import annotations

import dataclasses

import numpy as np

from pandas_nb.mesh import face_normals
from pandas_nb.metrics import rms_over_diag


def val_baseline(ds) -> float:
    """Exercise 1: the mean, over the validation poses, of the RMS error over the diagonal of the
    source moved to each pose's centroid (the error of predicting "no motion")."""
    return float(np.mean([rms_over_diag(ds.source, ds.V[i], align="centroid") for i in ds.split("val")]))


def identity_normal_term(V_S, T, F) -> float:
    """Exercise 2: with identity Jacobians every face of the source keeps its normal, so the normal
    term is the mean over faces of ``1 - n_j(T) . n_j(S)``: how much the pose turned the faces."""
    return float(np.mean(1.0 - (face_normals(V_S, F) * face_normals(T, F)).sum(1)))


def lambda_raw(lambda_n: float, diag: float) -> float:
    """Exercise 3: the loss is ``mse / s^2 + lambda_n * N``; times ``s^2`` it is ``mse_raw + lambda_n s^2 N``,
    so the weight on raw coordinates is ``lambda_n s^2`` (the paper's convention, with the vertex term a
    mean over coordinates; with the mean over vertices of squared distances it is 3 times that)."""
    return float(lambda_n * diag ** 2)


def louder_normal_term(ds, config, settings, factor: float = 100.0, train=None) -> dict:
    """Exercise 4: the control pair of section 4 with ``lambda_n`` multiplied by ``factor``; returns the
    final training normal term and validation RMS of both runs. A hundred times the preset's weight
    makes the normal term a sizeable share of the loss: the normals then improve measurably, and the
    vertex error can suffer, since the model trades one for the other."""
    from pandas_nb.train import train as run

    run = train or run
    out = {}
    for name, lam in (("louder", config.lambda_n * factor), ("off", 0.0)):
        r = run(ds, model_config=dataclasses.replace(config, lambda_n=lam), train_config=settings, progress=False)
        out[name] = {"normal": float(np.mean(r.curves["normal"][-10:])), "val_rms": r.metrics["val"]["rms_over_diag_mean"]}
    return out


def overfit(ds, model_config, train_config, n: int = 12, seed: int = 3) -> dict:
    """Exercise 5: train ``train_config`` on a dataset of ``n`` hand shapes and score the model on its
    own training poses and on the validation poses of ``ds`` (the same hand, other poses).

    With a dozen poses the model can fit each of them, and the training error falls well below the
    error on new poses: the gap between the two is overfitting. More (or more varied) training
    shapes close it; an earlier stop (the plateau rule keeps the best validation) limits it.
    Returns the mean RMS / diagonal on both.
    """
    import tempfile

    import data_synth
    from pandas_nb.dataset import load_dataset
    from pandas_nb.evaluate import evaluate_reconstruction
    from pandas_nb.train import train

    few = load_dataset(data_synth.make_dataset("hand", n=n, seed=seed, out=tempfile.mkdtemp(), progress=False))
    run = train(few, model_config=model_config, train_config=train_config, progress=False)
    on_train = [k for k in few.split("train") if k != few.source_index]
    return {"train": evaluate_reconstruction(run.model, few, on_train)["rms_over_diag_mean"],
            "new poses": evaluate_reconstruction(run.model, ds, list(ds.split("val"))[:40])["rms_over_diag_mean"]}
