"""The tailgate that holds a hydraulic jump (outflow.hold_jump_at, taichi_sph/tailgate.py).

What each check tests:
- the jump's position: the half-way crossing of a depth profile, interpolated, at ends and in between;
- the law's sign and size, in a run: a jump that sits downstream of the place it is held at raises the gate
  by K (x_j - x_hold) at its first update, one that sits upstream lowers it (a sign error, or a gain off by a
  factor of two, breaks it), and the outflow buffer's particles then carry the hydrostatic density under the
  held depth, not the one set in the case (a held depth that never reached the exchange breaks it);
- restart: a run continued from a frame holds the same depths as the uninterrupted run;
- the case-file checks: each misuse of the keys names its key.
- only what a case asks for: the tailgate is in the pass list with outflow.hold_jump_at and not without it.
"""
import math

import h5py
import numpy as np
import pytest

from helpers import CASES, frames, run_case
from taichi_sph.cli import main
from taichi_sph.config import ConfigError, load
from taichi_sph.tailgate import jump_position

JUMP = CASES / "hydraulic_jump.toml"  # Fr1 = 2, y1 = 20 mm, its jump's half-way depth near x = 0.4 m at the start
COARSE = {"particles.spacing": 0.004, "time.end": 0.12, "output.interval": 0.04, "output.formats": ["hdf5"]}


def test_jump_position_is_the_half_way_crossing():
    x = np.array([0.1, 0.2, 0.3, 0.4])
    assert jump_position(x, np.array([0.02, 0.02, 0.04, 0.05]), 0.03, 1.0) == pytest.approx(0.25)
    assert jump_position(x, np.array([0.02, 0.02, 0.02, 0.02]), 0.03, 1.0) == 1.0  # nowhere: the outflow face
    assert jump_position(x, np.array([0.05, 0.05, 0.05, 0.05]), 0.03, 1.0) == pytest.approx(0.1)


@pytest.mark.parametrize("hold", [0.25, 0.55])
def test_the_gate_rises_behind_a_jump_downstream_and_falls_behind_one_upstream(tmp_path, hold):
    _, h5 = run_case(JUMP, tmp_path, COARSE | {"outflow.hold_jump_at": hold, "outflow.hold_time": 1.0})
    config = load(JUMP, COARSE)
    with h5py.File(h5) as f:
        d = {k: f["diagnostics"][k][:] for k in ("time", "tailwater_depth", "jump_position")}
    start = config.outflow.tailwater_depth
    gain = 2.0 * math.sqrt(config.inflow.depth / 9.81) / 1.0
    first = d["jump_position"][0]  # measured at the start: the start's jump, about 0.4 m
    assert 0.3 < first < 0.5
    # the start sets d_0 + K (x_j - x_hold), the integral still zero
    assert d["tailwater_depth"][0] == pytest.approx(start + gain * (first - hold), rel=1e-9)
    assert np.sign(d["tailwater_depth"][-1] - start) == np.sign(first - hold)
    assert abs(d["tailwater_depth"][-1] - start) > 0.5 * gain * abs(first - hold)
    # after the last update (at 0.10 s: every hold_time / 20) the buffer carries the hydrostatic density under the held depth
    from taichi_sph.parameters import derive
    from taichi_sph.physics.hydrostatic import hydrostatic_density
    derived = derive(config)
    _, last = frames(h5)[-1]
    buffer = last["kind"] == 3
    held = d["tailwater_depth"][-1]
    def misfit(depth):  # the buffer's densities were set at its last exchange, its particles have moved since
        z = last["position"][buffer, 1]
        return np.abs(last["density"][buffer] - hydrostatic_density(z, depth, derived.rho0, derived.B, derived.gamma,
                                                                    -9.81)).max()
    assert misfit(held) < 0.1 * misfit(start)
    assert np.all(last["position"][buffer, 1] < held + 0.5 * 0.004 + 1e-3)  # cut at the held depth (a list skin)


def test_restart_holds_the_same_depths(tmp_path):
    case = tmp_path / "held.toml"
    case.write_text(JUMP.read_text().replace("[outflow]", "[outflow]\nhold_jump_at = 0.3\nhold_time = 1.0")
                    .replace("spacing = 0.0025", "spacing = 0.004"))
    full, part = tmp_path / "full", tmp_path / "part"
    assert main([str(case), "--out", str(full), "--t-end", "0.1", "--quiet"]) == 0
    assert main([str(case), "--out", str(part), "--t-end", "0.05", "--quiet"]) == 0
    assert main([str(case), "--restart", str(part / "run.h5"), "--t-end", "0.1", "--quiet"]) == 0
    with h5py.File(full / "run.h5") as fa, h5py.File(part / "run.h5") as fb:
        for name in ("tailwater_depth", "jump_position"):
            a, b = fa[f"diagnostics/{name}"][:], fb[f"diagnostics/{name}"][:]
            assert len(a) == len(b) and np.ptp(a) > 0
            np.testing.assert_allclose(b, a, rtol=1e-9)


@pytest.mark.parametrize("edit,key", [
    ({"outflow.hold_jump_at": 1.5}, "outflow.hold_jump_at"),  # outside the 1.2 m domain
    ({"outflow.hold_jump_at": 0.5, "outflow.tailwater_depth": 0.015}, "outflow.tailwater_depth"),  # below y1
    ({"outflow.hold_jump_at": 0.5, "outflow.hold_time": 0.0}, "outflow.hold_time"),
])
def test_bad_hold_keys_name_their_key(edit, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        load(JUMP, edit)


def test_a_hold_needs_a_tailwater(tmp_path):
    text = JUMP.read_text()
    start = text.index('control = "tailwater"')
    case = tmp_path / "outfall.toml"
    case.write_text(text[:start] + 'control = "free_outfall"\nhold_jump_at = 0.5\n' +
                    text[text.index("\n", text.index("tailwater_depth", start)) + 1:])
    with pytest.raises(ConfigError, match=r"outflow\.hold_jump_at.*tailwater"):
        load(case)


def test_the_tailgate_is_in_the_pass_list_only_when_asked():
    from taichi_sph.assemble import physics_spec
    from taichi_sph.parameters import derive
    from taichi_sph.physics.spec import passes

    for edit, expected in (({}, False), ({"outflow.hold_jump_at": 0.5}, True)):
        config = load(JUMP, edit)
        listed = passes(physics_spec(config, derive(config)), True)["open_boundaries"]
        assert ("tailgate_holding_the_jump" in listed) == expected
        assert "outflow_buffer_tailwater" in listed
