"""Why plain NSGS stalls on FCLIB's RockPile_tob1.dat and what gets it out (issue 4), measured.

    .venv/bin/python bench/diagnose_rockpile.py [--sweeps 20000] [--stride 1000]

1. Sweeps at relaxation 1 and 0.8 from zero (``solve_nlgs_assembled`` one sweep at a time, no
   adaptation, open contacts never skipped): every ``--stride`` sweeps the CONTRACT's error,
   the contact statuses (open, stick inside the cone, on its boundary) and the status changes
   in the stride; at the end the share of |F|^2 carried by the worst contacts, their status
   changes, and the closest return of r over the last 200 sweeps (a cycle of period p would
   give |r_k - r_{k-p}| ~ 0). 2026-12-17: at 1.0 the error wanders between 2e-4 and 3e-3 from
   sweep 500 on, ~2,000 status changes per 1,000 sweeps (the six worst contacts change status
   every ~3 sweeps), the ten worst contacts carry 99.9% of |F|^2 (two clusters), and no period
   below 200 returns closer than 3e-4 relative (a churn, not a cycle); at 0.8 the changes die
   out (1,295, 185, 22, 7, ... per 1,000 sweeps) and the error passes 1e-4 near sweep 2,000.
2. From the relaxation-1 iterate after ``pre`` sweeps: relaxation 0.9 / 0.8 / 0.6 alone, and
   with the reactions of the worst contacts and their W neighbours zeroed first (what
   ``solver.nlgs._recover_stall`` does): sweeps to 1e-4 (cap 20,000, checked every 50).
   2026-12-17: from sweep 500, 1,027, 3,000 or 10,000 no relaxation alone reaches 1e-4 in
   20,000 sweeps; from 1,027 and 10,000, zeroing the worst 10 contacts and their neighbours
   (17-43 contacts) then 0.8 reaches it in 150-1,650 sweeps, zeroing only the worst cluster
   (7 contacts) does not; from 500 neither does (42-45 contacts zeroed): the rescue is not
   certain, hence the escalation of ``_recover_stall`` (more contacts zeroed each time).
Counts and errors only (they do not depend on the machine's load).
"""
import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from solver.fclib import block_rows, read_problem  # noqa: E402
from solver.local import natural_map_residual  # noqa: E402
from solver.nlgs import assembled_natural_map_error, solve_nlgs_assembled  # noqa: E402

DATA = Path("/work/shared/data/fclib/RockPile_tob1.dat")


def statuses(r, mu):
    status = np.zeros(mu.size, dtype=np.int64)  # 0 open, 1 stick, 2 cone boundary
    closed = r[:, 0] > 0.0
    status[closed] = 1
    status[closed & (np.hypot(r[:, 1], r[:, 2]) >= mu * r[:, 0] * (1 - 1e-9))] = 2
    return status


def contact_residuals(W, q, mu, r):
    u = (W @ r.ravel() + q.ravel()).reshape(-1, 3)
    return np.array([np.sum(np.square(natural_map_residual(*r[c], *u[c], mu[c])))
                     for c in range(mu.size)])


def fixed(form, r, omega, tol, sweeps, check):
    """Plain sweeps at a fixed relaxation (no stall handling: chunks below RECOVERY_SWEEPS)."""
    row_ptr, block_col, blocks, q, mu = form
    done = 0
    while done < sweeps:
        step = min(check, sweeps - done)
        solve_nlgs_assembled(row_ptr, block_col, blocks, q, mu, r, 0.0, step, omega, 1, 0,
                             step, 0, True)
        done += step
        if assembled_natural_map_error(row_ptr, block_col, blocks, q, mu, r) <= tol:
            return done
    return None


def part1(form, W, omega, sweeps, stride):
    row_ptr, block_col, blocks, q, mu = form
    r = np.zeros_like(q)
    before = statuses(r, mu)
    changes = np.zeros(mu.size, dtype=np.int64)
    changed = 0
    last = []
    print(f"relaxation {omega}")
    for k in range(1, sweeps + 1):
        solve_nlgs_assembled(row_ptr, block_col, blocks, q, mu, r, 0.0, 1, omega, 1, 0, 1000000,
                             0, False)
        now = statuses(r, mu)
        flip = now != before
        changes += flip
        changed += flip.sum()
        before = now
        if k % stride == 0:
            error = assembled_natural_map_error(row_ptr, block_col, blocks, q, mu, r)
            print(f"  sweep {k:6d} error {error:.3e} open {np.sum(now == 0)} stick "
                  f"{np.sum(now == 1)} boundary {np.sum(now == 2)} status changes {changed}")
            changed = 0
        if k > sweeps - 201:
            last.append(r.copy())
    f2 = contact_residuals(W, q, mu, r)
    order = np.argsort(-f2)
    shares = [f"{np.sum(f2[order[:m]]) / f2.sum():.4f}" for m in (1, 5, 10, 20)]
    print(f"  share of |F|^2 on the worst 1, 5, 10, 20 contacts: {', '.join(shares)}")
    print(f"  worst 10 contacts {order[:10].tolist()}, their status changes "
          f"{changes[order[:10]].tolist()}")
    last = np.array(last)
    scale = np.linalg.norm(last[-1])
    returns = [np.linalg.norm(last[-1] - last[-1 - p]) / scale for p in range(1, 200)]
    p = int(np.argmin(returns)) + 1
    print(f"  |r_k - r_(k-1)| / |r| = {returns[0]:.2e}; closest return over periods 1-199: "
          f"p = {p}, {returns[p - 1]:.2e}")


def part2(form, W, pres):
    row_ptr, block_col, blocks, q, mu = form
    neighbours = [block_col[row_ptr[c]:row_ptr[c + 1]] for c in range(mu.size)]
    for pre in pres:
        start = np.zeros_like(q)
        fixed(form, start, 1.0, 0.0, pre, pre)
        order = np.argsort(-contact_residuals(W, q, mu, start))
        for worst in (0, 5, 10):
            reset = np.unique(np.concatenate([neighbours[c] for c in order[:worst]])) \
                if worst else np.zeros(0, dtype=np.int64)
            for omega in (0.9, 0.8, 0.6):
                r = start.copy()
                r[reset] = 0.0
                done = fixed(form, r, omega, 1e-4, 20000, 50)
                print(f"  from sweep {pre:5d}, {reset.size:2d} contacts zeroed, relaxation "
                      f"{omega}: {done if done else 'not'} sweeps to 1e-4")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sweeps", type=int, default=20000)
    parser.add_argument("--stride", type=int, default=1000)
    parser.add_argument("--pre", default="500,1027,10000")
    args = parser.parse_args()
    local = read_problem(DATA)
    row_ptr, block_col, blocks = block_rows(local.W)
    form = (row_ptr, block_col, blocks, np.ascontiguousarray(local.q),
            np.ascontiguousarray(local.mu))
    for omega in (1.0, 0.8):
        part1(form, local.W, omega, args.sweeps, args.stride)
    part2(form, local.W, [int(p) for p in args.pre.split(",")])


if __name__ == "__main__":
    main()
