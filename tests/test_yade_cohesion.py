"""YADE runs of a bonded column whose blocks are free to rotate (cohesion in a multi-body structure).

Two cubes stacked on a fixed base, every interface a shared face at zero gap with cohesion C per
contact point (4 points a face: 4 C an interface, as in the NSCD engine). The top cube is pulled
up with P and free in all six DOFs, the lower one free: a bond whose cohesion acted at the
centroid of the overlap volume (YADE's contact point) had no moment resistance under tension
and the column tilted and peeled at any P > 0. Expected: P = 2 C (half the threshold) holds,
also off-centre (a moment P a / 4, within the face's (4 C - P) a / 2), each bond turning as
its elastic rotational stiffness says; P = 8 C separates.
"""
import numpy as np
import pytest

from tests.test_yade_physics import A, DENSITY, YOUNG, box_at, final_snapshot, run_scene
from yade_runs import handmade

pytestmark = [pytest.mark.yade,
              pytest.mark.skipif(handmade.yade_executable() is None, reason="yade is not installed")]


def test_bonded_column_with_free_rotations_holds_half_its_threshold_and_breaks_at_twice(tmp_path):
    cohesion = 1e-3
    threshold = 4 * cohesion
    # name: (P / threshold, eccentricity of the pull along x / A)
    columns = {"hold": (0.5, 0.0), "hold_offset": (0.5, 0.25), "break": (2.0, 0.0)}
    boxes, groups = [], {}
    for k, (name, (factor, offset)) in enumerate(columns.items()):
        x = 4 * A * k
        boxes += [box_at(x, 0.0, -A, "base"), box_at(x, 0.0, 0.0, "low"), box_at(x, 0.0, A, name)]
        force = factor * threshold
        groups[name] = {"motion": "rigid", "blocked": [],
                        "force_z": [[0.0, 0.0], [0.0005, force]],
                        # the off-centre pull: its moment about the cube's centre
                        "force_ry": [[0.0, 0.0], [0.0005, -offset * A * force]]}
    duration = 0.002
    scene = {"physics": {"density": DENSITY, "friction": 0.3, "cohesion": cohesion, "restitution": 0.0},
             "groups": {"base": {"motion": "fixed"}, "low": {"motion": "free"}, **groups},
             "run": {"duration": duration, "series_interval": duration / 20,
                     "snapshot_times": [0.0, duration], "monitor": "break"}}
    r = run_scene(tmp_path, boxes, ["base", "low", *columns], scene, lx=0.02, ly=0.02)
    first, last = r.snapshots[0][1], final_snapshot(r)
    moved = np.linalg.norm(last["position"] - first["position"], axis=1)
    # quaternion (w, x, y, z) of the rotation since the start: 2 |(x, y, z)| is the angle
    turned = 2 * np.linalg.norm(last["orientation"][:, 1:], axis=1)
    elastic = threshold / (YOUNG * A)        # the overlap the 4 points' cohesion presses in
    for k, name in enumerate(columns):
        low, top = 3 * k + 1, 3 * k + 2
        if name == "hold":
            # each interface closes to the overlap of its elastic force 4 C - P = P: 0.5 elastic
            assert moved[low] == pytest.approx(0.5 * elastic, rel=0.1), moved[low]
            assert moved[top] == pytest.approx(elastic, rel=0.1), moved[top]
            assert turned[low] < 1e-3 * elastic / A and turned[top] < 1e-3 * elastic / A
        elif name == "hold_offset":
            # the moment M = P a / 4 turns each interface by M / k_rot at least, k_rot = E a^3 / 12
            # of the volumetric law on a square face (more where the face opens on one side)
            tilt = columns[name][1] * A * columns[name][0] * threshold / (YOUNG * A ** 3 / 12)
            assert tilt < turned[low] < 1.5 * tilt, (turned[low], tilt)
            assert 2 * tilt < turned[top] < 3 * tilt, (turned[top], tilt)
            assert moved[low] < 3 * elastic and moved[top] < 5 * elastic, (moved[low], moved[top])
        else:
            assert moved[top] > 0.1 * A, (name, moved[top])
