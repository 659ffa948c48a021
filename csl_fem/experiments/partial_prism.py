"""Partially latticed prism in uniaxial stretch: half CSL lattice, half condensed elastic FE (paper Sect. 5).

Units: N, mm, s, tonne (stress MPa, energy N·mm).

Geometry: prism [0, L] × [0, W] × [0, H]; the lattice fills x ∈ [0, L/2] (``SubRegion(Box)``, its face x1
is "interface_x1"), the FE block x ∈ [L/2, L] (``build_elastic_block``, interface = its xmin face, kinematic
set = its xmax face "loaded").  The FE block gets the lattice's macroscopic E, ν (measured on the same lattice
by a static uniaxial-stress test with frictionless rigid platens, or given with --E/--nu).

Loading (explicit, central differences): the lattice end x = 0 is held by a rigid platen (δ = 0), the FE end
is pulled by its kinematic set, U_1 = δ(t) along x: a slow ramp to δ = ε L, then a hold, with
mass-proportional damping C = 2 ω_min (critical for the lowest mode, computed exactly) to reach a static state.
``--lateral free`` (default): frictionless ends (only u_x prescribed; three rigid modes pinned by two lattice
nodes of the x0 face) = uniaxial stress.  ``--lateral fixed``: glued ends (u_y = u_z = 0 at both ends).

Reported: the axial force at the lattice end (platen), across the interface (−Σ P_3,x) and at the FE end
(Σ P_1,x); the interface displacement (area-weighted mean of U_3,x) against (i) the static coupled solution
(lattice stiffness + Φᵀ A_33 Φ, solved directly) and (ii) a pure dolfinx solution of the whole prism with the
lattice's macroscopic E, ν (condensed onto its mid-plane); the energy balance including the FE stored energy.

Usage::

    .venv/bin/python problems/partial_prism.py --smoke --json out.json
    .venv/bin/python problems/partial_prism.py --lateral fixed --seed 3 --out runs/prism
    .venv/bin/python problems/partial_prism.py --smoke --xi 0.2 --lc-interface 25 --tie lattice_slaves

``--tie`` picks the interface tie (``auto`` default: the lattice face nodes follow the FE interface when it has
fewer than 0.5 nodes per lattice face node, see docs/fe_coupling.md "Reverse tie"); ``--fe-mass`` adds the FE
interface mass to the FE DOFs of the reverse tie; ``--undamped`` runs without damping (energy balance check).

Installed module ``csl_fem.experiments.partial_prism``
(``python -m csl_fem.experiments.partial_prism`` runs the same); ``problems/partial_prism.py`` is its thin
command-line wrapper.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time

import numpy as np

from csl_fem.experiments import lattice_mpi as lm
from csl_fem.fe.coupling import (coupled_static_solution, couple, face_mean, frequency_range,
                                 lattice_stiffness, planar_nodal_weights)

__all__ = ["lattice_half", "measure_macroscopic", "fe_half_spec", "reference_solution", "build_prism_with_midplane",
           "run", "main"]

SMOKE = dict(L=100.0, W=50.0, H=50.0)
FULL = dict(L=200.0, W=100.0, H=100.0)


# ----------------------------------------------------------------------------------------------- lattice
def lattice_half(L, W, H, seed=1, xi=0.5, mix=None, material=None):
    """Meso-structure and model of the lattice half x ∈ [0, L/2] (face x1 → "interface_x1")."""
    from csl_fem.geometry.mesostructure import GenerationOptions, generate
    from csl_fem.geometry.shapes import Box, SubRegion
    from csl_fem.lattice.model import build_model
    meso = generate(SubRegion(Box((L / 2, W, H)), interfaces=("x1",)), mix, GenerationOptions(seed=int(seed), xi=xi))
    return meso, build_model(meso, material)


def _face_tris(meso, face):
    return meso.boundary_tris[meso.boundary_tag == meso.face_names.index(face)]


def _pins(meso):
    """Two lattice nodes of face x0 whose (y, z) / (z) DOFs remove the rigid y, z translations and the x rotation."""
    n0 = meso.nodes_on("x0")
    X = meso.x[n0]
    a = int(n0[np.argmin(X[:, 1] + X[:, 2])])
    b = int(n0[np.argmax(X[:, 1] - X[:, 2])])
    return a, b


def measure_macroscopic(meso, model, strain=1e-6):
    """Apparent E [MPa] and ν of the lattice zone from a static uniaxial-stress test along x (frictionless rigid
    platens on faces x0 and x1, rigid modes pinned), solved with the assembled elastic lattice stiffness."""
    lo = meso.x.min(axis=0)
    hi = meso.x.max(axis=0)
    a, Wd, Hd = hi - lo
    n0 = meso.nodes_on("x0")
    n1 = meso.nodes_on("interface_x1")
    d = strain * a
    pa, pb = _pins(meso)
    fixed = np.concatenate([6 * n0, 6 * n1, [6 * pa + 1, 6 * pa + 2, 6 * pb + 2]])
    vals = np.concatenate([np.zeros(len(n0)), np.full(len(n1), d), np.zeros(3)])
    U = coupled_static_solution(model, (), fixed, values=vals)
    K = lattice_stiffness(model)
    R = (K @ U.ravel()).reshape(-1, 6)
    F = float(R[n1, 0].sum())
    E = F / (Wd * Hd) / strain
    ey = (face_mean(meso.x, _face_tris(meso, "y1"), U[:, 1]) - face_mean(meso.x, _face_tris(meso, "y0"), U[:, 1])) / Wd
    ez = (face_mean(meso.x, _face_tris(meso, "z1"), U[:, 2]) - face_mean(meso.x, _face_tris(meso, "z0"), U[:, 2])) / Hd
    nu = -0.5 * (ey + ez) / strain
    return {"E": float(E), "nu": float(nu), "nu_y": float(-ey / strain), "nu_z": float(-ez / strain),
            "force_N": F, "reaction_balance": float(abs(R[n0, 0].sum() + F) / abs(F))}


# ---------------------------------------------------------------------------------------------------- FE
def fe_half_spec(L, W, H, E, nu, lc=None, lc_interface=None, lateral="free", density=2.4e-9):
    """The FE half x ∈ [L/2, L]: set 3 = its xmin face, set 1 = its xmax face ("loaded": u_x, or all if glued)."""
    from csl_fem.fe.gmsh_builders import build_elastic_block
    from csl_fem.fe.region import ElasticRegionSpec
    lc = lc if lc is not None else min(W, H) / 5.0
    return ElasticRegionSpec("fe half", build_elastic_block, E=float(E), nu=float(nu), density=density,
                             interface_groups=("interface",), kinematic_groups=("loaded",),
                             kinematic_components=(0,) if lateral == "free" else (0, 1, 2),
                             builder_kwargs={"size": (L / 2, W, H), "origin": (L / 2, 0.0, 0.0), "interface": "xmin",
                                             "loaded": "xmax", "lc": lc,
                                             "lc_interface": lc_interface if lc_interface is not None else lc})


def build_prism_with_midplane(L=100.0, W=50.0, H=50.0, x_mid=None, lc=10.0, model_name="prism_mid"):
    """gmsh builder: the whole prism as two boxes sharing the face x = x_mid; physical groups "x0", "x1", "mid",
    "domain" (for the pure-FE reference)."""
    import gmsh as g
    from csl_fem.fe.gmsh_builders import finish, set_common_options, surfaces_in_box
    xm = L / 2 if x_mid is None else float(x_mid)
    g.model.add(model_name)
    set_common_options(lc, 0.2 * lc)
    occ = g.model.occ
    b1 = occ.addBox(0, 0, 0, xm, W, H)
    b2 = occ.addBox(xm, 0, 0, L - xm, W, H)
    occ.fragment([(3, b1)], [(3, b2)])
    occ.synchronize()
    eps = 1e-6 * L
    g.model.mesh.setSize(g.model.getEntities(0), lc)
    groups = {"domain": (3, g.model.addPhysicalGroup(3, [t for d, t in g.model.getEntities(3)]))}
    for nm, x in (("x0", 0.0), ("x1", L), ("mid", xm)):
        s = surfaces_in_box((x, 0, 0), (x, W, H), eps)
        if len(s) != 1:
            raise RuntimeError(f"face {nm}: surfaces {s}")
        groups[nm] = (2, g.model.addPhysicalGroup(2, s))
    for nm, (d, t) in groups.items():
        g.model.setPhysicalName(d, t, nm)
    return finish(groups)


def reference_solution(L, W, H, E, nu, strain=1e-6, lateral="free", lc=None):
    """Pure dolfinx solution of the whole homogeneous prism (E, ν) under the same end conditions: K assembled by
    dolfinx, condensed onto the mid-plane with the ends prescribed, P_3 = 0 solved for U_3.  Returns the
    area-weighted mean mid-plane u_x [mm] and the axial force [N]."""
    from csl_fem.fe.condensation import condense
    from csl_fem.fe.region import ElasticRegionSpec, FERegion
    from mpi4py import MPI
    lc = lc if lc is not None else min(W, H) / 5.0
    spec = ElasticRegionSpec("prism reference", build_prism_with_midplane, E=float(E), nu=float(nu),
                             interface_groups=("mid",), kinematic_groups=("x0", "x1"),
                             kinematic_components=(0,) if lateral == "free" else (0, 1, 2),
                             builder_kwargs={"L": L, "W": W, "H": H, "lc": lc})
    op = condense(FERegion(spec, MPI.COMM_SELF))
    nc = len(op.kinematic_components)
    knode = np.arange(op.n1) // nc
    comp = np.tile(np.asarray(op.kinematic_components), op.n1 // nc)
    xk = op.kinematic_coords[knode, 0]
    U1 = np.where((comp == 0) & (xk > L / 2), strain * L, 0.0)
    U3 = np.linalg.lstsq(op.A33, -op.A31 @ U1, rcond=None)[0]   # A33 singular in the unpinned rigid modes
    P1 = op.reactions(U1, U3)
    w = planar_nodal_weights(op.interface_coords, 0)
    u_mid = float(w @ U3.reshape(-1, 3)[:, 0] / w.sum())
    F = float(P1[(comp == 0) & (xk > L / 2)].sum())
    return {"u_mid": u_mid, "force_N": F, "n_nodes_mid": int(op.n3 // 3),
            "residual": float(np.abs(op.interface_forces(U1, U3)).max() / max(abs(F), 1e-300))}


# -------------------------------------------------------------------------------------------------- run
def run(L=100.0, W=50.0, H=50.0, seed=1, strain=1e-6, lateral="free", E=None, nu=None, lc=None, lc_interface=None,
        xi=0.5, ramp_periods=3.0, hold_periods=5.0, damping_factor=1.0, dt_factor=0.9, output_every=20,
        out=None, op=None, reference=True, verbose=False, tie="auto", fe_mass=False, lattice_mpi="distributed"):
    """Build and run the coupled prism; returns a dict of results (see the module docstring).

    op: an already condensed operator of the FE half (e.g. condensed under MPI), else it is condensed here.
    tie, fe_mass: see :func:`csl_fem.fe.coupling.couple` ("auto": the lattice face is tied to the FE interface when
    the FE interface is much coarser than it).
    lattice_mpi: the lattice solver under ``mpirun -n P > 1`` ("distributed", default: DistributedExplicitSolver, or
    "replicated"; ignored serially; csl_fem.experiments.lattice_mpi).
    """
    from csl_fem.solver.bcs import Platen
    from csl_fem.solver.loading import PiecewiseLinear
    t0 = time.perf_counter()
    meso, model = lattice_half(L, W, H, seed, xi)
    timing = {"lattice_s": time.perf_counter() - t0}
    if E is None or nu is None:
        mac = measure_macroscopic(meso, model, strain)
        E = mac["E"] if E is None else E
        nu = mac["nu"] if nu is None else nu
    else:
        mac = {"E": E, "nu": nu, "given": True}
    t1 = time.perf_counter()
    spec = fe_half_spec(L, W, H, E, nu, lc, lc_interface, lateral)
    delta = strain * L
    n0 = meso.nodes_on("x0")
    pa, pb = _pins(meso)
    # explicit run: no pins needed with frictionless ends (the internal forces are self-equilibrated, so the three
    # free rigid modes are not excited); the static solution pins them with two x0 nodes (zero reactions)
    bcs = [Platen.displacement(n0, 0, 0.0, lateral="free" if lateral == "free" else "fixed", name="x0")]
    fixed_dyn = [6 * n0]
    if lateral == "free":
        pins = [6 * pa + 1, 6 * pa + 2, 6 * pb + 2]
    else:
        fixed_dyn += [6 * n0 + 1, 6 * n0 + 2]
        pins = []
    fixed_dyn = np.concatenate([np.asarray(f, dtype=np.int64).ravel() for f in fixed_dyn])
    fixed = np.concatenate([fixed_dyn, np.asarray(pins, dtype=np.int64)])
    # the static problem first (also gives ω_min for the damping and the ramp duration)
    prov0 = couple(model, op if op is not None else spec, "interface_x1", kinematic_history=delta, axis=0, name="fe",
                   tie=tie, fe_mass=fe_mass)
    op = prov0.op
    timing["condense_s"] = time.perf_counter() - t1
    w_min, w_max = frequency_range(model, [prov0], fixed_dyn)
    T1 = 2 * math.pi / w_min
    C = 2.0 * w_min * damping_factor
    t_ramp = ramp_periods * T1
    t_end = t_ramp + hold_periods * T1
    hist = PiecewiseLinear((0.0, t_ramp), (0.0, delta))
    prov = couple(model, op, "interface_x1", kinematic_history=hist, axis=0, name="fe", tie=tie, fe_mass=fe_mass)
    U_st, ufe_st = coupled_static_solution(model, [prov0], fixed, t=0.0, return_fe=True)
    wi = planar_nodal_weights(op.interface_coords, 0)
    u3_st = prov0.ties.phi() @ U_st[:, :3] if ufe_st[0] is None else ufe_st[0]
    u_int_static = float(wi @ u3_st[:, 0] / wi.sum())
    solver = lm.solver(model, bcs, t_end, lattice_mpi, dt_factor=dt_factor, damping=C, output_every=output_every,
                       providers=[prov], out_dir=out)
    t2 = time.perf_counter()
    res = lm.run(solver)
    timing["explicit_s"] = time.perf_counter() - t2
    h = res.history
    u_int = float(wi @ prov.U3[:, 0] / wi.sum())
    N_lat = -float(h["x0_force"][-1])
    N_int = -float(h["fe_P3_x"][-1])
    N_fe = float(h["fe_reaction"][-1])
    Nref = max(abs(N_lat), abs(N_int), abs(N_fe))
    err = np.abs(h["energy_error"])
    late = h["time"] >= 0.1 * t_end
    out_d = {
        "params": dict(L=L, W=W, H=H, seed=seed, strain=strain, lateral=lateral, lc=lc, lc_interface=lc_interface,
                       xi=xi, ramp_periods=ramp_periods, hold_periods=hold_periods, damping_factor=damping_factor,
                       dt_factor=dt_factor, tie=tie, fe_mass=fe_mass),
        "lattice": {"n_nodes": int(model.n_nodes), "n_struts": int(model.n_struts),
                    "n_interface_triangles": int(len(_face_tris(meso, "interface_x1")))},
        "fe": {"n1": op.n1, "n3": op.n3, "n_interface_nodes": op.n3 // 3, "n_masters": int(len(prov.ties.master_ids)),
               "E": float(E), "nu": float(nu), "tie": prov.tie, "n_tied_lattice_nodes": int(
                   len(prov.slave_nodes) if prov.tie == "lattice_slaves" else len(prov.ties.master_ids)),
               "n_lattice_face_nodes": int(len(np.unique(_face_tris(meso, "interface_x1")))),
               "face_coverage": float(prov.face_coverage)},
        "macroscopic": mac,
        "omega_min": w_min, "omega_max_exact": w_max, "damping_C": C, "dt": res.dt, "dt_critical": res.dt_critical,
        "dt_critical_lattice_only": float(model.critical_time_step()), "dt_exact": 2.0 / w_max,
        "n_steps": res.n_steps, "t_end": t_end,
        "force_lattice_end_N": N_lat, "force_interface_N": N_int, "force_fe_end_N": N_fe,
        "force_spread": float((max(N_lat, N_int, N_fe) - min(N_lat, N_int, N_fe)) / Nref),
        "force_uniaxial_E_N": float(E * W * H * strain),
        "u_interface": u_int, "u_interface_static": u_int_static,
        "u_interface_vs_static": float(u_int / u_int_static - 1.0),
        "energy_error_max": float(err.max()), "energy_error_max_after_10pct": float(err[late].max()),
        "E_fe": float(h["fe_energy"][-1]), "W_fe": float(h["fe_work"][-1]), "W_ext_total": float(h["W_ext"][-1]),
        "W_int_total": float(h["W_int"][-1]), "W_damp": float(h["W_damp"][-1]), "E_kin": float(h["E_kin"][-1]),
        "timing": timing,
    }
    if reference:
        t3 = time.perf_counter()
        ref = reference_solution(L, W, H, E, nu, strain, lateral, lc)
        timing["reference_s"] = time.perf_counter() - t3
        out_d["reference"] = ref
        out_d["u_interface_vs_reference"] = float(u_int / ref["u_mid"] - 1.0)
        out_d["force_vs_reference"] = float(N_int / ref["force_N"] - 1.0)
    out_d["_history"] = h
    out_d["_provider"] = prov
    if verbose:
        print(json.dumps(_public(out_d), indent=1))
    return out_d


def _public(d):
    return {k: v for k, v in d.items() if not k.startswith("_")}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--smoke", action="store_true", help=f"small prism {SMOKE} (default {FULL})")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--json", default=None, help="write the results to this JSON file")
    p.add_argument("--out", default=None, help="directory for history.csv / history.npz")
    p.add_argument("--strain", type=float, default=1e-6, help="nominal strain δ/L (keep ≲ 1e-5: elastic)")
    p.add_argument("--lateral", choices=("free", "fixed"), default="free")
    p.add_argument("--E", type=float, default=None, help="FE modulus [MPa] (default: measured on the lattice)")
    p.add_argument("--nu", type=float, default=None, help="FE Poisson ratio (default: measured)")
    p.add_argument("--lc", type=float, default=None, help="FE element size [mm] (default min(W,H)/5)")
    p.add_argument("--lc-interface", type=float, default=None, help="FE element size on the interface [mm]")
    p.add_argument("--xi", type=float, default=0.5, help="lattice surface-node spacing factor ξ (2ξd_a apart)")
    p.add_argument("--hold-periods", type=float, default=5.0)
    p.add_argument("--tie", choices=("auto", "fe_slaves", "lattice_slaves"), default="auto",
                   help="interface tie direction (auto: lattice face nodes follow a much coarser FE interface)")
    p.add_argument("--fe-mass", action="store_true", help="reverse tie: add the FE interface lumped mass")
    lm.add_argument(p)
    p.add_argument("--undamped", action="store_true", help="no damping (energy-balance check; no static end state)")
    p.add_argument("--overwrite", action="store_true", help="empty a non-empty --out first")
    a = p.parse_args(argv)
    from csl_fem.io.atomic import write_text
    from csl_fem.io.manifest import RunManifest
    from csl_fem.parallel import is_root, root_only
    from csl_fem.validate import number, on_root, positive, prepare_output_dir, prepare_output_file
    # every option checked before anything is computed (issue 13): zero where zero is meaningless is refused
    number("--seed", a.seed, lo=0, integer=True)
    number("--strain", a.strain, lo=0, hi=1e-3, lo_open=True, unit="(nominal δ/L; keep ≲ 1e-5: elastic)")
    for opt, v in (("--E", a.E), ("--lc", a.lc), ("--lc-interface", a.lc_interface)):
        if v is not None:
            positive(opt, v, "MPa" if opt == "--E" else "mm")
    if a.nu is not None:
        number("--nu", a.nu, lo=-1, hi=0.5, lo_open=True, hi_open=True)
    number("--xi", a.xi, lo=0, hi=2, lo_open=True)
    positive("--hold-periods", a.hold_periods)
    lm.check_lattice_mpi(a.lattice_mpi)
    out = on_root(prepare_output_dir, a.out, overwrite=a.overwrite, name="--out") if a.out else None
    js = on_root(prepare_output_file, a.json, name="--json") if a.json else None
    size = SMOKE if a.smoke else FULL
    with RunManifest(root_only(out), {k: v for k, v in vars(a).items()}, kind="partial-prism"):
        r = run(**size, seed=a.seed, strain=a.strain, lateral=a.lateral, E=a.E, nu=a.nu, lc=a.lc,
                lc_interface=a.lc_interface, xi=a.xi, hold_periods=a.hold_periods, out=root_only(out), tie=a.tie,
                fe_mass=a.fe_mass, damping_factor=0.0 if a.undamped else 1.0, lattice_mpi=a.lattice_mpi)
        # issue 12: the mpi block under mpirun (collective; {} serially: the serial JSON is unchanged)
        r.update(lm.mpi_block(r["lattice"]["n_nodes"], r["lattice"]["n_struts"]))
        pub = _public(r)
        txt = json.dumps(pub, indent=1, default=float)
        if is_root():
            print(txt)
        if root_only(js):
            write_text(js, txt)
    return 0


if __name__ == "__main__":
    from csl_fem.validate import guarded_main
    sys.exit(guarded_main(main, prog="partial_prism.py"))
