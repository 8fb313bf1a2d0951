"""Rough-bed channel terms: bed drag, mixing length, Smagorinsky, the velocity gradient, statistics, profiles."""
import math

import numpy as np
import pytest
import taichi as ti

from helpers import CASES, run_case
from taichi_sph.assemble import build_solver
from taichi_sph.config import load
from taichi_sph.physics.bed_drag import make_bed_drag
from taichi_sph.physics.turbulence import make_eddy_viscosity




def test_bed_drag_magnitude_and_zone_edge():
    cd, rd, ds, dp = 0.5, 0.012, 0.024, 0.002
    drag = make_bed_drag(cd, rd, ds, dp, 0.0, False, 2)
    streamwise = make_bed_drag(cd, rd, ds, dp, 0.0, True, 2)

    @ti.kernel
    def probe(z: ti.f64, only_x: ti.i32) -> ti.types.vector(2, ti.f64):
        v = ti.Vector([0.2, 0.05])
        a = ti.Vector([0.0, 0.0])
        if only_x:
            a = streamwise(v, z)
        else:
            a = drag(v, z)
        return a

    speed = math.hypot(0.2, 0.05)
    expected = -cd * (dp / (ds * dp)) * speed * np.array([0.2, 0.05]) / 2  # -Cd (A_d/A_tau) u|u| / 2
    np.testing.assert_allclose(probe(0.005, 0), expected, rtol=1e-12)
    np.testing.assert_allclose(probe(rd, 0), 0.5 * expected, rtol=1e-12)  # half the particle is in the zone
    np.testing.assert_allclose(probe(rd + dp, 0), [0.0, 0.0], atol=0)
    np.testing.assert_allclose(probe(0.005, 1), [-cd / ds * 0.2 * 0.2 / 2, 0.0], rtol=1e-12)


def _closure(model, **kw):
    params = dict(kappa=0.41, z0=0.006, bed=0.0, strain="du_dz", cs=0.15, filter_width=0.002,
                  isotropic_constant=0.0066, dim=2)
    params.update(kw)
    f = make_eddy_viscosity(model, **params)

    @ti.kernel
    def probe(dudz: ti.f64, dwdx: ti.f64, z: ti.f64, surface: ti.f64) -> ti.types.vector(3, ti.f64):
        g = ti.Matrix([[0.0, dudz], [dwdx, 0.0]])
        s, nu_t, k, l_m = f(g, z, surface)
        return ti.Vector([nu_t, k, l_m])

    return probe


def test_mixing_length_follows_nezu_rodi():
    probe = _closure("mixing_length")
    z0, surface = 0.006, 0.05
    for z in (0.01, 0.02, 0.04):
        nu_t, k, l_m = probe(4.0, 0.0, z, surface)
        expected = 0.41 * (z - z0) * math.sqrt(1 - (z - z0) / (surface - z0))
        assert l_m == pytest.approx(expected, rel=1e-12)
        assert nu_t == pytest.approx(expected ** 2 * 4.0, rel=1e-12)
        assert k == pytest.approx(nu_t * 4.0 / 0.3, rel=1e-12)  # |S| = |du/dz| for simple shear
    assert probe(4.0, 0.0, 0.004, surface)[0] == 0.0  # below z0
    assert probe(-4.0, 0.0, 0.02, surface)[0] > 0.0  # |du/dz|
    full = _closure("mixing_length", strain="strain_rate")
    nu_du, _, _ = probe(4.0, 2.0, 0.02, surface)
    nu_s, _, _ = full(4.0, 2.0, 0.02, surface)
    assert nu_s == pytest.approx(nu_du * 6.0 / 4.0, rel=1e-12)  # |S| = |du/dz + dw/dx|


def test_smagorinsky_eddy_viscosity():
    probe = _closure("smagorinsky")
    nu_t, k, l_m = probe(10.0, 0.0, 0.02, 0.05)
    assert nu_t == pytest.approx((0.15 * 0.002) ** 2 * 10.0, rel=1e-12)
    assert k == pytest.approx(0.0066 * 0.002 ** 2 * 100.0, rel=1e-12)
    assert l_m == 0.0


def test_corrected_velocity_gradient_is_exact_for_linear_shear():
    config = load(CASES / "nichols.toml", {"particles.spacing": 0.004, "turbulence.model": "smagorinsky"})
    _, _, s = build_solver(config)
    state = s.state()
    z = state["position"][:, 1]
    v = np.zeros_like(state["velocity"])
    v[: s.n_fluid, 0] = 3.0 * z[: s.n_fluid]
    s.load_state(state["position"], v, state["density"], state["acceleration"])
    s.compute_forces()
    grad = s.velocity_gradient.to_numpy()[: s.n_fluid]
    zf = z[: s.n_fluid]
    interior = (zf > 0.012) & (zf < 0.05 - 0.012)
    np.testing.assert_allclose(grad[interior, 0, 1], 3.0, rtol=1e-6)
    np.testing.assert_allclose(grad[interior, 1, 0], 0.0, atol=1e-6)
    nu = s.eddy_viscosity.to_numpy()[: s.n_fluid]
    np.testing.assert_allclose(nu[interior], (0.15 * 0.004) ** 2 * 3.0, rtol=1e-6)
    # a uniform eddy viscosity on a linear profile exerts no net force in the interior; the bed drag does
    acc = s.acceleration.to_numpy()[: s.n_fluid]
    deep_interior = (zf > 0.02) & (zf < 0.03)
    np.testing.assert_allclose(acc[deep_interior, 0], s.spec.gravity[0], atol=2e-3)


def test_channel_statistics_and_profiles_command(tmp_path, capsys):
    from taichi_sph.cli import main

    overrides = {"particles.spacing": 0.005, "time.end": 0.2, "statistics.start_time": 0.05,
                 "statistics.averaging_time": 0.1, "statistics.sample_every": 5, "output.interval": 0.1}
    summary, h5 = run_case(CASES / "nichols.toml", tmp_path, overrides)
    assert summary.stopped_by == "statistics complete" and summary.end_time < 0.2
    from taichi_sph.analysis.channel import checks, closure_model, load_statistics, spin_up_time
    stats = load_statistics(h5)
    p, s = stats["profiles"], stats["scalars"]
    assert s["samples"] >= 10 and s["turbulence"] == "mixing_length"
    assert s["depth"] == pytest.approx(0.05, rel=0.02)
    filled = p["samples_per_bin"] > 0
    assert np.all(p["u"][filled] > 0) and np.nanmax(p["mixing_length"]) > 0.005
    c = checks(stats)
    assert 0.0 < c["drag_share"] < 2.0
    # the stress the pair forces carry: across the top of the fluid only the walls' pairs are left, the bed's
    # friction (fluid-fluid pairs cancel in the sums from the bed up); across the zone top, the weight of the
    # water above it along the slope within 10% (the run starts on its equilibrium, close to steady)
    top = np.flatnonzero(filled)[-1]
    assert p["pair_stress"][top] == pytest.approx(-s["wall_friction"] / 1000.0, rel=1e-6, abs=1e-12)
    assert c["zone_top_m"] == pytest.approx(0.015)  # bins of dp = 5 mm: the first top above Rd = 12 mm
    assert c["pair_stress_zone_top"] == pytest.approx((s["depth"] - c["zone_top_m"]) / s["depth"], rel=0.1), c
    assert abs(c["pressure_stress_zone_top"]) < c["pair_stress_zone_top"]
    # the 1D model read back from the run is the one it ran; 0.2 s after the start its particles still sit in
    # lattice rows, so the bins sample z unevenly and the comparison says so (the slow tests compare)
    model = closure_model(h5)
    assert model == {"g_x": pytest.approx(9.81 * 0.004, rel=1e-3), "nu0": 1e-6, "model": "mixing_length", "kappa": 0.41,
                     "z0": 0.0067, "smagorinsky_length": pytest.approx(0.15 * 0.005), "drag_coefficient": 0.5,
                     "zone_thickness": 0.012, "sphere_diameter": 0.024, "dp": 0.005}
    with_model = checks(stats, model)
    assert np.isfinite(with_model["equilibrium_max_deviation"]) and with_model["sampling_nonuniformity"] > 0.2
    # where in each bin the samples sat: inside the bin, and (lattice rows 5 mm apart in 5 mm bins) about one
    # height per bin, so their spread is far below that of samples spread evenly (width / sqrt(12))
    lows = p["z"][filled] - 0.0025
    assert np.all((p["sample_height"][filled] >= lows) & (p["sample_height"][filled] <= lows + 0.005))
    assert np.median(p["sample_height_rms"][filled]) < 0.2 * 0.005 / math.sqrt(12.0)
    assert spin_up_time(h5) < 0.01  # started on its equilibrium: U within 1% of its average from the first steps
    out = tmp_path / "profiles"
    assert main(["profiles", str(h5.parent), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "nichols (mixing_length)" in text and "across the zone top the pair forces carry" in text
    csv = np.genfromtxt(out / "nichols_profiles.csv", delimiter=",", names=True)
    assert len(csv) == filled.sum() and np.allclose(csv["u"], p["u"][filled], rtol=1e-6)
    assert (out / "profiles.png").stat().st_size > 10_000 and (out / "checks.csv").exists()


def test_profiles_command_rejects_runs_without_statistics(tmp_path, capsys):
    from taichi_sph.cli import main

    run_case(CASES / "poiseuille.toml", tmp_path, {"time.end": 0.01})
    assert main(["profiles", str(tmp_path / "run")]) == 2
    assert "no /statistics" in capsys.readouterr().err


def test_equilibrium_profile_reduces_to_the_laminar_film():
    from taichi_sph.analysis.references import film_profile
    from taichi_sph.equilibrium import equilibrium_profile

    z = np.linspace(0.0, 0.01, 11)
    u = equilibrium_profile(z, depth=0.01, g_x=0.1, nu0=1e-3, model="none", kappa=0.41, z0=0.0,
                            smagorinsky_length=0.0, drag_coefficient=0.0, zone_thickness=0.002,
                            sphere_diameter=0.024, dp=0.001)
    np.testing.assert_allclose(u, film_profile(z, 0.01, 0.1, 1e-3), rtol=1e-3, atol=1e-6)


def _film_spin_up(z, depth, g_x, nu, start, end, terms=400):
    """The laminar film started from rest, u_t = g_x + nu u_zz (u = 0 at the bed, no stress at the surface),
    averaged over start <= t <= end: the steady film less its sine series, u_s - sum b_n sin(l_n z) e^(-nu l_n^2 t)
    with l_n = (2n + 1) pi / (2 H) and b_n = 2 g_x / (H nu l_n^3) (separation of variables)."""
    steady = g_x / nu * (depth * z - 0.5 * z ** 2)
    for n in range(terms):
        lam = (2 * n + 1) * math.pi / (2 * depth)
        rate = nu * lam ** 2
        decay = math.exp(-rate * start) if end == start else (math.exp(-rate * start) - math.exp(-rate * end)) / (rate * (end - start))
        steady = steady - 2 * g_x / (depth * nu * lam ** 3) * np.sin(lam * z) * decay
    return steady


@pytest.mark.parametrize("depth, nu, start, end", [(0.01, 1e-6, 5.0, 5.0), (0.01, 1e-6, 2.0, 20.0),
                                                   (0.004, 4e-6, 0.5, 1.5)])
def test_spin_up_profile_is_the_laminar_film_started_from_rest(depth, nu, start, end):
    """The 1D model marched in time from rest (equilibrium.spin_up_profile), with neither drag nor eddy
    viscosity, against the film's series solution, at an instant and averaged over a window: within 0.5% of
    the surface speed at every height. Twice the viscosity or a window twice as long misses by 10% or more."""
    from taichi_sph.equilibrium import spin_up_profile

    z = np.linspace(0.0, depth, 21)
    keywords = dict(depth=depth, g_x=0.01, model="none", kappa=0.41, z0=0.0, smagorinsky_length=0.0,
                    drag_coefficient=0.0, zone_thickness=0.001, sphere_diameter=0.024, dp=0.001)
    exact = _film_spin_up(z, depth, 0.01, nu, start, end)
    dt = depth ** 2 / nu / 2000
    u = spin_up_profile(z, start, end, nu0=nu, dt=dt, **keywords)
    np.testing.assert_allclose(u, exact, atol=0.005 * exact.max())
    assert np.abs(spin_up_profile(z, start, end, nu0=2 * nu, dt=dt, **keywords) - exact).max() > 0.1 * exact.max()
    longer = _film_spin_up(z, depth, 0.01, nu, start, start + 2 * (end - start) + 2.0)
    assert np.abs(u - longer).max() > 0.1 * exact.max()


def test_spin_up_profile_settles_on_the_equilibrium():
    """The rough-bed model from rest (drag, mixing length, viscosity): over its first 0.5 s the water above the
    zone accelerates freely (no shear yet), its mean g_x t / 2 over the window, and the drag holds the zone
    back; by 60-70 s it is u_1D to 1e-4 u*, so the time march and the
    steady solve are the same equations; a start at 0.3 m/s reaches it too."""
    from taichi_sph.equilibrium import equilibrium_profile, spin_up_profile

    model = _model(0.03924, 0.0067, 0.41, 0.012, 0.002)
    z = np.linspace(0.001, 0.049, 25)
    u_eq = equilibrium_profile(z, depth=0.0497, surface=0.0509, **model)
    u_star = math.sqrt(0.03924 * 0.0497)
    early = spin_up_profile(z, 0.0, 0.5, depth=0.0497, surface=0.0509, **model)
    above = z > 0.014
    np.testing.assert_allclose(early[above], 0.03924 * 0.25, rtol=1e-4)
    assert np.all(early[z < 0.011] < 0.99 * 0.03924 * 0.25)
    for speed in (0.0, 0.3):
        late = spin_up_profile(z, 60.0, 70.0, depth=0.0497, surface=0.0509, initial_velocity=speed, **model)
        assert np.abs(late - u_eq).max() < 1e-4 * u_star
    with pytest.raises(ValueError, match="start <= end"):
        spin_up_profile(z, 2.0, 1.0, depth=0.0497, **model)


def test_equilibrium_profile_balances_drag_and_gravity():
    """Drag over the zone plus bed friction equals g_x H in the steady 1D model (1% would catch a drag off by
    a factor of two, or a stress lost at the zone edge)."""
    from taichi_sph.equilibrium import equilibrium_profile

    z = np.linspace(0.0, 0.05, 2001)
    u = equilibrium_profile(z, depth=0.05, g_x=0.03924, nu0=1e-6, model="mixing_length", kappa=0.41, z0=0.0067,
                            smagorinsky_length=0.0, drag_coefficient=0.5, zone_thickness=0.012,
                            sphere_diameter=0.024, dp=0.002)
    zone = np.clip((0.012 - (z - 0.001)) / 0.002, 0.0, 1.0)
    drag = 0.5 * 0.5 / 0.024 * zone * u * u
    bed_friction = 1e-6 * (u[1] - u[0]) / (z[1] - z[0])
    total = np.sum(0.5 * (drag[1:] + drag[:-1]) * np.diff(z)) + bed_friction
    assert total == pytest.approx(0.03924 * 0.05, rel=0.01)



@pytest.mark.parametrize("share", [0.25, 0.6])
def test_equilibrium_profile_with_an_extra_stress_is_the_film_of_the_rest(share):
    """A stress carried by other means (extra_stress, e.g. a run's resolved Reynolds stress) leaves the closure
    the rest: with extra_stress = a g_x (H - z) the laminar film is that of g_x (1 - a), within 0.1%. A source
    of the wrong sign, a factor of two or a top half cell counted whole fails it."""
    from taichi_sph.analysis.references import film_profile
    from taichi_sph.equilibrium import equilibrium_profile

    z = np.linspace(0.0, 0.01, 11)
    u = equilibrium_profile(z, depth=0.01, g_x=0.1, nu0=1e-3, model="none", kappa=0.41, z0=0.0,
                            smagorinsky_length=0.0, drag_coefficient=0.0, zone_thickness=0.002,
                            sphere_diameter=0.024, dp=0.001, extra_stress=lambda x: share * 0.1 * (0.01 - x))
    np.testing.assert_allclose(u, film_profile(z, 0.01, 0.1 * (1.0 - share), 1e-3), rtol=1e-3, atol=1e-6)


def test_equilibrium_profile_balances_a_scaled_drag_and_an_extra_acceleration():
    """With the drag law scaled along z (drag_scale) and an acceleration added along z (extra_acceleration),
    the scaled drag over the zone plus bed friction still carries all of the forcing, int (g_x + a) dz, within
    1%; and the scale moves the profile (a scaled drag taken as the unscaled one fails)."""
    from taichi_sph.equilibrium import equilibrium_profile

    z = np.linspace(0.0, 0.05, 2001)
    scale = lambda x: 0.8 + 10.0 * x  # noqa: E731  (0.8 at the bed, 0.92 at the zone top)
    extra = lambda x: 0.01 * np.cos(60.0 * x)  # noqa: E731
    model = dict(g_x=0.03924, nu0=1e-6, model="mixing_length", kappa=0.41, z0=0.0067, smagorinsky_length=0.0,
                 drag_coefficient=0.5, zone_thickness=0.012, sphere_diameter=0.024, dp=0.002)
    u = equilibrium_profile(z, depth=0.05, drag_scale=scale, extra_acceleration=extra, **model)
    zone = np.clip((0.012 - (z - 0.001)) / 0.002, 0.0, 1.0)
    drag = 0.5 * 0.5 / 0.024 * scale(z) * zone * u * u
    bed_friction = 1e-6 * (u[1] - u[0]) / (z[1] - z[0])
    trapezoid = lambda f: np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(z))  # noqa: E731
    assert trapezoid(drag) + bed_friction == pytest.approx(trapezoid(0.03924 + extra(z)), rel=0.01)
    plain = equilibrium_profile(z, depth=0.05, extra_acceleration=extra, **model)
    assert u[-1] / plain[-1] - 1 > 0.02


# (depth, g_x, z0, kappa, zone thickness, dp): the shipped case and two off it
CLOSURES = [(0.05, 0.03924, 0.0067, 0.41, 0.012, 0.002), (0.08, 0.02, 0.012, 0.41, 0.02, 0.003),
            (0.03, 0.06, 0.004, 0.35, 0.008, 0.001)]


def _model(g_x, z0, kappa, zone, dp, drag_coefficient=0.5):
    return dict(g_x=g_x, nu0=1e-6, model="mixing_length", kappa=kappa, z0=z0, smagorinsky_length=0.0,
                drag_coefficient=drag_coefficient, zone_thickness=zone, sphere_diameter=0.024, dp=dp)


@pytest.mark.parametrize("depth, g_x, z0, kappa, zone, dp", CLOSURES)
def test_closure_implies_its_log_law_slope(depth, g_x, z0, kappa, zone, dp):
    """The closure's own uniform flow (the 1D equilibrium) is a log law in z - z0 with
    kappa_fit = kappa sqrt(H / (H - z0)) (analysis.channel.closure_kappa), not kappa: the 2- and 3-parameter
    fits find that slope within 1% and d = z0 within 0.1 mm, and kappa itself is 4-8% away."""
    from taichi_sph.analysis.channel import closure_kappa, fit_log_law
    from taichi_sph.equilibrium import equilibrium_profile

    z = np.linspace(0.0, depth, 2001)
    u = equilibrium_profile(z, depth=depth, **_model(g_x, z0, kappa, zone, dp))
    u_star, fit = math.sqrt(g_x * depth), (z > zone + 2 * dp) & (z < 0.8 * depth)
    implied = closure_kappa(kappa, depth, z0)
    assert implied / kappa - 1 > 0.035
    two = fit_log_law(z[fit], u[fit], u_star, displacement=z0)
    three = fit_log_law(z[fit], u[fit], u_star)
    assert two["kappa"] == pytest.approx(implied, rel=0.01)
    assert three["kappa"] == pytest.approx(implied, rel=0.01) and not three["at_bound"]
    assert three["displacement"] == pytest.approx(z0, abs=1e-4)


def test_log_law_fit_recovers_slope_and_displacement():
    """u = (u*/kappa) ln((z - d)/ks) + C is found again from 12 points: kappa and d exactly by the 3-parameter
    fit, and a 2-parameter fit with the wrong d (2 d) misses kappa."""
    from taichi_sph.analysis.channel import fit_log_law

    z = np.linspace(0.015, 0.04, 12)
    u = 0.044 / 0.38 * np.log((z - 0.004) / 0.024) + 0.044 * 8.5
    three = fit_log_law(z, u, 0.044)
    assert three["kappa"] == pytest.approx(0.38, rel=1e-5) and three["displacement"] == pytest.approx(0.004, abs=1e-7)
    assert fit_log_law(z, u, 0.044, displacement=0.004)["kappa"] == pytest.approx(0.38, rel=1e-9)
    assert abs(fit_log_law(z, u, 0.044, displacement=0.008)["kappa"] / 0.38 - 1) > 0.1


def _statistics(u_of_z, depth=0.0497, surface=0.0509, g_x=0.03924, z0=0.0067, kappa=0.41, zone=0.012, dp=0.002):
    """The statistics of an ideal channel run: velocity u_of_z(z) (bin-averaged), the stress g_x (H - z)
    all carried by the model above the zone, the Nezu & Rodi mixing length at ``surface``."""
    from taichi_sph.physics.turbulence import mixing_length

    z = (np.arange(30) + 0.5) * dp
    total = np.where(z < depth, g_x * (depth - z), 0.0)
    zero = np.zeros_like(z)
    profiles = {"z": z, "u": u_of_z, "total_stress": total, "model_stress": total, "reynolds_stress": zero,
                "mixing_length": mixing_length(z, surface, kappa, z0), "samples_per_bin": np.where(z < depth, 100.0, 0.0)}
    scalars = {"depth": depth, "zone_thickness": zone, "g_x": g_x, "z0": z0, "kappa": kappa, "roughness": 0.024,
               "log_law_constant": 8.5, "turbulence": "mixing_length", "bed_shear_drag": g_x * depth * 1000,
               "wall_friction": 0.0, "body_force": g_x * depth * 1000, "bulk_velocity": 0.3, "samples": 100,
               "start_time": 1.0}
    return {"name": "ideal", "profiles": profiles, "scalars": scalars}


def test_channel_checks_tell_a_wrong_solver_from_its_closure():
    """checks() against the closure's equilibrium: the equilibrium itself passes (0 departure, slope ratio 1,
    the surface found again from l_m); the flows of a solver with twice the eddy viscosity, twice the bed
    drag or half the zone fail both the 0.05 u* departure and the slope where they should."""
    from taichi_sph.analysis.channel import bin_averaged_equilibrium, checks

    model = _model(0.03924, 0.0067, 0.41, 0.012, 0.002)
    base = _statistics(None)
    u_eq, _ = bin_averaged_equilibrium(base, model, surface=0.0509)
    good = checks(_statistics(u_eq), model)
    assert good["surface_closure_m"] == pytest.approx(0.0509, abs=1e-6)
    assert good["equilibrium_max_deviation"] < 1e-6 and good["kappa_fit_vs_closure"] == pytest.approx(1.0, abs=1e-6)
    assert good["kappa_closure"] == pytest.approx(0.41 * math.sqrt(0.0497 / (0.0497 - 0.0067)))
    assert np.isnan(checks(_statistics(u_eq))["equilibrium_max_deviation"])  # no model, no comparison

    # twice the eddy viscosity is kappa sqrt(2) in l_m: a slope 1/sqrt(2) as steep
    wrong_nu_t, _ = bin_averaged_equilibrium(base, model | {"kappa": 0.41 * math.sqrt(2)}, surface=0.0509)
    c = checks(_statistics(wrong_nu_t), model)
    assert c["kappa_fit_vs_closure"] == pytest.approx(math.sqrt(2), rel=0.02) and c["equilibrium_max_deviation"] > 0.5
    for wrong in ({"drag_coefficient": 1.0}, {"zone_thickness": 0.006}):
        u, _ = bin_averaged_equilibrium(base, model | wrong, surface=0.0509)
        assert checks(_statistics(u), model)["equilibrium_max_deviation"] > 0.3


def test_channel_checks_compare_a_run_from_rest_with_the_closures_own_spin_up():
    """A run from rest averaged over 10-14 s, when the closure's own flow is still spinning up: if it follows
    that spin-up exactly, the equilibrium comparison fails by what the closure itself lacks
    (closure_window_deviation, above 0.05 u*), while the transient comparison passes (0). Averaged over
    60-64 s the closure is steady (below 1e-3 u*). A run started on u_1D has 0; an unknown start gives NaN."""
    from taichi_sph.analysis.channel import bin_averaged, bin_averaged_equilibrium, checks
    from taichi_sph.equilibrium import spin_up_profile

    model = _model(0.03924, 0.0067, 0.41, 0.012, 0.002)
    g_x = model.pop("g_x")

    def window(start, end, u=None):
        stats = _statistics(u)
        stats["scalars"]["start_time"] = start
        stats["profiles"]["sample_time"] = np.linspace(start, end, 50)
        return stats

    early = window(10.0, 14.0)
    spin = bin_averaged(early, lambda x: spin_up_profile(x, 10.0, 14.0, depth=0.0497, surface=0.0509, g_x=g_x,
                                                         **model))[0]
    full = model | {"g_x": g_x}
    c = checks(window(10.0, 14.0, spin), full, 0.0)
    assert c["closure_window_deviation"] > 0.05 and c["transient_max_deviation"] < 1e-9
    assert c["equilibrium_max_deviation"] == pytest.approx(c["closure_window_deviation"], rel=1e-6)
    u_eq, _ = bin_averaged_equilibrium(early, full, surface=0.0509)
    late = checks(window(60.0, 64.0, u_eq), full, 0.0)
    assert late["closure_window_deviation"] < 1e-3 and late["transient_max_deviation"] < 1e-3
    on = checks(window(10.0, 14.0, u_eq), full, "equilibrium")
    assert on["closure_window_deviation"] == 0.0 and on["transient_max_deviation"] == on["equilibrium_max_deviation"]
    assert np.isnan(checks(window(10.0, 14.0, u_eq), full)["transient_max_deviation"])


def test_bins_are_averaged_where_their_samples_sat():
    """channel.bin_averaged: with the samples' mean height and rms per bin stored, a profile quadratic over each
    bin is averaged exactly however the samples sat (two-point rule at mean -+ rms); without them, as samples
    spread evenly; for samples spread evenly (rms = width / sqrt(12)) it is the bin's exact mean. A
    comparison that ignores where rows sit in the bins is off by u' times the rows' offset (checked: > 0.3 of
    the quadratic's change across a bin)."""
    from taichi_sph.analysis.channel import bin_averaged

    stats = _statistics(None)
    z, width = stats["profiles"]["z"], 0.002
    quadratic = lambda x: 0.1 + 40.0 * x - 300.0 * x ** 2  # noqa: E731
    rows = np.where(np.arange(z.size) % 2 == 0, z - 0.4 * width, z + 0.3 * width)  # rows off the centres
    # two rows per bin at rows -+ 0.2 mm: their mean height is the row's, their rms 0.2 mm
    mean, rms = rows, np.full(z.size, 0.0002)
    exact = 0.5 * (quadratic(mean - rms) + quadratic(mean + rms))
    with_heights = _statistics(None)
    with_heights["profiles"] |= {"sample_height": mean, "sample_height_rms": rms}
    got, _ = bin_averaged(with_heights, quadratic)
    inside = z < 0.0497 - width
    np.testing.assert_allclose(got[inside], exact[inside], rtol=1e-12)
    even, _ = bin_averaged(stats, quadratic)
    assert np.max(np.abs(even[inside] - exact[inside])) > 0.3 * 40.0 * width * 0.3
    spread = _statistics(None)
    spread["profiles"] |= {"sample_height": z, "sample_height_rms": np.full(z.size, width / math.sqrt(12.0))}
    bin_mean = quadratic(z) - 600.0 * width ** 2 / 24.0  # the quadratic's exact mean over each bin
    np.testing.assert_allclose(bin_averaged(spread, quadratic)[0][inside], bin_mean[inside], rtol=1e-12)
    np.testing.assert_allclose(even[inside], bin_mean[inside], rtol=1e-5)


def test_write_checks_takes_every_runs_keys(tmp_path):
    from taichi_sph.analysis.channel import write_checks

    write_checks([{"run": "a", "x": 0.5}, {"run": "b", "y": 2}], tmp_path / "checks.csv")
    assert (tmp_path / "checks.csv").read_text().splitlines() == ["run,x,y", "a,0.5,", "b,,2"]


def test_steady_state_detection_uses_the_trend_over_the_window():
    from collections import deque
    from types import SimpleNamespace

    from taichi_sph.statistics import ChannelStatistics

    def detector():
        d = ChannelStatistics.__new__(ChannelStatistics)
        d.settings = SimpleNamespace(steady_window=1.0, steady_tolerance=0.005)
        d.history = deque()
        return d

    rise_and_fall, flat, drifting = detector(), detector(), detector()
    times = np.arange(0.0, 1.5, 0.01)
    hits = {"rise_and_fall": [], "flat": [], "drifting": []}
    for t in times:
        hits["rise_and_fall"].append(rise_and_fall._steady(t, 0.3 + 0.01 * math.sin(2 * math.pi * t)))
        hits["flat"].append(flat._steady(t, 0.3 + 1e-5 * math.sin(40 * t)))
        hits["drifting"].append(drifting._steady(t, 0.3 * (1 - 0.01 * t)))  # 1% per second
    assert not any(hits["rise_and_fall"][:101])  # same value at t = 0 and t = 1, but not steady
    assert not any(hits["drifting"])
    assert not any(hits["flat"][:99]) and all(hits["flat"][100:])  # needs a full window first
