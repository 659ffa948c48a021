"""Figures of the Nooru-Mohamed runs (docs/validation_nooru_mohamed.md) from the histories that
problems/nooru_mohamed.py writes under --out (path_<p>_seed<s>/history.npz, crack.png). Units: N, mm (plots kN, µm).

    python problems/_nm_figures.py --out out/nm3 --seed 1 --figs docs/figures
    python problems/_nm_figures.py --frames out/nm/path_shear_seed1 out/nm2/path_shear_seed1 ... --labels ...
    python problems/_nm_figures.py --summary benchmarks/results/nm_seed{1,2,3}.json

Installed module ``csl_fem.experiments.nm_figures``
(``python -m csl_fem.experiments.nm_figures`` runs the same); ``problems/_nm_figures.py`` is its thin
command-line wrapper.
"""
from __future__ import annotations

import argparse
import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.image as mpimg  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from csl_fem.io import plots  # noqa: E402
from csl_fem.io.atomic import atomic_open  # noqa: E402


def _savefig(fig, path, **kw):
    """``fig.savefig`` through a temporary name (csl_fem.io.atomic): a PNG is complete or absent."""
    from csl_fem.io.atomic import atomic_path
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=os.path.splitext(str(path))[1].lstrip(".") or "png", **kw)

PAPER_PEAK = {"0": 17.40, "shear": 32.80}


def _h(out, p, seed):
    f = os.path.join(out, f"path_{p}_seed{seed}", "history.npz")
    return dict(np.load(f)) if os.path.exists(f) else None


def tension_fig(out, seed, path, paths=("0", "4a", "4b", "4c")):
    """Fig. 13b: F_T vs δ_T for path 0 and paths 4."""
    series = []
    for p in paths:
        h = _h(out, p, seed)
        if h is None:
            continue
        m = h["time"] >= (0.4 * 6e-3 if p.startswith("4") else 0.0)   # tension phase of paths 4
        series.append((h["delta_T"][m] * 1e3, h["T_force"][m] / 1e3, f"path {p}"))
    plots.curves(path, series, "δ_T over 65 mm [µm]", "F_T [kN]", f"Nooru-Mohamed, tension (paths 0 and 4), seed {seed}",
                 hlines=[(PAPER_PEAK["0"], ":", "paper lattice, path 0 peak")])


def shear_fig(out, seed, path):
    h = _h(out, "shear", seed)
    series = [] if h is None else [(h["S_disp"] * 1e3, h["S_force"] / 1e3, "pure shear (F_T = 0)")]
    plots.curves(path, series, "δ_S [µm]", "F_S [kN]", f"Nooru-Mohamed, pure shear, seed {seed}",
                 hlines=[(PAPER_PEAK["shear"], ":", "paper lattice peak 32.80 kN"),
                         (27.38, "--", "experiment peak 27.38 kN")])


def path6_fig(out, seed, path):
    """Fig. 13c,d: F_S vs δ_S and F_T vs δ_T for paths 6a–c."""
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4.2))
    ps = [p for p in ("6a", "6b", "6c") if _h(out, p, seed) is not None]
    if not ps:
        plt.close(fig)
        return
    for p in ps:
        h = _h(out, p, seed)
        a.plot(h["S_disp"] * 1e3, h["S_force"] / 1e3, label=f"path {p}")
        b.plot(h["delta_T"] * 1e3, h["T_force"] / 1e3, label=f"path {p}")
    a.set_xlabel("δ_S [µm]")
    a.set_ylabel("F_S [kN]")
    b.set_xlabel("δ_T over 65 mm [µm]")
    b.set_ylabel("F_T [kN]")
    for ax, t in ((a, "shear"), (b, "tension")):
        ax.set_title(f"paths 6, {t}, seed {seed}")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        ax.axhline(0, color="k", lw=0.5)
    fig.tight_layout()
    _savefig(fig, path, dpi=120)
    plt.close(fig)


def seeds_fig(out, seeds, path):
    """Path 0 (F_T–δ_T) and pure shear (F_S–δ_S) for several meso-structures."""
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4.2))
    for s in seeds:
        h = _h(out, "0", s)
        if h is not None:
            a.plot(h["delta_T"] * 1e3, h["T_force"] / 1e3, label=f"seed {s}")
        h = _h(out, "shear", s)
        if h is not None:
            b.plot(h["S_disp"] * 1e3, h["S_force"] / 1e3, label=f"seed {s}")
    a.axhline(PAPER_PEAK["0"], color="k", ls=":", lw=0.8, label="paper lattice 17.40 kN")
    a.axhline(16.82, color="k", ls="--", lw=0.8, label="experiment 16.82 kN")
    b.axhline(PAPER_PEAK["shear"], color="k", ls=":", lw=0.8, label="paper lattice 32.80 kN")
    b.axhline(27.38, color="k", ls="--", lw=0.8, label="experiment 27.38 kN")
    a.set_xlabel("δ_T over 65 mm [µm]")
    a.set_ylabel("F_T [kN]")
    a.set_title("path 0 (tension)")
    b.set_xlabel("δ_S [µm]")
    b.set_ylabel("F_S [kN]")
    b.set_title("pure shear (F_T = 0)")
    for ax in (a, b):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    _savefig(fig, path, dpi=120)
    plt.close(fig)


def panel(pngs, labels, path, ncol=4):
    n = len(pngs)
    nrow = (n + ncol - 1) // ncol
    fig, axs = plt.subplots(nrow, ncol, figsize=(3.6 * ncol, 3.7 * nrow))
    for ax in np.ravel(axs):
        ax.axis("off")
    for ax, f, lab in zip(np.ravel(axs), pngs, labels):
        if os.path.exists(f):
            ax.imshow(mpimg.imread(f))
        ax.set_title(lab, fontsize=9)
    fig.tight_layout()
    _savefig(fig, path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def summary(jsons, path):
    """Mean ± sample std over the seeds of the per-seed JSONs of problems/nooru_mohamed.py."""
    import json
    latest = {}
    for f in jsons:                       # a later file's run of the same (seed, path) replaces an earlier one
        for r in json.load(open(f))["runs"]:
            latest[(r["seed"], r["path"])] = r
    runs = list(latest.values())
    seeds = sorted({r["seed"] for r in runs})
    out = {"seeds": seeds, "files": list(jsons), "paths": {}}
    for p in sorted({r["path"] for r in runs}):
        pr = sorted((r for r in runs if r["path"] == p), key=lambda r: r["seed"])
        row = {}
        for k in ("peak_T_kN", "peak_S_kN", "diss_frac_faces", "wall_s"):
            v = np.array([r[k] for r in pr])
            row[k] = {"mean": float(v.mean()), "std": float(v.std(ddof=1)) if len(v) > 1 else 0.0,
                      "per_seed": [float(x) for x in v]}
        p0 = {r["seed"]: r["peak_T_kN"] for r in runs if r["path"] == "0"}
        if p.startswith("4") and p0:
            red = np.array([1 - r["peak_T_kN"] / p0[r["seed"]] for r in pr if r["seed"] in p0])
            row["reduction"] = {"mean": float(red.mean()), "std": float(red.std(ddof=1)) if len(red) > 1 else 0.0,
                                "per_seed": [float(x) for x in red]}
        row["seeds"] = [r["seed"] for r in pr]
        out["paths"][p] = row
    with atomic_open(path, "w") as f:
        json.dump(out, f, indent=2)
    for p, row in out["paths"].items():
        red = f", reduction {100 * row['reduction']['mean']:.1f} ± {100 * row['reduction']['std']:.1f} %" \
            if "reduction" in row else ""
        print(f"path {p:5s} seeds {row['seeds']}: F_T {row['peak_T_kN']['mean']:.2f} ± {row['peak_T_kN']['std']:.2f}"
              f" kN, F_S {row['peak_S_kN']['mean']:.2f} ± {row['peak_S_kN']['std']:.2f} kN{red}")
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="out/nm3")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--seeds", type=int, nargs="*", help="also nm_seeds.png: path 0 and shear for these seeds")
    ap.add_argument("--figs", default="docs/figures")
    ap.add_argument("--frames", nargs="*", help="run folders whose crack maps make the frame-model comparison")
    ap.add_argument("--labels", nargs="*")
    ap.add_argument("--summary", nargs="*", help="per-seed JSONs → mean ± std (written to --summary-out)")
    ap.add_argument("--summary-out", dest="summary_out", default="benchmarks/results/nm_summary.json")
    a = ap.parse_args(argv)
    if a.summary:
        summary(a.summary, a.summary_out)
        return 0
    os.makedirs(a.figs, exist_ok=True)
    if a.frames:
        panel([os.path.join(d, "crack.png") for d in a.frames], a.labels or a.frames,
              os.path.join(a.figs, "nm_frames_shear.png"))
        return 0
    if a.seeds:
        seeds_fig(a.out, a.seeds, os.path.join(a.figs, "nm_seeds.png"))
    tension_fig(a.out, a.seed, os.path.join(a.figs, "nm_tension.png"))
    shear_fig(a.out, a.seed, os.path.join(a.figs, "nm_shear.png"))
    path6_fig(a.out, a.seed, os.path.join(a.figs, "nm_path6.png"))
    ps = [p for p in ("0", "shear", "4a", "4b", "4c", "6a", "6b", "6c")
          if os.path.exists(os.path.join(a.out, f"path_{p}_seed{a.seed}", "crack.png"))]
    panel([os.path.join(a.out, f"path_{p}_seed{a.seed}", "crack.png") for p in ps], [f"path {p}" for p in ps],
          os.path.join(a.figs, "nm_cracks.png"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
