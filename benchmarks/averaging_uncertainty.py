"""How the 95% intervals of the channel's time averages narrow with the averaging time, and what it costs.

    python benchmarks/averaging_uncertainty.py [--dp 0.004] [--start 10] [--averaging 30] [--threads 1]
                                               [--out runs/averaging_uncertainty]
    python benchmarks/averaging_uncertainty.py --stop-rule       # the AR(1) check of the stopping rule
    python benchmarks/averaging_uncertainty.py --diagnostics RUN  # tau of U in a run's /diagnostics

The default runs cases/nichols.toml at dp = 4 mm, averaging from t = --start for --averaging seconds (one run),
and reads the statistics as a run stopping at each averaging time T would have written them (a diagnostic
calls ChannelStatistics.results() at T; its own time is left out of the wall and CPU times). It prints the table of
docs/channel.md ("Averages and their uncertainty"): per T the bulk velocity U with its half-widths by batch
means and by tau, tau, T / tau, the batches, whether the interval counts as reliable, u at mid-depth, the
force balance and the fitted kappa with their intervals, and the wall time; then the averaging time at which
statistics.precision = 0.005, 0.002, 0.001 would have stopped the run.

--stop-rule: 200 AR(1) series (phi = 0.9, tau = 19 samples) are averaged until the first check (every 25% more
samples from 64 on) at which N >= R tau_estimated; the table gives, for R = 50 and 100, how often the batch-
means interval at that stop holds the true mean, and the median stop in true tau.
--diagnostics RUN: tau of the per-step bulk velocity over the run's averaging window, sampled every
statistics.sample_every steps as the statistics sample it (for runs written before the intervals).
"""
import argparse
import json
import sys
import time as wallclock
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from taichi_sph.analysis import uncertainty  # noqa: E402

CASE = ROOT / "cases" / "nichols.toml"
CHECKPOINTS = (1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0)  # and the whole --averaging
PRECISIONS = (0.005, 0.002, 0.001)


class Checkpoints:
    """A diagnostic beside the statistics: their results at each averaging time, the wall time since the
    averaging began (without this diagnostic's own time), and when each precision would have stopped the run."""

    def __init__(self, statistics, times, precisions):
        self.statistics, self.times, self.precisions = statistics, list(times), precisions
        self.rows, self.stops = [], {}
        self.wall_start, self.cpu_start, self.own, self.own_cpu, self.blocks_seen = None, None, 0.0, 0.0, (0, 1)

    def after_step(self, time, step, reductions):
        st = self.statistics
        if st.phase == "spin-up":
            return False
        if self.wall_start is None:
            self.wall_start, self.cpu_start = wallclock.perf_counter(), wallclock.process_time()
        began, began_cpu = wallclock.perf_counter(), wallclock.process_time()
        blocks = (len(st.blocks), st.block_length)
        if blocks != self.blocks_seen:  # a block closed: where statistics.precision would look
            self.blocks_seen = blocks
            b = st.bulk_interval()
            for p in self.precisions:
                if p not in self.stops and b["reliable"] and b["half_width"] <= p * abs(b["mean"]):
                    self.stops[p] = time - st.start_time
        if self.times and time - st.start_time >= self.times[0] * (1 - 1e-9):
            wall, cpu = began - self.wall_start - self.own, began_cpu - self.cpu_start - self.own_cpu
            self.rows.append((self.times.pop(0), wall, cpu, st.results()))
        self.own += wallclock.perf_counter() - began
        self.own_cpu += wallclock.process_time() - began_cpu
        return False

    def results(self):
        return {}


def channel(args) -> None:
    from taichi_sph.analysis.channel import checks
    from taichi_sph.assemble import assemble
    from taichi_sph.config import load
    from taichi_sph.runtime import ensure_taichi

    ensure_taichi("cpu", args.threads, "f64")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    config = load(CASE, {"particles.spacing": args.dp, "statistics.start_time": args.start,
                         "statistics.averaging_time": args.averaging, "time.end": args.start + args.averaging + 1.0,
                         "output.interval": args.start + args.averaging + 1.0, "output.formats": ["hdf5"],
                         "output.directory": str(out)})
    if (out / "run.h5").exists():
        (out / "run.h5").unlink()
    began, began_cpu = wallclock.perf_counter(), wallclock.process_time()
    sim, _ = assemble(config, out)
    times = [t for t in CHECKPOINTS if t < args.averaging] + [args.averaging]
    probe = Checkpoints(sim.diagnostics["statistics"], times, PRECISIONS)
    sim.add_diagnostic(probe)
    summary = sim.run()
    total, total_cpu = wallclock.perf_counter() - began, wallclock.process_time() - began_cpu
    print(f"cases/nichols.toml, dp = {args.dp * 1000:g} mm, {args.threads} thread(s): averaging from t = {args.start:g} s; "
          f"{summary.steps} steps, {total:.0f} s wall ({total_cpu:.0f} s CPU) in all: setup, spin-up and averaging; "
          f"the times below count from the start of the averaging\n")
    print("| averaging time | U [m/s] | +- batch means | +- from tau | tau_int(U) | T / tau | batches | reliable "
          "| u at H/2 [m/s] | force balance | kappa fit | wall (CPU) time |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    table = []
    for t_avg, wall, cpu, r in probe.rows:
        s, p = r["scalars"], r["profiles"]
        stats = {"name": "nichols", "profiles": p, "scalars": s}
        c = checks(stats)
        ci = uncertainty.replica_intervals(stats, checks)
        mid = int(np.argmin(np.abs(p["z"] - 0.5 * s["depth"])))
        row = {"averaging_s": t_avg, "U": s["bulk_velocity"], "U_ci95": s["bulk_velocity_ci95"],
               "U_ci95_tau": s["bulk_velocity_ci95_autocorrelation"], "tau_s": s["bulk_velocity_tau_int"],
               "batches": s["batches"], "reliable": bool(s["intervals_reliable"]),
               "u_mid": p["u"][mid], "u_mid_ci95": p["u_ci95"][mid],
               "force_balance": c["force_balance"], "force_balance_ci95": ci["force_balance"],
               "kappa_fit": c["kappa_fit"], "kappa_fit_ci95": ci["kappa_fit"], "wall_s": wall, "cpu_s": cpu}
        table.append(row)
        print(f"| {t_avg:g} s | {row['U']:.4f} | {row['U_ci95']:.5f} ({100 * row['U_ci95'] / row['U']:.2f}%) "
              f"| {row['U_ci95_tau']:.5f} | {row['tau_s']:.2f} s | {t_avg / row['tau_s']:.0f} | {row['batches']} "
              f"| {'yes' if row['reliable'] else 'no'} | {row['u_mid']:.4f} +- {row['u_mid_ci95']:.4f} "
              f"| {row['force_balance']:.3f} +- {row['force_balance_ci95']:.3f} "
              f"| {row['kappa_fit']:.3f} +- {row['kappa_fit_ci95']:.3f} | {row['wall_s']:.0f} s ({row['cpu_s']:.0f} s) |")
    print()
    for p in PRECISIONS:
        when = probe.stops.get(p)
        print(f"statistics.precision = {p:g}: " + (f"would stop after {when:.1f} s of averaging" if when is not None
                                                    else f"not reached within {args.averaging:g} s"))
    (out / "averaging_uncertainty.json").write_text(json.dumps(
        {"rows": table, "precision_stops": {str(k): v for k, v in probe.stops.items()}, "wall_s": total, "cpu_s": total_cpu}, indent=1))


def stop_rule() -> None:
    phi, tau = 0.9, 19.0
    series = uncertainty.ar1(phi, 8192, 200, seed=21)
    checks = sorted({int(64 * 1.25 ** j) for j in range(40) if 64 * 1.25 ** j < 8192})
    print("| stop at N >= R tau_est | interval holds the mean | median stop [true tau] | 10% of stops before [true tau] |")
    print("|---|---|---|---|")
    for required in (50.0, 100.0):
        covered, stops = 0, []
        for x in series:
            for n in checks:
                t, window = uncertainty.integrated_autocorrelation_time(x[:n])
                if n >= required * max(t, window / uncertainty.SOKAL_WINDOW):
                    break
            b = uncertainty.batch_means_interval(x[:n], uncertainty.batch_count(n, t))
            covered += abs(b["mean"]) <= b["half_width"]
            stops.append(n / tau)
        print(f"| R = {required:g} | {100 * covered / len(series):.1f}% | {np.median(stops):.0f} | {np.percentile(stops, 10):.0f} |")


def diagnostics(run: str) -> None:
    from taichi_sph.io.run_file import open_run

    with open_run(run) as f:
        d, s, every = f.diagnostics(), f.statistics()["scalars"], f.resolved_config["statistics"]["sample_every"]
    window = d["time"] >= s["start_time"]
    u = d["bulk_velocity"][window][::every]
    dt_sample = float(np.median(np.diff(d["time"][window][::every])))
    a = uncertainty.autocorrelation_interval(u)
    print(f"{run}: {len(u)} samples over {d['time'][window][-1] - s['start_time']:.2f} s of averaging, U = {a['mean']:.4f} "
          f"+- {a['half_width']:.5f} m/s (from tau), tau_int(U) = {a['tau'] * dt_sample:.2f} s, "
          f"T / tau = {len(u) / a['tau']:.1f}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--dp", type=float, default=0.004)
    p.add_argument("--start", type=float, default=10.0, help="start of the averaging [s]")
    p.add_argument("--averaging", type=float, default=30.0, help="longest averaging time [s]")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--out", default=str(ROOT / "runs" / "averaging_uncertainty"))
    p.add_argument("--stop-rule", action="store_true")
    p.add_argument("--diagnostics", metavar="RUN")
    args = p.parse_args()
    if args.stop_rule:
        stop_rule()
    elif args.diagnostics:
        diagnostics(args.diagnostics)
    else:
        channel(args)


if __name__ == "__main__":
    main()
