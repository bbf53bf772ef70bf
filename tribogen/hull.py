"""Convex hulls of many small point sets at once (the cut and the collapsed cells), in numba.

scipy's ConvexHull costs about 100 us a call in wrapping alone; the generator hulls tens of
thousands of cells of 10 to 60 points. :func:`small_hulls` does them in one compiled loop by
the beneath-beyond (incremental) method, with an explicit tolerance:

- points are taken relative to their mean, in units of ``scale`` (the grain size);
- a point is outside a triangle's plane when further than ``POINT_TOLERANCE`` (units of scale):
  points within it of the hull are inside (not vertices), as Qhull leaves its coplanar points;
- adjacent triangles whose far vertices lie within ``FACE_TOLERANCE`` of the other's plane form
  one face, whose plane (area-weighted normal, mean offset) all its triangles then carry, as
  Qhull's triangulated facets carry their merged facet's plane;
- whatever the method cannot do cleanly (a flat or nearly flat start, a horizon that is not one
  cycle, a new triangle that does not face outwards, too many triangles) is reported, and the
  caller hulls that set with Qhull instead.
"""
from __future__ import annotations

import numba
import numpy as np

POINT_TOLERANCE = 1e-12
FACE_TOLERANCE = 1e-10
# a start tetrahedron lower than this (units of scale) is left to Qhull (nearly flat sets)
START_HEIGHT = 1e-6

OK, FAILED = 0, 1


@numba.njit(cache=True, nogil=True)
def _plane(p, a, b, c):
    """Unit normal of (a, b, c) counter-clockwise, offset, and twice the area."""
    ux, uy, uz = p[b, 0] - p[a, 0], p[b, 1] - p[a, 1], p[b, 2] - p[a, 2]
    vx, vy, vz = p[c, 0] - p[a, 0], p[c, 1] - p[a, 1], p[c, 2] - p[a, 2]
    nx, ny, nz = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx
    length = np.sqrt(nx * nx + ny * ny + nz * nz)
    if length == 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0
    nx, ny, nz = nx / length, ny / length, nz / length
    return nx, ny, nz, nx * p[a, 0] + ny * p[a, 1] + nz * p[a, 2], length


@numba.njit(cache=True, nogil=True)
def _hull(p, point_tol, face_tol, start_height, tri, eq):
    """Hull of the points ``p`` (n, 3) (centred, scaled). Writes triangles (local ids,
    counter-clockwise from outside) into ``tri`` and their face planes (nx, ny, nz, offset:
    n.x = offset) into ``eq``; returns the number of triangles, or -1 (leave it to Qhull).

    A vertex met by fewer than three faces lies on an edge or in a face (a point added before
    the ones that hide it): the hull is built again without such points."""
    active = np.arange(len(p))
    face = np.empty(len(tri), dtype=np.int64)
    for _ in range(4):
        q = p[active]
        n_tri = _hull_once(q, point_tol, face_tol, start_height, tri, eq, face)
        if n_tri < 0:
            return -1
        m = len(q)
        n_faces = np.zeros(m, dtype=np.int64)
        first = np.full(m, -1, dtype=np.int64)
        second = np.full(m, -1, dtype=np.int64)
        for t in range(n_tri):
            g = face[t]
            for j in range(3):
                v = tri[t, j]
                if n_faces[v] == 0:
                    first[v] = g
                    n_faces[v] = 1
                elif n_faces[v] == 1 and g != first[v]:
                    second[v] = g
                    n_faces[v] = 2
                elif n_faces[v] == 2 and g != first[v] and g != second[v]:
                    n_faces[v] = 3
        n_keep = 0
        for v in range(m):
            if n_faces[v] >= 3:
                n_keep += 1
        n_used = 0
        for v in range(m):
            if n_faces[v] > 0:
                n_used += 1
        if n_keep == n_used:
            for t in range(n_tri):
                for j in range(3):
                    tri[t, j] = active[tri[t, j]]
            return n_tri
        keep = np.empty(n_keep, dtype=np.int64)
        k = 0
        for v in range(m):
            if n_faces[v] >= 3:
                keep[k] = active[v]
                k += 1
        active = keep
    return -1


@numba.njit(cache=True, nogil=True)
def _hull_once(p, point_tol, face_tol, start_height, tri, eq, face):
    """One incremental hull of ``p`` (see :func:`_hull`); ``face`` receives each triangle's face."""
    n = len(p)
    if n < 4:
        return -1
    # start: two far points, the farthest from their line, the farthest from their plane
    i0 = 0
    for i in range(n):
        if p[i, 0] < p[i0, 0]:
            i0 = i
    i1, best = -1, -1.0
    for i in range(n):
        d = (p[i, 0] - p[i0, 0]) ** 2 + (p[i, 1] - p[i0, 1]) ** 2 + (p[i, 2] - p[i0, 2]) ** 2
        if d > best:
            i1, best = i, d
    i2, best = -1, -1.0
    for i in range(n):
        _, _, _, _, area2 = _plane(p, i0, i1, i)
        if area2 > best:
            i2, best = i, area2
    nx, ny, nz, off, area2 = _plane(p, i0, i1, i2)
    if area2 < start_height:
        return -1
    i3, best = -1, 0.0
    for i in range(n):
        d = nx * p[i, 0] + ny * p[i, 1] + nz * p[i, 2] - off
        if abs(d) > abs(best):
            i3, best = i, d
    if abs(best) < start_height:
        return -1
    if best > 0:                                    # i3 above (i0, i1, i2): turn that face over
        i1, i2 = i2, i1
    inner = np.empty(3)
    for k in range(3):
        inner[k] = 0.25 * (p[i0, k] + p[i1, k] + p[i2, k] + p[i3, k])

    cap = 4 * n + 16
    fv = np.empty((cap, 3), dtype=np.int64)
    fn = np.empty((cap, 4))
    nb = np.empty((cap, 3), dtype=np.int64)
    alive = np.zeros(cap, dtype=np.bool_)
    seen = np.full(cap, -1, dtype=np.int64)         # the point that saw the facet last
    free = np.empty(cap, dtype=np.int64)
    n_free = 0
    n_fac = 0
    start = ((i0, i1, i2), (i0, i3, i1), (i1, i3, i2), (i2, i3, i0))
    for a, b, c in start:
        fv[n_fac, 0], fv[n_fac, 1], fv[n_fac, 2] = a, b, c
        x, y, z, o, _ = _plane(p, a, b, c)
        fn[n_fac, 0], fn[n_fac, 1], fn[n_fac, 2], fn[n_fac, 3] = x, y, z, o
        alive[n_fac] = True
        n_fac += 1
    for f in range(4):
        for j in range(3):
            a, b = fv[f, j], fv[f, (j + 1) % 3]
            for g in range(4):
                for k in range(3):
                    if fv[g, k] == b and fv[g, (k + 1) % 3] == a:
                        nb[f, j] = g

    # the other points, farthest from the start first
    dist = np.empty(n)
    for i in range(n):
        dist[i] = -((p[i, 0] - inner[0]) ** 2 + (p[i, 1] - inner[1]) ** 2 + (p[i, 2] - inner[2]) ** 2)
    order = np.argsort(dist)
    h_a = np.empty(cap, dtype=np.int64)
    h_b = np.empty(cap, dtype=np.int64)
    h_out = np.empty(cap, dtype=np.int64)
    h_new = np.empty(cap, dtype=np.int64)
    from_vertex = np.full(n, -1, dtype=np.int64)
    visible = np.empty(cap, dtype=np.int64)
    for q in order:
        if q == i0 or q == i1 or q == i2 or q == i3:
            continue
        n_vis = 0
        for f in range(n_fac):
            if alive[f] and fn[f, 0] * p[q, 0] + fn[f, 1] * p[q, 1] + fn[f, 2] * p[q, 2] - fn[f, 3] > point_tol:
                seen[f] = q
                visible[n_vis] = f
                n_vis += 1
        if n_vis == 0:
            continue
        n_h = 0
        ok = False
        for attempt in range(2):
            if attempt == 1:
                # facets that q lies in the plane of (within the tolerance), next to visible ones,
                # go too: thresholding them apart can pinch the visible region at a vertex
                for k in range(n_h):
                    from_vertex[h_a[k]] = -1
                n_first = n_vis
                for t in range(n_first):
                    for j in range(3):
                        g = nb[visible[t], j]
                        if seen[g] != q and (fn[g, 0] * p[q, 0] + fn[g, 1] * p[q, 1] + fn[g, 2] * p[q, 2]
                                             - fn[g, 3]) > -point_tol:
                            seen[g] = q
                            visible[n_vis] = g
                            n_vis += 1
            n_h = 0
            for t in range(n_vis):
                f = visible[t]
                for j in range(3):
                    g = nb[f, j]
                    if seen[g] != q:
                        h_a[n_h], h_b[n_h], h_out[n_h] = fv[f, j], fv[f, (j + 1) % 3], g
                        n_h += 1
            # the horizon must be one cycle
            ok = True
            for k in range(n_h):
                if from_vertex[h_a[k]] >= 0:
                    ok = False
                from_vertex[h_a[k]] = k
            if ok:
                k, steps = 0, 0
                while True:
                    k = from_vertex[h_b[k]]
                    steps += 1
                    if k < 0 or k == 0 or steps > n_h:
                        break
                ok = k == 0 and steps == n_h
            if ok:
                break
        if not ok or n_fac + n_h > cap:
            return -1
        for t in range(n_vis):
            alive[visible[t]] = False
            free[n_free] = visible[t]
            n_free += 1
        for k in range(n_h):
            if n_free > 0:
                n_free -= 1
                f = free[n_free]
            else:
                f = n_fac
                n_fac += 1
            a, b = h_a[k], h_b[k]
            x, y, z, o, area2 = _plane(p, a, b, q)
            if area2 == 0.0 or x * inner[0] + y * inner[1] + z * inner[2] - o >= 0.0:
                return -1
            fv[f, 0], fv[f, 1], fv[f, 2] = a, b, q
            fn[f, 0], fn[f, 1], fn[f, 2], fn[f, 3] = x, y, z, o
            alive[f] = True
            seen[f] = -1
            g = h_out[k]
            nb[f, 0] = g
            for j in range(3):
                if fv[g, j] == b and fv[g, (j + 1) % 3] == a:
                    nb[g, j] = f
            h_new[k] = f
        for k in range(n_h):
            f, nxt = h_new[k], h_new[from_vertex[h_b[k]]]
            nb[f, 1] = nxt                           # edge b -> q, the next one's q -> b
            nb[nxt, 2] = f
        for k in range(n_h):
            from_vertex[h_a[k]] = -1

    # faces: adjacent triangles whose far vertices lie within face_tol of the larger one's plane
    ids = np.full(cap, -1, dtype=np.int64)
    n_tri = 0
    for f in range(n_fac):
        if alive[f]:
            ids[f] = n_tri
            n_tri += 1
    if n_tri > len(tri):
        return -1
    parent = np.arange(n_tri)
    area = np.empty(n_tri)
    for f in range(n_fac):
        if alive[f]:
            area[ids[f]] = _plane(p, fv[f, 0], fv[f, 1], fv[f, 2])[4]
    for f in range(n_fac):
        if not alive[f]:
            continue
        for j in range(3):
            g = nb[f, j]
            if g < f:
                continue
            big, small = (f, g) if area[ids[f]] >= area[ids[g]] else (g, f)
            far = -1
            for k in range(3):
                v = fv[small, k]
                if v != fv[big, 0] and v != fv[big, 1] and v != fv[big, 2]:
                    far = v
            d = fn[big, 0] * p[far, 0] + fn[big, 1] * p[far, 1] + fn[big, 2] * p[far, 2] - fn[big, 3]
            if abs(d) <= face_tol:
                ra, rb = ids[f], ids[g]
                while parent[ra] != ra:
                    ra = parent[ra]
                while parent[rb] != rb:
                    rb = parent[rb]
                if ra != rb:
                    parent[max(ra, rb)] = min(ra, rb)
    acc = np.zeros((n_tri, 5))                      # area-weighted normal, offset, area
    for f in range(n_fac):
        if not alive[f]:
            continue
        t = ids[f]
        r = t
        while parent[r] != r:
            r = parent[r]
        parent[t] = r
        w = area[t]
        acc[r, 0] += w * fn[f, 0]
        acc[r, 1] += w * fn[f, 1]
        acc[r, 2] += w * fn[f, 2]
        acc[r, 4] += w
        tri[t, 0], tri[t, 1], tri[t, 2] = fv[f, 0], fv[f, 1], fv[f, 2]
    for r in range(n_tri):
        if parent[r] == r:
            length = np.sqrt(acc[r, 0] ** 2 + acc[r, 1] ** 2 + acc[r, 2] ** 2)
            acc[r, 0] /= length
            acc[r, 1] /= length
            acc[r, 2] /= length
    for t in range(n_tri):
        r = parent[t]
        a, b, c = tri[t, 0], tri[t, 1], tri[t, 2]
        centre = (acc[r, 0] * (p[a, 0] + p[b, 0] + p[c, 0]) + acc[r, 1] * (p[a, 1] + p[b, 1] + p[c, 1])
                  + acc[r, 2] * (p[a, 2] + p[b, 2] + p[c, 2])) / 3.0
        acc[r, 3] += area[t] * centre
    for t in range(n_tri):
        r = parent[t]
        eq[t, 0], eq[t, 1], eq[t, 2] = acc[r, 0], acc[r, 1], acc[r, 2]
        eq[t, 3] = acc[r, 3] / acc[r, 4]
        face[t] = r
    return n_tri


@numba.njit(cache=True, nogil=True)
def _small_hulls(vertices, member, member_start, cells, scale, point_tol, face_tol, start_height):
    total = 0
    for c in cells:
        total += max(2 * (member_start[c + 1] - member_start[c]) - 4, 0)
    tris = np.empty((total, 3), dtype=np.int64)
    eqs = np.empty((total, 4))
    tri_cell = np.empty(total, dtype=np.int64)
    status = np.empty(len(cells), dtype=np.int64)
    n_out = 0
    for k in range(len(cells)):
        c = cells[k]
        s, e = member_start[c], member_start[c + 1]
        m = e - s
        p = np.empty((m, 3))
        mean = np.zeros(3)
        for i in range(m):
            for j in range(3):
                mean[j] += vertices[member[s + i], j]
        mean /= max(m, 1)
        for i in range(m):
            for j in range(3):
                p[i, j] = (vertices[member[s + i], j] - mean[j]) / scale
        room = max(2 * m - 4, 0)
        n_tri = _hull(p, point_tol, face_tol, start_height, tris[n_out:n_out + room], eqs[n_out:n_out + room])
        if n_tri < 0:
            status[k] = FAILED
            continue
        status[k] = OK
        for t in range(n_out, n_out + n_tri):
            for j in range(3):
                tris[t, j] = member[s + tris[t, j]]
            # back to absolute coordinates, Qhull's sign: n.x + offset <= 0 inside
            eqs[t, 3] = -(eqs[t, 3] * scale + eqs[t, 0] * mean[0] + eqs[t, 1] * mean[1] + eqs[t, 2] * mean[2])
            tri_cell[t] = c
        n_out += n_tri
    return status, tri_cell[:n_out], tris[:n_out], eqs[:n_out]


def small_hulls(vertices, member, member_start, cells, scale):
    """Hulls of the point sets ``member[member_start[c]:member_start[c + 1]]`` (ids into
    ``vertices``) of the cells ``cells``. Returns ``(failed (k,) bool, tri_cell (t,), tris (t, 3)
    vertex ids, eqs (t, 4) Qhull-style planes n.x + offset = 0, outward unit n)``: the triangles
    of the cells hulled, by cell in the order of ``cells``; ``failed`` marks those left to Qhull."""
    status, tri_cell, tris, eqs = _small_hulls(np.ascontiguousarray(vertices, dtype=np.float64),
                                               np.asarray(member, dtype=np.int64),
                                               np.asarray(member_start, dtype=np.int64),
                                               np.asarray(cells, dtype=np.int64), float(scale),
                                               POINT_TOLERANCE, FACE_TOLERANCE, START_HEIGHT)
    return status != OK, tri_cell, tris, eqs
