"""One Gauss-Seidel sweep of the matrix-free rows, the contact update and the sweep orders.

Moreau (1994), Jean (1999): for each contact the local velocity u_c is gathered from the body
velocities, the 3x3 problem u = W_cc r' + q' is solved exactly
(``solver.local.solve_local_coulomb``), r' = r + cohesion e_N is relaxed and stored, and the
change is scattered back into v.
"""
import warnings

import numpy as np
from numba.core.errors import NumbaPerformanceWarning

from solver.jit import jit
from solver.local import Block, project_cone, solve_local_coulomb
from solver.nlgs.options import ORDER_BACKWARD, ORDER_SHUFFLED, ORDER_SYMMETRIC
from solver.nlgs.rows import (ROW_COHESION, ROW_MU, ROW_SINGULAR, ROW_W, _row_normal_velocity,
                              _row_scatter, _row_velocity, _w_block)
from solver.nlgs.norms import _maxm_accumulate


@jit
def _next_order(order, sweep, ordering):
    n_c = order.shape[0]
    if ordering == ORDER_SYMMETRIC:
        if sweep % 2 == 0:
            for i in range(n_c):
                order[i] = i
        else:
            for i in range(n_c):
                order[i] = n_c - 1 - i
    elif ordering == ORDER_BACKWARD:
        if sweep == 0:
            for i in range(n_c):
                order[i] = n_c - 1 - i
    elif ordering == ORDER_SHUFFLED:
        for i in range(n_c - 1, 0, -1):
            j = np.random.randint(0, i + 1)
            order[i], order[j] = order[j], order[i]


@jit(inline="always")
def _update_contact(table, base, singular_c, c, q0, q1, q2, mu_c, coh, r, relaxation):
    """Solve contact c's local problem u = W_cc r' + q' and store r; return dr (three floats).

    table[c, base : base + 12] : the six entries of W_cc then of its (pseudo-)inverse;
    (q0, q1, q2) : the current local velocity u_c, from which this contact's own part is removed.
    """
    w00, w01, w02, w11, w12, w22 = _w_block(table, c, base)
    o0 = r[c, 0] + coh
    o1 = r[c, 1]
    o2 = r[c, 2]
    l0 = q0 - (w00 * o0 + w01 * o1 + w02 * o2)
    l1 = q1 - (w01 * o0 + w11 * o1 + w12 * o2)
    l2 = q2 - (w02 * o0 + w12 * o1 + w22 * o2)
    n0, n1, n2 = solve_local_coulomb(Block(w00, w01, w02, w11, w12, w22),
                                     Block(table[c, base + 6], table[c, base + 7],
                                           table[c, base + 8], table[c, base + 9],
                                           table[c, base + 10], table[c, base + 11]),
                                     singular_c, l0, l1, l2, mu_c, o0, o1, o2)
    if relaxation != 1.0:
        n0, n1, n2 = project_cone(relaxation * n0 + (1.0 - relaxation) * o0,
                                  relaxation * n1 + (1.0 - relaxation) * o1,
                                  relaxation * n2 + (1.0 - relaxation) * o2, mu_c)
    r[c, 0] = n0 - coh
    r[c, 1] = n1
    r[c, 2] = n2
    return n0 - o0, n1 - o1, n2 - o2


# ``_sweep`` is compiled with parallel=True for the code it gives, with no parallel loop
warnings.filterwarnings("ignore", message=r"\s*The keyword argument 'parallel=True' was specified",
                        category=NumbaPerformanceWarning)

IDLE_SWEEPS = 2
IDLE_VISIT = 4


@jit(parallel=True)
def _sweep(order, point, rows, bodies, v, ia, ib, none, r, relaxation, idle, sweep, skip_open,
           maxm, acc):
    """``_sweep_body``, compiled once as a function of its own (the global loop's sweep).

    ``parallel=True`` without a parallel loop (no thread is used): numba's parallel pipeline
    compiles this loop to faster code for the same iterates (measured: docs/nlgs.md, Parallel
    sweeps, One thread)."""
    return _sweep_body(order, point, rows, bodies, v, ia, ib, none, r, relaxation, idle, sweep,
                       skip_open, maxm, acc)


@jit(inline="always")
def _sweep_body(order, point, rows, bodies, v, ia, ib, none, r, relaxation, idle, sweep,
                skip_open, maxm, acc):
    """One Gauss-Seidel sweep over the contacts in ``order``; returns (sum |dr|^2, sum |r'|^2,
    local solves done), r' = r + cohesion e_N. With ``maxm`` the 'Maxm' sums are accumulated into ``acc``.

    A contact open (r = 0) at its last IDLE_SWEEPS visits is visited only every IDLE_VISIT-th
    sweep (staggered by contact index): such contacts are most of the cost of a sweep in a loose
    pile and rarely close; the convergence test covers every contact, so nothing is lost but
    delay. ``idle`` : (n_c,) int64, visits since the contact last carried an impulse.
    """
    sum_dr = 0.0
    sum_r = 0.0
    updates = 0
    for idx in range(order.shape[0]):
        c = order[idx]
        if skip_open and idle[c] >= IDLE_SWEEPS and (sweep + c) % IDLE_VISIT != 0:
            continue
        a = ia[c]
        b = ib[c]
        coh = rows[c, ROW_COHESION]
        if coh == 0.0 and r[c, 0] == 0.0 and r[c, 1] == 0.0 and r[c, 2] == 0.0 and \
                _row_normal_velocity(point, rows, c, v, a, b) >= 0.0:
            # no impulse and separating: the local solve would return r = 0 (take-off), so
            # nothing changes but the idle count (the common case of a loose sample)
            updates += 1
            idle[c] += 1
            continue
        u0, u1, u2 = _row_velocity(point, rows, c, v, a, b)
        was_open = r[c, 0] + coh == 0.0
        d0, d1, d2 = _update_contact(rows, ROW_W, rows[c, ROW_SINGULAR] != 0.0, c, u0, u1, u2,
                                     rows[c, ROW_MU], coh, r, relaxation)
        updates += 1
        if was_open and r[c, 0] + coh == 0.0:
            idle[c] += 1
        else:
            idle[c] = 0
        if d0 != 0.0 or d1 != 0.0 or d2 != 0.0:
            _row_scatter(point, rows, c, bodies, v, a, b, none, d0, d1, d2)
        sum_dr += d0 * d0 + d1 * d1 + d2 * d2
        # the change relative to r' = r + coh e_N, the impulse the law is on: a bonded contact at
        # rest has r = 0 up to rounding, and the change relative to r alone is that of noise
        s0 = r[c, 0] + coh
        sum_r += s0 * s0 + r[c, 1] * r[c, 1] + r[c, 2] * r[c, 2]
        if maxm:
            _maxm_accumulate(rows, c, ROW_W, d0, d1, d2, r[c, 0], r[c, 1], r[c, 2], acc)
    return sum_dr, sum_r, updates


@jit
def idle_count(idle):
    count = 0
    for c in range(idle.shape[0]):
        if idle[c] >= IDLE_SWEEPS:
            count += 1
    return count
