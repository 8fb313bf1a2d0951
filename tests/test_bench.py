"""The throughput benchmark measures what it says: pass shares, memory, targets, baseline ratios.

Every test here shares the session's Taichi runtime (tests/conftest.py: every core, f64); a measurement with
another thread count or precision runs in a worker process of its own, as the bench runs each configuration.
"""
import json
import os
import threading

import pytest

from helpers import CASES, ROOT
from taichi_sph import bench


def test_measure_small_dam_break():
    r = bench.measure(2000, None, "f64", steps=20, warmup=2, case=CASES / "dam_break.toml")  # a list build within
    assert 1900 < r["n_fluid"] < 2100 and r["n"] == r["n_fluid"] + r["n_wall"]
    assert r["particle_steps_per_s"] == pytest.approx(r["n"] * r["steps"] / r["seconds"])
    shares = r["pass_share"]
    assert {"neighbours", "density", "pressure_and_walls", "forces", "integration", "output"} <= set(shares)
    assert "turbulence" not in shares  # the dam break has no turbulence pass
    assert 0.5 < sum(shares.values()) <= 1.0 + 1e-9
    assert r["list_builds"] >= 1  # the column moves at the surge speed: the list is rebuilt
    # f64 state: position, velocity, acceleration (2 x 8 B each), density, rate, pressure (8 B each) alone are 72 B
    assert 72 < r["bytes_per_particle"] < 600
    assert 10 < r["neighbours_mean"] < 30
    assert r["integrator"] == "symplectic" and r["wait"] == "active"


def test_measure_times_at_least_min_seconds_in_whole_steps():
    r = bench.measure(2000, None, "f64", steps=5, warmup=2, case=CASES / "dam_break.toml", wait="passive",
                      min_seconds=0.4)
    assert r["steps"] > 5 and r["seconds"] >= 0.4
    assert r["particle_steps_per_s"] == pytest.approx(r["n"] * r["steps"] / r["seconds"])


def test_a_worker_process_measures_verlet_on_one_thread_with_one_pair_pass(monkeypatch):
    monkeypatch.chdir(ROOT)  # the worker reads cases/dam_break.toml from the repository root, as the bench does
    r = bench._run_worker(2000, 1, "f64", 8, "verlet", "passive")
    assert r["integrator"] == "verlet" and r["threads"] == 1 and r["steps"] >= 8
    assert "density" not in r["pass_share"] and r["pass_share"]["forces"] > 0.2  # density and forces in one pass


def test_field_bytes_counts_every_field():
    import taichi as ti

    class Holder:
        pass
    h = Holder()
    h.a = ti.Vector.field(2, ti.f32, 10)     # 80 B
    h.b = ti.field(ti.i8, 5)                 # 5 B
    h.c = ti.Matrix.field(2, 3, ti.f64, 4)   # 192 B
    h.d = ti.field(ti.i32, (3, 4))           # 48 B
    h.e = ti.field(ti.f64, ())               # 8 B
    assert bench.field_bytes(h) == 80 + 5 + 192 + 48 + 8


def _result(n, threads, precision, rate, shares, nbytes):
    return {"n_fluid": n, "n": n, "threads": threads, "precision": precision, "integrator": "symplectic",
            "particle_steps_per_s": rate,
            "pass_share": shares, "bytes_per_particle": nbytes, "step_ms": 1.0, "interactions_per_s": 1.0,
            "neighbours_mean": 18.0, "list_builds": 1, "steps": 10}


def test_targets_and_baseline_ratio():
    targets = bench.load_targets(ROOT / "benchmarks" / "targets.toml")
    good = {"forces": 0.5, "density": 0.3, "neighbours": 0.1}
    results = [_result(40_000, 2, "f32", 4.0e6, good, 250), _result(640_000, 2, "f32", 3.2e6, good, 260)]
    checks = {name.split(" (")[0]: met for name, met, _ in bench.target_checks(results, targets)}
    assert all(checks.values()) and len(checks) == 3
    slow = [_result(40_000, 2, "f32", 4.0e6, good, 250), _result(640_000, 2, "f32", 2.9e6, {"density": 0.45}, 310)]
    assert not any(met for _, met, _ in bench.target_checks(slow, targets))
    assert bench.target_checks(slow, None) == []  # no targets file: measurements only
    lines = bench._table(results, [_result(40_000, 2, "f32", 2.0e6, good, 250)])
    assert lines[2].endswith(" 2.00 |") and lines[3].endswith(" - |")


def test_bench_command_errors(tmp_path, capsys):
    from taichi_sph.cli import main

    assert main(["bench", "--sizes", "7x"]) == 2
    assert "--sizes" in capsys.readouterr().err
    assert main(["bench", "--threads", "0"]) == 2
    assert main(["bench", "--min-seconds", "-1"]) == 2
    assert "--min-seconds" in capsys.readouterr().err
    bad = tmp_path / "baseline.json"
    bad.write_text(json.dumps({"nothing": []}))
    assert main(["bench", "--baseline", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "baseline" in err and "Traceback" not in err


def test_field_bytes_counts_fields_held_in_a_dict():
    import taichi as ti

    class Holder:
        pass
    h = Holder()
    h.a = ti.field(ti.f64, 10)
    h.kept = {"b": ti.field(ti.f32, 10), "same": h.a}  # a field named twice counts once
    assert bench.field_bytes(h) == 80 + 40


def test_bench_outside_the_repository_says_where_to_run(tmp_path, monkeypatch, capsys):
    from taichi_sph.cli import main

    monkeypatch.chdir(tmp_path)
    assert main(["bench"]) == 2
    err = capsys.readouterr().err
    assert "repository" in err and "Traceback" not in err


def test_a_configuration_is_reported_by_its_median_run():
    good = {"forces": 0.5}
    runs = [_result(40_000, 2, "f32", rate, good, 250) for rate in (5.0e6, 3.0e6, 4.0e6)]
    r = bench.median_run(runs)
    assert r["particle_steps_per_s"] == 4.0e6 and r["repeats"] == 3 and r["throughput_range"] == [3.0e6, 5.0e6]
    assert bench.median_run(runs[:2])["particle_steps_per_s"] == 3.0e6  # of two, the slower
    assert "3.00-5.00 (3 runs)" in bench._table([r], None)[2]


def test_bench_refuses_no_repeats(capsys):
    from taichi_sph.cli import main

    assert main(["bench", "--repeats", "0"]) == 2
    assert "--repeats" in capsys.readouterr().err


def test_busy_loops_are_idle_priority_before_the_block_and_gone_after():
    import os

    from taichi_sph.runtime import keep_cores_awake

    with keep_cores_awake(2) as pids:
        assert len(pids) == 2
        assert all(os.sched_getscheduler(pid) == os.SCHED_IDLE for pid in pids)  # already, on entry
    assert not any(os.path.exists(f"/proc/{pid}") for pid in pids)
    with keep_cores_awake(2, active=False) as none, keep_cores_awake(1) as one:
        assert none == [] and one == []


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="needs two cores")
def test_each_worker_thread_and_its_busy_loop_are_bound_to_a_core_of_their_own_while_the_block_runs():
    from taichi_sph.runtime import ensure_taichi, keep_cores_awake, worker_threads

    ensure_taichi("cpu", None, "f64")  # the session's runtime (tests/conftest.py): every core; a no-op here
    cores = os.cpu_count()
    workers = worker_threads(cores)
    assert len(set(workers)) == cores and threading.get_native_id() not in workers
    assert all(os.path.exists(f"/proc/self/task/{t}") for t in workers)
    allowed = [os.sched_getaffinity(t) for t in workers]
    with keep_cores_awake(None) as pids:
        bound = [os.sched_getaffinity(t) for t in workers]
        assert all(len(b) == 1 for b in bound) and len(set.union(*bound)) == cores
        assert [os.sched_getaffinity(p) for p in pids] == bound
    assert [os.sched_getaffinity(t) for t in workers] == allowed  # free again after the block



def test_the_targets_file_says_where_each_figure_comes_from():
    text = (ROOT / "benchmarks" / "targets.toml").read_text()
    targets = bench.load_targets(ROOT / "benchmarks" / "targets.toml")
    figures = [k for section in targets.values() for k, v in section.items() if not isinstance(v, str)]
    assert len(figures) == 8
    for name in figures:  # each figure has a comment above it
        above = text[:text.index(f"\n{name} =")].rstrip().splitlines()[-1]
        assert above.startswith("#") or above.split(" =")[0] in figures, name
    assert bench.load_targets(ROOT / "no_such_file.toml") is None


def _headline_result(spacing):
    return {"threads": 1, "integrator": "symplectic", "wait": "passive", "spacing": spacing, "wall_seconds": 50.0,
            "setup_seconds": 1.0, "loop_seconds": 49.0, "steps": 100, "particles": 1000, "particle_steps_per_s": 2e3,
            "pass_seconds": {"forces": 20.0}, "front_relative_error": None}


def test_the_headline_reports_the_case_spacing_and_the_targets_only_where_present(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(bench, "headline", lambda threads, **kw: _headline_result(0.04))
    monkeypatch.chdir(ROOT)
    assert bench._headline_report(1, None, "passive") == 0
    out = capsys.readouterr().out
    assert "dx = 0.04 m" in out and "0.01 m" not in out
    assert "target 66 s: met" in out and "2.66x the speed of an established C++/OpenMP SPH code" in out
    monkeypatch.chdir(tmp_path)  # outside the repository: no targets file
    assert bench._headline_report(1, None, "passive") == 0
    out = capsys.readouterr().out
    assert "dx = 0.04 m" in out and "target" not in out and "133" not in out and "speed of" not in out


def test_the_3d_dam_break_is_the_column_extruded_with_the_requested_count():
    from taichi_sph.config import load
    from taichi_sph.parameters import derive
    from taichi_sph.scenes import build_scene

    assert bench.dam_break_overrides(40_000) == {"particles.spacing": pytest.approx(0.00707107)}  # 2D as before
    for n in (50_000, 200_000, 1_000_000):
        config = load(CASES / "dam_break.toml", bench.dam_break_overrides(n, 3))
        assert config.dim == 3 and config.domain.upper == (4.0, 0.5, 3.0) and config.fluid_blocks[0].upper == (1.0, 0.5, 2.0)
        assert (config.walls.y_min, config.walls.y_max, config.walls.z_max) == ("free_slip", "free_slip", "no_slip")
        assert config.particles.spacing == pytest.approx(n ** (-1.0 / 3.0))  # the column is 1 m^3
        if n < 1_000_000:  # (1M takes a few seconds of numpy)
            assert 0.95 * n < build_scene(config, derive(config)).n_fluid < 1.02 * n


def test_measure_small_3d_dam_break():
    r = bench.measure(3000, None, "f64", steps=5, warmup=2, case=CASES / "dam_break.toml", dimension=3)
    dp = 3000 ** (-1.0 / 3.0)
    assert r["dimension"] == 3 and r["spacing"] == pytest.approx(dp) and 2700 < r["n_fluid"] < 3100
    assert r["n_wall"] > 2 * 3 * int(4.0 / dp) * int(3.0 / dp)  # the free-slip side walls, 4 m x 3 m, 3 layers each
    assert 50 < r["neighbours_mean"] < 90  # a 3D support (2D: 18)
    assert r["interactions_per_s"] == pytest.approx(r["n_fluid"] * r["neighbours_mean"] * r["steps"] / r["seconds"])
    assert r["particle_steps_per_s"] == pytest.approx(r["n"] * r["steps"] / r["seconds"])
    # f64 state: position, velocity, acceleration (3 x 8 B each), density, rate, pressure (8 B each) alone are 96 B
    assert 96 < r["bytes_per_particle"] < 2000


def _result_3d(n, threads, precision, interactions, nbytes, dimension=3):
    return _result(n, threads, precision, 1.0e6, {"forces": 0.5}, nbytes) | {
        "dimension": dimension, "interactions_per_s": interactions, "spacing": 0.01}


def test_3d_targets_compare_the_nearest_3d_size_with_the_2d_reference():
    targets = bench.load_targets(ROOT / "benchmarks" / "targets.toml")
    plane = [_result_3d(200_000, 2, "f32", 150e6, 290, dimension=2), _result_3d(200_000, 2, "f64", 120e6, 370, dimension=2)]
    solid = [_result_3d(50_000, 2, "f32", 10e6, 350, dimension=3), _result_3d(197_000, 2, "f32", 101e6, 390, dimension=3),
             _result_3d(1_000_000, 2, "f32", 10e6, 399, dimension=3), _result_3d(197_000, 2, "f64", 79e6, 700, dimension=3)]
    checks = {name: (met, measured) for name, met, measured in bench.target_checks_3d(solid, plane, targets)}
    assert len(checks) == 3
    assert checks["memory under 400 bytes per particle in f32 in 3D"] == (True, "largest 399 bytes")  # f64 not counted
    met, measured = checks["3D interactions/s at least 0.67 of 2D (2 threads, f32, symplectic)"]
    assert met and measured.startswith("0.67: 101.0 M/s at 197,000")  # 200k, not 50k or 1M
    met, measured = checks["3D interactions/s at least 0.67 of 2D (2 threads, f64, symplectic)"]
    assert not met and measured.startswith("0.66")
    assert not bench.target_checks_3d([_result_3d(197_000, 2, "f32", 1e6, 400)], plane, targets)[0][1]  # not under 400
    assert bench.target_checks_3d(solid, plane, None) == []  # no targets file: measurements only


def test_the_3d_bench_runs_the_2d_reference_in_the_same_rounds_and_prints_its_verdicts(monkeypatch, capsys):
    calls = []

    def worker(n, threads, precision, steps, integrator, wait, min_seconds=0.0, overrides=None, dimension=2):
        calls.append((n, dimension))
        return _result_3d(n, threads, precision, (150e6 if dimension == 2 else 60e6), 650, dimension)
    monkeypatch.setattr(bench, "_run_worker", worker)
    monkeypatch.chdir(ROOT)
    assert bench.main(["--dimension", "3", "--sizes", "50k,1M", "--threads", "2", "--precision", "f32", "--repeats", "2"]) == 0
    assert calls == [(200_000, 2), (50_000, 3), (1_000_000, 3)] * 2  # each round: the 2D reference, then 3D
    out = capsys.readouterr().out
    assert "3D dam break: the case's column extruded 0.5 m along y" in out and "the 2D dam break, in the same rounds" in out
    assert "NOT met  memory under 400 bytes per particle in f32 in 3D: largest 650 bytes" in out
    assert "NOT met  3D interactions/s at least 0.67 of 2D (2 threads, f32, symplectic): 0.40" in out
    assert "throughput flat" not in out  # the 2D targets are not the 3D bench's
    calls.clear()
    assert bench.main(["--sizes", "10k", "--threads", "2", "--precision", "f32", "--repeats", "1"]) == 0
    assert calls == [(10_000, 2)]  # 2D as before: no reference run
    out = capsys.readouterr().out
    assert "3D" not in out and "memory under 300 bytes per particle in f32: largest 650 bytes" in out


def test_bench_3d_command_errors(capsys):
    from taichi_sph.cli import main

    assert main(["bench", "--dimension", "4"]) == 2
    assert main(["bench", "--dimension", "3", "--sizes", "7x"]) == 2
    assert "50k, 200k, 1M" in capsys.readouterr().err
    assert main(["bench", "--dimension", "3", "--reference-2d", "many"]) == 2
    assert "--reference-2d" in capsys.readouterr().err
    assert main(["bench", "--headline", "--dimension", "3"]) == 2
    err = capsys.readouterr().err
    assert "--dimension 3" in err and "Traceback" not in err
