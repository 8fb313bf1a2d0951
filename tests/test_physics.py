"""Validation against analytic solutions and published data (tolerances catch a wrong factor of two)."""
import json

import h5py
import numpy as np
import pytest

from helpers import CASES, DATA, fluid, frames, run_case
from taichi_sph.analysis import validation
from taichi_sph.analysis.references import poiseuille_series

# the settings the validation table of docs/validation.md was measured with (benchmarks/validation_report.py)
SETTINGS = {
    "hydrostatic": {},
    "poiseuille": {},
    "open_channel_laminar": {},
    # the case as shipped (c0 = 400 m/s, alpha = 0.005) to the wall impact with frames every 0.01 s (the front is
    # interpolated between them); alpha = 0.01 damps the surge more and leaves 5.5% at a/50 (docs/validation.md;
    # benchmarks/dam_break_front.py runs these settings at dx = a/50 and a/100)
    "dam_break": {"particles.spacing": 0.02, "time.end": 0.7, "output.interval": 0.01},
}


# Off the shipped values (each case's own values first): other tank sizes, depths and spacings; other gaps,
# kernels and viscosities; other film depths and spacings. The numbers: benchmarks/operators.py.
TANKS = {
    "1 m x 0.5 m, dp 20 mm": {},
    "0.8 m x 0.45 m, dp 20 mm": {"domain.upper": [0.8, 0.7], "fluid_blocks[0].upper": [0.8, 0.45]},
    "2 m x 0.25 m, dp 25 mm": {"domain.upper": [2.0, 0.5], "fluid_blocks[0].upper": [2.0, 0.25], "particles.spacing": 0.025},
    "0.4 m x 0.3 m, dp 10 mm": {"domain.upper": [0.4, 0.5], "fluid_blocks[0].upper": [0.4, 0.3], "particles.spacing": 0.01},
}
PLATES = {
    "20 across, nu 1e-6": {},
    "40 across": {"particles.spacing": 2.5e-5},
    "nu 2e-6 (c0 = 20 u_max)": {"fluid.viscosity": 2e-6, "time.end": 0.5, "output.interval": 0.025},
    "wendland_c2": {"particles.kernel": "wendland_c2"},
}
FILMS = {
    "H 10 mm, dp 0.5 mm": {},
    "H 6 mm": {"fluid_blocks[0].upper": [0.008, 0.006]},
    "dp 0.25 mm": {"particles.spacing": 0.00025, "time.end": 0.5},
}
SLOW = {"0.4 m x 0.3 m, dp 10 mm", "40 across", "dp 0.25 mm"}


def cases(table):
    return [pytest.param(v, id=k, marks=pytest.mark.slow) if k in SLOW else pytest.param(v, id=k)
            for k, v in table.items()]


@pytest.mark.parametrize("tank", cases(TANKS))
def test_hydrostatic_pressure_and_drift(tank, tmp_path):
    """Still water (renormalised pressure gradient, compressed lattice, as hydrostatic.toml ships): from 4 s to
    5 s each particle's pressure against the weight of the water above it, binned in depth (tenths of the column
    down to 2 dp under the surface): within 0.5% of rho0 g H in every bin; the interior gradient within 1.5% of
    rho0 g; drift < 0.2 dp/s. The reference is the water's own weight, so it holds whatever the depth, the density
    or the lattice; the symmetric gradient misses it by 1.8-2.1% in these tanks. The drift is the lattice settling
    against the side walls, 0.09-0.16 dp/s from 4 s to 5 s with this gradient and 0.02-0.09 dp/s with the
    symmetric one (docs/physics.md, "Corrected operators")."""
    _, h5 = run_case(CASES / "hydrostatic.toml", tmp_path, SETTINGS["hydrostatic"] | tank)
    m = validation.hydrostatic(h5, settle_time=4.0, drift_start=4.0)
    assert m["pressure_error_max"] < 0.005, m
    assert abs(m["gradient_ratio"] - 1.0) < 0.015, m  # the interior gradient is rho g, with rho >= rho0
    assert m["drift_in_dp_per_s"] < 0.2, m


@pytest.mark.parametrize("plates", cases(PLATES))
def test_poiseuille_transient_and_steady_profile(plates, tmp_path):
    """Morris et al. (1997), the corrected viscous operator as poiseuille.toml ships: the start-up follows the
    series solution within 1% (L2 / u_max) at every frame, and the centre velocity at the end within 1%."""
    _, h5 = run_case(CASES / "poiseuille.toml", tmp_path, SETTINGS["poiseuille"] | plates)
    nu = plates.get("fluid.viscosity", 1e-6)
    m = validation.poiseuille(h5, 1e-4, nu, 1e-3)
    assert m["l2_error_max"] < 0.01, m["errors"]
    assert abs(m["centre_error"]) < 0.01, m
    u_max = 1e-4 * 1e-3 ** 2 / (8 * nu)
    for _, s in frames(h5):
        assert np.abs(fluid(s)["velocity"][:, 1]).max() < 0.01 * u_max
    # the transient is really resolved: a tenth of the way to the end the flow is at about 60% of its steady state
    end = max(m["errors"])
    assert 0.5 < np.mean(poiseuille_series(np.linspace(0, 1e-3, 101), 0.1 * end, 1e-4, nu, 1e-3)) / (2 / 3 * u_max) < 0.7
    assert min(m["errors"]) <= 0.1 * end


@pytest.mark.parametrize("film", cases(FILMS))
def test_laminar_open_channel_profile(film, tmp_path):
    """Nusselt film down a slope with a free surface (the corrected viscous operator, as open_channel_laminar.toml
    ships): after 0.4 s u(z) within 1% (L2 / u_max) at every frame, and the top row within 1% of the profile."""
    _, h5 = run_case(CASES / "open_channel_laminar.toml", tmp_path, SETTINGS["open_channel_laminar"] | film)
    m = validation.film(h5, nu=1e-3, settle_time=0.4)
    assert m["frames"] >= 5 and m["l2_error_max"] < 0.01, m
    assert abs(m["surface_error"]) < 0.01, m


@pytest.mark.parametrize("spacing", [0.02, pytest.param(0.01, marks=pytest.mark.slow)], ids=["a50", "a100"])
def test_dam_break_front_and_mass(tmp_path, spacing):
    """Martin & Moyce (1952), n^2 = 2, at dx = a/50 (a/100 with -m slow): the surge front at every measured
    point up to the wall impact, with one release delay of the experiment fitted; exact mass."""
    _, h5 = run_case(CASES / "dam_break.toml", tmp_path, SETTINGS["dam_break"] | {"particles.spacing": spacing})
    m = validation.dam_break_front(h5, DATA / "martin_moyce_1952.csv")
    # The computed front leads the measured one (docs/validation.md, "The dam-break front against resolution"):
    # the experiment's column was not released at T = 0, and one release delay fits every point. A wrong front
    # speed (g or the pressure off by a factor 2) cannot be fitted by a shift; a front held back by too much
    # viscosity fits with a smaller delay and leaves a larger error.
    report = (f"raw lead {100 * m['raw_lead_mean']:+.1f}% ({100 * m['raw_lead_min']:+.1f} to "
              f"{100 * m['raw_lead_max']:+.1f}%), fitted dT = {m['release_delay_T']:.3f}, residual "
              + ", ".join(f"T={t:.2f}: {100 * r:+.1f}%" for t, r in zip(m["T"], m["shifted_relative"])))
    assert len(m["T"]) == 9, report  # every measured point up to the impact (z/a < 4) is compared
    assert 0.15 <= m["release_delay_T"] <= 0.30, report
    assert m["residual_max"] < 0.05, report
    with h5py.File(h5) as f:
        counts = f["diagnostics/particle_count"][:]
        mass = f.attrs["mass"]
        n_fluid = json.loads(f.attrs["derived"])["n_fluid"]
    run = frames(h5)
    assert np.all(counts == n_fluid) and all(len(fluid(s)["density"]) == n_fluid for _, s in run)
    # No fluid particle crosses a wall (the tank's faces are x = 0, x = 4 m, z = 0, z = 3 m; the first layer of wall
    # particles sits dp/2 behind them). A free-surface particle beside a wall may dip a little behind the face: at
    # most 0.075 dp in the runs of docs/validation.md. Allowed: dp/4, halfway to the wall layer's centres.
    allowance = 0.25 * spacing
    for t, s in run:
        x = fluid(s)["position"]
        assert (x[:, 0].min() > -allowance and x[:, 0].max() < 4.0 + allowance and x[:, 1].min() > -allowance
                and x[:, 1].max() < 3.0 + allowance), (t, x.min(axis=0), x.max(axis=0))
    assert mass * n_fluid == pytest.approx(1000.0 * 1.0 * 2.0, rel=0.02)  # one particle per dp^2 of the column


def test_hydrostatic_split_lets_a_gentle_film_flow(tmp_path):
    """At S0 = 0.01 the bed shear is 1% of the bed pressure: without the split the film moves in stick-slip
    bursts (docs/physics.md, "Hydrostatic split (channels)"); with it the film converges smoothly to the Nusselt profile."""
    _, h5 = run_case(CASES / "open_channel_laminar.toml", tmp_path,
                     {"gravity.slope": 0.01, "fluid.hydrostatic_split": True, "time.end": 0.5})
    m = validation.film(h5, nu=1e-3, settle_time=0.35)
    assert m["l2_error_max"] < 0.08, m
    bulk = [fluid(s)["velocity"][:, 0].mean() for _, s in frames(h5)]
    assert all(b2 >= b1 - 1e-6 for b1, b2 in zip(bulk, bulk[1:]))  # monotone spin-up: no stick-slip


@pytest.mark.parametrize("dimension", [2, 3])
def test_bed_repulsion_pushes_back_only_below_the_face_and_only_when_asked(dimension):
    """fluid.bed_repulsion: a fluid particle moved below the bed's face accelerates up by (c0/dp)^2 times its depth
    below it, on top of every other term (the same state without the key gives the rest); a particle above the
    face feels nothing of it, and the term is listed (and built) only when the case asks for it."""
    from taichi_sph.assemble import build_solver
    from taichi_sph.config import load

    overrides = {"particles.spacing": 0.01, "time.end": 0.01}
    if dimension == 3:
        overrides |= {"domain.dimension": 3, "domain.lower": [0.0, 0.0, 0.0], "domain.upper": [0.1, 0.08, 0.1],
                      "domain.periodic": ["x", "y"], "fluid_blocks[0].lower": [0.0, 0.0, 0.0],
                      "fluid_blocks[0].upper": [0.1, 0.08, 0.05]}
    solvers = {}
    for on in (False, True):
        derived, _, s = build_solver(load(CASES / "nichols.toml", overrides | {"fluid.bed_repulsion": on}))
        assert ("bed_repulsion" in s.passes["forces"]) == on
        position = s.position.to_numpy()
        bottom = np.argsort(position[: s.n_fluid, -1])[:2]  # two of the lowest row: one sinks, one rises
        position[bottom[0], -1] = -0.2 * derived.dp
        position[bottom[1], -1] = 0.3 * derived.dp
        s.load_state(position, s.velocity.to_numpy(), s.density.to_numpy(), np.zeros_like(position))
        s.compute_forces()
        solvers[on] = (s.acceleration.to_numpy()[bottom], derived)
    (off, derived), (on, _) = solvers[False], solvers[True]
    stiffness = (derived.c0 / derived.dp) ** 2
    assert on[0, -1] - off[0, -1] == pytest.approx(stiffness * 0.2 * derived.dp, rel=1e-9)
    assert np.allclose(on[1], off[1], rtol=0, atol=1e-12) and np.allclose(on[0, :-1], off[0, :-1], rtol=0, atol=1e-12)


def test_bed_repulsion_needs_the_split(tmp_path):
    from taichi_sph.config import ConfigError, load

    with pytest.raises(ConfigError, match="fluid.bed_repulsion.*hydrostatic_split"):
        load(CASES / "nichols.toml", {"fluid.hydrostatic_split": False, "fluid.bed_repulsion": True})
