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

Meshing is deterministic (single thread, fixed algorithms): the same arguments give the same node
numbering on every machine with the same gmsh version.  The scripts ``meshes/steel_beam.py`` and
``meshes/elastic_block.py`` write these meshes to ``.msh`` files.
"""
from __future__ import annotations

import typing

import numpy as np

__all__ = ["build_steel_beam", "build_elastic_block", "write_msh", "FACES"]

#: face keys of an axis-aligned box accepted by :func:`build_elastic_block`
FACES = ("xmin", "xmax", "ymin", "ymax", "zmin", "zmax")


def _gmsh():
    import gmsh
    return gmsh


def _set_common_options(lc_max: float, lc_min: float, algorithm3d: int = 1) -> None:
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


def _surfaces_in_box(lo, hi, eps):
    g = _gmsh()
    return [t for (d, t) in g.model.getEntitiesInBoundingBox(
        lo[0] - eps, lo[1] - eps, lo[2] - eps, hi[0] + eps, hi[1] + eps, hi[2] + eps, 2)]


def _curves_in_box(lo, hi, eps):
    g = _gmsh()
    return [t for (d, t) in g.model.getEntitiesInBoundingBox(
        lo[0] - eps, lo[1] - eps, lo[2] - eps, hi[0] + eps, hi[1] + eps, hi[2] + eps, 1)]


def _set_size_on(dim_tags, size):
    g = _gmsh()
    pts = g.model.getBoundary(dim_tags, combined=False, oriented=False, recursive=True)
    pts = sorted({t for (d, t) in pts if d == 0})
    if pts:
        g.model.mesh.setSize([(0, t) for t in pts], float(size))


def _finish(groups: dict) -> dict:
    g = _gmsh()
    g.model.mesh.generate(3)
    ntags, _, _ = g.model.mesh.getNodes()
    et, etags, _ = g.model.mesh.getElements(3)
    ntet = int(sum(len(t) for ty, t in zip(et, etags) if int(ty) == 4))
    return {"groups": groups, "n_nodes": int(len(ntags)), "n_tets": ntet}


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
