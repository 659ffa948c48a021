"""The lattice zone chosen automatically from an elastic FE analysis of the whole body. Units: N, mm, MPa.

:func:`auto_zone` meshes the whole body with gmsh (the same CSG tree and fixtures as the scene), assembles its
linear-elastic stiffness with dolfinx (csl_fem.fe.region, serial on each rank), imposes the fixtures (held DOFs,
a unit displacement of the driver) and solves. The cells whose maximum principal stress σ_1 exceeds
``threshold`` × σ_ref (σ_ref: the volume-weighted 99th percentile of σ_1 > 0, so a mesh-dependent singularity at a
notch tip or a knife edge does not set the scale) are where cracks can start (the tensile branch of the CSL
strength envelope, eq. (10), is reached first where σ_1 is largest).

The hot cells are split into connected regions (tetrahedra sharing a node, scipy.sparse.csgraph); each region
gets its bounding box, and so does every fixture contact zone that must be lattice (the driven line or pad — its
load introduction —, every rocker pad and both pads of a lever: they are glued to lattice faces). A driven lever
(the four-point-shear loading beam) loads this analysis through its two pads with the lever's split
F_2/F_1 = (a − p_1)/(p_2 − a) (no steel beam here; σ_1 is then per N of actuator force). Every box is grown by ``margin`` (default 2 d_a) and clipped 1 mm beyond the body; a box that comes within d_a of a face
of the body's bounding box reaches through it (no FE sliver thinner than d_a). Boxes closer than ``merge_gap``
(default d_a) are merged into their bounding box until none are — a notch tip and the load pad above it become one
box, two notches far apart two. The zone is one :class:`~csl_fem.scene.csg.Box` or a
:class:`~csl_fem.scene.csg.Union` of disjoint boxes (lattice islands, each with its own lattice–FE interface). If
the zone covers more than ``max_fraction`` of the body's volume the whole body is latticed. ``islands = False``
gives the single bounding box of everything (the behaviour before connected regions). The boxes, their volume
fraction and a figure of σ_1 with every box are reported.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
import textwrap

import numpy as np

from ..threads import interruptible
from ..validate import InputError
from .csg import Box, Union, axis_index

__all__ = ["AutoZoneOptions", "auto_zone", "elastic_body_analysis", "hot_components", "merge_boxes", "zone_boxes",
           "grow_zone"]


@dataclass(frozen=True)
class AutoZoneOptions:
    """Options of ``[zone] lattice = "auto"`` (docs/scenes.md).

    threshold: fraction of σ_ref (0 < threshold < 1) above which a cell is hot.
    margin: growth of each box on every side [mm] (None: 2 d_a).
    max_fraction: above this lattice volume fraction (0, 1] the whole body is latticed.
    islands: one box per connected hot region (True) or one box around all of them (False).
    merge_gap: boxes closer than this [mm] are merged (None: d_a; 0: only overlapping boxes).
    """
    threshold: float = 0.3
    margin: float | None = None
    max_fraction: float = 0.8
    islands: bool = True
    merge_gap: float | None = None

    def __post_init__(self):
        def bad(name, v, valid):
            raise InputError(f"auto zone: {name} = {v!r} is invalid: {valid}")
        if not (isinstance(self.threshold, (int, float)) and 0 < self.threshold < 1):
            bad("threshold", self.threshold, "a number in (0, 1) (fraction of σ_ref)")
        if self.margin is not None and not (isinstance(self.margin, (int, float)) and math.isfinite(self.margin)
                                            and self.margin >= 0):
            bad("margin", self.margin, "a number ≥ 0 [mm], or None (2 d_a)")
        if not (isinstance(self.max_fraction, (int, float)) and 0 < self.max_fraction <= 1):
            bad("max_fraction", self.max_fraction, "a number in (0, 1]")
        if not isinstance(self.islands, bool):
            bad("islands", self.islands, "true or false")
        if self.merge_gap is not None and not (isinstance(self.merge_gap, (int, float))
                                               and math.isfinite(self.merge_gap) and self.merge_gap >= 0):
            bad("merge_gap", self.merge_gap, "a number ≥ 0 [mm], or None (d_a)")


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

    E [MPa], nu, lc: the gmsh mesh size [mm]. Returns (x (n, 3) [mm], cells (nt, 4), u (n, 3) [mm],
    sigma_1 (nt,) [MPa per mm of driver displacement, or per N of a driven lever's force], volume (nt,) [mm³],
    centroid (nt, 3) [mm])."""
    import scipy.sparse.linalg as spla
    from mpi4py import MPI
    from .. import compat
    from ..fe.region import ElasticRegionSpec, FERegion
    from .build import _inward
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
    f = _lever_forces(scene, x, n, lc)
    rhs = f[free] - (K[free][:, fixed] @ vals)
    u[free] = interruptible(spla.spsolve, K[free][:, free].tocsc(), rhs)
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


def _lever_forces(scene, x, n, lc):
    """(3n,) nodal forces [N] of a driven lever (no steel beam in this analysis): a unit total force through its two
    pads split as the lever splits it, F_2/F_1 = (a − p_1)/(p_2 − a), each spread evenly over the body's surface
    nodes under the pad (its ``width``, at least one mesh size ``lc`` wide). Zero for every other scene."""
    from .build import _inward
    from .fe_part import face_plane
    f = np.zeros(3 * n)
    lo, hi = (np.asarray(v, float) for v in scene.body.bounds())
    tol = 1e-6 * float(np.linalg.norm(hi - lo))
    for fx in scene.fixtures:
        if fx.kind != "lever" or fx.control == "fixed":
            continue
        axis, c = face_plane(fx.face, scene.body, scene.faces)
        sign = fx.direction if fx.direction is not None else _inward(fx.face, scene.body, scene.faces, axis, c)
        perp = 3 - axis - axis_index(fx.along)
        p1, p2 = fx.pads
        a = fx.actuator
        share = np.array([abs(p2 - a), abs(a - p1)]) / abs(p2 - p1)        # F_1, F_2 of a unit actuator force
        on = np.abs(x[:, axis] - c) <= tol
        for p, w in zip(fx.pads, share):
            sel = np.flatnonzero(on & (np.abs(x[:, perp] - p) <= 0.5 * max(fx.width, lc) + tol))
            if len(sel) == 0:
                raise InputError(f"auto zone: lever '{fx.name}': no node of the body's mesh under its pad at {p:g} mm")
            f[3 * sel + axis] += sign * w / len(sel)
    return f


def _contact_sets(scene):
    """Point sets [mm] of the fixtures' contact zones that must be lattice: the driven line or pad (its load
    introduction), every pad (glued to a lattice face), both pads of a lever — each its line across the body, the
    pad's width wide."""
    from .fe_part import face_plane
    lo, hi = (np.asarray(v, float) for v in scene.body.bounds())
    out = []
    for fx in scene.fixtures:
        if fx.kind == "line" and fx.name != scene.driver.name:
            continue
        if fx.kind not in ("line", "pad", "lever"):
            continue
        axis, c = face_plane(fx.face, scene.body, scene.faces)
        along = axis_index(fx.along)
        perp = 3 - axis - along
        w = 0.0 if fx.kind == "line" else 0.5 * (fx.width or 0.0)
        for p in (fx.pads if fx.kind == "lever" else (fx.at,)):
            P = np.zeros((4, 3))
            P[:, axis] = c
            P[:, perp] = [p - w, p + w, p - w, p + w]
            P[:, along] = [lo[along], lo[along], hi[along], hi[along]]
            out.append(P)
    return out


def hot_components(cells, hot):
    """Connected regions of the hot cells: (n_components, label (nt,) — −1 for a cold cell). Two tetrahedra are
    connected when they share a node (scipy.sparse.csgraph.connected_components on the hot cells' node graph)."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components
    idx = np.flatnonzero(hot)
    label = np.full(len(cells), -1, np.int64)
    if len(idx) == 0:
        return 0, label
    c = cells[idx]
    n_nodes = int(cells.max()) + 1
    inc = sp.csr_matrix((np.ones(c.size), (np.repeat(np.arange(len(idx)), c.shape[1]), c.ravel())),
                        shape=(len(idx), n_nodes))
    nc, lab = connected_components(inc @ inc.T, directed=False)
    label[idx] = lab
    return int(nc), label


def _gap(a, b):
    """Largest per-axis separation of two boxes (lo, hi) [mm]: < 0 where they overlap along every axis."""
    return float(np.max(np.maximum(a[0] - b[1], b[0] - a[1])))


def merge_boxes(boxes, gap):
    """Boxes [(lo, hi)] [mm] merged into their bounding box while any two are closer than ``gap`` [mm] (per-axis
    separation; touching or overlapping boxes always merge). Returns disjoint boxes, sorted by their lo corner."""
    bs = [(np.asarray(lo, float).copy(), np.asarray(hi, float).copy()) for lo, hi in boxes]
    merged = True
    while merged:
        merged = False
        for i in range(len(bs)):
            for j in range(i + 1, len(bs)):
                if _gap(bs[i], bs[j]) < max(gap, 1e-9):
                    bs[i] = (np.minimum(bs[i][0], bs[j][0]), np.maximum(bs[i][1], bs[j][1]))
                    del bs[j]
                    merged = True
                    break
            if merged:
                break
    return sorted(bs, key=lambda b: tuple(b[0]))


def _grow_clip(P_lo, P_hi, margin, lo, hi, da):
    """A box around [P_lo, P_hi] grown by ``margin``, clipped 1 mm beyond the body [lo, hi]; a side within d_a of
    the body's bounding-box face reaches through it."""
    zlo = np.maximum(P_lo - margin, lo - 1.0)
    zhi = np.minimum(P_hi + margin, hi + 1.0)
    for a in range(3):
        if zlo[a] - lo[a] < da:
            zlo[a] = lo[a] - 1.0
        if hi[a] - zhi[a] < da:
            zhi[a] = hi[a] + 1.0
    return zlo, zhi


def zone_boxes(point_sets, lo, hi, margin, da, gap, islands=True):
    """The zone's boxes [(lo, hi)] [mm]: one per point set (n_k, 3) grown by ``margin`` and clipped to the body
    [lo, hi] (module docstring), merged while closer than ``gap``; ``islands = False``: the single box around
    all the points."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    if not islands:
        P = np.concatenate(point_sets)
        return [_grow_clip(P.min(axis=0), P.max(axis=0), margin, lo, hi, da)]
    boxes = [_grow_clip(P.min(axis=0), P.max(axis=0), margin, lo, hi, da) for P in point_sets]
    return merge_boxes(boxes, gap)


def _solid_of(boxes):
    bx = [Box(tuple(l), tuple(h), name=None) for l, h in boxes]
    return bx[0] if len(bx) == 1 else Union(tuple(bx))


def _boxes_of_region(region):
    """[(lo, hi)] of a zone made of boxes (a Box or a Union of Boxes); None for any other solid."""
    if isinstance(region, Box):
        return [(np.asarray(region.lo, float), np.asarray(region.hi, float))]
    if isinstance(region, Union) and all(isinstance(p, Box) for p in region.parts):
        return [(np.asarray(p.lo, float), np.asarray(p.hi, float)) for p in region.parts]
    return None


def grow_zone(region, body, margin, gap=0.0):
    """The zone ``region`` grown by ``margin`` [mm] on every side and clipped 1 mm beyond ``body``: a box or a union
    of boxes grows box by box (then merged where they come closer than ``gap`` [mm]); any other solid becomes its
    grown bounding box. Used by the guard (``guard = "grow"``)."""
    blo, bhi = (np.asarray(v, float) for v in body.bounds())
    bs = _boxes_of_region(region)
    if bs is None:
        bs = [tuple(np.asarray(v, float) for v in region.bounds())]
    grown = [(np.maximum(l - margin, blo - 1.0), np.minimum(h + margin, bhi + 1.0)) for l, h in bs]
    return _solid_of(merge_boxes(grown, gap))


def _fraction(boxes, cen, vol):
    """Volume fraction of the body (analysis cells, by centroid) inside the union of the boxes."""
    inside = np.zeros(len(cen), bool)
    for l, h in boxes:
        inside |= np.all((cen >= l) & (cen <= h), axis=1)
    return float(vol[inside].sum() / vol.sum())


def auto_zone(scene, mix, options: AutoZoneOptions, E=35000.0, nu=0.19, figure=None):
    """(zone Solid — a Box, a Union of Boxes — or None for the whole body, info dict) of ``scene`` (module
    docstring). E [MPa], nu: the elastic constants of the analysis; ``figure``: a PNG path (σ_1 and the boxes)."""
    lo, hi = (np.asarray(v, float) for v in scene.body.bounds())
    ext = hi - lo
    da = mix.da
    margin = options.margin if options.margin is not None else 2.0 * da
    gap = options.merge_gap if options.merge_gap is not None else da
    lc = max(da, 0.05 * float(np.min(ext)))
    x, cells, U, s1, vol, cen = elastic_body_analysis(scene, E, nu, lc)
    pos = s1 > 0
    if not pos.any():
        raise InputError("auto zone: no tensile principal stress anywhere under the scene's loading")
    order = np.argsort(s1[pos])
    cw = np.cumsum(vol[pos][order])
    ref = float(s1[pos][order][np.searchsorted(cw, 0.99 * cw[-1])])
    hot = s1 >= options.threshold * ref
    nc, label = hot_components(cells, hot)
    sets = [x[np.unique(cells[label == k])] for k in range(nc)]
    # the fixtures' contact zones (the driven line or pad, every pad, a lever's pads): their own boxes, merged with
    # a hot region they come close to
    sets += _contact_sets(scene)
    boxes = zone_boxes(sets, lo, hi, margin, da, gap, islands=options.islands)
    frac = _fraction(boxes, cen, vol)
    info = {"threshold": options.threshold, "margin_mm": margin, "merge_gap_mm": gap, "islands": options.islands,
            "sigma_ref_MPa_per_mm": ref, "hot_cells": int(hot.sum()), "hot_regions": nc,
            "zone_boxes": [[l.tolist(), h.tolist()] for l, h in boxes],
            "zone_box": [np.min([l for l, _ in boxes], axis=0).tolist(), np.max([h for _, h in boxes], axis=0).tolist()],
            "zone_volume_fraction_estimate": frac,
            # strut-steps relative to the full lattice ≈ the lattice volume fraction (same time step; the FE part's
            # condensed operator costs extra per step: docs/speed_accuracy.md §8 has the measured ratios)
            "predicted_cost_fraction": 1.0 if frac > options.max_fraction else frac,
            "fe_nodes_analysis": int(len(x))}
    whole = frac > options.max_fraction
    info["whole_body"] = bool(whole)
    if figure:
        _figure(figure, scene, cen, s1, ref, options.threshold, boxes, whole, hot)
        info["figure"] = figure
    return (None if whole else _solid_of(boxes)), info


def _figure(path, scene, cen, s1, ref, thr, boxes, whole, hot):
    from ..io.plots import draw_fixture_marks, pyplot, savefig
    from .marks import fixture_marks
    plt = pyplot()
    blo, bhi = (np.asarray(v, float) for v in scene.body.bounds())
    ext = bhi - blo
    a, b = sorted(np.argsort(-ext, kind="stable")[:2])      # ties: the first axes (x, y before z)
    r = float(ext[b] / max(ext[a], 1e-300))
    fig, ax = plt.subplots(figsize=(7.0, min(7.0, max(3.0, 5.5 * r + 1.8))))
    sc = ax.scatter(cen[:, a], cen[:, b], c=np.clip(s1 / ref, -1, 2), s=4, cmap="coolwarm", vmin=-1, vmax=2)
    fig.colorbar(sc, ax=ax, label="σ₁ / σ_ref", shrink=min(1.0, max(0.4, 1.2 * r)))
    ax.scatter(cen[hot, a], cen[hot, b], s=10, facecolors="none", edgecolors="k", linewidths=0.4)
    ls = "--" if whole else "-"
    for zlo, zhi in boxes:
        ax.plot([zlo[a], zhi[a], zhi[a], zlo[a], zlo[a]], [zlo[b], zlo[b], zhi[b], zhi[b], zlo[b]], "k" + ls, lw=1.5)
    draw_fixture_marks(ax, fixture_marks(scene, a, b))
    if whole:
        ax.text(0.01, 0.97, "zone used: the whole body (the dashed boxes\nwould cover more than max_fraction)",
                transform=ax.transAxes, ha="left", va="top", fontsize=7, color="darkred",
                bbox=dict(boxstyle="round", fc="white", ec="darkred", alpha=0.7), zorder=8)
    ax.set_xlabel("xyz"[a] + " [mm]")
    ax.set_ylabel("xyz"[b] + " [mm]")
    ax.set_aspect("equal")
    nb = f"{len(boxes)} box{'es' if len(boxes) > 1 else ''}"
    title = (f"{scene.name}: automatic lattice zone = " + (f"whole body ({nb} over max_fraction, dashed)" if whole
                                                            else nb)
             + f"\no: hot cells (σ₁ ≥ {thr:g} σ_ref); boxes: their connected regions, the fixtures' contact zones, "
               "+ margin; green: fixtures")
    ax.set_title("\n".join(textwrap.fill(t, 80) for t in title.split("\n")), fontsize=8)
    fig.tight_layout()
    savefig(fig, path)
    plt.close(fig)
