"""Checks of a meso-structure's boundary: holes in its planar faces and pits. Units: mm.

The lattice's boundary triangles (``Mesostructure.boundary_tris``, tagged ``boundary_tag``) must tile every face of
the specimen: an FE part is tied to the triangles of an interface face (csl_fem.fe.master_slave), a fixture acts on
the nodes of a named face. Two defects break that (docs/speed_accuracy.md §8, "Found on the way"):

* a **hole**: a point of a planar face on no boundary triangle of that face's tag — the triangles there dip into
  the specimen (a pit) or carry another tag;
* a **pit**: a boundary triangle with a particle (an interior node, radius > 0) among its vertices: the lattice's
  surface passes through the inside of the specimen there.

:func:`face_holes` samples every planar face of a shape and reports its holes; :func:`boundary_pits` lists the pits.
"""
from __future__ import annotations

import numpy as np

__all__ = ["face_holes", "boundary_pits", "point_triangle_distance"]


def point_triangle_distance(p, a, b, c):
    """Distance [mm] from points p (m, 3) to triangles (a, b, c) (each (m, 3)), row by row (closest point on the
    triangle: its plane inside, its nearest edge outside)."""
    p, a, b, c = (np.asarray(v, float) for v in (p, a, b, c))
    ab, ac, ap = b - a, c - a, p - a
    n = np.cross(ab, ac)
    n2 = np.einsum("ij,ij->i", n, n)
    d00, d01, d11 = (np.einsum("ij,ij->i", u, v) for u, v in ((ab, ab), (ab, ac), (ac, ac)))
    d20, d21 = np.einsum("ij,ij->i", ap, ab), np.einsum("ij,ij->i", ap, ac)
    den = d00 * d11 - d01 * d01
    with np.errstate(divide="ignore", invalid="ignore"):
        v = (d11 * d20 - d01 * d21) / den
        w = (d00 * d21 - d01 * d20) / den
        inside = (v >= 0) & (w >= 0) & (v + w <= 1) & (n2 > 0)
        d_plane = np.abs(np.einsum("ij,ij->i", ap, n)) / np.sqrt(n2)

    def seg(x, y):
        e = y - x
        ee = np.maximum(np.einsum("ij,ij->i", e, e), 1e-300)
        t = np.clip(np.einsum("ij,ij->i", p - x, e) / ee, 0.0, 1.0)
        return np.linalg.norm(p - (x + t[:, None] * e), axis=1)
    d_edge = np.minimum(np.minimum(seg(a, b), seg(b, c)), seg(c, a))
    return np.where(inside, d_plane, d_edge)


def _distance_to_triangles(P, T):
    """Distance [mm] of each point P (k, 3) to the nearest triangle of T (m, 3, 3) (∞ if m = 0)."""
    from scipy.spatial import cKDTree
    best = np.full(len(P), np.inf)
    if len(T) == 0 or len(P) == 0:
        return best
    C = T.mean(axis=1)
    r = float(np.linalg.norm(T - C[:, None], axis=2).max())
    lists = cKDTree(C).query_ball_point(P, r * (1 + 1e-9) + 1e-12)
    cnt = np.fromiter((len(q) for q in lists), dtype=np.int64, count=len(lists))
    if cnt.sum() == 0:
        return best
    pi = np.repeat(np.arange(len(P)), cnt)
    ti = np.concatenate([np.asarray(q, dtype=np.int64) for q in lists if len(q)])
    d = point_triangle_distance(P[pi], T[ti, 0], T[ti, 1], T[ti, 2])
    np.minimum.at(best, pi, d)
    return best


def face_holes(meso, shape, n_samples=4000, seed=0, tol=None, faces=None):
    """Sample every planar face of ``shape`` and find the points on no boundary triangle of ``meso`` (mm).

    Each face feature of ``shape.features(spacing)`` (spacing: the meso-structure's surface-node spacing) whose
    sampled points lie on one plane gets ``n_samples`` uniform points (``numpy`` seed ``seed``). A point is a
    *hole* when its distance to the nearest boundary triangle exceeds ``tol`` (default 10⁻⁶ × the specimen's
    diagonal + 10⁻⁹ mm: the triangles of a planar face lie on it to round-off), a *tag hole* when its distance
    to the nearest triangle of the tag the shape gives that point (``shape.classify`` of a point-sized
    triangle) exceeds ``tol`` — what a tie to that face sees. ``faces``: names of the faces to check (default all).

    Two findings are not defects: on a planar face with a curved outline (a cylinder's end) the samples within
    the chord error of the rim are holes (the lattice's face is a polygon); on a named face with ``within`` the
    samples next to the selection's edge are tag holes (a triangle carries the tag of its centroid).

    Returns one dict per planar face: ``face`` (name), ``tag``, ``area_mm2``, ``samples``, ``holes``,
    ``tag_holes``, ``max_gap_mm`` (largest distance of a sample to the triangles of its tag), ``hole_lo``/``hole_hi``
    (the bounding box of the tag holes [mm], None if none).
    """
    if not (isinstance(n_samples, (int, np.integer)) and n_samples >= 1):
        raise ValueError(f"n_samples = {n_samples!r} is invalid: it must be an integer ≥ 1")
    lo, hi = (np.asarray(v, float) for v in shape.bounds())
    diag = float(np.linalg.norm(hi - lo))
    tol = 1e-6 * diag + 1e-9 if tol is None else float(tol)
    if not (tol >= 0):
        raise ValueError(f"tol = {tol!r} is invalid: it must be ≥ 0 mm")
    names = tuple(meso.face_names)
    if faces is not None:
        faces = (faces,) if isinstance(faces, str) else tuple(faces)
        unknown = [f for f in faces if f not in names]
        if unknown:
            raise ValueError(f"faces = {list(faces)!r} is invalid: {unknown} are not faces of the meso-structure "
                             f"(valid: {list(names)})")
    spacing = float(meso.meta.get("surface_spacing_mm", 0.05 * diag))
    rng = np.random.default_rng(seed)
    T = meso.x[meso.boundary_tris]
    tags = np.asarray(meso.boundary_tag)
    out = []
    for f in shape.features(spacing):
        if f.kind != "face" or f.measure <= 0:
            continue
        if faces is not None and not (0 <= f.tag < len(names) and names[f.tag] in faces):
            continue
        P = np.asarray(f.sample(rng, int(n_samples)), float)
        if len(P) >= 3:
            c = P - P.mean(axis=0)
            if np.linalg.svd(c, compute_uv=False)[-1] / np.sqrt(len(P)) > 1e-9 * diag:
                continue                       # curved: its triangles are chords, not on it
        d_any = _distance_to_triangles(P, T)
        want = np.asarray(shape.classify(np.repeat(P[:, None, :], 3, axis=1)), dtype=np.int64)
        d_tag = np.full(len(P), np.inf)
        for t in np.unique(want):
            m = want == t
            d_tag[m] = _distance_to_triangles(P[m], T[tags == t])
        bad = d_tag > tol
        out.append({"face": names[f.tag] if 0 <= f.tag < len(names) else str(f.tag), "tag": int(f.tag),
                    "area_mm2": float(f.measure), "samples": int(len(P)), "holes": int(np.sum(d_any > tol)),
                    "tag_holes": int(bad.sum()), "max_gap_mm": float(d_tag.max()),
                    "hole_lo": P[bad].min(axis=0).tolist() if bad.any() else None,
                    "hole_hi": P[bad].max(axis=0).tolist() if bad.any() else None})
    return out


def boundary_pits(meso):
    """Indices of the boundary triangles with a particle (radius > 0) among their vertices: the lattice's surface
    passes through the specimen's inside there (a pit). A pit between surface nodes of two faces (a dent along an
    edge) has no particle vertex: :func:`face_holes` and the lattice's volume (Σ ``tet_volume`` against the
    shape's) find every pit of a planar face."""
    return np.flatnonzero(np.any(meso.radius[meso.boundary_tris] > 0, axis=1))
