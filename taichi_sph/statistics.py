"""Time- and streamwise-averaged statistics of an open-channel run, accumulated during the time loop.

After the spin-up (a fixed start time, or the moment the bulk velocity stops changing) every
``sample_every`` steps each fluid particle adds its values to the bin of its height z above the bed datum.
The profiles stored in run.h5 (group /statistics) are means over all samples and all particles in a bin:
mean velocity, resolved Reynolds stress -<u'w'>, model turbulent stress <tau_xz/rho>, viscous stress
nu0 <du/dz>, eddy viscosity, mixing length and bed-drag acceleration. Stresses are kinematic (m^2/s^2).
"""
import math
from collections import deque

import numpy as np
import taichi as ti

from .config import Config
from .solver import Solver

PROFILES = ("count", "u", "w", "uu", "ww", "uw", "eddy_viscosity", "mixing_length", "model_stress", "du_dz", "drag")


@ti.data_oriented
class ChannelStatistics:
    def __init__(self, config: Config, solver: Solver):
        self.config, self.solver, self.spec = config, solver, solver.spec
        st = config.statistics
        self.settings = st
        dim = config.dim
        self.bed = config.domain.lower[dim - 1]
        self.bin_width = st.bin_width or config.particles.spacing
        self.n_bins = int(math.ceil((config.domain.upper[dim - 1] - self.bed) / self.bin_width))
        self.sums = {name: ti.field(ti.f64, self.n_bins) for name in PROFILES}
        self.totals = ti.field(ti.f64, 3)  # sum over particles of m a_x, of m a_drag_x, of m/rho (volume)
        self.length = config.domain.upper[0] - config.domain.lower[0]
        self.phase = "spin-up"
        self.start_time = st.start_time
        self.samples = 0
        self.bulk_sum = 0.0
        self.force_sums = np.zeros(3)
        self.history: deque = deque()
        self.steady_time = None
        self.time = 0.0

    # -------------------------------------------------------------------------------------- sampling
    @ti.kernel
    def _sample(self):
        dim = ti.static(self.spec.dim)
        s = self.solver
        drag = self.solver.pair_passes
        for i in range(s.particles.count[None]):
            z = s.position[i][dim - 1]
            b = ti.min(ti.max(ti.cast(ti.floor((z - self.bed) / self.bin_width), ti.i32), 0), self.n_bins - 1)
            u, w = ti.cast(s.velocity[i][0], ti.f64), ti.cast(s.velocity[i][dim - 1], ti.f64)
            self.sums["count"][b] += 1.0
            self.sums["u"][b] += u
            self.sums["w"][b] += w
            self.sums["uu"][b] += u * u
            self.sums["ww"][b] += w * w
            self.sums["uw"][b] += u * w
            mass = self.spec.mass
            self.totals[0] += mass * s.acceleration[i][0]
            self.totals[2] += mass / s.density[i]
            if ti.static(self.spec.has_turbulence):
                self.sums["eddy_viscosity"][b] += s.eddy_viscosity[i]
                self.sums["model_stress"][b] += s.turbulent_stress[i][0, dim - 1]
                self.sums["du_dz"][b] += s.velocity_gradient[i][0, dim - 1]
            if ti.static(self.spec.has_mixing_length):
                self.sums["mixing_length"][b] += s.mixing_length[i]
            if ti.static(self.spec.has_bed_drag):
                a_drag = drag.bed_drag_acceleration(s.velocity[i], z)[0]
                self.sums["drag"][b] += a_drag
                self.totals[1] += mass * a_drag

    def _steady(self, time: float, bulk: float) -> bool:
        """Steady when the least-squares trend of the bulk velocity over the last window changes it by less
        than steady_tolerance (a rise and fall inside the window does not pass for steady)."""
        window = self.settings.steady_window
        self.history.append((time, bulk))
        while len(self.history) > 2 and self.history[1][0] <= time - window:
            self.history.popleft()
        if time - self.history[0][0] < window * 0.999 or len(self.history) < 3:
            return False
        t, u = np.array(self.history).T
        slope = np.polyfit(t - t[0], u, 1)[0]
        return abs(slope) * window <= self.settings.steady_tolerance * max(abs(bulk), 1e-12)

    def after_step(self, time: float, step: int, reductions: dict) -> bool:
        """Called after every step; returns True when the run may stop (averaging complete)."""
        self.time = time
        if step % self.settings.sample_every:
            return False
        if self.phase == "spin-up":
            if self.start_time is not None:
                ready = time >= self.start_time
            else:
                ready = self._steady(time, reductions["bulk_velocity"])
                if ready:
                    self.steady_time = time
            if ready:
                self.phase, self.start_time = "averaging", time
        if self.phase == "averaging":
            self.totals.fill(0.0)
            self._sample()
            self.force_sums += self.totals.to_numpy()
            self.samples += 1
            self.bulk_sum += reductions["bulk_velocity"]
            if time - self.start_time >= self.settings.averaging_time:
                self.phase = "done"
        return self.phase == "done" and self.settings.stop_when_done

    def expected_end(self) -> tuple[float, bool] | None:
        """When the run will stop for these statistics, and whether that is only the earliest it can; None
        where they do not stop it (statistics.stop_when_done = false). Averaging, or a fixed start_time: the
        start plus averaging_time. Before the steady state is found: the earliest it can still be found (now, or
        when the bulk-velocity history first spans steady_window) plus averaging_time, flagged as a lower bound.
        The alternative, time.end until steady, leaves the bar near half-way for most of a channel run (the
        Nichols case stops at 14.6 s of time.end = 30 s) and jumps at the detection; the earliest end only
        moves later while the flow is still spinning up, and the line says it is a lower bound."""
        st = self.settings
        if not st.stop_when_done:
            return None
        if self.phase == "done":
            return self.time, False
        if self.start_time is not None:
            return self.start_time + st.averaging_time, False
        first = self.history[0][0] if self.history else self.time
        return max(self.time, first + st.steady_window) + st.averaging_time, True

    def status(self) -> str:
        if self.phase == "averaging":
            return f"averaging {min(1.0, (self.time - self.start_time) / self.settings.averaging_time):.0%}"
        return self.phase

    # --------------------------------------------------------------------------------------- results
    def results(self) -> dict:
        """Profiles (one value per bin) and scalars; empty before the first sample."""
        if self.samples == 0:
            return {}
        sums = {k: f.to_numpy() for k, f in self.sums.items()}
        n = np.where(sums["count"] > 0, sums["count"], np.nan)
        mean = {k: sums[k] / n for k in PROFILES if k != "count"}
        g_x = self.spec.gravity[0]
        nu0 = self.spec.laminar_viscosity
        z = (np.arange(self.n_bins) + 0.5) * self.bin_width
        force = self.force_sums / self.samples
        depth = force[2] / self.length  # fluid volume per unit bed length
        body = self.spec.mass * self.solver.n_fluid * g_x
        bed_shear_drag = -force[1] / self.length  # Pa per unit width: drag over the roughness zone
        # the walls' share follows from the exact momentum budget: fluid-fluid pair forces cancel in pairs,
        # so sum m a_x = body + drag + wall
        wall_friction = -(force[0] - body - force[1]) / self.length
        profiles = {
            "z": z,
            "samples_per_bin": sums["count"],
            "u": mean["u"],
            "w": mean["w"],
            "reynolds_stress": -(mean["uw"] - mean["u"] * mean["w"]),
            "u_rms": np.sqrt(np.maximum(mean["uu"] - mean["u"] ** 2, 0.0)),
            "w_rms": np.sqrt(np.maximum(mean["ww"] - mean["w"] ** 2, 0.0)),
            "model_stress": mean["model_stress"],
            "viscous_stress": nu0 * (mean["du_dz"] if self.spec.has_turbulence else np.gradient(mean["u"], z)),
            "eddy_viscosity": mean["eddy_viscosity"],
            "mixing_length": mean["mixing_length"],
            "drag_acceleration": mean["drag"],
        }
        profiles["total_stress"] = profiles["model_stress"] + profiles["reynolds_stress"] + profiles["viscous_stress"]
        scalars = {
            "samples": self.samples,
            "start_time": self.start_time,
            "steady_time": -1.0 if self.steady_time is None else self.steady_time,
            "bulk_velocity": self.bulk_sum / self.samples,
            "depth": depth,
            "g_x": g_x,
            "friction_velocity": math.sqrt(max(g_x * depth, 0.0)),  # u* = sqrt(g sin(theta) H)
            "bed_shear_drag": bed_shear_drag,
            "wall_friction": wall_friction,
            "body_force": body / self.length,  # Pa: rho g sin(theta) H
            "kappa": self.config.turbulence.kappa,
            "z0": self.config.turbulence.z0,
            "roughness": self.config.log_law.roughness,
            "log_law_constant": self.config.log_law.constant,
            "zone_thickness": self.spec.bed_drag.zone_thickness if self.spec.bed_drag is not None else 0.0,
            "turbulence": self.spec.turbulence.name if self.spec.turbulence is not None else "none",
            "laminar_viscosity": nu0,
        }
        return {"profiles": profiles, "scalars": scalars}
