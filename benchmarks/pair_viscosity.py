"""The stress the pressure's pair forces carry in a channel run, read as a viscosity, and what the closure's 1D
equilibrium becomes with it (docs/studies.md#smoothing-length-in-the-rough-bed-channel).

For each height bin of a run's statistics (run.h5 /statistics): nu_p = pressure_pair_stress / (du/dz) of the
averaged profile (clipped at 0; none above 0.8 H), against the laminar viscosity and the model's eddy viscosity.
Then the closure's 1D equilibrium (taichi_sph.equilibrium, at the run's depth and surface, bin-averaged as the
channel checks compare it) is solved again with nu0 + nu_p(z) in place of nu0 above each height in
--above (mm above the bed datum; 0: everywhere), and its bulk velocity and largest departure from the run above
the roughness zone are printed beside the plain equilibrium's. If the pairs acted on the mean flow as a plain
viscosity, the second profile would match the run.

    python benchmarks/pair_viscosity.py RUN [--above 0,2,4]
"""
import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from taichi_sph.analysis.channel import (bin_averaged_equilibrium, closure_model, closure_surface,  # noqa: E402
                                         load_statistics)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", help="a channel run's folder (its run.h5 has /statistics)")
    parser.add_argument("--above", default="0,2,4", help="heights (mm) above which nu_p is added, comma-separated")
    args = parser.parse_args()
    stats, model = load_statistics(args.run), closure_model(args.run)
    p, s = stats["profiles"], stats["scalars"]
    z, u, depth, u_star = p["z"], p["u"], s["depth"], s["friction_velocity"]
    width = z[1] - z[0]
    surface = closure_surface(stats)
    dudz = np.gradient(u, z)
    nu_p = np.where(z < 0.8 * depth, np.clip(p["pressure_pair_stress"] / np.maximum(dudz, 1e-9), 0.0, None), 0.0)
    above_zone = (z - width / 2 > s["zone_thickness"]) & (z < depth)
    u_1d, bulk_1d = bin_averaged_equilibrium(stats, model, surface)
    print(f"run {args.run}: U = {s['bulk_velocity']:.4f} m/s, u* = {u_star:.4f} m/s, laminar nu = {model['nu0']:.2e} m^2/s")
    print("z [mm] | u [m/s] | u_1D [m/s] | du/dz [1/s] | nu_p [m^2/s] | nu_p / nu | eddy viscosity [m^2/s]")
    for i in range(len(z)):
        if z[i] >= 0.8 * depth:
            break
        print(f"{1e3 * z[i]:6.1f} | {u[i]:.4f} | {u_1d[i]:.4f} | {dudz[i]:6.2f} | {nu_p[i]:.2e} | "
              f"{nu_p[i] / model['nu0']:6.1f} | {p['eddy_viscosity'][i]:.2e}")
    print(f"1D equilibrium: U = {bulk_1d:.4f} m/s, largest |u - u_1D| / u* above the zone "
          f"{np.abs(u - u_1d)[above_zone].max() / u_star:.3f}")
    points = 401  # the equilibrium's grid, passed to it below: nu0 + nu_p is given on its faces
    grid = np.linspace(0.0, depth, points)
    faces = 0.5 * (grid[1:] + grid[:-1])
    for above in (float(a) * 1e-3 for a in args.above.split(",")):
        nu_face = model["nu0"] + np.where(faces > above, np.interp(faces, z, nu_p), 0.0)
        u_p, bulk_p = bin_averaged_equilibrium(stats, dict(model, nu0=nu_face, points=points), surface)
        print(f"1D equilibrium + nu_p above {1e3 * above:g} mm: U = {bulk_p:.4f} m/s, largest |u - u_1D| / u* above "
              f"the zone {np.abs(u - u_p)[above_zone].max() / u_star:.3f}, u at the lowest bin {u_p[0]:.4f} m/s")


if __name__ == "__main__":
    main()
