"""Gmsh (OpenCASCADE kernel) builders of the elastic FE regions coupled to the CSL lattice.

Units: mm (lengths, mesh sizes).  Every builder works on the *current* gmsh session (use
:func:`csl_fem.compat.gmsh_session`), creates a new model, generates a linear-tetrahedron 3-D mesh and
returns a dict ``{"groups": {name: (dim, tag)}, "n_nodes": int, "n_tets": int}``.

Physical groups are the contract with :class:`csl_fem.fe.region.ElasticRegionSpec`:

* :func:`build_steel_beam` — the steel loading beam of the four-point-shear test (paper Sect. 6):
  ``"interface_1"``, ``"interface_2"`` (bearing patches on its bottom face, glued to the specimen),
  ``"actuator"`` (patch — or hinge line — on its top face, the actuator's kinematic BC),
  ``"steel"`` (the volume).
* :func:`build_elastic_block` — an elastic block continuing a lattice zone (far field):
  ``"interface"`` (face glued to the lattice), ``"loaded"`` (opposite face, by default),
  optional ``"support"`` and any extra named faces, ``"domain"`` (the volume).

* :func:`build_steel_beam_y`, :func:`build_rocker_pad_y`, :func:`build_block_y` — the four-point-shear parts with
  **y up** (the specimen's depth axis, z across the thickness): the lever beam with hinge lines ``"apex_1"``,
  ``"apex_2"``, ``"actuator"``; a triangular rocker pad (``"base"`` glued to the specimen, ``"apex"`` knife edge);
  an end block (``"interface"``, optional ``"support"`` line and ``"bearing"`` strip).  They are separate builders,
  not an ``up`` argument of the z-up ones: their parts differ (hinge lines, not bearing strips), and moved unchanged
  they give the same meshes as before, node for node.

Helpers for new builders (public; the former ``_``-names stay as aliases): :func:`set_common_options`,
:func:`surfaces_in_box`, :func:`curves_in_box`, :func:`set_size_on`, :func:`finish`, :func:`xz_rectangle`,
:func:`transfinite_strip`.

Meshing is deterministic (single thread, fixed algorithms): the same arguments give the same node
numbering on every machine with the same gmsh version.  The scripts ``meshes/steel_beam.py`` and
``meshes/elastic_block.py`` write these meshes to ``.msh`` files.
"""
from __future__ import annotations

import math
import typing

import numpy as np

__all__ = ["build_steel_beam", "build_elastic_block", "build_steel_beam_y", "build_rocker_pad_y", "build_block_y",
           "write_msh", "FACES", "set_common_options", "surfaces_in_box", "curves_in_box", "set_size_on", "finish",
           "xz_rectangle", "transfinite_strip"]

#: face keys of an axis-aligned box accepted by :func:`build_elastic_block`
FACES = ("xmin", "xmax", "ymin", "ymax", "zmin", "zmax")


def _gmsh():
    import gmsh
    return gmsh


def set_common_options(lc_max: float, lc_min: float, algorithm3d: int = 1) -> None:
    """The meshing options of every builder, on the current gmsh session: one thread (deterministic node
    numbering), Frontal-Delaunay 2-D, ``algorithm3d`` 3-D (1 = Delaunay), linear elements, optimisation on, element
    sizes in [lc_min, lc_max] [mm] taken from the points and extended from the boundary (no curvature sizing)."""
    g = _gmsh()
    g.option.setNumber("General.NumThreads", 1)
    g.option.setNumber("Mesh.Algorithm", 6)        # Frontal-Delaunay 2-D
    g.option.setNumber("Mesh.Algorithm3D", int(algorithm3d))  # 1 = Delaunay
    g.option.setNumber("Mesh.MeshSizeMax", float(lc_max))
    g.option.setNumber("Mesh.MeshSizeMin", float(lc_min))
    g.option.setNumber("Mesh.MeshSizeFromPoints", 1)
    g.option.setNumber("Mesh.MeshSizeExtendFromBoundary", 1)
    g.option.setNumber("Mesh.MeshSizeFromCurvature", 0)
    g.option.setNumber("Mesh.ElementOrder", 1)
    g.option.setNumber("Mesh.Optimize", 1)


def surfaces_in_box(lo, hi, eps):
    """Tags of the surfaces of the current (synchronised) model inside the box [lo − eps, hi + eps] [mm]; a flat box
    (lo = hi along one axis) finds the faces in that plane."""
    g = _gmsh()
    return [t for (d, t) in g.model.getEntitiesInBoundingBox(
        lo[0] - eps, lo[1] - eps, lo[2] - eps, hi[0] + eps, hi[1] + eps, hi[2] + eps, 2)]


def curves_in_box(lo, hi, eps):
    """Tags of the curves of the current (synchronised) model inside the box [lo − eps, hi + eps] [mm] (e.g. a line
    across the thickness: lo, hi its two end points)."""
    g = _gmsh()
    return [t for (d, t) in g.model.getEntitiesInBoundingBox(
        lo[0] - eps, lo[1] - eps, lo[2] - eps, hi[0] + eps, hi[1] + eps, hi[2] + eps, 1)]


def set_size_on(dim_tags, size):
    """Element size ``size`` [mm] at every point on the boundary of the entities ``dim_tags`` [(dim, tag), …]."""
    g = _gmsh()
    pts = g.model.getBoundary(dim_tags, combined=False, oriented=False, recursive=True)
    pts = sorted({t for (d, t) in pts if d == 0})
    if pts:
        g.model.mesh.setSize([(0, t) for t in pts], float(size))


def finish(groups: dict) -> dict:
    """Generate the 3-D mesh of the current model and return the builders' result ``{"groups": groups, "n_nodes":
    int, "n_tets": int}`` (``groups``: {name: (dim, physical tag)}, as given)."""
    g = _gmsh()
    g.model.mesh.generate(3)
    ntags, _, _ = g.model.mesh.getNodes()
    et, etags, _ = g.model.mesh.getElements(3)
    ntet = int(sum(len(t) for ty, t in zip(et, etags) if int(ty) == 4))
    return {"groups": groups, "n_nodes": int(len(ntags)), "n_tets": ntet}


def xz_rectangle(occ, x0, y, z0, dx, dz):
    """An OCC rectangle in the plane y = const [mm]: x ∈ [x0, x0+dx], z ∈ [z0, z0+dz] (returns its surface tag)."""
    r = occ.addRectangle(x0, 0.0, 0.0, dx, dz)          # in the x–y plane: x ∈ [x0, x0+dx], y ∈ [0, dz]
    occ.rotate([(2, r)], 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, math.pi / 2)   # (x, y, 0) → (x, 0, y)
    occ.translate([(2, r)], 0.0, y, z0)
    return r


def transfinite_strip(g, surf, divisions):
    """Structured nodes on a rectangular strip normal to y: its x-edges get divisions[0]+1 nodes, its z-edges
    divisions[1]+1 (``g``: the gmsh module, ``surf``: the surface tag)."""
    curves = [t for (d, t) in g.model.getBoundary([(2, surf)], combined=False, oriented=False) if d == 1]
    for cv in curves:
        lo = np.array(g.model.getBoundingBox(1, cv)[:3])
        hi = np.array(g.model.getBoundingBox(1, cv)[3:])
        along_x = (hi - lo)[0] > (hi - lo)[2]
        g.model.mesh.setTransfiniteCurve(cv, int(divisions[0 if along_x else 1]) + 1)
    g.model.mesh.setTransfiniteSurface(surf)


# the former private names (kept for old callers)
_set_common_options = set_common_options
_surfaces_in_box = surfaces_in_box
_curves_in_box = curves_in_box
_set_size_on = set_size_on
_finish = finish


def build_steel_beam(length: float = 480.0, height: float = 60.0, thickness: float = 100.0,
                     x_bearings: typing.Sequence[float] = (40.0, 440.0), bearing_width: float = 10.0,
                     x_actuator: typing.Optional[float] = None, actuator_width: float = 10.0,
                     actuator: str = "patch", origin: typing.Sequence[float] = (0.0, 0.0, 0.0),
                     lc: typing.Optional[float] = None, lc_patch: typing.Optional[float] = None,
                     model_name: str = "steel_beam") -> dict:
    """Steel loading beam (prism) bearing on a specimen through two bottom patches.

    Geometry [mm]: x ∈ [x0, x0+length] (beam axis), y ∈ [y0, y0+thickness], z ∈ [z0, z0+height] with
    ``origin = (x0, y0, z0)``; z0 is the specimen's top surface.  Bearing patch i is the strip
    ``|x − x_bearings[i]| ≤ bearing_width/2`` of the bottom face across the whole thickness
    (``"interface_1"``, ``"interface_2"``; x_bearings are absolute x coordinates).  The actuator acts on
    the top face at ``x_actuator`` (default: the lever point giving F_1/F_2 = 20, i.e. the paper's
    c/D = 0.2 case F_2 = 0.05 F_1): ``actuator="patch"`` → strip of width ``actuator_width``;
    ``actuator="line"`` → a hinge line across the thickness (a knife edge: log-singular in 3-D, use with
    a coarse mesh only).

    Args:
        lc: target element size [mm] (default height/3).
        lc_patch: element size on the patches [mm] (default min(lc, bearing_width/2)).
    Returns:
        dict with ``groups`` {name: (dim, tag)}, ``n_nodes``, ``n_tets``.
    """
    g = _gmsh()
    x0, y0, z0 = (float(v) for v in origin)
    L, H, T = float(length), float(height), float(thickness)
    if len(x_bearings) != 2:
        raise ValueError("x_bearings must hold two absolute x coordinates [mm]")
    xb = [float(v) for v in x_bearings]
    if x_actuator is None:
        x_actuator = xb[0] + (xb[1] - xb[0]) / 21.0
    xa = float(x_actuator)
    wb, wa = float(bearing_width), float(actuator_width)
    for name, xc, w in (("bearing 1", xb[0], wb), ("bearing 2", xb[1], wb), ("actuator", xa, wa)):
        if not (x0 < xc - w / 2 and xc + w / 2 < x0 + L):
            raise ValueError(f"{name} patch [{xc - w / 2}, {xc + w / 2}] mm is not strictly inside the beam "
                             f"[{x0}, {x0 + L}] mm")
    if actuator not in ("patch", "line"):
        raise ValueError("actuator must be 'patch' or 'line'")
    lc = float(lc) if lc is not None else H / 3.0
    lc_patch = float(lc_patch) if lc_patch is not None else min(lc, wb / 2.0)
    g.model.add(model_name)
    _set_common_options(lc, min(lc, lc_patch) * 0.2)
    occ = g.model.occ
    box = occ.addBox(x0, y0, z0, L, T, H)
    tools = [(2, occ.addRectangle(xb[0] - wb / 2, y0, z0, wb, T)),
             (2, occ.addRectangle(xb[1] - wb / 2, y0, z0, wb, T))]
    if actuator == "patch":
        tools.append((2, occ.addRectangle(xa - wa / 2, y0, z0 + H, wa, T)))
    else:
        p1 = occ.addPoint(xa, y0, z0 + H)
        p2 = occ.addPoint(xa, y0 + T, z0 + H)
        tools.append((1, occ.addLine(p1, p2)))
    occ.fragment([(3, box)], tools)
    occ.synchronize()
    eps = 1e-6 * max(L, H, T)
    vols = [t for (d, t) in g.model.getEntities(3)]
    s1 = _surfaces_in_box((xb[0] - wb / 2, y0, z0), (xb[0] + wb / 2, y0 + T, z0), eps)
    s2 = _surfaces_in_box((xb[1] - wb / 2, y0, z0), (xb[1] + wb / 2, y0 + T, z0), eps)
    if actuator == "patch":
        sa = _surfaces_in_box((xa - wa / 2, y0, z0 + H), (xa + wa / 2, y0 + T, z0 + H), eps)
        adim = 2
    else:
        sa = _curves_in_box((xa, y0, z0 + H), (xa, y0 + T, z0 + H), eps)
        adim = 1
    if len(vols) != 1 or len(s1) != 1 or len(s2) != 1 or len(sa) != 1:
        raise RuntimeError(f"unexpected OCC fragment result: volumes {vols}, patches {s1}, {s2}, {sa}")
    g.model.mesh.setSize(g.model.getEntities(0), lc)
    _set_size_on([(2, s1[0]), (2, s2[0])], lc_patch)
    _set_size_on([(adim, sa[0])], lc_patch)
    groups = {}
    groups["steel"] = (3, g.model.addPhysicalGroup(3, vols))
    groups["interface_1"] = (2, g.model.addPhysicalGroup(2, s1))
    groups["interface_2"] = (2, g.model.addPhysicalGroup(2, s2))
    groups["actuator"] = (adim, g.model.addPhysicalGroup(adim, sa))
    for name, (d, t) in groups.items():
        g.model.setPhysicalName(d, t, name)
    return _finish(groups)


def build_elastic_block(size: typing.Sequence[float] = (100.0, 100.0, 100.0),
                        origin: typing.Sequence[float] = (0.0, 0.0, 0.0), interface: str = "zmin",
                        loaded: typing.Optional[str] = "zmax", support: typing.Optional[str] = None,
                        extra_groups: typing.Optional[typing.Mapping[str, str]] = None,
                        lc: typing.Optional[float] = None, lc_interface: typing.Optional[float] = None,
                        model_name: str = "elastic_block") -> dict:
    """Axis-aligned elastic block continuing a lattice zone.

    Geometry [mm]: ``origin + [0, size]``.  Faces are named by the keys of :data:`FACES`
    (``"zmin"`` is the face z = origin_z, ...).  Physical surfaces: ``"interface"`` (glued to the lattice),
    ``"loaded"`` and ``"support"`` if given, plus ``extra_groups`` {group name: face key}; a face may be
    in several groups.  E.g. a prism in tension, half lattice / half FE: the lattice occupies
    z < origin_z, the block's ``"interface"`` is ``"zmin"`` and its ``"loaded"`` face ``"zmax"``.

    Args:
        lc: element size [mm] (default min(size)/4).
        lc_interface: element size on the interface face [mm] (default lc) — this sets n3, the
            number of condensed interface DOFs (≈ 3 × area / (0.43 lc_interface²)).
    """
    g = _gmsh()
    o = np.asarray(origin, dtype=float)
    s = np.asarray(size, dtype=float)
    if s.shape != (3,) or np.any(s <= 0):
        raise ValueError("size must be three positive lengths [mm]")
    names = {"interface": interface}
    if loaded is not None:
        names["loaded"] = loaded
    if support is not None:
        names["support"] = support
    for k, v in (extra_groups or {}).items():
        names[str(k)] = v
    for k, v in names.items():
        if v not in FACES:
            raise ValueError(f"group {k!r}: face {v!r} is not one of {FACES}")
    lc = float(lc) if lc is not None else float(s.min()) / 4.0
    lci = float(lc_interface) if lc_interface is not None else lc
    g.model.add(model_name)
    _set_common_options(max(lc, lci), min(lc, lci) * 0.2)
    occ = g.model.occ
    vol = occ.addBox(*o, *s)
    occ.synchronize()
    eps = 1e-6 * float(s.max())
    lo, hi = o, o + s

    def face(key):
        axis = "xyz".index(key[0])
        val = lo[axis] if key.endswith("min") else hi[axis]
        a, b = lo.copy(), hi.copy()
        a[axis] = b[axis] = val
        f = _surfaces_in_box(a, b, eps)
        if len(f) != 1:
            raise RuntimeError(f"face {key}: found surfaces {f}")
        return f[0]

    g.model.mesh.setSize(g.model.getEntities(0), lc)
    _set_size_on([(2, face(interface))], lci)
    groups = {"domain": (3, g.model.addPhysicalGroup(3, [vol]))}
    for k, v in names.items():
        groups[k] = (2, g.model.addPhysicalGroup(2, [face(v)]))
    for name, (d, t) in groups.items():
        g.model.setPhysicalName(d, t, name)
    return _finish(groups)


# --------------------------------------------------------------------------------------- y-up builders
# The four-point-shear parts of the paper (Sect. 6) with y up (the specimen's depth axis) and z across the
# thickness, the axes of csl_fem.geometry's beams — unlike the z-up build_steel_beam / build_elastic_block above.
# (Separate builders, not an ``up`` argument: their parts differ — hinge lines, not bearing strips.)
# Units: mm.  Moved here from problems/four_point_shear.py unchanged (same meshes).

def build_steel_beam_y(length, height, thickness, x_apex, x_actuator, origin=(0.0, 0.0, 0.0), lc=None,
                       lc_patch=5.0, n_line=None, model_name="steel_beam_y"):
    """Steel loading beam with y up (the specimen's depth axis): x ∈ [x0, x0 + length], y ∈ [y0, y0 + height],
    z ∈ [z0, z0 + thickness]. Groups: "apex_1", "apex_2" = lines across the thickness at x = x_apex[i] on the bottom
    face, where the rocker pads (:func:`build_rocker_pad_y`) touch it (``n_line`` structured nodes, identical to the
    pads' apex lines); "actuator" = the hinge line across the thickness at x = x_actuator on the top face; "steel"."""
    g = _gmsh()
    x0, y0, z0 = (float(v) for v in origin)
    L, H, T = float(length), float(height), float(thickness)
    lc = float(lc) if lc is not None else H / 3.0
    g.model.add(model_name)
    set_common_options(lc, min(lc, lc_patch) * 0.2)
    occ = g.model.occ
    beam = occ.addBox(x0, y0, z0, L, H, T)
    lines = [(1, occ.addLine(occ.addPoint(xx, yy, z0), occ.addPoint(xx, yy, z0 + T)))
             for xx, yy in ((x_apex[0], y0), (x_apex[1], y0), (x_actuator, y0 + H))]
    occ.fragment([(3, beam)], lines)
    occ.synchronize()
    eps = 1e-6 * max(L, H, T)
    vols = [t for (d, t) in g.model.getEntities(3)]
    found = [curves_in_box((xx, yy, z0), (xx, yy, z0 + T), eps)
             for xx, yy in ((x_apex[0], y0), (x_apex[1], y0), (x_actuator, y0 + H))]
    if len(vols) != 1 or any(len(q) != 1 for q in found):
        raise RuntimeError(f"unexpected OCC result: volumes {vols}, lines {found}")
    g.model.mesh.setSize(g.model.getEntities(0), lc)
    for q in found:
        set_size_on([(1, q[0])], lc_patch)
    if n_line is not None:
        for q in found[:2]:
            g.model.mesh.setTransfiniteCurve(q[0], int(n_line))
    groups = {"steel": (3, g.model.addPhysicalGroup(3, vols)),
              "apex_1": (1, g.model.addPhysicalGroup(1, found[0])),
              "apex_2": (1, g.model.addPhysicalGroup(1, found[1])),
              "actuator": (1, g.model.addPhysicalGroup(1, found[2]))}
    for name, (d, t) in groups.items():
        g.model.setPhysicalName(d, t, name)
    return finish(groups)


def build_rocker_pad_y(x_center, y_base, width, height, thickness, down=False, lc_patch=5.0, base_divisions=None,
                       n_line=None, model_name="rocker_pad"):
    """Steel rocker pad: a triangular prism across the thickness z ∈ [0, thickness] with its base x ∈ x_center ±
    width/2 on the plane y = y_base (group "base", glued to the specimen; ``base_divisions`` = (n_x, n_z) makes it
    structured) and its apex line at x = x_center, y = y_base ± height (+ upwards for a loading pad under the steel
    beam, − with ``down`` for a support pad; group "apex", ``n_line`` structured nodes). A load or support acting on
    the apex line only transmits no moment about z: the pad is a hinge (a knife edge)."""
    g = _gmsh()
    w, h, T = float(width), float(height), float(thickness)
    ya = y_base - h if down else y_base + h
    lcp = min(lc_patch, w / 2)
    g.model.add(model_name)
    set_common_options(lcp, lcp * 0.2)
    occ = g.model.occ
    pts = [occ.addPoint(x_center - w / 2, y_base, 0.0), occ.addPoint(x_center + w / 2, y_base, 0.0),
           occ.addPoint(x_center, ya, 0.0)]
    ls = [occ.addLine(pts[0], pts[1]), occ.addLine(pts[1], pts[2]), occ.addLine(pts[2], pts[0])]
    tri = occ.addPlaneSurface([occ.addCurveLoop(ls)])
    occ.extrude([(2, tri)], 0.0, 0.0, T)
    occ.synchronize()
    eps = 1e-6 * max(w, h, T)
    vols = [t for (d, t) in g.model.getEntities(3)]
    base = surfaces_in_box((x_center - w / 2, y_base, 0.0), (x_center + w / 2, y_base, T), eps)
    apex = curves_in_box((x_center, ya, 0.0), (x_center, ya, T), eps)
    if len(vols) != 1 or len(base) != 1 or len(apex) != 1:
        raise RuntimeError(f"unexpected OCC result: volumes {vols}, base {base}, apex {apex}")
    g.model.mesh.setSize(g.model.getEntities(0), lcp)
    if base_divisions is not None:
        transfinite_strip(g, base[0], base_divisions)
    if n_line is not None:
        g.model.mesh.setTransfiniteCurve(apex[0], int(n_line))
    groups = {"pad": (3, g.model.addPhysicalGroup(3, vols)), "base": (2, g.model.addPhysicalGroup(2, base)),
              "apex": (1, g.model.addPhysicalGroup(1, apex))}
    for name, (d, t) in groups.items():
        g.model.setPhysicalName(d, t, name)
    return finish(groups)


def build_block_y(size, origin, interface, lc, lc_interface, support_x=None, strip_x=None, strip_width=None,
                  strip_divisions=None, lc_patch=5.0, model_name="end_block"):
    """Elastic end block with y up: box origin + [0, size]; group "interface" = face ``interface`` ("xmin"/"xmax");
    optional "support" = knife-edge line across the thickness at x = support_x on the bottom face y = y0; optional
    "bearing" = structured strip |x − strip_x| ≤ strip_width/2 on the top face; volume "domain"."""
    g = _gmsh()
    o = np.asarray(origin, float)
    s = np.asarray(size, float)
    g.model.add(model_name)
    set_common_options(max(lc, lc_interface), min(lc, lc_interface, lc_patch) * 0.2)
    occ = g.model.occ
    box = occ.addBox(*o, *s)
    tools = []
    if support_x is not None:
        tools.append((1, occ.addLine(occ.addPoint(support_x, o[1], o[2]), occ.addPoint(support_x, o[1], o[2] + s[2]))))
    if strip_x is not None:
        tools.append((2, xz_rectangle(occ, strip_x - strip_width / 2, o[1] + s[1], o[2], strip_width, s[2])))
    if tools:
        occ.fragment([(3, box)], tools)
    occ.synchronize()
    eps = 1e-6 * float(s.max())
    vols = [t for (d, t) in g.model.getEntities(3)]
    xi = o[0] if interface == "xmin" else o[0] + s[0]
    face = surfaces_in_box((xi, o[1], o[2]), (xi, o[1] + s[1], o[2] + s[2]), eps)
    if len(vols) != 1 or len(face) != 1:
        raise RuntimeError(f"unexpected OCC result: volumes {vols}, interface {face}")
    g.model.mesh.setSize(g.model.getEntities(0), lc)
    set_size_on([(2, face[0])], lc_interface)
    groups = {"domain": (3, g.model.addPhysicalGroup(3, vols)), "interface": (2, g.model.addPhysicalGroup(2, face))}
    if support_x is not None:
        sup = curves_in_box((support_x, o[1], o[2]), (support_x, o[1], o[2] + s[2]), eps)
        if len(sup) != 1:
            raise RuntimeError(f"support line: found curves {sup}")
        set_size_on([(1, sup[0])], lc_patch)
        groups["support"] = (1, g.model.addPhysicalGroup(1, sup))
    if strip_x is not None:
        yt = o[1] + s[1]
        st = surfaces_in_box((strip_x - strip_width / 2, yt, o[2]), (strip_x + strip_width / 2, yt, o[2] + s[2]), eps)
        if len(st) != 1:
            raise RuntimeError(f"bearing strip: found surfaces {st}")
        set_size_on([(2, st[0])], lc_patch)
        if strip_divisions is not None:
            transfinite_strip(g, st[0], strip_divisions)
        groups["bearing"] = (2, g.model.addPhysicalGroup(2, st))
    for name, (d, t) in groups.items():
        g.model.setPhysicalName(d, t, name)
    return finish(groups)


def write_msh(builder: typing.Callable[..., dict], path: str, **kwargs) -> dict:
    """Run ``builder(**kwargs)`` in a fresh gmsh session and write the mesh (MSH 4.1) to ``path``."""
    from csl_fem.compat import gmsh_session
    with gmsh_session() as g:
        info = builder(**kwargs)
        g.option.setNumber("Mesh.MshFileVersion", 4.1)
        g.option.setNumber("Mesh.SaveAll", 0)
        g.write(str(path))
        g.model.remove()
    return info
