"""The long rough-bed flume (cases/long_flume.toml, benchmarks/long_flume.py) against the periodic channel.

What it tests: the inflow and tailwater buffers around a uniform rough-bed flow with the full channel model
(bed drag, mixing length, hydrostatic split). Fed the closure's own discharge and held at its depth, the flume
must carry the flow the periodic channel carries: the same bulk velocity and profile in its middle reach, the
same depth all along, and the discharge out equal to the discharge in. An inflow that delivers the wrong
discharge or profile, a tailwater that holds the wrong depth, or buffers that send waves fail it; so does a
channel model that loses momentum in the flume but not in the periodic reach (without the hydrostatic split
the flume slows by 10% within 5 s and its depth rises towards the inflow). The slow run is off the shipped
values: a 1 m reach at dp = 4 mm fed the periodic channel's own discharge and profile at 4 mm.
"""
import sys

import numpy as np
import pytest

from helpers import CASES, ROOT

sys.path.insert(0, str(ROOT / "benchmarks"))
from long_flume import (binned_profile, case_text, fed_by, measure, periodic_statistics, rms_in_water,  # noqa: E402
                        table_discharge, write_table)


def test_shipped_case_is_the_generated_one():
    assert (CASES / "long_flume.toml").read_text() == case_text()


def test_written_table_is_an_inflow_table_and_states_its_discharge(tmp_path):
    from taichi_sph.config import read_profile_table

    z = np.array([0.001, 0.003, 0.005, 0.051])
    periodic = {"profiles": {"z": z, "u": np.array([-0.01, 0.1, 0.2, np.nan])},
                "scalars": {"bulk_velocity": 0.3, "depth": 0.05}}
    write_table(periodic, tmp_path / "t.csv", "a test")
    assert table_discharge(tmp_path / "t.csv") == pytest.approx(0.015)
    z_read, u_read = read_profile_table(tmp_path / "t.csv", "case.toml")
    assert z_read == pytest.approx(z[:3]) and u_read == pytest.approx([0.0, 0.1, 0.2])


def test_binned_profile_and_rms_in_water():
    # a lattice 0.05 m deep, u = 10 z, beside a stream outside the reach: the bins' means are 10 z at their centres
    dp = 0.002
    x, z = np.meshgrid(np.arange(0.0, 1.0, dp) + dp / 2, np.arange(0.0, 0.05, dp) + dp / 2)
    x, z = x.ravel(), z.ravel()
    u = np.where((x >= 0.2) & (x < 0.6), 10.0 * z, 3.0)
    state = {"position": np.stack([x, z], axis=1), "velocity": np.stack([u, 0 * u], axis=1)}
    centres, mean = binned_profile([state], 0.2, 0.6, dp, 0.1)
    assert len(centres) == 50 and np.all(np.isnan(mean[25:]))
    assert mean[:25] == pytest.approx(10.0 * centres[:25], rel=1e-12)
    # the rms skips the top bin (not wholly below depth - dp/2) and the empty ones
    b = mean.copy()
    b[24] += 1.0
    assert rms_in_water(mean, b, centres, dp, 0.05) == 0.0
    b[10] += 0.24
    assert rms_in_water(mean, b, centres, dp, 0.05) == pytest.approx(0.24 / np.sqrt(24))


@pytest.mark.slow
def test_short_coarse_flume_keeps_the_periodic_channel(tmp_path):
    from taichi_sph.assemble import run_generated

    dp = 0.004
    periodic, periodic_h5 = periodic_statistics(None, tmp_path / "periodic", dp)
    h5, cost = run_generated(case_text(1.0, dp, end=8.0), tmp_path / "flume", "long_flume.toml",
                             fed_by(periodic, periodic_h5))
    assert cost["end"] == pytest.approx(8.0)
    m = measure(h5, periodic, window=2.0)
    depth = periodic["scalars"]["depth"]
    assert m["q_out"] == pytest.approx(m["q_in"], rel=0.02)
    assert 0.98 * depth < m["depth_min"] and m["depth_max"] < 1.02 * depth
    assert m["bulk_mid"] == pytest.approx(m["bulk_periodic"], rel=0.02)
    assert m["profile_rms"] < 0.1
