"""Running the two engines through their CONTRACT commands (the studies' only contact with them).

- NSCD: ``.venv/bin/python -m solver run SCENE.toml -o RESULTS.h5``;
- YADE: ``yade -n -x yade_runs/run_scene.py SCENE.toml RESULTS.h5``, in a clean environment: Debian's
  YADE runs on ``/usr/bin/python3.11`` with Debian's numpy, so nothing of the venv may reach it.

Nothing here imports either engine; a run is a subprocess whose stderr (its progress) is passed
through, and whose results file is checked to be readable and completed.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import threading
import time
import tomllib
from dataclasses import dataclass

from comparisons.analysis import load_results

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ENGINES = ("nscd", "yade")
# Environment variables through which a venv (or any other Python) would leak into YADE's.
PYTHON_ENV = ("VIRTUAL_ENV", "PYTHONPATH", "PYTHONHOME", "PYTHONSTARTUP", "PYTHONUSERBASE",
              "CONDA_PREFIX", "__PYVENV_LAUNCHER__")


class EngineError(RuntimeError):
    """An engine could not run or did not leave a completed results file (one-line message)."""


def venv_python():
    path = os.path.join(ROOT, ".venv", "bin", "python")
    return path if os.path.exists(path) else sys.executable


def clean_env():
    """os.environ without the venv: its variables dropped and its bin/ folder taken off PATH."""
    env = {k: v for k, v in os.environ.items() if k not in PYTHON_ENV}
    venv_bin = os.path.join(ROOT, ".venv", "bin")
    prefix_bin = os.path.join(sys.prefix, "bin")
    parts = [p for p in env.get("PATH", "/usr/bin:/bin").split(os.pathsep)
             if p and os.path.abspath(p) not in (venv_bin, prefix_bin)]
    env["PATH"] = os.pathsep.join(parts)
    env["PYTHONNOUSERSITE"] = "1"
    return env


def yade_threads(scene):
    """The scene's ``yade.threads`` (1 when absent or unreadable: the run itself reports a bad file)."""
    try:
        with open(scene, "rb") as fh:
            value = tomllib.load(fh).get("yade", {}).get("threads", 1)
    except (OSError, tomllib.TOMLDecodeError):
        return 1
    return value if isinstance(value, int) and not isinstance(value, bool) and value > 1 else 1


def command(engine, scene, results):
    """The CONTRACT command line and environment of ``engine`` for one scene; YADE gets ``-jN``
    when the scene asks for ``yade.threads = N`` (its OpenMP threads are fixed at start-up, and
    ``run_scene.py`` refuses a scene whose count differs from YADE's)."""
    if engine == "nscd":
        return [venv_python(), "-m", "solver", "run", scene, "-o", results], dict(os.environ)
    if engine == "yade":
        threads = yade_threads(scene)
        jobs = [f"-j{threads}"] if threads > 1 else []
        return (["yade", "-n", *jobs, "-x", os.path.join(ROOT, "yade_runs", "run_scene.py"), scene, results],
                clean_env())
    raise EngineError(f"unknown engine {engine!r} (known: {', '.join(ENGINES)})")


def check_runnable(engine):
    """Raise :class:`EngineError` saying what is missing when ``engine`` cannot be run here."""
    if engine == "nscd":
        if not os.path.exists(os.path.join(ROOT, "solver", "run.py")):
            raise EngineError("nscd: solver/run.py does not exist yet: `python -m solver run` cannot run")
    elif engine == "yade":
        if shutil.which("yade", path=clean_env()["PATH"]) is None:
            raise EngineError("yade: the `yade` command is not on PATH (scripts/setup.sh installs it)")
        if not os.path.exists(os.path.join(ROOT, "yade_runs", "run_scene.py")):
            raise EngineError("yade: yade_runs/run_scene.py does not exist yet")
    else:
        raise EngineError(f"unknown engine {engine!r} (known: {', '.join(ENGINES)})")


# YADE's CGAL intersection warnings come by the thousand each second; counted, not copied.
NOISE = ("Unhandled switch case",)


@dataclass
class Timing:
    """Cost of one engine run: wall seconds, and CPU seconds (user + system) of its process tree.

    On a machine shared with other jobs the CPU time is the fairer measure of work.
    """

    wall: float
    cpu: float


def nscd_in_process(scene, results, log, timeout=None):
    """NSCD in this process (``solver.run.run``): its compiled kernels then serve every later run
    of the process (a Dask worker's). Returns (exit status, wall s, CPU s of this thread): 130
    when ``timeout`` stopped it, 2 on bad input (its one-line error in the log)."""
    import numba

    from solver.run import run as run_nscd
    from tribogen.formats import FormatError
    # a Dask worker is one core of the machine (one worker a core): one numba thread, so that
    # the parallel sweep (docs/nlgs.md) never wakes a thread another worker's run is using
    numba.set_num_threads(1)
    start, cpu = time.perf_counter(), time.thread_time()
    with open(log, "w") as fh:
        try:
            code = run_nscd(scene, results, stream=fh, timeout=timeout, progress_interval=60.0)
        except FormatError as exc:
            fh.write(f"error: {exc}\n")
            code = 2
    return code, time.perf_counter() - start, time.thread_time() - cpu


def run(engine, scene, results, log=None, timeout=None, in_process=False):
    """Run ``engine`` on ``scene`` writing ``results``; returns its :class:`Timing`.

    The engine's stdout and stderr go to ``log`` (a path) when given, else to this stderr, less
    the :data:`NOISE` lines (their count is appended). ``in_process``: NSCD runs in this process
    (:func:`nscd_in_process`; YADE is always a subprocess). Raises :class:`EngineError` if it
    fails, times out or leaves no completed results file.
    """
    check_runnable(engine)
    if in_process and engine == "nscd":
        code, wall, cpu = nscd_in_process(os.path.abspath(scene), os.path.abspath(results),
                                          log or os.devnull, timeout)
        if code == 130:
            raise EngineError(f"{engine}: {scene}: no result within {timeout:g} s")
        if code != 0:
            raise EngineError(f"{engine}: {scene}: exit status {code}" + (f" (log: {log})" if log else ""))
        load_results(results)
        return Timing(wall, cpu)
    argv, env = command(engine, os.path.abspath(scene), os.path.abspath(results))
    print(f"run {engine}: {' '.join(argv)}", file=sys.stderr, flush=True)
    start = time.perf_counter()
    sink = open(log, "w") if log else sys.stderr
    proc = subprocess.Popen(argv, env=env, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, errors="replace")
    timer = threading.Timer(timeout, proc.kill) if timeout else None
    if timer:
        timer.start()
    noise = 0
    try:
        for line in proc.stdout:
            if any(n in line for n in NOISE):
                noise += 1
            else:
                sink.write(line)
                sink.flush()
        # wait4: this child's own resource usage, even while other threads wait for theirs
        _, status, usage = os.wait4(proc.pid, 0)
        proc.returncode = os.waitstatus_to_exitcode(status)
        cpu = usage.ru_utime + usage.ru_stime
    finally:
        if timer:
            timer.cancel()
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if noise:
            sink.write(f"({noise} lines of {NOISE[0]!r} not shown)\n")
        if log:
            sink.close()
    seconds = time.perf_counter() - start
    if timeout and seconds >= timeout and proc.returncode != 0:
        raise EngineError(f"{engine}: {scene}: no result within {timeout:g} s")
    if proc.returncode != 0:
        where = f" (log: {log})" if log else ""
        raise EngineError(f"{engine}: {scene}: exit status {proc.returncode}{where}")
    load_results(results)   # raises FormatError if unreadable or not completed
    return Timing(seconds, cpu)
