#!/usr/bin/env python3
"""Markdown table of the four-point-shear speed/accuracy runs (docs/speed_accuracy.md) from the JSONs next to this
file; writes table.md and, with --fig, docs/figures/fps_speed_accuracy.png.

    .venv/bin/python benchmarks/results/speed_accuracy/table.py [--fig]

Post-peak energy: W_d = W_d,N + W_d,T (lattice dissipation) at the fixed actuator displacement δ* = DELTA_STAR mm
(interpolated on the recorded curve; "—" where the run stopped before δ*), and at the end of the run (δ_end:
the stop criterion F < 0.3 F_peak after 2 δ_peak).
"""
import glob
import json
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
DELTA_STAR = 0.14          # mm (D = 100: 1.8 × the base δ_peak 78 µm, before the earliest stop)

#: (file stem, knob, setting) in table order; the base row is repeated in every knob group in the doc
ROWS = [
    ("base", "base", "partial a = D = 100 mm, d_0 4.75, Δt 0.9, 5 periods, mass ×1, ζ 0.05"),
    ("full", "lattice extent", "full lattice"),
    ("base", "lattice extent", "partial, a = 100 mm (default)"),
    ("zone50", "lattice extent", "partial, a = 50 mm"),
    ("zone30", "lattice extent", "partial, a = 30 mm"),
    ("base", "d_0", "4.75 mm (Section 6: 4.75/6.35/10)"),
    ("d0_6.35", "d_0", "6.35 mm (6.35/10)"),
    ("d0_8", "d_0", "8 mm (8/10, Fuller)"),
    ("dt0.5", "Δt factor", "0.5"),
    ("base", "Δt factor", "0.9"),
    ("dt1.0", "Δt factor", "1.0"),
    ("dt1.1", "Δt factor", "1.1"),
    ("rate10", "loading rate", "peak at 10 periods"),
    ("base", "loading rate", "5 periods"),
    ("rate2.5", "loading rate", "2.5 periods"),
    ("mass1_rate", "mass scale (fixed v)", "×1"),
    ("mass4", "mass scale (fixed v)", "×4"),
    ("mass16", "mass scale (fixed v)", "×16"),
    ("damp0", "damping ratio", "0"),
    ("base", "damping ratio", "0.05"),
    ("damp0.2", "damping ratio", "0.2"),
]


def load(stem):
    p = os.path.join(HERE, f"{stem}.json")
    if not os.path.exists(p):
        return None
    with open(p) as f:
        return json.load(f)


def w_at(r, d):
    c = r["curve"]
    x = np.maximum.accumulate(np.asarray(c["delta_mm"]))
    if x[-1] < d:
        return None
    return float(np.interp(d, x, np.asarray(c["W_d_Nmm"])))


def row(stem, knob, setting, base):
    s = load(stem)
    if s is None:
        return f"| {knob} | {setting} | (not run) |" + " |" * 13
    cmd = s.get("command", "")
    if s.get("unstable"):
        st = s["instability"].split(":")[0]
        return (f"| {knob} | {setting} | **unstable**: InstabilityError ({st}) | | | | | | | | | | | "
                f"{s['wall_s']:.0f} | `{stem}` |")
    r = s["runs"][0]
    b = base["runs"][0] if base else r
    Fp = r["peak_F_kN"]
    dF = 100 * (Fp / b["peak_F_kN"] - 1)
    w = w_at(r, DELTA_STAR)
    wb = w_at(b, DELTA_STAR)
    ws = f"{w:.0f} ({100 * (w / wb - 1):+.0f} %)" if (w is not None and wb) else "—"
    return (f"| {knob} | {setting} | {Fp:.2f} ({dF:+.1f} %) | {1e3 * r['delta_at_peak_mm']:.0f} | {ws} | "
            f"{r['W_diss_end_Nmm']:.0f} @ {1e3 * r['delta_end_mm']:.0f} | {r['energy_balance_error']:.0e} | "
            f"{100 * r['E_kin_over_W_ext_at_peak']:.2f} | {r['n_struts']} | {r['n_steps']} | {steps_to_peak(r)} | "
            f"{1e9 * r['dt_s']:.0f} | {r['n_struts'] * r['n_steps'] / 1e6:.0f} | "
            f"{r['wall_s']:.0f} ({r['timing']['explicit_s']:.0f}) | `{stem}` |")


def steps_to_peak(r):
    return int(round(r["t_peak_over_T_loading"] * r["T_loading_s"] / r["dt_s"]))


def table():
    base = load("base")
    hdr = ("| knob | setting | peak F kN (vs base) | δ_pk µm | W_d(δ* = 140 µm) N·mm (vs base) | W_d end N·mm @ δ_end µm "
           "| energy error | E_kin/W_ext at peak % | n_struts | n_steps | steps to peak | Δt ns | strut-steps ×1e6 "
           "| wall s (explicit) | JSON |\n"
           "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    return "\n".join([hdr] + [row(*x, base) for x in ROWS])


def seeds_table():
    """Seed scatter (meso-structures 1, 2, 3) of the settings that change the meso-structure."""
    out = ["| setting | seeds | peak F kN (mean ± std) | per seed | W_d(δ*) N·mm (mean ± std) | n_struts | "
           "strut-steps ×1e6 (mean) | wall s (mean) |", "|---|---|---|---|---|---|---|---|"]
    for stem, lab in (("base", "partial a = 100, d_0 4.75 (base)"), ("zone50", "partial a = 50"), ("zone30", "partial a = 30"),
                      ("d0_6.35", "d_0 6.35"), ("d0_8", "d_0 8"), ("full", "full lattice")):
        rs = [load(stem)] + [load(f"{stem}_s{k}") for k in (2, 3)]
        if stem == "full":
            v = load("validation_full_s23")
            rs = [rs[0]] + ([{"runs": [x]} for x in v["runs"]] if v else [])
        rs = [x["runs"][0] for x in rs if x is not None and not x.get("unstable")]
        if not rs:
            continue
        F = np.array([r["peak_F_kN"] for r in rs])
        W = np.array([w_at(r, DELTA_STAR) or np.nan for r in rs])
        sd = lambda a: float(np.std(a, ddof=1)) if len(a) > 1 else float("nan")
        out.append(f"| {lab} | {','.join(str(r['seed']) for r in rs)} | {F.mean():.2f} ± {sd(F):.2f} | "
                   f"{' / '.join(f'{x:.2f}' for x in F)} | {np.nanmean(W):.0f} ± {sd(W):.0f} | "
                   f"{int(np.mean([r['n_struts'] for r in rs]))} | "
                   f"{np.mean([r['n_struts'] * r['n_steps'] for r in rs]) / 1e6:.0f} | "
                   f"{np.mean([r['wall_s'] for r in rs]):.0f} |")
    return "\n".join(out)


def validation_rows():
    """Rows of docs/validation_four_point_shear.md table 5.1 (D = 100, c/D = 0.2, current law) from the runs
    full (seed 1), validation_full_s23 (seeds 2, 3), validation_partial_s1 (+ _halfrate)."""
    runs = []
    for stem, lab in (("full", "full"), ("validation_full_s23", "full"), ("validation_partial_s1", "partial"),
                      ("validation_partial_s1_halfrate", "partial (½ rate)")):
        s = load(stem)
        if s is None:
            continue
        runs += [(lab, r) for r in s["runs"]]
    out = []
    for lab, r in runs:
        tau = (r["F1_at_peak_kN"] - r["F2_at_peak_kN"]) * 1e3 / (r["geometry"]["b"] * r["geometry"]["ligament"])
        out.append(
            f"| 100 | 0.2 | {lab} | {r['seed']} | {r['peak_F_kN']:.2f} | {r['F1_at_peak_kN']:.2f} | "
            f"{r['F2_at_peak_kN']:.3f} | {r['nominal_strength_MPa']:.3f} | {tau:.2f} | {1e3 * r['delta_at_peak_mm']:.0f} | "
            f"{r['F2_over_F1_prepeak']:.4f} | {100 * r['equilibrium_error_prepeak']:.2f} | "
            f"{r['energy_balance_error']:.0e} | {100 * r['E_kin_over_W_ext_at_peak']:.2f} | "
            f"{100 * r['E_kin_max_over_W_ext']:.0f} | {r['W_diss_N_peak']:.0f}/{r['W_diss_T_peak']:.0f} | "
            f"{r['W_diss_N_end']:.0f}/{r['W_diss_T_end']:.0f} | {r['F_end_over_peak']:.2f} | {r['n_nodes']} | "
            f"{r['n_struts']} | {r['n_steps']} | {1e9 * r['dt_s']:.0f} | {r['t_peak_over_T_loading']:.1f} | "
            f"{r['wall_s']:.0f} ({r['timing']['explicit_s']:.0f}) |")
    return "\n".join(out)


def figure(path):
    from csl_fem.io.plots import _plt
    plt = _plt()
    groups = {}
    for stem, knob, setting in ROWS[1:]:
        groups.setdefault(knob, []).append((stem, setting))
    fig, axes = plt.subplots(2, 3, figsize=(13, 7.5))
    for ax, (knob, items) in zip(axes.ravel(), groups.items()):
        for stem, setting in items:
            s = load(stem)
            if s is None or s.get("unstable"):
                continue
            c = s["runs"][0]["curve"]
            ax.plot(1e3 * np.asarray(c["delta_mm"]), c["F_kN"], label=setting, lw=1)
        ax.set_title(knob, fontsize=9)
        ax.set_xlabel("δ (actuator) [µm]")
        ax.set_ylabel("F [kN]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle("four-point shear D = 100 mm, c/D = 0.2, seed 1: one knob at a time", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    t = table() + "\n\n" + seeds_table()
    with open(os.path.join(HERE, "table.md"), "w") as f:
        f.write(t + "\n")
    print(t)
    if "--validation" in sys.argv:
        print(validation_rows())
    if "--fig" in sys.argv:
        figure(os.path.join(HERE, "..", "..", "..", "docs", "figures", "fps_speed_accuracy.png"))
