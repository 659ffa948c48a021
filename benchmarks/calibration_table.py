"""Print the calibration table of docs/validation.md (paper Table 1 beside ours) from the JSON summaries written by
``problems/calibration.py --json``. Units: GPa, MPa, N/m as in Table 1.

Run:  .venv/bin/python benchmarks/calibration_table.py [--dir benchmarks/results] [--label default]
"""
from __future__ import annotations

import argparse
import json
import os

ROWS = (("elastic", "E_GPa", "E [GPa]", 2), ("compression", "f_c_MPa", "f_c [MPa] (glued platens)", 2),
        ("tension", "f_t_MPa", "f_t [MPa]", 3), ("fracture", "G_F_N_per_m", "G_F [N/m]", 1))


def table(d, label):
    lines = ["| quantity | paper lattice | experiment | ours, " + label + " (3 seeds, mean ± sd) | per seed | vs lattice "
             "| within 10 % | steps (all seeds) | wall s (all runs) |", "|---|---|---|---|---|---|---|---|---|"]
    for test, key, name, nd in ROWS:
        p = os.path.join(d, f"calibration_{test}.json")
        if not os.path.exists(p):
            lines.append(f"| {name} | | | (not run) | | | | | |")
            continue
        j = json.load(open(p))
        per = [r[key] for r in j["per_seed"] if r.get("lateral") in (None, "fixed")]
        f = f"{{:.{nd}f}}"
        lines.append(
            f"| {name} | {j['paper']['lattice']} | {j['paper']['experiment']} | {f.format(j['mean'][key])} ± "
            f"{f.format(j['std'][key])} | {', '.join(f.format(v) for v in per)} | "
            f"{j['deviation']['vs_lattice_pct']:+.1f} % | {'yes' if j['within_10pct_of_lattice'] else '**no**'} | "
            f"{j['n_steps']} | {j['wall_s']:.0f} |")
    return "\n".join(lines)


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--dir", default="benchmarks/results")
    ap.add_argument("--label", default="default law")
    a = ap.parse_args()
    print(table(a.dir, a.label))
