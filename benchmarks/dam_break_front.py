"""The dam-break surge front against Martin & Moyce (1952) at three resolutions, with the release-delay fit.

    python benchmarks/dam_break_front.py [--spacings 0.04,0.02,0.01] [--threads 2] [--out runs/dam_break_front]
                                         [--integrator symplectic|verlet] [--cfl C]

Runs cases/dam_break.toml to the wall impact (t = 0.7 s) with frames every 0.01 s, and prints the table of
docs/validation.md ("The dam-break front against resolution"): the computed front z/a and its error at each
measured point, then the single release delay of the experiment that fits each run best and the largest
error left with it. The density guard is widened to 10% for these runs: at dx = 0.02 m one particle at the impact on the far wall (t = 0.69 s) reaches a 5.1%
density error, which is the water-hammer pressure rho c0 u of the impact, after the last measured point.
"""
import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from taichi_sph.analysis.validation import dam_break_front  # noqa: E402
from taichi_sph.assemble import assemble  # noqa: E402
from taichi_sph.config import load  # noqa: E402
from taichi_sph.runtime import ensure_taichi  # noqa: E402


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--spacings", default="0.04,0.02,0.01")
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--out", default="runs/dam_break_front")
    parser.add_argument("--sound-speed", type=float, default=200.0,
                        help="c0 in m/s (default 200, as the front is validated; the case ships 400 for its impacts)")
    parser.add_argument("--integrator", choices=("symplectic", "verlet"), default="symplectic")
    parser.add_argument("--cfl", type=float, default=None, help="time.cfl (default: the case's)")
    args = parser.parse_args()
    ensure_taichi("cpu", args.threads, "f64")
    results = {}
    for dx in (float(v) for v in args.spacings.split(",")):
        out = Path(args.out) / args.integrator / f"dx{dx:g}"
        out.mkdir(parents=True, exist_ok=True)
        config = load(ROOT / "cases" / "dam_break.toml", {
            "particles.spacing": dx, "time.end": 0.7, "output.interval": 0.01, "output.formats": ["hdf5"],
            "output.directory": str(out), "numerics.density_error_limit": 0.1,
            "numerics.integrator": args.integrator, "fluid.sound_speed": args.sound_speed}
            | ({"time.cfl": args.cfl} if args.cfl else {}))
        sim, _ = assemble(config, out)
        summary = sim.run()
        print(f"dx = {dx:g} m: {sim.solver.n_fluid:,} fluid particles, {summary.steps:,} steps, "
              f"{summary.wall_seconds:.0f} s", file=sys.stderr)
        results[dx] = dam_break_front(out / "run.h5", ROOT / "tests" / "data" / "martin_moyce_1952.csv")
    first = next(iter(results.values()))
    print("| T | Martin & Moyce z/a | " + " | ".join(f"dx = a/{1 / dx:.0f}" for dx in results) + " |")
    print("|---|---|" + "---|" * len(results))
    for k, T in enumerate(first["T"]):
        cells = " | ".join(f"{m['computed'][k]:.3f} ({100 * m['relative'][k]:+.1f}%)" for m in results.values())
        print(f"| {T:.2f} | {first['measured'][k]:.3f} | {cells} |")
    print("| release delay that fits best | | " + " | ".join(
        f"dT = {m['release_delay_T']:.3f} ({1e3 * m['release_delay_s']:.0f} ms here)" for m in results.values()) + " |")
    print("| largest error with it | | " + " | ".join(
        f"{100 * abs(m['shifted_relative']).max():.1f}%" for m in results.values()) + " |")


if __name__ == "__main__":
    main()
