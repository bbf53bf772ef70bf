"""The Moreau-Jean time step (theta method) of Non-Smooth Contact Dynamics.

Moreau (1994), Jean (1999), as LMGC90 runs it for rigid bodies. One step from t to t + h:

1. free velocity   v_free = v^- + h M^-1 (F_ext(t + theta h) - omega x I omega); driven dofs
                   take their imposed value at t + h, blocked ones zero;
2. detect          broad phase (Verlet list, rebuilt when needed) and narrow phase (parallel
                   over pairs) at the configuration of the start of the step: normals n, gaps g,
                   points;
3. frames          local frames (n, t1, t2), H_a, H_b, the offsets w and the laws' parameters;
4. warm start      each point takes the impulse of the nearest point of the same pair last step;
5. solve           nonlinear Gauss-Seidel (``solver.nlgs.solve_nlgs``) on
                   u^+ = H^T v^+ + w,  v^+ = v_free + M^-1 H r, Signorini-Coulomb-cohesion;
                   a 'quad' or 'maxm' stop is confirmed on the natural-map error
                   (``Engine.solve``);
6. update          x += h v_theta, q <- exp(h omega_theta / 2) q, v_theta = (1 - theta) v^- +
                   theta v^+.

Gap handling is at velocity level (LMGC90): every point within the alert distance enters the
problem. With the gap predicted at the theta point, g_theta = g + (1 - theta) h u_N^-, a point
still open (g_theta > 0) has w_N = g_theta / (theta h): it stays inactive unless it would close
within the step, and then it closes exactly at the end of the step (g = 0, no overlap, with theta
= 0.5 as with theta = 1; LMGC90's ``gapTT / H``). A closed point has w_N = e u_N^- (Newton's
restitution, e = 0 by default): an impact does not bounce and nothing pushes overlaps apart. Cohesion (LMGC90's IQS_WET_DS_CLB, velocity
form): a point whose gap is below ``COHESION_GAP`` (fraction of the smaller grain size) carries up
to ``cohesion * h`` of tensile impulse; when the scene has no cohesion the array is zero and the
kernel's branch costs nothing.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import NamedTuple

import numba
import numpy as np

from solver import narrowphase
from solver.broadphase import VerletList
from solver.jit import jit
from solver.memory import keep_freed_memory
from solver.model import DOF_BLOCKED, DOF_DYNAMIC, DOF_IMPOSED
from solver.nlgs import NEWTON_STALL_MAX, natural_map_error, slab_partition, solve_nlgs
from solver.nlgs.parallel import SINGLE_GROUP_CONTACTS
from solver.nlgs.options import ACCELERATION_ANDERSON as ANDERSON
from solver.nlgs.options import ACCELERATIONS, NORM_KINDS, ORDERINGS, solve_options
from solver.nlgs.options import NORM_NATURAL as NATURAL
from solver.state import pose, posed_geometry, quaternion_multiply, rotation_matrix
from tribogen.formats import table_value

# A point closer than this fraction of the smaller shape size counts as "in contact" for cohesion.
COHESION_GAP = 1e-4
# A point ending a step deeper than it began by more than this fraction of the smaller shape
# size starts a position correction (``Engine.correct_positions``), solved to POSITION_TOLERANCE:
# half the stability suite's bound on impacts (1e-3). A dense flow's points close at ~u h: at
# 1 m/s and h = 1e-8 s on 10 um grains the theta scheme leaves up to 5e-4 of a grain, below it
# (with a slop of 1e-5 the sheared tiny sample corrected 393 of 400 steps, and its unconverged
# steps rose from 20 to 88: moved every step, the warm start is worse).
POSITION_SLOP = 5e-4
POSITION_TOLERANCE = 1e-6
# An unconverged correction is still applied when its error is within this (and it moves no body
# beyond the depths it removes); beyond, it is rejected (counted: results attrs).
POSITION_ACCEPT = 1e-3
# Gaps smaller than this fraction of the grain size are the narrow phase's round-off (touching
# Voronoi faces come out at +-1e-15 of the size): taken as exactly zero, so that a resting
# sample's local problems are exactly zero instead of noise the relative NLGS norm cannot settle.
ROUND_OFF_GAP = 1e-10
# Small problems are solved on the natural-map error from the start (Newton steps when the sweeps
# stall) only when their movable bodies' masses differ by this factor or more (Engine.solve).
NEWTON_MASS_RATIO = 100.0
# Below this many candidate pairs the narrow phase runs serially: a parallel region costs a
# thread wake-up per step, which small scenes (and loaded machines) do not repay.
PARALLEL_PAIRS = 512
# From this many contact points on, the NLGS sweeps slabs of the sample in parallel
# (solver.nlgs.parallel; docs/nlgs.md, Parallel sweeps): one slab a thread, each at least four
# grain reaches wide. Below it a problem is swept whole by one thread.
PARALLEL_CONTACTS = 4096


@jit
def _invert_small(a, k):
    """Inverse of the leading k x k block of a (3, 3) symmetric positive matrix, k <= 3."""
    out = np.zeros((3, 3))
    if k == 1:
        out[0, 0] = 1.0 / a[0, 0]
    elif k == 2:
        det = a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0]
        out[0, 0] = a[1, 1] / det
        out[1, 1] = a[0, 0] / det
        out[0, 1] = -a[0, 1] / det
        out[1, 0] = -a[1, 0] / det
    elif k == 3:
        det = (a[0, 0] * (a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1])
               - a[0, 1] * (a[1, 0] * a[2, 2] - a[1, 2] * a[2, 0])
               + a[0, 2] * (a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0]))
        out[0, 0] = (a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1]) / det
        out[0, 1] = (a[0, 2] * a[2, 1] - a[0, 1] * a[2, 2]) / det
        out[0, 2] = (a[0, 1] * a[1, 2] - a[0, 2] * a[1, 1]) / det
        out[1, 0] = (a[1, 2] * a[2, 0] - a[1, 0] * a[2, 2]) / det
        out[1, 1] = (a[0, 0] * a[2, 2] - a[0, 2] * a[2, 0]) / det
        out[1, 2] = (a[0, 2] * a[1, 0] - a[0, 0] * a[1, 2]) / det
        out[2, 0] = (a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0]) / det
        out[2, 1] = (a[0, 1] * a[2, 0] - a[0, 0] * a[2, 1]) / det
        out[2, 2] = (a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0]) / det
    return out


@jit
def free_velocity(mass, inertia, quaternion, dof_mode, velocity, force, driven, h,
                  inv_mass, v_free):
    """Step 1. Writes inv_mass (n_body, 6, 6) (world frame; rows and columns of blocked and
    driven dofs zero, the rest the inverse of the free sub-block of M) and v_free (n_body, 6).

    mass (n_body,) kg; inertia (n_body, 3) kg m^2 principal; quaternion (n_body, 4);
    dof_mode (n_body, 6) int64; velocity (n_body, 6) v^-; force (n_body, 6) N and N m, world,
    external (gravity and applied); driven (n_body, 6) imposed velocity at t + h; h s.
    """
    n_body = mass.shape[0]
    iw = np.empty((3, 3))
    sub = np.zeros((3, 3))
    idx = np.empty(3, dtype=np.int64)
    torque = np.empty(3)
    for b in range(n_body):
        for i in range(6):
            for j in range(6):
                inv_mass[b, i, j] = 0.0
        for i in range(3):
            if dof_mode[b, i] == DOF_DYNAMIC:
                inv_mass[b, i, i] = 1.0 / mass[b]
        r = rotation_matrix(quaternion[b])
        for i in range(3):
            for j in range(3):
                iw[i, j] = (r[i, 0] * inertia[b, 0] * r[j, 0] + r[i, 1] * inertia[b, 1] * r[j, 1]
                            + r[i, 2] * inertia[b, 2] * r[j, 2])
        k = 0
        for i in range(3):
            if dof_mode[b, 3 + i] == DOF_DYNAMIC:
                idx[k] = i
                k += 1
        if k == 3:
            for i in range(3):
                for j in range(3):
                    inv_mass[b, 3 + i, 3 + j] = (r[i, 0] * r[j, 0] / inertia[b, 0]
                                                 + r[i, 1] * r[j, 1] / inertia[b, 1]
                                                 + r[i, 2] * r[j, 2] / inertia[b, 2])
        elif k > 0:
            for i in range(k):
                for j in range(k):
                    sub[i, j] = iw[idx[i], idx[j]]
            inv = _invert_small(sub, k)
            for i in range(k):
                for j in range(k):
                    inv_mass[b, 3 + idx[i], 3 + idx[j]] = inv[i, j]
        # gyroscopic torque -omega x (I omega), explicit at the start of the step
        w0, w1, w2 = velocity[b, 3], velocity[b, 4], velocity[b, 5]
        l0 = iw[0, 0] * w0 + iw[0, 1] * w1 + iw[0, 2] * w2
        l1 = iw[1, 0] * w0 + iw[1, 1] * w1 + iw[1, 2] * w2
        l2 = iw[2, 0] * w0 + iw[2, 1] * w1 + iw[2, 2] * w2
        torque[0] = force[b, 3] - (w1 * l2 - w2 * l1)
        torque[1] = force[b, 4] - (w2 * l0 - w0 * l2)
        torque[2] = force[b, 5] - (w0 * l1 - w1 * l0)
        for i in range(6):
            mode = dof_mode[b, i]
            if mode == DOF_BLOCKED:
                v_free[b, i] = 0.0
            elif mode == DOF_IMPOSED:
                v_free[b, i] = driven[b, i]
            else:
                acc = 0.0
                for j in range(3):
                    acc += inv_mass[b, i, j] * force[b, j] + inv_mass[b, i, 3 + j] * torque[j]
                v_free[b, i] = velocity[b, i] + h * acc


class DetectedPoints(NamedTuple):
    """Step 2's contact points (``contact_frames``' input): per point its pair, normal n (from
    a to b), point and gap; per pair its two shapes and the periodic image of b's."""
    contact_pair: np.ndarray     # (n,) int64
    contact_normal: np.ndarray   # (n, 3)
    contact_point: np.ndarray    # (n, 3) m
    contact_gap: np.ndarray      # (n,) m
    pair_shape: np.ndarray       # (n_pair, 2) int64
    pair_image: np.ndarray       # (n_pair, 3) m


class StepLaws(NamedTuple):
    """The step's scalars that ``contact_frames`` needs: h (s), theta, the friction coefficient,
    the cohesion impulse (N s, cohesion force x h) and the restitution coefficient."""
    h: float
    theta: float
    friction: float
    cohesion_impulse: float
    restitution: float


class ContactFrames(NamedTuple):
    """``contact_frames``' outputs, filled in place: per point its bodies (always >= 0), the
    solver's bodies (-1 for a fixed one), H_a, H_b (n, 6, 3), w (n, 3), mu and cohesion (n,)."""
    body_a: np.ndarray
    body_b: np.ndarray
    solver_a: np.ndarray
    solver_b: np.ndarray
    Ha: np.ndarray
    Hb: np.ndarray
    w: np.ndarray
    mu: np.ndarray
    cohesion: np.ndarray


@jit
def contact_frames(n_contact, detected, shape_body, shape_size, body_fixed, position, velocity,
                   laws, out):
    """Step 3: per contact point, bodies, H_a, H_b (n, 6, 3), w (n, 3), mu and cohesion (n,).

    detected : ``DetectedPoints``; laws : ``StepLaws``; out : ``ContactFrames``, written for the
    first ``n_contact`` points. body_a / body_b: the bodies (always >= 0); solver_a / solver_b:
    the same, or -1 for a fixed body (the kernel then skips that side). Frame: t1 is the
    component of x (or of y when n is within 25 degrees of x) orthogonal to n, t2 = n x t1, so
    frames are continuous in time.
    """
    contact_pair, contact_normal, contact_point, contact_gap, pair_shape, pair_image = detected
    h, theta, friction, cohesion_impulse, restitution = laws
    body_a, body_b, solver_a, solver_b, Ha, Hb, w, mu, cohesion = out
    t1 = np.empty(3)
    t2 = np.empty(3)
    ra = np.empty(3)
    rb = np.empty(3)
    for c in range(n_contact):
        p = contact_pair[c]
        sa, sb = pair_shape[p, 0], pair_shape[p, 1]
        a, b = shape_body[sa], shape_body[sb]
        body_a[c], body_b[c] = a, b
        solver_a[c] = -1 if body_fixed[a] else a
        solver_b[c] = -1 if body_fixed[b] else b
        n = contact_normal[c]
        if abs(n[0]) < 0.9:
            e0, e1, e2 = 1.0, 0.0, 0.0
        else:
            e0, e1, e2 = 0.0, 1.0, 0.0
        proj = e0 * n[0] + e1 * n[1] + e2 * n[2]
        t1[0], t1[1], t1[2] = e0 - proj * n[0], e1 - proj * n[1], e2 - proj * n[2]
        norm = math.sqrt(t1[0] ** 2 + t1[1] ** 2 + t1[2] ** 2)
        for k in range(3):
            t1[k] /= norm
        t2[0] = n[1] * t1[2] - n[2] * t1[1]
        t2[1] = n[2] * t1[0] - n[0] * t1[2]
        t2[2] = n[0] * t1[1] - n[1] * t1[0]
        for k in range(3):
            ra[k] = contact_point[c, k] - position[a, k]
            rb[k] = contact_point[c, k] - position[b, k] - pair_image[p, k]
        un = 0.0
        for col in range(3):
            if col == 0:
                f0, f1, f2 = n[0], n[1], n[2]
            elif col == 1:
                f0, f1, f2 = t1[0], t1[1], t1[2]
            else:
                f0, f1, f2 = t2[0], t2[1], t2[2]
            Hb[c, 0, col], Hb[c, 1, col], Hb[c, 2, col] = f0, f1, f2
            Hb[c, 3, col] = rb[1] * f2 - rb[2] * f1
            Hb[c, 4, col] = rb[2] * f0 - rb[0] * f2
            Hb[c, 5, col] = rb[0] * f1 - rb[1] * f0
            Ha[c, 0, col], Ha[c, 1, col], Ha[c, 2, col] = -f0, -f1, -f2
            Ha[c, 3, col] = -(ra[1] * f2 - ra[2] * f1)
            Ha[c, 4, col] = -(ra[2] * f0 - ra[0] * f2)
            Ha[c, 5, col] = -(ra[0] * f1 - ra[1] * f0)
        for j in range(6):
            un += Ha[c, j, 0] * velocity[a, j] + Hb[c, j, 0] * velocity[b, j]
        gap = contact_gap[c]
        size = min(shape_size[sa], shape_size[sb])
        if abs(gap) < ROUND_OFF_GAP * size:
            gap = 0.0
        w[c, 1] = 0.0
        w[c, 2] = 0.0
        # gap at the end of the step is g + h ((1 - theta) u^- + theta u^+): keeping it >= 0
        # while the point is open gives w_N = (g + (1 - theta) h u^-) / (theta h)
        gap_theta = gap + (1.0 - theta) * h * un
        if gap_theta > 0.0:
            w[c, 0] = gap_theta / (theta * h)
        else:
            w[c, 0] = restitution * min(un, 0.0)
        mu[c] = friction
        cohesion[c] = 0.0
        if cohesion_impulse > 0.0 and gap <= COHESION_GAP * size:
            cohesion[c] = cohesion_impulse


@jit
def warm_start(n_contact, contact_pair, contact_point, prev_start, prev_point, prev_r, reach, r):
    """Step 4: r[c] = impulse of the nearest point of the same pair last step (within reach m).

    prev_start (n_pair + 1,) int64: CSR of last step's points by pair (current pair numbering).
    """
    for c in range(n_contact):
        p = contact_pair[c]
        best, k_best = reach * reach, -1
        for k in range(prev_start[p], prev_start[p + 1]):
            d = 0.0
            for i in range(3):
                d += (contact_point[c, i] - prev_point[k, i]) ** 2
            if d < best:
                best, k_best = d, k
        if k_best >= 0:
            r[c, 0], r[c, 1], r[c, 2] = prev_r[k_best, 0], prev_r[k_best, 1], prev_r[k_best, 2]
        else:
            r[c, 0], r[c, 1], r[c, 2] = 0.0, 0.0, 0.0


@jit
def pair_csr(n_pair, contact_pair, n_contact):
    """(n_pair + 1,) int64 start of each pair's points (contacts are sorted by pair)."""
    start = np.zeros(n_pair + 1, dtype=np.int64)
    for c in range(n_contact):
        start[contact_pair[c] + 1] += 1
    for p in range(n_pair):
        start[p + 1] += start[p]
    return start


@jit
def integrate(position, quaternion, v_begin, v_end, body_fixed, h, theta):
    """Step 6: positions and quaternions with v_theta = (1 - theta) v^- + theta v^+."""
    dq = np.empty(4)
    for b in range(position.shape[0]):
        if body_fixed[b]:
            continue
        for k in range(3):
            position[b, k] += h * ((1.0 - theta) * v_begin[b, k] + theta * v_end[b, k])
        w0 = (1.0 - theta) * v_begin[b, 3] + theta * v_end[b, 3]
        w1 = (1.0 - theta) * v_begin[b, 4] + theta * v_end[b, 4]
        w2 = (1.0 - theta) * v_begin[b, 5] + theta * v_end[b, 5]
        angle = h * math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
        if angle == 0.0:
            continue
        s = math.sin(0.5 * angle) * h / angle
        dq[0], dq[1], dq[2], dq[3] = math.cos(0.5 * angle), s * w0, s * w1, s * w2
        q = quaternion_multiply(dq, quaternion[b])
        norm = math.sqrt(q[0] ** 2 + q[1] ** 2 + q[2] ** 2 + q[3] ** 2)
        for k in range(4):
            quaternion[b, k] = q[k] / norm


@jit
def end_of_step_gaps(n_contact, contact_gap, shape_size, pair_shape, contact_pair, body_a, body_b,
                     Ha, Hb, v_begin, v_end, h, theta, out):
    """out[c] = the normal gap of point c at the end of the step, linearised (m): g + h u_N at
    v_theta, in the frame of the start of the step, less its target min(g, 0) (a point may not
    end deeper than it began: the overlaps a sample starts with are kept, not pushed apart).
    Returns the largest deficit -out[c] as a fraction of the smaller shape size."""
    worst = 0.0
    for c in range(n_contact):
        a, b = body_a[c], body_b[c]
        un = 0.0
        for j in range(6):
            va = (1.0 - theta) * v_begin[a, j] + theta * v_end[a, j]
            vb = (1.0 - theta) * v_begin[b, j] + theta * v_end[b, j]
            un += Ha[c, j, 0] * va + Hb[c, j, 0] * vb
        p = contact_pair[c]
        size = min(shape_size[pair_shape[p, 0]], shape_size[pair_shape[p, 1]])
        gap = contact_gap[c]
        if abs(gap) < ROUND_OFF_GAP * size:
            gap = 0.0
        out[c] = gap + h * un - min(gap, 0.0)
        worst = max(worst, -out[c] / size)
    return worst


@jit
def group_contact_impulse(n_contact, body_a, body_b, in_group, Ha, Hb, r, out):
    """Resultant impulse (3,) N s on the bodies with in_group[b] from bodies outside it."""
    out[0] = out[1] = out[2] = 0.0
    for c in range(n_contact):
        ga, gb = in_group[body_a[c]], in_group[body_b[c]]
        if ga == gb:
            continue
        sign = 1.0 if gb else -1.0
        for k in range(3):
            out[k] += sign * (Hb[c, k, 0] * r[c, 0] + Hb[c, k, 1] * r[c, 1] + Hb[c, k, 2] * r[c, 2])


@jit
def max_speed(velocity, body_reach, body_fixed):
    """Bound (m/s) on the speed of any point of any moving body: |v| + |omega| reach."""
    worst = 0.0
    for b in range(velocity.shape[0]):
        if body_fixed[b]:
            continue
        lin = math.sqrt(velocity[b, 0] ** 2 + velocity[b, 1] ** 2 + velocity[b, 2] ** 2)
        ang = math.sqrt(velocity[b, 3] ** 2 + velocity[b, 4] ** 2 + velocity[b, 5] ** 2)
        worst = max(worst, lin + ang * body_reach[b])
    return worst


@dataclass
class StepInfo:
    """What one step did: contact points, sweeps, final error, wall seconds per phase."""

    contacts: int = 0
    bonded: int = 0
    sweeps: int = 0
    error: float = 0.0
    corrected: int = 0            # points that started a position correction (0: none needed)
    seconds: dict = field(default_factory=lambda: {"detection": 0.0, "frames": 0.0, "nlgs": 0.0,
                                                    "update": 0.0})


class Engine:
    """A Moreau-Jean integrator for one model and one resolved scene (formats.load_scene).

    ``step(state)`` advances ``state`` in place by one time step. ``monitor`` (bool (n_body,))
    selects the bodies whose resultant contact impulse is accumulated in ``monitor_impulse``
    (3,) N s until the caller resets it.
    """

    def __init__(self, model, scene, monitor=None):
        # every step allocates the same large buffers: keep them for the next (solver.memory)
        keep_freed_memory()
        self.model = model
        nscd, physics = scene["nscd"], scene["physics"]
        self.h = float(nscd["time_step"])
        self.theta = float(nscd["theta"])
        self.tolerance = float(nscd["tolerance"])
        self.max_sweeps = int(nscd["max_iterations"])
        self.relaxation = float(nscd["relaxation"])
        self.norm_kind = NORM_KINDS[nscd["norm"]]
        self.natural_check = bool(nscd["natural_check"]) and self.norm_kind != NATURAL
        self.ordering = ORDERINGS[nscd["ordering"]]
        self.acceleration = ACCELERATIONS[nscd["acceleration"]]
        self.check_every = int(nscd["check_every"])
        self.extrapolate = bool(nscd["extrapolate"])
        self.position_correction = bool(nscd["position_correction"])
        self.corrections = 0           # steps that corrected positions, and their sweeps
        self.correction_sweeps = 0
        self.correction_unconverged = 0
        self.correction_rejected = 0
        smallest = float(model.shape_size.min())
        self.alert = float(nscd["alert_distance"]) or 0.05 * smallest
        self.step_alert = self.alert
        margin = float(nscd["verlet_margin"]) or 0.2 * smallest
        self.verlet = VerletList(model, max(margin, 2.0 * self.alert))
        self.body_reach = np.zeros(model.n_body)
        np.maximum.at(self.body_reach, model.shape_body,
                      np.linalg.norm(model.shape_center, axis=1) + model.shape_radius)
        self.gravity = np.asarray(physics["gravity"], dtype=np.float64)
        self.friction = float(physics["friction"])
        self.cohesion_force = float(physics["cohesion"])
        self.restitution = float(physics["restitution"])
        self.geometry = posed_geometry(model)
        self.moving = ~model.body_fixed
        self.posed_once = False
        self.monitor = np.zeros(model.n_body, dtype=np.bool_) if monitor is None else monitor
        self.monitor_impulse = np.zeros(3)
        self.scratch = narrowphase.scratch(model)
        # detection runs in parallel over chunks of pairs (4 per thread, for balance)
        self.thread_scratch = narrowphase.thread_scratch(model, 4 * numba.get_num_threads())
        self._allocate_pair_results(1024)
        n = model.n_body
        self.inv_mass = np.zeros((n, 6, 6))
        self.v_begin = np.zeros((n, 6))
        self.force = np.zeros((n, 6))
        self.driven = np.zeros((n, 6))
        self._allocate_contacts(max(64, 8 * model.n_shape))
        self.n_contact = 0
        self.prev_pair = np.zeros(0, dtype=np.int64)
        self.prev_point = np.zeros((0, 3))
        self.prev_r = np.zeros((0, 3))
        self.prev_keys = None
        self.partition_position = None
        self.serial_contacts = 0
        self.pinned_threads = 0
        self._plan_slabs(numba.get_num_threads())

    def _plan_slabs(self, threads):
        """The slabs of the parallel sweep (``solver.nlgs.parallel.slab_partition``): along x
        (or y when only y is periodic, or the longer side), one a thread, or fewer when a slab
        would be narrower than four reaches of the widest grain (a body then touches one border
        plane at most); bodies wider than half a slab (a rigid first body) are swept after the
        slabs, by one thread. ``self.slabs`` = 0: no partition (one thread, or too narrow)."""
        m = self.model
        self.planned_threads = threads
        self.slab_axis = 0 if m.periodic_x or not (m.periodic_y or m.ly > m.lx) else 1
        self.slab_periodic = bool(m.periodic_x if self.slab_axis == 0 else m.periodic_y)
        length = float(m.lx if self.slab_axis == 0 else m.ly)
        grains = self.moving & (self.body_reach < 0.125 * length)
        reach = float(self.body_reach[grains].max()) if grains.any() else length
        fit = int(length // (4.0 * reach)) if reach > 0 else 0
        self.slabs = min(threads, fit) if threads > 1 and fit >= 2 else 0
        width = length / self.slabs if self.slabs else length
        self.slab_serial = self.moving & (self.body_reach > 0.5 * width)

    def plan_for_threads(self, threads):
        """Partition every step for ``threads`` whatever numba's count (0: numba's count, the
        default): e.g. a 2-thread partition swept by one thread."""
        self.pinned_threads = int(threads)
        self._plan_slabs(self.pinned_threads or numba.get_num_threads())

    def partition(self, n, position):
        """The partition keys (n,) of this step's contacts over the slabs, or None. On one
        thread a problem of SINGLE_GROUP_CONTACTS or more is one task (the serial sweep's
        iterates, compiled as a parallel region: ``solver.nlgs.parallel``)."""
        threads = self.pinned_threads or numba.get_num_threads()
        if threads != self.planned_threads:
            self._plan_slabs(threads)
        if n < SINGLE_GROUP_CONTACTS:
            return None
        if threads == 1:
            return np.zeros(n, dtype=np.int64)
        if not self.slabs or n < PARALLEL_CONTACTS:
            return None
        m, axis = self.model, self.slab_axis
        if self.slab_periodic:
            x0, length = 0.0, float(m.lx if axis == 0 else m.ly)
        else:
            x = position[self.moving, axis]
            x0, length = float(x.min()), float(np.ptp(x)) * (1.0 + 1e-9) + 1e-30
        keys = np.empty(n, dtype=np.int64)
        self.serial_contacts = slab_partition(self.solver_a[:n], self.solver_b[:n], position, axis,
                                              x0, length, self.slab_periodic, self.slabs,
                                              self.slab_serial, keys)
        return keys

    def _allocate_pair_results(self, n_pair):
        self.pair_count = np.zeros(n_pair, dtype=np.int64)
        self.pair_normal = np.zeros((n_pair, 3))
        self.pair_point = np.zeros((n_pair, narrowphase.MAX_POINTS, 3))
        self.pair_gap = np.zeros((n_pair, narrowphase.MAX_POINTS))

    def _allocate_contacts(self, capacity):
        self.capacity = capacity
        self.contact_pair = np.zeros(capacity, dtype=np.int64)
        self.contact_normal = np.zeros((capacity, 3))
        self.contact_point = np.zeros((capacity, 3))
        self.contact_gap = np.zeros(capacity)
        self.body_a = np.zeros(capacity, dtype=np.int64)
        self.body_b = np.zeros(capacity, dtype=np.int64)
        self.solver_a = np.zeros(capacity, dtype=np.int64)
        self.solver_b = np.zeros(capacity, dtype=np.int64)
        self.Ha = np.zeros((capacity, 6, 3))
        self.Hb = np.zeros((capacity, 6, 3))
        self.w = np.zeros((capacity, 3))
        self.mu = np.zeros(capacity)
        self.cohesion = np.zeros(capacity)
        self.r = np.zeros((capacity, 3))

    # ------------------------------------------------------------------ phases

    def external_loads(self, t):
        """Fill ``force`` (gravity + applied tables at t + theta h) and ``driven`` (imposed
        velocity tables at t + h)."""
        m = self.model
        self.force[:, :3] = m.body_mass[:, None] * self.gravity
        self.force[:, 3:] = 0.0
        self.force[m.body_fixed] = 0.0
        t_force, t_end = t + self.theta * self.h, t + self.h
        for b, tables in enumerate(m.body_force_tables):
            for dof, table in tables.items():
                self.force[b, dof] += table_value(table, t_force)
        for b, tables in enumerate(m.body_velocity_tables):
            for dof, table in tables.items():
                self.driven[b, dof] = table_value(table, t_end)

    def detect(self, state, v_free):
        """Step 2: pose, broad phase (rebuilding when needed), narrow phase.

        The alert distance of the step is at least 3 h times the fastest point's speed (v^- or
        v_free), so that no contact can close within a step without having been detected."""
        m = self.model
        pose(m, state, self.geometry, None if not self.posed_once else self.moving)
        self.posed_once = True
        speed = max(max_speed(v_free, self.body_reach, m.body_fixed),
                    max_speed(self.v_begin, self.body_reach, m.body_fixed))
        self.step_alert = max(self.alert, 3.0 * self.h * speed)
        if self.verlet.update(self.geometry, self.moving, self.step_alert):
            self._renumber_previous()
        n_pair = self.verlet.n_pair
        if n_pair < PARALLEL_PAIRS:
            return self._detect_serial()
        if n_pair > len(self.pair_count):
            self._allocate_pair_results(2 * n_pair)
        narrowphase.collide_pairs(self.geometry, self.verlet.pair_shape, self.verlet.pair_image,
                                  self.step_alert, self.thread_scratch, self.pair_count[:n_pair],
                                  self.pair_normal[:n_pair], self.pair_point[:n_pair],
                                  self.pair_gap[:n_pair])
        return self._fill_contacts(lambda: narrowphase.gather_contacts(
            self.pair_count[:n_pair], self.pair_normal[:n_pair], self.pair_point[:n_pair],
            self.pair_gap[:n_pair], self.contact_pair, self.contact_normal, self.contact_point,
            self.contact_gap))

    def _detect_serial(self):
        return self._fill_contacts(lambda: narrowphase.detect_contacts(
            self.geometry, self.verlet.pair_shape, self.verlet.pair_image, self.step_alert,
            self.scratch, self.contact_pair, self.contact_normal, self.contact_point,
            self.contact_gap))

    def _fill_contacts(self, fill):
        """Run ``fill()`` (a kernel writing into the contact buffers, returning the number of
        contacts it found) until the buffers hold them all: a kernel that overflows still counts,
        so the buffers grow to twice that and it runs again. The lambda reads the buffers anew."""
        while True:
            n = fill()
            if n <= self.capacity:
                break
            self._allocate_contacts(2 * n)
        self.n_contact = n
        return n

    def _pair_keys(self):
        v = self.verlet
        return {(int(i), int(j), float(s[0]), float(s[1])): p
                for p, ((i, j), s) in enumerate(zip(v.pair_shape, v.pair_image))}

    def _renumber_previous(self):
        """After a Verlet rebuild, express last step's pair indices in the new numbering."""
        keys = self._pair_keys()
        if self.prev_keys is not None and len(self.prev_pair):
            old_to_new = np.array([keys.get(k, -1) for k in self.prev_keys], dtype=np.int64)
            new_pair = old_to_new[self.prev_pair]
            keep = new_pair >= 0
            order = np.argsort(new_pair[keep], kind="stable")
            self.prev_pair = new_pair[keep][order]
            self.prev_point = self.prev_point[keep][order]
            self.prev_r = self.prev_r[keep][order]
        self.prev_keys = list(keys)

    def frames(self, position, velocity):
        """Steps 3 and 4: local frames, H, w, laws, warm start, at the start of the step
        (position (n_body, 3) m, velocity v^- (n_body, 6))."""
        m, n = self.model, self.n_contact
        detected = DetectedPoints(self.contact_pair, self.contact_normal, self.contact_point,
                                  self.contact_gap, self.verlet.pair_shape, self.verlet.pair_image)
        laws = StepLaws(self.h, self.theta, self.friction, self.cohesion_force * self.h,
                        self.restitution)
        out = ContactFrames(self.body_a, self.body_b, self.solver_a, self.solver_b, self.Ha,
                            self.Hb, self.w, self.mu, self.cohesion)
        contact_frames(n, detected, m.shape_body, m.shape_size, m.body_fixed, position, velocity,
                       laws, out)
        start = pair_csr(self.verlet.n_pair, self.prev_pair, len(self.prev_pair))
        warm_start(n, self.contact_pair, self.contact_point, start, self.prev_point, self.prev_r,
                   self.step_alert + 0.1 * float(m.shape_size.min()), self.r)

    def solve(self, v_free, seed=0):
        """Step 5: NLGS; v_free becomes v^+ in place. Returns (sweeps, error). ``seed`` seeds
        the shuffled ordering (the step number: a new permutation each step, the same on resume).

        With ``natural_check`` a stop on LMGC90's 'quad' norm (relative change of r in one
        sweep) or 'maxm' is accepted only if the natural-map error meets the same tolerance: on an
        ill-conditioned problem (a heavy body on light ones) Gauss-Seidel contracts by 1 - 3e-4
        per sweep, so a small change does not mean a small error (a 1:1000 stack stopped at 3%
        off its weight); the sweeps then go on, on the natural-map error and with the scene's
        acceleration, or NNCG momentum if it has none (about 10 times fewer sweeps on such
        stacks), within the same ``max_iterations``. The error returned is then the natural-map
        one."""
        n = self.n_contact
        problem = (self.solver_a[:n], self.solver_b[:n], self.Ha[:n], self.Hb[:n])
        law = (self.w[:n], self.mu[:n], self.cohesion[:n], self.r[:n])
        v_start = v_free.copy() if self.natural_check else None
        norm_kind = self.norm_kind
        if (self.natural_check and n <= NEWTON_STALL_MAX and self.acceleration == ANDERSON
                and self._mass_ratio(n) >= NEWTON_MASS_RATIO):
            # a small ill-conditioned problem (a heavy body falling on light ones) is solved on
            # the natural-map error from the start (its check costs little there), so that
            # sweeps that stall take Newton steps (solver.nlgs.NEWTON_STALL_MAX). Not on every
            # small problem: the error's scale holds |u|^2, so a fast sliding row may sink into its
            # floor within the tolerance, past the narrow phase's seam filter, and meet the
            # periodic seam's ghost contacts (docs/stability.md, periodic_crossing)
            norm_kind = NATURAL
        partition = (self.partition(n, self.partition_position)
                     if self.partition_position is not None else None)
        sweeps, error = self._sweeps(problem, v_free, law, self.max_sweeps, norm_kind, seed,
                                     partition=partition)
        if self.natural_check and n and sweeps < self.max_sweeps and norm_kind != NATURAL:
            error = natural_map_error(*problem, v_free, *law, self.inv_mass)
            if error > self.tolerance:
                v_free[:] = v_start             # the kernel adds the warm start (r) itself
                more, error = self._sweeps(problem, v_free, law, self.max_sweeps - sweeps, NATURAL,
                                           seed, max(self.acceleration, 1), partition)
                sweeps += more
        return sweeps, error

    def _mass_ratio(self, n):
        """Heaviest over lightest mass of the movable bodies the n contacts touch (1 if none)."""
        bodies = np.concatenate([self.solver_a[:n], self.solver_b[:n]])
        mass = self.model.body_mass[bodies[bodies >= 0]]
        return float(mass.max() / mass.min()) if len(mass) and mass.min() > 0 else 1.0

    def _sweeps(self, problem, v, law, max_sweeps, norm_kind, seed, acceleration=-1,
                partition=None):
        w, mu, cohesion, r = law
        options = solve_options(norm_kind=norm_kind, relaxation=self.relaxation,
                                ordering=self.ordering, check_every=self.check_every, seed=seed,
                                acceleration=self.acceleration if acceleration < 0
                                else acceleration, extrapolate=self.extrapolate)
        return solve_nlgs(*problem, self.inv_mass, v, w, mu, cohesion, r, self.tolerance,
                          max_sweeps, options, None, partition)

    def step(self, state):
        """Advance ``state`` by one step h in place; returns a :class:`StepInfo`."""
        m, info, clock = self.model, StepInfo(), time.perf_counter
        t0 = clock()
        self.external_loads(state.time)
        self.v_begin[:] = state.velocity
        v = state.velocity            # becomes v_free, then v^+ (the kernel works in place)
        free_velocity(m.body_mass, m.body_inertia, state.quaternion, m.body_dof_mode,
                      self.v_begin, self.force, self.driven, self.h, self.inv_mass, v)
        info.contacts = self.detect(state, v)
        t1 = clock()
        self.frames(state.position, self.v_begin)
        t2 = clock()
        if self.cohesion_force > 0.0:
            info.bonded = int(np.count_nonzero(self.cohesion[:self.n_contact]))
        self.partition_position = state.position
        info.sweeps, info.error = self.solve(v, state.step)
        t3 = clock()
        n = self.n_contact
        integrate(state.position, state.quaternion, self.v_begin, v, m.body_fixed, self.h, self.theta)
        if self.position_correction and n:
            info.corrected = self.correct_positions(state, v)
        impulse = np.zeros(3)
        group_contact_impulse(n, self.body_a, self.body_b, self.monitor, self.Ha, self.Hb, self.r,
                              impulse)
        self.monitor_impulse += impulse
        self.prev_pair = self.contact_pair[:n].copy()
        self.prev_point = self.contact_point[:n].copy()
        self.prev_r = self.r[:n].copy()
        state.time += self.h
        state.step += 1
        t4 = clock()
        info.seconds.update(detection=t1 - t0, frames=t2 - t1, nlgs=t3 - t2, update=t4 - t3)
        return info

    def correct_positions(self, state, v):
        """Post-stabilisation of the positions (Cline & Pai 2003), velocities untouched: where a
        point ends the step deeper than it began by more than POSITION_SLOP of the smaller size
        (an impact whose point closes before the theta point: velocity-level Signorini stops
        the approach, not the overlap already made, up to (1 - theta) h |u_N^-| deep; or a
        solve that missed its tolerance), a frictionless problem on the bodies of those points
        finds the displacement h dv with u_N(dv) >= -g_end / h on every point of theirs, the
        other bodies held, in the metric of unit masses. Positions move, velocities do not, so
        no kinetic energy is added; the potential energy changes by the weight times the
        displacement (the part the overlap had taken, and a heavy body lifted as much as a
        light one is pushed). Returns the number
        of points that started the correction (0: none needed)."""
        n = self.n_contact
        deficit = np.empty(n)
        worst = end_of_step_gaps(n, self.contact_gap, self.model.shape_size, self.verlet.pair_shape,
                                 self.contact_pair, self.body_a, self.body_b, self.Ha, self.Hb,
                                 self.v_begin, v, self.h, self.theta, deficit)
        if worst <= POSITION_SLOP:
            return 0
        sizes = np.minimum(self.model.shape_size[self.verlet.pair_shape[self.contact_pair[:n], 0]],
                           self.model.shape_size[self.verlet.pair_shape[self.contact_pair[:n], 1]])
        deep = -deficit > POSITION_SLOP * sizes
        movable = np.zeros(self.model.n_body, dtype=np.bool_)
        movable[self.solver_a[:n][deep & (self.solver_a[:n] >= 0)]] = True
        movable[self.solver_b[:n][deep & (self.solver_b[:n] >= 0)]] = True
        sa, sb = self.solver_a[:n], self.solver_b[:n]
        keep = (sa >= 0) & movable[np.maximum(sa, 0)] | (sb >= 0) & movable[np.maximum(sb, 0)]
        sub_a = np.where((sa >= 0) & movable[np.maximum(sa, 0)], sa, -1)
        sub_b = np.where((sb >= 0) & movable[np.maximum(sb, 0)], sb, -1)
        sub_a, sub_b = sub_a[keep], sub_b[keep]
        w = np.zeros((int(keep.sum()), 3))
        w[:, 0] = deficit[keep] / self.h
        dv = np.zeros_like(v)
        r = np.zeros_like(w)
        k = len(w)
        # a geometric projection: every body weighs one (its inertia its shape's), so that the
        # solve is as well conditioned as the geometry (under the masses a 1:1000 column was
        # the same ill-conditioned problem as the impact); the heavy body moves as a light one
        metric = self.inv_mass * self.model.body_mass[:, None, None]
        sweeps, error = solve_nlgs(sub_a, sub_b, self.Ha[:n][keep], self.Hb[:n][keep], metric,
                                   dv, w, np.zeros(k), np.zeros(k), r, POSITION_TOLERANCE,
                                   self.max_sweeps,
                                   solve_options(norm_kind=NATURAL, acceleration=self.acceleration))
        self.corrections += 1
        self.correction_sweeps += sweeps
        dv[~movable] = 0.0
        # no body needs to move farther than all the deep points' depths together (a column
        # pushed out point by point); an unconverged solve of an infeasible set (a grain held
        # between two overlaps) grows its impulses without bound, and its dv is not applied
        # (test_solver_run's sheared cohesive sample threw a grain when it was)
        reach = float(np.max(np.linalg.norm(dv[:, :3], axis=1))) * self.h if len(dv) else 0.0
        if error > POSITION_TOLERANCE or not reach <= -deficit[deep].sum():
            self.correction_unconverged += 1
            if not (error <= POSITION_ACCEPT and reach <= -deficit[deep].sum()):
                self.correction_rejected += 1
                return int(deep.sum())
        integrate(state.position, state.quaternion, dv, dv, self.model.body_fixed, self.h, 1.0)
        return int(deep.sum())

    # ------------------------------------------------------------------ checkpoints

    def checkpoint_arrays(self):
        """Arrays that make a resumed run continue exactly as an uninterrupted one."""
        v = self.verlet
        return {"prev_pair": self.prev_pair, "prev_point": self.prev_point, "prev_r": self.prev_r,
                "pair_shape": v.pair_shape.copy(), "pair_image": v.pair_image.copy(),
                "center_at_build": (v.center_at_build if v.center_at_build is not None
                                    else np.zeros((0, 3))),
                "monitor_impulse": self.monitor_impulse.copy(),
                "corrections": np.array([self.corrections, self.correction_sweeps,
                                         self.correction_unconverged, self.correction_rejected],
                                        dtype=np.int64)}

    def restore(self, arrays, state):
        """Inverse of :meth:`checkpoint_arrays` for a state read from the same checkpoint."""
        v = self.verlet
        pose(self.model, state, self.geometry)
        self.posed_once = True
        if len(arrays["center_at_build"]):
            n = len(arrays["pair_shape"])
            v._shape = np.array(arrays["pair_shape"], dtype=np.int64).reshape(n, 2)
            v._image = np.array(arrays["pair_image"], dtype=np.float64).reshape(n, 3)
            if n == 0:
                v._shape, v._image = np.zeros((16, 2), dtype=np.int64), np.zeros((16, 3))
            v.n_pair = n
            v.center_at_build = np.array(arrays["center_at_build"])
            self.prev_keys = list(self._pair_keys())
        self.prev_pair = np.array(arrays["prev_pair"], dtype=np.int64)
        self.prev_point = np.array(arrays["prev_point"], dtype=np.float64).reshape(-1, 3)
        self.prev_r = np.array(arrays["prev_r"], dtype=np.float64).reshape(-1, 3)
        self.monitor_impulse = np.array(arrays["monitor_impulse"], dtype=np.float64)
        # a checkpoint written before the rejection count holds three
        counts = [int(k) for k in arrays["corrections"]] + [0]
        self.corrections, self.correction_sweeps, self.correction_unconverged, self.correction_rejected = counts[:4]


def kinetic_energy(model, state):
    """Total kinetic energy (J) of the moving bodies."""
    e = 0.0
    for b in range(model.n_body):
        if model.body_fixed[b]:
            continue
        r = rotation_matrix(state.quaternion[b])
        omega_body = r.T @ state.velocity[b, 3:]
        e += 0.5 * model.body_mass[b] * state.velocity[b, :3] @ state.velocity[b, :3]
        e += 0.5 * omega_body @ (model.body_inertia[b] * omega_body)
    return e


def potential_energy(model, state, gravity):
    """Gravitational potential energy (J) of the moving bodies, -m g . x."""
    moving = ~model.body_fixed
    return float(-(model.body_mass[moving] * (state.position[moving] @ np.asarray(gravity))).sum())
