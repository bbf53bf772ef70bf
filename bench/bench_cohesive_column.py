"""Benchmark (run by hand): the NLGS on the paper's physics, loaded, from a committed state.

    .venv/bin/python bench/bench_cohesive_column.py [--run runs/m100_s1_mu0.3] [--steps 2]
                                                    [--variants default,plain,natural,...]

Issue 24's problem as it stands: the 100 um column of ``configs/samples/mollon2015_100.toml``
under ``configs/scenes/mollon2015.toml`` (cohesion 0.1 N per point, 500 MPa), restored from the
slim checkpoint of its run (``runs/<name>/``, the step it had reached, copied once so that every
variant starts from the same state), then ``--steps`` steps
under each variant of the ``[nscd]`` settings: sweeps a step, natural-map error, wall seconds a
step. The ``default`` variant (the scene's own settings) is the baseline of the same run; the
others change one setting (:data:`VARIANTS`) or the upper body's mass (``upper_mass_x1e6``: the
heavy body made a near wall, to tell its coupling from the pack's) or the parallel sweep
(``slabs_*``: the slabs of a 2-thread engine, swept by one thread and by two). One core but for
``slabs_2_threads``; the machine's load is in the record.
"""
from __future__ import annotations

import argparse
import copy
import glob
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time

import numba
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from bench.record import Run  # noqa: E402
from solver.model import build_model  # noqa: E402
from solver.run import load_checkpoint, sample_digest  # noqa: E402
from solver.state import State  # noqa: E402
from solver.step import Engine  # noqa: E402
from tribogen import formats  # noqa: E402

VARIANTS = {
    "default": {},
    "plain": {"acceleration": False},
    "nncg": {"acceleration": "nncg"},
    "natural": {"norm": "natural"},
    "symmetric": {"ordering": "symmetric"},
    "relaxation_1.3": {"relaxation": 1.3},
    "upper_mass_x1e6": {},
    # the parallel sweep (solver.nlgs.parallel): the slabs of a 2-thread engine swept by one
    # thread (the ordering's and the memory order's effect alone), then by two
    "slabs_1_thread": {},
    "slabs_2_threads": {},
}
# variant -> (threads, slabs as for this many threads)
THREADS = {"slabs_1_thread": (1, 2), "slabs_2_threads": (2, 2)}


def measure(run_dir, variant, steps):
    """``steps`` steps of ``variant`` from the checkpoint, after one untimed step from it that
    compiles whatever kernels the variant uses."""
    run_steps(run_dir, variant, 1)
    return run_steps(run_dir, variant, steps)


def run_steps(run_dir, variant, steps):
    scene_path = os.path.join(run_dir, "scene.toml")
    scene, sample = formats.load_scene(scene_path)
    model = build_model(scene, sample, scene_path)
    saved = load_checkpoint(os.path.join(run_dir, "results.h5.checkpoint.npz"), formats.dump_toml(scene),
                            sample_digest(scene["sample"]["path"]))
    if variant == "upper_mass_x1e6":
        gid = [g for g, n in model.group_names.items() if n == scene["run"]["monitor"]][0]
        model.body_mass[model.body_group == gid] *= 1e6
    settings = copy.deepcopy(scene)
    settings["nscd"].update(VARIANTS[variant])
    engine = Engine(model, settings, monitor=np.zeros(model.n_body, dtype=np.bool_))
    threads = THREADS.get(variant, (1, 1))
    numba.set_num_threads(threads[0])
    engine.plan_for_threads(threads[1])
    state = State(saved["position"].copy(), saved["quaternion"].copy(), saved["velocity"].copy(),
                  float(saved["time"]), int(saved["step"]))
    engine.restore({k[7:]: v for k, v in saved.items() if k.startswith("engine_")}, state)
    rows = []
    for _ in range(steps):
        start = time.perf_counter()
        info = engine.step(state)
        rows.append({"case": f"step {state.step}", "variant": variant, "sweeps": int(info.sweeps),
                     "error": float(info.error), "contacts": int(info.contacts),
                     "seconds": round(time.perf_counter() - start, 2), "threads": threads[0],
                     "slabs": int(engine.slabs), "serial_contacts": int(engine.serial_contacts),
                     "capped": bool(info.sweeps >= engine.max_sweeps)})
        print(f"{variant}: step {state.step}: {info.sweeps} sweeps, error {info.error:.3g}, "
              f"{rows[-1]['seconds']} s", file=sys.stderr, flush=True)
    return rows


def measure_commit(rev, frozen, steps):
    """The rows of the 'default' variant of commit ``rev``'s own bench script and engine, run in
    a temporary detached worktree on the state in ``frozen`` (its kernels compiled by a first
    run of one step)."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    with tempfile.TemporaryDirectory(prefix="bench-baseline-") as work:
        tree, records = os.path.join(work, "tree"), os.path.join(work, "records")
        subprocess.run(["git", "-C", root, "worktree", "add", "--detach", "-q", tree, rev], check=True)
        try:
            env = dict(os.environ, BENCH_RECORDS=records, NUMBA_NUM_THREADS="1")
            # once for one step to compile its kernels into the tree's cache, once measured
            for n in (1, steps):
                shutil.rmtree(records, ignore_errors=True)
                subprocess.run([sys.executable, "bench/bench_cohesive_column.py", "--run", frozen,
                                "--steps", str(n), "--variants", "default"], cwd=tree, env=env,
                               check=True)
            (path,) = glob.glob(os.path.join(records, "bench_cohesive_column", "*.json"))
            with open(path) as f:
                rows = json.load(f)["baseline"]
        finally:
            subprocess.run(["git", "-C", root, "worktree", "remove", "--force", tree], check=True)
    commit = subprocess.run(["git", "-C", root, "rev-parse", "--short", rev], check=True,
                            capture_output=True, text=True).stdout.strip()
    return [dict(row, variant=f"default at {commit}") for row in rows]


def main(argv=None):
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--run", default="runs/m100_s1_mu0.3", help="a run folder with its checkpoint")
    parser.add_argument("--steps", type=int, default=2)
    parser.add_argument("--variants", default=",".join(VARIANTS))
    parser.add_argument("--baseline-commit", metavar="REV",
                        help="the baseline is the 'default' variant of this commit's engine (a "
                             "temporary worktree, one core), run first on the same state; "
                             "without it, this tree's 'default'")
    args = parser.parse_args(argv)
    record = Run("bench_cohesive_column", argv)
    names = [v for v in args.variants.split(",") if v]
    for v in names:
        if v not in VARIANTS:
            parser.error(f"--variants: unknown {v!r} (known: {', '.join(VARIANTS)})")
    # one copy of the state for every variant (the run may be going on, checkpointing anew)
    with tempfile.TemporaryDirectory(prefix="bench-cohesive-") as frozen:
        for name in ("scene.toml", "sample.h5", "results.h5.checkpoint.npz"):
            shutil.copy(os.path.join(args.run, name), frozen)
        if args.baseline_commit:
            baseline = measure_commit(args.baseline_commit, frozen, args.steps)
            figures = [row for v in names for row in measure(frozen, v, args.steps)]
        else:
            baseline = measure(frozen, "default", args.steps)
            figures = [row for v in names if v != "default"
                       for row in measure(frozen, v, args.steps)]
    against = (f"the 'default' variant of {baseline[0]['variant'][len('default at '):]}'s engine"
               if args.baseline_commit else "the scene's own settings")
    path = record.write(figures, baseline=baseline,
                        notes=f"from the checkpoint of {args.run} ({baseline[0]['case']} first); one "
                              f"setting changed per variant; baseline: {against}, same run")
    print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
