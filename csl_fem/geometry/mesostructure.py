"""The meso-structure: nodes, lattice, tessellation and cells of one specimen, as a frozen dataclass of arrays.

Units: N, mm, s, tonne (lengths mm, areas mm², volumes mm³; cell inertia per unit density in mm⁵).

:func:`generate` runs the whole Section 2 pipeline: mix → counts (sieve.py) → particle placement and
surface nodes (placement.py) → Delaunay lattice and dual tessellation (tessellation.py).
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields
import json
import math
import time

import numpy as np

from .placement import place_particles, place_surface_nodes
from .shapes import Shape
from .sieve import MixDesign
from .ordering import spatial_order
from .tessellation import tessellate

FORMAT_VERSION = 1


@dataclass(frozen=True)
class GenerationOptions:
    """Options of the meso-structure generator (mm).

    seed : the random seed (numpy SeedSequence); same seed → byte-identical arrays.
    gap : particles keep centre distances ≥ (R_i + R_j)(1 + gap) and boundary distances ≥ R(1 + gap).
    xi : surface nodes have non-overlapping influence zones of radius ξ d_a (paper: ξ = 0.5).
    max_tries_factor : placement gives up after max_tries_factor × N_i + 10 000 tries for size class i.
    degenerate_tol : tetrahedra with |V| < degenerate_tol · ℓ̄³ are removed (and counted).
    min_remaining : fraction of a face/tetrahedron that must remain after subtracting the sectors for g/G
        to be computed; below it the plain centroid is used (counted).
    """
    seed: int = 1
    gap: float = 0.1
    xi: float = 0.5
    max_tries_factor: int = 200
    degenerate_tol: float = 1e-8
    min_remaining: float = 0.1

    def __post_init__(self):
        if not (isinstance(self.seed, (int, np.integer)) and self.seed >= 0):
            raise ValueError(f"seed = {self.seed!r} is invalid: it must be an integer ≥ 0")
        if not (0.0 <= self.gap < 1.0):
            raise ValueError(f"gap = {self.gap!r} is invalid: it must be in [0, 1)")
        if not (0.0 < self.xi <= 2.0):
            raise ValueError(f"xi = {self.xi!r} is invalid: it must be in (0, 2] (the paper uses 0.5)")
        if not (self.max_tries_factor >= 1):
            raise ValueError(f"max_tries_factor = {self.max_tries_factor!r} is invalid: it must be ≥ 1")
        if not (0.0 <= self.min_remaining < 1.0):
            raise ValueError(f"min_remaining = {self.min_remaining!r} is invalid: it must be in [0, 1)")


@dataclass(frozen=True, eq=False)
class Mesostructure:
    """One specimen's meso-structure (mm). Node order: particles, then surface nodes, each group along a
    Morton curve of the positions (memory locality, :mod:`csl_fem.geometry.ordering`); tetrahedra along the
    Morton curve of their centroids; struts sorted by (i, j).

    Nodes: ``x`` (n,3), ``radius`` (n,) (0 for surface nodes), ``node_tag`` (n,) face tag of surface nodes
    laid on a face (−1: particle, corner or edge node), ``surface_zone`` (n,) influence-zone radius of
    surface nodes (ξ d_a, finer on thin notches; 0 for particles).
    Tetrahedra: ``tets`` (nt,4) positively oriented, ``tet_volume``, ``tet_part_volume`` (nt,4) (volume of
    each vertex's part), ``face_points`` g (nt,4,3) (face opposite vertex f), ``tet_points`` G (nt,3),
    ``facet_areas`` (nt,6,2) signed projected areas of the two contact triangles of each local edge,
    ``tet_strut`` (nt,6) strut index of each local edge (EDGES order in tessellation.py).
    Struts: ``struts`` (ns,2) node pairs i < j, ``length`` ℓ, ``normal`` n, ``l_dir`` l, ``m_dir`` m,
    ``l_a`` = R_i + R_j, ``l_m`` = ℓ − ℓ_a, ``mid_point`` M_ij, ``contact_point`` C, ``area`` A_p (projected),
    ``area_raw`` (unprojected), ``strut_tet_ptr``/``strut_tet_idx`` (CSR strut → tetrahedra).
    Nodes ↔ struts: ``node_strut_ptr``/``node_strut_idx``/``node_strut_side`` (CSR node → struts; side 0
    if the node is struts[s, 0]). Cells: ``cell_volume`` (n,), ``cell_inertia`` (n,3,3) rotational
    inertia tensor about the node per unit density (multiply by ρ).
    Boundary: ``boundary_tris`` (nb,3) outward-oriented lattice surface triangles, ``boundary_tag`` (nb,)
    index into ``face_names`` (−1 if unclassified).
    """
    x: np.ndarray
    radius: np.ndarray
    node_tag: np.ndarray
    surface_zone: np.ndarray
    n_particles: int
    tets: np.ndarray
    tet_volume: np.ndarray
    tet_part_volume: np.ndarray
    face_points: np.ndarray
    tet_points: np.ndarray
    facet_areas: np.ndarray
    tet_strut: np.ndarray
    struts: np.ndarray
    length: np.ndarray
    normal: np.ndarray
    l_dir: np.ndarray
    m_dir: np.ndarray
    l_a: np.ndarray
    l_m: np.ndarray
    mid_point: np.ndarray
    contact_point: np.ndarray
    area: np.ndarray
    area_raw: np.ndarray
    strut_tet_ptr: np.ndarray
    strut_tet_idx: np.ndarray
    node_strut_ptr: np.ndarray
    node_strut_idx: np.ndarray
    node_strut_side: np.ndarray
    cell_volume: np.ndarray
    cell_inertia: np.ndarray
    boundary_tris: np.ndarray
    boundary_tag: np.ndarray
    face_names: tuple
    specimen_volume: float
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, np.ndarray):
                v.setflags(write=False)

    # ---- sizes ------------------------------------------------------------------------------
    @property
    def n_nodes(self) -> int:
        return len(self.x)

    @property
    def n_surface_nodes(self) -> int:
        return self.n_nodes - self.n_particles

    @property
    def n_struts(self) -> int:
        return len(self.struts)

    @property
    def n_tets(self) -> int:
        return len(self.tets)

    @property
    def is_surface(self) -> np.ndarray:
        return np.arange(self.n_nodes) >= self.n_particles

    def nodes_on(self, face: str) -> np.ndarray:
        """Indices of lattice nodes on the named face (vertices of its boundary triangles)."""
        if face not in self.face_names:
            raise ValueError(f"face '{face}' is unknown: valid faces are {list(self.face_names)}")
        k = self.face_names.index(face)
        return np.unique(self.boundary_tris[self.boundary_tag == k])

    # ---- derived measures -------------------------------------------------------------------
    def min_gap(self) -> float:
        """Smallest surface-to-surface distance between two particles (mm)."""
        from scipy.spatial import cKDTree
        xp = self.x[:self.n_particles]
        rp = self.radius[:self.n_particles]
        if len(xp) < 2:
            return math.inf
        k = min(16, len(xp))
        d, j = cKDTree(xp).query(xp, k=k)
        gaps = d[:, 1:] - rp[:, None] - rp[j[:, 1:]]
        return float(gaps.min())

    def aggregate_volume_fraction(self) -> np.ndarray:
        """Realised aggregate volume fraction per distinct diameter (ascending diameters)."""
        r = self.radius[:self.n_particles]
        d = np.unique(2 * r)
        return np.array([np.sum(4 / 3 * math.pi * (dd / 2) ** 3 * (np.isclose(2 * r, dd))) for dd in d]) \
            / self.specimen_volume

    def summary(self) -> dict:
        out = {
            "n_particles": int(self.n_particles),
            "n_surface_nodes": int(self.n_surface_nodes),
            "n_nodes": int(self.n_nodes),
            "n_struts": int(self.n_struts),
            "n_tets": int(self.n_tets),
            "specimen_volume_mm3": float(self.specimen_volume),
            "cell_volume_sum_mm3": float(self.cell_volume.sum()),
            "min_gap_mm": self.min_gap(),
            "min_area_mm2": float(self.area.min()) if self.n_struts else 0.0,
            "mean_strut_length_mm": float(self.length.mean()) if self.n_struts else 0.0,
            "face_names": list(self.face_names),
        }
        out.update(self.meta)
        return out

    # ---- save / load ------------------------------------------------------------------------
    def save(self, path) -> None:
        """Write all arrays and metadata to one ``.npz`` file, atomically (the old file or the new one, never a mix)."""
        arrays = {f.name: getattr(self, f.name) for f in fields(self) if isinstance(getattr(self, f.name), np.ndarray)}
        header = {"format_version": FORMAT_VERSION, "n_particles": int(self.n_particles),
                  "face_names": list(self.face_names), "specimen_volume": float(self.specimen_volume),
                  "meta": self.meta}
        # atomically (temporary name + fsync + rename, csl_fem.io.atomic): a kill never leaves a partial file
        from ..io.atomic import savez
        savez(path, _header=np.frombuffer(json.dumps(header).encode(), dtype=np.uint8), **arrays)

    @classmethod
    def load(cls, path) -> "Mesostructure":
        import zipfile
        try:
            with np.load(path, allow_pickle=False) as z:
                header = json.loads(bytes(z["_header"]).decode())
                arrays = {k: z[k] for k in z.files if k != "_header"}
        except FileNotFoundError:
            raise
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as e:
            raise ValueError(f"{path} is not a complete meso-structure file (truncated or corrupt: "
                             f"{type(e).__name__}: {e}); generate it again") from None
        if header.get("format_version") != FORMAT_VERSION:
            raise ValueError(f"{path}: format version {header.get('format_version')} is not supported "
                             f"(expected {FORMAT_VERSION})")
        return cls(n_particles=header["n_particles"], face_names=tuple(header["face_names"]),
                   specimen_volume=header["specimen_volume"], meta=header["meta"], **arrays)


def generate(shape: Shape, mix: MixDesign | None = None, options: GenerationOptions | None = None,
             progress=None) -> Mesostructure:
    """Build a meso-structure of ``shape`` from the mix (paper Section 2). Units: mm, tonne.

    Raises ValueError on bad input and :class:`~csl_fem.geometry.placement.PlacementError` when the
    aggregates cannot be placed.
    """
    mix = mix or MixDesign()
    options = options or GenerationOptions()
    if not isinstance(shape, Shape):
        raise TypeError(f"shape must be a csl_fem.geometry.shapes.Shape, got {type(shape).__name__}")
    shape.validate_for(mix.da)
    t0 = time.perf_counter()
    ss = np.random.SeedSequence(int(options.seed))
    rng_p, rng_s = (np.random.Generator(np.random.PCG64(s)) for s in ss.spawn(2))
    V = shape.volume
    counts = mix.counts(V)
    sizes = np.array(mix.sizes)
    Xp, Rp = place_particles(shape, sizes, counts, rng_p, gap=options.gap,
                             max_tries_factor=options.max_tries_factor)
    t1 = time.perf_counter()
    Xs, tags, zones = place_surface_nodes(shape, 2 * options.xi * mix.da, rng_s)
    t2 = time.perf_counter()
    # number each node group along a Morton curve over the specimen's box (locality of the step's gathers)
    lo, hi = shape.bounds()
    op = spatial_order(Xp, lo, hi)
    Xp, Rp = Xp[op], Rp[op]
    os_ = spatial_order(Xs, lo, hi)
    Xs, tags, zones = Xs[os_], np.asarray(tags)[os_], np.asarray(zones)[os_]
    X = np.concatenate([Xp, Xs])
    R = np.concatenate([Rp, np.zeros(len(Xs))])
    node_tag = np.concatenate([np.full(len(Xp), -1, dtype=np.int64), tags])
    zone = np.concatenate([np.zeros(len(Xp)), zones])
    arrays, tcounts = tessellate(X, R, shape, degenerate_tol=options.degenerate_tol,
                                 min_remaining=options.min_remaining)
    t3 = time.perf_counter()
    placed = np.array([np.sum(np.isclose(2 * Rp, d)) for d in sizes])
    vf_real = placed * math.pi * sizes ** 3 / 6 / V
    meta = {
        "seed": int(options.seed),
        "shape": shape.params(),
        "gap": options.gap,
        "xi": options.xi,
        "surface_spacing_mm": 2 * options.xi * mix.da,
        "mix": mix.report(V, placed),
        "aggregate_volume_fraction_target": float(mix.volume_fraction_target_total),
        "aggregate_volume_fraction_realised": float(vf_real.sum()),
        "timing_s": {"placement": t1 - t0, "surface_nodes": t2 - t1, "tessellation": t3 - t2},
        **tcounts,
    }
    return Mesostructure(x=X, radius=R, node_tag=node_tag, surface_zone=zone, n_particles=len(Xp), face_names=tuple(shape.face_names),
                         specimen_volume=float(V), meta=meta, **arrays)
