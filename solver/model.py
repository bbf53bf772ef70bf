"""The static model of a scene: bodies, their convex parts and geometry, built once.

A *shape* is one convex polyhedron of the sample (one sample body, in sample order). A *body* is
what moves: a `free` group gives one body per shape; a `rigid` or `fixed` group gives ONE body
made of all its shapes (the union's mass and inertia). Every array is named
``<entity>_<attribute>``; ragged data are CSR (``<entity>_<item>_start``, length n + 1).

Geometry is stored in the body frame: origin at the body's centre of mass, axes along its
principal axes of inertia, so that the world pose of a body is (position, quaternion) and its
inertia tensor is diagonal in the body frame. Face vertex loops are counter-clockwise seen from
outside (right-hand rule about the outward normal), which the narrow phase's clipping relies on.

Mass properties follow the divergence theorem on a tetrahedral decomposition (the canonical
tetrahedron's second moment, e.g. Tonon, J. Math. Stat. 1 (2005); the method of trimesh's
``inertia.py``): second moment ``C = sum_tet det(A) A S A^T`` with ``S = (1 + I)/120``, inertia
``J = trace(C) I - C``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull

from tribogen.formats import DOFS, FormatError

# Faces of one hull whose unit normals differ by less than this (1 - cos) are one polygon: the
# generator's faces are planar to round-off, and slivers thinner than this are merged.
COPLANAR_COS_TOLERANCE = 1e-9

DOF_DYNAMIC, DOF_BLOCKED, DOF_IMPOSED = 0, 1, 2


@dataclass
class ShapeGeometry:
    """One convex polyhedron in some frame: hull vertices, polygon faces, edges.

    vertices : (nv, 3) float64, m. face_normal : (nf, 3) unit outward. face_offset : (nf,) m,
    plane ``n . x = d``. face_loops : list of (k,) int arrays, CCW about the normal.
    edges : (ne, 2) int, vertex indices. edge_faces : (ne, 2) int, the two faces of each edge.
    """

    vertices: np.ndarray
    face_normal: np.ndarray
    face_offset: np.ndarray
    face_loops: list
    edges: np.ndarray
    edge_faces: np.ndarray


def convex_geometry(points, where="shape"):
    """Convex hull of ``points`` (k, 3) as a :class:`ShapeGeometry` with merged polygon faces."""
    points = np.asarray(points, dtype=np.float64)
    try:
        hull = ConvexHull(points)
    except Exception as exc:  # qhull raises its own error type for flat or degenerate input
        raise ValueError(f"{where}: not a 3-D convex polyhedron ({exc.__class__.__name__})") from None
    keep = hull.vertices
    renumber = -np.ones(len(points), dtype=np.int64)
    renumber[keep] = np.arange(len(keep))
    vertices = points[keep]
    scale = np.ptp(vertices, axis=0).max()
    # coplanar triangles merge into the face of the first triangle of their plane, in hull order
    # (each triangle compared with the faces' first triangles, as one greedy pass would do it)
    eq = hull.equations
    normal_all, offset_all = eq[:, :3], -eq[:, 3]
    same = ((1.0 - normal_all @ normal_all.T < COPLANAR_COS_TOLERANCE)
            & (np.abs(offset_all[:, None] - offset_all[None, :]) < 1e-9 * scale)).tolist()
    corners = renumber[hull.simplices].tolist()
    firsts, members = [], []
    for i, row in enumerate(same):
        for k, first in enumerate(firsts):
            if row[first]:
                members[k].update(corners[i])
                break
        else:
            firsts.append(i)
            members.append(set(corners[i]))
    normals = normal_all[firsts]
    # each face's vertices in counter-clockwise order: by angle about the face's vertex mean c,
    # from its lowest-numbered vertex, in the plane's frame (e1, n x e1); all faces at once
    face_of, vertex_of = [], []
    for f, verts in enumerate(members):
        ordered = sorted(verts)
        face_of.extend([f] * len(ordered))
        vertex_of.extend(ordered)
    face_of = np.array(face_of, dtype=np.int64)
    vertex_of = np.array(vertex_of, dtype=np.int64)
    count = np.bincount(face_of, minlength=len(firsts))
    p = vertices[vertex_of]
    c = np.stack([np.bincount(face_of, p[:, k], len(firsts)) for k in range(3)], axis=1)
    c /= count[:, None]
    ends = np.cumsum(count)
    e1 = p[ends - count] - c
    e1 /= np.sqrt(np.einsum("ij,ij->i", e1, e1))[:, None]
    e2 = np.cross(normals, e1)
    d = p - c[face_of]
    angle = np.arctan2(np.einsum("ij,ij->i", d, e2[face_of]),
                       np.einsum("ij,ij->i", d, e1[face_of]))
    loops = np.split(vertex_of[np.lexsort((angle, face_of))], ends[:-1])
    face_normal = normals
    face_offset = np.einsum("ij,ij->i", face_normal, vertices[[l[0] for l in loops]])
    edge_map = {}
    for f, loop in enumerate(loops):
        ring = loop.tolist()
        for a, b in zip(ring, ring[1:] + ring[:1]):
            edge_map.setdefault((min(a, b), max(a, b)), []).append(f)
    edges, edge_faces = [], []
    for (a, b), faces in edge_map.items():
        if len(faces) != 2:
            raise ValueError(f"{where}: hull edge ({a}, {b}) has {len(faces)} faces")
        edges.append((a, b))
        edge_faces.append(faces)
    return ShapeGeometry(vertices, face_normal, face_offset, loops,
                         np.array(edges, dtype=np.int64), np.array(edge_faces, dtype=np.int64))


def mass_properties(geometry):
    """Volume (m^3), centroid (3,) m, and second moment about the origin (3, 3) m^5 of a hull.

    Each face is a fan of triangles, each triangle with an inner point (the vertices' mean) a
    tetrahedron x = inner + A xi over the canonical one (int xi = 1/24, int xi xi^T = S), all
    tetrahedra summed at once."""
    v = geometry.vertices
    inner = v.mean(axis=0)
    fans = [(loop[0], loop[k], loop[k + 1]) for loop in geometry.face_loops
            for k in range(1, len(loop) - 1)]
    a = v[np.array(fans, dtype=np.int64)] - inner           # (n_tet, 3 corners, 3)
    det = np.einsum("ti,ti->t", a[:, 0], np.cross(a[:, 1], a[:, 2]))
    edge_sum = a.sum(axis=1)
    volume = det.sum() / 6.0
    weighted = det @ edge_sum
    first = (weighted + 4.0 * det.sum() * inner) / 24.0
    # A S A^T = (e e^T + sum_j a_j a_j^T) / 120 with e the sum of A's columns
    second = ((np.einsum("t,ti,tj->ij", det, edge_sum, edge_sum)
               + np.einsum("t,tki,tkj->ij", det, a, a)) / 120.0
              + (np.outer(inner, weighted) + np.outer(weighted, inner)) / 24.0
              + det.sum() * np.outer(inner, inner) / 6.0)
    return volume, first / volume, second


def principal_frame(mass, centroid, second_moment_density):
    """Principal inertia (3,) kg m^2 and rotation (3, 3) (columns = axes, det +1).

    ``second_moment_density`` is density times the second moment about the world origin.
    """
    c = second_moment_density - mass * np.outer(centroid, centroid)
    inertia = np.trace(c) * np.eye(3) - c
    values, axes = np.linalg.eigh(0.5 * (inertia + inertia.T))
    if np.linalg.det(axes) < 0:
        axes[:, 2] *= -1.0
    return values, axes


def quaternion_from_matrix(r):
    """Unit quaternion (w, x, y, z) of a rotation matrix (Shepperd's method)."""
    t = np.trace(r)
    if t > 0:
        s = 2.0 * np.sqrt(t + 1.0)
        q = [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * np.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = [(r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s]
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * np.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = [(r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = [(r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s]
    q = np.array(q)
    return q / np.linalg.norm(q)


@dataclass
class Model:
    """Everything about a scene that does not change during a run (SI units).

    Shapes (n_shape = the sample's n_body, in sample order):
      shape_body (n_shape,) int64; shape_center (n_shape, 3) m, centroid in the body frame;
      shape_radius (n_shape,) m, bounding sphere about shape_center;
      shape_inradius (n_shape,) m, distance from shape_center to the nearest face plane (-inf
      if the centroid is not strictly inside: then it bounds nothing);
      shape_size (n_shape,) m, cube root of the volume;
      shape_vertex_start / shape_face_start / shape_edge_start (n_shape + 1,) int64.
    Geometry (body frame): vertex_local (n_vertex, 3) m; face_normal_local (n_face, 3);
      face_offset_local (n_face,) m; face_vertex_start (n_face + 1,); face_vertex_index (.,)
      global vertex indices, CCW; edge_vertex (n_edge, 2), edge_face (n_edge, 2) global indices.
    Bodies: body_mass (n_body,) kg; body_inertia (n_body, 3) kg m^2 principal;
      body_position0 (n_body, 3) m; body_quaternion0 (n_body, 4) body frame -> world;
      body_group (n_body,) int64; body_dof_mode (n_body, 6) int64 (DOF_DYNAMIC / DOF_BLOCKED /
      DOF_IMPOSED, order x, y, z, rx, ry, rz); body_fixed (n_body,) bool (nothing moves);
      body_initial_velocity (n_body, 6) m/s, rad/s (world).
    Tables: group tables of imposed velocity and applied force, as lists per body:
      body_velocity_tables[b] = {dof_index: table}, body_force_tables[b] likewise.
    """

    n_shape: int
    n_body: int
    shape_body: np.ndarray
    shape_center: np.ndarray
    shape_radius: np.ndarray
    shape_inradius: np.ndarray
    shape_size: np.ndarray
    shape_vertex_start: np.ndarray
    shape_face_start: np.ndarray
    shape_edge_start: np.ndarray
    vertex_local: np.ndarray
    face_normal_local: np.ndarray
    face_offset_local: np.ndarray
    face_vertex_start: np.ndarray
    face_vertex_index: np.ndarray
    edge_vertex: np.ndarray
    edge_face: np.ndarray
    body_mass: np.ndarray
    body_inertia: np.ndarray
    body_position0: np.ndarray
    body_quaternion0: np.ndarray
    body_group: np.ndarray
    body_dof_mode: np.ndarray
    body_fixed: np.ndarray
    body_initial_velocity: np.ndarray
    body_velocity_tables: list
    body_force_tables: list
    group_names: dict              # id -> name
    lx: float
    ly: float
    periodic_x: bool
    periodic_y: bool
    max_face_vertices: int
    max_shape_vertices: int
    max_shape_faces: int

    def body_of_group(self, name):
        """The body index of a rigid or fixed group (one body), by group name."""
        gid = [g for g, n in self.group_names.items() if n == name][0]
        bodies = np.flatnonzero(self.body_group == gid)
        return int(bodies[0]) if len(bodies) == 1 else bodies


def build_model(scene, sample, scene_path="<scene>"):
    """Build the :class:`Model` of a resolved scene (``formats.load_scene``) and its sample."""
    geometries = []
    for i in range(sample.n_body):
        try:
            geometries.append(convex_geometry(sample.body_vertices(i), where=f"body {i}"))
        except ValueError as exc:
            raise FormatError(sample.path, "/bodies/vertices", str(exc)) from None
    shape_props = [mass_properties(g) for g in geometries]
    group_names = {gid: name for name, gid in sample.groups.items()}

    # bodies: one per shape of a free group, one per rigid or fixed group
    body_shapes, body_group = [], []
    shape_body = np.empty(sample.n_body, dtype=np.int64)
    order = {}
    for i in range(sample.n_body):
        gid = int(sample.group[i])
        motion = scene["groups"][group_names[gid]]["motion"]
        if motion == "free":
            shape_body[i] = len(body_shapes)
            body_shapes.append([i])
            body_group.append(gid)
        else:
            if gid not in order:
                order[gid] = len(body_shapes)
                body_shapes.append([])
                body_group.append(gid)
            shape_body[i] = order[gid]
            body_shapes[order[gid]].append(i)
    n_body = len(body_shapes)

    body_mass = np.zeros(n_body)
    body_inertia = np.zeros((n_body, 3))
    body_position0 = np.zeros((n_body, 3))
    body_rotation0 = np.zeros((n_body, 3, 3))
    body_dof_mode = np.zeros((n_body, 6), dtype=np.int64)
    body_fixed = np.zeros(n_body, dtype=bool)
    body_v0 = np.zeros((n_body, 6))
    vel_tables, force_tables = [], []
    for b, shapes in enumerate(body_shapes):
        gname = group_names[body_group[b]]
        g = scene["groups"][gname]
        density = g.get("density") or scene["physics"]["density"]
        vols = np.array([shape_props[s][0] for s in shapes])
        cents = np.array([shape_props[s][1] for s in shapes])
        mass = density * vols.sum()
        centroid = (vols[:, None] * cents).sum(axis=0) / vols.sum()
        second = density * sum(shape_props[s][2] for s in shapes)
        inertia, axes = principal_frame(mass, centroid, second)
        body_mass[b], body_inertia[b], body_position0[b], body_rotation0[b] = mass, inertia, centroid, axes
        vt, ft = {}, {}
        if g["motion"] == "fixed":
            body_dof_mode[b] = DOF_BLOCKED
            body_fixed[b] = True
        elif g["motion"] == "rigid":
            for k, dof in enumerate(DOFS):
                if dof in g["blocked"]:
                    body_dof_mode[b, k] = DOF_BLOCKED
                if f"velocity_{dof}" in g:
                    body_dof_mode[b, k] = DOF_IMPOSED
                    vt[k] = g[f"velocity_{dof}"]
                if f"force_{dof}" in g:
                    ft[k] = g[f"force_{dof}"]
        else:
            body_v0[b, :3] = g.get("initial_velocity", [0.0, 0.0, 0.0])
            body_v0[b, 3:] = g.get("initial_angular_velocity", [0.0, 0.0, 0.0])
        vel_tables.append(vt)
        force_tables.append(ft)
        if body_inertia[b].min() <= 0:
            raise FormatError(scene_path, f"groups.{gname}", "a body has a non-positive inertia")

    # geometry in body frames, CSR over shapes
    vertex_local, face_normal, face_offset, face_start, face_index = [], [], [], [0], []
    edge_vertex, edge_face = [], []
    shape_vertex_start, shape_face_start, shape_edge_start = [0], [0], [0]
    shape_center = np.zeros((sample.n_body, 3))
    shape_radius = np.zeros(sample.n_body)
    shape_inradius = np.zeros(sample.n_body)
    for s, geo in enumerate(geometries):
        b = shape_body[s]
        rot, origin = body_rotation0[b], body_position0[b]
        v0, f0 = shape_vertex_start[-1], shape_face_start[-1]
        local = (geo.vertices - origin) @ rot
        normals = geo.face_normal @ rot
        vertex_local.append(local)
        face_normal.append(normals)
        face_offset.append(np.einsum("ij,ij->i", normals, np.array([local[l[0]] for l in geo.face_loops])))
        for loop in geo.face_loops:
            face_index.extend((loop + v0).tolist())
            face_start.append(len(face_index))
        edge_vertex.append(geo.edges + v0)
        edge_face.append(geo.edge_faces + f0)
        shape_vertex_start.append(v0 + len(local))
        shape_face_start.append(f0 + len(geo.face_loops))
        shape_edge_start.append(shape_edge_start[-1] + len(geo.edges))
        shape_center[s] = (shape_props[s][1] - origin) @ rot
        shape_radius[s] = np.linalg.norm(local - shape_center[s], axis=1).max()
        depth = (face_offset[-1] - normals @ shape_center[s]).min()
        shape_inradius[s] = depth if depth > 0.0 else -np.inf

    max_face_vertices = int(np.diff(face_start).max())
    return Model(
        n_shape=sample.n_body, n_body=n_body, shape_body=shape_body, shape_center=shape_center,
        shape_radius=shape_radius, shape_inradius=shape_inradius,
        shape_size=np.cbrt(np.array([p[0] for p in shape_props])),
        shape_vertex_start=np.array(shape_vertex_start, dtype=np.int64),
        shape_face_start=np.array(shape_face_start, dtype=np.int64),
        shape_edge_start=np.array(shape_edge_start, dtype=np.int64),
        vertex_local=np.ascontiguousarray(np.vstack(vertex_local)),
        face_normal_local=np.ascontiguousarray(np.vstack(face_normal)),
        face_offset_local=np.concatenate(face_offset),
        face_vertex_start=np.array(face_start, dtype=np.int64),
        face_vertex_index=np.array(face_index, dtype=np.int64),
        edge_vertex=np.ascontiguousarray(np.vstack(edge_vertex)),
        edge_face=np.ascontiguousarray(np.vstack(edge_face)),
        body_mass=body_mass, body_inertia=body_inertia, body_position0=body_position0,
        body_quaternion0=np.array([quaternion_from_matrix(r) for r in body_rotation0]),
        body_group=np.array(body_group, dtype=np.int64), body_dof_mode=body_dof_mode,
        body_fixed=body_fixed, body_initial_velocity=body_v0,
        body_velocity_tables=vel_tables, body_force_tables=force_tables,
        group_names=group_names, lx=sample.lx, ly=sample.ly,
        periodic_x=sample.periodic_x, periodic_y=sample.periodic_y,
        max_face_vertices=max_face_vertices,
        max_shape_vertices=int(np.diff(shape_vertex_start).max()),
        max_shape_faces=int(np.diff(shape_face_start).max()),
    )
