"""A whole sample from a resolved config: lower body (substrate + degradable layer) and upper body.

:func:`generate` runs the pipeline of Mollon (2015), sections 2-4.1, and returns the arrays of the
CONTRACT's sample file; :func:`generate_file` writes them. Random draws come from one
``numpy.random.default_rng(seed)`` in a fixed order (S_z, S'_z, the upper surface, the lower
seeds, the upper seeds), all before the tessellation, so the same seed gives identical arrays
whether the two blocks are then tessellated and cleaned one after the other or in two processes.
A block of many seeds is tessellated in two x slabs (:func:`slab_ranges`), one per process, and
joined before cleaning; the upper body is placed ``gap`` above the lower one where the two bodies
are vertically closest (:mod:`tribogen.clearance`).

Anisotropy (3.2): the microstructure is generated in the isotropic frame, coordinates divided by
``anisotropy = (a_x, a_y, a_z)``, where seeds are spaced d / (a_x a_y a_z)^(1/3); its cells are
then dilated back by (a_x, a_y, a_z), which keeps them convex and conforming and stretches them
by the requested ratios.
"""
from __future__ import annotations

import os
import sys
import time
from functools import partial

import numpy as np

from . import __version__
from .cleaning import clean_cells
from .config import config_for_record, typical_distance
from .clearance import largest_overlap
from .cutting import Cells, concat_cells, cut_cells
from .formats import FormatError, dump_toml, write_sample
from .surfaces import Surface, make_surface
from .tessellation import BlockSpec, block_seeds, choose_backend, ghosts_suffice, slab, voronoi_cells, with_ghosts
from .voro import VoroError

GROUPS = {"substrate": 0, "degradable": 1, "upper": 2}
# Voronoi vertices closer than this fraction of d are one vertex (degenerate lattices)
VERTEX_MERGE = 1e-9
# the first ghost band, in d (grown by half until every kept cell is exact; 3 often left the thin
# upper body's cells inexact, costing a second tessellation)
GHOST_BAND = 3.5
# the ghost band never needs to exceed a few cells; far beyond, something else is wrong
MAX_BAND = 20.0
# blocks go to two worker processes from this many seeds on (below, forking costs more than it saves)
PARALLEL_SEEDS = 20000
# faces of the two bodies are paired on a grid of this fraction of d (any size is exact; this one is quick)
CLEARANCE_BIN = 0.5
# a block of this many own seeds or more is tessellated in two slabs (see slab_ranges)
SLAB_SEEDS = 15000


def _log(progress, message):
    if progress:
        print(f"tribogen: {message}", file=sys.stderr, flush=True)


def tessellate_block(block, own, group, cap, d, alpha4, progress=False, label="block", x_range=None,
                     backend="scipy"):
    """Tessellation and cut of one block's seeds in the isotropic frame; with ``x_range``
    ``(x0, x1)``, only of its seeds with x0 <= x < x1 (a :func:`tribogen.tessellation.slab`);
    ``backend`` of :func:`tribogen.tessellation.voronoi_cells`.

    Returns ``(cells, stats)``: the :class:`Cells` and a dict of the seed set and timings.
    """
    t0 = time.perf_counter()
    band = min(alpha4, GHOST_BAND) * d
    while True:
        seeds = with_ghosts(block, own, group, cap, band)
        if x_range is not None:
            seeds = slab(seeds, x_range, band)
        tess = voronoi_cells(seeds.points, np.flatnonzero(seeds.own), VERTEX_MERGE * d, backend)
        if ghosts_suffice(block, tess, seeds, band, x_range):
            break
        if band > MAX_BAND * d:
            raise RuntimeError(f"{label}: ghost band of {band / d:.0f} d still leaves cells inexact")
        band *= 1.5
    _log(progress, f"{label}: {int(seeds.own.sum())} seeds, {len(seeds.points)} with ghosts (band {band / d:.1f} d)")
    t1 = time.perf_counter()
    cells = cut_cells(tess, seeds, block.top, d)
    t2 = time.perf_counter()
    _log(progress, f"{label}: voronoi {t1 - t0:.2f} s, cut {t2 - t1:.2f} s, {cells.n_cell} cells")
    return cells, dict(label=label, points=seeds.points, cells=cells.n_cell,
                       tessellation_seconds=t1 - t0, cut_seconds=t2 - t1)


def slab_ranges(block, n_own):
    """The x ranges a block is tessellated in: ``SLAB_SEEDS`` own seeds or more make two slabs
    (two processes then share the dominant stage), fewer one (None: the whole block). Depends
    on the seeds only, so that the sample does not depend on how the work is spread."""
    if n_own < SLAB_SEEDS:
        return [None]
    return [(0.0, 0.5 * block.lx), (0.5 * block.lx, block.lx)]


def tessellation_job(job):
    """:func:`tessellate_block` of ``job`` = (block, own, group, cap, d_iso, alpha4, progress,
    label, x_range, backend); runs in a worker process when blocks go in parallel."""
    return tessellate_block(*job)


def finish_block(parts, scale, flip, cleaning, periods, d, progress, label):
    """The tessellated slabs of one block joined, mapped to the sample's frame (the upper body
    at z0 = 0) and cleaned: ``(cells, counts, stats)``."""
    cells = dilate(concat_cells([p[0] for p in parts]), scale, flip_offset=0.0 if flip else None)
    stats = dict(label=label, point_sets=[p[1]["points"] for p in parts], cells=cells.n_cell,
                 tessellation_seconds=sum(p[1]["tessellation_seconds"] for p in parts),
                 cut_seconds=sum(p[1]["cut_seconds"] for p in parts))
    t = time.perf_counter()
    cells, counts = clean_cells(cells, cleaning, periods, d)
    stats["cleaning_seconds"] = time.perf_counter() - t
    _log(progress, f"{label}: cleaning {stats['cleaning_seconds']:.2f} s")
    return cells, counts, stats


def block_job(job):
    """One whole block from its seeds to cleaned cells: ``job`` = (tessellation job, finishing
    arguments of :func:`finish_block`)."""
    tess_job, finish = job
    return finish_block([tessellation_job(tess_job)], *finish)


def run_blocks(blocks, parallel):
    """Every block, as ``(tessellation jobs, finishing arguments)``, to ``(cells, counts, stats)``.

    In parallel (two worker processes) the slabs of the first block go first, then the other
    blocks (whole when they have one slab), and this process joins and cleans the first block
    while a worker does the rest: the dominant stages of the lower body share both cores.
    """
    if not parallel:
        return [finish_block([tessellation_job(j) for j in jobs], *finish) for jobs, finish in blocks]
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    warm_up()
    with ProcessPoolExecutor(max_workers=min(2, os.cpu_count() or 1),
                             mp_context=multiprocessing.get_context("fork")) as pool:
        futures = []
        for k, (jobs, finish) in enumerate(blocks):
            if k > 0 and len(jobs) == 1:
                futures.append(pool.submit(block_job, (jobs[0], finish)))
            else:
                futures.append([pool.submit(tessellation_job, j) for j in jobs])
        return [finish_block([f.result() for f in future], *finish) if isinstance(future, list) else future.result()
                for future, (_, finish) in zip(futures, blocks)]


def warm_up():
    """Load the compiled hull (and numba's start-up, a few tenths of a second) in this process,
    so that forked workers start with it."""
    from .hull import small_hulls

    p = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]])
    small_hulls(p, np.arange(5), np.array([0, 5]), np.array([0]), 1.0)


def dilate(cells, scale, flip_offset=None):
    """Cells mapped from the isotropic frame: coordinates times ``scale`` (3,); with
    ``flip_offset``, z -> flip_offset - z (the upper body is built upside down)."""
    scale = np.asarray(scale, dtype=np.float64)
    v = cells.vertices * scale
    c = cells.centroid * scale
    if flip_offset is not None:
        v[:, 2] = flip_offset - v[:, 2]
        c[:, 2] = flip_offset - c[:, 2]
    return Cells(vertices=v, cell_start=cells.cell_start, cell_vertex=cells.cell_vertex,
                 edge=cells.edge, edge_face=cells.edge_face, face_cell=cells.face_cell,
                 volume=cells.volume * float(np.prod(scale)), centroid=c, group=cells.group, cut=cells.cut)


def lift(cells, dz):
    """Cells translated by ``dz`` along z."""
    shift = np.array([0.0, 0.0, dz])
    return Cells(vertices=cells.vertices + shift, cell_start=cells.cell_start, cell_vertex=cells.cell_vertex,
                 edge=cells.edge, edge_face=cells.edge_face, face_cell=cells.face_cell, volume=cells.volume,
                 centroid=cells.centroid + shift, group=cells.group, cut=cells.cut)


def generate(cfg, base_dir=".", path="<config>", progress=False, stats=None):
    """Generate a sample from a resolved config (:func:`tribogen.config.resolve_config`).

    ``stats``, a dict, receives the seed sets and timings of each stage (for the benchmark).

    Returns a dict of :func:`tribogen.formats.write_sample` keyword arguments. Raises
    :class:`FormatError` (naming ``path`` and a key) when the config asks for something impossible.
    """
    t_start = time.perf_counter()
    rng = np.random.default_rng(cfg["seed"])
    dom, grains = cfg["domain"], cfg["grains"]
    lx, ly = float(dom["lx"]), float(dom["ly"])
    periodic = (bool(dom["periodic_x"]), bool(dom["periodic_y"]))
    d = typical_distance(cfg)
    scale = np.asarray(grains["anisotropy"], dtype=np.float64)
    d_iso = d / float(np.prod(scale)) ** (1.0 / 3.0)
    alpha = cfg["seeding"]
    try:
        backend, why = choose_backend(cfg["tessellation"]["backend"])
    except VoroError as exc:
        raise FormatError(path, "tessellation.backend", str(exc)) from None
    _log(progress, f"tessellation by {backend} ({why})")

    def surface(spec, key):
        try:
            return make_surface(spec, lx, ly, rng, base_dir)
        except ValueError as exc:
            raise FormatError(path, key, str(exc)) from None

    top = surface(cfg["surface"], "surface.path")
    H, sub = cfg["degradable"]["depth"], cfg["substrate"]["depth"]
    if "surface" in cfg["degradable"]:
        own = surface(cfg["degradable"]["surface"], "degradable.surface.path")
        interface = Surface(own.heights - H, lx, ly)
    else:
        interface = Surface(np.full((4, 4), -H), lx, ly)
    upper_surface = None
    if "upper" in cfg:
        upper_surface = surface(dict(cfg["upper"]["surface"], mean=0.0), "upper.surface.path")
    z_bottom = -(H + sub)
    if interface.heights.max() >= top.heights.min():
        raise FormatError(path, "degradable.depth",
                          f"S'_z reaches S_z (H = {H:g} m is too small for these roughnesses)")
    if interface.heights.min() <= z_bottom:
        raise FormatError(path, "substrate.depth",
                          f"S'_z reaches the flat bottom (depth = {sub:g} m is too small for its roughness)")

    lower = BlockSpec(top=top.scaled(*scale), z_bottom=z_bottom / scale[2], lx=lx / scale[0], ly=ly / scale[1],
                      periodic=periodic, group_below=GROUPS["substrate"], group_above=GROUPS["degradable"],
                      interface=interface.scaled(*scale), interface_kind=cfg["degradable"]["interface"])
    periods = (lx if periodic[0] else None, ly if periodic[1] else None)
    seeds_of = partial(block_seeds, d=d_iso, arrangement=grains["arrangement"],
                       perturbation=grains["perturbation"], alpha=alpha, rng=rng)

    def block_jobs(block, flip, label):
        own, group, cap = seeds_of(block)
        jobs = [(block, own, group, cap, d_iso, alpha["alpha4"], progress, label, x_range, backend)
                for x_range in slab_ranges(block, len(own))]
        return jobs, (scale, flip, cfg["cleaning"], periods, d, progress, label)

    blocks = [block_jobs(lower, False, "lower body")]
    surfaces = {"lower_top": (top.heights, lx, ly)}
    if "surface" in cfg["degradable"]:
        surfaces["interface"] = (interface.heights, lx, ly)
    if upper_surface is not None:
        depth_u = cfg["upper"]["depth"]
        if upper_surface.heights.max() >= depth_u:
            raise FormatError(path, "upper.depth", "the upper surface reaches its flat top")
        flipped = upper_surface.flipped()
        upper = BlockSpec(top=flipped.scaled(*scale), z_bottom=-depth_u / scale[2], lx=lx / scale[0],
                          ly=ly / scale[1], periodic=periodic, group_below=GROUPS["upper"],
                          group_above=GROUPS["upper"])
        blocks.append(block_jobs(upper, True, "upper body"))
    n_seeds = sum(len(jobs[0][1]) for jobs, _ in blocks)
    results = run_blocks(blocks, parallel=n_seeds >= PARALLEL_SEEDS)
    cleaned = [r[0] for r in results]
    counts = {}
    for _, c, block_stats in results:
        for k, v in c.items():
            counts[k] = counts.get(k, 0) + v
        if stats is not None:
            stats.setdefault("blocks", []).append(block_stats)
    if stats is not None:
        stats["cleaning_seconds"] = sum(r[2]["cleaning_seconds"] for r in results)
        stats["tessellation_backend"] = backend
    _log(progress, "cleaning: " + ", ".join(f"{k} {v}" for k, v in counts.items()))

    offset = None
    if upper_surface is not None:
        # the gap is between the bodies (their convex caps bridge the valleys of the surfaces)
        overlap, closest = largest_overlap(cleaned[0], cleaned[1], periods, CLEARANCE_BIN * d)
        if not np.isfinite(overlap):
            raise FormatError(path, "upper", "the upper body does not face the lower one")
        offset = cfg["upper"]["gap"] + overlap
        cleaned[1] = lift(cleaned[1], offset)
        surfaces["upper_bottom"] = (upper_surface.heights + offset, lx, ly)

    arrays = assemble(cleaned, periods)
    present = set(np.unique(arrays["group"]).tolist())
    groups = {name: gid for name, gid in GROUPS.items() if gid in present}
    attrs = {f"cleaning_{k}": int(v) for k, v in counts.items()}
    attrs.update(grain_size=d, n_body_lower=int(np.sum(arrays["group"] != GROUPS["upper"])),
                 tessellation_backend=backend)
    if offset is not None:
        attrs["upper_offset"] = float(offset)
        # where the bodies are closest (the gap is exact there)
        attrs["upper_closest_x"], attrs["upper_closest_y"] = (float(np.mod(closest[0], lx)),
                                                              float(np.mod(closest[1], ly)))
    _log(progress, f"{len(arrays['volume'])} bodies in {time.perf_counter() - t_start:.2f} s")
    return dict(arrays, groups=groups, lx=lx, ly=ly, periodic_x=periodic[0], periodic_y=periodic[1],
                surfaces=surfaces, seed=cfg["seed"], generator_version=__version__,
                config_toml=dump_toml(config_for_record(cfg)), attrs=attrs)


def assemble(blocks, periods):
    """Flatten cleaned blocks into the sample arrays (CONTRACT section 1).

    Each body's vertices are translated by whole periods so that its centroid lies in [0, L) of
    every periodic direction; the body itself is never split.
    """
    vertices, counts, group, volume, centroid = [], [], [], [], []
    for cells in blocks:
        cen = cells.centroid.copy()
        shift = np.zeros_like(cen)
        for axis, period in enumerate(periods):
            if period is not None:
                shift[:, axis] = np.floor(cen[:, axis] / period) * period
        owner = np.repeat(np.arange(cells.n_cell), np.diff(cells.cell_start))
        vertices.append(cells.vertices[cells.cell_vertex] - shift[owner])
        counts.append(np.diff(cells.cell_start))
        group.append(cells.group)
        volume.append(cells.volume)
        centroid.append(cen - shift)
    counts = np.concatenate(counts)
    return dict(vertices=np.concatenate(vertices), vertex_offset=np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
                group=np.concatenate(group).astype(np.int32), volume=np.concatenate(volume),
                centroid=np.concatenate(centroid).reshape(-1, 3))


def generate_file(config_path, out_path, progress=False):
    """Read ``config_path``, generate, write ``out_path`` atomically; returns the arrays dict."""
    from .config import load_config

    cfg, base_dir = load_config(config_path)
    data = generate(cfg, base_dir, path=str(config_path), progress=progress)
    write_sample(out_path, **data)
    return data
