"""Particle shifting (numerics.shifting = fickian, taichi_sph/physics/shifting.py), pass by pass on a still tank.

What each check tests:
- built only when asked: without the key no shifting pass, field or kernel exists, and with verlet it is refused;
- the shift evens a disordered arrangement out: the spread of nearest-neighbour distances of a jittered lattice
  falls (a wrong sign or a wrong gradient makes it grow);
- the free surface stays where it is: its particles are found (the umbrella test) and are not moved, and no
  particle is moved out through it;
- the carried fields: a linear velocity and density field is still that linear field at the moved positions
  (the corrected gradients are exact for it; a transposed gradient or a wrong sign is not);
- numerics.shifting_velocity = kept: the velocities are left as they were (the momentum to round-off), the
  moves and the density carry are the same as carried.
"""
import numpy as np
import pytest

from helpers import CASES, kernel_sums
from taichi_sph.assemble import build_solver
from taichi_sph.config import ConfigError, load

SPACING = 0.05  # the 1 m x 0.5 m tank: 20 x 10 fluid particles


def tank(shifting="fickian", dimension=2, **extra):
    case = "hydrostatic.toml" if dimension == 2 else "hydrostatic_3d.toml"  # 3D: 10 x 4 x 6 fluid particles
    config = load(CASES / case, {"particles.spacing": SPACING, "time.end": 0.01, "numerics.shifting": shifting} | extra)
    derived, _, s = build_solver(config)
    return derived, s


def shifted(s, position, velocity, density, steps, dt, speed):
    """Load the state and run the shifting pass ``steps`` times, the neighbour list rebuilt before each."""
    s.load_state(position, velocity, density, np.zeros_like(position))
    for _ in range(steps):
        s.renew_neighbours()
        s.compute_forces()  # builds the list
        s.pair_passes.shifting_pass(dt, speed)
    return s.state()


def test_shifting_is_built_only_when_asked():
    _, off = tank("none")
    off.compute_forces()
    off.step(1e-4)
    assert "shifting" not in off.passes and not hasattr(off.pair_passes, "shift")
    _, on = tank()
    on.compute_forces()
    on.step(1e-4)
    assert on.passes["shifting"] == ["free_surface_detection", "fickian_shift", "taylor_correction (velocity, density)"]
    _, kept = tank(**{"numerics.shifting_velocity": "kept"})
    assert kept.passes["shifting"][-1] == "taylor_correction (density)" and not hasattr(kept.pair_passes,
                                                                                       "shift_velocity_gradient")
    with pytest.raises(ConfigError, match="numerics.shifting.*symplectic"):
        load(CASES / "hydrostatic.toml", {"numerics.shifting": "fickian", "numerics.integrator": "verlet",
                                          "numerics.pressure_gradient": "symmetric"})


@pytest.mark.parametrize("dimension", [2, 3])
def test_shifting_evens_out_a_jittered_lattice_and_keeps_the_surface(dimension):
    derived, s = tank(dimension=dimension)
    dp = derived.dp
    state = s.state()
    n = s.n_fluid
    x0 = state["position"].copy()
    fluid = x0[:n]
    top = fluid[:, -1].max()
    inner = fluid[:, -1] < top - 2.5 * dp  # below the surface's vicinity
    rng = np.random.default_rng(1)
    jittered = x0.copy()
    jittered[:n][inner] += rng.uniform(-0.15, 0.15, (inner.sum(), dimension)) * dp
    lattice = kernel_sums(derived, state)[:n][inner].std()
    before = kernel_sums(derived, state | {"position": jittered})[:n][inner].std()
    steps = 40
    after_state = shifted(s, jittered, np.zeros_like(x0), state["density"], steps=steps, dt=1e-3, speed=2.0)
    x = after_state["position"]
    after = kernel_sums(derived, after_state)[:n][inner].std()
    # measured, the spread of C on the lattice (its walls), jittered, after 40 shifts: 2D 0.0054, 0.044, 0.0067;
    # 3D 0.0105, 0.031, 0.0067
    assert before > 2.5 * lattice
    assert after < 0.25 * before and after < 2.0 * lattice, (lattice, before, after)
    surface = s.pair_passes.on_surface.to_numpy()[:n] == 1
    assert set(np.flatnonzero(surface)) == set(np.flatnonzero(fluid[:, -1] == top))  # exactly the top row
    assert np.array_equal(x[:n][surface], jittered[:n][surface])  # not moved
    assert x[:n, -1].max() <= top + 1e-12  # nothing moved out through the surface
    moved = np.linalg.norm(x[:n] - jittered[:n], axis=1)
    assert moved.max() <= steps * 0.05 * dp and moved[inner].mean() > 0.02 * dp


def v_of(x):
    return np.stack([0.3 + 0.5 * x[:, 1] - 0.2 * x[:, 0], -0.1 + 0.4 * x[:, 0]], axis=1)


def rho_of(x):
    return 1000.0 + 2.0 * x[:, 0] - 5.0 * x[:, 1]


def shifted_linear_fields(velocity_mode="carried"):
    """The 2D tank's lattice jittered below the top rows, a linear velocity and density field on it, one shift;
    returns (before, after, the fluid count, the particles whose whole support is fluid after the shift)."""
    derived, s = tank(**{"numerics.shifting_velocity": velocity_mode})
    dp, h = derived.dp, derived.h
    x0 = s.state()["position"].copy()
    n = s.n_fluid
    rng = np.random.default_rng(2)
    jittered = x0.copy()
    fluid = x0[:n]
    inner = fluid[:, 1] < fluid[:, 1].max() - 2.5 * dp
    jittered[:n][inner] += rng.uniform(-0.1, 0.1, (inner.sum(), 2)) * dp
    velocity, density = v_of(jittered), rho_of(jittered)
    velocity[n:] = 0.0
    density[n:] = 1000.0
    before = {"position": jittered, "velocity": velocity, "density": density}
    after = shifted(s, jittered, velocity, density, steps=1, dt=2e-3, speed=0.5)
    x = after["position"][:n]
    # the walls carry their own velocity and density
    far = (x[:, 0] > 2.5 * h) & (x[:, 0] < 1.0 - 2.5 * h) & (x[:, 1] > 2.5 * h) & (x[:, 1] < fluid[:, 1].max() - 2.5 * h)
    moved = np.linalg.norm(x - jittered[:n], axis=1)
    assert far.sum() >= 20 and moved[far].min() > 1e-4 * dp
    return before, after, n, far


def test_shifting_carries_a_linear_field_to_the_new_positions():
    before, after, n, far = shifted_linear_fields()
    x = after["position"][:n]
    v_error = np.abs(after["velocity"][:n][far] - v_of(x)[far]).max()
    rho_error = np.abs(after["density"][:n][far] - rho_of(x)[far]).max()
    uncarried = np.abs(before["velocity"][:n][far] - v_of(x)[far]).max()
    assert v_error < 1e-9 and rho_error < 1e-9 and uncarried > 1e3 * v_error, (v_error, rho_error, uncarried)


def test_kept_velocity_conserves_the_momentum_of_the_shift():
    """numerics.shifting_velocity = kept: the same moves and the same carried density, but each particle keeps
    its own velocity, so the fluid's momentum is what it was to round-off; carried, the first-order velocity
    carry changes it (by more than a thousand times that)."""
    before, kept, n, far = shifted_linear_fields("kept")
    _, carried, _, _ = shifted_linear_fields("carried")
    assert np.array_equal(kept["position"], carried["position"])
    assert np.array_equal(kept["velocity"][:n], before["velocity"][:n])
    x = kept["position"][:n]
    assert np.abs(kept["density"][:n][far] - rho_of(x)[far]).max() < 1e-9
    momentum = before["velocity"][:n].sum(axis=0)
    kept_change = np.abs(kept["velocity"][:n].sum(axis=0) - momentum).max()
    carried_change = np.abs(carried["velocity"][:n].sum(axis=0) - momentum).max()
    assert kept_change < 1e-12 * n and carried_change > 1e3 * max(kept_change, 1e-15), (kept_change, carried_change)
