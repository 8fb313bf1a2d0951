"""The backwater curve (benchmarks/backwater.py, cases/backwater.toml) and the hydraulics it is measured with.

What these check: the gradually varied flow integrator against Bresse's closed-form M1 curve for a wide
channel with Chezy friction (a wrong sign, a missing 1 - Fr^2 or a first-order step fails it), and the
closure's friction slope S_f(h, q) as the inverse of the 1D equilibrium's discharge at a depth and slope other
than the shipped ones (the secant iteration, not the closure). The slow run is the SPH flume off the shipped
values (dp = 2.5 mm, 1 m, a 62 mm tailwater, the split at 57 mm): its steady depth within 3% of the GVF curve
of the same closure, its depth at the inflow end as far above the normal depth as the curve's (within 10%:
the friction along the reach as the closure's), and the discharge out equal to the discharge in. It does not
test the curve's rise along the reach (1.9 mm here, under the 3%): the SPH depth stays level over it
(docs/boundaries.md, "Backwater").
"""
import math

import numpy as np
import pytest

from helpers import CASES, ROOT

from taichi_sph.analysis.hydraulics import gradually_varied_profile


def bresse_x(h, normal, critical, slope):
    """x(h) + const of the M1 curve of a wide channel with Chezy friction (Bresse 1860; Chow 1959, sec. 10-3)."""
    eta = np.asarray(h) / normal
    g = (np.log((eta - 1.0) ** 2 / (eta ** 2 + eta + 1.0)) / 6.0
         - np.arctan((2.0 * eta + 1.0) / math.sqrt(3.0)) / math.sqrt(3.0))  # int d eta / (eta^3 - 1)
    return normal / slope * (eta + (1.0 - (critical / normal) ** 3) * g)


def test_gradually_varied_profile_is_bresse_curve():
    q, slope, g, normal = 0.015, 0.004, 9.81, 0.05
    chezy2 = q * q / (slope * normal ** 3)  # S_f = q^2 / (C^2 h^3), normal depth 50 mm
    x = np.linspace(0.0, 6.0, 31)
    h = gradually_varied_profile(x, 0.065, q, slope, lambda d: q * q / (chezy2 * d ** 3), g, steps=4)
    assert h[0] < h[-1] and np.all(h > normal)
    critical = (q * q / g) ** (1.0 / 3.0)
    along = bresse_x(h, normal, critical, slope) - bresse_x(0.065, normal, critical, slope)
    assert along == pytest.approx(x - 6.0, abs=1e-6)


def test_gradually_varied_profile_refuses_a_supercritical_depth():
    with pytest.raises(ValueError, match="supercritical"):
        gradually_varied_profile(np.array([0.0, 1.0]), 0.005, 0.015, 0.004, lambda d: 0.004, 9.81)


def test_friction_slope_inverts_the_equilibrium_discharge():
    from taichi_sph.config import load
    from taichi_sph.equilibrium import equilibrium_profile, friction_slope
    from taichi_sph.parameters import derive
    from taichi_sph.equilibrium import model_keywords

    config = load(CASES / "nichols.toml", {"particles.spacing": 0.0025})
    model = model_keywords(config, derive(config))
    depth, slope = 0.08, 0.0015
    z = (np.arange(1000) + 0.5) * depth / 1000
    q = float(equilibrium_profile(z, depth=depth, g_x=9.81 * math.sin(math.atan(slope)), **model).mean()) * depth
    assert friction_slope(depth, q, g=9.81, **model) == pytest.approx(slope, rel=1e-4)
    assert friction_slope(1.2 * depth, q, g=9.81, **model) < 0.6 * slope  # deeper water, less friction


def test_shipped_case_is_the_generated_one():
    import sys
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from backwater import case_text
    assert (CASES / "backwater.toml").read_text() == case_text()


@pytest.mark.slow
def test_backwater_curve_off_the_shipped_values(tmp_path):
    import sys
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from backwater import case_text, measure
    from long_flume import table_feed

    from taichi_sph.assemble import run_generated

    h5, cost = run_generated(case_text(1.0, 0.0025, tailwater=0.062, level=0.057, end=8.0), tmp_path / "bw",
                             "backwater.toml", table_feed())
    assert cost["end"] == pytest.approx(8.0)
    m = measure(h5, window=2.0)
    assert m["max_error"] < 0.03
    # the backwater reaches the inflow end: its depth there above the normal depth as the curve's (measured:
    # 11.04 mm against 10.51 mm; a level surface at the tailwater's depth is 21% off, one at the normal depth 100%)
    assert m["depth"][0] - m["normal"] == pytest.approx(m["gvf"][0] - m["normal"], rel=0.1)
    # the curve's shape, as a bed piezometer reads it: its rise along the reach against the curve's (measured:
    # 1.90 mm against 1.86 mm; a level surface rises 0, and so does the volume per length, -0.06 mm, under a
    # bed pressure whose excess over the water's weight grows downstream: docs/boundaries.md, "Backwater")
    assert m["piezometric"][-1] - m["piezometric"][0] == pytest.approx(m["gvf"][-1] - m["gvf"][0], rel=0.25)
    assert m["q_out"] == pytest.approx(m["q_in"], rel=0.02)
