"""Open-channel analysis: profiles from a run's /statistics, the rough-bed log law, and the checks of the
reference study (force balance, linear total stress, the log-law slope against the one the closure implies,
the mean profile against the closure's own 1D equilibrium, share of the modelled stress)."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..io.run_file import open_run
from ..physics.turbulence import log_law, mixing_length  # the solver's formulas, once (numpy twins)


def load_statistics(run: str | Path) -> dict:
    """{"name", "profiles": {name: array}, "scalars": {name: value}, "units"} from a run folder or run.h5;
    RunFileError where it has no /statistics."""
    with open_run(run) as f:
        return f.statistics()


def closure_model(run: str | Path) -> dict:
    """The run's 1D channel model as keywords of :func:`taichi_sph.equilibrium.equilibrium_profile` (all but
    z, depth and surface, which :func:`checks` takes from the run's statistics), from its resolved case."""
    with open_run(run) as f:
        c, dp, gravity = f.resolved_config, f.dp, f.derived["gravity"]
    t, drag = c["turbulence"], c["bed_drag"]
    return {"g_x": float(gravity[0]), "nu0": float(c["fluid"]["viscosity"]), "model": t["model"],
            "kappa": float(t["kappa"]), "z0": float(t["z0"]),
            "smagorinsky_length": float(t["smagorinsky_constant"]) * float(t["filter_width"] or dp),
            "drag_coefficient": float(drag["drag_coefficient"]) if drag["enabled"] else 0.0,
            "zone_thickness": float(drag["zone_thickness"]), "sphere_diameter": float(drag["sphere_diameter"]),
            "dp": dp}


def closure_start(run: str | Path) -> float | str | None:
    """How the run started, for :func:`checks`' comparison with the closure's own spin-up: the streamwise
    velocity [m/s] of a uniform start (fluid.initial_profile = "uniform", every fluid block at it; 0 from rest),
    "equilibrium" for a start on the closure's 1D equilibrium, None for any other start."""
    with open_run(run) as f:
        c = f.resolved_config
    fluid = c["fluid"]
    if fluid["initial_profile"] == "equilibrium":
        return "equilibrium"
    if fluid["initial_profile"] != "uniform":
        return None
    speeds = {float((block.get("velocity") or fluid["initial_velocity"] or [0.0])[0]) for block in c["fluid_blocks"]}
    return speeds.pop() if len(speeds) == 1 else None


def closure_kappa(kappa: float, depth: float, z0: float) -> float:
    """The kappa a log-law fit u = (u*/kappa_fit) ln(z - z0) + C must find in the closure's own uniform flow.

    Above the roughness zone the shear stress falls linearly, tau = u*^2 (H - z)/H (u*^2 = g S0 H), and the
    modelled stress carries it all (viscosity neglected): l_m^2 (du/dz)^2 = tau with the Nezu & Rodi
    l_m = kappa zeta sqrt(1 - zeta/D), zeta = z - z0, D = z_s - z0. With the surface at the depth (z_s = H),
    H - z = D - zeta, so

        du/dz = u* sqrt((D - zeta)/H) / (kappa zeta sqrt((D - zeta)/D)) = (u*/kappa) sqrt(D/H) / zeta,

    an exact log law in zeta (displacement height z0) at every height, with slope u*/kappa_fit:

        kappa_fit = kappa sqrt(H/(H - z0))          (0.441 for H = 50 mm, z0 = 6.7 mm, kappa = 0.41).

    A fitted slope equal to this confirms only that the closure is coded as written; the slope of the SPH run
    against the one the closure implies (:func:`checks`) tests the solver's transport of that stress.
    """
    return kappa * math.sqrt(depth / (depth - z0))


def fit_log_law(z: np.ndarray, u: np.ndarray, u_star: float, displacement: float | None = None) -> dict:
    """Least-squares fit of u = (u*/kappa) ln(z - d) + B: {"kappa", "displacement", "intercept", "rms"} (rms
    / u*). With ``displacement`` given it is the 2-parameter fit of slope and intercept; without, d is free
    too (3 parameters: the linear fit at each d, d found by golden-section search in [0, min z), and
    "at_bound" says whether it stopped at an end of that range). NaN entries where fewer than 3 points."""
    z, u = np.asarray(z, float), np.asarray(u, float)
    nan = {"kappa": math.nan, "displacement": math.nan, "intercept": math.nan, "rms": math.nan, "at_bound": False}
    if len(z) < 3 or (displacement is None and len(z) < 4):
        return nan

    def linear(d):
        x = np.log(z - d)
        slope, intercept = np.polyfit(x, u, 1)
        return slope, intercept, float(np.sqrt(np.mean((slope * x + intercept - u) ** 2)))

    at_bound = False
    if displacement is None:
        lo, hi = 0.0, float(z.min()) * (1.0 - 1e-6)
        ratio = (math.sqrt(5.0) - 1.0) / 2.0
        a, b = hi - ratio * (hi - lo), lo + ratio * (hi - lo)
        fa, fb = linear(a)[2], linear(b)[2]
        for _ in range(80):
            if fa < fb:
                hi, b, fb = b, a, fa
                a = hi - ratio * (hi - lo)
                fa = linear(a)[2]
            else:
                lo, a, fa = a, b, fb
                b = lo + ratio * (hi - lo)
                fb = linear(b)[2]
        displacement = 0.5 * (lo + hi)
        at_bound = displacement < 1e-3 * float(z.min()) or displacement > 0.999 * float(z.min())
    slope, intercept, rms = linear(displacement)
    return {"kappa": u_star / slope if slope > 0 else math.nan, "displacement": float(displacement),
            "intercept": float(intercept), "rms": rms / u_star, "at_bound": at_bound}


def closure_surface(stats: dict) -> float:
    """The free surface z_s the run's mixing length saw, from its averaged l_m(z) (solving the Nezu & Rodi
    l_m for z_s in each bin of the outer flow, median over them); the depth where it has no mixing length.
    The solver takes z_s per column as the top particle + dp/2, so it lies a little above the depth H
    (1.1-1.3 mm at dp = 2 mm in cases/studies/nichols_start.toml)."""
    p, s = stats["profiles"], stats["scalars"]
    z, depth, kappa, z0 = p["z"], s["depth"], s["kappa"], s["z0"]
    if s.get("turbulence") != "mixing_length":
        return depth
    zeta = z - z0
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio2 = (p["mixing_length"] / (kappa * zeta)) ** 2
        surface = z0 + zeta / (1.0 - ratio2)
    use = (z > s["zone_thickness"]) & (z < 0.8 * depth) & (zeta > 0) & (ratio2 > 0) & (ratio2 < 1) & np.isfinite(surface)
    return float(np.median(surface[use])) if use.any() else depth


def bins_above_zone(z: np.ndarray, zone_thickness: float, depth: float) -> np.ndarray:
    """The bins (centres ``z``, evenly spaced) wholly above the drag zone and wholly below the depth."""
    width = z[1] - z[0]
    return (z - 0.5 * width >= zone_thickness - 1e-9) & (z + 0.5 * width <= depth + 1e-9)


def bin_heights(z: np.ndarray, depth: float, samples: int = 21) -> np.ndarray:
    """``samples`` heights evenly through each bin (centres ``z``), clipped to the column (0, depth): one row
    per bin, to average a function of z over each bin as the particles sample it."""
    width = z[1] - z[0]
    offsets = (np.arange(samples) + 0.5) / samples - 0.5
    return np.clip(z[:, None] + width * offsets[None, :], 0.0, depth)


def bin_averaged(stats: dict, profile, samples: int = 21) -> tuple[np.ndarray, float]:
    """A profile (a callable of the heights z, m above the bed datum) averaged over each height bin of the
    statistics as the run's particles sample it, and its mean over 0 < z < H. Where the run stored where its
    samples sat in each bin (sample_height, their mean height, and sample_height_rms), the average is the
    two-point rule at mean -+ rms, exact for a profile quadratic over the bin whatever the samples'
    distribution (rows that alias the bins sample them unevenly; for samples spread evenly it is the two-point
    Gauss rule); otherwise ``samples`` heights spread evenly through the bin."""
    p, depth = stats["profiles"], stats["scalars"]["depth"]
    z = p["z"]
    heights = bin_heights(z, depth, samples)
    mean, rms = (np.asarray(p.get(k, np.full(z.shape, np.nan)), dtype=float) for k in ("sample_height", "sample_height_rms"))
    two = np.clip(np.stack([mean - rms, mean + rms], axis=1), 0.0, depth)  # NaN where the run has none
    column = (np.arange(2000) + 0.5) * depth / 2000  # midpoints: the mean over the depth
    u = profile(np.concatenate([heights.ravel(), np.nan_to_num(two.ravel()), column]))
    n, m = heights.size, two.size
    even = u[:n].reshape(heights.shape).mean(axis=1)
    sampled = np.isfinite(two).all(axis=1)
    return np.where(sampled, u[n:n + m].reshape(two.shape).mean(axis=1), even), float(u[n + m:].mean())


def bin_averaged_equilibrium(stats: dict, model: dict, surface: float | None = None,
                             samples: int = 21) -> tuple[np.ndarray, float]:
    """The closure's 1D equilibrium (equilibrium.equilibrium_profile with the run's depth, z_s and model),
    averaged over each height bin as the run's particles sample it (:func:`bin_averaged`), and its bulk
    velocity (mean over 0 < z < H)."""
    from ..equilibrium import equilibrium_profile

    depth = stats["scalars"]["depth"]
    return bin_averaged(stats, lambda x: equilibrium_profile(x, depth=depth, surface=surface, **model), samples)


def checks(stats: dict, model: dict | None = None, start: float | str | None = None) -> dict:
    """The measured quantities of one channel run, and what each tests.

    model: the run's 1D model (:func:`closure_model`); without it the comparisons with the closure's own
    equilibrium are NaN. start: how the run started (:func:`closure_start`); without it the comparisons with
    the closure's own spin-up are NaN. u* = sqrt(g_x H), H the fluid volume per bed length. The fits and comparisons use
    the outer flow above the roughness zone; "above the zone" below means the bins wholly above it.

    - force_balance, (drag + wall friction) / (rho g S0 H): momentum conservation and a steady state; any
      solver with conservative pair forces reaches 1 once steady, whatever its velocity profile.
    - total_stress_max_deviation, |model + resolved + viscous stress - g S0 (H - z)| / u*^2: that the stress
      the solver computes is the one that carries the momentum (the flux the pair forces actually exchange).
    - kappa_fit (2 parameters, d = z0) and kappa_fit_free_d (3 parameters, d free): the log-law slope. The
      closure implies kappa_closure = kappa sqrt(H/(H - z0)) (:func:`closure_kappa`), so kappa_fit near 0.41
      tests only the closure as coded. kappa_fit_vs_closure divides by the same fit of the 1D equilibrium
      (which includes viscosity and z_s != H): it tests the SPH stress divergence in the outer flow (twice
      the eddy viscosity gives a slope 1/sqrt(2) as steep).
    - equilibrium_max_deviation / equilibrium_rms_deviation, max and rms over the bins above the zone of
      |u_SPH - u_1D| / u*, u_1D the exact uniform-flow solution of the same equations (drag + mixing length +
      viscosity, taichi_sph.equilibrium) averaged over the bins: the whole solver (operators, drag, walls,
      zone) against its own continuum model; requirement 0.05 u*. It needs a run that did not start on u_1D
      (fluid.initial_profile = "uniform"), or one long past its start, to mean more than "it stayed there".
      The SPH bin means are compared with bin averages of u_1D taken where the particles sat in each bin
      (:func:`bin_averaged`: at their mean height -+ its rms, which the statistics store; a run without them
      is taken to sample each bin evenly in z). sampling_nonuniformity (std / mean of the sample counts of
      those bins) is a few % in a disordered steady run and large where the particles sit in rows.
    - closure_window_deviation: the same 1D model started as the run was (from rest, or at a uniform speed),
      averaged over the run's averaging window, against its own equilibrium (max over the bins above the zone,
      / u*; equilibrium.spin_up_profile; 0 for a run started on u_1D). It tests nothing in the solver: it says
      whether the window is late enough for the equilibrium comparison to mean anything. A run averaged while
      the closure itself is still this far from steady cannot come closer to u_1D than this by being right.
      transient_max_deviation / transient_rms_deviation: the run against that window mean of the closure's
      own spin-up, the whole solver against its continuum model in the same unsteady flow.
    - log_law_rms_deviation, rms |u - rough-bed log law (ks, C = 8.5)| / u*: the tuning of z0, not the solver.
    - pair_stress_zone_top and pressure_stress_zone_top, / u*^2: the stress that all the pair forces, and the
      pressure's alone, carry across the top of the roughness zone (the first bin top at or above Rd,
      zone_top_m), measured as the streamwise momentum they add to the fluid below it;
      pressure_stress_max_above: the largest |pressure pair stress| / u*^2 at the bin tops above the zone. In a
      continuum the pressure carries no shear stress: what it carries here is a numerical stress of the
      particles' disorder, which none of the closure's terms (model, resolved, viscous) contains
      (docs/channel.md#what-carries-the-stress).

    Where the statistics carry u_ci95 (the half-width of the 95% interval of u per bin), its value / u* at the
    worst bin is equilibrium_deviation_uncertainty; analysis.uncertainty.replica_intervals(stats,
    lambda s: checks(s, model)) gives every check's interval (one 1D solve per replica, about 1 s each).
    """
    p, s = stats["profiles"], stats["scalars"]
    z, depth, rd = p["z"], s["depth"], s["zone_thickness"]
    width = z[1] - z[0]
    u_star2 = s["g_x"] * depth  # u*^2 = g sin(theta) H
    u_star = math.sqrt(u_star2)
    total_linear = s["g_x"] * (depth - z)
    above = (z > rd + 0.5 * width) & (z < depth - 3 * width) & np.isfinite(p["total_stress"])
    deviation = np.abs(p["total_stress"][above] - total_linear[above]) / u_star2
    # the log-law fits over the outer part of the zone-free flow
    fit = (z > rd + 2 * width) & (z < 0.8 * depth) & np.isfinite(p["u"]) & (z > s["z0"])
    two = fit_log_law(z[fit], p["u"][fit], u_star, displacement=s["z0"])
    three = fit_log_law(z[fit], p["u"][fit], u_star)
    mid = int(np.argmin(np.abs(z - 0.5 * depth)))
    total_mid = p["total_stress"][mid]
    u_ref = log_law(z[fit], u_star, s["kappa"], s["z0"], s["roughness"], s["log_law_constant"])
    out = {
        "depth_m": depth,
        "bulk_velocity_m_s": s["bulk_velocity"],
        "friction_velocity_m_s": u_star,
        "force_balance": (s["bed_shear_drag"] + s["wall_friction"]) / s["body_force"],
        "drag_share": s["bed_shear_drag"] / s["body_force"],
        "total_stress_max_deviation": float(deviation.max()) if deviation.size else float("nan"),
        "kappa_fit": two["kappa"],
        "kappa_closure": closure_kappa(s["kappa"], depth, s["z0"]) if s.get("turbulence") == "mixing_length" else math.nan,
        "kappa_fit_free_d": three["kappa"],
        "displacement_fit_m": three["displacement"],
        "displacement_fit_at_bound": int(three["at_bound"]),  # 1: the best d is an end of [0, lowest fitted z)
        "model_stress_share_mid": float(p["model_stress"][mid] / total_mid) if total_mid else float("nan"),
        # the modelled stress against the stress the flow must carry in uniform flow, g S0 (H - z)
        "model_stress_vs_required_mid": float(p["model_stress"][mid] / total_linear[mid]),
        "reynolds_stress_share_mid": float(p["reynolds_stress"][mid] / total_mid) if total_mid else float("nan"),
        "log_law_rms_deviation": float(np.sqrt(np.mean((p["u"][fit] - u_ref) ** 2)) / u_star) if fit.any() else float("nan"),
    } | pair_stress_checks(p, rd, depth, u_star2)
    closure = dict.fromkeys(("surface_closure_m", "kappa_fit_equilibrium", "kappa_fit_vs_closure",
                             "kappa_fit_free_d_equilibrium", "displacement_fit_equilibrium_m",
                             "equilibrium_max_deviation", "equilibrium_rms_deviation",
                             "equilibrium_deviation_uncertainty", "bulk_velocity_equilibrium_m_s",
                             "sampling_nonuniformity", "closure_window_deviation", "transient_max_deviation",
                             "transient_rms_deviation"), math.nan)
    if model is not None:
        surface = closure_surface(stats)
        u_eq, bulk_eq = bin_averaged_equilibrium(stats, model, surface)
        # bins wholly above the drag zone and wholly below the depth, with samples
        zone_free = bins_above_zone(z, rd, depth) & np.isfinite(p["u"]) & (p["samples_per_bin"] > 0)
        gap = np.abs(p["u"] - u_eq) / u_star
        eq_two = fit_log_law(z[fit], u_eq[fit], u_star, displacement=s["z0"])
        eq_three = fit_log_law(z[fit], u_eq[fit], u_star)
        closure |= {
            "surface_closure_m": surface,
            "kappa_fit_equilibrium": eq_two["kappa"],
            "kappa_fit_vs_closure": two["kappa"] / eq_two["kappa"],
            "kappa_fit_free_d_equilibrium": eq_three["kappa"],
            "displacement_fit_equilibrium_m": eq_three["displacement"],
            "equilibrium_max_deviation": float(gap[zone_free].max()) if zone_free.any() else math.nan,
            "equilibrium_rms_deviation": float(np.sqrt(np.mean(gap[zone_free] ** 2))) if zone_free.any() else math.nan,
            "bulk_velocity_equilibrium_m_s": bulk_eq,
            "sampling_nonuniformity": float(np.std(p["samples_per_bin"][zone_free]) / np.mean(p["samples_per_bin"][zone_free]))
            if zone_free.any() else math.nan,
        }
        window = (s["start_time"], float(p["sample_time"][-1])) if len(p.get("sample_time", ())) else None
        if start is not None and window is not None and zone_free.any():
            if start == "equilibrium":
                u_spin = u_eq
            else:
                from ..equilibrium import spin_up_profile

                u_spin = bin_averaged(stats, lambda x: spin_up_profile(x, *window, depth=depth, surface=surface,
                                                                      initial_velocity=float(start), **model))[0]
            transient = np.abs(p["u"] - u_spin)[zone_free] / u_star
            closure |= {"closure_window_deviation": float(np.abs(u_spin - u_eq)[zone_free].max() / u_star),
                        "transient_max_deviation": float(transient.max()),
                        "transient_rms_deviation": float(np.sqrt(np.mean(transient ** 2)))}
        if "u_ci95" in p and zone_free.any():
            worst = np.flatnonzero(zone_free)[np.argmax(gap[zone_free])]
            closure["equilibrium_deviation_uncertainty"] = float(p["u_ci95"][worst] / u_star)
    return out | closure | {"samples": s["samples"], "averaging_start_s": s["start_time"]}


def pair_stress_checks(p: dict, rd: float, depth: float, u_star2: float) -> dict:
    """pair_stress_zone_top, pressure_stress_zone_top, pressure_stress_max_above (/ u*^2; see :func:`checks`);
    NaN for a run whose statistics predate the pair stresses."""
    names = ("pair_stress_zone_top", "pressure_stress_zone_top", "pressure_stress_max_above", "zone_top_m")
    if "pressure_pair_stress" not in p:
        return dict.fromkeys(names, math.nan)
    z = p["z"]
    top = z + 0.5 * (z[1] - z[0])  # where the pair stresses are measured
    k = int(np.argmax(top >= rd - 1e-9))  # the first bin top at or above the zone's
    above = (top > rd + 1e-9) & (top < depth) & np.isfinite(p["pressure_pair_stress"])
    return dict(zip(names, (float(p["pair_stress"][k] / u_star2), float(p["pressure_pair_stress"][k] / u_star2),
                            float(np.abs(p["pressure_pair_stress"][above]).max() / u_star2) if above.any() else math.nan,
                            float(top[k]))))


CSV_COLUMNS = ("z", "u", "w", "u_rms", "w_rms", "reynolds_stress", "model_stress", "viscous_stress", "total_stress",
               "eddy_viscosity", "mixing_length", "drag_acceleration", "pair_stress", "pressure_pair_stress",
               "samples_per_bin")


def write_checks(rows: list[dict], path: Path) -> None:
    """One CSV row of checks per run; the header is every key in the order the rows first name it, and a run
    without a key leaves its field empty (e.g. a Smagorinsky run has no closure kappa)."""
    keys = list(dict.fromkeys(k for r in rows for k in r))

    def text(value) -> str:
        return f"{value:.6g}" if isinstance(value, float) else "" if value is None else str(value)

    with open(path, "w") as f:
        f.write(",".join(keys) + "\n")
        for r in rows:
            f.write(",".join(text(r.get(k)) for k in keys) + "\n")


def spin_up_time(run: str | Path, tolerance: float = 0.01) -> float:
    """Time [s] after which a channel run's bulk velocity (per step, /diagnostics) stays within ``tolerance``
    of its mean over the averaging window; NaN where it is outside at the last step, RunFileError where the
    run has no statistics."""
    with open_run(run) as f:
        d, s = f.diagnostics(), f.statistics()["scalars"]
    time, bulk = d["time"], d["bulk_velocity"]
    target = s["bulk_velocity"]
    outside = np.flatnonzero(np.abs(bulk - target) > tolerance * abs(target))
    if len(outside) == 0:
        return float(time[0])
    return float(time[outside[-1] + 1]) if outside[-1] + 1 < len(time) else math.nan


def write_csv(stats: dict, path: Path) -> None:
    """The profiles over z, each followed by NAME_ci95 (the half-width of its 95% interval) where the run has one."""
    p = stats["profiles"]
    keep = p["samples_per_bin"] > 0
    columns = [n for c in CSV_COLUMNS for n in (c, f"{c}_ci95") if n in p]
    data = np.column_stack([p[c][keep] for c in columns])
    header = ",".join(columns) + "\n# units: z m; u, w, u_rms, w_rms m/s; stresses m^2/s^2 (kinematic); " \
             "eddy_viscosity m^2/s; mixing_length m; drag_acceleration m/s^2; pair_stress, pressure_pair_stress: at " \
             "z + bin/2; NAME_ci95: half-width of the 95% " \
             "interval of NAME, in its unit"
    np.savetxt(path, data, delimiter=",", header=header, comments="", fmt="%.6e")


def plot(runs: list[dict], path: Path) -> None:
    """Velocity against the log law, stresses against g S0 (H - z), mixing length against Nezu & Rodi; the 95%
    intervals (where the run has them) as error bars on u and shaded bands on the stresses."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 4.6), constrained_layout=True)
    colours = ["tab:blue", "tab:red", "tab:green", "tab:purple"]
    for k, stats in enumerate(runs):
        p, s, c = stats["profiles"], stats["scalars"], colours[k % len(colours)]
        keep = p["samples_per_bin"] > 0
        z, depth = p["z"][keep], s["depth"]
        u_star = math.sqrt(s["g_x"] * depth)
        label = f"{stats['name']} ({s['turbulence']})"
        if "u_ci95" in p:  # 95% intervals: error bars on u, shaded bands on the stresses
            axes[0].errorbar(p["u"][keep] / u_star, z / depth, xerr=p["u_ci95"][keep] / u_star, fmt="o", ms=3,
                             color=c, elinewidth=0.8, capsize=1.5,
                             label=f"{label}, U = {s['bulk_velocity']:.4f} +- {s['bulk_velocity_ci95']:.4f} m/s")
            for name in ("total_stress", "model_stress", "reynolds_stress"):
                axes[1].fill_betweenx(z / depth, (p[name][keep] - p[f"{name}_ci95"][keep]) / u_star ** 2,
                                      (p[name][keep] + p[f"{name}_ci95"][keep]) / u_star ** 2, color=c, alpha=0.2, lw=0)
        else:
            axes[0].plot(p["u"][keep] / u_star, z / depth, "o", ms=3, color=c, label=label)
        axes[1].plot(p["total_stress"][keep] / u_star ** 2, z / depth, "-", color=c, label=f"{label}: total")
        axes[1].plot(p["model_stress"][keep] / u_star ** 2, z / depth, "--", color=c, label="model nu_t du/dz")
        axes[1].plot(p["reynolds_stress"][keep] / u_star ** 2, z / depth, ":", color=c, label="resolved -<u'w'>")
        if s["turbulence"] == "mixing_length":
            axes[2].plot(p["mixing_length"][keep] / depth, z / depth, "o", ms=3, color=c, label=label)
        axes[2].plot(p["eddy_viscosity"][keep] / (u_star * depth), z / depth, "-",
                     color=c, alpha=0.6, label=f"{stats['name']}: nu_t / (u* H)")
    s = runs[0]["scalars"]
    depth = s["depth"]
    zz = np.linspace(max(s["z0"], 0) + 1e-4, depth, 200)
    u_star = math.sqrt(s["g_x"] * depth)
    u_log = log_law(zz, u_star, s["kappa"], s["z0"], s["roughness"], s["log_law_constant"])
    axes[0].plot(np.where(u_log > 0, u_log, np.nan) / u_star, zz / depth, "k-",
                 label=f"log law, kappa = {s['kappa']:g}, ks = {1000 * s['roughness']:g} mm")
    axes[1].plot(1 - zz / depth, zz / depth, "k-", label="g S0 (H - z)")
    axes[2].plot(mixing_length(zz, depth, s["kappa"], s["z0"]) / depth, zz / depth, "k-", label="Nezu & Rodi")
    for ax in axes:
        ax.axhline(s["zone_thickness"] / depth, color="0.6", lw=0.8, ls="--")
        ax.set_ylabel("z / H")
        ax.set_ylim(0, 1.05)
        ax.legend(fontsize=7, loc="best")
    axes[0].set_xlabel("u / u*")
    axes[1].set_xlabel("stress / u*^2")
    axes[2].set_xlabel("l_m / H,  nu_t / (u* H)")
    axes[0].set_title("mean velocity")
    axes[1].set_title("shear stress")
    axes[2].set_title("mixing length, eddy viscosity")
    fig.savefig(path, dpi=110)
    plt.close(fig)
