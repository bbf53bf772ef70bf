"""The project's contact step inside the YADE loop: friction, damping, cohesion and torques.

YADE 2023.02a gives the elastic normal force of each polyhedra pair (volumetric law, with
``frictionAngle = 0`` so that its shared shear force, fault 1, stays zero); this module adds, per
interaction and vectorised over all of them:

- normal damping, implicit (:func:`solve_damping`);
- Coulomb friction with an incremental tangential spring, capped by ``mu`` times the total
  repulsive normal force, elastic plus viscous (:func:`friction_forces`);
- cohesion, a constant attraction while the pair is in contact, kept across a zero-gap touch
  (:func:`cohesion_state`), or (``yade.cohesion_bond = "tensile"``) a tensile bond
  (:func:`tensile_bond`);
- torques with the lever arm of the periodic image (fault 2), and the correction of the torque
  YADE's law puts on the image side of a pair through the periodic boundary.

Conventions. Contact k joins side A (YADE's ``id1``) and side B (``id2``, displaced by the
periodic ``shift``). ``normal`` points from A to B. Forces are the force ON B (A gets the
opposite). Unit arrays are padded with one zero row at the end so that index -1 (a fixed body)
reads zero velocity and zero inverse mass.
"""
from __future__ import annotations

import itertools
import math

import numpy as np

# Conjugate gradients on the damping system (I + dt M^-1/2 J^T C J M^-1/2, eigenvalues >= 1,
# started from the undamped velocities): relative residual and sweep limit.
DAMPING_TOLERANCE = 1e-6
DAMPING_MAX_ITERATIONS = 100


def cross(a, b):
    """Row-wise cross product of (m, 3) arrays (np.cross costs ~30 us of axis handling per call)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def dot(a, b):
    """Row-wise dot product of (m, 3) arrays."""
    return a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1] + a[:, 2] * b[:, 2]


def contact_velocity(vel, angvel, unit, lever):
    """Velocity of the material point at the contact, (m, 3) m/s.

    vel, angvel : (n_unit + 1, 3) float64, m/s and rad/s (last row zero)
    unit : (m,) int64, unit index (-1 = fixed); lever : (m, 3) m, contact point minus unit centre
    """
    return vel[unit] + cross(angvel[unit], lever)


def apply_jacobian_transpose(force_b, unit_a, unit_b, lever_a, lever_b, n_pad):
    """Generalised forces on the units from forces on B (and their opposites on A).

    force_b : (m, 3) N. Returns (force, torque), each (n_pad, 3); row -1 collects fixed bodies.
    """
    force = np.zeros((n_pad, 3))
    torque = np.zeros((n_pad, 3))
    np.add.at(force, unit_b, force_b)
    np.add.at(force, unit_a, -force_b)
    np.add.at(torque, unit_b, cross(lever_b, force_b))
    np.add.at(torque, unit_a, -cross(lever_a, force_b))
    force[-1] = 0.0
    torque[-1] = 0.0
    return force, torque


def _matrix_sqrt(sym):
    """(n, 3, 3) square roots and pseudo-inverse square roots of symmetric PSD 3x3 matrices."""
    eigval, eigvec = np.linalg.eigh(sym)
    eigval = np.maximum(eigval, 0.0)
    root = np.sqrt(eigval)
    inv_root = np.divide(1.0, root, out=np.zeros_like(root), where=root > 0)
    def rebuild(d):
        return np.einsum("uij,uj,ukj->uik", eigvec, d, eigvec)
    return rebuild(root), rebuild(inv_root), rebuild((root > 0).astype(np.float64))


def solve_damping(c_normal, c_tangent, normal, unit_a, unit_b, lever_a, lever_b, vel_free, angvel_free,
                  inv_mass, inv_inertia, dt):
    """Viscous contact forces integrated implicitly (backward Euler over all contacts at once).

    Each contact k has a dashpot ``C_k = c_n n n^T + c_t (I - n n^T)`` on the relative velocity
    of its two material points, taken at the END of the step: the unit velocities solve
    ``(M + dt J^T C J) v = M v_free`` and the forces are ``lam = -C J v``. The dashpots then cannot
    overshoot however stiff they are, so the time step stays the elastic one, and a heavy body on
    light ones is damped in its collective mode too (a per-contact explicit dashpot sees only the
    light masses). Solved in the velocity space (symmetrised with M^-1/2, blocked DOFs keep their
    velocity) by conjugate gradients: unlike the contact-space form, self-equilibrated
    combinations of contact forces (a body held by more contacts than it has DOFs) get no
    spurious part there.

    c_normal : (m,) N s/m, > 0 for damped contacts (others get no force)
    c_tangent : (m,) N s/m; 0 = no tangential dashpot (a sliding contact: Coulomb holds it)
    normal : (m, 3); lever_a, lever_b : (m, 3) m, contact point minus the unit centres
    vel_free, angvel_free : (n_pad, 3), unit velocities after this step's other forces
    inv_mass : (n_pad, 3) 1/kg per translational DOF (0 where blocked or fixed)
    inv_inertia : (n_pad, 3, 3) 1/(kg m^2), world frame (0 rows/columns where blocked)
    Returns (lam (m, 3) N on B, iterations).
    """
    m = len(c_normal)
    lam = np.zeros((m, 3))
    idx = np.flatnonzero(c_normal > 0)
    if len(idx) == 0:
        return lam, 0
    n, ua, ub, ra, rb = normal[idx], unit_a[idx], unit_b[idx], lever_a[idx], lever_b[idx]
    cn, ct = c_normal[idx], c_tangent[idx]
    n_pad = len(inv_mass)
    sqrt_inv_m = np.sqrt(inv_mass)
    free_v = inv_mass > 0
    root_m = np.divide(1.0, sqrt_inv_m, out=np.zeros_like(sqrt_inv_m), where=free_v)
    sqrt_inv_i, root_i, free_w = _matrix_sqrt(inv_inertia)

    def rot(mat, w):
        return np.einsum("uij,uj->ui", mat, w)

    def dashpot(v, w):
        """-C J (v, w): the dashpot forces for unit velocities (v, w)."""
        rel = contact_velocity(v, w, ub, rb) - contact_velocity(v, w, ua, ra)
        rel_n = dot(rel, n)[:, None] * n
        return -(cn[:, None] * rel_n + ct[:, None] * (rel - rel_n))

    # Blocked DOFs keep v_free; the free ones are y = M^1/2 v.
    v_blk = np.where(free_v, 0.0, vel_free)
    w_blk = angvel_free - rot(free_w, angvel_free)

    def generalised(force):
        f, t = apply_jacobian_transpose(force, ua, ub, ra, rb, n_pad)
        return sqrt_inv_m * f, rot(sqrt_inv_i, t)

    def operator(yv, yw):
        gv, gw = generalised(-dashpot(sqrt_inv_m * yv, rot(sqrt_inv_i, yw)))
        return yv + dt * gv, yw + dt * gw

    bv0, bw0 = generalised(dashpot(v_blk, w_blk))
    bv = root_m * vel_free + dt * bv0
    bw = rot(root_i, angvel_free) + dt * bw0
    yv, yw = root_m * vel_free, rot(root_i, angvel_free)
    av, aw = operator(yv, yw)
    rv, rw = bv - av, bw - aw
    pv, pw = rv.copy(), rw.copy()
    rr = float(np.sum(rv * rv) + np.sum(rw * rw))
    norm_b = math.sqrt(float(np.sum(bv * bv) + np.sum(bw * bw)))
    it = 0
    while it < DAMPING_MAX_ITERATIONS and math.sqrt(rr) > DAMPING_TOLERANCE * norm_b:
        av, aw = operator(pv, pw)
        alpha = rr / float(np.sum(pv * av) + np.sum(pw * aw))
        yv += alpha * pv
        yw += alpha * pw
        rv -= alpha * av
        rw -= alpha * aw
        rr_new = float(np.sum(rv * rv) + np.sum(rw * rw))
        pv = rv + (rr_new / rr) * pv
        pw = rw + (rr_new / rr) * pw
        rr = rr_new
        it += 1
    lam[idx] = dashpot(sqrt_inv_m * yv + v_blk, rot(sqrt_inv_i, yw) + w_blk)
    return lam, it


def friction_forces(ft_prev, normal, v_rel, kt, cap, dt, viscous_tangent):
    """Coulomb friction: an incremental tangential spring plus the tangential dashpot, capped.

    ft_prev : (m, 3) N, last step's spring force (zero for a new contact), rotated here into the
    current tangent plane with its magnitude kept; v_rel : (m, 3) m/s, velocity of B's material
    point relative to A's; kt : (m,) N/m; cap : (m,) N, mu times the total repulsive normal force
    (elastic + viscous); viscous_tangent : (m, 3) N, the tangential part of the dashpot force.
    The tangential force is spring + dashpot, cut to |ft| <= cap; while it slips the spring holds
    the cut force. Returns (spring (m, 3), tangential force on B (m, 3)), N.
    """
    old_norm = np.linalg.norm(ft_prev, axis=1)
    ft = ft_prev - dot(ft_prev, normal)[:, None] * normal
    new_norm = np.linalg.norm(ft, axis=1)
    scale = np.divide(old_norm, new_norm, out=np.zeros_like(old_norm), where=new_norm > 0)
    ft *= scale[:, None]
    vt = v_rel - dot(v_rel, normal)[:, None] * normal
    ft -= (kt * dt)[:, None] * vt
    total = ft + viscous_tangent
    norm = np.linalg.norm(total, axis=1)
    slip = norm > cap
    ratio = np.divide(cap, norm, out=np.zeros_like(norm), where=slip)
    total[slip] *= ratio[slip, None]
    ft[slip] = total[slip]
    return ft, total


def cohesion_state(in_contact, touched_prev, gap_prev, v_normal, dt, gap_tolerance):
    """Which pairs carry cohesion this step.

    A pair carries cohesion while it overlaps, and also while it touches at zero overlap after
    having overlapped (YADE reports no volume there, fault 3's "no interaction at zero overlap");
    the gap opened since the last overlap is integrated from the normal relative velocity, and
    the pair lets go once that gap exceeds ``gap_tolerance`` (m).
    Returns (touched (m,) bool: carries cohesion, gap (m,) m).
    """
    gap = np.where(in_contact, 0.0, gap_prev + v_normal * dt)
    touched = in_contact | (touched_prev & (gap <= gap_tolerance))
    return touched, np.where(touched, np.maximum(gap, 0.0), 0.0)


def tensile_bond(strength, kn, gap, in_contact):
    """``yade.cohesion_bond = "tensile"``: the pull of each bond and which bonds break this step.

    A bond of strength ``strength`` (m,) N (cohesion x its contact points; 0 = no bond) pulls only
    across the gap its pair has opened, ``kn gap`` (kn (m,) N/m, gap (m,) m >= 0), and breaks when
    that would exceed its strength; while the pair overlaps it pulls not at all (its cohesion
    raises the friction cap instead, as the NSCD law's mu (r_N + c) does). In the rigid limit
    (kn -> inf) the net normal force of a touching pair is any value >= -strength at zero gap: the
    NSCD engine's law, without the "prestress" bond's overlap of strength / kn at rest.
    Returns (pull (m,) N >= 0, broken (m,) bool).
    """
    pull = np.where(in_contact, 0.0, kn * gap)
    broken = (strength > 0) & ~in_contact & (pull > strength)
    return np.where(broken | (strength <= 0), 0.0, np.minimum(pull, strength)), broken


# Contact points of one pair as the NSCD narrow phase keeps them (solver/narrowphase.py): at most
# this many, the vertices of the clipped contact polygon reduced to 4.
MAX_CONTACT_POINTS = 4
# Vertices within this fraction of the smaller body size of a body's extreme plane along the
# normal form its contact feature: the NSCD engine's default alert distance (5% of the smallest
# grain), within which it keeps clipped points.
FEATURE_TOLERANCE = 0.05


def _hull_2d(points, tolerance):
    """Convex hull of (k, 2) points, counter-clockwise, vertices closer than ``tolerance`` merged.

    Returns (h, 2): one row for a point, two for a segment, three or more for a polygon.
    """
    order = np.lexsort((points[:, 1], points[:, 0]))
    pts = points[order]

    def half(seq):
        chain = []
        for p in seq:
            while len(chain) >= 2:
                a, b = chain[-2], chain[-1]
                turn = (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])
                # drop b when a-b-p turns clockwise or b is within tolerance of the line a-p
                if turn <= tolerance * math.hypot(p[0] - a[0], p[1] - a[1]):
                    chain.pop()
                else:
                    break
            chain.append(p)
        return chain

    lower, upper = half(pts), half(pts[::-1])
    hull = np.array(lower[:-1] + upper[:-1]) if len(pts) > 1 else pts
    if len(hull) == 0 or np.ptp(pts, axis=0).max() <= tolerance:
        return pts[:1]
    if len(hull) < 3:
        far = np.argmax(np.linalg.norm(pts - pts[0], axis=1))
        near = np.argmax(np.linalg.norm(pts - pts[far], axis=1))
        return pts[[near, far]]
    return hull


def _clip_polygon(subject, clip):
    """Sutherland-Hodgman: the part of ``subject`` (k, 2), a convex polygon (k >= 3) or a segment
    (k = 2), inside the convex counter-clockwise polygon ``clip``. Returns (j, 2)."""
    out = subject
    for i in range(len(clip)):
        if len(out) == 0:
            break
        a, edge = clip[i], clip[(i + 1) % len(clip)] - clip[i]
        side = edge[0] * (out[:, 1] - a[1]) - edge[1] * (out[:, 0] - a[0])   # >= 0: inside
        # a polygon's edges close the loop; a segment has its one edge
        edges = range(len(out)) if len(out) > 2 else range(len(out) - 1)
        kept = [out[0]] if len(out) <= 2 and side[0] >= 0 else []
        for k in edges:
            j = (k + 1) % len(out)
            if (side[k] >= 0) != (side[j] >= 0):
                kept.append(out[k] + (out[j] - out[k]) * (side[k] / (side[k] - side[j])))
            if side[j] >= 0 and (len(out) > 2 or j > 0):
                kept.append(out[j])
        out = np.array(kept).reshape(-1, 2)
    return out


def face_normals(vertices, tolerance):
    """(f, 3) outward unit normals of the faces of the convex hull of ``vertices`` (k, 3).

    Brute force over vertex triples (k is a few tens for a Voronoi cell; run once per bond): a
    triple spans a face when every vertex lies within ``tolerance`` (m) on one side of its plane.
    Duplicates (several triples of one face) are merged.
    """
    k = len(vertices)
    if k < 4:
        return np.zeros((0, 3))
    i, j, l = np.array(list(itertools.combinations(range(k), 3))).T
    n = np.cross(vertices[j] - vertices[i], vertices[l] - vertices[i])
    length = np.linalg.norm(n, axis=1)
    ok = length > 1e-12 * float(np.ptp(vertices, axis=0).max()) ** 2
    n, i = n[ok] / length[ok, None], i[ok]
    height = vertices @ n.T - np.einsum("ij,ij->i", vertices[i], n)[None, :]
    out = np.concatenate([n[np.all(height <= tolerance, axis=0)], -n[np.all(height >= -tolerance, axis=0)]])
    _, keep = np.unique(np.round(out, 6), axis=0, return_index=True)
    return out[np.sort(keep)]


def contact_normal(vertices_a, vertices_b, hint, tolerance):
    """Unit normal (3,) from A to B of two touching or overlapping convex bodies.

    YADE gives a normal only where the bodies overlap; at zero overlap (a tessellation's shared
    faces, where cohesive bonds start) it leaves the line between the centres, which for a slab
    on several blocks is far from the shared face's normal. Here: of ``hint`` and the face
    normals of both bodies (A's outward, B's inward), the direction of least penetration
    ``max(a . n) - min(b . n)`` (the separating-axis depth; a face of one body is the contact
    plane of a face or vertex contact). A face axis wins ties within ``tolerance`` (m), as in the
    NSCD narrow phase, where two cells sharing an edge have no edge axis (parallel edges) and
    their face contact is dropped; ``hint`` is kept where every face axis is deeper (edge-edge).
    """
    hint = np.asarray(hint, dtype=np.float64) / np.linalg.norm(hint)
    axes = np.concatenate([face_normals(vertices_a, tolerance), -face_normals(vertices_b, tolerance)])
    if len(axes) == 0:
        return hint
    depth = (vertices_a @ axes.T).max(axis=0) - (vertices_b @ axes.T).min(axis=0)
    depth_hint = float((vertices_a @ hint).max() - (vertices_b @ hint).min())
    best = int(np.argmin(depth))
    return axes[best] if depth[best] <= depth_hint + tolerance else hint


def _reduce_points(points):
    """Keep ``MAX_CONTACT_POINTS`` of (k, 2) polygon vertices as the NSCD narrow phase does
    (solver/narrowphase.py ``_reduce_points``, all gaps equal here): the first, the farthest from
    it, then the two that add the largest triangle areas on either side of that diagonal."""
    if len(points) <= MAX_CONTACT_POINTS:
        return points
    i2 = int(np.argmax(np.sum((points - points[0]) ** 2, axis=1)))
    g, r = points[i2] - points[0], points - points[0]
    area = g[0] * r[:, 1] - g[1] * r[:, 0]
    keep = [0, i2] + [int(i) for i in (np.argmax(area), np.argmin(area)) if abs(area[i]) > 0]
    return points[keep]


def contact_points(vertices_a, vertices_b, normal, tolerance):
    """The contact points the NSCD engine would give this pair, (k, 3) m with k = 0 to 4.

    vertices_a, vertices_b : (k, 3) m, world coordinates of the two convex bodies (B with its
    periodic shift); normal : (3,) unit, from A to B; tolerance : m, the feature thickness
    (``FEATURE_TOLERANCE`` x the smaller body size).
    The contact feature of A is its vertices within ``tolerance`` of its farthest plane along
    ``normal``, that of B within ``tolerance`` of its nearest; each is a vertex, an edge or a
    face. Projected on the tangent plane, the two features intersect in a point, a segment or a
    polygon: 1 point (vertex-face, edge-edge: where the vertex or the edges' crossing is), 2
    (edge-face: the clipped edge's ends) or the polygon's vertices, reduced to
    ``MAX_CONTACT_POINTS`` as the NSCD narrow phase reduces its clipped polygon; none for two
    faces that meet only along an edge or at a corner, or not at all (no NSCD contact). Points
    lie midway between the two features' planes.
    """
    n = normal / np.linalg.norm(normal)
    helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(n, helper)
    u /= np.linalg.norm(u)
    basis = np.stack([u, np.cross(n, u)], axis=1)
    height_a, height_b = vertices_a @ n, vertices_b @ n
    near_a = height_a >= height_a.max() - tolerance
    near_b = height_b <= height_b.min() + tolerance
    feature_a, feature_b = vertices_a[near_a] @ basis, vertices_b[near_b] @ basis
    mid = 0.5 * (float(np.mean(height_a[near_a])) + float(np.mean(height_b[near_b])))

    def lift(points_2d):
        return points_2d @ basis.T + mid * n

    # merge what the narrow phase could not tell apart (a thousandth of the feature tolerance)
    merge = 1e-3 * tolerance
    hull_a, hull_b = _hull_2d(feature_a, merge), _hull_2d(feature_b, merge)
    if len(hull_a) < len(hull_b):
        hull_a, hull_b = hull_b, hull_a
    if len(hull_b) == 1:
        # a vertex against anything: the vertex
        return lift(hull_b)
    if len(hull_a) < 3:
        # edge against edge: where they cross (or the middle of their closest parts)
        return lift(_segment_crossing(hull_a, hull_b)[None, :])
    points = _clip_polygon(hull_b, hull_a)
    both_faces = len(hull_b) >= 3
    if len(points) == 0:
        return np.zeros((0, 3)) if both_faces else lift(hull_b.mean(axis=0)[None, :])
    shared = _hull_2d(points, merge)
    if both_faces and len(shared) < 3:
        # two faces meeting along an edge or at a corner only (tessellation cells that share an
        # edge): the NSCD narrow phase drops such a face contact (THIN_POLYGON), so no bond here
        return np.zeros((0, 3))
    return lift(_reduce_points(shared))


def _segment_crossing(s, t):
    """(2,) the crossing of 2D segments s and t (2, 2), or the midpoint of their closest points
    when they do not cross (parallel or apart)."""
    d, e, w = s[1] - s[0], t[1] - t[0], t[0] - s[0]
    den = d[0] * e[1] - d[1] * e[0]
    if abs(den) > 1e-12 * (d @ d) ** 0.5 * (e @ e) ** 0.5:
        a = (w[0] * e[1] - w[1] * e[0]) / den
        b = (w[0] * d[1] - w[1] * d[0]) / den
        if 0.0 <= a <= 1.0 and 0.0 <= b <= 1.0:
            return s[0] + a * d
    best, pair = np.inf, None
    for points, seg in ((s, t), (t, s)):
        q = seg[1] - seg[0]
        for p in points:
            x = seg[0] + q * min(1.0, max(0.0, float((p - seg[0]) @ q) / max(float(q @ q), 1e-300)))
            dist = float((p - x) @ (p - x))
            if dist < best:
                best, pair = dist, 0.5 * (p + x)
    return pair


def contact_point_count(vertices_a, vertices_b, normal, tolerance):
    """How many contact points the NSCD engine would give this pair: 0 to 4 (issue 3, cohesion);
    the length of :func:`contact_points`."""
    return len(contact_points(vertices_a, vertices_b, normal, tolerance))


def segment_indices(starts, counts):
    """Flat indices of the segments [starts[k], starts[k] + counts[k]) one after another, and the
    segment of each, both (sum(counts),) int64."""
    total = int(counts.sum())
    seg = np.repeat(np.arange(len(counts)), counts)
    first = np.cumsum(counts) - counts
    return starts[seg] + (np.arange(total) - first[seg]), seg


def overlap_thickness(plane_normal, plane_offset, plane_start, plane_count, rot, pos, body_a, body_b,
                      shift, point, normal):
    """Thickness of the overlap of each contact along its normal through its contact point, m (m,).

    plane_normal (P, 3), plane_offset (P,) : every body's face planes in its own frame
    (``n . x <= d`` inside), body i's rows ``plane_start[i]:plane_start[i] + plane_count[i]``;
    rot (n_body, 3, 3), pos (n_body, 3) m : where the bodies are; body_a, body_b (m,) int64; shift
    (m, 3) m, B's periodic image; point (m, 3) m, inside both bodies (YADE's contact point, the
    overlap's centroid); normal (m, 3) unit, from A to B.
    The line through the point along the normal leaves A at ``t_A`` ahead and B at ``t_B`` behind:
    the overlap is ``t_A + t_B`` thick there (a face pressed on a face: its penetration; a cube's
    edge over a step of the floor: the step's height). ``inf`` where no plane faces that way.
    """
    m = len(body_a)
    total = np.zeros(m)
    for body, direction, offset in ((body_a, 1.0, np.zeros((m, 3))), (body_b, -1.0, shift)):
        idx, seg = segment_indices(plane_start[body], plane_count[body])
        b = body[seg]
        n_world = np.einsum("pij,pj->pi", rot[b], plane_normal[idx])
        d_world = plane_offset[idx] + dot(n_world, pos[b] + offset[seg])
        facing = direction * dot(n_world, normal[seg])
        t = np.where(facing > 1e-9, (d_world - dot(n_world, point[seg])) / np.maximum(facing, 1e-9), np.inf)
        total += np.minimum.reduceat(t, np.cumsum(plane_count[body]) - plane_count[body])
    return total


def face_planes(vertices, triangles):
    """(normals (t, 3), offsets (t,)) of a convex body's surface triangles, ``n . x <= d`` inside.

    vertices : (k, 3); triangles : (t, 3) int vertex indices (YADE's ``GetSurfaceTriangulation``),
    oriented either way: each normal is turned to point away from the vertices' mean.
    """
    p0, p1, p2 = (vertices[triangles[:, i]] for i in range(3))
    n = cross(p1 - p0, p2 - p0)
    n /= np.linalg.norm(n, axis=1)[:, None]
    outward = dot(n, p0 - vertices.mean(axis=0)) >= 0
    n[~outward] *= -1.0
    return n, dot(n, p0)
