"""Validation against analytic solutions and published data (tolerances catch a wrong factor of two)."""
import json
import math

import h5py
import numpy as np
import pytest

from helpers import CASES, DATA, binned_mean, fluid, frames, run_case
from taichi_sph.analysis.references import film_profile, martin_moyce, poiseuille_series


def test_hydrostatic_pressure_and_drift(tmp_path):
    """Still water: after settling, p(z) within 2% of rho g (H - z) away from the surface; drift < 0.1 dp/s."""
    _, h5 = run_case(CASES / "hydrostatic.toml", tmp_path)
    run = frames(h5)
    dp = 0.02
    late = [fluid(s) for t, s in run if t >= 2.5]
    top = np.mean([s["position"][:, 1].max() for s in late]) + 0.5 * dp
    z = np.concatenate([s["position"][:, 1] for s in late])
    p = np.concatenate([s["pressure"] for s in late])
    edges = np.linspace(0.0, top - 0.1, 9)  # 0.1 m (5 dp) below the surface and deeper
    centres, p_mean = binned_mean(z, p, edges)
    p_ref = 1000.0 * 9.81 * (top - centres)
    error = np.abs(p_mean - p_ref) / (1000.0 * 9.81 * top)
    assert error.max() < 0.02, error
    (t0, s0), (t1, s1) = [(t, fluid(s)) for t, s in run if t >= 2.0][0], (run[-1][0], fluid(run[-1][1]))
    drift = np.linalg.norm(s1["position"] - s0["position"], axis=1).max() / (t1 - t0)
    assert drift < 0.1 * dp, drift
    np.testing.assert_array_equal(s1["kind"], 0)


def test_poiseuille_transient_and_steady_profile(tmp_path):
    """Morris et al. (1997): the start-up follows the series solution and the steady parabola within 2%."""
    _, h5 = run_case(CASES / "poiseuille.toml", tmp_path)
    u_max = 1e-4 * 1e-3 ** 2 / (8 * 1e-6)
    errors = {}
    for t, s in frames(h5)[1:]:
        f = fluid(s)
        u_ref = poiseuille_series(f["position"][:, 1], t, 1e-4, 1e-6, 1e-3)
        errors[round(t, 3)] = math.sqrt(np.mean((f["velocity"][:, 0] - u_ref) ** 2)) / u_max
        assert np.abs(f["velocity"][:, 1]).max() < 0.01 * u_max
    assert max(errors.values()) < 0.02, errors
    # the transient really is resolved: at t = 0.1 s the flow is at about 60% of steady state
    assert 0.5 < np.mean(poiseuille_series(np.linspace(0, 1e-3, 101), 0.1, 1e-4, 1e-6, 1e-3)) / (2 / 3 * u_max) < 0.7


def test_laminar_open_channel_profile(tmp_path):
    """Nusselt film down a slope with a free surface: steady u(z) within 3% (L2 / u_max)."""
    _, h5 = run_case(CASES / "open_channel_laminar.toml", tmp_path)
    with h5py.File(h5) as f:
        derived = json.loads(f.attrs["derived"])
    g_x, nu = derived["gravity"][0], 1e-3
    for t, s in frames(h5):
        if t < 0.4:
            continue
        f = fluid(s)
        z = f["position"][:, 1]
        depth = np.sum(derived["mass"] / f["density"]) / 0.008  # fluid volume per unit bed length
        u_ref = film_profile(z, depth, g_x, nu)
        error = math.sqrt(np.mean((f["velocity"][:, 0] - u_ref) ** 2)) / u_ref.max()
        assert error < 0.03, (t, error)


def test_dam_break_front_and_mass(tmp_path):
    """Martin & Moyce (1952), n^2 = 2, at dx = a/25: the surge front up to the wall impact; exact mass."""
    _, h5 = run_case(CASES / "dam_break.toml", tmp_path, {"particles.spacing": 0.04, "time.end": 0.75,
                                                          "output.interval": 0.025})
    run = frames(h5)
    T = np.array([t * math.sqrt(2 * 9.81 / 1.0) for t, _ in run])
    front = np.array([fluid(s)["position"][:, 0].max() for _, s in run])
    reference = martin_moyce(DATA / "martin_moyce_1952.csv")
    before_impact = reference[reference[:, 1] < 4.0]
    relative = np.interp(before_impact[:, 0], T, front) / before_impact[:, 1] - 1.0
    late = before_impact[:, 0] >= 2.2
    # after the gate-release phase the front is within 10%; earlier it leads the experiment by up to
    # 20%, as every numerical model does (the experiment's release took a finite time)
    assert np.abs(relative[late]).max() < 0.10, relative
    assert np.abs(relative).max() < 0.20, relative
    with h5py.File(h5) as f:
        counts = f["diagnostics/particle_count"][:]
        mass = f.attrs["mass"]
        n_fluid = json.loads(f.attrs["derived"])["n_fluid"]
    assert np.all(counts == n_fluid) and all(len(fluid(s)["density"]) == n_fluid for _, s in run)
    # one particle per dp^2 of the column (whole rows of the hexagonal lattice)
    assert mass * n_fluid == pytest.approx(1000.0 * 1.0 * 2.0, rel=0.02)
