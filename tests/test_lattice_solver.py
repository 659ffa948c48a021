"""Lattice kinematics and forces (eqs. 1–9), confinement, and the explicit solver (eqs. 14–17).

Units: N, mm, s, tonne.
"""
import math

import numba
import numpy as np
import pytest

from csl_fem.geometry.mesostructure import GenerationOptions, generate
from csl_fem.geometry.shapes import Box, Notch, NotchedPrism
from csl_fem.lattice import kinematics as kin
from csl_fem.lattice.constitutive import S_KAP, state_fields
from csl_fem.lattice.material import CSLMaterial, P_E
from csl_fem.lattice.model import ForceEvaluator, build_model
from csl_fem.solver.bcs import Fixed, Load, Platen, Prescribed, Segment
from csl_fem.solver.explicit import ExplicitSolver, InstabilityError
from csl_fem.solver.loading import PiecewiseLinear


@pytest.fixture(scope="module")
def cube():
    meso = generate(Box((40.0, 40.0, 40.0)), options=GenerationOptions(seed=5))
    return meso, build_model(meso)


def _elastic_sigma(model):
    E = model.P[:, P_E]
    a = model.material.alpha
    return lambda eN, eL, eM: (E * eN, a * E * eL, a * E * eM)


def _rigid_field(x, u0, th, c):
    U = np.zeros((len(x), 6))
    U[:, :3] = u0 + np.cross(th, x - c)
    U[:, 3:] = th
    return U


# ---------------------------------------------------------------------------------------------
# kinematics and statics
# ---------------------------------------------------------------------------------------------
def test_rigid_body_motion_gives_zero_strain_and_force(cube):
    meso, model = cube
    fe = ForceEvaluator(model, lam_all=True)
    U = _rigid_field(model.x, np.array([1e-2, -3e-3, 2e-3]), np.array([2e-4, -1e-4, 3e-4]), model.x.mean(0) + 7.0)
    S = model.new_state()
    F = fe(U, S)
    assert np.abs(S[:, :3]).max() < 1e-15  # ε_N, ε_L, ε_M stored in the state
    assert np.abs(F).max() < 1e-9
    assert np.abs(fe.lam).max() < 1e-15  # confinement strain of a rigid translation+rotation... (rotation: small)


def test_rigid_rotation_gives_no_confinement_strain(cube):
    # λ uses the symmetric part of the tetrahedra's displacement gradient: a small rigid rotation has none
    meso, model = cube
    eps = np.zeros((len(model.tets), 6))
    U = _rigid_field(model.x, np.zeros(3), np.array([1e-5, 2e-5, -1e-5]), np.zeros(3))
    kin.tet_strains(U, model.tets, model.grads, eps)
    assert np.abs(eps).max() < 1e-18


def test_affine_field_gives_exact_tet_strain_and_confinement(cube):
    meso, model = cube
    E = np.array([[1.0, 0.2, -0.3], [0.2, -0.5, 0.1], [-0.3, 0.1, 0.4]]) * 1e-4
    U = np.zeros((model.n_nodes, 6))
    U[:, :3] = model.x @ E.T
    fe = ForceEvaluator(model, lam_all=True)
    F_all = fe(U, model.new_state()).copy()
    assert np.allclose(fe.tet_eps[:, :3], np.diag(E), atol=1e-15)
    assert np.allclose(fe.tet_eps[:, 3:], [E[0, 1], E[0, 2], E[1, 2]], atol=1e-15)
    n = model.frame[:, :3]
    lam = 0.5 * (np.trace(E) - np.einsum("si,ij,sj->s", n, E, n))
    assert np.allclose(fe.lam, lam, atol=1e-15)
    # default: λ only where the law can use it — the same forces
    fe2 = ForceEvaluator(model, keep_lam=True)
    np.testing.assert_array_equal(fe2(U, model.new_state()), F_all)
    fe3 = ForceEvaluator(model)                       # default: λ not stored at all
    np.testing.assert_array_equal(fe3(U, model.new_state()), F_all)
    assert fe3.lam.size == 0
    used = fe2.lam != 0
    assert np.allclose(fe2.lam[used], lam[used], atol=1e-15) and not np.all(used)


def test_numba_forces_match_numpy_reference_and_virtual_power(cube):
    meso, model = cube
    rng = np.random.default_rng(3)
    U = rng.normal(scale=1e-7, size=(model.n_nodes, 6))
    S = model.new_state()
    F = ForceEvaluator(model)(U, S).copy()
    eN, eL, eM, Fr = kin.internal_forces_reference(U, model.x, model.struts, meso.contact_point, model.frame,
                                                     model.length, model.area, _elastic_sigma(model))
    assert np.abs(F - Fr).max() <= 1e-12 * np.abs(Fr).max()
    # eq. (7): Fᵀ δQ = Σ A_p ℓ σ·δε for a virtual δQ (linear kinematics: δε from δQ)
    dU = rng.normal(scale=1e-7, size=U.shape)
    dN, dL, dM, _ = kin.internal_forces_reference(dU, model.x, model.struts, meso.contact_point, model.frame,
                                                  model.length, model.area, _elastic_sigma(model))
    sN, sL, sM = _elastic_sigma(model)(eN, eL, eM)
    rhs = np.sum(model.area * model.length * (sN * dN + sL * dL + sM * dM))
    assert np.vdot(F, dU) == pytest.approx(rhs, rel=1e-10)


@pytest.mark.parametrize("slope_plane", ["euclidean", "effective"])
def test_force_kernel_runs_the_same_law_as_the_single_strut_kernel(cube, slope_plane):
    """The fused force kernel (kinematics.strut_step, which inlines the law) and the law's own array kernel
    give the same state on a damaging, shear-dominated displacement field — for each material variant
    (catches, among others, a stale compiled law in the force kernel)."""
    from csl_fem.lattice.constitutive import stress_update_all_serial
    meso, _ = cube
    model = build_model(meso, CSLMaterial(slope_plane=slope_plane))
    rng = np.random.default_rng(11)
    U = np.zeros((model.n_nodes, 6))
    U[:, 0] = 4e-4 * model.x[:, 2]                       # simple shear γ = 4e-4 (≈ 6× the elastic limit)
    U += rng.normal(scale=2e-4, size=U.shape) * np.array([1, 1, 1, 1e-2, 1e-2, 1e-2])
    S = model.new_state()
    fe = ForceEvaluator(model, keep_lam=True)
    fe(U, S)
    eN, eL, eM, _ = kin.internal_forces_reference(U, model.x, model.struts, meso.contact_point, model.frame,
                                                  model.length, model.area, _elastic_sigma(model))
    # λ of every strut, independently: mean strain tensor of the tetrahedra sharing it, projected ⟂ to it
    te = np.zeros((len(model.tets), 6))
    kin.tet_strains(U, model.tets, model.grads, te)
    cnt = np.diff(model.st_ptr)
    mean = np.add.reduceat(te[model.st_idx], model.st_ptr[:-1], axis=0) / cnt[:, None]
    n = model.frame[:, :3]
    nen = (mean[:, 0] * n[:, 0] ** 2 + mean[:, 1] * n[:, 1] ** 2 + mean[:, 2] * n[:, 2] ** 2
           + 2 * (mean[:, 3] * n[:, 0] * n[:, 1] + mean[:, 4] * n[:, 0] * n[:, 2] + mean[:, 5] * n[:, 1] * n[:, 2]))
    lam_ref = 0.5 * (mean[:, :3].sum(axis=1) - nen)
    S2 = model.new_state()
    out = [np.zeros(model.n_struts) for _ in range(3)]
    stress_update_all_serial(eN, eL, eM, lam_ref, model.P, model.g, S2, *out)
    kap = S2[:, S_KAP]
    assert np.count_nonzero(kap > 0) > 0.1 * model.n_struts                 # damaged (κ > 0) ...
    assert np.count_nonzero((kap > 0) & (lam_ref < -1e-5)) > 10             # ... and confined: f(λ) < 1 matters
    np.testing.assert_allclose(S, S2, rtol=1e-9, atol=1e-12 * np.abs(S2).max())
    # the force kernel computed λ only where the law can use it (the rest skipped the tetrahedra gather)
    used = fe.lam != 0
    np.testing.assert_allclose(fe.lam[used], lam_ref[used], rtol=1e-12, atol=1e-18)
    assert np.all(used[kap > 0]) and np.count_nonzero(~used) > 0.1 * model.n_struts


def test_gershgorin_bound_is_safe_and_not_too_conservative(cube):
    meso, model = cube
    fe = ForceEvaluator(model)
    M = np.concatenate([np.repeat(model.mass[:, None], 3, 1), np.zeros((model.n_nodes, 3))], axis=1)
    rng = np.random.default_rng(0)
    v = rng.normal(size=(model.n_nodes, 6))
    lam = 0.0
    for _ in range(300):  # power iteration on M⁻¹K (elastic, linear: K v = F(v) at tiny amplitude)
        v *= 1e-9 / np.abs(v).max()
        f = fe(v, model.new_state()).copy()
        w = np.empty_like(f)
        w[:, :3] = f[:, :3] / model.mass[:, None]
        w[:, 3:] = np.einsum("nij,nj->ni", model.inertia_inv, f[:, 3:])
        lam = np.vdot(w, v) / np.vdot(v, v)
        v = w
    w_true = math.sqrt(lam)
    w_bound, _ = model.omega_max_bound()
    assert w_bound >= w_true * (1 - 1e-6)
    assert w_bound < 3.0 * w_true, (w_bound, w_true)


# ---------------------------------------------------------------------------------------------
# explicit integration: energy and stability
# ---------------------------------------------------------------------------------------------
def _breathing_velocity(model, amp):
    c = model.x.mean(0)
    V = np.zeros((model.n_nodes, 6))
    V[:, :3] = amp * (model.x - c) * np.array([1.0, -0.5, 0.7])
    return V


def test_undamped_free_vibration_conserves_energy(cube):
    meso, model = cube
    V0 = _breathing_velocity(model, 1e-2)  # strains ~1e-8: elastic
    s = ExplicitSolver(model, [], t_end=1100 * 0.9 * model.critical_time_step(), dt_factor=0.9, output_every=50,
                       initial_velocity=V0)
    r = s.run()
    h = r.history
    assert r.n_steps >= 1000
    E = h["E_kin"] + h["W_int"]
    assert h["W_int"].max() > 0.3 * E[0]  # energy really moves between kinetic and elastic
    assert np.abs(E / E[0] - 1).max() < 1e-3
    assert np.abs(h["W_diss_N"] + h["W_diss_T"]).max() < 1e-9 * E[0]


def test_explicit_dt_above_critical_is_refused(cube):
    meso, model = cube
    dtc = model.critical_time_step()
    with pytest.raises(ValueError, match="above the critical time step"):
        ExplicitSolver(model, [], t_end=1e-5, dt=1.1 * dtc)
    with pytest.raises(ValueError, match="dt_factor"):
        ExplicitSolver(model, [], t_end=1e-5, dt_factor=1.1)


def test_runtime_instability_is_caught_and_history_kept(cube, tmp_path):
    meso, model = cube
    dtc = model.critical_time_step()
    V0 = _breathing_velocity(model, 1e-2)
    s = ExplicitSolver(model, [], t_end=400 * 2.5 * dtc, dt=2.5 * dtc, output_every=5, initial_velocity=V0,
                       out_dir=str(tmp_path), allow_supercritical=True)
    with pytest.raises(InstabilityError, match="critical"):
        s.run()
    lines = (tmp_path / "history.csv").read_text().strip().splitlines()
    assert len(lines) >= 3 and lines[0].startswith("step,time")
    assert (tmp_path / "history.npz").exists()


# ---------------------------------------------------------------------------------------------
# boundary conditions and platens
# ---------------------------------------------------------------------------------------------
def _tension(model, meso, rotation="locked", strain=1e-6, L=40.0, T=2e-4, damping=2e5, load=False):
    bot, top = meso.nodes_on("z0"), meso.nodes_on("z1")
    d = strain * L
    hist = PiecewiseLinear((0.0, T), (0.0, d))
    top_bc = (Platen.displacement(top, 2, hist, rotation=rotation, lateral="free", name="top") if not load else
              Platen.load(top, 2, hist, rotation=rotation, lateral="free", name="top"))
    bcs = [Platen.displacement(bot, 2, 0.0, lateral="free", name="bot"), top_bc,
           Fixed(bot[:1], (0, 1), name="pin"), Fixed(bot[1:2], (0,), name="pin2")]
    return ExplicitSolver(model, bcs, t_end=2.5 * T, damping=damping, output_every=100)


def test_elastic_cube_E_and_poisson_ratio(cube):
    meso, model = cube
    r = _tension(model, meso).run()
    h = r.history
    F, d = h["top_force"][-1], h["top_disp"][-1]
    assert h["E_kin"][-1] < 1e-4 * h["W_int"][-1]  # static
    assert F == pytest.approx(-h["bot_force"][-1], rel=1e-3)
    inner = (np.abs(model.x - 20.0) < 12.0).all(axis=1)
    x, U = model.x[inner], r.U[inner]
    ez = np.polyfit(x[:, 2], U[:, 2], 1)[0]
    nu = -0.5 * (np.polyfit(x[:, 0], U[:, 0], 1)[0] + np.polyfit(x[:, 1], U[:, 1], 1)[0]) / ez
    E_int = F / 40.0 ** 2 / ez
    # the paper's lattice gives E = 35.8 GPa and ν ≈ 0.18 for α = 0.25 (docs/validation.md has the calibrated values)
    assert 25e3 < E_int < 45e3, E_int
    assert 0.12 < nu < 0.28, nu
    assert abs(h["energy_error"][-1]) < 1e-2


def test_load_control_reaction_equals_applied_force(cube):
    meso, model = cube
    F_target = 1.0  # N, far in the elastic range
    r = _tension(model, meso, load=True, strain=F_target / 40.0).run()  # history value is a force here
    h = r.history
    assert h["top_force"][-1] == pytest.approx(F_target, rel=1e-9)
    r2 = _tension(model, meso).run()
    k_disp = r2.history["top_force"][-1] / r2.history["top_disp"][-1]
    assert h["top_disp"][-1] == pytest.approx(F_target / k_disp, rel=0.02)


def test_free_rotation_symmetric_stays_level_eccentric_rotates_with_zero_moment():
    # symmetric specimen: free rotation stays (nearly) level
    meso = generate(Box((40.0, 40.0, 60.0)), options=GenerationOptions(seed=2))
    model = build_model(meso)
    r = _tension(model, meso, rotation="free", L=60.0).run()
    h = r.history
    tilt_sym = max(abs(h["top_rot_b"][-1]), abs(h["top_rot_c"][-1])) * 20.0 / h["top_disp"][-1]
    assert abs(h["top_moment_b"][-1]) < 1e-9 * abs(h["top_force"][-1]) * 40
    # eccentric: a notch on one side makes the specimen stiffer on the other: the platen tilts
    shp = NotchedPrism((40.0, 40.0, 60.0), [Notch("x0", 20.0, 30.0, 5.0, along="z")])
    m2 = generate(shp, options=GenerationOptions(seed=2))
    model2 = build_model(m2)
    r2 = _tension(model2, m2, rotation="free", L=60.0).run()
    h2 = r2.history
    tilt = max(abs(h2["top_rot_b"][-1]), abs(h2["top_rot_c"][-1])) * 20.0 / h2["top_disp"][-1]
    assert tilt > 5 * tilt_sym and tilt > 0.02
    assert abs(h2["top_moment_b"][-1]) < 1e-9 * abs(h2["top_force"][-1]) * 40
    assert abs(h2["top_moment_c"][-1]) < 1e-9 * abs(h2["top_force"][-1]) * 40
    # locked rotation on the eccentric specimen: no tilt, a reaction moment
    r3 = _tension(model2, m2, rotation="locked", L=60.0).run()
    h3 = r3.history
    assert h3["top_rot_b"][-1] == 0 and h3["top_rot_c"][-1] == 0
    assert max(abs(h3["top_moment_b"][-1]), abs(h3["top_moment_c"][-1])) > 1e-3 * abs(h3["top_force"][-1]) * 20


def test_switch_load_to_displacement_control_is_continuous(cube):
    meso, model = cube
    bot, top = meso.nodes_on("z0"), meso.nodes_on("z1")
    T = 1e-4
    plat = Platen(top, 2, (Segment(0.0, "load", PiecewiseLinear((0.0, T), (0.0, 2.0))),
                           Segment(2 * T, "displacement", PiecewiseLinear((2 * T, 3 * T), (0.0, 4e-5)))),
                  lateral="free", name="top")
    bcs = [Platen.displacement(bot, 2, 0.0, lateral="free", name="bot"), plat,
           Fixed(bot[:1], (0, 1), name="pin"), Fixed(bot[1:2], (0,), name="pin2")]
    r = ExplicitSolver(model, bcs, t_end=4 * T, damping=2e5, output_every=1).run()
    h = r.history
    t, d, F = h["time"], h["top_disp"], h["top_force"]
    k_sw = np.searchsorted(t, 2 * T)
    assert np.abs(np.diff(d[k_sw - 3:k_sw + 3])).max() < 2 * np.abs(np.diff(d[k_sw + 3:k_sw + 9])).max() + 1e-12
    assert F[k_sw - 1] == pytest.approx(2.0, rel=1e-9)
    assert d[-1] == pytest.approx(d[k_sw] + 4e-5, rel=1e-6)
    assert F[-1] > 2.0


def test_results_do_not_depend_on_thread_count(cube):
    meso, model = cube
    nt = numba.get_num_threads()
    out = []
    for threads in (1, max(2, nt)):
        numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
        r = _tension(model, meso, strain=2e-4, T=1e-4).run()  # damaging run
        out.append((r.U.copy(), r.S.copy()))
    numba.set_num_threads(nt)
    assert np.array_equal(out[0][0], out[1][0]) and np.array_equal(out[0][1], out[1][1])


def test_damaging_tension_energy_balance(cube):
    meso, model = cube
    r = _tension(model, meso, strain=4e-4, T=4e-4, damping=0.0).run()
    h = r.history
    assert (h["W_diss_N"][-1] + h["W_diss_T"][-1]) > 0.1 * h["W_int"][-1]
    assert np.abs(h["energy_error"]).max() < 0.02
    f = state_fields(r.S, model.P, model.g)
    D = (f["DN"] + f["DT"]) * model.volume
    assert D.min() > -1e-12


# ---------------------------------------------------------------------------------------------
# bad input
# ---------------------------------------------------------------------------------------------
def test_bad_boundary_conditions(cube):
    meso, model = cube
    top = meso.nodes_on("z1")
    with pytest.raises(ValueError, match="also kinematically prescribed"):
        ExplicitSolver(model, [Fixed(top, (2,)), Load(top, 2, 1.0)], t_end=1e-6)
    with pytest.raises(ValueError, match="already constrained"):
        ExplicitSolver(model, [Fixed(top, (2,)), Platen.displacement(top, 2, 0.0)], t_end=1e-6)
    with pytest.raises(ValueError, match="empty"):
        Platen.displacement(np.array([], dtype=int), 2, 0.0)
    with pytest.raises(ValueError, match="DOF 7"):
        Fixed(top, (7,))
    with pytest.raises(ValueError, match="mode"):
        Segment(0.0, "force", 1.0)
    with pytest.raises(ValueError, match="t_end"):
        ExplicitSolver(model, [], t_end=-1.0)
    with pytest.raises(ValueError, match="mass_scale"):
        build_model(meso, mass_scale=0.0)


def test_damped_free_vibration_energy_balance_closes(cube):
    meso, model = cube
    V0 = _breathing_velocity(model, 1e-2)
    r = ExplicitSolver(model, [], t_end=800 * 0.9 * model.critical_time_step(), damping=5e4, output_every=20,
                       initial_velocity=V0).run()
    h = r.history
    assert h["W_damp"][-1] > 0.5 * (h["E_kin"][0] + h["W_int"][0])  # most of the energy is damped out
    assert np.abs(h["energy_error"]).max() < 1e-9


def test_power_estimate_of_the_critical_step(cube):
    meso, model = cube
    dt_bound = model.critical_time_step()
    dt_power = model.critical_time_step(method="power")
    assert dt_bound < dt_power < 3 * dt_bound
    # at 0.9 of the power estimate an undamped vibration stays stable and conserves energy
    V0 = _breathing_velocity(model, 1e-2)
    rng = np.random.default_rng(1)
    V0 += rng.normal(scale=1e-4, size=V0.shape) * np.abs(V0).max()  # seed every mode, the highest included
    r = ExplicitSolver(model, [], t_end=1000 * 0.9 * dt_power, dt_estimate="power", output_every=50,
                       initial_velocity=V0).run()
    E = r.history["E_kin"] + r.history["W_int"]
    assert np.abs(E / E[0] - 1).max() < 1e-3
    with pytest.raises(ValueError, match="method"):
        model.critical_time_step(method="exact")


@pytest.mark.parametrize("variant", ["glued_damped", "friction_undamped"])
def test_checkpoint_resume_gives_the_uninterrupted_result(cube, tmp_path, variant):
    """Resume from an HDF5 checkpoint = the uninterrupted run, bit for bit: glued platens with damping (V^{n−3/2}
    stored), and Coulomb-friction platens in compression without damping (no V^{n−3/2}; the friction work restored)."""
    meso, model = cube
    fric = variant == "friction_undamped"

    def solver(damping=None, **kw):
        bot, top = meso.nodes_on("z0"), meso.nodes_on("z1")
        v = -80.0 if fric else 80.0
        hist = PiecewiseLinear.soft_ramp(v, 1e-3, 5e-5)  # mm/s: into softening within the run
        lat = dict(lateral="friction", mu=0.2) if fric else {}
        bcs = [Platen.displacement(bot, 2, 0.0, name="bot", **lat),
               Platen.displacement(top, 2, hist, rotation="free", name="top", **lat)]
        C = (0.0 if fric else 1e4) if damping is None else damping
        return ExplicitSolver(model, bcs, t_end=3e-4, damping=C, output_every=25, **kw)

    ref = solver().run()
    if fric:
        # (this fast, undamped compression closes its balance to ≈ 3e-5 with glued platens as well)
        assert ref.history["top_friction_work"][-1] < 0 and abs(ref.energy_balance_error) < 1e-4
    ck = tmp_path / "ck.h5"
    part = solver(out_dir=str(tmp_path / "a"), checkpoint_path=str(ck), checkpoint_every=100).run(max_steps=333)
    assert not part.completed and ck.exists()
    res = solver(out_dir=str(tmp_path / "a"), checkpoint_path=str(ck)).run(resume_from=str(ck))
    assert res.completed
    assert np.array_equal(res.U, ref.U) and np.array_equal(res.S, ref.S)
    keys = ("time", "top_force", "top_rot_b", "W_ext", "W_diss_N", "W_damp", "energy_error")
    for k in keys + (("top_friction_work", "bot_lateral_force_0") if fric else ()):
        assert np.array_equal(res.history[k], ref.history[k]), k
    assert ref.history["W_diss_N" if not fric else "W_diss_T"][-1] > 0  # the run did damage the specimen
    if fric:   # a checkpoint written without damping cannot be resumed with damping: a clear message
        with pytest.raises(ValueError, match="without damping"):
            solver(damping=1e3).run(resume_from=str(ck))
    lines = (tmp_path / "a" / "history.csv").read_text().strip().splitlines()
    assert len(lines) == len(ref.history["time"]) + 1
    other = ExplicitSolver(model, [], t_end=1e-5)
    with pytest.raises(ValueError, match="another scene"):
        other.run(resume_from=str(ck))


def test_bytes_held_per_strut_within_target(cube):
    """Issue target ≤ 500 B per strut for what the explicit step holds: the model's own arrays (the meso-structure
    it references excluded), the force evaluator's buffers, U, V, the state S and run()'s five node work arrays.
    A regression guard: a new per-strut array in the model or evaluator shows up here. The frame is held as (n, l)
    and the tetrahedron gradients as ∇N_1..∇N_3; both give the same bits as the full arrays (checked)."""
    from dataclasses import fields
    meso, model = cube
    ns, n = model.n_struts, model.n_nodes
    bcs = [Platen.displacement(meso.nodes_on("z0"), 2, 0.0, name="b"),
           Platen.displacement(meso.nodes_on("z1"), 2, PiecewiseLinear((0, 1e-3), (0, 1e-3)), name="t")]
    sol = ExplicitSolver(model, bcs, t_end=1e-6)
    fe = sol.fe
    own = sum(getattr(model, f.name).nbytes for f in fields(model) if isinstance(getattr(model, f.name), np.ndarray))
    buf = fe.tet_eps.nbytes + fe.traction.nbytes + fe.lam.nbytes + fe.F.nbytes
    work = sum(a.nbytes for a in sol.work_arrays().values() if a is not None)
    assert work == 5 * n * 6 * 8                                   # no providers, no damping: 5 node arrays
    assert sum(a.nbytes for a in ExplicitSolver(model, bcs, t_end=1e-6, damping=10.0).work_arrays().values()
               if a is not None) == 6 * n * 6 * 8                  # + V^{n−3/2} with damping
    state = sol.S.nbytes + sol.U.nbytes + sol.V.nbytes + work
    per = (own + buf + state) / ns
    assert per <= 500.0, f"{per:.0f} B/strut held"
    # the derived arrays the step does not hold are the meso-structure's exact values
    m_dir = np.cross(model.frame_nl[:, :3], model.frame_nl[:, 3:])
    np.testing.assert_array_equal(m_dir, meso.m_dir)
    g0 = -(model.grads[:, 0] + model.grads[:, 1] + model.grads[:, 2])
    g4 = np.concatenate([g0[:, None], model.grads], axis=1)
    P = model.x[model.tets]
    np.testing.assert_allclose(np.einsum("tva,tvb->tab", P, g4), np.broadcast_to(np.eye(3), (len(P), 3, 3)),
                               atol=1e-12)                         # Σ_v x_v ⊗ ∇N_v = I (linear completeness)


def test_elastic_struts_never_damage(cube):
    """build_model(elastic_struts=mask): the masked struts follow σ = E ε (σ_T = αE ε_T) at strains far beyond the
    elastic limit, with no damage and no dissipation; the others soften as usual. A bad mask is refused."""
    from csl_fem.lattice.constitutive import state_fields
    meso, _ = cube
    mask = np.zeros(len(meso.struts), bool)
    mask[::3] = True
    model = build_model(meso, elastic_struts=mask)
    U = np.zeros((model.n_nodes, 6))
    U[:, :3] = model.x @ (np.array([[2e-3, 5e-4, 0], [5e-4, 1e-3, 0], [0, 0, -5e-4]]).T)   # ≈ 20× the elastic limit
    S = model.new_state()
    ForceEvaluator(model)(U, S)
    f = state_fields(S, model.P, model.g)
    eN = S[:, 0]
    E = model.P[:, P_E]
    np.testing.assert_allclose(f["sN"][mask], E[mask] * eN[mask], rtol=1e-12, atol=1e-12)
    assert np.all(S[mask, 4] == 0.0)
    assert np.abs(f["DN"][mask]).max() <= 1e-12 * np.abs(S[:, 5]).max() and np.abs(f["DT"][mask]).max() <= 1e-12 * np.abs(S[:, 5]).max()
    assert np.count_nonzero(S[~mask, 4] > 0) > 0.5 * np.count_nonzero(~mask)        # the others are softening
    assert np.all(np.isinf(model.strut_table()[mask, 4]))
    with pytest.raises(ValueError, match="elastic_struts must be a bool mask"):
        build_model(meso, elastic_struts=np.ones(3, bool))


@pytest.mark.parametrize("ratio", [0.5, 1.6])
def test_coulomb_friction_platens_stick_and_slip(cube, ratio):
    """A cube pressed between two rotation-locked platens with Coulomb friction μ (bottom held, top under a load-
    controlled normal force N) and pushed sideways by a mass-weighted force H on its interior nodes. Capacity 2μN:
    at H = 0.5 × 2μN it sticks (the platens' friction forces balance H, the centre barely moves); at H = 1.6 × 2μN it
    slides, the friction forces stay at their limit 2μN and their work is −2μN × the slip (energy balance closed:
    the friction dissipation is part of W_ext)."""
    meso, model = cube
    bot, top = meso.nodes_on("z0"), meso.nodes_on("z1")
    interior = np.setdiff1d(np.arange(model.n_nodes), np.union1d(bot, top))
    mu, N = 0.3, 8.0e3                                          # N: 5 MPa on the 40 × 40 mm face (elastic)
    H = ratio * 2 * mu * N
    t1, t2, t_end = 4e-5, 8e-5, 1.6e-4                          # normal force ramp, lateral ramp, hold
    w = model.mass[interior] / model.mass[interior].sum()
    bcs = [Platen.displacement(bot, 2, 0.0, lateral="friction", mu=mu, name="bot"),
           Platen.load(top, 2, PiecewiseLinear((0, t1), (0, -N)), lateral="friction", mu=mu, name="top"),
           Load(interior, 0, PiecewiseLinear((0, t1, t2), (0, 0, H)), weights=w, name="push")]
    res = ExplicitSolver(model, bcs, t_end=t_end, output_every=20, damping=2e4).run()
    h = res.history
    assert abs(res.energy_balance_error) < 1e-6
    Fx = h["bot_lateral_force_0"] + h["top_lateral_force_0"]
    late = h["time"] > t2 + 0.5 * (t_end - t2)
    M = model.mass.sum()
    ux = res.U[:, 0] @ model.mass / M
    if ratio < 1:
        np.testing.assert_allclose(Fx[late], -H, rtol=0.03)     # the friction forces hold the push
        assert abs(ux) < 2e-3                                   # elastic shear (+ micro-slip at the face edges)
        assert np.abs(res.U[bot, 0]).max() < 5e-3               # the face stays put (slip case: 0.05 mm)
    else:
        assert np.mean(Fx[late]) == pytest.approx(-2 * mu * N, rel=0.03)   # full slip: friction at its limit
        assert np.all(np.abs(res.U[bot, 0]) > 0.5 * ux) and ux > 0.02     # the whole face slides
        Wf = h["bot_friction_work"][-1] + h["top_friction_work"][-1]
        assert Wf < 0 and Wf == pytest.approx(-2 * mu * N * ux, rel=0.05)  # work of μN over the slip


def test_friction_platen_bad_input():
    with pytest.raises(ValueError, match="mu"):
        Platen.displacement(np.arange(3), 2, 0.0, lateral="friction")
    with pytest.raises(ValueError, match="mu"):
        Platen.displacement(np.arange(3), 2, 0.0, lateral="friction", mu=-0.1)
    with pytest.raises(ValueError, match="lateral='friction'"):
        Platen.displacement(np.arange(3), 2, 0.0, lateral="fixed", mu=0.2)
