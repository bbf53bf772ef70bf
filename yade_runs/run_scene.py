"""Run one scene in YADE 2023.02a and write its results file (CONTRACT sections 2 and 3).

    yade -n -x yade_runs/run_scene.py SCENE.toml RESULTS.h5
    yade-batch yade_runs/<table> yade_runs/run_scene.py      (a job per table line, see batch.py)

The pipeline, as YADE engines:
    ForceResetter -> InsertionSortCollider (Bo1_Polyhedra_Aabb, Verlet distance)
    -> InteractionLoop (Ig2_Polyhedra_Polyhedra_PolyhedraGeom, Ip2_PolyhedraMat_PolyhedraMat_PolyhedraPhys,
                        Law2_PolyhedraGeom_PolyhedraPhys_Volumetric: elastic normal force only)
    -> PyRunner (every step: imposed velocities, applied forces, the project's contact step of
                 contact_law.py, series and snapshots) -> NewtonIntegrator (gravity).
Groups: ``fixed`` = one non-dynamic clump (no contacts between its bodies), ``free`` = one body
each, ``rigid`` = one clump with blocked DOFs. Exit codes: 0 done, 2 bad input, 3 stopped by a
signal, 1 error; in every case but 2 the results file is readable (``completed`` false unless 0).
Runs inside YADE's Python: imports only the standard library, numpy, h5py and the project.
"""
import json
import math
import os
import signal
import sys
import time

# YADE exec()s this script in its own globals, where __file__ is /usr/bin/yade: argv[0] is the script.
REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(sys.argv[0])))
if REPO_ROOT not in sys.path:
    sys.path.insert(0, REPO_ROOT)

import numpy as np  # noqa: E402

import yade  # noqa: E402
from yade import log, polyhedra_utils  # noqa: E402
from yade.wrapper import (O, ForceResetter, InsertionSortCollider, Bo1_Polyhedra_Aabb,  # noqa: E402
                          InteractionLoop, Ig2_Polyhedra_Polyhedra_PolyhedraGeom,
                          Ip2_PolyhedraMat_PolyhedraMat_PolyhedraPhys,
                          Law2_PolyhedraGeom_PolyhedraPhys_Volumetric, PyRunner, NewtonIntegrator,
                          PolyhedraMat)
from yade.minieigenHP import Vector3  # noqa: E402

from tribogen import formats  # noqa: E402
from yade_runs import contact_law, model  # noqa: E402

# Interactions whose geometry reports less than this equivalent depth carry no force (the
# threshold of YADE's own Law2_PolyhedraGeom_PolyhedraPhys_Volumetric).
YADE_DEPTH_THRESHOLD = 1e-18
# Step 0 with cohesion: bodies are scaled by 1 + this + 2 yade.shrink in the geometry functor so
# that faces shared at zero overlap (Voronoi neighbours, opened by the shrink) meet and become
# cohesive contacts.
TOUCH_DETECTION_MARGIN = 1e-6
# A cohesive pair that has touched lets go once it has opened by this fraction of the smallest
# grain size beyond zero overlap.
COHESION_GAP_FRACTION = 1e-4
# Divergence guard: the run stops (completed = false, exit 1) once a unit moves by more than this
# fraction of its size in one step: far beyond any stable step's motion, and before YADE's
# collider meets bodies thrown across many periods (where it spins in handleBoundInversionPeri).
DIVERGENCE_FRACTION = 0.25
FLUSH_SECONDS = 20.0
PROGRESS_SECONDS = 5.0
DOF_INDEX = {"x": 0, "y": 1, "z": 2, "rx": 0, "ry": 1, "rz": 2}


def quaternion_matrices(q):
    """(n, 3, 3) rotation matrices of (n, 4) unit quaternions stored (x, y, z, w) as minieigen does."""
    x, y, z, w = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], axis=1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], axis=1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], axis=1)], axis=1)


def set_angular_velocity(state, omega):
    """Set a body's angular velocity, rad/s (3,) world frame, and the angular momentum behind it.

    YADE integrates the angular momentum of aspherical bodies (polyhedra): an angVel set alone is
    overwritten from the old momentum at the next step.
    """
    rot = quaternion_matrices(np.array([tuple(state.ori)], dtype=np.float64))[0]
    momentum = rot @ (np.array(tuple(state.inertia)) * (rot.T @ omega))
    state.angVel = Vector3(*omega)
    state.angMom = Vector3(*momentum)


class Diverged(RuntimeError):
    """The motion blew up: the time step is above the stable one (one-line message)."""


def vectors(items):
    """(n, 3) float64 from a list of minieigen Vector3 (or Vector3i)."""
    return np.array([tuple(v) for v in items], dtype=np.float64).reshape(len(items), 3)


class Run:
    """One YADE simulation of a plan: building, the per-step contact step, recording."""

    def __init__(self, plan, sample, results_path, scene_path="<scene>"):
        # self.sample is what YADE builds (the scene's sample, or its periodic tiling);
        # results describe the first plan.n_body bodies, the scene's own.
        self.plan, self.sample, self.original = plan, plan.sample, sample
        self.scene_path = scene_path
        self.gravity = np.array(plan.scene["physics"]["gravity"], dtype=np.float64)
        self.n_tile = len(plan.tile_offsets)
        self.scene = plan.scene
        self.project_step = self.scene["yade"]["contact_step"] == "project"
        self.build()
        self.writer = formats.ResultsWriter(
            results_path, engine="yade", engine_version=yade.config.version,
            scene_toml=formats.dump_toml(self.scene), n_body=plan.n_body,
            attrs={"time_step": plan.time_step, "kn_volumetric": plan.kn_volumetric,
                   "stiffness_length": plan.stiffness_length, "damping_beta": plan.beta,
                   "contact_step": self.scene["yade"]["contact_step"], "cell_copies": self.n_tile})
        self.error = None
        self.stop_signal = None
        self.step_seconds = 0.0
        self.contact_counts = []       # overlapping pairs, every step (project) or row (yade)
        self.interaction_counts = []   # pairs YADE's geometry functor checks (real or not)
        self.damping_iterations = 0
        self.next_row = 0.0
        self.snapshot_times = sorted(self.scene["run"]["snapshot_times"])

    # ------------------------------------------------------------------ building
    def build(self):
        plan, sample, scene = self.plan, self.sample, self.scene
        physics, yade_block = scene["physics"], scene["yade"]
        O.reset()
        # YADE works in its own length unit (plan.length_unit m): its polyhedra tolerances are
        # absolute lengths made for bodies of size ~1 (see model.py). Lengths are multiplied by
        # `scale` going in and divided coming out; mass and time are unchanged, so forces scale
        # like lengths and torques and inertias like their square.
        self.scale = scale = 1.0 / plan.length_unit
        # do_intersect() warns "Unhandled switch case:0" for every pair that overlapped at the
        # last step and whose old contact point is no longer inside both (its switch has no case
        # for "no separating plane known"); it then runs the full test, as it should. Thousands
        # a second on a sheared sample: silenced, errors still shown.
        log.setLevel("Polyhedra_support.cpp", log.ERROR)
        lo, hi = scale * sample.vertices.min(axis=0), scale * sample.vertices.max(axis=0)
        extent = hi - lo
        # Non-periodic directions (and z) get a period three times the extent: no image meets.
        size = [scale * sample.lx if sample.periodic_x else 3 * extent[0],
                scale * sample.ly if sample.periodic_y else 3 * extent[1], 3 * extent[2]]
        self.periodic = sample.periodic_x or sample.periodic_y
        if self.periodic:
            O.periodic = True
            O.cell.setBox(*size)
        # kn = young_a young_b / (young_a + young_b) = E / L; F = kn V: kn in YADE units is kn / scale^2
        young = 2.0 * plan.kn_volumetric / scale ** 2
        friction_angle = 0.0 if self.project_step else math.atan(physics["friction"])
        materials = {}
        for name, g in scene["groups"].items():
            mat = PolyhedraMat(young=young, poisson=yade_block["poisson"], frictionAngle=friction_angle,
                               density=plan.density_factor * g.get("density", physics["density"]) / scale ** 3,
                               label=f"mat_{name}")
            O.materials.append(mat)
            materials[name] = mat
        n_body = sample.n_body
        self.body_id = np.full(n_body, -1, dtype=np.int64)
        shapes = {}
        for i in range(n_body):
            verts = [tuple(v) for v in scale * sample.body_vertices(i)]
            fixed = plan.body_motion[i] == "fixed"
            shapes[i] = polyhedra_utils.polyhedra(materials[plan.body_group[i]], v=verts, fixed=fixed)
        self.unit_id = np.zeros(len(plan.units), dtype=np.int64)
        for name, g in scene["groups"].items():
            members = [i for i in range(n_body) if plan.body_group[i] == name]
            if not members:
                continue
            if len(members) > 1 and g["motion"] in ("fixed", "rigid"):
                clump_id, member_ids = O.bodies.appendClumped([shapes[i] for i in members])
                for i, bid in zip(members, member_ids):
                    self.body_id[i] = bid
                if g["motion"] == "fixed":
                    O.bodies[clump_id].dynamic = False
                else:
                    self.unit_id[plan.body_unit[members[0]]] = clump_id
            else:
                for i in members:
                    self.body_id[i] = O.bodies.append(shapes[i])
                    if g["motion"] != "fixed":
                        self.unit_id[plan.body_unit[i]] = self.body_id[i]
        self.id_to_body = np.full(len(O.bodies), -1, dtype=np.int64)
        self.id_to_body[self.body_id] = np.arange(n_body)
        self.body_in_group = {name: np.array([gname == name for gname in plan.body_group])
                              for name in scene["groups"]}
        for u, unit in enumerate(plan.units):
            state = O.bodies[int(self.unit_id[u])].state
            state.blockedDOFs = unit.blocked
            g = scene["groups"][unit.group]
            if "initial_velocity" in g:
                state.vel = Vector3(*(scale * np.array(g["initial_velocity"], dtype=np.float64)))
            if "initial_angular_velocity" in g:
                set_angular_velocity(state, np.array(g["initial_angular_velocity"], dtype=np.float64))
        self.apply_imposed(0.0)
        n_unit = len(plan.units)
        unit_states = [O.bodies[int(i)].state for i in self.unit_id]
        self.unit_states = unit_states
        self.unit_mass = np.array([s.mass for s in unit_states])
        self.unit_mass_pad = np.append(self.unit_mass, np.inf)
        self.unit_size = np.array([u.size for u in plan.units])
        self.unit_inertia = vectors([s.inertia for s in unit_states]) / scale ** 2
        self.inv_mass_pad = np.zeros((n_unit + 1, 3))
        self.inv_mass_pad[:n_unit] = 1.0 / self.unit_mass[:, None]
        self.rot_blocked = np.zeros((n_unit, 3), dtype=bool)
        for u, unit in enumerate(plan.units):
            for k, letter in enumerate("xyz"):
                if letter in unit.blocked:
                    self.inv_mass_pad[u, k] = 0.0
                if letter.upper() in unit.blocked:
                    self.rot_blocked[u, k] = True
        self.partly_blocked = [u for u in range(n_unit) if self.rot_blocked[u].any()]
        # Forces on clumps: YADE sums member forces; the unit force needs the member lever arms.
        self.clump_members = [(u, [int(self.body_id[b]) for b in unit.bodies])
                              for u, unit in enumerate(plan.units) if len(unit.bodies) > 1]
        self.single_units = np.array([u for u, unit in enumerate(plan.units) if len(unit.bodies) == 1],
                                     dtype=np.int64)
        self.single_ids = [int(self.unit_id[u]) for u in self.single_units]
        body_states = [O.bodies[int(i)].state for i in self.body_id]
        self.body_states = body_states
        self.position0 = vectors([s.pos for s in body_states]) / scale
        self.orientation0 = [s.ori for s in body_states]
        self.geometry = Ig2_Polyhedra_Polyhedra_PolyhedraGeom(label="geometry")
        cohesion_first = self.project_step and physics["cohesion"] > 0
        if cohesion_first:
            self.geometry.interactionDetectionFactor = 1.0 + TOUCH_DETECTION_MARGIN + 2.0 * yade_block["shrink"]
        O.engines = [
            ForceResetter(),
            InsertionSortCollider([Bo1_Polyhedra_Aabb()], verletDist=scale * plan.verlet_distance),
            InteractionLoop([self.geometry], [Ip2_PolyhedraMat_PolyhedraMat_PolyhedraPhys()],
                            [Law2_PolyhedraGeom_PolyhedraPhys_Volumetric()]),
            PyRunner(iterPeriod=1, initRun=True, command="_tribo_yade_step()"),
            NewtonIntegrator(gravity=Vector3(*(scale * self.gravity)), damping=yade_block["damping"]),
        ]
        O.dt = plan.time_step
        self.gap_tolerance = COHESION_GAP_FRACTION * float(plan.body_size.min())
        self.keys_prev = {}
        self.ft_prev = np.zeros((1, 3))
        self.gap_prev = np.zeros(1)
        self.touched_prev = np.zeros(1, dtype=bool)
        self.points_prev = np.full(1, -1, dtype=np.int64)    # -1: not counted yet
        # each bond's point (the mean of its contact points) in the frames of its two units
        self.bond_a_prev = np.zeros((1, 3))
        self.bond_b_prev = np.zeros((1, 3))
        # each body's vertices in its YADE frame (principal axes about the centroid), for the
        # contact point count of cohesive pairs
        self.local_vertices = [vectors(O.bodies[int(bid)].shape.v) / scale for bid in self.body_id]
        # and their face planes (surface triangles), for the overlap thickness at a contact point
        planes = [contact_law.face_planes(v, np.array(O.bodies[int(bid)].shape.GetSurfaceTriangulation(),
                                                         dtype=np.int64).reshape(-1, 3))
                  for v, bid in zip(self.local_vertices, self.body_id)]
        self.plane_normal = np.concatenate([p[0] for p in planes])
        self.plane_offset = np.concatenate([p[1] for p in planes])
        self.plane_count = np.array([len(p[1]) for p in planes], dtype=np.int64)
        self.plane_start = np.cumsum(self.plane_count) - self.plane_count
        self.normal_prev = np.zeros((1, 3))
        self.lam_prev = np.zeros((1, 3))
        self.monitor = self.scene["run"]["monitor"]
        self.monitor_units = [u for u, unit in enumerate(plan.units) if unit.group == self.monitor]
        self.last_monitor_force = np.zeros(3)

    def apply_imposed(self, t):
        """Imposed velocity tables, at mid-step (YADE's leapfrog moves with v(t + dt/2))."""
        for u, unit in enumerate(self.plan.units):
            if not unit.imposed:
                continue
            state = O.bodies[int(self.unit_id[u])].state
            vel, angvel = state.vel, np.array(tuple(state.angVel))
            rotation = False
            for dof, table in unit.imposed.items():
                value = formats.table_value(table, t)
                if dof.startswith("r"):
                    angvel[DOF_INDEX[dof]] = value
                    rotation = True
                else:
                    vel[DOF_INDEX[dof]] = self.scale * value
            state.vel = vel
            if rotation:
                set_angular_velocity(state, angvel)

    def apply_forces(self, t):
        """Applied force tables on rigid groups; returns (n_unit, 3) forces and torques applied."""
        n_unit = len(self.plan.units)
        force, torque = np.zeros((n_unit, 3)), np.zeros((n_unit, 3))
        for u, unit in enumerate(self.plan.units):
            for dof, table in unit.applied.items():
                # a rigid group spans every copy of the cell: the scene's force is per copy
                value = self.n_tile * formats.table_value(table, t)
                (torque if dof.startswith("r") else force)[u, DOF_INDEX[dof]] = value
            if unit.applied:
                uid = int(self.unit_id[u])
                O.forces.addF(uid, Vector3(*(self.scale * force[u])))
                O.forces.addT(uid, Vector3(*(self.scale ** 2 * torque[u])))
        return force, torque

    # ------------------------------------------------------------------ the step
    def gather_contacts(self):
        rows = [(i.id1, i.id2, i.cellDist, i.geom, i.phys) for i in O.interactions]
        m = len(rows)
        ids = np.array([(r[0], r[1]) for r in rows], dtype=np.int64).reshape(m, 2)
        cell = vectors([r[2] for r in rows])
        cp = vectors([r[3].contactPoint for r in rows]) / self.scale
        normal = vectors([r[3].normal for r in rows])
        depth = np.array([r[3].equivalentPenetrationDepth for r in rows], dtype=np.float64)
        volume = np.array([r[3].penetrationVolume for r in rows], dtype=np.float64)
        fn_vec = vectors([r[4].normalForce for r in rows]) / self.scale
        if self.project_step:
            fs_vec = np.zeros((m, 3))
        else:
            fs_vec = vectors([r[4].shearForce for r in rows]) / self.scale
        shift = cell * (np.array(O.cell.size) / self.scale if self.periodic else 0.0)
        in_contact = (depth > YADE_DEPTH_THRESHOLD) & (volume > 0)
        return ids, shift, cp, normal, in_contact, fn_vec, fs_vec

    def step(self):
        t0 = time.perf_counter()
        try:
            self._step()
        except BaseException as exc:   # noqa: BLE001 -- re-raised by the main loop after O.pause()
            self.error = exc
            O.pause()
        self.step_seconds += time.perf_counter() - t0

    def _step(self):
        if self.stop_signal is not None:
            O.pause()
            return
        t, dt = O.time, O.dt
        if O.iter == 1 and self.geometry.interactionDetectionFactor != 1.0:
            self.geometry.interactionDetectionFactor = 1.0
        self.apply_imposed(t + 0.5 * dt)
        self.apply_forces(t)
        record_row = t >= self.next_row - 0.5 * dt
        record_snap = bool(self.snapshot_times) and t >= self.snapshot_times[0] - 0.5 * dt
        if self.project_step:
            force_b = self.project_contact_step(dt)
        else:
            self.check_divergence(dt)
        if not self.project_step and record_row:
            ids, shift, cp, normal, in_contact, fn_vec, fs_vec = self.gather_contacts()
            self.monitor_force(ids, fn_vec + fs_vec)
            self.contact_counts.append(int(in_contact.sum()))
            self.interaction_counts.append(len(O.interactions))
        if record_row:
            self.record_row(t)
        if record_snap:
            self.record_snapshot(t)
            self.snapshot_times.pop(0)

    def check_divergence(self, dt):
        """Raise :class:`Diverged` if a unit moves by more than ``DIVERGENCE_FRACTION`` of its
        size in one step (its velocity after the last step times dt)."""
        plan = self.plan
        speed = np.linalg.norm(vectors([s.vel for s in self.unit_states]), axis=1) / self.scale
        moved = speed * dt / self.unit_size
        worst = int(np.argmax(moved))
        if moved[worst] <= DIVERGENCE_FRACTION:
            return
        critical = float(plan.critical_steps.min())
        key = "yade.time_step" if self.scene["yade"]["time_step"] > 0 else "yade.time_step_safety"
        raise Diverged(
            f"{self.scene_path}: {key}: diverged at step {O.iter} (t = {O.time:.3g} s), unit {worst} "
            f"({plan.units[worst].group}) moved {moved[worst]:.3g} of its size in a step: time step "
            f"{dt:.3g} s = {dt / critical:.3g} x the critical {critical:.3g} s, above the stable step")

    def project_contact_step(self, dt):
        plan, physics = self.plan, self.scene["physics"]
        ids, shift, cp, normal, in_contact, fn_vec, _ = self.gather_contacts()
        self.check_divergence(dt)
        m = len(ids)
        self.contact_counts.append(int(in_contact.sum()))
        self.interaction_counts.append(len(O.interactions))
        body_a, body_b = self.id_to_body[ids[:, 0]], self.id_to_body[ids[:, 1]]
        unit_a, unit_b = plan.body_unit[body_a], plan.body_unit[body_b]
        keys = list(zip(ids[:, 0].tolist(), ids[:, 1].tolist()))
        prev = np.array([self.keys_prev.get(k, -1) for k in keys], dtype=np.int64)
        # Where YADE reports no overlap it leaves an unnormalised centre line in `normal`.
        lengths = np.linalg.norm(normal, axis=1)
        normal = normal / np.where(lengths > 0, lengths, 1.0)[:, None]
        known = (prev >= 0) & ~in_contact
        normal[known] = self.normal_prev[prev[known]]

        n_unit = len(plan.units)
        states = self.unit_states
        pos = np.zeros((n_unit + 1, 3))
        vel = np.zeros((n_unit + 1, 3))
        angvel = np.zeros((n_unit + 1, 3))
        pos[:n_unit] = vectors([s.pos for s in states]) / self.scale
        vel[:n_unit] = vectors([s.vel for s in states]) / self.scale
        angvel[:n_unit] = vectors([s.angVel for s in states])
        quat = np.array([tuple(s.ori) for s in states], dtype=np.float64).reshape(n_unit, 4)
        rot = quaternion_matrices(quat)
        inv_inertia = np.zeros((n_unit + 1, 3, 3))
        inv_inertia[:n_unit] = np.einsum("uij,uj,ukj->uik", rot, 1.0 / self.unit_inertia, rot)
        for u in self.partly_blocked:
            free = ~self.rot_blocked[u]
            inertia_world = rot[u] @ np.diag(self.unit_inertia[u]) @ rot[u].T
            block = np.zeros((3, 3))
            if free.any():
                block[np.ix_(free, free)] = np.linalg.inv(inertia_world[np.ix_(free, free)])
            inv_inertia[u] = block

        lever_a = cp - pos[unit_a]
        lever_b = cp - (pos[unit_b] + shift)
        v_rel = (contact_law.contact_velocity(vel, angvel, unit_b, lever_b)
                 - contact_law.contact_velocity(vel, angvel, unit_a, lever_a))
        v_normal = contact_law.dot(v_rel, normal)

        cohesion = physics["cohesion"]
        if cohesion > 0:
            # A bond's cohesion acts at its contact points, material points of both bodies (their
            # mean, as equal parallel forces at the points make one force there): not at YADE's
            # contact point, the centroid of the overlap volume, which an overlap of 1e-5 grains
            # moves across the face at the slightest tilt; cohesion there pulls hardest on the
            # side that overlaps most and cancels the elastic force's restoring moment (at
            # equilibrium exactly), so a bonded block in tension tilted and peeled.
            rot_pad = np.concatenate([rot, np.eye(3)[None]])
            bond_a = np.vstack([self.bond_a_prev, np.zeros((1, 3))])[prev]
            bond_b = np.vstack([self.bond_b_prev, np.zeros((1, 3))])[prev]
            bond_point = 0.5 * (pos[unit_a] + np.einsum("mij,mj->mi", rot_pad[unit_a], bond_a)
                                + pos[unit_b] + shift + np.einsum("mij,mj->mi", rot_pad[unit_b], bond_b))
            bonded = self.points_prev[prev] > 0
            bond_lever_a, bond_lever_b = bond_point - pos[unit_a], bond_point - (pos[unit_b] + shift)
            v_bond = (contact_law.contact_velocity(vel, angvel, unit_b, bond_lever_b)
                      - contact_law.contact_velocity(vel, angvel, unit_a, bond_lever_a))
            v_gap = np.where(bonded, contact_law.dot(v_bond, normal), v_normal)
            touched, gap = contact_law.cohesion_state(
                in_contact, self.touched_prev[prev], self.gap_prev[prev], v_gap, dt, self.gap_tolerance)
            touched &= in_contact | (prev >= 0)
            points = np.where(touched, self.points_prev[prev], -1)
            for k in np.flatnonzero(touched & (points < 0)):
                points[k], bond_point[k] = self.bond(body_a[k], body_b[k], shift[k], normal[k])
                bond_a[k] = rot_pad[unit_a[k]].T @ (bond_point[k] - pos[unit_a[k]])
                bond_b[k] = rot_pad[unit_b[k]].T @ (bond_point[k] - pos[unit_b[k]] - shift[k])
            bond_lever_a, bond_lever_b = bond_point - pos[unit_a], bond_point - (pos[unit_b] + shift)
        else:
            touched, gap = np.zeros(m, dtype=bool), np.zeros(m)
            points = np.zeros(m, dtype=np.int64)
            bond_a = bond_b = bond_lever_a = bond_lever_b = np.zeros((m, 3))
        fe = np.where(in_contact, np.linalg.norm(fn_vec, axis=1), 0.0)
        kn, kt, c = model.contact_coefficients(plan, body_a, body_b, self.unit_mass_pad)
        c = np.where(in_contact, c * np.sqrt(self.stiffness_fraction(in_contact, fe, kn, body_a, body_b,
                                                                       shift, cp, normal)), 0.0)

        # Other forces on the units this step (YADE's elastic normal forces, gravity, applied
        # forces, cohesion), for the free velocity of the implicit damping.
        # Fault 2: YADE's law puts the torque of the normal force on B with B's unshifted
        # position; the right lever is cp - (pos_B + shift), so add -shift x F_B. It goes into
        # the free velocity of the damping solve as well, or the damping sees a phantom spin.
        torque_fix = np.zeros((n_unit + 1, 3))
        through = np.any(shift != 0.0, axis=1) & (unit_b >= 0)
        if np.any(through):
            np.add.at(torque_fix, unit_b[through], -contact_law.cross(shift[through], fn_vec[through]))
        torque_fix[-1] = 0.0
        # O.forces already holds the applied forces (apply_forces ran first this step); gravity
        # is NewtonIntegrator's, added later, so it is added here.
        force_o, torque_o = self.unit_forces(pos)
        force_o[:n_unit] += self.unit_mass[:, None] * self.gravity
        torque_o += torque_fix
        coh_force = -(cohesion * np.maximum(points, 0) * touched)[:, None] * normal
        f_coh, t_coh = contact_law.apply_jacobian_transpose(coh_force, unit_a, unit_b, bond_lever_a, bond_lever_b,
                                                            n_unit + 1)
        vel_free = vel + dt * self.inv_mass_pad * (force_o + f_coh)
        angvel_free = angvel + dt * np.einsum("uij,uj->ui", inv_inertia, torque_o + t_coh)
        # A contact whose spring alone already slips gets no tangential dashpot: the implicit
        # solve would otherwise stop it within the step and, through the lever arms, take
        # normal force away from it.
        ft_prev = np.vstack([self.ft_prev, np.zeros((1, 3))])[prev]
        spring_trial, _ = contact_law.friction_forces(ft_prev, normal, v_rel, kt, np.full(m, np.inf), dt,
                                                      np.zeros((m, 3)))
        sliding = np.linalg.norm(spring_trial, axis=1) >= physics["friction"] * fe
        c_tangent = np.where(sliding, 0.0, c * (kt / kn))
        lam, iterations = contact_law.solve_damping(c, c_tangent, normal, unit_a, unit_b, lever_a, lever_b,
                                                    vel_free, angvel_free, self.inv_mass_pad, inv_inertia, dt)
        self.damping_iterations += iterations
        lam_n = contact_law.dot(lam, normal)
        lam_t = lam - lam_n[:, None] * normal
        # The dashpot never pulls harder than the elastic force pushes: the total normal force
        # does not pull. (Letting the implicit dashpot pull beyond it, for restitution 0, stops
        # the chain bounce of impact_10ms but makes every separating contact sticky: c = beta k
        # with beta ~ 1 us resists 1 m/s shearing like an overlap of ~1 um, and the tiny shear
        # test's friction went from 0.49-0.57 to 1.35-3.0. Not done: the chain still bounces at
        # ~ dt / beta of the impact speed.)
        lam_n = np.maximum(lam_n, -fe)
        ft, f_tangent = contact_law.friction_forces(ft_prev, normal, v_rel, kt, physics["friction"] * (fe + lam_n),
                                                    dt, lam_t)
        ft[~in_contact] = 0.0
        force_b = (lam_n[:, None] * normal + f_tangent) * in_contact[:, None]

        f_units, t_units = contact_law.apply_jacobian_transpose(force_b, unit_a, unit_b, lever_a, lever_b,
                                                                n_unit + 1)
        f_units += f_coh
        t_units += torque_fix + t_coh
        force_b = force_b + coh_force
        for u in np.flatnonzero(np.any(f_units[:n_unit] != 0, axis=1) | np.any(t_units[:n_unit] != 0, axis=1)):
            uid = int(self.unit_id[u])
            O.forces.addF(uid, Vector3(*(self.scale * f_units[u])))
            O.forces.addT(uid, Vector3(*(self.scale ** 2 * t_units[u])))

        self.monitor_force(ids, fn_vec + force_b)
        self.keys_prev = {k: r for r, k in enumerate(keys)}
        self.ft_prev, self.gap_prev, self.touched_prev = ft, np.append(gap, 0.0), np.append(touched, False)
        self.normal_prev = normal
        self.lam_prev = lam
        self.points_prev = np.append(points, -1)
        self.bond_a_prev, self.bond_b_prev = bond_a, bond_b
        return force_b

    def bond(self, a, b, shift, normal):
        """(points, point (3,) m) of a pair that starts carrying cohesion: its contact points,
        counted as the NSCD engine keeps them, and their mean, where the bond's cohesion acts.

        ``physics.cohesion`` is a force per contact point (CONTRACT); YADE has one interaction
        per pair, so a pair gets ``points x cohesion``. The count (1 to 4: vertex, edge, face
        contact) and the point, fixed in both bodies, are taken when the pair starts carrying
        cohesion and kept while it does.
        """
        a, b = int(a), int(b)
        size = min(self.plan.body_size[a], self.plan.body_size[b])
        va, vb = self.world_vertices(a), self.world_vertices(b) + shift
        tolerance = contact_law.FEATURE_TOLERANCE * size
        n = contact_law.contact_normal(va, vb, normal, 1e-3 * tolerance)
        points = contact_law.contact_points(va, vb, n, tolerance)
        if len(points) == 0:
            return 0, 0.5 * (va.mean(axis=0) + vb.mean(axis=0))
        return len(points), points.mean(axis=0)

    def stiffness_fraction(self, in_contact, fe, kn, body_a, body_b, shift, cp, normal):
        """(m,) the normal stiffness of each contact, ``fe / thickness`` of its overlap (the
        volumetric law's secant stiffness: E / L times the overlap's area), over the nominal ``kn``
        of a face of the smaller body, at most 1 (1 where it cannot be told).

        The dashpots are made for the nominal stiffness; a sliver contact (a sliding cube's edge
        meeting the next floor slab at a seam, 1e-3 of a face) got a full face's dashpot along a
        normal YADE tilts by the sliver's aspect (7e-4 rad), which turned the 20 m/s sliding into
        a 0.014 m/s approach: impulses of 100 times the weight, a spin, the cube hopping. Scaled
        by the square root of this fraction, each dashpot keeps the damping ratio designed for
        its contact's own stiffness.
        """
        out = np.ones(len(fe))
        rows = np.flatnonzero(in_contact & (fe > 0))
        if len(rows) == 0:
            return out
        a, b = body_a[rows], body_b[rows]
        bodies = np.unique(np.concatenate([a, b]))
        n_body = len(self.body_states)
        pos, rot = np.zeros((n_body, 3)), np.zeros((n_body, 3, 3))
        states = [self.body_states[i] for i in bodies]
        pos[bodies] = vectors([st.pos for st in states]) / self.scale
        rot[bodies] = quaternion_matrices(np.array([tuple(st.ori) for st in states],
                                                   dtype=np.float64).reshape(len(bodies), 4))
        thickness = contact_law.overlap_thickness(self.plane_normal, self.plane_offset, self.plane_start,
                                                  self.plane_count, rot, pos, a, b, shift[rows], cp[rows],
                                                  normal[rows])
        ratio = fe[rows] / (kn[rows] * thickness)
        out[rows] = np.where(np.isfinite(ratio) & (thickness > 0), np.clip(ratio, 0.0, 1.0), 1.0)
        return out

    def world_vertices(self, body):
        """(k, 3) m, the vertices of sample body ``body`` where YADE has it now."""
        state = self.body_states[body]
        rot = quaternion_matrices(np.array([tuple(state.ori)], dtype=np.float64))[0]
        return np.array(tuple(state.pos)) / self.scale + self.local_vertices[body] @ rot.T

    def unit_forces(self, pos):
        """Forces and torques YADE has put on each unit so far this step, (n_unit + 1, 3) each."""
        n_unit = len(self.plan.units)
        force, torque = np.zeros((n_unit + 1, 3)), np.zeros((n_unit + 1, 3))
        if len(self.single_ids):
            force[self.single_units] = vectors([O.forces.f(i) for i in self.single_ids]) / self.scale
            torque[self.single_units] = vectors([O.forces.t(i) for i in self.single_ids]) / self.scale ** 2
        for u, member_ids in self.clump_members:
            f = vectors([O.forces.f(i) for i in member_ids]) / self.scale
            t = vectors([O.forces.t(i) for i in member_ids]) / self.scale ** 2
            p = vectors([O.bodies[i].state.pos for i in member_ids]) / self.scale
            force[u] = f.sum(axis=0)
            torque[u] = t.sum(axis=0) + contact_law.cross(p - pos[u], f).sum(axis=0)
        return force, torque

    def monitor_force(self, ids, force_on_b):
        if not self.monitor:
            self.last_monitor_force = np.full(3, np.nan)
            return
        body_a, body_b = self.id_to_body[ids[:, 0]], self.id_to_body[ids[:, 1]]
        inside = self.body_in_group[self.monitor]
        sign = inside[body_b].astype(np.float64) - inside[body_a].astype(np.float64)
        self.last_monitor_force = (sign[:, None] * force_on_b).sum(axis=0) / self.n_tile

    # ------------------------------------------------------------------ recording
    def monitor_motion(self):
        if not self.monitor:
            return np.full(3, np.nan), np.full(3, np.nan)
        if self.monitor_units:
            us = self.monitor_units
            mass = self.unit_mass[us]
            p = vectors([self.unit_states[u].pos for u in us]) / self.scale
            v = vectors([self.unit_states[u].vel for u in us]) / self.scale
            return mass @ p / mass.sum() - self.plan.tile_offsets.mean(axis=0), mass @ v / mass.sum()
        members = np.flatnonzero(self.body_in_group[self.monitor])
        volume = self.sample.volume[members]
        p = vectors([self.body_states[b].pos for b in members]) / self.scale
        v = vectors([self.body_states[b].vel for b in members]) / self.scale
        return volume @ p / volume.sum() - self.plan.tile_offsets.mean(axis=0), volume @ v / volume.sum()

    def record_row(self, t):
        p, v = self.monitor_motion()
        self.writer.add_row(t, self.last_monitor_force, p, v)
        interval = self.scene["run"]["series_interval"]
        self.next_row = (math.floor(t / interval + 0.5) + 1) * interval

    def record_snapshot(self, t):
        n = self.plan.n_body
        states = self.body_states[:n]
        pos = vectors([s.pos for s in states]) / self.scale
        position = self.original.centroid + (pos - self.position0[:n])
        velocity = vectors([s.vel for s in states]) / self.scale
        angular = vectors([s.angVel for s in states])
        rel = [s.ori * q0.conjugate() for s, q0 in zip(states, self.orientation0)]
        xyzw = np.array([tuple(q) for q in rel], dtype=np.float64).reshape(len(states), 4)
        orientation = np.concatenate([xyzw[:, 3:], xyzw[:, :3]], axis=1)
        self.writer.add_snapshot(t, position, velocity, angular, orientation)

    # ------------------------------------------------------------------ driving
    def run(self):
        plan = self.plan
        for line in plan.log:
            print(f"yade_runs: {line}", file=sys.stderr)
        print(f"yade_runs: {self.sample.n_body} bodies in YADE, {len(plan.units)} dynamic units, "
              f"{plan.n_steps} steps of {plan.time_step:.4g} s", file=sys.stderr)
        self.writer.flush(completed=False)
        start = last_flush = last_progress = time.monotonic()
        cpu_start = time.process_time()
        chunk = 1
        while O.iter < plan.n_steps:
            if self.stop_signal is not None:
                break
            n = min(chunk, plan.n_steps - O.iter)
            t0 = time.monotonic()
            O.run(n, True)
            if self.error is not None:
                break
            took = time.monotonic() - t0
            chunk = max(1, min(int(chunk * 2), int(n * 1.0 / max(took, 1e-9)) + 1))
            now = time.monotonic()
            self.writer.steps, self.writer.wall_seconds = O.iter, now - start
            if now - last_progress >= PROGRESS_SECONDS or O.iter >= plan.n_steps:
                rate = O.iter / max(now - start, 1e-9)
                eta = (plan.n_steps - O.iter) / max(rate, 1e-9)
                print(f"yade_runs: step {O.iter}/{plan.n_steps} t = {O.time:.4g} s "
                      f"({100.0 * O.iter / plan.n_steps:.1f}%) {rate:.1f} steps/s ETA {eta:.0f} s",
                      file=sys.stderr, flush=True)
                last_progress = now
            if now - last_flush >= FLUSH_SECONDS:
                self.writer.flush(completed=False)
                last_flush = now
        done = O.iter >= plan.n_steps and self.error is None and self.stop_signal is None
        if done and self.next_row <= O.time + 0.5 * O.dt:
            self.record_row(O.time)
        while done and self.snapshot_times and self.snapshot_times[0] <= O.time + 0.5 * O.dt:
            self.record_snapshot(O.time)
            self.snapshot_times.pop(0)
        self.writer.steps, self.writer.wall_seconds = O.iter, time.monotonic() - start
        if self.contact_counts:
            self.writer.extra["contacts"] = np.array(self.contact_counts, dtype=np.int64)
            self.writer.extra["interactions"] = np.array(self.interaction_counts, dtype=np.int64)
        self.writer.attrs["cpu_seconds"] = float(time.process_time() - cpu_start)
        self.writer.attrs["damping_iterations"] = int(self.damping_iterations)
        self.writer.attrs["project_step_seconds"] = float(self.step_seconds)
        self.writer.close(completed=done)
        if isinstance(self.error, Diverged):
            print(f"error: {self.error} (results: completed = false)", file=sys.stderr)
            return 1
        if self.error is not None:
            raise self.error
        if self.stop_signal is not None:
            print(f"yade_runs: stopped by signal {self.stop_signal} at step {O.iter}; "
                  f"results kept with completed = false", file=sys.stderr)
            return 3
        rate = O.iter / max(self.writer.wall_seconds, 1e-9)
        print(f"yade_runs: done, {O.iter} steps in {self.writer.wall_seconds:.1f} s ({rate:.1f} steps/s; "
              f"{self.step_seconds:.1f} s in the PyRunner step)", file=sys.stderr)
        return 0


def arguments():
    """(scene path, results path, overrides) from the command line or a yade-batch table line."""
    args = [a for a in sys.argv[1:]]
    if len(args) == 2:
        return args[0], args[1], {}
    if os.environ.get("YADE_BATCH") and not args:
        from yade_runs import batch
        return batch.job_from_environment(os.environ["YADE_BATCH"])
    raise SystemExit("usage: yade -n -x yade_runs/run_scene.py SCENE.toml RESULTS.h5")


def main():
    if any(a in ("-h", "--help") for a in sys.argv[1:]):
        print(__doc__)
        return 0
    try:
        scene_path, results_path, overrides = arguments()
        if overrides:
            from yade_runs import batch
            scene, sample = batch.load_scene_with_overrides(scene_path, overrides)
        else:
            scene, sample = formats.load_scene(scene_path)
        threads = scene["yade"]["threads"]
        if threads != O.numThreads:
            raise formats.FormatError(scene_path, "yade.threads",
                                      f"{threads} asked but YADE runs {O.numThreads}: start it with -j{threads}")
        plan = model.build_plan(scene, sample, scene_path)
    except formats.FormatError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    run = Run(plan, sample, results_path, scene_path)
    if overrides:
        run.writer.attrs["batch_params"] = json.dumps(overrides)
    import builtins
    builtins._tribo_yade_step = run.step

    def on_signal(signum, frame):
        run.stop_signal = signum
    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    return run.run()


if __name__ == "__main__":
    sys.exit(main())
