"""f_c: which knob (issue 11) — sensitivity of the glued-cube f_c, the dogbone f_t and E to σ_c, K_c, σ_s, μ.

Units: N, mm, s, tonne (stresses MPa). One seed, one specimen set; each knob × ``--factor`` alone (the linked
parameters otherwise fixed: ``CSLMaterial().scaled(knob=factor)`` scales only that field when it is itself a linked
one, e.g. σ_s, σ_c, K_c). The compression cube runs to 80 % of its running maximum with a generous displacement
ceiling (the same record as the calibration's runs, which stop earlier), so the whole curve is kept; from it:
``f_c_max`` (the maximum of the whole run: the definition before this study) and ``f_c_first_peak_<q>`` (the
running maximum at the first record where the load is below (1 − q) × that maximum: the first peak followed by a
drop of q). d ln p / d ln k = ln(p_k/p_0)/ln(factor).

    NUMBA_NUM_THREADS=1 nice -n 5 .venv/bin/python benchmarks/results/calibrate/f_c_knob_study.py \
        --specimens small --seed 1 --knobs sigma_s=1.3,G_s=1.69 sigma_s=0.7692307692307692 mu sigma_t sigma_c K_c \
        sigma_s --out benchmarks/results/calibrate/f_c_knob_study_small.json
    # the standard cube, each run stopped after the first peak (f_c only):
    NUMBA_NUM_THREADS=1 nice -n 5 .venv/bin/python benchmarks/results/calibrate/f_c_knob_study.py \
        --specimens standard --seed 1 --knobs sigma_s=1.3,G_s=1.69 sigma_c --soften-to 0.98 --ceiling 3 \
        --skip-dogbone --out benchmarks/results/calibrate/f_c_knob_study_standard.json
"""
import argparse
import json
import math
import time

import numpy as np

from csl_fem.calibrate import measure
from csl_fem.experiments import material_tests as mt
from csl_fem.geometry.shapes import Box
from csl_fem.lattice.material import CSLMaterial


def first_peak(y, q):
    """(first peak, index) of y ≥ 0: the running maximum at the first point below (1 − q) × it."""
    m, km = 0.0, 0
    for i, v in enumerate(y):
        if v > m:
            m, km = float(v), i
        elif m > 0 and v < (1.0 - q) * m:
            return m, km
    return m, km


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--specimens", default="small", choices=tuple(mt.SPECIMEN_SETS))
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--factor", type=float, default=1.3)
    ap.add_argument("--knobs", nargs="+", default=["sigma_c", "K_c", "sigma_s", "mu"],
                    help="a field (× --factor) or FIELD=F[,FIELD=F…] (those factors; the first one's defines "
                         "d ln k), e.g. sigma_s=1.3,G_s=1.69")
    ap.add_argument("--ceiling", type=float, default=13.0, help="× the table's compression d_max")
    ap.add_argument("--skip-dogbone", action="store_true")
    ap.add_argument("--soften-to", type=float, default=0.8,
                    help="the cube runs until the load is below this fraction of its running maximum (0.98: it "
                         "stops after the first peak, as calibrate's runs do; the whole curve needs 0.8)")
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    spec = mt.SPECIMEN_SETS[a.specimens]
    def factors(spec):
        if "=" not in spec:
            return {spec: a.factor}
        return {kv.split("=")[0]: float(kv.split("=")[1]) for kv in spec.split(",")}

    variants = [(k, factors(k)) for k in a.knobs] + [("base", {})]
    rec = {}
    for name, fac in variants:
        t0 = time.perf_counter()
        try:
            mat = CSLMaterial().scaled(**fac)
            mt.build(Box(tuple(spec["compression"]["size"])), a.seed, mat)   # the CSL law's own checks
        except ValueError as e:
            rec[name] = {"factors": fac, "refused": str(e)}
            print(name, "refused:", e, flush=True)
            continue
        cfg = mt.specimen_cfg(spec, "compression")
        cfg["d_max"] *= a.ceiling
        o, c = mt.run_compression(a.seed, cfg, mat, lateral="fixed", soften_to=a.soften_to)
        x, y = np.asarray(c["x"]), np.asarray(c["y"])
        r = {"f_c_max": o["f_c_MPa"], "strain_at_max": o["peak_strain"], "d_final_mm": o["d_final_mm"],
             "compression_wall_s": o["wall_s"], "n_steps": o["n_steps"],
             "softening_established": o["softening_established"]}
        for q in (0.02, 0.05, 0.10):
            p, k = first_peak(y, q)
            r[f"f_c_first_peak_{q:g}"] = p
            r[f"strain_first_peak_{q:g}"] = float(x[k])
        r["curve"] = {"strain": x[:: max(1, len(x) // 200)].tolist(), "stress": y[:: max(1, len(y) // 200)].tolist()}
        props = ("E",) if a.skip_dogbone else ("E", "f_t")
        m = measure(mat, props, seeds=(a.seed,), specimens=spec, f_t_test="dogbone")
        r["E"] = m["mean"]["E"]
        if "f_t" in m["mean"]:
            r["f_t"] = m["mean"]["f_t"]
        r["wall_s"] = time.perf_counter() - t0
        r["parameters"] = {k: getattr(mat, k) for k in ("sigma_t", "sigma_s", "sigma_c", "K_c", "mu", "beta", "n_c")}
        r["factors"] = fac
        rec[name] = r
        print(name, {k: v for k, v in r.items() if k not in ("curve", "parameters")}, flush=True)
    base = rec["base"]
    sens = {}
    for k in a.knobs:
        if "refused" in rec[k]:
            continue
        lf = math.log(next(iter(rec[k]["factors"].values())))
        sens[k] = {p: math.log(rec[k][p] / base[p]) / lf
                   for p in rec[k] if (p.startswith("f_c_") and not p.startswith("f_c_s")) or p in ("E", "f_t")}
        print("d ln p / d ln", k, {p: round(v, 3) for p, v in sens[k].items()}, flush=True)
    doc = {"what": "f_c knob sensitivity (issue 11)", "units": "MPa", "specimens": a.specimens, "seed": a.seed,
           "factor": a.factor, "runs": rec, "d_ln_p_d_ln_k": sens,
           "command": "benchmarks/results/calibrate/f_c_knob_study.py " + " ".join(
               f"--{k.replace('_', '-')} {' '.join(v) if isinstance(v, list) else v}" for k, v in vars(a).items()
               if v not in (False, None))}
    with open(a.out, "w") as f:
        json.dump(doc, f, indent=1)


if __name__ == "__main__":
    main()
