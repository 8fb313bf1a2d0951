"""Time- and streamwise-averaged statistics of an open-channel run, accumulated during the time loop.

After the spin-up (a fixed start time, or the moment the bulk velocity stops changing) every
``sample_every`` steps each fluid particle adds its values to the bin of its height z above the bed datum.
The profiles stored in run.h5 (group /statistics) are means over all samples and all particles in a bin:
mean velocity, resolved Reynolds stress -<u'w'>, model turbulent stress <tau_xz/rho>, viscous stress
nu0 <du/dz>, eddy viscosity, mixing length and bed-drag acceleration. Stresses are kinematic (m^2/s^2).

Their uncertainty (docs/channel.md#averages-and-their-uncertainty): the bulk velocity of every sample is kept,
and the per-bin sums of consecutive blocks of samples: at most MAX_BLOCKS blocks, pairs merged and the block
length doubled when they fill up, so the memory stays bounded however long the run averages. The blocks are
grouped into batches by the rule of analysis.uncertainty.batch_count (batches at least five integrated
autocorrelation times of the bulk velocity long); every average gets the 95% half-width of the jackknife over
those batches ("NAME_ci95"), and the leave-one-batch-out replicas are stored ("jackknife_NAME") so that any
function of the averages (the checks, the fitted kappa) gets its interval after the run.

Along the channel (analysis/along_channel.py, docs/channel.md#along-the-channel) every sample also adds, per
column of x (statistics.column_width), the fluid's depth, discharge per unit width and top particle; their block
sums ride with the profiles', so the depth, discharge, U, Fr and E along x get their intervals the same way.
Only fluid particles (kind 0) are sampled, as many as are active at the sample: open boundaries change the
count between samples.
"""
import math
from array import array
from collections import deque

import numpy as np
import taichi as ti

from .analysis import along_channel, uncertainty
from .config import Config
from .fields import STATISTICS_SCALARS_WITH_INTERVALS, STATISTICS_WITH_INTERVALS
from .solver import Solver

PROFILES = ("count", "u", "w", "uu", "ww", "uw", "eddy_viscosity", "mixing_length", "model_stress", "du_dz", "drag",
            "pair_force", "pressure_force", "height", "height2")
MAX_BLOCKS = 32  # blocks of samples kept; then pairs merge: 16 to 31 complete blocks, each 1/31 to 1/16 of the samples


@ti.data_oriented
class ChannelStatistics:
    def __init__(self, config: Config, solver: Solver, bed: along_channel.Bed = None):
        """``bed``: the bed under the fluid, as along_channel.bed_height takes it (default: the solver's own
        local bed where the case has one, bed.profile and [[obstacles]], otherwise the flat datum domain.lower
        along z); it sets z_b and so the surface z_s = z_b + h of the along-channel output."""
        self.config, self.solver, self.spec = config, solver, solver.spec
        if bed is None and getattr(self.spec, "local_bed", None) is not None:
            from .physics import local_bed  # the drag's and the mixing length's z_b(x), numpy twin

            def bed(x, shape=self.spec.local_bed):
                return local_bed.bed_height(x, shape)
        st = config.statistics
        self.settings = st
        dim = config.dim
        self.bed = config.domain.lower[dim - 1]
        self.bin_width = st.bin_width or config.particles.spacing
        self.n_bins = int(math.ceil((config.domain.upper[dim - 1] - self.bed) / self.bin_width))
        self.sums = {name: ti.field(ti.f64, self.n_bins) for name in PROFILES}
        self.totals = ti.field(ti.f64, 3)  # sum over particles of m a_x, of m a_drag_x, of m/rho (volume)
        # forces and volumes per unit width: over the reach's length in 2D, over its bed area (length x span) in 3D
        self.span = config.domain.upper[1] - config.domain.lower[1] if dim == 3 else 1.0
        self.bed_area = (config.domain.upper[0] - config.domain.lower[0]) * self.span
        self.column_lower = config.domain.lower[0]
        self.n_columns, self.column_width = along_channel.layout(config.domain.lower[0], config.domain.upper[0],
                                                                 st.column_width or self.spec.support)
        self.column_periodic = bool(self.spec.periodic[0])
        self.column_bed = along_channel.column_bed(self.column_lower, self.n_columns, self.column_width, bed, self.bed)
        self.g_normal = abs(self.spec.gravity[dim - 1])  # x runs along the bed: the bed-normal gravity is g_z
        self.columns = {name: ti.field(ti.f64, self.n_columns) for name in ("volume", "flux", "count", "top")}
        self.phase = "spin-up"
        self.start_time = st.start_time
        self._clear_samples()
        self.history: deque = deque()
        self.steady_time = None
        self.time = 0.0

    def _clear_samples(self):
        self.samples = 0
        self.along_sums = np.zeros((len(along_channel.SUMS), self.n_columns))  # along_channel.SUMS rows per column
        self.bulk_sum = 0.0
        self.force_sums = np.zeros(3)
        self.bulk_series = array("d")        # bulk velocity [m/s] of every sample, and its time [s]: 16 bytes a sample
        self.sample_times = array("d")
        self.blocks: list[tuple[np.ndarray, np.ndarray]] = []  # per block: the sums of _cumulative
        self.block_length = 1                # samples per block
        self._block_start = None             # the running sums at the start of the open block
        self.precision_reached = False

    # -------------------------------------------------------------------------------------- sampling
    @ti.kernel
    def _sample(self):
        dim = ti.static(self.spec.dim)
        s = self.solver
        drag = self.solver.pair_passes
        g_x = ti.static(self.spec.gravity[0])
        for i in range(s.particles.count[None]):  # the active fluid slots, however many there are now
            if s.kind[i] != 0:  # an inflow or outflow buffer particle
                continue
            z = s.position[i][dim - 1]
            b = ti.min(ti.max(ti.cast(ti.floor((z - self.bed) / self.bin_width), ti.i32), 0), self.n_bins - 1)
            u, w = ti.cast(s.velocity[i][0], ti.f64), ti.cast(s.velocity[i][dim - 1], ti.f64)
            self.sums["count"][b] += 1.0
            height = ti.cast(z - self.bed, ti.f64)  # where in the bin the particles sit (rows may alias the bins)
            self.sums["height"][b] += height
            self.sums["height2"][b] += height * height
            self.sums["u"][b] += u
            self.sums["w"][b] += w
            self.sums["uu"][b] += u * u
            self.sums["ww"][b] += w * w
            self.sums["uw"][b] += u * w
            mass = self.spec.mass
            volume = ti.static(self.spec.mass / self.spec.rho0)  # m / rho0: fluid-fluid pairs cancel exactly
            self.totals[0] += mass * s.acceleration[i][0]
            self.totals[2] += mass / s.density[i]
            # what the pair forces (all of them; the pressure's alone) add to the bin's streamwise momentum, / rho0:
            # summed from the bed up, the (kinematic) stress they carry across each bin's top
            a_pair = ti.cast(s.acceleration[i][0], ti.f64) - g_x
            self.sums["pressure_force"][b] += volume * drag.pressure_acceleration_x(i)
            if ti.static(self.spec.has_turbulence):
                self.sums["eddy_viscosity"][b] += s.eddy_viscosity[i]
                self.sums["model_stress"][b] += s.turbulent_stress[i][0, dim - 1]
                self.sums["du_dz"][b] += s.velocity_gradient[i][0, dim - 1]
            if ti.static(self.spec.has_mixing_length):
                self.sums["mixing_length"][b] += s.mixing_length[i]
            if ti.static(self.spec.has_bed_drag):
                a_drag = drag.flat_bed_drag(i)[0]
                if ti.static(self.spec.has_side_wall_drag):  # the side walls' drag counts with the bed's
                    a_drag += drag.side_wall_drag(s.velocity[i], s.position[i][1])[0]
                self.sums["drag"][b] += a_drag
                self.totals[1] += mass * a_drag
                a_pair -= a_drag
            self.sums["pair_force"][b] += volume * a_pair
            self._add_to_columns(ti.cast(s.position[i][0], ti.f64), ti.cast(z, ti.f64),
                                 mass / ti.cast(s.density[i], ti.f64) / self.span, u)  # per unit width in 3D

    @ti.func
    def _add_to_columns(self, x, z, volume, u):
        """The twin of along_channel.column_sums for one particle: its volume and flux shared between the columns
        its width dp overlaps, its count and top in the column of its centre."""
        dp, width = ti.static(self.spec.dp, self.column_width)
        left = (x - self.column_lower - 0.5 * dp) / width
        first = ti.cast(ti.floor(left), ti.i32)
        share = ti.min(ti.cast(first, ti.f64) + 1.0 - left, dp / width) / (dp / width)
        for k in ti.static(range(2)):
            c = self._column(first + k)
            weight = share * (1 - k) + (1.0 - share) * k
            if c >= 0:
                self.columns["volume"][c] += weight * volume
                self.columns["flux"][c] += weight * volume * u
        c = self._column(ti.cast(ti.floor((x - self.column_lower) / width), ti.i32))
        if c >= 0:
            self.columns["count"][c] += 1.0
            ti.atomic_max(self.columns["top"][c], z + 0.5 * dp)

    @ti.func
    def _column(self, c):
        """Column c wrapped around a periodic axis; -1 where it lies outside a non-periodic one."""
        n = ti.static(self.n_columns)
        out = c
        if ti.static(self.column_periodic):
            out = (c % n + n) % n
        elif c < 0 or c >= n:
            out = -1
        return out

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
            for name, field in self.columns.items():
                field.fill(-math.inf if name == "top" else 0.0)
            self._sample()
            self.force_sums += self.totals.to_numpy()
            self.along_sums += along_channel.per_sample({k: f.to_numpy() for k, f in self.columns.items()},
                                                        self.column_width)
            self.samples += 1
            self.bulk_sum += reductions["bulk_velocity"]
            self.bulk_series.append(float(reductions["bulk_velocity"]))
            self.sample_times.append(time)
            closed = self.samples % self.block_length == 0
            if closed:
                self._close_block()
            if time - self.start_time >= self.settings.averaging_time:
                self.phase = "done"
            elif closed and self.settings.precision is not None and self._precise():
                self.phase, self.precision_reached = "done", True
        return self.phase == "done" and self.settings.stop_when_done

    def _cumulative(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The running sums: (PROFILES rows over the bins, along_channel.SUMS rows over the columns, [the three
        force sums, the bulk-velocity sum])."""
        bins = np.stack([self.sums[k].to_numpy() for k in PROFILES])
        return bins, self.along_sums.copy(), np.array([*self.force_sums, self.bulk_sum])

    def _close_block(self):
        """The samples since the last block boundary become a block (differences of the running sums, which
        stay exactly those of the mean); MAX_BLOCKS blocks merge in pairs, doubling the block length."""
        now = self._cumulative()
        start = self._block_start or (0.0,) * len(now)
        self.blocks.append(tuple(a - b for a, b in zip(now, start)))
        self._block_start = now
        if len(self.blocks) == MAX_BLOCKS:
            self.blocks = [tuple(x + y for x, y in zip(a, b)) for a, b in zip(self.blocks[::2], self.blocks[1::2])]
            self.block_length *= 2

    def _batches(self, tau: float) -> tuple[list[tuple[np.ndarray, ...]], int]:
        """The complete blocks grouped into batches by the rule of uncertainty.batch_count: (the batches' sums
        as the blocks hold them, samples per batch); the blocks left over at the start are left out of the
        intervals."""
        n = uncertainty.batch_count(len(self.blocks) * self.block_length, tau, self.block_length)
        if n < 2:
            return [], 0
        per = len(self.blocks) // n
        blocks = self.blocks[len(self.blocks) - n * per:]
        batches = [tuple(sum(parts) for parts in zip(*blocks[i * per:(i + 1) * per])) for i in range(n)]
        return batches, per * self.block_length

    def bulk_interval(self) -> dict:
        """The bulk velocity's mean and 95% half-widths: by batch means over the batches of the rule
        ("half_width") and from the integrated autocorrelation time ("half_width_autocorrelation"), with tau
        [samples], the batches and whether the series is long enough for it ("reliable", uncertainty.reliable)."""
        series = np.asarray(self.bulk_series)
        by_tau = uncertainty.autocorrelation_interval(series) if len(series) else {"half_width": math.nan, "tau": math.nan}
        batches, per = self._batches(by_tau["tau"])
        means = [b[-1][3] / per for b in batches]
        half = uncertainty.batch_means_interval(np.asarray(means), len(means))["half_width"] if len(means) >= 2 else math.nan
        return {"mean": self.bulk_sum / max(self.samples, 1), "half_width": half,
                "half_width_autocorrelation": by_tau["half_width"], "tau": by_tau["tau"], "batches": len(batches),
                "batch_samples": per, "reliable": uncertainty.reliable(len(series), by_tau["tau"], by_tau.get("window", 0))}

    def _precise(self) -> bool:
        """statistics.precision reached: the bulk velocity's 95% half-width (batch means) at most that fraction
        of it, on a series long enough for the interval to be trusted (uncertainty.reliable)."""
        b = self.bulk_interval()
        return bool(b["reliable"] and b["half_width"] <= self.settings.precision * abs(b["mean"]))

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
    def _averages(self, bins: np.ndarray, totals: np.ndarray, samples: int) -> tuple[dict, dict]:
        """The profiles and the averaged scalars of ``samples`` samples from their sums: ``bins``, the PROFILES
        rows over the bins; ``totals``, the three force sums and the bulk-velocity sum."""
        sums = dict(zip(PROFILES, bins))
        n = np.where(sums["count"] > 0, sums["count"], np.nan)
        mean = {k: sums[k] / n for k in PROFILES if k != "count"}
        g_x = self.spec.gravity[0]
        nu0 = self.spec.laminar_viscosity
        z = (np.arange(self.n_bins) + 0.5) * self.bin_width
        force = totals[:3] / samples
        depth = force[2] / self.bed_area  # fluid volume per unit bed area (length in 2D)
        body = self.spec.mass * sums["count"].sum() / samples * g_x  # the fluid particles sampled, however many each time
        bed_shear_drag = -force[1] / self.bed_area  # Pa: drag over the roughness zone
        # the walls' share follows from the exact momentum budget: fluid-fluid pair forces cancel in pairs,
        # so sum m a_x = body + drag + wall
        wall_friction = -(force[0] - body - force[1]) / self.bed_area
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
            "sample_height": mean["height"],
            "sample_height_rms": np.sqrt(np.maximum(mean["height2"] - mean["height"] ** 2, 0.0)),
        }
        profiles["total_stress"] = profiles["model_stress"] + profiles["reynolds_stress"] + profiles["viscous_stress"]
        # the stress the pair forces carry across the top of each bin, z + bin_width/2: the streamwise momentum they
        # add below it per unit bed area (a fluid-fluid pair inside cancels; the walls' pairs count: the bed's friction)
        profiles["pair_stress"] = np.cumsum(sums["pair_force"]) / samples / self.bed_area
        profiles["pressure_pair_stress"] = np.cumsum(sums["pressure_force"]) / samples / self.bed_area
        averaged = {
            "bulk_velocity": totals[3] / samples,
            "depth": depth,
            "friction_velocity": math.sqrt(max(g_x * depth, 0.0)),  # u* = sqrt(g sin(theta) H)
            "bed_shear_drag": bed_shear_drag,
            "wall_friction": wall_friction,
            "body_force": body / self.bed_area,  # Pa: rho g sin(theta) H
        }
        return profiles, averaged

    def _intervals(self) -> tuple[dict, dict, list[dict]]:
        """As datasets: the 95% half-widths ("NAME_ci95") and the jackknife replicas ("jackknife_NAME", one row
        per batch left out) of the averages named in fields.STATISTICS_WITH_INTERVALS (and, the half-widths as
        scalars, STATISTICS_SCALARS_WITH_INTERVALS), the per-sample bulk velocity and its times; the scalars
        that describe the intervals; and the along-channel averages with each batch left out."""
        bulk = self.bulk_interval()
        batches, per = self._batches(bulk["tau"])
        replicas, along = [], []
        if batches:
            bins, columns, totals = (sum(parts) for parts in zip(*batches))
            replicas = [self._averages(bins - b[0], totals - b[2], per * (len(batches) - 1)) for b in batches]
            along = [self._along_averages(columns - b[1], per * (len(batches) - 1)) for b in batches]
        datasets = {"sample_time": np.asarray(self.sample_times), "bulk_velocity_series": np.asarray(self.bulk_series)}
        scalars = {}
        for table, names in ((0, STATISTICS_WITH_INTERVALS), (1, STATISTICS_SCALARS_WITH_INTERVALS)):
            for name in names:
                rows = np.array([r[table][name] for r in replicas]) if replicas else \
                    np.zeros((0, self.n_bins) if table == 0 else 0)
                half = uncertainty.jackknife_half_width(rows) if replicas else \
                    (np.full(self.n_bins, np.nan) if table == 0 else math.nan)
                (datasets if table == 0 else scalars)[f"{name}_ci95"] = half
                datasets[f"jackknife_{name}"] = rows
        interval = (self.sample_times[-1] - self.sample_times[0]) / (self.samples - 1) if self.samples > 1 else math.nan
        scalars |= {
            "bulk_velocity_ci95_autocorrelation": bulk["half_width_autocorrelation"],
            "bulk_velocity_tau_int": bulk["tau"] * interval,
            "batches": len(batches),
            "batch_samples": per,
            "intervals_reliable": int(bulk["reliable"]),
            "precision_reached": int(self.precision_reached),
        }
        return datasets, scalars, along

    def _along_averages(self, rows: np.ndarray, samples: int) -> dict:
        return along_channel.averages(rows, samples, self.column_bed, self.g_normal)

    def _along_results(self, replicas: list[dict]) -> dict:
        """The along-channel output (/statistics/along): per column of x the averages of along_channel.averages,
        NAME_ci95 and jackknife_NAME of along_channel.WITH_INTERVALS from the leave-one-batch-out ``replicas``
        (:meth:`_intervals`), its scalars and the units of both."""
        columns = {"x": along_channel.centres(self.column_lower, self.n_columns, self.column_width)} | \
            self._along_averages(self.along_sums, self.samples)
        for name in along_channel.WITH_INTERVALS:
            rows = np.array([r[name] for r in replicas]) if replicas else np.zeros((0, self.n_columns))
            half = uncertainty.jackknife_half_width(rows) if len(rows) else np.full(self.n_columns, np.nan)
            columns[f"{name}_ci95"] = half
            columns[f"jackknife_{name}"] = rows
        scalars = {"column_width": self.column_width, "columns": self.n_columns, "g_normal": self.g_normal,
                   "dp": self.spec.dp, "samples": self.samples}
        return {"columns": columns, "scalars": scalars, "units": {k: along_channel.UNITS[k] for k in columns},
                "scalar_units": {k: along_channel.SCALAR_UNITS[k] for k in scalars}}

    def results(self) -> dict:
        """Profiles (one value per bin), scalars, and their intervals, and the along-channel output ("along":
        columns, scalars and their units); empty before the first sample."""
        if self.samples == 0:
            return {}
        bins, _, totals = self._cumulative()
        profiles, averaged = self._averages(bins, totals, self.samples)
        interval_datasets, interval_scalars, along_replicas = self._intervals()
        profiles |= interval_datasets
        nu0 = self.spec.laminar_viscosity
        scalars = {
            "samples": self.samples,
            "start_time": self.start_time,
            "steady_time": -1.0 if self.steady_time is None else self.steady_time,
            "bulk_velocity": averaged["bulk_velocity"],
            "depth": averaged["depth"],
            "g_x": self.spec.gravity[0],
            "friction_velocity": averaged["friction_velocity"],
            "bed_shear_drag": averaged["bed_shear_drag"],
            "wall_friction": averaged["wall_friction"],
            "body_force": averaged["body_force"],
            "kappa": self.config.turbulence.kappa,
            "z0": self.config.turbulence.z0,
            "roughness": self.config.log_law.roughness,
            "log_law_constant": self.config.log_law.constant,
            "zone_thickness": self.spec.bed_drag.zone_thickness if self.spec.bed_drag is not None else 0.0,
            "turbulence": self.spec.turbulence.name if self.spec.turbulence is not None else "none",
            "laminar_viscosity": nu0,
        } | interval_scalars
        return {"profiles": profiles, "scalars": scalars, "along": self._along_results(along_replicas)}
