"""A stand-in engine for scripts/demo.sh's tests (DEMO_ENGINE_STANDIN): ENGINE THREADS SCENE RESULTS.

Writes a synthetic results file of the scene's sample (comparisons.synthetic) whose steady
friction is $DEMO_STANDIN_MU_<ENGINE> (0.3 by default; $DEMO_STANDIN_MU_<ENGINE>_<SCENE STEM>
first), appends "ENGINE THREADS SCENE-STEM" to $DEMO_STANDIN_LOG, and exits 1 without results
when $DEMO_STANDIN_FAIL names the engine.
"""
import os
import sys

from comparisons import synthetic
from tribogen import formats


def main(argv):
    engine, threads, scene_path, results = argv
    stem = os.path.splitext(os.path.basename(scene_path))[0]
    with open(os.environ["DEMO_STANDIN_LOG"], "a") as fh:
        fh.write(f"{engine} {threads} {stem}\n")
    if os.environ.get("DEMO_STANDIN_FAIL") == engine:
        print(f"error: {scene_path}: the stand-in {engine} fails as asked", file=sys.stderr)
        return 1
    scene, sample = formats.load_scene(scene_path)
    key = f"DEMO_STANDIN_MU_{engine.upper()}"
    mu = float(os.environ.get(f"{key}_{stem.upper()}", os.environ.get(key, "0.3")))
    force = -scene["groups"]["upper"]["force_z"][-1][1]
    synthetic.write_results(results, scene["sample"]["path"], engine=engine, scene=scene, mu=mu, noise=0.0,
                            duration=scene["run"]["duration"], ramp=scene["run"]["duration"] / 5,
                            normal_force=force, tau=scene["run"]["duration"] / 50)
    print(f"{engine} stand-in: friction {mu} on {threads} thread(s)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
