"""A tailgate that holds a hydraulic jump where the case puts it (outflow.hold_jump_at).

In a flume the jump is set in place by the tailgate: the operator raises it while the jump sits downstream of
where it is wanted and lowers it while the jump travels upstream, and the sequent depth is then read behind
the standing jump. The depth the tailgate holds is the result of the experiment, not an input. Here the
tailwater buffer plays the gate: every ``hold_time / 20`` of simulated time the jump's position x_j is
measured (the first column, from the inflow, whose depth by volume passes half-way from the inflow depth to
the depth held), smoothed over ``hold_time / 8``, and the held depth set by a proportional-integral law

    d = d_0 + K (x_j - x_hold) + I,    dI/dt = K (x_j - x_hold) / (4 hold_time),

with d_0 = outflow.tailwater_depth and K = 2 sqrt(y1 / g) / hold_time. The gain follows from Belanger's
balance for a moving jump: a jump whose tail stands dy2 above the sequent depth travels upstream at
w = -dy2 sqrt(g / (2 y1)) (the jump meets the stream at v1 - w, and d(y2/y1)/d(Fr1) = 4 Fr1 / sqrt(1 + 8 Fr1^2),
1.39-1.41 from Fr1 = 2 to 6, sqrt(2) for Fr1 >> 1), so K brings a displaced jump back in about
hold_time / sqrt(2) where the tail answers at once; the wave from the gate takes L / (sqrt(g y2) - v2) to reach
the jump, and hold_time should be a few times that. The held depth stays between the inflow depth and
the domain's top (the integral stops while it is held at a limit).

The held depth and the smoothed position are written with the per-step diagnostics (``tailwater_depth``,
``jump_position``), and a restart continues from them.
"""
from __future__ import annotations

import math

import numpy as np

from .boundaries import FLUID


class JumpHold:
    """The tailgate: a diagnostic (simulation.py) that sets the tailwater buffer's depth on its schedule."""

    def __init__(self, config, solver, derived, restart_state: dict | None = None):
        ob = config.outflow
        self.boundaries = solver.boundaries
        self.solver = solver
        self.target, self.hold_time = ob.hold_jump_at, ob.hold_time
        self.interval = self.hold_time / 20.0
        self.start_depth, self.inflow_depth = ob.tailwater_depth, config.inflow.depth
        g_n = abs(derived.gravity[config.dim - 1])
        self.gain = 2.0 * math.sqrt(self.inflow_depth / g_n) / self.hold_time  # K [m of depth per m of travel]
        self.integral_time, self.filter_time = 4.0 * self.hold_time, 0.125 * self.hold_time
        dp = config.particles.spacing
        self.reach = (config.domain.lower[0], config.domain.upper[0])  # from the inflow face to the outflow's
        self.column = 4.0 * dp  # the depth is read in columns this wide
        self.span = 1.0 if config.dim == 2 else config.domain.upper[1] - config.domain.lower[1]
        self.mass = derived.mass
        self.highest = config.domain.upper[-1] - config.domain.lower[-1] - dp
        self.position, self.integral, self.restarting = math.nan, 0.0, False
        if restart_state is not None:
            position, depth = restart_state.get("jump_position", math.nan), restart_state.get("tailwater_depth", math.nan)
            if math.isfinite(position) and math.isfinite(depth):  # the law's state at the frame restarted from
                self.position = position
                self.integral = depth - self.start_depth - self.gain * (position - self.target)
                self.boundaries.set_tailwater_depth(depth)
                self.restarting = True
        self.boundaries.jump_position = self.position

    def depth(self) -> float:
        return self.boundaries.tailwater_depth()

    def measure(self) -> float:
        """The jump's position now [m]: where the depth by volume first passes half-way from the inflow depth to
        the held depth, interpolated between column centres (the outflow face if it nowhere does)."""
        state = self.solver.state()
        fluid = state["kind"] == FLUID
        x = state["position"][fluid, 0]
        volume = self.mass / state["density"][fluid]
        x0, x1 = self.reach
        n = max(1, int((x1 - x0) / self.column))
        width = (x1 - x0) / n
        k = np.clip(((x - x0) / width).astype(int), 0, n - 1)
        depth = np.bincount(k, weights=volume, minlength=n) / (width * self.span)
        centres = x0 + (np.arange(n) + 0.5) * width
        return jump_position(centres, depth, 0.5 * (self.inflow_depth + self.depth()), x1)

    def after_step(self, time: float, step: int, reductions: dict) -> bool:
        if self.restarting:  # the run restarted from a frame: the uninterrupted run updated there if it was due
            self.restarting = False
            if abs(time / self.interval - round(time / self.interval)) > 1e-9:
                return False
        x = self.measure()
        if not math.isfinite(self.position):  # the start: the law from the jump where it stands
            self.position = x
            step_integral = 0.0
        else:  # on the schedule, every interval (a step's length late at most)
            self.position += min(1.0, self.interval / self.filter_time) * (x - self.position)
            step_integral = self.gain * (self.position - self.target) * self.interval / self.integral_time
        proportional = self.start_depth + self.gain * (self.position - self.target)
        if self.inflow_depth < proportional + self.integral + step_integral < self.highest:
            self.integral += step_integral  # held at a limit, the integral stops
        self.boundaries.set_tailwater_depth(min(max(proportional + self.integral, self.inflow_depth), self.highest))
        self.boundaries.jump_position = self.position
        return False

    def status(self) -> str:
        return f"tailgate {self.depth() * 1e3:.1f} mm, jump at {self.position:.3f} m"

    def results(self) -> dict:
        return {}


def jump_position(x: np.ndarray, depth: np.ndarray, half: float, downstream: float) -> float:
    """Where ``depth`` (at the column centres ``x``, upstream first) first passes ``half``, interpolated linearly;
    ``downstream`` where it nowhere does, x[0] where it does in the first column."""
    above = depth > half
    if not above.any():
        return float(downstream)
    k = int(np.argmax(above))
    if k == 0:
        return float(x[0])
    return float(x[k - 1] + (half - depth[k - 1]) * (x[k] - x[k - 1]) / (depth[k] - depth[k - 1]))
