"""The matrix-free driver ``solve_nlgs``: NLGS through body velocities.

With its accelerations (NNCG, Anderson), drift extrapolation, islands and Newton steps.

See the package docstring (``solver.nlgs``) for the notation and docs/nlgs.md for the
algorithms and their measurements.
"""
import numpy as np

from solver.jit import jit
from solver.nlgs.options import (ACCELERATION_ANDERSON, ACCELERATION_NNCG, ACCELERATION_NONE,
                                 NORM_MAXM, NORM_NATURAL, ORDER_PERMUTED, ORDER_SHUFFLED)
from solver.nlgs.rows import (BODY_WIDTH, POINT_WIDTH, ROW_COHESION, ROW_MU, ContactRows,
                              _generic_rows, _point_rows, _resync, _rigid_body_table,
                              _scatter_all, _scatter_listed, _touched_bodies)
from solver.nlgs.norms import MAXM_WIDTH, _relative_error, _rows_natural_map_sums
from solver.nlgs.sweep import _next_order, _sweep
from solver.nlgs.momentum import _momentum_step
from solver.nlgs.anderson import (ANDERSON_CYCLE, ANDERSON_MEMORY, ANDERSON_RESYNC,
                                  ANDERSON_STRIDE, AndersonMemory, _anderson_step)
from solver.nlgs.drift import DRIFT_STRIDE, _drift_step
from solver.nlgs.schedule import (STALL_SWEEPS, _adapt_relaxation, _change_stop, _check_due,
                                  _check_interval, _predicted_interval)
from solver.nlgs.newton import (NEWTON_STALL_ITERATIONS, NEWTON_STALL_MAX, NEWTON_STALL_SWEEPS,
                                _stall_newton)
from solver.nlgs.islands import ISLAND_LARGEST, _contact_islands, _island_order, _solve_islands
from solver.nlgs.parallel import (_anderson_step_grouped, _grouped_natural_map_sums,
                                  _sweep_phases, chunk_bounds, group_bounds)


@jit(inline="always")
def _sums(partitioned, group_start, scratch, point, rows, v, ia, ib, r):
    """The natural-map sums (``_rows_natural_map_sums``): by groups in parallel on a partition."""
    if partitioned:
        return _grouped_natural_map_sums(group_start, point, rows, v, ia, ib, r, scratch)
    return _rows_natural_map_sums(point, rows, v, ia, ib, r)


@jit
def solve_nlgs(body_a, body_b, Ha, Hb, inv_mass, v, w, mu, cohesion, r, tol, max_sweeps, options,
               stats=None, partition=None):
    """Matrix-free NLGS through body velocities (see the module docstring).

    body_a, body_b : (n_c,) int64, body index or -1 (no body).
    Ha, Hb : (n_c, 6, 3) float64, generalised impulse per unit local impulse, on a / on b.
    inv_mass : (n_b, 6, 6) float64, kg^-1 and (kg m^2)^-1, world frame.
    v : (n_b, 6) float64, m/s and rad/s; IN v_free, OUT v_free + M^-1 H r.
    w : (n_c, 3) float64, m/s. mu : (n_c,) float64. cohesion : (n_c,) float64, N s, >= 0.
    r : (n_c, 3) float64, N s; IN warm start, OUT solution.
    tol : float; max_sweeps : int;
    options : ``SolveOptions`` (``solver.nlgs.options.solve_options``), of fields
    relaxation : float in (0, 2];
    norm_kind : 0 'quad' (relative change of r over a sweep), 1 natural-map error (CONTRACT),
    2 LMGC90's 'Maxm' (``_maxm_error``: largest |W_cc dr_c| against the mean |W_cc r_c|, and
    the same weighted by |r_c|; severe where 'quad' lets one bad contact hide among many).
    ordering : 0 forward, 1 symmetric, 2 shuffled, 3 backward, 4 forward over one random
    permutation fixed for the solve (seeded by ``seed``; the rows are stored in that order, so
    the sweep keeps reading memory in sequence); check_every : sweeps between
    natural-map evaluations (norm_kind 1), 0 = adaptive (``_check_interval``,
    ``_predicted_interval``, ``_check_due``); seed : of the
    shuffle; skip_open : visit contacts open at their last visits only every IDLE_VISIT-th
    sweep (``_sweep``); acceleration : 0 none, 1 nonsmooth nonlinear conjugate gradient
    momentum between sweeps (``_momentum_step``), 2 Anderson acceleration every
    ANDERSON_STRIDE sweeps (``_anderson_step``); point_form : use the compact point-contact
    rows when every contact is a point contact between rigid bodies (``_point_rows``,
    ``_rigid_bodies``; the same iterates up to rounding, 2.7x less memory per contact);
    extrapolate : every DRIFT_STRIDE sweeps, jump
    a steady drift of r to its next contact-status change (``_drift_step``; never within the
    last DRIFT_STRIDE sweeps of ``max_sweeps``); islands : with norm_kind 1 and Anderson
    acceleration, solve each island of the contact graph alone when there are several and
    none holds over ISLAND_LARGEST of the contacts (``_solve_islands``: each island checked
    after each sweep whose change is small and at least every ISLAND_CHECK_EVERY sweeps, up to
    ``max_sweeps`` each, hyperstatic ones by Newton steps first; each island is swept forward
    over its rows in the solve's permutation, so orderings 1-3, check_every and extrapolate do
    not apply there).
    stats : None, or (>= 2,) int64 receiving [local solves done, natural-map evaluations] and,
    if it has a third entry, the drift jumps made.
    partition : None, or (n_c,) int64 keys ``phase * TASK_STRIDE + task``
    (``solver.nlgs.parallel``): the sweep runs the phases in order and the tasks of a phase in
    parallel, each forward over its contacts (in the permutation's order); the contacts of two
    tasks of one phase must share no body (``check_partition``). Orderings 1-3 and islands do
    not apply then.
    Returns (sweeps done, final error in the chosen norm); on islands the sweeps are the most
    any island took.
    """
    (relaxation, norm_kind, ordering, check_every, seed, skip_open, acceleration, point_form,
     extrapolate, islands) = options
    n_c = Ha.shape[0]
    if n_c == 0:
        return 0, 0.0
    # the solve's body rows: the touched bodies alone, in ascending order
    touched, slot_a, slot_b = _touched_bodies(body_a, body_b, inv_mass.shape[0])
    n_b = touched.shape[0]
    point = False
    if ordering == ORDER_PERMUTED:
        # the rows themselves are built permuted: the sweep still reads memory in sequence
        np.random.seed(seed)
        permutation = np.random.permutation(n_c)
    else:
        permutation = np.arange(n_c)
    group_start = np.zeros(0, dtype=np.int64)
    phase_start = np.zeros(0, dtype=np.int64)
    if partition is not None:
        keys = partition[permutation]
        by_key = np.argsort(keys, kind="mergesort")
        permutation = permutation[by_key]
        group_start, phase_start = group_bounds(keys[by_key])
    partitioned = group_start.shape[0] > 0
    island_start = np.zeros(0, dtype=np.int64)
    if islands and not partitioned and norm_kind == NORM_NATURAL and \
            acceleration == ACCELERATION_ANDERSON and n_c > 1:
        label, n_islands = _contact_islands(slot_a, slot_b, n_b)
        if n_islands > 1:
            grouped, start = _island_order(permutation, label, n_islands)
            largest = 0
            for k in range(n_islands):
                largest = max(largest, start[k + 1] - start[k])
            if largest <= ISLAND_LARGEST * n_c:
                permutation = grouped
                island_start = start
    bodies = np.zeros((0, BODY_WIDTH))
    rows = np.zeros((0, POINT_WIDTH))
    rigid = False
    if point_form:
        bodies, rigid = _rigid_body_table(inv_mass, touched)
        if rigid:
            rows, point = _point_rows(slot_a, slot_b, Ha, Hb, bodies, w, mu, cohesion,
                                      permutation)
    if point:
        # the massless row n_b of v_work stands for "no body": the sweep never branches on it
        none = n_b
    else:
        none = -1
        rows = _generic_rows(body_a, body_b, Ha, Hb, inv_mass, w, mu, cohesion, permutation,
                             rigid)
    v_work = np.zeros((n_b + 1, 6))
    for s in range(n_b):
        v_work[s] = v[touched[s]]
    ia = np.empty(n_c, dtype=np.int64)
    ib = np.empty(n_c, dtype=np.int64)
    r_work = np.empty((n_c, 3))
    # a cold start under the adaptive schedule: the early checks wait for a small change
    gated = check_every == 0
    for p in range(n_c):
        c = permutation[p]
        ia[p] = slot_a[c] if slot_a[c] >= 0 else none
        ib[p] = slot_b[c] if slot_b[c] >= 0 else none
        r_work[p] = r[c]
        if r[c, 0] != 0.0 or r[c, 1] != 0.0 or r[c, 2] != 0.0:
            gated = False
    sum_q = 0.0
    if norm_kind == NORM_NATURAL:
        zero = np.zeros((n_c, 3))
        sum_q = _rows_natural_map_sums(point, rows, v_work, ia, ib, zero)[1]
    # v_free, kept for Anderson's resyncs (``_resync``) alone: a step of a large sample
    # allocates nothing it does not use
    stall_newton = NEWTON_STALL_SWEEPS if norm_kind == NORM_NATURAL and 1 < n_c <= NEWTON_STALL_MAX \
        else max_sweeps + 1
    v_start = v_work.copy() if acceleration == ACCELERATION_ANDERSON or stall_newton <= max_sweeps \
        else np.zeros((0, 6))
    _scatter_all(point, rows, bodies, v_work, ia, ib, none, r_work)
    if ordering == ORDER_SHUFFLED:
        np.random.seed(seed)
    order = np.arange(n_c)
    idle = np.zeros(n_c, dtype=np.int64)
    acc = np.zeros(MAXM_WIDTH)
    n_groups = max(group_start.shape[0] - 1, 0)
    group_acc = np.zeros((n_groups, MAXM_WIDTH))
    group_sums = np.zeros((n_groups, 3))
    # the sums and Anderson's passes by chunks of rows on a partition of several tasks; on one
    # task one chunk (the serial order of summation: the serial solve's iterates)
    chunk_start = np.zeros(0, dtype=np.int64)
    if n_groups > 1:
        chunk_start = chunk_bounds(n_c)
    elif n_groups == 1:
        chunk_start = np.array([0, n_c], dtype=np.int64)
    n_chunks = max(chunk_start.shape[0] - 1, 0)
    check_sums = np.zeros((n_chunks, 3))
    aa_scratch = np.zeros((n_chunks, 2 * ANDERSON_MEMORY + 1))
    aa_counts = np.zeros(n_chunks, dtype=np.int64)
    error = np.inf
    sweeps = 0
    updates = 0
    checks = 0
    next_check = _check_interval(check_every, 0)
    best = np.inf
    best_sweep = 0
    accelerated = acceleration == ACCELERATION_NNCG or acceleration == ACCELERATION_ANDERSON
    r_start = r_work.copy() if accelerated else np.zeros((0, 3))
    move = np.zeros((n_c if accelerated or extrapolate else 0, 3))
    if acceleration == ACCELERATION_NNCG:
        direction = np.zeros((n_c, 3))
    else:
        direction = np.zeros((0, 3))
    m_aa = ANDERSON_MEMORY if acceleration == ACCELERATION_ANDERSON else 0
    history = np.zeros((n_c if m_aa else 0, 2 * m_aa, 3))
    prev = np.zeros((n_c if m_aa else 0, 2, 3))
    gram = np.zeros((m_aa, m_aa))
    aa_state = np.zeros(4)
    # every contact starts quiet (its history and f, g all zero): one without impulse before and
    # after the first sweeps is never read or written by the calls until it takes some
    quiet = np.full(n_c if m_aa else 0, m_aa + 1, dtype=np.int64)
    moved = np.empty(n_c if m_aa else 0, dtype=np.int64)
    v_history = np.zeros((m_aa, n_b + 1 if m_aa else 0, 6))
    v_prev = np.zeros((n_b + 1 if m_aa else 0, 6))
    mu_work = rows[:, ROW_MU].copy()
    cohesion_work = rows[:, ROW_COHESION].copy()
    change_before = 0.0
    snaps = np.zeros((2 if extrapolate else 0, n_c, 3))
    drift_state = np.zeros(1)
    jumps = 0
    last_error = np.inf
    error_before = np.inf
    aa_best = np.inf
    aa_best_sweep = 0
    last_check = 0
    # Anderson moves of v since it was last recomputed from r
    unsynced = 0
    if island_start.shape[0] > 0:
        sweeps, updates, checks = _solve_islands(
            island_start, ContactRows(point, rows, bodies, ia, ib, none), v_work, v_start,
            r_work, r_start, relaxation, idle, skip_open, tol, max_sweeps, sum_q, cohesion_work,
            mu_work, AndersonMemory(history, prev, gram))
        sum_f, sum_u, sum_rr = _rows_natural_map_sums(point, rows, v_work, ia, ib, r_work)
        checks += 1
        error = _relative_error(sum_f, sum_q, sum_u, sum_rr)
        max_sweeps = 0      # the islands are solved: the global loop below is skipped
    while sweeps < max_sweeps:
        if not partitioned:
            _next_order(order, sweeps, ordering)
        if acceleration == ACCELERATION_NNCG or (acceleration == ACCELERATION_ANDERSON and
                                                 sweeps % ANDERSON_STRIDE == 0):
            r_start[:] = r_work
        acc[:] = 0.0
        if partitioned:
            sum_dr, sum_r, done = _sweep_phases(phase_start, group_start, order, point, rows,
                                                bodies, v_work, ia, ib, none, r_work, relaxation,
                                                idle, sweeps, skip_open, norm_kind == NORM_MAXM,
                                                acc, group_acc, group_sums)
        else:
            sum_dr, sum_r, done = _sweep(order, point, rows, bodies, v_work, ia, ib, none,
                                         r_work, relaxation, idle, sweeps, skip_open,
                                         norm_kind == NORM_MAXM, acc)
        updates += done
        sweeps += 1
        if norm_kind != NORM_NATURAL:
            # skipped contacts have not been looked at this sweep: confirm with all of them
            error, stop = _change_stop(norm_kind, sum_dr, sum_r, acc, idle, tol,
                                       sweeps == max_sweeps)
            if stop:
                break
        elif _check_due(gated, sweeps, next_check, sum_dr, sum_r, tol) or sweeps == max_sweeps:
            sum_f, sum_u, sum_rr = _sums(partitioned, chunk_start, check_sums, point, rows, v_work,
                                         ia, ib, r_work)
            checks += 1
            error = _relative_error(sum_f, sum_q, sum_u, sum_rr)
            if error <= tol and unsynced:
                _resync(point, rows, bodies, v_work, v_start, ia, ib, none, r_work)
                unsynced = 0
                sum_f, sum_u, sum_rr = _sums(partitioned, chunk_start, check_sums, point, rows,
                                             v_work, ia, ib, r_work)
                error = _relative_error(sum_f, sum_q, sum_u, sum_rr)
            if error <= tol:
                break
            if sweeps >= stall_newton:
                # a small problem whose sweeps stall: Newton steps on it whole (``_stall_newton``)
                stall_newton = 2 * sweeps
                if unsynced:
                    _resync(point, rows, bodies, v_work, v_start, ia, ib, none, r_work)
                    unsynced = 0
                iterations, evaluations, met, kept, sum_u, sum_rr = _stall_newton(
                    ContactRows(point, rows, bodies, ia, ib, none), v_work, v_start, r_work, 0,
                    n_c, tol * tol, sum_q, 0.0, 0.0,
                    min(NEWTON_STALL_ITERATIONS, max_sweeps - sweeps), sum_f)
                updates += iterations * n_c
                checks += evaluations + 1
                if kept:
                    # (else r and v are as the sweeps left them: the solve goes on unchanged)
                    sweeps += iterations
                    sum_f, sum_u, sum_rr = _sums(partitioned, chunk_start, check_sums, point,
                                                 rows, v_work, ia, ib, r_work)
                    error = _relative_error(sum_f, sum_q, sum_u, sum_rr)
                    if error <= tol or sweeps >= max_sweeps:
                        break
                    # the accelerations restart from Newton's iterate
                    aa_state[0] = 0.0
                    aa_state[3] = 0.0
                    quiet[:] = 0
                    direction[:] = 0.0
                    change_before = 0.0
            if error < aa_best:
                aa_best = error
                aa_best_sweep = sweeps
            if acceleration == ACCELERATION_ANDERSON and (
                    min(abs(error - last_error), abs(error - error_before)) <=
                    ANDERSON_CYCLE * error or
                    sweeps - aa_best_sweep > max(STALL_SWEEPS, sweeps // 2)):
                # the sweeps and Anderson's steps closed a cycle, or stall: plain sweeps
                acceleration = ACCELERATION_NONE
                if unsynced:
                    _resync(point, rows, bodies, v_work, v_start, ia, ib, none, r_work)
                    unsynced = 0
            if acceleration != ACCELERATION_ANDERSON:
                # with Anderson the relaxation stays: a new omega is a new sweep map, whose
                # iterates the stored differences no longer describe (``_adapt_relaxation``)
                best, best_sweep, relaxation = _adapt_relaxation(error, sweeps, best,
                                                                 best_sweep, relaxation)
            next_check = sweeps + _predicted_interval(check_every, sweeps, error, last_error,
                                                      last_check, tol, gated)
            error_before = last_error
            last_error = error
            last_check = sweeps
        if acceleration == ACCELERATION_NNCG and sweeps < max_sweeps:
            change_before = _momentum_step(r_work, r_start, direction, change_before, move)
            _scatter_all(point, rows, bodies, v_work, ia, ib, none, move)
        elif acceleration == ACCELERATION_ANDERSON and sweeps < max_sweeps and \
                sweeps % ANDERSON_STRIDE == 0:
            if partitioned:
                n_moved = _anderson_step_grouped(chunk_start, r_work, r_start, cohesion_work,
                                                 mu_work, history, prev, gram, aa_state, quiet,
                                                 move, moved, v_work, v_history, v_prev,
                                                 aa_scratch, aa_counts)
            else:
                n_moved = _anderson_step(r_work, r_start, cohesion_work, mu_work, history, prev,
                                         gram, aa_state, quiet, move, moved, v_work, v_history,
                                         v_prev)
            if n_moved >= 0:
                _scatter_listed(point, rows, bodies, v_work, ia, ib, none, move, moved, n_moved)
                unsynced += 1
                if unsynced >= ANDERSON_RESYNC:
                    _resync(point, rows, bodies, v_work, v_start, ia, ib, none, r_work)
                    unsynced = 0
        if extrapolate and sweeps % DRIFT_STRIDE == 0 and sweeps + DRIFT_STRIDE <= max_sweeps:
            if _drift_step(r_work, cohesion_work, mu_work, snaps, drift_state, move):
                _scatter_all(point, rows, bodies, v_work, ia, ib, none, move)
                jumps += 1
                idle[:] = 0
                # the accelerations restart from the new iterate
                aa_state[0] = 0.0
                aa_state[3] = 0.0
                quiet[:] = 0
                direction[:] = 0.0
                change_before = 0.0
    if unsynced:
        _resync(point, rows, bodies, v_work, v_start, ia, ib, none, r_work)
        if norm_kind == NORM_NATURAL:
            sum_f, sum_u, sum_rr = _sums(partitioned, chunk_start, check_sums, point, rows, v_work,
                                         ia, ib, r_work)
            error = _relative_error(sum_f, sum_q, sum_u, sum_rr)
    for s in range(n_b):
        v[touched[s]] = v_work[s]
    r[permutation] = r_work
    if stats is not None:
        stats[0] = updates
        stats[1] = checks
        if stats.shape[0] > 2:
            stats[2] = jumps
    return sweeps, error
