"""The README's main job on a small default scene. Units: N, mm, s, tonne.

Scene ``four-point-shear`` (default): the paper's Section 6 experiment at its smallest size — Ballatore's
double-notched beam D = 50 mm, c/D = 0.2 (thickness 30 mm to keep it to about a minute), fully latticed, loaded
through the steel lever beam (an elastic FE region, gmsh + dolfinx, statically condensed onto its bearing pads) under
actuator displacement control, to well past the peak. :mod:`csl_fem.experiments.four_point_shear` is the full
experiment (all sizes, three seeds, partial lattice; script ``problems/four_point_shear.py``); this runs its
``run_one`` with the smoke-test scene. Writes into ``out``:
load_displacement.png (F–δ of the actuator and the sum of the supports), F1_delta1.png, F2_delta2.png, energies.png
(internal, dissipated normal/tangential, kinetic), crack_map.png, curves.csv, history.csv/.npz, the ParaView files
damage_peak/struts.pvd and damage_post_peak/struts.pvd (per-strut damage, crack opening, dissipated energy),
struts.pvd (time series), particles/facets/struts/surface.vtu of the meso-structure, summary.json.

Scene ``tension``: a 50 mm cube pulled to failure between two glued platens (the top one free to rotate), lattice
only (history.csv/.npz, struts.pvd + fields/, load_displacement.png, summary.json, the meso-structure's VTU files).
"""
from __future__ import annotations

import json
import os
import time

import numpy as np


SCENES = ("four-point-shear", "tension")


def run_demo(out="out/demo", scene="four-point-shear", seed=1, progress=True):
    """Run the README's main job; returns the summary dict (also written to out/summary.json)."""
    if scene not in SCENES:
        raise ValueError(f"scene = {scene!r} is invalid: use one of {SCENES}")
    if scene == "tension":
        return run_demo_tension(out, seed=seed, progress=progress)
    return run_demo_four_point_shear(out, seed=seed, progress=progress)


def run_demo_four_point_shear(out="out/demo", seed=1, progress=True):
    import shutil
    from .io.paraview import write_mesostructure
    t0 = time.perf_counter()
    from .experiments import four_point_shear as fps
    os.makedirs(out, exist_ok=True)
    s, _ = fps.run_one(D=fps.SMOKE["D"], c_over_D=0.2, lattice="full", seed=seed, thickness=fps.SMOKE["thickness"],
                       field_every=2000, out=out, progress=progress, verbose=False)
    from .io.atomic import atomic_path
    with atomic_path(os.path.join(out, "load_displacement.png")) as tmp:
        shutil.copyfile(os.path.join(out, "F_delta.png"), tmp)
    meso = fps.build_scene(fps.SMOKE["D"], 0.2, "full", seed, fps.SMOKE["thickness"], None)["meso"]
    write_mesostructure(meso, out)
    s = dict(s)
    s.update({"scene": "four-point-shear", "wall_s": time.perf_counter() - t0})
    from .io.atomic import write_text
    write_text(os.path.join(out, "summary.json"), json.dumps(s, indent=1, default=float))
    return s


def run_demo_tension(out="out/demo", size=50.0, seed=1, strain=6e-4, duration=1.5e-3, progress=True):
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
    from .io.atomic import atomic_path, write_text
    with atomic_path(png) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    plt.close(fig)
    s = meso.summary()
    s.update({"scene": "tension", "tension_strength_MPa": float(stress.max()), "n_steps": int(res.n_steps), "dt_s": res.dt,
              "dt_critical_s": res.dt_critical, "energy_balance_error": res.energy_balance_error,
              "wall_s": time.perf_counter() - t0})
    write_text(os.path.join(out, "summary.json"), json.dumps(s, indent=2))
    return s
