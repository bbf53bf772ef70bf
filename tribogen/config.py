"""The generation config (``config.toml``, CONTRACT section 1b): validation and defaults.

:func:`load_config` reads a file and returns the resolved config (every key present, defaults
filled); any unknown key, wrong type or impossible value raises
:class:`tribogen.formats.FormatError` with a one-line ``"<file>: <key>: <reason>"``.

Keys beyond the CONTRACT's core (all optional):

- ``[surface] kind = "exponential" | "self_affine" | "map"`` (default ``"exponential"``);
  ``self_affine`` takes ``hurst``, ``rolloff_wavelength``, ``cutoff_wavelength`` (m) and either
  ``std`` (rms height, m) or ``rms_slope`` (> 0 overrides ``std``); ``map`` takes ``path`` (.npy or
  CSV, relative to the config file, heights over the whole domain), ``scale`` (multiplier to m)
  and ``std`` (< 0 keeps the measured one). The same keys work in ``[degradable.surface]`` and
  ``[upper.surface]``.
- ``[grains] count`` instead of ``size``: number of cells of the lower body, d = (V/count)^(1/3).
- ``[tessellation] backend = "auto" | "voro++" | "scipy"`` (default ``"auto"``): who computes
  the Voronoi cells. ``voro++`` is Debian's voro++ through a small program that
  ``scripts/setup.sh`` builds (:mod:`tribogen.voro`), several times faster than ``scipy``
  (``scipy.spatial.Voronoi``, Qhull); both give the same cells (vertices to rounding).
  ``auto`` takes voro++ when it is built, else scipy (logged); the one used is recorded in the
  sample's root attribute ``tessellation_backend``.
"""
from __future__ import annotations

import copy
import os

from .formats import (REQUIRED, FormatError, _boolean, _choice, _int_pos, _num, _resolve, _Spec,
                      load_toml)


def _pos(v):
    return None if _num(v) and v > 0 else "must be a number > 0"


def _nonneg(v):
    return None if _num(v) and v >= 0 else "must be a number >= 0"


def _any_num(v):
    return None if _num(v) else "must be a number"


def _int_nonneg(v):
    return None if isinstance(v, int) and not isinstance(v, bool) and v >= 0 else "must be an integer >= 0"


def _pair(check_one, what):
    def check(v):
        if isinstance(v, list) and len(v) == 2 and all(check_one(x) is None for x in v):
            return None
        return f"must be a list of two {what}"
    return check


def _triple_pos(v):
    if isinstance(v, list) and len(v) == 3 and all(_num(x) and x > 0 for x in v):
        return None
    return "must be a list of three numbers > 0"


def _grid(v):
    if not (isinstance(v, list) and len(v) == 2 and all(isinstance(x, int) and not isinstance(x, bool) for x in v)):
        return "must be a list of two integers"
    if any(x < 4 or x % 2 for x in v):
        return "must be two even integers >= 4 (the FFT grid)"
    return None


def _path(v):
    return None if isinstance(v, str) and v else "must be a non-empty path"


ARRANGEMENTS = ("random", "cubic", "hexagonal")
SURFACE_KINDS = ("exponential", "self_affine", "map")
INTERFACES = ("entangled", "rough")
TESSELLATION_BACKENDS = ("auto", "voro++", "scipy")

# keys common to every surface kind, then the keys of each kind
SURFACE_COMMON = {
    "kind": _Spec("exponential", _choice(*SURFACE_KINDS)),
    "mean": _Spec(0.0, _any_num, "m"),
    "grid": _Spec([100, 100], _grid, "N_x, N_y"),
}
SURFACE_KIND_SPEC = {
    "exponential": {
        "std": _Spec(8e-6, _nonneg, "sigma, m"),
        "modes": _Spec([2, 2], _pair(_int_nonneg, "integers >= 0"), "n_x0, n_y0"),
        "decay": _Spec([0.5, 0.5], _pair(_nonneg, "numbers >= 0"), "lambda_x, lambda_y"),
    },
    "self_affine": {
        "std": _Spec(8e-6, _nonneg, "rms height, m"),
        "rms_slope": _Spec(0.0, _nonneg, "rms gradient; > 0 overrides std"),
        "hurst": _Spec(0.8, lambda v: None if _num(v) and 0 < v < 1 else "must be in (0, 1)"),
        "rolloff_wavelength": _Spec(REQUIRED, _pos, "m"),
        "cutoff_wavelength": _Spec(REQUIRED, _pos, "m"),
    },
    "map": {
        "path": _Spec(REQUIRED, _path, ".npy or CSV height map"),
        "scale": _Spec(1.0, _pos, "multiplier to m"),
        "std": _Spec(-1.0, _any_num, "m; < 0 keeps the measured one"),
    },
}

SPEC = {
    "seed": _Spec(1, _int_nonneg),
    "domain": {
        "lx": _Spec(500e-6, _pos, "m"),
        "ly": _Spec(500e-6, _pos, "m"),
        "periodic_x": _Spec(True, _boolean),
        "periodic_y": _Spec(True, _boolean),
    },
    "grains": {
        "size": _Spec(None, _pos, "d, m"),
        "count": _Spec(None, _int_pos, "cells of the lower body, instead of size"),
        "arrangement": _Spec("random", _choice(*ARRANGEMENTS)),
        "perturbation": _Spec(0.0, _nonneg, "a_r"),
        "anisotropy": _Spec([1.0, 1.0, 1.0], _triple_pos),
    },
    "degradable": {
        "depth": _Spec(80e-6, _pos, "H, m"),
        "interface": _Spec("entangled", _choice(*INTERFACES)),
    },
    "substrate": {"depth": _Spec(20e-6, _pos, "m")},
    "cleaning": {
        "min_volume": _Spec(0.01, _nonneg, "fraction of the mean cell volume"),
        "max_aspect": _Spec(20.0, _pos),
        "min_edge": _Spec(0.01, _nonneg, "fraction of the cell's mean edge length"),
        "min_angle": _Spec(1.0, lambda v: None if _num(v) and 0 <= v < 60 else "must be in [0, 60) degrees"),
    },
    "tessellation": {"backend": _Spec("auto", _choice(*TESSELLATION_BACKENDS), "who computes the Voronoi cells")},
    "seeding": {
        "alpha1": _Spec(1.0, _nonneg),
        "alpha2": _Spec(4.0, _pos),
        "alpha3": _Spec(0.1, _nonneg),
        "alpha4": _Spec(5.0, _pos),
    },
}
UPPER_SPEC = {
    "depth": _Spec(20e-6, _pos, "m"),
    "gap": _Spec(1e-6, _nonneg, "m"),
}
# tables holding a surface table of their own, resolved by _resolve_surface
TOP_KEYS = tuple(SPEC) + ("surface", "upper")


def _resolve_surface(path, data, prefix, allow_mean=True, default=None):
    """Resolve a surface table; ``default`` (a resolved surface) supplies unspecified keys."""
    if not isinstance(data, dict):
        raise FormatError(path, prefix.rstrip("."), "must be a table")
    data = dict(data)
    if not allow_mean and "mean" in data:
        raise FormatError(path, prefix + "mean", "not allowed here (the gap places this surface)")
    kind = data.get("kind", default["kind"] if default else "exponential")
    err = SURFACE_COMMON["kind"].check(kind)
    if err:
        raise FormatError(path, prefix + "kind", err)
    spec = {**SURFACE_COMMON, **SURFACE_KIND_SPEC[kind]}
    for key in data:
        if key not in spec:
            others = [k for k, s in SURFACE_KIND_SPEC.items() if key in s]
            why = f"not a key of kind {kind!r}" if others else "unknown key"
            raise FormatError(path, prefix + key, f"{why} (known: {', '.join(spec)})")
    if default and default["kind"] == kind:
        merged = {k: v for k, v in default.items() if k in spec}
        merged.update(data)
        data = merged
    out = _resolve(path, spec, data, prefix)
    if kind == "self_affine" and out["cutoff_wavelength"] >= out["rolloff_wavelength"]:
        raise FormatError(path, prefix + "cutoff_wavelength", "must be shorter than rolloff_wavelength")
    return out


def resolve_config(data, path="<config>"):
    """Validate a parsed config dict; return the resolved config (a new dict)."""
    if not isinstance(data, dict):
        raise FormatError(path, "", "must be a table")
    for key in data:
        if key not in TOP_KEYS:
            raise FormatError(path, key, f"unknown key (known: {', '.join(TOP_KEYS)})")
    top = {k: v for k, v in data.items() if k in SPEC}
    degradable_surface = None
    if isinstance(top.get("degradable"), dict):
        top["degradable"] = dict(top["degradable"])
        degradable_surface = top["degradable"].pop("surface", None)
    cfg = _resolve(path, SPEC, top, "")
    cfg["surface"] = _resolve_surface(path, data.get("surface", {}), "surface.")

    grains = cfg["grains"]
    if "size" in grains and "count" in grains:
        raise FormatError(path, "grains.count", "give either grains.size or grains.count, not both")
    if "size" not in grains and "count" not in grains:
        grains["size"] = 10e-6
    if degradable_surface is not None or cfg["degradable"]["interface"] == "rough":
        default = dict(cfg["surface"], mean=0.0)
        cfg["degradable"]["surface"] = _resolve_surface(path, degradable_surface or {},
                                                        "degradable.surface.", default=default)
    if "upper" in data:
        upper = data["upper"]
        if not isinstance(upper, dict):
            raise FormatError(path, "upper", "must be a table")
        upper = dict(upper)
        upper_surface = upper.pop("surface", {})
        cfg["upper"] = _resolve(path, UPPER_SPEC, upper, "upper.")
        default = {k: v for k, v in cfg["surface"].items() if k != "mean"}
        surf = _resolve_surface(path, upper_surface, "upper.surface.", allow_mean=False, default=default)
        surf.pop("mean", None)
        cfg["upper"]["surface"] = surf

    d = typical_distance(cfg)
    for key in ("degradable.depth", "substrate.depth", "upper.depth"):
        table, name = key.split(".")
        if table in cfg and cfg[table][name] < d:
            raise FormatError(path, key, f"{cfg[table][name]:g} m is smaller than the grain size d = {d:g} m")
    for key in ("lx", "ly"):
        if cfg["domain"][key] < 2 * d:
            raise FormatError(path, f"domain.{key}", f"must be at least 2 grain sizes ({2 * d:g} m)")
    return cfg


def typical_distance(cfg):
    """d = (V/n)^(1/3), m: ``grains.size`` or from ``grains.count`` over the lower body's volume."""
    grains = cfg["grains"]
    if grains.get("size") is not None:
        return float(grains["size"])
    volume = cfg["domain"]["lx"] * cfg["domain"]["ly"] * (cfg["degradable"]["depth"] + cfg["substrate"]["depth"])
    return float((volume / grains["count"]) ** (1.0 / 3.0))


def load_config(path):
    """Read and resolve a config file; returns ``(config, base_dir)`` (folder of the file)."""
    path = os.fspath(path)
    cfg = resolve_config(load_toml(path), path)
    return cfg, os.path.dirname(os.path.abspath(path))


def config_for_record(cfg):
    """The resolved config as written into the sample (derived keys kept, deep copy)."""
    return copy.deepcopy(cfg)
