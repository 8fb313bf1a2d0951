"""The hydraulic jump (cases/hydraulic_jump.toml, benchmarks/hydraulic_jump.py) against Belanger's sequent depths.

What it tests: on a frictionless horizontal bed a jump stands still only where the momentum flux on both sides
balances. The tailwater buffer holds Belanger's y2 for the inflow's Froude number; if the SPH jump carried the
wrong momentum flux (a pressure or a buffer off by a few per cent) it would move away from where it starts and
the measured y2/y1 would differ from Belanger's for the measured Fr1. The slow run is at Fr1 = 2 with a deeper
stream (y1 = 25 mm, q 56% larger) than the shipped case's 20 mm (which test_cases_as_shipped runs); at Fr1 = 2
the jump is steady by 3 s. A second slow run is the strong jump, Fr1 = 4 at dp = 4 mm, with the kernel-sum
density relaxation that keeps the water behind its roller from staying opened up (without it the depth by
volume falls 8.4% short).
"""
import sys

import numpy as np
import pytest

from helpers import CASES, ROOT

sys.path.insert(0, str(ROOT / "benchmarks"))
from hydraulic_jump import case_text, momentum_coefficient, piezometric_depth, position_history, run_jump  # noqa: E402

from taichi_sph.analysis.hydraulics import belanger_ratio, critical_depth  # noqa: E402


def test_shipped_case_is_the_generated_one():
    assert (CASES / "hydraulic_jump.toml").read_text() == case_text(2, end=3.0)


def test_belanger_and_critical_depth():
    # y2/y1 = 1 at Fr1 = 1 (no jump); at Fr1 = 6, sqrt(289) = 17 gives exactly 8
    assert belanger_ratio(1.0) == pytest.approx(1.0)
    assert [round(float(belanger_ratio(f)), 3) for f in (2.0, 4.0, 6.0)] == [2.372, 5.179, 8.0]
    assert critical_depth(0.1, 9.81) == pytest.approx(0.100641, rel=1e-5)


def test_momentum_coefficient_of_a_lattice():
    # a lattice of particles 0.1 m deep over 0.2 m: u uniform gives beta = 1; u rising linearly from the bed gives
    # int u^2 dz h / q^2 = (U^2 h/3) h / (U h/2)^2 = 4/3 (to the midpoint rule's 1/(3 n^2) at n = 50 rows); a
    # beta from u instead of u^2, or without the depth, is off by far more; the columns outside the window count
    # nothing (the stream beside it runs at 5 m/s)
    dp, rho = 0.002, 1000.0
    x, z = np.meshgrid(np.arange(-0.1, 0.3, dp) + dp / 2, np.arange(0.0, 0.1, dp) + dp / 2)
    x, z = x.ravel(), z.ravel()
    inside = (x > 0.0) & (x < 0.2)
    for u, expected in ((np.full_like(z, 0.7), 1.0), (0.7 * z / 0.1, 4.0 / 3.0)):
        velocity = np.stack([np.where(inside, u, 5.0), np.zeros_like(z)], axis=1)
        state = {"position": np.stack([x, z], axis=1), "velocity": velocity, "density": np.full_like(z, rho)}
        beta = momentum_coefficient([state, state], rho * dp * dp, dp, 0.0 + dp, 0.2 - dp)
        assert beta == pytest.approx(expected, rel=2e-3)


def test_piezometric_depth_reads_the_pressure_at_the_bed():
    # a hydrostatic column 0.1 m deep reads 0.1 m; inside the window the pressure of a column 5 mm deeper
    # (a diluted column standing on its weight) reads 0.105 m, the stream beside it (p = 0) counts nothing, nor
    # do the particles above 2 dp (their p is zeroed: a reading from them would fall short)
    dp, rho, g = 0.002, 1000.0, 9.81
    x, z = np.meshgrid(np.arange(-0.1, 0.3, dp) + dp / 2, np.arange(0.0, 0.1, dp) + dp / 2)
    x, z = x.ravel(), z.ravel()
    inside = (x > 0.0) & (x < 0.2)
    for depth in (0.1, 0.105):
        p = np.where(inside, rho * g * (depth - z), 0.0)
        p = np.where(z < 2 * dp, p, 0.0)
        state = {"position": np.stack([x, z], axis=1), "pressure": p}
        assert piezometric_depth([state, state], rho, dp, 0.0 + dp, 0.2 - dp) == pytest.approx(depth, rel=1e-9)


@pytest.mark.slow
@pytest.mark.parametrize("froude, y1", [(2.0, 0.025)])
def test_jump_holds_belanger_sequent_depths(tmp_path, froude, y1):
    m, cost = run_jump(froude, tmp_path / "run", end=3.0, y1=y1)
    assert cost["end"] == pytest.approx(3.0)
    assert m["froude"] == pytest.approx(froude, rel=0.05)
    assert m["ratio"] == pytest.approx(m["belanger"], rel=0.05)
    assert m["ratio_surface"] == pytest.approx(m["belanger_surface"], rel=0.05)
    assert m["ratio_piezometric"] == pytest.approx(m["belanger_piezometric"], rel=0.05)
    assert abs(m["drift"]) < 0.05  # m over the last second: the jump stays where it is
    assert m["q_out"] == pytest.approx(m["q_in"], rel=0.05)


@pytest.mark.slow
def test_strong_jump_with_density_relaxation(tmp_path):
    """Fr1 = 4 at dp = 4 mm on a 1.6 m reach to 5 s with numerics.density_relaxation = kernel_sum
    (docs/boundaries.md, "Closing the opened water"; 18 min on one thread): y2/y1 within 5% of Belanger's by
    volume, surface and piezometer (-2.3%, -1.9%, +0.3% measured; by volume -8.4% without the relaxation), and
    the jump standing (4 mm of travel over the last second). The outflow is not asked to match the inflow: the
    tailwater is still filling (q out / q in = 0.92)."""
    m, cost = run_jump(4.0, tmp_path / "run", end=5.0, dp=0.004, length=1.6,
                       overrides={"numerics.density_relaxation": "kernel_sum"})
    assert cost["end"] == pytest.approx(5.0)
    assert m["froude"] == pytest.approx(4.0, rel=0.05)
    assert m["ratio"] == pytest.approx(m["belanger"], rel=0.05)
    assert m["ratio_surface"] == pytest.approx(m["belanger_surface"], rel=0.05)
    assert m["ratio_piezometric"] == pytest.approx(m["belanger_piezometric"], rel=0.05)
    assert abs(m["drift"]) < 0.05


@pytest.mark.slow
def test_jump_held_by_a_tailgate(tmp_path):
    """Fr1 = 4 at dp = 4 mm on a 1.6 m reach to 8 s with the relaxation and outflow.hold_jump_at = 0.45 m
    (docs/boundaries.md, "Holding the jump: a tailgate"; 18 min on one thread): the gate, which knows only
    where the jump is, settles within 3% of Belanger's y2 (-0.8% measured over the last second), the jump stays
    within 0.06 m of where it is held in every second from 2 s on (0.416-0.469 m measured), and y2/y1 read
    behind it is within 5% of Belanger's by volume, surface and piezometer (+0.1%, +0.2%, +0.6%)."""
    hold = 0.45
    m, cost = run_jump(4.0, tmp_path / "run", end=8.0, dp=0.004, length=1.6,
                       overrides={"numerics.density_relaxation": "kernel_sum", "outflow.hold_jump_at": hold,
                                  "outflow.hold_time": 4.0})
    assert cost["end"] == pytest.approx(8.0)
    history = position_history(tmp_path / "run" / "run.h5", 1.0)
    assert all(abs(x - hold) < 0.06 for end, x, _, _ in history if end > 2.0)
    assert history[-1][3] == pytest.approx(float(belanger_ratio(4.0)) * 0.02, rel=0.03)
    assert m["ratio"] == pytest.approx(m["belanger"], rel=0.05)
    assert m["ratio_surface"] == pytest.approx(m["belanger_surface"], rel=0.05)
    assert m["ratio_piezometric"] == pytest.approx(m["belanger_piezometric"], rel=0.05)
    assert abs(m["drift"]) < 0.05
