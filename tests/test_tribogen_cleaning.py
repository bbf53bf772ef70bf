"""Pieces of the cleaning checked against independent answers (scipy's Qhull, exact angles)."""
import numpy as np
import pytest
from scipy.spatial import ConvexHull

from tribogen.cleaning import corner_angles, hull_volumes
from tribogen.cutting import hull_cells

D = 10e-6


def test_hull_volumes_are_qhull_volumes_and_zero_for_flat_sets():
    rng = np.random.default_rng(0)
    sets = [rng.normal(size=(n, 3)) * D + rng.uniform(0, 500e-6, 3) for n in (4, 5, 12, 30, 60)]
    square = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.5, 0.5, 0]]) * D      # flat
    sets += [square, square[:3]]
    member_start = np.concatenate([[0], np.cumsum([len(s) for s in sets])])
    vertices = np.concatenate(sets)
    volume = hull_volumes(vertices, np.arange(len(vertices)), member_start, D)
    expected = [ConvexHull(s).volume for s in sets[:5]] + [0.0, 0.0]
    np.testing.assert_allclose(volume, expected, rtol=1e-9, atol=1e-12 * D ** 3)


def test_corner_angles_of_a_wedge_are_exact_and_filtered_by_below():
    """A prism over a triangle with a 0.5 degree corner: its two triangular faces have that
    corner, the rectangles only right angles; ``below`` keeps the corners under it."""
    half = np.radians(0.5)
    tri = np.array([[0, 0], [np.cos(half / 2), np.sin(half / 2)], [np.cos(half / 2), -np.sin(half / 2)]]) * D
    pts = np.concatenate([np.column_stack([tri, np.zeros(3)]), np.column_stack([tri, np.full(3, D)])])
    hulls = hull_cells(pts, np.arange(6), np.array([0, 6]), np.array([0]), D)

    class Faces:
        vertices, edge, edge_face, face_cell = pts, hulls.edge, hulls.edge_face, hulls.face_cell

    _, _, _, angle, _ = corner_angles(Faces)
    assert len(angle) == 2 * 3 + 3 * 4
    assert np.sum(np.isclose(angle, 0.5, atol=1e-9)) == 2
    assert np.sum(np.isclose(angle, 90.0, atol=1e-9)) == 12
    assert np.sort(angle)[:2] == pytest.approx([0.5, 0.5], abs=1e-9)
    v, _, _, small, _ = corner_angles(Faces, below=1.0)
    assert small == pytest.approx([0.5, 0.5], abs=1e-9) and set(v.tolist()) == {0, 3}
