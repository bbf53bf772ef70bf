"""The three files every part of the toolkit shares (``../shared/CONTRACT.md``).

- sample file (HDF5, ``tribogen.sample`` v1): :func:`write_sample`, :func:`read_sample`;
- generation config and scene (TOML): :func:`load_toml`, :func:`load_scene`, :func:`dump_toml`;
- results file (HDF5, ``tribo.results`` v1): :class:`ResultsWriter`, :func:`read_results`.

This module imports only the standard library, numpy and h5py: YADE's Python (Debian's
``/usr/bin/python3.11`` with numpy 1.24) imports it too, and ``tests/test_formats.py`` proves it.

Every reader validates what it reads and raises :class:`FormatError` with a one-line message
``"<file>: <key>: <reason>"``. Every writer writes to a temporary name in the same folder and
renames (:func:`atomic_write`), so that no half-written file is ever left under the final name.
"""
from __future__ import annotations

import contextlib
import copy
import json
import math
import os
import secrets
import tomllib
from dataclasses import dataclass, field

import h5py
import numpy as np

SAMPLE_FORMAT = "tribogen.sample"
SAMPLE_VERSION = 1
RESULTS_FORMAT = "tribo.results"
RESULTS_VERSION = 1
SCENE_FORMAT = "tribo.scene"
SCENE_VERSION = 1

DOFS = ("x", "y", "z", "rx", "ry", "rz")
MOTIONS = ("fixed", "free", "rigid")


class FormatError(ValueError):
    """Bad input: the message is one line naming the file and the key."""

    def __init__(self, path, key, reason):
        self.path, self.key, self.reason = str(path), key, reason
        where = f"{self.path}: {key}" if key else self.path
        super().__init__(f"{where}: {reason}")


# --------------------------------------------------------------------------- atomic writing

def atomic_path(path):
    """A new, empty temporary file beside ``path`` (same folder, so that rename is atomic):
    ``.<name>.<random>.tmp``, created exclusively with the permissions a plain ``open(path, "w")``
    gives (0666 less the umask; ``tempfile.mkstemp``'s 0600 would hide a kept file from others)."""
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    stem = os.path.join(folder, "." + os.path.basename(path) + ".")
    while True:
        tmp = stem + secrets.token_hex(4) + ".tmp"
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        except FileExistsError:
            continue
        os.close(fd)
        return tmp


@contextlib.contextmanager
def atomic_write(path):
    """``with atomic_write(path) as tmp:`` write the file ``tmp``, a temporary name beside ``path``
    (:func:`atomic_path`); it is renamed to ``path`` when the block ends, removed if it raises.

    The one way this project writes a file by temporary name and rename: a reader never sees a
    half-written file under the final name, and an error leaves the older file, if any, in place.
    """
    path = os.fspath(path)
    tmp = atomic_path(path)
    try:
        yield tmp
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise
    os.replace(tmp, path)


def _attr_str(value):
    if isinstance(value, bytes):
        return value.decode()
    if isinstance(value, np.ndarray) and value.shape == ():
        return _attr_str(value[()])
    return str(value)


def _check_format(path, f, name, version):
    fmt = f.attrs.get("format")
    if fmt is None:
        raise FormatError(path, "/format", f"missing: not a {name} file")
    if _attr_str(fmt) != name:
        raise FormatError(path, "/format", f"is {_attr_str(fmt)!r}, expected {name!r}")
    ver = f.attrs.get("format_version")
    if ver is None:
        raise FormatError(path, "/format_version", "missing")
    if int(ver) != version:
        raise FormatError(path, "/format_version",
                          f"version {int(ver)} is not known to this reader (knows {version})")


def _open_h5(path):
    path = os.fspath(path)
    if not os.path.exists(path):
        raise FormatError(path, "", "no such file")
    try:
        return h5py.File(path, "r")
    except OSError as exc:
        raise FormatError(path, "", f"not a readable HDF5 file ({exc.__class__.__name__})") from None


# --------------------------------------------------------------------------- TOML

def load_toml(path):
    """Parse a TOML file; a syntax error becomes a one-line :class:`FormatError`."""
    path = os.fspath(path)
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise FormatError(path, "", "no such file") from None
    except tomllib.TOMLDecodeError as exc:
        raise FormatError(path, "", f"TOML syntax: {exc}") from None


def _toml_value(v):
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        v = float(v)
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def dump_toml(data):
    """Serialise nested dicts of scalars and lists to TOML text (the inverse of ``tomllib``)."""
    lines = []

    def table(d, prefix):
        scalars = [(k, v) for k, v in d.items() if not isinstance(v, dict)]
        tables = [(k, v) for k, v in d.items() if isinstance(v, dict)]
        if prefix and (scalars or not tables):
            lines.append(f"[{prefix}]")
        for k, v in scalars:
            lines.append(f"{_toml_key(k)} = {_toml_value(v)}")
        if scalars:
            lines.append("")
        for k, v in tables:
            table(v, f"{prefix}.{_toml_key(k)}" if prefix else _toml_key(k))

    table(data, "")
    return "\n".join(lines).rstrip() + "\n"


def _toml_key(k):
    return k if k.replace("_", "").replace("-", "").isalnum() else json.dumps(k)


# --------------------------------------------------------------------------- sample file

@dataclass
class Sample:
    """A sample as read from ``sample.h5``; arrays as in CONTRACT section 1 (SI units)."""

    path: str
    vertices: np.ndarray          # (n_vertex, 3) float64, m
    vertex_offset: np.ndarray     # (n_body + 1,) int64
    group: np.ndarray             # (n_body,) int32
    volume: np.ndarray            # (n_body,) float64, m^3
    centroid: np.ndarray          # (n_body, 3) float64, m
    groups: dict                  # name -> id
    lx: float
    ly: float
    periodic_x: bool
    periodic_y: bool
    surfaces: dict = field(default_factory=dict)   # name -> (nx, ny) float64
    attrs: dict = field(default_factory=dict)      # root attrs (seed, generator_version, ...)

    @property
    def n_body(self):
        return len(self.vertex_offset) - 1

    def body_vertices(self, i):
        """(k, 3) vertices of body ``i``."""
        return self.vertices[self.vertex_offset[i]:self.vertex_offset[i + 1]]

    def group_name(self, gid):
        for name, g in self.groups.items():
            if g == gid:
                return name
        raise KeyError(gid)


def write_sample(path, *, vertices, vertex_offset, group, volume, centroid, groups, lx, ly,
                 periodic_x, periodic_y, surfaces=None, seed=0, generator_version="",
                 config_toml="", attrs=None):
    """Write a sample file atomically. ``attrs`` adds root attributes (e.g. cleaning counts)."""
    vertices = np.ascontiguousarray(vertices, dtype=np.float64)
    vertex_offset = np.ascontiguousarray(vertex_offset, dtype=np.int64)
    n_body = len(vertex_offset) - 1
    _validate_sample_arrays(path, vertices, vertex_offset, np.asarray(group), np.asarray(volume),
                            np.asarray(centroid), groups, n_body)
    with atomic_write(path) as tmp:
        with h5py.File(tmp, "w") as f:
            f.attrs["format"] = SAMPLE_FORMAT
            f.attrs["format_version"] = SAMPLE_VERSION
            f.attrs["seed"] = int(seed)
            f.attrs["generator_version"] = str(generator_version)
            f.attrs["config_toml"] = str(config_toml)
            for k, v in (attrs or {}).items():
                f.attrs[k] = v
            d = f.create_group("domain")
            d.attrs["lx"] = float(lx)
            d.attrs["ly"] = float(ly)
            d.attrs["periodic_x"] = bool(periodic_x)
            d.attrs["periodic_y"] = bool(periodic_y)
            b = f.create_group("bodies")
            b["vertices"] = vertices
            b["vertex_offset"] = vertex_offset
            b["group"] = np.asarray(group, dtype=np.int32)
            b["volume"] = np.asarray(volume, dtype=np.float64)
            b["centroid"] = np.asarray(centroid, dtype=np.float64).reshape(n_body, 3)
            g = f.create_group("groups")
            for name, gid in groups.items():
                g.attrs[name] = int(gid)
            s = f.create_group("surfaces")
            for name, item in (surfaces or {}).items():
                # item: (heights, lx, ly) or an array with the domain's lx, ly
                if isinstance(item, tuple):
                    h, slx, sly = item
                else:
                    h, slx, sly = item, lx, ly
                ds = s.create_dataset(name, data=np.asarray(h, dtype=np.float64))
                ds.attrs["lx"] = float(slx)
                ds.attrs["ly"] = float(sly)


def _validate_sample_arrays(path, vertices, vertex_offset, group, volume, centroid, groups, n_body):
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise FormatError(path, "/bodies/vertices", f"shape {vertices.shape}, expected (n_vertex, 3)")
    if vertex_offset.ndim != 1 or n_body < 0:
        raise FormatError(path, "/bodies/vertex_offset", "must be a 1-D array of n_body + 1 offsets")
    if n_body >= 0 and len(vertex_offset) and (vertex_offset[0] != 0 or vertex_offset[-1] != len(vertices)):
        raise FormatError(path, "/bodies/vertex_offset",
                          f"must run from 0 to n_vertex = {len(vertices)}")
    counts = np.diff(vertex_offset)
    if np.any(counts < 4):
        bad = int(np.argmax(counts < 4))
        raise FormatError(path, "/bodies/vertex_offset",
                          f"body {bad} has {int(counts[bad])} vertices (a polyhedron needs at least 4)")
    for key, arr, shape in (("/bodies/group", group, (n_body,)), ("/bodies/volume", volume, (n_body,)),
                            ("/bodies/centroid", centroid, (n_body, 3))):
        if arr.shape != shape:
            raise FormatError(path, key, f"shape {arr.shape}, expected {shape}")
    for key, arr in (("/bodies/vertices", vertices), ("/bodies/volume", volume),
                     ("/bodies/centroid", centroid)):
        if not np.all(np.isfinite(arr)):
            raise FormatError(path, key, "contains NaN or inf")
    if n_body and np.any(volume <= 0):
        raise FormatError(path, "/bodies/volume", f"body {int(np.argmax(volume <= 0))} has volume <= 0")
    known = set(int(v) for v in groups.values())
    unknown = set(np.unique(group).tolist()) - known
    if unknown:
        raise FormatError(path, "/bodies/group", f"ids {sorted(unknown)} are not named in /groups")


def read_sample(path):
    """Read and validate a sample file; returns a :class:`Sample`."""
    path = os.fspath(path)
    with _open_h5(path) as f:
        _check_format(path, f, SAMPLE_FORMAT, SAMPLE_VERSION)
        for key in ("domain", "bodies", "groups"):
            if key not in f:
                raise FormatError(path, "/" + key, "missing")
        for key in ("vertices", "vertex_offset", "group", "volume", "centroid"):
            if key not in f["bodies"]:
                raise FormatError(path, "/bodies/" + key, "missing")
        d = f["domain"].attrs
        for key in ("lx", "ly", "periodic_x", "periodic_y"):
            if key not in d:
                raise FormatError(path, "/domain/" + key, "missing")
        b = f["bodies"]
        sample = Sample(
            path=path,
            vertices=b["vertices"][()].astype(np.float64),
            vertex_offset=b["vertex_offset"][()].astype(np.int64),
            group=b["group"][()].astype(np.int32),
            volume=b["volume"][()].astype(np.float64),
            centroid=b["centroid"][()].astype(np.float64),
            groups={k: int(v) for k, v in f["groups"].attrs.items()},
            lx=float(d["lx"]), ly=float(d["ly"]),
            periodic_x=bool(d["periodic_x"]), periodic_y=bool(d["periodic_y"]),
            surfaces={k: v[()] for k, v in f["surfaces"].items()} if "surfaces" in f else {},
            attrs={k: (_attr_str(v) if isinstance(v, (bytes, str)) else v) for k, v in f.attrs.items()},
        )
    if not (0 < sample.lx < math.inf and 0 < sample.ly < math.inf):
        raise FormatError(path, "/domain/lx", "lx and ly must be finite and > 0")
    _validate_sample_arrays(path, sample.vertices, sample.vertex_offset, sample.group, sample.volume,
                            sample.centroid, sample.groups, sample.n_body)
    return sample


# --------------------------------------------------------------------------- scene file

def _num(v):
    """A finite number (TOML's nan and inf are refused wherever a scene takes a number)."""
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _is_table(v):
    return (isinstance(v, list) and len(v) >= 1
            and all(isinstance(r, list) and len(r) == 2 and all(_num(x) for x in r) for r in v))


class _Spec:
    """One scene key: a default (``REQUIRED`` for none) and a check returning an error or None."""

    def __init__(self, default, check, doc=""):
        self.default, self.check, self.doc = default, check, doc


REQUIRED = object()


def _vec3(v):
    return None if isinstance(v, list) and len(v) == 3 and all(_num(x) for x in v) else "must be [x, y, z] numbers"


def _pos(v):
    return None if _num(v) and v > 0 else "must be a number > 0"


def _nonneg(v):
    return None if _num(v) and v >= 0 else "must be a number >= 0"


def _unit(v):
    return None if _num(v) and 0 <= v <= 1 else "must be a number in [0, 1]"


def _int_pos(v):
    return None if isinstance(v, int) and not isinstance(v, bool) and v > 0 else "must be an integer > 0"


def _boolean(v):
    return None if isinstance(v, bool) else "must be true or false"


def _string(v):
    return None if isinstance(v, str) and v else "must be a non-empty string"


def _choice(*options):
    def check(v):
        return None if v in options else f"must be one of {', '.join(map(repr, options))}"
    return check


def _times(v):
    if isinstance(v, list) and all(_num(x) and x >= 0 for x in v):
        return None
    return "must be a list of times >= 0"


def _any(v):
    return None


SCENE_SPEC = {
    "format": _Spec(SCENE_FORMAT, _choice(SCENE_FORMAT)),
    "format_version": _Spec(SCENE_VERSION, _choice(SCENE_VERSION)),
    "sample": {"path": _Spec(REQUIRED, _string, "sample file, relative to the scene file")},
    "physics": {
        "gravity": _Spec([0.0, 0.0, 0.0], _vec3, "m/s^2"),
        "density": _Spec(7800.0, _pos, "kg/m^3"),
        "friction": _Spec(0.3, _nonneg, "Coulomb coefficient"),
        "cohesion": _Spec(0.0, _nonneg, "N per contact point"),
        "restitution": _Spec(0.0, _unit, "normal restitution"),
    },
    "run": {
        "duration": _Spec(REQUIRED, _pos, "s"),
        "series_interval": _Spec(1e-7, _pos, "s"),
        "snapshot_times": _Spec([], _times, "s"),
        "monitor": _Spec("", lambda v: None if isinstance(v, str) else "must be a group name"),
    },
    # Engine blocks: each engine owns its own block; keys are added here as the engine grows.
    "nscd": {
        "time_step": _Spec(1e-9, _pos, "s"),
        "theta": _Spec(0.5, lambda v: None if _num(v) and 0.5 <= v <= 1 else "must be in [0.5, 1]"),
        "tolerance": _Spec(1e-4, _pos, "NLGS convergence"),
        "max_iterations": _Spec(1000, _int_pos, "NLGS sweeps per step"),
        "norm": _Spec("quad", _choice("quad", "maxm", "natural"), "NLGS convergence measure"),
        "relaxation": _Spec(1.0, lambda v: None if _num(v) and 0 < v <= 2 else "must be in (0, 2]"),
        "natural_check": _Spec(True, _boolean, "a 'quad' or 'maxm' stop must also meet the tolerance in "
                               "the natural-map error (else the sweeps go on with it): a small change "
                               "alone stops early on ill-conditioned problems (mass ratios)"),
        "ordering": _Spec("forward", _choice("forward", "symmetric", "shuffled", "backward", "permuted"),
                          "NLGS contact order per sweep (permuted: one seeded random order per step, "
                          "rows stored in it)"),
        "acceleration": _Spec("anderson", lambda v: None if isinstance(v, bool) or v in ("nncg", "anderson")
                              else 'must be false, true (= "nncg") or "anderson"',
                              "between NLGS sweeps: Anderson acceleration of the sweep map "
                              "(\"anderson\", the default), nonsmooth conjugate-gradient momentum "
                              "(true or \"nncg\") or none (false: plain sweeps, as LMGC90)"),
        "position_correction": _Spec(True, _boolean, "a point ending a step deeper than it began "
                                     "(by over 5e-4 of the smaller size) has its bodies' positions, "
                                     "not velocities, corrected by a frictionless projection: an impact "
                                     "closing before the theta point keeps no overlap"),
        "extrapolate": _Spec(False, _boolean, "every 200 NLGS sweeps, jump a steady drift of the impulses "
                             "(hyperstatic contacts whose statuses admit no solution) to the next "
                             "status change"),
        "check_every": _Spec(0, lambda v: None if isinstance(v, int) and not isinstance(v, bool) and v >= 0
                             else "must be an integer >= 0", "sweeps between natural-map checks; 0 = adaptive"),
        "alert_distance": _Spec(0.0, _nonneg, "m; 0 = 5% of the smallest grain size"),
        "verlet_margin": _Spec(0.0, _nonneg, "m; 0 = 20% of the smallest grain size"),
        "checkpoint_interval": _Spec(60.0, _pos, "wall-clock s between checkpoints"),
    },
    "yade": {
        "young": _Spec(2.1e11, _pos, "Pa, volumetric penalty stiffness"),
        "stiffness_length": _Spec(0.0, _nonneg, "m, L of kn = young / L; 0 = median grain size"),
        "shrink": _Spec(1e-7, _unit, "bodies scaled by 1 - shrink about their centroid: keeps YADE off "
                        "exactly coincident faces (CGAL crashes, slow checks); 0 = none"),
        "poisson": _Spec(0.3, _unit, "ratio of tangential to normal stiffness, ks/kn"),
        "time_step_safety": _Spec(0.3, _pos, "fraction of the critical step"),
        "time_step": _Spec(0.0, _nonneg, "s; 0 = from stiffness and the smallest grain"),
        "damping": _Spec(0.0, _nonneg, "global (Cundall) damping, dimensionless"),
        "contact_step": _Spec("project", _choice("project", "yade"),
                              "friction, torques and cohesion by the project's step or YADE's law"),
        "threads": _Spec(1, _int_pos, "OpenMP threads"),
        "cohesion_bond": _Spec("prestress", _choice("prestress", "tensile"),
                               "how the project's step regularises cohesion: 'prestress' pulls a bonded "
                               "pair together with its full cohesion while it touches (the elastic force "
                               "balances it by an overlap); 'tensile' adds its cohesion to the friction "
                               "cap while it overlaps and pulls only across an opened gap, a spring of "
                               "the pair's stiffness breaking at its cohesion (no overlap at rest)"),
        "verlet_factor": _Spec(0.1, _nonneg, "collider sweep distance, fraction of the smallest grain size"),
        "length_unit": _Spec(0.0, _nonneg, "m per YADE length unit; 0 = the power of ten nearest the median "
                             "grain size (YADE's polyhedra tolerances are absolute lengths made for size ~1)"),
    },
}

GROUP_SPEC = {
    "motion": _Spec(REQUIRED, _choice(*MOTIONS)),
    "density": _Spec(None, _pos, "kg/m^3, overrides physics.density"),
    "initial_velocity": _Spec(None, _vec3, "m/s, free groups only"),
    "initial_angular_velocity": _Spec(None, _vec3, "rad/s, free groups only"),
    "blocked": _Spec([], lambda v: None if isinstance(v, list) and all(x in DOFS for x in v)
                     else f"must be a list of dofs from {DOFS}", "rigid groups only"),
}
for _dof in DOFS:
    GROUP_SPEC[f"velocity_{_dof}"] = _Spec(None, lambda v: None if _is_table(v) else
                                           "must be a table [[t, value], ...]", "imposed, rigid only")
    GROUP_SPEC[f"force_{_dof}"] = _Spec(None, lambda v: None if _is_table(v) else
                                        "must be a table [[t, value], ...]", "applied, rigid only")


def _resolve(path, spec, data, prefix):
    if not isinstance(data, dict):
        raise FormatError(path, prefix or "/", "must be a table")
    out = {}
    for key in data:
        if key not in spec:
            raise FormatError(path, f"{prefix}{key}", f"unknown key (known: {', '.join(spec)})")
    for key, s in spec.items():
        if isinstance(s, dict):
            out[key] = _resolve(path, s, data.get(key, {}), f"{prefix}{key}.")
            continue
        if key in data:
            err = s.check(data[key])
            if err:
                raise FormatError(path, f"{prefix}{key}", err)
            out[key] = data[key]
        elif s.default is REQUIRED:
            raise FormatError(path, f"{prefix}{key}", "missing")
        elif s.default is not None:
            out[key] = copy.deepcopy(s.default)
    return out


def _check_table_times(path, key, table):
    t = [r[0] for r in table]
    if any(b < a for a, b in zip(t, t[1:])):
        raise FormatError(path, key, "times must be non-decreasing")


def resolve_scene(data, path="<scene>", sample_groups=None):
    """Validate a parsed scene dict, fill defaults, and return the resolved scene.

    ``sample_groups`` (the sample's name -> id) checks that every group has a table.
    """
    raw = dict(data)
    groups_raw = raw.pop("groups", None)
    scene = _resolve(path, SCENE_SPEC, raw, "")
    if not isinstance(groups_raw, dict) or not groups_raw:
        raise FormatError(path, "groups", "missing: every group of the sample needs a [groups.<name>] table")
    groups = {}
    for name, g in groups_raw.items():
        prefix = f"groups.{name}."
        r = _resolve(path, GROUP_SPEC, g, prefix)
        motion = r["motion"]
        dynamic = [k for k in r if k.startswith(("velocity_", "force_"))]
        if motion != "rigid":
            for k in ["blocked"] * bool(g.get("blocked")) + dynamic:
                raise FormatError(path, prefix + k, f"only a rigid group takes it (motion = {motion!r})")
        if motion != "free":
            for k in ("initial_velocity", "initial_angular_velocity"):
                if k in r:
                    raise FormatError(path, prefix + k, f"only a free group takes it (motion = {motion!r})")
        for dof in DOFS:
            if f"velocity_{dof}" in r and f"force_{dof}" in r:
                raise FormatError(path, prefix + f"force_{dof}", f"dof {dof} already has an imposed velocity")
            if dof in r.get("blocked", []) and (f"velocity_{dof}" in r or f"force_{dof}" in r):
                raise FormatError(path, prefix + f"velocity_{dof}", f"dof {dof} is blocked")
        for k in dynamic:
            _check_table_times(path, prefix + k, r[k])
        groups[name] = r
    scene["groups"] = groups
    if scene["run"]["monitor"] and scene["run"]["monitor"] not in groups:
        raise FormatError(path, "run.monitor", f"{scene['run']['monitor']!r} is not a group of the scene")
    if sample_groups is not None:
        for name in sample_groups:
            if name not in groups:
                raise FormatError(path, f"groups.{name}", "missing: the sample has this group")
        for name in groups:
            if name not in sample_groups:
                raise FormatError(path, f"groups.{name}",
                                  f"the sample has no such group (has {', '.join(sample_groups)})")
    return scene


def load_scene(path, check_sample=True):
    """Read, validate and resolve a scene file.

    Returns ``(scene, sample)``: the resolved scene dict (``sample.path`` made absolute) and the
    :class:`Sample` it names (``None`` when ``check_sample`` is false).
    """
    path = os.fspath(path)
    data = load_toml(path)
    scene = resolve_scene(data, path)
    sp = scene["sample"]["path"]
    if not os.path.isabs(sp):
        sp = os.path.normpath(os.path.join(os.path.dirname(os.path.abspath(path)), sp))
    scene["sample"]["path"] = sp
    sample = None
    if check_sample:
        if not os.path.exists(sp):
            raise FormatError(path, "sample.path", f"no such file: {sp}")
        sample = read_sample(sp)
        resolve_scene(data, path, sample_groups=sample.groups)
    return scene, sample


def table_value(table, t):
    """Piecewise-linear value of a (t, value) table at time ``t``, held constant outside it."""
    if t <= table[0][0]:
        return float(table[0][1])
    for (t0, v0), (t1, v1) in zip(table, table[1:]):
        if t <= t1:
            return float(v1) if t1 == t0 else float(v0 + (v1 - v0) * (t - t0) / (t1 - t0))
    return float(table[-1][1])


# --------------------------------------------------------------------------- results file

SERIES_KEYS = ("time", "force", "friction", "position", "velocity")
SNAPSHOT_KEYS = ("position", "velocity", "angular_velocity", "orientation")


def friction_ratio(force):
    """``hypot(Fx, Fy) / |Fz|`` per row of an (n, 3) force; NaN where Fz = 0."""
    force = np.atleast_2d(np.asarray(force, dtype=np.float64))
    fz = np.abs(force[:, 2])
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.hypot(force[:, 0], force[:, 1]) / fz
    r[fz == 0] = np.nan
    return r


class ResultsWriter:
    """Collects a run's series and snapshots and writes ``results.h5`` atomically.

    Every :meth:`flush` rewrites the whole file under a temporary name and renames it, so a run
    killed at any moment leaves the last flushed, readable file with ``completed = false``.
    Extra engine data go in ``extra`` (name -> array), written under ``/engine``.
    """

    def __init__(self, path, *, engine, engine_version, scene_toml, n_body, attrs=None):
        self.path = os.fspath(path)
        self.engine, self.engine_version = engine, str(engine_version)
        self.scene_toml, self.n_body = scene_toml, int(n_body)
        self.attrs = dict(attrs or {})
        self.rows = {k: [] for k in ("time", "force", "position", "velocity")}
        self.snapshots = []     # (time, dict of arrays)
        self.extra = {}
        self.steps = 0
        self.wall_seconds = 0.0
        self.completed = False

    def add_row(self, time, force, position, velocity):
        self.rows["time"].append(float(time))
        for key, v in (("force", force), ("position", position), ("velocity", velocity)):
            self.rows[key].append(np.asarray(v, dtype=np.float64).reshape(3))

    def add_snapshot(self, time, position, velocity, angular_velocity, orientation):
        arrays = {}
        for key, v, width in (("position", position, 3), ("velocity", velocity, 3),
                              ("angular_velocity", angular_velocity, 3), ("orientation", orientation, 4)):
            a = np.asarray(v, dtype=np.float64)
            if a.shape != (self.n_body, width):
                raise ValueError(f"snapshot {key}: shape {a.shape}, expected ({self.n_body}, {width})")
            arrays[key] = a.copy()
        self.snapshots.append((float(time), arrays))

    def flush(self, completed=None):
        if completed is not None:
            self.completed = bool(completed)
        n = len(self.rows["time"])
        with atomic_write(self.path) as tmp:
            with h5py.File(tmp, "w") as f:
                f.attrs["format"] = RESULTS_FORMAT
                f.attrs["format_version"] = RESULTS_VERSION
                f.attrs["engine"] = self.engine
                f.attrs["engine_version"] = self.engine_version
                f.attrs["scene_toml"] = self.scene_toml
                f.attrs["completed"] = self.completed
                f.attrs["steps"] = int(self.steps)
                f.attrs["wall_seconds"] = float(self.wall_seconds)
                for k, v in self.attrs.items():
                    f.attrs[k] = v
                s = f.create_group("series")
                s["time"] = np.asarray(self.rows["time"], dtype=np.float64)
                for key in ("force", "position", "velocity"):
                    s[key] = np.asarray(self.rows[key], dtype=np.float64).reshape(n, 3)
                s["friction"] = friction_ratio(s["force"][()]) if n else np.zeros(0)
                g = f.create_group("snapshots")
                for k, (t, arrays) in enumerate(self.snapshots):
                    sg = g.create_group(str(k))
                    sg.attrs["time"] = t
                    for key, a in arrays.items():
                        sg[key] = a
                if self.extra:
                    e = f.create_group("engine")
                    for key, a in self.extra.items():
                        e[key] = np.asarray(a)

    def close(self, completed=True):
        self.flush(completed=completed)


@dataclass
class Results:
    """A results file as read: attrs, series arrays and snapshots (CONTRACT section 3)."""

    path: str
    attrs: dict
    series: dict                  # key -> array
    snapshots: list               # [(time, {key: array})], in time order
    engine_data: dict = field(default_factory=dict)

    @property
    def scene(self):
        return tomllib.loads(self.attrs["scene_toml"])


def read_results(path):
    """Read and validate a results file; returns :class:`Results`."""
    path = os.fspath(path)
    with _open_h5(path) as f:
        _check_format(path, f, RESULTS_FORMAT, RESULTS_VERSION)
        attrs = {k: (_attr_str(v) if isinstance(v, (bytes, str)) else v) for k, v in f.attrs.items()}
        for key in ("engine", "engine_version", "scene_toml", "completed", "steps", "wall_seconds"):
            if key not in attrs:
                raise FormatError(path, "/" + key, "missing")
        attrs["completed"] = bool(attrs["completed"])
        if "series" not in f:
            raise FormatError(path, "/series", "missing")
        series = {}
        for key in SERIES_KEYS:
            if key not in f["series"]:
                raise FormatError(path, "/series/" + key, "missing")
            series[key] = f["series"][key][()]
        n = len(series["time"])
        for key in SERIES_KEYS:
            want = (n,) if key in ("time", "friction") else (n, 3)
            if series[key].shape != want:
                raise FormatError(path, "/series/" + key, f"shape {series[key].shape}, expected {want}")
        snaps = []
        if "snapshots" in f:
            for name, sg in f["snapshots"].items():
                if "time" not in sg.attrs:
                    raise FormatError(path, f"/snapshots/{name}/time", "missing")
                arrays = {}
                for key in SNAPSHOT_KEYS:
                    if key not in sg:
                        raise FormatError(path, f"/snapshots/{name}/{key}", "missing")
                    arrays[key] = sg[key][()]
                nb = arrays["position"].shape[0]
                for key in SNAPSHOT_KEYS:
                    want = (nb, 4 if key == "orientation" else 3)
                    if arrays[key].shape != want:
                        raise FormatError(path, f"/snapshots/{name}/{key}",
                                          f"shape {arrays[key].shape}, expected {want}")
                snaps.append((float(sg.attrs["time"]), arrays))
        snaps.sort(key=lambda s: s[0])
        engine_data = {k: v[()] for k, v in f["engine"].items()} if "engine" in f else {}
    try:
        tomllib.loads(attrs["scene_toml"])
    except tomllib.TOMLDecodeError as exc:
        raise FormatError(path, "/scene_toml", f"not valid TOML: {exc}") from None
    return Results(path=path, attrs=attrs, series=series, snapshots=snaps, engine_data=engine_data)
