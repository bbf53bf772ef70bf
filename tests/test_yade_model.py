"""The numpy side of yade_runs (no YADE needed): contact step kernels against brute force."""
import math

import numpy as np
import pytest

from tribogen import formats
from yade_runs import contact_law, handmade, model


def random_system(rng, n_unit=4, m=7):
    unit_a = rng.integers(-1, n_unit, m)
    unit_b = np.array([(a + 1 + rng.integers(0, n_unit - 1)) % n_unit for a in unit_a])
    normal = rng.normal(size=(m, 3))
    normal /= np.linalg.norm(normal, axis=1)[:, None]
    lever_a, lever_b = rng.normal(size=(m, 3)) * 1e-3, rng.normal(size=(m, 3)) * 1e-3
    inv_mass = np.zeros((n_unit + 1, 3))
    inv_mass[:n_unit] = 1.0 / rng.uniform(1e-6, 1e-4, n_unit)[:, None]
    inv_inertia = np.zeros((n_unit + 1, 3, 3))
    for u in range(n_unit):
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        inv_inertia[u] = q @ np.diag(1.0 / rng.uniform(1e-13, 1e-11, 3)) @ q.T
    vel = np.vstack([rng.normal(size=(n_unit, 3)) * 1e-2, np.zeros((1, 3))])
    angvel = np.vstack([rng.normal(size=(n_unit, 3)), np.zeros((1, 3))])
    return unit_a, unit_b, normal, lever_a, lever_b, inv_mass, inv_inertia, vel, angvel


def dense_jacobian(unit_a, unit_b, lever_a, lever_b, n_unit):
    """(3m, 6 n_unit) map from unit (v, w) to contact relative velocities, built column by column."""
    m = len(unit_a)
    J = np.zeros((3 * m, 6 * n_unit))
    for k in range(m):
        for side, unit, lever in ((1.0, unit_b[k], lever_b[k]), (-1.0, unit_a[k], lever_a[k])):
            if unit < 0:
                continue
            J[3 * k:3 * k + 3, 6 * unit:6 * unit + 3] += side * np.eye(3)
            # w x r = -[r]x w
            rx = np.array([[0, -lever[2], lever[1]], [lever[2], 0, -lever[0]], [-lever[1], lever[0], 0]])
            J[3 * k:3 * k + 3, 6 * unit + 3:6 * unit + 6] += -side * rx
    return J


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_implicit_damping_matches_a_dense_backward_euler_solve(seed):
    rng = np.random.default_rng(seed)
    n_unit = 4
    unit_a, unit_b, normal, lever_a, lever_b, inv_mass, inv_inertia, vel, angvel = random_system(rng, n_unit)
    m = len(unit_a)
    c_n = rng.uniform(0.1, 10.0, m)
    c_t = np.where(np.arange(m) % 3 == 0, 0.0, 0.3 * c_n)      # some contacts slide: no dashpot
    dt = 1e-6
    lam, iterations = contact_law.solve_damping(c_n, c_t, normal, unit_a, unit_b, lever_a, lever_b, vel, angvel,
                                                inv_mass, inv_inertia, dt)
    assert iterations < contact_law.DAMPING_MAX_ITERATIONS
    # brute force: unknowns = all unit velocities; M v' = M v_free - dt J^T C J v'
    J = dense_jacobian(unit_a, unit_b, lever_a, lever_b, n_unit)
    Minv = np.zeros((6 * n_unit, 6 * n_unit))
    for u in range(n_unit):
        Minv[6 * u:6 * u + 3, 6 * u:6 * u + 3] = np.diag(inv_mass[u])
        Minv[6 * u + 3:6 * u + 6, 6 * u + 3:6 * u + 6] = inv_inertia[u]
    C = np.zeros((3 * m, 3 * m))
    for k in range(m):
        nn = np.outer(normal[k], normal[k])
        C[3 * k:3 * k + 3, 3 * k:3 * k + 3] = c_n[k] * nn + c_t[k] * (np.eye(3) - nn)
    v_free = np.concatenate([np.concatenate([vel[u], angvel[u]]) for u in range(n_unit)])
    v_new = np.linalg.solve(np.eye(6 * n_unit) + dt * Minv @ J.T @ C @ J, v_free)
    expected = -(C @ J @ v_new).reshape(m, 3)
    assert np.allclose(lam, expected, rtol=1e-4, atol=1e-6 * np.abs(expected).max())


def test_friction_spring_slips_on_the_coulomb_cone_and_sticks_inside():
    normal = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    ft_prev = np.array([[0.5, 0.0, 0.1], [0.0, 0.0, 0.0]])     # off-plane part is rotated away
    v_rel = np.array([[1.0, 0.0, 0.0], [1e-3, 0.0, 5.0]])
    kt, dt = np.array([1e3, 1e3]), 1e-4
    spring, total = contact_law.friction_forces(ft_prev, normal, v_rel, kt, np.array([0.2, 1.0]), dt,
                                                np.zeros((2, 3)))
    # first: trial |0.51 - 0.1| = 0.41 > cap 0.2 -> on the cone, the spring holds the cut force
    trial = math.hypot(0.5, 0.1) - 1e3 * 1e-4 * 1.0
    assert np.allclose(total[0], [0.2, 0.0, 0.0]) and trial > 0.2
    assert np.allclose(spring[0], total[0])
    # second: inside the cone, an elastic increment against the tangential velocity only
    assert np.allclose(total[1], [-1e3 * 1e-4 * 1e-3, 0.0, 0.0])


def test_cohesion_holds_through_a_zero_gap_touch_and_lets_go_beyond_the_tolerance():
    in_contact = np.array([True, False, False, False])
    touched_prev = np.array([False, True, True, False])
    gap_prev = np.array([0.0, 0.0, 0.95e-9, 0.0])
    v_normal = np.array([0.0, 1e-6, 1e-6, -1.0])
    touched, gap = contact_law.cohesion_state(in_contact, touched_prev, gap_prev, v_normal, 1e-4, 1e-9)
    assert touched.tolist() == [True, True, False, False]
    assert gap[1] == pytest.approx(1e-10) and gap[2] == 0.0


def _no_tension_impact(zeta, h=1e-3):
    """Brute force: x'' = -(x + 2 zeta x') by RK4 from x = 0, x' = 1 until the force would pull."""
    def accel(x, v):
        return -(x + 2.0 * zeta * v)
    x, v = 0.0, 1.0
    while x + 2.0 * zeta * v > 0.0:
        k1x, k1v = v, accel(x, v)
        k2x, k2v = v + 0.5 * h * k1v, accel(x + 0.5 * h * k1x, v + 0.5 * h * k1v)
        k3x, k3v = v + 0.5 * h * k2v, accel(x + 0.5 * h * k2x, v + 0.5 * h * k2v)
        k4x, k4v = v + h * k3v, accel(x + h * k3x, v + h * k3v)
        x += h / 6.0 * (k1x + 2 * k2x + 2 * k3x + k4x)
        v += h / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)
    return -v


@pytest.mark.parametrize("e", [0.05, 0.3, 0.7, 0.95])
def test_damping_ratio_gives_the_restitution_of_a_no_tension_linear_impact(e):
    zeta = model.zeta_from_restitution(e)
    assert _no_tension_impact(zeta) == pytest.approx(e, abs=2e-3)
    assert model.restitution_without_tension(zeta) == pytest.approx(e, rel=1e-9)
    assert model.zeta_from_restitution(1.0) == 0.0 and math.isinf(model.zeta_from_restitution(0.0))


def test_tiling_and_shrinking_keep_the_sample(tmp_path):
    boxes = [((0.0, 0.0, 0.0), (1.5e-3, 1e-3, 1e-3), "a"), ((1.5e-3, 0.0, 0.0), (2e-3, 1e-3, 1e-3), "b")]
    handmade.write_box_sample(tmp_path / "s.h5", boxes, {"a": 0, "b": 1}, 2e-3, 1e-3, True, True)
    sample = formats.read_sample(tmp_path / "s.h5")
    assert model.tile_counts(sample, 0.0) == [2, 3]        # 1.5 mm body in a 2 mm period; 1 mm in 1 mm
    tiled, offsets = model.tile_sample(sample, 2, 3)
    assert tiled.n_body == 12 and tiled.lx == 4e-3 and tiled.ly == 3e-3
    for j in range(12):
        assert np.allclose(tiled.body_vertices(j), sample.body_vertices(j % 2) + offsets[j // 2])
    shrunk = model.shrink_bodies(sample, 1e-3)
    v0, v1 = sample.body_vertices(0), shrunk.body_vertices(0)
    assert np.allclose(v1 - v1.mean(axis=0), (1 - 1e-3) * (v0 - v0.mean(axis=0)))
    assert np.allclose(v1.mean(axis=0), v0.mean(axis=0))


def test_flat_body_refused_with_its_index():
    flat = handmade.box_vertices((0, 0, 0), (1, 1, 0))
    with pytest.raises(formats.FormatError, match="body 7 has coplanar vertices"):
        model.check_body("s.h5", 7, flat)
    model.check_body("s.h5", 0, handmade.box_vertices((0, 0, 0), (1, 1, 1e-6)))


def _rotation(axis, angle):
    axis = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k


UNIT_CUBE = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=np.float64)


def _on_top(vertices, rotation, xy=(0.5, 0.5)):
    """vertices (about their centre) rotated, then set down on the plane z = 1 at xy."""
    moved = (vertices - vertices.mean(axis=0)) @ rotation.T
    return moved + [xy[0], xy[1], 1.0 - moved[:, 2].min()]


@pytest.mark.parametrize("name, upper, expected", [
    ("face on face", UNIT_CUBE + [0, 0, 1], 4),
    ("shifted face", UNIT_CUBE + [0.5, 0.3, 1], 4),
    ("face turned 45 deg (octagon, reduced to 4)", _on_top(UNIT_CUBE, _rotation([0, 0, 1], math.pi / 4)), 4),
    ("edge on face", _on_top(UNIT_CUBE, _rotation([1, 0, 0], math.pi / 4)), 2),
    ("vertex on face", _on_top(UNIT_CUBE, _rotation([1, 0, 0], math.pi / 4) @ _rotation([0, 1, 0], math.pi / 5)), 1),
    ("edge on face, along y", _on_top(UNIT_CUBE, _rotation([1, 0, 0], math.pi / 4) @ _rotation([0, 0, 1], math.pi / 2)), 2),
])
def test_contact_point_count_on_a_cube_face(name, upper, expected):
    """The NSCD narrow phase's count: 4 points face-face, 2 edge-face, 1 vertex-face."""
    assert contact_law.contact_point_count(UNIT_CUBE, upper, np.array([0.0, 0.0, 1.0]), 0.05) == expected, name


def test_contact_point_count_of_shared_polygons_and_crossing_edges():
    """A shared triangle gives 3, a shared hexagon 4 (reduced); two crossing edges give 1."""
    z = np.array([0.0, 0.0, 1.0])
    triangle = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], dtype=np.float64)
    below, above = np.vstack([triangle, [[0.3, 0.3, -1]]]), np.vstack([triangle, [[0.3, 0.3, 1]]])
    assert contact_law.contact_point_count(below, above, z, 0.05) == 3
    angles = np.linspace(0, 2 * np.pi, 7)[:-1]
    hexagon = np.c_[np.cos(angles), np.sin(angles), np.zeros(6)]
    assert contact_law.contact_point_count(np.vstack([hexagon, [[0, 0, -1]]]),
                                           np.vstack([hexagon, [[0, 0, 1]]]), z, 0.05) == 4
    # a wedge ridge along x under a wedge ridge along y: the two edges cross at one point
    ridge_x = np.array([[0, -1, -1], [1, -1, -1], [0, 1, -1], [1, 1, -1], [0, 0, 0], [1, 0, 0]], dtype=np.float64)
    ridge_y = ridge_x[:, [1, 0, 2]] * [1, 1, -1] + [0.5, -0.5, 0]
    assert contact_law.contact_point_count(ridge_x, ridge_y, z, 0.05) == 1


def test_contact_normal_of_a_slab_on_four_blocks_is_the_shared_face_normal():
    """At zero overlap YADE leaves the centre line; a slab over a 2 x 2 grid of blocks sees each
    block 45 deg off it. The face axis of least penetration is the shared face: 4 points each."""
    slab = np.array([[x, y, z] for x in (0, 2) for y in (0, 2) for z in (1, 1.5)], dtype=np.float64)
    for dx, dy in ((0, 0), (1, 0), (0, 1), (1, 1)):
        block = UNIT_CUBE + [dx, dy, 0]
        centre_line = slab.mean(axis=0) - block.mean(axis=0)
        hint = centre_line / np.linalg.norm(centre_line)
        assert contact_law.contact_point_count(block, slab, hint, 0.05) == 1      # what the hint gives
        n = contact_law.contact_normal(block, slab, hint, 5e-5)
        assert np.allclose(n, [0, 0, 1])
        assert contact_law.contact_point_count(block, slab, n, 0.05) == 4
    # an overlapping pair keeps YADE's normal when no face axis is shallower
    tilted = _on_top(UNIT_CUBE, _rotation([1, 0, 0], math.pi / 4)) - [0, 0, 0.01]
    assert np.allclose(contact_law.contact_normal(UNIT_CUBE, tilted, np.array([0, 0, 1.0]), 5e-5), [0, 0, 1])


def test_face_normals_of_a_cube_are_the_six_axes():
    normals = contact_law.face_normals(UNIT_CUBE, 1e-9)
    assert len(normals) == 6
    assert {tuple(np.round(n).astype(int)) for n in normals} == {(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0),
                                                              (0, 0, 1), (0, 0, -1)}


def test_cubes_sharing_only_an_edge_or_a_corner_get_no_bond():
    """Diagonal neighbours of a grid touch along an edge or at a corner: the NSCD engine makes no
    contact there (THIN_POLYGON), so the cohesive count is 0 whatever face axis is taken."""
    for offset in ([1, 1, 0], [1, 0, 1], [1, 1, 1]):
        other = UNIT_CUBE + offset
        hint = np.array(offset, dtype=np.float64) / np.linalg.norm(offset)
        n = contact_law.contact_normal(UNIT_CUBE, other, hint, 5e-5)
        assert contact_law.contact_point_count(UNIT_CUBE, other, n, 0.05) == 0, offset
    # a face neighbour still gets 4
    assert contact_law.contact_point_count(UNIT_CUBE, UNIT_CUBE + [1, 0, 0], np.array([1.0, 0, 0]), 0.05) == 4


def test_contact_points_lie_on_the_shared_polygon_and_their_mean_is_its_centre():
    """Where a bond's cohesion acts: the shared square of two offset cubes (corners of the
    overlap rectangle, at the contact plane), and the crossing of two crossed edges."""
    upper = UNIT_CUBE + [0.5, 0.3, 1.0]
    points = contact_law.contact_points(UNIT_CUBE, upper, np.array([0.0, 0.0, 1.0]), 0.05)
    assert len(points) == 4
    assert np.allclose(np.sort(points[:, 0]), [0.5, 0.5, 1.0, 1.0])
    assert np.allclose(np.sort(points[:, 1]), [0.3, 0.3, 1.0, 1.0])
    assert np.allclose(points[:, 2], 1.0)
    assert np.allclose(points.mean(axis=0), [0.75, 0.65, 1.0])
    ridge_x = _on_top(UNIT_CUBE, _rotation([1, 0, 0], math.pi / 4), xy=(0.5, 0.2))
    below = ridge_x - [0, 0, ridge_x[:, 2].max() - ridge_x[:, 2].min()]      # its top edge at z = 1
    ridge_y = _on_top(UNIT_CUBE, _rotation([0, 1, 0], math.pi / 4), xy=(0.3, 0.5))
    crossing = contact_law.contact_points(below, ridge_y, np.array([0.0, 0.0, 1.0]), 0.05)
    assert len(crossing) == 1 and np.allclose(crossing[0], [0.3, 0.2, 1.0])


def test_overlap_thickness_is_the_penetration_along_the_normal_through_the_point():
    """Two unit cubes pressed 0.01 into each other: 0.01 through any point of the overlap, for a
    normal tilted by 0.01 rad too (1 / cos); a cube's edge 1e-4 over a floor step: the step."""
    tri = []
    for axis in range(3):
        for side in (0.0, 1.0):
            idx = [i for i in range(8) if UNIT_CUBE[i, axis] == side]
            tri += [[idx[0], idx[1], idx[3]], [idx[0], idx[3], idx[2]]]
    n, d = contact_law.face_planes(UNIT_CUBE - 0.5, np.array(tri))
    assert np.allclose(np.abs(n).sum(axis=1), 1.0) and np.allclose(d, 0.5)
    planes = (np.concatenate([n, n]), np.concatenate([d, d]), np.array([0, 12]), np.array([12, 12]))
    rot = np.stack([np.eye(3), np.eye(3)])

    def thickness(pos_b, point, normal):
        normal = np.asarray(normal, dtype=np.float64) / np.linalg.norm(normal)
        return contact_law.overlap_thickness(*planes, rot, np.array([[0.0, 0.0, 0.0], pos_b]), np.array([0]),
                                             np.array([1]), np.zeros((1, 3)), np.array([point]),
                                             np.array([normal]))[0]

    assert thickness([0.3, 0.0, 0.99], [0.2, 0.1, 0.495], [0, 0, 1]) == pytest.approx(0.01)
    tilt = 0.01
    assert thickness([0.3, 0.0, 0.99], [0.2, 0.1, 0.495], [math.sin(tilt), 0, math.cos(tilt)]) == \
        pytest.approx(0.01 / math.cos(tilt))
    # B's front face 1e-4 past A's end face (x = -0.5), its bottom 1e-4 below A's top: the sliver
    # at a seam, its normal tilted by YADE as the overlap's aspect
    assert thickness([-0.9999, 0.0, 0.9999], [-0.49995, 0.0, 0.49995], [-7e-4, 0, 1]) == pytest.approx(1e-4, rel=1e-3)
