"""Space-filling-curve numbering of nodes and tetrahedra (memory locality of the explicit step).

The lattice kernels gather per strut from the two end nodes and from the 5–6 tetrahedra that share the
strut (confinement, eq. 12), and per node from its struts. With nodes numbered in placement order (particles
largest first, i.e. randomly in space) these gathers hit memory at random. Numbering the nodes and the
tetrahedra along a Morton (Z-order) curve of their positions makes neighbours in space neighbours in memory;
the struts, the unique Delaunay edges sorted by (i, j), then inherit the order of their first node.
Measured on the 100 mm cube (107 351 struts, 1 thread): `strut_step` −26…−39 %, the force evaluation −17…−29 %
(docs/performance.md, "Confinement and data locality"). The numbering does not change the physics: the same
seed gives the same particles, struts and facets, only listed in another order.

Units: mm.
"""
from __future__ import annotations

import numpy as np

__all__ = ["morton_keys", "spatial_order"]

_BITS = 21  # 3 × 21 = 63 bits in a uint64


def _spread3(v: np.ndarray) -> np.ndarray:
    """Insert two zero bits between the low 21 bits of each uint64 (the classic magic-number spread)."""
    v = v & np.uint64(0x1FFFFF)
    v = (v | (v << np.uint64(32))) & np.uint64(0x1F00000000FFFF)
    v = (v | (v << np.uint64(16))) & np.uint64(0x1F0000FF0000FF)
    v = (v | (v << np.uint64(8))) & np.uint64(0x100F00F00F00F00F)
    v = (v | (v << np.uint64(4))) & np.uint64(0x10C30C30C30C30C3)
    v = (v | (v << np.uint64(2))) & np.uint64(0x1249249249249249)
    return v


def morton_keys(points: np.ndarray, lo=None, hi=None) -> np.ndarray:
    """Morton (Z-order) keys, uint64, of points (n, 3) [mm] quantised on a 2²¹ grid over [lo, hi]
    (default: the points' bounding box)."""
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"morton_keys: points must have shape (n, 3), got {p.shape}")
    if len(p) == 0:
        return np.zeros(0, dtype=np.uint64)
    lo = p.min(axis=0) if lo is None else np.asarray(lo, dtype=np.float64)
    hi = p.max(axis=0) if hi is None else np.asarray(hi, dtype=np.float64)
    span = np.where(hi - lo > 0.0, hi - lo, 1.0)
    q = np.clip((p - lo) / span, 0.0, 1.0) * float(2 ** _BITS - 1)
    q = q.astype(np.uint64)
    return _spread3(q[:, 0]) | (_spread3(q[:, 1]) << np.uint64(1)) | (_spread3(q[:, 2]) << np.uint64(2))


def spatial_order(points: np.ndarray, lo=None, hi=None) -> np.ndarray:
    """Permutation (int64) that lists the points along the Morton curve; stable, so equal keys keep
    their order and the result is deterministic."""
    return np.argsort(morton_keys(points, lo, hi), kind="stable").astype(np.int64)
