"""Solutions to the exercises of ``04_diffusionnet_features.ipynb``."""
from __future__ import annotations

import numpy as np
import scipy.sparse.linalg as sla
import torch

from pandas_nb.operators import cotan_laplacian, heat_diffusion, mass_matrix


def backward_euler(V, F, spike: int, t: float) -> np.ndarray:
    """Exercise 1: ``(M + t L) u = M f`` for a unit spike at vertex ``spike``.

    One implicit Euler step multiplies mode ``k`` by ``1 / (1 + lambda_k t)`` instead of
    ``exp(-lambda_k t)``. For large ``lambda_k t`` the first is much larger (``1 / (lambda t)``
    against an exponential), so high frequencies survive: the peak is sharper and higher than the
    exact heat kernel's (compare :func:`peaks`). The heat method only needs the direction of the
    gradient of ``u``, which this approximation gets right.
    """
    M = mass_matrix(V, F)
    f = np.zeros(len(V))
    f[spike] = 1.0 / M.diagonal()[spike]
    return sla.spsolve((M + t * cotan_laplacian(V, F)).tocsc(), M @ f)


def peaks(V, F, spike: int, t: float, basis) -> dict:
    """Exercise 1, comparison: peak value of the backward-Euler and of the spectral heat (with the
    eigenpairs ``basis``) at the spike."""
    M = mass_matrix(V, F).diagonal()
    f = np.zeros(len(V))
    f[spike] = 1.0 / M[spike]
    spectral = heat_diffusion(basis.evals, basis.evecs, M, f, t)
    return {"backward Euler": float(backward_euler(V, F, spike, t)[spike]), "spectral": float(spectral[spike])}


def diffused_channel(model, ctx, c: int) -> np.ndarray:
    """Exercise 2: channel ``c`` of block 0 of ``g`` after diffusion, ``Phi exp(-Lambda t) Phi^T M h_c``."""
    with torch.no_grad():
        h = model.g.first(ctx.x_in)[:, c].double().numpy()
    t = max(float(model.g.blocks[0].diffusion.diffusion_time[c].detach()), 1e-8)
    ops = ctx.ops
    return heat_diffusion(ops.evals.double().numpy(), ops.evecs.double().numpy(), ops.mass.double().numpy(), h, t)


def remeshed_pc2(model, faces: int = 3000) -> dict:
    """Exercise 3: PC2 of ``u`` on the hand meshed with ``faces`` faces, projected on the principal
    directions of the default mesh and compared at the nearest face centroids.

    Returns the RMS difference of PC2 and PC2's standard deviation on the default mesh. The
    difference is a fraction of the spread: the features carry over to a new triangulation, not
    exactly (the eigenbasis and the gradient operators change with the mesh).
    """
    import data_synth
    from scipy.spatial import cKDTree

    from pandas_nb.viz import pca

    def features(T):
        with torch.no_grad():
            return model.local_features(model.prepare(T.V, T.F)).double().numpy()

    ref, other = data_synth.make_template("hand"), data_synth.make_template("hand", faces=faces, rigid=True)
    u, u2 = features(ref), features(other)
    mean, directions, _ = pca(u, 2)
    pc2, pc2_other = (u - mean) @ directions[1], (u2 - mean) @ directions[1]
    nearest = cKDTree(other.V[other.F].mean(axis=1)).query(ref.V[ref.F].mean(axis=1))[1]
    return {"rms difference": float(np.sqrt(np.mean((pc2 - pc2_other[nearest]) ** 2))), "spread": float(pc2.std())}


def without_diffusion(checkpoint: str = "hand", n_poses: int = 4, seed: int = 0) -> dict:
    """Exercise 4: RMS change of the reconstructions (fraction of the bounding-box diagonal) when
    every diffusion time of ``g``, or of the encoder ``f``, is set to 0, for random poses (each
    variant is a fresh copy of the checkpoint)."""
    import data_synth

    from pandas_nb.mesh import bounding_box_diagonal
    from pandas_nb.checkpoint import load_checkpoint

    hand = data_synth.make_template("hand")
    targets = hand.pose(data_synth.sample_poses(hand, n_poses, np.random.default_rng(seed)))
    diag = bounding_box_diagonal(hand.V)

    def reconstruct(m):
        ctx_S = m.prepare(hand.V, hand.F)
        with torch.no_grad():
            return np.stack([m.forward(ctx_S, m.prepare(T, hand.F)).double().numpy() for T in targets])

    base = reconstruct(load_checkpoint(checkpoint))
    out = {}
    for name in ("g", "f"):
        m = load_checkpoint(checkpoint)
        net = m.g if name == "g" else m.f.features
        with torch.no_grad():
            for block in net.blocks:
                block.diffusion.diffusion_time.zero_()
        X = reconstruct(m)
        out[name] = float(np.sqrt(np.mean(np.sum((X - base) ** 2, axis=-1))) / diag)
    return out
