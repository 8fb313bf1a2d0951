"""The solver's own steady uniform channel flow on a frozen lattice: its operators' discrete equilibrium.

A run of the rough-bed channel (cases/nichols.toml) settles to a mean profile that differs from the closure's
1D equilibrium (taichi_sph.equilibrium) by the operators' discretisation error, by the resolved fluctuations and
by how the particles arrange themselves. This module isolates the first: the particles stay on the scene's
lattice (rows dp apart, uniform along x), each row moves at one streamwise speed u_k, and the row speeds are
solved so that every row's mean streamwise acceleration, as the solver's own force pass computes it (gravity,
pressure, laminar viscosity, SPS, drag, walls), is zero. Newton's method on the row speeds with a Jacobian by
differences, one force pass per row; a few dozen rows converge in a few iterations.

Against the 1D equilibrium on the same heights this tells how far the SPH operators alone sit from the
model's exact uniform flow, before any particle moves (docs/channel.md, "The SPS operator").

:func:`frozen_equilibrium` does the same on any frozen arrangement, such as a frame of a run: the velocity is
u(z) piecewise linear between nodes (hat functions), and the node speeds are solved so that every node's
hat-weighted mean streamwise acceleration vanishes. On a run's own frames this is what the operators give on
the arrangement the particles took, without the particles' motion.
"""
from __future__ import annotations

import numpy as np


def lattice_rows(solver) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(heights, rows, position, density): the solver's fluid rows (mean height of each), each fluid particle's
    row index, and the state's positions and densities (fluid first, then walls) to load with row speeds."""
    state = solver.state()
    n = solver.n_fluid
    position, density = state["position"], state["density"]
    z = position[:n, solver.spec.dim - 1]
    heights, rows = np.unique(np.round(z, 9), return_inverse=True)
    if len(heights) * 4 > n:
        raise ValueError("lattice_equilibrium needs rows of particles (a lattice uniform along x)")
    return np.bincount(rows, weights=z) / np.bincount(rows), rows, position, density


def row_accelerations(solver, u_rows: np.ndarray, rows: np.ndarray, position: np.ndarray,
                      density: np.ndarray) -> np.ndarray:
    """Each row's mean streamwise acceleration with the fluid particles of row k at u_rows[k] (walls at rest)."""
    n = solver.n_fluid
    velocity = np.zeros_like(position)
    velocity[:n, 0] = u_rows[rows]
    solver.load_state(position, velocity, density, np.zeros_like(position))
    solver.compute_forces()
    acc = solver.state()["acceleration"][:n, 0]
    return np.bincount(rows, weights=acc, minlength=len(u_rows)) / np.bincount(rows, minlength=len(u_rows))


def lattice_equilibrium(solver, u_start, *, tolerance: float = 1e-7, iterations: int = 30,
                        step: float = 1e-5) -> tuple[np.ndarray, np.ndarray]:
    """(heights, u): the row heights of the solver's fluid lattice and the row speeds at which every row's
    mean streamwise acceleration vanishes (to ``tolerance`` m/s^2), from ``u_start`` (callable z -> u, or one
    speed per row). ``step``: the speed difference [m/s] of the Jacobian's columns.

    Raises RuntimeError when Newton's method has not converged in ``iterations`` iterations."""
    heights, rows, position, density = lattice_rows(solver)
    u = np.array(u_start(heights) if callable(u_start) else u_start, dtype=float)
    return heights, _newton(lambda v: row_accelerations(solver, v, rows, position, density), u, tolerance,
                            iterations, step, "lattice_equilibrium", "row acceleration")


def _newton(residual, u: np.ndarray, tolerance: float, iterations: int, step: float, who: str, what: str):
    """u with |residual(u)| < tolerance everywhere: Newton's method, the Jacobian by forward differences of
    ``step`` (one residual per column). RuntimeError naming ``who`` and ``what`` where it has not converged in
    ``iterations`` iterations."""
    for _ in range(iterations):
        a = residual(u)
        if np.abs(a).max() < tolerance:
            return u
        jacobian = np.empty((len(u), len(u)))
        for k in range(len(u)):
            du = np.zeros_like(u)
            du[k] = step
            jacobian[:, k] = (residual(u + du) - a) / step
        u = u - np.linalg.solve(jacobian, a)
    raise RuntimeError(f"{who}: no convergence in {iterations} iterations "
                       f"(largest {what} {np.abs(a).max():.3g} m/s^2)")


def run_config(run, overrides: dict | None = None):
    """The case a run ran (config.Config), rebuilt from its stored case text and resolved keys, with
    ``overrides`` ("section.key" -> value) on top: to rebuild its solver."""
    from ..config import parse
    from ..io.run_file import open_run

    with open_run(run) as f:
        resolved, text, source = f.resolved_config, f.attrs["case_toml"], f.attrs["case_source"]
    keys = {}
    for section, table in resolved.items():
        rows = enumerate(table) if section in ("fluid_blocks", "obstacles") else [(None, table)]
        for i, row in rows:
            if not isinstance(row, dict):
                continue
            prefix = section if i is None else f"{section}[{i}]"
            keys |= {f"{prefix}.{k}": v for k, v in row.items() if v is not None and not isinstance(v, dict)}
    return parse(text, source, keys | (overrides or {}))


def _hats(z: np.ndarray, nodes: np.ndarray) -> np.ndarray:
    """(nodes, particles) weights of the hat functions on evenly spaced ``nodes`` at the heights ``z`` (each
    column sums to 1; heights beyond the end nodes take the end node's)."""
    h = nodes[1] - nodes[0]
    j = np.clip(np.floor((z - nodes[0]) / h).astype(int), 0, len(nodes) - 2)
    t = np.clip((z - nodes[j]) / h, 0.0, 1.0)
    w = np.zeros((len(nodes), len(z)))
    w[j, np.arange(len(z))] = 1.0 - t
    w[j + 1, np.arange(len(z))] += t
    return w


def frozen_equilibrium(solver, position: np.ndarray, density: np.ndarray, nodes: np.ndarray, u_start,
                       *, tolerance: float = 1e-7, iterations: int = 30, step: float = 1e-5) -> np.ndarray:
    """The node speeds (at ``nodes``, evenly spaced heights) of the u(z), piecewise linear between them, at
    which the solver's force pass on this frozen arrangement (``position``, ``density``: fluid first, then
    walls, as solver.state() orders them; walls at rest) gives every node's hat-weighted mean streamwise
    acceleration zero, from ``u_start`` (one speed per node). Newton's method as :func:`lattice_equilibrium`.

    Raises ValueError where a node has no fluid particle within a node spacing, RuntimeError where Newton's
    method has not converged in ``iterations`` iterations."""
    n = solver.n_fluid
    w = _hats(position[:n, solver.spec.dim - 1], nodes)
    weight = w.sum(axis=1)
    if np.any(weight <= 0.0):
        raise ValueError("frozen_equilibrium: a node without fluid particles near it; take nodes inside the water")

    def mean_acceleration(u):
        velocity = np.zeros_like(position)
        velocity[:n, 0] = u @ w
        solver.load_state(position, velocity, density, np.zeros_like(position))
        solver.compute_forces()
        return (w @ solver.state()["acceleration"][:n, 0]) / weight

    return _newton(mean_acceleration, np.array(u_start, dtype=float), tolerance, iterations, step,
                   "frozen_equilibrium", "mean acceleration")


def departure_from_the_1d_model(config, derived, solver, depth: float) -> dict:
    """The lattice equilibrium of the channel ``solver`` (built from ``config``, ``derived``; fluid ``depth`` m
    above the bed datum) against the closure's 1D equilibrium on the same rows, in u* = sqrt(g_x depth), over
    the rows wholly above the roughness zone: max, rms and mean of (u - u_1D)/u*, bulk = U / U_1D, and the rows'
    heights z and departures gap."""
    from ..equilibrium import equilibrium_profile, model_keywords

    model = model_keywords(config, derived)

    def u_1d(z):
        return equilibrium_profile(z, depth=depth, g_x=derived.gravity[0], **model)

    z, u = lattice_equilibrium(solver, u_1d)
    gap = (u - u_1d(z)) / np.sqrt(derived.gravity[0] * depth)
    above = z - 0.5 * (z[1] - z[0]) >= config.bed_drag.zone_thickness - 1e-9
    return dict(max=float(np.abs(gap[above]).max()), rms=float(np.sqrt(np.mean(gap[above] ** 2))),
                mean=float(gap[above].mean()), bulk=float(u.mean() / u_1d(z).mean()), z=z, gap=gap)
