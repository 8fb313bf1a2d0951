"""Run the 3D validation cases at the settings of tests/test_physics_3d.py and print the table of docs/three_d.md.

    python benchmarks/validation_3d.py [--out /tmp/validation_3d] [--only hydrostatic,poiseuille] [--threads 1]

Still water (cases/hydrostatic_3d.toml, both tanks of the test) and 3D Poiseuille flow (cases/poiseuille_3d.toml,
the three plate settings of the test): the measures of taichi_sph.analysis.validation, with the wall time, the steps
and the particle count of each run.
"""
import argparse
import sys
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
from taichi_sph.runtime import ensure_taichi  # noqa: E402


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
    parser.add_argument("--only", default="hydrostatic,poiseuille")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    out, only = Path(args.out), args.only.split(",")
    ensure_taichi("cpu", args.threads, "f64")
    rows = []
    if "hydrostatic" in only:
        for i, (name, tank) in enumerate(TANKS.items()):
            h5, wall, steps, n = run("hydrostatic_3d.toml", tank, out / f"hydrostatic_{i}")
            m = validation.hydrostatic(h5, 4.0, 4.0)
            rows.append((f"still water, {name}", f"{100 * m['pressure_error_max']:.2f}% of rho0 g H; gradient "
                         f"{m['gradient_ratio']:.4f} rho0 g; drift {m['drift_in_dp_per_s']:.3f} dp/s", wall, steps, n))
            print(rows[-1], flush=True)
    if "poiseuille" in only:
        for i, (name, plates) in enumerate(PLATES.items()):
            h5, wall, steps, n = run("poiseuille_3d.toml", plates, out / f"poiseuille_{i}")
            m = validation.poiseuille(h5, 1e-4, plates.get("fluid.viscosity", 1e-6), 1e-3)
            rows.append((f"Poiseuille, {name}", f"L2 max {100 * m['l2_error_max']:.2f}%, steady "
                         f"{100 * m['l2_error_steady']:.2f}%; centre {100 * m['centre_error']:+.2f}%", wall, steps, n))
            print(rows[-1], flush=True)
    print("\n| case | measured | wall time | steps | particles |\n|---|---|---|---|---|")
    for name, measured, wall, steps, n in rows:
        print(f"| {name} | {measured} | {wall:.0f} s | {steps:,} | {n:,} |")


if __name__ == "__main__":
    main()
