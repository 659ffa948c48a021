"""Condensed FE regions in the explicit lattice loop (paper Sect. 5, eqs. (18)–(27)).  Units: N, mm, s, tonne.

Physics checked: the coupled patch test (half-lattice / half-FE prism in uniaxial stretch: equal axial force at
both ends and across the interface, interface displacement against a pure dolfinx solution with the lattice's
macroscopic E, ν), stability with a steel region (critical step with the FE stiffness rows, refusal above it,
runtime detection above the true limit), extreme FE/lattice interface resolutions, the energy balance with the
FE region in it, and identical histories with a 2-rank (MPI) condensation.

The MPI test re-launches this file as a worker: ``python tests/test_coupling.py --mpi-worker OUT.npz``.
"""
import os
import shutil
import subprocess
import sys
import tracemalloc
import warnings

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

from csl_fem.experiments import partial_prism as pp
from csl_fem.fe.coupling import (CondensedFERegion, InterfaceMismatchError, couple, frequency_range,
                                 lattice_stiffness)
from csl_fem.fe.gmsh_builders import build_elastic_block
from csl_fem.fe.region import STEEL, ElasticRegionSpec
from csl_fem.lattice.model import ForceEvaluator
from csl_fem.solver.bcs import Platen
from csl_fem.solver.explicit import ExplicitSolver, InstabilityError
from csl_fem.solver.loading import PiecewiseLinear

PRISM = dict(L=100.0, W=50.0, H=50.0)      # lattice x ∈ [0, 50], FE x ∈ [50, 100]
MPI_E, MPI_NU = 27000.0, 0.2               # fixed FE values of the MPI comparison


@pytest.fixture(scope="module")
def half():
    """The 50 mm lattice half (seed 1, 247 nodes) and its macroscopic E, ν."""
    meso, model = pp.lattice_half(**PRISM, seed=1)
    return meso, model, pp.measure_macroscopic(meso, model)


@pytest.fixture(scope="module")
def fe_half(half):
    meso, model, mac = half
    spec = pp.fe_half_spec(**PRISM, E=mac["E"], nu=mac["nu"])
    return couple(meso, spec, "interface_x1", name="fe").op


@pytest.fixture(scope="module")
def patch_run():
    """The coupled patch test: frictionless ends, ε = 1e-6, ramp + hold with C = 2 ω_min."""
    return pp.run(**PRISM, seed=1, lateral="free")


# --------------------------------------------------------------------------------------------- units
def test_lattice_stiffness_reproduces_internal_forces(half):
    """The assembled elastic stiffness used by the static reference is the solver's F(U) (elastic range)."""
    meso, model, _ = half
    rng = np.random.default_rng(0)
    U = rng.standard_normal((model.n_nodes, 6)) * 1e-7
    U[:, 3:] *= 1e-2
    F = ForceEvaluator(model)(U, model.new_state())
    KU = (lattice_stiffness(model) @ U.ravel()).reshape(-1, 6)
    assert np.abs(F - KU).max() <= 1e-10 * np.abs(F).max()


@pytest.mark.parametrize("space", ["slave", "master"])
def test_provider_forces_reactions_energy_and_work(half, fe_half, space):
    """Both per-step bases: slave (U3 = Φ u_M, P3, Φᵀ P3) and master (Φᵀ A33 Φ folded once)."""
    meso, model, _ = half
    op = fe_half
    T = 1e-4
    hist = PiecewiseLinear((0.0, T), (0.0, 1e-4))
    pv = couple(meso, op, "interface_x1", kinematic_history=hist, axis=0, name="fe", space=space)
    assert pv.mode == "scalar" and pv.face_coverage == 1.0 and pv.space == space
    rng = np.random.default_rng(1)
    U = rng.standard_normal((model.n_nodes, 6)) * 1e-5
    Phi = pv.ties.phi()
    u3 = Phi @ U[:, :3]
    n1 = op.n1
    # forces = Φᵀ P3 on the translations, nothing on the rotations
    t = 0.3 * T
    U1 = np.full(n1, hist(t))
    F = pv.forces(U, t)
    P3 = op.interface_forces(U1, u3)
    np.testing.assert_allclose(F[:, :3], Phi.T @ P3, rtol=0, atol=1e-12 * np.abs(P3).max())
    assert np.all(F[:, 3:] == 0.0)
    assert pv.reaction() == pytest.approx(op.reactions(U1, u3).sum(), rel=1e-12)
    assert pv.energy() == pytest.approx(op.stored_energy(U1, u3), rel=1e-12)
    rec = pv.record()
    assert rec["fe_P3_x"] == pytest.approx(P3.reshape(-1, 3)[:, 0].sum(), rel=1e-12, abs=1e-12)
    assert rec["fe_reaction"] + rec["fe_P3_x"] == pytest.approx(0.0, abs=1e-9 * abs(rec["fe_reaction"]))
    # the same buffer every step (no per-step allocation of the result), and no allocation at all
    assert pv.forces(U, 0.31 * T) is F
    for k in range(20):   # warm-up: one-off lazy initialisations (Numba dispatch caches) are not per-step costs
        pv.forces(U, (0.30 + 0.0005 * k) * T)
    # np.dot(..., out=) leaves ~120 B of cyclic garbage inside NumPy's dispatch now and then, freed by the cyclic
    # GC at its own moments: the smallest peak of three traced loops is the per-step allocation of forces() itself
    peaks = []
    for rep in range(3):
        tracemalloc.start()
        for k in range(200):
            pv.forces(U, (0.31 + 0.001 * k) * T)
        peaks.append(tracemalloc.get_traced_memory()[1])
        tracemalloc.stop()
    peak = min(peaks)
    assert peak < 4096, f"forces() allocated {peak} bytes over 200 calls"
    # the work of P1 on U1 at fixed U3 is exactly the change of stored energy (trapezoid, quadratic energy);
    # the time going back (a new run) resets it
    pv.forces(U, 0.0)
    E0 = pv.energy()
    assert pv.external_work() == 0.0
    for t in np.linspace(0, T, 11)[1:]:
        pv.forces(U, t)
    assert pv.external_work() == pytest.approx(pv.energy() - E0, rel=1e-12)
    # vector mode (U1(t) in full) gives the same forces, reaction, energy and work
    pvv = CondensedFERegion(op, pv.ties, lambda t: np.full(n1, hist(t)), axis=0, name="fev",
                            space="slave" if space == "master" else "master")
    assert pvv.mode == "vector"
    pvv.forces(U, 0.0)
    for t in np.linspace(0, T, 11)[1:]:
        Fv = pvv.forces(U, t)
    np.testing.assert_allclose(Fv, pv.forces(U, T), rtol=0, atol=1e-12 * np.abs(F).max())
    assert pvv.energy() == pytest.approx(pv.energy(), rel=1e-12)
    assert pvv.external_work() == pytest.approx(pv.external_work(), rel=1e-10)
    assert pvv.reaction() == pytest.approx(pv.reaction(), rel=1e-12)


def test_stiffness_rows_bound_the_fe_block(half, fe_half):
    """Exact master-block rows ≤ master_stiffness_bounds rows (both valid Gershgorin sums of Φᵀ A33 Φ)."""
    meso, model, _ = half
    ex = CondensedFERegion(fe_half, couple(meso, fe_half, "interface_x1").ties, rows="exact").stiffness_rows()
    bd = CondensedFERegion(fe_half, couple(meso, fe_half, "interface_x1").ties, rows="bound").stiffness_rows()
    assert np.all(ex <= bd * (1 + 1e-12)) and ex[:, :3].max() > 0 and np.all(ex[:, 3:] == 0)


def test_interface_mismatch_raises(half):
    meso, model, mac = half

    def block(size=(50.0, 50.0, 50.0), origin=(50.0, 0.0, 0.0)):
        return ElasticRegionSpec("block", build_elastic_block, E=mac["E"], nu=mac["nu"],
                                 interface_groups=("interface",), kinematic_groups=("loaded",),
                                 builder_kwargs={"size": size, "origin": origin, "interface": "xmin",
                                                 "loaded": "xmax", "lc": 12.5})
    with pytest.raises(InterfaceMismatchError, match=r"lattice face 'x9' is unknown.*interface_x1"):
        couple(meso, block(), "x9")
    # shifted off the lattice face by 1 mm: caught by the bounding boxes
    with pytest.raises(InterfaceMismatchError, match=r"'block'.*\[51\.\.51.*interface_x1.*\[50\.\.50.*extends beyond"):
        couple(meso, block(origin=(51.0, 0.0, 0.0)), "interface_x1", match="contained")
    # by 5e-5 mm (inside the box tolerance, beyond the tie distance tolerance): the slave and its distance are named
    with pytest.raises(InterfaceMismatchError, match=r"'block'.*interface_x1.*slave 0 .*nearest triangle 5e-05 mm"):
        couple(meso, block(origin=(50.00005, 0.0, 0.0)), "interface_x1")
    # larger than the face / smaller than the face
    with pytest.raises(InterfaceMismatchError, match=r"extends beyond the lattice face"):
        couple(meso, block(size=(50.0, 60.0, 50.0)), "interface_x1")
    small = block(size=(50.0, 30.0, 30.0), origin=(50.0, 10.0, 10.0))
    with pytest.raises(InterfaceMismatchError, match=r"do not cover the same area.*match='contained'"):
        couple(meso, small, "interface_x1")
    pv = couple(meso, small, "interface_x1", match="contained")
    assert pv.ties.n_slaves == pv.op.n3 // 3


# ------------------------------------------------------------------------------------- (a) patch test
def test_patch_test_uniaxial_prism(patch_run):
    r = patch_run
    N = (r["force_lattice_end_N"], r["force_interface_N"], r["force_fe_end_N"])
    assert min(N) > 0
    assert r["force_spread"] < 0.01                                   # equal force at both ends and across
    # the explicit loop reached the static coupled solution (lattice K + Φᵀ A33 Φ solved directly)
    assert abs(r["u_interface_vs_static"]) < 1e-4
    # the interface displacement and the force agree with a dolfinx solution of the homogeneous prism
    # with the lattice's macroscopic E, ν (measured on the same lattice): seed 1 gives −0.8 % and −0.2 %
    assert abs(r["u_interface_vs_reference"]) < 0.03
    assert abs(r["force_vs_reference"]) < 0.03
    assert 0.15 < r["fe"]["nu"] < 0.25 and 2e4 < r["fe"]["E"] < 4e4


# ---------------------------------------------------------------------------------- (d) energy balance
def test_energy_balance_with_fe_region(patch_run):
    """Undamped: the trapezoidal FE work + the central-difference energy close to round-off; the FE stored
    energy is about half the total, so leaving it out would break the balance by ~50 %."""
    r = pp.run(**PRISM, seed=1, lateral="free", damping_factor=0.0, ramp_periods=2.0, hold_periods=1.0,
               reference=False, output_every=10)
    h = r["_history"]
    assert np.abs(h["energy_error"]).max() < 1e-3
    share = h["fe_energy"][-1] / h["W_int"][-1]
    assert 0.3 < share < 0.7
    # damped (the patch run): the solver's damping work C Δt Σ m (V^{n+1/2})² is first order, which shows
    # as ≈1 % while the energies are tiny at the start of the ramp, and drops below 0.1 % after
    hd = patch_run["_history"]
    late = hd["time"] > 0.1 * hd["time"][-1]
    assert np.abs(hd["energy_error"][late]).max() < 0.01
    assert np.abs(hd["energy_error"]).max() < 0.02
    assert patch_run["E_fe"] == pytest.approx(hd["fe_energy"][-1])


# ----------------------------------------------------------------------------------------- (b) steel
@pytest.fixture(scope="module")
def steel(half):
    """A 20 mm steel block (E = 200 GPa) glued on the lattice face x1, its far face held (U1 = 0)."""
    meso, model, _ = half
    spec = ElasticRegionSpec("steel", build_elastic_block, E=STEEL["E"], nu=STEEL["nu"], density=STEEL["density"],
                             interface_groups=("interface",), kinematic_groups=("loaded",),
                             builder_kwargs={"size": (20.0, 50.0, 50.0), "origin": (50.0, 0.0, 0.0),
                                             "interface": "xmin", "loaded": "xmax", "lc": 10.0})
    op = couple(meso, spec, "interface_x1").op
    n0 = meso.nodes_on("x0")
    fixed = np.concatenate([6 * n0, 6 * n0 + 1, 6 * n0 + 2])
    w_lat = frequency_range(model, [], fixed)[1]
    pv = couple(meso, op, "interface_x1", name="steel")
    w_cpl = frequency_range(model, [pv], fixed)[1]
    return meso, model, op, n0, w_lat, w_cpl


def _steel_solver(meso, model, op, n0, **kw):
    """Lattice end x0 pulled by a glued platen (ε ≈ 1e-6 over 1 000 steps of the critical step), steel held."""
    pv = couple(meso, op, "interface_x1", name="steel")
    bcs = [Platen.displacement(n0, 0, PiecewiseLinear((0.0, 3e-4), (0.0, -5e-5)), name="x0")]
    return ExplicitSolver(model, bcs, providers=[pv], **kw)


def test_steel_region_critical_step(steel):
    meso, model, op, n0, w_lat, w_cpl = steel
    s = _steel_solver(meso, model, op, n0, t_end=1e-9)
    dt_c = s.dt_crit
    # the steel stiffness on the masters lowers the critical step; the Gershgorin step is below the true one
    assert dt_c < 0.85 * model.critical_time_step()
    assert dt_c < 2.0 / w_cpl
    assert 2.0 / w_cpl < 0.85 * 2.0 / w_lat          # the steel really lowers the true limit too
    # 0.95 × the critical step runs stable (energy balanced), 1.1 × is refused
    r = _steel_solver(meso, model, op, n0, t_end=800 * 0.95 * dt_c, dt=0.95 * dt_c, output_every=50).run()
    assert np.all(np.isfinite(r.U)) and r.energy_balance_error < 0.01
    assert abs(r.history["steel_reaction_x"][-1]) > 0
    with pytest.raises(ValueError, match="above the critical time step"):
        _steel_solver(meso, model, op, n0, t_end=1e-6, dt=1.1 * dt_c)


@pytest.mark.parametrize("factor", [0.9, 1.15, 1.5])
def test_steel_region_supercritical_detected(steel, factor):
    """Above the true limit 2/ω_max of the coupled system (ARPACK) the runtime detector stops the run; just below
    it (0.9×, already above the solver's Gershgorin step) the run is stable.  At 1.15× the step is still below
    the lattice-only limit: only the FE stiffness makes it unstable."""
    meso, model, op, n0, w_lat, w_cpl = steel
    dt = factor * 2.0 / w_cpl
    if factor < 1.2:
        assert dt < 2.0 / w_lat
    s = _steel_solver(meso, model, op, n0, t_end=600 * dt, dt=dt, allow_supercritical=True, output_every=10)
    assert dt > s.dt_crit
    if factor < 1.0:
        r = s.run()
        assert np.all(np.isfinite(r.U)) and r.energy_balance_error < 0.01
    else:
        with pytest.raises(InstabilityError, match="unstable"):
            s.run()


# ------------------------------------------------------------------------------ (c) interface extremes
def test_fine_fe_interface_on_coarse_lattice():
    """510 FE interface nodes (lc 2.5 mm) on a lattice face of 26 nodes (10 mm spacing)."""
    r = pp.run(**PRISM, seed=1, lc_interface=2.5, hold_periods=3.0)
    assert r["fe"]["n_interface_nodes"] > 15 * r["fe"]["n_masters"]
    assert r["force_spread"] < 0.01
    assert abs(r["u_interface_vs_static"]) < 1e-4
    assert abs(r["u_interface_vs_reference"]) < 0.03 and abs(r["force_vs_reference"]) < 0.03


@pytest.mark.parametrize("xi, tol", [(0.5, 0.10), (0.2, 0.50)])
def test_coarse_fe_interface_on_fine_lattice(xi, tol):
    """12 FE interface nodes (lc 25 mm) on a lattice face of 26 nodes (ξ = 0.5, 10 mm spacing) or 116 nodes
    (ξ = 0.2, 4 mm spacing).

    Equilibrium stays exact (equal forces at both ends and across the interface) and the explicit loop reaches
    the static coupled solution.  The interface displacement, however, is sampled at 12 points only, and the force
    reaches the lattice only through the masters (the vertices of the lattice triangles that contain FE nodes:
    all 26 nodes for ξ = 0.5, 31 % of the face for ξ = 0.2).  The face is gripped at points and the local
    deformation around them makes the coupled prism more compliant than the continuum: measured +4.8 % / −6.5 %
    (interface displacement / force) for 0.46 FE nodes per lattice face node, +33 % / −35 % for 0.10.  Hence the
    relaxed tolerances (10 %, and 50 % for the extreme case), the sign check (always more compliant, never
    stiffer), and the warning that ``couple`` gives below 0.5 FE nodes per lattice face node.  This is the FE-slave
    tie forced with ``tie="fe_slaves"``; ``couple``'s default (``"auto"``) ties the lattice face to such a coarse
    FE interface instead (tests/test_fe_reverse_tie.py: −0.8 % / +0.6 % for the 12 / 116 case)."""
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        r = pp.run(**PRISM, seed=1, xi=xi, lc=25.0, lc_interface=25.0, hold_periods=3.0, tie="fe_slaves")
    pv = r["_provider"]
    assert pv.tie == "fe_slaves" and pv.ties.n_slaves == 12 and pv.slave_density < 0.5
    assert any("much coarser than the lattice surface" in str(x.message) for x in w)
    assert r["force_spread"] < 0.01
    assert abs(r["u_interface_vs_static"]) < 1e-4
    assert 0 < r["u_interface_vs_reference"] < tol and -tol < r["force_vs_reference"] < 0


# ------------------------------------------------------------------------------- notched beam (smoke)
def test_notched_beam_with_steel_spreader_smoke():
    """Lattice central zone, FE ends on supports, steel spreader beam on the lattice's top face: the run ends
    in equilibrium (actuator = Σ supports, actuator = Σ bearings) at the static coupled solution."""
    from csl_fem.experiments import partial_notched_beam as nb
    r = nb.run(nb.SMOKE, seed=1)
    assert r["actuator_force_N"] > 0 and r["bearing_1_N"] > 0 and r["bearing_2_N"] > 0
    assert r["support_left_N"] > 0 and r["support_right_N"] > 0
    assert r["steel_self_equilibrium"] < 1e-9
    assert r["equilibrium_error"] < 0.01
    assert abs(r["actuator_force_vs_static"]) < 0.01
    assert r["bearing_1_N"] == pytest.approx(r["bearing_2_N"], rel=0.2)     # symmetric set-up, random lattice
    assert r["energy_error_max"] < 0.02


# -------------------------------------------------------------------------------------------- (e) MPI
@pytest.mark.mpi
def test_mpi_condensation_gives_the_same_history(tmp_path):
    mpirun = shutil.which("mpirun") or shutil.which("mpiexec")
    if mpirun is None:
        pytest.skip("mpirun/mpiexec not found on PATH")
    npz = tmp_path / "fe_half_np2.npz"
    cmd = [mpirun, "--allow-run-as-root", "--oversubscribe", "-n", "2", sys.executable, os.path.abspath(__file__),
           "--mpi-worker", str(npz)]
    env = dict(os.environ, NUMBA_NUM_THREADS="1")
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env, cwd=ROOT)
    assert res.returncode == 0, f"mpirun failed:\nSTDOUT:\n{res.stdout[-3000:]}\nSTDERR:\n{res.stderr[-3000:]}"
    from csl_fem.fe.condensation import CondensedOperator
    op2 = CondensedOperator.load_npz(npz)
    assert op2.info["mpi_size"] == 2
    kw = dict(**PRISM, seed=1, E=MPI_E, nu=MPI_NU, hold_periods=1.0, reference=False)
    r1 = pp.run(**kw)
    r2 = pp.run(**kw, op=op2)
    np.testing.assert_array_equal(r1["_provider"].op.interface_coords, op2.interface_coords)
    h1, h2 = r1["_history"], r2["_history"]
    assert h1.keys() == h2.keys() and len(h1["step"]) == len(h2["step"])
    # each column against the magnitude of its kind (round-off columns such as Σ P3_y or W_diss_N of an elastic
    # run are ~1e-14 of it and differ in the last bits between the two condensations)
    Fs = np.abs(h1["fe_reaction"]).max()
    us = np.abs(h1["fe_U1"]).max()
    Ls = PRISM["L"]
    kinds = [("energy_error", 1.0), ("W_", np.abs(h1["W_int"]).max()), ("E_", np.abs(h1["W_int"]).max()),
             ("_energy", np.abs(h1["W_int"]).max()), ("_work", np.abs(h1["W_int"]).max()), ("moment", Fs * Ls),
             ("_rot", us / Ls), ("force", Fs), ("reaction", Fs), ("P3", Fs), ("disp", us), ("u3", us), ("U1", us)]
    for k in h1:
        a, b = np.asarray(h1[k], float), np.asarray(h2[k], float)
        scale = next((v for key, v in kinds if key in k), np.abs(a).max())
        assert np.abs(a - b).max() <= 1e-8 * max(scale, np.abs(a).max()), k
    np.testing.assert_allclose(r1["_provider"].P3, r2["_provider"].P3, rtol=0, atol=1e-9 * Fs)
    np.testing.assert_allclose(r1["_provider"].U3, r2["_provider"].U3, rtol=0,
                               atol=1e-9 * np.abs(r1["_provider"].U3).max())


def _mpi_worker(path):
    from mpi4py import MPI
    from csl_fem.fe.condensation import condense
    from csl_fem.fe.region import FERegion
    comm = MPI.COMM_WORLD
    op = condense(FERegion(pp.fe_half_spec(**PRISM, E=MPI_E, nu=MPI_NU), comm))
    if comm.rank == 0:
        op.save_npz(path)


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--mpi-worker":
        _mpi_worker(sys.argv[2])


def test_checkpoint_resume_with_a_condensed_region(half, fe_half, tmp_path):
    """Resuming a coupled run (FE kinematic set pulled, provider work accumulators) gives the uninterrupted result."""
    meso, model, _ = half
    n0 = meso.nodes_on("x0")

    def solver(**kw):
        pv = couple(meso, fe_half, "interface_x1", name="fe", kinematic_history=PiecewiseLinear((0.0, 2e-4), (0.0, 5e-3)),
                    axis=0)
        return ExplicitSolver(model, [Platen.displacement(n0, 0, 0.0, name="x0")], providers=[pv], t_end=2e-4,
                              damping=2e4, output_every=20, **kw)

    ref = solver().run()
    ck = tmp_path / "ck.h5"
    part = solver(checkpoint_path=str(ck)).run(max_steps=int(0.45 * ref.n_steps))
    assert not part.completed
    res = solver(checkpoint_path=str(ck)).run(resume_from=str(ck))
    assert np.array_equal(res.U, ref.U)
    for k in ("W_ext", "E_fe", "fe_reaction", "energy_error"):
        assert np.array_equal(res.history[k], ref.history[k]), k
    assert ref.history["W_diss_N"][-1] > 0 and abs(ref.history["fe_reaction"][-1]) > 0
