"""Time integration over the particle state (numerics.integrator).

- ``Symplectic`` (default): a position-Verlet (kick-drift-kick) symplectic scheme, second order, with one
  density pass and one force pass per step (Verlet 1967; the half-step density update follows Zhang, Hu &
  Adams 2017, J. Comput. Phys. 335):
    v^{n+1/2} = v^n + dt/2 a^n,  x^{n+1/2} = x^n + dt/2 v^{n+1/2}
    rho^{n+1} = rho^n + dt (d rho/dt)(x^{n+1/2}, v^{n+1/2})
    x^{n+1}   = x^{n+1/2} + dt/2 v^{n+1/2}
    a^{n+1}   = a(x^{n+1}, rho^{n+1}, v^{n+1/2}),  v^{n+1} = v^{n+1/2} + dt/2 a^{n+1}
- ``Leapfrog``: the leapfrog of Crespo et al. (2015, Comput. Phys. Commun. 187, eq. 17-19), one pass per step
  that gives a^n and (d rho/dt)^n together, both at (x^n, v^n, rho^n):
    x^{n+1}   = x^n + dt v^n + dt^2/2 a^n
    v^{n+1}   = v^{n-1} + (dt_{n-1} + dt) a^n,  rho^{n+1} = rho^{n-1} + (dt_{n-1} + dt) (d rho/dt)^n
  (their 2 dt, written for a step that changes), and every ``reset_interval`` steps, at the first step and at
  the first step after a restart (``restart``: a frame does not hold the second level) a first-order step
  v^{n+1} = v^n + dt a^n, rho^{n+1} = rho^n + dt (d rho/dt)^n, which couples the two interleaved time levels
  again. Its acoustic stability limit is half the symplectic scheme's (omega dt < 1 against 2), and a damping
  term makes its second level grow between the resets: it suits flows without strong viscous terms.

Every step's first kernel keeps the state it starts from (Particles.remember): a step that trips a guardrail
is reported with it.
"""

import taichi as ti


def make_wrap(spec):
    """ti.func x -> x wrapped into the domain along the periodic axes."""
    @ti.func
    def wrap(x):
        for k in ti.static(range(spec.dim)):
            if ti.static(spec.periodic[k]):
                lo, length = spec.domain_lower[k], spec.domain_upper[k] - spec.domain_lower[k]
                x[k] = lo + (x[k] - lo) - length * ti.floor((x[k] - lo) / length)
        return x
    return wrap


@ti.data_oriented
class Symplectic:
    def __init__(self, particles, reductions, serial: bool):
        self.p, self.reductions, self.serial = particles, reductions, serial
        self.wrap = make_wrap(particles.spec)

    @ti.kernel
    def _kick_drift(self, dt: ti.f64):
        p = self.p
        p.remember_walls(self.serial)
        ti.loop_config(serialize=self.serial)
        for i in range(p.count[None]):
            p.remember(i)
            v = p.velocity[i] + 0.5 * dt * p.acceleration[i]
            p.velocity[i] = v
            p.position[i] = self.wrap(p.position[i] + 0.5 * dt * v)

    @ti.kernel
    def _kick(self, dt: ti.f64, out: ti.types.ndarray(dtype=ti.f64, ndim=1)):
        """The closing half kick, then the reductions of the state it leaves (one launch)."""
        p = self.p
        ti.loop_config(serialize=self.serial)
        for i in range(p.count[None]):
            p.velocity[i] += 0.5 * dt * p.acceleration[i]
        self.reductions.reduce_into(out)

    def step(self, solver, dt: float) -> None:
        solver.run_pass("integration", self._kick_drift, dt)
        # the density pass runs here, the force pass after the second half drift: the list must hold for both
        solver.update_neighbours(dt, still_to_move=0.5)
        solver.run_pass("density", solver.pair_passes.density_pass)
        if solver.spec.has_shifting:  # at x^{n+1/2}, before rho^{n+1} (Passes.shifting_pass)
            solver.shift_particles(dt)
        solver.compute_forces(drift_dt=dt)  # rho^{n+1}, x^{n+1}, then the forces there
        solver.run_pass("integration", self._kick, dt, self.reductions.values)
        self.reductions.fresh = True

    def restart(self) -> None:
        """Nothing to reset: each step starts from (x^n, v^n, rho^n, a^n) alone."""


@ti.data_oriented
class Leapfrog:
    def __init__(self, particles, reductions, serial: bool, reset_interval: int):
        self.p, self.reductions, self.serial = particles, reductions, serial
        self.reset_interval = reset_interval
        self.wrap = make_wrap(particles.spec)
        self.restart()

    def restart(self) -> None:
        """Start afresh (a loaded state): recompute a^n and (d rho/dt)^n from it and take a first-order step."""
        self.steps_since_reset = 0
        self.dt_previous = 0.0
        self.rates_stale = True

    @ti.kernel
    def _update(self, dt: ti.f64, span: ti.f64):
        """x^{n+1} = x^n + dt v^n + dt^2/2 a^n; v and rho over ``span`` from the other level (span = dt_{n-1}
        + dt), or from this one (span = dt: the first-order step). The other level, v^{n-1} and rho^{n-1}, is the
        state the last step started from: previous_fields, read before this step keeps its own start there."""
        p = self.p
        p.remember_walls(self.serial)
        first_order = span == dt
        v_level = ti.static(p.previous_fields["velocity"])
        rho_level = ti.static(p.previous_fields["density"])
        ti.loop_config(serialize=self.serial)
        for i in range(p.count[None]):
            v, a, rho = p.velocity[i], p.acceleration[i], p.density[i]
            v_from, rho_from = v, rho
            if not first_order:
                v_from, rho_from = v_level[i], rho_level[i]
            p.remember(i)
            p.position[i] = self.wrap(p.position[i] + dt * v + 0.5 * dt * dt * a)
            p.velocity[i] = v_from + span * a
            p.density[i] = rho_from + span * p.density_rate[i]

    def step(self, solver, dt: float) -> None:
        if self.rates_stale:  # a loaded state: (d rho/dt)^n and a^n from it
            solver.compute_forces()
        first_order = self.steps_since_reset % self.reset_interval == 0
        solver.run_pass("integration", self._update, dt, dt if first_order else self.dt_previous + dt)
        self.steps_since_reset += 1
        self.dt_previous = dt
        solver.update_neighbours(dt, still_to_move=0.0)
        solver.compute_forces()
