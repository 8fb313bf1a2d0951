"""The WCSPH solver, assembled from the case's physics spec.

A frozen ``PhysicsSpec`` decides which terms exist. Each pass is one Taichi kernel whose pair term is a sum
of the enabled effects, chosen with ``ti.static``: a term that is off is never compiled, its factory is
never called, and the fields only it needs are not allocated. ``Solver.passes`` lists what a run uses.

Time integration: a position-Verlet (kick-drift-kick) symplectic scheme, second order, with one density
pass and one force pass per step (Verlet 1967; the half-step density update follows Zhang, Hu & Adams
2017, J. Comput. Phys. 335):
    v^{n+1/2} = v^n + dt/2 a^n,  x^{n+1/2} = x^n + dt/2 v^{n+1/2}
    rho^{n+1} = rho^n + dt (d rho/dt)(x^{n+1/2}, v^{n+1/2})
    x^{n+1}   = x^{n+1/2} + dt/2 v^{n+1/2}
    a^{n+1}   = a(x^{n+1}, rho^{n+1}, v^{n+1/2}),  v^{n+1} = v^{n+1/2} + dt/2 a^{n+1}
"""

import math
from dataclasses import dataclass

import numpy as np
import taichi as ti

from .config import Config
from .grid import CellGrid
from .kernels import make_kernel
from .parameters import Derived
from .physics import continuity, density_diffusion, eos, pressure, viscosity, walls
from .scenes import Scene


@dataclass(frozen=True)
class PhysicsSpec:
    """Everything a kernel bakes in at compile time. Frozen: a changed value means a new solver."""

    dim: int
    precision: str
    kernel: str
    h: float
    support: float
    mass: float
    rho0: float
    c0: float
    B: float
    gamma: float
    background_pressure: float
    gravity: tuple
    laminar_viscosity: float | None      # nu0, or None when the laminar term is off
    artificial_alpha: float | None        # alpha, or None when off
    density_diffusion: str | None         # "molteni", "fourtakas" or None
    delta: float
    periodic: tuple
    domain_lower: tuple
    domain_upper: tuple
    wall_layers: int
    dp: float

    @classmethod
    def from_config(cls, config: Config, derived: Derived) -> "PhysicsSpec":
        visc = config.viscosity
        dd = config.density_diffusion
        return cls(
            dim=config.dim, precision=config.numerics.precision, kernel=config.particles.kernel,
            h=derived.h, support=derived.support, mass=derived.mass, rho0=derived.rho0, c0=derived.c0,
            B=derived.B, gamma=derived.gamma, background_pressure=config.fluid.background_pressure,
            gravity=derived.gravity,
            laminar_viscosity=config.fluid.viscosity if visc.laminar and config.fluid.viscosity > 0 else None,
            artificial_alpha=visc.artificial_alpha if visc.artificial_alpha > 0 else None,
            density_diffusion=None if dd.model == "none" else dd.model, delta=dd.delta,
            periodic=config.periodic_flags(), domain_lower=config.domain.lower, domain_upper=config.domain.upper,
            wall_layers=derived.wall_layers, dp=derived.dp,
        )

    @property
    def has_laminar(self) -> bool:
        return self.laminar_viscosity is not None

    @property
    def has_artificial(self) -> bool:
        return self.artificial_alpha is not None

    @property
    def has_density_diffusion(self) -> bool:
        return self.density_diffusion is not None

    @property
    def viscous(self) -> bool:
        return self.laminar_viscosity is not None or self.artificial_alpha is not None

    @property
    def viscous_diffusivity(self) -> float:
        """Largest kinematic viscosity in the viscous time-step limit (eddy viscosity joins it here)."""
        return self.laminar_viscosity or 0.0


def real_type(precision: str):
    return {"f32": ti.f32, "f64": ti.f64}[precision]


@ti.data_oriented
class Solver:
    """Particle state (struct of arrays) and the passes of one time step."""

    def __init__(self, spec: PhysicsSpec, scene: Scene):
        self.spec = spec
        dim, real = spec.dim, real_type(spec.precision)
        self.n = len(scene.kind)
        self.n_fluid = scene.n_fluid
        self.n_wall = scene.n_wall
        if np.any(scene.kind[: self.n_fluid] != 0):
            raise ValueError("fluid particles must come first in the scene")

        # --- particle state (struct of arrays)
        self.position = ti.Vector.field(dim, real, self.n)
        self.velocity = ti.Vector.field(dim, real, self.n)
        self.acceleration = ti.Vector.field(dim, real, self.n)
        self.density = ti.field(real, self.n)
        self.density_rate = ti.field(real, self.n)
        self.pressure = ti.field(real, self.n)
        self.kind = ti.field(ti.i8, self.n)
        # fields only some effects need
        self.wall_velocity = ti.Vector.field(dim, real, self.n) if (self.n_wall and spec.viscous) else None
        self.wall_slip = ti.field(ti.i8, self.n) if (self.n_wall and spec.viscous) else None
        self.has_wall_velocity = self.wall_velocity is not None

        # --- neighbour grid over the domain grown by the wall layers (periodic axes: exactly the domain)
        margin = (spec.wall_layers + 1) * spec.dp
        lower = [lo if p else lo - margin for lo, p in zip(spec.domain_lower, spec.periodic)]
        upper = [hi if p else hi + margin for hi, p in zip(spec.domain_upper, spec.periodic)]
        self.grid = CellGrid(self.position, self.n, lower, upper, spec.periodic, spec.support)

        # --- reductions for the time step and diagnostics
        self.max_speed2 = ti.field(real, ())
        self.max_accel2 = ti.field(real, ())
        self.kinetic_energy = ti.field(ti.f64, ())
        self.max_density_error = ti.field(real, ())

        # --- the pair terms this case uses (a term that is off is never built)
        self.W, self.F = make_kernel(spec.kernel, dim, spec.h)
        self.eos_pressure, self.eos_density = eos.make_eos(spec.rho0, spec.B, spec.gamma, spec.background_pressure)
        eta2 = 0.001 * spec.h * spec.h  # regularises r -> 0; 0.01 h^2 would weaken the viscous operator by 1%
        self.passes = {"grid": ["count", "scan", "fill"], "density": ["continuity"], "forces": ["pressure", "gravity"],
                       "integration": ["symplectic_position_verlet"]}
        if spec.density_diffusion is not None:
            self.density_diffusion_rate = density_diffusion.make_density_diffusion(
                spec.density_diffusion, spec.delta, spec.h, spec.c0, eta2, spec.mass, spec.rho0,
                spec.gravity[dim - 1], dim)
            self.passes["density"].append(f"density_diffusion_{spec.density_diffusion}")
        if spec.laminar_viscosity is not None:
            self.laminar_acceleration = viscosity.make_laminar(spec.laminar_viscosity, eta2)
            self.passes["forces"].append("laminar_viscosity")
        if spec.artificial_alpha is not None:
            self.artificial_acceleration = viscosity.make_artificial(spec.artificial_alpha, spec.c0, spec.h, eta2)
            self.passes["forces"].append("artificial_viscosity")
        if self.n_wall:
            self.passes["walls"] = ["adami_pressure"] + (["adami_velocity"] if spec.viscous else [])
        self.load_state(scene.position, scene.velocity, scene.density, np.zeros_like(scene.position))
        self.kind.from_numpy(scene.kind)
        if self.wall_slip is not None:
            self.wall_slip.from_numpy(scene.wall_slip)

    # ------------------------------------------------------------------------------------ state I/O
    def load_state(self, position, velocity, density, acceleration):
        self.position.from_numpy(np.ascontiguousarray(position))
        self.velocity.from_numpy(np.ascontiguousarray(velocity))
        self.density.from_numpy(np.ascontiguousarray(density))
        self.acceleration.from_numpy(np.ascontiguousarray(acceleration))

    def state(self) -> dict[str, np.ndarray]:
        """Copy of the particle state (all particles; fluid first)."""
        return {
            "position": self.position.to_numpy(),
            "velocity": self.velocity.to_numpy(),
            "density": self.density.to_numpy(),
            "pressure": self.pressure.to_numpy(),
            "acceleration": self.acceleration.to_numpy(),
            "kind": self.kind.to_numpy(),
        }

    # ------------------------------------------------------------------------------------ pair terms
    @ti.func
    def _density_term(self, i, j, r_ij, r2):
        grad_w = r_ij * self.F(ti.sqrt(r2))
        rate = continuity.continuity_rate(self.spec.mass, self.velocity[i] - self.velocity[j], grad_w)
        if ti.static(self.spec.has_density_diffusion):
            if j < self.n_fluid:  # fluid-fluid pairs only (Fourtakas et al. 2019)
                rate += self.density_diffusion_rate(self.density[i], self.density[j], r_ij, r2, grad_w)
        return rate

    @ti.func
    def _neighbour_velocity(self, j):
        v = self.velocity[j]
        if ti.static(self.has_wall_velocity):
            if j >= self.n_fluid:
                v = self.wall_velocity[j]
        return v

    @ti.func
    def _force_term(self, i, j, r_ij, r2):
        grad_w = r_ij * self.F(ti.sqrt(r2))
        rho_i, rho_j = self.density[i], self.density[j]
        acc = pressure.pressure_acceleration(self.spec.mass, self.pressure[i], rho_i, self.pressure[j], rho_j, grad_w)
        if ti.static(self.spec.viscous):
            u_ij = self.velocity[i] - self._neighbour_velocity(j)
            if ti.static(self.spec.has_laminar):
                acc += self.laminar_acceleration(self.spec.mass, rho_i, rho_j, r_ij, r2, grad_w, u_ij)
            if ti.static(self.spec.has_artificial):
                acc += self.artificial_acceleration(self.spec.mass, rho_i, rho_j, r_ij, r2, grad_w, u_ij)
        return acc

    @ti.func
    def _wall_term(self, i, j, r_ij, r2):
        """Sums for the Adami et al. (2012) extrapolation onto wall particle i from fluid particle j."""
        out = ti.Vector.zero(self.position.dtype, 3 + 2 * self.spec.dim)
        if j < self.n_fluid:
            w = self.W(ti.sqrt(r2))
            rho_j = self.density[j]
            out[0] = w
            out[1] = self.pressure[j] * w  # fluid pressure from the first loop of pressure_pass
            g_dot_r = 0.0
            for k in ti.static(range(self.spec.dim)):
                g_dot_r += self.spec.gravity[k] * r_ij[k]
            out[2] = rho_j * g_dot_r * w
            if ti.static(self.spec.viscous):
                for k in ti.static(range(self.spec.dim)):
                    out[3 + k] = self.velocity[j][k] * w
        return out

    # ---------------------------------------------------------------------------------------- passes
    @ti.kernel
    def density_pass(self):
        for i in range(self.n_fluid):
            self.density_rate[i] = self.grid.sum_over_neighbours(i, self._density_term, 0.0)

    @ti.kernel
    def pressure_pass(self):
        """Fluid pressure from the EOS; wall pressure (and velocity) extrapolated from the fluid."""
        for i in range(self.n_fluid):
            self.pressure[i] = self.eos_pressure(self.density[i])
        for i in range(self.n_fluid, self.n):
            zero = ti.Vector.zero(self.position.dtype, 3 + 2 * self.spec.dim)
            s = self.grid.sum_over_neighbours(i, self._wall_term, zero)
            p_wall = walls.wall_pressure(s[0], s[1], s[2], self.spec.background_pressure)
            self.pressure[i] = p_wall
            self.density[i] = self.eos_density(p_wall)
            if ti.static(self.has_wall_velocity):
                v_avg = ti.Vector.zero(self.position.dtype, self.spec.dim)
                if s[0] > 0.0:
                    for k in ti.static(range(self.spec.dim)):
                        v_avg[k] = s[3 + k] / s[0]
                self.wall_velocity[i] = walls.wall_velocity(v_avg, self.wall_slip[i])

    @ti.kernel
    def force_pass(self):
        g = ti.Vector(self.spec.gravity, dt=self.position.dtype)
        for i in range(self.n_fluid):
            self.acceleration[i] = self.grid.sum_over_neighbours(i, self._force_term, g)

    @ti.func
    def _wrap(self, x):
        for k in ti.static(range(self.spec.dim)):
            if ti.static(self.spec.periodic[k]):
                lo, length = self.spec.domain_lower[k], self.spec.domain_upper[k] - self.spec.domain_lower[k]
                x[k] = lo + (x[k] - lo) - length * ti.floor((x[k] - lo) / length)
        return x

    @ti.kernel
    def _kick_drift(self, dt: ti.f64):
        for i in range(self.n_fluid):
            v = self.velocity[i] + 0.5 * dt * self.acceleration[i]
            self.velocity[i] = v
            self.position[i] = self._wrap(self.position[i] + 0.5 * dt * v)

    @ti.kernel
    def _density_drift(self, dt: ti.f64):
        for i in range(self.n_fluid):
            self.density[i] += dt * self.density_rate[i]
            self.position[i] = self._wrap(self.position[i] + 0.5 * dt * self.velocity[i])

    @ti.kernel
    def _kick(self, dt: ti.f64):
        for i in range(self.n_fluid):
            self.velocity[i] += 0.5 * dt * self.acceleration[i]

    @ti.kernel
    def _reduce(self):
        self.max_speed2[None] = 0.0
        self.max_accel2[None] = 0.0
        self.kinetic_energy[None] = 0.0
        self.max_density_error[None] = 0.0
        for i in range(self.n_fluid):
            v2 = self.velocity[i].norm_sqr()
            ti.atomic_max(self.max_speed2[None], v2)
            ti.atomic_max(self.max_accel2[None], self.acceleration[i].norm_sqr())
            self.kinetic_energy[None] += 0.5 * self.spec.mass * ti.cast(v2, ti.f64)
            ti.atomic_max(self.max_density_error[None], ti.abs(self.density[i] / self.spec.rho0 - 1.0))

    # ---------------------------------------------------------------------------------- one time step
    def compute_forces(self):
        """Pressure, wall extrapolation and accelerations at the current positions."""
        self.grid.build()
        self.pressure_pass()
        self.force_pass()

    def step(self, dt: float):
        self._kick_drift(dt)
        self.grid.build()
        self.density_pass()
        self._density_drift(dt)
        self.compute_forces()
        self._kick(dt)

    def reductions(self) -> dict[str, float]:
        self._reduce()
        return {
            "max_speed": math.sqrt(float(self.max_speed2[None])),
            "max_acceleration": math.sqrt(float(self.max_accel2[None])),
            "kinetic_energy": float(self.kinetic_energy[None]),
            "max_density_error": float(self.max_density_error[None]),
        }

    def stable_dt(self, cfl: float, force_cfl: float, viscous_cfl: float, reductions: dict) -> float:
        """dt from the acoustic, force and viscous limits (Monaghan 1992; Morris et al. 1997)."""
        h = self.spec.h
        dt = cfl * h / (self.spec.c0 + reductions["max_speed"])
        if reductions["max_acceleration"] > 0.0:
            dt = min(dt, force_cfl * math.sqrt(h / reductions["max_acceleration"]))
        nu = self.spec.viscous_diffusivity
        if nu > 0.0:
            dt = min(dt, viscous_cfl * h * h / nu)
        return dt

    def neighbour_statistics(self) -> tuple[float, int]:
        """Mean and largest neighbour count of fluid particles (for the start-up summary)."""
        self.grid.build()
        self._count_neighbours()
        counts = self.density_rate.to_numpy()[: self.n_fluid]
        return float(counts.mean()), int(counts.max())

    @ti.func
    def _one(self, i, j, r_ij, r2):
        return 1.0

    @ti.kernel
    def _count_neighbours(self):
        for i in range(self.n_fluid):
            self.density_rate[i] = self.grid.sum_over_neighbours(i, self._one, 0.0)
