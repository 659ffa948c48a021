#!/usr/bin/env python3
"""Nooru-Mohamed mixed-mode fracture test (paper Section 7, Figs. 13–14) on the CSL lattice.

Units: N, mm, s, tonne (forces reported in kN).

Specimen: 200 × 200 × 50 mm plate, two 25 × 5 mm notches at mid-height (csl_fem.geometry.shapes.nooru_mohamed_plate):
x horizontal (shear direction), y vertical (tension direction), z through the thickness.

Loading frames (decision, docs/validation_nooru_mohamed.md): the two L-shaped steel frames of the test are rigid
(no rotation) and glued to the specimen: the *lower* frame holds the bottom face and the right side below the notch
band (y ≤ 100 − 12.5 mm); the *upper* frame holds the top face and the left side above the notch band
(y ≥ 100 + 12.5 mm). The lower frame is fixed; the upper frame translates in y (tension, F_T, δ_T) and in x (shear,
F_S, δ_S), each under displacement or load control, switchable during the run (paths 4). Default frame model
"sliding": the top/bottom faces slide freely in x on their frames, so the shear goes only through the lateral
half-faces (model "rigid-L": one rigid body per L-frame, the shear then enters through the glued top/bottom faces and
the plate fails along them). The frames hold the glued skin: the surface nodes and every node within GRIP = 5 mm
(d_a/2) of the glued faces, i.e. the outermost aggregates (with the surface nodes only, the surface-node struts fail
along the glued faces under the frames' restraining couple). δ_T is measured as in the test, over a 65 mm
base across the notch band: the mean u_y of the surface nodes within 2 mm of y = 132.5 minus those near y = 67.5,
on the front and back faces within 30 mm of the two sides.

Paths: 0 (tension), shear, 4a/4b/4c (F_S held at 5 / 10 / 27.38 kN under load control, then tension under
displacement control), 6a/6b/6c (proportional δ_T/δ_S = 1, 2, 3).

Run:
    python problems/nooru_mohamed.py --path 0 4a 4b --seeds 1 2 3 --out out/nm --json out/nm/summary.json
    python problems/nooru_mohamed.py --smoke --json /tmp/nm.json           # seconds (CI)
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

from csl_fem.geometry.mesostructure import GenerationOptions, generate
from csl_fem.geometry.shapes import nooru_mohamed_plate
from csl_fem.geometry.sieve import mix_for_d0
from csl_fem.io import plots
from csl_fem.io.results import strut_fields
from csl_fem.lattice.model import build_model
from csl_fem.solver.bcs import Fixed, Platen, Segment
from csl_fem.solver.explicit import ExplicitSolver
from csl_fem.solver.loading import PiecewiseLinear

PATH_SHEAR = {"4a": 5e3, "4b": 10e3, "4c": 27.38e3}     # N, held shear force of paths 4
PATH_RATIO = {"6a": 1.0, "6b": 2.0, "6c": 3.0}          # δ_T/δ_S of paths 6
PAPER = {"0": {"peak_T_kN": 17.40, "exp": 16.82}, "shear": {"peak_S_kN": 32.80, "exp": 27.38},
         "4a": {"reduction": 0.09, "exp": 0.119}, "4b": {"reduction": 0.22, "exp": 0.295}}
PATH_DURATION = {"shear": 2.0, "6a": 2.0, "6b": 2.0, "6c": 2.0}   # × t_end: these peak (or soften) later
ALL_PATHS = ("0", "shear", "4a", "4b", "4c", "6a", "6b", "6c")


FRAME_MODELS = ("sliding", "rigid-L")
FACE_ZONE = 10.0  # mm: diss_frac_faces = share of the dissipated energy within GRIP + FACE_ZONE of top/bottom
GRIP = 5.0      # mm, depth of the glued skin the rigid frames hold: d_a/2 (docs/validation_nooru_mohamed.md)


def frames(meso, size, band=12.5):
    """Node sets of the lower and upper L-frames (see the module docstring)."""
    lower, upper, _, _ = frame_sets(meso, size, band)
    return lower, upper


def frame_sets(meso, size, band=12.5, grip=0.0):
    """(lower, upper, lower side patch, upper side patch): the L-frames and their lateral half-face patches.
    grip > 0 (mm) adds every node (particles included) within that depth of the glued faces."""
    x = meso.x
    mid = size / 2
    bottom, top = meso.nodes_on("y0"), meso.nodes_on("y1")
    right, left = meso.nodes_on("x1"), meso.nodes_on("x0")
    if grip > 0:
        all_ = np.arange(len(x))
        bottom = np.union1d(bottom, all_[x[:, 1] <= grip])
        top = np.union1d(top, all_[x[:, 1] >= size - grip])
        right = np.union1d(right, all_[x[:, 0] >= size - grip])
        left = np.union1d(left, all_[x[:, 0] <= grip])
    right_lo = right[x[right, 1] <= mid - band]
    left_up = left[x[left, 1] >= mid + band]
    return np.union1d(bottom, right_lo), np.union1d(top, left_up), right_lo, left_up


def frame_bcs(meso, size, tension, shear, model="sliding", band=12.5, grip=GRIP):
    """Boundary conditions of the two rigid L-frames (no rotation), for the frame model ``model``:

    * "rigid-L": each L-frame is one rigid body glued to its top/bottom face and its lateral half-face; the upper
      one translates in y (T) and x (S). The shear then enters mostly through the glued top/bottom faces.
    * "sliding" (default): as "rigid-L" in y and z, but the top/bottom faces slide frictionlessly in x on their
      frame, so the shear force F_S goes only through the lateral half-faces (left-upper pushed by the upper
      frame, right-lower held by the lower one) and the tension F_T through the top/bottom faces (+ patches).
    """
    lower, upper, right_lo, left_up = frame_sets(meso, size, band, grip)
    if model == "rigid-L":
        return [Fixed(lower, (0, 1, 2), name="lower_frame"),
                Platen(upper, 1, tension, rotation="locked", lateral="free", name="T"),
                Platen(upper, 0, shear, rotation="locked", lateral="free", name="S"),
                Fixed(upper, (2,), name="upper_frame_z")]
    if model == "sliding":
        return [Fixed(lower, (1, 2), name="lower_frame"),
                Fixed(right_lo, (0,), name="lower_frame_x"),
                Platen(upper, 1, tension, rotation="locked", lateral="free", name="T"),
                Platen(left_up, 0, shear, rotation="locked", lateral="free", name="S"),
                Fixed(upper, (2,), name="upper_frame_z")]
    raise ValueError(f"unknown frame model '{model}': use one of {list(FRAME_MODELS)}")


def extensometer(meso, size, base=65.0, tol=2.0, side=30.0):
    """δ_T over the 65 mm base: mean u_y of surface nodes near y = mid ± base/2 close to both sides."""
    x = meso.x
    surf = meso.is_surface
    near_side = (x[:, 0] < side) | (x[:, 0] > size - side)
    mid = size / 2
    up = np.nonzero(surf & near_side & (np.abs(x[:, 1] - (mid + base / 2)) < tol))[0]
    lo = np.nonzero(surf & near_side & (np.abs(x[:, 1] - (mid - base / 2)) < tol))[0]
    if len(up) == 0 or len(lo) == 0:
        raise ValueError("no surface nodes near the extensometer points: the specimen is too coarse")
    return lambda U: float(U[up, 1].mean() - U[lo, 1].mean())


def loading(path, v, t_end, force_scale=1.0):
    """Platen schedules (tension platen along y, shear platen along x) for a path at displacement rate v (mm/s)."""
    ramp = lambda rate, t0=0.0: PiecewiseLinear.soft_ramp(rate, 10 * t_end, 0.05 * t_end, start=t0)
    zero = PiecewiseLinear.constant(0.0)
    if path == "0":
        return (Segment(0.0, "displacement", ramp(v)),), (Segment(0.0, "load", zero),), t_end
    if path == "shear":
        return (Segment(0.0, "load", zero),), (Segment(0.0, "displacement", ramp(v)),), t_end
    if path in PATH_SHEAR:
        F = PATH_SHEAR[path] * force_scale
        t1 = 0.3 * t_end                       # shear force ramp under load control …
        t2 = 0.4 * t_end                       # … held, then tension under displacement control
        shear = (Segment(0.0, "load", PiecewiseLinear(tuple(np.linspace(0, t1, 9)),
                                                      tuple(F * (1 - np.cos(np.linspace(0, np.pi, 9))) / 2))),)
        tension = (Segment(0.0, "load", zero), Segment(t2, "displacement", ramp(v, t2)))
        return tension, shear, t_end + t2
    if path in PATH_RATIO:
        r = PATH_RATIO[path]
        return (Segment(0.0, "displacement", ramp(v)),), (Segment(0.0, "displacement", ramp(v / r)),), t_end
    raise ValueError(f"unknown path '{path}': valid paths are {list(ALL_PATHS)}")


def run_path(meso, model, size, path, v, t_end, out=None, output_every=50, progress=False, damping=0.0,
             force_scale=1.0, checkpoint_every=None, resume=False, dt_estimate="bound", frame_model="sliding",
             grip=None, dt_factor=0.9):
    """One loading path; force_scale scales the held shear forces of paths 4 (ligament area ratio for the smoke plate)."""
    tension, shear, t_stop = loading(path, v, t_end, force_scale)
    bcs = frame_bcs(meso, size, tension, shear, frame_model, grip=GRIP if grip is None else grip)
    ck = os.path.join(out, "checkpoint.h5") if (out and (checkpoint_every or resume)) else None
    solver = ExplicitSolver(model, bcs, t_end=t_stop, damping=damping, output_every=output_every,
                            monitors={"delta_T": extensometer(meso, size)}, out_dir=out, progress=progress,
                            field_every=None, checkpoint_every=checkpoint_every if ck else None, checkpoint_path=ck,
                            dt_estimate=dt_estimate, dt_factor=dt_factor)
    res = solver.run(resume_from=ck if (resume and ck and os.path.exists(ck)) else None)
    h = res.history
    d = {"path": path, "frames": frame_model, "grip_mm": GRIP if grip is None else grip,
         "n_steps": int(res.n_steps), "wall_s": res.wall_s, "dt_s": res.dt,
         "energy_balance_error": res.energy_balance_error,
         "peak_T_kN": float(h["T_force"].max()) / 1e3, "peak_S_kN": float(h["S_force"].max()) / 1e3,
         "min_T_kN_post_peak": float(h["T_force"][np.argmax(h["T_force"]):].min()) / 1e3,
         "W_diss_N": float(h["W_diss_N"][-1]), "W_diss_T": float(h["W_diss_T"][-1])}
    main_force = h["S_force"] if (path == "shear" or path in PATH_RATIO and PATH_RATIO[path] <= 1) else h["T_force"]
    d["peak_reached"] = bool(np.argmax(main_force) < 0.95 * len(main_force))   # the peak is not the last point
    g = GRIP if grip is None else grip
    diss = strut_fields(model, res.S)["dissipated"]
    yc = meso.contact_point[:, 1]
    near = (yc < g + FACE_ZONE) | (yc > size - g - FACE_ZONE)
    d["diss_frac_faces"] = float(diss[near].sum() / max(diss.sum(), 1e-300))
    if path in PATH_SHEAR:
        t2 = 0.4 * t_end
        held = h["time"] >= t2
        d["held_shear_kN"] = float(np.median(h["S_force"][held])) / 1e3
        d["peak_T_kN"] = float(h["T_force"][held].max()) / 1e3
    return res, d


def crack_png(meso, res, model, size, path, title):
    f = strut_fields(model, res.S)
    nb = [((0, size / 2 - 2.5, 0), (25, size / 2 + 2.5, 50)), ((size - 25, size / 2 - 2.5, 0), (size, size / 2 + 2.5, 50))]
    return plots.crack_map(path, meso, f["dissipated"], plane=(0, 1), title=title, notch_boxes=nb)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--path", nargs="+", default=["0"], help=f"loading paths, of {list(ALL_PATHS)} or 'all'")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--seeds", type=int, nargs="+", help="several meso-structures (mean and spread)")
    ap.add_argument("--smoke", action="store_true", help="tiny plate (100 mm, coarse), seconds")
    ap.add_argument("--rate", type=float, default=None, help="displacement rate of the controlled platens, mm/s")
    ap.add_argument("--t-end", dest="t_end", type=float, default=None,
                    help="duration of the displacement phase, s, for every path (default 6 ms, 1 ms with --smoke; "
                         f"× {PATH_DURATION} for those paths)")
    ap.add_argument("--damping", type=float, default=0.0, help="mass-proportional damping C, 1/s")
    ap.add_argument("--out", default=None, help="output directory (history CSV, PNGs)")
    ap.add_argument("--json", default=None, help="summary JSON")
    ap.add_argument("--progress", action="store_true", help="progress bar with the estimated time left")
    ap.add_argument("--checkpoint-every", dest="checkpoint_every", type=int, default=None,
                    help="write <out>/path_*/checkpoint.h5 every N steps (needs --out)")
    ap.add_argument("--resume", action="store_true", help="continue each path from its checkpoint if there is one")
    ap.add_argument("--dt-estimate", dest="dt_estimate", default="bound", choices=("bound", "power"),
                    help="critical step: Gershgorin bound (safe) or power iteration (larger steps)")
    ap.add_argument("--dt-factor", dest="dt_factor", type=float, default=0.9,
                    help="time step as a fraction of the estimated critical step, in (0, 1] (default 0.9)")
    ap.add_argument("--mass-scale", dest="mass_scale", type=float, default=1.0,
                    help="density multiplier (mass scaling; default 1). At a fixed platen speed it is the same "
                         "problem as a faster loading rate")
    ap.add_argument("--d0", type=float, default=None,
                    help="smallest aggregate size of the lattice, mm (default: the Section 6 mix, 4.75 mm)")
    ap.add_argument("--frames", default="sliding", choices=FRAME_MODELS,
                    help="loading-frame model: top/bottom faces sliding in x (shear through the lateral half-faces "
                         "only, default) or one rigid body per L-frame (rigid-L)")
    ap.add_argument("--grip", type=float, default=None,
                    help=f"the frames hold every node within this depth (mm) of their faces (default {GRIP} = d_a/2: "
                         "the surface nodes and the outermost aggregates); 0 = surface nodes only")
    a = ap.parse_args(argv)
    # under mpirun every rank runs the (deterministic) lattice loop and FE regions are condensed over COMM_WORLD;
    # only rank 0 writes files (csl_fem.parallel)
    from csl_fem.parallel import root_only
    a.out, a.json = root_only(a.out), root_only(a.json)
    paths = list(ALL_PATHS) if a.path == ["all"] else a.path
    seeds = a.seeds or [a.seed]
    if a.smoke:
        size, thick, nd = 100.0, 25.0, 12.5
        rate, t_end = a.rate or 40.0, a.t_end or 1.0e-3
    else:
        size, thick, nd = 200.0, 50.0, 25.0
        rate, t_end = a.rate or 10.0, a.t_end or 6.0e-3
    t0 = time.perf_counter()
    rows = []
    for seed in seeds:
        shape = nooru_mohamed_plate(size=size, thickness=thick, notch_depth=nd, notch_width=5.0)
        meso = generate(shape, mix_for_d0(a.d0), options=GenerationOptions(seed=seed))
        model = build_model(meso, mass_scale=a.mass_scale)
        for p in paths:
            out = os.path.join(a.out, f"path_{p}_seed{seed}") if a.out else None
            t_p = a.t_end if a.t_end else t_end * PATH_DURATION.get(p, 1.0)
            res, d = run_path(meso, model, size, p, rate, t_p, out=out, progress=a.progress, damping=a.damping,
                              force_scale=(size * thick) / (200.0 * 50.0), checkpoint_every=a.checkpoint_every,
                              resume=a.resume, dt_estimate=a.dt_estimate,
                              frame_model=a.frames, grip=a.grip, dt_factor=a.dt_factor)
            d.update(seed=seed, n_struts=model.n_struts, t_end_s=t_p)
            rows.append(d)
            print(f"[nooru-mohamed] path {p:5s} seed {seed}: peak F_T = {d['peak_T_kN']:.2f} kN, peak F_S = "
                  f"{d['peak_S_kN']:.2f} kN, {d['n_steps']} steps, {d['wall_s']:.1f} s, energy error "
                  f"{d['energy_balance_error']:.1e}", flush=True)
            if out:
                h = res.history
                plots.curves(os.path.join(out, "tension.png"), [(h["delta_T"] * 1e3, h["T_force"] / 1e3, "F_T")],
                             "δ_T over 65 mm [µm]", "F_T [kN]", f"Nooru-Mohamed path {p}, seed {seed}")
                plots.curves(os.path.join(out, "shear.png"), [(h["S_disp"] * 1e3, h["S_force"] / 1e3, "F_S")],
                             "δ_S [µm]", "F_S [kN]", f"Nooru-Mohamed path {p}, seed {seed}")
                plots.energies(os.path.join(out, "energies.png"), h, h["time"] * 1e3, "time [ms]",
                               f"Nooru-Mohamed path {p}, seed {seed}")
                crack_png(meso, res, model, size, os.path.join(out, "crack.png"), f"path {p}, seed {seed}")
    summary = {"paths": paths, "seeds": seeds, "smoke": a.smoke, "frames": a.frames,
               "knobs": {"dt_factor": a.dt_factor, "dt_estimate": a.dt_estimate, "mass_scale": a.mass_scale,
                         "d0_mm": a.d0, "rate_mm_s": rate, "damping_per_s": a.damping},
               "grip_mm": GRIP if a.grip is None else a.grip, "rate_mm_s": rate, "runs": rows,
               "wall_s": time.perf_counter() - t0, "n_struts": rows[0]["n_struts"] if rows else 0,
               "n_steps": int(sum(r["n_steps"] for r in rows)),
               "energy_balance_error": max((r["energy_balance_error"] for r in rows), default=0.0)}
    stats = {}
    for p in paths:
        pr = [r for r in rows if r["path"] == p]
        for k in ("peak_T_kN", "peak_S_kN"):
            v = np.array([r[k] for r in pr])
            stats.setdefault(p, {})[k] = {"mean": float(v.mean()), "std": float(v.std(ddof=1)) if len(v) > 1 else 0.0}
    if "0" in paths:
        for p in PATH_SHEAR:
            if p in paths:
                red = []
                for seed in seeds:
                    p0 = [r for r in rows if r["path"] == "0" and r["seed"] == seed][0]["peak_T_kN"]
                    pp = [r for r in rows if r["path"] == p and r["seed"] == seed][0]["peak_T_kN"]
                    red.append(1 - pp / p0)
                stats[p]["reduction"] = {"mean": float(np.mean(red)), "std": float(np.std(red, ddof=1)) if len(red) > 1 else 0.0,
                                         "per_seed": red}
    summary["stats"] = stats
    summary["peak_loads_kN"] = {p: stats[p] for p in paths}
    summary["reductions"] = {p: stats[p]["reduction"] for p in PATH_SHEAR if p in stats and "reduction" in stats[p]}
    summary["paper"] = PAPER
    if a.json:
        os.makedirs(os.path.dirname(os.path.abspath(a.json)), exist_ok=True)
        with open(a.json, "w") as f:
            json.dump(summary, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
