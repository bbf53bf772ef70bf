"""comparisons converge with cohesion (--set, both engines alike), YADE's threads, and reuse (issue 26, items 2 and 5).

Stand-in engines of known answers: each run's friction is MU + COH_GAIN x the cohesion its own
scene file holds (so a run that did not get the override shows it), YADE's plus SLOPE x overlap.
"""
import json

import pytest

from comparisons import cluster, converge, engines, synthetic
from tests.conftest import standin_converge_scene
from tribogen import formats

SIZE = 10e-6
MU = 0.3
COH_GAIN = 2.0      # friction per N of cohesion per contact point, both engines
SLOPE = 2.0


@pytest.fixture
def scene(tmp_path, monkeypatch):
    path, free, sample = standin_converge_scene(tmp_path, SIZE)
    calls = []

    def fake_run(engine, scene_path, results, log=None, timeout=None, in_process=False):
        resolved, _ = formats.load_scene(scene_path)
        young, cohesion = resolved["yade"]["young"], resolved["physics"]["cohesion"]
        overlap = 0.1 * 2.1e9 / young if engine == "yade" else 0.0
        calls.append({"engine": engine, "young": young, "cohesion": cohesion,
                      "threads": resolved["yade"]["threads"], "argv": engines.command(engine, scene_path, results)[0]})
        synthetic.write_results(results, sample, engine=engine, scene=resolved,
                                mu=MU + COH_GAIN * cohesion + SLOPE * overlap, noise=0.0,
                                displaced={free[-1]: [0.0, 0.0, -overlap * SIZE]})
        return engines.Timing(1.0, 1.0)
    monkeypatch.setattr(engines, "run", fake_run)
    monkeypatch.setattr(engines, "check_runnable", lambda engine: None)
    monkeypatch.setattr(cluster, "PROCESSES", False)
    return path, calls


LADDER = ["--young", "4.2e9", "1.05e10", "2.1e10"]


def test_cohesion_reaches_both_engines_and_the_limit_is_nscds(scene, tmp_path):
    path, calls = scene
    out = tmp_path / "conv"
    assert converge.main([str(path), "-o", str(out), *LADDER, "--set", "physics.cohesion=0.1",
                          "--yade-threads", "1"]) == 0
    data = json.loads((out / "converge.json").read_text())
    assert data["physics"]["cohesion"] == pytest.approx(0.1) and data["overrides"] == {"physics.cohesion": 0.1}
    assert sorted(c["engine"] for c in calls) == ["nscd", "yade", "yade", "yade"]
    assert all(c["cohesion"] == pytest.approx(0.1) for c in calls)
    limit = MU + COH_GAIN * 0.1
    assert data["nscd"]["friction_steady_mean"] == pytest.approx(limit, rel=1e-5)
    assert [r["friction_steady_mean"] for r in data["yade"]] == pytest.approx(
        [limit + SLOPE * o for o in (0.05, 0.02, 0.01)], rel=1e-5)
    ext = data["extrapolation"]["friction_steady_mean"]
    assert ext["sound"] and ext["rigid_limit"] == pytest.approx(limit, abs=1e-5)
    assert ext["nscd"] == pytest.approx(limit, rel=1e-5)
    assert data["verdict"] == "agree"
    # every kept scene says what it ran
    for name in ("nscd", converge._stem(4.2e9), converge._stem(2.1e10)):
        assert formats.load_toml(str(out / "runs" / f"{name}.toml"))["physics"]["cohesion"] == pytest.approx(0.1)


def test_a_changed_override_reruns_and_threads_alone_do_not(scene, tmp_path):
    path, calls = scene
    out = tmp_path / "conv"
    args = [str(path), "-o", str(out), *LADDER]
    assert converge.main(args + ["--set", "physics.cohesion=0.1", "--yade-threads", "1"]) == 0
    assert len(calls) == 4
    # the same physics on two threads: cost only, every run reused
    assert converge.main(args + ["--set", "physics.cohesion=0.1", "--yade-threads", "2"]) == 0
    assert len(calls) == 4
    # plain Coulomb in the same folder: the cohesive runs are not that scene's, all four rerun
    assert converge.main(args + ["--yade-threads", "1"]) == 0
    assert len(calls) == 8 and all(c["cohesion"] == 0.0 for c in calls[4:])
    data = json.loads((out / "converge.json").read_text())
    assert data["physics"]["cohesion"] == 0.0
    assert data["nscd"]["friction_steady_mean"] == pytest.approx(MU, rel=1e-5)
    # a changed setting of the engine's own block (not a cost-only key) reruns that engine only
    assert converge.main(args + ["--yade-threads", "1", "--set", "nscd.tolerance=1e-5"]) == 0
    assert [c["engine"] for c in calls[8:]] == ["nscd"]


def test_yade_threads_reach_the_command_line(scene, tmp_path):
    path, calls = scene
    out = tmp_path / "conv"
    assert converge.main([str(path), "-o", str(out), *LADDER, "--yade-threads", "2"]) == 0
    data = json.loads((out / "converge.json").read_text())
    assert data["yade_threads"] == 2
    yade = [c for c in calls if c["engine"] == "yade"]
    assert len(yade) == 3 and all(c["threads"] == 2 for c in yade)
    assert all(c["argv"][:3] == ["yade", "-n", "-j2"] and c["argv"][3] == "-x" for c in yade)
    nscd = [c for c in calls if c["engine"] == "nscd"]
    assert "-j2" not in nscd[0]["argv"]
    assert formats.load_toml(str(out / "runs" / f"{converge._stem(2.1e10)}.toml"))["yade"]["threads"] == 2


def test_bad_thread_count_is_refused(scene, tmp_path, capsys):
    path, _ = scene
    with pytest.raises(SystemExit) as exc:
        converge.main([str(path), "-o", str(tmp_path / "c"), "--yade-threads", "0"])
    assert exc.value.code == 2 and not (tmp_path / "c").exists()


def test_default_threads_share_the_free_cores(monkeypatch):
    monkeypatch.setattr(cluster, "free_cores", lambda: 2)
    assert converge.default_yade_threads(None, 1) == 2         # NSCD first, then each YADE run alone
    assert converge.default_yade_threads(None, None) == 1      # a worker per free core
    assert converge.default_yade_threads(None, 2) == 1
    assert converge.default_yade_threads("tcp://elsewhere:8786", 1) == 1
    monkeypatch.setattr(cluster, "free_cores", lambda: 1)      # the other core busy
    assert converge.default_yade_threads(None, 1) == 1


def test_command_reads_yade_threads(tmp_path):
    scene = tmp_path / "s.toml"
    scene.write_text("[yade]\nthreads = 3\n")
    argv, _ = engines.command("yade", str(scene), "r.h5")
    assert argv[:4] == ["yade", "-n", "-j3", "-x"]
    scene.write_text("[yade]\nthreads = 1\n")
    assert engines.command("yade", str(scene), "r.h5")[0][:3] == ["yade", "-n", "-x"]
    scene.write_text("not toml [")
    assert engines.yade_threads(str(scene)) == 1               # the run itself reports the bad file
    assert engines.yade_threads(str(tmp_path / "absent.toml")) == 1


def test_a_diverging_rung_is_a_result_not_the_end(scene, tmp_path, monkeypatch):
    path, calls = scene
    fake = engines.run

    def diverging(engine, scene_path, results, log=None, timeout=None, in_process=False):
        resolved, _ = formats.load_scene(scene_path)
        if engine == "yade" and resolved["yade"]["young"] < 5e9:
            calls.append({"engine": engine, "young": resolved["yade"]["young"]})
            with open(log, "w") as fh:
                fh.write("yade_runs: step 165/205\nerror: s.toml: yade.time_step_safety: diverged at step 165\n")
            raise engines.EngineError(f"yade: {scene_path}: exit status 1")
        return fake(engine, scene_path, results, log, timeout, in_process)
    monkeypatch.setattr(engines, "run", diverging)
    out = tmp_path / "conv"
    args = [str(path), "-o", str(out), *LADDER, "--set", "physics.cohesion=0.1", "--yade-threads", "1"]
    assert converge.main(args) == 0
    data = json.loads((out / "converge.json").read_text())
    first = data["yade"][0]
    assert first["verdict"] == "failed" and first["overlap_max"] is None
    assert "exit status 1" in first["error"] and "diverged at step 165" in first["error"]
    assert data["failed"] == [{"young": 4.2e9, "error": first["error"]}]
    assert [r["verdict"] for r in data["yade"][1:]] == ["agree", "agree"] and data["verdict"] == "agree"
    ext = data["extrapolation"]["friction_steady_mean"]
    assert ext["rungs_used"] == 2 and not ext["sound"]
    assert ext["rigid_limit"] == pytest.approx(MU + COH_GAIN * 0.1, abs=1e-5)
    assert (out / "runs" / f"{converge._stem(4.2e9)}.failed").exists()
    n = len(calls)
    assert converge.main(args) == 0                     # the failure is kept: not run again
    assert len(calls) == n
    assert converge.main(args + ["--fresh"]) == 0       # --fresh runs everything again
    assert len(calls) == n + 4


def test_nscd_failing_ends_the_ladder(scene, tmp_path, monkeypatch, capsys):
    path, calls = scene

    def broken(engine, scene_path, results, log=None, timeout=None, in_process=False):
        raise engines.EngineError(f"{engine}: {scene_path}: exit status 1")
    monkeypatch.setattr(engines, "run", broken)
    assert converge.main([str(path), "-o", str(tmp_path / "conv"), *LADDER, "--yade-threads", "1"]) == 2
    assert "nscd" in capsys.readouterr().err
    assert not (tmp_path / "conv" / "converge.json").exists()


def test_a_run_recorded_before_a_key_existed_is_reused_at_its_default(scene, tmp_path):
    path, calls = scene
    out = tmp_path / "conv"
    args = [str(path), "-o", str(out), *LADDER, "--yade-threads", "1"]
    assert converge.main(args) == 0 and len(calls) == 4
    # rewrite one results file's recorded scene without the newer yade.cohesion_bond key
    import h5py
    results = out / "runs" / f"{converge._stem(2.1e10)}.h5"
    with h5py.File(results, "r+") as h:
        import tomllib
        scene = tomllib.loads(h.attrs["scene_toml"])
        del scene["yade"]["cohesion_bond"]
        h.attrs["scene_toml"] = formats.dump_toml(scene)
    assert converge.main(args) == 0 and len(calls) == 4                  # reused: it ran the default
    assert converge.main(args + ["--set", "yade.cohesion_bond=\"tensile\""]) == 0
    assert len(calls) == 7 and [c["engine"] for c in calls[4:]] == ["yade"] * 3


def test_tensile_bond_pulls_across_a_gap_and_breaks_at_its_strength():
    import numpy as np
    from yade_runs import contact_law
    strength = np.array([0.4, 0.4, 0.4, 0.4, 0.0])
    kn = np.full(5, 1e6)
    gap = np.array([0.0, 1e-7, 3.9e-7, 4.1e-7, 1e-7])
    in_contact = np.array([True, False, False, False, False])
    pull, broken = contact_law.tensile_bond(strength, kn, gap, in_contact)
    # overlapping: no pull (the cohesion is on the friction cap); across the gap kn gap, up to the
    # strength; past it the bond breaks; no bond, no pull
    assert pull == pytest.approx([0.0, 0.1, 0.39, 0.0, 0.0])
    assert broken.tolist() == [False, False, False, True, False]


@pytest.mark.yade
def test_tensile_bond_in_yade_holds_half_its_threshold_opening_and_breaks_at_twice(tmp_path):
    """The bonded column of tests/test_yade_cohesion.py with yade.cohesion_bond = "tensile": no
    pull at rest, so the interfaces open under the pull P by P / kn each (the prestress bond
    closes them by as much: the sign tells the two apart) and hold; at twice the threshold the
    top cube leaves."""
    from yade_runs import handmade
    if handmade.yade_executable() is None:
        pytest.skip("yade is not installed")
    from tests.test_yade_physics import A, DENSITY, YOUNG, box_at, final_snapshot, run_scene
    cohesion = 1e-3
    threshold = 4 * cohesion
    columns = {"hold": 0.5, "break": 2.0}
    boxes, groups = [], {}
    for k, (name, factor) in enumerate(columns.items()):
        x = 4 * A * k
        boxes += [box_at(x, 0.0, -A, "base"), box_at(x, 0.0, 0.0, "low"), box_at(x, 0.0, A, name)]
        groups[name] = {"motion": "rigid", "blocked": [], "force_z": [[0.0, 0.0], [0.0005, factor * threshold]]}
    duration = 0.002
    scene = {"physics": {"density": DENSITY, "friction": 0.3, "cohesion": cohesion, "restitution": 0.0},
             "groups": {"base": {"motion": "fixed"}, "low": {"motion": "free"}, **groups},
             "run": {"duration": duration, "series_interval": duration / 20,
                     "snapshot_times": [0.0, duration], "monitor": "break"},
             "yade": {"cohesion_bond": "tensile"}}
    r = run_scene(tmp_path, boxes, ["base", "low", *columns], scene, lx=0.02, ly=0.02)
    first, last = r.snapshots[0][1], final_snapshot(r)
    rise = last["position"][:, 2] - first["position"][:, 2]
    elastic = threshold / (YOUNG * A)        # 4 C over the face's stiffness E A
    assert rise[1] == pytest.approx(0.5 * elastic, rel=0.15), rise[1]      # low: one interface open by P / kn
    assert rise[2] == pytest.approx(elastic, rel=0.15), rise[2]            # hold: two
    assert rise[5] > 0.1 * A, rise[5]                                      # break: gone
