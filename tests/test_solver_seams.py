"""Flush seams: blocks sliding over a floor made of several fixed tiles whose top faces are flush.

The tiles' touching end faces are internal: a block sliding across a seam must meet only the
top faces. Expected (Coulomb, constant normal load): each block decelerates at exactly mu g
(theta = 0.5 integrates a constant force exactly), no floor contact point carries a normal
impulse that is not vertical, the blocks neither lift nor spin. Same across the periodic seam
of a floor that fills the periodic box.
"""
import numpy as np
import pytest

from solver import synthetic
from solver.model import build_model
from solver.state import State
from solver.step import Engine
from tribogen import formats

G = 9.81
SIDE = 0.1                      # m, blocks
TILE = 0.25                     # m, length of a floor tile in x
H = 1e-3                        # s
MU = 0.3
V0 = 1.5                        # m/s: stops after v0^2 / (2 mu g) = 0.38 m, v0 / (mu g) = 0.51 s


def sliding_row(tmp_path, n_tiles, n_blocks, x_front, periodic):
    """A row of ``n_blocks`` cubes, faces touching, front face at ``x_front``, moving at V0 in x
    over ``n_tiles`` fixed tiles (0.25 x 0.3 x 0.1 m, top at z = 0). With ``periodic`` the box
    is exactly the tiles' length, so the last tile meets the first through the boundary."""
    half_tile = [TILE / 2, 0.15, 0.05]
    bodies = [(synthetic.box_vertices([TILE * (i + 0.5), 0.15, -0.05], half_tile), "floor")
              for i in range(n_tiles)]
    bodies += [(synthetic.box_vertices([x_front - SIDE * (k + 0.5), 0.15, SIDE / 2], [SIDE / 2] * 3), "row")
               for k in range(n_blocks)]
    ids = {"floor": 0, "row": 1}
    synthetic.write_bodies(tmp_path / "s.h5", bodies, ids, lx=n_tiles * TILE, ly=1.0,
                           periodic=(periodic, False))
    synthetic.write_scene(tmp_path / "s.toml", tmp_path / "s.h5",
                          {"floor": {"motion": "fixed"},
                           "row": {"motion": "free", "initial_velocity": [V0, 0.0, 0.0]}},
                          physics={"gravity": [0, 0, -G], "friction": MU}, run={"duration": 1.0},
                          nscd={"time_step": H, "tolerance": 1e-8, "max_iterations": 2000})
    scene, sample = formats.load_scene(tmp_path / "s.toml")
    model = build_model(scene, sample)
    return Engine(model, scene), State.initial(model), model


def slide_and_check(engine, state, model, steps):
    """Run ``steps`` steps; every step check the floor contacts' normals and every block's
    velocity against v0 - mu g t. Returns the x distance travelled by each block."""
    floor = model.body_fixed
    blocks = np.flatnonzero(~floor)
    start = state.position[blocks].copy()
    worst_lateral, worst_decel = 0.0, 0.0
    for k in range(1, steps + 1):
        info = engine.step(state)
        n = info.contacts
        on_floor = floor[engine.body_a[:n]] != floor[engine.body_b[:n]]
        lateral = on_floor & (np.abs(engine.contact_normal[:n, 2]) < 1.0 - 1e-12)
        # normal impulse of a non-vertical floor contact, as a fraction of one block's weight * h
        weight_h = model.body_mass[blocks[0]] * G * engine.h
        worst_lateral = max(worst_lateral, float(np.abs(engine.r[:n][lateral, 0]).max(initial=0.0)) / weight_h)
        t = k * engine.h
        if t < 0.9 * V0 / (MU * G):
            decel = (V0 - state.velocity[blocks, 0]) / t
            worst_decel = max(worst_decel, float(np.abs(decel / (MU * G) - 1.0).max()))
        assert np.abs(state.velocity[blocks, 1:]).max() < 1e-6, f"step {k}: lifted, side-stepped or spun"
    assert worst_lateral < 1e-9, "a floor contact that is not vertical carried a normal impulse"
    assert worst_decel < 0.01, "deceleration off mu g"
    return state.position[blocks, 0] - start[:, 0]


def test_row_of_blocks_slides_over_flush_tiles_at_mu_g(tmp_path):
    # 2 blocks touching, crossing 1-2 seams each before they stop (0.38 m)
    engine, state, model = sliding_row(tmp_path, n_tiles=4, n_blocks=2, x_front=0.2013, periodic=False)
    travelled = slide_and_check(engine, state, model, steps=560)
    assert np.all(np.abs(state.velocity[~model.body_fixed]) < 1e-9)          # stopped
    np.testing.assert_allclose(travelled, V0 ** 2 / (2 * MU * G), rtol=0.01)


def test_row_of_blocks_slides_across_the_periodic_seam_of_the_floor(tmp_path):
    # 3 tiles fill the periodic box (lx = 0.75 m): the front block starts 0.0513 m short of
    # x = lx, so both blocks cross the floor's periodic seam (and one tile seam) while sliding
    engine, state, model = sliding_row(tmp_path, n_tiles=3, n_blocks=2, x_front=0.6987, periodic=True)
    travelled = slide_and_check(engine, state, model, steps=560)
    assert state.position[~model.body_fixed, 0].max() > 0.75 + SIDE / 2           # crossed it
    np.testing.assert_allclose(travelled, V0 ** 2 / (2 * MU * G), rtol=0.01)


@pytest.mark.parametrize("offset", [0.0, 0.3 * SIDE])
def test_no_contact_with_the_hidden_end_face_of_the_next_tile(tmp_path, offset):
    # A block whose front is 0.4 mm short of the seam (closing within one step at V0): its
    # only floor contacts are on the top face of the tile it stands on, 4 points at gap 0,
    # normal +z; the next tile's end face (x = TILE) is not a contact.
    engine, state, model = sliding_row(tmp_path, n_tiles=2, n_blocks=1, x_front=TILE - 4e-4 - offset,
                                       periodic=False)
    info = engine.step(state)
    n = info.contacts
    assert n == 4
    np.testing.assert_allclose(np.abs(engine.contact_normal[:n, 2]), 1.0, atol=1e-12)
    shapes = engine.verlet.pair_shape[engine.contact_pair[:n]]        # tiles are shapes 0, 1
    assert np.all(np.sort(shapes, axis=1) == [0, 2])
