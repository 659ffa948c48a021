"""Ties between a lattice face and the interface of a condensed FE region — paper Sect. 5, eqs. (18)–(20).

Units: mm (coordinates, tolerances), N, s, tonne.

* :func:`couple` — condense an FE region (or take a condensed operator), check that its interface groups match the
  named lattice faces (bounding boxes, containment), build the ties in the chosen direction and return the
  provider (:class:`~csl_fem.fe.providers.CondensedFERegion` or :class:`~csl_fem.fe.providers.LatticeSlaveFERegion`);
  a mismatch raises :class:`InterfaceMismatchError` naming the region, the group, the face and both boxes;
* :func:`reverse_ties` — the ties of the lattice face nodes (slaves) to the FE interface triangles (masters);
* :func:`planar_triangulation` — Delaunay triangles of a planar point set (an operator without its surface
  triangles);
* :func:`face_mean`, :func:`planar_nodal_weights` — area-weighted face averages.

Interface groups that share an edge (e.g. the two faces of an FE region around a re-entrant lattice corner): a node
on the shared edge belongs to the first group only (``condense``), but the bounding-box check of every group uses
its own surface triangles (or, for an operator without them, its nodes plus the other groups' nodes on its face),
so each group still covers its whole lattice face.
"""
from __future__ import annotations

import typing

import numpy as np

from csl_fem.fe.master_slave import build_ties
from csl_fem.fe.providers import CondensedFERegion, LatticeSlaveFERegion

__all__ = ["couple", "InterfaceMismatchError", "AUTO_TIE_DENSITY", "reverse_ties", "planar_triangulation",
           "group_surface_nodes",
           "face_mean", "planar_nodal_weights"]

#: ``couple(tie="auto")`` ties the lattice face to the FE interface below this many FE interface nodes per lattice
#: face node (docs/fe_coupling.md, "Reverse tie")
AUTO_TIE_DENSITY = 0.5


class InterfaceMismatchError(ValueError):
    """The FE interface and the lattice face it is glued to do not match."""


def _bbox(P):
    return P.min(axis=0), P.max(axis=0)


def _fmt_box(lo, hi):
    return "[" + ", ".join(f"{a:.6g}..{b:.6g}" for a, b in zip(lo, hi)) + "] mm"


def couple(meso, spec_or_region, interface_face, *, kinematic_history=None, axis: typing.Optional[int] = None,
           direction=None, name: typing.Optional[str] = None, comm=None, condense_kwargs: typing.Optional[dict] = None,
           match: str = "exact", tol: typing.Optional[float] = None, bary_tol: float = 1e-6,
           dist_tol: typing.Optional[float] = None, rows: str = "auto", space: str = "auto",
           coverage_warn: float = 0.5, tie: str = "auto", fe_mass: bool = False,
           tie_density: float = AUTO_TIE_DENSITY, followers=None) -> CondensedFERegion:
    """Condense an FE region and tie it to a named lattice face; return the provider.

    The provider is a :class:`CondensedFERegion` (FE interface nodes are slaves of lattice surface triangles,
    eqs. (18)–(20)) or, for an FE interface much coarser than the lattice face, a :class:`LatticeSlaveFERegion`
    (the lattice face nodes are slaves of the FE surface triangles, and the FE interface DOFs get mass and become
    DOFs of the explicit loop).  ``provider.tie`` says which.

    Args:
        meso: the lattice :class:`~csl_fem.geometry.mesostructure.Mesostructure` (or a LatticeModel).
        spec_or_region: an :class:`~csl_fem.fe.region.ElasticRegionSpec` (read and condensed on ``comm``),
            an :class:`~csl_fem.fe.region.FERegion`, or an already condensed
            :class:`~csl_fem.fe.condensation.CondensedOperator` (e.g. condensed under MPI and loaded from npz).
        interface_face: lattice face name (e.g. ``"interface_x1"``, see ``meso.face_names``) for all FE interface
            groups, or a mapping {FE interface group: lattice face}.
        kinematic_history, axis, direction: see :class:`CondensedFERegion`.
        name: history prefix (default: the region's name, spaces → "_"; "fe" for an operator).
        comm: MPI communicator of the condensation (default COMM_WORLD).
        condense_kwargs: keyword arguments of :func:`~csl_fem.fe.condensation.condense`.
        match: ``"exact"`` — each FE interface group and its lattice face cover the same bounding box (within
            ``tol``), e.g. a far-field block continuing a lattice zone; ``"contained"`` — the FE interface only has
            to lie on the lattice face (e.g. the bearing strips of the steel beam on the specimen's top face).
        tol: bounding-box tolerance [mm] (default 1e-6 × the lattice diagonal + 1e-9).
        bary_tol, dist_tol: containment tolerances of :func:`~csl_fem.fe.master_slave.build_ties`.
        rows, space: see :class:`CondensedFERegion` and :meth:`CondensedFERegion.stiffness_rows`.
        coverage_warn: with ``match="exact"``, warn when less than this fraction of the lattice face nodes are masters
            (``provider.face_coverage``) or the FE interface has fewer nodes than this fraction of the lattice face
            nodes (``provider.slave_density``) — with the FE-slave tie only.
        tie: ``"fe_slaves"`` — FE interface nodes follow lattice triangles (:class:`CondensedFERegion`);
            ``"lattice_slaves"`` — lattice face nodes follow FE triangles (:class:`LatticeSlaveFERegion`);
            ``"auto"`` (default) — ``"lattice_slaves"`` when the FE interface has fewer than ``tie_density`` nodes per
            lattice face node it covers and every FE interface node carries at least one lattice node, else
            ``"fe_slaves"`` (docs/fe_coupling.md, "Reverse tie").
        fe_mass: with the reverse tie, add the FE region's lumped interface mass to the FE interface DOFs.
        tie_density: the FE-nodes-per-lattice-face-node ratio below which ``"auto"`` takes the reverse tie.
        followers: :class:`Follower` list (set-1 DOFs following rigid lattice platens); FE-slave tie only
            (``"auto"`` then keeps it; ``"lattice_slaves"`` raises).  Pass the LatticeModel as ``meso`` (or let the
            solver attach it) for the default mass weights.

    Raises:
        InterfaceMismatchError: unknown or empty lattice face, an FE interface node outside the lattice face
            (names the region, group, node, its distance to the face and both bounding boxes), or (``match="exact"``)
            a bounding-box mismatch.
    """
    from csl_fem.fe.condensation import CondensedOperator
    if tie not in ("auto", "fe_slaves", "lattice_slaves"):
        raise ValueError(f"tie = {tie!r} is invalid: use 'auto', 'fe_slaves' or 'lattice_slaves'")
    if followers:
        if tie == "lattice_slaves":
            raise ValueError("followers (set-1 DOFs following lattice platens) need the FE-slave tie: use "
                             "tie='fe_slaves' or 'auto'")
        tie = "fe_slaves"
    from csl_fem.lattice.model import LatticeModel
    model = meso if isinstance(meso, LatticeModel) else None
    meso = getattr(meso, "meso", meso)
    if isinstance(spec_or_region, CondensedOperator):
        op = spec_or_region
        label = name or "fe"
    else:
        from csl_fem.fe.condensation import condense
        from csl_fem.fe.region import ElasticRegionSpec, FERegion
        if isinstance(spec_or_region, ElasticRegionSpec):
            if comm is None:
                from mpi4py import MPI
                comm = MPI.COMM_WORLD
            region = FERegion(spec_or_region, comm)
        elif isinstance(spec_or_region, FERegion):
            region = spec_or_region
        else:
            raise TypeError("spec_or_region must be an ElasticRegionSpec, an FERegion or a CondensedOperator")
        label = region.spec.name
        op = condense(region, **(condense_kwargs or {}))
    if match not in ("exact", "contained"):
        raise ValueError(f"match = {match!r} is invalid: use 'exact' or 'contained'")
    if name is None:
        name = label.replace(" ", "_")
    groups = tuple(op.group_names)
    if isinstance(interface_face, str):
        fmap = {g: interface_face for g in groups}
    else:
        fmap = dict(interface_face)
        missing = [g for g in groups if g not in fmap]
        extra = [g for g in fmap if g not in groups]
        if missing or extra:
            raise InterfaceMismatchError(f"FE region '{label}': interface_face must map every FE interface group "
                                         f"{list(groups)} to a lattice face (missing {missing}, unknown {extra})")
    X = np.asarray(meso.x, dtype=float)
    lo_all, hi_all = _bbox(X)
    if tol is None:
        tol = 1e-6 * float(np.linalg.norm(hi_all - lo_all)) + 1e-9
    faces = sorted(set(fmap.values()))
    tri_list, ttag_list = [], []
    for fi, f in enumerate(faces):
        if f not in meso.face_names:
            raise InterfaceMismatchError(f"FE region '{label}': lattice face '{f}' is unknown; the lattice faces are "
                                         f"{list(meso.face_names)} (a lattice zone's face toward an FE region is named "
                                         "'interface_<face>' by shapes.SubRegion)")
        T = meso.boundary_tris[meso.boundary_tag == meso.face_names.index(f)]
        if len(T) == 0:
            raise InterfaceMismatchError(f"FE region '{label}': lattice face '{f}' has no boundary triangles")
        tri_list.append(T)
        ttag_list.append(np.full(len(T), fi, dtype=np.int64))
    T_all = np.concatenate(tri_list)
    ttag = np.concatenate(ttag_list)
    Y = np.asarray(op.interface_coords, dtype=float)
    stag = np.array([faces.index(fmap[groups[g]]) for g in op.interface_group], dtype=np.int64)
    # bounding boxes, per FE interface group
    for gi, g in enumerate(groups):
        f = fmap[g]
        Xf = X[np.unique(tri_list[faces.index(f)])]
        flo, fhi = _bbox(Xf)
        # the group's nodes and those it shares with other groups (an edge node belongs to the first group only)
        Yg = Y[group_surface_nodes(op, gi, flo, fhi, tol)]
        glo, ghi = _bbox(Yg)
        msg = (f"FE region '{label}': interface group '{g}' ({len(Yg)} nodes, bounding box {_fmt_box(glo, ghi)}) "
               f"and lattice face '{f}' ({int(np.sum(ttag == faces.index(f)))} triangles, bounding box "
               f"{_fmt_box(flo, fhi)})")
        if np.any(glo < flo - tol) or np.any(ghi > fhi + tol):
            raise InterfaceMismatchError(msg + f" do not match: the FE interface extends beyond the lattice face "
                                         f"(tolerance {tol:.3g} mm); check the FE mesh origin/size against the "
                                         "lattice zone (SubRegion offset)")
        if match == "exact" and (np.any(np.abs(glo - flo) > tol) or np.any(np.abs(ghi - fhi) > tol)):
            raise InterfaceMismatchError(msg + f" do not cover the same area (tolerance {tol:.3g} mm); use "
                                         "match='contained' if the FE interface is meant to cover only part of "
                                         "the face")
    try:
        ties = build_ties(X, T_all, Y, triangle_tags=ttag, slave_tags=stag, dist_tol=dist_tol, bary_tol=bary_tol)
    except ValueError as e:
        raise InterfaceMismatchError(f"FE region '{label}': its interface does not match the lattice face(s) "
                                     f"{[fmap[g] for g in groups]}: {e}") from e
    # how much of the lattice face the FE actually grips with the FE-slave tie: only the masters (vertices of the
    # triangles that contain FE nodes) receive force; an FE interface much coarser than the lattice surface spacing
    # samples the face at a few points and makes the coupling locally too compliant (docs/fe_coupling.md)
    face_nodes = np.unique(T_all)
    face_coverage = float(np.isin(face_nodes, ties.master_ids).mean())
    slave_density = float(ties.n_slaves / face_nodes.size)
    rev, why = None, ""
    if tie == "lattice_slaves":
        rev, why = reverse_ties(op, X, tri_list, faces, fmap, groups, match, dist_tol, bary_tol, label)
    elif tie == "auto":
        try:
            rev, why = reverse_ties(op, X, tri_list, faces, fmap, groups, match, dist_tol, bary_tol, label)
        except ValueError as e:   # pragma: no cover - auto falls back to the FE-slave tie
            rev, why = None, str(e)
        if rev is None and tie == "lattice_slaves":
            raise InterfaceMismatchError(why)
    use_rev = tie == "lattice_slaves"
    if tie == "auto" and rev is not None:
        ties_r, slaves_r = rev
        carried = np.zeros(ties_r.n_nodes)
        np.add.at(carried, ties_r.masters, ties_r.coeffs)
        use_rev = bool(ties.n_slaves < tie_density * slaves_r.size and np.all(carried > 0))
    if use_rev:
        ties_r, slaves_r = rev
        pv = LatticeSlaveFERegion(op, ties_r, slaves_r, X.shape[0], kinematic_history, axis=axis, direction=direction,
                                  name=name, fe_mass=fe_mass, model=model)
        pv.forward_ties = ties
        pv.face_coverage = float(slaves_r.size / face_nodes.size)
        pv.slave_density = slave_density
        return pv
    pv = CondensedFERegion(op, ties, kinematic_history, axis=axis, direction=direction, name=name, rows=rows,
                           space=space, followers=followers, model=model)
    pv.face_coverage = face_coverage
    pv.slave_density = slave_density
    if match == "exact" and (pv.face_coverage < coverage_warn or pv.slave_density < coverage_warn):
        import warnings
        warnings.warn(f"FE region '{label}': its interface has {ties.n_slaves} nodes for the {face_nodes.size} lattice "
                      f"nodes of face(s) {faces}, of which {100 * pv.face_coverage:.0f} % are tied: the FE interface "
                      "is much coarser than the lattice surface, the face is gripped at a few points and the coupling "
                      "is too compliant (≈ +5 % at 0.5 FE nodes per lattice node, +30 % at 0.1) — refine the FE "
                      "interface (lc_interface ≲ the lattice surface spacing 2ξd_a) or tie the lattice face to the FE "
                      "interface (tie='lattice_slaves' or 'auto')", stacklevel=2)
    return pv


def group_surface_nodes(op, gi: int, face_lo, face_hi, tol: float) -> np.ndarray:
    """Indices of the FE interface nodes on the surface of interface group ``gi``: its own nodes and the nodes it
    shares with other groups (``condense`` gives a node on an edge shared by two groups to the first of them only).

    With the operator's surface triangles (``op.interface_triangles``): the vertices of the group's triangles.
    Without them (an assembled operator, an older npz): the other groups' nodes inside the lattice face's bounding
    box [face_lo − tol, face_hi + tol] [mm] that lie within 1.5 × the group's largest nearest-neighbour spacing of
    one of its nodes (the shared edge, not a distant part of another group on the same plane).
    """
    own = np.flatnonzero(op.interface_group == gi)
    if op.interface_triangles is not None and op.interface_triangle_group is not None:
        T = np.asarray(op.interface_triangles, dtype=np.int64)
        tg = np.asarray(op.interface_triangle_group, dtype=np.int64)
        return np.union1d(own, T[tg == gi].ravel())
    Y = np.asarray(op.interface_coords, dtype=float)
    other = np.flatnonzero(op.interface_group != gi)
    lo = np.asarray(face_lo, dtype=float) - tol
    hi = np.asarray(face_hi, dtype=float) + tol
    cand = other[np.all((Y[other] >= lo) & (Y[other] <= hi), axis=1)]
    if cand.size == 0 or own.size < 2:
        return own
    from scipy.spatial import cKDTree
    tree = cKDTree(Y[own])
    spacing = float(tree.query(Y[own], k=2)[0][:, 1].max())
    d, _ = tree.query(Y[cand])
    return np.union1d(own, cand[d <= 1.5 * spacing + tol])


def planar_triangulation(P):
    """Delaunay triangles of points P (k, 3) lying in one plane, or None if they are not coplanar."""
    from scipy.spatial import Delaunay
    c = P.mean(axis=0)
    _, sv, vt = np.linalg.svd(P - c, full_matrices=False)
    ext = float(sv[0]) if sv.size else 0.0
    if P.shape[0] < 3 or ext <= 0 or sv[2] > 1e-9 * ext:
        return None
    Q = (P - c) @ vt[:2].T
    return Delaunay(Q).simplices.astype(np.int64)


def reverse_ties(op, X, tri_list, faces, fmap, groups, match, dist_tol, bary_tol, label):
    """Ties of the lattice face nodes (slaves) to the FE interface triangles (masters = FE interface nodes).

    Args:
        op: the condensed operator (its ``interface_triangles``, else a planar Delaunay triangulation per group of
            its nodes and the edge nodes it shares with other groups, :func:`group_surface_nodes`).
        X: (n, 3) lattice node coordinates [mm]; tri_list: per lattice face (in ``faces`` order), its boundary
            triangles; faces: the lattice face names used; fmap: {FE interface group: lattice face}; groups: the
            operator's group names.
        match: ``"exact"`` (every lattice face node must lie in an FE triangle) or ``"contained"`` (those outside
            stay free).
        dist_tol, bary_tol: containment tolerances of :func:`~csl_fem.fe.master_slave.build_ties` [mm, –].
        label: the region's name for the messages.

    Returns ((ties, slave_nodes), "") or (None, reason): ``ties`` with masters = FE interface nodes and one slave
    per entry of ``slave_nodes`` (lattice node indices)."""
    Y = np.asarray(op.interface_coords, dtype=float)
    if op.interface_triangles is not None:
        T_fe = np.asarray(op.interface_triangles, dtype=np.int64)
        tg_fe = np.asarray(op.interface_triangle_group, dtype=np.int64)
    else:   # an operator without its surface triangles (assembled, or an older npz): planar groups only
        T_list, g_list = [], []
        for gi in range(len(groups)):
            f = fmap[groups[gi]]
            flo, fhi = _bbox(X[np.unique(tri_list[faces.index(f)])])
            tol = 1e-6 * float(np.linalg.norm(fhi - flo)) + 1e-9
            idx = group_surface_nodes(op, gi, flo, fhi, tol)      # with the edge nodes it shares with other groups
            tri = planar_triangulation(Y[idx])
            if tri is None:
                return None, (f"FE region '{label}': the operator does not hold its interface triangles and group "
                              f"'{groups[gi]}' is not planar; re-condense it from its FERegion")
            T_list.append(idx[tri])
            g_list.append(np.full(len(tri), gi, dtype=np.int64))
        T_fe, tg_fe = np.concatenate(T_list), np.concatenate(g_list)
    ttag = np.array([faces.index(fmap[groups[g]]) for g in tg_fe], dtype=np.int64)
    # each lattice face node once, tagged with the first of its faces
    node_tag = {}
    for fi in range(len(faces)):
        for i in np.unique(tri_list[fi]).tolist():
            node_tag.setdefault(i, fi)
    cand = np.array(sorted(node_tag), dtype=np.int64)
    ctag = np.array([node_tag[i] for i in cand.tolist()], dtype=np.int64)
    tri, _, _ = build_ties(Y, T_fe, X[cand], triangle_tags=ttag, slave_tags=ctag, dist_tol=dist_tol,
                           bary_tol=bary_tol, outside="skip")
    inside = tri >= 0
    if match == "exact" and not inside.all():
        i = int(cand[np.flatnonzero(~inside)[0]])
        return None, (f"FE region '{label}': lattice face node {i} at {X[i].tolist()} mm lies outside every FE "
                      f"interface triangle ({int((~inside).sum())} of {cand.size} face nodes); the reverse tie needs "
                      "the FE interface to cover the lattice face")
    if not inside.any():
        return None, f"FE region '{label}': no lattice face node lies on its interface triangles"
    slaves = cand[inside]
    ties_r = build_ties(Y, T_fe, X[slaves], triangle_tags=ttag, slave_tags=ctag[inside], dist_tol=dist_tol,
                        bary_tol=bary_tol)
    return (ties_r, slaves), ""



def face_mean(X, T, values):
    """Area-weighted mean over the triangles T (m, 3) of X (n, 3) of nodal ``values`` (n,) or (n, k), linear
    interpolation inside each triangle."""
    a = np.linalg.norm(np.cross(X[T[:, 1]] - X[T[:, 0]], X[T[:, 2]] - X[T[:, 0]]), axis=1) / 2
    v = np.asarray(values, dtype=float)
    tv = v[T].mean(axis=1)
    return np.tensordot(a, tv, axes=(0, 0)) / a.sum()


def planar_nodal_weights(Y, axis: int):
    """Nodal area weights (k,) of points Y (k, 3) on a convex planar face normal to ``axis`` (Delaunay of the
    in-plane coordinates; weights = one third of the adjacent triangle areas, summing to the face area)."""
    from scipy.spatial import Delaunay
    P = np.delete(np.asarray(Y, dtype=float), axis, axis=1)
    tri = Delaunay(P).simplices
    e1 = P[tri[:, 1]] - P[tri[:, 0]]
    e2 = P[tri[:, 2]] - P[tri[:, 0]]
    a = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    w = np.zeros(len(P))
    np.add.at(w, tri.ravel(), np.repeat(a / 3.0, 3))
    return w
