"""Random sequential placement of aggregates and of surface nodes (paper Section 2; Bažant et al. 1990).

Units: N, mm, s, tonne (lengths in mm).

* Particles: largest first, uniformly random centres in the specimen's bounding box; a candidate is
  rejected if it is closer than R(1 + gap) to the boundary or than (R_i + R_j)(1 + gap) to a placed
  particle. Overlap checks go through a uniform hash grid (no O(N²) loop). The number of tries is
  bounded; a target that cannot fit raises :class:`PlacementError` saying what fraction was placed.
* Surface nodes: zero-radius particles on every surface feature, corners first, then edges, then faces,
  each with a non-overlapping influence zone of radius ξ d_a (centres ≥ 2ξ d_a apart). Corners are kept
  even when closer than that (they define the geometry: a 5 mm notch has corners 5 mm apart).

Randomness comes from one ``numpy.random.SeedSequence(seed)``; the kernels are serial and
deterministic, so a seed gives byte-identical coordinates on any machine and thread count.
"""
from __future__ import annotations

import math

import numba
import numpy as np


class PlacementError(RuntimeError):
    """The requested aggregate volume fraction cannot be placed within the allowed number of tries."""


@numba.njit(cache=True)
def _cell_of(p, lo, h, dims):
    i = int((p[0] - lo[0]) / h)
    j = int((p[1] - lo[1]) / h)
    k = int((p[2] - lo[2]) / h)
    i = min(max(i, 0), dims[0] - 1)
    j = min(max(j, 0), dims[1] - 1)
    k = min(max(k, 0), dims[2] - 1)
    return i, j, k


@numba.njit(cache=True)
def _rsa_accept(cand, cand_r, X, R, n_placed, n_target, head, nxt, lo, h, dims, gap, reach):
    """Accept candidates in order while they do not overlap placed points.

    Two points i, j conflict when |x_i − x_j| < (R_i + R_j)(1 + gap) + reach (reach = minimum distance
    between zero-radius points); reach < 0 inserts without any check. Accepted points are appended to X, R and the hash grid. Returns the new
    number of placed points and the number of candidates consumed.
    """
    used = 0
    for c in range(cand.shape[0]):
        if n_placed >= n_target:
            break
        used += 1
        p = cand[c]
        r = cand_r[c]
        ci, cj, ck = _cell_of(p, lo, h, dims)
        ok = True
        for di in range(-1, 2):
            if reach < 0.0:  # unconditional insertion (corners)
                break
            ii = ci + di
            if ii < 0 or ii >= dims[0]:
                continue
            for dj in range(-1, 2):
                jj = cj + dj
                if jj < 0 or jj >= dims[1]:
                    continue
                for dk in range(-1, 2):
                    kk = ck + dk
                    if kk < 0 or kk >= dims[2]:
                        continue
                    q = head[(ii * dims[1] + jj) * dims[2] + kk]
                    while q >= 0:
                        dx = X[q, 0] - p[0]
                        dy = X[q, 1] - p[1]
                        dz = X[q, 2] - p[2]
                        lim = (R[q] + r) * (1.0 + gap) + reach
                        if dx * dx + dy * dy + dz * dz < lim * lim:
                            ok = False
                            break
                        q = nxt[q]
                    if not ok:
                        break
                if not ok:
                    break
            if not ok:
                break
        if ok:
            X[n_placed, 0] = p[0]
            X[n_placed, 1] = p[1]
            X[n_placed, 2] = p[2]
            R[n_placed] = r
            cell = (ci * dims[1] + cj) * dims[2] + ck
            nxt[n_placed] = head[cell]
            head[cell] = n_placed
            n_placed += 1
    return n_placed, used


@numba.njit(cache=True)
def _conflicts(cand, cand_r, X, R, head, nxt, lo, h, dims, gap, out):
    """out[c] = True if candidate c conflicts with a point of a (static) grid."""
    for c in range(cand.shape[0]):
        p = cand[c]
        r = cand_r[c]
        ci, cj, ck = _cell_of(p, lo, h, dims)
        hit = False
        for ii in range(max(ci - 1, 0), min(ci + 2, dims[0])):
            for jj in range(max(cj - 1, 0), min(cj + 2, dims[1])):
                for kk in range(max(ck - 1, 0), min(ck + 2, dims[2])):
                    q = head[(ii * dims[1] + jj) * dims[2] + kk]
                    while q >= 0:
                        dx = X[q, 0] - p[0]
                        dy = X[q, 1] - p[1]
                        dz = X[q, 2] - p[2]
                        lim = (R[q] + r) * (1.0 + gap)
                        if dx * dx + dy * dy + dz * dz < lim * lim:
                            hit = True
                            break
                        q = nxt[q]
                    if hit:
                        break
                if hit:
                    break
            if hit:
                break
        out[c] = hit


class _Grid:
    """Hash grid over a bounding box; cell size ≥ the largest conflict distance."""

    def __init__(self, lo, hi, h, capacity):
        self.lo = np.asarray(lo, float) - 1e-9
        ext = np.asarray(hi, float) - self.lo
        self.h = float(h)
        self.dims = np.maximum(1, np.ceil(ext / self.h)).astype(np.int64)
        ncell = int(np.prod(self.dims))
        if ncell > 50_000_000:
            raise MemoryError(f"placement grid of {ncell} cells is too large; increase the smallest size d_0")
        self.head = -np.ones(ncell, dtype=np.int64)
        self.nxt = -np.ones(capacity, dtype=np.int64)
        self.X = np.zeros((capacity, 3))
        self.R = np.zeros(capacity)
        self.n = 0

    def conflicts(self, cand, cand_r, gap):
        out = np.zeros(len(cand), dtype=np.bool_)
        if self.n:
            _conflicts(cand, cand_r, self.X, self.R, self.head, self.nxt, self.lo, self.h, self.dims, gap, out)
        return out

    def add(self, cand, cand_r, n_target, gap, reach):
        n, used = _rsa_accept(cand, cand_r, self.X, self.R, self.n, n_target, self.head, self.nxt, self.lo,
                              self.h, self.dims, gap, reach)
        self.n = n
        return used


def place_particles(shape, diameters_by_class, counts, rng, gap=0.1, max_tries_factor=200,
                    batch=4096):
    """Place ``counts[i]`` spheres of diameter ``diameters_by_class[i]`` (mm), largest first.

    Each size class has its own hash grid (cell size = its own conflict distance), so a candidate is
    checked against ~27 cells of a few particles per class instead of cells crowded with small ones.
    Returns (X, R) of the placed particles, largest first. Raises PlacementError when a size class
    cannot be placed within ``max_tries_factor × counts[i] + 10 000`` random tries.
    """
    order = np.argsort(diameters_by_class, kind="stable")[::-1]
    lo, hi = shape.bounds()
    grids = []
    placed_vol = 0.0
    for ci in order:
        d = float(diameters_by_class[ci])
        n_i = int(counts[ci])
        if n_i == 0:
            continue
        R = d / 2
        grid = _Grid(lo, hi, d * (1.0 + gap) + 1e-9, n_i)
        inner_lo = np.asarray(lo) + R * (1 + gap)
        inner_hi = np.asarray(hi) - R * (1 + gap)
        if np.any(inner_hi <= inner_lo):
            raise PlacementError(f"particles of d = {d:g} mm do not fit in the specimen with the gap {gap:g}")
        max_tries = max_tries_factor * n_i + 10_000
        tries = 0
        while grid.n < n_i and tries < max_tries:
            m = min(batch, max_tries - tries)
            cand = inner_lo + rng.random((m, 3)) * (inner_hi - inner_lo)
            tries += m
            cand = cand[shape.signed_distance(cand) >= R * (1 + gap)]
            cr = np.full(len(cand), R)
            for g in grids:  # larger, already placed classes (static)
                if len(cand) == 0:
                    break
                ok = ~g.conflicts(cand, cr, gap)
                cand, cr = cand[ok], cr[ok]
            if len(cand):
                grid.add(np.ascontiguousarray(cand), cr, n_i, gap, 0.0)
        placed_vol += grid.n * math.pi * d ** 3 / 6
        if grid.n < n_i:
            raise PlacementError(
                f"could place only {grid.n} of {n_i} particles of d = {d:g} mm after {tries} random tries "
                f"(aggregate volume fraction reached {placed_vol / shape.volume:.3f}); random sequential "
                f"placement cannot reach the target: lower the aggregate content (a/c) or the mass fractions, "
                f"reduce the gap (now {gap:g}), or use a larger specimen")
        grids.append(grid)
    if not grids:
        return np.zeros((0, 3)), np.zeros(0)
    return (np.concatenate([g.X[:g.n] for g in grids]), np.concatenate([g.R[:g.n] for g in grids]))


def place_surface_nodes(shape, spacing, rng, density_tries=30):
    """Surface nodes with influence zones of radius spacing/2 (= ξ d_a), corners first.

    A feature may ask for a finer spacing s_f (the faces and edges of a notch narrower than the spacing);
    two nodes i, j then keep |x_i − x_j| ≥ (s_i + s_j)/2. Corners are kept unconditionally.
    Returns (X, tag, zone): coordinates (n, 3), per node the tag of the face it was laid on (−1 for
    corners and edges) and its influence-zone radius s_i/2 (mm).
    """
    feats = shape.features(spacing)
    lo, hi = shape.bounds()
    est = 8
    for f in feats:
        s_f = f.spacing or spacing
        if f.kind == "corner":
            est += len(f.points)
        elif f.kind == "edge":
            est += int(f.measure / s_f) + 2
        else:
            est += int(2.0 * f.measure / (math.pi * (s_f / 2) ** 2)) + 2
    grid = _Grid(np.asarray(lo) - spacing, np.asarray(hi) + spacing, spacing, est)
    tags = np.full(est, -1, dtype=np.int64)
    for f in feats:
        if f.kind == "corner":
            pts = np.ascontiguousarray(f.points, dtype=float)
            # corners are always kept: appended without a distance check; their zone is the finest
            # spacing of the features that meet there
            grid.add(pts, np.zeros(len(pts)), grid.n + len(pts), 0.0, -1.0)
    n_corners = grid.n
    if n_corners:
        finest = min([f.spacing or spacing for f in feats if f.kind != "corner"] + [spacing])
        grid.R[:n_corners] = 0.5 * finest
    for kind in ("edge", "face"):
        for f in feats:
            if f.kind != kind or f.measure <= 0:
                continue
            s_f = f.spacing or spacing
            if kind == "edge":
                m = int(density_tries * f.measure / s_f) + 4
            else:
                m = int(density_tries * f.measure / s_f ** 2) + 4
            cand = np.ascontiguousarray(f.sample(rng, m))
            n0 = grid.n
            # zone radius s_f/2 stored in the grid's radius slot: conflict if d < (s_i + s_j)/2
            grid.add(cand, np.full(m, 0.5 * s_f), est, 0.0, 0.0)
            tags[n0:grid.n] = f.tag if kind == "face" else -1
    return grid.X[:grid.n].copy(), tags[:grid.n].copy(), grid.R[:grid.n].copy()
