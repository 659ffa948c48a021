"""Command line interface: ``csl-fem <subcommand>``. Units: N, mm, s, tonne.

Subcommands
-----------
generate   build a specimen's meso-structure (Section 2) and write it (npz + ParaView VTU + JSON summary)
demo       the README's main job on a small default scene
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time


def _load_toml(path):
    try:
        import tomllib
    except ImportError:  # Python < 3.11
        import tomli as tomllib
    with open(path, "rb") as f:
        return tomllib.load(f)


def _shape_from_args(a, cfg):
    from .geometry.shapes import make_shape
    sc = dict(cfg.get("shape", {}))
    name = a.shape or sc.pop("name", "box")
    sc.pop("name", None)
    if a.size is not None:
        sc["size"] = tuple(a.size)
    for k in ("diameter", "height", "notch_depth", "notch_width", "D", "thickness"):
        v = getattr(a, k, None)
        if v is not None:
            sc[k] = v
    if "size" in sc:
        sc["size"] = tuple(float(x) for x in sc["size"])
    return make_shape(name, **sc)


def _mix_from_args(a, cfg):
    from .geometry.sieve import MixDesign, KG_M3
    mc = dict(cfg.get("mix", {}))
    for k in ("cement_content", "aggregate_density", "cement_density", "water_density"):
        if k in mc:  # TOML files give densities and contents in kg/m³
            mc[k] = mc[k] * KG_M3
    if a.sizes is not None:
        mc["sizes"] = tuple(a.sizes)
    if a.fractions is not None:
        mc["fractions"] = tuple(a.fractions)
    if a.fuller:
        mc["fractions"] = None
    if "sizes" in mc and "fractions" not in mc and len(mc["sizes"]) != 3:
        mc["fractions"] = None
    for k in ("sizes", "fractions"):
        if mc.get(k) is not None:
            mc[k] = tuple(mc[k])
    return MixDesign(**mc)


def cmd_generate(a):
    from .geometry.mesostructure import GenerationOptions, generate
    from .io.paraview import write_mesostructure
    cfg = _load_toml(a.config) if a.config else {}
    t0 = time.perf_counter()
    shape = _shape_from_args(a, cfg)
    mix = _mix_from_args(a, cfg)
    oc = dict(cfg.get("generation", {}))
    if a.seed is not None:
        oc["seed"] = a.seed
    opts = GenerationOptions(**oc)
    meso = generate(shape, mix, opts)
    wall = time.perf_counter() - t0
    os.makedirs(a.out, exist_ok=True)
    meso.save(os.path.join(a.out, "mesostructure.npz"))
    if not a.no_vtu:
        write_mesostructure(meso, a.out)
    s = meso.summary()
    s["wall_s"] = wall
    s["out"] = os.path.abspath(a.out)
    if a.json:
        os.makedirs(os.path.dirname(os.path.abspath(a.json)), exist_ok=True)
        with open(a.json, "w") as f:
            json.dump(s, f, indent=2)
    keys = ("n_particles", "n_surface_nodes", "n_struts", "n_tets", "specimen_volume_mm3", "cell_volume_sum_mm3",
            "aggregate_volume_fraction_target", "aggregate_volume_fraction_realised", "min_gap_mm", "seed", "wall_s")
    print(f"[csl-fem] {shape.name}: " + ", ".join(f"{k}={s[k]:.6g}" if isinstance(s[k], float) else f"{k}={s[k]}"
                                              for k in keys))
    print(f"[csl-fem] wrote {a.out}/mesostructure.npz" + ("" if a.no_vtu else " and particles/facets/struts/surface.vtu"))
    return 0


def cmd_demo(a):
    from .demo import run_demo
    s = run_demo(a.out, scene=a.scene, seed=a.seed, progress=not a.quiet)
    if s["scene"] == "tension":
        print(f"[csl-fem] demo (tension): {s['n_particles']} particles, {s['n_struts']} struts, tensile strength "
              f"{s['tension_strength_MPa']:.3f} MPa, {s['n_steps']} steps, energy balance error "
              f"{s['energy_balance_error']:.2e}, {s['wall_s']:.1f} s")
        print(f"[csl-fem] wrote {a.out}: load_displacement.png, history.csv, struts.pvd (ParaView), "
              "particles/facets/struts/surface.vtu, summary.json")
    else:
        print(f"[csl-fem] demo (four-point shear, D = 50 mm, c/D = 0.2, steel lever beam as condensed FE): "
              f"{s['n_struts']} struts, peak F = {s['peak_F_kN']:.2f} kN (F1 {s['F1_at_peak_kN']:.2f}, "
              f"F2 {s['F2_at_peak_kN']:.3f} kN), crack joins the notches: {s['crack_post_peak']['connects_notches']}, "
              f"{s['n_steps']} steps, energy balance error {s['energy_balance_error']:.2e}, {s['wall_s']:.0f} s")
        print(f"[csl-fem] wrote {a.out}: load_displacement.png, energies.png, crack_map.png, curves.csv, "
              "damage_peak/struts.pvd and damage_post_peak/struts.pvd (ParaView), struts.pvd (time series), "
              "particles/facets/struts/surface.vtu, summary.json")
    return 0


def build_parser():
    p = argparse.ArgumentParser(prog="csl-fem", description="CSL lattice model of concrete coupled to elastic FE "
                                "(units: N, mm, s, tonne)")
    sub = p.add_subparsers(dest="cmd", required=True)
    g = sub.add_parser("generate", help="build a specimen's meso-structure (paper Section 2)")
    g.add_argument("--config", help="TOML file with [shape], [mix] (kg/m³), [generation] tables")
    g.add_argument("--shape", help="box, cylinder, notched-cylinder, nooru-mohamed, four-point-shear")
    g.add_argument("--size", type=float, nargs=3, metavar=("LX", "LY", "LZ"), help="box size, mm")
    g.add_argument("--diameter", type=float, help="cylinder diameter, mm")
    g.add_argument("--height", type=float, help="cylinder height, mm")
    g.add_argument("--notch-depth", dest="notch_depth", type=float, help="notch depth, mm")
    g.add_argument("--notch-width", dest="notch_width", type=float, help="notch width, mm")
    g.add_argument("--D", type=float, help="four-point-shear beam depth D, mm")
    g.add_argument("--thickness", type=float, help="four-point-shear beam thickness, mm")
    g.add_argument("--sizes", type=float, nargs="+", help="characteristic aggregate sizes d_0 … d_a, mm")
    g.add_argument("--fractions", type=float, nargs="+", help="mass fractions per size (default: paper Section 6)")
    g.add_argument("--fuller", action="store_true", help="mass fractions from the Fuller-curve formula")
    g.add_argument("--seed", type=int, help="random seed (default 1)")
    g.add_argument("--out", default="out/generate", help="output directory")
    g.add_argument("--json", help="write a JSON summary here")
    g.add_argument("--no-vtu", dest="no_vtu", action="store_true", help="skip the ParaView files")
    g.set_defaults(func=cmd_generate)
    d = sub.add_parser("demo", help="run the main job on a small default scene (four-point shear D = 50 mm with "
                       "a steel FE loading beam, to past the peak; --scene tension: 50 mm cube in tension)")
    d.add_argument("--out", default="out/demo")
    d.add_argument("--scene", choices=("four-point-shear", "tension"), default="four-point-shear")
    d.add_argument("--seed", type=int, default=1, help="meso-structure seed")
    d.add_argument("--quiet", action="store_true", help="no progress bar")
    d.set_defaults(func=cmd_demo)
    return p


def main(argv=None):
    p = build_parser()
    a = p.parse_args(argv)
    try:
        return a.func(a)
    except (ValueError, RuntimeError) as e:
        print(f"csl-fem: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
