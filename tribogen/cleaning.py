"""Cleaning of the tessellation (Mollon 2015, 4.1): cells and features too small for the solver.

- cells under ``min_volume`` times the mean cell volume are removed;
- cells whose aspect ratio exceeds ``max_aspect`` are removed; the aspect ratio is the ratio of
  the longest to the shortest extent of the cell's vertices along the principal axes of their
  covariance (:func:`aspect_ratios`);
- edges under ``min_edge`` times the mean edge length of their cell, and face corners under
  ``min_angle`` degrees (the closest two of the corner's three points, when close enough: see
  :func:`violations`), are collapsed: the two vertices merge into their midpoint *in every cell
  that has them*, so neighbouring cells stay conforming.
  Vertices are identified across cells by position, periodic images included
  (:func:`canonical_vertices`), and each cell touched is rebuilt as the hull of its moved
  vertices. Collapses repeat until no edge or angle is under its threshold (at most
  ``MAX_PASSES`` passes); a cell that a collapse flattens is removed.
- a merge bends the faces around it, and the hulls of two neighbours then overlap in a thin lens
  about as deep as the move; a bent face's hull is a near-flat fold and a sliver triangle (two
  long edges at a small angle, their ends apart), whose merge would bend more. These corners
  are shaved instead (:func:`shave`): a vertex of the corner is dropped from the cell that has
  it, the one whose removal loses the least volume. The hull of a subset of a cell's vertices
  lies inside the cell, so shaving never makes an overlap (it removes the lens of the fold it
  undoes), only a gap, whose volume is counted; a vertex that only one other cell has is
  dropped from that cell too, so vertices stay shared by two cells.

:func:`clean_cells` returns the cleaned cells and the counts, which go to the sample's attrs.
"""
from __future__ import annotations

import numba
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from .cutting import Cells, hull_cells
from .hull import small_hulls
from .tessellation import grid_key, sorted_unique, unique_rows

MAX_PASSES = 8
# a sharp corner is collapsed only along an edge shorter than this fraction of the cell's mean edge:
# a longer collapse bends the faces shared with the neighbours, and their hulls then overlap (0.5
# gave overlaps of 9% of a grain on the default sample, enough to make YADE's CGAL corrupt its heap;
# 0.05, 0.43%; 0.02, 0.22% as without angle collapses, which leaves the rest to shave: 0.35% on
# a 100 x 100 um part of the Fig. 10 sample against 0.72% at 0.05; by a separating-axis depth)
SHARP_EDGE_LIMIT = 0.02
# the two far points of a needle corner (two long edges that almost meet) are merged only when closer
# than this fraction of the mean edge: that merge bends the faces around them more than an edge
# collapse of the same length (0.05 gave overlaps of 2.3% of a grain on the default sample)
NEEDLE_LIMIT = 0.01
# vertices whose positions agree to this fraction of the grain size are one vertex
IDENTITY_TOLERANCE = 1e-7
# shaving (:func:`shave`): passes, and the largest fraction of its volume a cell may lose in all
# (Fig. 10 needs 2.7% for its last two corners; its 2,530 shaved cells lose 0.05% on average);
# SHAVE = False gives the output of the collapses alone (for comparison, in the tests)
SHAVE_PASSES = 12
MAX_SHAVE_LOSS = 0.03
SHAVE = True


def cell_of_vertex_entries(cells):
    """(len(cell_vertex),) the cell of each entry of ``cells.cell_vertex``."""
    return np.repeat(np.arange(cells.n_cell), np.diff(cells.cell_start))


def aspect_ratios(cells):
    """(n_cell,) longest over shortest principal extent of each cell's vertex set (inf when flat)."""
    owner = cell_of_vertex_entries(cells)
    pts = cells.vertices[cells.cell_vertex]
    count = np.diff(cells.cell_start).astype(np.float64)
    mean = np.column_stack([np.bincount(owner, weights=pts[:, k], minlength=cells.n_cell) for k in range(3)])
    rel = pts - (mean / count[:, None])[owner]
    cov = np.zeros((cells.n_cell, 3, 3))
    for i in range(3):
        for j in range(i, 3):
            cov[:, i, j] = cov[:, j, i] = np.bincount(owner, weights=rel[:, i] * rel[:, j], minlength=cells.n_cell)
    _, vecs = np.linalg.eigh(cov)
    proj = np.einsum("ni,nij->nj", rel, vecs[owner])
    # entries are grouped by cell (CSR): reduce each run
    first = cells.cell_start[:-1]
    extent = np.maximum.reduceat(proj, first, axis=0) - np.minimum.reduceat(proj, first, axis=0)
    with np.errstate(divide="ignore"):
        return np.where(extent.min(axis=1) > 0, extent.max(axis=1) / extent.min(axis=1), np.inf)


def select_cells(cells, keep):
    """The cells with ``keep`` (n_cell,) bool true, sharing the same vertex array."""
    new_index = np.cumsum(keep) - 1
    owner = cell_of_vertex_entries(cells)
    entry = keep[owner]
    face_keep = keep[cells.face_cell]
    face_index = np.cumsum(face_keep) - 1
    edge_keep = face_keep[cells.edge_face]
    counts = np.diff(cells.cell_start)[keep]
    return Cells(vertices=cells.vertices, cell_start=np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
                 cell_vertex=cells.cell_vertex[entry], edge=cells.edge[edge_keep],
                 edge_face=face_index[cells.edge_face[edge_keep]], face_cell=new_index[cells.face_cell[face_keep]],
                 volume=cells.volume[keep], centroid=cells.centroid[keep], group=cells.group[keep],
                 cut=cells.cut[keep])


def canonical_vertices(vertices, periods, tolerance):
    """(n_vertex,) an id per distinct position, periodic images (``periods`` (lx or None, ly or None))
    sharing one id; positions are compared on a grid of ``tolerance``."""
    key = grid_key(vertices, tolerance)
    for axis, period in enumerate(periods):
        if period is not None:
            key[:, axis] = np.mod(key[:, axis], int(round(period / tolerance)))
    return row_ids(key)


def row_ids(key):
    """(n,) int64 ids of the distinct rows of an (n, k) int64 array (equal rows, equal ids)."""
    if len(key) == 0:
        return np.zeros(0, dtype=np.int64)
    order = np.lexsort(key.T[::-1])
    sorted_key = key[order]
    new = np.ones(len(key), dtype=bool)
    new[1:] = np.any(sorted_key[1:] != sorted_key[:-1], axis=1)
    ids = np.empty(len(key), dtype=np.int64)
    ids[order] = np.cumsum(new) - 1
    return ids


def cell_canonical_vertices(cells, periods, tolerance):
    """:func:`canonical_vertices` of the vertices the cells use; every other vertex (Voronoi
    vertices of dropped or ghost cells) gets an id of its own."""
    used = sorted_unique(cells.cell_vertex)
    canon = np.empty(len(cells.vertices), dtype=np.int64)
    ids = canonical_vertices(cells.vertices[used], periods, tolerance)
    n_used = int(ids.max()) + 1 if len(ids) else 0
    canon[:] = n_used + np.arange(len(cells.vertices))
    canon[used] = ids
    return canon


def _minimal_image(delta, periods):
    delta = delta.copy()
    for axis, period in enumerate(periods):
        if period is not None:
            delta[:, axis] -= period * np.round(delta[:, axis] / period)
    return delta


def cell_edges(cells, subset=None):
    """Unique edges of each cell (of the cells with ``subset`` true): (cell (k,), a (k,), b (k,))
    with vertex ids a < b."""
    owner = cells.face_cell[cells.edge_face]
    e = cells.edge
    if subset is not None:
        m = subset[owner]
        owner, e = owner[m], e[m]
    nv = np.int64(len(cells.vertices))
    key = (owner.astype(np.int64) * nv + e.min(axis=1)) * nv + e.max(axis=1)
    key = sorted_unique(key)
    return key // (nv * nv), (key // nv) % nv, key % nv


@numba.njit(cache=True, nogil=True)
def _face_corners(edge, edge_face, order, points, max_cosine):
    """Corners of the faces whose boundary edges are ``edge[order]`` (sorted by face): for each
    vertex met by exactly two edges of its face, (v, o1, o2, face, angle in degrees), of the
    corners whose angle's cosine is at least ``max_cosine`` (-2: all)."""
    n = len(order)
    out = np.empty((n, 4), dtype=np.int64)
    angle = np.empty(n)
    k = 0
    start = 0
    while start < n:
        face = edge_face[order[start]]
        stop = start
        while stop < n and edge_face[order[stop]] == face:
            stop += 1
        for i in range(start, stop):
            ei = order[i]
            for side in range(2):
                v = edge[ei, side]
                count = 0
                other = -1
                for j in range(start, stop):
                    ej = order[j]
                    if edge[ej, 0] == v or edge[ej, 1] == v:
                        count += 1
                        if j != i:
                            other = ej
                # a corner has exactly two edges (runs of three or more: degenerate faces); once
                if count != 2 or other < ei:
                    continue
                o1 = edge[ei, 1 - side]
                o2 = edge[other, 1] if edge[other, 0] == v else edge[other, 0]
                dot = 0.0
                n1 = 0.0
                n2 = 0.0
                for c in range(3):
                    u1 = points[o1, c] - points[v, c]
                    u2 = points[o2, c] - points[v, c]
                    dot += u1 * u2
                    n1 += u1 * u1
                    n2 += u2 * u2
                cosine = dot / np.sqrt(n1 * n2) if n1 * n2 > 0 else 1.0
                cosine = min(1.0, max(-1.0, cosine))
                if cosine < max_cosine:
                    continue
                out[k, 0] = v
                out[k, 1] = o1
                out[k, 2] = o2
                out[k, 3] = face
                angle[k] = np.degrees(np.arccos(cosine))
                k += 1
        start = stop
    return out[:k], angle[:k]


def corner_angles(cells, subset=None, below=None):
    """Angle of every face corner (of the cells with ``subset`` true; with ``below``, only those
    under it, degrees): (v (k,), o1 (k,), o2 (k,), angle (k,) degrees, face (k,)), the corner at
    vertex v between its face edges to o1 and o2."""
    f = cells.edge_face
    sel = np.arange(len(f)) if subset is None else np.flatnonzero(subset[cells.face_cell[f]])
    if len(sel) > 1 and np.any(f[sel][1:] < f[sel][:-1]):
        sel = sel[np.argsort(f[sel], kind="stable")]
    # a margin on the cosine: the angle itself decides
    max_cosine = -2.0 if below is None else np.cos(np.radians(below)) - 1e-9
    rec, angle = _face_corners(cells.edge, f, sel, cells.vertices, max_cosine)
    if below is not None:
        keep = angle < below
        rec, angle = rec[keep], angle[keep]
    return rec[:, 0], rec[:, 1], rec[:, 2], angle, rec[:, 3]


def violations(cells, spec, subset=None):
    """Edges to collapse in the cells with ``subset`` true (all by default): (k, 2) vertex pairs
    for min_edge and (m, 2) for min_angle.

    A corner (v; o1, o2) under min_angle is removed by merging the closest two of its three
    points: v with o1 or o2 (a short edge), or o1 with o2 (a needle: two long edges that almost
    meet). A merge is done only when those two points are closer than ``SHARP_EDGE_LIMIT``
    (``NEEDLE_LIMIT`` for o1, o2) mean edges; any other corner (a sliver) is left to :func:`shave`.
    """
    c, a, b = cell_edges(cells, subset)
    length = np.linalg.norm(cells.vertices[a] - cells.vertices[b], axis=1)
    n = cells.n_cell
    mean = np.bincount(c, weights=length, minlength=n) / np.maximum(np.bincount(c, minlength=n), 1)
    short = length < spec["min_edge"] * mean[c]
    edge_pairs = np.column_stack([a[short], b[short]])
    v, o1, o2, angle, face = corner_angles(cells, subset, below=spec["min_angle"])
    sharp = angle < spec["min_angle"]
    v, o1, o2, face = v[sharp], o1[sharp], o2[sharp], face[sharp]
    p = cells.vertices
    candidates = np.stack([np.column_stack([v, o1]), np.column_stack([v, o2]), np.column_stack([o1, o2])])
    distance = np.linalg.norm(p[candidates[:, :, 0]] - p[candidates[:, :, 1]], axis=2)     # (3, k)
    best = np.argmin(distance, axis=0)
    pick = np.arange(len(v))
    limit = np.where(best == 2, NEEDLE_LIMIT, SHARP_EDGE_LIMIT)
    fixable = distance[best, pick] < limit * mean[cells.face_cell[face]]
    return edge_pairs, candidates[best, pick][fixable]


def collapse(cells, pairs, canon, periods, scale):
    """Merge the vertices of the edges ``pairs`` (k, 2) everywhere; rebuild the cells touched.

    canon : (n_vertex,) from :func:`cell_canonical_vertices` (or a previous collapse).
    Returns ``(cells, n_degenerate, touched, canon)``: the new cells, the number of cells
    flattened and removed, (n_cell,) bool the rebuilt cells, and the canonical ids after the
    merge (a merged group takes the id of its first member), for the next pass.
    """
    # only the canonical ids the pairs name take part: a graph over them, its components merged
    ids, local = np.unique(canon[pairs].ravel(), return_inverse=True)
    local = local.reshape(-1, 2)
    k = len(ids)
    graph = coo_matrix((np.ones(len(local)), (local[:, 0], local[:, 1])), shape=(k, k))
    _, comp = connected_components(graph, directed=False)
    # one representative position per id, then the minimal-image mean per component
    rep_vertex = np.zeros(k, dtype=np.int64)
    rep_vertex[local.ravel()] = pairs.ravel()
    rep = cells.vertices[rep_vertex]
    root = np.zeros(comp.max() + 1, dtype=np.int64)
    root[comp[::-1]] = np.arange(k)[::-1]
    rel = _minimal_image(rep - rep[root[comp]], periods)
    size = np.bincount(comp)
    shift = np.column_stack([np.bincount(comp, weights=rel[:, j]) for j in range(3)]) / size[:, None]
    displacement = shift[comp] - rel                  # per id, the same for all its images
    slot = np.minimum(np.searchsorted(ids, canon), k - 1)
    moved = (ids[slot] == canon) & (size[comp[slot]] > 1)
    vertices = cells.vertices.copy()
    vertices[moved] += displacement[slot[moved]]
    new_canon = canon.copy()
    new_canon[moved] = ids[root[comp[slot[moved]]]]
    owner = cell_of_vertex_entries(cells)
    affected = np.zeros(cells.n_cell, dtype=bool)
    affected[owner[moved[cells.cell_vertex]]] = True
    # members of an affected cell: one vertex per merged group
    idx = np.flatnonzero(affected[owner])
    rows = np.column_stack([owner[idx], new_canon[cells.cell_vertex[idx]], cells.cell_vertex[idx]])
    _, first = unique_rows(rows[:, :2], return_index=True)
    rows = rows[np.sort(first)]
    rows = rows[np.lexsort((rows[:, 2], rows[:, 0]))]
    member_start = np.searchsorted(rows[:, 0], np.arange(cells.n_cell + 1))
    moved_cells = Cells(vertices=vertices, cell_start=cells.cell_start, cell_vertex=cells.cell_vertex,
                        edge=cells.edge, edge_face=cells.edge_face, face_cell=cells.face_cell,
                        volume=cells.volume, centroid=cells.centroid, group=cells.group, cut=cells.cut)
    hulls = hull_cells(vertices, rows[:, 2], member_start, np.flatnonzero(affected), scale)
    keep = ~affected
    keep[hulls.cell] = True
    touched = affected[keep]
    return (replace_cells(moved_cells, affected, hulls), int(affected.sum() - len(hulls.cell)), touched,
            new_canon)


def replace_cells(cells, affected, hulls):
    """``cells`` with the ``affected`` ones replaced by ``hulls`` (those missing from it removed)."""
    keep = ~affected
    keep[hulls.cell] = True
    new_index = np.cumsum(keep) - 1
    owner = cell_of_vertex_entries(cells)
    old = ~affected[owner]
    pairs = np.concatenate([np.column_stack([new_index[owner[old]], cells.cell_vertex[old]]),
                            np.column_stack([new_index[hulls.vertex_cell], hulls.vertex])])
    pairs = pairs[np.argsort(pairs[:, 0], kind="stable")]
    n_out = int(keep.sum())
    face_old = ~affected[cells.face_cell]
    face_index = np.cumsum(face_old) - 1
    edge_old = face_old[cells.edge_face]
    n_old_faces = int(face_old.sum())
    volume, centroid = cells.volume.copy(), cells.centroid.copy()
    volume[hulls.cell], centroid[hulls.cell] = hulls.volume, hulls.centroid
    return Cells(vertices=cells.vertices,
                 cell_start=np.searchsorted(pairs[:, 0], np.arange(n_out + 1)).astype(np.int64),
                 cell_vertex=pairs[:, 1].astype(np.int64),
                 edge=np.concatenate([cells.edge[edge_old], hulls.edge]).astype(np.int64),
                 edge_face=np.concatenate([face_index[cells.edge_face[edge_old]],
                                           hulls.edge_face + n_old_faces]).astype(np.int64),
                 face_cell=np.concatenate([new_index[cells.face_cell[face_old]],
                                           new_index[hulls.face_cell]]).astype(np.int64),
                 volume=volume[keep], centroid=centroid[keep], group=cells.group[keep], cut=cells.cut[keep])


def _distinct_pairs(pairs):
    if len(pairs) == 0:
        return 0
    return int(row_ids(np.sort(pairs, axis=1)).max() + 1)


@numba.njit(cache=True, nogil=True)
def _triangle_volumes(vertices, tri_cell, tris, n):
    """(n,) volumes of hulls given as outward (counter-clockwise) triangles by cell, ``tri_cell``
    ascending: tetrahedra from the first vertex of each hull's first triangle."""
    out = np.zeros(n)
    ref = -1
    last = -1
    for t in range(len(tris)):
        c = tri_cell[t]
        if c != last:
            ref = tris[t, 0]
            last = c
        a, b, d = tris[t, 0], tris[t, 1], tris[t, 2]
        ux, uy, uz = vertices[a, 0] - vertices[ref, 0], vertices[a, 1] - vertices[ref, 1], vertices[a, 2] - vertices[ref, 2]
        vx, vy, vz = vertices[b, 0] - vertices[ref, 0], vertices[b, 1] - vertices[ref, 1], vertices[b, 2] - vertices[ref, 2]
        wx, wy, wz = vertices[d, 0] - vertices[ref, 0], vertices[d, 1] - vertices[ref, 1], vertices[d, 2] - vertices[ref, 2]
        out[c] += (ux * (vy * wz - vz * wy) + uy * (vz * wx - vx * wz) + uz * (vx * wy - vy * wx)) / 6.0
    return out


def hull_volumes(vertices, member, member_start, scale):
    """(k,) volumes of the hulls of the k point sets ``member[member_start[i]:member_start[i+1]]``
    (0 for a flat set), by :func:`tribogen.hull.small_hulls` (scipy's Qhull for the sets it
    leaves)."""
    from scipy.spatial import ConvexHull, QhullError

    k = len(member_start) - 1
    failed, tri_cell, tris, _ = small_hulls(vertices, member, member_start, np.arange(k), scale)
    volume = _triangle_volumes(vertices, tri_cell, tris, k)
    for i in np.flatnonzero(failed):
        points = vertices[member[member_start[i]:member_start[i + 1]]]
        try:
            volume[i] = ConvexHull(points).volume if len(points) >= 4 else 0.0
        except QhullError:
            volume[i] = 0.0
    return volume


class _Faces:
    """Faces of some cells (``edge``, ``edge_face``, ``face_cell``) over the vertices ``vertices``,
    as :func:`corner_angles` and :func:`cell_edges` read them."""

    def __init__(self, vertices, edge, edge_face, face_cell, n_cell):
        self.vertices, self.edge, self.edge_face, self.face_cell, self.n_cell = vertices, edge, edge_face, face_cell, n_cell


def defects(faces, spec, edges=True):
    """Vertices whose removal from a cell may clear a defect of ``faces`` (:class:`_Faces` or
    :class:`Cells`): (k, 2) rows (cell, vertex), the three points of each corner under min_angle
    and (with ``edges``) the two ends of each edge under min_edge; and (n_cell,) the number of
    corners under min_angle of each cell."""
    v, o1, o2, angle, face = corner_angles(faces, below=spec["min_angle"])
    sharp = angle < spec["min_angle"]
    cell = faces.face_cell[face[sharp]]
    rows = [np.column_stack([np.repeat(cell, 3), np.column_stack([v[sharp], o1[sharp], o2[sharp]]).ravel()])]
    if edges:
        c, a, b = cell_edges(faces)
        length = np.linalg.norm(faces.vertices[a] - faces.vertices[b], axis=1)
        n = faces.n_cell
        mean = np.bincount(c, weights=length, minlength=n) / np.maximum(np.bincount(c, minlength=n), 1)
        short = length < spec["min_edge"] * mean[c]
        rows.append(np.column_stack([np.repeat(c[short], 2), np.column_stack([a[short], b[short]]).ravel()]))
    rows = np.concatenate(rows).astype(np.int64)
    return (unique_rows(rows) if len(rows) else rows), np.bincount(cell, minlength=faces.n_cell)


def shave(cells, spec, canon, scale, counts, short_edges=False):
    """Corners under min_angle that collapses left, removed by dropping a vertex from the cell
    whose face has the corner: the hull of a subset of a cell's vertices lies in the cell, so this
    never makes an overlap, only a small gap. Of the corner's three points, the one whose removal
    loses the least volume goes (over all the cell's corners: one vertex a cell a pass), unless
    the cell would then have lost more than ``MAX_SHAVE_LOSS`` of its volume in all. A vertex that
    only one other cell has goes from that cell too (its loss counted, and capped alike); a cell
    takes part in one drop a pass and a vertex goes from one cell a pass (the others wait), so
    each loss is the one measured and every vertex stays shared by two cells (a vertex that a
    new hull leaves out is dropped from its last cell when the cap allows; shaving leaves none
    alone on the sample configs, Fig. 10 included). The cells rebuilt are searched again, for corners and
    for edges under min_edge that their new hulls may have, at most ``SHAVE_PASSES`` times.

    canon : (n_vertex,) canonical vertex ids (:func:`cell_canonical_vertices`); counts : the
    cleaning counts, updated; short_edges : whether the cells may have edges under min_edge (the
    collapses did not converge), searched then in all cells at first. Returns the cells and (n_cell,) the number of corners still under
    min_angle in each.
    """
    n = cells.n_cell
    if n == 0:
        return cells, np.zeros(0, dtype=np.int64)
    owner = cell_of_vertex_entries(cells)
    entry_id = canon[cells.cell_vertex]
    alive = np.ones(len(owner), dtype=bool)          # entries (cell, vertex) still in their cell
    n_id = int(canon.max()) + 1
    shared = np.bincount(entry_id, minlength=n_id)
    now = shared.copy()
    volume = cells.volume.copy()
    modified = np.zeros(n, dtype=bool)
    flat = np.zeros(n, dtype=bool)

    def members(cell_of, drop):
        """The live vertices of the cells ``cell_of`` (k,), without ``drop`` (k,): (entries, start)."""
        length = np.diff(cells.cell_start)[cell_of]
        first = np.concatenate([[0], np.cumsum(length)])
        pos = np.repeat(cells.cell_start[cell_of] - first[:-1], length) + np.arange(first[-1])
        local = np.repeat(np.arange(len(cell_of)), length)
        keep = alive[pos] & (cells.cell_vertex[pos] != drop[local])
        start = np.concatenate([[0], np.cumsum(np.bincount(local[keep], minlength=len(cell_of)))])
        return pos[keep], start.astype(np.int64)

    def losses(cell_of, vertex):
        """Volume each cell ``cell_of`` (k,) loses without its vertex ``vertex`` (k,)."""
        pos, start = members(cell_of, vertex)
        return volume[cell_of] - hull_volumes(cells.vertices, cells.cell_vertex[pos], start, scale)

    def entries_of(cell_of, vertex):
        pos, start = members(cell_of, np.full(len(cell_of), -1))
        return pos[cells.cell_vertex[pos] == np.repeat(vertex, np.diff(start))]

    def allowed(cell_of, loss):
        """Whether the cells may lose ``loss`` more: MAX_SHAVE_LOSS of a cell in all."""
        return cells.volume[cell_of] - volume[cell_of] + loss <= MAX_SHAVE_LOSS * cells.volume[cell_of]

    cand, sharp_left = defects(cells, spec, edges=short_edges)
    lone = np.zeros(0, dtype=np.int64)                      # entries whose vertex no other cell has
    for _ in range(SHAVE_PASSES):
        if len(cand) == 0 and len(lone) == 0:
            break
        # a vertex left in one cell only goes from that cell too, when that costs little
        forced = lone[allowed(owner[lone], losses(owner[lone], cells.cell_vertex[lone]))] if len(lone) else lone
        forced = forced[np.unique(owner[forced], return_index=True)[1]] if len(forced) else forced
        drop_entries = [forced]
        waiting = np.zeros((0, 2), dtype=np.int64)
        if len(cand):
            loss = losses(cand[:, 0], cand[:, 1])
            ok = allowed(cand[:, 0], loss)
            # a vertex that only one other cell has goes from both (its loss counts): every vertex
            # stays shared by two cells
            ident = canon[cand[:, 1]]
            pair = np.flatnonzero(now[ident] == 2)
            partner = np.full(len(cand), -1, dtype=np.int64)
            if len(pair):
                both = np.flatnonzero(alive & np.isin(entry_id, ident[pair]))
                both = both[np.argsort(entry_id[both], kind="stable")]
                at = np.searchsorted(entry_id[both], ident[pair])
                other = np.where(owner[both[at]] == cand[pair, 0], both[np.minimum(at + 1, len(both) - 1)], both[at])
                partner[pair] = other
                extra = losses(owner[other], cells.cell_vertex[other])
                loss[pair] += extra
                ok[pair] &= allowed(owner[other], extra)
            order = np.lexsort((loss, ~ok, cand[:, 0]))
            first = np.ones(len(order), dtype=bool)
            first[1:] = cand[order[1:], 0] != cand[order[:-1], 0]
            best = order[first]
            best = best[ok[best]]
            # a cell takes part in one drop a pass, a vertex goes in one (two of its three cells
            # dropping it would leave it in one): so each loss is the one measured; the others
            # wait for the next pass
            busy = set(owner[forced].tolist())
            gone_ids = set()
            chosen = []
            for r in best[np.argsort(loss[best], kind="stable")].tolist():
                c, p = int(cand[r, 0]), int(owner[partner[r]]) if partner[r] >= 0 else -1
                if c in busy or (p >= 0 and p in busy) or int(ident[r]) in gone_ids:
                    continue
                busy.update((c, p) if p >= 0 else (c,))
                gone_ids.add(int(ident[r]))
                chosen.append(r)
            chosen = np.array(chosen, dtype=np.int64)
            waiting_cells = np.setdiff1d(cand[best, 0], cand[chosen, 0])
            waiting = cand[np.isin(cand[:, 0], waiting_cells)]
            if len(chosen):
                drop_entries += [entries_of(cand[chosen, 0], cand[chosen, 1]), partner[chosen][partner[chosen] >= 0]]
        drop_entries = sorted_unique(np.concatenate(drop_entries))
        if len(drop_entries) == 0:
            break
        alive[drop_entries] = False
        rebuilt = sorted_unique(owner[drop_entries])
        modified[rebuilt] = True
        pos, start = members(rebuilt, np.full(len(rebuilt), -1))
        hulls = hull_cells(cells.vertices, cells.cell_vertex[pos], start, np.arange(len(rebuilt)), scale)
        # what the hulls left out (flattened cells, points no longer extreme) is dropped too
        in_hull = np.zeros(len(pos), dtype=bool)
        slot = np.searchsorted(rebuilt, owner[pos])
        key = slot.astype(np.int64) * len(cells.vertices) + cells.cell_vertex[pos]
        in_hull[np.isin(key, hulls.vertex_cell * len(cells.vertices) + hulls.vertex)] = True
        gone = np.concatenate([drop_entries, pos[~in_hull]])
        alive[pos[~in_hull]] = False
        counts["shaved_vertices"] += len(gone)
        flat[rebuilt] = True
        flat[rebuilt[hulls.cell]] = False
        volume[rebuilt[hulls.cell]] = hulls.volume
        now -= np.bincount(entry_id[gone], minlength=n_id)
        ids = sorted_unique(entry_id[gone])
        ids = ids[(now[ids] == 1) & (shared[ids] >= 2)]
        lone = np.flatnonzero(alive & np.isin(entry_id, ids)) if len(ids) else np.zeros(0, dtype=np.int64)
        faces = _Faces(cells.vertices, hulls.edge, hulls.edge_face, hulls.face_cell, len(rebuilt))
        cand, sharp = defects(faces, spec)
        cand[:, 0] = rebuilt[cand[:, 0]]
        sharp_left[rebuilt] = sharp
        cand = np.concatenate([cand, waiting[~np.isin(waiting[:, 0], rebuilt)]])
    counts["shaved_volume_ppm"] += 1e6 * float(cells.volume.sum() - volume[~flat].sum()) / float(cells.volume.sum())
    counts["removed_degenerate"] += int(flat.sum())
    if not modified.any():
        return cells, sharp_left
    rebuilt = np.flatnonzero(modified)
    pos, start = members(rebuilt, np.full(len(rebuilt), -1))
    hulls = hull_cells(cells.vertices, cells.cell_vertex[pos], start, np.arange(len(rebuilt)), scale)
    hulls.cell = rebuilt[hulls.cell]
    hulls.face_cell = rebuilt[hulls.face_cell]
    hulls.vertex_cell = rebuilt[hulls.vertex_cell]
    keep = ~modified
    keep[hulls.cell] = True
    return replace_cells(cells, modified, hulls), sharp_left[keep]


def clean_cells(cells, spec, periods, scale):
    """Apply the cleaning of ``spec`` (resolved ``[cleaning]`` table) to ``cells``.

    periods : (lx or None, ly or None), the periodic directions, for identifying vertex images;
    scale : the grain size d (sets the identity tolerance).
    Returns ``(cells, counts)``, counts (int): ``removed_min_volume``, ``removed_max_aspect``,
    ``collapsed_min_edge``, ``collapsed_min_angle`` (distinct vertex pairs merged),
    ``removed_degenerate`` (cells a collapse or a shave flattened), ``shaved_vertices`` (vertices
    dropped from a cell by :func:`shave`, those its new hull no longer needs included),
    ``shaved_volume_ppm`` (the volume this took, in millionths of the volume of ``cells``: the
    sample's attr sums its blocks, so bounds each block's), ``sharp_angles_left`` (corners still
    under min_angle: none unless removing them would take a cell beyond ``MAX_SHAVE_LOSS`` of
    its volume, or ``SHAVE_PASSES`` do not suffice).
    """
    counts = dict(removed_min_volume=0, removed_max_aspect=0, collapsed_min_edge=0,
                  collapsed_min_angle=0, removed_degenerate=0, shaved_vertices=0, shaved_volume_ppm=0.0,
                  sharp_angles_left=0)
    if cells.n_cell == 0:
        return cells, counts
    mean_volume = float(cells.volume.mean())

    def remove_small_and_long(cells):
        """The cells kept, and (n_cell,) bool which."""
        small = cells.volume < spec["min_volume"] * mean_volume
        counts["removed_min_volume"] += int(small.sum())
        cells = select_cells(cells, ~small)
        long = aspect_ratios(cells) > spec["max_aspect"]
        counts["removed_max_aspect"] += int(long.sum())
        kept = ~small
        kept[kept] = ~long
        return select_cells(cells, ~long), kept

    cells, _ = remove_small_and_long(cells)
    subset = None                       # after the first pass, only the cells a collapse touched
    canon = None
    converged = True
    for _ in range(MAX_PASSES):
        edge_pairs, angle_pairs = violations(cells, spec, subset)
        if len(edge_pairs) == 0 and len(angle_pairs) == 0:
            break
        if canon is None:
            canon = cell_canonical_vertices(cells, periods, IDENTITY_TOLERANCE * scale)
        counts["collapsed_min_edge"] += _distinct_pairs(canon[edge_pairs])
        counts["collapsed_min_angle"] += _distinct_pairs(canon[angle_pairs])
        cells, flattened, subset, canon = collapse(cells, np.concatenate([edge_pairs, angle_pairs]), canon,
                                                   periods, scale)
        counts["removed_degenerate"] += flattened
    else:
        converged = False
    # collapses may leave slivers
    cells, _ = remove_small_and_long(cells)
    if SHAVE:
        if canon is None:
            canon = cell_canonical_vertices(cells, periods, IDENTITY_TOLERANCE * scale)
        cells, sharp_left = shave(cells, spec, canon, scale, counts, short_edges=not converged)
        cells, kept = remove_small_and_long(cells)
        counts["sharp_angles_left"] = int(sharp_left[kept].sum())
    else:
        counts["sharp_angles_left"] = len(corner_angles(cells, below=spec["min_angle"])[3])
    counts["shaved_volume_ppm"] = int(round(counts["shaved_volume_ppm"]))
    return cells, counts
