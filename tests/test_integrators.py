"""numerics.integrator: the leapfrog "verlet" against the symplectic default, its resets, restarts and limits."""
import numpy as np
import pytest

from helpers import CASES, DATA, frames, run_case
from taichi_sph.analysis import validation
from taichi_sph.config import ConfigError, load
from taichi_sph.simulation import SimulationError

DAM_BREAK = {"particles.spacing": 0.04, "time.end": 0.75, "output.interval": 0.025, "fluid.sound_speed": 200.0,
             "viscosity.artificial_alpha": 0.01}  # alpha c0 = 2 m/s, as the case ships at 400 m/s


def test_cfl_auto_follows_the_integrator():
    assert load(CASES / "dam_break.toml").time.cfl == 0.25
    assert load(CASES / "dam_break.toml", {"numerics.integrator": "verlet"}).time.cfl == 0.2
    assert load(CASES / "dam_break.toml", {"numerics.integrator": "verlet", "time.cfl": 0.1}).time.cfl == 0.1


def test_verlet_dam_break_front_matches_the_symplectic_one(tmp_path):
    """At dx = a/25 both integrators give the same surge front (measured: equal to 0.1% of z/a) and both
    pass the Martin & Moyce check of tests/test_physics.py."""
    fronts = {}
    for integrator in ("symplectic", "verlet"):
        _, h5 = run_case(CASES / "dam_break.toml", tmp_path / integrator, DAM_BREAK | {"numerics.integrator": integrator})
        fronts[integrator] = m = validation.dam_break_front(h5, DATA / "martin_moyce_1952.csv")
        assert np.abs(m["relative"]).max() < 0.20 and np.abs(m["shifted_relative"]).max() < 0.06, (integrator, m)
    np.testing.assert_allclose(fronts["verlet"]["computed"], fronts["symplectic"]["computed"], rtol=0.02)


def test_verlet_keeps_still_water_still(tmp_path):
    """Hydrostatic tank as shipped, with the leapfrog: from 4 s to 5 s the pressure within 0.5% of rho0 g H of the
    weight of the water above, drift under 0.2 dp/s (as tests/test_physics.py asks of the symplectic scheme)."""
    _, h5 = run_case(CASES / "hydrostatic.toml", tmp_path, {"numerics.integrator": "verlet"})
    m = validation.hydrostatic(h5, settle_time=4.0, drift_start=4.0)
    assert m["pressure_error_max"] < 0.005 and m["drift_in_dp_per_s"] < 0.2, m


def test_verlet_needs_its_second_time_level(tmp_path):
    """With a first-order step at every step (reset interval 1) the scheme is forward Euler on the acoustic
    waves and blows up; with the leapfrog's two levels (the default, 40) the same run holds."""
    settings = {"particles.spacing": 0.1, "time.end": 0.3, "numerics.integrator": "verlet"}
    with pytest.raises(SimulationError):
        run_case(CASES / "dam_break.toml", tmp_path / "euler", settings | {"numerics.verlet_reset_interval": 1})
    summary, _ = run_case(CASES / "dam_break.toml", tmp_path / "leapfrog", settings)
    assert summary.end_time == pytest.approx(0.3) and summary.diagnostics["max_density_error"] < 0.05


def test_verlet_restart_continues_the_uninterrupted_run(tmp_path):
    """A frame does not hold the leapfrog's second time level (v and rho of the step before), so a restart
    continues with a first-order step (as at every numerics.verlet_reset_interval): it agrees with the
    uninterrupted run to the scheme's accuracy, not to round-off (measured: 2.3e-6 dp in position after 0.1 s
    more at dp = 0.1 m). Writing frames itself changes nothing (tests/test_schedules.py)."""
    from taichi_sph.cli import main

    common = ["--dp", "0.1", "--quiet", "--wait", "passive", "--threads", "1"]
    full, part = tmp_path / "full", tmp_path / "part"
    overrides = tmp_path / "verlet.toml"
    text = (CASES / "dam_break.toml").read_text()
    assert "[numerics]" not in text  # the case leaves numerics at the defaults: the table is added here
    overrides.write_text(text + '\n[numerics]\nintegrator = "verlet"\n')
    case = str(overrides)
    assert main([case, "--out", str(full), "--t-end", "0.2"] + common) == 0
    assert main([case, "--out", str(part), "--t-end", "0.1"] + common) == 0
    assert main([case, "--restart", str(part / "run.h5"), "--t-end", "0.2"] + common) == 0
    a, b = frames(full / "run.h5"), frames(part / "run.h5")
    assert [t for t, _ in a] == pytest.approx([t for t, _ in b])
    for t_a, t_b in zip(a[:3], b[:3]):  # before the restart: the same run
        np.testing.assert_array_equal(t_a[1]["position"], t_b[1]["position"])
    moved = np.abs(a[-1][1]["position"] - a[2][1]["position"]).max()
    assert np.abs(b[-1][1]["position"] - a[-1][1]["position"]).max() <= 1e-5 * 0.1 < 1e-3 * moved
    speed = np.abs(a[-1][1]["velocity"]).max()
    assert np.abs(b[-1][1]["velocity"] - a[-1][1]["velocity"]).max() <= 1e-4 * speed
    assert np.abs(b[-1][1]["density"] - a[-1][1]["density"]).max() <= 1e-5 * 1000.0


@pytest.mark.parametrize("case, why", [("poiseuille.toml", "viscous time scale"), ("nichols.toml", "turbulence.model")])
def test_verlet_is_refused_where_it_is_unstable(case, why):
    """Measured: Poiseuille and the laminar film blew up within 21 steps (Mach guard); the eddy viscosity of
    the channel cases is the same kind of damping term."""
    with pytest.raises(ConfigError) as exc:
        load(CASES / case, {"numerics.integrator": "verlet"})
    assert "numerics.integrator" in str(exc.value) and why in str(exc.value)
