"""Kernel-side cost of one slider step of the widgets, without a browser.

For a data_synth hand at about 5k and 20k faces (target: the last pose of the "fist" motion):

- decode: one Jacobian interpolation step, ``JacobianInterpolation(t)`` (polar-interpolated
  Jacobians + one Poisson solve on the factor computed once). That is what a PaNDaS slider step
  costs besides the network.
- buffer update: ``Viewer.update(vertices=X)``: float32 conversion, the traitlets assignment on
  the same ``BufferAttribute`` and the widget's state serialisation (ipywidgets runs
  ``send_state`` even with the dummy comm outside a kernel; only the socket write is missing).
- slider step (decode): ``player.t_slider.value = t`` on an InterpolationPlayer with a decoder
  and an empty cache: slider callback, decode, buffer update.
- playback (precomputed frames): the same slider step on a player given ``frames (K, n, 3)``.
- static PNG: ``viz.render`` of one frame (matplotlib, 400 x 400 px), median of 3.
- learned PaNDaS slider step (the classroom demo, :class:`pandas_nb.demo.app.DemoApp` on the shipped
  ``body`` model, 5000 faces, target ``raise_arms``): ``app.t_slider.value = t`` on a t not decoded
  yet, i.e. slider callback, one generator pass on the masked faces, one Poisson solve, the buffer
  update and the locality number; with the gallery's default ball mask and with every face
  masked. Also the radius slider step (new mask, colours, and the frame decoded again).

Medians (and 90th percentiles) over ``--steps`` steps, milliseconds. Usage::

    python benchmarks/bench_viz.py [--faces 5000 20000] [--steps 200]
"""
from __future__ import annotations

import argparse
import time

import numpy as np


def _times(fn, steps):
    out = []
    for k in range(steps):
        t0 = time.perf_counter()
        fn(k)
        out.append(1e3 * (time.perf_counter() - t0))
    return np.array(out)


def bench(faces, steps):
    import data_synth
    from pandas_nb import viz
    from pandas_nb.baselines import JacobianInterpolation

    hand = data_synth.make_template("hand", faces=faces)
    V, F = np.array(hand.V), np.array(hand.F)
    V_T = data_synth.sequence(hand, "fist", 2)[1][-1]
    t0 = time.perf_counter()
    interp = JacobianInterpolation(V, V_T, F)
    precompute = 1e3 * (time.perf_counter() - t0)
    ts = np.random.default_rng(0).random(steps)
    decode = _times(lambda k: interp(ts[k]), steps)
    frames = np.stack([interp(t) for t in np.linspace(0, 1, 16)])
    viewer = viz.plot(V, F, hand.labels, static_fallback=False)
    update = _times(lambda k: viewer.update(vertices=frames[k % 16]), steps)
    n_steps = steps + 1          # every step lands on a frame not decoded yet
    player = viz.InterpolationPlayer(V, F, decode=interp, n_steps=n_steps, lookahead=0,
                                     static_fallback=False)
    order = np.random.default_rng(1).permutation(np.arange(1, n_steps))[:steps]
    step = _times(lambda k: setattr(player.t_slider, "value", float(player.ts[order[k]])), steps)
    K = 64
    played = viz.InterpolationPlayer(V, F, frames=np.stack([interp(t) for t in np.linspace(0, 1, K)]),
                                     static_fallback=False)
    playback = _times(lambda k: setattr(played.play, "value", (k + 1) % K), steps)
    player.close()
    played.close()
    static = _times(lambda k: viz.render(frames[k], F, hand.labels, cmap="tab20"), 3)
    return {"faces": len(F), "vertices": len(V), "precompute": precompute, "decode": decode,
            "update": update, "step": step, "playback": playback, "static": static}


def _wall_and_cpu(fn, steps):
    """(wall ms, CPU ms of this process) per call; on busy shared cores the CPU time is the
    better estimate of what a step costs on idle ones (torch runs on one thread here)."""
    wall, cpu = [], []
    for k in range(steps):
        t0, c0 = time.perf_counter(), time.process_time()
        fn(k)
        wall.append(1e3 * (time.perf_counter() - t0))
        cpu.append(1e3 * (time.process_time() - c0))
    return np.array(wall), np.array(cpu)


def bench_learned(steps, model="body"):
    """Kernel-side slider steps of the demo app on a shipped model (see the module docstring)."""
    import tempfile

    from pandas_nb.demo.app import DemoApp

    n_steps = steps + 1
    with tempfile.TemporaryDirectory() as tmp:
        app = DemoApp([model], out_dir=tmp, n_steps=n_steps)
        g = app.state.gallery
        order = np.random.default_rng(2).permutation(np.arange(n_steps))[:steps]
        order = order[order != app._k]

        def step(k):
            app._frames.clear()          # every step decodes
            app.t_slider.value = float(app.ts[order[k % len(order)]])

        ball = _wall_and_cpu(step, steps)
        masked = float(np.mean(app.editor.mask_faces > 0))
        radii = app.editor.radius_slider.value * (1 + 0.3 * np.sin(np.arange(steps)))
        radius = _wall_and_cpu(lambda k: setattr(app.editor.radius_slider, "value", float(radii[k])), steps)
        app.editor.load_mask(np.ones(len(g.F)))
        full = _wall_and_cpu(step, steps)
    return {"model": model, "faces": len(g.F), "vertices": len(g.V), "ball": ball, "radius": radius, "full": full,
            "masked_fraction": masked}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--faces", type=int, nargs="+", default=[5000, 20000])
    p.add_argument("--steps", type=int, default=200)
    a = p.parse_args(argv)
    from pandas_nb.operators import icosphere
    from pandas_nb.baselines import JacobianInterpolation

    V, F = icosphere(2)                   # warm up: imports and first-call costs out of the table
    JacobianInterpolation(V, 1.1 * V, F)(0.5)
    rows = [bench(f, a.steps) for f in a.faces]
    fmt = lambda x: f"{np.median(x):7.2f} ({np.percentile(x, 90):6.2f})"
    print(f"median (p90) ms over {a.steps} steps; decode = Jacobian interpolation + Poisson solve "
          "(no network); precompute = polar factors + Poisson factorisation, once")
    print(f"{'faces':>6} {'verts':>6} {'precompute':>10}  {'decode':>16}  {'buffer update':>16}  "
          f"{'slider step':>16}  {'playback':>16}  {'static PNG':>10}")
    for r in rows:
        print(f"{r['faces']:6d} {r['vertices']:6d} {r['precompute']:10.1f}  {fmt(r['decode'])}  "
              f"{fmt(r['update'])}  {fmt(r['step'])}  {fmt(r['playback'])}  {np.median(r['static']):10.0f}")
    print("slider step = slider callback + decode + buffer update (cold cache); "
          "playback = step through precomputed frames (buffer update only)")
    import torch

    torch.set_num_threads(1)         # as in the demo's kernel (pandas-nb demo sets OMP_NUM_THREADS=1)
    r = bench_learned(a.steps)
    print(f"\nlearned PaNDaS (demo app, shipped {r['model']!r}: {r['faces']} faces, {r['vertices']} vertices), "
          f"kernel side, median (p90) ms over {a.steps} steps: wall time | CPU time of the process")
    for key, what in [("ball", f"t slider step, default ball mask ({100 * r['masked_fraction']:.0f}% of the faces)"),
                      ("full", "t slider step, every face masked"),
                      ("radius", "radius slider step (mask + colours + decode)")]:
        wall, cpu = r[key]
        print(f"  {what:52s} {fmt(wall)} | {fmt(cpu)}")


if __name__ == "__main__":
    main()
