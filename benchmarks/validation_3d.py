"""Run the 3D validation cases at the settings of tests/test_physics_3d.py and print the table of docs/three_d.md.

    python benchmarks/validation_3d.py [--out /tmp/validation_3d] [--only hydrostatic,poiseuille,drift,shifting] [--threads 1]

Still water (cases/hydrostatic_3d.toml, both tanks of the test) and 3D Poiseuille flow (cases/poiseuille_3d.toml,
the three plate settings of the test): the measures of taichi_sph.analysis.validation, with the wall time, the steps
and the particle count of each run. ``drift`` (not in the default): the shipped tank run on to 8 s, with and without
density diffusion, and to 5 or 6 s with density diffusion and one setting changed at a time (DRIFT_VARIANTS), each with
its drift over every second after the first: the largest particle displacement and its 99th percentile, in
spacings per second. ``shifting`` (not in the default): the tank with density diffusion and particle shifting
(numerics.shifting = "fickian"), measured as ``drift``.
"""
import argparse
import sys

import numpy as np
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT))

from helpers import CASES  # noqa: E402
from test_physics_3d import PLATES, TANKS  # noqa: E402

from taichi_sph.analysis import validation  # noqa: E402
from taichi_sph.assemble import assemble  # noqa: E402
from taichi_sph.config import load  # noqa: E402
from taichi_sph.io.run_file import frames  # noqa: E402
from taichi_sph.runtime import ensure_taichi  # noqa: E402

DIFFUSION = {"density_diffusion.model": "fourtakas"}  # the solver's default, delta = 0.1: the tank as it was shipped before
DRIFT_VARIANTS = {
    "as shipped (no density diffusion), to 8 s": {"time.end": 8.0},
    "density diffusion, delta = 0.1, to 8 s": DIFFUSION | {"time.end": 8.0},
    "density diffusion, delta = 0.03, to 6 s": DIFFUSION | {"density_diffusion.delta": 0.03, "time.end": 6.0},
    "density diffusion, delta = 0.01, to 6 s": DIFFUSION | {"density_diffusion.delta": 0.01, "time.end": 6.0},
    "density diffusion, symmetric pressure gradient": DIFFUSION | {"numerics.pressure_gradient": "symmetric"},
    "density diffusion, artificial_alpha = 0.3": DIFFUSION | {"viscosity.artificial_alpha": 0.3},
    "density diffusion, no-slip side walls": DIFFUSION | {"walls.y_min": "no_slip", "walls.y_max": "no_slip"},
    "density diffusion, free-slip end walls, to 6 s": DIFFUSION | {"walls.x_min": "free_slip", "walls.x_max": "free_slip",
                                                                   "time.end": 6.0},
}


def drift_by_second(h5, dp: float) -> list[tuple[int, float, float]]:
    """(t, largest, 99th percentile) of the fluid particles' displacement from t to t + 1 s, in dp per second."""
    by_time = {round(t, 6): s["position"] for t, s in frames(h5, fluid_only=True)}
    out = []
    for t in range(1, int(max(by_time))):
        if float(t) in by_time and float(t + 1) in by_time:
            d = np.linalg.norm(by_time[float(t + 1)] - by_time[float(t)], axis=1) / dp
            out.append((t, float(d.max()), float(np.percentile(d, 99))))
    return out


def run(case, overrides, out):
    out.mkdir(parents=True, exist_ok=True)
    config = load(CASES / case, dict(overrides, **{"output.directory": str(out)}))
    sim, _ = assemble(config, out)
    start = time.perf_counter()
    summary = sim.run()
    return out / "run.h5", time.perf_counter() - start, summary.steps, sim.solver.n


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="/tmp/validation_3d")
    parser.add_argument("--only", default="hydrostatic,poiseuille", help="hydrostatic, poiseuille, drift and/or shifting")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    out, only = Path(args.out), args.only.split(",")
    ensure_taichi("cpu", args.threads, "f64")
    def still_water(h5):
        m = validation.hydrostatic(h5, 4.0, 4.0)
        return (f"{100 * m['pressure_error_max']:.2f}% of rho0 g H; gradient {m['gradient_ratio']:.4f} rho0 g; drift "
                f"{m['drift_in_dp_per_s']:.3f} dp/s")

    def plates(nu):
        def measure(h5):
            m = validation.poiseuille(h5, 1e-4, nu, 1e-3)
            return (f"L2 max {100 * m['l2_error_max']:.2f}%, steady {100 * m['l2_error_steady']:.2f}%; centre "
                    f"{100 * m['centre_error']:+.2f}%")
        return measure

    def drift(h5):
        m = validation.hydrostatic(h5, 4.0, 4.0)
        windows = "; ".join(f"{t}-{t + 1} s: {big:.3f} ({p99:.3f})" for t, big, p99 in drift_by_second(h5, m["dp"]))
        return f"{100 * m['pressure_error_max']:.2f}% of rho0 g H; drift, largest (99th percentile) dp/s, {windows}"

    # (group, label, case file, overrides, measure)
    plan = [("hydrostatic", f"still water, {k}", "hydrostatic_3d.toml", v, still_water) for k, v in TANKS.items()]
    plan += [("poiseuille", f"Poiseuille, {k}", "poiseuille_3d.toml", v, plates(v.get("fluid.viscosity", 1e-6)))
             for k, v in PLATES.items()]
    plan += [("drift", f"still water, {k}", "hydrostatic_3d.toml", v, drift) for k, v in DRIFT_VARIANTS.items()]
    plan += [("shifting", "still water, density diffusion, particle shifting", "hydrostatic_3d.toml",
              DIFFUSION | {"numerics.shifting": "fickian"}, drift)]
    rows = []
    for i, (group, label, case, overrides, measure) in enumerate(plan):
        if group in only:
            h5, wall, steps, n = run(case, overrides, out / f"{group}_{i}")
            rows.append((label, measure(h5), wall, steps, n))
            print(rows[-1], flush=True)
    print("\n| case | measured | wall time | steps | particles |\n|---|---|---|---|---|")
    for name, measured, wall, steps, n in rows:
        print(f"| {name} | {measured} | {wall:.0f} s | {steps:,} | {n:,} |")


if __name__ == "__main__":
    main()
