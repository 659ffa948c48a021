"""Static condensation of an elastic FE region onto its interface — paper eqs. (21)–(27).

Units: N, mm, s, tonne.  Stiffness blocks in N/mm, displacements in mm, forces in N, energy in N·mm (mJ).

Partition of the region's DOFs (``K`` has no Dirichlet BCs):

* set 1 — kinematic BCs (``spec.kinematic_groups`` × ``spec.kinematic_components``, one component tuple for all
  groups or one per group; a node in several groups prescribes the union), U_1 prescribed; may be empty.
* set 3 — interface (``spec.interface_groups``, all 3 components of each node), U_3 = Φ u_M from the
  lattice (master–slave, eqs. (18)–(20)).
* set 2 — all remaining DOFs (no external load), condensed out: U_2 = A_21 U_1 + A_23 U_3 with
  A_21 = −K_22⁻¹ K_21, A_23 = −K_22⁻¹ K_23 (eq. (25) of the paper prints K_23 where A_23 is meant).

Condensed operator, eqs. (26)–(27):  P_1 = A_11 U_1 + A_13 U_3,  P_3 = A_31 U_1 + A_33 U_3, with
A_11 = K_11 + K_12 A_21, A_13 = K_13 + K_12 A_23, A_31 = K_31 + K_32 A_21, A_33 = K_33 + K_32 A_23.
Written with b = [1; 3]:  A_bb = K_bb − K_b2 K_22⁻¹ K_2b  (the Schur complement of K_22).

Sign convention: P_3 (P_1) is the *internal* force of the FE region at its interface (set-1) DOFs,
i.e. the force that must be applied to the FE region there to hold it at (U_1, U_3).  The lattice masters
therefore receive the external force −Φᵀ P_3 (equivalently, Φᵀ P_3 is added to their internal force,
eq. (20)); P_1 are the reactions at the kinematic BCs.

Algorithm (MPI-distributed, petsc4py 3.18 compatible): K_22 is factored once by MUMPS (LU); K_2b is
taken in column chunks as a dense (MPIDENSE) right-hand side, X = K_22⁻¹ K_2b,chunk by ``Mat.matSolve``,
and A_bb[:, chunk] = K_bb[:, chunk] − K_b2 X.  The dense blocks are gathered on every rank.

Ordering (independent of the number of ranks): set-3 nodes group-major in the order of
``spec.interface_groups`` (a node in several groups goes to the first), within a group sorted by input
index (= gmsh node tag) — or lexicographically by (x, y, z) with ``order="xyz"``; set-1 nodes sorted the
same way.  DOF k of a set is node k // ncomp, component ``components[k % ncomp]``.

Memory (per rank): ~ 16 (n_1 + n_3)² bytes for the dense blocks (A and one permuted copy) plus
16 n_2 · chunk bytes (dense RHS and solution, divided over the ranks) plus the MUMPS factor of K_22
(reported, not limited).  :func:`condense` raises :class:`DenseBlockMemoryError` *before* assembling or
allocating anything when the first two terms exceed ``memory_limit``.
"""
from __future__ import annotations

import dataclasses
import resource
import time
import typing

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from csl_fem import compat
from csl_fem.fe.region import FERegion
from csl_fem.threads import one_blas_thread

__all__ = ["CondensedOperator", "DenseBlockMemoryError", "condense", "dense_block_bytes",
           "rigid_body_modes", "DEFAULT_MEMORY_LIMIT"]

#: default limit of the dense condensation memory per rank [bytes] (2 GiB)
DEFAULT_MEMORY_LIMIT = 2 * 1024 ** 3


class DenseBlockMemoryError(ValueError):
    """The dense condensed blocks would exceed the memory limit (raised before any allocation)."""


def dense_block_bytes(n1: int, n3: int, n2: int = 0, chunk: int = 0) -> int:
    """Bytes per rank of the dense condensation: 16 (n1+n3)² (blocks + permuted copy) + 16 n2 chunk
    (dense right-hand side and solution of one chunk; an upper bound, they are split over the ranks)
    + 16 (n1+n3) chunk (gathered product of one chunk)."""
    nb = int(n1) + int(n3)
    return 16 * nb * nb + 16 * int(n2) * int(chunk) + 16 * nb * int(chunk)


def rigid_body_modes(coords: np.ndarray, center: typing.Optional[np.ndarray] = None) -> np.ndarray:
    """(3n, 6) rigid-body modes (3 translations [mm/mm], 3 infinitesimal rotations [mm/rad]) at
    nodes ``coords`` (n, 3), node-major DOFs (3 i + c), rotations about ``center`` (default centroid)."""
    X = np.asarray(coords, dtype=float).reshape(-1, 3)
    c = X.mean(axis=0) if center is None else np.asarray(center, dtype=float)
    d = X - c
    n = len(X)
    R = np.zeros((n, 3, 6))
    R[:, 0, 0] = R[:, 1, 1] = R[:, 2, 2] = 1.0
    # rotation about axis e_k: u = e_k × d
    for k in range(3):
        e = np.zeros(3)
        e[k] = 1.0
        R[:, :, 3 + k] = np.cross(e[None, :], d)
    return R.reshape(3 * n, 6)


@dataclasses.dataclass(frozen=True, eq=False)
class CondensedOperator:
    """Dense condensed stiffness of an elastic FE region (identical on every rank).

    Units: A blocks [N/mm]; coordinates [mm]; masses [tonne].

    Attributes:
        A11, A13, A31, A33: dense blocks, shapes (n1, n1), (n1, n3), (n3, n1), (n3, n3).
        interface_nodes: (n3_nodes,) input indices of the set-3 nodes (DOF 3k + c ↔ node k, comp c).
        interface_coords: (n3_nodes, 3) their coordinates [mm].
        interface_gmsh_tags: (n3_nodes,) their gmsh node tags.
        interface_group: (n3_nodes,) index into ``group_names`` of each interface node.
        group_names: the interface group names (``spec.interface_groups``).
        interface_mass: (n3_nodes,) row-sum lumped FE nodal mass of the interface nodes [tonne].
        kinematic_nodes, kinematic_coords, kinematic_gmsh_tags: the same for set 1 (may be empty).
        kinematic_components: prescribed components of the set-1 nodes (one tuple for all groups: DOF k ↔ node
            k // nc, component kinematic_components[k % nc]); with per-group components the union of them, and the
            DOF map is ``kinematic_dof_nodes`` / ``kinematic_dof_components`` (node-major, ascending components).
        kinematic_dof_nodes, kinematic_dof_components: (n1,) node (index into ``kinematic_nodes``) and component of
            each set-1 DOF (None for operators written before per-group components: use :meth:`set1_dofs`).
        kinematic_node_groups: (n_kin_nodes,) bitmask of the kinematic groups each set-1 node belongs to (bit g ↔
            ``kinematic_group_names[g]``).
        info: timings [s], memory [MB], sizes and diagnostics of the condensation.
        interface_triangles: (m, 3) the FE surface triangles of the interface groups, as indices into
            ``interface_nodes`` (the P1 trace used by the reverse tie, lattice nodes as slaves of the FE
            interface); None for operators that do not know them (e.g. older npz files).
        interface_triangle_group: (m,) index into ``group_names`` of each triangle (None with the above).
    """

    A11: np.ndarray
    A13: np.ndarray
    A31: np.ndarray
    A33: np.ndarray
    interface_nodes: np.ndarray
    interface_coords: np.ndarray
    interface_gmsh_tags: np.ndarray
    interface_group: np.ndarray
    group_names: typing.Tuple[str, ...]
    interface_mass: np.ndarray
    kinematic_nodes: np.ndarray
    kinematic_coords: np.ndarray
    kinematic_gmsh_tags: np.ndarray
    kinematic_components: typing.Tuple[int, ...]
    info: dict
    interface_triangles: typing.Optional[np.ndarray] = None
    interface_triangle_group: typing.Optional[np.ndarray] = None
    kinematic_dof_nodes: typing.Optional[np.ndarray] = None
    kinematic_dof_components: typing.Optional[np.ndarray] = None
    kinematic_node_groups: typing.Optional[np.ndarray] = None
    kinematic_group_names: typing.Tuple[str, ...] = ()

    # ------------------------------------------------------------------------------- set-1 DOF map
    def set1_dofs(self) -> typing.Tuple[np.ndarray, np.ndarray]:
        """(node, component) of every set-1 DOF, each (n1,): ``node`` indexes ``kinematic_nodes``.  Without a stored
        map (one component tuple for all groups, older npz files) DOF k is node k // nc, component
        ``kinematic_components[k % nc]``."""
        if self.kinematic_dof_nodes is not None:
            return np.asarray(self.kinematic_dof_nodes, dtype=np.int64), np.asarray(self.kinematic_dof_components,
                                                                                    dtype=np.int64)
        nc = len(self.kinematic_components)
        nn = self.n1 // nc if nc else 0
        return (np.repeat(np.arange(nn, dtype=np.int64), nc),
                np.tile(np.asarray(self.kinematic_components, dtype=np.int64), nn))

    def set1_select(self, component: typing.Optional[int] = None, group: typing.Optional[str] = None) -> np.ndarray:
        """Indices (into set 1, sorted) of the set-1 DOFs of ``component`` (None: all) whose node belongs to
        kinematic group ``group`` (None: any)."""
        node, comp = self.set1_dofs()
        sel = np.ones(node.size, dtype=bool)
        if component is not None:
            sel &= comp == int(component)
        if group is not None:
            if self.kinematic_node_groups is None or group not in self.kinematic_group_names:
                raise KeyError(f"{self.info.get('region', 'operator')}: kinematic group {group!r} is unknown "
                               f"(known: {list(self.kinematic_group_names)})")
            gi = self.kinematic_group_names.index(group)
            sel &= (np.asarray(self.kinematic_node_groups)[node] >> gi) & 1 == 1
        return np.flatnonzero(sel)

    # ------------------------------------------------------------------------------------------ sizes
    @property
    def n1(self) -> int:
        """Number of set-1 (kinematic) DOFs."""
        return int(self.A11.shape[0])

    @property
    def n3(self) -> int:
        """Number of set-3 (interface) DOFs = 3 × interface nodes."""
        return int(self.A33.shape[0])

    def interface_slice(self, group: str) -> slice:
        """Node range (into ``interface_nodes``) of interface group ``group`` (contiguous)."""
        gi = self.group_names.index(group)
        idx = np.flatnonzero(self.interface_group == gi)
        if idx.size == 0:
            return slice(0, 0)
        return slice(int(idx[0]), int(idx[-1]) + 1)

    def _u1(self, U1) -> np.ndarray:
        if U1 is None:
            return np.zeros(self.n1)
        u = np.asarray(U1, dtype=float).ravel()
        if u.size != self.n1:
            raise ValueError(f"U1 has {u.size} entries, expected n1 = {self.n1}")
        return u

    def _u3(self, U3):
        u = np.asarray(U3, dtype=float)
        shape = u.shape
        u = u.ravel()
        if u.size != self.n3:
            raise ValueError(f"U3 has {u.size} entries, expected n3 = {self.n3} (3 per interface node)")
        return u, shape

    # -------------------------------------------------------------------------------- explicit loop
    def interface_forces(self, U1, U3) -> np.ndarray:
        """P_3 = A_31 U_1 + A_33 U_3 [N]: internal force of the FE region at its interface DOFs
        (the lattice masters get −Φᵀ P_3 as external force).  Same shape as ``U3``; U1 may be None."""
        u3, shape = self._u3(U3)
        P3 = self.A33 @ u3
        if self.n1:
            P3 += self.A31 @ self._u1(U1)
        return P3.reshape(shape)

    def reactions(self, U1, U3) -> np.ndarray:
        """P_1 = A_11 U_1 + A_13 U_3 [N]: reactions at the kinematic (set-1) DOFs, shape (n1,)."""
        u3, _ = self._u3(U3)
        if not self.n1:
            return np.zeros(0)
        return self.A11 @ self._u1(U1) + self.A13 @ u3

    def stored_energy(self, U1, U3) -> float:
        """Elastic energy ½ [U1; U3]ᵀ A [U1; U3] of the region [N·mm] (U_2 at equilibrium)."""
        u3, _ = self._u3(U3)
        e = u3 @ (self.A33 @ u3)
        if self.n1:
            u1 = self._u1(U1)
            e += u1 @ (self.A11 @ u1) + u1 @ (self.A13 @ u3) + u3 @ (self.A31 @ u1)
        return 0.5 * float(e)

    def stiffness_bounds(self) -> np.ndarray:
        """Gershgorin bounds Σ_j |A33_ij| [N/mm] per interface DOF, shape (n3,) (for the critical Δt;
        map them to the lattice masters with :func:`csl_fem.fe.master_slave.master_stiffness_bounds`)."""
        return np.abs(self.A33).sum(axis=1)

    def full_matrix(self) -> np.ndarray:
        """[[A11, A13], [A31, A33]] (n1+n3)² [N/mm]."""
        return np.block([[self.A11, self.A13], [self.A31, self.A33]])

    # ------------------------------------------------------------------------------------------- I/O
    def save_npz(self, path) -> None:
        """Write all arrays and the info (as JSON) to an ``.npz`` file."""
        import json
        np.savez(path, A11=self.A11, A13=self.A13, A31=self.A31, A33=self.A33,
                 interface_nodes=self.interface_nodes, interface_coords=self.interface_coords,
                 interface_gmsh_tags=self.interface_gmsh_tags, interface_group=self.interface_group,
                 group_names=np.array(self.group_names), interface_mass=self.interface_mass,
                 kinematic_nodes=self.kinematic_nodes, kinematic_coords=self.kinematic_coords,
                 kinematic_gmsh_tags=self.kinematic_gmsh_tags,
                 kinematic_components=np.array(self.kinematic_components, dtype=np.int64),
                 info=np.array(json.dumps(self.info, default=str)),
                 **({} if self.interface_triangles is None else
                    {"interface_triangles": self.interface_triangles,
                     "interface_triangle_group": self.interface_triangle_group}),
                 **({} if self.kinematic_dof_nodes is None else
                    {"kinematic_dof_nodes": self.kinematic_dof_nodes,
                     "kinematic_dof_components": self.kinematic_dof_components,
                     "kinematic_node_groups": self.kinematic_node_groups,
                     "kinematic_group_names": np.array(self.kinematic_group_names, dtype=str)}))

    @classmethod
    def load_npz(cls, path) -> "CondensedOperator":
        """Read an operator written by :meth:`save_npz`."""
        import json
        d = np.load(path, allow_pickle=False)
        return cls(A11=d["A11"], A13=d["A13"], A31=d["A31"], A33=d["A33"],
                   interface_nodes=d["interface_nodes"], interface_coords=d["interface_coords"],
                   interface_gmsh_tags=d["interface_gmsh_tags"], interface_group=d["interface_group"],
                   group_names=tuple(str(s) for s in d["group_names"]), interface_mass=d["interface_mass"],
                   kinematic_nodes=d["kinematic_nodes"], kinematic_coords=d["kinematic_coords"],
                   kinematic_gmsh_tags=d["kinematic_gmsh_tags"],
                   kinematic_components=tuple(int(c) for c in d["kinematic_components"]),
                   info=json.loads(str(d["info"])),
                   interface_triangles=d["interface_triangles"] if "interface_triangles" in d.files else None,
                   interface_triangle_group=(d["interface_triangle_group"] if "interface_triangle_group" in d.files
                                             else None),
                   **({} if "kinematic_dof_nodes" not in d.files else
                      {"kinematic_dof_nodes": d["kinematic_dof_nodes"],
                       "kinematic_dof_components": d["kinematic_dof_components"],
                       "kinematic_node_groups": d["kinematic_node_groups"],
                       "kinematic_group_names": tuple(str(v) for v in d["kinematic_group_names"])}))


# ---------------------------------------------------------------------------------------- partition
def _sort_nodes(nodes: np.ndarray, x: np.ndarray, order: str) -> np.ndarray:
    nodes = np.asarray(nodes, dtype=np.int64)
    if order == "gmsh":
        return np.sort(nodes)
    if order == "xyz":
        c = x[nodes]
        return nodes[np.lexsort((nodes, c[:, 2], c[:, 1], c[:, 0]))]
    raise ValueError("order must be 'gmsh' or 'xyz'")


def _partition(region: FERegion, order: str):
    spec = region.spec
    taken = np.zeros(region.n_nodes, dtype=bool)
    n3_nodes, n3_group = [], []
    for gi, name in enumerate(spec.interface_groups):
        nodes = region.group_nodes(name)
        nodes = nodes[~taken[nodes]]
        if nodes.size == 0:
            raise ValueError(f"{spec.name}: interface group {name!r} has no (new) nodes")
        nodes = _sort_nodes(nodes, region.x, order)
        taken[nodes] = True
        n3_nodes.append(nodes)
        n3_group.append(np.full(nodes.size, gi, dtype=np.int64))
    nodes3 = np.concatenate(n3_nodes)
    group3 = np.concatenate(n3_group)
    n1 = [region.group_nodes(name) for name in spec.kinematic_groups]
    if n1 and getattr(spec, "kinematic_overlap", "error") == "interface":
        n1 = [np.setdiff1d(nodes, nodes3) for nodes in n1]     # shared nodes stay on the interface (set 3)
    nodes1 = _sort_nodes(np.unique(np.concatenate(n1)) if n1 else np.zeros(0, np.int64), region.x, order)
    # membership bitmask of each set-1 node (bit g ↔ kinematic group g) and the set-1 DOFs (node position, component)
    member = np.zeros(nodes1.size, dtype=np.int64)
    pos = np.full(region.n_nodes, -1, dtype=np.int64)
    pos[nodes1] = np.arange(nodes1.size)
    for gi, nodes in enumerate(n1):
        member[pos[nodes]] |= (1 << gi)
    if spec.per_group_components:
        cmask = np.zeros((nodes1.size, 3), dtype=bool)
        for gi, name in enumerate(spec.kinematic_groups):
            sel = (member >> gi) & 1 == 1
            for c in spec.components_of(name):
                cmask[sel, c] = True
        kdof_node, kdof_comp = np.nonzero(cmask)          # node-major, ascending components per node
    else:
        comps = np.asarray(spec.kinematic_components, dtype=np.int64)
        kdof_node = np.repeat(np.arange(nodes1.size, dtype=np.int64), comps.size)
        kdof_comp = np.tile(comps, nodes1.size)
    both = np.intersect1d(nodes1, nodes3)
    if both.size:
        raise ValueError(f"{spec.name}: {both.size} node(s) belong to both set 1 (kinematic groups "
                         f"{spec.kinematic_groups}) and set 3 (interface groups {spec.interface_groups}), "
                         f"e.g. node at {region.x[both[0]].tolist()} mm; separate the groups in the mesh")
    return nodes1, nodes3, group3, (kdof_node.astype(np.int64), kdof_comp.astype(np.int64), member)


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _allgather_rows(comm: MPI.Comm, local: np.ndarray, ncols: int) -> np.ndarray:
    """Stack the local row blocks of all ranks (rank order) — every rank gets the full array."""
    local = np.ascontiguousarray(local, dtype=np.float64).reshape(-1, ncols)
    if comm.size == 1:
        return local.copy()
    counts = np.array(comm.allgather(local.size), dtype=np.int64)
    out = np.empty(int(counts.sum()), dtype=np.float64)
    comm.Allgatherv(local, [out, counts, np.concatenate([[0], np.cumsum(counts)[:-1]]), MPI.DOUBLE])
    return out.reshape(-1, ncols)


def _symmetrize_blockwise(M: np.ndarray, apply: bool, block: int = 1024) -> float:
    """max |M − Mᵀ| and, if ``apply``, M ← (M + Mᵀ)/2 in place, with block-sized temporaries only."""
    n = M.shape[0]
    worst = 0.0
    for i0 in range(0, n, block):
        i1 = min(n, i0 + block)
        for j0 in range(i0, n, block):
            j1 = min(n, j0 + block)
            a = M[i0:i1, j0:j1]
            bt = M[j0:j1, i0:i1].T
            if a.size:
                worst = max(worst, float(np.max(np.abs(a - bt))))
            if apply:
                s = 0.5 * (a + bt)
                M[i0:i1, j0:j1] = s
                M[j0:j1, i0:i1] = s.T
    return worst


def _factor_k22(K22: PETSc.Mat, kind: str, icntl: typing.Optional[dict] = None):
    """MUMPS factor of K_22 (module-level so that tests can check it is not reached)."""
    return compat.mumps_factor(K22, kind=kind, icntl=icntl)


@one_blas_thread
def condense(region: FERegion, *, memory_limit: int = DEFAULT_MEMORY_LIMIT, chunk: typing.Optional[int] = None,
             order: str = "gmsh", symmetrize: bool = True, factorization: str = "lu",
             mumps_icntl: typing.Optional[dict] = None, verbose: bool = False) -> CondensedOperator:
    """Statically condense ``region`` onto set 1 (kinematic) and set 3 (interface), eqs. (21)–(27).

    Collective over ``region.comm``; the result is identical on every rank and independent of the
    number of ranks (up to round-off of the distributed factorisation).

    Args:
        region: the FE region (its ``spec`` defines the sets).
        memory_limit: bytes allowed per rank for the dense work (see :func:`dense_block_bytes`);
            checked before anything is assembled.  Default 2 GiB.
        chunk: number of right-hand-side columns per ``matSolve`` (default: as many as fit in
            min(256 MiB, memory_limit/8)).
        order: interface/kinematic node ordering within a group, ``"gmsh"`` (node tag) or ``"xyz"``.
        symmetrize: replace A by (A + Aᵀ)/2 (the asymmetry before is reported in ``info``).
        factorization: ``"lu"`` (default) or ``"cholesky"`` (MUMPS LDLᵀ, half the factor memory).
        mumps_icntl: extra MUMPS ICNTL settings {index: value} (default only ICNTL(14) = 50).

    Raises:
        DenseBlockMemoryError: n1 + n3 too large for ``memory_limit``.
        ValueError: empty interface group, overlapping sets.
        RuntimeError: K_22 singular (set 1 ∪ set 3 does not fix the region) or MUMPS failure.
    """
    comm = region.comm
    t_start = time.perf_counter()
    rss0 = _rss_mb()
    spec = region.spec
    nodes1, nodes3, group3, (kdof_node, kdof_comp, member1) = _partition(region, order)
    comps1 = (np.unique(kdof_comp) if spec.per_group_components
              else np.asarray(spec.kinematic_components, dtype=np.int64))
    n1 = int(kdof_node.size)
    n3 = int(3 * nodes3.size)
    nb = n1 + n3
    n2 = region.n_dofs - nb
    if chunk is None:
        target = min(256 * 1024 ** 2, memory_limit // 8)
        chunk = int(max(1, min(nb, target // max(16 * (n2 + nb), 1))))
    chunk = int(max(1, min(int(chunk), nb)))
    need = dense_block_bytes(n1, n3, n2, chunk)
    if need > memory_limit:
        gib = 1024.0 ** 3
        raise DenseBlockMemoryError(
            f"{spec.name}: static condensation needs ~{need / gib:.3g} GiB per rank for its dense blocks "
            f"(n1 = {n1} kinematic + n3 = {n3} interface DOFs = {nodes3.size} interface nodes; "
            f"16*(n1+n3)^2 = {16 * nb * nb / gib:.3g} GiB + chunk work {16 * (n2 + nb) * chunk / gib:.3g} GiB "
            f"with chunk = {chunk}), above memory_limit = {memory_limit / gib:.3g} GiB. "
            f"Use a coarser FE mesh on the interface (e.g. larger lc_interface / lc_patch), a smaller FE "
            f"region or fewer interface groups, a smaller chunk, or raise memory_limit.")
    if n2 <= 0:
        raise ValueError(f"{spec.name}: no interior DOFs left to condense (n2 = {n2})")

    # ---------------------------------------------------------------- assemble and index sets
    t0 = time.perf_counter()
    K = region.stiffness_matrix()
    t_assemble = time.perf_counter() - t0
    rstart, rend = K.getOwnershipRange()
    ranges = np.asarray(K.getOwnershipRanges(), dtype=np.int64)
    pb1 = 3 * region.petsc_block[nodes1[kdof_node]] + kdof_comp if n1 else np.zeros(0, dtype=np.int64)
    pb_can = np.concatenate([pb1, region.petsc_dofs(nodes3)])  # canonical
    # "petsc order": b DOFs sorted by PETSc index (hence grouped by owner rank, and sorted within each
    # rank as MatCreateSubMatrix_MPIAIJ requires); position k ↔ canonical position perm[k]
    perm = np.argsort(pb_can, kind="stable")
    pb_petsc = pb_can[perm]
    offs = np.searchsorted(pb_petsc, ranges)  # rank r's slice of the petsc order
    my_b = pb_petsc[offs[comm.rank]:offs[comm.rank + 1]]
    mask = np.ones(rend - rstart, dtype=bool)
    mask[my_b - rstart] = False
    my_2 = np.arange(rstart, rend, dtype=np.int64)[mask]
    n2_check = comm.allreduce(my_2.size)
    if n2_check != n2:
        raise RuntimeError(f"partition bookkeeping error: n2 = {n2_check}, expected {n2}")
    is_b = PETSc.IS().createGeneral(my_b.astype(PETSc.IntType), comm=comm)
    is_2 = PETSc.IS().createGeneral(my_2.astype(PETSc.IntType), comm=comm)

    t0 = time.perf_counter()
    K22 = K.createSubMatrix(is_2, is_2)
    Kb2 = K.createSubMatrix(is_b, is_2)
    Kbb = K.createSubMatrix(is_b, is_b)
    Kbb.convert("dense")  # in place
    A = _allgather_rows(comm, Kbb.getDenseArray(), nb)  # petsc order, becomes A_bb in place
    Kbb.destroy()
    t_extract = time.perf_counter() - t0

    # ---------------------------------------------------------------- factor K22 (MUMPS)
    t0 = time.perf_counter()
    try:
        ksp, F = _factor_k22(K22, factorization, mumps_icntl)
    except PETSc.Error as exc:  # pragma: no cover - depends on MUMPS
        raise RuntimeError(f"{spec.name}: MUMPS factorisation of K_22 (n2 = {n2}) failed ({exc}); K_22 is "
                           f"singular if set 1 ∪ set 3 does not prevent rigid-body motion of the region")
    infog1 = compat.mumps_infog(F, 1)
    if infog1 is not None and infog1 < 0:  # pragma: no cover
        raise RuntimeError(f"{spec.name}: MUMPS error INFOG(1) = {infog1} while factoring K_22")
    t_factor = time.perf_counter() - t0
    mumps_mb_max = compat.mumps_infog(F, 21)
    mumps_mb_sum = compat.mumps_infog(F, 22)

    # ---------------------------------------------------------------- chunked matSolve
    t0 = time.perf_counter()
    t_solve = 0.0
    lo_r, hi_r = int(offs[comm.rank]), int(offs[comm.rank + 1])
    for c0 in range(0, nb, chunk):
        c1 = min(nb, c0 + chunk)
        a, b = max(lo_r, c0), min(hi_r, c1)
        cols = pb_petsc[a:b] if b > a else np.zeros(0, dtype=np.int64)
        is_c = PETSc.IS().createGeneral(cols.astype(PETSc.IntType), comm=comm)
        B = K.createSubMatrix(is_2, is_c)
        B.convert("dense")  # in place (petsc4py: out defaults to self)
        X = B.duplicate()
        ts = time.perf_counter()
        compat.mat_mat_solve(F, B, X)
        t_solve += time.perf_counter() - ts
        Y = Kb2.matMult(X)
        A[:, c0:c1] -= _allgather_rows(comm, Y.getDenseArray(), c1 - c0)
        for m in (Y, X, B):
            m.destroy()
        is_c.destroy()
    t_schur = time.perf_counter() - t0
    ksp.destroy()
    for m in (K22, Kb2):
        m.destroy()
    is_b.destroy()
    is_2.destroy()

    # ---------------------------------------------------------------- canonical order, blocks
    inv = np.empty(nb, dtype=np.int64)
    inv[perm] = np.arange(nb)   # canonical position j sits at petsc-order position inv[j]
    i1, i3 = inv[:n1], inv[n1:]
    A11 = A[np.ix_(i1, i1)]
    A13 = A[np.ix_(i1, i3)]
    A31 = A[np.ix_(i3, i1)]
    A33 = A[np.ix_(i3, i3)]
    del A
    amax = max(max(float(M.max()), -float(M.min())) if M.size else 0.0 for M in (A11, A13, A33))  # no temporaries
    asym = max(_symmetrize_blockwise(A11, symmetrize), _symmetrize_blockwise(A33, symmetrize),
               float(np.max(np.abs(A13 - A31.T))) if A13.size else 0.0)
    asym = asym / amax if amax > 0 else 0.0
    if symmetrize and A13.size:
        S = 0.5 * (A13 + A31.T)
        A13[...] = S
        A31[...] = S.T
        del S
    mass3 = region.lumped_mass()[nodes3] if spec.density > 0 else np.zeros(nodes3.size)
    # the FE surface triangles of the interface groups, in interface-node numbering (None if a group has none,
    # e.g. a group of points or lines)
    loc = np.full(region.n_nodes, -1, dtype=np.int64)
    loc[nodes3] = np.arange(nodes3.size)
    facets = getattr(region, "group_facets", None) or {}
    tri3, trig3 = [], []
    for gi, name in enumerate(spec.interface_groups):
        Tg = facets.get(name)
        if Tg is None or len(Tg) == 0:
            tri3 = None
            break
        tri3.append(loc[np.asarray(Tg, dtype=np.int64)])
        trig3.append(np.full(len(Tg), gi, dtype=np.int64))
    if tri3 is not None:
        tri3 = np.concatenate(tri3)
        trig3 = np.concatenate(trig3)
        if np.any(tri3 < 0):   # pragma: no cover - a group's triangles use only its own nodes
            tri3 = trig3 = None
    else:
        trig3 = None
    rss1 = _rss_mb()
    t_total = time.perf_counter() - t_start
    info = {
        "region": spec.name, "n_nodes": region.n_nodes, "n_dofs": region.n_dofs, "n1": n1, "n2": n2, "n3": n3,
        "n_interface_nodes": int(nodes3.size), "n_kinematic_nodes": int(nodes1.size), "chunk": chunk,
        "n_chunks": int(-(-nb // chunk)), "mpi_size": comm.size, "factorization": factorization,
        "time_total_s": comm.allreduce(t_total, op=MPI.MAX),
        "time_assemble_s": comm.allreduce(t_assemble, op=MPI.MAX),
        "time_extract_s": comm.allreduce(t_extract, op=MPI.MAX),
        "time_factor_s": comm.allreduce(t_factor, op=MPI.MAX),
        "time_solve_s": comm.allreduce(t_solve, op=MPI.MAX),
        "time_schur_s": comm.allreduce(t_schur, op=MPI.MAX),
        "dense_blocks_mb": 8.0 * nb * nb / 1024 ** 2,
        "estimated_work_mb": need / 1024 ** 2,
        "memory_limit_mb": memory_limit / 1024 ** 2,
        "mumps_factor_mb_max_rank": mumps_mb_max, "mumps_factor_mb_total": mumps_mb_sum,
        "rss_peak_mb_max_rank": comm.allreduce(rss1, op=MPI.MAX),
        "rss_increase_mb_max_rank": comm.allreduce(rss1 - rss0, op=MPI.MAX),
        "asymmetry_rel": asym, "symmetrized": bool(symmetrize), "order": order,
    }
    if verbose and comm.rank == 0:
        print("[condense]", info, flush=True)
    return CondensedOperator(
        A11=A11, A13=A13, A31=A31, A33=A33,
        interface_nodes=nodes3, interface_coords=region.x[nodes3].copy(),
        interface_gmsh_tags=region.gmsh_tags[nodes3].copy(), interface_group=group3,
        group_names=tuple(spec.interface_groups), interface_mass=np.asarray(mass3, dtype=float),
        kinematic_nodes=nodes1, kinematic_coords=region.x[nodes1].copy(),
        kinematic_gmsh_tags=region.gmsh_tags[nodes1].copy(),
        kinematic_components=tuple(int(c) for c in comps1), info=info,
        interface_triangles=tri3, interface_triangle_group=trig3,
        kinematic_dof_nodes=kdof_node, kinematic_dof_components=kdof_comp, kinematic_node_groups=member1,
        kinematic_group_names=tuple(spec.kinematic_groups))
