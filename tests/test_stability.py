"""Hard cases stay numerically stable: the guardrails never fire, at their default limits.

Every case runs with numerics.density_error_limit = 5% and numerics.mach_limit = 0.1 (a case file that loosens
them is set back) and asserts, besides reaching its end time:

- mass: the fluid particle count never changes, so the total mass, count x the one particle mass, is exact;
  it equals rho0 times the fluid blocks' area to 1%;
- walls: no fluid particle centre gets past a wall face by more than dp/2 (the centres of the first layer of
  wall particles), checked after every step;
- density: max |rho/rho0 - 1| over every step stays within the case's bound (at most the guard's 5%);
- kinetic energy: bounded by the energy available, with the bound stated in each test;
- reproducibility: a second run of the same case to an early frame gives that frame again to round-off.

The fast part (coarse, short) runs by default; the long part is marked ``slow``. Runs are in-process with the
session's Taichi runtime (f64); the f32-against-f64 comparison runs the command line in subprocesses.
"""
import json
import math
import subprocess
import sys

import h5py
import numpy as np
import pytest

from helpers import CASES, frames, run_case
from taichi_sph.config import load

pytestmark = pytest.mark.stability

GUARDS = {"numerics.density_error_limit": 0.05, "numerics.mach_limit": 0.1}
# the operators (docs/physics.md, "Corrected operators"): the hard cases run with the default ones and with
# the corrected ones, whatever their case file ships
SYMMETRIC = {"numerics.pressure_gradient": "symmetric", "numerics.viscous_operator": "lo_shao",
             "fluid.compressed_lattice": False}
CORRECTED = {"numerics.pressure_gradient": "renormalised", "numerics.viscous_operator": "corrected",
             "fluid.compressed_lattice": True}
OPERATORS = pytest.mark.parametrize("operators", [SYMMETRIC, CORRECTED], ids=["symmetric", "corrected"])
ROUND_OFF = 1e-12  # relative difference allowed between two runs of the same case (measured: bitwise equal, or
# 1e-14 where the repeat's end time rounds differently from the frame time of the first run)


class StepRecorder:
    """A time-loop diagnostic: the guardrails' reductions at the start and after every step."""

    def __init__(self):
        self.rows = []

    def after_step(self, time, step, r):
        self.rows.append([time, r["max_speed"], r["max_density_error"], r["kinetic_energy"], r["bulk_velocity"],
                          *r["position_min"], *r["position_max"]])
        return False

    def results(self):
        return None

    def status(self):
        return ""


class Run:
    """A finished run: its configuration, run file, per-step history and frames."""

    def __init__(self, case, tmp_path, overrides, name="run"):
        self.overrides = {"output.formats": ["hdf5"], "statistics.enabled": False, **GUARDS, **overrides,
                          "output.directory": str(tmp_path / name)}
        recorder = StepRecorder()
        self.summary, self.h5 = run_case(CASES / case, tmp_path, self.overrides, diagnostics=[recorder])
        self.config = load(CASES / case, self.overrides)
        h = np.array(recorder.rows)
        dim = self.config.dim
        self.time, self.speed, self.density_error, self.kinetic_energy, self.bulk = h[:, :5].T
        self.position_min, self.position_max = h[:, 5:5 + dim], h[:, 5 + dim:5 + 2 * dim]
        with h5py.File(self.h5) as f:
            self.mass = float(f.attrs["mass"])
            derived = json.loads(f.attrs["derived"])
            self.counts = f["diagnostics/particle_count"][:]
        self.n_fluid, self.c0, self.dp = derived["n_fluid"], derived["c0"], derived["dp"]
        self.gravity = derived["gravity"]
        self.frames = frames(self.h5)

    @property
    def mach(self):
        return self.speed / self.c0

    def report(self, name, **values):
        """One line of the measured values (shown with pytest -s)."""
        text = ", ".join(f"{k} = {v:.4g}" for k, v in values.items())
        print(f"\n[stability] {name}: {self.summary.steps} steps, max density error {self.density_error.max():.4f}, "
              f"max Mach {self.mach.max():.4f}, {text}")

    def assert_stable(self, density_bound=0.05):
        cfg = self.config
        # the guardrails never fired: the run reached its end (a tripped guardrail raises SimulationError)
        assert self.summary.end_time == pytest.approx(cfg.time.end) and not self.summary.interrupted
        assert np.all(np.isfinite(self.speed)) and np.all(np.isfinite(self.kinetic_energy))
        assert self.density_error.max() <= density_bound <= cfg.numerics.density_error_limit
        assert self.mach.max() <= cfg.numerics.mach_limit == 0.1
        # mass: no fluid particle lost or created, one mass for all; the total is rho0 times the fluid's area
        assert len(self.counts) == self.summary.steps and np.all(self.counts == self.n_fluid)
        for _, state in self.frames:
            assert np.count_nonzero(state["kind"] == 0) == self.n_fluid
            assert np.all(np.isfinite(state["position"])) and np.all(np.isfinite(state["density"]))
        area = sum(math.prod(hi - lo for lo, hi in zip(b.lower, b.upper)) for b in cfg.fluid_blocks)
        assert self.n_fluid * self.mass == pytest.approx(cfg.fluid.density * area, rel=0.01)
        # walls: no fluid particle centre past a wall face by more than dp/2, at any step
        for k, ax in enumerate(cfg.axes):
            if ax in cfg.domain.periodic:
                continue
            if getattr(cfg.walls, f"{ax}_min") != "none":
                assert self.position_min[:, k].min() >= cfg.domain.lower[k] - 0.5 * self.dp, ax
            if getattr(cfg.walls, f"{ax}_max") != "none":
                assert self.position_max[:, k].max() <= cfg.domain.upper[k] + 0.5 * self.dp, ax

    def wall_penetration(self):
        """Deepest excursion of a fluid particle centre past a wall face, in dp (negative: never reached it)."""
        cfg, deepest = self.config, -np.inf
        for k, ax in enumerate(cfg.axes):
            if getattr(cfg.walls, f"{ax}_min") != "none":
                deepest = max(deepest, cfg.domain.lower[k] - self.position_min[:, k].min())
            if getattr(cfg.walls, f"{ax}_max") != "none":
                deepest = max(deepest, self.position_max[:, k].max() - cfg.domain.upper[k])
        return deepest / self.dp

    def assert_reproducible(self, case, tmp_path, until):
        """Run the case again to the frame at ``until`` (a frame time) and compare that frame with this run's."""
        again = dict(self.overrides)
        again.pop("output.directory")
        again["time.end"] = until
        _, h5 = run_case(CASES / case, tmp_path, again | {"output.directory": str(tmp_path / "again")})
        (second,) = [s for t, s in frames(h5) if abs(t - until) < 1e-9]
        (first,) = [s for t, s in self.frames if abs(t - until) < 1e-9]
        scales = {"position": max(abs(v) for v in self.config.domain.upper + self.config.domain.lower),
                  "velocity": max(self.speed.max(), 1e-12), "density": self.config.fluid.density}
        differences = {k: float(np.abs(second[k] - first[k]).max() / scale) for k, scale in scales.items()}
        assert all(d <= ROUND_OFF for d in differences.values()), differences
        return max(differences.values())


def gravity_work(run):
    """Work of the streamwise gravity on the fluid up to each step, W(t) = int g_x M U dt (trapezoidal rule)."""
    power = run.gravity[0] * run.mass * run.n_fluid * run.bulk
    return np.concatenate([[0.0], np.cumsum(0.5 * (power[1:] + power[:-1]) * np.diff(run.time))])


def assert_channel_energy(run):
    """Energy and momentum from gravity along the bed only: pair forces cancel in pairs, drag and wall friction
    take energy out, so KE(t) <= KE(0) + W(t) + a settling allowance of 1e-4 M g dp (the potential energy of
    the fluid sinking 1e-4 dp as the lattice settles), and U(t) <= U(0) + g_x t."""
    M, g = run.mass * run.n_fluid, math.hypot(*run.gravity)
    work = gravity_work(run)
    excess = run.kinetic_energy - run.kinetic_energy[0] - work
    assert excess.max() <= 1e-4 * M * g * run.dp, excess.max() / (M * g * run.dp)
    assert np.all(run.bulk <= run.bulk[0] + run.gravity[0] * run.time + 1e-9)
    # no particle thrown off the free surface: none rises more than 2 dp above the still-water depth
    depth = max(b.upper[-1] for b in run.config.fluid_blocks)
    assert run.position_max[:, -1].max() <= depth + 2 * run.dp
    return excess.max() / (M * g * run.dp), work[-1]


# ------------------------------------------------------------------------------------------ dam break
DAM_BREAK = {
    # The case (the default guardrails) run longer, at c0 = 200 m/s: the jet thrown up the far wall at the
    # impact reaches 12-16 m/s (flip-through jets outrun the surge, Peregrine 2003, Annu. Rev. Fluid Mech. 35),
    # and a jet hitting a wall compresses the water by about its Mach number (water hammer, p = rho c0 u): with
    # c0 = 100 m/s the run stopped on the 5% density guard at the wall impact. At these coarse spacings
    # c0 = 200 m/s keeps both impacts within the guards (measured: dx = 0.04 m to t = 3.6 s, Mach 0.059 and
    # 1.4%); at dx = 0.01 m the shipped case needs 400 m/s (cases/dam_break.toml, docs/stability.md).
    "fluid.sound_speed": 200.0,
    "viscosity.artificial_alpha": 0.01,  # alpha c0 = 2 m/s, as the case ships at 400 m/s
    "time.end": 3.6,                 # t sqrt(g/H) = 8 with H = 2 m
    "output.interval": 0.1,
}


def dam_break_checks(run, tmp_path, density_bound, repeat_until=None):
    run.assert_stable(density_bound)
    g, M = -run.gravity[-1], run.mass * run.n_fluid
    potential = np.array([run.mass * g * s["position"][s["kind"] == 0, 1].sum() for _, s in run.frames])
    kinetic = np.array([0.5 * run.mass * np.sum(s["velocity"][s["kind"] == 0] ** 2) for _, s in run.frames])
    floor = M * g * 0.25  # all the water spread over the tank floor: 0.5 m deep, centre of mass at 0.25 m
    available = potential[0] - floor
    # energy: the mechanical energy never grows by more than 1% of what the collapse can release, and the
    # kinetic energy never exceeds what it can release (it peaks at 70% of it, before the impact)
    growth = (kinetic + potential - kinetic[0] - potential[0]).max() / available
    assert growth <= 0.01
    assert run.kinetic_energy.max() <= available
    # the hard part really happened: the surge hit the far wall (x = 4 m) at close to the free-fall speed
    # sqrt(2 g H) = 6.3 m/s and the water came back (the overturning wave: the centre of mass moved left)
    assert run.position_max[:, 0].max() >= 4.0 - run.dp and run.speed.max() >= 6.0
    x_mean = np.array([s["position"][s["kind"] == 0, 0].mean() for _, s in run.frames])
    assert x_mean.max() - x_mean[-1] >= 0.2
    repeat = run.assert_reproducible("dam_break.toml", tmp_path, repeat_until) if repeat_until else float("nan")
    run.report("dam break", max_speed=run.speed.max(), KE_peak_over_available=run.kinetic_energy.max() / available,
               energy_growth=growth, penetration_dp=run.wall_penetration(), repeat_difference=repeat)


@OPERATORS
def test_dam_break_impact_and_overturning_wave(operators, tmp_path):
    """Dam break to t sqrt(g/H) = 8 (t = 3.6 s) at dx = 0.1 m (200 fluid particles), c0 = 200 m/s (see
    DAM_BREAK): impact on the far wall, run-up and the wave thrown back. Density error <= 3%, Mach <= 0.1."""
    run = Run("dam_break.toml", tmp_path, DAM_BREAK | {"particles.spacing": 0.1} | operators)
    dam_break_checks(run, tmp_path, density_bound=0.03, repeat_until=0.8)  # the repeat covers the impact


@pytest.mark.parametrize("velocity", ["carried", "kept"])
def test_dam_break_with_particle_shifting(velocity, tmp_path):
    """The same with numerics.shifting = fickian (docs/physics.md, "Particle shifting"), the velocity carried to
    the new places or kept: the shifts, the surface they leave alone and the fields they carry hold through the
    impact and the overturning wave."""
    run = Run("dam_break.toml", tmp_path, DAM_BREAK | {"particles.spacing": 0.1, "numerics.shifting": "fickian",
                                                       "numerics.shifting_velocity": velocity})
    dam_break_checks(run, tmp_path, density_bound=0.03, repeat_until=0.8)


def test_dam_break_with_density_relaxation(tmp_path):
    """The same with numerics.density_relaxation = kernel_sum (docs/physics.md, "Kernel-sum density relaxation"),
    which takes the symmetric operators: the relaxed densities hold through the impact and the overturning wave,
    whose folded-in surface is what it acts on."""
    run = Run("dam_break.toml", tmp_path, DAM_BREAK | SYMMETRIC | {"particles.spacing": 0.1,
                                                                  "numerics.density_relaxation": "kernel_sum"})
    dam_break_checks(run, tmp_path, density_bound=0.03, repeat_until=0.8)


@pytest.mark.slow
def test_dam_break_with_particle_shifting_long(tmp_path):
    """The same at dx = 0.04 m (1,242 fluid particles), as test_dam_break_impact_and_overturning_wave_long."""
    run = Run("dam_break.toml", tmp_path, DAM_BREAK | {"particles.spacing": 0.04, "numerics.shifting": "fickian"})
    assert run.position_max[:, 1].max() >= 2.9
    dam_break_checks(run, tmp_path, density_bound=0.04, repeat_until=1.2)


@pytest.mark.slow
@OPERATORS
def test_dam_break_impact_and_overturning_wave_long(operators, tmp_path):
    """The same at dx = 0.04 m (1,242 fluid particles): the jet reaches the lid (z = 3 m) at t = 1.0 s."""
    run = Run("dam_break.toml", tmp_path, DAM_BREAK | {"particles.spacing": 0.04} | operators)
    assert run.position_max[:, 1].max() >= 2.9  # the jet up the far wall reaches the lid
    dam_break_checks(run, tmp_path, density_bound=0.04, repeat_until=1.2)


# ------------------------------------------------------------------------------------ hydrostatic tank
def hydrostatic_checks(run, tmp_path, repeat_until):
    run.assert_stable(density_bound=0.01)
    M, g = run.mass * run.n_fluid, 9.81
    late = run.time >= 0.5 * run.config.time.end
    early = run.time <= 1.0
    # energy: the start-up transient (the lattice settling) never holds more kinetic energy than the column
    # sinking by 1% of a spacing would release, and held for long the tank calms down instead of waking up
    # (no tensile instability): in the second half of the run KE stays below 1% of its start-up peak
    assert run.kinetic_energy.max() <= M * g * 0.01 * run.dp
    assert run.kinetic_energy[late].max() <= 0.01 * run.kinetic_energy[early].max()
    # no wall penetration: every fluid particle stays at least 0.2 dp inside the faces x = 0, x = 1 m, z = 0
    assert run.position_min[:, 0].min() >= 0.2 * run.dp and run.position_max[:, 0].max() <= 1.0 - 0.2 * run.dp
    assert run.position_min[:, 1].min() >= 0.2 * run.dp
    repeat = run.assert_reproducible("hydrostatic.toml", tmp_path, repeat_until)
    run.report("hydrostatic tank", KE_peak_over_Mg_dp=run.kinetic_energy.max() / (M * g * run.dp),
               KE_late_over_peak=run.kinetic_energy[late].max() / run.kinetic_energy[early].max(),
               closest_to_wall_dp=min(run.position_min[:, 0].min(), 1.0 - run.position_max[:, 0].max(),
                                      run.position_min[:, 1].min()) / run.dp, repeat_difference=repeat)


@OPERATORS
def test_hydrostatic_tank_held_long(operators, tmp_path):
    """Still water held for 6 s (1.1 x 10^4 steps) at dp = 0.05 m."""
    run = Run("hydrostatic.toml", tmp_path, {"particles.spacing": 0.05, "time.end": 6.0, "output.interval": 1.0} | operators)
    hydrostatic_checks(run, tmp_path, repeat_until=1.0)


@pytest.mark.slow
@OPERATORS
def test_hydrostatic_tank_held_long_fine(operators, tmp_path):
    """Still water held for 20 s at the validation resolution dp = 0.02 m (10^5 steps)."""
    run = Run("hydrostatic.toml", tmp_path, {"time.end": 20.0, "output.interval": 1.0} | operators)
    hydrostatic_checks(run, tmp_path, repeat_until=1.0)


# ------------------------------------------------------------------------------ rough-bed channel
def channel_checks(name, run, tmp_path, case, repeat_until, density_bound=0.02):
    run.assert_stable(density_bound)
    excess, work = assert_channel_energy(run)
    repeat = run.assert_reproducible(case, tmp_path, repeat_until) if repeat_until else float("nan")
    run.report(name, U_start=run.bulk[0], U_end=run.bulk[-1], U_max=run.bulk.max(), gravity_work=work,
               KE_excess_over_Mg_dp=excess, penetration_dp=run.wall_penetration(), repeat_difference=repeat)
    return run


CHANNEL_FAST = {"particles.spacing": 0.005, "output.interval": 0.25}


@OPERATORS
@pytest.mark.parametrize("case", ["nichols.toml", "nichols_smagorinsky.toml"])
def test_channel_started_impulsively_from_rest(case, operators, tmp_path):
    """Mixing length and Smagorinsky, each from rest (fluid.initial_profile = "uniform"): gravity along the
    bed switched on at t = 0; dp = 5 mm, 1 s. U(t) <= g_x t; density error <= 2%."""
    run = Run(case, tmp_path, CHANNEL_FAST | {"fluid.initial_profile": "uniform", "time.end": 1.0} | operators)
    channel_checks(f"{case} from rest", run, tmp_path, case, repeat_until=0.25)
    assert run.bulk[-1] >= 0.5 * run.gravity[0] * 1.0  # it does accelerate: at least half of free acceleration


def test_channel_smagorinsky_fast_flow(tmp_path):
    """Smagorinsky from its log-law start (U = 0.29 m/s, rising: the model holds far less stress than the
    mixing length), dp = 5 mm, 1 s; density error <= 2%."""
    run = Run("nichols_smagorinsky.toml", tmp_path, CHANNEL_FAST | {"time.end": 1.0})
    channel_checks("smagorinsky, log-law start", run, tmp_path, "nichols_smagorinsky.toml", repeat_until=0.25)
    assert run.bulk[-1] > run.bulk[0]


def test_channel_coarse_and_fine(tmp_path):
    """The mixing-length channel at dp = 5 mm (200 fluid particles, 10 per depth) for 0.5 s and at dp = 1 mm
    (5,000 particles) for 0.03 s; density error <= 2%."""
    coarse = Run("nichols.toml", tmp_path / "coarse", CHANNEL_FAST | {"time.end": 0.5})
    channel_checks("mixing length, dp = 5 mm", coarse, tmp_path / "coarse", "nichols.toml", repeat_until=None)
    fine = Run("nichols.toml", tmp_path / "fine", {"particles.spacing": 0.001, "time.end": 0.03, "output.interval": 0.01})
    channel_checks("mixing length, dp = 1 mm", fine, tmp_path / "fine", "nichols.toml", repeat_until=0.01)


STEEP = {
    "gravity.slope": 0.05,
    # the model's equilibrium at S0 = 0.05 flows at U = 1.05 m/s, 1.5 m/s at the surface: with the case's
    # c0 = 6 m/s the start state is at Mach 0.25 and the guardrails stop it at step 0; c0 must be 10 times the
    # fastest flow, so fluid.max_velocity = 2 m/s (c0 = 20 m/s)
    "fluid.max_velocity": 2.0,
}
STEEP_FAST = CHANNEL_FAST | STEEP | {"time.end": 0.25, "output.interval": 0.125}


def test_channel_steep_slope(tmp_path):
    """S0 = 0.05 (12.5 times the reference slope), from the model's equilibrium, dp = 5 mm, 0.25 s."""
    run = Run("nichols.toml", tmp_path, STEEP_FAST)
    channel_checks("mixing length, S0 = 0.05", run, tmp_path, "nichols.toml", repeat_until=0.125)
    assert run.bulk.max() >= 0.9  # it really is the fast flow


SHALLOW = {"particles.spacing": 0.005, "fluid_blocks[0].upper": [0.1, 0.015]}  # 15 mm deep: three layers


def test_channel_three_particle_layers(tmp_path):
    """The rough-bed channel only three particles deep (dp = 5 mm, 15 mm of water over the 12 mm drag zone),
    from the model's equilibrium, 0.5 s: every particle sees both the bed and the free surface."""
    run = Run("nichols.toml", tmp_path, SHALLOW | {"time.end": 0.5, "output.interval": 0.25})
    channel_checks("mixing length, three layers", run, tmp_path, "nichols.toml", repeat_until=0.25)
    assert len(np.unique(np.round(run.frames[0][1]["position"][run.frames[0][1]["kind"] == 0, 1], 6))) == 3


@pytest.mark.slow
@pytest.mark.parametrize("case", ["nichols.toml", "nichols_smagorinsky.toml"])
def test_channel_started_impulsively_from_rest_long(case, tmp_path):
    """From rest at the reference resolution dp = 2 mm, for 5 s."""
    run = Run(case, tmp_path, {"fluid.initial_profile": "uniform", "time.end": 5.0, "output.interval": 0.5})
    channel_checks(f"{case} from rest, dp = 2 mm", run, tmp_path, case, repeat_until=0.5)


@pytest.mark.slow
def test_channel_smagorinsky_fast_flow_long(tmp_path):
    """Smagorinsky from the log law at dp = 2 mm for 5 s: the flow keeps accelerating past 0.33 m/s."""
    run = Run("nichols_smagorinsky.toml", tmp_path, {"time.end": 5.0, "output.interval": 0.5})
    channel_checks("smagorinsky, log-law start, dp = 2 mm", run, tmp_path, "nichols_smagorinsky.toml", repeat_until=0.5)


@pytest.mark.slow
def test_channel_coarse_and_fine_long(tmp_path):
    """dp = 5 mm for 20 s and dp = 1 mm (5,000 particles, 10^4 steps) for 0.5 s."""
    coarse = Run("nichols.toml", tmp_path / "coarse", {"particles.spacing": 0.005, "time.end": 20.0, "output.interval": 1.0})
    channel_checks("mixing length, dp = 5 mm, 20 s", coarse, tmp_path / "coarse", "nichols.toml", repeat_until=1.0)
    fine = Run("nichols.toml", tmp_path / "fine", {"particles.spacing": 0.001, "time.end": 0.5, "output.interval": 0.1})
    channel_checks("mixing length, dp = 1 mm, 0.5 s", fine, tmp_path / "fine", "nichols.toml", repeat_until=0.1)


@pytest.mark.slow
def test_channel_steep_slope_and_three_layers_long(tmp_path):
    """S0 = 0.05 at dp = 2 mm for 2 s; three layers at dp = 5 mm for 20 s."""
    steep = Run("nichols.toml", tmp_path / "steep", STEEP | {"time.end": 2.0, "output.interval": 0.5})
    channel_checks("mixing length, S0 = 0.05, dp = 2 mm", steep, tmp_path / "steep", "nichols.toml", repeat_until=0.5)
    shallow = Run("nichols.toml", tmp_path / "shallow", SHALLOW | {"time.end": 20.0, "output.interval": 1.0})
    channel_checks("mixing length, three layers, 20 s", shallow, tmp_path / "shallow", "nichols.toml", repeat_until=1.0)


# ----------------------------------------------------------------------------------- f32 against f64
def film_run(tmp_path, precision, t_end):
    """The laminar film (periodic, 363 particles) through the command line in its own process, one thread."""
    case = tmp_path / f"film_{precision}.toml"
    keys = f'precision = "{precision}"\n' + "".join(f"{k.split('.')[1]} = {v}\n" for k, v in GUARDS.items())
    text = (CASES / "open_channel_laminar.toml").read_text()
    case.write_text(text.replace("[numerics]\n", "[numerics]\n" + keys, 1) if "\n[numerics]\n" in text
                    else text + "\n[numerics]\n" + keys)
    out = tmp_path / precision
    done = subprocess.run([sys.executable, "-m", "taichi_sph", str(case), "--t-end", str(t_end), "--out", str(out),
                           "--threads", "1", "--quiet"], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    return out / "run.h5"


def precision_drift(tmp_path, t_end):
    """Largest difference between the f32 and the f64 run at every frame: positions (periodic along x) in dp,
    density in rho0; and the number of steps and the f32 spacing (ulp) of the positions and of rho0."""
    h5 = {p: film_run(tmp_path, p, t_end) for p in ("f32", "f64")}
    runs = {p: frames(path) for p, path in h5.items()}
    with h5py.File(h5["f64"]) as f:
        derived, steps = json.loads(f.attrs["derived"]), len(f["diagnostics/step"])
        length = float(f.attrs["domain_upper"][0] - f.attrs["domain_lower"][0])
    with h5py.File(h5["f32"]) as f:
        assert f["frames/000000/position"].dtype == np.float32 and len(f["diagnostics/step"]) == steps
    dp, rho0 = derived["dp"], derived["rho0"]
    drift = []
    for (t, a), (t64, b) in zip(runs["f32"], runs["f64"]):
        assert t == pytest.approx(t64, abs=1e-6)
        fluid = b["kind"] == 0
        dx = a["position"][fluid].astype(float) - b["position"][fluid]
        dx[:, 0] -= length * np.round(dx[:, 0] / length)
        drho = np.abs(a["density"][fluid].astype(float) - b["density"][fluid]) / rho0
        drift.append((t, np.abs(dx).max() / dp, drho.max()))
    ulp = {"position": float(np.spacing(np.float32(length))) / dp, "density": float(np.spacing(np.float32(rho0))) / rho0}
    return np.array(drift), steps, ulp


def assert_precision_drift(drift, steps, ulp, name):
    """Round-off bounds. Positions: each step moves a particle twice (kick-drift, then drift), each rounding x by
    at most half an f32 ulp, and in a steady flow the increments repeat, so these roundings add up the same way:
    steps x ulp(L); the f32 velocities and forces add the same order again, so the bound is 2 steps ulp(L).
    Density: one update per step, the same rule: 2 steps ulp(rho0)."""
    t, dx, drho = drift.T
    position_bound, density_bound = 2 * steps * ulp["position"], 2 * steps * ulp["density"]
    assert dx.max() <= position_bound, (dx.max(), position_bound)
    assert drho.max() <= density_bound, (drho.max(), density_bound)
    assert dx[-1] > 0 and drho[-1] > 0  # the runs really were in different precisions
    print(f"\n[stability] {name}: f32 vs f64 at t = {t[-1]:g} s ({steps} steps): max position drift {dx.max():.3e} dp "
          f"(bound {position_bound:.3e} dp), max density drift {drho.max():.3e} rho0 (bound {density_bound:.3e})")


def test_f32_against_f64_periodic_film(tmp_path):
    """The periodic laminar film to t = 0.2 s (3,600 steps) in f32 and in f64."""
    assert_precision_drift(*precision_drift(tmp_path, 0.2), "film, 0.2 s")


@pytest.mark.slow
def test_f32_against_f64_periodic_film_long(tmp_path):
    """The periodic laminar film to t = 2 s (3.6 x 10^4 steps, the film at its steady state for 1.6 s)."""
    assert_precision_drift(*precision_drift(tmp_path, 2.0), "film, 2 s")
