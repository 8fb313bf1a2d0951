"""Convergence and cost studies: one case run over a sweep of resolutions and numerical options, each run
measured against the case's reference, with its wall time, steps, particle count and peak memory.

A study file (TOML) has four tables; the keys of the last three are case keys ("section.key", as on the
command line; "fluid_blocks[0].upper" for a fluid block):

    [study]        case (relative to the study file), measure, and the keys declared in StudySection
    [fixed]        overrides applied to every run, e.g. "time.end" = 0.5
    [sweep]        a list of values per key; the runs are the cartesian product of the lists
    [[variants]]   explicit option sets (each a table of overrides, with an optional label); every variant
                   is run at every point of the sweep

so N runs = (number of variants, or 1) x (product of the sweep's list lengths). Each run is a fresh worker
process (``ti.init`` runs once per process, and its peak memory is its own): local processes from a
'spawn' pool, or tasks on a Dask distributed cluster that each start one. Nothing here prints: the caller
passes callbacks (the command line is ``python -m taichi_sph study``, in cli.py).
"""
from __future__ import annotations

import dataclasses
import itertools
import json
import math
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .config import ConfigError, _build_section, key, parse, read_input

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib


# ------------------------------------------------------------------------------------------ measures
def _poiseuille(h5: Path, config, study, reference_text: str) -> dict:
    from .analysis.validation import poiseuille

    width = config.domain.upper[-1] - config.domain.lower[-1]
    m = poiseuille(h5, config.gravity_vector()[0], config.fluid.viscosity, width)
    return {"l2_error_max": m["l2_error_max"], "l2_error_final": m["l2_error_steady"],
            "centre_error": abs(m["centre_error"])}


def _film(h5: Path, config, study, reference_text: str) -> dict:
    from .analysis.validation import film

    settle = study.settle_time if study.settle_time is not None else 2.0 / 3.0 * config.time.end
    m = film(h5, config.fluid.viscosity, settle)
    return {"l2_error_max": m["l2_error_max"], "surface_error": abs(m["surface_error"]), "frames_compared": m["frames"]}


def _hydrostatic(h5: Path, config, study, reference_text: str) -> dict:
    from .analysis.validation import hydrostatic

    settle = study.settle_time if study.settle_time is not None else 5.0 / 6.0 * config.time.end
    drift = study.drift_start if study.drift_start is not None else 2.0 / 3.0 * config.time.end
    m = hydrostatic(h5, settle, drift)
    return {"pressure_error_max": m["pressure_error_max"], "drift_in_dp_per_s": m["drift_in_dp_per_s"],
            "gradient_ratio": m["gradient_ratio"]}


def _dam_break(h5: Path, config, study, reference_text: str) -> dict:
    from .analysis.validation import dam_break_front

    reference = h5.parent / "reference.csv"  # the job carries the data, so a remote worker needs no file
    reference.write_text(reference_text)
    block = config.fluid_blocks[0]
    m = dam_break_front(h5, reference, column_width=block.upper[0] - block.lower[0])
    if len(m["relative"]) == 0:
        raise ValueError("the run ended before the first point of the reference data")
    return {"front_error_max": float(max(abs(r) for r in m["relative"])),
            "front_error_mean": float(sum(abs(r) for r in m["relative"]) / len(m["relative"])),
            "front_points": len(m["relative"])}


def _channel(h5: Path, config, study, reference_text: str) -> dict:
    from .analysis.channel import checks, closure_model, closure_start, load_statistics, spin_up_time

    c = checks(load_statistics(h5), closure_model(h5), closure_start(h5))
    return {"equilibrium_max_deviation": c["equilibrium_max_deviation"],
            "equilibrium_rms_deviation": c["equilibrium_rms_deviation"],
            "closure_window_deviation": c["closure_window_deviation"],
            "transient_max_deviation": c["transient_max_deviation"],
            "kappa_vs_closure_error": abs(c["kappa_fit_vs_closure"] - 1.0),
            "force_balance_error": abs(c["force_balance"] - 1.0),
            "total_stress_max_deviation": c["total_stress_max_deviation"],
            "log_law_rms_deviation": c["log_law_rms_deviation"],
            "force_balance": c["force_balance"], "kappa_fit": c["kappa_fit"], "kappa_closure": c["kappa_closure"],
            "kappa_fit_equilibrium": c["kappa_fit_equilibrium"], "kappa_fit_free_d": c["kappa_fit_free_d"],
            "displacement_fit_m": c["displacement_fit_m"], "bulk_velocity_m_s": c["bulk_velocity_m_s"],
            "bulk_velocity_equilibrium_m_s": c["bulk_velocity_equilibrium_m_s"], "depth_m": c["depth_m"],
            "pressure_stress_zone_top": c["pressure_stress_zone_top"], "pair_stress_zone_top": c["pair_stress_zone_top"],
            "pressure_stress_max_above": c["pressure_stress_max_above"],
            "spin_up_s": spin_up_time(h5), "averaging_start_s": c["averaging_start_s"], "samples": c["samples"]}


@dataclass(frozen=True)
class Measure:
    function: Callable
    errors: tuple  # the measured quantities that may serve as a run's error; the first is the default
    analytic: bool  # against an exact solution: a convergence order with resolution is meaningful
    doc: str


MEASURES = {
    "poiseuille": Measure(_poiseuille, ("l2_error_max", "l2_error_final", "centre_error"), True,
                          "L2 of u(z, t) against the series solution (Morris et al. 1997) / u_max, largest over the frames"),
    "film": Measure(_film, ("l2_error_max", "surface_error"), True,
                    "L2 of u(z) against the Nusselt film g sin(theta)/(2 nu) z (2H - z) / u_max, largest after settle_time"),
    "hydrostatic": Measure(_hydrostatic, ("pressure_error_max", "drift_in_dp_per_s"), True,
                           "largest depth-binned |p - the weight of the water above| / (rho0 g H) after settle_time"),
    "dam_break": Measure(_dam_break, ("front_error_max", "front_error_mean"), False,
                         "largest |front / Martin & Moyce (1952) - 1| up to the end of the run"),
    "channel": Measure(_channel, ("equilibrium_max_deviation", "equilibrium_rms_deviation", "transient_max_deviation",
                                  "kappa_vs_closure_error", "force_balance_error", "total_stress_max_deviation",
                                  "log_law_rms_deviation"),
                       True, "largest |u(z) - the closure's own 1D equilibrium| above the roughness zone / u* "
                             "(taichi_sph.equilibrium: the exact uniform flow of the same drag, mixing length and viscosity)"),
}


# ------------------------------------------------------------------------------------------ study file
@dataclass(frozen=True)
class StudySection:
    case: str = key(kind="str", doc="Base case file, relative to the study file.")
    measure: str = key(kind="str", choices=tuple(MEASURES), doc="Reference each run is measured against.")
    error: str = key("", kind="str", doc="Measured quantity used as the run's error (figure, Pareto front, order); default the measure's first.")
    name: str = key("", kind="str", doc="Name of the study; defaults to the file name without .toml.")
    description: str = key("", kind="str", doc="Free text.")
    output: str = key("", kind="str", doc="Folder for the runs and the results; default runs/studies/<name>.")
    settle_time: float = key(None, kind="float?", unit="s", lo=0.0,
                             doc="film, hydrostatic: compare the frames from this time on; default 2/3 (film) or 5/6 (hydrostatic) of time.end.")
    drift_start: float = key(None, kind="float?", unit="s", lo=0.0,
                             doc="hydrostatic: measure the drift from this time on; default 2/3 of time.end.")
    reference_data: str = key("", kind="str", doc="dam_break: the Martin & Moyce CSV (T, z_over_a), relative to the study file.")


TABLES = ("study", "fixed", "sweep", "variants")


@dataclass(frozen=True)
class Run:
    index: int  # 1-based, in the order of the study file
    label: str
    variant: str  # the run's options other than the swept ones (its variant's label, or its keys)
    variant_keys: tuple  # the keys its variant sets
    overrides: dict  # the case keys this run sets (fixed, variant, sweep point)


@dataclass(frozen=True)
class Study:
    source: str
    settings: StudySection
    case_path: str
    case_text: str
    reference_text: str
    fixed: dict
    varied: tuple  # the keys set by the sweep or the variants, in the order they first appear
    runs: tuple
    output: Path

    @property
    def measure(self) -> Measure:
        return MEASURES[self.settings.measure]

    @property
    def error(self) -> str:
        return self.settings.error or self.measure.errors[0]


def _flatten(table: dict, prefix: str = "") -> dict:
    """{"particles": {"spacing": x}} (a TOML dotted key) and {"particles.spacing": x} both give the second."""
    out = {}
    for k, v in table.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _check_key(path: str, where: str, name: str) -> None:
    if "." not in name:
        raise ConfigError(path, f"{where}.{name}", "not a case key: write section.key, e.g. particles.kernel")


def _short(name: str) -> str:
    return "dp" if name == "particles.spacing" else name.rsplit(".", 1)[-1]


def _describe_value(value: Any) -> str:
    return f"{value:g}" if isinstance(value, float) else json.dumps(value) if isinstance(value, list) else str(value)


def load_study(path: str | Path) -> Study:
    """Read and validate a study file, and every run's case, before anything runs or is written."""
    path = Path(path)
    source = str(path)
    text = read_input(path, "study file")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(path, "", f"not valid TOML: {exc}") from None
    for name in data:
        if name not in TABLES:
            raise ConfigError(path, name, f"unknown table; allowed: {', '.join(TABLES)}")
    if "study" not in data:
        raise ConfigError(path, "study", "a [study] table is required (with case and measure)")
    settings = _build_section(source, "study", StudySection, data["study"], 2)
    measure = MEASURES[settings.measure]
    if settings.error and settings.error not in measure.errors:
        raise ConfigError(path, "study.error", f"must be one of {', '.join(measure.errors)} for measure {settings.measure} (got {settings.error!r})")
    if not settings.name:
        settings = dataclasses.replace(settings, name=path.stem)
    if not settings.name.replace("_", "").replace("-", "").replace(".", "").isalnum() or settings.name.startswith("."):
        raise ConfigError(path, "study.name", f"use letters, digits, ., - and _ only (got {settings.name!r})")

    case_path = Path(os.path.normpath(path.parent / settings.case))
    try:
        case_text = case_path.read_text(encoding="utf-8-sig")  # as config.read_input: a byte order mark is dropped
    except FileNotFoundError:
        raise ConfigError(path, "study.case", f"no such case file: {case_path}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(path, "study.case", f"cannot read {case_path} ({exc.__class__.__name__})") from None
    reference_text = ""
    if settings.measure == "dam_break":
        if not settings.reference_data:
            raise ConfigError(path, "study.reference_data", "is required with measure = \"dam_break\" (the Martin & Moyce CSV)")
        try:
            reference_text = (path.parent / settings.reference_data).read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError):
            raise ConfigError(path, "study.reference_data", f"cannot read {path.parent / settings.reference_data}") from None

    tables = {}
    for name in ("fixed", "sweep"):
        table = data.get(name, {})
        if not isinstance(table, dict):
            raise ConfigError(path, name, f"must be a table, e.g. [{name}]")
        tables[name] = _flatten(table)
        for k in tables[name]:
            _check_key(source, name, k)
    for k, values in tables["sweep"].items():
        if not isinstance(values, list) or not values:
            raise ConfigError(path, f"sweep.{k}", "must be a non-empty list of values, one per run")
        if len(set(map(json.dumps, values))) != len(values):
            raise ConfigError(path, f"sweep.{k}", "lists a value twice")
    variants = data.get("variants", [{}])
    if not isinstance(variants, list) or not all(isinstance(v, dict) for v in variants) or not variants:
        raise ConfigError(path, "variants", "must be an array of tables: [[variants]]")
    variant_overrides, variant_labels = [], []
    for i, v in enumerate(variants):
        v = dict(v)
        label = v.pop("label", "")
        if not isinstance(label, str):
            raise ConfigError(path, f"variants[{i}].label", "must be a string")
        flat = _flatten(v)
        for k in flat:
            _check_key(source, f"variants[{i}]", k)
            if k in tables["sweep"]:
                raise ConfigError(path, f"variants[{i}].{k}", "is also swept in [sweep]; set it in one place")
        variant_overrides.append(flat)
        variant_labels.append(label)

    for name, table in (("fixed", tables["fixed"]), ("sweep", tables["sweep"])) + tuple(
            (f"variants[{i}]", flat) for i, flat in enumerate(variant_overrides)):
        if "output.directory" in table:
            raise ConfigError(path, f"{name}.output.directory", "is set by the study (one folder per run): use study.output")
    varied = list(tables["sweep"])
    for flat in variant_overrides:
        varied += [k for k in flat if k not in varied]
    output = Path(settings.output) if settings.output else Path("runs") / "studies" / settings.name
    sweep_points = list(itertools.product(*tables["sweep"].values())) if tables["sweep"] else [()]
    runs, provenance = [], {}
    for (vi, flat), point in itertools.product(enumerate(variant_overrides), sweep_points):
        index = len(runs) + 1
        overrides = dict(tables["fixed"]) | flat | dict(zip(tables["sweep"], point))
        overrides.setdefault("output.formats", ["hdf5"])
        overrides["output.directory"] = str(output / f"run{index:03d}")
        variant = variant_labels[vi] or ", ".join(f"{_short(k)}={_describe_value(v)}" for k, v in flat.items())
        label = ", ".join(([variant] if variant else []) + [f"{_short(k)}={_describe_value(overrides[k])}" for k in tables["sweep"]])
        run = Run(index, label or "base case", variant, tuple(flat), overrides)
        provenance = {k: "fixed" for k in tables["fixed"]} | {k: f"variants[{vi}]" for k in flat} | {k: "sweep" for k in tables["sweep"]}
        try:
            config = parse(case_text, case_path, overrides)
        except ConfigError as exc:
            # name the study table that set the key (an unknown section is reported by its name alone)
            culprit = next((k for k in provenance if k == exc.key or k.startswith((exc.key + ".", exc.key + "["))), None) if exc.key else None
            if culprit is not None:
                raise ConfigError(path, f"{provenance[culprit]}.{culprit}", f"{exc.message} (run {index}: {run.label})") from None
            raise ConfigError(path, f"run {index} ({run.label})", f"{exc}") from None
        if "hdf5" not in config.output.formats:
            raise ConfigError(path, provenance.get("output.formats", "fixed") + ".output.formats", "must include hdf5 (the measures read run.h5)")
        if settings.measure == "channel" and not config.statistics.enabled:
            raise ConfigError(path, "study.measure", f"channel needs statistics.enabled = true in the case (run {index}: {run.label})")
        runs.append(run)
    return Study(source, settings, str(case_path), case_text, reference_text, tables["fixed"], tuple(varied), tuple(runs), output)


# ------------------------------------------------------------------------------------------ one run
def _peak_memory_mib() -> float:
    import resource

    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / 2 ** 20 if sys.platform == "darwin" else peak / 1024.0  # bytes on macOS, KiB on Linux


def _cpu_seconds() -> float:
    """User + system CPU time of this process, all its threads."""
    import resource

    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


class _StepClock:
    """Marks the end of the first step (which compiles the step's kernels): the loop is timed from there."""

    def __init__(self):
        self.first_step_done = None
        self.first_step_cpu = None

    def after_step(self, time, step, reductions):
        if self.first_step_done is None and step >= 1:
            import time as wallclock
            self.first_step_done = wallclock.perf_counter()
            self.first_step_cpu = _cpu_seconds()
        return False

    def status(self):
        return ""

    def results(self):
        return {}


def execute_run(job: dict) -> dict:
    """Run one case of a study in this process and measure it (the worker's entry point)."""
    import contextlib
    import io
    import time as wallclock

    started = wallclock.perf_counter()
    settings = StudySection(**job["settings"])
    row = {"index": job["index"], "label": job["label"], "status": "ok", "threads": job["threads"]}
    os.environ.setdefault("TI_LOG_LEVEL", "error")  # a fresh process: keep Taichi's compile warnings off the progress
    with contextlib.redirect_stdout(io.StringIO()):  # Taichi's start-up banner
        config = parse(job["case_text"], job["case_path"], job["overrides"])
        from .runtime import ensure_taichi

        ensure_taichi("cpu", job["threads"], config.numerics.precision)
        from .assemble import assemble
        from .simulation import SimulationError

        out = Path(config.output.directory)
        out.mkdir(parents=True, exist_ok=True)
        sim, _ = assemble(config, out)
        clock = _StepClock()
        sim.add_diagnostic(clock)
        loop_start = wallclock.perf_counter()
        try:
            summary = sim.run()
            if summary.interrupted:
                row["status"] = "interrupted"
        except SimulationError as exc:
            row["status"] = f"unstable: {exc}"
            summary = None
    end = wallclock.perf_counter()
    first = clock.first_step_done or end
    cpu = _cpu_seconds() - (clock.first_step_cpu if clock.first_step_cpu is not None else _cpu_seconds())
    row |= {"n_particles": sim.solver.n, "n_fluid": sim.solver.n_fluid,
            "steps": summary.steps if summary else sim.step, "end_time_s": sim.time,
            "setup_s": first - started, "wall_s": end - first, "cpu_s": cpu, "loop_s": end - loop_start,
            "peak_rss_mib": _peak_memory_mib()}
    metrics = {}
    if row["status"] == "ok":
        try:
            metrics = MEASURES[settings.measure].function(out / "run.h5", config, settings, job["reference_text"])
        except Exception as exc:  # a measure that cannot be taken (e.g. no statistics yet) fails this run only
            row["status"] = f"not measured: {exc.__class__.__name__}: {exc}"
    row["metrics"] = metrics
    error_name = settings.error or MEASURES[settings.measure].errors[0]
    row["error"] = float(metrics.get(error_name, math.nan))
    return row


def jobs(study: Study, threads: int) -> list[dict]:
    """Self-contained descriptions of the runs (plain data: they travel to worker processes or a cluster)."""
    settings = dataclasses.asdict(study.settings)
    out = []
    for run in study.runs:
        overrides = dict(run.overrides)
        overrides["output.directory"] = str(Path(overrides["output.directory"]).resolve())
        out.append({"index": run.index, "label": run.label, "overrides": overrides, "case_text": study.case_text,
                    "case_path": study.case_path, "settings": settings, "reference_text": study.reference_text,
                    "threads": threads})
    return out


def _execute_in_subprocess(job: dict) -> dict:
    """Run a job in a fresh Python process (for Dask workers, which are daemons and cannot fork children
    with multiprocessing); the result comes back through a JSON file."""
    import subprocess
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        job_file, result_file = Path(tmp) / "job.json", Path(tmp) / "result.json"
        job_file.write_text(json.dumps(job))
        code = "import sys; from taichi_sph.study import _worker_main; _worker_main(sys.argv[1], sys.argv[2])"
        done = subprocess.run([sys.executable, "-c", code, str(job_file), str(result_file)],
                              check=False, capture_output=True, text=True)
        if done.returncode != 0 or not result_file.exists():
            tail = (done.stderr.strip().splitlines() or ["no output"])[-1]
            return _failed_row(job, f"failed: worker exited with status {done.returncode}: {tail}")
        return json.loads(result_file.read_text())


def _worker_main(job_file: str, result_file: str) -> None:
    row = execute_run(json.loads(Path(job_file).read_text()))
    Path(result_file).write_text(json.dumps(row))


def _failed_row(job: dict, status: str) -> dict:
    return {"index": job["index"], "label": job["label"], "status": status, "threads": job["threads"],
            "metrics": {}, "error": math.nan}


# ------------------------------------------------------------------------------------------ running
def _cost_order(study: Study, all_jobs: list[dict]) -> list[dict]:
    """Finest resolution first, so the longest runs start first and the pool finishes together."""
    return sorted(all_jobs, key=lambda j: (j["overrides"].get("particles.spacing", math.inf), j["index"]))


def run_local(study: Study, workers: int, threads: int, on_result: Callable[[dict], None]) -> list[dict]:
    """Each run in its own process of a 'spawn' pool (max_tasks_per_child=1: a fresh Taichi each time)."""
    import concurrent.futures as cf
    import multiprocessing

    if sys.version_info >= (3, 11):
        pool = cf.ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                                      max_tasks_per_child=1)
        work = execute_run
    else:  # pragma: no cover - Python 3.10 has no max_tasks_per_child: threads that each start a fresh process
        pool, work = cf.ThreadPoolExecutor(max_workers=workers), _execute_in_subprocess
    rows = []
    with pool:
        futures = {pool.submit(work, job): job for job in _cost_order(study, jobs(study, threads))}
        try:
            for future in cf.as_completed(futures):
                try:
                    row = future.result()
                except cf.process.BrokenProcessPool:
                    row = _failed_row(futures[future], "failed: the worker process died (out of memory?)")
                except Exception as exc:  # an error outside the time loop (e.g. the output cannot be written)
                    row = _failed_row(futures[future], f"failed: {exc.__class__.__name__}: {exc}")
                rows.append(row)
                on_result(row)
        except KeyboardInterrupt:
            pool.shutdown(wait=False, cancel_futures=True)
            raise
    return sorted(rows, key=lambda r: r["index"])


def connect(address: str, timeout: float = 20.0):
    """A client of the Dask distributed scheduler at ``address`` (ImportError without dask.distributed,
    OSError when the scheduler cannot be reached)."""
    from distributed import Client

    return Client(address, timeout=f"{timeout:g}s")


def run_dask(study: Study, client, threads: int, on_result: Callable[[dict], None]) -> list[dict]:
    """Submit every run to a Dask distributed cluster; each task starts a fresh process for its run."""
    import uuid

    from distributed import as_completed

    tag = uuid.uuid4().hex[:8]  # task keys must be unique on a shared scheduler
    submitted = {}
    for job in _cost_order(study, jobs(study, threads)):
        key = f"taichi_sph-{study.settings.name}-{tag}-{job['index']:03d}"
        submitted[key] = (client.submit(_execute_in_subprocess, job, pure=False, key=key), job)
    futures = [future for future, _ in submitted.values()]
    rows = []
    try:
        for future in as_completed(futures):
            try:
                row = future.result()
            except Exception as exc:  # the task itself failed (e.g. its worker died)
                row = _failed_row(submitted[future.key][1], f"failed: {exc.__class__.__name__}: {exc}")
            rows.append(row)
            on_result(row)
    except KeyboardInterrupt:
        client.cancel(futures)
        raise
    return sorted(rows, key=lambda r: r["index"])


def machine_description(cores: int) -> str:
    """e.g. '2 cores, Intel(R) Xeon(R) Processor' (from /proc/cpuinfo where there is one)."""
    import platform

    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{cores} cores, {model}"


# ------------------------------------------------------------------------------------------ results
def pareto_front(cost: list[float], error: list[float]) -> list[bool]:
    """True where no other run is at least as cheap and at least as accurate, and better in one of them.
    NaN entries (failed runs) are never on the front."""
    ok = [math.isfinite(c) and math.isfinite(e) for c, e in zip(cost, error)]
    front = []
    for i, (c, e) in enumerate(zip(cost, error)):
        dominated = any(ok[j] and cost[j] <= c and error[j] <= e and (cost[j] < c or error[j] < e)
                        for j in range(len(cost)) if j != i)
        front.append(ok[i] and not dominated)
    return front


def pareto_rows(rows: list[dict]) -> list[dict]:
    """The rows on the Pareto front of error against wall time, cheapest first."""
    front = pareto_front([r.get("wall_s", float("nan")) for r in rows], [r["error"] for r in rows])
    return sorted((r for r, on in zip(rows, front) if on), key=lambda r: r["wall_s"])


def _spacing(study: Study, run: Run) -> float:
    """The particle spacing of a run: its own override, else the case file's (nan where neither gives one)."""
    if "particles.spacing" in run.overrides:
        return run.overrides["particles.spacing"]
    return tomllib.loads(study.case_text).get("particles", {}).get("spacing", math.nan)


def _group(study: Study, run: Run) -> str:
    """The options of a run other than its resolution (runs in one group differ only in dp)."""
    rest = [f"{_short(k)}={_describe_value(run.overrides[k])}" for k in study.varied
            if k in run.overrides and k != "particles.spacing" and k not in run.variant_keys]
    return ", ".join(([run.variant] if run.variant else []) + rest) or "all runs"


def convergence_orders(study: Study, rows: list[dict]) -> list[dict]:
    """Least-squares slope of log(error) against log(dp) for each set of runs that differ only in dp."""
    if not study.measure.analytic:
        return []
    groups: dict[str, list] = {}
    for run, row in zip(study.runs, rows):
        dp = run.overrides.get("particles.spacing")
        if dp is None or not (math.isfinite(row["error"]) and row["error"] > 0):
            continue
        groups.setdefault(_group(study, run), []).append((dp, row["error"]))
    out = []
    for name, points in groups.items():
        if len({dp for dp, _ in points}) < 2:
            continue
        x = [math.log(dp) for dp, _ in points]
        y = [math.log(e) for _, e in points]
        mx, my = sum(x) / len(x), sum(y) / len(y)
        slope = sum((a - mx) * (b - my) for a, b in zip(x, y)) / sum((a - mx) ** 2 for a in x)
        out.append({"group": name, "order": slope, "resolutions": len(points),
                    "dp_range": (min(dp for dp, _ in points), max(dp for dp, _ in points))})
    return out


def table(study: Study, rows: list[dict]) -> tuple[list[str], list[list]]:
    """Columns and rows of the results: the varied keys, cost, the error and every measured quantity."""
    metric_names = list(study.measure.errors)
    for row in rows:
        metric_names += [k for k in row["metrics"] if k not in metric_names]
    front = pareto_front([r.get("wall_s", math.nan) for r in rows], [r["error"] for r in rows])
    columns = (["run", "label"] + list(study.varied)
               + ["particles", "fluid_particles", "steps", "wall_s", "cpu_s", "setup_s", "peak_rss_mib", "threads",
                  "error"] + metric_names + ["pareto", "status"])
    body = []
    for run, row, on_front in zip(study.runs, rows, front):
        body.append([run.index, run.label] + [run.overrides.get(k, "") for k in study.varied]
                    + [row.get("n_particles", ""), row.get("n_fluid", ""), row.get("steps", ""),
                       row.get("wall_s", math.nan), row.get("cpu_s", math.nan), row.get("setup_s", math.nan),
                       row.get("peak_rss_mib", math.nan),
                       row["threads"], row["error"]]
                    + [row["metrics"].get(k, "") for k in metric_names] + ["yes" if on_front else "", row["status"]])
    return columns, body


def _cell(value: Any, markdown: bool = False) -> str:
    if isinstance(value, float):
        return "" if math.isnan(value) and markdown else f"{value:.4g}"
    if isinstance(value, list):
        return json.dumps(value)
    text = str(value)
    return text.replace("|", "\\|") if markdown else text


def write_results(study: Study, rows: list[dict], machine: str) -> dict[str, Path]:
    """results.csv, results.md and (with matplotlib) error_vs_wall_time.png in the study's folder.
    Each file is written whole to a temporary name first, then renamed."""
    import csv

    out = study.output
    out.mkdir(parents=True, exist_ok=True)
    columns, body = table(study, rows)
    written = {}
    tmp = out / "results.csv.tmp"
    with open(tmp, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(columns)
        for r in body:
            w.writerow([_cell(v) for v in r])
    tmp.replace(out / "results.csv")
    written["csv"] = out / "results.csv"

    md = [(f"Study `{study.settings.name}` ({study.source}): case `{study.case_path}`, measure `{study.settings.measure}` "
           f"({study.measure.doc}); error = `{study.error}`. {machine}."), ""]
    # the error is shown once, under its own name
    keep = [i for i, c in enumerate(columns) if c not in ("label", "threads", "fluid_particles", "error")]
    md.append("| " + " | ".join(columns[i] for i in keep) + " |")
    md.append("|" + "---|" * len(keep))
    for r in body:
        md.append("| " + " | ".join(_cell(r[i], markdown=True) for i in keep) + " |")
    orders = convergence_orders(study, rows)
    if orders:
        md += ["", "Observed convergence order (least-squares slope of log error against log dp):", ""]
        md += [f"- {o['group']}: {o['order']:.2f} ({o['resolutions']} resolutions, dp = {o['dp_range'][0]:.4g} to "
               f"{o['dp_range'][1]:.4g} m)" for o in orders]
    tmp = out / "results.md.tmp"
    tmp.write_text("\n".join(md) + "\n")
    tmp.replace(out / "results.md")
    written["markdown"] = out / "results.md"
    try:
        plot(study, rows, out / "error_vs_wall_time.png")
        written["figure"] = out / "error_vs_wall_time.png"
    except ImportError:
        pass
    return written


def _narrow_log_axis(axis, values) -> None:
    """A log axis over less than a decade gets a few plain-number ticks (matplotlib's default labels every
    minor tick of such a span in scientific notation, and they overlap)."""
    from matplotlib import ticker

    values = [v for v in values if math.isfinite(v) and v > 0]
    if values and max(values) < 10 * min(values):
        axis.set_major_locator(ticker.MaxNLocator(5))
        axis.set_major_formatter(ticker.FuncFormatter(lambda v, _: f"{v:.3g}"))
        axis.set_minor_formatter(ticker.NullFormatter())


def plot(study: Study, rows: list[dict], path: Path) -> None:
    """Error against wall time (one point per run, the Pareto front marked) and error against dp."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    front = pareto_front([r.get("wall_s", math.nan) for r in rows], [r["error"] for r in rows])
    groups: dict[str, list] = {}
    for run, row, on_front in zip(study.runs, rows, front):
        if not (math.isfinite(row["error"]) and row["error"] > 0):
            continue
        groups.setdefault(_group(study, run), []).append((run, row, on_front))
    has_dp = any("particles.spacing" in run.overrides for run in study.runs) and "particles.spacing" in study.varied
    fig, axes = plt.subplots(1, 2 if has_dp else 1, figsize=(10.5 if has_dp else 6, 4.2), constrained_layout=True, squeeze=False)
    ax = axes[0][0]
    markers = "osD^vP*X"
    for k, (name, points) in enumerate(groups.items()):
        colour = f"C{k % 10}"
        wall = [row["wall_s"] for _, row, _ in points]
        err = [row["error"] for _, row, _ in points]
        ax.plot(wall, err, markers[k % len(markers)], color=colour, ms=6, label=name)
        if has_dp:
            dp = [_spacing(study, run) for run, _, _ in points]
            for d, w, e in zip(dp, wall, err):
                ax.annotate(f"{1000 * d:.3g}", (w, e), textcoords="offset points", xytext=(4, 3), fontsize=7,
                            color=colour)
            axes[0][1].plot(dp, err, markers[k % len(markers)] + "-", color=colour, ms=5, label=name)
    pts = sorted((row["wall_s"], row["error"]) for row, on_front in zip(rows, front) if on_front)
    if pts:
        ax.step([p[0] for p in pts], [p[1] for p in pts], where="post", color="0.3", lw=1, ls="--", zorder=0)
        ax.plot([p[0] for p in pts], [p[1] for p in pts], "o", ms=12, mfc="none", mec="0.3", label="Pareto front")
    ax.set_xscale("log")
    ax.set_yscale("log")
    finite = [r for r in rows if math.isfinite(r["error"]) and r["error"] > 0]
    _narrow_log_axis(ax.xaxis, [r["wall_s"] for r in finite])
    _narrow_log_axis(ax.yaxis, [r["error"] for r in finite])
    ax.set_xlabel("wall time of the time loop (s)")
    ax.set_ylabel(study.error)
    ax.set_title(f"{study.settings.name}: error against cost" + (" (labels: dp in mm)" if has_dp else ""), fontsize=10)
    if groups:
        ax.legend(fontsize=7)
    if has_dp and groups:
        ax2 = axes[0][1]
        orders = {o["group"]: o["order"] for o in convergence_orders(study, rows)}
        ax2.set_xscale("log")
        ax2.set_yscale("log")
        ax2.set_xlabel("particle spacing dp (m)")
        ax2.set_ylabel(study.error)
        handles, labels = ax2.get_legend_handles_labels()
        ax2.legend(handles, [f"{lab}: order {orders[lab]:.2f}" if lab in orders else lab for lab in labels], fontsize=7)
        ax2.set_title("error against resolution", fontsize=10)
    fig.savefig(path, dpi=90)
    plt.close(fig)
