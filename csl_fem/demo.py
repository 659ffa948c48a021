"""The README's main job on a small default scene: a 50 mm cube of the paper's Section 6 concrete, generated,
then pulled to failure between two glued platens (the top one free to rotate). Units: N, mm, s, tonne.

Writes into ``out``: mesostructure.npz, the ParaView files of the meso-structure, history.csv/.npz,
struts.pvd + fields/ (damage, crack opening, dissipated energy per strut), load_displacement.png, summary.json.
"""
from __future__ import annotations

import json
import os
import time

import numpy as np


def run_demo(out="out/demo", size=50.0, seed=1, strain=6e-4, duration=1.5e-3, progress=True):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .geometry.mesostructure import GenerationOptions, generate
    from .geometry.shapes import Box
    from .io.paraview import write_mesostructure
    from .lattice.model import build_model
    from .solver.bcs import Platen
    from .solver.explicit import ExplicitSolver
    from .solver.loading import PiecewiseLinear

    t0 = time.perf_counter()
    os.makedirs(out, exist_ok=True)
    meso = generate(Box((size, size, size)), options=GenerationOptions(seed=seed))
    meso.save(os.path.join(out, "mesostructure.npz"))
    write_mesostructure(meso, out)
    model = build_model(meso)
    # constant rate, with a short soft start (a velocity jump at t = 0 is an impact) and no stop at t_end
    d = strain * size
    hist = PiecewiseLinear((0.0, 0.05 * duration, 0.1 * duration, 2 * duration), (0.0, 0.01 * d, 0.05 * d, 2 * d))
    bcs = [Platen.displacement(meso.nodes_on("z0"), 2, 0.0, name="bottom"),
           Platen.displacement(meso.nodes_on("z1"), 2, hist, rotation="free", name="top")]
    solver = ExplicitSolver(model, bcs, t_end=duration, output_every=20, field_every=400, out_dir=out,
                            progress=progress)
    res = solver.run()
    h = res.history
    area = size * size
    stress = h["top_force"] / area
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    ax[0].plot(h["top_disp"] * 1e3, stress, "k-")
    ax[0].set_xlabel("platen displacement δ [µm]")
    ax[0].set_ylabel("nominal stress F/A [MPa]")
    ax[0].set_title(f"uniaxial tension, {size:g} mm cube, seed {seed}")
    ax[0].grid(alpha=0.3)
    ax[1].plot(h["top_disp"] * 1e3, h["W_ext"], label="external work")
    ax[1].plot(h["top_disp"] * 1e3, h["W_int"] - h["W_diss_N"] - h["W_diss_T"], label="elastic")
    ax[1].plot(h["top_disp"] * 1e3, h["W_diss_N"], label="dissipated, normal")
    ax[1].plot(h["top_disp"] * 1e3, h["W_diss_T"], label="dissipated, tangential")
    ax[1].plot(h["top_disp"] * 1e3, h["E_kin"], label="kinetic")
    ax[1].set_xlabel("platen displacement δ [µm]")
    ax[1].set_ylabel("energy [N·mm]")
    ax[1].legend(fontsize=8)
    ax[1].grid(alpha=0.3)
    fig.tight_layout()
    png = os.path.join(out, "load_displacement.png")
    fig.savefig(png, dpi=120)
    plt.close(fig)
    s = meso.summary()
    s.update({"tension_strength_MPa": float(stress.max()), "n_steps": int(res.n_steps), "dt_s": res.dt,
              "dt_critical_s": res.dt_critical, "energy_balance_error": res.energy_balance_error,
              "wall_s": time.perf_counter() - t0})
    with open(os.path.join(out, "summary.json"), "w") as f:
        json.dump(s, f, indent=2)
    return s
