"""The throughput benchmark measures what it says: pass shares, memory, targets, baseline ratios."""
import json
import os
import threading

import pytest

from helpers import CASES
from taichi_sph import bench


def test_measure_small_dam_break():
    r = bench.measure(2000, None, "f64", steps=8, warmup=2, case=CASES / "dam_break.toml")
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
    r = bench.measure(2000, 1, "f64", steps=5, warmup=2, case=CASES / "dam_break.toml", wait="passive", min_seconds=0.4)
    assert r["steps"] > 5 and r["seconds"] >= 0.4
    assert r["particle_steps_per_s"] == pytest.approx(r["n"] * r["steps"] / r["seconds"])


def test_measure_verlet_has_one_pair_pass():
    r = bench.measure(2000, 1, "f64", steps=8, warmup=2, case=CASES / "dam_break.toml", integrator="verlet", wait="passive")
    assert r["integrator"] == "verlet"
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
    good = {"forces": 0.5, "density": 0.3, "neighbours": 0.1}
    results = [_result(40_000, 2, "f32", 4.0e6, good, 250), _result(640_000, 2, "f32", 3.2e6, good, 260)]
    checks = {name.split(" (")[0]: met for name, met, _ in bench.target_checks(results)}
    assert all(checks.values()) and len(checks) == 3
    slow = [_result(40_000, 2, "f32", 4.0e6, good, 250), _result(640_000, 2, "f32", 2.9e6, {"density": 0.45}, 310)]
    assert not any(met for _, met, _ in bench.target_checks(slow))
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

    ensure_taichi("cpu", None, "f64")  # every core (the tests' runtime, which a benchmark test above changed)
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

