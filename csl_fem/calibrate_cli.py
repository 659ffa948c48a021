"""``csl-fem calibrate --E MPa --f-t MPa --G-F N/mm [--f-c MPa] [--nu] [--mix KEY=VALUE …] [--seeds …] [--smoke]
[--f-t-test dogbone|prism|notched-cylinder] [--time-budget s] --out material.toml [--json summary.json]``
(docs/calibration.md). f_t is by default the interior strength of the prism with elastic ends (``dogbone``,
issue 15's definition of the material's tensile strength).

Units: E, f_t, f_c in MPa, G_F in N/mm (e.g. 93 N/m = 0.093 N/mm), time in s. Everything is checked before any
computation: the targets, the mix keys (the scene [mix] keys, docs/scenes.md), the seeds, the output paths
(created and test-written). The material file's ``[parameters]`` table is what a scene's ``[material] file = …``
reads. The heavy imports happen inside the command (``csl-fem --help`` stays fast).
"""
from __future__ import annotations

__all__ = ["add_calibrate_parser", "cmd_calibrate", "parse_mix", "F_T_TEST_CHOICES"]

#: ``--f-t-test`` values, the default first: the keys of ``csl_fem.calibrate.F_T_TESTS`` (written out here so that
#: ``csl-fem --help`` does not import the library; tests/test_calibrate.py checks they agree)
F_T_TEST_CHOICES = ("dogbone", "prism", "notched-cylinder")


def parse_mix(items):
    """The MixDesign of ``--mix KEY=VALUE …`` (the scene [mix] keys: d_0, d_a, sizes, fractions, fuller_exponent,
    cement_content [t/mm³], water_cement_ratio, aggregate_cement_ratio, aggregate_density, air_content; lists
    comma-separated, e.g. ``sizes=4.75,8``), or None (the Section 6 mix) for no items."""
    if not items:
        return None
    from .scene.build import mix_of
    from .scene.spec import MIX_KEYS
    from .validate import InputError, check_keys, number
    d = {}
    for it in items:
        k, eq, v = it.partition("=")
        k = k.strip()
        if not eq:
            raise InputError(f"--mix expects KEY=VALUE, got {it!r} (keys: {', '.join(MIX_KEYS)})")
        check_keys([k], MIX_KEYS, "--mix")
        if k in ("sizes", "fractions"):
            d[k] = [number(f"--mix {k}", x.strip(), lo=0.0, lo_open=True) for x in v.split(",") if x.strip()]
        else:
            d[k] = number(f"--mix {k}", v.strip(), lo=0.0, lo_open=True)
    try:
        return mix_of(d)
    except (TypeError, ValueError) as e:
        raise InputError(f"--mix {' '.join(items)}: {e}") from None


def _argv_of(a):
    """The command line of the parsed options (recorded in the material file)."""
    out = []
    for flag, k in (("--E", "E"), ("--f-t", "f_t"), ("--G-F", "G_F"), ("--f-c", "f_c"), ("--nu", "nu")):
        if getattr(a, k) is not None:
            out += [flag, repr(getattr(a, k))]
    if a.mix:
        out += ["--mix", *a.mix]
    if a.seeds:
        out += ["--seeds", *map(str, a.seeds)]
    for flag, k in (("--specimens", "specimens"), ("--f-t-test", "f_t_test"), ("--f-c-knob", "f_c_knob"),
                    ("--start", "start"),
                    ("--time-budget", "time_budget"), ("--max-iter", "max_iter"), ("--workers", "workers"),
                    ("--out", "out"),
                    ("--json", "json")):
        if getattr(a, k) is not None:
            out += [flag, str(getattr(a, k))]
    return out + (["--smoke"] if a.smoke else []) + (["--quiet"] if a.quiet else [])


def cmd_calibrate(a):
    import shlex

    from .calibrate import calibrate, check_targets, read_material_file
    from .validate import InputError, prepare_output_file, refuse_output_over_input
    check_targets({k: getattr(a, k) for k in ("E", "f_t", "G_F", "f_c", "nu") if getattr(a, k) is not None})
    mix = parse_mix(a.mix)
    if a.seeds is not None and len(set(a.seeds)) != len(a.seeds):
        raise InputError(f"--seeds {a.seeds}: a seed is repeated")
    start = read_material_file(a.start) if a.start else None
    inputs = [a.start] if a.start else []
    refuse_output_over_input("--out", a.out, inputs)
    refuse_output_over_input("--json", a.json, inputs, writes=[a.out])
    out = prepare_output_file(a.out, "--out")
    js = prepare_output_file(a.json, "--json") if a.json else None
    cmd = "csl-fem calibrate " + " ".join(shlex.quote(x) for x in _argv_of(a))
    res = calibrate(E=a.E, f_t=a.f_t, G_F=a.G_F, f_c=a.f_c, nu=a.nu, mix=mix,
                    seeds=tuple(a.seeds) if a.seeds else ((1,) if a.smoke else (1, 2, 3)),
                    smoke=a.smoke, specimens=a.specimens, f_t_test=a.f_t_test, start=start, f_c_knob=a.f_c_knob,
                    time_budget=a.time_budget, max_iter=a.max_iter, workers=a.workers, out=out, json_path=js,
                    progress=not a.quiet, command=cmd, verbose=not a.quiet)
    ach = ", ".join(f"{p} = {v['mean']:.5g} ± {v['sd']:.2g} ({100 * v['rel_error']:+.2f} %)"
                    for p, v in res["achieved"].items())
    print(f"[csl-fem calibrate] {'converged' if res['converged'] else 'NOT converged'} after "
          f"{len(res['iterations'])} evaluations in {res['wall_s']:.1f} s: {ach}; seeds {res['confirmation_seeds']}; "
          f"material file {res.get('material_file', out)}")
    for m in res["messages"]:
        print(f"[csl-fem calibrate] {m}")
    return 0 if res["converged"] else 1


def add_calibrate_parser(sub):
    c = sub.add_parser("calibrate", help="identify the meso parameters for a concrete's E, f_t, G_F (f_c, ν) and "
                                         "write a material file (docs/calibration.md)")
    c.add_argument("--E", type=float, required=True, help="target Young's modulus, MPa (e.g. 36530)")
    c.add_argument("--f-t", dest="f_t", type=float, required=True, help="target tensile strength, MPa (see --f-t-test)")
    c.add_argument("--G-F", dest="G_F", type=float, required=True,
                   help="target total fracture energy, N/mm (93 N/m = 0.093)")
    c.add_argument("--f-c", dest="f_c", type=float, help="target compressive strength, MPa (cube, glued platens)")
    c.add_argument("--nu", type=float, help="target Poisson's ratio (moves α; (0, 0.25))")
    c.add_argument("--mix", nargs="+", metavar="KEY=VALUE",
                   help="the mix (scene [mix] keys, e.g. d_a=8 d_0=4.75; sizes=4.75,6.35,10); default Section 6")
    c.add_argument("--seeds", type=int, nargs="+", help="confirmation seeds (default 1 2 3; 1 with --smoke)")
    c.add_argument("--smoke", action="store_true", help="tiny specimens (seconds per test; for CI, not a material)")
    c.add_argument("--specimens", choices=("standard", "small", "smoke"),
                   help="specimen set (default standard, docs/validation.md; small: half size, ≈ 1/16 of the cost, "
                        "the properties of those specimens; smoke = --smoke)")
    c.add_argument("--f-t-test", dest="f_t_test", choices=F_T_TEST_CHOICES, default=F_T_TEST_CHOICES[0],
                   help="which test defines f_t: dogbone (default; issue 15: the material's tensile strength is the "
                        "interior strength of the tension prism, its struts within d_a of the glued platens kept "
                        "elastic), prism (the glued prism as it is, which cracks in the platen layer at ≈ 0.77 × "
                        "that; the definition before issue 15) or notched-cylinder (net-section stress at the "
                        "peak of the G_F test)")
    c.add_argument("--f-c-knob", dest="f_c_knob", choices=("sigma_s", "sigma_c", "K_c"), default="sigma_s",
                   help="the meso parameter that moves f_c (default sigma_s: the facet shear strength, G_s "
                        "following so that l_s^cr stays; sigma_c and K_c move the glued cube's first peak weakly, "
                        "docs/calibration.md 'f_c: which knob')")
    c.add_argument("--start", help="start from the [parameters] of this material file (default: Section 6)")
    c.add_argument("--time-budget", dest="time_budget", type=float, help="seconds; stop (not converged) beyond it")
    c.add_argument("--workers", type=int, default=1,
                   help="processes for the confirmation seeds (default 1; 2 on two cores: same results, less wall)")
    c.add_argument("--max-iter", dest="max_iter", type=int, default=8, help="evaluations at most (default 8)")
    c.add_argument("--out", required=True, help="the material file to write (TOML)")
    c.add_argument("--json", help="write the calibration summary JSON here")
    c.add_argument("--quiet", action="store_true", help="no progress bar, no per-evaluation lines")
    c.set_defaults(func=cmd_calibrate)
    return c
