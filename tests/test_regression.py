"""Results stored from an earlier build (tests/regression.py) are reproduced: a change to the code's
structure that changes the numerics fails here. Round-off for the calm cases; 0.5% for the dam break, whose
splashes amplify round-off once the surge has hit the far wall."""
import numpy as np
import pytest

import regression


# Round-off, as each case amplifies it: a change in the order of a pair sum (the neighbour list rebuilt at
# another step) changes the last bits, and the laminar cases keep that at round-off while the channel's
# spin-up amplifies it. Measured on the build the data was stored from: a nudge of 1e-15 m/s to one
# particle's velocity grew to 2.4e-7 of the position scale and 2.6e-6 of the velocity scale in the channel's
# 1 s. The tolerances are 1e-9 of the scale for the laminar cases and 2e-5 for the channel.
ROUND_OFF = {"poiseuille": 1e-9, "hydrostatic": 1e-9, "channel": 2e-5}


@pytest.mark.parametrize("name", ["poiseuille", "hydrostatic", "channel"])
def test_calm_cases_reproduce_the_stored_state_to_round_off(name, tmp_path):
    stored = np.load(regression.STORE / f"{name}.npz")
    now = regression.run(name, tmp_path)
    assert now["time"][0] == pytest.approx(stored["time"][0], rel=1e-12)
    for key in ("position", "velocity", "density", "pressure"):
        scale = np.abs(stored[key]).max()
        np.testing.assert_allclose(now[key], stored[key], rtol=0, atol=ROUND_OFF[name] * scale, err_msg=key)


def test_dam_break_reproduces_the_stored_front_and_energy_within_half_a_percent(tmp_path):
    stored = np.load(regression.STORE / "dam_break.npz")
    now = regression.run("dam_break", tmp_path)
    np.testing.assert_allclose(now["frame_time"], stored["frame_time"], rtol=1e-12)
    np.testing.assert_allclose(now["front"], stored["front"], rtol=0.005)
    energy = np.interp(stored["time"], now["time"], now["kinetic_energy"])
    assert np.abs(energy - stored["kinetic_energy"]).max() <= 0.005 * stored["kinetic_energy"].max()
