"""The reference study at its resolution (dp = 2 mm), run to steady state: slow (minutes each)."""
import pytest

from helpers import CASES, run_case
from taichi_sph.analysis.channel import checks, load_statistics

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def mixing_length(tmp_path_factory):
    _, h5 = run_case(CASES / "nichols.toml", tmp_path_factory.mktemp("ml"))
    return checks(load_statistics(h5))


@pytest.fixture(scope="module")
def smagorinsky(tmp_path_factory):
    _, h5 = run_case(CASES / "nichols_smagorinsky.toml", tmp_path_factory.mktemp("smag"))
    return checks(load_statistics(h5))


def test_force_balance(mixing_length):
    """Time-averaged drag over the zone plus wall friction equals rho g S0 H within 5%."""
    assert mixing_length["force_balance"] == pytest.approx(1.0, abs=0.05)


def test_total_stress_is_linear_above_the_zone(mixing_length):
    assert mixing_length["total_stress_max_deviation"] < 0.10


def test_log_law_slope_and_model_stress_share(mixing_length):
    assert mixing_length["kappa_fit"] == pytest.approx(0.41, rel=0.10)
    assert mixing_length["model_stress_share_mid"] > 0.80


def test_smagorinsky_carries_far_less_modelled_stress(mixing_length, smagorinsky):
    """The reference study's conclusion: Cs = 0.15 cannot carry the turbulent shear stress."""
    assert mixing_length["model_stress_vs_required_mid"] == pytest.approx(1.0, abs=0.2)
    assert smagorinsky["model_stress_vs_required_mid"] < 0.2
    assert smagorinsky["bulk_velocity_m_s"] > mixing_length["bulk_velocity_m_s"]
    assert smagorinsky["log_law_rms_deviation"] > 2 * mixing_length["log_law_rms_deviation"]
