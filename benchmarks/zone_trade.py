#!/usr/bin/env python3
"""Speed–accuracy trade of the lattice zone on the shipped scenes: full lattice vs ``lattice = "auto"`` vs the
scene's hand-chosen zone (issue 14). Units: N, mm, s.

For each scene and seed: peak of the driver's force, dissipated energy at the end, strut count, strut-steps, wall
time, whether the guard tripped, the zone box. Writes one JSON per run (benchmarks/results/zone_trade/) and a
Markdown table (--table).

    NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/zone_trade.py --scenes three_point_bending l_panel \\
        --seeds 1 2 3 --smoke --out benchmarks/results/zone_trade --table benchmarks/results/zone_trade/table.md
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os

import numpy as np

from csl_fem.io import atomic
from csl_fem.scene import Zone, load_scene, run
from csl_fem.scene.auto import AutoZoneOptions

HERE = os.path.dirname(os.path.abspath(__file__))


def variants(sc):
    out = {"full": dataclasses.replace(sc, zone=Zone())}
    z = sc.zone
    base = z if z.region is not None else Zone(E=35000.0, skin=5.0)
    out["auto"] = dataclasses.replace(sc, zone=dataclasses.replace(base, region=None, auto=AutoZoneOptions(),
                                                                    guard="stop"))
    if z.region is not None:
        out["hand"] = sc
    return out


def one(sc, seed, smoke, out_json):
    res = run(sc, seed=seed, smoke=smoke, log=lambda *a: None)
    s = res.summary()
    drv = f"{sc.driver.name}.F"
    rec = {"scene": sc.name, "seed": seed, "smoke": smoke, "peak_N": s["peaks"][drv]["value"],
           "peak_reached": s["peaks"][drv]["peak_reached"], "W_diss_end": float(res.series("W_diss_N")[-1]
                                                                                + res.series("W_diss_T")[-1]),
           "n_struts": s["n_struts"], "strut_steps": s["strut_steps"], "wall_s": s["wall_s"],
           "lattice_volume_fraction": s["lattice_volume_fraction"], "stopped_by": s["stopped_by"],
           "guard": s.get("guard"), "auto_zone": s.get("auto_zone"), "energy_balance_error": s["energy_balance_error"]}
    atomic.write_json(out_json, rec)
    return rec


def table(recs):
    rows = ["| scene | variant | seeds | peak [N] (mean ± sd) | vs full | W_d end [N·mm] | lattice vol. fraction | "
            "strut-steps (rel. full) | wall [s] | guard |", "|---|---|---|---|---|---|---|---|---|---|"]
    by = {}
    for r in recs:
        by.setdefault((r["scene"], r["variant"]), []).append(r)
    for (scn, var), rs in sorted(by.items()):
        p = np.array([r["peak_N"] for r in rs])
        full = by.get((scn, "full"))
        pf = np.mean([r["peak_N"] for r in full]) if full else np.nan
        sf = np.mean([r["strut_steps"] for r in full]) if full else np.nan
        sd = p.std(ddof=1) if len(p) > 1 else 0.0
        rows.append(f"| {scn} | {var} | {len(rs)} | {p.mean():.1f} ± {sd:.1f} | {100 * (p.mean() / pf - 1):+.1f} % | "
                    f"{np.mean([r['W_diss_end'] for r in rs]):.1f} | {np.mean([r['lattice_volume_fraction'] for r in rs]):.2f} | "
                    f"{np.mean([r['strut_steps'] for r in rs]) / sf:.2f} | {np.mean([r['wall_s'] for r in rs]):.0f} | "
                    f"{sum(bool(r['guard'] and r['guard']['tripped']) for r in rs)}/{len(rs)} tripped |")
    return "\n".join(rows) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", nargs="+", default=["three_point_bending", "l_panel"])
    ap.add_argument("--seeds", nargs="+", type=int, default=[1])
    ap.add_argument("--smoke", action="store_true")
    ap.add_argument("--variants", nargs="+", default=["full", "auto", "hand"])
    ap.add_argument("--out", default=os.path.join(HERE, "results", "zone_trade"))
    ap.add_argument("--table")
    a = ap.parse_args(argv)
    recs = []
    for name in a.scenes:
        sc = load_scene(os.path.join(HERE, "..", "examples", f"{name}.toml"))
        for var, scv in variants(sc).items():
            if var not in a.variants:
                continue
            for s in a.seeds:
                path = os.path.join(a.out, f"{name}_{var}_s{s}{'_smoke' if a.smoke else ''}.json")
                if os.path.exists(path):
                    r = json.load(open(path))
                else:
                    r = one(scv, s, a.smoke, path)
                r["variant"] = var
                recs.append(r)
                print(f"{name} {var} seed {s}: peak {r['peak_N']:.1f} N, {r['wall_s']:.0f} s, {r['stopped_by'][:60]}",
                      flush=True)
    if a.table:
        atomic.write_text(a.table, table(recs))
        print(table(recs))


if __name__ == "__main__":
    main()
