"""Open boundaries along x: an inflow buffer that creates particles and an outflow that removes them.

The buffers are layers of particles in the fluid slots (particles.py), marked by their kind, that the fluid
sees as neighbours like any other particle but that the integrator does not drive (passes.py gives them no
acceleration and no density rate), in the manner of the buffer zones of Federico et al. (2012, Eur. J. Mech.
B/Fluids 34) and Tafuni et al. (2018, Comput. Methods Appl. Mech. Engrg. 342):

- **Inflow** (x < x_in = domain.lower[x]): rows at heights z_k above the bed, each moving at its prescribed
  velocity u_k with the hydrostatic density under the inflow depth (depth_control = follow: under the depth of
  the water in front of the buffer, its volume per length within five supports of the face). A buffer particle
  that reaches x_in becomes fluid, and a new buffer particle takes its place one buffer length upstream, so
  every row stays a chain of particles dx apart. With m = rho0 dx dz each row carries rho0 u_k dz: the buffer
  delivers q = sum_k u_k dz. Fluid thrown back upstream past the buffer's far end (a splash over it) leaves the run and counts as removed.
- **Tailwater** (x > x_out = domain.upper[x]): a fluid particle that passes x_out joins the outflow buffer, whose
  density is hydrostatic below the tailwater depth and whose velocity is the Shepard average of the fluid's
  around it (zero gradient across x_out); it leaves the run one buffer length downstream. The buffer holds the
  depth as well as its pressure: where the water arrives lower, rows of buffer particles dz ~ dp apart are laid
  above it up to the tailwater's surface (each row a chain dp apart that starts at x_out and moves with the
  buffer), and a buffer particle more than dz/2 above the surface leaves. These fill particles are no fluid
  mass (counted as ``filled``).
- **Free outfall**: the bed ends at x_out, and a fluid particle a spacing past it, or below the bed's level
  past the centre of its last column of wall particles (`outfall_brink`: no wall particle lies under it there),
  leaves the run.

The exchange runs before each neighbour-list build (solver.py): the list holds slot indices, and a particle
that enters or leaves moves slots (a removed one is replaced by the last active particle, every field and its
remembered state with it). A buffer particle may so travel up to half the list's skin past x_in (a few
hundredths of dp) before it turns into fluid. Mass: every particle has the same mass m; the fluid's mass
changes only by m times (created - removed), counted here, and the buffers' particles are not fluid mass.
"""
import math
from dataclasses import dataclass

import numpy as np
import taichi as ti

from .physics.hydrostatic import hydrostatic_density, make_hydrostatic_density_under

FLUID, WALL, INFLOW, OUTFLOW = 0, 1, 2, 3


class CapacityExceeded(RuntimeError):
    """The inflow needs a fluid slot and none is free."""


@dataclass(frozen=True)
class InflowLayout:
    """The inflow buffer's rows: heights [m], velocities [m/s] and densities [kg/m^3], and their spacing."""
    z: np.ndarray      # the rows of the inflow depth (at the start, with depth_control = follow)
    u: np.ndarray
    rho: np.ndarray
    shape: np.ndarray  # the profile's shape at every row up to the domain's top (follow: rows switched on later)
    dz: float          # row spacing [m]
    dx: float          # spacing along a row [m]: m = rho0 dx dz
    per_row: int       # particles in a row
    length: float      # per_row dx: the buffer's length along x [m]

    @property
    def discharge(self) -> float:
        """q = sum_k u_k dz [m^2/s] (the volume at rho0 that the buffer delivers per unit time and width)."""
        return float(np.sum(self.u) * self.dz)


def buffer_reach(support: float, dp: float) -> float:
    """How far a buffer must reach beyond its face: a kernel support and half a spacing."""
    return support + 0.5 * dp


def inflow_profile(config, derived, z_above_bed: np.ndarray) -> np.ndarray:
    """The shape u(z) of inflow.profile at heights above the bed (not yet scaled to the discharge)."""
    inflow, t = config.inflow, config.turbulence
    if inflow.profile == "uniform":
        return np.ones_like(z_above_bed)
    if inflow.profile == "log_law":
        from .physics.turbulence import log_law
        return np.maximum(log_law(z_above_bed, 1.0, t.kappa, t.z0, config.log_law.roughness, config.log_law.constant), 0.0)
    if inflow.profile == "equilibrium":
        from .equilibrium import equilibrium_profile, model_keywords
        return equilibrium_profile(z_above_bed, depth=inflow.depth, g_x=derived.gravity[0],
                                   **model_keywords(config, derived))
    from pathlib import Path

    from .config import read_profile_table
    z, u = read_profile_table(Path(config.source).parent / inflow.table, config.source)
    return np.interp(z_above_bed, z, u)


def inflow_layout(config, derived, mass: float) -> InflowLayout:
    """Rows about dp apart filling the inflow depth, the profile scaled so that sum u_k dz = q exactly."""
    inflow, dim = config.inflow, config.dim
    bed = config.domain.lower[dim - 1]
    rows = max(2, int(round(inflow.depth / derived.dp)))
    dz = inflow.depth / rows
    every_row = bed + dz * (0.5 + np.arange(max(rows, int(np.floor((config.domain.upper[dim - 1] - bed) / dz + 1e-9)))))
    z = every_row[:rows]
    if inflow.profile == "equilibrium":  # above the start depth (follow) its shape goes on as its top value
        shape_all = np.interp(every_row - bed, z - bed, inflow_profile(config, derived, z - bed))
    else:  # shapes that do not depend on the depth: their own values at every row
        shape_all = inflow_profile(config, derived, every_row - bed)
    shape = shape_all[:rows]
    if not np.all(np.isfinite(shape)) or np.sum(shape) <= 0.0 or np.any(shape < 0.0):
        from .config import ConfigError
        raise ConfigError(config.source, "inflow.profile", f"{inflow.profile} gives a velocity profile that is not "
                                                           "positive over the inflow depth")
    u = shape * inflow.discharge / (np.sum(shape) * dz)
    rho = hydrostatic_density(z, bed + inflow.depth, derived.rho0, derived.B, derived.gamma, derived.gravity[dim - 1])
    dx = mass / (derived.rho0 * dz)
    per_row = int(math.ceil(buffer_reach(derived.support, derived.dp) / dx))
    return InflowLayout(z=z, u=u, rho=rho, shape=np.maximum(shape_all, 0.0), dz=dz, dx=dx, per_row=per_row,
                        length=per_row * dx)


def inflow_particles(config, layout: InflowLayout) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Positions, velocities and densities of the buffer at the start: each row a chain dx apart behind x_in,
    alternate rows shifted by dx/2."""
    x_in = config.domain.lower[0]
    k, i = np.meshgrid(np.arange(len(layout.z)), np.arange(layout.per_row), indexing="ij")
    x = x_in - (i + 0.25 + 0.5 * (k % 2)) * layout.dx
    position = np.column_stack([x.ravel(), layout.z[k].ravel()])
    velocity = np.column_stack([layout.u[k].ravel(), np.zeros(k.size)])
    return position, velocity, layout.rho[k].ravel()


def outfall_brink(inflow_x: float, outflow_x: float, dp: float) -> float:
    """Where a free outfall's bed stops holding the fluid up: the centre of its last column of wall particles
    (scenes._wall_particles lays the columns from the inflow face at dp/2 + k dp: half a spacing before x_out
    when the length is a whole number of spacings, up to one and a half before it otherwise). A fluid particle
    past it and below the bed's level is going over the edge."""
    return inflow_x + dp * (math.floor((outflow_x - inflow_x) / dp + 1e-9) - 0.5)


def outflow_length(config, derived) -> float:
    """The outflow buffer's length (tailwater), or how far past x_out a particle leaves (free outfall)."""
    if config.outflow.control == "tailwater":
        return buffer_reach(derived.support, derived.dp)
    return derived.dp


@ti.data_oriented
class OpenBoundaries:
    """The exchange of particles between the buffers, the fluid and the free slots (see the module doc)."""

    def __init__(self, spec, particles, neighbours, W, layout: InflowLayout | None):
        ob = spec.open_boundaries
        self.spec, self.p, self.neighbours, self.W = spec, particles, neighbours, W
        self.has_inflow, self.follows = ob.inflow, ob.inflow and ob.inflow_follows
        self.tailwater = ob.outflow == "tailwater"
        self.free_outfall = ob.outflow == "free_outfall"
        dim = spec.dim
        self.bed = spec.domain_lower[dim - 1]
        self.inflow_x, self.inflow_length = ob.inflow_x, ob.inflow_length
        self.row_height = ob.inflow_row_height or 1.0
        self.max_rows = max(ob.inflow_max_rows, 1)
        self.per_row = layout.per_row if layout is not None else 1
        self.row_dx = layout.dx if layout is not None else 1.0
        self.discharge = layout.discharge if layout is not None else 0.0
        self.outflow_x, self.outflow_length = ob.outflow_x, ob.outflow_length
        self.brink = outfall_brink(spec.domain_lower[0], ob.outflow_x, spec.dp)
        self.column = spec.support  # the inflow depth (follow) is the fluid's top within this of the face
        self.window = 5.0 * spec.support  # and the buffer's pressure that of the fluid's volume within this of it
        real = particles.position.dtype
        self.row_shape = ti.field(real, self.max_rows)
        self.row_velocity = ti.field(real, self.max_rows)
        self.row_density = ti.field(real, self.max_rows)
        self.row_seen = ti.field(ti.i32, self.max_rows)
        self.active_rows = ti.field(ti.i32, ())  # rows in use: the inflow depth is active_rows dz
        self.pressure_depth = ti.field(real, ())  # the depth whose hydrostatic density the rows carry
        if layout is not None:
            self.row_shape.from_numpy(layout.shape.astype(np.float64 if spec.precision == "f64" else np.float32))
            self.active_rows[None] = len(layout.z)
            self.pressure_depth[None] = len(layout.z) * self.row_height
        self.density_under = make_hydrostatic_density_under(spec.rho0, spec.B, spec.gamma, spec.gravity[dim - 1])
        # the tailwater's rows (the fill above the arriving water): as the inflow's, the set depth / rows about dp
        # apart; a held depth (set_tailwater_depth: a tailgate) uses the rows below it, up to the domain's top
        depth = ob.tailwater_depth or 0.0
        rows = max(1, int(round(depth / spec.dp)))
        self.tail_dz = depth / rows if depth > 0.0 else spec.dp
        self.tail_rows = max(rows, int((spec.domain_upper[dim - 1] - self.bed) / self.tail_dz))
        self.tail_lead = ti.field(real, self.tail_rows)  # the most upstream buffer particle of each row
        self.tail_depth = ti.field(real, ())  # the depth the buffer holds now
        self.tail_depth[None] = depth
        self.jump_position = math.nan  # the held jump's position [m], set by a tailgate (tailgate.py)
        # created, removed (cumulative), slots asked for beyond the capacity, fluid particles now, buffer particles now,
        # tailwater fill particles laid (cumulative)
        self.counters = ti.field(ti.i64, 6)
        self._slot_fields = particles.moving_fields
        if self.has_inflow:
            self._set_rows()

    # ------------------------------------------------------------------------------------ bookkeeping
    def set_totals(self, created: int, removed: int) -> None:
        """Cumulative counts to continue from (a restart)."""
        self.counters[0], self.counters[1] = created, removed

    def set_rows_from(self, kind: np.ndarray, position: np.ndarray) -> None:
        """The inflow rows in use from a loaded state (a restart): up to the highest row that holds a particle."""
        if self.has_inflow:
            z = position[np.asarray(kind) == INFLOW, -1]
            if len(z):
                self.active_rows[None] = int(np.floor((z.max() - self.bed) / self.row_height)) + 1
                self.pressure_depth[None] = self.active_rows[None] * self.row_height  # until the first exchange
            self._set_rows()

    def totals(self) -> dict[str, int]:
        c = self.counters.to_numpy()
        return {"created": int(c[0]), "removed": int(c[1]), "overflow": int(c[2]), "fluid": int(c[3]),
                "buffer": int(c[4]), "filled": int(c[5])}

    def inflow_depth(self) -> float:
        return self.active_rows[None] * self.row_height if self.has_inflow else 0.0

    def tailwater_depth(self) -> float:
        """The depth the tailwater buffer holds now [m]."""
        return float(self.tail_depth[None])

    def set_tailwater_depth(self, depth: float) -> None:
        """Hold the tailwater at ``depth`` above the bed from the next exchange on (a tailgate raised or lowered):
        the buffer's density, its fill and its cut follow it."""
        self.tail_depth[None] = min(max(depth, 0.5 * self.spec.dp), self.tail_rows * self.tail_dz)

    @ti.func
    def tailwater_density(self, z):
        return self.density_under(z, self.bed + self.tail_depth[None])

    def exchange(self) -> None:
        """Turn buffer particles into fluid and fluid into outflow, create and remove particles; raises
        CapacityExceeded if the inflow wanted a slot beyond the capacity (the state stays consistent)."""
        if self.tailwater:
            self._extrapolate_outflow()
        if self.follows:
            self._follow_depth()
        self._exchange()
        self.p.n_fluid = int(self.p.count[None])
        if self.counters[2] > 0:
            raise CapacityExceeded(f"the inflow needs more than the {self.p.fluid_capacity:,} fluid slots allocated "
                                   "(particles.capacity)")

    # ------------------------------------------------------------------------------------ inflow rows
    @ti.func
    def _update_rows(self):
        """Velocities of the rows in use, scaled to the discharge (sum_k u_k dz = q), and their hydrostatic
        densities under the inflow depth (follow: under the depth of the water in front, _follow_depth)."""
        n = self.active_rows[None]
        total = 0.0
        for k in range(n):
            total += self.row_shape[k]
        surface = self.bed + n * self.row_height
        if ti.static(self.follows):
            surface = self.bed + self.pressure_depth[None]
        for k in range(self.max_rows):
            z = self.bed + (k + 0.5) * self.row_height
            self.row_velocity[k] = self.row_shape[k] * self.discharge / (ti.max(total, 1e-30) * self.row_height)
            self.row_density[k] = self.density_under(z, surface)

    @ti.kernel
    def _set_rows(self):
        self._update_rows()

    @ti.kernel
    def _follow_depth(self):
        """depth_control = follow: a row more where the fluid within a support of the face stands 0.8 dz above the
        rows in use, a row less where it stands 0.8 dz below their top (the hysteresis keeps a row from flickering
        with the surface's particle-scale ripple). The rows' pressure follows the water without the rows' steps:
        it is hydrostatic under the fluid's volume per length within five supports of the face (the buffer's own
        depth where none is there), so the buffer presses on the water in front as that water does on itself."""
        p = self.p
        dim = ti.static(self.spec.dim)
        top = -1e30
        count = 0
        ti.loop_config(serialize=True)
        for i in range(p.count[None]):  # one pass: the top within a support, the count within the window
            if p.kind[i] == FLUID and p.position[i][0] >= self.inflow_x and p.position[i][0] < self.inflow_x + self.window:
                count += 1
                if p.position[i][0] < self.inflow_x + self.column:
                    top = ti.max(top, p.position[i][dim - 1] + 0.5 * self.row_height)
        ti.loop_config(serialize=True)
        for _ in range(1):
            self.pressure_depth[None] = self.active_rows[None] * self.row_height
            if count > 0:  # m / rho0 per particle (a unit width in 2D)
                self.pressure_depth[None] = count * self.spec.mass / (self.spec.rho0 * self.window)
            n = self.active_rows[None]
            depth = top - self.bed
            if top > -1e29:
                if depth > (n + 0.8) * self.row_height and n < self.max_rows:
                    n += 1
                elif depth < (n - 0.8) * self.row_height and n > 2:
                    n -= 1
            self.active_rows[None] = n
            self._update_rows()

    # ------------------------------------------------------------------------------------ outflow
    @ti.func
    def _fluid_velocity_term(self, i, j, r_ij, r2):
        out = ti.Vector.zero(self.p.position.dtype, self.spec.dim + 1)
        if j < self.p.fluid_capacity:
            if self.p.kind[j] == FLUID:
                w = self.W(ti.sqrt(r2))
                for k in ti.static(range(self.spec.dim)):
                    out[k] = w * self.p.velocity[j][k]
                out[self.spec.dim] = w
        return out

    @ti.kernel
    def _extrapolate_outflow(self):
        """Outflow buffer: the Shepard average of the fluid velocities around each particle (kept where none
        is within reach), and the tailwater's hydrostatic density at its height. A buffer particle feels no
        wall, so at or below the bed's first fluid row (dp/2 above it) it does not move towards the bed: the
        fluid next to a bed dips a little below that row (more with the hydrostatic split), and a buffer
        particle that took its downward velocity along would sink through the bed. Reads fluid particles only,
        writes outflow particles only."""
        p = self.p
        dim = ti.static(self.spec.dim)
        lowest_row = self.bed + 0.5 * self.spec.dp
        for i in range(p.count[None]):
            if p.kind[i] == OUTFLOW:
                s = self.neighbours.sum_over_neighbours(i, self._fluid_velocity_term,
                                                        ti.Vector.zero(p.position.dtype, dim + 1))
                if s[dim] > 0.0:
                    for k in ti.static(range(dim)):
                        p.velocity[i][k] = s[k] / s[dim]
                if p.position[i][dim - 1] <= lowest_row:
                    p.velocity[i][dim - 1] = ti.max(p.velocity[i][dim - 1], 0.0)
                p.density[i] = self.tailwater_density(p.position[i][dim - 1])

    # ------------------------------------------------------------------------------------ the exchange
    @ti.func
    def _copy(self, src, dst):
        for k in ti.static(range(len(self._slot_fields))):
            self._slot_fields[k][dst] = self._slot_fields[k][src]

    @ti.func
    def _row(self, z):
        k = ti.cast(ti.floor((z - self.bed) / self.row_height), ti.i32)
        return ti.min(ti.max(k, 0), self.max_rows - 1)

    @ti.func
    def _place(self, n, kind, x, z, u, rho):
        """Slot n becomes a buffer particle of ``kind`` at (x, z), moving at u along x with density rho; the state
        remembered is its own (a fresh particle has no earlier step)."""
        p = self.p
        dim = ti.static(self.spec.dim)
        p.kind[n] = ti.i8(kind)
        position = ti.Vector.zero(p.position.dtype, dim)
        position[0], position[dim - 1] = x, z
        p.position[n] = position
        v = ti.Vector.zero(p.position.dtype, dim)
        v[0] = u
        p.velocity[n] = v
        p.density[n] = rho
        p.pressure[n] = 0.0
        p.acceleration[n] = ti.Vector.zero(p.position.dtype, dim)
        p.density_rate[n] = 0.0
        p.remember(n)

    @ti.func
    def _new_inflow(self, n, x, z, row):
        """Slot n becomes an inflow particle of ``row`` at (x, z), moving with the row."""
        self._place(n, INFLOW, x, z, self.row_velocity[row], self.row_density[row])

    @ti.func
    def _fill_tailwater(self, n, water_top, u_top):
        """Rows of the tailwater above the arriving water's top (0.8 dz clear of it, as the inflow's hysteresis):
        each a chain dp apart from its most upstream buffer particle back to x_out (the whole buffer length where
        the row is empty). Returns the slots in use after it."""
        p = self.p
        dp = self.spec.dp
        for r in range(self.tail_rows):
            z = self.bed + (r + 0.5) * self.tail_dz
            if z >= water_top + 0.8 * self.tail_dz and z < self.bed + self.tail_depth[None]:
                x = ti.min(self.tail_lead[r], self.outflow_x + self.outflow_length + 0.5 * dp) - dp
                while x >= self.outflow_x:
                    if n < p.fluid_capacity:
                        self._place(n, OUTFLOW, x, z, u_top, self.tailwater_density(z))
                        n += 1
                        self.counters[5] += 1
                    else:
                        self.counters[2] += 1
                    x -= dp
        return n

    @ti.kernel
    def _exchange(self):
        p = self.p
        dim = ti.static(self.spec.dim)
        ti.loop_config(serialize=True)
        for k in range(self.max_rows):
            self.row_seen[k] = 0
        ti.loop_config(serialize=True)
        for r in range(self.tail_rows):
            self.tail_lead[r] = 1e30
        ti.loop_config(serialize=True)
        for _ in range(1):  # one thread: slots are handed out and compacted in order
            n = p.count[None]
            rows = self.active_rows[None]
            i = 0
            fluid, buffer = 0, 0
            water_top, u_top = -1e30, 0.0  # the highest fluid particle within a support of x_out, and its u
            while i < n:
                kind, x = ti.cast(p.kind[i], ti.i32), p.position[i]
                leaves = False
                if ti.static(self.has_inflow):
                    if kind == INFLOW:
                        row = self._row(x[dim - 1])
                        if row >= rows:  # a row no longer in use (follow): its particles go, they were no fluid
                            leaves = True
                        else:
                            p.velocity[i][0] = self.row_velocity[row]
                            p.density[i] = self.row_density[row]
                            if x[0] >= self.inflow_x:
                                p.kind[i] = ti.i8(FLUID)
                                kind = FLUID
                                self.counters[0] += 1
                                if n < p.fluid_capacity:  # its successor, one buffer length upstream, same row
                                    self._copy(i, n)
                                    self._new_inflow(n, x[0] - self.inflow_length, x[dim - 1], row)
                                    n += 1
                                else:
                                    self.counters[2] += 1
                            else:
                                self.row_seen[row] += 1
                    if kind == FLUID and x[0] < self.inflow_x - self.inflow_length:  # thrown back over the buffer
                        leaves = True
                        self.counters[1] += 1
                if ti.static(self.tailwater):
                    if kind == FLUID and x[0] >= self.outflow_x:
                        p.kind[i] = ti.i8(OUTFLOW)
                        kind = OUTFLOW
                        self.counters[1] += 1
                        p.density[i] = self.tailwater_density(x[dim - 1])
                        p.acceleration[i] = ti.Vector.zero(p.position.dtype, dim)
                        p.density_rate[i] = 0.0
                    if kind == OUTFLOW and (x[0] >= self.outflow_x + self.outflow_length or
                                            x[dim - 1] > self.bed + self.tail_depth[None] + 0.5 * self.tail_dz):
                        leaves = True
                if ti.static(self.free_outfall):
                    if kind == FLUID and (x[0] >= self.outflow_x + self.outflow_length or
                                          (x[0] >= self.brink and x[dim - 1] < self.bed)):  # over the edge
                        leaves = True
                        self.counters[1] += 1
                if leaves:  # the last active particle takes this slot, which is looked at again
                    n -= 1
                    if i < n:
                        self._copy(n, i)
                else:
                    if kind == FLUID:
                        fluid += 1
                    else:
                        buffer += 1
                    if ti.static(self.tailwater):
                        if kind == FLUID and x[0] >= self.outflow_x - self.column and x[dim - 1] > water_top:
                            water_top, u_top = x[dim - 1], p.velocity[i][0]
                        if kind == OUTFLOW:
                            r = ti.cast(ti.floor((x[dim - 1] - self.bed) / self.tail_dz), ti.i32)
                            if r >= 0 and r < self.tail_rows:
                                self.tail_lead[r] = ti.min(self.tail_lead[r], x[0])
                    i += 1
            if ti.static(self.follows):  # a row just switched on: a whole chain behind the face
                for k in range(rows):
                    if self.row_seen[k] == 0:
                        z = self.bed + (k + 0.5) * self.row_height
                        for c in range(self.per_row):
                            if n < p.fluid_capacity:
                                self._new_inflow(n, self.inflow_x - (c + 0.25 + 0.5 * (k % 2)) * self.row_dx, z, k)
                                n += 1
                                buffer += 1
                            else:
                                self.counters[2] += 1
            if ti.static(self.tailwater):
                if water_top > -1e29:  # no water at the face yet: nothing to hold
                    m = self._fill_tailwater(n, water_top, u_top)
                    buffer += m - n
                    n = m
            p.count[None] = n
            self.counters[3] = fluid
            self.counters[4] = buffer
