"""The lattice zone chosen automatically from an elastic FE analysis of the whole body. Units: N, mm, MPa.

:func:`auto_zone` meshes the whole body with gmsh (the same CSG tree and fixtures as the scene), assembles its
linear-elastic stiffness with dolfinx (csl_fem.fe.region, serial on each rank), imposes the fixtures (held DOFs,
a unit displacement of the driver) and solves. The cells whose maximum principal stress σ_1 exceeds
``threshold`` × σ_ref (σ_ref: the volume-weighted 99th percentile of σ_1 > 0, so a mesh-dependent singularity at a
notch tip or a knife edge does not set the scale) are where cracks can start; the zone is their bounding box,
plus the footprint of a driven fixture that sits on the body (its load introduction), grown by ``margin`` (default
2 d_a) — a box, the shape gmsh and the lattice like best. If the box covers more than ``max_fraction`` of the body
the whole body is latticed. The result, its volume fraction, the predicted strut count and a figure of σ_1 with the
zone are reported.
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from ..validate import InputError
from .csg import Box, axis_index

__all__ = ["AutoZoneOptions", "auto_zone", "elastic_body_analysis"]


@dataclass(frozen=True)
class AutoZoneOptions:
    """Options of ``[zone] lattice = "auto"`` (docs/scenes.md)."""
    threshold: float = 0.3
    margin: float | None = None
    max_fraction: float = 0.8


def _tet_B(x, cells):
    """Per tetrahedron the shape-function gradients (nt, 4, 3) and volumes (P1)."""
    X = x[cells]                                       # (nt, 4, 3)
    J = np.stack([X[:, 1] - X[:, 0], X[:, 2] - X[:, 0], X[:, 3] - X[:, 0]], axis=1)   # rows: edges
    vol = np.linalg.det(J) / 6.0
    Ji = np.linalg.inv(J)                              # grad N_k (k = 1..3) = columns of J^-1
    g = np.empty((len(cells), 4, 3))
    g[:, 1:, :] = np.transpose(Ji, (0, 2, 1))
    g[:, 0, :] = -g[:, 1:, :].sum(axis=1)
    return g, np.abs(vol)


def elastic_body_analysis(scene, E, nu, lc):
    """Static elastic solution of the whole body under the scene's fixtures (unit driver displacement).

    Returns (x (n, 3), cells (nt, 4), u (n, 3), sigma_1 (nt,), volume (nt,), centroid (nt, 3))."""
    import scipy.sparse.linalg as spla
    from mpi4py import MPI
    from .. import compat
    from ..fe.region import ElasticRegionSpec, FERegion
    from .build import FixtureDofs, _inward
    from .fe_part import build_fe_part, face_plane

    class _B:
        def __call__(self):
            return build_fe_part(scene.body, None, scene.faces, scene.fixtures, lc=lc, lc_interface=lc)

    with compat.gmsh_session() as g:
        out = _B()()
        groups = out["groups"]
        tags, x, cells = compat.gmsh_tet_mesh_arrays(g)
        g.model.remove()
    spec = ElasticRegionSpec(name="auto-zone analysis", mesh=_B(), E=E, nu=nu, interface_groups=("domain",))
    reg = FERegion(spec, comm=MPI.COMM_SELF)
    if not np.allclose(reg.x, x):
        raise RuntimeError("auto zone: the FE region's node order differs from gmsh's")
    K = reg.stiffness_scipy().tocsr()
    n = reg.n_nodes
    fixed, vals = [], []
    drv = scene.driver.name
    for fx in scene.fixtures:
        gname = f"fx:{fx.name}"
        if gname not in reg.groups:
            continue
        axis, c = face_plane(fx.face, scene.body, scene.faces)
        if fx.axis is not None:
            axis = axis_index(fx.axis)
        sign = (fx.direction if fx.direction is not None else _inward(fx.face, scene.body, scene.faces, axis, c)) \
            if fx.control != "fixed" else 1.0
        if fx.kind in ("line", "pad"):
            comps = (0, 1, 2) if fx.hold == "pin" else tuple(sorted({axis, axis_index(fx.along)}))
        else:
            comps = (0, 1, 2) if fx.lateral == "glued" else tuple(sorted({axis}
                                                                     | {axis_index(a) for a in fx.hold_lateral}))
        nodes = reg.group_nodes(gname)
        for cc in comps:
            fixed.append(3 * nodes + cc)
            vals.append(np.full(len(nodes), sign if (fx.name == drv and cc == axis) else 0.0))
    if not fixed:
        raise InputError("auto zone: no fixture reaches the FE mesh of the body")
    fixed = np.concatenate(fixed)
    vals = np.concatenate(vals)
    fixed, first = np.unique(fixed, return_index=True)
    vals = vals[first]
    u = np.zeros(3 * n)
    u[fixed] = vals
    free = np.setdiff1d(np.arange(3 * n), fixed)
    rhs = -(K[free][:, fixed] @ vals)
    u[free] = spla.spsolve(K[free][:, free].tocsc(), rhs)
    if not np.all(np.isfinite(u)) or np.abs(u).max() > 1e6:
        raise InputError("auto zone: the elastic analysis of the body is singular — the fixtures leave a rigid-body "
                         "motion free (add a pin line or a glued platen)")
    U = u.reshape(n, 3)
    gr, vol = _tet_B(x, cells)
    G = np.einsum("tki,tkj->tij", U[cells], gr)       # displacement gradient per tet
    eps = 0.5 * (G + np.transpose(G, (0, 2, 1)))
    lam = E * nu / ((1 + nu) * (1 - 2 * nu))
    mu = E / (2 * (1 + nu))
    tr = np.trace(eps, axis1=1, axis2=2)
    sig = 2 * mu * eps + lam * tr[:, None, None] * np.eye(3)[None]
    s1 = np.linalg.eigvalsh(sig)[:, -1]
    return x, cells, U, s1, vol, x[cells].mean(axis=1)


def auto_zone(scene, mix, options: AutoZoneOptions, E=35000.0, nu=0.19, figure=None):
    """(zone Solid or None for the whole body, info dict) of ``scene`` (module docstring)."""
    lo, hi = (np.asarray(v, float) for v in scene.body.bounds())
    ext = hi - lo
    da = mix.da
    margin = options.margin if options.margin is not None else 2.0 * da
    lc = max(da, 0.05 * float(np.min(ext)))
    x, cells, U, s1, vol, cen = elastic_body_analysis(scene, E, nu, lc)
    pos = s1 > 0
    if not pos.any():
        raise InputError("auto zone: no tensile principal stress anywhere under the scene's loading")
    order = np.argsort(s1[pos])
    cw = np.cumsum(vol[pos][order])
    ref = float(s1[pos][order][np.searchsorted(cw, 0.99 * cw[-1])])
    hot = s1 >= options.threshold * ref
    pts = [x[np.unique(cells[hot])]]
    drv = scene.driver
    # the driven fixture's footprint (load introduction) when it is a line or pad: a d_a-wide band around it
    if drv.kind in ("line", "pad"):
        from .fe_part import fixture_line
        p0, p1 = fixture_line(drv, scene.body, scene.faces)
        pts.append(np.stack([p0, p1]))
    P = np.concatenate(pts)
    zlo = np.maximum(P.min(axis=0) - margin, lo - 1.0)
    zhi = np.minimum(P.max(axis=0) + margin, hi + 1.0)
    # reach through the thickness-like directions entirely when the zone already covers most of them
    for a in range(3):
        if zlo[a] - lo[a] < da:
            zlo[a] = lo[a] - 1.0
        if hi[a] - zhi[a] < da:
            zhi[a] = hi[a] + 1.0
    box_vol = float(np.prod(np.minimum(zhi, hi) - np.maximum(zlo, lo)))
    body_vol = float(vol.sum())
    frac = min(1.0, box_vol / body_vol)
    info = {"threshold": options.threshold, "margin_mm": margin, "sigma_ref_MPa_per_mm": ref,
            "hot_cells": int(hot.sum()), "zone_box": [zlo.tolist(), zhi.tolist()],
            "zone_volume_fraction_estimate": frac, "fe_nodes_analysis": int(len(x))}
    whole = frac > options.max_fraction
    info["whole_body"] = bool(whole)
    if figure:
        _figure(figure, scene, cen, s1, ref, options.threshold, (zlo, zhi), whole)
        info["figure"] = figure
    return (None if whole else Box(tuple(zlo), tuple(zhi), name=None)), info


def _figure(path, scene, cen, s1, ref, thr, box, whole):
    from ..io.plots import pyplot, savefig
    plt = pyplot()
    ext = np.ptp(cen, axis=0)
    a, b = sorted(np.argsort(ext)[::-1][:2])
    fig, ax = plt.subplots(figsize=(6, 4.5))
    sc = ax.scatter(cen[:, a], cen[:, b], c=np.clip(s1 / ref, -1, 2), s=4, cmap="coolwarm", vmin=-1, vmax=2)
    fig.colorbar(sc, ax=ax, label="σ₁ / σ_ref")
    zlo, zhi = box
    if not whole:
        ax.plot([zlo[a], zhi[a], zhi[a], zlo[a], zlo[a]], [zlo[b], zlo[b], zhi[b], zhi[b], zlo[b]], "k-", lw=1.5,
                label=f"lattice zone (σ₁ ≥ {thr:g} σ_ref, + margin)")
        ax.legend(fontsize=8, loc="upper right")
    ax.set_xlabel("xyz"[a] + " [mm]")
    ax.set_ylabel("xyz"[b] + " [mm]")
    ax.set_aspect("equal")
    ax.set_title(f"{scene.name}: automatic lattice zone" + (" = whole body" if whole else ""))
    fig.tight_layout()
    savefig(fig, path)
    plt.close(fig)
