#!/usr/bin/env python
"""The tensile strength of the CSL lattice, test by test, beside an independent cohesive-crack prediction.

Units: N, mm, s, tonne (stress MPa, G_F N/mm; the JSONs also give N/m where named so).

Section 6 parameters (``CSLMaterial()``) and mix, seeds 1 2 3; every lattice run is one explicit simulation
under platen displacement control (csl_fem.solver.explicit), stopped after the peak once the force has dropped
below ``--stop-fraction`` of it (the notched cylinder runs on to 2 % — its σ(w) feeds the cohesive reference):

=================  =====================================================================================
prism_glued        prism 100 × 100 × 200 mm (z), glued rigid platens, rotation locked: f_t = F/100²
                   (the set-up of problems/calibration.py --test tension, today's f_t)
prism_rotating     same, both platens free to rotate (eqs. 16–17), lateral DOFs glued
prism_notched      same prism with two opposite notches 10 mm deep × 3 mm wide at mid-length (faces x0, x1,
                   through y): net-section stress F/(80 × 100)
cylinder_notched   Ø100 × 200 mm, circumferential notch 10 × 3 mm at mid-height, glued platens (calibration.py
                   --test fracture): net-section stress F/(π 40²); its σ(w) = (F/A_net, δ − F/K₀) on the
                   post-peak branch, K₀ the initial platen stiffness, σ = the peak for w ≤ w_peak (a plateau)
splitting          Brazilian disc Ø100 × 50 mm (axis z), load along y through rigid glued strips 15 mm wide
                   (|x| ≤ 7.5 mm of the lateral surface, top moving, bottom held): f_sp = 2F/(π D L)
mor                unnotched beam 150 × 50 × 50 mm (x; thickness y; depth z), three-point bending, span 125 mm,
                   supports: rigid platens glued to bottom strips 15 mm wide, free to rotate (rockers; the left
                   one's lateral DOFs held, the right one's free), load: a rigid platen on a top strip 15 mm wide
                   at mid-span (lateral DOFs free, rotation locked): f_r = 3FS/(2bD²)
beam_notched       the same beam with a notch 25 × 3 mm from the bottom at mid-span (a0/D = 0.5; the issue's
                   beam): the peak load F [N] (the "strength" column holds F in N for this row) and the CMOD
                   (mean u_x of the notch faces' nodes within 5 mm of the bottom, right − left)
=================  =====================================================================================

Every run also records where it cracked (``crack``: the work of the damaged struts, κ > 0, per 5 mm bin along the
loading axis, across the span for the beams and the disc).

Cohesive predictions (csl_fem.reference.cohesive, dolfinx): a Hillerborg crack on each test's symmetry plane
with the lattice's own σ(w) from the notched cylinder, seed-averaged — law "lattice": as measured, σ(0) = the
cylinder's net peak stress; "lattice@f_t": the same shape and G_F rescaled to σ(0) = the glued prism's f_t;
"lattice@interior": rescaled to the prism with elastic ends (knob below), when those runs exist — and the
cohesive side of the notched-beam size series D = 50, 100, 200 mm. See docs/cohesive_reference.md.

Issue item 3, one knob at a time (``--knob``, stored as ``<test>_seed<k>_<knob>.json``; ``--knob-table``):
euclidean (K(ω) slope plane), no_confinement (f(λ) off), half_rate, short (prism 100 mm long), d0_4 and d0_3.5
(meso-resolution: the lattice down to d_0 = 4 or 3.5 mm instead of 4.75), elastic_ends (the
struts within 10 mm of the platens kept elastic: a numerical dogbone), glued_supports (beams: the support strips'
nodes held instead of rocker platens).

Usage (from the repository root)::

    NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/strength_table.py --smoke
    NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/strength_table.py --tests prism_glued --seeds 1 2 3
    NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/strength_table.py --tests prism_glued --seeds 1 --knob elastic_ends
    NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/strength_table.py --tests prism_glued cylinder_notched --seeds 1 --knob d0_4
    NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/strength_table.py --tests prism_glued --seeds 1 --knob elastic_ends+d0_4
    .venv/bin/python benchmarks/strength_table.py --table          # cohesive predictions + table from the runs
    .venv/bin/python benchmarks/strength_table.py --knob-table     # knob runs against the base runs

Every run writes ``benchmarks/results/strength_table_runs/<test>_seed<k>.json`` (``..._smoke`` with --smoke);
``--table`` reads them and writes ``benchmarks/results/strength_table.json`` and a Markdown table on stdout.
"""
from __future__ import annotations

import argparse
import glob
import json
import math
import os
import re
import time

import numpy as np

from csl_fem.experiments.common import environment, write_json

HERE = os.path.dirname(os.path.abspath(__file__))
RUNS = os.path.join(HERE, "results", "strength_table_runs")
TESTS = ("prism_glued", "prism_rotating", "prism_notched", "cylinder_notched", "splitting", "mor", "beam_notched")

#: full-size specimens (mm) and platen speeds (mm/s)
FULL = {
    "prism_glued": dict(size=(100.0, 100.0, 200.0), rate=4.0, d_max=0.035),
    "prism_rotating": dict(size=(100.0, 100.0, 200.0), rate=4.0, d_max=0.035),
    "prism_notched": dict(size=(100.0, 100.0, 200.0), notch_depth=10.0, notch_width=3.0, rate=4.0, d_max=0.035),
    "cylinder_notched": dict(diameter=100.0, height=200.0, notch_depth=10.0, notch_width=3.0, rate=8.0,
                             d_slow=0.04, tail_factor=4.0, d_max=0.30),
    "splitting": dict(diameter=100.0, length=50.0, strip=15.0, rate=4.0, d_max=0.12),
    "mor": dict(length=150.0, thickness=50.0, depth=50.0, span=125.0, strip=15.0, rate=4.0, d_max=0.08),
    "beam_notched": dict(length=150.0, thickness=50.0, depth=50.0, span=125.0, strip=15.0, notch_depth=25.0,
                         notch_width=3.0, rate=4.0, d_max=0.15),
}
#: --smoke: small specimens, fast rates (seconds per test; the numbers mean nothing)
SMOKE = {
    "prism_glued": dict(size=(30.0, 30.0, 45.0), rate=20.0, d_max=0.012),
    "prism_rotating": dict(size=(30.0, 30.0, 45.0), rate=20.0, d_max=0.012),
    "prism_notched": dict(size=(30.0, 30.0, 45.0), notch_depth=5.0, notch_width=3.0, rate=20.0, d_max=0.012),
    "cylinder_notched": dict(diameter=30.0, height=45.0, notch_depth=5.0, notch_width=3.0, rate=20.0,
                             d_slow=0.01, tail_factor=2.0, d_max=0.03),
    "splitting": dict(diameter=40.0, length=20.0, strip=10.0, rate=20.0, d_max=0.03),
    "mor": dict(length=100.0, thickness=40.0, depth=40.0, span=80.0, strip=16.0, rate=20.0, d_max=0.03),
    "beam_notched": dict(length=100.0, thickness=40.0, depth=40.0, span=80.0, strip=16.0, notch_depth=16.0,
                         notch_width=3.0, rate=20.0, d_max=0.03),
}
RAMP_TRANSITS = 5.0


# ================================================================================================ lattice runs
def _history(levels, transit, ramp_transits=RAMP_TRANSITS, knots=8):
    """δ(t) of a platen whose speed goes 0 → v₁ → v₂ … by half-cosine ramps of ``ramp_transits`` transits
    (levels: [(v, d_until), …], mm/s and mm); returns (PiecewiseLinear, t_end), continued 10 % past t_end."""
    from csl_fem.solver.loading import PiecewiseLinear
    T_r = ramp_transits * transit
    ts, ds, vp = [0.0], [0.0], 0.0
    for v, d_until in levels:
        t0, d0 = ts[-1], ds[-1]
        for k in range(1, knots * int(math.ceil(ramp_transits)) + 1):
            tau = T_r * k / (knots * int(math.ceil(ramp_transits)))
            ts.append(t0 + tau)
            ds.append(d0 + vp * tau + 0.5 * (v - vp) * (tau - T_r / math.pi * math.sin(math.pi * tau / T_r)))
        ts.append(ts[-1] + (d_until - ds[-1]) / v)
        ds.append(float(d_until))
        vp = v
    t_end = ts[-1]
    ts.append(1.1 * t_end)
    ds.append(ds[-1] + vp * 0.1 * t_end)
    return PiecewiseLinear(tuple(ts), tuple(ds)), t_end


def _strip(meso, face_nodes, axis, center, half_width):
    """Nodes of ``face_nodes`` with |x_axis − center| ≤ half_width."""
    x = meso.x[face_nodes]
    sel = face_nodes[np.abs(x[:, axis] - center) <= half_width]
    if len(sel) < 2:
        raise ValueError(f"strip at x[{axis}] = {center:g} ± {half_width:g} mm holds only {len(sel)} nodes")
    return sel


def _stopper(key, frac, sign=1.0):
    """stop_when: once |F| has fallen below ``frac`` of its running maximum after a peak. The t = 0 record (the
    platen's start-up impulse, not a static force) is ignored: a finer lattice's start-up impulse exceeded its
    next records and stopped a run at once."""
    state = {"max": 0.0}

    def stop(row):
        if float(row["time"]) <= 0.0:
            return None
        f = sign * float(row[key])
        if f > state["max"]:
            state["max"] = f
        elif state["max"] > 0 and f < frac * state["max"]:
            return f"post-peak drop to {frac:g} of the peak"
        return None
    return stop


KNOBS = ("euclidean", "no_confinement", "half_rate", "short", "elastic_ends", "glued_supports", "d0_4", "d0_3.5")


#: knob pairs run so far (rows of --knob-table and of the crack table)
COMBINED_KNOBS = ("elastic_ends+d0_4",)


def knob_mix(knob):
    """The MixDesign of a knob: "d0_<d>" — the Section 6 mix with the smallest lattice aggregate size d_0 = d mm
    (``csl_fem.geometry.sieve.mix_for_d0``: the Fuller curve down to d_0, the meso parameters unchanged) — or None
    (the Section 6 mix, d_0 = 4.75 mm) for every other knob."""
    d0 = [k for k in knob_parts(knob) if k.startswith("d0_")]
    if not d0:
        return None
    from csl_fem.geometry.sieve import mix_for_d0
    return mix_for_d0(float(d0[0][3:]))


def knob_parts(knob):
    """The set of knobs of ``knob``: None → {}, "a" → {"a"}, "a+b" → {"a", "b"} (two knobs at once, e.g.
    "elastic_ends+d0_4"); every part one of KNOBS, at most one d0_ part, else ValueError."""
    if knob is None:
        return set()
    parts = knob.split("+")
    bad = [k for k in parts if k not in KNOBS]
    if bad or len(set(parts)) != len(parts) or sum(k.startswith("d0_") for k in parts) > 1:
        raise ValueError(f"knob = {knob!r} is unknown: use one of {KNOBS}, or two joined by '+' (at most one d0_…)")
    return set(parts)


def run_one(test, seed, cfg, stop_fraction=0.6, knob=None):
    """One lattice simulation; returns a dict (strength, peak, curve, run data).

    ``knob`` (issue item 3, one at a time, or two joined by "+", e.g. "elastic_ends+d0_4"): "euclidean" — K(ω) slope in the Euclidean plane
    (``CSLMaterial(slope_plane="euclidean")``); "no_confinement" — f(λ) off (``build_model(use_confinement=False)``);
    "half_rate" — half the platen speed; "short" — prisms 100 mm long instead of 200 mm; "elastic_ends" — the
    struts within 10 mm of the two platens kept elastic (``build_model(elastic_struts=…)``: the glued surface
    layer cannot crack, the specimen must fail in its interior — a numerical dogbone); "glued_supports" (beams) —
    the support strips' nodes held (left u_x,y,z, right u_z) instead of rocker platens: what a new user writes;
    "d0_4", "d0_3.5" — the meso-resolution: the lattice down to d_0 = 4 or 3.5 mm instead of 4.75 (``knob_mix``)."""
    from csl_fem.geometry.mesostructure import GenerationOptions, generate
    from csl_fem.geometry.shapes import Box, Cylinder, Notch, NotchedCylinder, NotchedPrism
    from csl_fem.lattice.material import CSLMaterial
    from csl_fem.lattice.model import build_model
    from csl_fem.solver.bcs import Fixed, Platen
    from csl_fem.solver.explicit import ExplicitSolver

    kp = knob_parts(knob)
    cfg = dict(cfg)
    if "half_rate" in kp:
        cfg["rate"] = cfg["rate"] / 2
    if "short" in kp:
        if "size" not in cfg:
            raise ValueError(f"knob 'short' applies to the prisms only, not to '{test}'")
        cfg["size"] = (cfg["size"][0], cfg["size"][1], cfg["size"][2] / 2)
    if "elastic_ends" in kp:
        cfg["d_max"] = 2.0 * cfg["d_max"]  # the interior fails later (no early localisation at a platen)
    mat = CSLMaterial(slope_plane="euclidean") if "euclidean" in kp else CSLMaterial()
    mix = knob_mix(knob)
    c = math.sqrt(mat.E_m / mat.density)
    t0 = time.perf_counter()
    frac = stop_fraction
    if test.startswith("prism"):
        Lx, Ly, Lz = cfg["size"]
        if test == "prism_notched":
            a, w = cfg["notch_depth"], cfg["notch_width"]
            shape = NotchedPrism((Lx, Ly, Lz), [Notch("x0", a, Lz / 2, w, along="z"),
                                                Notch("x1", a, Lz / 2, w, along="z")])
            area = (Lx - 2 * a) * Ly
        else:
            shape = Box((Lx, Ly, Lz))
            area = Lx * Ly
        meso = generate(shape, mix=mix, options=GenerationOptions(seed=int(seed)))
        bot, top, axis, L = meso.nodes_on("z0"), meso.nodes_on("z1"), 2, Lz
        rot = "free" if test == "prism_rotating" else "locked"
        levels = [(cfg["rate"], cfg["d_max"])]
        sign, factor = 1.0, 1.0 / area
    elif test == "cylinder_notched":
        shape = NotchedCylinder(cfg["diameter"], cfg["height"], cfg["notch_depth"], cfg["notch_width"])
        meso = generate(shape, mix=mix, options=GenerationOptions(seed=int(seed)))
        bot, top, axis, L = meso.nodes_on("bottom"), meso.nodes_on("top"), 2, cfg["height"]
        rot = "locked"
        levels = [(cfg["rate"], cfg["d_slow"]), (cfg["rate"] * cfg["tail_factor"], cfg["d_max"])]
        area = math.pi * (cfg["diameter"] / 2 - cfg["notch_depth"]) ** 2
        sign, factor = 1.0, 1.0 / area
        frac = 0.02 if knob is None else frac  # the base run gives σ(w); a knob run needs only the peak
    elif test == "splitting":
        Dd, Lt, s = cfg["diameter"], cfg["length"], cfg["strip"]
        meso = generate(Cylinder(Dd, Lt), mix=mix, options=GenerationOptions(seed=int(seed)))
        lat = meso.nodes_on("lateral")
        y = meso.x[lat, 1]
        top = _strip(meso, lat[y > 0], 0, 0.0, s / 2)
        bot = _strip(meso, lat[y < 0], 0, 0.0, s / 2)
        axis, L, rot = 1, Dd, "locked"
        levels = [(-cfg["rate"], -cfg["d_max"])]
        sign, factor = -1.0, 2.0 / (math.pi * Dd * Lt)
        area = None
    elif test in ("mor", "beam_notched"):
        Lb, b, Dd, S, s = cfg["length"], cfg["thickness"], cfg["depth"], cfg["span"], cfg["strip"]
        shape = Box((Lb, b, Dd)) if test == "mor" else \
            NotchedPrism((Lb, b, Dd), [Notch("z0", cfg["notch_depth"], Lb / 2, cfg["notch_width"], along="x")])
        meso = generate(shape, mix=mix, options=GenerationOptions(seed=int(seed)))
        z0, z1 = meso.nodes_on("z0"), meso.nodes_on("z1")
        left = _strip(meso, z0, 0, Lb / 2 - S / 2, s / 2)
        right = _strip(meso, z0, 0, Lb / 2 + S / 2, s / 2)
        top = _strip(meso, z1, 0, Lb / 2, s / 2)
        bot = None
        axis, L, rot = 2, Lb, "free"
        levels = [(-cfg["rate"], -cfg["d_max"])]
        sign, factor = -1.0, (3.0 * S / (2.0 * b * Dd * Dd) if test == "mor" else 1.0)
        area = None
    else:
        raise ValueError(f"test '{test}' is unknown: use one of {TESTS}")
    elastic = None
    if "elastic_ends" in kp:
        if test not in ("prism_glued", "prism_rotating", "prism_notched", "cylinder_notched"):
            raise ValueError(f"knob 'elastic_ends' applies to the direct-tension tests, not to '{test}'")
        zm = np.asarray(meso.mid_point)[:, axis]
        elastic = (zm < meso.x[:, axis].min() + 10.0) | (zm > meso.x[:, axis].max() - 10.0)
    model = build_model(meso, mat, use_confinement=("no_confinement" not in kp), elastic_struts=elastic)
    transit = L / c
    hist, t_end = _history(levels, transit)
    if "glued_supports" in kp and test not in ("mor", "beam_notched"):
        raise ValueError(f"knob 'glued_supports' applies to the beams, not to '{test}'")
    if "glued_supports" in kp:
        bcs = [Fixed(left, (0, 1, 2), name="left"), Fixed(right, (2,), name="right"),
               Platen.displacement(top, axis, hist, rotation="locked", lateral="free", name="top")]
    elif test in ("mor", "beam_notched"):
        # rocker supports: rigid platens free to rotate (a glued strip held in u_z would clamp the beam's ends),
        # the left one pinned (lateral DOFs glued), the right one a roller (lateral DOFs free); the load platen's
        # rotation is locked (by symmetry it would not rotate about y; free, the beam could roll about x)
        bcs = [Platen.displacement(left, axis, 0.0, rotation="free", lateral="fixed", name="left"),
               Platen.displacement(right, axis, 0.0, rotation="free", lateral="free", name="right"),
               Platen.displacement(top, axis, hist, rotation="locked", lateral="free", name="top")]
    else:
        bcs = [Platen.displacement(bot, axis, 0.0, lateral="fixed", rotation=rot, name="bot"),
               Platen.displacement(top, axis, hist, lateral="fixed", rotation=rot, name="top")]
    monitors = {}
    if test == "beam_notched":
        # CMOD: mean u_x of the nodes on the notch's two faces within 5 mm of the bottom face, right − left
        xb = meso.x
        c0, hw = Lb / 2, cfg["notch_width"] / 2
        low = xb[:, 2] < 5.0
        left = np.nonzero(low & (np.abs(xb[:, 0] - (c0 - hw)) < 1e-6 * Lb + 0.5))[0]
        right = np.nonzero(low & (np.abs(xb[:, 0] - (c0 + hw)) < 1e-6 * Lb + 0.5))[0]
        if len(left) and len(right):
            monitors["cmod"] = lambda U, l=left, r=right: float(U[r, 0].mean() - U[l, 0].mean())
    build_s = time.perf_counter() - t0
    res = ExplicitSolver(model, bcs, t_end, output_every=50, monitors=monitors,
                         stop_when=_stopper("top_force", frac, sign)).run()
    h = res.history
    d = sign * np.asarray(h["top_disp"], float)
    F = sign * np.asarray(h["top_force"], float)
    if "bot_disp" in h:
        d = d - sign * np.asarray(h["bot_disp"], float)
        F = 0.5 * (F - sign * np.asarray(h["bot_force"], float))
    F[0] = 0.0  # the t = 0 record holds the start-up impulse of the platen, not a static force
    k = 1 + int(np.argmax(F[1:]))
    # where it cracked: work of the damaged struts (κ > 0) binned along the loading axis (5 mm bins)
    from csl_fem.lattice.constitutive import S_KAP, S_WN, S_WT
    dam = res.S[:, S_KAP] > 0
    wrk = (res.S[:, S_WN] + res.S[:, S_WT]) * model.area * model.length * dam
    bax = 0 if test in ("mor", "beam_notched", "splitting") else axis  # beams, disc: across the span / diameter
    zc = np.asarray(meso.mid_point)[:, bax]
    lo, hi = float(meso.x[:, bax].min()), float(meso.x[:, bax].max())
    bins = np.arange(lo, hi + 5.0, 5.0)
    hw, _ = np.histogram(zc, bins=bins, weights=wrk)
    jb = int(np.argmax(hw))
    crack = {"axis": int(bax), "band_center_mm": float(0.5 * (bins[jb] + bins[jb + 1])),
             "band_work_fraction": float(hw[jb] / max(wrk.sum(), 1e-300)),
             "work_within_10mm_of_ends_fraction": float(wrk[(zc < lo + 10) | (zc > hi - 10)].sum() /
                                                       max(wrk.sum(), 1e-300)),
             "damaged_struts": int(dam.sum()), "work_by_5mm_bin_Nmm": hw.tolist(), "bins_mm": bins.tolist()}
    return {"test": test, "seed": int(seed), "knob": knob, "strength_MPa": float(F[k] * factor), "peak_force_N": float(F[k]),
            "peak_disp_mm": float(d[k]), "net_area_mm2": area, "strength_factor_per_N": factor,
            "specimen": cfg, "rotation": rot, "time_to_peak_transits": float(h["time"][k] / transit),
            "stopped_by": res.stopped_by, "n_steps": int(res.n_steps), "n_struts": int(model.n_struts),
            "energy_balance_error": float(res.energy_balance_error), "wall_s": float(res.wall_s),
            "cmod_at_peak_mm": (float(h["cmod"][k]) if "cmod" in h else None),
            "build_s": build_s, "crack": crack, "curve": {"disp_mm": d.tolist(), "force_N": F.tolist()}}


# ================================================================================================ σ(w)
def lattice_softening(run, n_points=40, shift=False):
    """The lattice's σ(w) from a notched-cylinder run: σ = F/A_net, w = δ − F/K₀ on the post-peak branch (K₀:
    secant stiffness between 10 and 40 % of the peak on the rising branch); σ(w) = the net peak stress for
    0 ≤ w ≤ w_peak (the inelastic opening already reached at the peak, a plateau), or, with ``shift``, w − w_peak
    (no plateau). σ made non-increasing (running minimum), sampled at ``n_points`` points; the tail beyond the
    record closed linearly to 0 with the mean slope of the last quarter of the record (at least to 1.5× the last
    w). Returns (SofteningLaw, info)."""
    from csl_fem.reference.cohesive import SofteningLaw
    d = np.asarray(run["curve"]["disp_mm"])
    F = np.asarray(run["curve"]["force_N"])
    A = run["net_area_mm2"]
    k = int(np.argmax(F))
    pre = (F > 0.1 * F[k]) & (F < 0.4 * F[k]) & (np.arange(len(F)) < k)
    K0 = float(np.polyfit(d[pre], F[pre], 1)[0])
    w = d - F / K0
    wpk = float(w[k])
    ws = np.maximum.accumulate(np.maximum(w[k:] - (wpk if shift else 0.0), 0.0))
    ss = np.minimum.accumulate(F[k:] / A)
    grid = np.linspace(ws[0], ws[-1], n_points)
    sg = np.interp(grid, ws, ss)
    sg[0] = F[k] / A
    if grid[0] > 0:
        grid, sg = np.concatenate([[0.0], grid]), np.concatenate([[F[k] / A], sg])
    q = len(grid) * 3 // 4
    slope = (sg[-1] - sg[q]) / (grid[-1] - grid[q])
    w_end = grid[-1] + (sg[-1] / -slope if slope < 0 else 0.5 * grid[-1])
    w_end = max(w_end, 1.5 * grid[-1])
    wt, st = np.append(grid, w_end), np.append(sg, 0.0)
    keep = np.concatenate([[True], np.diff(wt) > 1e-12])
    law = SofteningLaw.tabulated(wt[keep], st[keep], name=f"lattice seed {run['seed']}" + (" shifted" if shift else ""))
    info = {"seed": run["seed"], "K0_N_per_mm": K0, "w_at_peak_mm": wpk, "f_t_MPa": law.f_t,
            "G_F_N_per_m": law.G_F * 1e3, "w_record_end_mm": float(grid[-1]), "w_c_mm": law.w_c,
            "sigma_at_record_end_MPa": float(sg[-1]),
            "G_F_tail_fraction": float(0.5 * sg[-1] * (w_end - grid[-1]) / law.G_F)}
    return law, info


def mean_law(laws, n=200, name="lattice"):
    """Seed-averaged σ(w): the mean of the laws' σ on a common w grid (0 … the largest w_c)."""
    from csl_fem.reference.cohesive import SofteningLaw
    wc = max(l.w_c for l in laws)
    g = np.concatenate([np.linspace(0.0, 0.1 * wc, n // 2, endpoint=False), np.linspace(0.1 * wc, wc, n // 2)])
    s = np.mean([l.stress(g) for l in laws], axis=0)
    s[-1] = 0.0
    return SofteningLaw.tabulated(g, s, name=name)


def scaled_law(law, f_t, name):
    """The same shape and G_F with σ(0) = f_t: σ'(w) = (f_t/f_t0) σ(w f_t/f_t0)."""
    from csl_fem.reference.cohesive import SofteningLaw
    k = f_t / law.f_t
    return SofteningLaw.tabulated(np.asarray(law.w) / k, np.asarray(law.sigma) * k, name=name)


#: lattice macroscopic elasticity (docs/validation.md §1: E 38.20 GPa, ν 0.193, seeds 1–3)
E_LATTICE, NU_LATTICE = 38200.0, 0.193


def cohesive_prediction(test, cfg, law, n_steps=150, divisions=60):
    """(strength [MPa] by the test's own formula, F_peak [N], details) of the cohesive reference;
    ``divisions`` elements along the ligament."""
    from csl_fem.reference import cohesive as co
    E, nu = E_LATTICE, NU_LATTICE
    if test in ("prism_glued", "prism_rotating", "prism_notched"):
        Lx, Ly, Lz = cfg["size"]
        a = cfg.get("notch_depth", 0.0) if test == "prism_notched" else 0.0
        body = co.tension_specimen_elastic(Lx, Lz, a, E, nu, kind="plane", thickness=Ly,
                                           mesh_size=(Lx / 2 - a) / divisions)
        factor = 1.0 / body.info["net_area_mm2"]
        model = "plane stress, crack at mid-length, glued rigid platens" + (" (rotation irrelevant: symmetric)"
                                                                            if test == "prism_rotating" else "")
    elif test == "cylinder_notched":
        body = co.tension_specimen_elastic(cfg["diameter"], cfg["height"], cfg["notch_depth"], E, nu,
                                           kind="axisymmetric",
                                           mesh_size=(cfg["diameter"] / 2 - cfg["notch_depth"]) / divisions)
        factor = 1.0 / body.info["net_area_mm2"]
        model = "axisymmetric, zero-width notch, glued rigid platens"
    elif test == "splitting":
        body = co.splitting_disc_elastic(cfg["diameter"], cfg["length"], cfg["strip"], E, nu,
                                         mesh_size=cfg["diameter"] / 2 / divisions)
        factor = 2.0 / (math.pi * cfg["diameter"] * cfg["length"])
        model = "plane stress disc, strip load, crack on the loaded diameter"
    elif test in ("mor", "beam_notched"):
        a = cfg.get("notch_depth", 0.0) / cfg["depth"]
        body = co.notched_beam_elastic(cfg["depth"], a, cfg["span"], cfg["thickness"], E, nu,
                                       load_pad=cfg["strip"], support_pad=cfg["strip"],
                                       mesh_size=cfg["depth"] * (1 - a) / divisions)
        factor = 3.0 * cfg["span"] / (2.0 * cfg["thickness"] * cfg["depth"] ** 2) if test == "mor" else 1.0
        model = "plane stress half beam, rocker supports and load pad of the strip width"
    else:
        raise ValueError(f"test '{test}' is unknown")
    c = co.cohesive_curve(body, law, n_steps=n_steps)
    Fp, cp = c.peak()
    det = {"model": model, "F_peak_N": Fp, "control_opening_at_peak_mm": cp, "n_dofs": body.n_dofs,
           "law": law.name, "law_f_t_MPa": law.f_t, "law_G_F_N_per_m": law.G_F * 1e3}
    if test == "splitting":
        # the elastic-cohesive disc has no load maximum once the crack is through (the two halves carry the
        # load in compression); its splitting load is taken at the end of the unstable crack run: the first
        # step after which the crack has crossed 70 % of the radius
        R = cfg["diameter"] / 2
        j = int(np.nonzero(c.crack_length >= 0.7 * R)[0][0])
        det.update({"F_at_crack_through_N": float(c.F[j]), "note": "F at crack length 0.7 R (no peak)"})
        Fp = float(c.F[j])
        first = float(law.f_t / (-body.r_F[0] / body.area[0]))
        det["F_first_cracking_N"] = first
    return Fp * factor, Fp, det


# ================================================================================================ I/O, main
# the run's environment record and the atomic JSON writer are the experiment modules' (csl_fem.experiments.common)
_env = environment
_write = write_json


def run_lattice(tests, seeds, smoke, stop_fraction, knob=None):
    cfgs = SMOKE if smoke else FULL
    out = []
    for test in tests:
        for seed in seeds:
            r = run_one(test, seed, cfgs[test], stop_fraction=stop_fraction, knob=knob)
            r["smoke"] = bool(smoke)
            r["environment"] = _env()
            tag = ("_smoke" if smoke else "") + (f"_{knob}" if knob else "")
            _write(os.path.join(RUNS, f"{test}_seed{seed}{tag}.json"), r)
            print(f"[{test} seed {seed}] strength {r['strength_MPa']:.4g} {UNITS[test]}  peak {r['peak_force_N']:.5g} N  "
                  f"steps {r['n_steps']}  wall {r['wall_s']:.0f} s  ({r['stopped_by']})", flush=True)
            out.append(r)
    return out


def load_runs(smoke=False, knob=None):
    """{test: [run, …]} of the stored runs of one kind (full or smoke; base or one knob)."""
    tag = ("_smoke" if smoke else "") + (f"_{knob}" if knob else "")
    pat = re.compile(r"^(" + "|".join(TESTS) + r")_seed(\d+)" + re.escape(tag) + r"\.json$")
    runs = {}
    for p in sorted(glob.glob(os.path.join(RUNS, "*.json"))):
        if not pat.match(os.path.basename(p)):
            continue
        with open(p) as f:
            r = json.load(f)
        runs.setdefault(r["test"], []).append(r)
    return runs


def knob_table(json_path=None):
    """Change of the lattice strength with each knob (same seeds as the base runs); JSON + Markdown."""
    base = load_runs()
    rows, md = [], ["| test | knob | seeds | base | with the knob | change |", "|---|---|---|---|---|---|"]
    for knob in KNOBS + COMBINED_KNOBS:
        kr = load_runs(knob=knob)
        for t in TESTS:
            for r in sorted(kr.get(t, []), key=lambda r: r["seed"]):
                b = [x for x in base.get(t, []) if x["seed"] == r["seed"]]
                if not b:
                    continue
                ch = r["strength_MPa"] / b[0]["strength_MPa"] - 1
                rows.append({"test": t, "knob": knob, "seed": r["seed"], "base": b[0]["strength_MPa"],
                             "knob_value": r["strength_MPa"], "change": ch, "wall_s": r["wall_s"]})
                md.append(f"| {t} [{UNITS[t]}] | {knob} | {r['seed']} | {b[0]['strength_MPa']:.4g} | "
                          f"{r['strength_MPa']:.4g} | {100 * ch:+.1f} % |")
    path = json_path or os.path.join(HERE, "results", "strength_table_knobs.json")
    _write(path, {"rows": rows, "markdown": "\n".join(md), "environment": _env()})
    print("\n".join(md))
    return rows


UNITS = {t: "MPa" for t in TESTS}
UNITS["beam_notched"] = "N"


def _mean_sd(v):
    v = np.asarray(v, float)
    return float(v.mean()), (float(v.std(ddof=1)) if len(v) > 1 else 0.0)


def make_table(smoke=False, json_path=None):
    """Cohesive predictions for every test with stored lattice runs; JSON + Markdown table."""
    runs = load_runs(smoke)
    if "cylinder_notched" not in runs:
        raise SystemExit("no notched-cylinder run stored: its σ(w) feeds the cohesive reference "
                         "(run --tests cylinder_notched first)")
    cfgs = SMOKE if smoke else FULL
    laws, linfo = [], []
    for r in sorted(runs["cylinder_notched"], key=lambda r: r["seed"]):
        lw, inf = lattice_softening(r)
        laws.append(lw)
        linfo.append(inf)
    law = mean_law(laws, name=f"lattice (notched cylinder, {len(laws)} seed(s))")
    f_prism = _mean_sd([r["strength_MPa"] for r in runs["prism_glued"]])[0] if "prism_glued" in runs else None
    variants = {"lattice": law}
    if f_prism:
        variants["lattice@f_t"] = scaled_law(law, f_prism, name=f"lattice σ(w) scaled to f_t = {f_prism:.3f}")
    inner = load_runs(smoke, knob="elastic_ends").get("prism_glued")
    f_inner = _mean_sd([r["strength_MPa"] for r in inner])[0] if inner else None
    if f_inner:
        variants["lattice@interior"] = scaled_law(law, f_inner, name=f"lattice σ(w) scaled to the interior f_t = "
                                                                      f"{f_inner:.3f} (prism, elastic ends)")
    rows, md = [], []
    hdr = ("| test | lattice (seeds) | mean ± sd | cohesive, σ(w) as measured | ratio | cohesive, σ(w) at prism f_t | "
           "ratio | cohesive, σ(w) at interior f_t | ratio |")
    md += [hdr, "|" + "---|" * 9]
    for t in TESTS:
        if t not in runs:
            continue
        vals = [r["strength_MPa"] for r in sorted(runs[t], key=lambda r: r["seed"])]
        m, sd = _mean_sd(vals)
        row = {"test": t, "unit": UNITS[t], "lattice_per_seed": vals, "seeds": [r["seed"] for r in runs[t]],
               "lattice_mean": m, "lattice_sd": sd,
               "lattice_peak_disp_mm": [r["peak_disp_mm"] for r in runs[t]],
               "lattice_wall_s": [r["wall_s"] for r in runs[t]],
               "lattice_cmod_at_peak_mm": [r.get("cmod_at_peak_mm") for r in runs[t]],
               "lattice_crack": [{k: r["crack"][k] for k in ("band_center_mm", "band_work_fraction",
                                                            "work_within_10mm_of_ends_fraction")}
                                 if r.get("crack") else None for r in runs[t]], "cohesive": {}}
        for nm, lw in variants.items():
            t0 = time.perf_counter()
            sN, Fp, det = cohesive_prediction(t, cfgs[t], lw, n_steps=50 if smoke else 150,
                                              divisions=16 if smoke else 60)
            det["wall_s"] = time.perf_counter() - t0
            row["cohesive"][nm] = {"strength": sN, "ratio_lattice_over_cohesive": m / sN, **det}
        rows.append(row)
        u = UNITS[t]
        fmt = (lambda x: f"{x:.0f}") if u == "N" else (lambda x: f"{x:.3f}")
        cells = []
        for nm in ("lattice", "lattice@f_t", "lattice@interior"):
            cc = row["cohesive"].get(nm)
            cells.append(f"{fmt(cc['strength'])} | {cc['ratio_lattice_over_cohesive']:.3f}" if cc else "– | –")
        md.append(f"| {t} [{u}] | {', '.join(fmt(v) for v in vals)} | {fmt(m)} ± {fmt(sd)} | " + " | ".join(cells) + " |")
    if "beam_notched" in runs:
        r0 = next(r for r in rows if r["test"] == "beam_notched")
        cm = [x for x in r0["lattice_cmod_at_peak_mm"] if x is not None]
        if cm:
            m_c, sd_c = _mean_sd(cm)
            md += ["", f"beam_notched, CMOD at the peak: lattice {', '.join(f'{x:.4f}' for x in cm)} mm "
                       f"({m_c:.4f} ± {sd_c:.4f}); cohesive " +
                   ", ".join(f"{nm} {cc['control_opening_at_peak_mm']:.4f}" for nm, cc in r0["cohesive"].items()) +
                   " mm"]
    md += ["", "| run | strength | crack band centre [mm] | work in that 5 mm band | work within 10 mm of the ends |",
           "|---|---|---|---|---|"]
    for knob in (None, "elastic_ends", "d0_4", "d0_3.5") + COMBINED_KNOBS:
        kr = load_runs(smoke, knob=knob)
        for t in TESTS:
            for r in sorted(kr.get(t, []), key=lambda r: r["seed"]):
                c = r.get("crack")
                if c:
                    md.append(f"| {t} seed {r['seed']}{' ' + knob if knob else ''} | {r['strength_MPa']:.4g} "
                              f"{UNITS[t]} | {c['band_center_mm']:.1f} (axis {'xyz'[c['axis']]}) | "
                              f"{100 * c['band_work_fraction']:.0f} % | "
                              f"{100 * c['work_within_10mm_of_ends_fraction']:.0f} % |")
    # notched beams D = 50, 100, 200 (a0/D = 0.5, S = 2.5 D, b = 50, pads 0.3 D): the cohesive side of the
    # issue's size series (the lattice side is not run here)
    from csl_fem.reference import cohesive as co
    series = []
    for Dd in ((50.0,) if smoke else (50.0, 100.0, 200.0)):
        eb = co.notched_beam_elastic(Dd, 0.5, 2.5 * Dd, 50.0, E_LATTICE, NU_LATTICE, load_pad=0.3 * Dd,
                                     support_pad=0.3 * Dd, mesh_size=Dd / 2 / (16 if smoke else 60))
        for nm, lw in variants.items():
            c = co.notched_beam_curve(Dd, 0.5, 2.5 * Dd, 50.0, E_LATTICE, NU_LATTICE, lw, beam=eb,
                                      n_steps=50 if smoke else 150)
            Fp, cp = c.peak()
            series.append({"D_mm": Dd, "law": nm, "F_peak_N": Fp, "cmod_at_peak_mm": cp,
                           "sigma_N_MPa": 1.5 * Fp * 2.5 * Dd / (50.0 * Dd * Dd)})
    md += ["", "| notched beam D [mm] (a0/D 0.5, S 2.5 D, b 50) | law | cohesive F_peak [N] | CMOD at peak [mm] |",
           "|---|---|---|---|"]
    md += [f"| {r['D_mm']:.0f} | {r['law']} | {r['F_peak_N']:.0f} | {r['cmod_at_peak_mm']:.4f} |" for r in series]
    out = {"smoke": bool(smoke), "E_MPa": E_LATTICE, "nu": NU_LATTICE, "rows": rows, "beam_series": series,
           "laws": {nm: {"name": lw.name, "f_t_MPa": lw.f_t, "G_F_N_per_m": lw.G_F * 1e3, "w_c_mm": lw.w_c,
                         "w_mm": list(lw.w), "sigma_MPa": list(lw.sigma)} for nm, lw in variants.items()},
           "laws_per_seed": linfo, "markdown": "\n".join(md), "environment": _env(),
           "command": "NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/strength_table.py " +
                      ("--smoke" if smoke else "--table")}
    path = json_path or os.path.join(HERE, "results", "strength_table_smoke.json" if smoke else "strength_table.json")
    _write(path, out)
    print("\n".join(md))
    print(f"law: f_t {law.f_t:.3f} MPa, G_F {law.G_F * 1e3:.1f} N/m, w_c {law.w_c:.3f} mm; written {path}")
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--smoke", action="store_true", help="tiny specimens, one seed, every test + the table")
    ap.add_argument("--tests", nargs="+", choices=TESTS, help="lattice tests to run")
    ap.add_argument("--seeds", nargs="+", type=int, default=[1])
    ap.add_argument("--stop-fraction", type=float, default=0.6,
                    help="end a run once the force has dropped below this fraction of its peak (not the cylinder)")
    ap.add_argument("--knob", help=f"issue item 3: rerun --tests with one knob changed ({', '.join(KNOBS)}), or "
                                   "two joined by '+' (e.g. elastic_ends+d0_4)")
    ap.add_argument("--knob-table", action="store_true", help="table of the knob runs against the base runs")
    ap.add_argument("--table", action="store_true", help="cohesive predictions + table from the stored runs")
    ap.add_argument("--json", default=None, help="table JSON (default benchmarks/results/strength_table.json)")
    a = ap.parse_args(argv)
    if not (0.0 < a.stop_fraction < 1.0):
        ap.error(f"--stop-fraction must lie in (0, 1); got {a.stop_fraction!r}")
    if a.knob:
        try:
            knob_parts(a.knob)
        except ValueError as e:
            ap.error(f"--knob: {e}")
    if a.knob and (a.smoke or not a.tests):
        ap.error(f"--knob {a.knob} needs --tests (full-size runs) and cannot be combined with --smoke")
    if not (a.smoke or a.tests or a.table or a.knob_table):
        ap.error("nothing to do: give --smoke, --tests, --table or --knob-table")
    if a.smoke:
        run_lattice(a.tests or TESTS, a.seeds[:1], True, a.stop_fraction)
        a.table = True
    elif a.tests:
        run_lattice(a.tests, a.seeds, False, a.stop_fraction, knob=a.knob)
    if a.knob_table:
        knob_table()
    if a.table:
        make_table(a.smoke, a.json)


if __name__ == "__main__":
    main()
