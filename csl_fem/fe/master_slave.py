"""Master–slave ties between FE interface nodes (slaves) and lattice surface triangles — eqs. (18)–(20).

Units: coordinates and distances in mm, displacements in mm, forces in N, stiffness bounds in N/mm.

Each slave S (an FE interface node) lies in a lattice surface triangle of three nodes (masters);
with the triangle's linear shape functions (barycentric coordinates) φ_1, φ_2, φ_3:

    u_S = Φ u_M = Σ_i φ_i u_Mi                        (18)
    P_M = P̂_M + Φᵀ P̂_S,  i.e.  P_Mi += φ_i P̂_S         (20)  (virtual work (19) preserved)

Only the translations of the lattice nodes are tied (their rotations are free).  The ties are stored
as flat CSR-like arrays (:class:`MasterSlaveTies`); :func:`slave_displacements` and
:func:`scatter_to_masters` are Numba kernels (NumPy fallback without Numba), race-free: the scatter is a
*gather by master* over the transposed index (each master is written by exactly one loop iteration).

Per-step use with a condensed FE region (:mod:`csl_fem.fe.condensation`)::

    U3 = slave_displacements(ties, u_lattice)            # (n3_nodes, 3) = Φ u_M
    P3 = op.interface_forces(U1, U3)                      # internal force of the FE region [N]
    scatter_to_masters(ties, P3, f_ext_lattice, scale=-1.0)   # masters receive −Φᵀ P3 (external)
"""
from __future__ import annotations

import dataclasses
import typing

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["MasterSlaveTies", "build_ties", "slave_displacements", "scatter_to_masters",
           "master_stiffness_bounds", "point_triangle_distance", "HAVE_NUMBA"]

try:  # pragma: no cover - depends on the installation
    import numba as _nb
    HAVE_NUMBA = True
    _prange = _nb.prange
    from csl_fem.jit import twins
except Exception:  # pragma: no cover
    _nb = None
    HAVE_NUMBA = False
    _prange = range


@dataclasses.dataclass(frozen=True, eq=False)
class MasterSlaveTies:
    """Flat (CSR-like) master–slave ties.

    Entries e of slave s are ``offsets[s] : offsets[s+1]``: master node ``masters[e]`` with coefficient
    ``coeffs[e]`` (φ, dimensionless); ``slaves[e] = s``.  Transposed (gather-by-master) index: master
    ``master_ids[i]`` owns entries ``master_entries[master_offsets[i] : master_offsets[i+1]]``.

    Attributes:
        n_nodes: number of lattice nodes (rows of the nodal arrays).
        triangles: (k,) index of each slave's containing triangle (into the ``T`` given).
        distances: (k,) signed out-of-plane distance of each slave from its triangle [mm].
    """

    n_nodes: int
    slaves: np.ndarray
    masters: np.ndarray
    coeffs: np.ndarray
    offsets: np.ndarray
    triangles: np.ndarray
    distances: np.ndarray
    master_ids: np.ndarray
    master_offsets: np.ndarray
    master_entries: np.ndarray

    @property
    def n_slaves(self) -> int:
        return int(self.offsets.size - 1)

    def phi(self):
        """Φ as a scipy CSR matrix (k × n_nodes), the same for each displacement component."""
        import scipy.sparse as sp
        return sp.csr_matrix((self.coeffs, self.masters, self.offsets), shape=(self.n_slaves, self.n_nodes))


# ------------------------------------------------------------------------------------------ geometry
def _tri_frames(X: np.ndarray, T: np.ndarray):
    P0 = X[T[:, 0]]
    e1 = X[T[:, 1]] - P0
    e2 = X[T[:, 2]] - P0
    n = np.cross(e1, e2)
    a2 = np.linalg.norm(n, axis=1)
    return P0, e1, e2, n, a2


def _barycentric(Yp, P0, e1, e2, n, a2):
    """Barycentric coordinates (λ0, λ1, λ2) of the projection of Yp on each triangle plane, and the
    signed out-of-plane distance (arrays over pairs)."""
    d = Yp - P0
    a11 = np.einsum("ij,ij->i", e1, e1)
    a12 = np.einsum("ij,ij->i", e1, e2)
    a22 = np.einsum("ij,ij->i", e2, e2)
    b1 = np.einsum("ij,ij->i", e1, d)
    b2 = np.einsum("ij,ij->i", e2, d)
    det = a11 * a22 - a12 * a12
    l1 = (a22 * b1 - a12 * b2) / det
    l2 = (a11 * b2 - a12 * b1) / det
    lam = np.stack([1.0 - l1 - l2, l1, l2], axis=1)
    dist = np.einsum("ij,ij->i", d, n) / a2
    return lam, dist


def _point_segment_dist(p, a, b):
    ab = b - a
    t = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-300), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


def point_triangle_distance(p: np.ndarray, X: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Exact Euclidean distances [mm] from point ``p`` (3,) to the triangles ``X[T]`` (m,)."""
    T = np.asarray(T, dtype=np.int64).reshape(-1, 3)
    P0, e1, e2, n, a2 = _tri_frames(X, T)
    pp = np.broadcast_to(np.asarray(p, dtype=float), P0.shape)
    lam, dist = _barycentric(pp, P0, e1, e2, n, a2)
    inside = np.all(lam >= 0.0, axis=1)
    A, B, C = X[T[:, 0]], X[T[:, 1]], X[T[:, 2]]
    edge = np.minimum(np.minimum(_point_segment_dist(pp, A, B), _point_segment_dist(pp, B, C)),
                      _point_segment_dist(pp, C, A))
    return np.where(inside, np.abs(dist), edge)


def build_ties(X: np.ndarray, T: np.ndarray, Y: np.ndarray, *, triangle_tags: typing.Optional[np.ndarray] = None,
               slave_tags: typing.Optional[np.ndarray] = None, dist_tol: typing.Optional[float] = None,
               bary_tol: float = 1e-6, batch: int = 20000, outside: str = "raise") -> MasterSlaveTies:
    """Find the containing lattice surface triangle of every slave and its barycentric weights.

    Args:
        X: (n, 3) lattice node coordinates [mm].
        T: (m, 3) int node indices of the lattice surface triangles.
        Y: (k, 3) slave (FE interface node) coordinates [mm].
        triangle_tags, slave_tags: optional (m,) and (k,) int face tags; slave s is searched only among
            the triangles with ``triangle_tags == slave_tags[s]`` (both or neither must be given).
        dist_tol: admissible |out-of-plane distance| [mm] (default 1e-6 × the median triangle size).
        bary_tol: admissible negative barycentric coordinate (slaves on edges / at the border).
        batch: slaves processed per vectorised batch (memory bound).
        outside: ``"raise"`` (default) — a slave outside every triangle is an error; ``"skip"`` — only locate:
            return ``(triangle, λ, distance)`` arrays with triangle = −1 for the slaves outside (used to find which
            points of a face an FE interface patch covers).

    Candidates: all triangles whose centroid lies within (max triangle radius)(1 + 2 bary_tol) + dist_tol
    of the slave (scipy cKDTree ball query — complete, not just the nearest centroids); exact test on
    each; the most interior admissible triangle wins (largest min λ, then smallest distance).

    Raises:
        ValueError: a slave outside every admissible triangle — names the slave index, its coordinates and
            its exact distance to the nearest (same-tag) triangle.
    """
    if outside not in ("raise", "skip"):
        raise ValueError(f"outside = {outside!r} is invalid: use 'raise' or 'skip'")
    X = np.ascontiguousarray(X, dtype=np.float64).reshape(-1, 3)
    T = np.ascontiguousarray(T, dtype=np.int64).reshape(-1, 3)
    Y = np.ascontiguousarray(Y, dtype=np.float64).reshape(-1, 3)
    n, m, k = len(X), len(T), len(Y)
    if m == 0:
        raise ValueError("no lattice surface triangles given")
    if T.min() < 0 or T.max() >= n:
        raise ValueError(f"triangle node indices must lie in [0, {n})")
    if (triangle_tags is None) != (slave_tags is None):
        raise ValueError("give both triangle_tags and slave_tags, or neither")
    if triangle_tags is None:
        ttag = np.zeros(m, dtype=np.int64)
        stag = np.zeros(k, dtype=np.int64)
    else:
        ttag = np.asarray(triangle_tags, dtype=np.int64).ravel()
        stag = np.asarray(slave_tags, dtype=np.int64).ravel()
        if ttag.size != m or stag.size != k:
            raise ValueError("triangle_tags must have m entries and slave_tags k entries")
    P0, e1, e2, nrm, a2 = _tri_frames(X, T)
    size = np.sqrt(a2)
    ok_tri = size > 1e-12 * max(float(np.median(size)), 1e-300)
    if dist_tol is None:
        dist_tol = 1e-6 * float(np.median(size[ok_tri])) if ok_tri.any() else 0.0
    dist_tol = float(dist_tol)
    C = (X[T[:, 0]] + X[T[:, 1]] + X[T[:, 2]]) / 3.0
    rad = np.max(np.linalg.norm(X[T] - C[:, None, :], axis=2), axis=1)

    best_tri = np.full(k, -1, dtype=np.int64)
    best_lam = np.zeros((k, 3))
    best_dist = np.zeros(k)
    for tg in np.unique(stag):
        tri_ids = np.flatnonzero((ttag == tg) & ok_tri)
        sl_ids = np.flatnonzero(stag == tg)
        if tri_ids.size == 0:
            continue
        tree = cKDTree(C[tri_ids])
        R = float(rad[tri_ids].max()) * (1.0 + 2.0 * bary_tol) + dist_tol
        for b0 in range(0, sl_ids.size, batch):
            ss = sl_ids[b0:b0 + batch]
            cand = tree.query_ball_point(Y[ss], R)
            cnt = np.fromiter((len(c) for c in cand), dtype=np.int64, count=len(cand))
            if cnt.sum() == 0:
                continue
            ps = np.repeat(ss, cnt)
            pt = tri_ids[np.concatenate([np.asarray(c, dtype=np.int64) for c in cand if len(c)])]
            lam, dist = _barycentric(Y[ps], P0[pt], e1[pt], e2[pt], nrm[pt], a2[pt])
            lmin = lam.min(axis=1)
            adm = (lmin >= -bary_tol) & (np.abs(dist) <= dist_tol)
            if not adm.any():
                continue
            ps, pt, lam, dist, lmin = ps[adm], pt[adm], lam[adm], dist[adm], lmin[adm]
            # best per slave: sort by (slave, -lmin, |dist|), take the first of each slave
            o = np.lexsort((np.abs(dist), -lmin, ps))
            first = np.ones(o.size, dtype=bool)
            first[1:] = ps[o][1:] != ps[o][:-1]
            sel = o[first]
            best_tri[ps[sel]] = pt[sel]
            best_lam[ps[sel]] = lam[sel]
            best_dist[ps[sel]] = dist[sel]

    if outside == "skip":
        return best_tri, best_lam, best_dist
    bad = np.flatnonzero(best_tri < 0)
    if bad.size:
        s = int(bad[0])
        tri_ids = np.flatnonzero((ttag == stag[s]) & ok_tri)
        if tri_ids.size:
            dd = point_triangle_distance(Y[s], X, T[tri_ids])
            j = int(np.argmin(dd))
            near = f"distance to the nearest triangle {dd[j]:.6g} mm (triangle {int(tri_ids[j])})"
        else:
            near = "no triangle carries its tag"
        tagmsg = f" with tag {int(stag[s])}" if triangle_tags is not None else ""
        raise ValueError(
            f"slave {s} at ({Y[s, 0]:.6g}, {Y[s, 1]:.6g}, {Y[s, 2]:.6g}) mm lies outside every lattice surface "
            f"triangle{tagmsg}: {near}; tolerances dist_tol = {dist_tol:.3g} mm, bary_tol = {bary_tol:.3g} "
            f"({bad.size} of {k} slaves unresolved)")

    offsets = 3 * np.arange(k + 1, dtype=np.int64)
    masters = T[best_tri].ravel().astype(np.int64)
    coeffs = best_lam.ravel().astype(np.float64)
    slaves = np.repeat(np.arange(k, dtype=np.int64), 3)
    order = np.argsort(masters, kind="stable")
    mids, counts = np.unique(masters[order], return_counts=True)
    moff = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    return MasterSlaveTies(n_nodes=n, slaves=slaves, masters=masters, coeffs=coeffs, offsets=offsets,
                           triangles=best_tri, distances=best_dist, master_ids=mids.astype(np.int64),
                           master_offsets=moff, master_entries=order.astype(np.int64))


# ------------------------------------------------------------------------------------------- kernels
def _interp_py(offsets, masters, coeffs, u, out):
    k = offsets.size - 1
    idx = np.repeat(np.arange(k), np.diff(offsets))
    out[:] = 0.0
    np.add.at(out, idx, coeffs[:, None] * u[masters, :3])


def _gather_py(master_ids, master_offsets, master_entries, slaves, coeffs, P_S, P, scale):
    e = master_entries
    owner = np.repeat(np.arange(master_ids.size), np.diff(master_offsets))
    acc = np.zeros((master_ids.size, 3))
    np.add.at(acc, owner, coeffs[e][:, None] * P_S[slaves[e]])
    P[master_ids, :3] += scale * acc


#: interfaces with fewer slaves than this use the serial compilation of the kernels: a parallel region pays a
#: thread launch + barrier per call that dominates small interfaces and stalls when the cores are shared
PARALLEL_MIN_SLAVES = 50000


def _interp_kernel(offsets, masters, coeffs, u, out):  # pragma: no cover - compiled
    """out[s] = Σ_e coeffs[e] u[masters[e], :3] over the entries of slave s (u_S = Φ u_M)."""
    k = offsets.size - 1
    for s in _prange(k):
        a0 = 0.0
        a1 = 0.0
        a2 = 0.0
        for e in range(offsets[s], offsets[s + 1]):
            m = masters[e]
            c = coeffs[e]
            a0 += c * u[m, 0]
            a1 += c * u[m, 1]
            a2 += c * u[m, 2]
        out[s, 0] = a0
        out[s, 1] = a1
        out[s, 2] = a2


def _gather_kernel(master_ids, master_offsets, master_entries, slaves, coeffs, P_S, P, scale):  # pragma: no cover
    """P[m, :3] += scale Σ φ P_S over the entries of master m (gather by master: race-free)."""
    for i in _prange(master_ids.size):
        a0 = 0.0
        a1 = 0.0
        a2 = 0.0
        for j in range(master_offsets[i], master_offsets[i + 1]):
            e = master_entries[j]
            s = slaves[e]
            c = coeffs[e]
            a0 += c * P_S[s, 0]
            a1 += c * P_S[s, 1]
            a2 += c * P_S[s, 2]
        m = master_ids[i]
        P[m, 0] += scale * a0
        P[m, 1] += scale * a1
        P[m, 2] += scale * a2


if HAVE_NUMBA:  # pragma: no branch
    # one source, two compilations: prange runs as range in the serial one
    # (csl_fem.jit.twins: each compilation with its own cache entry)
    _interp_serial, _interp_nb = twins(_interp_kernel, cache=True)
    _gather_serial, _gather_nb = twins(_gather_kernel, cache=True)


def slave_displacements(ties: MasterSlaveTies, u_nodes: np.ndarray, out: typing.Optional[np.ndarray] = None,
                        use_numba: bool = True) -> np.ndarray:
    """u_S = Φ u_M [mm], eq. (18).

    Args:
        u_nodes: (n_nodes, d≥3) lattice nodal DOFs; the first three columns (translations) are used.
        out: optional (k, 3) output array.
    Returns:
        (k, 3) slave displacements.
    """
    u = np.asarray(u_nodes, dtype=np.float64)
    if u.ndim != 2 or u.shape[0] != ties.n_nodes or u.shape[1] < 3:
        raise ValueError(f"u_nodes must have shape ({ties.n_nodes}, >=3), got {u.shape}")
    if out is None:
        out = np.empty((ties.n_slaves, 3))
    if HAVE_NUMBA and use_numba:
        kern = _interp_nb if ties.n_slaves >= PARALLEL_MIN_SLAVES else _interp_serial
        kern(ties.offsets, ties.masters, ties.coeffs, u, out)
    else:
        _interp_py(ties.offsets, ties.masters, ties.coeffs, u, out)
    return out


def scatter_to_masters(ties: MasterSlaveTies, P_S: np.ndarray, P_nodes: np.ndarray, scale: float = 1.0,
                       use_numba: bool = True) -> np.ndarray:
    """P_M += scale · Φᵀ P_S [N] (eq. (20)), in place, race-free (gather by master).

    Args:
        P_S: (k, 3) or (3k,) slave forces (e.g. P_3 of the condensed FE region).
        P_nodes: (n_nodes, d≥3) float64 lattice nodal force array, columns 0..2 updated in place.
        scale: e.g. −1 to add −Φᵀ P_3 to an *external* force array (P_3 being the FE internal force).
    Returns:
        ``P_nodes``.
    """
    ps = np.ascontiguousarray(P_S, dtype=np.float64).reshape(-1, 3)
    if ps.shape[0] != ties.n_slaves:
        raise ValueError(f"P_S must hold {ties.n_slaves} slave force vectors, got {ps.shape[0]}")
    if not (isinstance(P_nodes, np.ndarray) and P_nodes.dtype == np.float64 and P_nodes.ndim == 2
            and P_nodes.shape[0] == ties.n_nodes and P_nodes.shape[1] >= 3):
        raise ValueError(f"P_nodes must be a float64 array of shape ({ties.n_nodes}, >=3)")
    if HAVE_NUMBA and use_numba:
        kern = _gather_nb if ties.n_slaves >= PARALLEL_MIN_SLAVES else _gather_serial
        kern(ties.master_ids, ties.master_offsets, ties.master_entries, ties.slaves, ties.coeffs, ps,
                   P_nodes, float(scale))
    else:
        _gather_py(ties.master_ids, ties.master_offsets, ties.master_entries, ties.slaves, ties.coeffs, ps,
                   P_nodes, float(scale))
    return P_nodes


def master_stiffness_bounds(ties: MasterSlaveTies, slave_dof_bounds: np.ndarray) -> np.ndarray:
    """Gershgorin bounds [N/mm] of ΦᵀA_33Φ per lattice node and component, (n_nodes, 3).

    ``slave_dof_bounds`` are the row sums Σ_j |A33_ij| per slave DOF
    (:meth:`CondensedOperator.stiffness_bounds`, (3k,) or (k, 3)).  Row I of ΦᵀAΦ satisfies
    Σ_J |(ΦᵀAΦ)_IJ| ≤ Σ_s |φ_sI| r_s · max_t Σ_J |φ_tJ|; the last factor is 1 unless some barycentric
    coordinate is slightly negative (within ``bary_tol``).  Add the result to the lattice node's own
    Gershgorin sum before computing Δt ≤ 2/ω_max.
    """
    r = np.asarray(slave_dof_bounds, dtype=np.float64).reshape(-1, 3)
    if r.shape[0] != ties.n_slaves:
        raise ValueError("slave_dof_bounds must hold 3 values per slave")
    absc = np.abs(ties.coeffs)
    rowsum = np.add.reduceat(absc, ties.offsets[:-1]) if absc.size else np.zeros(0)
    factor = float(rowsum.max()) if rowsum.size else 1.0
    out = np.zeros((ties.n_nodes, 3))
    np.add.at(out, ties.masters, absc[:, None] * r[ties.slaves])
    return factor * out
