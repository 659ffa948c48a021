"""Command line interface: ``csl-fem <subcommand>``. Units: N, mm, s, tonne.

Subcommands
-----------
generate   build a specimen's meso-structure (Section 2) and write it (npz + ParaView VTU + JSON summary, or
           one HDF5 file with --out FILE.h5)
demo       the README's main job on a small default scene
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time


def _load_toml(path):
    from .validate import InputError
    try:
        import tomllib
    except ImportError:  # Python < 3.11
        import tomli as tomllib
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise InputError(f"--config = {path!r}: no such file") from None
    except tomllib.TOMLDecodeError as e:
        raise InputError(f"--config = {path!r} is not valid TOML: {e}") from None


#: the options each shape takes (CLI flags and the TOML [shape] keys besides ``name``); anything else is refused
SHAPE_KEYS = {
    "box": ("size",),
    "cylinder": ("diameter", "height"),
    "notched-cylinder": ("diameter", "height", "notch_depth", "notch_width"),
    "nooru-mohamed": ("notch_depth", "notch_width"),
    "four-point-shear": ("D", "thickness", "notch_width", "notch_ratio", "overhang"),
}
_SHAPE_FLAGS = ("size", "diameter", "height", "notch_depth", "notch_width", "D", "thickness")
TOML_TABLES = ("shape", "mix", "generation")


def _flag(k):
    return "--" + k.replace("_", "-")


def _shape_from_args(a, cfg, where="[shape]"):
    """The Shape of the CLI flags and the TOML [shape] table (flags win), every key checked for the chosen shape."""
    from .geometry.shapes import make_shape
    from .validate import check_keys, choice, number
    sc = dict(cfg.get("shape", {}))
    name = a.shape or sc.get("name", "box")
    sc.pop("name", None)
    key = choice("--shape" if a.shape else f"{where} name", str(name).replace("_", "-").lower(), tuple(SHAPE_KEYS))
    allowed = SHAPE_KEYS[key]
    check_keys(sc, allowed, f"{where} of --config for shape '{key}'")
    src = {k: f"{where} {k}" for k in sc}
    for k in _SHAPE_FLAGS:
        v = getattr(a, k, None)
        if v is not None:
            if k not in allowed:
                from .validate import InputError
                raise InputError(f"{_flag(k)} = {' '.join(f'{x:g}' for x in v) if k == 'size' else f'{v:g}'} does not "
                                 f"apply to --shape {key} (its options: "
                                 f"{', '.join(_flag(x) for x in allowed if x in _SHAPE_FLAGS) or 'none'}): remove it")
            sc[k] = v
            src[k] = _flag(k)
    for k, v in list(sc.items()):
        if k == "size":
            if not isinstance(v, (list, tuple)) or len(v) != 3:
                from .validate import InputError
                raise InputError(f"{src[k]} = {v!r} is invalid: give three lengths LX LY LZ in mm")
            sc[k] = tuple(number(f"{src[k]}[{i}]", x, lo=0, lo_open=True, unit="mm") for i, x in enumerate(v))
        elif k in ("notch_ratio", "overhang"):
            sc[k] = number(src[k], v, lo=0, hi=0.5, lo_open=True, hi_open=True)
        else:
            sc[k] = number(src[k], v, lo=0, lo_open=True, unit="mm")
    if key == "notched-cylinder" and "notch_depth" in sc:
        dia = sc.get("diameter", 100.0)
        if sc["notch_depth"] >= dia / 2:
            from .validate import InputError
            raise InputError(f"{src['notch_depth']} = {sc['notch_depth']:g} mm is invalid: it must be below the "
                             f"radius {dia / 2:g} mm")
    return make_shape(key, **sc)


def _mix_from_args(a, cfg, where="[mix]"):
    """MixDesign of the TOML [mix] table (densities/contents in kg/m³) and --sizes/--fractions/--fuller."""
    import dataclasses
    from .geometry.sieve import MixDesign, KG_M3
    from .validate import check_keys, number
    mc = dict(cfg.get("mix", {}))
    check_keys(mc, [f.name for f in dataclasses.fields(MixDesign)], f"{where} of --config")
    for k, v in list(mc.items()):
        if k in ("sizes", "fractions"):
            if v is not None and not isinstance(v, (list, tuple)):
                v = [v]
            mc[k] = None if v is None else tuple(number(f"{where} {k}[{i}]", x, lo=0, lo_open=True)
                                                 for i, x in enumerate(v))
        elif v is not None:
            mc[k] = number(f"{where} {k}", v)
    for k in ("cement_content", "aggregate_density", "cement_density", "water_density"):
        if mc.get(k) is not None:  # TOML files give densities and contents in kg/m³
            mc[k] = mc[k] * KG_M3
    if a.sizes is not None:
        mc["sizes"] = tuple(number(f"--sizes[{i}]", x, lo=0, lo_open=True, unit="mm") for i, x in enumerate(a.sizes))
    if a.fractions is not None:
        if a.fuller:
            from .validate import InputError
            raise InputError("--fractions and --fuller exclude each other (given fractions, or the Fuller formula)")
        mc["fractions"] = tuple(number(f"--fractions[{i}]", x, lo=0, hi=1, lo_open=True)
                                for i, x in enumerate(a.fractions))
    if a.fuller:
        mc["fractions"] = None
    if "sizes" in mc and "fractions" not in mc and len(mc["sizes"]) != 3:
        mc["fractions"] = None
    return MixDesign(**mc)


def _options_from_args(a, cfg, where="[generation]"):
    import dataclasses
    from .geometry.mesostructure import GenerationOptions
    from .validate import check_keys, number
    from .validate import seed as seed_value
    oc = dict(cfg.get("generation", {}))
    check_keys(oc, [f.name for f in dataclasses.fields(GenerationOptions)], f"{where} of --config")
    for k, v in list(oc.items()):
        oc[k] = number(f"{where} {k}", v, integer=k in ("seed", "max_tries_factor"))
    if a.seed is not None:
        oc["seed"] = seed_value("--seed", a.seed)
    return GenerationOptions(**oc)


def cmd_generate(a):
    """Validate everything (shape, mix, options, output paths) before generating; write atomically + run.json."""
    import dataclasses
    from .geometry.mesostructure import generate
    from .io.atomic import write_json
    from .io.manifest import RunManifest
    from .io.paraview import write_mesostructure
    from .validate import check_keys, prepare_output_dir, prepare_output_file
    cfg = _load_toml(a.config) if a.config else {}
    check_keys(cfg, TOML_TABLES, f"--config {a.config}: top-level tables")
    shape = _shape_from_args(a, cfg)
    mix = _mix_from_args(a, cfg)
    opts = _options_from_args(a, cfg)
    if str(a.out).endswith((".h5", ".hdf5")):   # one HDF5 file, read per rank by the distributed solver (issue 12)
        from .io.meso_h5 import generate_h5
        return generate_h5(a, shape, mix, opts)
    out = prepare_output_dir(a.out, overwrite=a.overwrite, name="--out")
    json_path = prepare_output_file(a.json, name="--json") if a.json else None
    params = {"shape": {"name": shape.name, "cli": {k: getattr(a, k) for k in _SHAPE_FLAGS}, "toml": cfg.get("shape", {})},
              "mix": {k: getattr(mix, k) for k in (f.name for f in dataclasses.fields(mix))},
              "generation": dataclasses.asdict(opts), "config": a.config, "no_vtu": a.no_vtu, "json": json_path}
    with RunManifest(out, params, kind="generate") as man:
        t0 = time.perf_counter()
        meso = generate(shape, mix, opts)
        wall = time.perf_counter() - t0
        meso.save(os.path.join(out, "mesostructure.npz"))
        if not a.no_vtu:
            write_mesostructure(meso, out)
        s = meso.summary()
        s["wall_s"] = wall
        s["out"] = out
        if json_path:
            write_json(json_path, s)
        man.update(n_particles=int(s["n_particles"]), n_struts=int(s["n_struts"]))
    keys = ("n_particles", "n_surface_nodes", "n_struts", "n_tets", "specimen_volume_mm3", "cell_volume_sum_mm3",
            "aggregate_volume_fraction_target", "aggregate_volume_fraction_realised", "min_gap_mm", "seed", "wall_s")
    print(f"[csl-fem] {shape.name}: " + ", ".join(f"{k}={s[k]:.6g}" if isinstance(s[k], float) else f"{k}={s[k]}"
                                              for k in keys))
    print(f"[csl-fem] wrote {a.out}/mesostructure.npz" + ("" if a.no_vtu else " and particles/facets/struts/surface.vtu")
          + " and run.json")
    return 0


def _prepare_demo_dir(out, overwrite):
    """The demo's directory: created; a previous demo's output (its run.json says kind "demo", or, from before
    run.json, its summary.json names a demo scene) is replaced; any other non-empty directory is refused unless
    --overwrite."""
    from .io.manifest import read_manifest
    from .validate import InputError, prepare_output_dir
    try:
        return prepare_output_dir(out, overwrite=overwrite, name="--out")
    except InputError:
        try:
            m = read_manifest(out) if os.path.isdir(out) else None
        except (OSError, ValueError):
            m = None
        if m is None:   # a demo directory of before run.json (issue 13): its summary.json names the scene
            try:
                with open(os.path.join(out, "summary.json")) as f:
                    if json.load(f).get("scene") in ("four-point-shear", "tension"):
                        m = {"kind": "demo"}
            except (OSError, ValueError, AttributeError):
                pass
        if m is None or m.get("kind") != "demo":
            raise
        return prepare_output_dir(out, overwrite=True, name="--out")


def cmd_demo(a):
    from .demo import run_demo
    from .io.manifest import RunManifest
    from .validate import seed as seed_value
    seed = seed_value("--seed", a.seed)
    out = _prepare_demo_dir(a.out, a.overwrite)
    with RunManifest(out, {"scene": a.scene, "seed": seed}, kind="demo"):
        s = run_demo(out, scene=a.scene, seed=seed, progress=not a.quiet)
    if s.get("demo", s["scene"]) == "tension":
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
              "struts.pvd (ParaView time series), mesostructure/{particles,facets,struts,surface}.vtu (end of run), "
              f"summary.json  (scene file {s['scene_file']})")
    return 0


def add_generate_parser(sub):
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
    g.add_argument("--out", default="out/generate", help="output directory (must be empty or new; see --overwrite); "
                   "a name ending in .h5: one HDF5 file instead (csl_fem.io.meso_h5, read per rank under MPI)")
    g.add_argument("--overwrite", action="store_true", help="empty a non-empty --out first")
    g.add_argument("--json", help="write a JSON summary here")
    g.add_argument("--no-vtu", dest="no_vtu", action="store_true", help="skip the ParaView files")
    g.set_defaults(func=cmd_generate)
    return g


def add_demo_parser(sub):
    d = sub.add_parser("demo", help="run the main job on a small default scene (four-point shear D = 50 mm with "
                       "a steel FE loading beam, to past the peak; --scene tension: 50 mm cube in tension)")
    d.add_argument("--out", default="out/demo", help="output directory (a previous demo's output there is replaced)")
    d.add_argument("--overwrite", action="store_true", help="empty a non-empty --out that is not a demo's output")
    d.add_argument("--scene", choices=("four-point-shear", "tension"), default="four-point-shear")
    d.add_argument("--seed", type=int, default=1, help="meso-structure seed")
    d.add_argument("--quiet", action="store_true", help="no progress bar")
    d.set_defaults(func=cmd_demo)
    return d


#: subcommand builders, in the order ``--help`` lists them: each takes the subparsers object, adds its parser and
#: sets ``func``; another layer adds its command by appending here (or calling ``build_parser`` and extending it)
SUBCOMMANDS = [add_generate_parser, add_demo_parser]

from .scene.cli import add_run_parser  # noqa: E402  (the scene layer's command)
SUBCOMMANDS.append(add_run_parser)
from .calibrate_cli import add_calibrate_parser  # noqa: E402  (csl-fem calibrate, docs/calibration.md)
SUBCOMMANDS.append(add_calibrate_parser)


def build_parser():
    p = argparse.ArgumentParser(prog="csl-fem", description="CSL lattice model of concrete coupled to elastic FE "
                                "(units: N, mm, s, tonne)")
    sub = p.add_subparsers(dest="cmd", required=True)
    for add in SUBCOMMANDS:
        add(sub)
    return p


def _resource_message(e: OSError, out) -> str:
    """One line for an OSError of a run: what could not be written, why, and what the output directory kept."""
    what = f"cannot write {e.filename}" if e.filename else "writing the outputs failed"
    msg = f"{what}: {e.strerror or e}" + (f" (errno {e.errno})" if e.errno else "")
    if out and os.path.isdir(out):
        from .io.atomic import is_temporary
        kept = sorted(f for f in os.listdir(out) if not f.startswith(".") and not is_temporary(f))
        shown = ", ".join(kept[:6]) + (f" and {len(kept) - 6} more" if len(kept) > 6 else "")
        msg += (f"; {out} keeps {len(kept)} complete entries written before the failure ({shown}); every file there "
                "is complete or absent (atomic writes)" if kept else f"; nothing was kept in {out}")
    return msg


def _one_line_warnings():
    """Warnings of csl-fem (a unit slip, a coarse interface) as one line on stderr: ``csl-fem: warning: …``."""
    import warnings
    plain = warnings.formatwarning

    def fmt(message, category, filename, lineno, line=None):
        if category.__module__.startswith("csl_fem") or filename.startswith(os.path.dirname(__file__)):
            return f"csl-fem: warning: {message}\n"
        return plain(message, category, filename, lineno, line)
    warnings.formatwarning = fmt


def main(argv=None):
    p = build_parser()
    a = p.parse_args(argv)
    _one_line_warnings()
    try:
        return a.func(a)
    except (ValueError, RuntimeError) as e:
        print(f"csl-fem: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:          # a full disk, a vanished directory: a resource failure (exit 3), no traceback
        if os.environ.get("CSL_FEM_TRACEBACK"):
            raise
        print(f"csl-fem: error: {_resource_message(e, getattr(a, 'out', None))}", file=sys.stderr)
        return 3
    except KeyboardInterrupt:
        from . import parallel
        from .threads import abandoned
        if parallel.is_root():                   # once, not once per MPI rank
            print("csl-fem: interrupted", file=sys.stderr)
        if abandoned():        # a solve still runs in its worker: end now (run.json and the outputs are written)
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(130)
        return 130


if __name__ == "__main__":
    sys.exit(main())
