"""Runtime guardrails: each trips with a one-line diagnosis; warnings are given once."""
import h5py
import numpy as np
import pytest

from helpers import CASES
from taichi_sph.assemble import build_solver
from taichi_sph.cli import main
from taichi_sph.config import load
from taichi_sph.guards import GuardTripped, Guardrails


@pytest.fixture(scope="module")
def tank():
    config = load(CASES / "dam_break.toml", {"particles.spacing": 0.1})
    _, _, solver = build_solver(config)
    solver.compute_forces()
    return config, solver


def reductions(solver, **changes):
    r = solver.reductions()
    r.update(changes)
    return r


def test_quiet_state_passes(tank):
    config, solver = tank
    Guardrails(config, solver).check(0.0, 0, reductions(solver))


@pytest.mark.parametrize("changes, reason, words", [
    ({"kinetic_energy": float("nan")}, "nan", "NaN"),
    ({"max_density_error": 0.08}, "density", "numerics.density_error_limit"),
    ({"position_min": np.array([-0.06, 0.5])}, "wall", "walls.x_min"),  # dp = 0.1: past the first layer
    ({"max_speed": 20.0}, "mach", "numerics.mach_limit"),
])
def test_each_guard_trips_with_a_diagnosis(tank, changes, reason, words):
    config, solver = tank
    with pytest.raises(GuardTripped) as info:
        Guardrails(config, solver).check(1.25, 10, reductions(solver, **changes))
    message = str(info.value)
    assert info.value.reason == reason and words in message
    assert "t = 1.25 s (step 10)" in message and "particle" in message and "\n" not in message


def test_touching_a_wall_face_is_not_crossing_it(tank):
    config, solver = tank
    Guardrails(config, solver).check(0.0, 1, reductions(solver, position_min=np.array([-1e-7, -0.04])))


def test_leaving_through_an_open_side(tank):
    config = load(CASES / "hydrostatic.toml", {"particles.spacing": 0.05})
    _, _, solver = build_solver(config)
    with pytest.raises(GuardTripped) as info:
        Guardrails(config, solver).check(0.0, 1, reductions(solver, position_max=np.array([0.5, 0.8])))
    assert info.value.reason == "domain" and "z_max" in str(info.value)


def test_mach_warning_is_given_once(tank):
    config, solver = tank
    said = []
    guards = Guardrails(config, solver, warn=said.append)
    for _ in range(3):
        guards.check(0.5, 1, reductions(solver, max_speed=0.13 * solver.spec.c0))
    assert len(said) == 1 and "approaching numerics.mach_limit" in said[0]


def test_unstable_run_stops_with_exit_1_and_a_diagnostic_frame(tmp_path, capsys):
    out = tmp_path / "run"
    code = main([str(CASES / "dam_break.toml"), "--dp", "0.1", "--t-end", "0.5", "--out", str(out), "--quiet"])
    # c0 = 100 m/s is fine; now make the sound speed far too low for the collapse
    assert code == 0
    case = tmp_path / "soft.toml"
    case.write_text((CASES / "dam_break.toml").read_text().replace("max_velocity = 10.0", "sound_speed = 3.0"))
    code = main([str(case), "--dp", "0.1", "--t-end", "0.5", "--out", str(tmp_path / "soft"), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and len(err) == 1 and err[0].startswith("error: unstable:")
    with h5py.File(tmp_path / "soft" / "run.h5") as f:
        assert f["diagnostic_frame"].attrs["reason"] in ("density", "mach") and "position" in f["diagnostic_frame"]
