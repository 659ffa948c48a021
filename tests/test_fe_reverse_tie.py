"""Reverse tie: lattice face nodes as slaves of a (much coarser) FE interface.  Units: N, mm, s, tonne.

Scene: the half-lattice / half-FE prism of tests/test_coupling.py (100 × 50 × 50 mm, lattice x ∈ [0, 50], seed 1)
with ξ = 0.2 (116 lattice face nodes) and an FE half meshed at lc = 25 mm (12 FE interface nodes) — the "very
coarse" case where the FE-slave tie is +33 % too compliant (docs/fe_coupling.md).

Physics checked: the coupled prism against a pure dolfinx solution with the lattice's macroscopic E, ν
(measured −0.80 % displacement / +0.58 % force, tolerance 2 %); equilibrium across the interface (static
solution: round-off; transfer Nᵀ keeps resultant and moment); a rigid-body translation gives zero force and stays
rigid; the undamped energy balance closes with the FE DOFs' mass in it; stability at 0.9 × the provider's critical
step and instability above the exact limit of the reduced system; checkpoint/resume; the automatic tie choice and
its guards.
"""
import warnings

import numpy as np
import pytest

from csl_fem.experiments import partial_prism as pp
from csl_fem.fe.coupling import (LatticeSlaveFERegion, coupled_static_solution, couple,
                                 frequency_range, lattice_stiffness)
from csl_fem.fe.gmsh_builders import build_elastic_block
from csl_fem.fe.region import STEEL, ElasticRegionSpec
from csl_fem.lattice.model import ForceEvaluator
from csl_fem.solver.bcs import Fixed, Platen
from csl_fem.solver.explicit import ExplicitSolver, InstabilityError
from csl_fem.solver.loading import PiecewiseLinear

PRISM = dict(L=100.0, W=50.0, H=50.0)
COARSE = dict(xi=0.2, lc=25.0, lc_interface=25.0)


@pytest.fixture(scope="module")
def scene():
    """Lattice half (ξ = 0.2), its macroscopic E, ν, and the very coarse FE half condensed once."""
    meso, model = pp.lattice_half(**PRISM, seed=1, xi=0.2)
    mac = pp.measure_macroscopic(meso, model)
    spec = pp.fe_half_spec(**PRISM, E=mac["E"], nu=mac["nu"], lc=25.0, lc_interface=25.0)
    pv = couple(model, spec, "interface_x1", name="fe", kinematic_history=1e-4, axis=0)
    return meso, model, mac, pv.op


@pytest.fixture(scope="module")
def coarse_run(scene):
    _, _, mac, op = scene
    with warnings.catch_warnings():
        warnings.simplefilter("error")          # the reverse tie gives no "too coarse" warning
        return pp.run(**PRISM, seed=1, **COARSE, E=mac["E"], nu=mac["nu"], op=op, hold_periods=3.0)


# ------------------------------------------------------------------------------------- against dolfinx
def test_very_coarse_fe_interface_against_dolfinx(coarse_run):
    """12 FE interface nodes on 116 lattice face nodes: auto picks the reverse tie, all 116 face nodes are tied, and
    the prism agrees with the pure dolfinx solution like the fine interfaces do (FE-slave tie: +33 % / −35 %)."""
    r = coarse_run
    pv = r["_provider"]
    assert isinstance(pv, LatticeSlaveFERegion) and pv.tie == "lattice_slaves"
    assert r["fe"]["n_interface_nodes"] == 12 and r["fe"]["n_lattice_face_nodes"] == 116
    assert r["fe"]["n_tied_lattice_nodes"] == 116 and pv.face_coverage == 1.0
    assert r["force_spread"] < 1e-6                               # lattice end = across the interface = FE end
    assert abs(r["u_interface_vs_static"]) < 1e-6                 # the explicit loop reached the static solution
    assert abs(r["u_interface_vs_reference"]) < 0.02              # measured −0.80 %
    assert abs(r["force_vs_reference"]) < 0.02                    # measured +0.58 %
    assert r["energy_error_max"] < 1e-10                          # damped run (C = 2 ω_min), measured 2e-15


# ---------------------------------------------------------------------------------------- equilibrium
def test_equilibrium_across_the_interface(scene):
    """Static coupled solution in the loop's coordinates: the FE interface DOFs are in equilibrium with the lattice
    forces on their slaves (Nᵀ F_L + P_3 = 0), and the axial force is the same at the lattice end, across the
    interface and at the FE end, to round-off.  The transfer Nᵀ keeps the resultant and the moment of any slave
    forces (N reproduces linear fields on the planar FE facets)."""
    meso, model, _, op = scene
    delta = 1e-4
    pv = couple(model, op, "interface_x1", kinematic_history=delta, axis=0, name="fe")
    assert pv.tie == "lattice_slaves"
    n0 = meso.nodes_on("x0")
    pa, pb = pp._pins(meso)
    fixed = np.concatenate([6 * n0, [6 * pa + 1, 6 * pa + 2, 6 * pb + 2]])
    U, (ufe,) = coupled_static_solution(model, [pv], fixed, return_fe=True)
    # the slaves follow the FE interface
    N = pv.N()
    sl = pv.slave_nodes
    np.testing.assert_allclose(U[sl, :3], N @ ufe, rtol=0, atol=1e-13 * delta)
    FL = (lattice_stiffness(model) @ U.ravel()).reshape(-1, 6)
    P3 = op.interface_forces(np.full(op.n1, delta), ufe)
    P1 = op.reactions(np.full(op.n1, delta), ufe)
    Fref = np.abs(P1).sum()
    assert np.abs(N.T @ FL[sl, :3] + P3).max() < 1e-10 * Fref
    free = np.setdiff1d(np.arange(model.n_nodes), np.concatenate([n0, sl]))
    assert np.abs(FL[free]).max() < 1e-10 * Fref                   # unloaded lattice nodes in equilibrium
    N_lat = -FL[n0, 0].sum()                                       # platen force on the lattice (tension > 0)
    N_int = -P3[:, 0].sum()
    N_fe = P1.sum()
    assert N_lat > 0
    assert abs(N_int - N_lat) < 1e-10 * N_lat and abs(N_fe - N_lat) < 1e-10 * N_lat
    assert abs(FL[sl, 0].sum() - N_lat) < 1e-10 * N_lat             # the lattice pulls the FE with the same force
    # Nᵀ keeps resultant and moment (about any point) of arbitrary slave forces
    rng = np.random.default_rng(3)
    f = rng.standard_normal((sl.size, 3))
    g = N.T @ f
    Xs, Xf = model.x[sl], op.interface_coords
    c = np.array([10.0, -20.0, 30.0])
    np.testing.assert_allclose(g.sum(axis=0), f.sum(axis=0), rtol=0, atol=1e-12 * np.abs(f).sum())
    np.testing.assert_allclose(np.cross(Xf - c, g).sum(axis=0), np.cross(Xs - c, f).sum(axis=0), rtol=0,
                               atol=1e-12 * np.abs(f).sum() * 100.0)


# --------------------------------------------------------------------------------------- rigid motion
def test_rigid_translation_gives_zero_force(scene):
    """A free prism (no lattice supports) translating rigidly, the FE kinematic set moving with it: no force
    anywhere, the motion stays a rigid translation (FE interface DOFs included) and the energy is constant."""
    meso, model, _, op = scene
    v = np.array([40.0, -25.0, 15.0])                             # mm/s
    t_end = 400 * 1.5e-7
    pv = couple(model, op, "interface_x1", kinematic_history=PiecewiseLinear((0.0, 2 * t_end), (0.0, 2 * v[0] * t_end)),
                axis=0, name="fe")
    assert pv.tie == "lattice_slaves"
    V0 = np.zeros((model.n_nodes, 6))
    V0[:, :3] = v
    s = ExplicitSolver(model, [], t_end, providers=[pv], initial_velocity=V0, output_every=50)
    res = s.run()
    t = res.n_steps * res.dt
    d = np.abs(v).max() * t
    assert np.abs(res.U[:, :3] - v * t).max() < 1e-10 * d and np.abs(res.U[:, 3:]).max() < 1e-12
    assert np.abs(pv.U3 - v * t).max() < 1e-10 * d                # FE interface DOFs moved with it
    np.testing.assert_allclose(pv.V3, np.broadcast_to(v, pv.V3.shape), rtol=1e-10)
    kscale = float(model.k_rows[:, :3].max()) * d                 # force of a unit-strain-like displacement d
    F = ForceEvaluator(model)(res.U, model.new_state())
    assert np.abs(F).max() < 1e-9 * kscale
    assert np.abs(pv.P3).max() < 1e-9 * np.abs(op.A33).sum(axis=1).max() * d
    assert abs(pv.reaction()) < 1e-9 * np.abs(op.A11).sum(axis=1).max() * d
    E0 = 0.5 * model.mass.sum() * float(v @ v)
    assert res.history["E_kin"][-1] == pytest.approx(E0, rel=1e-10)
    assert res.energy_balance_error < 1e-10


# ----------------------------------------------------------------------------------------- energy balance
@pytest.mark.parametrize("fe_mass", [False, True])
def test_energy_balance_undamped(scene, fe_mass):
    """Undamped ramp + hold: the solver's balance closes to round-off with the FE interface DOFs' kinetic energy
    (lumped M_FE, vs the slaves' share the solver counts) in the provider's energy; that correction is not small
    (≫ the closure), so leaving it out would break the balance."""
    _, _, mac, op = scene
    r = pp.run(**PRISM, seed=1, **COARSE, E=mac["E"], nu=mac["nu"], op=op, damping_factor=0.0, ramp_periods=2.0,
               hold_periods=1.0, reference=False, output_every=10, fe_mass=fe_mass)
    h = r["_history"]
    assert r["_provider"].tie == "lattice_slaves" and r["_provider"].fe_mass is fe_mass
    assert np.abs(h["energy_error"]).max() < 1e-11                 # measured ≈ 2e-15
    scale = np.abs(h["W_ext"]).max()
    # measured: 1.6e-6 (lattice mass only: the lumped M_FE vs the consistent Nᵀ M_L N the slaves' velocities carry)
    # and 2.0e-3 (with the FE interface mass, which the solver does not know at all) of the input work
    assert np.abs(h["fe_energy_correction"]).max() > (2e-4 if fe_mass else 1e-7) * scale
    assert 0.3 < h["fe_energy"][-1] / h["W_int"][-1] < 0.7        # the FE stored energy is about half


# ------------------------------------------------------------------------------------------- stability
@pytest.fixture(scope="module")
def stiff(scene):
    """A 20 mm block 10× stiffer than steel (E = 2 TPa) on the ξ = 0.2 face, 12 interface nodes: its FE interface
    DOFs, not the lattice, set the critical step (Gershgorin 1.52e-7 s vs 1.90e-7 s for the lattice; exact 2.08e-7
    s)."""
    meso, model, _, _ = scene
    spec = ElasticRegionSpec("stiff", build_elastic_block, E=10 * STEEL["E"], nu=STEEL["nu"],
                             density=STEEL["density"], interface_groups=("interface",), kinematic_groups=("loaded",),
                             builder_kwargs={"size": (20.0, 50.0, 50.0), "origin": (50.0, 0.0, 0.0),
                                             "interface": "xmin", "loaded": "xmax", "lc": 25.0})
    op = couple(model, spec, "interface_x1", name="stiff").op
    n0 = meso.nodes_on("x0")
    fixed = np.concatenate([6 * n0, 6 * n0 + 1, 6 * n0 + 2])
    pv = couple(model, op, "interface_x1", name="stiff")
    assert pv.tie == "lattice_slaves"
    return meso, model, op, n0, frequency_range(model, [pv], fixed)[1]


def _stiff_solver(meso, model, op, n0, **kw):
    """Lattice end held by a glued platen, the stiff block's far face pulled along x (ramp, ε ≈ 1e-6)."""
    pv = couple(model, op, "interface_x1", name="stiff", kinematic_history=PiecewiseLinear((0.0, 1e-4), (0.0, 7e-5)),
                axis=0)
    bcs = [Platen.displacement(n0, 0, 0.0, lateral="fixed", name="x0")]
    return ExplicitSolver(model, bcs, providers=[pv], **kw)


@pytest.mark.parametrize("factor", [0.9, 1.2])
def test_stability_at_the_reported_critical_step(stiff, factor):
    """0.9 × the solver's critical step (with the provider's rows) runs stable and balanced; the rows do lower it
    below the lattice's own step and stay below the exact limit 2/ω_max of the reduced system (ARPACK, lumped M_FE).
    Above that exact limit (1.2×, still below the lattice-only limit) the run blows up: the FE interface DOFs are
    integrated with exactly the M_FE and stiffness the bound is computed from."""
    meso, model, op, n0, w_max = stiff
    s0 = _stiff_solver(meso, model, op, n0, t_end=1e-9)
    dt_c = s0.dt_crit
    assert dt_c < 0.9 * model.critical_time_step()                # the FE DOFs govern
    assert dt_c < 2.0 / w_max
    if factor < 1.0:
        dt = factor * dt_c
        r = _stiff_solver(meso, model, op, n0, t_end=800 * dt, dt=dt, output_every=50).run()
        assert np.all(np.isfinite(r.U)) and r.energy_balance_error < 1e-10
        assert r.history["x0_force"][-1] < 0 and abs(r.history["stiff_P3_x"][-1]) > 0
    else:
        dt = factor * 2.0 / w_max
        assert dt < 2.0 / frequency_range(model, [], np.concatenate([6 * n0, 6 * n0 + 1, 6 * n0 + 2]))[1]
        s = _stiff_solver(meso, model, op, n0, t_end=600 * dt, dt=dt, allow_supercritical=True, output_every=10)
        with pytest.raises(InstabilityError, match="unstable"):
            s.run()


# ----------------------------------------------------------------------------------------- checkpoints
def test_checkpoint_resume_with_reverse_tie(scene, tmp_path):
    """The FE interface DOFs (u, V^{n−1/2}, V^{n−3/2}) and the energy corrections survive a checkpoint: resuming
    gives the uninterrupted result bit for bit."""
    meso, model, _, op = scene
    n0 = meso.nodes_on("x0")

    def solver(**kw):
        pv = couple(model, op, "interface_x1", name="fe", kinematic_history=PiecewiseLinear((0.0, 1e-4), (0.0, 2e-4)),
                    axis=0)
        return ExplicitSolver(model, [Platen.displacement(n0, 0, 0.0, name="x0")], providers=[pv], t_end=1e-4,
                              damping=2e4, output_every=20, **kw)

    ref = solver().run()
    ck = tmp_path / "ck.h5"
    part = solver(checkpoint_path=str(ck)).run(max_steps=int(0.45 * ref.n_steps))
    assert not part.completed
    res = solver(checkpoint_path=str(ck)).run(resume_from=str(ck))
    assert np.array_equal(res.U, ref.U)
    for k in ("W_ext", "E_fe", "fe_reaction", "fe_u3_x", "energy_error"):
        assert np.array_equal(res.history[k], ref.history[k]), k
    assert abs(ref.history["fe_reaction"][-1]) > 0 and np.abs(ref.history["energy_error"]).max() < 1e-10


# ------------------------------------------------------------------------------------------ tie choice
def test_tie_choice_and_guards(scene):
    """auto: FE-slave tie for an FE interface at least half as dense as the lattice face, reverse below; the reverse
    tie refuses FE nodes that carry no lattice node (no mass), and BCs on tied lattice DOFs."""
    meso, model, mac, op = scene
    fine = couple(model, pp.fe_half_spec(**PRISM, E=mac["E"], nu=mac["nu"], lc=10.0, lc_interface=2.5),
                  "interface_x1", name="fine")
    assert fine.tie == "fe_slaves" and fine.slave_density > 1.0
    with pytest.raises(ValueError, match="carries no lattice node"):
        couple(model, fine.op, "interface_x1", name="fine", tie="lattice_slaves")
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        fwd = couple(model, op, "interface_x1", tie="fe_slaves")
    assert fwd.tie == "fe_slaves" and any("tie='lattice_slaves'" in str(x.message) for x in w)
    with pytest.raises(ValueError, match="tie = 'x'"):
        couple(model, op, "interface_x1", tie="x")
    pv = couple(model, op, "interface_x1", name="fe")
    sl = pv.slave_nodes[:3]
    with pytest.raises(ValueError, match="also carries a boundary condition"):
        ExplicitSolver(model, [Fixed(sl, (0,), name="pin")], 1e-6, providers=[pv])


# ------------------------------------------------------------------------------- mixed tie directions
def test_both_tie_directions_in_one_scene(scene):
    """The lattice half between two FE blocks: the very coarse one on x1 (reverse tie, pulled along x) and a finer
    one on x0 (FE-slave tie, far face held).  Static solution of the reduced system with both ties: the pulling
    force goes through the whole chain (the two FE reactions balance to round-off).  Explicit, undamped: both
    providers in one loop keep the energy balance closed to round-off."""
    meso, model, mac, op = scene
    spec0 = ElasticRegionSpec("left", build_elastic_block, E=mac["E"], nu=mac["nu"], density=2.4e-9,
                              interface_groups=("interface",), kinematic_groups=("loaded",),
                              builder_kwargs={"size": (20.0, 50.0, 50.0), "origin": (-20.0, 0.0, 0.0),
                                              "interface": "xmax", "loaded": "xmin", "lc": 12.5,
                                              "lc_interface": 5.0})
    left = couple(model, spec0, "x0", name="left")
    assert left.tie == "fe_slaves"
    delta = 1e-4
    right0 = couple(model, op, "interface_x1", kinematic_history=delta, axis=0, name="fe")
    assert right0.tie == "lattice_slaves"
    U_st, (u0, ufe) = coupled_static_solution(model, [left, right0], return_fe=True)
    assert u0 is None
    np.testing.assert_allclose(U_st[right0.slave_nodes, :3], right0.N() @ ufe, rtol=0, atol=1e-13 * delta)
    P1r = op.reactions(np.full(op.n1, delta), ufe)
    P1l = left.op.reactions(None, left.ties.phi() @ U_st[:, :3])
    assert P1r.sum() > 0
    assert abs(P1r.sum() + P1l[0::3].sum()) < 1e-9 * P1r.sum()
    w_min, w_max = frequency_range(model, [left, right0])
    assert 0 < w_min < w_max
    T1 = 2 * np.pi / w_min
    right = couple(model, op, "interface_x1", kinematic_history=PiecewiseLinear((0.0, T1), (0.0, delta)), axis=0,
                   name="fe")
    left = couple(model, left.op, "x0", name="left")
    res = ExplicitSolver(model, [], T1, providers=[left, right], output_every=20).run()
    h = res.history
    assert h["fe_reaction"][-1] > 0 and h["left_reaction_x"][-1] < 0
    assert np.abs(h["energy_error"]).max() < 1e-10


def test_interface_triangles_npz_and_fallback(scene, tmp_path):
    """The FE surface triangles travel with the operator (npz round trip); an operator without them (older npz,
    assembled by hand) gets a planar Delaunay triangulation.  Either way N is a P1 interpolation on the face:
    it reproduces an affine displacement field exactly at every lattice face node."""
    import dataclasses
    from csl_fem.fe.condensation import CondensedOperator
    meso, model, _, op = scene
    assert op.interface_triangles is not None and op.interface_triangles.shape[1] == 3
    path = tmp_path / "op.npz"
    op.save_npz(path)
    op2 = CondensedOperator.load_npz(path)
    np.testing.assert_array_equal(op2.interface_triangles, op.interface_triangles)
    bare = dataclasses.replace(op, interface_triangles=None, interface_triangle_group=None)
    G = np.array([[1.0, 0.3, -0.2], [0.1, -0.5, 0.4], [0.2, 0.1, 0.7]]) * 1e-5
    for o in (op2, bare):
        pv = couple(model, o, "interface_x1", tie="lattice_slaves")
        u_fe = o.interface_coords @ G.T + np.array([1e-4, -2e-4, 3e-4])
        u_l = pv.N() @ u_fe
        exact = model.x[pv.slave_nodes] @ G.T + np.array([1e-4, -2e-4, 3e-4])
        assert pv.slave_nodes.size == 116
        np.testing.assert_allclose(u_l, exact, rtol=0, atol=1e-12 * np.abs(exact).max())


# ------------------------------------------------------------------------- static state of the provider
def _static_prism(meso, model, op, delta=1e-4):
    """The coarse prism in uniaxial stretch: lattice end x0 held along x (three rigid modes pinned), the FE end
    pulled by δ [mm]; the reverse-tie provider and its held DOFs."""
    pv = couple(model, op, "interface_x1", kinematic_history=delta, axis=0, name="fe")
    assert pv.tie == "lattice_slaves"
    n0 = meso.nodes_on("x0")
    pa, pb = pp._pins(meso)
    fixed = np.concatenate([6 * n0, [6 * pa + 1, 6 * pa + 2, 6 * pb + 2]])
    return pv, n0, fixed


def test_static_solution_sets_the_reverse_provider_state(scene):
    """Issue 10 defect: the four-point-shear pattern coupled_static_solution → pv.forces(U) → pv.reaction() with the
    reverse tie returned A_11 δ (the FE region's stiffness with its interface held at zero, 358 kN/mm in the 4PS
    scene) because the provider kept its own FE DOFs at zero.  Now the static solution puts the provider in the
    static state: the reaction and the history columns are those of the static solution (reaction = the force at
    the lattice end, P_3 balances P_1), and a run that then starts from rest with the same provider is the same,
    bit for bit, as one with a fresh provider."""
    meso, model, _, op = scene
    delta = 1e-4
    pv, n0, fixed = _static_prism(meso, model, op, delta)
    U, (ufe,) = coupled_static_solution(model, [pv], fixed, return_fe=True)
    FL = (lattice_stiffness(model) @ U.ravel()).reshape(-1, 6)
    N_lat = -FL[n0, 0].sum()                                       # the lattice end's support force (tension > 0)
    pv.forces(U, 0.0)
    R = pv.reaction()
    assert N_lat > 0
    assert R == pytest.approx(N_lat, rel=1e-9)                     # was A_11 δ: ≈ 3.7 × N_lat here
    assert R == pytest.approx(op.reactions(np.full(op.n1, delta), ufe).sum(), rel=1e-12)
    np.testing.assert_array_equal(pv.U3, ufe)
    rec = pv.record()
    assert rec["fe_P3_x"] == pytest.approx(-N_lat, rel=1e-9)
    E_lat = 0.5 * float(U.ravel() @ (lattice_stiffness(model) @ U.ravel()))
    assert rec["fe_energy"] == pytest.approx(op.stored_energy(np.full(op.n1, delta), ufe), rel=1e-12)
    assert rec["fe_energy"] + E_lat == pytest.approx(0.5 * N_lat * delta, rel=1e-9)   # Clapeyron: ½ N δ
    # the same provider in a run from rest (U = 0 at t = 0): its static state is dropped, the run is a fresh one
    hist = PiecewiseLinear((0.0, 2e-5), (0.0, delta))

    def run(p):
        return ExplicitSolver(model, [Platen.displacement(n0, 0, 0.0, name="x0")], 4e-5, providers=[p],
                              output_every=20).run()
    pv2 = couple(model, op, "interface_x1", kinematic_history=hist, axis=0, name="fe")
    coupled_static_solution(model, [pv2], fixed)
    r_used = run(pv2)
    r_fresh = run(couple(model, op, "interface_x1", kinematic_history=hist, axis=0, name="fe"))
    assert np.array_equal(r_used.U, r_fresh.U)
    for k in ("fe_reaction", "fe_u3_x", "E_fe", "energy_error"):
        assert np.array_equal(r_used.history[k], r_fresh.history[k]), k


def test_reverse_provider_refuses_a_stale_state(scene):
    """A reverse-tie provider asked for forces at lattice displacements its FE DOFs do not follow (no static state,
    no explicit step) refuses with a message naming the region and the way out, instead of returning the forces
    of its own (zero) FE state."""
    meso, model, _, op = scene
    pv, n0, fixed = _static_prism(meso, model, op)
    pv_other, _, _ = _static_prism(meso, model, op)
    U = coupled_static_solution(model, [pv_other], fixed)
    with pytest.raises(RuntimeError, match=r"FE region 'fe'.*coupled_static_solution"):
        pv.forces(U, 0.0)
    pv.forces(np.zeros_like(U), 0.0)                                # at rest: a fresh state is consistent
    assert pv.reaction() == pytest.approx(1e-4 * float(op.A11.sum()), rel=1e-12)   # set 1: u_x only, U_3 = 0


def test_reverse_tie_static_stiffness_against_dolfinx(scene):
    """The static coupled solution with the reverse tie (the loop's reduced coordinates) against a pure dolfinx
    solution of the whole prism with the lattice's macroscopic E, ν: axial stiffness and mid-plane displacement
    within 2 % (measured: force +0.58 %, interface displacement −0.80 %, as the explicit loop's end state)."""
    meso, model, mac, op = scene
    L, W, H = PRISM["L"], PRISM["W"], PRISM["H"]
    strain = 1e-6
    delta = strain * L
    pv, n0, fixed = _static_prism(meso, model, op, delta)
    U, (ufe,) = coupled_static_solution(model, [pv], fixed, return_fe=True)
    pv.forces(U, 0.0)
    N = pv.reaction()
    ref = pp.reference_solution(L, W, H, mac["E"], mac["nu"], strain, "free", COARSE["lc"])
    from csl_fem.fe.coupling import planar_nodal_weights
    w = planar_nodal_weights(op.interface_coords, 0)
    u_mid = float(w @ ufe[:, 0] / w.sum())
    assert abs(N / ref["force_N"] - 1.0) < 0.02
    assert abs(u_mid / ref["u_mid"] - 1.0) < 0.02
    assert ref["residual"] < 1e-8


def test_omega_max_with_the_reverse_tie(scene):
    """Issue 10 defect: coupled_omega_max refused the reverse tie (pointing to a private function).  It now works
    in the loop's reduced coordinates with the lumped M_FE (the provider's dof_mass()) and agrees with
    frequency_range on the same free system; the solver's Gershgorin step stays below the exact 2/ω_max."""
    from csl_fem.fe.coupling import coupled_omega_max
    meso, model, _, op = scene
    pv = couple(model, op, "interface_x1", name="fe")
    assert pv.tie == "lattice_slaves"
    w = coupled_omega_max(model, [pv], seed=1)
    w_ref = frequency_range(model, [pv])[1]
    assert w == pytest.approx(w_ref, rel=1e-6)
    assert w > frequency_range(model, [])[1] * 0.5
    s = ExplicitSolver(model, [], 1e-9, providers=[pv])
    assert s.dt_crit < 2.0 / w
    np.testing.assert_array_equal(pv.dof_mass(), pv.M)
    assert pv.dof_velocities().shape == (op.n3 // 3, 3)


def test_fe_mass_on_fe_nodes_that_carry_no_lattice_node(scene):
    """With fe_mass=True an FE interface node that carries no lattice node still has the FE mass, so the reverse
    tie accepts it; its initial velocity (the mass-weighted mean of the slaves it carries, of which it has none) is
    zero, not 0/0 = NaN (was: InstabilityError at step 0, "NaN in the velocities").  The run is stable and its
    energy balance closes."""
    meso, model, mac, _ = scene
    fine = couple(model, pp.fe_half_spec(**PRISM, E=mac["E"], nu=mac["nu"], lc=10.0, lc_interface=2.5),
                  "interface_x1", name="fine", tie="fe_slaves").op
    pv = couple(model, fine, "interface_x1", name="fe", tie="lattice_slaves", fe_mass=True,
                kinematic_history=PiecewiseLinear((0.0, 2e-5), (0.0, 1e-4)), axis=0)
    carried = np.zeros(fine.n3 // 3)
    np.add.at(carried, pv.ties.masters, pv.ties.coeffs)
    assert np.any(carried == 0) and np.all(pv.dof_mass() > 0)
    n0 = meso.nodes_on("x0")
    res = ExplicitSolver(model, [Platen.displacement(n0, 0, 0.0, name="x0")], 3e-5, providers=[pv],
                         output_every=20).run()
    assert np.all(np.isfinite(res.U)) and np.all(np.isfinite(pv.dof_velocities()))
    assert res.history["fe_reaction"][-1] > 0 and res.energy_balance_error < 1e-10


# ------------------------------------------------------------------------------------ provider protocol
def test_typed_step_context_gives_the_same_run(scene):
    """The provider protocol (csl_fem.solver.provider): a provider that only implements the typed constrain(ctx)
    (the default constrain_velocities packs the solver's arguments into a frozen StepContext) runs bit for bit like
    the positional form; the context cannot be rebound; providers with DOFs of their own expose their mass and
    velocities (dof_mass, dof_velocities), the others return None."""
    import dataclasses
    from csl_fem.fe.coupling import CondensedFERegion
    from csl_fem.solver.provider import ForceProvider, StepContext
    meso, model, _, op = scene
    n0 = meso.nodes_on("x0")

    class Typed(LatticeSlaveFERegion):
        constrain_velocities = ForceProvider.constrain_velocities      # → constrain(StepContext(...))

    def run(cls):
        pv = couple(model, op, "interface_x1", name="fe", kinematic_history=PiecewiseLinear((0.0, 2e-5), (0.0, 1e-4)),
                    axis=0)
        pv.__class__ = cls
        res = ExplicitSolver(model, [Platen.displacement(n0, 0, 0.0, name="x0")], providers=[pv], t_end=3e-5,
                             damping=2e4, output_every=20).run()
        return res, pv
    (r0, p0), (r1, p1) = run(LatticeSlaveFERegion), run(Typed)
    assert np.array_equal(r0.U, r1.U)
    for k in ("fe_reaction", "E_fe", "energy_error"):
        assert np.array_equal(r0.history[k], r1.history[k]), k
    assert abs(r0.history["fe_reaction"][-1]) > 0
    np.testing.assert_array_equal(p1.dof_velocities(), p0.dof_velocities())
    assert p0.dof_mass().sum() == pytest.approx(model.mass[p0.slave_nodes].sum(), rel=1e-12)   # Σ N = 1
    ctx = StepContext(step=0, t=0.0, dt=1.0, damping=0.0, a=1.0, b=0.5, V=None, Vn=None, F=None, Fext=None)
    with pytest.raises(dataclasses.FrozenInstanceError):
        ctx.dt = 2.0
    fwd = couple(model, op, "interface_x1", name="fwd", tie="fe_slaves")
    assert isinstance(fwd, CondensedFERegion) and not isinstance(fwd, LatticeSlaveFERegion)
    assert fwd.dof_mass() is None and fwd.dof_velocities() is None and fwd.controlled_dofs() is None
