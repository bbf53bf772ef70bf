"""comparisons converge: the stiffness ladder on stand-in engines of known answers (issue 26)."""
import json
import math

import pytest

from comparisons import cluster, converge, engines, synthetic
from tests.conftest import standin_converge_scene
from tribogen import formats

SIZE = 10e-6
MU = 0.3            # the stand-in NSCD's friction; YADE's is MU + SLOPE * overlap
SLOPE = 2.0


@pytest.fixture
def scene(tmp_path, monkeypatch):
    path, free, sample = standin_converge_scene(tmp_path, SIZE)
    calls = []

    def fake_run(engine, scene_path, results, log=None, timeout=None, in_process=False):
        resolved, _ = formats.load_scene(scene_path)
        young = resolved["yade"]["young"]
        # YADE's overlap falls as 1 / young: 10% of a grain at 2.1e9 Pa (one grain pressed down
        # into the one below it); NSCD has none
        overlap = 0.1 * 2.1e9 / young if engine == "yade" else 0.0
        calls.append((engine, young))
        synthetic.write_results(results, sample, engine=engine, scene=resolved, mu=MU + SLOPE * overlap,
                                noise=0.0, displaced={free[-1]: [0.0, 0.0, -overlap * SIZE]})
        return engines.Timing(1.0, 1.0)
    monkeypatch.setattr(engines, "run", fake_run)
    monkeypatch.setattr(engines, "check_runnable", lambda engine: None)
    monkeypatch.setattr(cluster, "PROCESSES", False)
    return path, calls


def test_default_ladder_stops_below_the_overlap_target(scene, tmp_path):
    path, calls = scene
    out = tmp_path / "conv"
    assert converge.main([str(path), "-o", str(out), "--workers", "2"]) == 0
    data = json.loads((out / "converge.json").read_text())
    youngs = [r["young"] for r in data["yade"]]
    # 10%, 1%: the second rung is below 1.5%, the ladder stops there
    assert youngs == pytest.approx([2.1e9, 2.1e10])
    assert [r["overlap_max"] for r in data["yade"]] == pytest.approx([0.1, 0.01], rel=1e-6)
    assert [r["friction_steady_mean"] for r in data["yade"]] == pytest.approx([MU + 0.2, MU + 0.02], rel=1e-5)
    assert data["nscd"]["friction_steady_mean"] == pytest.approx(MU, rel=1e-5)
    assert data["verdict"] == "agree" and data["yade"][0]["verdict"] == "disagree"
    ext = data["extrapolation"]["friction_steady_mean"]
    assert ext["rigid_limit"] == pytest.approx(MU, abs=1e-5) and not ext["sound"]   # two rungs only
    assert (out / "converge.png").stat().st_size > 0
    n_calls = len(calls)
    assert converge.main([str(path), "-o", str(out)]) == 0
    assert len(calls) == n_calls                      # resumed: every run was complete


def test_given_ladder_and_a_sound_extrapolation(scene, tmp_path):
    path, calls = scene
    out = tmp_path / "conv"
    assert converge.main([str(path), "-o", str(out), "--young", "4.2e9", "1.05e10", "2.1e10"]) == 0
    data = json.loads((out / "converge.json").read_text())
    assert [r["young"] for r in data["yade"]] == pytest.approx([4.2e9, 1.05e10, 2.1e10])
    ext = data["extrapolation"]["friction_steady_mean"]
    assert ext["sound"] and ext["rungs_used"] == 3
    assert ext["rigid_limit"] == pytest.approx(MU, abs=1e-5) and ext["slope"] == pytest.approx(SLOPE, rel=1e-4)
    assert sorted(e for e, _ in calls) == ["nscd", "yade", "yade", "yade"]
    assert math.isfinite(data["yade"][-1]["profile_distance"])
