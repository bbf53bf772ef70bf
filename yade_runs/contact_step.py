"""The contact step: the project's contact law run on YADE's interactions every step.

YADE's own law (``Law2_PolyhedraGeom_PolyhedraPhys_Volumetric``) gives the elastic normal force
only; :meth:`ContactStep.project` adds, per interaction, Coulomb friction, cohesion per contact
point acting at the bond's points, implicit damping scaled to each contact's own stiffness and
the torque with the periodic lever arm (YADE's fault 2), all from :mod:`contact_law`, and keeps
what the next step needs (springs, gaps, bonds) keyed by the pair's YADE ids. Every step it first
checks that the last one was stable (:class:`Diverged`). Runs inside YADE's Python.
"""
import numpy as np

from yade.wrapper import O
from yade.minieigenHP import Vector3

from yade_runs import contact_law, model
from yade_runs.build import quaternion_matrices, vectors

# Interactions whose geometry reports less than this equivalent depth carry no force (the
# threshold of YADE's own Law2_PolyhedraGeom_PolyhedraPhys_Volumetric).
YADE_DEPTH_THRESHOLD = 1e-18
# A cohesive pair that has touched lets go once it has opened by this fraction of the smallest
# grain size beyond zero overlap.
COHESION_GAP_FRACTION = 1e-4
# Divergence guard: the run stops (completed = false, exit 1) once a unit moves by more than this
# fraction of its size in one step: far beyond any stable step's motion, and before YADE's
# collider meets bodies thrown across many periods (where it spins in handleBoundInversionPeri).
DIVERGENCE_FRACTION = 0.25


class Diverged(RuntimeError):
    """The motion blew up: the time step is above the stable one (one-line message)."""


class ContactStep:
    """The per-step contact work on a :class:`build.YadeScene`, and its memory between steps.

    Memory, one row per interaction of the last step (in its order, plus a zero padding row for
    "new pair"): tangential spring ``ft_prev`` (m + 1, 3) N, normal ``normal_prev`` (m, 3), damping
    impulse ``lam_prev`` (m, 3), cohesive gap ``gap_prev`` m, ``touched_prev``, contact points
    ``points_prev`` (-1: not counted) and each bond's point in the frames of its two units
    (``bond_a_prev``, ``bond_b_prev``, m); ``keys_prev`` maps a pair of YADE ids to its row.
    Counts per step (project) or per series row (YADE's law): ``contact_counts`` (overlapping
    pairs), ``interaction_counts`` (pairs YADE's geometry functor checks, real or not).
    """

    def __init__(self, built, scene_path="<scene>"):
        self.built, self.plan, self.scene = built, built.plan, built.scene
        self.scene_path = scene_path
        self.project_step = built.project_step
        self.contact_counts = []
        self.interaction_counts = []
        self.damping_iterations = 0
        self.gap_tolerance = COHESION_GAP_FRACTION * float(self.plan.body_size.min())
        self.keys_prev = {}
        self.ft_prev = np.zeros((1, 3))
        self.gap_prev = np.zeros(1)
        self.touched_prev = np.zeros(1, dtype=bool)
        self.points_prev = np.full(1, -1, dtype=np.int64)    # -1: not counted yet
        # each bond's point (the mean of its contact points) in the frames of its two units
        self.bond_a_prev = np.zeros((1, 3))
        self.bond_b_prev = np.zeros((1, 3))
        self.normal_prev = np.zeros((1, 3))
        self.lam_prev = np.zeros((1, 3))

    def count(self, in_contact):
        """Record the number of overlapping pairs and of YADE's interactions now."""
        self.contact_counts.append(int(in_contact.sum()))
        self.interaction_counts.append(len(O.interactions))

    def gather_contacts(self):
        """YADE's interactions: (ids (m, 2) YADE ids, shift (m, 3) m of body B's cell image,
        contact point (m, 3) m, normal (m, 3) as YADE gives it, in_contact (m,) bool,
        elastic normal force (m, 3) N on B, YADE's shear force (m, 3) N, zero with the project step)."""
        built = self.built
        rows = [(i.id1, i.id2, i.cellDist, i.geom, i.phys) for i in O.interactions]
        m = len(rows)
        ids = np.array([(r[0], r[1]) for r in rows], dtype=np.int64).reshape(m, 2)
        cell = vectors([r[2] for r in rows])
        cp = vectors([r[3].contactPoint for r in rows]) / built.scale
        normal = vectors([r[3].normal for r in rows])
        depth = np.array([r[3].equivalentPenetrationDepth for r in rows], dtype=np.float64)
        volume = np.array([r[3].penetrationVolume for r in rows], dtype=np.float64)
        fn_vec = vectors([r[4].normalForce for r in rows]) / built.scale
        if self.project_step:
            fs_vec = np.zeros((m, 3))
        else:
            fs_vec = vectors([r[4].shearForce for r in rows]) / built.scale
        shift = cell * (np.array(O.cell.size) / built.scale if built.periodic else 0.0)
        in_contact = (depth > YADE_DEPTH_THRESHOLD) & (volume > 0)
        return ids, shift, cp, normal, in_contact, fn_vec, fs_vec

    def check_divergence(self, dt):
        """Raise :class:`Diverged` if a unit moves by more than ``DIVERGENCE_FRACTION`` of its
        size in one step (its velocity after the last step times dt)."""
        built = self.built
        plan = self.plan
        speed = np.linalg.norm(vectors([s.vel for s in built.unit_states]), axis=1) / built.scale
        moved = speed * dt / built.unit_size
        worst = int(np.argmax(moved))
        if moved[worst] <= DIVERGENCE_FRACTION:
            return
        critical = float(plan.critical_steps.min())
        key = "yade.time_step" if self.scene["yade"]["time_step"] > 0 else "yade.time_step_safety"
        raise Diverged(
            f"{self.scene_path}: {key}: diverged at step {O.iter} (t = {O.time:.3g} s), unit {worst} "
            f"({plan.units[worst].group}) moved {moved[worst]:.3g} of its size in a step: time step "
            f"{dt:.3g} s = {dt / critical:.3g} x the critical {critical:.3g} s, above the stable step")

    def project(self, dt):
        """The project's contact step on YADE's interactions (contact_law.py): friction, cohesion at
        the bonds' points, implicit damping, the periodic torque; adds the forces to O.forces.
        Returns (ids (m, 2), force (m, 3) N on body B of each interaction, elastic included).
        Raises :class:`Diverged` first if the last step was unstable."""
        built = self.built
        plan, physics = self.plan, self.scene["physics"]
        ids, shift, cp, normal, in_contact, fn_vec, _ = self.gather_contacts()
        self.check_divergence(dt)
        m = len(ids)
        self.count(in_contact)
        body_a, body_b = built.id_to_body[ids[:, 0]], built.id_to_body[ids[:, 1]]
        unit_a, unit_b = plan.body_unit[body_a], plan.body_unit[body_b]
        keys = list(zip(ids[:, 0].tolist(), ids[:, 1].tolist()))
        prev = np.array([self.keys_prev.get(k, -1) for k in keys], dtype=np.int64)
        # Where YADE reports no overlap it leaves an unnormalised centre line in `normal`.
        lengths = np.linalg.norm(normal, axis=1)
        normal = normal / np.where(lengths > 0, lengths, 1.0)[:, None]
        known = (prev >= 0) & ~in_contact
        normal[known] = self.normal_prev[prev[known]]

        n_unit = len(plan.units)
        states = built.unit_states
        pos = np.zeros((n_unit + 1, 3))
        vel = np.zeros((n_unit + 1, 3))
        angvel = np.zeros((n_unit + 1, 3))
        pos[:n_unit] = vectors([s.pos for s in states]) / built.scale
        vel[:n_unit] = vectors([s.vel for s in states]) / built.scale
        angvel[:n_unit] = vectors([s.angVel for s in states])
        quat = np.array([tuple(s.ori) for s in states], dtype=np.float64).reshape(n_unit, 4)
        rot = quaternion_matrices(quat)
        inv_inertia = np.zeros((n_unit + 1, 3, 3))
        inv_inertia[:n_unit] = np.einsum("uij,uj,ukj->uik", rot, 1.0 / built.unit_inertia, rot)
        for u in built.partly_blocked:
            free = ~built.rot_blocked[u]
            inertia_world = rot[u] @ np.diag(built.unit_inertia[u]) @ rot[u].T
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
                in_contact, self.touched_prev[prev], self.gap_prev[prev], v_gap, dt,
                # a tensile bond lets go at its strength (contact_law.tensile_bond), not at a gap
                np.inf if self.scene["yade"]["cohesion_bond"] == "tensile" else self.gap_tolerance)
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
        kn, kt, c = model.contact_coefficients(plan, body_a, body_b, built.unit_mass_pad)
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
        force_o, torque_o = built.unit_forces(pos)
        force_o[:n_unit] += built.unit_mass[:, None] * built.gravity
        torque_o += torque_fix
        strength = cohesion * np.maximum(points, 0) * touched
        if self.scene["yade"]["cohesion_bond"] == "tensile" and cohesion > 0:
            pull, broken = contact_law.tensile_bond(strength, kn, gap, in_contact)
            touched = touched & ~broken
            points = np.where(broken, -1, points)
            gap = np.where(broken, 0.0, gap)
            cap_cohesion = strength * in_contact
        else:
            pull, cap_cohesion = strength, np.zeros(m)
        coh_force = -pull[:, None] * normal
        f_coh, t_coh = contact_law.apply_jacobian_transpose(coh_force, unit_a, unit_b, bond_lever_a, bond_lever_b,
                                                            n_unit + 1)
        vel_free = vel + dt * built.inv_mass_pad * (force_o + f_coh)
        angvel_free = angvel + dt * np.einsum("uij,uj->ui", inv_inertia, torque_o + t_coh)
        # A contact whose spring alone already slips gets no tangential dashpot: the implicit
        # solve would otherwise stop it within the step and, through the lever arms, take
        # normal force away from it.
        ft_prev = np.vstack([self.ft_prev, np.zeros((1, 3))])[prev]
        spring_trial, _ = contact_law.friction_forces(ft_prev, normal, v_rel, kt, np.full(m, np.inf), dt,
                                                      np.zeros((m, 3)))
        sliding = np.linalg.norm(spring_trial, axis=1) >= physics["friction"] * (fe + cap_cohesion)
        c_tangent = np.where(sliding, 0.0, c * (kt / kn))
        lam, iterations = contact_law.solve_damping(c, c_tangent, normal, unit_a, unit_b, lever_a, lever_b,
                                                    vel_free, angvel_free, built.inv_mass_pad, inv_inertia, dt)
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
        ft, f_tangent = contact_law.friction_forces(ft_prev, normal, v_rel, kt,
                                                    physics["friction"] * (fe + lam_n + cap_cohesion), dt, lam_t)
        ft[~in_contact] = 0.0
        force_b = (lam_n[:, None] * normal + f_tangent) * in_contact[:, None]

        f_units, t_units = contact_law.apply_jacobian_transpose(force_b, unit_a, unit_b, lever_a, lever_b,
                                                                n_unit + 1)
        f_units += f_coh
        t_units += torque_fix + t_coh
        force_b = force_b + coh_force
        for u in np.flatnonzero(np.any(f_units[:n_unit] != 0, axis=1) | np.any(t_units[:n_unit] != 0, axis=1)):
            uid = int(built.unit_id[u])
            O.forces.addF(uid, Vector3(*(built.scale * f_units[u])))
            O.forces.addT(uid, Vector3(*(built.scale ** 2 * t_units[u])))

        self.keys_prev = {k: r for r, k in enumerate(keys)}
        self.ft_prev, self.gap_prev, self.touched_prev = ft, np.append(gap, 0.0), np.append(touched, False)
        self.normal_prev = normal
        self.lam_prev = lam
        self.points_prev = np.append(points, -1)
        self.bond_a_prev, self.bond_b_prev = bond_a, bond_b
        return ids, fn_vec + force_b

    def bond(self, a, b, shift, normal):
        """(points, point (3,) m) of a pair that starts carrying cohesion: its contact points,
        counted as the NSCD engine keeps them, and their mean, where the bond's cohesion acts.

        ``physics.cohesion`` is a force per contact point (CONTRACT); YADE has one interaction
        per pair, so a pair gets ``points x cohesion``. The count (1 to 4: vertex, edge, face
        contact) and the point, fixed in both bodies, are taken when the pair starts carrying
        cohesion and kept while it does.
        """
        built = self.built
        a, b = int(a), int(b)
        size = min(self.plan.body_size[a], self.plan.body_size[b])
        va, vb = built.world_vertices(a), built.world_vertices(b) + shift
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
        built = self.built
        out = np.ones(len(fe))
        rows = np.flatnonzero(in_contact & (fe > 0))
        if len(rows) == 0:
            return out
        a, b = body_a[rows], body_b[rows]
        bodies = np.unique(np.concatenate([a, b]))
        n_body = len(built.body_states)
        pos, rot = np.zeros((n_body, 3)), np.zeros((n_body, 3, 3))
        states = [built.body_states[i] for i in bodies]
        pos[bodies] = vectors([st.pos for st in states]) / built.scale
        rot[bodies] = quaternion_matrices(np.array([tuple(st.ori) for st in states],
                                                   dtype=np.float64).reshape(len(bodies), 4))
        thickness = contact_law.overlap_thickness(built.plane_normal, built.plane_offset, built.plane_start,
                                                  built.plane_count, rot, pos, a, b, shift[rows], cp[rows],
                                                  normal[rows])
        ratio = fe[rows] / (kn[rows] * thickness)
        out[rows] = np.where(np.isfinite(ratio) & (thickness > 0), np.clip(ratio, 0.0, 1.0), 1.0)
        return out
