"""Solutions to the exercises of ``09_evaluation.ipynb``."""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

import data_synth
from pandas_nb.baselines import JacobianInterpolation, linear_interpolation
from pandas_nb.evaluate import EvalSettings, evaluate
from pandas_nb.interpolate import Interpolator
from pandas_nb.metrics import rms_over_diag
from pandas_nb.operators import icosphere


def centred_rms(X, T) -> float:
    """Exercise 1: RMS over vertices of ``(X - mean X) - (T - mean T)``, over T's bounding-box diagonal."""
    d = (X - X.mean(0)) - (T - T.mean(0))
    return float(np.sqrt((d ** 2).sum(1).mean()) / np.linalg.norm(T.max(0) - T.min(0)))


def half_rotation(degrees: float = 120.0) -> dict:
    """Exercise 2: the icosphere turned by ``degrees`` about z; the largest vertex distance of the
    Jacobian interpolation and of linear blending at t = 0.5 to the sphere turned by half the angle
    (centroids removed). Jacobian: round-off; linear: the chord, shorter than the arc."""
    V, F = icosphere(2)
    R = Rotation.from_euler("z", degrees, degrees=True).as_matrix()
    half = V @ Rotation.from_euler("z", degrees / 2, degrees=True).as_matrix().T
    T = V @ R.T
    out = {}
    for name, X in (("jacobian", JacobianInterpolation(V, T, F)(0.5)), ("linear", linear_interpolation(V, T)(0.5))):
        out[name] = float(np.abs((X - X.mean(0)) - (half - half.mean(0))).max())
    return out


def ranking_by_seed(model, seeds=(2, 3), work=None) -> dict:
    """Exercise 3: seed -> {(experiment, method): RMS/diag} on fresh 40-shape hand datasets."""
    import tempfile

    out = {}
    for seed in seeds:
        folder = tempfile.mkdtemp(prefix=f"lesson09_{seed}_", dir=work)
        data_synth.make_dataset("hand", 40, seed, folder, progress=False)
        ev = evaluate({"pandas": model}, folder, experiments=["reconstruction", "interpolation"],
                      methods=["pandas", "jacobian_interp", "linear", "arap"], settings=EvalSettings.for_environment())
        out[seed] = {(r["experiment"], r["method"]): r["value"] for r in ev.results if r["metric"] == "rms_over_diag"}
    return out


def fist_paths(model, frames: int = 9) -> dict:
    """Exercise 4: RMS/diag per frame of PaNDaS, Jacobian interpolation and linear blending along ``fist``.

    The fingertips turn by more than 180 degrees, so their rotation vectors are taken the short way
    round: in between the tips swing the wrong way, while at t = 1 the Jacobians are the target's
    own and the Poisson fit is exact again.
    """
    hand = data_synth.make_template("hand")
    S, F = hand.V, hand.F
    _, truth = data_synth.sequence(hand, "fist", frames)
    ts = np.linspace(0.0, 1.0, frames)
    paths = {"pandas": Interpolator(model, (S, F), (truth[-1], F)).frames(ts),
             "jacobian_interp": np.stack([JacobianInterpolation(S, truth[-1], F)(t) for t in ts]),
             "linear": np.stack([linear_interpolation(S, truth[-1])(t) for t in ts])}
    return {name: [rms_over_diag(X, T, align="centroid") for X, T in zip(P, truth)] for name, P in paths.items()}
