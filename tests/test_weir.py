"""The broad-crested weir (cases/broad_crested_weir.toml, benchmarks/broad_crested_weir.py): a rectangular sill in
free flow, its discharge coefficient and the control on its crest.

What it tests: the upstream pool the sill holds for a discharge q sets C_d = q / ((2/3)^(3/2) sqrt(g) H1^(3/2)):
a pool a few per cent of H1 too deep or too shallow (a wrong momentum flux over the crest, a buffer that did not
deliver q, water leaking at the free outfall's edge) moves C_d by 1.5 times as much. With the case's
mixing-length eddy viscosity the weir loses the energy a real one does, and C_d must be within 5% of the
published coefficient (Bos 1989: 0.848); it is checked at another discharge than the case's (q = 0.008 against
0.015 m^2/s: H1/L 0.15 against 0.24). Without an SPS stress the crest's free-slip walls take no energy from the
flow, so that weir is bounded by the ideal critical-flow weir (C_d = 1) and sits above Bos; it runs at another
spacing than the case's (5 mm against 4 mm). The crest must pass through critical flow: its least depth, at its
downstream end, against the brink depth of a free overfall (0.715 y_c, Rouse 1936)
(docs/boundaries.md#broad-crested-weir has the measured numbers).
"""
import sys

import pytest

from helpers import CASES, ROOT

sys.path.insert(0, str(ROOT / "benchmarks"))
from broad_crested_weir import BOS_CD, case_text, run_weir  # noqa: E402


def test_shipped_case_is_the_generated_one():
    assert (CASES / "broad_crested_weir.toml").read_text() == case_text()


@pytest.mark.slow
def test_weir_discharge_coefficient_against_bos(tmp_path):
    """The case's closure at q = 0.008 m^2/s (measured: C_d = 0.862, +1.6%; least crest depth 0.732 y_c)."""
    m, cost = run_weir(0.008, 0.004, tmp_path / "run", end=10.0)
    assert cost["end"] == pytest.approx(10.0)
    assert m["q_out"] / m["q_in"] == pytest.approx(1.0, abs=0.02)
    assert abs(m["h1_drift"]) < 0.001
    assert m["cd"] == pytest.approx(BOS_CD, rel=0.05)
    assert m["crest_least"] / m["yc"] == pytest.approx(0.715, rel=0.1)
    assert 0.8 < m["crest_middle"] / m["yc"] < 1.1


@pytest.mark.slow
def test_inviscid_weir_discharge_coefficient_and_crest_control(tmp_path):
    m, cost = run_weir(0.015, 0.005, tmp_path / "run", end=10.0, turbulence="none")
    assert cost["end"] == pytest.approx(10.0)
    assert m["q_out"] / m["q_in"] == pytest.approx(1.0, abs=0.02)  # steady: what comes in goes over
    assert abs(m["h1_drift"]) < 0.001  # m over the last second
    assert BOS_CD < m["cd"] < 1.0  # between real crests and the loss-free ideal
    assert m["crest_least"] / m["yc"] == pytest.approx(0.715, rel=0.1)
    assert 0.85 < m["crest_middle"] / m["yc"] < 1.1
