"""Anderson acceleration (type II, Walker & Ni 2011) of the sweep map.

``_anderson_step`` on the whole problem, ``_island_anderson`` on one island.

Every ANDERSON_STRIDE sweeps, from the last ANDERSON_MEMORY differences, the new iterate is the
regularised least-squares extrapolation projected contact by contact on its cohesion-shifted
cone; a growing |f| clears the memory. docs/nlgs.md, "Anderson acceleration".
"""
import math
from collections import namedtuple

import numpy as np

from solver.jit import jit
from solver.local import project_cone

ANDERSON_MEMORY = 5
ANDERSON_STRIDE = 2
ANDERSON_REGULARISATION = 1e-12

# v is recomputed from r (v_free + M^-1 H r) after this many Anderson moves of v, and before a
# converged check is believed: the moves' rounding (~1e-13 of |v| each) never accumulates
ANDERSON_RESYNC = 32

# Anderson's safeguard restarts on a growing |f|; a cycle keeps |f|, and iterates may wander
# with |f| never growing twice in a row. A natural-map check that finds the error of one of the
# two checks before it, within ANDERSON_CYCLE, or a best error not improved for
# max(STALL_SWEEPS, half the sweeps), ends the acceleration for the rest of the solve: plain
# sweeps (docs/nlgs.md, "When Anderson stops").
ANDERSON_CYCLE = 1e-10
# The per-contact memory of the islands' Anderson steps (``_island_anderson``, m =
# ANDERSON_MEMORY): history (n_c, 2 m, 3) the dF then dG columns, prev (n_c, 2, 3) f and g of
# the previous call, gram (m, m) dF^T dF.
AndersonMemory = namedtuple("AndersonMemory", ["history", "prev", "gram"])


@jit(inline="always")
def _ring_position(state, m):
    """(columns this call will use, ring position of its new column, whether a call came
    before) from an Anderson state [stored columns, ring position, previous |f|^2, seen]."""
    count = int(state[0])
    if count < m:
        count += 1
    return count, int(state[1]), state[3] != 0.0


@jit(inline="always")
def _extrapolated(r, history, c, m, cols, gamma, count):
    """Contact c's g - dG gamma (three floats): r[c] minus the stored dG columns (history[c, m +
    cols[i]]) weighted by gamma."""
    x0 = r[c, 0]
    x1 = r[c, 1]
    x2 = r[c, 2]
    for i in range(count):
        col = m + cols[i]
        x0 -= gamma[i] * history[c, col, 0]
        x1 -= gamma[i] * history[c, col, 1]
        x2 -= gamma[i] * history[c, col, 2]
    return x0, x1, x2


@jit(inline="always")
def _anderson_coefficients(gram, cols, count, b, L, gamma):
    """gamma[:count] = (G + regularisation)^-1 b for G = gram[cols, cols] of the count stored
    columns, by Cholesky (L: (>= count, >= count) scratch). Returns 1 when solved, -1 when G is
    zero (nothing to fit), 0 when the regularised G is not positive definite."""
    trace = 0.0
    for i in range(count):
        trace += gram[cols[i], cols[i]]
    if not trace > 0.0:
        return -1
    for i in range(count):
        for l in range(i + 1):
            acc = gram[cols[i], cols[l]]
            if i == l:
                acc += ANDERSON_REGULARISATION * trace
            for t in range(l):
                acc -= L[i, t] * L[l, t]
            if i == l:
                if not acc > 0.0:
                    return 0
                L[i, i] = math.sqrt(acc)
            else:
                L[i, l] = acc / L[l, l]
    for i in range(count):
        acc = b[i]
        for t in range(i):
            acc -= L[i, t] * gamma[t]
        gamma[i] = acc / L[i, i]
    for i in range(count - 1, -1, -1):
        acc = gamma[i]
        for t in range(i + 1, count):
            acc -= L[t, i] * gamma[t]
        gamma[i] = acc / L[i, i]
    return 1


@jit
def _anderson_step(r, r_start, cohesion_of, mu_of, history, prev, gram, state, quiet, move,
                   moved, v, v_history, v_prev):
    """Anderson acceleration (type II, Walker & Ni 2011) of the sweeps seen as a fixed-point
    map g = G(x): with f = g - x the change over the last ANDERSON_STRIDE sweeps (x =
    ``r_start``, g = ``r``), dF and dG the last m = ANDERSON_MEMORY differences of f and of g
    between two calls, gamma = argmin |f - dF gamma| (normal equations, Tikhonov-regularised,
    Cholesky) and the new iterate x' = P_K(g - dG gamma), projected contact by contact on its
    cohesion-shifted cone. Safeguard: a call whose |f| grew against the previous one clears the
    memory and leaves r alone (the next iterates are plain sweeps until the memory fills again),
    so a nonsmooth turn (contacts changing status) costs no more than a restart. The convergence
    test is always made on g, right after a sweep.

    The body velocities follow without a pass over the contacts: v is affine in r (v = v_free +
    M^-1 H r), so the differences dV of v between two calls, kept beside dG, give v' = v - dV
    gamma, the velocities of g - dG gamma; only the contacts whose g - dG gamma the projection
    moves leave that move (P_K(x) - x) in ``move``, listed in ``moved`` (n_c,) int64, for the
    caller to scatter into v through M^-1 H (``_scatter_listed``; the other rows of ``move``
    are left as they were). r becomes x'.

    history : (n_c, 2 m, 3) float64, per contact the dF then the dG columns (a ring, so that
    a call reads each contact's history in one piece); prev : (n_c, 2, 3) f and g of the
    previous call; gram : (m, m) dF^T dF; state : (4,) float64 [stored columns, ring position
    of the next column, previous |f|^2, 1 once a call has been made]; quiet : (n_c,) int64,
    calls in a row at which the contact had no impulse before and after the sweeps: from m + 1
    on its stored columns and f, g are all zero and it moves nothing, so the call skips it
    without touching its history (zeroed once, when the count reaches m + 1; a contact may
    start at m + 1, its history being zero) -- the same iterates, at a fraction of the cost
    when most contacts are open; v : (n_rows, 6) the body velocities;
    v_history : (m, n_rows, 6) the dV columns (same ring); v_prev : (n_rows, 6) v at the
    previous call. Returns the number of contacts listed in ``moved`` when r was moved, else
    -1."""
    m = gram.shape[0]
    count, j, seen = _ring_position(state, m)
    cols = _ring_columns(j, count, m)
    dots = np.zeros(count)
    b = np.zeros(count)
    nf2 = _anderson_gather(r, r_start, history, prev, quiet, m, j, cols, count, 0, r.shape[0],
                           dots, b)
    gamma = _anderson_fit(state, gram, cols, count, j, seen, nf2, dots, b, v, v_history, v_prev)
    if gamma.shape[0] == 0:
        return -1
    return _anderson_move(r, history, m, cols, gamma, count, quiet, cohesion_of, mu_of, move,
                          moved, 0, r.shape[0], 0)


@jit(inline="always")
def _ring_columns(j, count, m):
    """Ring positions of the stored columns, newest (j) first."""
    cols = np.empty(count, dtype=np.int64)
    for i in range(count):
        cols[i] = (j - i) % m
    return cols


@jit(inline="always")
def _anderson_gather(r, r_start, history, prev, quiet, m, j, cols, count, lo, hi, dots, b):
    """``_anderson_step``'s pass over the contacts lo:hi: the quiet counts, the new column, f
    and g kept for the next call, and, added into dots and b (count,), the new column's products
    with the stored ones and the right-hand side dF^T f (wasted, and the new column
    overwritten by the next call, when this call turns out to be a restart). Returns their
    |f|^2."""
    nf2 = 0.0
    for c in range(lo, hi):
        if r[c, 0] == 0.0 and r[c, 1] == 0.0 and r[c, 2] == 0.0 and r_start[c, 0] == 0.0 and \
                r_start[c, 1] == 0.0 and r_start[c, 2] == 0.0:
            if quiet[c] <= m:
                quiet[c] += 1
                if quiet[c] > m:
                    # its columns zeroed once: from now on the calls leave its history alone
                    for col in range(2 * m):
                        for k in range(3):
                            history[c, col, k] = 0.0
        else:
            quiet[c] = 0
        if quiet[c] > m:
            continue
        g0 = r[c, 0]
        g1 = r[c, 1]
        g2 = r[c, 2]
        f0 = g0 - r_start[c, 0]
        f1 = g1 - r_start[c, 1]
        f2 = g2 - r_start[c, 2]
        nf2 += f0 * f0 + f1 * f1 + f2 * f2
        df0 = f0 - prev[c, 0, 0]
        df1 = f1 - prev[c, 0, 1]
        df2 = f2 - prev[c, 0, 2]
        history[c, j, 0] = df0
        history[c, j, 1] = df1
        history[c, j, 2] = df2
        history[c, m + j, 0] = g0 - prev[c, 1, 0]
        history[c, m + j, 1] = g1 - prev[c, 1, 1]
        history[c, m + j, 2] = g2 - prev[c, 1, 2]
        prev[c, 0, 0] = f0
        prev[c, 0, 1] = f1
        prev[c, 0, 2] = f2
        prev[c, 1, 0] = g0
        prev[c, 1, 1] = g1
        prev[c, 1, 2] = g2
        # the contact's three terms summed first: one update of each accumulator a contact
        # instead of three
        for i in range(count):
            col = cols[i]
            h0 = history[c, col, 0]
            h1 = history[c, col, 1]
            h2 = history[c, col, 2]
            dots[i] += df0 * h0 + df1 * h1 + df2 * h2
            b[i] += h0 * f0 + h1 * f1 + h2 * f2
    return nf2


@jit(inline="always")
def _anderson_fit(state, gram, cols, count, j, seen, nf2, dots, b, v, v_history, v_prev):
    """``_anderson_step``'s middle: the restart test, the velocity and Gram columns, gamma, and
    v moved to the velocities of g - dG gamma. Returns gamma (count,), or an empty array when r
    is to be left alone (a restart, the first call, nothing to fit)."""
    restart = seen and nf2 > state[2]
    state[2] = nf2
    state[3] = 1.0
    n_rows = v.shape[0]
    none = np.zeros(0)
    if restart or not seen:
        state[0] = 0
        v_prev[:, :] = v
        return none
    for row in range(n_rows):
        for k in range(6):
            v_history[j, row, k] = v[row, k] - v_prev[row, k]
            v_prev[row, k] = v[row, k]
    for i in range(count):
        gram[j, cols[i]] = dots[i]
        gram[cols[i], j] = dots[i]
    state[0] = count
    state[1] = (j + 1) % gram.shape[0]
    if nf2 == 0.0:
        return none
    gamma = np.empty(count)
    solved = _anderson_coefficients(gram, cols, count, b, np.zeros((count, count)), gamma)
    if solved < 0:
        return none
    if solved == 0:
        state[0] = 0
        return none
    for i in range(count):
        col = cols[i]
        gi = gamma[i]
        for row in range(n_rows):
            for k in range(6):
                v[row, k] -= gi * v_history[col, row, k]
    return gamma


@jit(inline="always")
def _anderson_move(r, history, m, cols, gamma, count, quiet, cohesion_of, mu_of, move, moved,
                   lo, hi, offset):
    """``_anderson_step``'s last pass, over the contacts lo:hi: r <- P_K(g - dG gamma); the
    contacts the projection moves are listed in moved[offset:] (their move in ``move``).
    Returns how many."""
    n_moved = 0
    for c in range(lo, hi):
        if quiet[c] > m:
            continue
        x0, x1, x2 = _extrapolated(r, history, c, m, cols, gamma, count)
        coh = cohesion_of[c]
        mu_c = mu_of[c]
        if math.sqrt(x1 * x1 + x2 * x2) <= mu_c * (x0 + coh) and x0 + coh >= 0.0:
            r[c, 0] = x0
            r[c, 1] = x1
            r[c, 2] = x2
            continue
        p0, p1, p2 = project_cone(x0 + coh, x1, x2, mu_c)
        p0 -= coh
        move[c, 0] = p0 - x0
        move[c, 1] = p1 - x1
        move[c, 2] = p2 - x2
        moved[offset + n_moved] = c
        n_moved += 1
        r[c, 0] = p0
        r[c, 1] = p1
        r[c, 2] = p2
    return n_moved


@jit(inline="always")
def _island_anderson(r, r_start, lo, hi, cohesion_of, mu_of, history, prev, gram, L, gamma,
                     rhs, cols, state):
    """``_anderson_step`` on the rows lo:hi alone, every sweep, without the velocity history
    (the caller resyncs the island's bodies, ``_island_resync``). state : (4,) float64 as
    there [stored columns, ring position, previous |f|^2, 1 once called], reset per island;
    L (m, m), gamma and rhs (m,) float64 and cols (m,) int64: scratch. Returns True when r
    was moved."""
    m = gram.shape[0]
    count, j, seen = _ring_position(state, m)
    nf2 = 0.0
    for c in range(lo, hi):
        for k in range(3):
            f = r[c, k] - r_start[c, k]
            nf2 += f * f
    restart = seen and nf2 > state[2]
    state[2] = nf2
    state[3] = 1.0
    if restart or not seen:
        state[0] = 0
        for c in range(lo, hi):
            for k in range(3):
                prev[c, 0, k] = r[c, k] - r_start[c, k]
                prev[c, 1, k] = r[c, k]
        return False
    # ring positions of the stored columns, newest (j) first
    for i in range(count):
        cols[i] = j - i if j >= i else j - i + m
    # the new column and its products with the stored ones
    for c in range(lo, hi):
        for k in range(3):
            g = r[c, k]
            f = g - r_start[c, k]
            history[c, j, k] = f - prev[c, 0, k]
            history[c, m + j, k] = g - prev[c, 1, k]
            prev[c, 0, k] = f
            prev[c, 1, k] = g
    for i in range(count):
        col = cols[i]
        dot = 0.0
        b = 0.0
        for c in range(lo, hi):
            for k in range(3):
                h = history[c, col, k]
                dot += history[c, j, k] * h
                b += h * prev[c, 0, k]
        gram[j, col] = dot
        gram[col, j] = dot
        rhs[i] = b
    state[0] = count
    state[1] = (j + 1) % m
    if nf2 == 0.0:
        return False
    solved = _anderson_coefficients(gram, cols, count, rhs, L, gamma)
    if solved < 0:
        return False
    if solved == 0:
        state[0] = 0
        return False
    for c in range(lo, hi):
        x0, x1, x2 = _extrapolated(r, history, c, m, cols, gamma, count)
        coh = cohesion_of[c]
        p0, p1, p2 = project_cone(x0 + coh, x1, x2, mu_of[c])
        r[c, 0] = p0 - coh
        r[c, 1] = p1
        r[c, 2] = p2
    return True
