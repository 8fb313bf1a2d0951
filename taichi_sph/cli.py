"""Command line: argument parsing, progress, messages and exit codes; nothing else.

    python -m taichi_sph CASE.toml [--out DIR] [--t-end T] [--dp DP] [--threads N] [--arch cpu] [--wait active|passive] [--quiet]
    python -m taichi_sph CASE.toml [--out DIR] [--overwrite]   (a folder holding a run is refused without it)
    python -m taichi_sph CASE.toml --restart RUN.h5 [--out DIR]   (continue there, or into a new DIR)
    python -m taichi_sph keys          (the case-file reference)
    python -m taichi_sph render RUN    (see taichi_sph.render.cli)
    python -m taichi_sph study STUDY.toml [--workers N] [--threads T] [--scheduler ADDRESS] [--dry-run]
    python -m taichi_sph bench [--headline]   (throughput benchmark, see taichi_sph.bench)
Exit status: 0 done, 1 the run became unstable, 2 bad input (also an output folder that cannot be created,
is locked by another run, or holds an earlier run; nothing written), 3 output error (writing a run file failed:
no space, quota, permission; run.h5 complete to its last frame), 130 interrupted (output complete to the last frame).
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

from . import __version__
from .cli_parser import EXIT_BAD_INPUT, Parser as _Parser, fail as _fail  # noqa: F401 (EXIT_BAD_INPUT re-exported)
from .config import ConfigError, load, reference_markdown

EXIT_OK, EXIT_UNSTABLE, EXIT_INTERRUPTED = 0, 1, 130
EXIT_OUTPUT_ERROR = 3  # writing the output failed mid-run or at start; every frame written before is complete


def _run_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="python -m taichi_sph", description="Run an SPH case described by a TOML file.")
    p.add_argument("case", help="case file (TOML), e.g. cases/nichols.toml")
    p.add_argument("--out", help="output folder (overrides output.directory)")
    p.add_argument("--t-end", type=float, help="end time in s (overrides time.end)")
    p.add_argument("--dp", type=float, help="particle spacing in m (overrides particles.spacing)")
    p.add_argument("--threads", type=int, help="CPU threads (default: all usable cores; more than that is capped to it)")
    p.add_argument("--arch", default="cpu", choices=("cpu", "cuda", "vulkan", "gpu"), help="Taichi backend (default cpu)")
    p.add_argument("--wait", default="passive", choices=("active", "passive"),
                   help="passive (default): the CPU threads idle between parallel loops and the system places them; "
                        "active: keep their cores busy at the lowest priority while the run waits, so the threads wake "
                        "at once, and, where the threads take every core, bind each to a core of its own (about 12%% "
                        "faster on a 2-core virtual machine, but every core spins for the whole run)")
    p.add_argument("--restart", metavar="RUN.h5", help="continue the run stored in RUN.h5 from its last complete "
                                                       "frame, in its folder (or in --out, which gets a copy of RUN.h5)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace the run already in the output folder (removes its run.h5, run.pvd, vtu/, movie and "
                        "profile files first; nothing else)")
    p.add_argument("--quiet", action="store_true", help="print only errors and the final summary")
    p.add_argument("--version", action="version", version=f"taichi_sph {__version__}")
    return p


def _check_writable(directory: Path) -> str | None:
    """None if ``directory`` can be created and written; otherwise why not. Creates nothing on failure."""
    probe = directory
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir():
        return f"{probe} is not a folder"
    if not os.access(probe, os.W_OK | os.X_OK):
        return f"{probe} is not writable"
    return None


def _format_seconds(s: float) -> str:
    if s != s or s == float("inf"):
        return "--"
    s = int(s)
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"


def _cap_threads(threads: int | None) -> int | None:
    """``threads``, or the usable cores where it asks for more (with one warning): each thread beyond a core
    only waits (--threads 999 ran a 1.5 s case in 104 s, one busy loop per thread)."""
    from .resources import usable_cores
    cores = usable_cores()
    if threads is not None and threads > cores:
        print(f"warning: --threads {threads} is more than the {cores} usable cores: using {cores}", file=sys.stderr)
        return cores
    return threads


def run_case(args) -> int:
    held = []  # the output folder's lock, held for the whole run and released however the run ends
    try:
        return _run_case(args, held)
    finally:
        for lock in held:
            lock.release()


def _output_fail(message: str) -> int:
    print(("\n" if sys.stderr.isatty() else "") + f"error: output: {message}", file=sys.stderr)
    return EXIT_OUTPUT_ERROR


def _run_case(args, held: list) -> int:
    overrides = {}
    if args.out is not None:
        overrides["output.directory"] = args.out
    if args.t_end is not None:
        overrides["time.end"] = args.t_end
    if args.dp is not None:
        overrides["particles.spacing"] = args.dp
    if args.threads is not None and args.threads < 1:
        return _fail(f"--threads must be >= 1 (got {args.threads})")
    args.threads = _cap_threads(args.threads)
    try:
        config = load(args.case, overrides)
    except ConfigError as exc:
        return _fail(str(exc))

    from .io.run_folder import FolderError, check_name, claim, copy_run, os_reason
    restart = None
    if args.restart:
        from .restart import RestartError, resolve
        try:
            restart = resolve(args.restart, config, args.out, args.overwrite)
        except RestartError as exc:
            return _fail(str(exc))
        out_dir = restart.out_dir
    else:
        out_dir = Path(config.output.directory)
    try:
        check_name(out_dir)  # before _check_writable: a name too long makes every look at the path fail
    except FolderError as exc:
        return _fail(str(exc))
    problem = _check_writable(out_dir)
    if problem:
        return _fail(f"{config.source}: output.directory: cannot write {out_dir} ({problem})")
    from .runtime import ensure_taichi  # before taichi is first imported: it sets Taichi's log level
    from .assemble import prepare
    from .resources import TooBig, disk_warning
    # the size, from the scene alone (numpy): a run too big for the memory is refused before the folder is claimed
    # and before any Taichi field is allocated
    try:
        prepared = prepare(config)
    except (TooBig, ConfigError) as exc:  # ConfigError: what only the scene shows (particles.capacity, inflow.profile)
        return _fail(str(exc))
    crowded = disk_warning(config, prepared[3], out_dir)
    if crowded:
        print(crowded, file=sys.stderr)
    try:  # one run per folder: lock it, and refuse one that holds another run (unless --overwrite)
        held.append(claim(out_dir, overwrite=args.overwrite, continues_run=restart is not None and restart.in_place,
                          movie_file=config.movie.file if config.movie is not None else None))
        if restart is not None and not restart.in_place:  # continue into --out: a copy of the run file, then as usual
            copy_run(restart.source, out_dir)
    except FolderError as exc:
        return _fail(str(exc))
    except OSError as exc:
        return _output_fail(f"cannot write {exc.filename or out_dir / 'run.h5'}: {os_reason(exc)}")
    if restart is not None and restart.warning():  # a run stopped while it wrote its last frame(s)
        print(restart.warning(), file=sys.stderr)

    ensure_taichi(args.arch, args.threads, config.numerics.precision)
    from .assemble import assemble

    say = (lambda *a: None) if args.quiet else (lambda *a: print(*a, flush=True))
    try:
        sim, info = assemble(config, out_dir, restart=None if restart is None else (restart.index, restart.state), progress=None if args.quiet else _progress_line, prepared=prepared,
                             warn=lambda message: print(("\n" if sys.stderr.isatty() else "") + message, file=sys.stderr))
    except OSError as exc:  # creating run.h5 or vtu/: the folder is there and ours, so not a bad input
        return _output_fail(f"cannot write {exc.filename or out_dir}: {os_reason(exc)}")
    for line in info:
        say(line)
    from .runtime import keep_cores_awake
    from .simulation import OutputError, SimulationError
    try:
        with keep_cores_awake(args.threads, active=args.arch == "cpu" and args.wait == "active"):
            summary = sim.run()
    except SimulationError as exc:
        print(file=sys.stderr)
        print(f"error: unstable: {exc}", file=sys.stderr)
        return EXIT_UNSTABLE
    except OutputError as exc:
        return _output_fail(str(exc))
    if not args.quiet and sys.stderr.isatty():
        sys.stderr.write("\n")
    rate = summary.steps / summary.wall_seconds if summary.wall_seconds > 0 else 0.0
    n = sim.solver.n
    verdict = "interrupted" if summary.interrupted else ("done (" + summary.stopped_by + ")" if summary.stopped_by else "done")
    for d in sim.diagnostics.values():
        steady = getattr(d, "steady_time", None)
        if steady is not None:
            print(f"steady state detected at t = {steady:.3g} s; statistics averaged from t = {d.start_time:.3g} s "
                  f"over {d.samples} samples", flush=True)
    print(f"{verdict}: t = {summary.end_time:.6g} s, {summary.steps} steps in {_format_seconds(summary.wall_seconds)} "
          f"({summary.wall_seconds:.1f} s, {rate:.1f} steps/s, {rate * n / 1e6:.2f} M particle-steps/s), "
          f"{summary.frames} frames in {out_dir}", flush=True)
    return EXIT_INTERRUPTED if summary.interrupted else EXIT_OK


_last_plain = 0.0


def _progress_text(p) -> str:
    """The progress line without the bar. While kernels compile it says so and gives no rate and no ETA; ``end``
    is where the run is expected to stop (the end of the averaging with statistics.stop_when_done), with
    "ETA >=" where that is only the earliest it can."""
    head = f"t = {p.time:.4f}/{p.end:g} s  step {p.step}  "
    if p.compiling:
        return head + "compiling kernels" + (f"  [{p.phase}]" if p.phase else "")
    return (head + f"{p.steps_per_second:.0f} steps/s  dt = {p.dt:.2e} s  max|drho| = {100 * p.max_density_error:.2f}%  "
            f"ETA {'>= ' if p.eta_at_least else ''}{_format_seconds(p.eta_seconds)}" + (f"  [{p.phase}]" if p.phase else ""))


def _progress_line(p) -> None:
    """One self-updating line on a terminal; a plain line every ~15 s when stderr is a file or pipe."""
    global _last_plain
    if not sys.stderr.isatty():
        now = time.monotonic()
        if now - _last_plain < 15.0 or p.compiling:
            return
        _last_plain = now
        sys.stderr.write(_progress_text(p) + "\n")
        return
    width = 24
    done = min(1.0, p.time / p.end) if p.end > 0 else 1.0
    bar = "#" * int(done * width) + "-" * (width - int(done * width))
    sys.stderr.write(f"\r[{bar}] {_progress_text(p)}   ")
    sys.stderr.flush()


def profiles_command(argv: list[str]) -> int:
    """python -m taichi_sph profiles RUN [RUN ...] [--out DIR]: CSV profiles, checks and a PNG figure; the
    along-channel output (NAME_along.csv, along.png) of the runs that have it."""
    p = _Parser(prog="python -m taichi_sph profiles",
                description="Write the averaged profiles of channel runs as CSV and a PNG figure (runs side by side), "
                            "and their depth, U, Fr and E along x (NAME_along.csv, along.png).")
    p.add_argument("runs", nargs="+", help="run folders or run.h5 files with statistics")
    p.add_argument("--out", default=None, help="output folder (default: the first run's folder)")
    try:
        args = p.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    from .analysis import along_channel
    from .analysis.channel import checks, closure_model, closure_start, load_statistics, plot, write_checks, write_csv
    from .analysis.uncertainty import RELIABLE_TAUS, replica_intervals
    from .io.run_file import RunFileError
    try:
        runs = [load_statistics(r) for r in args.runs]
    except RunFileError as exc:
        return _fail(str(exc))
    first = Path(args.runs[0])
    out = Path(args.out) if args.out else (first if first.is_dir() else first.parent)
    problem = _check_writable(out)
    if problem:
        return _fail(f"--out: cannot write {out} ({problem})")
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for path, stats in zip(args.runs, runs):
        write_csv(stats, out / f"{stats['name']}_profiles.csv")
        # against the run's own closure's 1D equilibrium too (its intervals would need the 1D model per replica)
        h5 = Path(path) / "run.h5" if Path(path).is_dir() else path
        row = {"run": stats["name"], "turbulence": stats["scalars"]["turbulence"]} | checks(stats, closure_model(h5),
                                                                                              closure_start(h5))
        # each averaged check's 95% half-width from the run's jackknife replicas (0: not an average, left out)
        row |= {f"{k}_ci95": v for k, v in replica_intervals(stats, checks).items() if v != 0}
        rows.append(row)
    write_checks(rows, out / "checks.csv")
    along = [stats for stats in runs if "along" in stats]
    for stats in along:
        along_channel.write_csv(stats["along"], out / f"{stats['name']}_along.csv")
    try:
        plot(runs, out / "profiles.png")
        figure = f", {out / 'profiles.png'}"
        if along:
            along_channel.plot(along, out / "along.png")
            figure += f", {out / 'along.png'}"
    except ImportError:
        figure = " (no figure: install matplotlib, e.g. pip install 'taichi_sph[plot]')"
    for r, stats in zip(rows, runs):
        def pm(name, digits):  # "value +- half-width" (95%, two figures, at most 3 more decimals), or the value alone
            half = r.get(f"{name}_ci95")
            if half is None or not half > 0:
                return f"{r[name]:.{digits}f}"
            digits = min(max(digits, 1 - math.floor(math.log10(half))), digits + 3)
            return f"{r[name]:.{digits}f} +- {half:.{digits}f}"

        print(f"{r['run']} ({r['turbulence']}): H = {r['depth_m'] * 1000:.1f} mm, U = {pm('bulk_velocity_m_s', 3)} m/s, "
              f"u* = {pm('friction_velocity_m_s', 4)} m/s, (drag + wall)/(rho g S0 H) = {pm('force_balance', 3)} "
              f"(drag {pm('drag_share', 3)}), kappa fit = {pm('kappa_fit', 3)}, "
              f"model stress at mid-depth = {100 * r['model_stress_share_mid']:.0f}% of the total, "
              f"{100 * r['model_stress_vs_required_mid']:.0f}% of g S0 (H - z), "
              f"max |total - g S0 (H - z)| / u*^2 = {r['total_stress_max_deviation']:.3f}, "
              f"largest |u - u_1D| / u* above the zone = {r['equilibrium_max_deviation']:.2f}")
        if math.isfinite(r.get("closure_window_deviation", math.nan)):
            print(f"  the closure's own flow from the run's start, averaged over the same window, lies at most "
                  f"{r['closure_window_deviation']:.3f} u* from u_1D above the zone; the run at most "
                  f"{r['transient_max_deviation']:.3f} u* from that flow")
        if math.isfinite(r.get("pressure_stress_zone_top", math.nan)):
            print(f"  across the zone top the pair forces carry {r['pair_stress_zone_top']:.3f} u*^2, the pressure's "
                  f"{r['pressure_stress_zone_top']:.3f} u*^2 of it; above the zone the pressure's at most "
                  f"{r['pressure_stress_max_above']:.3f} u*^2")
        s, times = stats["scalars"], stats["profiles"].get("sample_time")
        if s.get("intervals_reliable") == 0 and s["bulk_velocity_tau_int"] > 0:
            print(f"  the +- are 95% intervals from {s['batches']} batches, but the averaging spans only "
                  f"{(times[-1] - times[0]) / s['bulk_velocity_tau_int']:.0f} autocorrelation times of U "
                  f"(tau = {s['bulk_velocity_tau_int']:.3g} s); they are reliable from {RELIABLE_TAUS:.0f} of them")
        if "along" in stats:
            a, width = along_channel.summary(stats["along"]), stats["along"]["scalars"]["column_width"]
            print(f"  along x ({a['columns']} columns of {1000 * width:.3g} mm): h = {1000 * a['depth_m']:.2f} mm "
                  f"(max - min {1000 * a['depth_spread_m']:.2g} mm, 95% intervals up to +- "
                  f"{1000 * a['depth_ci95_max_m']:.2g} mm), q = {a['discharge_m2_s']:.4g} m^2/s, U = {a['velocity_m_s']:.4g} m/s, "
                  f"Fr = {a['froude']:.3g}, E = {1000 * a['specific_energy_m']:.2f} mm (means over the columns)")
    print(f"wrote {len(runs)} profile CSV files{f', {len(along)} along-channel CSV files' if along else ''}, "
          f"{out / 'checks.csv'}{figure}")
    return EXIT_OK


def study_command(argv: list[str]) -> int:
    """python -m taichi_sph study STUDY.toml: a case over a sweep of resolutions and options (taichi_sph.study)."""
    p = _Parser(prog="python -m taichi_sph study",
                description="Run a case over a sweep of resolutions and options; measure each run's error against the "
                            "case's reference, its wall time, steps, particles and peak memory; write a table and a figure.")
    p.add_argument("study", help="study file (TOML), e.g. cases/studies/poiseuille_convergence.toml")
    p.add_argument("--workers", type=int, help="parallel worker processes (default: one per core, at most one per run)")
    p.add_argument("--threads", type=int, help="CPU threads per run (default: cores // workers; 1 with --scheduler)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="submit the runs to this Dask distributed scheduler (e.g. tcp://host:8786)")
    p.add_argument("--dry-run", action="store_true", help="check the study and list its runs; run nothing")
    try:
        args = p.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    from . import study as studies
    for name in ("workers", "threads"):
        if getattr(args, name) is not None and getattr(args, name) < 1:
            return _fail(f"--{name} must be >= 1 (got {getattr(args, name)})")
    try:
        study = studies.load_study(args.study)
    except ConfigError as exc:
        return _fail(str(exc))
    problem = _check_writable(study.output)
    if problem:
        return _fail(f"{args.study}: study.output: cannot write {study.output} ({problem})")
    from .resources import usable_cores
    cores = usable_cores()
    n = len(study.runs)
    if args.scheduler:
        threads = args.threads or 1
        where = f"Dask scheduler {args.scheduler}, {threads} thread(s) per run"
        machine = f"Dask cluster at {args.scheduler}, {threads} thread(s) per run"
    else:
        workers = min(args.workers or cores, n)
        threads = _cap_threads(args.threads) or max(1, cores // workers)
        where = f"{workers} worker process(es) x {threads} thread(s) on {cores} cores"
        if workers * threads > cores:
            where += " (more threads than cores: wall times will include waiting)"
        machine = f"{studies.machine_description(cores)}; {workers} worker(s) x {threads} thread(s)"
    print(f"study {study.settings.name}: {n} runs of {study.case_path}, measure {study.settings.measure} "
          f"(error = {study.error}); {where}", flush=True)
    if args.dry_run:
        for run in study.runs:
            print(f"  run {run.index}: {run.label}", flush=True)
        return EXIT_OK
    client = None
    if args.scheduler:
        try:
            client = studies.connect(args.scheduler)
        except ImportError:
            return _fail("--scheduler needs dask.distributed: pip install 'taichi_sph[dask]'")
        except (OSError, TimeoutError) as exc:
            return _fail(f"--scheduler: cannot reach the Dask scheduler at {args.scheduler} ({exc.__class__.__name__})")
    done = []

    def report(row):
        done.append(row)
        head = f"[{len(done)}/{n}] run {row['index']} ({row['label']})"
        if "wall_s" not in row:
            print(f"{head}: {row['status']}", flush=True)
            return
        cost = (f"wall {row['wall_s']:.3g} s (CPU {row['cpu_s']:.3g} s), {row['steps']} steps, {row['n_particles']:,} particles, "
                f"peak {row['peak_rss_mib']:.0f} MiB")
        measured = f"{study.error} = {row['error']:.4g}" if row["status"] == "ok" else row["status"]
        print(f"{head}: {measured}; {cost}", flush=True)

    try:
        if client is not None:
            with client:
                rows = studies.run_dask(study, client, threads, report)
        else:
            rows = studies.run_local(study, workers, threads, report)
    except KeyboardInterrupt:
        print(f"\ninterrupted: no results written (finished runs are in {study.output})", file=sys.stderr)
        return EXIT_INTERRUPTED
    written = studies.write_results(study, rows, machine)
    for o in studies.convergence_orders(study, rows):
        print(f"observed order with resolution, {o['group']}: {o['order']:.2f} ({o['resolutions']} resolutions)")
    print("Pareto front (cheapest first): " + "; ".join(f"run {r['index']} ({r['label']})"
                                                       for r in studies.pareto_rows(rows)))
    figure = "" if "figure" in written else " (no figure: install matplotlib, e.g. pip install 'taichi_sph[plot]')"
    print("wrote " + ", ".join(str(v) for v in written.values()) + figure)
    failed = [r for r in rows if r["status"] != "ok"]
    if failed:
        print(f"error: {len(failed)} of {n} runs failed: " + "; ".join(f"run {r['index']}: {r['status']}" for r in failed),
              file=sys.stderr)
        return EXIT_UNSTABLE
    return EXIT_OK


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "keys":
        print(reference_markdown())
        return EXIT_OK
    if argv and argv[0] == "profiles":
        return profiles_command(argv[1:])
    if argv and argv[0] == "study":
        return study_command(argv[1:])
    if argv and argv[0] == "render":
        from .render.cli import main as render_main
        return render_main(argv[1:])
    if argv and argv[0] == "bench":
        from .bench import main as bench_main
        try:
            return bench_main(argv[1:])
        except SystemExit as exc:  # --help or a bad argument (already reported in one line)
            return int(exc.code or 0)
    try:
        args = _run_parser().parse_args(argv)
    except SystemExit as exc:  # --help, --version, or a bad argument (already reported in one line)
        return int(exc.code or 0)
    try:
        return run_case(args)
    except KeyboardInterrupt:
        print("\ninterrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
