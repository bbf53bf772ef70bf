"""Domain-blocked parallel Gauss-Seidel: the sweep over tasks that share no body, phase by phase.

Shojaaee et al. (J. Comput. Phys. 2012) keep Gauss-Seidel inside each domain and order the
domains so that no two touch the same body at the same time; Jacobi at the borders (Solfec,
Box2D) and unsynchronised loops (LMGC90's OpenMP, Siconos's) lose the iteration. Here the
contacts carry a *partition*, one key each (:func:`partition_key`): ``phase * TASK_STRIDE +
task``. The phases run one after the other; within a phase the tasks run in parallel
(``numba.prange``), each a forward Gauss-Seidel sweep over its own contiguous rows. A partition
is valid when the contacts of two tasks of one phase share no movable body: every contact
update then reads and writes only its own task's bodies, with no lock and no race, and the
iterates do not depend on the number of threads or their timing.

:func:`slab_partition` builds one from slabs along one axis, one a thread (``docs/nlgs.md``,
*Parallel sweeps*): each movable body belongs to the slab of its centre; phase 0 sweeps each
slab's inner contacts, a thread a slab, so that a thread keeps its bodies in its own cache;
phase 1 the contacts across each border plane, the planes in parallel. The contacts of a body
wider than a slab (a rigid first body), of a body that crosses two planes and of pairs farther
apart than neighbouring slabs go to a last phase, swept by the calling thread. The natural-map
sums and Anderson's passes run over fixed chunks of rows (``chunk_bounds``).
"""
import math

import numpy as np
from numba import prange

from solver.jit import jit
from solver.nlgs.anderson import (_anderson_fit, _anderson_gather, _anderson_move, _ring_columns,
                                  _ring_position)
from solver.nlgs.norms import (MAXM_ACTIVE, MAXM_DVDV, MAXM_DVDVRR, MAXM_DVOR, MAXM_WRR,
                               MAXM_WRWR, _rows_natural_map_sums_range)
from solver.nlgs.sweep import _sweep_body

TASK_STRIDE = 1 << 20
# The natural-map sums and Anderson's passes run over chunks of this many rows (their partial
# sums added in chunk order: the same whatever the number of threads), not over the tasks,
# whose sizes differ (slabs against the border planes)
CHUNK_ROWS = 2048
# From this many contacts on, an engine on one thread passes a partition of one task: the same
# iterates as the serial sweep, through the grouped kernels compiled as parallel regions; a
# region of one task is never entered on more than one thread, which would wake the second
# thread for nothing (docs/nlgs.md, Parallel sweeps).
SINGLE_GROUP_CONTACTS = 256
# the phase of the contacts swept by one thread after the parallel phases
SERIAL_PHASE = 15


@jit
def partition_key(phase, task):
    """The partition key of a contact of ``task`` (0 <= task < TASK_STRIDE) in ``phase``."""
    return phase * TASK_STRIDE + task


@jit
def _slab_of(x, x0, length, periodic, n_slab):
    s = (x - x0) / length
    if periodic:
        s -= math.floor(s)
    k = int(s * n_slab)
    return min(max(k, 0), n_slab - 1)


@jit
def slab_partition(solver_a, solver_b, position, axis, x0, length, periodic, n_slab,
                   serial_body, out):
    """Write ``out`` (n_c,) int64: each contact's partition key over ``n_slab`` slabs of
    [x0, x0 + length) along ``axis`` (one slab a thread); returns the number of contacts left
    to the serial phase.

    Phase 0, task s: the contacts inside slab s (or between slab s and a fixed body). Phase 1,
    task p: the contacts across plane p, the border between slab p - 1 and slab p (with periodic
    slabs plane 0 is the seam between the last and the first). A body whose contacts cross two
    planes (a slab narrower than its reach) would join two tasks of phase 1: its crossing contacts
    go to the serial phase, as do those of ``serial_body`` (bodies wider than a slab) and those
    between slabs that are not neighbours. solver_a, solver_b (n_c,) int64: the movable bodies
    (-1: fixed); position (n_body, 3) m.
    """
    n_c = solver_a.shape[0]
    plane_of = np.full(position.shape[0], -1, dtype=np.int64)
    crossing = np.full(n_c, -1, dtype=np.int64)
    for c in range(n_c):
        a = solver_a[c]
        b = solver_b[c]
        if a < 0 or b < 0 or serial_body[a] or serial_body[b]:
            continue
        sa = _slab_of(position[a, axis], x0, length, periodic, n_slab)
        sb = _slab_of(position[b, axis], x0, length, periodic, n_slab)
        if sa == sb:
            continue
        lo, hi = min(sa, sb), max(sa, sb)
        if periodic and n_slab == 2:
            # both planes join slabs 0 and 1: the seam when the centres are half a period apart
            fa = (position[a, axis] - x0) / length
            fb = (position[b, axis] - x0) / length
            gap = abs((fa - math.floor(fa)) - (fb - math.floor(fb)))
            plane = 0 if gap > 0.5 else 1
        elif hi == lo + 1:
            plane = hi
        elif periodic and lo == 0 and hi == n_slab - 1:
            plane = 0
        else:
            continue
        crossing[c] = plane
        for body in (a, b):
            if plane_of[body] == -1:
                plane_of[body] = plane
            elif plane_of[body] != plane:
                plane_of[body] = -2
    n_serial = 0
    for c in range(n_c):
        a = solver_a[c]
        b = solver_b[c]
        if (a >= 0 and serial_body[a]) or (b >= 0 and serial_body[b]) or (a < 0 and b < 0):
            out[c] = partition_key(SERIAL_PHASE, 0)
            n_serial += 1
            continue
        if crossing[c] >= 0:
            if plane_of[a] == -2 or plane_of[b] == -2:
                out[c] = partition_key(SERIAL_PHASE, 0)
                n_serial += 1
            else:
                out[c] = partition_key(1, crossing[c])
            continue
        body = a if a >= 0 else b
        s = _slab_of(position[body, axis], x0, length, periodic, n_slab)
        other = b if a >= 0 else -1
        if other >= 0 and _slab_of(position[other, axis], x0, length, periodic, n_slab) != s:
            out[c] = partition_key(SERIAL_PHASE, 0)     # slabs that are not neighbours
            n_serial += 1
            continue
        out[c] = partition_key(0, s)
    return n_serial


@jit
def check_partition(slot_a, slot_b, keys, n_b):
    """True when no two tasks of one phase share a body (``keys`` as sorted or not)."""
    owner = np.full(n_b, -1, dtype=np.int64)
    phases = np.unique(keys // TASK_STRIDE)
    for phase in phases:
        owner[:] = -1
        for c in range(keys.shape[0]):
            if keys[c] // TASK_STRIDE != phase:
                continue
            for body in (slot_a[c], slot_b[c]):
                if body < 0:
                    continue
                if owner[body] == -1:
                    owner[body] = keys[c]
                elif owner[body] != keys[c]:
                    return False
    return True


@jit
def chunk_bounds(n):
    """(n_chunks + 1,) int64 starts of the CHUNK_ROWS-row chunks of n rows."""
    n_chunks = max(1, (n + CHUNK_ROWS - 1) // CHUNK_ROWS)
    out = np.empty(n_chunks + 1, dtype=np.int64)
    for k in range(n_chunks):
        out[k] = k * CHUNK_ROWS
    out[n_chunks] = n
    return out


@jit
def group_bounds(sorted_keys):
    """(group_start (n_g + 1,), phase_start (n_p + 1,)) of keys sorted ascending: the rows of
    group g are group_start[g]:group_start[g + 1], the groups of phase p are
    phase_start[p]:phase_start[p + 1] (the phases present, in order)."""
    n = sorted_keys.shape[0]
    n_g = 0
    n_p = 0
    for i in range(n):
        if i == 0 or sorted_keys[i] != sorted_keys[i - 1]:
            n_g += 1
            if i == 0 or sorted_keys[i] // TASK_STRIDE != sorted_keys[i - 1] // TASK_STRIDE:
                n_p += 1
    group_start = np.empty(n_g + 1, dtype=np.int64)
    phase_start = np.empty(n_p + 1, dtype=np.int64)
    g = 0
    p = 0
    for i in range(n):
        if i == 0 or sorted_keys[i] != sorted_keys[i - 1]:
            if i == 0 or sorted_keys[i] // TASK_STRIDE != sorted_keys[i - 1] // TASK_STRIDE:
                phase_start[p] = g
                p += 1
            group_start[g] = i
            g += 1
    group_start[n_g] = n
    phase_start[n_p] = n_g
    return group_start, phase_start


@jit(parallel=True)
def _sweep_phases(phase_start, group_start, order, point, rows, bodies, v, ia, ib, none, r,
                  relaxation, idle, sweep, skip_open, maxm, acc, group_acc, group_sums):
    """One sweep over a partition's groups (``group_bounds``), the phases in order, the groups
    of a phase in parallel; ``order`` : the rows in sweep order (the identity with a partition;
    the serial sweep's order for one task). Returns what ``_sweep`` returns, with the
    'Maxm' sums of the groups (``group_acc`` (n_g, MAXM_WIDTH)) combined into ``acc``."""
    for p in range(phase_start.shape[0] - 1):
        g0 = phase_start[p]
        n_g = phase_start[p + 1] - g0
        if n_g == 1:
            # one task (the serial phase): no parallel region, whose start costs more than the
            # phase (docs/nlgs.md, Parallel sweeps)
            group_acc[g0, :] = 0.0
            s_dr, s_r, done = _sweep_body(order[group_start[g0]:group_start[g0 + 1]], point,
                                          rows, bodies, v, ia, ib, none, r, relaxation, idle,
                                          sweep, skip_open, maxm, group_acc[g0])
            group_sums[g0, 0] = s_dr
            group_sums[g0, 1] = s_r
            group_sums[g0, 2] = done
            continue
        for k in prange(n_g):
            g = g0 + k
            group_acc[g, :] = 0.0
            s_dr, s_r, done = _sweep_body(order[group_start[g]:group_start[g + 1]], point, rows,
                                          bodies, v, ia, ib, none, r, relaxation, idle, sweep,
                                          skip_open, maxm, group_acc[g])
            group_sums[g, 0] = s_dr
            group_sums[g, 1] = s_r
            group_sums[g, 2] = done
    sum_dr = 0.0
    sum_r = 0.0
    done = 0
    for g in range(group_sums.shape[0]):
        sum_dr += group_sums[g, 0]
        sum_r += group_sums[g, 1]
        done += int(group_sums[g, 2])
        if maxm:
            for k in (MAXM_WRWR, MAXM_WRR, MAXM_DVOR, MAXM_ACTIVE):
                acc[k] += group_acc[g, k]
            for k in (MAXM_DVDV, MAXM_DVDVRR):
                acc[k] = max(acc[k], group_acc[g, k])
    return sum_dr, sum_r, done


@jit(parallel=True)
def _grouped_natural_map_sums(group_start, point, rows, v, ia, ib, r, group_sums):
    """``_rows_natural_map_sums`` over the row ranges of ``group_start`` (``chunk_bounds``) in
    parallel, added in order: the same sums whatever the number of threads (``group_sums``
    (n_g, 3) scratch)."""
    n_g = group_start.shape[0] - 1
    for g in prange(n_g):
        f, u, rr = _rows_natural_map_sums_range(point, rows, v, ia, ib, r, group_start[g],
                                                group_start[g + 1])
        group_sums[g, 0] = f
        group_sums[g, 1] = u
        group_sums[g, 2] = rr
    sum_f = 0.0
    sum_u = 0.0
    sum_r = 0.0
    for g in range(n_g):
        sum_f += group_sums[g, 0]
        sum_u += group_sums[g, 1]
        sum_r += group_sums[g, 2]
    return sum_f, sum_u, sum_r


@jit(parallel=True)
def _anderson_step_grouped(group_start, r, r_start, cohesion_of, mu_of, history, prev, gram,
                           state, quiet, move, moved, v, v_history, v_prev, scratch, counts):
    """``solver.nlgs.anderson._anderson_step`` with its passes over the contacts run group by
    group in parallel: the sums added in group order, the moved contacts listed in contact
    order, so the iterates do not depend on the number of threads. scratch (n_g, 2 m + 1) and
    counts (n_g,) int64: per-group sums and moved counts."""
    m = gram.shape[0]
    n_g = group_start.shape[0] - 1
    count, j, seen = _ring_position(state, m)
    cols = _ring_columns(j, count, m)
    for g in prange(n_g):
        scratch[g, :] = 0.0
        scratch[g, 2 * m] = _anderson_gather(r, r_start, history, prev, quiet, m, j, cols, count,
                                             group_start[g], group_start[g + 1],
                                             scratch[g, 0:count], scratch[g, m:m + count])
    dots = np.zeros(count)
    b = np.zeros(count)
    nf2 = 0.0
    for g in range(n_g):
        nf2 += scratch[g, 2 * m]
        for i in range(count):
            dots[i] += scratch[g, i]
            b[i] += scratch[g, m + i]
    gamma = _anderson_fit(state, gram, cols, count, j, seen, nf2, dots, b, v, v_history, v_prev)
    if gamma.shape[0] == 0:
        return -1
    for g in prange(n_g):
        counts[g] = _anderson_move(r, history, m, cols, gamma, count, quiet, cohesion_of, mu_of,
                                   move, moved, group_start[g], group_start[g + 1],
                                   group_start[g])
    n_moved = 0
    for g in range(n_g):
        for k in range(counts[g]):
            moved[n_moved] = moved[group_start[g] + k]
            n_moved += 1
    return n_moved
