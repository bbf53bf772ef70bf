"""YADE runs of hand-made box scenes against analytic answers (issue 3, "It must show").

Each test writes a sample of boxes and a scene, runs ``yade -n -x yade_runs/run_scene.py`` in a
clean environment (no venv) and reads the results with ``tribogen.formats.read_results``.
Stiffness is reduced (E = 1e7 Pa, mm boxes) where the physics does not depend on it, so each run
takes seconds. Skipped only when the ``yade`` executable is absent.
"""
import math

import numpy as np
import pytest

from tribogen import formats
from yade_runs import handmade

pytestmark = [pytest.mark.yade,
              pytest.mark.skipif(handmade.yade_executable() is None, reason="yade is not installed")]

A = 1e-3                  # box edge, m
G = 9.81                  # m/s^2
DENSITY = 1000.0          # kg/m^3
YOUNG = 1e7               # Pa: with L = A, k = E A = 1e4 N/m and a static overlap of 1e-9 m
STATIC_OVERLAP = DENSITY * A ** 3 * G / (YOUNG * A)
FLOOR = ((-0.01, -0.01, -0.002), (0.01, 0.01, 0.0), "floor")


def box_at(x, y, z, group, size=A):
    return ((x, y, z), (x + size, y + size, z + size), group)


def run_scene(tmp_path, boxes, groups, scene, lx=0.02, ly=0.02, periodic_x=False, periodic_y=False,
              name="run"):
    """Write sample + scene under tmp_path, run YADE, return the Results."""
    handmade.write_box_sample(tmp_path / f"{name}.h5", boxes, {g: i for i, g in enumerate(groups)},
                              lx, ly, periodic_x, periodic_y)
    scene = dict(scene, sample={"path": f"{name}.h5"})
    scene.setdefault("yade", {}).update(young=YOUNG, stiffness_length=A)
    handmade.write_scene(tmp_path / f"{name}.toml", scene)
    out = tmp_path / f"{name}_results.h5"
    proc = handmade.run_yade(tmp_path / f"{name}.toml", out, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    results = formats.read_results(out)
    assert results.attrs["completed"]
    return results


def final_snapshot(results):
    return results.snapshots[-1][1]


def test_sliding_block_stops_at_mu_g_while_a_resting_block_stays(tmp_path):
    """v0 on a floor with mu: decelerates at mu g, stops at v0^2 / (2 mu g); the other never moves.

    Fault 1 (YADE's law shares one shear force among all contacts) would push the resting block.
    """
    mu, v0 = 0.5, 0.05
    stop_time = v0 / (mu * G)
    boxes = [FLOOR, box_at(-0.008, -0.001, -STATIC_OVERLAP, "slider"),
             box_at(0.006, 0.004, -STATIC_OVERLAP, "rest")]
    scene = {"physics": {"gravity": [0.0, 0.0, -G], "density": DENSITY, "friction": mu},
             "groups": {"floor": {"motion": "fixed"},
                        "slider": {"motion": "free", "initial_velocity": [v0, 0.0, 0.0]},
                        "rest": {"motion": "free"}},
             "run": {"duration": 1.15 * stop_time, "series_interval": stop_time / 20,
                     "snapshot_times": [0.0, 1.15 * stop_time], "monitor": "slider"}}
    r = run_scene(tmp_path, boxes, ["floor", "slider", "rest"], scene)
    t, vx = r.series["time"], r.series["velocity"][:, 0]
    sliding = (t > 0.1 * stop_time) & (t < 0.8 * stop_time)
    deceleration = -np.polyfit(t[sliding], vx[sliding], 1)[0]
    assert deceleration == pytest.approx(mu * G, rel=0.02)
    travel = final_snapshot(r)["position"][1, 0] - r.snapshots[0][1]["position"][1, 0]
    assert travel == pytest.approx(v0 ** 2 / (2 * mu * G), rel=0.02)
    rest_moved = np.abs(final_snapshot(r)["position"][2, :2] - r.snapshots[0][1]["position"][2, :2]).max()
    assert rest_moved < 1e-9 * A      # YADE's own law moves it by ~1e-7 A (check_faults.py)
    # the contact force on the slider: its weight up, mu times it against the motion
    fx, fz = r.series["force"][sliding, 0], r.series["force"][sliding, 2]
    weight = DENSITY * A ** 3 * G
    assert fz.mean() == pytest.approx(weight, rel=0.01)
    assert np.allclose(fx, -mu * fz, rtol=0.01)      # sliding: on the Coulomb cone


@pytest.mark.parametrize("angle_deg", [20.0, 35.0])
def test_block_on_incline_sticks_below_friction_angle_and_slides_above(tmp_path, angle_deg):
    """Tilted gravity: stick when tan(angle) < mu, else slide at g (sin - mu cos)."""
    mu = 0.5
    angle = math.radians(angle_deg)
    gravity = [G * math.sin(angle), 0.0, -G * math.cos(angle)]
    duration = 0.01
    boxes = [FLOOR, box_at(-0.005, -0.0005, -STATIC_OVERLAP * math.cos(angle), "block")]
    scene = {"physics": {"gravity": gravity, "density": DENSITY, "friction": mu},
             "groups": {"floor": {"motion": "fixed"}, "block": {"motion": "free"}},
             "run": {"duration": duration, "series_interval": duration / 20, "monitor": "block"}}
    r = run_scene(tmp_path, boxes, ["floor", "block"], scene)
    t, vx = r.series["time"], r.series["velocity"][:, 0]
    if math.tan(angle) < mu:
        # no more than the tangential spring's deflection (kt = 0.3 E A under the block's weight)
        deflection = DENSITY * A ** 3 * G * math.sin(angle) / (0.3 * YOUNG * A)
        assert abs(r.series["position"][-1, 0] - r.series["position"][0, 0]) < 5 * deflection
    else:
        late = t > 0.2 * duration
        acceleration = np.polyfit(t[late], vx[late], 1)[0]
        assert acceleration == pytest.approx(G * (math.sin(angle) - mu * math.cos(angle)), rel=0.02)


def test_resting_stack_floor_reaction_equals_its_weight(tmp_path):
    """A heavy block on two light ones, restitution 0: the floor carries the stack's weight.

    The heavy block (50 times denser) is the case a per-contact damping leaves ringing.
    """
    heavy = 50.0
    boxes = [FLOOR, box_at(0.0, 0.0, 0.0, "light"), box_at(0.0, 0.0, A, "light"),
             box_at(0.0, 0.0, 2 * A + 0.02 * A, "heavy")]
    duration = 0.012
    scene = {"physics": {"gravity": [0.0, 0.0, -G], "density": DENSITY, "friction": 0.5, "restitution": 0.0},
             "groups": {"floor": {"motion": "fixed"}, "light": {"motion": "free"},
                        "heavy": {"motion": "free", "density": heavy * DENSITY}},
             "run": {"duration": duration, "series_interval": duration / 60, "monitor": "floor"}}
    r = run_scene(tmp_path, boxes, ["floor", "light", "heavy"], scene)
    weight = (2.0 + heavy) * DENSITY * A ** 3 * G
    late = r.series["time"] > 0.8 * duration
    fz = r.series["force"][late, 2]
    assert np.allclose(fz, -weight, rtol=0.01), fz / weight


def periodic_pair_scene(x_block):
    """A block sliding and spinning on a floor strip of a cell periodic in x (lx = 4 mm)."""
    boxes = [((0.0005, -0.002, -0.001), (0.0035, 0.002, 0.0), "floor"),
             box_at(x_block, -0.0005, -STATIC_OVERLAP, "block")]
    scene = {"physics": {"gravity": [0.0, 0.0, -G], "density": DENSITY, "friction": 0.3},
             "groups": {"floor": {"motion": "fixed"},
                        "block": {"motion": "free", "initial_velocity": [0.02, 0.01, 0.0],
                                  "initial_angular_velocity": [0.0, 0.0, 3.0]}},
             "run": {"duration": 0.004, "series_interval": 0.0002, "snapshot_times": [0.004],
                     "monitor": "block"}}
    return boxes, scene


def test_contact_through_periodic_boundary_gives_the_same_forces_and_torques(tmp_path):
    """The same block on the same floor, once in the cell and once one period away (fault 2).

    The contact through the boundary must give the same force history and the same rotation
    (torques), the positions differing by exactly one period.
    """
    lx = 0.004
    runs = []
    for name, x in (("inside", 0.0015), ("through", 0.0015 - lx)):
        boxes, scene = periodic_pair_scene(x)
        runs.append(run_scene(tmp_path, boxes, ["floor", "block"], scene, lx=lx, ly=0.02,
                              periodic_x=True, name=name))
    inside, through = runs
    scale = DENSITY * A ** 3 * G
    # (YADE's own law differs by O(1) of the weight here and spins the block at ~1e5 rad/s)
    assert np.allclose(inside.series["force"], through.series["force"], rtol=0, atol=1e-4 * scale)
    a, b = final_snapshot(inside), final_snapshot(through)
    assert np.allclose(b["position"][1] + [lx, 0, 0], a["position"][1], rtol=0, atol=1e-8)
    spin = np.linalg.norm(a["angular_velocity"][1])
    assert np.allclose(a["angular_velocity"][1], b["angular_velocity"][1], rtol=0, atol=1e-3 * spin)
    assert np.allclose(a["orientation"][1], b["orientation"][1], rtol=0, atol=1e-6)
    assert abs(a["orientation"][1, 3]) > 1e-4      # it has turned about z: torques were at work


def test_cohesion_holds_below_threshold_and_lets_go_above_also_through_the_boundary(tmp_path):
    """Pairs of boxes sharing a face at zero overlap, cohesion C, pulled apart with P (fault 3).

    C is per contact point (CONTRACT) and a square face contact has 4 points, as in the NSCD
    engine: P = 3.5 C holds (displacement of the order of the elastic overlap), P = 4.5 C
    separates; both in the cell and through its periodic boundary in x.
    """
    cohesion = 1e-3
    lx = 8 * A
    boxes, groups = [], {}
    rows = {"hold_in": (3.5, 2 * A), "break_in": (4.5, 2 * A), "hold_wrap": (3.5, 0.0), "break_wrap": (4.5, 0.0)}
    for k, (name, (factor, x_pulled)) in enumerate(rows.items()):
        y = 3 * A * k
        x_base = x_pulled - A if x_pulled > 0 else lx - A
        boxes.append(box_at(x_base, y, 0.0, "base"))
        boxes.append(box_at(x_pulled, y, 0.0, name))
        groups[name] = {"motion": "rigid", "blocked": ["y", "z", "rx", "ry", "rz"],
                        "force_x": [[0.0, 0.0], [0.0005, factor * cohesion]]}
    duration = 0.002
    scene = {"physics": {"density": DENSITY, "friction": 0.3, "cohesion": cohesion, "restitution": 0.0},
             "groups": {"base": {"motion": "fixed"}, **groups},
             "run": {"duration": duration, "series_interval": duration / 20, "snapshot_times": [0.0, duration],
                     "monitor": "break_wrap"}}
    r = run_scene(tmp_path, boxes, ["base", *rows], scene, lx=lx, ly=12 * A, periodic_x=True)
    moved = final_snapshot(r)["position"][1::2, 0] - r.snapshots[0][1]["position"][1::2, 0]
    elastic = 4 * cohesion / (YOUNG * A)      # the overlap the 4 points' cohesion presses in
    for name, dx in zip(rows, moved):
        if name.startswith("hold"):
            assert abs(dx) < 2 * elastic, (name, dx)
        else:
            assert dx > 0.1 * A, (name, dx)


@pytest.mark.parametrize("restitution", [0.3, 0.7])
def test_dropped_box_rebounds_with_the_restitution(tmp_path, restitution):
    """A box dropped flat on a floor leaves it at e times its impact speed (per-contact dashpot)."""
    drop = 1e-4
    impact = math.sqrt(2 * G * drop)
    fall = impact / G
    duration = 1.6 * fall
    boxes = [FLOOR, box_at(-0.0005, -0.0005, drop, "box")]
    scene = {"physics": {"gravity": [0.0, 0.0, -G], "density": DENSITY, "friction": 0.3,
                         "restitution": restitution},
             "groups": {"floor": {"motion": "fixed"}, "box": {"motion": "free"}},
             "run": {"duration": duration, "series_interval": 2e-6, "monitor": "box"},
             "yade": {"time_step_safety": 0.05}}
    r = run_scene(tmp_path, boxes, ["floor", "box"], scene, name=f"drop{restitution}")
    t, vz, fz = r.series["time"], r.series["velocity"][:, 2], r.series["force"][:, 2]
    hit = np.flatnonzero(fz > 0)
    assert len(hit) > 5, "the box never touched the floor"
    before, after = vz[hit[0] - 1], vz[hit[-1] + 1]
    # gravity's share over the sample intervals either side of the contact
    dt_row = t[1] - t[0]
    assert before == pytest.approx(-impact, rel=0.01, abs=2 * G * dt_row)
    assert after / -before == pytest.approx(restitution, rel=0.03, abs=G * dt_row / impact)


def test_restitution_zero_impact_on_a_resting_box_bounces_at_most_dt_over_beta(tmp_path):
    """Restitution 0 through a chain, the known limit of the no-tension dashpot: a box thrown at
    v0 onto a box resting on the floor (no gravity). The overlap d ~ v0 dt of the contact's first,
    undamped step is released at k d / c = d / beta, so the pair leaves at about (dt / beta) v0
    (beta = 4 x the critical step, dt = time_step_safety x it) and never faster.
    """
    v0, gap = 0.05, 0.1 * A
    t_impact = gap / v0
    duration = 1.5 * t_impact
    boxes = [FLOOR, box_at(0.0, 0.0, 0.0, "target"), box_at(0.0, 0.0, A + gap, "projectile")]
    times = [float(t) for t in np.linspace(t_impact + 5e-4, duration, 26)]
    scene = {"physics": {"gravity": [0.0, 0.0, 0.0], "density": DENSITY, "friction": 0.3, "restitution": 0.0},
             "groups": {"floor": {"motion": "fixed"}, "target": {"motion": "free"},
                        "projectile": {"motion": "free", "initial_velocity": [0.0, 0.0, -v0]}},
             "run": {"duration": duration, "series_interval": duration / 100, "snapshot_times": [0.0, *times],
                     "monitor": "projectile"}}
    r = run_scene(tmp_path, boxes, ["floor", "target", "projectile"], scene, name="chain")
    hit = np.flatnonzero(r.series["force"][:, 2] != 0)
    assert len(hit) and r.series["time"][hit[0]] == pytest.approx(t_impact, abs=2 * duration / 100)
    after = [s for t, s in r.snapshots if t > 0.0]
    up = max(float(s["velocity"][1:, 2].max()) for s in after)
    safety = formats.SCENE_SPEC["yade"]["time_step_safety"].default      # 0.3: dt / beta = 0.075
    assert up < 1.5 * safety / 4.0 * v0, up / v0


def test_restitution_zero_contact_does_not_stick_when_it_opens(tmp_path):
    """Restitution 0: a box pressed 1e-3 A into the floor (no gravity) and sent up at v0 leaves
    at least at v0 (the spring gives back at most its energy 1/2 k d^2, the dashpot never pulls):
    a dashpot that pulls on opening holds it back, which makes sheared grains sticky."""
    v0, depth = 0.05, 1e-3 * A
    duration = 2e-3
    boxes = [FLOOR, box_at(0.0, 0.0, -depth, "box")]
    scene = {"physics": {"gravity": [0.0, 0.0, 0.0], "density": DENSITY, "friction": 0.3, "restitution": 0.0},
             "groups": {"floor": {"motion": "fixed"},
                        "box": {"motion": "free", "initial_velocity": [0.0, 0.0, v0]}},
             "run": {"duration": duration, "series_interval": duration / 50,
                     "snapshot_times": [0.0, duration], "monitor": "box"}}
    r = run_scene(tmp_path, boxes, ["floor", "box"], scene, name="opening")
    k, m = YOUNG * A, DENSITY * A ** 3
    v_end = float(final_snapshot(r)["velocity"][1, 2])
    assert v0 * (1 - 1e-6) <= v_end <= math.sqrt(v0 ** 2 + k * depth ** 2 / m) * (1 + 1e-6), v_end / v0


def test_cube_sliding_over_the_periodic_floor_seam_keeps_x_equal_v_t(tmp_path):
    """A cube sliding frictionless at v on a floor slab spanning a periodic x period, its front
    meeting the seam 1e-8 m past it on a step: the next slab's first overlap is a sliver whose
    normal YADE tilts by its aspect (static overlap / 1e-8 m = 0.1). With a face's dashpot on it
    the sliding became an approach, the cube was kicked up and lost speed; now x = x0 + v t and
    the floor carries the weight."""
    v, dt, lx = 2.0, 5e-6, 4 * A
    x0 = lx - 20 * v * dt + 1e-8 - A          # the front reaches lx + 1e-8 m at step 20
    duration = 200 * dt
    boxes = [((0.0, -0.001, -0.001), (lx, 0.002, 0.0), "floor"), box_at(x0, 0.0, -STATIC_OVERLAP, "cube")]
    scene = {"physics": {"gravity": [0.0, 0.0, -G], "density": DENSITY, "friction": 0.0, "restitution": 0.0},
             "groups": {"floor": {"motion": "fixed"},
                        "cube": {"motion": "free", "initial_velocity": [v, 0.0, 0.0]}},
             "run": {"duration": duration, "series_interval": dt, "snapshot_times": [0.0, duration],
                     "monitor": "floor"},
             "yade": {"time_step": dt}}
    r = run_scene(tmp_path, boxes, ["floor", "cube"], scene, lx=lx, ly=0.02, periodic_x=True, name="seam")
    first, last = r.snapshots[0][1], final_snapshot(r)
    moved = last["position"][1] - first["position"][1]
    assert abs(moved[0] - v * duration) < 1e-4 * A, (moved[0] - v * duration) / A
    assert abs(moved[2]) < 1e-4 * A, moved[2] / A
    weight = DENSITY * A ** 3 * G
    fz = -r.series["force"][:, 2]
    # (a face's dashpot on the sliver: 89 times the weight at the seam, then the cube hopping)
    assert fz.max() < 3 * weight and fz[len(fz) // 2:].mean() == pytest.approx(weight, rel=0.01), fz.max() / weight
