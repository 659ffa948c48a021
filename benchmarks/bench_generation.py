"""Benchmark of meso-structure generation (issue: foundation and meso-structure).

For each case: wall time of placement + surface nodes + Delaunay + tessellation, peak resident memory
(each case in its own process), and — measured in the same process right after — the bare
scipy.spatial.Delaunay time on the same points; the ratio generation/Delaunay is reported.

Run:  .venv/bin/python benchmarks/bench_generation.py [--json out.json] [--cases nm,fps200,large]
Units: mm.
"""
import argparse
import json
import resource
import subprocess
import sys
import time

CASES = {
    "nm": "Nooru-Mohamed plate 200x200x50 mm, Section 6 mix",
    "fps200": "four-point-shear beam D = 200 mm (840x200x100 mm), Section 6 mix",
    "large": "200 mm cube, Fuller sizes 2-10 mm (>= 100 000 nodes)",
}


def run_case(name):
    import numpy as np
    from scipy.spatial import Delaunay
    from csl_fem.geometry.mesostructure import GenerationOptions, generate
    from csl_fem.geometry.shapes import Box, four_point_shear_beam, nooru_mohamed_plate
    from csl_fem.geometry.sieve import MixDesign
    if name == "nm":
        shape, mix = nooru_mohamed_plate(), MixDesign()
    elif name == "fps200":
        shape, mix = four_point_shear_beam(D=200.0), MixDesign()
    else:
        shape, mix = Box((200.0, 200.0, 200.0)), MixDesign(sizes=(2.0, 2.8, 4.0, 5.6, 8.0, 10.0), fractions=None)
    # warm the JIT caches on a tiny specimen so compile time is not counted
    generate(Box((30.0, 30.0, 30.0)), MixDesign(), GenerationOptions(seed=0))
    t0 = time.perf_counter()
    m = generate(shape, mix, GenerationOptions(seed=1))
    wall = time.perf_counter() - t0
    t0 = time.perf_counter()
    Delaunay(np.asarray(m.x))
    t_del = time.perf_counter() - t0
    return {"case": name, "description": CASES[name], "n_nodes": m.n_nodes, "n_particles": m.n_particles,
            "n_struts": m.n_struts, "n_tets": m.n_tets, "wall_s": wall, "bare_delaunay_s": t_del,
            "ratio_to_delaunay": wall / t_del, "timing_s": m.meta["timing_s"],
            "tessellation_timing_s": m.meta["tessellation_timing_s"],
            "volume_error_rel": (float(m.cell_volume.sum()) - m.specimen_volume) / m.specimen_volume,
            "peak_rss_MiB": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--json")
    ap.add_argument("--cases", default="nm,fps200,large")
    ap.add_argument("--one", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.one:
        print(json.dumps(run_case(a.one)))
        return
    rows = []
    for c in a.cases.split(","):
        out = subprocess.run([sys.executable, __file__, "--one", c], capture_output=True, text=True, check=True)
        row = json.loads(out.stdout.strip().splitlines()[-1])
        rows.append(row)
        print(f"{c:7s} nodes={row['n_nodes']:7d} struts={row['n_struts']:8d} wall={row['wall_s']:7.2f} s "
              f"delaunay={row['bare_delaunay_s']:6.2f} s ratio={row['ratio_to_delaunay']:.2f} "
              f"peak={row['peak_rss_MiB']:.0f} MiB vol.err={row['volume_error_rel']:.2e}", flush=True)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(rows, f, indent=2)


if __name__ == "__main__":
    main()
