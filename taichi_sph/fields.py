"""The one registry of per-particle fields: name, label, SI unit, sign, the datasets it needs and how it is
derived from a stored frame. The HDF5 writer takes its ``units`` attributes from here, the VTU writer its
arrays, the renderer its colour fields and colour-bar labels, and config.py the choices of output.fields;
nobody lists fields again. Also here: the units of the per-step diagnostics and of the channel statistics.

A frame is a dict of arrays keyed by dataset name, one row per particle (fluid first), as stored under
/frames/NNNNNN in run.h5 (see :mod:`taichi_sph.io.run_file`). In 2D the axes are (x, z), z up, and a
mass, an energy or a force is per metre of width; in 3D the axes are (x, y, z) and they are totals.

This module imports nothing from the package (config.py, the writers and the renderer all import it).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Mapping

import numpy as np

__all__ = ["Field", "FIELDS", "MissingFieldError", "get", "values", "unit", "STATE", "VTU_CHOICES",
           "RENDER_FIELDS", "DIAGNOSTIC_UNITS", "diagnostic_unit", "STATISTICS_UNITS", "STATISTICS_SCALAR_UNITS"]


class MissingFieldError(KeyError):
    """A field needs a dataset that the frame does not contain."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else "missing field"


@dataclass(frozen=True)
class Field:
    name: str
    label: str                      # words for a colour bar or a legend
    unit: str                       # SI; "-" for a pure number
    datasets: tuple[str, ...]       # the frame datasets it is derived from
    derive: Callable                # (frame, rho0) -> array, one row per particle
    signed: bool = False            # diverging colour map, limits symmetric about 0
    vector: bool = False            # one component per axis (not a colour field)
    vtu: bool = False               # offered as a choice of output.fields (the VTU arrays)


def _dataset(name):
    return lambda frame, rho0: np.asarray(frame[name])


def _speed(frame, rho0):
    v = np.asarray(frame["velocity"], dtype=np.float64).reshape(len(frame["velocity"]), -1)
    return np.sqrt(np.einsum("ij,ij->i", v, v))


def _component(axis):
    return lambda frame, rho0: np.asarray(frame["velocity"], dtype=np.float64).reshape(len(frame["velocity"]), -1)[:, axis]


def _stored(name, label, unit, **kw):
    return Field(name, label, unit, (name,), _dataset(name), **kw)


_ALL = (
    # the state stored in every frame; the order of the vtu entries is the order of output.fields' choices
    _stored("position", "position", "m", vector=True),
    _stored("velocity", "velocity", "m/s", vector=True, vtu=True),
    _stored("density", "density", "kg/m^3", vtu=True),
    _stored("pressure", "pressure", "Pa", vtu=True),
    _stored("kind", "particle kind", "-", vtu=True),  # 0 fluid, 1 wall
    _stored("acceleration", "acceleration", "m/s^2", vector=True, vtu=True),
    # derived from the stored state: density/rho0 - 1, |velocity|, its x and z components
    Field("density_error", "density error", "-", ("density",),
          lambda frame, rho0: np.asarray(frame["density"], dtype=np.float64) / float(rho0) - 1.0,
          signed=True, vtu=True),
    Field("speed", "speed", "m/s", ("velocity",), _speed, vtu=True),
    Field("vx", "x velocity", "m/s", ("velocity",), _component(0), signed=True),
    Field("vz", "z velocity", "m/s", ("velocity",), _component(-1), signed=True),
    # stored only when a turbulence model is on
    _stored("vorticity", "vorticity", "1/s", signed=True),  # du/dz - dw/dx
    _stored("eddy_viscosity", "eddy viscosity", "m^2/s"),
    _stored("mixing_length", "mixing length", "m"),
)

#: Every field by name.
FIELDS: dict[str, Field] = {f.name: f for f in _ALL}
#: The datasets of every frame (the turbulence fields come on top when a model is on).
STATE = ("position", "velocity", "density", "pressure", "acceleration", "kind")
#: The choices of output.fields: what a VTU file can hold besides the points.
VTU_CHOICES = tuple(f.name for f in _ALL if f.vtu)
#: The colour fields of the renderer: every scalar field.
RENDER_FIELDS = tuple(f.name for f in _ALL if not f.vector)

#: Units of the per-step diagnostics (/diagnostics in run.h5), in the order they are stored. The kinetic
#: energy is sum 0.5 m |v|^2 over the fluid with m the particle mass, per metre of width in 2D.
DIAGNOSTIC_UNITS = {"step": "-", "time": "s", "dt": "s", "kinetic_energy": "J/m", "max_density_error": "-",
                    "particle_count": "-", "bulk_velocity": "m/s", "created_mass": "kg/m", "removed_mass": "kg/m",
                    "stored_mass": "kg/m", "tailwater_depth": "m", "jump_position": "m"}
# written only by runs with a tailwater buffer (the depth it holds; with a tailgate, the held jump's position)
TAILWATER_DIAGNOSTICS = ("tailwater_depth", "jump_position")


def diagnostic_unit(name: str, dim: int) -> str:
    """The unit of diagnostic ``name`` in a ``dim``-dimensional run: per metre of width in 2D, a total in 3D."""
    unit = DIAGNOSTIC_UNITS[name]
    return unit[:-2] if dim == 3 and unit.endswith("/m") else unit


#: Units of the averaged channel profiles (/statistics datasets; stresses kinematic, per unit density).
STATISTICS_UNITS = {
    "z": "m", "samples_per_bin": "-", "u": "m/s", "w": "m/s", "u_rms": "m/s", "w_rms": "m/s",
    "reynolds_stress": "m^2/s^2", "model_stress": "m^2/s^2", "viscous_stress": "m^2/s^2", "total_stress": "m^2/s^2",
    "eddy_viscosity": "m^2/s", "mixing_length": "m", "drag_acceleration": "m/s^2", "pair_stress": "m^2/s^2",
    "pressure_pair_stress": "m^2/s^2", "sample_height": "m", "sample_height_rms": "m"}
#: Units of the statistics' scalars (/statistics attributes); forces per unit bed area in Pa.
STATISTICS_SCALAR_UNITS = {
    "samples": "-", "start_time": "s", "steady_time": "s", "bulk_velocity": "m/s", "depth": "m", "g_x": "m/s^2",
    "friction_velocity": "m/s", "bed_shear_drag": "Pa", "wall_friction": "Pa", "body_force": "Pa", "kappa": "-",
    "z0": "m", "roughness": "m", "log_law_constant": "-", "zone_thickness": "m", "turbulence": "-",
    "laminar_viscosity": "m^2/s"}
#: Their uncertainty (taichi_sph/statistics.py): a 95% half-width "NAME_ci95" and jackknife replicas "jackknife_NAME"
#: in the unit of NAME, the per-sample bulk velocity, and the scalars that describe the intervals.
STATISTICS_WITH_INTERVALS = ("u", "w", "reynolds_stress", "u_rms", "w_rms", "model_stress", "viscous_stress",
                             "total_stress", "eddy_viscosity", "mixing_length", "drag_acceleration", "pair_stress",
                             "pressure_pair_stress")
STATISTICS_SCALARS_WITH_INTERVALS = ("bulk_velocity", "depth", "friction_velocity", "bed_shear_drag", "wall_friction")
STATISTICS_UNITS |= {f"{name}_ci95": STATISTICS_UNITS[name] for name in STATISTICS_WITH_INTERVALS} | \
    {f"jackknife_{name}": STATISTICS_UNITS[name] for name in STATISTICS_WITH_INTERVALS} | \
    {f"jackknife_{name}": STATISTICS_SCALAR_UNITS[name] for name in STATISTICS_SCALARS_WITH_INTERVALS} | \
    {"sample_time": "s", "bulk_velocity_series": "m/s"}
STATISTICS_SCALAR_UNITS |= {f"{name}_ci95": STATISTICS_SCALAR_UNITS[name] for name in STATISTICS_SCALARS_WITH_INTERVALS} \
    | {"bulk_velocity_ci95_autocorrelation": "m/s", "bulk_velocity_tau_int": "s", "batches": "-", "batch_samples": "-",
    "intervals_reliable": "-", "precision_reached": "-"}


def get(name: str, choices=None) -> Field:
    """The field ``name``; ValueError naming the choices (default: every field) for another name."""
    choices = tuple(FIELDS) if choices is None else tuple(choices)
    if name not in choices:
        raise ValueError(f"unknown field {name!r}; choose one of: {', '.join(choices)}")
    return FIELDS[name]


def unit(name: str) -> str:
    """The unit of the frame dataset or field ``name``; KeyError for a name without an entry here."""
    if name not in FIELDS:
        raise KeyError(f"dataset {name!r} has no entry in taichi_sph/fields.py (name, label, unit)")
    return FIELDS[name].unit


def values(frame: Mapping[str, np.ndarray], name: str, rho0: float = 1000.0) -> np.ndarray:
    """Field ``name`` of ``frame``, one row per particle, in SI units; MissingFieldError naming the dataset
    the frame lacks."""
    field = get(name)
    for needed in field.datasets:
        if needed not in frame:
            have = ", ".join(sorted(frame)) or "none"
            raise MissingFieldError(f"field {name!r} needs dataset {needed!r}, which this frame does not contain "
                                    f"(datasets present: {have})")
    return field.derive(frame, rho0)
