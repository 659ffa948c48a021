"""Constructive solid geometry of a scene's body and lattice zone, in global coordinates. Units: mm.

One description serves both sides of a scene:

* the lattice: :meth:`Solid.sdf` (signed distance, positive inside; exact for the primitives, a conservative
  lower bound of the interior distance for unions, intersections and differences, which is all particle
  placement needs), :meth:`Solid.surface_distance` (unsigned distance to each primitive's boundary, used to
  name the face a boundary point lies on);
* the FE parts: :meth:`Solid.occ` builds the same solid with gmsh's OpenCASCADE kernel (exact booleans, the
  corners, edges and faces the surface nodes are laid on, and the 3-D mesh of the elastic parts).

Primitives: :class:`Box` (axis-aligned), :class:`Cylinder` (axis along x, y or z), :class:`Prism` (a 2-D polygon
extruded along an axis: L-shapes, wedges, dogbones). Booleans: ``a | b`` (:class:`Union`), ``a - b``
(:class:`Difference`, e.g. a notch cut by a thin box), ``a & b`` (:class:`Intersection`). Every primitive may carry
a ``name``: the body faces that lie on a named primitive's boundary are called by that name ("notch").
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

__all__ = ["Solid", "Box", "Cylinder", "Prism", "Union", "Difference", "Intersection", "AXES", "axis_index"]

AXES = "xyz"


def axis_index(axis) -> int:
    """0, 1, 2 from 0/1/2 or "x"/"y"/"z" (ValueError naming the value otherwise)."""
    if isinstance(axis, str) and axis.lower() in AXES and len(axis) == 1:
        return AXES.index(axis.lower())
    if isinstance(axis, (int, np.integer)) and int(axis) in (0, 1, 2):
        return int(axis)
    raise ValueError(f"axis = {axis!r} is invalid: use 'x', 'y' or 'z'")


def _vec3(v, what):
    a = np.asarray(v, dtype=float).ravel()
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{what} = {v!r} is invalid: it must be three finite numbers [mm]")
    return tuple(float(x) for x in a)


class Solid:
    """Base of the CSG tree (mm). Subclasses implement :meth:`sdf`, :meth:`bounds`, :meth:`occ`, :meth:`leaves`."""

    name = None

    def sdf(self, x: np.ndarray) -> np.ndarray:
        """Signed distance of the points x (n, 3) [mm]: > 0 inside, < 0 outside."""
        raise NotImplementedError

    def bounds(self):
        """(lo, hi) corners of an axis-aligned box containing the solid [mm]."""
        raise NotImplementedError

    def occ(self, occ) -> list:
        """Build the solid in the gmsh OCC model ``occ`` (gmsh.model.occ); return its [(3, tag), …]."""
        raise NotImplementedError

    def leaves(self) -> list:
        """The primitives of the tree, depth first."""
        raise NotImplementedError

    def contains(self, x, tol: float = 0.0) -> np.ndarray:
        return self.sdf(np.atleast_2d(np.asarray(x, float))) >= -tol

    def __or__(self, other):
        return Union((self, other))

    def __sub__(self, other):
        return Difference(self, other)

    def __and__(self, other):
        return Intersection(self, other)


# ----------------------------------------------------------------------------------------------- primitives
@dataclass(frozen=True)
class Box(Solid):
    """Axis-aligned box between the corners ``lo`` and ``hi`` [mm]."""
    lo: tuple
    hi: tuple
    name: str | None = None

    def __post_init__(self):
        lo, hi = _vec3(self.lo, "box lo"), _vec3(self.hi, "box hi")
        if not all(h > l for l, h in zip(lo, hi)):
            raise ValueError(f"box lo = {list(lo)}, hi = {list(hi)} is invalid: every hi must exceed its lo [mm]")
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)

    @classmethod
    def from_size(cls, size, origin=(0.0, 0.0, 0.0), name=None):
        o = np.asarray(_vec3(origin, "box origin"))
        return cls(tuple(o), tuple(o + np.asarray(_vec3(size, "box size"))), name)

    def sdf(self, x):
        x = np.atleast_2d(x)
        lo, hi = np.asarray(self.lo), np.asarray(self.hi)
        inside = np.minimum(x - lo, hi - x).min(axis=1)
        d = np.maximum(np.maximum(lo - x, 0.0), x - hi)
        outside = np.sqrt((d * d).sum(axis=1))
        return np.where(inside >= 0.0, inside, -outside)

    def surface_distance(self, x):
        x = np.atleast_2d(x)
        lo, hi = np.asarray(self.lo), np.asarray(self.hi)
        s = self.sdf(x)
        # outside points near a face: the exterior distance is already the distance to the boundary
        return np.abs(s)

    def bounds(self):
        return np.asarray(self.lo), np.asarray(self.hi)

    @property
    def volume(self):
        return float(np.prod(np.asarray(self.hi) - np.asarray(self.lo)))

    def occ(self, occ):
        lo, hi = self.lo, self.hi
        return [(3, occ.addBox(lo[0], lo[1], lo[2], hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]))]

    def leaves(self):
        return [self]


@dataclass(frozen=True)
class Cylinder(Solid):
    """Circular cylinder: axis along ``axis`` through ``center`` (the centre of its base), ``radius``, ``length``."""
    center: tuple
    axis: str
    radius: float
    length: float
    name: str | None = None

    def __post_init__(self):
        object.__setattr__(self, "center", _vec3(self.center, "cylinder center"))
        object.__setattr__(self, "axis", AXES[axis_index(self.axis)])
        for k in ("radius", "length"):
            v = getattr(self, k)
            if not (isinstance(v, (int, float, np.floating)) and math.isfinite(v) and v > 0):
                raise ValueError(f"cylinder {k} = {v!r} is invalid: it must be a number > 0 [mm]")
            object.__setattr__(self, k, float(v))

    def _local(self, x):
        a = axis_index(self.axis)
        o = [(a + 1) % 3, (a + 2) % 3]
        c = np.asarray(self.center)
        z = x[:, a] - c[a]
        r = np.hypot(x[:, o[0]] - c[o[0]], x[:, o[1]] - c[o[1]])
        return z, r

    def sdf(self, x):
        x = np.atleast_2d(x)
        z, r = self._local(x)
        dr = self.radius - r
        dz = np.minimum(z, self.length - z)
        inside = np.minimum(dr, dz)
        qr, qz = np.maximum(-dr, 0.0), np.maximum(-dz, 0.0)
        return np.where(inside >= 0, inside, -np.hypot(qr, qz))

    def surface_distance(self, x):
        return np.abs(self.sdf(x))

    def project(self, x):
        """Points x moved radially onto the lateral surface (the flat ends are planar: unchanged)."""
        x = np.array(x, float)
        a = axis_index(self.axis)
        o = [(a + 1) % 3, (a + 2) % 3]
        c = np.asarray(self.center)
        z, r = self._local(x)
        on_lateral = np.abs(r - self.radius) < np.minimum(np.abs(z), np.abs(self.length - z))
        s = np.where((r > 0) & on_lateral, self.radius / np.maximum(r, 1e-300), 1.0)
        for k in o:
            x[:, k] = c[k] + (x[:, k] - c[k]) * s
        return x

    def bounds(self):
        a = axis_index(self.axis)
        c = np.asarray(self.center)
        lo, hi = c - self.radius, c + self.radius
        lo[a], hi[a] = c[a], c[a] + self.length
        return lo, hi

    def occ(self, occ):
        d = np.zeros(3)
        d[axis_index(self.axis)] = self.length
        c = self.center
        return [(3, occ.addCylinder(c[0], c[1], c[2], d[0], d[1], d[2], self.radius))]

    def leaves(self):
        return [self]


def _polygon_sdf(P, q):
    """Signed distance of 2-D points q (n, 2) to the closed polygon P (m, 2): > 0 inside."""
    n = len(q)
    dmin = np.full(n, np.inf)
    inside = np.zeros(n, dtype=bool)
    m = len(P)
    for k in range(m):
        a, b = P[k], P[(k + 1) % m]
        e = b - a
        w = q - a
        t = np.clip((w @ e) / float(e @ e), 0.0, 1.0)
        d = w - t[:, None] * e[None, :]
        dmin = np.minimum(dmin, np.hypot(d[:, 0], d[:, 1]))
        cond = (a[1] > q[:, 1]) != (b[1] > q[:, 1])
        xint = a[0] + (q[:, 1] - a[1]) * e[0] / (e[1] if e[1] != 0 else 1e-300)
        inside ^= cond & (q[:, 0] < xint)
    return np.where(inside, dmin, -dmin)


@dataclass(frozen=True)
class Prism(Solid):
    """A 2-D ``polygon`` (vertices [(a, b), …] in the plane of the two other axes, in the order (y, z) for
    axis x, (z, x) for axis y, (x, y) for axis z) extruded along ``axis`` from ``lo`` to ``hi`` [mm]."""
    polygon: tuple
    axis: str
    lo: float
    hi: float
    name: str | None = None

    def __post_init__(self):
        P = np.asarray(self.polygon, dtype=float)
        if P.ndim != 2 or P.shape[1] != 2 or len(P) < 3 or not np.all(np.isfinite(P)):
            raise ValueError(f"prism polygon = {self.polygon!r} is invalid: give ≥ 3 vertices [[a, b], …] [mm]")
        area = 0.5 * float(np.sum(P[:, 0] * np.roll(P[:, 1], -1) - np.roll(P[:, 0], -1) * P[:, 1]))
        if abs(area) < 1e-12:
            raise ValueError(f"prism polygon = {self.polygon!r} has zero area")
        if area < 0:
            P = P[::-1]
        object.__setattr__(self, "polygon", tuple(map(tuple, P.tolist())))
        object.__setattr__(self, "axis", AXES[axis_index(self.axis)])
        if not (math.isfinite(self.lo) and math.isfinite(self.hi) and self.hi > self.lo):
            raise ValueError(f"prism lo = {self.lo!r}, hi = {self.hi!r} is invalid: need hi > lo [mm]")
        object.__setattr__(self, "lo", float(self.lo))
        object.__setattr__(self, "hi", float(self.hi))

    def _axes(self):
        a = axis_index(self.axis)
        return a, ((a + 1) % 3, (a + 2) % 3)

    def sdf(self, x):
        x = np.atleast_2d(x)
        a, (i, j) = self._axes()
        dp = _polygon_sdf(np.asarray(self.polygon), np.c_[x[:, i], x[:, j]])
        dz = np.minimum(x[:, a] - self.lo, self.hi - x[:, a])
        inside = np.minimum(dp, dz)
        return np.where(inside >= 0, inside, -np.hypot(np.maximum(-dp, 0.0), np.maximum(-dz, 0.0)))

    def surface_distance(self, x):
        return np.abs(self.sdf(x))

    def bounds(self):
        a, (i, j) = self._axes()
        P = np.asarray(self.polygon)
        lo, hi = np.zeros(3), np.zeros(3)
        lo[a], hi[a] = self.lo, self.hi
        lo[i], hi[i] = P[:, 0].min(), P[:, 0].max()
        lo[j], hi[j] = P[:, 1].min(), P[:, 1].max()
        return lo, hi

    def occ(self, occ):
        a, (i, j) = self._axes()
        pts = []
        for (u, v) in self.polygon:
            p = [0.0, 0.0, 0.0]
            p[a], p[i], p[j] = self.lo, u, v
            pts.append(occ.addPoint(*p))
        lines = [occ.addLine(pts[k], pts[(k + 1) % len(pts)]) for k in range(len(pts))]
        loop = occ.addCurveLoop(lines)
        surf = occ.addPlaneSurface([loop])
        d = [0.0, 0.0, 0.0]
        d[a] = self.hi - self.lo
        out = occ.extrude([(2, surf)], d[0], d[1], d[2])
        return [dt for dt in out if dt[0] == 3]

    def leaves(self):
        return [self]


# ------------------------------------------------------------------------------------------------- booleans
def _solid(s, what):
    if not isinstance(s, Solid):
        raise TypeError(f"{what} must be a Solid (Box, Cylinder, Prism or a boolean of them), got {type(s).__name__}")
    return s


@dataclass(frozen=True)
class Union(Solid):
    parts: tuple
    name: str | None = None

    def __post_init__(self):
        ps = tuple(_solid(p, "union part") for p in self.parts)
        if len(ps) < 1:
            raise ValueError("a union needs at least one part")
        object.__setattr__(self, "parts", ps)

    def sdf(self, x):
        return np.max(np.stack([p.sdf(x) for p in self.parts]), axis=0)

    def bounds(self):
        b = [p.bounds() for p in self.parts]
        return np.min([l for l, _ in b], axis=0), np.max([h for _, h in b], axis=0)

    def occ(self, occ):
        tags = [t for p in self.parts for t in p.occ(occ)]
        if len(tags) == 1:
            return tags
        out, _ = occ.fuse(tags[:1], tags[1:])
        return [t for t in out if t[0] == 3]

    def leaves(self):
        return [l for p in self.parts for l in p.leaves()]


@dataclass(frozen=True)
class Difference(Solid):
    base: Solid
    cut: Solid
    name: str | None = None

    def __post_init__(self):
        _solid(self.base, "difference base")
        _solid(self.cut, "difference cut")

    def sdf(self, x):
        return np.minimum(self.base.sdf(x), -self.cut.sdf(x))

    def bounds(self):
        return self.base.bounds()

    def occ(self, occ):
        a = self.base.occ(occ)
        b = self.cut.occ(occ)
        out, _ = occ.cut(a, b)
        return [t for t in out if t[0] == 3]

    def leaves(self):
        return self.base.leaves() + self.cut.leaves()


@dataclass(frozen=True)
class Intersection(Solid):
    a: Solid
    b: Solid
    name: str | None = None

    def __post_init__(self):
        _solid(self.a, "intersection operand")
        _solid(self.b, "intersection operand")

    def sdf(self, x):
        return np.minimum(self.a.sdf(x), self.b.sdf(x))

    def bounds(self):
        (l1, h1), (l2, h2) = self.a.bounds(), self.b.bounds()
        return np.maximum(l1, l2), np.minimum(h1, h2)

    def occ(self, occ):
        a = self.a.occ(occ)
        b = self.b.occ(occ)
        out, _ = occ.intersect(a, b)
        return [t for t in out if t[0] == 3]

    def leaves(self):
        return self.a.leaves() + self.b.leaves()
