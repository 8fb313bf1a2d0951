"""The dam-break surge front against Martin & Moyce (1952) at several resolutions: raw, and with the release delay
of the experiment fitted.

    python benchmarks/dam_break_front.py [--spacings 0.02,0.01] [--sound-speed C0] [--alpha ALPHA] [--threads 1]
                                         [--out runs/dam_break_front] [--integrator symplectic|verlet] [--cfl C]
                                         [--set KEY=VALUE ...] [--reanalyse]

Runs cases/dam_break.toml at the settings tests/test_physics.py validates the front with (SETTINGS["dam_break"]:
to the wall impact, t = 0.7 s, with frames every 0.01 s; c0 and the artificial viscosity as set there unless
--sound-speed / --alpha are given) at each spacing, and prints the table of docs/validation.md ("The dam-break front
against resolution"): at each measured point the computed front z/a and its raw error, then per resolution the
raw lead (mean and range), the single release delay of the experiment that fits the run best, the largest error
left with it, and the run's particles, steps and wall time. Each run is kept in
OUT/INTEGRATOR/c<c0>_alpha<alpha>/dx<dx> with its timing in timing.json; --reanalyse reads those runs again
instead of rerunning them.
"""
import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from test_physics import SETTINGS  # noqa: E402

from taichi_sph.analysis.validation import dam_break_front  # noqa: E402
from taichi_sph.cli_parser import key_value as _key_value  # noqa: E402,F401 (dam_break_3d imports it here)
from taichi_sph.config import load  # noqa: E402

CASE = ROOT / "cases" / "dam_break.toml"
REFERENCE = ROOT / "tests" / "data" / "martin_moyce_1952.csv"


def run(config, out: Path, threads: int | None) -> dict:
    from taichi_sph.assemble import assemble
    from taichi_sph.runtime import ensure_taichi

    ensure_taichi("cpu", threads, "f64")
    out.mkdir(parents=True, exist_ok=True)
    sim, _ = assemble(config, out)
    summary = sim.run()
    timing = {"n_fluid": int(sim.solver.n_fluid), "steps": int(summary.steps),
              "wall_seconds": float(summary.wall_seconds), "threads": threads}
    (out / "timing.json").write_text(json.dumps(timing))
    return timing


def _threads(n: int | None) -> str:
    return "all cores" if not n else f"{n} thread" + ("s" if n > 1 else "")


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--spacings", default="0.02,0.01")
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--out", default="runs/dam_break_front")
    parser.add_argument("--sound-speed", type=float, default=None,
                        help="fluid.sound_speed in m/s (default: as the test sets it)")
    parser.add_argument("--alpha", type=float, default=None,
                        help="viscosity.artificial_alpha (default: as the test sets it)")
    parser.add_argument("--integrator", choices=("symplectic", "verlet"), default="symplectic")
    parser.add_argument("--cfl", type=float, default=None, help="time.cfl (default: the case's)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="any other case key, e.g. numerics.pressure_gradient=renormalised (repeatable)")
    parser.add_argument("--reanalyse", action="store_true", help="analyse the kept runs again, do not rerun")
    args = parser.parse_args()
    extra = dict(_key_value(item) for item in args.set)
    results, timings = {}, {}
    for dx in (float(v) for v in args.spacings.split(",")):
        overrides = (SETTINGS["dam_break"] | {"particles.spacing": dx, "output.formats": ["hdf5"],
                                              "numerics.integrator": args.integrator}
                     | ({"fluid.sound_speed": args.sound_speed} if args.sound_speed is not None else {})
                     | ({"viscosity.artificial_alpha": args.alpha} if args.alpha is not None else {})
                     | ({"time.cfl": args.cfl} if args.cfl else {}) | extra)
        resolved = load(CASE, overrides)
        c0, alpha = resolved.fluid.sound_speed, resolved.viscosity.artificial_alpha
        variant = "".join(f"_{k.split('.')[-1]}-{v}" for k, v in extra.items())
        out = Path(args.out) / args.integrator / f"c{c0:g}_alpha{alpha:g}{variant}" / f"dx{dx:g}"
        if args.reanalyse:
            timings[dx] = json.loads((out / "timing.json").read_text())
        else:
            timings[dx] = run(load(CASE, overrides | {"output.directory": str(out)}), out, args.threads)
        t = timings[dx]
        print(f"dx = {dx:g} m: {t['n_fluid']:,} fluid particles, {t['steps']:,} steps, {t['wall_seconds']:.0f} s",
              file=sys.stderr)
        results[dx] = dam_break_front(out / "run.h5", REFERENCE)
    print(f"c0 = {c0:g} m/s, artificial_alpha = {alpha:g} (alpha c0 = {alpha * c0:g} m/s), {args.integrator}"
          + "".join(f", {k} = {v}" for k, v in extra.items()))
    first = next(iter(results.values()))
    print("| T | Martin & Moyce z/a | " + " | ".join(f"dx = a/{1 / dx:.0f}: z/a (raw; delay fitted)" for dx in results)
          + " |")
    print("|---|---|" + "---|" * len(results))
    for k, T in enumerate(first["T"]):
        cells = " | ".join(f"{m['computed'][k]:.3f} ({100 * m['relative'][k]:+.1f}%; {100 * m['shifted_relative'][k]:+.1f}%)"
                           for m in results.values())
        print(f"| {T:.2f} | {first['measured'][k]:.3f} | {cells} |")
    rows = {
        "raw lead, mean (range)": lambda m, t: (f"{100 * m['raw_lead_mean']:+.1f}% ({100 * m['raw_lead_min']:+.1f}"
                                                f" to {100 * m['raw_lead_max']:+.1f}%)"),
        "release delay that fits best": lambda m, t: (f"dT = {m['release_delay_T']:.3f} "
                                                      f"({1e3 * m['release_delay_s']:.0f} ms)"),
        "largest error with it": lambda m, t: f"{100 * m['residual_max']:.2f}%",
        "fluid particles, steps, wall time": lambda m, t: (f"{t['n_fluid']:,}, {t['steps']:,}, "
                                                           f"{t['wall_seconds']:.0f} s, {_threads(t['threads'])}"),
    }
    for name, cell in rows.items():
        print(f"| {name} | | " + " | ".join(cell(results[dx], timings[dx]) for dx in results) + " |")


if __name__ == "__main__":
    main()
