"""Geometry pipeline (paper Section 2): sieve, placement, surface nodes, Delaunay lattice, tessellation.

Units: mm, tonne.
"""
import json
import math

import meshio
import numpy as np
import pytest

from csl_fem.cli import main as cli_main
from csl_fem.geometry.mesostructure import GenerationOptions, Mesostructure, generate
from csl_fem.geometry.placement import PlacementError
from csl_fem.geometry.shapes import (Box, Cylinder, Notch, NotchedCylinder, NotchedPrism, SubRegion,
                                     four_point_shear_beam, make_shape, nooru_mohamed_plate)
from csl_fem.geometry.sieve import KG_M3, MixDesign
from csl_fem.geometry.tessellation import tessellate
from csl_fem.io.paraview import write_mesostructure


@pytest.fixture(scope="module")
def cube():
    return generate(Box((100.0, 100.0, 100.0)), options=GenerationOptions(seed=1))


@pytest.fixture(scope="module")
def plate():
    return generate(nooru_mohamed_plate(), options=GenerationOptions(seed=3))


@pytest.fixture(scope="module")
def beam():
    return generate(four_point_shear_beam(D=50.0, thickness=50.0), options=GenerationOptions(seed=2))


# ---------------------------------------------------------------------------------------------
# sieve curve and mix
# ---------------------------------------------------------------------------------------------
def test_fuller_fractions_formula_and_coarse_fraction():
    mix = MixDesign(fractions=None)
    psi = mix.fuller_fractions()
    F = np.sqrt(np.array([4.75, 6.35, 10.0]) / 10.0)
    assert psi == pytest.approx([(F[1] - F[0]) / 2, (F[2] - F[0]) / 2, (F[2] - F[1]) / 2])
    # the spec's numbers: 5.4 % / 15.5 % / 10.2 %, summing to F(d_a) - F(d_0) = 31 %
    assert psi == pytest.approx([0.054, 0.155, 0.102], abs=1e-3)
    assert psi.sum() == pytest.approx(1 - math.sqrt(0.475))
    assert MixDesign().fraction_source == "given" and mix.fraction_source == "fuller"


def test_aggregate_density_from_volume_balance():
    mix = MixDesign()
    c, w, a = 460 * KG_M3, 0.46 * 460 * KG_M3, 3.65 * 460 * KG_M3
    rest = 1 - c / (3150 * KG_M3) - w / (1000 * KG_M3) - 0.02
    assert mix.rho_a == pytest.approx(a / rest)
    assert 2600 * KG_M3 < mix.rho_a < 2750 * KG_M3


def test_counts_follow_paper_formula():
    mix = MixDesign()
    V = 1e6
    v = math.pi * np.array(mix.sizes) ** 3 / 6
    expect = np.array(mix.fractions) * mix.aggregate_content * V / (mix.rho_a * v)
    assert np.all(np.abs(mix.counts(V) - expect) <= 0.5)


def test_realised_fraction_per_size_within_2_percent(cube):
    rep = cube.meta["mix"]
    t = np.array(rep["volume_fraction_target"])
    r = np.array(rep["volume_fraction_realised"])
    assert np.all(np.abs(r - t) / t < 0.02), (t, r)
    # realised fractions recomputed from the particles themselves
    R = cube.radius[:cube.n_particles]
    for d, tt in zip(rep["sizes_mm"], t):
        vf = np.sum(np.isclose(2 * R, d)) * math.pi * d ** 3 / 6 / 1e6
        assert abs(vf - tt) / tt < 0.02


# ---------------------------------------------------------------------------------------------
# placement and surface nodes
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["cube", "plate", "beam"])
def test_no_overlap_and_inside(name, request):
    m = request.getfixturevalue(name)
    shape = {"cube": Box((100.0, 100.0, 100.0)), "plate": nooru_mohamed_plate(),
             "beam": four_point_shear_beam(D=50.0, thickness=50.0)}[name]
    xp, rp = m.x[:m.n_particles], m.radius[:m.n_particles]
    from scipy.spatial import cKDTree
    pairs = cKDTree(xp).query_pairs(2 * rp.max() * 1.1 + 1e-9, output_type="ndarray")
    dist = np.linalg.norm(xp[pairs[:, 0]] - xp[pairs[:, 1]], axis=1)
    assert np.all(dist >= (rp[pairs[:, 0]] + rp[pairs[:, 1]]) * (1 + m.meta["gap"]) - 1e-9)
    assert m.min_gap() > 0
    assert np.all(shape.signed_distance(xp) >= rp * (1 + m.meta["gap"]) - 1e-9)
    # surface nodes lie on the boundary
    xs = m.x[m.n_particles:]
    assert np.all(np.abs(shape.signed_distance(xs)) < 1e-9)


@pytest.mark.parametrize("name", ["cube", "plate", "beam"])
def test_surface_nodes_respect_influence_zones(name, request):
    m = request.getfixturevalue(name)
    xs = m.x[m.n_particles:]
    zs = m.surface_zone[m.n_particles:]
    from scipy.spatial import cKDTree
    pairs = cKDTree(xs).query_pairs(2 * zs.max(), output_type="ndarray")
    d = np.linalg.norm(xs[pairs[:, 0]] - xs[pairs[:, 1]], axis=1)
    lim = zs[pairs[:, 0]] + zs[pairs[:, 1]]
    # only corners (geometry-defining, kept unconditionally) may be closer: both ends must be corners
    ncorner = len(np.unique(np.round(_corners(name), 9), axis=0))
    bad = d < lim - 1e-9
    assert np.all(pairs[bad] < ncorner), "non-corner surface nodes violate their ξ d_a zones"
    # ordinary faces use ξ d_a = 5 mm
    assert zs.max() == pytest.approx(0.5 * 10.0)


def _corners(name):
    shape = {"cube": Box((100.0, 100.0, 100.0)), "plate": nooru_mohamed_plate(),
             "beam": four_point_shear_beam(D=50.0, thickness=50.0)}[name]
    return shape.features(10.0)[0].points


def test_placement_that_cannot_fit_stops_with_error():
    mix = MixDesign(sizes=(4.75,), fractions=(0.7,), aggregate_density=2700 * KG_M3)
    assert mix.volume_fraction_target_total > 0.4  # beyond random sequential packing of equal spheres
    with pytest.raises(PlacementError, match="could place only .* volume fraction reached"):
        generate(Box((30.0, 30.0, 30.0)), mix, GenerationOptions(seed=1, max_tries_factor=20))


# ---------------------------------------------------------------------------------------------
# lattice and tessellation
# ---------------------------------------------------------------------------------------------
def test_cell_volumes_sum_to_box_volume(cube):
    assert cube.cell_volume.sum() == pytest.approx(1e6, rel=1e-9)
    assert cube.tet_volume.sum() == pytest.approx(1e6, rel=1e-9)
    assert np.all(cube.cell_volume > 0)
    assert cube.meta["n_unused_nodes"] == 0


@pytest.mark.parametrize("name", ["cube", "plate", "beam"])
def test_tet_parts_sum_exactly(name, request):
    m = request.getfixturevalue(name)
    err = np.abs(m.tet_part_volume.sum(axis=1) - m.tet_volume) / m.tet_volume
    assert err.max() < 1e-11


@pytest.mark.parametrize("name", ["plate", "beam"])
def test_notched_volume_within_half_percent(name, request):
    m = request.getfixturevalue(name)
    assert abs(m.cell_volume.sum() - m.specimen_volume) / m.specimen_volume < 0.005
    assert m.meta["n_void_removed"] > 0


@pytest.mark.parametrize("name", ["plate", "beam"])
def test_no_strut_crosses_a_notch(name, request):
    m = request.getfixturevalue(name)
    shape = {"plate": nooru_mohamed_plate(), "beam": four_point_shear_beam(D=50.0, thickness=50.0)}[name]
    a, b = m.x[m.struts[:, 0]], m.x[m.struts[:, 1]]
    for t in np.linspace(0.02, 0.98, 25):
        p = a + t * (b - a)
        assert np.all(shape.signed_distance(p) > -1e-9), f"a strut passes through a notch at t = {t}"


def test_struts_across_notch_would_be_detected():
    # the check above can fail: a segment from one notch face to the other crosses the void
    shape = nooru_mohamed_plate()
    p = np.array([[10.0, 100.0, 25.0]])  # middle of the left notch
    assert shape.signed_distance(p)[0] < 0


@pytest.mark.parametrize("name", ["cube", "plate", "beam"])
def test_contact_areas_projection_and_contact_point(name, request):
    m = request.getfixturevalue(name)
    assert np.all(m.area > 0)
    assert np.all(m.area <= m.area_raw * (1 + 1e-12))
    off = np.einsum("ij,ij->i", m.contact_point - m.mid_point, m.normal)
    assert np.abs(off).max() < 1e-9
    # frame orthonormal
    for u, v in ((m.normal, m.l_dir), (m.normal, m.m_dir), (m.l_dir, m.m_dir)):
        assert np.abs(np.einsum("ij,ij->i", u, v)).max() < 1e-12
    assert np.allclose(np.linalg.norm(m.l_dir, axis=1), 1)
    # strut geometry
    assert np.allclose(m.l_a, m.radius[m.struts[:, 0]] + m.radius[m.struts[:, 1]])
    assert np.all(m.l_m > 0)
    # M lies on the strut at R_i + ℓ_m/2 from node i
    xi = m.x[m.struts[:, 0]]
    assert np.allclose(np.linalg.norm(m.mid_point - xi, axis=1), m.radius[m.struts[:, 0]] + m.l_m / 2)


def test_total_contact_area_is_plausible(cube):
    # Σ A_p ℓ /3 over struts approximates the volume (each strut's "double cone" has volume A_p ℓ/3);
    # exactness is not expected, but gross errors in the facets would show.
    ratio = np.sum(cube.area * cube.length / 3) / 1e6
    assert 0.8 < ratio < 1.2, ratio


def test_adjacency_indices_consistent(cube):
    m = cube
    # strut -> tets: every listed tet has the strut among its six
    for s in range(0, m.n_struts, 97):
        ts = m.strut_tet_idx[m.strut_tet_ptr[s]:m.strut_tet_ptr[s + 1]]
        assert len(ts) > 0 and np.all(np.any(m.tet_strut[ts] == s, axis=1))
    # node -> struts with side
    for i in range(0, m.n_nodes, 37):
        ss = m.node_strut_idx[m.node_strut_ptr[i]:m.node_strut_ptr[i + 1]]
        sd = m.node_strut_side[m.node_strut_ptr[i]:m.node_strut_ptr[i + 1]]
        assert np.all(m.struts[ss, sd] == i)
    assert m.node_strut_ptr[-1] == 2 * m.n_struts
    # boundary triangles of a box are all tagged and cover its area
    assert np.all(m.boundary_tag >= 0)
    P = m.x[m.boundary_tris]
    area = 0.5 * np.linalg.norm(np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]), axis=1)
    assert area.sum() == pytest.approx(6e4, rel=1e-9)
    for k, nm in enumerate(m.face_names):
        assert area[m.boundary_tag == k].sum() == pytest.approx(1e4, rel=1e-9)
    # outward orientation
    nrm = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])
    c = P.mean(axis=1) - 50.0
    assert np.all(np.einsum("ij,ij->i", nrm, c) > 0)


def test_cell_inertia_tensor_positive_and_symmetric(cube):
    J = cube.cell_inertia
    assert np.allclose(J, np.transpose(J, (0, 2, 1)))
    assert np.all(np.linalg.eigvalsh(J)[:, 0] > 0)
    # order of magnitude: (2/5) V r² of the equal-volume sphere, within a factor 5 for interior particles
    V = cube.cell_volume[:cube.n_particles]
    r = (3 * V / (4 * math.pi)) ** (1 / 3)
    Jm = np.trace(J[:cube.n_particles], axis1=1, axis2=2) / 3
    ratio = Jm / (0.4 * V * r ** 2)
    assert 0.8 < np.median(ratio) < 3.0


def test_hand_checked_regular_tetrahedron_of_equal_spheres():
    a, R = 10.0, 3.0
    X = np.array([[0, 0, 0], [a, 0, 0], [a / 2, a * math.sqrt(3) / 2, 0],
                  [a / 2, a * math.sqrt(3) / 6, a * math.sqrt(2 / 3)]])
    arr, cnt = tessellate(X, np.full(4, R), Box((a, a, a)))
    V = a ** 3 / (6 * math.sqrt(2))
    assert arr["tet_volume"][0] == pytest.approx(V)
    assert np.allclose(arr["tet_part_volume"][0], V / 4)
    assert np.allclose(arr["cell_volume"], V / 4)
    # by hand: triangle (M, g, G) is right-angled at g with legs a/(2√3) and a/(2√6); two per strut
    assert np.allclose(arr["area"], a ** 2 / (12 * math.sqrt(2)))
    assert np.allclose(arr["area_raw"], a ** 2 / (12 * math.sqrt(2)))
    assert np.allclose(arr["tet_points"][0], X.mean(axis=0))
    # the contact point: centroid of the two triangles, in the bisector plane
    for s, (i, j) in enumerate(arr["struts"]):
        M = 0.5 * (X[i] + X[j])
        k, l = [v for v in range(4) if v not in (i, j)]
        g1, g2 = X[[i, j, k]].mean(0), X[[i, j, l]].mean(0)
        C = M + ((g1 - M) + (g2 - M)) / 6 + (X.mean(0) - M) / 3
        assert np.allclose(arr["contact_point"][s], C)


def test_hand_checked_sectors_in_a_corner_tetrahedron():
    # one sphere of radius R at the right-angle corner, zero-radius nodes elsewhere
    a, R = 12.0, 3.0
    X = np.array([[0, 0, 0], [a, 0, 0], [0, a, 0], [0, 0, a]], float)
    arr, cnt = tessellate(X, np.array([R, 0, 0, 0]), Box((a, a, a)))
    tet = arr["tets"][0]
    # face z = 0 (nodes 0,1,2): quarter disc of area πR²/4 with centroid (4R/3π, 4R/3π)
    A = a * a / 2
    As = math.pi * R ** 2 / 4
    cq = 4 * R / (3 * math.pi)
    g_expect = (A * np.array([a / 3, a / 3, 0]) - As * np.array([cq, cq, 0])) / (A - As)
    f = int(np.where(tet == 3)[0][0])  # face opposite node 3
    assert np.allclose(arr["face_points"][0, f], g_expect)
    # tetrahedron: an octant of the ball, volume πR³/6, centroid (3R/8, 3R/8, 3R/8)
    V = a ** 3 / 6
    Vs = math.pi * R ** 3 / 6
    G_expect = (V * np.full(3, a / 4) - Vs * np.full(3, 3 * R / 8)) / (V - Vs)
    assert np.allclose(arr["tet_points"][0], G_expect)
    assert arr["tet_part_volume"][0].sum() == pytest.approx(V, rel=1e-13)
    # M of strut 0–1 sits in the middle of the matrix part: R + (a − R)/2 from node 0
    s01 = int(np.where((arr["struts"][:, 0] == 0) & (arr["struts"][:, 1] == 1))[0][0])
    assert np.allclose(arr["mid_point"][s01], [R + (a - R) / 2, 0, 0])


# ---------------------------------------------------------------------------------------------
# reproducibility, save/load, output
# ---------------------------------------------------------------------------------------------
def test_same_seed_identical_different_seed_different():
    shp = Box((40.0, 40.0, 40.0))
    m1 = generate(shp, options=GenerationOptions(seed=7))
    m2 = generate(shp, options=GenerationOptions(seed=7))
    m3 = generate(shp, options=GenerationOptions(seed=8))
    for k in ("x", "radius", "tets", "struts", "area", "contact_point", "cell_volume", "cell_inertia"):
        assert getattr(m1, k).tobytes() == getattr(m2, k).tobytes(), k
    assert m1.x.shape != m3.x.shape or not np.array_equal(m1.x, m3.x)


def test_save_load_roundtrip(tmp_path, cube):
    p = tmp_path / "m.npz"
    cube.save(p)
    m = Mesostructure.load(p)
    assert m.n_particles == cube.n_particles and m.face_names == cube.face_names
    for k in ("x", "struts", "area", "cell_inertia", "boundary_tris"):
        assert np.array_equal(getattr(m, k), getattr(cube, k))
    with pytest.raises(ValueError):
        m.x[0, 0] = 1.0  # frozen arrays


def test_paraview_files_load_with_meshio(tmp_path, plate):
    paths = write_mesostructure(plate, tmp_path)
    p = meshio.read(paths["particles"])
    assert len(p.points) == plate.n_nodes and np.allclose(p.point_data["radius"], plate.radius)
    f = meshio.read(paths["facets"])
    area = f.cell_data["area_projected"][0]
    assert len(area) == 12 * plate.n_tets
    s = meshio.read(paths["struts"])
    assert s.cells[0].data.shape == (plate.n_struts, 2)
    b = meshio.read(paths["surface"])
    assert set(np.unique(b.cell_data["face_tag"][0])) >= {0, 1, 2, 3, 4, 5, 6, 7}


def test_cli_generate_json(tmp_path):
    js = tmp_path / "summary.json"
    rc = cli_main(["generate", "--shape", "box", "--size", "60", "60", "60", "--seed", "1", "--out",
                   str(tmp_path / "o"), "--json", str(js)])
    assert rc == 0
    s = json.loads(js.read_text())
    for k in ("n_particles", "n_surface_nodes", "n_struts", "n_tets", "specimen_volume_mm3", "cell_volume_sum_mm3",
              "aggregate_volume_fraction_target", "aggregate_volume_fraction_realised", "min_gap_mm", "seed", "wall_s"):
        assert k in s
    assert s["cell_volume_sum_mm3"] == pytest.approx(216000.0, rel=1e-9)
    assert (tmp_path / "o" / "mesostructure.npz").exists()


def test_cylinders_and_subregion():
    m = generate(NotchedCylinder(), options=GenerationOptions(seed=1))
    # the lattice fills the polyhedral hull of the surface nodes: a few tenths of a percent below π R² H
    assert -0.01 < (m.cell_volume.sum() - m.specimen_volume) / m.specimen_volume < 0
    assert "notch" in m.face_names and len(m.nodes_on("notch")) > 0
    sub = SubRegion(Box((60.0, 40.0, 40.0)), interfaces=("x1",), offset=(100.0, 0.0, 0.0))
    ms = generate(sub, options=GenerationOptions(seed=1))
    assert "interface_x1" in ms.face_names
    nodes = ms.nodes_on("interface_x1")
    assert np.allclose(ms.x[nodes, 0], 160.0)
    assert ms.cell_volume.sum() == pytest.approx(96000.0, rel=1e-9)


# ---------------------------------------------------------------------------------------------
# bad input
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("kw, match", [
    (dict(sizes=(10.0, 4.75), fractions=None), "sizes"),
    (dict(sizes=(10.0, 10.0), fractions=None), "d_0 must be < d_a"),
    (dict(sizes=(-1.0, 10.0), fractions=None), "sizes"),
    (dict(cement_content=0.0), "cement_content"),
    (dict(aggregate_density=-2.7e-9), "aggregate_density"),
    (dict(cement_density=0.0), "cement_density"),
    (dict(fractions=(0.1, 0.1, 0.1)), "sum to"),
    (dict(fractions=(0.1, 0.21)), "one mass fraction per size"),
    (dict(aggregate_cement_ratio=12.0, aggregate_density=2700 * KG_M3),
     "beyond what random sequential placement can reach"),
    (dict(aggregate_cement_ratio=12.0), "derived aggregate density"),
])
def test_bad_mix_input(kw, match):
    with pytest.raises(ValueError, match=match):
        MixDesign(**kw)


def test_bad_shape_input():
    with pytest.raises(ValueError, match="smaller than the maximum aggregate size"):
        generate(Box((100.0, 8.0, 100.0)))
    with pytest.raises(ValueError, match="cuts the specimen in two"):
        NotchedPrism((100, 50, 50), [Notch("y0", 50.0, 50.0, 5.0)])
    with pytest.raises(ValueError, match="cut the specimen into 2 separate pieces"):
        NotchedPrism((100, 50, 50), [Notch("y0", 30.0, 50.0, 5.0), Notch("y1", 30.0, 50.0, 5.0)])
    with pytest.raises(ValueError, match="unknown shape 'sphere'"):
        make_shape("sphere")
    with pytest.raises(ValueError, match="size"):
        Box((100.0, -1.0, 100.0))
    with pytest.raises(ValueError, match="notch_depth"):
        NotchedCylinder(notch_depth=60.0)
    with pytest.raises(ValueError, match="interfaces"):
        SubRegion(Box(), interfaces=("left",))
    with pytest.raises(ValueError, match="gap"):
        GenerationOptions(gap=-0.1)


def test_cli_generate_from_toml(tmp_path):
    cfg = tmp_path / "spec.toml"
    cfg.write_text('[shape]\nname = "notched-cylinder"\ndiameter = 60.0\nheight = 80.0\nnotch_depth = 8.0\n'
                   'notch_width = 3.0\n\n[mix]\ncement_content = 460.0\nsizes = [4.75, 6.35, 10.0]\n'
                   'fractions = [0.05, 0.10, 0.16]\n\n[generation]\nseed = 4\n')
    js = tmp_path / "s.json"
    assert cli_main(["generate", "--config", str(cfg), "--out", str(tmp_path / "o"), "--json", str(js), "--no-vtu"]) == 0
    s = json.loads(js.read_text())
    assert s["seed"] == 4 and s["shape"]["shape"] == "notched_cylinder" and s["shape"]["notch_depth"] == 8.0
    assert cli_main(["generate", "--shape", "box", "--size", "100", "5", "100", "--out", str(tmp_path / "b")]) == 2


@pytest.mark.mpi
def test_same_geometry_on_every_mpi_rank(tmp_path):
    import shutil
    import subprocess
    import sys
    if shutil.which("mpirun") is None:
        pytest.skip("mpirun not available")
    code = ("import hashlib, sys; from mpi4py import MPI\n"
            "from csl_fem.geometry.mesostructure import generate, GenerationOptions\n"
            "from csl_fem.geometry.shapes import nooru_mohamed_plate\n"
            "m = generate(nooru_mohamed_plate(), options=GenerationOptions(seed=11))\n"
            "h = hashlib.sha256(m.x.tobytes() + m.struts.tobytes() + m.area.tobytes()).hexdigest()\n"
            "print(MPI.COMM_WORLD.rank, h, flush=True)\n")
    script = tmp_path / "g.py"
    script.write_text(code)
    import os
    cmd = ["mpirun", "--allow-run-as-root", "--oversubscribe", "-n", "2", sys.executable, str(script)]
    env = dict(os.environ, NUMBA_NUM_THREADS="1")
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    for attempt in range(3):  # retries: a start-up failure of mpirun on a loaded machine is not our result
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env, cwd=root)
        if out.returncode == 0:
            break
    if out.returncode != 0 and not (out.stdout.strip() or out.stderr.strip()):
        # seen a few times on the shared 2-core VM while other mpiruns were active: the launcher exits 1 before
        # any rank prints anything (no traceback, no signal report) — an environment failure, not a result
        pytest.skip("mpirun exited 1 three times without any output (launcher failure)")
    assert out.returncode == 0, f"mpirun failed: stdout={out.stdout!r} stderr={out.stderr!r}"
    # the ranks' lines "<rank> <sha256>" (a launcher or library notice on stdout is not a rank's result)
    import re
    lines = [ln.split() for ln in out.stdout.splitlines() if re.fullmatch(r"\d+ [0-9a-f]{64}", ln.strip())]
    assert sorted(int(a) for a, _ in lines) == [0, 1], f"stdout={out.stdout!r} stderr={out.stderr[-2000:]!r}"
    hashes = {h for _, h in lines}
    import hashlib
    m = generate(nooru_mohamed_plate(), options=GenerationOptions(seed=11))
    serial = hashlib.sha256(m.x.tobytes() + m.struts.tobytes() + m.area.tobytes()).hexdigest()
    assert hashes == {serial}


# ---------------------------------------------------------------------------------------------
# numbering along the Morton curve (memory locality)
# ---------------------------------------------------------------------------------------------
def test_morton_keys_z_order_on_a_grid():
    from csl_fem.geometry.ordering import morton_keys, spatial_order
    # the 8 corners of a cube are visited in the order x + 2y + 4z (bit interleaving, x lowest)
    c = np.array([[x, y, z] for z in (0, 1) for y in (0, 1) for x in (0, 1)], float)
    assert list(spatial_order(c)) == list(range(8))
    k = morton_keys(c, lo=(0, 0, 0), hi=(2 ** 21 - 1,) * 3)   # unit steps on the 2²¹ grid: keys 0…7
    assert list(k) == list(range(8))
    # 4×4×4 grid: the first 8 points of the curve are the lowest octant
    g = np.array([[x, y, z] for x in range(4) for y in range(4) for z in range(4)], float)
    o = spatial_order(g)
    assert np.all(g[o[:8]] <= 1) and np.all(g[o[8:16]].max(axis=0) == [3, 1, 1])
    with pytest.raises(ValueError, match="shape"):
        morton_keys(np.zeros((3, 2)))


def test_numbering_is_spatially_local(cube):
    """Nodes, tetrahedra and struts listed along the Morton curve: a strut's two nodes, and consecutive
    tetrahedra, are close in memory (a random numbering gives spans ~ n/3)."""
    m = cube
    n = len(m.x)
    span = np.abs(m.struts[:, 1] - m.struts[:, 0])
    part = m.struts[:, 1] < m.n_particles        # both ends particles
    assert np.median(span[part]) < 0.05 * m.n_particles
    c = m.x[m.tets].mean(axis=1)
    step = np.linalg.norm(np.diff(c, axis=0), axis=1)
    assert np.median(step) < 0.1 * np.ptp(m.x, axis=0).max()
    # the particle group keeps its sizes (same set of radii as placed, any order) and stays first
    assert np.all(m.radius[:m.n_particles] > 0) and np.all(m.radius[m.n_particles:] == 0)
    assert n == m.n_particles + np.count_nonzero(m.radius == 0)
