"""scripts/demo.sh (make demo) on stand-in engines (tests/demo_standin.py): its stages, order,
YADE's threads, the verdict it ends with, and its failures (issue 26, item 4). The real engines'
figures are records (docs/comparisons.md); these runs take seconds."""
import os
import subprocess
import sys

import numpy as np
import pytest

from tribogen import formats

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DEMO = os.path.join(ROOT, "scripts", "demo.sh")


@pytest.fixture
def demo(tmp_path):
    standin = tmp_path / "standin"
    standin.write_text(f"#!/bin/sh\nexec {sys.executable} {os.path.join(ROOT, 'tests', 'demo_standin.py')} \"$@\"\n")
    standin.chmod(0o755)
    log = tmp_path / "engines.log"
    out = tmp_path / "demo"

    def run(**env):
        full = {**os.environ, "DEMO_PYTHON": sys.executable, "DEMO_DIR": str(out),
                "DEMO_ENGINE_STANDIN": str(standin), "DEMO_STANDIN_LOG": str(log),
                "PYTHONPATH": ROOT, **env}
        proc = subprocess.run(["bash", DEMO], env=full, capture_output=True, text=True, timeout=300)
        calls = log.read_text().split("\n")[:-1] if log.exists() else []
        return proc, calls
    return run, out


def last_line(text):
    return text.strip().splitlines()[-1]


def test_agreement_is_the_demos_end(demo):
    run, out = demo
    proc, calls = run(DEMO_YADE_THREADS="2")
    assert proc.returncode == 0, proc.stderr
    assert last_line(proc.stderr) == "demo: verdict: agree (both engines in their valid regime)"
    # NSCD first, on one core; then YADE alone on the two
    assert calls == ["nscd 1 agree", "yade 2 agree"]
    assert formats.load_toml(str(out / "agree.toml"))["yade"]["threads"] == 2
    assert (out / "report" / "index.html").exists() and (out / "report" / "summary.json").exists()
    timings = (out / "timings.txt").read_text()
    assert "total" in timings and "report" in timings
    assert not (out / "surrogate").exists()


def test_a_disagreement_where_agreement_is_expected_exits_3(demo):
    run, out = demo
    proc, _ = run(DEMO_YADE_THREADS="1", DEMO_STANDIN_MU_YADE="0.5")
    assert proc.returncode == 3
    assert "demo: verdict: disagree, where agreement is expected" in proc.stderr


def test_a_failed_engine_leaves_the_other_alone_and_exits_1(demo):
    run, out = demo
    proc, calls = run(DEMO_YADE_THREADS="1", DEMO_STANDIN_FAIL="yade")
    assert proc.returncode == 1
    assert "demo: yade failed (exit status 1)" in proc.stderr and "fails as asked" in proc.stderr
    assert (out / "report_nscd_only" / "index.html").exists() and not (out / "report").exists()


def test_the_surrogate_is_a_second_explained_example(demo):
    run, out = demo
    proc, calls = run(DEMO_YADE_THREADS="2", DEMO_SURROGATE="1", DEMO_STANDIN_MU_YADE_DEFAULT_SHEAR="0.55",
                      DEMO_SAMPLE_CONFIG="configs/samples/tiny.toml")
    assert proc.returncode == 0, proc.stderr
    # the surrogate's engines one after the other too
    assert calls == ["nscd 1 agree", "yade 2 agree", "nscd 1 default_shear", "yade 2 default_shear"]
    assert "the surrogate" in proc.stderr and "verdict disagree" in proc.stderr
    assert last_line(proc.stderr).startswith("demo: verdict: agree")
    assert (out / "surrogate" / "report" / "index.html").exists()


def test_yade_threads_default_to_the_free_cores(demo):
    run, out = demo
    proc, calls = run()
    assert proc.returncode == 0, proc.stderr
    threads = int(calls[1].split()[1])
    assert 1 <= threads <= os.cpu_count()
    assert f"demo: YADE on {threads} thread(s)" in proc.stderr


def test_still_grains_have_a_band_of_no_thickness(tmp_path):
    """The demo's flow: the upper body slides on grains that hardly move. A profile whose largest
    mean v_x is not positive has no band (summary: none); the band check compares it as 0, so the
    verdict does not hang on the sign of a creep of 1e-5 of the sliding speed."""
    from comparisons import analysis, compare, synthetic
    sample = str(tmp_path / "s.h5")
    synthetic.make_sample(sample, nx=3, ny=3, layers=6, size=10e-6)
    still = synthetic.write_results(str(tmp_path / "n.h5"), sample, engine="nscd", noise=0.0, v_band=0.0)
    z = formats.read_sample(sample).centroid[:, 2]
    creep = synthetic.write_results(str(tmp_path / "y.h5"), sample, engine="yade", noise=0.0, v_band=0.03,
                                    band=(np.percentile(z, 60), np.percentile(z, 70)))
    wide = synthetic.write_results(str(tmp_path / "w.h5"), sample, engine="yade", noise=0.0, v_band=0.03,
                                   band=(z.min() - 1e-6, z.max()))
    a, b, c = (analysis.analyse_results(p) for p in (still, creep, wide))
    assert a.summary()["shear_band_thickness"] is None or not np.isfinite(a.summary()["shear_band_thickness"])
    assert compare.band_for_comparison(a) == 0.0
    pair = compare.compare_pair(a, b, compare.Tolerances())
    assert pair["checks"]["band"] == "pass" and pair["verdict"] == "agree"
    assert pair["measures"]["band"] == pytest.approx(b.band.thickness / a.grain_size)
    # a band across the whole layer against none: the flows differ, the check fails
    assert compare.compare_pair(a, c, compare.Tolerances())["checks"]["band"] == "fail"
