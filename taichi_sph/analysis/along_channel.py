"""Along-channel output: the free surface, depth, discharge, Froude number and specific energy per column of x.

The channel is cut into columns of equal width along x (statistics.column_width). From one state of the fluid
(kind 0 only; walls and the inflow/outflow buffers are left out) each column gets

- its fluid volume per unit width V_c = sum m/rho and its flux sum (m/rho) u, each particle's share spread
  over the width dp it occupies (cloud in cell), so that a lattice whose spacing does not divide the column
  width still fills every column evenly;
- the depth h = V_c / width, the surface z_s = z_b + h (z_b the bed under the column, :func:`bed_height`)
  and, beside it, the top particle + dp/2 of the column (``surface_top``, what the mixing length takes);
- the discharge per unit width q = sum (m/rho) u / width and, from h and q, the depth-averaged velocity
  U = q/h, the Froude number Fr = U / sqrt(g_n h) and the specific energy E = h + U^2/(2 g_n), g_n the
  magnitude of the gravity component normal to the bed (:func:`hydraulics`).

The run's statistics (taichi_sph/statistics.py) sum the same per-column values in a Taichi kernel (the twin
of :func:`column_sums`; tests/test_along_channel.py checks that they agree) over every sample and average
h and q in time; U, Fr and E are then those of the averaged h and q, with 95% intervals by the jackknife over
the same batches as the profiles. Numpy only.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Callable

import numpy as np

#: Per-column datasets of /statistics/along and their units.
UNITS = {"x": "m", "bed": "m", "surface": "m", "surface_top": "m", "depth": "m", "depth_rms": "m",
         "discharge": "m^2/s", "velocity": "m/s", "froude": "-", "specific_energy": "m",
         "samples_per_column": "-", "occupancy": "-"}
#: The averages that carry a 95% half-width NAME_ci95 and jackknife replicas jackknife_NAME.
WITH_INTERVALS = ("depth", "surface", "discharge", "velocity", "froude", "specific_energy")
UNITS |= {f"{n}_ci95": UNITS[n] for n in WITH_INTERVALS} | {f"jackknife_{n}": UNITS[n] for n in WITH_INTERVALS}
#: Attributes of /statistics/along and their units.
SCALAR_UNITS = {"column_width": "m", "columns": "-", "g_normal": "m/s^2", "dp": "m", "samples": "-"}
#: The per-sample sums a run accumulates for each column (statistics.py keeps them in this order).
SUMS = ("count", "occupied", "depth", "depth_squared", "discharge", "surface_top")

Bed = Callable[[np.ndarray], np.ndarray] | np.ndarray | None


def bed_height(x, bed: Bed = None, datum: float = 0.0) -> np.ndarray:
    """The bed height z_b [m] at x [m]: the flat datum (domain.lower along z) where ``bed`` is None; ``bed(x)``
    for a callable; for an array of (x, z) points (a polyline, x increasing), linear between them and constant
    beyond its ends. The one place the along-channel output takes the bed from."""
    x = np.asarray(x, dtype=np.float64)
    if bed is None:
        return np.full_like(x, float(datum))
    if callable(bed):
        return np.broadcast_to(np.asarray(bed(x), dtype=np.float64), x.shape).copy()
    points = np.asarray(bed, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 2 or len(points) < 1 or np.any(np.diff(points[:, 0]) <= 0):
        raise ValueError("a bed polyline is an array of (x, z) points with x increasing")
    return np.interp(x, points[:, 0], points[:, 1])


def layout(lower: float, upper: float, width: float) -> tuple[int, float]:
    """(columns, width): as many whole columns of at least ``width`` as fit in [lower, upper]."""
    length = float(upper) - float(lower)
    n = max(1, int(math.floor(length / float(width) + 1e-9)))
    return n, length / n


def centres(lower: float, n: int, width: float) -> np.ndarray:
    """The x of each column's centre [m]."""
    return float(lower) + (np.arange(n) + 0.5) * width


def column_bed(lower: float, n: int, width: float, bed: Bed = None, datum: float = 0.0, points: int = 16) -> np.ndarray:
    """The bed height averaged over each column (midpoint rule over ``points`` points: exact for a bed linear
    across the column)."""
    offsets = (np.arange(points) + 0.5) / points
    x = float(lower) + (np.arange(n)[:, None] + offsets[None, :]) * width
    return bed_height(x, bed, datum).mean(axis=1)


def column_sums(x, z, u, volume, *, lower: float, width: float, n: int, dp: float, periodic: bool) -> dict:
    """Per column, from one state of the fluid (the arrays: its particles' x, z, streamwise velocity u and volume
    m/rho): "volume" sum m/rho and "flux" sum (m/rho) u, each particle spread over [x - dp/2, x + dp/2] and
    shared between the (at most two, width >= dp) columns that interval overlaps; "count", the particles
    whose centre lies in the column, and "top", the highest of them + dp/2 (-inf in an empty column). On a
    periodic axis the columns wrap around; otherwise what lies outside [lower, lower + n width) is dropped."""
    x, z, u, volume = (np.asarray(a, dtype=np.float64).reshape(-1) for a in (x, z, u, volume))
    left = (x - lower - 0.5 * dp) / width  # the particle's left edge, in columns
    first = np.floor(left).astype(np.int64)
    share = np.minimum(first + 1.0 - left, dp / width) / (dp / width)  # of its width inside column `first`
    out = {"volume": np.zeros(n), "flux": np.zeros(n), "count": np.zeros(n), "top": np.full(n, -np.inf)}
    for column, weight in ((first, share), (first + 1, 1.0 - share)):
        column, weight = _columns(column, weight, n, periodic)
        out["volume"] += np.bincount(column[0], weights=weight * volume[column[1]], minlength=n)
        out["flux"] += np.bincount(column[0], weights=weight * (volume * u)[column[1]], minlength=n)
    (centre, which), _ = _columns(np.floor((x - lower) / width).astype(np.int64), np.ones_like(x), n, periodic)
    out["count"] += np.bincount(centre, minlength=n)
    np.maximum.at(out["top"], centre, z[which] + 0.5 * dp)
    return out


def _columns(column, weight, n, periodic):
    """((column, particle index), weight) of the deposits that land in a column."""
    index = np.arange(len(column))
    if periodic:
        return (np.mod(column, n), index), weight
    inside = (column >= 0) & (column < n)
    return (column[inside], index[inside]), weight[inside]


def hydraulics(depth, discharge, g_normal: float) -> dict:
    """The depth-averaged velocity U = q/h, the Froude number Fr = U / sqrt(g h) and the specific energy
    E = h + U^2 / (2 g) of depth h [m] and discharge per unit width q [m^2/s] (Chow 1959, Open-Channel
    Hydraulics, secs. 1-3 and 3-2; g the gravity normal to the bed); NaN where h <= 0."""
    h = np.asarray(depth, dtype=np.float64)
    q = np.asarray(discharge, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        velocity = np.where(h > 0, q / h, np.nan)
        froude = velocity / np.sqrt(g_normal * np.where(h > 0, h, np.nan))
    return {"velocity": velocity, "froude": froude, "specific_energy": h + velocity ** 2 / (2.0 * g_normal)}


def per_sample(sums: dict, width: float) -> np.ndarray:
    """The rows of SUMS one sample adds, from :func:`column_sums` of its state."""
    # the depth from the column's fluid volume, not its top particle: a splash or a droplet moves it by its volume only
    depth = sums["volume"] / width
    occupied = sums["count"] > 0
    return np.stack([sums["count"], occupied.astype(np.float64), depth, depth ** 2, sums["flux"] / width,
                     np.where(occupied, sums["top"], 0.0)])


def averages(rows: np.ndarray, samples: int, bed: np.ndarray, g_normal: float) -> dict:
    """The time averages of ``samples`` samples from the sums of their SUMS ``rows`` over the columns: the depth
    and discharge averaged over every sample (an empty column adds h = q = 0), surface_top over the samples
    where the column held fluid; U, Fr and E of the averaged h and q."""
    s = dict(zip(SUMS, rows))
    depth, discharge = s["depth"] / samples, s["discharge"] / samples
    with np.errstate(divide="ignore", invalid="ignore"):
        top = np.where(s["occupied"] > 0, s["surface_top"] / s["occupied"], np.nan)
    out = {"bed": bed, "surface": bed + depth, "surface_top": top, "depth": depth,
           "depth_rms": np.sqrt(np.maximum(s["depth_squared"] / samples - depth ** 2, 0.0)), "discharge": discharge,
           "samples_per_column": s["count"], "occupancy": s["occupied"] / samples}
    return out | hydraulics(depth, discharge, g_normal)


def instantaneous(frame: dict, *, mass: float, lower: float, upper: float, width: float, dp: float, periodic: bool,
                  g_normal: float, bed: Bed = None, datum: float = 0.0, span: float = 1.0) -> dict:
    """The columns of one frame of run.h5 (position, velocity, density, kind): x, and the averages of that one
    state (:func:`averages` of a single sample). ``span``: a 3D domain's width along y (volumes per unit width)."""
    kind = np.asarray(frame["kind"]).reshape(-1) if "kind" in frame else np.zeros(len(frame["position"]), np.int8)
    fluid = kind == 0
    position = np.asarray(frame["position"], dtype=np.float64)[fluid]
    volume = mass / np.asarray(frame["density"], dtype=np.float64).reshape(-1)[fluid] / span
    u = np.asarray(frame["velocity"], dtype=np.float64)[fluid, 0] if "velocity" in frame else np.zeros(len(volume))
    n, width = layout(lower, upper, width)
    sums = column_sums(position[:, 0], position[:, -1], u, volume, lower=lower, width=width, n=n, dp=dp,
                       periodic=periodic)
    one = averages(per_sample(sums, width), 1, column_bed(lower, n, width, bed, datum), g_normal)
    return {"x": centres(lower, n, width)} | one


def last_window(h5, window: float, span: Callable[[float, float], tuple[float, float, float]],
                g_normal: float = 9.81, until: float | None = None) -> dict:
    """The depth along x in each frame of the last ``window`` seconds of a run with open boundaries (of the
    window ending at ``until``, if given), and the discharges per unit width its buffers created and removed
    over that window (mass over rho0). ``span(dp, length)`` gives the columns' (lower, upper, width). Returns
    config (the resolved case), end, times, x, depth and surface_top (frames x columns), q_in and q_out."""
    from ..io.run_file import open_run

    with open_run(h5) as run:
        config, mass, rho0, d = run.resolved_config, run.mass, run.rho0, run.diagnostics()
        dp, length = config["particles"]["spacing"], config["domain"]["upper"][0]
        lower, upper, width = span(dp, length)
        end = float(d["time"][-1]) if until is None else min(until, float(d["time"][-1]))
        states = [run.frame(i) for i in range(len(run)) if end - window - 1e-9 <= run.time(i) <= end + 1e-9]
    rows = [instantaneous(state, mass=mass, lower=lower, upper=upper, width=width, dp=dp, periodic=False,
                          g_normal=g_normal) for state in states]
    in_window = (d["time"] >= end - window) & (d["time"] <= end + 1e-9)
    elapsed = d["time"][in_window][-1] - d["time"][in_window][0]
    q_in, q_out = ((d[k][in_window][-1] - d[k][in_window][0]) / (rho0 * elapsed)
                   for k in ("created_mass", "removed_mass"))
    return {"config": config, "end": end, "times": np.array([float(s["time"]) for s in states]), "x": rows[-1]["x"],
            "depth": np.array([r["depth"] for r in rows]), "surface_top": np.array([r["surface_top"] for r in rows]),
            "q_in": q_in, "q_out": q_out}


def surface_line(x, surface, lower: float, upper: float, periodic: bool) -> tuple[np.ndarray, np.ndarray]:
    """The polyline through the columns' surface points, carried to the ends of the domain: on a periodic axis
    through the point halfway between the last column and the first, otherwise level with the end columns."""
    x, surface = np.asarray(x, float), np.asarray(surface, float)
    ends = (0.5 * (surface[0] + surface[-1]),) * 2 if periodic else (surface[0], surface[-1])
    return np.r_[lower, x, upper], np.r_[ends[0], surface, ends[1]]


def case_columns(config, derived, mass: float, span: float | None = None) -> dict:
    """The keywords of :func:`instantaneous` for a case about to run (config.Config, parameters.Derived, the
    particle mass): what :func:`run_columns` reads back from its run file. ``span``: the volume's width in 3D
    (default: the domain's)."""
    lower, upper = config.domain.lower, config.domain.upper
    return {"mass": mass, "lower": lower[0], "upper": upper[0], "dp": derived.dp,
            "periodic": config.periodic_flags()[0], "width": config.statistics.column_width or derived.support,
            "g_normal": abs(derived.gravity[-1]), "datum": lower[-1],
            "bed": np.asarray(config.bed.profile, dtype=float) if config.bed.profile is not None else None,
            "span": (upper[1] - lower[1] if span is None else span) if config.dim == 3 else 1.0}


def run_columns(run) -> dict:
    """For a :class:`taichi_sph.io.run_file.RunFile`: the keywords of :func:`instantaneous` (column width, bed,
    gravity) as the run's statistics used them, or from its resolved case where it has none (default width
    the kernel support 2h)."""
    along = run.along_statistics()
    axis = run.dimension - 1
    common = {"mass": run.mass, "lower": float(run.domain_lower[0]), "upper": float(run.domain_upper[0]), "dp": run.dp,
              "periodic": bool(run.periodic[0]), "datum": float(run.domain_lower[axis]),
              "span": float(run.domain_upper[1] - run.domain_lower[1]) if run.dimension == 3 else 1.0}
    if along is not None:
        a, s = along["columns"], along["scalars"]
        x, bed = a["x"], a["bed"]
        return common | {"width": float(s["column_width"]), "g_normal": float(s["g_normal"]),
                         "bed": np.column_stack([x, bed]) if len(x) > 1 else None,
                         "datum": float(bed[0]) if len(x) == 1 else common["datum"]}
    width = run.resolved_config.get("statistics", {}).get("column_width") or 2.0 * (run.h or run.dp)
    return common | {"width": float(width), "g_normal": abs(float(run.derived["gravity"][axis]))}


CSV_COLUMNS = ("x", "bed", "surface", "surface_top", "depth", "depth_rms", "discharge", "velocity", "froude",
               "specific_energy", "samples_per_column")


def write_csv(along: dict, path: Path) -> None:
    """The columns along x, each average followed by NAME_ci95 where the run has one."""
    a = along["columns"]
    columns = [n for c in CSV_COLUMNS for n in (c, f"{c}_ci95") if n in a]
    header = ",".join(columns) + "\n# units: x, bed, surface, surface_top, depth, depth_rms, specific_energy m; " \
             "discharge m^2/s (per unit width); velocity m/s; froude -; NAME_ci95: half-width of the 95% interval"
    np.savetxt(path, np.column_stack([a[c] for c in columns]), delimiter=",", header=header, comments="", fmt="%.6e")


def summary(along: dict) -> dict:
    """The means over the columns of depth, discharge, U, Fr and E, the spread of the depth (max - min) and the
    widest 95% half-width of the depth (NaN without intervals)."""
    a = along["columns"]
    half = a.get("depth_ci95", np.full(len(a["x"]), np.nan))
    return {"columns": len(a["x"]), "depth_m": float(np.nanmean(a["depth"])),
            "depth_ci95_max_m": float(np.nanmax(half)) if np.isfinite(half).any() else math.nan,
            "depth_spread_m": float(np.nanmax(a["depth"]) - np.nanmin(a["depth"])),
            "discharge_m2_s": float(np.nanmean(a["discharge"])), "velocity_m_s": float(np.nanmean(a["velocity"])),
            "froude": float(np.nanmean(a["froude"])), "specific_energy_m": float(np.nanmean(a["specific_energy"]))}


def plot(runs: list[dict], path: Path) -> None:
    """The surface over the bed, the depth, U, Fr and E against x, one panel each, the 95% intervals as error
    bars; ``runs``: statistics with an "along" entry (run_file.RunFile.statistics)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(5, 1, figsize=(9, 11), sharex=True, constrained_layout=True)
    colours = ["tab:blue", "tab:red", "tab:green", "tab:purple"]
    panels = (("surface", "z [m]", "free surface z_s = z_b + h over the bed z_b"), ("depth", "h [m]", "depth"),
              ("velocity", "U [m/s]", "depth-averaged velocity q / h"),
              ("froude", "Fr", "Froude number"), ("specific_energy", "E [m]", "specific energy h + U^2/(2 g)"))
    for k, stats in enumerate(runs):
        a, c = stats["along"]["columns"], colours[k % len(colours)]
        for ax, (name, label, title) in zip(axes, panels):
            err = a.get(f"{name}_ci95")
            ax.errorbar(a["x"], a[name], yerr=err, fmt="o-", ms=3, lw=1, color=c, elinewidth=0.8, capsize=1.5,
                        label=stats["name"])
            ax.set_ylabel(label)
            ax.set_title(title, fontsize=9)
        axes[0].plot(a["x"], a["bed"], "-", color="0.4", lw=1.5, label=f"{stats['name']}: bed z_b")
        axes[0].plot(a["x"], a["surface_top"], ":", color=c, lw=1, label=f"{stats['name']}: top particle + dp/2")
    axes[3].axhline(1.0, color="0.5", lw=0.8, ls="--")
    axes[-1].set_xlabel("x [m]")
    for ax in axes:
        ax.legend(fontsize=7, loc="best")
    fig.savefig(path, dpi=110)
    plt.close(fig)
