"""Studies: sweep expansion, the Pareto front, the convergence order of a tiny Poiseuille study run in local
worker processes and on a local Dask cluster, and bad study files (one line, exit 2, nothing written)."""
import csv
import math
import sys

import pytest
from helpers import CASES, ROOT

from taichi_sph.cli import main
from taichi_sph.config import ConfigError, load
from taichi_sph.study import convergence_orders, load_study, pareto_front, write_results

POISEUILLE = (CASES / "poiseuille.toml").as_posix()

# 10 and 20 particles across the 1 mm gap over a 1 mm periodic reach, to t = 0.2 s (about 5 s of work a run)
TINY = f"""
[study]
case = "{POISEUILLE}"
measure = "poiseuille"
output = "OUT"

[fixed]
"time.end" = 0.2
"output.interval" = 0.05
"domain.upper" = [0.001, 0.001]
"fluid_blocks[0].upper" = [0.001, 0.001]

[sweep]
particles.spacing = [1.0e-4, 5.0e-5]
"""


def write_study(tmp_path, text, name="study.toml"):
    path = tmp_path / name
    path.write_text(text.replace('"OUT"', f'"{(tmp_path / "out").as_posix()}"'))
    return path


def read_rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


# ------------------------------------------------------------------------------------ no runs needed
def test_pareto_front_on_a_synthetic_table():
    cost = [1.0, 2.0, 2.0, 3.0, 4.0, 0.5, 5.0, math.nan]
    error = [0.10, 0.05, 0.08, 0.05, 0.01, 0.30, 0.01, 0.001]
    # 2 is beaten by 1 (same cost, lower error), 3 by 1 (cheaper, same error), 6 by 4 (cheaper, same error);
    # a failed run (NaN) is never on the front and dominates nothing
    assert pareto_front(cost, error) == [True, True, False, False, True, True, False, False]
    assert pareto_front([1.0, 1.0], [0.1, 0.1]) == [True, True]  # equal runs do not dominate each other


def test_sweep_times_variants_and_fixed_overrides(tmp_path):
    study = load_study(write_study(tmp_path, TINY + """
[[variants]]
label = "cubic"
[[variants]]
label = "wendland, f32"
particles.kernel = "wendland_c2"
"numerics.precision" = "f32"
"""))
    assert len(study.runs) == 4
    assert [r.label for r in study.runs] == ["cubic, dp=0.0001", "cubic, dp=5e-05", "wendland, f32, dp=0.0001", "wendland, f32, dp=5e-05"]
    last = study.runs[-1].overrides
    assert last["particles.kernel"] == "wendland_c2" and last["numerics.precision"] == "f32" and last["particles.spacing"] == 5e-5
    assert last["time.end"] == 0.2 and last["output.formats"] == ["hdf5"]
    assert study.varied == ("particles.spacing", "particles.kernel", "numerics.precision")
    assert len({r.overrides["output.directory"] for r in study.runs}) == 4


def test_fluid_block_override():
    config = load(CASES / "poiseuille.toml", {"fluid_blocks[0].upper": [0.0004, 0.001], "domain.upper": [0.0004, 0.001]})
    assert config.fluid_blocks[0].upper == (0.0004, 0.001)
    with pytest.raises(ConfigError, match=r"fluid_blocks\[1\]: no such table"):
        load(CASES / "poiseuille.toml", {"fluid_blocks[1].upper": [0.0004, 0.001]})


def test_convergence_order_is_the_least_squares_slope(tmp_path):
    study = load_study(write_study(tmp_path, TINY.replace("[1.0e-4, 5.0e-5]", "[1.0e-4, 5.0e-5, 2.5e-5]")))
    rows = [{"error": 0.01 * (dp / 1e-4) ** 1.5, "wall_s": 1.0, "metrics": {}, "threads": 1, "status": "ok"}
            for dp in (1e-4, 5e-5, 2.5e-5)]
    (order,) = convergence_orders(study, rows)
    assert order["order"] == pytest.approx(1.5) and order["resolutions"] == 3


def test_results_without_matplotlib(tmp_path, monkeypatch):
    study = load_study(write_study(tmp_path, TINY))
    rows = [{"index": r.index, "label": r.label, "error": e, "wall_s": w, "metrics": {"l2_error_max": e},
             "threads": 1, "status": "ok"} for r, e, w in zip(study.runs, (0.01, 0.002), (0.1, 0.8))]
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    written = write_results(study, rows, "test machine")
    assert "figure" not in written and not (study.output / "error_vs_wall_time.png").exists()
    table = read_rows(written["csv"])
    assert [t["pareto"] for t in table] == ["yes", "yes"] and float(table[1]["error"]) == pytest.approx(0.002)
    assert "- all runs: 2.32" in written["markdown"].read_text()  # log(5) / log(2)


def test_plot_takes_the_case_spacing_where_a_variant_sets_none(tmp_path):
    """Variants of which only some set particles.spacing: the figure labels the others with the case file's
    spacing (the figure once failed with a KeyError after all the runs had finished)."""
    pytest.importorskip("matplotlib")
    text = TINY.split("[sweep]")[0] + ('[[variants]]\nlabel = "the case spacing"\n\n'
                                       '[[variants]]\nlabel = "finer"\n"particles.spacing" = 5.0e-5\n')
    study = load_study(write_study(tmp_path, text))
    rows = [{"index": r.index, "label": r.label, "error": e, "wall_s": w, "metrics": {"l2_error_max": e},
             "threads": 1, "status": "ok"} for r, e, w in zip(study.runs, (0.01, 0.002), (0.1, 0.8))]
    written = write_results(study, rows, "test machine")
    assert written["figure"].stat().st_size > 0


def test_shipped_studies_load():
    poiseuille = load_study(CASES / "studies" / "poiseuille_convergence.toml")
    across = sorted({round(1e-3 / r.overrides["particles.spacing"]) for r in poiseuille.runs})
    assert len(across) >= 5 and across[0] <= 10 and across[-1] >= 40
    assert poiseuille.measure.analytic
    nichols = load_study(CASES / "studies" / "nichols_resolution.toml")
    spacings = {r.overrides["particles.spacing"] for r in nichols.runs}
    assert {0.004, 0.003, 0.002, 0.0015} <= spacings and nichols.settings.measure == "channel"
    noise = load_study(CASES / "studies" / "nichols_pressure_noise.toml")
    deltas = {r.overrides.get("density_diffusion.delta", 0.1) for r in noise.runs}
    sound = {r.overrides.get("fluid.sound_speed", "auto") for r in noise.runs}
    assert {0.02, 0.1, 0.2, 0.3, 0.5, 1.0} <= deltas and {4.5, 12.0, "auto"} <= sound and noise.settings.measure == "channel"
    operators = load_study(CASES / "studies" / "nichols_pressure_operators.toml")
    forms = {(r.overrides.get("numerics.pressure_gradient", "symmetric"), r.overrides.get("numerics.viscous_operator", "lo_shao"))
             for r in operators.runs}
    assert forms == {("symmetric", "lo_shao"), ("renormalised", "lo_shao"), ("symmetric", "corrected"), ("renormalised", "corrected")}
    for path in sorted((CASES / "studies").glob("*.toml")):  # every shipped study validates against the case keys
        assert load_study(path).runs, path.name


BAD = {
    "malformed TOML": ("[study\n", "study.toml: ", "not valid TOML"),
    "unknown table": (TINY + "\n[sweeps]\n", "study.toml: sweeps: ", "unknown table"),
    "unknown study key": (TINY.replace('measure = "poiseuille"', 'measure = "poiseuille"\nrepeat = 2'), "study.repeat", "unknown key"),
    "missing case": (TINY.replace(POISEUILLE, "no_such_case.toml"), "study.case", "no such case file"),
    "bad measure": (TINY.replace('measure = "poiseuille"', 'measure = "analytic"'), "study.measure", "must be one of"),
    "error of another measure": (TINY.replace('measure = "poiseuille"', 'measure = "poiseuille"\nerror = "kappa_error"'),
                                 "study.error", "must be one of"),
    "unknown case key": (TINY.replace("particles.spacing", "particles.spaceing"), "sweep.particles.spaceing", "unknown key"),
    "bad case value": (TINY + '\n[[variants]]\nparticles.kernel = "gaussian"\n', "variants[0].particles.kernel", "must be one of"),
    "sweep not a list": (TINY.replace("[1.0e-4, 5.0e-5]", "1.0e-4"), "sweep.particles.spacing", "non-empty list"),
    "key without section": (TINY.replace('"time.end" = 0.2', '"end" = 0.2'), "fixed.end", "not a case key"),
    "unknown case section": (TINY.replace("particles.spacing", "particle.spacing"), "sweep.particle.spacing", "unknown section"),
    "output folder set per run": (TINY.replace('"time.end" = 0.2', '"output.directory" = "x"'), "fixed.output.directory", "study.output"),
    "swept twice": (TINY + "\n[[variants]]\nparticles.spacing = 2e-5\n", "variants[0].particles.spacing", "also swept"),
    "inconsistent run": (TINY.replace("[1.0e-4, 5.0e-5]", "[1.0e-4, 3.0e-5]"), "fixed.domain.upper", "whole multiple of particles.spacing (3e-05 m) (run 2: dp=3e-05)"),
    "channel without statistics": (TINY.replace('measure = "poiseuille"', 'measure = "channel"'), "study.measure", "statistics.enabled"),
    "dam break without data": (TINY.replace('measure = "poiseuille"', 'measure = "dam_break"'), "study.reference_data", "required"),
}


@pytest.mark.parametrize("name", list(BAD))
def test_bad_study_file(tmp_path, capsys, name):
    text, where, what = BAD[name]
    path = write_study(tmp_path, text)
    assert main(["study", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(path) in err and where in err and what in err, err
    assert "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_missing_study_file_and_bad_options(tmp_path, capsys):
    assert main(["study", str(tmp_path / "none.toml")]) == 2
    assert "no such study file" in capsys.readouterr().err
    assert main(["study", str(write_study(tmp_path, TINY)), "--workers", "0"]) == 2
    assert "--workers must be >= 1" in capsys.readouterr().err


def test_scheduler_without_distributed(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)
    assert main(["study", str(write_study(tmp_path, TINY)), "--scheduler", "tcp://127.0.0.1:1"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "pip install 'taichi_sph[dask]'" in err
    assert not (tmp_path / "out").exists()


def test_dry_run_lists_the_runs_and_writes_nothing(tmp_path, capsys):
    assert main(["study", str(write_study(tmp_path, TINY)), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "2 runs" in out and "run 2: dp=5e-05" in out
    assert not (tmp_path / "out").exists()


# --------------------------------------------------------------------------------------- real runs
@pytest.fixture(scope="module")
def local_study(tmp_path_factory):
    """The tiny study, run in two 'spawn' worker processes of one thread each."""
    tmp = tmp_path_factory.mktemp("local")
    path = write_study(tmp, TINY)
    assert main(["study", str(path), "--workers", "2", "--threads", "1"]) == 0
    return load_study(path), read_rows(tmp / "out" / "results.csv")


def test_tiny_poiseuille_study_converges(local_study, capsys):
    study, rows = local_study
    assert [r["status"] for r in rows] == ["ok", "ok"]
    coarse, fine = rows
    assert int(fine["fluid_particles"]) == 4 * int(coarse["fluid_particles"]) == 400
    assert int(fine["steps"]) > 2 * int(coarse["steps"])  # viscous dt ~ h^2
    assert float(coarse["error"]) < 0.03 and float(fine["error"]) < float(coarse["error"])
    assert float(fine["wall_s"]) > 0 and 50 < float(fine["peak_rss_mib"]) < 4000
    assert 0 < float(fine["cpu_s"]) < 2 * float(fine["wall_s"]) + 0.1  # one thread: CPU time cannot outrun the clock
    order = math.log(float(coarse["error"]) / float(fine["error"])) / math.log(2.0)
    assert order > 1.0
    assert f"- all runs: {order:.2f}" in (study.output / "results.md").read_text()
    figure = study.output / "error_vs_wall_time.png"
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and figure.stat().st_size < 200_000


def test_dask_cluster_gives_the_local_results(local_study, tmp_path, capsys):
    distributed = pytest.importorskip("distributed")
    _, local_rows = local_study
    path = write_study(tmp_path, TINY)
    with distributed.LocalCluster(processes=True, n_workers=1, threads_per_worker=1, dashboard_address=None) as cluster:
        assert main(["study", str(path), "--scheduler", cluster.scheduler_address]) == 0
    out = capsys.readouterr().out
    assert "[2/2] run" in out and "Dask scheduler" in out
    dask_rows = read_rows(tmp_path / "out" / "results.csv")
    for a, b in zip(local_rows, dask_rows):
        assert (a["steps"], a["particles"], a["status"]) == (b["steps"], b["particles"], b["status"])
        assert float(a["error"]) == pytest.approx(float(b["error"]), rel=1e-9)


def test_an_unstable_run_is_reported_and_the_study_exits_1(tmp_path, capsys):
    path = write_study(tmp_path, TINY.replace('"time.end" = 0.2', '"time.end" = 0.2\n"time.dt_floor" = 1.0')
                       .replace("[1.0e-4, 5.0e-5]", "[1.0e-4]"))
    assert main(["study", str(path), "--workers", "1", "--threads", "1"]) == 1
    captured = capsys.readouterr()
    assert "unstable" in captured.out and "1 of 1 runs failed" in captured.err
    (row,) = read_rows(tmp_path / "out" / "results.csv")
    assert row["status"].startswith("unstable: time step") and row["error"] == "nan" and row["pareto"] == ""


def test_readme_install_pulls_in_the_study_extras():
    text = (ROOT / "pyproject.toml").read_text()
    assert 'dask = ["distributed>=2023.1"]' in text
    assert "distributed" in text.split("test = [", 1)[1].split("]", 1)[0]


def test_a_worker_that_fails_gives_a_failed_row(tmp_path):
    from taichi_sph.study import _execute_in_subprocess, jobs

    (job,) = jobs(load_study(write_study(tmp_path, TINY.replace("[1.0e-4, 5.0e-5]", "[1.0e-4]"))), threads=1)
    job["case_text"] = "[particles]\nspacing = 'wide'\n"  # a case that no longer parses on the worker
    row = _execute_in_subprocess(job)
    assert row["status"].startswith("failed: worker exited with status 1: taichi_sph.config.ConfigError")
    assert math.isnan(row["error"]) and row["index"] == 1
