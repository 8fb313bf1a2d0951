"""turbulence.operator (physics/turbulence.py, passes.py): the SPS term as the divergence of the stress tensor
("stress", the default) or in the laminar operator's viscous form with the pair's mean eddy viscosity ("viscous").

What each check tests:
- built only when asked: the pass list names the form that is compiled, and the isotropic part's field exists
  only for the viscous form with that part on;
- the -2/3 k I part is the same force in both forms (the viscous form only replaces the shear part);
- the point of the viscous form: a velocity alternating row by row (the lattice's shortest wave along z) has no
  resolved strain, so the stress form adds no force against it (its response is the laminar term's to within
  1%), while the viscous form damps it at the rate of a Laplacian of nu_t;
- the consistency that follows: on the scene's frozen lattice (taichi_sph.analysis.lattice) the viscous form's
  steady channel profile approaches the closure's 1D equilibrium as dp falls, within 0.05 u* above the zone at
  dp = 1 mm at the case's depth and slope and at another (H 40 mm, S0 0.008). A wrong factor on nu_t, a missing
  wall term or a wrong pair mean fails it; in this zone the stress form, whose odd-even mode the zone's edge
  excites, does not converge (0.21 u* at dp = 1 mm: benchmarks/lattice_equilibrium.py).
"""
import numpy as np
import pytest

from helpers import CASES
from taichi_sph.analysis.lattice import departure_from_the_1d_model, lattice_rows, row_accelerations
from taichi_sph.assemble import build_solver
from taichi_sph.config import load
from taichi_sph.equilibrium import equilibrium_profile, model_keywords
from taichi_sph.physics.spec import passes


def channel(dp=0.002, depth=0.05, slope=0.004, **extra):
    """The reference channel on its start lattice, a reach 24 dp long."""
    config = load(CASES / "nichols.toml", {
        "domain.upper": [24 * dp, 0.1], "fluid_blocks[0].upper": [24 * dp, depth], "gravity.slope": slope,
        "particles.spacing": dp, "time.end": 0.01, "statistics.enabled": False,
        "fluid.initial_profile": "uniform"} | extra)
    derived, _, solver = build_solver(config)
    return config, derived, solver


def u_1d(config, derived, depth):
    model = model_keywords(config, derived)
    return lambda z: equilibrium_profile(z, depth=depth, g_x=derived.gravity[0], **model)


def test_the_pass_list_names_the_form_that_is_built():
    _, _, stress = channel()
    forces = passes(stress.spec, True)["forces"]
    assert "turbulent_stress" in forces and "turbulent_viscosity" not in forces
    assert not hasattr(stress.particles, "turbulent_pressure")
    _, _, viscous = channel(**{"turbulence.operator": "viscous", "numerics.viscous_operator": "corrected"})
    forces = passes(viscous.spec, True)["forces"]
    assert "turbulent_stress" not in forces
    assert {"turbulent_viscosity_corrected", "turbulent_isotropic_stress"} <= set(forces)
    assert hasattr(viscous.particles, "turbulent_pressure")
    _, _, bare = channel(**{"turbulence.operator": "viscous", "turbulence.isotropic_part": False})
    forces = passes(bare.spec, True)["forces"]
    assert "turbulent_viscosity" in forces and "turbulent_isotropic_stress" not in forces
    assert not hasattr(bare.particles, "turbulent_pressure")


def test_the_isotropic_part_is_the_same_force_in_both_forms():
    accelerations = {}
    for operator in ("stress", "viscous"):
        for isotropic in (True, False):
            config, derived, s = channel(**{"turbulence.operator": operator, "turbulence.isotropic_part": isotropic})
            heights, rows, position, density = lattice_rows(s)
            profile = u_1d(config, derived, 0.05)(heights)
            velocity = np.zeros_like(position)
            velocity[:s.n_fluid, 0] = profile[rows]
            s.load_state(position, velocity, density, np.zeros_like(position))
            s.compute_forces()
            accelerations[operator, isotropic] = s.state()["acceleration"][:s.n_fluid]
    part = {op: accelerations[op, True] - accelerations[op, False] for op in ("stress", "viscous")}
    scale = np.abs(part["stress"]).max()
    assert scale > 1e-3  # the part is a real force here (k ~ nu_t |S| / 0.3)
    np.testing.assert_allclose(part["viscous"], part["stress"], atol=1e-9 * scale)


def test_the_viscous_form_damps_the_odd_even_mode_that_the_stress_form_leaves():
    eps = 0.01  # m/s, row by row alternating
    response = {}
    for label, extra in {"none": {"turbulence.model": "none"}, "stress": {},
                         "viscous": {"turbulence.operator": "viscous"}}.items():
        config, derived, s = channel(**extra)
        heights, rows, position, density = lattice_rows(s)
        base = u_1d(config, derived, 0.05)(heights)
        alternating = (-1.0) ** np.arange(len(heights))
        a0 = row_accelerations(s, base, rows, position, density)
        a1 = row_accelerations(s, base + eps * alternating, rows, position, density)
        response[label] = (a1 - a0) * alternating / eps  # < 0: against the perturbation
    interior = (heights > 0.018) & (heights < 0.04)  # clear of the zone, the walls and the surface
    laminar = response["none"][interior]
    assert np.all(laminar < 0)
    # the stress form adds next to nothing: the alternating rows have no resolved strain (only the rows' volumes,
    # compressed by the hydrostatic pressure, differ by ~5e-4 from row to row)
    assert np.all(np.abs(response["stress"][interior] - laminar) < 0.01 * np.abs(laminar))
    # the viscous form damps it like a Laplacian of nu_t: nu_t/nu0 ~ 100-1000 times the laminar rate
    eddy = response["viscous"][interior] - laminar
    nu_t = s.state()["eddy_viscosity"][:s.n_fluid]
    nu_rows = np.bincount(rows, weights=nu_t) / np.bincount(rows)
    ratio = eddy / laminar / (nu_rows[interior] / config.fluid.viscosity)
    assert np.all((ratio > 0.7) & (ratio < 1.3)), ratio


@pytest.mark.parametrize("depth, slope", [(0.05, 0.004), (0.04, 0.008)])
def test_the_viscous_form_converges_to_the_closures_equilibrium_on_a_lattice(depth, slope):
    gaps = {}
    for dp in (0.002, 0.001):
        config, derived, s = channel(dp, depth, slope, **{"turbulence.operator": "viscous",
                                                          "numerics.viscous_operator": "corrected"})
        gaps[dp] = departure_from_the_1d_model(config, derived, s, depth)["max"]
    assert gaps[0.001] < 0.05
    assert gaps[0.001] < 0.5 * gaps[0.002]


def test_the_frozen_solve_is_the_lattice_solve_on_rows(tmp_path):
    """analysis.lattice.frozen_equilibrium (a smooth u(z) on hat functions, any frozen arrangement) on the start
    lattice with its nodes on the rows is lattice_equilibrium (one speed per row) to 1e-9 m/s: the hats then give
    each row its node's speed and weight. With nodes between the rows it differs (by more than 1e-4 m/s), so
    the check sees the weights. run_config rebuilds a stored run's case key for key."""
    from taichi_sph.analysis.lattice import frozen_equilibrium, lattice_equilibrium, run_config
    from helpers import run_case

    config, derived, solver = channel(0.004, **{"turbulence.operator": "viscous"})
    heights, u_rows = lattice_equilibrium(solver, u_1d(config, derived, 0.05))
    state = solver.state()
    position, density = state["position"], state["density"]
    u = frozen_equilibrium(solver, position, density, heights, u_rows * 1.01)
    np.testing.assert_allclose(u, u_rows, atol=1e-9)
    shifted = heights[:-1] + 0.5 * (heights[1] - heights[0])
    u_mid = frozen_equilibrium(solver, position, density, shifted, np.interp(shifted, heights, u_rows))
    assert np.abs(u_mid - np.interp(shifted, heights, u_rows)).max() > 1e-4
    with pytest.raises(ValueError, match="without fluid particles"):
        frozen_equilibrium(solver, position, density, heights + 0.2, u_rows)

    _, h5 = run_case(CASES / "nichols.toml", tmp_path, {"particles.spacing": 0.005, "time.end": 0.01,
                                                        "domain.upper": [0.05, 0.1], "fluid_blocks[0].upper": [0.05, 0.05],
                                                        "turbulence.operator": "viscous"})
    from taichi_sph.io.run_file import open_run
    with open_run(h5) as f:
        stored = f.resolved_config
    import json
    assert json.loads(json.dumps(run_config(h5).resolved_dict())) == stored
    assert run_config(h5, {"bed_drag.area": "layer"}).bed_drag.area == "layer"
