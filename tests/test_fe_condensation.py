"""Static condensation of elastic FE regions (paper eqs. (21)–(27)).  Units: N, mm, s, tonne (MPa).

Run serially by pytest; the MPI test re-launches this file as a worker under ``mpirun -n 2``
(``python tests/test_fe_condensation.py --mpi-worker OUT.npz``).
"""
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from csl_fem.fe import condensation as cond
from csl_fem.fe.condensation import DenseBlockMemoryError, condense, dense_block_bytes, rigid_body_modes
from csl_fem.fe.gmsh_builders import build_elastic_block, build_steel_beam, write_msh
from csl_fem.fe.region import STEEL, ElasticRegionSpec, FERegion

E_C, NU_C = 37000.0, 0.2          # concrete-like block [MPa], [-]
BAR = (20.0, 20.0, 100.0)         # bar cross-section 20 x 20 mm, length 100 mm


def beam_spec(lc=40.0, lc_patch=20.0, kinematic=True):
    """Steel loading beam: set 1 = actuator patch (all components), set 3 = the two bearing patches."""
    return ElasticRegionSpec(
        "steel beam", build_steel_beam, E=STEEL["E"], nu=STEEL["nu"], density=STEEL["density"],
        interface_groups=("interface_1", "interface_2"),
        kinematic_groups=("actuator",) if kinematic else (),
        builder_kwargs={"lc": lc, "lc_patch": lc_patch})


def bar_spec(components=(0, 1, 2), lc=5.0):
    """Bar along z: set 1 = end z = 100 ('loaded'), set 3 = end z = 0 ('interface')."""
    return ElasticRegionSpec(
        "bar", build_elastic_block, E=E_C, nu=NU_C, density=2.4e-9, interface_groups=("interface",),
        kinematic_groups=("loaded",), kinematic_components=components,
        builder_kwargs={"size": BAR, "interface": "zmin", "loaded": "zmax", "lc": lc})


def dense_schur(K, b1, b3):
    """Reference A blocks from the dense K (numpy): A_bb = K_bb − K_b2 K_22⁻¹ K_2b."""
    n = K.shape[0]
    b = np.concatenate([b1, b3])
    i2 = np.setdiff1d(np.arange(n), b)
    Kd = K.toarray()
    K22 = Kd[np.ix_(i2, i2)]
    A = Kd[np.ix_(b, b)] - Kd[np.ix_(b, i2)] @ np.linalg.solve(K22, Kd[np.ix_(i2, b)])
    n1 = len(b1)
    return A[:n1, :n1], A[:n1, n1:], A[n1:, :n1], A[n1:, n1:]


def canonical_dofs(nodes, comps):
    return (3 * np.asarray(nodes)[:, None] + np.asarray(comps)[None, :]).ravel()


@pytest.fixture(scope="module")
def beam():
    reg = FERegion(beam_spec())
    return reg, condense(reg)


@pytest.fixture(scope="module")
def free_beam():
    reg = FERegion(beam_spec(kinematic=False))
    return reg, condense(reg)


@pytest.fixture(scope="module")
def bar():
    reg = FERegion(bar_spec())
    return reg, condense(reg)


# ------------------------------------------------------------------------------------------ blocks
def test_blocks_equal_dense_schur_complement(beam):
    reg, op = beam
    K = reg.stiffness_scipy()
    b1 = canonical_dofs(op.kinematic_nodes, op.kinematic_components)
    b3 = canonical_dofs(op.interface_nodes, (0, 1, 2))
    ref = dense_schur(K, b1, b3)
    scale = max(np.abs(r).max() for r in ref)
    for name, got, want in zip(("A11", "A13", "A31", "A33"), (op.A11, op.A13, op.A31, op.A33), ref):
        assert got.shape == want.shape, name
        err = np.abs(got - want).max() / scale
        assert err < 1e-10, f"{name}: max error {err:.3e} relative to max|A|"
        assert np.linalg.norm(got - want) <= 1e-10 * np.linalg.norm(want), name
    assert op.info["asymmetry_rel"] < 1e-12
    np.testing.assert_array_equal(op.A13, op.A31.T)
    np.testing.assert_array_equal(op.A33, op.A33.T)
    # sizes and the partition: every bearing/actuator node, all 3 components
    assert op.n3 == 3 * (len(reg.group_nodes("interface_1")) + len(reg.group_nodes("interface_2")))
    assert op.n1 == 3 * len(reg.group_nodes("actuator"))
    assert op.info["n1"] + op.info["n2"] + op.info["n3"] == reg.n_dofs


def test_ordering_and_geometry_of_interface(beam):
    reg, op = beam
    z = op.interface_coords[:, 2]
    assert np.allclose(z, 0.0)              # bottom face of the beam
    assert np.allclose(op.kinematic_coords[:, 2], 60.0)   # top face
    for gi, (g, xc) in enumerate((("interface_1", 40.0), ("interface_2", 440.0))):
        sl = op.interface_slice(g)
        assert np.all(op.interface_group[sl] == gi)
        assert np.all(np.abs(op.interface_coords[sl, 0] - xc) <= 5.0 + 1e-9)
        tags = op.interface_gmsh_tags[sl]
        assert np.all(np.diff(tags) > 0)    # sorted by gmsh node tag within a group


def test_condensed_operator_is_psd_with_exactly_six_rigid_modes(free_beam):
    _, op = free_beam
    assert op.n1 == 0
    R = rigid_body_modes(op.interface_coords)
    AR = op.A33 @ R
    assert np.abs(AR).max() < 1e-10 * np.abs(op.A33).max() * np.abs(R).max()
    assert np.allclose(op.interface_forces(None, R[:, 3]), 0.0, atol=1e-10 * np.abs(op.A33).max() * 500)
    lam = np.linalg.eigvalsh(op.A33)
    lmax = lam[-1]
    assert lam[0] > -1e-10 * lmax                    # positive semi-definite
    assert np.all(np.abs(lam[:6]) < 1e-10 * lmax)    # exactly 6 zero modes ...
    assert lam[6] > 1e-8 * lmax                      # ... and no more (K_22 pinned by set 3)


def test_rigid_modes_with_kinematic_set(beam):
    _, op = beam
    R = rigid_body_modes(np.vstack([op.kinematic_coords, op.interface_coords]))
    A = op.full_matrix()
    assert np.abs(A @ R).max() < 1e-10 * np.abs(A).max() * np.abs(R).max()
    # energy of a rigid motion is zero, of a deformation positive
    u = R @ np.array([0.1, -0.2, 0.3, 1e-3, -2e-3, 5e-4])
    n1 = op.n1
    assert abs(op.stored_energy(u[:n1], u[n1:])) < 1e-10 * np.abs(A).max() * np.abs(u).max() ** 2 * A.shape[0]
    rng = np.random.default_rng(1)
    v = rng.standard_normal(A.shape[0]) * 1e-3
    assert op.stored_energy(v[:n1], v[n1:]) > 0.0


# ----------------------------------------------------------------------------- bar vs dolfinx solution
def _field_end(x):
    """Prescribed displacement [mm] of the loaded end (z = 100): stretch, shear, twist, bending."""
    return np.stack([0.01 + 2e-4 * x[1], -0.005 - 3e-4 * x[0], 0.05 + 1e-3 * x[0] - 5e-4 * x[1]], axis=0)


def _field_interface(x):
    """Prescribed (lattice-side) displacement [mm] of the interface end (z = 0)."""
    return np.stack([1e-3 * x[0] * x[1] / 20.0, 2e-3 * np.sin(x[0] / 7.0), -0.01 + 1e-4 * x[0] ** 2], axis=0)


def _dolfinx_reactions(reg, f_end, f_int):
    """Full dolfinx solve of the bar with Dirichlet data on both ends; reactions r = K u at all nodes
    (by input index, (n_nodes, 3)) and the energy ½ uᵀKu."""
    import ufl
    from csl_fem import compat
    V = reg.V
    L = BAR[2]
    d_end = compat.locate_dofs_geometrical(V, lambda x: np.isclose(x[2], L))
    d_int = compat.locate_dofs_geometrical(V, lambda x: np.isclose(x[2], 0.0))
    import dolfinx
    g_end, g_int = dolfinx.fem.Function(V), dolfinx.fem.Function(V)
    g_end.interpolate(f_end)
    g_int.interpolate(f_int)
    bcs = [compat.dirichletbc(g_end, d_end), compat.dirichletbc(g_int, d_int)]
    v = ufl.TestFunction(V)
    zero = compat.constant(reg.mesh, np.zeros(3))  # no body force
    Lf = compat.form(ufl.inner(zero, v) * ufl.dx)
    u = compat.solve_linear_dirichlet(reg.stiffness_form(), Lf, bcs, V)
    K = reg.stiffness_matrix()
    uvec = compat.petsc_vector_of(u)
    r = K.createVecLeft()
    K.mult(uvec, r)
    energy = 0.5 * r.dot(uvec)
    return reg.owned_vector_to_nodal(r.getArray()), reg.owned_vector_to_nodal(uvec.getArray()), energy


def test_bar_reproduces_dolfinx_static_solution(bar):
    reg, op = bar
    X1, X3 = op.kinematic_coords.T, op.interface_coords.T
    U1 = _field_end(X1).T.ravel()
    U3 = _field_interface(X3).T.ravel()
    P1 = op.reactions(U1, U3).reshape(-1, 3)
    P3 = op.interface_forces(U1, U3).reshape(-1, 3)
    r, u, energy = _dolfinx_reactions(reg, _field_end, _field_interface)
    # the dolfinx solution has the prescribed values on both ends (independent dof location)
    np.testing.assert_allclose(u[op.kinematic_nodes].ravel(), U1, atol=1e-12)
    np.testing.assert_allclose(u[op.interface_nodes].ravel(), U3, atol=1e-12)
    scale = max(np.abs(P1).max(), np.abs(P3).max())
    assert scale > 1.0  # N: a real load
    assert np.abs(P1 - r[op.kinematic_nodes]).max() < 1e-8 * scale
    assert np.abs(P3 - r[op.interface_nodes]).max() < 1e-8 * scale
    # interior nodes carry no force (eq. (23)) in the dolfinx solution
    interior = np.setdiff1d(np.arange(reg.n_nodes), np.concatenate([op.kinematic_nodes, op.interface_nodes]))
    assert np.abs(r[interior]).max() < 1e-8 * scale
    assert op.stored_energy(U1, U3) == pytest.approx(energy, rel=1e-9)
    # global equilibrium of the condensed forces: resultant and moment vanish
    Xall = np.vstack([op.kinematic_coords, op.interface_coords])
    Pall = np.vstack([P1, P3])
    assert np.abs(Pall.sum(axis=0)).max() < 1e-9 * scale * len(Pall)
    assert np.abs(np.cross(Xall, Pall).sum(axis=0)).max() < 1e-9 * scale * len(Pall) * 100.0


def test_bar_axial_stiffness_bounds(bar):
    """Uniform axial stretch δ with both ends clamped laterally: F ≥ E A δ / L (extra constraint
    stiffens), within 10 %; releasing the lateral components of the loaded end lowers F."""
    _, op = bar
    delta = 0.01  # mm
    A, L = BAR[0] * BAR[1], BAR[2]
    F0 = E_C * A * delta / L
    U1 = np.tile([0.0, 0.0, delta], op.kinematic_nodes.size)
    F_clamped = op.reactions(U1, np.zeros(op.n3)).reshape(-1, 3)[:, 2].sum()
    assert F0 <= F_clamped <= 1.10 * F0, (F_clamped, F0)
    assert op.stored_energy(U1, np.zeros(op.n3)) == pytest.approx(0.5 * F_clamped * delta, rel=1e-10)
    reg_z = FERegion(bar_spec(components=(2,)))
    op_z = condense(reg_z)
    assert op_z.n1 == op_z.kinematic_nodes.size
    F_free = op_z.reactions(np.full(op_z.n1, delta), np.zeros(op_z.n3)).sum()
    assert F0 <= F_free < F_clamped, (F0, F_free, F_clamped)


def test_rigid_lattice_motion_gives_zero_interface_force():
    """Coupled patch test: lattice nodes on the interface plane, FE nodes tied by master–slave;
    a rigid motion of the lattice produces no force on the lattice (set 1 empty)."""
    from scipy.spatial import Delaunay
    from csl_fem.fe.master_slave import build_ties, scatter_to_masters, slave_displacements
    spec = ElasticRegionSpec("block", build_elastic_block, E=E_C, nu=NU_C, interface_groups=("interface",),
                             kinematic_groups=(), builder_kwargs={"size": (40, 40, 40), "lc": 10.0, "loaded": None})
    op = condense(FERegion(spec))
    rng = np.random.default_rng(3)
    pts = np.vstack([[[0, 0], [40, 0], [0, 40], [40, 40]], rng.uniform(0, 40, (60, 2))])
    X = np.column_stack([pts, np.zeros(len(pts))])
    ties = build_ties(X, Delaunay(pts).simplices, op.interface_coords)
    u_lat = np.zeros((len(X), 6))
    u_lat[:, :3] = (rigid_body_modes(X, center=np.array([20.0, 20.0, 0.0])) @ np.array([0.1, 0.2, -0.3, 1e-3, 2e-3, -3e-3])).reshape(-1, 3)
    U3 = slave_displacements(ties, u_lat)
    P3 = op.interface_forces(None, U3)
    f = scatter_to_masters(ties, P3, np.zeros((len(X), 6)), scale=-1.0)
    assert np.abs(f).max() < 1e-9 * np.abs(op.A33).max() * 0.3
    # a non-rigid lattice motion does load the lattice
    u_lat[:, 0] += 1e-3 * X[:, 0]  # in-plane stretch of the interface
    P3 = op.interface_forces(None, slave_displacements(ties, u_lat))
    assert np.abs(P3).max() > 1e-6 * np.abs(op.A33).max()


# ------------------------------------------------------------------------------------- errors, I/O
def test_too_large_interface_raises_before_allocation(monkeypatch):
    reg = FERegion(bar_spec(lc=10.0))

    def boom(*a, **k):  # pragma: no cover - must not be reached
        raise AssertionError("assembly / factorisation reached despite the memory limit")

    monkeypatch.setattr(cond, "_factor_k22", boom)
    monkeypatch.setattr(reg, "stiffness_matrix", boom)
    with pytest.raises(DenseBlockMemoryError) as ei:
        condense(reg, memory_limit=64 * 1024)
    msg = str(ei.value)
    n3 = 3 * len(reg.group_nodes("interface"))
    assert f"n3 = {n3}" in msg and "coarser" in msg and "memory_limit" in msg
    assert isinstance(ei.value, ValueError)
    assert dense_block_bytes(10, 20, 100, 5) == 16 * 900 + 16 * 100 * 5 + 16 * 30 * 5


def test_overlapping_sets_raise():
    spec = ElasticRegionSpec("bad", build_elastic_block, E=E_C, nu=NU_C, interface_groups=("interface",),
                             kinematic_groups=("side",),
                             builder_kwargs={"size": (20, 20, 20), "lc": 10.0, "extra_groups": {"side": "xmin"}})
    with pytest.raises(ValueError, match="both set 1"):
        condense(FERegion(spec))


def test_msh_file_chunking_and_npz_roundtrip(tmp_path, bar):
    _, op = bar
    path = tmp_path / "bar.msh"
    kw = dict(bar_spec().builder_kwargs)
    write_msh(build_elastic_block, str(path), **kw)
    spec = ElasticRegionSpec("bar-file", str(path), E=E_C, nu=NU_C, density=2.4e-9,
                             interface_groups=("interface",), kinematic_groups=("loaded",))
    reg = FERegion(spec)
    op2 = condense(reg, chunk=17)           # several matSolve chunks
    assert op2.info["n_chunks"] > 1
    np.testing.assert_array_equal(op2.interface_gmsh_tags, op.interface_gmsh_tags)
    np.testing.assert_allclose(op2.interface_coords, op.interface_coords, atol=1e-9)
    s = np.abs(op.A33).max()
    for a, b in ((op2.A11, op.A11), (op2.A13, op.A13), (op2.A33, op.A33)):
        assert np.abs(a - b).max() < 1e-10 * s
    # mass: total ρ V and the interface share
    assert reg.total_mass() == pytest.approx(2.4e-9 * BAR[0] * BAR[1] * BAR[2], rel=1e-12)
    assert np.all(op2.interface_mass > 0) and op2.interface_mass.sum() < reg.total_mass()
    f = tmp_path / "op.npz"
    op2.save_npz(f)
    op3 = cond.CondensedOperator.load_npz(f)
    np.testing.assert_array_equal(op3.A33, op2.A33)
    assert op3.group_names == op2.group_names and op3.info["n3"] == op2.n3
    b = op2.stiffness_bounds()
    assert b.shape == (op2.n3,) and np.all(b >= np.abs(np.diag(op2.A33)))


def test_mesh_scripts_write_msh(tmp_path):
    """meshes/*.py run as scripts, deterministically (same file twice)."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    outs = []
    for i in range(2):
        out = tmp_path / f"block{i}.msh"
        res = subprocess.run([sys.executable, os.path.join(root, "meshes", "elastic_block.py"), "-o", str(out),
                              "--size", "20", "20", "40", "--lc", "10"], capture_output=True, text=True, timeout=120)
        assert res.returncode == 0, res.stderr
        outs.append(out.read_bytes())
    assert outs[0] == outs[1]
    reg = FERegion(ElasticRegionSpec("script block", str(tmp_path / "block0.msh"), E=E_C, nu=NU_C))
    assert set(reg.groups) >= {"domain", "interface", "loaded"}
    assert np.allclose(reg.x[reg.group_nodes("interface"), 2], 0.0)
    assert np.allclose(reg.x[reg.group_nodes("loaded"), 2], 40.0)
    res = subprocess.run([sys.executable, os.path.join(root, "meshes", "steel_beam.py"), "-o",
                          str(tmp_path / "beam.msh"), "--lc", "40", "--lc-patch", "20"],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert '"interface_1"' in res.stdout and '"actuator"' in res.stdout


# ---------------------------------------------------------------------------------------------- MPI
MPI_SPEC = dict(lc=30.0, lc_patch=10.0)


def _mpi_cases():
    """Specs condensed by the 2-rank worker and serially: the beam (two interface groups + actuator)
    and a block with a refined interface (its set-3 PETSc indices interleave between the ranks)."""
    block = ElasticRegionSpec("block", build_elastic_block, E=E_C, nu=NU_C, interface_groups=("interface",),
                              kinematic_groups=("loaded",),
                              builder_kwargs={"size": (100.0, 100.0, 100.0), "lc": 20.0, "lc_interface": 5.0})
    return {"beam": beam_spec(**MPI_SPEC), "block": block}


@pytest.mark.mpi
def test_mpi_two_ranks_match_serial(tmp_path):
    mpirun = shutil.which("mpirun") or shutil.which("mpiexec")
    if mpirun is None:
        pytest.skip("mpirun/mpiexec not found on PATH: cannot run the 2-rank condensation")
    cmd = [mpirun, "--allow-run-as-root", "--oversubscribe", "-n", "2", sys.executable, os.path.abspath(__file__),
           "--mpi-worker", str(tmp_path)]
    env = dict(os.environ)
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env,
                         cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    assert res.returncode == 0, f"mpirun failed:\nSTDOUT:\n{res.stdout[-3000:]}\nSTDERR:\n{res.stderr[-3000:]}"
    for name, spec in _mpi_cases().items():
        par = cond.CondensedOperator.load_npz(tmp_path / f"{name}.npz")
        assert par.info["mpi_size"] == 2
        ser = condense(FERegion(spec))
        np.testing.assert_array_equal(par.interface_nodes, ser.interface_nodes)
        np.testing.assert_array_equal(par.interface_gmsh_tags, ser.interface_gmsh_tags)
        np.testing.assert_array_equal(par.interface_coords, ser.interface_coords)
        np.testing.assert_array_equal(par.kinematic_nodes, ser.kinematic_nodes)
        for blk in ("A11", "A13", "A31", "A33"):
            a, b = getattr(par, blk), getattr(ser, blk)
            assert np.abs(a - b).max() <= 1e-10 * np.abs(b).max(), (name, blk)


def _mpi_worker(outdir):
    from mpi4py import MPI
    comm = MPI.COMM_WORLD
    for name, spec in _mpi_cases().items():
        op = condense(FERegion(spec, comm))
        full0 = comm.bcast(op.full_matrix() if comm.rank == 0 else None, root=0)
        assert np.array_equal(full0, op.full_matrix()), f"{name}: ranks disagree on A"
        nodes0 = comm.bcast(op.interface_nodes if comm.rank == 0 else None, root=0)
        assert np.array_equal(nodes0, op.interface_nodes), f"{name}: ranks disagree on the ordering"
        if comm.rank == 0:
            op.save_npz(os.path.join(outdir, f"{name}.npz"))


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--mpi-worker":
        _mpi_worker(sys.argv[2])
