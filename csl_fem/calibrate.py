"""Calibrate the meso parameters of the CSL model to a concrete's E, f_t, G_F (and f_c, ν): ``csl-fem calibrate``.

Units: N, mm, s, tonne — E, f_t, f_c in MPa, G_F in N/mm (the JSON and the material file say so per key).

The macroscopic properties are measured by the model's own material tests (:mod:`csl_fem.experiments.
material_tests`, the set-ups of the paper's Table 1 / docs/validation.md §1): E and ν on the elastic cube,
G_F on the notched cylinder (area under F–δ to 2 % of the peak over the ligament area), f_c on the cube between
glued platens (its first peak: the run ends when the load is 2 % below its running maximum — the glued cube
hardens again after it, docs/calibration.md "f_c: which knob"), and f_t by the definition ``f_t_test``
(``F_T_TESTS``; recorded in the material file and the JSON):

* ``"dogbone"`` (the default, issue 15's adopted definition): **the material's tensile strength is the interior
  strength of the tension prism under uniform stress** — the prism between glued platens with the struts within
  d_a of each platen kept elastic (``material_tests.run_dogbone``), which fails in its interior;
* ``"prism"``: the glued prism itself (the definition before issue 15, docs/validation.md §1) — it cracks in the
  layer between the glued surface nodes and the first particles, a weak plane of the lattice, at ≈ 0.77 × the
  interior strength (docs/cohesive_reference.md §4), so a material calibrated on it is ≈ 30 % too strong inside;
* ``"notched-cylinder"``: the net-section stress at the peak of the notched cylinder of the G_F test
  (≈ 0.94–0.97 × the interior strength: the notch's stress concentration).
Every failure test runs until softening is established (``SOFTEN``: the load has dropped to the stated fraction
of its peak; the final displacement grows until it has, ``material_tests.run_*(soften_to=…)``).

The knobs are the independent meso parameters, the linked ones following them (``CSLMaterial.rederived``,
``LINKS``): E ← E_m (E_a = 3 E_m, K_c = 0.26 E_m follow), f_t ← σ_t (σ_s = 3 σ_t and σ_c = 40 σ_t follow,
except the one that is the f_c knob), G_F ← G_t (G_s = 16 G_t follows), f_c ← σ_s (the facet shear strength,
G_s ∝ σ_s²: ``with_sigma_s``; or σ_c, K_c: ``f_c_knob``, ``F_C_KNOBS``), ν ← α.
The model obeys E ∝ E_m exactly and f_t ≈ ∝ σ_t, G_F ≈ ∝ G_t; for f_c, d ln f_c/d ln σ_s ≈ 0.84 and
d ln f_c/d ln σ_t ≈ 0.75 with σ_s following (measured: ``F_C_KNOBS``, ``F_C_PER_SIGMA_T``); the iteration is a
Newton/secant (Broyden) iteration in log space starting from that Jacobian (ν/α and E/α from the affine estimate
ν = (1 − α)/(4 + α), E ∝ (2 + 3α)/(4 + α)), each step limited to a factor 3. Phase 1 iterates on the first
seed until every property is within 2 × its tolerance; phase 2 iterates on the mean over all seeds (three by
default) until every mean is within its tolerance (``TOL``: 3 %, f_c 5 %) — the last phase-2 evaluation is the
confirmation reported in ``achieved`` (mean ± sd over the seeds).

Targets that cannot be reached stop with a :class:`CalibrationError` naming the target and why: a G_F so small
(for the f_t asked) that the snap-back guard would have to weaken more than ``SNAPBACK_MAX_FRACTION`` of the
struts (ℓ_t^cr = 2 E G_t/σ_t² below 2 × their length; the message gives the smallest reachable G_F), a ν outside
what α ∈ (0, 1] allows, a parameter pushed out of its valid range. A calibration that runs out of iterations
or of its time budget returns ``converged = False`` with the properties still off.

Python::

    from csl_fem.calibrate import calibrate
    res = calibrate(E=36530.0, f_t=2.18, G_F=0.093, seeds=(1, 2, 3), out="material.toml", json_path="cal.json")
    res["parameters"], res["achieved"]["f_t"]["mean"], res["converged"]

(``import csl_fem.calibrate`` also makes the module itself callable: ``csl_fem.calibrate(E=…, f_t=…, G_F=…)``.)
"""
from __future__ import annotations

import dataclasses
import math
import os
import sys
import time
import types

import numpy as np

from .experiments import material_tests as mt
from .geometry.sieve import MixDesign
from .lattice.material import F_C_PER_SIGMA_S, LINKS, SECTION6_PROPERTIES, CSLMaterial, strut_constants
from .lattice.material import F_C_PER_SIGMA_T  # noqa: F401  (re-exported: the f_c scalings live with the material)
from .threads import one_blas_thread
from .validate import InputError

__all__ = ["calibrate", "measure", "write_material_file", "read_material_file", "unconverged_path", "CalibrationError",
           "round_trip", "PROPERTIES", "F_T_TESTS", "DEFAULT_F_T_TEST", "SOFTEN", "D_MAX_CEILING", "TOL", "KNOBS",
           "SNAPBACK_MAX_FRACTION", "mix_table", "check_targets", "snapback_check", "F_C_KNOBS", "with_sigma_s",
           "link_notes"]

#: property → (unit, meaning)
PROPERTIES = {
    "E": ("MPa", "Young's modulus: stress over the interior strain of the elastic cube (run_elastic)"),
    "nu": ("-", "Poisson's ratio: lateral contraction of the interior of the elastic cube (run_elastic)"),
    "f_t": ("MPa", "tensile strength (see f_t_test)"),
    "G_F": ("N/mm", "total fracture energy of the notched cylinder: area under F–δ to 2 % of the peak / "
                    "ligament area (run_fracture)"),
    "f_c": ("MPa", "compressive strength of the cube between glued platens (run_compression, lateral='fixed'): "
                   "its first peak, the running maximum of the load when it first falls 2 % below it "
                   "(SOFTEN['compression'] = 0.98; the glued cube hardens again after it, docs/calibration.md "
                   "'f_c: which knob')"),
}

#: f_t_test → (test, key of its summary, definition recorded in the material file)
F_T_TESTS = {
    "dogbone": ("dogbone", "f_t_MPa", "the material's tensile strength = the interior strength under uniform "
                                      "stress: peak force / cross-section of the prism between glued rigid "
                                      "platens with locked rotation whose struts within d_a of each platen are "
                                      "kept elastic (a numerical dogbone that fails in its interior; issue 15, "
                                      "docs/cohesive_reference.md §4; standard 100 × 100 × 200 mm)"),
    "prism": ("tension", "f_t_MPa", "peak force / cross-section of the prism between glued rigid platens with "
                                    "locked rotation (docs/validation.md §1; standard 100 × 100 × 200 mm)"),
    "notched-cylinder": ("fracture", "f_t_net_MPa", "net-section stress F_peak / π(R − a)² of the notched "
                                                    "cylinder of the G_F test (docs/validation.md §1)"),
}

#: the f_t definition of ``calibrate`` and ``measure`` when none is given (issue 15)
DEFAULT_F_T_TEST = "dogbone"

#: test → load fraction of the peak down to which a failure test runs (softening established). The glued cube
#: stops at 0.98: its f_c is its **first peak** — after a drop of a few per cent the glued platens' confinement
#: makes it harden again, to a larger maximum at 2–4 % strain that falls with σ_c and K_c and would need
#: 4+ extensions (docs/calibration.md "f_c: which knob"; before that study: 0.8, the maximum of the whole run)
SOFTEN = {"tension": 0.8, "dogbone": 0.8, "compression": 0.98, "fracture": 0.02}

#: test → factor on the specimen table's d_max: the first ceiling of a run that stops at SOFTEN (a run ends at
#: the drop, so a generous ceiling costs nothing and saves reruns)
D_MAX_CEILING = {"tension": 2.0, "dogbone": 2.0, "compression": 3.0, "fracture": 3.0}

#: property → relative tolerance of the calibration (the confirmation mean must be within it)
TOL = {"E": 0.03, "nu": 0.03, "f_t": 0.03, "G_F": 0.03, "f_c": 0.05}

#: property → the meso parameter that controls it (f_c: ``F_C_KNOBS``, see calibrate(f_c_knob=…))
KNOBS = {"E": "E_m", "nu": "alpha", "f_t": "sigma_t", "G_F": "G_t", "f_c": "sigma_s"}

#: the f_c knobs and their measured log sensitivities (docs/calibration.md "f_c: which knob": small specimens,
#: seed 1, each × 1.3 alone; f_c = the glued cube's first peak, f_t = the dogbone's): knob → {prop: d ln p/d ln k}.
#: "sigma_s" (the default since that study): the shear strength σ_s of the facet law, with G_s ∝ σ_s² so that
#: ℓ_s^cr = 2αE G_s/σ_s² and K_s/K_t of eq. (13) stay (``with_sigma_s``; σ_s × 1.3 with G_s fixed makes
#: K_s ≥ K_t for half the struts); "sigma_c" and "K_c" (the cap, eq. (11)) move the first peak weakly.
F_C_KNOBS = {"sigma_s": {"f_c": F_C_PER_SIGMA_S, "f_t": 0.01}, "sigma_c": {"f_c": 0.27, "f_t": 0.0},
             "K_c": {"f_c": 0.11, "f_t": 0.0}}

#: with σ_s, σ_c following σ_t (f_c knob "sigma_s" given separately): d ln f_c / d ln σ_t (same study):
#: ``F_C_PER_SIGMA_T``, imported from csl_fem.lattice.material (CSLMaterial.for_targets uses the same scalings)

#: a candidate material whose snap-back guard would weaken more than this fraction of the struts is refused
SNAPBACK_MAX_FRACTION = 0.01

#: the largest step of one parameter per iteration (factor)
MAX_STEP = 3.0

#: the [mix] keys a scene accepts (docs/scenes.md) that a MixDesign carries
_MIX_FIELDS = ("sizes", "fractions", "fuller_exponent", "cement_content", "water_cement_ratio",
               "aggregate_cement_ratio", "aggregate_density", "air_content")


class CalibrationError(InputError):
    """A target the calibration cannot reach (the message names the target and why)."""


# =================================================================================================
# measuring a material
# =================================================================================================
def _tests_for(props, f_t_test):
    tests = []
    for p in props:
        t = {"E": "elastic", "nu": "elastic", "f_t": F_T_TESTS[f_t_test][0], "G_F": "fracture",
             "f_c": "compression"}[p]
        if t not in tests:
            tests.append(t)
    return [t for t in mt.TESTS if t in tests]


def _value(prop, test_out, f_t_test):
    if prop == "E":
        return test_out["elastic"]["E_GPa"] * 1e3
    if prop == "nu":
        return test_out["elastic"]["nu"]
    if prop == "f_t":
        t, k, _ = F_T_TESTS[f_t_test]
        return test_out[t][k]
    if prop == "G_F":
        return test_out["fracture"]["G_F_N_per_m"] * 1e-3
    if prop == "f_c":
        return test_out["compression"]["f_c_MPa"]
    raise KeyError(prop)


@one_blas_thread
def measure(material: CSLMaterial, props=("E", "f_t", "G_F"), mix: MixDesign | None = None, seeds=(1,),
            specimens: dict | None = None, f_t_test: str = DEFAULT_F_T_TEST, bar=None, keep_results=False) -> dict:
    """Measure the macroscopic properties ``props`` (keys of PROPERTIES) of ``material`` with the model's own
    tests on the given seeds. ``specimens``: ``material_tests.FULL`` (default, the standard specimens) or
    ``SMOKE``. ``f_t_test``: the definition of f_t (``F_T_TESTS``; default ``DEFAULT_F_T_TEST`` = "dogbone").
    Every failure test runs until softening is established (``SOFTEN``).

    Returns ``{"values": {prop: [per seed]}, "mean": {prop}, "sd": {prop}, "runs": [{seed, test, …}],
    "wall_s"}``; E, f_t, f_c in MPa, G_F in N/mm.
    """
    from .validate import choice
    choice("--f-t-test", f_t_test, tuple(F_T_TESTS))
    specimens = mt.FULL if specimens is None else specimens
    tests = _tests_for(props, f_t_test)
    t0 = time.perf_counter()
    values = {p: [] for p in props}
    runs = []
    for s in seeds:
        outs = {}
        for t in tests:
            cfg = mt.specimen_cfg(specimens, t)
            kw = {}
            if t in SOFTEN:
                kw["soften_to"] = SOFTEN[t]
                cfg["d_max"] = cfg["d_max"] * D_MAX_CEILING[t]
            if t == "compression":
                kw["lateral"] = "fixed"
            # each its own serial run: calibration is not MPI-aware (and may fork workers), so never the
            # distributed lattice even under mpirun
            o, _ = mt.RUNNERS[t](int(s), cfg, material, mix=mix, lattice_mpi="replicated", **kw)
            outs[t] = o
            runs.append({"seed": int(s), "test": t, "wall_s": o["wall_s"], "n_steps": o["n_steps"],
                         "n_struts": o["n_struts"], "energy_balance_error": o["energy_balance_error"],
                         **{k: o[k] for k in ("softening_established", "d_final_mm", "n_extensions",
                                              "soften_to", "F_end_over_peak", "peak_reached", "elastic_ends_mm",
                                              "crack_band_center_mm", "damage_work_near_ends_fraction")
                            if k in o}})
            if keep_results:
                runs[-1]["result"] = o
            if bar is not None:
                bar.update(1)
        for p in props:
            values[p].append(float(_value(p, outs, f_t_test)))
    mean = {p: float(np.mean(v)) for p, v in values.items()}
    sd = {p: (float(np.std(v, ddof=1)) if len(v) > 1 else 0.0) for p, v in values.items()}
    return {"values": values, "mean": mean, "sd": sd, "runs": runs, "wall_s": time.perf_counter() - t0}


# =================================================================================================
# checks of targets and candidates
# =================================================================================================
def check_targets(targets):
    """Refuse bad targets before computing ({prop: value}; E, f_t, f_c MPa > 0, G_F N/mm > 0, ν in (0, 0.25)); warn
    outside the ordinary range of concrete and refuse what no concrete has (csl_fem.plausible)."""
    from .validate import number
    for k, v in targets.items():
        if k == "nu":
            if not 0.0 < number("--nu", v) < 0.25:
                raise _nu_error(float(v), "it lies outside (0, 0.25)")
        else:
            number(f"--{k.replace('_', '-')}", v, lo=0.0, lo_open=True, unit=PROPERTIES[k][0])
    from . import plausible
    plausible.check_targets(targets)       # ordinary-concrete ranges (unit slips), f_t < f_c


def _nu_error(nu, what):
    return CalibrationError(
        f"--nu = {nu:g} cannot be reached: {what}. The lattice's Poisson ratio is set by α (E_T = αE) alone: "
        "ν ≈ (1 − α)/(4 + α) (affine estimate; the relaxed lattice gives ≈ 10 % more), from ≈ 0 at α = 1 to below "
        "0.25 as α → 0; valid α: (0, 1]")


def snapback_check(material: CSLMaterial, meso, targets=None, G_F_per_G_t=None, limit=None) -> dict:
    """The snap-back guard on ``meso``'s struts for ``material`` (csl_fem.lattice.material.strut_constants): the
    fraction of struts whose strengths it would scale down (ℓ^cr < 2ℓ). Raises CalibrationError naming G_F if it
    exceeds ``limit`` (default SNAPBACK_MAX_FRACTION) or if eq. (13) is undefined (K_s ≥ K_t), with the smallest
    G_t (and G_F, if the ratio G_F/G_t is given) that keeps the guard below SNAPBACK_MAX_FRACTION."""
    limit = SNAPBACK_MAX_FRACTION if limit is None else limit
    length, la, lm = meso.length, meso.l_a, meso.l_m
    E = length / (la / material.E_a + lm / material.E_m)
    # guarded ratio ℓ^cr/ℓ is proportional to G_t (with G_s/G_t fixed): the G_t at which a fraction q is guarded
    r = np.minimum(material.lt_cr(E), material.ls_cr(E)) / length / material.G_t
    G_t_min = 2.0 / float(np.quantile(r, SNAPBACK_MAX_FRACTION))
    try:
        _, rep = strut_constants(material, length, la, lm, return_report=True)
        frac = rep["n_treated"] / rep["n_struts"]
        err = None
    except ValueError as e:
        frac, err = 1.0, str(e)
    info = {"guarded_fraction": float(frac), "G_t_min": G_t_min, "longest_strut_mm": float(length.max())}
    if frac > limit:
        gf = "" if G_F_per_G_t is None else \
            f" (G_F ≳ {G_t_min * G_F_per_G_t:.4g} N/mm = {G_t_min * G_F_per_G_t * 1e3:.3g} N/m)"
        tgt = "" if not targets or "G_F" not in targets else \
            f"--G-F = {targets['G_F']:g} N/mm with --f-t = {targets['f_t']:g} MPa"
        raise CalibrationError(
            f"{tgt or 'G_F'} cannot be reached: it needs G_t = {material.G_t:.4g} N/mm with "
            f"σ_t = {material.sigma_t:.4g} MPa, whose characteristic length ℓ_t^cr = 2 E G_t/σ_t² = "
            f"{material.lt_cr():.3g} mm (matrix E) is below "
            f"twice the length of {100 * frac:.1f} % of the struts of this mix (longest {length.max():.3g} mm): the "
            f"snap-back guard would weaken them (limit {100 * limit:g} %), so f_t and G_F cannot both "
            f"be met. The smallest reachable value with this f_t and mix is about G_t = {G_t_min:.4g} N/mm{gf}; a "
            "finer mix (smaller d_a) allows a more brittle concrete" + (f" ({err})" if err else ""))
    return info


# =================================================================================================
# material file
# =================================================================================================
def link_notes(material: CSLMaterial, span: float = 2.0) -> list:
    """Notes on linked ratios (docs/constitutive.md §8) that a calibration pushed more than a factor ``span`` away
    from their Section 6 link (e.g. σ_s below σ_t for a low f_c target): not an error — the user should know."""
    out = []
    for lk, info in material.links().items():
        if not info["follows"] and not (1.0 / span <= info["ratio"] / info["factor"] <= span):
            out.append(f"note: the calibrated {lk}/{info['source']} = {info['ratio']:.3g} is far from the Section 6 "
                       f"link {info['factor']:g} ({lk} = {getattr(material, lk):.4g}, {info['source']} = "
                       f"{getattr(material, info['source']):.4g}); check that the targets (e.g. f_c on the "
                       "specimens it was measured on, docs/calibration.md) are what you meant")
    return out


def mix_table(mix: MixDesign | None) -> dict:
    """The scene [mix] table (docs/scenes.md) of a MixDesign: sizes, fractions (if given), the mix fields."""
    mix = MixDesign() if mix is None else mix
    out = {}
    for k in _MIX_FIELDS:
        v = getattr(mix, k)
        if v is None:
            continue
        out[k] = [float(x) for x in v] if isinstance(v, (tuple, list)) else float(v)
    return out


def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        v = float(v)
        if not math.isfinite(v):
            return '"nan"' if math.isnan(v) else ('"inf"' if v > 0 else '"-inf"')
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if v is None:
        return '"none"'
    raise TypeError(f"cannot write {v!r} to TOML")


def _toml(doc: dict, comments: dict | None = None) -> str:
    lines = []
    comments = comments or {}

    def table(name, d):
        scal = {k: v for k, v in d.items() if not isinstance(v, dict)}
        sub = {k: v for k, v in d.items() if isinstance(v, dict)}
        if scal or not sub:
            if name in comments:
                lines.append(f"# {comments[name]}")
            lines.append(f"[{name}]")
            for k, v in scal.items():
                lines.append(f"{k} = {_toml_value(v)}")
            lines.append("")
        for k, v in sub.items():
            table(f"{name}.{k}", v)

    top = {k: v for k, v in doc.items() if not isinstance(v, dict)}
    for k, v in top.items():
        lines.append(f"{k} = {_toml_value(v)}")
    if top:
        lines.append("")
    for k, v in doc.items():
        if isinstance(v, dict):
            table(k, v)
    return "\n".join(lines)


def write_material_file(path: str, summary: dict) -> str:
    """Write the material file (TOML) of a calibration summary: ``[parameters]`` (every CSLMaterial field: what
    a scene's ``[material] file = …`` reads), ``[mix]`` (the scene [mix] keys), ``[targets]``, ``[achieved.<prop>]``
    (mean, sd over the confirmation seeds), ``[calibration]`` (f_t test and its definition, specimens, seeds,
    converged, iterations, command, code version, date, wall time), ``[links]``, ``[units]``. Atomic."""
    from .io import atomic
    doc = {
        "parameters": dict(summary["parameters"]),
        "mix": dict(summary["mix"]),
        "targets": {k: v for k, v in summary["targets"].items()},
        "achieved": {k: {"mean": v["mean"], "sd": v["sd"], "rel_error": v["rel_error"]}
                     for k, v in summary["achieved"].items()},
        "calibration": {k: summary[k] for k in ("f_t_test", "f_t_definition", "f_t_elastic_ends_mm", "f_c_knob",
                                                 "f_c_definition", "specimens",
                                                 "seeds", "converged", "command", "code_version", "date", "wall_s")
                        if k in summary},
        "links": {k: {"source": v[0], "factor": v[1]} for k, v in LINKS.items()},
        "units": {"stress": "MPa", "modulus": "MPa", "fracture_energy": "N/mm", "density": "tonne/mm^3",
                  "length": "mm"},
    }
    doc["calibration"]["iterations"] = len(summary["iterations"])
    doc["calibration"]["messages"] = list(summary.get("messages", []))
    doc["calibration"]["soften_to"] = dict(SOFTEN)
    head = ("# csl-fem material file, written by csl-fem calibrate (docs/calibration.md).\n"
            "# Units: N, mm, s, tonne (stresses and moduli MPa, fracture energies N/mm, density tonne/mm^3).\n"
            "# A scene reads [parameters] with  [material] file = \"<this file>\"  (docs/scenes.md); the mix the\n"
            "# parameters were calibrated for is [mix] (paste it into the scene's [mix]).\n")
    text = head + _toml(doc, comments={
        "parameters": "CSLMaterial fields (csl_fem.lattice.material), every one written out",
        "mix": "MixDesign (csl_fem.geometry.sieve) the parameters belong to; the scene [mix] keys",
        "targets": "the targets asked for (E, f_t, f_c MPa; G_F N/mm; nu -)",
        "calibration": "how the parameters were identified"})
    with atomic.atomic_open(path, "w") as f:
        f.write(text)
    return path


def unconverged_path(path: str) -> str:
    """Where an unconverged calibration writes its material file: ``m.toml`` → ``m.unconverged.toml``."""
    stem, ext = os.path.splitext(os.fspath(path))
    return f"{stem}.unconverged{ext or '.toml'}"


def read_material_file(path: str) -> CSLMaterial:
    """The CSLMaterial of a material file's ``[parameters]`` table."""
    import tomllib
    try:
        with open(path, "rb") as f:
            doc = tomllib.load(f)
    except OSError as e:
        raise InputError(f"material file {path!r} cannot be read: {e.strerror or e}") from None
    except tomllib.TOMLDecodeError as e:
        raise InputError(f"material file {path!r} is not valid TOML: {e}") from None
    if "parameters" not in doc:
        raise InputError(f"{path!r} has no [parameters] table: not a csl-fem material file")
    return CSLMaterial(**doc["parameters"])


# =================================================================================================
# the calibration
# =================================================================================================
def _git_version():
    import subprocess
    try:
        here = os.path.dirname(os.path.abspath(__file__))
        r = subprocess.run(["git", "describe", "--always", "--dirty"], cwd=here, capture_output=True, text=True,
                           timeout=10)
        return r.stdout.strip() or None
    except Exception:  # noqa: BLE001 - informational only
        return None


def with_sigma_s(material: CSLMaterial, sigma_s: float) -> CSLMaterial:
    """``material`` with the facet shear strength σ_s [MPa] set and G_s [N/mm] scaled by (σ_s/σ_s,old)², so that
    the shear characteristic length ℓ_s^cr = 2αE G_s/σ_s² (and K_s/K_t, hence n_t, of eq. (13)) stay as they were:
    the f_c knob "sigma_s" (``F_C_KNOBS``). Raises CalibrationError naming σ_s if the CSL law refuses it (e.g.
    σ_s ≤ μσ_t or σ_s ≥ βσ_c, paper eqs. (7)–(11))."""
    from .validate import number
    sigma_s = number("sigma_s", sigma_s, lo=0.0, lo_open=True, unit="MPa")
    try:
        return dataclasses.replace(material, sigma_s=float(sigma_s),
                                   G_s=material.G_s * (float(sigma_s) / material.sigma_s) ** 2)
    except ValueError as e:
        raise CalibrationError(f"sigma_s = {sigma_s:g} MPa (the f_c knob) is refused by the CSL law: {e}") from None


def _initial_jacobian(props, knobs, alpha):
    J = np.zeros((len(props), len(knobs)))
    for i, p in enumerate(props):
        for j, k in enumerate(knobs):
            if KNOBS.get(p) == k and p != "f_c":
                J[i, j] = 1.0
            if k in F_C_KNOBS and "f_c" in props and knobs[props.index("f_c")] == k:
                J[i, j] = F_C_KNOBS[k].get(p, 0.0)      # the f_c knob's column: the measured sensitivities
    if "f_c" in props and "sigma_t" in knobs:
        # σ_t moves f_c too (F_C_PER_SIGMA_T with σ_s, σ_c following it); a knob linked to σ_t (σ_s, σ_c) is
        # held at its own value, so its share is removed from σ_t's column (and from f_t's for σ_s)
        k = knobs[props.index("f_c")]
        linked_to_sigma_t = k in ("sigma_s", "sigma_c")
        J[props.index("f_c"), knobs.index("sigma_t")] = F_C_PER_SIGMA_T - (F_C_KNOBS[k]["f_c"]
                                                                             if linked_to_sigma_t else 0.0)
        if linked_to_sigma_t:
            J[props.index("f_t"), knobs.index("sigma_t")] = 1.0 - F_C_KNOBS[k]["f_t"]
    if "alpha" in knobs:
        j = knobs.index("alpha")
        a = alpha
        if "nu" in props:
            J[props.index("nu"), j] = a * (-1.0 / (1.0 - a) - 1.0 / (4.0 + a)) if a < 1 else -1.0
        if "E" in props:
            J[props.index("E"), j] = a * (3.0 / (2.0 + 3.0 * a) - 1.0 / (4.0 + a))
    return J


@one_blas_thread
def calibrate(E, f_t, G_F, f_c=None, nu=None, mix: MixDesign | None = None, seeds=(1, 2, 3), smoke=False,
              specimens: dict | None = None, f_t_test=DEFAULT_F_T_TEST, start: CSLMaterial | None = None,
              f_c_knob="sigma_s", time_budget=None, max_iter=8, tol=None, out=None, json_path=None,
              progress=True, command=None, verbose=False, workers=1) -> dict:
    """Identify the meso parameters for the targets E [MPa], f_t [MPa], G_F [N/mm] (and f_c [MPa], ν [-]).

    mix : MixDesign (default: the Section 6 mix) — the parameters belong to it (a change of mix needs a new
        calibration: moving to d_a = 8 mm lowered E by 19 % at the same parameters).
    seeds : the confirmation seeds (phase 2); phase 1 iterates on ``seeds[0]``.
    smoke : the tiny SMOKE specimens (seconds; for CI — the properties then belong to those specimens).
    specimens : "standard" (``material_tests.FULL``, the default), "small" (``SMALL``: half size, ≈ 1/16 of the
        cost; the properties are those of the small specimens), "smoke", or a table like ``FULL`` (overrides
        ``smoke``).
    f_t_test : which test defines f_t (``F_T_TESTS``): "dogbone" (default: the interior strength of the prism with
        elastic ends — issue 15's definition of the material's tensile strength), "prism" (the glued prism, the
        definition before issue 15) or "notched-cylinder"; recorded (with its definition) in the file and JSON.
    start : the starting parameters (default: the Section 6 set, ``CSLMaterial()``); its linked ratios are kept.
    f_c_knob : the parameter that moves f_c (``F_C_KNOBS``): "sigma_s" (default: the facet shear strength, G_s
        following so that ℓ_s^cr stays, ``with_sigma_s``; d ln f_c/d ln σ_s ≈ 0.8), "sigma_c" or "K_c" (the cap
        of eq. (11): ≈ 0.27 and 0.11 — weak handles, docs/calibration.md "f_c: which knob"). Without an f_c
        target σ_s, σ_c follow σ_t. The cross-sensitivities (f_t and f_c both react to σ_t and σ_s) are in the
        initial Jacobian and updated by Broyden's rule.
    time_budget : seconds; no new evaluation starts when the last one's cost would exceed it (converged False).
    max_iter : evaluations at most (both phases together). tol : {prop: relative tolerance} (default ``TOL``).
    out : path of the material file (TOML) to write; json_path : path of the summary JSON.
    workers : processes for the seeds of a phase-2 evaluation (default 1; e.g. 2 on two cores); the results are
        the same bit for bit, only the wall time changes.

    Returns the summary dict: ``targets``, ``achieved`` ({prop: {mean, sd, rel_error, values}}), ``parameters``
    (every CSLMaterial field), ``iterations`` (per evaluation: phase, seeds, parameters of the knobs, measured,
    relative errors, wall), ``converged``, ``wall_s``, ``f_t_test``, ``specimens``, ``mix``, ``messages``,
    ``softening`` (per test: the fraction run to and whether every run reached it), with "dogbone"
    ``f_t_elastic_ends_mm`` (the elastic end layers of its runs, mm). Raises CalibrationError for a
    target that cannot be reached (snap-back limit of G_F, ν outside what α allows, a parameter out of range).
    """
    t0 = time.perf_counter()
    from .validate import choice, number
    from .validate import seed as seed_value
    choice("--f-t-test", f_t_test, tuple(F_T_TESTS))
    choice("f_c_knob", f_c_knob, tuple(F_C_KNOBS))
    targets = {"E": E, "f_t": f_t, "G_F": G_F}
    if f_c is not None:
        targets["f_c"] = f_c
    if nu is not None:
        targets["nu"] = nu
    check_targets(targets)
    targets = {k: float(v) for k, v in targets.items()}
    seeds = [seed_value("--seeds", s) for s in seeds]
    if not seeds or len(set(seeds)) != len(seeds):
        raise InputError(f"--seeds {seeds}: give one or more different seeds")
    if time_budget is not None:
        number("--time-budget", time_budget, lo=0.0, lo_open=True, unit="s")
    max_iter = number("max_iter", max_iter, lo=1, integer=True)
    workers = number("--workers", workers, lo=1, integer=True)
    tol = dict(TOL, **(tol or {}))
    if isinstance(specimens, str):
        choice("--specimens", specimens, tuple(mt.SPECIMEN_SETS))
        specimens = mt.SPECIMEN_SETS[specimens]
    specimens = specimens if specimens is not None else (mt.SMOKE if smoke else mt.FULL)
    spec_name = next((k for k, v in mt.SPECIMEN_SETS.items() if v is specimens), "custom")
    mix = MixDesign() if mix is None else mix
    start = CSLMaterial() if start is None else start
    props = [p for p in ("E", "nu", "f_t", "G_F", "f_c") if p in targets]
    knobs = [KNOBS[p] if p != "f_c" else f_c_knob for p in props]
    y_star = np.log([targets[p] for p in props])
    J = _initial_jacobian(props, knobs, start.alpha)

    # the dogbone's elastic end layers (d_a of the mix) must leave half the prism free to crack: checked here, before
    # any simulation, with what to do instead
    if "f_t" in props and f_t_test == "dogbone":
        tcfg = specimens.get("tension", {})
        e_end = float(tcfg.get("elastic_ends", mix.da))
        Lz = float(tcfg.get("size", (0.0, 0.0, float("inf")))[2])
        if e_end > Lz / 4:
            raise CalibrationError(
                f"--f-t: the dogbone test (--f-t-test dogbone) keeps the struts within d_a = {e_end:g} mm of each "
                f"platen elastic, more than a quarter of the {spec_name} tension prism's length ({Lz:g} mm), so the "
                f"prism cannot crack in its interior; use larger specimens (--specimens small: "
                f"{mt.SPECIMEN_SETS['small']['tension']['size'][2]:g} "
                f"mm, standard: {mt.SPECIMEN_SETS['standard']['tension']['size'][2]:g} mm) or another definition "
                "(--f-t-test notched-cylinder or prism, docs/calibration.md \"Which f_t?\")")

    # a lattice of this mix for the snap-back check (a cube of 5 d_a, seed 1; seconds)
    from .geometry.mesostructure import GenerationOptions, generate
    from .geometry.shapes import Box
    L = float(min(50.0, 5.0 * mix.da)) if spec_name == "smoke" else 5.0 * mix.da
    meso_chk = generate(Box((L, L, L)), mix=mix, options=GenerationOptions(seed=int(seeds[0])))

    # before any simulation: the first estimate by the scalings (CSLMaterial.for_targets) must not be far inside
    # the snap-back limit (10 × the limit of the iterations, which check every candidate with the measured G_F/G_t)
    est = CSLMaterial.for_targets(f_t=targets["f_t"], G_F=targets["G_F"], base=start, f_t_test=f_t_test)
    try:
        snapback_check(est, meso_chk, targets, SECTION6_PROPERTIES["G_F"] / CSLMaterial().G_t,
                       limit=10 * SNAPBACK_MAX_FRACTION)
    except CalibrationError as e:
        raise CalibrationError(f"(first estimate, before any simulation) {e}") from None

    x0 = np.log([getattr(start, k) for k in knobs])

    def material_of(x):
        if np.array_equal(x, x0):
            return start                  # exactly the start (exp(log(v)) need not be v)
        kw = {k: float(math.exp(v)) for k, v in zip(knobs, x)}
        if "alpha" in kw and not (0.0 < kw["alpha"] <= 1.0):
            raise _nu_error(targets["nu"], f"it needs α = {kw['alpha']:.3g}, outside (0, 1]")
        try:
            if "f_c" in targets and f_c_knob == "sigma_s":
                # σ_s literal, G_s ∝ σ_s² on top of its link to G_t (ℓ_s^cr of the start kept)
                rest = {k: v for k, v in kw.items() if k != "sigma_s"}
                try:
                    return with_sigma_s(start.rederived(**rest), kw["sigma_s"])
                except CalibrationError as e:
                    raise CalibrationError(
                        f"--f-c = {targets['f_c']:g} MPa cannot be reached with the f_c knob sigma_s (with the other "
                        f"targets {({k: v for k, v in targets.items() if k != 'f_c'})}): the iteration needs the meso "
                        f"parameters {kw}, and {e}") from None
            return start.rederived(**kw)
        except CalibrationError:
            raise
        except ValueError as e:
            raise CalibrationError(f"the targets {targets} lead to meso parameters {kw} that the CSL law refuses: "
                                   f"{e}") from None

    memo = {}   # (parameters, seed) → one seed's measurement (the phase-2 confirmation reuses seed 1's)

    def evaluate(x, mat, use):
        vals, runs, wall, n_new = {p: [] for p in props}, [], 0.0, 0
        xk = tuple(float(v) for v in x)
        todo = [int(s) for s in use if (xk, int(s)) not in memo]
        if workers > 1 and len(todo) > 1:
            # independent seeds in separate processes (spawned: a fresh interpreter each; the runs are the same
            # bit for bit as in this process); wall = the elapsed time of the parallel batch
            import concurrent.futures as cf
            import multiprocessing as mp
            tw = time.perf_counter()
            with cf.ProcessPoolExecutor(max_workers=min(workers, len(todo)),
                                        mp_context=mp.get_context("spawn")) as ex:
                futs = {ex.submit(measure, mat, props, mix, (s,), specimens, f_t_test): s for s in todo}
                for f in cf.as_completed(futs):
                    memo[(xk, futs[f])] = f.result()
                    bar.update(n_tests1)
            wall += time.perf_counter() - tw
            n_new += len(todo)
        for s in use:
            key = (xk, int(s))
            if key not in memo:
                memo[key] = measure(mat, props, mix=mix, seeds=(s,), specimens=specimens, f_t_test=f_t_test,
                                    bar=bar)
                wall += memo[key]["wall_s"]
                n_new += 1
            r = memo[key]
            for p in props:
                vals[p] += r["values"][p]
            runs += r["runs"]
        mean = {p: float(np.mean(v)) for p, v in vals.items()}
        sd = {p: (float(np.std(v, ddof=1)) if len(v) > 1 else 0.0) for p, v in vals.items()}
        return {"values": vals, "mean": mean, "sd": sd, "runs": runs, "wall_s": wall, "n_new": n_new}

    x = x0.copy()
    iterations, messages = [], []
    ratio_GF = None
    n_tests1 = len(_tests_for(props, f_t_test))
    from tqdm import tqdm
    bar = tqdm(total=n_tests1 * (2 + len(seeds)), desc="csl-fem calibrate", unit="test", disable=not progress,
               dynamic_ncols=True, file=sys.stderr)
    phase, converged, last_cost_per_seed = 1, False, None
    x_prev = y_prev = None
    achieved = None
    try:
        for it in range(max_iter):
            mat = material_of(x)
            chk = snapback_check(mat, meso_chk, targets, ratio_GF)
            use = seeds[:1] if phase == 1 else seeds
            if time_budget is not None and last_cost_per_seed is not None and \
                    time.perf_counter() - t0 + last_cost_per_seed * len(use) > time_budget:
                messages.append(f"time budget {time_budget:g} s reached before evaluation {it + 1} "
                                f"({last_cost_per_seed * len(use):.0f} s more needed): not converged")
                break
            if bar.total < bar.n + n_tests1 * len(use):
                bar.total = bar.n + n_tests1 * len(use)
                bar.refresh()
            m = evaluate(x, mat, use)
            if m["n_new"]:
                last_cost_per_seed = m["wall_s"] / m["n_new"]
            y = np.log([m["mean"][p] for p in props])
            rel = {p: float(m["mean"][p] / targets[p] - 1.0) for p in props}
            ratio_GF = m["mean"]["G_F"] / mat.G_t
            soft = [r for r in m["runs"] if r.get("softening_established") is False]
            rec = {"iteration": it + 1, "phase": phase, "seeds": [int(s) for s in use],
                   "parameters": {k: getattr(mat, k) for k in sorted(set(knobs) | {lk for lk in LINKS})},
                   "measured": m["mean"], "sd": m["sd"], "values": m["values"], "rel_error": rel,
                   "snapback_guarded_fraction": chk["guarded_fraction"], "wall_s": m["wall_s"],
                   "runs": m["runs"]}
            iterations.append(rec)
            bar.set_postfix_str(f"it {it + 1} (phase {phase}): " +
                                " ".join(f"{p} {100 * rel[p]:+.1f}%" for p in props))
            if verbose:
                print(f"[calibrate] evaluation {it + 1} (phase {phase}, seeds {use}): " +
                      ", ".join(f"{p} = {m['mean'][p]:.5g} ({100 * rel[p]:+.2f} %)" for p in props) +
                      f"; {m['wall_s']:.1f} s", file=sys.stderr, flush=True)
            if soft:
                messages.append(f"evaluation {it + 1}: softening not established in {len(soft)} run(s) "
                                f"({[(r['seed'], r['test']) for r in soft]}): those strengths are lower bounds")
            within = all(abs(rel[p]) <= (tol[p] if phase == 2 or len(seeds) == 1 else 2 * tol[p]) for p in props)
            if x_prev is not None:
                dx, dy = x - x_prev, y - y_prev
                if float(dx @ dx) > 0:
                    J = J + np.outer(dy - J @ dx, dx) / float(dx @ dx)
            if within:
                if phase == 2 or len(seeds) == 1:
                    converged, achieved = not soft, (m, mat)
                    break
                phase = 2   # confirm on all seeds at the same parameters (seed 1 rerun: bit-identical)
                x_prev, y_prev = None, None
                continue
            achieved = (m, mat)
            try:
                step = np.linalg.solve(J, y_star - y)
            except np.linalg.LinAlgError:
                step = (y_star - y) / np.maximum(np.abs(np.diag(J)), 1e-3)
            step = np.clip(step, -math.log(MAX_STEP), math.log(MAX_STEP))
            if "alpha" in knobs:
                j = knobs.index("alpha")
                a_new = math.exp(x[j] + step[j])
                if a_new > 1.0:
                    if math.exp(x[j]) >= 1.0 - 1e-12:
                        raise _nu_error(targets["nu"], f"α = 1 (the largest) already gives ν = "
                                        f"{m['mean']['nu']:.4g}")
                    step[j] = -x[j]   # α = 1
                elif a_new < 0.02:
                    raise _nu_error(targets["nu"], f"it needs α ≈ {a_new:.3g} (ν = {m['mean']['nu']:.4g} at "
                                    f"α = {math.exp(x[j]):.3g})")
            x_prev, y_prev = x.copy(), y.copy()
            x = x + step
        else:
            messages.append(f"not converged after {max_iter} evaluations")
    finally:
        bar.close()
    if achieved is None:
        raise CalibrationError(f"no evaluation ran within --time-budget = {time_budget} s")
    m, mat = achieved
    if not converged:
        off = {p: round(100 * (m["mean"][p] / targets[p] - 1), 2) for p in props
               if abs(m["mean"][p] / targets[p] - 1) > tol[p]}
        messages.append(f"not converged: properties off (per cent) {off}; achieved = the last evaluation "
                        f"(seeds {iterations[-1]['seeds']})")
    messages += link_notes(mat)
    if spec_name == "smoke":
        messages.append("note: smoke specimens (a 40 mm cube, a 40 x 40 x 60 mm prism, a Ø40 mm cylinder): for trying "
                        "the command; calibrate a concrete on --specimens small or standard")
    summary = {
        "targets": targets,
        "units": {p: PROPERTIES[p][0] for p in props},
        "achieved": {p: {"mean": m["mean"][p], "sd": m["sd"][p], "rel_error": m["mean"][p] / targets[p] - 1.0,
                         "values": m["values"][p], "tolerance": tol[p]} for p in props},
        "parameters": {f.name: getattr(mat, f.name) for f in dataclasses.fields(mat)},
        "start": {f.name: getattr(start, f.name) for f in dataclasses.fields(start)},
        "knobs": dict(zip(props, knobs)),
        "iterations": iterations,
        "converged": bool(converged),
        "confirmation_seeds": iterations[-1]["seeds"] if iterations else [],
        "seeds": [int(s) for s in seeds],
        "f_t_test": f_t_test,
        "f_t_definition": F_T_TESTS[f_t_test][2],
        **({"f_c_knob": f_c_knob, "f_c_definition": PROPERTIES["f_c"][1]} if "f_c" in targets else {}),
        **({"f_t_elastic_ends_mm": sorted({r["elastic_ends_mm"] for r in iterations[-1]["runs"]
                                           if "elastic_ends_mm" in r})} if f_t_test == "dogbone" and iterations
           else {}),
        "specimens": spec_name,
        "specimen_table": specimens,
        "mix": mix_table(mix),
        "softening": {"soften_to": dict(SOFTEN), "d_max_ceiling_factor": dict(D_MAX_CEILING),
                      "established_in_every_run": all(r.get("softening_established", True)
                                                      for r in iterations[-1]["runs"]) if iterations else None},
        "messages": messages,
        "command": command,
        "code_version": _git_version(),
        "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "wall_s": time.perf_counter() - t0,
    }
    if out:
        if not converged:       # a file that does not meet its targets never takes the name a scene would load
            out = unconverged_path(out)
            messages.append(f"the material file is written as {out} (not converged): a scene loading it warns; "
                            "resume or re-run the calibration to get the file under its own name")
        write_material_file(out, summary)
        summary["material_file"] = os.path.abspath(out)
    if json_path:
        from .io import atomic
        atomic.write_json(json_path, summary)
    return summary


class _CallableModule(types.ModuleType):
    """``csl_fem.calibrate(...)`` calls :func:`calibrate` (the module is callable once imported)."""

    def __call__(self, *args, **kw):
        return calibrate(*args, **kw)


sys.modules[__name__].__class__ = _CallableModule


def round_trip(factors=None, seeds=(1, 2, 3), smoke=False, json_path=None, out=None, progress=True,
               verbose=False, with_f_c=False, f_c_factor=1.2, **kw) -> dict:
    """The round-trip check of docs/validation.md: a parameter set away from Section 6 (``CSLMaterial().scaled(
    **factors)``, default E_m × 1.15, σ_t × 1.2, G_t × 1.3, the linked ones following) is measured on ``seeds``
    (the targets: the means), then calibrated back starting from Section 6. Returns ``{"true_parameters",
    "factors", "measured" (the truth's mean, sd per property), "calibration" (the calibrate summary),
    "parameter_error" ({knob: calibrated/true − 1}), "target_error", "wall_s"}``; ``kw`` go to :func:`calibrate`
    (e.g. ``f_c``-free or ``nu`` targets are not added here). Units as in :func:`calibrate`.

    ``with_f_c``: f_c is a fourth target and the truth has the f_c knob (``kw["f_c_knob"]``, default "sigma_s")
    × ``f_c_factor`` on top of ``factors`` (for "sigma_s": σ_s = 3 σ_t,true × f_c_factor with G_s ∝ σ_s²,
    :func:`with_sigma_s`; for "sigma_c"/"K_c": that field × f_c_factor); ``parameter_error`` then also has the
    knob (and G_s for "sigma_s")."""
    t0 = time.perf_counter()
    factors = dict(E_m=1.15, sigma_t=1.2, G_t=1.3) if factors is None else dict(factors)
    true = CSLMaterial().scaled(**factors)
    if with_f_c:
        from .validate import choice, number
        knob = choice("f_c_knob", kw.get("f_c_knob", "sigma_s"), tuple(F_C_KNOBS))
        f_c_factor = number("f_c_factor", f_c_factor, lo=0.0, lo_open=True)
        true = with_sigma_s(true, true.sigma_s * f_c_factor) if knob == "sigma_s" else \
            dataclasses.replace(true, **{knob: getattr(true, knob) * f_c_factor})
    props = ("E", "f_t", "G_F") + (("f_c",) if with_f_c else ())
    specimens = kw.get("specimens")
    specimens = mt.SPECIMEN_SETS[specimens] if isinstance(specimens, str) else \
        (specimens if specimens is not None else (mt.SMOKE if smoke else mt.FULL))
    m = measure(true, props, mix=kw.get("mix"), seeds=seeds, specimens=specimens,
                f_t_test=kw.get("f_t_test", DEFAULT_F_T_TEST))
    if verbose:
        print(f"[round trip] truth {factors}: " + ", ".join(f"{p} = {m['mean'][p]:.5g} ± {m['sd'][p]:.2g}"
                                                           for p in props) + f" ({m['wall_s']:.0f} s)",
              file=sys.stderr, flush=True)
    res = calibrate(**{p: m["mean"][p] for p in props}, seeds=seeds, smoke=smoke, out=out, progress=progress,
                    verbose=verbose, **kw)
    perr = {k: res["parameters"][k] / getattr(true, k) - 1.0
            for k in list(res["knobs"].values()) + (["G_s"] if with_f_c and res["knobs"]["f_c"] == "sigma_s" else [])}
    doc = {"factors": factors, **({"f_c_knob": res["knobs"]["f_c"], "f_c_factor": f_c_factor} if with_f_c else {}),
           "true_parameters": {f.name: getattr(true, f.name) for f in dataclasses.fields(true)},
           "measured": {p: {"mean": m["mean"][p], "sd": m["sd"][p], "values": m["values"][p]} for p in props},
           "measure_wall_s": m["wall_s"], "calibration": res, "parameter_error": perr,
           "target_error": {p: v["rel_error"] for p, v in res["achieved"].items()},
           "wall_s": time.perf_counter() - t0}
    if json_path:
        from .io import atomic
        atomic.write_json(json_path, doc)
    return doc
