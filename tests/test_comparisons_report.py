"""comparisons report: every summary.json figure on synthetic files of known answers, and refusals."""
import json
import math
import os
import shutil

import numpy as np
import pytest

from comparisons import analysis, report, synthetic

SIZE = 10e-6
LAYERS = 8
BAND = (synthetic.layer_z(SIZE, 3), synthetic.layer_z(SIZE, 6))     # kinks on layer centres
CONTRACT_KEYS = ("friction_steady_mean", "friction_steady_std", "steady_from", "shear_band_thickness",
                 "velocity_jump", "detached_fraction", "wall_seconds")


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    root = tmp_path_factory.mktemp("synthetic")
    sample = str(root / "sample.h5")
    groups = synthetic.make_sample(sample, nx=4, ny=4, layers=LAYERS, size=SIZE)
    degradable = np.flatnonzero(groups == 1)
    # five degradable grains moved 0.6 of their size (detached), three 0.4 (not), and one
    # substrate grain moved far (not counted: not degradable)
    displaced = {int(i): [0.6 * SIZE, 0.0, 0.0] for i in degradable[:3]}
    displaced.update({int(i): [0.0, -0.6 * SIZE / math.sqrt(2), 0.6 * SIZE / math.sqrt(2)] for i in degradable[3:5]})
    displaced.update({int(i): [0.4 * SIZE, 0.0, 0.0] for i in degradable[5:8]})
    displaced[0] = [3 * SIZE, 0.0, 0.0]
    a = synthetic.write_results(str(root / "a.h5"), sample, band=BAND, displaced=displaced)
    b = str(root / "b.h5")
    shutil.copy(a, b)
    return {"root": root, "sample": sample, "a": a, "b": b, "n_degradable": len(degradable),
            "displaced_z": {int(i) for i in degradable[3:5]}}


def test_friction_steady_state_of_known_signal(files):
    a = analysis.analyse_results(files["a"])
    s = a.friction_stats
    # mu (1 - exp(-t/tau)) + N(0, 0.02): transient below the noise after ~3 tau = 15 us
    assert s.steady_detected and 10e-6 <= s.steady_from <= 40e-6
    assert s.mean == pytest.approx(0.3, abs=0.004)
    assert s.std == pytest.approx(0.02, rel=0.1)
    given = analysis.analyse_results(files["a"], analysis.Options(steady_from=50e-6))
    window = (a.time >= 50e-6) & np.isfinite(a.friction)
    assert not given.friction_stats.steady_detected
    assert given.friction_stats.mean == pytest.approx(a.friction[window].mean(), rel=1e-12)
    assert given.friction_stats.std == pytest.approx(a.friction[window].std(ddof=1), rel=1e-12)
    assert math.isnan(a.friction[0])      # Fz = 0 at t = 0: ignored, not propagated
    assert np.isfinite(a.friction_average[len(a.time) // 2])


def test_moving_average_and_mser_on_exact_signals():
    t = np.arange(0, 100e-6, 1e-7)
    ramp = 3.0 * t / 1e-4
    avg = analysis.moving_average(t, ramp, 10e-6)
    interior = slice(60, -60)
    assert np.allclose(avg[interior], ramp[interior], atol=1e-3 * 3.0)
    wave = np.sin(2 * np.pi * t / 10e-6)   # one full period per window averages to zero
    assert np.abs(analysis.moving_average(t, wave, 10e-6)[interior]).max() < 0.02
    rng = np.random.default_rng(3)
    step = np.where(np.arange(1000) < 200, 1.0, 0.0) + 0.01 * rng.standard_normal(1000)
    assert 195 <= analysis.mser_truncation(step) <= 205


def test_linear_shear_profile_thickness_and_jump(files):
    a = analysis.analyse_results(files["a"])
    z0, z1 = BAND
    assert a.band.vx_max == pytest.approx(0.8)
    assert a.band.z_low == pytest.approx(z0 + 0.1 * (z1 - z0), rel=1e-9)
    assert a.band.z_high == pytest.approx(z0 + 0.9 * (z1 - z0), rel=1e-9)
    assert a.band.thickness == pytest.approx(0.8 * (z1 - z0), rel=1e-9)
    assert a.velocity_jump == pytest.approx(1.0 - 0.8, rel=1e-9)
    assert a.band.bounded


def test_band_of_randomly_placed_grains_within_half_a_bin():
    rng = np.random.default_rng(7)
    z = rng.uniform(0.0, 100e-6, 3000)
    z0, z1 = 30e-6, 70e-6
    vx = 2.0 * np.clip((z - z0) / (z1 - z0), 0, 1) + 0.01 * rng.standard_normal(len(z))
    band = analysis.shear_band(analysis.velocity_profile(z, vx, 5e-6))
    assert band.thickness == pytest.approx(0.8 * (z1 - z0), abs=2.5e-6)
    assert band.vx_max == pytest.approx(2.0, abs=0.02)


def test_detached_fraction_counts_degradable_grains_moved_over_half_their_size(files):
    a = analysis.analyse_results(files["a"])
    assert a.n_degradable == files["n_degradable"]
    assert a.detached_fraction == pytest.approx(5 / files["n_degradable"])


def test_profile_distance_of_shifted_profile():
    z = np.linspace(0, 1e-4, 50)
    base = analysis.velocity_profile(z, np.clip(z / 1e-4, 0, 1), 1e-5)
    shifted = analysis.velocity_profile(z, np.clip(z / 1e-4, 0, 1) + 0.05, 1e-5)
    assert analysis.profile_distance(base, shifted, 2.0) == pytest.approx(0.025, rel=1e-9)
    assert analysis.profile_distance(base, base, 2.0) == 0.0


def test_report_of_two_identical_files_has_zero_differences(files, tmp_path, capsys):
    out = tmp_path / "report"
    assert report.main([files["a"], files["b"], "-o", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    for path in (files["a"], files["b"]):
        for key in CONTRACT_KEYS:
            assert summary[path][key] is not None, key
    c = summary["comparison"]
    for key in CONTRACT_KEYS + ("profile_distance",):
        assert c[key] == 0.0, key
    # the fixture's displaced grains overlap their neighbours: that is the only warning
    assert c["verdict"] == "agree"
    assert c["warnings"] and all(w.startswith("penalty regime") for w in c["warnings"])
    for name in ("index.html", "summary.csv", "comparison.csv", "friction_history.png",
                 "velocity_profile.png", "side_view.png", "friction_overlay.png"):
        assert (out / name).stat().st_size > 0, name
    html = (out / "index.html").read_text()
    assert "Verdict: agree" in html and "friction_history.png" in html and "--tol-friction" in html


def test_different_scenes_and_samples_are_flagged(files, tmp_path):
    root = files["root"]
    other_sample = str(tmp_path / "other.h5")
    synthetic.make_sample(other_sample, nx=3, ny=3, layers=LAYERS, size=SIZE)
    scene = synthetic.scene_dict(other_sample, "yade", normal_force=9.0)
    c = synthetic.write_results(str(tmp_path / "c.h5"), other_sample, engine="yade", scene=scene,
                                normal_force=9.0, band=BAND, mu=0.45)
    analyses = report.analyse_files([files["a"], c], analysis.Options())
    summary = report.build_summary(analyses, report.compare.Tolerances())
    warnings = " | ".join(summary["comparison"]["warnings"])
    assert "different scenes" in warnings and "groups.upper.force_z" in warnings
    assert "different samples" in warnings and "other.h5" in warnings
    scene_warning = next(w for w in summary["comparison"]["warnings"] if w.startswith("different scenes"))
    assert "yade." not in scene_warning     # engine blocks are not the scene
    assert summary["comparison"]["friction_steady_mean"] == pytest.approx(0.15, abs=0.01)
    assert summary["comparison"]["verdict"] == "disagree"
    assert os.path.exists(root / "a.h5")


@pytest.mark.parametrize("kind", ["truncated", "foreign_hdf5", "not_hdf5", "incomplete"])
def test_bad_files_are_refused_with_one_line(files, tmp_path, capsys, kind):
    bad = tmp_path / f"{kind}.h5"
    if kind == "truncated":
        data = open(files["a"], "rb").read()
        bad.write_bytes(data[: len(data) // 2])
    elif kind == "foreign_hdf5":
        shutil.copy(files["sample"], bad)
    elif kind == "not_hdf5":
        bad.write_text("time,friction\n0,0.3\n")
    else:
        synthetic.write_results(str(bad), files["sample"], completed=False)
    out = tmp_path / "report"
    assert report.main([files["a"], str(bad), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(bad) in err
    assert not out.exists() and not [p for p in os.listdir(tmp_path) if p.startswith(".report")]
    if kind == "incomplete":
        assert "completed" in err
        assert report.main([files["a"], str(bad), "-o", str(out), "--allow-incomplete"]) == 0
        summary = json.loads((out / "summary.json").read_text())
        assert any("incomplete" in w for w in summary["comparison"]["warnings"])


def test_missing_sample_is_refused(files, tmp_path, capsys):
    sample = tmp_path / "gone.h5"
    shutil.copy(files["sample"], sample)
    r = synthetic.write_results(str(tmp_path / "r.h5"), str(sample))
    os.remove(sample)
    assert report.main([r, "-o", str(tmp_path / "rep")]) == 2
    assert "sample.path" in capsys.readouterr().err
    assert report.main([r, "-o", str(tmp_path / "rep"), "--sample", files["sample"]]) == 0


def test_grains_at_rest_have_no_band_but_a_full_velocity_jump(files, tmp_path):
    r = synthetic.write_results(str(tmp_path / "rest.h5"), files["sample"], v_band=0.0, v_upper=1.0)
    a = analysis.analyse_results(r)
    assert a.band.vx_max == 0.0 and math.isnan(a.band.thickness)
    assert a.velocity_jump == pytest.approx(1.0)


def test_overlap_at_snapshot_is_the_depth_of_a_grain_pushed_into_its_neighbour(tmp_path):
    sample = str(tmp_path / "sample.h5")
    groups = synthetic.make_sample(sample, nx=3, ny=3, layers=4, size=SIZE)
    degradable = np.flatnonzero(groups == 1)
    # one grain pushed 0.3 of its size down into the cube under it; the lattice touches at zero
    # depth everywhere else, and lateral neighbours meet over 0 depth too
    pushed = int(degradable[-1])
    plain = synthetic.write_results(str(tmp_path / "plain.h5"), sample)
    deep = synthetic.write_results(str(tmp_path / "deep.h5"), sample, displaced={pushed: [0.0, 0.0, -0.3 * SIZE]})
    assert analysis.analyse_results(plain).overlap_max == pytest.approx(0.0, abs=1e-12)
    a = analysis.analyse_results(deep)
    assert a.overlap_max == pytest.approx(0.3, rel=1e-9)
    assert any("overlap by up to 30.0%" in n for n in a.notes)
