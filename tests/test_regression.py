"""Results stored from an earlier build (tests/regression.py) are reproduced: a change to the code's
structure that changes the numerics fails here. Round-off for the calm cases; 0.5% for the dam break, whose
splashes amplify round-off once the surge has hit the far wall."""
import numpy as np
import pytest

import regression


@pytest.mark.parametrize("name", ["poiseuille", "hydrostatic", "channel"])
def test_calm_cases_reproduce_the_stored_state_to_round_off(name, tmp_path):
    stored = np.load(regression.STORE / f"{name}.npz")
    now = regression.run(name, tmp_path)
    assert now["time"][0] == pytest.approx(stored["time"][0], rel=1e-12)
    for key in ("position", "velocity", "density", "pressure"):
        scale = np.abs(stored[key]).max()
        np.testing.assert_allclose(now[key], stored[key], rtol=0, atol=1e-9 * scale, err_msg=key)


def test_dam_break_reproduces_the_stored_front_and_energy_within_half_a_percent(tmp_path):
    stored = np.load(regression.STORE / "dam_break.npz")
    now = regression.run("dam_break", tmp_path)
    np.testing.assert_allclose(now["frame_time"], stored["frame_time"], rtol=1e-12)
    np.testing.assert_allclose(now["front"], stored["front"], rtol=0.005)
    energy = np.interp(stored["time"], now["time"], now["kinetic_energy"])
    assert np.abs(energy - stored["kinetic_energy"]).max() <= 0.005 * stored["kinetic_energy"].max()
