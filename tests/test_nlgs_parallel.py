"""The parallel sweep (solver.nlgs.parallel): slab partitions, their validity, and partitioned
solves against the dense reference, the serial sweep and themselves on one and two threads."""
import numba
import numpy as np
import pytest

from solver.nlgs import SERIAL_PHASE, TASK_STRIDE, check_partition, slab_partition, solve_nlgs
from solver.nlgs.options import solve_options
from solver.nlgs.rows import _touched_bodies
from tests.nlgs_cases import assert_dense_solution, dense_shifted, point_jacobian


def periodic_bodies(seed, n_body=120, length=1.0, reach=0.06):
    """Bodies at random in [0, length)^2 x [0, 0.2] (x periodic) and a point contact between
    every pair closer than 2 reach in x and y (x across the seam too), some against the fixed
    floor: (position, solver_a, solver_b)."""
    rng = np.random.default_rng(seed)
    position = rng.uniform([0.0, 0.0, 0.0], [length, 0.3, 0.2], size=(n_body, 3))
    a_list, b_list = [], []
    for i in range(n_body):
        for j in range(i + 1, n_body):
            dx = position[j, 0] - position[i, 0]
            dx -= length * np.round(dx / length)
            if abs(dx) < 2 * reach and abs(position[j, 1] - position[i, 1]) < 2 * reach:
                a_list.append(i)
                b_list.append(j)
        if position[i, 2] < 0.05:
            a_list.append(-1)
            b_list.append(i)
    return position, np.array(a_list, np.int64), np.array(b_list, np.int64)


def slab_of(x, n_slab, length=1.0):
    return np.minimum((np.mod(x, length) / length * n_slab).astype(int), n_slab - 1)


@pytest.mark.parametrize("n_slab", [2, 3, 4])
def test_slab_partition_keeps_the_tasks_of_a_phase_apart(n_slab):
    position, a, b = periodic_bodies(1)
    serial = np.zeros(len(position), dtype=np.bool_)
    serial[7] = True
    keys = np.empty(len(a), dtype=np.int64)
    n_serial = slab_partition(a, b, position, 0, 0.0, 1.0, True, n_slab, serial, keys)
    touched, slot_a, slot_b = _touched_bodies(a, b, len(position))
    assert check_partition(slot_a, slot_b, keys, len(touched))
    # brute force: the slab of every body, the plane of every crossing contact
    s = slab_of(position[:, 0], n_slab)
    planes = {}
    for c in range(len(a)):
        if a[c] >= 0 and not serial[a[c]] and not serial[b[c]] and s[a[c]] != s[b[c]]:
            lo, hi = sorted((s[a[c]], s[b[c]]))
            plane = hi if hi == lo + 1 else (0 if (lo, hi) == (0, n_slab - 1) else None)
            if n_slab == 2:
                plane = 0 if abs(position[a[c], 0] - position[b[c], 0]) > 0.5 else 1
            for body in (a[c], b[c]):
                planes.setdefault(body, set()).add(plane)
    expected = 0
    for c in range(len(a)):
        phase, task = divmod(int(keys[c]), TASK_STRIDE)
        if (a[c] >= 0 and serial[a[c]]) or serial[b[c]]:
            assert phase == SERIAL_PHASE
        elif a[c] < 0 or s[a[c]] == s[b[c]]:
            assert (phase, task) == (0, s[b[c]])
        else:
            crossing = planes[a[c]] | planes[b[c]]
            if len(crossing) == 1 and None not in crossing:
                assert (phase, task) == (1, crossing.pop())
            else:
                assert phase == SERIAL_PHASE
        expected += phase == SERIAL_PHASE
    assert n_serial == expected
    assert n_serial < 0.1 * len(a)
    assert (keys // TASK_STRIDE == 1).sum() > 0


def test_check_partition_sees_two_tasks_of_a_phase_on_one_body():
    slot_a = np.array([0, 1, 2], np.int64)
    slot_b = np.array([1, 2, 3], np.int64)
    apart = np.array([0, TASK_STRIDE + 1, 2], np.int64)      # phase 0: tasks 0, 2; phase 1: 1
    assert check_partition(slot_a, slot_b, apart, 4)
    shared = np.array([0, 2, 2], np.int64)                    # tasks 0 and 2 share body 1
    assert not check_partition(slot_a, slot_b, shared, 4)


def local_problem(seed, n_slab=3, n_body=60):
    """A rigid point-contact problem on ``periodic_bodies`` (cohesion on a third of the
    contacts), its free velocity and the slab partition of its bodies."""
    rng = np.random.default_rng(50 + seed)
    position, a, b = periodic_bodies(seed, n_body=n_body)
    n_c, n_body = len(a), len(position)
    frames = [np.linalg.qr(rng.normal(size=(3, 3)))[0] for _ in range(n_c)]
    Ha = np.array([point_jacobian(-f, 0.05 * rng.normal(size=3)) if a[c] >= 0 else np.zeros((6, 3))
                   for c, f in enumerate(frames)])
    Hb = np.array([point_jacobian(f, 0.05 * rng.normal(size=3)) for f in frames])
    inv_mass = np.zeros((n_body, 6, 6))
    for k in range(n_body):
        inv_mass[k, :3, :3] = np.eye(3) / rng.uniform(0.5, 2.0)
        inv_mass[k, 3:, 3:] = np.eye(3) / rng.uniform(0.002, 0.01)
    problem = dict(body_a=a, body_b=b, Ha=Ha, Hb=Hb, inv_mass=inv_mass,
                   w=rng.normal(size=(n_c, 3)), mu=rng.uniform(0.1, 0.8, size=n_c),
                   cohesion=np.where(rng.random(n_c) < 1 / 3, 0.05, 0.0), r=np.zeros((n_c, 3)))
    keys = np.empty(n_c, dtype=np.int64)
    slab_partition(a, b, position, 0, 0.0, 1.0, True, n_slab, np.zeros(n_body, np.bool_), keys)
    return problem, rng.normal(size=(n_body, 6)), keys


def partitioned_solve(problem, v_free, keys, tol, max_sweeps=20000, acceleration=2):
    p = {k: x.copy() for k, x in problem.items()}
    v = v_free.copy()
    sweeps, error = solve_nlgs(p["body_a"], p["body_b"], p["Ha"], p["Hb"], p["inv_mass"], v,
                               p["w"], p["mu"], p["cohesion"], p["r"], tol, max_sweeps,
                               solve_options(norm_kind=1, acceleration=acceleration), None, keys)
    return p, v, sweeps, error


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("acceleration", [0, 2])
def test_partitioned_solve_meets_the_dense_reference(seed, acceleration):
    problem, v_free, keys = local_problem(seed)
    p, v, sweeps, error = partitioned_solve(problem, v_free, keys, 1e-10, acceleration=acceleration)
    assert error <= 1e-10 and sweeps < 20000
    assert_dense_solution(p, v, v_free, dense_shifted(problem, v_free), 1e-10)


@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="numba has one thread here")
def test_partitioned_solve_is_the_same_on_one_and_two_threads():
    problem, v_free, keys = local_problem(3, n_slab=4)
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = partitioned_solve(problem, v_free, keys, 1e-9)
        numba.set_num_threads(2)
        two = partitioned_solve(problem, v_free, keys, 1e-9)
    finally:
        numba.set_num_threads(before)
    assert one[2] == two[2]
    assert np.array_equal(one[0]["r"], two[0]["r"]) and np.array_equal(one[1], two[1])


@pytest.mark.parametrize("acceleration", [0, 2])
def test_a_partition_of_one_task_is_the_serial_forward_sweep(acceleration):
    # the grouped kernels (sweep, natural-map sums, Anderson) against the serial ones
    problem, v_free, keys = local_problem(4)
    serial = {k: x.copy() for k, x in problem.items()}
    v_serial = v_free.copy()
    s = serial
    sweeps, error = solve_nlgs(s["body_a"], s["body_b"], s["Ha"], s["Hb"], s["inv_mass"],
                               v_serial, s["w"], s["mu"], s["cohesion"], s["r"], 1e-9, 20000,
                               solve_options(norm_kind=1, acceleration=acceleration))
    p, v, sweeps_one, error_one = partitioned_solve(problem, v_free, np.zeros_like(keys), 1e-9,
                                                    acceleration=acceleration)
    assert sweeps_one == sweeps and error_one == error
    assert np.array_equal(p["r"], s["r"]) and np.array_equal(v, v_serial)


def seen_threads(monkeypatch, threads):
    """numba's thread count as solver.step sees it (the engine plans its slabs for it)."""
    import solver.step as step
    monkeypatch.setattr(step.numba, "get_num_threads", lambda: threads)


def layer_engine(tmp_path, threads, monkeypatch):
    """An engine on a periodic layer of 12 x 3 x 2 cubes on a floor, sliding in x (780 points),
    planned for ``threads`` (numba's count as the engine sees it), partitioned from 100 points."""
    import solver.step as step
    from solver import synthetic
    from solver.model import build_model
    from solver.state import State
    from tribogen import formats
    monkeypatch.setattr(step, "PARALLEL_CONTACTS", 100)
    seen_threads(monkeypatch, threads)
    folder = tmp_path / f"t{threads}"
    folder.mkdir()
    # the three rows along x slide at different speeds, against each other and the floor
    cubes = [(v, f"row{(k // 12) % 3}") for k, v in enumerate(synthetic.grid_of_boxes(12, 3, 2, 0.1))]
    floor = (synthetic.box_vertices([0.6, 0.15, -0.05], [0.6, 0.15, 0.05]), "floor")
    synthetic.write_bodies(folder / "s.h5", cubes + [floor],
                           {"row0": 0, "row1": 1, "row2": 2, "floor": 3}, lx=1.2, ly=0.3,
                           periodic=(True, False))
    rows = {f"row{j}": {"motion": "free", "initial_velocity": [speed, 0.0, 0.0]}
            for j, speed in enumerate((0.3, -0.2, 0.1))}
    synthetic.write_scene(folder / "s.toml", folder / "s.h5",
                          {**rows, "floor": {"motion": "fixed"}},
                          physics={"friction": 0.4, "cohesion": 0.5}, run={"duration": 1.0},
                          nscd={"time_step": 1e-3, "tolerance": 1e-8, "max_iterations": 20000})
    scene, sample = formats.load_scene(folder / "s.toml")
    model = build_model(scene, sample)
    return step.Engine(model, scene), State.initial(model)


def test_the_engine_sweeps_slabs_in_parallel_and_agrees_with_one_thread(tmp_path, monkeypatch):
    engines = {t: layer_engine(tmp_path, t, monkeypatch) for t in (1, 2)}
    partitioned, state_p = engines[2]
    assert partitioned.slabs == 2 and partitioned.slab_axis == 0 and partitioned.slab_periodic
    for _ in range(20):
        for threads, (engine, state) in engines.items():
            seen_threads(monkeypatch, threads)
            info = engine.step(state)
            assert info.sweeps < engine.max_sweeps and info.error <= engine.tolerance
        keys = partitioned.partition(partitioned.n_contact, state_p.position)
        touched, slot_a, slot_b = _touched_bodies(partitioned.solver_a[:len(keys)],
                                                  partitioned.solver_b[:len(keys)],
                                                  partitioned.model.n_body)
        assert check_partition(slot_a, slot_b, keys, len(touched))
        # the two slabs, the two planes between them (the periodic seam one of them)
        assert set(np.unique(keys)) == {0, 1, TASK_STRIDE, TASK_STRIDE + 1}
        assert partitioned.serial_contacts == 0
    (_, one), (_, two) = engines[1], engines[2]
    assert np.allclose(one.velocity, two.velocity, rtol=0, atol=1e-6 * 0.3)
    assert np.allclose(one.position, two.position, rtol=0, atol=1e-9)
