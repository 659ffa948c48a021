#!/usr/bin/env python3
"""Is the partial zone's peak in bending a matter of inertia? (issue 14: the hand and automatic zones of the
three-point-bending beam peak 6–7 % below the full lattice.) The condensed FE part is massless, the lattice is not,
so a loading fast enough for inertia to matter would load the two differently. This reruns a scene's ``--smoke``
variant (zone_trade.py's variants: full, hand, auto) at a slower loading, ``periods_to_peak`` = T (the smoke
variant's is 2), and prints one JSON line per run: peak of the driver's force [N], the driver's displacement at it
[mm], steps, wall [s]. Compare with the ``--smoke`` runs of zone_trade.py (benchmarks/results/zone_trade/,
``<scene>_<variant>_s<seed>_smoke.json``): the same seed and zone give the same meso-structure, so the change of
each run's peak with T is the rate effect alone. Units: N, mm, s.

    NUMBA_NUM_THREADS=1 nice -n 5 .venv/bin/python benchmarks/zone_rate.py --periods-to-peak 8 --seeds 1 2 3 \\
        --variants hand full > benchmarks/results/zone_trade/three_point_bending_ptp8_smoke.jsonl
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import time

from csl_fem.scene import run
from zone_trade import SCENES, variants        # the script's own folder is on sys.path


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", default="three_point_bending", choices=sorted(SCENES))
    ap.add_argument("--periods-to-peak", type=float, default=8.0)
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--variants", nargs="+", default=["hand", "full"])
    a = ap.parse_args(argv)
    if not a.periods_to_peak > 0:
        ap.error(f"--periods-to-peak = {a.periods_to_peak} must be > 0")
    for v, sc in variants(a.scene, a.variants).items():
        sm = sc.for_smoke()
        sm = dataclasses.replace(sm, control=dataclasses.replace(sm.control, periods_to_peak=a.periods_to_peak))
        drv = f"{sc.driver.name}.F"
        for s in a.seeds:
            t0 = time.perf_counter()
            S = run(sm, seed=s, log=lambda *_: None).summary()
            print(json.dumps({"scene": a.scene, "variant": v, "seed": s, "periods_to_peak": a.periods_to_peak,
                              "peak_N": S["peaks"][drv]["value"], "u_at_peak_mm": S["peaks"][drv]["u_at_peak_mm"],
                              "n_steps": S["n_steps"], "wall_s": time.perf_counter() - t0}), flush=True)


if __name__ == "__main__":
    main()
