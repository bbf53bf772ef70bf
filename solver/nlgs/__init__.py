"""Nonlinear Gauss-Seidel (NLGS / NSGS) on Signorini + Coulomb + cohesion, per contact point.

Moreau (1994), Jean (1999): sweep the contacts one by one; for each, the local velocity is
``u_c = Ha[c].T v[a] + Hb[c].T v[b] + w[c]`` (body velocities hold the effect of every other
contact), the 3x3 local problem with Delassus block ``W_cc`` is solved exactly
(``solver.local.solve_local_coulomb``) and the impulse change is scattered back into the two
bodies' velocities through ``M^-1 H`` (precomputed per contact, or for point contacts between
rigid bodies applied as the bodies' inverse masses at the lever arms). No global matrix is built.
docs/nlgs.md says what the algorithms do and why, with their measurements.

Notation (code -> paper / FCLIB):

| code | symbol | meaning |
|---|---|---|
| ``r`` (n_c, 3) | r | impulse on body b at the contact, N s, local frame (n, t1, t2) |
| ``w`` (n_c, 3) | w | velocity offset (gap / restitution terms), m/s |
| ``v`` (n_b, 6) | v | generalised velocity, world frame (vx, vy, vz, wx, wy, wz) |
| ``Ha, Hb`` (n_c, 6, 3) | H | maps r to generalised impulses on a / b; u = H^T v + w |
| ``inv_mass`` (n_b, 6, 6) | M^-1 | zero rows/columns for blocked or driven dofs |
| ``W_cc`` | W | Delassus block H_c^T M^-1 H_c |
| ``mu``, ``cohesion`` | mu, c | Coulomb coefficient; impulse of tension the point may carry |

Cohesion (LMGC90's IQS_WET_DS_CLB, velocity form): the law is Coulomb-Signorini on the shifted
impulse ``r' = r + cohesion e_N``; the sweep solves for ``r'`` and stores ``r``.

Convergence norms (``norm_kind``, ``solver.nlgs.options``): 0 = 'quad', ``sqrt(sum |dr|^2 /
sum |r'|^2)`` over one sweep (the relative change of the cohesion-shifted impulses r' = r +
cohesion e_N: a bonded contact at rest has r = 0 up to rounding); 1 = the natural-map error of
the CONTRACT / FCLIB, ``|r' - P_K(r' - (u + mu |u_T| e_N))| / max(|q|, |r'|, |u|)`` with ``q``
the free local velocity, evaluated matrix-free every ``check_every`` sweeps (0: adaptive); 2 =
LMGC90's 'Maxm' (its nlgs check_type 'Maxm ': with WR_c = W_cc r_c and DV_c = W_cc dr_c over
one sweep and the means over the N contacts carrying an impulse, converged when MaxmDV = max
|DV_c| / sqrt(mean |WR_c|^2), MaxmDVR = max |DV_c| |r_c| / mean (WR_c . r_c) and |MeanDVoR| =
|sum DV_c . r_c| / sum WR_c . r_c are all below tol; the error returned is the largest of the
three). 'quad' and 'maxm' cost nothing but the sweep's own running sums. With norm_kind 1 a
stalling error lowers the relaxation of plain sweeps (``_adapt_relaxation``).

Memory layout (``solver.nlgs.rows``): everything one contact update reads is one contiguous row
of float64 (a header of w, mu, cohesion, W_cc and its inverse, computed once per solve, then H).
When every contact is a point contact between rigid bodies (H = [F; skew(l) F], the inverse mass
with a diagonal translational block and no coupling) the row holds the frame and the two lever
arms instead of H and M^-1 H of both sides (33 instead of 90 float64); any other problem (FCLIB
global problems with general blocks) runs the generic rows. Both give the same iterates up to
rounding. The point rows are built in one pass from H and the bodies (W_cc = F^T (K_a + K_b) F
with each body's mobility K at its lever arm), and a plain solve allocates no buffer it does not
use. The solve runs on the bodies its contacts touch (``_touched_bodies``): a body no contact
touches keeps v_free and costs nothing.

Ordering (``ordering``): 0 = forward every sweep, 1 = forward then backward (symmetric GS),
2 = a fresh random permutation every sweep (Siconos's NSGS shuffle), seeded by ``seed``,
3 = backward every sweep, 4 = forward over one seeded random permutation (matrix-free path
only; the rows are stored permuted).

Acceleration (``acceleration``): 1 = NNCG momentum between sweeps (``_momentum_step``); 2 =
Anderson acceleration of the sweep map every ANDERSON_STRIDE sweeps with memory
ANDERSON_MEMORY (``_anderson_step``), safeguarded by a restart whenever the sweep change grows.

Islands (``islands``, matrix-free, natural-map norm with Anderson; ``_solve_islands``): when no
moving body links some contacts to the others the problem splits into independent ones; if
there are several and none holds over ISLAND_LARGEST of the contacts, each is swept alone with
its own Anderson fit (every sweep) until it meets its share of the tolerance. A hyperstatic
island (2 to ISLAND_NEWTON_MAX contacts on fewer bodies) takes semismooth Newton steps on its
dense Delassus matrix first (``_island_newton``); an island or a small problem of up to
NEWTON_STALL_MAX contacts whose sweeps stall takes them too (``_stall_newton``).

Drift extrapolation (``extrapolate``, both paths; ``_drift_step``): every DRIFT_STRIDE sweeps,
a steady drift of r (the statuses admit no solution on a hyperstatic problem, and r creeps along
a null direction of W) is jumped to the next contact-status change.

The assembled path (``solve_nlgs_assembled``) runs the same local solver on a local problem
``u = W r + q`` given as 3x3 blocks in block-compressed rows (FCLIB local problems, or a global
problem with a general M condensed to W = H^T M^-1 H).

Modules, bottom to top: ``options`` (the option codes, the ``SolveOptions`` bundle); ``rows``,
``norms``, ``sweep``; ``momentum``, ``anderson``, ``drift``, ``schedule``, ``newton``,
``islands``; the drivers ``matrix_free`` (``solve_nlgs``) and ``assembled``
(``solve_nlgs_assembled``). Kernels above the sweep take bundles (``ContactRows``,
``NewtonScratch``, ``AndersonMemory``, and ``solve_nlgs`` its ``SolveOptions``: named tuples numba
compiles as tuples) instead of long argument lists.
"""
# Re-exported: every public name, the tuning constants, and the private kernels that tests and
# benchmarks import from solver.nlgs.
from solver.nlgs.options import (ACCELERATION_ANDERSON, ACCELERATION_NNCG, ACCELERATION_NONE,
                                 ACCELERATIONS, NORM_KINDS, NORM_MAXM, NORM_NATURAL, NORM_QUAD,
                                 ORDER_BACKWARD, ORDER_FORWARD, ORDER_PERMUTED, ORDER_SHUFFLED,
                                 ORDER_SYMMETRIC, ORDERINGS, SolveOptions, solve_options)
from solver.nlgs.rows import _generic_rows, _point_rows, _rigid_bodies
from solver.nlgs.norms import natural_map_error
from solver.nlgs.sweep import IDLE_SWEEPS, IDLE_VISIT, idle_count
from solver.nlgs.anderson import (ANDERSON_CYCLE, ANDERSON_MEMORY, ANDERSON_REGULARISATION,
                                  ANDERSON_RESYNC, ANDERSON_STRIDE)
from solver.nlgs.drift import (DRIFT_CONSISTENCY, DRIFT_MIN_JUMP, DRIFT_NEGLIGIBLE,
                               DRIFT_OVERSHOOT, DRIFT_SLIDING, DRIFT_STRIDE, _cone_exit,
                               _drift_step)
from solver.nlgs.schedule import (CHECK_GATE, MIN_RELAXATION, PREDICT_REACH, PREDICT_SHARE,
                                  PREDICT_SPLIT, PREDICT_UNTIL, STALL_FACTOR, STALL_SWEEPS,
                                  _check_due, _check_interval, _predicted_interval)
from solver.nlgs.newton import (NEWTON_ARMIJO, NEWTON_HALVINGS, NEWTON_ITERATIONS, NEWTON_PIVOT,
                                NEWTON_STALL_ITERATIONS, NEWTON_STALL_MAX, NEWTON_STALL_SWEEPS,
                                _cone_projection_jacobian, _solve_pivoted)
from solver.nlgs.islands import (ISLAND_CHECK_EVERY, ISLAND_LARGEST, ISLAND_NEWTON_MAX,
                                 _contact_islands, _island_body_count)
from solver.nlgs.matrix_free import solve_nlgs
from solver.nlgs.parallel import SERIAL_PHASE, TASK_STRIDE, check_partition, slab_partition
from solver.nlgs.assembled import (RECOVERY_GAIN, RECOVERY_SPAN, RECOVERY_SWEEPS, RESET_RATIO,
                                   assembled_contact_residuals, assembled_natural_map_error,
                                   solve_nlgs_assembled)
