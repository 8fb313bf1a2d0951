"""Each formula the solver evaluates in a ti.func and numpy needs too (equilibrium profile, initial conditions,
analysis) is written once per language, the numpy twin beside the ti.func: here the two agree to round-off
(f64, the session's runtime: tests/conftest.py) at many points, the edges included, off the shipped values."""
import itertools
import math

import numpy as np
import pytest
import taichi as ti

from taichi_sph.physics import bed_drag, eos, hydrostatic, turbulence


def _evaluate(func, z: np.ndarray, surface: np.ndarray | None = None) -> np.ndarray:
    """func(z[i]) (or func(z[i], surface[i])) for every i, in a Taichi kernel over f64 fields."""
    n = len(z)
    heights, tops, out = ti.field(ti.f64, n), ti.field(ti.f64, n), ti.field(ti.f64, n)
    heights.from_numpy(np.asarray(z, dtype=np.float64))
    tops.from_numpy(np.asarray(z if surface is None else surface, dtype=np.float64))
    one_argument = surface is None

    @ti.kernel
    def run():
        for i in heights:
            if ti.static(one_argument):
                out[i] = func(heights[i])
            else:
                out[i] = func(heights[i], tops[i])

    run()
    return out.to_numpy()


def _agree(from_taichi: np.ndarray, from_numpy: np.ndarray, condition: float = 1.0) -> None:
    """Equal to round-off: a few ulps of the result's scale times ``condition``, how much the formula magnifies
    the round-off of its inputs (Taichi's fast math may group a sum differently from numpy)."""
    scale = max(np.abs(from_numpy).max(), 1e-300)
    np.testing.assert_allclose(from_taichi, from_numpy, rtol=1e-13, atol=1e-15 * scale * condition)


@pytest.mark.parametrize("kappa, z0, bed, depth", [
    (0.41, 0.0067, 0.0, 0.05),    # the shipped rough-bed channel (cases/nichols.toml)
    (0.30, 0.0, -0.1, 0.2),       # no zero-plane displacement, bed below the origin
    (0.60, -0.002, 0.3, 1.0),     # a zero reference below the bed datum
    (0.41, 0.01, 0.0, 0.01),      # surface at the zero reference: l_m = 0 everywhere
    (0.41, 0.02, 0.0, 0.01),      # surface below the zero reference: l_m = 0 everywhere
])
def test_mixing_length_twins_agree(kappa, z0, bed, depth):
    surface = bed + depth
    z = np.concatenate([
        np.linspace(bed - 0.2 * depth, bed + 1.3 * depth, 397),
        [bed + z0, bed + z0 - 1e-12, bed + z0 + 1e-12, surface, surface - 1e-12, surface + 1e-12, bed, bed - 1.0],
    ])
    tops = np.full_like(z, surface)
    tops[::7] = surface + 0.5 * depth  # the surface moves: a second argument, not a constant
    numpy_l = turbulence.mixing_length(z, tops, kappa, z0, bed)
    _agree(_evaluate(turbulence.make_mixing_length(kappa, z0, bed), z, tops), numpy_l)
    span = tops - bed - z0
    zero = (z - bed <= z0) | (z >= tops + 1e-9) | (span <= 0)  # below z0, above the surface, no flow above z0
    inside = (z - bed > z0 + 1e-9) & (z < tops - 1e-9) & (span > 0)
    assert np.all(numpy_l[zero] == 0.0) and np.all(numpy_l[inside] > 0.0)
    if depth > z0:  # half-way between z0 and the surface: kappa (span / 2) sqrt(1/2) (Nezu & Rodi 1986)
        mid = turbulence.mixing_length(bed + z0 + 0.5 * (depth - z0), surface, kappa, z0, bed)
        assert mid == pytest.approx(kappa * 0.5 * (depth - z0) * math.sqrt(0.5), rel=1e-12)


@pytest.mark.parametrize("zone_thickness, dp, bed", [
    (0.0067, 0.002, 0.0),    # the shipped channel's roughness zone at its spacing
    (0.012, 0.001, -0.05),
    (0.005, 0.0035, 0.2),    # a zone under two particle heights
    (0.0, 0.002, 0.0),       # no zone: the fraction fades over z < dp / 2 only
])
def test_drag_zone_fraction_twins_agree(zone_thickness, dp, bed):
    lo, hi = bed + zone_thickness - 0.5 * dp, bed + zone_thickness + 0.5 * dp  # the edge of the zone
    edges = [lo, hi, lo - 1e-12, hi + 1e-12, bed + zone_thickness]
    z = np.concatenate([np.linspace(bed - 2 * dp, hi + 2 * dp, 401), edges])
    numpy_f = bed_drag.zone_fraction(z, zone_thickness, dp, bed)
    # Rd - (z - bed - dp/2) cancels: the round-off of z, about eps |z|, is divided by dp
    _agree(_evaluate(bed_drag.make_zone_fraction(zone_thickness, dp, bed), z), numpy_f,
           condition=max(1.0, np.abs(z).max() / dp))
    assert np.all(numpy_f[z <= lo - 1e-9] == 1.0) and np.all(numpy_f[z >= hi + 1e-9] == 0.0)
    assert np.all((numpy_f >= 0.0) & (numpy_f <= 1.0))
    assert bed_drag.zone_fraction(bed + zone_thickness, zone_thickness, dp, bed) == pytest.approx(0.5, rel=1e-12)
    assert bed_drag.zone_fraction(lo + 0.25 * dp, zone_thickness, dp, bed) == pytest.approx(0.75, rel=1e-9)


def test_drag_factor_is_the_one_the_solver_applies():
    cd, ds, dp = 0.5, 0.024, 0.002
    assert bed_drag.drag_factor(cd, ds, dp) == pytest.approx(0.5 * cd / ds, rel=1e-14)  # Cd A_d / (2 A_tau)


@pytest.mark.parametrize("rho0, c0, gamma, g_z, surface", [
    (1000.0, 20.0, 7.0, -9.81, 0.05),     # the shipped channel's water and stiffness scale
    (998.2, 35.0, 7.0, -9.79, 2.0),       # the dam break's column height
    (1000.0, 10.0, 1.4, -9.81, 0.5),      # a non-integer exponent
    (1.2, 5.0, 3.5, 9.81, -0.3),          # gravity's sign does not matter: |g_z|; surface below the origin
])
def test_hydrostatic_density_twins_agree(rho0, c0, gamma, g_z, surface):
    B = c0 * c0 * rho0 / gamma
    z = np.concatenate([np.linspace(surface - 2.0, surface + 0.5, 401), [surface, surface - 1e-12, surface + 1e-12]])
    numpy_rho = hydrostatic.hydrostatic_density(z, surface, rho0, B, gamma, g_z)
    _agree(_evaluate(hydrostatic.make_hydrostatic_density(rho0, B, gamma, g_z, surface), z), numpy_rho)
    assert np.all(numpy_rho[z >= surface] == rho0) and np.all(numpy_rho[z < surface] > rho0)
    # it is the Tait density of the hydrostatic pressure, whose gradient is -rho_h |g_z| (exact, not linearised)
    pressure, _ = hydrostatic.make_hydrostatic(rho0, B, gamma, g_z, surface, 2)
    tait, _ = eos.make_eos(rho0, B, gamma, 0.0)
    inside = z[z < surface - 1e-3]
    p_h = _evaluate(pressure, inside)
    rho_h = hydrostatic.hydrostatic_density(inside, surface, rho0, B, gamma, g_z)
    np.testing.assert_allclose(_evaluate(tait, rho_h), p_h, rtol=1e-9, atol=1e-9 * p_h.max())
    step = 1e-5
    gradient = (_evaluate(pressure, inside + step) - _evaluate(pressure, inside - step)) / (2 * step)
    np.testing.assert_allclose(gradient, -rho_h * abs(g_z), rtol=1e-6)


def test_numpy_users_call_the_twins():
    """The equilibrium profile, the initial conditions and the analysis use the physics modules' functions."""
    from taichi_sph import equilibrium, scenes
    from taichi_sph.analysis import channel

    assert equilibrium.mixing_length is turbulence.mixing_length is channel.mixing_length
    assert equilibrium.zone_fraction is bed_drag.zone_fraction and equilibrium.drag_factor is bed_drag.drag_factor
    assert scenes.hydrostatic_density is hydrostatic.hydrostatic_density
    assert scenes.log_law is turbulence.log_law is channel.log_law


@pytest.mark.parametrize("kappa, z0, ks, constant",
                         list(itertools.product((0.41, 0.3), (0.0, 0.0067), (0.012, 0.03), (8.5, 5.0))))
def test_log_law(kappa, z0, ks, constant):
    u_star = 0.044
    z = z0 + ks * np.array([1.0, math.e, math.e ** 2])
    u = turbulence.log_law(z, u_star, kappa, z0, ks, constant)
    np.testing.assert_allclose(u, u_star * (np.array([0.0, 1.0, 2.0]) / kappa + constant), rtol=1e-12)
    assert np.isfinite(turbulence.log_law(np.array([z0 - 1.0, z0]), u_star, kappa, z0, ks, constant)).all()
