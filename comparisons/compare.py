"""Comparing analysed results files: differences, profile distance, verdict, warnings.

The first file is the reference; every other file is compared with it. ``summary.json``'s
``comparison`` holds, for each figure, the signed difference (other - reference) of largest
magnitude over the other files (with two files: simply B - A), and ``pairs`` lists each pair.
"""
from __future__ import annotations

import hashlib
import math
import os
import tomllib
from dataclasses import asdict, dataclass

from comparisons.analysis import OVERLAP_LIMIT, profile_distance

# Figures whose difference the comparison reports (summary.json keys of each file).
DIFFERENCE_KEYS = ("friction_steady_mean", "friction_steady_std", "steady_from",
                   "shear_band_thickness", "velocity_jump", "detached_fraction", "wall_seconds")

# Scene blocks that may differ between the runs of one test: each engine's own settings, and
# where the sample lies (the samples are compared by content instead).
ENGINE_BLOCKS = ("nscd", "yade")


@dataclass
class Tolerances:
    """Verdict thresholds; the report states them. Each is compared with the absolute value."""

    friction: float = 0.10      # relative difference of the steady friction mean
    band: float = 1.0           # difference of shear band thickness, in grain sizes
    jump: float = 0.10          # difference of velocity jump, fraction of the upper body's speed
    detached: float = 0.05      # difference of detached fraction (absolute)
    profile: float = 0.10       # profile_distance (already a fraction of the upper body's speed)

    DESCRIPTIONS = {
        "friction": "|relative difference of friction_steady_mean|",
        "band": "|difference of shear_band_thickness| / grain size (0 where the grains do not move along x)",
        "jump": "|difference of velocity_jump| / |upper body x velocity|",
        "detached": "|difference of detached_fraction|",
        "profile": "profile_distance",
    }

    def as_dict(self):
        return {k: v for k, v in asdict(self).items()}


def _ratio(num, den):
    if den is None or not math.isfinite(den) or den == 0 or not math.isfinite(num):
        return math.nan
    return num / den


def _check(measure, tolerance):
    if not math.isfinite(measure):
        return "n/a"
    return "pass" if abs(measure) <= tolerance else "fail"


def band_for_comparison(analysis):
    """The shear band thickness (m) that the band check compares: 0 when the free grains do not
    move along x at all (the profile's largest mean v_x is not positive: all sliding is at the
    upper body, a band of no thickness in the layer, where the summary reports none), else the
    summary's (NaN when there is no profile)."""
    band = analysis.band
    if math.isfinite(band.vx_max) and not band.vx_max > 0:
        return 0.0
    return band.thickness


def compare_pair(ref, other, tolerances):
    """Differences of ``other`` from ``ref`` (two :class:`~comparisons.analysis.FileAnalysis`).

    Returns a dict: ``<figure>`` = other - ref for each of :data:`DIFFERENCE_KEYS`,
    ``profile_distance``, ``measures`` (the quantities the tolerances bound) and ``verdict``.
    """
    a, b = ref.summary(), other.summary()
    out = {"file": other.path, "reference": ref.path}
    for key in DIFFERENCE_KEYS:
        out[key] = float(b[key]) - float(a[key])
    speed = ref.upper_vx
    out["profile_distance"] = profile_distance(ref.profile, other.profile, speed)
    out["wall_seconds_ratio"] = _ratio(float(b["wall_seconds"]), float(a["wall_seconds"]))
    measures = {
        "friction": _ratio(out["friction_steady_mean"], abs(a["friction_steady_mean"])),
        "band": _ratio(band_for_comparison(other) - band_for_comparison(ref), ref.grain_size),
        "jump": _ratio(out["velocity_jump"], abs(speed)),
        "detached": out["detached_fraction"],
        "profile": out["profile_distance"],
    }
    limits = tolerances.as_dict()
    checks = {k: _check(m, limits[k]) for k, m in measures.items()}
    out["measures"] = measures
    out["checks"] = checks
    out["verdict"] = overall_verdict(checks.values())
    return out


def overall_verdict(checks):
    """"agree" if every check passes, "disagree" if any fails, else "undetermined"."""
    checks = list(checks)
    if "fail" in checks:
        return "disagree"
    if checks and all(c == "pass" for c in checks):
        return "agree"
    return "undetermined"


def _flatten(d, prefix=""):
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def scene_differences(scene_a, scene_b):
    """Dotted keys whose values differ between two scenes, ignoring engine blocks and sample.path."""
    fa, fb = _flatten(scene_a), _flatten(scene_b)
    keys = sorted(set(fa) | set(fb))
    skip = lambda k: k == "sample.path" or k.split(".")[0] in ENGINE_BLOCKS
    return [k for k in keys if not skip(k) and fa.get(k) != fb.get(k)]


def file_digest(path, _cache={}):
    """SHA-256 of a file's bytes (cached per path and modification time)."""
    stamp = (os.path.abspath(path), os.path.getmtime(path), os.path.getsize(path))
    if stamp not in _cache:
        h = hashlib.sha256()
        with open(path, "rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
        _cache[stamp] = h.hexdigest()
    return _cache[stamp]


def warnings_for(analyses):
    """Warnings about files that should not be compared as one test."""
    ref = analyses[0]
    out = []
    for other in analyses[1:]:
        diff = scene_differences(ref.scene, other.scene)
        if diff:
            shown = ", ".join(diff[:6]) + (f" (+{len(diff) - 6} more)" if len(diff) > 6 else "")
            out.append(f"different scenes: {other.path} differs from {ref.path} in {shown}")
        if (os.path.abspath(other.sample_path) != os.path.abspath(ref.sample_path)
                and file_digest(other.sample_path) != file_digest(ref.sample_path)):
            out.append(f"different samples: {other.path} uses {other.sample_path}, "
                       f"{ref.path} uses {ref.sample_path}")
        # engines snap to their own steps: only a gap beyond one series interval is a different time
        interval = float(ref.scene.get("run", {}).get("series_interval", 0.0))
        if (math.isfinite(ref.snapshot_time) and math.isfinite(other.snapshot_time)
                and abs(ref.snapshot_time - other.snapshot_time) > max(interval, 1e-6 * ref.snapshot_time)):
            out.append(f"different snapshot times: {other.snapshot_time:.6g} s in {other.path}, "
                       f"{ref.snapshot_time:.6g} s in {ref.path}")
    for a in analyses:
        if not a.completed:
            out.append(f"incomplete run: {a.path} stopped early (completed = false)")
        if a.overlap_max > OVERLAP_LIMIT:
            out.append(f"penalty regime: grains of {a.path} overlap by up to {a.overlap_max:.1%} of a grain "
                       f"(limit {OVERLAP_LIMIT:.0%}); a rigid-contact engine is not expected to match it: "
                       "stiffen the penalty (yade.young) or lower the load")
    return out


def compare(analyses, tolerances):
    """The ``comparison`` block of ``summary.json`` for two or more analysed files."""
    pairs = [compare_pair(analyses[0], other, tolerances) for other in analyses[1:]]
    out = {"reference": analyses[0].path}
    for key in DIFFERENCE_KEYS + ("profile_distance",):
        values = [p[key] for p in pairs if math.isfinite(p[key])]
        out[key] = max(values, key=abs) if values else math.nan
    out["verdict"] = overall_verdict(c for p in pairs for c in p["checks"].values())
    out["tolerances"] = tolerances.as_dict()
    out["tolerance_meaning"] = dict(Tolerances.DESCRIPTIONS)
    out["warnings"] = warnings_for(analyses)
    out["pairs"] = pairs
    return out


def scene_value(scene_toml_or_dict, dotted):
    """Value of a dotted key (e.g. ``physics.friction``) in a scene; KeyError if absent."""
    scene = (tomllib.loads(scene_toml_or_dict) if isinstance(scene_toml_or_dict, str)
             else scene_toml_or_dict)
    node = scene
    for part in dotted.split("."):
        node = node[part]
    return node
