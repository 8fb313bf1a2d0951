"""The WCSPH solver, assembled from the case's physics spec (physics/spec.py).

The parts: the particle state (particles.py), the Verlet neighbour list (neighbours.py), the pair passes with
only the enabled terms compiled (passes.py), the integrator (integrators.py) and the per-step reductions
(reductions.py). The solver owns one step's order of passes, the neighbour list's rebuild policy and the time
step limits. ``passes`` lists what a run uses, read from the same sub-specs the kernels are built from.
"""
from __future__ import annotations

import math

import numpy as np
import taichi as ti

from . import integrators, resources
from .grid import SERIAL_BELOW
from .neighbours import NeighbourList
from .boundaries import WALL, OpenBoundaries
from .fields import DIAGNOSTIC_UNITS, TAILWATER_DIAGNOSTICS
from .particles import Particles
from .passes import Passes
from .physics.spec import Leapfrog, PhysicsSpec, passes
from .reductions import Reductions


@ti.data_oriented
class Solver:
    def __init__(self, spec: PhysicsSpec, scene, fluid_capacity: int | None = None):
        """``scene``: the start state (numpy arrays position, velocity, density, kind, wall_slip; n_fluid, n_wall,
        fluid first); ``fluid_capacity``: fluid slots to allocate (default: the scene's fluid count)."""
        self.spec = spec
        if np.any(scene.kind[: scene.n_moving] == WALL):
            raise ValueError("fluid (and buffer) particles must come before the walls in the scene")
        self.particles = p = Particles(spec, scene.n_moving, scene.n_wall, fluid_capacity)
        for name in ("position", "velocity", "acceleration", "density", "density_rate", "pressure", "kind",
                     "wall_velocity", "eddy_viscosity", "turbulent_stress", "velocity_gradient", "mixing_length"):
            if hasattr(p, name):
                setattr(self, name, getattr(p, name))  # the fields, for the diagnostics and the tests
        self.serial = p.size < SERIAL_BELOW  # light per-particle loops
        self.serial_walls = p.n_wall < 2_000  # neighbour loops over the (few) wall particles

        # neighbour list, filled from a cell grid over the domain grown by the wall layers (periodic axes: exactly
        # the domain); rows of at most 1.5x the neighbours of a uniform lattice within support + skin (+ 3), in a pool
        # sized from what each row can hold (resources.neighbour_pool)
        margin = (spec.wall_layers + 1) * spec.dp
        lower = [lo if per else lo - margin for lo, per in zip(spec.domain_lower, spec.periodic)]
        upper = [hi if per else hi + margin for hi, per in zip(spec.domain_upper, spec.periodic)]
        if spec.has_open_boundaries:  # the buffers and the bed under them
            ob = spec.open_boundaries
            lower[0] -= ob.inflow_length + spec.support
            upper[0] += ob.outflow_length + spec.support
        skin = spec.neighbour_skin * spec.support
        self.neighbours = NeighbourList(p.position, p.size, lower, upper, spec.periodic, spec.support, skin,
                                        resources.neighbour_capacity(spec), n_fluid=p.fluid_capacity,
                                        free_slots=((p.count, p.fluid_capacity)
                                                    if p.fluid_capacity > p.n_fluid or spec.has_open_boundaries else None),
                                        pool=resources.neighbour_pool(spec, p.fluid_capacity,
                                                                      scene.position[scene.n_moving:]))
        self.pair_passes = Passes(spec, p, self.neighbours, self.serial, self.serial_walls)
        self.boundaries = (OpenBoundaries(spec, p, self.neighbours, self.pair_passes.W, scene.inflow)
                           if spec.has_open_boundaries else None)
        self.passes = passes(spec, p.n_wall > 0)  # what is built, from the same sub-specs: printed and stored
        self.reduction = Reductions(p, self.serial)
        if isinstance(spec.integrator, Leapfrog):
            self.integrator = integrators.Leapfrog(p, self.reduction, self.serial, spec.integrator.reset_interval)
        else:
            self.integrator = integrators.Symplectic(p, self.reduction, self.serial)
        self.pass_timer = None  # pass_timer(name, kernel, *args), when set, runs and times each pass (bench)
        self._speed_bound = self._acceleration_bound = 0.0  # |v - c|max and |a|max from the last reductions
        self._moved_bound = 0.0  # how far any particle can have moved since the last build
        self._still_to_move = 0.0  # the part of this step's motion bound still to come after its list update
        self._max_speed = 0.0  # |v|max of the last reductions (particle shifting's speed)
        self._neighbours_stale = True
        p.load(scene.position, scene.velocity, scene.density, np.zeros_like(scene.position))
        p.set_constant(scene.kind, scene.wall_slip)

    # ------------------------------------------------------------------------------------- the state
    @property
    def n(self) -> int:
        return self.particles.n

    @property
    def n_fluid(self) -> int:
        return self.particles.n_fluid

    @property
    def n_wall(self) -> int:
        return self.particles.n_wall

    @property
    def parts(self) -> tuple:
        """The objects that hold the run's Taichi fields (bench.field_bytes counts them)."""
        return self.particles, self.pair_passes, self.reduction, self.neighbours, self.neighbours.grid

    @property
    def previous_fields(self) -> dict:
        return self.particles.previous_fields

    def load_state(self, position, velocity, density, acceleration, kind=None):
        """Start afresh from this state (a restart, a test): the list is rebuilt and the integrator restarts.
        ``kind`` (open boundaries): the particles' kinds, whose count of fluid and buffer particles may differ
        from the scene's."""
        self.renew_neighbours()
        self.integrator.restart()
        self.reduction.fresh = False
        p = self.particles
        if kind is not None:
            p.resize(int(np.count_nonzero(np.asarray(kind) != WALL)))
        p.load(position, velocity, density, acceleration)
        if kind is not None:
            p.set_constant(kind)
            if self.boundaries is not None:
                self.boundaries.set_rows_from(kind, position)

    def mass_balance(self) -> dict[str, float]:
        """The fluid's mass [kg (per m in 2D)]: created by the inflow and removed by the outflow since the start
        (cumulative), and stored (the fluid particles counted at the last exchange, buffers not included)."""
        m = self.spec.mass
        if self.boundaries is None:
            return {"created_mass": 0.0, "removed_mass": 0.0, "stored_mass": m * self.n_fluid}
        t = self.boundaries.totals()
        return {"created_mass": m * t["created"], "removed_mass": m * t["removed"], "stored_mass": m * t["fluid"]}

    @property
    def diagnostic_names(self) -> tuple:
        """The per-step diagnostics of this run (fields.DIAGNOSTIC_UNITS; the tailwater's only with one)."""
        tailwater = self.boundaries is not None and self.boundaries.tailwater
        return tuple(n for n in DIAGNOSTIC_UNITS if tailwater or n not in TAILWATER_DIAGNOSTICS)

    def outflow_control(self) -> dict[str, float]:
        """With a tailwater buffer: the depth it holds and the held jump's position [m] (nan without a tailgate)."""
        if self.boundaries is None or not self.boundaries.tailwater:
            return {}
        return {"tailwater_depth": self.boundaries.tailwater_depth(), "jump_position": self.boundaries.jump_position}

    def state(self) -> dict[str, np.ndarray]:
        """Copy of the particle state (active particles, fluid first)."""
        return self.particles.state()

    def remembered_state(self) -> dict[str, np.ndarray]:
        """The state the last step started from, laid out as ``state()``."""
        return self.particles.remembered_state()

    # ---------------------------------------------------------------------------------- one time step
    def renew_neighbours(self):
        """Rebuild the neighbour list before the next pass (a loaded state; writing a frame keeps the list)."""
        self._neighbours_stale = True

    def update_neighbours(self, dt: float, still_to_move: float):
        """Rebuild the list unless no particle can get half the skin away from where it was at the last build,
        relative to the others, by the end of this step. A particle moves at most dt (|v - c|max + dt/2 |a|max)
        in a step relative to a common velocity c (_relative_speed_bound); ``still_to_move`` is the part of that
        still to come after the passes that use the list now."""
        this_step = dt * (self._speed_bound + 0.5 * dt * self._acceleration_bound)
        self._still_to_move = still_to_move * this_step
        if self._neighbours_stale or self._moved_bound + this_step > 0.5 * self.neighbours.skin:
            self._build_neighbours(still_to_move=still_to_move * this_step)
        else:
            self._moved_bound += this_step

    def shift_particles(self, dt: float):
        """Particle shifting (Passes.shifting_pass) after the density pass; its longest move counts towards the
        list's bound, and the list is rebuilt (no exchange at the open boundaries mid-step) if the rest of the
        step's motion could then take it past half the skin."""
        self.run_pass("shifting", self.pair_passes.shifting_pass, dt, self._max_speed)
        self._moved_bound += float(self.pair_passes.largest_shift[None])
        if self._moved_bound > 0.5 * self.neighbours.skin:
            self.run_pass("neighbours", self.neighbours.build)
            self._moved_bound = self._still_to_move

    def _build_neighbours(self, still_to_move: float = 0.0):
        if self.boundaries is not None:  # particles enter and leave only here: the list is rebuilt next
            self.run_pass("open_boundaries", self.boundaries.exchange)
        self.run_pass("neighbours", self.neighbours.build)
        self._neighbours_stale = False
        self._moved_bound = still_to_move

    def compute_forces(self, drift_dt: float = 0.0):
        """Pressure, wall extrapolation, eddy viscosity and accelerations at the current positions (leapfrog:
        and the density rate, in the same pass); ``drift_dt``: see Passes.pressure_pass."""
        if self._neighbours_stale:
            self._build_neighbours()
        self.run_pass("pressure_and_walls", self.pair_passes.pressure_pass, drift_dt)
        if self.spec.has_turbulence:
            self.run_pass("turbulence", self.pair_passes.turbulence_pass)
        if self.spec.leapfrog:
            self.run_pass("forces", self.pair_passes.interaction_pass)
            self.integrator.rates_stale = False
        else:
            self.run_pass("forces", self.pair_passes.force_pass)

    def run_pass(self, name: str, kernel, *args):
        if self.pass_timer is None:
            return kernel(*args)
        return self.pass_timer(name, kernel, *args)

    def step(self, dt: float):
        """Advance by dt; the state the step starts from is kept first (``remembered_state``)."""
        self.integrator.step(self, dt)

    def reductions(self) -> dict:
        """Largest speed and acceleration, kinetic energy, bulk velocity and extent of the fluid (by name)."""
        if not self.reduction.fresh:  # the symplectic step's last kernel has computed them
            self.run_pass("integration", self.reduction.compute)
        self.reduction.fresh = False
        r = self.reduction.named()
        self._speed_bound = self._relative_speed_bound(r)
        self._max_speed = r["max_speed"] if math.isfinite(r["max_speed"]) else 0.0
        self._acceleration_bound = r["max_acceleration"] if math.isfinite(r["max_acceleration"]) else 0.0
        r["max_eddy_viscosity"] = float(self.pair_passes.max_eddy_viscosity[None]) if self.spec.has_turbulence else 0.0
        return r

    def _relative_speed_bound(self, r: dict) -> float:
        """A bound on |v_i - c| over all particles for one common velocity c: the list holds particle indices,
        so what must stay under half the skin is how far particles move relative to one another, and
        |d(x_i - x_j)| <= |d x_i - c dt| + |d x_j - c dt|. c is the centre of the box of the velocities (the
        walls' zero included), whose half diagonal bounds |v_i - c|; or c = 0 with |v|max, if less. In the
        dam break's surge (0 to 6 m/s) that is about half of |v|max; a flow that only translates needs no
        rebuilds but for its walls."""
        speed = r["max_speed"] if math.isfinite(r["max_speed"]) else 0.0
        lo, hi = r["velocity_min"].tolist(), r["velocity_max"].tolist()  # per step: plain floats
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
        nu = self.spec.laminar_viscosity + reductions.get("max_eddy_viscosity", 0.0)
        if nu > 0.0:
            dt = min(dt, viscous_cfl * h * h / nu)
        return dt

    def neighbour_statistics(self) -> tuple[float, int]:
        """Mean and largest neighbour count of fluid particles (for the start-up summary)."""
        self._build_neighbours()
        self.pair_passes.count_neighbours()
        counts = self.density_rate.to_numpy()[: self.n_fluid]
        return float(counts.mean()), int(counts.max())
