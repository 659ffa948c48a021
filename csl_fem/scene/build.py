"""From a scene to a ready-to-run lattice (+ FE) model: meso-structure, model, fixtures, providers, channels.

Units: N, mm, s, tonne (MPa).

:func:`build` generates the lattice of the scene's zone (geometry pipeline, paper Section 2), builds the CSL model
(Sections 3–4), meshes and condenses the elastic FE part (body − zone) and ties it to the lattice's ``interface``
face (master–slave ties + static condensation, eqs. (18)–(27)), and turns every fixture into lattice boundary
conditions (rigid platens, eqs. (15)–(17); held DOFs) and/or FE kinematic groups. Only what the solver needs comes
out; loading histories are attached by :mod:`csl_fem.scene.run`.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
import math
import os
import time

import numpy as np

from ..geometry.mesostructure import GenerationOptions, generate
from ..geometry.sieve import MixDesign, mix_for_d0
from ..lattice.material import CSLMaterial
from ..lattice.model import build_model
from ..validate import InputError, check_keys
from .body import BBOX_FACES, BodyShape
from .csg import AXES, axis_index
from .fe_part import face_plane
from .spec import Fixture, Scene

__all__ = ["Built", "FixtureDofs", "build", "mix_of", "material_of"]


def mix_of(mix: dict) -> MixDesign:
    """The :class:`MixDesign` of a scene's [mix] table (docs/scenes.md): the Section 6 mix by default; ``d_0`` picks
    the smallest lattice size of that mix (:func:`mix_for_d0`); otherwise the MixDesign fields; ``d_a`` with
    ``d_0`` and no sizes: the Fuller grading between them."""
    m = dict(mix)
    d0, da = m.pop("d_0", None), m.pop("d_a", None)
    if "sizes" in m:
        if d0 is not None or da is not None:
            raise InputError("[mix]: give sizes or d_0/d_a, not both")
        m["sizes"] = tuple(m["sizes"])
        # sizes without fractions: the Fuller grading between them (as d_a/d_0 gives), not Section 6's fractions
        m["fractions"] = tuple(m["fractions"]) if "fractions" in m else None
        return MixDesign(**m)
    if da is not None:
        if d0 is None:
            raise InputError("[mix] d_a needs d_0 (the smallest lattice aggregate size) or sizes")
        return MixDesign(**dict(m, sizes=(float(d0), float(da)), fractions=None))
    if d0 is not None:
        base = mix_for_d0(float(d0))
        from dataclasses import replace
        return replace(base, **m) if m else base
    return MixDesign(**m) if m else MixDesign()


def material_file_path(material: dict, scene_dir: str | None = None) -> str | None:
    """The material file a scene's [material] table names (``file``), resolved: beside the scene file
    (``scene_dir``) first, then in the current directory; None without one. A missing file is refused."""
    path = material.get("file")
    if path is None:
        return None
    path = os.fspath(path)
    if not os.path.isabs(path) and scene_dir and os.path.isfile(os.path.join(scene_dir, path)):
        return os.path.join(scene_dir, path)
    if not os.path.isfile(path):
        where = [os.path.join(scene_dir, path)] if (scene_dir and not os.path.isabs(path)) else []
        raise InputError(f"[material] file = {path!r} not found (looked in {where + [os.path.abspath(path)]}): "
                         "give a path relative to the scene file or to the current directory, or an absolute one")
    return path


def material_of(material: dict, scene_dir: str | None = None) -> CSLMaterial:
    """The :class:`CSLMaterial` of a scene's [material] table: Section 6 plus the given fields; ``file`` reads the
    ``[parameters]`` table of a material file (csl-fem calibrate) first. A relative ``file`` is looked up beside the
    scene file (``scene_dir``) first, then in the current directory."""
    m = dict(material)
    path = material_file_path(m, scene_dir)
    m.pop("file", None)
    base = {}
    if path is not None:
        import tomllib
        try:
            with open(path, "rb") as f:
                doc = tomllib.load(f)
        except OSError as e:
            raise InputError(f"[material] file = {path!r} cannot be read: {e}") from None
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
            raise InputError(f"[material] file = {path!r} is not a TOML material file (csl-fem calibrate writes "
                             f"them): {e}") from None
        base = dict(doc.get("parameters", {}))
        if not base:
            raise InputError(f"[material] file = {path!r} has no [parameters] table")
        cal = doc.get("calibration", {})
        if isinstance(cal, dict) and cal.get("converged") is False:
            import warnings
            warnings.warn(f"[material] file = {path!r} comes from a calibration that did not converge: its "
                          "parameters miss their targets (its [calibration] table and the calibration's JSON say by "
                          "how much); resume or re-run csl-fem calibrate", UserWarning, stacklevel=2)
        check_keys(base, [f.name for f in dataclasses.fields(CSLMaterial)], f"[parameters] of {path!r}")
    base.update(m)
    try:
        mat = CSLMaterial(**base)
    except TypeError as e:
        raise InputError(f"[material]: {e}") from None
    from ..plausible import check_meso
    check_meso(mat, "[material]" if path is None else f"[material] (with file {os.path.basename(path)!r})")
    return mat


@dataclass
class FixtureDofs:
    """Where a fixture acts: its lattice nodes, its FE group (if it touches the FE part), its axis and sign.

    ``axis``: the face normal axis; ``inward``: the sign of the inward normal along it; ``sign``: the sign the
    fixture's channels are reported in (the driven direction, or the inward normal for a fixed fixture).
    """
    fixture: Fixture
    axis: int
    inward: float
    sign: float
    nodes: np.ndarray
    fe_group: str | None = None
    fe_region: str | None = None     # name of the FE region (Built.fe_regions) the group belongs to


@dataclass
class Built:
    """A built scene: what :func:`csl_fem.scene.run.run` integrates (N, mm, s, tonne)."""
    scene: Scene
    seed: int
    shape: BodyShape
    meso: object
    model: object
    material: CSLMaterial
    mix: MixDesign
    fixtures: dict
    fe: object = None                # the FE provider (CondensedFERegion / LatticeSlaveFERegion) or None
    fe_spec: object = None
    #: every elastic region: (name, ElasticRegionSpec, {FE interface group: lattice face}, match) — the FE part
    #: (body − zone, "fe") and each pad fixture ("pad_<name>")
    fe_regions: list = field(default_factory=list)
    fe_info: dict = field(default_factory=dict)
    gauges: dict = field(default_factory=dict)
    timing: dict = field(default_factory=dict)
    auto_info: dict | None = None

    @property
    def n_fe_nodes(self) -> int:
        return int(self.fe_info.get("n_nodes", 0))

    @property
    def lattice_volume_fraction(self) -> float:
        return float(self.fe_info.get("lattice_volume_fraction", 1.0))


def _inward(face, body, faces, axis, c):
    lo, hi = (np.asarray(v, float) for v in body.bounds())
    if face in BBOX_FACES:
        return 1.0 if BBOX_FACES.index(face) % 2 == 0 else -1.0
    # named planar face: which side of the plane is solid (probe next to the face's points)
    eps = 1e-3 * float(np.linalg.norm(hi - lo))
    for f in faces:
        if f.name == face and f.within is not None:
            wlo, whi = (np.asarray(v) for v in f.within)
            p = 0.5 * (wlo + whi)
            break
    else:
        p = 0.5 * (lo + hi)
    p = p.copy()
    p[axis] = c + eps
    return 1.0 if body.sdf(p[None])[0] > 0 else -1.0


def _face_nodes(meso, face, fx: Fixture, spacing, scene, grip=0.0):
    """Lattice nodes of one face of a fixture (+ those within ``grip`` of its plane, inside its extent)."""
    if face not in meso.face_names:
        return np.zeros(0, np.int64)
    nodes = meso.nodes_on(face)
    if grip > 0 and len(nodes):
        a, c = face_plane(face, scene.body, scene.faces)
        xf = meso.x[nodes]
        others = [k for k in range(3) if k != a]
        lo, hi = xf.min(axis=0), xf.max(axis=0)
        x = meso.x
        deep = np.flatnonzero((np.abs(x[:, a] - c) <= grip)
                              & np.all((x[:, others] >= lo[others] - 1e-9) & (x[:, others] <= hi[others] + 1e-9), axis=1))
        nodes = np.union1d(nodes, deep)
    x = meso.x[nodes]
    keep = np.ones(len(nodes), dtype=bool)
    sel = next((f for f in scene.faces if f.name == face), None)
    if sel is not None and sel.within is not None:      # node by node (a boundary triangle may reach past it)
        lo, hi = (np.asarray(v) for v in sel.within)
        a = axis_index(sel.axis)
        inplane = [k for k in range(3) if k != a]
        keep &= np.all((x[:, inplane] >= lo[inplane] - 1e-9) & (x[:, inplane] <= hi[inplane] + 1e-9), axis=1)
    if fx.within is not None:
        lo, hi = (np.asarray(v) for v in fx.within)
        keep &= np.all((x >= lo - 1e-9) & (x <= hi + 1e-9), axis=1)
    if fx.kind == "line":
        a = axis_index(fx.along)
        normal, _ = face_plane(face, scene.body, scene.faces)
        perp = 3 - a - normal
        w = fx.width if fx.width is not None else spacing
        keep &= np.abs(x[:, perp] - fx.at) <= 0.5 * w + 1e-9
    return nodes[keep]


def _select_nodes(meso, fx: Fixture, spacing, scene):
    parts = [_face_nodes(meso, f, fx, spacing, scene, fx.grip) for f in (fx.face,) + tuple(fx.also)]
    return np.unique(np.concatenate(parts)) if parts else np.zeros(0, np.int64)


def interface_skin(meso, depth):
    """(ns,) bool: struts whose contact point lies within ``depth`` [mm] of the lattice's ``interface`` face (the
    distance to the face's triangles, sampled at their vertices, centroids and edge midpoints)."""
    from scipy.spatial import cKDTree
    k = meso.face_names.index("interface")
    T = meso.x[meso.boundary_tris[meso.boundary_tag == k]]          # (m, 3, 3)
    if len(T) == 0:
        return np.zeros(len(meso.struts), dtype=bool)
    pts = np.concatenate([T.reshape(-1, 3), T.mean(axis=1), 0.5 * (T[:, 0] + T[:, 1]), 0.5 * (T[:, 1] + T[:, 2]),
                          0.5 * (T[:, 0] + T[:, 2])])
    d, _ = cKDTree(pts).query(meso.contact_point)
    return d <= depth


def build(scene: Scene, seed: int | None = None, progress=None, log=print, auto_figure=None) -> Built:
    """Generate and assemble ``scene`` for ``seed`` (default: the scene's). ``lattice = "auto"`` zones are chosen
    here (csl_fem.scene.auto; ``auto_figure``: a PNG of σ_1 and the zone); ``Built.scene`` holds the chosen zone."""
    seed = scene.seed if seed is None else int(seed)
    t0 = time.perf_counter()
    mix = mix_of(scene.mix)
    material = material_of(scene.material, os.path.dirname(os.path.abspath(scene.source)) if scene.source else None)
    auto_info = None
    if scene.zone.auto is not None:
        from dataclasses import replace
        from .auto import auto_zone
        E = scene.zone.E if scene.zone.E is not None else 35000.0
        region, auto_info = auto_zone(scene, mix, scene.zone.auto, E=E, nu=scene.zone.nu, figure=auto_figure)
        scene = replace(scene, zone=replace(scene.zone, region=region, auto=None))
    pad_islands = []
    if scene.zone.region is not None:
        if auto_info is None:
            _zone_overlaps_body(scene)
        scene, pad_islands = _pad_islands(scene, mix, log)
    shape = BodyShape(scene.body, scene.faces, scene.zone.region, name=scene.name)
    meso = generate(shape, mix, GenerationOptions(seed=seed))
    t1 = time.perf_counter()
    spacing = 2 * GenerationOptions().xi * mix.da
    elastic = None
    if scene.zone.region is not None and scene.zone.skin > 0:
        elastic = interface_skin(meso, scene.zone.skin)
    model = build_model(meso, material, elastic_struts=elastic)
    if scene.zone.region is None:
        _refuse_pieces(scene, meso)
    t2 = time.perf_counter()
    fixtures = {}
    for fx in scene.fixtures:
        axis, c = face_plane(fx.face, scene.body, scene.faces)
        inward = _inward(fx.face, scene.body, scene.faces, axis, c)
        if fx.axis is not None and axis_index(fx.axis) != axis:
            axis, inward = axis_index(fx.axis), 1.0      # acting along an in-plane axis: signs along +axis
        sign = (fx.direction if fx.direction is not None else inward) if fx.control != "fixed" else inward
        # a pad acts through its own FE region (its base is tied to the face): no lattice condition
        nodes = np.zeros(0, np.int64) if fx.kind in ("pad", "lever") else _select_nodes(meso, fx, spacing, scene)
        fixtures[fx.name] = FixtureDofs(fx, axis, inward, sign, nodes)
    # held fixtures along the driver's axis report the force that balances it as positive (a support under a push,
    # the far platen of a tension test): the sign opposite to the driver's
    dr = fixtures[scene.driver.name]
    for fd in fixtures.values():
        if fd.fixture.control == "fixed" and fd.axis == dr.axis:
            fd.sign = -dr.sign
    built = Built(scene, seed, shape, meso, model, material, mix, fixtures,
                  timing={"generation_s": t1 - t0, "model_s": t2 - t1})
    built.auto_info = auto_info
    if scene.zone.region is not None:
        _build_fe(built, log)
        if pad_islands:
            built.fe_info["pad_islands"] = pad_islands
    for nm, fd in fixtures.items():
        if fd.fixture.kind == "pad":
            _build_pad(built, fd, spacing)
        elif fd.fixture.kind == "lever":
            _build_lever(built, fd, spacing)
    for nm, fd in fixtures.items():
        if len(fd.nodes) == 0 and fd.fe_group is None:
            raise InputError(f"fixture '{nm}': no lattice or FE node on face {fd.fixture.face!r}"
                             f"{' at ' + str(fd.fixture.at) + ' mm' if fd.fixture.at is not None else ''}"
                             f"{' within ' + str(fd.fixture.within) if fd.fixture.within else ''}: check face, at, "
                             "within and width")
    for g in scene.gauges:
        built.gauges[g.name] = _gauge_nodes(meso, g, spacing)
    built.timing["build_s"] = time.perf_counter() - t0
    return built


def _refuse_pieces(scene: Scene, meso) -> None:
    """InputError when the lattice of the whole body falls apart in several pieces (a cut or notch through the whole
    section): such a body has no elastic stiffness between its pieces, the derived loading would take ~10¹¹ steps.
    The pieces are the connected components of the strut graph; their volumes (mm³) are named."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components
    n = len(meso.x)
    s = np.asarray(meso.struts)
    g = sp.coo_matrix((np.ones(len(s)), (s[:, 0], s[:, 1])), shape=(n, n))
    k, lab = connected_components(g, directed=False)
    if k <= 1:
        return
    vol = np.bincount(lab, weights=np.asarray(meso.cell_volume), minlength=k)
    order = np.argsort(vol)[::-1]
    listed = ", ".join(f"{vol[i]:.4g}" for i in order[:5]) + (f" and {k - 5} more" if k > 5 else "")
    raise InputError(f"scene '{scene.name}': the body is in {k} separate pieces (volumes {listed} mm³ of "
                     f"{vol.sum():.4g}): a cut or notch runs through the whole section, so nothing connects them; "
                     "check the [body] cuts (their extent and depth) against the body's faces")


def _zone_overlaps_body(scene: Scene):
    """InputError unless the hand-chosen lattice zone overlaps the body: its bounding box must meet the body's, and
    of a 20³ grid of points over the two boxes' intersection some must lie in both the body and the zone [mm]."""
    from ..validate import InputError
    blo, bhi = (np.asarray(v, float) for v in scene.body.bounds())
    zlo, zhi = (np.asarray(v, float) for v in scene.zone.region.bounds())
    lo, hi = np.maximum(blo, zlo), np.minimum(bhi, zhi)
    ok = bool(np.all(hi > lo))
    if ok:
        g = [np.linspace(a, b, 20) for a, b in zip(lo, hi)]
        P = np.stack(np.meshgrid(*g, indexing="ij"), axis=-1).reshape(-1, 3)
        ok = bool(np.any(scene.body.contains(P) & scene.zone.region.contains(P)))
    if not ok:
        r = lambda v: [round(float(x), 3) for x in v]           # noqa: E731
        raise InputError(f"[zone] of scene '{scene.name}': the lattice zone (bounds {r(zlo)} … {r(zhi)} mm) does not "
                         f"overlap the body (bounds {r(blo)} … {r(bhi)} mm): the whole specimen would be elastic FE; "
                         "give a zone inside the body where the crack goes (or lattice = 'auto')")


def _pad_islands(scene: Scene, mix: MixDesign, log):
    """A pad (or a lever's pad) is glued to lattice nodes: where a hand-chosen zone leaves one on the FE part, add a
    lattice island under it — its footprint grown by 2 d_a, clipped to the body (the contact zones of
    ``lattice = "auto"``, csl_fem.scene.auto.zone_boxes) — so the fixture works the same on either part. Returns the
    scene with the enlarged zone and [{fixture, pad, box}] of the islands added."""
    from dataclasses import replace
    from .auto import zone_boxes
    from .csg import Box, Union
    lo, hi = (np.asarray(v, float) for v in scene.body.bounds())
    eps = 1e-3 * float(np.linalg.norm(hi - lo))
    added, boxes = [], []
    for fx in scene.fixtures:
        if fx.kind not in ("pad", "lever"):
            continue
        axis, c = face_plane(fx.face, scene.body, scene.faces)
        inward = _inward(fx.face, scene.body, scene.faces, axis, c)
        along = axis_index(fx.along)
        perp = 3 - axis - along
        for k, p in enumerate(fx.pads if fx.kind == "lever" else (fx.at,)):
            n = 9
            P = np.zeros((n * n, 3))
            P[:, axis] = c + inward * eps
            P[:, perp] = np.repeat(np.linspace(p - fx.width / 2, p + fx.width / 2, n), n)
            P[:, along] = np.tile(np.linspace(lo[along] + eps, hi[along] - eps, n), n)
            if np.all(scene.zone.region.sdf(P) > 0):
                continue                                   # already on the lattice
            foot = P.copy()
            foot[:, axis] = c
            (blo, bhi), = zone_boxes([foot], lo, hi, 2.0 * mix.da, mix.da, mix.da)
            boxes.append(Box(tuple(float(v) for v in blo), tuple(float(v) for v in bhi)))
            added.append({"fixture": fx.name, "pad": k + 1 if fx.kind == "lever" else None,
                          "box": [blo.tolist(), bhi.tolist()]})
            log(f"[csl-fem] fixture '{fx.name}'{f' pad {k + 1}' if fx.kind == 'lever' else ''} sits on the elastic "
                f"FE part: a lattice island {[round(v, 1) for v in blo]} … {[round(v, 1) for v in bhi]} mm is added "
                "under it (a pad is glued to lattice nodes)")
    if not boxes:
        return scene, []
    region = Union((scene.zone.region,) + tuple(boxes))
    return replace(scene, zone=replace(scene.zone, region=region)), added


def _gauge_nodes(meso, g, spacing):
    out = []
    radius = g.radius if g.radius is not None else spacing
    a, b = np.asarray(g.a, float), np.asarray(g.b, float)
    mid, ab = 0.5 * (a + b), b - a
    for end, side in ((a, -1.0), (b, 1.0)):
        d = np.linalg.norm(meso.x - end[None], axis=1)
        # only the nodes on this end's side of the mid-plane (a CMOD gauge across a thin notch must not take the
        # other face's nodes)
        sel = np.flatnonzero((d <= radius) & (side * ((meso.x - mid) @ ab) > 0))
        if len(sel) == 0:
            raise InputError(f"gauge '{g.name}': no lattice node within radius = {radius:g} mm of {list(end)} "
                             f"(nearest at {d.min():.3g} mm): move the point onto the lattice or enlarge the radius")
        out.append(sel)
    return tuple(out)


def _build_fe(built: Built, log):
    """Mesh body − zone, condense it on COMM_WORLD, tie it to the lattice's interface, map fixtures to FE groups."""
    from ..fe.coupling import couple
    from ..fe.region import ElasticRegionSpec
    from .fe_part import build_fe_part
    sc = built.scene
    z = sc.zone
    E = z.E
    if E is None:
        if sc.material:
            raise InputError("[zone] E (the elastic FE part's Young's modulus, MPa) is required when [material] is "
                             "not the Section 6 default")
        E = 35000.0    # Section 6 concrete: the lattice interior measures 38.2 GPa, the platens 32.3 GPa
    t0 = time.perf_counter()
    fx_all = list(sc.fixtures)
    lc = z.mesh_size or max(2.0 * built.mix.da, 0.08 * float(np.min(np.ptp(built.meso.x, axis=0))))
    lci = z.interface_mesh_size or max(built.mix.da, lc / 2)
    kin_groups = []
    comps = {}
    # which fixtures reach the FE part is known after meshing; the builder names a group for each candidate
    spec_kw = dict(body=sc.body, zone=z.region, faces=sc.faces, fixtures=tuple(fx_all), lc=lc, lc_interface=lci)
    probe = _probe_groups(spec_kw)
    for fx in fx_all:
        g = f"fx:{fx.name}"
        if g not in probe:
            continue
        fd = built.fixtures[fx.name]
        fd.fe_region = "fe"
        if fx.control == "load":
            raise InputError(f"fixture '{fx.name}' is under load control and touches the elastic FE part: load "
                             "control is available on the lattice only (extend the zone over face "
                             f"{fx.face!r}, or use displacement control)")
        if fx.kind == "platen" and fx.rotation == "free":
            raise InputError(f"fixture '{fx.name}': rotation = 'free' is available on the lattice only (face "
                             f"{fx.face!r} is elastic FE there)")
        if fx.lateral == "friction":
            raise InputError(f"fixture '{fx.name}': lateral = 'friction' is available on the lattice only")
        if fx.kind == "line":
            cc = (0, 1, 2) if fx.hold == "pin" else tuple(sorted({fd.axis, axis_index(fx.along)}))
        else:
            cc = (0, 1, 2) if fx.lateral == "glued" else tuple(sorted({fd.axis}
                                                                     | {axis_index(a) for a in fx.hold_lateral}))
        kin_groups.append(g)
        comps[g] = cc
        fd.fe_group = g
    drivers = [g for g in kin_groups if built.fixtures[g[3:]].fixture.control == "displacement"]
    if len(drivers) > 1:
        raise InputError(f"fixtures {[g[3:] for g in drivers]} are all displacement-controlled on the FE part: "
                         "one moving FE fixture per scene is supported")
    spec = ElasticRegionSpec(name="fe", mesh=_Builder(spec_kw), E=E, nu=z.nu, density=z.density,
                             interface_groups=("interface",), kinematic_groups=tuple(kin_groups),
                             kinematic_components=comps if kin_groups else (0, 1, 2),
                             kinematic_overlap="interface")
    built.fe_spec = spec
    built.fe_regions.append(("fe", spec, {"interface": "interface"}, "exact"))
    built.fe_info = {"E": E, "nu": z.nu, "mesh_size": lc, "interface_mesh_size": lci,
                     "kinematic_groups": kin_groups, "n_nodes": probe["__n_nodes"],
                     "volume": probe["__volume"]}
    lat_vol = float(built.meso.cell_volume.sum())
    built.fe_info["lattice_volume_fraction"] = lat_vol / (lat_vol + probe["__volume"])
    built.fe_info["condense_s"] = time.perf_counter() - t0


def _build_pad(built: Built, fd: FixtureDofs, spacing):
    """A pad fixture: its gmsh rocker (fe_part.build_pad) as an elastic region tied to the lattice face it sits on."""
    from ..fe.region import ElasticRegionSpec
    fx = fd.fixture
    sc = built.scene
    if fx.face not in built.meso.face_names or len(built.meso.nodes_on(fx.face)) == 0:
        raise InputError(f"fixture '{fx.name}': a pad must sit on a lattice face; face {fx.face!r} has no lattice "
                         "node (extend the lattice zone over it, or use a line on the FE part)")
    along = axis_index(fx.along)
    perp = 3 - along - fd.axis
    x = built.meso.x[built.meso.nodes_on(fx.face)]
    # the pad's base nodes are tied to the face's triangles (they need not fall on lattice nodes): the face must
    # cover the base
    if not (x[:, perp].min() - 1e-6 <= fx.at - fx.width / 2 and fx.at + fx.width / 2 <= x[:, perp].max() + 1e-6):
        raise InputError(f"fixture '{fx.name}': the pad (at = {fx.at:g} mm, width = {fx.width:g} mm) is not on the "
                         f"lattice part of face {fx.face!r} (it spans {x[:, perp].min():g} … {x[:, perp].max():g} mm "
                         "there)")
    _, c = face_plane(fx.face, sc.body, sc.faces)
    lo, hi = (np.asarray(v, float) for v in sc.body.bounds())
    span = (float(x[:, along].min()), float(x[:, along].max()))
    kw = dict(axis=fd.axis, plane=c, outward=-fd.inward, along=along, perp=perp, at=fx.at, width=fx.width,
              height=fx.height, span=span, lc=min(fx.width / 4.0, spacing / 2.0), name=f"pad_{fx.name}")
    comps = (0, 1, 2) if fx.hold == "pin" else tuple(sorted({fd.axis, along}))
    spec = ElasticRegionSpec(name=f"pad_{fx.name}", mesh=_Builder(kw, "build_pad"), E=fx.E, nu=fx.nu, density=7.85e-9,
                             interface_groups=("base",), kinematic_groups=("apex",), kinematic_components=comps)
    fd.fe_group, fd.fe_region = "apex", f"pad_{fx.name}"
    built.fe_regions.append((f"pad_{fx.name}", spec, {"base": fx.face}, "contained"))


def _build_lever(built: Built, fd: FixtureDofs, spacing):
    """A lever fixture: a steel beam (fe_part.build_lever_beam) on two rocker pads (fe_part.build_pad), each part
    condensed (eqs. (21)–(27)) and the three assembled into one operator (csl_fem.fe.assembly.assemble_condensed):
    pad 1's apex shares the beam's three translations (a pin), pad 2's only the normal one (a roller, as
    ``hinges`` says); the pads' bases are the operator's interface groups ``pad_1``, ``pad_2`` on the lattice face,
    the beam's actuator line its kinematic set (set 1). Paper Section 6, four-point shear."""
    from ..fe.assembly import assemble_condensed
    from ..fe.condensation import condense
    from ..fe.region import ElasticRegionSpec, FERegion
    fx = fd.fixture
    sc = built.scene
    nm = f"lever_{fx.name}"
    if fx.face not in built.meso.face_names or len(built.meso.nodes_on(fx.face)) == 0:
        raise InputError(f"fixture '{fx.name}': a lever's pads must sit on a lattice face; face {fx.face!r} has no "
                         "lattice node (extend the lattice zone over both pads)")
    along = axis_index(fx.along)
    if along == fd.axis:
        raise InputError(f"fixture '{fx.name}': along = {fx.along!r} is the normal of face {fx.face!r}; the pads' "
                         "apex lines lie in the face")
    perp = 3 - along - fd.axis
    x = built.meso.x[built.meso.nodes_on(fx.face)]
    for k, p in enumerate(fx.pads):
        if not (x[:, perp].min() - 1e-6 <= p - fx.width / 2 and p + fx.width / 2 <= x[:, perp].max() + 1e-6):
            raise InputError(f"fixture '{fx.name}': pad {k + 1} (at = {p:g} mm, width = {fx.width:g} mm) is not on the "
                             f"lattice part of face {fx.face!r} (it spans {x[:, perp].min():g} … "
                             f"{x[:, perp].max():g} mm there): the lattice zone must cover both pads")
    _, c = face_plane(fx.face, sc.body, sc.faces)
    span = (float(x[:, along].min()), float(x[:, along].max()))
    out = -fd.inward
    lc_pad = min(fx.width / 4.0, spacing / 2.0)
    n_line = max(4, int(round((span[1] - span[0]) / lc_pad))) + 1
    comm_parts = {}
    specs = {}
    for k, p in enumerate(fx.pads):
        kw = dict(axis=fd.axis, plane=c, outward=out, along=along, perp=perp, at=p, width=fx.width,
                  height=fx.height, span=span, lc=lc_pad, name=f"{nm}_pad_{k + 1}", n_line=n_line)
        specs[f"pad_{k + 1}"] = ElasticRegionSpec(name=f"{nm}_pad_{k + 1}", mesh=_Builder(kw, "build_pad"), E=fx.E,
                                                  nu=fx.nu, density=7.85e-9, interface_groups=("base", "apex"))
    lo_p, hi_p = min(fx.pads), max(fx.pads)
    extent = (lo_p - fx.width / 2 - 10.0, hi_p + fx.width / 2 + 10.0)
    kw = dict(axis=fd.axis, plane=c + out * fx.height, outward=out, along=along, perp=perp, pads=fx.pads,
              actuator=fx.actuator, extent=extent, height=fx.beam_height, span=span, n_line=n_line,
              lc=fx.beam_height / 3.0, lc_line=lc_pad, name=f"{nm}_beam")
    specs["beam"] = ElasticRegionSpec(name=f"{nm}_beam", mesh=_Builder(kw, "build_lever_beam"), E=fx.E, nu=fx.nu,
                                      density=7.85e-9, interface_groups=("apex_1", "apex_2"),
                                      kinematic_groups=("actuator",),
                                      kinematic_components=(0, 1, 2) if fx.hold == "pin" else
                                      tuple(sorted((fd.axis, along))))
    for part, spec in specs.items():
        comm_parts[part] = condense(FERegion(spec))
    comps = {"pin": (0, 1, 2), "roller": (fd.axis,)}
    ties = [("beam", "apex_1", "pad_1", "apex", comps[fx.hinges[0]]),
            ("beam", "apex_2", "pad_2", "apex", comps[fx.hinges[1]])]
    op, _, _ = assemble_condensed(comm_parts, [("pad_1", "base", "pad_1"), ("pad_2", "base", "pad_2")], ties, "beam")
    fd.fe_group, fd.fe_region = "actuator", nm
    built.fe_regions.append((nm, op, {"pad_1": fx.face, "pad_2": fx.face}, "contained"))
    built.fe_info.setdefault("levers", {})[fx.name] = {
        "n1": op.n1, "n3": op.n3, "pads": list(fx.pads), "actuator": fx.actuator, "hinges": list(fx.hinges),
        "hold": fx.hold, "perp_axis": perp,
        "lever_ratio_F2_over_F1": abs(fx.actuator - fx.pads[0]) / abs(fx.pads[1] - fx.actuator)}


class _Builder:
    """A picklable gmsh builder (ElasticRegionSpec.mesh): ``csl_fem.scene.fe_part.<fn>(**kw)`` — the FE part
    (body − zone, ``build_fe_part``) or a pad fixture (``build_pad``)."""

    def __init__(self, kw, fn="build_fe_part"):
        self.kw = kw
        self.fn = fn

    def __call__(self):
        from . import fe_part
        return getattr(fe_part, self.fn)(**self.kw)

    def __repr__(self):
        return f"scene {self.fn}({self.kw.get('name', '')})"


def _probe_groups(kw):
    """Build the FE part once on this rank to learn its groups, node count and volume."""
    from .. import compat
    from .fe_part import build_fe_part
    with compat.gmsh_session() as g:
        out = build_fe_part(**kw)
        vol = float(sum(g.model.occ.getMass(3, t) for _, t in g.model.getEntities(3)))
        g.model.remove()
    res = dict(out["groups"])
    res["__n_nodes"] = out["n_nodes"]
    res["__volume"] = vol
    return res
