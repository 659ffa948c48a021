"""Per-group kinematic components of the condensation (set 1 of eqs. (21)–(27)) and follower set-1 DOFs tied to rigid
lattice platens (csl_fem.fe.coupling.Follower; docs/fe_coupling.md "Follower DOFs").  Units: N, mm, s, tonne."""
import numpy as np
import pytest

from csl_fem.fe.condensation import condense
from csl_fem.fe.coupling import (Follower, CondensedFERegion, couple, coupled_omega_max, coupled_static_solution,
                                 lattice_stiffness)
from csl_fem.fe.gmsh_builders import build_elastic_block
from csl_fem.fe.region import ElasticRegionSpec, FERegion

E_FE, NU_FE = 35000.0, 0.19


def _block_spec(name="blk", comps=None, overlap="interface", size=(40.0, 20.0, 20.0), origin=(0.0, 0.0, 0.0),
                lc=7.0, lci=5.0, interface="ymin", loaded="ymax", side=("left", "xmin")):
    comps = comps if comps is not None else {"loaded": (1, 2), side[0]: (0, 1, 2)}
    return ElasticRegionSpec(name, build_elastic_block, E=E_FE, nu=NU_FE, density=2.4e-9,
                             interface_groups=("interface",), kinematic_groups=tuple(comps),
                             kinematic_components=comps, kinematic_overlap=overlap,
                             builder_kwargs=dict(size=size, origin=origin, interface=interface, loaded=loaded,
                                                 extra_groups={side[0]: side[1]}, lc=lc, lc_interface=lci,
                                                 model_name=name))


@pytest.fixture(scope="module")
def block():
    spec = _block_spec()
    reg = FERegion(spec)
    return spec, reg, condense(reg)


def _set1_reference(reg):
    """Set-1 DOFs (canonical 3 i + c), built independently from the node groups: loaded y, z and left x, y, z, both
    without the interface nodes."""
    inter = set(reg.groups["interface"].tolist())
    dofs = set()
    for g, comps in (("loaded", (1, 2)), ("left", (0, 1, 2))):
        for i in reg.groups[g].tolist():
            if i not in inter:
                dofs.update(3 * i + c for c in comps)
    return np.array(sorted(dofs))


def test_per_group_set1_map(block):
    spec, reg, op = block
    node, comp = op.set1_dofs()
    can = 3 * op.kinematic_nodes[node] + comp
    ref = _set1_reference(reg)
    assert np.array_equal(np.sort(can), ref)                       # the right DOFs, each once
    assert op.n1 == ref.size and np.unique(can).size == can.size
    # the nodes on both the loaded face and the left face (their shared edge) prescribe x, y, z
    both = np.intersect1d(reg.groups["loaded"], reg.groups["left"])
    both = np.setdiff1d(both, reg.groups["interface"])
    assert both.size > 0
    k = np.searchsorted(op.kinematic_nodes, both)
    for kk in k:
        assert set(comp[node == kk].tolist()) == {0, 1, 2}
    # selections by group / component
    assert set(comp[op.set1_select(component=0)].tolist()) == {0}
    xl = op.set1_select(component=0)
    assert np.all(np.isin(op.kinematic_nodes[node[xl]], reg.groups["left"]))
    assert op.set1_select(group="loaded").size == np.isin(op.kinematic_nodes[node], reg.groups["loaded"]).sum()
    # a shared kinematic/interface node is an error unless kinematic_overlap="interface"
    with pytest.raises(ValueError, match="both set 1"):
        condense(FERegion(_block_spec(name="blk_err", overlap="error")))


def _direct(reg, dofs_b, u_b):
    """Direct sparse solve of the block with Dirichlet values u_b on canonical DOFs dofs_b: f = K u at dofs_b."""
    import scipy.sparse.linalg as spla
    K = reg.stiffness_scipy()
    n = K.shape[0]
    free = np.setdiff1d(np.arange(n), dofs_b)
    u = np.zeros(n)
    u[dofs_b] = u_b
    u[free] = spla.spsolve(K[free][:, free].tocsc(), -K[free][:, dofs_b] @ u_b)
    return K @ u, u


def test_per_group_condensation_against_direct_solve(block):
    spec, reg, op = block
    rng = np.random.default_rng(3)
    node, comp = op.set1_dofs()
    d1 = 3 * op.kinematic_nodes[node] + comp
    d3 = (3 * op.interface_nodes[:, None] + np.arange(3)[None, :]).ravel()
    U1 = 1e-3 * rng.standard_normal(op.n1)
    U3 = 1e-3 * rng.standard_normal(op.n3)
    f, _ = _direct(reg, np.concatenate([d1, d3]), np.concatenate([U1, U3]))
    scale = np.abs(f).max()
    assert np.abs(op.reactions(U1, U3) - f[d1]).max() < 1e-9 * scale
    assert np.abs(op.interface_forces(U1, U3) - f[d3]).max() < 1e-9 * scale


def test_npz_round_trip_keeps_the_set1_map(block, tmp_path):
    _, _, op = block
    from csl_fem.fe.condensation import CondensedOperator
    op.save_npz(tmp_path / "op.npz")
    op2 = CondensedOperator.load_npz(tmp_path / "op.npz")
    for a, b in zip(op.set1_dofs(), op2.set1_dofs()):
        assert np.array_equal(a, b)
    assert np.array_equal(op.set1_select(group="left"), op2.set1_select(group="left"))


# ------------------------------------------------------------------------------------------- lattice scenes
@pytest.fixture(scope="module")
def band():
    """A small lattice band (40 × 30 × 20 mm, faces y0/y1 toward FE blocks) and its model."""
    from csl_fem.geometry.mesostructure import GenerationOptions, generate
    from csl_fem.geometry.shapes import Box, SubRegion
    from csl_fem.lattice.model import build_model
    meso = generate(SubRegion(Box((40.0, 30.0, 20.0)), interfaces=("y0", "y1"), offset=(0.0, 20.0, 0.0)),
                    options=GenerationOptions(seed=2))
    return meso, build_model(meso)


def _fe_blocks(comps_up=None, comps_lo=None):
    comps_up = comps_up or {"loaded": (1,)}
    up = _block_spec("up", comps=comps_up, size=(40.0, 20.0, 20.0), origin=(0.0, 50.0, 0.0))
    lo = _block_spec("lo", comps=comps_lo or {"loaded": (1,)}, size=(40.0, 20.0, 20.0),
                     origin=(0.0, 0.0, 0.0), interface="ymax", loaded="ymin", side=("right", "xmax"))
    return condense(FERegion(up)), condense(FERegion(lo))


@pytest.fixture(scope="module")
def blocks():
    return _fe_blocks()


def test_follower_direct_solve_and_rigid_translation(band, block):
    """Follower forces equal a direct solve of the block with the follower constraint (all loaded/left y DOFs at
    u_T, left x DOFs at u_S, z at 0); a rigid translation of lattice + platen nodes (all set 1 following) gives zero
    force."""
    meso, model = band
    x = meso.x
    plat = np.flatnonzero(x[:, 0] < 4.0)                       # the "platen": lattice nodes near x = 0
    op = condense(FERegion(_block_spec("upf", size=(40.0, 20.0, 20.0), origin=(0.0, 50.0, 0.0))))
    fol = [Follower(op.set1_select(component=1), plat, 1, name="T"),
           Follower(op.set1_select(component=0), plat, 0, name="S")]
    pv = couple(model, op, "interface_y1", followers=fol, name="up")
    assert pv.tie == "fe_slaves"
    w = model.mass[plat] / model.mass[plat].sum()
    assert np.allclose(fol[0].weights, w)
    rng = np.random.default_rng(1)
    U = np.zeros((model.n_nodes, 6))
    U[:, :3] = 1e-3 * rng.standard_normal((model.n_nodes, 3))
    uT, uS = 2e-3, -1e-3
    U[plat, 1] = uT
    U[plat, 0] = uS
    F = pv.forces(U, 0.0).copy()
    # reference: the block with set 1 = (u_S on x, u_T on y, 0 on z) and set 3 = Φ u_M, solved directly
    reg = FERegion(_block_spec("upf", size=(40.0, 20.0, 20.0), origin=(0.0, 50.0, 0.0)))
    node, comp = op.set1_dofs()
    d1 = 3 * op.kinematic_nodes[node] + comp
    U1 = np.where(comp == 1, uT, np.where(comp == 0, uS, 0.0))
    d3 = (3 * op.interface_nodes[:, None] + np.arange(3)[None, :]).ravel()
    f, _ = _direct(reg, np.concatenate([d1, d3]), np.concatenate([U1, pv.U3.ravel()]))
    PT, PS = f[d1][comp == 1].sum(), f[d1][comp == 0].sum()
    scale = np.abs(f).max()
    assert abs(pv.follower_forces[0] - PT) < 1e-9 * scale and abs(pv.follower_forces[1] - PS) < 1e-9 * scale
    assert np.allclose(pv.follower_displacements, [uT, uS], rtol=1e-12)
    # the platen nodes receive w_i P_f along their component (plus their own master share, if any)
    nm = np.setdiff1d(plat, pv.ties.master_ids)
    assert np.allclose(F[nm, 1], w[np.isin(plat, nm)] * PT, rtol=1e-9, atol=1e-12 * scale)
    assert np.allclose(F[nm, 0], w[np.isin(plat, nm)] * PS, rtol=1e-9, atol=1e-12 * scale)
    # P_3 balances P_1 (massless region): Σ P_3 + Σ P_1 = 0
    assert np.abs(pv.P3.sum(axis=0) + np.array([PS, PT, f[d1][comp == 2].sum()])).max() < 1e-9 * scale
    # the per-step call makes no interface-sized temporaries (peak traced memory below 4 kB over 200 calls; the
    # smallest of three loops: NumPy's dot(out=) leaves small cyclic garbage the GC frees at its own moments).
    # The follower gather/scatter are Numba kernels over preallocated CSR arrays (no temporaries at all).
    import tracemalloc
    for k in range(3):
        pv.forces(U, 1e-6 * k)
    peaks = []
    for rep in range(3):
        tracemalloc.start()
        for k in range(200):
            pv.forces(U, 1e-5 + 1e-7 * k)
        peaks.append(tracemalloc.get_traced_memory()[1])
        tracemalloc.stop()
    assert min(peaks) < 4096, f"forces() with followers allocated {min(peaks)} bytes over 200 calls"

    # rigid translation: every set-1 DOF follows (x, y, z followers), the lattice translates by c
    op_all = condense(FERegion(_block_spec("upa", comps={"loaded": (0, 1, 2), "left": (0, 1, 2)},
                                           size=(40.0, 20.0, 20.0), origin=(0.0, 50.0, 0.0))))
    fol3 = [Follower(op_all.set1_select(component=c), plat, c, name="xyz"[c]) for c in range(3)]
    pv3 = couple(model, op_all, "interface_y1", followers=fol3, name="upa")
    c = np.array([1e-2, -2e-2, 3e-2])
    Ur = np.zeros((model.n_nodes, 6))
    Ur[:, :3] = c
    Fr = pv3.forces(Ur, 0.0)
    kscale = np.abs(op_all.A33).max() * np.abs(c).max()            # a typical nodal force of this displacement
    assert np.abs(Fr).max() < 1e-9 * kscale
    assert np.abs(pv3.follower_forces).max() < 1e-9 * kscale
    assert abs(pv3.energy()) < 1e-9 * kscale * np.abs(c).max()


def _fixed(nodes, comps, vals=None):
    d = np.concatenate([6 * np.asarray(nodes) + c for c in comps])
    v = np.zeros(d.size) if vals is None else np.concatenate([np.full(len(nodes), vv) for vv in vals])
    return d, v


def _pins(meso, exclude=()):
    """Three lattice DOFs that remove the x, z translations and the rotation about y (statically determinate)."""
    x = meso.x
    cand = np.setdiff1d(np.arange(len(x)), exclude)
    c = np.array([20.0, 35.0, 10.0])
    i = cand[np.argmin(np.linalg.norm(x[cand] - c, axis=1))]
    j = cand[np.argmin(np.linalg.norm(x[cand] - (c + [15.0, 0, 0]), axis=1))]
    return np.array([6 * i, 6 * i + 2, 6 * j + 2])


def test_series_patch_test(band, blocks):
    """Band + two FE blocks in uniaxial tension (lower block's bottom face y = 0, upper block's top face y = δ, both
    sliding): the axial force is δ / (L_b / (E_lat A) + 2 L_f / (E_FE A)) with E_lat the band's own platen-measured
    modulus (the same lattice between frictionless rigid platens), within 3 %."""
    meso, model = band
    op_up, op_lo = _fe_blocks(comps_up={"loaded": (1,)})
    delta = 1e-3
    A, Lb, Lf = 40.0 * 20.0, 30.0, 20.0
    # the band alone between rigid frictionless platens
    y0, y1 = meso.nodes_on("interface_y0"), meso.nodes_on("interface_y1")
    d0, v0 = _fixed(y0, (1,))
    d1, v1 = _fixed(y1, (1,), (delta,))
    pins = _pins(meso, np.concatenate([y0, y1]))
    fixed = np.concatenate([d0, d1, pins])
    vals = np.concatenate([v0, v1, np.zeros(pins.size)])
    U = coupled_static_solution(model, [], fixed, values=vals)
    F = lattice_stiffness(model) @ U.ravel()
    E_lat = F[6 * y1 + 1].sum() / A * Lb / delta
    assert 2.0e4 < E_lat < 5.0e4
    # the coupled series
    up = couple(model, op_up, "interface_y1", kinematic_history=delta, axis=1, name="up")
    lo = couple(model, op_lo, "interface_y0", name="lo")
    U = coupled_static_solution(model, [up, lo], pins)
    for pv in (up, lo):
        pv.forces(U, 0.0)
    F_up = up.reaction()
    F_lo = lo.reaction()
    k_pred = 1.0 / (Lb / (E_lat * A) + 2 * Lf / (E_FE * A))
    assert F_up == pytest.approx(-F_lo, rel=1e-8)                  # equilibrium through the lattice
    assert F_up / delta == pytest.approx(k_pred, rel=0.03)


def test_follower_equals_prescribed_and_critical_step(band, blocks):
    """The upper block's loaded y DOFs following lattice platen nodes held at δ give the same static solution and
    the same total platen force as prescribing δ on those FE DOFs directly (round-off); the solver's Gershgorin step
    with the follower rows is below the exact coupled limit 2/ω_max."""
    meso, model = band
    x = meso.x
    op_up, op_lo = _fe_blocks(comps_up={"loaded": (1,)})
    delta = 1e-3
    plat = np.flatnonzero((x[:, 0] < 4.0) & (x[:, 1] > 35.0))
    pins = _pins(meso, plat)
    dp, vp = _fixed(plat, (1,), (delta,))
    fixed = np.concatenate([dp, pins])
    vals = np.concatenate([vp, np.zeros(pins.size)])
    K = lattice_stiffness(model)
    # prescribed: U_1 = δ on the FE y DOFs
    up_p = couple(model, op_up, "interface_y1", kinematic_history=delta, axis=1, name="up")
    lo = couple(model, op_lo, "interface_y0", name="lo")
    Up = coupled_static_solution(model, [up_p, lo], fixed, values=vals)
    Fp = K @ Up.ravel() + up_p.forces(Up, 0.0).ravel() + lo.forces(Up, 0.0).ravel()
    tot_p = Fp[6 * plat + 1].sum() + up_p.reaction()
    # followers: the same FE DOFs follow the platen nodes
    fol = [Follower(op_up.set1_select(component=1), plat, 1, name="T")]
    up_f = couple(model, op_up, "interface_y1", followers=fol, name="up")
    Uf = coupled_static_solution(model, [up_f, lo], fixed, values=vals)
    Ff = K @ Uf.ravel() + up_f.forces(Uf, 0.0).ravel() + lo.forces(Uf, 0.0).ravel()
    tot_f = Ff[6 * plat + 1].sum()
    assert np.abs(Uf - Up).max() < 1e-9 * np.abs(Up).max()
    assert tot_f == pytest.approx(tot_p, rel=1e-9)
    assert up_f.follower_forces[0] == pytest.approx(up_p.reaction(), rel=1e-9)
    assert up_f.follower_forces[0] > 0.5 * tot_f                  # the FE carries most of the platen force here
    assert up_f.energy() == pytest.approx(up_p.energy(), rel=1e-9)
    assert up_f.external_work() == 0.0                             # the platen's work is the solver's
    # critical step: Gershgorin (with the follower rows) below the exact coupled limit; the rows are not zero
    from csl_fem.solver.bcs import Platen
    from csl_fem.solver.explicit import ExplicitSolver
    s = ExplicitSolver(model, [Platen.displacement(plat, 1, 0.0, lateral="free")], 1e-9, providers=[up_f, lo])
    w = coupled_omega_max(model, [up_f, lo], seed=0)
    assert s.dt_crit <= 2.0 / w
    rows = up_f.stiffness_rows()
    assert np.all(rows[plat, 1] > 0)
    # mass weights: every platen node has the same follower-row quotient (the part of the rows from A_ff)
    q = rows[np.setdiff1d(plat, up_f.ties.master_ids), 1] / model.mass[np.setdiff1d(plat, up_f.ties.master_ids)]
    assert np.ptp(q) < 1e-9 * q.max()


def test_follower_errors(band, blocks):
    meso, model = band
    op_up, _ = blocks
    plat = np.arange(5)
    with pytest.raises(ValueError, match="set-1 DOF"):
        couple(model, op_up, "interface_y1", followers=[Follower([op_up.n1 + 3], plat, 1)])
    with pytest.raises(ValueError, match="follows two platens"):
        couple(model, op_up, "interface_y1", followers=[Follower([0, 1], plat, 1), Follower([1], np.arange(5, 9), 0)])
    with pytest.raises(ValueError, match="FE-slave tie"):
        couple(model, op_up, "interface_y1", followers=[Follower([0], plat, 1)], tie="lattice_slaves")
    with pytest.raises(ValueError, match="component"):
        Follower([0], plat, 4)



def test_set1_components_and_mean_displacement(band):
    """Public access to the set-1 layout (problems/four_point_shear.py read the private ``_comp1``): the component of
    each set-1 DOF (loaded face: y, z; left face: x, y, z) and the mean U_1 along one of them (vector history:
    x → 1e-3, y → 2e-3, z → −3e-3 mm); a component that set 1 does not have, or a bad one, is refused."""
    meso, model = band
    op = condense(FERegion(_block_spec("upc", size=(40.0, 20.0, 20.0), origin=(0.0, 50.0, 0.0))))
    node, comp = op.set1_dofs()
    u1 = np.select([comp == 0, comp == 1], [1e-3, 2e-3], -3e-3)
    pv = couple(model, op, "interface_y1", kinematic_history=lambda t: u1, name="up")
    np.testing.assert_array_equal(pv.set1_components, comp)
    pv.forces(np.zeros((model.n_nodes, 6)), 0.0)
    assert pv.set1_mean_displacement(0) == pytest.approx(1e-3, rel=1e-15)
    assert pv.set1_mean_displacement(1) == pytest.approx(2e-3, rel=1e-15)
    assert pv.set1_mean_displacement(2) == pytest.approx(-3e-3, rel=1e-15)
    with pytest.raises(ValueError, match="component = 3 is invalid"):
        pv.set1_mean_displacement(3)
    only_y = condense(FERegion(_block_spec("upy", comps={"loaded": (1,)}, size=(40.0, 20.0, 20.0),
                                           origin=(0.0, 50.0, 0.0))))
    pvy = couple(model, only_y, "interface_y1", kinematic_history=1e-3, axis=1, name="upy")
    pvy.forces(np.zeros((model.n_nodes, 6)), 0.0)
    assert pvy.set1_mean_displacement(1) == pytest.approx(1e-3, rel=1e-15)
    with pytest.raises(ValueError, match="no DOF of component 0"):
        pvy.set1_mean_displacement(0)
