"""Polite on a user's machine, honest about size and progress: threads capped to the usable cores, passive waiting
by default, the memory and disk of a run estimated (and a run too big refused) before anything is allocated,
no ETA while kernels compile, and the ETA of a channel run counted to the end of its averaging."""
import math
import subprocess
import sys

import pytest

from helpers import CASES, ROOT
from taichi_sph import resources
from taichi_sph.cli import _progress_text, _run_parser, main

SMALL = [str(CASES / "dam_break.toml"), "--dp", "0.1", "--t-end", "0.01"]


# ------------------------------------------------------------------------------------------ threads and waiting
def test_threads_above_the_cores_are_capped_with_one_warning(tmp_path, capsys, monkeypatch):
    import taichi_sph.runtime as runtime

    asked = []
    real = runtime.ensure_taichi
    monkeypatch.setattr(runtime, "ensure_taichi", lambda arch, threads, precision: asked.append(threads) or real(arch, threads, precision))
    # a full disk on top: the run still goes, with its own warning line
    monkeypatch.setattr(resources, "free_disk", lambda d: (tmp_path, 1000))
    cores = resources.usable_cores()
    assert main(SMALL + ["--threads", "999", "--out", str(tmp_path / "run"), "--quiet"]) == 0
    err = capsys.readouterr().err
    warnings = [line for line in err.splitlines() if line.startswith("warning:")]
    assert f"warning: --threads 999 is more than the {cores} usable cores: using {cores}" in warnings
    assert asked == [cores]
    disk = [w for w in warnings if "free on" in w]
    assert len(disk) == 1 and "output.interval" in disk[0] and len(warnings) == 2
    runtime.ensure_taichi("cpu", None, "f64")  # as conftest: the other tests' runtime


def test_study_threads_are_capped_too(capsys):
    cores = resources.usable_cores()
    study = CASES / "studies" / "poiseuille_convergence.toml"
    assert main(["study", str(study), "--threads", "999", "--workers", "1", "--dry-run"]) == 0
    out = capsys.readouterr()
    assert f"1 worker process(es) x {cores} thread(s) on {cores} cores" in out.out
    assert f"--threads 999 is more than the {cores} usable cores" in out.err


def test_passive_wait_is_the_default_and_active_an_option():
    assert _run_parser().parse_args(["c.toml"]).wait == "passive"
    assert _run_parser().parse_args(["c.toml", "--wait", "active"]).wait == "active"
    assert "passive (default)" in _run_parser().format_help().replace("\n", " ").replace("  ", " ")


def test_bench_says_which_wait_it_used(monkeypatch, capsys):
    from taichi_sph import bench

    def fake(n, threads, precision, steps, integrator, wait, min_seconds=0.0, overrides=None, dimension=2):
        speed = 0.8e6 if overrides else 1e6  # a variant 0.8 times as fast
        return {"n_fluid": n, "n": n, "threads": threads, "precision": precision, "integrator": "symplectic",
                "wait": wait, "particle_steps_per_s": speed, "pass_share": {"forces": 0.5}, "bytes_per_particle": 300,
                "step_ms": 1.0, "interactions_per_s": 1e7, "neighbours_mean": 18.0, "list_builds": 1, "steps": 10}
    monkeypatch.setattr(bench, "_run_worker", fake)
    monkeypatch.chdir(ROOT)
    for wait in ("active", "passive"):
        assert bench.main(["--sizes", "10k", "--threads", "1", "--precision", "f64", "--wait", wait]) == 0
        assert f"{wait} wait between parallel loops" in capsys.readouterr().out
    assert bench.main(["--sizes", "10k", "--threads", "1", "--precision", "f64"]) == 0
    assert "active wait" in capsys.readouterr().out  # the benchmark keeps the active wait by default, and says so
    # --against: each configuration and its variant back to back, the variant's throughput as a ratio
    assert bench.main(["--sizes", "10k", "--threads", "1", "--precision", "f64", "--repeats", "2",
                       "--against", "numerics.pressure_gradient=renormalised"]) == 0
    out = capsys.readouterr().out
    assert "the variant numerics.pressure_gradient=renormalised" in out
    assert "| 0.80 |" in out  # the ratio column of the variant's table


# ------------------------------------------------------------------------------------------------------- size
def _prepared(case, overrides):
    from taichi_sph.assemble import prepare
    from taichi_sph.config import load
    return prepare(load(case, overrides))


@pytest.mark.parametrize("case, dp", [("dam_break.toml", 0.05), ("nichols.toml", 0.004)])
def test_field_estimate_matches_the_allocated_fields(case, dp):
    """The estimate mirrors the fields of the solver's parts (Solver.parts: particles, passes, reductions,
    neighbour list, cell grid): it must follow when they change (bench.field_bytes counts them)."""
    from taichi_sph.assemble import build_solver
    from taichi_sph.bench import field_bytes
    from taichi_sph.config import load

    config = load(CASES / case, {"particles.spacing": dp})
    prepared = _prepared(CASES / case, {"particles.spacing": dp})
    _, _, spec, size, _ = prepared
    _, _, s = build_solver(config, prepared)
    allocated = field_bytes(*s.parts)
    walls = s.position.to_numpy()[s.n - s.n_wall:]
    assert resources.field_bytes(spec, s.n, s.n_wall, walls) == pytest.approx(allocated, rel=0.01)
    assert size.particles == s.n and size.frame["hdf5"] == sum(v.nbytes for v in s.state().values())


def test_memory_estimate_within_half_of_the_measured_peak(tmp_path):
    """A 24k-particle dam break in a fresh process: its peak resident memory (VmHWM) against the estimate."""
    code = ("import sys; from taichi_sph.cli import main; rc = main(sys.argv[1:]); "
            "print([l for l in open('/proc/self/status') if l.startswith('VmHWM')][0].split()[1]); sys.exit(rc)")
    args = [str(CASES / "dam_break.toml"), "--dp", "0.01", "--t-end", "0.002", "--threads", "1",
            "--out", str(tmp_path / "run")]
    done = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert done.returncode == 0, done.stderr
    peak = int(done.stdout.split()[-1]) * 1024
    size = _prepared(CASES / "dam_break.toml", {"particles.spacing": 0.01})[3]
    assert size.particles > 20_000 and "  size: about" in done.stdout and "HDF5" in done.stdout
    assert peak / 1.5 < size.memory < peak * 1.5, (peak, size.memory)


def test_run_too_big_for_the_memory_is_refused_before_anything_is_written(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(resources, "available_memory", lambda: 150_000_000)  # less than the runtime alone
    out = tmp_path / "deep" / "run"
    assert main(SMALL + ["--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("error: ") and "particles.spacing" in err
    assert "available" in err and "Traceback" not in err
    assert not (tmp_path / "deep").exists()


def test_spacing_far_too_small_is_refused_before_the_scene_is_built(monkeypatch):
    """The scene's wall lattice spans the whole domain: counted first, it is never built for a hopeless run."""
    import taichi_sph.assemble as assemble
    from taichi_sph.resources import TooBig

    monkeypatch.setattr(resources, "available_memory", lambda: 2_000_000_000)
    monkeypatch.setattr(assemble, "build_scene", lambda *a: pytest.fail("built the scene"))
    with pytest.raises(TooBig, match=r"particles\.spacing: 0\.0004 m gives 1[0-9,]+ particles"):
        _prepared(CASES / "dam_break.toml", {"particles.spacing": 4e-4})


# --------------------------------------------------------------------------------------------------- progress
def _run(tmp_path, case, overrides, diagnostics=()):
    from taichi_sph.assemble import assemble
    from taichi_sph.config import load

    config = load(case, {"output.directory": str(tmp_path / "run")} | overrides)
    (tmp_path / "run").mkdir()
    sim, _ = assemble(config, tmp_path / "run")
    reports = []
    sim.progress, sim.progress_interval = reports.append, 0.0
    for d in diagnostics:
        sim.add_diagnostic(d)
    return sim.run(), reports


def test_no_eta_while_kernels_compile(tmp_path):
    _, reports = _run(tmp_path, CASES / "dam_break.toml", {"particles.spacing": 0.1, "time.end": 0.01})
    first = reports[0]
    assert first.step == 0 and first.compiling and math.isnan(first.eta_seconds)  # said at once, before step 1
    assert "compiling kernels" in _progress_text(first) and "ETA" not in _progress_text(first)
    for p in reports:
        assert p.compiling == (p.step < 2)
        if p.compiling:
            assert math.isnan(p.eta_seconds)
    later = [p for p in reports if p.step > 3]
    assert later and all(math.isfinite(p.eta_seconds) and p.steps_per_second > 0 for p in later)
    assert "ETA " in _progress_text(later[-1]) and "compiling" not in _progress_text(later[-1])


class _StopsAt:
    """A diagnostic that will stop the run at ``t`` (as statistics with stop_when_done do)."""

    def __init__(self, t):
        self.t = t

    def after_step(self, time, step, reductions):
        return time >= self.t

    def expected_end(self):
        return self.t, False

    def status(self):
        return ""

    def results(self):
        return {}


def test_eta_and_bar_count_to_a_diagnostics_expected_end(tmp_path):
    summary, reports = _run(tmp_path, CASES / "dam_break.toml", {"particles.spacing": 0.1, "time.end": 1.0},
                            [_StopsAt(0.02)])
    assert summary.end_time < 0.03
    assert all(p.end == 0.02 for p in reports)
    timed = [p for p in reports if math.isfinite(p.eta_seconds)]
    # the remaining simulated time is to 0.02 s: with time.end = 1 s the ETA would be ~50x the run so far
    assert timed and all(p.eta_seconds < 60 for p in timed)


def test_channel_statistics_expected_end():
    from collections import deque
    from types import SimpleNamespace

    from taichi_sph.statistics import ChannelStatistics

    d = ChannelStatistics.__new__(ChannelStatistics)
    d.settings = SimpleNamespace(steady_window=4.0, steady_tolerance=0.005, averaging_time=4.0, stop_when_done=True)
    d.history, d.phase, d.start_time, d.time = deque(), "spin-up", None, 0.0
    assert d.expected_end() == (8.0, True)  # the earliest: a full window, then the averaging
    d.history.extend([(0.0, 0.1), (1.0, 0.2)])
    d.time = 6.0
    assert d.expected_end() == (10.0, True)  # the window is full: steady could be found now
    d.phase, d.start_time, d.time = "averaging", 10.6, 12.0
    assert d.expected_end() == (14.6, False)
    d.phase, d.time = "done", 14.6
    assert d.expected_end() == (14.6, False)
    d.settings.stop_when_done = False
    assert d.expected_end() is None  # runs to time.end


def test_channel_run_progress_follows_the_averaging_end(tmp_path):
    overrides = {"particles.spacing": 0.005, "time.end": 5.0, "statistics.start_time": 0.02,
                 "statistics.averaging_time": 0.03, "statistics.sample_every": 5, "output.interval": 1.0}
    summary, reports = _run(tmp_path, CASES / "nichols.toml", overrides)
    assert summary.stopped_by == "statistics complete"
    assert all(p.end == pytest.approx(0.05, abs=0.005) for p in reports)
    text = _progress_text(reports[-1])
    assert "/0.05" in text and "ETA >=" not in text
