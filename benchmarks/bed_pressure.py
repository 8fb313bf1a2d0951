"""What a bed piezometer reads in the periodic rough-bed channel against the water's own mass and volume per
length: the channel's uniform flow, where no buffer sets the pressure, with the hydrostatic split's level at the
surface (the case), below it, and without the split (docs/boundaries.md, "Backwater", has the table).

cases/nichols.toml (dp = 2 mm, H = 50 mm) in a reach of one depth, from the closure's 1D equilibrium to ``--end``,
read over the frames from ``--since`` on (every 0.25 s):

- the depth by mass, N m / (rho0 L): the column of water at rho0 whose weight the bed carries;
- by volume, sum m/rho / L (what benchmarks/backwater.py and hydraulic_jump.py call the depth): less than the
  mass by the water's compression, about g H / (2 c0^2) of the depth;
- as a point gauge reads it, the top particle + dp/2 of each 25 mm column;
- as a bed piezometer reads it, p / (rho0 g_n) + z of the fluid within 2 dp of the bed (as the two benchmarks read it);
- the lowest fluid particle's height above the bed's face.

In a uniform flow over a flat bed the bed carries the water's weight, so the piezometer's excess over the depth by
mass is the SPH pressure's own excess over the weight of the water: the depth a pressure boundary (an inflow
pressing hydrostatically under the water's volume, a tailwater buffer) sets differs from the water's volume by it.

    python benchmarks/bed_pressure.py [--levels surface,0.046,0.040,none] [--end 8] [--since 3] [--threads 1]
                                      [--keep DIR] [--set KEY=VALUE,...]
"""
import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from hydraulic_jump import piezometric_depth  # noqa: E402

CASE = ROOT / "cases" / "nichols.toml"
REACH = 0.05  # m: one depth, as the channel studies
GAUGE = 0.025  # m: the point gauge's columns


def overrides(level: str, end: float, out: Path, extra=None) -> dict:
    """The case's keys for one split ``level``: "surface" (the case), "none" (no split) or a height [m]."""
    out_keys = dict(extra or {}) | {"domain.upper": [REACH, 0.1], "fluid_blocks[0].upper": [REACH, 0.05], "time.end": end,
                "statistics.enabled": False, "output.interval": 0.25, "output.directory": str(out)}
    if level == "none":
        out_keys["fluid.hydrostatic_split"] = False
    elif level != "surface":
        out_keys["fluid.hydrostatic_level"] = float(level)
    return out_keys


def measure(h5: Path, since: float) -> dict:
    """The four readings of the depth [m] and the lowest particle's height, averaged over the frames from ``since``."""
    from taichi_sph.analysis.along_channel import column_sums
    from taichi_sph.io.run_file import open_run

    with open_run(h5) as run:
        config, mass = run.resolved_config, run.mass
        dp, rho0 = config["particles"]["spacing"], config["fluid"]["density"]
        length = config["domain"]["upper"][0] - config["domain"]["lower"][0]
        g_n = config["gravity"]["magnitude"] * math.cos(math.atan(config["gravity"]["slope"]))
        states = [run.frame(i, fluid_only=True) for i in range(len(run)) if run.time(i) >= since - 1e-9]
    rows = []
    for s in states:
        x, z, volume = s["position"][:, 0], s["position"][:, -1], mass / s["density"]
        tops = column_sums(x, z, np.zeros_like(x), volume, lower=0.0, width=GAUGE, n=int(round(length / GAUGE)),
                           dp=dp, periodic=True)["top"]  # the top particle + dp/2 of each column
        rows.append((len(z) * mass / (rho0 * length), np.sum(volume) / length, np.mean(tops[np.isfinite(tops)]), z.min()))
    mass_depth, volume, surface, lowest = np.mean(rows, axis=0)
    return {"mass": mass_depth, "volume": volume, "surface": surface, "lowest": lowest, "frames": len(states),
            "piezometric": piezometric_depth(states, rho0, dp, 0.0, length, g=g_n)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--levels", default="surface,0.046,0.040,none",
                    help="the split's levels: surface (the case's), a height [m], none (no split); comma-separated")
    ap.add_argument("--end", type=float, default=8.0, help="end time [s] (default 8)")
    ap.add_argument("--since", type=float, default=3.0, help="read the frames from this time on [s] (default 3)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--keep", help="folder to keep the runs in (default: a temporary one)")
    ap.add_argument("--set", default="", metavar="KEY=VALUE,...",
                    help="other case keys for every run, e.g. numerics.density_relaxation=kernel_sum")
    args = ap.parse_args(argv)
    if not 0.0 <= args.since < args.end:
        ap.error("--since must lie between 0 and --end")
    from taichi_sph.bench import _parse_overrides
    try:
        extra = _parse_overrides(args.set) if args.set else {}
    except ValueError as error:
        ap.error(f"--set: {error}")
    from taichi_sph.assemble import assemble
    from taichi_sph.config import ConfigError, load
    from taichi_sph.runtime import ensure_taichi

    ensure_taichi(threads=args.threads)
    print(f"cases/nichols.toml, a {REACH * 1e3:g} mm periodic reach, from the 1D equilibrium to {args.end:g} s, "
          f"frames from {args.since:g} s; depths [mm]")
    print("| split level | by mass | by volume | surface (top + dp/2) | piezometer | piezometer - mass | "
          "piezometer - volume | lowest particle above the bed | wall [s] |")
    print("|---|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for level in args.levels.split(","):
            level = level.strip()
            out = Path(args.keep or tmp) / ("level_" + "_".join([level] + [f"{k}={v}" for k, v in extra.items()]))
            try:
                config = load(CASE, overrides(level, args.end, out, extra))
            except (ConfigError, ValueError) as error:
                ap.error(f"--levels {level}: {error}")
            out.mkdir(parents=True, exist_ok=True)
            sim, _ = assemble(config, out)
            began = time.perf_counter()
            sim.run()
            wall = time.perf_counter() - began
            m = {k: v * 1e3 if k != "frames" else v for k, v in measure(out / "run.h5", args.since).items()}
            name = {"surface": "at the surface (the case)", "none": "no split"}.get(level) or f"{float(level) * 1e3:g} mm"
            print(f"| {name} | {m['mass']:.3f} | {m['volume']:.3f} | {m['surface']:.3f} | {m['piezometric']:.3f} | "
                  f"{m['piezometric'] - m['mass']:+.3f} | {m['piezometric'] - m['volume']:+.3f} | {m['lowest']:.3f} | "
                  f"{wall:.0f} |", flush=True)


if __name__ == "__main__":
    main()
