"""Four-point-shear test of Ballatore et al. (paper Section 6, Figs. 8–12) on the CSL lattice + a steel loading beam.

Units: N, mm, s, tonne (forces reported in kN where the name says so, energies N·mm).

Specimen (``csl_fem.geometry.shapes.four_point_shear_beam``): double-notched prism, x along the beam, y = depth D
(up), z = thickness b = 100 mm; span S = 4D, length L = S + 0.2D, notches 0.2D deep and 3 mm wide at mid-span
x_m = L/2, one cut from the bottom face (y = 0) and one from the top face (y = D).

Loading arrangement (antisymmetric about the notched section; docs/validation_four_point_shear.md has the sketch):

* top loading point 1 (F_1): x_1 = x_m − c/2 (next to the top notch)
* top loading point 2 (F_2): x_2 = x_m + S/2 (0.1D from the right end)
* bottom support A (inner): x_A = x_m + c/2 (next to the bottom notch)
* bottom support B (outer): x_B = x_m − S/2 (0.1D from the left end)

so that the bending moment vanishes at the notched section: F_1 c/2 = F_2 S/2 → F_2/F_1 = c/S (= 0.05 for c/D = 0.2,
0.1 for c/D = 0.4; the paper prints F_1/F_2 = c/S, but its numbers F_2 = 0.05 F_1 / 0.1 F_1 are F_2/F_1 = c/S).
The load is applied by a steel beam (condensed FE region, E = 200 GPa) resting on two steel rocker pads (triangular
prisms glued to the specimen's top face at x_1, x_2; pad 1 is hinged to the beam, pad 2 is a roller that transmits
only u_y) and pushed by the actuator through a hinge line (a knife edge across the thickness) at x_a, the lever point
F_1 (x_a − x_1) = F_2 (x_2 − x_a) → x_a = x_1 + (x_2 − x_1) c/(S + c) = x_m: the actuator sits exactly above the
notched section. The hinge line is displaced by (0, −δ(t), 0) (soft ramp, displacement control) and also holds the
assembly in x and z. Supports: steel rocker pads glued to the bottom face at x_A, x_B, standing on knife edges (only
u_y = 0: sliding, free rotation); in partial mode support B is a knife-edge line on the left elastic end. The beam,
the pads (and the right elastic end in partial mode) are condensed separately and assembled into one operator
(:func:`assemble_condensed`). docs/validation_four_point_shear.md explains why (glued strips upset the lever by 20 %,
a horizontally fixed pad 2 ties the loading points, rigid platens on lattice nodes punch out).

``--lattice full``: the whole specimen is lattice. ``--lattice partial``: lattice only in x_m ± a (``--zone``, default
a = D), elastic FE ends (condensed, E = --E-ends) outside; the right end carries pad 2, so it is assembled with the
steel beam and the pads into the same operator (pad 2's base and the end's top strip have identical structured
nodes; the shared DOFs are condensed out).

Outputs (``--out DIR``, per run ``DIR/D{D}_c{c/D}_{lattice}_seed{s}/``): ``curves.csv`` (t, δ, F, δ_1, F_1, δ_2, F_2,
support reactions, energies), ``history.csv`` (everything the solver records), PNGs ``F1_delta1.png``,
``F2_delta2.png``, ``F_delta.png``, ``energies.png`` (internal and dissipated energies, normal/tangential, kinetic:
paper Figs. 9c, 11), ``crack_map.png`` (peak and post-peak, plane x–y), ``crack_points.csv`` (the crack path: contact
points of cracked struts), ParaView ``damage_peak/struts.pvd``, ``damage_post_peak/struts.pvd`` and the time series
``struts.pvd`` (``--field-every``), and a summary JSON (``--json``).

Run::

    .venv/bin/python problems/four_point_shear.py --smoke --json /tmp/fps.json              # seconds (CI)
    NUMBA_NUM_THREADS=1 .venv/bin/python problems/four_point_shear.py --D 100 --c-over-D 0.2 --lattice full \\
        --seeds 1 2 3 --out out/fps --json out/fps/D100_c0.2.json

Speed/accuracy knobs (docs/speed_accuracy.md measures each on D = 100, c/D = 0.2): ``--lattice``/``--zone``,
``--d0`` (smallest aggregate size, :func:`mix_for_d0`), ``--dt-factor``, ``--periods-to-peak``/``--rate``,
``--mass-scale``, ``--damping-ratio``; the JSON records them under ``knobs``. A run that the solver's detector stops
(``InstabilityError``, e.g. ``--dt-factor`` > 1) exits with status 3 and writes the message into the JSON.

Installed module ``csl_fem.experiments.four_point_shear``
(``python -m csl_fem.experiments.four_point_shear`` runs the same); ``problems/four_point_shear.py`` is its thin
command-line wrapper.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import os
import sys
import tempfile
import time

import numpy as np

from csl_fem.experiments import lattice_mpi as lm
from csl_fem.io.atomic import atomic_open

__all__ = ["geometry", "build_scene", "run_one", "main", "assemble_condensed", "crack_analysis"]

#: thickness of all of Ballatore's specimens [mm]
THICKNESS = 100.0
#: smoke specimen: small D, thin, so that a run to failure takes seconds
SMOKE = dict(D=50.0, thickness=30.0)
#: default E, ν of the elastic FE ends in partial mode [MPa] (lattice interior 38.2 GPa, platen-measured 32.3 GPa,
#: benchmarks/results/calibration_elastic.json)
E_ENDS_DEFAULT = 35000.0
NU_ENDS_DEFAULT = 0.19
G_T = 0.03   # meso-level mode-I fracture energy [N/mm] (Section 6), the reference of the crack threshold


#: the Section 6 (Ballatore) grading: characteristic sizes [mm] and mass fractions (csl_fem.geometry.sieve.MixDesign)
SECTION6_SIZES = (4.75, 6.35, 10.0)
SECTION6_FRACTIONS = (0.05, 0.10, 0.16)
#: actuator displacements [mm] per 100 mm of depth D at which the dissipated energy is recorded (post-peak energy)
W_DELTA_GRID = (0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.4, 0.5)



def _savefig(fig, path, **kw):
    """``fig.savefig`` through a temporary name (csl_fem.io.atomic): a PNG is complete or absent."""
    from csl_fem.io.atomic import atomic_path
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=os.path.splitext(str(path))[1].lstrip(".") or "png", **kw)


def mix_for_d0(d0=None):
    """The Section 6 mix with the smallest lattice aggregate size d_0 [mm]: :func:`csl_fem.geometry.sieve.mix_for_d0`."""
    from csl_fem.geometry.sieve import mix_for_d0 as _mix
    return _mix(d0)


class StopRun(Exception):
    """Raised by the run monitor to end a run once the specimen has failed (the solver has no stop criterion)."""


# ------------------------------------------------------------------------------------------------ geometry
def geometry(D=100.0, c_over_D=0.2, thickness=THICKNESS, span_ratio=4.0, overhang=0.1, notch_ratio=0.2,
             notch_width=3.0, bearing_width=None, steel_height=None):
    """Positions [mm] of the loading points, supports and actuator (see the module docstring)."""
    D = float(D)
    S = span_ratio * D
    L = S + 2 * overhang * D
    c = float(c_over_D) * D
    xm = L / 2
    if not (notch_width / 2 < c / 2 < S / 2):
        raise ValueError(f"c/D = {c_over_D} gives loading points at x_m ± {c / 2:g} mm: they must lie outside the "
                         f"notch (half width {notch_width / 2:g} mm) and inside the span")
    wb = float(bearing_width) if bearing_width is not None else min(0.15 * D, c - 6.0)
    if not (c / 2 - wb / 2 > notch_width / 2):
        raise ValueError(f"bearing width {wb:g} mm: the strips at x_m ± {c / 2:g} mm would overlap the notch")
    x1, x2 = xm - c / 2, xm + S / 2
    xa = x1 + (x2 - x1) * c / (S + c)
    hs = float(steel_height) if steel_height is not None else max(40.0, 0.4 * D)
    hp = max(3.0, 0.6 * wb)
    return {"D": D, "S": S, "L": L, "b": float(thickness), "c": c, "c_over_D": float(c_over_D), "x_m": xm,
            "a0": notch_ratio * D, "notch_width": notch_width, "x_1": x1, "x_2": x2, "x_A": xm + c / 2,
            "x_B": xm - S / 2, "x_actuator": xa, "bearing_width": wb, "steel_height": hs, "pad_height": hp,
            "lever_ratio_F2_over_F1": (xa - x1) / (x2 - xa), "c_over_S": c / S,
            "ligament": D - 2 * notch_ratio * D}


# ----------------------------------------------------------------- gmsh builders, multi-block condensation
# (moved into the library: csl_fem.fe.gmsh_builders, csl_fem.fe.assembly; imported here for the old names)
from csl_fem.fe.assembly import assemble_condensed  # noqa: E402,F401
from csl_fem.fe.gmsh_builders import build_block_y, build_rocker_pad_y, build_steel_beam_y  # noqa: E402,F401
# the figures live in their own module (re-exported for the old names)
from csl_fem.experiments.fps_figures import compare_figures, crack_figure, energy_plot, replot  # noqa: E402,F401


# --------------------------------------------------------------------------------------------------- scene
def make_meso(geo, lattice="full", seed=1, zone=None, d0=None):
    """The meso-structure of the whole beam (``lattice="full"``) or of the zone x_m ± a (``"partial"``, a = zone,
    default D) with the smallest aggregate size ``d0`` (:func:`mix_for_d0`); sets geo["lattice"], geo["x_lattice"]."""
    from csl_fem.geometry.mesostructure import GenerationOptions, generate
    from csl_fem.geometry.shapes import Notch, NotchedPrism, SubRegion, four_point_shear_beam
    D, L, b, xm, wb = geo["D"], geo["L"], geo["b"], geo["x_m"], geo["bearing_width"]
    if lattice == "full":
        shape = four_point_shear_beam(D, thickness=b)
        x_lo, x_hi = 0.0, L
    elif lattice == "partial":
        a = float(zone) if zone is not None else D
        x_lo, x_hi = xm - a, xm + a
        need = max(abs(geo["x_1"] - xm), abs(geo["x_A"] - xm)) + wb / 2 + 10.0
        if a < need or x_lo < geo["x_B"] + 20.0 or x_hi > geo["x_2"] - 20.0:
            raise ValueError(f"lattice zone x_m ± {a:g} mm: it must contain bearing 1 and support A (a ≥ {need:g} mm) "
                             f"and leave ≥ 20 mm of FE end before support B / bearing 2 (a ≤ {geo['S'] / 2 - 20:g} mm)")
        base = NotchedPrism((2 * a, D, b), [Notch("y0", geo["a0"], a, geo["notch_width"], along="x"),
                                            Notch("y1", geo["a0"], a, geo["notch_width"], along="x")])
        shape = SubRegion(base, interfaces=("x0", "x1"), offset=(x_lo, 0.0, 0.0))
    else:
        raise ValueError(f"lattice = {lattice!r} is invalid: use 'full' or 'partial'")
    geo.update(lattice=lattice, x_lattice=(x_lo, x_hi))
    return generate(shape, mix=mix_for_d0(d0), options=GenerationOptions(seed=int(seed)))


def build_scene(D=100.0, c_over_D=0.2, lattice="full", seed=1, thickness=THICKNESS, zone=None, E_ends=None,
                nu_ends=None, material=None, lc_patch=5.0, lc_end=None, lc_interface=10.0, bearing_width=None,
                steel_height=None, d0=None, mass_scale=1.0):
    """Lattice (full specimen or central zone), model and FE regions. ``d0``: smallest aggregate size [mm] of the
    mix (:func:`mix_for_d0`, default the Section 6 mix, 4.75 mm); ``mass_scale``: factor on the lattice density
    (``build_model(mass_scale=...)``; the FE regions are massless anyway).

    Returns a dict: geo, meso, model, bcs (none: every support is an FE region), op (the assembled steel beam + pads
    [+ right end] operator; the actuator provider is made from it by :func:`_steel_provider`), fmap (its interface
    groups → lattice faces), providers (support pads [+ left end]), supports (their names), delta2_dofs / recover
    (δ_2 from the assembled operator), timing."""
    from csl_fem.fe.condensation import condense
    from csl_fem.fe.coupling import couple
    from csl_fem.fe.region import STEEL, ElasticRegionSpec, FERegion
    from csl_fem.lattice.model import build_model
    geo = geometry(D, c_over_D, thickness, bearing_width=bearing_width, steel_height=steel_height)
    D, L, b, xm, wb = geo["D"], geo["L"], geo["b"], geo["x_m"], geo["bearing_width"]
    t0 = time.perf_counter()
    meso = make_meso(geo, lattice, seed, zone, d0)
    x_lo, x_hi = geo["x_lattice"]
    model = build_model(meso, material, mass_scale=mass_scale)
    timing = {"lattice_s": time.perf_counter() - t0}
    t1 = time.perf_counter()

    # ---- steel beam on two rocker pads (hinges; pad 2 is a roller: it transmits only u_y), actuator hinge at x_a
    hs = geo["steel_height"]
    hp = geo["pad_height"]
    x0s = geo["x_1"] - wb / 2 - 10.0
    len_s = geo["x_2"] + wb / 2 + 10.0 - x0s
    lcp = min(lc_patch, wb / 2)
    div = (max(2, int(round(wb / lcp))), max(4, int(round(b / lc_patch))))
    n_line = div[1] + 1

    def cond(name, builder, inter, kin=(), comps=(0, 1, 2), **kw):
        spec = ElasticRegionSpec(name, builder, E=STEEL["E"], nu=STEEL["nu"], density=STEEL["density"],
                                 interface_groups=inter, kinematic_groups=kin, kinematic_components=comps,
                                 builder_kwargs=dict(kw, model_name=name))
        return spec, condense(FERegion(spec))
    parts = {}
    _, parts["steel"] = cond("steel", build_steel_beam_y, ("apex_1", "apex_2"), ("actuator",), length=len_s,
                             height=hs, thickness=b, x_apex=(geo["x_1"], geo["x_2"]), x_actuator=geo["x_actuator"],
                             origin=(x0s, D + hp, 0.0), lc=hs / 3.0, lc_patch=lc_patch, n_line=n_line)
    for i, xb in ((1, geo["x_1"]), (2, geo["x_2"])):
        _, parts[f"pad_{i}"] = cond(f"pad_{i}", build_rocker_pad_y, ("base", "apex"), x_center=xb, y_base=D, width=wb,
                                    height=hp, thickness=b, lc_patch=lc_patch, base_divisions=div, n_line=n_line)
    ties = [("steel", "apex_1", "pad_1", "apex", (0, 1, 2)), ("steel", "apex_2", "pad_2", "apex", (1,))]
    kept = [("pad_1", "base", "bearing_1")]
    fmap = {"bearing_1": "y1"}
    E_e = E_ENDS_DEFAULT if E_ends is None else float(E_ends)
    nu_e = NU_ENDS_DEFAULT if nu_ends is None else float(nu_ends)
    lc_e = float(lc_end) if lc_end is not None else max(15.0, D / 5)
    providers, supports = [], []
    if lattice == "full":
        kept.append(("pad_2", "base", "bearing_2"))
        fmap["bearing_2"] = "y1"
    else:
        right_spec = ElasticRegionSpec("end_right", build_block_y, E=E_e, nu=nu_e, density=2.4e-9,
                                       interface_groups=("interface", "bearing"),
                                       builder_kwargs=dict(size=(L - x_hi, D, b), origin=(x_hi, 0.0, 0.0),
                                                           interface="xmin", lc=lc_e, lc_interface=lc_interface,
                                                           strip_x=geo["x_2"], strip_width=wb, strip_divisions=div,
                                                           lc_patch=lcp, model_name="end_right"))
        parts["end_right"] = condense(FERegion(right_spec))
        ties.append(("pad_2", "base", "end_right", "bearing", (0, 1, 2)))
        kept.append(("end_right", "interface", "end_right"))
        fmap["end_right"] = "interface_x1"
    op, dof_of, recover = assemble_condensed(parts, kept, ties, "steel")
    # ---- supports: steel rocker pads glued to the bottom face, on knife edges (u_y = 0 only: sliding rockers)
    pads = [("support_A", geo["x_A"])] + ([("support_B", geo["x_B"])] if lattice == "full" else [])
    for nm, xs in pads:
        spec = ElasticRegionSpec(nm, build_rocker_pad_y, E=STEEL["E"], nu=STEEL["nu"], density=STEEL["density"],
                                 interface_groups=("base",), kinematic_groups=("apex",), kinematic_components=(1,),
                                 builder_kwargs=dict(x_center=xs, y_base=0.0, width=wb, height=hp, thickness=b,
                                                     down=True, lc_patch=lc_patch, model_name=nm))
        providers.append(couple(meso, spec, "y0", match="contained", name=nm))
        supports.append(nm)
    if lattice == "partial":
        left_spec = ElasticRegionSpec("end_left", build_block_y, E=E_e, nu=nu_e, density=2.4e-9,
                                      interface_groups=("interface",), kinematic_groups=("support",),
                                      kinematic_components=(1,),
                                      builder_kwargs=dict(size=(x_lo, D, b), origin=(0.0, 0.0, 0.0),
                                                          interface="xmax", lc=lc_e, lc_interface=lc_interface,
                                                          support_x=geo["x_B"], lc_patch=lc_patch,
                                                          model_name="end_left"))
        providers.append(couple(meso, left_spec, "interface_x0", name="end_left"))
        supports.append("end_left")
    # δ_2: mean u_y of pad 2's base (an interface group in full mode, internal in partial mode)
    i2 = dof_of("pad_2", "base")[:, 1]
    timing["fe_s"] = time.perf_counter() - t1
    geo["steel"] = {"x0": x0s, "length": len_s, "height": hs, "pad_height": hp, "n1": op.n1, "n3": op.n3,
                    "parts": op.info["assembled_from"]}
    return {"geo": geo, "meso": meso, "model": model, "bcs": [], "op": op, "fmap": fmap,
            "delta2_dofs": i2, "recover": recover,
            "providers": providers, "supports": supports, "timing": timing}


def omega_max(model, providers):
    """Highest angular frequency [rad/s] of the elastic lattice + condensed FE regions (ARPACK, as
    csl_fem.fe.coupling.frequency_range, without its shift-invert solve for ω_min). The true critical step is 2/ω_max;
    damage only lowers the stiffness, so it stays an upper bound during the run
    (:func:`csl_fem.fe.coupling.coupled_omega_max`)."""
    from csl_fem.fe.coupling import coupled_omega_max
    return coupled_omega_max(model, providers)


def _steel_provider(scene, history):
    from csl_fem.fe.coupling import couple
    return couple(scene["meso"], scene["op"], scene["fmap"], kinematic_history=history, axis=1, match="contained",
                  name="steel")


# ------------------------------------------------------------------------------------------ crack analysis
def crack_analysis(meso, geo, dissipated, threshold=0.5 * G_T, cell=None):
    """Cracked struts (dissipated energy per contact area ≥ ``threshold`` N/mm, default half the mode-I meso
    fracture energy G_t) projected on the x–y plane, binned in cells of ``cell`` mm (default max(4, D/20)),
    8-connected components. A heuristic summary of the crack pattern; the crack maps are the evidence.

    Returns: points (k, 3) (x, y, dissipated per area) and flags: ``connects_notches`` (one component touches
    both notch tips), ``top_tip_to_bottom`` / ``bottom_tip_to_top`` (the component of a notch tip reaches the
    face opposite to that notch), ``n_through_cracks``."""
    from scipy import ndimage
    d = np.asarray(dissipated) / np.maximum(meso.area, 1e-12)
    sel = d >= threshold
    P = meso.contact_point[sel]
    pts = np.c_[P[:, 0], P[:, 1], d[sel]]
    D = geo["D"]
    h = float(cell) if cell is not None else max(4.0, D / 20)
    x_lo, x_hi = geo["x_lattice"]
    nx, ny = int(math.ceil((x_hi - x_lo) / h)), int(math.ceil(D / h))
    grid = np.zeros((nx, ny), bool)
    if len(P):
        ix = np.clip(((P[:, 0] - x_lo) / h).astype(int), 0, nx - 1)
        iy = np.clip((P[:, 1] / h).astype(int), 0, ny - 1)
        grid[ix, iy] = True
    lab, n = ndimage.label(grid, structure=np.ones((3, 3), int))

    def comps_near(x, y, r=1.5 * h):
        i0, i1 = int((x - r - x_lo) / h), int((x + r - x_lo) / h)
        j0, j1 = int((y - r) / h), int((y + r) / h)
        sub = lab[max(i0, 0):max(min(i1 + 1, nx), 0), max(j0, 0):max(min(j1 + 1, ny), 0)]
        return set(int(v) for v in np.unique(sub) if v > 0)
    xm, a0 = geo["x_m"], geo["a0"]
    tip_bot = comps_near(xm, a0)            # tip of the notch cut from the bottom
    tip_top = comps_near(xm, D - a0)        # tip of the notch cut from the top
    # cells touching y = D / y = 0 away from the notch column (damage along the notch faces does not count)
    xc = x_lo + (np.arange(nx) + 0.5) * h
    away = np.abs(xc - xm) > geo["notch_width"] / 2 + 2 * h
    rows_top = set(int(v) for v in np.unique(lab[away, -1]) if v > 0)
    rows_bot = set(int(v) for v in np.unique(lab[away, 0]) if v > 0)
    top_to_bottom = bool(tip_top & rows_bot)
    bottom_to_top = bool(tip_bot & rows_top)
    # the two branches either side of the notch column: dissipated energy and how far the fully cracked struts
    # (≥ G_t per unit area) reach towards the face opposite to their notch
    Pall = meso.contact_point
    dis = np.asarray(dissipated)
    col = geo["notch_width"] / 2 + 2.0
    branches = {}
    for nm, side in (("left", Pall[:, 0] < xm - col), ("right", Pall[:, 0] > xm + col)):
        full = side & (d >= G_T)
        ys = Pall[full, 1]
        branches[nm] = {"W_d_Nmm": float(dis[side].sum()), "n_fully_cracked": int(full.sum()),
                        "y_min_mm": float(ys.min()) if ys.size else float("nan"),
                        "y_max_mm": float(ys.max()) if ys.size else float("nan")}
    wl, wr = branches["left"]["W_d_Nmm"], branches["right"]["W_d_Nmm"]
    branches["energy_ratio_major_minor"] = float(max(wl, wr) / max(min(wl, wr), 1e-300))
    return pts, {"branches": branches,
                 "connects_notches": bool(tip_top & tip_bot), "top_tip_to_bottom": top_to_bottom,
                 "bottom_tip_to_top": bottom_to_top, "n_through_cracks": int(top_to_bottom) + int(bottom_to_top),
                 "n_cracked_struts": int(sel.sum()), "threshold_N_per_mm": float(threshold), "cell_mm": h}


# ------------------------------------------------------------------------------------------------- one run
def run_one(D=100.0, c_over_D=0.2, lattice="full", seed=1, thickness=THICKNESS, zone=None, rate=None,
            t_end=None, n_periods_peak=5.0, damping_ratio=0.05, dt_factor=0.9, output_every=None, field_every=None,
            stop_drop=0.3, stop_after=2.0, out=None, E_ends=None, progress=False, material=None, verbose=True,
            d0=None, mass_scale=1.0, lattice_mpi="distributed"):
    """One simulation; returns (summary dict, history dict). The speed/accuracy knobs (docs/speed_accuracy.md):
    lattice/zone (extent), d0 (smallest aggregate size), dt_factor, n_periods_peak or rate (loading rate),
    mass_scale (lattice density factor; with a fixed ``rate`` it buys a larger Δt but is exactly a faster loading
    rate, v √mass_scale, on a stretched time axis), damping_ratio. ``lattice_mpi``: the lattice solver under
    ``mpirun -n P > 1`` ("distributed", default: DistributedExplicitSolver, or "replicated"; ignored serially;
    csl_fem.experiments.lattice_mpi)."""
    from csl_fem.fe.coupling import coupled_static_solution
    from csl_fem.io.results import strut_fields
    from csl_fem.solver.explicit import ExplicitSolver
    from csl_fem.solver.loading import PiecewiseLinear
    wall0 = time.perf_counter()
    sc = build_scene(D, c_over_D, lattice, seed, thickness, zone, E_ends=E_ends, material=material, d0=d0,
                     mass_scale=mass_scale)
    geo, meso, model = sc["geo"], sc["meso"], sc["model"]
    bcs = sc["bcs"]
    t2 = time.perf_counter()
    # ---- elastic reference: static solution for a unit actuator displacement, loading time scale, ω_max
    steel0 = _steel_provider(sc, -1.0)
    prov0 = [steel0] + sc["providers"]
    U = coupled_static_solution(model, prov0)
    for pv in prov0:
        pv.forces(U, 0.0)
    rec = steel0.record()
    F_act = -float(rec["steel_reaction"])
    F1 = float(rec["steel_bearing_1_P3_y"])
    F2 = float(rec["steel_bearing_2_P3_y"] if lattice == "full" else rec["steel_end_right_P3_y"])
    R_el = sum(float(pv.reaction()) for pv in sc["providers"] if pv.name in sc["supports"])
    uMu = float(np.sum(model.mass * np.einsum("ij,ij->i", U[:, :3], U[:, :3]))
                + np.einsum("ni,nij,nj->", U[:, 3:], model.inertia, U[:, 3:]))
    w_load = math.sqrt(F_act / uMu)          # Rayleigh frequency of the static loading shape
    out_el = {"stiffness_N_per_mm": F_act, "F1_over_F": F1 / F_act, "F2_over_F1": F2 / F1,
              "lever_ratio": geo["lever_ratio_F2_over_F1"],
              "lever_ratio_error": (F2 / F1) / geo["lever_ratio_F2_over_F1"] - 1.0,
              "supports_over_F": R_el / F_act,
              "steel_horizontal_tie_over_F1": float(rec["steel_bearing_1_P3_x"]) / F1,
              "omega_loading_shape": w_load}
    w_max = omega_max(model, prov0)
    T1 = 2 * math.pi / w_load
    w_min = w_load
    timing = dict(sc["timing"], elastic_reference_s=time.perf_counter() - t2)
    # ---- loading: soft ramp of the hinge line; the rate puts the (estimated) peak at n_periods_peak × T1
    # estimated peak displacement: σ_N = F/(bD) ≈ 3.5 MPa (smoke runs), δ_peak ≈ 1.4 × the elastic δ at that load
    d_peak_est = 1.4 * 3.5 * geo["b"] * geo["D"] / out_el["stiffness_N_per_mm"]
    rate_given = rate
    if rate is None:
        rate = d_peak_est / (n_periods_peak * T1)
    t_soft = 2.0 * T1
    if t_end is None:
        t_end = t_soft + 4.5 * d_peak_est / rate
    hist_fn = PiecewiseLinear.soft_ramp(-rate, t_end, t_soft)
    steel = _steel_provider(sc, hist_fn)
    providers = [steel] + sc["providers"]
    dt_exact = 2.0 / w_max
    damping = 2.0 * damping_ratio * w_min
    run_dir = out or tempfile.mkdtemp(prefix="fps_")
    os.makedirs(run_dir, exist_ok=True)
    probe = ExplicitSolver(model, [], t_end, dt_factor=1.0, providers=providers)
    dt_bound = probe.dt_crit
    dt = dt_factor * max(dt_exact, dt_bound)
    n_rec = 400
    oe = int(output_every) if output_every else max(10, int(t_end / dt / n_rec))
    fe_every = None
    if field_every:
        fe_every = max(oe, int(round(int(field_every) / oe)) * oe)
    # distributed (mpirun -n P > 1): the monitors run on rank 0 with the global U and strut state (monitor_state);
    # the watch cannot raise there (the other ranks would wait), it asks the solver to stop after the record
    # (stop_when) and the record it stopped at is dropped below, as the serial StopRun drops it
    dist = lm.is_distributed(lattice_mpi)
    state = {"Fmax": -np.inf, "U": None, "S": None, "t": 0.0, "d_peak": None, "stopped": False}
    solver = lm.solver(model, bcs, t_end, lattice_mpi, dt=dt, damping=damping, providers=providers, output_every=oe,
                       field_every=fe_every if out else None, out_dir=run_dir, progress=progress,
                       allow_supercritical=dt > dt_bound, monitor_state=dist,
                       stop_when=(lambda row: "post-peak drop (four-point shear watch)" if state["stopped"] else None)
                       if dist else None)
    sl1 = steel.op.interface_slice("bearing_1")
    i2, recover = sc["delta2_dofs"], sc["recover"]

    def d1(U):
        return -float(steel.U3[sl1, 1].mean())

    def d2(U):
        return -float(recover(np.r_[steel.U1, steel.U3.ravel()])[i2].mean())

    def watch(U):
        """Keeps the state at the peak of F; stops the run when F has fallen below stop_drop × peak after the
        actuator moved stop_after × its peak displacement."""
        F = -steel.reaction()
        d = -steel.set1_mean_displacement(1) if steel.n1 else 0.0
        if F > state["Fmax"]:
            state.update(Fmax=F, U=U.copy(), S=(solver.S_global if dist else solver.S).copy(), d_peak=d)
        elif (state["d_peak"] and d > stop_after * state["d_peak"] and F < stop_drop * state["Fmax"]):
            state["stopped"] = True
            state["t"] = d
            if not dist:
                raise StopRun()
        return F
    solver.monitors.update({"delta_1": d1, "delta_2": d2, "_watch": watch})
    t3 = time.perf_counter()
    try:
        res = lm.run(solver)
        h = res.history
        n_steps = res.n_steps
        U_end, S_end = res.U, res.S
        if dist:
            state = _share_watch(solver.comm, state)
            if state["stopped"]:         # as the serial StopRun: the history ends before the record that stopped
                h = {kk: v[:-1] for kk, v in h.items()}
                n_steps = int(h["step"][-1])
                if solver.root and os.path.exists(os.path.join(run_dir, "history.npz")):   # and so do its files
                    from csl_fem.io.results import HistoryWriter
                    cols = {kk: v.tolist() for kk, v in h.items()}
                    w = HistoryWriter(os.path.join(run_dir, "history.csv"))
                    w.restore([{kk: c[i] for kk, c in cols.items()} for i in range(len(h["step"]))])
                    w.close(os.path.join(run_dir, "history.npz"))
    except StopRun:
        z = np.load(os.path.join(run_dir, "history.npz"))
        h = {k: z[k] for k in z.files}
        n_steps = int(h["step"][-1])
        U_end, S_end = solver.U, solver.S
    timing["explicit_s"] = time.perf_counter() - t3
    # ---- curves
    t = h["time"]
    delta = -h["steel_U1"]
    F = -h["steel_reaction"]
    F1 = h["steel_bearing_1_P3_y"]
    F2 = h["steel_bearing_2_P3_y"] if lattice == "full" else h["steel_end_right_P3_y"]
    R = sum(h[f"{nm}_reaction"] for nm in sc["supports"])
    for arr in (F, F1, F2, R):
        arr[0] = 0.0 if delta[0] == 0 else arr[0]   # t = 0 holds the start-up impulse, not a static force
    k = int(np.argmax(F))
    Fp = float(F[k])
    # pre-peak window after the start-up transient of the soft ramp: 0.4–0.9 F_peak, t > t_soft
    el = (F >= 0.4 * Fp) & (F <= 0.9 * Fp) & (t > t_soft)
    el[k:] = False
    cur = {"time_s": t, "delta_mm": delta, "F_N": F, "delta1_mm": h["delta_1"], "F1_N": F1, "delta2_mm": h["delta_2"],
           "F2_N": F2, "supports_N": R, "W_ext": h["W_ext"], "W_int": h["W_int"], "W_int_N": h["W_int_N"],
           "W_int_T": h["W_int_T"], "W_diss_N": h["W_diss_N"], "W_diss_T": h["W_diss_T"], "E_kin": h["E_kin"],
           "E_fe": h["E_fe"], "W_damp": h["W_damp"], "energy_error": h["energy_error"]}
    ref = np.maximum(np.abs(h["W_ext"]), h["W_int"] + h["E_kin"])
    mask = ref >= 0.01 * ref.max()
    bal = float(np.max(np.abs(h["energy_error"][mask]))) if mask.any() else 0.0
    ratio_el = float(np.median(F2[el] / F1[el])) if el.sum() > 2 else float("nan")
    eq_el = float(np.median(np.abs(F[el] - R[el]) / F[el])) if el.sum() > 2 else float("nan")
    fields_peak = strut_fields(model, state["S"]) if state["S"] is not None else None
    fields_end = strut_fields(model, S_end)
    post_idx = len(F) - 1
    crack_pts, crack = crack_analysis(meso, geo, fields_end["dissipated"])
    central = np.abs(meso.contact_point[:, 0] - geo["x_m"]) <= 0.5 * geo["D"]
    diss = fields_end["dissipated"]
    crack["dissipation_fraction_within_D/2_of_notches"] = float(diss[central].sum() / max(diss.sum(), 1e-300))
    _, crack_peak = crack_analysis(meso, geo, fields_peak["dissipated"]) if fields_peak else (None, {})
    bD = geo["b"] * geo["D"]
    # post-peak energy: dissipated energy W_d = W_d,N + W_d,T at fixed actuator displacements (the grid scales with D;
    # None where the run stopped before), and at the end of the run
    Wd = h["W_diss_N"] + h["W_diss_T"]
    dmono = np.maximum.accumulate(delta)
    w_at = {}
    for dg in W_DELTA_GRID:
        dd = dg * geo["D"] / 100.0
        w_at[f"{dd:g}"] = float(np.interp(dd, dmono, Wd)) if dmono[-1] >= dd else None
    mix = mix_for_d0(d0)
    knobs = {"lattice": lattice, "zone_mm": (0.5 * (geo["x_lattice"][1] - geo["x_lattice"][0]) if lattice == "partial"
                                             else None),
             "d0_mm": float(mix.d0), "mix_sizes_mm": list(mix.sizes), "mix_fractions": [float(x) for x in mix.mass_fractions()],
             "dt_factor": float(dt_factor), "periods_to_peak": (float(n_periods_peak) if rate_given is None else None),
             "rate_mm_per_s": float(rate), "mass_scale": float(mass_scale), "damping_ratio": float(damping_ratio)}
    summary = {
        "D": geo["D"], "c_over_D": geo["c_over_D"], "lattice": lattice, "seed": int(seed),
        "peak_F_kN": Fp / 1e3, "peak_F1_kN": float(F1.max()) / 1e3, "peak_F2_kN": float(F2.max()) / 1e3,
        "F1_at_peak_kN": float(F1[k]) / 1e3, "F2_at_peak_kN": float(F2[k]) / 1e3,
        "delta_at_peak_mm": float(delta[k]), "delta1_at_peak_mm": float(h["delta_1"][k]),
        "nominal_strength_MPa": Fp / bD, "nominal_shear_strength_MPa": float(F1[k] - F2[k]) / (geo["b"] * geo["ligament"]),
        "F_end_over_peak": float(F[post_idx] / Fp), "delta_end_mm": float(delta[post_idx]), "softening": bool(F[post_idx] < 0.7 * Fp),
        **_peak_flags(F),
        "F2_over_F1_prepeak": ratio_el, "lever_ratio": geo["lever_ratio_F2_over_F1"],
        "lever_ratio_error_prepeak": ratio_el / geo["lever_ratio_F2_over_F1"] - 1.0,
        "equilibrium_error_prepeak": eq_el,
        "steel_self_equilibrium": float(np.max(np.abs(F - F1 - F2)) / Fp),
        "energy_balance_error": bal,
        "E_kin_over_W_ext_at_peak": float(h["E_kin"][k] / max(h["W_ext"][k], 1e-300)),
        "E_kin_max_over_W_ext": float(np.max(h["E_kin"][1:] / np.maximum(h["W_ext"][1:], 1e-300))),
        "W_diss_N_end": float(h["W_diss_N"][-1]), "W_diss_T_end": float(h["W_diss_T"][-1]),
        "W_diss_N_peak": float(h["W_diss_N"][k]), "W_diss_T_peak": float(h["W_diss_T"][k]),
        "W_diss_end_Nmm": float(Wd[-1]), "W_diss_at_delta_Nmm": w_at, "knobs": knobs,
        "curve": {kk: [float(f"{v:.6g}") for v in vv[::max(1, len(t) // 200)]]   # ≤ ~200 points for figures
                  for kk, vv in (("delta_mm", delta), ("F_kN", F / 1e3), ("F1_kN", F1 / 1e3), ("W_d_Nmm", Wd),
                                 ("E_kin_Nmm", h["E_kin"]), ("W_ext_Nmm", h["W_ext"]))},
        "mass_scale": float(mass_scale), "d0_mm": float(mix.d0), "dt_factor": float(dt_factor),
        "delta1_monotonic": bool(np.all(np.diff(h["delta_1"][k:]) > -0.02 * max(h["delta_1"][k], 1e-12))),
        "delta1_max_after_peak_over_end": float(h["delta_1"][k:].max() / max(h["delta_1"][-1], 1e-300)),
        "crack_post_peak": crack, "crack_at_peak": crack_peak,
        "n_nodes": int(model.n_nodes), "n_struts": int(model.n_struts), "n_steps": int(n_steps),
        "stopped_early": bool(state["stopped"]),
        "dt_s": float(dt), "dt_bound_s": float(dt_bound), "dt_exact_limit_s": float(dt_exact),
        "omega_loading": float(w_min), "T_loading_s": float(T1), "damping_per_s": float(damping), "damping_ratio": damping_ratio,
        "rate_mm_per_s": float(rate), "t_end_s": float(t_end), "t_peak_over_T_loading": float(t[k] / T1),
        "elastic_static": out_el, "geometry": {k2: v for k2, v in geo.items() if k2 not in ("steel",)},
        "steel": geo["steel"], "timing": timing, "wall_s": time.perf_counter() - wall0,
    }
    if out:
        _write_outputs(out, sc, summary, cur, h, k, state, fields_peak, fields_end, crack_pts, U_end, S_end, t)
    if verbose:
        print(f"[fps] D={geo['D']:g} c/D={geo['c_over_D']:g} {lattice} seed {seed}: peak F = {Fp / 1e3:.2f} kN "
              f"(F1 {F1[k] / 1e3:.2f}, F2 {F2[k] / 1e3:.3f} kN), σ_N = {Fp / bD:.3f} MPa, F2/F1 pre-peak "
              f"{ratio_el:.4f} (lever {geo['lever_ratio_F2_over_F1']:.4f}), F_end/F_peak {F[-1] / Fp:.2f}, "
              f"{n_steps} steps, {summary['wall_s']:.0f} s, energy error {bal:.1e}, crack {crack}", flush=True)
    return summary, cur


def _share_watch(comm, state):
    """The peak watch's state (kept by the monitors, which run on rank 0 in a distributed run) on every rank."""
    return comm.bcast(state if comm.rank == 0 else None, root=0)


def _write_outputs(out, sc, s, cur, h, k, state, fp, fe, crack_pts, U_end, S_end, t):
    from csl_fem.io import plots
    from csl_fem.io.results import FieldWriter
    geo, meso, model = sc["geo"], sc["meso"], sc["model"]
    keys = list(cur)
    with atomic_open(os.path.join(out, "curves.csv"), "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(keys)
        for row in zip(*(np.asarray(cur[x]) for x in keys)):
            w.writerow([f"{float(v):.8g}" for v in row])
    with atomic_open(os.path.join(out, "crack_points.csv"), "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["x_mm", "y_mm", "dissipated_per_area_N_per_mm"])
        for r in crack_pts:
            w.writerow([f"{v:.6g}" for v in r])
    ttl = f"D = {geo['D']:g} mm, c/D = {geo['c_over_D']:g}, {geo['lattice']}, seed {s['seed']}"
    plots.curves(os.path.join(out, "F1_delta1.png"), [(cur["delta1_mm"], cur["F1_N"] / 1e3, "F_1–δ_1")],
                 "δ_1 [mm]", "F_1 [kN]", ttl)
    plots.curves(os.path.join(out, "F2_delta2.png"), [(cur["delta2_mm"], cur["F2_N"] / 1e3, "F_2–δ_2")],
                 "δ_2 [mm]", "F_2 [kN]", ttl)
    plots.curves(os.path.join(out, "F_delta.png"), [(cur["delta_mm"], cur["F_N"] / 1e3, "F = F_1 + F_2 (actuator)"),
                                                     (cur["delta_mm"], cur["supports_N"] / 1e3, "Σ supports")],
                 "δ (actuator) [mm]", "F [kN]", ttl)
    energy_plot(os.path.join(out, "energies.png"), cur, ttl)
    crack_figure(os.path.join(out, "crack_map.png"), meso, geo, fp["dissipated"] if fp else None, fe["dissipated"],
                 ttl, float(cur["delta_mm"][k]), float(cur["delta_mm"][-1]))
    if state["S"] is not None:
        FieldWriter(os.path.join(out, "damage_peak"), model).write(float(t[k]), state["U"], state["S"])
    FieldWriter(os.path.join(out, "damage_post_peak"), model).write(float(t[-1]), U_end, S_end)


def _peak_flags(F):
    """peak_reached: the actuator force dropped by PEAK_DROP after its maximum (issue 13: no peak without softening)."""
    from csl_fem.io.results import peak_status
    st = peak_status(F, PEAK_DROP)
    return {"peak_reached": st["peak_reached"], "peak_drop_fraction": PEAK_DROP,
            "drop_after_peak": st["drop_after_peak"]}


PEAK_DROP = 0.10   # a peak is "reached" once the force has dropped by this fraction after it


def check_args(a):
    """Every option checked before anything is computed (issue 13): zero / negative / non-finite values and options
    that do not apply are refused (csl_fem.validate.InputError naming the option), never replaced by defaults."""
    from csl_fem.validate import InputError, non_negative, number, positive
    lm.check_lattice_mpi(a.lattice_mpi)
    if a.smoke and a.D is not None:
        raise InputError(f"--D = {a.D:g} does not apply with --smoke (the smoke beam has D = {SMOKE['D']:g} mm): "
                         "remove one of them")
    if a.D is not None:
        positive("--D", a.D, "mm")
    number("--c-over-D", a.c_over_D, lo=0, hi=0.5, lo_open=True, hi_open=True)
    if a.thickness is not None:
        positive("--thickness", a.thickness, "mm")
    for opt, v in (("--zone", a.zone), ("--E-ends", a.E_ends)):
        if v is not None:
            if a.lattice != "partial":
                raise InputError(f"{opt} = {v:g} applies to --lattice partial only (got --lattice {a.lattice})")
            positive(opt, v, "mm" if opt == "--zone" else "MPa")
    for s in (a.seeds or [a.seed]):
        number("--seeds" if a.seeds else "--seed", s, lo=0, integer=True)
    if a.rate is not None:
        positive("--rate", a.rate, "mm/s")
    positive("--periods-to-peak", a.periods)
    if a.t_end is not None:
        positive("--t-end", a.t_end, "s")
    number("--stop-drop", a.stop_drop, lo=0, hi=1, lo_open=True, hi_open=True)
    non_negative("--damping-ratio", a.damping_ratio)
    positive("--dt-factor", a.dt_factor, "(fraction of the critical step; above 1 the run becomes unstable)")
    positive("--mass-scale", a.mass_scale)
    if a.d0 is not None:
        number("--d0", a.d0, lo=0, hi=10.0, lo_open=True, hi_open=True, unit="mm (below d_a = 10 mm)")
    if a.field_every is not None:
        number("--field-every", a.field_every, lo=1, integer=True, unit="steps")
        if not a.out:
            raise InputError(f"--field-every {a.field_every} needs --out (the ParaView fields go to <out>/…/fields): "
                             "without it nothing would be kept")


def _stats(rows, key):
    v = np.array([r[key] for r in rows], float)
    return {"mean": float(v.mean()), "std": float(v.std(ddof=1)) if len(v) > 1 else 0.0, "per_seed": v.tolist()}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--D", type=float, default=None, help="depth D [mm]: 50, 100 (default), 200")
    ap.add_argument("--c-over-D", dest="c_over_D", type=float, default=0.2, help="c/D: 0.2 or 0.4")
    ap.add_argument("--lattice", choices=("full", "partial"), default="full")
    ap.add_argument("--zone", type=float, default=None, help="partial: lattice zone half-length a [mm] (default D)")
    ap.add_argument("--thickness", type=float, default=None, help=f"thickness [mm] (default {THICKNESS:g})")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--seeds", type=int, nargs="+", help="several meso-structures (mean and spread)")
    ap.add_argument("--smoke", action="store_true", help=f"small, thin beam ({SMOKE}), seconds (CI)")
    ap.add_argument("--rate", type=float, default=None, help="actuator speed [mm/s] (default: peak at "
                    "--periods-to-peak lowest periods)")
    ap.add_argument("--periods-to-peak", dest="periods", type=float, default=5.0)
    ap.add_argument("--t-end", dest="t_end", type=float, default=None, help="end time [s] (the run also stops "
                    "once the force has dropped below --stop-drop × peak)")
    ap.add_argument("--stop-drop", dest="stop_drop", type=float, default=0.3)
    ap.add_argument("--damping-ratio", dest="damping_ratio", type=float, default=0.05,
                    help="mass-proportional damping as a ratio of critical for the lowest mode")
    ap.add_argument("--dt-factor", dest="dt_factor", type=float, default=0.9,
                    help="Δt = factor × max(exact limit 2/ω_max, Gershgorin bound)")
    ap.add_argument("--mass-scale", dest="mass_scale", type=float, default=1.0,
                    help="factor on the lattice density (mass scaling; with a fixed --rate: Δt × √M, the same run as "
                         "mass 1 at rate × √M, docs/speed_accuracy.md; without --rate the rate follows T_load ∝ √M)")
    ap.add_argument("--d0", type=float, default=None,
                    help="smallest aggregate size d_0 of the mix [mm] (default: the Section 6 mix, 4.75/6.35/10 mm); "
                         "6.35 drops the 4.75 class (fractions rescaled to the Fuller coarse fraction)")
    ap.add_argument("--E-ends", dest="E_ends", type=float, default=None, help=f"partial: E of the FE ends [MPa] "
                    f"(default {E_ENDS_DEFAULT:g})")
    ap.add_argument("--field-every", dest="field_every", type=int, default=None,
                    help="steps between ParaView strut fields (time series)")
    ap.add_argument("--out", default=None, help="output directory (must be empty or new; see --overwrite)")
    ap.add_argument("--overwrite", action="store_true", help="empty a non-empty --out first")
    ap.add_argument("--json", default=None, help="summary JSON")
    ap.add_argument("--progress", action="store_true")
    ap.add_argument("--replot", nargs="+", metavar="RUN_DIR", help="only redraw the crack maps of finished runs")
    ap.add_argument("--compare", nargs="+", metavar="RUN_DIR", help="only draw comparison figures of finished runs")
    ap.add_argument("--fig-prefix", dest="fig_prefix", default="fps_", help="file prefix of the --compare figures")
    lm.add_argument(ap)
    a = ap.parse_args(argv)
    # under mpirun each rank integrates its part of the lattice (--lattice-mpi distributed, the default) or the whole
    # of it (replicated; csl_fem.experiments.lattice_mpi), FE regions are condensed over COMM_WORLD; only rank 0
    # writes files (csl_fem.parallel)
    from csl_fem.parallel import is_root, root_only
    if a.compare or a.replot:
        a.out, a.json = root_only(a.out), root_only(a.json)
    if a.compare:
        print("\n".join(compare_figures(a.compare, a.fig_prefix)))
        return 0
    if a.replot:
        for d in a.replot:
            print(d, json.dumps(replot(d)))
        return 0
    from csl_fem.io.manifest import RunManifest
    from csl_fem.validate import on_root, prepare_output_dir, prepare_output_file
    check_args(a)
    # output paths created and test-written before anything is computed (rank 0; same outcome on all ranks)
    out_dir = on_root(prepare_output_dir, a.out, overwrite=a.overwrite, name="--out") if a.out else None
    json_path = on_root(prepare_output_file, a.json, name="--json") if a.json else None
    a.out, a.json = root_only(out_dir), root_only(json_path)
    a.progress = a.progress and is_root()
    D = a.D if a.D is not None else 100.0
    thick = a.thickness if a.thickness is not None else THICKNESS
    if a.smoke:
        D, thick = SMOKE["D"], a.thickness if a.thickness is not None else SMOKE["thickness"]
    params = {k: v for k, v in vars(a).items() if k not in ("replot", "compare", "fig_prefix")}
    params.update(D_mm=D, thickness_mm=thick)
    with RunManifest(a.out, params, kind="four-point-shear") as man:
        rc = _main_runs(a, argv, D, thick)
        man.update(rc=rc, json=a.json)
    return rc


def _main_runs(a, argv, D, thick):
    from csl_fem.io.atomic import write_text
    from csl_fem.parallel import is_root
    print_ = print if is_root() else (lambda *x, **k: None)
    seeds = a.seeds or [a.seed]
    t0 = time.perf_counter()
    rows = []
    from csl_fem.solver.explicit import InstabilityError
    for seed in seeds:
        out = None
        if a.out:
            out = os.path.join(a.out, f"D{D:g}_c{a.c_over_D:g}_{a.lattice}_seed{seed}")
            os.makedirs(out, exist_ok=True)
        try:
            s, _ = run_one(D, a.c_over_D, a.lattice, seed, thick, a.zone, rate=a.rate, t_end=a.t_end,
                           n_periods_peak=a.periods, damping_ratio=a.damping_ratio, dt_factor=a.dt_factor,
                           field_every=a.field_every, stop_drop=a.stop_drop, out=out, E_ends=a.E_ends,
                           progress=a.progress, d0=a.d0, mass_scale=a.mass_scale, verbose=is_root(),
                           lattice_mpi=a.lattice_mpi)
        except InstabilityError as e:
            # the solver's runtime detector stopped the run (e.g. --dt-factor above 1: Δt above 2/ω_max)
            print_(f"[fps] seed {seed}: unstable: {e}", flush=True)
            if a.json:
                write_text(a.json, json.dumps({"D": D, "c_over_D": a.c_over_D, "lattice": a.lattice, "thickness": thick,
                               "smoke": a.smoke, "seeds": seeds, "seed": seed, "unstable": True, "instability": str(e),
                               "knobs": {"lattice": a.lattice, "zone_mm": a.zone, "d0_mm": a.d0,
                                         "dt_factor": a.dt_factor, "periods_to_peak": a.periods,
                                         "rate_mm_per_s": a.rate, "mass_scale": a.mass_scale,
                                         "damping_ratio": a.damping_ratio},
                               "wall_s": time.perf_counter() - t0,
                               "command": "problems/four_point_shear.py " + " ".join(sys.argv[1:] if argv is None
                                                                                      else argv)}, indent=1))
            return 3
        rows.append(s)
        if out:
            write_text(os.path.join(out, "summary.json"), json.dumps(s, indent=1, default=float))
    summary = {"D": D, "c_over_D": a.c_over_D, "lattice": a.lattice, "thickness": thick, "smoke": a.smoke,
               "seeds": seeds, "runs": rows, "wall_s": time.perf_counter() - t0, "unstable": False,
               "n_struts": rows[0]["n_struts"], "n_steps": int(sum(r["n_steps"] for r in rows)),
               "energy_balance_error": max(r["energy_balance_error"] for r in rows),
               "knobs": dict(rows[0]["knobs"], rate_mm_per_s=a.rate),
               "command": "problems/four_point_shear.py " + " ".join(sys.argv[1:] if argv is None else argv)}
    for key in ("peak_F_kN", "peak_F1_kN", "peak_F2_kN", "F1_at_peak_kN", "F2_at_peak_kN", "nominal_strength_MPa",
                "nominal_shear_strength_MPa", "delta_at_peak_mm", "W_diss_end_Nmm"):
        summary[key] = _stats(rows, key)
    summary["peak_loads_kN"] = {"F1": summary["F1_at_peak_kN"]["mean"], "F2": summary["F2_at_peak_kN"]["mean"],
                                "F": summary["peak_F_kN"]["mean"]}
    summary["peak_drop_fraction"] = PEAK_DROP
    summary["peak_reached"] = bool(all(r["peak_reached"] for r in rows))
    # issue 12: the mpi block under mpirun (collective; {} serial): the distributed solver's own, or the replicated one
    summary.update(lm.mpi_block(rows[0]["n_nodes"], rows[0]["n_struts"]))
    print_(f"[fps] {len(rows)} run(s): peak F = {summary['peak_F_kN']['mean']:.2f} ± {summary['peak_F_kN']['std']:.2f} kN, "
          f"σ_N = {summary['nominal_strength_MPa']['mean']:.3f} MPa, {summary['wall_s']:.0f} s", flush=True)
    if a.json:
        write_text(a.json, json.dumps(summary, indent=1, default=float))
    return 0


if __name__ == "__main__":
    from csl_fem.validate import guarded_main
    sys.exit(guarded_main(main, prog="four_point_shear.py"))
