"""Specimen shapes: the solid region a meso-structure fills, its surface features and named faces.

Units: N, mm, s, tonne (lengths in mm).

A shape answers the few questions the geometry pipeline asks (Section 2 of the paper):

* ``signed_distance(x)``: distance of points to the boundary, positive inside — particle placement keeps
  every aggregate at a distance ≥ its radius (plus a gap) from the boundary;
* ``features()``: corners, edges and faces on which surface nodes (zero-radius particles) are laid,
  corners first, then edges, then faces;
* ``tets_in_void(P)``: which Delaunay tetrahedra of the convex hull lie (partly) in a void (a notch), so
  they are removed and no strut crosses a notch;
* ``classify(tri)``: which named face (physical group) each boundary triangle (vertices (nb,3,3)) lies on.

Adding a shape means implementing these four methods; nothing else in the pipeline changes. Shapes are
registered by name in :data:`SHAPES` for the CLI.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import math

import numpy as np

__all__ = ["Shape", "Feature", "BoxWithSlots", "Box", "NotchedPrism", "Notch", "Cylinder", "NotchedCylinder",
           "SubRegion", "SHAPES", "make_shape", "nooru_mohamed_plate", "four_point_shear_beam"]


@dataclass(frozen=True)
class Feature:
    """A surface feature on which surface nodes are laid: ``kind`` is "corner", "edge" or "face".

    ``sample(rng, n)`` returns n uniformly distributed points on the feature; ``measure`` is its length
    (edge) or area (face); ``tag`` is the index of the named face it belongs to (−1 for corners/edges).
    """
    kind: str
    measure: float
    tag: int
    sample: object  # callable(rng, n) -> (n, 3)
    points: np.ndarray | None = None  # corners only
    spacing: float | None = None  # overrides the default surface-node spacing (thin notches)


class Shape:
    """Base class of specimen shapes (mm). Subclasses set ``name`` and ``face_names``."""
    name = "shape"
    face_names: tuple = ()

    # -- to be implemented ------------------------------------------------------------------------
    def bounds(self):
        raise NotImplementedError

    @property
    def volume(self) -> float:
        raise NotImplementedError

    def signed_distance(self, x: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def features(self, spacing: float) -> list:
        raise NotImplementedError

    def tets_in_void(self, P: np.ndarray, tol: float) -> np.ndarray:
        """P: (nt, 4, 3) vertex coordinates. Returns a bool mask of tetrahedra overlapping a void."""
        return np.zeros(len(P), dtype=bool)

    def classify(self, tri: np.ndarray) -> np.ndarray:
        """tri: (nb, 3, 3) boundary triangle vertices → face tag per triangle (−1 if on no face)."""
        raise NotImplementedError

    def params(self) -> dict:
        raise NotImplementedError

    # -- common -----------------------------------------------------------------------------------
    @property
    def min_extent(self) -> float:
        lo, hi = self.bounds()
        return float(np.min(np.asarray(hi) - np.asarray(lo)))

    def in_void(self, x: np.ndarray, tol: float = 1e-9) -> np.ndarray:
        """True for points strictly outside the solid (deeper than tol)."""
        return self.signed_distance(x) < -tol

    def interface_tags(self) -> tuple:
        return ()

    def validate_for(self, da: float) -> None:
        lo, hi = self.bounds()
        ext = np.asarray(hi, float) - np.asarray(lo, float)
        if np.any(ext < da):
            k = int(np.argmin(ext))
            raise ValueError(f"specimen '{self.name}' is {ext[k]:g} mm in direction {'xyz'[k]}, smaller than the "
                             f"maximum aggregate size d_a = {da:g} mm: every dimension must be ≥ d_a")


# =============================================================================================
# Axis-aligned prisms with rectangular slots (box, notched prisms, Nooru-Mohamed plate, 4PS beam)
# =============================================================================================
def _box_exterior_distance(x, lo, hi):
    d = np.maximum(np.maximum(lo - x, 0.0), x - hi)
    return np.sqrt((d * d).sum(axis=1))


def _rect_sampler(axis, c, lo2, hi2):
    """Uniform sampler on the axis-aligned rectangle {x_axis = c, lo2 ≤ x_other ≤ hi2}."""
    others = [a for a in range(3) if a != axis]

    def sample(rng, n):
        p = np.empty((n, 3))
        p[:, axis] = c
        u = rng.random((n, 2))
        p[:, others[0]] = lo2[0] + u[:, 0] * (hi2[0] - lo2[0])
        p[:, others[1]] = lo2[1] + u[:, 1] * (hi2[1] - lo2[1])
        return p
    return sample


def _segment_sampler(a, b):
    a = np.asarray(a, float)
    b = np.asarray(b, float)

    def sample(rng, n):
        t = rng.random(n)[:, None]
        return a + t * (b - a)
    return sample


class BoxWithSlots(Shape):
    """A box [0, Lx]×[0, Ly]×[0, Lz] minus axis-aligned rectangular slots (notches).

    The surface is found on the rectilinear grid spanned by all box and slot planes: a grid face
    between a solid and a void cell is a surface rectangle, a grid edge where the surface bends is a
    feature edge, a grid vertex where feature edges of two directions meet is a corner. This is exact
    for any arrangement of axis-aligned slots.

    Named faces: "x0", "x1", "y0", "y1", "z0", "z1" (outer faces at the min/max of each axis) and
    "notch0", "notch1", … (all faces of slot k).
    """
    name = "box_with_slots"

    def __init__(self, size, slots=()):
        self.size = np.asarray(size, dtype=float)
        if self.size.shape != (3,) or not np.all(np.isfinite(self.size)) or np.any(self.size <= 0):
            raise ValueError(f"size = {tuple(np.asarray(size).tolist())} is invalid: give three positive "
                             "lengths (mm)")
        self.slots = [(np.asarray(lo, float), np.asarray(hi, float)) for lo, hi in slots]
        for k, (lo, hi) in enumerate(self.slots):
            if np.any(hi <= lo):
                raise ValueError(f"notch {k}: its box {lo.tolist()}–{hi.tolist()} has non-positive extent")
        self.face_names = ("x0", "x1", "y0", "y1", "z0", "z1") + tuple(f"notch{k}" for k in range(len(self.slots)))
        self._build_grid()

    # ---- grid -------------------------------------------------------------------------------
    def _build_grid(self):
        L = self.size
        coords = []
        for a in range(3):
            c = {0.0, float(L[a])}
            for lo, hi in self.slots:
                for v in (lo[a], hi[a]):
                    if 0.0 < v < L[a]:
                        c.add(float(v))
            coords.append(np.array(sorted(c)))
        self.grid = coords
        nx, ny, nz = (len(c) - 1 for c in coords)
        centers = [0.5 * (c[1:] + c[:-1]) for c in coords]
        C = np.stack(np.meshgrid(*centers, indexing="ij"), axis=-1).reshape(-1, 3)
        solid = np.ones(len(C), dtype=bool)
        for lo, hi in self.slots:
            solid &= ~np.all((C > lo) & (C < hi), axis=1)
        self.solid = solid.reshape(nx, ny, nz)
        if not self.solid.any():
            raise ValueError("the notches remove the whole specimen")
        self._check_connected()
        self._surface_rects()

    def _check_connected(self):
        from scipy import ndimage
        lab, n = ndimage.label(self.solid)  # face connectivity
        if n > 1:
            raise ValueError(f"the notches cut the specimen into {n} separate pieces: reduce the notch depths "
                             "so that a ligament remains")

    def _solid_at(self, i, j, k):
        s = self.solid
        if i < 0 or j < 0 or k < 0 or i >= s.shape[0] or j >= s.shape[1] or k >= s.shape[2]:
            return False
        return bool(s[i, j, k])

    def _slot_tag(self, axis, c, center):
        for k, (lo, hi) in enumerate(self.slots):
            if (abs(lo[axis] - c) < 1e-9 or abs(hi[axis] - c) < 1e-9):
                others = [a for a in range(3) if a != axis]
                if all(lo[a] - 1e-9 <= center[a] <= hi[a] + 1e-9 for a in others):
                    return 6 + k
        return -1

    def _surface_rects(self):
        """Surface rectangles: (axis, coord, lo2, hi2, outward sign, tag)."""
        g = self.grid
        n = [len(c) - 1 for c in g]
        rects = []
        for a in range(3):
            b, c = [x for x in range(3) if x != a]
            for p in range(n[a] + 1):
                for i in range(n[b]):
                    for j in range(n[c]):
                        idx_m = [0, 0, 0]
                        idx_p = [0, 0, 0]
                        idx_m[a], idx_m[b], idx_m[c] = p - 1, i, j
                        idx_p[a], idx_p[b], idx_p[c] = p, i, j
                        sm, sp = self._solid_at(*idx_m), self._solid_at(*idx_p)
                        if sm == sp:
                            continue
                        sign = 1.0 if sm else -1.0  # outward normal along +a if the solid is below
                        coord = g[a][p]
                        lo2 = (g[b][i], g[c][j])
                        hi2 = (g[b][i + 1], g[c][j + 1])
                        center = np.empty(3)
                        center[a] = coord
                        center[b] = 0.5 * (lo2[0] + hi2[0])
                        center[c] = 0.5 * (lo2[1] + hi2[1])
                        if p == 0:
                            tag = 2 * a
                        elif p == n[a]:
                            tag = 2 * a + 1
                        else:
                            tag = self._slot_tag(a, coord, center)
                        rects.append((a, coord, lo2, hi2, sign, tag))
        self.rects = rects

    def _feature_edges_and_corners(self):
        g = self.grid
        n = [len(c) - 1 for c in g]
        edges = []
        vert_dirs = {}
        for a in range(3):
            b, c = [x for x in range(3) if x != a]
            for i in range(n[b] + 1):
                for j in range(n[c] + 1):
                    for s in range(n[a]):
                        occ = []
                        for di, dj in ((-1, -1), (0, -1), (-1, 0), (0, 0)):
                            idx = [0, 0, 0]
                            idx[a], idx[b], idx[c] = s, i + di, j + dj
                            occ.append(self._solid_at(*idx))
                        cnt = sum(occ)
                        flat = cnt == 2 and not (occ[0] == occ[3])  # two face-adjacent solid cells
                        if cnt in (0, 4) or flat:
                            continue
                        p0 = np.empty(3)
                        p0[a], p0[b], p0[c] = g[a][s], g[b][i], g[c][j]
                        p1 = p0.copy()
                        p1[a] = g[a][s + 1]
                        edges.append((p0, p1))
                        for v in (tuple(p0), tuple(p1)):
                            vert_dirs.setdefault(v, set()).add(a)
        corners = np.array([v for v, d in vert_dirs.items() if len(d) >= 2]).reshape(-1, 3)
        return edges, corners

    # ---- Shape API ---------------------------------------------------------------------------
    def bounds(self):
        return np.zeros(3), self.size.copy()

    @property
    def volume(self) -> float:
        g = self.grid
        dv = np.einsum("i,j,k->ijk", np.diff(g[0]), np.diff(g[1]), np.diff(g[2]))
        return float(dv[self.solid].sum())

    def signed_distance(self, x):
        x = np.atleast_2d(np.asarray(x, float))
        d = np.min(np.concatenate([x, self.size - x], axis=1), axis=1)
        for lo, hi in self.slots:
            d = np.minimum(d, _box_exterior_distance(x, lo, hi))
            inside = np.all((x > lo) & (x < hi), axis=1)
            d[inside] = -np.min(np.concatenate([x[inside] - lo, hi - x[inside]], axis=1), axis=1)
        return d

    def _slot_width(self, k):
        lo, hi = self.slots[k]
        ext = np.minimum(hi, self.size) - np.maximum(lo, 0.0)
        return float(ext.min())

    def _near_slot_spacing(self, points, spacing):
        """Spacing for a feature touching slot k: min(spacing, width of the slot).

        A notch narrower than the surface-node spacing is only represented by the Delaunay lattice if its
        faces carry nodes at most one notch width apart (docs/geometry.md)."""
        sp = spacing
        for k, (lo, hi) in enumerate(self.slots):
            if np.all((points >= lo - 1e-9) & (points <= hi + 1e-9)):
                sp = min(sp, self._slot_width(k))
        return sp

    def features(self, spacing):
        edges, corners = self._feature_edges_and_corners()
        feats = [Feature("corner", 0.0, -1, None, corners)]
        for p0, p1 in edges:
            sp = self._near_slot_spacing(np.stack([p0, p1]), spacing)
            feats.append(Feature("edge", float(np.linalg.norm(p1 - p0)), -1, _segment_sampler(p0, p1), spacing=sp))
        for a, coord, lo2, hi2, sign, tag in self.rects:
            area = (hi2[0] - lo2[0]) * (hi2[1] - lo2[1])
            sp = self._slot_width(tag - 6) if tag >= 6 else spacing
            feats.append(Feature("face", float(area), tag, _rect_sampler(a, coord, lo2, hi2),
                                 spacing=min(sp, spacing)))
        return feats

    def tets_in_void(self, P, tol):
        """Separating-axis test of each tetrahedron against each slot box (exact for convex slots)."""
        mask = np.zeros(len(P), dtype=bool)
        if not self.slots:
            return mask
        # only tetrahedra whose bounding box overlaps a slot's need the full test
        tlo, thi = P.min(axis=1), P.max(axis=1)
        cand = np.zeros(len(P), dtype=bool)
        for lo, hi in self.slots:
            cand |= np.all((thi > lo + tol) & (tlo < hi - tol), axis=1)
        idx = np.nonzero(cand)[0]
        if len(idx) == 0:
            return mask
        mask[idx] = self._sat_void(P[idx], tol)
        return mask

    def _sat_void(self, P, tol):
        mask = np.zeros(len(P), dtype=bool)
        e = np.stack([P[:, 1] - P[:, 0], P[:, 2] - P[:, 0], P[:, 3] - P[:, 0],
                      P[:, 2] - P[:, 1], P[:, 3] - P[:, 1], P[:, 3] - P[:, 2]], axis=1)  # (nt,6,3)
        fn = np.stack([np.cross(P[:, 2] - P[:, 1], P[:, 3] - P[:, 1]), np.cross(e[:, 1], e[:, 2]),
                       np.cross(e[:, 0], e[:, 2]), np.cross(e[:, 0], e[:, 1])], axis=1)  # (nt,4,3)
        I = np.eye(3)
        ex = np.cross(e[:, :, None, :], I[None, None, :, :]).reshape(len(P), 18, 3)
        axes = np.concatenate([np.broadcast_to(I, (len(P), 3, 3)), fn, ex], axis=1)  # (nt,25,3)
        nrm = np.linalg.norm(axes, axis=2, keepdims=True)
        good = nrm[..., 0] > 1e-12
        axes = np.where(nrm > 1e-12, axes / np.maximum(nrm, 1e-300), 0.0)
        proj_t = np.einsum("tkd,tvd->tkv", axes, P)
        tmin, tmax = proj_t.min(axis=2), proj_t.max(axis=2)
        L = self.size
        for lo, hi in self.slots:
            lo_c = np.maximum(lo, -L)  # keep the slot box finite
            hi_c = np.minimum(hi, 2 * L)
            c = 0.5 * (lo_c + hi_c)
            h = 0.5 * (hi_c - lo_c)
            pc = np.einsum("tkd,d->tk", axes, c)
            r = np.einsum("tkd,d->tk", np.abs(axes), h)
            overlap = np.minimum(tmax, pc + r) - np.maximum(tmin, pc - r)
            separated = np.any((overlap <= tol) & good, axis=1)
            mask |= ~separated
        return mask

    def classify(self, tri):
        tags = np.full(len(tri), -1, dtype=np.int64)
        c = tri.mean(axis=1)
        tol = 1e-6 * max(1.0, float(self.size.max()))
        for a, coord, lo2, hi2, sign, tag in self.rects:
            b, cc = [x for x in range(3) if x != a]
            on = np.all(np.abs(tri[:, :, a] - coord) < tol, axis=1) & \
                (c[:, b] >= lo2[0] - tol) & (c[:, b] <= hi2[0] + tol) & \
                (c[:, cc] >= lo2[1] - tol) & (c[:, cc] <= hi2[1] + tol)
            tags[on & (tags < 0)] = tag
        return tags

    def params(self):
        return {"shape": self.name, "size": self.size.tolist(),
                "slots": [[lo.tolist(), hi.tolist()] for lo, hi in self.slots]}


class Box(BoxWithSlots):
    """Rectangular prism [0, Lx]×[0, Ly]×[0, Lz] (mm)."""
    name = "box"

    def __init__(self, size=(100.0, 100.0, 100.0)):
        super().__init__(size, ())

    def params(self):
        return {"shape": self.name, "size": self.size.tolist()}


@dataclass(frozen=True)
class Notch:
    """A rectangular notch through the full extent of the prism along ``through`` (mm).

    face: the outer face it is cut from ("x0", "x1", "y0", "y1", "z0", "z1"); depth: how far it goes into
    the specimen (normal to that face); center: its position along ``along``; width: its extent along
    ``along``.
    """
    face: str
    depth: float
    center: float
    width: float
    along: str = "x"

    def slot(self, size, margin):
        ax = "xyz".index(self.face[0])
        al = "xyz".index(self.along)
        if ax == al:
            raise ValueError(f"notch along '{self.along}' cut from face '{self.face}': 'along' must differ "
                             "from the face normal")
        if self.face not in ("x0", "x1", "y0", "y1", "z0", "z1"):
            raise ValueError(f"notch face '{self.face}' is unknown: use one of x0 x1 y0 y1 z0 z1")
        for nm in ("depth", "width"):
            v = getattr(self, nm)
            if not (v > 0):
                raise ValueError(f"notch {nm} = {v!r} is invalid: it must be > 0 mm")
        lo = -margin * np.ones(3)
        hi = np.asarray(size, float) + margin
        if self.face[1] == "0":
            hi[ax] = self.depth
        else:
            lo[ax] = size[ax] - self.depth
        if self.depth >= size[ax]:
            raise ValueError(f"notch depth {self.depth:g} mm from face '{self.face}' cuts the specimen in two "
                             f"(its size along {'xyz'[ax]} is {size[ax]:g} mm)")
        lo[al] = self.center - self.width / 2
        hi[al] = self.center + self.width / 2
        if lo[al] <= 0 or hi[al] >= size[al]:
            raise ValueError(f"notch at {self.along} = {self.center:g} ± {self.width / 2:g} mm does not fit inside "
                             f"the specimen (0, {size[al]:g})")
        return lo, hi


class NotchedPrism(BoxWithSlots):
    """Prism with rectangular notches through its thickness (mm)."""
    name = "notched_prism"

    def __init__(self, size, notches):
        size = np.asarray(size, float)
        self.notches = tuple(notches)
        margin = float(size.max())
        super().__init__(size, [n.slot(size, margin) for n in self.notches])

    def params(self):
        return {"shape": self.name, "size": self.size.tolist(),
                "notches": [vars(n) if not hasattr(n, "__dataclass_fields__") else
                            {k: getattr(n, k) for k in n.__dataclass_fields__} for n in self.notches]}


def nooru_mohamed_plate(size=200.0, thickness=50.0, notch_depth=25.0, notch_width=5.0):
    """Nooru-Mohamed double-notched plate (Section 7): 200 × 200 × 50 mm, two 25 × 5 mm notches at mid-height.

    x, y in the plane (y = loading direction of tension), z through the thickness; notches cut from the
    faces x0 and x1 at y = size/2.
    """
    s = float(size)
    shp = NotchedPrism((s, s, thickness), [Notch("x0", notch_depth, s / 2, notch_width, along="y"),
                                           Notch("x1", notch_depth, s / 2, notch_width, along="y")])
    shp.name = "nooru_mohamed"
    return shp


def four_point_shear_beam(D=100.0, thickness=100.0, span_ratio=4.0, overhang=0.1, notch_ratio=0.2,
                          notch_width=3.0):
    """Ballatore double-notched four-point-shear beam (Section 6): S/D = 4, notch depth 0.2D (mm).

    Length S + 2·overhang·D; notches cut from the bottom (y0) and top (y1) faces at mid-span; x along the
    beam, y = depth D, z = thickness.
    """
    S = span_ratio * D
    L = S + 2 * overhang * D
    shp = NotchedPrism((L, D, thickness), [Notch("y0", notch_ratio * D, L / 2, notch_width, along="x"),
                                           Notch("y1", notch_ratio * D, L / 2, notch_width, along="x")])
    shp.name = "four_point_shear"
    return shp


# =============================================================================================
# Cylinders
# =============================================================================================
class Cylinder(Shape):
    """Circular cylinder of diameter D and height H, axis along z from 0 to H, centred on x = y = 0 (mm).

    Named faces: "bottom" (z = 0), "top" (z = H), "lateral"; with a notch also "notch".
    """
    name = "cylinder"

    def __init__(self, diameter=100.0, height=200.0):
        for nm, v in (("diameter", diameter), ("height", height)):
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{nm} = {v!r} is invalid: it must be > 0 mm")
        self.R = float(diameter) / 2
        self.H = float(height)
        self.face_names = ("bottom", "top", "lateral")

    def bounds(self):
        return np.array([-self.R, -self.R, 0.0]), np.array([self.R, self.R, self.H])

    @property
    def volume(self):
        return math.pi * self.R ** 2 * self.H

    def signed_distance(self, x):
        x = np.atleast_2d(np.asarray(x, float))
        r = np.hypot(x[:, 0], x[:, 1])
        return np.minimum(self.R - r, np.minimum(x[:, 2], self.H - x[:, 2]))

    def _circle(self, radius, z):
        def sample(rng, n):
            t = rng.random(n) * 2 * math.pi
            return np.stack([radius * np.cos(t), radius * np.sin(t), np.full(n, z)], axis=1)
        return sample

    def _lateral(self, radius, z0, z1):
        def sample(rng, n):
            t = rng.random(n) * 2 * math.pi
            z = z0 + rng.random(n) * (z1 - z0)
            return np.stack([radius * np.cos(t), radius * np.sin(t), z], axis=1)
        return sample

    def _annulus(self, r0, r1, z):
        def sample(rng, n):
            t = rng.random(n) * 2 * math.pi
            r = np.sqrt(r0 ** 2 + rng.random(n) * (r1 ** 2 - r0 ** 2))
            return np.stack([r * np.cos(t), r * np.sin(t), np.full(n, z)], axis=1)
        return sample

    def features(self, spacing):
        R, H = self.R, self.H
        return [Feature("edge", 2 * math.pi * R, -1, self._circle(R, 0.0)),
                Feature("edge", 2 * math.pi * R, -1, self._circle(R, H)),
                Feature("face", math.pi * R ** 2, 0, self._annulus(0.0, R, 0.0)),
                Feature("face", math.pi * R ** 2, 1, self._annulus(0.0, R, H)),
                Feature("face", 2 * math.pi * R * H, 2, self._lateral(R, 0.0, H))]

    def classify(self, tri):
        tags = np.full(len(tri), -1, dtype=np.int64)
        tol = 1e-6 * self.H
        z = tri[:, :, 2]
        r = np.hypot(tri[:, :, 0], tri[:, :, 1])
        tags[np.all(np.abs(z) < tol, axis=1)] = 0
        tags[np.all(np.abs(z - self.H) < tol, axis=1)] = 1
        tags[np.all(np.abs(r - self.R) < tol, axis=1) & (tags < 0)] = 2
        return tags

    def params(self):
        return {"shape": self.name, "diameter": 2 * self.R, "height": self.H}


class NotchedCylinder(Cylinder):
    """Cylinder with a circumferential notch (groove) at mid-height, for the direct-tension G_F test.

    The paper (Table 1) uses a notched cylinder Ø100 × 200 mm; it does not give the notch, so depth and
    width are parameters (defaults 10 mm deep, 3 mm wide; see docs/geometry.md).
    """
    name = "notched_cylinder"

    def __init__(self, diameter=100.0, height=200.0, notch_depth=10.0, notch_width=3.0):
        super().__init__(diameter, height)
        if not (0 < notch_depth < self.R):
            raise ValueError(f"notch_depth = {notch_depth!r} is invalid: it must be in (0, {self.R:g}) mm, "
                             "a deeper notch cuts the cylinder in two")
        if not (0 < notch_width < self.H):
            raise ValueError(f"notch_width = {notch_width!r} is invalid: it must be in (0, {self.H:g}) mm")
        self.nd = float(notch_depth)
        self.nw = float(notch_width)
        self.face_names = ("bottom", "top", "lateral", "notch")

    @property
    def volume(self):
        return math.pi * self.R ** 2 * self.H - math.pi * (self.R ** 2 - (self.R - self.nd) ** 2) * self.nw

    def _groove_distance(self, x):
        """Signed distance to the groove in the meridian plane: positive outside the groove."""
        r = np.hypot(x[:, 0], x[:, 1])
        z = x[:, 2]
        zc = self.H / 2
        r0, r1 = self.R - self.nd, self.R
        z0, z1 = zc - self.nw / 2, zc + self.nw / 2
        dr = np.maximum(np.maximum(r0 - r, 0.0), r - r1)
        dz = np.maximum(np.maximum(z0 - z, 0.0), z - z1)
        out = np.hypot(dr, dz)
        inside = (r > r0) & (z > z0) & (z < z1)
        depth_in = np.minimum(r - r0, np.minimum(z - z0, z1 - z))
        return np.where(inside, -depth_in, out)

    def signed_distance(self, x):
        x = np.atleast_2d(np.asarray(x, float))
        return np.minimum(super().signed_distance(x), self._groove_distance(x))

    def features(self, spacing):
        R, H, nd, nw = self.R, self.H, self.nd, self.nw
        r0 = R - nd
        z0, z1 = H / 2 - nw / 2, H / 2 + nw / 2
        sn = min(spacing, nw)  # a groove narrower than the spacing needs nodes one width apart
        edge = lambda rad, z, sp=None: Feature("edge", 2 * math.pi * rad, -1, self._circle(rad, z), spacing=sp)
        return [edge(R, 0.0), edge(R, H), edge(R, z0, sn), edge(R, z1, sn), edge(r0, z0, sn), edge(r0, z1, sn),
                Feature("face", math.pi * R ** 2, 0, self._annulus(0.0, R, 0.0)),
                Feature("face", math.pi * R ** 2, 1, self._annulus(0.0, R, H)),
                Feature("face", 2 * math.pi * R * z0, 2, self._lateral(R, 0.0, z0)),
                Feature("face", 2 * math.pi * R * (H - z1), 2, self._lateral(R, z1, H)),
                Feature("face", math.pi * (R ** 2 - r0 ** 2), 3, self._annulus(r0, R, z0), spacing=sn),
                Feature("face", math.pi * (R ** 2 - r0 ** 2), 3, self._annulus(r0, R, z1), spacing=sn),
                Feature("face", 2 * math.pi * r0 * nw, 3, self._lateral(r0, z0, z1), spacing=sn)]

    def tets_in_void(self, P, tol):
        """Sample each tetrahedron (centroid, face centroids, edge points) against the groove."""
        w = []
        for b in ([.25, .25, .25, .25], [1/3, 1/3, 1/3, 0], [1/3, 1/3, 0, 1/3], [1/3, 0, 1/3, 1/3],
                  [0, 1/3, 1/3, 1/3]):
            w.append(b)
        for i in range(4):
            for j in range(i + 1, 4):
                for t in (0.25, 0.5, 0.75):
                    b = [0.0] * 4
                    b[i], b[j] = t, 1 - t
                    w.append(b)
        W = np.array(w)
        pts = np.einsum("sv,tvd->tsd", W, P).reshape(-1, 3)
        d = self._groove_distance(pts).reshape(len(P), len(W))
        return np.any(d < -tol, axis=1)

    def classify(self, tri):
        tags = super().classify(tri)
        tol = 1e-6 * self.H
        z = tri[:, :, 2]
        r = np.hypot(tri[:, :, 0], tri[:, :, 1])
        zc = self.H / 2
        r0 = self.R - self.nd
        on_ring = np.all((np.abs(np.abs(z - zc) - self.nw / 2) < tol) & (r >= r0 - tol), axis=1)
        on_inner = np.all((np.abs(r - r0) < tol) & (np.abs(z - zc) <= self.nw / 2 + tol), axis=1)
        # a ring triangle may touch both ring faces' circles; all vertices in the groove band
        on_band = np.all((np.abs(z - zc) <= self.nw / 2 + tol) & (r >= r0 - tol), axis=1) & (tags < 0)
        tags[on_ring | on_inner | on_band] = 3
        return tags

    def params(self):
        return {"shape": self.name, "diameter": 2 * self.R, "height": self.H,
                "notch_depth": self.nd, "notch_width": self.nw}


# =============================================================================================
# Sub-region of a larger body (lattice zone of a partially latticed specimen)
# =============================================================================================
class SubRegion(Shape):
    """The lattice zone of a partially latticed specimen: a shape whose named faces listed in
    ``interfaces`` face an elastic FE region (they are renamed "interface_<face>").

    ``offset`` places the zone in the coordinates of the larger body (mm): node coordinates are
    translated by it, so the lattice and the FE meshes share one coordinate system.
    """

    def __init__(self, base: Shape, interfaces=(), offset=(0.0, 0.0, 0.0)):
        self.base = base
        self.offset = np.asarray(offset, float)
        unknown = [f for f in interfaces if f not in base.face_names]
        if unknown:
            raise ValueError(f"interfaces {unknown} are not faces of '{base.name}': valid faces are "
                             f"{list(base.face_names)}")
        self.interfaces = tuple(interfaces)
        self.name = f"subregion({base.name})"
        self.face_names = tuple(f"interface_{f}" if f in self.interfaces else f for f in base.face_names)

    def interface_tags(self):
        return tuple(i for i, f in enumerate(self.face_names) if f.startswith("interface_"))

    def bounds(self):
        lo, hi = self.base.bounds()
        return lo + self.offset, hi + self.offset

    @property
    def volume(self):
        return self.base.volume

    def signed_distance(self, x):
        return self.base.signed_distance(np.atleast_2d(x) - self.offset)

    def features(self, spacing):
        out = []
        for f in self.base.features(spacing):
            if f.kind == "corner":
                out.append(Feature("corner", 0.0, -1, None, f.points + self.offset))
            else:
                s = f.sample
                out.append(Feature(f.kind, f.measure, f.tag, (lambda s: lambda rng, n: s(rng, n) + self.offset)(s),
                                   spacing=f.spacing))  # keep a thin notch's finer spacing
        return out

    def tets_in_void(self, P, tol):
        return self.base.tets_in_void(P - self.offset, tol)

    def classify(self, tri):
        return self.base.classify(tri - self.offset)

    def params(self):
        return {"shape": "subregion", "base": self.base.params(), "interfaces": list(self.interfaces),
                "offset": self.offset.tolist()}


# =============================================================================================
# Registry for the CLI
# =============================================================================================
SHAPES = {
    "box": lambda size=(100.0, 100.0, 100.0), **kw: Box(size),
    "cylinder": lambda diameter=100.0, height=200.0, **kw: Cylinder(diameter, height),
    "notched-cylinder": lambda diameter=100.0, height=200.0, notch_depth=10.0, notch_width=3.0, **kw:
        NotchedCylinder(diameter, height, notch_depth, notch_width),
    "nooru-mohamed": lambda size=None, **kw: nooru_mohamed_plate(**{k: v for k, v in kw.items() if k in (
        "notch_depth", "notch_width")}),
    "four-point-shear": lambda D=100.0, **kw: four_point_shear_beam(D=D, **{k: v for k, v in kw.items() if k in (
        "thickness", "notch_ratio", "notch_width", "overhang")}),
}


def make_shape(name: str, **kw) -> Shape:
    """Build a registered shape by name (see :data:`SHAPES`)."""
    key = name.replace("_", "-").lower()
    if key not in SHAPES:
        raise ValueError(f"unknown shape '{name}': valid shapes are {sorted(SHAPES)}")
    return SHAPES[key](**kw)
