"""``python -m solver run``: the shear test of a generated sample end to end, bad input, and a
run interrupted and resumed that ends exactly as the uninterrupted one."""
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from solver import synthetic
from solver.run import check_engine_keys, checkpoint_path, main, run
from tribogen import formats
from tests.conftest import ROOT

PRESSURE = 5e8                  # Pa, the paper's contact pressure

SHEAR_SCENE = """
[sample]
path = "tiny.h5"
[physics]
friction = 0.3
cohesion = 0.05
[groups.substrate]
motion = "fixed"
[groups.degradable]
motion = "free"
[groups.upper]
motion = "rigid"
blocked = ["y", "rx", "ry", "rz"]
force_z = [[0.0, 0.0], [1e-6, {force_z}]]
velocity_x = [[0.0, 0.0], [1e-6, 0.0], [2e-6, 1.0]]
[run]
duration = 4e-6
series_interval = 1e-7
snapshot_times = [0.0, 1e-6, 4e-6]
monitor = "upper"
[nscd]
time_step = 1e-8
"""


def test_shear_of_a_generated_sample_end_to_end(tiny_sample, tmp_path):
    sample = formats.read_sample(tiny_sample)
    force_z = -PRESSURE * sample.lx * sample.ly
    scene = tmp_path / "shear.toml"
    scene.write_text(SHEAR_SCENE.replace("tiny.h5", str(tiny_sample)).format(force_z=force_z))
    out = tmp_path / "shear.h5"
    assert run(scene, out, stream=None) == 0
    res = formats.read_results(out)
    assert res.attrs["completed"] and res.attrs["steps"] == 400
    assert not os.path.exists(checkpoint_path(out))
    t, force, velocity = res.series["time"], res.series["force"], res.series["velocity"]
    assert len(t) == 40 and np.allclose(t, 1e-7 * np.arange(1, 41))
    # the upper body follows the imposed x velocity exactly
    table = res.scene["groups"]["upper"]["velocity_x"]
    assert np.allclose(velocity[:, 0], [formats.table_value(table, x) for x in t], atol=1e-12)
    assert np.all(velocity[:, 1] == 0.0)
    # its normal contact force reaches the applied load and holds it (a rigid, massless-like
    # body: the mean over the last microsecond within 2%)
    late = t > 3e-6
    assert force[late, 2].mean() == pytest.approx(-force_z, rel=0.02)
    assert np.all(np.isfinite(res.series["friction"][late]))
    # grains stay bonded by cohesion: pressed and then sheared, no degradable grain moves by
    # more than 1% of its size while the upper body slides by about a quarter of a grain
    size = np.cbrt(sample.volume)
    degradable = sample.group == sample.groups["degradable"]
    upper = sample.group == sample.groups["upper"]
    start = dict(res.snapshots)[0.0]
    for time_, snap in res.snapshots[1:]:
        moved = np.linalg.norm(snap["position"] - start["position"], axis=1)
        assert moved[degradable].max() < 0.01 * size[degradable].min()
    end = res.snapshots[-1][1]
    slid = end["position"][upper, 0] - start["position"][upper, 0]
    assert np.allclose(slid, slid[0]) and slid[0] > 0.2 * size.mean()
    assert np.all(res.engine_data["bonded"] > 0)
    # snapshot fields: unit quaternions, the rigid group's shapes share one motion
    assert np.allclose(np.linalg.norm(end["orientation"], axis=1), 1.0)
    assert np.allclose(end["velocity"][upper], end["velocity"][upper][0])
    assert np.allclose(end["orientation"][upper], [1, 0, 0, 0])


# --------------------------------------------------------------------------- bad input

def block_scene(tmp_path, **nscd):
    synthetic.write_bodies(tmp_path / "s.h5",
                           [(synthetic.box_vertices([0, 0, -0.05], [2, 2, 0.05]), "floor"),
                            (synthetic.box_vertices([0, 0, 0.05], [0.05] * 3), "block")],
                           {"floor": 0, "block": 1})
    synthetic.write_scene(tmp_path / "s.toml", tmp_path / "s.h5",
                          {"floor": {"motion": "fixed"},
                           "block": {"motion": "free", "initial_velocity": [1.0, 0, 0]}},
                          physics={"gravity": [0, 0, -9.81], "friction": 0.5},
                          run={"duration": 0.3, "series_interval": 1e-2, "snapshot_times": [0.1]},
                          nscd={"time_step": 1e-3, **nscd})
    return tmp_path / "s.toml"


@pytest.mark.parametrize("edit,key", [
    ("friction = 0.5", "physics.friction"),
    ("time_step = 0.001", "nscd.time_step"),
    ('motion = "fixed"', "groups.floor.motion"),
])
def test_bad_scene_value_is_one_line_naming_file_and_key(tmp_path, capsys, edit, key):
    scene = block_scene(tmp_path)
    text = scene.read_text()
    assert edit in text
    scene.write_text(text.replace(edit, edit.split("=")[0] + '= "oops"'))
    out = tmp_path / "r.h5"
    assert main([str(scene), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(scene) in err and key in err
    assert not os.listdir(tmp_path) or not any(p.name.startswith(("r.h5", ".r.h5")) for p in tmp_path.iterdir())


def test_every_norm_of_the_scene_spec_runs_and_missing_sample_is_refused(tmp_path, capsys):
    # every choice formats accepts for nscd.norm is one the engine honours (else run.py refuses
    # it by name: check_engine_keys)
    for norm in ("quad", "maxm", "natural"):
        scene = block_scene(tmp_path, norm=norm)
        assert main([str(scene), "-o", str(tmp_path / f"{norm}.h5")]) == 0
        assert formats.read_results(tmp_path / f"{norm}.h5").attrs["completed"]
    with pytest.raises(formats.FormatError, match="nscd.norm"):
        check_engine_keys({"nscd": {"norm": "lp"}, "run": {"duration": 1.0}}, "s.toml")
    scene = block_scene(tmp_path)
    os.remove(tmp_path / "s.h5")
    assert main([str(scene), "-o", str(tmp_path / "r.h5")]) == 2
    err = capsys.readouterr().err
    assert "sample.path" in err and len(err.strip().splitlines()) == 1
    assert not os.path.exists(tmp_path / "r.h5")


def test_resume_without_checkpoint_is_refused(tmp_path, capsys):
    scene = block_scene(tmp_path)
    assert main([str(scene), "-o", str(tmp_path / "r.h5"), "--resume"]) == 2
    assert "checkpoint" in capsys.readouterr().err


# --------------------------------------------------------------------------- kill and resume

def test_interrupted_run_leaves_a_readable_file_and_resumes_to_the_same_result(tmp_path):
    scene = block_scene(tmp_path, checkpoint_interval=0.05)
    text = scene.read_text().replace("duration = 0.3", "duration = 3.0").replace(
        "time_step = 0.001", "time_step = 0.0001")
    scene.write_text(text)
    reference = tmp_path / "reference.h5"
    assert run(scene, reference, stream=None) == 0
    out = tmp_path / "r.h5"
    proc = subprocess.Popen([sys.executable, "-m", "solver", "run", str(scene), "-o", str(out)],
                            cwd=ROOT, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while time.time() < deadline:
        if os.path.exists(out) and formats.read_results(out).attrs["steps"] > 0:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    if proc.returncode == 0:
        pytest.skip("the run finished before it could be interrupted")
    assert proc.returncode == 130 and "--resume" in err
    partial = formats.read_results(out)
    assert not partial.attrs["completed"] and 0 < partial.attrs["steps"] < 30000
    assert os.path.exists(checkpoint_path(out))
    # the run's folder moves (a slim checkpoint committed under runs/, resumed on another
    # machine): the scene differs by its sample's absolute path only, the sample by nothing
    moved = tmp_path / "moved"
    moved.mkdir()
    for name in ("s.toml", "s.h5", "r.h5", "r.h5.checkpoint.npz"):
        os.replace(tmp_path / name, moved / name)
    scene, out = moved / "s.toml", moved / "r.h5"
    other = tmp_path / "other"
    other.mkdir()
    synthetic.write_bodies(other / "s.h5", [(synthetic.box_vertices([0, 0, -0.05], [2, 2, 0.05]), "floor"),
                                            (synthetic.box_vertices([0, 0, 0.0501], [0.05] * 3), "block")],
                           {"floor": 0, "block": 1})
    for name in ("s.toml", "r.h5.checkpoint.npz"):
        shutil.copy(moved / name, other / name)
    assert main([str(other / "s.toml"), "-o", str(other / "r.h5"), "--resume"]) == 2   # another sample
    assert main([str(scene), "-o", str(out), "--resume", "--progress-interval", "100"]) == 0
    done, ref = formats.read_results(out), formats.read_results(reference)
    assert done.attrs["completed"] and done.attrs["steps"] == ref.attrs["steps"] == 30000
    for key in ("time", "force", "position", "velocity"):
        assert np.array_equal(done.series[key], ref.series[key]), key
    assert len(done.snapshots) == len(ref.snapshots) == 1
    assert np.array_equal(done.snapshots[0][1]["position"], ref.snapshots[0][1]["position"])


def test_a_checkpoint_written_before_a_scene_key_existed_is_the_same_scene():
    # runs/m100_s1_mu0.3's checkpoint predates yade.cohesion_bond: the key at its default is the
    # scene it ran, any other value another scene
    from solver.run import _with_new_defaults
    from tribogen.formats import SCENE_SPEC
    default = SCENE_SPEC["yade"]["cohesion_bond"].default
    saved = {"yade": {"young": 2.1e11}, "physics": {"friction": 0.3}}
    assert _with_new_defaults(saved, {"yade": {"young": 2.1e11, "cohesion_bond": default},
                                      "physics": {"friction": 0.3}}) == \
        {"yade": {"young": 2.1e11, "cohesion_bond": default}, "physics": {"friction": 0.3}}
    other = {"yade": {"young": 2.1e11, "cohesion_bond": "tensile" if default != "tensile" else "x"},
             "physics": {"friction": 0.3}}
    assert _with_new_defaults(saved, other) != other
    assert saved == {"yade": {"young": 2.1e11}, "physics": {"friction": 0.3}}    # not modified
