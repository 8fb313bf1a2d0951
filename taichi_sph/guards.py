"""Runtime guardrails, always on: stop a run that has become unphysical with a one-line diagnosis.

Checked after every step from the step's reductions (no extra pass over the particles unless a check
fails, when the offending particle is looked up): NaN/Inf, density error beyond a bound, a particle through
a wall (past its first layer of particles) or out of the domain, Mach number beyond a bound (with one warning as it approaches), and a
collapsing time step (in the time loop). With a bed profile or obstacles (geometry.py), a particle into a solid
(past half a spacing, as for the walls) is checked every step by one light pass of its own (``SolidCheck``).
The physics code never prints: warnings go to a callback.
"""
import math

import numpy as np
import taichi as ti

from . import geometry
from .boundaries import INFLOW, OUTFLOW, WALL, outfall_brink
from .config import Config
from .scenes import FLUID


class GuardTripped(Exception):
    """``reason`` is a short tag, ``str()`` the one-line message (what, where, when, what to change)."""

    def __init__(self, reason: str, message: str):
        self.reason = reason
        super().__init__(message)


@ti.data_oriented
class SolidCheck:
    """Counts, every step, the fluid particles that may lie more than ``allowance`` inside a solid.

    The step's reductions give only the extremes of the positions, which say nothing about a bed that is not flat
    (the lowest particle against the lowest bed point misses a particle through a sill), and reading the positions
    into numpy every step would cost a transfer of the whole state. Checking every N steps would let a particle be
    N steps deep before it is seen. So this is one loop over the fluid on the device, with no neighbours and, in a
    sound run, no atomics (a count is added to only for a suspect particle): per particle a binary search of the
    profile's vertices and a few comparisons per box. The profile's test is the vertical depth below it, which is
    at least the distance into the solid: it never misses a particle, and a suspect (a particle slightly into a
    steep face) is measured exactly in numpy (geometry.penetration) before the run is stopped.
    """

    def __init__(self, solids: geometry.Solids, particles, allowance: float, serial: bool):
        self.p, self.allowance, self.serial = particles, allowance, serial
        self.dim = particles.spec.dim
        self.has_profile = solids.has_profile
        self.n_vertices = len(solids.profile_x) if solids.has_profile else 2
        self.vertex_x, self.vertex_z = ti.field(ti.f64, self.n_vertices), ti.field(ti.f64, self.n_vertices)
        if solids.has_profile:
            self.vertex_x.from_numpy(solids.profile_x)
            self.vertex_z.from_numpy(solids.profile_z)
        self.boxes = tuple((tuple(float(v) for v in b.lower), tuple(float(v) for v in b.upper)) for b in solids.boxes)
        self.count = np.zeros(1)

    @ti.func
    def _profile_height(self, x):
        lo, hi = 0, self.n_vertices - 1
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if self.vertex_x[mid] <= x:
                lo = mid
            else:
                hi = mid
        t = ti.min(ti.max((x - self.vertex_x[lo]) / (self.vertex_x[hi] - self.vertex_x[lo]), 0.0), 1.0)
        return self.vertex_z[lo] + t * (self.vertex_z[hi] - self.vertex_z[lo])

    @ti.kernel
    def _count(self, out: ti.types.ndarray(dtype=ti.f64, ndim=1)):
        p = self.p
        dim = ti.static(self.dim)
        ti.loop_config(serialize=self.serial)
        for i in range(p.count[None]):
            if p.kind[i] == FLUID:
                x = ti.cast(p.position[i], ti.f64)
                depth = ti.f64(-1e30)
                if ti.static(self.has_profile):
                    depth = self._profile_height(x[0]) - x[dim - 1]
                for j in ti.static(range(len(self.boxes))):
                    inside = ti.f64(1e30)  # the depth below the box's nearest face; negative outside it
                    for k in ti.static(range(dim)):
                        inside = ti.min(inside, ti.min(x[k] - self.boxes[j][0][k], self.boxes[j][1][k] - x[k]))
                    depth = ti.max(depth, inside)
                if depth > self.allowance:
                    out[0] += 1.0

    def suspects(self) -> int:
        self.count[0] = 0.0
        self._count(self.count)
        return int(self.count[0])


class Guardrails:
    def __init__(self, config: Config, solver, warn=None):
        self.solver = solver
        self.c0 = solver.spec.c0
        self.rho0 = solver.spec.rho0
        self.density_limit = config.numerics.density_error_limit
        self.mach_limit = config.numerics.mach_limit
        self.warn = warn or (lambda message: None)
        self.warned = set()
        self.lower = np.asarray(config.domain.lower, dtype=float)
        self.upper = np.asarray(config.domain.upper, dtype=float)
        # "through a wall": past the centres of its first particle layer, half a spacing behind the face
        # (a particle may touch the face itself)
        self.wall_depth = 0.5 * solver.spec.dp
        self.axes = config.axes
        self.solids = geometry.solids(config) if geometry.has_solids(config) else None
        self.solid_check = (SolidCheck(self.solids, solver.particles, self.wall_depth, solver.serial)
                            if self.solids is not None else None)
        # per axis and side: "wall", "open" or "periodic"
        self.sides = []
        for k, ax in enumerate(config.axes):
            if ax in config.domain.periodic:
                self.sides.append(("periodic", "periodic"))
            else:
                self.sides.append(tuple("wall" if getattr(config.walls, f"{ax}_{s}") != "none" else "open"
                                        for s in ("min", "max")))
        # an open boundary's buffer lies beyond its face; particles leave it at its far end, at the next exchange
        # (within a list skin), or a free outfall's a spacing past the brink
        self.beyond = {(k, side): 0.0 for k in range(len(config.axes)) for side in ("min", "max")}
        ob = getattr(solver.spec, "open_boundaries", None)
        if ob is not None:
            self.beyond[(0, "min")] = ob.inflow_length + solver.spec.dp
            self.beyond[(0, "max")] = ob.outflow_length + solver.spec.support
        # over a free outfall's edge a particle falls below the bed until the next exchange removes it: the bed's
        # check counts only the fluid before the edge
        self.brink = (outfall_brink(solver.spec.domain_lower[0], ob.outflow_x, solver.spec.dp)
                      if ob is not None and ob.outflow == "free_outfall" else None)

    def _largest(self, score) -> float:
        """The largest score(state) over the fluid slots (the fluid and the buffers, as the reductions see them)."""
        state = self.solver.state()
        return float(np.max(np.where(state["kind"] != WALL, score(state), -np.inf), initial=-np.inf))

    def _particle(self, score) -> str:
        """Describe the particle of the fluid slots (the fluid and the buffers, over which the reductions that
        trip a guard run) with the largest score(state) (an array over all particles)."""
        state = self.solver.state()
        values = np.where(state["kind"] != WALL, score(state), -np.inf)
        index = int(np.argmax(np.nan_to_num(values, nan=np.inf)))
        x = ", ".join(f"{v:.4g}" for v in state["position"][index])
        buffer = {INFLOW: " (an inflow-buffer particle)", OUTFLOW: " (an outflow-buffer particle)"}.get(int(state["kind"][index]), "")
        return f"particle {index}{buffer} at ({x}) m"

    def check(self, time: float, step: int, r: dict) -> None:
        when = f"t = {time:.6g} s (step {step})"
        if not all(math.isfinite(r[k]) for k in ("kinetic_energy", "max_density_error", "bulk_velocity")):
            where = self._particle(lambda s: (~np.all(np.isfinite(np.column_stack(
                [s["position"], s["velocity"], s["density"][:, None]])), axis=1)).astype(float))
            raise GuardTripped("nan", f"NaN or Inf in the particle state at {when}, {where}: "
                                      "reduce time.cfl or raise fluid.sound_speed")
        if r["max_density_error"] > self.density_limit:
            where = self._particle(lambda s: np.abs(s["density"] / self.rho0 - 1))
            raise GuardTripped("density", f"density error {100 * r['max_density_error']:.1f}% exceeds "
                                          f"numerics.density_error_limit = {100 * self.density_limit:g}% at {when}, {where}: "
                                          "raise fluid.sound_speed (or fluid.max_velocity) or reduce time.cfl")
        for k, (low, high) in enumerate(self.sides):
            ax = self.axes[k]
            for side, bound, sign, kind in (("min", self.lower[k], -1, low), ("max", self.upper[k], 1, high)):
                if kind == "periodic":
                    continue
                extreme = r["position_min"][k] if side == "min" else r["position_max"][k]
                allowance = self.wall_depth if kind == "wall" else self.beyond[(k, side)]
                if sign * (extreme - bound) <= allowance:
                    continue
                score = lambda s, k=k, sign=sign: sign * s["position"][:, k]  # noqa: E731
                if self.brink is not None and k == len(self.axes) - 1 and side == "min":
                    score = lambda s, k=k: np.where(s["position"][:, 0] < self.brink, -s["position"][:, k], -np.inf)  # noqa: E731
                    if -self._largest(score) - bound >= -allowance:
                        continue
                where = self._particle(score)
                if kind == "wall":
                    raise GuardTripped("wall", f"a fluid particle went through the wall walls.{ax}_{side} "
                                               f"({ax} = {bound:g} m) at {when}, {where}: reduce time.cfl, raise "
                                               "fluid.sound_speed or refine particles.spacing")
                raise GuardTripped("domain", f"a fluid particle left the domain across its open {ax}_{side} side "
                                             f"({ax} = {bound:g} m) at {when}, {where}: enlarge domain.upper/lower "
                                             f"or close the side with walls.{ax}_{side}")
        if self.solid_check is not None and self.solid_check.suspects():
            self._check_solids(when)
        mach = r["max_speed"] / self.c0
        if mach > self.mach_limit:
            where = self._particle(lambda s: np.linalg.norm(s["velocity"], axis=1))
            raise GuardTripped("mach", f"Mach number {mach:.3f} exceeds numerics.mach_limit = {self.mach_limit:g} "
                                       f"(speed {r['max_speed']:.3g} m/s, c0 = {self.c0:.3g} m/s) at {when}, {where}: "
                                       "raise fluid.max_velocity or fluid.sound_speed")
        if mach > 0.8 * self.mach_limit and "mach" not in self.warned:
            self.warned.add("mach")
            self.warn(f"warning: Mach number {mach:.3f} at t = {time:.4g} s is approaching numerics.mach_limit = "
                      f"{self.mach_limit:g}; the run stops if it is passed")

    def _check_solids(self, when: str) -> None:
        """The suspects' exact depth into the solids; the run stops where one is past the first wall layer."""
        state = self.solver.state()
        depth, which = geometry.penetration(state["position"], self.solids)
        depth = np.where(state["kind"] == FLUID, depth, 0.0)
        if self.brink is not None:  # over a free outfall's edge: the next exchange removes it
            depth = np.where(state["position"][:, 0] < self.brink, depth, 0.0)
        index = int(np.argmax(depth))
        if depth[index] <= self.wall_depth:
            return
        solid = "bed.profile" if which[index] < 0 else f"obstacles[{which[index]}]"
        x = ", ".join(f"{v:.4g}" for v in state["position"][index])
        raise GuardTripped("solid", f"a fluid particle went {depth[index]:.3g} m into the solid {solid} at {when}, "
                                    f"particle {index} at ({x}) m: reduce time.cfl, raise fluid.sound_speed or refine "
                                    "particles.spacing")
