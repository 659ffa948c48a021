"""What an experiment is: the frozen description of a scene, and its TOML form. Units: N, mm, s, tonne (MPa).

A :class:`Scene` holds the body (CSG, csg.py), its named faces, the lattice zone (the whole body, or a region with
elastic FE elsewhere), the mix and material, the fixtures (platens and line supports, each fixed or under
displacement / load control), the probes (clip gauges) and the control (loading rate criterion, Δt, damping, stop
criteria). :func:`scene_from_dict` / :func:`load_scene` read the TOML schema of docs/scenes.md; every key is
checked before any computation (unknown keys refused with the closest valid name, every number for type,
finiteness and range) — :class:`csl_fem.validate.InputError` names the key, the value and what is valid.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
import math
import os

from ..validate import InputError, check_keys, choice, no_text
from ..validate import non_negative as _non_negative, number as _number, positive as _positive
from ..validate import seed as _seed

# a scene file's numbers are TOML numbers: text that spells one is refused (a quoted value is a slip)
number, positive, non_negative, seed_value = (no_text(f) for f in (_number, _positive, _non_negative, _seed))
from ..plausible import check_fe_modulus
from .body import BBOX_FACES, FaceSelector
from .csg import AXES, Box, Cylinder, Difference, Prism, Solid, Union, axis_index

__all__ = ["Scene", "Fixture", "Gauge", "Zone", "Control", "Stop", "Stage", "scene_from_dict", "load_scene", "TOP_KEYS",
           "LATTICE_MPI"]


@dataclass(frozen=True)
class Zone:
    """Where the lattice is. ``region`` None: the whole body; else a Solid — the body outside it is elastic FE
    (E [MPa], ν, density [t/mm³], mesh sizes [mm]); ``skin`` [mm]: struts within this distance of the lattice–FE
    interface stay elastic (docs/fe_coupling.md)."""
    region: Solid | None = None
    E: float | None = None
    nu: float = 0.19
    density: float = 2.4e-9
    mesh_size: float | None = None
    interface_mesh_size: float | None = None
    skin: float = 0.0
    #: ``lattice = "auto"``: options of the automatic zone (csl_fem.scene.auto), None otherwise
    auto: object = None
    #: what the run does when a crack reaches the lattice–FE interface: "stop", "grow" (enlarge the zone by
    #: ``margin`` and start again) or "off"; ``guard_band`` [mm] the band beside the interface that is watched
    #: (default 1.5 d_a), ``guard_fraction`` the share of the dissipated energy in it that trips the guard,
    #: ``guard_floor`` the least band energy that trips it: "crack" (G_t × band × the body's thickness — one crack
    #: across the band), "facet" (½ G_t d_a², one facet's worth) or a number [N·mm] (docs/scenes.md)
    guard: str = "stop"
    guard_band: float | None = None
    guard_fraction: float = 0.1
    guard_floor: object = "crack"
    max_grow: int = 3


GUARD_FLOORS = ("crack", "facet")


def guard_floor_of(v, where="[zone] guard_floor"):
    """``guard_floor`` checked: "crack", "facet" or a number ≥ 0 [N·mm]."""
    if isinstance(v, str):
        if v not in GUARD_FLOORS:
            from ..validate import suggest
            hint = suggest(v, GUARD_FLOORS)
            raise InputError(f"{where} = {v!r} is invalid{f' (did you mean {hint!r}?)' if hint else ''}: valid "
                             "values are 'crack', 'facet' or a number ≥ 0 [N·mm]")
        return v
    return non_negative(where, v, "N·mm")


@dataclass(frozen=True)
class Fixture:
    """A rigid fixture acting on a face of the body (lattice nodes, or FE nodes where the face is elastic).

    kind: ``"platen"`` — a rigid plate glued to the face (or to the part of it inside ``within``);
        ``"line"`` — a knife-edge / roller / pin line across the face along ``along`` at ``at`` (the coordinate
        along the face's third axis), ``width`` [mm] wide;
        ``"pad"`` — an elastic (steel: ``E`` 200 GPa, ``nu`` 0.3) rocker pad ``width`` wide and ``height`` high glued to
        a lattice face along ``along`` at ``at``, loaded or held on its apex line (a knife edge that spreads the load
        over the pad's base instead of a few lattice nodes);
        ``"lever"`` — a steel lever beam (``beam_height`` deep, ``E``, ``nu``) on two rocker pads glued to a lattice face
        at ``pads`` = (p_1, p_2) along ``along``, pushed through a hinge line at ``actuator`` on its far face (the
        four-point-shear loading beam of paper Section 6): pad 1 is hinged to the beam, pad 2 is a roller that
        transmits only the normal force (``hinges``), so the pad forces split as F_2/F_1 = (a − p_1)/(p_2 − a);
        ``hold`` says whether the actuator line also holds the beam across ("pin") or only along its normal and
        its line ("roller", the default: the supports hold the specimen across).
    face: a face name (docs/scenes.md: x0 … z1, named faces, named primitives).
    control: ``"fixed"``, ``"displacement"`` or ``"load"`` (along the face normal axis); ``direction`` ±1 is the
        sign of the motion / force along that axis (default: into the specimen, a push); ``value`` the final displacement [mm] or force [N] if given
        (else the run goes until a stop criterion); ``rate`` [mm/s or N/s] if given (else derived by the library).
    lateral: ``"glued"`` (in-plane DOFs held), ``"free"`` (frictionless) or ``"friction"`` (Coulomb, ``mu``).
    rotation: ``"locked"`` or ``"free"`` (platens on the lattice only).
    hold (lines): ``"roller"`` (the normal DOF and the line direction held: free to slide across the line) or
        ``"pin"`` (all three translations held).
    """
    name: str
    kind: str
    face: str
    control: str = "fixed"
    direction: float | None = None   # ±1; default: the inward normal of the face (push)
    value: float | None = None
    rate: float | None = None
    lateral: str = "glued"
    mu: float | None = None
    rotation: str = "locked"
    within: tuple | None = None
    along: str | None = None
    at: float | None = None
    width: float | None = None
    hold: str = "roller"
    height: float | None = None
    E: float = 200000.0
    nu: float = 0.3
    also: tuple = ()                 # platens: further faces the same rigid plate is glued to (an L-shaped frame)
    axis: str | None = None          # platens: the acting axis (default: the face's normal)
    grip: float = 0.0                # platens: also hold every lattice node within this depth of the faces [mm]
    hold_lateral: tuple = ()         # platens with lateral = "free": in-plane axes still held (e.g. ("z",))
    before: str = "held"             # [[stage]] runs: before its own stage, "held" (at zero) or "free" (zero force)
    pads: tuple = ()                 # levers: the two pads' positions [mm] along the face's other in-plane axis
    actuator: float | None = None    # levers: the actuator hinge's position [mm] (same axis)
    beam_height: float | None = None  # levers: the steel beam's depth [mm]
    hinges: tuple = ("pin", "roller")  # levers: how each pad's apex meets the beam
    follows: str | None = None       # displacement-controlled: moves with that fixture, u = ratio × its u
    ratio: float = 1.0


@dataclass(frozen=True)
class Gauge:
    """A clip gauge / extensometer: the relative displacement of the lattice nodes near ``b`` and near ``a``
    (within ``radius`` [mm] on the body's surface) along ``axis`` [mm], positive when they move apart."""
    name: str
    a: tuple
    b: tuple
    axis: str
    radius: float | None = None      # default: the surface-node spacing 2 ξ d_a of the mix


@dataclass(frozen=True)
class Stop:
    """Stop criteria: ``drop`` — the driving fixture's force has fallen below drop × its peak after the peak
    (and the displacement exceeds ``after`` × the displacement at the peak); ``max_displacement`` [mm] of the driving
    fixture; ``max_gauge`` = (gauge name, value [mm])."""
    drop: float | None = 0.3
    after: float = 1.5
    max_displacement: float | None = None
    max_gauge: tuple | None = None


#: values of ``[control] lattice_mpi`` (and ``csl-fem run --lattice-mpi``)
LATTICE_MPI = ("distributed", "replicated")


@dataclass(frozen=True)
class Control:
    """Loading time scale and integration. The driving fixture's rate puts the estimated peak at
    ``periods_to_peak`` periods of the fundamental mode of the loaded structure (a quasi-static criterion; the
    library computes the mode from an elastic static solution, eq. of docs/scenes.md); ``dt_factor`` × the
    critical step; damping C = 2 ``damping_ratio`` ω_1 (eq. (14)); ``t_end`` [s] an upper bound (default: 40 × the
    time to the estimated peak); ``records`` history records over the run. ``lattice_mpi``: how the lattice runs
    under ``mpirun -n P`` with P > 1 — "distributed" (csl_fem.distributed: each rank owns a part of the nodes, the
    serial history bit for bit) or "replicated" (csl_fem.parallel: every rank holds the whole lattice); ignored
    serially. ``max_steps``: the largest plan a run accepts (default: 10⁸ steps and an estimated 24 h of wall time;
    a larger plan is refused before computing, naming what made it large)."""
    periods_to_peak: float = 5.0
    peak_factor: float = 2.5
    dt_factor: float = 0.9
    damping_ratio: float = 0.05
    t_end: float | None = None
    records: int = 400
    stop: Stop = field(default_factory=Stop)
    lattice_mpi: str = "distributed"
    max_steps: int | None = None


@dataclass(frozen=True)
class Stage:
    """One stage of a multi-stage loading (e.g. Nooru-Mohamed paths 4: shear force first, then tension): the
    fixture ``driver`` (not fixed) moves or is loaded from where it is to ``value`` [mm or N] at ``rate`` (default:
    derived as for a single driver); earlier drivers hold their final value (in their own control mode), later ones
    stay at zero. The last stage may omit ``value``: it runs until a stop criterion."""
    driver: str
    value: float | None = None
    rate: float | None = None


@dataclass(frozen=True)
class Scene:
    """An experiment (N, mm, s, tonne). See the module docstring and docs/scenes.md."""
    name: str
    body: Solid
    fixtures: tuple
    faces: tuple = ()
    zone: Zone = field(default_factory=Zone)
    mix: dict = field(default_factory=dict)
    material: dict = field(default_factory=dict)
    gauges: tuple = ()
    control: Control = field(default_factory=Control)
    seed: int = 1
    smoke: dict = field(default_factory=dict)
    source: str | None = None
    stages: tuple = ()

    def __post_init__(self):
        names = [f.name for f in self.fixtures] + [g.name for g in self.gauges]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise InputError(f"scene '{self.name}': fixture/gauge names must be unique, repeated: {dup}")
        if not self.fixtures:
            raise InputError(f"scene '{self.name}': no fixture: a scene needs at least one [[fixture]]")
        valid = set(self.face_names())
        for f in self.fixtures:
            for face in (f.face,) + tuple(f.also):
                if face not in valid:
                    from ..validate import suggest
                    s = suggest(face, valid)
                    raise InputError(f"fixture '{f.name}': face = {face!r} is unknown"
                                     f"{f' (did you mean {s!r}?)' if s else ''}; valid faces: {sorted(valid)}")
        byname = {f.name: f for f in self.fixtures}
        for f in self.fixtures:
            if f.follows is None:
                continue
            lead = byname.get(f.follows)
            if lead is None or lead is f or lead.control != "displacement" or lead.follows is not None:
                raise InputError(f"fixture '{f.name}': follows = {f.follows!r} must name another displacement-"
                                 f"controlled fixture that follows none (candidates: "
                                 f"{sorted(g.name for g in self.fixtures if g.control == 'displacement' and g.follows is None and g is not f)})")
            if f.kind == "lever" or lead.kind == "lever":
                raise InputError(f"fixture '{f.name}': follows is available for platens, lines and pads, not levers")
        drivers = [f for f in self.fixtures if f.control != "fixed" and f.follows is None]
        if not drivers:
            raise InputError(f"scene '{self.name}': every fixture is 'fixed': give one control = 'displacement' or "
                             "'load'")
        from .fe_part import face_plane
        for f in self.fixtures:
            for face in (f.face,) + tuple(f.also):
                try:
                    normal, _ = face_plane(face, self.body, self.faces)
                except ValueError:
                    raise InputError(f"fixture '{f.name}': face {face!r} is not a plane the fixture can act on: use a "
                                     "bounding-box face (x0 … z1) or a [faces] plane") from None
                if f.along is not None and axis_index(f.along) == normal:
                    raise InputError(f"fixture '{f.name}': along = {f.along!r} is the normal of face {face!r}: the line "
                                     "must lie in the face (one of the two other axes)")
                if f.along is not None and face == f.face:
                    perp = 3 - normal - axis_index(f.along)
                    blo, bhi = (float(v[perp]) for v in self.body.bounds())
                    pos = [("at", f.at)] if f.kind in ("line", "pad") else \
                        [("at", tuple(f.pads)), ("actuator", f.actuator)] if f.kind == "lever" else []
                    for key, v in pos:
                        vals = v if isinstance(v, tuple) else (v,)
                        if any(q is not None and not (blo <= q <= bhi) for q in vals):
                            raise InputError(
                                f"fixture '{f.name}': {key} = {list(vals) if len(vals) > 1 else vals[0]!r} mm lies "
                                f"outside the body: with along = {f.along!r} on face {face!r} it is the "
                                f"{'xyz'[perp]} coordinate, and the body spans {'xyz'[perp]} = {blo:g} … {bhi:g} mm "
                                f"(along is the line's own direction; at is measured across it)")
        if not self.stages:
            extra = [f.name for f in drivers[1:] if not (f.control == "load" and f.value is None and f.rate is None)]
            if extra:
                raise InputError(f"scene '{self.name}': fixtures {[drivers[0].name] + extra} are all driven: one driver "
                                 "per run (a load-controlled fixture without value applies zero force); use [[stage]] "
                                 "to drive several in turn, or make the others fixed")
        byname = {f.name: f for f in self.fixtures}
        seen = set()
        for k, st in enumerate(self.stages):
            if st.driver not in byname:
                raise InputError(f"[[stage]] #{k + 1}: driver = {st.driver!r} is no fixture (fixtures: {sorted(byname)})")
            if byname[st.driver].control == "fixed":
                raise InputError(f"[[stage]] #{k + 1}: driver {st.driver!r} is a fixed fixture: give it control = "
                                 "'displacement' or 'load'")
            if st.driver in seen:
                raise InputError(f"[[stage]] #{k + 1}: fixture {st.driver!r} drives two stages (one stage each)")
            seen.add(st.driver)
            if st.value is None and k < len(self.stages) - 1:
                raise InputError(f"[[stage]] #{k + 1}: only the last stage may omit value (where the stage ends)")

    def face_names(self):
        from .body import face_names_of
        return face_names_of(self.body, self.faces, self.zone.region)

    @property
    def driver(self) -> Fixture:
        """The fixture that loads the specimen: the last stage's driver, or the first fixture that is not fixed."""
        if self.stages:
            return next(f for f in self.fixtures if f.name == self.stages[-1].driver)
        return next(f for f in self.fixtures if f.control != "fixed" and f.follows is None)

    def for_smoke(self) -> "Scene":
        """The scene's ``[smoke]`` variant: a coarser mix, a faster loading, an earlier stop (10 s to 2 min on one
        core, for CI)."""
        sm = dict(self.smoke)
        mix = dict(sm["mix"]) if "mix" in sm else ({"d_0": 8.0} if not self.mix else dict(self.mix))
        ctl = self.control
        st = replace(ctl.stop, drop=sm.get("drop", 0.6 if ctl.stop.drop is not None else None))
        ctl = replace(ctl, periods_to_peak=sm.get("periods_to_peak", min(ctl.periods_to_peak, 2.0)), stop=st,
                      records=min(ctl.records, 200))
        return replace(self, mix=mix, control=ctl)


# ------------------------------------------------------------------------------------------ TOML schema
TOP_KEYS = ("scene", "body", "faces", "zone", "mix", "material", "fixture", "gauge", "control", "stop", "smoke",
            "stage")
PRIMITIVE_KEYS = {"box": ("lo", "hi", "size", "origin"), "cylinder": ("center", "axis", "radius", "length"),
                  "prism": ("polygon", "axis", "lo", "hi")}
FIXTURE_KEYS = ("name", "type", "face", "control", "direction", "value", "rate", "lateral", "mu", "rotation", "within",
                "along", "at", "width", "hold", "height", "E", "nu", "axis", "grip", "before", "actuator", "beam_height",
                "hinges", "follows", "ratio")
MIX_KEYS = ("d_a", "d_0", "sizes", "fractions", "fuller_exponent", "cement_content", "water_cement_ratio",
            "aggregate_cement_ratio", "aggregate_density", "air_content")
MATERIAL_KEYS = ("E_m", "E_a", "alpha", "sigma_t", "sigma_s", "G_t", "G_s", "lambda0", "sigma_c", "K_c", "beta", "mu",
                 "n_c", "density", "strength_function", "slope_plane", "file")


def _vec(where, v, n=3):
    if not (isinstance(v, (list, tuple)) and len(v) == n):
        raise InputError(f"{where} = {v!r} is invalid: it must be a list of {n} numbers [mm]")
    return tuple(number(f"{where}[{i}]", x, unit="mm") for i, x in enumerate(v))


def _primitive(where, d) -> Solid:
    if not isinstance(d, dict):
        raise InputError(f"{where} must be a table, e.g. {{ box = {{ lo = [0, 0, 0], hi = [100, 100, 100] }} }}")
    check_keys(d, ("name", "box", "cylinder", "prism", "solid"), where)
    kinds = [k for k in ("box", "cylinder", "prism", "solid") if k in d]
    if len(kinds) != 1:
        raise InputError(f"{where}: give exactly one of box, cylinder, prism, solid (got {kinds or 'none'})")
    if kinds[0] == "solid":          # a nested CSG solid: { solid = { add = […], cut = […] } } (e.g. an annulus)
        if "name" in d:
            raise InputError(f"{where}: a nested solid takes no name (name its primitives inside)")
        if not isinstance(d["solid"], dict):
            raise InputError(f"{where}.solid must be a table {{ add = […], cut = […] }}")
        return _solid(f"{where}.solid", d["solid"])
    k = kinds[0]
    p = d[k]
    w = f"{where}.{k}"
    if not isinstance(p, dict):
        raise InputError(f"{w} must be a table")
    check_keys(p, PRIMITIVE_KEYS[k], w)
    name = d.get("name")
    if name is not None and not isinstance(name, str):
        raise InputError(f"{where}.name = {name!r} is invalid: a string")
    try:
        if k == "box":
            if "lo" in p or "hi" in p:
                if "size" in p or "origin" in p:
                    raise InputError(f"{w}: give lo/hi or size/origin, not both")
                return Box(_vec(f"{w}.lo", p.get("lo")), _vec(f"{w}.hi", p.get("hi")), name)
            return Box.from_size(_vec(f"{w}.size", p.get("size")), _vec(f"{w}.origin", p.get("origin", [0, 0, 0])),
                                 name)
        if k == "cylinder":
            for key in ("center", "axis", "radius", "length"):
                if key not in p:
                    raise InputError(f"{w}: missing key '{key}'")
            return Cylinder(_vec(f"{w}.center", p["center"]), choice(f"{w}.axis", p["axis"], list(AXES)),
                            positive(f"{w}.radius", p["radius"], "mm"), positive(f"{w}.length", p["length"], "mm"),
                            name)
        for key in ("polygon", "axis", "lo", "hi"):
            if key not in p:
                raise InputError(f"{w}: missing key '{key}'")
        poly = p["polygon"]
        if not (isinstance(poly, list) and len(poly) >= 3):
            raise InputError(f"{w}.polygon = {poly!r} is invalid: a list of ≥ 3 [a, b] vertices [mm]")
        verts = tuple(_vec(f"{w}.polygon[{i}]", q, 2) for i, q in enumerate(poly))
        return Prism(verts, choice(f"{w}.axis", p["axis"], list(AXES)), number(f"{w}.lo", p["lo"], unit="mm"),
                     number(f"{w}.hi", p["hi"], unit="mm"), name)
    except InputError:
        raise
    except ValueError as e:
        raise InputError(f"{w}: {e}") from None


def _solid(where, d) -> Solid:
    """[body] / [zone]: ``add`` (list of primitives, united) minus ``cut`` (list of primitives); a list entry may be
    a nested solid ``{ solid = { add = […], cut = […] } }`` (an annulus: a cylinder minus a smaller one)."""
    check_keys(d, ("add", "cut"), where)
    add = d.get("add")
    if not (isinstance(add, list) and add):
        raise InputError(f"{where}: 'add' must list at least one primitive ([[{where[1:-1]}.add]] box = …)")
    parts = [_primitive(f"{where}.add[{i}]", a) for i, a in enumerate(add)]
    s = parts[0] if len(parts) == 1 else Union(tuple(parts))
    cut = d.get("cut", [])
    if not isinstance(cut, list):
        raise InputError(f"{where}.cut must be a list of primitives ([[{where[1:-1]}.cut]])")
    for i, c in enumerate(cut):
        s = Difference(s, _primitive(f"{where}.cut[{i}]", c))
    return s


def _fixture(i, d, where) -> Fixture:
    w = f"{where} [[fixture]] #{i + 1}"
    if not isinstance(d, dict):
        raise InputError(f"{w} must be a table")
    check_keys(d, FIXTURE_KEYS, w)
    for key in ("name", "type", "face"):
        if key not in d:
            raise InputError(f"{w}: missing key '{key}'")
    name = d["name"]
    w = f"fixture '{name}'"
    face = d["face"]
    also = ()
    if isinstance(face, list):
        if not face or not all(isinstance(f, str) for f in face):
            raise InputError(f"{w}: face = {face!r} is invalid: a face name or a list of face names")
        if d["type"] != "platen":
            raise InputError(f"{w}: a list of faces is for platens only (one rigid plate glued to several faces)")
        face, also = face[0], tuple(face[1:])
    lateral_axes = ()
    if isinstance(d.get("lateral"), list):
        lateral_axes = tuple(choice(f"{w}: lateral", a, list(AXES)) for a in d["lateral"])
        d = dict(d, lateral="free")
    kind = choice(f"{w}: type", d["type"], ["platen", "line", "pad", "lever"])
    control = choice(f"{w}: control", d.get("control", "fixed"), ["fixed", "displacement", "load"])
    kw = dict(name=str(name), kind=kind, face=str(face), control=control, also=also, hold_lateral=lateral_axes)
    if "axis" in d:
        if kind != "platen":
            raise InputError(f"{w}: 'axis' applies to platens only (lines and pads act along their face's normal)")
        kw["axis"] = choice(f"{w}: axis", d["axis"], list(AXES))
    if "before" in d:
        kw["before"] = choice(f"{w}: before", d["before"], ["held", "free"])
        if control == "fixed":
            raise InputError(f"{w}: 'before' applies to fixtures driven by a [[stage]] (not to fixed ones)")
    if "grip" in d:
        if kind != "platen":
            raise InputError(f"{w}: 'grip' applies to platens only")
        kw["grip"] = non_negative(f"{w}: grip", d["grip"], "mm")
    if "direction" in d:
        kw["direction"] = float(choice(f"{w}: direction", d["direction"], [-1, 1]))
    if "value" in d:
        kw["value"] = number(f"{w}: value", d["value"], lo=0, lo_open=True,
                             unit="mm" if control == "displacement" else "N")
    if "rate" in d:
        kw["rate"] = positive(f"{w}: rate", d["rate"], "mm/s or N/s")
    if control == "fixed":
        for key in ("value", "rate", "direction"):
            if key in d:
                raise InputError(f"{w}: '{key}' does not apply to control = 'fixed'")
    if "follows" in d or "ratio" in d:
        if "follows" not in d:
            raise InputError(f"{w}: ratio is given without follows (the fixture whose displacement this one follows)")
        if control != "displacement":
            raise InputError(f"{w}: follows needs control = 'displacement' (u = ratio × the leader's u), not "
                             f"{control!r}")
        for key in ("value", "rate"):
            if key in d:
                raise InputError(f"{w}: '{key}' does not apply to a fixture that follows another (its motion is "
                                 "ratio × the leader's)")
        kw["follows"] = str(d["follows"])
        kw["ratio"] = number(f"{w}: ratio", d.get("ratio", 1.0), lo=0, lo_open=True)
    kw["lateral"] = choice(f"{w}: lateral", d.get("lateral", "glued"), ["glued", "free", "friction"])
    if kw["lateral"] == "friction":
        if "mu" not in d:
            raise InputError(f"{w}: lateral = 'friction' needs mu (the Coulomb coefficient ≥ 0)")
        kw["mu"] = non_negative(f"{w}: mu", d["mu"])
    elif "mu" in d:
        raise InputError(f"{w}: mu is given but lateral = {kw['lateral']!r}: use lateral = 'friction'")
    kw["rotation"] = choice(f"{w}: rotation", d.get("rotation", "locked"), ["locked", "free"])
    if "within" in d:
        v = d["within"]
        if not (isinstance(v, list) and len(v) == 2):
            raise InputError(f"{w}: within = {v!r} is invalid: [[x0, y0, z0], [x1, y1, z1]]")
        kw["within"] = (_vec(f"{w}: within[0]", v[0]), _vec(f"{w}: within[1]", v[1]))
    if kind == "pad":
        for key in ("along", "at", "width"):
            if key not in d:
                raise InputError(f"{w}: a pad needs '{key}' (along: the apex line's direction; at: its position [mm] "
                                 "along the face's other in-plane axis; width: the base width [mm])")
        for key in ("lateral", "mu", "rotation", "within"):
            if key in d:
                raise InputError(f"{w}: '{key}' does not apply to a pad (it is glued and turns about its apex)")
        if control == "load":
            raise InputError(f"{w}: a pad is displacement-controlled or fixed (load control: use a platen)")
        kw["along"] = choice(f"{w}: along", d["along"], list(AXES))
        kw["at"] = number(f"{w}: at", d["at"], unit="mm")
        kw["width"] = positive(f"{w}: width", d["width"], "mm")
        kw["height"] = positive(f"{w}: height", d.get("height", 0.6 * kw["width"]), "mm")
        kw["E"] = check_fe_modulus(positive(f"{w}: E", d.get("E", 200000.0), "MPa"), f"{w}: E")
        kw["nu"] = number(f"{w}: nu", d.get("nu", 0.3), lo=-1, hi=0.5, lo_open=True, hi_open=True)
        kw["hold"] = choice(f"{w}: hold", d.get("hold", "roller"), ["roller", "pin"])
    elif kind == "lever":
        kw.update(_lever_keys(w, d, control))
    elif kind == "line":
        for key in ("along", "at"):
            if key not in d:
                raise InputError(f"{w}: a line fixture needs '{key}' (along: the line's direction x/y/z; at: its "
                                 "position [mm] along the face's other in-plane axis)")
        kw["along"] = choice(f"{w}: along", d["along"], list(AXES))
        kw["at"] = number(f"{w}: at", d["at"], unit="mm")
        if "width" in d:
            kw["width"] = positive(f"{w}: width", d["width"], "mm")
        kw["hold"] = choice(f"{w}: hold", d.get("hold", "roller"), ["roller", "pin"])
        if "rotation" in d:
            raise InputError(f"{w}: rotation does not apply to a line (a knife edge turns freely)")
        for key in ("lateral", "mu", "within", "grip"):
            if key in d:
                raise InputError(f"{w}: '{key}' does not apply to a line (use hold = 'roller' or 'pin')")
    else:
        for key in ("along", "at", "width", "hold", "height", "E", "nu", "actuator", "beam_height", "hinges"):
            if key in d:
                raise InputError(f"{w}: '{key}' does not apply to type = 'platen'")
    return Fixture(**kw)


def _bool(where, v) -> bool:
    if not isinstance(v, bool):
        raise InputError(f"{where} = {v!r} is invalid: true or false")
    return v


def _lever_keys(w, d, control) -> dict:
    """The keys of a ``type = "lever"`` fixture (steel lever beam on two rocker pads), checked."""
    for key in ("along", "at", "width", "actuator", "beam_height"):
        if key not in d:
            raise InputError(f"{w}: a lever needs '{key}' (along: the pads' apex lines' direction; at = [p1, p2]: the "
                             "two pads' positions [mm] along the face's other in-plane axis; width: the pads' base "
                             "width [mm]; actuator: the hinge position [mm] on the same axis; beam_height [mm])")
    for key in ("lateral", "mu", "rotation", "within", "grip"):
        if key in d:
            raise InputError(f"{w}: '{key}' does not apply to a lever (its pads are glued; give hinges = "
                             "[\"pin\", \"roller\"] for how the pads meet the beam, hold for its actuator)")
    if control != "displacement":
        raise InputError(f"{w}: a lever is displacement-controlled (control = 'displacement'), not {control!r}")
    at = d["at"]
    if not (isinstance(at, list) and len(at) == 2):
        raise InputError(f"{w}: at = {at!r} is invalid for a lever: the two pads' positions [p1, p2] in mm")
    p1, p2 = (number(f"{w}: at[{k}]", v, unit="mm") for k, v in enumerate(at))
    a = number(f"{w}: actuator", d["actuator"], unit="mm")
    if not (min(p1, p2) < a < max(p1, p2)):
        raise InputError(f"{w}: actuator = {a:g} mm must lie strictly between the pads at {p1:g} and {p2:g} mm "
                         "(a lever pushed outside its supports tips over)")
    width = positive(f"{w}: width", d["width"], "mm")
    if abs(p2 - p1) <= width:
        raise InputError(f"{w}: the pads at {p1:g} and {p2:g} mm overlap (width = {width:g} mm)")
    hinges = d.get("hinges", ["pin", "roller"])
    if not (isinstance(hinges, list) and len(hinges) == 2):
        raise InputError(f"{w}: hinges = {hinges!r} is invalid: two of 'pin'/'roller', one per pad")
    hinges = tuple(choice(f"{w}: hinges[{k}]", h, ["pin", "roller"]) for k, h in enumerate(hinges))
    hold = choice(f"{w}: hold", d.get("hold", "roller"), ["roller", "pin"])
    if hinges == ("roller", "roller") and hold == "roller":
        raise InputError(f"{w}: hinges = ['roller', 'roller'] with hold = 'roller' leaves the beam free to slide "
                         "across: make one pad a pin, or hold = 'pin' (the actuator holds the beam across)")
    return dict(along=choice(f"{w}: along", d["along"], list(AXES)), pads=(p1, p2), actuator=a, width=width,
                height=positive(f"{w}: height", d.get("height", 0.6 * width), "mm"),
                beam_height=positive(f"{w}: beam_height", d["beam_height"], "mm"),
                E=check_fe_modulus(positive(f"{w}: E", d.get("E", 200000.0), "MPa"), f"{w}: E"),
                nu=number(f"{w}: nu", d.get("nu", 0.3), lo=-1, hi=0.5, lo_open=True, hi_open=True), hinges=hinges,
                hold=hold)


def scene_from_dict(d: dict, source: str | None = None) -> Scene:
    """A :class:`Scene` from the parsed TOML (docs/scenes.md), every key checked."""
    where = source or "scene"
    check_keys(d, TOP_KEYS, f"{where} (top-level tables)")
    sc = d.get("scene", {})
    check_keys(sc, ("name", "seed"), f"{where} [scene]")
    name = str(sc.get("name", os.path.splitext(os.path.basename(source))[0] if source else "scene"))
    seed = seed_value(f"{where} [scene] seed", sc.get("seed", 1))
    if "body" not in d:
        raise InputError(f"{where}: missing [body] (the specimen: [[body.add]] box = {{ lo = […], hi = […] }})")
    body = _solid("[body]", d["body"])
    faces = []
    for nm, f in d.get("faces", {}).items():
        w = f"[faces.{nm}]"
        check_keys(f, ("axis", "value", "within"), w)
        if nm in BBOX_FACES or nm in ("interface", "surface"):
            raise InputError(f"{w}: the name {nm!r} is reserved (bounding-box faces x0 … z1, interface, surface)")
        for key in ("axis", "value"):
            if key not in f:
                raise InputError(f"{w}: missing key '{key}'")
        within = None
        if "within" in f:
            v = f["within"]
            if not (isinstance(v, list) and len(v) == 2):
                raise InputError(f"{w}.within = {v!r} is invalid: [[x0, y0, z0], [x1, y1, z1]]")
            within = (_vec(f"{w}.within[0]", v[0]), _vec(f"{w}.within[1]", v[1]))
        ax = choice(f"{w}.axis", f["axis"], list(AXES))
        lo, hi = body.bounds()
        a = axis_index(ax)
        faces.append(FaceSelector(nm, ax, number(f"{w}.value", f["value"], lo=float(lo[a]), hi=float(hi[a]),
                                                 unit=f"mm (the plane must cut the body: its extent along {ax})"),
                                  within))
    z = d.get("zone", {})
    check_keys(z, ("lattice", "add", "cut", "E", "nu", "density", "mesh_size", "interface_mesh_size", "skin",
                   "threshold", "margin", "max_fraction", "islands", "merge_gap", "guard", "guard_band",
                   "guard_fraction", "guard_floor", "max_grow"),
               "[zone]")
    lat = choice("[zone] lattice", z.get("lattice", "all"), ["all", "region", "auto"])
    if lat != "auto":
        bad = [k for k in ("threshold", "margin", "max_fraction", "islands", "merge_gap") if k in z]
        if bad:
            raise InputError(f"[zone]: {bad} apply to lattice = 'auto' only")
    if lat == "region" and not z.get("add"):
        raise InputError("[zone] lattice = 'region' needs the region: add = [{ box = { lo = […], hi = […] } }]")
    if lat == "auto" and ("add" in z or "cut" in z):
        raise InputError("[zone] lattice = 'auto' chooses the region itself: remove add/cut (or use 'region')")
    if lat == "all":
        extra = [k for k in z if k not in ("lattice",)]
        if extra:
            raise InputError(f"[zone]: {extra} apply to lattice = 'region' or 'auto' only (lattice = 'all': the "
                             "whole body is lattice)")
        zone = Zone()
    else:
        region = None
        auto = None
        if lat == "region":
            region = _solid("[zone]", {k: z[k] for k in ("add", "cut") if k in z})
        else:
            from .auto import AutoZoneOptions
            auto = AutoZoneOptions(
                threshold=number("[zone] threshold", z.get("threshold", 0.3), lo=0, hi=1, lo_open=True, hi_open=True),
                margin=positive("[zone] margin", z["margin"], "mm") if "margin" in z else None,
                max_fraction=number("[zone] max_fraction", z.get("max_fraction", 0.8), lo=0, hi=1, lo_open=True),
                islands=_bool("[zone] islands", z.get("islands", True)),
                merge_gap=non_negative("[zone] merge_gap", z["merge_gap"], "mm") if "merge_gap" in z else None)
        zone = Zone(region=region, auto=auto,
                    guard=choice("[zone] guard", z.get("guard", "stop"), ["stop", "grow", "off"]),
                    guard_band=positive("[zone] guard_band", z["guard_band"], "mm") if "guard_band" in z else None,
                    guard_fraction=number("[zone] guard_fraction", z.get("guard_fraction", 0.1), lo=0, hi=1,
                                          lo_open=True, hi_open=True),
                    guard_floor=guard_floor_of(z.get("guard_floor", "crack")),
                    max_grow=number("[zone] max_grow", z.get("max_grow", 3), lo=0, integer=True),
                    E=check_fe_modulus(positive("[zone] E", z["E"], "MPa"), "[zone] E") if "E" in z else None,
                    nu=number("[zone] nu", z.get("nu", 0.19), lo=-1, hi=0.5, lo_open=True, hi_open=True),
                    density=non_negative("[zone] density", z.get("density", 2.4e-9), "t/mm³"),
                    mesh_size=positive("[zone] mesh_size", z["mesh_size"], "mm") if "mesh_size" in z else None,
                    interface_mesh_size=(positive("[zone] interface_mesh_size", z["interface_mesh_size"], "mm")
                                         if "interface_mesh_size" in z else None),
                    skin=non_negative("[zone] skin", z.get("skin", 0.0), "mm"))
    mix = dict(d.get("mix", {}))
    check_keys(mix, MIX_KEYS, "[mix]")
    material = dict(d.get("material", {}))
    check_keys(material, MATERIAL_KEYS, "[material]")
    fx = d.get("fixture", [])
    if not isinstance(fx, list):
        raise InputError(f"{where}: fixtures are an array of tables: [[fixture]]")
    fixtures = tuple(_fixture(i, f, where) for i, f in enumerate(fx))
    gauges = []
    for i, g in enumerate(d.get("gauge", [])):
        w = f"[[gauge]] #{i + 1}"
        check_keys(g, ("name", "a", "b", "axis", "radius"), w)
        for key in ("name", "a", "b", "axis"):
            if key not in g:
                raise InputError(f"{w}: missing key '{key}'")
        gauges.append(Gauge(str(g["name"]), _vec(f"{w}.a", g["a"]), _vec(f"{w}.b", g["b"]),
                            choice(f"{w}.axis", g["axis"], list(AXES)),
                            positive(f"{w}.radius", g["radius"], "mm") if "radius" in g else None))
    c = d.get("control", {})
    check_keys(c, ("periods_to_peak", "peak_factor", "dt_factor", "damping_ratio", "t_end", "records", "lattice_mpi",
                   "max_steps"),
               "[control]")
    s = d.get("stop", {})
    check_keys(s, ("drop", "after", "max_displacement", "max_gauge"), "[stop]")
    mg = None
    if "max_gauge" in s:
        v = s["max_gauge"]
        if not (isinstance(v, list) and len(v) == 2 and isinstance(v[0], str)):
            raise InputError(f"[stop] max_gauge = {v!r} is invalid: [\"gauge name\", value in mm]")
        if v[0] not in [g.name for g in gauges]:
            raise InputError(f"[stop] max_gauge names {v[0]!r}, which is no [[gauge]] (gauges: "
                             f"{[g.name for g in gauges]})")
        mg = (v[0], positive("[stop] max_gauge[1]", v[1], "mm"))
    drop = s.get("drop", 0.3)
    stop = Stop(drop=None if drop is False else number("[stop] drop", drop, lo=0, hi=1, lo_open=True, hi_open=True),
                after=number("[stop] after", s.get("after", 1.5), lo=1),
                max_displacement=(positive("[stop] max_displacement", s["max_displacement"], "mm")
                                  if "max_displacement" in s else None),
                max_gauge=mg)
    control = Control(
        periods_to_peak=positive("[control] periods_to_peak", c.get("periods_to_peak", 5.0)),
        peak_factor=number("[control] peak_factor", c.get("peak_factor", 2.5), lo=1, hi=20),
        dt_factor=number("[control] dt_factor", c.get("dt_factor", 0.9), lo=0, hi=1, lo_open=True),
        damping_ratio=non_negative("[control] damping_ratio", c.get("damping_ratio", 0.05)),
        t_end=positive("[control] t_end", c["t_end"], "s") if "t_end" in c else None,
        records=number("[control] records", c.get("records", 400), lo=10, integer=True),
        stop=stop, lattice_mpi=choice("[control] lattice_mpi", c.get("lattice_mpi", "distributed"), LATTICE_MPI),
        max_steps=number("[control] max_steps", c["max_steps"], lo=1, integer=True) if "max_steps" in c else None)
    smoke = dict(d.get("smoke", {}))
    check_keys(smoke, ("mix", "periods_to_peak", "drop"), "[smoke]")
    if "periods_to_peak" in smoke:
        smoke["periods_to_peak"] = positive("[smoke] periods_to_peak", smoke["periods_to_peak"])
    if "drop" in smoke:
        smoke["drop"] = number("[smoke] drop", smoke["drop"], lo=0, hi=1, lo_open=True, hi_open=True)
    if "mix" in smoke:
        check_keys(smoke["mix"], MIX_KEYS, "[smoke.mix]")
    stages = []
    for k, st in enumerate(d.get("stage", [])):
        w = f"[[stage]] #{k + 1}"
        if not isinstance(st, dict):
            raise InputError(f"{w} must be a table")
        check_keys(st, ("driver", "value", "rate"), w)
        if "driver" not in st:
            raise InputError(f"{w}: missing key 'driver' (the fixture this stage moves or loads)")
        stages.append(Stage(str(st["driver"]),
                            number(f"{w} value", st["value"], lo=0, lo_open=True) if "value" in st else None,
                            positive(f"{w} rate", st["rate"]) if "rate" in st else None))
    return Scene(name=name, body=body, fixtures=fixtures, faces=tuple(faces), zone=zone, mix=mix, material=material,
                 gauges=tuple(gauges), control=control, seed=seed, smoke=smoke, source=source, stages=tuple(stages))


def load_scene(path) -> Scene:
    """Read and check a scene TOML file (docs/scenes.md)."""
    import tomllib
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise InputError(f"scene file {path!r} not found")
    try:
        with open(path, "rb") as f:
            d = tomllib.load(f)
    except tomllib.TOMLDecodeError as e:
        raise InputError(f"scene file {path!r} is not valid TOML: {e}") from None
    except UnicodeDecodeError as e:
        raise InputError(f"scene file {path!r} is not a text (UTF-8) TOML file: {e}") from None
    except OSError as e:
        raise InputError(f"scene file {path!r} cannot be read: {e.strerror or e}") from None
    return scene_from_dict(d, source=path)
