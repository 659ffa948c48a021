#!/usr/bin/env python3
"""Speed–accuracy trade of the lattice zone on the shipped scenes: full lattice vs ``lattice = "auto"`` vs the
scene's hand-chosen zone (issue 14). Units: N, mm, s.

For each scene and seed: peak of the driver's force, dissipated energy at the end, strut count, strut-steps, wall
time, whether the guard tripped, the zone's boxes, and the crack pattern: the dissipated energy of every strut at
the end, binned on a grid of 2 d_a cells in the plane of the body's two largest extents; the *cracked cells* are the
fewest cells holding 80 % of the dissipated energy, their connected groups (8-neighbour, scipy.ndimage.label) the
*branches*. The table compares each variant with the full lattice: the number of branches, where the main branch
(the most energy) lies (mean over the seeds) and how far from the full lattice's, and the Jaccard index of
the cracked cells (cells cracked in both / in either, pooled over the seeds — the zone changes the meso-structure
of a seed, so the match is between patterns, not strut by strut).

Variants: ``full`` (the scene with ``[zone]`` removed), ``auto`` (``lattice = "auto"``, default options; a scene
without a zone of its own gets E = 35000 MPa, skin = 5 mm), ``auto@T`` (threshold T), ``hand`` (the scene's own
zone, or the ``*_partial.toml`` beside it). When the automatic zone is the whole body the auto run *is* the full
lattice run (same model, same seed): its record is the full one, marked ``same_as_full``, and is not run again.
Writes one JSON per run (benchmarks/results/zone_trade/; an existing one is reused, ``--need-crack`` reruns those
without a crack pattern, ``--rerun`` all, ``--no-run`` runs nothing and tables what is there), with ``--png`` each
run's crack map beside it, and a Markdown table (--table; with a second table of the notch-tip branches and the
guard's band share where the scene has notches).

    NUMBA_NUM_THREADS=1 nice -n 10 .venv/bin/python benchmarks/zone_trade.py \\
        --scenes three_point_bending l_panel nooru_mohamed_path0 --seeds 1 2 3 --smoke \\
        --table benchmarks/results/zone_trade/table_smoke.md
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time

import numpy as np

from csl_fem.io import atomic
from csl_fem.scene import Zone, load_scene, run
from csl_fem.scene.auto import AutoZoneOptions

HERE = os.path.dirname(os.path.abspath(__file__))
EXAMPLES = os.path.join(HERE, "..", "examples")
#: scene name → (scene file, hand-zone scene file or None: the scene's own [zone])
SCENES = {
    "three_point_bending": ("three_point_bending.toml", None),
    "l_panel": ("l_panel.toml", None),
    "nooru_mohamed_path0": ("paper/nooru_mohamed_path0.toml", "paper/nooru_mohamed_path0_partial.toml"),
    "nooru_mohamed_path4b": ("paper/nooru_mohamed_path4b.toml", "paper/nooru_mohamed_path4b_partial.toml"),
    "four_point_shear": ("paper/four_point_shear.toml", "paper/four_point_shear_partial.toml"),
    "four_point_shear_c04": ("paper/four_point_shear_c04.toml", "paper/four_point_shear_c04_partial.toml"),
    "four_point_shear_D200": ("paper/four_point_shear_D200.toml", "paper/four_point_shear_D200_partial.toml"),
    "four_point_shear_D200_c04": ("paper/four_point_shear_D200_c04.toml",
                                  "paper/four_point_shear_D200_c04_partial.toml"),
}
CRACK_SHARE = 0.8      # the cracked cells hold this share of the dissipated energy


def two_notch_doc():
    """The two-notch beam of tests/test_auto_zone.py (full lattice; its own mix d_0 = 8 mm and a faster control, so
    run it without --smoke): 320 × 50 × 30 mm, span 300 mm, load pad at x = 160 over a 25 mm notch, a deeper 35 mm
    notch at x = 60 — two hot spots 100 mm apart (``auto@0.45`` makes them two lattice islands)."""
    L, H, B, xs, xc = 320.0, 50.0, 30.0, 60.0, 160.0
    return {"scene": {"name": "two-notch beam"},
            "body": {"add": [{"box": {"lo": [0, 0, 0], "hi": [L, H, B]}}],
                     "cut": [{"name": "notch", "box": {"lo": [xc - 1.5, -1, -1], "hi": [xc + 1.5, 25.0, B + 1]}},
                             {"name": "notch", "box": {"lo": [xs - 1.5, -1, -1], "hi": [xs + 1.5, 35.0, B + 1]}}]},
            "mix": {"d_0": 8.0},
            "fixture": [{"name": "load", "type": "pad", "face": "y1", "along": "z", "at": xc, "width": 10.0,
                         "control": "displacement"},
                        {"name": "left", "type": "line", "face": "y0", "along": "z", "at": 10.0, "hold": "pin"},
                        {"name": "right", "type": "line", "face": "y0", "along": "z", "at": L - 10.0}],
            "control": {"peak_factor": 5.0, "periods_to_peak": 1.0, "records": 1000},
            "stop": {"drop": 0.6}}


SCENES["two_notch_beam"] = (two_notch_doc, None)


def variants(name, wanted):
    """{variant: Scene} of scene ``name`` for the variant names ``wanted`` (module docstring)."""
    path, hand = SCENES[name]
    if callable(path):
        from csl_fem.scene import scene_from_dict
        sc = scene_from_dict(path())
    else:
        sc = load_scene(os.path.join(EXAMPLES, path))
    z = sc.zone
    out = {}
    for var in wanted:
        if var == "full":
            out[var] = dataclasses.replace(sc, zone=Zone())
        elif var == "auto" or var.startswith("auto@"):
            thr = float(var.split("@")[1]) if "@" in var else AutoZoneOptions().threshold
            base = z if z.region is not None else Zone(E=35000.0, skin=5.0)
            out[var] = dataclasses.replace(sc, zone=dataclasses.replace(
                base, region=None, auto=AutoZoneOptions(threshold=thr), guard="stop"))
        elif var == "hand":
            if hand is not None and os.path.exists(os.path.join(EXAMPLES, hand)):
                out[var] = load_scene(os.path.join(EXAMPLES, hand))
            elif z.region is not None:
                out[var] = sc
        else:
            raise SystemExit(f"variant {var!r} is unknown: full, auto, auto@<threshold>, hand")
    return out


def crack_pattern(res):
    """The crack pattern of a run (module docstring): grid origin, cell size [mm], plane axes, cracked cells
    [[i, j], …], branches [{cells, W_diss [N·mm], centroid [mm]}], energy-weighted centroid [mm]."""
    from scipy import ndimage
    from csl_fem.io.results import strut_fields
    built = res.built
    w = np.maximum(strut_fields(built.model, res.S)["dissipated"], 0.0)
    lo, hi = (np.asarray(v, float) for v in res.scene.body.bounds())
    a, b = sorted(np.argsort(-(hi - lo), kind="stable")[:2])     # ties: x, y before z
    h = 2.0 * built.mix.da
    P = built.meso.contact_point
    n = np.maximum(1, np.ceil((hi - lo) / h).astype(int))
    ij = np.clip(((P[:, [a, b]] - lo[[a, b]]) / h).astype(int), 0, n[[a, b]] - 1)
    G = np.zeros((n[a], n[b]))
    np.add.at(G, (ij[:, 0], ij[:, 1]), w)
    tot = G.sum()
    out = {"plane": ["xyz"[a], "xyz"[b]], "cell_mm": h, "origin_mm": [lo[a], lo[b]], "W_diss_struts": float(tot)}
    if tot <= 0:
        return dict(out, cells=[], branches=[], centroid_mm=None)
    order = np.argsort(G.ravel())[::-1]
    k = int(np.searchsorted(np.cumsum(G.ravel()[order]), CRACK_SHARE * tot)) + 1
    mask = np.zeros(G.size, bool)
    mask[order[:k]] = True
    mask = mask.reshape(G.shape)
    lab, nb = ndimage.label(mask, structure=np.ones((3, 3)))
    br = []
    for q in range(1, nb + 1):
        cells = np.argwhere(lab == q)
        e = G[lab == q]
        c = (cells + 0.5) * h + lo[[a, b]]
        br.append({"cells": int(len(cells)), "W_diss": float(e.sum()),
                   "centroid_mm": (e[:, None] * c).sum(axis=0).__truediv__(max(e.sum(), 1e-300)).tolist()})
    br.sort(key=lambda r: -r["W_diss"])
    cen = (w[:, None] * P[:, [a, b]]).sum(axis=0) / w.sum()
    return dict(out, cells=np.argwhere(mask).tolist(), branches=br, centroid_mm=cen.tolist(),
                notch_tips=notch_branches(res.scene.body, lab, G, lo, hi, a, b, h))


def notch_tips(body):
    """[(name, tip [mm, 3], axis, from_hi)] of the body's cut boxes whose name holds "notch": the tip is the box's
    face inside the body on the axis where the box leaves the body through one face (``axis``; ``from_hi``: it is
    cut from the face at the body's upper bound), its centre on the others."""
    from csl_fem.scene.csg import Box, Difference
    lo, hi = (np.asarray(v, float) for v in body.bounds())
    out, node = [], body
    while isinstance(node, Difference):
        c = node.cut
        if isinstance(c, Box) and c.name and "notch" in c.name:
            blo, bhi = np.asarray(c.lo, float), np.asarray(c.hi, float)
            tip, ax, up = 0.5 * (blo + bhi), None, None
            for k in range(3):
                if blo[k] < lo[k] and bhi[k] < hi[k]:
                    tip[k], ax, up = bhi[k], k, False
                elif bhi[k] > hi[k] and blo[k] > lo[k]:
                    tip[k], ax, up = blo[k], k, True
            if ax is not None:
                out.append((c.name, tip, ax, up))
        node = node.base
    return out[::-1]


def notch_branches(body, lab, G, lo, hi, a, b, h):
    """For every notch tip (notch_tips): the cracked-cell group (branch) at the tip — the group with the most
    energy among the cells within one cell of the tip's — and how far it reaches: its extent [mm] along both plane
    axes (cell edges), whether it reaches the body's opposite face along the notch axis (``through``: its extent
    comes within one cell of that face) and whether the group is shared with another tip (two cracks joined into
    one group cannot then be told apart by this measure; look at the map). Units: mm."""
    out = []
    tips = notch_tips(body)
    for name, tip, x, top in tips:
        ij = np.clip(((tip[[a, b]] - lo[[a, b]]) / h).astype(int), 0, np.array(lab.shape) - 1)
        i0, i1 = max(ij[0] - 1, 0), min(ij[0] + 2, lab.shape[0])
        j0, j1 = max(ij[1] - 1, 0), min(ij[1] + 2, lab.shape[1])
        L, E = lab[i0:i1, j0:j1].ravel(), G[i0:i1, j0:j1].ravel()
        cand = {q: E[L == q].sum() for q in set(L.tolist()) if q > 0}
        rec = {"notch": name, "tip_mm": [float(tip[a]), float(tip[b])], "group": None}
        if cand:
            q = max(cand, key=cand.get)
            cells = np.argwhere(lab == q)
            ext = [[float(lo[y] + h * cells[:, j].min()), float(lo[y] + h * (cells[:, j].max() + 1))]
                   for j, y in enumerate((a, b))]
            if x not in (a, b):
                out.append(rec)
                continue
            k = (a, b).index(x)
            far = ext[k][0] if top else ext[k][1]
            through = (far <= lo[x] + h) if top else (far >= hi[x] - h)
            rec.update(group=int(q), W_diss=float(G[lab == q].sum()), extent_mm=ext,
                       axis="xyz"[x], reaches_mm=float(far), through=bool(through))
        out.append(rec)
    groups = [r["group"] for r in out if r["group"] is not None]
    for r in out:
        r["shared"] = r["group"] is not None and groups.count(r["group"]) > 1
    return out


def guard_history(res):
    """The guard's band energy over the run: its largest share of the dissipated energy (where the band energy
    exceeds the guard's floor — the run's ``guard.floor_N_mm``, ½ G_t d_a² in the runs before the floor became
    ``guard_floor``; the guard trips above ``guard_fraction`` there) and its largest value [N·mm]; None without a
    guard."""
    h = res.history
    if "guard_W_band" not in h:
        return None
    wb = np.asarray(h["guard_W_band"], float)
    wt = np.asarray(h["W_diss_N"], float) + np.asarray(h["W_diss_T"], float)
    floor = (res.info.get("guard") or {}).get("floor_N_mm", 0.5 * res.built.material.G_t * res.built.mix.da ** 2)
    ok = wb > floor
    sh = np.where(ok, wb / np.maximum(wt, 1e-300), 0.0)
    k = int(np.argmax(sh))
    return {"floor_N_mm": float(floor), "max_share": float(sh[k]), "max_share_at_record": k,
            "W_band_at_max_share": float(wb[k]), "W_diss_at_max_share": float(wt[k]),
            "W_band_max": float(wb.max()), "share_end": float(wb[-1] / max(wt[-1], 1e-300))}


def crack_png(res, path):
    """The scene layer's crack map (csl_fem.scene.output.crack_map_png: the plane of its crack_plane, the body's
    section, the lattice zone's boxes dashed, the fixtures) of the run's end state, written to ``path``."""
    from csl_fem.io.results import strut_fields
    from csl_fem.scene.output import crack_map_png
    return crack_map_png(path, res.scene, res.built, strut_fields(res.built.model, res.S)["dissipated"],
                         f"{res.scene.name} (seed {res.seed}): dissipated energy, end of run")


def one(sc, seed, smoke, out_json, png=False):
    res = run(sc, seed=seed, smoke=smoke, log=lambda *a: None)
    s = res.summary()
    drv = f"{sc.driver.name}.F"
    rec = {"scene": sc.name, "seed": seed, "smoke": smoke, "peak_N": s["peaks"][drv]["value"],
           "peak_reached": s["peaks"][drv]["peak_reached"], "W_diss_end": float(res.series("W_diss_N")[-1]
                                                                                + res.series("W_diss_T")[-1]),
           "n_struts": s["n_struts"], "strut_steps": s["strut_steps"], "wall_s": s["wall_s"],
           "lattice_volume_fraction": s["lattice_volume_fraction"], "stopped_by": s["stopped_by"],
           "guard": s.get("guard"), "auto_zone": s.get("auto_zone"), "energy_balance_error": s["energy_balance_error"],
           "crack": crack_pattern(res), "guard_history": guard_history(res)}
    if png:
        rec["crack_map_png"] = os.path.relpath(crack_png(res, out_json[:-5] + ".png"), os.path.dirname(out_json))
    atomic.write_json(out_json, rec)
    return rec


def auto_is_whole(sc, seed):
    """(True if the automatic zone of ``sc`` is the whole body, its info) — the elastic analysis only."""
    from csl_fem.scene.auto import auto_zone
    from csl_fem.scene.build import mix_of
    t0 = time.perf_counter()
    z, info = auto_zone(sc, mix_of(sc.mix), sc.zone.auto, E=sc.zone.E or 35000.0, nu=sc.zone.nu)
    return z is None, dict(info, analysis_s=time.perf_counter() - t0)


def _jaccard(a, b):
    A, B = {tuple(c) for c in a}, {tuple(c) for c in b}
    return len(A & B) / max(len(A | B), 1)


def table(recs):
    rows = ["| scene | variant | seeds | peak [N] (mean ± sd) | vs full | W_d end [N·mm] | lattice vol. fraction | "
            "struts (rel. full) | strut-steps (rel. full) | wall [s] | guard | branches (per seed) | main branch at [mm] (Δ vs full) | "
            "crack cells ∩/∪ full |", "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    by = {}
    for r in recs:
        by.setdefault((r.get("key", r["scene"]), r["variant"]), []).append(r)

    def main_at(rs):
        c = [r["crack"]["branches"][0]["centroid_mm"] for r in rs if r.get("crack") and r["crack"]["branches"]]
        return np.mean(c, axis=0) if c else None
    for (scn, var), rs in sorted(by.items()):
        p = np.array([r["peak_N"] for r in rs])
        full = by.get((scn, "full"))
        pf = np.mean([r["peak_N"] for r in full]) if full else np.nan
        sf = np.mean([r["strut_steps"] for r in full]) if full else np.nan
        nf = np.mean([r["n_struts"] for r in full]) if full else np.nan
        sd = p.std(ddof=1) if len(p) > 1 else 0.0
        br = "/".join(str(len(r["crack"]["branches"])) if r.get("crack") else "–" for r in rs)
        # pooled over the seeds with a crack pattern in both: the patterns, not the realisations
        seeds = {r["seed"] for r in rs if r.get("crack")} & {r["seed"] for r in (full or []) if r.get("crack")}
        if seeds:
            jac = _jaccard([c for r in rs if r["seed"] in seeds for c in r["crack"]["cells"]],
                           [c for r in full if r["seed"] in seeds for c in r["crack"]["cells"]])
            jac = f"{jac:.2f} (seed{'s' if len(seeds) > 1 else ''} {', '.join(map(str, sorted(seeds)))})"
        else:
            jac = "–"
        same = " (= full: auto zone is the whole body)" if all(r.get("same_as_full") for r in rs) else ""
        m, mf = main_at(rs), main_at(full or [])
        at = "–" if m is None else (f"({m[0]:.0f}, {m[1]:.0f})" + (f" ({np.hypot(*(m - mf)):.0f})" if mf is not None
                                                                     else ""))
        rows.append(f"| {scn} | {var}{same} | {len(rs)} | {p.mean():.1f} ± {sd:.1f} | {100 * (p.mean() / pf - 1):+.1f} % | "
                    f"{np.mean([r['W_diss_end'] for r in rs]):.1f} | {np.mean([r['lattice_volume_fraction'] for r in rs]):.2f} | "
                    f"{np.mean([r['n_struts'] for r in rs]) / nf:.2f} | {np.mean([r['strut_steps'] for r in rs]) / sf:.2f} | {np.mean([r['wall_s'] for r in rs]):.0f} | "
                    f"{sum(bool(r['guard'] and r['guard']['tripped']) for r in rs)}/{len(rs)} tripped{_reached(rs)} | "
                    f"{br} | {at} | {jac} |")
    return "\n".join(rows) + "\n"


def _reached(rs):
    """", k reached (guard off)" where a guard that only reports saw the crack reach the interface band."""
    off = [r for r in rs if r["guard"] and r["guard"]["mode"].startswith("off")]
    k = sum(bool(r["guard"]["crack_reached_interface"]) for r in off)
    return f", {k}/{len(off)} reached (guard off)" if off else ""


def tips_table(recs):
    """Per run: the branch at each notch tip (notch_branches), the ratio of the two tips' branch energies (two equal
    cracks ≈ 1, one dominant crack ≫ 1) and the guard's largest band share (guard_history)."""
    rows = ["| scene | variant | seed | peak [N] | notch tip → branch reaches [mm] (through?) | groups shared | "
            "W_d of the tips' branches, larger/smaller | guard band: max share of W_d (trips at) | stopped by |",
            "|---|---|---|---|---|---|---|---|---|"]
    for r in sorted(recs, key=lambda r: (r.get("key", r["scene"]), r["variant"], r["seed"])):
        tips = (r.get("crack") or {}).get("notch_tips")
        if not tips:
            continue
        pl = r["crack"]["plane"]
        t = " / ".join(f"{q['notch']} {q['axis'] if q.get('axis') else ''} {q['tip_mm'][pl.index(q['axis']) if q.get('axis') in pl else 1]:.0f} → " + (f"{q['reaches_mm']:.0f} ({'through' if q['through'] else 'arrested'})"
                                                               if q.get("reaches_mm") is not None else "none")
                       for q in tips)
        sh = "yes" if any(q.get("shared") for q in tips) else "no"
        w = sorted((q["W_diss"] for q in tips if q.get("W_diss") is not None), reverse=True)
        ratio = f"{w[0] / w[1]:.2f}" if len(w) > 1 and sh == "no" and w[1] > 0 else "–"
        g, gh = r.get("guard"), r.get("guard_history")
        gs = "–" if not gh else f"{100 * gh['max_share']:.1f} % ({100 * g['fraction']:.0f} %)"
        rows.append(f"| {r.get('key', r['scene'])} | {r['variant']} | {r['seed']} | {r['peak_N']:.0f} | {t} | {sh} | "
                    f"{ratio} | {gs} | {r['stopped_by'][:70]} |")
    return "\n".join(rows) + "\n" if len(rows) > 2 else ""


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", nargs="+", default=["three_point_bending", "l_panel"], choices=sorted(SCENES))
    ap.add_argument("--seeds", nargs="+", type=int, default=[1])
    ap.add_argument("--smoke", action="store_true")
    ap.add_argument("--variants", nargs="+", default=["full", "auto", "hand"])
    ap.add_argument("--out", default=os.path.join(HERE, "results", "zone_trade"))
    ap.add_argument("--table")
    ap.add_argument("--need-crack", action="store_true",
                    help="run again where the JSON has no crack pattern (else an existing JSON is reused as it is)")
    ap.add_argument("--rerun", action="store_true", help="run again even where a JSON exists")
    ap.add_argument("--png", action="store_true", help="also draw each run's crack map beside its JSON (.png)")
    ap.add_argument("--no-run", action="store_true",
                    help="run nothing: the table of the JSONs there are (a missing run is left out, and said so)")
    a = ap.parse_args(argv)
    recs = []
    for name in a.scenes:
        vs = variants(name, a.variants)
        for var in sorted(vs, key=lambda v: v != "full"):     # full first: an auto zone = whole body reuses it
            scv = vs[var]
            for s in a.seeds:
                path = os.path.join(a.out, f"{name}_{var}_s{s}{'_smoke' if a.smoke else ''}.json")
                r = json.load(open(path)) if os.path.exists(path) else None
                if r is None and a.no_run:
                    print(f"{name} {var} seed {s}: not run ({os.path.basename(path)} missing)", flush=True)
                    continue
                if not a.no_run and (r is None or a.rerun or (a.need_crack and "crack" not in r)):
                    whole = False
                    if var.startswith("auto"):
                        sm = scv.for_smoke() if a.smoke else scv
                        whole, info = auto_is_whole(sm, s)
                        fpath = os.path.join(a.out, f"{name}_full_s{s}{'_smoke' if a.smoke else ''}.json")
                    if whole and os.path.exists(fpath):
                        r = json.load(open(fpath))      # + the time of the elastic analysis that chose it
                        r = dict(r, same_as_full=True, auto_zone=info, wall_s=r["wall_s"] + info["analysis_s"])
                        atomic.write_json(path, r)
                    else:
                        r = one(scv, s, a.smoke, path, png=a.png)
                r["variant"] = var
                r["key"] = name
                recs.append(r)
                nb = len(r["crack"]["branches"]) if r.get("crack") else "?"
                print(f"{name} {var} seed {s}: peak {r['peak_N']:.1f} N, {r['wall_s']:.0f} s, {nb} branch(es), "
                      f"{r['stopped_by'][:60]}", flush=True)
    if a.table:
        txt = table(recs) + ("\n" + tips_table(recs) if tips_table(recs) else "")
        atomic.write_text(a.table, txt)
        print(txt)


if __name__ == "__main__":
    main()
