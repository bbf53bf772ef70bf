"""``python -m comparisons converge SCENE.toml [--young E1 E2 ...] -o DIR``: YADE's stiffness ladder.

A penalty engine approaches the rigid limit as its stiffness rises; the rigid NSCD engine is that
limit. The command runs NSCD once and YADE at each stiffness (``yade.young``) of a ladder, all as
tasks of a Dask cluster (:mod:`comparisons.cluster`), and writes into ``DIR``:

- ``converge.json``: ``nscd`` (the run's report summary), ``yade`` (one entry per rung, softest
  first: ``young``, ``steps``, ``wall_seconds``, ``overlap_max``, ``friction_steady_mean``,
  ``shear_band_thickness``, ``velocity_jump``, ``profile_distance`` to the NSCD run, ``verdict``
  of the pair; a rung whose YADE run failed, e.g. stopped by its divergence guard, has ``verdict``
  "failed", its ``error`` and no figures), ``verdict`` (the stiffest finished rung's against
  NSCD, by the report's tolerances), ``failed``, ``physics`` (friction, cohesion, restitution,
  density of the runs), ``overrides`` (``--set``), ``yade_threads``,
  ``extrapolation`` (per quantity, its least-squares line against ``overlap_max`` over the rungs
  and its value at zero overlap, the rigid limit, beside NSCD's; ``sound`` when at least three
  rungs lie below :data:`EXTRAPOLATE_BELOW` overlap and the quantity moves monotonically with it);
- ``converge.png``: each quantity against ``overlap_max`` with NSCD's value as the limit;
- ``runs/``: the scenes, results and logs; a run already complete on the same scene (physics,
  groups, run and its engine's block but for the cost-only ``yade.threads``) is not run again, nor
  is a YADE run that failed on it (``<run>.failed``): resumable; ``--fresh`` reruns.

``--set KEY=VALUE`` changes every run alike, e.g. ``--set physics.cohesion=0.1`` for the paper's
cohesion per contact point in both engines. ``--yade-threads N`` runs YADE as ``yade -jN``
(``yade.threads``): by default the local cluster's free cores shared among its workers, so with
``--workers 1`` on an idle 2-core machine each YADE run, alone after NSCD's, gets both.

Without ``--young`` the ladder is chosen from the scene: its own ``yade.young`` first, then ten
times stiffer each rung, until the largest overlap at the snapshot falls below
:data:`OVERLAP_TARGET` (or :data:`MAX_RUNGS` rungs): the runs of a round go side by side.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys

import numpy as np

from comparisons import analysis, cluster, compare, engines, report, scenes
from comparisons.figures import _save, plt
from tribogen import formats
from tribogen.formats import FormatError

OVERLAP_TARGET = 0.015      # stop the default ladder below this overlap (fraction of a grain)
MAX_RUNGS = 5
RUNG_FACTOR = 10.0
EXTRAPOLATE_BELOW = 0.2     # rungs whose overlap exceeds this are not on the rigid limit's line
QUANTITIES = ("friction_steady_mean", "shear_band_thickness", "velocity_jump", "profile_distance")


def _stem(young):
    return f"yade_young_{young:.3g}".replace("+", "")


def plan(out_dir, scene_path, youngs, overrides=(), yade_threads=1):
    """Write the NSCD scene and one YADE scene per stiffness; returns {label: (engine, scene, results)}.

    ``overrides`` ([(dotted key, value)], ``--set``) apply to every run, both engines alike (e.g.
    ``physics.cohesion``); ``yade_threads`` sets each YADE scene's ``yade.threads`` (its ``-jN``),
    which changes the cost of a run, not its physics."""
    runs = os.path.join(out_dir, "runs")
    os.makedirs(runs, exist_ok=True)
    overrides = list(overrides)
    out = {"nscd": ("nscd", os.path.join(runs, "nscd.toml"), os.path.join(runs, "nscd.h5"))}
    scenes.write_scene(scene_path, out["nscd"][1], overrides=overrides,
                       header=f"# converge: NSCD on {scene_path}")
    for young in youngs:
        stem = os.path.join(runs, _stem(young))
        scenes.write_scene(scene_path, stem + ".toml",
                           overrides=overrides + [("yade.young", float(young)), ("yade.threads", int(yade_threads))],
                           header=f"# converge: YADE at young = {young:g} Pa on {scene_path}")
        out[_stem(young)] = ("yade", stem + ".toml", stem + ".h5")
    return out


# keys of a run's own engine block that change its cost, not its physics: a run recorded with
# another value is still reused
COST_ONLY = {"yade": ("threads",), "nscd": ("checkpoint_interval",)}


def complete(results, scene=None, engine=None):
    """True when ``results`` is a completed run of the scene file ``scene`` (the same physics,
    run and groups, and the same settings of ``engine``'s own block but for :data:`COST_ONLY`)."""
    recorded = analysis.recorded_scene(results)
    if recorded is None:
        return False
    if scene is None:
        return True
    planned = formats.load_scene(scene, check_sample=False)[0]
    if compare.scene_differences(recorded, planned):
        return False
    skip = COST_ONLY.get(engine, ())
    mine = {k: v for k, v in planned.get(engine, {}).items() if k not in skip}
    # a key added to the format since the run was recorded ran at its default
    spec = formats.SCENE_SPEC.get(engine, {})
    done = recorded.get(engine, {})
    return all(done.get(k, spec[k].default if k in spec else None) == v for k, v in mine.items())


def failed_marker(results):
    return results[:-3] + ".failed"


def recorded_failure(results, scene):
    """The error of an earlier failed run of the scene file ``scene`` (its marker beside
    ``results`` holds the scene's text as run), else None."""
    try:
        with open(failed_marker(results)) as fh:
            marker = json.load(fh)
        with open(scene) as fh:
            text = fh.read()
    except (OSError, ValueError):
        return None
    return marker.get("error") if marker.get("scene_toml") == text else None


def run(planned, fresh, timeout, scheduler, workers):
    """Run the planned runs not yet complete (nor failed before on the same scene); returns
    {label: error} of the YADE runs that failed, now or before (a stiffness at which YADE diverges
    is a result of the ladder, written beside its results as ``<run>.failed``); raises EngineError
    when the NSCD run fails (there is no limit to compare with)."""
    tasks, failures = [], {}
    for label, (engine, scene, results) in planned.items():
        if fresh or not complete(results, scene, engine):
            earlier = None if fresh or engine != "yade" else recorded_failure(results, scene)
            if earlier:
                failures[label] = earlier
                continue
            engines.check_runnable(engine)
            tasks.append(cluster.Task(engine, scene, results, log=results[:-3] + ".log", timeout=timeout,
                                      label=label))
    labels = [t.label for t in tasks]
    for task in tasks:
        task.label = f"converge {task.label}"
    for label, outcome in zip(labels, cluster.run_tasks(tasks, scheduler, workers)):
        engine, scene, results = planned[label]
        if not outcome.error:
            if os.path.exists(failed_marker(results)):
                os.remove(failed_marker(results))
            continue
        if engine != "yade":
            raise engines.EngineError(outcome.error)
        failures[label] = outcome.error + last_error_line(results[:-3] + ".log")
        with open(scene) as fh:
            marker = {"error": failures[label], "scene_toml": fh.read()}
        with formats.atomic_write(failed_marker(results)) as tmp, open(tmp, "w") as fh:
            json.dump(marker, fh)
    return failures


def last_error_line(log):
    """``: <the log's last 'error:' line>`` (YADE's one-line reason, e.g. its divergence guard), or ''."""
    try:
        with open(log, errors="replace") as fh:
            lines = [line.strip() for line in fh if line.startswith("error:")]
    except OSError:
        return ""
    return f": {lines[-1]}" if lines else ""


def failed_rung(young, path, error):
    """The ``converge.json`` entry of a YADE run that did not finish: no figures, verdict "failed"."""
    return {"young": float(young), "path": path, "steps": math.nan, "wall_seconds": math.nan,
            "overlap_max": math.nan, **{key: math.nan for key in QUANTITIES}, "verdict": "failed",
            "checks": {}, "error": error}


def default_yade_threads(scheduler=None, workers=None):
    """YADE's OpenMP threads per run: on the local cluster, this machine's free cores shared among
    its workers (2 on an idle 2-core machine with ``--workers 1``: the NSCD run goes first, then
    each YADE run alone); 1 on a remote scheduler, whose hosts this machine cannot see."""
    if scheduler:
        return 1
    free = cluster.free_cores()
    return max(1, free // max(1, workers or free))


def rung(nscd, yade, tolerances):
    """The ``converge.json`` entry of one YADE run against the NSCD run."""
    s = yade.summary()
    pair = compare.compare_pair(nscd, yade, tolerances)
    return {"young": float(yade.settings.get("young", math.nan)), "path": yade.path, "steps": s["steps"],
            "wall_seconds": s["wall_seconds"], "overlap_max": s["overlap_max"],
            "friction_steady_mean": s["friction_steady_mean"], "shear_band_thickness": s["shear_band_thickness"],
            "velocity_jump": s["velocity_jump"], "profile_distance": pair["profile_distance"],
            "verdict": pair["verdict"], "checks": pair["checks"]}


def extrapolate(rungs, nscd_summary):
    """Per quantity: the line against overlap over the rungs below EXTRAPOLATE_BELOW, its zero."""
    out = {}
    use = [r for r in rungs if math.isfinite(r["overlap_max"]) and r["overlap_max"] < EXTRAPOLATE_BELOW]
    for key in QUANTITIES:
        pts = [(r["overlap_max"], r[key]) for r in use if math.isfinite(r[key])]
        limit = 0.0 if key == "profile_distance" else nscd_summary[key]
        entry = {"nscd": limit, "rungs_used": len(pts), "rigid_limit": math.nan, "slope": math.nan,
                 "sound": False}
        if len(pts) >= 2 and np.ptp([p[0] for p in pts]) > 0:
            x, y = np.array(pts).T
            slope, intercept = np.polyfit(x, y, 1)
            order = np.argsort(x)
            steps = np.sign(np.diff(y[order]))
            entry.update(rigid_limit=float(intercept), slope=float(slope),
                         sound=bool(len(pts) >= 3 and (np.all(steps >= 0) or np.all(steps <= 0))))
            if math.isfinite(limit):
                entry["rigid_limit_minus_nscd"] = float(intercept - limit)
        out[key] = entry
    return out


def figure(rungs, nscd_summary, path):
    fig, axes = plt.subplots(1, len(QUANTITIES), figsize=(4.2 * len(QUANTITIES), 3.8))
    for ax, key in zip(axes, QUANTITIES):
        x = [r["overlap_max"] for r in rungs]
        y = [r[key] for r in rungs]
        ax.plot(x, y, "o-", label="YADE rungs")
        for r in rungs:
            if math.isfinite(r["overlap_max"]) and math.isfinite(r[key]):
                ax.annotate(f"{r['young']:.2g}", (r["overlap_max"], r[key]), fontsize=7,
                            textcoords="offset points", xytext=(3, 3))
        limit = 0.0 if key == "profile_distance" else nscd_summary[key]
        if limit is not None and math.isfinite(limit):
            ax.axhline(limit, color="k", ls="--", lw=1, label="NSCD (rigid limit)")
            ax.plot([0.0], [limit], "k*", ms=9)
        ax.set_xscale("symlog", linthresh=1e-3)
        ax.set_xlabel("largest overlap / grain")
        ax.set_title(key, fontsize=9)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    _save(fig, path, "png")


def default_ladder(scene_path):
    base = formats.load_scene(scene_path, check_sample=False)[0]["yade"]["young"]
    return [base * RUNG_FACTOR ** k for k in range(MAX_RUNGS)]


def converge(scene_path, out_dir, youngs=None, tolerances=None, options=None, fresh=False, timeout=None,
             scheduler=None, workers=None, overrides=(), yade_threads=None):
    """Run the ladder and write ``out_dir``; returns the ``converge.json`` dict."""
    overrides = list(overrides)
    if yade_threads is None:
        yade_threads = default_yade_threads(scheduler, workers)
    tolerances = tolerances or compare.Tolerances()
    options = options or analysis.Options()
    os.makedirs(out_dir, exist_ok=True)
    if youngs:
        ladder, adaptive = sorted(float(y) for y in youngs), False
    else:
        ladder, adaptive = default_ladder(scene_path), True
    done = 2 if adaptive else len(ladder)        # a round: the softest rungs first, side by side
    while True:
        planned = plan(out_dir, scene_path, ladder[:done], overrides, yade_threads)
        failures = run(planned, fresh, timeout, scheduler, workers)
        fresh = False                       # a round's runs are not rerun by the next round
        nscd = analysis.analyse_results(planned["nscd"][2], options, label="nscd")
        rungs = [failed_rung(y, planned[_stem(y)][2], failures[_stem(y)]) if _stem(y) in failures else
                 rung(nscd, analysis.analyse_results(planned[_stem(y)][2], options, label=_stem(y)), tolerances)
                 for y in ladder[:done]]
        # a failed rung (NaN overlap) does not stop the default ladder: the next is stiffer
        if not adaptive or done >= len(ladder) or rungs[-1]["overlap_max"] < OVERLAP_TARGET:
            break
        done += 1
    nscd_summary = nscd.summary()
    finished = [r for r in rungs if r["verdict"] != "failed"]
    physics = formats.load_scene(planned["nscd"][1], check_sample=False)[0]["physics"]
    data = {"scene": os.path.abspath(scene_path), "overrides": {k: v for k, v in overrides},
            "physics": {k: physics[k] for k in ("friction", "cohesion", "restitution", "density")},
            "yade_threads": int(yade_threads), "nscd": nscd_summary, "yade": rungs,
            "verdict": finished[-1]["verdict"] if finished else "undetermined",
            "stiffest": finished[-1]["young"] if finished else math.nan,
            "failed": [{"young": r["young"], "error": r["error"]} for r in rungs if r["verdict"] == "failed"],
            "overlap_target": OVERLAP_TARGET if adaptive else None,
            "extrapolation": extrapolate(rungs, nscd_summary), "tolerances": tolerances.as_dict()}
    text = json.dumps(report.jsonable(data), indent=1, allow_nan=False)   # before either file is replaced
    with formats.atomic_write(os.path.join(out_dir, "converge.png")) as tmp:
        figure(rungs, nscd_summary, tmp)
    with formats.atomic_write(os.path.join(out_dir, "converge.json")) as tmp, open(tmp, "w") as fh:
        fh.write(text)
    return data


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m comparisons converge",
                                     description="NSCD once and YADE at rising stiffness: how the penalty "
                                                 "engine approaches the rigid limit.")
    parser.add_argument("scene", help="scene file (its yade.young is the first rung of the default ladder)")
    parser.add_argument("-o", "--output", required=True, help="folder (runs kept in it; resumable)")
    parser.add_argument("--young", type=float, nargs="+", help="Pa: the ladder (default: x10 from the "
                        f"scene's until the overlap is below {OVERLAP_TARGET:g} of a grain, at most {MAX_RUNGS})")
    parser.add_argument("--timeout", type=float, help="s of wall time per run")
    parser.add_argument("--fresh", action="store_true", help="rerun complete runs")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a scene key in every run, both engines alike, e.g. "
                             "--set physics.cohesion=0.1 (repeatable)")
    parser.add_argument("--yade-threads", type=int, metavar="N",
                        help="YADE's OpenMP threads per run (yade -jN; default: the free cores "
                             "shared among the local workers, 1 with --scheduler)")
    cluster.add_arguments(parser)
    report.add_analysis_arguments(parser)
    report.add_tolerance_arguments(parser)
    args = parser.parse_args(argv)
    if args.yade_threads is not None and args.yade_threads < 1:
        parser.error("--yade-threads must be at least 1")
    try:
        overrides = [scenes.parse_assignment(text) for text in args.set]
        data = converge(args.scene, args.output, args.young, report.tolerances_from(args), report.options_from(args),
                        args.fresh, args.timeout, args.scheduler, args.workers, overrides, args.yade_threads)
    except (FormatError, engines.EngineError) as exc:
        print(f"comparisons converge: {exc}", file=sys.stderr)
        return 2
    n = data["nscd"]
    ph = data["physics"]
    print(f"physics: friction {ph['friction']:g}, cohesion {ph['cohesion']:g} N per contact point; "
          f"YADE on {data['yade_threads']} thread(s)", file=sys.stderr)
    print(f"nscd: friction {n['friction_steady_mean']:.4g}, band {n['shear_band_thickness']:.4g} m, "
          f"jump {n['velocity_jump']:.4g} m/s", file=sys.stderr)
    for r in data["yade"]:
        if r["verdict"] == "failed":
            print(f"yade E = {r['young']:.3g} Pa: failed: {r['error']}", file=sys.stderr)
            continue
        print(f"yade E = {r['young']:.3g} Pa: overlap {r['overlap_max']:.3g}, friction {r['friction_steady_mean']:.4g}, "
              f"profile distance {r['profile_distance']:.3g}: {r['verdict']}", file=sys.stderr)
    print(f"verdict (stiffest finished rung): {data['verdict']}", file=sys.stderr)
    print(os.path.join(args.output, "converge.json"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
