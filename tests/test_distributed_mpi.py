"""Collective tests of the distributed lattice (issue 12), run under ``mpirun -n P`` (P = 1 … 4, oversubscribed) by
``tests/test_distributed.py::test_under_mpirun``, and at P = 1 by a plain pytest run. Every assertion is taken after
the collective calls, on a value reduced over the ranks, so that a failure on one rank fails all and nothing hangs.
Units: N, mm, s, tonne.
"""
import os

import numpy as np
import pytest

from csl_fem.geometry.mesostructure import GenerationOptions, generate
from csl_fem.geometry.shapes import Box
from csl_fem.geometry.sieve import MixDesign
from csl_fem.lattice.constitutive import S_KAP
from csl_fem.lattice.model import ForceEvaluator, build_model

MPI = pytest.importorskip("mpi4py.MPI")

from csl_fem.distributed.forces import DistributedForceEvaluator, gather_owned  # noqa: E402

COMM = MPI.COMM_WORLD


def _all(flag):
    """True on every rank iff ``flag`` is true on every rank."""
    return bool(COMM.allreduce(int(bool(flag)), op=MPI.MIN))


@pytest.fixture(scope="module")
def cube():
    """40 mm cube, Fuller sizes 2–10 mm (985 nodes, 6 842 struts, 5 796 tetrahedra), the same on every rank."""
    meso = generate(Box((40.0, 40.0, 40.0)), MixDesign(sizes=(2.0, 2.8, 4.0, 5.6, 8.0, 10.0), fractions=None),
                    options=GenerationOptions(seed=5))
    return meso, build_model(meso)


def _random_field(model, seed=1):
    rng = np.random.default_rng(seed)
    U = np.zeros((model.n_nodes, 6))
    U[:, :3] = 2e-4 * rng.standard_normal((model.n_nodes, 3))     # mm: strains ~1e-4, half the struts soften
    U[:, 3:] = 5e-5 * rng.standard_normal((model.n_nodes, 3))     # rad
    return U


@pytest.mark.parametrize("partition", ["ptscotch", "morton"])
@pytest.mark.parametrize("exchange", ["neighbor", "p2p"])
def test_ghost_exchange_forces_equal_serial_bit_for_bit(cube, partition, exchange):
    meso, model = cube
    U0 = _random_field(model)
    fe = ForceEvaluator(model)
    S = model.new_state()
    dfe = DistributedForceEvaluator(model, COMM, partition=partition, exchange=exchange)
    L = dfe.local
    SL = L.new_state()
    UL = dfe.scatter(np.zeros_like(U0))
    ok = True
    for k in range(1, 6):                      # a loading sequence: damage develops and its state is carried over
        U = k * U0
        F = fe(U, S)
        UL[:L.n_owned] = U[L.owned]            # only the owned rows are set ...
        UL[L.n_owned:] = np.nan                # ... the ghosts must come from the exchange
        FL = dfe(UL, SL)
        ok &= np.array_equal(UL, U[L.nodes])
        ok &= np.array_equal(FL, F[L.owned])
    ok &= np.array_equal(SL, S[L.strut_ids])
    Fg = gather_owned(COMM, L, FL)
    if COMM.rank == 0:
        ok &= np.array_equal(Fg, F)
    assert _all(ok)
    assert (S[:, S_KAP] > 0).mean() > 0.2       # the comparison covers softening struts
    assert dfe.partition.struts_per_part.sum() == model.n_struts + dfe.partition.edge_cut
    assert COMM.allreduce(L.n_owned) == model.n_nodes
    assert dfe.exchange.count == 5
    if COMM.size > 1:
        assert _all(L.n_ghosts > 0) and dfe.partition.edge_cut > 0
    dfe.exchange.free()


# ---------------------------------------------------------------------------------------------
# distributed explicit runs against ExplicitSolver
# ---------------------------------------------------------------------------------------------
from csl_fem.solver.bcs import Fixed, Load, Platen, Prescribed  # noqa: E402
from csl_fem.solver.explicit import ExplicitSolver, InstabilityError  # noqa: E402
from csl_fem.solver.loading import PiecewiseLinear  # noqa: E402
from csl_fem.distributed.solver import DistributedExplicitSolver  # noqa: E402


@pytest.fixture(scope="module")
def prism():
    """40 × 40 × 60 mm tension prism, the paper's Section 6 mix (seed 2)."""
    meso = generate(Box((40.0, 40.0, 60.0)), options=GenerationOptions(seed=2))
    return meso, build_model(meso)


def _scene(meso, variant):
    """Tension to ε = 4e-4 in 1e-4 s (damaging): 'locked' — glued/free platens, pins; 'free' — a top platen with
    free rotation, a bottom platen with Coulomb-friction lateral DOFs, a lateral Load on a few side nodes, a Prescribed
    lateral displacement of a few others."""
    bot, top = meso.nodes_on("z0"), meso.nodes_on("z1")
    hist = PiecewiseLinear((0.0, 1e-4), (0.0, 4e-4 * 60.0))
    if variant == "locked":
        return [Platen.displacement(bot, 2, 0.0, lateral="free", name="bot"),
                Platen.displacement(top, 2, hist, lateral="fixed", name="top"),
                Fixed(bot[:1], (0, 1), name="pin"), Fixed(bot[1:2], (0,), name="pin2")]
    side = meso.nodes_on("x1")
    side = side[~np.isin(side, np.r_[bot, top])][:6]
    left = meso.nodes_on("x0")
    left = left[~np.isin(left, np.r_[bot, top])][:4]
    return [Prescribed(left, (0,), PiecewiseLinear((0.0, 1e-4), (0.0, -2e-3)), name="pull"),
            Platen.displacement(bot, 2, 0.0, lateral="friction", mu=0.3, name="bot"),
            Platen.displacement(top, 2, hist, rotation="free", lateral="free", name="top"),
            Fixed(top[:1], (0, 1), name="pin"), Load(side, 1, PiecewiseLinear((0.0, 1e-4), (0.0, 2.0)), name="push")]


@pytest.mark.parametrize("variant", ["locked", "free"])
def test_tension_prism_history_equals_serial_bit_for_bit(prism, variant, monkeypatch):
    import csl_fem.distributed.solver as dsol
    monkeypatch.setattr(dsol, "CHUNK", 300)            # the energy densities in several chunks (elementwise)
    meso, model = prism
    kw = dict(t_end=1.5e-4, damping=2e5 if variant == "locked" else 0.0, output_every=25)
    ser = ExplicitSolver(model, _scene(meso, variant), **kw).run()
    if variant == "free":      # slabs along x: the platens' nodes (z faces) lie on every rank
        part = np.minimum(np.argsort(np.argsort(model.x[:, 0], kind="stable")) * COMM.size // model.n_nodes,
                          COMM.size - 1)
    else:
        part = "ptscotch"
    d = DistributedExplicitSolver(model, _scene(meso, variant), energies="exact", partition=part, **kw)
    r = d.run()
    Ug, Sg = d.gather(r.U), d.gather_state()
    ok = d.dt_crit_distributed == ser.dt_critical and r.dt == ser.dt and r.n_steps == ser.n_steps
    hs, hd = ser.history, r.history
    ok &= list(hs) == list(hd) and all(np.array_equal(hs[k], hd[k]) for k in hs)     # every column, every bit
    if COMM.rank == 0:
        ok &= np.array_equal(Ug, ser.U) and np.array_equal(Sg, ser.S)
    assert _all(ok)
    assert hs["W_diss_N"][-1] + hs["W_diss_T"][-1] > 0.02 * hs["W_int"][-1]   # damage developed
    if variant == "free":
        assert abs(hs["top_rot_b"][-1]) + abs(hs["top_rot_c"][-1]) > 0           # the free platen rotates
        assert hs["bot_friction_work"][-1] < 0
        owners = np.unique(d.partition.part[meso.nodes_on("z1")])
        if COMM.size > 1:
            assert len(owners) == COMM.size, "the free platen's nodes should lie on every rank"
    rep = d.mpi_report()
    if COMM.rank == 0:
        assert sum(rep["nodes_per_rank"]) == model.n_nodes and rep["edge_cut"] == d.partition.edge_cut


@pytest.mark.parametrize("variant", ["locked", "free"])
def test_initial_velocity_history_equals_serial_bit_for_bit(prism, variant):
    """A random initial velocity (1 mm/s, 0.01 rad/s) on every node, the constrained, loaded and friction DOFs
    included: the start-up step's work Δt (R·V^0 + F_ext·V^0) makes every history column bit-identical in "exact"
    mode (and W_ext within 1e-12 in "reduce")."""
    meso, model = prism
    rng = np.random.default_rng(3)
    V0 = rng.standard_normal((model.n_nodes, 6))
    V0[:, 3:] *= 0.01
    kw = dict(t_end=3e-5, output_every=25, initial_velocity=V0)
    ser = ExplicitSolver(model, _scene(meso, variant), **kw).run()
    hs = ser.history
    ok = True
    for energies in ("exact", "reduce"):
        hd = DistributedExplicitSolver(model, _scene(meso, variant), energies=energies, partition="morton",
                                       **kw).run().history
        if energies == "exact":
            ok &= list(hs) == list(hd) and all(np.array_equal(hs[k], hd[k]) for k in hs)
        else:
            ok &= bool(np.all(np.abs(hd["W_ext"] - hs["W_ext"]) <= 1e-12 * np.abs(hs["W_ext"]).max()))
    assert _all(ok)
    assert hs["W_ext"][1] != 0.0


def test_stop_when_ends_every_rank_after_the_serial_record(prism):
    """stop_when (a criterion on the history row, e.g. a post-peak drop) decided on rank 0: the run ends on every
    rank after the same record as ExplicitSolver's, with the same stopped_by and history."""
    meso, model = prism
    seen = []

    def after_peak(row):
        seen.append(row["top_force"])
        return "post-peak" if row["top_force"] < 0.97 * max(seen) else None
    kw = dict(t_end=1.5e-4, output_every=10)
    ser = ExplicitSolver(model, _scene(meso, "locked"), stop_when=after_peak, **kw).run()
    seen.clear()
    r = DistributedExplicitSolver(model, _scene(meso, "locked"), stop_when=after_peak, partition="morton", **kw).run()
    hs, hd = ser.history, r.history
    ok = r.stopped_by == ser.stopped_by == "post-peak" and r.completed
    ok &= list(hs) == list(hd) and all(np.array_equal(hs[k], hd[k]) for k in hs)
    assert _all(ok)
    assert hs["step"][-1] < ser.n_steps


def test_reduce_mode_kinematics_bit_for_bit_energies_to_round_off(prism, monkeypatch):
    import csl_fem.distributed.solver as dsol
    monkeypatch.setattr(dsol, "CHUNK", 300)            # the per-rank energy sums in several chunks
    meso, model = prism
    kw = dict(t_end=1.5e-4, damping=2e5, output_every=25)
    ser = ExplicitSolver(model, _scene(meso, "free"), **kw).run()
    d = DistributedExplicitSolver(model, _scene(meso, "free"), energies="reduce", partition="morton", **kw)
    r = d.run()
    hs, hd = ser.history, r.history
    exact = ["step", "time"] + [k for k in hs if k.startswith(("top_", "bot_")) and
                                k.split("_", 1)[1] in ("disp", "force", "moment_b", "moment_c", "rot_b", "rot_c")]
    ok = all(np.array_equal(hs[k], hd[k]) for k in exact)
    for k in hs:
        if k not in exact and k != "energy_error":
            scale = np.abs(hs[k]).max()
            ok &= bool(np.all(np.abs(hd[k] - hs[k]) <= 1e-12 * max(scale, 1e-300)))
    ok &= bool(np.all(np.abs(hd["energy_error"] - hs["energy_error"]) < 1e-12))
    Ug = d.gather(r.U)
    if COMM.rank == 0:
        ok &= np.array_equal(Ug, ser.U)
    assert _all(ok)


def test_instability_on_any_rank_stops_all_with_its_message(prism):
    meso, model = prism
    dtc = model.critical_time_step()
    c = model.x.mean(0)
    V0 = np.zeros((model.n_nodes, 6))
    V0[:, :3] = 1e-2 * (model.x - c) * np.array([1.0, -0.5, 0.7])
    d = DistributedExplicitSolver(model, [], t_end=400 * 2.5 * dtc, dt=2.5 * dtc, output_every=5, initial_velocity=V0,
                                  allow_supercritical=True, energies="reduce")
    msg = ""
    try:
        d.run()
    except InstabilityError as e:
        msg = str(e)
    msgs = COMM.allgather(msg)
    assert all(m and m == msgs[0] for m in msgs), msgs
    assert "unstable" in msgs[0] and "critical" in msgs[0] and f"{COMM.size} ranks" in msgs[0]


def test_unsupported_arguments_are_refused(prism):
    meso, model = prism
    with pytest.raises(ValueError, match="monitors"):
        DistributedExplicitSolver(model, [], t_end=1e-6, monitors={"x": 0.0})
    with pytest.raises(ValueError, match="field_every = 10 is invalid: strut fields need out_dir"):
        DistributedExplicitSolver(model, [], t_end=1e-6, field_every=10)
    with pytest.raises(ValueError, match="energies"):
        DistributedExplicitSolver(model, [], t_end=1e-6, energies="approx")


# ---------------------------------------------------------------------------------------------
# condensed FE regions (providers) and monitors in the distributed loop
# ---------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def fe_band():
    """A lattice band 40 × 30 × 20 mm (y ∈ [20, 50], seed 2) between two elastic FE blocks 40 × 20 × 20 mm,
    condensed once (collective; the operator is the same on every rank): 'up' on the band's y1 face (fine mesh:
    forward tie, its top face y = 70 the kinematic set, y only) and 'lo' on its y0 face (coarse mesh: reverse tie,
    the lattice face nodes follow the FE triangles; its bottom y = 0 held in x, y, z)."""
    from csl_fem.fe.condensation import condense
    from csl_fem.fe.gmsh_builders import build_elastic_block
    from csl_fem.fe.region import ElasticRegionSpec, FERegion
    from csl_fem.geometry.shapes import SubRegion
    meso = generate(SubRegion(Box((40.0, 30.0, 20.0)), interfaces=("y0", "y1"), offset=(0.0, 20.0, 0.0)),
                    options=GenerationOptions(seed=2))

    def spec(name, origin, interface, loaded, lc, comps):
        return ElasticRegionSpec(name, build_elastic_block, E=35000.0, nu=0.19, density=2.4e-9,
                                 interface_groups=("interface",), kinematic_groups=("loaded",),
                                 kinematic_components={"loaded": comps},
                                 builder_kwargs=dict(size=(40.0, 20.0, 20.0), origin=origin, interface=interface,
                                                     loaded=loaded, lc=lc[0], lc_interface=lc[1], model_name=name))
    op_up = condense(FERegion(spec("up", (0.0, 50.0, 0.0), "ymin", "ymax", (7.0, 5.0), (1,))))
    op_lo = condense(FERegion(spec("lo", (0.0, 0.0, 0.0), "ymax", "ymin", (20.0, 20.0), (0, 1, 2))))
    return meso, build_model(meso), op_up, op_lo


def _fe_scene(fe_band, variant):
    """'actuator': the up block's top face pulled along y (h(t), scalar set-1 history), nothing on the lattice;
    'followers': the up block's top face y DOFs follow a rigid lattice platen (the band's nodes x < 6 mm, y > 35 mm)
    pulled along y, with a pin. Both: the lo block on the reverse tie. Returns (bcs, providers) — fresh objects."""
    from csl_fem.fe.coupling import Follower, couple
    meso, model, op_up, op_lo = fe_band
    hist = PiecewiseLinear((0.0, 1e-4), (0.0, 8e-3))
    lo = couple(model, op_lo, "interface_y0", name="lo", tie="lattice_slaves")
    if variant == "actuator":
        return [], [couple(model, op_up, "interface_y1", kinematic_history=hist, axis=1, name="up"), lo]
    x = meso.x
    plat = np.flatnonzero((x[:, 0] < 6.0) & (x[:, 1] > 35.0))
    plat = plat[~np.isin(plat, lo.slave_nodes)]
    fol = [Follower(op_up.set1_select(component=1), plat, 1, name="T")]
    up = couple(model, op_up, "interface_y1", followers=fol, name="up")
    return [Platen.displacement(plat, 1, hist, lateral="free", name="plat")], [up, lo]


def _x_slabs(model):
    """Slabs along x: both FE interfaces (the band's y faces) and the platen lie on every rank."""
    return np.minimum(np.argsort(np.argsort(model.x[:, 0], kind="stable")) * COMM.size // model.n_nodes,
                      COMM.size - 1)


def _eq(a, b):
    return np.array_equal(a, b, equal_nan=True)


@pytest.mark.parametrize("variant,partition", [("actuator", "ptscotch"), ("followers", "slabs")])
def test_fe_regions_history_equals_serial_bit_for_bit(fe_band, variant, partition):
    """Lattice band + a forward-tie FE block (scalar set-1 history, or set-1 DOFs following a rigid lattice platen)
    + a reverse-tie FE block (its interface DOFs are DOFs of the loop), with damping and a monitor (the band's
    mean y elongation): with energies="exact" every history column — the FE columns (reactions, P_3, u_3, energy,
    work, the reverse tie's kinetic energy and correction) and the monitor included — and U, S are the serial
    ExplicitSolver's bit for bit; the critical step with the FE rows too; the energy balance closes."""
    meso, model = fe_band[:2]
    top, bot = meso.nodes_on("interface_y1"), meso.nodes_on("interface_y0")
    mon = {"elong": lambda U: float(U[top, 1].mean() - U[bot, 1].mean())}
    kw = dict(t_end=1.2e-4, damping=1e4, output_every=20, monitors=mon)
    bcs, pvs = _fe_scene(fe_band, variant)
    ser = ExplicitSolver(model, bcs, providers=pvs, **kw).run()
    bcs, pvs = _fe_scene(fe_band, variant)
    part = _x_slabs(model) if partition == "slabs" else partition
    d = DistributedExplicitSolver(model, bcs, providers=pvs, energies="exact", partition=part, **kw)
    r = d.run()
    Ug, Sg = d.gather(r.U), d.gather_state()
    hs, hd = ser.history, r.history
    ok = d.dt_crit_distributed == ser.dt_critical and r.dt == ser.dt and r.n_steps == ser.n_steps
    ok &= list(hs) == list(hd) and all(_eq(hs[k], hd[k]) for k in hs)
    if COMM.rank == 0:
        ok &= np.array_equal(Ug, ser.U) and np.array_equal(Sg, ser.S)
    assert _all(ok)
    assert "up_energy" in hs and "lo_kinetic" in hs and "elong" in hs
    assert np.abs(hs["energy_error"]).max() < 1e-10
    assert hs["W_diss_N"][-1] + hs["W_diss_T"][-1] > 0.05 * hs["W_int"][-1]     # the band cracks
    assert hs["elong"][-1] > 0 and hs["lo_reaction_y"][-1] < 0
    if variant == "followers":
        assert hs["plat_force"][-1] != 0 and hs["up_work"][-1] == 0.0
    rep = d.mpi_report()
    if COMM.rank == 0:
        assert rep["fe_coupled_nodes"] == d.bridge.nodes.size > 0
        # the condensed products are split by rows (fe_matvec="split", the default): every row on exactly one rank
        rows = np.array(rep["fe_matvec_rows_per_rank"])                  # (ranks, providers)
        total = np.array([n for _, _, n in d.bridge.matvec_rows])
        assert rows.shape == (COMM.size, len(pvs))
        assert np.array_equal(rows.sum(axis=0), total) if COMM.size > 1 else np.array_equal(rows[0], total)
        if COMM.size > 1:
            assert rep["fe_matvec"] == "split" and rows[:, 0].max() < total[0]   # the up block's 135+ rows are shared
    if COMM.size > 1 and partition == "slabs":
        owners = np.unique(d.partition.part[d.bridge.nodes])
        assert len(owners) == COMM.size, "the FE-coupled nodes should lie on every rank"


def test_fe_matvec_replicated_equals_split(fe_band):
    """fe_matvec="replicated" (the whole product on every rank) and "split" give the same history bit for bit."""
    meso, model = fe_band[:2]
    kw = dict(t_end=6e-5, damping=1e4, output_every=20, energies="exact", partition="ptscotch")
    h = []
    for mode in ("replicated", "split"):
        bcs, pvs = _fe_scene(fe_band, "actuator")
        h.append(DistributedExplicitSolver(model, bcs, providers=pvs, fe_matvec=mode, **kw).run().history)
    assert _all(list(h[0]) == list(h[1]) and all(_eq(h[0][k], h[1][k]) for k in h[0]))
    with pytest.raises(ValueError, match="fe_matvec = 'rows'"):
        DistributedExplicitSolver(model, [], providers=[], fe_matvec="rows", **kw)


def test_fe_regions_reduce_mode_to_round_off(fe_band):
    """energies="reduce" with FE regions: kinematic and FE columns bit for bit (the providers are replicated), the
    summed energies within 1e-12 of each column's maximum."""
    meso, model = fe_band[:2]
    kw = dict(t_end=1.2e-4, damping=1e4, output_every=20)
    bcs, pvs = _fe_scene(fe_band, "followers")
    ser = ExplicitSolver(model, bcs, providers=pvs, **kw).run()
    bcs, pvs = _fe_scene(fe_band, "followers")
    r = DistributedExplicitSolver(model, bcs, providers=pvs, energies="reduce", partition="morton", **kw).run()
    hs, hd = ser.history, r.history
    exact = ["step", "time"] + [k for k in hs if k.startswith(("up_", "lo_", "plat_"))]
    ok = list(hs) == list(hd) and all(_eq(hs[k], hd[k]) for k in exact)
    for k in hs:
        if k not in exact and k != "energy_error":
            ok &= bool(np.all(np.abs(hd[k] - hs[k]) <= 1e-12 * max(np.abs(hs[k]).max(), 1e-300)))
    ok &= bool(np.all(np.abs(hd["energy_error"] - hs["energy_error"]) < 1e-12))
    assert _all(ok)


def test_strut_fields_pieces_equal_the_serial_field(prism, tmp_path_factory):
    """field_every: each rank writes its owned struts as a VTU piece, rank 0 the .pvtu and struts.pvd. Read back
    with meshio, the union of the pieces holds every strut exactly once, with the serial struts_#####.vtu's cell
    values bit for bit (compared by global strut id), and every piece's points carry the serial displacement and
    rotation of their nodes; the .pvd lists the serial times."""
    import meshio
    import re
    meso, model = prism
    d = COMM.bcast(str(tmp_path_factory.mktemp("fields")) if COMM.rank == 0 else None, root=0)
    kw = dict(t_end=1.5e-4, damping=0.0, output_every=25, field_every=50)
    ExplicitSolver(model, _scene(meso, "free"), out_dir=os.path.join(d, "ser"), **kw).run() if COMM.rank == 0 \
        else None
    dd = DistributedExplicitSolver(model, _scene(meso, "free"), out_dir=os.path.join(d, "dist"), partition="morton",
                                   energies="reduce", **kw)
    dd.run()
    COMM.Barrier()
    ok = True
    if COMM.rank == 0:
        pvd_s = open(os.path.join(d, "ser", "struts.pvd")).read()
        pvd_d = open(os.path.join(d, "dist", "struts.pvd")).read()
        ts = re.findall(r'timestep="([^"]+)"', pvd_s)
        ok &= ts == re.findall(r'timestep="([^"]+)"', pvd_d) and len(ts) >= 3
        for k in range(len(ts)):
            ser = meshio.read(os.path.join(d, "ser", "fields", f"struts_{k:05d}.vtu"))
            pvtu = open(os.path.join(d, "dist", "fields", f"struts_{k:05d}.pvtu")).read()
            pieces = re.findall(r'Piece Source="([^"]+)"', pvtu)
            ok &= len(pieces) == COMM.size and 'Name="strut_id"' in pvtu and 'Name="damage"' in pvtu
            ids, vals, sd = [], {n: [] for n in ser.cell_data}, []
            for pc in pieces:
                m = meshio.read(os.path.join(d, "dist", "fields", pc))
                sid = m.cell_data["strut_id"][0]
                ids.append(sid)
                for n in vals:
                    vals[n].append(m.cell_data[n][0])
                nid = m.point_data["node_id"]
                ok &= np.array_equal(m.points, ser.points[nid])
                for n in ("displacement", "rotation"):
                    ok &= np.array_equal(m.point_data[n], ser.point_data[n][nid])
                ok &= np.array_equal(nid[m.cells[0].data], model.struts[sid])     # the lines join the right nodes
            ids = np.concatenate(ids)
            ok &= np.array_equal(np.sort(ids), np.arange(model.n_struts))         # every strut, exactly once
            for n in vals:
                ok &= np.array_equal(np.concatenate(vals[n]), ser.cell_data[n][0][ids])
        ok &= float(ser.cell_data["dissipated"][0].sum()) > 0                     # the compare covers damage
    assert _all(ok)


def test_fe_region_refusals(fe_band):
    """A provider whose own DOFs carry a boundary condition is refused as by ExplicitSolver."""
    meso, model = fe_band[:2]
    bcs, pvs = _fe_scene(fe_band, "actuator")
    sl = pvs[1].slave_nodes[:2]
    with pytest.raises(ValueError, match="also carries a boundary condition"):
        DistributedExplicitSolver(model, [Fixed(sl, (0,), name="pin")], t_end=1e-6, providers=pvs)


# ---------------------------------------------------------------------------------------------
# the lattice read per rank from a meso-structure HDF5 file (issue 12, item 4)
# ---------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def prism_h5(prism, tmp_path_factory):
    """The prism written once (rank 0) to an HDF5 file that every rank then reads its part of."""
    from csl_fem.io.meso_h5 import write_meso_h5
    path = None
    if COMM.rank == 0:
        path = str(tmp_path_factory.mktemp("h5") / "prism.h5")
        write_meso_h5(prism[0], path)
    path = COMM.bcast(path, root=0)
    COMM.Barrier()
    return path


@pytest.mark.parametrize("energies", ["exact", "reduce"])
def test_run_from_h5_file_equals_serial_and_reads_only_its_part(prism, prism_h5, energies):
    """DistributedExplicitSolver on the file: the serial ExplicitSolver's history (every column with "exact"; U
    and the platen columns with "reduce"), U and S bit for bit; each rank read only its rows; the mpi block's
    per-rank values add up to the totals."""
    from csl_fem.io.meso_h5 import MesoH5
    meso, model = prism
    kw = dict(t_end=1.5e-4, damping=0.0, output_every=25)
    ser = ExplicitSolver(model, _scene(meso, "free"), **kw).run()
    h5 = MesoH5(prism_h5)
    d = DistributedExplicitSolver(h5, _scene(meso, "free"), energies=energies, partition="morton", **kw)
    read = dict(h5.rows_read)
    r = d.run()
    L = d.local
    Ug, Sg = d.gather(r.U), d.gather_state()
    hs, hd = ser.history, r.history
    ok = d.dt_crit == ser.dt_critical and r.dt == ser.dt and r.n_steps == ser.n_steps and list(hs) == list(hd)
    if energies == "exact":
        ok &= all(np.array_equal(hs[k], hd[k]) for k in hs)
    else:
        ok &= all(np.array_equal(hs[k], hd[k]) for k in ("step", "time", "top_disp", "top_force", "top_rot_b"))
        ok &= all(np.allclose(hd[k], hs[k], rtol=0, atol=1e-12 * max(np.abs(hs[k]).max(), 1e-300)) for k in hs
                  if k != "energy_error")
    if COMM.rank == 0:
        ok &= np.array_equal(Ug, ser.U) and np.array_equal(Sg, ser.S)
    # what this rank read: its owned nodes' cells and node → strut lists, its struts (and on rank 0 the
    # connectivity for the partitioner), the contact points / tetrahedra of its struts only
    whole = COMM.rank == 0 and energies == "exact"          # rank 0 reads the masses for the serial sums
    ok &= read["cell_inertia"] == L.n_owned + (model.n_nodes if whole else 0)
    ok &= read["node_strut_idx"] == len(L.ns_idx)
    ok &= read["contact_point"] == L.n_struts and read["tets"] == len(L.tet_ids)
    ok &= read["struts"] == L.n_struts + (model.n_struts if COMM.rank == 0 else 0)
    if COMM.size > 1:
        ok &= L.n_struts < model.n_struts and read["contact_point"] < model.n_struts
    rep = d.mpi_report()
    ok &= COMM.allreduce(read["contact_point"]) == model.n_struts + d.partition.edge_cut
    assert _all(ok)
    if COMM.rank == 0:
        p = d.partition
        assert rep["ranks"] == COMM.size and sum(rep["nodes_per_rank"]) == model.n_nodes
        assert sum(rep["struts_per_rank"]) == model.n_struts + rep["edge_cut"] == p.struts_per_part.sum()
        assert rep["imbalance"] == max(rep["struts_per_rank"]) / np.mean(rep["struts_per_rank"])
        assert len(rep["ghost_nodes_per_rank"]) == COMM.size and all(m > 0 for m in rep["max_rss_mb_per_rank"])
        assert (min(rep["ghost_nodes_per_rank"]) > 0) == (COMM.size > 1)
    h5.close()


def test_h5_file_refusals(prism_h5):
    with pytest.raises(ValueError, match="dt_estimate = 'power'"):
        DistributedExplicitSolver(prism_h5, [], t_end=1e-6, dt_estimate="power", partition="morton")
    with pytest.raises(ValueError, match="mass_scale"):
        DistributedExplicitSolver(prism_h5, [], t_end=1e-6, mass_scale=-1.0, partition="morton")
    with pytest.raises(ValueError, match="partition = 'metis' is invalid"):       # on every rank: nothing hangs
        DistributedExplicitSolver(prism_h5, [], t_end=1e-6, partition="metis")
    with pytest.raises(FileNotFoundError, match="does not exist"):
        DistributedExplicitSolver(prism_h5 + ".missing.h5", [], t_end=1e-6)
    with pytest.raises(ValueError, match="force providers .* need the LatticeModel"):
        DistributedExplicitSolver(prism_h5, [], t_end=1e-6, providers=[object()], partition="morton")


# ---------------------------------------------------------------------------------------------
# checkpoints per rank (issue 12, item 4)
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("energies,variant", [("exact", "locked"), ("reduce", "free")])
def test_checkpoint_resume_on_same_P_is_bit_identical(prism, tmp_path_factory, energies, variant):
    """Interrupted after 37 steps (checkpoint), resumed by a new solver on the partition of the checkpoint: the
    history, U and S equal the uninterrupted run bit for bit (with damping: V^{n−3/2} and rank 0's global
    velocities are restored; exact mode: the pending half-step products)."""
    from csl_fem.distributed.checkpoint import checkpoint_partition, rank_path
    meso, model = prism
    d = COMM.bcast(str(tmp_path_factory.mktemp("ck")) if COMM.rank == 0 else None, root=0)
    ck = os.path.join(d, "ck.h5")
    kw = dict(t_end=1.5e-4, damping=2e5 if variant == "locked" else 0.0, output_every=25, energies=energies)
    first = DistributedExplicitSolver(model, _scene(meso, variant), checkpoint_every=1000, checkpoint_path=ck, **kw)
    # the uninterrupted run on the same partition ("reduce" sums depend on it; ptscotch differs from call to call)
    full = DistributedExplicitSolver(model, _scene(meso, variant), partition=first.partition.part, **kw)
    rf = full.run()
    r1 = first.run(max_steps=37)
    ok = (not r1.completed) and os.path.exists(rank_path(ck, COMM.rank, COMM.size))
    part = checkpoint_partition(ck)
    ok &= np.array_equal(part, first.partition.part)
    second = DistributedExplicitSolver(model, _scene(meso, variant), checkpoint_path=ck, partition=part, **kw)
    r2 = second.run(resume_from=ck)
    ok &= r2.completed and list(r2.history) == list(rf.history)
    ok &= all(np.array_equal(rf.history[k], r2.history[k]) for k in rf.history)
    Uf, U2 = full.gather(rf.U), second.gather(r2.U)
    Sf, S2 = full.gather_state(), second.gather_state()
    if COMM.rank == 0:
        ok &= np.array_equal(Uf, U2) and np.array_equal(Sf, S2)
    assert _all(ok)
    assert rf.history["W_diss_N"][-1] + rf.history["W_diss_T"][-1] > 0        # damage developed before and after
    # another partition is refused (unless P = 1, where there is only one)
    if COMM.size > 1:
        other = np.roll(part, 1)
        third = DistributedExplicitSolver(model, _scene(meso, variant), partition=other, **kw)
        with pytest.raises(ValueError, match="another partition"):
            third.run(resume_from=ck)
        # another number of ranks is refused: each rank alone (COMM_SELF) tries to resume the P-rank checkpoint
        solo = DistributedExplicitSolver(model, _scene(meso, variant), comm=MPI.COMM_SELF, partition="morton", **kw)
        with pytest.raises(ValueError, match=f"written by {COMM.size} rank"):
            solo.run(resume_from=ck)
    COMM.Barrier()


def test_checkpoint_resume_with_fe_regions_is_bit_identical(fe_band, tmp_path_factory):
    """Both FE regions (forward tie with a platen follower, reverse tie) and damping: interrupted after 37 steps,
    resumed by a new solver with fresh providers — their state (the reverse tie's FE DOFs and velocities, the
    set-1 work) comes from the checkpoint — history, U and S equal the uninterrupted run bit for bit."""
    meso, model = fe_band[:2]
    d = COMM.bcast(str(tmp_path_factory.mktemp("ckfe")) if COMM.rank == 0 else None, root=0)
    ck = os.path.join(d, "ck.h5")
    kw = dict(t_end=1.2e-4, damping=1e4, output_every=20, energies="exact", partition="morton")
    bcs, pvs = _fe_scene(fe_band, "followers")
    rf = DistributedExplicitSolver(model, bcs, providers=pvs, **kw).run()
    bcs, pvs = _fe_scene(fe_band, "followers")
    r1 = DistributedExplicitSolver(model, bcs, providers=pvs, checkpoint_path=ck, **kw).run(max_steps=37)
    bcs, pvs = _fe_scene(fe_band, "followers")
    second = DistributedExplicitSolver(model, bcs, providers=pvs, checkpoint_path=ck, **kw)
    r2 = second.run(resume_from=ck)
    ok = (not r1.completed) and r2.completed and list(r2.history) == list(rf.history)
    ok &= all(_eq(rf.history[k], r2.history[k]) for k in rf.history)
    ok &= np.array_equal(r2.U, rf.U) and np.array_equal(r2.S, rf.S)      # morton: the same parts
    assert _all(ok)
    assert rf.history["lo_kinetic"][-1] != 0


def test_tension_command_from_h5_file(prism, prism_h5):
    """``python -m csl_fem.distributed.tension FILE.h5 --json …``: the platen force history is the serial
    ExplicitSolver's bit for bit; the JSON carries the mpi block (sums over the ranks = the totals)."""
    import json
    from csl_fem.distributed.tension import main
    meso, model = prism
    d = COMM.bcast(os.path.join(os.path.dirname(prism_h5), "tension_out") if COMM.rank == 0 else None, root=0)
    js = os.path.join(d, "summary.json")
    rc = main([prism_h5, "--strain", "4e-4", "--duration", "1e-4", "--t-end", "1.2e-4", "--output-every", "25",
               "--partition", "morton", "--out", d, "--json", js])
    ok = rc == 0
    bot, top = meso.nodes_on("z0"), meso.nodes_on("z1")
    L = float(model.x[top, 2].mean() - model.x[bot, 2].mean())
    ser = ExplicitSolver(model, [Platen.displacement(bot, 2, 0.0, name="bottom"),
                                 Platen.displacement(top, 2, PiecewiseLinear((0.0, 1e-4), (0.0, 4e-4 * L)),
                                                     name="top")],
                         t_end=1.2e-4, output_every=25).run()
    COMM.Barrier()
    if COMM.rank == 0:
        with open(js) as f:
            s = json.load(f)
        ok &= s["peak_force_N"] == float(ser.history["top_force"].max()) and s["n_steps"] == ser.n_steps
        m = s["mpi"]
        ok &= m["ranks"] == COMM.size and sum(m["nodes_per_rank"]) == model.n_nodes
        ok &= sum(m["struts_per_rank"]) == model.n_struts + m["edge_cut"]
        ok &= os.path.exists(os.path.join(d, "history.csv"))
    assert _all(ok)
