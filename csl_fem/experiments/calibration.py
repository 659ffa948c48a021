"""Calibration problems of the CSL model (Cusatis, Bažant & Cedolin 2005, Section 6 and Table 1).

Units: N, mm, s, tonne (stress MPa, energy N·mm; G_F is reported in N/m = 1e-3 N/mm).

Four tests with the Section 6 parameters (``CSLMaterial()`` defaults) and the Section 6 mix:

elastic      E and ν of a 100 mm cube in uniaxial compression at a strain of 1e-6 (far inside the elastic
             range), frictionless platens, damped dynamic relaxation to the static state. E is measured
             (a) on the interior (least-squares affine fit of the displacements of the nodes ≥ 0.2 L from every
             face: the number used in the table), (b) from two interior node layers, (c) from the platen
             displacement (includes the compliant surface layer of zero-radius nodes), and compared with
             (d) the affine (Voigt) estimate of the lattice.
compression  100 mm cube between rigid platens (rotation locked) under displacement control;
             f_c = peak force / 100². Glued (lateral = fixed, the steel platens of the experiment, no
             anti-friction layer) and frictionless (lateral = free); or Coulomb friction
             (``--lateral friction --mu μ``, node-by-node stick/slip).
tension      prism 100 × 100 × 200 mm (length 200 mm along z), glued platens with locked rotation;
             f_t = peak force / 100².
fracture     notched cylinder Ø100 × 200 mm, circumferential notch 10 mm deep × 3 mm wide at mid-height
             (the paper does not give the notch; geometry defaults), glued platens, locked rotation, direct
             tension; G_F = ∫F dδ (to the point where the force stays below 2 % of the peak) / π(R − a)².

The tests themselves are library functions (csl_fem.experiments.material_tests; this script is their command
line); --mix KEY=VALUE … (the scene [mix] keys) changes the mix, --soften-to F runs each failure test until the
load has dropped to F × its peak (the final displacement grows until it has; reported per seed).

Each test: --smoke (tiny specimen, seconds), --seed N / --seeds 1 2 3, --json PATH, --out DIR (history CSV
and load–displacement PNG per seed and a combined PNG), --mass-scale, --rate (platen speed, mm/s),
--rate-check (rerun the first seed at half the rate and report the change of the peak).

Quasi-static loading: the explicit solver integrates the dynamics; the loading time to the peak is kept at
many wave transit times L/√(E/ρ) (printed as ``transits_to_peak``), E_kin/W_int at the peak is reported, and
--rate-check shows the peak does not depend on the rate. Mass scaling (--mass-scale s) multiplies the density:
Δt grows as √s but so does the transit time, so at the same number of transits to the peak the cost is the
same — it is equivalent to a higher loading rate (rate × √s) and is kept at 1 by default.

Run from the repository root, e.g.::

    .venv/bin/python problems/calibration.py --test compression --seeds 1 2 3 --lateral both \\
        --json benchmarks/results/calibration_compression.json --out out/calibration/compression
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

from csl_fem.experiments import common as su
from csl_fem.experiments import lattice_mpi as lm
from csl_fem.lattice.material import CSLMaterial

TESTS = ("elastic", "compression", "tension", "fracture")

#: Table 1 of the paper: lattice simulation and experiment (Ballatore et al.).
PAPER = {
    "elastic": {"key": "E_GPa", "lattice": 35.81, "experiment": 36.53, "unit": "GPa"},
    "compression": {"key": "f_c_MPa", "lattice": 48.23, "experiment": 51.73, "unit": "MPa"},
    "tension": {"key": "f_t_MPa", "lattice": 2.10, "experiment": 2.18, "unit": "MPa"},
    "fracture": {"key": "G_F_N_per_m", "lattice": 91.5, "experiment": 93.0, "unit": "N/m"},
}

# The specimens and loading programmes (FULL, SMOKE) and the four tests live in the library
# (csl_fem.experiments.material_tests); this script is the command line over them.
from csl_fem.experiments.material_tests import (FULL, HIST_KEYS, RUNNERS, SMOKE,  # noqa: E402,F401
                                                run_compression, run_elastic, run_fracture, run_tension,
                                                velocity_programme)


# =================================================================================================
# driver
# =================================================================================================
def make_material(strength_function=None, overrides=(), material_file=None):
    """CSLMaterial with ``--material key=value`` overrides: unknown keys refused (closest name suggested), values
    parsed as numbers (csl_fem.validate); the material's own checks then apply. ``material_file``: start from the
    ``[parameters]`` of a material file (``csl-fem calibrate --out``), the overrides on top."""
    import dataclasses
    from csl_fem.validate import InputError, check_keys, number
    kw = {}
    if material_file:
        from csl_fem.calibrate import read_material_file
        base = read_material_file(material_file)
        kw = {f.name: getattr(base, f.name) for f in dataclasses.fields(base)}
    if strength_function:
        kw["strength_function"] = strength_function
    fields = {f.name: f for f in dataclasses.fields(CSLMaterial)}
    for item in overrides or ():
        k, _, v = item.partition("=")
        if not _:
            raise InputError(f"--material expects key=value, got {item!r}")
        k = k.strip()
        check_keys([k], fields, "--material")
        kw[k] = v.strip() if k in ("strength_function", "slope_plane") else number(f"--material {k}", v.strip())
    try:
        return CSLMaterial(**kw)
    except TypeError as e:
        raise InputError(f"--material: {e}") from None


def _variants(test, lateral):
    if test == "compression":
        return ["fixed", "free"] if lateral == "both" else [lateral]
    return [None]


def _plot(path, curves, title, test):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    ax2 = None
    if test in ("elastic", "fracture"):
        fig, (ax, ax2) = plt.subplots(1, 2, figsize=(10.5, 4.4), dpi=110)
    else:
        fig, ax = plt.subplots(figsize=(6.4, 4.4), dpi=110)
    if test == "elastic":
        for lab, cv in curves:
            zc, un, slope, Lz = cv["profile"]
            line, = ax2.plot(zc, un, "o-", ms=3, lw=1, label=lab)
            # affine fit of the interior nodes, drawn through the mid-height value
            zm = 0.5 * Lz
            um = np.interp(zm, zc[np.isfinite(un)], un[np.isfinite(un)])
            ax2.plot([0, Lz], [um + slope * (0 - zm) / Lz, um + slope * (Lz - zm) / Lz], "--",
                     color=line.get_color(), lw=0.8)
        ax2.set_xlabel("z [mm]")
        ax2.set_ylabel("mean u_z / (platen strain × L) [-]")
        ax2.set_title("displacement profile (dashed: interior affine fit)", fontsize=10)
    x_right = 0.0
    for lab, cv in curves:
        if test == "elastic":
            e_pl, e_in, sig = cv["final"]
            ax.plot([0, e_in], [0, sig], ":", color="0.4", lw=1)
            ax.plot([e_in], [sig], "s", color="0.4", ms=4,
                    label="interior strain (affine fit)" if lab == curves[0][0] else None)
        ls = "--" if "half rate" in lab else "-"
        line, = ax.plot(cv["x"][1:], cv["y"][1:], ls, lw=1.3, label=lab)
        if "peak" in cv:
            ax.plot(*cv["peak"], "o", color=line.get_color(), ms=4)
        if test == "fracture":
            m = cv["x"] <= cv["d_end"]
            ax.fill_between(cv["x"][m], 0, cv["y"][m], color=line.get_color(), alpha=0.06)
            x_right = max(x_right, cv["d_end"])
            yp = cv["peak"][1]
            ax2.semilogy(cv["x"][1:], np.maximum(np.abs(cv["y"][1:]) / yp, 1e-4), ls, lw=1.1,
                         color=line.get_color(), label=lab)
            ax2.axvline(cv["d_end"], color=line.get_color(), lw=0.6, ls=":")
    if test == "fracture":
        ax.set_xlim(0, min(1.6 * x_right, curves[0][1]["x"][-1]))
        frac = curves[0][1].get("drop", 0.02)
        ax2.axhline(frac, color="k", lw=0.8, ls=":")
        ax2.set_ylim(1e-3, 1.5)
        ax2.set_xlabel(curves[0][1]["xlabel"])
        ax2.set_ylabel("|F| / F_peak [-]")
        ax2.set_title(f"tail; dotted: {100 * frac:g} % of the peak and the end of the G_F integral", fontsize=9)
    else:
        ax.set_xlim(left=0)
    ax.set_xlabel(curves[0][1]["xlabel"])
    ax.set_ylabel(curves[0][1]["ylabel"])
    ax.set_title(title, fontsize=10)
    for a in (ax, ax2):
        if a is not None:
            a.grid(alpha=0.3)
            a.legend(fontsize=8)
    fig.tight_layout()
    from csl_fem.io.atomic import atomic_path
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)


def _read_csv(path):
    import csv
    with open(path) as f:
        rows = list(csv.reader(f))
    return {k: np.array([float(r[i]) for r in rows[1:]]) for i, k in enumerate(rows[0])}


def replot(json_path, out, figures=None, tag=None):
    """Redraw the combined PNG of a finished run from its JSON summary and the history CSVs in ``out``
    (compression, tension, fracture; the elastic figure needs the final displacement field: rerun it)."""
    js = __import__("json").load(open(json_path))
    test, cfg = js["test"], js["specimen"]
    if test == "elastic":
        raise SystemExit("--replot: the elastic figure needs the final displacements; rerun the test (30 s)")
    runs = [(r, False) for r in js["per_seed"]]
    if js.get("rate_check"):
        base = {(r["seed"], r.get("lateral")): r for r in js["per_seed"]}
        for rc in js["rate_check"]["runs"]:
            runs.append((base[(js["rate_check"]["seed"], rc["lateral"])], True))
    curves = []
    for r, half in runs:
        var = r.get("lateral") if test == "compression" else None
        name = f"{test}_seed{r['seed']}" + (f"_{var}" if var else "") + ("_halfrate" if half else "")
        h = _read_csv(os.path.join(out, name + ".csv"))
        delta, F = su.platen_curve(h)
        lab = f"seed {r['seed']}" + (f", lateral={var}" if var else "") + (", half rate" if half else "")
        if test == "compression":
            Lz, A = cfg["size"][2], cfg["size"][0] * cfg["size"][1]
            k, Fp, dp = su.peak(delta, F, sign=-1.0)
            cv = {"x": -delta / Lz, "y": -F / A, "xlabel": "platen strain δ/L [-]", "ylabel": "σ = F/A [MPa]",
                  "peak": (dp / Lz, Fp / A)}
        else:
            k, Fp, dp = su.peak(delta, F)
            cv = {"x": delta, "y": F / 1e3, "xlabel": "platen displacement δ [mm]", "ylabel": "F [kN]",
                  "peak": (dp, Fp / 1e3)}
            if test == "fracture":
                _, d_end, _, _ = su.work_until_drop(delta, F, frac=r.get("drop_fraction", 0.02))
                cv["d_end"], cv["drop"] = d_end, r.get("drop_fraction", 0.02)
        curves.append((lab, cv))
    n = len(js["seeds"])
    title = (f"{test}{' (smoke)' if js['smoke'] else ''}: " +
             ", ".join(f"{k} = {v:.3g}" + (f" ± {js['std'][k]:.2g}" if n > 1 else "")
                       for k, v in js["mean"].items() if k in (js["key"], "f_c_frictionless_MPa")) +
             f" ({n} seed{'s' if n > 1 else ''})")
    tag = tag or js.get("tag")
    for d in (out, figures):
        if d:
            _plot(os.path.join(d, f"calibration_{test}{'_smoke' if js['smoke'] else ''}{'_' + tag if tag else ''}.png"),
                  curves, title + (f" [{tag}]" if tag else ""), test)


def run(test, seeds=(1,), smoke=False, mass_scale=1.0, rate=None, lateral="both", mu=None, rate_check=False,
        strength_function=None, material_overrides=(), no_confinement=False, out=None, figures=None,
        json_path=None, argv=None, verbose=True, tag=None, mix=None, soften_to=None, material_file=None,
        lattice_mpi="distributed", **cfg_overrides):
    """Run one calibration test on the given seeds; returns the summary dict (also written to json_path).
    ``mix``: a MixDesign (default Section 6); ``soften_to``: run until the load has dropped to this fraction of
    its peak (csl_fem.experiments.material_tests; default: the fixed programme of FULL/SMOKE). ``lattice_mpi``:
    the lattice solver under ``mpirun -n P > 1`` ("distributed", default, or "replicated";
    csl_fem.experiments.lattice_mpi), ignored serially."""
    from csl_fem.validate import prepare_output_file
    if test not in TESTS:
        raise ValueError(f"test = {test!r} is unknown: use one of {TESTS}")
    t0 = time.perf_counter()
    material = make_material(strength_function, material_overrides, material_file)
    cfg = dict((SMOKE if smoke else FULL)[test])
    cfg.update({k: v for k, v in cfg_overrides.items() if v is not None})
    check_options(test, cfg, seeds, mass_scale, rate)
    lm.check_lattice_mpi(lattice_mpi, "lattice_mpi")
    # output paths created and test-written before anything is computed
    if json_path:
        json_path = prepare_output_file(json_path, name="--json")
    for d in (out, figures):
        if d:
            prepare_output_file(os.path.join(d, _png_name(test, smoke, tag)), name="--out" if d == out else "--figures")
    runner = RUNNERS[test]
    per_seed, curves = [], []
    variants = _variants(test, lateral)
    for s in seeds:
        for var in variants:
            label = f"seed {s}" + (f", lateral={var}" if var else "")
            name = f"{test}_seed{s}" + (f"_{var}" if var else "")
            o, cv = runner(int(s), cfg, material, mass_scale=mass_scale, rate=rate, lateral=var or "fixed",
                           confinement=not no_confinement, mu=mu,
                           solver_dir=os.path.join(out, "runs", name) if out else None, mix=mix, soften_to=soften_to,
                           lattice_mpi=lattice_mpi)
            per_seed.append(o)
            curves.append((label, cv))
            if verbose:
                key = PAPER[test]["key"]
                print(f"[{test}] {label}: {key} = {o[key]:.4g}, steps = {o['n_steps']}, struts = {o['n_struts']}, "
                      f"wall = {o['wall_s']:.1f} s, energy error = {o['energy_balance_error']:.2e}", flush=True)
            if out:
                su.write_history_csv(os.path.join(out, name + ".csv"), cv["hist"], HIST_KEYS)
    rate_info = None
    if rate_check and test != "elastic":
        v = float(rate if rate is not None else cfg["rate"])
        rate_info = {"rate_mm_per_s": v, "rate_half_mm_per_s": v / 2, "seed": int(seeds[0]), "runs": []}
        for var in variants:
            name = f"{test}_seed{seeds[0]}" + (f"_{var}" if var else "") + "_halfrate"
            o2, cv2 = runner(int(seeds[0]), cfg, material, mass_scale=mass_scale, rate=v / 2,
                             lateral=var or "fixed", confinement=not no_confinement, mu=mu,
                             solver_dir=os.path.join(out, "runs", name) if out else None, mix=mix,
                             soften_to=soften_to, lattice_mpi=lattice_mpi)
            key = PAPER[test]["key"]
            o1 = next(p for p in per_seed if p["seed"] == int(seeds[0]) and p.get("lateral") == o2.get("lateral"))
            ch = (o2[key] - o1[key]) / o1[key] * 100
            rate_info["runs"].append({"lateral": var, key: o1[key], key + "_half_rate": o2[key],
                                      "change_pct": ch, "wall_s_half_rate": o2["wall_s"],
                                      "n_steps_half_rate": o2["n_steps"],
                                      "Ek_over_Wint_at_peak_half_rate": o2.get("Ek_over_Wint_at_peak")})
            curves.append((f"seed {seeds[0]}" + (f", lateral={var}" if var else "") + ", half rate", cv2))
            if out:
                su.write_history_csv(os.path.join(out, name + ".csv"), cv2["hist"], HIST_KEYS)
            if verbose:
                print(f"[{test}] rate check{f' ({var})' if var else ''}: {key} {o1[key]:.4g} -> {o2[key]:.4g} at half rate "
                      f"({ch:+.2f} %)", flush=True)

    summary = summarise(test, per_seed, variants, cfg, material, smoke, mass_scale, rate, seeds)
    if test != "elastic":   # no peak without softening (issue 13): flag runs that stopped before the load dropped
        summary["peak_drop_fraction"] = su.PEAK_DROP
        summary["peak_reached"] = bool(all(r["peak_reached"] for r in per_seed))
        summary["peak_not_reached"] = [{"seed": r["seed"], "lateral": r.get("lateral"),
                                        "F_end_over_peak": r["F_end_over_peak"]}
                                       for r in per_seed if not r["peak_reached"]]
    summary["rate_check"] = rate_info
    summary["wall_s"] = time.perf_counter() - t0
    summary["command"] = su.command_line(argv) if argv is not None else None
    summary["no_confinement"] = bool(no_confinement)
    summary["tag"] = tag
    if mix is not None:
        from csl_fem.calibrate import mix_table
        summary["mix"] = mix_table(mix)
    if soften_to is not None:
        summary["soften_to"] = soften_to
    summary["environment"] = su.environment()
    # issue 12: the mpi block under mpirun (collective; {} serial): the distributed solver's own, or the replicated one
    summary.update(lm.mpi_block(per_seed[0]["n_nodes"], per_seed[0]["n_struts"]))
    title = (f"{test}{' (smoke)' if smoke else ''}: " +
             ", ".join(f"{k} = {v:.3g}" + (f" ± {summary['std'][k]:.2g}" if len(seeds) > 1 else "")
                       for k, v in summary["mean"].items()
                       if k in (PAPER[test]["key"], "f_c_frictionless_MPa", "nu")) +
             f" ({len(seeds)} seed{'s' if len(seeds) > 1 else ''})")
    for d in (out, figures):
        if d:
            _plot(os.path.join(d, _png_name(test, smoke, tag)), curves, title + (f" [{tag}]" if tag else ""), test)
    if json_path:
        su.write_json(json_path, summary)
    return summary


def _png_name(test, smoke, tag):
    return f"calibration_{test}{'_smoke' if smoke else ''}{'_' + tag if tag else ''}.png"


def check_options(test, cfg, seeds, mass_scale, rate):
    """The loading options checked before anything is computed (issue 13): zero or negative values are refused,
    never replaced by the defaults. Raises csl_fem.validate.InputError naming the option."""
    from csl_fem.validate import InputError, number, positive
    for s in seeds:
        number("--seeds" if len(seeds) > 1 else "--seed", s, lo=0, integer=True)
    positive("--mass-scale", mass_scale)
    if rate is not None:
        positive("--rate", rate, "mm/s")
    for k, flag, unit in (("d_max", "--d-max", "mm"), ("tail_factor", "--tail-factor", ""),
                          ("d_slow", "--d-slow", "mm")):
        if k in cfg:
            positive(flag, cfg[k], unit)
    if "size" in cfg:
        positive("--length" if test == "tension" else "size", cfg["size"][2], "mm")
    if test == "fracture" and cfg["d_slow"] >= cfg["d_max"]:
        raise InputError(f"--d-slow = {cfg['d_slow']:g} mm is invalid: it must be below --d-max = {cfg['d_max']:g} mm")


def summarise(test, per_seed, variants, cfg, material, smoke, mass_scale, rate, seeds):
    key = PAPER[test]["key"]
    mean, std = {}, {}

    def add(name, rows, field):
        m, s = su.stats([r.get(field) for r in rows])
        if m is not None:
            mean[name], std[name] = m, s

    if test == "compression":
        glued = [r for r in per_seed if r["lateral"] == "fixed"]
        free = [r for r in per_seed if r["lateral"] == "free"]
        fric = [r for r in per_seed if r["lateral"] == "friction"]
        if fric:
            add("f_c_friction_MPa", fric, "f_c_MPa")
            add("peak_strain_friction", fric, "peak_strain")
            if not glued:
                mean["f_c_MPa"], std["f_c_MPa"] = mean["f_c_friction_MPa"], std["f_c_friction_MPa"]
        if glued:
            add("f_c_MPa", glued, "f_c_MPa")
            add("peak_strain", glued, "peak_strain")
        if free:
            add("f_c_frictionless_MPa", free, "f_c_MPa")
            add("peak_strain_frictionless", free, "peak_strain")
            if not glued and not fric:
                mean["f_c_MPa"], std["f_c_MPa"] = mean["f_c_frictionless_MPa"], std["f_c_frictionless_MPa"]
    else:
        add(key, per_seed, key)
    extra = {"elastic": ("nu", "E_platen_GPa", "E_layers_GPa", "E_affine_GPa", "nu_affine"),
             "tension": ("E_platen_initial_GPa", "peak_disp_mm"),
             "fracture": ("G_F_dissipated_N_per_m", "G_F_whole_record_N_per_m", "peak_force_N", "f_t_net_MPa"),
             "compression": ()}[test]
    for f in extra:
        add(f, per_seed, f)
    p = PAPER[test]
    dev = None
    if key in mean:
        dev = {"vs_lattice_pct": (mean[key] - p["lattice"]) / p["lattice"] * 100,
               "vs_experiment_pct": (mean[key] - p["experiment"]) / p["experiment"] * 100}
    return {
        "test": test, "smoke": bool(smoke), "seeds": [int(s) for s in seeds], "variants": variants,
        "key": key, "mean": mean, "std": std, "paper": p, "deviation": dev,
        "within_10pct_of_lattice": None if dev is None else bool(abs(dev["vs_lattice_pct"]) <= 10.0),
        key: mean.get(key), key + "_std": std.get(key),
        "per_seed": per_seed,
        "n_steps": int(sum(r["n_steps"] for r in per_seed)),
        "n_struts": [int(r["n_struts"]) for r in per_seed],
        "energy_balance_error": float(max(r["energy_balance_error"] for r in per_seed)),
        "wall_s_runs": float(sum(r["wall_s"] for r in per_seed)),
        "specimen": cfg, "mass_scale": mass_scale, "rate_mm_per_s": rate if rate else cfg.get("rate"),
        "material": {k: getattr(material, k) for k in material.__dataclass_fields__},
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--test", required=True, choices=TESTS)
    ap.add_argument("--smoke", action="store_true", help="tiny specimen, seconds (CI)")
    ap.add_argument("--seed", type=int, default=1, help="meso-structure seed (default 1)")
    ap.add_argument("--seeds", type=int, nargs="+", help="several seeds (the paper uses three); overrides --seed")
    ap.add_argument("--json", help="write the summary JSON here")
    ap.add_argument("--out", help="directory for history CSVs and load-displacement PNGs")
    ap.add_argument("--figures", help="also write the combined PNG here (e.g. docs/figures)")
    ap.add_argument("--mass-scale", type=float, default=1.0, help="density multiplier (default 1)")
    ap.add_argument("--rate", type=float, help="platen speed, mm/s (default per test; see FULL/SMOKE)")
    ap.add_argument("--rate-check", action="store_true", help="rerun the first seed at half the rate")
    ap.add_argument("--lateral", choices=("fixed", "free", "both", "friction"), default="both",
                    help="compression platens: glued (fixed), frictionless (free), both (default), or Coulomb "
                         "friction with --mu")
    ap.add_argument("--mu", type=float, default=None,
                    help="friction coefficient of --lateral friction (≥ 0)")
    ap.add_argument("--strength-function", choices=("hyperbola_cap", "ldpm_parabola"),
                    help="CSLMaterial.strength_function (default: the material's default)")
    ap.add_argument("--material", nargs="*", default=(), metavar="KEY=VALUE",
                    help="CSLMaterial overrides, e.g. sigma_t=2.0 (note: derived values are not re-derived)")
    ap.add_argument("--no-confinement", action="store_true", help="build the model with use_confinement=False")
    ap.add_argument("--d-max", type=float, help="final platen displacement, mm (default per test)")
    ap.add_argument("--tag", help="suffix of the PNG names (alternative material runs)")
    ap.add_argument("--replot", action="store_true",
                    help="only redraw the PNG from --json and the CSVs in --out of a finished run")
    ap.add_argument("--tail-factor", type=float,
                    help="fracture: platen speed after d_slow, as a multiple of --rate (default 4)")
    ap.add_argument("--d-slow", type=float, help="fracture: displacement loaded at --rate before speeding up, mm")
    ap.add_argument("--length", type=float, help="tension: prism length along the load, mm (default 200)")
    ap.add_argument("--overwrite", action="store_true", help="empty a non-empty --out first")
    ap.add_argument("--mix", nargs="+", metavar="KEY=VALUE",
                    help="the mix (scene [mix] keys, e.g. d_a=8 d_0=4.75); default: Section 6")
    ap.add_argument("--material-file", dest="material_file",
                    help="start from the [parameters] of a material file (csl-fem calibrate --out); --material on top")
    ap.add_argument("--soften-to", type=float, dest="soften_to",
                    help="run until the load has dropped to this fraction of its peak (0-1), growing --d-max")
    lm.add_argument(ap)
    a = ap.parse_args(argv)
    if a.replot:
        if not (a.json and a.out):
            raise SystemExit("--replot needs --json and --out of the finished run")
        return replot(a.json, a.out, a.figures, a.tag)
    argv = sys.argv[1:] if argv is None else argv
    seeds = a.seeds or [a.seed]
    over = {"d_max": a.d_max, "tail_factor": a.tail_factor, "d_slow": a.d_slow}
    if a.length is not None:
        if a.test != "tension":
            raise SystemExit("--length applies to --test tension only")
        cfg = (SMOKE if a.smoke else FULL)["tension"]
        over["size"] = (cfg["size"][0], cfg["size"][1], a.length)
    # under mpirun each rank integrates its part of the lattice (--lattice-mpi distributed, the default) or the
    # whole of it (replicated; csl_fem.experiments.lattice_mpi); only rank 0 writes and prints
    from csl_fem.parallel import is_root, root_only
    if a.lateral == "friction" and a.test != "compression":
        raise SystemExit(f"--lateral friction applies to --test compression only (the other tests use glued platens); "
                         f"got --test {a.test}")
    if (a.lateral == "friction") != (a.mu is not None):
        raise SystemExit(f"--mu {a.mu!r} and --lateral {a.lateral}: --lateral friction needs --mu (≥ 0), and --mu "
                         "applies to --lateral friction only")
    if a.mu is not None and not (np.isfinite(a.mu) and a.mu >= 0):
        raise SystemExit(f"--mu {a.mu!r} is invalid: the friction coefficient must be ≥ 0")
    from csl_fem.io.manifest import RunManifest
    from csl_fem.validate import InputError, on_root, prepare_output_dir
    try:   # every option and the output paths checked before anything is computed
        make_material(a.strength_function, a.material, a.material_file)
        from csl_fem.calibrate_cli import parse_mix
        mix = parse_mix(a.mix)
        if a.soften_to is not None:
            from csl_fem.validate import number
            number("--soften-to", a.soften_to, lo=0.0, hi=1.0, lo_open=True, hi_open=True)
        cfg = dict((SMOKE if a.smoke else FULL)[a.test])
        cfg.update({k: v for k, v in over.items() if v is not None})
        check_options(a.test, cfg, seeds, a.mass_scale, a.rate)
        lm.check_lattice_mpi(a.lattice_mpi)
        out = on_root(prepare_output_dir, a.out, overwrite=a.overwrite, name="--out") if a.out else None
    except InputError as e:
        raise SystemExit(f"calibration.py: error: {e}") from None
    params = {k: v for k, v in vars(a).items() if k not in ("replot",)}
    params["seeds"] = seeds
    with RunManifest(root_only(out), params, kind=f"calibration-{a.test}") as man:
        try:
            s = run(a.test, seeds=seeds, smoke=a.smoke, mass_scale=a.mass_scale, rate=a.rate, lateral=a.lateral,
                    mu=a.mu, rate_check=a.rate_check, strength_function=a.strength_function,
                    material_overrides=a.material, no_confinement=a.no_confinement, out=root_only(out),
                    figures=root_only(a.figures), json_path=root_only(a.json), argv=argv, tag=a.tag,
                    verbose=is_root(), mix=mix, soften_to=a.soften_to, material_file=a.material_file,
                    lattice_mpi=a.lattice_mpi, **over)
        except InputError as e:
            raise SystemExit(f"calibration.py: error: {e}") from None
        man.update(**{s["key"]: s["mean"].get(s["key"]), "peak_reached": s.get("peak_reached"), "json": a.json})
    key = s["key"]
    if is_root() and s["mean"].get(key) is not None:
        p = s["paper"]
        print(f"[{a.test}] {key}: {s['mean'][key]:.4g} ± {s['std'][key]:.2g} {p['unit']} over {len(seeds)} seed(s); "
              f"paper lattice {p['lattice']}, experiment {p['experiment']} "
              f"({s['deviation']['vs_lattice_pct']:+.1f} % / {s['deviation']['vs_experiment_pct']:+.1f} %); "
              f"wall {s['wall_s']:.1f} s")
        if s.get("peak_reached") is False:
            print(f"[{a.test}] WARNING: no peak: the load had not dropped by {100 * su.PEAK_DROP:g} % after its "
                  f"maximum when the run stopped ({s['peak_not_reached']}): {key} is a lower bound, not the "
                  "strength; load further (--d-max)", flush=True)
    return s


if __name__ == "__main__":
    from csl_fem.validate import guarded_main
    sys.exit(guarded_main(lambda av: main(av) and 0, prog="calibration.py"))
