"""Cells cut by the rough top of their block (Mollon 2015, 2.3).

A candidate cell wholly below the triangulated surface S_z is kept as it is, one wholly above is
dropped, and one crossing it is replaced by the convex hull of its vertices below S_z and of the
points where its edges cross S_z. Two neighbouring cells share their edges, hence the crossing
points on them: the cut cells stay conforming, and each lies inside its Voronoi cell, so no two
overlap.
"""
from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from .hull import small_hulls
from .polyhedra import COPLANAR_NORMAL, COPLANAR_OFFSET, cells_volume_centroid, fan_tetrahedra
from .tessellation import polygon_successor, sorted_unique, unique_rows

BISECTION_STEPS = 60


@dataclass
class Cells:
    """Convex cells sharing one vertex array (one block, one frame).

    vertices : (n_vertex, 3) float64; cell_start (n_cell + 1,), cell_vertex : vertex ids of each
    cell (CSR); faces as their boundary edges: edge (n_edge, 2) vertex ids, edge_face (n_edge,)
    the face of each edge, face_cell (n_face,) the cell of each face; volume (n_cell,); centroid (n_cell, 3); group (n_cell,) int32;
    cut (n_cell,) bool, True for a cell cut by the top surface.
    """

    vertices: np.ndarray
    cell_start: np.ndarray
    cell_vertex: np.ndarray
    edge: np.ndarray
    edge_face: np.ndarray
    face_cell: np.ndarray
    volume: np.ndarray
    centroid: np.ndarray
    group: np.ndarray
    cut: np.ndarray

    @property
    def n_cell(self):
        return len(self.volume)

    def cell_points(self, i):
        return self.vertices[self.cell_vertex[self.cell_start[i]:self.cell_start[i + 1]]]


def concat_cells(parts):
    """One :class:`Cells` of several, in order, each keeping its own vertices (a vertex shared
    by two parts is stored twice, at positions equal to rounding: cleaning identifies vertices
    by position)."""
    if len(parts) == 1:
        return parts[0]
    v_off = np.cumsum([0] + [len(p.vertices) for p in parts])
    c_off = np.cumsum([0] + [p.n_cell for p in parts])
    f_off = np.cumsum([0] + [len(p.face_cell) for p in parts])
    e_off = np.cumsum([0] + [len(p.cell_vertex) for p in parts])
    return Cells(
        vertices=np.concatenate([p.vertices for p in parts]),
        cell_start=np.concatenate([[0]] + [p.cell_start[1:] + e_off[k] for k, p in enumerate(parts)]).astype(np.int64),
        cell_vertex=np.concatenate([p.cell_vertex + v_off[k] for k, p in enumerate(parts)]),
        edge=np.concatenate([p.edge + v_off[k] for k, p in enumerate(parts)]),
        edge_face=np.concatenate([p.edge_face + f_off[k] for k, p in enumerate(parts)]),
        face_cell=np.concatenate([p.face_cell + c_off[k] for k, p in enumerate(parts)]),
        volume=np.concatenate([p.volume for p in parts]),
        centroid=np.concatenate([p.centroid for p in parts]),
        group=np.concatenate([p.group for p in parts]),
        cut=np.concatenate([p.cut for p in parts]),
    )


def gather_polygons(start, flat, selection):
    """Polygons ``selection`` (k,) of a CSR polygon list: (new_start, positions into ``flat``)."""
    lengths = np.diff(start)[selection]
    new_start = np.concatenate([[0], np.cumsum(lengths)])
    pos = np.repeat(start[selection] - new_start[:-1], lengths) + np.arange(new_start[-1])
    return new_start, pos


def surface_crossings(p, q, surface):
    """Points where segments p -> q cross a height surface, p below (z <= S) and q above.

    p, q : (n, 3) float64. The surface is continuous, so bisection on z - S along the segment
    converges to a crossing (to ``BISECTION_STEPS`` halvings of the segment).
    """
    lo = np.zeros(len(p))
    hi = np.ones(len(p))
    d = q - p
    for _ in range(BISECTION_STEPS):
        mid = 0.5 * (lo + hi)
        x = p + mid[:, None] * d
        above = x[:, 2] > surface(x[:, 0], x[:, 1])
        hi = np.where(above, mid, hi)
        lo = np.where(above, lo, mid)
    return p + (0.5 * (lo + hi))[:, None] * d


def cut_cells(tess, seeds, top, scale):
    """Cells of the candidates of ``tess`` (a :class:`tribogen.tessellation.Tessellation`) under
    the surface ``top``; ``seeds`` the :class:`tribogen.tessellation.SeedSet`; ``scale`` the grain
    size (sets tolerances). Returns :class:`Cells`.
    """
    V = tess.vertices
    below = V[:, 2] <= top(V[:, 0], V[:, 1])
    n_cand = len(tess.cells)
    rv, rs = tess.region_vertex, tess.region_start
    rcell = np.repeat(np.arange(n_cand), np.diff(rs))
    infinite = rv < 0
    rbelow = np.where(infinite, False, below[np.maximum(rv, 0)])
    n_below = np.bincount(rcell, weights=rbelow, minlength=n_cand)
    has_inf = np.bincount(rcell, weights=infinite, minlength=n_cand) > 0
    whole = (n_below == np.diff(rs)) & ~has_inf
    cut = (n_below > 0) & ~whole
    if np.any(cut & has_inf):
        raise RuntimeError("an unbounded Voronoi cell crosses the top surface (seeding bands too thin)")

    local = np.full(len(seeds.points) + 1, -1, dtype=np.int64)   # the last for a ridge's -1 side
    local[tess.cells] = np.arange(n_cand)
    side_cell = local[tess.ridge_points]                      # (n_ridge, 2), -1 for ghosts
    succ = polygon_successor(tess.ridge_start)

    # whole cells: faces are their Voronoi ridges
    faces_ridge, faces_cell = [], []
    for side in (0, 1):
        c = side_cell[:, side]
        m = (c >= 0) & whole[np.maximum(c, 0)]
        faces_ridge.append(np.flatnonzero(m))
        faces_cell.append(c[m])
    faces_ridge = np.concatenate(faces_ridge)
    faces_cell = np.concatenate(faces_cell)
    keep = np.diff(tess.ridge_start)[faces_ridge] >= 3
    faces_ridge, faces_cell = faces_ridge[keep], faces_cell[keep]
    fstart, fpos = gather_polygons(tess.ridge_start, tess.ridge_vertex, faces_ridge)
    fvertex = tess.ridge_vertex[fpos]
    tri_face, tri = fan_tetrahedra(fstart, fvertex)
    apex = seeds.points[tess.cells]
    vol_whole, cen_whole = cells_volume_centroid(V, apex, faces_cell, tri_face, tri, n_cand)
    whole_edges = np.column_stack([fvertex, fvertex[polygon_successor(fstart)]])
    whole_edge_face = np.repeat(np.arange(len(faces_ridge)), np.diff(fstart))

    # cut cells: their edges crossing S_z
    e_cells, e_a, e_b = [], [], []
    for side in (0, 1):
        c = side_cell[:, side]
        m = np.flatnonzero((c >= 0) & cut[np.maximum(c, 0)])
        st, pos = gather_polygons(tess.ridge_start, tess.ridge_vertex, m)
        e_cells.append(np.repeat(c[m], np.diff(st)))
        e_a.append(tess.ridge_vertex[pos])
        e_b.append(tess.ridge_vertex[succ[pos]])
    e_cell, e_a, e_b = np.concatenate(e_cells), np.concatenate(e_a), np.concatenate(e_b)
    crossing = below[e_a] != below[e_b]
    e_cell, e_a, e_b = e_cell[crossing], e_a[crossing], e_b[crossing]
    lo_v = np.where(below[e_a], e_a, e_b)
    hi_v = np.where(below[e_a], e_b, e_a)
    pairs, edge_id = unique_rows(np.column_stack([lo_v, hi_v]).reshape(-1, 2), return_inverse=True)
    edge_id = edge_id.ravel()
    new_points = surface_crossings(V[pairs[:, 0]], V[pairs[:, 1]], top)
    vertices = np.concatenate([V, new_points])
    in_cut = rbelow & cut[rcell]
    members = np.concatenate([np.column_stack([rcell[in_cut], rv[in_cut]]),
                              np.column_stack([e_cell, len(V) + edge_id])]).reshape(-1, 2)
    members = unique_rows(members)
    mstart = np.searchsorted(members[:, 0], np.arange(n_cand + 1))
    hulls = hull_cells(vertices, members[:, 1], mstart, np.flatnonzero(cut), scale)

    # assemble, in candidate order
    kept = whole.copy()
    kept[hulls.cell] = True
    new_index = np.cumsum(kept) - 1
    wcell = rcell[whole[rcell]]
    pairs_cv = np.concatenate([np.column_stack([new_index[wcell], rv[whole[rcell]]]),
                               np.column_stack([new_index[hulls.vertex_cell], hulls.vertex])])
    order = np.argsort(pairs_cv[:, 0], kind="stable")
    pairs_cv = pairs_cv[order]
    n_out = int(kept.sum())
    volume = np.zeros(n_out)
    centroid = np.zeros((n_out, 3))
    wk = np.flatnonzero(whole)
    volume[new_index[wk]], centroid[new_index[wk]] = vol_whole[wk], cen_whole[wk]
    volume[new_index[hulls.cell]], centroid[new_index[hulls.cell]] = hulls.volume, hulls.centroid
    n_whole_faces = len(faces_ridge)
    return Cells(
        vertices=vertices,
        cell_start=np.searchsorted(pairs_cv[:, 0], np.arange(n_out + 1)).astype(np.int64),
        cell_vertex=pairs_cv[:, 1].astype(np.int64),
        edge=np.concatenate([whole_edges, hulls.edge]).astype(np.int64),
        edge_face=np.concatenate([whole_edge_face, hulls.edge_face + n_whole_faces]).astype(np.int64),
        face_cell=np.concatenate([new_index[faces_cell], new_index[hulls.face_cell]]).astype(np.int64),
        volume=volume,
        centroid=centroid,
        group=seeds.group[tess.cells[kept]].astype(np.int32),
        cut=cut[kept],
    )


@dataclass
class Hulls:
    """Convex hulls of several cells: cell (n,) the cells hulled (degenerate ones left out);
    vertex_cell, vertex: (cell, vertex id) of every extreme point; volume (n,); centroid (n, 3);
    faces (coplanar hull triangles merged) as boundary edges: edge (E, 2), edge_face (E,),
    face_cell (F,) the cell of each face."""

    cell: np.ndarray
    vertex_cell: np.ndarray
    vertex: np.ndarray
    volume: np.ndarray
    centroid: np.ndarray
    edge: np.ndarray
    edge_face: np.ndarray
    face_cell: np.ndarray


def hull_cells(vertices, member, member_start, cells, scale):
    """Hulls of the cells ``cells`` (ascending) whose points are ``member[member_start[c]:member_start[c+1]]``.

    scale : a length (the grain size) setting the coplanarity tolerance of faces. The hulls are
    those of :func:`tribogen.hull.small_hulls`, and Qhull's for the sets it leaves; a cell whose
    points are flat (Qhull fails, or the hull's volume is under 1e-15 scale^3) is left out.
    """
    cells = np.asarray(cells, dtype=np.int64)
    failed, tcell, tris, eqs = small_hulls(vertices, member, member_start, cells, scale)
    if np.any(failed):
        more = _qhull_triangles(vertices, member, member_start, cells[failed])
        order = np.argsort(np.concatenate([tcell, more[0]]), kind="stable")
        tcell, tris, eqs = (np.concatenate([x, y])[order] for x, y in zip((tcell, tris, eqs), more))
    ok, vcell, vids, vol, centroid, tslot = _measure(vertices, tcell, tris)
    flat = ~(vol > 1e-15 * scale ** 3)
    if np.any(flat):
        keep = ~flat[tslot]
        tcell, tris, eqs = tcell[keep], tris[keep], eqs[keep]
        ok, vcell, vids, vol, centroid, tslot = _measure(vertices, tcell, tris)
    if len(ok) == 0:
        z = np.zeros(0, dtype=np.int64)
        return Hulls(z, z, z, np.zeros(0), np.zeros((0, 3)), np.zeros((0, 2), dtype=np.int64), z, z)
    counts = np.bincount(tslot, minlength=len(ok))
    edge, edge_face, face_slot = _hull_faces(np.concatenate([[0], np.cumsum(counts)]), tris, eqs,
                                             COPLANAR_NORMAL, COPLANAR_OFFSET * scale)
    return Hulls(cell=ok, vertex_cell=vcell, vertex=vids, volume=vol, centroid=centroid,
                 edge=edge, edge_face=edge_face, face_cell=ok[face_slot])


def _measure(vertices, tcell, tris):
    """Of hulls given as triangles (by cell): the cells, the (cell, vertex) of their extreme
    points, volumes, centroids and each triangle's slot among the cells."""
    ok = sorted_unique(tcell)
    nv = np.int64(len(vertices))
    key = sorted_unique(np.repeat(tcell, 3).astype(np.int64) * nv + tris.ravel())
    vcell, vids = key // nv, key % nv
    slot = np.searchsorted(ok, vcell)
    count = np.bincount(slot, minlength=len(ok))
    # (float casts: numpy's bincount of an empty array is int64 even with float weights)
    apex = np.column_stack([np.bincount(slot, weights=vertices[vids, k], minlength=len(ok))
                            for k in range(3)]).astype(np.float64)
    apex /= np.maximum(count, 1)[:, None]
    tslot = np.searchsorted(ok, tcell)
    a, b, cc = vertices[tris[:, 0]], vertices[tris[:, 1]], vertices[tris[:, 2]]
    p = apex[tslot]
    tv = np.abs(np.einsum("ij,ij->i", np.cross(b - a, cc - a), a - p)) / 6.0
    moment = (a + b + cc + p) / 4.0 * tv[:, None]
    vol = np.bincount(tslot, weights=tv, minlength=len(ok)).astype(np.float64)
    centroid = np.column_stack([np.bincount(tslot, weights=moment[:, k], minlength=len(ok))
                                for k in range(3)]).astype(np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        centroid /= vol[:, None]
    return ok, vcell, vids, vol, centroid, tslot


def _qhull_triangles(vertices, member, member_start, cells):
    """Qhull's triangles of the cells ``cells``: (tri_cell, tris, eqs), QhullError cells left out."""
    from scipy.spatial import ConvexHull, QhullError

    tcell, tris, eqs = [np.zeros(0, dtype=np.int64)], [np.zeros((0, 3), dtype=np.int64)], [np.zeros((0, 4))]
    for c in cells:
        ids = member[member_start[c]:member_start[c + 1]]
        if len(ids) < 4:
            continue
        try:
            h = ConvexHull(vertices[ids])
        except QhullError:
            continue
        tcell.append(np.full(len(h.simplices), c, dtype=np.int64))
        tris.append(ids[h.simplices].astype(np.int64))
        eqs.append(h.equations)
    return np.concatenate(tcell), np.concatenate(tris), np.concatenate(eqs)


@numba.njit(cache=True, nogil=True)
def _hull_faces(tri_start, tris, eqs, tol_normal, tol_offset):
    """Faces of hulls from their triangles (hull k owns ``tris[tri_start[k]:tri_start[k+1]]``,
    with Qhull's plane ``eqs`` (unit normal, offset)): triangles whose planes agree to
    ``tol_normal`` (each normal component) and ``tol_offset`` form one face. Returns the faces'
    boundary edges (E, 2) (a < b, sorted by face), their face (E,), and the hull of each face."""
    n_tri = len(tris)
    edge = np.empty((3 * n_tri, 2), dtype=np.int64)
    edge_face = np.empty(3 * n_tri, dtype=np.int64)
    face_slot = np.empty(n_tri, dtype=np.int64)
    face_of = np.empty(n_tri, dtype=np.int64)
    rep = np.empty(n_tri, dtype=np.int64)
    ends = np.empty((3 * n_tri, 2), dtype=np.int64)
    n_face = 0
    n_edge = 0
    for k in range(len(tri_start) - 1):
        s, e = tri_start[k], tri_start[k + 1]
        first_face = n_face
        for t in range(s, e):
            found = -1
            for f in range(first_face, n_face):
                r = rep[f]
                if (abs(eqs[t, 0] - eqs[r, 0]) <= tol_normal and abs(eqs[t, 1] - eqs[r, 1]) <= tol_normal
                        and abs(eqs[t, 2] - eqs[r, 2]) <= tol_normal and abs(eqs[t, 3] - eqs[r, 3]) <= tol_offset):
                    found = f
                    break
            if found < 0:
                found = n_face
                rep[n_face] = t
                face_slot[n_face] = k
                n_face += 1
            face_of[t] = found
        for f in range(first_face, n_face):
            m = 0
            for t in range(s, e):
                if face_of[t] != f:
                    continue
                for j in range(3):
                    a, b = tris[t, j], tris[t, (j + 1) % 3]
                    ends[m, 0] = min(a, b)
                    ends[m, 1] = max(a, b)
                    m += 1
            # a face's boundary: the edges of its triangles that only one of them has
            for i in range(m):
                count = 0
                for j in range(m):
                    if ends[j, 0] == ends[i, 0] and ends[j, 1] == ends[i, 1]:
                        count += 1
                if count == 1:
                    edge[n_edge, 0] = ends[i, 0]
                    edge[n_edge, 1] = ends[i, 1]
                    edge_face[n_edge] = f
                    n_edge += 1
    return edge[:n_edge], edge_face[:n_edge], face_slot[:n_face]
