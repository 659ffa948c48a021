"""Distributed explicit central-difference run of a lattice scene, with or without condensed FE regions (paper Section
5, eqs. 14–27), over MPI ranks.

Units: N, mm, s, tonne (energies N·mm).

Each rank owns the nodes of a partition (``partition.py``), holds the struts/tetrahedra touching them
(``local.py``) and integrates its owned nodes with the serial kernels of ``csl_fem/solver/integrator.py``; per step:

1. ghost exchange of U (``exchange.py``), forces on the owned nodes (bit-identical to the serial ones);
2. free update (eq. 14), Fixed/Prescribed DOFs and reactions (eq. 15) on the owned DOFs — per node/DOF, so the
   serial values;
3. rigid platens (eqs. 15–17): each rank forms c_J = F − F_ext − M a V/b on its owned platen nodes, one
   ``Allgatherv`` per step gives every rank the platen's whole c_J in the serial node order, and every rank then
   solves the platen's 3×3 system and forms its resultant force and moments with the serial expressions on the
   same arrays — the same bits as serial on every rank (a sum ``Allreduce`` of partial resultants would be
   O(1) bytes but would add the nodes in another order: round-off);
4. U += Δt V.

U, V, the constitutive state and the platen histories (displacement, force, moments, rotations) are therefore the
serial ones bit for bit for every P. The energies and reactions are sums over all nodes/struts/DOFs:

* ``energies="exact"`` (verification mode): rank 0 receives, per step, the products R·ΔU of the constrained DOFs
  (and F_ext·ΔU of loaded ones, and with damping the velocities V^{n+1/2}), and at output steps the velocities,
  reactions and strut energy densities; it forms every sum with the serial expressions in the serial order, so the
  **whole history is bit-identical** to :class:`~csl_fem.solver.explicit.ExplicitSolver`'s. Rank 0 then holds O(n)
  arrays at output steps (and per step with damping): not for large runs.
* ``energies="reduce"`` (production): each rank sums its own DOFs/struts/nodes, one ``Allreduce`` at each output
  step. Columns step, time, ``<platen>_disp/_force/_moment_b/_moment_c/_rot_b/_rot_c`` stay bit-identical; W_ext,
  E_kin, W_int(_N, _T), W_diss_N/T, W_elastic, W_damp, energy_error, ``<bc>_reaction_<d>``,
  ``<platen>_lateral_force_<d>`` and ``<platen>_friction_work`` agree to round-off only (floating-point addition is
  not associative: the per-rank partial sums add the same terms in another order; the serial W_ext itself is a
  running sum over steps of sums over DOFs, the distributed one a sum over ranks of per-rank running sums).

Stability: the critical step is global (Gershgorin bound per owned node, ``Allreduce`` MAX — equal to the serial
bound bit for bit); the instability test of the serial solver runs on rank 0 at each output step on the reduced
quantities and a NaN on any rank, and its verdict (with the message, naming the ranks with non-finite velocities)
is broadcast, so every rank raises the same :class:`~csl_fem.solver.explicit.InstabilityError`. Rank 0 prints
(progress bar) and writes history.csv/.npz.

Checkpoints: one HDF5 file per rank (``checkpoint_every``/``checkpoint_path``, ``run(resume_from=…)``; same P,
bit-identical; csl_fem.distributed.checkpoint; the providers' states are in every rank's file).

Force providers (condensed FE regions, eqs. 18–27; ``providers.py``): replicated — every rank evaluates each
provider with the serial code on the gathered rows of the lattice nodes it couples (one ``Allgatherv`` of U per
step; one of V, V^{n+1/2}, F, F_ext after the free update for a provider with DOFs of its own, the reverse tie)
and adds its forces to / takes its velocities for its owned DOFs: the serial values bit for bit, so with
``energies="exact"`` the whole history, FE columns included, is the serial one. Monitors (callables of the global
U) are evaluated on rank 0 on U gathered at the output steps. Strut fields (``field_every``, ``fields.py``): one
VTU piece per rank (its owned struts) and a ``.pvtu`` per output, ``struts.pvd`` (rank 0).
"""
from __future__ import annotations

import os
import time
from dataclasses import dataclass, field

import numba
import numpy as np

from ..lattice.constitutive import state_fields
from ..solver import integrator as integ
from ..threads import one_blas_thread
from ..solver.explicit import (InstabilityError, Result, damping_work, energy_row, instability_message, plan_steps,
                               platen_columns, platen_solve, replay_stop_when, setup_bcs, work_weight)
from .forces import DistributedForceEvaluator, gather_owned
from .local import CHUNK
from .providers import ProviderBridge
from .sources import H5Source, ModelSource

__all__ = ["DistributedExplicitSolver", "ENERGY_MODES", "FE_MATVEC_MODES", "peak_rss_mb"]

ENERGY_MODES = ("exact", "reduce")
#: how a condensed provider's per-step dense product is shared: row blocks over the ranks, or whole on every rank
FE_MATVEC_MODES = ("split", "replicated")


@numba.njit(cache=True, nogil=True)
def _seq_sum(p):
    """Σ p_k left to right (the order of ``integrator.dot_at``'s accumulation)."""
    s = 0.0
    for k in range(p.shape[0]):
        s += p[k]
    return s


@dataclass
class _PlatenRun:
    """A platen on this rank: its serial :class:`~csl_fem.solver.explicit.PlatenState` (replicated, face-sized
    arrays; advanced identically on every rank) and this rank's owned share."""
    state: object                # PlatenState (global node ids in the serial order, φ_J, m_J, δ, θ, F, M)
    pos: np.ndarray              # positions in ``state.nodes`` of the owned ones
    lnodes: np.ndarray           # their local indices
    fric: bool
    fric_lidx: np.ndarray        # local flat indices of the owned lateral DOFs (friction)
    fric_gflat: np.ndarray       # their global flat indices
    fric_gorder: np.ndarray      # global flat indices of all lateral DOFs, serial order

    @property
    def platen(self):
        return self.state.platen

    @property
    def nodes(self):
        return self.state.nodes


def peak_rss_mb():
    """Peak resident set size of this process so far (MB): VmHWM of /proc/self/status on Linux (reset at exec),
    else getrusage's ru_maxrss (which on Linux keeps a forking parent's RSS across exec)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    import resource
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _perm(gathered_ids, order):
    """Permutation p such that concatenate(gathered values)[p] is in the order of ``order`` (global ids)."""
    cat = np.concatenate(gathered_ids) if gathered_ids else np.zeros(0, dtype=np.int64)
    srt = np.argsort(cat, kind="stable")
    k = np.searchsorted(cat[srt], order)
    return srt[k]


class DistributedExplicitSolver:
    """:class:`~csl_fem.solver.explicit.ExplicitSolver` for a lattice scene split over the ranks of ``comm``.

    Parameters as ExplicitSolver's (N, mm, s, tonne): model, bcs (Fixed, Prescribed, Load, Platen — node sets may
    span ranks), t_end, dt, dt_factor, damping, output_every, initial_velocity (global (n, 6)), dt_estimate,
    out_dir (history.csv/.npz, written by rank 0), blowup_tol, allow_supercritical, progress (rank 0); and

    model : a :class:`~csl_fem.lattice.model.LatticeModel` held by every rank (each cuts its part from it), or
        the path of a meso-structure HDF5 file (``csl-fem generate … --out FILE.h5``, :mod:`csl_fem.io.meso_h5`)
        or an open :class:`~csl_fem.io.meso_h5.MesoH5`: each rank then reads its part only, and no rank ever
        holds the whole lattice (rank 0 reads the strut connectivity, 8 B per strut, to partition; with
        ``energies="exact"`` also the masses and strut volumes). ``material`` (default: paper Section 6),
        ``mass_scale``, ``use_confinement``: as in ``build_model``, for a file only. The boundary conditions'
        node sets are global ids (e.g. ``MesoH5.nodes_on(face)``); dt_estimate="power" needs a model.
    comm : mpi4py communicator (default COMM_WORLD).
    checkpoint_every, checkpoint_path : one HDF5 checkpoint file per rank every so many steps
        (csl_fem.distributed.checkpoint); ``run(resume_from=checkpoint_path)`` on the same number of ranks and
        partition continues to the uninterrupted result bit for bit.
    partition : "ptscotch" (default), "morton", a Partition or an (n,) owner array (``partition.py``).
    exchange : "neighbor" or "p2p" (``exchange.py``).
    energies : "exact" (the serial history bit for bit; rank 0 gathers O(n) data) or "reduce" (one Allreduce per
        output step; energies and reactions to round-off) — module docstring.
    providers : ForceProvider objects (condensed FE regions, :mod:`csl_fem.fe.providers`), built identically on
        every rank; they need a LatticeModel (not a file). Run replicated (``providers.py``): the serial values.
    run_params : the caller's complete parameter set (JSON-able mapping), stored in every checkpoint: a resume with
        any differing entry is refused listing them (as ExplicitSolver's ``run_params``).
    fe_matvec : "split" (default: each rank computes a block of rows of every condensed provider's per-step product
        P = A [h; x], one Allgatherv of P per provider and step) or "replicated" (the whole product on every rank) —
        ``providers.py``; both give the serial forces.
    monitors : dict name → callable(U global (n, 6)) → float, evaluated on rank 0 at every history record (U
        gathered there: O(n) per output step).
    stop_when : optional callable(row) → str or None, as ExplicitSolver's: evaluated on rank 0 at every history
        record (the serial row), its verdict broadcast; a non-empty string ends the run after that record on every
        rank (``Result.stopped_by``).
    field_every : steps between strut-field outputs (needs out_dir, on a file system every rank sees): one VTU
        piece per rank + ``fields/struts_#####.pvtu`` + ``struts.pvd`` (``fields.py``).
    monitor_state : if True, the global constitutive state (ns, NS) is gathered on rank 0 at every history record,
        before the monitors run, into ``self.S_global`` (None elsewhere; O(n_struts) per record) — for monitors
        that read the strut state (the scene's lattice–FE interface guard, csl_fem/scene/run.py).

    The boundary conditions are validated, Δt is chosen and the platens are set up by the serial solver's own
    functions (``setup_bcs``, ``plan_steps``, ``platen_solve`` of csl_fem.solver.explicit), from the rows of the
    platens' nodes only.
    """

    @one_blas_thread
    def __init__(self, model, bcs, t_end, dt=None, dt_factor=0.9, damping=0.0, output_every=100, field_every=None,
                 initial_velocity=None, providers=(), monitors=None, dt_estimate="bound", out_dir=None,
                 checkpoint_every=None, checkpoint_path=None, blowup_tol=0.5, allow_supercritical=False,
                 progress=False, comm=None, partition="ptscotch", exchange="neighbor", energies="exact",
                 material=None, mass_scale=1.0, use_confinement=True, stop_when=None, monitor_state=False,
                 fe_matvec="split", run_params=None):
        if fe_matvec not in FE_MATVEC_MODES:
            raise ValueError(f"fe_matvec = {fe_matvec!r} is invalid: use one of {FE_MATVEC_MODES}")
        self.fe_matvec = fe_matvec
        if field_every is not None and (int(field_every) < 1 or not out_dir):
            raise ValueError(f"field_every = {field_every!r} is invalid: strut fields need out_dir and an interval "
                             "≥ 1 step")
        self.field_every = int(field_every) if field_every else None
        self.field_dir = out_dir                  # every rank writes its piece there (a shared file system)
        self.providers = list(providers)
        self.monitors = dict(monitors or {})
        if stop_when is not None and not callable(stop_when):
            raise ValueError(f"stop_when = {stop_when!r} is invalid: a callable(row) → str or None")
        self.stop_when = stop_when
        self.resumed_step = None       # the checkpoint step a run(resume_from=…) started after
        import json
        from ..io.atomic import json_default
        #: the caller's parameter set, bound to the checkpoints (a resume with any difference is refused, listed)
        self.run_params = json.loads(json.dumps(dict(run_params or {}), default=json_default))
        self.monitor_state = bool(monitor_state)
        self.S_global = None                      # rank 0, with monitor_state: the global state at the last record
        for nm, fn in self.monitors.items():
            if not callable(fn):
                raise ValueError(f"monitors[{nm!r}] = {fn!r} is invalid: a monitor is a callable U (n, 6) → float")
        if checkpoint_every is not None and (int(checkpoint_every) < 1 or not checkpoint_path):
            raise ValueError(f"checkpoint_every = {checkpoint_every!r} needs checkpoint_path and must be ≥ 1 step")
        self.checkpoint_every = int(checkpoint_every) if checkpoint_every else None
        self.checkpoint_path = checkpoint_path
        if energies not in ENERGY_MODES:
            raise ValueError(f"energies = {energies!r} is invalid: use one of {ENERGY_MODES}")
        if dt_estimate not in ("bound", "power"):
            raise ValueError(f"dt_estimate = {dt_estimate!r} is invalid: use 'bound' or 'power'")
        from mpi4py import MPI
        if comm is None:
            comm = MPI.COMM_WORLD
        self.MPI = MPI
        self.comm = comm
        self.root = comm.rank == 0
        self.exact = energies == "exact"
        self.energies = energies
        from ..io.meso_h5 import MesoH5
        if isinstance(model, (str, os.PathLike, MesoH5)):
            src = H5Source(model, comm, material, mass_scale, use_confinement)
        else:
            if material is not None or mass_scale != 1.0 or not use_confinement:
                raise ValueError("material / mass_scale / use_confinement apply to a meso-structure file; a "
                                 "LatticeModel has them built in (build_model)")
            src = ModelSource(model)
        self.source = src
        if self.providers and not isinstance(src, ModelSource):
            raise ValueError(f"providers = {self.providers!r}: force providers (FE regions) need the LatticeModel "
                             "held by every rank (they attach to it); with a meso-structure file run lattice-only "
                             "scenes")
        prov_rows = None
        for pv in self.providers:                 # as ExplicitSolver: attach, then the |K| row sums
            if hasattr(pv, "attach"):
                pv.attach(src.model)
        for pv in self.providers:
            r = pv.stiffness_rows()
            prov_rows = r if prov_rows is None else prov_rows + r
        n = src.n_nodes
        # ---- partition and this rank's part (the only lattice arrays held during the run)
        self.partition = src.partition(comm, partition)
        L = self.local = src.local(self.partition.part, comm.rank)
        self.dfe = DistributedForceEvaluator.from_local(L, self.partition, comm, exchange=exchange)
        # ---- global critical step from the owned nodes (Gershgorin, as LatticeModel.omega_max_bound; equal to the
        # serial bound bit for bit — tested); with dt_estimate="power" the serial (replicated) power iteration.
        k_rows = src.stiffness_rows(L)
        if prov_rows is not None:                 # serial: k_rows + extra_rows, element by element (same bits)
            k_rows = k_rows + prov_rows[L.nodes]
        self.dt_crit_distributed = self._critical_step(k_rows)
        self.dt_crit = self.dt_crit_distributed if dt_estimate == "bound" else src.power_dt_crit(prov_rows)
        self.dt, self.n_steps = plan_steps(self.dt_crit, t_end, dt, dt_factor, damping, output_every,
                                           allow_supercritical)
        self.t_end, self.C = float(t_end), float(damping)
        self.dt_estimate = dt_estimate
        self.output_every, self.blowup_tol, self.progress = int(output_every), blowup_tol, progress
        self.out_dir = out_dir if self.root else None
        # ---- boundary conditions: validated and set up as the serial solver does (csl_fem.solver.explicit.setup_bcs;
        # only the rows of the platens' nodes are read), then restricted to the owned DOFs
        bc = setup_bcs(list(bcs), n, src.node_rows, src.axis_mean)
        # ---- node arrays (owned rows; U also has the ghost rows)
        self.U = np.zeros((L.n_local, 6))
        if initial_velocity is None:
            self.V = np.zeros((L.n_owned, 6))
        else:
            V0 = np.asarray(initial_velocity, dtype=float)
            if V0.shape != (n, 6):
                raise ValueError(f"initial_velocity has shape {V0.shape}, expected ({n}, 6)")
            self.V = np.ascontiguousarray(V0[L.owned])
        self.S = L.new_state()
        # ---- boundary conditions on the owned DOFs
        cons = bc.constrained[L.owned]                              # (no, 6) in global (node, dof) order
        self.con_lidx = np.flatnonzero(cons)
        self.con_gflat = (L.owned[:, None] * 6 + np.arange(6)[None, :]).ravel()[self.con_lidx]
        cn, cd = np.divmod(self.con_lidx, 6)
        rd = np.clip(cd - 3, 0, 2)
        self.Mdof_con = np.ascontiguousarray(np.where(cd < 3, L.mass[cn], L.inertia[cn, rd, rd]))
        fx = [integ.dofs_flat(L.local_of(b.nodes)[0], b.dofs) for b in bc.fixed]
        self.fixed_lidx = np.concatenate(fx) if fx else np.zeros(0, dtype=np.int64)
        self.prescribed = [(b, integ.dofs_flat(L.local_of(b.nodes)[0], b.dofs)) for b in bc.prescribed]
        self.loads = []
        for ld in bc.loads:
            k, pos = L.local_of(ld.nodes)
            self.loads.append((ld, k, np.ascontiguousarray(ld.weights[pos])))
        ld_g = (np.unique(np.concatenate([integ.dofs_flat(ld.nodes, (ld.dof,)) for ld in bc.loads]))
                if bc.loads else np.zeros(0, dtype=np.int64))
        lk, lpos = L.local_of(ld_g // 6)
        self.load_lidx = lk * 6 + ld_g[lpos] % 6
        self.load_gflat = ld_g[lpos]
        self.platens = []
        for ps in bc.platens:
            k, pos = L.local_of(ps.nodes)
            fric = ps.fric_idx is not None
            lat = [d for d in range(3) if d != ps.platen.axis]
            self.platens.append(_PlatenRun(
                state=ps, pos=pos, lnodes=k, fric=fric,
                fric_lidx=integ.dofs_flat(k, lat) if fric else np.zeros(0, np.int64),
                fric_gflat=integ.dofs_flat(ps.nodes[pos], lat) if fric else np.zeros(0, np.int64),
                fric_gorder=ps.fric_idx if fric else np.zeros(0, np.int64)))
        self._setup_platen_gather()
        # reaction columns: (name, global node set, dof) of every Fixed/Prescribed set, in the serial order
        self.reaction_cols = [(b.name, b.nodes, d) for b in bc.fixed + bc.prescribed for d in b.dofs]
        self._reaction_local = [(L.local_of(nodes), d) for _, nodes, d in self.reaction_cols]
        self._own_struts = np.flatnonzero(L.strut_owned)
        self.bridge = (ProviderBridge(comm, L, self.providers, n, bc.constrained, split=fe_matvec == "split")
                       if self.providers else None)
        del bc
        # ---- rank 0's global data for the exact sums
        if self.exact:
            self._setup_exact(initial_velocity)
        self.E0_local = integ.kinetic(self.V, self.V, L.mass, L.inertia)
        self._dt_crit_kind = ("Gershgorin bound, conservative: the true limit is larger" if dt_estimate == "bound"
                              else "power-iteration estimate with a 5 % margin")
        self.timing = {"setup_rss_mb": peak_rss_mb()}

    # ------------------------------------------------------------------------------------------
    def _critical_step(self, k):
        """Δt_crit = 2/ω_max with the Gershgorin bound of each owned node (``k``: the local (nl, 6) row sums), max
        over the ranks (bit-identical to the serial bound: each owned node's row sums add the same struts in the same
        order)."""
        L = self.local
        k = k[:L.n_owned]
        w_t = k[:, :3].max(axis=1) / L.mass
        w_r = np.einsum("nij,nj->ni", np.abs(L.inertia_inv), k[:, 3:]).max(axis=1)
        w2 = float(np.maximum(w_t, w_r).max())
        w2 = self.comm.allreduce(w2, op=self.MPI.MAX)
        return 2.0 / float(np.sqrt(w2))

    def _setup_platen_gather(self):
        """Allgatherv layout of the platens' c_J: this rank sends its owned share of every platen (concatenated);
        ``_cj_perm[i]`` puts the received values of platen i into the serial node order."""
        comm = self.comm
        mine = [ps.nodes[ps.pos] for ps in self.platens]
        allp = comm.allgather(mine)                                   # [rank][platen] global ids
        counts = np.array([sum(len(a) for a in r) for r in allp], dtype=np.int64)
        self._cj_counts = counts
        self._cj_displs = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
        self._cj_send = np.zeros(int(counts[comm.rank]))
        self._cj_recv = np.zeros(int(counts.sum()))
        self._cj_full = []
        self._cj_perm = []
        for i, ps in enumerate(self.platens):
            srcpos = []
            for r in range(comm.size):
                o = int(self._cj_displs[r]) + sum(len(allp[r][j]) for j in range(i))
                srcpos.append((allp[r][i], o + np.arange(len(allp[r][i]))))
            ids = np.concatenate([a for a, _ in srcpos])
            rp = np.concatenate([b for _, b in srcpos])
            order = np.argsort(ids, kind="stable")
            k = np.searchsorted(ids[order], ps.nodes)
            if not np.array_equal(ids[order][k], ps.nodes):           # pragma: no cover - construction invariant
                raise RuntimeError(f"platen '{ps.platen.name}': its nodes are not all owned by some rank")
            self._cj_perm.append(rp[order[k]])
            self._cj_full.append(np.zeros(len(ps.nodes)))

    def _setup_exact(self, V0):
        comm = self.comm
        L = self.local
        g_con = comm.gather(self.con_gflat, root=0)
        g_load = comm.gather(self.load_gflat, root=0)
        g_fric = [comm.gather(ps.fric_gflat, root=0) for ps in self.platens]
        g_struts = comm.gather(L.strut_ids[L.strut_owned], root=0)
        self._owned_ids = comm.gather(L.owned, root=0)
        if not self.root:
            return
        n, ns = self.source.n_nodes, self.source.n_struts
        con_order = np.flatnonzero(np.isin(np.arange(6 * n), np.concatenate(g_con)))
        self._p_con = _perm(g_con, con_order)
        self._p_load = _perm(g_load, np.sort(np.concatenate(g_load)))
        self._p_fric = [_perm(gf, ps.fric_gorder) for gf, ps in zip(g_fric, self.platens)]
        cat = np.concatenate(g_struts)
        if not np.array_equal(np.sort(cat), np.arange(ns)):  # pragma: no cover - construction invariant
            raise RuntimeError("every strut must be owned by exactly one rank")
        self._strut_gather = cat
        self._g_mass, self._g_inertia, self._g_volume = self.source.exact_globals()
        # rank 0's copy of V^{n−1/2} (damping, exact)
        self._g_V = np.zeros((n, 6)) if V0 is None else np.array(V0, dtype=float, copy=True)
        self._g_Vold = self._g_V.copy()

    # ------------------------------------------------------------------------------------------
    def gather(self, A):
        """Global array on rank 0 (None elsewhere) from the owned rows ``A`` (n_owned, …) of every rank."""
        return gather_owned(self.comm, self.local, np.ascontiguousarray(A[:self.local.n_owned]))

    def gather_state(self):
        """Global constitutive state (ns, NS) on rank 0 (None elsewhere), from the struts each rank owns."""
        L = self.local
        own = L.strut_owned
        parts = self.comm.gather((L.strut_ids[own], self.S[own]), root=0)
        if not self.root:
            return None
        out = np.zeros((L.n_global_struts, self.S.shape[1]))
        for ids, a in parts:
            out[ids] = a
        return out

    def _external(self, t, out):
        out[:] = 0.0
        for ld, k, w in self.loads:
            out[k, ld.dof] += w * float(ld.history(t))
        return out

    def _platen_cj(self, F, Fext, a, b):
        """This rank's c_J = F − F_ext − M a V/b of every platen's owned nodes → Allgatherv → the full c_J of each
        platen in its serial node order (``self._cj_full``)."""
        o = 0
        for ps in self.platens:
            J = ps.lnodes
            ax = ps.platen.axis
            m = ps.state.mass[ps.pos]
            c = F[J, ax] - Fext[J, ax] - m * a * self.V[J, ax] / b
            self._cj_send[o:o + len(J)] = c
            o += len(J)
        t0 = time.perf_counter()
        if self.comm.size > 1:
            self.comm.Allgatherv(self._cj_send, [self._cj_recv, (self._cj_counts, self._cj_displs),
                                                 self.MPI.DOUBLE])
        else:
            self._cj_recv[:] = self._cj_send
        self.timing["platen_allgather_s"] = self.timing.get("platen_allgather_s", 0.0) + time.perf_counter() - t0
        for i in range(len(self.platens)):
            np.take(self._cj_recv, self._cj_perm[i], out=self._cj_full[i])

    def _platen_step(self, ps, cJ, t, a, b, Vn):
        """Eqs. (15)–(17) on the platen's whole (replicated) c_J: the serial ``platen_solve``; this rank sets the
        velocities of its own platen nodes."""
        vJ, _ = platen_solve(ps.state, cJ, t, self.dt, b)
        Vn[ps.lnodes, ps.platen.axis] = vJ[ps.pos]

    # ------------------------------------------------------------------------------------------
    def _products(self, R, Fext, dU):
        """(R·ΔU on the owned constrained DOFs, F_ext·ΔU on the owned loaded DOFs, R·ΔU on each friction platen's
        owned lateral DOFs) — the terms of the serial ``dot_at`` sums."""
        Rf, Df, Ef = R.ravel(), dU.ravel(), Fext.ravel()
        return (Rf[self.con_lidx] * Df[self.con_lidx], Ef[self.load_lidx] * Df[self.load_lidx],
                [Rf[ps.fric_lidx] * Df[ps.fric_lidx] for ps in self.platens])

    def _root_sums(self, gathered):
        """Rank 0: the serial sums (con, load, friction per platen) of gathered per-rank products."""
        con = _seq_sum(np.concatenate([g[0] for g in gathered])[self._p_con])
        load = _seq_sum(np.concatenate([g[1] for g in gathered])[self._p_load])
        fr = [_seq_sum(np.concatenate([g[2][i] for g in gathered])[self._p_fric[i]]) for i in range(len(self.platens))]
        return con, load, fr

    def _owned_energy_densities(self):
        """(n_owned_struts, 4) W_N, W_T, D_N, D_T densities (MPa) of the struts this rank owns, in their order —
        state_fields in chunks of CHUNK struts (elementwise: the same bits; bounded temporaries)."""
        L, own = self.local, self._own_struts
        out = np.empty((len(own), 4))
        for i0 in range(0, len(own), CHUNK):
            k = own[i0:i0 + CHUNK]
            f = state_fields(self.S[k], L.P[k], L.g)
            out[i0:i0 + len(k)] = np.stack([f["WN"], f["WT"], f["DN"], f["DT"]], axis=1)
        return out

    def _owned_energies(self):
        """This rank's Σ A_p ℓ × (W_N, W_T, D_N, D_T) over its owned struts (N·mm), summed chunk by chunk
        ("reduce" mode: round-off differs from one sum, as the per-rank partial sums do anyway)."""
        L, own = self.local, self._own_struts
        tot = [0.0, 0.0, 0.0, 0.0]
        for i0 in range(0, len(own), CHUNK):
            k = own[i0:i0 + CHUNK]
            f = state_fields(self.S[k], L.P[k], L.g)
            vol = L.volume[k]
            for j, name in enumerate(("WN", "WT", "DN", "DT")):
                tot[j] += integ.dot(vol, np.ascontiguousarray(f[name]))
        return tot

    def _record(self, step, t, Vn, R, W, e_scale, E0, E_extra=0.0, W_prov=0.0):
        """The history row (rank 0; None elsewhere), the stop message (all ranks; None to continue) and e_scale.
        ``E_extra``, ``W_prov``: the providers' energy and own external work (replicated, N·mm)."""
        comm = self.comm
        Ug = self.gather(self.U) if self.monitors else None      # the monitors read the global U^n (rank 0)
        if self.monitor_state:                                     # … and, if asked, the global state S^n
            self.S_global = self.gather_state()
        L = self.local
        mass, J = L.mass, L.inertia
        Vb = self.V if step == 0 else Vn
        n_bad = int(not np.all(np.isfinite(Vn)))
        bad_ranks = comm.gather(n_bad, root=0)
        if self.exact:
            Vg = self.gather(self.V)
            Vng = self.gather(Vb)
            Rg = self.gather(R)
            ff = comm.gather(self._owned_energy_densities(), root=0)
            if self.root:
                fa = np.zeros((len(self._strut_gather), 4))
                fa[self._strut_gather] = np.concatenate(ff)
                vol = self._g_volume
                W_N, W_T, D_N, D_T = (integ.dot(vol, np.ascontiguousarray(fa[:, i])) for i in range(4))
                Ek = integ.kinetic(Vg, Vng, self._g_mass, self._g_inertia)
                Ek_bar = Ek if step == 0 else integ.mean_kinetic(Vg, Vng, self._g_mass, self._g_inertia)
                reac = [float(Rg[nodes, d].sum()) for _, nodes, d in self.reaction_cols]
                lat = [[float(Rg[ps.nodes, d].sum()) for d in range(3) if d != ps.platen.axis] if ps.fric else []
                       for ps in self.platens]
                W_ext, W_damp, fric_w = W["W_ext"], W["W_damp"], W["fric"]
        else:
            vals = [W["W_ext"], W["W_damp"], *W["fric"], *self._owned_energies(), integ.kinetic(self.V, Vb, mass, J),
                    integ.kinetic(self.V, self.V, mass, J) if step == 0 else integ.mean_kinetic(self.V, Vn, mass, J)]
            for (k, _), d in self._reaction_local:
                vals.append(float(R[k, d].sum()))
            for ps in self.platens:
                if ps.fric:
                    vals += [float(R[ps.lnodes, d].sum()) for d in range(3) if d != ps.platen.axis]
            tot = np.zeros(len(vals))
            comm.Reduce(np.array(vals, dtype=float), tot, op=self.MPI.SUM, root=0)
            if self.root:
                npl = len(self.platens)
                W_ext, W_damp = float(tot[0]), float(tot[1])
                fric_w = [float(x) for x in tot[2:2 + npl]]
                W_N, W_T, D_N, D_T, Ek, Ek_bar = (float(x) for x in tot[2 + npl:8 + npl])
                nr = len(self.reaction_cols)
                reac = [float(x) for x in tot[8 + npl:8 + npl + nr]]
                rest = list(tot[8 + npl + nr:])
                lat = []
                for ps in self.platens:
                    lat.append([float(rest.pop(0)), float(rest.pop(0))] if ps.fric else [])
        msg = row = None
        if self.root:
            row, e_scale, W_in, W_int, err = energy_row(step, t, E0, W_ext, W_prov, W_N, W_T, D_N, D_T, Ek, E_extra,
                                                        W_damp, e_scale)
            for i, ps in enumerate(self.platens):
                nm = ps.platen.name
                platen_columns(row, ps.state)
                if ps.fric:
                    for d, v in zip([d for d in range(3) if d != ps.platen.axis], lat[i]):
                        row[f"{nm}_lateral_force_{d}"] = v
                    row[f"{nm}_friction_work"] = fric_w[i]
            for pv in self.providers:
                row.update(pv.record())
            for nm, fn in self.monitors.items():
                row[nm] = float(fn(Ug))
            for (name, _, d), v in zip(self.reaction_cols, reac):
                row[f"{name}_reaction_{d}"] = v
            bad = [r for r, b in enumerate(bad_ranks) if b]
            msg = instability_message(
                step, t, err, E0, W_in, W_int, D_N, D_T, Ek_bar, self.blowup_tol, self.dt, self.dt_crit,
                self._dt_crit_kind, os.path.join(self.out_dir, "history.csv") if self.out_dir else "in memory",
                ", NaN in the velocities on rank(s) " + str(bad) if bad else None)
            if msg is not None:
                msg += f" (distributed run, {comm.size} ranks)"
        msg = comm.bcast(msg, root=0)
        return row, msg, e_scale

    # ------------------------------------------------------------------------------------------
    @one_blas_thread
    def run(self, resume_from=None, max_steps=None) -> Result:
        """Integrate to t_end; every rank returns a Result whose history (rank 0's, broadcast) is the serial one
        (see the module docstring for which columns are bit-identical with ``energies="reduce"``) and whose U, V, S
        are this rank's owned rows / local struts (``gather``/``gather_state`` assemble them on rank 0).

        resume_from : a checkpoint set of this solver (``checkpoint_path``; one file per rank,
            csl_fem.distributed.checkpoint) written on the same number of ranks with the same partition: the run
            continues from it to the result of an uninterrupted run, bit for bit. Another P is refused.
        max_steps : stop after this many steps of this call (a checkpoint is written if ``checkpoint_path`` is set);
            ``Result.completed`` is False then."""
        from . import checkpoint as dck
        from ..io.results import HistoryWriter
        comm = self.comm
        L = self.local
        dt = self.dt
        no = L.n_owned
        mass, Jinv, Jm = L.mass, L.inertia_inv, L.inertia
        U, S = self.U, self.S
        Uo = U[:no]
        z = lambda: np.zeros((no, 6))  # noqa: E731
        Fext, R, Vn, dU, dU_prev = z(), z(), z(), z(), z()
        Ftot = z() if self.bridge is not None else None
        E_extra = W_prov = 0.0
        Vold = self.V.copy() if self.C > 0 else np.zeros((0, 6))
        hist = HistoryWriter(os.path.join(self.out_dir, "history.csv") if self.out_dir else None) if self.root else None
        fields = None
        if self.field_every:
            from .fields import DistributedFieldWriter
            fields = DistributedFieldWriter(self.field_dir, comm, L, self.source.length_of)
        # accumulators: exact mode → rank 0's serial sums; reduce mode → this rank's partial sums
        W = {"W_ext": 0.0, "W_damp": 0.0, "fric": [0.0] * len(self.platens)}
        if self.exact:
            E0 = integ.kinetic(self._g_V, self._g_V, self._g_mass, self._g_inertia) if self.root else 0.0
        else:
            E0 = comm.allreduce(self.E0_local, op=self.MPI.SUM)
        e_scale = 0.0
        nu = self.C * dt / 2
        pending = None          # exact mode: the second-half products of the previous step
        first_step = 0
        if resume_from is not None:
            ck = dck.load(resume_from, self)
            first_step = ck["step"] + 1
            self.resumed_step = int(ck["step"])
            W, e_scale, E0, pending = ck["W"], ck["e_scale"], ck["E0"], ck["pending"]
            np.copyto(dU_prev, ck["dU_prev"])
            if self.C > 0:
                np.copyto(Vold, ck["Vold"])
            if self.root:
                hist.restore(ck["history"])
                replay_stop_when(self.stop_when, hist.rows)      # the criterion's memory, as the serial solver
            if fields is not None:
                fields.entries = [tuple(e) for e in ck["fields"]]
        completed = True
        stopped_by = None
        bar = None
        if self.progress and self.root:
            from tqdm import tqdm
            bar = tqdm(total=self.n_steps, initial=first_step, unit="step", mininterval=1.0)
        fe_time = fe_cpu = 0.0
        c0 = time.process_time()
        t0 = time.perf_counter()
        t = 0.0
        try:
            for step in range(first_step, self.n_steps + 1):
                t = step * dt
                self.dfe.exchange.exchange(U)                    # ghost rows of U from their owners
                t1 = time.perf_counter()
                c1 = time.process_time()
                F = self.dfe.fe(U, S)
                fe_time += time.perf_counter() - t1
                fe_cpu += time.process_time() - c1
                if self.bridge is not None:           # F + Σ provider forces on the owned rows (serial order)
                    F = self.bridge.forces(Uo, t, F, Ftot)
                if self.loads:
                    self._external(t, Fext)
                if step == 0:
                    a, b = 1.0, dt / 2
                else:
                    a, b = (1 - nu) / (1 + nu), dt / (1 + nu)
                integ.free_update(self.V, Vn, F, Fext, mass, Jinv, a, b)
                if self.bridge is not None:
                    self.bridge.constrain(step, t, dt, self.C, self.V, Vn, F, Fext, a, b)
                    E_extra, W_prov = self.bridge.energies()
                Vflat = Vn.ravel()
                Vflat[self.fixed_lidx] = 0.0
                for bc, idx in self.prescribed:
                    Vflat[idx] = (float(bc.history(t + dt)) - float(bc.history(t))) / dt
                if self.platens:
                    self._platen_cj(F, Fext, a, b)
                    for ps, cJ in zip(self.platens, self._cj_full):
                        self._platen_step(ps, cJ, t, a, b, Vn)
                        if ps.fric:
                            integ.friction_update(ps.lnodes, ps.platen.axis, ps.state.fric_side, float(ps.platen.mu), mass,
                                                  self.V, Vn, F, Fext, a, b)
                integ.reactions(self.con_lidx, self.Mdof_con, Vn, self.V, F, Fext, a, b, R)
                # work of loads and reactions, first half (previous increment)
                # the start-up step (n = 0) acts over [0, Δt/2]: quarter weights on Δt V^0 and ΔU_0 (as
                # ExplicitSolver.run)
                w0 = work_weight(step)                   # weight of this step's first-half term
                wp = work_weight(step - 1)               # weight of the previous step's second-half term
                if self.exact:
                    # the start-up step's first half is Δt (R·V^0 + F_ext·V^0): the products with V^0, Δt applied
                    # to the sums (as ExplicitSolver.run, so also bit for bit with an initial velocity)
                    cur = self._products(R, Fext, dU_prev if step > 0 else self.V)
                    payload = (pending, cur, Vn if self.C > 0 else None)
                    gathered = comm.gather(payload, root=0)
                    if self.root:
                        if pending is not None:
                            c2, l2, f2 = self._root_sums([g[0] for g in gathered])
                            W["W_ext"] += wp * (c2 + l2)
                            for i in range(len(self.platens)):
                                W["fric"][i] += wp * f2[i]
                        c1, l1, f1 = self._root_sums([g[1] for g in gathered])
                        if step == 0:
                            W["W_ext"] += w0 * (dt * (c1 + l1))
                            for i in range(len(self.platens)):
                                W["fric"][i] += w0 * dt * f1[i]
                        else:
                            W["W_ext"] += w0 * (c1 + l1)
                            for i in range(len(self.platens)):
                                W["fric"][i] += w0 * f1[i]
                        if self.C > 0:
                            gV = self._g_V
                            gVn = np.zeros_like(gV)
                            for ids, g in zip(self._owned_ids, gathered):
                                gVn[ids] = g[2]
                            if step > 0:
                                W["W_damp"] += damping_work(step, self.C, dt, gV, gVn, self._g_Vold, self._g_mass,
                                                            self._g_inertia)
                            self._g_Vn = gVn
                    pending = None
                else:
                    dUp, sc = (dU_prev, 1.0) if step > 0 else (self.V, dt)    # step 0: Δt × (R·V^0 + …)
                    W["W_ext"] += w0 * (sc * (integ.dot_at(self.con_lidx, R, dUp)
                                              + integ.dot_at(self.load_lidx, Fext, dUp)))
                    for i, ps in enumerate(self.platens):
                        if ps.fric:
                            W["fric"][i] += w0 * sc * integ.dot_at(ps.fric_lidx, R, dUp)
                    if self.C > 0 and step > 0:
                        W["W_damp"] += damping_work(step, self.C, dt, self.V, Vn, Vold, mass, Jm)
                last = step == self.n_steps
                if step % self.output_every == 0 or last:
                    row, msg, e_scale = self._record(step, t, Vn, R, W, e_scale, E0, E_extra, W_prov)
                    if self.root:
                        hist.append(row)
                    if self.stop_when is not None and stopped_by is None:     # rank 0 decides, every rank stops
                        stopped_by = comm.bcast(self.stop_when(row) if self.root else None, root=0)
                        if stopped_by:
                            last = True
                    if fields is not None and (step % self.field_every == 0 or last):
                        fields.write(t, U, S)
                    if msg is not None:
                        raise InstabilityError(msg)
                if last:
                    break
                integ.advance(Uo, Vn, dt, dU)
                if self.exact:
                    pending = self._products(R, Fext, dU)
                else:
                    wt = work_weight(step)
                    W["W_ext"] += wt * (integ.dot_at(self.con_lidx, R, dU) + integ.dot_at(self.load_lidx, Fext, dU))
                    for i, ps in enumerate(self.platens):
                        if ps.fric:
                            W["fric"][i] += wt * integ.dot_at(ps.fric_lidx, R, dU)
                dU_prev, dU = dU, dU_prev
                if self.C > 0:
                    np.copyto(Vold, self.V)
                    if self.exact and self.root:
                        self._g_Vold, self._g_V = self._g_V, self._g_Vn
                self.V, Vn = Vn, self.V
                for ps in self.platens:
                    ps.state.advance(dt)
                if bar is not None:
                    bar.update(1)
                stop = max_steps is not None and step + 1 - first_step >= max_steps
                if self.checkpoint_path and ((self.checkpoint_every and (step + 1) % self.checkpoint_every == 0)
                                             or stop):
                    dck.save(self.checkpoint_path, self, step, dict(W=W, e_scale=e_scale, E0=E0, pending=pending,
                                                                    dU_prev=dU_prev, Vold=Vold,
                                                                    fields=fields.entries if fields else []), hist)
                if stop:
                    completed = False
                    break
        finally:
            if bar is not None:
                bar.close()
            if self.root:
                hist.close(os.path.join(self.out_dir, "history.npz") if self.out_dir else None)
        wall = time.perf_counter() - t0
        self.timing.update({"wall_s": wall, "cpu_s": time.process_time() - c0, "force_s": fe_time,
                            "force_cpu_s": fe_cpu, "exchange_s": self.dfe.exchange.time_s,
                            "exchanges": self.dfe.exchange.count})
        history = comm.bcast(hist.arrays() if self.root else None, root=0)
        return Result(history=history, U=Uo, V=self.V, S=S, dt=dt, dt_critical=self.dt_crit, n_steps=self.n_steps,
                      wall_s=wall, out_dir=self.out_dir, completed=completed,
                      stopped_by=stopped_by or ("t_end" if completed else "max_steps"))

    def mpi_report(self) -> dict:
        """The issue's ``mpi`` block: ranks, nodes/struts/ghosts per rank, per-rank peak RSS, edge cut, imbalance."""
        L = self.local
        comm = self.comm
        rss = peak_rss_mb()
        rows = comm.gather((L.n_owned, L.n_struts, L.n_ghosts, rss, self.dfe.exchange.bytes_received,
                            L.bytes_held(), self.timing.get("setup_rss_mb"),
                            [hi - lo for lo, hi, _ in self.bridge.matvec_rows] if self.bridge is not None else []),
                           root=0)
        if not self.root:
            return None
        p = self.partition
        return {"ranks": comm.size, "nodes_per_rank": [r[0] for r in rows], "struts_per_rank": [r[1] for r in rows],
                "ghost_nodes_per_rank": [r[2] for r in rows], "max_rss_mb_per_rank": [r[3] for r in rows],
                "edge_cut": p.edge_cut, "imbalance": p.imbalance,
                "bytes_received_per_exchange": [r[4] for r in rows], "lattice_bytes_per_rank": [r[5] for r in rows],
                "setup_rss_mb_per_rank": [r[6] for r in rows], "partition": p.method, "energies": self.energies,
                "fe_coupled_nodes": int(self.bridge.nodes.size) if self.bridge is not None else 0,
                "fe_matvec": self.fe_matvec if self.bridge is not None and comm.size > 1 else None,
                "fe_matvec_rows_per_rank": [r[7] for r in rows],
                "lattice": "distributed, read per rank from " + self.source.h5.path
                if isinstance(self.source, H5Source) else "distributed, cut from the model held by every rank"}
