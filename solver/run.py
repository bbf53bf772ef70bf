"""``python -m solver run SCENE.toml -o RESULTS.h5 [--resume]``: run a scene with the NSCD engine.

Reads the scene (CONTRACT section 2) and its sample, builds the :class:`solver.model.Model`,
steps :class:`solver.step.Engine` to ``run.duration`` and writes ``results.h5`` (section 3)
through ``tribogen.formats.ResultsWriter``:

- ``/series`` every ``run.series_interval``: the monitored group's resultant contact force
  (impulses of the interval divided by its length: the mean force over the interval), the
  position and velocity of its centre of mass; ``/engine`` holds, per row, the number of contact
  points (``contacts``) and of those carrying cohesion (``bonded``), the mean NLGS sweeps per step
  (``sweeps_mean``) and the largest final NLGS error in the interval (``nlgs_error_max``);
- ``/snapshots`` at the first step reaching each of ``run.snapshot_times``;
- the file is rewritten (atomically) and a checkpoint ``RESULTS.h5.checkpoint.npz`` saved every
  ``nscd.checkpoint_interval`` wall seconds, on SIGINT / SIGTERM, and at the end, so a killed run
  leaves a readable file with ``completed = false``; ``--resume`` continues from the checkpoint
  exactly as the uninterrupted run would have.

Bad input: one line ``error: <file>: <key>: <reason>`` on stderr, exit status 2, nothing written.
"""
from __future__ import annotations

import argparse
import hashlib
import math
import os
import signal
import sys
import threading
import time
import tomllib

import numpy as np

import solver
from solver.memory import keep_freed_memory
from solver.model import build_model
from solver.state import State, shape_kinematics
from solver.step import NORM_KINDS, Engine
from tribogen import formats
from tribogen.formats import FormatError

CHECKPOINT_SUFFIX = ".checkpoint.npz"
CHECKPOINT_VERSION = 1


class Interrupted(Exception):
    """Raised between two steps after SIGINT / SIGTERM so that the loop saves before leaving."""


def checkpoint_path(results_path):
    return os.fspath(results_path) + CHECKPOINT_SUFFIX


def check_engine_keys(scene, path):
    """Refuse what this engine cannot honour, naming the key."""
    if scene["nscd"]["norm"] not in NORM_KINDS:
        raise FormatError(path, "nscd.norm", f"{scene['nscd']['norm']!r} is not implemented by this "
                          f"engine (use one of {', '.join(map(repr, NORM_KINDS))})")
    if scene["run"]["duration"] < scene["nscd"]["time_step"]:
        raise FormatError(path, "run.duration", "is shorter than one nscd.time_step")


class Recorder:
    """Series rows, snapshots and their bookkeeping (what a checkpoint must carry)."""

    def __init__(self, model, scene, writer, engine):
        self.model, self.writer, self.engine = model, writer, engine
        self.interval = float(scene["run"]["series_interval"])
        self.snapshot_times = sorted(float(t) for t in scene["run"]["snapshot_times"])
        name = scene["run"]["monitor"]
        gid = [g for g, n in model.group_names.items() if n == name]
        self.group_bodies = (model.body_group == gid[0]) if gid else ~model.body_fixed
        self.next_row = self.interval
        self.row_start_time = 0.0
        self.next_snapshot = 0
        self.contacts, self.bonded, self.sweeps, self.errors, self.corrected = [], [], [], [], []
        self._sweeps_sum, self._steps, self._error_max, self._corrected = 0, 0, 0.0, 0

    def centre_of_mass(self, state):
        m = self.model.body_mass[self.group_bodies]
        if m.sum() == 0:
            return np.zeros(3), np.zeros(3)
        return (m @ state.position[self.group_bodies] / m.sum(),
                m @ state.velocity[self.group_bodies, :3] / m.sum())

    def after_step(self, state, info):
        self._sweeps_sum += info.sweeps
        self._steps += 1
        self._error_max = max(self._error_max, info.error)
        self._corrected += info.corrected
        half = 0.5 * self.engine.h
        if state.time >= self.next_row - half:
            span = state.time - self.row_start_time
            position, velocity = self.centre_of_mass(state)
            self.writer.add_row(state.time, self.engine.monitor_impulse / span, position, velocity)
            self.contacts.append(info.contacts)
            self.bonded.append(info.bonded)
            self.sweeps.append(self._sweeps_sum / max(1, self._steps))
            self.errors.append(self._error_max)
            self.corrected.append(self._corrected)
            self.engine.monitor_impulse[:] = 0.0
            self._sweeps_sum, self._steps, self._error_max, self._corrected = 0, 0, 0.0, 0
            self.row_start_time = state.time
            self.next_row += self.interval
        self.snapshot_if_due(state)

    def snapshot_if_due(self, state):
        half = 0.5 * self.engine.h
        while (self.next_snapshot < len(self.snapshot_times)
               and state.time >= self.snapshot_times[self.next_snapshot] - half):
            self.writer.add_snapshot(state.time, *shape_kinematics(self.model, state))
            self.next_snapshot += 1

    def flush(self, completed):
        self.writer.extra = {"contacts": np.asarray(self.contacts, dtype=np.int64),
                             "bonded": np.asarray(self.bonded, dtype=np.int64),
                             "sweeps_mean": np.asarray(self.sweeps, dtype=np.float64),
                             "nlgs_error_max": np.asarray(self.errors, dtype=np.float64),
                             "corrected_points": np.asarray(self.corrected, dtype=np.int64)}
        self.writer.flush(completed=completed)

    # checkpoint support: everything as flat arrays
    def arrays(self):
        w = self.writer
        snaps = w.snapshots
        out = {"row_time": np.asarray(w.rows["time"], dtype=np.float64)}
        for key in ("force", "position", "velocity"):
            out["row_" + key] = np.asarray(w.rows[key], dtype=np.float64).reshape(-1, 3)
        out["snapshot_time"] = np.array([t for t, _ in snaps], dtype=np.float64)
        for key, width in (("position", 3), ("velocity", 3), ("angular_velocity", 3), ("orientation", 4)):
            out["snapshot_" + key] = (np.array([a[key] for _, a in snaps]) if snaps
                                      else np.zeros((0, w.n_body, width)))
        out["contacts"] = np.asarray(self.contacts, dtype=np.int64)
        out["bonded"] = np.asarray(self.bonded, dtype=np.int64)
        out["sweeps"] = np.asarray(self.sweeps, dtype=np.float64)
        out["errors"] = np.asarray(self.errors, dtype=np.float64)
        out["corrected"] = np.asarray(self.corrected, dtype=np.int64)
        out["bookkeeping"] = np.array([self.next_row, self.row_start_time, self.next_snapshot,
                                       self._sweeps_sum, self._steps, self._error_max,
                                       self._corrected])
        return out

    def restore(self, a):
        w = self.writer
        w.rows["time"] = a["row_time"].tolist()
        for key in ("force", "position", "velocity"):
            w.rows[key] = list(a["row_" + key])
        w.snapshots = [(float(t), {key: a["snapshot_" + key][k] for key in
                                   ("position", "velocity", "angular_velocity", "orientation")})
                       for k, t in enumerate(a["snapshot_time"])]
        self.contacts, self.bonded = a["contacts"].tolist(), a["bonded"].tolist()
        self.sweeps, self.errors = a["sweeps"].tolist(), a["errors"].tolist()
        self.corrected = a["corrected"].tolist()
        b = a["bookkeeping"]
        self.next_row, self.row_start_time = float(b[0]), float(b[1])
        self.next_snapshot, self._sweeps_sum, self._steps = int(b[2]), int(b[3]), int(b[4])
        self._error_max, self._corrected = float(b[5]), int(b[6])


def sample_digest(path):
    """SHA-256 of a sample file: a checkpoint is resumed on the same sample wherever it lies."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def save_checkpoint(path, state, engine, recorder, scene_toml, wall_seconds, unconverged, sample_sha256=""):
    arrays = {"version": np.array(CHECKPOINT_VERSION), "scene_toml": np.array(scene_toml),
              "sample_sha256": np.array(sample_sha256),
              "position": state.position, "quaternion": state.quaternion,
              "velocity": state.velocity, "time": np.array(state.time), "step": np.array(state.step),
              "wall_seconds": np.array(wall_seconds), "unconverged": np.array(unconverged)}
    arrays.update({"engine_" + k: v for k, v in engine.checkpoint_arrays().items()})
    arrays.update({"recorder_" + k: v for k, v in recorder.arrays().items()})
    tmp = formats.atomic_path(path)
    try:
        with open(tmp, "wb") as fh:
            np.savez(fh, **arrays)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def _scene_and_sample(scene_toml):
    """(the scene without its sample's path, the sample file's name)."""
    scene = tomllib.loads(scene_toml)
    path = scene.get("sample", {}).pop("path", "")
    return scene, os.path.basename(path)


def load_checkpoint(path, scene_toml, sample_sha256=""):
    """The checkpoint's arrays, if it was made with this scene and sample: the scenes equal but
    for the sample's path (a run's folder may move, to another machine too), the sample the same
    by content (by its file name for a checkpoint written before its digest was kept)."""
    if not os.path.exists(path):
        raise FormatError(path, "", "no checkpoint to resume from (run without --resume first)")
    try:
        data = dict(np.load(path, allow_pickle=False))
    except (OSError, ValueError) as exc:
        raise FormatError(path, "", f"not a readable checkpoint ({exc.__class__.__name__})") from None
    if int(data.get("version", -1)) != CHECKPOINT_VERSION:
        raise FormatError(path, "version", f"checkpoint version is not {CHECKPOINT_VERSION}")
    (saved, saved_name), (wanted, name) = _scene_and_sample(str(data["scene_toml"])), _scene_and_sample(scene_toml)
    if _with_new_defaults(saved, wanted) != wanted:
        raise FormatError(path, "scene_toml", "the checkpoint was made with another scene")
    digest = str(data.get("sample_sha256", ""))
    if (digest and sample_sha256 and digest != sample_sha256) or (not digest and saved_name != name):
        raise FormatError(path, "sample_sha256", "the checkpoint was made with another sample")
    return data


def _with_new_defaults(saved, wanted):
    """``saved`` with the keys added to the scene format since it was written, where ``wanted``
    has them at their defaults (a checkpoint written before ``yade.cohesion_bond`` existed ran
    as its default): such a key does not make it another scene."""
    from tribogen.formats import SCENE_SPEC
    out = {section: dict(table) if isinstance(table, dict) else table
           for section, table in saved.items()}
    for section, spec in SCENE_SPEC.items():
        table, mine = out.get(section), wanted.get(section)
        if not isinstance(table, dict) or not isinstance(mine, dict):
            continue
        for key, value in mine.items():
            if key not in table and key in spec and spec[key].default == value:
                table[key] = value
    return out


def _format_eta(seconds):
    if not math.isfinite(seconds):
        return "?"
    seconds = int(seconds)
    return f"{seconds // 3600}h{seconds % 3600 // 60:02d}m{seconds % 60:02d}s"


def run(scene_path, results_path, resume=False, progress_interval=5.0, stream=sys.stderr, timeout=None):
    """Run ``scene_path`` to completion; returns the exit status (0 done, 130 interrupted).

    ``timeout`` (wall s): stop between two steps once it is spent, as on SIGTERM (checkpoint
    kept, status 130). Signals are caught in the main thread only (a Dask worker runs it in
    another, where ``timeout`` is the way to stop it)."""
    # before the model's arrays: the whole run then reuses freed memory (solver.memory)
    keep_freed_memory()
    scene, sample = formats.load_scene(scene_path)
    check_engine_keys(scene, scene_path)
    model = build_model(scene, sample, scene_path)
    scene_toml = formats.dump_toml(scene)
    ckpt = checkpoint_path(results_path)
    digest = sample_digest(scene["sample"]["path"])
    saved = load_checkpoint(ckpt, scene_toml, digest) if resume else None

    name = scene["run"]["monitor"]
    monitor = np.zeros(model.n_body, dtype=np.bool_)
    if name:
        gid = [g for g, n in model.group_names.items() if n == name][0]
        monitor = model.body_group == gid
    engine = Engine(model, scene, monitor=monitor)
    state = State.initial(model)
    writer = formats.ResultsWriter(results_path, engine="nscd", engine_version=solver.__version__,
                                   scene_toml=scene_toml, n_body=model.n_shape,
                                   attrs={"time_step": engine.h, "alert_distance": engine.alert,
                                          "verlet_margin": engine.verlet.margin})
    recorder = Recorder(model, scene, writer, engine)
    wall_before, unconverged = 0.0, 0
    if saved is not None:
        state = State(saved["position"].copy(), saved["quaternion"].copy(), saved["velocity"].copy(),
                      float(saved["time"]), int(saved["step"]))
        engine.restore({k[7:]: v for k, v in saved.items() if k.startswith("engine_")}, state)
        recorder.restore({k[9:]: v for k, v in saved.items() if k.startswith("recorder_")})
        wall_before, unconverged = float(saved["wall_seconds"]), int(saved["unconverged"])
    else:
        recorder.snapshot_if_due(state)

    h = engine.h
    total_steps = int(math.ceil(scene["run"]["duration"] / h - 1e-9))
    checkpoint_every = float(scene["nscd"]["checkpoint_interval"])
    tolerance = engine.tolerance

    # the handler only records the signal: the loop stops between two steps, so the checkpoint
    # never holds a half-done step
    stop = []

    def handler(signum, frame):
        stop.append(signal.Signals(signum).name)

    in_main = threading.current_thread() is threading.main_thread()
    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)} if in_main else {}
    start = time.perf_counter()
    last_save = last_report = start
    steps_at_report, sweeps_since = state.step, 0

    def save(completed):
        writer.steps = state.step
        writer.wall_seconds = wall_before + time.perf_counter() - start
        writer.attrs["unconverged_steps"] = unconverged
        writer.attrs["position_corrections"] = engine.corrections
        writer.attrs["position_corrections_unconverged"] = engine.correction_unconverged
        writer.attrs["position_corrections_rejected"] = engine.correction_rejected
        if not completed:
            save_checkpoint(ckpt, state, engine, recorder, scene_toml, writer.wall_seconds, unconverged,
                            digest)
        recorder.flush(completed)

    status = 0
    try:
        save(False)
        while state.step < total_steps:
            info = engine.step(state)
            state.time = state.step * h       # no drift from summing h
            if info.sweeps >= engine.max_sweeps and info.error > tolerance:
                unconverged += 1
            sweeps_since += info.sweeps
            recorder.after_step(state, info)
            now = time.perf_counter()
            if timeout is not None and now - start >= timeout:
                stop.append(f"its time limit of {timeout:g} s")
            if stop:
                raise Interrupted(stop[0])
            if now - last_report >= progress_interval and stream is not None:
                rate = (state.step - steps_at_report) / (now - last_report)
                eta = (total_steps - state.step) / rate if rate > 0 else math.inf
                print(f"t = {state.time:.4e} s / {scene['run']['duration']:.4e} "
                      f"({100.0 * state.step / total_steps:.1f}%)  {rate:.0f} steps/s  "
                      f"{info.contacts} contacts  "
                      f"{sweeps_since / max(1, state.step - steps_at_report):.1f} sweeps/step  "
                      f"ETA {_format_eta(eta)}", file=stream, flush=True)
                last_report, steps_at_report, sweeps_since = now, state.step, 0
            if now - last_save >= checkpoint_every:
                save(False)
                last_save = now
        recorder.snapshot_if_due(state)
        save(True)
        if os.path.exists(ckpt):
            os.remove(ckpt)
    except Interrupted as exc:
        save(False)
        print(f"interrupted by {exc} at t = {state.time:.4e} s; resume with --resume",
              file=stream if stream is not None else sys.stderr)
        status = 130
    finally:
        for s, h_old in previous.items():
            signal.signal(s, h_old)
    if stream is not None and status == 0:
        print(f"done: {state.step} steps, {writer.wall_seconds:.1f} s wall, "
              f"{unconverged} steps not converged", file=stream)
    return status


def main(argv=None):
    parser = argparse.ArgumentParser(
        prog="python -m solver run",
        description="Run a scene (CONTRACT section 2) with the NSCD engine; write results.h5.")
    parser.add_argument("scene", help="scene TOML file")
    parser.add_argument("-o", "--output", required=True, help="results HDF5 file to write")
    parser.add_argument("--resume", action="store_true",
                        help="continue from OUTPUT.checkpoint.npz written by an earlier run")
    parser.add_argument("--progress-interval", type=float, default=5.0,
                        help="wall seconds between progress lines on stderr (default 5)")
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    try:
        return run(args.scene, args.output, resume=args.resume,
                   progress_interval=args.progress_interval)
    except FormatError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
