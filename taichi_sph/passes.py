"""The pair passes of a step, each one Taichi kernel whose pair term is the sum of the effects the spec enables.

An effect that is off (its sub-spec None) is never compiled: its branch is a ``ti.static`` test and its factory
in physics/ is never called. Passes: density (continuity + density diffusion), pressure and walls (EOS; Adami
et al. 2012 extrapolation onto the walls), turbulence (corrected velocity gradient, eddy viscosity, tau/rho),
forces (pressure, viscous and turbulent pair terms, gravity, bed drag, the hydrostatic split's body force), and
for the leapfrog the density rate and forces in one neighbour loop.
"""

import math

import taichi as ti

from .boundaries import FLUID
from .integrators import make_wrap
from .kernels import make_kernel, normalisation
from .physics import bed_drag, continuity, density_diffusion, eos, hydrostatic, pressure, turbulence, viscosity, walls
from .physics import density_relaxation, local_bed, shifting


@ti.data_oriented
class Passes:
    def __init__(self, spec, particles, neighbours, serial: bool, serial_walls: bool):
        self.spec, self.p, self.neighbours = spec, particles, neighbours
        self.serial, self.serial_walls = serial, serial_walls
        self.fluid_end = particles.fluid_capacity  # j < fluid_end: j is a fluid particle
        self.has_wall_velocity = particles.wall_velocity is not None
        dim = spec.dim
        self.W, self.F = make_kernel(spec.kernel, dim, spec.h)
        self.eos_pressure, self.eos_density = eos.make_eos(spec.rho0, spec.B, spec.gamma, spec.background_pressure)
        self.eddy_viscous = spec.has_turbulence and spec.turbulence.operator == "viscous"  # turbulence.operator
        self.eta2 = eta2 = 0.001 * spec.h * spec.h  # regularises r -> 0; 0.01 h^2 would weaken the viscous operator by 1%
        if spec.density_diffusion is not None:
            dd = spec.density_diffusion
            self.density_diffusion_rate = density_diffusion.make_density_diffusion(
                dd.model, dd.delta, spec.h, spec.c0, eta2, spec.mass, spec.rho0, spec.gravity[dim - 1], dim)
        if spec.laminar is not None:
            self.laminar_acceleration = viscosity.make_laminar(spec.laminar.nu)
        if spec.artificial is not None:
            self.artificial_acceleration = viscosity.make_artificial(spec.artificial.alpha, spec.c0, spec.h)
        if spec.has_turbulence:
            t = spec.turbulence
            mixing = spec.has_mixing_length
            self.eddy_viscosity_of = turbulence.make_eddy_viscosity(
                t.name, kappa=t.kappa if mixing else 0.0, z0=t.z0 if mixing else 0.0, bed=spec.domain_lower[dim - 1],
                strain=t.strain if mixing else "strain_rate", cs=0.0 if mixing else t.constant,
                filter_width=spec.dp if mixing else t.filter_width,
                isotropic_constant=0.0 if mixing else t.isotropic_constant, dim=dim, local_bed=True)  # (.., z_b)
            self.max_eddy_viscosity = ti.field(particles.position.dtype, ())
        if spec.has_mixing_length:
            # the free surface per column of the bed: columns along x, and in 3D along y too (a grid of them)
            counts = [max(1, int(math.floor((spec.domain_upper[k] - spec.domain_lower[k]) / spec.turbulence.surface_column_width)))
                      for k in range(dim - 1)]
            self.column_counts = tuple(counts)
            self.column_inv_width = tuple(n / (spec.domain_upper[k] - spec.domain_lower[k]) for k, n in enumerate(counts))
            self.n_columns = math.prod(counts)
            self.surface = ti.field(particles.position.dtype, self.n_columns)
        if spec.bed_drag is not None:
            d = spec.bed_drag
            self.bed_drag_acceleration = bed_drag.make_bed_drag(d.drag_coefficient, d.zone_thickness, d.sphere_diameter,
                                                                spec.dp, spec.domain_lower[dim - 1], d.streamwise_only, dim,
                                                                local_bed=spec.has_local_bed)
            if d.per_column:  # bed_drag.area = column or layer: the water's volume in each bed column's zone, its scale
                real = particles.position.dtype
                counts, widths = bed_drag.bed_columns(spec.domain_lower, spec.domain_upper, d.sphere_diameter)
                self.drag_column_counts, self.drag_column_widths = counts, widths
                self.drag_column_strides = tuple(math.prod(counts[:k]) for k in range(dim - 1))
                self.drag_fraction = bed_drag.make_zone_fraction(d.zone_thickness, spec.dp, spec.domain_lower[dim - 1])
                if d.per_layer:  # and layer by layer in height: nodes dp apart, each of water filling the column
                    self.drag_layer_count = bed_drag.drag_layers(d.zone_thickness, spec.dp)
                    self.drag_zone_volume = spec.dp * math.prod(widths)
                else:
                    self.drag_layer_count, self.drag_zone_volume = 1, d.zone_thickness * math.prod(widths)
                self.drag_layer_span = 2 if d.per_layer else 1  # the layers a particle counts in
                self.drag_volume = ti.field(real, math.prod(counts) * self.drag_layer_count)
                self.drag_scale = ti.field(real, math.prod(counts) * self.drag_layer_count)
                self.drag_scale.fill(1.0)
        if spec.has_side_wall_drag:
            d = spec.bed_drag
            self.side_wall_drag = bed_drag.make_side_wall_drag(d.drag_coefficient, d.zone_thickness, d.sphere_diameter,
                                                               spec.dp, d.side_walls, d.streamwise_only)
        if spec.has_local_bed:  # z_b(x) under a bed that is not flat (geometry.py)
            self.bed_height = local_bed.make_bed_height(spec.local_bed, particles.position.dtype)
        if spec.hydrostatic_split is not None:
            self.hydrostatic_pressure, self.hydrostatic_acceleration = hydrostatic.make_hydrostatic(
                spec.rho0, spec.B, spec.gamma, spec.gravity[dim - 1], spec.hydrostatic_split.surface, dim)
        if spec.has_shifting:  # per fluid slot, filled and used within shifting_pass
            real, n = particles.position.dtype, particles.fluid_capacity
            self.shift_factor = shifting.shift_factor(spec.shifting.coefficient, spec.h)
            self.max_shift = shifting.MAX_SHIFT * spec.dp
            self.in_umbrella = shifting.make_umbrella_test(spec.h)
            self.shift = ti.Vector.field(dim, real, n)            # grad C, then the shift itself
            self.surface_normal = ti.Vector.field(dim, real, n)   # -L grad C / |L grad C|
            self.on_surface = ti.field(ti.i8, n)
            self.smallest_moment = ti.field(real, n)             # the smallest eigenvalue of M
            if spec.shifting.carry_velocity:
                self.shift_velocity_gradient = ti.Matrix.field(dim, dim, real, n)
            self.shift_density_gradient = ti.Vector.field(dim, real, n)
            self.largest_shift = ti.field(real, ())
        if spec.has_density_relaxation:
            self.relaxation_rate = density_relaxation.make_relaxation(
                spec.density_relaxation.reference, spec.density_relaxation.acoustic_times, spec.h, spec.c0)
            self.self_kernel = normalisation(spec.kernel, dim, spec.h)  # W(0) of both kernels: the particle's own term
        # density_pass's sums with a kernel correction: the moments, the continuity rate, the relaxation's row
        self.density_moment_rows = dim + 2 + (1 if spec.has_density_relaxation else 0)
        self.wrap = make_wrap(spec)  # the symplectic step's second half drift (pressure_pass)
        # M of a half-plane of neighbours is about I/2 (det 1/4 in 2D, 1/8 in 3D); below a fifth of that, L = I
        self.correction_determinant = 0.2 * 0.5 ** dim

    # ------------------------------------------------------------------------------------ pair terms
    @ti.func
    def _density_term(self, i, j, r_ij, r2):
        return self._density_rate(i, j, r_ij, r2, r_ij * self.F(ti.sqrt(r2)))

    @ti.func
    def _density_rate(self, i, j, r_ij, r2, grad_w):
        p = self.p
        rate = continuity.continuity_rate(self.spec.mass, p.velocity[i] - p.velocity[j], grad_w)
        if ti.static(self.spec.has_density_diffusion):
            if j < self.fluid_end:  # fluid-fluid pairs only (Fourtakas et al. 2019)
                rate += self.density_diffusion_rate(p.density[i], p.density[j], r_ij, r2, grad_w)
        return rate

    @ti.func
    def _kernel_sum_term(self, j, r, grad_w):
        """V_j W_ij (entry 0) and V_j grad_i W_ij (entries 1..dim) of one pair: the relaxation's sums."""
        volume = self.spec.mass / self.p.density[j]
        out = ti.Vector.zero(self.p.position.dtype, self.spec.dim + 1)
        out[0] = volume * self.W(r)
        for k in ti.static(range(self.spec.dim)):
            out[1 + k] = volume * grad_w[k]
        return out

    @ti.func
    def _relaxation_of(self, i, s):
        """The relaxation's density rate of particle i from the summed _kernel_sum_term s (its own term added)."""
        p = self.p
        gradient = ti.Vector.zero(p.position.dtype, self.spec.dim)
        for k in ti.static(range(self.spec.dim)):
            gradient[k] = s[1 + k]
        kernel_sum = s[0] + self.spec.mass / p.density[i] * self.self_kernel
        return self.relaxation_rate(p.density[i], kernel_sum, gradient.norm())

    @ti.func
    def _density_and_kernel_sum_term(self, i, j, r_ij, r2):
        """The continuity rate (row 0) and _kernel_sum_term (rows 1..dim+1) of one pair."""
        r = ti.sqrt(r2)
        grad_w = r_ij * self.F(r)
        c = self._kernel_sum_term(j, r, grad_w)
        out = ti.Vector.zero(self.p.position.dtype, self.spec.dim + 2)
        out[0] = self._density_rate(i, j, r_ij, r2, grad_w)
        for k in ti.static(range(self.spec.dim + 1)):
            out[1 + k] = c[k]
        return out

    @ti.func
    def _relaxed_density_rate(self, i):
        """The continuity rate of particle i with the kernel-sum relaxation (physics/density_relaxation.py)."""
        dim = ti.static(self.spec.dim)
        s = self.neighbours.sum_over_neighbours(i, self._density_and_kernel_sum_term,
                                                ti.Vector.zero(self.p.position.dtype, dim + 2))
        c = ti.Vector.zero(self.p.position.dtype, dim + 1)
        for k in ti.static(range(dim + 1)):
            c[k] = s[1 + k]
        return s[0] + self._relaxation_of(i, c)

    @ti.func
    def _neighbour_velocity(self, j):
        v = self.p.velocity[j]
        if ti.static(self.has_wall_velocity):
            if j >= self.fluid_end:
                v = self.p.wall_velocity[j]
        return v

    @ti.func
    def _force_term(self, i, j, r_ij, r2):
        return self._pair_acceleration(i, j, r_ij, r2, r_ij * self.F(ti.sqrt(r2)))

    @ti.func
    def _interaction_term(self, i, j, r_ij, r2):
        """leapfrog: (d rho/dt, a) of one pair, sharing the kernel gradient."""
        grad_w = r_ij * self.F(ti.sqrt(r2))
        acc = self._pair_acceleration(i, j, r_ij, r2, grad_w)
        out = ti.Vector.zero(self.p.position.dtype, self.spec.dim + 1)
        out[0] = self._density_rate(i, j, r_ij, r2, grad_w)
        for k in ti.static(range(self.spec.dim)):
            out[1 + k] = acc[k]
        return out

    @ti.func
    def _pressure_acceleration(self, i, j, grad_w):
        p = self.p
        acc = ti.zero(grad_w)
        if ti.static(self.spec.pressure_gradient == "symmetric"):
            acc = pressure.pressure_acceleration(self.spec.mass, p.pressure_term[i], p.pressure_term[j], grad_w)
        elif ti.static(self.spec.pressure_gradient == "corrected"):
            acc = pressure.corrected_acceleration(self.spec.mass / p.density[j], p.pair_pressure[i], p.pair_pressure[j],
                                                  p.density[i], p.correction[i], grad_w)
        else:
            s_j = p.correction_scale[i]  # a wall particle has none: the pair takes the fluid particle's
            if j < self.fluid_end:
                s_j = p.correction_scale[j]
            acc = pressure.renormalised_acceleration(self.spec.mass, p.pressure_term[i], p.pressure_term[j],
                                                     p.correction_scale[i], s_j, grad_w)
        return acc

    @ti.func
    def _viscous_scale(self, i, j):
        """The corrected viscous operator's pair factor: the mean of the two particles' dim / tr(M)."""
        s = self.p.viscous_scale[i]
        if j < self.fluid_end:
            s = 0.5 * (s + self.p.viscous_scale[j])
        return s

    @ti.func
    def _pair_acceleration(self, i, j, r_ij, r2, grad_w):
        p = self.p
        rho_i, rho_j = p.density[i], p.density[j]
        acc = self._pressure_acceleration(i, j, grad_w)
        if ti.static(self.spec.viscous):
            u_ij = p.velocity[i] - self._neighbour_velocity(j)
            inv_rho_sum, inv_r2 = 1.0 / (rho_i + rho_j), 1.0 / (r2 + self.eta2)
            # the Lo & Shao operator: nu0, and with turbulence.operator = viscous the pair's mean nu_t too
            viscous = ti.zero(grad_w)
            if ti.static(self.spec.has_laminar):
                viscous += self.laminar_acceleration(self.spec.mass, inv_rho_sum, inv_r2, r_ij, grad_w, u_ij)
            if ti.static(self.eddy_viscous):
                viscous += turbulence.eddy_viscous_acceleration(self.spec.mass, p.eddy_viscosity[i] + p.eddy_viscosity[j],
                                                                inv_rho_sum, inv_r2, r_ij, grad_w, u_ij)
            if ti.static(self.spec.corrected_viscosity):
                viscous *= self._viscous_scale(i, j)
            acc += viscous
            if ti.static(self.spec.has_artificial):
                acc += self.artificial_acceleration(self.spec.mass, inv_rho_sum, inv_r2, r_ij, grad_w, u_ij)
        if ti.static(self.spec.has_turbulence):
            if ti.static(self.spec.turbulence.operator == "stress"):
                acc += turbulence.turbulent_acceleration(self.spec.mass, p.turbulent_stress[i], rho_i,
                                                         p.turbulent_stress[j], rho_j, grad_w)
            elif ti.static(self.spec.turbulence.isotropic_part):  # the viscous form's -2/3 k I part
                acc += turbulence.isotropic_acceleration(self.spec.mass, p.turbulent_pressure[i], rho_i,
                                                         p.turbulent_pressure[j], rho_j, grad_w)
        return acc

    @ti.func
    def _pressure_x_term(self, i, j, r_ij, r2):
        return self._pressure_acceleration(i, j, r_ij * self.F(ti.sqrt(r2)))[0]

    @ti.func
    def pressure_acceleration_x(self, i):
        """The streamwise acceleration of fluid particle i by the pressure pair forces alone, fluid and wall
        neighbours, as the force pass computes them (the statistics' pressure_pair_stress)."""
        return self.neighbours.sum_over_neighbours(i, self._pressure_x_term, ti.cast(0.0, self.p.position.dtype))

    @ti.func
    def _wall_term(self, i, j, r_ij, r2):
        """Sums for the Adami et al. (2012) extrapolation onto wall particle i from fluid particle j."""
        p = self.p
        out = ti.Vector.zero(p.position.dtype, 3 + 2 * self.spec.dim)
        if j < self.fluid_end:
            w = self.W(ti.sqrt(r2))
            rho_j = p.density[j]
            out[0] = w
            out[1] = p.pair_pressure[j] * w  # fluid pressure from the first loop of pressure_pass
            g_dot_r = 0.0
            for k in ti.static(range(self.spec.dim)):
                # with the hydrostatic split the weight is carried by p_h: only gravity along the bed remains
                if ti.static(not (self.spec.has_hydrostatic_split and k == self.spec.dim - 1)):
                    g_dot_r += self.spec.gravity[k] * r_ij[k]
            out[2] = rho_j * g_dot_r * w
            if ti.static(self.spec.viscous):
                for k in ti.static(range(self.spec.dim)):
                    out[3 + k] = p.velocity[j][k] * w
        return out

    # ---------------------------------------------------------------------------------------- passes
    @ti.kernel
    def density_pass(self):
        """The continuity rate; with a kernel correction and the symplectic step also the moments M and C, in the
        same neighbour loop, at x^{n+1/2} (the force pass uses them at x^{n+1}: half a step's motion apart, a few
        thousandths of dp at the acoustic CFL, where M changes by less than that)."""
        p = self.p
        dim = ti.static(self.spec.dim)
        if ti.static(self.spec.has_kernel_correction and not self.spec.leapfrog):
            for i in range(p.count[None]):
                sums = self.neighbours.sum_over_neighbours(i, self._density_and_moment_term,
                                                           ti.Matrix.zero(p.position.dtype, self.density_moment_rows, dim))
                rate = 0.0
                if self._driven(i):
                    rate = sums[dim + 1, 1]
                    if ti.static(self.spec.has_density_relaxation):
                        c = ti.Vector.zero(p.position.dtype, dim + 1)
                        c[0] = sums[dim + 1, 0]
                        for k in ti.static(range(dim)):
                            c[1 + k] = sums[dim + 2, k]
                        rate += self._relaxation_of(i, c)
                p.density_rate[i] = rate
                self._store_correction(i, sums)
        else:
            for i in range(p.count[None]):
                rate = 0.0
                if self._driven(i):
                    if ti.static(self.spec.has_density_relaxation):
                        rate = self._relaxed_density_rate(i)
                    else:
                        rate = self.neighbours.sum_over_neighbours(i, self._density_term, 0.0)
                p.density_rate[i] = rate

    @ti.func
    def _density_and_moment_term(self, i, j, r_ij, r2):
        """_moment_term's rows, the continuity rate in row dim + 1, column 1, and with the kernel-sum relaxation
        V_j W_ij in row dim + 1, column 0 and V_j grad_i W_ij in row dim + 2."""
        dim = ti.static(self.spec.dim)
        moment = self._moment_term(i, j, r_ij, r2)
        out = ti.Matrix.zero(self.p.position.dtype, self.density_moment_rows, dim)
        for k, l in ti.static(ti.ndrange(dim + 2, dim)):
            out[k, l] = moment[k, l]
        r = ti.sqrt(r2)
        grad_w = r_ij * self.F(r)
        out[dim + 1, 1] = self._density_rate(i, j, r_ij, r2, grad_w)
        if ti.static(self.spec.has_density_relaxation):
            c = self._kernel_sum_term(j, r, grad_w)
            out[dim + 1, 0] = c[0]
            for k in ti.static(range(dim)):
                out[dim + 2, k] = c[1 + k]
        return out

    @ti.kernel
    def pressure_pass(self, drift_dt: ti.f64):
        """Fluid pressure from the EOS; wall pressure (and velocity) extrapolated from the fluid. With drift_dt > 0
        the symplectic step's density update and second half drift come first (rho += dt d rho/dt, x += dt/2 v)."""
        p = self.p
        dim = ti.static(self.spec.dim)
        ti.loop_config(serialize=self.serial)
        for i in range(p.count[None]):
            if drift_dt > 0.0:
                p.density[i] += drift_dt * p.density_rate[i]
                p.position[i] = self.wrap(p.position[i] + 0.5 * drift_dt * p.velocity[i])
            rho = p.density[i]
            pi = self.eos_pressure(rho)
            p.pressure[i] = pi
            if ti.static(self.spec.has_hydrostatic_split):
                p.pair_pressure[i] = pi - self.hydrostatic_pressure(p.position[i][dim - 1])
            p.pressure_term[i] = pressure.pressure_term(p.pair_pressure[i], rho)
        ti.loop_config(serialize=self.serial_walls)
        for i in range(p.fluid_capacity, p.size):
            zero = ti.Vector.zero(p.position.dtype, 3 + 2 * dim)
            s = self.neighbours.sum_over_neighbours(i, self._wall_term, zero)
            if ti.static(self.spec.has_hydrostatic_split):
                p_h = self.hydrostatic_pressure(p.position[i][dim - 1])
                p_pair = walls.wall_pressure(s[0], s[1], s[2], -p_h)
                p.pair_pressure[i] = p_pair
                p.pressure[i] = p_pair + p_h
                p.density[i] = self.eos_density(p_pair + p_h)
            else:
                p_wall = walls.wall_pressure(s[0], s[1], s[2], self.spec.background_pressure)
                p.pressure[i] = p_wall
                p.density[i] = self.eos_density(p_wall)
            p.pressure_term[i] = pressure.pressure_term(p.pair_pressure[i], p.density[i])
            if ti.static(self.has_wall_velocity):
                v_avg = ti.Vector.zero(p.position.dtype, dim)
                if s[0] > 0.0:
                    for k in ti.static(range(dim)):
                        v_avg[k] = s[3 + k] / s[0]
                p.wall_velocity[i] = walls.wall_velocity(v_avg, p.wall_slip[i])
        if ti.static(self.spec.has_kernel_correction):  # after the walls: their volumes m / rho_w enter M
            # the symplectic step's density pass has computed M (drift_dt > 0); at the start and with the
            # leapfrog it is computed here
            n = 0
            if drift_dt == 0.0:
                n = p.count[None]
            ti.loop_config(serialize=self.serial)
            for i in range(n):
                self._store_correction(i, self.neighbours.sum_over_neighbours(
                    i, self._moment_term, ti.Matrix.zero(p.position.dtype, dim + 2, dim)))

    @ti.func
    def _store_correction(self, i, sums):
        """The correction fields of particle i from _moment_term's sums."""
        p = self.p
        dim = ti.static(self.spec.dim)
        m = ti.Matrix.zero(p.position.dtype, dim, dim)
        for k, l in ti.static(ti.ndrange(dim, dim)):
            m[k, l] = sums[k, l]
        # the pressure's scale within 5% of 1: enough for any lattice moment (0.96-1.03, docs/physics.md),
        # while a free surface's truncated support (tr(M)/dim ~ 1/2), which is its p = 0 condition, is left
        p.correction_scale[i] = ti.min(ti.max(dim / m.trace(), 1.0 / 1.05), 1.05)
        if ti.static(self.spec.corrected_viscosity):
            p.viscous_scale[i] = dim / ti.max(sums[dim, 0], 0.5 * dim)  # at most 2: a half-plane
        if ti.static(self.spec.pressure_gradient == "corrected"):
            correction = ti.Matrix.identity(p.position.dtype, dim)
            if m.determinant() > self.correction_determinant:  # an ill-conditioned M (a splash): L = I
                correction = m.inverse()
            p.correction[i] = correction

    @ti.func
    def _moment_term(self, i, j, r_ij, r2):
        """Rows 0..dim-1: M_a = sum_b V_b (x_b - x_a) (x) grad_a W_ab (Bonet & Lok 1999), the identity for a full
        neighbourhood; row dim, column 0: tr of the same moment with the laminar operator's own weights (row
        dim + 1 is left for the density pass),
        -sum_b 2 m_b / (rho_a + rho_b) F_ab r_ab^4 / (r_ab^2 + eta^2), which is dim where that operator is exact
        for a quadratic velocity."""
        dim = ti.static(self.spec.dim)
        out = ti.Matrix.zero(self.p.position.dtype, dim + 2, dim)
        f = -self.F(ti.sqrt(r2))
        volume = self.spec.mass / self.p.density[j]
        for k, l in ti.static(ti.ndrange(dim, dim)):
            out[k, l] = volume * f * r_ij[k] * r_ij[l]
        if ti.static(self.spec.corrected_viscosity):
            out[dim, 0] = 2.0 * self.spec.mass / (self.p.density[i] + self.p.density[j]) * f * r2 * r2 / (r2 + self.eta2)
        return out

    @ti.func
    def _gradient_term(self, i, j, r_ij, r2):
        """Sums for the velocity gradient G (first dim rows) and the correction matrix M (last dim rows)."""
        dim = ti.static(self.spec.dim)
        out = ti.Matrix.zero(self.p.position.dtype, 2 * dim, dim)
        grad_w = r_ij * self.F(ti.sqrt(r2))
        volume = self.spec.mass / self.p.density[j]
        dv = self._neighbour_velocity(j) - self.p.velocity[i]
        for k, l in ti.static(ti.ndrange(dim, dim)):
            out[k, l] = volume * dv[k] * grad_w[l]
            out[dim + k, l] = -volume * r_ij[k] * grad_w[l]
        return out

    @ti.func
    def _stress_average_term(self, i, j, r_ij, r2):
        """Rows 0..dim-1: W tau_j; row dim: W, and with the viscous operator W nu_t,j and W (2/3) k_j."""
        dim = ti.static(self.spec.dim)
        out = ti.Matrix.zero(self.p.position.dtype, dim + 1, 3)
        if j < self.fluid_end:
            w = self.W(ti.sqrt(r2))
            for k, l in ti.static(ti.ndrange(dim, dim)):
                out[k, l] = w * self.p.turbulent_stress[j][k, l]
            out[dim, 0] = w
            if ti.static(self.spec.turbulence.operator == "viscous"):
                out[dim, 1] = w * self.p.eddy_viscosity[j]
                if ti.static(self.spec.turbulence.isotropic_part):
                    out[dim, 2] = w * self.p.turbulent_pressure[j]
        return out

    @ti.func
    def _surface_column(self, x):
        """Index of the free-surface column holding position x (clamped to the domain)."""
        index = 0
        for k in ti.static(range(self.spec.dim - 2, -1, -1)):
            c = ti.cast(ti.floor((x[k] - self.spec.domain_lower[k]) * self.column_inv_width[k]), ti.i32)
            index = index * self.column_counts[k] + ti.min(ti.max(c, 0), self.column_counts[k] - 1)
        return index

    @ti.kernel
    def turbulence_pass(self):
        """Free surface per column (mixing length), corrected velocity gradient, eddy viscosity, tau/rho."""
        p = self.p
        dim = ti.static(self.spec.dim)
        if ti.static(self.spec.has_mixing_length):
            ti.loop_config(serialize=True)
            for c in range(self.n_columns):
                self.surface[c] = self.spec.domain_lower[dim - 1]
            ti.loop_config(serialize=self.serial)
            for i in range(p.count[None]):
                c = self._surface_column(p.position[i])
                ti.atomic_max(self.surface[c], p.position[i][dim - 1] + 0.5 * self.spec.dp)
        self.max_eddy_viscosity[None] = 0.0
        for i in range(p.count[None]):
            sums = self.neighbours.sum_over_neighbours(i, self._gradient_term, ti.Matrix.zero(p.position.dtype, 2 * dim, dim))
            g = ti.Matrix.zero(p.position.dtype, dim, dim)
            m = ti.Matrix.zero(p.position.dtype, dim, dim)
            for k, l in ti.static(ti.ndrange(dim, dim)):
                g[k, l] = sums[k, l]
                m[k, l] = sums[dim + k, l]
            grad_v = g
            if ti.abs(m.determinant()) > 0.25:
                grad_v = g @ m.inverse()
            surface = 0.0
            if ti.static(self.spec.has_mixing_length):
                surface = self.surface[self._surface_column(p.position[i])]
            s, nu_t, k_turb, l_m = self.eddy_viscosity_of(grad_v, p.position[i][dim - 1], surface,
                                                          self._bed_face(p.position[i]))
            p.velocity_gradient[i] = grad_v
            p.eddy_viscosity[i] = nu_t
            stress = 2.0 * nu_t * s
            if ti.static(self.spec.turbulence.isotropic_part):
                stress -= (2.0 / 3.0) * k_turb * ti.Matrix.identity(p.position.dtype, dim)
                if ti.static(self.spec.turbulence.operator == "viscous"):
                    p.turbulent_pressure[i] = (2.0 / 3.0) * k_turb
            p.turbulent_stress[i] = stress
            ti.atomic_max(self.max_eddy_viscosity[None], nu_t)
            if ti.static(self.spec.has_mixing_length):
                p.mixing_length[i] = l_m
        ti.loop_config(serialize=self.serial_walls)
        for i in range(p.fluid_capacity, p.size):  # walls carry the Shepard average of the fluid stress
            sums = self.neighbours.sum_over_neighbours(i, self._stress_average_term, ti.Matrix.zero(p.position.dtype, dim + 1, 3))
            stress = ti.Matrix.zero(p.position.dtype, dim, dim)
            nu_t, k_part = 0.0, 0.0
            if sums[dim, 0] > 0.0:
                for k, l in ti.static(ti.ndrange(dim, dim)):
                    stress[k, l] = sums[k, l] / sums[dim, 0]
                nu_t, k_part = sums[dim, 1] / sums[dim, 0], sums[dim, 2] / sums[dim, 0]
            p.turbulent_stress[i] = stress
            if ti.static(self.spec.turbulence.operator == "viscous"):
                p.eddy_viscosity[i] = nu_t
                if ti.static(self.spec.turbulence.isotropic_part):
                    p.turbulent_pressure[i] = k_part

    @ti.func
    def _drag_columns_of(self, x):
        """bed_drag.area = column: the bed columns around x and their linear weights (column k centred at
        (k + 1/2) w from the domain's lower end; along a periodic axis they wrap, at a bounded end the end column
        takes the rest), as the indices and weights of the 2 (3D: 4) corners."""
        corners = ti.static(2 ** (self.spec.dim - 1))
        index = ti.Vector.zero(ti.i32, corners)
        weight = ti.Vector([1.0] * corners, dt=self.p.position.dtype)
        for k in ti.static(range(self.spec.dim - 1)):
            n = ti.static(self.drag_column_counts[k])
            t = (x[k] - self.spec.domain_lower[k]) / self.drag_column_widths[k] - 0.5
            low = ti.cast(ti.floor(t), ti.i32)
            frac = t - low
            high = low + 1
            if ti.static(self.spec.periodic[k]):
                low = (low % n + n) % n
                high = (high % n + n) % n
            else:
                low = ti.min(ti.max(low, 0), n - 1)
                high = ti.min(ti.max(high, 0), n - 1)
            for c in ti.static(range(corners)):
                if ti.static((c >> k) & 1):
                    index[c] += high * self.drag_column_strides[k]
                    weight[c] *= frac
                else:
                    index[c] += low * self.drag_column_strides[k]
                    weight[c] *= 1.0 - frac
        return index, weight

    @ti.func
    def _drag_layers_of(self, z):
        """The layers a particle at height z counts in: (indices, weights of its volume, weights of their scales).
        bed_drag.area = layer: the two nodes around z, (k + 1/2) dp above the bed, with their hat weights for
        both (the lowest node takes all below it; none goes above the top node);
        area = column: the one layer, its volume weighted by the zone fraction f, its scale taken whole."""
        index = ti.Vector.zero(ti.i32, 2)
        volume = ti.Vector.zero(self.p.position.dtype, 2)
        scale = ti.Vector.zero(self.p.position.dtype, 2)
        if ti.static(self.spec.bed_drag.per_layer):
            count = ti.static(self.drag_layer_count)
            t = ti.max((z - self.spec.domain_lower[self.spec.dim - 1]) / self.spec.dp - 0.5, 0.0)
            low = ti.cast(ti.floor(t), ti.i32)
            frac = t - low
            index = ti.Vector([ti.min(low, count - 1), ti.min(low + 1, count - 1)])
            volume = ti.Vector([ti.select(low < count, 1.0 - frac, 0.0), ti.select(low + 1 < count, frac, 0.0)])
            scale = volume
        else:
            volume[0] = self.drag_fraction(z)
            scale[0] = 1.0
        return index, volume, scale

    @ti.func
    def _drag_column_pass(self):
        """bed_drag.area = column (layer): each column's water volume in the zone, sum f_b m/rho_b (each column
        layer's, sum phi_k(z_b) m/rho0, the mass it holds at rho0), spread over the columns around each particle,
        and its scale, the filled zone's volume there over that volume (at most MAX_COLUMN_SCALE; 1 where it
        holds none)."""
        p = self.p
        dim = ti.static(self.spec.dim)
        layers = ti.static(self.drag_layer_count)
        for c in self.drag_volume:
            self.drag_volume[c] = 0.0
        for i in range(p.count[None]):
            if self._driven(i):
                level, share, _ = self._drag_layers_of(p.position[i][dim - 1])
                if share.sum() > 0.0:
                    # area = layer: the particles' number, the water's mass at rho0; column: its volume m/rho_b
                    v = self.spec.mass / (self.spec.rho0 if ti.static(self.spec.bed_drag.per_layer) else p.density[i])
                    index, weight = self._drag_columns_of(p.position[i])
                    for c in ti.static(range(2 ** (dim - 1))):
                        for k in ti.static(range(self.drag_layer_span)):
                            ti.atomic_add(self.drag_volume[index[c] * layers + level[k]], weight[c] * share[k] * v)
        for c in self.drag_volume:
            scale = 1.0
            if self.drag_volume[c] > 0.0:
                scale = ti.min(self.drag_zone_volume / self.drag_volume[c], bed_drag.MAX_COLUMN_SCALE)
            self.drag_scale[c] = scale

    @ti.func
    def flat_bed_drag(self, i):
        """The bed drag's acceleration on particle i over a flat bed (with bed_drag.area = column or layer, times
        the scale of its columns, and layers, from the last force pass)."""
        p = self.p
        z = p.position[i][self.spec.dim - 1]
        acc = self.bed_drag_acceleration(p.velocity[i], z)
        if ti.static(self.spec.has_drag_columns):
            layers = ti.static(self.drag_layer_count)
            index, weight = self._drag_columns_of(p.position[i])
            level, _, share = self._drag_layers_of(z)
            scale = 0.0
            for c in ti.static(range(2 ** (self.spec.dim - 1))):
                for k in ti.static(range(self.drag_layer_span)):
                    scale += weight[c] * share[k] * self.drag_scale[index[c] * layers + level[k]]
            acc *= scale
        return acc

    @ti.func
    def _particle_acceleration(self, i, acc):
        """acc + the terms that need no neighbours (bed drag, the hydrostatic split's body force)."""
        p = self.p
        dim = ti.static(self.spec.dim)
        if ti.static(self.spec.has_bed_drag and self.spec.has_local_bed):  # the zone above the bed directly below
            acc += self.bed_drag_acceleration(p.velocity[i], p.position[i][dim - 1], self.bed_height(p.position[i][0]))
        elif ti.static(self.spec.has_bed_drag):
            acc += self.flat_bed_drag(i)
        if ti.static(self.spec.has_side_wall_drag):  # rough side walls (3D)
            acc += self.side_wall_drag(p.velocity[i], p.position[i][1])
        if ti.static(self.spec.has_hydrostatic_split):
            acc += self.hydrostatic_acceleration(p.position[i][dim - 1], p.density[i])
        if ti.static(self.spec.has_bed_repulsion):
            acc[dim - 1] += self._bed_repulsion(p.position[i])
        return acc

    @ti.func
    def _bed_face(self, x):
        """Height of the bed's face below x: the local bed directly below, or a flat bed's datum (a constant)."""
        face = self.spec.domain_lower[self.spec.dim - 1]
        if ti.static(self.spec.has_local_bed):
            face = self.bed_height(x[0])
        return face

    @ti.func
    def _bed_repulsion(self, x):
        """A particle below the bed's face: the fluid's acoustic stiffness (c0/dp)^2 times its depth below it, the
        acceleration of a fluid layer dp thick compressed by that depth (rho c0^2 depth/dp over rho dp)."""
        return self.spec.hydrostatic_split.bed_stiffness * ti.max(self._bed_face(x) - x[self.spec.dim - 1], 0.0)

    @ti.func
    def _driven(self, i):
        """Particle i moves under the forces: not a buffer particle (boundaries.py: those move as prescribed)."""
        driven = True
        if ti.static(self.spec.has_open_boundaries):
            driven = self.p.kind[i] == FLUID
        return driven

    @ti.kernel
    def force_pass(self):
        g = ti.Vector(self.spec.gravity, dt=self.p.position.dtype)
        if ti.static(self.spec.has_drag_columns):
            self._drag_column_pass()
        for i in range(self.p.count[None]):
            acc = ti.zero(g)
            if self._driven(i):
                acc = self._particle_acceleration(i, self.neighbours.sum_over_neighbours(i, self._force_term, g))
            self.p.acceleration[i] = acc

    @ti.kernel
    def interaction_pass(self):
        """leapfrog: density rate and acceleration in one neighbour loop."""
        dim = ti.static(self.spec.dim)
        start = ti.Vector.zero(self.p.position.dtype, dim + 1)
        for k in ti.static(range(dim)):
            start[1 + k] = self.spec.gravity[k]
        if ti.static(self.spec.has_drag_columns):
            self._drag_column_pass()
        for i in range(self.p.count[None]):
            s = self.neighbours.sum_over_neighbours(i, self._interaction_term, start)
            acc = ti.Vector.zero(self.p.position.dtype, dim)
            for k in ti.static(range(dim)):
                acc[k] = s[1 + k]
            driven = self._driven(i)
            self.p.density_rate[i] = s[0] if driven else 0.0
            self.p.acceleration[i] = self._particle_acceleration(i, acc) if driven else ti.zero(acc)

    # ----------------------------------------------------------------------------- particle shifting
    @ti.func
    def _shift_sums_term(self, i, j, r_ij, r2):
        """Rows 0..dim-1: M (as _moment_term); row dim: grad C = sum_b V_b grad_a W_ab; rows dim+1..2 dim: the
        velocity gradient's sums, sum_b V_b (v_b - v_a) (x) grad_a W_ab (zero where the velocity is kept); row
        2 dim + 1: sum_b V_b (rho_b - rho_a) grad_a W_ab. Fluid and wall neighbours alike."""
        p = self.p
        dim = ti.static(self.spec.dim)
        out = ti.Matrix.zero(p.position.dtype, 2 * dim + 2, dim)
        f = self.F(ti.sqrt(r2))
        volume = self.spec.mass / p.density[j]
        grad_w = r_ij * f
        drho = p.density[j] - p.density[i]
        for k, l in ti.static(ti.ndrange(dim, dim)):
            out[k, l] = -volume * f * r_ij[k] * r_ij[l]
        if ti.static(self.spec.shifting.carry_velocity):
            dv = self._neighbour_velocity(j) - p.velocity[i]
            for k, l in ti.static(ti.ndrange(dim, dim)):
                out[dim + 1 + k, l] = volume * dv[k] * grad_w[l]
        for k in ti.static(range(dim)):
            out[dim, k] = volume * grad_w[k]
            out[2 * dim + 1, k] = volume * drho * grad_w[k]
        return out

    @ti.func
    def _umbrella_term(self, i, j, r_ij, r2):
        return self.in_umbrella(-r_ij, self.surface_normal[i])

    @ti.func
    def _surface_normal_term(self, i, j, r_ij, r2):
        """The kernel-weighted normals of the free-surface particles around i."""
        out = ti.Vector.zero(self.p.position.dtype, self.spec.dim)
        if j < self.fluid_end:
            if self.on_surface[j] == 1:
                out = self.W(ti.sqrt(r2)) * self.surface_normal[j]
        return out

    @ti.kernel
    def shifting_pass(self, dt: ti.f64, speed: ti.f64):
        """Particle shifting (physics/shifting.py) at x^{n+1/2}, after the density pass: grad C and the corrected
        gradients; the free-surface particles; each particle's shift; then the moves, with v and rho carried
        along. ``largest_shift`` is the longest move, for the neighbour list's bound."""
        p = self.p
        dim = ti.static(self.spec.dim)
        for i in range(p.count[None]):
            sums = self.neighbours.sum_over_neighbours(i, self._shift_sums_term,
                                                       ti.Matrix.zero(p.position.dtype, 2 * dim + 2, dim))
            m = ti.Matrix.zero(p.position.dtype, dim, dim)
            g = ti.Matrix.zero(p.position.dtype, dim, dim)
            grad_c = ti.Vector.zero(p.position.dtype, dim)
            grad_rho = ti.Vector.zero(p.position.dtype, dim)
            for k, l in ti.static(ti.ndrange(dim, dim)):
                m[k, l] = sums[k, l]
                g[k, l] = sums[dim + 1 + k, l]
            for k in ti.static(range(dim)):
                grad_c[k] = sums[dim, k]
                grad_rho[k] = sums[2 * dim + 1, k]
            correction = ti.Matrix.identity(p.position.dtype, dim)
            if m.determinant() > self.correction_determinant:
                correction = m.inverse()
            self.shift[i] = grad_c
            self.smallest_moment[i] = shifting.smallest_eigenvalue(m)
            if ti.static(self.spec.shifting.carry_velocity):
                self.shift_velocity_gradient[i] = g @ correction
            self.shift_density_gradient[i] = correction.transpose() @ grad_rho
            normal = -(correction @ grad_c)
            length = normal.norm()
            self.surface_normal[i] = normal / length if length * self.spec.h > 1.0e-6 else ti.zero(normal)
        for i in range(p.count[None]):
            surface = 0
            if self.smallest_moment[i] <= shifting.SURFACE_MOMENT:
                surface = 1
            elif self.smallest_moment[i] <= shifting.INTERIOR_MOMENT and self.surface_normal[i].norm_sqr() > 0.0:
                if self.neighbours.sum_over_neighbours(i, self._umbrella_term, 0) == 0:
                    surface = 1
            self.on_surface[i] = ti.cast(surface, ti.i8)
        self.largest_shift[None] = 0.0
        for i in range(p.count[None]):
            move = ti.Vector.zero(p.position.dtype, dim)
            if self._driven(i) and self.on_surface[i] == 0:
                move = -self.shift_factor * speed * dt * self.shift[i]
                near = self.neighbours.sum_over_neighbours(i, self._surface_normal_term,
                                                           ti.Vector.zero(p.position.dtype, dim))
                move = shifting.along_surface(move, near)
                if self.smallest_moment[i] <= shifting.INTERIOR_MOMENT or near.norm_sqr() > 0.0:
                    move = shifting.not_outward(move, self.surface_normal[i])
                move = shifting.limited(move, self.max_shift)
            self.shift[i] = move
            ti.atomic_max(self.largest_shift[None], move.norm())
        ti.loop_config(serialize=self.serial)
        for i in range(p.count[None]):
            move = self.shift[i]
            p.position[i] = self.wrap(p.position[i] + move)
            if ti.static(self.spec.shifting.carry_velocity):  # first order; kept, momentum is conserved
                p.velocity[i] += self.shift_velocity_gradient[i] @ move
            p.density[i] += self.shift_density_gradient[i].dot(move)

    @ti.func
    def _one(self, i, j, r_ij, r2):
        return 1.0

    @ti.kernel
    def count_neighbours(self):
        """density_rate = each fluid particle's neighbour count (for the start-up summary)."""
        for i in range(self.p.count[None]):
            self.p.density_rate[i] = self.neighbours.sum_over_neighbours(i, self._one, 0.0)
