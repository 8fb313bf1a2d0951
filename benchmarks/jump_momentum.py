"""Where a hydraulic jump's momentum goes: the momentum flux along x and the bed's streamwise force, from the
frames of a run of benchmarks/hydraulic_jump.py (--keep FOLDER keeps them).

On a frictionless horizontal bed the momentum flux per unit width,

    M(x) = int (p / rho0 + u^2) dz        [m^3/s^2],

is the same at every section of a steady jump (Belanger's balance is M(x1) = M(x2) with p hydrostatic and u
uniform over the depth). This script measures, time-averaged over the last ``--window`` seconds:

- M(x) in columns of ``--column`` metres, from the particles themselves: sum over a column of V (p/rho0 + u^2)
  / width, V = m / rho (the pressure each particle carries, so no hydrostatic assumption; u^2 per particle,
  so the fluctuations are in it);
- the same flux as Belanger's balance writes it, q^2 / h + g h^2 / 2 with the column's depth h (volume per
  length) and discharge q;
- the streamwise force the bed's wall particles exert on the fluid, per unit width and integrated from the
  inflow end: the wall-fluid pairs of the symmetric pressure gradient (Monaghan 1992), -m_a m_w (p_a/rho_a^2 +
  p_w/rho_w^2) grad_a W_aw, summed over the fluid particles of each column (the artificial viscosity's wall pairs
  are left out: on a free-slip bed the wall copies the fluid's velocity);
- the kernel sum C_a = sum_b V_b W_ab of the fluid particles at least 2h from the bed and below the column's
  depth by volume less 2h, in the last frame (1.010 on the case's hexagonal lattice at rest): where the
  arrangement has opened up (voids left by the roller), C_a falls below it, the water's volume m / rho no
  longer fills the column it stands in, and its volume per length is less than the depth its pressure
  stands for.

If the SPH jump conserves momentum, M(x) less the bed's force on the fluid up to x (over rho0) stays at its inflow
value (the column M - bed); a fall where the bed force is zero means the pair forces' flux is not the integral of p
written above.

    python benchmarks/jump_momentum.py RUN.h5 [--window 1.0] [--column 0.05]
"""
import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from taichi_sph.kernels import normalisation  # noqa: E402

G = 9.81
FLUID = 0


def wendland_f(r: np.ndarray, h: float) -> np.ndarray:
    """W'(r)/r of the 2D Wendland C2 kernel (taichi_sph/kernels.py), zero beyond 2h."""
    q = r / h
    t = np.clip(1.0 - 0.5 * q, 0.0, None)
    return -5.0 * normalisation("wendland_c2", 2, h) * t ** 3 / h ** 2


def bed_force(frame: dict, mass: float, h: float) -> tuple[np.ndarray, np.ndarray]:
    """(x of each fluid particle near the bed, the x force of the bed's wall particles on it [N per m of width])."""
    kind = frame["kind"]
    pos, p, rho = frame["position"], frame["pressure"], frame["density"]
    fluid = np.flatnonzero((kind == FLUID) & (pos[:, 1] < 2.0 * h + 1e-9))
    wall = np.flatnonzero((kind != FLUID) & (pos[:, 1] < 0.0) & (pos[:, 1] > -2.5 * h))
    order = wall[np.argsort(pos[wall, 0])]
    wx = pos[order, 0]
    force = np.zeros(len(fluid))
    for k, a in enumerate(fluid):
        lo, hi = np.searchsorted(wx, [pos[a, 0] - 2 * h, pos[a, 0] + 2 * h])
        w = order[lo:hi]
        d = pos[a] - pos[w]
        r = np.hypot(d[:, 0], d[:, 1])
        near = r < 2 * h
        w, d, r = w[near], d[near], r[near]
        term = p[a] / rho[a] ** 2 + p[w] / rho[w] ** 2
        force[k] = float(np.sum(-mass * mass * term * d[:, 0] * wendland_f(r, h)))
    return pos[fluid, 0], force


def kernel_sums(frame: dict, mass: float, h: float, edges: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """The mean kernel sum C_a = sum_b V_b W_ab (all neighbours, walls included) of the fluid particles of each
    column between 2h above the bed and 2h below its depth ``depth``; nan where none."""
    pos, volume = frame["position"], mass / frame["density"]
    order = np.argsort(pos[:, 0])
    xs = pos[order, 0]
    alpha = normalisation("wendland_c2", 2, h)
    n = len(edges) - 1
    total, count = np.zeros(n), np.zeros(n)
    column = np.clip(np.digitize(pos[:, 0], edges) - 1, 0, n - 1)
    inner = np.flatnonzero((frame["kind"] == FLUID) & (pos[:, 1] > 2 * h) & (pos[:, 1] < depth[column] - 2 * h))
    for a in inner:
        lo, hi = np.searchsorted(xs, [pos[a, 0] - 2 * h, pos[a, 0] + 2 * h])
        b = order[lo:hi]
        q = np.hypot(*(pos[b] - pos[a]).T) / h
        t = np.clip(1.0 - 0.5 * q, 0.0, None)
        total[column[a]] += float(np.sum(volume[b] * alpha * t ** 4 * (2.0 * q + 1.0)))
        count[column[a]] += 1
    return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", help="run.h5 of a jump")
    ap.add_argument("--window", type=float, default=1.0, help="the last seconds averaged (default 1)")
    ap.add_argument("--column", type=float, default=0.05, help="column width [m] (default 0.05)")
    args = ap.parse_args(argv)
    from taichi_sph.io.run_file import open_run

    with open_run(args.run) as run:
        config = run.resolved_config
        mass, end = run.mass, run.time(len(run) - 1)
        dp = config["particles"]["spacing"]
        h = config["particles"]["h_over_dp"] * dp
        rho0 = config["fluid"]["density"]
        length = config["domain"]["upper"][0]
        edges = np.arange(0.0, length + 1e-9, args.column)
        n = len(edges) - 1
        pressure = np.zeros(n)   # int p/rho0 dz
        square = np.zeros(n)     # int u^2 dz
        depth = np.zeros(n)
        q = np.zeros(n)
        force = np.zeros(n)      # bed force on the column's fluid [N/m]
        frames = [i for i in range(len(run)) if run.time(i) >= end - args.window - 1e-9]
        for i in frames:
            f = run.frame(i)
            fl = f["kind"] == FLUID
            x, u = f["position"][fl, 0], f["velocity"][fl, 0]
            v = mass / f["density"][fl]
            b = np.clip(np.digitize(x, edges) - 1, 0, n - 1)
            depth += np.bincount(b, v, n) / args.column
            q += np.bincount(b, v * u, n) / args.column
            pressure += np.bincount(b, v * f["pressure"][fl] / rho0, n) / args.column
            square += np.bincount(b, v * u * u, n) / args.column
            xb, fb = bed_force(f, mass, h)
            force += np.bincount(np.clip(np.digitize(xb, edges) - 1, 0, n - 1), fb, n)
        k = len(frames)
        depth, q, pressure, square, force = depth / k, q / k, pressure / k, square / k, force / k
        flux = pressure + square  # M = int (p/rho0 + u^2) dz
        sums = kernel_sums(f, mass, h, edges, depth)
    belanger = q ** 2 / depth + 0.5 * G * depth ** 2
    bed = np.cumsum(force) / rho0
    print(f"{args.run}: {k} frames over {end - args.window:.2f}-{end:.2f} s; fluxes in m^3/s^2 (x 1e3)")
    print("| x [m] | depth [mm] | q [m^2/s] | int p/rho0 dz | g h^2/2 | M = int (p/rho0 + u^2) dz | q^2/h + g h^2/2 | bed force to x / rho0 | M - bed | kernel sum |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for j in range(n):
        print(f"| {0.5 * (edges[j] + edges[j + 1]):.3f} | {depth[j] * 1e3:.2f} | {q[j]:.5f} | {pressure[j] * 1e3:.4f} | "
              f"{0.5 * G * depth[j] ** 2 * 1e3:.4f} | {flux[j] * 1e3:.4f} | {belanger[j] * 1e3:.4f} | {bed[j] * 1e3:+.4f} | "
              f"{(flux[j] - bed[j]) * 1e3:.4f} | {sums[j]:.3f} |")


if __name__ == "__main__":
    main()
