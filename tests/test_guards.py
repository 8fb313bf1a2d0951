"""Runtime guardrails: each trips with a one-line diagnosis; warnings are given once."""
import json
import re
from types import SimpleNamespace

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
    ({"max_speed": 60.0}, "mach", "numerics.mach_limit"),  # c0 = 400 m/s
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
        guards.check(0.5, 1, reductions(solver, max_speed=0.9 * config.numerics.mach_limit * solver.spec.c0))
    assert len(said) == 1 and "approaching numerics.mach_limit" in said[0]


def fluid_reductions(state, mass):
    """The guardrails' reductions (as Solver.reductions) computed from a stored state."""
    fluid = state["kind"] == 0
    v, x, rho = state["velocity"][fluid], state["position"][fluid], state["density"][fluid]
    speed2 = np.sum(v * v, axis=1)
    return {"kinetic_energy": 0.5 * mass * speed2.sum(), "max_density_error": np.abs(rho / 1000.0 - 1).max(),
            "bulk_velocity": v[:, 0].mean(), "max_speed": np.sqrt(speed2.max()),
            "position_min": x.min(axis=0), "position_max": x.max(axis=0)}


def soft_dam_break(tmp_path, sound_speed, capsys):
    """The dam break (dp = 0.1 m) with a sound speed far too low: (exit status, the one stderr line, run.h5)."""
    case = tmp_path / f"soft_{sound_speed:g}.toml"
    text = (CASES / "dam_break.toml").read_text()
    assert "sound_speed = 400.0" in text
    case.write_text(text.replace("sound_speed = 400.0", f"sound_speed = {sound_speed}"))
    out = tmp_path / f"soft_{sound_speed:g}"
    code = main([str(case), "--dp", "0.1", "--t-end", "0.5", "--out", str(out), "--quiet"])
    err = [line for line in capsys.readouterr().err.strip().splitlines() if line]
    assert err[-1].startswith("error: unstable:") and all(line.startswith("warning: Mach") for line in err[:-1]), err
    return code, err[-1], out / "run.h5", load(case, {"particles.spacing": 0.1})


def test_unstable_run_stops_with_exit_1_and_the_state_before(tmp_path, capsys):
    code = main([str(CASES / "dam_break.toml"), "--dp", "0.1", "--t-end", "0.5", "--out", str(tmp_path / "run"), "--quiet"])
    assert code == 0  # c0 = 400 m/s is fine; c0 = 25 m/s is too low for the collapse (Mach 0.15 at t = 0.22 s)
    code, err, h5, config = soft_dam_break(tmp_path, 25.0, capsys)
    failed_time, failed_step = re.search(r"at t = (\S+) s \(step (\d+)\)", err).groups()
    assert code == 1 and "/diagnostic_frame" in err and int(failed_step) > 10
    with h5py.File(h5) as f:
        before, failed = f["diagnostic_frame"], f["diagnostic_frame_failed"]
        reason = before.attrs["reason"]
        assert reason in ("density", "mach") and failed.attrs["reason"] == reason
        # /diagnostic_frame is the state the failing step started from: one step (one diagnostics row) earlier
        steps, times = f["diagnostics/step"][:], f["diagnostics/time"][:]
        assert failed.attrs["step"] == before.attrs["failed_step"] == int(failed_step) == steps[-1]
        assert failed.attrs["time"] == pytest.approx(float(failed_time), rel=1e-5) and failed.attrs["time"] == times[-1]
        assert before.attrs["step"] == steps[-2] == int(failed_step) - 1 and before.attrs["time"] == times[-2]
        assert f"t = {before.attrs['time']:.6g} s (step {before.attrs['step']})" in err
        states = [{k: g[k][...] for k in g} for g in (before, failed)]
        before_time, mass, c0 = before.attrs["time"], f.attrs["mass"], json.loads(f.attrs["derived"])["c0"]
    assert set(states[0]) == set(states[1]) >= {"position", "velocity", "density", "pressure", "kind"}
    assert not np.array_equal(states[0]["position"], states[1]["position"])
    # the state before passes the guardrails, the failing state trips the same one again
    judge = SimpleNamespace(spec=SimpleNamespace(c0=c0, rho0=1000.0, dp=0.1), state=lambda: states[1])
    Guardrails(config, judge).check(before_time, int(failed_step) - 1, fluid_reductions(states[0], mass))
    with pytest.raises(GuardTripped) as info:
        Guardrails(config, judge).check(float(failed_time), int(failed_step), fluid_reductions(states[1], mass))
    assert info.value.reason == reason


def test_a_start_state_that_fails_stops_at_step_0(tmp_path, capsys):
    """c0 = 3 m/s: the hydrostatic start itself is 55% denser than rho0 at the bottom."""
    code, err, h5, _ = soft_dam_break(tmp_path, 3.0, capsys)
    assert code == 1 and "density error" in err and "at t = 0 s (step 0)" in err and "the start state" in err
    with h5py.File(h5) as f:
        assert f["diagnostic_frame"].attrs["step"] == 0 and f["diagnostic_frame"].attrs["reason"] == "density"
        assert "position" in f["diagnostic_frame"] and "diagnostic_frame_failed" not in f
        assert len(f["diagnostics/step"]) == 0


def test_clumped_particles_overflow_the_neighbour_list_with_a_diagnosis(tmp_path):
    """Particles piled into one spot hold more neighbours than the list: one line, exit path, state kept."""
    from taichi_sph.assemble import assemble
    from taichi_sph.simulation import SimulationError

    config = load(CASES / "dam_break.toml", {"particles.spacing": 0.1, "time.end": 0.01,
                                             "output.directory": str(tmp_path / "run")})
    (tmp_path / "run").mkdir()
    sim, _ = assemble(config, tmp_path / "run")
    state = sim.solver.state()
    n = sim.solver.n_fluid
    state["position"][:n] = 0.5 + 0.01 * np.random.default_rng(0).uniform(size=(n, 2))  # all within 1 cm
    sim.solver.load_state(state["position"], state["velocity"], state["density"], state["acceleration"])
    with pytest.raises(SimulationError) as info:
        sim.run()
    message = str(info.value)
    assert "neighbours" in message and "clumped" in message and "at t = 0 s (step 0)" in message
    assert "\n" not in message
    with h5py.File(tmp_path / "run" / "run.h5") as f:
        assert f["diagnostic_frame"].attrs["reason"] == "neighbours"


def test_a_collapsing_time_step_stops_with_the_state_that_gave_it(tmp_path, capsys):
    case = tmp_path / "floor.toml"
    case.write_text((CASES / "dam_break.toml").read_text().replace("[time]\n", "[time]\ndt_floor = 1.0\n"))
    code = main([str(case), "--dp", "0.1", "--t-end", "0.5", "--out", str(tmp_path / "floor"), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and len(err) == 1 and "fell below time.dt_floor = 1 s at t = 0 s (step 0" in err[0]
    with h5py.File(tmp_path / "floor" / "run.h5") as f:
        frame = f["diagnostic_frame"]
        assert frame.attrs["reason"] == "dt_floor" and frame.attrs["step"] == 0 and "position" in frame
        assert "diagnostic_frame_failed" not in f


@pytest.mark.parametrize("spacing, parallel", [(0.1, True), (0.02, True), (0.1, False)])
def test_reductions_in_parallel_chunks_match_numpy_and_keep_a_nan(monkeypatch, spacing, parallel):
    """Above SERIAL_BELOW particles the reductions run in fixed chunks on all threads (here forced at 200 and
    5,000 fluid particles: chunks of 1 and of 3, most of them empty at 200), below it in one: the same maxima, sums and extents as
    numpy's, and a NaN in one particle's velocity or density reaches the guardrails (Taichi's fast math drops a
    NaN from a plain maximum)."""
    import taichi_sph.solver as solver_module

    if parallel:
        monkeypatch.setattr(solver_module, "SERIAL_BELOW", 0)
    config = load(CASES / "dam_break.toml", {"particles.spacing": spacing})
    _, _, solver = build_solver(config)
    from taichi_sph import reductions as reductions_module
    assert solver.reduction.chunks == (reductions_module.CHUNKS if parallel else 1)
    rng = np.random.default_rng(6)
    n = solver.n_fluid
    v = solver.velocity.to_numpy()
    v[:n] = rng.normal(size=(n, 2))
    solver.velocity.from_numpy(v)
    solver.compute_forces()
    r = solver.reductions()
    x, a, rho = solver.position.to_numpy()[:n], solver.acceleration.to_numpy()[:n], solver.density.to_numpy()[:n]
    speed2 = (v[:n] ** 2).sum(1)
    assert r["max_speed"] == pytest.approx(np.sqrt(speed2.max()), rel=1e-14)
    assert r["max_acceleration"] == pytest.approx(np.sqrt((a ** 2).sum(1).max()), rel=1e-14)
    assert r["kinetic_energy"] == pytest.approx(0.5 * solver.spec.mass * speed2.sum(), rel=1e-12)
    assert r["bulk_velocity"] == pytest.approx(v[:n, 0].mean(), rel=1e-12, abs=1e-15)
    assert r["max_density_error"] == pytest.approx(np.abs(rho / solver.spec.rho0 - 1.0).max(), rel=1e-12, abs=1e-15)
    np.testing.assert_array_equal(r["position_min"], x.min(0))
    np.testing.assert_array_equal(r["position_max"], x.max(0))
    v[n // 2, 1] = np.nan
    solver.velocity.from_numpy(v)
    r = solver.reductions()
    assert np.isnan(r["max_speed"]) and np.isnan(r["kinetic_energy"])
    rho_all = solver.density.to_numpy()
    rho_all[n - 1] = np.nan  # the last chunk's last particle; a maximum (not a sum) must keep it
    solver.density.from_numpy(rho_all)
    assert np.isnan(solver.reductions()["max_density_error"])
