"""The broad-crested weir (cases/broad_crested_weir.toml, benchmarks/broad_crested_weir.py): a rectangular sill in
free flow, its discharge coefficient and the control on its crest.

What it tests: the upstream pool the sill holds for a discharge q sets C_d = q / ((2/3)^(3/2) sqrt(g) H1^(3/2)):
a pool a few per cent of H1 too deep or too shallow (a wrong momentum flux over the crest, a buffer that did not
deliver q, water leaking at the free outfall's edge) moves C_d by 1.5 times as much. The crest's free-slip walls
take no energy from the flow, so the SPH weir is bounded by the ideal critical-flow weir (C_d = 1) and sits
above the published coefficient of real, rough crests (Bos 1989: 0.848; docs/boundaries.md#broad-crested-weir
says what the measured one is). The crest must pass through critical flow: its least depth, at its downstream
end, against the brink depth of a free overfall (0.715 y_c, Rouse 1936). The slow run is at another spacing
than the case's (5 mm against 4 mm).
"""
import sys

import pytest

from helpers import CASES, ROOT

sys.path.insert(0, str(ROOT / "benchmarks"))
from broad_crested_weir import BOS_CD, case_text, run_weir  # noqa: E402


def test_shipped_case_is_the_generated_one():
    assert (CASES / "broad_crested_weir.toml").read_text() == case_text()


@pytest.mark.slow
def test_weir_discharge_coefficient_and_crest_control(tmp_path):
    m, cost = run_weir(0.015, 0.005, tmp_path / "run", end=10.0)
    assert cost["end"] == pytest.approx(10.0)
    assert m["q_out"] / m["q_in"] == pytest.approx(1.0, abs=0.02)  # steady: what comes in goes over
    assert abs(m["h1_drift"]) < 0.001  # m over the last second
    assert BOS_CD < m["cd"] < 1.0  # between real crests and the loss-free ideal
    assert m["crest_least"] / m["yc"] == pytest.approx(0.715, rel=0.1)
    assert 0.85 < m["crest_middle"] / m["yc"] < 1.1
