"""The time loop's schedules: writers held by name, each due every T seconds or every N steps, and writing a
frame changes nothing in the numerics (no neighbour-list rebuild, no first-order leapfrog step)."""
import numpy as np
import pytest

from helpers import CASES
from taichi_sph.assemble import assemble
from taichi_sph.config import load
from taichi_sph.simulation import StepInterval, TimeInterval


class Recorder:
    """A writer that keeps the (frame, time, step) of every frame, and the states when asked."""

    def __init__(self, keep_states=False):
        self.frames, self.states, self.keep = [], [], keep_states

    def write_frame(self, index, time, step, state):
        self.frames.append((index, time, step))
        if self.keep:
            self.states.append(state)

    def write_diagnostics(self, rows):
        pass

    def write_statistics(self, results):
        pass

    def write_diagnostic_frame(self, *args, **kwargs):
        pass

    def close(self):
        pass


def simulation(tmp_path, integrator, writers, schedules=None, end=0.3):
    config = load(CASES / "dam_break.toml", {"particles.spacing": 0.1, "time.end": end, "output.interval": 0.01,
                                             "output.formats": [], "numerics.integrator": integrator,
                                             "output.directory": str(tmp_path)})
    sim, _ = assemble(config, tmp_path)
    sim.writers.update(writers)
    sim.schedules.update({name: (schedules or {}).get(name) or TimeInterval(0.01) for name in writers})
    return sim


@pytest.mark.parametrize("integrator", ["symplectic", "verlet"])
def test_writing_frames_changes_nothing(tmp_path, integrator):
    """The same steps (landing on t = k 0.01 s), once with a frame written at each and once without: the
    final states agree bit for bit. (Before, each frame rebuilt the neighbour list and, with the leapfrog,
    forced a first-order step, so results depended on output.interval.)"""
    finals = []
    for writes in (True, False):
        recorder = Recorder(keep_states=writes)
        sim = simulation(tmp_path / f"{integrator}_{writes}", integrator, {"frames": recorder},
                         schedules={"frames": TimeInterval(0.01)})
        if not writes:  # the same landing times, but the writer never asked to write
            sim.writers["frames"] = Recorder()
            sim._write_frame = lambda names=None, sim=sim: None
        sim.run()
        finals.append(sim.solver.state())
        if writes:
            assert len(recorder.frames) == 31  # t = 0, 0.01, ..., 0.3
    for key in ("position", "velocity", "density"):
        np.testing.assert_array_equal(finals[0][key], finals[1][key], err_msg=key)


def test_each_writer_on_its_own_schedule(tmp_path):
    every_step = Recorder()
    every_seven = Recorder()
    every_tenth_second = Recorder()
    sim = simulation(tmp_path, "symplectic", {"steps": every_step, "seven": every_seven, "tenth": every_tenth_second},
                     schedules={"steps": StepInterval(1), "seven": StepInterval(7), "tenth": TimeInterval(0.1)})
    summary = sim.run()
    steps = [s for _, _, s in every_step.frames]
    assert steps == list(range(0, summary.steps + 1))  # the start, every step (the last included)
    seven = [s for _, _, s in every_seven.frames]
    assert seven[0] == 0 and seven[-1] == summary.steps and all(s % 7 == 0 for s in seven[1:-1])
    assert len(seven) - 2 == summary.steps // 7 - (summary.steps % 7 == 0)
    times = [t for _, t, _ in every_tenth_second.frames]
    assert times == pytest.approx([0.0, 0.1, 0.2, 0.3], abs=1e-12)


def test_time_interval_lands_on_multiples():
    every = TimeInterval(0.05)
    assert every.next_time(0.0) == pytest.approx(0.05)
    assert every.next_time(0.05) == pytest.approx(0.10)  # a time already landed on is past
    assert every.next_time(0.051) == pytest.approx(0.10)
    assert every.due(0.05, 1, 0.03) and not every.due(0.04, 1, 0.03)
    with pytest.raises(ValueError):
        TimeInterval(0.0)
    with pytest.raises(ValueError):
        StepInterval(0)
