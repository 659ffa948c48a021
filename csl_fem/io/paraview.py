"""ParaView output of a meso-structure (VTU via meshio). Units: mm.

* ``particles.vtu``: all nodes as vertices with ``radius`` (0 for surface nodes), ``is_surface``,
  ``cell_volume`` — render with the "Point Gaussian" representation scaled by radius, or a Glyph filter.
* ``facets.vtu``: the contact facets: two triangles (M_ij, g, G) per strut and tetrahedron, with the
  strut index, its projected area A_p and its length; colour by any strut field.
* ``struts.vtu``: struts as lines with length, A_p, ℓ_a, ℓ_m.
* ``surface.vtu``: the lattice's boundary triangles with their face tag (physical group).
"""
from __future__ import annotations

import os

import meshio
import numpy as np

from .atomic import atomic_path

from ..geometry.tessellation import EDGES, EDGE_OTHERS


def facet_triangles(meso):
    """Contact facet triangles as (points (3k,3), strut index (k,)): (M_ij, g_ijk, G), (M_ij, g_ijl, G)."""
    nt = meso.n_tets
    s = meso.tet_strut  # (nt, 6)
    M = meso.mid_point[s]  # (nt, 6, 3)
    G = np.broadcast_to(meso.tet_points[:, None, :], (nt, 6, 3))
    g_l = meso.face_points[:, EDGE_OTHERS[:, 1]]  # face ijk is opposite l
    g_k = meso.face_points[:, EDGE_OTHERS[:, 0]]
    tri1 = np.stack([M, g_l, G], axis=2)
    tri2 = np.stack([M, g_k, G], axis=2)
    tris = np.stack([tri1, tri2], axis=2).reshape(-1, 3, 3)  # (nt*6*2, 3, 3)
    strut = np.repeat(s.reshape(-1), 2)
    return tris, strut


def _write(path, mesh):
    """meshio VTU write through a temporary name (csl_fem.io.atomic)."""
    with atomic_path(path) as tmp:
        meshio.write(tmp, mesh, file_format="vtu")


def write_mesostructure(meso, outdir, strut_fields=None):
    """Write particles.vtu, facets.vtu, struts.vtu, surface.vtu into outdir. Returns the paths."""
    os.makedirs(outdir, exist_ok=True)
    paths = {}
    n = meso.n_nodes
    p = os.path.join(outdir, "particles.vtu")
    _write(p, meshio.Mesh(meso.x, [("vertex", np.arange(n).reshape(-1, 1))],
                                point_data={"radius": meso.radius, "is_surface": meso.is_surface.astype(np.int8),
                                            "cell_volume": meso.cell_volume}))
    paths["particles"] = p

    tris, strut = facet_triangles(meso)
    pts = tris.reshape(-1, 3)
    conn = np.arange(len(pts)).reshape(-1, 3)
    cd = {"strut": [strut], "area_projected": [meso.area[strut]], "length": [meso.length[strut]]}
    for k, v in (strut_fields or {}).items():
        cd[k] = [np.asarray(v)[strut]]
    p = os.path.join(outdir, "facets.vtu")
    _write(p, meshio.Mesh(pts, [("triangle", conn)], cell_data=cd))
    paths["facets"] = p

    cd = {"length": [meso.length], "area_projected": [meso.area], "l_a": [meso.l_a], "l_m": [meso.l_m]}
    for k, v in (strut_fields or {}).items():
        cd[k] = [np.asarray(v)]
    p = os.path.join(outdir, "struts.vtu")
    _write(p, meshio.Mesh(meso.x, [("line", meso.struts)], cell_data=cd))
    paths["struts"] = p

    p = os.path.join(outdir, "surface.vtu")
    _write(p, meshio.Mesh(meso.x, [("triangle", meso.boundary_tris)],
                                cell_data={"face_tag": [meso.boundary_tag]}))
    paths["surface"] = p
    return paths
