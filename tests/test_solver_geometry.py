"""Model, narrow phase and broad phase of the NSCD engine against hand-computed answers.

Narrow-phase catalogue (unit cubes, side 1, unless said): the expected normals, gaps and points
are worked out by hand in each test's comment. Broad phase: equal to all-pairs brute force.
"""
import itertools

import numpy as np
import pytest

from solver import narrowphase, synthetic
from solver.broadphase import VerletList
from solver.model import build_model, convex_geometry, mass_properties, principal_frame
from solver.state import State, pose, posed_geometry
from tribogen import formats

HALF = [0.5, 0.5, 0.5]
SQ2 = np.sqrt(2.0)
SQ3 = np.sqrt(3.0)
# rotation taking the cube diagonal (1, 1, 1)/sqrt(3) to +z: its corner -(1,1,1)/2 points down
DIAGONAL_UP = np.array([[1, -1, 0] / SQ2, [1, 1, -2] / np.sqrt(6), [1, 1, 1] / SQ3])


def model_of(tmp_path, bodies, motions=None, periodic=(False, False), lx=1.0, ly=1.0):
    names = [f"g{i}" for i in range(len(bodies))]
    synthetic.write_bodies(tmp_path / "s.h5", list(zip(bodies, names)),
                           {n: i for i, n in enumerate(names)}, lx=lx, ly=ly, periodic=periodic)
    motions = motions or ["free"] * len(bodies)
    synthetic.write_scene(tmp_path / "s.toml", tmp_path / "s.h5",
                          {n: {"motion": m} for n, m in zip(names, motions)})
    scene, sample = formats.load_scene(tmp_path / "s.toml")
    return build_model(scene, sample)


def collide(tmp_path, a, b, alert=0.05, shift=(0.0, 0.0, 0.0)):
    model = model_of(tmp_path, [a, b])
    g = posed_geometry(model)
    pose(model, State.initial(model), g)
    normal, points, gaps = np.zeros(3), np.zeros((4, 3)), np.zeros(4)
    k = narrowphase.collide_shapes(g, 0, 1, np.array(shift, float), alert, narrowphase.scratch(model),
                                   normal, points, gaps)
    return normal, points[:k], gaps[:k]


def same_points(got, want, tol=1e-9):
    got, want = np.asarray(got), np.asarray(want, float)
    return len(got) == len(want) and all(np.min(np.linalg.norm(got - w, axis=1)) < tol for w in want)


# --------------------------------------------------------------------------- model

def test_mass_properties_of_box_and_tetrahedron():
    box = synthetic.box_vertices([1, 2, 3], [1.0, 0.5, 0.5])
    volume, centroid, second = mass_properties(convex_geometry(box))
    assert volume == pytest.approx(2.0) and np.allclose(centroid, [1, 2, 3])
    inertia, _ = principal_frame(7.0 * volume, centroid, 7.0 * second)
    # box 2 x 1 x 1, mass 14: I = m (b^2 + c^2) / 12
    assert np.allclose(np.sort(inertia), np.sort(14.0 / 12 * np.array([2.0, 5.0, 5.0])))
    tet = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]])
    volume, centroid, second = mass_properties(convex_geometry(tet))
    assert volume == pytest.approx(1 / 6) and np.allclose(centroid, 0.25)
    # second moment of the unit corner tetrahedron about the origin: int x^2 = 1/60, int xy = 1/120
    assert np.allclose(second, (np.ones((3, 3)) + np.eye(3)) / 120)


@pytest.mark.parametrize("seed", range(4))
def test_mass_properties_of_random_hulls_match_trimesh(seed):
    """Random convex polyhedra, off the origin: volume, centroid and second moment about the
    origin as trimesh computes them from its own triangulation of the hull."""
    import trimesh
    rng = np.random.default_rng(seed)
    points = rng.normal(size=(30, 3)) * [1.0, 2.0, 0.5] + rng.normal(size=3) * 3.0
    geo = convex_geometry(points)
    volume, centroid, second = mass_properties(geo)
    mesh = trimesh.convex.convex_hull(points)
    assert volume == pytest.approx(mesh.volume, rel=1e-12)
    assert np.allclose(centroid, mesh.center_mass, rtol=0, atol=1e-12 * np.abs(points).max())
    # trimesh's inertia is about the centre of mass (density 1): J = tr(C) I - C there
    c = second - volume * np.outer(centroid, centroid)
    inertia = np.trace(c) * np.eye(3) - c
    assert np.allclose(inertia, mesh.moment_inertia, rtol=1e-10, atol=1e-12 * np.abs(inertia).max())
    # every face a planar convex polygon, counter-clockwise about its outward normal
    for n, d, loop in zip(geo.face_normal, geo.face_offset, geo.face_loops):
        p = geo.vertices[loop]
        assert np.allclose(p @ n, d, atol=1e-12 * np.abs(points).max())
        turns = np.cross(p - np.roll(p, 1, axis=0), np.roll(p, -1, axis=0) - p) @ n
        assert np.all(turns > 0)


def test_faces_are_merged_polygons_counter_clockwise():
    geo = convex_geometry(synthetic.box_vertices([0, 0, 0], HALF, synthetic.rotation([1, 2, 3], 0.7)))
    assert len(geo.face_loops) == 6 and len(geo.edges) == 12
    for n, loop in zip(geo.face_normal, geo.face_loops):
        p = geo.vertices[loop]
        assert len(loop) == 4
        assert np.cross(p[1] - p[0], p[2] - p[1]) @ n > 0


def test_rigid_group_is_one_body_with_union_inertia(tmp_path):
    parts = [synthetic.box_vertices([0.5, 0, 0], HALF), synthetic.box_vertices([-0.5, 0, 0], HALF)]
    names = ["rod", "rod"]
    synthetic.write_bodies(tmp_path / "s.h5", list(zip(parts, names)), {"rod": 0})
    synthetic.write_scene(tmp_path / "s.toml", tmp_path / "s.h5", {"rod": {"motion": "rigid"}},
                          physics={"density": 3.0})
    scene, sample = formats.load_scene(tmp_path / "s.toml")
    model = build_model(scene, sample)
    assert model.n_body == 1 and model.n_shape == 2
    assert model.body_mass[0] == pytest.approx(6.0)
    # 2 x 1 x 1 box of mass 6
    assert np.allclose(np.sort(model.body_inertia[0]), [1.0, 2.5, 2.5])


# --------------------------------------------------------------------------- narrow phase

def test_cube_on_cube_face_face_gives_four_corner_points_at_zero_gap(tmp_path):
    normal, points, gaps = collide(tmp_path, synthetic.box_vertices([0, 0, 0], HALF),
                                   synthetic.box_vertices([0, 0, 1], HALF))
    assert np.allclose(normal, [0, 0, 1]) and np.allclose(gaps, 0.0, atol=1e-15)
    assert same_points(points, [[x, y, 0.5] for x in (-0.5, 0.5) for y in (-0.5, 0.5)])


def test_offset_cube_with_gap_gives_the_overlap_rectangle(tmp_path):
    # upper cube shifted by (0.3, 0.2) and lifted 0.01: overlap [-0.2, 0.5] x [-0.3, 0.5], points
    # midway, z = 0.505
    normal, points, gaps = collide(tmp_path, synthetic.box_vertices([0, 0, 0], HALF),
                                   synthetic.box_vertices([0.3, 0.2, 1.01], HALF))
    assert np.allclose(normal, [0, 0, 1]) and np.allclose(gaps, 0.01)
    assert same_points(points, [[x, y, 0.505] for x in (-0.2, 0.5) for y in (-0.3, 0.5)])


def test_lower_body_second_gives_normal_from_a_to_b(tmp_path):
    normal, points, gaps = collide(tmp_path, synthetic.box_vertices([0, 0, 1], HALF),
                                   synthetic.box_vertices([0, 0, 0], HALF))
    assert np.allclose(normal, [0, 0, -1]) and len(points) == 4 and np.allclose(gaps, 0, atol=1e-15)


def test_edge_on_face_gives_two_points(tmp_path):
    # cube rotated 45 deg about x: its lowest edge runs along x, sqrt(1/2) below its centre;
    # sunk by 0.01 -> points (+-0.5, 0, 0.495), gap -0.01
    rot = synthetic.rotation([1, 0, 0], np.pi / 4)
    normal, points, gaps = collide(tmp_path, synthetic.box_vertices([0, 0, 0], HALF),
                                   synthetic.box_vertices([0, 0, 0.5 + np.sqrt(0.5) - 0.01], HALF, rot))
    assert np.allclose(normal, [0, 0, 1]) and np.allclose(gaps, -0.01)
    assert same_points(points, [[-0.5, 0, 0.495], [0.5, 0, 0.495]])


def test_vertex_on_face_gives_one_point(tmp_path):
    # cube standing on its corner -(1,1,1)/2 -> sqrt(3)/2 below its centre; centre over (0.1, 0.2)
    normal, points, gaps = collide(tmp_path, synthetic.box_vertices([0, 0, 0], HALF),
                                   synthetic.box_vertices([0.1, 0.2, 0.5 + SQ3 / 2 - 0.003], HALF, DIAGONAL_UP))
    assert np.allclose(normal, [0, 0, 1]) and np.allclose(gaps, -0.003)
    assert same_points(points, [[0.1, 0.2, 0.4985]])


def test_vertex_of_lower_body_on_upper_face(tmp_path):
    # the corner cube below, pointing up (rotated pi about x): reference face on shape b
    flip = synthetic.rotation([1, 0, 0], np.pi) @ DIAGONAL_UP
    normal, points, gaps = collide(tmp_path, synthetic.box_vertices([0.1, 0.2, -0.5 - SQ3 / 2 + 0.003], HALF, flip),
                                   synthetic.box_vertices([0, 0, 0], HALF))
    assert np.allclose(normal, [0, 0, 1]) and np.allclose(gaps, -0.003)
    assert same_points(points, [[0.1, 0.2, -0.4985]])


def test_edge_edge_crossing_gives_one_point(tmp_path):
    # lower cube: top edge along x at z = sqrt(1/2); upper: bottom edge along y (rotated about y),
    # then turned 0.3 rad about z and moved to (0.05, 0.1); the edges cross at y = 0,
    # x = 0.05 + 0.1 tan(0.3); gap 0.002, point midway
    ra = synthetic.rotation([1, 0, 0], np.pi / 4)
    rb = synthetic.rotation([0, 0, 1], 0.3) @ synthetic.rotation([0, 1, 0], np.pi / 4)
    h = np.sqrt(0.5)
    normal, points, gaps = collide(tmp_path, synthetic.box_vertices([0, 0, 0], HALF, ra),
                                   synthetic.box_vertices([0.05, 0.1, 2 * h + 0.002], HALF, rb))
    assert np.allclose(normal, [0, 0, 1]) and np.allclose(gaps, 0.002)
    assert same_points(points, [[0.05 + 0.1 * np.tan(0.3), 0, h + 0.001]])


def test_near_parallel_edges_touching_give_no_contact_until_they_overlap(tmp_path):
    # two 45-degree ridges, the upper one turned by 1e-9 rad: edge axes are degenerate and every
    # face axis separates at 0 with a clipped polygon that is a line (the ridges meet only along
    # the boundary of each face): no face contact (narrowphase.THIN_POLYGON). Pushed 1e-3 down,
    # the tilted faces overlap by 1e-3 cos(45 deg) over a polygon of width ~1e-3: one face
    # contact on a tilted face, its gaps between that overlap and zero, points finite.
    ra = synthetic.rotation([1, 0, 0], np.pi / 4)
    rb = synthetic.rotation([0, 0, 1], 1e-9) @ ra
    h = np.sqrt(0.5)
    lower = synthetic.box_vertices([0, 0, 0], HALF, ra)
    normal, points, gaps = collide(tmp_path, lower, synthetic.box_vertices([0, 0, 2 * h], HALF, rb))
    assert len(points) == 0
    normal, points, gaps = collide(tmp_path, lower, synthetic.box_vertices([0, 0, 2 * h - 1e-3], HALF, rb))
    assert 1 <= len(points) <= 4 and np.all(np.isfinite(points))
    assert abs(normal[0]) < 1e-6 and abs(abs(normal[1]) - 1 / SQ2) < 1e-6 and abs(normal[2] - 1 / SQ2) < 1e-6
    assert np.all(gaps >= -1e-3 / SQ2 - 1e-9) and np.all(gaps <= 1e-9) and gaps.min() < -1e-3 / SQ2 + 1e-6


def test_slightly_tilted_face_keeps_four_points_with_their_gaps(tmp_path):
    # upper cube turned 0.01 rad about x, centre at z = 1: its bottom face tilts, gaps
    # -+ (0.5 sin 0.01 + 0.5 (1 - cos 0.01)) at y = -+ 0.5 (approximately), 4 points
    rot = synthetic.rotation([1, 0, 0], 0.01)
    normal, points, gaps = collide(tmp_path, synthetic.box_vertices([0, 0, 0], HALF),
                                   synthetic.box_vertices([0, 0, 1], HALF, rot))
    assert np.allclose(normal, [0, 0, 1]) and len(points) == 4
    corner_drop = 0.5 * np.sin(0.01) - 0.5 * (1 - np.cos(0.01))
    assert np.allclose(np.sort(gaps), [-corner_drop] * 2 + [0.5 * np.sin(0.01) + 0.5 * (1 - np.cos(0.01))] * 2,
                       atol=1e-4)


def test_octagonal_prism_face_is_reduced_to_four_points(tmp_path):
    angle = np.linspace(0, 2 * np.pi, 9)[:-1]
    ring = np.c_[0.45 * np.cos(angle), 0.45 * np.sin(angle)]
    prism = np.vstack([np.c_[ring, np.full(8, 0.5)], np.c_[ring, np.full(8, 1.5)]])
    normal, points, gaps = collide(tmp_path, synthetic.box_vertices([0, 0, 0], HALF), prism)
    assert len(points) == 4 and np.allclose(gaps, 0, atol=1e-12) and np.allclose(normal, [0, 0, 1])
    # four of the octagon's corners spanning the largest area: a square of diagonal 0.9
    hull_area = 0.5 * 0.9 * 0.9
    p = points[:, :2] - points[:, :2].mean(axis=0)
    order = np.argsort(np.arctan2(p[:, 1], p[:, 0]))
    q = p[order]
    area = 0.5 * abs(sum(q[i, 0] * q[i - 1, 1] - q[i - 1, 0] * q[i, 1] for i in range(4)))
    assert area == pytest.approx(hull_area, rel=1e-9)


def test_periodic_image_shift(tmp_path):
    normal, points, gaps = collide(tmp_path, synthetic.box_vertices([0, 0, 0], HALF),
                                   synthetic.box_vertices([-3, 0, 1], HALF), shift=(3.0, 0, 0))
    assert np.allclose(normal, [0, 0, 1]) and len(points) == 4 and np.allclose(points[:, 2], 0.5)
    assert np.allclose(np.sort(points[:, 0]), [-0.5, -0.5, 0.5, 0.5])


@pytest.mark.parametrize("lift", [0.0501, 0.2])
def test_separated_beyond_alert_gives_no_contact(tmp_path, lift):
    normal, points, gaps = collide(tmp_path, synthetic.box_vertices([0, 0, 0], HALF),
                                   synthetic.box_vertices([0.2, 0.1, 1 + lift], HALF), alert=0.05)
    assert len(points) == 0


def test_separated_edge_edge_beyond_alert_gives_no_contact(tmp_path):
    ra = synthetic.rotation([1, 0, 0], np.pi / 4)
    rb = synthetic.rotation([0, 1, 0], np.pi / 4)
    normal, points, gaps = collide(tmp_path, synthetic.box_vertices([0, 0, 0], HALF, ra),
                                   synthetic.box_vertices([0, 0, SQ2 + 0.06], HALF, rb), alert=0.05)
    assert len(points) == 0


def test_rotated_pair_contact_is_frame_invariant(tmp_path):
    # the offset face-face case turned as a whole: normal and points turn with it
    rot = synthetic.rotation([0.3, -1.0, 0.4], 1.1)
    a = synthetic.box_vertices([0, 0, 0], HALF, rot)
    b = synthetic.box_vertices(rot @ np.array([0.3, 0.2, 1.01]), HALF, rot)
    normal, points, gaps = collide(tmp_path, a, b)
    assert np.allclose(normal, rot @ [0, 0, 1]) and np.allclose(gaps, 0.01)
    assert same_points(points, [rot @ [x, y, 0.505] for x in (-0.2, 0.5) for y in (-0.3, 0.5)])


def test_touching_voronoi_like_grid_gives_face_contacts_only(tmp_path):
    # 2 x 2 x 2 cubes sharing faces: 12 face pairs x 4 points, every gap 0, normals axis-aligned;
    # the 12 edge-sharing and 4 corner-sharing pairs touch along an edge or a point at zero gap
    cubes = synthetic.grid_of_boxes(2, 2, 2, 1.0)
    model = model_of(tmp_path, cubes)
    g = posed_geometry(model)
    pose(model, State.initial(model), g)
    pairs = np.array(list(itertools.combinations(range(8), 2)), dtype=np.int64)
    n = 200
    out = (np.zeros(n, dtype=np.int64), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n))
    count = narrowphase.detect_contacts(g, pairs, np.zeros((len(pairs), 3)), 1e-3,
                                        narrowphase.scratch(model), *out)
    contact_pair, normal, point, gap = (a[:count] for a in out)
    assert np.all(np.abs(gap) < 1e-12)
    centers = np.array([c.mean(axis=0) for c in cubes])
    face_pairs = [p for p, (i, j) in enumerate(pairs) if np.isclose(np.linalg.norm(centers[i] - centers[j]), 1)]
    assert len(face_pairs) == 12
    for p in face_pairs:
        mine = contact_pair == p
        assert mine.sum() == 4
        d = centers[pairs[p, 1]] - centers[pairs[p, 0]]
        assert np.allclose(normal[mine], d)
    # every point, of face pairs and of edge- or corner-sharing pairs alike, is on both surfaces
    for p, x in zip(contact_pair, point):
        for body in pairs[p]:
            assert np.abs(x - centers[body]).max() == pytest.approx(0.5, abs=1e-12)



def test_face_axes_with_skipped_faces_equal_brute_force(tmp_path):
    """_plane_distances skips face planes whose bound (centroid distance less inradius) cannot
    win; with _fill_skipped it must give what every plane against every vertex gives: the
    separation, the first face realising it (cubes: parallel faces, the bound exact), and the
    whole distance table. Random hulls in random poses: overlapping, touching, apart."""
    rng = np.random.default_rng(5)
    bodies = [synthetic.box_vertices([0, 0, 0], HALF), synthetic.box_vertices([0, 0, 1], HALF)]
    for _ in range(6):
        cloud = rng.normal(size=(14, 3)) * rng.uniform(0.3, 1.0, size=3)
        bodies.append(cloud + rng.uniform(-1.5, 1.5, size=3))
    model = model_of(tmp_path, bodies)
    g = posed_geometry(model)
    pose(model, State.initial(model), g)
    cube = slice(model.shape_face_start[0], model.shape_face_start[1])
    assert np.allclose(model.shape_inradius[:2], 0.5)
    assert np.all(model.shape_inradius > 0) and np.all(model.shape_inradius < model.shape_radius)
    assert g.face_offset[cube].size == 6
    dist = narrowphase.scratch(model)[0]
    zero = np.zeros(3)
    skipped = 0
    for sa, sb in itertools.permutations(range(len(bodies)), 2):
        for shift in (zero, rng.uniform(-0.3, 0.3, size=3)):
            f0, f1 = model.shape_face_start[sa], model.shape_face_start[sa + 1]
            v0, v1 = model.shape_vertex_start[sb], model.shape_vertex_start[sb + 1]
            table = ((g.vertex[v0:v1] + shift) @ g.face_normal[f0:f1].T - g.face_offset[f0:f1])
            lowest = table.min(axis=0)
            alert = 10.0
            dist[:] = 0.0
            sep, face = narrowphase._plane_distances(g, sa, sb, zero, shift, alert, dist)
            skipped += int(np.isnan(dist[0, :f1 - f0]).sum())
            assert sep == pytest.approx(lowest.max(), abs=1e-12) and face == f0 + np.argmax(lowest)
            narrowphase._fill_skipped(g, sa, sb, zero, shift, dist)
            assert np.allclose(dist[:v1 - v0, :f1 - f0], table, rtol=0.0, atol=1e-12)
    assert skipped > 0


# --------------------------------------------------------------------------- broad phase

def brute_force_pairs(centers, radius, shape_body, moving, lx, ly, periodic, margin):
    found = set()
    images_x = range(-2, 3) if periodic[0] else [0]
    images_y = range(-2, 3) if periodic[1] else [0]
    for i, j in itertools.combinations(range(len(centers)), 2):
        if shape_body[i] == shape_body[j] or not (moving[shape_body[i]] or moving[shape_body[j]]):
            continue
        for mx in images_x:
            for my in images_y:
                shift = np.array([mx * lx, my * ly, 0.0])
                if np.linalg.norm(centers[j] + shift - centers[i]) < radius[i] + radius[j] + margin:
                    found.add((i, j, round(shift[0] / lx) if periodic[0] else 0,
                               round(shift[1] / ly) if periodic[1] else 0))
    return found


@pytest.mark.parametrize("seed,periodic,n,lx", [(1, (True, True), 150, 6.0), (2, (True, False), 120, 5.0),
                                                (3, (False, False), 100, 5.0), (4, (True, True), 40, 1.5)])
def test_broad_phase_equals_brute_force(tmp_path, seed, periodic, n, lx):
    boxes = synthetic.random_boxes(n, lx, 0.8 * lx, 3.0, 1.0, seed)
    motions = ["fixed" if i % 5 == 0 else "free" for i in range(n)]
    model = model_of(tmp_path, boxes, motions, periodic=periodic, lx=lx, ly=0.8 * lx)
    state = State.initial(model)
    # drift some bodies out of the box by whole and fractional periods: unwrapped positions
    rng = np.random.default_rng(seed)
    state.position[::3, 0] += rng.integers(-3, 4, size=len(state.position[::3])) * lx + 0.1
    g = posed_geometry(model)
    pose(model, state, g)
    moving = ~model.body_fixed
    margin = 0.2
    verlet = VerletList(model, margin, capacity=4)   # forces the overflow-and-grow path
    verlet.build(g, moving)
    ly = 0.8 * lx
    got = set()
    for (i, j), s in zip(verlet.pair_shape, verlet.pair_image):
        got.add((int(i), int(j), int(round(s[0] / lx)) if periodic[0] else 0,
                 int(round(s[1] / ly)) if periodic[1] else 0))
    wraps = np.floor(g.shape_center[:, :2] / [lx, ly]) * [periodic[0], periodic[1]]
    folded = g.shape_center.copy()
    folded[:, :2] -= wraps * [lx, ly]
    want = brute_force_pairs(folded, model.shape_radius, model.shape_body, moving, lx, ly, periodic, margin)
    # express the brute force's images (folded frame) in the unwrapped frame of the list
    want = {(i, j, mx + int(wraps[i, 0] - wraps[j, 0]), my + int(wraps[i, 1] - wraps[j, 1]))
            for i, j, mx, my in want}
    assert len(want) > 10 and got == want
    assert verlet.n_pair == len(got)


def test_verlet_list_rebuilds_only_after_half_margin(tmp_path):
    model = model_of(tmp_path, synthetic.grid_of_boxes(3, 1, 1, 1.0))
    state = State.initial(model)
    g = posed_geometry(model)
    pose(model, state, g)
    verlet = VerletList(model, 0.2)
    moving = np.ones(model.n_body, dtype=bool)
    alert = 0.04                                  # valid while displacements < (0.2 - 0.04) / 2
    assert verlet.update(g, moving, alert) and verlet.rebuilds == 1
    state.position[1, 2] += 0.075
    pose(model, state, g)
    assert not verlet.update(g, moving, alert)
    state.position[1, 2] += 0.01
    pose(model, state, g)
    assert verlet.update(g, moving, alert) and verlet.rebuilds == 2
    assert not verlet.update(g, moving, alert)
    # an alert larger than half the margin grows the margin and rebuilds
    assert verlet.update(g, moving, 0.15) and verlet.margin == pytest.approx(0.3)


def test_parallel_narrow_phase_equals_the_serial_loop(tmp_path):
    boxes = synthetic.random_boxes(60, 3.0, 3.0, 2.0, 1.0, 5)
    model = model_of(tmp_path, boxes, periodic=(True, True), lx=3.0, ly=3.0)
    g = posed_geometry(model)
    pose(model, State.initial(model), g)
    verlet = VerletList(model, 0.2)
    verlet.build(g, np.ones(model.n_body, dtype=bool))
    n_pair, capacity = verlet.n_pair, 8 * verlet.n_pair
    serial = (np.zeros(capacity, dtype=np.int64), np.zeros((capacity, 3)), np.zeros((capacity, 3)),
              np.zeros(capacity))
    count = narrowphase.detect_contacts(g, verlet.pair_shape, verlet.pair_image, 0.05,
                                        narrowphase.scratch(model), *serial)
    per_pair = (np.zeros(n_pair, dtype=np.int64), np.zeros((n_pair, 3)), np.zeros((n_pair, 4, 3)),
                np.zeros((n_pair, 4)))
    narrowphase.collide_pairs(g, verlet.pair_shape, verlet.pair_image, 0.05,
                              narrowphase.thread_scratch(model, 3), *per_pair)
    parallel = (np.zeros(capacity, dtype=np.int64), np.zeros((capacity, 3)), np.zeros((capacity, 3)),
                np.zeros(capacity))
    assert narrowphase.gather_contacts(*per_pair, *parallel) == count > 20
    for a, b in zip(serial, parallel):
        assert np.array_equal(a[:count], b[:count])


@pytest.mark.parametrize("offset", [(1.0, 1.0, 0.0), (1.0, 1.0, 1.0), (1.0, 0.0, 1.0)])
def test_cubes_of_a_grid_sharing_only_an_edge_or_a_vertex_are_not_in_contact(tmp_path, offset):
    # diagonal neighbours of a cubic lattice (a tessellation of cubes): they meet along an edge
    # or at a corner only, both sides of which belong to their common neighbours
    normal, points, gaps = collide(tmp_path, synthetic.box_vertices([0, 0, 0], HALF),
                                   synthetic.box_vertices(offset, HALF))
    assert len(points) == 0
