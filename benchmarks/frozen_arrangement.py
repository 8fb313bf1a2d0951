"""A channel run's operators on its own particle arrangement: its frames frozen, against the closure's u_1D.

    python benchmarks/frozen_arrangement.py RUN [--from T0] [--to T1] [--every 2] [--nodes 2] [--set KEY=VALUE ...]

Each frame of RUN from T0 to T1 (default the run's averaging window; every --every-th frame) is frozen: the
particles keep the positions and densities of that frame and the fluid gets a smooth streamwise u(z), piecewise
linear between nodes --nodes spacings apart. The node speeds at which the solver's own force pass gives every
node a zero (hat-weighted) mean streamwise acceleration are solved (taichi_sph.analysis.lattice.
frozen_equilibrium), and the solutions are averaged over the frames. No particle moves and nothing fluctuates,
so against u_1D this is the operators' error on the arrangement the particles took; the run's own departure less
this one is what their motion adds. --set KEY=VALUE (a JSON value, else a number, else text) changes a case key
for the frozen solve only, e.g. bed_drag.area="layer", to see what another option would do on the same
arrangement (the arrangement itself would differ in a run with it).

Printed per node above the zone: (frozen - u_1D) / u*, with u_1D at the node; then the largest, rms and mean
above the zone of that and of the run's own departure (analysis.channel.checks' reading), u* = sqrt(g_x H).
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", type=Path, help="a channel run folder (or its run.h5) with statistics")
    ap.add_argument("--from", dest="start", type=float, default=None, help="first frame's time [s]")
    ap.add_argument("--to", dest="end", type=float, default=None, help="last frame's time [s]")
    ap.add_argument("--every", type=int, default=2, help="every k-th frame (default 2)")
    ap.add_argument("--nodes", type=float, default=2.0, help="node spacing in particle spacings (default 2)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a case key for the solve")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    from taichi_sph.cli_parser import key_value

    overrides = dict(key_value(item) for item in args.set)
    from taichi_sph.analysis import channel
    from taichi_sph.analysis.lattice import frozen_equilibrium, run_config
    from taichi_sph.config import ConfigError
    from taichi_sph.io.run_file import RunFileError, open_run

    try:
        stats = channel.load_statistics(args.run)
        model = channel.closure_model(args.run)
        config = run_config(args.run, overrides | {"statistics.enabled": False})
        with open_run(args.run) as f:
            times = {name: float(f.file["frames"][name].attrs["time"]) for name in f.file["frames"]}
            p, s = stats["profiles"], stats["scalars"]
            start = s["start_time"] if args.start is None else args.start
            end = float(p["sample_time"][-1]) if args.end is None else args.end
            names = sorted(n for n, t in times.items() if start - 1e-9 <= t <= end + 1e-9)[::args.every]
            frames = [(f.file["frames"][n]["position"][:], f.file["frames"][n]["density"][:]) for n in names]
    except (RunFileError, ConfigError, KeyError) as error:
        print(f"frozen_arrangement.py: {args.run}: {error}", file=sys.stderr)
        return 2
    if not frames:
        print(f"frozen_arrangement.py: {args.run}: no frame between {start:g} s and {end:g} s", file=sys.stderr)
        return 2
    from taichi_sph.runtime import ensure_taichi

    ensure_taichi("cpu", args.threads, config.numerics.precision)
    from taichi_sph.assemble import build_solver
    from taichi_sph.equilibrium import equilibrium_profile

    _, _, solver = build_solver(config)
    depth, dp = s["depth"], config.particles.spacing
    surface = channel.closure_surface(stats)
    u_star = math.sqrt(s["g_x"] * depth)
    spacing = args.nodes * dp
    nodes = (np.arange(int(depth / spacing)) + 0.5) * spacing
    u_1d = equilibrium_profile(nodes, depth=depth, surface=surface, **model)
    solutions = []
    for position, density in frames:
        solutions.append(frozen_equilibrium(solver, position, density, nodes, u_1d))
    frozen = np.mean(solutions, axis=0)
    gap = (frozen - u_1d) / u_star
    above = (nodes - 0.5 * spacing >= s["zone_thickness"] - 1e-9) & (nodes + 0.5 * spacing <= depth)
    print(f"{args.run}: {len(frames)} frames from {start:g} s to {end:g} s, nodes {spacing * 1e3:g} mm apart"
          + (f", {', '.join(args.set)}" if args.set else ""))
    print("| z [mm] | (frozen - u_1D) / u* |\n|---|---|")
    for z, g, a in zip(nodes, gap, above):
        print(f"| {z * 1e3:.1f}{'' if a else ' (zone)'} | {g:+.3f} |")
    c = channel.checks(stats, model)
    run_gap = (p["u"] - channel.bin_averaged_equilibrium(stats, model, surface)[0]) / u_star
    run_above = channel.bins_above_zone(p["z"], s["zone_thickness"], depth) & np.isfinite(p["u"])
    print("above the zone, largest / rms / mean (u - u_1D) / u*:")
    print(f"  frozen frames  {np.abs(gap[above]).max():.3f} / {np.sqrt(np.mean(gap[above] ** 2)):.3f} / "
          f"{gap[above].mean():+.3f}")
    print(f"  the run        {c['equilibrium_max_deviation']:.3f} / {c['equilibrium_rms_deviation']:.3f} / "
          f"{run_gap[run_above].mean():+.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
