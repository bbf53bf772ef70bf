"""The compiled small hulls (tribogen.hull) against scipy's Qhull: the same extreme points,
volumes and faces on random sets, polytopes with coplanar and nearly coincident points, and the
cells the generator hulls; flat sets are left out as Qhull's failures are."""
import numpy as np
import pytest
from scipy.spatial import ConvexHull, Voronoi, cKDTree

from tribogen.cutting import _hull_faces, _qhull_triangles, hull_cells
from tribogen.hull import small_hulls
from tribogen.polyhedra import COPLANAR_NORMAL, COPLANAR_OFFSET

D = 10e-6


def cube(n_per_edge=3, jitter=0.0, seed=0):
    """A cube of side D sampled on an n^3 grid (points on its faces and edges are coplanar)."""
    t = np.linspace(0.0, D, n_per_edge)
    g = np.array(np.meshgrid(t, t, t, indexing="ij")).reshape(3, -1).T
    return g + np.random.default_rng(seed).uniform(-jitter, jitter, g.shape) + 3e-4


def voronoi_cells(n=60, seed=1):
    """Vertex sets of bounded Voronoi cells of random seeds (faces of 4+ coplanar vertices)."""
    pts = np.random.default_rng(seed).uniform(0, 5 * D, (n, 3))
    vor = Voronoi(pts)
    out = []
    for r in vor.point_region:
        region = vor.regions[r]
        if region and -1 not in region:
            v = vor.vertices[region]
            if np.all((v > -D) & (v < 6 * D)):
                out.append(v)
    return out


def sets():
    rng = np.random.default_rng(2)
    out = [rng.normal(size=(k, 3)) * D for k in (4, 5, 12, 40, 120)]
    out += [cube(2), cube(3), cube(4), cube(3, jitter=1e-14 * D)]
    out.append(np.concatenate([cube(2), cube(2) + 1e-13 * D]))          # nearly coincident pairs
    out.append(rng.normal(size=(30, 3)) * D / np.linalg.norm(rng.normal(size=(30, 3)), axis=1, keepdims=True))
    out += voronoi_cells()
    return out


def as_members(point_sets):
    vertices = np.concatenate(point_sets)
    start = np.concatenate([[0], np.cumsum([len(p) for p in point_sets])])
    return vertices, np.arange(len(vertices)), start, np.arange(len(point_sets))


def face_counts(tcell, tris, eqs, cells):
    counts = np.bincount(np.searchsorted(cells, tcell), minlength=len(cells))
    _, _, slot = _hull_faces(np.concatenate([[0], np.cumsum(counts)]), tris, eqs, COPLANAR_NORMAL, COPLANAR_OFFSET * D)
    return np.bincount(slot, minlength=len(cells))


def test_small_hulls_are_qhulls():
    point_sets = sets()
    vertices, member, start, cells = as_members(point_sets)
    failed, tcell, tris, eqs = small_hulls(vertices, member, start, cells, D)
    assert not failed.any()
    qcell, qtris, qeqs = _qhull_triangles(vertices, member, start, cells)
    for c in cells:
        mine, theirs = tris[tcell == c], qtris[qcell == c]
        # the same extreme points (of two points closer than the tolerance, either)
        a, b = vertices[np.unique(mine)], vertices[np.unique(theirs)]
        assert len(a) == len(b), c
        assert cKDTree(a).query(b)[0].max() <= 1e-12 * D and cKDTree(b).query(a)[0].max() <= 1e-12 * D
        hull = ConvexHull(vertices[member[start[c]:start[c + 1]]])
        tet = vertices[mine]
        inner = vertices[mine].reshape(-1, 3).mean(axis=0)
        volume = np.abs(np.einsum("ij,ij->i", np.cross(tet[:, 1] - tet[:, 0], tet[:, 2] - tet[:, 0]),
                                  tet[:, 0] - inner)).sum() / 6
        assert volume == pytest.approx(hull.volume, rel=1e-12)
        # outward unit normals; every point inside or on every face plane
        plane = eqs[tcell == c]
        assert np.allclose(np.linalg.norm(plane[:, :3], axis=1), 1.0)
        pts = vertices[member[start[c]:start[c + 1]]]
        assert np.max(pts @ plane[:, :3].T + plane[:, 3]) < 1e-12 * D
    np.testing.assert_array_equal(face_counts(tcell, tris, eqs, cells), face_counts(qcell, qtris, qeqs, cells))
    assert list(face_counts(tcell, tris, eqs, cells)[5:9]) == [6, 6, 6, 6]     # cubes: six faces


def test_flat_sets_are_left_to_qhull_and_left_out():
    rng = np.random.default_rng(3)
    flat = np.column_stack([rng.uniform(0, D, (20, 2)), np.zeros(20)])
    line = np.outer(np.linspace(0, 1, 6), [D, D, D])
    good = rng.normal(size=(10, 3)) * D
    vertices, member, start, cells = as_members([flat, line, good])
    failed, tcell, _, _ = small_hulls(vertices, member, start, cells, D)
    assert list(failed) == [True, True, False] and set(tcell) == {2}
    hulls = hull_cells(vertices, member, start, cells, D)
    assert list(hulls.cell) == [2]
    assert hulls.volume[0] == pytest.approx(ConvexHull(good).volume, rel=1e-12)


def test_only_flat_sets_give_no_hulls():
    """All sets flat (Qhull fails on each, or their hulls have no volume): no hull, no crash."""
    rng = np.random.default_rng(4)
    flat = np.column_stack([rng.uniform(0, D, (20, 2)), np.zeros(20)])
    line = np.outer(np.linspace(0, 1, 6), [D, D, D])
    vertices, member, start, cells = as_members([flat, line])
    hulls = hull_cells(vertices, member, start, cells, D)
    assert len(hulls.cell) == 0 and hulls.volume.shape == (0,) and hulls.centroid.shape == (0, 3)
