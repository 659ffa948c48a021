"""Every planar face of a lattice zone is tiled by boundary triangles of its own tag (no *pit*, no hole), so an FE
part can be tied to an interface face (issue 14; docs/speed_accuracy.md §8 "Found on the way"). Units: mm.

Two defects made automatic zones fail to couple (``InterfaceMismatchError``):

* the Delaunay of all nodes spans the gap between two lattice islands and sees the other island's nodes, so
  removing the gap's tetrahedra could expose interior nodes (boundary triangles through a particle 4.8 mm inside
  the face x = 59.26 mm of the four-point-shear beam's automatic zone, seed 1): such an island is now
  tessellated again from its own nodes (csl_fem.geometry.tessellation);
* a thin triangle of an interface face along its edge with an outer face (centroid closer to the outer face than
  the interface tolerance; seed 2, face x = 351.47 mm at z = 0, y 72.5–92.5 mm) was tagged "surface": it is
  now tagged "interface" (BodyShape.classify).
"""
import dataclasses
import os

import numpy as np
import pytest

from csl_fem.geometry.mesostructure import GenerationOptions, generate
from csl_fem.geometry.shapes import Box as BoxShape
from csl_fem.geometry.surface_check import boundary_pits, face_holes, point_triangle_distance
from csl_fem.scene import BodyShape, Box, Union, Zone, build, load_scene, mix_of

HERE = os.path.dirname(os.path.abspath(__file__))
#: the automatic zone of examples/paper/four_point_shear.toml (threshold 0.3, smoke mix d_0 = 8 mm; three
#: islands: support B's pad, the centre, the lever's pad 2), as benchmarks/results/zone_trade/ recorded it
FPS_AUTO_BOXES = (((-1.0, -1.0, -1.0), (42.86238408001779, 29.57517843343867, 101.0)),
                  ((59.2568735900082, -1.0, -1.0), (351.4652334138891, 101.0, 101.0)),
                  ((383.0, 80.0, -1.0), (421.0, 101.0, 101.0)))


def _fps_auto_scene():
    sc = load_scene(os.path.join(HERE, "..", "examples", "paper", "four_point_shear.toml")).for_smoke()
    region = Union(tuple(Box(lo, hi) for lo, hi in FPS_AUTO_BOXES))
    return dataclasses.replace(sc, zone=Zone(region=region, E=35000.0, skin=5.0))


def _interface_holes(meso, shape, n=4000):
    return face_holes(meso, shape, n, faces="interface")


@pytest.mark.parametrize("seed", [1, 2])
def test_four_point_shear_auto_zone_builds_and_couples(seed):
    """Seeds 1 and 2 of the four-point-shear beam's automatic zone failed to couple; now the FE part is tied to
    all six interface faces (two per island) (build() raises InterfaceMismatchError otherwise), no interface face has a hole,
    and the lattice fills the zone: Σ tetrahedron volumes = the zone's volume (a pit is missing volume)."""
    sc = _fps_auto_scene()
    b = build(sc, seed=seed, log=lambda *a: None)
    meso = b.meso
    assert b.fe_info["n_nodes"] > 0
    holes = _interface_holes(meso, b.shape)
    assert len(holes) == 6 and all(r["tag_holes"] == 0 and r["holes"] == 0 for r in holes), holes
    assert meso.tet_volume.sum() == pytest.approx(b.shape.volume, rel=1e-9)
    if seed == 1:
        # the pit: particle 4.8 mm inside the face x = 59.26 mm, no longer a vertex of the lattice's surface
        assert meso.meta["n_parts_retessellated"] == 1
        p = int(np.argmin(np.linalg.norm(meso.x - [64.02, 26.36, 33.37], axis=1)))
        assert meso.radius[p] == 4.0 and p not in set(meso.boundary_tris.ravel().tolist())
        assert len(boundary_pits(meso)) == 0
    else:
        # the sliver along the edge z = 0 of the face x = 351.47 mm is interface, so that edge is covered
        assert meso.meta["n_parts_retessellated"] == 0
        T = meso.x[meso.boundary_tris]
        on = np.all(np.abs(T[:, :, 0] - FPS_AUTO_BOXES[1][1][0]) < 1e-9, axis=1)
        k = meso.face_names.index("interface")
        assert np.all(meso.boundary_tag[on] == k)
        edge = np.array([[FPS_AUTO_BOXES[1][1][0], y, 0.0] for y in np.linspace(73.0, 80.0, 8)])
        Ti = T[meso.boundary_tag == k]
        d = np.array([point_triangle_distance(np.repeat(e[None], len(Ti), 0), Ti[:, 0], Ti[:, 1], Ti[:, 2]).min()
                      for e in edge])
        assert np.all(d < 1e-9), d


# gap between the islands: 16 mm (1.6 d_a, as in the four-point-shear zone). Before the fix, seeds 1, 2, 3 of
# this zone had holes in the faces next to the gap (408, 205, 197 of 3000 samples of the face's tag; missing
# volume 8.8e-4, 5.4e-4, 5.7e-4 of the lattice's), seed 4 none.
@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_planar_faces_of_island_lattices_have_no_hole(seed):
    """Property: a beam latticed in two box islands separated by a 16 mm gap: every planar face (the four
    outer faces of each island, its end face and the interface face by the gap) is tiled by triangles of its own
    tag at 3000 sample points, no boundary triangle goes through a particle, and the lattice's volume is the
    zone's to round-off."""
    body = Box((0, 0, 0), (200, 50, 40))
    zone = Union((Box((-1, -1, -1), (80, 51, 41)), Box((96, -1, -1), (201, 51, 41))))
    shape = BodyShape(body, (), zone)
    meso = generate(shape, mix_of({"d_0": 8.0}), GenerationOptions(seed=seed))
    rep = face_holes(meso, shape, 3000)
    assert len(rep) == 12                                      # 2 islands × 6 planar faces
    assert sum(r["face"] == "interface" for r in rep) == 2
    assert all(r["holes"] == 0 and r["tag_holes"] == 0 for r in rep), [r for r in rep if r["tag_holes"]]
    assert len(boundary_pits(meso)) == 0
    assert meso.tet_volume.sum() == pytest.approx(shape.volume, rel=1e-9)
    assert abs(meso.cell_volume.sum() - shape.volume) < 1e-6 * shape.volume


def test_connected_specimen_is_never_tessellated_again():
    """One part (a box, or a box zone of a body): the Delaunay of all nodes is kept as it is (bit for bit the
    lattice before the fix, checked on 29 specimens: docs/speed_accuracy.md §8); its faces have no hole."""
    m = generate(BoxShape((60.0, 40.0, 40.0)), mix_of({"d_0": 8.0}), GenerationOptions(seed=3))
    assert m.meta["n_parts_retessellated"] == 0
    rep = face_holes(m, BoxShape((60.0, 40.0, 40.0)), 2000)
    assert len(rep) == 6 and all(r["tag_holes"] == 0 for r in rep)


def test_interface_sliver_along_an_outer_edge_is_interface():
    """A thin triangle of the interface plane x = 50 along the body's edge z = 0 (its centroid 0.33 mm from the
    face z = 0, closer than the interface tolerance) is interface; a triangle of the face z = 0 next to the
    interface stays z0."""
    shape = BodyShape(Box((0, 0, 0), (100, 40, 40)), (), Box((-1, -1, -1), (50, 41, 41)))
    sliver = [[50.0, 10.0, 0.0], [50.0, 30.0, 0.0], [50.0, 20.0, 1.0]]
    bottom = [[49.0, 10.0, 0.0], [50.0, 30.0, 0.0], [49.5, 20.0, 0.0]]
    inner = [[50.0, 10.0, 10.0], [50.0, 30.0, 10.0], [50.0, 20.0, 20.0]]
    tags = shape.classify(np.array([sliver, bottom, inner]))
    assert [shape.face_names[t] for t in tags] == ["interface", "z0", "interface"]


def test_face_holes_finds_a_missing_triangle():
    """The diagnostic itself: drop one triangle of a box face and the samples over it are holes."""
    shape = BoxShape((40.0, 40.0, 40.0))
    m = generate(shape, mix_of({"d_0": 8.0}), GenerationOptions(seed=1))
    T = m.x[m.boundary_tris]
    on = np.flatnonzero(np.all(np.abs(T[:, :, 0]) < 1e-12, axis=1))
    drop = on[np.argmax(np.linalg.norm(np.cross(T[on, 1] - T[on, 0], T[on, 2] - T[on, 0]), axis=1))]
    keep = np.ones(len(T), bool)
    keep[drop] = False
    cut = dataclasses.replace(m, boundary_tris=m.boundary_tris[keep], boundary_tag=m.boundary_tag[keep])
    rep = {r["face"]: r for r in face_holes(cut, shape, 4000)}
    assert rep["x0"]["holes"] > 0 and rep["x0"]["tag_holes"] == rep["x0"]["holes"]
    assert all(r["holes"] == 0 for f, r in rep.items() if f != "x0")
    with pytest.raises(ValueError, match="n_samples"):
        face_holes(m, shape, 0)
