#!/usr/bin/env python
"""Notched three-point-bending beams D = 50, 100, 200 mm: lattice vs cohesive crack, and Bažant's size effect law.

Units: N, mm, s, tonne (stress MPa, G N/mm; the JSON also gives N/m where named so).

Issue 15 ("How it is checked"): notched beams a0/D = 0.5, span S = 2.5 D, thickness b = 50 mm, length 3 D, Section 6
parameters (``CSLMaterial()``) and mix, lattice against the cohesive reference (``csl_fem.reference``, Hillerborg
crack, plane stress) fed with the lattice's own σ(w) (the notched cylinder's, seed-averaged, as in
benchmarks/strength_table.py → ``benchmarks/results/strength_table.json`` ``laws.lattice``). Issue 11: Bažant's size
effect law (SEL)

    σ_N = B f_t (1 + D/D_0)^(-1/2),      σ_N = 3 F S / (2 b D²)    (nominal stress of the unnotched section)

fitted to the lattice peaks (and, for comparison, to the cohesive ones), and the fracture parameters it implies
through LEFM (Bažant & Planas 1998, eqs. 1.4.10 and 6.1.x): with G = σ_N² D g(α)/E (plane stress),
σ_N = √(E G_f / (g'(α₀) c_f + g(α₀) D)), hence

    G_f = (B f_t)² D_0 g(α₀) / E,        c_f = D_0 g(α₀) / g'(α₀).

g(α) = k(α)²/c_n² (K_I = F k(α)/(b √D), c_n = 3 S/(2 D)) is computed here for S/D = 2.5 (no handbook formula in the
repository covers S/D = 2.5) from the elastic load-point compliance C(α) of the cohesive reference's FE beam
(``notched_beam_elastic``, pads 0.3 D): k² = ½ d(E b C)/dα (Irwin–Kies, G = F² C'(a)/(2b)), differentiated by
finite differences; ``lefm_g(4.0, …)`` reproduces Tada's k(0.5) for S/D = 4 (tests/test_size_effect.py).

The lattice beams run through the scene layer (``csl_fem.scene``, Python ``Scene`` from a dict, the TOML schema of
docs/scenes.md), body x ∈ [0, 3D] (length), y ∈ [0, D] (depth, load at y = D), z ∈ [0, b]; notch 3 mm wide at
x = 1.5 D from y = 0 to 0.5 D:

* ``zone = "full"``: the whole beam is lattice; supports = rigid platens glued to bottom strips 0.3 D wide at
  x = 0.25 D and 2.75 D, free to rotate (rockers; the left one's lateral DOFs held, the right one's free), load =
  a rigid platen on a top strip 0.3 D wide at mid-span (rotation locked, lateral free) — benchmarks/strength_table.py's
  ``beam_notched`` (docs/validation.md §7: its rocker supports are why it is 836 N, not 1 023 N);
* ``zone = "partial"``: lattice in x ∈ [1.5 D − h, 1.5 D + h] (``h = HALF_ZONE(D)``), elastic FE elsewhere
  (E = 38 200 MPa, ν = 0.193: the lattice's macroscopic values), 5 mm elastic skin, ``guard = "stop"`` (a crack
  that reaches the lattice–FE interface ends the run with ``stopped_by = guard…`` and the run is flagged);
  the supports are knife-edge lines on the FE part (left pin, right roller: the scene layer refuses free-rotation
  platens on FE faces, and a line on an elastic FE face is a rocker's equivalent), the load platen as above.

Both: displacement control of the load platen at the rate the scene layer derives (quasi-static criterion), stop at
a post-peak drop to 0.6 of the peak (``[stop] drop``), CMOD = mean of three clip gauges across the notch mouth
(y = 2 mm, z = b/4, b/2, 3b/4, nodes within 4 mm), peak load F = the load platen's force.

Usage (from the repository root)::

    NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/size_effect.py --smoke                       # < 1 min
    NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/size_effect.py --D 50 --zone partial --seeds 1 2 3
    NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/size_effect.py --table    # cohesive side, SEL fits, JSON, PNG

Every lattice run writes ``benchmarks/results/size_effect_runs/D<D>_<zone>_seed<k>.json``; ``--table`` reads them
(and strength_table's full-lattice D = 50 runs, ``--with-strength-table``, default on) and writes
``benchmarks/results/size_effect.json`` and ``docs/figures/size_effect.png``.
"""
from __future__ import annotations

import argparse
import glob
import json
import math
import os
import time

import numpy as np

from csl_fem.experiments.common import environment, write_json

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
RUNS = os.path.join(HERE, "results", "size_effect_runs")
STRENGTH_JSON = os.path.join(HERE, "results", "strength_table.json")
STRENGTH_RUNS = os.path.join(HERE, "results", "strength_table_runs")

#: the lattice's macroscopic elastic constants (benchmarks/strength_table.py E_LATTICE, NU_LATTICE) [MPa, –]
E_LATTICE, NU_LATTICE = 38200.0, 0.193
A0_OVER_D = 0.5
SPAN_OVER_D = 2.5
THICKNESS = 50.0        # mm
NOTCH_WIDTH = 3.0       # mm
PAD_OVER_D = 0.3        # load and support strips (strength_table's D = 50 beam: 15 mm)
STOP_DROP = 0.6
#: the production runs' loading and stop (D = 50, seed 1: periods_to_peak 5 → 874.0 N, CMOD 0.0390 mm; 1.25 → 878.9 N,
#: 0.0386 mm, 5.7 × fewer steps); ``--periods-to-peak 1.25 --drop 0.8``
PRODUCTION = {"periods_to_peak": 1.25, "drop": 0.8}
#: cohesive-only sizes beyond the lattice's [mm]: how the SEL fit depends on the range of sizes
COHESIVE_EXTRA = (400.0, 800.0, 1600.0)
#: --smoke: one small, thin partial beam with the scene layer's smoke mix (seconds; the numbers mean little)
SMOKE = {"D": 40.0, "thickness": 20.0, "half_width": 35.0}


def half_zone(D: float) -> float:
    """Half width h [mm] of the partial lattice zone around the notch (x = 1.5 D ± h): 30 mm + 0.15 D."""
    return 30.0 + 0.15 * float(D)


def _check_D(D):
    D = float(D)
    if not (math.isfinite(D) and D >= 20.0):
        raise ValueError(f"D = {D!r} mm is invalid: the beam depth must be ≥ 20 mm (two aggregate sizes)")
    return D


def beam_scene_dict(D: float, zone: str = "partial", thickness: float = THICKNESS, guard: str = "stop",
                    half_width: float | None = None, smoke: bool = False, name: str | None = None,
                    periods_to_peak: float | None = None, drop: float = STOP_DROP) -> dict:
    """The scene (docs/scenes.md schema, as a dict) of the notched beam of depth ``D`` [mm]; see the module doc.
    ``periods_to_peak``: the scene layer's ``[control] periods_to_peak`` (default: the library's, 5); ``drop``: stop
    once the load has fallen below this fraction of the peak (``[stop] drop``; the post-peak branch established)."""
    if not (0.0 < float(drop) < 1.0):
        raise ValueError(f"drop = {drop!r} is invalid: a fraction of the peak in (0, 1)")
    D = _check_D(D)
    if zone not in ("full", "partial"):
        raise ValueError(f"zone = {zone!r} is invalid: use 'full' or 'partial'")
    if guard not in ("stop", "grow", "off"):
        raise ValueError(f"guard = {guard!r} is invalid: use 'stop', 'grow' or 'off'")
    b = float(thickness)
    L, S, xm = 3.0 * D, SPAN_OVER_D * D, 1.5 * D
    p = PAD_OVER_D * D
    a0, wn = A0_OVER_D * D, NOTCH_WIDTH
    xs = (xm - S / 2, xm + S / 2)
    d = {
        "scene": {"name": name or f"notched beam D = {D:g} mm ({zone} lattice)"},
        "body": {"add": [{"box": {"lo": [0, 0, 0], "hi": [L, D, b]}}],
                 "cut": [{"name": "notch", "box": {"lo": [xm - wn / 2, -1, -1], "hi": [xm + wn / 2, a0, b + 1]}}]},
        "fixture": [{"name": "load", "type": "platen", "face": "y1", "control": "displacement", "direction": -1,
                     "lateral": "free", "rotation": "locked",
                     "within": [[xm - p / 2, D - 1, -1], [xm + p / 2, D + 1, b + 1]]}],
        "gauge": [{"name": f"CMOD_{k}", "a": [xm - wn / 2, 2.0, z], "b": [xm + wn / 2, 2.0, z], "axis": "x",
                   "radius": 4.0} for k, z in enumerate((b / 4, b / 2, 3 * b / 4))],
        "stop": {"drop": float(drop)},
    }
    if zone == "full":
        d["fixture"] += [
            {"name": "left", "type": "platen", "face": "y0", "rotation": "free", "lateral": "glued",
             "within": [[xs[0] - p / 2, -1, -1], [xs[0] + p / 2, 1, b + 1]]},
            {"name": "right", "type": "platen", "face": "y0", "rotation": "free", "lateral": "free",
             "within": [[xs[1] - p / 2, -1, -1], [xs[1] + p / 2, 1, b + 1]]}]
    else:
        h = half_zone(D) if half_width is None else float(half_width)
        if not (p / 2 + 10.0 <= h <= S / 2 - 10.0):
            raise ValueError(f"half_width = {h:g} mm is invalid: the load strip (± {p / 2:g} mm) must lie on the "
                             f"lattice and the supports (± {S / 2:g} mm) on the FE part, 10 mm clear")
        d["zone"] = {"lattice": "region", "add": [{"box": {"lo": [xm - h, -1, -1], "hi": [xm + h, D + 1, b + 1]}}],
                     "E": E_LATTICE, "nu": NU_LATTICE, "skin": 5.0, "guard": guard}
        d["fixture"] += [
            {"name": "left", "type": "line", "face": "y0", "along": "z", "at": xs[0], "hold": "pin"},
            {"name": "right", "type": "line", "face": "y0", "along": "z", "at": xs[1], "hold": "roller"}]
    if periods_to_peak is not None:
        d["control"] = {"periods_to_peak": float(periods_to_peak)}
    if smoke:
        d["smoke"] = {"drop": STOP_DROP}
    return d


def nominal_stress(F, D, thickness=THICKNESS):
    """σ_N = 3 F S / (2 b D²) [MPa] of the notched beam (S = 2.5 D), F in N, D and b in mm."""
    D = np.asarray(D, float)
    return 1.5 * np.asarray(F, float) * SPAN_OVER_D * D / (float(thickness) * D * D)


# ================================================================================================ lattice runs
def run_beam(D, seed=1, zone="partial", smoke=False, guard="stop", thickness=THICKNESS, half_width=None, out=None,
             log=print, periods_to_peak=None, drop=STOP_DROP) -> dict:
    """One lattice run of the notched beam (scene layer); returns the peak, the CMOD at the peak and the curve.

    ``smoke``: the scene layer's ``--smoke`` variant (coarse mix d_0 = 8 mm, fast loading; the numbers mean little).
    ``thickness`` b and ``half_width`` h [mm] as in :func:`beam_scene_dict`."""
    from csl_fem.scene import run, scene_from_dict
    spec = beam_scene_dict(D, zone, thickness=thickness, guard=guard, half_width=half_width, smoke=smoke,
                           periods_to_peak=periods_to_peak, drop=drop)
    sc = scene_from_dict(spec, source=f"size_effect D{D:g} {zone}")
    t0 = time.perf_counter()
    res = run(sc, seed=int(seed), smoke=smoke, out=out, log=log)
    wall = time.perf_counter() - t0
    F = np.asarray(res.series("load.F"), float)
    u = np.asarray(res.series("load.u"), float)
    cm = np.mean([np.asarray(res.series(f"CMOD_{k}"), float) for k in range(3)], axis=0)
    pk = res.peak("load.F")
    k = int(pk["index"])
    summ = res.summary()
    info = {kk: summ.get(kk) for kk in ("n_struts", "n_particles", "n_nodes", "n_fe_nodes", "lattice_volume_fraction",
                                         "dt_s", "t_end_s", "rate", "rate_unit", "damping_per_s", "strut_steps",
                                         "timing_s", "fe")}
    guard_info = summ.get("guard")
    post = F[k:]
    return {
        "D_mm": float(D), "seed": int(seed), "zone": zone, "smoke": bool(smoke), "periods_to_peak": periods_to_peak,
        "stop_drop": float(drop),
        "thickness_mm": float(thickness), "zone_box": spec["zone"]["add"][0]["box"] if zone == "partial" else "whole beam",
        "peak_N": float(pk["value"]), "peak_reached": bool(pk["peak_reached"]),
        "u_at_peak_mm": float(u[k]), "cmod_at_peak_mm": float(cm[k]),
        "cmod_gauges_at_peak_mm": [float(res.series(f"CMOD_{j}")[k]) for j in range(3)],
        "sigma_N_MPa": float(nominal_stress(pk["value"], D, thickness)),
        "post_peak_min_over_peak": float(post.min() / pk["value"]) if len(post) else None,
        "stopped_by": res.stopped_by, "guard": guard_info, "n_steps": int(res.n_steps), "wall_s": wall,
        "energy_balance_error": float(res.energy_balance_error), "elastic": summ.get("elastic"), **info,
        "curve": {"u_mm": u[::2].tolist(), "F_N": F[::2].tolist(), "cmod_mm": cm[::2].tolist()},
    }


# the run's environment record and the atomic JSON writer are the experiment modules' (csl_fem.experiments.common)
_env = environment
_write = write_json


def run_path(D, zone, seed, smoke=False, periods_to_peak=None):
    tag = f"_p{periods_to_peak:g}" if periods_to_peak is not None else ""
    return os.path.join(RUNS, f"D{D:g}_{zone}_seed{seed}{tag}{'_smoke' if smoke else ''}.json")


# ================================================================================================ SEL and LEFM
def sel_fit(D, sigma_N, f_t: float) -> dict:
    """Least-squares fit of Bažant's SEL σ_N = B f_t (1 + D/D_0)^(-1/2) in its linear form
    Y = (f_t/σ_N)² = (1 + D/D_0)/B² = A D + C (Bažant & Planas 1998, §6.1); D [mm], σ_N and f_t [MPa].

    Returns {B, D0_mm, A, C, r2, n}; exact for data that obey the law. Needs ≥ 2 distinct sizes and A, C > 0
    (a fit with A ≤ 0 — no size effect, or a reverse one — or C ≤ 0 is refused with the values)."""
    D = np.asarray(D, float).ravel()
    s = np.asarray(sigma_N, float).ravel()
    if D.shape != s.shape or len(D) < 2 or len(np.unique(D)) < 2:
        raise ValueError(f"sel_fit: needs ≥ 2 distinct sizes D and one σ_N per D; got D = {D.tolist()}, "
                         f"σ_N = {s.tolist()}")
    if not (np.all(np.isfinite(D)) and np.all(D > 0) and np.all(np.isfinite(s)) and np.all(s > 0)):
        raise ValueError(f"sel_fit: D and σ_N must be finite and > 0; got D = {D.tolist()}, σ_N = {s.tolist()}")
    if not (math.isfinite(f_t) and f_t > 0):
        raise ValueError(f"sel_fit: f_t = {f_t!r} MPa must be finite and > 0")
    Y = (f_t / s) ** 2
    A, C = np.polyfit(D, Y, 1)
    if not (A > 0 and C > 0):
        raise ValueError(f"sel_fit: (f_t/σ_N)² = A D + C gives A = {A:.4g} /mm, C = {C:.4g}: the SEL needs A > 0 and "
                         "C > 0 (σ_N decreasing with D, finite at D → 0)")
    res = Y - (A * D + C)
    r2 = 1.0 - float(res @ res) / max(float(((Y - Y.mean()) ** 2).sum()), 1e-300)
    return {"B": float(1.0 / math.sqrt(C)), "D0_mm": float(C / A), "A_per_mm": float(A), "C": float(C),
            "r2": r2, "n": int(len(D)), "f_t_MPa": float(f_t)}


def sel_bootstrap(D, sigma_N, f_t, E, g, g_prime, n=2000, seed=0) -> dict:
    """Seed scatter of the SEL fit: the seeds resampled with replacement within each size (``n`` times, fixed
    ``seed``); the 16/50/84 % percentiles of B, D_0 [mm], G_f [N/m], c_f [mm] (resamples the SEL refuses are
    counted, not used)."""
    D = np.asarray(D, float)
    s = np.asarray(sigma_N, float)
    rng = np.random.default_rng(seed)
    groups = [np.nonzero(D == d)[0] for d in np.unique(D)]
    out, refused = [], 0
    for _ in range(int(n)):
        idx = np.concatenate([rng.choice(gi, size=len(gi), replace=True) for gi in groups])
        try:
            ft = sel_fit(D[idx], s[idx], f_t)
        except ValueError:
            refused += 1
            continue
        fr = sel_fracture(ft["B"], ft["D0_mm"], f_t, E, g, g_prime)
        out.append((ft["B"], ft["D0_mm"], fr["G_f_N_per_m"], fr["c_f_mm"]))
    a = np.asarray(out)
    pc = {nm: np.percentile(a[:, k], [16, 50, 84]).tolist() for k, nm in
          enumerate(("B", "D0_mm", "G_f_N_per_m", "c_f_mm"))} if len(a) else {}
    return {"n": int(n), "refused": refused, "percentiles_16_50_84": pc}


def sel_sigma(D, B, D0, f_t):
    """σ_N [MPa] of the SEL at depth(s) D [mm]."""
    return B * f_t / np.sqrt(1.0 + np.asarray(D, float) / D0)


def lefm_g(span_over_D: float = SPAN_OVER_D, a0_over_D: float = A0_OVER_D, half_range: float = 0.1, n: int = 11,
           D: float = 100.0, E: float = E_LATTICE, nu: float = NU_LATTICE, divisions: int = 24,
           pad_over_D: float = PAD_OVER_D) -> dict:
    """LEFM geometry functions of the notched three-point-bending beam from the FE compliance (plane stress).

    C(α) = load-point compliance of ``notched_beam_elastic`` (pads ``pad_over_D`` D, one mesh size for every α) at
    ``n`` notch depths α ∈ a0/D ± ``half_range``; f(α) = E b C; (1 − α)² f(α) fitted by a cubic (smooth: the
    compliance of a deep edge crack grows as (1 − α)^-2), differentiated at α₀: k(α₀)² = f'(α₀)/2 (Irwin–Kies,
    G = F² C'(a)/(2b), K_I = F k/(b √D)); with c_n = 3 S/(2D): g = k²/c_n², g' = f''/(2 c_n²) (σ_N = c_n F/(b D),
    G = σ_N² D g(α)/E). Done at ``divisions`` and 2 × ``divisions`` elements along the ligament and extrapolated
    as 1/divisions (S/D = 4, no pads: k/k_Tada = 0.983, 0.988, 0.989 at 12, 24, 36; extrapolated 0.992, within
    Tada's 0.5 % and the point load's indentation). Returns {k, g, g_prime, c_n, per-mesh values}."""
    from csl_fem.reference import notched_beam_elastic
    b = THICKNESS
    S = span_over_D * D
    al = np.linspace(a0_over_D - half_range, a0_over_D + half_range, int(n))
    per = []
    for div in (divisions, 2 * divisions):
        f = []
        for a in al:
            eb = notched_beam_elastic(D, float(a), S, b, E, nu, load_pad=pad_over_D * D, support_pad=pad_over_D * D,
                                      mesh_size=D * (1 - a0_over_D) / div)
            f.append(E * b * eb.deflection_compliance)
        f = np.asarray(f)
        q = np.poly1d(np.polyfit(al - a0_over_D, f * (1 - al) ** 2, 3))
        # f = q(α − α₀) / (1 − α)²: derivatives at α₀ in closed form
        x = 1.0 - a0_over_D
        q0, q1, q2 = q(0.0), q.deriv(1)(0.0), q.deriv(2)(0.0)
        f1 = q1 / x ** 2 + 2 * q0 / x ** 3
        f2 = q2 / x ** 2 + 4 * q1 / x ** 3 + 6 * q0 / x ** 4
        fit_err = float(np.abs(f * (1 - al) ** 2 - q(al - a0_over_D)).max() / np.abs(f * (1 - al) ** 2).mean())
        per.append({"divisions": div, "E_b_C": f.tolist(), "f1": float(f1), "f2": float(f2),
                    "k": float(math.sqrt(f1 / 2)), "cubic_fit_rel_error": fit_err})
    f1 = 2 * per[1]["f1"] - per[0]["f1"]
    f2 = 2 * per[1]["f2"] - per[0]["f2"]
    c_n = 1.5 * span_over_D
    k2 = f1 / 2.0
    return {"alpha": a0_over_D, "span_over_D": span_over_D, "pad_over_D": pad_over_D, "alphas": al.tolist(),
            "k": float(math.sqrt(k2)), "g": float(k2 / c_n ** 2), "g_prime": float(f2 / (2 * c_n ** 2)), "c_n": c_n,
            "per_mesh": per}


def sel_fracture(B, D0, f_t, E, g, g_prime) -> dict:
    """G_f [N/mm] and c_f [mm] implied by the SEL fit (B, D_0 [mm], f_t, E [MPa]): G_f = (B f_t)² D_0 g / E,
    c_f = D_0 g / g'."""
    Gf = (B * f_t) ** 2 * D0 * g / E
    return {"G_f_N_per_mm": float(Gf), "G_f_N_per_m": float(1e3 * Gf), "c_f_mm": float(D0 * g / g_prime)}


# ================================================================================================ cohesive side
def lattice_law():
    """The lattice's own σ(w) (notched cylinder, seed-averaged) stored by benchmarks/strength_table.py --table."""
    from csl_fem.reference import SofteningLaw
    if not os.path.exists(STRENGTH_JSON):
        raise SystemExit(f"{STRENGTH_JSON} not found: run benchmarks/strength_table.py --table first")
    with open(STRENGTH_JSON) as fh:
        lw = json.load(fh)["laws"]["lattice"]
    return SofteningLaw.tabulated(lw["w_mm"], lw["sigma_MPa"], name=lw["name"]), lw


def initial_tangent_Gf(law, lo=0.5, hi=0.9) -> dict:
    """G_f of the initial tangent of σ(w) [N/mm]: the straight line fitted to the law where lo f_t < σ < hi f_t,
    extended to σ = 0 at w_1; G_f = f_t w_1 / 2 (the area of the initial linear softening from f_t to w_1)."""
    w, sg = np.asarray(law.w, float), np.asarray(law.sigma, float)
    m = (sg > lo * law.f_t) & (sg < hi * law.f_t)
    if m.sum() < 2:
        raise ValueError(f"initial_tangent_Gf: fewer than 2 points of the law with {lo} f_t < σ < {hi} f_t")
    p = np.polyfit(w[m], sg[m], 1)
    w1 = -p[1] / p[0]
    return {"w1_mm": float(w1), "G_f_N_per_mm": float(0.5 * law.f_t * w1), "range": [lo, hi]}


def cohesive_beam(D, law, divisions=60, n_steps=150):
    """Cohesive reference for the beam of depth D (plane stress, pads 0.3 D, as strength_table's size series)."""
    from csl_fem.reference import notched_beam_curve, notched_beam_elastic
    S = SPAN_OVER_D * D
    eb = notched_beam_elastic(D, A0_OVER_D, S, THICKNESS, E_LATTICE, NU_LATTICE, load_pad=PAD_OVER_D * D,
                              support_pad=PAD_OVER_D * D, mesh_size=D * (1 - A0_OVER_D) / divisions)
    c = notched_beam_curve(D, A0_OVER_D, S, THICKNESS, E_LATTICE, NU_LATTICE, law, beam=eb, n_steps=n_steps)
    Fp, cp = c.peak()
    return {"D_mm": float(D), "peak_N": float(Fp), "cmod_at_peak_mm": float(cp),
            "sigma_N_MPa": float(nominal_stress(Fp, D)), "divisions": divisions, "n_steps": n_steps,
            "curve": {"cmod_mm": np.asarray(c.cmod).tolist(), "F_N": np.asarray(c.F).tolist()}}


# ================================================================================================ table
def _load_runs(smoke=False):
    runs = []
    for p in sorted(glob.glob(os.path.join(RUNS, "D*_seed*.json"))):
        if p.endswith("_smoke.json") != bool(smoke):
            continue
        with open(p) as fh:
            runs.append(json.load(fh))
    return runs


def _strength_table_d50():
    """strength_table's full-lattice D = 50 beams (rocker platens, rigid load platen; seeds 1 2 3)."""
    out = []
    for p in sorted(glob.glob(os.path.join(STRENGTH_RUNS, "beam_notched_seed[0-9].json"))):
        with open(p) as fh:
            r = json.load(fh)
        out.append({"D_mm": 50.0, "seed": r["seed"], "zone": "full (strength_table)", "peak_N": r["peak_force_N"],
                    "cmod_at_peak_mm": r["cmod_at_peak_mm"], "sigma_N_MPa": float(nominal_stress(r["peak_force_N"], 50)),
                    "wall_s": r["wall_s"], "stopped_by": r["stopped_by"], "n_struts": r["n_struts"],
                    "source": os.path.relpath(p, ROOT)})
    return out


def _label(r):
    """Group of a run: 'partial' (production loading), 'full (strength_table)', or a rate-check variant."""
    if r["zone"] != "partial":
        return r["zone"]
    ptp = r.get("periods_to_peak")
    if ptp == PRODUCTION["periods_to_peak"]:
        return "partial"
    return f"partial, periods_to_peak {5.0 if ptp is None else ptp:g} (rate check)"


def cmod_at_peak_vertex(curve, frac=0.98):
    """CMOD at the peak [mm], insensitive to the noise of a flat top: the vertex of the parabola F(CMOD) fitted to the
    contiguous records around the maximum with F ≥ frac × F_max (None without a CMOD curve or < 4 such records)."""
    if not curve or "cmod_mm" not in curve:
        return None
    F, cm = np.asarray(curve["F_N"], float), np.asarray(curve["cmod_mm"], float)
    k = int(np.argmax(F))
    i, j = k, k
    while i > 0 and F[i - 1] >= frac * F[k]:
        i -= 1
    while j < len(F) - 1 and F[j + 1] >= frac * F[k]:
        j += 1
    if j - i + 1 < 4:
        return None
    p = np.polyfit(cm[i:j + 1], F[i:j + 1], 2)
    return float(-p[1] / (2 * p[0])) if p[0] < 0 else None


def _ms(v):
    v = np.asarray(v, float)
    return float(v.mean()), (float(v.std(ddof=1)) if len(v) > 1 else 0.0)


def make_table(smoke=False, with_strength_table=True, figure=True, json_path=None, fig_path=None):
    """Cohesive side, lattice vs cohesive per D, SEL fits and their G_f, c_f; JSON + PNG + Markdown on stdout."""
    law, lw = lattice_law()
    runs = _load_runs(smoke)
    if with_strength_table and not smoke:
        runs += _strength_table_d50()
    if not runs:
        raise SystemExit("no lattice runs stored: run --D … --zone … --seeds … first")
    Ds = sorted({r["D_mm"] for r in runs})
    g = lefm_g(divisions=6 if smoke else 24)
    # the cohesive side at the lattice's sizes (two at least) and, unless smoke, beyond (the SEL's range dependence)
    cDs = sorted(set(Ds) | ({2 * Ds[0]} if len(Ds) < 2 else set()) | (set() if smoke else set(COHESIVE_EXTRA)))
    coh = {D: cohesive_beam(D, law, divisions=16 if smoke else 60, n_steps=50 if smoke else 150) for D in cDs}
    rows, md = [], ["| D [mm] | lattice zone | seeds | peak F [N] per seed | mean ± sd | cohesive | ratio | "
                    "CMOD at peak [mm] per seed | mean ± sd | cohesive | ratio | CMOD at the vertex, mean (ratio) | "
                    "σ_N [MPa] |", "|" + "---|" * 13]
    groups = {}
    for r in runs:
        groups.setdefault((r["D_mm"], _label(r)), []).append(r)
    for (D, zone), rs in sorted(groups.items()):
        rs = sorted(rs, key=lambda r: r["seed"])
        F = [r["peak_N"] for r in rs]
        cm = [r["cmod_at_peak_mm"] for r in rs]
        mF, sF = _ms(F)
        mc, sc = _ms(cm)
        cv = [cmod_at_peak_vertex(r.get("curve")) for r in rs]
        mv = _ms(cv)[0] if all(x is not None for x in cv) else None
        c = dict(coh[D])
        bf = rs[0].get("thickness_mm", THICKNESS) / THICKNESS   # plane stress: F ∝ b
        c["peak_N"] = c["peak_N"] * bf
        row = {"thickness_mm": bf * THICKNESS, "D_mm": D, "zone": zone, "seeds": [r["seed"] for r in rs], "peak_N": F, "peak_mean_N": mF,
               "peak_sd_N": sF, "cmod_at_peak_mm": cm, "cmod_mean_mm": mc, "cmod_sd_mm": sc,
               "sigma_N_MPa": [r["sigma_N_MPa"] for r in rs], "cohesive_peak_N": c["peak_N"],
               "cohesive_cmod_at_peak_mm": c["cmod_at_peak_mm"], "ratio_peak": mF / c["peak_N"],
               "ratio_cmod": mc / c["cmod_at_peak_mm"], "cmod_vertex_mm": cv,
               "ratio_cmod_vertex": (mv / c["cmod_at_peak_mm"]) if mv else None, "wall_s": [r.get("wall_s") for r in rs],
               "stopped_by": [r.get("stopped_by") for r in rs],
               "guard_tripped": [bool((r.get("guard") or {}).get("tripped")) for r in rs],
               "n_struts": [r.get("n_struts") for r in rs]}
        rows.append(row)
        md.append(f"| {D:.0f} | {zone} | {', '.join(str(s) for s in row['seeds'])} | {', '.join(f'{x:.0f}' for x in F)} "
                  f"| {mF:.0f} ± {sF:.0f} | {c['peak_N']:.0f} | {row['ratio_peak']:.3f} | "
                  f"{', '.join(f'{x:.4f}' for x in cm)} | {mc:.4f} ± {sc:.4f} | {c['cmod_at_peak_mm']:.4f} | "
                  f"{row['ratio_cmod']:.3f} | " + (f"{mv:.4f} ({row['ratio_cmod_vertex']:.3f})" if mv else "–") +
                  f" | {_ms(row['sigma_N_MPa'])[0]:.3f} |")
    f_t = float(lw["f_t_MPa"])
    G_F = float(lw["G_F_N_per_m"]) * 1e-3
    fits = {}
    # the SEL on the lattice: per D, the partial runs where present (the full ones at D = 50 are the check)
    chosen = []
    for D in Ds:
        part = [r for r in runs if r["D_mm"] == D and _label(r) == "partial"]
        chosen += part or [r for r in runs if r["D_mm"] == D and r["zone"].startswith("full")]
    if len({r["D_mm"] for r in chosen}) >= 2:
        fit = sel_fit([r["D_mm"] for r in chosen], [r["sigma_N_MPa"] for r in chosen], f_t)
        fit.update(sel_fracture(fit["B"], fit["D0_mm"], f_t, E_LATTICE, g["g"], g["g_prime"]))
        fit["points"] = [{"D_mm": r["D_mm"], "zone": r["zone"], "seed": r["seed"], "sigma_N_MPa": r["sigma_N_MPa"]}
                         for r in chosen]
        fit["bootstrap"] = sel_bootstrap([r["D_mm"] for r in chosen], [r["sigma_N_MPa"] for r in chosen], f_t,
                                         E_LATTICE, g["g"], g["g_prime"])
        fits["lattice"] = fit
    same = [D for D in cDs if D in Ds] if len(Ds) >= 2 else cDs[:2]
    for nm, dd in (("cohesive", same), (f"cohesive {cDs[0]:g}–{cDs[-1]:g}", cDs)):
        if len(dd) >= 2 and (nm == "cohesive" or len(cDs) > len(same)):
            fit = sel_fit(dd, [coh[D]["sigma_N_MPa"] for D in dd], f_t)
            fit.update(sel_fracture(fit["B"], fit["D0_mm"], f_t, E_LATTICE, g["g"], g["g_prime"]))
            fit["D_mm"] = list(dd)
            fits[nm] = fit
    Gf_tan = initial_tangent_Gf(law)
    md += ["", f"SEL σ_N = B f_t (1 + D/D_0)^(-1/2), f_t = {f_t:.3f} MPa (the lattice σ(w)'s), E = {E_LATTICE:.0f} MPa, "
               f"g(α₀) = {g['g']:.4f}, g'(α₀) = {g['g_prime']:.4f} (S/D = {SPAN_OVER_D}, a0/D = {A0_OVER_D}); "
               f"G_F of the σ(w) = {1e3 * G_F:.1f} N/m; its initial-tangent G_f = {1e3 * Gf_tan['G_f_N_per_mm']:.1f} N/m "
               f"(G_F/G_f = {G_F / Gf_tan['G_f_N_per_mm']:.2f}); l_ch = E G_F/f_t² = {E_LATTICE * G_F / f_t ** 2:.0f} mm", "",
           "| data | points | B | D_0 [mm] | r² | G_f [N/m] | G_F / G_f | c_f [mm] |", "|---|---|---|---|---|---|---|---|"]
    bs = fits.get("lattice", {}).get("bootstrap", {}).get("percentiles_16_50_84")
    for nm, ft in fits.items():
        md.append(f"| {nm} | {ft['n']} | {ft['B']:.3f} | {ft['D0_mm']:.1f} | {ft['r2']:.3f} | {ft['G_f_N_per_m']:.1f} | "
                  f"{G_F / ft['G_f_N_per_mm']:.2f} | {ft['c_f_mm']:.1f} |")
    if bs:
        md += ["", "lattice fit, seeds resampled within each size (2000×): 16/50/84 % — " +
               ", ".join(f"{k} {v[0]:.3g} / {v[1]:.3g} / {v[2]:.3g}" for k, v in bs.items()) +
               f" ({fits['lattice']['bootstrap']['refused']} resamples without a size effect)"]
    out = {"smoke": bool(smoke), "E_MPa": E_LATTICE, "nu": NU_LATTICE, "a0_over_D": A0_OVER_D,
           "span_over_D": SPAN_OVER_D, "thickness_mm": THICKNESS, "law": {k: lw[k] for k in ("name", "f_t_MPa",
                                                                                              "G_F_N_per_m", "w_c_mm")},
           "lefm": g, "initial_tangent_Gf": Gf_tan, "l_ch_mm": E_LATTICE * G_F / f_t ** 2, "rows": rows, "cohesive": {f"{D:g}": coh[D] for D in cDs}, "sel": fits,
           "runs": [{k: v for k, v in r.items() if k != "curve"} for r in runs],
           "markdown": "\n".join(md), "environment": _env(),
           "command": "NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/size_effect.py " + ("--smoke" if smoke else "--table")}
    path = json_path or os.path.join(HERE, "results", "size_effect_smoke.json" if smoke else "size_effect.json")
    _write(path, out)
    if figure:
        _figure(out, runs, fig_path or os.path.join(ROOT, "docs", "figures",
                                                     "size_effect_smoke.png" if smoke else "size_effect.png"))
    print("\n".join(md))
    print(f"written {path}")
    return out


def _figure(out, runs, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    f_t = out["law"]["f_t_MPa"]
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.4))
    mk = {"partial": ("o", "C0", "lattice, partial (lattice middle, FE ends)"),
          "full": ("s", "C2", "lattice, full (scene)"), "full (strength_table)": ("D", "C2", "lattice, full (strength_table)")}
    for zone, (m, col, lab) in mk.items():
        rs = [r for r in runs if _label(r) == zone]
        if rs:
            ax[0].plot([r["D_mm"] for r in rs], [r["sigma_N_MPa"] / f_t for r in rs], m, mfc="none", color=col,
                       label=lab)
    Ds = sorted(float(k) for k in out["cohesive"])
    ax[0].plot(Ds, [out["cohesive"][f"{D:g}"]["sigma_N_MPa"] / f_t for D in Ds], "k^", label="cohesive, lattice σ(w)")
    Dg = np.geomspace(min(Ds) / 2, max(Ds) * 2, 100)
    for nm, ft in out["sel"].items():
        ls = "C0-" if nm == "lattice" else ("k--" if nm == "cohesive" else "k:")
        if ft:
            ax[0].plot(Dg, sel_sigma(Dg, ft["B"], ft["D0_mm"], f_t) / f_t, ls,
                       label=f"SEL fit, {nm}: B = {ft['B']:.2f}, D$_0$ = {ft['D0_mm']:.0f} mm")
    ft = out["sel"].get("lattice")
    if ft:
        ax[0].plot(Dg, ft["B"] * np.sqrt(ft["D0_mm"] / Dg), "C0-.", lw=0.8, label="LEFM asymptote of the lattice fit")
    ax[0].set_xscale("log")
    ax[0].set_yscale("log")
    from matplotlib.ticker import FixedLocator, FormatStrFormatter, NullFormatter
    ax[0].xaxis.set_major_locator(FixedLocator([25, 50, 100, 200, 400, 800, 1600, 3200]))
    ax[0].yaxis.set_major_locator(FixedLocator([0.1, 0.15, 0.2, 0.3, 0.4, 0.5, 0.6, 0.8, 1.0, 1.2]))
    for axis in (ax[0].xaxis, ax[0].yaxis):
        axis.set_major_formatter(FormatStrFormatter("%g"))
        axis.set_minor_formatter(NullFormatter())
    ax[0].set_xlabel("D [mm]")
    ax[0].set_ylabel("σ$_N$ / f$_t$   (σ$_N$ = 3FS/(2bD²), f$_t$ = %.2f MPa)" % f_t)
    ax[0].set_title("notched 3PB, a$_0$/D = 0.5, S = 2.5 D, b = 50 mm")
    ax[0].legend(fontsize=7)
    ax[0].grid(True, which="both", alpha=0.3)
    for k, D in enumerate(sorted({r["D_mm"] for r in runs})):
        col = f"C{k}"
        for r in [r for r in runs if r["D_mm"] == D and "curve" in r and _label(r) == "partial"]:
            bt = r.get("thickness_mm", THICKNESS)
            ax[1].plot(r["curve"]["cmod_mm"], np.asarray(r["curve"]["F_N"]) / bt, "-", color=col, lw=0.7, alpha=0.7)
        c = out["cohesive"][f"{D:g}"]["curve"]
        ax[1].plot(c["cmod_mm"], np.asarray(c["F_N"]) / THICKNESS, "--", color=col, lw=1.5,
                   label=f"D = {D:g}: cohesive (dashed), lattice seeds (thin)")
    ax[1].set_xlabel("CMOD [mm]")
    ax[1].set_ylabel("F / b [N/mm]")
    ax[1].set_xlim(0, 0.2)
    ax[1].legend(fontsize=7)
    ax[1].grid(True, alpha=0.3)
    fig.tight_layout()
    os.makedirs(os.path.dirname(path), exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ================================================================================================ main
def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--smoke", action="store_true", help="one small thin partial beam (SMOKE, smoke mix) + the table "
                    "(its cohesive side and an SEL fit of the cohesive peaks at D = 40, 80)")
    ap.add_argument("--D", nargs="+", type=float, help="beam depths to run [mm]")
    ap.add_argument("--zone", choices=("partial", "full"), default="partial")
    ap.add_argument("--seeds", nargs="+", type=int, default=[1])
    ap.add_argument("--guard", choices=("stop", "grow", "off"), default="stop")
    ap.add_argument("--periods-to-peak", type=float, default=None,
                    help="the scene's [control] periods_to_peak (default the library's 5; a faster loading)")
    ap.add_argument("--drop", type=float, default=STOP_DROP,
                    help=f"stop once the load has fallen below this fraction of its peak (default {STOP_DROP})")
    ap.add_argument("--table", action="store_true", help="cohesive side + SEL fits + JSON + PNG from the stored runs")
    ap.add_argument("--no-strength-table", action="store_true",
                    help="do not add strength_table's full-lattice D = 50 runs to the table")
    a = ap.parse_args(argv)
    if not (a.smoke or a.D or a.table):
        ap.error("nothing to do: give --smoke, --D … or --table")
    for s in a.seeds:
        if s < 0:
            ap.error(f"--seeds: {s} is invalid (a seed is an integer ≥ 0)")
    if a.smoke:
        r = run_beam(SMOKE["D"], seed=a.seeds[0], zone="partial", smoke=True, guard=a.guard,
                     thickness=SMOKE["thickness"], half_width=SMOKE["half_width"],
                     periods_to_peak=PRODUCTION["periods_to_peak"])
        r["environment"] = _env()
        _write(run_path(SMOKE["D"], "partial", a.seeds[0], smoke=True), r)
        print(f"[smoke D {SMOKE['D']:g}, b {SMOKE['thickness']:g}] peak {r['peak_N']:.0f} N  CMOD "
              f"{r['cmod_at_peak_mm']:.4f} mm  wall {r['wall_s']:.0f} s  ({r['stopped_by']})", flush=True)
        make_table(smoke=True, with_strength_table=False)
        return 0
    for D in a.D or ():
        for s in a.seeds:
            r = run_beam(D, seed=s, zone=a.zone, guard=a.guard, periods_to_peak=a.periods_to_peak, drop=a.drop)
            r["environment"] = _env()
            r["command"] = (f"NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/size_effect.py --D {D:g} "
                            f"--zone {a.zone} --seeds {s}" +
                            (f" --periods-to-peak {a.periods_to_peak:g}" if a.periods_to_peak is not None else "") +
                            (f" --drop {a.drop:g}" if a.drop != STOP_DROP else ""))
            _write(run_path(D, a.zone, s, periods_to_peak=a.periods_to_peak), r)
            print(f"[D {D:g} {a.zone} seed {s}] peak {r['peak_N']:.1f} N  CMOD {r['cmod_at_peak_mm']:.4f} mm  "
                  f"steps {r['n_steps']}  struts {r['n_struts']}  wall {r['wall_s']:.0f} s  ({r['stopped_by']})",
                  flush=True)
    if a.table:
        make_table(with_strength_table=not a.no_strength_table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
