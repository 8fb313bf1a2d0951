"""Open-channel analysis: profiles from a run's /statistics, the rough-bed log law, and the checks of the
reference study (force balance, linear total stress, fitted kappa, share of the modelled stress)."""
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


def checks(stats: dict) -> dict:
    """The reference study's measured quantities for one run."""
    p, s = stats["profiles"], stats["scalars"]
    z, depth, rd = p["z"], s["depth"], s["zone_thickness"]
    u_star2 = s["g_x"] * depth  # u*^2 = g sin(theta) H
    total_linear = s["g_x"] * (depth - z)
    above = (z > rd + 0.5 * (z[1] - z[0])) & (z < depth - 3 * (z[1] - z[0])) & np.isfinite(p["total_stress"])
    deviation = np.abs(p["total_stress"][above] - total_linear[above]) / u_star2
    # the log-law slope over the outer part of the zone-free flow: u = (u*/kappa) ln(z - z0) + C
    fit = (z > rd + 2 * (z[1] - z[0])) & (z < 0.8 * depth) & np.isfinite(p["u"]) & (z > s["z0"])
    slope = np.polyfit(np.log(z[fit] - s["z0"]), p["u"][fit], 1)[0] if fit.sum() >= 3 else float("nan")
    mid = int(np.argmin(np.abs(z - 0.5 * depth)))
    total_mid = p["total_stress"][mid]
    u_ref = log_law(z[fit], math.sqrt(u_star2), s["kappa"], s["z0"], s["roughness"], s["log_law_constant"])
    return {
        "depth_m": depth,
        "bulk_velocity_m_s": s["bulk_velocity"],
        "friction_velocity_m_s": math.sqrt(u_star2),
        "force_balance": (s["bed_shear_drag"] + s["wall_friction"]) / s["body_force"],
        "drag_share": s["bed_shear_drag"] / s["body_force"],
        "total_stress_max_deviation": float(deviation.max()) if deviation.size else float("nan"),
        "kappa_fit": math.sqrt(u_star2) / slope if slope > 0 else float("nan"),
        "model_stress_share_mid": float(p["model_stress"][mid] / total_mid) if total_mid else float("nan"),
        # the modelled stress against the stress the flow must carry in uniform flow, g S0 (H - z)
        "model_stress_vs_required_mid": float(p["model_stress"][mid] / total_linear[mid]),
        "reynolds_stress_share_mid": float(p["reynolds_stress"][mid] / total_mid) if total_mid else float("nan"),
        "log_law_rms_deviation": float(np.sqrt(np.mean((p["u"][fit] - u_ref) ** 2)) / math.sqrt(u_star2)) if fit.any() else float("nan"),
        "samples": s["samples"],
        "averaging_start_s": s["start_time"],
    }


CSV_COLUMNS = ("z", "u", "w", "u_rms", "w_rms", "reynolds_stress", "model_stress", "viscous_stress", "total_stress",
               "eddy_viscosity", "mixing_length", "drag_acceleration", "samples_per_bin")


def write_checks(rows: list[dict], path: Path) -> None:
    """One CSV row of checks per run (the keys of the first row as the header)."""
    keys = list(rows[0])
    with open(path, "w") as f:
        f.write(",".join(keys) + "\n")
        for r in rows:
            f.write(",".join(f"{r[k]:.6g}" if isinstance(r[k], float) else str(r[k]) for k in keys) + "\n")


def write_csv(stats: dict, path: Path) -> None:
    p = stats["profiles"]
    keep = p["samples_per_bin"] > 0
    data = np.column_stack([p[c][keep] for c in CSV_COLUMNS])
    header = ",".join(CSV_COLUMNS) + "\n# units: z m; u, w, u_rms, w_rms m/s; stresses m^2/s^2 (kinematic); " \
             "eddy_viscosity m^2/s; mixing_length m; drag_acceleration m/s^2"
    np.savetxt(path, data, delimiter=",", header=header, comments="", fmt="%.6e")


def plot(runs: list[dict], path: Path) -> None:
    """Velocity against the log law, stresses against g S0 (H - z), mixing length against Nezu & Rodi."""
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
