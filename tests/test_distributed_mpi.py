"""Collective tests of the distributed lattice (issue 12), run under ``mpirun -n P`` (P = 1 … 4, oversubscribed) by
``tests/test_distributed.py::test_under_mpirun``, and at P = 1 by a plain pytest run. Every assertion is taken after
the collective calls, on a value reduced over the ranks, so that a failure on one rank fails all and nothing hangs.
Units: N, mm, s, tonne.
"""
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
