"""Partition of the lattice nodes (particles) over P MPI ranks (issue 12, "the lattice distributed over MPI ranks").

Units: none (graph quantities); coordinates in mm where used.

Each rank *owns* a set of nodes; it evaluates every strut touching an owned node (a strut whose two nodes lie on two
ranks — a *cut* strut — is evaluated on both, identically) and the tetrahedra those struts read for the confinement
strain (eq. 12); the other nodes those struts and tetrahedra read are its *ghost* nodes, whose displacements and
rotations U (6 doubles each) it receives once per step. The work of a rank is the number of struts it evaluates, so
the node graph is weighted by strut count (node degree).

Two partitioners:

* ``"morton"`` — contiguous chunks of the node numbering, which is already a Morton (Z-order) curve of the node
  positions (``csl_fem/geometry/ordering.py``), cut so that each chunk holds the same number of strut ends
  (Σ degree). No graph work at all: O(n).
* ``"ptscotch"`` — PETSc ``MatPartitioning`` of type ``ptscotch`` (Debian's PETSc 3.18) on the node adjacency
  graph (one edge per strut), vertex weights = node degree. Not reproducible from call to call (Debian's Scotch 7
  gives slightly different parts for the same graph, edge cut within ≈ 1–2 %, also after SCOTCH_randomSeed/Reset):
  the distributed solver computes it once on rank 0 and broadcasts it, and its results are bit-identical for any
  partition, so only the statistics vary.

:class:`Partition` holds the owner of every node and the statistics the issue asks for: edge cut (struts crossing
parts), imbalance (max / mean of the struts evaluated per part), ghost nodes per part and the bytes of U received per
step per part (48 B per ghost node).
"""
from __future__ import annotations

import ctypes
import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

__all__ = ["Partition", "partition_nodes", "partition_stats", "node_degree", "METHODS"]

METHODS = ("morton", "ptscotch")
BYTES_PER_GHOST = 6 * 8  # U (n, 6) float64 per ghost node and exchange


@dataclass(frozen=True, eq=False)
class Partition:
    """Owner rank of every node and the partition's statistics.

    part : (n,) int32, the part (rank) owning each node.
    n_parts : P.
    method : "morton" or "ptscotch" (or "given").
    edge_cut : number of struts whose two nodes lie in different parts.
    nodes_per_part : (P,) owned nodes.
    struts_per_part : (P,) struts each part evaluates (those touching an owned node; cut struts count on both sides).
    ghost_nodes_per_part : (P,) nodes a part reads but does not own (strut ends and, with ``tets``, tetrahedron
        vertices of its struts' confinement gather).
    neighbours_per_part : (P,) number of parts a part receives ghosts from.
    imbalance : max / mean of ``struts_per_part`` (1 = perfect).
    wall_s : time the partitioner took (s).
    """
    part: np.ndarray
    n_parts: int
    method: str
    edge_cut: int
    nodes_per_part: np.ndarray
    struts_per_part: np.ndarray
    ghost_nodes_per_part: np.ndarray
    neighbours_per_part: np.ndarray
    imbalance: float
    wall_s: float

    @property
    def n_struts(self) -> int:
        """Struts of the lattice (each counted once)."""
        return int((self.struts_per_part.sum() - self.edge_cut))

    @property
    def ghost_bytes_per_part(self) -> np.ndarray:
        """(P,) bytes of U each part receives per step (6 float64 per ghost node)."""
        return self.ghost_nodes_per_part.astype(np.int64) * BYTES_PER_GHOST

    def summary(self) -> dict:
        """JSON-ready statistics (the issue's ``mpi`` block without the memory)."""
        g = self.ghost_nodes_per_part
        return {"method": self.method, "ranks": int(self.n_parts), "edge_cut": int(self.edge_cut),
                "edge_cut_fraction": self.edge_cut / max(self.n_struts, 1), "imbalance": float(self.imbalance),
                "nodes_per_rank": (self.nodes_per_part.tolist() if self.n_parts <= 64
                                   else _minmeanmax(self.nodes_per_part)),
                "struts_per_rank": (self.struts_per_part.tolist() if self.n_parts <= 64
                                    else _minmeanmax(self.struts_per_part)),
                "ghost_nodes_per_rank": g.tolist() if self.n_parts <= 64 else _minmeanmax(g),
                "ghost_nodes_max": int(g.max()), "ghost_nodes_mean": float(g.mean()),
                "bytes_received_per_step_max": int(g.max()) * BYTES_PER_GHOST,
                "bytes_received_per_step_mean": float(g.mean()) * BYTES_PER_GHOST,
                "neighbours_max": int(self.neighbours_per_part.max()),
                "neighbours_mean": float(self.neighbours_per_part.mean()), "wall_s": self.wall_s}


def _minmeanmax(a):
    return {"min": int(a.min()), "mean": float(a.mean()), "max": int(a.max())}


def node_degree(struts, n_nodes) -> np.ndarray:
    """(n,) number of struts at each node."""
    s = np.asarray(struts)
    return np.bincount(s.ravel(), minlength=int(n_nodes)).astype(np.int64)


def _check(struts, n_nodes, n_parts):
    s = np.asarray(struts)
    if s.ndim != 2 or s.shape[1] != 2:
        raise ValueError(f"struts must have shape (ns, 2), got {s.shape}")
    n_parts = int(n_parts)
    if n_parts < 1:
        raise ValueError(f"n_parts = {n_parts!r} is invalid: it must be ≥ 1")
    if n_parts > n_nodes:
        raise ValueError(f"n_parts = {n_parts} is invalid: the lattice has only {n_nodes} nodes "
                         "(each part needs ≥ 1)")
    if s.size and (s.min() < 0 or s.max() >= n_nodes):
        raise ValueError(f"struts reference node {int(s.max())} (or a negative one) outside 0 … {n_nodes - 1}")
    return s, n_parts


def _morton(struts, n_nodes, n_parts):
    """Contiguous chunks of the (Morton-ordered) node numbering with equal Σ degree."""
    w = node_degree(struts, n_nodes).astype(np.float64)
    w = np.maximum(w, 1.0)                       # an isolated node still has to be owned by someone
    c = np.cumsum(w) - 0.5 * w                   # centre of each node's weight on the cumulative axis
    part = np.minimum((c * n_parts / w.sum()).astype(np.int64), n_parts - 1)
    if len(np.unique(part)) != n_parts:          # only for absurdly small lattices
        part = (np.arange(n_nodes) * n_parts // n_nodes)
    return part.astype(np.int32)


def _petsc_lib():
    """ctypes handle of the libpetsc petsc4py is linked against (to set vertex weights, which petsc4py 3.18 does
    not wrap)."""
    from petsc4py import PETSc  # noqa: F401  (loads libpetsc)
    with open("/proc/self/maps") as f:
        paths = sorted({ln.split()[-1] for ln in f if ln.split()[-1].rsplit("/", 1)[-1].startswith("libpetsc")
                        and ".so" in ln.split()[-1]})
    if not paths:
        raise RuntimeError("ptscotch vertex weights: libpetsc is not loaded in this process")
    return ctypes.CDLL(paths[0])


def _set_vertex_weights(mp, weights):
    """MatPartitioningSetVertexWeights(mp, w) with w allocated by PetscMalloc (PETSc frees it)."""
    if hasattr(mp, "setVertexWeights"):          # newer petsc4py
        mp.setVertexWeights(weights)
        return
    from petsc4py import PETSc
    lib = _petsc_lib()
    w = np.ascontiguousarray(weights, dtype=PETSc.IntType)
    nbytes = ctypes.c_size_t(w.nbytes)
    ptr = ctypes.c_void_p()
    malloc = lib.PetscMallocA
    malloc.restype = ctypes.c_int
    malloc.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p, ctypes.c_size_t,
                       ctypes.POINTER(ctypes.c_void_p)]
    err = malloc(1, 0, 0, b"csl_fem.distributed", b"partition.py", nbytes, ctypes.byref(ptr))
    if err or not ptr.value:
        raise RuntimeError(f"PetscMallocA failed (error {err})")
    ctypes.memmove(ptr, w.ctypes.data, w.nbytes)
    setw = lib.MatPartitioningSetVertexWeights
    setw.restype = ctypes.c_int
    setw.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
    err = setw(ctypes.c_void_p(mp.handle), ptr)
    if err:
        raise RuntimeError(f"MatPartitioningSetVertexWeights failed (error {err})")


def _ptscotch(struts, n_nodes, n_parts, vertex_weights=True):
    """PETSc MatPartitioning 'ptscotch' of the node graph (sequential, PETSc.COMM_SELF)."""
    if n_parts == 1:
        return np.zeros(n_nodes, dtype=np.int32)
    from petsc4py import PETSc
    s = np.asarray(struts, dtype=np.int64)
    it = PETSc.IntType
    A = sp.coo_matrix((np.ones(2 * len(s), dtype=np.float64), (np.r_[s[:, 0], s[:, 1]], np.r_[s[:, 1], s[:, 0]])),
                      shape=(n_nodes, n_nodes)).tocsr()
    A.sum_duplicates()
    A.sort_indices()
    M = PETSc.Mat().createAIJ(size=(n_nodes, n_nodes), csr=(A.indptr.astype(it), A.indices.astype(it), A.data),
                              comm=PETSc.COMM_SELF)
    M.assemble()
    mp = PETSc.MatPartitioning().create(comm=PETSc.COMM_SELF)
    prefix = "csl_fem_part_"
    mp.setOptionsPrefix(prefix)
    opts = PETSc.Options()
    opts[prefix + "mat_partitioning_nparts"] = n_parts
    try:
        try:
            mp.setType("ptscotch")
        except PETSc.Error as e:
            raise RuntimeError("method='ptscotch': this PETSc has no PT-Scotch partitioner (MatPartitioning type "
                               "'ptscotch'); use method='morton'") from e
        mp.setAdjacency(M)
        if vertex_weights:
            _set_vertex_weights(mp, np.maximum(np.diff(A.indptr), 1))
        mp.setFromOptions()
        is_ = PETSc.IS().create(comm=PETSc.COMM_SELF)
        mp.apply(is_)
        part = is_.getIndices().astype(np.int32).copy()
        is_.destroy()
    finally:
        opts.delValue(prefix + "mat_partitioning_nparts")
        mp.destroy()
        M.destroy()
    return part


def partition_stats(part, struts, n_nodes, n_parts, method="given", wall_s=0.0, tets=None, st_ptr=None,
                    st_idx=None) -> Partition:
    """Statistics of a node partition ``part`` (n,) → :class:`Partition`.

    Ghosts of a part: the non-owned ends of the struts it evaluates and, when ``tets``/``st_ptr``/``st_idx`` are
    given (confinement, eq. 12), the non-owned vertices of the tetrahedra those struts read.
    """
    s, n_parts = _check(struts, n_nodes, n_parts)
    part = np.ascontiguousarray(part, dtype=np.int32)
    if part.shape != (n_nodes,) or part.min() < 0 or part.max() >= n_parts:
        raise ValueError(f"part must be (n_nodes,) = ({n_nodes},) values in 0 … {n_parts - 1}")
    p0, p1 = part[s[:, 0]], part[s[:, 1]]
    cut = p0 != p1
    nodes = np.bincount(part, minlength=n_parts)
    struts_pp = np.bincount(p0, minlength=n_parts) + np.bincount(p1[cut], minlength=n_parts)
    # (part, node) pairs a part reads: both ends of each of its struts …
    pr = [np.r_[p0, p1[cut], p0[cut], p1], np.r_[s[:, 0], s[cut, 0], s[cut, 1], s[:, 1]]]
    if tets is not None:
        # … and the vertices of the tetrahedra of its struts: strut k is evaluated on p0[k] and (if cut) on p1[k]
        cnt = np.diff(np.asarray(st_ptr, dtype=np.int64))
        sk = np.repeat(np.arange(len(s)), cnt)
        tk = np.asarray(st_idx, dtype=np.int64)
        tv = np.asarray(tets)[tk]                                      # (pairs, 4)
        for owner, sel in ((p0[sk], slice(None)), (p1[sk], cut[sk])):
            o = owner[sel]
            pr[0] = np.r_[pr[0], np.repeat(o, 4)]
            pr[1] = np.r_[pr[1], tv[sel].ravel()]
    key = np.unique(pr[0].astype(np.int64) * n_nodes + pr[1])
    kp, kn = key // n_nodes, key % n_nodes
    ghost = part[kn] != kp
    ghosts = np.bincount(kp[ghost], minlength=n_parts)
    nb = np.unique(kp[ghost] * n_parts + part[kn[ghost]])
    neighbours = np.bincount(nb // n_parts, minlength=n_parts)
    imb = float(struts_pp.max() / struts_pp.mean())
    return Partition(part=part, n_parts=n_parts, method=method, edge_cut=int(cut.sum()), nodes_per_part=nodes,
                     struts_per_part=struts_pp, ghost_nodes_per_part=ghosts, neighbours_per_part=neighbours,
                     imbalance=imb, wall_s=float(wall_s))


def partition_nodes(model_or_struts, n_parts, method="morton", n_nodes=None, confinement=None) -> Partition:
    """Split the nodes of a lattice into ``n_parts`` parts.

    model_or_struts : a :class:`~csl_fem.lattice.model.LatticeModel` (its struts, and its tetrahedra for the ghost
        count when it uses confinement), or an (ns, 2) strut array with ``n_nodes``.
    method : "morton" (contiguous chunks of the Morton node order, equal Σ degree) or "ptscotch" (PETSc
        MatPartitioning, node graph weighted by degree).
    confinement : count the tetrahedra's vertices as ghosts (default: the model's ``use_confinement``).
    """
    if method not in METHODS:
        raise ValueError(f"method = {method!r} is invalid: use one of {METHODS}")
    tets = st_ptr = st_idx = None
    if hasattr(model_or_struts, "struts") and hasattr(model_or_struts, "x"):
        m = model_or_struts
        struts, n_nodes = m.struts, m.n_nodes
        if (m.use_confinement if confinement is None else confinement):
            tets, st_ptr, st_idx = m.tets, m.st_ptr, m.st_idx
    else:
        struts = model_or_struts
        if n_nodes is None:
            raise ValueError("n_nodes is required when a strut array is given")
    s, n_parts = _check(struts, int(n_nodes), n_parts)
    t0 = time.perf_counter()
    part = _morton(s, int(n_nodes), n_parts) if method == "morton" else _ptscotch(s, int(n_nodes), n_parts)
    wall = time.perf_counter() - t0
    if len(np.unique(part)) != n_parts:
        raise RuntimeError(f"the {method} partitioner left a part empty ({n_parts} parts, {n_nodes} nodes)")
    return partition_stats(part, s, int(n_nodes), n_parts, method=method, wall_s=wall, tets=tets, st_ptr=st_ptr,
                           st_idx=st_idx)
