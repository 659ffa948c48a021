"""The distributed lattice (issue 12): partition statistics, local parts, and the collective tests of
``tests/test_distributed_mpi.py`` under ``mpirun -n 1/2/3/4`` (oversubscribed). Units: N, mm, s, tonne.
"""
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from csl_fem.distributed.local import LocalForceEvaluator, local_part
from csl_fem.distributed.partition import partition_nodes, partition_stats
from csl_fem.geometry.mesostructure import GenerationOptions, generate
from csl_fem.geometry.shapes import Box
from csl_fem.geometry.sieve import MixDesign
from csl_fem.lattice.constitutive import S_KAP
from csl_fem.lattice.model import ForceEvaluator, build_model

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope="module")
def cube():
    meso = generate(Box((40.0, 40.0, 40.0)), MixDesign(sizes=(2.0, 2.8, 4.0, 5.6, 8.0, 10.0), fractions=None),
                    options=GenerationOptions(seed=5))
    return meso, build_model(meso)


@pytest.mark.parametrize("method", ["morton", "ptscotch"])
def test_partition_statistics_are_the_brute_force_counts(cube, method):
    meso, model = cube
    P = 4
    p = partition_nodes(model, P, method)
    part = p.part
    assert sorted(np.unique(part)) == list(range(P))
    s = model.struts
    assert p.edge_cut == int(np.sum(part[s[:, 0]] != part[s[:, 1]]))
    for r in range(P):
        mine = (part[s[:, 0]] == r) | (part[s[:, 1]] == r)
        assert p.struts_per_part[r] == mine.sum()
        # ghosts: non-owned ends of my struts and non-owned vertices of their tetrahedra
        need = set(s[mine].ravel())
        for k in np.flatnonzero(mine):
            for t in model.st_idx[model.st_ptr[k]:model.st_ptr[k + 1]]:
                need.update(model.tets[t])
        assert p.ghost_nodes_per_part[r] == sum(1 for i in need if part[i] != r)
    assert p.imbalance == pytest.approx(p.struts_per_part.max() / p.struts_per_part.mean())
    assert p.imbalance < 1.1                                  # balanced by strut count
    assert p.n_struts == model.n_struts
    if method == "morton":                                    # contiguous chunks of the Morton node order
        assert np.all(np.diff(part) >= 0)


def test_ptscotch_cuts_fewer_struts_than_morton(cube):
    meso, model = cube
    for P in (2, 4, 8):
        assert partition_nodes(model, P, "ptscotch").edge_cut < 0.8 * partition_nodes(model, P, "morton").edge_cut


@pytest.mark.parametrize("P", [1, 2, 3, 4])
def test_local_parts_give_the_serial_forces_bit_for_bit(cube, P):
    """All parts of one process, ghosts copied from the global field: the owned forces and the local states equal
    the serial ForceEvaluator's over a damaging loading sequence (the exchange itself: test_distributed_mpi)."""
    meso, model = cube
    rng = np.random.default_rng(3)
    U0 = np.zeros((model.n_nodes, 6))
    U0[:, :3] = 2e-4 * rng.standard_normal((model.n_nodes, 3))
    U0[:, 3:] = 5e-5 * rng.standard_normal((model.n_nodes, 3))
    fe = ForceEvaluator(model)
    S = model.new_state()
    F = [fe(k * U0, S).copy() for k in range(1, 5)]
    assert (S[:, S_KAP] > 0).mean() > 0.2
    part = partition_nodes(model, P, "ptscotch")
    seen = np.zeros(model.n_nodes, int)
    for r in range(P):
        L = local_part(model, part, r)
        seen[L.owned] += 1
        lf = LocalForceEvaluator(L)
        SL = L.new_state()
        for k in range(1, 5):
            assert np.array_equal(lf((k * U0)[L.nodes], SL), F[k - 1][L.owned])
        assert np.array_equal(SL, S[L.strut_ids])
        assert L.n_ghosts == part.ghost_nodes_per_part[r]
        assert np.all(np.diff(L.strut_ids) > 0)               # global strut order kept
        assert np.all(np.diff(L.ghost_owner) >= 0) and not np.any(L.ghost_owner == r)
    assert np.all(seen == 1)                                  # every node owned exactly once


def test_bad_partition_input(cube):
    meso, model = cube
    with pytest.raises(ValueError, match="n_parts"):
        partition_nodes(model, model.n_nodes + 1)
    with pytest.raises(ValueError, match="method"):
        partition_nodes(model, 2, method="metis")
    with pytest.raises(ValueError, match="rank"):
        local_part(model, partition_nodes(model, 2).part, 2)
    with pytest.raises(ValueError, match="part"):
        partition_stats(np.zeros(3, int), model.struts, model.n_nodes, 2)


#: the collective tests in two groups (one mpirun each, to keep each under a minute on the loaded 2-core machine)
MPI_GROUPS = {"solver": "not h5 and not checkpoint", "files": "h5 and not checkpoint", "checkpoints": "checkpoint"}


@pytest.mark.mpi
@pytest.mark.parametrize("P,threads,group", [(1, 1, "solver"), (2, 1, "solver"), (3, 1, "solver"), (4, 1, "solver"),
                                             (2, 2, "solver"), (1, 1, "files"), (2, 1, "files"), (3, 1, "files"),
                                             (1, 1, "checkpoints"), (2, 1, "checkpoints"), (3, 1, "checkpoints")])
def test_under_mpirun(P, threads, group):
    """tests/test_distributed_mpi.py under mpirun -n P. Group "solver": the ghost exchange gives the serial forces,
    the distributed explicit runs the serial history bit for bit, an instability on any rank stops all; (2, 2):
    hybrid, 2 ranks × 2 Numba threads each (the serial reference of this small lattice runs on 1 thread). Group
    "files": the run from a meso-structure HDF5 file read per rank (serial history bit for bit, each rank read
    only its rows, the mpi block's sums), the tension command; "checkpoints": checkpoints per rank resumed bit for
    bit, another partition and another P refused."""
    if shutil.which("mpirun") is None:
        pytest.skip("mpirun not available")
    env = dict(os.environ, NUMBA_NUM_THREADS=str(threads),
               OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    cmd = ["mpirun", "--allow-run-as-root", "--oversubscribe", "-n", str(P), sys.executable, "-m", "pytest", "-q",
           "-p", "no:cacheprovider", "-k", MPI_GROUPS[group], os.path.join("tests", "test_distributed_mpi.py")]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=900, env=env, cwd=ROOT)
    assert out.returncode == 0, f"{' '.join(cmd)} failed:\n{out.stdout[-4000:]}\n{out.stderr[-3000:]}"
    assert out.stdout.count(" passed") == P and "failed" not in out.stdout


def test_local_parts_hold_a_share_of_the_lattice(cube):
    """At P = 4 each rank's arrays are about a quarter of the whole part (P = 1), plus its ghosts and cut struts."""
    meso, model = cube
    full = local_part(model, np.zeros(model.n_nodes, dtype=np.int32), 0)
    assert full.n_ghosts == 0 and full.n_struts == model.n_struts and len(full.tet_ids) == len(model.tets)
    p = partition_nodes(model, 4, "ptscotch")
    parts = [local_part(model, p, r) for r in range(4)]
    assert sum(L.n_struts for L in parts) == model.n_struts + p.edge_cut
    for L in parts:
        assert L.bytes_held() < 0.4 * full.bytes_held(), (L.bytes_held(), full.bytes_held())


@pytest.mark.parametrize("n,P", [(0, 3), (10, 4), (135, 4), (1530, 2), (1531, 7)])
def test_row_blocks_cover_every_row_once_balanced(n, P):
    from csl_fem.distributed.providers import row_blocks
    c = row_blocks(n, P)
    assert c[0] == 0 and c[-1] == n and len(c) == P + 1 and np.all(np.diff(c) >= 0)
    assert np.all(c[1:-1] % 16 == 0)                                   # inner bounds on BLAS-group multiples
    if n >= 16 * P:
        assert np.diff(c).max() - np.diff(c).min() <= 16 + n % 16      # balanced to one group (+ the tail)
    with pytest.raises(ValueError, match="n_parts = 0"):
        row_blocks(n, 0)


def test_split_matvec_rows_are_the_full_products_bits():
    """A condensed provider whose per-step product keeps only rows lo:hi (the rest from ``gather``) gives the
    forces, E_FE, W_1 and records of the whole product bit for bit — each row is the same BLAS dot product in a
    row block (the assumption the distributed row split rests on, checked on a 1 500-row operator)."""
    from csl_fem.experiments import partial_prism as pp
    from csl_fem.fe.coupling import couple
    meso, model = pp.lattice_half(60.0, 40.0, 40.0, seed=1)
    spec = pp.fe_half_spec(60.0, 40.0, 40.0, 3.0e4, 0.19, lc=10.0, lc_interface=1.5)
    kw = dict(kinematic_history=[(0.0, 0.0), (1.0, 1e-3)], axis=0, name="fe", space="slave")
    full = couple(meso, spec, "interface_x1", **kw)
    n = full.matvec_rows
    assert n > 1000
    parts = [couple(meso, full.op, "interface_x1", **kw) for _ in range(3)]
    from csl_fem.distributed.providers import row_blocks
    c = row_blocks(n, 3)
    blocks = {}

    def gather(k):
        def g(mine, out):          # the other parts' rows were computed first (below), as an Allgatherv would
            blocks[k] = mine.copy()
            for j in blocks:
                out[c[j]:c[j + 1]] = blocks[j]
        return g
    for k, pv in enumerate(parts):
        pv.split_matvec(c[k], c[k + 1], gather(k))
    rng = np.random.default_rng(3)
    for step, t in enumerate((0.0, 0.1, 0.2)):
        U = rng.standard_normal((model.n_nodes, 6)) * 1e-3
        Ff = full.forces(U, t).copy()
        for k in (1, 2):                       # their blocks first, then part 0 assembles the whole product
            parts[k].forces(U, t)
        F0 = parts[0].forces(U, t)
        assert np.array_equal(F0, Ff)
        assert parts[0].energy() == full.energy() and parts[0].external_work() == full.external_work()
        assert parts[0].record() == full.record()
    with pytest.raises(ValueError, match="split_matvec rows 5:2"):
        couple(meso, full.op, "interface_x1", **kw).split_matvec(5, 2, gather(0))


def test_checkpoint_record_reals_compare_to_round_off_only():
    """A resumed run's Δt, damping and t_end may differ from the checkpoint's in the last bits (a scene with FE
    regions derives them from an FE condensation over the ranks, not reproducible bit for bit): accepted to 1e-9
    relative, refused beyond; integers, names and lists compare exactly."""
    from csl_fem.distributed.checkpoint import REL_TOL, same_value
    assert same_value(818.462074363413, 818.4620743634656)           # the two runs of a user's 3PB scene, -n 2
    assert same_value(0.06294991684122409, 0.06294991684122003)
    assert not same_value(818.46, 818.46 * (1 + 10 * REL_TOL))
    assert same_value(0.0, 0.0) and not same_value(0.0, 1e-300)
    assert not same_value(400, 401) and same_value("exact", "exact") and not same_value(["a"], ["b"])
    assert not same_value(True, 1.0 + 1e-12)
