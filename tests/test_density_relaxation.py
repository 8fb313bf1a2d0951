"""Kernel-sum density relaxation (numerics.density_relaxation = kernel_sum, taichi_sph/physics/density_relaxation.py).

What each check tests:
- built only when asked: without the key the density pass has no relaxation term or field, and with the
  leapfrog or a corrected pressure gradient it is refused with the key named;
- the reference C_0: on the square lattice against the kernel summed over the lattice here, and on the case's
  hexagonal lattice against the kernel sum of the tank's own interior particles at rest (a sum over the particles
  themselves), so a wrong normalisation, a missing self term or the wrong lattice shows;
- the rate: on a still tank whose particles carry a density 2% above the one their arrangement gives (the
  opened water of a roller), the interior's density rate is exactly rho0 (1 - rho/rho0) / tau (a wrong sign,
  factor or reference does not give it), with the symmetric operators' density pass and with the corrected
  viscous operator's (which sums the moments in the same loop), while the free surface's row, whose truncated support is not an
  opened arrangement, is not relaxed (weight 0) and the row under it at most a tenth as fast;
- it leaves still water still: two hydrostatic tanks run with it keep their pressure within 1.1% of the weight of
  the water (the symmetric gradient's error without it is 1.2-1.3%) and drift less than 0.2 dp/s.
"""
import numpy as np
import pytest

from helpers import CASES, kernel_sums, run_case
from taichi_sph.assemble import build_solver
from taichi_sph.config import ConfigError, load
from taichi_sph.kernels import normalisation
from taichi_sph.parameters import derive
from taichi_sph.scenes import lattice_kernel_sum

SPACING = 0.05  # the 1 m x 0.5 m tank: 20 x 10 fluid particles
TANK = {"particles.spacing": SPACING, "time.end": 0.01, "numerics.pressure_gradient": "symmetric",
        "fluid.compressed_lattice": False}


def tank(relaxation="kernel_sum", **extra):
    config = load(CASES / "hydrostatic.toml", TANK | {"numerics.density_relaxation": relaxation} | extra)
    derived, _, s = build_solver(config)
    return config, derived, s


def test_relaxation_is_built_only_when_asked():
    _, _, off = tank("none")
    off.compute_forces()
    off.step(1e-4)
    assert "kernel_sum_relaxation" not in off.passes["density"] and not hasattr(off.pair_passes, "relaxation_rate")
    _, _, on = tank()
    on.compute_forces()
    on.step(1e-4)
    assert on.passes["density"][-1] == "kernel_sum_relaxation" and hasattr(on.pair_passes, "relaxation_rate")
    with pytest.raises(ConfigError, match="numerics.density_relaxation.*symplectic"):
        load(CASES / "hydrostatic.toml", TANK | {"numerics.density_relaxation": "kernel_sum", "numerics.integrator": "verlet"})
    with pytest.raises(ConfigError, match="numerics.density_relaxation.*symmetric"):
        load(CASES / "hydrostatic.toml", {"numerics.density_relaxation": "kernel_sum"})  # the case's renormalised


@pytest.mark.parametrize("kernel, dim, h_over_dp", [("wendland_c2", 2, 1.3), ("wendland_c2", 3, 1.5),
                                                    ("cubic_spline", 2, 1.35)])
def test_reference_is_the_lattice_kernel_sum(kernel, dim, h_over_dp):
    """On the square lattice C_0 is the sum of the kernel over the lattice points, written out here on its own."""
    case = "hydrostatic.toml" if dim == 2 else "hydrostatic_3d.toml"
    config = load(CASES / case, {"particles.lattice": "square", "particles.kernel": kernel,
                                 "particles.h_over_dp": h_over_dp})
    derived = derive(config)
    dp, h = derived.dp, derived.h
    axis = np.arange(-6, 7) * dp
    r = np.sqrt(sum(c ** 2 for c in np.meshgrid(*([axis] * dim), indexing="ij"))).ravel() / h
    if kernel == "wendland_c2":
        w = np.where(r < 2.0, (1.0 - 0.5 * r) ** 4 * (2.0 * r + 1.0), 0.0)
    else:
        w = np.where(r < 1.0, 1.0 - 1.5 * r ** 2 + 0.75 * r ** 3, np.where(r < 2.0, 0.25 * (2.0 - r) ** 3, 0.0))
    brute = normalisation(kernel, dim, h) * w.sum() * dp ** dim
    assert lattice_kernel_sum(config, derived) == pytest.approx(brute, rel=1e-12)
    assert abs(brute - 1.0) < 0.02  # a kernel sum is about 1 on any lattice finer than the support


@pytest.mark.parametrize("viscous_operator", ["lo_shao", "corrected"])
def test_an_opened_arrangement_relaxes_and_the_surface_does_not(viscous_operator):
    """With the corrected viscous operator the density pass is the kernel correction's (the moments, the continuity
    rate and the relaxation's sums in one neighbour loop): the same rates must come out of it."""
    config, derived, s = tank(**{"density_diffusion.model": "none",  # uniform rho: only the relaxation acts
                                 "numerics.viscous_operator": viscous_operator})
    if viscous_operator == "corrected":
        assert s.spec.has_kernel_correction and s.pair_passes.density_moment_rows == s.spec.dim + 3
    dp, n, rho0 = derived.dp, s.n_fluid, derived.rho0
    spec = s.spec.density_relaxation
    state = s.state()
    x = state["position"]
    top = x[:n, -1].max()
    # the case's own fluid at rho0, away from the walls' lattice: C = C_0 to within the rounding of this coarse
    # tank's 11 rows to whole rows (the reference is a large block's)
    inner = (x[:n, -1] < top - 2.5 * dp) & (x[:n, 0] > 3 * dp) & (x[:n, 0] < 1.0 - 3 * dp) & (x[:n, -1] > 3 * dp)
    at_rest = state | {"density": np.full(len(x), rho0)}
    assert kernel_sums(derived, at_rest)[:n][inner] == pytest.approx(spec.reference, rel=1e-3)
    # the same particles, each 2% denser than their arrangement: the water a folded-in surface leaves behind
    density = np.full(len(x), 1.02 * rho0)
    s.load_state(x, np.zeros_like(x), density, np.zeros_like(x))
    s.compute_forces()  # the walls' densities (from the fluid's pressure) and the list
    s.pair_passes.density_pass()
    rate = s.particles.density_rate.to_numpy()[:n]
    tau = spec.acoustic_times * derived.h / derived.c0
    away_from_walls = (x[:n, 0] > 3 * dp) & (x[:n, 0] < 1.0 - 3 * dp) & (x[:n, -1] > 3 * dp)
    deep = away_from_walls & (x[:n, -1] < top - 2.5 * dp)
    c = kernel_sums(derived, s.state())[:n]  # 2% short of the arrangement's: the volumes are m / (1.02 rho0)
    assert c[deep] == pytest.approx(spec.reference / 1.02, rel=1e-3)
    assert rate[deep] == pytest.approx(1.02 * rho0 * (c[deep] / spec.reference - 1.0) / tau, rel=1e-6)
    surface = away_from_walls & (x[:n, -1] > top - 0.5 * dp)
    below = away_from_walls & (np.abs(x[:n, -1] - (top - dp)) < 0.5 * dp)
    assert np.abs(rate[surface]).max() < 1e-9 * rho0 / tau
    assert np.abs(rate[below]).max() < 0.1 * np.abs(rate[deep]).max()


@pytest.mark.parametrize("tank", [{"domain.upper": [0.8, 0.7], "fluid_blocks[0].upper": [0.8, 0.45]},
                                  {"domain.upper": [2.0, 0.5], "fluid_blocks[0].upper": [2.0, 0.25],
                                   "particles.spacing": 0.025}], ids=["0.8 m x 0.45 m, dp 20 mm", "2 m x 0.25 m, dp 25 mm"])
def test_still_water_stays_still_with_the_relaxation(tank, tmp_path):
    """The hydrostatic tank with the symmetric gradient (the only one the relaxation takes), read as
    tests/test_physics.py reads it from 4 s to 5 s: the binned pressure within 1.1% of rho0 g H of the weight of
    the water (the symmetric gradient gives 1.2-1.3% in these tanks without the relaxation, 0.7-1.0% with it),
    the interior gradient within 1.5% of rho0 g, the drift under 0.2 dp/s (0.04-0.08 measured)."""
    from taichi_sph.analysis import validation

    _, h5 = run_case(CASES / "hydrostatic.toml", tmp_path, tank | {"numerics.pressure_gradient": "symmetric",
                                                                    "numerics.density_relaxation": "kernel_sum"})
    m = validation.hydrostatic(h5, settle_time=4.0, drift_start=4.0)
    assert m["pressure_error_max"] < 0.011, m
    assert abs(m["gradient_ratio"] - 1.0) < 0.015, m
    assert m["drift_in_dp_per_s"] < 0.2, m
