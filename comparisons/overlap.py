"""Overlaps of posed convex polyhedra: the exact penetration depth of every overlapping pair.

Used by the stability suite (penetration per case) and by the report (the largest overlap of a
snapshot: a penalty engine whose grains overlap by several % of their size is not in the rigid
limit the NSCD engine models). Each body is placed by its snapshot centroid and orientation
quaternion (x = R(q) (v - c_sample) + c(t)); the depth of a pair is the separating-axis minimum
over the face normals of both and the cross products of their edges, which for convex polyhedra
is the exact penetration depth (the minimum translation distance; Ericson, Real-Time Collision
Detection, 5.2.1 and 9.3).
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull


# --------------------------------------------------------------------------- body geometry

def polyhedron_mass_properties(vertices):
    """Volume (m^3), centroid (3,) m and inertia (3, 3) about the centroid per unit density (m^5)
    of the convex hull of ``vertices`` (k, 3) float64: a fan of tetrahedra from an interior point,
    each with the second moment (V/20) (sum v v^T + s s^T), s the sum of its 4 corners."""
    vertices = np.asarray(vertices, dtype=np.float64)
    hull = ConvexHull(vertices)
    apex = vertices.mean(axis=0)
    tri = vertices[hull.simplices] - apex                     # (m, 3, 3)
    vol = np.abs(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2]))) / 6.0
    volume = vol.sum()
    centroid_rel = (vol[:, None] * tri.sum(axis=1) / 4.0).sum(axis=0) / volume
    corner_sum = tri.sum(axis=1)
    second = (np.einsum("m,mki,mkj->ij", vol, tri, tri)
              + np.einsum("m,mi,mj->ij", vol, corner_sum, corner_sum)) / 20.0
    second -= volume * np.outer(centroid_rel, centroid_rel)
    inertia = np.trace(second) * np.eye(3) - second
    return volume, apex + centroid_rel, inertia


def _unique_directions(vectors, decimals=9):
    """Unit directions of ``vectors`` (k, 3), duplicates and opposite pairs removed."""
    norm = np.linalg.norm(vectors, axis=1)
    vectors = vectors[norm > 0] / norm[norm > 0, None]
    # Fold v and -v together: make the first clearly non-zero component positive.
    lead = np.argmax(np.abs(vectors) > 1e-9, axis=1)
    sign = np.sign(vectors[np.arange(len(vectors)), lead])
    vectors = vectors * sign[:, None]
    _, keep = np.unique(np.round(vectors, decimals), axis=0, return_index=True)
    return vectors[np.sort(keep)]


class BodyGeometry:
    """Per-body geometry in the sample pose, relative to each body's sample centroid.

    ``local[i]`` (k, 3) vertices, ``normals[i]`` face normals, ``edges[i]`` edge directions
    (triangulation diagonals included: extra separating axes never change the SAT minimum),
    ``inertia[i]`` (3, 3) per unit density, ``volume`` (n_body,), ``size`` (n_body,) = volume^(1/3).
    """

    def __init__(self, sample):
        self.sample = sample
        self.local, self.normals, self.edges = [], [], []
        self.inertia = np.zeros((sample.n_body, 3, 3))
        self.volume = np.zeros(sample.n_body)
        for i in range(sample.n_body):
            v = sample.body_vertices(i)
            hull = ConvexHull(v)
            vol, _, inertia = polyhedron_mass_properties(v)
            self.volume[i], self.inertia[i] = vol, inertia
            self.local.append(v - sample.centroid[i])
            self.normals.append(_unique_directions(hull.equations[:, :3]))
            tri = v[hull.simplices]
            self.edges.append(_unique_directions(np.concatenate(
                [tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 1], tri[:, 0] - tri[:, 2]])))
        self.size = np.cbrt(self.volume)


def quaternion_matrices(q):
    """(n, 3, 3) rotation matrices of unit quaternions ``q`` (n, 4) as (w, x, y, z)."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=-1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=-1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1),
    ], axis=1)


def sat_depth(va, na, ea, vb, nb, eb):
    """Penetration depth (m; < 0 when separated) of two convex polyhedra and its axis kind.

    ``va`` (ka, 3), ``vb`` (kb, 3): world vertices; ``na``, ``nb``: world face normals; ``ea``,
    ``eb``: world edge directions. Returns ``(depth, kind)``, kind in "face A", "face B", "edge-edge".
    """
    cross = np.cross(ea[:, None, :], eb[None, :, :]).reshape(-1, 3)
    norm = np.linalg.norm(cross, axis=1)
    # Near-parallel edges give a cross product of no direction; their plane is a face normal anyway.
    cross = cross[norm > 1e-9] / norm[norm > 1e-9, None]
    axes = np.concatenate([na, nb, cross])
    pa, pb = va @ axes.T, vb @ axes.T
    overlap = np.minimum(pa.max(0) - pb.min(0), pb.max(0) - pa.min(0))
    k = int(np.argmin(overlap))
    kind = "face A" if k < len(na) else "face B" if k < len(na) + len(nb) else "edge-edge"
    return float(overlap[k]), kind


def box_pairs(lo, hi, offset):
    """Pairs (i, j), i < j, whose boxes ``[lo, hi]`` (n, 3) overlap when j is moved by ``offset``.

    Sweep and prune on x (sorted box starts, one binary search per box): O(n log n + pairs), so
    the 27,000 grains of the paper's sample cost seconds, not an n x n matrix.
    """
    n = len(lo)
    lo_b, hi_b = lo + offset, hi + offset
    order = np.argsort(lo_b[:, 0], kind="stable")
    starts = lo_b[order, 0]
    width = float((hi[:, 0] - lo[:, 0]).max()) if n else 0.0
    out = []
    for i in range(n):
        # moved boxes j starting within one box width before box i, and before it ends
        first = np.searchsorted(starts, lo[i, 0] - width, side="left")
        stop = np.searchsorted(starts, hi[i, 0], side="right")
        cand = order[first:stop]
        cand = cand[cand > i]
        keep = np.all((lo[i] <= hi_b[cand]) & (lo_b[cand] <= hi[i]), axis=1)
        out.extend((i, int(j)) for j in cand[keep])
    return out


def penetrations(geometry, position, orientation, skip_pair):
    """Penetration depth of every overlapping pair at one pose.

    ``position`` (n_body, 3) m (unwrapped centroids), ``orientation`` (n_body, 4) quaternions from
    the sample pose; ``skip_pair(i, j)`` -> bool. Returns a list of (depth m, i, j, kind), depth > 0.
    """
    sample = geometry.sample
    n = sample.n_body
    rot = quaternion_matrices(orientation)
    period = np.array([sample.lx if sample.periodic_x else 0.0, sample.ly if sample.periodic_y else 0.0, 0.0])
    centre = np.asarray(position, dtype=np.float64).copy()
    for axis in (0, 1):
        if period[axis] > 0:
            centre[:, axis] -= np.floor(centre[:, axis] / period[axis]) * period[axis]
    world = [geometry.local[i] @ rot[i].T + centre[i] for i in range(n)]
    lo = np.array([w.min(0) for w in world])
    hi = np.array([w.max(0) for w in world])
    shifts = [np.array([sx, sy, 0.0]) for sx in ((-1, 0, 1) if period[0] else (0,))
              for sy in ((-1, 0, 1) if period[1] else (0,))]
    found = []
    for s in shifts:
        offset = s * period
        for i, j in box_pairs(lo, hi, offset):
            if skip_pair(i, j):
                continue
            depth, kind = sat_depth(world[i], geometry.normals[i] @ rot[i].T, geometry.edges[i] @ rot[i].T,
                                    world[j] + offset, geometry.normals[j] @ rot[j].T,
                                    geometry.edges[j] @ rot[j].T)
            if depth > 0:
                found.append((depth, int(i), int(j), kind))
    return found
