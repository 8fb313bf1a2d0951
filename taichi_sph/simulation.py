"""The time loop: clock, adaptive dt, frame schedule, diagnostics, and a NaN check. It never prints;
progress goes to a callback that the command line provides."""
from __future__ import annotations

import math
import time as wallclock
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .config import Config
from .io.hdf5 import DIAGNOSTICS
from .guards import GuardTripped, Guardrails
from .neighbours import NeighbourOverflow
from .solver import Solver


class SimulationError(Exception):
    """The run became unphysical and was stopped; the message says what happened and what to change."""


@dataclass
class Progress:
    time: float
    end: float
    step: int
    steps_per_second: float
    eta_seconds: float
    dt: float
    max_density_error: float
    phase: str = ""


@dataclass
class Summary:
    steps: int = 0
    frames: int = 0
    wall_seconds: float = 0.0
    end_time: float = 0.0
    interrupted: bool = False
    stopped_by: str = ""
    diagnostics: dict = field(default_factory=dict)


class Simulation:
    def __init__(self, config: Config, solver: Solver, writers: list, *, start_time: float = 0.0,
                 start_step: int = 0, start_frame: int | None = None,
                 progress: Callable[[Progress], None] | None = None, progress_interval: float = 1.0,
                 diagnostics: list | None = None, warn: Callable[[str], None] | None = None):
        """``start_frame`` is the index of the frame the run restarts from (None for a fresh run)."""
        self.config, self.solver, self.writers = config, solver, writers
        self.time, self.step = start_time, start_step
        self.frame = 0 if start_frame is None else start_frame + 1
        self.fresh = start_frame is None
        self.progress, self.progress_interval = progress, progress_interval
        self.interval = config.output.interval
        self._rows: dict[str, list] = {name: [] for name in DIAGNOSTICS}
        self.diagnostics = list(diagnostics or [])  # objects with after_step(time, step, reductions) -> stop?
        self.guards = Guardrails(config, solver, warn)

    def _frame_time(self, index: int) -> float:
        return index * self.interval

    def _write_frame(self):
        state = self.solver.state()
        self._flush_diagnostics()
        for w in self.writers:
            w.write_frame(self.frame, self.time, self.step, state)
        self._write_statistics()
        self.frame += 1
        self.solver.renew_neighbours()  # a run restarted from this frame rebuilds its list here too

    def _check_guards(self, reductions: dict, before: tuple | None, tripped: GuardTripped | None = None):
        """Stop the run if the current state breaks a guardrail. /diagnostic_frame gets the state before: the
        one the failing step started from (``before`` = its time and step, kept by Solver.step),
        and /diagnostic_frame_failed the failing state; a start state that fails (``before`` None) is written
        as /diagnostic_frame alone."""
        try:
            if tripped is not None:  # found during the step
                raise tripped
            self.guards.check(self.time, self.step, reductions)
        except GuardTripped as exc:
            now = self.solver.state()
            if before is None:
                self._write_diagnostic_frame(self.time, self.step, now, exc.reason, str(exc))
                where = " (the start state, written to run.h5:/diagnostic_frame)"
            else:
                self._write_diagnostic_frame(*before, self.solver.remembered_state(), exc.reason, str(exc),
                                             failed=(self.time, self.step, now))
                where = (f" (the state before, at t = {before[0]:.6g} s (step {before[1]}), written to "
                         "run.h5:/diagnostic_frame; the failing state to /diagnostic_frame_failed)")
            raise SimulationError(f"{exc}{where if self._has_run_file else ''}") from None

    def _overflow(self, exc: NeighbourOverflow) -> GuardTripped:
        return GuardTripped("neighbours", f"{exc} at t = {self.time:.6g} s (step {self.step}): "
                                          "reduce time.cfl or raise fluid.sound_speed")

    @property
    def _has_run_file(self) -> bool:
        return "hdf5" in self.config.output.formats

    def _write_diagnostic_frame(self, time, step, state, reason, message, failed=None):
        """``state`` at (time, step): the last state that passed the guardrails; ``failed``: (time, step,
        state) of the step that tripped them."""
        self._flush_diagnostics()
        for w in self.writers:
            w.write_diagnostic_frame(time, step, state, reason, message, failed=failed)

    def _write_statistics(self):
        for d in self.diagnostics:
            results = d.results()
            if results:
                for w in self.writers:
                    w.write_statistics(results)

    def _flush_diagnostics(self):
        rows = {k: np.asarray(v) for k, v in self._rows.items()}
        for w in self.writers:
            w.write_diagnostics(rows)
        for v in self._rows.values():
            v.clear()

    def _record(self, dt: float, r: dict):
        for name, value in (("step", self.step), ("time", self.time), ("dt", dt),
                            ("kinetic_energy", r["kinetic_energy"]),
                            ("max_density_error", r["max_density_error"]),
                            ("particle_count", self.solver.n_fluid),
                            ("bulk_velocity", r["bulk_velocity"])):
            self._rows[name].append(value)

    def run(self) -> Summary:
        cfg = self.config.time
        end = cfg.end
        solver = self.solver
        summary = Summary()
        start_wall = wallclock.perf_counter()
        last_report, steps_at_start = start_wall, self.step
        start_tripped = None
        if self.fresh:
            try:
                solver.compute_forces()  # a^0 for the first kick
            except NeighbourOverflow as exc:
                start_tripped = self._overflow(exc)
            self._write_frame()
        reductions = solver.reductions()
        for d in self.diagnostics:
            d.after_step(self.time, self.step, reductions)
        try:
            # the start state: a case set up badly stops at its first step
            self._check_guards(reductions, None, start_tripped)
            while self.time < end * (1.0 - 1e-12):
                dt = solver.stable_dt(cfg.cfl, cfg.force_cfl, cfg.viscous_cfl, reductions)
                if not math.isfinite(dt) or dt < cfg.dt_floor:
                    message = (f"time step {dt:.3g} s fell below time.dt_floor = {cfg.dt_floor:g} s at t = {self.time:.6g} s "
                               f"(step {self.step}, max |a| = {reductions['max_acceleration']:.3g} m/s^2): the run is "
                               "unstable; reduce time.cfl or check the case set-up")
                    # the state that gave this dt passed the guardrails: it is the diagnostic frame
                    self._write_diagnostic_frame(self.time, self.step, solver.state(), "dt_floor", message)
                    raise SimulationError(message + (" (state written to run.h5:/diagnostic_frame)"
                                                     if self._has_run_file else ""))
                target = min(self._frame_time(self.frame), end)
                land = self.time + dt >= target * (1.0 - 1e-12)
                if land:
                    dt = target - self.time
                elif self.time + 2.0 * dt > target:  # split the remainder evenly instead of a sliver step
                    dt = 0.5 * (target - self.time)
                before = (self.time, self.step)  # the step keeps the state it starts from: the last to pass the guardrails
                tripped = None
                try:
                    solver.step(dt)
                except NeighbourOverflow as exc:
                    tripped = exc
                self.step += 1
                self.time = target if land else self.time + dt
                if tripped is not None:
                    tripped = self._overflow(tripped)
                reductions = solver.reductions()
                self._record(dt, reductions)
                self._check_guards(reductions, before, tripped)
                stop = False
                for d in self.diagnostics:
                    stop |= bool(d.after_step(self.time, self.step, reductions))
                if land or stop:
                    self._write_frame()
                if stop:
                    summary.stopped_by = "statistics complete"
                    break
                now = wallclock.perf_counter()
                if self.progress and now - last_report >= self.progress_interval:
                    rate = (self.step - steps_at_start) / (now - start_wall)
                    eta = (end - self.time) / dt / rate if rate > 0 and dt > 0 else float("inf")
                    phase = ", ".join(d.status() for d in self.diagnostics)
                    self.progress(Progress(self.time, end, self.step, rate, eta, dt, reductions["max_density_error"], phase))
                    last_report = now
        except KeyboardInterrupt:
            summary.interrupted = True
        finally:
            self._flush_diagnostics()
            self._write_statistics()
            for d in self.diagnostics:
                if hasattr(d, "close"):
                    d.close()
            for w in self.writers:
                w.close()
        summary.steps = self.step - steps_at_start
        summary.frames = self.frame
        summary.wall_seconds = wallclock.perf_counter() - start_wall
        summary.end_time = self.time
        summary.diagnostics = reductions
        return summary
