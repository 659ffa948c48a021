"""Nooru-Mohamed mixed-mode fracture test (paper Section 7, Figs. 13–14) on the CSL lattice.

Units: N, mm, s, tonne (forces reported in kN).

Specimen: 200 × 200 × 50 mm plate, two 25 × 5 mm notches at mid-height (csl_fem.geometry.shapes.nooru_mohamed_plate):
x horizontal (shear direction), y vertical (tension direction), z through the thickness.

Loading frames (decision, docs/validation_nooru_mohamed.md): the two L-shaped steel frames of the test are rigid
(no rotation) and glued to the specimen: the *lower* frame holds the bottom face and the right side below the notch
band (y ≤ 100 − 12.5 mm); the *upper* frame holds the top face and the left side above the notch band
(y ≥ 100 + 12.5 mm). The lower frame is fixed; the upper frame translates in y (tension, F_T, δ_T) and in x (shear,
F_S, δ_S), each under displacement or load control, switchable during the run (paths 4). Default frame model
"sliding": the top/bottom faces slide freely in x on their frames, so the shear goes only through the lateral
half-faces (model "rigid-L": one rigid body per L-frame, the shear then enters through the glued top/bottom faces and
the plate fails along them). The frames hold the glued skin: the surface nodes and every node within GRIP = 5 mm
(d_a/2) of the glued faces, i.e. the outermost aggregates (with the surface nodes only, the surface-node struts fail
along the glued faces under the frames' restraining couple). δ_T is measured as in the test, over a 65 mm
base across the notch band: the mean u_y of the surface nodes within 2 mm of y = 132.5 minus those near y = 67.5,
on the front and back faces within 30 mm of the two sides.

Paths: 0 (tension), shear, 4a/4b/4c (F_S held at 5 / 10 / 27.38 kN under load control, then tension under
displacement control), 6a/6b/6c (proportional δ_T/δ_S = 1, 2, 3).

Lattice extent (``--lattice``, docs/validation_nooru_mohamed.md "Partial lattice"): "full" (default) latticizes the
whole plate; "partial" latticizes only the band |y − mid| ≤ H (``--band H``, default 50 mm, 27.5 mm with --smoke: the notches and
the crack region between them, full width and thickness) and models the rest as two linear-elastic FE blocks (gmsh,
P1, E = 35 GPa, ν = 0.19 as the four-point-shear FE ends), statically condensed (paper eqs. (21)–(27)) and tied to
the band faces y = mid ± H (eqs. (18)–(20)).  The frames act on the blocks as on the lattice: the set-1 DOFs of the
blocks' glued faces (per-group components) are zero or *follow* the rigid platens T and S of the lattice
(csl_fem.fe.coupling.Follower), so the platen reactions F_T, F_S and the load control of paths 4 include the FE part.
The struts within ``--skin`` (default 5 mm = d_a/2) of the band faces stay elastic (:func:`interface_skin`): the
lattice's artificial surface layer there would otherwise crack under the tension that crosses it.

Run:
    python problems/nooru_mohamed.py --path 0 4a 4b --seeds 1 2 3 --out out/nm --json out/nm/summary.json
    python problems/nooru_mohamed.py --path 0 --lattice partial --band 50 --dt-estimate power --json out/nm_p.json
    python problems/nooru_mohamed.py --smoke --json /tmp/nm.json           # seconds (CI)

Installed module ``csl_fem.experiments.nooru_mohamed``
(``python -m csl_fem.experiments.nooru_mohamed`` runs the same); ``problems/nooru_mohamed.py`` is its thin
command-line wrapper.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

from csl_fem.experiments import lattice_mpi as lm
from csl_fem.geometry.mesostructure import GenerationOptions, generate
from csl_fem.geometry.shapes import nooru_mohamed_plate
from csl_fem.geometry.sieve import mix_for_d0
from csl_fem.io import plots
from csl_fem.io.atomic import write_json
from csl_fem.io.manifest import RunManifest
from csl_fem.io.results import peak_status, strut_fields
from csl_fem.lattice.model import build_model
from csl_fem.solver.bcs import Fixed, Platen, Segment
from csl_fem.solver.loading import PiecewiseLinear

PATH_SHEAR = {"4a": 5e3, "4b": 10e3, "4c": 27.38e3}     # N, held shear force of paths 4
PATH_RATIO = {"6a": 1.0, "6b": 2.0, "6c": 3.0}          # δ_T/δ_S of paths 6
PAPER = {"0": {"peak_T_kN": 17.40, "exp": 16.82}, "shear": {"peak_S_kN": 32.80, "exp": 27.38},
         "4a": {"reduction": 0.09, "exp": 0.119}, "4b": {"reduction": 0.22, "exp": 0.295}}
PATH_DURATION = {"shear": 2.0, "6a": 2.0, "6b": 2.0, "6c": 2.0}   # × t_end: these peak (or soften) later
ALL_PATHS = ("0", "shear", "4a", "4b", "4c", "6a", "6b", "6c")


FRAME_MODELS = ("sliding", "rigid-L")
LATTICE_MODES = ("full", "partial")
BAND_DEFAULT = 50.0     # mm, default half-height H of the lattice band of the 200 mm plate (× size/200)
FRAME_BAND = 12.5       # mm, half-height of the unframed strip of the lateral faces (frame_sets ``band``)
EXT_BASE = 65.0         # mm, δ_T extensometer base of the 200 mm plate
FE_MIN_BLOCK = 10.0     # mm (× size/200), thinnest FE block the partial mode accepts
EXT_MARGIN = 10.0       # mm (= d_a, not scaled), band face to δ_T extensometer point, at least
BAND_DEFAULT_SMOKE = 27.5   # mm, default H of the 100 mm smoke plate (25 = 50 × size/200 is below its minimum 26.25)
FACE_ZONE = 10.0  # mm: diss_frac_faces = share of the dissipated energy within GRIP + FACE_ZONE of top/bottom
GRIP = 5.0      # mm, depth of the glued skin the rigid frames hold: d_a/2 (docs/validation_nooru_mohamed.md)
SKIN = 5.0      # mm, partial mode: struts with their contact point within this depth of a band face stay elastic (d_a/2)
PEAK_DROP = 0.10  # a peak is "reached" once the main force has dropped by this fraction after it (issue 13)


def frames(meso, size, band=12.5):
    """Node sets of the lower and upper L-frames (see the module docstring)."""
    lower, upper, _, _ = frame_sets(meso, size, band)
    return lower, upper


def frame_sets(meso, size, band=12.5, grip=0.0):
    """(lower, upper, lower side patch, upper side patch): the L-frames and their lateral half-face patches.
    grip > 0 (mm) adds every node (particles included) within that depth of the glued faces.  For the lattice band
    of the partial mode (no faces y0/y1: they are the interfaces to the FE blocks) the frames hold the side patches
    only (lower = lower side patch, upper = upper side patch)."""
    x = meso.x
    mid = size / 2
    if "y0" in meso.face_names:
        bottom, top = meso.nodes_on("y0"), meso.nodes_on("y1")
    else:
        bottom = top = np.zeros(0, dtype=np.int64)
    right, left = meso.nodes_on("x1"), meso.nodes_on("x0")
    if grip > 0:
        all_ = np.arange(len(x))
        if "y0" in meso.face_names:
            bottom = np.union1d(bottom, all_[x[:, 1] <= grip])
            top = np.union1d(top, all_[x[:, 1] >= size - grip])
        right = np.union1d(right, all_[x[:, 0] >= size - grip])
        left = np.union1d(left, all_[x[:, 0] <= grip])
    right_lo = right[x[right, 1] <= mid - band]
    left_up = left[x[left, 1] >= mid + band]
    return np.union1d(bottom, right_lo), np.union1d(top, left_up), right_lo, left_up


def frame_bcs(meso, size, tension, shear, model="sliding", band=12.5, grip=GRIP):
    """Boundary conditions of the two rigid L-frames (no rotation), for the frame model ``model``:

    * "rigid-L": each L-frame is one rigid body glued to its top/bottom face and its lateral half-face; the upper
      one translates in y (T) and x (S). The shear then enters mostly through the glued top/bottom faces.
    * "sliding" (default): as "rigid-L" in y and z, but the top/bottom faces slide frictionlessly in x on their
      frame, so the shear force F_S goes only through the lateral half-faces (left-upper pushed by the upper
      frame, right-lower held by the lower one) and the tension F_T through the top/bottom faces (+ patches).
    """
    lower, upper, right_lo, left_up = frame_sets(meso, size, band, grip)
    if model == "rigid-L":
        return [Fixed(lower, (0, 1, 2), name="lower_frame"),
                Platen(upper, 1, tension, rotation="locked", lateral="free", name="T"),
                Platen(upper, 0, shear, rotation="locked", lateral="free", name="S"),
                Fixed(upper, (2,), name="upper_frame_z")]
    if model == "sliding":
        return [Fixed(lower, (1, 2), name="lower_frame"),
                Fixed(right_lo, (0,), name="lower_frame_x"),
                Platen(upper, 1, tension, rotation="locked", lateral="free", name="T"),
                Platen(left_up, 0, shear, rotation="locked", lateral="free", name="S"),
                Fixed(upper, (2,), name="upper_frame_z")]
    raise ValueError(f"unknown frame model '{model}': use one of {list(FRAME_MODELS)}")


# ------------------------------------------------------------------------------------------ partial lattice
def band_range(size):
    """(H_min, H_max) [mm]: the valid half-heights of the lattice band of the partial mode for a plate of ``size``.

    H_min: the band contains the notches and the unframed strip |y − mid| ≤ 12.5 mm with 2.5 mm·size/200 to spare,
    and the δ_T extensometer points y = mid ± 32.5 mm·size/200 (measured on lattice surface nodes within 2 mm) with
    EXT_MARGIN = 10 mm = d_a to spare (the generator leaves a surface-node gap of about d_a/2 next to the band faces:
    with 2.5 or 5 mm the only surface nodes near the points are those of the band faces themselves); H_max: each FE block is at least 10 mm·size/200 thick."""
    s = size / 200.0
    lo = max(FRAME_BAND + 2.5 * s, 0.5 * EXT_BASE * s + EXT_MARGIN)
    hi = size / 2 - FE_MIN_BLOCK * s
    return lo, hi


def check_band(band, size):
    """Raise ValueError unless the band half-height ``band`` [mm] is valid for the plate (:func:`band_range`)."""
    lo, hi = band_range(size)
    if not (band is not None and np.isfinite(band) and lo <= band <= hi):
        raise ValueError(f"--band {band!r} mm is invalid for the {size:g} mm plate: the lattice band |y − {size / 2:g}| "
                         f"≤ H must contain the notch band (|y − mid| ≤ {FRAME_BAND:g} mm) and the δ_T extensometer "
                         f"points (y = mid ± {0.5 * EXT_BASE * size / 200:g} mm) with a margin, and leave an FE block "
                         f"of at least {FE_MIN_BLOCK * size / 200:g} mm above and below: valid range "
                         f"{lo:g} ≤ H ≤ {hi:g} mm")


def band_meso(size, thick, notch_depth, band, mix, seed):
    """The lattice band |y − mid| ≤ band of the plate (the notches at its mid-height, faces y0/y1 renamed
    interface_y0/interface_y1, in the plate's coordinates)."""
    from csl_fem.geometry.shapes import Notch, NotchedPrism, SubRegion
    check_band(band, size)
    base = NotchedPrism((size, 2 * band, thick), [Notch("x0", notch_depth, band, 5.0, along="y"),
                                                  Notch("x1", notch_depth, band, 5.0, along="y")])
    shape = SubRegion(base, interfaces=("y0", "y1"), offset=(0.0, size / 2 - band, 0.0))
    return generate(shape, mix, options=GenerationOptions(seed=seed))


def interface_skin(meso, size, band, depth=SKIN):
    """(ns,) bool: the struts of the lattice band whose contact point lies within ``depth`` mm of a band face
    y = mid ± band (the faces glued to the FE blocks). They are kept elastic in the partial mode
    (``build_model(elastic_struts=...)``): the band's artificial surface layer (surface nodes, then a gap of about
    d_a/2 before the first aggregates) is weaker than the bulk, and the whole tensile force crosses it — with it
    free to crack, about half of path 0's dissipation went there and the peak was 4–6 % low
    (docs/validation_nooru_mohamed.md "Partial lattice"). The same reasoning as the frames' grip (GRIP)."""
    if not (np.isfinite(depth) and depth >= 0):
        raise ValueError(f"--skin {depth!r} mm is invalid: it must be ≥ 0 (0 = no elastic skin)")
    yc = meso.contact_point[:, 1]
    mid = size / 2
    return (yc < mid - band + depth) | (yc > mid + band - depth)


def fe_block_specs(size, thick, band, frame_model="sliding", E=None, nu=None, lc=None, lc_interface=None):
    """ElasticRegionSpecs of the two FE blocks of the partial mode (y > mid + band and y < mid − band).

    Concrete as the four-point-shear FE ends (E_ENDS_DEFAULT = 35 GPa, between the lattice's interior 38.2 GPa and
    its platen-measured 32.3 GPa; ν = 0.19), massless in the loop (quasi-static, condensed).  Groups: "interface"
    (the face glued to the band), "loaded" (top or bottom face) and the lateral patch ("left" x = 0 on the upper
    block, "right" x = size on the lower one).  Set 1 per group (mirror of the lattice frame sets): upper "loaded"
    y, z (sliding frames; x, y, z with rigid-L), "left" x, y, z; lower "loaded" y, z (x, y, z), "right" x, y, z.
    The nodes the patches share with the interface stay on the interface (``kinematic_overlap="interface"``)."""
    from csl_fem.experiments.four_point_shear import E_ENDS_DEFAULT, NU_ENDS_DEFAULT
    from csl_fem.fe.gmsh_builders import build_elastic_block
    from csl_fem.fe.region import ElasticRegionSpec
    check_band(band, size)
    mid = size / 2
    hb = mid - band
    s = size / 200.0
    lc = float(lc) if lc is not None else max(10.0 * s, min(20.0 * s, hb / 2))
    lci = float(lc_interface) if lc_interface is not None else 6.0 * s
    face = (1, 2) if frame_model == "sliding" else (0, 1, 2)
    common = dict(E=E_ENDS_DEFAULT if E is None else float(E), nu=NU_ENDS_DEFAULT if nu is None else float(nu),
                  density=2.4e-9, interface_groups=("interface",), kinematic_overlap="interface")
    up = ElasticRegionSpec("fe_upper", build_elastic_block, kinematic_groups=("loaded", "left"),
                           kinematic_components={"loaded": face, "left": (0, 1, 2)},
                           builder_kwargs=dict(size=(size, hb, thick), origin=(0.0, mid + band, 0.0), interface="ymin",
                                               loaded="ymax", extra_groups={"left": "xmin"}, lc=lc, lc_interface=lci,
                                               model_name="fe_upper"), **common)
    lo = ElasticRegionSpec("fe_lower", build_elastic_block, kinematic_groups=("loaded", "right"),
                           kinematic_components={"loaded": face, "right": (0, 1, 2)},
                           builder_kwargs=dict(size=(size, hb, thick), origin=(0.0, 0.0, 0.0), interface="ymax",
                                               loaded="ymin", extra_groups={"right": "xmax"}, lc=lc, lc_interface=lci,
                                               model_name="fe_lower"), **common)
    return up, lo


def condense_blocks(specs):
    """Condense the FE blocks (collective over COMM_WORLD): {name: CondensedOperator}."""
    from csl_fem.fe.condensation import condense
    from csl_fem.fe.region import FERegion
    out = {}
    for sp in specs:
        reg = FERegion(sp)
        out[sp.name] = condense(reg)
        reg.destroy()
    return out


def fe_providers(model, ops, bcs):
    """The two FE blocks as providers tied to the band faces; the upper block's y DOFs follow platen T, its x DOFs
    platen S (mass-weighted means of the platens' lattice nodes, :class:`csl_fem.fe.coupling.Follower`); every other
    set-1 DOF is held at zero (lower frame, z)."""
    from csl_fem.fe.coupling import Follower, couple
    plat = {b.name: b for b in bcs if isinstance(b, Platen)}
    up, lo = ops["fe_upper"], ops["fe_lower"]
    fol = [Follower(up.set1_select(component=1), plat["T"].nodes, 1, name="T"),
           Follower(up.set1_select(component=0), plat["S"].nodes, 0, name="S")]
    return [couple(model, up, "interface_y1", name="fe_upper", followers=fol, tie="fe_slaves"),
            couple(model, lo, "interface_y0", name="fe_lower", tie="fe_slaves")]


def extensometer(meso, size, base=65.0, tol=2.0, side=30.0):
    """δ_T over the 65 mm base: mean u_y of surface nodes near y = mid ± base/2 close to both sides."""
    x = meso.x
    surf = meso.is_surface
    near_side = (x[:, 0] < side) | (x[:, 0] > size - side)
    mid = size / 2
    up = np.nonzero(surf & near_side & (np.abs(x[:, 1] - (mid + base / 2)) < tol))[0]
    lo = np.nonzero(surf & near_side & (np.abs(x[:, 1] - (mid - base / 2)) < tol))[0]
    if len(up) == 0 or len(lo) == 0:
        raise ValueError("no surface nodes near the extensometer points: the specimen is too coarse")
    return lambda U: float(U[up, 1].mean() - U[lo, 1].mean())


def loading(path, v, t_end, force_scale=1.0):
    """Platen schedules (tension platen along y, shear platen along x) for a path at displacement rate v (mm/s)."""
    ramp = lambda rate, t0=0.0: PiecewiseLinear.soft_ramp(rate, 10 * t_end, 0.05 * t_end, start=t0)
    zero = PiecewiseLinear.constant(0.0)
    if path == "0":
        return (Segment(0.0, "displacement", ramp(v)),), (Segment(0.0, "load", zero),), t_end
    if path == "shear":
        return (Segment(0.0, "load", zero),), (Segment(0.0, "displacement", ramp(v)),), t_end
    if path in PATH_SHEAR:
        F = PATH_SHEAR[path] * force_scale
        t1 = 0.3 * t_end                       # shear force ramp under load control …
        t2 = 0.4 * t_end                       # … held, then tension under displacement control
        shear = (Segment(0.0, "load", PiecewiseLinear(tuple(np.linspace(0, t1, 9)),
                                                      tuple(F * (1 - np.cos(np.linspace(0, np.pi, 9))) / 2))),)
        tension = (Segment(0.0, "load", zero), Segment(t2, "displacement", ramp(v, t2)))
        return tension, shear, t_end + t2
    if path in PATH_RATIO:
        r = PATH_RATIO[path]
        return (Segment(0.0, "displacement", ramp(v)),), (Segment(0.0, "displacement", ramp(v / r)),), t_end
    raise ValueError(f"unknown path '{path}': valid paths are {list(ALL_PATHS)}")


def run_path(meso, model, size, path, v, t_end, out=None, output_every=50, progress=False, damping=0.0,
             force_scale=1.0, checkpoint_every=None, resume=False, dt_estimate="bound", frame_model="sliding",
             grip=None, dt_factor=0.9, fe_ops=None, run_params=None, checkpoint_dir=None, lattice_mpi="distributed"):
    """One loading path; force_scale scales the held shear forces of paths 4 (ligament area ratio for the smoke plate).

    ``run_params``: the script's complete parameter set, stored in the checkpoints (a resume with other options is
    refused, listing them). ``checkpoint_dir``: where the checkpoint is read from (default ``out``); under MPI every
    rank reads it (ranks > 0 have ``out`` None: only rank 0 writes).

    ``lattice_mpi``: the lattice solver under ``mpirun -n P > 1`` ("distributed", default: DistributedExplicitSolver,
    its checkpoints one file per rank, resumed on the same P only; or "replicated"; ignored serially;
    csl_fem.experiments.lattice_mpi).

    ``fe_ops``: the condensed FE blocks of the partial mode ({name: CondensedOperator}, :func:`condense_blocks`;
    None: full lattice).  With FE blocks, ``dt_estimate="power"`` takes ω_max of the coupled elastic system by ARPACK
    (csl_fem.fe.coupling.coupled_omega_max; the lattice power iteration knows no FE) with the same 5 % margin."""
    tension, shear, t_stop = loading(path, v, t_end, force_scale)
    bcs = frame_bcs(meso, size, tension, shear, frame_model, grip=GRIP if grip is None else grip)
    ck_dir = checkpoint_dir or out
    ck = os.path.join(ck_dir, "checkpoint.h5") if (ck_dir and (checkpoint_every or resume)) else None
    providers, dt, sup, w_max = [], None, False, None
    ext_base = EXT_BASE
    if fe_ops:
        from csl_fem.fe.coupling import coupled_omega_max
        providers = fe_providers(model, fe_ops, bcs)
        ext_base = EXT_BASE * size / 200.0      # the band (and its extensometer) scales with the plate
        rows = None
        for pv in providers:
            pv.attach(model)
            r = pv.stiffness_rows()
            rows = r if rows is None else rows + r
        dt_bound = model.critical_time_step(rows, method="bound")
        if dt_estimate == "power":
            if not (0 < dt_factor <= 1.0):   # the explicit step below bypasses the solver's own dt_factor check
                raise ValueError(f"dt_factor = {dt_factor!r} is invalid: it must be in (0, 1] (fraction of the "
                                 "estimated critical step)")
            w_max = coupled_omega_max(model, providers, seed=0)
            dt = dt_factor * max(dt_bound, 2.0 / (1.05 * w_max))
            sup = dt > dt_bound
            dt_estimate = "bound"        # the solver's own check uses the bound; the step is given
    ck_from = lm.resume_from(ck, resume, lattice_mpi)
    solver = lm.solver(model, bcs, t_stop, lattice_mpi, resume_from=ck_from, run_params=run_params,
                       damping=damping, output_every=output_every,
                       monitors={"delta_T": extensometer(meso, size, base=ext_base)}, out_dir=out,
                       progress=progress, field_every=None, checkpoint_every=checkpoint_every if ck else None,
                       checkpoint_path=ck, dt_estimate=dt_estimate, dt_factor=dt_factor, dt=dt,
                       providers=providers, allow_supercritical=sup)
    res = lm.run(solver, resume_from=ck_from)
    h = res.history
    d = {"path": path, "frames": frame_model, "grip_mm": GRIP if grip is None else grip,
         "n_steps": int(res.n_steps), "wall_s": res.wall_s, "dt_s": res.dt, "dt_critical_s": float(res.dt_critical),
         "energy_balance_error": res.energy_balance_error,
         "peak_T_kN": float(h["T_force"].max()) / 1e3, "peak_S_kN": float(h["S_force"].max()) / 1e3,
         "min_T_kN_post_peak": float(h["T_force"][np.argmax(h["T_force"]):].min()) / 1e3,
         "W_diss_N": float(h["W_diss_N"][-1]), "W_diss_T": float(h["W_diss_T"][-1])}
    if solver.resumed_step is not None:        # only in a resumed run (the summary of a fresh run is unchanged)
        d["resumed_from_step"] = int(solver.resumed_step)
    if fe_ops:
        d["lattice"] = "partial"
        d["omega_max_coupled"] = w_max
        d["extensometer_base_mm"] = ext_base
        d["fe"] = {pv.name: {"n1": int(pv.op.n1), "n3": int(pv.op.n3), "masters": int(pv.ties.master_ids.size),
                             "lattice_face_coverage": float(pv.face_coverage), "slave_density": float(pv.slave_density),
                             "condense_s": float(pv.op.info.get("time_total_s", 0.0)),
                             "peak_energy_N_mm": float(np.max(h[f"{pv.name}_energy"]))} for pv in providers}
    main_force = h["S_force"] if (path == "shear" or path in PATH_RATIO and PATH_RATIO[path] <= 1) else h["T_force"]
    if path in PATH_SHEAR:   # paths 4: the tension peak of the displacement-controlled phase
        main_force = h["T_force"][h["time"] >= 0.4 * t_end]
    ps = peak_status(main_force, PEAK_DROP)
    # a peak counts once the load has dropped by PEAK_DROP after it (issue 13: no peak without softening)
    d["peak_reached"] = ps["peak_reached"]
    d["peak_drop_fraction"] = PEAK_DROP
    d["drop_after_peak"] = ps["drop_after_peak"]
    d["F_end_over_peak"] = ps["F_end_over_peak"]
    g = GRIP if grip is None else grip
    diss = strut_fields(model, res.S)["dissipated"]
    yc = meso.contact_point[:, 1]
    near = (yc < g + FACE_ZONE) | (yc > size - g - FACE_ZONE)
    # (partial mode: the top/bottom faces are FE, the zone holds no struts — reported as None)
    d["diss_frac_faces"] = float(diss[near].sum() / max(diss.sum(), 1e-300)) if not fe_ops else None
    if fe_ops:   # share of the dissipated energy within FACE_ZONE of the band's faces toward the FE blocks
        lo_b, hi_b = float(meso.x[:, 1].min()), float(meso.x[:, 1].max())
        near_if = (yc < lo_b + FACE_ZONE) | (yc > hi_b - FACE_ZONE)
        d["diss_frac_interfaces"] = float(diss[near_if].sum() / max(diss.sum(), 1e-300))
    if path in PATH_SHEAR:
        t2 = 0.4 * t_end
        held = h["time"] >= t2
        d["held_shear_kN"] = float(np.median(h["S_force"][held])) / 1e3
        d["peak_T_kN"] = float(h["T_force"][held].max()) / 1e3
    return res, d


def crack_png(meso, res, model, size, path, title):
    f = strut_fields(model, res.S)
    nb = [((0, size / 2 - 2.5, 0), (25, size / 2 + 2.5, 50)), ((size - 25, size / 2 - 2.5, 0), (size, size / 2 + 2.5, 50))]
    return plots.crack_map(path, meso, f["dissipated"], plane=(0, 1), title=title, notch_boxes=nb)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--path", nargs="+", default=["0"], help=f"loading paths, of {list(ALL_PATHS)} or 'all'")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--seeds", type=int, nargs="+", help="several meso-structures (mean and spread)")
    ap.add_argument("--smoke", action="store_true", help="tiny plate (100 mm, coarse), seconds")
    ap.add_argument("--rate", type=float, default=None, help="displacement rate of the controlled platens, mm/s")
    ap.add_argument("--t-end", dest="t_end", type=float, default=None,
                    help="duration of the displacement phase, s, for every path (default 6 ms, 1 ms with --smoke; "
                         f"× {PATH_DURATION} for those paths)")
    ap.add_argument("--damping", type=float, default=0.0, help="mass-proportional damping C, 1/s")
    ap.add_argument("--out", default=None, help="output directory (history CSV, PNGs)")
    ap.add_argument("--json", default=None, help="summary JSON")
    ap.add_argument("--progress", action="store_true", help="progress bar with the estimated time left")
    ap.add_argument("--checkpoint-every", dest="checkpoint_every", type=int, default=None,
                    help="write <out>/path_*/checkpoint.h5 every N steps (needs --out)")
    ap.add_argument("--resume", action="store_true", help="continue each path from its checkpoint if there is one "
                    "(refused if any option differs from the checkpointed run's)")
    ap.add_argument("--overwrite", action="store_true", help="empty a non-empty --out first")
    ap.add_argument("--dt-estimate", dest="dt_estimate", default="bound", choices=("bound", "power"),
                    help="critical step: Gershgorin bound (safe) or power iteration (larger steps)")
    ap.add_argument("--dt-factor", dest="dt_factor", type=float, default=0.9,
                    help="time step as a fraction of the estimated critical step, in (0, 1] (default 0.9)")
    ap.add_argument("--mass-scale", dest="mass_scale", type=float, default=1.0,
                    help="density multiplier (mass scaling; default 1). At a fixed platen speed it is the same "
                         "problem as a faster loading rate")
    ap.add_argument("--d0", type=float, default=None,
                    help="smallest aggregate size of the lattice, mm (default: the Section 6 mix, 4.75 mm)")
    ap.add_argument("--frames", default="sliding", choices=FRAME_MODELS,
                    help="loading-frame model: top/bottom faces sliding in x (shear through the lateral half-faces "
                         "only, default) or one rigid body per L-frame (rigid-L)")
    ap.add_argument("--grip", type=float, default=None,
                    help=f"the frames hold every node within this depth (mm) of their faces (default {GRIP} = d_a/2: "
                         "the surface nodes and the outermost aggregates); 0 = surface nodes only")
    ap.add_argument("--lattice", default="full", choices=LATTICE_MODES,
                    help="lattice extent: the whole plate (full, default) or the band |y − mid| ≤ --band with "
                         "condensed elastic FE blocks above and below (partial)")
    ap.add_argument("--skin", type=float, default=None,
                    help=f"partial: struts within this depth (mm) of the band faces glued to the FE blocks stay elastic "
                         f"(default {SKIN:g} = d_a/2; 0 = none)")
    ap.add_argument("--band", type=float, default=None,
                    help=f"half-height H of the lattice band of --lattice partial, mm (default {BAND_DEFAULT:g} for the "
                         f"200 mm plate, {BAND_DEFAULT_SMOKE:g} with --smoke); valid range: see band_range")
    lm.add_argument(ap)
    a = ap.parse_args(argv)
    # under mpirun each rank integrates its part of the lattice (--lattice-mpi distributed, the default; checkpoints
    # one file per rank) or the whole of it (replicated; csl_fem.experiments.lattice_mpi), FE regions are condensed
    # over COMM_WORLD; only rank 0 writes files and prints (csl_fem.parallel); every rank reads the checkpoints
    from csl_fem.parallel import is_root, root_only
    from csl_fem.validate import on_root, prepare_output_dir, prepare_output_file
    size, thick, nd, rate, t_end = check_args(a)     # InputError (a ValueError) naming the option
    paths = list(ALL_PATHS) if a.path == ["all"] else a.path
    seeds = a.seeds or [a.seed]
    band = None
    if a.lattice == "partial":
        band = a.band if a.band is not None else (BAND_DEFAULT_SMOKE if a.smoke else BAND_DEFAULT)
        try:
            check_band(band, size)
        except ValueError as e:
            ap.error(str(e))
    elif a.band is not None:
        ap.error(f"--band {a.band:g} mm applies to --lattice partial only (got --lattice {a.lattice})")
    if a.skin is not None and a.lattice != "partial":
        ap.error(f"--skin {a.skin:g} mm applies to --lattice partial only (got --lattice {a.lattice})")
    skin_mm = (SKIN if a.skin is None else a.skin) if band is not None else None
    if skin_mm is not None and not (np.isfinite(skin_mm) and 0 <= skin_mm < band - FRAME_BAND):
        ap.error(f"--skin {skin_mm!r} mm is invalid: it must be ≥ 0 (0 = none) and below H − {FRAME_BAND:g} = "
                 f"{band - FRAME_BAND:g} mm (the elastic skin must stay clear of the notch band)")
    # output paths created and test-written before anything is computed (rank 0; same outcome on all ranks)
    out_all = on_root(prepare_output_dir, a.out, overwrite=a.overwrite, resume=a.resume, name="--out",
                      resumable=True) if a.out else None
    json_path = on_root(prepare_output_file, a.json, name="--json") if a.json else None
    a.out, a.json = root_only(out_all), root_only(json_path)
    a.progress = a.progress and is_root()
    say = print if is_root() else (lambda *x, **k: None)
    grip = GRIP if a.grip is None else a.grip
    params = {"paths": paths, "seeds": seeds, "smoke": a.smoke, "rate_mm_s": rate, "t_end_s": a.t_end,
              "t_end_default_s": t_end, "damping_per_s": a.damping, "dt_factor": a.dt_factor,
              "dt_estimate": a.dt_estimate, "mass_scale": a.mass_scale, "d0_mm": a.d0, "frames": a.frames,
              "grip_mm": grip, "lattice": a.lattice, "band_mm": band, "skin_mm": skin_mm,
              "checkpoint_every": a.checkpoint_every, "resume": a.resume, "out": out_all, "json": json_path}
    with RunManifest(a.out, params, kind="nooru-mohamed") as man:
        summary = _run(a, params, size, thick, nd, rate, t_end, band, skin_mm, out_all, say)
        if a.json:
            write_json(a.json, summary)
        man.update(json=a.json, n_runs=len(summary["runs"]),
                   peak_reached={f"{r['path']}_seed{r['seed']}": r["peak_reached"] for r in summary["runs"]})
    return 0


def check_args(a):
    """Every option checked before anything is computed (issue 13); returns (size, thick, notch depth, rate, t_end).
    Raises csl_fem.validate.InputError naming the option, the value and the valid range."""
    from csl_fem.validate import InputError, choice, non_negative, number, positive
    lm.check_lattice_mpi(a.lattice_mpi)
    for p in (a.path if a.path != ["all"] else []):
        choice("--path", p, ALL_PATHS)
    for s in (a.seeds or [a.seed]):
        number("--seeds" if a.seeds else "--seed", s, lo=0, integer=True)
    size, thick, nd = (100.0, 25.0, 12.5) if a.smoke else (200.0, 50.0, 25.0)
    rate = positive("--rate", a.rate, "mm/s") if a.rate is not None else (40.0 if a.smoke else 10.0)
    t_end = positive("--t-end", a.t_end, "s") if a.t_end is not None else (1.0e-3 if a.smoke else 6.0e-3)
    non_negative("--damping", a.damping, "1/s")
    number("--dt-factor", a.dt_factor, lo=0, hi=1, lo_open=True, unit="(dt_factor: fraction of the critical step)")
    positive("--mass-scale", a.mass_scale)
    if a.d0 is not None:
        number("--d0", a.d0, lo=0, hi=10.0, lo_open=True, hi_open=True, unit="mm (below d_a = 10 mm)")
    if a.grip is not None:
        number("--grip", a.grip, lo=0, hi=size / 2 - FRAME_BAND, hi_open=True,
               unit=f"mm (the gripped skin must stay clear of the unframed strip |y − {size / 2:g}| ≤ {FRAME_BAND:g} mm "
                    f"of the {size:g} mm plate)")
    if a.checkpoint_every is not None:
        number("--checkpoint-every", a.checkpoint_every, lo=1, integer=True, unit="steps")
        if not a.out:
            raise InputError(f"--checkpoint-every {a.checkpoint_every} needs --out (the checkpoints are written to "
                             "<out>/path_*/checkpoint.h5): without it nothing would be written")
    if a.resume and not a.out:
        raise InputError("--resume needs --out (the directory whose path_*/checkpoint.h5 the run continues from)")
    return size, thick, nd, rate, t_end


def _run(a, params, size, thick, nd, rate, t_end, band, skin_mm, out_all, say):
    paths, seeds = params["paths"], params["seeds"]
    t0 = time.perf_counter()
    fe_ops = condense_blocks(fe_block_specs(size, thick, band, a.frames)) if band is not None else None
    rows = []
    for seed in seeds:
        if band is None:
            shape = nooru_mohamed_plate(size=size, thickness=thick, notch_depth=nd, notch_width=5.0)
            meso = generate(shape, mix_for_d0(a.d0), options=GenerationOptions(seed=seed))
        else:
            meso = band_meso(size, thick, nd, band, mix_for_d0(a.d0), seed)
        skin = interface_skin(meso, size, band, skin_mm) if (band is not None and skin_mm > 0) else None
        model = build_model(meso, mass_scale=a.mass_scale, elastic_struts=skin)
        for p in paths:
            out = os.path.join(a.out, f"path_{p}_seed{seed}") if a.out else None
            ck_dir = os.path.join(out_all, f"path_{p}_seed{seed}") if out_all else None
            t_p = a.t_end if a.t_end is not None else t_end * PATH_DURATION.get(p, 1.0)
            run_params = {k: v for k, v in params.items() if k not in ("paths", "seeds", "checkpoint_every", "resume",
                                                                        "out", "json")}
            run_params.update(path=p, seed=seed, t_end_path_s=t_p)
            res, d = run_path(meso, model, size, p, rate, t_p, out=out, progress=a.progress, damping=a.damping,
                              force_scale=(size * thick) / (200.0 * 50.0), checkpoint_every=a.checkpoint_every,
                              resume=a.resume, dt_estimate=a.dt_estimate,
                              frame_model=a.frames, grip=a.grip, dt_factor=a.dt_factor, fe_ops=fe_ops,
                              run_params=run_params, checkpoint_dir=ck_dir, lattice_mpi=a.lattice_mpi)
            d.update(seed=seed, n_struts=model.n_struts, t_end_s=t_p)
            rows.append(d)
            say(f"[nooru-mohamed] path {p:5s} seed {seed}: peak F_T = {d['peak_T_kN']:.2f} kN, peak F_S = "
                  f"{d['peak_S_kN']:.2f} kN, {d['n_steps']} steps, {d['wall_s']:.1f} s, energy error "
                  f"{d['energy_balance_error']:.1e}", flush=True)
            if out:
                h = res.history
                plots.curves(os.path.join(out, "tension.png"), [(h["delta_T"] * 1e3, h["T_force"] / 1e3, "F_T")],
                             "δ_T over 65 mm [µm]", "F_T [kN]", f"Nooru-Mohamed path {p}, seed {seed}")
                plots.curves(os.path.join(out, "shear.png"), [(h["S_disp"] * 1e3, h["S_force"] / 1e3, "F_S")],
                             "δ_S [µm]", "F_S [kN]", f"Nooru-Mohamed path {p}, seed {seed}")
                plots.energies(os.path.join(out, "energies.png"), h, h["time"] * 1e3, "time [ms]",
                               f"Nooru-Mohamed path {p}, seed {seed}")
                crack_png(meso, res, model, size, os.path.join(out, "crack.png"), f"path {p}, seed {seed}"
                          + (f" (lattice band ±{band:g} mm)" if band is not None else ""))
    summary = {"paths": paths, "seeds": seeds, "smoke": a.smoke, "frames": a.frames,
               "knobs": {"dt_factor": a.dt_factor, "dt_estimate": a.dt_estimate, "mass_scale": a.mass_scale,
                         "d0_mm": a.d0, "rate_mm_s": rate, "damping_per_s": a.damping, "lattice": a.lattice,
                         "band_mm": band, "skin_mm": skin_mm},
               "grip_mm": GRIP if a.grip is None else a.grip, "rate_mm_s": rate, "runs": rows,
               "wall_s": time.perf_counter() - t0, "n_struts": rows[0]["n_struts"] if rows else 0,
               "n_steps": int(sum(r["n_steps"] for r in rows)),
               "energy_balance_error": max((r["energy_balance_error"] for r in rows), default=0.0)}
    # issue 12: the mpi block under mpirun (collective; {} serial): the distributed solver's own, or the replicated one
    summary.update(lm.mpi_block(model.n_nodes, model.n_struts) if rows else {})
    stats = {}
    for p in paths:
        pr = [r for r in rows if r["path"] == p]
        for k in ("peak_T_kN", "peak_S_kN"):
            v = np.array([r[k] for r in pr])
            stats.setdefault(p, {})[k] = {"mean": float(v.mean()), "std": float(v.std(ddof=1)) if len(v) > 1 else 0.0}
    if "0" in paths:
        for p in PATH_SHEAR:
            if p in paths:
                red = []
                for seed in seeds:
                    p0 = [r for r in rows if r["path"] == "0" and r["seed"] == seed][0]["peak_T_kN"]
                    pp = [r for r in rows if r["path"] == p and r["seed"] == seed][0]["peak_T_kN"]
                    red.append(1 - pp / p0)
                stats[p]["reduction"] = {"mean": float(np.mean(red)), "std": float(np.std(red, ddof=1)) if len(red) > 1 else 0.0,
                                         "per_seed": red}
    summary["stats"] = stats
    summary["peak_loads_kN"] = {p: stats[p] for p in paths}
    summary["reductions"] = {p: stats[p]["reduction"] for p in PATH_SHEAR if p in stats and "reduction" in stats[p]}
    summary["paper"] = PAPER
    summary["peak_drop_fraction"] = PEAK_DROP
    summary["all_peaks_reached"] = bool(all(r["peak_reached"] for r in rows))
    return summary


if __name__ == "__main__":
    from csl_fem.validate import guarded_main
    sys.exit(guarded_main(main, prog="nooru_mohamed.py"))
