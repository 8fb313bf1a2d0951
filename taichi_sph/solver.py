"""The WCSPH solver, assembled from the case's physics spec.

A frozen ``PhysicsSpec`` decides which terms exist. Each pass is one Taichi kernel whose pair term is a sum
of the enabled effects, chosen with ``ti.static``: a term that is off is never compiled, its factory is
never called, and the fields only it needs are not allocated. ``Solver.passes`` lists what a run uses.

Time integration (numerics.integrator):
- "symplectic" (default): a position-Verlet (kick-drift-kick) symplectic scheme, second order, with one
  density pass and one force pass per step (Verlet 1967; the half-step density update follows Zhang, Hu &
  Adams 2017, J. Comput. Phys. 335):
    v^{n+1/2} = v^n + dt/2 a^n,  x^{n+1/2} = x^n + dt/2 v^{n+1/2}
    rho^{n+1} = rho^n + dt (d rho/dt)(x^{n+1/2}, v^{n+1/2})
    x^{n+1}   = x^{n+1/2} + dt/2 v^{n+1/2}
    a^{n+1}   = a(x^{n+1}, rho^{n+1}, v^{n+1/2}),  v^{n+1} = v^{n+1/2} + dt/2 a^{n+1}
- "verlet": the leapfrog of Crespo et al. (2015, Comput. Phys. Commun. 187, eq. 17-19), one pass per step
  that gives a^n and (d rho/dt)^n together, both at (x^n, v^n, rho^n):
    x^{n+1}   = x^n + dt v^n + dt^2/2 a^n
    v^{n+1}   = v^{n-1} + (dt_{n-1} + dt) a^n,  rho^{n+1} = rho^{n-1} + (dt_{n-1} + dt) (d rho/dt)^n
  (their 2 dt, written for a step that changes), and every numerics.verlet_reset_interval steps, at the
  first step and after every frame a first-order step v^{n+1} = v^n + dt a^n, rho^{n+1} = rho^n + dt (d rho/dt)^n,
  which couples the leapfrog's two interleaved time levels again. Its acoustic stability limit is half the
  symplectic scheme's (omega dt < 1 against 2), and a damping term makes its second level grow between
  the resets: it suits flows without strong viscous terms.

Every step first keeps the state it starts from on the device (``previous_fields``): a step that trips a
guardrail is reported with it.
"""

import math
from dataclasses import dataclass

import numpy as np
import taichi as ti

from .config import Config
from .grid import SERIAL_BELOW
from .kernels import make_kernel
from .neighbours import NeighbourList
from .parameters import Derived
from .physics import bed_drag, continuity, density_diffusion, eos, hydrostatic, pressure, turbulence, viscosity, walls
from .scenes import Scene

REDUCTION_CHUNKS = 2048  # fixed chunks of the per-step reductions: the same sums on any number of threads; Taichi
# hands a thread at least 512 iterations of a loop at a time, so fewer chunks would all go to one thread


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
    turbulence: str | None = None         # "mixing_length", "smagorinsky" or None
    kappa: float = 0.41
    z0: float = 0.0
    strain: str = "du_dz"
    smagorinsky_constant: float = 0.15
    filter_width: float = 0.0
    isotropic_constant: float = 0.0066
    surface_column_width: float = 0.0
    isotropic_part: bool = True
    hydrostatic_surface: float | None = None  # still-water level of the hydrostatic split, or None
    bed_drag: tuple | None = None         # (Cd, Rd, ds, streamwise_only) or None
    neighbour_skin: float = 0.05          # Verlet-list skin as a fraction of the support
    integrator: str = "symplectic"        # "symplectic" or "verlet" (module docstring)
    verlet_reset_interval: int = 40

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
            turbulence=None if config.turbulence.model == "none" else config.turbulence.model,
            kappa=config.turbulence.kappa, z0=config.turbulence.z0, strain=config.turbulence.strain,
            smagorinsky_constant=config.turbulence.smagorinsky_constant,
            filter_width=config.turbulence.filter_width or derived.dp,
            isotropic_constant=config.turbulence.isotropic_constant,
            surface_column_width=config.turbulence.surface_columns or derived.support,
            isotropic_part=config.turbulence.isotropic_part,
            hydrostatic_surface=max(b.upper[-1] for b in config.fluid_blocks) if config.fluid.hydrostatic_split else None,
            bed_drag=(config.bed_drag.drag_coefficient, config.bed_drag.zone_thickness,
                      config.bed_drag.sphere_diameter, config.bed_drag.velocity == "streamwise")
            if config.bed_drag.enabled else None,
            neighbour_skin=config.numerics.neighbour_skin,
            integrator=config.numerics.integrator, verlet_reset_interval=config.numerics.verlet_reset_interval,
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
    def has_turbulence(self) -> bool:
        return self.turbulence is not None

    @property
    def has_mixing_length(self) -> bool:
        return self.turbulence == "mixing_length"

    @property
    def has_hydrostatic_split(self) -> bool:
        return self.hydrostatic_surface is not None

    @property
    def has_bed_drag(self) -> bool:
        return self.bed_drag is not None

    @property
    def leapfrog(self) -> bool:
        return self.integrator == "verlet"

    @property
    def viscous(self) -> bool:
        return self.has_laminar or self.has_artificial or self.has_turbulence

    @property
    def viscous_diffusivity(self) -> float:
        """Largest kinematic viscosity in the viscous time-step limit (eddy viscosity joins it here)."""
        return self.laminar_viscosity or 0.0


@ti.func
def _is_nan(x):
    """x (an f64) is a NaN, tested on its bits: Taichi compiles with fast math, under which x != x is false."""
    bits = ti.bit_cast(x, ti.u64)
    return ((bits >> ti.u64(52)) & ti.u64(0x7FF)) == ti.u64(0x7FF) and (bits & ti.u64(0xFFFFFFFFFFFFF)) != ti.u64(0)


@ti.func
def _max_keeping_nan(a, b):
    """max(a, b) of f64 values, and NaN if either is NaN (ti.max would drop it, and the guardrails look for it)."""
    out = a
    if not _is_nan(a) and (b > a or _is_nan(b)):  # a NaN, once in, stays
        out = b
    return out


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
        self.pressure_term = ti.field(real, self.n)  # p / rho^2 of the pair forces (p' with the hydrostatic split)
        self.kind = ti.field(ti.i8, self.n)
        # fields only some effects need
        self.wall_velocity = ti.Vector.field(dim, real, self.n) if (self.n_wall and spec.viscous) else None
        self.wall_slip = ti.field(ti.i8, self.n) if (self.n_wall and spec.viscous) else None
        self.has_wall_velocity = self.wall_velocity is not None
        # with the hydrostatic split the pair forces use p' = p - p_h(z); `pressure` keeps the full pressure
        self.pair_pressure = ti.field(real, self.n) if spec.has_hydrostatic_split else self.pressure
        if spec.has_turbulence:  # the closure fills these in its own pass before the forces
            self.eddy_viscosity = ti.field(real, self.n)
            self.turbulent_stress = ti.Matrix.field(dim, dim, real, self.n)  # tau / rho [m^2/s^2]
            self.velocity_gradient = ti.Matrix.field(dim, dim, real, self.n)
            self.max_eddy_viscosity = ti.field(real, ())
        if spec.has_mixing_length:
            self.mixing_length = ti.field(real, self.n)
            width = spec.domain_upper[0] - spec.domain_lower[0]
            self.n_columns = max(1, int(math.floor(width / spec.surface_column_width)))
            self.column_inv_width = self.n_columns / width
            self.surface = ti.field(real, self.n_columns)

        # --- neighbour list, filled from a cell grid over the domain grown by the wall layers (periodic axes:
        # exactly the domain); capacity 1.5x the neighbours of a uniform lattice within support + skin (+ 3, + a spare column)
        margin = (spec.wall_layers + 1) * spec.dp
        lower = [lo if p else lo - margin for lo, p in zip(spec.domain_lower, spec.periodic)]
        upper = [hi if p else hi + margin for hi, p in zip(spec.domain_upper, spec.periodic)]
        self.serial = self.n < SERIAL_BELOW              # light per-particle loops
        skin = spec.neighbour_skin * spec.support
        radius = (spec.support + skin) / spec.dp
        lattice = math.pi * radius ** 2 if dim == 2 else 4.0 / 3.0 * math.pi * radius ** 3
        self.neighbours = NeighbourList(self.position, self.n, lower, upper, spec.periodic, spec.support, skin,
                                        int(math.ceil(1.5 * lattice)) + 3, n_fluid=self.n_fluid)
        self._neighbours_stale = True
        # pass_timer(name, kernel, *args), when set, runs and times each pass (python -m taichi_sph bench)
        self.pass_timer = None
        self._speed_bound = self._acceleration_bound = 0.0  # |v - c|max and |a|max from the last reductions
        self._moved_bound = 0.0  # how far any particle can have moved since the last build
        self.serial_walls = self.n_wall < 2_000  # neighbour loops over the (few) wall particles

        # --- the pair terms this case uses (a term that is off is never built)
        self.W, self.F = make_kernel(spec.kernel, dim, spec.h)
        self.eos_pressure, self.eos_density = eos.make_eos(spec.rho0, spec.B, spec.gamma, spec.background_pressure)
        self.eta2 = eta2 = 0.001 * spec.h * spec.h  # regularises r -> 0; 0.01 h^2 would weaken the viscous operator by 1%
        self.passes = {"neighbours": ["cell_grid", "verlet_list"], "density": ["continuity"], "forces": ["pressure", "gravity"],
                       "integration": ["leapfrog_verlet (density and forces in one pass)" if spec.leapfrog
                                       else "symplectic_position_verlet"]}
        if spec.density_diffusion is not None:
            self.density_diffusion_rate = density_diffusion.make_density_diffusion(
                spec.density_diffusion, spec.delta, spec.h, spec.c0, eta2, spec.mass, spec.rho0,
                spec.gravity[dim - 1], dim)
            self.passes["density"].append(f"density_diffusion_{spec.density_diffusion}")
        if spec.laminar_viscosity is not None:
            self.laminar_acceleration = viscosity.make_laminar(spec.laminar_viscosity)
            self.passes["forces"].append("laminar_viscosity")
        if spec.artificial_alpha is not None:
            self.artificial_acceleration = viscosity.make_artificial(spec.artificial_alpha, spec.c0, spec.h)
            self.passes["forces"].append("artificial_viscosity")
        if spec.has_turbulence:
            self.eddy_viscosity_of = turbulence.make_eddy_viscosity(
                spec.turbulence, kappa=spec.kappa, z0=spec.z0, bed=spec.domain_lower[dim - 1], strain=spec.strain,
                cs=spec.smagorinsky_constant, filter_width=spec.filter_width,
                isotropic_constant=spec.isotropic_constant, dim=dim)
            self.passes["turbulence"] = (["free_surface_columns"] if spec.has_mixing_length else []) + [
                "velocity_gradient_corrected", f"eddy_viscosity_{spec.turbulence}"]
            self.passes["forces"].append("turbulent_stress")
        if spec.has_bed_drag:
            cd, rd, ds, streamwise = spec.bed_drag
            self.bed_drag_acceleration = bed_drag.make_bed_drag(cd, rd, ds, spec.dp, spec.domain_lower[dim - 1],
                                                                streamwise, dim)
            self.passes["forces"].append("bed_drag")
        if spec.has_hydrostatic_split:
            self.hydrostatic_pressure, self.hydrostatic_acceleration = hydrostatic.make_hydrostatic(
                spec.rho0, spec.B, spec.gamma, spec.gravity[dim - 1], spec.hydrostatic_surface, dim)
            self.passes["forces"].append("hydrostatic_split")
        if self.n_wall:
            self.passes["walls"] = ["adami_pressure"] + (["adami_velocity"] if spec.viscous else [])
        self.load_state(scene.position, scene.velocity, scene.density, np.zeros_like(scene.position))
        self.kind.from_numpy(scene.kind)
        if self.wall_slip is not None:
            self.wall_slip.from_numpy(scene.wall_slip)
        self._allocate_previous()
        self._reduction = np.zeros(5 + 4 * dim)
        self._reduced = False  # True when _reduction holds the reductions of the current state
        # the reductions run in fixed chunks, one row of results each (serially: in one)
        self._reduction_chunks = 1 if self.serial else REDUCTION_CHUNKS
        self._reduction_chunk = max(1, -(-self.n_fluid // self._reduction_chunks))
        self._partial = ti.Vector.field(5 + 4 * dim, ti.f64, self._reduction_chunks)

    # ------------------------------------------------------------------------------------ state I/O
    def load_state(self, position, velocity, density, acceleration):
        self.renew_neighbours()  # as after a frame: verlet recomputes (d rho/dt)^n, not part of a frame
        self._reduced = False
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
        } | self.turbulence_state()

    def turbulence_state(self) -> dict[str, np.ndarray]:
        if not self.spec.has_turbulence:
            return {}
        grad = self.velocity_gradient.to_numpy()
        out = {"eddy_viscosity": self.eddy_viscosity.to_numpy(),
               "vorticity": grad[:, 0, self.spec.dim - 1] - grad[:, self.spec.dim - 1, 0]}
        if self.spec.has_mixing_length:
            out["mixing_length"] = self.mixing_length.to_numpy()
        return out

    # ------------------------------------------------------------------------------------ pair terms
    @ti.func
    def _density_term(self, i, j, r_ij, r2):
        return self._density_rate(i, j, r_ij, r2, r_ij * self.F(ti.sqrt(r2)))

    @ti.func
    def _density_rate(self, i, j, r_ij, r2, grad_w):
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
        return self._pair_acceleration(i, j, r_ij, r2, r_ij * self.F(ti.sqrt(r2)))

    @ti.func
    def _interaction_term(self, i, j, r_ij, r2):
        """verlet: (d rho/dt, a) of one pair, sharing the kernel gradient."""
        grad_w = r_ij * self.F(ti.sqrt(r2))
        acc = self._pair_acceleration(i, j, r_ij, r2, grad_w)
        out = ti.Vector.zero(self.position.dtype, self.spec.dim + 1)
        out[0] = self._density_rate(i, j, r_ij, r2, grad_w)
        for k in ti.static(range(self.spec.dim)):
            out[1 + k] = acc[k]
        return out

    @ti.func
    def _pair_acceleration(self, i, j, r_ij, r2, grad_w):
        rho_i, rho_j = self.density[i], self.density[j]
        acc = pressure.pressure_acceleration(self.spec.mass, self.pressure_term[i], self.pressure_term[j], grad_w)
        if ti.static(self.spec.viscous):
            u_ij = self.velocity[i] - self._neighbour_velocity(j)
            inv_rho_sum, inv_r2 = 1.0 / (rho_i + rho_j), 1.0 / (r2 + self.eta2)
            if ti.static(self.spec.has_laminar):
                acc += self.laminar_acceleration(self.spec.mass, inv_rho_sum, inv_r2, r_ij, grad_w, u_ij)
            if ti.static(self.spec.has_artificial):
                acc += self.artificial_acceleration(self.spec.mass, inv_rho_sum, inv_r2, r_ij, grad_w, u_ij)
        if ti.static(self.spec.has_turbulence):
            acc += turbulence.turbulent_acceleration(self.spec.mass, self.turbulent_stress[i], rho_i,
                                                     self.turbulent_stress[j], rho_j, grad_w)
        return acc

    @ti.func
    def _wall_term(self, i, j, r_ij, r2):
        """Sums for the Adami et al. (2012) extrapolation onto wall particle i from fluid particle j."""
        out = ti.Vector.zero(self.position.dtype, 3 + 2 * self.spec.dim)
        if j < self.n_fluid:
            w = self.W(ti.sqrt(r2))
            rho_j = self.density[j]
            out[0] = w
            out[1] = self.pair_pressure[j] * w  # fluid pressure from the first loop of pressure_pass
            g_dot_r = 0.0
            for k in ti.static(range(self.spec.dim)):
                # with the hydrostatic split the weight is carried by p_h: only gravity along the bed remains
                if ti.static(not (self.spec.has_hydrostatic_split and k == self.spec.dim - 1)):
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
            self.density_rate[i] = self.neighbours.sum_over_neighbours(i, self._density_term, 0.0)

    @ti.kernel
    def pressure_pass(self, drift_dt: ti.f64):
        """Fluid pressure from the EOS; wall pressure (and velocity) extrapolated from the fluid. With drift_dt > 0
        the symplectic step's density update and second half drift come first (rho += dt d rho/dt, x += dt/2 v)."""
        dim = ti.static(self.spec.dim)
        ti.loop_config(serialize=self.serial)
        for i in range(self.n_fluid):
            if drift_dt > 0.0:
                self.density[i] += drift_dt * self.density_rate[i]
                self.position[i] = self._wrap(self.position[i] + 0.5 * drift_dt * self.velocity[i])
            rho = self.density[i]
            p = self.eos_pressure(rho)
            self.pressure[i] = p
            if ti.static(self.spec.has_hydrostatic_split):
                self.pair_pressure[i] = p - self.hydrostatic_pressure(self.position[i][dim - 1])
            self.pressure_term[i] = pressure.pressure_term(self.pair_pressure[i], rho)
        ti.loop_config(serialize=self.serial_walls)
        for i in range(self.n_fluid, self.n):
            zero = ti.Vector.zero(self.position.dtype, 3 + 2 * self.spec.dim)
            s = self.neighbours.sum_over_neighbours(i, self._wall_term, zero)
            if ti.static(self.spec.has_hydrostatic_split):
                p_h = self.hydrostatic_pressure(self.position[i][dim - 1])
                p_pair = walls.wall_pressure(s[0], s[1], s[2], -p_h)
                self.pair_pressure[i] = p_pair
                self.pressure[i] = p_pair + p_h
                self.density[i] = self.eos_density(p_pair + p_h)
            else:
                p_wall = walls.wall_pressure(s[0], s[1], s[2], self.spec.background_pressure)
                self.pressure[i] = p_wall
                self.density[i] = self.eos_density(p_wall)
            self.pressure_term[i] = pressure.pressure_term(self.pair_pressure[i], self.density[i])
            if ti.static(self.has_wall_velocity):
                v_avg = ti.Vector.zero(self.position.dtype, self.spec.dim)
                if s[0] > 0.0:
                    for k in ti.static(range(self.spec.dim)):
                        v_avg[k] = s[3 + k] / s[0]
                self.wall_velocity[i] = walls.wall_velocity(v_avg, self.wall_slip[i])

    @ti.func
    def _gradient_term(self, i, j, r_ij, r2):
        """Sums for the velocity gradient G (first dim rows) and the correction matrix M (last dim rows)."""
        dim = ti.static(self.spec.dim)
        out = ti.Matrix.zero(self.position.dtype, 2 * dim, dim)
        grad_w = r_ij * self.F(ti.sqrt(r2))
        volume = self.spec.mass / self.density[j]
        dv = self._neighbour_velocity(j) - self.velocity[i]
        for k, l in ti.static(ti.ndrange(dim, dim)):
            out[k, l] = volume * dv[k] * grad_w[l]
            out[dim + k, l] = -volume * r_ij[k] * grad_w[l]
        return out

    @ti.func
    def _stress_average_term(self, i, j, r_ij, r2):
        dim = ti.static(self.spec.dim)
        out = ti.Matrix.zero(self.position.dtype, dim + 1, dim)
        if j < self.n_fluid:
            w = self.W(ti.sqrt(r2))
            for k, l in ti.static(ti.ndrange(dim, dim)):
                out[k, l] = w * self.turbulent_stress[j][k, l]
            out[dim, 0] = w
        return out

    @ti.func
    def _surface_column(self, x):
        """Index of the free-surface column holding position x (clamped to the domain)."""
        c = ti.cast(ti.floor((x[0] - self.spec.domain_lower[0]) * self.column_inv_width), ti.i32)
        return ti.min(ti.max(c, 0), self.n_columns - 1)

    @ti.kernel
    def turbulence_pass(self):
        """Free surface per column (mixing length), corrected velocity gradient, eddy viscosity, tau/rho."""
        dim = ti.static(self.spec.dim)
        if ti.static(self.spec.has_mixing_length):
            ti.loop_config(serialize=True)
            for c in range(self.n_columns):
                self.surface[c] = self.spec.domain_lower[dim - 1]
            ti.loop_config(serialize=self.serial)
            for i in range(self.n_fluid):
                c = self._surface_column(self.position[i])
                ti.atomic_max(self.surface[c], self.position[i][dim - 1] + 0.5 * self.spec.dp)
        self.max_eddy_viscosity[None] = 0.0
        for i in range(self.n_fluid):
            sums = self.neighbours.sum_over_neighbours(i, self._gradient_term, ti.Matrix.zero(self.position.dtype, 2 * dim, dim))
            g = ti.Matrix.zero(self.position.dtype, dim, dim)
            m = ti.Matrix.zero(self.position.dtype, dim, dim)
            for k, l in ti.static(ti.ndrange(dim, dim)):
                g[k, l] = sums[k, l]
                m[k, l] = sums[dim + k, l]
            grad_v = g
            if ti.abs(m.determinant()) > 0.25:
                grad_v = g @ m.inverse()
            surface = 0.0
            if ti.static(self.spec.has_mixing_length):
                c = self._surface_column(self.position[i])
                surface = self.surface[c]
            s, nu_t, k_turb, l_m = self.eddy_viscosity_of(grad_v, self.position[i][dim - 1], surface)
            self.velocity_gradient[i] = grad_v
            self.eddy_viscosity[i] = nu_t
            stress = 2.0 * nu_t * s
            if ti.static(self.spec.isotropic_part):
                stress -= (2.0 / 3.0) * k_turb * ti.Matrix.identity(self.position.dtype, dim)
            self.turbulent_stress[i] = stress
            ti.atomic_max(self.max_eddy_viscosity[None], nu_t)
            if ti.static(self.spec.has_mixing_length):
                self.mixing_length[i] = l_m
        ti.loop_config(serialize=self.serial_walls)
        for i in range(self.n_fluid, self.n):  # walls carry the Shepard average of the fluid stress
            sums = self.neighbours.sum_over_neighbours(i, self._stress_average_term, ti.Matrix.zero(self.position.dtype, dim + 1, dim))
            stress = ti.Matrix.zero(self.position.dtype, dim, dim)
            if sums[dim, 0] > 0.0:
                for k, l in ti.static(ti.ndrange(dim, dim)):
                    stress[k, l] = sums[k, l] / sums[dim, 0]
            self.turbulent_stress[i] = stress

    @ti.func
    def _particle_acceleration(self, i, acc):
        """acc + the terms that need no neighbours (bed drag, the hydrostatic split's body force)."""
        if ti.static(self.spec.has_bed_drag):
            acc += self.bed_drag_acceleration(self.velocity[i], self.position[i][self.spec.dim - 1])
        if ti.static(self.spec.has_hydrostatic_split):
            acc += self.hydrostatic_acceleration(self.position[i][self.spec.dim - 1], self.density[i])
        return acc

    @ti.kernel
    def force_pass(self):
        g = ti.Vector(self.spec.gravity, dt=self.position.dtype)
        for i in range(self.n_fluid):
            self.acceleration[i] = self._particle_acceleration(i, self.neighbours.sum_over_neighbours(i, self._force_term, g))

    @ti.kernel
    def interaction_pass(self):
        """verlet: density rate and acceleration in one neighbour loop."""
        dim = ti.static(self.spec.dim)
        start = ti.Vector.zero(self.position.dtype, dim + 1)
        for k in ti.static(range(dim)):
            start[1 + k] = self.spec.gravity[k]
        for i in range(self.n_fluid):
            s = self.neighbours.sum_over_neighbours(i, self._interaction_term, start)
            acc = ti.Vector.zero(self.position.dtype, dim)
            for k in ti.static(range(dim)):
                acc[k] = s[1 + k]
            self.density_rate[i] = s[0]
            self.acceleration[i] = self._particle_acceleration(i, acc)

    @ti.func
    def _wrap(self, x):
        for k in ti.static(range(self.spec.dim)):
            if ti.static(self.spec.periodic[k]):
                lo, length = self.spec.domain_lower[k], self.spec.domain_upper[k] - self.spec.domain_lower[k]
                x[k] = lo + (x[k] - lo) - length * ti.floor((x[k] - lo) / length)
        return x

    @ti.func
    def _keep_wall_state(self):
        """previous = current for the walls' density and pressure (all a wall particle's state that changes)."""
        ti.loop_config(serialize=self.serial)  # a light loop
        for i in range(self.n_fluid, self.n):
            for k in ti.static(range(len(self._wall_pairs))):
                self._wall_pairs[k][0][i] = self._wall_pairs[k][1][i]

    @ti.func
    def _keep_fluid_state(self, i):
        for k in ti.static(range(len(self._fluid_pairs))):
            self._fluid_pairs[k][0][i] = self._fluid_pairs[k][1][i]

    @ti.kernel
    def _kick_drift(self, dt: ti.f64):
        self._keep_wall_state()
        ti.loop_config(serialize=self.serial)
        for i in range(self.n_fluid):
            self._keep_fluid_state(i)
            v = self.velocity[i] + 0.5 * dt * self.acceleration[i]
            self.velocity[i] = v
            self.position[i] = self._wrap(self.position[i] + 0.5 * dt * v)

    @ti.kernel
    def _kick(self, dt: ti.f64, out: ti.types.ndarray(dtype=ti.f64, ndim=1)):
        """The closing half kick, then the reductions of the state it leaves (one launch)."""
        ti.loop_config(serialize=self.serial)
        for i in range(self.n_fluid):
            self.velocity[i] += 0.5 * dt * self.acceleration[i]
        self._reduce_into(out)

    @ti.kernel
    def _verlet_update(self, dt: ti.f64, span: ti.f64):
        """x^{n+1} = x^n + dt v^n + dt^2/2 a^n; v and rho over ``span`` from the other level
        (span = dt_{n-1} + dt), or from this one (span = dt: the first-order step, its other level is this one).
        The other level, v^{n-1} and rho^{n-1}, is the state the last step started from: previous_fields, read
        before this step keeps its own start there."""
        self._keep_wall_state()
        first_order = span == dt
        v_level = ti.static(self.previous_fields["velocity"])
        rho_level = ti.static(self.previous_fields["density"])
        ti.loop_config(serialize=self.serial)
        for i in range(self.n_fluid):
            v, a, rho = self.velocity[i], self.acceleration[i], self.density[i]
            v_from, rho_from = v, rho
            if not first_order:
                v_from, rho_from = v_level[i], rho_level[i]
            self._keep_fluid_state(i)
            self.position[i] = self._wrap(self.position[i] + dt * v + 0.5 * dt * dt * a)
            self.velocity[i] = v_from + span * a
            self.density[i] = rho_from + span * self.density_rate[i]

    @ti.kernel
    def _reduce(self, out: ti.types.ndarray(dtype=ti.f64, ndim=1)):
        self._reduce_into(out)

    @ti.func
    def _reduce_into(self, out: ti.template()):
        """out = max |v|^2, max |a|^2, kinetic energy, max |rho/rho0 - 1|, sum v_x, then min and max of each
        coordinate, then of each velocity component, written straight into a numpy array (a kernel's return value costs ~60 us more to read).
        The threads reduce fixed chunks of particles into rows of their own, then one thread the rows: the same
        sums in the same order on any number of threads, and no atomics (the threads' atomic max/min on the
        same few values contend: at 340k particles on 2 threads 74 ms against 3 ms serially)."""
        dim = ti.static(self.spec.dim)
        ti.loop_config(serialize=self.serial)
        for c in range(self._reduction_chunks):
            r = self._reduction_start()
            for i in range(c * self._reduction_chunk, ti.min((c + 1) * self._reduction_chunk, self.n_fluid)):
                v2 = ti.cast(self.velocity[i].norm_sqr(), ti.f64)
                x = ti.Vector.zero(ti.f64, 5 + 4 * dim)
                x[0], x[1], x[2] = v2, ti.cast(self.acceleration[i].norm_sqr(), ti.f64), 0.5 * self.spec.mass * v2
                x[3] = ti.cast(ti.abs(self.density[i] / self.spec.rho0 - 1.0), ti.f64)
                x[4] = ti.cast(self.velocity[i][0], ti.f64)
                for k in ti.static(range(dim)):
                    x[5 + k] = x[5 + dim + k] = ti.cast(self.position[i][k], ti.f64)
                    x[5 + 2 * dim + k] = x[5 + 3 * dim + k] = ti.cast(self.velocity[i][k], ti.f64)
                r = self._combine(r, x)
            self._partial[c] = r
        ti.loop_config(serialize=True)
        for _ in range(1):
            r = self._reduction_start()
            for c in range(self._reduction_chunks):
                r = self._combine(r, self._partial[c])
            for k in ti.static(range(5 + 4 * dim)):
                out[k] = r[k]

    @ti.func
    def _reduction_start(self):
        dim = ti.static(self.spec.dim)
        r = ti.Vector.zero(ti.f64, 5 + 4 * dim)
        for k in ti.static(range(dim)):
            for base in ti.static((5, 5 + 2 * dim)):  # positions, velocities
                r[base + k] = 1e300
                r[base + dim + k] = -1e300
        return r

    @ti.func
    def _combine(self, r, x):
        """Reductions r and x combined: maxima (keeping a NaN), sums, then the coordinates' minima and maxima."""
        dim = ti.static(self.spec.dim)
        for k in ti.static((0, 1, 3)):
            r[k] = _max_keeping_nan(r[k], x[k])
        for k in ti.static((2, 4)):
            r[k] += x[k]
        for k in ti.static(range(dim)):  # a NaN position comes with a NaN velocity: the speed keeps it
            for base in ti.static((5, 5 + 2 * dim)):  # positions, velocities
                r[base + k] = ti.min(r[base + k], x[base + k])
                r[base + dim + k] = ti.max(r[base + dim + k], x[base + dim + k])
        return r

    # ---------------------------------------------------------------------------------- one time step
    def renew_neighbours(self):
        """Make the next step start afresh, as a run restarted here would: rebuild the neighbour list (and,
        verlet, recompute a^n and (d rho/dt)^n with it, then take the first-order step). Called after every
        frame, so that a restart repeats the run."""
        self._neighbours_stale = True
        self._steps_since_reset = 0
        self._dt_previous = 0.0
        self._rates_stale = self.spec.leapfrog

    def _update_neighbours(self, dt: float, still_to_move: float):
        """Rebuild the list unless no particle can get half the skin away from where it was at the last build,
        relative to the others, by the end of this step. A particle moves at most dt (|v - c|max + dt/2 |a|max)
        in a step relative to a common velocity c (_relative_speed_bound);
        ``still_to_move`` is the part of that still to come after the passes that use the list now."""
        this_step = dt * (self._speed_bound + 0.5 * dt * self._acceleration_bound)
        if self._neighbours_stale or self._moved_bound + this_step > 0.5 * self.neighbours.skin:
            self._build_neighbours(still_to_move=still_to_move * this_step)
        else:
            self._moved_bound += this_step

    def _build_neighbours(self, still_to_move: float = 0.0):
        self._pass("neighbours", self.neighbours.build)
        self._neighbours_stale = False
        self._moved_bound = still_to_move

    def compute_forces(self, drift_dt: float = 0.0):
        """Pressure, wall extrapolation, eddy viscosity and accelerations at the current positions (verlet:
        and the density rate, in the same pass); ``drift_dt``: see pressure_pass."""
        if self._neighbours_stale:
            self._build_neighbours()
        self._pass("pressure_and_walls", self.pressure_pass, drift_dt)
        if self.spec.has_turbulence:
            self._pass("turbulence", self.turbulence_pass)
        if self.spec.leapfrog:
            self._pass("forces", self.interaction_pass)
            self._rates_stale = False
        else:
            self._pass("forces", self.force_pass)

    def _pass(self, name: str, kernel, *args):
        if self.pass_timer is None:
            return kernel(*args)
        return self.pass_timer(name, kernel, *args)

    def step(self, dt: float):
        """Advance by dt; the state the step starts from is kept first (``remembered_state``)."""
        if self.spec.leapfrog:
            self._leapfrog_step(dt)
            return
        self._pass("integration", self._kick_drift, dt)
        # the density pass runs here, the force pass after the second half drift: the list must hold for both
        self._update_neighbours(dt, still_to_move=0.5)
        self._pass("density", self.density_pass)
        self.compute_forces(drift_dt=dt)  # rho^{n+1}, x^{n+1}, then the forces there
        self._pass("integration", self._kick, dt, self._reduction)
        self._reduced = True

    def _leapfrog_step(self, dt: float):
        if self._rates_stale:  # a loaded state: (d rho/dt)^n and a^n from it
            self.compute_forces()
        first_order = self._steps_since_reset % self.spec.verlet_reset_interval == 0
        self._pass("integration", self._verlet_update, dt, dt if first_order else self._dt_previous + dt)
        self._steps_since_reset += 1
        self._dt_previous = dt
        self._update_neighbours(dt, still_to_move=0.0)
        self.compute_forces()

    def reductions(self) -> dict:
        """Largest speed and acceleration, kinetic energy, bulk velocity and extent of the fluid."""
        r = self._reduction
        if not self._reduced:  # the symplectic step's last kernel has computed them
            self._pass("integration", self._reduce, r)
        self._reduced = False
        dim = self.spec.dim
        self._speed_bound = self._relative_speed_bound(r)
        self._acceleration_bound = math.sqrt(max(r[1], 0.0))
        return {
            "max_speed": math.sqrt(r[0]) if r[0] >= 0 else float("nan"),
            "max_acceleration": math.sqrt(r[1]) if r[1] >= 0 else float("nan"),
            "kinetic_energy": float(r[2]),
            "max_density_error": float(r[3]),
            "bulk_velocity": float(r[4]) / max(self.n_fluid, 1),
            "max_eddy_viscosity": float(self.max_eddy_viscosity[None]) if self.spec.has_turbulence else 0.0,
            "position_min": r[5:5 + dim].copy(),
            "position_max": r[5 + dim:5 + 2 * dim].copy(),
        }

    def _relative_speed_bound(self, r) -> float:
        """A bound on |v_i - c| over all particles for one common velocity c: the list holds particle indices,
        so what must stay under half the skin is how far particles move relative to one another, and
        |d(x_i - x_j)| <= |d x_i - c dt| + |d x_j - c dt|. c is the centre of the box of the velocities (the
        walls' zero included), whose half diagonal bounds |v_i - c|; or c = 0 with |v|max, if less. In the
        dam break's surge (0 to 6 m/s) that is about half of |v|max; a flow that only translates needs no
        rebuilds but for its walls."""
        dim = self.spec.dim
        speed = math.sqrt(max(r[0], 0.0))
        lo, hi = r[5 + 2 * dim:5 + 3 * dim].tolist(), r[5 + 3 * dim:5 + 4 * dim].tolist()  # per step: plain floats
        if self.n_wall:
            lo, hi = [min(v, 0.0) for v in lo], [max(v, 0.0) for v in hi]
        half_diagonal = 0.5 * math.hypot(*(b - a for a, b in zip(lo, hi)))
        return min(speed, half_diagonal) if math.isfinite(half_diagonal) else speed

    def stable_dt(self, cfl: float, force_cfl: float, viscous_cfl: float, reductions: dict) -> float:
        """dt from the acoustic, force and viscous limits (Monaghan 1992; Morris et al. 1997)."""
        h = self.spec.h
        dt = cfl * h / (self.spec.c0 + reductions["max_speed"])
        if reductions["max_acceleration"] > 0.0:
            dt = min(dt, force_cfl * math.sqrt(h / reductions["max_acceleration"]))
        nu = self.spec.viscous_diffusivity + reductions.get("max_eddy_viscosity", 0.0)
        if nu > 0.0:
            dt = min(dt, viscous_cfl * h * h / nu)
        return dt

    def neighbour_statistics(self) -> tuple[float, int]:
        """Mean and largest neighbour count of fluid particles (for the start-up summary)."""
        self._build_neighbours()
        self._count_neighbours()
        counts = self.density_rate.to_numpy()[: self.n_fluid]
        return float(counts.mean()), int(counts.max())

    @ti.func
    def _one(self, i, j, r_ij, r2):
        return 1.0

    @ti.kernel
    def _count_neighbours(self):
        for i in range(self.n_fluid):
            self.density_rate[i] = self.neighbours.sum_over_neighbours(i, self._one, 0.0)

    # ------------------------------------------------------ the last state that passed the guardrails
    def _allocate_previous(self):
        """``previous_fields``: a copy of the particle state, on the device, that the first kernel of every step
        fills with the state the step starts from (no transfer to numpy): a step that trips a guardrail is
        reported with it."""
        def like(f):
            if isinstance(f, ti.MatrixField):
                if f.ndim == 2:
                    return ti.Matrix.field(f.n, f.m, f.dtype, f.shape)
                return ti.Vector.field(f.n, f.dtype, f.shape)
            return ti.field(f.dtype, f.shape)
        names = ["position", "velocity", "acceleration", "density", "pressure"]
        if self.spec.has_turbulence:
            names += ["eddy_viscosity", "velocity_gradient"]
        if self.spec.has_mixing_length:
            names.append("mixing_length")
        self.previous_fields = {name: like(getattr(self, name)) for name in names}
        # fluid particles: every field; wall particles move nothing, they only carry the density and
        # pressure extrapolated from the fluid (their other values are copied once, here)
        self._fluid_pairs = tuple((self.previous_fields[name], getattr(self, name)) for name in names)
        self._wall_pairs = tuple((self.previous_fields[name], getattr(self, name)) for name in ("density", "pressure"))
        for name in names:
            self.previous_fields[name].copy_from(getattr(self, name))

    def remembered_state(self) -> dict[str, np.ndarray]:
        """The state the last step started from, laid out as ``state()``."""
        previous = {name: f.to_numpy() for name, f in self.previous_fields.items()}
        out = {name: previous[name] for name in ("position", "velocity", "density", "pressure", "acceleration")}
        out["kind"] = self.kind.to_numpy()
        if self.spec.has_turbulence:
            grad = previous["velocity_gradient"]
            out |= {"eddy_viscosity": previous["eddy_viscosity"],
                    "vorticity": grad[:, 0, self.spec.dim - 1] - grad[:, self.spec.dim - 1, 0]}
        if self.spec.has_mixing_length:
            out["mixing_length"] = previous["mixing_length"]
        return out
