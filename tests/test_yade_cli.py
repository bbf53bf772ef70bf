"""run_scene.py as a command: bad input refused in one line, progress, a killed run's file."""
import os
import signal
import subprocess
import time

import numpy as np
import pytest

from tribogen import formats
from yade_runs import handmade

pytestmark = [pytest.mark.yade,
              pytest.mark.skipif(handmade.yade_executable() is None, reason="yade is not installed")]

A = 1e-3


def slide_scene(tmp_path, duration=0.002, **extra):
    """A block sliding on a floor (sample in tmp_path); ``extra`` updates top-level tables."""
    boxes = [((-0.01, -0.01, -0.002), (0.01, 0.01, 0.0), "floor"),
             ((-0.008, 0.0, -1e-9), (-0.008 + A, A, A - 1e-9), "block")]
    handmade.write_box_sample(tmp_path / "sample.h5", boxes, {"floor": 0, "block": 1}, 0.02, 0.02)
    scene = {"sample": {"path": "sample.h5"},
             "physics": {"gravity": [0.0, 0.0, -9.81], "density": 1000.0, "friction": 0.3},
             "groups": {"floor": {"motion": "fixed"}, "block": {"motion": "free", "initial_velocity": [0.05, 0, 0]}},
             "run": {"duration": duration, "series_interval": duration / 10, "monitor": "block"},
             "yade": {"young": 1e7, "stiffness_length": A}}
    for table, values in extra.items():
        scene.setdefault(table, {}).update(values)
    path = tmp_path / "scene.toml"
    handmade.write_scene(path, scene)
    return path


def error_line(proc):
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("error:")]
    assert len(lines) == 1, proc.stderr[-2000:]
    return lines[0]


@pytest.mark.parametrize("extra, key", [
    ({"sample": {"path": "missing.h5"}}, "sample.path"),
    ({"yade": {"young": 1e7, "stiffness_length": A, "no_such_key": 1}}, "yade.no_such_key"),
    ({"yade": {"young": 1e7, "stiffness_length": A, "contact_step": "yade"}, "physics": {"cohesion": 0.1}},
     "physics.cohesion"),
    ({"yade": {"young": 1e7, "stiffness_length": A, "threads": 2}}, "yade.threads"),
])
def test_bad_scene_is_one_line_error_naming_the_key_and_exit_2(tmp_path, extra, key):
    scene = slide_scene(tmp_path, **extra)
    out = tmp_path / "results.h5"
    proc = handmade.run_yade(scene, out, timeout=120)
    assert proc.returncode == 2
    assert key in error_line(proc)
    assert not out.exists()


def test_flat_body_is_refused_before_yade_sees_it(tmp_path):
    """A body with coplanar vertices crashes YADE's polyhedra: refused, naming the body."""
    scene = slide_scene(tmp_path)
    flat = handmade.box_vertices((0.0, 0.0, 0.0), (A, A, 0.0))
    sample = formats.read_sample(tmp_path / "sample.h5")
    vertices = np.concatenate([sample.vertices, flat])
    formats.write_sample(tmp_path / "sample.h5", vertices=vertices,
                         vertex_offset=np.append(sample.vertex_offset, len(vertices)),
                         group=np.append(sample.group, 1), volume=np.append(sample.volume, A ** 3),
                         centroid=np.vstack([sample.centroid, flat.mean(axis=0)]), groups=sample.groups,
                         lx=sample.lx, ly=sample.ly, periodic_x=False, periodic_y=False)
    proc = handmade.run_yade(scene, tmp_path / "results.h5", timeout=120)
    assert proc.returncode == 2
    assert "body 2 has coplanar vertices" in error_line(proc)


def test_progress_on_stderr(tmp_path):
    proc = handmade.run_yade(slide_scene(tmp_path), tmp_path / "results.h5", timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    progress = [ln for ln in proc.stderr.splitlines() if "steps/s" in ln and "ETA" in ln]
    assert progress and "t = " in progress[-1] and "100.0%" in progress[-1]
    assert "time step:" in proc.stderr     # the time step and its origin are logged


@pytest.mark.parametrize("sig, code", [(signal.SIGTERM, 3), (signal.SIGKILL, -9)])
def test_killed_run_leaves_a_readable_file_marked_incomplete(tmp_path, sig, code):
    scene = slide_scene(tmp_path, duration=10.0)
    out = tmp_path / "results.h5"
    cmd = [handmade.yade_executable(), "-n", "-x", handmade.RUN_SCENE, str(scene), str(out)]
    proc = subprocess.Popen(cmd, env=handmade.clean_environment(), stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while not out.exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        time.sleep(3.0)
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == code, err[-2000:]
    r = formats.read_results(out)
    assert r.attrs["completed"] is False
    if sig == signal.SIGTERM:
        assert len(r.series["time"]) > 0 and r.attrs["steps"] > 0
    assert not [f for f in os.listdir(tmp_path) if f.endswith(".tmp")]


def test_run_beyond_the_stable_step_stops_in_one_line_with_an_incomplete_file(tmp_path):
    """An undamped block held between a floor and a ceiling at 3 x the critical step: each contact
    step throws it back ~30 times faster; the run stops once it moves a quarter of its size in a
    step (before YADE's collider meets bodies thrown across the cell): exit 1, one error line with
    the step and the critical step, the file readable and incomplete."""
    boxes = [((-0.01, -0.01, -0.002), (0.01, 0.01, 0.0), "walls"),
             ((-0.01, -0.01, A - 1e-8), (0.01, 0.01, A + 0.002), "walls"),
             ((0.0, 0.0, -1e-8), (A, A, A - 1e-8), "block")]
    handmade.write_box_sample(tmp_path / "sample.h5", boxes, {"walls": 0, "block": 1}, 0.02, 0.02)
    scene = {"sample": {"path": "sample.h5"},
             "physics": {"gravity": [0.0, 0.0, 0.0], "density": 1000.0, "friction": 0.3, "restitution": 1.0},
             "groups": {"walls": {"motion": "fixed"},
                        "block": {"motion": "free", "initial_velocity": [0.0, 0.0, -0.01]}},
             "run": {"duration": 0.01, "series_interval": 0.001, "monitor": "block"},
             "yade": {"young": 1e7, "stiffness_length": A, "time_step_safety": 3.0}}
    path = tmp_path / "scene.toml"
    handmade.write_scene(path, scene)
    out = tmp_path / "results.h5"
    proc = handmade.run_yade(path, out, timeout=120)
    assert proc.returncode == 1, proc.stderr[-2000:]
    line = error_line(proc)
    assert "yade.time_step_safety" in line and "diverged at step" in line and "above the stable step" in line, line
    assert "= 3 x the critical 2e-05 s" in line, line
    assert "Traceback" not in proc.stderr
    results = formats.read_results(out)
    assert not results.attrs["completed"]
    assert 0 < results.attrs["steps"] < 100
