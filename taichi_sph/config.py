"""Case files: TOML -> validated, frozen configuration.

Every key of a case file is declared once here, with its type, unit, default and meaning; the parser,
the error messages and the case-file reference docs/keys.md (``python -m taichi_sph keys``) all read the
same declarations. Nothing is run, and no file or folder is created, until a case has passed here.
"""
from __future__ import annotations

import dataclasses
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

from .parameters import derive  # derived values (c0, B, h) are checked here too; parameters imports nothing of ours


class ConfigError(Exception):
    """A case file that cannot be run. ``str()`` is the one-line message shown to the user."""

    def __init__(self, path: str | Path, key: str, message: str):
        self.path, self.key, self.message = str(path), key, message
        where = f"{self.path}: {key}: " if key else f"{self.path}: "
        super().__init__(where + message)


_REQUIRED = object()
WALL_TYPES = ("no_slip", "free_slip", "none")
AXES = {2: ("x", "z"), 3: ("x", "y", "z")}
from .fields import VTU_CHOICES as FRAME_FIELDS  # noqa: E402 (the registry imports nothing from the package)


def key(default: Any = _REQUIRED, *, doc: str, unit: str = "-", kind: str, choices: tuple = (),
        lo: float | None = None, hi: float | None = None, lo_open: bool = False):
    """Declare one case-file key.

    kind: "float", "int", "str", "bool", "vector" (one number per axis), "strlist", "float|auto"
    (a number or the string "auto"), "float?" (a number, or absent), "points?" (a polyline: a list of at least two
    points of one number per axis, or absent).
    """
    meta = dict(doc=doc, unit=unit, kind=kind, choices=choices, lo=lo, hi=hi, lo_open=lo_open,
                required=default is _REQUIRED)
    value = None if default is _REQUIRED else default
    if isinstance(value, list):
        return field(default_factory=lambda v=tuple(value): v, metadata=meta)
    return field(default=value, metadata=meta)


# --------------------------------------------------------------------------------------- sections
@dataclass(frozen=True)
class CaseSection:
    name: str = key("", kind="str", doc="Name of the case; defaults to the file name without .toml.")
    description: str = key("", kind="str", doc="Free text describing the scene.")


@dataclass(frozen=True)
class DomainSection:
    dimension: int = key(2, kind="int", choices=(2, 3), doc="Spatial dimension: 2 (x, z) or 3 (x, y, z; y spanwise).")
    lower: tuple = key(kind="vector", unit="m", doc="Lower corner of the fluid domain ((x, z), or (x, y, z) in 3D). Walls lie outside it.")
    upper: tuple = key(kind="vector", unit="m", doc="Upper corner of the fluid domain.")
    periodic: tuple = key([], kind="strlist", choices=("x", "y", "z"),
                          doc="Axes that wrap around (e.g. [\"x\"] for a streamwise-periodic channel).")


@dataclass(frozen=True)
class WallsSection:
    x_min: str = key("none", kind="str", choices=WALL_TYPES, doc="Wall on the x = lower face: no_slip, free_slip or none.")
    x_max: str = key("none", kind="str", choices=WALL_TYPES, doc="Wall on the x = upper face.")
    y_min: str = key("none", kind="str", choices=WALL_TYPES, doc="3D only: wall on the y = lower face (a side wall).")
    y_max: str = key("none", kind="str", choices=WALL_TYPES, doc="3D only: wall on the y = upper face (a side wall).")
    z_min: str = key("none", kind="str", choices=WALL_TYPES, doc="Wall on the z = lower face (the bed).")
    z_max: str = key("none", kind="str", choices=WALL_TYPES, doc="Wall on the z = upper face (a lid).")


@dataclass(frozen=True)
class FluidBlock:
    lower: tuple = key(kind="vector", unit="m", doc="Lower corner of a rectangle filled with fluid particles.")
    upper: tuple = key(kind="vector", unit="m", doc="Upper corner of the rectangle.")
    velocity: tuple = key(None, kind="vector?", unit="m/s", doc="Initial velocity of this block; default fluid.initial_velocity.")


@dataclass(frozen=True)
class BedSection:
    profile: tuple = key(None, kind="points?", unit="m",
                         doc="The bed as a polyline [[x0, z0], [x1, z1], ...]: x strictly increasing and covering the "
                             "domain's x range, z inside the domain. Wall layers are laid below it in place of the "
                             "walls.z_min layers (walls.z_min gives its condition, no_slip or free_slip), fluid below it "
                             "is removed, and bed drag and mixing length are measured from it (docs/geometry.md).")
    file: str = key("", kind="str",
                    doc="Instead of bed.profile: a line mesh (a file meshio reads: .vtu, .vtk, .msh, .obj, ...), relative "
                        "to the case file, whose line cells' points (x, 0, z) or (x, z) are the profile's, in order of x.")


@dataclass(frozen=True)
class Obstacle:
    lower: tuple = key(kind="vector", unit="m", doc="Lower corner of a solid box: a step, a sill, a weir, a gate hanging "
                                                    "from above (it may reach out of the domain; docs/geometry.md).")
    upper: tuple = key(kind="vector", unit="m", doc="Upper corner of the box.")
    wall: str = key("no_slip", kind="str", choices=("no_slip", "free_slip"), doc="Wall condition on the box's faces.")


@dataclass(frozen=True)
class FluidSection:
    density: float = key(1000.0, kind="float", unit="kg/m^3", lo=0.0, lo_open=True, doc="Reference density rho0.")
    viscosity: float = key(1.0e-6, kind="float", unit="m^2/s", lo=0.0, hi=1.0,
                           doc="Kinematic viscosity nu0 (at most 1 m^2/s, a million times water's).")
    sound_speed: Any = key("auto", kind="float|auto", unit="m/s", lo=0.0, lo_open=True,
                           doc="Numerical sound speed c0; \"auto\" = max_velocity / mach.")
    max_velocity: Any = key("auto", kind="float|auto", unit="m/s", lo=0.0, lo_open=True,
                            doc="Largest expected flow speed; \"auto\" = sqrt(2 |g| H_fluid) + |initial_velocity|.")
    mach: float = key(0.1, kind="float", lo=0.0, hi=0.5, lo_open=True,
                      doc="Target Mach number used by sound_speed = \"auto\" (0.1 keeps density errors near 1%).")
    gamma: float = key(7.0, kind="float", lo=1.0, lo_open=True, doc="Exponent of the Tait equation of state.")
    background_pressure: float = key(0.0, kind="float", unit="Pa", lo=0.0,
                                     doc="Constant added to the Tait pressure (only for confined flows; keep 0 with a free surface).")
    hydrostatic_split: bool = key(False, kind="bool",
                                  doc="Channels: carry the weight of the water by the exact hydrostatic pressure below a still-water level (fluid.hydrostatic_level, by default the initial fluid top; a body force) and discretise only the rest with SPH pair forces. Periodic along x, or open boundaries over a flat bed with the inflow and tailwater depths within 10% of the fluid top (a near-uniform flume) or above a fluid.hydrostatic_level set below them; not with a free outfall.")
    hydrostatic_level: float = key(None, kind="float?", unit="m",
                                   doc="With hydrostatic_split: the still-water level z_s under which p_h carries the "
                                       "weight; default the fluid blocks' top. Above the bed and at most that top; with "
                                       "open boundaries below the inflow and tailwater depths, so that the water stands "
                                       "above it everywhere (a raised backwater: docs/boundaries.md, \"Backwater\").")
    bed_repulsion: bool = key(False, kind="bool",
                              doc="With hydrostatic_split: a fluid particle below the bed's face is pushed back by the "
                                  "fluid's acoustic stiffness, (c0/dp)^2 times its depth below the face [m/s^2]: the "
                                  "repulsion of the full pressure that the split takes out of the pair forces "
                                  "(docs/physics.md).")
    initial_pressure: str = key("hydrostatic", kind="str", choices=("hydrostatic", "zero"),
                                doc="Initial density: hydrostatic from each block's top (g along the last axis), or uniform rho0.")
    compressed_lattice: bool = key(False, kind="bool",
                                   doc="With initial_pressure = hydrostatic: move the lattice rows down so that each "
                                       "particle's volume m/rho is its share of the lattice (the rows close up with the "
                                       "depth as the water is compressed; the bed row stays, the top drops by about "
                                       "g H^2 / (2 c0^2)). A uniform lattice under hydrostatic densities leaves the SPH "
                                       "volumes short of the lattice cells by up to g H / c0^2 at the bed: 0.5% with "
                                       "c0 = 10 sqrt(2 g H) (docs/physics.md, \"Corrected operators\").")
    initial_velocity: tuple = key(None, kind="vector?", unit="m/s", doc="Uniform initial velocity; default at rest.")
    initial_profile: str = key("uniform", kind="str", choices=("uniform", "log_law", "equilibrium", "inflow"),
                               doc="uniform: initial_velocity everywhere; log_law: u(z) from [log_law] with u* = sqrt(g_x H), zero where negative; equilibrium: the steady 1D solution of the case's own turbulence and drag model; inflow: the inflow buffer's column u(z) (its profile carrying inflow.discharge over inflow.depth), so that the water starts with the discharge it is fed.")


@dataclass(frozen=True)
class ParticlesSection:
    spacing: float = key(kind="float", unit="m", lo=0.0, lo_open=True, doc="Initial particle spacing dp.")
    h_over_dp: float = key(1.3, kind="float", lo=1.0, hi=2.5, doc="Smoothing length h as a multiple of dp.")
    kernel: str = key("wendland_c2", kind="str", choices=("wendland_c2", "cubic_spline"),
                      doc="Smoothing kernel; both have support radius 2h.")
    capacity: int = key(0, kind="int", lo=0,
                        doc="Fluid slots allocated; 0: as many as the scene has, and with open boundaries as many "
                            "as fill the domain (from the bed to domain.upper, the buffers included) at the particle "
                            "volume, at least 1.2x the scene. An inflow that needs more stops the run with a "
                            "diagnostic frame.")
    lattice: str = key("hexagonal", kind="str", choices=("square", "hexagonal"),
                       doc="Initial arrangement of fluid particles (both one particle per dp^2); hexagonal resists the re-arrangement a compressed square lattice goes through.")


@dataclass(frozen=True)
class GravitySection:
    vector: tuple = key(None, kind="vector?", unit="m/s^2",
                        doc="Body force per unit mass (x, z); default (0, -9.81) unless slope is given.")
    slope: float = key(None, kind="float?", lo=-1.0, hi=1.0,
                       doc="Channel slope S0: g_x = g sin(atan S0), g_z = -g cos(atan S0); excludes vector.")
    magnitude: float = key(9.81, kind="float", unit="m/s^2", lo=0.0, doc="g used with slope.")


@dataclass(frozen=True)
class DensityDiffusionSection:
    model: str = key("fourtakas", kind="str", choices=("fourtakas", "molteni", "none"),
                     doc="delta-SPH density diffusion: Molteni & Colagrossi (2009), or Fourtakas et al. (2019) which subtracts the hydrostatic part.")
    delta: float = key(0.1, kind="float", lo=0.0, hi=1.0, lo_open=True, doc="Diffusion coefficient delta.")


@dataclass(frozen=True)
class ViscositySection:
    laminar: bool = key(True, kind="bool", doc="Laminar viscosity, Lo & Shao (2002) form, with nu0 = fluid.viscosity.")
    artificial_alpha: float = key(0.0, kind="float", lo=0.0, hi=1.0,
                                  doc="Monaghan (1992) artificial viscosity coefficient alpha; 0 switches it off.")


@dataclass(frozen=True)
class TurbulenceSection:
    model: str = key("none", kind="str", choices=("none", "mixing_length", "smagorinsky"),
                     doc="Eddy viscosity nu_t for the turbulent (SPS) stress tau/rho = 2 nu_t S - 2/3 k I.")
    kappa: float = key(0.41, kind="float", lo=0.0, hi=1.0, lo_open=True, doc="von Karman constant (Nezu & Rodi 1986).")
    z0: float = key(0.0, kind="float", unit="m",
                    doc="Zero reference of the mixing length, above the bed datum z = 0: l_m = kappa (z - z0) sqrt(1 - (z - z0)/(z_s - z0)).")
    strain: str = key("du_dz", kind="str", choices=("du_dz", "strain_rate"),
                      doc="Mixing length: nu_t = l_m^2 |du/dz|, or l_m^2 |S| with |S| = sqrt(2 S:S).")
    smagorinsky_constant: float = key(0.15, kind="float", lo=0.0, hi=1.0, lo_open=True, doc="Cs in nu_t = (Cs Delta)^2 |S|.")
    filter_width: float = key(None, kind="float?", unit="m", lo=0.0, lo_open=True, doc="Delta; default the particle spacing dp.")
    isotropic_constant: float = key(0.0066, kind="float", lo=0.0,
                                    doc="Smagorinsky: k = C_I Delta^2 |S|^2 (Dalrymple & Rogers 2006). Mixing length uses k = nu_t |S| / sqrt(0.09).")
    isotropic_part: bool = key(True, kind="bool", doc="Include the -2/3 k I part of the SPS stress (it only shifts the pressure).")
    surface_columns: float = key(None, kind="float?", unit="m", lo=0.0, lo_open=True,
                                 doc="Width of the columns in which the free surface z_s(x) is found (mixing length); default the kernel support 2h.")
    operator: str = key("stress", kind="str", choices=("stress", "viscous"),
                        doc="SPS term: stress, the divergence of tau (Dalrymple & Rogers 2006); viscous, the laminar operator "
                            "with the pair's mean nu_t and numerics.viscous_operator's correction (docs/physics.md).")


@dataclass(frozen=True)
class BedDragSection:
    enabled: bool = key(False, kind="bool", doc="Drag of a rough bed on the fluid in the roughness zone 0 < z < zone_thickness.")
    drag_coefficient: float = key(0.5, kind="float", lo=0.0, lo_open=True, doc="Cd in F_d = -1/2 Cd rho A_d u|u|.")
    zone_thickness: float = key(0.012, kind="float", unit="m", lo=0.0, lo_open=True, doc="Rd: thickness of the roughness zone above the bed datum.")
    sphere_diameter: float = key(0.024, kind="float", unit="m", lo=0.0, lo_open=True, doc="ds: bed sphere diameter; A_tau = ds dp.")
    velocity: str = key("full", kind="str", choices=("full", "streamwise"),
                        doc="Velocity driving the drag: the full particle velocity u (drag along -u), or its streamwise component only.")
    area: str = key("particle", kind="str", choices=("particle", "column", "layer"),
                    doc="Frontal area of a particle in the zone: particle, A_d = dp (the reference study's); column, each "
                        "particle's share of its bed column's zone (columns ds wide), so that the drag per unit bed area "
                        "does not depend on how many particles the zone holds; layer, that share taken in layers dp high "
                        "as well, so that the drag at each height is that of the zone filled with water (a flat bed; "
                        "docs/channel.md; one run with it, at dp = 1 mm, has lost a particle through the bed: "
                        "docs/channel.md#the-drag-per-bed-layer).")
    side_walls: bool = key(False, kind="bool", doc="3D: the same drag in a zone of zone_thickness beside each side wall "
                                                   "(walls.y_min, walls.y_max), for a flume with rough side walls.")


@dataclass(frozen=True)
class LogLawSection:
    roughness: float = key(0.024, kind="float", unit="m", lo=0.0, lo_open=True, doc="ks in u/u* = (1/kappa) ln((z - z0)/ks) + B_r.")
    constant: float = key(8.5, kind="float", doc="B_r of the rough-bed log law (Nikuradse).")


@dataclass(frozen=True)
class InflowSection:
    enabled: bool = key(False, kind="bool", doc="An inflow buffer at x = domain.lower[x]: layers of particles that "
                                                "enter the domain at a prescribed velocity and depth (docs/boundaries.md).")
    discharge: float = key(None, kind="float?", unit="m^2/s", lo=0.0, lo_open=True,
                           doc="Discharge per unit width q delivered by the buffer (required with enabled).")
    depth: float = key(None, kind="float?", unit="m", lo=0.0, lo_open=True,
                       doc="Inflow depth above the bed (required with enabled); the buffer's density is hydrostatic below it.")
    depth_control: str = key("prescribed", kind="str", choices=("prescribed", "follow"),
                             doc="prescribed: the buffer keeps inflow.depth (a supercritical inflow, where the "
                                 "upstream end sets both depth and speed); follow: inflow.depth is the start, and the "
                                 "buffer then takes the depth of the fluid in front of it, a row at a time, its "
                                 "velocities scaled to keep the discharge, and its pressure that of the water in front "
                                 "(a subcritical inflow, whose depth the flow downstream sets).")
    profile: str = key("uniform", kind="str", choices=("uniform", "log_law", "equilibrium", "table"),
                       doc="Velocity profile u(z) of the buffer, scaled so that it delivers the discharge: uniform; "
                           "log_law ([log_law], [turbulence] kappa and z0); equilibrium (the 1D steady solution of the "
                           "case's own turbulence and drag model at this depth); table (inflow.table).")
    table: str = key("", kind="str", doc="profile = table: a CSV file (relative to the case file) with columns z "
                                         "(height above the bed, m) and u (m/s), or an earlier run's run.h5 "
                                         "(its averaged profile u(z) from /statistics), interpolated linearly.")


@dataclass(frozen=True)
class OutflowSection:
    control: str = key("none", kind="str", choices=("none", "free_outfall", "tailwater"),
                       doc="The downstream end at x = domain.upper[x]: none (no outflow); free_outfall (the bed ends "
                           "there, and particles that pass it leave the run); tailwater (an outflow buffer whose "
                           "pressure is hydrostatic below the tailwater depth and whose velocity is extrapolated from "
                           "the fluid; particles leave at its end).")
    tailwater_depth: float = key(None, kind="float?", unit="m", lo=0.0, lo_open=True,
                                 doc="control = tailwater: the depth above the bed that the outflow buffer holds: its density is hydrostatic below it, it is filled with particles above water that arrives lower, to within a row, and cut at it (docs/boundaries.md).")
    hold_jump_at: float = key(None, kind="float?", unit="m",
                              doc="control = tailwater, with an inflow: operate the tailwater as a flume's tailgate that holds a hydraulic jump at this x: every hold_time / 20 the depth the buffer holds is set from the jump's position (where the depth by volume first passes half-way from the inflow depth to the tailwater's), tailwater_depth the start (docs/boundaries.md, \"Holding the jump: a tailgate\").")
    hold_time: float = key(3.0, kind="float", unit="s", lo=0.1,
                           doc="outflow.hold_jump_at: the tailgate's pace: its proportional gain 2 sqrt(y_in / g) / hold_time brings a displaced jump back in about hold_time / sqrt(2) (Belanger's balance for a moving jump), its integral's time is 4 hold_time; a few times the time a wave from the tailwater takes to reach the jump.")


@dataclass(frozen=True)
class StatisticsSection:
    enabled: bool = key(False, kind="bool", doc="Accumulate time- and streamwise-averaged profiles over z (stored in run.h5).")
    start_time: float = key(None, kind="float?", unit="s", lo=0.0, doc="Start of averaging; default: when steady state is detected.")
    steady_window: float = key(1.0, kind="float", unit="s", lo=0.0, lo_open=True,
                               doc="Steady when the linear trend of the bulk velocity over this window changes it by less than steady_tolerance.")
    steady_tolerance: float = key(0.005, kind="float", lo=0.0, lo_open=True, doc="Relative change of bulk velocity allowed over steady_window.")
    averaging_time: float = key(2.0, kind="float", unit="s", lo=0.0, lo_open=True,
                                doc="Length of the averaging window (the longest, with statistics.precision).")
    precision: float = key(None, kind="float?", lo=0.0, lo_open=True,
                           doc="Stop averaging once the 95% interval of the bulk velocity is at most this fraction of it "
                               "(e.g. 0.005) and the series spans 100 of its autocorrelation times; default: average for "
                               "averaging_time.")
    sample_every: int = key(10, kind="int", choices=(), doc="Steps between samples.")
    bin_width: float = key(None, kind="float?", unit="m", lo=0.0, lo_open=True, doc="Height of the profile bins; default dp.")
    column_width: float = key(None, kind="float?", unit="m", lo=0.0, lo_open=True,
                              doc="Width of the columns of the along-channel output (surface, depth, discharge, Froude "
                                  "number and specific energy along x), at least dp; widened so that whole columns span "
                                  "the domain along x; default the kernel support 2h.")
    stop_when_done: bool = key(True, kind="bool", doc="End the run when the averaging window is complete (time.end stays an upper bound).")


AUTO_CFL = {"symplectic": 0.25, "verlet": 0.2}  # time.cfl = "auto", by numerics.integrator


@dataclass(frozen=True)
class TimeSection:
    end: float = key(kind="float", unit="s", lo=0.0, lo_open=True, doc="Simulated time at which the run stops.")
    cfl: Any = key("auto", kind="float|auto", lo=0.0, hi=1.0, lo_open=True,
                   doc="Acoustic CFL: dt <= cfl h / (c0 + |v|max); auto: 0.25 with the symplectic integrator, 0.2 "
                       "with verlet (its acoustic stability limit is half as wide; at 0.25 the dam break blew up at t = 0.08 s).")
    force_cfl: float = key(0.25, kind="float", lo=0.0, hi=1.0, lo_open=True, doc="Force limit: dt <= force_cfl sqrt(h / |a|max).")
    viscous_cfl: float = key(0.125, kind="float", lo=0.0, hi=1.0, lo_open=True,
                             doc="Viscous limit: dt <= viscous_cfl h^2 / (nu0 + nu_t,max).")
    dt_floor: float = key(1.0e-9, kind="float", unit="s", lo=0.0, lo_open=True,
                          doc="A time step below this stops the run as unstable.")


@dataclass(frozen=True)
class NumericsSection:
    precision: str = key("f64", kind="str", choices=("f32", "f64"), doc="Floating-point precision of all particle fields.")
    density_error_limit: float = key(0.05, kind="float", lo=0.0, hi=1.0, lo_open=True,
                                     doc="The run stops when a fluid particle's |rho/rho0 - 1| exceeds this.")
    mach_limit: float = key(0.1, kind="float", lo=0.0, hi=1.0, lo_open=True,
                            doc="The run stops when the largest speed exceeds this fraction of c0 (a warning at 80% of it).")
    integrator: str = key("symplectic", kind="str", choices=("symplectic", "verlet"),
                          doc="symplectic: kick-drift-kick position Verlet, a density pass and a force pass per step; "
                              "verlet: leapfrog with one pass for both and a first-order step every "
                              "numerics.verlet_reset_interval steps (Crespo et al. 2015): cheaper per step, for flows "
                              "without strong viscous terms.")
    verlet_reset_interval: int = key(40, kind="int", lo=1, doc="verlet: steps between the first-order steps that "
                                     "couple the leapfrog's two time levels again; the first step and the first step "
                                     "after a restart are first-order too (writing a frame does not reset it).")
    neighbour_skin: float = key(0.05, kind="float", lo=0.0, hi=1.0, lo_open=True,
                                doc="Skin of the Verlet neighbour list as a fraction of the kernel support: the list is "
                                    "rebuilt before a step by whose end particles could have moved half of it relative "
                                    "to one another, and after a restart, not for a frame (larger: fewer rebuilds, "
                                    "longer lists).")
    pressure_gradient: str = key("symmetric", kind="str", choices=("symmetric", "corrected", "renormalised"),
                                 doc="Pressure gradient of the momentum equation. symmetric: Monaghan (1992), momentum "
                                     "conserving, not exact for a linear pressure on a truncated or disordered "
                                     "neighbourhood; corrected: the difference form with the Bonet & Lok (1999) "
                                     "correction matrix, exact for any linear pressure, not momentum conserving, and "
                                     "unstable at a free surface; renormalised: the symmetric form with each "
                                     "particle's pressure divided by tr(M)/dim of its neighbourhood (within 5%), momentum "
                                     "conserving and exact for hydrostatic water on a lattice (docs/physics.md, "
                                     "\"Corrected operators\").")
    shifting: str = key("none", kind="str", choices=("none", "fickian"),
                        doc="Particle shifting after the density update of each step. fickian: every fluid particle "
                            "moves by -A h |v|max dt grad C (Lind et al. 2012; Skillen et al. 2013), C = sum_b V_b W_ab "
                            "over fluid and wall neighbours, at most 0.05 dp per step, its velocity and density carried "
                            "to the new place by their corrected gradients; free-surface particles (Marrone et al. 2010) "
                            "are not moved, their neighbours move only along the surface and no particle near it moves "
                            "outwards (docs/physics.md, \"Particle shifting\": it costs about 1.6 times the step and "
                            "lifts the channel's free surface). Needs the symplectic integrator.")
    shifting_coefficient: float = key(2.0, kind="float", lo=0.0, lo_open=True,
                                      doc="A of numerics.shifting = fickian (Skillen et al. 2013 use 2).")
    shifting_velocity: str = key("carried", kind="str", choices=("carried", "kept"),
                                 doc="numerics.shifting = fickian: carried, a moved particle's velocity is carried "
                                     "to its new place, v += (grad v) dr (Lind et al. 2012), which does not conserve "
                                     "momentum; kept, it keeps its own velocity, so the shift conserves momentum "
                                     "exactly (docs/physics.md, \"Particle shifting\").")
    density_relaxation: str = key("none", kind="str", choices=("none", "kernel_sum"),
                                  doc="kernel_sum: inside the water (weight 1, falling to 0 within a spacing of a free "
                                      "surface) each fluid particle's density relaxes towards the arrangement of its "
                                      "neighbours, d rho/dt += rho (C/C_0 - 1) / tau with C = sum_b V_b W_ab and C_0 the "
                                      "case's lattice's, so that water a roller has folded in does not stay opened up "
                                      "(docs/physics.md, \"Kernel-sum density relaxation\"). Needs the symplectic "
                                      "integrator and the symmetric pressure gradient.")
    density_relaxation_time: float = key(100.0, kind="float", lo=1.0,
                                         doc="tau of numerics.density_relaxation = kernel_sum, in acoustic times h / c0.")
    viscous_operator: str = key("lo_shao", kind="str", choices=("lo_shao", "corrected"),
                                doc="lo_shao: the Lo & Shao (2002) viscous term; corrected: the same divided by the pair "
                                    "mean of the operator's own second moment over dim, computed on the particles "
                                    "present, so that it is exact for a quadratic velocity on any isotropic lattice "
                                    "(docs/physics.md, \"Corrected operators\"). Needs a laminar viscosity.")


@dataclass(frozen=True)
class OutputSection:
    directory: str = key("", kind="str", doc="Output folder; default runs/<case name> (relative to the working directory).")
    interval: float = key(None, kind="float?", unit="s", lo=0.0, lo_open=True,
                          doc="Time between frames (a step lands on each); default time.end / 50.")
    formats: tuple = key(["hdf5", "vtu"], kind="strlist", choices=("hdf5", "vtu"),
                         doc="hdf5: run.h5 (always written when listed; needed for restart and analysis); vtu: ParaView files + run.pvd.")
    fields: tuple = key(["velocity", "density", "pressure", "kind"], kind="strlist", choices=FRAME_FIELDS,
                        doc="Particle fields written to the VTU files (run.h5 always holds the full state).")


@dataclass(frozen=True)
class MovieSection:
    field: str = key("speed", kind="str", choices=("speed", "vx", "vz", "pressure", "density_error", "eddy_viscosity", "vorticity", "kind"),
                     doc="Field the in-run movie is coloured by ([output.movie]: render while running, no particle frames needed).")
    file: str = key("movie.mp4", kind="str", doc="Movie file in the output folder: .mp4 or .gif.")
    interval: float = key(None, kind="float?", unit="s", lo=0.0, lo_open=True, doc="Simulated time between movie frames (each drawn after the first step at or past its time); default output.interval.")
    fps: int = key(30, kind="int", doc="Frames per second of the movie.")
    width: int = key(1280, kind="int", unit="px", doc="Image width.")
    height: int = key(0, kind="int", unit="px", doc="Image height; 0 fits the domain's aspect ratio.")
    vmin: float = key(None, kind="float?", doc="Lower colour limit; default 0 for speed, else automatic per frame.")
    vmax: float = key(None, kind="float?", doc="Upper colour limit; default fluid.max_velocity for speed, else automatic per frame.")
    periodic_copies: bool = key(False, kind="bool", doc="Draw wrap-around copies across periodic axes.")
    surface: bool = key(False, kind="bool", doc="Draw the free surface z_s(x) of each frame over the particles: the "
                                                "along-channel columns of the particles drawn (as render --surface instantaneous).")


SECTIONS: dict[str, type] = {
    "case": CaseSection,
    "domain": DomainSection,
    "walls": WallsSection,
    "bed": BedSection,
    "fluid": FluidSection,
    "particles": ParticlesSection,
    "gravity": GravitySection,
    "density_diffusion": DensityDiffusionSection,
    "viscosity": ViscositySection,
    "turbulence": TurbulenceSection,
    "bed_drag": BedDragSection,
    "log_law": LogLawSection,
    "inflow": InflowSection,
    "outflow": OutflowSection,
    "statistics": StatisticsSection,
    "time": TimeSection,
    "numerics": NumericsSection,
    "output": OutputSection,
}
LIST_SECTIONS: dict[str, type] = {"fluid_blocks": FluidBlock, "obstacles": Obstacle}


@dataclass(frozen=True)
class Config:
    """A validated case. ``source`` is the case file, ``toml_text`` its text with overrides noted."""

    source: str
    toml_text: str
    case: CaseSection
    domain: DomainSection
    walls: WallsSection
    bed: BedSection
    fluid_blocks: tuple
    fluid: FluidSection
    particles: ParticlesSection
    gravity: GravitySection
    density_diffusion: DensityDiffusionSection
    viscosity: ViscositySection
    turbulence: TurbulenceSection
    bed_drag: BedDragSection
    log_law: LogLawSection
    inflow: InflowSection
    outflow: OutflowSection
    statistics: StatisticsSection
    time: TimeSection
    numerics: NumericsSection
    output: OutputSection
    movie: MovieSection | None = None
    obstacles: tuple = ()  # of Obstacle, from [[obstacles]]

    @property
    def dim(self) -> int:
        return self.domain.dimension

    @property
    def axes(self) -> tuple[str, ...]:
        return AXES[self.dim]

    def gravity_vector(self) -> tuple[float, ...]:
        g = self.gravity
        if g.slope is not None:  # theta = atan S0, gravity rotated into bed-aligned axes
            theta = math.atan(g.slope)
            return (g.magnitude * math.sin(theta),) + (0.0,) * (self.dim - 2) + (-g.magnitude * math.cos(theta),)
        if g.vector is not None:
            return tuple(g.vector)
        return (0.0,) * (self.dim - 1) + (-9.81,)

    @property
    def open_boundaries(self) -> bool:
        """An inflow buffer or an outflow control: the particle count changes during the run."""
        return self.inflow.enabled or self.outflow.control != "none"

    @property
    def flat_bed(self) -> bool:
        """No bed.profile (bed.file is read into it) and no [[obstacles]]: the bed is the plane z = domain.lower."""
        return self.bed.profile is None and not self.obstacles

    @property
    def split_level(self) -> float:
        """The still-water level z_s of fluid.hydrostatic_split: fluid.hydrostatic_level, or the fluid blocks' top."""
        if self.fluid.hydrostatic_level is not None:
            return self.fluid.hydrostatic_level
        return max(b.upper[-1] for b in self.fluid_blocks)

    def periodic_flags(self) -> tuple[bool, ...]:
        return tuple(ax in self.domain.periodic for ax in self.axes)

    def resolved_dict(self) -> dict:
        """The full configuration with every default filled in (stored with the output)."""
        out = {}
        for name in SECTIONS:
            out[name] = dataclasses.asdict(getattr(self, name))
        out["fluid_blocks"] = [dataclasses.asdict(b) for b in self.fluid_blocks]
        out["obstacles"] = [dataclasses.asdict(o) for o in self.obstacles]
        if self.movie is not None:
            out["output"]["movie"] = dataclasses.asdict(self.movie)
        return out


def restart_differences(stored: dict, config: Config) -> list[str]:
    """Keys in which ``config`` differs from the resolved configuration stored in a run file.

    The end time and the output settings may change on restart; everything else must match.
    """
    mine = json.loads(json.dumps(config.resolved_dict()))
    diff = []
    for section in sorted(set(mine) | set(stored)):
        a, b = mine.get(section), stored.get(section)
        if isinstance(a, dict) and isinstance(b, dict):
            for k in sorted(set(a) | set(b)):
                if (section, k) not in (("time", "end"),) and section != "output" and a.get(k) != b.get(k):
                    diff.append(f"{section}.{k}")
        elif a != b:
            diff.append(section)
    return diff


# ---------------------------------------------------------------------------------------- parsing
def _describe(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _coerce(path: str, keypath: str, meta: dict, value: Any, dim: int) -> Any:
    kind = meta["kind"]
    bad = lambda what: ConfigError(path, keypath, f"must be {what} (got {_describe(value)})")  # noqa: E731

    def number(v):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise bad("a number")
        if not math.isfinite(v):
            raise bad("a finite number")
        return float(v)

    if kind in ("float", "float?"):
        value = number(value)
    elif kind == "float|auto":
        if isinstance(value, str):
            if value != "auto":
                raise bad('a number or "auto"')
            return value
        value = number(value)
    elif kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise bad("an integer")
    elif kind == "str":
        if not isinstance(value, str):
            raise bad("a string")
    elif kind == "bool":
        if not isinstance(value, bool):
            raise bad("true or false")
    elif kind in ("vector", "vector?"):
        if not isinstance(value, list) or len(value) != dim:
            raise bad(f"a list of {dim} numbers")
        return tuple(number(v) for v in value)
    elif kind == "points?":  # a polyline: [[x0, z0], [x1, z1], ...], at least two points
        if not isinstance(value, list) or len(value) < 2 or not all(isinstance(v, list) and len(v) == dim for v in value):
            raise bad(f"a list of at least two points of {dim} numbers, e.g. [[0.0, 0.0], [1.0, 0.1]]")
        return tuple(tuple(number(c) for c in v) for v in value)
    elif kind == "strlist":
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise bad("a list of strings")
        if meta["choices"]:
            for v in value:
                if v not in meta["choices"]:
                    raise ConfigError(path, keypath, f"{v!r} is not one of {', '.join(meta['choices'])}")
        if len(set(value)) != len(value):
            raise bad("a list without repeats")
        return tuple(value)
    if meta["choices"] and kind != "strlist" and value not in meta["choices"]:
        allowed = ", ".join(str(c) for c in meta["choices"])
        raise ConfigError(path, keypath, f"must be one of {allowed} (got {_describe(value)})")
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        lo, hi = meta["lo"], meta["hi"]
        if lo is not None and (value < lo or (meta["lo_open"] and value == lo)):
            raise ConfigError(path, keypath, f"must be {'>' if meta['lo_open'] else '>='} {lo:g} (got {value:g})")
        if hi is not None and value > hi:
            raise ConfigError(path, keypath, f"must be <= {hi:g} (got {value:g})")
    return value


def _build_section(path: str, name: str, cls: type, table: Any, dim: int):
    if not isinstance(table, dict):
        raise ConfigError(path, name, f"must be a table, e.g. [{name}] (got {_describe(table)})")
    known = {f.name: f for f in dataclasses.fields(cls)}
    for k in table:
        if k not in known:
            raise ConfigError(path, f"{name}.{k}", f"unknown key; allowed: {', '.join(known)}")
    values = {}
    for fname, f in known.items():
        keypath = f"{name}.{fname}"
        if fname in table:
            values[fname] = _coerce(path, keypath, f.metadata, table[fname], dim)
        elif f.metadata["required"]:
            raise ConfigError(path, keypath, f"is required ({f.metadata['doc']})")
    return cls(**values)


def parse(text: str, path: str | Path = "<case>", overrides: dict[str, Any] | None = None) -> Config:
    """Parse and validate a case. ``overrides`` maps "section.key" to a value (from the command line or a
    study); "fluid_blocks[i].key" sets a key of the i-th fluid block."""
    path = str(path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(path, "", f"not valid TOML: {exc}") from None
    for dotted, value in (overrides or {}).items():
        section, _, name = dotted.partition(".")
        listed, bracket, index = section.partition("[")
        if bracket and listed in LIST_SECTIONS:
            tables = data.get(listed)
            if not index.endswith("]") or not index[:-1].isdigit():
                raise ConfigError(path, section, f"an index must be a whole number, e.g. {listed}[0]")
            if not isinstance(tables, list) or int(index[:-1]) >= len(tables) or not isinstance(tables[int(index[:-1])], dict):
                count = len(tables) if isinstance(tables, list) else 0
                raise ConfigError(path, section, f"no such table: the case has {count} [[{listed}]] table(s)")
            tables[int(index[:-1])][name] = value
            continue
        table = data.setdefault(section, {})
        if not isinstance(table, dict):
            raise ConfigError(path, section, "must be a table")
        table[name] = value
    for name in data:
        if name not in SECTIONS and name not in LIST_SECTIONS:
            allowed = ", ".join(list(SECTIONS) + list(LIST_SECTIONS))
            raise ConfigError(path, name, f"unknown section; allowed: {allowed}")

    movie = None
    output_table = data.get("output", {})
    if isinstance(output_table, dict) and "movie" in output_table:
        movie_table = output_table.pop("movie")
        movie = movie_table  # parsed below, once the dimension is known

    domain_table = data.get("domain", {})
    dim = domain_table.get("dimension", 2) if isinstance(domain_table, dict) else 2
    dim = dim if type(dim) is int and dim in AXES else 2  # a bad dimension is reported by the section parser below
    sections = {name: _build_section(path, name, cls, data.get(name, {}), dim) for name, cls in SECTIONS.items()}
    if sections["bed"].file:  # the profile read from a line mesh (resolved here: it is stored with the run)
        if sections["bed"].profile is not None:
            raise ConfigError(path, "bed.file", "give either bed.profile or bed.file, not both")
        profile = read_bed_mesh(Path(path).parent / sections["bed"].file, path)
        sections["bed"] = dataclasses.replace(sections["bed"], profile=profile)

    blocks_data = data.get("fluid_blocks")
    if blocks_data is None or blocks_data == []:
        raise ConfigError(path, "fluid_blocks", "at least one [[fluid_blocks]] table is required")
    if not isinstance(blocks_data, list) or not all(isinstance(b, dict) for b in blocks_data):
        raise ConfigError(path, "fluid_blocks", "must be an array of tables: [[fluid_blocks]]")
    blocks = tuple(_build_section(path, f"fluid_blocks[{i}]", FluidBlock, b, dim) for i, b in enumerate(blocks_data))

    if not sections["case"].name:
        sections["case"] = dataclasses.replace(sections["case"], name=Path(path).stem)
    name = sections["case"].name
    if not name.replace("_", "").replace("-", "").replace(".", "").isalnum() or name.startswith("."):
        raise ConfigError(path, "case.name", f"use letters, digits, ., - and _ only (got {name!r})")
    if not sections["output"].directory:
        sections["output"] = dataclasses.replace(sections["output"], directory=f"runs/{name}")
    if sections["output"].interval is None:
        sections["output"] = dataclasses.replace(sections["output"], interval=sections["time"].end / 50.0)
    if sections["time"].cfl == "auto":
        sections["time"] = dataclasses.replace(sections["time"], cfl=AUTO_CFL[sections["numerics"].integrator])

    if movie is not None:
        movie = _build_section(path, "output.movie", MovieSection, movie, dim)
        for name in ("fps", "width"):
            if getattr(movie, name) < 1:
                raise ConfigError(path, f"output.movie.{name}", f"must be >= 1 (got {getattr(movie, name)})")
        if movie.height < 0:
            raise ConfigError(path, "output.movie.height", f"must be >= 0 (got {movie.height})")
        if not movie.file.endswith((".mp4", ".gif")) or "/" in movie.file:
            raise ConfigError(path, "output.movie.file", f"must be a file name ending in .mp4 or .gif (got {movie.file!r})")
        if movie.vmin is not None and movie.vmax is not None and not movie.vmin < movie.vmax:
            raise ConfigError(path, "output.movie.vmax", f"must be larger than output.movie.vmin (got {movie.vmax:g} "
                                                         f"and {movie.vmin:g})")
    obstacles_data = data.get("obstacles", [])
    if not isinstance(obstacles_data, list) or not all(isinstance(o, dict) for o in obstacles_data):
        raise ConfigError(path, "obstacles", "must be an array of tables: [[obstacles]]")
    obstacles = tuple(_build_section(path, f"obstacles[{i}]", Obstacle, o, dim) for i, o in enumerate(obstacles_data))
    config = Config(source=path, toml_text=text, fluid_blocks=blocks, movie=movie, obstacles=obstacles, **sections)
    _check_consistency(config)
    return config


def read_input(path: Path, what: str) -> str:
    """The text of a case or study file, or a ConfigError naming it ("no such case file", ...). A UTF-8 byte
    order mark (Windows editors write one) is dropped, and CRLF line ends read as LF (text mode)."""
    try:
        return path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise ConfigError(path, "", f"no such {what}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(path, "", f"cannot read the {what} ({exc.__class__.__name__})") from None


def load(path: str | Path, overrides: dict[str, Any] | None = None) -> Config:
    path = Path(path)
    return parse(read_input(path, "case file"), path, overrides)


def _check_consistency(c: Config) -> None:
    p, d, dp = c.source, c.domain, c.particles.spacing
    axes = c.axes
    two_h = 2.0 * c.particles.h_over_dp * dp
    for name in (ax for ax in d.periodic if ax not in axes):
        raise ConfigError(p, "domain.periodic", f"a {c.dim}D case has no axis {name} (its axes are {', '.join(axes)})")
    if c.dim == 2:
        for side in ("y_min", "y_max"):
            if getattr(c.walls, side) != "none":
                raise ConfigError(p, f"walls.{side}", "is for 3D cases (domain.dimension = 3); a 2D case has no y axis")
    for i, ax in enumerate(axes):
        if d.upper[i] <= d.lower[i]:
            raise ConfigError(p, "domain.upper", f"must exceed domain.lower along {ax} ({d.upper[i]:g} <= {d.lower[i]:g})")
        length = d.upper[i] - d.lower[i]
        if length < dp:
            raise ConfigError(p, "particles.spacing", f"{dp:g} m is larger than the domain along {ax} ({length:g} m)")
        if ax in d.periodic:
            for side in ("min", "max"):
                if getattr(c.walls, f"{ax}_{side}") != "none":
                    raise ConfigError(p, f"walls.{ax}_{side}", f"axis {ax} is periodic; a periodic axis cannot have walls across it")
            cells = length / dp
            if abs(cells - round(cells)) > 1e-6 * cells:
                raise ConfigError(p, "domain.upper", f"the periodic length along {ax} ({length:g} m) must be a whole multiple of particles.spacing ({dp:g} m)")
            if length < 3.0 * two_h:
                raise ConfigError(p, "domain.upper", f"the periodic length along {ax} ({length:g} m) must be at least 3 kernel supports ({3 * two_h:g} m)")
    total = 0
    tol = 1e-9 * max(abs(v) for v in d.upper + d.lower) + 1e-12
    for b, block in enumerate(c.fluid_blocks):
        counts = []
        for i, ax in enumerate(axes):
            lo, hi = block.lower[i], block.upper[i]
            if hi <= lo:
                raise ConfigError(p, f"fluid_blocks[{b}].upper", f"must exceed lower along {ax}")
            if lo < d.lower[i] - tol or hi > d.upper[i] + tol:
                raise ConfigError(p, f"fluid_blocks[{b}]", f"lies outside the domain along {ax} (fluid [{lo:g}, {hi:g}], domain [{d.lower[i]:g}, {d.upper[i]:g}]); fluid may not overlap the walls")
            n = int(math.floor((hi - lo) / dp + 1e-9))
            if n < 1:
                raise ConfigError(p, "particles.spacing", f"{dp:g} m is larger than fluid_blocks[{b}] along {ax}")
            counts.append(n)
        total += math.prod(counts)
        for other in range(b):
            o = c.fluid_blocks[other]
            if all(min(block.upper[i], o.upper[i]) - max(block.lower[i], o.lower[i]) > tol for i in range(c.dim)):
                raise ConfigError(p, f"fluid_blocks[{b}]", f"overlaps fluid_blocks[{other}]")
    if total > 20_000_000:
        raise ConfigError(p, "particles.spacing", f"{dp:g} m gives {total:,} fluid particles; the limit is 20,000,000")
    g = c.gravity
    if g.slope is not None and g.vector is not None:
        raise ConfigError(p, "gravity.slope", "give either gravity.vector or gravity.slope, not both")
    t = c.turbulence
    if c.numerics.density_relaxation != "none" and c.numerics.pressure_gradient != "symmetric":
        raise ConfigError(p, "numerics.density_relaxation", f"{c.numerics.density_relaxation} is tested with the "
                          "symmetric pressure gradient only: set numerics.pressure_gradient = symmetric")
    if c.numerics.viscous_operator == "corrected" and not (c.viscosity.laminar and c.fluid.viscosity > 0.0):
        raise ConfigError(p, "numerics.viscous_operator", "corrected needs a laminar viscosity "
                          "(viscosity.laminar = true and fluid.viscosity > 0)")
    if t.model != "none" and c.fluid.viscosity <= 0.0:
        raise ConfigError(p, "fluid.viscosity", "must be > 0 with a turbulence model")
    if c.bed_drag.enabled and "x" not in d.periodic and c.dim == 2 and c.walls.z_min == "none":
        raise ConfigError(p, "bed_drag.enabled", "the bed drag needs a bed: set walls.z_min")
    if c.bed_drag.side_walls:
        if c.dim != 3:
            raise ConfigError(p, "bed_drag.side_walls", "is for 3D cases (domain.dimension = 3)")
        if not c.bed_drag.enabled:
            raise ConfigError(p, "bed_drag.side_walls", "needs bed_drag.enabled = true")
        if c.walls.y_min == "none" and c.walls.y_max == "none":
            raise ConfigError(p, "bed_drag.side_walls", "needs a side wall: set walls.y_min and/or walls.y_max")
    if c.bed_drag.area != "particle" and not c.bed_drag.enabled:
        raise ConfigError(p, "bed_drag.area", f"{c.bed_drag.area} needs bed_drag.enabled = true")
    if c.bed_drag.enabled and c.bed_drag.zone_thickness >= max(b.upper[-1] for b in c.fluid_blocks) - d.lower[-1]:
        raise ConfigError(p, "bed_drag.zone_thickness", "must be less than the flow depth")
    if c.fluid.initial_profile == "inflow" and not c.inflow.enabled:
        raise ConfigError(p, "fluid.initial_profile", "inflow needs an inflow buffer (inflow.enabled = true)")
    if c.fluid.initial_profile not in ("uniform", "inflow") and c.gravity_vector()[0] <= 0.0:
        raise ConfigError(p, "fluid.initial_profile", f"{c.fluid.initial_profile} needs a streamwise gravity component (gravity.slope > 0)")
    flat_open_reach = c.open_boundaries and c.flat_bed
    if c.fluid.initial_profile != "uniform" and (not (c.periodic_flags()[0] or flat_open_reach) or c.walls.z_min == "none"):
        raise ConfigError(p, "fluid.initial_profile", f"{c.fluid.initial_profile} is for channels: periodic along x, or "
                                                      "open boundaries over a flat bed, with a bed (walls.z_min)")
    if c.fluid.hydrostatic_split:
        if not (c.periodic_flags()[0] or c.open_boundaries) or c.walls.z_min == "none" or c.gravity_vector()[-1] >= 0.0:
            raise ConfigError(p, "fluid.hydrostatic_split", "is for channels: periodic along x or open boundaries, a bed "
                                                            "(walls.z_min) and gravity pointing down")
        if c.fluid.background_pressure != 0.0:
            raise ConfigError(p, "fluid.hydrostatic_split", "needs fluid.background_pressure = 0")
        top, bed = max(b.upper[-1] for b in c.fluid_blocks), c.domain.lower[-1]
        if c.fluid.hydrostatic_level is not None and not bed < c.fluid.hydrostatic_level <= top:
            raise ConfigError(p, "fluid.hydrostatic_level",
                              f"{c.fluid.hydrostatic_level:g} m must lie above the bed ({bed:g} m) and at most at the "
                              f"fluid blocks' top ({top:g} m): above the surface the water column opens up")
    elif c.fluid.hydrostatic_level is not None:
        raise ConfigError(p, "fluid.hydrostatic_level", "needs fluid.hydrostatic_split = true")
    elif c.fluid.bed_repulsion:
        raise ConfigError(p, "fluid.bed_repulsion", "needs fluid.hydrostatic_split = true (without the split the "
                                                    "pair forces carry the full pressure's repulsion)")
    _check_open_boundaries(c)
    _check_geometry(c)
    if c.statistics.sample_every < 1:
        raise ConfigError(p, "statistics.sample_every", f"must be >= 1 (got {c.statistics.sample_every})")
    column = c.statistics.column_width
    if column is not None and not dp <= column <= d.upper[0] - d.lower[0]:
        raise ConfigError(p, "statistics.column_width", f"must be at least particles.spacing ({dp:g} m) and at most the "
                                                        f"domain's length along x ({d.upper[0] - d.lower[0]:g} m); got {column:g} m")
    if c.fluid.max_velocity == "auto" and c.fluid.sound_speed == "auto":
        g_norm = math.sqrt(sum(v * v for v in c.gravity_vector()))
        if g_norm == 0.0 and c.fluid.initial_velocity is None:
            raise ConfigError(p, "fluid.max_velocity", 'cannot be estimated ("auto") without gravity or an initial velocity; give a number')
    derived = derive(c)
    if not math.isfinite(derived.max_velocity):
        raise ConfigError(p, "fluid.max_velocity", f"gives {derived.max_velocity:g} m/s; it must be finite")
    if not all(math.isfinite(v) and v > 0 for v in (derived.c0, derived.B)):
        name = "fluid.sound_speed" if c.fluid.sound_speed != "auto" else "fluid.max_velocity"
        raise ConfigError(p, name, f"gives a sound speed c0 = {derived.c0:g} m/s and a Tait stiffness "
                                   f"B = c0^2 rho0 / gamma = {derived.B:g} Pa; both must be finite and > 0")
    if c.numerics.integrator == "verlet":
        _check_leapfrog(c, derived)


def read_profile_table(path: Path, case: str) -> tuple:
    """(z, u) arrays of an inflow.table: a CSV file (columns z, u; a header line of names is allowed), or an
    earlier run's run.h5 (its time-averaged profile, /statistics z and u); or a ConfigError naming the case file
    and the key."""
    import numpy as np

    if path.suffix == ".h5":
        from .io.run_file import RunFileError, open_run
        try:
            with open_run(path) as run:
                profiles = run.statistics()["profiles"]
        except RunFileError as exc:
            raise ConfigError(case, "inflow.table", str(exc)) from None
        z, u = np.asarray(profiles["z"], float), np.asarray(profiles["u"], float)
        keep = np.isfinite(u)
        return z[keep], np.maximum(u[keep], 0.0)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise ConfigError(case, "inflow.table", f"cannot read {path} ({exc.__class__.__name__})") from None
    rows, header_seen = [], False
    for number, line in enumerate(text.splitlines(), 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        try:
            values = [float(c) for c in line.split(",")]
        except ValueError:
            if rows or header_seen:
                raise ConfigError(case, "inflow.table", f"{path} line {number}: not two numbers z, u") from None
            header_seen = True  # one line of column names before the numbers
            continue
        if len(values) != 2 or not all(math.isfinite(v) for v in values):
            raise ConfigError(case, "inflow.table", f"{path} line {number}: not two numbers z, u")
        rows.append(values)
    z, u = (np.array(col) for col in zip(*rows)) if len(rows) >= 2 else (None, None)
    if z is None or np.any(np.diff(z) <= 0) or z[0] < 0:
        raise ConfigError(case, "inflow.table", f"{path}: needs at least two rows with z >= 0 increasing")
    return z, u


SPLIT_LEVEL_TOLERANCE = 0.1  # open boundaries with fluid.hydrostatic_split: their depths within 10% of its level


def _check_open_boundaries(c: Config) -> None:
    p, d = c.source, c.domain
    inflow, outflow = c.inflow, c.outflow
    if outflow.hold_jump_at is not None and (outflow.control != "tailwater" or not inflow.enabled):
        raise ConfigError(p, "outflow.hold_jump_at", "needs outflow.control = \"tailwater\" and an inflow "
                                                     "(inflow.enabled): the jump is held between the two")
    if not c.open_boundaries:
        return
    if c.dim != 2:
        raise ConfigError(p, "inflow.enabled" if inflow.enabled else "outflow.control", "open boundaries are 2D only")
    sides = (("inflow.enabled", "x_min", inflow.enabled), ("outflow.control", "x_max", outflow.control != "none"))
    for name, side, on in sides:
        if on and "x" in d.periodic:
            raise ConfigError(p, name, "needs an open x axis: remove \"x\" from domain.periodic")
        if on and getattr(c.walls, side) != "none":
            raise ConfigError(p, name, f"needs walls.{side} = \"none\" (the buffer takes the place of that wall)")
    if c.walls.z_min == "none":
        raise ConfigError(p, "walls.z_min", "open boundaries need a bed: set walls.z_min")
    if c.gravity_vector()[-1] >= 0.0:
        raise ConfigError(p, "gravity", "open boundaries need gravity pointing down (towards z_min)")
    if c.fluid.hydrostatic_split:  # p_h lies under one still-water level, the fluid blocks' top
        if not c.flat_bed:
            raise ConfigError(p, "fluid.hydrostatic_split", "with open boundaries needs a flat bed (no bed.profile, "
                                                            "bed.file or [[obstacles]]): it assumes one still-water level")
        level = c.split_level - d.lower[-1]
        ends = [("inflow.depth", inflow.depth if inflow.enabled else None),
                ("outflow.tailwater_depth", outflow.tailwater_depth if outflow.control == "tailwater" else None)]
        for name, depth in ends:
            if depth is not None and c.fluid.hydrostatic_level is not None and depth <= level:
                raise ConfigError(p, name, f"{depth:g} m is not above fluid.hydrostatic_level ({level:g} m above the "
                                           "bed): the water must stand above the split's level at both ends")
            near_uniform = c.fluid.hydrostatic_level is None  # the default level: the ends within 10% of it
            if depth is not None and near_uniform and abs(depth - level) > SPLIT_LEVEL_TOLERANCE * level:
                raise ConfigError(p, name, f"{depth:g} m is more than {SPLIT_LEVEL_TOLERANCE:.0%} from the "
                                           f"still-water level of fluid.hydrostatic_split ({level:g} m, the fluid "
                                           "blocks' top): the split is for near-uniform flow")
        if outflow.control == "free_outfall":
            raise ConfigError(p, "fluid.hydrostatic_split", "cannot be used with a free outfall (the water falls "
                                                            "below the still-water level it assumes)")
    height = d.upper[-1] - d.lower[-1]
    if inflow.enabled:
        for name in ("discharge", "depth"):
            if getattr(inflow, name) is None:
                raise ConfigError(p, f"inflow.{name}", "is required with inflow.enabled = true")
        if inflow.depth > height:
            raise ConfigError(p, "inflow.depth", f"{inflow.depth:g} m is above the domain ({height:g} m high)")
        if inflow.depth < 2.0 * c.particles.spacing:
            raise ConfigError(p, "inflow.depth", f"{inflow.depth:g} m is less than two particle spacings")
        if inflow.profile == "table":
            if not inflow.table:
                raise ConfigError(p, "inflow.table", "is required with inflow.profile = \"table\"")
            read_profile_table(Path(p).parent / inflow.table, p)
        if inflow.profile == "equilibrium" and c.gravity_vector()[0] <= 0.0:
            raise ConfigError(p, "inflow.profile", "equilibrium needs a streamwise gravity component (gravity.slope > 0)")
    elif any(getattr(inflow, k) not in (None, "", "uniform", "prescribed")
             for k in ("discharge", "depth", "profile", "table", "depth_control")):
        raise ConfigError(p, "inflow.enabled", "the [inflow] keys are set but inflow.enabled is false")
    if outflow.control == "tailwater":
        if outflow.tailwater_depth is None:
            raise ConfigError(p, "outflow.tailwater_depth", "is required with outflow.control = \"tailwater\"")
        if outflow.tailwater_depth > height:
            raise ConfigError(p, "outflow.tailwater_depth", f"{outflow.tailwater_depth:g} m is above the domain ({height:g} m high)")
    elif outflow.tailwater_depth is not None:
        raise ConfigError(p, "outflow.tailwater_depth", "is only used with outflow.control = \"tailwater\"")
    if outflow.hold_jump_at is not None:  # with a tailwater and an inflow (above)
        if not d.lower[0] < outflow.hold_jump_at < d.upper[0]:
            raise ConfigError(p, "outflow.hold_jump_at", f"{outflow.hold_jump_at:g} m is not inside the domain along "
                                                         f"x ({d.lower[0]:g} to {d.upper[0]:g} m)")
        if c.fluid.hydrostatic_split:
            raise ConfigError(p, "outflow.hold_jump_at", "cannot be used with fluid.hydrostatic_split (the held depth "
                                                         "moves away from the split's one still-water level)")
        if outflow.tailwater_depth <= inflow.depth:
            raise ConfigError(p, "outflow.tailwater_depth", f"{outflow.tailwater_depth:g} m is not above inflow.depth "
                                                            f"({inflow.depth:g} m): a held jump needs a tailwater above the stream")


def read_bed_mesh(mesh: Path, case: str) -> tuple:
    """The (x, z) points of the line cells of a mesh file (meshio), in order of x, or a ConfigError naming the
    case file and bed.file."""
    import contextlib
    import io

    import meshio
    import numpy as np

    try:
        with contextlib.redirect_stdout(io.StringIO()):  # meshio prints some of its read errors
            m = meshio.read(mesh)
    except (Exception, SystemExit) as exc:  # meshio exits on a malformed .vtu
        raise ConfigError(case, "bed.file", f"cannot read {mesh} as a mesh ({exc.__class__.__name__}: "
                                            f"{str(exc).strip() or 'not a mesh file'})") from None
    lines = [c.data for c in m.cells if c.type == "line"]
    if not lines:
        raise ConfigError(case, "bed.file", f"{mesh} has no line cells: the bed is a polyline")
    points = np.asarray(m.points, dtype=float)[np.unique(np.concatenate(lines).ravel())]
    if points.shape[1] == 3 and np.all(points[:, 1] == 0.0):
        x, z = points[:, 0], points[:, 2]
    elif points.shape[1] == 2 or (points.shape[1] == 3 and np.all(points[:, 2] == 0.0)):
        x, z = points[:, 0], points[:, 1]
    else:
        raise ConfigError(case, "bed.file", f"{mesh}: the points must lie in the plane y = 0, (x, 0, z), or be (x, z)")
    order = np.argsort(x, kind="stable")
    return tuple((float(a), float(b)) for a, b in zip(x[order], z[order]))


def _check_geometry(c: Config) -> None:
    """bed.profile (or bed.file) and [[obstacles]] (geometry.py builds their walls)."""
    p, d, dp = c.source, c.domain, c.particles.spacing
    tol = 1e-9 * max(abs(v) for v in d.upper + d.lower) + 1e-12
    profile, name = c.bed.profile, "bed.file" if c.bed.file else "bed.profile"  # the key a user wrote
    if c.dim == 3 and (profile is not None or c.obstacles):
        raise ConfigError(p, name if profile is not None else "obstacles", "bed geometry is 2D only (a 3D case has a flat bed)")
    if profile is not None:
        if len(profile) < 2:
            raise ConfigError(p, name, f"{c.bed.file} has fewer than two points on its lines")
        if c.walls.z_min == "none":
            raise ConfigError(p, name, "replaces the walls.z_min layers and takes that wall's condition: "
                                       "set walls.z_min to no_slip or free_slip")
        for i in range(1, len(profile)):
            if profile[i][0] <= profile[i - 1][0]:
                raise ConfigError(p, name, f"x must increase strictly from point to point (point {i}: "
                                           f"x = {profile[i][0]:g} after {profile[i - 1][0]:g})")
        if profile[0][0] > d.lower[0] + tol or profile[-1][0] < d.upper[0] - tol:
            raise ConfigError(p, name, f"must cover the domain along x ([{profile[0][0]:g}, {profile[-1][0]:g}] "
                                       f"against [{d.lower[0]:g}, {d.upper[0]:g}])")
        for i, (x, z) in enumerate(profile):
            if not d.lower[-1] - tol <= z < d.upper[-1]:
                raise ConfigError(p, name, f"point {i} ({x:g}, {z:g}) lies outside the domain along z "
                                           f"([{d.lower[-1]:g}, {d.upper[-1]:g}))")
        xs, zs = [v[0] for v in profile], [v[-1] for v in profile]

        def height(x: float) -> float:  # the polyline at x (numpy is not imported by this module)
            k = max(i for i in range(len(xs)) if xs[i] <= x) if x >= xs[0] else 0
            k = min(k, len(xs) - 2)
            return zs[k] + (zs[k + 1] - zs[k]) * (x - xs[k]) / (xs[k + 1] - xs[k])

        ends = height(d.lower[0]), height(d.upper[0])
        if "x" in d.periodic and abs(ends[0] - ends[1]) > tol:
            raise ConfigError(p, name, f"x is periodic: the bed must have the same height at both x faces "
                                       f"(z = {ends[0]:g} and {ends[1]:g} m)")
        for on, end, face in ((c.inflow.enabled, ends[0], d.lower[0]), (c.outflow.control != "none", ends[1], d.upper[0])):
            if on and abs(end - d.lower[-1]) > tol:
                raise ConfigError(p, name, f"the open boundaries' buffers run on the flat bed z = {d.lower[-1]:g} m: "
                                           f"the profile must be at that height at x = {face:g} m (got {end:g})")
    for i, o in enumerate(c.obstacles):
        for k, ax in enumerate(c.axes):
            if o.upper[k] - o.lower[k] < dp - tol:
                raise ConfigError(p, f"obstacles[{i}].upper", f"the box must be at least particles.spacing ({dp:g} m) "
                                                              f"thick along {ax} (got {o.upper[k] - o.lower[k]:g} m)")
            if min(o.upper[k], d.upper[k]) - max(o.lower[k], d.lower[k]) <= tol:
                raise ConfigError(p, f"obstacles[{i}]", f"lies outside the domain along {ax} (box [{o.lower[k]:g}, "
                                                        f"{o.upper[k]:g}], domain [{d.lower[k]:g}, {d.upper[k]:g}])")
            if ax in d.periodic and (o.lower[k] < d.lower[k] - tol or o.upper[k] > d.upper[k] + tol):
                raise ConfigError(p, f"obstacles[{i}]", f"axis {ax} is periodic: the box must lie inside the domain along it")
    if profile is not None or c.obstacles:
        if c.fluid.initial_profile != "uniform":
            raise ConfigError(p, "fluid.initial_profile", f"{c.fluid.initial_profile} is for a flat bed "
                                                          "(no bed.profile, no [[obstacles]])")
        if c.bed_drag.enabled and c.bed_drag.area != "particle":  # the columns' zones are measured from the datum
            raise ConfigError(p, "bed_drag.area", f"{c.bed_drag.area} is for a flat bed (no bed.profile, no [[obstacles]])")
        if c.statistics.enabled and c.bed_drag.enabled:  # statistics.py sums the drag over the flat bed's zone
            raise ConfigError(p, "statistics.enabled", "the channel statistics measure the bed drag from a flat bed: "
                                                       "not with bed_drag over bed.profile or [[obstacles]]")


# --------------------------------------------------------------------------------- documentation
def reference_markdown() -> str:
    """The case-file reference table (docs/keys.md), generated from the declarations above."""
    lines = ["| key | type | unit | default | meaning |", "|---|---|---|---|---|"]

    def rows(prefix: str, cls: type):
        for f in dataclasses.fields(cls):
            m = f.metadata
            if m["required"]:
                default = "required"
            elif f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
                default = "`" + repr(list(f.default_factory())).replace("'", '"') + "`"
            elif f.default is None or f.default == "":
                default = "see meaning"
            else:
                default = "`" + (f'"{f.default}"' if isinstance(f.default, str) else str(f.default).lower() if isinstance(f.default, bool) else repr(f.default)) + "`"
            kind = m["kind"].replace("?", "").replace("|", " or ")
            if m["choices"]:
                kind += ": " + ", ".join(f"`{c}`" for c in m["choices"])
            lines.append(f"| `{prefix}.{f.name}` | {kind} | {m['unit']} | {default} | {m['doc']} |")

    for name, cls in SECTIONS.items():
        rows(name, cls)
        if name == "walls":
            rows("fluid_blocks[]", FluidBlock)
            rows("obstacles[]", Obstacle)
        if name == "output":
            rows("output.movie", MovieSection)
    return "\n".join(lines)


# The leapfrog's second time level grows by (1 + lambda dt) a step under a damping rate lambda, and the
# first-order step every numerics.verlet_reset_interval steps removes it. For the fastest viscous mode
# lambda dt = 2.1 dt / dt_viscous (dt_viscous = h^2 / (8 nu), the viscous limit at viscous_cfl = 1/8), so
# over 40 steps the growth stays under 10x only while the acoustic step is below 1/35 of dt_viscous.
# Measured: the Poiseuille (ratio 0.005) and film (1.4) cases blew up within 21 steps; the dam break (8e5) and
# the hydrostatic tank (no viscosity) run as with the symplectic scheme.
LEAPFROG_VISCOUS_RATIO = 35.0


def _check_leapfrog(c: Config, derived) -> None:
    p = c.source
    if c.numerics.density_relaxation != "none":
        raise ConfigError(p, "numerics.density_relaxation", f"{c.numerics.density_relaxation} needs numerics.integrator "
                                                            "= symplectic: it is added in the density pass")
    if c.numerics.shifting != "none":
        raise ConfigError(p, "numerics.shifting", f"{c.numerics.shifting} needs numerics.integrator = symplectic: it "
                                                  "moves the particles between the density update and the forces")
    if c.turbulence.model != "none":
        raise ConfigError(p, "numerics.integrator", f"verlet cannot be used with turbulence.model = {c.turbulence.model}: "
                                                    "the eddy viscosity makes the leapfrog unstable; use symplectic")
    nu = c.fluid.viscosity if c.viscosity.laminar else 0.0
    if nu > 0.0:
        dt_acoustic = c.time.cfl * derived.h / derived.c0
        dt_viscous = derived.h * derived.h / (8.0 * nu)
        if dt_viscous < LEAPFROG_VISCOUS_RATIO * dt_acoustic:
            raise ConfigError(p, "numerics.integrator", f"verlet is unstable where viscosity sets the pace: the viscous "
                                                        f"time scale h^2 / (8 nu) = {dt_viscous:.3g} s is under "
                                                        f"{LEAPFROG_VISCOUS_RATIO:g} acoustic steps ({dt_acoustic:.3g} s); use symplectic")
