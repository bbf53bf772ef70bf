"""Benchmark of the YADE runs: steps/s and CPU us per pair per step, with and without the project's step.

    .venv/bin/python bench/bench_yade.py [--grains 100 300 1000] [--steps 20 12 6] [--threads 1 2] [--workdir DIR]

For each size, a shear-test sample of about that many grains is generated with tribogen (the
tiny config with its period widened so that the grain count scales with the area) and its shear
scene is run twice in YADE for a fixed number of steps:
- ``project``: YADE's volumetric normal law + the project's contact step (friction, implicit
  damping, cohesion, torques) in a PyRunner, as the runs use it;
- ``yade``: YADE's own law with friction (restitution 1, no cohesion: what it can do alone),
  the baseline of the ratio.
Each at every ``--threads`` count (YADE's OpenMP threads, ``yade -jN`` with ``yade.threads = N``;
1 and 2 by default): ``wall_vs_j1`` is the run's steps/s over the same mode's at one thread, same
sample, same run (YADE parallelises its own loops, the collider and the CGAL intersections; the
project's step is Python, one thread). A run's ``cpu_seconds`` adds up every thread's CPU.
Printed per run: bodies in YADE (periodic copies included), pairs checked and pairs overlapping
per step, steps/s (wall), CPU us per pair per step and per overlapping contact per step
(process CPU time / steps / pairs or contacts), the share of the PyRunner step, and the ratio of
CPU per step against the ``yade`` baseline. The machine's
load is printed too: wall figures are only as quiet as the machine.
"""
import argparse
import os
import subprocess
import sys
import tempfile

import numpy as np

REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO_ROOT)

from bench.record import Run  # noqa: E402
from tribogen import formats  # noqa: E402
from yade_runs import handmade  # noqa: E402

TINY_CONFIG = os.path.join(REPO_ROOT, "configs", "samples", "tiny.toml")
TINY_GRAINS = 24          # grains of the tiny config (30 um x 30 um)
TIME_STEP = 2e-9          # s, fixed so that every run makes the same number of steps


def make_sample(workdir, grains):
    """Generate a sample of about ``grains`` grains; returns (path, n_body)."""
    config = formats.load_toml(TINY_CONFIG)
    scale = float(np.sqrt(grains / TINY_GRAINS))
    config["domain"]["lx"] = config["domain"]["lx"] * scale
    config["domain"]["ly"] = config["domain"]["ly"] * scale
    config_path = os.path.join(workdir, f"grains{grains}.toml")
    with open(config_path, "w") as fh:
        fh.write(formats.dump_toml(config))
    sample_path = os.path.join(workdir, f"grains{grains}.h5")
    subprocess.run([sys.executable, "-m", "tribogen", "generate", config_path, "-o", sample_path],
                   check=True, cwd=REPO_ROOT, capture_output=True)
    sample = formats.read_sample(sample_path)
    return sample_path, sample.n_body, sample.lx * sample.ly


def shear_scene(workdir, sample_path, area, steps, mode, threads=1):
    """A shear scene of ``steps`` steps; ``mode`` is yade.contact_step, ``threads`` yade.threads."""
    pressure = 5e6
    scene = {"sample": {"path": sample_path},
             "physics": {"density": 7800.0, "friction": 0.3, "cohesion": 0.0,
                         "restitution": 0.0 if mode == "project" else 1.0},
             "groups": {"substrate": {"motion": "fixed"}, "degradable": {"motion": "free"},
                        "upper": {"motion": "rigid", "blocked": ["y", "rx", "ry", "rz"],
                                  "velocity_x": [[0.0, 0.5]], "force_z": [[0.0, -pressure * area]]}},
             "run": {"duration": steps * TIME_STEP, "series_interval": TIME_STEP, "monitor": "upper"},
             "yade": {"young": 2.1e9, "time_step": TIME_STEP, "contact_step": mode, "threads": threads}}
    path = os.path.join(workdir, f"{os.path.basename(sample_path)[:-3]}_{mode}_j{threads}.toml")
    handmade.write_scene(path, scene)
    return path


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--grains", type=int, nargs="+", default=[100, 300, 1000])
    parser.add_argument("--steps", type=int, nargs="+", default=[20, 12, 6],
                        help="steps per run, one per size")
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2],
                        help="YADE threads (yade -jN) of each run; the first is the baseline of wall_vs_j1")
    parser.add_argument("--workdir", default=None)
    args = parser.parse_args(argv)
    if handmade.yade_executable() is None:
        print("yade is not installed", file=sys.stderr)
        return 1
    run = Run("bench_yade", argv)
    figures, baseline = [], []
    single = {}                 # (grains, mode) -> steps/s at the first thread count
    workdir = args.workdir or tempfile.mkdtemp(prefix="bench_yade_")
    os.makedirs(workdir, exist_ok=True)
    print(f"load average: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores; work files in {workdir}")
    header = (f"{'grains':>6} {'bodies':>6} {'mode':>8} {'-j':>3} {'steps':>5} {'pairs':>6} {'overlap':>7} "
              f"{'steps/s':>8} {'us/pair/step':>12} {'us/contact/step':>15} {'PyRunner %':>10} "
              f"{'CPU/step vs yade':>16} {'wall vs -j1':>11}")
    print(header)
    for grains, steps in zip(args.grains, args.steps):
        sample_path, n_body, area = make_sample(workdir, grains)
        for threads in args.threads:
            rows = {}
            for mode in ("yade", "project"):
                scene = shear_scene(workdir, sample_path, area, steps, mode, threads)
                out = scene[:-5] + "_results.h5"
                proc = handmade.run_yade(scene, out, timeout=3600, threads=threads)
                if proc.returncode != 0:
                    print(f"{grains:>6} {mode} -j{threads}: failed (exit {proc.returncode}): "
                          f"{proc.stderr.strip().splitlines()[-1:]}")
                    continue
                r = formats.read_results(out)
                pairs = float(np.mean(r.engine_data["interactions"]))
                overlap = float(np.mean(r.engine_data["contacts"]))
                cpu = float(r.attrs["cpu_seconds"])
                steps_done = int(r.attrs["steps"])
                bodies = int(r.attrs["cell_copies"]) * n_body
                rate = steps_done / float(r.attrs["wall_seconds"])
                rows[mode] = cpu / steps_done
                ratio = rows[mode] / rows["yade"] if "yade" in rows else float("nan")
                first = single.get((grains, mode))
                vs_j1 = rate / first if first else float("nan")
                if first is None:
                    single[(grains, mode)] = rate
                print(f"{grains:>6} {bodies:>6} {mode:>8} {threads:>3} {steps_done:>5} {pairs:>6.0f} {overlap:>7.0f} "
                      f"{rate:>8.2f} "
                      f"{1e6 * cpu / steps_done / max(pairs, 1.0):>12.0f} "
                      f"{1e6 * cpu / steps_done / max(overlap, 1.0):>15.0f} "
                      f"{100 * float(r.attrs['project_step_seconds']) / float(r.attrs['wall_seconds']):>10.1f} "
                      f"{ratio:>16.2f} {vs_j1:>11.2f}", flush=True)
                (baseline if mode == "yade" else figures).append({
                    "case": f"{grains} grains" + (f", -j{threads}" if threads != 1 else ""),
                    "mode": mode, "threads": threads, "bodies": bodies, "steps": steps_done,
                    "pairs": pairs, "overlapping": overlap,
                    "steps_per_s": rate,
                    "cpu_us_per_pair_step": 1e6 * cpu / steps_done / max(pairs, 1.0),
                    "cpu_us_per_contact_step": 1e6 * cpu / steps_done / max(overlap, 1.0),
                    "project_step_share": float(r.attrs["project_step_seconds"]) / float(r.attrs["wall_seconds"]),
                    "cpu_vs_yade": None if ratio != ratio else ratio,
                    "wall_vs_j1": None if vs_j1 != vs_j1 else vs_j1})
    run.write(figures, baseline, notes="baseline: YADE's own law (contact_step = \"yade\"), same sample, same "
              f"threads, same run; wall_vs_j1: steps/s over the same mode's at -j{args.threads[0]}, same run")
    return 0


if __name__ == "__main__":
    sys.exit(main())
