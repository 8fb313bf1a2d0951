"""Where a rough-bed channel run departs from the closure's own 1D equilibrium u_1D, term by term.

    python benchmarks/stress_budget.py RUN [RUN ...] [--every 1] [--csv FILE]

u_1D (taichi_sph.equilibrium) is the uniform flow of the closure alone: the mixing-length (or Smagorinsky) stress
and the laminar viscosity carry all of g_x (H - z) less the drag above z, and the drag is the law's -D f u^2 with
the zone filled with water at rho0. A run carries some of that stress by other means and feels a drag that is not
quite the law's. Each is measured in the run's statistics (run.h5 /statistics), and each is given to the same 1D
solve in turn, cumulatively (after u_1D itself), so that the closure answers the run's own measured stresses:

1. resolved: the resolved Reynolds stress -<u'w'> (the particles' own velocity fluctuations) is carried by the
   flow, not the closure (extra_stress);
2. + pressure: so is the stress that the pressure's pair forces carry across each height (pressure_pair_stress,
   docs/channel.md#what-carries-the-stress), which a continuum's pressure does not;
3. + drag as measured: the drag law is scaled in each bin of the zone by n(z) a_drag(z) / a_law(z), the run's
   measured drag per particle over the law's -D f u|u| on the run's mean u, times n(z), the particles' number
   density in the bin over the column's mean (fewer particles in the zone take less drag per unit volume;
   velocity fluctuations add <u'^2> to <u|u|>); gravity per unit volume is scaled by n(z) too. The scaled law
   still acts on the 1D solution's own u, as the drag acts on the particles' (a drag held fixed would leave
   the zone's velocity undetermined below z0, where the closure has no mixing length).

What is left between the last solution and the run is the closure's own stress as the run computes it against
the continuum closure on the same forces, and the bins' aliasing of particle rows. The script prints one part of
the first: the momentum the viscous and SPS pair forces actually move across each bin top (pair_stress -
pressure_pair_stress, less the walls' friction) against the closure's formula for it, model_stress +
viscous_stress (nu_t du/dz + nu0 du/dz from each particle's own du/dz, averaged over the bin and taken at the
bin top): where the operator moves less than its formula says, the run needs a steeper du/dz to carry the same
stress. (The formula averages each particle's |du/dz| du/dz, which exceeds the mean gradient's square where the
gradient fluctuates, so the ratio is not given to the 1D solve as a further term.)

Step 3 reads the number density bin by bin. Where the particles sit in rows about a spacing apart (shifting
leaves them so), a bin holds one row or two, and its count says where the rows fall, not how dense the water
is: the script says so when the bins above the zone differ by more than a factor ALIASED in their count.

Departures are / u*, u* = sqrt(g_x H), over the bins wholly above the roughness zone, as channel.checks reads
equilibrium_max_deviation; each solution is averaged over the bins as channel.bin_averaged_equilibrium does.
"""
from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from taichi_sph.analysis import channel  # noqa: E402
from taichi_sph.io.run_file import open_run  # noqa: E402
from taichi_sph.physics.bed_drag import drag_factor, zone_fraction  # noqa: E402

ALIASED = 1.3  # largest over smallest number density of the bins above the zone: rows aliased by the bins
STEPS = ("u_1D", "resolved", "+ pressure", "+ drag as measured")


def _profile(z: np.ndarray, values: np.ndarray, depth: float):
    """A callable z -> values interpolated linearly at the points ``z`` (bin centres or tops), 0 at the bed and
    at the depth, so that a stress carried by other means vanishes where the column ends."""
    ok = np.isfinite(values) & (z > 0.0) & (z < depth)
    zz = np.concatenate([[0.0], z[ok], [depth]])
    vv = np.concatenate([[0.0], values[ok], [0.0]])
    return lambda x: np.interp(x, zz, vv)


def budget(run: Path) -> dict:
    """The run's profile, the four 1D solutions of the module docstring and the measured stresses, on its bins."""
    stats = channel.load_statistics(run)
    model = channel.closure_model(run)
    with open_run(run) as f:
        rho0 = float(f.resolved_config["fluid"]["density"])
    p, s = stats["profiles"], stats["scalars"]
    z, depth, rd = p["z"], s["depth"], s["zone_thickness"]
    width = z[1] - z[0]
    u_star2 = s["g_x"] * depth
    surface = channel.closure_surface(stats)
    top = z + 0.5 * width
    count = np.nan_to_num(p["samples_per_bin"])
    density = count / count.sum() * depth / width  # the number density over the column's mean
    reynolds = _profile(z, p["reynolds_stress"], depth)
    pressure = _profile(top, p["pressure_pair_stress"], depth)
    both = lambda x: reynolds(x) + pressure(x)  # noqa: E731
    # the law's drag on the run's own mean velocity (bin-averaged zone fraction) against the measured one per
    # particle; per unit volume the measured drag and gravity both scale with the number density n
    f_bin = zone_fraction(channel.bin_heights(z, depth), rd, model["dp"]).mean(axis=1)
    law = -drag_factor(model["drag_coefficient"], model["sphere_diameter"], model["dp"]) * f_bin * p["u"] * np.abs(p["u"])
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where((law != 0) & np.isfinite(p["drag_acceleration"]), p["drag_acceleration"] / law, np.nan)
    in_zone = np.isfinite(ratio)
    scale = lambda x: np.interp(x, z[in_zone], (density * ratio)[in_zone])  # noqa: E731
    lighter = lambda x: np.interp(x, z, np.where(count > 0, density - 1.0, 0.0)) * s["g_x"]  # noqa: E731
    wall = s["wall_friction"] / rho0  # Pa -> m^2/s^2
    flux = p["pair_stress"] - p["pressure_pair_stress"] + wall  # the viscous and SPS pairs' stress at bin tops
    formula = np.interp(top, z, p["model_stress"] + p["viscous_stress"])
    solutions = {
        "u_1D": channel.bin_averaged_equilibrium(stats, model, surface)[0],
        "resolved": channel.bin_averaged_equilibrium(stats, model | {"extra_stress": reynolds}, surface)[0],
        "+ pressure": channel.bin_averaged_equilibrium(stats, model | {"extra_stress": both}, surface)[0],
        "+ drag as measured": channel.bin_averaged_equilibrium(
            stats, model | {"extra_stress": both, "extra_acceleration": lighter, "drag_scale": scale}, surface)[0],
    }
    above = channel.bins_above_zone(z, rd, depth) & np.isfinite(p["u"]) & (count > 0)
    u = np.nan_to_num(p["u"])
    weighted = float((density * f_bin * u ** 2).sum() / (f_bin * u ** 2).sum())  # where the drag acts, weighted by u^2
    zone_top = int(np.flatnonzero(top >= rd - 1e-9)[0])
    outer = above & (z < 0.8 * depth)
    spread = density[outer & (count > 0)]
    return {"outer_density_range": (float(spread.min()), float(spread.max())), "zone_density_drag_weighted": weighted, "flux_vs_formula_zone_top": float(flux[zone_top] / formula[zone_top]),
            "flux_vs_formula_outer": float(np.median(flux[outer] / formula[outer])), "zone_top_mm": float(top[zone_top] * 1e3),
            "run": str(run), "z": z, "above": above, "u": p["u"], "u_star": math.sqrt(u_star2), "u_star2": u_star2,
            "solutions": solutions, "density": density, "drag_measured": p["drag_acceleration"], "drag_law": law,
            "reynolds": p["reynolds_stress"], "pressure": p["pressure_pair_stress"], "flux": flux,
            "formula": formula, "depth": depth, "zone": rd, "bulk": s["bulk_velocity"]}


def report(b: dict, every: int = 1) -> list[dict]:
    """Print the run's table and summary; return its rows."""
    z, us, us2, above = b["z"], b["u_star"], b["u_star2"], b["above"]
    print(f"\n{b['run']}: depth {b['depth'] * 1e3:.2f} mm, zone {b['zone'] * 1e3:g} mm, U {b['bulk']:.4f} m/s, "
          f"u* {us:.4f} m/s")
    print("| z [mm] | n / n_mean | drag measured / law | -<u'w'> | pressure pairs | viscous + SPS pairs | formula "
          "| " + " | ".join(f"u - ({k}) [u*]" for k in STEPS) + " |")
    print("|" + "---|" * (7 + len(STEPS)))
    rows = []
    for i in range(len(z)):
        if not np.isfinite(b["u"][i]) or z[i] > b["depth"]:
            continue
        gaps = [(b["u"][i] - b["solutions"][k][i]) / us for k in STEPS]
        ratio = b["drag_measured"][i] / b["drag_law"][i] if b["drag_law"][i] else math.nan
        row = {"z_mm": z[i] * 1e3, "above_zone": bool(above[i]), "density": b["density"][i], "drag_ratio": ratio,
               "reynolds_u_star2": b["reynolds"][i] / us2, "pressure_u_star2": b["pressure"][i] / us2,
               "flux_u_star2": b["flux"][i] / us2, "formula_u_star2": b["formula"][i] / us2}
        row |= {f"gap {k}": g for k, g in zip(STEPS, gaps)}
        rows.append(row)
        if i % every == 0:
            print(f"| {z[i] * 1e3:.1f}{'' if above[i] else ' (zone)'} | {b['density'][i]:.3f} | "
                  + (f"{ratio:.3f}" if np.isfinite(ratio) else "-")
                  + f" | {row['reynolds_u_star2']:.3f} | {row['pressure_u_star2']:.3f} | {row['flux_u_star2']:.3f} | "
                  f"{row['formula_u_star2']:.3f} | " + " | ".join(f"{g:+.3f}" for g in gaps) + " |")
    print(f"\nnumber density in the zone where the drag acts (weighted by f u^2), over the column's mean: "
          f"{b['zone_density_drag_weighted']:.3f}")
    print(f"viscous + SPS pairs' stress / the formula's: {b['flux_vs_formula_zone_top']:.3f} at the zone top "
          f"({b['zone_top_mm']:g} mm), median {b['flux_vs_formula_outer']:.3f} above it (to 0.8 H)")
    low, high = b["outer_density_range"]
    print(f"number density per bin above the zone (to 0.8 H): {low:.3f} to {high:.3f} of the mean"
          + ("; the particles sit in rows that the bins alias, so the drag step reads aliased bins"
             if high / low > ALIASED else ""))
    print("above the zone, largest / rms |u - solution| [u*]:")
    for k in STEPS:
        gap = (b["u"] - b["solutions"][k])[above] / us
        print(f"  {k:20s} {np.abs(gap).max():.3f} / {np.sqrt(np.mean(gap ** 2)):.3f}")
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", type=Path, help="channel run folders (or run.h5) with statistics")
    ap.add_argument("--every", type=int, default=1, help="print every k-th bin (default all)")
    ap.add_argument("--csv", type=Path, default=None, help="write every bin of every run to this CSV file")
    args = ap.parse_args(argv)
    rows = []
    for run in args.runs:
        try:
            b = budget(run)
        except (OSError, KeyError) as error:
            print(f"stress_budget.py: {run}: {error}", file=sys.stderr)
            return 2
        rows += [{"run": str(run)} | r for r in report(b, args.every)]
    if args.csv:
        with open(args.csv, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
