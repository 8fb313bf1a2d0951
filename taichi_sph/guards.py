"""Runtime guardrails, always on: stop a run that has become unphysical with a one-line diagnosis.

Checked after every step from the step's reductions (no extra pass over the particles unless a check
fails, when the offending particle is looked up): NaN/Inf, density error beyond a bound, a particle through
a wall (past its first layer of particles) or out of the domain, Mach number beyond a bound (with one warning as it approaches), and a
collapsing time step (in the time loop). The physics code never prints: warnings go to a callback.
"""
import math

import numpy as np

from .config import Config


class GuardTripped(Exception):
    """``reason`` is a short tag, ``str()`` the one-line message (what, where, when, what to change)."""

    def __init__(self, reason: str, message: str):
        self.reason = reason
        super().__init__(message)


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
        # per axis and side: "wall", "open" or "periodic"
        self.sides = []
        for k, ax in enumerate(config.axes):
            if ax in config.domain.periodic:
                self.sides.append(("periodic", "periodic"))
            else:
                self.sides.append(tuple("wall" if getattr(config.walls, f"{ax}_{s}") != "none" else "open"
                                        for s in ("min", "max")))

    def _particle(self, score) -> str:
        """Describe the fluid particle with the largest score(state) (an array over all particles)."""
        state = self.solver.state()
        values = np.where(state["kind"] == 0, score(state), -np.inf)
        index = int(np.argmax(np.nan_to_num(values, nan=np.inf)))
        x = ", ".join(f"{v:.4g}" for v in state["position"][index])
        return f"particle {index} at ({x}) m"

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
                allowance = self.wall_depth if kind == "wall" else 0.0
                if sign * (extreme - bound) <= allowance:
                    continue
                where = self._particle(lambda s: sign * s["position"][:, k])
                if kind == "wall":
                    raise GuardTripped("wall", f"a fluid particle went through the wall walls.{ax}_{side} "
                                               f"({ax} = {bound:g} m) at {when}, {where}: reduce time.cfl, raise "
                                               "fluid.sound_speed or refine particles.spacing")
                raise GuardTripped("domain", f"a fluid particle left the domain across its open {ax}_{side} side "
                                             f"({ax} = {bound:g} m) at {when}, {where}: enlarge domain.upper/lower "
                                             f"or close the side with walls.{ax}_{side}")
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
