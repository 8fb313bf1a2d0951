"""Whether the rough-bed channel's steady state depends on the density diffusion delta and on the start: the
bulk velocity U(t) of cases/nichols.toml (dp = 2 mm, a periodic reach of one depth as in the studies) run to a
fixed end with the steady-state stop off, from the closure's 1D equilibrium and from rest, at each delta
(docs/channel.md#the-slow-drift has its table from this script).

The statistics' steady-state test (the trend of U over statistics.steady_window) can pass on a flow that still
drifts more slowly than it resolves; a run to a fixed end shows the drift itself. Printed per run: U (over
0.5 s) every --every seconds, U over the last 5 s against U_1D (the closure's own uniform flow at the run's
depth, analysis/channel.py), the change of U over the last 10 s, when the steady test passed, and the fluid
particles in the roughness zone (the bed drag acts on each of them), averaged over the frames of the first and
of the last 10 s, and the fluid's mean particle height at the start and at the end (--shifting: numerics.shifting
of every run, docs/physics.md, "Particle shifting").

    python benchmarks/channel_drift.py [--delta 0.1,0.3] [--start equilibrium,uniform] [--end 40] [--every 5]
                                       [--shifting fickian] [--set KEY=VALUE,...] [--threads 1]
                                       [--keep DIR | --reread DIR]
"""
import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

CASE = ROOT / "cases" / "nichols.toml"


def overrides(delta: float, start: str, end: float, out: Path, shifting: str = "none", extra=None) -> dict:
    return (extra or {}) | {"density_diffusion.delta": delta, "numerics.shifting": shifting, "domain.upper": [0.05, 0.1], "fluid_blocks[0].upper": [0.05, 0.05],
            "time.end": end, "statistics.stop_when_done": False, "output.interval": 5.0,
            "output.directory": str(out), "fluid.initial_profile": start}


def simulate(delta: float, start: str, end: float, out: Path, shifting: str, extra=None) -> float:
    """Run one variant into ``out``; its wall time [s]."""
    from taichi_sph.assemble import assemble
    from taichi_sph.config import load

    out.mkdir(parents=True, exist_ok=True)
    sim, _ = assemble(load(CASE, overrides(delta, start, end, out, shifting, extra)), out)
    began = time.perf_counter()
    sim.run()
    return time.perf_counter() - began


def measure(out: Path, every: float) -> dict:
    """U(t) and the drag zone's particle count from the run in ``out`` (one simulated or kept by --keep)."""
    from taichi_sph.analysis.channel import checks, closure_model, load_statistics
    from taichi_sph.io.run_file import RunFileError, open_run

    with open_run(out / "run.h5") as f:
        d = f.diagnostics()
        t, u, steps = d["time"], d["bulk_velocity"], int(d["step"][-1])
        zone = float(f.resolved_config["bed_drag"]["zone_thickness"])
        # fluid particles whose centre lies in the roughness zone, where the bed drag acts on each of them: the
        # mean over the frames of the first 10 s after the start (the lattice settles within 1 s) and of the last
        # 10 s (a frame's count varies by 2-3 particles)
        times = np.array([f.time(i) for i in range(len(f))])
        counts = np.array([(f.frame(i, ["position"], fluid_only=True)["position"][:, -1] < zone).sum()
                           for i in range(len(f))], dtype=float)
        in_zone = [counts[(times > 0.0) & (times <= 10.0)].mean(), counts[times >= times[-1] - 10.0].mean()]
        # the fluid's mean height (its centre of mass; the mass is fixed, so a rise is an expansion of the column)
        height = [float(f.frame(i, ["position"], fluid_only=True)["position"][:, -1].mean()) for i in (0, len(f) - 1)]
    # U_1D needs the statistics (the surface the run's mixing length saw); a run that never passed the
    # steady test has none, and takes U_1D from another run of the same reach (None here)
    try:
        stats = load_statistics(out / "run.h5")
    except RunFileError:
        stats = None
    averaged = stats is not None
    u_1d = checks(stats, closure_model(out / "run.h5"))["bulk_velocity_equilibrium_m_s"] if averaged else None
    end = float(t[-1])

    def mean(a, b):
        return float(u[(t >= a) & (t <= b)].mean())

    return {"marks": [mean(s - 0.5, s) for s in np.arange(every, end + 1e-9, every)], "u_1d": u_1d,
            "last": mean(end - 5.0, end), "change_10s": mean(end - 2.0, end) - mean(end - 12.0, end - 10.0),
            "steps": steps, "in_zone": in_zone, "height": height,
            "steady_at": stats["scalars"]["steady_time"] if averaged else None}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--delta", default="0.1,0.3", help="density diffusion deltas, comma-separated")
    ap.add_argument("--start", default="equilibrium,uniform", help="fluid.initial_profile values (uniform: from rest)")
    ap.add_argument("--end", type=float, default=40.0, help="end time [s] (with --reread: that of the kept runs)")
    ap.add_argument("--every", type=float, default=5.0, help="print U (averaged over 0.5 s) every this many seconds")
    ap.add_argument("--shifting", default="none", choices=("none", "fickian"), help="numerics.shifting of every run")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--set", default="", metavar="KEY=VALUE,...",
                    help="further case keys for every run, e.g. bed_drag.area=column (the runs' folders are named by them)")
    ap.add_argument("--keep", help="folder to keep the runs in (default: a temporary one)")
    ap.add_argument("--reread", help="measure the runs an earlier --keep left in this folder instead of running them")
    args = ap.parse_args(argv)
    from taichi_sph.bench import _parse_overrides
    try:
        extra = _parse_overrides(args.set) if args.set else {}
    except ValueError as exc:
        ap.error(str(exc))
    suffix = "".join(f"_{k}={v}" for k, v in extra.items())
    from taichi_sph.runtime import ensure_taichi
    ensure_taichi(threads=args.threads)
    marks = np.arange(args.every, args.end + 1e-9, args.every)
    print("| delta | start | " + " | ".join(f"U({m:g} s)" for m in marks) + " | U_1D | U, last 5 s / U_1D "
          "| U change over the last 10 s | steady test passed at | particles in the drag zone, first 10 s -> last 10 s "
          "| mean particle height, start -> end [mm] | steps | wall [min] |")
    print("|---|---|" + "---|" * len(marks) + "---|---|---|---|---|---|---|---|")
    u_1d = None  # the same for every run: one reach, depth and closure (they agree to 0.0001 m/s)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(args.reread or args.keep or tmp)
        for delta in (float(v) for v in args.delta.split(",")):
            for start in args.start.split(","):
                out = folder / (f"delta{delta:g}_{start}" + ("" if args.shifting == "none" else f"_{args.shifting}")
                                + suffix)
                wall = None if args.reread else simulate(delta, start, args.end, out, args.shifting, extra)
                r = measure(out, args.every)
                name = "rest" if start == "uniform" else start
                u_1d = r["u_1d"] or u_1d
                ratio = f"{r['last'] / u_1d:.3f}" if u_1d else "n/a"
                steady = f"{r['steady_at']:.1f} s" if r["steady_at"] is not None else "not passed"
                print(f"| {delta:g} | {name} | " + " | ".join(f"{v:.4f}" for v in r["marks"]) +
                      f" | {u_1d or float('nan'):.4f} | {ratio} | {100 * r['change_10s'] / r['last']:+.2f}% "
                      f"| {steady} | {r['in_zone'][0]:.1f} -> {r['in_zone'][1]:.1f} "
                      f"| {1e3 * r['height'][0]:.2f} -> {1e3 * r['height'][1]:.2f} | {r['steps']:,} "
                      f"| {'-' if wall is None else f'{wall / 60:.1f}'} |", flush=True)


if __name__ == "__main__":
    main()
