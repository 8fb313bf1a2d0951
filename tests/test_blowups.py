"""Genuine blow-ups, injected into a running dam break, are caught within a few steps.

The guardrails must not only let the shipped cases run: each of these states is really unstable (not a
reduction edited by hand, as in test_guards.py), and the run must stop within a few steps of the injection
with one line saying what happened, where and what to change, and with the state before the failing step
in run.h5:/diagnostic_frame. Measured steps from the injection to the stop: NaN 1, particle inside the wall
1, time step 30x too large 3, collapsing pair 8 (at the case's c0 = 400 m/s). What is no blow-up is not stopped: the same pair 1 dp apart,
or a particle thrown into the wall at 0.0975 c0, is stopped by the pressure and the run goes on.
"""
import h5py
import numpy as np
import pytest

from helpers import CASES
from taichi_sph.assemble import assemble
from taichi_sph.config import load
from taichi_sph.simulation import SimulationError

INJECT_AT = 20  # steps of a healthy collapse before the fault is injected
FEW = 10        # the run must stop within this many steps of the injection


class Injector:
    """A time-loop diagnostic that changes the solver's state once, after step ``at``."""

    def __init__(self, solver, at, change):
        self.solver, self.at, self.change = solver, at, change

    def after_step(self, time, step, reductions):
        if step == self.at:
            s = self.solver.state()
            self.change(s, self.solver)
            self.solver.load_state(s["position"], s["velocity"], s["density"], s["acceleration"])
            self.solver.renew_neighbours()
        return False

    def results(self):
        return None

    def status(self):
        return ""


def run_with(tmp_path, change, at=INJECT_AT, patch=None, monkeypatch=None):
    """The dam break at dp = 0.05 m with ``change(state, solver)`` applied after step ``at``:
    (the one-line message, the step it stopped at, run.h5)."""
    out = tmp_path / "run"
    out.mkdir()
    config = load(CASES / "dam_break.toml", {"particles.spacing": 0.05, "time.end": 0.5,
                                             "output.interval": 0.5, "output.formats": ["hdf5"],
                                             "output.directory": str(out)})
    sim, _ = assemble(config, out)
    if patch is not None:
        patch(sim.solver, monkeypatch)
    sim.add_diagnostic(Injector(sim.solver, at, change))
    with pytest.raises(SimulationError) as info:
        sim.run()
    message = str(info.value)
    assert "\n" not in message and ("particle" in message or "time.dt_floor" in message), message
    print(f"caught {sim.step - at} step(s) after the injection: {message[:60]}")
    return message, sim.step, out / "run.h5"


def assert_caught(message, stopped_at, h5, reasons, at=INJECT_AT):
    assert at < stopped_at <= at + FEW, (stopped_at, message)
    with h5py.File(h5) as f:
        frame = f["diagnostic_frame"]
        assert frame.attrs["reason"] in reasons, (frame.attrs["reason"], message)
        # the state the failing step started from (the injection bypassed the check of step ``at``, so it
        # may be the injected state itself), and the failing state beside it
        assert at <= frame.attrs["step"] < stopped_at and "position" in frame
        assert "diagnostic_frame_failed" in f and f["diagnostic_frame_failed"].attrs["step"] == stopped_at


def fluid_index(state, where):
    """The fluid particle nearest to the point ``where``."""
    fluid = np.flatnonzero(state["kind"] == 0)
    return fluid[np.argmin(np.linalg.norm(state["position"][fluid] - np.asarray(where), axis=1))]


def test_a_nan_in_one_density_is_caught_at_the_next_step(tmp_path):
    def change(s, solver):
        s["density"][fluid_index(s, (0.5, 1.0))] = np.nan

    message, stopped, h5 = run_with(tmp_path, change)
    assert "NaN" in message
    assert_caught(message, stopped, h5, {"nan"})


def test_a_particle_started_inside_the_wall_is_caught(tmp_path):
    """A fluid particle moved into the second layer of wall particles (1.5 dp behind the face)."""
    def change(s, solver):
        i = fluid_index(s, (0.0, 1.0))
        s["position"][i] = (-0.075, s["position"][i][1])

    message, stopped, h5 = run_with(tmp_path, change)
    assert "walls.x_min" in message
    assert_caught(message, stopped, h5, {"wall"})


def test_a_collapsing_particle_pair_is_caught(tmp_path):
    """Two fluid particles in the column's core put 5% of a spacing apart and driven into each other at
    0.0975 c0 each (just under the Mach guard's speed): the pair's compression outruns what the pressure can
    stop and the density guard trips. (The same pair 1 dp apart is stopped by its pressure: no blow-up.)"""
    def change(s, solver):
        speed = 0.0975 * solver.spec.c0
        i = fluid_index(s, (0.5, 0.5))
        j = fluid_index(s, (0.55, 0.5))
        s["position"][j] = s["position"][i] + (0.05 * solver.spec.dp, 0.0)
        s["velocity"][i], s["velocity"][j] = (speed, 0.0), (-speed, 0.0)

    message, stopped, h5 = run_with(tmp_path, change)
    assert "density error" in message
    assert_caught(message, stopped, h5, {"density"})


def test_a_time_step_far_too_large_is_caught(tmp_path, monkeypatch):
    """From step 20 on, every step is 30 times the stable one (as a CFL of 7.5 would give): the explicit
    integration blows up and the guardrails stop it within a few steps."""
    def patch(solver, monkeypatch):
        stable = solver.stable_dt
        state = {"on": False}

        def too_large(*args, **kwargs):
            return stable(*args, **kwargs) * (30.0 if state["on"] else 1.0)

        monkeypatch.setattr(solver, "stable_dt", too_large)
        patch.state = state

    def change(s, solver):
        patch.state["on"] = True

    message, stopped, h5 = run_with(tmp_path, change, patch=patch, monkeypatch=monkeypatch)
    assert_caught(message, stopped, h5, {"mach", "density", "wall", "nan", "dt_floor"})
