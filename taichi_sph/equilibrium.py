"""Steady, uniform 1D solution of the channel model (mixing length + bed drag + laminar viscosity).

Used as an initial velocity profile so that the SPH run starts close to the model's own equilibrium and
reaches a statistically steady state in a few seconds instead of the 20 s an outer-layer diffusion time
(H^2 / nu_t) would take from a log-law start. It solves, on a fine grid in z,

    tau(z) = int_z^H (g_x - Cd A_d/(2 A_tau) f(z') u(z')^2) dz'      (momentum above z; f = drag zone fraction)
    (nu0 + l_m(z)^2 |du/dz|) du/dz = tau(z),     u(0) = 0,

with the solver's own l_m(z) and f(z) (the numpy twins in physics/turbulence.py and physics/bed_drag.py):
an implicit pseudo-time march of du/dt = d/dz((nu0 + l_m^2 |du/dz|) du/dz) + g_x - D f u|u| to its steady
state (coefficients lagged by one iteration, so every step is a tridiagonal solve and any pseudo time step is
stable). The same march in physical time from rest (:func:`spin_up_profile`) is the model's own spin-up, what a
run started from rest is to be compared with before it is steady.
"""
from __future__ import annotations

import numpy as np

from .physics.bed_drag import drag_factor, zone_fraction
from .physics.turbulence import mixing_length


def equilibrium_profile(z: np.ndarray, *, depth: float, g_x: float, nu0: float, model: str, kappa: float,
                        z0: float, smagorinsky_length: float, drag_coefficient: float, zone_thickness: float,
                        sphere_diameter: float, dp: float, surface: float | None = None, points: int = 401,
                        iterations: int = 2000, extra_stress=None, extra_acceleration=None,
                        drag_scale=None) -> np.ndarray:
    """u(z) of the steady 1D model at the heights ``z`` (m above the bed datum).

    model: "mixing_length" (Nezu & Rodi l_m), "smagorinsky" (l = Cs Delta everywhere, nu_t = l^2 |du/dz|) or
    "none" (laminar); drag_coefficient = 0 for a smooth bed. depth: where the shear stress vanishes (the
    fluid's volume per bed length); surface: the free surface z_s in l_m, default the depth (the SPH solver
    takes it per column as the top particle + dp/2, so a run's z_s lies a little above its depth: 1.3 mm at
    dp = 2 mm in cases/nichols.toml).

    extra_stress, extra_acceleration: callables z -> values (m^2/s^2, m/s^2), both default none. The first is a
    shear stress that something other than the closure carries (e.g. a run's measured resolved Reynolds stress),
    so that the closure carries tau(z) - extra_stress(z); the second a streamwise acceleration added to g_x - drag
    (e.g. the part of a run's drag that its velocity fluctuations add). With them the solution is the closure's
    answer to a run's own measured stresses (benchmarks/stress_budget.py), not the model's uniform flow.
    drag_scale: a callable z -> a factor on the drag law (default 1), e.g. a run's measured drag per unit volume
    over the law's on its mean velocity.
    """
    grid, drag, lm2, source = _coefficients(depth, model, kappa, z0, smagorinsky_length, drag_coefficient,
                                            zone_thickness, sphere_diameter, dp, surface, points, extra_stress,
                                            extra_acceleration, drag_scale)
    u = np.zeros_like(grid)
    for _ in range(iterations):
        new = _implicit_step(u, 1.0, grid, drag, lm2, nu0, g_x, source)  # a pseudo time step of 1 s
        change = np.max(np.abs(new - u))
        u = new
        if change < 1e-10 * max(np.max(np.abs(u)), 1e-12):
            break
    return np.interp(z, grid, u)


def spin_up_profile(z: np.ndarray, start: float, end: float, *, depth: float, g_x: float, nu0: float, model: str,
                    kappa: float, z0: float, smagorinsky_length: float, drag_coefficient: float,
                    zone_thickness: float, sphere_diameter: float, dp: float, surface: float | None = None,
                    initial_velocity: float = 0.0, dt: float = 0.05, points: int = 401) -> np.ndarray:
    """The time mean over start <= t <= end of the same 1D model's flow started at t = 0 from u = initial_velocity
    (0: from rest; u = 0 at the bed), at the heights ``z``: what a run of the model that starts as a uniform
    channel run does must be compared with over the window it is averaged, and how far that window is from the
    steady state. The equations and keywords are :func:`equilibrium_profile`'s, marched in physical time
    (implicit, the coefficients lagged by one step, ``dt`` s at most: at 0.05 s, cases/nichols.toml's means
    over 8-16 s and 22-30 s from rest agree with dt = 0.0025 s to 2e-4 and 1e-5 u*); the mean is the
    trapezoidal rule over the steps."""
    if not 0.0 <= start <= end:
        raise ValueError(f"spin_up_profile: need 0 <= start <= end (got {start:g}, {end:g})")
    grid, drag, lm2, source = _coefficients(depth, model, kappa, z0, smagorinsky_length, drag_coefficient,
                                            zone_thickness, sphere_diameter, dp, surface, points)
    u = np.full_like(grid, initial_velocity)
    u[0] = 0.0
    steps = int(np.ceil(start / dt - 1e-9))
    for _ in range(steps):  # to the window's start, in whole steps of at most dt
        u = _implicit_step(u, start / steps, grid, drag, lm2, nu0, g_x, source)
    steps = int(np.ceil((end - start) / dt - 1e-9))
    mean = u.copy()
    if steps:  # the trapezoidal rule over the window's steps
        mean *= 0.5
        for k in range(steps):
            u = _implicit_step(u, (end - start) / steps, grid, drag, lm2, nu0, g_x, source)
            mean += u if k < steps - 1 else 0.5 * u
        mean /= steps
    return np.interp(z, grid, mean)


def model_keywords(config, derived) -> dict:
    """The case's channel model (config.Config, parameters.Derived) as equilibrium_profile's and
    friction_slope's keywords, less the depth and the streamwise gravity."""
    t, drag = config.turbulence, config.bed_drag
    return dict(nu0=config.fluid.viscosity, model=t.model, kappa=t.kappa, z0=t.z0,
                smagorinsky_length=t.smagorinsky_constant * (t.filter_width or derived.dp),
                drag_coefficient=drag.drag_coefficient if drag.enabled else 0.0, zone_thickness=drag.zone_thickness,
                sphere_diameter=drag.sphere_diameter, dp=derived.dp)


def friction_slope(depth: float, q: float, *, g: float, tolerance: float = 1e-6, **model) -> float:
    """S_f(h, q): the slope S at which the 1D equilibrium at ``depth`` carries the discharge ``q`` per unit width
    (g_x = g sin(atan S), as gravity.slope sets it; ``model``: equilibrium_profile's other keywords). A secant
    iteration on log S from the quadratic-drag estimate S ~ (q / q(S))^2 S, which the laminar viscosity makes
    only approximate."""
    z = (np.arange(1000) + 0.5) * depth / 1000

    def discharge(s):
        return float(equilibrium_profile(z, depth=depth, g_x=g * np.sin(np.arctan(s)), **model).mean()) * depth

    s0 = 0.001
    q0 = discharge(s0)
    s1 = s0 * (q / q0) ** 2
    for _ in range(30):
        q1 = discharge(s1)
        if abs(q1 - q) <= tolerance * q:
            return s1
        ls0, ls1 = np.log(s0), np.log(s1)
        s0, q0, s1 = s1, q1, float(np.exp(ls1 + (np.log(q) - np.log(q1)) * (ls1 - ls0) / (np.log(q1) - np.log(q0))))
    raise RuntimeError(f"friction_slope did not converge at depth {depth:g} m, q = {q:g} m^2/s")


def _coefficients(depth, model, kappa, z0, smagorinsky_length, drag_coefficient, zone_thickness, sphere_diameter,
                  dp, surface, points, extra_stress=None, extra_acceleration=None, drag_scale=None):
    """(grid, drag factor D f, l_m^2, source) at the nodes of the 1D model (see :func:`equilibrium_profile`)."""
    grid = np.linspace(0.0, depth, points)
    dz = grid[1] - grid[0]
    drag = drag_factor(drag_coefficient, sphere_diameter, dp) * zone_fraction(grid, zone_thickness, dp)
    if drag_scale is not None:
        drag = drag * drag_scale(grid)
    if model == "mixing_length":
        lm2 = mixing_length(grid, depth if surface is None else surface, kappa, z0) ** 2
    elif model == "smagorinsky":
        lm2 = np.full_like(grid, smagorinsky_length ** 2)
    else:
        lm2 = np.zeros_like(grid)
    # the sources of the extra terms at the nodes: d(extra_stress)/dz over each node's control volume (half a
    # cell at the top, where the stress above is extra_stress(depth)) plus extra_acceleration
    source = np.zeros(points - 1)
    if extra_stress is not None:
        face = extra_stress(0.5 * (grid[1:] + grid[:-1]))
        source[:-1] += (face[1:] - face[:-1]) / dz
        source[-1] += (float(extra_stress(np.array([depth]))[0]) - face[-1]) / (0.5 * dz)
    if extra_acceleration is not None:
        source += extra_acceleration(grid[1:])
    return grid, drag, lm2, source


def _implicit_step(u, dt, grid, drag, lm2, nu0, g_x, source):
    """One implicit step of du/dt = d/dz((nu0 + l_m^2 |du/dz|) du/dz) + g_x + source - D f u|u| (the eddy
    viscosity and the drag's |u| lagged from ``u``): a tridiagonal solve, stable at any ``dt``."""
    dz = grid[1] - grid[0]
    dudz = np.diff(u) / dz
    nu_face = nu0 + 0.5 * (lm2[1:] + lm2[:-1]) * np.abs(dudz)  # at the n-1 faces between nodes
    # rows 1..n-1 (node 0 is the no-slip bed, u = 0); the top node has a zero-stress face above it
    n = len(grid) - 1
    lower = np.zeros(n)
    upper = np.zeros(n)
    lower[1:] = -dt * nu_face[1:n] / dz ** 2
    upper[:-1] = -dt * nu_face[1:n] / dz ** 2
    diag = 1.0 + dt * drag[1:] * np.abs(u[1:])
    diag += dt * nu_face[:n] / dz ** 2
    diag[:-1] += dt * nu_face[1:n] / dz ** 2
    # the top node's control volume is half a cell (zero-stress surface above it)
    lower[-1] *= 2.0
    diag[-1] = 1.0 + dt * drag[-1] * abs(u[-1]) + 2.0 * dt * nu_face[n - 1] / dz ** 2
    rhs = u[1:] + dt * (g_x + source)
    return np.concatenate([[0.0], _thomas(lower, diag, upper, rhs)])


def _thomas(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Solve the tridiagonal system a_i x_{i-1} + b_i x_i + c_i x_{i+1} = d_i."""
    n = len(d)
    cp, dp_ = np.empty(n), np.empty(n)
    cp[0], dp_[0] = c[0] / b[0], d[0] / b[0]
    for i in range(1, n):
        m = b[i] - a[i] * cp[i - 1]
        cp[i] = c[i] / m
        dp_[i] = (d[i] - a[i] * dp_[i - 1]) / m
    x = np.empty(n)
    x[-1] = dp_[-1]
    for i in range(n - 2, -1, -1):
        x[i] = dp_[i] - cp[i] * x[i + 1]
    return x
