"""Initial particles for a case: fluid blocks on a square or hexagonal lattice and wall layers around the domain.

Pure numpy (the formulas it shares with the solver are the numpy twins in physics/); the solver copies the
arrays into Taichi fields. Fluid particles come first, then walls.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import geometry
from .config import Config
from .parameters import Derived
from .kernels import kernel_values
from .physics.hydrostatic import hydrostatic_density
from .physics.turbulence import log_law
from .boundaries import FLUID, INFLOW, WALL, InflowLayout, inflow_layout, inflow_particles, outflow_length

NO_SLIP, FREE_SLIP = 0, 1


@dataclass
class Scene:
    position: np.ndarray   # (N, dim) [m]
    velocity: np.ndarray   # (N, dim) [m/s]
    density: np.ndarray    # (N,) [kg/m^3]
    kind: np.ndarray       # (N,) int8: FLUID, WALL or a buffer's INFLOW / OUTFLOW (boundaries.py)
    wall_slip: np.ndarray  # (N,) int8: NO_SLIP or FREE_SLIP (meaningful for walls only)
    mass: float            # mass of every particle [kg (per m of width in 2D)]
    inflow: InflowLayout | None = None  # the inflow buffer's rows, when the case has one

    @property
    def n_fluid(self) -> int:
        return int(np.count_nonzero(self.kind == FLUID))

    @property
    def n_moving(self) -> int:
        """Fluid and buffer particles: all but the walls (they come first)."""
        return int(np.count_nonzero(self.kind != WALL))

    @property
    def n_wall(self) -> int:
        return int(np.count_nonzero(self.kind == WALL))


def _square_lattice(lower, upper, dp) -> tuple[np.ndarray, float]:
    """Points at lower + (i + 1/2) dp in whole rows; returns them and the top of the last row."""
    axes = [lo + dp * (0.5 + np.arange(int(np.floor((hi - lo) / dp + 1e-9)))) for lo, hi in zip(lower, upper)]
    grids = np.meshgrid(*axes, indexing="ij")
    return np.stack([g.ravel() for g in grids], axis=1), float(axes[-1][-1] + 0.5 * dp), dp ** len(lower)


def _hexagonal_lattice(lower, upper, dp) -> tuple[np.ndarray, float]:
    """Rows of near-equilateral triangles in the x-z plane, alternately shifted by half a spacing, filling the
    block exactly; in 3D these x-z layers repeat along y (a prism lattice), whole layers rounded to fit.

    Row spacing ~0.93 dp and in-row spacing ~1.07 dp are rounded so that whole rows and columns fit the
    block (a periodic length stays periodic, a channel between two walls has no gap); the area per particle
    then differs from dp^2 by less than 1/(2 nx) + 1/(2 nz); the particle mass follows the volume actually
    covered (see ``build_scene``).
    """
    width, height = upper[0] - lower[0], upper[-1] - lower[-1]
    nz = max(1, int(round(height / (dp * np.sqrt(np.sqrt(3.0) / 2.0)))))
    dz = height / nz
    nx = max(1, int(round(width * dz / (dp * dp))))
    dx = width / nx
    k, i = np.meshgrid(np.arange(nz), np.arange(nx), indexing="ij")
    x = lower[0] + (i + 0.25 + 0.5 * (k % 2)) * dx
    z = lower[-1] + (k + 0.5) * dz
    if len(lower) == 2:
        return np.column_stack([x.ravel(), z.ravel()]), float(upper[-1]), dx * dz
    span = upper[1] - lower[1]
    ny = max(1, int(round(span / dp)))
    dy = span / ny
    y = lower[1] + (np.arange(ny) + 0.5) * dy
    layer = np.column_stack([x.ravel(), z.ravel()])
    pts = np.concatenate([np.column_stack([layer[:, 0], np.full(len(layer), yj), layer[:, 1]]) for yj in y])
    return pts, float(upper[-1]), dx * dy * dz


def _wall_particles(config: Config, derived: Derived, under_inflow: float = 0.0, under_outflow: float = 0.0):
    """Every lattice point of the domain grown by the wall layers that lies outside the domain; the bed reaches
    ``under_inflow`` and ``under_outflow`` [m] beyond the x faces (under the buffers), plus a kernel support."""
    dp, layers = derived.dp, derived.wall_layers
    n_under_inflow, n_under_outflow = (int(np.ceil((d + derived.support) / dp - 1e-9)) if d > 0 else 0
                                       for d in (under_inflow, under_outflow))
    lower, upper = config.domain.lower, config.domain.upper
    coords, sides = [], []
    for i, ax in enumerate(config.axes):
        n_inside = int(np.floor((upper[i] - lower[i]) / dp + 1e-9))
        inside = lower[i] + dp * (0.5 + np.arange(n_inside))
        parts, side = [inside], [np.zeros(n_inside, dtype=np.int8)]
        if i == 0:  # the bed goes on under the open boundaries' buffers (not past a free outfall: its brink)
            for n_more, sign in ((n_under_inflow, -1), (n_under_outflow, 1)):
                if n_more:
                    more = (lower[0] - dp * (0.5 + np.arange(n_more))[::-1] if sign < 0 else
                            upper[0] + dp * (0.5 + np.arange(n_more)))
                    parts.insert(0 if sign < 0 else len(parts), more)
                    side.insert(0 if sign < 0 else len(side), np.zeros(n_more, dtype=np.int8))
        if getattr(config.walls, f"{ax}_min") != "none":
            parts.insert(0, lower[i] - dp * (0.5 + np.arange(layers))[::-1])
            side.insert(0, np.full(layers, -1, dtype=np.int8))
        if getattr(config.walls, f"{ax}_max") != "none":
            parts.append(upper[i] + dp * (0.5 + np.arange(layers)))
            side.append(np.full(layers, 1, dtype=np.int8))
        coords.append(np.concatenate(parts))
        sides.append(np.concatenate(side))
    grids = np.meshgrid(*coords, indexing="ij")
    side_grids = np.meshgrid(*sides, indexing="ij")
    position = np.stack([g.ravel() for g in grids], axis=1)
    side_of = np.stack([s.ravel() for s in side_grids], axis=1)
    outside = np.any(side_of != 0, axis=1)
    position, side_of = position[outside], side_of[outside]
    # a corner particle is no-slip when any wall it belongs to is no-slip
    slip = np.full(len(position), FREE_SLIP, dtype=np.int8)
    for i, ax in enumerate(config.axes):
        for s, name in ((-1, "min"), (1, "max")):
            if getattr(config.walls, f"{ax}_{name}") == "no_slip":
                slip[side_of[:, i] == s] = NO_SLIP
    return position, slip


def log_law_profile(config: Config, derived: Derived, z: np.ndarray, blocks) -> np.ndarray:
    """The rough-bed log law (physics/turbulence.py) with u* = sqrt(g_x H), zero where negative."""
    bed = config.domain.lower[-1]
    depth = max(top for _, top, _ in blocks) - bed
    u_star = np.sqrt(derived.gravity[0] * depth)
    u = log_law(z - bed, u_star, config.turbulence.kappa, config.turbulence.z0, config.log_law.roughness,
                config.log_law.constant)
    return np.maximum(u, 0.0)


def model_equilibrium_profile(config: Config, derived: Derived, z: np.ndarray, blocks) -> np.ndarray:
    """The steady 1D solution of the case's own model (see equilibrium.py), zero at the bed datum."""
    from .equilibrium import equilibrium_profile, model_keywords

    bed = config.domain.lower[-1]
    return equilibrium_profile(z - bed, depth=max(top for _, top, _ in blocks) - bed, g_x=derived.gravity[0],
                               **model_keywords(config, derived))


def compressed_heights(z: np.ndarray, bottom: float, top: float, rho0: float, B: float, gamma: float,
                       g_z: float) -> np.ndarray:
    """Heights z' of lattice rows at z (a lattice of volume m/rho0 per particle from ``bottom`` up) such that the
    mass below each row is kept: rho0 (z - bottom) = int_bottom^z' rho_h(zeta) d zeta, rho_h the hydrostatic
    Tait density under ``top`` (physics/hydrostatic.py). Each particle's volume m/rho_h(z') is then its share
    of the compressed lattice."""
    zeta = np.linspace(bottom, top, 20001)
    rho = hydrostatic_density(zeta, top, rho0, B, gamma, g_z)
    mass_below = np.concatenate([[0.0], np.cumsum(0.5 * (rho[1:] + rho[:-1]) * np.diff(zeta))]) / rho0
    return np.interp(z - bottom, mass_below, zeta)


def _lattice(config: Config):
    """The lattice function of particles.lattice."""
    return _hexagonal_lattice if config.particles.lattice == "hexagonal" else _square_lattice


def lattice_kernel_sum(config: Config, derived: Derived) -> float:
    """C_0 = sum_b V W(|x_b - x_a|), the particle itself included, V the lattice's volume per particle: the kernel
    sum of a particle with a full support on the lattice the case's fluid blocks start on (particles.lattice at
    the case's spacing, laid on a block 40 spacings a side, whose rounding to whole rows is a large block's)."""
    dp, dim = derived.dp, config.dim
    points, _, cell = _lattice(config)([0.0] * dim, [40.0 * dp] * dim, dp)
    centre = points[np.argmin(np.linalg.norm(points - 20.0 * dp, axis=1))]
    return float(cell * kernel_values(config.particles.kernel, dim, derived.h,
                                      np.linalg.norm(points - centre, axis=1)).sum())


def build_scene(config: Config, derived: Derived) -> Scene:
    dim, dp = config.dim, derived.dp
    blocks = [_lattice(config)(b.lower, b.upper, dp) for b in config.fluid_blocks]
    fluid = np.concatenate([pts for pts, _, _ in blocks])
    # one mass for every particle, rho0 times the volume the fluid lattices actually cover per particle, so
    # that the fluid's volume and the SPH sums V_b = m_b/rho_b agree (a lattice of whole rows covers its
    # block with cells slightly different from dp^dim)
    covered = sum(len(pts) * cell for pts, _, cell in blocks)
    mass = derived.rho0 * covered / len(fluid)
    density = np.full(len(fluid), derived.rho0)
    if config.fluid.initial_pressure == "hydrostatic":
        g_z = derived.gravity[dim - 1]
        start = 0
        for b, (pts, top, _) in zip(config.fluid_blocks, blocks):  # the exact hydrostatic Tait density under each top
            z = pts[:, dim - 1]
            if config.fluid.compressed_lattice:
                z = pts[:, dim - 1] = compressed_heights(z, b.lower[dim - 1], top, derived.rho0, derived.B,
                                                         derived.gamma, g_z)
            density[start:start + len(pts)] = hydrostatic_density(z, top, derived.rho0, derived.B, derived.gamma, g_z)
            start += len(pts)
        fluid = np.concatenate([pts for pts, _, _ in blocks])
    velocity = np.zeros_like(fluid)
    if config.fluid.initial_velocity is not None:
        velocity[:] = np.asarray(config.fluid.initial_velocity)
    start = 0
    for b, (pts, _, _) in zip(config.fluid_blocks, blocks):
        if b.velocity is not None:
            velocity[start:start + len(pts)] = np.asarray(b.velocity)
        start += len(pts)
    layout = inflow_layout(config, derived, mass) if config.inflow.enabled else None
    if config.fluid.initial_profile == "log_law":
        velocity[:, 0] = log_law_profile(config, derived, fluid[:, dim - 1], blocks)
    elif config.fluid.initial_profile == "equilibrium":
        velocity[:, 0] = model_equilibrium_profile(config, derived, fluid[:, dim - 1], blocks)
    elif config.fluid.initial_profile == "inflow":  # the buffer's column, its top value above the inflow depth
        velocity[:, 0] = np.interp(fluid[:, dim - 1], layout.z, layout.u)
    kind = np.full(len(fluid), FLUID, np.int8)
    if layout is not None:  # the inflow buffer's particles follow the fluid's (boundaries.py)
        pos_in, vel_in, rho_in = inflow_particles(config, layout)
        fluid, velocity = np.concatenate([fluid, pos_in]), np.concatenate([velocity, vel_in])
        density, kind = np.concatenate([density, rho_in]), np.concatenate([kind, np.full(len(pos_in), INFLOW, np.int8)])
    tailwater = config.outflow.control == "tailwater"
    wall_pos, wall_slip = _wall_particles(config, derived, layout.length if layout is not None else 0.0,
                                          outflow_length(config, derived) if tailwater else 0.0)
    # bed geometry (geometry.py): the fluid inside a solid goes (buffers stay); the bed's and the boxes' wall layers
    keep = geometry.outside_solids(config, fluid) | (kind != FLUID)
    fluid, velocity, density, kind = fluid[keep], velocity[keep], density[keep], kind[keep]
    wall_pos, wall_slip = geometry.solid_walls(config, derived, wall_pos, wall_slip)
    n_f, n_w = len(fluid), len(wall_pos)
    return Scene(
        position=np.concatenate([fluid, wall_pos]).reshape(-1, dim),
        velocity=np.concatenate([velocity, np.zeros((n_w, dim))]).reshape(-1, dim),
        density=np.concatenate([density, np.full(n_w, derived.rho0)]),
        kind=np.concatenate([kind, np.full(n_w, WALL, np.int8)]),
        wall_slip=np.concatenate([np.zeros(n_f, np.int8), wall_slip]),
        mass=mass,
        inflow=layout,
    )
