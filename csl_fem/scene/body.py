"""A scene's body as a lattice specimen shape: CSG (csg.py) + named faces → :class:`csl_fem.geometry.shapes.Shape`.

Units: mm.

:class:`FaceSelector` names a part of the body's boundary by a plane (``axis``, ``value``) and an optional box it
must lie in. :class:`BodyShape` is the lattice zone of a body (the whole body, or body ∩ zone): it answers the
four questions the geometry pipeline asks (shapes.py) from the CSG tree, and takes the corners, edges and faces on
which surface nodes are laid from gmsh's OpenCASCADE model of the same solid, so notches, re-entrant corners,
cylinders and extruded polygons need no shape class of their own.

Face names (one vocabulary for the lattice, the FE parts and the fixtures), in this precedence:

1. the scene's named faces (:class:`FaceSelector`);
2. ``"interface"``: the zone boundary inside the body (lattice ↔ FE; only with a zone);
3. ``"x0"``, ``"x1"``, ``"y0"``, ``"y1"``, ``"z0"``, ``"z1"``: the body's bounding-box planes;
4. the name of the named primitive whose boundary the point lies on (e.g. a notch box ``name = "notch"``);
5. ``"surface"``: anything else.
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from ..geometry.shapes import Feature, Shape
from .csg import AXES, Cylinder, Difference, Intersection, Solid, axis_index

__all__ = ["FaceSelector", "BodyShape", "BBOX_FACES", "face_names_of"]

BBOX_FACES = ("x0", "x1", "y0", "y1", "z0", "z1")


@dataclass(frozen=True)
class FaceSelector:
    """The part of the body's boundary on the plane x_axis = ``value`` [mm] (within ``within`` = (lo, hi) if given)."""
    name: str
    axis: str
    value: float
    within: tuple | None = None

    def __post_init__(self):
        object.__setattr__(self, "axis", AXES[axis_index(self.axis)])
        if not (isinstance(self.value, (int, float)) and math.isfinite(self.value)):
            raise ValueError(f"face '{self.name}': value = {self.value!r} is invalid: a finite coordinate [mm]")
        if self.within is not None:
            lo, hi = (np.asarray(v, float) for v in self.within)
            if lo.shape != (3,) or hi.shape != (3,) or np.any(hi < lo):
                raise ValueError(f"face '{self.name}': within = {self.within!r} is invalid: [[x0, y0, z0], "
                                 "[x1, y1, z1]] with x1 ≥ x0 …")
            object.__setattr__(self, "within", (tuple(lo), tuple(hi)))

    def match(self, x, tol):
        a = axis_index(self.axis)
        ok = np.abs(x[:, a] - self.value) <= tol
        if self.within is not None:
            lo, hi = (np.asarray(v) for v in self.within)
            ok &= np.all((x >= lo - tol) & (x <= hi + tol), axis=1)
        return ok


def face_names_of(body: Solid, faces=(), zone: Solid | None = None) -> tuple:
    names = [f.name for f in faces]
    if zone is not None:
        names.append("interface")
    names += list(BBOX_FACES)
    for leaf in body.leaves():
        if leaf.name and leaf.name not in names:
            names.append(leaf.name)
    names.append("surface")
    return tuple(names)


def classify_points(x, body: Solid, face_names, faces=(), zone: Solid | None = None, tol=1e-6, tol_interface=None,
                    tol_curved=None):
    """Index into ``face_names`` of each boundary point x (n, 3) (module docstring for the precedence)."""
    x = np.atleast_2d(np.asarray(x, float))
    n = len(x)
    out = np.full(n, -1, dtype=np.int64)
    lo, hi = body.bounds()
    free = np.ones(n, dtype=bool)

    def assign(mask, name):
        m = mask & free
        out[m] = face_names.index(name)
        free[m] = False

    for f in faces:
        assign(f.match(x, tol), f.name)
    if zone is not None:
        ti = tol_interface if tol_interface is not None else tol
        assign((body.sdf(x) > ti) & (np.abs(zone.sdf(x)) <= max(ti, tol)), "interface")
    for k, nm in enumerate(BBOX_FACES):
        a, side = divmod(k, 2)
        c = hi[a] if side else lo[a]
        assign(np.abs(x[:, a] - c) <= tol, nm)
    named = [lf for lf in body.leaves() if lf.name]
    if named and free.any():
        tc = tol_curved if tol_curved is not None else tol
        D = np.stack([lf.surface_distance(x) for lf in body.leaves()])
        best = np.argmin(D, axis=0)
        leaves = body.leaves()
        for k, lf in enumerate(leaves):
            if lf.name:   # planar primitives: the triangles lie on the face; curved ones: within the chord error
                assign((best == k) & (D[k] <= (tc if isinstance(lf, Cylinder) else tol)), lf.name)
    assign(np.ones(n, dtype=bool), "surface")
    return out


def _tri_sampler(T, project):
    """Uniform sampler on the triangles T (m, 3, 3) (area-weighted), optionally projected onto a curved surface."""
    a = np.linalg.norm(np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]), axis=1) / 2
    cdf = np.cumsum(a)
    cdf /= cdf[-1]

    def sample(rng, n):
        k = np.minimum(np.searchsorted(cdf, rng.random(n)), len(T) - 1)
        u, v = rng.random(n), rng.random(n)
        flip = u + v > 1
        u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
        p = T[k, 0] + u[:, None] * (T[k, 1] - T[k, 0]) + v[:, None] * (T[k, 2] - T[k, 0])
        return project(p) if project is not None else p
    return sample


def _polyline_sampler(P):
    """Uniform sampler by arc length along the polyline P (m, 3)."""
    seg = np.linalg.norm(np.diff(P, axis=0), axis=1)
    s = np.r_[0.0, np.cumsum(seg)]

    def sample(rng, n):
        t = rng.random(n) * s[-1]
        k = np.clip(np.searchsorted(s, t) - 1, 0, len(seg) - 1)
        w = ((t - s[k]) / np.maximum(seg[k], 1e-300))[:, None]
        return P[k] * (1 - w) + P[k + 1] * w
    return sample


class BodyShape(Shape):
    """The lattice part of a scene's body: ``body`` (whole) or ``body ∩ zone``, with the scene's named faces.

    Args:
        body: the specimen (:class:`~csl_fem.scene.csg.Solid`) [mm].
        faces: :class:`FaceSelector` list (names of parts of the boundary).
        zone: the lattice zone (a Solid) or None (the whole body is lattice).
        name: label.
    """

    def __init__(self, body: Solid, faces=(), zone: Solid | None = None, name="body"):
        self.body = body
        self.zone = zone
        self.solid = body if zone is None else Intersection(body, zone)
        self.faces = tuple(faces)
        self.name = name
        self.face_names = face_names_of(body, self.faces, zone)
        lo, hi = self.solid.bounds()
        self._lo, self._hi = np.asarray(lo, float), np.asarray(hi, float)
        self._diag = float(np.linalg.norm(self._hi - self._lo))
        self._occ = None   # (volume, corners, curves [(length, polyline)], surfaces [(area, triangles, curved)])
        self._spacing = None

    # --------------------------------------------------------------------------------------- occ data
    def _occ_data(self, spacing):
        if self._occ is not None:
            return self._occ
        from .. import compat
        lc = max(spacing, 1e-3 * self._diag)
        with compat.gmsh_session() as g:
            g.model.add("lattice_zone")
            occ = g.model.occ
            vols = self.solid.occ(occ)
            occ.synchronize()
            if not vols:
                raise ValueError(f"the lattice zone of '{self.name}' is empty: the zone does not overlap the body")
            volume = float(sum(occ.getMass(3, t) for _, t in vols))
            corners = np.array([g.model.getValue(0, t, []) for _, t in g.model.getEntities(0)], float).reshape(-1, 3)
            g.option.setNumber("General.NumThreads", 1)
            g.option.setNumber("Mesh.MeshSizeMax", lc)
            g.option.setNumber("Mesh.MeshSizeMin", 0.1 * lc)
            g.option.setNumber("Mesh.MeshSizeFromCurvature", 12)
            g.model.mesh.generate(2)
            curves = []
            for _, t in g.model.getEntities(1):
                length = float(occ.getMass(1, t))
                b0, b1 = g.model.getParametrizationBounds(1, t)
                npts = max(2, int(math.ceil(length / (0.05 * spacing))) + 1)
                par = np.linspace(b0[0], b1[0], npts)
                P = np.asarray(g.model.getValue(1, t, par), float).reshape(-1, 3)
                curves.append((length, P))
            surfaces = []
            ntags, xyz, _ = g.model.mesh.getNodes()
            X = np.asarray(xyz, float).reshape(-1, 3)
            order = np.argsort(ntags)
            ntags = np.asarray(ntags)[order]
            X = X[order]
            for _, t in g.model.getEntities(2):
                et, _, en = g.model.mesh.getElements(2, t)
                tri = [np.asarray(e, np.int64).reshape(-1, 3) for ty, e in zip(et, en) if int(ty) == 2]
                if not tri:
                    continue
                T = X[np.searchsorted(ntags, np.concatenate(tri))]
                curved = g.model.getType(2, t) != "Plane"
                surfaces.append((float(occ.getMass(2, t)), T, curved))
        self._occ = (volume, corners, curves, surfaces)
        return self._occ

    def _project(self, p):
        cyl = [lf for lf in self.solid.leaves() if isinstance(lf, Cylinder)]
        if not cyl:
            return p
        D = np.stack([c.surface_distance(p) for c in cyl])
        best = np.argmin(D, axis=0)
        out = p.copy()
        for k, c in enumerate(cyl):
            m = best == k
            if m.any():
                out[m] = c.project(p[m])
        return out

    # ------------------------------------------------------------------------------------ Shape API
    def bounds(self):
        return self._lo.copy(), self._hi.copy()

    @property
    def volume(self):
        return self._occ_data(self._spacing or 0.05 * self._diag)[0]

    def signed_distance(self, x):
        return self.solid.sdf(np.atleast_2d(np.asarray(x, float)))

    def features(self, spacing):
        self._spacing = spacing
        _, corners, curves, surfaces = self._occ_data(spacing)
        feats = []
        if len(corners):
            feats.append(Feature("corner", 0.0, -1, None, corners.copy()))
        for length, P in curves:
            feats.append(Feature("edge", length, -1, _polyline_sampler(P)))
        tol = self._tol()
        for i, (length, P) in enumerate(curves):
            sp = self._thin_spacing(P, spacing)
            if sp < spacing:
                feats[i + (1 if len(corners) else 0)] = Feature("edge", length, -1, _polyline_sampler(P), spacing=sp)
        for area, T, curved in surfaces:
            c = T.mean(axis=1)
            if curved:
                c = self._project(c)
            tags = self._classify_points(c, tol)
            tag = int(np.bincount(tags).argmax())
            sp = self._thin_spacing(c, spacing)
            feats.append(Feature("face", area, tag, _tri_sampler(T, self._project if curved else None),
                                 spacing=sp if sp < spacing else None))
        return feats

    def _cut_leaves(self):
        """Primitives subtracted from the body (voids: notches, slots), with their smallest extent [mm]."""
        out = []

        def walk(s, cut):
            if isinstance(s, Difference):
                walk(s.base, cut)
                walk(s.cut, True)
            elif hasattr(s, "parts"):
                for p in s.parts:
                    walk(p, cut)
            elif isinstance(s, Intersection):
                walk(s.a, cut)
                walk(s.b, cut)
            elif cut:
                lo, hi = s.bounds()
                out.append((s, float(np.min(np.asarray(hi) - np.asarray(lo)))))
        walk(self.body, False)
        return out

    def _thin_spacing(self, pts, spacing):
        """min(spacing, width of a void whose boundary all of ``pts`` lie on): a notch narrower than the surface
        spacing is only represented by the lattice if its faces carry nodes at most one notch width apart
        (docs/geometry.md, "Thin notches")."""
        sp = spacing
        tol = 1e-6 * self._diag + 1e-9
        for leaf, w in self._cut_leaves():
            if w < sp and np.all(leaf.surface_distance(np.atleast_2d(pts)) <= tol):
                sp = w
        return sp

    def _tol(self):
        return 1e-6 * self._diag + 1e-9

    def _classify_points(self, x, tol):
        s = self._spacing or 0.02 * self._diag
        return classify_points(x, self.body, self.face_names, self.faces, self.zone, tol=tol,
                               tol_interface=0.05 * s, tol_curved=0.25 * s)

    def tets_in_void(self, P, tol):
        """A tetrahedron is in a void if any of 47 points on it (centroid, face centroids, 7 points per edge) lies
        outside the solid by more than ``tol`` (notches, re-entrant corners of the convex hull)."""
        P = np.asarray(P, float)
        nt = len(P)
        pts = [P.mean(axis=1)]
        for f in range(4):
            pts.append((P.sum(axis=1) - P[:, f]) / 3.0)
        for i in range(4):
            for j in range(i + 1, 4):
                for t in np.arange(1, 8) / 8.0:
                    pts.append(P[:, i] * (1 - t) + P[:, j] * t)
        out = np.zeros(nt, dtype=bool)
        chunk = 20000
        for k0 in range(0, nt, chunk):
            Q = np.stack([p[k0:k0 + chunk] for p in pts], axis=1)     # (c, 47, 3)
            d = self.solid.sdf(Q.reshape(-1, 3)).reshape(Q.shape[:2])
            out[k0:k0 + chunk] = np.any(d < -max(tol, self._tol()), axis=1)
        return out

    def classify(self, tri):
        tri = np.asarray(tri, float)
        c = tri.mean(axis=1)
        tags = self._classify_points(c, self._tol())
        if self.zone is not None and len(tri):
            # a sliver of the interface along its edge with an outer face (centroid closer to that face than
            # tol_interface) has its three vertices on the zone's boundary and its centroid inside the body: it is
            # interface, not "surface" (a hole in the interface face the FE part is tied to otherwise)
            s = self._spacing or 0.02 * self._diag
            ti = max(0.05 * s, self._tol())
            cand = np.flatnonzero(tags == self.face_names.index("surface"))
            if len(cand):
                v = tri[cand].reshape(-1, 3)
                on_zone = np.all(np.abs(self.zone.sdf(v)).reshape(-1, 3) <= ti, axis=1)
                inside = self.body.sdf(c[cand]) > self._tol()
                tags[cand[on_zone & inside]] = self.face_names.index("interface")
        return tags

    def interface_tags(self):
        return tuple(i for i, f in enumerate(self.face_names) if f == "interface")

    def params(self):
        return {"shape": "scene-body", "name": self.name, "bounds": [self._lo.tolist(), self._hi.tolist()],
                "faces": list(self.face_names), "zone": self.zone is not None}
