"""Error measures of the validation cases, computed from a run file (used by the tests and by
``benchmarks/validation_report.py``)."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..io.run_file import frames, open_run
from .references import film_profile, martin_moyce, poiseuille_series


def _frames(path):
    """(derived values, [(time, fluid state)] of every frame)."""
    with open_run(path) as run:
        derived = run.derived
    return derived, frames(path, fluid_only=True)


def weight_above(z: np.ndarray, volume: np.ndarray, mass: float, width: float, g: float, dim: int = 2) -> np.ndarray:
    """The weight of the water above each particle per unit width (2D) or per unit bed area (3D; ``width`` is then
    the tank's horizontal area), g / W sum_b m_b f_b: each particle b a slab of its volume's thickness
    s_b = V_b^(1/dim) centred on z_b, f_b the part of it above z_a (half of it for b's own row).
    The hydrostatic pressure of the water as it is, whatever its depth, density or lattice."""
    order = np.argsort(z)
    zs, thickness = z[order], volume[order] ** (1.0 / dim)
    out = np.empty(len(z))
    for start in range(0, len(z), 1024):
        za = zs[start:start + 1024, None]
        out[start:start + 1024] = np.clip((zs[None, :] - za) / thickness[None, :] + 0.5, 0.0, 1.0).sum(axis=1)
    result = np.empty(len(z))
    result[order] = out
    return g * mass * result / width


def hydrostatic(path, settle_time: float, drift_start: float, bins: int = 10) -> dict:
    """Still water after ``settle_time``: each particle's pressure against the weight of the water above it
    (weight_above), binned in depth over the whole column but its top 2 dp and averaged over the frames; the
    largest bin error as a fraction of rho0 g H (H = the depth the fluid volume gives); the interior pressure
    gradient against rho0 g (a straight-line fit over the bins); the largest particle drift speed after
    ``drift_start`` (m/s)."""
    d, run = _frames(path)
    with open_run(path) as f:
        lower, upper = f.domain_lower, f.domain_upper
    dim = len(lower)
    width = float(np.prod(upper[:-1] - lower[:-1]))  # the tank's width (2D) or its horizontal area (3D)
    dp, rho0, g, mass = d["dp"], d["rho0"], -d["gravity"][-1], d["mass"]
    late = [s for t, s in run if t >= settle_time]
    depth = np.mean([np.sum(mass / s["density"]) for s in late]) / width
    z = np.concatenate([s["position"][:, -1] - lower[-1] for s in late])
    error = np.concatenate([s["pressure"] - weight_above(s["position"][:, -1], mass / s["density"], mass, width, g, dim)
                            for s in late])
    p = np.concatenate([s["pressure"] for s in late])
    edges = np.linspace(0.0, depth - 2 * dp, bins + 1)
    idx = np.digitize(z, edges) - 1
    inside = (idx >= 0) & (idx < bins)
    binned = np.array([error[idx == b].mean() for b in range(bins)]) / (rho0 * g * depth)
    slope = np.polyfit(z[inside], p[inside], 1)[0]
    (t0, s0) = [(t, s) for t, s in run if t >= drift_start][0]
    t1, s1 = run[-1]
    drift = np.linalg.norm(s1["position"] - s0["position"], axis=1).max() / (t1 - t0)
    return {"pressure_error_max": float(np.abs(binned).max()), "pressure_error_bins": binned.tolist(),
            "gradient_ratio": float(-slope / (rho0 * g)), "depth": float(depth), "drift_speed_max": float(drift),
            "dp": dp, "drift_in_dp_per_s": float(drift / dp)}


def poiseuille(path, force: float, nu: float, width: float) -> dict:
    """L2 error of u(z, t) against the series solution, relative to u_max, at every frame after t = 0, and the
    error of the centre velocity (the mean over the particles within dp of the mid-plane) at the last frame."""
    d, run = _frames(path)
    u_max = force * width ** 2 / (8 * nu)
    errors = {}
    for t, s in run[1:]:
        u_ref = poiseuille_series(s["position"][:, -1], t, force, nu, width)
        errors[t] = math.sqrt(np.mean((s["velocity"][:, 0] - u_ref) ** 2)) / u_max
    steady = max(errors)
    t, s = run[-1]
    z = s["position"][:, -1]
    centre = np.abs(z - 0.5 * width) < d["dp"]
    u_centre = poiseuille_series(z[centre], t, force, nu, width)
    return {"l2_error_max": max(errors.values()), "l2_error_steady": errors[steady], "errors": errors,
            "centre_error": float(np.mean(s["velocity"][centre, 0]) / np.mean(u_centre) - 1.0)}


def film(path, nu: float, settle_time: float) -> dict:
    """The laminar film profile after ``settle_time`` (depth from the fluid volume): the largest L2 error relative to
    u_max over the frames, and the mean relative error of the top row's velocity (the particles within dp/2 of
    the highest) against the profile at their heights."""
    d, run = _frames(path)
    with open_run(path) as f:
        lower, upper = f.domain_lower, f.domain_upper
    length = float(np.prod(upper[:-1] - lower[:-1]))  # the reach's length (2D) or its bed area (3D)
    errors, surface = [], []
    for t, s in run:
        if t < settle_time:
            continue
        depth = np.sum(d["mass"] / s["density"]) / length
        z = s["position"][:, -1] - lower[-1]
        u_ref = film_profile(z, depth, d["gravity"][0], nu)
        errors.append(math.sqrt(np.mean((s["velocity"][:, 0] - u_ref) ** 2)) / u_ref.max())
        top = z > z.max() - 0.5 * d["dp"]
        surface.append(np.mean(s["velocity"][top, 0]) / np.mean(u_ref[top]) - 1.0)
    return {"l2_error_max": max(errors), "frames": len(errors), "surface_error": float(np.mean(surface))}


def dam_break_front(path, reference_csv: str | Path, column_width: float = 1.0) -> dict:
    """Surge front (largest x of a fluid particle) against Martin & Moyce (1952) at each measured point up to the
    wall impact (z/a < 4 in the 4a-wide tank), raw and with the release delay of the experiment fitted.

    Returns the measured points (``T`` = t sqrt(2 g / a), ``measured`` z/a), the ``computed`` front there, the raw
    ``relative`` errors (computed / measured - 1) with their mean and range (``raw_lead_mean``, ``raw_lead_min``,
    ``raw_lead_max``), the fitted delay (``release_delay_T`` in T units, ``release_delay_s`` in seconds), the
    relative errors with it (``shifted_relative``) and the largest of them in magnitude (``residual_max``).
    """
    d, run = _frames(path)
    g = -d["gravity"][-1]
    T = np.array([t * math.sqrt(2 * g / column_width) for t, _ in run])
    front = np.array([s["position"][:, 0].max() / column_width for _, s in run])
    ref = martin_moyce(reference_csv)
    ref = ref[(ref[:, 1] < 4.0) & (ref[:, 0] <= T[-1])]
    computed = np.interp(ref[:, 0], T, front)
    relative = computed / ref[:, 1] - 1.0
    delay, shifted = release_delay(T, front, ref[:, 0], ref[:, 1])
    return {"T": ref[:, 0], "measured": ref[:, 1], "computed": computed, "relative": relative,
            "raw_lead_mean": float(relative.mean()), "raw_lead_min": float(relative.min()),
            "raw_lead_max": float(relative.max()),
            "release_delay_T": delay, "release_delay_s": delay / math.sqrt(2 * g / column_width),
            "shifted_relative": shifted, "residual_max": float(np.abs(shifted).max())}


def release_delay(T, front, T_ref, z_ref, largest: float = 0.5) -> tuple[float, np.ndarray]:
    """The delay dT (in T units, 0 <= dT <= largest) of the experiment's release that best fits the computed
    front to the measured one (least squares of the relative error of front(T_ref - dT) against z_ref), and
    the relative errors with it. A late release shifts the whole measured curve in time; a wrong front speed
    cannot be fitted by a shift."""
    best = None
    for delay in np.arange(0.0, largest + 1e-9, 0.005):
        shifted = np.interp(T_ref - delay, T, front) / z_ref - 1.0
        rms = float(np.sqrt(np.mean(shifted ** 2)))
        if best is None or rms < best[0]:
            best = (rms, float(delay), shifted)
    return best[1], best[2]
