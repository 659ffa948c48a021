"""Delaunay lattice and the paper's dual tessellation (Section 2, Figs. 2–5; Section 3, Fig. 5).

Units: N, mm, s, tonne (lengths in mm, areas mm², volumes mm³).

Pipeline (all arrays, no per-strut Python loops):

1. Delaunay tetrahedralisation of all nodes (scipy.spatial.Delaunay = Qhull, the paper's ref. [2]);
   tetrahedra are oriented positively; near-zero-volume ones (|V| < ``degenerate_tol`` · ℓ̄³) are
   removed and counted; tetrahedra overlapping a void of a non-convex specimen are removed
   (``shape.tets_in_void``) so no strut crosses a notch.
   **Disconnected parts** (lattice islands of a zone, docs/scenes.md): the Delaunay of all nodes also spans the
   gap between two parts, and its empty-sphere test there sees the nodes of the other part, so the tetrahedra
   that fill a part next to a gap are not the Delaunay of the part's own nodes. Removing the gap's (void)
   tetrahedra can then expose an interior node: a *pit*, boundary triangles through a particle a few mm
   inside a planar face, which leaves a hole in the face (an interface face that then cannot be tied to the
   FE mesh). A part with such a triangle — a face of a removed tetrahedron that joins it to another part,
   not lying on the specimen's surface — is tessellated again from its own nodes alone
   (:func:`_parts_to_retessellate`); the other parts keep their tetrahedra (bit for bit: a part without a
   pit already has its own Delaunay tetrahedra). A connected specimen is never re-tessellated.
2. Struts = Delaunay edges: ℓ, n = (x_j − x_i)/ℓ, ℓ_a = R_i + R_j, ℓ_m = ℓ − ℓ_a (Section 3, eq. 4ff).
3. Characteristic points (Section 2, Fig. 3): M_ij = x_i + n(R_i + ℓ_m/2) (mid-point of the matrix part);
   g_ijk = centroid of face ijk minus its three circular sectors (sector at i: radius R_i, angle θ_i,
   area θR²/2, centroid 4R sin(θ/2)/(3θ) along the bisector); G_ijkl = centroid of the tetrahedron minus
   its four spherical sectors (solid angle Ω_i, volume Ω_i R_i³/3, centroid x_i + 3R_i/(4Ω_i) ∫û dΩ with
   ∫û dΩ = ½ Σ_edges θ_e ν_e over the spherical triangle's arcs).
   Fallback (documented in docs/geometry.md): when the sectors take more than 1 − ``min_remaining``
   of a face (tetrahedron) — big spheres sticking out of a thin simplex — or the computed point falls
   outside its simplex, g (G) is the plain centroid; such cases are counted.
4. Contact area of strut ij in tetrahedron ijkl: triangles (M_ij, g_ijk, G_ijkl) and (M_ij, g_ijl, G_ijkl),
   oriented from i to j. Projection on the plane through M_ij orthogonal to n (Fig. 5b) gives the
   projected area A_p (sum of signed projected triangle areas) and the contact point C (centroid of the
   projected area); A_raw = sum of unprojected triangle areas ≥ A_p.
5. Cells: the tessellation splits each tetrahedron into four parts, one per vertex; the part of vertex a
   is the cone from G over its three quadrilaterals (x_a, M_ab, g_abc, M_ac) on the tetrahedron's faces,
   i.e. 6 signed sub-tetrahedra. The four parts sum to the tetrahedron's volume exactly (the quads tile
   the faces), and cell volumes sum to the lattice volume. The same sub-tetrahedra give each cell's
   second moment about its node, from which the rotational inertia tensor per unit density follows.
"""
from __future__ import annotations

import numba
import numpy as np
from scipy.spatial import Delaunay

from .ordering import spatial_order

# local edges of a tetrahedron (i, j) and the other two vertices (k, l)
EDGES = np.array([[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]], dtype=np.int64)
EDGE_OTHERS = np.array([[2, 3], [1, 3], [1, 2], [0, 3], [0, 2], [0, 1]], dtype=np.int64)
# face opposite vertex f, outward-oriented for a positively oriented tetrahedron
FACES_OUT = np.array([[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]], dtype=np.int64)


# -----------------------------------------------------------------------------------------------
# small vector helpers (numba)
# -----------------------------------------------------------------------------------------------
@numba.njit(cache=True, inline="always")
def _cross(a0, a1, a2, b0, b1, b2):
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@numba.njit(cache=True)
def _det3(a, b, c):
    return (a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0])
            + a[2] * (b[0] * c[1] - b[1] * c[0]))


@numba.njit(cache=True, inline="always")
def _det9(a0, a1, a2, b0, b1, b2, c0, c1, c2):
    return a0 * (b1 * c2 - b2 * c1) - a1 * (b0 * c2 - b2 * c0) + a2 * (b0 * c1 - b1 * c0)


@numba.njit(cache=True)
def _face_points(X, R, tets, min_remaining, g_out):
    """g (centroid of the face minus its circular sectors) for the face opposite each vertex.

    Returns the number of faces that used the centroid fallback.
    """
    nfall = 0
    A = np.empty(3)
    B = np.empty(3)
    C = np.empty(3)
    for t in range(tets.shape[0]):
        for f in range(4):
            ids = FACES_OUT[f]
            for d in range(3):
                A[d] = X[tets[t, ids[0]], d]
                B[d] = X[tets[t, ids[1]], d]
                C[d] = X[tets[t, ids[2]], d]
            cx, cy, cz = _cross(B[0] - A[0], B[1] - A[1], B[2] - A[2], C[0] - A[0], C[1] - A[1], C[2] - A[2])
            area = 0.5 * np.sqrt(cx * cx + cy * cy + cz * cz)
            sx = area * (A[0] + B[0] + C[0]) / 3.0
            sy = area * (A[1] + B[1] + C[1]) / 3.0
            sz = area * (A[2] + B[2] + C[2]) / 3.0
            rem = area
            for v in range(3):
                r = R[tets[t, ids[v]]]
                if r <= 0.0:
                    continue
                P = A if v == 0 else (B if v == 1 else C)
                Q = B if v == 0 else (C if v == 1 else A)
                S = C if v == 0 else (A if v == 1 else B)
                ux, uy, uz = Q[0] - P[0], Q[1] - P[1], Q[2] - P[2]
                wx, wy, wz = S[0] - P[0], S[1] - P[1], S[2] - P[2]
                lu = np.sqrt(ux * ux + uy * uy + uz * uz)
                lw = np.sqrt(wx * wx + wy * wy + wz * wz)
                ux, uy, uz = ux / lu, uy / lu, uz / lu
                wx, wy, wz = wx / lw, wy / lw, wz / lw
                cth = min(1.0, max(-1.0, ux * wx + uy * wy + uz * wz))
                th = np.arccos(cth)
                bx, by, bz = ux + wx, uy + wy, uz + wz
                lb = np.sqrt(bx * bx + by * by + bz * bz)
                a_s = 0.5 * th * r * r
                dist = 4.0 * r * np.sin(0.5 * th) / (3.0 * th) if th > 1e-12 else 2.0 * r / 3.0
                sx -= a_s * (P[0] + dist * bx / lb)
                sy -= a_s * (P[1] + dist * by / lb)
                sz -= a_s * (P[2] + dist * bz / lb)
                rem -= a_s
            use_fallback = rem < min_remaining * area
            if not use_fallback:
                gx, gy, gz = sx / rem, sy / rem, sz / rem
                # inside-triangle check by barycentric coordinates (in the face plane)
                n2 = cx * cx + cy * cy + cz * cz
                for v in range(3):
                    P = A if v == 0 else (B if v == 1 else C)
                    Q = B if v == 0 else (C if v == 1 else A)
                    ex, ey, ez = _cross(Q[0] - P[0], Q[1] - P[1], Q[2] - P[2], gx - P[0], gy - P[1], gz - P[2])
                    if (ex * cx + ey * cy + ez * cz) / n2 < -1e-12:
                        use_fallback = True
            if use_fallback:
                nfall += 1
                gx = (A[0] + B[0] + C[0]) / 3.0
                gy = (A[1] + B[1] + C[1]) / 3.0
                gz = (A[2] + B[2] + C[2]) / 3.0
            g_out[t, f, 0] = gx
            g_out[t, f, 1] = gy
            g_out[t, f, 2] = gz
    return nfall


@numba.njit(cache=True)
def _tet_points(X, R, tets, vol, min_remaining, G_out):
    """G (centroid of the tetrahedron minus its four spherical sectors). Returns the fallback count."""
    nfall = 0
    P = np.empty((4, 3))
    U = np.empty((3, 3))
    s = np.zeros(3)
    for t in range(tets.shape[0]):
        for v in range(4):
            for d in range(3):
                P[v, d] = X[tets[t, v], d]
        V = vol[t]
        for d in range(3):
            s[d] = V * 0.25 * (P[0, d] + P[1, d] + P[2, d] + P[3, d])
        rem = V
        for v in range(4):
            r = R[tets[t, v]]
            if r <= 0.0:
                continue
            k = 0
            for w in range(4):
                if w == v:
                    continue
                ex, ey, ez = P[w, 0] - P[v, 0], P[w, 1] - P[v, 1], P[w, 2] - P[v, 2]
                le = np.sqrt(ex * ex + ey * ey + ez * ez)
                U[k, 0], U[k, 1], U[k, 2] = ex / le, ey / le, ez / le
                k += 1
            a, b, c = U[0], U[1], U[2]
            num = abs(_det3(a, b, c))
            den = 1.0 + (a[0] * b[0] + a[1] * b[1] + a[2] * b[2]) + (a[0] * c[0] + a[1] * c[1] + a[2] * c[2]) \
                + (b[0] * c[0] + b[1] * c[1] + b[2] * c[2])
            omega = 2.0 * np.arctan2(num, den)
            # vector integral of the unit normal over the spherical triangle: ½ Σ θ_e ν_e
            wx = 0.0
            wy = 0.0
            wz = 0.0
            for e in range(3):
                p = U[e]
                q = U[(e + 1) % 3]
                o = U[(e + 2) % 3]
                nx, ny, nz = _cross(p[0], p[1], p[2], q[0], q[1], q[2])
                ln = np.sqrt(nx * nx + ny * ny + nz * nz)
                th = np.arctan2(ln, p[0] * q[0] + p[1] * q[1] + p[2] * q[2])
                if nx * o[0] + ny * o[1] + nz * o[2] < 0.0:
                    nx, ny, nz = -nx, -ny, -nz
                wx += 0.5 * th * nx / ln
                wy += 0.5 * th * ny / ln
                wz += 0.5 * th * nz / ln
            vs = omega * r ** 3 / 3.0
            r4 = 0.25 * r ** 4
            s[0] -= vs * P[v, 0] + r4 * wx
            s[1] -= vs * P[v, 1] + r4 * wy
            s[2] -= vs * P[v, 2] + r4 * wz
            rem -= vs
        fb = rem < min_remaining * V
        if not fb:
            gx, gy, gz = s[0] / rem, s[1] / rem, s[2] / rem
            # inside check: the four sub-volumes must be non-negative
            for f in range(4):
                ids = FACES_OUT[f]
                a = P[ids[0]]
                b = P[ids[1]]
                c = P[ids[2]]
                dv = _det9(a[0] - gx, a[1] - gy, a[2] - gz, b[0] - gx, b[1] - gy, b[2] - gz,
                           c[0] - gx, c[1] - gy, c[2] - gz)
                if dv / 6.0 < -1e-12 * V:
                    fb = True
        if fb:
            nfall += 1
            gx = 0.25 * (P[0, 0] + P[1, 0] + P[2, 0] + P[3, 0])
            gy = 0.25 * (P[0, 1] + P[1, 1] + P[2, 1] + P[3, 1])
            gz = 0.25 * (P[0, 2] + P[1, 2] + P[2, 2] + P[3, 2])
        G_out[t, 0] = gx
        G_out[t, 1] = gy
        G_out[t, 2] = gz
    return nfall


@numba.njit(cache=True)
def _facets(tets, tet_strut, Mpt, normal, g, G, sign, Ap, Araw, Csum, tri_out):
    """Accumulate projected area, unprojected area and first moment of the contact facets per strut.

    tri_out[t, e, 0/1] receives the signed projected area of the two triangles of local edge e.
    Serial loop (a strut gathers from several tetrahedra: no parallel scatter).
    """
    for t in range(tets.shape[0]):
        for e in range(6):
            s = tet_strut[t, e]
            k = EDGE_OTHERS[e, 0]
            l = EDGE_OTHERS[e, 1]
            # face ijk is opposite l, face ijl is opposite k
            # orient from struts[s, 0] to struts[s, 1] (the direction of n)
            sg = sign[e] if tets[t, EDGES[e, 0]] < tets[t, EDGES[e, 1]] else -sign[e]
            mx, my, mz = Mpt[s, 0], Mpt[s, 1], Mpt[s, 2]
            nx, ny, nz = normal[s, 0], normal[s, 1], normal[s, 2]
            Gx, Gy, Gz = G[t, 0] - mx, G[t, 1] - my, G[t, 2] - mz
            for h in range(2):
                f = l if h == 0 else k
                px, py, pz = g[t, f, 0] - mx, g[t, f, 1] - my, g[t, f, 2] - mz
                if h == 0:
                    ax, ay, az = _cross(px, py, pz, Gx, Gy, Gz)
                else:
                    ax, ay, az = _cross(Gx, Gy, Gz, px, py, pz)
                ax, ay, az = 0.5 * sg * ax, 0.5 * sg * ay, 0.5 * sg * az
                a_proj = ax * nx + ay * ny + az * nz
                Ap[s] += a_proj
                Araw[s] += np.sqrt(ax * ax + ay * ay + az * az)
                cx, cy, cz = (px + Gx) / 3.0, (py + Gy) / 3.0, (pz + Gz) / 3.0
                Csum[s, 0] += a_proj * cx
                Csum[s, 1] += a_proj * cy
                Csum[s, 2] += a_proj * cz
                tri_out[t, e, h] = a_proj


@numba.njit(cache=True)
def _cells(X, tets, tet_strut, Mpt, g, G, part_vol, cell_vol, cell_S):
    """Cell volumes and second moments about the node (per unit density), from 24 signed sub-tets per tet."""
    v = np.empty((4, 3))
    for t in range(tets.shape[0]):
        for f in range(4):
            ids = FACES_OUT[f]
            for c in range(3):
                a = ids[c]
                b = ids[(c + 1) % 3]
                p = ids[(c + 2) % 3]
                na = tets[t, a]
                # local edge index of (a,b) and (a,p)
                for h in range(2):
                    o = b if h == 0 else p
                    lo_ = min(a, o)
                    hi_ = max(a, o)
                    e = 0 if (lo_ == 0 and hi_ == 1) else (1 if (lo_ == 0 and hi_ == 2) else (
                        2 if (lo_ == 0 and hi_ == 3) else (3 if (lo_ == 1 and hi_ == 2) else (
                            4 if (lo_ == 1 and hi_ == 3) else 5))))
                    s = tet_strut[t, e]
                    # sub-tet apex G over triangle (x_a, M_ab, g) [h=0] or (x_a, g, M_ap) [h=1]
                    for d in range(3):
                        v[0, d] = G[t, d] - X[na, d]
                        v[1, d] = 0.0
                        if h == 0:
                            v[2, d] = Mpt[s, d] - X[na, d]
                            v[3, d] = g[t, f, d] - X[na, d]
                        else:
                            v[2, d] = g[t, f, d] - X[na, d]
                            v[3, d] = Mpt[s, d] - X[na, d]
                    # det[x_a - G, q2 - G, q3 - G]/6 with vertices relative to x_a
                    vol = _det9(-v[0, 0], -v[0, 1], -v[0, 2],
                                v[2, 0] - v[0, 0], v[2, 1] - v[0, 1], v[2, 2] - v[0, 2],
                                v[3, 0] - v[0, 0], v[3, 1] - v[0, 1], v[3, 2] - v[0, 2]) / 6.0
                    part_vol[t, a] += vol
                    cell_vol[na] += vol
                    # second moment ∫ x xᵀ dV = V/20 (Σ v vᵀ + (Σv)(Σv)ᵀ)
                    sx = v[0, 0] + v[2, 0] + v[3, 0]
                    sy = v[0, 1] + v[2, 1] + v[3, 1]
                    sz = v[0, 2] + v[2, 2] + v[3, 2]
                    xx = sx * sx
                    yy = sy * sy
                    zz = sz * sz
                    xy = sx * sy
                    xz = sx * sz
                    yz = sy * sz
                    for q in range(4):
                        xx += v[q, 0] * v[q, 0]
                        yy += v[q, 1] * v[q, 1]
                        zz += v[q, 2] * v[q, 2]
                        xy += v[q, 0] * v[q, 1]
                        xz += v[q, 0] * v[q, 2]
                        yz += v[q, 1] * v[q, 2]
                    w = vol / 20.0
                    cell_S[na, 0] += w * xx
                    cell_S[na, 1] += w * yy
                    cell_S[na, 2] += w * zz
                    cell_S[na, 3] += w * xy
                    cell_S[na, 4] += w * xz
                    cell_S[na, 5] += w * yz


def _edge_sign_table():
    """Orientation sign of the facet ½(g_ijk − g_ijl)×(G − M) for each local edge of a positive tet."""
    P = np.array([[0.0, 0, 0], [1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]])
    g = np.array([P[FACES_OUT[f]].mean(axis=0) for f in range(4)])
    G = P.mean(axis=0)
    s = np.empty(6)
    for e, (i, j) in enumerate(EDGES):
        k, l = EDGE_OTHERS[e]
        M = 0.5 * (P[i] + P[j])
        a = 0.5 * (np.cross(g[l] - M, G - M) + np.cross(G - M, g[k] - M))
        s[e] = np.sign(a @ (P[j] - P[i]))
    return s


EDGE_SIGN = _edge_sign_table()


def _frames(n):
    """Orthonormal (l, m) completing n: l ⟂ the coordinate axis least aligned with n."""
    ax = np.argmin(np.abs(n), axis=1)
    e = np.zeros_like(n)
    e[np.arange(len(n)), ax] = 1.0
    l = np.cross(n, e)
    l /= np.linalg.norm(l, axis=1, keepdims=True)
    m = np.cross(n, l)
    return l, m


def _csr(keys, n):
    """CSR index of items grouped by integer key in [0, n): (ptr, idx) with a stable order."""
    order = np.argsort(keys, kind="stable")
    counts = np.bincount(keys, minlength=n)
    ptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(counts, out=ptr[1:])
    return ptr, order.astype(np.int64)


def _delaunay_filtered(X, idx, shape, degenerate_tol, void_tol, qhull_options):
    """Delaunay tetrahedra of the nodes X[idx] (mm), positively oriented, in the global node numbering.

    Returns (tets (nt,4), volumes (nt,) [mm³], degenerate mask, void mask, number of Delaunay tetrahedra):
    degenerate = |V| < degenerate_tol · ℓ̄³ (ℓ̄ the mean edge length), void = not degenerate and overlapping a
    void of ``shape`` (``shape.tets_in_void`` with tolerance ``void_tol`` [mm]).
    """
    tri = Delaunay(X[idx], qhull_options=qhull_options)
    tets = np.ascontiguousarray(tri.simplices, dtype=np.int64)
    if len(idx) != len(X) or not np.array_equal(idx, np.arange(len(X))):
        tets = np.ascontiguousarray(np.asarray(idx, dtype=np.int64)[tets])
    P = X[tets]
    vol = np.einsum("ij,ij->i", P[:, 1] - P[:, 0], np.cross(P[:, 2] - P[:, 0], P[:, 3] - P[:, 0])) / 6.0
    neg = vol < 0
    tets[neg, 2], tets[neg, 3] = tets[neg, 3].copy(), tets[neg, 2].copy()
    vol = np.abs(vol)
    P = X[tets]
    # degenerate tetrahedra
    elen = np.stack([np.linalg.norm(P[:, j] - P[:, i], axis=1) for i, j in EDGES], axis=1).mean(axis=1)
    degenerate = vol < degenerate_tol * elen ** 3
    # tetrahedra in voids (notches, the gaps between lattice islands)
    void = np.zeros(len(tets), dtype=bool)
    void[~degenerate] = shape.tets_in_void(P[~degenerate], void_tol)
    return tets, vol, degenerate, void, len(tri.simplices)


def _parts_to_retessellate(X, tets, keep, shape):
    """(parts whose boundary has a pit, part label of every node) of the kept tetrahedra ``tets[keep]``.

    Parts: connected components of the nodes through the kept tetrahedra (−1: a node in none). A part has a pit
    when one of its boundary triangles is a face of a removed tetrahedron that joins it to another part and that
    triangle does not lie on the specimen's surface: its centroid is inside the solid by more than
    10⁻⁶ × the specimen's diagonal [mm] (a planar face's triangles lie on it to round-off). Returns ((), labels)
    for a connected specimen.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    n = len(X)
    tk = tets[keep]
    part = np.full(n, -1, dtype=np.int64)
    if len(tk) == 0:
        return (), part
    rows = np.repeat(tk[:, 0], 3)
    cols = tk[:, 1:].ravel()
    g = coo_matrix((np.ones(len(rows), dtype=np.int8), (rows, cols)), shape=(n, n))
    _, lab = connected_components(g, directed=False)
    used = np.zeros(n, dtype=bool)
    used[tk.ravel()] = True
    uniq, lab_used = np.unique(lab[used], return_inverse=True)
    part[used] = lab_used
    if len(uniq) < 2:
        return (), part
    # removed tetrahedra with nodes in two or more parts (they span a gap between parts)
    tr = tets[~keep]
    pr = part[tr]
    bridging = tr[(pr.min(axis=1) != pr.max(axis=1)) | (pr.min(axis=1) < 0)]
    if len(bridging) == 0:
        return (), part
    bf = bridging[:, FACES_OUT].reshape(-1, 3)
    pf = part[bf]
    same = (pf[:, 0] >= 0) & (pf[:, 0] == pf[:, 1]) & (pf[:, 0] == pf[:, 2])
    bf = bf[same]
    if len(bf) == 0:
        return (), part
    # those of the faces that are boundary triangles of the kept tetrahedra
    def rows(f):   # one opaque key per sorted node triple
        return np.ascontiguousarray(np.sort(f, axis=1)).view(np.dtype((np.void, 3 * 8))).ravel()
    bf = bf[np.isin(rows(bf), rows(tk[:, FACES_OUT].reshape(-1, 3)))]
    if len(bf) == 0:
        return (), part
    lo, hi = shape.bounds()
    tol = 1e-6 * float(np.linalg.norm(np.asarray(hi, float) - np.asarray(lo, float)))
    inside = shape.signed_distance(X[bf].mean(axis=1)) > tol
    return tuple(int(k) for k in np.unique(part[bf[inside, 0]])), part


def tessellate(X, R, shape, degenerate_tol=1e-8, min_remaining=0.1, qhull_options=None):
    """Delaunay lattice + dual tessellation of nodes X (n,3) with radii R (n,) (0 for surface nodes). Units: mm.

    Returns a dict of arrays (see :class:`csl_fem.geometry.mesostructure.Mesostructure`) and a dict of
    counts (degenerate / void tetrahedra removed, fallbacks, unused nodes; ``n_parts_retessellated``: the
    disconnected parts tessellated again from their own nodes because the Delaunay of all nodes left a pit in
    their boundary — module docstring; the Delaunay, degenerate and void counts then include both passes).
    """
    import time
    clock = [time.perf_counter()]
    timing = {}

    def lap(name):
        now = time.perf_counter()
        timing[name] = now - clock[0]
        clock[0] = now

    X = np.ascontiguousarray(X, dtype=float)
    R = np.ascontiguousarray(R, dtype=float)
    n = len(X)
    void_tol = 1e-9 * float(np.max(np.ptp(X, axis=0)))
    tets, vol, degenerate, void, n_delaunay = _delaunay_filtered(X, np.arange(n), shape, degenerate_tol,
                                                                 void_tol, qhull_options)
    lap("delaunay")
    keep = ~degenerate & ~void
    # disconnected parts whose boundary has a pit: Delaunay of each such part's own nodes (module docstring)
    redo, part = _parts_to_retessellate(X, tets, keep, shape)
    for k in redo:
        t_k, v_k, d_k, vd_k, nd_k = _delaunay_filtered(X, np.flatnonzero(part == k), shape, degenerate_tol,
                                                       void_tol, qhull_options)
        keep &= part[tets[:, 0]] != k            # kept tetrahedra have all four nodes in one part
        tets, vol = np.concatenate([tets, t_k]), np.concatenate([vol, v_k])
        degenerate, void = np.concatenate([degenerate, d_k]), np.concatenate([void, vd_k])
        keep = np.concatenate([keep, ~d_k & ~vd_k])
        n_delaunay += nd_k
    lap("filter")
    # tetrahedra along the Morton curve of their centroids (locality; struts follow their first node)
    kept = np.flatnonzero(keep)
    kept = kept[spatial_order(X[tets[kept]].mean(axis=1))]
    tets = np.ascontiguousarray(tets[kept])
    vol = np.ascontiguousarray(vol[kept])
    nt = len(tets)
    used = np.zeros(n, dtype=bool)
    used[tets.ravel()] = True

    # struts = unique edges
    ei = tets[:, EDGES[:, 0]]
    ej = tets[:, EDGES[:, 1]]
    a = np.minimum(ei, ej).ravel()
    b = np.maximum(ei, ej).ravel()
    key = a * n + b
    ukey, inv = np.unique(key, return_inverse=True)
    struts = np.stack([ukey // n, ukey % n], axis=1).astype(np.int64)
    tet_strut = inv.reshape(nt, 6).astype(np.int64)
    d = X[struts[:, 1]] - X[struts[:, 0]]
    length = np.linalg.norm(d, axis=1)
    normal = d / length[:, None]
    l_a = R[struts[:, 0]] + R[struts[:, 1]]
    l_m = length - l_a
    Mpt = X[struts[:, 0]] + normal * (R[struts[:, 0]] + 0.5 * l_m)[:, None]
    l_dir, m_dir = _frames(normal)
    lap("struts")

    # characteristic points
    g = np.zeros((nt, 4, 3))
    n_g_fb = _face_points(X, R, tets, min_remaining, g)
    G = np.zeros((nt, 3))
    n_G_fb = _tet_points(X, R, tets, vol, min_remaining, G)
    lap("points")

    # contact facets
    ns = len(struts)
    Ap = np.zeros(ns)
    Araw = np.zeros(ns)
    Csum = np.zeros((ns, 3))
    tri_area = np.zeros((nt, 6, 2))
    _facets(tets, tet_strut, Mpt, normal, g, G, EDGE_SIGN, Ap, Araw, Csum, tri_area)
    with np.errstate(divide="ignore", invalid="ignore"):
        c_rel = Csum / Ap[:, None]
    c_rel -= normal * np.einsum("ij,ij->i", c_rel, normal)[:, None]
    contact = Mpt + c_rel
    lap("facets")

    # cells
    part_vol = np.zeros((nt, 4))
    cell_vol = np.zeros(n)
    cell_S = np.zeros((n, 6))
    _cells(X, tets, tet_strut, Mpt, g, G, part_vol, cell_vol, cell_S)
    S = np.zeros((n, 3, 3))
    S[:, 0, 0], S[:, 1, 1], S[:, 2, 2] = cell_S[:, 0], cell_S[:, 1], cell_S[:, 2]
    S[:, 0, 1] = S[:, 1, 0] = cell_S[:, 3]
    S[:, 0, 2] = S[:, 2, 0] = cell_S[:, 4]
    S[:, 1, 2] = S[:, 2, 1] = cell_S[:, 5]
    inertia = np.trace(S, axis1=1, axis2=2)[:, None, None] * np.eye(3) - S
    lap("cells")

    # adjacency
    strut_tet_ptr, strut_tet_idx = _csr(tet_strut.ravel(), ns)
    strut_tet_idx = strut_tet_idx // 6
    node_keys = struts.ravel()  # entry 2s + side
    node_strut_ptr, order = _csr(node_keys, n)
    node_strut_idx = order // 2
    node_strut_side = (order % 2).astype(np.int8)

    # boundary triangles of the lattice (faces used by one tetrahedron), outward-oriented
    faces = tets[:, FACES_OUT].reshape(-1, 3)
    fkey = np.sort(faces, axis=1)
    fk = (fkey[:, 0] * n + fkey[:, 1]) * n + fkey[:, 2] if n < 2 ** 21 else None
    if fk is None:
        _, first, cnt = np.unique(fkey, axis=0, return_index=True, return_counts=True)
    else:
        _, first, cnt = np.unique(fk, return_index=True, return_counts=True)
    bfaces = faces[np.sort(first[cnt == 1])]
    btag = shape.classify(X[bfaces])
    lap("adjacency_boundary")

    arrays = dict(
        tets=tets, tet_volume=vol, struts=struts, length=length, normal=normal, l_dir=l_dir, m_dir=m_dir,
        l_a=l_a, l_m=l_m, mid_point=Mpt, contact_point=contact, area=Ap, area_raw=Araw,
        face_points=g, tet_points=G, facet_areas=tri_area, tet_strut=tet_strut,
        strut_tet_ptr=strut_tet_ptr, strut_tet_idx=strut_tet_idx.astype(np.int64),
        node_strut_ptr=node_strut_ptr, node_strut_idx=node_strut_idx.astype(np.int64),
        node_strut_side=node_strut_side, cell_volume=cell_vol, cell_inertia=inertia, tet_part_volume=part_vol,
        boundary_tris=bfaces.astype(np.int64), boundary_tag=btag.astype(np.int64),
    )
    counts = dict(n_tets_delaunay=int(n_delaunay), n_degenerate_removed=int(degenerate.sum()),
                  n_void_removed=int(void.sum()), n_parts_retessellated=len(redo), n_face_point_fallback=int(n_g_fb),
                  n_tet_point_fallback=int(n_G_fb), n_unused_nodes=int((~used).sum()),
                  n_nonpositive_area=int((Ap <= 0).sum()), n_untagged_boundary_tris=int((btag < 0).sum()),
                  tessellation_timing_s=timing)
    return arrays, counts
