"""The dynamic state of a run and the kinematic kernels that pose the model's geometry.

:class:`State` holds what changes every step (positions, quaternions, velocities, time) and
nothing else; :func:`pose_geometry` maps the body-frame geometry of :class:`solver.model.Model`
to the world frame for the narrow phase. Quaternions are (w, x, y, z), body frame -> world.
Positions are never folded back into the periodic box (the CONTRACT's snapshots are unwrapped).
"""
from __future__ import annotations

from collections import namedtuple
from dataclasses import dataclass

import numpy as np

from solver.jit import jit


@dataclass
class State:
    """position (n_body, 3) m, centre of mass; quaternion (n_body, 4); velocity (n_body, 6)
    m/s and rad/s, world frame (vx, vy, vz, wx, wy, wz); time s; step (int)."""

    position: np.ndarray
    quaternion: np.ndarray
    velocity: np.ndarray
    time: float = 0.0
    step: int = 0

    @classmethod
    def initial(cls, model):
        return cls(model.body_position0.copy(), model.body_quaternion0.copy(),
                   model.body_initial_velocity.copy())

    def copy(self):
        return State(self.position.copy(), self.quaternion.copy(), self.velocity.copy(),
                     self.time, self.step)


# The posed geometry that the broad and narrow phases read: topology from the model (CSR, global
# indices) and world-frame coordinates refreshed by pose_geometry. A namedtuple so that numba
# kernels take one argument instead of fifteen.
PosedGeometry = namedtuple("PosedGeometry", [
    "shape_vertex_start", "shape_face_start", "shape_edge_start", "shape_body",
    "face_vertex_start", "face_vertex_index", "edge_vertex", "edge_face",
    "vertex", "face_normal", "face_offset", "shape_center", "shape_radius", "shape_inradius",
])


def posed_geometry(model):
    """Allocate the world-frame arrays for ``model`` (filled by :func:`pose_geometry`)."""
    return PosedGeometry(
        model.shape_vertex_start, model.shape_face_start, model.shape_edge_start, model.shape_body,
        model.face_vertex_start, model.face_vertex_index, model.edge_vertex, model.edge_face,
        np.zeros_like(model.vertex_local), np.zeros_like(model.face_normal_local),
        np.zeros_like(model.face_offset_local), np.zeros((model.n_shape, 3)),
        model.shape_radius.copy(), model.shape_inradius.copy())


@jit
def rotation_matrix(q):
    """(3, 3) rotation of the unit quaternion q = (w, x, y, z)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    r = np.empty((3, 3))
    r[0, 0] = 1 - 2 * (y * y + z * z)
    r[0, 1] = 2 * (x * y - w * z)
    r[0, 2] = 2 * (x * z + w * y)
    r[1, 0] = 2 * (x * y + w * z)
    r[1, 1] = 1 - 2 * (x * x + z * z)
    r[1, 2] = 2 * (y * z - w * x)
    r[2, 0] = 2 * (x * z - w * y)
    r[2, 1] = 2 * (y * z + w * x)
    r[2, 2] = 1 - 2 * (x * x + y * y)
    return r


@jit
def pose_geometry(shape_vertex_start, shape_face_start, shape_body, vertex_local,
                  face_normal_local, face_offset_local, shape_center_local,
                  position, quaternion, moving, vertex, face_normal, face_offset, shape_center):
    """World coordinates of every shape whose body has ``moving[b]`` true.

    vertex (n_vertex, 3) m, face_normal (n_face, 3), face_offset (n_face,) m with the plane
    n . x = d, shape_center (n_shape, 3) m: all written in place.
    """
    n_shape = shape_body.shape[0]
    for s in range(n_shape):
        b = shape_body[s]
        if not moving[b]:
            continue
        r = rotation_matrix(quaternion[b])
        p = position[b]
        for k in range(3):
            shape_center[s, k] = p[k] + r[k, 0] * shape_center_local[s, 0] \
                + r[k, 1] * shape_center_local[s, 1] + r[k, 2] * shape_center_local[s, 2]
        for v in range(shape_vertex_start[s], shape_vertex_start[s + 1]):
            for k in range(3):
                vertex[v, k] = p[k] + r[k, 0] * vertex_local[v, 0] + r[k, 1] * vertex_local[v, 1] \
                    + r[k, 2] * vertex_local[v, 2]
        for f in range(shape_face_start[s], shape_face_start[s + 1]):
            for k in range(3):
                face_normal[f, k] = r[k, 0] * face_normal_local[f, 0] \
                    + r[k, 1] * face_normal_local[f, 1] + r[k, 2] * face_normal_local[f, 2]
            face_offset[f] = face_offset_local[f] + face_normal[f, 0] * p[0] \
                + face_normal[f, 1] * p[1] + face_normal[f, 2] * p[2]


def pose(model, state, geometry, moving=None):
    """Refresh ``geometry`` (a :class:`PosedGeometry`) from ``state`` for the moving bodies."""
    if moving is None:
        moving = np.ones(model.n_body, dtype=np.bool_)
    pose_geometry(model.shape_vertex_start, model.shape_face_start, model.shape_body,
                  model.vertex_local, model.face_normal_local, model.face_offset_local,
                  model.shape_center, state.position, state.quaternion, moving,
                  geometry.vertex, geometry.face_normal, geometry.face_offset, geometry.shape_center)


@jit
def quaternion_multiply(a, b):
    """Hamilton product a * b of (w, x, y, z) quaternions."""
    out = np.empty(4)
    out[0] = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3]
    out[1] = a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2]
    out[2] = a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1]
    out[3] = a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0]
    return out


def orientation_from_sample(model, state):
    """(n_body, 4) rotation of each body from its pose in the sample: q(t) * q0^-1."""
    q0 = model.body_quaternion0
    inv0 = q0 * np.array([1.0, -1.0, -1.0, -1.0])
    out = np.empty_like(q0)
    for b in range(model.n_body):
        out[b] = quaternion_multiply(state.quaternion[b], inv0[b])
        if out[b, 0] < 0:
            out[b] = -out[b]
    return out


def shape_kinematics(model, state):
    """Per shape (sample order): centroid (n_shape, 3) m, velocity (n_shape, 3) m/s,
    angular velocity (n_shape, 3) rad/s, orientation from the sample (n_shape, 4)."""
    rot = np.array([rotation_matrix(q) for q in state.quaternion])
    b = model.shape_body
    arm = np.einsum("sij,sj->si", rot[b], model.shape_center)
    omega = state.velocity[b, 3:]
    position = state.position[b] + arm
    velocity = state.velocity[b, :3] + np.cross(omega, arm)
    return position, velocity, omega.copy(), orientation_from_sample(model, state)[b]
