"""The force balance of still water at t = 0, each pressure gradient on the uniform and the compressed lattice
(docs/physics.md, "Corrected operators").

    python benchmarks/still_water_balance.py [--spacing 0.02]

cases/hydrostatic.toml (1 m x 0.5 m) with its hydrostatic initial densities, without artificial viscosity:
the vertical acceleration a_z / g left by the pressure gradient and gravity at the first step, as the mean
(and the largest |a_z| / g) over the interior (more than 0.1 m from the walls and the surface), and the mean
over the top row and the bottom row (away from the side walls). An exact operator on an exact start state
leaves 0 everywhere.
"""
import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from taichi_sph.assemble import build_solver  # noqa: E402
from taichi_sph.config import load  # noqa: E402
from taichi_sph.runtime import ensure_taichi  # noqa: E402


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--spacing", type=float, default=0.02)
    args = parser.parse_args()
    ensure_taichi("cpu", 1, "f64")
    print("| pressure gradient | lattice | interior mean a_z/g | interior max abs a_z/g | top row | bottom row |")
    print("|---|---|---|---|---|---|")
    for mode in ("symmetric", "renormalised", "corrected"):
        for compressed in (False, True):
            config = load(ROOT / "cases" / "hydrostatic.toml", {
                "numerics.pressure_gradient": mode, "fluid.compressed_lattice": compressed,
                "viscosity.artificial_alpha": 0.0, "particles.spacing": args.spacing})
            _, _, solver = build_solver(config)
            solver.compute_forces()
            n, g = solver.n_fluid, 9.81
            a = solver.acceleration.to_numpy()[:n, 1] / g
            x = solver.position.to_numpy()[:n]
            top, width = x[:, 1].max(), config.domain.upper[0]
            away = (x[:, 0] > 0.1) & (x[:, 0] < width - 0.1)
            interior = away & (x[:, 1] > 0.1) & (x[:, 1] < top - 0.1)
            top_row = away & (x[:, 1] > top - 0.25 * args.spacing)
            bottom_row = away & (x[:, 1] < x[:, 1].min() + 0.25 * args.spacing)
            print(f"| {mode} | {'compressed' if compressed else 'uniform'} | {a[interior].mean():+.5f} | "
                  f"{np.abs(a[interior]).max():.5f} | {a[top_row].mean():+.4f} | {a[bottom_row].mean():+.4f} |", flush=True)


if __name__ == "__main__":
    main()
