"""The rough-bed channel run to steady state: slow (minutes each).

The runs of cases/studies/nichols_start.toml: the mixing-length case from its closure's 1D equilibrium (as
shipped) and from rest (fluid.initial_profile = "uniform"), so that the steady state it is checked in is not
its initial condition, and from rest at H = 40 mm and S0 = 0.008, to show the checks are not tuned to the
shipped case; all at the shipped dp = 2 mm in a periodic reach of one depth (the case has two: a run from rest
takes 30 s of flow). What each check tests is in taichi_sph.analysis.channel.checks.
"""
import numpy as np
import pytest

from helpers import CASES, run_case
from taichi_sph.analysis.channel import checks, closure_model, load_statistics, spin_up_time
from taichi_sph.study import load_study

pytestmark = pytest.mark.slow

RUNS = ["from_equilibrium", "from_rest", "off_shipped"]


def _measured(tmp_path_factory, index):
    run = load_study(CASES / "studies" / "nichols_start.toml").runs[index]
    overrides = {k: v for k, v in run.overrides.items() if k != "output.directory"}
    _, h5 = run_case(CASES / "nichols.toml", tmp_path_factory.mktemp(RUNS[index]), overrides)
    stats = load_statistics(h5)
    return {"checks": checks(stats, closure_model(h5)), "stats": stats, "spin_up_s": spin_up_time(h5)}


@pytest.fixture(scope="module")
def from_equilibrium(tmp_path_factory):
    return _measured(tmp_path_factory, 0)


@pytest.fixture(scope="module")
def from_rest(tmp_path_factory):
    return _measured(tmp_path_factory, 1)


@pytest.fixture(scope="module")
def off_shipped(tmp_path_factory):
    return _measured(tmp_path_factory, 2)


@pytest.fixture(scope="module")
def smagorinsky(tmp_path_factory):
    _, h5 = run_case(CASES / "nichols_smagorinsky.toml", tmp_path_factory.mktemp("smag"))
    return checks(load_statistics(h5))


@pytest.mark.parametrize("run", RUNS)
def test_force_balance(run, request):
    """Time-averaged drag over the zone plus wall friction equals rho g S0 H within 5%: momentum is conserved
    and the run is steady (a solver losing half the drag would read 0.5 or a flow still accelerating)."""
    assert request.getfixturevalue(run)["checks"]["force_balance"] == pytest.approx(1.0, abs=0.05)


@pytest.mark.parametrize("run", RUNS)
def test_total_stress_is_linear_above_the_zone(run, request):
    """The stress the solver computes (model + resolved + viscous) is the one that carries the momentum,
    g S0 (H - z), within 0.1 u*^2 above the zone (twice or half the modelled stress would be off by 0.5)."""
    assert request.getfixturevalue(run)["checks"]["total_stress_max_deviation"] < 0.10


@pytest.mark.parametrize("run", RUNS)
def test_log_law_slope_is_the_one_the_closure_implies(run, request):
    """The fitted log-law slope of the SPH profile against the same fit of the closure's 1D equilibrium (the
    closure implies kappa sqrt(H/(H - z0)), not kappa): within 5% (measured 0.9-1.6%), where twice the eddy
    viscosity the closure asks for gives sqrt(2); the 3-parameter fit (displacement height free) finds d within
    1 mm of z0 (measured 6.5-6.7 mm). This tests the stress divergence in the outer flow, not the offset."""
    c = request.getfixturevalue(run)["checks"]
    assert c["kappa_fit_vs_closure"] == pytest.approx(1.0, abs=0.05)
    assert c["kappa_fit"] == pytest.approx(c["kappa_closure"], rel=0.05)
    assert c["displacement_fit_m"] == pytest.approx(0.0067, abs=0.001) and not c["displacement_fit_at_bound"]


@pytest.mark.parametrize("run", RUNS)
def test_mean_profile_near_the_closure_equilibrium(run, request):
    """u(z) above the zone against the closure's own 1D equilibrium (the exact uniform flow of the same drag,
    mixing length and viscosity): measured 0.36-0.45 u* below it at dp = 2 mm, whatever the start (95%
    interval of u at the worst bin 0.01-0.03 u*). Bounded here at 0.6 u*, which twice the eddy viscosity
    (1.6 u*) or twice the drag (1.2 u*) would exceed; the study cases/studies/nichols_resolution.toml shows the
    departure falling with dp at order 1.6."""
    assert request.getfixturevalue(run)["checks"]["equilibrium_max_deviation"] < 0.6


@pytest.mark.xfail(strict=True, reason="the SPH profile sits 0.36-0.45 u* below the closure's 1D equilibrium at "
                                       "dp = 2 mm (docs/channel.md); the requirement is 0.05 u*")
@pytest.mark.parametrize("run", RUNS)
def test_mean_profile_meets_the_closure_equilibrium(run, request):
    """The requirement: u(z) within 0.05 u* of the closure's 1D equilibrium in every bin above the zone."""
    assert request.getfixturevalue(run)["checks"]["equilibrium_max_deviation"] < 0.05


def test_from_rest_the_run_spins_up_to_the_solvers_state(from_equilibrium, from_rest, off_shipped):
    """Started from rest, the bulk velocity comes to stay within 1% of its final mean after 3.3 U/(g S0)
    (25 s, H = 50 mm) and 3.5 U/(g S0) (15 s, H = 40 mm, S0 = 0.008): bounded at 2.5-4.5, so a spin-up twice
    as fast or slow fails. It settles near, not on, the state of the run started on the 1D equilibrium
    (measured: 0.02-0.07 u* above it, U 1.2% higher): within 0.15 u* and 2.5%, while the 1D equilibrium is
    0.39-0.45 u* away from both, so the steady state is the solver's, not the start's."""
    for run in (from_rest, off_shipped):
        s = run["stats"]["scalars"]
        assert 2.5 < run["spin_up_s"] / (s["bulk_velocity"] / s["g_x"]) < 4.5
    assert from_equilibrium["spin_up_s"] < 10.0
    rest, eq = from_rest["stats"], from_equilibrium["stats"]
    z, u_star = eq["profiles"]["z"], from_equilibrium["checks"]["friction_velocity_m_s"]
    above = (z > 0.013) & (z < 0.047)
    gap = np.abs(rest["profiles"]["u"][above] - eq["profiles"]["u"][above]) / u_star
    assert gap.max() < 0.15
    assert rest["scalars"]["bulk_velocity"] == pytest.approx(eq["scalars"]["bulk_velocity"], rel=0.025)


def test_model_stress_share(from_equilibrium):
    """The mixing-length model carries the shear stress at mid-depth (over 80% of the measured total)."""
    assert from_equilibrium["checks"]["model_stress_share_mid"] > 0.80


def test_smagorinsky_carries_far_less_modelled_stress(from_equilibrium, smagorinsky):
    """The reference study's conclusion: Cs = 0.15 cannot carry the turbulent shear stress."""
    mixing_length = from_equilibrium["checks"]
    assert mixing_length["model_stress_vs_required_mid"] == pytest.approx(1.0, abs=0.2)
    assert smagorinsky["model_stress_vs_required_mid"] < 0.2
    assert smagorinsky["bulk_velocity_m_s"] > mixing_length["bulk_velocity_m_s"]
    assert smagorinsky["log_law_rms_deviation"] > 2 * mixing_length["log_law_rms_deviation"]
