#!/usr/bin/env python3
"""Which trip rule of the interface guard separates a hand zone that is too small (the crack runs into the elastic
FE part) from one that is right? (issue 14, docs/speed_accuracy.md §8). Units: N, mm, s.

Every case runs with ``guard = "off"`` (the guard watches and reports, the run goes on), so the whole history of
the band energy W_band (the energy dissipated in the band ``guard_band`` = 1.5 d_a beside the lattice–FE
interfaces) and of the dissipated energy W_d is kept. Each candidate rule is then applied to that history
afterwards — where would it have tripped? A rule trips at the first record where W_band > ``fraction`` × W_d and
W_band > its floor:

* ``facet`` (the library's rule): floor ½ G_t d_a², one facet's worth;
* ``crack``: floor G_t × band × t, one straight crack across the band through the body's thickness t (its smallest
  bounding-box extent) at the facet's fracture energy G_t — the band must hold a crack, not a few damaged facets;
* ``crack2``: twice that.

Whether a run is right is judged against the full lattice of the same scene (benchmarks/zone_trade.py's JSONs, the
same mix): the peak within 2 standard deviations of the full lattice's seed scatter and the same branches. The cases:

* ``l_panel_small``: the L-shaped panel with the zone first shipped with it (x 20–80, y 20–101 mm): the crack from
  the re-entrant corner runs into the FE leg (the guard stopped 3/3 seeds in docs/speed_accuracy.md §8) — must trip;
* ``three_point_bending_small``: the notched beam with the zone x 62–88 mm of tests/test_scene.py (the guard tests);
* ``l_panel``, ``three_point_bending``, ``nooru_mohamed_path0``, ``nooru_mohamed_path4b``: the shipped hand zones
  (``--smoke`` mix); ``*_paper``: the same at the paper's mix; ``four_point_shear`` and ``four_point_shear_c04``
  (D = 100, x_m ± 50): the paper mix.

    NUMBA_NUM_THREADS=1 nice -n 5 .venv/bin/python benchmarks/guard_floor.py --seeds 1 2 3 \\
        --table benchmarks/results/guard_floor/table.md

One JSON per run in benchmarks/results/guard_floor/ (peak, crack pattern, the band history); an existing JSON is
reused (``--rerun`` runs again).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os

import numpy as np

import zone_trade as zt
from csl_fem.io import atomic
from csl_fem.scene import load_scene, run
from csl_fem.scene.csg import Box

HERE = os.path.dirname(os.path.abspath(__file__))
OUT = os.path.join(HERE, "results", "guard_floor")
#: case → (zone_trade scene name, smoke?, zone override (lo, hi) or None: the hand zone of zone_trade)
CASES = {
    "l_panel_small": ("l_panel", True, ((20.0, 20.0, -1.0), (80.0, 101.0, 31.0))),
    "l_panel": ("l_panel", True, None),
    "three_point_bending": ("three_point_bending", True, None),
    "nooru_mohamed_path0": ("nooru_mohamed_path0", True, None),
    "nooru_mohamed_path4b": ("nooru_mohamed_path4b", True, None),
    "three_point_bending_small": ("three_point_bending", True, ((62.0, -1.0, -1.0), (88.0, 51.0, 41.0))),
    "l_panel_small_paper": ("l_panel", False, ((20.0, 20.0, -1.0), (80.0, 101.0, 31.0))),
    "l_panel_paper": ("l_panel", False, None),
    "nooru_mohamed_path4b_paper": ("nooru_mohamed_path4b", False, None),
    "four_point_shear": ("four_point_shear", False, None),
    "four_point_shear_c04": ("four_point_shear_c04", False, None),
}
RULES = ("facet", "crack", "crack2")


def scene_of(case):
    name, smoke, box = CASES[case]
    sc = zt.variants(name, ["hand"])["hand"]
    z = sc.zone
    if box is not None:
        z = dataclasses.replace(z, region=Box(box[0], box[1], name=None))
    return dataclasses.replace(sc, zone=dataclasses.replace(z, guard="off")), smoke


def one(case, seed, path):
    sc, smoke = scene_of(case)
    res = run(sc, seed=seed, smoke=smoke, log=lambda *a: None)
    s = res.summary()
    drv = f"{res.scene.driver.name}.F"
    h = res.history
    lo, hi = (np.asarray(v, float) for v in res.scene.body.bounds())
    g = s["guard"]
    rec = {"case": case, "seed": seed, "smoke": smoke, "peak_N": s["peaks"][drv]["value"],
           "stopped_by": s["stopped_by"], "n_struts": s["n_struts"], "wall_s": s["wall_s"],
           "G_t_N_per_mm": float(res.built.material.G_t), "d_a_mm": float(res.built.mix.da),
           "band_mm": g["band_mm"], "fraction": g["fraction"], "thickness_mm": float(np.min(hi - lo)),
           "W_band": np.asarray(h["guard_W_band"], float).tolist(),
           "W_diss": (np.asarray(h["W_diss_N"], float) + np.asarray(h["W_diss_T"], float)).tolist(),
           "F": np.asarray(res.series(drv), float).tolist(), "crack": zt.crack_pattern(res)}
    atomic.write_json(path, rec)
    return rec


def floors(r):
    f = 0.5 * r["G_t_N_per_mm"] * r["d_a_mm"] ** 2
    c = r["G_t_N_per_mm"] * r["band_mm"] * r["thickness_mm"]
    return {"facet": f, "crack": max(f, c), "crack2": max(f, 2 * c)}


def trips(r):
    """{rule: (record, F there / peak, before the peak?) or None}: where each rule would have tripped."""
    wb, wd, F = (np.asarray(r[k]) for k in ("W_band", "W_diss", "F"))
    kp = int(np.argmax(F))
    out = {}
    for rule, fl in floors(r).items():
        k = np.flatnonzero((wb > fl) & (wb > r["fraction"] * np.maximum(wd, 1e-300)))
        out[rule] = None if len(k) == 0 else (int(k[0]), float(F[k[0]] / F[kp]), bool(k[0] < kp))
    return out


def verdict(case):
    """The full lattice's peak (mean, sd over its seeds) from zone_trade's JSONs of the same mix, or None."""
    name, smoke, _ = CASES[case]
    ps = []
    for s in (1, 2, 3):
        p = os.path.join(zt.HERE, "results", "zone_trade", f"{name}_full_s{s}{'_smoke' if smoke else ''}.json")
        if os.path.exists(p):
            ps.append(json.load(open(p))["peak_N"])
    return (float(np.mean(ps)), float(np.std(ps, ddof=1)) if len(ps) > 1 else 0.0, len(ps)) if ps else None


def table(recs):
    rows = ["| case | seed | mix | peak [N] | full lattice peak [N] (seeds) | W_band end [N·mm] (share of W_d) | "
            "floors facet / crack [N·mm] | " + " | ".join(f"`{r}` trips at (F/F_peak)" for r in RULES) + " |",
            "|---|---|---|---|---|---|---|" + "---|" * len(RULES)]
    for r in sorted(recs, key=lambda r: (r["case"], r["seed"])):
        v = verdict(r["case"])
        fl = floors(r)
        t = trips(r)
        cell = []
        for rule in RULES:
            q = t[rule]
            cell.append("–" if q is None else f"record {q[0]} ({q[1]:.2f}, {'pre' if q[2] else 'post'}-peak)")
        vs = "–" if v is None else f"{v[0]:.0f} ± {v[1]:.0f} ({v[2]})"
        rows.append(f"| {r['case']} | {r['seed']} | {'smoke' if r['smoke'] else 'paper'} | {r['peak_N']:.0f} | {vs} | "
                    f"{r['W_band'][-1]:.1f} ({100 * r['W_band'][-1] / max(r['W_diss'][-1], 1e-300):.0f} %) | "
                    f"{fl['facet']:.1f} / {fl['crack']:.1f} | " + " | ".join(cell) + " |")
    return "\n".join(rows) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    ap.add_argument("--seeds", nargs="+", type=int, default=[1, 2, 3])
    ap.add_argument("--out", default=OUT)
    ap.add_argument("--table")
    ap.add_argument("--rerun", action="store_true")
    a = ap.parse_args(argv)
    os.makedirs(a.out, exist_ok=True)
    recs = []
    for case in a.cases:
        for s in a.seeds:
            path = os.path.join(a.out, f"{case}_s{s}.json")
            r = json.load(open(path)) if os.path.exists(path) and not a.rerun else one(case, s, path)
            recs.append(r)
            print(f"{case} seed {s}: peak {r['peak_N']:.1f} N, W_band end {r['W_band'][-1]:.2f} N·mm, trips "
                  f"{trips(r)}", flush=True)
    txt = table(recs)
    if a.table:
        atomic.write_text(a.table, txt)
    print(txt)


if __name__ == "__main__":
    main()
