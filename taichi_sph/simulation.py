"""The time loop: clock, adaptive dt, writers and diagnostics held by name, each on its own schedule, and
the guardrails. It never prints; progress goes to a callback that the command line provides.

In the manner of Oceananigans' ``Simulation``: a writer is due on its schedule (``TimeInterval``: every T
seconds of simulated time, the step shortened to land on it; ``StepInterval``: every N steps), and a
diagnostic (``after_step(time, step, reductions) -> stop?``) is called on its own (default every step).
Writing a frame reads the state and changes nothing in the numerics: the neighbour list is kept and the
integrator goes on as if nothing had been written.
"""
from __future__ import annotations

import math
import time as wallclock
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .config import Config
from .io.hdf5 import HDF5Writer
from .io.run_folder import os_reason
from .guards import GuardTripped, Guardrails
from .boundaries import CapacityExceeded
from .neighbours import NeighbourOverflow
from .solver import Solver


class SimulationError(Exception):
    """The run became unphysical and was stopped; the message says what happened and what to change."""


class OutputError(Exception):
    """Writing the output failed (no space, quota, permission, ...) and the run was stopped; the message names
    the file and the OS error, and says to where run.h5 is complete."""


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
    compiling: bool = False    # Taichi is still compiling the step's kernels: no rate, no ETA (nan) yet
    eta_at_least: bool = False  # ``end`` is only the earliest the run can stop (a diagnostic's expected_end)


# Taichi compiles each kernel on its first call: the start (forces, neighbour list, first frame) and the first
# steps take seconds each (the first progress line once showed an ETA of 13 h for a 2-minute run); the rate and
# the ETA are measured from the end of this step on
WARMUP_STEPS = 2


@dataclass
class Summary:
    steps: int = 0
    frames: int = 0
    wall_seconds: float = 0.0
    end_time: float = 0.0
    interrupted: bool = False
    stopped_by: str = ""
    diagnostics: dict = field(default_factory=dict)


class TimeInterval:
    """Due every ``seconds`` of simulated time, at t = k seconds; the time loop lands a step on each."""

    def __init__(self, seconds: float):
        if not seconds > 0.0:
            raise ValueError(f"a time interval must be positive (got {seconds})")
        self.seconds = seconds

    def next_time(self, time: float) -> float:
        """The first due time after ``time``."""
        k = math.floor(time / self.seconds * (1.0 + 1e-12)) + 1
        return k * self.seconds

    def due(self, time: float, step: int, previous_time: float) -> bool:
        """A due time lies in (previous_time, time] (the step that landed on it)."""
        return self.next_time(previous_time) <= time * (1.0 + 1e-12)


class StepInterval:
    """Due every ``steps`` steps."""

    def __init__(self, steps: int):
        if steps < 1:
            raise ValueError(f"a step interval must be at least 1 (got {steps})")
        self.steps = steps

    def next_time(self, time: float) -> float:
        return math.inf

    def due(self, time: float, step: int, previous_time: float) -> bool:
        return step % self.steps == 0


def _unique(name: str, taken) -> str:
    while name in taken:
        name += "_"
    return name


def _named(items) -> dict:
    """A dict of name -> item from a dict, or from a list (each named by its class, made unique)."""
    if isinstance(items, dict):
        return dict(items)
    out = {}
    for item in items or ():
        out[_unique(type(item).__name__, out)] = item
    return out


class Simulation:
    def __init__(self, config: Config, solver: Solver, writers: dict | list, *, start_time: float = 0.0,
                 start_step: int = 0, start_frame: int | None = None,
                 progress: Callable[[Progress], None] | None = None, progress_interval: float = 1.0,
                 diagnostics: dict | list | None = None, warn: Callable[[str], None] | None = None,
                 schedules: dict | None = None):
        """``writers``: name -> writer (write_frame, write_diagnostics, write_statistics, write_diagnostic_frame,
        close), each due on ``schedules[name]`` (default: every output.interval seconds, and always at the start
        and the end); ``diagnostics``: name -> object with after_step(time, step, reductions) -> stop?, every
        step unless add_diagnostic gives a schedule. ``start_frame``: the index of the frame the run restarts
        from (None for a fresh run)."""
        self.config, self.solver = config, solver
        self.writers = _named(writers)
        self.schedules = {name: (schedules or {}).get(name) or TimeInterval(config.output.interval)
                          for name in self.writers}
        self.time, self.step = start_time, start_step
        self.frame = 0 if start_frame is None else start_frame + 1
        self.fresh = start_frame is None
        self.progress, self.progress_interval = progress, progress_interval
        self._rows: dict[str, list] = {name: [] for name in solver.diagnostic_names}
        self.diagnostics: dict = {}
        self.diagnostic_schedules: dict = {}
        for name, d in _named(diagnostics).items():
            self.add_diagnostic(d, name)
        self.guards = Guardrails(config, solver, warn)
        self._failed: set[int] = set()  # id() of the writers that failed: nothing more is asked of them
        self._written: dict[int, tuple[int, float]] = {}  # id() of writer -> (frame, time) of its last frame
        if start_frame is not None:
            self._written = {id(w): (start_frame, start_time) for w in self.writers.values()}

    def add_diagnostic(self, diagnostic, name: str | None = None, schedule=None) -> None:
        """Call ``diagnostic.after_step`` on ``schedule`` (default every step); ``name`` defaults to its class."""
        name = _unique(name or type(diagnostic).__name__, self.diagnostics)
        self.diagnostics[name] = diagnostic
        self.diagnostic_schedules[name] = schedule or StepInterval(1)

    def _call(self, w, method: str, *args, **kwargs):
        """One writer call; an OSError stops the run as an OutputError naming the file, and that writer is
        not used again (a file that failed a write is not written into again)."""
        if id(w) in self._failed:
            return
        try:
            getattr(w, method)(*args, **kwargs)
        except OSError as exc:
            self._failed.add(id(w))
            raise OutputError(self._output_failure(w, exc)) from None

    def _output_failure(self, w, exc: OSError) -> str:
        target = (getattr(w, "current", None) or getattr(w, "path", None) or exc.filename
                  or next((d.path for d in self.diagnostics.values() if hasattr(d, "path")), None) or "the output")
        message = (f"cannot write {target}: {os_reason(exc)}; the run stopped at t = {self.time:.6g} s "
                   f"(step {self.step})")
        for h in self.writers.values():
            if isinstance(h, HDF5Writer) and not h.failed:
                if id(h) in self._written:
                    frame, time = self._written[id(h)]
                    message += f"; {h.path} holds every frame to frame {frame} at t = {time:.6g} s"
                break
        return message

    def _finish(self) -> OutputError | None:
        """Flush the diagnostics and statistics and close every writer, whatever failed before; returns the
        first failure (None if none)."""
        first = None
        for flush in (self._flush_diagnostics, self._write_statistics):
            try:
                flush()
            except OutputError as exc:
                first = first or exc
        for d in self.diagnostics.values():
            if hasattr(d, "close"):
                try:
                    d.close()
                except OSError as exc:
                    first = first or OutputError(self._output_failure(d, exc))
        for w in self.writers.values():
            try:
                w.close()
            except OSError as exc:
                first = first or OutputError(self._output_failure(w, exc))
        return first

    def _next_landing(self, end: float) -> float:
        """The next time a step must land on: the earliest due time of a writer, or the end."""
        return min([end] + [s.next_time(self.time) for s in self.schedules.values()])

    def _write_frame(self, names=None):
        """A frame to the writers ``names`` (default all). Reads the state; changes nothing in the solver."""
        names = list(self.writers) if names is None else names
        if not names:
            return
        state = self.solver.state()
        if self.solver.boundaries is not None:
            # particles enter and leave at list builds: one right after each frame makes a restart from the frame
            # exchange them exactly as the run that wrote it did
            self.solver.renew_neighbours()
        self._flush_diagnostics()
        for name in names:
            w = self.writers[name]
            self._call(w, "write_frame", self.frame, self.time, self.step, state)
            if id(w) not in self._failed:
                self._written[id(w)] = (self.frame, self.time)
        self._write_statistics()
        self.frame += 1

    def _check_guards(self, reductions: dict, before: tuple | None, tripped: GuardTripped | None = None):
        """Stop the run if the current state breaks a guardrail. /diagnostic_frame gets the state before: the
        one the failing step started from (``before`` = its time and step; the step's first kernel keeps its
        state, Particles.remember), and /diagnostic_frame_failed the failing state; a start state that fails
        (``before`` None) is written as /diagnostic_frame alone."""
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

    def _overflow(self, exc: NeighbourOverflow | CapacityExceeded) -> GuardTripped:
        if isinstance(exc, CapacityExceeded):
            return GuardTripped("capacity", f"{exc} at t = {self.time:.6g} s (step {self.step}): raise "
                                            "particles.capacity, or check that the outflow can take what the inflow delivers")
        return GuardTripped("neighbours", f"{exc} at t = {self.time:.6g} s (step {self.step}): "
                                          "reduce time.cfl or raise fluid.sound_speed")

    @property
    def _has_run_file(self) -> bool:
        return "hdf5" in self.config.output.formats

    def _write_diagnostic_frame(self, time, step, state, reason, message, failed=None):
        """``state`` at (time, step): the last state that passed the guardrails; ``failed``: (time, step,
        state) of the step that tripped them."""
        self._flush_diagnostics()
        for w in self.writers.values():
            self._call(w, "write_diagnostic_frame", time, step, state, reason, message, failed=failed)

    def _write_statistics(self):
        for d in self.diagnostics.values():
            results = d.results()
            if results:
                for w in self.writers.values():
                    self._call(w, "write_statistics", results)

    def _flush_diagnostics(self):
        rows = {k: np.asarray(v) for k, v in self._rows.items()}
        for w in self.writers.values():
            self._call(w, "write_diagnostics", rows)
        for v in self._rows.values():
            v.clear()

    def _record(self, dt: float, r: dict):
        for name, value in (("step", self.step), ("time", self.time), ("dt", dt),
                            ("kinetic_energy", r["kinetic_energy"]),
                            ("max_density_error", r["max_density_error"]),
                            ("particle_count", self.solver.n_fluid),
                            ("bulk_velocity", r["bulk_velocity"]), *self.solver.mass_balance().items(),
                            *self.solver.outflow_control().items()):
            self._rows[name].append(value)

    def _expected_end(self, end: float) -> tuple[float, bool]:
        """The time the run is expected to stop at, and whether that is only the earliest it can: ``end``
        (time.end), or earlier where a diagnostic stops the run (statistics.stop_when_done) and says when."""
        best, at_least = end, False
        for d in self.diagnostics.values():
            guess = d.expected_end() if hasattr(d, "expected_end") else None
            if guess is not None and guess[0] < best:
                best, at_least = guess
        return max(best, self.time), at_least  # a restart asks before the diagnostics have seen its start time

    def run(self) -> Summary:
        cfg = self.config.time
        end = cfg.end
        solver = self.solver
        summary = Summary()
        start_wall = wallclock.perf_counter()
        last_report, steps_at_start = start_wall, self.step
        rate_clock = None  # (wall time, step, time) at the end of the warm-up: the rate is measured from here
        if self.progress:  # the start compiles the first kernels: say so at once
            self.progress(Progress(self.time, self._expected_end(end)[0], self.step, 0.0, math.nan, math.nan, math.nan,
                                   compiling=True))
        start_tripped = None
        if self.fresh:
            try:
                solver.compute_forces()  # a^0 for the first kick
            except (NeighbourOverflow, CapacityExceeded) as exc:
                start_tripped = self._overflow(exc)
        try:
            if self.fresh:
                self._write_frame()
            else:  # a writer whose restart frame was lost with the run it continues writes it again
                for w in self.writers.values():
                    if hasattr(w, "resume"):
                        self._call(w, "resume", self.frame - 1, self.time, self.step, solver.state())
        except OutputError:
            self._finish()
            raise
        reductions = solver.reductions()
        for d in self.diagnostics.values():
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
                target = self._next_landing(end)
                land = self.time + dt >= target * (1.0 - 1e-12)
                if land:
                    dt = target - self.time
                elif self.time + 2.0 * dt > target:  # split the remainder evenly instead of a sliver step
                    dt = 0.5 * (target - self.time)
                before = (self.time, self.step)  # the step keeps the state it starts from: the last to pass the guardrails
                previous_time = self.time
                tripped = None
                try:
                    solver.step(dt)
                except (NeighbourOverflow, CapacityExceeded) as exc:
                    tripped = exc
                self.step += 1
                self.time = target if land else self.time + dt
                if tripped is not None:
                    tripped = self._overflow(tripped)
                reductions = solver.reductions()
                self._record(dt, reductions)
                self._check_guards(reductions, before, tripped)
                stop = False
                for name, d in self.diagnostics.items():
                    if self.diagnostic_schedules[name].due(self.time, self.step, previous_time):
                        stop |= bool(d.after_step(self.time, self.step, reductions))
                if stop or self.time >= end * (1.0 - 1e-12):  # the last frame: every writer
                    self._write_frame()
                else:
                    self._write_frame([name for name, schedule in self.schedules.items()
                                       if schedule.due(self.time, self.step, previous_time)])
                if stop:
                    summary.stopped_by = "statistics complete"
                    break
                now = wallclock.perf_counter()
                if rate_clock is None and self.step - steps_at_start >= WARMUP_STEPS:
                    rate_clock = (now, self.step, self.time)
                if self.progress and now - last_report >= self.progress_interval:
                    target, at_least = self._expected_end(end)
                    rate, eta = 0.0, math.nan
                    if rate_clock is not None and self.time > rate_clock[2] and now > rate_clock[0]:
                        rate = (self.step - rate_clock[1]) / (now - rate_clock[0])
                        # simulated time per wall second since the warm-up (not the last dt: a step that lands on
                        # a frame is a sliver of one)
                        eta = max(0.0, target - self.time) * (now - rate_clock[0]) / (self.time - rate_clock[2])
                    phase = ", ".join(d.status() for d in self.diagnostics.values())
                    self.progress(Progress(self.time, target, self.step, rate, eta, dt, reductions["max_density_error"], phase,
                                           compiling=rate_clock is None, eta_at_least=at_least))
                    last_report = now
        except KeyboardInterrupt:
            summary.interrupted = True
        except OSError as exc:  # outside the writers: the in-run movie
            raise OutputError(self._output_failure(None, exc)) from None
        finally:
            late = self._finish()
        if late is not None:  # the run went to its end but its last writes failed
            raise late
        summary.steps = self.step - steps_at_start
        summary.frames = self.frame
        summary.wall_seconds = wallclock.perf_counter() - start_wall
        summary.end_time = self.time
        summary.diagnostics = reductions
        return summary
